"""Probes over particle arrays: connected body of water, front position, residual height,
wave gauge, run-up, CSV log.

Pure numpy (no Taichi, no scipy); the functions take host copies of the particle arrays:

- ``x``    (N, dim) positions, m (2D or 3D; the last axis points up);
- ``mask`` (N,) bool, True for fluid particles (wall/dummy particles are never water);
- ``dx``   the initial particle spacing, m.

Definition of the body of water (docs/method.md §7.6, "a lone splashed droplet is not the front"):
a fluid particle belongs to it when at least ``min_neighbours`` *other* fluid particles lie
within ``radius * dx`` of it (defaults: 3 within 2 dx). On the initial lattice every particle,
corners included, has >= 5 such neighbours (2D; >= 10 in 3D), a single-file jet of particles
dx apart has 4 (its two end particles 2, so they are dropped: such a jet's tip reads one
spacing short), and a drop of up to three particles has at most 2, so isolated drops and pairs
are dropped while the bulk, thin sheets and jets are kept. Distances equal to radius*dx (the
lattice) count, with a 1e-9 relative tolerance for rounding. It is a local test, not a connectivity
analysis: a detached clump of four or more particles close together still counts as water.

The front and the residual height are the positions of particle *centres*; the free surface
lies about dx/2 beyond them (for the 2D dam break, dx/2 = 1.35 mm, i.e. 0.009 in Z = x/L and
0.005 in H = h/2L) — small next to the errors being measured, and not corrected for.
"""
from __future__ import annotations

import math
from itertools import product

import numpy as np

from ..constants import FLUID, WALL
from ..scene import Scene
from ..setup import TankFrame
from ..solver.weights import weight

__all__ = [
    "neighbour_counts",
    "connected_fluid",
    "front_position",
    "residual_height",
    "wave_gauge",
    "runup",
    "pressure_at",
    "probe_names",
    "probe_values",
]

PROBE_NAMES = ("front", "residual_height", "max_speed", "surface_level", "centroid_x")


# -- neighbour counting by cell binning --------------------------------------------------------
def _stencil(dim: int, m: int) -> list[tuple[int, ...]]:
    """Cell offsets whose cells can hold a point within m cells' width, nearest first.

    With the cell size r/m, a cell at integer offset o can contain a point within r of a point
    in the centre cell only if sum(max(|o_a| - 1, 0)^2) < m^2.
    """
    offs = []
    for o in product(range(-m, m + 1), repeat=dim):
        gap2 = sum(max(abs(a) - 1, 0) ** 2 for a in o)
        if gap2 <= m * m:
            offs.append((sum(a * a for a in o), o))
    offs.sort()
    return [o for _, o in offs]


