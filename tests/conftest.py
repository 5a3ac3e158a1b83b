"""Taichi starts once per test process (CPU, f64) with a project-local offline cache, and every
simulation of a process shares the compiled kernels (``solver.pool``).

The suite runs in parallel (pytest-xdist, `-n auto` in pyproject.toml): compiling kernels is
single-threaded and takes most of its time. Each worker keeps its own cache folder, so no two
processes write one Taichi cache at once.
"""
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
_cache = os.environ.get("TAICHI_FPM_CACHE", str(ROOT / ".ti_cache"))
os.environ["TAICHI_FPM_CACHE"] = os.path.join(_cache, _worker or "main")
if _worker:  # one kernel thread per worker: the workers already fill the cores
    os.environ.setdefault("TAICHI_FPM_THREADS", "1")

from taichi_fpm.solver import backend, pool  # noqa: E402

backend.init("cpu", "f64", announce=None)
# Kernel sets big enough for every simulation a test builds (the largest: the paper-resolution
# 2D dam break of test_cli, 8,452 particles and 22,192 cells; the coarse 3D barrier case,
# 18,757 particles), so that a worker compiles each kernel once per dimension.
pool.reserve(2, 20_000, 40_000)
pool.reserve(3, 20_000, 20_000)


# pytest-xdist (--dist loadscope) hands out whole modules in collection order, so a heavy
# module collected last runs alone at the end while the other worker idles. Start the
# heaviest ones first (longest-first scheduling). Measured from a cold cache with
# `pytest --durations=0`, 2026-12-16 (kernel sets shared): sweep_cluster 75 s (in subprocesses:
# each of its 11 runs spends ~4 s building its kernels), solver_3d 70 s, api 34, failures 21,
# mls 19, moving_walls 18, cli 16; then dam_break 20 s (the coarse case to 0.6 s) and outputs
# 20 s (measured at ee61db5); every other module is under 10 s.
# test_vulkan first of all: its child process (the Vulkan cases, ~1-2 minutes on a software
# device) then runs beside the rest of the suite.
HEAVY_FIRST = ("test_vulkan", "test_sweep_cluster", "test_solver_3d", "test_api", "test_failures",
               "test_mls", "test_moving_walls", "test_cli", "test_dam_break", "test_outputs")


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.stem
        return HEAVY_FIRST.index(name) if name in HEAVY_FIRST else len(HEAVY_FIRST)
    items.sort(key=rank)     # stable: the order within a module is kept
