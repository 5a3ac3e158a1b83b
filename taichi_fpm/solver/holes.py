"""Filling holes in the point cloud (docs/method.md §1.12), the counterpart of merging.

FPM's points carry no mass, so where the flow has left a vacancy inside the water a new point
may be put, as FPM codes do.  After the projection and the cloud's corrections, each interior
fluid point i (a quadratic fit, not on the free surface) whose kernel sum is short of the
lattice's (n_i < beta n0: a vacancy within h0 takes about a tenth of n0 in 2D) searches for
the emptiest place c near it:

  - the start is the emptiest of the places one dx away in the 3^d - 1 lattice directions;
  - then c climbs: it moves by dx/4, dx/8 and dx/16 along each axis, both ways, wherever
    that takes it farther from its nearest point (a vacancy's centre is where the points
    around it are equally far, not on any lattice direction from one of them).

c is a hole if
  - no fluid or wall point is closer to it than HOLE dx (its emptiness; 0.9 in 2D, and no
    filling in 3D, where a shaken lattice has places as empty as a vacancy: see HOLE),
  - it is inside the water: in every lattice direction (2D: the 8 of the square; 3D: the 6
    axes and 8 main diagonals of the cube) a fluid or wall point of i's list lies inside a
    cone about it, so that the free surface and spray are never filled,
  - and it is no closer to a wall than the penetration guard.

A proposal goes ahead unless a neighbour proposed a place closer than HOLE dx to it with a
larger emptiness (the lower index on a tie), so one point goes into each hole a step, in
parallel without races.  The new point takes a free slot (a merged point's; ranks by
per-block counts, so the same on every backend and thread count), and its velocity and
pressure from i's MLS gradient, u(c) = u_i + (c - x_i).grad u_i, the walls at their free-slip
velocity as in every derivative of u: exact for a linear field.  With no free slot left the
hole stays, and is counted (``unfilled``).
"""
import itertools
import math

import numpy as np
import taichi as ti

from ..constants import FLUID, MERGED, STENCIL_QUADRATIC, WALL
from .fields import Fields
from .stencils import ballistic
from .walls import set_slip_velocities, velocity_for_derivatives, wall_distance

#: a place farther than this fraction of dx from every fluid and wall point is a hole, by
#: dimension.  2D: a vacancy of a square lattice is 1 dx from its neighbours, the square's
#: centre 0.71 dx; shaken by +-0.2 dx, no place of the lattice is farther than 0.85 dx from
#: it (0.91-0.92 dx stretched by 5-10 %, on under 1e-4 of its area); 0.9 is also above the
#: largest merge distance.  3D: the cube's centre is 0.87 dx from its corners, and a lattice
#: shaken by +-0.2 dx has places 0.93 dx from every point (0.95-0.99 dx stretched by 5-10 %),
#: as far as a vacancy's centre: the distance cannot tell a hole, and a 3D run filled every
#: merged slot at once and left thousands of such places (docs/solver-notes.md, thirteenth
#: session).  So no filling in 3D (None) until a test can tell.
HOLE = {2: 0.9, 3: None}
#: the climb's moves, in dx
CLIMB = (0.25, 0.125, 0.0625)


def lattice_directions(dim: int, diagonals_only_main: bool):
    """Unit lattice directions: all 3^d - 1, or (``diagonals_only_main``) the axes and the
    main diagonals."""
    out = []
    for o in itertools.product((-1, 0, 1), repeat=dim):
        nz = sum(1 for c in o if c)
        if nz and (not diagonals_only_main or nz == 1 or nz == dim):
            out.append(tuple(c / math.sqrt(nz) for c in o))
    return out


def inside_cone(dim: int) -> float:
    """The cosine of the half-angle of the inside test's cones.  They overlap (22.5 deg would
    just cover every direction in 2D, 35.3 deg in 3D), so that the centre of a vacancy of two
    points, whose rim has gaps of up to 27 deg as seen from it, counts as inside.  In 2D an
    empty sector wider than 105 deg always holds a whole cone, and a free surface leaves 180;
    in 3D an empty half-space holds whole cones too."""
    return math.cos(math.radians(30.0 if dim == 2 else 45.0))


