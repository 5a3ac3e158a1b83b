"""One FPM simulation: a scene's particles in a kernel set, the clock, dt control (Eqs. 30-31),
retries, failure reports and access to the state.  The time step itself is :mod:`.step`.
"""
import math

import numpy as np

from ..constants import FLUID, KIND_NAMES, MAX_OBSTACLES, WALL
from ..scene import Scene, default_capacity, scene_motions
from ..setup import BodyMotions, Geometry, Particles, build_particles, dummy_layer_count
from . import backend, pool
from .fields import backup_state, load_state, read_first, read_state, restore_state
from .neighbours import cells_for_box
from .params import Parameters
from .state import State
from .step import StepInfo, TimeStep
from .weights import lattice_kernel_sum


class SimulationError(RuntimeError):
    """A run that went wrong: the message says what, at which step and where."""


class Simulation:
    """``Simulation(scene)`` builds the particles (or takes ``particles``) and starts at t = 0.
    ``step()`` advances one step, ``run(until=t)`` to a time, ``state()`` copies the particle
    state to numpy.  Taichi is started on the CPU in the scene's precision if nothing started
    it before (:func:`taichi_fpm.init` chooses another backend)."""

    def __init__(self, scene: Scene, particles: Particles = None, log=print):
        if not backend.started():
            backend.init("cpu", scene.precision, announce=None)
        self.scene = scene
        self.log = log
        s, d = scene, scene.discretisation
        self.dim, self.dx, self.h0 = s.dimension, d.dx, scene.h0
        self.g = np.array(s.gravity, float)
        self.geometry = Geometry(scene)
        self.particles = particles if particles is not None else build_particles(scene)
        P = self.particles
        if P.removed_in_obstacles:
            log(f"removed {P.removed_in_obstacles} fluid particles seeded inside obstacles")
        if len(self.geometry.obstacles) > MAX_OBSTACLES:
            raise SimulationError(f"at most {MAX_OBSTACLES} obstacles are supported")
        self.bodies = BodyMotions(self.geometry, scene_motions(scene))
        # grid: the container with its dummy layers, plus headroom above an open top for
        # spray (a droplet leaving a run-up jet at 4 m/s rises 0.8 m); beyond it is an error
        depth = (dummy_layer_count(scene) + 2) * self.dx
        lo = self.geometry.lo - depth
        hi = self.geometry.hi + depth
        if s.container.open_top:
            hi[-1] += 3.0 * (self.geometry.hi - self.geometry.lo)[-1]
        if self.bodies:       # and wherever the tank goes
            lo, hi = self.bodies.extent(lo, hi, 2.0 * s.time.end)
        cap = d.max_neighbours or default_capacity(self.dim, d.support_ratio)
        backend.choose_loops(P.n)     # before the kernels compile: serial below 40k particles
        self.kernels = k = pool.acquire(self, self.dim, P.n, cap, cells_for_box(lo, hi, self.h0))
        self.f, self.cells = k.f, k.cells
        self.n0 = lattice_kernel_sum(self.dim, d.support_ratio, d.weight)
        self.speed_limit = self._speed_limit()
        self.params = Parameters.from_scene(scene, self.n0, self.speed_limit,
                                            backend.current().precision)
        self.f.set_parameters(self.params.kernel_values())
        self.f.diag.fill(0)
        load_state(self.f, P.x, P.kind, P.normal, anchor=P.anchor, body=P.body)
        k.walls.set_geometry(self.geometry)
        k.walls.set_bodies(self.bodies, 0.0, 0.0)
        self.cells.set_grid(lo, hi, self.h0 * (1.0 + 1e-6))  # f32 rounding never below h0
        self.stepper = TimeStep(k, self.params, self.bodies, s.solver, log)
        self.t, self.step_count = 0.0, 0
        self.dt = self.initial_dt()
        self._in_step = False  # between backup_state and the end of a step
        self.retries = 0      # steps redone with a smaller dt
        self.escaped = 0      # fluid particles that left the grid (kept, kind ESCAPED)
        self.too_fast = 0     # of them, those faster than solver.max_speed
        self.merged = 0       # fluid points merged into a neighbour (kept, kind MERGED)
        self.filled = 0       # new fluid points put into holes, in merged points' slots

    @property
    def timings(self) -> dict:
        """Seconds spent in each phase of the step (``step.PHASES``) so far."""
        return self.stepper.timings

    def close(self) -> None:
        """Give the kernel set back now (it is given back anyway when the simulation is
        garbage-collected); the simulation cannot step afterwards."""
        pool.release(self.kernels)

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
        self.merged += info.merged
        self.filled += info.filled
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
        """Sub-steps 1-6 from the current state; t and the step count stay."""
        if self.kernels.free or self.kernels.owner() is not self:
            raise SimulationError("this simulation was closed: its kernel set is given back")
        try:
            res, escaped = self.stepper(self.t, dt)
        except RuntimeError as e:         # the neighbour search: NaN, lost walls, overflow
            f = self.f
            culprit = ("nan" if f.nonfinite[None] else
                       [int(f.overflow_at[None])] if f.overflow[None] else
                       [int(f.index_of[f.lost_at[None]])])
            self._fail(str(e), self.step_count + 1, self.t + dt, culprit)
        return self.stepper.info(self.step_count + 1, self.t + dt, dt, res), escaped

    def run(self, until: float, callback=None) -> StepInfo:
        """Step until t >= ``until`` (the last step may overshoot by less than a dt);
        ``callback(info)`` after each step.  Returns the last step's info (None if no step
        was needed)."""
        info = None
        eps = 1e-9 * max(abs(until), 1.0)
        while self.t < until - eps:
            info = self.step()
            if callback is not None:
                callback(info)
        return info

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
        pid = self.cells.escaped_id      # not the device's: a later update resets it
        k = int(self.f.index_of[pid])
        x = self.f.state[k].x.to_numpy()
        self.log(f"warning: step {info.step}, t = {info.t:.5f} s: {count} fluid particle(s) "
                 f"left the cell grid {self.cells.lo.round(4).tolist()}..{self.cells.hi.round(4).tolist()} "
                 f"(e.g. id {pid} at {np.round(x, 4).tolist()}); they are kept, frozen, as "
                 f"'escaped' ({self.escaped} in all)")

    # -- state access (for probes, rendering and output; copies to numpy) ---------------------
    def state(self) -> State:
        """The particle state now, copied to numpy (in the solver's cell order)."""
        n = self.f.n[None]
        return State(**read_state(self.f), surface=read_first(self.f.surface, n), t=self.t,
                     step=self.step_count)

    def pressure_state(self) -> dict:
        """Positions, pressures, kinds and surface flags (what a pressure probe reads after
        every step): four of :meth:`state`'s nine host reads."""
        n = self.f.n[None]
        out = {k: read_first(getattr(self.f.state, k), n) for k in ("x", "p", "kind")}
        out["surface"] = read_first(self.f.surface, n)
        return out

    def counts(self) -> dict:
        """Particle counts: fluid (still in the flow), escaped, merged, filled (new points in
        merged points' slots), wall and dummy."""
        P = self.particles
        fluid = P.count(FLUID)
        return {"fluid": fluid - self.escaped - self.merged + self.filled,
                "escaped": self.escaped, "too_fast": self.too_fast, "merged": self.merged,
                "filled": self.filled, "wall": P.count(WALL),
                "dummy": P.n - fluid - P.count(WALL)}
