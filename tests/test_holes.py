"""Filling holes in the point cloud (HoleFilling, docs/method.md §1.12), in 2D and 3D.

A lattice box full of water with points taken out: the hole is found, one new point goes into
it a pass at the lattice site, in a merged point's slot, with the velocity and pressure of a
linear field exactly (the proposer's MLS gradient reproduces linear fields); a gap at the free
surface is not a hole; with no free slot the hole is counted and left; a vacancy off the
lattice sites is found at its centre.
"""
import numpy as np
import pytest

from _core import build, configure, core, load, set_values
from _core import box_cloud
from taichi_fpm.constants import DUMMY, FLUID, MERGED, WALL
from taichi_fpm.solver.holes import HoleFilling
from taichi_fpm.solver.surface import SurfaceDetector
from taichi_fpm.solver.weights import lattice_kernel_sum

DX = 0.02
H0 = 3 * DX
SIZE = 0.2          # 10 points across


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def filler(request):
    dim = request.param
    c = core(dim)
    c.surface = SurfaceDetector(c.f)
    # 3D scenes fill nothing (holes.HOLE); the kernels are the same, so they are tested in 3D
    # with the 2D hole size on a lattice, where it tells vacancies
    return c, HoleFilling(c.f, hole=0.9)


def linear(x):
    """u = A x + b and p = q.x + p0, which the fit must carry into the hole exactly."""
    dim = x.shape[1]
    A = np.arange(1.0, dim * dim + 1).reshape(dim, dim) * 0.1
    return x @ A.T + 0.5, x @ np.linspace(1000.0, 2000.0, dim) + 300.0


def setup(c, x, kind, normal, open_top=False):
    f, dim = c.f, c.dim
    f.box_lo[0], f.box_hi[0] = [0.0] * dim, [SIZE] * dim
    f.n_obstacles[None], f.open_top[None] = 0, int(open_top)
    f.body_rot[0], f.body_u[0], f.body_a[0] = 0, [0.0] * dim, [0.0] * dim
    # beta: the proposers are the points whose kernel sum is short of the lattice's
    configure(f, H0, dx=DX, guard=0.5 * DX, n0=lattice_kernel_sum(dim, 3.0, "gaussian"),
              beta=0.97, sparse=0.0, asymmetry=0.07, cone=-2.0)
    s = load(c, x, kind, normal, radius=H0, lo=[-2 * H0] * dim, hi=[SIZE + 2 * H0] * dim,
             active=lambda s: (s["kind"] != DUMMY) & (s["kind"] != MERGED))
    build(c)
    c.surface.detect(cones=False)   # the kernel sums
    c.f.surface.fill(0)       # the inside test alone must keep the surface out
    v, p = linear(s["x"])
    set_values(c.f.state.v, v, c.f.capacity)
    set_values(c.f.state.p, p, c.f.capacity)
    return s


def cloud(dim, open_top=False):
    sc, x, kind, normal = box_cloud(dim, DX, 3.0, upper=[SIZE] * dim, open_top=open_top)
    return x, kind.copy(), normal


def site(x, kind, target):
    fl = np.flatnonzero(kind == FLUID)
    return fl[np.argmin(np.linalg.norm(x[fl] - target, axis=1))]


def fluid(c):
    n = c.f.n[None]
    st = {k: a[:n] for k, a in c.f.state.to_numpy().items()}
    return st, st["kind"] == FLUID


def test_a_missing_point_comes_back_at_its_site_with_the_linear_field(filler):
    c, hf = filler
    x, kind, normal = cloud(c.dim)
    k = site(x, kind, np.full(c.dim, 0.5 * SIZE))
    kind[k] = MERGED                      # a free slot, and a hole where it was
    hole = x[k].copy()
    x[k] = x[k] + np.eye(c.dim)[0] * 3 * DX    # the slot's old position does not matter
    setup(c, x, kind, normal)
    before = fluid(c)[1].sum()
    assert hf.fill() == (1, 0)
    st, fl = fluid(c)
    assert fl.sum() == before + 1
    new = np.flatnonzero(fl & (st["id"] == k))
    assert len(new) == 1, "the merged point's slot (its id) holds the new point"
    xn = st["x"][new[0]]
    assert np.allclose(xn, hole, atol=1e-12)
    v, p = linear(xn[None])
    assert np.allclose(st["v"][new[0]], v[0], rtol=1e-9, atol=1e-11)
    assert abs(st["p"][new[0]] - p[0]) < 1e-8 * abs(p[0])


