"""Validation data shipped with the package (``taichi_fpm/cases/data/validation/``, see its
README.md for sources and columns), and the closed-form references:

- ``load_martin_moyce_front()``  -> (T, Z): surge front, T = t sqrt(2g/a), Z = z/a;
- ``load_martin_moyce_height()`` -> (tau, H): residual column height at the back wall,
  tau = t sqrt(g/a) (note: sqrt(g/a), not sqrt(2g/a)), H = h/(2a);
- ``load_chan_street()``         -> (kind, H/d, R/d): solitary-wave run-up on a vertical wall;
- ``load_lobovsky()``            -> {sensor: (z, t*, p*)}: dam-break pressure on the far wall,
  t* = t sqrt(g/H), p* = p/(rho g H), H = 0.3 m (Lobovsky et al. 2014);
- ``su_mirie_runup(e)``          -> R/d = 2e + e^2/2 + 3e^3/4 (Su & Mirie 1980), e = H/d;
- ``solitary_speed``, ``linear_sloshing_period``: sqrt(g (H + d)) and linear theory.

Here a (the experiment's column width) is the dam-break column width L of the scene.
"""
from __future__ import annotations

import csv
import math
from importlib import resources

import numpy as np

DATA_FILES = {
    "martin_moyce_front": "martin_moyce_1952_front.csv",
    "martin_moyce_height": "martin_moyce_1952_height.csv",
    "chan_street": "chan_street_1970_runup.csv",
    "lobovsky": "lobovsky_2014_wall_pressure.csv",
}

#: Lobovsky et al. (2014), the H = 0.3 m set-up: column height and length, tank length (m).
LOBOVSKY_H, LOBOVSKY_L, LOBOVSKY_TANK = 0.3, 0.6, 1.61


# -- data ----------------------------------------------------------------------------------------
def data_path(name: str):
    """Path (a ``Traversable``; ``str()`` of it is a file path) of a validation CSV by file name."""
    return resources.files("taichi_fpm.cases").joinpath("data", "validation", name)


def _read_csv(name: str) -> tuple[list[str], list[str], list[list[str]]]:
    """(comment lines, header, rows) of a validation CSV."""
    text = data_path(name).read_text(encoding="utf-8")
    notes, lines = [], []
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            notes.append(s.lstrip("#").strip())
        else:
            lines.append(s)
    rows = list(csv.reader(lines))
    return notes, rows[0], rows[1:]


def source_notes(name: str) -> str:
    """The ``#`` comment header of a validation CSV (its source), e.g. for plot captions."""
    return "\n".join(_read_csv(DATA_FILES.get(name, name))[0])


def _float_columns(name: str, expected: list[str]) -> tuple[np.ndarray, ...]:
    _, header, rows = _read_csv(name)
    if header != expected:
        raise ValueError(f"{name}: header {header}, expected {expected}")
    a = np.array(rows, dtype=np.float64)
    return tuple(a[:, i].copy() for i in range(a.shape[1]))


def load_martin_moyce_front() -> tuple[np.ndarray, np.ndarray]:
    """(T, Z): Martin & Moyce (1952) surge front, T = t sqrt(2g/a), Z = z/a (15 stations)."""
    return _float_columns(DATA_FILES["martin_moyce_front"], ["T", "Z"])


def load_martin_moyce_height() -> tuple[np.ndarray, np.ndarray]:
    """(tau, H): Martin & Moyce (1952) residual height, tau = t sqrt(g/a), H = h/(2a) (17 points)."""
    return _float_columns(DATA_FILES["martin_moyce_height"], ["tau", "H"])


def load_chan_street(kind: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kind, H_over_d, R_over_d): Chan & Street (1970) maximum run-up on a vertical wall.

    ``kind`` is "exp" (laboratory, 21 points) or "summac" (their numerical model, 5 points);
    pass ``kind="exp"`` or ``"summac"`` to keep only those rows.
    """
    _, header, rows = _read_csv(DATA_FILES["chan_street"])
    if header != ["kind", "H_over_d", "R_over_d"]:
        raise ValueError(f"chan_street: unexpected header {header}")
    k = np.array([r[0] for r in rows])
    e = np.array([float(r[1]) for r in rows])
    r = np.array([float(r[2]) for r in rows])
    if kind is not None:
        if kind not in set(k):
            raise ValueError(f"kind must be one of {sorted(set(k))}, got {kind!r}")
        sel = k == kind
        k, e, r = k[sel], e[sel], r[sel]
    return k, e, r


def load_lobovsky() -> dict[int, tuple[float, np.ndarray, np.ndarray]]:
    """{sensor: (z, t_star, p_star)}: Lobovsky et al. (2014) pressure on the far wall at
    z = 3, 30, 80 mm (sensors 1, 3, 4) for the H = 0.3 m column; t* = t sqrt(g/H),
    p* = p/(rho g H). Digitised curves: t* is non-decreasing, with repeated t* on the steep
    rise of an impact (the digitiser's vertical strokes)."""
    _, header, rows = _read_csv(DATA_FILES["lobovsky"])
    if header != ["sensor", "z_m", "t_star", "p_star"]:
        raise ValueError(f"lobovsky: unexpected header {header}")
    a = np.array(rows, dtype=np.float64)
    out = {}
    for s in np.unique(a[:, 0]).astype(int):
        r = a[a[:, 0] == s]
        out[int(s)] = (float(r[0, 1]), r[:, 2].copy(), r[:, 3].copy())
    return out


def su_mirie_runup(e):
    """Su & Mirie (1980) third-order run-up on a vertical wall: R/d = 2e + e^2/2 + 3e^3/4."""
    e = np.asarray(e, dtype=np.float64)
    out = 2.0 * e + 0.5 * e**2 + 0.75 * e**3
    return float(out) if out.ndim == 0 else out


def solitary_speed(height_ratio: float, depth: float, g: float = 9.81) -> float:
    """The first-order solitary-wave speed sqrt(g (H + d)) the crest speed is judged by."""
    return math.sqrt(g * depth * (1.0 + height_ratio))


def linear_sloshing_period(L: float, h: float, g: float = 9.81, mode: int = 1) -> float:
    """First (or n-th) mode of a rectangular tank: w^2 = g k tanh(k h), k = n pi / L."""
    k = mode * math.pi / L
    return 2.0 * math.pi / math.sqrt(g * k * math.tanh(k * h))
