"""Error metrics of the benchmark checks (docs/method.md §7), raw (no time shift):

- ``front_errors(t, front_x, L, g)``: for each Martin & Moyce station Z_k, the first time the
  simulated front reaches Z_k (linear interpolation between samples), dT_k = T_sim - T_exp, and
  the RMS over the stations Z_k <= Zmax (the far wall: Z = 4 for the 0.584 m tank);
- ``height_errors(t, height, L, g)``: the simulated H interpolated at the data tau <= 3.5,
  dH = H_sim - H_exp, and their RMS;
- ``runup_errors(e, R_over_d)``: R/d - Su & Mirie at each simulated H/d, and the RMS against
  the Chan & Street experimental points (the simulated curve interpolated at their H/d);
- periods, peaks and crests of probe series (sloshing, solitary waves);
- wall-pressure series (Lobovsky et al. 2014): ``arrival_time``, ``first_peak``,
  ``time_mean`` (the plateau) and ``spikiness`` (sample-to-sample jumps, single-sample spikes).

A station the simulation never reaches (or a data time it does not cover) is reported with
NaN and listed in ``missing``; ``rms`` is then NaN too (an incomplete run does not get a
score), while ``rms_available`` gives the RMS over what is there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .data import (load_chan_street, load_martin_moyce_front, load_martin_moyce_height,
                   su_mirie_runup)

#: Far wall of the 2D dam-break tank (0.584 m = 4 L) in Z = x/L.
FAR_WALL_Z = 4.0
#: Last residual-height data time used by the check (docs/method.md §7).
TAU_MAX = 3.5


# -- helpers -------------------------------------------------------------------------------------
def _series(t, v, what: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    if t.shape != v.shape:
        raise ValueError(f"t and {what} differ in length: {t.size} vs {v.size}")
    if t.size == 0:
        raise ValueError("empty time series")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError("t must be finite and non-decreasing")
    return t, v


def _interp_strict(xs: np.ndarray, ys: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """Linear interpolation; NaN outside [xs[0], xs[-1]] or next to a non-finite sample."""
    out = np.full(xq.shape, np.nan)
    if xs.size == 1:
        out[xq == xs[0]] = ys[0]
        return out
    inside = (xq >= xs[0]) & (xq <= xs[-1])
    i = np.clip(np.searchsorted(xs, xq, side="right") - 1, 0, xs.size - 2)
    x0, x1, y0, y1 = xs[i], xs[i + 1], ys[i], ys[i + 1]
    span = x1 - x0
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (xq - x0) / np.where(span > 0, span, 1.0), 1.0)
        val = np.where(w == 0, y0, np.where(w == 1, y1, y0 + w * (y1 - y0)))
    ok = inside & np.isfinite(val)
    out[ok] = val[ok]
    return out


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


# -- dam-break front -----------------------------------------------------------------------------
@dataclass
class FrontErrors:
    """Per-station front error table (Martin & Moyce stations, T = t sqrt(2g/L), Z = x/L)."""
    Z: np.ndarray          # station Z_k
    T_exp: np.ndarray      # experiment's time at Z_k
    T_sim: np.ndarray      # first simulated time at Z_k (NaN: never reached)
    dT: np.ndarray         # T_sim - T_exp (NaN: never reached)
    reached: np.ndarray    # bool: the simulated front reached Z_k
    used: np.ndarray       # bool: Z_k <= Zmax (counts in the RMS)
    Zmax: float
    T_end: float           # last simulated T
    rms: float = field(init=False)            # RMS of dT over used stations; NaN if one is missing
    rms_available: float = field(init=False)  # RMS over the used stations that were reached

    def __post_init__(self):
        ok = self.used & self.reached
        self.rms_available = _rms(self.dT[ok])
        self.rms = self.rms_available if ok.sum() == self.used.sum() and ok.any() else float("nan")

    @property
    def table(self) -> np.ndarray:
        """(n, 4) array: Z_k, T_exp, T_sim, dT (all data stations; see ``used``)."""
        return np.column_stack([self.Z, self.T_exp, self.T_sim, self.dT])

    @property
    def missing(self) -> np.ndarray:
        """Stations (Z <= Zmax) the simulated front never reached."""
        return self.Z[self.used & ~self.reached]

    @property
    def complete(self) -> bool:
        return self.missing.size == 0

    def format(self) -> str:
        lines = [f"{'Z':>6} {'T_exp':>7} {'T_sim':>7} {'dT':>7}  note"]
        for z, te, ts, d, r, u in zip(self.Z, self.T_exp, self.T_sim, self.dT, self.reached,
                                      self.used):
            note = "" if u else f"beyond Zmax={self.Zmax:g}, not in RMS"
            if u and not r:
                note = f"NOT REACHED (run ends at T={self.T_end:.3f})"
            lines.append(f"{z:6.2f} {te:7.3f} {ts:7.3f} {d:+7.3f}  {note}".rstrip())
        n_used = int(self.used.sum())
        lines.append(f"RMS dT over {n_used} stations Z <= {self.Zmax:g}: {self.rms:.4f}"
                     + ("" if self.complete else
                        f"  ({self.missing.size} missing; RMS over reached: "
                        f"{self.rms_available:.4f})"))
        return "\n".join(lines)

    __str__ = format


def front_errors(t, front_x, L: float, g: float = 9.81, Zmax: float = FAR_WALL_Z,
                 wall_x: float = 0.0) -> FrontErrors:
    """Dam-break surge-front error against Martin & Moyce (docs/method.md §7).

    ``t`` (s) and ``front_x`` (m, e.g. ``probes.front_position`` of each output) are the
    simulated series; ``L`` the initial column width (m), ``wall_x`` the back wall. With
    T = t sqrt(2g/L) and Z = (front_x - wall_x)/L, the simulated time at station Z_k is the
    first sample crossing Z_k, linearly interpolated with the previous sample (T of the first
    sample if the front is already past Z_k there). A station never reached has NaN and
    ``reached`` False. NaN front samples (no connected water) never count as reaching.
    """
    if not (L > 0 and g > 0):
        raise ValueError("L and g must be positive")
    t, x = _series(t, front_x, "front_x")
    T = t * math.sqrt(2.0 * g / L)
    Z = (x - wall_x) / L
    Tk, Zk = load_martin_moyce_front()
    T_sim = np.full(Zk.shape, np.nan)
    for k, zk in enumerate(Zk):
        hit = np.flatnonzero(Z >= zk)          # NaN compares False
        if hit.size == 0:
            continue
        i = hit[0]
        if i == 0 or not np.isfinite(Z[i - 1]):
            T_sim[k] = T[i]
        else:
            z0, z1 = Z[i - 1], Z[i]
            w = (zk - z0) / (z1 - z0) if z1 > z0 else 1.0
            T_sim[k] = T[i - 1] + w * (T[i] - T[i - 1])
    reached = np.isfinite(T_sim)
    return FrontErrors(Z=Zk, T_exp=Tk, T_sim=T_sim, dT=T_sim - Tk, reached=reached,
                       used=Zk <= Zmax + 1e-12, Zmax=float(Zmax), T_end=float(T[-1]))


# -- dam-break residual height -------------------------------------------------------------------
@dataclass
class HeightErrors:
    """Residual-height error table (tau = t sqrt(g/L), H = h/(2L)) at the data tau."""
    tau: np.ndarray        # data tau
    H_exp: np.ndarray
    H_sim: np.ndarray      # simulated H interpolated at tau (NaN: not covered)
    dH: np.ndarray         # H_sim - H_exp
    covered: np.ndarray    # bool: the simulation gives H at this tau
    used: np.ndarray       # bool: tau <= tau_max (counts in the RMS)
    tau_max: float
    rms: float = field(init=False)
    rms_available: float = field(init=False)

    def __post_init__(self):
        ok = self.used & self.covered
        self.rms_available = _rms(self.dH[ok])
        self.rms = self.rms_available if ok.sum() == self.used.sum() and ok.any() else float("nan")

    @property
    def table(self) -> np.ndarray:
        """(n, 4) array: tau, H_exp, H_sim, dH (all data points; see ``used``)."""
        return np.column_stack([self.tau, self.H_exp, self.H_sim, self.dH])

    @property
    def missing(self) -> np.ndarray:
        """Data tau (<= tau_max) the simulated series does not cover."""
        return self.tau[self.used & ~self.covered]

    @property
    def complete(self) -> bool:
        return self.missing.size == 0

    def format(self) -> str:
        lines = [f"{'tau':>6} {'H_exp':>7} {'H_sim':>7} {'dH':>7}  note"]
        for ta, he, hs, d, c, u in zip(self.tau, self.H_exp, self.H_sim, self.dH, self.covered,
                                       self.used):
            note = "" if u else f"tau > {self.tau_max:g}, not in RMS"
            if u and not c:
                note = "NOT COVERED by the simulated series"
            lines.append(f"{ta:6.2f} {he:7.3f} {hs:7.3f} {d:+7.3f}  {note}".rstrip())
        lines.append(f"RMS dH over {int(self.used.sum())} points tau <= {self.tau_max:g}: "
                     f"{self.rms:.4f}"
                     + ("" if self.complete else
                        f"  ({self.missing.size} missing; RMS over covered: "
                        f"{self.rms_available:.4f})"))
        return "\n".join(lines)

    __str__ = format


def height_errors(t, height, L: float, g: float = 9.81, tau_max: float = TAU_MAX) -> HeightErrors:
    """Residual-height error against Martin & Moyce (docs/method.md §7).

    ``height`` (m above the floor, e.g. ``probes.residual_height``) at times ``t`` (s); the
    simulated H = height/(2L) is interpolated linearly in tau = t sqrt(g/L) at the data tau
    (no extrapolation: data tau outside the simulated span, or next to a NaN sample, are NaN
    and ``covered`` False).
    """
    if not (L > 0 and g > 0):
        raise ValueError("L and g must be positive")
    t, h = _series(t, height, "height")
    tau_s = t * math.sqrt(g / L)
    H_s = h / (2.0 * L)
    tau, H = load_martin_moyce_height()
    H_sim = _interp_strict(tau_s, H_s, tau)
    return HeightErrors(tau=tau, H_exp=H, H_sim=H_sim, dH=H_sim - H,
                        covered=np.isfinite(H_sim), used=tau <= tau_max + 1e-12,
                        tau_max=float(tau_max))


# -- solitary-wave run-up ------------------------------------------------------------------------
@dataclass
class RunupErrors:
    """Run-up R/d of the simulated runs against Su & Mirie and Chan & Street (exp)."""
    e: np.ndarray            # simulated H/d (sorted)
    R_sim: np.ndarray        # simulated max run-up R/d
    R_su_mirie: np.ndarray   # Su & Mirie at e
    d_su_mirie: np.ndarray   # R_sim - Su & Mirie
    cs_e: np.ndarray         # Chan & Street exp H/d inside the simulated range
    cs_R: np.ndarray
    cs_R_sim: np.ndarray     # simulated R/d interpolated at cs_e
    rms_su_mirie: float
    rms_chan_street: float   # NaN when no C&S point lies inside the simulated H/d range

    def format(self) -> str:
        lines = [f"{'H/d':>6} {'R/d sim':>8} {'Su&Mirie':>8} {'diff':>7}"]
        for a, b, c, d in zip(self.e, self.R_sim, self.R_su_mirie, self.d_su_mirie):
            lines.append(f"{a:6.3f} {b:8.3f} {c:8.3f} {d:+7.3f}")
        lines.append(f"RMS vs Su & Mirie: {self.rms_su_mirie:.4f}; RMS vs Chan & Street exp "
                     f"({self.cs_e.size} points in range): {self.rms_chan_street:.4f}")
        return "\n".join(lines)

    __str__ = format


def runup_errors(e, R_over_d) -> RunupErrors:
    """Run-up error (docs/method.md §7) of simulated runs (H/d = ``e``, max run-up ``R_over_d``).

    Against Su & Mirie: the difference at each simulated H/d. Against Chan & Street: the
    simulated runs are few and at other H/d than the measurements, so the simulated R/d(H/d) is
    interpolated linearly at each experimental H/d inside the simulated range, and the RMS is
    over those points (one reading of "the RMS against Chan & Street points").
    """
    e = np.asarray(e, dtype=np.float64).ravel()
    R = np.asarray(R_over_d, dtype=np.float64).ravel()
    if e.shape != R.shape or e.size == 0:
        raise ValueError("e and R_over_d must be non-empty and of equal length")
    order = np.argsort(e, kind="stable")
    e, R = e[order], R[order]
    sm = np.atleast_1d(su_mirie_runup(e))
    d = R - sm
    _, ce, cr = load_chan_street("exp")
    inside = (ce >= e[0]) & (ce <= e[-1])
    ce, cr = ce[inside], cr[inside]
    if e.size > 1 and np.any(np.diff(e) == 0):
        # repeated runs at one H/d: average them for the interpolation
        ue, inv = np.unique(e, return_inverse=True)
        uR = np.bincount(inv, weights=R) / np.bincount(inv)
    else:
        ue, uR = e, R
    c_sim = np.interp(ce, ue, uR) if ce.size else np.zeros(0)
    fin = np.isfinite(d)
    return RunupErrors(e=e, R_sim=R, R_su_mirie=sm, d_su_mirie=d, cs_e=ce, cs_R=cr,
                       cs_R_sim=c_sim, rms_su_mirie=_rms(d[fin]) if fin.all() else float("nan"),
                       rms_chan_street=_rms(c_sim - cr) if ce.size else float("nan"))


def oscillation_period(t, y, skip: float = 0.0) -> tuple[float, int]:
    """(period, number of half-periods used) from the zero crossings of y - mean(y) after
    ``skip`` s, each crossing time interpolated linearly; NaN if fewer than 3 crossings."""
    t, y = _series(t, y, "signal")
    keep = t >= skip
    t, y = t[keep], y[keep] - np.mean(y[keep])
    s = np.signbit(y)
    k = np.flatnonzero(s[1:] != s[:-1])
    if len(k) < 3:
        return float("nan"), 0
    tc = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    return float(2.0 * (tc[-1] - tc[0]) / (len(tc) - 1)), len(tc) - 1


def peaks_per_period(t, y, period: float) -> list[tuple[int, float, float]]:
    """[(period index, time of the maximum, maximum)] of y in each whole period [kT, (k+1)T)."""
    t, y = _series(t, y, "signal")
    out = []
    for k in range(int(t[-1] // period)):
        sel = (t >= k * period) & (t < (k + 1) * period) & np.isfinite(y)
        if sel.any():
            i = np.flatnonzero(sel)[np.argmax(y[sel])]
            out.append((k, float(t[i]), float(y[i])))
    return out


#: Lu et al. (2016) §3.1.2, of their own 3D barrier simulation (no experiment): the water
#: rolling back from the right wall "impacts the left wall" at "about 1.1 s", and "slams the
#: right wall" again at 1.8 s.
PAPER_3D_WALL_IMPACTS = (("left", 1.1), ("right", 1.8))


def slosh_extrema(t, centroid_x, window: float = 0.15, t_from: float = 0.3):
    """[(t, x, "right" | "left")]: the times after ``t_from`` at which the water's centroid
    is furthest right (a maximum) or left (a minimum) within +-``window`` s, i.e. when the
    sloshing mass is piled against a wall; the sides alternate (of two in a row on one side,
    the more extreme is kept; on a flat top, the first).  Extrema within ``window`` of the
    record's ends are left out (the true extremum may lie outside it)."""
    t, x = _series(t, centroid_x, "centroid")
    ok = np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.size < 3:
        return []
    out = []
    for k in np.flatnonzero((t >= t_from) & (t >= t[0] + window) & (t <= t[-1] - window)):
        near = np.abs(t - t[k]) <= window
        if x[k] >= x[near].max() and x[k] > x[near].min():
            side = "right"
        elif x[k] <= x[near].min() and x[k] < x[near].max():
            side = "left"
        else:
            continue
        if out and out[-1][2] == side:   # a flat top, or a plateau longer than 2 windows:
            if (x[k] > out[-1][1]) == (side == "right"):   # keep the more extreme sample
                out[-1] = (float(t[k]), float(x[k]), side)
            continue
        out.append((float(t[k]), float(x[k]), side))
    return out


