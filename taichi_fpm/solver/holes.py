"""Filling holes in the point cloud (docs/method.md §1.12), the counterpart of merging.

FPM's points carry no mass, so where the water has pulled its points apart a new point may be
put, as FPM codes do.  After the projection and the cloud's corrections, each interior fluid
point i (a quadratic fit, not on the free surface) looks at the place c one dx away from it
down its kernel sum's gradient (Eq. 28's sum is lowest towards a hole).  c is a hole if

  - no fluid or wall point is closer to it than ``discretisation.fill`` x dx (its emptiness),
  - it is inside the water: in every lattice direction (2D: the 8 of the square; 3D: the 6
    axes and 8 main diagonals of the cube) a fluid or wall point of i's list lies inside a
    cone about it, so that the free surface and spray are never filled,
  - and it is no closer to a wall than the penetration guard.

A proposal goes ahead unless a neighbour proposed a
place closer than the fill distance to it with a larger emptiness (the lower index on a tie),
so one point goes into each hole a step, in parallel without races.  The new point takes a
free slot (a merged point's; ranks by per-block counts, so the same on every backend and
thread count), and its velocity and pressure from the proposer's MLS gradient, u(c) = u_i +
(c - x_i).grad u_i: exact for a linear field, as the shifting's Taylor fix.  With no free slot
left the hole stays, and is counted (``unfilled``).
"""
import itertools
import math

import numpy as np
import taichi as ti

from ..constants import FLUID, MERGED, STENCIL_QUADRATIC, WALL
from .fields import Fields
from .stencils import ballistic
from .walls import wall_distance


def fill_directions(dim: int):
    """Unit lattice directions of the inside test, and the cosine of the half-angle of the
    cone about each that it looks into (the cones cover every direction: 22.5 deg is half the
    angle between the square's 8 directions; in 3D a direction is at most 35.3 deg from one
    of the cube's 14)."""
    out = []
    for o in itertools.product((-1, 0, 1), repeat=dim):
        nz = sum(1 for c in o if c)
        if nz == 1 or nz == dim:       # axes and main diagonals
            out.append(tuple(c / math.sqrt(nz) for c in o))
    cone = math.cos(math.radians(22.5 if dim == 2 else 40.0))
    return out, cone


