"""The intermediate velocity, Eq. 4: u~ = u^n + dt nu Lap u^n + dt f, evaluated at r^{n+1},
and the wall particles' u~ that the right side of Eq. 7 needs (docs/method.md §1.5)."""
import taichi as ti

from ..constants import FLUID, STENCIL_QUADRATIC, WALL
from .fields import Fields
from .rigid import acceleration_at, velocity_at
from .weights import pair_weight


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
        if nu > 0.0:
            for i in range(self.f.n[None]):
                if self.f.state[i].kind == WALL:
                    self.f.u_tilde[i] = self.slip_velocity(i, self.f.state[i].v, self.f.state.v)
        for i in range(self.f.n[None]):
            ut = ti.Vector.zero(float, self.dim)
            if self.f.state[i].kind == FLUID:
                lap = ti.Vector.zero(float, self.dim)
                if nu > 0.0 and self.f.stencil[i] == STENCIL_QUADRATIC:
                    for k in range(self.f.nnbr[i]):
                        j = self.f.nbr[i, k]
                        uj = self.f.state[j].v
                        if self.f.state[j].kind == WALL:
                            uj = self.f.u_tilde[j]
                        lap += self.f.c_lap[i, k] * uj
                ut = self.f.state[i].v + dt * (nu * lap + f)
            if self.f.state[i].kind != WALL:     # the walls' slip values are still being read
                self.f.u_tilde[i] = ut
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == WALL:
                b = self.f.state[i].body
                xw = self.f.state[i].x
                uw = velocity_at(self.f, b, xw) + dt * (f - acceleration_at(self.f, b, xw))
                self.f.u_tilde[i] = self.slip_velocity(i, uw, self.f.u_tilde)

    @ti.func
    def slip_velocity(self, i, uw, u: ti.template()):
        """Wall point i's velocity under free slip (Eq. 8): the normal part of uw (the wall's)
        and the tangential part of the w-weighted mean of u over its fluid neighbours; uw
        itself where no fluid is beside it or the walls are no-slip (``wall_slip: false``)."""
        n = self.f.state[i].normal
        avg = ti.Vector.zero(float, self.dim)
        ws = 0.0
        for k in range(self.f.nnbr[i]):
            j = self.f.nbr[i, k]
            if self.f.state[j].kind == FLUID:
                w = pair_weight(self.f, i, j)
                avg += w * u[j]
                ws += w
        ut = uw
        if ws > 0.0 and self.f.prm[None].slip:
            avg /= ws
            ut = avg - avg.dot(n) * n + n.dot(uw) * n
        return ut
