"""The probe log: rows ``t, value1, value2, ...`` appended to a CSV file, and read back."""
from __future__ import annotations

import csv
import os
from typing import Iterable, Mapping

import numpy as np


class ProbeWriter:
    """Append rows ``t, value1, value2, ...`` to a CSV file, flushing after every row.

    ``names`` fixes the columns (after ``t``). ``write(t, front=..., height=...)`` or
    ``write(t, {"front": ...})``; a missing value is written as ``nan``, an unknown name is an
    error. With ``append=True`` an existing file with the same header is continued (a restarted
    run); otherwise the file is overwritten. Use as a context manager, or call ``close()``.
    Each row is flushed to the OS, so a run that dies keeps everything written so far.
    """

    def __init__(self, path: str | os.PathLike, names: Iterable[str], append: bool = False,
                 fsync: bool = False):
        self.path = os.fspath(path)
        self.names = [str(n) for n in names]
        if "t" in self.names or len(set(self.names)) != len(self.names):
            raise ValueError(f"column names must be unique and not 't': {self.names}")
        self.fsync = fsync
        header = ["t", *self.names]
        parent = os.path.dirname(self.path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        exists = append and os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if exists:
            with open(self.path, newline="") as f:
                old = next(csv.reader(f), None)
            if old != header:
                raise ValueError(f"{self.path}: existing header {old} != {header}")
        self._f = open(self.path, "a" if exists else "w", newline="")
        self._w = csv.writer(self._f)
        if not exists:
            self._w.writerow(header)
            self._flush()

    def _flush(self) -> None:
        self._f.flush()
        if self.fsync:
            os.fsync(self._f.fileno())

    def write(self, t: float, values: Mapping[str, float] | None = None, **kw: float) -> None:
        vals = dict(values or {}, **kw)
        unknown = set(vals) - set(self.names)
        if unknown:
            raise KeyError(f"unknown probe name(s) {sorted(unknown)}; columns are {self.names}")
        row = [repr(float(t))] + [repr(float(vals.get(n, float("nan")))) for n in self.names]
        self._w.writerow(row)
        self._flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed

    def __enter__(self) -> "ProbeWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_probes(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a ProbeWriter CSV back as {column name: float array} (``t`` included).

    A truncated last line (a run killed mid-write) is skipped.
    """
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty probe file")
    header = rows[0]
    body = []
    for i, r in enumerate(rows[1:], start=1):
        try:
            if len(r) != len(header):
                raise ValueError(f"{len(r)} fields, expected {len(header)}")
            body.append([float(v) for v in r])
        except ValueError as e:
            if i == len(rows) - 1:      # truncated last line of a killed run
                break
            raise ValueError(f"{path}: bad row {i + 1}: {e}") from None
    data = np.array(body, dtype=np.float64).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}
