"""Initial particles (numpy only, no Taichi): fluid lattice, wall particles and normals, dummies."""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from taichi_fpm.constants import DUMMY, FLUID, WALL
from taichi_fpm.setup.geometry import Geometry, build_particles, dummy_layer_count
from taichi_fpm.scene import load_scene, parse_scene

ROOT = Path(__file__).resolve().parents[1]
S2, S3 = 1 / math.sqrt(2), 1 / math.sqrt(3)


def scene(dim=2, lower=None, upper=None, blocks=None, obstacles=(), dx=0.05, ratio=3.0,
          open_top=True, layers=0):
    lower = lower or [0.0] * dim
    upper = upper or ([1.0, 0.6] if dim == 2 else [0.4, 0.3, 0.3])
    if blocks is None:
        top = list(upper)
        top[-1] = round(0.6 * upper[-1], 12)
        blocks = [(lower, top)]
    d = {"name": "g", "dimension": dim,
         "container": {"lower": list(lower), "upper": list(upper), "open_top": open_top},
         "fluid_blocks": [{"lower": list(a), "upper": list(b)} for a, b in blocks],
         "obstacles": [{"lower": list(a), "upper": list(b)} for a, b in obstacles],
         "discretisation": {"dx": dx, "support_ratio": ratio, "dummy_layers": layers}}
    return parse_scene(d, "test")


def parts(p, k):
    m = p.kind == k
    return p.x[m], p.normal[m]


def min_dist(q, pts, chunk=2048):
    """Distance from each point of q to its nearest point of pts (brute force, chunked)."""
    out = np.empty(len(q))
    for i in range(0, len(q), chunk):
        d = np.linalg.norm(q[i:i + chunk, None, :] - pts[None, :, :], axis=2)
        out[i:i + chunk] = d.min(axis=1)
    return out


def lattice_count(lo, hi, dx):
    return math.prod(max(int(round((b - a) / dx)), 1) for a, b in zip(lo, hi))


def lattice(lo, hi, dx):
    axes = []
    for a, b in zip(lo, hi):
        n = max(int(round((b - a) / dx)), 1)
        axes.append(a + (np.arange(n) + 0.5) * (b - a) / n)
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


# A family of scenes on which every invariant is checked.
OBST_2D = [([0.4, 0.0], [0.6, 0.2])]            # on the floor, lattice-aligned
OBST_2D_FREE = [([0.3, 0.1], [0.5, 0.2])]       # floating in the water
OBST_3D = [([0.15, 0.0, 0.0], [0.25, 0.3, 0.1])]  # barrier: floor and both side walls
CASES = {
    "2d_open": lambda: scene(2),
    "2d_closed": lambda: scene(2, open_top=False),
    "2d_offset_origin": lambda: scene(2, lower=[-0.3, 0.1], upper=[0.4, 0.6], dx=0.025),
    "2d_floor_obstacle": lambda: scene(2, obstacles=OBST_2D),
    "2d_floating_obstacle": lambda: scene(2, obstacles=OBST_2D_FREE, open_top=False),
    "2d_unaligned_dx": lambda: scene(2, dx=0.0497, ratio=3.3),
    "2d_ratio2": lambda: scene(2, dx=0.04976, ratio=2.0),
    "2d_explicit_layers": lambda: scene(2, layers=5),
    "3d_open": lambda: scene(3),
    "3d_closed": lambda: scene(3, open_top=False),
    "3d_barrier": lambda: scene(3, obstacles=OBST_3D),
}


