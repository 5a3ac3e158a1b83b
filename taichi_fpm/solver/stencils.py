"""Moving-least-squares stencils (paper §2.3-2.4, docs/method.md §2).

At every active particle i we fit a complete quadratic (6 terms in 2D, Eq. 11; 10 in 3D,
Eq. 12) in the shifted, scaled coordinates (x - x_i)/h0 to its active neighbours, weighted by
w(|x - x_j| / h0), and store per-neighbour coefficients so that

    (d u/d x_a)_i ~ sum_k c_grad[i, k][a] u[nbr[i, k]],     (Lap u)_i ~ sum_k c_lap[i, k] u[...]

Two derivative modes:
- ``diffuse``: derivatives of the fitted polynomial at its centre (a_1/h0, ..., 2(a_xx+a_yy)/h0^2).
- ``full``: derivatives of the MLS approximant itself, Eqs. 22-27, with the weights
  differentiated with respect to the evaluation point.  With g0 = S^-1 e0, g_a = S^-1 b'_a,
  h_a = S^-1 (S'_a g0), q_a = 2 (g_a - h_a), m = S^-1 (b''_L - S''_L g0 - sum_a S'_a q_a):
      c_grad_ja = w_j (g_a - h_a).b_j + w'_ja g0.b_j                        (Eq. 26)
      c_lap_j  = w_j m.b_j + sum_a w'_ja q_a.b_j + (Lap w)_j g0.b_j         (Eq. 27, traced)
  Only matrix-vector products with S' and S'' are needed, one pass over the neighbours each.

Both reproduce every quadratic exactly.  Fallbacks (docs/method.md §2.5): a neighbourhood whose
moment matrix has a tiny Cholesky pivot (relative to its diagonal), or fewer usable points than
``discretisation.quadratic_margin`` times the basis terms, is fitted with the linear basis (first
derivatives only, no Laplacian: STENCIL_LINEAR); fewer than dim + 1 usable points, a failed
linear fit, or a linear fit that amplifies the data more than MAX_AMPLIFICATION gives
STENCIL_NONE (no derivatives at all).  A free-surface point's quadratic fit that amplifies more
than MAX_AMPLIFICATION_QUADRATIC is not well posed either: it falls back to the linear fit.
"""
import taichi as ti

from ..constants import DUMMY, FLUID, REDO_STENCIL, STENCIL_LINEAR, STENCIL_NONE, STENCIL_QUADRATIC, WALL
from .fields import Fields
from .weights import n_basis, weight_slopes

#: a linear fit whose gradient amplifies the data by more than this (h0 sum_k |c_grad_k|) is no
#: fit: the point flies ballistically.  Twice what the quadratic fit of a flat free surface of
#: the 2D lattice has (13; 4.3 inside the water, 5-10 for a right triangle of three points
#: 1-2 dx apart; the 3D lattice at support ratio 2.5: 12.8 at the surface, 7.9-10.7 inside).
#: Three points in a thin triangle (a droplet touching the water with two neighbours nearly in
#: line) had 111 and kicked the droplet from 3.8 to 12.6 m/s in one step
#: (docs/solver-notes.md, "A droplet's thin triangle")
MAX_AMPLIFICATION = 26.0
#: a quadratic fit at a free-surface fluid point that amplifies more than this is not well posed:
#: the linear fit is tried.  A flat lattice surface has 13; the disordered surface of the runs
#: has 99 % below 23 (2D) and 35 (3D), and a thin tail of fits on neighbours nearly in a plane
#: (0.04 % above 100 in 3D) that reach 5,000 and gave one-step kicks of 7-29 m/s beside impact
#: pressure.  At 200 a fit of 175 still kicked (docs/method.md §2.5)
MAX_AMPLIFICATION_QUADRATIC = 100.0


