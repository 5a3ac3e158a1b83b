"""Matrix-free BiCGSTAB (van der Vorst 1992) over the stencil operator, right-preconditioned.

The operator is (A x)_i = sum_k c_row[i, k] x[c_col[i, k]] over the row's non-zero
coefficients; a row with none (dummies, dry walls, the free surface) is the identity.  Each
row and its right side are scaled by the row's diagonal once, before the solve
(``PressureRows.assemble``), so the residual is that of the scaled system.
With a preconditioner M (``multigrid.CellMultigrid``) the iteration solves A M^-1 y = b,
x = M^-1 y: the residual it tests is still the true one of the scaled system.  Without one it
is plain BiCGSTAB on the scaled system (Jacobi preconditioning).

One iteration is two launches (each an operator application and the vector updates that
follow it, the dot products fused into them) and, preconditioned, two applications of M; with
serial loops and the multigrid (``CellMultigrid.fused``) the whole iteration is one launch
(``_iteration``), the same operations in the same order; the scalars (rho,
alpha, omega, the dots) live in a field.  The solve stops at the first iteration whose
residual is under the tolerance: once r.r <= tol^2 b.b every operation of an iteration is
skipped on the device (its loops run over no rows), so the host may read the residual only
every ``check_every`` iterations, and the iterations it launched past convergence change
nothing (on a GPU the preconditioner still runs in them).  A CPU reads after every iteration,
which costs microseconds there.  Dot products are summed per block of rows and then in block
order, so a solve gives the same bits on every run.  The sums and scalars are in the
accumulation precision (``Fields.acc``: f64, also in an f32 run, but on Vulkan), the vectors
and their updates in the working precision.
"""
import math
from dataclasses import dataclass

import taichi as ti

from .. import backend
from ..fields import Fields

#: iterations between the host's reads of the residual on a GPU (``BiCGSTAB.solve``)
CHECK_EVERY_GPU = 4

# slots of Fields.scalars
RHO, ALPHA, OMEGA, R0V, TS, TT, RR, BB, RHO_NEW, BREAK, TOL2, ITS = range(12)


@dataclass
class SolveResult:
    converged: bool
    iterations: int
    residual: float          # ||b - A x|| / ||b|| of the scaled system
    restarts: int

    def describe(self) -> str:
        state = "converged" if self.converged else "did NOT converge"
        return (f"BiCGSTAB {state} after {self.iterations} iterations, relative residual "
                f"{self.residual:.3e}" + (f", {self.restarts} restarts" if self.restarts else ""))


