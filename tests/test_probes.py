"""Particle probes: connected body of water, front, residual height, CSV probe log."""
import csv
import json
import math
import time

import numpy as np
import pytest

from taichi_fpm.runs.probe_log import ProbeWriter, read_probes
from taichi_fpm.runs.probes import (PROBE_MAX_AMPLIFICATION, connected_fluid, front_position,
                                   neighbour_counts, pressure_at, residual_height, runup,
                                   wave_gauge)

DX = 0.0027


def lattice(lo, hi, dx=DX):
    """Fluid lattice half a spacing in from the faces of the box [lo, hi] (as setup/geometry.py)."""
    axes = [np.arange(a + dx / 2, b - dx / 4, dx) for a, b in zip(lo, hi)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([c.ravel() for c in g], axis=1)


def brute_counts(x, r):
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    return (d2 <= r * r).sum(1) - 1


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbour_counts_match_brute_force(dim):
    rng = np.random.default_rng(dim)
    x = rng.random((800, dim)) * (0.1 if dim == 2 else 0.04) - 0.3
    r = 2 * DX
    np.testing.assert_array_equal(neighbour_counts(x, r), brute_counts(x, r))
    for m in (2, 3):
        np.testing.assert_array_equal(neighbour_counts(x, r, subdivision=m), brute_counts(x, r))
    capped = neighbour_counts(x, r, cap=3)
    np.testing.assert_array_equal(capped >= 3, brute_counts(x, r) >= 3)


def test_neighbour_counts_trivial():
    assert neighbour_counts(np.zeros((0, 2)), 1.0).shape == (0,)
    assert neighbour_counts(np.zeros((1, 3)), 1.0).tolist() == [0]


def _block_and_droplets():
    block = lattice((0.0, 0.0), (0.146, 0.292))
    drops = np.array([[0.5, 0.05],                          # lone droplet
                      [0.45, 0.2], [0.45 + DX, 0.2]])       # a pair
    return block, np.vstack([block, drops])


def test_connected_fluid_drops_droplets_keeps_block_corners():
    block, x = _block_and_droplets()
    body = connected_fluid(x, DX)
    nb = len(block)
    assert body[:nb].all()           # every block particle, corners included
    assert not body[nb:].any()       # droplet and pair
    lo, hi = block.min(0), block.max(0)
    for corner in [(lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]), (hi[0], hi[1])]:
        i = np.flatnonzero(np.all(np.isclose(x, corner), axis=1))
        assert i.size == 1 and body[i[0]]


def test_connected_fluid_3d_corners():
    block = lattice((0.0, 0.0, 0.0), (20 * DX, 10 * DX, 15 * DX))
    x = np.vstack([block, [[1.0, 1.0, 1.0]]])
    body = connected_fluid(x, DX)
    assert body[:-1].all() and not body[-1]


def test_connected_fluid_mask_ignores_walls():
    block, x = _block_and_droplets()
    # a wall row under the lone droplet: not fluid, must not make it "connected"
    wall = np.column_stack([0.5 + DX * np.arange(-3, 4), np.full(7, 0.05 - DX)])
    allx = np.vstack([x, wall])
    mask = np.r_[np.ones(len(x), bool), np.zeros(len(wall), bool)]
    body = connected_fluid(allx, DX, mask=mask)
    assert body.shape == (len(allx),)
    assert body[:len(block)].all() and not body[len(block):].any()
    assert connected_fluid(allx, DX)[len(block)]   # without the mask the wall would count


def test_connected_fluid_thin_jet_kept_nan_dropped():
    jet = np.column_stack([0.2 + DX * np.arange(30), np.full(30, DX / 2)])
    x = np.vstack([jet, [[np.nan, 0.0]]])
    body = connected_fluid(x, DX)
    # interior particles have 4 neighbours (two at exactly 2 dx), the two ends only 2
    assert body[1:29].all() and not body[0] and not body[29] and not body[30]


def test_front_position_ignores_droplet():
    block, x = _block_and_droplets()
    front = front_position(x, None, DX)
    assert front == pytest.approx(block[:, 0].max())
    assert abs(front - 0.146) <= DX
    mask = np.ones(len(x), bool)
    assert front_position(x, mask, DX) == front
    assert front_position(x, mask, DX, axis=1) == pytest.approx(block[:, 1].max())
    assert math.isnan(front_position(x, np.zeros(len(x), bool), DX))


