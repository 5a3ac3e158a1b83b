"""Taichi starts once per test session (CPU, f64) with a project-local offline cache."""
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("TAICHI_FPM_CACHE", str(ROOT / ".ti_cache"))

from taichi_fpm import backend  # noqa: E402

backend.init("cpu", "f64", announce=None)