# Fluid lattice points within half a spacing of an obstacle, counted by hand (dx = 0.05):
# floor obstacle x 0.4-0.6, y < 0.2: 4 columns (x = 0.425 ... 0.575) x 4 rows (y = 0.026 ...
# 0.180, the block's spacing 0.0514); floating x 0.3-0.5, y 0.1-0.2: 4 columns x 3 rows (the
# row at y = 0.077 lies 0.023 below it, less than half a spacing); 3D barrier x 0.15-0.25,
# full width, z < 0.1: 2 columns x 6 x 3 rows (z = 0.0225, 0.0675, 0.1125; spacing 0.045).
REMOVED = {"2d_floor_obstacle": 16, "2d_floating_obstacle": 12, "3d_barrier": 36}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    s = CASES[request.param]()
    s.name = request.param
    return s, build_particles(s), Geometry(s)


# ----------------------------------------------------------------------------- counts
def test_order_and_counts(case):
    s, p, g = case
    assert p.x.shape == (p.n, s.dimension) and p.normal.shape == p.x.shape
    assert p.count(FLUID) + p.count(WALL) + p.count(DUMMY) == p.n
    # ordered fluid, wall, dummy
    assert np.all(np.diff(p.kind) >= 0)
    assert p.count(WALL) > 0 and p.count(DUMMY) > 0
    # fluid = lattice count of the blocks minus what lies in obstacles
    total = sum(lattice_count(b.lower, b.upper, s.discretisation.dx) for b in s.fluid_blocks)
    assert p.count(FLUID) == total - p.removed_in_obstacles
    assert p.removed_in_obstacles == REMOVED.get(s.name, 0)


def test_fluid_count_no_obstacle():
    s = scene(2, dx=0.05)
    p = build_particles(s)
    assert p.count(FLUID) == 20 * 7 and p.removed_in_obstacles == 0  # 1.0 x 0.36 at 0.05


def test_fluid_seeded_in_obstacle_removed_and_counted():
    s = scene(2, obstacles=OBST_2D)                 # block 1.0 x 0.36 covers the 0.2 x 0.2 box
    p = build_particles(s)
    assert p.removed_in_obstacles == 4 * 4
    assert p.count(FLUID) == 20 * 7 - 16
    f, _ = parts(p, FLUID)
    lo, hi = map(np.array, OBST_2D[0])
    assert not np.any(np.all((f > lo) & (f < hi), axis=1))
    # the removed ones are exactly the lattice points inside the obstacle
    lat = lattice(s.fluid_blocks[0].lower, s.fluid_blocks[0].upper, 0.05)
    inside = np.all((lat > lo) & (lat < hi), axis=1)
    assert np.count_nonzero(inside) == p.removed_in_obstacles


def test_fluid_seeded_in_obstacle_3d():
    s = scene(3, obstacles=OBST_3D, dx=0.025)
    p = build_particles(s)
    # barrier 0.1 x 0.3 x 0.1 at dx 0.025 holds 4 x 12 x 4 lattice points of the block
    assert p.removed_in_obstacles == 4 * 12 * 4
    assert p.count(FLUID) == 16 * 12 * 7 - 4 * 12 * 4


def test_fluid_near_unaligned_obstacle_keeps_clearance():
    # obstacle faces between lattice planes: everything within dx/2 of it goes too
    s = scene(2, obstacles=[([0.41, 0.0], [0.59, 0.21])])
    p = build_particles(s)
    f, _ = parts(p, FLUID)
    lo, hi = np.array([0.41, 0.0]), np.array([0.59, 0.21])
    d = Geometry.box_distance(f, lo, hi)
    assert d.min() >= 0.5 * 0.05 - 1e-12
    lat = lattice([0.0, 0.0], [1.0, 0.36], 0.05)
    assert p.removed_in_obstacles == np.count_nonzero(
        Geometry.box_distance(lat, lo, hi) < 0.5 * 0.05 - 1e-9)


# ----------------------------------------------------------------------------- fluid
def test_fluid_inside_domain_and_clear_of_walls(case):
    s, p, g = case
    dx = s.discretisation.dx
    f, _ = parts(p, FLUID)
    w, _ = parts(p, WALL)
    sd = g.signed_distance(f)
    assert np.all(sd > 0)
    # lattice-aligned cases: exactly half a spacing from the walls; unaligned: a spacing of
    # extent/round(extent/dx) can be a little under dx
    step = min((b - a) / max(round((b - a) / dx), 1)
               for blk in s.fluid_blocks for a, b in zip(blk.lower, blk.upper))
    clearance = 0.5 * min(dx, step) * (1 - 1e-9)
    assert sd.min() >= clearance
    assert min_dist(f, w).min() >= clearance