@ti.data_oriented
class BiCGSTAB:
    def __init__(self, fields: Fields):
        self.f = fields
        k = fields.kr
        self.r, self.r0, self.p, self.v, self.s, self.t, self.ph, self.sh = (
            k[n] for n in ("r", "r0", "p", "v", "s", "t", "ph", "sh"))
        self.x, self.b, self.sc = fields.sol, fields.rhs, fields.scalars
        self.gpu = backend.current().is_gpu
        fields.lanes[None] = fields.max_lanes if self.gpu else 1

    @ti.func
    def apply(self, src: ti.template(), i):
        s = 0.0
        if self.f.ncol[i] == 0:        # an identity row (PressureRows._compact)
            s = src[i]
        for k in range(self.f.ncol[i]):
            s += self.f.c_row[i, k] * src[self.f.c_col[i, k]]
        return s

    @ti.kernel
    def matvec(self, src: ti.template(), dst: ti.template()):
        for i in range(self.f.n[None]):
            dst[i] = self.apply(src, i)

    @ti.func
    def going(self) -> ti.i32:
        """1 until the residual is under the tolerance (r.r <= tol^2 b.b), then 0."""
        return ti.cast(self.sc[RR] > self.sc[TOL2], ti.i32)

    @ti.func
    def live_rows(self):
        """The rows an iteration's vector loops run over: all, or none once converged."""
        return self.f.n[None] * self.going()

    @ti.func
    def live_blocks(self):
        return self.blocks() * self.going()

    # Reductions: each block of B rows sums serially into partials[b, c], then the partials
    # are added in block order: the same sum on every run and thread count (an atomic
    # top-level sum is not, and made whole runs irreproducible).  The block sums go by lanes
    # (Fields.lanes): lane l adds its run of consecutive blocks, then the lanes are added in
    # order.  A CPU has one lane (the plain block-order sum, serial); a GPU about
    # sqrt(blocks), in parallel, so no GPU thread adds every block.
    @ti.func
    def rows(self, b):
        B = ti.static(self.f.block)
        return b * B, ti.min((b + 1) * B, self.f.n[None])

    @ti.func
    def blocks(self):
        return (self.f.n[None] + self.f.block - 1) // self.f.block

    @ti.func
    def zero(self):
        """0 in the accumulation precision (f64 also in an f32 run, but on Vulkan)."""
        return ti.cast(0.0, self.f.acc)

    @ti.func
    def wide(self, x):
        """A term of a sum in the accumulation precision (the product too, not just the sum)."""
        return ti.cast(x, self.f.acc)

    @ti.func
    def narrow(self, x):
        """A scalar (alpha, omega, beta) in the working precision for the vector updates:
        vectors are updated in their own precision, only sums are wide."""
        return ti.cast(x, float)

    @ti.func
    def total(self, c: ti.template(), slot: ti.template(), go):
        """sc[slot] = the sum of partials[:, c] (``go`` 0: nothing, the solve has converged)."""
        nb, lanes = self.blocks(), self.f.lanes[None]
        per = (nb + lanes - 1) // lanes
        if ti.static(not self.gpu):
            ti.loop_config(serialize=True)
        for lane in range(lanes * go):
            s = self.zero()
            for b in range(lane * per, ti.min((lane + 1) * per, nb)):
                s += self.f.partials[b, c]
            self.f.lane_sums[lane, c] = s
        ti.loop_config(serialize=True)
        for _ in range(go):
            s = self.zero()
            for lane in range(lanes):
                s += self.f.lane_sums[lane, c]
            self.sc[slot] = s

    @ti.kernel
    def _start(self, tol: float, fresh: ti.i32):
        """r = b - A x, r0 = p = r, rho = r0.r, bb = b.b, and the stopping level tol^2 b.b;
        ``fresh``: a new solve (its iteration count from 0), else a restart."""
        self.sc[BREAK] = 0.0
        if fresh:
            self.sc[ITS] = 0.0
        for b in range(self.blocks()):
            lo, hi = self.rows(b)
            rr, bb = self.zero(), self.zero()
            for i in range(lo, hi):
                ri = self.b[i] - self.apply(self.x, i)
                self.r[i] = ri
                self.r0[i] = ri
                self.p[i] = ri
                rr += self.wide(ri) * ri
                bb += self.wide(self.b[i]) * self.b[i]
            self.f.partials[b, 0] = rr
            self.f.partials[b, 1] = bb
        self.total(0, RHO, 1)
        self.total(0, RR, 1)
        self.total(1, BB, 1)
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.sc[TOL2] = self.wide(tol) * tol * self.sc[BB]

    @ti.func
    def _matvec_dot(self, ph: ti.template()):
        """v = A ph (ph = M^-1 p), r0.v"""
        go = self.going()
        for b in range(self.live_blocks()):
            lo, hi = self.rows(b)
            s = self.zero()
            for i in range(lo, hi):
                vi = self.apply(ph, i)
                self.v[i] = vi
                s += self.wide(self.r0[i]) * vi
            self.f.partials[b, 0] = s
        self.total(0, R0V, go)

    @ti.func
    def _s_update(self):
        """alpha = rho / r0.v, s = r - alpha v"""
        alpha = 0.0                    # (unread once converged: the loop has no rows)
        if self.going():
            if self.sc[R0V] != 0.0:
                alpha = self.narrow(self.sc[RHO] / self.sc[R0V])
            else:
                self.sc[BREAK] = 1.0
            self.sc[ALPHA] = alpha
        for i in range(self.live_rows()):
            self.s[i] = self.r[i] - alpha * self.v[i]

    @ti.func
    def _matvec_dots(self, sh: ti.template()):
        """t = A sh (sh = M^-1 s), t.s, t.t"""
        go = self.going()
        for b in range(self.live_blocks()):
            lo, hi = self.rows(b)
            ts, tt = self.zero(), self.zero()
            for i in range(lo, hi):
                ti_ = self.apply(sh, i)
                self.t[i] = ti_
                ts += self.wide(ti_) * self.s[i]
                tt += self.wide(ti_) * ti_
            self.f.partials[b, 0] = ts
            self.f.partials[b, 1] = tt
        self.total(0, TS, go)
        self.total(1, TT, go)

    @ti.func
    def _x_r_update(self, ph: ti.template(), sh: ti.template()):
        """omega = t.s / t.t, x += alpha ph + omega sh, r = s - omega t, rho' = r0.r, r.r;
        one more iteration counted"""
        go = self.going()
        omega = 0.0
        if go:
            if self.sc[TT] > 0.0:
                omega = self.narrow(self.sc[TS] / self.sc[TT])
            if omega == 0.0:
                self.sc[BREAK] = 1.0
            self.sc[OMEGA] = omega
            self.sc[ITS] += 1.0
        alpha = self.narrow(self.sc[ALPHA])
        for b in range(self.live_blocks()):
            lo, hi = self.rows(b)
            rn, rr = self.zero(), self.zero()
            for i in range(lo, hi):
                self.x[i] += alpha * ph[i] + omega * sh[i]
                ri = self.s[i] - omega * self.t[i]
                self.r[i] = ri
                rn += self.wide(self.r0[i]) * ri
                rr += self.wide(ri) * ri
            self.f.partials[b, 0] = rn
            self.f.partials[b, 1] = rr
        self.total(0, RHO_NEW, go)
        self.total(1, RR, go)

    @ti.func
    def _p_update(self):
        """beta = (rho'/rho)(alpha/omega), p = r + beta (p - omega v) (not needed, and not
        made, once converged)"""
        beta = 0.0
        if self.going():
            if self.sc[RHO] != 0.0 and self.sc[OMEGA] != 0.0:
                beta = self.narrow((self.sc[RHO_NEW] / self.sc[RHO]) *
                                   (self.sc[ALPHA] / self.sc[OMEGA]))
            else:
                self.sc[BREAK] = 1.0
            self.sc[RHO] = self.sc[RHO_NEW]
        omega = self.narrow(self.sc[OMEGA])
        for i in range(self.live_rows()):
            self.p[i] = self.r[i] + beta * (self.p[i] - omega * self.v[i])

    # An iteration's two halves, each one launch: the preconditioner runs between them.
    @ti.kernel
    def _half1(self, ph: ti.template()):
        self._matvec_dot(ph)
        self._s_update()

    @ti.kernel
    def _half2(self, ph: ti.template(), sh: ti.template()):
        self._matvec_dots(sh)
        self._x_r_update(ph, sh)
        self._p_update()

    @ti.kernel
    def _iteration(self, mg: ti.template(), levels: ti.i32):
        """One preconditioned iteration in one launch (``mg.fused()``: serial loops)."""
        mg.cycle(self.p, self.ph, levels)
        self._matvec_dot(self.ph)
        self._s_update()
        mg.cycle(self.s, self.sh, levels)
        self._matvec_dots(self.sh)
        self._x_r_update(self.ph, self.sh)
        self._p_update()

    def solve(self, tol: float = 1e-6, max_iterations: int = 1000,
              check_every: int = None, max_restarts: int = 5, precond=None) -> SolveResult:
        """Solve A x = b from the current x (warm start) to ||r|| <= tol ||b||, stopping at the
        first iteration there; ``precond``: an object whose ``apply(src, dst)`` gives
        dst = M^-1 src (set up for this system).  ``check_every``: iterations between the
        host's reads of the residual (default: 1 on a CPU, where a read costs microseconds and
        an unneeded preconditioner application milliseconds; CHECK_EVERY_GPU on a GPU, where a
        read waits for the device)."""
        if check_every is None:
            check_every = CHECK_EVERY_GPU if self.gpu else 1
        ph, sh = (self.ph, self.sh) if precond is not None else (self.p, self.s)
        self._start(tol, 1)
        bnorm = math.sqrt(self.sc[BB])
        if bnorm == 0.0:
            self.x.fill(0.0)
            return SolveResult(True, 0, 0.0, 0)
        rr, tol2 = self.sc[RR], self.sc[TOL2]
        launched, restarts = 0, 0
        fused = precond is not None and precond.fused()
        while rr > tol2 and launched < max_iterations:     # (NaN: not > tol2, stops)
            for _ in range(min(check_every, max_iterations - launched)):
                if fused:
                    self._iteration(precond, precond.levels)
                else:
                    if precond is not None:
                        precond.apply(self.p, ph)
                    self._half1(ph)
                    if precond is not None:
                        precond.apply(self.s, sh)
                    self._half2(ph, sh)
                launched += 1
            rr = self.sc[RR]
            if not math.isfinite(rr):
                break
            if self.sc[BREAK] != 0.0 and rr > tol2:
                # breakdown (rho, r0.v or omega vanished): restart from the current iterate
                if restarts >= max_restarts:
                    break
                restarts += 1
                self._start(tol, 0)
                rr = self.sc[RR]
        res = math.sqrt(rr) / bnorm if math.isfinite(rr) else rr
        return SolveResult(bool(rr <= tol2), int(self.sc[ITS]), res, restarts)
