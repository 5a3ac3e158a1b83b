"""The uniform point API of every prescribed motion (see the package docstring), the
translation and rotation bases, and the helpers they share."""
from __future__ import annotations

import math

import numpy as np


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
