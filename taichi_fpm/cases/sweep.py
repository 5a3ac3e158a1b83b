"""Parameter sweeps: one scene run for each value of a key, each run a process of its own.

    taichi-fpm sweep scenes/solitary_wave.yaml --set motions[0].height_ratio=0.1:0.6:9

runs nine solitary waves (H/d = 0.1, 0.1625, ..., 0.6) two at a time (``--jobs``), each in its
own run folder under ``renders/<scene>_sweep/``, then writes ``sweep.csv`` (one row per run:
the value, exit code, status, the fastest fluid over its steps, the particles removed and
merged, and what its probes give: the maximum run-up R/d, the crest at each gauge) and, when
the swept key is a wave height ratio and the scene has a run-up probe, ``runup.png`` with
Chan & Street (1970) and Su & Mirie (1980) and the run-up error table.
``sweep.json`` records what the sweep runs; ``taichi-fpm sweep-report DIR... --out DIR``
joins the runs of several sweep folders into one table and plot.

Where the runs go is a pool (:mod:`.sweep_pools`): this machine's, or a Dask cluster's
(``--scheduler``); either runs :func:`.sweep_task.execute` per run and :func:`.sweep_drive.drive`
prints the progress, so the table is built here once, the same way for both.  Ctrl-C leaves a
sweep that :func:`resume_sweep` finishes.
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..runs.folder import prepare_folder
from ..runs.probe_log import read_probes
from ..scene import load_scene
from ..setup import fluid_height
from .data import solitary_speed
from .metrics import crest_speed, crest_time, runup_errors
from .plots import plot_runup
from .sweep_drive import SWEEP_LOG, drive
from .sweep_pools import DaskPool, PoolError, make_pool
from .sweep_task import RunSpec, with_files


class SweepError(ValueError):
    pass


__all__ = ["SweepError", "PoolError", "parse_range", "summarise", "run_sweep", "resume_sweep",
           "report_sweeps"]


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
    """What one run's records say: the fastest fluid over its steps and when, the particles
    it removed (escaped or too fast) and merged; from its probes, the maximum run-up (R/d,
    time), the crest height at each gauge (above still water, over d) and its time
    (``validation.crest_time``), and the crest speed between the gauges.  The fastest fluid
    is what an ensemble of perturbed runs is read for (``docs/solver-notes.md``)."""
    out = {}
    try:
        s = json.loads((run_dir / "summary.json").read_text())
        out.update(status=s.get("status"), t_end=s.get("t"))
        if s.get("status") != "finished" and s.get("message"):
            out["reason"] = s["message"]
        counts = s.get("counts") or {}
        out.update({k: counts[k] for k in ("escaped", "too_fast", "merged") if k in counts})
    except (OSError, ValueError):
        out.update(status="no summary")
    out.update(_fastest(run_dir / "steps.jsonl"))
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


def _fastest(path: Path) -> dict:
    """The largest per-step fluid speed of a run's ``steps.jsonl`` and its time ({} if the
    file is missing; a line cut off by a killed run is skipped)."""
    best, at = -1.0, None
    try:
        with open(path) as f:
            for line in f:
                try:
                    r = json.loads(line)
                except ValueError:
                    continue
                u = r.get("umax") if isinstance(r, dict) else None
                if isinstance(u, (int, float)) and u > best:    # NaN compares False
                    best, at = float(u), r.get("t")
    except OSError:
        return {}
    return {"fastest_fluid": best, "t_fastest": at} if best >= 0.0 else {}


@dataclass
class Sweep:
    """What a sweep runs (its ``sweep.json``): the scene, the swept key and its values, the
    fixed overrides, the end time, video and arch of every run, and where the runs go."""
    scene: str
    key: str
    values: list
    fixed: list
    out: Path
    end_time: float | None = None
    video: bool = False
    arch: str = "cpu"

    def definition(self) -> dict:
        return {"scene": self.scene, "key": self.key, "values": self.values,
                "fixed": self.fixed, "end_time": self.end_time, "video": self.video,
                "arch": self.arch}

    def folder(self, i: int) -> Path:
        return self.out / f"run_{i:02d}"

    def scene_of(self, i: int):
        return load_scene(self.scene, self.fixed + [f"{self.key}={self.values[i]!r}"])

    def spec(self, i: int, threads: int | None) -> RunSpec:
        return RunSpec(index=i, key=self.key, value=self.values[i], scene=self.scene,
                       fixed=tuple(self.fixed), folder=str(self.folder(i).resolve()),
                       end_time=self.end_time, video=self.video, arch=self.arch, threads=threads)

    def status(self, i: int) -> str | None:
        try:
            return json.loads((self.folder(i) / "summary.json").read_text()).get("status")
        except (OSError, ValueError, AttributeError):
            return None


def run_sweep(scene_path: str, sweep: str, fixed: list[str], out: Path | None = None,
              jobs: int = 2, end_time: float | None = None, video: bool = False,
              overwrite: bool = False, arch: str = "cpu", echo=print, *,
              scheduler: str | None = None, threads: int | None = None,
              gather: bool = False) -> int:
    """Run ``scene_path`` once for each value of ``sweep`` (``key=a:b:n``) into ``out``.
    ``scheduler``: None for the local pool (``jobs`` at a time), a Dask scheduler's address,
    or ``local`` for a LocalCluster of ``jobs`` workers.  Returns 0 (all finished), 1 (some
    did not) or 130 (interrupted: :func:`resume_sweep` finishes it)."""
    key, values = parse_range(sweep)
    load_scene(scene_path, fixed + [f"{key}={values[0]!r}"])  # validates the key, then each value
    for v in values[1:]:
        load_scene(scene_path, fixed + [f"{key}={v!r}"])
    name = load_scene(scene_path, fixed + [f"{key}={values[0]!r}"]).name
    out = Path(out) if out else Path("renders") / f"{name}_sweep"
    sw = Sweep(str(Path(scene_path).resolve()), key, values, list(fixed), out, end_time,
               bool(video), arch)
    held = [p.name for p in sorted(out.glob("run_*")) if _holds_run(p)]
    if held and not overwrite:
        raise SweepError(f"{out} already holds a sweep's runs ({', '.join(held[:3])}"
                         f"{', ...' if len(held) > 3 else ''}): give --resume {out} to finish "
                         f"it, --overwrite to replace them, or --out another folder")
    pool = make_pool(scheduler, jobs, gather)    # bad input stops before anything is written
    try:
        out.mkdir(parents=True, exist_ok=True)
        for p in sorted(out.glob("run_*")):       # --overwrite: the earlier runs' files only
            if p.is_dir():
                prepare_folder(p, overwrite=True, resume=False)
            elif p.suffix == ".out":
                p.unlink()
        for name in ("sweep.csv", "runup.png", SWEEP_LOG):
            (out / name).unlink(missing_ok=True)
        (out / "sweep.json").write_text(json.dumps(sw.definition(), indent=1))
        return _execute(sw, list(range(len(values))), pool, _threads(threads), echo)
    finally:
        pool.close()


def resume_sweep(out: Path, jobs: int = 2, echo=print, *, scheduler: str | None = None,
                 threads: int | None = None, gather: bool = False, given: dict | None = None
                 ) -> int:
    """Finish the sweep in ``out``: run again only the runs that did not finish (from their
    checkpoints where they have one).  ``given``: options of the command line that must agree
    with the sweep's ``sweep.json``."""
    out = Path(out)
    try:
        d = json.loads((out / "sweep.json").read_text())
        sw = Sweep(d["scene"], d["key"], [float(v) for v in d["values"]], list(d["fixed"]), out,
                   d.get("end_time"), bool(d.get("video", False)), d.get("arch", "cpu"))
    except OSError as e:
        raise SweepError(f"--resume {out}: no sweep there ({out / 'sweep.json'}: "
                         f"{e.strerror})") from None
    except (ValueError, KeyError, TypeError):
        raise SweepError(f"--resume {out}: {out / 'sweep.json'} is not a sweep definition "
                         f"(a JSON object with scene, key, values, fixed)") from None
    for name, value in (given or {}).items():
        if value is not None and value != getattr(sw, name):
            raise SweepError(f"--resume {out}: the sweep ran with {name} = "
                             f"{getattr(sw, name)!r}, not {value!r} (leave it out to continue "
                             f"as it ran)")
    todo = [i for i in range(len(sw.values)) if sw.status(i) != "finished"]
    pool = make_pool(scheduler, jobs, gather)
    try:
        (out / "sweep.csv").unlink(missing_ok=True)
        echo(f"resuming {out}: {len(sw.values) - len(todo)} of {len(sw.values)} runs finished, "
             f"{len(todo)} to run")
        return _execute(sw, todo, pool, _threads(threads), echo)
    finally:
        pool.close()


