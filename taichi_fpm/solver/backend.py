"""Start Taichi on a chosen backend and precision (the only place that calls ``ti.init``), and
name the device it runs on (:mod:`.device`), so that a software Vulkan device is never taken
for a GPU.

``gpu`` tries CUDA, then Vulkan on a GPU (not a software Vulkan device such as lavapipe), then
falls back to the CPU with one line saying so.  We never pass ``ti.gpu``: on a machine without
a GPU it crashed the process while probing OpenGL (docs/method.md §8).
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from . import device

ARCHES = ("cpu", "cuda", "vulkan", "gpu")
PRECISIONS = ("f32", "f64")


@dataclass(frozen=True)
class Backend:
    requested: str
    arch: str          # what is in force: "x64", "arm64", "cuda", "vulkan"
    precision: str
    # what it runs on (.device): "llvmpipe (LLVM 15.0.6, 256 bits)", a GPU's name, the CPU model
    device: str = "unknown device"
    device_kind: str = "unknown"   # "cpu", "gpu", "software" (Vulkan on the CPU), "unknown"
    device_detail: str = ""        # "a software Vulkan 1.3 device on the CPU, not a GPU", ...

    @property
    def is_gpu(self) -> bool:
        """A GPU backend's code path (CUDA, Vulkan), whatever the device runs on."""
        return self.arch in ("cuda", "vulkan")

    def describe(self) -> str:
        on = f"{self.device}, {self.device_detail}" if self.device_detail else self.device
        return (f"taichi arch {self.arch} on {on} (requested {self.requested}), "
                f"precision {self.precision}")

    def record(self) -> dict:
        """The backend as summary.json's "arch" record."""
        return {"requested": self.requested, "arch": self.arch, "precision": self.precision,
                "device": self.device, "device_kind": self.device_kind,
                "device_detail": self.device_detail, "loops": _loops}


_current: Backend | None = None

# -- serial or parallel loops on the CPU ------------------------------------------------------
# On the CPU backend every parallel loop is a round trip through Taichi's thread pool (a
# condition variable to wake the workers and one to wait for them): about 80 us on this 2-core
# VM whatever the loop does, against 15-20 us for a whole kernel launch with a serial loop.
# Most of the step's loops at 10k particles do less work than that, so below SERIAL_BELOW
# particles the loops run serial: the paper's 2D dam break steps about twice as fast serial as
# parallel. Above it (the 3D barrier case, 156k) the loops run parallel, interleaved (below).
# Each mode is reproducible bit for bit (the kernels sum in a fixed order); the two agree to
# rounding only, since LLVM (with Taichi's fast math) compiles a loop body differently inside
# a serial loop: 5e-13 relative in p after a step.
SERIAL_BELOW = 40_000
LOOPS = ("serial", "parallel")
_loops = "parallel"      # how kernels compiled from now on run their outermost loops

# Taichi's CPU backend gives thread t of T the t-th contiguous 1/T of an outermost range loop
# (its pass make_cpu_multithreaded_range_for; at least 512 iterations a thread). A particle
# loop's work is not uniform along the cell order (fluid, wet and dry walls, dummies), so one
# thread waited for the other. Parallel loops on the CPU are therefore rewritten to run over
# CHUNKS_PER_THREAD * T chunks of the range, dealt out in turn (thread t takes chunks t,
# t + T, t + 2T, ...); each chunk is a serial loop over its share, as Taichi's own split is.
# Every iteration runs the same code as before, so the results are the same bits
# (docs/benchmarks.md, "Interleaved parallel loops").
CHUNKS_PER_THREAD = 512  # Taichi's split hands each thread 512 consecutive outer iterations


def loops() -> str:
    return _loops


def choose_loops(particles: int) -> str:
    """Set how the kernels compiled from now on run their outermost loops, for a simulation of
    ``particles``: serial on the CPU below SERIAL_BELOW particles or with one kernel thread,
    parallel (interleaved chunks) otherwise, and always parallel on a GPU.
    ``TAICHI_FPM_LOOPS=serial|parallel`` overrides it on the CPU.  A kernel keeps the mode it
    was compiled in."""
    global _loops
    mode = "parallel"
    if started() and not current().is_gpu:
        forced = os.environ.get("TAICHI_FPM_LOOPS", "")
        if forced and forced not in LOOPS:
            raise ValueError(f"TAICHI_FPM_LOOPS={forced!r}: expected serial or parallel")
        import taichi as ti
        one_thread = int(ti.lang.impl.current_cfg().cpu_max_num_threads) == 1
        mode = forced or ("serial" if one_thread or particles < SERIAL_BELOW else "parallel")
        _install_loop_hook()
    _loops = mode
    return mode


