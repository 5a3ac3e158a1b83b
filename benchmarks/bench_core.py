"""Benchmarks of the numerical core: MLS convergence, the manufactured Poisson solve, compile time.

Run:  python benchmarks/bench_core.py [--precision f64] [--quick]
      (about 3-4 minutes on 2 CPU cores; --quick uses smaller sizes for a smoke run)

Prints three tables (results are written up in docs/benchmarks.md):

1. MLS convergence.  u = sin(pi x) cos(pi y) (3D: times cos(pi z)) on the unit box, fluid lattice
   jittered by a uniform +-20 % dx, closed container (wall particles with normals, dummies
   behind).  Quadratic stencils (Stencils.build), applied with Stencils.gradient / .laplacian.
   RMS error of the gradient (vector norm) and of the Laplacian over the fluid + wall particles
   whose stencil is quadratic ("all"), and over those at least h0 from the box ("interior"),
   with the observed order log(e1/e2)/log(dx1/dx2) between successive resolutions.
2. The manufactured 2D Poisson problem of the pressure solve: p = sin(pi x) cos(pi y) + x y,
   interior Laplacian rows, Dirichlet on the top fluid row (open top), Neumann rows on the
   walls, Jacobi-scaled (PressureRows.assemble), BiCGSTAB to 1e-6 relative residual from x = 0.
   Fluid lattice jittered by +-15 % dx (as in the original sketch).
3. First-call (compile) time of the stencil kernels, in fresh subprocesses with
   TAICHI_FPM_CACHE pointing to a new empty directory (cold) and then to the same directory
   again (warm, Taichi's offline cache).

One Fields instance per dimension, sized for the largest case, is reused throughout (a new
instance recompiles every kernel).  Timings exclude compilation: every kernel runs once on a
small cloud before anything is timed.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from taichi_fpm.constants import FLUID, ROW_DIRICHLET

PI = math.pi


# ----------------------------------------------------------------------------- helpers
def scene_dict(dim, dx, weight, mode, support_ratio, open_top):
    lo, hi = [0.0] * dim, [1.0] * dim
    return dict(name="bench", dimension=dim,
                container=dict(lower=lo, upper=hi, open_top=open_top),
                fluid_blocks=[dict(lower=lo, upper=hi)],
                discretisation=dict(dx=dx, support_ratio=support_ratio, weight=weight,
                                    derivatives=mode))


def make_cloud(dim, dx, weight, mode, support_ratio, open_top, jitter, seed=0):
    """Scene cloud with the fluid particles jittered by a uniform +-jitter*dx."""
    from taichi_fpm.setup import build_particles
    from taichi_fpm.scene import parse_scene
    sc = parse_scene(scene_dict(dim, dx, weight, mode, support_ratio, open_top))
    P = build_particles(sc)
    rng = np.random.default_rng(seed)
    x = P.x.copy()
    fl = P.kind == FLUID
    x[fl] += rng.uniform(-jitter, jitter, (int(fl.sum()), dim)) * dx
    return sc, x, P.kind, P.normal


def order(e1, e2, d1, d2):
    if not (e1 > 0 and e2 > 0):
        return float("nan")
    return math.log(e1 / e2) / math.log(d1 / d2)


def fmt_order(o):
    return "    -" if o is None or not math.isfinite(o) else f"{o:5.2f}"


class Core:
    """One set of fields and solver objects for one dimension."""

    def __init__(self, dim, capacity, max_neighbours, max_cells):
        import taichi as ti
        from taichi_fpm.solver.pool import KernelSet
        self.ti = ti
        self.dim = dim
        k = KernelSet.create(dim, capacity, max_neighbours, max_cells)
        self.F, self.cl, self.st, self.rows, self.bi = k.f, k.cells, k.stencils, k.rows, k.bicgstab
        self.u = ti.field(float, shape=capacity)
        self.g = ti.Vector.field(dim, float, shape=capacity)
        self.lap = ti.field(float, shape=capacity)

    def load(self, sc, x, kind, normal):
        from taichi_fpm.constants import MODES, WEIGHTS
        from taichi_fpm.solver.fields import load_state
        from taichi_fpm.solver.weights import n_basis
        F = self.F
        load_state(F, x, kind, normal)
        F.active.fill(1)
        h0 = sc.h0
        d = sc.discretisation
        F.set_parameters(dict(h0=h0, weight=WEIGHTS[d.weight], mode=MODES[d.derivatives],
                              pivot=1e-6, min_quadratic=n_basis(self.dim), wall_linear=0))
        self.cl.set_grid(x.min(0) - h0, x.max(0) + h0, h0)
        return h0

    def pad(self, a):
        return np.concatenate([a, np.zeros((self.F.capacity - len(a),) + a.shape[1:], a.dtype)])


def timed(fn, repeats, sync):
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        sync()
        ts.append(time.perf_counter() - t0)
    return out, 1e3 * float(np.median(ts))


# ----------------------------------------------------------------------------- 1. convergence
def exact(xs, dim):
    s, c = np.sin(PI * xs[:, 0]), np.cos(PI * xs[:, 0])
    sy, cy = np.sin(PI * xs[:, 1]), np.cos(PI * xs[:, 1])
    if dim == 2:
        u = s * cy
        g = np.stack([PI * c * cy, -PI * s * sy], 1)
        return u, g, -2 * PI ** 2 * u
    cz, sz = np.cos(PI * xs[:, 2]), np.sin(PI * xs[:, 2])
    u = s * cy * cz
    g = np.stack([PI * c * cy * cz, -PI * s * sy * cz, -PI * s * cy * sz], 1)
    return u, g, -3 * PI ** 2 * u


def convergence_case(core, dx, weight, mode, support_ratio):
    from taichi_fpm.constants import STENCIL_QUADRATIC
    from taichi_fpm.solver.fields import read_state
    dim = core.dim
    sc, x, kind, normal = make_cloud(dim, dx, weight, mode, support_ratio, open_top=False,
                                     jitter=0.2)
    h0 = core.load(sc, x, kind, normal)
    core.cl.update(h0)
    core.st.build()
    counts = core.st.status_counts()
    S = read_state(core.F)
    xs, k = S["x"], S["kind"]
    n = len(xs)
    u, g_ex, l_ex = exact(xs, dim)
    core.u.from_numpy(core.pad(u))
    core.st.gradient(core.u, core.g)
    core.st.laplacian(core.u, core.lap)
    g = core.g.to_numpy()[:n]
    lap = core.lap.to_numpy()[:n]
    quad = core.F.stencil.to_numpy()[:n] == STENCIL_QUADRATIC
    sel = quad & (k != 2)
    inner = sel & (np.minimum(xs, 1.0 - xs).min(1) >= h0)
    eg = np.sqrt(((g - g_ex) ** 2).sum(1))
    el = np.abs(lap - l_ex)
    rms = lambda e, m: float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else float("nan")
    return dict(dx=dx, n=int((k != 2).sum()), quad=int(sel.sum()), inner=int(inner.sum()),
                linear=counts["linear"], none=counts["none"],
                g_all=rms(eg, sel), l_all=rms(el, sel), g_in=rms(eg, inner), l_in=rms(el, inner))


def print_convergence(dim, weight, mode, rows, support_ratio):
    print(f"\n{dim}D  mode={mode}  weight={weight}  (support h0 = {support_ratio} dx, "
          f"jitter +-20% dx; RMS errors; order = observed order vs previous row)")
    print("   1/dx   points  quad  inner |  grad all  ord  |   lap all  ord  |"
          "  grad int  ord  |   lap int  ord")
    prev = None
    for r in rows:
        o = {key: (order(prev[key], r[key], prev["dx"], r["dx"]) if prev else None)
             for key in ("g_all", "l_all", "g_in", "l_in")}
        print(f"  {1 / r['dx']:5.0f} {r['n']:8d} {r['quad']:5d} {r['inner']:6d} |"
              f" {r['g_all']:9.3e} {fmt_order(o['g_all'])} | {r['l_all']:9.3e} {fmt_order(o['l_all'])} |"
              f" {r['g_in']:9.3e} {fmt_order(o['g_in'])} | {r['l_in']:9.3e} {fmt_order(o['l_in'])}"
              + (f"   [{r['linear']} linear, {r['none']} none]" if r["linear"] or r["none"] else ""))
        prev = r


# ----------------------------------------------------------------------------- 2. Poisson
def pex(x):
    return np.sin(PI * x[:, 0]) * np.cos(PI * x[:, 1]) + x[:, 0] * x[:, 1]


def pgrad(x):
    return np.stack([PI * np.cos(PI * x[:, 0]) * np.cos(PI * x[:, 1]) + x[:, 1],
                     -PI * np.sin(PI * x[:, 0]) * np.sin(PI * x[:, 1]) + x[:, 0]], 1)


def plap(x):
    return -2 * PI ** 2 * np.sin(PI * x[:, 0]) * np.cos(PI * x[:, 1])


def poisson_case(core, dx, weight, mode, tol=1e-6, max_iterations=20000, repeats=3):
    from taichi_fpm.constants import ROW_DIRICHLET, ROW_INTERIOR, ROW_NEUMANN
    from taichi_fpm.solver.fields import read_state
    ti, F = core.ti, core.F
    sc, x, kind, normal = make_cloud(2, dx, weight, mode, 3.0, open_top=True, jitter=0.15)
    h0 = core.load(sc, x, kind, normal)
    core.cl.update(h0)                       # first call: from the scene's order
    _, t_nb = timed(lambda: core.cl.update(h0), repeats, ti.sync)   # cell-ordered cloud
    _, t_st = timed(core.st.build, repeats, ti.sync)
    counts = core.st.status_counts()
    S = read_state(F)
    xs, k = S["x"], S["kind"]
    n = len(xs)
    row = np.zeros(n, np.int32)
    rhs = np.zeros(n)
    top = (k == 0) & (xs[:, 1] > 1 - dx)
    interior = (k == 0) & ~top
    row[interior] = ROW_INTERIOR
    rhs[interior] = plap(xs[interior])
    row[top] = ROW_DIRICHLET
    rhs[top] = pex(xs[top])
    wl = k == 1
    row[wl] = ROW_NEUMANN
    rhs[wl] = (pgrad(xs[wl]) * S["normal"][wl]).sum(1)
    F.row.from_numpy(core.pad(row))
    F.rhs.from_numpy(core.pad(rhs))
    core.rows.assemble()
    F.sol.fill(0)
    ti.sync()
    t0 = time.perf_counter()
    res = core.bi.solve(tol, max_iterations)
    ti.sync()
    t_solve = time.perf_counter() - t0
    p = F.sol.to_numpy()[:n]
    m = k != 2
    err = float(np.sqrt(np.mean((p[m] - pex(xs[m])) ** 2)) / np.sqrt(np.mean(pex(xs[m]) ** 2)))
    return dict(dx=dx, n=n, eqs=int(m.sum()), quad=counts["quadratic"], it=res.iterations,
                conv=res.converged, resid=res.residual, restarts=res.restarts,
                ms_it=1e3 * t_solve / max(res.iterations, 1), solve_s=t_solve,
                st_ms=t_st, nb_ms=t_nb, err=err, weak=int(core.rows.weak_diagonal[None]))


def warm_up(core):
    """Run every kernel once on a small cloud (both modes), so nothing timed compiles."""
    for mode in ("diffuse", "full"):
        sc, x, kind, normal = make_cloud(core.dim, 0.2 if core.dim == 3 else 0.1, "gaussian",
                                         mode, 2.4 if core.dim == 3 else 3.0, True, 0.15)
        h0 = core.load(sc, x, kind, normal)
        core.cl.update(h0)
        core.st.build()
    core.st.gradient(core.u, core.g)
    core.st.laplacian(core.u, core.lap)
    n = core.F.n[None]
    core.F.row.from_numpy(core.pad(np.full(n, ROW_DIRICHLET, np.int32)))   # a trivial solve
    core.F.rhs.from_numpy(core.pad(np.ones(n)))
    core.rows.assemble()
    core.F.sol.fill(0)
    core.bi.solve(1e-6, 8)                    # warm-up solve (compiles the BiCGSTAB kernels)
    core.ti.sync()


# ----------------------------------------------------------------------------- 3. compile time
def compile_probe(dim, precision):
    """Run in a subprocess: seconds for the first and second Stencils.build (full mode)."""
    t_start = time.perf_counter()
    from taichi_fpm.solver import backend
    backend.init("cpu", precision, announce=None)
    t_init = time.perf_counter() - t_start
    import taichi as ti
    sr = 2.4 if dim == 3 else 3.0
    core = Core(dim, 4000 if dim == 2 else 6000, 64 if dim == 2 else 128, 20000)
    sc, x, kind, normal = make_cloud(dim, 0.1 if dim == 2 else 0.2, "gaussian", "full", sr,
                                     True, 0.15)
    h0 = core.load(sc, x, kind, normal)
    t0 = time.perf_counter()
    core.cl.update(h0)
    ti.sync()
    t_nb = time.perf_counter() - t0
    _, t1 = timed(core.st.build, 1, ti.sync)
    _, t2 = timed(core.st.build, 1, ti.sync)
    print(json.dumps(dict(init=t_init, nb_first=t_nb, build_first=t1 / 1e3, build_second=t2 / 1e3,
                          total=time.perf_counter() - t_start)))


def run_probe(dim, precision, cache_dir):
    env = dict(os.environ, TAICHI_FPM_CACHE=cache_dir)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--compile-probe", str(dim),
                          "--precision", precision], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"compile probe failed:\n{out.stdout}\n{out.stderr}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["wall"] = wall
    return r


# ----------------------------------------------------------------------------- main
def machine():
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--precision", default="f64", choices=("f32", "f64"))
    ap.add_argument("--quick", action="store_true", help="small sizes only (smoke run)")
    ap.add_argument("--skip", default="", help="comma list of sections to skip: mls,poisson,compile")
    ap.add_argument("--compile-probe", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.compile_probe:
        compile_probe(args.compile_probe, args.precision)
        return
    skip = set(filter(None, args.skip.split(",")))
    t_all = time.perf_counter()

    import taichi as ti
    from taichi_fpm.solver import backend
    be = backend.init("cpu", args.precision, announce=None)
    print("taichi-fpm core benchmarks")
    print(f"date      {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}")
    print(f"machine   {platform.node()}: {machine()}, nproc {os.cpu_count()} "
          f"(usable {len(os.sched_getaffinity(0))}), {platform.system()} {platform.release()}")
    print(f"software  python {platform.python_version()}, taichi {ti.__version__}, "
          f"numpy {np.__version__}")
    print(f"backend   {be.describe()}")

    # sizes
    conv2 = [1 / 20, 1 / 40, 1 / 80, 1 / 160] if not args.quick else [1 / 20, 1 / 40]
    conv3 = [1 / 8, 1 / 12, 1 / 16, 1 / 20] if not args.quick else [1 / 8, 1 / 12]
    pois = [1 / 76, 1 / 199, 1 / 446] if not args.quick else [1 / 76]
    sr3 = 2.4

    # ---- 2D fields, sized for the largest 2D case (Poisson at 1/446: ~205k particles)
    cap2 = 210_000 if not args.quick else 40_000
    core2 = Core(2, cap2, 64, 60_000)
    t0 = time.perf_counter()
    warm_up(core2)
    print(f"(2D fields: capacity {cap2}, 64 neighbours; warm-up/compile {time.perf_counter() - t0:.1f} s)")

    if "mls" not in skip:
        print("\n=== 1. MLS convergence, u = sin(pi x) cos(pi y) [cos(pi z)], quadratic stencils")
        print("    points = fluid + wall particles, quad = those with a quadratic stencil "
              "(errors over these), inner = those >= h0 from the box")
        for mode in ("diffuse", "full"):
            for weight in ("gaussian", "spline4", "bump"):
                rows = [convergence_case(core2, dx, weight, mode, 3.0) for dx in conv2]
                print_convergence(2, weight, mode, rows, 3.0)

    if "poisson" not in skip:
        print("\n=== 2. Manufactured 2D Poisson problem, p = sin(pi x) cos(pi y) + x y, "
              "BiCGSTAB to 1e-6 relative residual from x = 0")
        print("    n = system size (incl. dummy identity rows), eqs = fluid + wall rows; "
              "neighbour update and stencil build: median of 3 calls;")
        print("    ms/it = solve() wall time / iterations (kernels compiled beforehand); "
              "error = relative L2 error of p over fluid + wall particles")
        for mode, weight in (("diffuse", "gaussian"), ("full", "spline4")):
            print(f"\n  mode={mode} weight={weight}")
            print("   1/dx        n      eqs |  iters  ms/it   solve s | nbr ms  stencil ms |"
                  "  rel. residual   rel L2 error")
            for dx in pois:
                r = poisson_case(core2, dx, weight, mode)
                flag = "" if r["conv"] else "  NOT CONVERGED"
                extra = (f"  [{r['restarts']} restarts]" if r["restarts"] else "") + \
                        (f"  [{r['weak']} weak diagonals]" if r["weak"] else "")
                print(f"  {1 / dx:5.0f} {r['n']:8d} {r['eqs']:8d} | {r['it']:6d} {r['ms_it']:6.2f}"
                      f" {r['solve_s']:9.2f} | {r['nb_ms']:6.1f} {r['st_ms']:11.1f} |"
                      f"  {r['resid']:13.3e}   {r['err']:12.3e}{flag}{extra}", flush=True)

    if "mls" not in skip:
        cap3 = 24_000 if not args.quick else 8_000
        core3 = Core(3, cap3, 128, 60_000)
        t0 = time.perf_counter()
        warm_up(core3)
        print(f"\n(3D fields: capacity {cap3}, 128 neighbours; warm-up/compile "
              f"{time.perf_counter() - t0:.1f} s)")
        for mode, weight in (("diffuse", "gaussian"), ("full", "spline4")):
            rows = [convergence_case(core3, dx, weight, mode, sr3) for dx in conv3]
            print_convergence(3, weight, mode, rows, sr3)

    if "compile" not in skip:
        print("\n=== 3. Stencil kernel compile time (first Stencils.build in full mode: "
              "_factor, _full_correction, _coefficients), fresh subprocesses")
        print("    cold = TAICHI_FPM_CACHE set to a new empty directory; warm = the same "
              "directory again (Taichi offline cache)")
        print("    first/second = first and second build call (s); compile ~ first - second; "
              "nbr first = first CellList.update; process = subprocess wall time")
        print("   dim  cache | first build  second build  compile | nbr first | process")
        for dim in (2, 3):
            with tempfile.TemporaryDirectory(prefix="fpm-cache-") as d:
                for label in ("cold", "warm"):
                    r = run_probe(dim, args.precision, d)
                    print(f"   {dim}D   {label}  | {r['build_first']:10.2f}s {r['build_second']:12.4f}s"
                          f" {r['build_first'] - r['build_second']:7.2f}s | {r['nb_first']:8.2f}s |"
                          f" {r['wall']:6.1f}s", flush=True)

    print(f"\ntotal benchmark wall time {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
