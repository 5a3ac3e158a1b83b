"""Merging fluid points that came too close (PointCloud.merge_close, docs/method.md §5).

FPM's points carry no mass, so a pair closer than the merge distance becomes one point at its
midpoint with the pair's mean velocity and pressure; the other leaves the flow as MERGED.  The
answers here are exact: midpoints, means, and which pairs are mutual nearest neighbours.
"""
import numpy as np
import pytest

from _core import configure, core, load
from taichi_fpm.constants import FLUID, MERGED, WALL
from taichi_fpm.solver.cloud import PointCloud

DX = 0.01
H0 = 3 * DX


@pytest.fixture(scope="module")
def cloud():
    c = core(2)
    f = c.f
    f.box_lo[0], f.box_hi[0] = [0.0, 0.0], [1.0, 1.0]
    f.n_obstacles[None], f.open_top[None] = 0, 0
    f.body_rot[0], f.body_u[0], f.body_a[0] = 0, [0.0, 0.0], [0.0, 0.0]
    configure(f, H0, merge=0.5 * DX, guard=0.5 * DX)
    return c, PointCloud(f)


def put(c, x, kind=None, v=None, p=None):
    """Load the cloud (cell order) and give each point its velocity and pressure by id."""
    x = np.asarray(x, float)
    kind = np.full(len(x), FLUID) if kind is None else np.asarray(kind)
    s = load(c, x, kind, lo=[-H0, -H0], hi=[1 + H0, 1 + H0], radius=H0)
    n = len(x)
    cap = c.f.capacity
    vv, pp = np.zeros((cap, 2)), np.zeros(cap)
    if v is not None:
        vv[:n] = np.asarray(v, float)[s["id"]]
    if p is not None:
        pp[:n] = np.asarray(p, float)[s["id"]]
    c.f.state.v.from_numpy(vv)
    c.f.state.p.from_numpy(pp)


def by_id(c, n):
    st = {k: a[:n] for k, a in c.f.state.to_numpy().items()}
    order = np.argsort(st["id"])
    return {k: a[order] for k, a in st.items()}


def test_a_close_pair_becomes_one_point_at_its_midpoint(cloud):
    c, pc = cloud
    x = [[0.5, 0.5], [0.5 + 0.3 * DX, 0.5], [0.7, 0.7]]
    put(c, x, v=[[1.0, 0.0], [0.0, 3.0], [5.0, 5.0]], p=[100.0, 300.0, 7.0])
    assert pc.merge_close(c.cl, H0) == 1
    s = by_id(c, 3)
    keep = int(np.flatnonzero(s["kind"] == FLUID)[np.argmin(s["x"][s["kind"] == FLUID, 0])])
    assert sorted(s["kind"].tolist()) == [FLUID, FLUID, MERGED]
    assert np.allclose(s["x"][keep], [0.5 + 0.15 * DX, 0.5], atol=1e-15)
    assert np.allclose(s["v"][keep], [0.5, 1.5], atol=1e-15) and s["p"][keep] == 200.0
    gone = int(np.flatnonzero(s["kind"] == MERGED)[0])
    assert np.all(s["v"][gone] == 0.0) and s["p"][gone] == 0.0
    assert np.allclose(s["x"][2], [0.7, 0.7]) and np.allclose(s["v"][2], [5.0, 5.0])


def test_points_just_outside_the_distance_and_walls_are_left_alone(cloud):
    c, pc = cloud
    x = [[0.5, 0.5], [0.5 + 0.501 * DX, 0.5], [0.3, 0.5 * DX], [0.3 + 0.1 * DX, 0.0]]
    put(c, x, kind=[FLUID, FLUID, FLUID, WALL])
    assert pc.merge_close(c.cl, H0) == 0
    assert (by_id(c, 4)["kind"] == [FLUID, FLUID, FLUID, WALL]).all()


def test_a_chain_merges_pass_by_pass_until_no_pair_is_close(cloud):
    """a - b - c on a line, 0.3 and 0.4 dx apart: a and b are mutual nearest (b's nearest is
    a, c's is b), so the first pass merges a with b at 0.15 dx from a; c is then 0.55 dx from
    that point, which is not close: one merge in all.  With c at 0.5 dx instead, b and c are
    the mutual pair (0.2 dx), merge at 0.4 dx, and a second pass merges a with that point."""
    c, pc = cloud
    put(c, [[0.5, 0.5], [0.5 + 0.3 * DX, 0.5], [0.5 + 0.7 * DX, 0.5]])
    assert pc.merge_close(c.cl, H0) == 1
    s = by_id(c, 3)
    assert (s["kind"] == FLUID).sum() == 2
    put(c, [[0.5, 0.5], [0.5 + 0.3 * DX, 0.5], [0.5 + 0.5 * DX, 0.5]])
    assert pc.merge_close(c.cl, H0) == 2
    s = by_id(c, 3)
    live = s["kind"] == FLUID
    assert live.sum() == 1
    # (b + c)/2 = 0.4 dx, then with a: (0 + 0.4)/2 = 0.2 dx
    assert np.allclose(s["x"][live][0], [0.5 + 0.2 * DX, 0.5], atol=1e-15)


