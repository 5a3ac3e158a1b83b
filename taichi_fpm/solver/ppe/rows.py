"""Rows of the pressure Poisson equation (Eq. 7 with the boundary conditions of Eq. 9):
their types, right sides and coefficients (docs/method.md §1.6).

Each particle is one row, by its type (``Fields.row``):
  ROW_INTERIOR   interior fluid:      sum_k c_lap[i,k] p_k          = rhs_i   (Eq. 7)
  ROW_NEUMANN    wet wall particle:   sum_k (n . c_grad[i,k]) p_k   = rhs_i   (Eq. 9)
  ROW_EXTRAPOLATED wet wall particle: p_i - sum_f w_if p_f / sum w  = rhs_i   (Adami et al.
                 2012: the wall takes the fluid's pressure extrapolated with grad p = rho (f - a);
                 exact for hydrostatics, and no odd-even mode along the wall)
  ROW_DIRICHLET  free-surface fluid, and fluid without a quadratic fit: p_i = 0
  interior fluid whose Laplacian row is still not well posed after the repair (§1.12) takes
  the ROW_EXTRAPOLATED row from its fluid neighbours, with gravity alone: its own row would
  set p_i from a diagonal a few per cent of its neighbours' coefficients
  ROW_NONE       dummy, dry wall, escaped:                           p_i = 0
After assembly every row and its right side are divided by the row's diagonal (Jacobi
scaling): Neumann rows scale like 1/h and Laplacian rows like 1/h^2, so unscaled the system
is badly conditioned.  Then each row keeps only its non-zero coefficients (``_compact``).
"""
import taichi as ti

from ...constants import (D_BALLISTIC, D_DRY, D_FALLBACK, D_FALLBACK_INTERIOR, D_ILL_POSED_LEFT, D_NINTERIOR,
                          D_NSUM, D_SURFACE, FLUID,
                          ROW_DIRICHLET, ROW_EXTRAPOLATED, ROW_INTERIOR, ROW_NEUMANN, ROW_NONE,
                          STENCIL_NONE, STENCIL_QUADRATIC, WALL)
from ..fields import Fields
from ..rigid import acceleration_at
from ..stencils import ballistic
from ..weights import pair_weight


