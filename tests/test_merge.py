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
    st.rebuild_after_merges = lambda: calls.append("rebuild")
    assert ILL_POSED_PASSES == 2
    assert st.repair_ill_posed() == (4, 4)
    assert calls == ["check", "merge", "rebuild", "check", "merge", "rebuild", "check"]


REBUILT = ("nnbr", "nbr", "w_nbr", "surface", "active", "nsum", "grad_n", "moment",
           "stencil", "n_usable", "c_grad", "c_lap", "mls_L", "mls_g0", "mls_H", "mls_m")


def _rebuilt(f, n):
    """What the lists, the surface test and the stencils leave, per particle; the
    per-neighbour arrays within each list (the slots beyond it are never read)."""
    nn = f.nnbr.to_numpy()[:n]
    inside = np.arange(f.max_neighbours)[None, :] < nn[:, None]
    out = {}
    for name in REBUILT:
        a = getattr(f, name).to_numpy()[:n]
        if a.ndim >= 2 and a.shape[1] == f.max_neighbours:
            a = np.where(inside if a.ndim == 2 else inside[..., None], a, 0)
        out[name] = a
    return out


def test_a_rebuild_after_merges_is_the_full_rebuild_bit_for_bit():
    """After a merge only the lists, surface flags and stencils whose inputs it changed are
    built again (CellList.refresh, SurfaceDetector.detect_near_merges, Stencils.build local):
    every field must equal a full rebuild's, bit for bit.  A coarse dam break with its front on
    the floor; each trial merges the three fluid points nearest to a wet wall point into their
    nearest fluid neighbours, walls taken by how little fluid keeps them wet, until one turns
    dry (then its change reaches the kernel sums and stencils beyond the merged points' lists)."""
    from taichi_fpm.constants import MODES, REDO_LIST, REDO_STENCIL
    from taichi_fpm.scene import load_scene
    from taichi_fpm.solver.fields import load_state, read_state
    from taichi_fpm.solver.simulation import Simulation
    sim = Simulation(load_scene("scenes/dam_break_2d.yaml", ["discretisation.dx=0.0146"]),
                     log=lambda *a: None)
    for _ in range(300):
        sim.step()
    f, k, P = sim.f, sim.kernels, sim.params
    full = P.mode == MODES["full"]

    def build():
        k.cells.update(P.h0)
        k.surface.detect(P.cones)
        k.stencils.build(full)
    build()
    st0, n = read_state(f), f.n[None]
    kind, nbr, nn = f.state.kind.to_numpy()[:n], f.nbr.to_numpy()[:n], f.nnbr.to_numpy()[:n]
    w, active = f.w_nbr.to_numpy()[:n], f.active.to_numpy()[:n]
    margin = {}
    for i in np.flatnonzero((kind == WALL) & (active == 1)):
        js, ws = nbr[i, :nn[i]], w[i, :nn[i]]
        sf = ws[(kind[js] == FLUID) & (js != i)].sum()
        margin[i] = sf - 0.5 * (P.n0 - (ws.sum() - sf))
    lo, size = f.grid_lo.to_numpy(), f.cell_size[None]
    trials, flipped = 0, False
    for wall in sorted(margin, key=margin.get)[:12]:
        load_state(f, st0["x"], st0["kind"], normal=st0["normal"], v=st0["v"], p=st0["p"],
                   ids=st0["id"], anchor=st0["anchor"], body=st0["body"])
        build()
        x = f.state.x.to_numpy()[:n]
        partner = np.full(f.capacity, -1, np.int32)
        near = [j for j in nbr[wall, 1:nn[wall]] if kind[j] == FLUID]
        for i in sorted(near, key=lambda j: np.sum((x[j] - x[wall]) ** 2))[:3]:
            free = [j for j in nbr[i, 1:nn[i]] if kind[j] == FLUID and partner[j] < 0
                    and j not in partner and partner[i] < 0]
            if free:
                j = min(free, key=lambda j: np.sum((x[j] - x[i]) ** 2))
                if (np.floor((x[i] + x[j] - 2 * lo) / (2 * size))
                        == np.floor((x[j] - lo) / size)).all():     # stays in its cell
                    partner[i] = j
        f.partner.from_numpy(partner)
        assert k.cloud.merge_ill_posed() >= 1
        assert k.cells.refresh(P.h0)
        k.surface.detect_near_merges(P.cones)
        k.stencils.build(full, local=True)
        redo = f.redo.to_numpy()[:n]
        assert 0 < (redo & REDO_LIST > 0).sum() < n / 4          # local: a few cells' worth
        flipped |= bool(f.active_changed[None])
        local, ids = _rebuilt(f, n), f.state.id.to_numpy()[:n].copy()
        assert (redo & REDO_STENCIL > 0).sum() >= (redo & REDO_LIST > 0).sum()
        build()
        assert np.array_equal(ids, f.state.id.to_numpy()[:n])    # a full update: the same order
        again = _rebuilt(f, n)
        for name in REBUILT:
            assert np.array_equal(local[name], again[name]), name
        trials += 1
        if flipped:
            break
    assert flipped, f"no wall turned dry in {trials} trials"


def test_a_merge_that_moves_a_point_out_of_its_cell_rebuilds_everything(cloud):
    """A survivor whose midpoint lies in another cell changes the cell order: the refresh is
    then a full update (reordered), and the lists are right at the new positions."""
    c, pc = cloud
    size, lo = c.f.cell_size[None], c.f.grid_lo.to_numpy()
    b = lo[0] + size * np.ceil((0.5 - lo[0]) / size)        # a cell boundary near x = 0.5
    put(c, [[b - 0.1 * DX, 0.5], [b + 0.3 * DX, 0.5], [b + 0.35 * DX + H0, 0.5]])
    pc.nearest_partners()
    assert pc.merge_pairs() == 1            # into the left one: its midpoint is across b
    assert c.f.cell_moved[None] == 1
    assert not c.cl.refresh(H0)
    assert c.f.cell_moved[None] == 0 and c.cl.order_is_sorted()
    s = by_id(c, 3)
    assert np.allclose(s["x"][0], [b + 0.1 * DX, 0.5], atol=1e-15)
    n = c.f.n[None]
    nn, ids = c.f.nnbr.to_numpy()[:n], c.f.state.id.to_numpy()[:n]
    # the survivor and the far point are 0.25 dx + H0 apart: outside each other's support
    assert nn[ids == 0][0] == 1 and nn[ids == 2][0] == 1 and nn[ids == 1][0] == 0
