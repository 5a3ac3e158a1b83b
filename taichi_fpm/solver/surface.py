"""Free-surface detection (Eqs. 28-29) and the wet/dry state of wall particles.

n_i = sum_j w(|r_i - r_j| / h0) over all neighbours (fluid, wall and dummy, the particle
itself included).  The paper's test n_i < beta n0 alone flags interior particles once the
cloud is disordered (docs/method.md §4), so a particle is free surface when

    n_i < sparse n0                                     (clearly thin: sheets, drops), or
    n_i < beta n0  and  |sum_j w_ij (r_j - r_i)| / (h0 sum_j w_ij) > asymmetry,   or
    (fluid only) the cone of half-angle ``cone_angle`` around -m, m = sum_j w_ij (r_j - r_i),
    holds no counted neighbour within h0: the particle faces empty space (a film on a wall).

A wall particle that fails the same test, or whose fluid neighbours fill less than half of
the fluid's side of its support, is dry: it drops out of the PPE and of every stencil
(docs/method.md §3.3).
"""
import taichi as ti

from ..constants import (CHANGED_ACTIVE, DUMMY, FLUID, REDO_LIST, REDO_STENCIL,
                         REDO_SUMS, REDO_WAS_SURFACE, WALL)
from .fields import Fields
from .rigid import to_box_frame
from .weights import weight_slopes


#: a wall is wet while its fluid neighbours' kernel sum is at least this share of what the
#: solid leaves of n0 (n0 less the walls', dummies' and its own weights): a half-filled side
WET_SHARE = 0.5


