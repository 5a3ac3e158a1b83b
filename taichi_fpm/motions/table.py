"""A recorded displacement or angle series (CSV), interpolated by a C^2 cubic spline."""
from __future__ import annotations

import csv
import os

import numpy as np

from .base import Motion, Rotation, Translation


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
