"""Benchmark of taichi_fpm.render.Frame2D.draw: ms per frame at 1280x720.

Run:  python benchmarks/bench_render.py [--frames 30] [--resolution 1280x720]

A fake dam-break column (regular lattice with jitter, values = speed-like
field) is rendered with container walls and colour bar, as in production.
Also times PNG encoding and MP4 appending for reference.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from taichi_fpm.render import Frame2D, VideoWriter, save_png


def _particles(n: int, rng: np.random.Generator):
    # water column of aspect 2:1 (height:width) in a 3.2 m x 1.2 m tank
    w = 0.6
    h = 1.2 * 0.8
    d = np.sqrt(w * h / n)
    nx, ny = max(1, int(round(w / d))), max(1, int(round(h / d)))
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * d, (np.arange(ny) + 0.5) * d, indexing="ij")
    x = np.stack([gx.ravel(), gy.ravel()], axis=1)[:n]
    x = x + rng.normal(0.0, 0.05 * d, x.shape)
    v = np.hypot(x[:, 0], 1.2 - x[:, 1])
    return x, v, d


def bench(n: int, frames: int, resolution, rng, view=((-0.05, -0.05), (3.25, 1.25)), tag="tank") -> float:
    x, v, d = _particles(n, rng)
    wall = 0.03
    solids = [((-wall, -wall), (3.2 + wall, 0.0)), ((-wall, 0.0), (0.0, 1.2)), ((3.2, 0.0), (3.2 + wall, 1.2))]
    f = Frame2D(view[0], view[1], resolution=resolution, field_label="speed", unit="m/s",
                vmin=0.0, vmax=float(v.max()), solids=solids, particle_diameter=d)
    f.draw(x, v, 0.0, title="warm-up")
    ts = []
    for k in range(frames):
        xk = x + 0.001 * k
        t0 = time.perf_counter()
        f.draw(xk, v, 0.01 * k, title="Dam break")
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts) * 1e3
    print(f"{tag:5s} N = {n:6d}  disc = {f._stamp.size:3d} px  draw: median {np.median(ts):6.1f} ms/frame"
          f"  (min {ts.min():5.1f}, max {ts.max():5.1f}) over {frames} frames")
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--resolution", default="1280x720")
    ap.add_argument("--sizes", default="10000,50000")
    args = ap.parse_args()
    res = tuple(int(s) for s in args.resolution.lower().split("x"))
    rng = np.random.default_rng(1)
    print(f"Frame2D.draw at {res[0]}x{res[1]}")
    for n in (int(s) for s in args.sizes.split(",")):
        bench(n, args.frames, res, rng)
    # zoomed on the column: much larger discs (worst case for the splatting)
    for n in (int(s) for s in args.sizes.split(",")):
        bench(n, args.frames, res, rng, view=((-0.05, -0.05), (1.25, 1.0)), tag="zoom")

    # output costs, for reference
    x, v, d = _particles(10000, rng)
    f = Frame2D((0, 0), (3.2, 1.2), resolution=res, particle_diameter=d, vmax=float(v.max()))
    img = f.draw(x, v, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        save_png(img, os.path.join(tmp, "a.png"))
        t_png = (time.perf_counter() - t0) * 1e3
        with VideoWriter(os.path.join(tmp, "a.mp4"), fps=30) as vw:
            vw.append(img)
            t0 = time.perf_counter()
            for _ in range(10):
                vw.append(img)
            t_mp4 = (time.perf_counter() - t0) * 1e2
    print(f"save_png: {t_png:.1f} ms/frame   VideoWriter.append: {t_mp4:.1f} ms/frame (async ffmpeg)")


if __name__ == "__main__":
    main()