def crest_time(t, y, still: float, top: float = 0.9) -> float:
    """Time of the crest of a pulse y(t) over the level ``still``: the vertex of a least-squares
    parabola through the contiguous samples around the maximum that stand above
    still + top (max - still).  The argmax alone is off by up to half a sample interval
    (2 ms at the solitary wave's 4 ms probes, 0.7 % of the crest speed between gauges 0.4 m
    apart); the top 10 % of a solitary crest spans some 40 samples."""
    t, y = _series(t, y, "gauge")
    i = int(np.nanargmax(y))
    level = still + top * (y[i] - still)
    lo, hi = i, i
    while lo > 0 and y[lo - 1] > level:
        lo -= 1
    while hi < len(y) - 1 and y[hi + 1] > level:
        hi += 1
    if hi - lo < 2:
        return float(t[i])
    a, b, _ = np.polyfit(t[lo:hi + 1] - t[i], y[lo:hi + 1], 2)
    if a >= 0.0:
        return float(t[i])
    return float(np.clip(t[i] - b / (2.0 * a), t[lo], t[hi]))


def crest_speed(t, gauges: dict, still: float | None = None) -> float:
    """Crest speed from the crest times (``crest_time``) at two or more gauges
    ({x: elevation series}); the slope of a least-squares line x(t_crest).  ``still`` is the
    still-water level; by default each series' first finite sample.  Gauges that never read
    a surface (all NaN) are left out."""
    xs = sorted(x for x in gauges if np.isfinite(np.asarray(gauges[x], dtype=float)).any())
    if len(xs) < 2:
        return float("nan")
    tc = []
    for x in xs:
        y = np.asarray(gauges[x], dtype=float)
        base = still if still is not None else float(y[np.isfinite(y)][0])
        tc.append(crest_time(t, y, base))
    return float(np.polyfit(tc, xs, 1)[0])