@ti.data_oriented
class SurfaceDetector:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim

    @ti.func
    def counts(self, i, j) -> ti.i32:
        """Does j count in i's kernel sum?  Dry walls do not, nor the dummies behind them,
        so a fluid particle sliding over a dry floor still sees its own free surface."""
        ok = 1
        kj = self.f.state[j].kind
        if kj == WALL:
            ok = self.f.active[j]
        elif kj == DUMMY:
            a = self.f.state[j].anchor
            if a >= 0:
                ok = self.f.active[self.f.index_of[a]]
        return ok

    @ti.func
    def asymmetry(self, m, s):
        """|m| / (h0 n_i): how one-sided the neighbourhood is (Eq. 29's second test)."""
        return m.norm() / (self.f.prm[None].h0 * ti.max(s, 1e-30))

    @ti.func
    def sums(self, i, use_state: ti.template()):
        """Kernel sum n_i (Eq. 28), its gradient, the first moments m (all counted
        neighbours), the fluid's part of n_i, and the kernel-sum and asymmetry tests of Eq. 29
        (the cone test comes after, in ``_fluid_cones``)."""
        h0 = self.f.prm[None].h0
        s = 0.0
        m = ti.Vector.zero(float, self.dim)
        g = ti.Vector.zero(float, self.dim)
        sf = 0.0
        xi = self.f.state[i].x
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            if ti.static(not use_state) or self.counts(i, j):
                r = self.f.state[j].x - xi
                w = self.f.w_nbr[i, k]
                wq, w2 = weight_slopes(self.f.prm[None].weight, r.norm() / h0, w)
                s += w
                m += w * r
                g += -wq * r / (h0 * h0)
                if self.f.state[j].kind == FLUID and j != i:
                    sf += w
        a = self.asymmetry(m, s)
        n0 = self.f.prm[None].n0
        surf = 0
        if s < self.f.prm[None].sparse * n0 or \
                (s < self.f.prm[None].beta * n0 and a > self.f.prm[None].asymmetry):
            surf = 1
        return s, g, surf, sf, m, a

    @ti.func
    def buried(self, i) -> ti.i32:
        """Is wall particle i inside another solid (a floor point a moving piston has slid
        over)?  Then it is no wall of the fluid: dry."""
        x, own = self.f.state[i].x, self.f.state[i].body
        tol = 0.05 * self.f.prm[None].h0
        inside = 0
        for b in range(1, self.f.n_obstacles[None] + 1):
            if b != own:
                y = to_box_frame(self.f, b, x)
                q = ti.abs(y - 0.5 * (self.f.box_lo[b] + self.f.box_hi[b])) \
                    - 0.5 * (self.f.box_hi[b] - self.f.box_lo[b])
                if q.max() < -tol:
                    inside = 1
        return inside

    @ti.func
    def empty_cone(self, i, nrm) -> ti.i32:
        """1 if no counted neighbour lies in the cone of half-angle acos(cone) around nrm
        (the side away from the neighbours' centroid), within the support: the particle
        faces empty space there, whatever its kernel sum (a film one particle thick on a
        wall, whose kernel sum the wall and its dummies fill)."""
        empty = 1
        xi = self.f.state[i].x
        h0 = self.f.prm[None].h0
        for k in range(1, self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            if self.counts(i, j):
                r = self.f.state[j].x - xi
                d = r.norm()
                if d < h0 and r.dot(nrm) > self.f.prm[None].cone * d:
                    empty = 0
        return empty

    @ti.func
    def wall_state(self, i):
        """Wet/dry walls: the surface test over all neighbours, and a half-filled fluid side."""
        kind = self.f.state[i].kind
        if kind == WALL:
            s, g, surf, sf, m, a = self.sums(i, False)
            # the solid fills s - sf of the support, the fluid's side holds the rest of
            # n0: so a corner, with a quarter of its support on the fluid's side, is
            # judged like a face (a count of fluid neighbours kept it dry under water)
            if sf < WET_SHARE * (self.f.prm[None].n0 - (s - sf)) or self.buried(i):
                surf = 1
            self.f.surface[i] = surf
            self.f.active[i] = 1 - surf
            self.f.nsum[i] = s
            self.f.grad_n[i] = g
        elif kind != FLUID:      # dummies, escaped and merged particles
            self.f.surface[i] = 0
            self.f.active[i] = 0

    @ti.func
    def fluid_state(self, i):
        """Fluid: kernel sum over fluid, wet walls and the dummies behind wet walls."""
        s, g, surf, sf, m, a = self.sums(i, True)
        self.f.surface[i] = surf
        self.f.active[i] = 1
        self.f.nsum[i] = s
        self.f.grad_n[i] = g
        self.f.moment[i] = m

    @ti.func
    def cone_state(self, i):
        """The empty-cone test of a fluid point that passed Eq. 29's (after every wall's
        wet/dry state is known), about the moment it kept."""
        if self.f.surface[i] == 0:
            m = self.f.moment[i]
            surf = 0
            if self.asymmetry(m, self.f.nsum[i]) > 1e-3:
                surf = self.empty_cone(i, -m / m.norm())
            self.f.surface[i] = surf

    @ti.kernel
    def _walls(self):
        for i in range(self.f.n[None]):
            self.wall_state(i)

    @ti.kernel
    def _fluid(self):
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                self.fluid_state(i)

    @ti.kernel
    def _fluid_cones(self):
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                self.cone_state(i)

    def detect(self, cones: bool):
        """Wet/dry walls, then fluid (Eqs. 28-29), then, with ``cones``, the empty-cone tests."""
        self._walls()
        self._fluid()
        if cones:
            self._fluid_cones()

    # -- after merges: only what they changed --------------------------------------------------
    @ti.func
    def sees_wall_change(self, i) -> ti.i32:
        """Has a wall neighbour of i, or the wall that a dummy neighbour backs, changed its
        wet/dry state (CHANGED_ACTIVE)?"""
        hit = 0
        for k in range(1, self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            if self.f.changed[j] & CHANGED_ACTIVE:
                hit = 1
            elif self.f.state[j].kind == DUMMY:
                a = self.f.state[j].anchor
                if a >= 0:
                    if self.f.changed[self.f.index_of[a]] & CHANGED_ACTIVE:
                        hit = 1
        return hit

    @ti.kernel
    def _walls_near_merges(self):
        self.f.active_changed[None] = 0
        for i in range(self.f.n[None]):
            self.f.changed[i] = 0
            if self.f.redo[i] & REDO_LIST:
                was = self.f.active[i]
                self.wall_state(i)
                if self.f.active[i] != was and self.f.state[i].kind == WALL:  # (no list
                    self.f.changed[i] = CHANGED_ACTIVE    # holds a point merged away)
                    self.f.active_changed[None] = 1

    @ti.func
    def redo_sums(self, i):
        if self.f.surface[i]:
            self.f.redo[i] |= REDO_WAS_SURFACE
        self.f.redo[i] |= REDO_SUMS
        self.fluid_state(i)

    @ti.kernel
    def _fluid_near_merges(self):
        walls = self.f.active_changed[None]
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                if self.f.redo[i] & REDO_LIST or (walls and self.sees_wall_change(i)):
                    self.redo_sums(i)

    @ti.kernel
    def _cones_near_merges(self, cones: ti.i32):
        """The cone tests of the fluid whose sums were made again (the cone reads only the
        point's own sums, its neighbours' positions and the walls' wet/dry state, all of
        which a change reaches through the sums); then REDO_STENCIL where a stencil's
        inputs changed: the particle's list, its surface flag, or a neighbour's active flag."""
        walls = self.f.active_changed[None]
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID and cones and self.f.redo[i] & REDO_SUMS:
                self.cone_state(i)
            if self.f.redo[i] & REDO_SUMS and \
                    self.f.surface[i] != (self.f.redo[i] & REDO_WAS_SURFACE != 0):
                self.f.redo[i] |= REDO_STENCIL
            if self.f.redo[i] & REDO_LIST or (walls and self.sees_wall_change(i)):
                self.f.redo[i] |= REDO_STENCIL

    def detect_near_merges(self, cones: bool):
        """``detect`` for the particles whose inputs merges changed (after
        ``CellList.refresh`` marked the lists it built): the same flags, bit for bit.  Sets
        REDO_STENCIL on the particles whose stencils must be built again."""
        self._walls_near_merges()
        self._fluid_near_merges()
        self._cones_near_merges(int(cones))