def _install_loop_hook() -> None:
    """Taichi has no switch for "every loop serial" (``ti.loop_config(serialize=True)`` is per
    loop, and ``cpu_max_num_threads=1`` still goes through the pool), nor for how a parallel
    loop is split on the CPU, so the AST builder of the pinned Taichi (1.7.4) is wrapped (CPU
    only). While the mode is serial, it puts the directive in front of each range loop that is
    not nested in another non-static loop; while it is parallel, it builds each outermost range
    loop (not one marked serial) as interleaved chunks (``_interleaved_range_for``).
    "Outermost" counts the loops of the funcs a loop body calls, which Taichi builds with a
    context of their own."""
    from taichi.lang import misc
    from taichi.lang.ast.ast_transformer import ASTTransformer as T
    if getattr(T, "_fpm_loop_hook", False):
        return
    pending = {"serial": False}      # ti.loop_config(serialize=True) awaits its loop
    depth = [0]                      # non-static loops being built, funcs' included
    set_threads = misc._parallelize

    def parallelize(v):
        pending["serial"] = v == 1
        set_threads(v)

    misc._parallelize = parallelize

    def hook(build, chunkable):
        def hooked(ctx, node):
            outermost, depth[0] = depth[0] == 0, depth[0] + 1
            serial, pending["serial"] = pending["serial"], False
            try:
                if _loops == "serial":
                    if all(s.is_static for s in ctx.loop_scopes[:-1]):
                        misc.loop_config(serialize=True)
                elif chunkable and outermost and not serial and len(node.iter.args) in (1, 2):
                    return _interleaved_range_for(ctx, node)
                return build(ctx, node)
            finally:
                depth[0] -= 1
        return staticmethod(hooked)

    def count(build):
        def counted(*args, **kwargs):
            depth[0] += 1
            try:
                return build(*args, **kwargs)
            finally:
                depth[0] -= 1
        return staticmethod(counted)

    T.build_range_for = hook(T.build_range_for, True)
    T.build_ndrange_for = hook(T.build_ndrange_for, False)
    for name in ("build_struct_for", "build_grouped_ndrange_for", "build_mesh_for",
                 "build_nested_mesh_for", "build_While"):
        setattr(T, name, count(getattr(T, name)))
    T._fpm_loop_hook = True


