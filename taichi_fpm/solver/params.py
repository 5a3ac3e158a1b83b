"""The scene values the time step needs, packed once per simulation.

:class:`Parameters` is built from a scene (lengths already multiplied by dx, codes for the
choices), and :meth:`Parameters.kernel_values` is what goes into the fields' parameter struct
(``Fields.prm``), which every kernel reads instead of taking loose scene values each step.
The only kernel arguments left are the step's dt and a pass number.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..constants import MODES, WEIGHTS
from ..scene import Scene

@dataclass(frozen=True)
class Parameters:
    dim: int
    dx: float
    h0: float
    rho: float
    nu: float                  # kinematic viscosity mu / rho
    g: tuple                   # body force, dim components
    # MLS stencils (docs/method.md §2)
    weight: int                # WEIGHTS code
    mode: int                  # MODES code
    pivot: float               # relative Cholesky pivot below which a fit is singular
    min_quadratic: int         # points a quadratic fit needs
    wall_linear: int           # wall rows take a linear fit
    # free surface (docs/method.md §4); n0 is the lattice kernel sum
    n0: float
    beta: float
    sparse: float
    asymmetry: float
    cone: float                # cos of the empty cone's half-angle; -2 = no cone test
    # walls and the PPE (docs/method.md §1, §3)
    guard: float               # penetration guard distance, m
    slip: int                  # walls carry the fluid's tangential velocity in div u~
    extrapolate: int           # wall rows: extrapolated pressure (1) or Neumann (0)
    # point cloud (docs/method.md §5)
    speed_limit: float         # fluid faster than this leaves the flow (0 = never)
    cfl_h0: float              # time.cfl h0: the smallest allowed move of a ballistic particle
    cfl_ballistic: float
    shifting: int              # particle shifting on
    shift_coefficient: float
    shift_limit: float         # largest shift a step, m
    velocity_filter: float
    merge: float               # fluid points closer than this are merged, m (0 = never)

    @property
    def cones(self) -> bool:
        return self.cone > -2.0

    @classmethod
    def from_scene(cls, scene: Scene, n0: float, speed_limit: float,
                   precision: str) -> "Parameters":
        d, fs, sh = scene.discretisation, scene.free_surface, scene.shifting
        nb = 6 if scene.dimension == 2 else 10
        pivot = d.pivot_tolerance if d.pivot_tolerance > 0 else (
            1e-6 if precision == "f64" else 1e-4)
        return cls(
            dim=scene.dimension, dx=d.dx, h0=scene.h0, rho=scene.material.density,
            nu=scene.material.viscosity / scene.material.density,
            g=tuple(float(v) for v in scene.gravity),
            weight=WEIGHTS[d.weight], mode=MODES[d.derivatives], pivot=pivot,
            min_quadratic=int(math.ceil(d.quadratic_margin * nb)),
            wall_linear=int(d.wall_basis == "linear"),
            n0=n0, beta=fs.beta, sparse=fs.sparse, asymmetry=fs.asymmetry,
            cone=math.cos(math.radians(fs.cone_angle)) if fs.cone_angle > 0 else -2.0,
            guard=d.wall_guard * d.dx, slip=int(d.wall_slip),
            extrapolate=int(d.wall_pressure == "extrapolated"),
            speed_limit=speed_limit, cfl_h0=scene.time.cfl * scene.h0,
            cfl_ballistic=scene.time.cfl_ballistic,
            shifting=int(sh.enabled), shift_coefficient=sh.coefficient,
            shift_limit=sh.limit * d.dx,
            velocity_filter=sh.velocity_filter, merge=d.merge * d.dx)

    def kernel_values(self) -> dict:
        """The members of ``Fields.prm`` (every field but ``dim``)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "dim"}
        out["g"] = list(self.g)
        return out