# -- wall-pressure signals (Lobovsky et al. 2014) -------------------------------------------------
#: p* = p/(rho g H) at which the water has arrived at a wall sensor: 4x the largest reading of
#: the digitised curves before the surge (0.023, their baseline drift), a tenth of the lowest
#: sensor's plateau (~0.5) and far below every first peak (0.5-2.8).
ARRIVAL_THRESHOLD = 0.1
#: the first peak is the largest p* within this many t* = t sqrt(g/H) after the arrival
#: (0.5: 87 ms at H = 0.3 m; the experiment's peaks come 0.04 and 0.26 after it, and the window
#: ends before the plateau window at the upper sensors)
PEAK_WINDOW = 0.5
#: the plateau: the water running up and falling back, between the impact and the second rise
PLATEAU_WINDOW = (3.2, 5.0)


def arrival_time(t, p, threshold: float = ARRIVAL_THRESHOLD) -> float:
    """First time p reaches ``threshold``, interpolated linearly with the sample before it
    (that sample's time if it is NaN or the first); NaN samples never count; NaN if never."""
    t, p = _series(t, p, "pressure")
    hit = np.flatnonzero(p >= threshold)
    if hit.size == 0:
        return float("nan")
    i = hit[0]
    if i == 0 or not np.isfinite(p[i - 1]) or t[i] == t[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (threshold - p[i - 1]) / (p[i] - p[i - 1]) * (t[i] - t[i - 1]))


