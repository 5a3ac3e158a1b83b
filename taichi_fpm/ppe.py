"""Rows of the pressure Poisson equation (Eq. 7 with the boundary conditions of Eq. 9).

Each particle is one row, by its type (``Fields.row``):
  ROW_INTERIOR   interior fluid:      sum_k c_lap[i,k] p_k          = rhs_i   (Eq. 7)
  ROW_NEUMANN    wet wall particle:   sum_k (n . c_grad[i,k]) p_k   = rhs_i   (Eq. 9)
  ROW_EXTRAPOLATED wet wall particle: p_i - sum_f w_if p_f / sum w  = rhs_i   (Adami et al.
                 2012: the wall takes the fluid's pressure extrapolated with grad p = rho (f - a);
                 exact for hydrostatics, and no odd-even mode along the wall)
  ROW_DIRICHLET  free-surface fluid:  p_i                           = rhs_i   (p = 0 in a run)
  ROW_NONE       dummy, dry wall:     p_i                           = 0
After assembly every row and its right side are divided by the row's diagonal (Jacobi
scaling): Neumann rows scale like 1/h and Laplacian rows like 1/h^2, so unscaled the system
is badly conditioned.
"""
import taichi as ti

from .fields import FLUID, ROW_EXTRAPOLATED, ROW_INTERIOR, ROW_NEUMANN, Fields
from .mls import pair_weight


@ti.data_oriented
class PressureRows:
    def __init__(self, fields: Fields):
        self.f = fields
        self.weak_diagonal = ti.field(ti.i32, shape=())

    @ti.kernel
    def assemble(self):
        """c_row from the stencils by row type, then scale rows and rhs by the diagonal."""
        self.weak_diagonal[None] = 0
        for i in range(self.f.n[None]):
            kind = self.f.row[i]
            nrm = self.f.state[i].normal
            big = 0.0
            ws = 0.0
            if kind == ROW_EXTRAPOLATED:
                for k in range(self.f.nnbr[i]):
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
