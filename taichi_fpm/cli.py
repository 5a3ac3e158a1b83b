"""Command line: ``taichi-fpm check | run | validate | scene-docs``.

Exit codes: 0 fine, 1 the simulation failed, 2 bad input (scene file, options), 130 Ctrl-C.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .constants import KIND_NAMES
from .scene import SceneError, load_scene, scene_docs
from .solver.backend import ARCHES, PRECISIONS

REPO_ROOT = Path(__file__).resolve().parents[1]


DOCS_MARKER = "<!-- generated: scene keys -->"


class UsageError(ValueError):
    """Options that do not go together."""


def _scene_docs(args) -> int:
    if not args.write:
        sys.stdout.write(scene_docs())
        return 0
    path = Path(args.write)
    text = path.read_text(encoding="utf-8")
    if DOCS_MARKER + "\n" not in text:
        _err(f"{path}: no line '{DOCS_MARKER}' to put the table after")
        return 2
    path.write_text(text.split(DOCS_MARKER + "\n", 1)[0] + DOCS_MARKER + "\n" + scene_docs(),
                    encoding="utf-8")
    return 0


def _overrides(args) -> list[str]:
    ov = list(args.set or [])
    if getattr(args, "precision", None):
        ov.append(f"precision={args.precision}")
    return ov


def _load(args):
    return load_scene(args.scene, _overrides(args))


def _err(msg: str) -> None:
    print(f"taichi-fpm: {msg}", file=sys.stderr)


# -- check --------------------------------------------------------------------------------------
def cmd_check(args) -> int:
    from .api import check
    from .runs.runner import start_backend
    from .setup import build_particles
    scene = _load(args)
    P = build_particles(scene)
    print(f"scene {scene.name} ({scene.source}): {scene.dimension}D, precision {scene.precision}")
    counts = {name: P.count(k) for k, name in KIND_NAMES.items()}
    print("particles: " + ", ".join(f"{n} {name}" for name, n in counts.items())
          + f" ({P.n} in all)")
    if P.removed_in_obstacles:
        print(f"  ({P.removed_in_obstacles} fluid particles seeded inside obstacles removed)")
    print(start_backend(args.arch, scene.precision).describe())
    for line in check(scene, particles=P).lines(scene):
        print(line)
    print("ok")
    return 0


# -- run ----------------------------------------------------------------------------------------
def _run(scene, args) -> tuple[int, Path]:
    from .runs.runner import run
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise UsageError("--resume names the run folder: leave out --out")
    if args.resume and args.overwrite:
        raise UsageError("--resume continues a run, --overwrite replaces it: choose one")
    out = Path(args.resume or args.out or Path("renders") / scene.name)
    rc = run(scene, out, arch=args.arch, video=not args.no_video, end_time=args.end_time,
             progress=not args.quiet, overwrite=args.overwrite, resume=bool(args.resume))
    return rc, out


def _report(rc, out):
    what = {0: "finished", 1: "FAILED", 130: "interrupted"}.get(rc, f"exit {rc}")
    print(f"run {what}; outputs in {out}/ (log.txt, steps.jsonl, probes.csv, summary.json, "
          f"final_state.npz{', animation.mp4' if (out / 'animation.mp4').exists() else ''})")


def cmd_run(args) -> int:
    scene = _load(args)
    rc, out = _run(scene, args)
    _report(rc, out)
    return rc


# -- validate -----------------------------------------------------------------------------------
def _find_scene(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    for base in (Path.cwd(), REPO_ROOT):
        cand = base / "scenes" / f"{name}.yaml"
        if cand.exists():
            return cand
    return Path("scenes") / f"{name}.yaml"  # load_scene reports it cannot be read


def cmd_validate(args) -> int:
    from .runs.probe_log import read_probes
    args.scene = str(_find_scene(args.case))
    scene = _load(args)
    if args.existing:
        out = Path(args.out) if args.out else Path("renders") / scene.name
        rc = 0
    else:
        rc, out = _run(scene, args)
        _report(rc, out)
    try:
        pr = read_probes(out / "probes.csv")
    except (OSError, ValueError) as e:
        _err(f"no probe data to validate: {e}")
        return rc or 1
    if pr["t"].size == 0:
        _err("no probe data to validate (the run wrote no output times)")
        return rc or 1
    from .cases.validate import validate
    validate(scene, pr, out, warn=_err)
    return rc


# -- sweep --------------------------------------------------------------------------------------
def cmd_sweep(args) -> int:
    from .cases.sweep import PoolError, SweepError, resume_sweep, run_sweep
    pool = dict(scheduler=args.scheduler, threads=args.threads, gather=args.gather)
    if args.threads is not None and args.threads < 1 or args.jobs < 1:
        _err("sweep: --jobs and --threads must be at least 1")
        return 2
    if args.gather and not args.scheduler:
        _err("sweep: --gather goes with --scheduler (a local sweep writes its runs in place)")
        return 2
    try:
        if args.resume:
            fixed = list(args.set or [])
            given = {"scene": str(Path(args.scene).resolve()) if args.scene else None,
                     "end_time": args.end_time, "arch": args.arch,
                     "video": True if args.video else None}
            if fixed:
                raise SweepError("--resume takes the sweep's --set values from its sweep.json: "
                                 "leave them out")
            if args.out and Path(args.out) != Path(args.resume):
                raise SweepError("--resume names the sweep folder: leave out --out")
            if args.overwrite:
                raise SweepError("--resume finishes a sweep, --overwrite replaces it: choose one")
            return resume_sweep(Path(args.resume), args.jobs, given=given, **pool)
        swept = [s for s in args.set or []
                 if ":" in s.split("=", 1)[-1] or "," in s.split("=", 1)[-1]]
        if not args.scene or not swept:
            _err("sweep: give a SCENE and one --set KEY=A:B:N (or KEY=V1,V2,...) to sweep, "
                 "or --resume SWEEP_DIR")
            return 2
        fixed = [s for s in args.set if s is not swept[0]]
        return run_sweep(args.scene, swept[0], fixed, args.out, args.jobs, args.end_time,
                         args.video, args.overwrite, args.arch or "cpu", **pool)
    except (SweepError, PoolError) as e:
        _err(str(e))
        return 2


def cmd_sweep_report(args) -> int:
    from .cases.sweep import SweepError, report_sweeps
    try:
        return report_sweeps(args.dirs, Path(args.out))
    except (SweepError, ValueError, KeyError, OSError) as e:
        _err(f"sweep-report: {e}")
        return 2


def cmd_stills(args) -> int:
    from .render.montage import MontageError, montage
    try:
        out = montage(args.run_dir, args.out, args.times, args.columns, args.shrink)
    except (MontageError, OSError) as e:
        _err(f"stills: {e}")
        return 2
    print(f"wrote {out}")
    return 0


# -- main ---------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="taichi-fpm", description="Finite Pointset Method "
                                 "(Lu et al. 2016) for free-surface flow, on Taichi.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(p, arch_default):
        p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                       help="override a scene key (repeatable), e.g. discretisation.dx=0.005")
        p.add_argument("--arch", choices=ARCHES, default=arch_default,
                       help=f"Taichi backend (default {arch_default}; gpu = CUDA, then Vulkan, "
                            "else CPU)")
        p.add_argument("--precision", choices=PRECISIONS,
                       help="floating-point precision (default: the scene's, f64)")

    p = sub.add_parser("check", help="validate a scene, build its particles, report neighbours")
    p.add_argument("scene", help="scene YAML file")
    common(p, "cpu")
    p.set_defaults(func=cmd_check)

    def run_opts(p):
        common(p, "cpu")
        p.add_argument("--out", metavar="DIR", help="run folder (default renders/<scene name>)")
        p.add_argument("--end-time", type=float, metavar="T", help="simulated end time, s")
        p.add_argument("--no-video", action="store_true", help="do not write animation.mp4")
        p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
        p.add_argument("--overwrite", action="store_true",
                       help="replace the run already in the run folder")
        p.add_argument("--resume", metavar="RUN_DIR",
                       help="continue the run in RUN_DIR from its checkpoint.npz (same scene; "
                            "the end time and output keys may change)")

    p = sub.add_parser("run", help="run a scene and write its run folder")
    p.add_argument("scene", help="scene YAML file")
    run_opts(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("validate", help="run a benchmark case and compare with its reference")
    p.add_argument("case", help="a scene name (scenes/NAME.yaml) or file: dam breaks against "
                                "Martin & Moyce, solitary waves against Su & Mirie and "
                                "sqrt(g(H+d)), sloshing (peaks at the pressure points), free "
                                "sloshing against linear theory, lobovsky_2014 (wall pressure "
                                "against Lobovsky et al. 2014)")
    run_opts(p)
    p.add_argument("--existing", action="store_true",
                   help="do not run: evaluate the run already in the run folder (--out)")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("sweep", help="run a scene for each value of one key, in parallel "
                       "(local processes, or a Dask cluster)")
    p.add_argument("scene", nargs="?", help="scene YAML file (not with --resume)")
    p.add_argument("--set", action="append", metavar="KEY=A:B:N",
                   help="the first --set with A:B:N (N values from A to B) or V1,V2,... is "
                        "swept; further ones are fixed overrides")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2); with "
                   "--scheduler local the LocalCluster's workers; with a scheduler's address "
                   "the cluster decides")
    p.add_argument("--out", metavar="DIR", help="sweep folder (default renders/<name>_sweep); "
                   "with --scheduler, a path the workers see (a shared file system), else the "
                   "runs are gathered back")
    p.add_argument("--end-time", type=float, metavar="T", help="simulated end time, s")
    p.add_argument("--arch", choices=ARCHES + ("auto",), help="Taichi backend of every run "
                   "(default cpu); auto: gpu on a worker with a GPU, cpu elsewhere")
    p.add_argument("--video", action="store_true", help="write each run's MP4")
    p.add_argument("--overwrite", action="store_true", help="replace earlier runs")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask scheduler at "
                   "ADDRESS (tcp://host:8786), or 'local' for a LocalCluster of --jobs "
                   "single-thread process workers; needs dask[distributed] (the 'cluster' extra)")
    p.add_argument("--threads", type=int, metavar="K", help="kernel threads of each run "
                   "(default TAICHI_FPM_THREADS, else each node's cores over the runs it holds)")
    p.add_argument("--gather", action="store_true", help="with --scheduler: the workers do not "
                   "see --out; each run is written on its worker and sent back when it ends "
                   "(found out by itself when no worker sees --out)")
    p.add_argument("--resume", metavar="SWEEP_DIR", help="finish the sweep in SWEEP_DIR: run "
                   "only the runs that did not finish, from their checkpoints")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("sweep-report", help="one table and run-up plot from several sweep "
                       "folders of one key (their runs analysed again)")
    p.add_argument("dirs", nargs="+", metavar="SWEEP_DIR", help="sweep folders (each with its sweep.json)")
    p.add_argument("--out", metavar="DIR", required=True, help="folder for the joint "
                   "sweep.csv and runup.png")
    p.set_defaults(func=cmd_sweep_report)

    p = sub.add_parser("stills", help="tile a run's stills (still_tT.png) into one picture")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run folder")
    p.add_argument("--out", metavar="FILE", help="PNG to write (default RUN_DIR/stills.png)")
    p.add_argument("--times", type=float, nargs="+", metavar="T",
                   help="the stills to use, by time in s, tiled in this order (default all, "
                        "in time order); put RUN_DIR before --times")
    p.add_argument("--columns", type=int, default=3, help="tiles per row (default 3)")
    p.add_argument("--shrink", type=int, default=2,
                   help="shrink each still by this integer factor (default 2)")
    p.set_defaults(func=cmd_stills)

    p = sub.add_parser("scene-docs", help="print the scene-file key reference (markdown)")
    p.add_argument("--write", metavar="FILE", help="replace the table after the line "
                   f"'{DOCS_MARKER}' in FILE (docs/scenes.md) instead of printing it")
    p.set_defaults(func=_scene_docs)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if getattr(args, "end_time", None) is not None and not args.end_time > 0:
        _err("--end-time must be positive")
        return 2
    from .runs.folder import RunFolderError
    from .solver.backend import BackendError
    from .solver.checkpoint import CheckpointError
    try:
        return args.func(args)
    except (SceneError, RunFolderError, CheckpointError, UsageError, BackendError) as e:
        _err(str(e))
        return 2
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except RuntimeError as e:
        from .solver.neighbours import NeighbourError
        from .solver.simulation import SimulationError
        if isinstance(e, (SimulationError, NeighbourError)):
            _err(f"simulation failed: {e}")
            return 1
        if str(e).startswith("Taichi already started"):  # a second, different backend.init
            _err(str(e))
            return 2
        raise

if __name__ == "__main__":
    sys.exit(main())
