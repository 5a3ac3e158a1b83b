"""How healthy a 2D point cloud is: the smallest gap between fluid points and the largest hole
inside the water, from saved states (a run's final_state.npz or checkpoint.npz).

    python benchmarks/cloud_health.py RUN/final_state.npz [more.npz ...] [--dx 0.0027]

A hole is an empty disc: probes on a dx/4 grid over the fluid's bounding box, each probe's
emptiness the distance to its nearest fluid point.  A probe counts as inside the water when
fluid points lie in each of 8 angular sectors around it within 3 dx (the support), so the
free surface and spray do not count.  A perfect square lattice gives 0.71 dx (the centre of a
cell).  Prints, per state: time, fluid points, smallest fluid-fluid gap, the largest inside
emptiness and where, and how many probes are emptier than 1, 1.25, 1.5 and 2 dx.

Needs scipy (its k-d tree); the solver does not.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

FLUID = 0
SECTORS = 8


def health(x: np.ndarray, dx: float) -> dict:
    from scipy.spatial import cKDTree
    tree = cKDTree(x)
    gap = tree.query(x, k=2)[0][:, 1].min() / dx if len(x) > 1 else float("nan")
    lo, hi = x.min(0), x.max(0)
    axes = [np.arange(lo[a], hi[a], dx / 4) for a in range(x.shape[1])]
    probes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, x.shape[1])
    dist, _ = tree.query(probes)
    keep = dist > 0.75 * dx          # emptier than the lattice: the only candidates for a hole
    probes, dist = probes[keep], dist[keep]
    inside = np.zeros(len(probes), bool)
    for n, idx in enumerate(tree.query_ball_point(probes, 3.0 * dx)):
        v = x[idx] - probes[n]
        sector = np.floor((np.arctan2(v[:, 1], v[:, 0]) + np.pi) / (2 * np.pi / SECTORS))
        inside[n] = len(np.unique(sector.astype(int) % SECTORS)) == SECTORS
    e = dist[inside] / dx
    worst = probes[inside][np.argmax(e)] if len(e) else None
    return {"gap_dx": gap, "hole_dx": float(e.max()) if len(e) else 0.71, "at": worst,
            "beyond": {t: int((e > t).sum()) for t in (1.0, 1.25, 1.5, 2.0)}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("states", nargs="+")
    ap.add_argument("--dx", type=float, default=0.0027, help="the run's dx in m (default 2.7 mm)")
    a = ap.parse_args()
    try:
        import scipy  # noqa: F401
    except ImportError:
        print("cloud_health.py needs scipy: pip install scipy", file=sys.stderr)
        return 2
    print(f"{'state':40s} {'t':>7s} {'fluid':>6s} {'gap':>6s} {'hole':>6s}  probes beyond "
          "1 / 1.25 / 1.5 / 2 dx   largest hole at")
    for path in a.states:
        d = np.load(path)
        x = d["x"][d["kind"] == FLUID]
        if x.shape[1] != 2:
            print(f"{path}: 3D states are not measured", file=sys.stderr)
            continue
        h = health(x, a.dx)
        if "t" in d.files:                        # final_state.npz
            t = float(d["t"])
        else:                                     # checkpoint.npz: the time is in its meta
            t = float(json.loads(str(d["meta"])).get("t", float("nan")))
        b = h["beyond"]
        at = "-" if h["at"] is None else f"({h['at'][0]:.3f}, {h['at'][1]:.3f}) m"
        print(f"{path[-40:]:40s} {t:7.3f} {len(x):6d} {h['gap_dx']:6.3f} {h['hole_dx']:6.2f}  "
              f"{b[1.0]:5d} {b[1.25]:5d} {b[1.5]:5d} {b[2.0]:5d}            {at}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