def test_residual_height_lattice_column():
    block, x = _block_and_droplets()
    h = residual_height(x, None, DX, wall_x=0.0)
    assert abs(h - 0.292) <= DX
    # a splash droplet above the wall band is not the residual height
    x2 = np.vstack([x, [[DX, 0.5]]])
    assert residual_height(x2, None, DX) == h
    # floor offset, 3D with z up
    col3 = lattice((0.0, 0.0, 0.1), (10 * DX, 5 * DX, 0.1 + 40 * DX))
    h3 = residual_height(col3, np.ones(len(col3), bool), DX, floor=0.1)
    assert abs(h3 - 40 * DX) <= DX
    # nothing next to the wall
    assert math.isnan(residual_height(x, None, DX, wall_x=-1.0))


def test_connected_fluid_fast_50k():
    x = lattice((0.0, 0.0), (224 * DX, 224 * DX))
    rng = np.random.default_rng(0)
    x = x + rng.normal(0.0, 0.1 * DX, x.shape)
    assert len(x) >= 50_000
    connected_fluid(x[:1000], DX)   # warm-up
    best = min(_timed(connected_fluid, x, DX) for _ in range(3))
    assert best < 0.25, f"connected_fluid took {best * 1e3:.0f} ms for {len(x)} particles"


def _timed(f, *a):
    t0 = time.perf_counter()
    f(*a)
    return time.perf_counter() - t0


# -- ProbeWriter ----------------------------------------------------------------------------------
def test_probe_writer_roundtrip(tmp_path):
    path = tmp_path / "out" / "probes.csv"
    with ProbeWriter(path, ["front", "height"]) as w:
        w.write(0.0, front=0.146, height=0.292)
        w.write(0.01, {"front": 0.15})
        # flushed: readable before close
        rows = list(csv.reader(open(path)))
        assert rows[0] == ["t", "front", "height"] and len(rows) == 3
        with pytest.raises(KeyError):
            w.write(0.02, pressure=1.0)
    assert w.closed
    d = read_probes(path)
    assert set(d) == {"t", "front", "height"}
    np.testing.assert_array_equal(d["t"], [0.0, 0.01])
    assert d["front"][1] == 0.15 and math.isnan(d["height"][1])


def test_probe_writer_append_and_truncated_line(tmp_path):
    path = tmp_path / "p.csv"
    with ProbeWriter(path, ["a"]) as w:
        w.write(0.0, a=1.0)
    with ProbeWriter(path, ["a"], append=True) as w:
        w.write(1.0, a=2.0)
    np.testing.assert_array_equal(read_probes(path)["a"], [1.0, 2.0])
    with pytest.raises(ValueError):
        ProbeWriter(path, ["b"], append=True)
    with open(path, "a") as f:          # a run killed mid-row
        f.write("2.0,")
    np.testing.assert_array_equal(read_probes(path)["t"], [0.0, 1.0])
    with ProbeWriter(path, ["b"]) as w:  # no append: overwrite
        w.write(0.5, b=3.0)
    assert read_probes(path)["b"].tolist() == [3.0]
    with pytest.raises(ValueError):
        ProbeWriter(tmp_path / "q.csv", ["t"])


# -- wave gauge and run-up (particle tops: centre + dx/2) ---------------------------------------
def columns(xs, heights, dx=DX, floor=0.0):
    """Fluid columns at centres xs, column i holding round(heights[i] / dx) particles from the
    floor up (centres floor + dx/2, ...): its top (last centre + dx/2) is a multiple of dx."""
    pts = []
    for xc, h in zip(xs, heights):
        n = int(round(h / dx))
        pts.append(np.column_stack([np.full(n, xc), floor + dx / 2 + dx * np.arange(n)]))
    return np.vstack(pts)


def test_wave_gauge_flat_water_reads_depth():
    h = 40 * DX
    x = lattice((0.0, 0.0), (0.3, h))
    fluid = np.ones(len(x), bool)
    # on the lattice (centres dx/2 in from the faces) the top particle's top is exactly h
    for g in (0.05, 0.05 + DX / 2, 0.1234, 0.3 - DX / 2):
        assert wave_gauge(x, fluid, g, DX) == pytest.approx(h, abs=1e-12)
    # floor offset, and None = all fluid
    x2 = x + [0.0, 0.2]
    assert wave_gauge(x2, None, 0.1, DX, floor=0.2) == pytest.approx(h, abs=1e-12)
    # disordered particles: within dx/2 (+ the jitter)
    rng = np.random.default_rng(0)
    xj = x + rng.normal(0.0, 0.05 * DX, x.shape)
    assert abs(wave_gauge(xj, fluid, 0.15, DX) - h) <= 0.5 * DX + 0.25 * DX


