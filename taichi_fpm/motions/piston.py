"""Goring's solitary-wave piston (paper Eqs. 32-36)."""
from __future__ import annotations

import math

import numpy as np

from .base import Translation, _finite, _out, _positive, _sech2


# -- solitary-wave piston -----------------------------------------------------------------------
class PistonSolitary(Translation):
    r"""Goring's solitary-wave piston, Lu et al. (2016) Eqs. 32-36.

    With eps = H/d, k = sqrt(3H / (4 d^3)) (the sech^2 wavenumber of Eq. 32) and
    a = d sqrt(4H / (3d)) = sqrt(4 H d / 3) (= H / (k d)), Eq. 33 is the implicit relation

        xi(tau) = a tanh(k (C tau - xi)),         tau = time from the stroke's mid-point,

    odd in tau, xi -> +-a as tau -> +-inf, so the stroke is S = 2a (Eq. 34). Eq. 35 truncates it
    at T = (2 / (C k)) (3.8 + eps), and Eq. 36 is the same curve shifted to start near 0:
    zeta(t) = a + xi(t - T/2) (substitute zeta - S/2 = xi, t - T/2 = tau in Eq. 36).

    Solving: with u = C tau - xi, Eq. 33 reads h(u) = u + a tanh(k u) - C tau = 0, with
    h'(u) = 1 + eps sech^2(k u) in [1, 1 + eps]: h is strictly increasing, the root is bracketed
    by [C tau - a, C tau + a], and Newton converges from the start for eps < 1. It is solved per
    call by Newton safeguarded by bisection on that bracket, to ~4 ulp of |C tau| + a, and
    xi = a tanh(k u) (no cancellation for large |tau|).

    Velocity (derivation): write F(u) = a tanh(k u), so xi = F(u) with u = C tau - xi. Then
    dxi/dtau = F'(u) (C - dxi/dtau), hence

        dxi/dtau = C F' / (1 + F'),     F'(u) = a k sech^2(k u) = eps sech^2(k u),

    i.e. dxi/dtau = C eta / (d + eta) with eta = H sech^2(k u) the wave elevation at the paddle
    (Goring's paddle law: the paddle moves with the depth-averaged fluid velocity). Its maximum,
    at tau = 0 (u = 0, eta = H), is C H / (d + H).
    Acceleration: du/dtau = C - dxi/dtau = C / (1 + F'), so
    d2xi/dtau2 = C F'' (du/dtau) / (1 + F')^2 = C^2 F'' / (1 + F')^3, with
    F''(u) = -2 eps k sech^2(k u) tanh(k u).

    Start at rest: Eq. 36 at t = 0 is zeta0 = a (1 + tanh(k u0)) with k u0 ~ -3.8 (the
    "+ H/d" in Eq. 35 exactly offsets the -xi in the argument), so zeta0 ~ 5.0e-4 S, not 0, and
    by oddness zeta(T) = S - zeta0; the paddle speed there is ~ 2e-3 of the peak. Two options:

    - ``tail="subtract"`` (default): displacement = (zeta(t) - zeta0) * S / (S - 2 zeta0), so the
      paddle starts exactly at 0 and stops exactly at S, with no jump in position; velocity and
      acceleration are Eq. 36's times the factor ``scale`` = S / (S - 2 zeta0) (1 + ~1e-3). The
      velocity still jumps from 0 to ~2e-3 of the peak at the start and back at the end
      (inherent in the paper's truncation).
    - ``tail="keep"``: displacement = zeta(t) of Eq. 36 exactly for start <= t <= start + T,
      at rest at zeta0 before and at S - zeta0 after (continuous, not exactly 0 and S).

    Outside [start, start + T] the paddle is at rest (velocity and acceleration 0).
    ``zeta36(t)`` gives the raw Eq. 36 solution (local time, no truncation) for checks.
    """

    def __init__(self, H: float, d: float, g: float = 9.81, axis: int = 0, start: float = 0.0,
                 dim: int = 2, tail: str = "subtract"):
        self.H = _positive("H", H)
        self.d = _positive("d", d)
        self.g = _positive("g", g)
        self.start = _finite("start", start)
        if tail not in ("subtract", "keep"):
            raise ValueError(f"tail must be 'subtract' or 'keep', got {tail!r}")
        self.tail = tail
        self._init_axis(axis, dim)
        self.eps = self.H / self.d
        self.k = math.sqrt(3.0 * self.H / (4.0 * self.d ** 3))
        self.a = self.d * math.sqrt(4.0 * self.H / (3.0 * self.d))       # S/2, Eq. 33's factor
        self.C = math.sqrt(self.g * (self.H + self.d))
        self.S = 2.0 * self.d * math.sqrt(4.0 * self.H / (3.0 * self.d))  # Eq. 34
        self.T = 2.0 / self.C * math.sqrt(4.0 * self.d ** 3 / (3.0 * self.H)) * (3.8 + self.eps)
        self.zeta0 = float(self.zeta36(0.0))
        self.scale = self.S / (self.S - 2.0 * self.zeta0) if tail == "subtract" else 1.0
        self.peak_velocity = self.scale * self.C * self.H / (self.d + self.H)

    # raw Goring solution, tau measured from the stroke's mid-point
    def _solve_u(self, tau):
        """Root u of u + a tanh(k u) = C tau (vectorised; Newton with a bisection safeguard)."""
        tau = np.asarray(tau, dtype=np.float64)
        a, k, eps = self.a, self.k, self.eps
        ct = self.C * tau
        lo, hi = ct - a, ct + a
        u = ct - a * np.tanh(k * ct / (1.0 + eps))
        tol = 4.0 * np.finfo(float).eps * (np.abs(ct) + a)
        for _ in range(100):
            th = np.tanh(k * u)
            h = u + a * th - ct
            lo = np.where(h <= 0, u, lo)
            hi = np.where(h >= 0, u, hi)
            step = h / (1.0 + eps * _sech2(k * u))
            un = u - step
            bad = (un <= lo) | (un >= hi)
            un = np.where(bad, 0.5 * (lo + hi), un)
            done = np.abs(un - u) <= tol
            u = un
            if np.all(done):
                break
        else:  # pragma: no cover - h is monotone and bracketed: cannot happen
            raise RuntimeError("PistonSolitary: Newton iteration did not converge")
        return u

    def _xi(self, tau):
        return self.a * np.tanh(self.k * self._solve_u(tau))

    def _dxi(self, tau):
        fp = self.eps * _sech2(self.k * self._solve_u(tau))
        return self.C * fp / (1.0 + fp)

    def _ddxi(self, tau):
        ku = self.k * self._solve_u(tau)
        fp = self.eps * _sech2(ku)
        fpp = -2.0 * self.eps * self.k * _sech2(ku) * np.tanh(ku)
        return self.C ** 2 * fpp / (1.0 + fp) ** 3

    def zeta36(self, t_local):
        """Eq. 36's zeta at local time t_local = t - start (no truncation, no tail removal)."""
        return _out(t_local, self.a + self._xi(np.asarray(t_local, float) - 0.5 * self.T))

    def _local(self, t):
        s = np.asarray(t, dtype=np.float64) - self.start
        return np.clip(s, 0.0, self.T), (s >= 0) & (s <= self.T)

    def _q(self, t):
        s, _ = self._local(t)
        z = self.a + self._xi(s - 0.5 * self.T)
        return (z - self.zeta0) * self.scale if self.tail == "subtract" else z

    def _dq(self, t):
        s, inside = self._local(t)
        return np.where(inside, self.scale * self._dxi(s - 0.5 * self.T), 0.0)

    def _ddq(self, t):
        s, inside = self._local(t)
        return np.where(inside, self.scale * self._ddxi(s - 0.5 * self.T), 0.0)
