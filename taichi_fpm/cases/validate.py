"""``taichi-fpm validate``: a benchmark case's run compared with its reference, printed.

The case is told by the scene: a solitary-wave paddle (crest, speed, run-up against
sqrt(g (H + d)) and Su & Mirie), a swayed or rolled tank (pressure peaks per period), a free
surface with a cosine (free-sloshing period against linear theory), a dam break of Lobovsky
et al.'s proportions with pressure points on the far wall (the wall pressure against their
sensors), else a dam break (front and residual height against Martin & Moyce, and the
sloshing after the surge).
"""
from __future__ import annotations

import json

import numpy as np

from ..setup import fluid_height
from .data import (LOBOVSKY_H, LOBOVSKY_L, LOBOVSKY_TANK, linear_sloshing_period,
                   load_lobovsky, solitary_speed, su_mirie_runup)
from .metrics import (ARRIVAL_THRESHOLD, PAPER_3D_WALL_IMPACTS, PEAK_WINDOW, PLATEAU_WINDOW,
                      arrival_time, crest_speed, crest_time, first_peak, front_errors,
                      height_errors, oscillation_period, peaks_per_period,
                      single_sample_spikes, slosh_extrema, spikiness, time_mean)
from .plots import plot_dam_break, plot_wall_pressure


def validate(scene, pr: dict, out, warn=print) -> None:
    """Print the comparison for the run whose probes are ``pr`` (``read_probes``) in ``out``."""
    kinds = {m.type for m in scene.motions}
    if "piston_solitary" in kinds:
        _validate_wave(scene, pr)
    elif kinds & {"sway", "roll", "table"}:
        _validate_sloshing(scene, pr, out)
    elif any(b.surface_amplitude for b in scene.fluid_blocks):
        _validate_free_sloshing(scene, pr)
    elif lobovsky_sensors(scene):
        _validate_wall_pressure(scene, pr, out, warn)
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
    _print_steps(out)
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
    for k_pt, pt in enumerate(scene.output.pressure_points):
        name = f"p_{k_pt}"
        if name not in pr:
            continue
        print(f"\npeak pressure at {name} ({pt}) in each excitation period T = {period:g} s: "
              f"of the probe samples, with their 99th percentile (a peak far above it is a "
              f"burst of one to a few steps: an impact, or a numerical spike), and of every "
              f"step (the column p_{k_pt}_max; older runs lack it)")
        t_all, p_all = np.asarray(pr["t"]), np.asarray(pr[name])
        step_max = pr.get(f"{name}_max")
        for k, t, p in peaks_per_period(t_all, p_all, period):
            inside = (t_all >= k * period) & (t_all < (k + 1) * period)
            sel = inside & np.isfinite(p_all)
            line = (f"  period {k + 1:2d}: {p:9.1f} Pa at t = {t:.3f} s   "
                    f"99th percentile {np.percentile(p_all[sel], 99):8.1f} Pa")
            if step_max is not None:
                peaks = np.where(inside, np.asarray(step_max, float), np.nan)
                if np.isfinite(peaks).any():
                    j = int(np.nanargmax(peaks))
                    line += f"   every step: {peaks[j]:9.1f} Pa (the row at t = {t_all[j]:.3f} s)"
            print(line)
    _print_steps(out)


