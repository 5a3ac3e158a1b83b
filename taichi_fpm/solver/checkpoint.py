"""Checkpoints: the full state of a run in one ``.npz``, enough to continue it bitwise.

A checkpoint holds the particle struct in its current order (positions, velocities, pressures
- the warm start of the next solve -, normals, kinds, ids, anchors, bodies), the clock (t, step, the
next dt), the counters, and the runner's own position in its outputs (JSON).  Everything else
(neighbour lists, stencils, surface flags) is rebuilt by the next step.  Writes go to a
temporary file that is renamed over the old checkpoint, so a failed write (a full disk) never
destroys the checkpoint already there.
"""
from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

FORMAT = 1
NAME = "checkpoint.npz"
STATE_KEYS = ("x", "v", "p", "normal", "kind", "id", "anchor", "body")


class CheckpointError(RuntimeError):
    pass


def save(path, sim, runner: dict, parameters: dict) -> None:
    from .fields import read_state     # Taichi only when a checkpoint is written
    st = read_state(sim.f)
    meta = {"format": FORMAT, "t": sim.t, "step": sim.step_count, "dt": sim.dt,
            "escaped": sim.escaped, "too_fast": sim.too_fast, "merged": sim.merged,
            "filled": sim.filled,
            "retries": sim.retries, "timings": dict(sim.timings),
            "dimension": sim.dim, "runner": runner, "parameters": parameters}
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **{k: st[k] for k in STATE_KEYS})
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load(path) -> dict:
    """The checkpoint as {"meta": dict, "x": ..., ...}; a clear error for a missing or
    foreign file."""
    path = Path(path)
    if path.is_dir():
        path = path / NAME
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint there (a run writes {NAME} every "
                              f"output.checkpoint_interval, at the end and on Ctrl-C)")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            data = {k: z[k] for k in STATE_KEYS}   # reads every member: a CRC error shows now
    except (zipfile.BadZipFile, zlib.error, EOFError) as e:
        raise CheckpointError(f"{path}: the checkpoint is damaged ({e}); it cannot be resumed "
                              f"from, and nothing was changed") from None
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: not a readable taichi-fpm checkpoint ({e})") from None
    if not isinstance(meta, dict) or len({len(data[k]) for k in STATE_KEYS}) != 1:
        raise CheckpointError(f"{path}: the checkpoint is damaged (its arrays disagree in "
                              f"length); it cannot be resumed from, and nothing was changed")
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {meta.get('format')} (this version "
                              f"reads {FORMAT})")
    data["meta"] = meta
    return data


def restore(sim, ck: dict) -> None:
    """Put a checkpoint's state into a Simulation built from the same scene."""
    from .fields import load_state
    meta = ck["meta"]
    n = len(ck["x"])
    if n != sim.particles.n or meta["dimension"] != sim.dim:
        raise CheckpointError(f"the checkpoint has {n} particles in {meta['dimension']}D, the "
                              f"scene {sim.particles.n} in {sim.dim}D")
    load_state(sim.f, ck["x"], ck["kind"], normal=ck["normal"], v=ck["v"], p=ck["p"],
               ids=ck["id"], anchor=ck["anchor"], body=ck["body"])
    sim.t, sim.step_count, sim.dt = float(meta["t"]), int(meta["step"]), float(meta["dt"])
    sim.escaped, sim.retries = int(meta["escaped"]), int(meta["retries"])
    sim.too_fast = int(meta.get("too_fast", 0))
    sim.merged = int(meta.get("merged", 0))
    sim.filled = int(meta.get("filled", 0))
    sim.kernels.walls.set_bodies(sim.bodies, sim.t, sim.t)
    sim.timings.update(meta["timings"])
