"""Parameter sweeps: one scene run for each value of a key, in parallel processes.

    taichi-fpm sweep scenes/solitary_wave.yaml --set motions[0].height_ratio=0.1:0.6:9

runs nine solitary waves (H/d = 0.1, 0.1625, ..., 0.6) two at a time (``--jobs``), each in its
own run folder under ``renders/<scene>_sweep/``, then writes ``sweep.csv`` (one row per run:
the value, status, and what its probes give: the maximum run-up R/d, the crest at each gauge)
and, when the swept key is a wave height ratio and the scene has a run-up probe,
``runup.png`` with Chan & Street (1970) and Su & Mirie (1980) and the run-up error table.
``sweep.json`` records what the sweep runs; ``taichi-fpm sweep-report DIR... --out DIR``
joins the runs of several sweep folders into one table and plot.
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

from ..runs.probe_log import read_probes
from ..scene import load_scene
from ..setup import fluid_height
from .data import solitary_speed
from .metrics import crest_speed, crest_time, runup_errors
from .plots import plot_runup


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
    """What one run's probes say: maximum run-up (R/d, time), crest height at each gauge
    (above still water, over d) and its time (``validation.crest_time``), and the crest speed
    between the gauges."""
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
    d = fluid_height(scene)
    if "runup" in pr and np.isfinite(pr["runup"]).any():
        k = int(np.nanargmax(pr["runup"]))
        out.update(R_over_d=(pr["runup"][k] - d) / d, t_runup=pr["t"][k])
    gauges = {}
    for name in pr:
        if name.startswith("gauge_") and np.isfinite(pr[name]).any():
            k = int(np.nanargmax(pr[name]))
            out[f"crest_{name[6:]}_over_d"] = (pr[name][k] - d) / d
            out[f"t_crest_{name[6:]}"] = crest_time(pr["t"], pr[name], d)
            gauges[float(name[6:])] = pr[name]
    if len(gauges) >= 2:
        out["crest_speed"] = crest_speed(pr["t"], gauges, still=d)
        wave = next((m for m in scene.motions if m.type == "piston_solitary"), None)
        if wave is not None:
            out["crest_speed_theory"] = solitary_speed(wave.height_ratio, wave.depth,
                                                       float(np.linalg.norm(scene.gravity)))
    return out


def run_sweep(scene_path: str, sweep: str, fixed: list[str], out: Path | None = None,
              jobs: int = 2, end_time: float | None = None, video: bool = False,
              overwrite: bool = False, arch: str = "cpu", echo=print) -> int:
    key, values = parse_range(sweep)
    scene = load_scene(scene_path, fixed + [f"{key}={values[0]!r}"])  # validates the key
    for v in values[1:]:
        load_scene(scene_path, fixed + [f"{key}={v!r}"])
    out = Path(out) if out else Path("renders") / f"{scene.name}_sweep"
    out.mkdir(parents=True, exist_ok=True)
    jobs = max(1, int(jobs))
    env = dict(os.environ)
    env.setdefault("TAICHI_FPM_THREADS", str(max(1, (os.cpu_count() or 2) // jobs)))
    if not overwrite and any(out.glob("run_*/summary.json")):
        raise SweepError(f"{out} already holds a sweep's runs: give --overwrite to replace them "
                         f"or --out another folder")
    (out / "sweep.json").write_text(json.dumps(
        {"scene": str(Path(scene_path).resolve()), "key": key, "values": values,
         "fixed": fixed}, indent=1))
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
    _write_table(rows, key, out, echo)
    return 0 if all(r["exit_code"] == 0 for r in rows) else 1


def _write_table(rows, key, out: Path, echo) -> None:
    cols = list(dict.fromkeys(c for r in rows for c in r))
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    echo(f"sweep table: {out / 'sweep.csv'}")
    if key.endswith("height_ratio") and any("R_over_d" in r for r in rows):
        report_runup(rows, key, out, echo)


def report_sweeps(dirs: list, out: Path, echo=print) -> int:
    """One table (and run-up plot) from the runs of several sweep folders of one key, each
    run summarised again from its probes, so the current analysis applies to old runs.  A
    folder's ``sweep.json`` ({scene, key, values, fixed}) says what run_NN ran; at a value
    swept twice, the later folder on the command line wins."""
    by_value, key = {}, None
    for d in map(Path, dirs):
        try:
            meta = json.loads((d / "sweep.json").read_text())
            mkey, values, fixed, scene_path = (meta["key"], meta["values"], meta["fixed"],
                                               meta["scene"])
        except OSError as e:
            raise SweepError(f"{d / 'sweep.json'}: {e.strerror} (the sweep's definition, "
                             f"written when it starts)") from None
        except (ValueError, KeyError, TypeError):
            raise SweepError(f"{d / 'sweep.json'}: expected a JSON object with keys scene, "
                             f"key, values, fixed") from None
        if key not in (None, mkey):
            raise SweepError(f"{d}: sweeps {mkey}, not {key} as the folders before it")
        key = mkey
        for i, v in enumerate(map(float, values)):
            folder = d / f"run_{i:02d}"
            if not folder.is_dir():
                continue
            scene = load_scene(scene_path, list(fixed) + [f"{key}={v!r}"])
            row = {"sweep": str(d), "index": i, key: v, **summarise(folder, scene)}
            try:
                row["exit_code"] = json.loads((folder / "summary.json").read_text())["exit_code"]
            except (OSError, ValueError, KeyError):
                row["exit_code"] = None
            by_value[round(v, 10)] = row     # 0.1:0.6:6 gives 0.30000000000000004
    if not by_value:
        raise SweepError("no run folders in " + ", ".join(map(str, dirs)))
    rows = [by_value[v] for v in sorted(by_value)]
    out.mkdir(parents=True, exist_ok=True)
    _write_table(rows, key, out, echo)
    return 0


def report_runup(rows, key, out: Path, echo=print) -> None:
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
    if any("crest_speed_theory" in r for r in ok):
        echo("\ncrest over H at each gauge; crest speed against sqrt(g (H + d))")
        for r in ok:
            crests = " / ".join(f"{r[c] / r[key]:.3f}" for c in r
                                if c.startswith("crest_") and c.endswith("_over_d"))
            c, ct = r.get("crest_speed", np.nan), r.get("crest_speed_theory", np.nan)
            echo(f"  H/d {r[key]:6.4g}: crest/H {crests}; speed {c:.4f} vs {ct:.4f} m/s "
                 f"({100 * (c / ct - 1):+.1f} %)")
    err = runup_errors(e, R)
    echo("\nmaximum run-up on the wall against Su & Mirie (1980) and Chan & Street (1970)")
    echo(err.format())
    try:
        plot_runup(e, R, path=out / "runup.png")
        echo(f"plot: {out / 'runup.png'}")
    except ImportError as ex:
        echo(f"no plot: {ex}")
