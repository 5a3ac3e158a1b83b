"""One time step n -> n+1 of the projection method (paper Fig. 1, docs/method.md §1), as named
sub-steps in the paper's order:

  1. walls to t^{n+1}, fluid moved by Eq. 3 with the penetration guard;
  2. neighbour search at the new positions (the particles are reordered into cell order), and
     fluid points closer than the merge distance merged (docs/method.md §1.12);
  3. free surface (Eqs. 28-29) and wet/dry walls, then the MLS stencils; a point whose Poisson
     row is not well posed is merged into its nearest neighbour and the three are rebuilt
     where the merge changed them;
  4. intermediate velocity (Eq. 4);
  5. pressure rows (Eq. 7, Eq. 9 at walls) and BiCGSTAB, warm-started from p^n;
  6. projection (Eq. 5), then the point-cloud guards and corrections, and new points in the
     holes of the cloud (docs/method.md §1.12).

A :class:`TimeStep` belongs to one simulation (a test may replace one of its sub-steps); the
kernels it calls are a shared :class:`~.pool.KernelSet`.  Each phase clock waits for the
device first, so on a GPU a phase is charged with its own kernels.
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import taichi as ti

from ..constants import (D_BALLISTIC, D_DRY, D_FALLBACK, D_FALLBACK_INTERIOR,
                         D_FAST, D_FAST_AT, D_FAST_SPEED, D_FREE_RATE, D_ILL_POSED_LEFT,
                         D_MIN_GAP, D_NAN, D_NINTERIOR, D_NSUM, D_PENETRATION, D_SHIFT_MAX,
                         D_SURFACE, D_UMAX, D_UMAX_HELD, FLUID, MODES, N_DIAG)
from .fields import read_first
from .params import Parameters
from .ppe import SolveResult
from .pool import KernelSet

ILL_POSED_PASSES = 2    # repairs of ill-posed rows a step
PHASES = ("advect", "neighbours", "stencils", "ppe", "project")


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
    nan: int = 0
    retries: int = 0
    escaped: int = 0
    fallback_interior: int = 0   # of the fallback, those not on the free surface (p = 0 there)
    merged: int = 0        # fluid points merged into a neighbour in this step
    filled: int = 0        # new fluid points put into holes in this step
    unfilled: int = 0      # holes left for want of a free slot
    ill_posed: int = 0     # interior rows found not well posed (then merged away)
    ill_posed_left: int = 0  # rows still not well posed after the merges (ROW_EXTRAPOLATED)
    min_gap: float = 0.0   # smallest distance between two fluid points at the stencils, m
    min_gap_dx: float = 0.0  # the same in dx
    fast: int = 0          # fluid faster than solver.max_speed, removed in this step
    fast_id: int = -1
    fast_speed: float = 0.0
    umax_held: float = 0.0  # max speed of fluid with a stencil
    free_rate: float = 0.0  # max speed / allowed move of a ballistic particle (1/s)
    timings: dict = field(default_factory=dict)

    def record(self) -> dict:
        return {"step": self.step, "t": self.t, "dt": self.dt, "ppe_iterations": self.ppe.iterations,
                "ppe_residual": self.ppe.residual, "ppe_converged": self.ppe.converged,
                "surface": self.surface, "fallback": self.fallback,
                "fallback_interior": self.fallback_interior, "ballistic": self.ballistic,
                "dry_walls": self.dry_walls, "penetration": self.penetration, "umax": self.umax,
                "mean_interior_n_over_n0": self.mean_n_ratio, "shift_max": self.shift_max,
                "merged": self.merged, "filled": self.filled, "unfilled": self.unfilled,
                "ill_posed": self.ill_posed,
                "ill_posed_left": self.ill_posed_left,
                "min_gap_dx": self.min_gap_dx, "retries": self.retries,
                "escaped": self.escaped,
                "too_fast": self.fast}


class TimeStep:
    def __init__(self, kernels: KernelSet, params: Parameters, bodies, solver, log=print):
        """``bodies``: the moving solids (:class:`~taichi_fpm.setup.BodyMotions`);
        ``solver``: the scene's ``solver`` section (tolerance, iteration cap, checks)."""
        self.k, self.p, self.bodies, self.solver, self.log = kernels, params, bodies, solver, log
        self.timings = {k: 0.0 for k in PHASES}
        self.merged = 0       # points merged in the last attempt
        self.ill_posed = 0    # interior rows found ill posed in the last attempt
        self.filled = self.unfilled = 0   # holes filled / left in the last attempt

    @contextmanager
    def phase(self, name: str):
        ti.sync()
        t0 = time.perf_counter()
        yield
        ti.sync()
        self.timings[name] += time.perf_counter() - t0

    # -- the sub-steps, in order ----------------------------------------------------------------
    def move_walls(self, t0: float, t1: float) -> None:
        """Moving solids to t1 first: the fluid is guarded against the walls at t^{n+1}."""
        if self.bodies:
            self.k.walls.set_bodies(self.bodies, t0, t1)
            self.k.walls.move()

    def advect(self, dt: float) -> None:
        self.k.cloud.advect(dt)

    def find_neighbours(self) -> int:
        """Cell lists and neighbour lists; the number of fluid particles that left the grid."""
        return self.k.cells.update(self.p.h0)

    def merge_points(self) -> int:
        """Merge fluid points that came closer than ``discretisation.merge`` (docs/method.md
        §1.12); the number merged.  Also measures the smallest gap between fluid points."""
        return self.k.cloud.merge_close(self.k.cells, self.p.h0)

    def detect_surface(self) -> None:
        self.k.surface.detect(self.p.cones)

    def build_stencils(self) -> None:
        self.k.stencils.build(self.p.mode == MODES["full"])

    def repair_ill_posed(self) -> tuple:
        """Interior points whose Laplacian row is not well posed are merged into their nearest
        fluid neighbour, and the lists, surface and stencils are built again (docs/method.md
        §1.12); at most ILL_POSED_PASSES times, each rebuild checked again: a merge can make
        a neighbour's row ill posed, or turn a surface point into an interior one with such a
        row.  What the last check still finds is marked (``Fields.partner`` >= 0) for the
        pressure rows.  Returns (ill-posed rows found first, points merged)."""
        found, merged = 0, 0
        for attempt in range(ILL_POSED_PASSES + 1):
            n = self.k.cloud.ill_posed_partners()
            if attempt == 0:
                found = n
            if n == 0 or attempt == ILL_POSED_PASSES:
                break
            m = self.k.cloud.merge_ill_posed()
            if m == 0:
                break
            merged += m
            self.rebuild_after_merges()
        return found, merged

    def rebuild_after_merges(self) -> None:
        """Lists, surface and stencils again after merges: only where the merges changed
        their inputs, unless a merged point left its cell (then all of them, reordered)."""
        if self.k.cells.refresh(self.p.h0):
            self.k.surface.detect_near_merges(self.p.cones)
            self.k.stencils.build(self.p.mode == MODES["full"], local=True)
        else:
            self.detect_surface()
            self.build_stencils()

    def intermediate_velocity(self, dt: float) -> None:
        self.k.velocity.intermediate_velocity(dt)

    def pressure_rows(self, dt: float) -> None:
        self.k.rows.right_sides(dt)
        self.k.rows.assemble()

    def solve_pressure(self) -> SolveResult:
        s, mg = self.solver, None
        if s.preconditioner == "multigrid":
            mg = self.k.multigrid
            mg.setup()
        return self.k.bicgstab.solve(s.tolerance, s.max_iterations, precond=mg)

    def project(self, dt: float) -> None:
        self.k.projection.project(dt)

    def correct_cloud(self, dt: float) -> None:
        """The speed guard, then shifting and the velocity filter."""
        c, p = self.k.cloud, self.p
        c.speeds()
        if p.shifting:
            c.shift(dt)
        if p.velocity_filter > 0:
            c.smooth_velocity()

    def fill_holes(self) -> tuple:
        """New points in the holes of the cloud (docs/method.md §1.12): (put in, left for
        want of a free slot)."""
        return self.k.holes.fill()

    # -- one attempt ------------------------------------------------------------------------------
    def __call__(self, t: float, dt: float):
        """Sub-steps 1-6 from the state at t.  Returns (solve result, fluid particles that
        left the grid); a neighbour-search error propagates (the caller reports it)."""
        self.k.cells.begin_step()
        with self.phase("advect"):
            self.move_walls(t, t + dt)
            self.advect(dt)
        with self.phase("neighbours"):
            self.find_neighbours()
            self.merged = self.merge_points()
        with self.phase("stencils"):
            self.detect_surface()
            self.build_stencils()
            self.ill_posed, repaired = self.repair_ill_posed()
            self.merged += repaired
        with self.phase("ppe"):
            self.intermediate_velocity(dt)
            self.pressure_rows(dt)
            res = self.solve_pressure()
        with self.phase("project"):
            self.project(dt)
            self.correct_cloud(dt)
            self.filled, self.unfilled = self.fill_holes()
        return res, self.k.cells.escaped      # every update's, the rebuilds' too

    def info(self, step: int, t: float, dt: float, res: SolveResult) -> StepInfo:
        """What the step's diagnostics say (one read of the diagnostics field)."""
        diag = read_first(self.k.f.diag, N_DIAG)
        info = StepInfo(step=step, t=t, dt=dt, ppe=res, umax=float(diag[D_UMAX]),
                        surface=int(diag[D_SURFACE]), fallback=int(diag[D_FALLBACK]),
                        ballistic=int(diag[D_BALLISTIC]), dry_walls=int(diag[D_DRY]),
                        penetration=int(diag[D_PENETRATION]),
                        mean_n_ratio=float(diag[D_NSUM] / max(diag[D_NINTERIOR], 1) / self.p.n0),
                        shift_max=float(diag[D_SHIFT_MAX]),
                        nan=int(diag[D_NAN]),
                        merged=self.merged, filled=self.filled, unfilled=self.unfilled,
                        ill_posed=self.ill_posed,
                        min_gap=float(diag[D_MIN_GAP]),
                        fallback_interior=int(diag[D_FALLBACK_INTERIOR]),
                        ill_posed_left=int(diag[D_ILL_POSED_LEFT]))
        info.min_gap_dx = info.min_gap / self.p.dx
        info.umax_held, info.free_rate = float(diag[D_UMAX_HELD]), float(diag[D_FREE_RATE])
        if self.p.speed_limit > 0 and diag[D_FAST]:
            info.fast, info.fast_id = int(diag[D_FAST]), int(diag[D_FAST_AT])
            info.fast_speed = float(diag[D_FAST_SPEED])
        return info
