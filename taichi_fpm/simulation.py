"""One FPM simulation: particles from a scene, the fields, and the time step of METHOD.md §1.

The step (paper Fig. 1):
  1. move fluid (Eq. 3) with the penetration guard;
  2. neighbour search at the new positions (reorders the particles);
  3. free-surface detection (Eqs. 28-29) and wet/dry walls, then MLS stencils on the active set;
  4. intermediate velocity (Eq. 4);
  5. pressure Poisson equation (Eq. 7, Eq. 9 at walls) by BiCGSTAB, warm-started from p^n;
  6. projection (Eq. 5); particle shifting, velocity filter, optional collision guard;
  7. next dt (Eqs. 30-31).
"""
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .bicgstab import BiCGSTAB, SolveResult
from .bodies import MovingBodies, scene_motions
from .fields import (FLUID, WALL, Fields, backup_state, load_state,
                     read_state, restore_state)
from .geometry import KIND_NAMES, Geometry, Particles, build_particles, dummy_layer_count
from .mls import Stencils
from .neighbours import CellList, cells_for_box
from .ppe import PressureRows
from .projection import (D_BALLISTIC, D_DRY, D_FALLBACK, D_NAN, D_NINTERIOR,
                         D_NSUM, D_PENETRATION, D_SHIFT_MAX, D_SURFACE, D_UMAX, D_COLLISIONS,
                         D_FAST, D_FAST_AT, D_FAST_SPEED, D_FREE_RATE, D_UMAX_HELD,
                         Projection)
from .scene import Scene, default_capacity
from .surface import SurfaceDetector, lattice_kernel_sum


class SimulationError(RuntimeError):
    """A run that went wrong: the message says what, at which step and where."""


@dataclass
class StepInfo:
    step: int
    t: float
    dt: float
    ppe: SolveResult
    umax: float
    surface: int
    fallback: int
    ballistic: int
    dry_walls: int
    penetration: int
    mean_n_ratio: float
    shift_max: float
    collisions: int = 0
    nan: int = 0
    retries: int = 0
    escaped: int = 0
    fast: int = 0          # fluid faster than solver.max_speed, removed in this step
    fast_id: int = -1
    fast_speed: float = 0.0
    umax_held: float = 0.0  # max speed of fluid with a stencil
    free_rate: float = 0.0  # max speed / allowed move of a ballistic particle (1/s)
    timings: dict = field(default_factory=dict)

    def record(self) -> dict:
        return {"step": self.step, "t": self.t, "dt": self.dt, "ppe_iterations": self.ppe.iterations,
                "ppe_residual": self.ppe.residual, "ppe_converged": self.ppe.converged,
                "surface": self.surface, "fallback": self.fallback, "ballistic": self.ballistic,
                "dry_walls": self.dry_walls, "penetration": self.penetration, "umax": self.umax,
                "mean_interior_n_over_n0": self.mean_n_ratio, "shift_max": self.shift_max,
                "collisions": self.collisions, "retries": self.retries, "escaped": self.escaped,
                "too_fast": self.fast}


PHASES = ("advect", "neighbours", "stencils", "ppe", "project")