def neighbour_counts(x: np.ndarray, r: float, cap: int | None = None,
                     subdivision: int = 1) -> np.ndarray:
    """Number of other points within distance ``r`` of each point of ``x`` (N, dim).

    Cell binning (cells of size r/subdivision, points sorted by cell key, neighbour cells found
    by ``searchsorted``), vectorised over points: the only Python loop is over the few cell
    offsets of the stencil. With ``cap`` set, counting stops for a point once it reaches
    ``cap`` (the returned count is then ``min(true count, ...)`` >= cap), and the offsets are
    visited nearest first, so a point in the bulk of the water is settled after a few offsets
    and only the sparse ones are examined further. ``subdivision=1`` (cells of size r, 3^dim
    offsets) measured fastest with a cap; finer cells cut the candidate pairs but add offsets.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"x must be (N, dim), got shape {x.shape}")
    n, dim = x.shape
    counts = np.zeros(n, dtype=np.int64)
    if n < 2:
        return counts
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"radius must be positive and finite, got {r}")
    m = int(subdivision)
    cell = r / m
    ci = np.floor((x - x.min(axis=0)) / cell).astype(np.int64) + m   # >= m: offsets stay >= 0
    ext = ci.max(axis=0) + m + 1
    if float(np.prod(ext.astype(np.float64))) > 2.0 ** 62:
        raise ValueError("particle cloud too spread out for cell binning at this radius")
    strides = np.ones(dim, dtype=np.int64)
    for a in range(dim - 2, -1, -1):
        strides[a] = strides[a + 1] * ext[a + 1]
    key = ci @ strides
    order = np.argsort(key, kind="stable")
    skey = key[order]
    ucell, start, ucount = np.unique(skey, return_index=True, return_counts=True)
    xs = x[order]                      # work in sorted order: contiguous cells
    keys_sorted = skey
    r2 = r * r

    active = np.arange(n)              # indices into the sorted arrays
    cnt = np.zeros(n, dtype=np.int64)  # counts in sorted order
    for off in _stencil(dim, m):
        if active.size == 0:
            break
        q = keys_sorted[active] + int(np.dot(off, strides))
        j = np.searchsorted(ucell, q)
        j = np.minimum(j, ucell.size - 1)
        hit = ucell[j] == q
        if not hit.any():
            continue
        own = active[hit]
        lo = start[j[hit]]
        c = ucount[j[hit]]
        total = int(c.sum())
        # pairs: owner repeated c times, partner = lo + 0..c-1
        owner = np.repeat(own, c)
        base = np.repeat(lo - (np.cumsum(c) - c), c)
        partner = base + np.arange(total)
        d = xs[owner] - xs[partner]
        near = np.einsum("ij,ij->i", d, d) <= r2
        near &= owner != partner
        cnt += np.bincount(owner[near], minlength=n)
        if cap is not None:
            active = active[cnt[active] < cap]
    counts[order] = cnt
    return counts


def _fluid_index(x: np.ndarray, mask) -> np.ndarray:
    n = len(x)
    if mask is None:
        return np.arange(n)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {mask.shape}")
    return np.flatnonzero(mask)


def connected_fluid(x: np.ndarray, dx: float, min_neighbours: int = 3, radius: float = 2.0,
                    mask: np.ndarray | None = None) -> np.ndarray:
    """Boolean mask (N,) of the fluid particles that belong to the body of water.

    A particle belongs to it when >= ``min_neighbours`` other fluid particles lie within
    ``radius * dx``. ``x`` holds the fluid particles; alternatively pass all particles and the
    fluid ``mask`` (only masked particles count as neighbours, and the result is False outside
    the mask). Non-finite positions (a blown-up particle) never belong to the body.
    About 15-25 ms for 50k particles (2D or 3D lattice-like water, 2 CPU cores);
    ~45 ms (2D) / ~90 ms (3D) in the worst case of 50k scattered particles with ~3 neighbours each.
    """
    x = np.asarray(x, dtype=np.float64)
    idx = _fluid_index(x, mask)
    out = np.zeros(len(x), dtype=bool)
    if idx.size == 0:
        return out
    xf = x[idx]
    ok = np.isfinite(xf).all(axis=1)
    idx, xf = idx[ok], xf[ok]
    if min_neighbours <= 0:
        out[idx] = True
        return out
    # a relative tolerance so that lattice neighbours at exactly radius*dx count despite rounding
    cnt = neighbour_counts(xf, radius * dx * (1.0 + 1e-9), cap=min_neighbours)
    out[idx[cnt >= min_neighbours]] = True
    return out


def front_position(x: np.ndarray, mask: np.ndarray | None, dx: float, axis: int = 0,
                   min_neighbours: int = 3, radius: float = 2.0) -> float:
    """Largest coordinate along ``axis`` over the connected fluid (NaN if there is none).

    ``mask`` selects the fluid particles of ``x`` (None: all of ``x`` is fluid). For the dam
    break the front is measured from the left wall, Z = (front - wall_x) / L.
    """
    body = connected_fluid(x, dx, min_neighbours, radius, mask=mask)
    if not body.any():
        return float("nan")
    return float(np.asarray(x)[body, axis].max())


def residual_height(x: np.ndarray, mask: np.ndarray | None, dx: float, wall_x: float = 0.0,
                    band: float | None = None, axis: int = 0, up: int = -1,
                    floor: float = 0.0, min_neighbours: int = 3,
                    radius: float = 2.0) -> float:
    """Height of the water against the wall at ``wall_x`` (the dam break's left wall).

    The largest ``up`` coordinate (default: the last axis, y in 2D, z in 3D) minus ``floor``
    over the connected fluid particles with ``wall_x <= x[:, axis] <= wall_x + band``;
    ``band`` defaults to 2 dx (two lattice columns next to the wall). NaN if the band holds no
    connected fluid. The wall is assumed to be on the low side (fluid at x > wall_x); for a
    right-hand wall pass a negative ``band``.
    """
    if band is None:
        band = 2.0 * dx
    x = np.asarray(x, dtype=np.float64)
    body = connected_fluid(x, dx, min_neighbours, radius, mask=mask)
    lo, hi = sorted((wall_x, wall_x + band))
    sel = body & (x[:, axis] >= lo) & (x[:, axis] <= hi)
    if not sel.any():
        return float("nan")
    return float(x[sel, up].max() - floor)


# -- free-surface gauges (particle *tops*: centre + dx/2) --------------------------------------
def _gauge_select(x: np.ndarray, axis, centre, half_width: float) -> np.ndarray:
    axes = (axis,) if np.ndim(axis) == 0 else tuple(axis)
    c = np.atleast_1d(np.asarray(centre, dtype=np.float64))
    if c.size != len(axes):
        raise ValueError(f"gauge position {centre} does not match axis {axis}")
    sel = np.ones(len(x), dtype=bool)
    for a, ca in zip(axes, c):
        sel &= np.abs(x[:, int(a)] - ca) <= half_width * (1.0 + 1e-9)
    return sel


def wave_gauge(x: np.ndarray, fluid: np.ndarray | None, x_gauge, dx: float, axis=0,
               vertical: int = -1, floor: float = 0.0, half_width: float | None = None,
               min_neighbours: int = 3, radius: float = 2.0) -> float:
    """Free-surface elevation above ``floor`` at horizontal position ``x_gauge`` (NaN if none).

    The highest particle *top* (centre + dx/2 along ``vertical``, default the last axis) among
    the particles of the connected body of water (``connected_fluid``; a lone droplet or pair
    above the surface is not the surface) whose coordinate along ``axis`` lies within
    ``half_width`` of ``x_gauge`` (default 0.75 dx: a band 1.5 dx wide, which always holds one
    or two lattice columns). In 3D a scalar ``x_gauge`` is a gauge line across the width (the
    maximum over it); pass ``axis=(0, 1)`` and ``x_gauge=(gx, gy)`` for a point gauge (a
    square of side 2 half_width). ``fluid`` is the fluid mask over ``x`` (None: all fluid).

    Convention: on a fluid lattice built half a spacing in from the faces (geometry.py:
    centres at floor + dx/2, ..., h - dx/2), still water of depth h reads exactly h; in
    general the reading is within about dx/2 of the surface (particle tops), plus slope *
    half_width on a sloped surface (the band's highest particle is on its up-slope side).
    Unlike ``residual_height`` (particle centres), this adds the dx/2.
    """
    x = np.asarray(x, dtype=np.float64)
    if half_width is None:
        half_width = 0.75 * dx
    body = connected_fluid(x, dx, min_neighbours, radius, mask=fluid)
    sel = body & _gauge_select(x, axis, x_gauge, half_width)
    if not sel.any():
        return float("nan")
    return float(x[sel, vertical].max() + 0.5 * dx - floor)


def runup(x: np.ndarray, fluid: np.ndarray | None, wall_x: float, dx: float, side: int = +1,
          band: float | None = None, axis: int = 0, vertical: int = -1, floor: float = 0.0,
          min_neighbours: int = 3, radius: float = 2.0) -> float:
    """Highest elevation above ``floor`` reached by the connected water at the wall ``wall_x``.

    ``wall_x`` is the wall's face; ``side=+1``: the wall bounds the water on its +``axis`` side
    (the solitary wave's right-hand wall, water at x < wall_x); ``side=-1``: a left-hand wall.
    The particles considered are those of the connected body of water (``connected_fluid``)
    with centres within ``band`` (default 1.5 dx) of the wall face on the water side (or past
    it); the result is their highest top, centre + dx/2 (NaN if there are none). For the
    run-up R of a wave on still water of depth d, R = runup(...) - d. A single-file sheet of
    water climbing the wall loses its tip particle to the connectivity test (see
    ``connected_fluid``), so such a sheet reads about one spacing short.
    """
    if side not in (1, -1):
        raise ValueError(f"side must be +1 or -1, got {side}")
    if band is None:
        band = 1.5 * dx
    x = np.asarray(x, dtype=np.float64)
    body = connected_fluid(x, dx, min_neighbours, radius, mask=fluid)
    s = side * (wall_x - x[:, axis])            # distance from the wall into the water
    sel = body & (s <= band * (1.0 + 1e-9)) & (s >= -band)
    if not sel.any():
        return float("nan")
    return float(x[sel, vertical].max() + 0.5 * dx - floor)


# -- pressure at a point -----------------------------------------------------------------------
#: The largest amplification sum_j |a_j| of a probe's fit p(point) = sum_j a_j p_j that is
#: taken (it is at least 1).  A probe on a wall of the initial lattice, from inside the
#: water up to its top row of points, has at most 1.34 (quadratic) and 1.20 (linear) in 2D at
#: support ratio 3, 1.49 and 1.16 in 3D at 2.5; above the top row its fit extrapolates the
#: water below it and grows (6-7 at 0.75 h0 above).  The bound is twice the largest, as the
#: stencils' MAX_AMPLIFICATION is twice a flat surface's.  Sloshing A's 121 kPa sample at O
#: was a linear fit of three points 4-6 mm below O that amplified 271 times
#: (docs/solver-notes.md, seventeenth session).
PROBE_MAX_AMPLIFICATION = 3.0


def pressure_at(x: np.ndarray, p: np.ndarray, mask: np.ndarray | None, point, h0: float,
                min_points: int = 12, kernel: str = "gaussian") -> float:
    """Pressure at ``point`` by a moving-least-squares fit (weighted by the solver's MLS weight
    ``kernel`` of support h0) to the particles of ``mask`` within h0 of it: the complete
    quadratic where ``min_points`` or more are there, else the linear.  A fit that amplifies the
    data more than PROBE_MAX_AMPLIFICATION (the point lies beyond the water it reads, and the
    fit extrapolates) gives way to the linear one, and where that does too there is no
    reading: NaN, as where fewer than dim + 1 points are there (a dry point).  Exact for
    pressures that are quadratic in space (hydrostatics), on a wall or inside, wherever the
    quadratic fit is taken."""
    x = np.asarray(x, dtype=np.float64)
    c = np.asarray(point, dtype=np.float64)
    r = x - c
    d2 = (r * r).sum(axis=1)
    sel = d2 < h0 * h0
    if mask is not None:
        sel &= np.asarray(mask, bool)
    sel &= np.isfinite(p)
    dim = x.shape[1]
    if sel.sum() < dim + 1:
        return float("nan")
    r, q = r[sel] / h0, np.asarray(p, np.float64)[sel]
    w = weight(np.sqrt(d2[sel]) / h0, kernel)
    sw = np.sqrt(w)
    linear = [np.ones(len(r))] + [r[:, a] for a in range(dim)]
    fits = [linear]
    if len(r) >= min_points:
        fits.insert(0, linear + [r[:, a] * r[:, b] for a in range(dim) for b in range(a, dim)])
    for cols in fits:
        a = np.linalg.pinv(np.stack(cols, axis=1) * sw[:, None])[0] * sw
        if np.abs(a).sum() <= PROBE_MAX_AMPLIFICATION:
            return float(a @ q)
    return float("nan")


def pressures(scene: Scene, state: dict, frame=None) -> list:
    """The pressure at each of the scene's pressure points (tank-fixed, through ``frame``),
    fitted to the fluid and the wet walls."""
    frame = TankFrame(np.zeros(scene.dimension)) if frame is None else frame
    kind = state["kind"]
    wet = (kind == FLUID) | ((kind == WALL) & (state["surface"] == 0))
    return [pressure_at(state["x"], state["p"], wet, frame.to_world(pt), scene.h0,
                        kernel=scene.discretisation.weight)
            for pt in scene.output.pressure_points]


class IntervalPressures:
    """The pressure at each point over every step of a probe interval, where a probe row
    samples one instant: the mean weighted by the steps' dt (the interval's impulse over its
    length) and the largest value of a step.  An impact in the incompressible model is a burst
    of one to a few steps (0.2-2 ms in the sloshing tanks), which samples at the probe rate
    miss or catch by chance; its impulse, and so the mean, does not depend on dt.  Steps where
    a point has no value (dry) are left out."""

    def __init__(self, n: int, state: dict | None = None):
        s = state or {}
        self.n = n
        self.sum = list(s.get("sum", [0.0] * n))
        self.time = list(s.get("time", [0.0] * n))
        self.max = list(s.get("max", [None] * n))
        self.steps = int(s.get("steps", 0))

    def add(self, values, dt: float) -> None:
        self.steps += 1
        for k, v in enumerate(values):
            if math.isfinite(v):
                self.sum[k] += v * dt
                self.time[k] += dt
                self.max[k] = v if self.max[k] is None else max(self.max[k], v)

    def take(self, now) -> dict:
        """``p_k_mean`` and ``p_k_max`` of the interval, then a new interval.  An interval
        without steps (the initial row) takes the instant's values ``now``."""
        out = {}
        for k in range(self.n):
            if self.steps == 0:
                mean = peak = now[k]
            else:
                mean = self.sum[k] / self.time[k] if self.time[k] > 0 else float("nan")
                peak = self.max[k] if self.max[k] is not None else float("nan")
            out[f"p_{k}_mean"], out[f"p_{k}_max"] = mean, peak
        self.sum, self.time = [0.0] * self.n, [0.0] * self.n
        self.max, self.steps = [None] * self.n, 0
        return out

    def state(self) -> dict:
        """What a checkpoint keeps of the interval so far (exact in JSON)."""
        return {"sum": self.sum, "time": self.time, "max": self.max, "steps": self.steps}


# -- the probe row of a scene -----------------------------------------------------------------
def probe_names(scene: Scene) -> list[str]:
    """The probe columns of a scene: the standard ones, then its gauges, run-up, and for each
    pressure point p_k (the instant), p_k_mean and p_k_max (over the interval's steps)."""
    o = scene.output
    return (list(PROBE_NAMES) + [f"gauge_{g:g}" for g in o.gauges] + (["runup"] if o.runup else [])
            + [f"p_{k}{s}" for k in range(len(o.pressure_points)) for s in ("", "_mean", "_max")])


def probe_values(scene: Scene, state: dict, frame=None, p_points=None) -> dict:
    """The probe row of one state (positions of particle centres, m).  ``frame``: the tank's
    :class:`~taichi_fpm.bodies.TankFrame` now: gauges, the run-up wall and pressure points are
    tank-fixed points (in a rolling tank the gauges read along the vertical through them).
    ``p_points``: :func:`pressures` of this state, if already taken."""
    x, kind = state["x"], state["kind"]
    fluid = kind == FLUID
    dx = scene.discretisation.dx
    frame = TankFrame(np.zeros(scene.dimension)) if frame is None else frame
    lo = frame.to_world(np.asarray(scene.container.lower, float))
    speed = np.linalg.norm(state["v"][fluid], axis=1) if fluid.any() else np.zeros(0)
    surf = fluid & (state["surface"] != 0)
    body = connected_fluid(x, dx, mask=fluid)     # once for every probe of the row
    row = {
        "front": front_position(x, body, dx, axis=0, min_neighbours=0),
        "residual_height": residual_height(x, body, dx, wall_x=lo[0], floor=lo[-1],
                                           min_neighbours=0),
        "max_speed": float(np.nanmax(speed)) if speed.size else float("nan"),
        "surface_level": float(x[surf, -1].mean()) if surf.any() else float("nan"),
        # the fluid's centre of mass along x in the tank's frame (sloshing: its period)
        "centroid_x": (float("nan") if not fluid.any() else
                       float(x[fluid, 0].mean() - frame.d[0]) if frame.R is None else
                       float(frame.to_tank(x[fluid].mean(axis=0))[0])),
    }
    o = scene.output

    def floor_point(xt):
        """World position of the tank-fixed floor point below tank x = xt."""
        pt = np.array(scene.container.lower, float)
        pt[0] = xt
        return frame.to_world(pt)

    for g in o.gauges:
        at = floor_point(g)
        row[f"gauge_{g:g}"] = wave_gauge(x, body, at[0], dx, floor=at[-1], min_neighbours=0)
    if o.runup:
        at = floor_point(scene.container.upper[0])
        row["runup"] = runup(x, body, at[0], dx, floor=at[-1], min_neighbours=0)
    for k, p in enumerate(pressures(scene, state, frame) if p_points is None else p_points):
        row[f"p_{k}"] = p
    return row