@ti.data_oriented
class Stencils:
    """Builds c_grad / c_lap for every active particle of a :class:`Fields`."""

    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim
        self.nb = n_basis(self.dim)
        # indices of the squared terms in the basis (Eqs. 11, 12)
        self.sq = (3, 5) if self.dim == 2 else (4, 6, 8)
        self.counts = ti.field(ti.i32, shape=3)

    # -- basis --------------------------------------------------------------------------
    @ti.func
    def basis(self, d):
        """Quadratic basis at scaled offset d (Eq. 11 / Eq. 12 order)."""
        b = ti.Vector.zero(float, self.nb)
        b[0] = 1.0
        if ti.static(self.dim == 2):
            b[1], b[2] = d[0], d[1]
            b[3], b[4], b[5] = d[0] * d[0], d[0] * d[1], d[1] * d[1]
        else:
            b[1], b[2], b[3] = d[0], d[1], d[2]
            b[4], b[5], b[6] = d[0] * d[0], d[0] * d[1], d[1] * d[1]
            b[7], b[8], b[9] = d[1] * d[2], d[2] * d[2], d[0] * d[2]
        return b

    @ti.func
    def mask(self, quadratic: ti.i32):
        m = ti.Vector.zero(float, self.nb)
        for a in ti.static(range(self.nb)):
            if a <= self.dim or quadratic:
                m[a] = 1.0
        return m

    # -- small dense SPD solve, unrolled -----------------------------------------------------
    @ti.func
    def cholesky(self, S):
        """Lower factor L of S = L L^T; ok = 0 when a pivot is tiny relative to its diagonal."""
        L = ti.Matrix.zero(float, self.nb, self.nb)
        ok = 1
        for j in ti.static(range(self.nb)):
            s = S[j, j]
            for k in ti.static(range(j)):
                s -= L[j, k] * L[j, k]
            if s <= self.f.prm[None].pivot * S[j, j] or S[j, j] <= 0.0:
                ok = 0
                s = 1.0
            L[j, j] = ti.sqrt(s)
            for i in ti.static(range(j + 1, self.nb)):
                t = S[i, j]
                for k in ti.static(range(j)):
                    t -= L[i, k] * L[j, k]
                L[i, j] = t / L[j, j]
        return L, ok

    @ti.func
    def solve(self, L, rhs):
        y = ti.Vector.zero(float, self.nb)
        for i in ti.static(range(self.nb)):
            t = rhs[i]
            for k in ti.static(range(i)):
                t -= L[i, k] * y[k]
            y[i] = t / L[i, i]
        x = ti.Vector.zero(float, self.nb)
        for i in ti.static(range(self.nb - 1, -1, -1)):
            t = y[i]
            for k in ti.static(range(i + 1, self.nb)):
                t -= L[k, i] * x[k]
            x[i] = t / L[i, i]
        return x

    # -- per-neighbour geometry --------------------------------------------------------------
    @ti.func
    def usable(self, i, j) -> ti.i32:
        return self.f.active[j] and self.f.state[j].kind != DUMMY

    @ti.func
    def neighbour(self, i, k, m):
        """b_j (masked), w_j, grad_x w_j (w.r.t. the evaluation point) and Lap w_j."""
        j = self.f.nbr[i, k]
        h0 = self.f.prm[None].h0
        r = self.f.state[j].x - self.f.state[i].x
        q = r.norm() / h0
        w = self.f.w_nbr[i, k]
        wq, w2 = weight_slopes(self.f.prm[None].weight, q, w)
        gw = -wq * r / (h0 * h0)           # d/dx_i of w(|x_i - x_j|/h0)
        lw = (w2 + (self.dim - 1) * wq) / (h0 * h0)
        b = self.basis(r / h0) * m
        return b, w, gw, lw

    # -- the stencil kernel ------------------------------------------------------------------
    @ti.func
    def moments(self, i):
        """The moment matrix S (Eq. 19) of the full quadratic basis over i's usable
        neighbours (its upper triangle summed, then mirrored: S is symmetric), and how many
        usable points there are; one pass over the neighbours serves both fits."""
        ones = self.mask(1)
        S = ti.Matrix.zero(float, self.nb, self.nb)
        npts = 0
        for k in range(self.f.nnbr[i]):
            if self.usable(i, self.f.nbr[i, k]):
                npts += 1
                b, w, gw, lw = self.neighbour(i, k, ones)
                for a in ti.static(range(self.nb)):
                    for c in ti.static(range(a, self.nb)):
                        S[a, c] += w * (b[a] * b[c])
        for a in ti.static(range(self.nb)):
            for c in ti.static(range(a)):
                S[a, c] = S[c, a]
        return S, npts

    @ti.func
    def fit(self, S, quadratic: ti.i32):
        """Factor S restricted to the chosen basis: the linear basis is S's leading
        (dim + 1) block, the unused terms identity rows."""
        m = self.mask(quadratic)
        Sm = S
        for a in ti.static(range(self.nb)):
            for c in ti.static(range(self.nb)):
                if m[a] == 0.0 or m[c] == 0.0:
                    Sm[a, c] = 1.0 if a == c else 0.0
        L, ok = self.cholesky(Sm)
        return L, ok, m

    @ti.func
    def wanted(self, i, local: ti.i32) -> ti.i32:
        """Is i's stencil built?  Every one, or after merges (``local``) those marked."""
        return not local or self.f.redo[i] & REDO_STENCIL

    @ti.kernel
    def _factor(self, local: ti.i32):
        """Status, Cholesky factor of S, g0 = S^-1 e0, g_a = S^-1 b'_a, diffuse Laplacian."""
        for i in range(self.f.n[None]):
            if self.wanted(i, local):
                self.factor(i)

    @ti.func
    def factor(self, i):
        """The fit at i: its status, the factor of S and the first solves."""
        status = STENCIL_NONE
        self.f.n_usable[i] = 0
        if self.f.active[i] and self.f.state[i].kind != DUMMY:
            S, npts = self.moments(i)
            self.f.n_usable[i] = npts
            quadratic = ti.cast(npts >= self.f.prm[None].min_quadratic, ti.i32)
            if self.f.state[i].kind == WALL and self.f.prm[None].wall_linear:
                quadratic = 0   # wall rows need first derivatives only
            tries = 0
            if npts >= self.dim + 1:
                tries = 1 + quadratic
            for _ in range(tries):  # quadratic, then linear; a runtime loop keeps JIT short
                if status == STENCIL_NONE:
                    L, ok, m = self.fit(S, quadratic)
                    if ok:
                        self.first_solves(i, L, m)
                        if self.well_posed(i, quadratic):
                            status = STENCIL_LINEAR - quadratic
                    quadratic = 0
        self.f.stencil[i] = status

    @ti.func
    def well_posed(self, i, quadratic: ti.i32) -> ti.i32:
        """A linear fit within MAX_AMPLIFICATION; a quadratic fit at a free-surface fluid point
        within MAX_AMPLIFICATION_QUADRATIC (inside the water the quadratic fits stay under 21
        and an ill-posed row is repaired by merging, docs/method.md §1.12)."""
        ok = 1
        if not quadratic:
            ok = self.amplification(i, 0) <= MAX_AMPLIFICATION
        elif self.f.state[i].kind == FLUID and self.f.surface[i] != 0:
            ok = self.amplification(i, 1) <= MAX_AMPLIFICATION_QUADRATIC
        return ok

    @ti.func
    def amplification(self, i, quadratic: ti.i32):
        """h0 sum_k |c_grad_ik| of i's fit (its diffuse gradient, Eq. 26): how much the
        gradient can amplify the data's differences over the support."""
        m = self.mask(quadratic)
        H = self.f.mls_H[i]
        a = 0.0
        for k in range(self.f.nnbr[i]):
            if self.usable(i, self.f.nbr[i, k]):
                b, w, gw, lw = self.neighbour(i, k, m)
                a += (w * (H @ b)).norm()
        return self.f.prm[None].h0 * a

    @ti.func
    def first_solves(self, i, L, m):
        h0 = self.f.prm[None].h0
        self.f.mls_L[i] = L
        e0 = ti.Vector.zero(float, self.nb)
        e0[0] = 1.0
        self.f.mls_g0[i] = self.solve(L, e0)
        for a in ti.static(range(self.dim)):
            ea = ti.Vector.zero(float, self.nb)
            ea[1 + a] = 1.0 / h0
            ga = self.solve(L, ea)
            for c in ti.static(range(self.nb)):
                self.f.mls_H[i][a, c] = ga[c]
        self.f.mls_m[i] = self.solve(L, self.laplacian_functional(m))

    @ti.func
    def laplacian_functional(self, m):
        """b''_L: the Laplacian of the scaled basis at the centre."""
        h0 = self.f.prm[None].h0
        bL = ti.Vector.zero(float, self.nb)
        for a in ti.static(self.sq):
            bL[a] = 2.0 / (h0 * h0) * m[a]
        return bL

    @ti.func
    def has_fit(self, i) -> ti.i32:
        return self.f.stencil[i] != STENCIL_NONE

    @ti.kernel
    def _full_correction(self, local: ti.i32):
        """Eqs. 22-25: H_a = g_a - S^-1 S'_a g0, m = S^-1 (b''_L - S''_L g0 - sum_a S'_a q_a)."""
        for i in range(self.f.n[None]):
            if self.wanted(i, local) and self.has_fit(i):
                m = self.mask(self.f.stencil[i] == STENCIL_QUADRATIC)
                L, g0 = self.f.mls_L[i], self.f.mls_g0[i]
                V = ti.Matrix.zero(float, self.dim, self.nb)   # rows S'_a g0
                u = ti.Vector.zero(float, self.nb)             # S''_L g0
                for k in range(self.f.nnbr[i]):
                    if self.usable(i, self.f.nbr[i, k]):
                        b, w, gw, lw = self.neighbour(i, k, m)
                        V += (b.dot(g0) * gw).outer_product(b)
                        u += lw * b.dot(g0) * b
                H = self.f.mls_H[i]
                for a in ti.static(range(self.dim)):
                    ha = self.solve(L, ti.Vector([V[a, c] for c in ti.static(range(self.nb))]))
                    for c in ti.static(range(self.nb)):
                        H[a, c] -= ha[c]
                self.f.mls_H[i] = H
                t = ti.Vector.zero(float, self.nb)             # sum_a S'_a q_a, q_a = 2 H_a
                for k in range(self.f.nnbr[i]):
                    if self.usable(i, self.f.nbr[i, k]):
                        b, w, gw, lw = self.neighbour(i, k, m)
                        t += 2.0 * gw.dot(H @ b) * b
                self.f.mls_m[i] = self.solve(L, (self.laplacian_functional(m) - u - t) * m)

    @ti.kernel
    def _coefficients(self, full: ti.i32, local: ti.i32):
        """Per-neighbour coefficients (Eq. 26, and Eq. 27 traced for the Laplacian)."""
        for i in range(self.f.n[None]):
            if self.wanted(i, local):
                self.coefficients(i, full)

    @ti.func
    def coefficients(self, i, full: ti.i32):
        """i's per-neighbour coefficients."""
        quadratic = self.f.stencil[i] == STENCIL_QUADRATIC
        m = self.mask(quadratic)
        H, g0, mL = self.f.mls_H[i], self.f.mls_g0[i], self.f.mls_m[i]
        for k in range(self.f.nnbr[i]):
            cg = ti.Vector.zero(float, self.dim)
            cl = 0.0
            if self.has_fit(i) and self.usable(i, self.f.nbr[i, k]):
                b, w, gw, lw = self.neighbour(i, k, m)
                hb = H @ b
                cg = w * hb
                cl = w * mL.dot(b)
                if full:
                    bg = b.dot(g0)
                    cg += gw * bg
                    cl += 2.0 * gw.dot(hb) + lw * bg
                if not quadratic:
                    cl = 0.0
            self.f.c_grad[i, k] = cg
            self.f.c_lap[i, k] = cl

    def build(self, full: bool = None, local: bool = False):
        """Build every stencil; ``full``: the MLS derivatives of Eqs. 22-27, else diffuse
        (default: as the parameter struct's ``mode`` says, read from the device).  ``local``:
        only those marked REDO_STENCIL (``SurfaceDetector.detect_near_merges``); the rest are
        kept, their inputs unchanged."""
        if full is None:
            full = self.f.prm.mode[None] == 1
        self._factor(int(local))
        if full:
            self._full_correction(int(local))
        self._coefficients(int(full), int(local))

    @ti.kernel
    def _count(self):
        for c in ti.static(range(3)):
            self.counts[c] = 0
        for i in range(self.f.n[None]):
            if self.f.active[i] and self.f.state[i].kind != DUMMY:
                ti.atomic_add(self.counts[self.f.stencil[i]], 1)

    def status_counts(self) -> dict:
        """{quadratic, linear, none}: the stencil status over active particles."""
        self._count()
        c = self.counts.to_numpy()
        return {"quadratic": int(c[0]), "linear": int(c[1]), "none": int(c[2])}

    # -- applying stencils (used by tests and by the solver) ---------------------------------
    @ti.kernel
    def gradient(self, u: ti.template(), out: ti.template()):
        for i in range(self.f.n[None]):
            g = ti.Vector.zero(float, self.dim)
            for k in range(self.f.nnbr[i]):
                g += self.f.c_grad[i, k] * u[self.f.nbr[i, k]]
            out[i] = g

    @ti.kernel
    def laplacian(self, u: ti.template(), out: ti.template()):
        for i in range(self.f.n[None]):
            s = 0.0
            for k in range(self.f.nnbr[i]):
                s += self.f.c_lap[i, k] * u[self.f.nbr[i, k]]
            out[i] = s

    @ti.kernel
    def normal_derivative(self, u: ti.template(), out: ti.template()):
        """n . grad u with the particle's stored normal (wall rows of the PPE, Eq. 9)."""
        for i in range(self.f.n[None]):
            s = 0.0
            nrm = self.f.state[i].normal
            for k in range(self.f.nnbr[i]):
                s += nrm.dot(self.f.c_grad[i, k]) * u[self.f.nbr[i, k]]
            out[i] = s


@ti.func
def ballistic(f: ti.template(), i) -> ti.i32:
    """Too thinly supported for a pressure gradient (no fit: fewer than dim + 1 usable points,
    a failed linear fit, or one that amplifies too much; a splash or a detached tip): it flies
    under gravity alone with p = 0."""
    return f.stencil[i] == STENCIL_NONE