@ti.data_oriented
class HoleFilling:
    def __init__(self, fields: Fields, hole: float | None = None):
        """``hole``: the hole size in dx, default HOLE of the dimension (None: no filling)."""
        self.f = fields
        self.dim = fields.dim
        self.hole = HOLE[self.dim] if hole is None else hole
        starts = lattice_directions(self.dim, False)
        inside = lattice_directions(self.dim, True)
        self.nstart, self.ninside = len(starts), len(inside)
        self.cone = inside_cone(self.dim)
        self.starts = ti.Vector.field(self.dim, float, shape=self.nstart)
        self.inside = ti.Vector.field(self.dim, float, shape=self.ninside)
        self.starts.from_numpy(np.array(starts))
        self.inside.from_numpy(np.array(inside))

    @ti.func
    def proposer(self, i) -> ti.i32:
        f = self.f
        return f.state[i].kind == FLUID and f.stencil[i] == STENCIL_QUADRATIC and \
            not f.surface[i] and not ballistic(f, i) and \
            f.nsum[i] < f.prm[None].beta * f.prm[None].n0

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
    def emptiest(self, i):
        """The emptiest place near i: the best lattice start one dx away, then the climb."""
        dx = self.f.prm[None].dx
        xi = self.f.state[i].x
        best, c = -1.0, xi
        for a in range(self.nstart):
            y = xi + dx * self.starts[a]
            e = self.emptiness(i, y)
            if e > best:
                best, c = e, y
        for s in ti.static(CLIMB):
            for a in ti.static(range(self.dim)):
                for sign in ti.static((-1.0, 1.0)):
                    y = c
                    y[a] += sign * s * dx
                    e = self.emptiness(i, y)
                    if e > best:
                        best, c = e, y
        return c, best

    @ti.func
    def surrounded(self, i, c) -> ti.i32:
        """In every inside direction from c a fluid or wall point of i's list, in the cone
        about that direction."""
        seen = 0
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            kj = self.f.state[j].kind
            r = self.f.state[j].x - c
            d = r.norm()
            if (kj == FLUID or kj == WALL) and d > 0.0:
                for a in range(self.ninside):
                    if r.dot(self.inside[a]) >= self.cone * d:
                        seen |= 1 << a
        return seen == (1 << self.ninside) - 1

    @ti.kernel
    def propose(self, size: float):
        """Each proposer's hole (one ``size`` dx from every point): ``fill_at``, its
        emptiness ``fill_gap`` (0: none)."""
        hole, guard = size * self.f.prm[None].dx, self.f.prm[None].guard
        for i in range(self.f.n[None]):
            gap, at = 0.0, self.f.state[i].x
            if self.proposer(i):
                c, e = self.emptiest(i)
                if e >= hole:
                    d, nrm, b = wall_distance(self.f, c)
                    if d >= guard and self.surrounded(i, c):
                        gap, at = e, c
            self.f.fill_gap[i] = gap
            self.f.fill_at[i] = at

    @ti.func
    def goes_ahead(self, i, hole) -> ti.i32:
        """i's proposal is not overruled by an emptier one (or an equal one of a lower
        index) closer to it than ``hole`` (m)."""
        ok = self.f.fill_gap[i] > 0.0
        if ok:
            gi, ci = self.f.fill_gap[i], self.f.fill_at[i]
            for k in range(1, self.f.nnbr[i]):
                j = self.f.nbr[i, k]
                gj = self.f.fill_gap[j]
                if gj > 0.0 and (self.f.fill_at[j] - ci).norm() < hole and \
                        (gj > gi or (gj == gi and j < i)):
                    ok = False
        return ok

    @ti.kernel
    def rank(self, size: float) -> ti.i32:
        """Rank the proposals that go ahead and the free slots (per-block counts, then a short
        serial scan of the block totals, as the cell list's): the r-th new point is to go into
        the r-th free slot.  Returns the proposals that went ahead; the free slots' total is
        left in ``fill_blocks[nb, 1]``."""
        B = ti.static(self.f.block)
        n = self.f.n[None]
        nb = (n + B - 1) // B
        for i in range(n):
            self.f.fill_rank[i] = -1
            if self.goes_ahead(i, size * self.f.prm[None].dx):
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
        return self.f.fill_blocks[nb, 0]

    @ti.kernel
    def place(self) -> ti.i32:
        """Put the ranked proposals into their free slots; the number put in."""
        n = self.f.n[None]
        nb = (n + self.f.block - 1) // self.f.block
        total_free = self.f.fill_blocks[nb, 1]
        set_slip_velocities(self.f, True)
        for i in range(n):
            r = self.f.fill_rank[i]
            if r >= 0 and r < total_free:
                self.put(i, self.f.free_slot[r])
        return ti.min(self.f.fill_blocks[nb, 0], total_free)

    @ti.func
    def put(self, i, s):
        """The new point in slot s at i's proposed place, u and p by i's MLS gradient."""
        c = self.f.fill_at[i]
        dr = c - self.f.state[i].x
        v, p = self.f.state[i].v, self.f.state[i].p
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            w = dr.dot(self.f.c_grad[i, k])
            v += w * velocity_for_derivatives(self.f, j)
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
        if self.hole is None:
            return 0, 0
        self.propose(self.hole)
        went = self.rank(self.hole)
        put = self.place() if went else 0     # most steps propose nothing: no wall pass
        return put, went - put