@ti.data_oriented
class HoleFilling:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim
        dirs, self.cone = fill_directions(self.dim)
        self.ndir = len(dirs)
        self.dirs = ti.Vector.field(self.dim, float, shape=self.ndir)
        self.dirs.from_numpy(np.array(dirs))

    @ti.func
    def interior(self, i) -> ti.i32:
        return self.f.state[i].kind == FLUID and self.f.stencil[i] == STENCIL_QUADRATIC and \
            not self.f.surface[i] and not ballistic(self.f, i)

    @ti.func
    def emptiness(self, i, c):
        """Distance from the place c to the nearest fluid or wall point in i's list."""
        e2 = 1e30
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            kj = self.f.state[j].kind
            if kj == FLUID or kj == WALL:
                e2 = ti.min(e2, (self.f.state[j].x - c).norm_sqr())
        return ti.sqrt(e2)

    @ti.func
    def surrounded(self, i, c) -> ti.i32:
        """In every lattice direction from c a fluid or wall point of i's list, in the cone
        about that direction."""
        seen = 0
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            kj = self.f.state[j].kind
            r = self.f.state[j].x - c
            d = r.norm()
            if (kj == FLUID or kj == WALL) and d > 0.0:
                for a in range(self.ndir):
                    if r.dot(self.dirs[a]) >= self.cone * d:
                        seen |= 1 << a
        return seen == (1 << self.ndir) - 1

    @ti.kernel
    def propose(self):
        """Each interior fluid point's hole one dx down its kernel sum's gradient (grad_n,
        this step's): ``fill_at``, its emptiness ``fill_gap`` (0: none)."""
        fill, dx = self.f.prm[None].fill, self.f.prm[None].dx
        guard = self.f.prm[None].guard
        for i in range(self.f.n[None]):
            gap, at = 0.0, self.f.state[i].x
            g = self.f.grad_n[i]
            if fill > 0.0 and self.interior(i) and g.norm() > 0.0:
                c = self.f.state[i].x - dx * g / g.norm()
                e = self.emptiness(i, c)
                if e >= fill:
                    d, nrm, b = wall_distance(self.f, c)
                    if d >= guard and self.surrounded(i, c):
                        gap, at = e, c
            self.f.fill_gap[i] = gap
            self.f.fill_at[i] = at

    @ti.func
    def goes_ahead(self, i) -> ti.i32:
        """i's proposal is not overruled by an emptier one (or an equal one of a lower
        index) closer to it than the fill distance."""
        ok = self.f.fill_gap[i] > 0.0
        if ok:
            fill, gi, ci = self.f.prm[None].fill, self.f.fill_gap[i], self.f.fill_at[i]
            for k in range(1, self.f.nnbr[i]):
                j = self.f.nbr[i, k]
                gj = self.f.fill_gap[j]
                if gj > 0.0 and (self.f.fill_at[j] - ci).norm() < fill and \
                        (gj > gi or (gj == gi and j < i)):
                    ok = False
        return ok

    @ti.kernel
    def insert(self) -> ti.i32:
        """Rank the proposals that go ahead and the free slots (per-block counts, then a scan
        of the block totals), and put the r-th new point into the r-th free slot.  Returns
        the proposals that went ahead; ``count`` the points put in."""
        B = ti.static(self.f.block)
        n = self.f.n[None]
        nb = (n + B - 1) // B
        for i in range(n):
            self.f.fill_rank[i] = -1
            if self.goes_ahead(i):
                self.f.fill_rank[i] = 0
        for b in range(nb):
            go, nfree = 0, 0
            for i in range(b * B, ti.min((b + 1) * B, n)):
                go += self.f.fill_rank[i] == 0
                nfree += self.f.state[i].kind == MERGED
            self.f.fill_blocks[b, 0] = go
            self.f.fill_blocks[b, 1] = nfree
        ti.loop_config(serialize=True)
        for _ in range(1):
            go, nfree = 0, 0
            for b in range(nb):
                g, m = self.f.fill_blocks[b, 0], self.f.fill_blocks[b, 1]
                self.f.fill_blocks[b, 0], self.f.fill_blocks[b, 1] = go, nfree
                go += g
                nfree += m
            self.f.fill_blocks[nb, 0], self.f.fill_blocks[nb, 1] = go, nfree
        for b in range(nb):
            go, nfree = self.f.fill_blocks[b, 0], self.f.fill_blocks[b, 1]
            for i in range(b * B, ti.min((b + 1) * B, n)):
                if self.f.fill_rank[i] == 0:
                    self.f.fill_rank[i] = go
                    go += 1
                if self.f.state[i].kind == MERGED:
                    self.f.free_slot[nfree] = i
                    nfree += 1
        total_free = self.f.fill_blocks[nb, 1]
        self.f.count[None] = 0
        for i in range(n):
            r = self.f.fill_rank[i]
            if r >= 0 and r < total_free:
                self.put(i, self.f.free_slot[r])
                ti.atomic_add(self.f.count[None], 1)
        return self.f.fill_blocks[nb, 0]

    @ti.func
    def put(self, i, s):
        """The new point in slot s at i's proposed place, u and p by i's MLS gradient."""
        c = self.f.fill_at[i]
        dr = c - self.f.state[i].x
        v, p = self.f.state[i].v, self.f.state[i].p
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            w = dr.dot(self.f.c_grad[i, k])
            v += w * self.f.state[j].v
            p += w * self.f.state[j].p
        self.f.state[s].x = c
        self.f.state[s].v = v
        self.f.state[s].p = p
        self.f.state[s].kind = FLUID
        self.f.state[s].normal = ti.Vector.zero(float, self.dim)
        self.f.state[s].anchor = -1
        self.f.state[s].body = -1

    def fill(self) -> tuple:
        """One pass: (points put in, holes left for want of a free slot)."""
        self.propose()
        went = self.insert()
        put = self.f.count[None]
        return put, went - put