def first_peak(t, p, t_arrival: float, window: float = PEAK_WINDOW,
               exclude=None) -> tuple[float, float, int]:
    """(time, value, index) of the largest finite sample with t_arrival <= t <= t_arrival +
    window, leaving out the samples where ``exclude`` (a mask) is True; NaNs and -1 if none."""
    t, p = _series(t, p, "pressure")
    sel = (t >= t_arrival) & (t <= t_arrival + window) & np.isfinite(p)
    if exclude is not None:
        sel &= ~np.asarray(exclude, bool)
    if not sel.any():
        return float("nan"), float("nan"), -1
    i = int(np.flatnonzero(sel)[np.argmax(p[sel])])
    return float(t[i]), float(p[i]), i


def time_mean(t, p, lo: float, hi: float) -> float:
    """Time average of the piecewise-linear curve through the finite samples over [lo, hi]
    (not the sample mean: digitised curves are sampled densely where they are steep); NaN
    unless the finite samples span the window."""
    t, p = _series(t, p, "pressure")
    ok = np.isfinite(p)
    t, p = t[ok], p[ok]
    if t.size < 2 or t[0] > lo or t[-1] < hi or not hi > lo:
        return float("nan")
    inner = (t > lo) & (t < hi)
    tt = np.concatenate([[lo], t[inner], [hi]])
    pp = np.concatenate([_interp_strict(t, p, np.array([lo])), p[inner],
                         _interp_strict(t, p, np.array([hi]))])
    return float(np.sum(0.5 * (pp[1:] + pp[:-1]) * np.diff(tt)) / (hi - lo))


