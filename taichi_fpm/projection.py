"""The projection step (paper §2.2, METHOD.md §1) on the MLS stencils.

Kernels, in the order of one step n -> n+1:
  advect                 r^{n+1} = r^n + dt u^n (Eq. 3), with the penetration guard (§3)
  intermediate_velocity  u~ = u^n + dt nu Lap u^n + dt f (Eq. 4); walls u~_w = u_w + dt (f - a_w)
  pressure_rows          row types and right sides of Eq. 7 with Eq. 9 at walls
  project                u^{n+1} = u~ - dt/rho grad p^{n+1} (Eq. 5); ballistic particles
  speeds                 too-fast fluid leaves the flow; the speeds Eq. 30 and the ballistic
                         particles' own dt limit use
  shift                  particle shifting (Xu 2009) with a first-order Taylor velocity fix
  smooth_velocity        XSPH-type velocity filter
  collide                optional pair-collision guard
Why each wall and surface rule is there: docs/solver-notes.md.
"""
import taichi as ti

from .mls import pair_weight
from .rigid import acceleration_at, from_box_frame, to_box_frame, velocity_at

from .fields import (DUMMY, ESCAPED, FLUID, ROW_DIRICHLET, ROW_EXTRAPOLATED, ROW_INTERIOR,
                     ROW_NEUMANN, ROW_NONE, STENCIL_NONE, STENCIL_QUADRATIC, WALL, Fields)

# slots of Fields.diag
D_UMAX, D_SURFACE, D_FALLBACK, D_BALLISTIC, D_PENETRATION, D_NSUM, D_NINTERIOR, \
    D_DRY, D_NAN, D_NAN_AT, D_SHIFT_MAX, D_COLLISIONS, D_FAST, D_FAST_AT, D_FAST_SPEED, \
    D_UMAX_HELD, D_FREE_RATE = range(17)