def test_a_pair_on_the_guard_lines_of_a_corner_merges_inside_the_water(cloud):
    """Two points on the two guard lines beside a corner (where the returning wave piles
    points up): the midpoint of a convex corner is no closer to a wall than the guard."""
    c, pc = cloud
    g = 0.5 * DX
    put(c, [[g, g + 0.35 * DX], [g + 0.35 * DX, g]], v=[[-1.0, 0.0], [0.0, -1.0]])
    assert pc.merge_close(c.cl, H0) == 1
    s = by_id(c, 2)
    keep = s["kind"] == FLUID
    x = s["x"][keep][0]
    assert np.allclose(x, [g + 0.175 * DX, g + 0.175 * DX], atol=1e-15)
    assert np.allclose(s["v"][keep][0], [-0.5, -0.5])


def test_a_random_cloud_keeps_no_pair_closer_than_the_distance(cloud):
    c, pc = cloud
    rng = np.random.default_rng(4)
    x = 0.2 + 0.1 * rng.random((150, 2))        # 1.5 points per dx^2: many close pairs
    put(c, x)
    merged = pc.merge_close(c.cl, H0, passes=12)
    s = by_id(c, 150)
    live = s["x"][s["kind"] == FLUID]
    assert merged == 150 - len(live) and merged > 30
    d = np.linalg.norm(live[:, None] - live[None], axis=-1) + np.eye(len(live))
    assert d.min() >= 0.5 * DX


def set_rows(c, n, bad):
    """Laplacian rows: a 4-neighbour-like row (diagonal -4, the others summing to 4: well
    posed) everywhere, and for the points in ``bad`` a row whose diagonal is a twentieth of
    its other coefficients (ill posed)."""
    f = c.f
    nn = f.nnbr.to_numpy()[:n]
    lap = np.zeros((f.capacity, f.max_neighbours))
    ids = f.state.id.to_numpy()[:n]
    for i in range(n):
        m = nn[i] - 1
        if m <= 0:
            continue
        if ids[i] in bad:
            lap[i, 0], lap[i, 1:nn[i]] = 1.0, -20.0 / m
        else:
            lap[i, 0], lap[i, 1:nn[i]] = -4.0, 4.0 / m
    f.c_lap.from_numpy(lap)
    f.stencil.from_numpy(np.zeros(f.capacity, np.int32))      # all quadratic
    f.surface.from_numpy(np.zeros(f.capacity, np.int32))
    f.n_usable.from_numpy(np.full(f.capacity, 20, np.int32))


def test_an_ill_posed_row_merges_its_point_into_the_nearest_neighbour(cloud):
    c, pc = cloud
    x = [[0.5, 0.5], [0.5 + 0.7 * DX, 0.5], [0.5, 0.5 + 0.9 * DX], [0.6, 0.6]]
    put(c, x, v=[[2.0, 0.0], [0.0, 0.0], [9.0, 9.0], [1.0, 1.0]], p=[10.0, 30.0, 0.0, 0.0])
    set_rows(c, 4, bad={0})
    assert pc.ill_posed_partners() == 1
    assert pc.merge_ill_posed() == 1
    s = by_id(c, 4)
    assert s["kind"].tolist() == [MERGED, FLUID, FLUID, FLUID]
    assert np.allclose(s["x"][1], [0.5 + 0.35 * DX, 0.5], atol=1e-15)   # the partner moved
    assert np.allclose(s["v"][1], [1.0, 0.0]) and s["p"][1] == 20.0
    assert np.allclose(s["x"][2], x[2]) and np.allclose(s["x"][3], x[3])


def test_two_ill_posed_points_that_choose_one_partner_merge_one_at_a_time(cloud):
    """b sits between a and c, nearer to both than they are to each other; a and c are ill
    posed and both choose b: only one of them merges into b in a pass."""
    c, pc = cloud
    x = [[0.5, 0.5], [0.5 + 0.6 * DX, 0.5], [0.5 + 1.3 * DX, 0.5]]
    put(c, x)
    set_rows(c, 3, bad={0, 2})
    assert pc.ill_posed_partners() == 2
    assert pc.merge_ill_posed() == 1
    assert (by_id(c, 3)["kind"] == MERGED).sum() == 1


def test_a_well_posed_cloud_is_left_alone(cloud):
    c, pc = cloud
    put(c, [[0.5 + 0.8 * DX * i, 0.5] for i in range(5)])
    set_rows(c, 5, bad=set())
    assert pc.ill_posed_partners() == 0 and pc.merge_ill_posed() == 0
    assert (by_id(c, 5)["kind"] == FLUID).all()


def test_the_repair_checks_the_cloud_its_last_merge_made():
    """A merge can leave a neighbour's row ill posed, or turn a surface point into an interior
    one with such a row (the 3D barrier case at 0.854 s: 189 kPa in one step from such a row).
    So every rebuild is checked, the last one too: two merge passes, three checks, and what the
    last finds is left marked for the pressure rows, not merged."""
    from types import SimpleNamespace
    from taichi_fpm.solver.step import ILL_POSED_PASSES, TimeStep
    calls = []
    found = iter([4, 4, 1, 0])

    def check():
        calls.append("check")
        return next(found)

    def merge():
        calls.append("merge")
        return 2
    cloud = SimpleNamespace(ill_posed_partners=check, merge_ill_posed=merge)
    st = TimeStep(SimpleNamespace(cloud=cloud), None, None, None, log=None)
    st.find_neighbours = lambda: calls.append("rebuild")
    st.detect_surface = st.build_stencils = lambda: None
    assert ILL_POSED_PASSES == 2
    assert st.repair_ill_posed() == (4, 4)
    assert calls == ["check", "merge", "rebuild", "check", "merge", "rebuild", "check"]
