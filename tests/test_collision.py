"""The pair collision guard (PointCloud.collide) next to walls, where its answer is exact.

A particle pinned in the corner of a unit box (dx/2 from both walls, at rest) and a partner
on the floor 0.4 dx from it, coming at 2 m/s.  Each pass gives each particle half the pair's
push and (1 + e)/2 of the approaching speed (e = 0.2); the penetration guard then puts the
corner particle back and drops its velocity into the wall.  So each pass leaves the partner
(1 - e)/2 = 0.4 of its approach speed and half the remaining gap to 0.5 dx."""
import numpy as np
import pytest

from _core import configure, core, load
from taichi_fpm.constants import D_COLLISIONS, FLUID
from taichi_fpm.solver.cloud import PointCloud

DX = 0.01


@pytest.fixture(scope="module")
def proj():
    c = core(2)
    f = c.f
    f.box_lo[0], f.box_hi[0] = [0.0, 0.0], [1.0, 1.0]
    f.n_obstacles[None], f.open_top[None] = 0, 0
    f.body_rot[0], f.body_u[0], f.body_a[0] = 0, [0.0, 0.0], [0.0, 0.0]
    configure(f, 3 * DX, collision=0.5 * DX, restitution=0.2, guard=0.5 * DX)
    return c, PointCloud(f)


@pytest.mark.parametrize("passes", [1, 2, 3])
def test_a_partner_of_a_pinned_corner_particle_is_pushed_each_pass(proj, passes):
    c, pr = proj
    corner = np.array([1.0 - DX / 2, DX / 2])
    x = np.array([corner, corner - [0.4 * DX, 0.0]])
    s = load(c, x, np.full(2, FLUID), radius=3 * DX)
    v = np.zeros((c.f.capacity, 2))
    v[np.flatnonzero(s["x"][:, 0] < corner[0])[0]] = [2.0, 0.0]
    c.f.state.v.from_numpy(v)
    for k in range(passes):
        pr.collide(int(k == 0))
    xs, vs = c.f.state.x.to_numpy()[:2], c.f.state.v.to_numpy()[:2]
    a = int(np.argmax(xs[:, 0]))                      # the corner particle
    b = 1 - a
    assert np.allclose(xs[a], corner, atol=1e-15) and np.allclose(vs[a], 0.0, atol=1e-15)
    gap = 0.1 * 0.5 ** passes                         # (0.5 dx - distance) / dx
    assert np.isclose((xs[a, 0] - xs[b, 0]) / DX, 0.5 - gap, atol=1e-12)
    assert np.isclose(vs[b, 0], 2.0 * 0.4 ** passes, atol=1e-12) and abs(vs[b, 1]) < 1e-15
    assert c.f.diag.to_numpy()[D_COLLISIONS] == 2.0   # one pair, seen from each side, once
