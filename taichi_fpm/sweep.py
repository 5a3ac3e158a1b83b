"""Parameter sweeps: one scene run for each value of a key, in parallel processes.

    taichi-fpm sweep scenes/solitary_wave.yaml --set motions[0].height_ratio=0.1:0.6:9

runs nine solitary waves (H/d = 0.1, 0.1625, ..., 0.6) two at a time (``--jobs``), each in its
own run folder under ``renders/<scene>_sweep/``, then writes ``sweep.csv`` (one row per run:
the value, status, and what its probes give: the maximum run-up R/d, the crest at each gauge)
and, when the swept key is a wave height ratio and the scene has a run-up probe,
``runup.png`` with Chan & Street (1970) and Su & Mirie (1980) and the run-up error table.
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


class SweepError(ValueError):
    pass


def parse_range(text: str) -> tuple[str, list[float]]:
    """``key=a:b:n`` -> (key, n values from a to b); ``key=v1,v2,...`` -> the values."""
    if "=" not in text:
        raise SweepError(f"--set {text!r}: expected key=a:b:n or key=v1,v2,...")
    key, val = text.split("=", 1)
    try:
        if ":" in val:
            a, b, n = val.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return key, [float(v) for v in np.linspace(float(a), float(b), n)]
        return key, [float(v) for v in val.split(",")]
    except ValueError:
        raise SweepError(f"--set {text!r}: expected key=a:b:n (n >= 1) or a comma-separated "
                         f"list of numbers") from None


def summarise(run_dir: Path, scene) -> dict:
    """What one run's probes say: maximum run-up (R/d, time) and crest height at each gauge
    (above still water, over d)."""
    from .probes import read_probes
    out = {}
    try:
        s = json.loads((run_dir / "summary.json").read_text())
        out.update(status=s.get("status"), t_end=s.get("t"), wall_s=s.get("wall_s"))
    except (OSError, ValueError):
        out.update(status="no summary")
    try:
        pr = read_probes(run_dir / "probes.csv")
    except (OSError, ValueError):
        return out
    from .runner import fluid_height
    d = fluid_height(scene)
    if "runup" in pr and np.isfinite(pr["runup"]).any():
        k = int(np.nanargmax(pr["runup"]))
        out.update(R_over_d=(pr["runup"][k] - d) / d, t_runup=pr["t"][k])
    for name in pr:
        if name.startswith("gauge_") and np.isfinite(pr[name]).any():
            k = int(np.nanargmax(pr[name]))
            out[f"crest_{name[6:]}_over_d"] = (pr[name][k] - d) / d
            out[f"t_crest_{name[6:]}"] = pr["t"][k]
    return out


def run_sweep(scene_path: str, sweep: str, fixed: list[str], out: Path | None = None,
              jobs: int = 2, end_time: float | None = None, video: bool = False,
              overwrite: bool = False, arch: str = "cpu", echo=print) -> int:
    from .scene import load_scene
    key, values = parse_range(sweep)
    scene = load_scene(scene_path, fixed + [f"{key}={values[0]!r}"])  # validates the key
    for v in values[1:]:
        load_scene(scene_path, fixed + [f"{key}={v!r}"])
    out = Path(out) if out else Path("renders") / f"{scene.name}_sweep"
    out.mkdir(parents=True, exist_ok=True)
    jobs = max(1, int(jobs))
    env = dict(os.environ)
    env.setdefault("TAICHI_FPM_THREADS", str(max(1, (os.cpu_count() or 2) // jobs)))
    pending = list(enumerate(values))
    running: list = []
    done: dict = {}
    t0 = time.perf_counter()
    while pending or running:
        while pending and len(running) < jobs:
            i, v = pending.pop(0)
            folder = out / f"run_{i:02d}"
            cmd = [sys.executable, "-m", "taichi_fpm.cli", "run", str(scene_path),
                   *sum((["--set", s] for s in fixed), []), "--set", f"{key}={v!r}",
                   "--out", str(folder), "--quiet", "--arch", arch]
            cmd += [] if video else ["--no-video"]
            cmd += ["--end-time", str(end_time)] if end_time else []
            cmd += ["--overwrite"] if overwrite else []
            log = open(out / f"run_{i:02d}.out", "w")
            running.append((i, v, folder, subprocess.Popen(cmd, stdout=log, stderr=log, env=env),
                            log))
            echo(f"started run {i} ({key} = {v:g}) in {folder}")
        time.sleep(1.0)
        for item in list(running):
            i, v, folder, proc, log = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                done[i] = {"index": i, key: v, "exit_code": proc.returncode,
                           **summarise(folder, load_scene(scene_path, fixed + [f"{key}={v!r}"]))}
                echo(f"run {i} ({key} = {v:g}) ended: {done[i].get('status')} "
                     f"({time.perf_counter() - t0:.0f} s)")
    rows = [done[i] for i in sorted(done)]
    cols = list(dict.fromkeys(c for r in rows for c in r))
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    echo(f"sweep table: {out / 'sweep.csv'}")
    if key.endswith("height_ratio") and any("R_over_d" in r for r in rows):
        report_runup(rows, key, out, echo)
    return 0 if all(r["exit_code"] == 0 for r in rows) else 1


def report_runup(rows, key, out: Path, echo=print) -> None:
    from .validation import plot_runup, runup_errors
    ok = [r for r in rows if r.get("status") == "finished" and np.isfinite(r.get("R_over_d",
                                                                               np.nan))]
    for r in rows:
        if r not in ok:       # a run that stopped early: its probes end in the failure
            echo(f"run {r['index']} ({key} = {r[key]:g}) {r.get('status')} at t = "
                 f"{r.get('t_end')}: left out of the comparison")
    if not ok:
        return
    e = np.array([r[key] for r in ok])
    R = np.array([r["R_over_d"] for r in ok])
    err = runup_errors(e, R)
    echo("\nmaximum run-up on the wall against Su & Mirie (1980) and Chan & Street (1970)")
    echo(err.format())
    try:
        plot_runup(e, R, path=out / "runup.png")
        echo(f"plot: {out / 'runup.png'}")
    except ImportError as ex:
        echo(f"no plot: {ex}")