class Simulation:
    def __init__(self, scene: Scene, particles: Particles = None, log=print):
        self.scene = scene
        self.log = log
        s, d = scene, scene.discretisation
        self.dim, self.dx, self.h0 = s.dimension, d.dx, scene.h0
        self.rho, self.nu = s.material.density, s.material.viscosity / s.material.density
        self.g = np.array(s.gravity, float)
        self.geometry = Geometry(scene)
        self.particles = particles if particles is not None else build_particles(scene)
        P = self.particles
        if P.removed_in_obstacles:
            log(f"removed {P.removed_in_obstacles} fluid particles seeded inside obstacles")
        if len(self.geometry.obstacles) > 8:
            raise SimulationError("at most 8 obstacles are supported")
        cap = d.max_neighbours or default_capacity(self.dim, d.support_ratio)
        self.f = Fields(self.dim, P.n, cap)
        load_state(self.f, P.x, P.kind, P.normal, anchor=P.anchor, body=P.body)
        self._set_geometry()
        self.bodies = MovingBodies(self.f, self.geometry, scene_motions(scene))
        self.bodies.start(0.0)
        self.f.set_parameters(self.h0, d.weight, d.derivatives)
        # grid: the container with its dummy layers, plus headroom above an open top for
        # spray (a droplet leaving a run-up jet at 4 m/s rises 0.8 m); beyond it is an error
        depth = (dummy_layer_count(scene) + 2) * self.dx
        lo = self.geometry.lo - depth
        hi = self.geometry.hi + depth
        if s.container.open_top:
            hi[-1] += 3.0 * (self.geometry.hi - self.geometry.lo)[-1]
        if self.bodies:       # and wherever the tank goes
            lo, hi = self.bodies.extent(lo, hi, 2.0 * s.time.end)
        self.cells = CellList(self.f, cells_for_box(lo, hi, self.h0))
        self.cells.set_grid(lo, hi, self.h0 * (1.0 + 1e-6))  # f32 rounding never below h0
        self.stencils = Stencils(self.f)
        self.stencils.wall_linear[None] = int(d.wall_basis == "linear")
        if d.pivot_tolerance > 0:
            self.stencils.pivot[None] = d.pivot_tolerance
        self.stencils.min_quadratic[None] = int(math.ceil(d.quadratic_margin * self.stencils.nb))
        self.surface = SurfaceDetector(self.f)
        self.n0 = lattice_kernel_sum(self.dim, d.support_ratio, d.weight)
        fs = s.free_surface
        self.surface.configure(self.n0, fs.beta, fs.sparse, fs.asymmetry, fs.min_wet,
                               fs.strong_asymmetry, fs.cone_angle,
                               fs.cone_directions, fs.cone_spray)
        self.rows = PressureRows(self.f)
        self.solver = BiCGSTAB(self.f)
        self.proj = Projection(self.f)
        self.proj.slip[None] = int(d.wall_slip)
        self.proj.shift_sparse[None] = ("correct", "no_correction", "skip").index(s.shifting.sparse)
        self.t, self.step_count = 0.0, 0
        self.dt = self.initial_dt()
        self.timings = {k: 0.0 for k in PHASES}
        self._g3 = np.zeros(3)
        self._g3[:self.dim] = self.g
        self._in_step = False  # between backup_state and the end of a step
        self.n_ref = None      # reference kernel sum of the volume correction
        self.retries = 0      # steps redone with a smaller dt
        self.escaped = 0      # fluid particles that left the grid (kept, kind ESCAPED)
        self.too_fast = 0     # of them, those faster than solver.max_speed
        self.speed_limit = self._speed_limit()

    def _set_geometry(self):
        f, geo = self.f, self.geometry
        f.box_lo[0], f.box_hi[0] = geo.lo.tolist(), geo.hi.tolist()
        for b, (lo, hi) in enumerate(geo.obstacles, start=1):
            f.box_lo[b], f.box_hi[b] = lo.tolist(), hi.tolist()
        f.n_obstacles[None] = len(geo.obstacles)
        f.open_top[None] = int(geo.open_top)

    # -- time step size (Eqs. 30-31) ----------------------------------------------------------
    def _speed_limit(self) -> float:
        """solver.max_speed, or 10 (sqrt(2 g H) + the walls' top speed): a particle with 100
        times the energy of the largest fall the tank allows is a numerical kick, not flow
        (impact jets reach a few times the impact speed)."""
        v = self.scene.solver.max_speed
        if v is not None:
            return float(v)
        H = float((self.geometry.hi - self.geometry.lo)[-1])
        walls = self.bodies.top_speed(self.scene.time.end) if self.bodies else 0.0
        return 10.0 * (math.sqrt(2.0 * float(np.linalg.norm(self.g)) * H) + walls)

    def next_dt(self, umax: float, free_rate: float = 0.0) -> float:
        """Eq. 30 over ``umax`` and Eq. 31, within dt_max; ``free_rate``: the ballistic
        particles' own limit (``time.cfl_ballistic``), dt <= 1 / free_rate."""
        tm = self.scene.time
        dt = tm.dt_max
        if umax > 0:
            dt = min(dt, tm.cfl * self.h0 / umax)
        if free_rate > 0:
            dt = min(dt, 1.0 / free_rate)
        gmag = float(np.linalg.norm(self.g))
        if gmag > 0:
            dt = min(dt, tm.force_factor * math.sqrt(self.h0 / gmag))
        return dt

    def dt_after(self, info: "StepInfo") -> float:
        """The next step's dt: ballistic particles by their own limit where
        ``time.cfl_ballistic`` > 0, Eq. 30 over every fluid particle otherwise."""
        if self.scene.time.cfl_ballistic > 0:
            return self.next_dt(info.umax_held, info.free_rate)
        return self.next_dt(info.umax)

    def initial_dt(self) -> float:
        return self.next_dt(0.0)

    # -- one step ---------------------------------------------------------------------------
    def step(self, dt: float = None) -> StepInfo:
        """Advance one step.  A step whose pressure solve does not converge is redone from the
        saved state with half the dt, at most ``solver.retries`` times.  On a failure (NaN,
        divergence, a failed solve after the retries, a neighbour-list error) the fields are put
        back to the last good state and a :class:`SimulationError` is raised whose
        ``diagnostic`` holds the offending particles and their neighbours."""
        dt = self.dt if dt is None else dt
        sc = self.scene
        backup_state(self.f)
        self._in_step = True
        for attempt in range(sc.solver.retries + 1):
            info, escaped = self._attempt(dt)
            if info.ppe.converged or attempt == sc.solver.retries or info.nan or \
                    not math.isfinite(info.ppe.residual):     # a smaller dt will not cure a NaN
                break
            restore_state(self.f)
            self.retries += 1
            self.log(f"step {self.step_count + 1}, t = {self.t + dt:.5f} s: {info.ppe.describe()}; "
                     f"redoing the step with dt = {dt / 2:.3e} s")
            dt *= 0.5
        info.retries = attempt
        if info.nan or not math.isfinite(info.ppe.residual):
            self._fail(f"{info.nan} particle(s) got a non-finite velocity; "
                       f"PPE: {info.ppe.describe()}", info.step, info.t, "nan")
        if not info.ppe.converged:
            self._fail(f"the pressure solve did not converge, even after {attempt} retries with "
                       f"dt halved down to {dt:.3e} s ({info.ppe.describe()})", info.step, info.t,
                       None)
        next_dt = self.dt_after(info)
        if next_dt < sc.time.dt_min:
            self._fail(f"dt = {next_dt:.3e} s fell below time.dt_min (max speed "
                       f"{info.umax:.3g} m/s): the run is diverging", info.step, info.t, "fast")
        if escaped:
            self.escaped += escaped
            self._report_escape(escaped, info)
        if info.fast:
            budget = sc.solver.max_too_fast * self.particles.count(FLUID)
            if self.too_fast + info.fast > budget:
                self._fail(f"{self.too_fast + info.fast} fluid particles in all have been "
                           f"faster than solver.max_speed = {self.speed_limit:.3g} m/s (this "
                           f"step {info.fast}, e.g. id {info.fast_id} at {info.fast_speed:.4g} "
                           f"m/s), more than solver.max_too_fast = {sc.solver.max_too_fast:g} "
                           f"of the fluid: the run is diverging", info.step, info.t,
                           [int(self.f.index_of[info.fast_id])])
            self.escaped += info.fast
            self.too_fast += info.fast
            self.log(f"warning: step {info.step}, t = {info.t:.5f} s: {info.fast} fluid "
                     f"particle(s) faster than solver.max_speed = {self.speed_limit:.3g} m/s "
                     f"(e.g. id {info.fast_id} at {info.fast_speed:.4g} m/s) left the flow; "
                     f"kept, frozen, as 'escaped' ({self.escaped} in all)")
        self.t, self.step_count, self.dt = self.t + dt, self.step_count + 1, next_dt
        self._in_step = False
        info.step, info.t, info.escaped = self.step_count, self.t, self.escaped
        return info

    def recover(self) -> bool:
        """After a step was cut short (Ctrl-C inside it): back to the state at its start, which
        matches ``t`` and ``step_count``.  True if there was anything to undo."""
        if not self._in_step:
            return False
        restore_state(self.f)
        self._in_step = False
        return True

    def _attempt(self, dt: float):
        """Steps 1-6 of one time step from the current state; t and the step count stay."""
        sc, f = self.scene, self.f
        clock = _time.perf_counter
        t0 = clock()
        if self.bodies:       # walls first: the fluid is guarded against the walls at t + dt
            self.bodies.update(self.t, self.t + dt)
            self.proj.move_walls()
        self.proj.advect(dt, sc.discretisation.wall_guard * self.dx)
        t1 = clock()
        try:
            escaped = self.cells.update(self.h0)
        except RuntimeError as e:
            c = self.cells
            culprit = ("nan" if c.nonfinite[None] else
                       [int(f.overflow_at[None])] if f.overflow[None] else
                       [int(f.index_of[c.lost_at[None]])])
            self._fail(str(e), self.step_count + 1, self.t + dt, culprit)
        t2 = clock()
        self.surface.detect()
        self.stencils.build()
        t3 = clock()
        self.proj.intermediate_velocity(dt, self.nu, self._g3)
        self.proj.pressure_rows(dt, self.rho, self._g3, sc.free_surface.min_support,
                                int(sc.discretisation.wall_pressure == "extrapolated"),
                                sc.solver.volume_correction, self._n_reference())
        self.rows.assemble()
        res = self.solver.solve(sc.solver.tolerance, sc.solver.max_iterations,
                                sc.solver.check_every)
        t4 = clock()
        self.proj.project(dt, self.rho, self._g3, int(sc.solver.clamp_negative),
                          sc.free_surface.min_support)
        self.proj.speeds(self.speed_limit, sc.free_surface.min_support,
                         sc.time.cfl * self.h0, sc.time.cfl_ballistic, 0.5 * self.dx)
        if sc.shifting.enabled:
            umax_now = self.f.diag[D_UMAX]
            self.proj.shift(sc.shifting.coefficient, umax_now * dt, sc.shifting.limit * self.dx,
                            self.dx, sc.discretisation.wall_guard * self.dx)
        if sc.shifting.velocity_filter > 0:
            self.proj.smooth_velocity(sc.shifting.velocity_filter)
        if sc.discretisation.collision > 0:
            for k in range(sc.discretisation.collision_passes):
                self.proj.collide(sc.discretisation.collision * self.dx, 0.2,
                                  sc.discretisation.wall_guard * self.dx, int(k == 0))
        t5 = clock()
        for k, a, b in zip(PHASES, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
            self.timings[k] += b - a
        diag = f.diag.to_numpy()
        info = StepInfo(step=self.step_count + 1, t=self.t + dt, dt=dt, ppe=res,
                        umax=float(diag[D_UMAX]),
                        surface=int(diag[D_SURFACE]), fallback=int(diag[D_FALLBACK]),
                        ballistic=int(diag[D_BALLISTIC]), dry_walls=int(diag[D_DRY]),
                        penetration=int(diag[D_PENETRATION]),
                        mean_n_ratio=float(diag[D_NSUM] / max(diag[D_NINTERIOR], 1) / self.n0),
                        shift_max=float(diag[D_SHIFT_MAX]),
                        collisions=int(diag[D_COLLISIONS]) // 2, nan=int(diag[D_NAN]))
        info.umax_held, info.free_rate = float(diag[D_UMAX_HELD]), float(diag[D_FREE_RATE])
        if self.speed_limit > 0 and diag[D_FAST]:
            info.fast, info.fast_id = int(diag[D_FAST]), int(diag[D_FAST_AT])
            info.fast_speed = float(diag[D_FAST_SPEED])
        return info, escaped

    def _n_reference(self) -> float:
        """Kernel sum the volume correction keeps: the mean over interior fluid at the first
        step (not the lattice n0: wall particles sit dx/2 from the first fluid row, so a
        resting cloud already sums to more than n0 near walls)."""
        if self.scene.solver.volume_correction <= 0:
            return self.n0
        if self.n_ref is None:
            n = self.f.n[None]
            kind = self.f.state.kind.to_numpy()[:n]
            interior = (kind == FLUID) & (self.f.surface.to_numpy()[:n] == 0)
            self.n_ref = float(self.f.nsum.to_numpy()[:n][interior].mean())
            self.log(f"volume correction: reference kernel sum {self.n_ref:.6g} "
                     f"({self.n_ref / self.n0:.4f} n0)")
        return self.n_ref

    # -- failures ---------------------------------------------------------------------------
    def _fail(self, what: str, step: int, t: float, culprit):
        """Describe the offending particles and their neighbourhood, put the fields back to the
        last good state and raise.  ``culprit``: "nan" (non-finite x or v), "fast" (the fastest
        fluid particle), indices (current order), or None (no particular one)."""
        st = self.state()
        bad = np.zeros(len(st["x"]), bool)
        if culprit == "nan":
            bad = ~(np.isfinite(st["v"]).all(axis=1) & np.isfinite(st["x"]).all(axis=1))
        elif culprit == "fast":
            speed = np.linalg.norm(st["v"], axis=1)
            fluid = (st["kind"] == FLUID) & np.isfinite(speed)
            if fluid.any():
                bad[int(np.argmax(np.where(fluid, speed, -1.0)))] = True
        elif culprit is not None:
            bad[list(culprit)] = True
        text, diagnostic = self.neighbourhood(np.flatnonzero(bad), st)
        restore_state(self.f)
        self._in_step = False
        err = SimulationError(f"step {step}, t = {t:.5f} s: {what}{text}\n"
                              f"the fields hold the last good state (t = {self.t:.5f} s, "
                              f"step {self.step_count})")
        err.diagnostic = diagnostic
        raise err

    def neighbourhood(self, bad: np.ndarray, st: dict, limit: int = 12):
        """(text, arrays) for the particles at indices ``bad`` of ``st`` and everything within
        h0 of them (by distance, so it works whatever state the lists are in): the text lists
        the first one's neighbourhood, the arrays (for failure.vtu) all of them."""
        if len(bad) == 0:
            return "", None
        x = st["x"]
        fin = np.isfinite(x).all(axis=1)
        near = lambda k: np.flatnonzero(fin & (np.linalg.norm(x - x[k], axis=1) < self.h0))
        fmt = lambda k: (f"id {st['id'][k]} {KIND_NAMES.get(int(st['kind'][k]), '?')} at "
                         f"{np.array2string(x[k], precision=5)} v "
                         f"{np.array2string(st['v'][k], precision=3)} p {st['p'][k]:.4g} "
                         f"surface {int(st['surface'][k])}")
        i = int(bad[0])
        nb = [int(j) for j in near(i) if j != i] if fin[i] else []
        lines = [f"\n  offending particle: {fmt(i)} ({len(bad)} particle(s) in all)",
                 f"  {len(nb)} particles within h0 (first {limit}, nearest first):"]
        nb.sort(key=lambda j: np.linalg.norm(x[j] - x[i]))
        lines += [f"    {fmt(j)}" for j in nb[:limit]]
        members = set(int(k) for k in bad)
        for k in bad[:50]:
            if fin[k]:
                members.update(int(j) for j in near(k))
        idx = np.array(sorted(members))
        diagnostic = {k: st[k][idx] for k in ("x", "v", "p", "kind", "id", "surface")}
        diagnostic["offending"] = np.isin(idx, bad).astype(np.int32)
        return "\n".join(lines), diagnostic

    def _report_escape(self, count: int, info: StepInfo):
        pid = self.cells.escaped_at[None]
        k = int(self.f.index_of[pid])
        x = self.f.state[k].x.to_numpy()
        self.log(f"warning: step {info.step}, t = {info.t:.5f} s: {count} fluid particle(s) "
                 f"left the cell grid {self.cells.lo.round(4).tolist()}..{self.cells.hi.round(4).tolist()} "
                 f"(e.g. id {pid} at {np.round(x, 4).tolist()}); they are kept, frozen, as "
                 f"'escaped' ({self.escaped} in all)")

    # -- state access (for probes, rendering and output; copies to numpy) ---------------------
    def state(self) -> dict:
        s = read_state(self.f)
        n = self.f.n[None]
        s["surface"] = self.f.surface.to_numpy()[:n]
        return s

    def counts(self) -> dict:
        """Particle counts: fluid (still in the flow), escaped, wall and dummy."""
        P = self.particles
        fluid = P.count(FLUID)
        return {"fluid": fluid - self.escaped, "escaped": self.escaped,
                "too_fast": self.too_fast, "wall": P.count(WALL),
                "dummy": P.n - fluid - P.count(WALL)}