def _print_steps(out):
    """What the run's steps.jsonl says of the point cloud: fallback fits, penetration
    corrections, rows left ill posed, and the fastest fluid."""
    try:
        steps = [json.loads(s) for s in (out / "steps.jsonl").read_text().splitlines()]
    except OSError:
        return
    n = len(steps)
    if not n:
        return
    fb = sum(s["fallback"] > 0 for s in steps) / n
    pen = sum(s["penetration"] > 0 for s in steps) / n
    print(f"\n{n} steps: {100 * fb:.1f} % with a fallback stencil, {100 * pen:.1f} % with a "
          f"penetration correction; mean fallbacks per step "
          f"{np.mean([s['fallback'] for s in steps]):.2f}")
    left = [s.get("ill_posed_left", 0) for s in steps]      # absent before 45dab8a
    print(f"interior rows still ill posed after the merges (extrapolated, docs/method.md "
          f"§1.12): {sum(v > 0 for v in left)} steps, {sum(left)} rows in all")
    merged = sum(s.get("merged", 0) for s in steps)
    filled = [s.get("filled", 0) for s in steps]             # absent before the filling
    print(f"points merged {merged}; holes filled {sum(filled)} (in {sum(v > 0 for v in filled)} "
          f"steps), {sum(s.get('unfilled', 0) for s in steps)} left for want of a free slot")
    k = int(np.argmax([s["umax"] for s in steps]))
    print(f"fastest fluid {steps[k]['umax']:.2f} m/s at t = {steps[k]['t']:.4f} s (step "
          f"{steps[k]['step']})")


def _validate_free_sloshing(scene, pr):
    L = scene.container.upper[0] - scene.container.lower[0]
    h = fluid_height(scene)
    g = float(np.linalg.norm(scene.gravity))
    T_lin = linear_sloshing_period(L, h, g)
    T, n = oscillation_period(pr["t"], pr["centroid_x"])
    print(f"\nfree sloshing, L = {L:g} m, h = {h:g} m: first-mode period from the centre of "
          f"mass {T:.4f} s over {n} half-periods; linear theory {T_lin:.4f} s "
          f"({100 * (T / T_lin - 1):+.2f} %)")


def lobovsky_sensors(scene) -> dict:
    """{probe index: (sensor, z in m)}: the pressure points of a 2D dam break of Lobovsky et
    al.'s proportions (one column L = 2H at the left wall, the tank 1.61/0.3 H long, 1 %) that
    sit on the far wall at a sensor's height (scaled by H/0.3 m, to 0.1 % of H); {} otherwise."""
    c, blocks = scene.container, scene.fluid_blocks
    if scene.dimension != 2 or scene.motions or len(blocks) != 1:
        return {}
    b = blocks[0]
    H, L = b.upper[1] - b.lower[1], b.upper[0] - b.lower[0]
    if (b.lower[0] != c.lower[0] or b.lower[1] != c.lower[1]
            or abs(L / H - LOBOVSKY_L / LOBOVSKY_H) > 0.01 * LOBOVSKY_L / LOBOVSKY_H
            or abs((c.upper[0] - c.lower[0]) / H - LOBOVSKY_TANK / LOBOVSKY_H)
            > 0.01 * LOBOVSKY_TANK / LOBOVSKY_H):
        return {}
    out = {}
    for k, (x, y) in enumerate(scene.output.pressure_points):
        for s, (z, _, _) in load_lobovsky().items():
            if (abs(x - c.upper[0]) <= 1e-3 * H
                    and abs(y - c.lower[1] - z * H / LOBOVSKY_H) <= 1e-3 * H):
                out[k] = (s, z)
    return out