def test_fluid_lattice_spacing():
    s = scene(2, blocks=[([0.0, 0.0], [1.0, 0.35])])
    f, _ = parts(build_particles(s), FLUID)
    assert np.allclose(np.unique(f[:, 0]), 0.025 + 0.05 * np.arange(20))
    assert np.allclose(np.unique(f[:, 1]), 0.025 + 0.05 * np.arange(7))


# ----------------------------------------------------------------------------- walls
def test_walls_on_surface_with_unit_normals(case):
    s, p, g = case
    w, n = parts(p, WALL)
    assert np.all(np.abs(g.signed_distance(w)) < 1e-9)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # normals of fluid and dummies are zero
    assert not np.any(p.normal[p.kind != WALL])
    # the normal points from fluid into the wall: just behind it is solid, just in front fluid
    eps = 1e-3 * s.discretisation.dx
    assert np.all(g.signed_distance(w + eps * n) < 0)
    assert np.all(g.signed_distance(w - eps * n) > 0)


def test_wall_spacing_about_dx(case):
    s, p, g = case
    dx = s.discretisation.dx
    w, _ = parts(p, WALL)
    nn = np.linalg.norm(w[:, None] - w[None], axis=2)
    np.fill_diagonal(nn, np.inf)
    near = nn.min(axis=1)
    assert near.min() > 0.5 * dx and near.max() < 1.5 * dx


def test_no_duplicated_points(case):
    s, p, g = case
    dx = s.discretisation.dx
    key = np.round(p.x / (1e-6 * dx)).astype(np.int64)
    assert len(np.unique(key, axis=0)) == p.n
    # and nothing closer than a fraction of dx to anything else
    if p.n < 6000:
        nn = np.linalg.norm(p.x[:, None] - p.x[None], axis=2)
        np.fill_diagonal(nn, np.inf)
        assert nn.min() > 0.4 * dx


def _container_normal(x, g, tol):
    """Normalised mean of the container faces a point lies on (open top has no face)."""
    n = np.zeros_like(x)
    n -= np.abs(x - g.lo) < tol
    top = np.abs(x - g.hi) < tol
    if g.open_top:
        top[:, -1] = False
    n += top
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("name", ["2d_open", "2d_closed", "2d_offset_origin", "2d_unaligned_dx",
                                  "3d_open", "3d_closed"])
def test_container_normals_faces_edges_corners(name):
    s = CASES[name]()
    p, g = build_particles(s), Geometry(s)
    w, n = parts(p, WALL)
    assert np.allclose(n, _container_normal(w, g, 1e-9), atol=1e-12)


def test_2d_corner_normals():
    p = build_particles(scene(2, open_top=False))
    w, n = parts(p, WALL)

    def at(x, y):
        i = np.flatnonzero(np.all(np.abs(w - [x, y]) < 1e-12, axis=1))
        assert len(i) == 1, (x, y)
        return n[i[0]]

    assert np.allclose(at(0.0, 0.0), [-S2, -S2])
    assert np.allclose(at(1.0, 0.0), [S2, -S2])
    assert np.allclose(at(0.0, 0.6), [-S2, S2])
    assert np.allclose(at(1.0, 0.6), [S2, S2])
    assert np.allclose(at(0.5, 0.0), [0, -1]) and np.allclose(at(0.0, 0.3), [-1, 0])
    assert np.allclose(at(0.5, 0.6), [0, 1]) and np.allclose(at(1.0, 0.3), [1, 0])
    # open top: the side walls end in plain side normals, no wall across the top
    w, n = parts(build_particles(scene(2)), WALL)
    top = np.abs(w[:, 1] - 0.6) < 1e-12
    assert sorted(w[top, 0]) == [0.0, 1.0]
    assert np.allclose(n[top & (w[:, 0] == 0)], [-1, 0])