def _holds_run(p: Path) -> bool:
    return p.is_dir() and any((p / n).exists() for n in ("summary.json", "log.txt",
                                                           "checkpoint.npz"))


def _threads(threads: int | None) -> int | None:
    """Kernel threads per run: the option, else TAICHI_FPM_THREADS, else None (each node's
    usable cores over the runs it holds at a time)."""
    env = os.environ.get("TAICHI_FPM_THREADS", "")
    return threads or (int(env) if env.isdigit() and int(env) > 0 else None)


def _execute(sw: Sweep, todo: list[int], pool, threads, echo) -> int:
    """Run ``todo`` of ``sw`` on ``pool``, then write the table of every run of the sweep."""
    log = open(sw.out / SWEEP_LOG, "a", encoding="utf-8")

    def say(msg: str) -> None:      # the progress lines, also kept in the sweep folder
        echo(msg)
        log.write(msg + "\n")
        log.flush()
    try:
        if isinstance(pool, DaskPool):
            pool.decide_gather(sw.out / "sweep.json", say)
        say(f"sweep of {len(todo)} runs of {Path(sw.scene).name} ({sw.key}), {pool.describe()}")
        if isinstance(pool, DaskPool) and pool.dashboard():
            say(f"Dask dashboard: {pool.dashboard()}")
        specs = [sw.spec(i, threads) for i in todo]
        if pool.gather:
            text = Path(sw.scene).read_text(encoding="utf-8")
            specs = [with_files(replace(s, gather=True, scene_text=text), sw.folder(s.index))
                     for s in specs]
        results, interrupted = drive(specs, pool, sw, say)
        rows = [_row(sw, i, results.get(i)) for i in range(len(sw.values))]
        _write_table(rows, sw.key, sw.out, say)
        if interrupted:
            left = sum(r.get("status") != "finished" for r in rows)
            say(f"interrupted: {left} runs did not finish; continue with: taichi-fpm sweep "
                f"--resume {sw.out}")
            return 130
        return 0 if all(r["exit_code"] == 0 for r in rows) else 1
    finally:
        log.close()


def _row(sw: Sweep, i: int, result: dict | None) -> dict:
    """One line of ``sweep.csv``, built the same way for a run done now, a run done before a
    resume, and from any pool: the value, the exit code, what the run folder says."""
    s = summarise(sw.folder(i), sw.scene_of(i))
    if result is None:            # run before this command (resume) or never started
        try:
            rc = json.loads((sw.folder(i) / "summary.json").read_text())["exit_code"]
        except (OSError, ValueError, KeyError):
            rc = None
        result = {"exit_code": rc}
    row = {"index": i, sw.key: sw.values[i], "exit_code": result.get("exit_code"), **s}
    if result.get("not_started"):
        row["status"] = "not started"
    elif result.get("error"):
        row.update(status="failed", reason=result["error"])
    return row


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
