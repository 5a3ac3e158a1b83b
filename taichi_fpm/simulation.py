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
from .fields import FLUID, WALL, Fields, default_capacity, load_state, read_state
from .geometry import Geometry, Particles, build_particles, dummy_layer_count
from .mls import Stencils
from .neighbours import CellList, cells_for_box
from .ppe import PressureRows
from .projection import (D_BALLISTIC, D_DRY, D_FALLBACK, D_NAN, D_NAN_AT, D_NINTERIOR,
                         D_NSUM, D_PENETRATION, D_SHIFT_MAX, D_SURFACE, D_UMAX, D_COLLISIONS,
                         Projection)
from .scene import Scene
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
    timings: dict = field(default_factory=dict)

    def record(self) -> dict:
        return {"step": self.step, "t": self.t, "dt": self.dt, "ppe_iterations": self.ppe.iterations,
                "ppe_residual": self.ppe.residual, "ppe_converged": self.ppe.converged,
                "surface": self.surface, "fallback": self.fallback, "ballistic": self.ballistic,
                "dry_walls": self.dry_walls, "penetration": self.penetration, "umax": self.umax,
                "mean_interior_n_over_n0": self.mean_n_ratio, "shift_max": self.shift_max,
                "collisions": self.collisions}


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
        load_state(self.f, P.x, P.kind, P.normal, anchor=P.anchor)
        self._set_geometry()
        self.f.set_parameters(self.h0, d.weight, d.derivatives)
        # grid: the container with its dummy layers, plus headroom above an open top for
        # spray (a droplet leaving a run-up jet at 4 m/s rises 0.8 m); beyond it is an error
        depth = (dummy_layer_count(scene) + 2) * self.dx
        lo = self.geometry.lo - depth
        hi = self.geometry.hi + depth
        if s.container.open_top:
            hi[-1] += 3.0 * (self.geometry.hi - self.geometry.lo)[-1]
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
                               fs.cone_directions)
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
        self._ppe_failures = 0

    def _set_geometry(self):
        f, geo = self.f, self.geometry
        f.box_lo[0], f.box_hi[0] = geo.lo.tolist(), geo.hi.tolist()
        for b, (lo, hi) in enumerate(geo.obstacles, start=1):
            f.box_lo[b], f.box_hi[b] = lo.tolist(), hi.tolist()
        f.n_obstacles[None] = len(geo.obstacles)
        f.open_top[None] = int(geo.open_top)

    # -- time step size (Eqs. 30-31) ----------------------------------------------------------
    def next_dt(self, umax: float) -> float:
        tm = self.scene.time
        dt = tm.dt_max
        if umax > 0:
            dt = min(dt, tm.cfl * self.h0 / umax)
        gmag = float(np.linalg.norm(self.g))
        if gmag > 0:
            dt = min(dt, tm.force_factor * math.sqrt(self.h0 / gmag))
        return dt

    def initial_dt(self) -> float:
        return self.next_dt(0.0)

    # -- one step ---------------------------------------------------------------------------
    def step(self, dt: float = None) -> StepInfo:
        dt = self.dt if dt is None else dt
        sc, f = self.scene, self.f
        clock = _time.perf_counter
        t0 = clock()
        self.proj.advect(dt, sc.discretisation.wall_guard * self.dx)
        t1 = clock()
        try:
            self.cells.update(self.h0)
        except RuntimeError as e:
            raise SimulationError(f"step {self.step_count + 1}, t = {self.t + dt:.5f} s: {e}") from None
        t2 = clock()
        self.surface.detect()
        self.stencils.build()
        t3 = clock()
        self.proj.intermediate_velocity(dt, self.nu, self._g3)
        self.proj.pressure_rows(dt, self.rho, self._g3, sc.free_surface.min_support,
                                int(sc.discretisation.wall_pressure == "extrapolated"))
        self.rows.assemble()
        res = self.solver.solve(sc.solver.tolerance, sc.solver.max_iterations,
                                sc.solver.check_every)
        t4 = clock()
        self.proj.project(dt, self.rho, self._g3, int(sc.solver.clamp_negative),
                          sc.free_surface.min_support)
        if sc.shifting.enabled:
            umax_now = self.f.diag[D_UMAX]
            self.proj.shift(sc.shifting.coefficient, umax_now * dt, sc.shifting.limit * self.dx,
                            self.dx, sc.discretisation.wall_guard * self.dx)
        if sc.shifting.velocity_filter > 0:
            self.proj.smooth_velocity(sc.shifting.velocity_filter)
        if sc.discretisation.collision > 0:
            self.proj.collide(sc.discretisation.collision * self.dx, 0.2,
                              sc.discretisation.wall_guard * self.dx)
        t5 = clock()
        for k, a, b in zip(PHASES, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5)):
            self.timings[k] += b - a
        diag = f.diag.to_numpy()
        self.t += dt
        self.step_count += 1
        info = StepInfo(step=self.step_count, t=self.t, dt=dt, ppe=res, umax=float(diag[D_UMAX]),
                        surface=int(diag[D_SURFACE]), fallback=int(diag[D_FALLBACK]),
                        ballistic=int(diag[D_BALLISTIC]), dry_walls=int(diag[D_DRY]),
                        penetration=int(diag[D_PENETRATION]),
                        mean_n_ratio=float(diag[D_NSUM] / max(diag[D_NINTERIOR], 1) / self.n0),
                        shift_max=float(diag[D_SHIFT_MAX]),
                        collisions=int(diag[D_COLLISIONS]) // 2)
        if diag[D_NAN] > 0:
            raise SimulationError(
                f"step {self.step_count}, t = {self.t:.5f} s: {int(diag[D_NAN])} particle(s) "
                f"got a non-finite velocity (e.g. particle id {int(diag[D_NAN_AT])}); "
                f"PPE: {res.describe()}")
        if not res.converged:
            self._ppe_failures += 1
            if self._ppe_failures >= 5:
                raise SimulationError(f"step {self.step_count}, t = {self.t:.5f} s: the pressure "
                                      f"solve failed 5 steps in a row ({res.describe()})")
        else:
            self._ppe_failures = 0
        self.dt = self.next_dt(info.umax)
        if self.dt < sc.time.dt_min:
            raise SimulationError(f"step {self.step_count}, t = {self.t:.5f} s: dt = {self.dt:.3e} s "
                                  f"fell below time.dt_min (max speed {info.umax:.3g} m/s): "
                                  f"the run is diverging")
        return info

    # -- state access (for probes, rendering and output; copies to numpy) ---------------------
    def state(self) -> dict:
        s = read_state(self.f)
        n = self.f.n[None]
        s["surface"] = self.f.surface.to_numpy()[:n]
        return s

    def counts(self) -> dict:
        P = self.particles
        return {"fluid": P.count(FLUID), "wall": P.count(WALL), "dummy": P.n - P.count(FLUID) - P.count(WALL)}
