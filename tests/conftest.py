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

from taichi_fpm import backend  # noqa: E402

backend.init("cpu", "f64", announce=None)
