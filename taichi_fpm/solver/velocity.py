"""The intermediate velocity, Eq. 4: u~ = u^n + dt nu Lap u^n + dt f, evaluated at r^{n+1},
and the wall particles' u~ that the right side of Eq. 7 needs (docs/method.md §1.5)."""
import taichi as ti

from ..constants import FLUID, STENCIL_QUADRATIC, WALL
from .fields import Fields
from .rigid import acceleration_at, velocity_at
from .walls import set_slip_velocities, slip_velocity, velocity_for_derivatives


@ti.data_oriented
class IntermediateVelocity:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim

    @ti.kernel
    def intermediate_velocity(self, dt: float):
        """u~ = u^n + dt nu Lap u^n + dt f for fluid (Eq. 4).  Wall particles: the normal part
        n.(u_w + dt (f - a_w)) consistent with Eq. 9 (else div u~ is spuriously non-zero next
        to a wall at rest), and the tangential part of the fluid next to them (free slip,
        Eq. 8: du_t/dn = 0) -- a wall particle with zero tangential velocity under fluid that
        slides over it reads as a strong expansion in every one-sided stencil (the dam-break
        nose) and sucks the fluid into the floor.  The viscous Laplacian reads the same slip
        value of u^n at the wall points (their own velocity would make the viscous term alone
        no-slip)."""
        f, nu = self.f.prm[None].g, self.f.prm[None].nu
        set_slip_velocities(self.f, nu > 0.0)
        for i in range(self.f.n[None]):
            ut = ti.Vector.zero(float, self.dim)
            if self.f.state[i].kind == FLUID:
                lap = ti.Vector.zero(float, self.dim)
                if nu > 0.0 and self.f.stencil[i] == STENCIL_QUADRATIC:
                    for k in range(self.f.nnbr[i]):
                        uj = velocity_for_derivatives(self.f, self.f.nbr[i, k])
                        lap += self.f.c_lap[i, k] * uj
                ut = self.f.state[i].v + dt * (nu * lap + f)
            self.f.u_tilde[i] = ut
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == WALL:
                b = self.f.state[i].body
                xw = self.f.state[i].x
                uw = velocity_at(self.f, b, xw) + dt * (f - acceleration_at(self.f, b, xw))
                self.f.u_tilde[i] = slip_velocity(self.f, i, uw, self.f.u_tilde)
