"""Taichi starts once per test process (CPU, f64) with a project-local offline cache.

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

from taichi_fpm.solver import backend  # noqa: E402

backend.init("cpu", "f64", announce=None)


# pytest-xdist (--dist loadscope) hands out whole modules in collection order, so a heavy
# module collected last runs alone at the end while the other worker idles. Start the
# heaviest ones first (longest-first scheduling). Measured from a cold cache with
# `pytest --durations=0`, 2026-12-15: failures 194 s, outputs 154, solver_3d 107, cli 92,
# moving_walls 90, solver 86; every other module is under 35 s.
HEAVY_FIRST = ("test_failures", "test_outputs", "test_solver_3d", "test_cli",
               "test_moving_walls", "test_solver")


def pytest_collection_modifyitems(items):
    def rank(item):
        name = item.path.stem
        return HEAVY_FIRST.index(name) if name in HEAVY_FIRST else len(HEAVY_FIRST)
    items.sort(key=rank)     # stable: the order within a module is kept