def test_3d_corner_and_edge_normals():
    s = scene(3, open_top=False)
    w, n = parts(build_particles(s), WALL)
    lo, hi = np.zeros(3), np.array(s.container.upper)
    for signs in np.array(np.meshgrid(*[[-1, 1]] * 3, indexing="ij")).reshape(3, -1).T:
        corner = np.where(signs > 0, hi, lo)
        i = np.flatnonzero(np.all(np.abs(w - corner) < 1e-12, axis=1))
        assert len(i) == 1
        assert np.allclose(n[i[0]], signs * S3)
    # an edge point (bottom front edge, mid x): (0, -1, -1)/sqrt 2
    i = np.flatnonzero(np.all(np.abs(w - [0.2, 0.0, 0.0]) < 1e-12, axis=1))
    assert len(i) == 1 and np.allclose(n[i[0]], [0, -S2, -S2])
    # open top: top corners are vertical edges, (+-1, +-1, 0)/sqrt 2
    w, n = parts(build_particles(scene(3)), WALL)
    i = np.flatnonzero(np.all(np.abs(w - [0.0, 0.3, 0.3]) < 1e-12, axis=1))
    assert len(i) == 1 and np.allclose(n[i[0]], [-S2, S2, 0])


def test_obstacle_on_floor_walls_and_normals():
    p = build_particles(scene(2, obstacles=OBST_2D))
    w, n = parts(p, WALL)
    (x0, y0), (x1, y1) = OBST_2D[0]

    def at(x, y):
        i = np.flatnonzero(np.all(np.abs(w - [x, y]) < 1e-12, axis=1))
        assert len(i) == 1, (x, y)
        return n[i[0]]

    # no wall particle on the contact face / the floor under the obstacle
    under = (np.abs(w[:, 1]) < 1e-12) & (w[:, 0] > x0 + 1e-9) & (w[:, 0] < x1 - 1e-9)
    assert not np.any(under)
    # exposed faces: top points down into the box, sides point into the box
    assert np.allclose(at(0.5, y1), [0, -1])
    assert np.allclose(at(x0, 0.1), [1, 0]) and np.allclose(at(x1, 0.1), [-1, 0])
    # convex top corners and concave feet: normalised mean of the two wetted faces
    assert np.allclose(at(x0, y1), [S2, -S2]) and np.allclose(at(x1, y1), [-S2, -S2])
    assert np.allclose(at(x0, 0.0), [S2, -S2]) and np.allclose(at(x1, 0.0), [-S2, -S2])
    # every point of the exposed faces is there, at spacing dx
    for y in np.arange(0.0, y1 + 1e-9, 0.05):
        at(x0, y), at(x1, y)
    for x in np.arange(x0, x1 + 1e-9, 0.05):
        at(x, y1)
    # and the floor next to the obstacle still has its own points
    assert np.allclose(at(0.35, 0.0), [0, -1]) and np.allclose(at(0.65, 0.0), [0, -1])
    # the contact plane itself is solid inside: dummies there, so the kernel sum has no hole
    d, _ = parts(p, DUMMY)
    for x in (0.45, 0.5, 0.55):
        assert np.any(np.all(np.abs(d - [x, 0.0]) < 1e-12, axis=1)), x
    assert not np.any(np.all(np.abs(d - [x0, 0.0]) < 1e-12, axis=1))  # the foot is a wall


