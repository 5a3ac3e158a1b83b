"""Pressure-solve iterations against resolution: the paper's 2D dam break (and, with --3d, the
3D barrier case) at dx, dx/2 and dx/4, with the multigrid preconditioner and with the plain
(Jacobi-scaled) solve.

    python benchmarks/bench_ppe.py [--steps 100] [--3d] [--precond multigrid|jacobi]

For each resolution: the first solve (cold: hydrostatics from p = 0 in one solve), then the
mean and largest iteration count and the PPE time over the next --steps steps (warm starts,
the column collapsing).  The issue's bounds: at most 15 iterations a step at the paper's dx,
growing at most 1.5x per halving of dx.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import taichi_fpm as fpm

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def case(scene: str, dx: float, pre: str, steps: int) -> dict:
    sc = fpm.load_scene(os.path.join(ROOT, "scenes", scene + ".yaml"),
                        {"discretisation.dx": dx, "solver.preconditioner": pre})
    sim = fpm.Simulation(sc, log=lambda m: None)
    first = sim.step().ppe
    ppe0 = sim.timings["ppe"]
    its, t0 = [], time.perf_counter()
    for _ in range(steps):
        its.append(sim.step().ppe.iterations)
    wall = time.perf_counter() - t0
    out = dict(n=sim.particles.n, first=first.iterations, mean=sum(its) / max(len(its), 1),
               max=max(its) if its else 0, ppe_ms=1e3 * (sim.timings["ppe"] - ppe0) / max(steps, 1),
               step_ms=1e3 * wall / max(steps, 1), t=sim.t)
    sim.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--3d", dest="three", action="store_true")
    ap.add_argument("--levels", type=int, default=3, help="resolutions: dx, dx/2, ... (default 3)")
    ap.add_argument("--precond", choices=("multigrid", "jacobi"), action="append",
                    help="only this preconditioner (repeatable; default both)")
    a = ap.parse_args()
    fpm.init("cpu", "f64")
    cases = [("dam_break_2d", 0.0027)] + ([("dam_break_3d_obstacle", 0.0053)] if a.three else [])
    for scene, dx0 in cases:
        print(f"\n{scene}: first solve (cold) and {a.steps} steps after it; iterations to "
              f"the first under the tolerance")
        print(f"  {'dx mm':>7} {'rows':>8} | {'precond':>9} {'first':>6} {'mean':>6} {'max':>5} "
              f"{'ppe ms/step':>12} {'ms/step':>8}")
        for k in range(a.levels):
            dx = dx0 / 2 ** k
            for pre in a.precond or ("multigrid", "jacobi"):
                r = case(scene, dx, pre, a.steps)
                print(f"  {1e3 * dx:7.3f} {r['n']:8d} | {pre:>9} {r['first']:6d} {r['mean']:6.1f} "
                      f"{r['max']:5d} {r['ppe_ms']:12.1f} {r['step_ms']:8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
