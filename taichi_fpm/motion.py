"""Prescribed rigid motions (kinematics only) for moving walls: wave-maker, sway, roll, tables.

Pure numpy (no Taichi, no scipy). The solver moves a group of wall particles rigidly with one
of these objects; every motion has the same *uniform* point API, so the solver can treat all
of them alike:

- ``transform(x0, t)``          positions at time t of the points whose *reference* positions
                                are ``x0`` (N, dim) (reference = zero displacement / zero angle;
                                for every default motion below this is the t = 0 configuration,
                                see "initial offset" below);
- ``point_velocity(x_t, t)``    velocity (N, dim) of the material points currently at ``x_t``;
- ``point_acceleration(x_t, t)`` their acceleration (N, dim), centripetal terms included.

Translations (``is_rotation = False``) also have ``displacement(t)``, ``velocity(t)``,
``acceleration(t)``: arrays (dim,) for a scalar t, (n, dim) for an array of n times; the motion
is along the coordinate axis ``axis``. Rotations (``is_rotation = True``) have ``angle(t)``,
``angular_velocity(t)``, ``angular_acceleration(t)`` (radians, rad/s, rad/s^2 about ``axis``;
float for a scalar t, array for an array), ``pivot`` and ``rotation_matrix(t)``. A rotation's
point velocity is omega x r and its acceleration alpha x r + omega x (omega x r), r = x_t - pivot.

Sign of rotations: in 2D a positive angle is counter-clockwise in the (x, y) plane (y up), about
the out-of-plane axis +z. In 3D the rotation axis defaults to the y axis *oriented as -y*, so
that a positive angle turns +x toward +z (up), the same visual sense as 2D when the 2D scene is
the x-z section of the 3D one (right-hand rule about the given axis; pass ``axis=(0, 1, 0)`` for
the opposite sense).

Initial offset: ``transform`` is relative to the reference configuration. A motion whose
displacement or angle at t = 0 is not zero (a sway or roll with a phase and no ramp, a table
whose first value is not 0) moves its points by that offset at t = 0; the solver should build
the geometry in the reference configuration and apply ``transform(x0, 0)`` at the start.
Before t = 0 (before ``start`` for the piston) every motion is at rest at its t = 0 position.

Motions
-------
``PistonSolitary(H, d, g=9.81, axis=0, start=0.0, dim=2, tail="subtract")``
    Goring's solitary-wave piston as in Lu et al. (2016) Eqs. 33-36; see its docstring for the
    velocity derivation and the start-at-rest convention. Attributes ``S`` (stroke, Eq. 34),
    ``T`` (duration, Eq. 35), ``C`` (wave speed sqrt(g(H + d))).
``Sway(amplitude, period, phase=0.0, ramp_periods=2.0, axis=0, dim=2)``
    x(t) = A(t) sin(2 pi t / T + phase), A ramped linearly from 0 to ``amplitude`` over
    ``ramp_periods`` periods.
``Roll(amplitude_deg, period, pivot, phase=0.0, ramp_periods=0.0, axis=None)``
    theta(t) = A(t) sin(2 pi t / T + phase) about ``pivot`` (dim = len(pivot)).
``Table(path_or_arrays, kind="displacement"|"angle", column=None, ...)``
    a recorded series (CSV with a header row), interpolated by a C^2 cubic spline.

``make_motion(spec, dim, base_dir=None)`` builds one from a plain dict (the scene's YAML).
Keys, by ``type`` (required keys marked *, others optional with the default shown):

- ``piston_solitary``: ``depth``* (m); exactly one of ``height_ratio`` (H/d) or ``height``
  (H, m); ``g`` = 9.81; ``axis`` = 0; ``start`` = 0.0 (s); ``tail`` = "subtract" | "keep".
- ``sway``: ``amplitude``* (m), ``period``* (s), ``phase`` = 0.0 (rad),
  ``ramp_periods`` = 2.0, ``axis`` = 0.
- ``roll``: ``amplitude_deg``* (degrees), ``period``* (s), ``pivot``* (list of dim floats),
  ``phase`` = 0.0 (rad), ``ramp_periods`` = 0.0, ``axis`` (3D only: 0/1/2 or a 3-vector;
  default -y as above).
- ``table``: ``file``* (CSV path, relative paths against ``base_dir``), ``kind`` =
  "displacement" | "angle", ``column`` (value column name or index; default: the only column
  besides time, or one named ``value``), ``time_column`` (default ``t``/``time``, else the
  first), ``axis`` (translation: coordinate index, default 0; rotation: as for ``roll``),
  ``pivot`` (required for kind "angle"), ``units`` = "deg" | "rad" (kind "angle", default deg).

Any other key, a missing required key or a bad value raises ValueError naming the key.
"""
from __future__ import annotations