def test_floating_obstacle_has_all_faces():
    (x0, y0), (x1, y1) = OBST_2D_FREE[0]
    w, n = parts(build_particles(scene(2, obstacles=OBST_2D_FREE)), WALL)
    on = np.abs(Geometry.box_distance(w, np.array([x0, y0]), np.array([x1, y1]))) < 1e-12
    # perimeter 0.6 at dx 0.05 -> 12 points
    assert np.count_nonzero(on) == 12
    bottom = on & (np.abs(w[:, 1] - y0) < 1e-12) & (w[:, 0] > x0) & (w[:, 0] < x1)
    assert np.allclose(n[bottom], [0, 1])


def test_3d_barrier_touching_floor_and_side_walls():
    s = scene(3, obstacles=OBST_3D)
    p = build_particles(s)
    w, n = parts(p, WALL)
    (x0, y0, z0), (x1, y1, z1) = OBST_3D[0]
    tol = 1e-9
    inside_x = (w[:, 0] > x0 + tol) & (w[:, 0] < x1 - tol)
    # nothing on the floor or the side walls where the barrier sits against them
    assert not np.any(inside_x & (w[:, 2] < z1 - tol))
    # its top face is there with normal -z, its upstream face with +x
    top = inside_x & (np.abs(w[:, 2] - z1) < tol) & (w[:, 1] > tol) & (w[:, 1] < y1 - tol)
    assert np.any(top) and np.allclose(n[top], [0, 0, -1])
    face = (np.abs(w[:, 0] - x0) < tol) & (w[:, 2] > tol) & (w[:, 2] < z1 - tol) & \
        (w[:, 1] > tol) & (w[:, 1] < y1 - tol)
    assert np.any(face) and np.allclose(n[face], [1, 0, 0])
    # where the barrier's top edge meets a side wall: (0, -1, -1)/sqrt 2 (side wall y = 0)
    i = np.flatnonzero(np.all(np.abs(w - [0.2, 0.0, z1]) < 1e-12, axis=1))
    assert len(i) == 1 and np.allclose(n[i[0]], [0, -S2, -S2])
    # the foot of the upstream face on the floor at a side wall: a concave corner
    i = np.flatnonzero(np.all(np.abs(w - [x0, 0.0, 0.0]) < 1e-12, axis=1))
    assert len(i) == 1 and np.allclose(n[i[0]], np.array([1, -1, -1]) * S3)


# ----------------------------------------------------------------------------- dummies
def test_dummies_only_behind_walls(case):
    s, p, g = case
    dx = s.discretisation.dx
    d, _ = parts(p, DUMMY)
    sd = g.signed_distance(d)
    # never in the fluid domain: at least dx/2 into the solid, or on a contact plane where an
    # obstacle touches a wall (solid on every side: no fluid anywhere around it)
    contact = np.abs(sd) < 1e-9
    assert np.all((sd < -0.5 * dx + 1e-9 * dx) | contact)
    eps = 1e-3 * dx
    for c in itertools.product((-1.0, 0.0, 1.0), repeat=s.dimension):
        assert np.all(g.signed_distance(d[contact] + eps * np.array(c)) <= 1e-12)
    if not g.obstacles:
        assert not np.any(contact)
    assert np.all(-sd <= dummy_layer_count(s) * dx * (1 + 1e-6))  # no deeper than the layers
    if g.open_top:                                       # none above an open top
        assert np.all(d[:, -1] <= g.hi[-1] + 1e-5 * dx)
    else:
        assert np.any(d[:, -1] > g.hi[-1])


