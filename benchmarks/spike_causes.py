"""Which single-sample spikes of a scene's pressure points coincide with a switch of the
discretisation next to the point, in the spike's step or the step before: a fluid point within
R h0 of it turning from a free-surface point (a p = 0 row) to an interior row or back, a wall
point there turning wet or dry (a dry wall and its dummies leave every kernel sum and stencil),
or a fluid point there merged away; and which come with an impact: water arriving at the wall.

    python benchmarks/spike_causes.py [SCENE] [--radius R] [--end-time T] [--top N]
                                      [--save FILE.npz] [--set k=v ...]

SCENE defaults to lobovsky_2014.  The scene is stepped through the Python API without
outputs (the same steps as ``taichi-fpm run``, which never cuts dt for a frame), and every
pressure point is read after every step with the probes' own MLS fit.  Spikes are
``metrics.single_sample_spikes`` of these per-step series (a sample above both neighbours and
3x their mean, or below both and below minus it), not of ``probes.csv``'s samples, which
``taichi-fpm validate`` counts.  Each switch's column gives the spikes it comes with, and in
brackets the share of all steps that have one (what chance alone would give); the rest stay
unexplained (impacts, or rows that went bad without a switch).

An impact stops water that moves towards the wall: in the step before the spike the fluid
within R h0 of the point approaches the wall (its mean velocity relative to the nearest wall
point, along the face's normal) faster than IMPACT_SPEED sqrt(g H).  The N largest spikes are listed with that speed before and after, the pressure impulse
p dt over rho u h0 (order one for water of the support's depth stopped in one step), the
switches, and the class: impact, switch (a switch and no impact), or unexplained.
"""
import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the approach speed, in sqrt(g H), above which a spike counts as an impact: a quarter of the
#: surge's scale.  The Lobovsky surge arrives at 1.4 sqrt(gH); the water that turns up the wall
#: over the plateau after it approaches at 0.1-0.2 sqrt(gH), a steady stagnation flow
IMPACT_SPEED = 0.25


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", nargs="?", default="lobovsky_2014")
    ap.add_argument("--radius", type=float, default=1.0, help="in h0 (default 1)")
    ap.add_argument("--end-time", type=float, default=None)
    ap.add_argument("--top", type=int, default=12, help="spikes listed per point (default 12)")
    ap.add_argument("--save", default=None, help="write the per-step series to this .npz")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    from taichi_fpm.cases.metrics import single_sample_spikes
    from taichi_fpm.constants import FLUID, MERGED, WALL
    from taichi_fpm.runs.probes import pressures
    from taichi_fpm.scene import load_scene
    from taichi_fpm.solver import Simulation, backend
    backend.init("cpu", "f64", announce=None)
    path = a.scene if a.scene.endswith((".yaml", ".yml")) else \
        os.path.join(ROOT, "scenes", a.scene + ".yaml")
    sc = load_scene(path, a.set)
    points = np.asarray(sc.output.pressure_points, float)
    if not len(points):
        sys.exit(f"{path}: output.pressure_points is empty: nothing to probe")
    end = sc.time.end if a.end_time is None else a.end_time
    sim = Simulation(sc, log=lambda *m: None)
    h0 = sim.params.h0
    rho, g, H = sc.material.density, float(np.linalg.norm(sc.gravity)), \
        max(b.upper[-1] - b.lower[-1] for b in sc.fluid_blocks)
    # each point's wall face (the container's nearest face) and its inward normal
    lo_c, hi_c = np.asarray(sc.container.lower, float), np.asarray(sc.container.upper, float)
    normals = []
    for pt in points:
        d = np.concatenate([pt - lo_c, hi_c - pt])
        f = int(np.argmin(np.abs(d)))
        nrm = np.zeros(len(pt))
        nrm[f % len(pt)] = 1.0 if f < len(pt) else -1.0
        normals.append(nrm)
    last = np.full(sim.particles.n, -1, np.int32)     # by id: the flag in the step before
    near_before = [np.zeros(0, np.int64) for _ in points]   # fluid ids near each point
    t, p, switches = [], [], []     # switches[step][point] = (to interior, to surface, wall, merged)
    un, pmax = [], []       # fluid's normal velocity at each point; the largest fluid p, where
    start = time.perf_counter()
    while sim.t < end - 1e-12:
        sim.step()
        s = sim.state()
        fluid, walls = s.kind == FLUID, s.kind == WALL
        kind_of = np.full(last.size, -1, np.int64)
        kind_of[s.id] = s.kind
        counted = fluid | walls
        ids, flags = s.id[counted], s.surface[counted]
        before = np.where(last[ids] >= 0, last[ids], flags)    # no flag yet: no flip
        last[ids] = flags
        xc, fc = s.x[counted], fluid[counted]
        wx = s.x[walls]
        row_sw, row_u = [], []
        frame = sim.bodies.frame(0, sim.t)      # the points are tank-fixed
        row_p = pressures(sc, s, frame)         # the probes' own fit
        for k, pt in enumerate(frame.to_world(points)):
            near = ((xc - pt) ** 2).sum(1) < (a.radius * h0) ** 2
            nf, nw = near & fc, near & ~fc
            merged = int((kind_of[near_before[k]] == MERGED).sum())
            near_before[k] = ids[nf]
            w = np.flatnonzero(walls)[np.argmin(((wx - pt) ** 2).sum(1))]   # nearest wall point
            nrm = normals[k] if frame.R is None else frame.R @ normals[k]
            nearf = fluid & (((s.x - pt) ** 2).sum(1) < (a.radius * h0) ** 2)
            row_u.append(float(((s.v[nearf] - s.v[w]) @ nrm).mean()) if nearf.any()
                         else np.nan)       # > 0: away from the wall
            row_sw.append((int((nf & (before == 1) & (flags == 0)).sum()),
                           int((nf & (before == 0) & (flags == 1)).sum()),
                           int((nw & (before != flags)).sum()), merged))
        t.append(sim.t), p.append(row_p), switches.append(row_sw)
        un.append(row_u)
        pf = np.where(fluid, s.p, -np.inf)
        pmax.append([pf.max(), *s.x[int(np.argmax(pf))]])
    wall = time.perf_counter() - start
    t, p = np.array(t), np.array(p) / (rho * g * H)
    sw = np.array(switches) > 0                 # (steps, points, 4)
    un, pmax = np.array(un), np.array(pmax)
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if len(t) > 1 else 0.0))
    def or_before(m):                           # the step or the one before
        out = m.copy()
        out[1:] |= m[:-1]
        return out
    kinds = {"to interior": or_before(sw[..., 0]), "either way": or_before(sw[..., 0] | sw[..., 1]),
             "wall wet/dry": or_before(sw[..., 2]), "merge": or_before(sw[..., 3])}
    kinds["any of these"] = kinds["either way"] | kinds["wall wet/dry"] | kinds["merge"]
    print(f"{sc.name}: {len(t)} steps to t = {t[-1]:.4f} s in {wall:.0f} s; p* = p/(rho g H), "
          f"H = {H:g} m; spikes of the per-step series, and those with a switch within "
          f"{a.radius:g} h0 = {a.radius * h0:g} m of the point in their step or the one before "
          f"(in brackets: the share of all steps with one)")
    print(f"{'point':>18s} {'spikes up/down':>15s} " + " ".join(f"{n:>17s}" for n in kinds)
          + f"  {'largest spike, p* (t s, switch?)':>34s}")
    for k, pt in enumerate(points):
        spk = single_sample_spikes(p[:, k])
        n_up = int((spk & (p[:, k] > 0)).sum())
        cols = [f"{int((spk & m[:, k]).sum()):>5d} ({100 * m[:, k].mean():4.1f} %)"
                for m in kinds.values()]
        big = "-"
        if spk.any():
            j = int(np.flatnonzero(spk)[np.argmax(np.abs(p[spk, k]))])
            big = f"{p[j, k]:.3f} ({t[j]:.4f}, {'yes' if kinds['any of these'][j, k] else 'no'})"
        print(f"{str(np.round(pt, 4).tolist()):>18s} {n_up:>7d}/{int(spk.sum()) - n_up:<7d} "
              + " ".join(f"{c:>17s}" for c in cols) + f"  {big:>34s}")
    vs = IMPACT_SPEED * np.sqrt(g * H)
    print(f"\nthe largest spikes up (an impact: the fluid within {a.radius:g} h0 approached the "
          f"wall faster than {IMPACT_SPEED:g} sqrt(gH) = {vs:.3f} m/s in the step before; "
          f"u_n > 0 is away from the wall; k = p dt / (rho |u_n| h0))")
    print(f"{'point':>18s} {'t s':>8s} {'p*':>7s} {'p* before/after':>15s} {'u_n before':>10s} "
          f"{'after':>7s} {'k':>6s} {'switch':>22s} {'largest fluid p*, at':>26s}  class")
    counts = {}
    for k, pt in enumerate(points):
        spk = single_sample_spikes(p[:, k]) & (p[:, k] > 0)
        order = np.flatnonzero(spk)[np.argsort(-p[spk, k])]
        for cls in ("impact", "switch", "unexplained"):
            counts.setdefault((k, cls), 0)
        for rank, j in enumerate(order):
            before_u = un[j - 1, k] if j > 0 else np.nan
            impact = before_u < -vs
            names = [n for n, m in (("to interior", sw[..., 0]), ("to surface", sw[..., 1]),
                                    ("wall", sw[..., 2]), ("merge", sw[..., 3]))
                     if m[j, k] or (j > 0 and m[j - 1, k])]
            cls = "impact" if impact else ("switch" if names else "unexplained")
            counts[(k, cls)] += 1
            if rank < a.top:
                kk = p[j, k] * rho * g * H * dt[j] / (rho * max(abs(before_u), 1e-9) * h0)
                print(f"{str(np.round(pt, 4).tolist()):>18s} {t[j]:8.4f} {p[j, k]:7.3f} "
                      f"{p[j - 1, k]:7.3f}/{p[j + 1, k] if j + 1 < len(t) else np.nan:<7.3f} "
                      f"{before_u:10.3f} {un[j, k]:7.3f} {kk:6.2f} {','.join(names) or '-':>22s} "
                      f"{pmax[j, 0] / (rho * g * H):7.3f} {str(np.round(pmax[j, 1:], 3).tolist()):>18s}"
                      f"  {cls}")
        print(f"{str(np.round(pt, 4).tolist()):>18s} all {int(spk.sum())} spikes up: "
              + ", ".join(f"{counts[(k, c)]} {c}" for c in ("impact", "switch", "unexplained")))
    if a.save:
        np.savez(a.save, t=t, dt=dt, p_star=p, switches=np.array(switches), u_n=un, p_max=pmax,
                 points=points, h0=h0, rho_g_H=rho * g * H)
    return 0


if __name__ == "__main__":
    sys.exit(main())
