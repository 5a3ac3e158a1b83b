"""One picture from a run's stills: the ``still_tT.png`` files tiled, in time order or in the
order asked for.

Each still already carries its time and colour bar (the renderer draws them), so tiling is
all there is: pick the stills, shrink each by an integer factor (block mean, no resampling
library needed), lay them out row by row on a white sheet, write one PNG.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

STILL = re.compile(r"still_t(\d+(?:\.\d+)?)\.png$")


class MontageError(ValueError):
    """No stills to tile, or a request the run folder cannot meet."""


def stills_in(run_dir: Path) -> dict[float, Path]:
    """The run's stills by time, s."""
    found = {}
    for p in Path(run_dir).glob("still_t*.png"):
        m = STILL.search(p.name)
        if m:
            found[float(m.group(1))] = p
    return dict(sorted(found.items()))


def pick(available: dict[float, Path], times, run_dir) -> list[Path]:
    """The stills at ``times``, in that order (all of them in time order if None); a time
    the run has no still for is an error naming the ones it has."""
    if not available:
        raise MontageError(f"{run_dir}: no still_t*.png (the scene's output.stills)")
    if times is None:
        return list(available.values())
    out = []
    for t in times:
        near = [s for s in available if abs(s - t) < 5e-4]
        if not near:
            have = ", ".join(f"{s:g}" for s in available)
            raise MontageError(f"{run_dir}: no still at t = {t:g} s (stills at {have})")
        out.append(available[near[0]])
    return out


def shrink(img: np.ndarray, factor: int) -> np.ndarray:
    """Block mean over factor x factor pixels (the edge rows that do not fill a block are
    cut)."""
    if factor <= 1:
        return img
    h, w = (img.shape[0] // factor) * factor, (img.shape[1] // factor) * factor
    b = img[:h, :w].astype(np.float64).reshape(h // factor, factor, w // factor, factor, -1)
    return np.round(b.mean(axis=(1, 3))).astype(np.uint8)


def tile(images: list[np.ndarray], columns: int, gap: int = 8) -> np.ndarray:
    """Row-major tiling on white, ``gap`` pixels between and around the tiles; tiles of
    different sizes each take the largest cell."""
    rows = math.ceil(len(images) / columns)
    ch = max(i.shape[0] for i in images)
    cw = max(i.shape[1] for i in images)
    sheet = np.full((gap + rows * (ch + gap), gap + columns * (cw + gap), 3), 255, np.uint8)
    for k, img in enumerate(images):
        r, c = divmod(k, columns)
        y, x = gap + r * (ch + gap), gap + c * (cw + gap)
        sheet[y:y + img.shape[0], x:x + img.shape[1]] = img
    return sheet


def montage(run_dir, out=None, times=None, columns: int = 3, shrink_by: int = 2) -> Path:
    """Tile the run's stills into ``out`` (default ``run_dir/stills.png``); returns the
    path."""
    from .video import load_png, save_png
    if columns < 1 or shrink_by < 1:
        raise MontageError("--columns and --shrink must be at least 1")
    run_dir = Path(run_dir)
    paths = pick(stills_in(run_dir), times, run_dir)
    imgs = []
    for p in paths:
        img = load_png(p)
        if min(img.shape[:2]) < shrink_by:
            raise MontageError(f"--shrink {shrink_by} is larger than {p.name} "
                               f"({img.shape[1]} x {img.shape[0]} px)")
        imgs.append(shrink(img, shrink_by))
    out = Path(out) if out is not None else run_dir / "stills.png"
    save_png(tile(imgs, min(columns, len(imgs))), out)
    return out