def test_dummies_reach_depth_h0_behind_every_wall(case):
    s, p, g = case
    dx, h0 = s.discretisation.dx, s.h0
    layers = dummy_layer_count(s)
    assert layers * dx >= h0 - 1e-12
    d, _ = parts(p, DUMMY)
    w, n = parts(p, WALL)
    flat = np.isclose(np.abs(n).max(axis=1), 1.0)
    for k in range(1, layers + 1):
        q = w[flat] + k * dx * n[flat]
        solid = np.all(q > g.lo, axis=1) & np.all(q < g.hi, axis=1)  # inside an obstacle
        room = np.ones(len(q), bool)
        for lo, hi in g.obstacles:   # an obstacle is only as deep as it is thick
            inb = np.all(q > lo, axis=1) & np.all(q < hi, axis=1)
            room &= ~solid | inb
        miss = min_dist(q[room], d) >= 0.5 * dx
        assert not np.any(miss), (k, q[room][miss][:3])
    # behind each container face the deepest dummy is at least h0 deep
    for axis in range(s.dimension):
        assert (g.lo[axis] - d[:, axis]).max() >= h0 - 1e-9 * dx
        if axis < s.dimension - 1 or not g.open_top:
            assert (d[:, axis] - g.hi[axis]).max() >= h0 - 1e-9 * dx


def test_dummy_depth_for_many_spacings():
    # the outermost dummy layer must survive floating-point round-off for any dx
    for dx in np.linspace(0.02, 0.05, 25):
        for ratio in (2.0, 3.0, 3.3):
            s = scene(2, lower=[0.1, -0.3], upper=[1.0, 0.6],
                      blocks=[([0.1, -0.3], [1.0, 0.3])], dx=float(dx), ratio=ratio)
            d, _ = parts(build_particles(s), DUMMY)
            depth = (np.array(s.container.lower) - d).max(axis=0)
            assert depth.min() >= s.h0 - 1e-9 * dx, (dx, ratio, depth / dx)
            assert (d[:, 0] - 1.0).max() >= s.h0 - 1e-9 * dx


def test_dummy_layers_setting():
    s = scene(2, layers=5)
    assert dummy_layer_count(s) == 5
    d, _ = parts(build_particles(s), DUMMY)
    assert (-d[:, 1]).max() == pytest.approx(5 * 0.05, rel=1e-6)
    assert dummy_layer_count(scene(2, ratio=3.3)) == 4


# ----------------------------------------------------------------------------- geometry
def test_signed_distance_values():
    s = scene(2, obstacles=OBST_2D_FREE, open_top=True)
    g = Geometry(s)
    x = np.array([[0.1, 0.3], [-0.1, 0.3], [0.5, 5.0], [0.5, 0.05], [0.4, 0.15], [0.55, 0.25],
                  [0.95, 0.58]])
    sd = g.signed_distance(x)
    assert np.allclose(sd, [0.1, -0.1, 0.5, 0.05, -0.05, math.hypot(0.05, 0.05), 0.05])
    assert np.allclose(Geometry.box_distance(np.array([[0.0, 0.0]]), np.array([1.0, 1.0]),
                                             np.array([2.0, 3.0])), math.sqrt(2))


# ----------------------------------------------------------------------------- shipped
@pytest.mark.parametrize("f", sorted((ROOT / "scenes").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenes_build(f):
    s = load_scene(f)
    if s.dimension == 3 and s.discretisation.dx < 0.008:
        pytest.skip("large 3D scene")
    p, g = build_particles(s), Geometry(s)
    fl, _ = parts(p, FLUID)
    w, n = parts(p, WALL)
    d, _ = parts(p, DUMMY)
    total = sum(lattice_count(b.lower, b.upper, s.discretisation.dx) for b in s.fluid_blocks)
    assert p.count(FLUID) == total - p.removed_in_obstacles
    assert np.all(g.signed_distance(fl) > 0)
    assert np.all(np.abs(g.signed_distance(w)) < 1e-9)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # never inside the fluid; dummies on the contact plane under an obstacle that stands on
    # the floor lie on the solid's boundary (distance exactly 0), so <= 0, not < 0
    assert np.all(g.signed_distance(d) <= 0.0)


def test_dam_break_particle_count():
    s = load_scene(ROOT / "scenes" / "dam_break_2d.yaml")
    p = build_particles(s)
    # 0.146 x 0.292 at dx 0.0027: 54 x 108 (the paper reports 5,896 at "dx ~ 2.7 mm")
    assert p.count(FLUID) == 54 * 108
