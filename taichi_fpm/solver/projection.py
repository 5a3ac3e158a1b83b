"""The projection, Eq. 5: the velocity correction by the new pressure (docs/method.md §1.8)."""
import taichi as ti

from ..constants import D_NAN, D_NAN_AT, D_UMAX, FLUID, ROW_NONE, WALL
from .fields import Fields
from .rigid import velocity_at
from .stencils import ballistic


@ti.data_oriented
class Projection:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim

    @ti.kernel
    def project(self, dt: float):
        """u^{n+1} = u~ - dt/rho grad p^{n+1} for fluid (Eq. 5), gravity alone for ballistic
        particles; p^{n+1} becomes the state's pressure; walls take the wall velocity.  Counts
        non-finite velocities (D_NAN)."""
        f, rho = self.f.prm[None].g, self.f.prm[None].rho
        self.f.diag[D_UMAX] = 0.0
        self.f.diag[D_NAN] = 0.0
        for i in range(self.f.n[None]):
            p = self.f.sol[i]
            if self.f.row[i] == ROW_NONE:
                p = 0.0
            self.f.sol[i] = p
            self.f.state[i].p = p
        for i in range(self.f.n[None]):
            kind = self.f.state[i].kind
            if kind == FLUID:
                v = ti.Vector.zero(float, self.dim)
                if ballistic(self.f, i):
                    v = self.f.state[i].v + dt * f    # gravity only, p = 0
                else:
                    gp = ti.Vector.zero(float, self.dim)
                    for k in range(self.f.nnbr[i]):
                        gp += self.f.c_grad[i, k] * self.f.sol[self.f.nbr[i, k]]
                    v = self.f.u_tilde[i] - dt / rho * gp
                self.f.state[i].v = v
                speed = v.norm()
                if not (speed < 1e30):   # catches NaN and inf
                    self.f.diag[D_NAN] += 1.0
                    self.f.diag[D_NAN_AT] = ti.cast(self.f.state[i].id, float)
                else:
                    ti.atomic_max(self.f.diag[D_UMAX], speed)
            elif kind == WALL:
                self.f.state[i].v = velocity_at(self.f, self.f.state[i].body, self.f.state[i].x)