def single_sample_spikes(p, k: float = 3.0, floor: float = ARRIVAL_THRESHOLD) -> np.ndarray:
    """Mask of the samples that stand alone: above (below) both neighbours, and |p_i - m_i| >
    (k - 1) max(|m_i|, floor), m_i the mean of the two neighbours (both finite). With k = 3:
    above 3 m_i, or below -m_i; where the neighbours read less than ``floor``, a jump of
    (k - 1) floor. A step is never a spike, nor the neighbour of one."""
    p = np.asarray(p, dtype=np.float64).ravel()
    lo, hi, m = _neighbours(p)
    with np.errstate(invalid="ignore"):
        big = np.abs(p - m) > (k - 1.0) * np.maximum(np.abs(m), floor)   # NaN: False
        return big & ((p > hi) | (p < lo))


def _neighbours(p: np.ndarray):
    """min, max and mean of (p_{i-1}, p_{i+1}), NaN at both ends."""
    lo, hi, m = (np.full(p.size, np.nan) for _ in range(3))
    if p.size >= 3:
        a, b = p[:-2], p[2:]
        lo[1:-1], hi[1:-1], m[1:-1] = np.minimum(a, b), np.maximum(a, b), 0.5 * (a + b)
    return lo, hi, m


@dataclass
class Spikiness:
    """How spiky a probe series is (units of the series)."""
    samples: int           # finite samples
    max_jump: float        # largest |p_{i+1} - p_i| between finite neighbours
    t_max_jump: float      # time of the later sample of that jump
    median_jump: float     # the median |p_{i+1} - p_i|: the sample-to-sample noise
    spikes_up: int         # single-sample spikes above their neighbours
    spikes_down: int       # ... below them
    max_spike: float       # the largest up-spike's value (NaN if none)
    t_max_spike: float