def test_wave_gauge_sloped_surface():
    slope = 0.1
    xs = DX / 2 + DX * np.arange(110)
    hs = 0.05 + slope * xs
    x = columns(xs, hs)
    for g in (0.06, 0.1, 0.2001, 0.25):
        h = wave_gauge(x, None, g, DX)
        # columns are rounded to whole particles (dx/2) and the band's highest column is on
        # its up-slope side (slope * half_width, half_width = 0.75 dx)
        assert abs(h - (0.05 + slope * g)) <= 0.5 * DX + slope * 0.75 * DX + 1e-12
    # a wider band reads the up-slope edge
    wide = wave_gauge(x, None, 0.1, DX, half_width=10 * DX)
    assert wide == pytest.approx(wave_gauge(x, None, 0.1 + 10 * DX, DX, half_width=0.5 * DX))


def test_wave_gauge_ignores_droplets_walls_and_reads_nan_when_empty():
    h = 30 * DX
    x = lattice((0.0, 0.0), (0.2, h))
    g = x[100, 0]
    ref = wave_gauge(x, None, g, DX)
    drops = np.array([[g, h + 6 * DX],                           # lone droplet above the gauge
                      [g + DX / 2, h + 12 * DX], [g - DX / 2, h + 12.5 * DX]])   # a pair
    wall = np.column_stack([np.full(10, g), h + 20 * DX + DX * np.arange(10)])  # non-fluid
    allx = np.vstack([x, drops, wall])
    fluid = np.r_[np.ones(len(x) + len(drops), bool), np.zeros(len(wall), bool)]
    assert wave_gauge(allx, fluid, g, DX) == ref
    assert wave_gauge(allx, None, g, DX) > h + 20 * DX          # without the mask: the "wall"
    assert math.isnan(wave_gauge(x, None, 0.5, DX))             # no water at the gauge
    assert math.isnan(wave_gauge(x, np.zeros(len(x), bool), g, DX))
    assert math.isnan(wave_gauge(np.zeros((0, 2)), None, 0.0, DX))
    assert math.isnan(wave_gauge(drops, None, g, DX))           # only droplets


def test_wave_gauge_3d_line_and_point():
    h = 12 * DX
    x = lattice((0.0, 0.0, 0.0), (30 * DX, 10 * DX, h))
    # a bump in one corner raises the line gauge across the width but not a point elsewhere
    bump = lattice((10 * DX, 0.0, h), (13 * DX, 3 * DX, h + 4 * DX))
    x = np.vstack([x, bump])
    g = 11.5 * DX
    assert wave_gauge(x, None, g, DX) == pytest.approx(h + 4 * DX, abs=1e-12)
    assert wave_gauge(x, None, (g, 8.5 * DX), DX, axis=(0, 1)) == pytest.approx(h, abs=1e-12)
    assert wave_gauge(x, None, (g, 1.5 * DX), DX, axis=(0, 1)) == pytest.approx(h + 4 * DX,
                                                                               abs=1e-12)
    with pytest.raises(ValueError):
        wave_gauge(x, None, (g, 1.0), DX, axis=0)


def wedge(wall_x, depth, rise, length, side):
    """Still water of ``depth`` rising linearly to depth + rise at a wall over ``length``."""
    n = int(round(0.4 / DX))
    d = DX / 2 + DX * np.arange(n)                 # distance of the column centre from the wall
    hs = depth + rise * np.clip(1.0 - d / length, 0.0, None)
    return columns(wall_x - side * d, hs)


@pytest.mark.parametrize("side", [+1, -1])
def test_runup_wedge_against_wall(side):
    wall_x, depth, rise = 0.5, 0.15, 0.06
    x = wedge(wall_x, depth, rise, 0.1, side)
    top_col = np.round((depth + rise * (1 - DX / 2 / 0.1)) / DX) * DX   # column next to wall
    r = runup(x, None, wall_x, DX, side=side)
    assert r == pytest.approx(top_col, abs=1e-12)
    assert abs(r - (depth + rise)) <= DX
    # floor offset; relative run-up R = runup - depth
    xf = x + [0.0, 0.3]
    assert runup(xf, None, wall_x, DX, side=side, floor=0.3) == pytest.approx(r, abs=1e-12)
    # a droplet splashed high against the wall is not the run-up; water far away ignored
    drop = np.array([[wall_x - side * DX / 2, depth + rise + 10 * DX]])
    assert runup(np.vstack([x, drop]), None, wall_x, DX, side=side) == r
    # the wrong side / no water at the wall: NaN
    assert math.isnan(runup(x, None, wall_x - side * 0.5, DX, side=-side))
    assert math.isnan(runup(x, None, wall_x + side * 0.1, DX, side=side))
    assert math.isnan(runup(x, np.zeros(len(x), bool), wall_x, DX, side=side))
    with pytest.raises(ValueError):
        runup(x, None, wall_x, DX, side=0)


