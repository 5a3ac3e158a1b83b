"""Compiled kernel sets, reused across simulations.

Taichi compiles the kernels of every new ``@ti.data_oriented`` object again (about a second
for the unrolled MLS kernels, several in 3D).  A :class:`KernelSet` is one set of fields with
every kernel object over them; a simulation takes a free set that fits it (same dimension
and neighbour-list width, enough particle capacity and grid cells) and gives it back when it
is garbage-collected or closed, so a process that builds many simulations compiles each
kernel once.  Fields are sized for a capacity and used for ``n`` particles: results do not
depend on the capacity.
"""
from __future__ import annotations

import gc
import weakref
from dataclasses import dataclass, field

from . import backend
from .cloud import PointCloud
from .fields import Fields
from .holes import HoleFilling
from .neighbours import CellList
from .ppe import BiCGSTAB, CellMultigrid, PressureRows
from .projection import Projection
from .stencils import Stencils
from .surface import SurfaceDetector
from .velocity import IntermediateVelocity
from .walls import Walls


@dataclass(eq=False)
class KernelSet:
    f: Fields
    cells: CellList
    stencils: Stencils
    surface: SurfaceDetector
    walls: Walls
    cloud: PointCloud
    holes: HoleFilling
    velocity: IntermediateVelocity
    rows: PressureRows
    bicgstab: BiCGSTAB
    multigrid: CellMultigrid
    projection: Projection
    owner: object = field(default=None, repr=False)   # weakref to the simulation using it
    loops: str = "parallel"    # how its kernels run their loops on the CPU (backend.loops)

    @classmethod
    def create(cls, dim: int, capacity: int, max_neighbours: int, max_cells: int) -> "KernelSet":
        f = Fields(dim, capacity, max_neighbours, max_cells)
        return cls(f=f, cells=CellList(f), stencils=Stencils(f), surface=SurfaceDetector(f),
                   walls=Walls(f), cloud=PointCloud(f), holes=HoleFilling(f),
                   velocity=IntermediateVelocity(f),
                   rows=PressureRows(f), bicgstab=BiCGSTAB(f), multigrid=CellMultigrid(f),
                   projection=Projection(f), loops=backend.loops())

    def fits(self, dim: int, capacity: int, max_neighbours: int, max_cells: int) -> bool:
        return (self.f.dim == dim and self.f.max_neighbours == max_neighbours
                and self.loops == backend.loops()
                and self.f.capacity >= capacity and self.f.max_cells >= max_cells)

    @property
    def free(self) -> bool:
        return self.owner is None or self.owner() is None


_sets: list[KernelSet] = []
_reserve: dict[int, tuple[int, int]] = {}


def reserve(dim: int, particles: int, cells: int) -> None:
    """Size every new kernel set of dimension ``dim`` for at least ``particles`` and ``cells``,
    so that later, larger simulations still fit it (the test suite sets this)."""
    _reserve[dim] = (particles, cells)


def acquire(owner, dim: int, capacity: int, max_neighbours: int, max_cells: int) -> KernelSet:
    """A free kernel set that fits, now owned by ``owner`` (held by a weak reference)."""
    for attempt in range(2):
        for s in _sets:
            if s.free and s.fits(dim, capacity, max_neighbours, max_cells):
                s.owner = weakref.ref(owner)
                return s
        if attempt == 0 and any(not s.free for s in _sets):
            gc.collect()       # an owner kept alive only by a reference cycle
    least = _reserve.get(dim, (0, 0))
    s = KernelSet.create(dim, max(capacity, least[0]), max_neighbours, max(max_cells, least[1]))
    s.owner = weakref.ref(owner)
    _sets.append(s)
    return s


def release(kernels: KernelSet) -> None:
    kernels.owner = None