@ti.data_oriented
class Projection:
    def __init__(self, fields: Fields):
        self.f = fields
        self.dim = fields.dim
        self.slip = ti.field(ti.i32, shape=())   # free-slip tangential velocity at walls
        self.slip[None] = 1
        # shifting at particles without a quadratic fit: 0 shift and correct the velocity,
        # 1 shift without the Taylor velocity fix, 2 leave them alone (scene shifting.sparse)
        self.shift_sparse = ti.field(ti.i32, shape=())
        self.shift_sparse[None] = 0

    # -- analytic walls ---------------------------------------------------------------------
    @ti.func
    def wall_distance(self, x):
        """Signed distance to the nearest wall (positive in the fluid), the unit normal
        pointing into the fluid there, and the solid it belongs to (0 container, b obstacle).
        A rotating solid's box is tested in its own frame (rigid.py), the normal turned back."""
        lo, hi = self.f.box_lo[0], self.f.box_hi[0]
        y = to_box_frame(self.f, 0, x)
        d = 1e30
        body = 0
        n = ti.Vector.zero(float, self.dim)
        for a in ti.static(range(self.dim)):
            if y[a] - lo[a] < d:
                d = y[a] - lo[a]
                n = ti.Vector.zero(float, self.dim)
                n[a] = 1.0
            if (a < self.dim - 1 or self.f.open_top[None] == 0) and hi[a] - y[a] < d:
                d = hi[a] - y[a]
                n = ti.Vector.zero(float, self.dim)
                n[a] = -1.0
        n = from_box_frame(self.f, 0, n)
        for b in range(1, self.f.n_obstacles[None] + 1):
            c = 0.5 * (self.f.box_lo[b] + self.f.box_hi[b])
            h = 0.5 * (self.f.box_hi[b] - self.f.box_lo[b])
            r = to_box_frame(self.f, b, x) - c
            q = ti.abs(r) - h
            qp = ti.max(q, 0.0)
            db = qp.norm()
            nb = ti.Vector.zero(float, self.dim)
            if db > 0.0:           # outside the box: towards the closest point
                nb = qp * ti.math.sign(r) / db
            else:                  # inside: out through the nearest face
                db = q.max()
                for a in ti.static(range(self.dim)):
                    if q[a] == db:
                        nb = ti.Vector.zero(float, self.dim)
                        nb[a] = ti.math.sign(r[a])
            if db < d:
                d = db
                n = from_box_frame(self.f, b, nb)
                body = b
        return d, n, body

    # -- Eq. 3 and the penetration guard -----------------------------------------------------
    @ti.func
    def guarded(self, x, v, guard):
        """Put x back to `guard` from every wall it came closer to (in a corner, one wall
        after the other) and drop v's component into those walls."""
        hit = 0
        for _ in ti.static(range(self.dim)):
            d, n, b = self.wall_distance(x)
            if d < guard * (1.0 - 1e-9):   # the first lattice row sits at 0.5 dx exactly
                x += (guard - d) * n
                vn = (v - velocity_at(self.f, b, x)).dot(n)
                if vn < 0.0:
                    v -= vn * n
                hit = 1
        return x, v, hit

    @ti.kernel
    def move_walls(self):
        """Prescribed motion: every wall and dummy particle moves with its solid by this step's
        displacement and takes its velocity (the walls at t^{n+1}, before the fluid moves); a
        rotating solid turns about its pivot, normals with it."""
        for i in range(self.f.n[None]):
            k = self.f.state[i].kind
            if k == WALL or k == DUMMY:
                b = self.f.state[i].body
                if self.f.body_rot[b]:
                    dR = self.f.body_dR[b]
                    self.f.state[i].x = self.f.body_c[b] + dR @ (self.f.state[i].x
                                                                  - self.f.body_c_old[b])
                    n = dR @ self.f.state[i].normal
                    self.f.state[i].normal = n / ti.max(n.norm(), 1e-30)   # no f32 drift
                else:
                    self.f.state[i].x += self.f.body_step[b]
                self.f.state[i].v = velocity_at(self.f, b, self.f.state[i].x)

    @ti.kernel
    def advect(self, dt: float, guard: float):
        """Move fluid (Eq. 3); a particle closer than `guard` to a wall is put back to that
        distance and loses its velocity into the wall."""
        self.f.diag[D_PENETRATION] = 0.0
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                x, v, hit = self.guarded(self.f.state[i].x + dt * self.f.state[i].v,
                                         self.f.state[i].v, guard)
                if hit:
                    self.f.diag[D_PENETRATION] += 1.0
                self.f.state[i].x = x
                self.f.state[i].v = v

    # -- Eq. 4 -------------------------------------------------------------------------------
    @ti.kernel
    def intermediate_velocity(self, dt: float, nu: float, g: ti.types.vector(3, float)):
        """u~ = u^n + dt nu Lap u^n + dt f for fluid (Eq. 4).  Wall particles: the normal part
        n.(u_w + dt (f - a_w)) consistent with Eq. 9 (else div u~ is spuriously non-zero next
        to a wall at rest), and the tangential part of the fluid next to them (free slip,
        Eq. 8: du_t/dn = 0) -- a wall particle with zero tangential velocity under fluid that
        slides over it reads as a strong expansion in every one-sided stencil (the dam-break
        nose) and sucks the fluid into the floor."""
        f = ti.Vector([g[a] for a in ti.static(range(self.dim))])
        for i in range(self.f.n[None]):
            ut = ti.Vector.zero(float, self.dim)
            if self.f.state[i].kind == FLUID:
                lap = ti.Vector.zero(float, self.dim)
                if nu > 0.0 and self.f.stencil[i] == STENCIL_QUADRATIC:
                    for k in range(self.f.nnbr[i]):
                        lap += self.f.c_lap[i, k] * self.f.state[self.f.nbr[i, k]].v
                ut = self.f.state[i].v + dt * (nu * lap + f)
            self.f.u_tilde[i] = ut
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == WALL:
                n = self.f.state[i].normal
                b = self.f.state[i].body
                xw = self.f.state[i].x
                uw = velocity_at(self.f, b, xw) + dt * (f - acceleration_at(self.f, b, xw))
                un = n.dot(uw)
                avg = ti.Vector.zero(float, self.dim)
                ws = 0.0
                for k in range(self.f.nnbr[i]):
                    j = self.f.nbr[i, k]
                    if self.f.state[j].kind == FLUID:
                        w = pair_weight(self.f, i, j)
                        avg += w * self.f.u_tilde[j]
                        ws += w
                ut = uw
                if ws > 0.0 and self.slip[None]:
                    avg /= ws
                    ut = avg - avg.dot(n) * n + un * n
                self.f.u_tilde[i] = ut

    @ti.func
    def ballistic(self, i, min_support: ti.i32) -> ti.i32:
        """Too thinly supported for a pressure gradient (a splash or a detached tip): it
        flies under gravity alone with p = 0."""
        return self.f.stencil[i] == STENCIL_NONE or self.f.n_usable[i] < min_support

    # -- Eq. 7 with Eq. 9 --------------------------------------------------------------------
    @ti.kernel
    def pressure_rows(self, dt: float, rho: float, g: ti.types.vector(3, float),
                      min_support: ti.i32, extrapolate: ti.i32, volume: float, n0: float):
        """Row types and right sides of Eq. 7 (Eq. 9 at walls).  ``volume`` > 0 adds the
        density-invariance source volume rho/dt^2 (n0 - n_i)/n0 to interior rows (METHOD.md
        §4): where particles have crowded (n_i > n0) the pressure rises and spreads them."""
        f = ti.Vector([g[a] for a in ti.static(range(self.dim))])
        for c in ti.static([D_SURFACE, D_FALLBACK, D_BALLISTIC, D_DRY, D_NSUM, D_NINTERIOR]):
            self.f.diag[c] = 0.0
        for i in range(self.f.n[None]):
            kind = self.f.state[i].kind
            row = ROW_NONE
            rhs = 0.0
            if kind == FLUID:
                st = self.f.stencil[i]
                if self.ballistic(i, min_support):
                    self.f.diag[D_BALLISTIC] += 1.0
                elif st != STENCIL_QUADRATIC:
                    self.f.diag[D_FALLBACK] += 1.0
                if self.f.surface[i] or st != STENCIL_QUADRATIC:
                    row = ROW_DIRICHLET            # p = 0 on the free surface (§2.5)
                    if self.f.surface[i]:
                        self.f.diag[D_SURFACE] += 1.0
                else:
                    row = ROW_INTERIOR
                    div = 0.0
                    for k in range(self.f.nnbr[i]):
                        div += self.f.c_grad[i, k].dot(self.f.u_tilde[self.f.nbr[i, k]])
                    rhs = rho / dt * div
                    if volume > 0.0:
                        rhs += volume * rho / (dt * dt) * (n0 - self.f.nsum[i]) / n0
                    # rounded to 2^-20, so the atomic f64 sum is exact in any order (runs
                    # reproduce their diagnostics bit for bit)
                    self.f.diag[D_NSUM] += ti.round(self.f.nsum[i] * 1048576.0) / 1048576.0
                    self.f.diag[D_NINTERIOR] += 1.0
            elif kind == WALL:
                if self.f.active[i] and extrapolate:
                    row = ROW_EXTRAPOLATED
                    acc = f - acceleration_at(self.f, self.f.state[i].body, self.f.state[i].x)
                    ws = 0.0
                    for k in range(self.f.nnbr[i]):
                        j = self.f.nbr[i, k]
                        if self.f.state[j].kind == FLUID:
                            w = pair_weight(self.f, i, j)
                            rhs += w * rho * acc.dot(self.f.state[i].x - self.f.state[j].x)
                            ws += w
                    if ws > 0.0:
                        rhs /= ws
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

    # -- Eq. 5 -------------------------------------------------------------------------------
    @ti.kernel
    def project(self, dt: float, rho: float, g: ti.types.vector(3, float), clamp: ti.i32,
                min_support: ti.i32):
        f = ti.Vector([g[a] for a in ti.static(range(self.dim))])
        self.f.diag[D_UMAX] = 0.0
        self.f.diag[D_NAN] = 0.0
        for i in range(self.f.n[None]):
            p = self.f.sol[i]
            if self.f.row[i] == ROW_NONE or (clamp and p < 0.0):
                p = 0.0
            self.f.sol[i] = p
            self.f.state[i].p = p
        for i in range(self.f.n[None]):
            kind = self.f.state[i].kind
            if kind == FLUID:
                v = ti.Vector.zero(float, self.dim)
                if self.ballistic(i, min_support):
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

    @ti.kernel
    def speeds(self, limit: float, min_support: ti.i32, cfl_h0: float, free: float,
               half_dx: float):
        """After the projection: fluid faster than ``limit`` (> 0) leaves the flow as ESCAPED
        (frozen, out of every neighbour list; counted in D_FAST, the smallest id and its speed
        in D_FAST_AT / D_FAST_SPEED).  Then the speeds Eq. 30 needs: D_UMAX over all fluid,
        D_UMAX_HELD over fluid with a stencil, and D_FREE_RATE, the largest speed / allowed
        move of a ballistic particle, whose allowed move is ``free`` times its clearance (to
        the nearest fluid or wall particle, less dx/2) but never less than cfl h0: a particle
        that flies under gravity alone needs no stencil accuracy, only not to land in
        anything; with free <= 1/2 it covers at most half the gap a step, so it cannot pass
        a wall or land inside the water."""
        self.f.diag[D_FAST] = 0.0
        self.f.diag[D_FAST_AT] = 2147483647.0
        self.f.diag[D_UMAX] = 0.0
        self.f.diag[D_UMAX_HELD] = 0.0
        self.f.diag[D_FREE_RATE] = 0.0
        for i in range(self.f.n[None]):
            sp = self.f.state[i].v.norm()
            if self.f.state[i].kind == FLUID and limit > 0.0 and sp > limit and sp < 1e30:
                self.f.diag[D_FAST] += 1.0   # (NaN and inf are left to the failure report)
                ti.atomic_min(self.f.diag[D_FAST_AT], ti.cast(self.f.state[i].id, float))
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                speed = self.f.state[i].v.norm()
                if limit > 0.0 and speed > limit and speed < 1e30:
                    if ti.cast(self.f.state[i].id, float) == self.f.diag[D_FAST_AT]:
                        self.f.diag[D_FAST_SPEED] = speed
                    self.f.state[i].kind = ESCAPED
                    self.f.state[i].v = ti.Vector.zero(float, self.dim)
                    self.f.state[i].p = 0.0
                elif speed < 1e30:
                    ti.atomic_max(self.f.diag[D_UMAX], speed)
                    if free > 0.0 and self.ballistic(i, min_support):
                        c = self.f.h0[None]
                        xi = self.f.state[i].x
                        for k in range(self.f.nnbr[i]):
                            j = self.f.nbr[i, k]
                            kj = self.f.state[j].kind
                            if j != i and (kj == FLUID or kj == WALL):
                                c = ti.min(c, (self.f.state[j].x - xi).norm())
                        move = ti.max(cfl_h0, free * (c - half_dx))
                        ti.atomic_max(self.f.diag[D_FREE_RATE], speed / move)
                    else:
                        ti.atomic_max(self.f.diag[D_UMAX_HELD], speed)

    # -- particle shifting (METHOD.md §4) ---------------------------------------------------
    @ti.kernel
    def shift(self, coefficient: float, alpha: float, limit: float, dx: float, guard: float):
        """Particle shifting after Xu et al. (2009): dr_i = C alpha sum_j (rbar_i/r_ij)^2 e_ij
        over fluid and wall neighbours closer than 2 dx (e_ij = unit vector from j to i,
        rbar_i their mean distance, alpha = U_max dt); on the free surface only the tangential
        part. Then the first-order Taylor fix u_i += (dr_i . grad) u_i."""
        self.f.diag[D_SHIFT_MAX] = 0.0
        for i in range(self.f.n[None]):
            dr = ti.Vector.zero(float, self.dim)
            st = self.f.stencil[i]
            if self.f.state[i].kind == FLUID and st != STENCIL_NONE and \
                    (st == STENCIL_QUADRATIC or self.shift_sparse[None] < 2):
                xi = self.f.state[i].x
                R = ti.Vector.zero(float, self.dim)
                rsum, cnt = 0.0, 0
                for k in range(1, self.f.nnbr[i]):
                    j = self.f.nbr[i, k]
                    r = xi - self.f.state[j].x
                    d = r.norm()
                    kj = self.f.state[j].kind
                    if kj != DUMMY and kj != ESCAPED and d < 2.0 * dx and d > 0.0:
                        rsum += d
                        cnt += 1
                        R += r / (d * d * d)
                if cnt > 0:
                    rbar = rsum / cnt
                    dr = coefficient * alpha * rbar * rbar * R
                if self.f.surface[i]:
                    gn = self.f.grad_n[i]
                    nrm = -gn / ti.max(gn.norm(), 1e-30)   # outward surface normal
                    dr -= dr.dot(nrm) * nrm
                m = dr.norm()
                if m > limit:
                    dr *= limit / m
                ti.atomic_max(self.f.diag[D_SHIFT_MAX], dr.norm())
            self.f.shift[i] = dr
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                dr = self.f.shift[i]
                du = ti.Vector.zero(float, self.dim)
                if self.f.stencil[i] == STENCIL_QUADRATIC or self.shift_sparse[None] == 0:
                    for k in range(self.f.nnbr[i]):
                        du += dr.dot(self.f.c_grad[i, k]) * self.f.state[self.f.nbr[i, k]].v
                self.f.u_tilde[i] = self.f.state[i].v + du   # u_tilde as scratch
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                x = self.f.state[i].x + self.f.shift[i]
                d, n, b = self.wall_distance(x)
                if d >= guard:   # never shift a particle through the wall guard
                    self.f.state[i].x = x
                    self.f.state[i].v = self.f.u_tilde[i]

    @ti.kernel
    def collide(self, distance: float, restitution: float, guard: float, first: ti.i32):
        """Pair collision guard (after Koshizuka's MPS collision model): fluid pairs closer
        than `distance` lose (1 + e)/2 of their approaching normal relative velocity and are
        pushed apart to that distance.  Pile-ups closer than ~dx/2 make every MLS stencil
        around them ill-conditioned (the corner impacts of the dam break).  Each particle
        takes half of a pair's push, and the penetration guard then undoes what a wall
        forbids: a particle pinned in a corner keeps its place, and its partner keeps coming
        at (1 - e)/2 of its speed.  Further passes (``first`` = 0; the pairs are counted in
        the first) push the partner again."""
        if first:
            self.f.diag[D_COLLISIONS] = 0.0
        for i in range(self.f.n[None]):
            dv = ti.Vector.zero(float, self.dim)
            dx = ti.Vector.zero(float, self.dim)
            if self.f.state[i].kind == FLUID:
                xi, vi = self.f.state[i].x, self.f.state[i].v
                for k in range(1, self.f.nnbr[i]):
                    j = self.f.nbr[i, k]
                    if self.f.state[j].kind == FLUID:
                        r = xi - self.f.state[j].x
                        d = r.norm()
                        if d < distance:
                            e = ti.Vector.zero(float, self.dim)
                            if d > 1e-9 * distance:
                                e = r / d
                            else:   # coincident (clamped into one corner point): split by id
                                e[0] = ti.math.sign(ti.cast(self.f.state[i].id - self.f.state[j].id, float))
                            vn = (vi - self.f.state[j].v).dot(e)
                            if vn < 0.0:
                                dv -= 0.5 * (1.0 + restitution) * vn * e
                            dx += 0.5 * (distance - d) * e
                            if first:
                                self.f.diag[D_COLLISIONS] += 1.0
            self.f.u_tilde[i] = dv
            self.f.shift[i] = dx
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                x, v, hit = self.guarded(self.f.state[i].x + self.f.shift[i],
                                         self.f.state[i].v + self.f.u_tilde[i], guard)
                self.f.state[i].x = x
                self.f.state[i].v = v

    @ti.kernel
    def smooth_velocity(self, eps: float):
        """XSPH-type filter u_i += eps sum_j w_ij (u_j - u_i) / sum_j w_ij over fluid
        neighbours: damps the particle-scale velocity noise that disorders the cloud."""
        for i in range(self.f.n[None]):
            du = ti.Vector.zero(float, self.dim)
            if self.f.state[i].kind == FLUID and self.f.stencil[i] != STENCIL_NONE:
                ws = 0.0
                for k in range(self.f.nnbr[i]):
                    j = self.f.nbr[i, k]
                    if self.f.state[j].kind == FLUID:
                        w = pair_weight(self.f, i, j)
                        du += w * (self.f.state[j].v - self.f.state[i].v)
                        ws += w
                du *= eps / ti.max(ws, 1e-30)
            self.f.u_tilde[i] = du
        for i in range(self.f.n[None]):
            if self.f.state[i].kind == FLUID:
                self.f.state[i].v += self.f.u_tilde[i]
