"""``make_motion``: a motion from a plain dict (the scene's YAML section), every key checked."""
from __future__ import annotations

import math
import os
from typing import Any, Mapping

import numpy as np

from .harmonic import Roll, Sway
from .piston import PistonSolitary
from .table import Table


# -- factory ------------------------------------------------------------------------------------
MOTION_KEYS: dict[str, tuple[set[str], set[str]]] = {   # type: (required, optional)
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
        raise ValueError(f"motion key 'type' missing; one of {sorted(MOTION_KEYS)}")
    typ = spec["type"]
    if typ not in MOTION_KEYS:
        raise ValueError(f"motion key 'type': unknown motion {typ!r}; one of {sorted(MOTION_KEYS)}")
    required, optional = MOTION_KEYS[typ]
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