def _interleaved_range_for(ctx, node):
    """Build ``for i in range(b, e): body`` as

        for c in range(K * T):                  # parallel: thread t gets c in [K t, K t + K)
            q = T * (c % K) + c // K            # thread t's chunks: t, t + T, t + 2T, ...
            for i in range(b + n q // (K T), b + n (q + 1) // (K T)):   # serial
                body

    with n = max(e - b, 0) and K = CHUNKS_PER_THREAD: the chunks cover [b, e) once each,
    whatever Taichi's split, which only decides how evenly the threads share them."""
    from taichi._lib import core as _ti_core
    from taichi.lang import expr, impl
    from taichi.lang import ops as ti_ops
    from taichi.lang.ast.ast_transformer import build_stmt, build_stmts
    from taichi.types import primitive_types as pt

    def i32(v):
        return ti_ops.cast(v if isinstance(v, expr.Expr) else expr.Expr(v), pt.i32)

    K = CHUNKS_PER_THREAD
    T = max(1, int(impl.current_cfg().cpu_max_num_threads))
    with ctx.variable_scope_guard():
        name = node.target.id
        ctx.check_loop_var(name)
        args = node.iter.args
        begin = i32(expr.Expr(build_stmt(ctx, args[0]))) if len(args) == 2 else i32(0)
        end = i32(expr.Expr(build_stmt(ctx, args[-1])))
        b = impl.expr_init(begin)                 # evaluated once, before the loop
        n = impl.expr_init(ti_ops.cast(ti_ops.max(end - b, 0), pt.i64))
        info = _ti_core.DebugInfo(ctx.get_pos_info(node))
        c = expr.Expr(ctx.ast_builder.make_id_expr(""))
        ctx.ast_builder.begin_frontend_range_for(c.ptr, i32(0).ptr, i32(K * T).ptr, info)
        q = impl.expr_init(T * (c % K) + c // K)
        lo = impl.expr_init(b + i32((n * q) // (K * T)))
        hi = impl.expr_init(b + i32((n * (q + 1)) // (K * T)))
        var = expr.Expr(ctx.ast_builder.make_id_expr(""))
        ctx.create_variable(name, var)
        ctx.ast_builder.begin_frontend_range_for(var.ptr, lo.ptr, hi.ptr, info)
        build_stmts(ctx, node.body)
        ctx.ast_builder.end_frontend_range_for()
        ctx.ast_builder.end_frontend_range_for()
    return None


class BackendError(RuntimeError):
    """An explicitly requested backend (cuda, vulkan) cannot start on this machine."""


def current() -> Backend:
    if _current is None:
        raise RuntimeError("Taichi is not started: call taichi_fpm.init() first")
    return _current


def started() -> bool:
    return _current is not None


def _try_init(ti, arch, fp, cache_dir, fallback: bool):
    kwargs = dict(arch=arch, default_fp=fp, default_ip=ti.i32, offline_cache=True,
                  log_level=ti.WARN, random_seed=0)
    if cache_dir:
        kwargs["offline_cache_file_path"] = cache_dir
    threads = os.environ.get("TAICHI_FPM_THREADS", "")
    if threads.isdigit() and int(threads) > 0:   # parallel runs share the cores (sweep)
        kwargs["cpu_max_num_threads"] = int(threads)
    ti.init(enable_fallback=fallback, **kwargs)
    return str(ti.lang.impl.current_cfg().arch).split(".")[-1]


def _device(ti, arch: str) -> device.Device:
    """What ``arch`` runs on; never raises (a driver query that fails names no device)."""
    try:
        if arch in ("vulkan", "cuda"):
            return device.query(arch)
        return device.cpu_device(int(ti.lang.impl.current_cfg().cpu_max_num_threads))
    except Exception as e:  # noqa: BLE001 - the name is for the record, the run goes on
        return device.Device("unknown device", "unknown", f"device query failed: {e}")


def init(arch: str = "cpu", precision: str = "f64", cache_dir: str | None = None,
         announce=print) -> Backend:
    """Start Taichi. Returns the backend in force and prints it (``announce=None`` is quiet).

    Taichi can be started once per process; a second call with the same settings is a no-op,
    a different one raises.
    """
    global _current
    if arch not in ARCHES:
        raise ValueError(f"unknown arch {arch!r}: expected one of {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}: expected f32 or f64")
    if _current is not None:
        if (_current.requested, _current.precision) != (arch, precision):
            raise RuntimeError(f"Taichi already started as {_current.describe()}")
        return _current
    if "TI_ARCH" in os.environ:
        # Taichi lets TI_ARCH override the argument silently; say so instead.
        print(f"note: TI_ARCH={os.environ['TI_ARCH']} overrides --arch {arch}", file=sys.stderr)
    import taichi as ti

    fp = ti.f64 if precision == "f64" else ti.f32
    cache_dir = cache_dir or os.environ.get("TAICHI_FPM_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "taichi-fpm")
    dev = None
    if arch == "cpu":
        got = _try_init(ti, ti.cpu, fp, cache_dir, True)
    elif arch in ("cuda", "vulkan"):
        try:
            got = _try_init(ti, getattr(ti, arch), fp, cache_dir, False)
        except Exception as e:  # noqa: BLE001 - Taichi raises RuntimeError or its own types
            ti.reset()
            raise BackendError(
                f"--arch {arch}: Taichi cannot start its {arch} backend on this machine ({e}); "
                "--arch gpu tries CUDA, then Vulkan on a GPU, then runs on the CPU; --arch cpu "
                "runs there") from e
    else:  # gpu: CUDA, then Vulkan on a GPU, else CPU
        got, why = None, "no usable GPU backend (CUDA, Vulkan)"
        for cand in (ti.cuda, ti.vulkan):
            try:
                got = _try_init(ti, cand, fp, cache_dir, False)
            except Exception:  # noqa: BLE001 - any failure means "not here"
                ti.reset()
                continue
            dev = _device(ti, got)
            if dev.kind != "software":
                break
            # a software Vulkan device (lavapipe) runs the CPU's work 10-40x slower than the
            # CPU backend: "gpu" means a GPU; --arch vulkan still takes it
            why = f"the Vulkan device is {dev.describe()} (--arch vulkan uses it)"
            got, dev = None, None
            ti.reset()
        if got is None:
            print(f"{why}: running on the CPU", file=sys.stderr)
            got = _try_init(ti, ti.cpu, fp, cache_dir, True)
    if precision == "f64" and got == "vulkan":
        print("warning: f64 on Vulkan needs a device extension; use --precision f32 if it fails",
              file=sys.stderr)
    if dev is None:
        dev = _device(ti, got)
    _current = Backend(requested=arch, arch=got, precision=precision, device=dev.name,
                       device_kind=dev.kind, device_detail=dev.detail)
    if announce:
        announce(_current.describe())
    return _current
