"""Plots against the experiments (need matplotlib, imported only here): the dam-break front
and residual height, the run-up over H/d, and the wall pressure against Lobovsky et al. (2014)."""
from __future__ import annotations

import math
import os

import numpy as np

from .data import load_chan_street, load_martin_moyce_front, load_martin_moyce_height, su_mirie_runup
from .metrics import FAR_WALL_Z, TAU_MAX, front_errors, height_errors


# -- plot ----------------------------------------------------------------------------------------
def plot_dam_break(t, front, height, L: float, g: float = 9.81, path="dam_break.png", *,
                   wall_x: float = 0.0, label: str = "FPM", title: str | None = None,
                   Zmax: float = FAR_WALL_Z, tau_max: float = TAU_MAX, dpi: int = 120):
    """Write one PNG: front Z vs T (left) and residual height H vs tau (right), simulated
    (line) against Martin & Moyce (markers). ``front`` and ``height`` are in m, either may be
    None (panel with the experiment only). Returns the path. Needs matplotlib."""
    t = np.asarray(t, dtype=np.float64)
    fig = _figure((10.0, 4.2))
    ax1, ax2 = fig.subplots(1, 2)

    Te, Ze = load_martin_moyce_front()
    ax1.plot(Te, Ze, "o", mfc="none", color="k", label="Martin & Moyce (1952)")
    if front is not None:
        f = np.asarray(front, dtype=np.float64)
        ax1.plot(t * math.sqrt(2 * g / L), (f - wall_x) / L, "-", color="C0", label=label)
        fe = front_errors(t, f, L, g, Zmax=Zmax, wall_x=wall_x)
        ax1.text(0.97, 0.04, f"RMS ΔT (Z≤{Zmax:g}) = {fe.rms:.3f}", transform=ax1.transAxes,
                 ha="right", va="bottom", fontsize=9)
    ax1.axhline(Zmax, color="0.6", ls="--", lw=0.8, label="far wall")
    ax1.set_xlabel(r"$T = t\,\sqrt{2g/L}$")
    ax1.set_ylabel(r"$Z = x/L$ (surge front)")
    ax1.set_title("Surge front")
    ax1.grid(alpha=0.3)
    ax1.legend(loc="upper left", fontsize=9)

    tau_e, He = load_martin_moyce_height()
    ax2.plot(tau_e, He, "s", mfc="none", color="k", label="Martin & Moyce (1952)")
    if height is not None:
        h = np.asarray(height, dtype=np.float64)
        ax2.plot(t * math.sqrt(g / L), h / (2 * L), "-", color="C1", label=label)
        he = height_errors(t, h, L, g, tau_max=tau_max)
        ax2.text(0.97, 0.96, f"RMS ΔH (τ≤{tau_max:g}) = {he.rms:.3f}", transform=ax2.transAxes,
                 ha="right", va="top", fontsize=9)
    ax2.axvline(tau_max, color="0.6", ls="--", lw=0.8, label=f"τ = {tau_max:g} (check limit)")
    ax2.set_xlabel(r"$\tau = t\,\sqrt{g/L}$")
    ax2.set_ylabel(r"$H = h/(2L)$ (height at the left wall)")
    ax2.set_title("Residual column height")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower left", fontsize=9)

    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def _figure(size):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plots need matplotlib (pip install 'taichi-fpm[plots]')") from exc
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, dpi):
    fig.tight_layout()
    path = os.fspath(path)
    parent = os.path.dirname(path)
    if parent:
        os.makedirs(parent, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def plot_runup(e, R_over_d, path="runup.png", *, label: str = "FPM", title: str | None = None,
               dpi: int = 120):
    """R/d against H/d: simulated runs, Chan & Street (1970) experiments and SUMMAC model, and
    the Su & Mirie (1980) curve.  Needs matplotlib."""
    fig = _figure((6.0, 4.5))
    ax = fig.subplots()
    k, ce, cr = load_chan_street()
    ax.plot(ce[k == "exp"], cr[k == "exp"], "o", mfc="none", color="k",
            label="Chan & Street (1970), experiment")
    if (k == "summac").any():
        ax.plot(ce[k == "summac"], cr[k == "summac"], "^", mfc="none", color="0.4",
                label="Chan & Street (1970), SUMMAC")
    es = np.linspace(0.0, 0.65, 100)
    ax.plot(es, su_mirie_runup(es), "--", color="0.3", label="Su & Mirie (1980)")
    ax.plot(e, R_over_d, "s-", color="C3", label=label)
    ax.set_xlabel("H/d")
    ax.set_ylabel("R/d (maximum run-up on the wall)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    if title:
        ax.set_title(title)
    return _save(fig, path, dpi)


def plot_wall_pressure(t_star, sensors, path="validation.png", *, label: str = "FPM",
                       title: str | None = None, threshold: float = 0.1,
                       plateau=(3.2, 5.0), dpi: int = 120):
    """p* against t* at each wall sensor, simulated (line) over Lobovsky et al. (2014) (black),
    one panel a sensor. ``sensors``: [(sensor number, z in m, simulated p* series or None)].
    The vertical scale is the experiment's (a simulated spike above it is named, not drawn
    to its top); the plateau window is shaded, the arrival threshold dashed.  Needs matplotlib."""
    from .data import load_lobovsky
    exp = load_lobovsky()
    t_star = np.asarray(t_star, dtype=np.float64)
    fig = _figure((8.0, 2.6 * len(sensors) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(sensors), 1, sharex=True))
    for ax, (s, z, p) in zip(axes, sensors):
        _, te, pe = exp[s]
        top = 1.4 * max(float(pe.max()), 1.0)
        ax.plot(te, pe, ".-", color="k", lw=1.0, ms=3, label="Lobovsky et al. (2014)")
        if p is not None:
            p = np.asarray(p, dtype=np.float64)
            ax.plot(t_star, p, "-", color="C0", lw=0.9, label=label)
            if np.isfinite(p).any() and np.nanmax(p) > top:
                k = int(np.nanargmax(p))
                ax.text(0.01, 0.95, f"{label} max p* = {p[k]:.3g} at t* = {t_star[k]:.3f} "
                        "(off scale)", transform=ax.transAxes, va="top", fontsize=8, color="C0")
        ax.axvspan(*plateau, color="0.9", zorder=0,
                   label=f"plateau t* {plateau[0]:.1f}-{plateau[1]:.1f}")
        ax.axhline(threshold, color="0.5", ls="--", lw=0.7, label=f"arrival p* = {threshold:g}")
        ax.set_ylim(-0.25 * top / 1.4, top)
        ax.set_ylabel(r"$p^* = p/\rho g H$")
        ax.set_title(f"sensor {s}, z = {1000 * z:g} mm", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(r"$t^* = t\,\sqrt{g/H}$")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)