def test_runup_thin_sheet_reads_one_spacing_short():
    """A single-file sheet climbing the wall loses its tip to the connectivity test."""
    wall_x = 0.3
    x = lattice((0.0, 0.0), (wall_x, 0.1))
    sheet = np.column_stack([np.full(10, wall_x - DX / 2), 0.1 + DX / 2 + DX * np.arange(10)])
    r = runup(np.vstack([x, sheet]), None, wall_x, DX)
    assert r == pytest.approx(0.1 + 9 * DX, abs=1e-12)


def test_interval_pressures_weigh_steps_by_dt_and_skip_dry_ones():
    from taichi_fpm.runs.probes import IntervalPressures
    acc = IntervalPressures(2)
    row0 = acc.take([5.0, 7.0])                     # no steps: the instant's values
    assert row0 == {"p_0_mean": 5.0, "p_0_max": 5.0, "p_1_mean": 7.0, "p_1_max": 7.0}
    acc.add([100.0, float("nan")], 0.001)           # point 1 dry in this step
    acc.add([400.0, 2.0], 0.003)
    kept = IntervalPressures(2, json.loads(json.dumps(acc.state())))   # a checkpoint
    acc.add([10.0, 4.0], 0.001)
    kept.add([10.0, 4.0], 0.001)
    row = acc.take([10.0, 4.0])
    assert row == kept.take([10.0, 4.0])
    assert row["p_0_mean"] == pytest.approx((0.1 + 1.2 + 0.01) / 0.005)
    assert row["p_0_max"] == 400.0
    assert row["p_1_mean"] == pytest.approx((0.006 + 0.004) / 0.004) and row["p_1_max"] == 4.0
    acc.add([float("nan"), float("nan")], 0.001)    # a new interval, dry throughout
    assert all(np.isnan(v) for v in acc.take([0.0, 0.0]).values())


# -- pressure points ---------------------------------------------------------------------------
def _wall_lattice(dim, dx, depth, width):
    """Fluid on the lattice dx/2 from a wall at x = 0 (and from the floor), and wall points on
    the wall every dx below ``depth`` (the dry ones above are not data)."""
    fluid = lattice([0.0] * dim, [width] * (dim - 1) + [depth], dx)
    wx = [np.zeros(1)] + [np.arange(dx / 2, width, dx)] * (dim - 2) + [np.arange(0, depth, dx)]
    wall = np.stack(np.meshgrid(*wx, indexing="ij"), -1).reshape(-1, dim)
    return np.concatenate([fluid, wall])


@pytest.mark.parametrize("dim, ratio", [(2, 3.0), (3, 2.5)])
def test_pressure_point_exact_under_the_surface_and_bounded_above_it(dim, ratio):
    """A wall probe swept up through a flat surface: hydrostatic p is read exactly (to
    rounding) up to the top row of points; above it, where a fit extrapolates the water below,
    a reading is NaN or at most PROBE_MAX_AMPLIFICATION times the largest |p| it reads."""
    dx, depth = 0.01, 0.1
    h0 = ratio * dx
    x = _wall_lattice(dim, dx, depth, 0.1)
    p = 1000.0 * 9.81 * (depth - x[:, -1])
    top = x[:, -1].max()
    centre = [0.0] + [0.05] * (dim - 2)
    for z in np.linspace(top - 2 * h0, top, 17):
        c = np.array(centre + [z])
        exact = 1000.0 * 9.81 * (depth - z)
        assert pressure_at(x, p, None, c, h0) == pytest.approx(exact, rel=1e-9, abs=1e-6)
    for z in np.linspace(top, top + h0, 17)[1:]:
        c = np.array(centre + [z])
        near = ((x - c) ** 2).sum(1) < h0 * h0
        v = pressure_at(x, p, None, c, h0)
        assert math.isnan(v) or near.sum() >= dim + 1 and \
            abs(v) <= PROBE_MAX_AMPLIFICATION * np.abs(p[near]).max() * (1 + 1e-12)


def test_pressure_point_does_not_extrapolate_three_points_below_it():
    """Sloshing A at t = 8.3435 s (the points within h0 of O, relative to it): a wet wall point
    and two surface points 4-6 mm below O.  Their linear fit amplifies 271 times and read
    121 kPa from data of 0-1.8 kPa: no fit within the bound, so no reading."""
    r = np.array([[0.0, -0.00573170731707315],
                  [0.0030167058228247, -0.00498436897441873],
                  [0.0058721507299761, -0.00419444106777997]])
    p = np.array([1814.1108520427808, 0.0, 0.0])
    assert math.isnan(pressure_at(r, p, None, np.zeros(2), 0.00732))
