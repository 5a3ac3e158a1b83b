"""What a run folder records about how it was made: version, git revision, the scene file and
its hash, the resolved parameters.  Pure Python; the runner adds timings and the outcome."""
from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import subprocess
from pathlib import Path

from .. import __version__

#: keys that may differ between a checkpoint and the scene a run resumes with
RESUMABLE_CHANGES = ("time.end", "output.")


def now() -> str:
    """Local time with its offset, ISO 8601 to the second."""
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def git_revision(path: Path | None = None) -> dict | None:
    """{"revision", "dirty"} of the git checkout holding the package, or None outside one."""
    root = Path(path or Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return None
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=5)
        return {"revision": rev.stdout.strip(), "dirty": bool(st.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return None


def file_sha256(path) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def scene_parameters(scene) -> dict:
    """Every resolved scene key (defaults filled in), as plain JSON types."""
    d = dataclasses.asdict(scene)
    d.pop("source", None)
    return _plain(d)


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def incompatible(saved: dict, current: dict) -> list[str]:
    """Keys whose values differ between two ``scene_parameters`` (other than the ones a
    resumed run may change: the end time and the outputs).  A key that ``saved`` lacks (the
    checkpoint predates it) reads as its default: a new key's default keeps the old
    behaviour."""
    from ..scene import REQUIRED, key_default
    a, b = flatten(saved), flatten(current)
    for k in set(b) - set(a):
        d = key_default(k)
        if d is not REQUIRED:
            a[k] = d
    keys = sorted(set(a) | set(b))
    return [f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in keys
            if a.get(k) != b.get(k) and not any(k == c or (c.endswith(".") and k.startswith(c))
                                                 for c in RESUMABLE_CHANGES)]


def base_record(scene) -> dict:
    return {"taichi_fpm_version": __version__, "git": git_revision(),
            "scene": scene.name, "scene_file": str(scene.source),
            "scene_sha256": file_sha256(scene.source), "dimension": scene.dimension,
            "parameters": scene_parameters(scene)}