def spikiness(t, p, k: float = 3.0, floor: float = ARRIVAL_THRESHOLD,
              t_from: float = -math.inf) -> Spikiness:
    """Sample-to-sample jumps and single-sample spikes (``single_sample_spikes``) of p(t) from
    the last sample before ``t_from`` on (validate: from the arrival, so that the sample that
    arrives is judged too)."""
    t, p = _series(t, p, "pressure")
    i0 = max(int(np.searchsorted(t, t_from)) - 1, 0)
    t, p = t[i0:], p[i0:]
    d = np.abs(np.diff(p))
    fin = np.isfinite(d)
    j = int(np.flatnonzero(fin)[np.argmax(d[fin])]) if fin.any() else -1
    s = single_sample_spikes(p, k, floor)
    up = s & (p > _neighbours(p)[2])
    iu = np.flatnonzero(up)
    ib = iu[np.argmax(p[iu])] if iu.size else -1
    return Spikiness(samples=int(np.isfinite(p).sum()),
                     max_jump=float(d[j]) if j >= 0 else float("nan"),
                     t_max_jump=float(t[j + 1]) if j >= 0 else float("nan"),
                     median_jump=float(np.median(d[fin])) if fin.any() else float("nan"),
                     spikes_up=int(up.sum()), spikes_down=int((s & ~up).sum()),
                     max_spike=float(p[ib]) if ib >= 0 else float("nan"),
                     t_max_spike=float(t[ib]) if ib >= 0 else float("nan"))
