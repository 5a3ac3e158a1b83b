"""Benchmark of taichi_fpm.render.Frame3D.draw: seconds per frame at 1280x720.

Run:  python benchmarks/bench_render3d.py [--frames 5] [--sizes 40000,1000000]
                                          [--png /tmp/render3d_example.png]

A fake 3D dam-break cloud (a collapsing water column on a lattice, values =
speed-like field) in a 4L x L x 3L tank (L = 0.146 m) with one obstacle is
rendered as in production: container edges and back faces, translucent
obstacle, colour bar, title and time.  Particle radius 0.5 dx, dx = 0.00535 m
at 40k particles (dx shrinks with N at the same fluid volume).  Reports the
mean of ``--frames`` frames after one warm-up frame (which also builds the
per-radius stencils), plus PNG encoding and MP4 appending for reference.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from taichi_fpm.render import Camera, Frame3D, VideoWriter, save_png

L = 0.146
TANK = ((0.0, 0.0, 0.0), (4 * L, L, 3 * L))
OBSTACLE = ((2.6 * L, 0.35 * L, 0.0), (2.85 * L, 0.65 * L, 0.35 * L))
DX40K = 0.00535


def dam_break_cloud(n: int, rng: np.random.Generator):
    """~n particles on a lattice under a collapsing free surface h(x); returns x (n, 3), speed (n,), dx."""
    dx = DX40K * (40000.0 / n) ** (1.0 / 3.0)
    H0, Lf = 0.22, 0.30  # column height at the back wall, front position

    def lattice(scale):
        d = dx * scale
        xs = (np.arange(int(Lf / d)) + 0.5) * d
        ys = (np.arange(int(L / d)) + 0.5) * d
        zs = (np.arange(int(H0 / d)) + 0.5) * d
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        h = H0 * (1.0 - 0.75 * gx / Lf) * (1.0 + 0.04 * np.sin(2 * np.pi * gy / L))
        keep = gz < h
        return np.stack([gx[keep], gy[keep], gz[keep]], axis=1), d

    # pick the lattice spacing so that the count is just above n, then trim
    scale = 1.0
    for _ in range(30):
        x, d = lattice(scale)
        if len(x) >= n:
            break
        scale *= 0.99
    x = x[:n] + rng.normal(0.0, 0.03 * d, (n, 3))
    speed = np.sqrt(2 * 9.81 * np.maximum(H0 - x[:, 2], 0.0)) * (0.3 + 0.7 * x[:, 0] / Lf)
    return x, speed, d


def make_frame(radius: float, resolution=(1280, 720), closeup: bool = False) -> Frame3D:
    if closeup:  # the water column fills the view: larger spheres, more fragments
        cam = Camera((0.45, -0.25, 0.32), (0.12, 0.07, 0.08), fov_deg=40.0)
    else:  # the whole tank in view
        cam = Camera.fit(*TANK, view_dir=(0.75, -1.7, 0.9), fov_deg=35.0,
                         aspect=resolution[0] / resolution[1], margin=1.22)
    return Frame3D(cam, resolution=resolution, field_label="speed", unit="m/s", vmin=0.0, vmax=2.0,
                   cmap="turbo", container=TANK, obstacles=[OBSTACLE], particle_radius=radius)


def bench(n: int, frames: int, rng, png=None, closeup: bool = False) -> float:
    x, v, dx = dam_break_cloud(n, rng)
    t0 = time.perf_counter()
    f = make_frame(0.5 * dx, closeup=closeup)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    img = f.draw(x, v, 0.0, title="warm-up")
    t_warm = time.perf_counter() - t0
    ts = []
    for k in range(frames):
        xk = x + np.array([0.0005 * k, 0.0, 0.0])
        t0 = time.perf_counter()
        img = f.draw(xk, v, 0.01 * k, title="Dam break 3D")
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts)
    rpx = f.radius_px(x)
    print(f"{'close-up' if closeup else 'tank':8s} N = {n:8d}  dx = {dx * 1e3:5.2f} mm  radius {rpx.min():4.1f}-{rpx.max():4.1f} px  "
          f"init {t_init:5.3f} s  warm-up {t_warm:5.3f} s  draw: mean {ts.mean():6.3f} s/frame "
          f"(min {ts.min():5.3f}, max {ts.max():5.3f}) over {frames} frames")
    if png:
        t0 = time.perf_counter()
        save_png(img, png)
        print(f"             PNG written to {png} in {time.perf_counter() - t0:5.3f} s")
    return float(ts.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--sizes", default="40000,1000000")
    ap.add_argument("--png", default="/tmp/render3d_example.png", help="example still of the first size")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"Frame3D.draw at 1280x720, tank {4 * L:.3f} x {L:.3f} x {3 * L:.3f} m, {os.cpu_count()} CPUs")
    for k, n in enumerate(int(s) for s in args.sizes.split(",")):
        bench(n, args.frames, rng, png=args.png if k == 0 else None)
    bench(40000, args.frames, rng, closeup=True)

    # MP4 appending for reference (40k frames)
    x, v, dx = dam_break_cloud(40000, rng)
    f = make_frame(0.5 * dx)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with VideoWriter(os.path.join(tmp, "a.mp4"), fps=30) as vw:
            for k in range(10):
                vw.append(f.draw(x + [0.002 * k, 0.0, 0.0], v, 0.01 * k))
        print(f"MP4 (draw + encode) 10 frames: {(time.perf_counter() - t0) / 10:6.3f} s/frame")


if __name__ == "__main__":
    main()
