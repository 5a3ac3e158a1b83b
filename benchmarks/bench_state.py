"""Speed of the solver from a saved state: ms a step, iterations a step and ms per phase, and
with ``--kernels`` Taichi's kernel profiler (time per kernel), over steps from a run's
checkpoint rather than from t = 0 (a disordered cloud, fallbacks, merges: where the long
runs spend their time).

    python benchmarks/bench_state.py RUN/checkpoint.npz [--scene dam_break_2d] [--steps 100]
                                     [--warmup 5] [--kernels] [--set k=v ...]

The scene must be the run's (the checkpoint's particle count is checked).  Steps from the same
checkpoint are the same bit for bit on one machine, so two commits can be compared on the
same steps; run such pairs back to back, the machine's noise being about 10 %.
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--scene", default="dam_break_2d")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--kernels", action="store_true", help="print Taichi's kernel profile")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    import taichi as ti
    if a.kernels:             # the backend is the only caller of ti.init: profile through it
        init = ti.init
        ti.init = lambda *p, **k: init(*p, **dict(k, kernel_profiler=True))
    from taichi_fpm.scene import load_scene
    from taichi_fpm.solver import Simulation, backend, checkpoint
    b = backend.init("cpu", "f64", announce=None)
    path = a.scene if a.scene.endswith((".yaml", ".yml")) else \
        os.path.join(ROOT, "scenes", a.scene + ".yaml")
    sim = Simulation(load_scene(path, a.set), log=lambda *m: None)
    checkpoint.restore(sim, checkpoint.load(a.checkpoint))
    t0 = sim.t
    for _ in range(a.warmup):
        sim.step()
    for k in sim.timings:
        sim.timings[k] = 0.0
    if a.kernels:
        ti.profiler.clear_kernel_profiler_info()
    its, start = 0, time.perf_counter()
    for _ in range(a.steps):
        its += sim.step().ppe.iterations
    wall = time.perf_counter() - start
    print(f"{b.describe()}; {a.steps} steps from t = {t0:.4f} s after {a.warmup} warm-up steps")
    print(f"  {wall / a.steps * 1e3:.2f} ms a step, {its / a.steps:.2f} PPE iterations a step")
    for k, v in sim.timings.items():
        print(f"  {k:12s} {v / a.steps * 1e3:8.2f} ms a step  {100 * v / wall:5.1f} %")
    if a.kernels:
        ti.profiler.print_kernel_profiler_info("count")
    return 0


if __name__ == "__main__":
    sys.exit(main())