import csv
import math
import os
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "Motion",
    "Translation",
    "Rotation",
    "PistonSolitary",
    "Sway",
    "Roll",
    "Table",
    "make_motion",
]


# -- helpers ------------------------------------------------------------------------------------
def _out(t, v):
    """Return v as a float for a scalar t, else as an array of t's shape."""
    return float(v) if np.ndim(t) == 0 else np.asarray(v, dtype=np.float64)


def _sech2(z):
    """sech^2 z without overflow or cancellation for large |z|."""
    e = np.exp(-2.0 * np.abs(z))
    return 4.0 * e / (1.0 + e) ** 2


def _positive(name: str, v) -> float:
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be positive and finite, got {v}")
    return v


def _finite(name: str, v) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _ramp(t, ramp_time: float):
    """Ramp factor r(t) in [0, 1] and its derivative (right-continuous at 0 and ramp_time)."""
    t = np.asarray(t, dtype=np.float64)
    if ramp_time <= 0:
        return np.where(t >= 0, 1.0, 0.0), np.zeros_like(t)
    r = np.clip(t / ramp_time, 0.0, 1.0)
    dr = np.where((t >= 0) & (t < ramp_time), 1.0 / ramp_time, 0.0)
    return r, dr


# -- base classes -------------------------------------------------------------------------------
class Motion:
    """Common interface: ``dim``, ``is_rotation``, ``transform``, ``point_velocity``,
    ``point_acceleration``. Subclasses provide a scalar profile q(t) (displacement along an
    axis, or an angle) and its first two time derivatives via ``_q``, ``_dq``, ``_ddq``
    (vectorised over t)."""

    dim: int
    is_rotation: bool = False

    def _q(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _dq(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _ddq(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _points(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"points must have shape (N, {self.dim}), got {x.shape}")
        return x

    @staticmethod
    def _scalar_t(t) -> float:
        if np.ndim(t) != 0:
            raise ValueError("transform/point_velocity/point_acceleration take a scalar time")
        return float(t)


class Translation(Motion):
    """Rigid translation along coordinate axis ``axis`` of a ``dim``-dimensional space."""

    is_rotation = False

    def _init_axis(self, axis: int, dim: int) -> None:
        dim = int(dim)
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        axis = int(axis)
        if not 0 <= axis < dim:
            raise ValueError(f"axis must be in 0..{dim - 1}, got {axis}")
        self.dim, self.axis = dim, axis
        self.direction = np.zeros(dim)
        self.direction[axis] = 1.0

    def _vec(self, t, q):
        q = np.asarray(q, dtype=np.float64)
        return np.multiply.outer(q, self.direction)

    def displacement(self, t) -> np.ndarray:
        return self._vec(t, self._q(t))

    def velocity(self, t) -> np.ndarray:
        return self._vec(t, self._dq(t))

    def acceleration(self, t) -> np.ndarray:
        return self._vec(t, self._ddq(t))

    def transform(self, x0, t) -> np.ndarray:
        return self._points(x0) + self.displacement(self._scalar_t(t))

    def point_velocity(self, x_t, t) -> np.ndarray:
        x = self._points(x_t)
        return np.broadcast_to(self.velocity(self._scalar_t(t)), x.shape).copy()

    def point_acceleration(self, x_t, t) -> np.ndarray:
        x = self._points(x_t)
        return np.broadcast_to(self.acceleration(self._scalar_t(t)), x.shape).copy()


def _rotation_axis(axis, dim: int):
    if dim == 2:
        if axis is not None:
            raise ValueError("axis: a 2D rotation is always about the out-of-plane axis; "
                             "leave it unset")
        return None
    if axis is None:
        return np.array([0.0, -1.0, 0.0])
    if np.ndim(axis) == 0:
        i = int(axis)
        if not 0 <= i < 3 or float(axis) != i:
            raise ValueError(f"axis must be 0, 1, 2 or a 3-vector, got {axis}")
        n = np.zeros(3)
        n[i] = 1.0
        return n
    n = np.asarray(axis, dtype=np.float64)
    if n.shape != (3,) or not np.isfinite(n).all() or np.linalg.norm(n) == 0:
        raise ValueError(f"axis must be a non-zero finite 3-vector, got {axis}")
    return n / np.linalg.norm(n)


class Rotation(Motion):
    """Rigid rotation by angle q(t) about a fixed ``pivot`` (2D: about +z; 3D: about ``axis``)."""

    is_rotation = True

    def _init_pivot(self, pivot, axis) -> None:
        p = np.asarray(pivot, dtype=np.float64)
        if p.ndim != 1 or p.size not in (2, 3) or not np.isfinite(p).all():
            raise ValueError(f"pivot must be 2 or 3 finite coordinates, got {pivot}")
        self.pivot = p
        self.dim = p.size
        self.axis = _rotation_axis(axis, self.dim)

    def angle(self, t):
        return _out(t, self._q(t))

    def angular_velocity(self, t):
        return _out(t, self._dq(t))

    def angular_acceleration(self, t):
        return _out(t, self._ddq(t))

    def rotation_matrix(self, t) -> np.ndarray:
        th = float(self._q(self._scalar_t(t)))
        c, s = math.cos(th), math.sin(th)
        if self.dim == 2:
            return np.array([[c, -s], [s, c]])
        n = self.axis
        nx = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
        return c * np.eye(3) + s * nx + (1.0 - c) * np.outer(n, n)

    def _cross(self, w: float, r: np.ndarray) -> np.ndarray:
        """(w * axis) x r for rows r."""
        if self.dim == 2:
            return w * np.column_stack([-r[:, 1], r[:, 0]])
        return w * np.cross(self.axis, r)

    def transform(self, x0, t) -> np.ndarray:
        x0 = self._points(x0)
        return self.pivot + (x0 - self.pivot) @ self.rotation_matrix(t).T

    def point_velocity(self, x_t, t) -> np.ndarray:
        r = self._points(x_t) - self.pivot
        return self._cross(float(self._dq(self._scalar_t(t))), r)

    def point_acceleration(self, x_t, t) -> np.ndarray:
        t = self._scalar_t(t)
        r = self._points(x_t) - self.pivot
        w = float(self._dq(t))
        a = float(self._ddq(t))
        return self._cross(a, r) + self._cross(w, self._cross(w, r))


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


# -- harmonic motions ---------------------------------------------------------------------------
class _Harmonic:
    """q(t) = A(t) sin(w t + phase), A(t) = amp * ramp(t), ramp linear over ramp_time.

    q'  = A' s + A w c,   q'' = 2 A' w c - A w^2 s   (A'' = 0 away from the ramp's ends),
    s = sin(w t + phase), c = cos(w t + phase). A' jumps at t = 0 (0 -> amp/ramp_time) and at
    the ramp's end (amp/ramp_time -> 0), so there q' jumps by +-amp s / ramp_time and q'' by
    +-2 amp w c / ramp_time. With phase = 0 and ramp_periods a multiple of 1/2 (the paper's
    sloshing cases: 2) s = 0 at both points: the velocity is continuous and only the
    acceleration jumps (by 2 amp w / ramp_time at t = 0, by -+2 amp w / ramp_time at the
    ramp's end): finite jumps, harmless for a prescribed wall motion. A' is taken
    right-continuous. With no ramp the motion starts impulsively at t = 0 (q(0) = amp
    sin(phase), q'(0) = amp w cos(phase)). For t < 0 it is at rest at q(0).
    """

    def _init_harmonic(self, amp: float, period: float, phase: float, ramp_periods: float):
        self.period = _positive("period", period)
        self.phase = _finite("phase", phase)
        self.ramp_periods = _finite("ramp_periods", ramp_periods)
        if self.ramp_periods < 0:
            raise ValueError(f"ramp_periods must be >= 0, got {ramp_periods}")
        self._amp = amp
        self.omega = 2.0 * math.pi / self.period
        self.ramp_time = self.ramp_periods * self.period

    def _parts(self, t):
        t = np.maximum(np.asarray(t, dtype=np.float64), 0.0)
        r, dr = _ramp(t, self.ramp_time)
        arg = self.omega * t + self.phase
        return self._amp * r, self._amp * dr, np.sin(arg), np.cos(arg)

    def _q(self, t):
        A, _, s, _ = self._parts(t)
        return A * s

    def _dq(self, t):
        A, dA, s, c = self._parts(t)
        return np.where(np.asarray(t) >= 0, dA * s + A * self.omega * c, 0.0)

    def _ddq(self, t):
        A, dA, s, c = self._parts(t)
        w = self.omega
        return np.where(np.asarray(t) >= 0, 2.0 * dA * w * c - A * w * w * s, 0.0)


class Sway(_Harmonic, Translation):
    """Sway x(t) = A(t) sin(2 pi t / period + phase) along ``axis`` (the sloshing tank).

    A(t) rises linearly from 0 to ``amplitude`` over ``ramp_periods`` periods, then stays
    constant (``ramp_periods=0``: no ramp). Derivatives are exact, ramp term included; the
    acceleration jumps at t = 0 and at the end of the ramp, and so does the velocity unless
    phase = 0 and ramp_periods is a multiple of 1/2 (see ``_Harmonic``).
    """

    def __init__(self, amplitude: float, period: float, phase: float = 0.0,
                 ramp_periods: float = 2.0, axis: int = 0, dim: int = 2):
        self.amplitude = _finite("amplitude", amplitude)
        self._init_harmonic(self.amplitude, period, phase, ramp_periods)
        self._init_axis(axis, dim)


class Roll(_Harmonic, Rotation):
    """Roll theta(t) = A(t) sin(2 pi t / period + phase) about ``pivot`` (radians internally).

    ``amplitude_deg`` in degrees; 2D: about the out-of-plane axis (counter-clockwise positive);
    3D: about ``axis`` (default -y, see the module docstring for the sign convention).
    """

    def __init__(self, amplitude_deg: float, period: float, pivot: Sequence[float],
                 phase: float = 0.0, ramp_periods: float = 0.0, axis=None):
        self.amplitude_deg = _finite("amplitude_deg", amplitude_deg)
        self.amplitude = math.radians(self.amplitude_deg)
        self._init_harmonic(self.amplitude, period, phase, ramp_periods)
        self._init_pivot(pivot, axis)


# -- recorded tables ----------------------------------------------------------------------------
def _end_slope(t: np.ndarray, y: np.ndarray) -> float:
    """Derivative at t[0] of the polynomial interpolating the (<= 4) given points."""
    m = len(t)
    s = 0.0
    x0 = t[0]
    for j in range(m):
        if j == 0:
            lj = sum(1.0 / (x0 - t[i]) for i in range(1, m))
        else:
            num = np.prod([x0 - t[i] for i in range(1, m) if i != j]) if m > 2 else 1.0
            den = np.prod([t[j] - t[i] for i in range(m) if i != j])
            lj = num / den
        s += y[j] * lj
    return float(s)


def _spline_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot slopes of the C^2 cubic spline through (t, y), clamped at both ends to the slope of
    the cubic through the first / last four points (O(h^3); the system is then strictly
    diagonally dominant, solved by the Thomas algorithm). Two points: the straight line."""
    n = len(t)
    h = np.diff(t)
    delta = np.diff(y) / h
    if n == 2:
        return np.array([delta[0], delta[0]])
    m = min(n, 4)
    s0 = _end_slope(t[:m], y[:m])
    sn = _end_slope(t[::-1][:m], y[::-1][:m])
    if n == 3:
        # the clamped ends are the interpolating parabola's slopes; the middle one follows
        return np.array([s0, _end_slope(t[[1, 0, 2]], y[[1, 0, 2]]), sn])
    # interior rows i = 1..n-2: h_i s_{i-1} + 2(h_{i-1} + h_i) s_i + h_{i-1} s_{i+1}
    #                            = 3 (h_i delta_{i-1} + h_{i-1} delta_i)
    lower = h[1:].copy()              # coefficient of s_{i-1}
    diag = 2.0 * (h[:-1] + h[1:])
    upper = h[:-1].copy()             # coefficient of s_{i+1}
    rhs = 3.0 * (h[1:] * delta[:-1] + h[:-1] * delta[1:])
    rhs[0] -= lower[0] * s0
    rhs[-1] -= upper[-1] * sn
    k = n - 2
    for i in range(1, k):             # forward elimination
        w = lower[i] / diag[i - 1]
        diag[i] -= w * upper[i - 1]
        rhs[i] -= w * rhs[i - 1]
    s = np.empty(k)
    s[-1] = rhs[-1] / diag[-1]
    for i in range(k - 2, -1, -1):
        s[i] = (rhs[i] - upper[i] * s[i + 1]) / diag[i]
    return np.concatenate([[s0], s, [sn]])


def _read_table(path: str, column, time_column) -> tuple[np.ndarray, np.ndarray, str, list]:
    if not os.path.isfile(path):
        raise ValueError(f"{path}: motion table file not found")
    with open(path, newline="") as f:
        rows = [(i, r) for i, r in enumerate(csv.reader(f), start=1)
                if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{path}: empty motion table (expected a header row, then t, value rows)")
    hline, header = rows[0]
    header = [c.strip() for c in header]
    try:
        [float(c) for c in header]
        numeric = True
    except ValueError:
        numeric = False
    if numeric:
        raise ValueError(f"{path}: row {hline}: expected a header row (e.g. 't,value'), "
                         f"got numbers {header}")

    def pick(sel, what):
        if isinstance(sel, (int, np.integer)) and not isinstance(sel, bool):
            if not 0 <= sel < len(header):
                raise ValueError(f"{path}: {what} index {sel} out of range for header {header}")
            return int(sel)
        if sel not in header:
            raise ValueError(f"{path}: {what} {sel!r} not in header {header}")
        return header.index(sel)

    if time_column is None:
        ti = next((header.index(c) for c in ("t", "time") if c in header), 0)
    else:
        ti = pick(time_column, "time_column")
    if column is None:
        others = [i for i in range(len(header)) if i != ti]
        if len(others) == 1:
            vi = others[0]
        elif "value" in header:
            vi = header.index("value")
        else:
            raise ValueError(f"{path}: several value columns {header}: choose one with 'column'")
    else:
        vi = pick(column, "column")
    if vi == ti:
        raise ValueError(f"{path}: value column and time column are the same ({header[ti]!r})")
    ts, vs, lines = [], [], []
    for line, r in rows[1:]:
        if len(r) <= max(ti, vi):
            raise ValueError(f"{path}: row {line}: {len(r)} fields, header has {len(header)}")
        try:
            tv, vv = float(r[ti]), float(r[vi])
        except ValueError:
            raise ValueError(f"{path}: row {line}: not a number in {r}") from None
        ts.append(tv)
        vs.append(vv)
        lines.append(line)
    return np.array(ts), np.array(vs), path, lines


class Table(Motion):
    """A recorded motion: time series q(t_i) (displacement in m, or angle) from a CSV file.

    ``path_or_arrays``: a CSV path (header row, then rows ``t, value``; blank lines and lines
    starting with ``#`` skipped) or a pair of arrays ``(t, values)``. ``kind="displacement"``
    gives a translation along coordinate ``axis`` of a ``dim``-dimensional space;
    ``kind="angle"`` a rotation about ``pivot`` (``axis`` as for Roll), values in ``units``
    ("deg" or "rad"). The series is interpolated by a C^2 cubic spline (knot slopes from the
    spline system, end slopes from the cubic through the first / last four samples), so
    velocity and acceleration exist. Outside [t_0, t_last] the motion is constant at the end
    values with zero velocity and acceleration (the velocity jumps there unless the record
    starts and ends at rest). Errors (ValueError naming the file and the row): missing file,
    no header, non-numeric/NaN/inf values, times not strictly increasing, fewer than 2 rows.

    ``Table(...)`` returns an instance of a subclass that is also a ``Translation`` or a
    ``Rotation`` according to ``kind``.
    """

    def __new__(cls, *args, **kwargs):
        if cls is Table:
            kind = kwargs.get("kind", args[1] if len(args) > 1 else "displacement")
            if kind == "displacement":
                return super().__new__(_TableTranslation)
            if kind == "angle":
                return super().__new__(_TableRotation)
            raise ValueError(f"kind must be 'displacement' or 'angle', got {kind!r}")
        return super().__new__(cls)

    def __init__(self, path_or_arrays, kind: str = "displacement", column=None,
                 time_column=None, axis=None, dim: int = 2, pivot=None, units: str = "deg"):
        self.kind = kind
        if isinstance(path_or_arrays, (str, os.PathLike)):
            name = os.fspath(path_or_arrays)
            t, v, name, lines = _read_table(name, column, time_column)
        else:
            try:
                t, v = path_or_arrays
            except (TypeError, ValueError):
                raise ValueError("path_or_arrays must be a CSV path or a pair (t, values)") \
                    from None
            t = np.asarray(t, dtype=np.float64).ravel()
            v = np.asarray(v, dtype=np.float64).ravel()
            name = "<arrays>"
            if t.shape != v.shape:
                raise ValueError(f"{name}: t and values differ in length ({t.size}, {v.size})")
            lines = list(range(t.size))
        what = "row" if name != "<arrays>" else "index"
        for arr, label in ((t, "time"), (v, "value")):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(f"{name}: {what} {lines[bad[0]]}: non-finite {label} "
                                 f"{arr[bad[0]]}")
        if t.size < 2:
            raise ValueError(f"{name}: a motion table needs at least 2 rows, got {t.size}")
        dt = np.diff(t)
        bad = np.flatnonzero(dt <= 0)
        if bad.size:
            i = bad[0] + 1
            how = "repeats" if dt[bad[0]] == 0 else "is before"
            raise ValueError(f"{name}: {what} {lines[i]}: time {t[i]} {how} the previous "
                             f"time {t[i - 1]} (times must be strictly increasing)")
        if kind == "angle":
            if units not in ("deg", "rad"):
                raise ValueError(f"units must be 'deg' or 'rad', got {units!r}")
            if units == "deg":
                v = np.radians(v)
            if pivot is None:
                raise ValueError(f"{name}: a table of kind 'angle' needs a pivot")
            self._init_pivot(pivot, axis)
        else:
            self._init_axis(0 if axis is None else axis, dim)
        self.source = name
        self.t = t
        self.values = v
        self.slopes = _spline_slopes(t, v)
        h = dt
        delta = np.diff(v) / h
        s0, s1 = self.slopes[:-1], self.slopes[1:]
        self._c2 = (3.0 * delta - 2.0 * s0 - s1) / h
        self._c3 = (s0 + s1 - 2.0 * delta) / h ** 2

    def _seg(self, t):
        t = np.asarray(t, dtype=np.float64)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tc = np.clip(t, self.t[0], self.t[-1])
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        return i, tc - self.t[i], inside

    def _q(self, t):
        i, s, _ = self._seg(t)
        return self.values[i] + s * (self.slopes[i] + s * (self._c2[i] + s * self._c3[i]))

    def _dq(self, t):
        i, s, inside = self._seg(t)
        d = self.slopes[i] + s * (2.0 * self._c2[i] + 3.0 * s * self._c3[i])
        return np.where(inside, d, 0.0)

    def _ddq(self, t):
        i, s, inside = self._seg(t)
        return np.where(inside, 2.0 * self._c2[i] + 6.0 * s * self._c3[i], 0.0)


class _TableTranslation(Table, Translation):
    pass


class _TableRotation(Table, Rotation):
    pass


# -- factory ------------------------------------------------------------------------------------
_KEYS: dict[str, tuple[set[str], set[str]]] = {   # type: (required, optional)
    "piston_solitary": ({"depth"}, {"height_ratio", "height", "g", "axis", "start", "tail"}),
    "sway": ({"amplitude", "period"}, {"phase", "ramp_periods", "axis"}),
    "roll": ({"amplitude_deg", "period", "pivot"}, {"phase", "ramp_periods", "axis"}),
    "table": ({"file"}, {"kind", "column", "time_column", "axis", "pivot", "units"}),
}


def _num(spec: Mapping[str, Any], key: str, default=None) -> float:
    v = spec.get(key, default)
    if isinstance(v, bool) or v is None:
        raise ValueError(f"motion key {key!r}: expected a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"motion key {key!r}: expected a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"motion key {key!r}: must be finite, got {v!r}")
    return f


def _int(spec: Mapping[str, Any], key: str, default: int) -> int:
    v = spec.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"motion key {key!r}: expected an integer, got {v!r}")
    return int(v)


def _vector(spec: Mapping[str, Any], key: str, n: int) -> np.ndarray:
    v = spec[key]
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"motion key {key!r}: expected {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.isfinite(a).all():
        raise ValueError(f"motion key {key!r}: expected {n} finite numbers, got {v!r}")
    return a


def _rot_axis(spec: Mapping[str, Any], dim: int):
    if "axis" not in spec:
        return None
    if dim == 2:
        raise ValueError("motion key 'axis': a 2D rotation is about the out-of-plane axis; "
                         "remove the key")
    v = spec["axis"]
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        if not 0 <= v < 3:
            raise ValueError(f"motion key 'axis': expected 0, 1, 2 or a 3-vector, got {v!r}")
        return int(v)
    a = _vector(spec, "axis", 3)
    if np.linalg.norm(a) == 0:
        raise ValueError("motion key 'axis': the zero vector is not an axis")
    return a


def make_motion(spec: Mapping[str, Any], dim: int, base_dir: str | os.PathLike | None = None):
    """Build a motion from a plain dict (keys in the module docstring); ValueError names the
    offending key. ``base_dir``: directory against which a relative table ``file`` is taken."""
    if not isinstance(spec, Mapping):
        raise ValueError(f"motion spec must be a mapping, got {type(spec).__name__}")
    if isinstance(dim, bool) or dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    if "type" not in spec:
        raise ValueError(f"motion key 'type' missing; one of {sorted(_KEYS)}")
    typ = spec["type"]
    if typ not in _KEYS:
        raise ValueError(f"motion key 'type': unknown motion {typ!r}; one of {sorted(_KEYS)}")
    required, optional = _KEYS[typ]
    keys = set(spec) - {"type"}
    unknown = sorted(keys - required - optional)
    if unknown:
        raise ValueError(f"motion key {unknown[0]!r} not allowed for type {typ!r}; allowed: "
                         f"{sorted(required | optional)}")
    missing = sorted(required - keys)
    if missing:
        raise ValueError(f"motion key {missing[0]!r} required for type {typ!r}")

    if typ == "piston_solitary":
        d = _num(spec, "depth")
        if ("height_ratio" in spec) == ("height" in spec):
            raise ValueError("motion key 'height_ratio': give exactly one of 'height_ratio' "
                             "(H/d) or 'height' (H)")
        H = _num(spec, "height") if "height" in spec else _num(spec, "height_ratio") * d
        for key, val in (("depth", d), ("height" if "height" in spec else "height_ratio", H)):
            if val <= 0:
                raise ValueError(f"motion key {key!r}: must be positive, got {spec[key]!r}")
        tail = spec.get("tail", "subtract")
        if tail not in ("subtract", "keep"):
            raise ValueError(f"motion key 'tail': 'subtract' or 'keep', got {tail!r}")
        axis = _int(spec, "axis", 0)
        if not 0 <= axis < dim:
            raise ValueError(f"motion key 'axis': expected 0..{dim - 1}, got {axis}")
        g = _num(spec, "g", 9.81)
        if g <= 0:
            raise ValueError(f"motion key 'g': must be positive, got {g}")
        return PistonSolitary(H, d, g=g, axis=axis, start=_num(spec, "start", 0.0), dim=dim,
                              tail=tail)

    def positive(key):
        v = _num(spec, key)
        if v <= 0:
            raise ValueError(f"motion key {key!r}: must be positive, got {spec[key]!r}")
        return v

    def ramp(default):
        v = _num(spec, "ramp_periods", default)
        if v < 0:
            raise ValueError(f"motion key 'ramp_periods': must be >= 0, got {v}")
        return v

    if typ == "sway":
        axis = _int(spec, "axis", 0)
        if not 0 <= axis < dim:
            raise ValueError(f"motion key 'axis': expected 0..{dim - 1}, got {axis}")
        return Sway(_num(spec, "amplitude"), positive("period"), phase=_num(spec, "phase", 0.0),
                    ramp_periods=ramp(2.0), axis=axis, dim=dim)

    if typ == "roll":
        return Roll(_num(spec, "amplitude_deg"), positive("period"), _vector(spec, "pivot", dim),
                    phase=_num(spec, "phase", 0.0), ramp_periods=ramp(0.0),
                    axis=_rot_axis(spec, dim))

    # table
    f = spec["file"]
    if not isinstance(f, (str, os.PathLike)):
        raise ValueError(f"motion key 'file': expected a path, got {f!r}")
    f = os.fspath(f)
    if base_dir is not None and not os.path.isabs(f):
        f = os.path.join(os.fspath(base_dir), f)
    kind = spec.get("kind", "displacement")
    if kind not in ("displacement", "angle"):
        raise ValueError(f"motion key 'kind': 'displacement' or 'angle', got {kind!r}")
    column, time_column = spec.get("column"), spec.get("time_column")
    for key, v in (("column", column), ("time_column", time_column)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (str, int))):
            raise ValueError(f"motion key {key!r}: expected a column name or index, got {v!r}")
    if kind == "angle":
        if "pivot" not in spec:
            raise ValueError("motion key 'pivot' required for a table of kind 'angle'")
        units = spec.get("units", "deg")
        if units not in ("deg", "rad"):
            raise ValueError(f"motion key 'units': 'deg' or 'rad', got {units!r}")
        return Table(f, kind="angle", column=column, time_column=time_column,
                     axis=_rot_axis(spec, dim), pivot=_vector(spec, "pivot", dim), units=units)
    for key in ("pivot", "units"):
        if key in spec:
            raise ValueError(f"motion key {key!r} only applies to a table of kind 'angle'")
    axis = _int(spec, "axis", 0)
    if not 0 <= axis < dim:
        raise ValueError(f"motion key 'axis': expected 0..{dim - 1}, got {axis}")
    return Table(f, kind="displacement", column=column, time_column=time_column, axis=axis,
                 dim=dim)
