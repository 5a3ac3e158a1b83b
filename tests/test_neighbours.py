"""Cell-list neighbour search (solver/neighbours.py) against brute force; order, overflow, escape."""
from __future__ import annotations

import numpy as np
import pytest

from _core import core, load
from taichi_fpm.constants import DUMMY, ESCAPED, WALL
from taichi_fpm.solver.fields import load_state, read_state
from taichi_fpm.solver.neighbours import NeighbourError


def cloud(dim, n, h, seed):
    """Random points in [0, 1]^dim, some exactly on cell faces and on the grid's edges."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, dim))
    x[:n // 8] = np.minimum(np.round(x[:n // 8] / h) * h, 1.0)  # on cell faces, corners
    x[n // 8:n // 8 + 10] = 0.0                         # on the grid's lower edge
    x[n // 8 + 10:n // 8 + 20] = 1.0                    # on the upper box face
    x[n // 8 + 20:n // 8 + 40, 0] = 0.0                 # on one lower face only
    kind = np.zeros(n, np.int32)
    kind[-n // 10:] = DUMMY                             # dummies get no list
    return x, kind


@pytest.mark.parametrize("dim,n", [(2, 1000), (3, 2000)])
def test_equals_brute_force(dim, n):
    c = core(dim)
    h = 0.1 if dim == 2 else 0.15
    x, kind = cloud(dim, n, h, seed=dim)
    # grid exactly on the cloud's box: points at 0 and 1 sit on its lower edge / a cell face
    load_state(c.f, x, kind)
    c.cl.set_grid(np.zeros(dim), np.ones(dim), h)
    c.cl.update(h)
    s = read_state(c.f)
    nb, nn = c.f.nbr.to_numpy(), c.f.nnbr.to_numpy()
    xs = s["x"]
    d2 = ((xs[:, None, :] - xs[None, :, :]) ** 2).sum(-1)
    assert sorted(s["id"]) == list(range(n))
    assert np.allclose(xs, x[s["id"]], rtol=0, atol=0)   # the reorder moves whole particles
    for i in range(n):
        if s["kind"][i] == DUMMY:
            assert nn[i] == 0
            continue
        got = nb[i, :nn[i]]
        assert got[0] == i
        assert len(set(got)) == len(got), f"duplicates in the list of {i}"
        assert set(got) == set(np.nonzero(d2[i] < h * h)[0]), f"particle {i}"
    assert nn[:n].max() > 10     # the test saw real neighbourhoods


@pytest.mark.parametrize("dim", (2, 3))
def test_deterministic_cell_sorted_order(dim):
    c = core(dim)
    h = 0.1
    x, kind = cloud(dim, 1200, h, seed=10 + dim)
    rng = np.random.default_rng(0)
    x = x[rng.permutation(len(x))]
    s1 = load(c, x, kind, radius=h)
    nb1 = c.f.nbr.to_numpy()[:len(x)].copy()
    assert c.cl.order_is_sorted()
    assert sorted(s1["id"]) == list(range(len(x)))
    # cell ids recomputed from the positions are non-decreasing in the new order
    cell = np.floor((s1["x"] - c.cl.lo) / h).astype(int)
    gn = c.f.grid_n.to_numpy()
    lin = cell[:, dim - 1]
    for a in range(dim - 2, -1, -1):
        lin = lin * gn[a] + cell[:, a]
    assert np.all(np.diff(lin) >= 0)
    c.cl.update(h)   # second update of the same cloud: nothing moves, same lists
    s2 = read_state(c.f)
    assert np.array_equal(s1["id"], s2["id"])
    assert np.array_equal(nb1, c.f.nbr.to_numpy()[:len(x)])
    # reloading the same cloud from scratch gives the same order again
    s3 = load(c, x, kind, radius=h)
    assert np.array_equal(s1["id"], s3["id"])


@pytest.mark.parametrize("dim", (2, 3))
def test_overflow_raises(dim):
    c = core(dim)
    cap = c.f.max_neighbours
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.random((200, dim)), 0.5 + 0.01 * rng.random((cap + 5, dim))])
    with pytest.raises(NeighbourError, match=f"lists hold {cap}"):
        load(c, x, np.zeros(len(x)), radius=0.1)
    # exactly at capacity (self + cap - 1 others) is fine
    x = 0.5 + 0.01 * rng.random((cap, dim))
    load(c, x, np.zeros(len(x)), radius=0.1)
    assert c.f.nnbr.to_numpy()[:cap].min() == cap


@pytest.mark.parametrize("dim", (2, 3))
def test_fluid_outside_grid_is_kept_as_escaped(dim):
    c = core(dim)
    rng = np.random.default_rng(4)
    x = rng.random((300, dim))
    x[17, 0] = 1.5
    v = np.ones((300, dim))
    load_state(c.f, x, np.zeros(300, np.int32), v=v)
    c.cl.set_grid(np.zeros(dim), np.ones(dim), 0.1)
    assert c.cl.update(0.1) == 1 and c.f.escaped_at[None] == 17
    st = read_state(c.f)
    k = int(np.flatnonzero(st["id"] == 17)[0])
    # kept where it left, frozen, never in anyone's neighbour list (itself included)
    assert st["kind"][k] == ESCAPED and st["x"][k, 0] == 1.5 and not st["v"][k].any()
    nn, nb = c.f.nnbr.to_numpy()[:300], c.f.nbr.to_numpy()[:300]
    assert nn[k] == 0 and not any(k in nb[i, :nn[i]] for i in range(300))
    assert c.cl.update(0.1) == 0          # counted once
    assert (read_state(c.f)["kind"] == ESCAPED).sum() == 1
    # the step's tally keeps the escape and its id over a later update in the same step (a
    # rebuild after merges), which resets the device's counter: reading that counter's id then
    # read index_of out of bounds and crashed the process
    assert c.cl.escaped == 1 and c.cl.escaped_id == 17
    assert c.f.escaped_at[None] == 2147483647
    c.cl.begin_step()
    assert c.cl.escaped == 0 and c.cl.escaped_id is None


@pytest.mark.parametrize("dim", (2, 3))
def test_wall_outside_grid_raises(dim):
    c = core(dim)
    x = np.random.default_rng(4).random((300, dim))
    x[17, 0] = -1e-9
    kind = np.zeros(300, np.int32)
    kind[17] = WALL
    load_state(c.f, x, kind)
    c.cl.set_grid(np.zeros(dim), np.ones(dim), 0.1)
    with pytest.raises(NeighbourError, match="left the domain .*particle id 17"):
        c.cl.update(0.1)


def test_radius_larger_than_cell_raises():
    c = core(2)
    x = np.random.default_rng(5).random((50, 2))
    load_state(c.f, x, np.zeros(50, np.int32))
    c.cl.set_grid(np.zeros(2), np.ones(2), 0.1)
    with pytest.raises(NeighbourError, match="exceeds the cell size"):
        c.cl.update(0.11)


@pytest.mark.parametrize("dim", [2, 3])
def test_host_reads_copy_the_first_n_entries(dim):
    """fields.read_first (what the step, state() and the probes read through) gives to_numpy's
    first n entries, the same dtype and shape, for scalar and vector fields, and n = 0."""
    from taichi_fpm.solver.fields import read_first
    c = core(dim)
    x, kind = cloud(dim, 300, 0.1, seed=5)
    load_state(c.f, x, kind, p=np.linspace(-1.0, 2.0, 300))
    for field in (c.f.state.x, c.f.state.p, c.f.state.kind, c.f.surface):
        for n in (300, 17, 0):
            got, want = read_first(field, n), field.to_numpy()[:n]
            assert got.dtype == want.dtype and got.shape == want.shape
            assert np.array_equal(got, want)