@ti.data_oriented
class PressureRows:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim
        self.weak_diagonal = ti.field(ti.i32, shape=())

    @ti.kernel
    def right_sides(self, dt: float):
        """Row types and right sides of Eq. 7 (Eq. 9 at walls), and the warm start p^n."""
        f, rho = self.f.prm[None].g, self.f.prm[None].rho
        extrapolate = self.f.prm[None].extrapolate
        for c in ti.static([D_SURFACE, D_FALLBACK, D_FALLBACK_INTERIOR, D_BALLISTIC, D_DRY,
                            D_NSUM, D_NINTERIOR, D_ILL_POSED_LEFT]):
            self.f.diag[c] = 0.0
        for i in range(self.f.n[None]):
            kind = self.f.state[i].kind
            row = ROW_NONE
            rhs = 0.0
            if kind == FLUID:
                st = self.f.stencil[i]
                if ballistic(self.f, i):
                    self.f.diag[D_BALLISTIC] += 1.0
                elif st != STENCIL_QUADRATIC:
                    self.f.diag[D_FALLBACK] += 1.0
                    if not self.f.surface[i]:      # p = 0 inside the water: a hole
                        self.f.diag[D_FALLBACK_INTERIOR] += 1.0
                if self.f.surface[i] or st != STENCIL_QUADRATIC:
                    row = ROW_DIRICHLET            # p = 0 on the free surface (§2.5)
                    if self.f.surface[i]:
                        self.f.diag[D_SURFACE] += 1.0
                elif self.f.partner[i] >= 0:       # still ill posed after the repair
                    row = ROW_EXTRAPOLATED
                    rhs = self._extrapolated_rhs(i, f)
                    self.f.diag[D_ILL_POSED_LEFT] += 1.0
                else:
                    row = ROW_INTERIOR
                    div = 0.0
                    for k in range(self.f.nnbr[i]):
                        div += self.f.c_grad[i, k].dot(self.f.u_tilde[self.f.nbr[i, k]])
                    rhs = rho / dt * div
                    # rounded to 2^-20, so the atomic f64 sum is exact in any order (runs
                    # reproduce their diagnostics bit for bit)
                    self.f.diag[D_NSUM] += ti.round(self.f.nsum[i] * 1048576.0) / 1048576.0
                    self.f.diag[D_NINTERIOR] += 1.0
            elif kind == WALL:
                if self.f.active[i] and extrapolate:
                    row = ROW_EXTRAPOLATED
                    rhs = self._extrapolated_rhs(
                        i, f - acceleration_at(self.f, self.f.state[i].body, self.f.state[i].x))
                elif self.f.active[i] and self.f.stencil[i] != STENCIL_NONE:
                    row = ROW_NEUMANN
                    rhs = rho * self.f.state[i].normal.dot(
                        f - acceleration_at(self.f, self.f.state[i].body, self.f.state[i].x))
                else:
                    self.f.diag[D_DRY] += 1.0
            self.f.row[i] = row
            self.f.rhs[i] = rhs
            p0 = self.f.state[i].p                  # warm start from p^n
            if row == ROW_NONE or row == ROW_DIRICHLET:
                p0 = 0.0
            self.f.sol[i] = p0

    @ti.func
    def _extrapolated_rhs(self, i, acc):
        """The right side of p_i - sum_f w_if p_f / sum w = ...: the fluid neighbours' pressure
        carried to x_i by grad p = rho acc."""
        rho = self.f.prm[None].rho
        rhs, ws = 0.0, 0.0
        for k in range(1, self.f.nnbr[i]):         # k = 0 is i itself
            j = self.f.nbr[i, k]
            if self.f.state[j].kind == FLUID:
                w = pair_weight(self.f, i, j)
                rhs += w * rho * acc.dot(self.f.state[i].x - self.f.state[j].x)
                ws += w
        if ws > 0.0:
            rhs /= ws
        return rhs

    @ti.kernel
    def assemble(self):
        """c_row from the stencils by row type, then scale rows and rhs by the diagonal (a row
        whose diagonal is below 1e-3 of its largest entry by that entry instead)."""
        self.weak_diagonal[None] = 0
        for i in range(self.f.n[None]):
            kind = self.f.row[i]
            nrm = self.f.state[i].normal
            big = 0.0
            ws = 0.0
            if kind == ROW_EXTRAPOLATED:
                for k in range(1, self.f.nnbr[i]):     # k = 0 is i itself (fluid or not)
                    j = self.f.nbr[i, k]
                    if self.f.state[j].kind == FLUID:
                        ws += pair_weight(self.f, i, j)
            for k in range(self.f.nnbr[i]):
                c = 0.0
                if kind == ROW_EXTRAPOLATED:
                    j = self.f.nbr[i, k]
                    if k == 0:
                        c = 1.0
                    elif self.f.state[j].kind == FLUID and ws > 0.0:
                        c = -pair_weight(self.f, i, j) / ws
                elif kind == ROW_INTERIOR:
                    c = self.f.c_lap[i, k]
                elif kind == ROW_NEUMANN:
                    c = nrm.dot(self.f.c_grad[i, k])
                elif k == 0:
                    c = 1.0
                self.f.c_row[i, k] = c
                big = ti.max(big, ti.abs(c))
            if kind == 0:
                self.f.rhs[i] = 0.0
            d = 1.0
            if self.f.nnbr[i] > 0:
                d = self.f.c_row[i, 0]
                if ti.abs(d) < 1e-3 * big:  # weak diagonal: scale by the row's size instead
                    d = big
                    ti.atomic_add(self.weak_diagonal[None], 1)
            if d != 0.0:
                for k in range(self.f.nnbr[i]):
                    self.f.c_row[i, k] /= d
                self.f.rhs[i] /= d
            self._compact(i)

    @ti.func
    def _compact(self, i):
        """Row i's non-zero coefficients to the front of c_row, in order, with their columns:
        the zeros (dummies, dry walls, other walls in an extrapolation) would be read in every
        sweep.  Rows that are p_i = b_i (free surface, dry walls) keep none."""
        m = 0
        if self.f.row[i] != ROW_NONE and self.f.row[i] != ROW_DIRICHLET:
            for k in range(self.f.nnbr[i]):
                c = self.f.c_row[i, k]
                if c != 0.0:
                    self.f.c_row[i, m] = c
                    self.f.c_col[i, m] = self.f.nbr[i, k]
                    self.f.c_pre[i, m] = ti.cast(c, ti.f32)
                    m += 1
        self.f.ncol[i] = m
