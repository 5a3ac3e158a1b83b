"""The run folder: its files, refusing to replace a run in it, and the state file."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..solver import checkpoint

FIELDS_DIR, FIELDS_INDEX, FAILURE_FILE = "fields", "fields.pvd", "failure.vtu"
OUTPUT_FILES = ("log.txt", "steps.jsonl", "probes.csv", "animation.mp4", "final_state.npz",
                "summary.json")


def still_name(t: float) -> str:
    return f"still_t{t:.3f}.png"


class RunFolderError(RuntimeError):
    """The run folder cannot be used: it holds another run, or it cannot be written."""


def write_state(path: Path, sim) -> None:
    s = sim.state()
    np.savez(path, x=s["x"], v=s["v"], p=s["p"], kind=s["kind"], id=s["id"],
             surface=s["surface"], t=sim.t, step=sim.step_count)


def _existing_outputs(out: Path) -> list[str]:
    names = [n for n in OUTPUT_FILES + (checkpoint.NAME, FIELDS_INDEX, FAILURE_FILE)
             if (out / n).exists()]
    names += sorted(p.name for p in out.glob("still_t*.png"))
    if (out / FIELDS_DIR).is_dir():
        names.append(FIELDS_DIR + "/")
    return names


def prepare_folder(out: Path, overwrite: bool, resume: bool) -> None:
    """Create ``out`` (and check it can be written); refuse to replace a run in it unless
    ``overwrite``; with ``overwrite``, remove that run's outputs (nothing else)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise RunFolderError(f"cannot write the run folder {out}: {e.strerror or e}") from None
    if resume:
        return
    old = _existing_outputs(out)
    if old and not overwrite:
        raise RunFolderError(f"{out} already holds a run ({', '.join(old[:5])}"
                             f"{', ...' if len(old) > 5 else ''}): pass --overwrite to replace "
                             f"it, --resume to continue it, or --out for another folder")
    for name in old:
        p = out / name.rstrip("/")
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


class RunFolder:
    """A run folder read back (``taichi_fpm.open_run``): its summary, probes, per-step records,
    per-frame fields and final state, each read when first asked for.

    - ``summary``: ``summary.json`` as a dict (status, times, counts, parameters, ...);
    - ``probes``: ``probes.csv`` as {column: array} (``t``, ``front``, gauges, pressures ...);
    - ``steps``: ``steps.jsonl`` as {field: array} (``t``, ``dt``, ``ppe_iterations`` ...);
    - ``frames``: the times of the per-frame fields (``output.fields: [npz]``), and
      ``frame(k)`` the k-th as a :class:`~taichi_fpm.solver.state.State`;
    - ``final_state()``: the last good state, also after a failure.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not (self.path / "summary.json").is_file() and not (self.path / "log.txt").is_file():
            raise RunFolderError(f"{self.path}: not a run folder (no summary.json or log.txt)")
        self._cache = {}

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r}, status={self.status!r})"

    def _once(self, key, load):
        if key not in self._cache:
            self._cache[key] = load()
        return self._cache[key]

    @property
    def summary(self) -> dict:
        import json
        return self._once("summary", lambda: json.loads(
            (self.path / "summary.json").read_text(encoding="utf-8")))

    @property
    def status(self) -> str:
        """finished, failed, interrupted or crashed (``running?`` while summary.json is missing)."""
        try:
            return self.summary["status"]
        except OSError:
            return "running?"

    @property
    def ok(self) -> bool:
        return self.status == "finished"

    @property
    def probes(self) -> dict:
        from .probe_log import read_probes
        return self._once("probes", lambda: read_probes(self.path / "probes.csv"))

    @property
    def steps(self) -> dict:
        def load():
            import json
            rows = [json.loads(s) for s in
                    (self.path / "steps.jsonl").read_text(encoding="utf-8").splitlines() if s]
            keys = list(dict.fromkeys(k for r in rows for k in r))
            return {k: np.array([r.get(k, np.nan) for r in rows]) for k in keys}
        return self._once("steps", load)

    def _frame_files(self) -> list:
        return sorted((self.path / FIELDS_DIR).glob("frame_*.npz"))

    @property
    def frames(self) -> np.ndarray:
        """Simulated times of the per-frame field files, in order."""
        def load():
            out = []
            for f in self._frame_files():
                with np.load(f) as z:
                    out.append(float(z["t"]))
            return np.array(out)
        return self._once("frames", load)

    def frame(self, k: int):
        from ..solver.state import State
        files = self._frame_files()
        if not -len(files) <= k < len(files):
            raise IndexError(f"{self.path}: {len(files)} frames of fields (output.fields: "
                             f"[npz] writes them), no frame {k}")
        with np.load(files[k]) as z:
            return State.from_arrays(z, t=float(z["t"]))

    def final_state(self):
        from ..solver.state import State
        with np.load(self.path / "final_state.npz") as z:
            return State.from_arrays(z, t=float(z["t"]), step=int(z["step"]))


def open_run(path) -> RunFolder:
    """Read the run folder at ``path`` back (:class:`RunFolder`)."""
    return RunFolder(path)
