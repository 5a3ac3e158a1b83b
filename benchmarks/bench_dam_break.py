"""Speed of the dam break at the paper's resolution: wall time per step, per simulated
second, particle-steps per second, and the share of each phase.

    python benchmarks/bench_dam_break.py [--scene dam_break_2d] [--steps 200] [--set k=v ...]
                                         [--arch cpu]

``--scene dam_break_3d_obstacle`` (scenes/NAME.yaml, or a path) measures the 3D case.

The first steps (JIT) are excluded.  Output is not part of a run's time (no frames here).
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="dam_break_2d")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    from taichi_fpm.solver import backend
    b = backend.init(a.arch, "f64", announce=None)
    from taichi_fpm.scene import load_scene
    from taichi_fpm.solver import Simulation
    path = a.scene if a.scene.endswith((".yaml", ".yml")) else \
        os.path.join(ROOT, "scenes", a.scene + ".yaml")
    sc = load_scene(path, a.set)
    t_build = time.perf_counter()
    sim = Simulation(sc, log=lambda *m: None)
    sim.step()
    t_build = time.perf_counter() - t_build
    for _ in range(a.warmup - 1):
        sim.step()
    for k in sim.timings:
        sim.timings[k] = 0.0
    t0, sim_t0, iters = time.perf_counter(), sim.t, 0
    for _ in range(a.steps):
        iters += sim.step().ppe.iterations
    wall = time.perf_counter() - t0
    n = sim.f.n[None]
    c = sim.counts()
    print(f"{b.describe()}, {os.cpu_count()} cores; {c['fluid']} fluid / {n} particles")
    print(f"set-up and first step (JIT, cached or not) {t_build:.1f} s")
    print(f"steps {a.warmup}..{a.warmup + a.steps} (t = {sim_t0:.3f}..{sim.t:.3f} s)")
    print(f"  wall time per step         {1e3 * wall / a.steps:8.1f} ms")
    print(f"  wall s per simulated s     {wall / (sim.t - sim_t0):8.1f}")
    print(f"  particle-steps per second  {n * a.steps / wall:8.3g}")
    print(f"  PPE iterations per step    {iters / a.steps:8.1f}")
    total = sum(sim.timings.values())
    for k, v in sim.timings.items():
        print(f"  {k:12s} {1e3 * v / a.steps:8.1f} ms/step  {100 * v / total:5.1f} %")


if __name__ == "__main__":
    sys.exit(main())
