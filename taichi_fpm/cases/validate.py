"""``taichi-fpm validate``: a benchmark case's run compared with its reference, printed.

The case is told by the scene: a solitary-wave paddle (crest, speed, run-up against
sqrt(g (H + d)) and Su & Mirie), a swayed or rolled tank (pressure peaks per period), a free
surface with a cosine (free-sloshing period against linear theory), else a dam break (front
and residual height against Martin & Moyce, and the sloshing after the surge).
"""
from __future__ import annotations

import json

import numpy as np

from ..setup import fluid_height
from .data import linear_sloshing_period, solitary_speed, su_mirie_runup
from .metrics import (PAPER_3D_WALL_IMPACTS, crest_speed, crest_time, front_errors,
                      height_errors, oscillation_period, peaks_per_period, slosh_extrema)
from .plots import plot_dam_break


def validate(scene, pr: dict, out, warn=print) -> None:
    """Print the comparison for the run whose probes are ``pr`` (``read_probes``) in ``out``."""
    kinds = {m.type for m in scene.motions}
    if "piston_solitary" in kinds:
        _validate_wave(scene, pr)
    elif kinds & {"sway", "roll", "table"}:
        _validate_sloshing(scene, pr, out)
    elif any(b.surface_amplitude for b in scene.fluid_blocks):
        _validate_free_sloshing(scene, pr)
    else:
        _validate_dam_break(scene, pr, out, warn)


def _validate_dam_break(scene, pr, out, warn):
    L = max(b.upper[0] for b in scene.fluid_blocks) - scene.container.lower[0]
    wall_x = scene.container.lower[0]
    g = float(np.linalg.norm(scene.gravity))
    Zmax = (scene.container.upper[0] - wall_x) / L
    if scene.obstacles:      # Martin & Moyce's curve holds up to the first obstacle only
        Zmax = min(Zmax, (min(b.lower[0] for b in scene.obstacles) - wall_x) / L)
    fe = front_errors(pr["t"], pr["front"], L, g, Zmax=Zmax, wall_x=wall_x)
    he = height_errors(pr["t"], pr["residual_height"], L, g)
    print(f"\nsurge front against Martin & Moyce (1952), L = {L:g} m, T = t sqrt(2g/L), Z = x/L")
    print(fe.format())
    print("\nresidual column height against Martin & Moyce (1952), tau = t sqrt(g/L), H = h/2L")
    print(he.format())
    _print_slosh(scene, pr)
    png = out / "validation.png"
    try:
        plot_dam_break(pr["t"], pr["front"], pr["residual_height"], L, g, path=png,
                       wall_x=wall_x, title=f"{scene.name}: dx = {scene.discretisation.dx:g} m",
                       Zmax=Zmax)
        print(f"\nplot: {png}")
    except ImportError as e:
        warn(str(e))


def _print_slosh(scene, pr):
    """After the surge: when the water piles against each end wall (centroid extrema); the
    3D barrier case beside the times the paper's own simulation gives."""
    ext = slosh_extrema(pr["t"], pr["centroid_x"])
    if not ext:
        return
    print("\nsloshing after the surge: the water's centroid furthest right / left")
    for t, x, side in ext:
        print(f"  t = {t:.3f} s  centroid x = {x:.4f} m  ({side} wall)")
    if scene.dimension == 3 and scene.obstacles:
        print("  paper (Lu et al. 2016, its own simulation, no experiment): "
              + ", ".join(f"{side} wall at about {t:g} s" for side, t in PAPER_3D_WALL_IMPACTS))


def _validate_wave(scene, pr):
    m = next(m for m in scene.motions if m.type == "piston_solitary")
    d, e = m.depth, m.height_ratio
    g = float(np.linalg.norm(scene.gravity))
    print(f"\nsolitary wave H/d = {e:g}, d = {d:g} m, H = {e * d:.4g} m")
    gauges = {}
    for name in pr:
        if name.startswith("gauge_") and np.isfinite(pr[name]).any():
            x = float(name[6:])
            gauges[x] = pr[name]
            k = int(np.nanargmax(pr[name]))
            crest = pr[name][k] - d
            print(f"  gauge x = {x:g} m: crest {crest:.4g} m = {crest / (e * d):.3f} H at "
                  f"t = {crest_time(pr['t'], pr[name], d):.4f} s (top-10 % fit; largest "
                  f"sample at {pr['t'][k]:.3f} s)")
    c_theory = solitary_speed(e, d, g)
    c = crest_speed(pr["t"], gauges, still=d)
    if np.isfinite(c):
        print(f"  crest speed {c:.4g} m/s; sqrt(g (H + d)) = {c_theory:.4g} m/s "
              f"({100 * (c / c_theory - 1):+.1f} %)")
    if "runup" in pr and np.isfinite(pr["runup"]).any():
        k = int(np.nanargmax(pr["runup"]))
        R = (pr["runup"][k] - d) / d
        sm = su_mirie_runup(e)
        print(f"  maximum run-up R/d = {R:.4f} at t = {pr['t'][k]:.3f} s; Su & Mirie {sm:.4f} "
              f"({100 * (R / sm - 1):+.1f} %)")


def _validate_sloshing(scene, pr, out):
    m = next((m for m in scene.motions if m.type in ("sway", "roll")), None)
    period = m.period if m is not None else float(pr["t"][-1])   # a table: the whole run
    for name in (n for n in pr if n.startswith("p_")):
        pt = scene.output.pressure_points[int(name[2:])]
        print(f"\npeak pressure at {name} ({pt}) in each excitation period T = {period:g} s "
              f"(and the 99th percentile of the probe samples in it: a peak far above it is a "
              f"single-step impact spike)")
        t_all, p_all = np.asarray(pr["t"]), np.asarray(pr[name])
        for k, t, p in peaks_per_period(t_all, p_all, period):
            sel = (t_all >= k * period) & (t_all < (k + 1) * period) & np.isfinite(p_all)
            print(f"  period {k + 1:2d}: {p:9.1f} Pa at t = {t:.3f} s   "
                  f"99th percentile {np.percentile(p_all[sel], 99):8.1f} Pa")
    try:
        steps = [json.loads(s) for s in (out / "steps.jsonl").read_text().splitlines()]
    except OSError:
        return
    n = len(steps)
    if n:
        fb = sum(s["fallback"] > 0 for s in steps) / n
        pen = sum(s["penetration"] > 0 for s in steps) / n
        print(f"\n{n} steps: {100 * fb:.1f} % with a fallback stencil, {100 * pen:.1f} % with a "
              f"penetration correction; mean fallbacks per step "
              f"{np.mean([s['fallback'] for s in steps]):.2f}")


def _validate_free_sloshing(scene, pr):
    L = scene.container.upper[0] - scene.container.lower[0]
    h = fluid_height(scene)
    g = float(np.linalg.norm(scene.gravity))
    T_lin = linear_sloshing_period(L, h, g)
    T, n = oscillation_period(pr["t"], pr["centroid_x"])
    print(f"\nfree sloshing, L = {L:g} m, h = {h:g} m: first-mode period from the centre of "
          f"mass {T:.4f} s over {n} half-periods; linear theory {T_lin:.4f} s "
          f"({100 * (T / T_lin - 1):+.2f} %)")