def test_a_gap_at_the_free_surface_is_not_a_hole(filler):
    c, hf = filler
    x, kind, normal = cloud(c.dim, open_top=True)
    fl = kind == FLUID
    top = x[fl, -1].max()
    target = np.full(c.dim, 0.5 * SIZE)
    target[-1] = top
    kind[site(x, kind, target)] = MERGED
    setup(c, x, kind, normal, open_top=True)
    assert hf.fill() == (0, 0)


def test_with_no_free_slot_the_hole_is_counted_and_left(filler):
    c, hf = filler
    x, kind, normal = cloud(c.dim)
    keep = np.ones(len(x), bool)
    keep[site(x, kind, np.full(c.dim, 0.5 * SIZE))] = False
    setup(c, x[keep], kind[keep], normal[keep])
    before = fluid(c)[1].sum()
    assert hf.fill() == (0, 1)
    assert fluid(c)[1].sum() == before


def test_a_longer_hole_takes_one_point_no_closer_than_the_fill_distance(filler):
    """Two neighbouring points taken out: the proposals around the pair meet, one goes ahead
    (they are closer than the fill distance to each other), and its point is at least 0.9 dx
    from every other.  It leaves no place emptier than that, so a second pass adds nothing."""
    c, hf = filler
    x, kind, normal = cloud(c.dim)
    fl = np.flatnonzero(kind == FLUID)
    centre = np.full(c.dim, 0.5 * SIZE)
    centre[1:] += 0.5 * DX
    off = np.abs(x[fl] - centre)
    pair = fl[(off[:, 0] < DX) & np.all(off[:, 1:] < 1e-9, axis=1)]
    assert len(pair) == 2
    kind[pair] = MERGED
    setup(c, x, kind, normal)
    assert hf.fill() == (1, 0)
    st, flm = fluid(c)
    new = np.flatnonzero(flm & np.isin(st["id"], pair))
    assert len(new) == 1
    there = flm | (st["kind"] == WALL)
    d = np.sort(np.linalg.norm(st["x"][there] - st["x"][new[0]], axis=1))
    assert d[0] == 0.0 and d[1] >= 0.9 * DX
    setup(c, st["x"], st["kind"], st["normal"])
    assert hf.fill() == (0, 0)


def test_a_vacancy_off_the_lattice_directions_is_filled_at_its_centre(filler):
    """A missing point whose axis neighbours stand 0.15 dx farther off (as water standing off
    two walls leaves a corner's vacancy): no place one dx from a point along a lattice
    direction is the vacancy's centre, and the climb takes the new point there, to within
    dx/8, at least 0.9 dx from every other point."""
    c, hf = filler
    x, kind, normal = cloud(c.dim)
    k = site(x, kind, np.full(c.dim, 0.5 * SIZE))
    hole = x[k].copy()
    kind[k] = MERGED
    fl = np.flatnonzero(kind == FLUID)
    r = x[fl] - hole
    axis = fl[np.isclose(np.linalg.norm(r, axis=1), DX) & (np.abs(r).max(1) > 0.99 * DX)]
    assert len(axis) == 2 * c.dim
    x[axis] = hole + (x[axis] - hole) * 1.15
    setup(c, x, kind, normal)
    assert hf.fill() == (1, 0)
    st, fl = fluid(c)
    new = np.flatnonzero(fl & (st["id"] == k))
    assert len(new) == 1
    assert np.linalg.norm(st["x"][new[0]] - hole) < DX / 8
    there = fl | (st["kind"] == WALL)
    d = np.sort(np.linalg.norm(st["x"][there] - st["x"][new[0]], axis=1))
    assert d[1] >= 0.9 * DX


def test_3d_scenes_fill_nothing_and_2d_ones_take_holes_of_0_9_dx():
    """The hole size by dimension: in 3D a shaken, stretched lattice has places as far from
    every point as a vacancy's centre (docs/solver-notes.md, thirteenth session)."""
    from taichi_fpm.solver.holes import HOLE
    assert HOLE == {2: 0.9, 3: None}
    c = core(3)
    hf = HoleFilling(c.f)
    assert hf.hole is None and hf.fill() == (0, 0)
    assert HoleFilling(core(2).f).hole == 0.9
