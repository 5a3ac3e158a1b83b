"""Start Taichi on a chosen backend and precision (the only place that calls ``ti.init``).

``gpu`` tries CUDA, then Vulkan, then falls back to the CPU with one line saying so.  We never
pass ``ti.gpu``: on a machine without a GPU it crashed the process while probing OpenGL
(docs/method.md §8).
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

ARCHES = ("cpu", "cuda", "vulkan", "gpu")
PRECISIONS = ("f32", "f64")


@dataclass(frozen=True)
class Backend:
    requested: str
    arch: str          # what is in force: "x64", "arm64", "cuda", "vulkan"
    precision: str

    @property
    def is_gpu(self) -> bool:
        return self.arch in ("cuda", "vulkan")

    def describe(self) -> str:
        return f"taichi arch {self.arch} (requested {self.requested}), precision {self.precision}"


_current: Backend | None = None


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
    if arch == "cpu":
        got = _try_init(ti, ti.cpu, fp, cache_dir, True)
    elif arch in ("cuda", "vulkan"):
        try:
            got = _try_init(ti, getattr(ti, arch), fp, cache_dir, False)
        except Exception as e:  # noqa: BLE001 - Taichi raises RuntimeError or its own types
            ti.reset()
            raise BackendError(
                f"--arch {arch}: Taichi cannot start its {arch} backend on this machine ({e}); "
                "--arch gpu tries CUDA, then Vulkan, then runs on the CPU; --arch cpu runs "
                "there") from e
    else:  # gpu: CUDA, then Vulkan, else CPU
        got = None
        for cand in (ti.cuda, ti.vulkan):
            try:
                got = _try_init(ti, cand, fp, cache_dir, False)
                break
            except Exception:  # noqa: BLE001 - any failure means "not here"
                ti.reset()
        if got is None:
            print("no usable GPU backend (CUDA, Vulkan): running on the CPU", file=sys.stderr)
            got = _try_init(ti, ti.cpu, fp, cache_dir, True)
    if precision == "f64" and got == "vulkan":
        print("warning: f64 on Vulkan needs a device extension; use --precision f32 if it fails",
              file=sys.stderr)
    _current = Backend(requested=arch, arch=got, precision=precision)
    if announce:
        announce(_current.describe())
    return _current
