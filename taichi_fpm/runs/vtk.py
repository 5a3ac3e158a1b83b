"""VTK XML output for ParaView: one ``.vtu`` per frame (points as vertex cells, point data)
and a ``.pvd`` collection that indexes the frames by simulated time.

A particle cloud is simple enough that a writer of our own (raw appended binary, no base64)
beats a dependency: about 60 lines against meshio's generality.  The tests read the files back
with meshio, an independent reader.
"""
from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
          np.dtype(np.int32): "Int32", np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}


def _array(a) -> np.ndarray:
    a = np.ascontiguousarray(a)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    if a.dtype not in _TYPES:
        a = a.astype(np.float64 if a.dtype.kind == "f" else np.int64)
    return a.astype(a.dtype.newbyteorder("<"), copy=False)


def write_vtu(path, points, point_data: dict | None = None) -> None:
    """Write ``points`` (N, 2 or 3; 2D gets z = 0) with per-point arrays (N,) or (N, k) as an
    UnstructuredGrid of vertex cells.  The file is written to a temporary name and renamed, so
    a full disk never leaves a truncated frame under the real name."""
    pts = np.asarray(points, float)
    n = len(pts)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must be (N, 2) or (N, 3), got {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(n)])
    arrays = [("points", None, _array(pts))]
    for name, a in (point_data or {}).items():
        a = _array(a)
        if len(a) != n:
            raise ValueError(f"point data {name!r} has {len(a)} rows for {n} points")
        if a.ndim == 2 and a.shape[1] == 2:      # ParaView glyphs want 3-vectors
            a = np.column_stack([a, np.zeros(n, a.dtype)])
        arrays.append(("point", name, a))
    arrays += [("conn", "connectivity", _array(np.arange(n, dtype=np.int64))),
               ("conn", "offsets", _array(np.arange(1, n + 1, dtype=np.int64))),
               ("conn", "types", np.ones(n, np.uint8))]     # VTK_VERTEX

    offset, heads = 0, {"points": [], "point": [], "conn": []}
    for group, name, a in arrays:
        comps = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""
        nm = f" Name={quoteattr(name)}" if name else ""
        heads[group].append(f'<DataArray type="{_TYPES[a.dtype]}"{nm}{comps} '
                            f'format="appended" offset="{offset}"/>')
        offset += 8 + a.nbytes
    xml = ('<?xml version="1.0"?>\n'
           '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
           'header_type="UInt64">\n<UnstructuredGrid>\n'
           f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n'
           '<PointData>\n' + "\n".join(heads["point"]) + '\n</PointData>\n'
           '<Points>\n' + "\n".join(heads["points"]) + '\n</Points>\n'
           '<Cells>\n' + "\n".join(heads["conn"]) + '\n</Cells>\n'
           '</Piece>\n</UnstructuredGrid>\n<AppendedData encoding="raw">\n_')
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        f.write(xml.encode())
        for _, _, a in arrays:
            f.write(np.uint64(a.nbytes).tobytes())
            f.write(a.tobytes())
        f.write(b"\n</AppendedData>\n</VTKFile>\n")
    os.replace(tmp, path)


class PvdSeries:
    """The ``.pvd`` index of a frame series; rewritten (small) after every frame, so it is
    always complete on disk."""

    def __init__(self, path, entries: list | None = None):
        self.path = Path(path)
        self.entries = list(entries or [])     # (t, file name relative to the .pvd)

    def add(self, t: float, name: str) -> None:
        self.entries.append((float(t), str(name)))
        body = "\n".join(f'<DataSet timestep="{t:.9g}" group="" part="0" file={quoteattr(n)}/>'
                         for t, n in self.entries)
        text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0">\n'
                f'<Collection>\n{body}\n</Collection>\n</VTKFile>\n')
        tmp = self.path.with_name(self.path.name + ".part")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, self.path)