def _validate_wall_pressure(scene, pr, out, warn):
    H = scene.fluid_blocks[0].upper[1] - scene.fluid_blocks[0].lower[1]
    g = float(np.linalg.norm(scene.gravity))
    rho_gH = scene.material.density * g * H
    ts = np.asarray(pr["t"]) * np.sqrt(g / H)
    exp = load_lobovsky()
    probes = lobovsky_sensors(scene)
    thr, win, (lo, hi) = ARRIVAL_THRESHOLD, PEAK_WINDOW, PLATEAU_WINDOW
    print(f"\nwall pressure against Lobovsky et al. (2014), H = {H:g} m, t* = t sqrt(g/H), "
          f"p* = p/(rho g H); run to t* = {ts[-1]:.3f}\n"
          f"arrival: first t* with p* >= {thr:g}; first peak: largest p* in [arrival, arrival "
          f"+ {win:g}]; plateau: time mean of p* over t* {lo:.1f}-{hi:.1f}")
    rows, sensors = [], []
    for k, (s, z) in sorted(probes.items()):
        p = np.asarray(pr[f"p_{k}"]) / rho_gH
        _, te, pe = exp[s]
        a_s, a_e = arrival_time(ts, p), arrival_time(te, pe)
        spikes = single_sample_spikes(p)
        (tp_s, pp_s, i_s), (tp_e, pp_e, _) = first_peak(ts, p, a_s), first_peak(te, pe, a_e)
        m_s, m_e = time_mean(ts, p, lo, hi), time_mean(te, pe, lo, hi)
        print(f"\nsensor {s}, z = {1000 * z:g} mm (p_{k} at {scene.output.pressure_points[k]})")
        wet = np.isfinite(p)
        print(f"  arrival t*       sim {a_s:7.3f}   exp {a_e:7.3f}   diff {a_s - a_e:+.3f}"
              + (f"   (the sim's wall there wet from t* {ts[wet][0]:.3f}; NaN while dry)"
                 if wet.any() else "   (the sim's wall there never wet)"))
        print(f"  first peak p*    sim {pp_s:7.3f} at t* {tp_s:.3f}{_edge(tp_s, a_s + win, ts)}"
              f"   exp {pp_e:7.3f} at t* {tp_e:.3f}{_edge(tp_e, a_e + win, te)}   "
              f"diff {pp_s - pp_e:+.3f} ({100 * (pp_s / pp_e - 1):+.0f} %)")
        print(f"  plateau mean p*  sim {m_s:7.3f}   exp {m_e:7.3f}   diff {m_s - m_e:+.3f} "
              f"({100 * (m_s / m_e - 1):+.1f} %)")
        rows.append((s, spikiness(ts, p, t_from=a_s), bool(i_s >= 0 and spikes[i_s]),
                     first_peak(ts, p, a_s, exclude=spikes)))
        sensors.append((s, z, p))
    for k in set(range(len(scene.output.pressure_points))) - set(probes):
        warn(f"p_{k} at {scene.output.pressure_points[k]} is at no sensor: not compared")
    _print_steps(out)
    dts = float(np.median(np.diff(ts))) if ts.size > 1 else float("nan")
    print(f"\nhow spiky the simulated p* is from its arrival on (a sample every dt* = "
          f"{dts:.4f}): dp* between samples; a spike is one sample above both neighbours and 3x "
          f"their mean (or below both and minus it; the mean's size floored at {thr:g})")
    print(f"{'sensor':>6} {'samples':>7} {'median |dp*|':>12} {'largest |dp*| (at t*)':>22} "
          f"{'spikes up/down':>14} {'largest spike (at t*)':>22} {'peak a spike?':>13} "
          f"{'peak without spikes':>20}")
    for s, sp, is_spike, (tq, pq, _) in rows:
        print(f"{s:>6} {sp.samples:>7} {sp.median_jump:>12.3f} "
              f"{sp.max_jump:>12.3f} ({sp.t_max_jump:6.3f}) "
              f"{sp.spikes_up:>7}/{sp.spikes_down:<6} "
              f"{sp.max_spike:>12.3f} ({sp.t_max_spike:6.3f}) "
              f"{'yes' if is_spike else 'no':>13} {pq:>10.3f} ({tq:6.3f})")
    png = out / "validation.png"
    try:
        plot_wall_pressure(ts, sensors, path=png, threshold=thr, plateau=(lo, hi),
                           title=f"{scene.name}: dx = {scene.discretisation.dx:g} m")
        print(f"\nplot: {png}")
    except ImportError as e:
        warn(str(e))


def _edge(t_peak, t_end, t):
    """A note when the 'peak' is the window's last sample: the curve is still rising there."""
    later = np.asarray(t)[np.asarray(t) > t_peak]
    return " (window's end: still rising)" if later.size and later[0] > t_end else ""
