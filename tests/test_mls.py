"""MLS stencils (solver/stencils.py): quadratic reproduction, fallbacks, convergence on jittered clouds.

One Fields/CellList/Stencils set per dimension serves every cloud (tests/_core.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from _core import box_cloud, build, configure, core, load, set_values
from taichi_fpm.constants import (DUMMY, FLUID, STENCIL_LINEAR, STENCIL_NONE,
                                  STENCIL_QUADRATIC, WALL)

WEIGHTS = ("gaussian", "spline4", "bump")
MODES = ("diffuse", "full")
TOL = 1e-9   # relative, f64

# Support ratios.  2D: 3.0 for every weight.  3D, measured on a free jittered 7^3 lattice
# (seeds 2, 3, 4, +-20 % dx; the cube's corners are the worst one-sided stencils), worst
# relative Laplacian error of a quadratic:
#   ratio   gaussian   spline4    bump
#   2.3     3e-11      2.0e-9     1.0e-6 (3-5 particles fall back to linear)
#   2.5     5e-12      5e-11      3.1e-8
#   2.7     4e-12      1e-11      2.2e-9
#   3.0     4e-12      4e-12      1.9e-11
# The 'bump' weight exp(1 - 1/(1-q^2)^2) is ~1e-12 at q = 0.9, so its effective support is
# much smaller than h0 and it needs ratio 3.0 in 3D to meet 1e-9; spline4/full needs 2.5.
RATIO = {2: {w: 3.0 for w in WEIGHTS},
         3: {"gaussian": 2.5, "spline4": 2.5, "bump": 3.0}}


def random_quadratic(dim, rng):
    A = rng.normal(size=(dim, dim))
    A = A + A.T
    b = rng.normal(size=dim)
    c0 = rng.normal()
    u = lambda x: 0.5 * np.einsum("ni,ij,nj->n", x, A, x) + x @ b + c0
    grad = lambda x: x @ A + b
    return u, grad, float(np.trace(A)), float(np.linalg.norm(A))


def apply_all(c, values):
    """Gradient, Laplacian and normal derivative of nodal values with the built stencils."""
    n = len(values)
    set_values(c.u, np.asarray(values, float), c.f.capacity)
    c.st.gradient(c.u, c.g)
    g = c.g.to_numpy()[:n]
    c.st.laplacian(c.u, c.s)
    lap = c.s.to_numpy()[:n]
    c.st.normal_derivative(c.u, c.s)
    nd = c.s.to_numpy()[:n]
    return g, lap, nd


def unit_normals(s, rng):
    """Walls keep their own normals; every other particle gets a random unit normal."""
    nrm = s["normal"].copy()
    other = s["kind"] != WALL
    r = rng.normal(size=(int(other.sum()), nrm.shape[1]))
    nrm[other] = r / np.linalg.norm(r, axis=1, keepdims=True)
    return nrm


def check_quadratics(c, s, groups, rng, trials=2):
    """Every quadratic reproduced at every STENCIL_QUADRATIC particle of each group."""
    x = s["x"]
    n = len(x)
    status = c.f.stencil.to_numpy()[:n]
    quad = status == STENCIL_QUADRATIC
    worst = 0.0
    for _ in range(trials):
        u, grad, lap, anorm = random_quadratic(c.dim, rng)
        g, l, nd = apply_all(c, u(x))
        ge = grad(x)
        gs = np.abs(ge).max()
        nde = np.einsum("ni,ni->n", s["normal"], ge)
        for name, m in groups.items():
            m = m & quad
            assert m.any(), f"no quadratic stencil in group {name}"
            for a in range(c.dim):
                e = np.abs(g[m, a] - ge[m, a]).max() / gs
                assert e < TOL, f"{name}: d/dx{a} error {e:.2e}"
                worst = max(worst, e)
            e = np.abs(l[m] - lap).max() / max(abs(lap), anorm)
            assert e < TOL, f"{name}: Laplacian error {e:.2e}"
            worst = max(worst, e)
            e = np.abs(nd[m] - nde[m]).max() / gs
            assert e < TOL, f"{name}: normal-derivative error {e:.2e}"
            worst = max(worst, e)
    return worst


def box_groups(s, h0, dim):
    """Interior fluid (support inside the box), fluid next to a wall, wall faces, corners."""
    x, k, nrm = s["x"], s["kind"], s["normal"]
    lo, hi = x[k == WALL].min(0), x[k == WALL].max(0)
    dwall = np.minimum(x - lo, hi - x).min(1)
    corner = (k == WALL) & (np.count_nonzero(np.abs(nrm) > 1e-12, axis=1) == dim)
    return {"interior": (k == FLUID) & (dwall > h0),
            "near-wall fluid": (k == FLUID) & (dwall < dwall[k == FLUID].min() + 1e-9),
            "wall": (k == WALL) & ~corner,
            "corner": corner}


@pytest.mark.parametrize("dim", (2, 3))
@pytest.mark.parametrize("jitter", (0.0, 0.2))
def test_quadratics_box_cloud(dim, jitter):
    """Box filled with fluid (build_particles): interior, one-sided wall and corner stencils."""
    c = core(dim)
    rng = np.random.default_rng(10 + dim)
    dx = 0.05
    upper = [0.6, 0.5] if dim == 2 else [0.45, 0.4, 0.4]
    for weight in WEIGHTS:
        ratio = RATIO[dim][weight]
        sc, x, kind, normal = box_cloud(dim, dx, ratio, jitter=jitter, seed=dim, upper=upper)
        h0 = ratio * dx
        s = load(c, x, kind, normal, radius=h0)   # fluid + walls active, dummies inactive
        assert not c.f.active.to_numpy()[:len(x)][s["kind"] == DUMMY].any()
        s["normal"] = unit_normals(s, rng)
        set_values(c.f.state.normal, s["normal"], c.f.capacity)
        groups = box_groups(s, h0, dim)
        for mode in MODES:
            configure(c.f, h0, weight, mode)
            counts = build(c)
            status = c.f.stencil.to_numpy()[:len(x)]
            live = s["kind"] != DUMMY
            assert (status[~live] == STENCIL_NONE).all()
            assert counts["quadratic"] + counts["linear"] + counts["none"] == live.sum()
            # every fluid and wall particle of a filled box carries a quadratic fit
            assert counts["quadratic"] == live.sum(), (weight, mode, counts)
            check_quadratics(c, s, groups, rng)


def free_lattice(dim, m, dx, jitter, seed):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(m) * dx] * dim, indexing="ij"), -1).reshape(-1, dim)
    return g + rng.uniform(-jitter, jitter, g.shape) * dx


@pytest.mark.parametrize("dim", (2, 3))
def test_quadratics_free_jittered_cloud(dim):
    """A jittered lattice with no walls: its edges and corners are one-sided stencils."""
    c = core(dim)
    rng = np.random.default_rng(20 + dim)
    dx, m = 0.1, (12 if dim == 2 else 7)
    for seed in (2, 3):
        x = free_lattice(dim, m, dx, 0.2, seed)
        for weight in WEIGHTS:
            h0 = RATIO[dim][weight] * dx
            s = load(c, x, np.zeros(len(x)), radius=h0)
            s["normal"] = unit_normals(s, rng)
            set_values(c.f.state.normal, s["normal"], c.f.capacity)
            edge = (np.minimum(s["x"], (m - 1) * dx - s["x"]) < 0.5 * dx).any(1)
            for mode in MODES:
                configure(c.f, h0, weight, mode)
                counts = build(c)
                # the vast majority carries a quadratic fit (measured: all of them at these
                # ratios; 'bump' at 2.3 in 3D lost 3-5 of 343 corner particles to linear)
                assert counts["quadratic"] >= 0.97 * len(x), counts
                check_quadratics(c, s, {"interior": ~edge, "edge": edge}, rng)


# ----------------------------------------------------------------------------- fallbacks
def test_too_few_neighbours_is_none():
    c = core(2)
    f = c.f
    h0 = 0.3

    lattice = np.stack(np.meshgrid(np.arange(8) * 0.1, np.arange(8) * 0.1, indexing="ij"),
                       -1).reshape(-1, 2)
    pair = np.array([[5.0, 5.0], [5.1, 5.0]])                      # self + one neighbour
    lone = np.array([[8.0, 2.0]])                                  # no neighbour at all
    x = np.concatenate([lattice, pair, lone])
    s = load(c, x, np.zeros(len(x)), radius=h0)
    configure(f, h0, "gaussian", "diffuse")
    counts = build(c)
    status = f.stencil.to_numpy()[:len(x)]
    far = s["x"][:, 0] > 4.0
    assert (status[far] == STENCIL_NONE).all()
    assert (status[~far] == STENCIL_QUADRATIC).all()
    assert counts == {"quadratic": 64, "linear": 0, "none": 3}
    # a STENCIL_NONE particle has no derivative at all
    g, lap, nd = apply_all(c, s["x"][:, 0] + 2 * s["x"][:, 1])
    assert np.all(g[far] == 0.0) and np.all(lap[far] == 0.0)



def test_inactive_neighbours_do_not_count():
    """Neighbours that are inactive (dry walls, dummies) leave too few points: STENCIL_NONE."""
    c = core(2)
    x = np.stack(np.meshgrid(np.arange(6) * 0.1, np.arange(6) * 0.1, indexing="ij"),
                 -1).reshape(-1, 2)
    centre = np.array([0.2, 0.2])
    load(c, x, np.zeros(len(x)), radius=0.3,
             active=lambda s: np.linalg.norm(s["x"] - centre, axis=1) < 0.05 + 0 * s["kind"])
    configure(c.f, 0.3, "spline4", "full")
    counts = build(c)
    assert counts == {"quadratic": 0, "linear": 0, "none": 1}


def test_a_thin_triangle_is_no_fit():
    """Three points, a fluid point and two neighbours nearly in line with it (the droplet of
    the dam break's 12.6 m/s kick, its positions to 0.01 dx, h0 = 3 dx): the linear fit exists
    but its gradient amplifies the data 49 times (h0 sum |c_grad|, MAX_AMPLIFICATION 26), so it
    is no fit (STENCIL_NONE, ballistic).  A right triangle with 1 dx legs (10) keeps its linear
    fit and exact gradients."""
    c = core(2)
    dx, h0 = 0.01, 0.03
    thin = np.array([[0.0, 0.0], [2.22, -0.29], [2.94, -0.22]]) * dx
    right = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]) * dx + [1.0, 0.0]
    x = np.concatenate([thin, right])
    s = load(c, x, np.full(len(x), FLUID), radius=h0)
    configure(c.f, h0, "gaussian", "diffuse")
    build(c)
    status = c.f.stencil.to_numpy()[:len(x)]
    first = np.flatnonzero(np.all(np.abs(s["x"]) < 1e-12, axis=1))[0]
    corner = np.flatnonzero(np.all(np.abs(s["x"] - [1.0, 0.0]) < 1e-12, axis=1))[0]
    assert status[first] == STENCIL_NONE
    assert status[corner] == STENCIL_LINEAR
    g, lap, nd = apply_all(c, 0.3 + 1.5 * s["x"][:, 0] - 0.7 * s["x"][:, 1])
    assert np.abs(g[corner] - [1.5, -0.7]).max() < 1e-10
    assert np.all(g[first] == 0.0)


# The dam break at dx/2 (1.35 mm) at t = 1.067 s: a free-surface point in a one-point film on
# the floor, as its stencil saw it (offsets in dx, to 0.001 dx; h0 = 3 dx): its fluid neighbours
# (kind 0) within 0.05 dx of its own height, the floor's wall points (kind 1) 0.53 dx below.
FILM = np.array([[0.0, 0.0, 0], [-2.291, 0.033, 0], [-1.505, 0.044, 0], [-0.813, 0.017, 0],
                 [0.93, -0.024, 0], [2.686, -0.033, 0], [-2.343, -0.533, 1], [-1.344, -0.533, 1],
                 [-0.345, -0.533, 1], [0.654, -0.533, 1], [1.654, -0.533, 1], [2.653, -0.533, 1]])


@pytest.mark.parametrize("surface", [True, False])
def test_an_ill_posed_quadratic_fit_at_the_surface_falls_back(surface):
    """The film's quadratic fit exists, but its gradient amplifies the data 416 times (a flat
    lattice surface: 13; MAX_AMPLIFICATION_QUADRATIC 100): its y-derivative rests on the
    neighbours' 0.05 dx spread in height, and beside impact pressure it gave a 21 m/s kick in one
    step.  On the free surface it falls back to the linear fit (exact linear gradients); inside
    the water (no surface flag) the rule does not apply and the quadratic fit stays."""
    from taichi_fpm.solver.stencils import MAX_AMPLIFICATION_QUADRATIC
    c = core(2)
    dx, h0 = 0.01, 0.03
    flat = np.stack(np.meshgrid(np.arange(-6, 7), np.arange(-6, 1), indexing="ij"),
                    -1).reshape(-1, 2) * dx + [1.0, 0.0]          # a lattice, its top at y = 0
    x = np.concatenate([FILM[:, :2] * dx, flat])
    kind = np.concatenate([FILM[:, 2], np.full(len(flat), FLUID)]).astype(np.int32)
    s = load(c, x, kind, radius=h0)
    n = len(x)
    set_values(c.f.surface, np.full(n, int(surface), np.int32), c.f.capacity)
    configure(c.f, h0, "gaussian", "diffuse")
    build(c)
    status = c.f.stencil.to_numpy()[:n]
    film = np.flatnonzero(np.all(np.abs(s["x"]) < 1e-12, axis=1))[0]
    top = np.flatnonzero(np.all(np.abs(s["x"] - [1.0, 0.0]) < 1e-12, axis=1))[0]
    assert status[top] == STENCIL_QUADRATIC                  # a sound surface fit stays
    g, lap, nd = apply_all(c, 0.3 + 1.5 * s["x"][:, 0] - 0.7 * s["x"][:, 1])
    if surface:
        assert status[film] == STENCIL_LINEAR
        assert np.abs(g[film] - [1.5, -0.7]).max() < 1e-9
    else:
        assert status[film] == STENCIL_QUADRATIC
        cg = c.f.c_grad.to_numpy()[film, :c.f.nnbr.to_numpy()[film]]
        assert h0 * np.linalg.norm(cg, axis=1).sum() > 4 * MAX_AMPLIFICATION_QUADRATIC


@pytest.mark.parametrize("mode", MODES)
def test_collinear_neighbourhoods(mode):
    """Wall particles along a line only.

    Exactly collinear points fix no derivative across the line, so a linear fit is singular
    too: STENCIL_NONE (such a wall particle cannot carry a Neumann row).  Add one point off
    the line (a fluid particle just above it) or a second, perpendicular line (a corner made of
    wall particles only): the quadratic fit is singular (x y, or y (y - y1), vanish on the
    points), the linear one is not: STENCIL_LINEAR with exact linear gradients, no Laplacian.
    """
    c = core(2)
    f = c.f
    h0 = 0.25
    xs = np.round(np.arange(11) * 0.1, 12)
    line = np.stack([xs, np.zeros(11)], 1)                                  # y = 0
    above = np.array([[0.5, 0.1]])                                          # off the line
    ell = np.concatenate([np.stack([np.zeros(6), xs[:6]], 1)[1:],          # corner at (0, 3)
                          np.stack([xs[:6], np.zeros(6)], 1)]) + [0.0, 3.0]
    x = np.concatenate([line, above, ell])
    kind = np.full(len(x), WALL)
    kind[len(line)] = FLUID
    s = load(c, x, kind, radius=h0)
    configure(f, h0, "spline4", mode)
    counts = build(c)
    status = f.stencil.to_numpy()[:len(x)]
    y = s["x"][:, 1]
    # line points that see the fluid point (|x - 0.5| < 0.229) and the fluid point: linear
    sees = (np.abs(y) < 1e-12) & (np.hypot(s["x"][:, 0] - 0.5, 0.1) < h0)
    assert (status[sees] == STENCIL_LINEAR).all()
    assert status[(s["kind"] == FLUID)][0] == STENCIL_LINEAR
    assert (status[(np.abs(y) < 1e-12) & ~sees] == STENCIL_NONE).all()
    # the L-shaped corner: linear near the corner, the arms' far ends see one line only
    in_ell = y > 2.0
    near = in_ell & (np.abs(s["x"][:, 0]) + np.abs(y - 3.0) < h0 - 1e-9)
    assert (status[near] == STENCIL_LINEAR).all()
    assert (status[in_ell & ~near] != STENCIL_QUADRATIC).all()
    assert counts["quadratic"] == 0 and counts["linear"] == int((status == STENCIL_LINEAR).sum())
    lin = status == STENCIL_LINEAR
    for a, b in ((1.5, -0.7), (-2.0, 3.0)):
        g, lap, nd = apply_all(c, 0.3 + a * s["x"][:, 0] + b * s["x"][:, 1])
        assert np.abs(g[lin] - [a, b]).max() < 1e-10 * math.hypot(a, b)
        assert np.all(lap[lin] == 0.0)      # no Laplacian from a linear fit


# ----------------------------------------------------------------------------- convergence
def smooth(dim):
    def u(x):
        r = np.sin(np.pi * x[:, 0]) * np.cos(np.pi * x[:, 1])
        return r * np.cos(np.pi * x[:, 2]) if dim == 3 else r

    def grad(x):
        s, c = np.sin(np.pi * x), np.cos(np.pi * x)
        g = np.stack([np.pi * c[:, 0] * c[:, 1], -np.pi * s[:, 0] * s[:, 1]], 1)
        if dim == 3:
            g = np.concatenate([g * c[:, 2:3], (-np.pi * s[:, 0] * c[:, 1] * s[:, 2])[:, None]],
                               1)
        return g

    return u, grad, lambda x: -dim * np.pi ** 2 * u(x)


CONV_DX = {2: (0.1, 0.05, 0.025), 3: (1 / 8, 1 / 12, 1 / 16)}


def convergence(dim, weight, mode):
    """Max and RMS errors of gradient and Laplacian at 3 resolutions (box cloud, jittered)."""
    c = core(dim)
    ratio = RATIO[dim][weight]
    u, grad, lap = smooth(dim)
    rows = []
    for dx in CONV_DX[dim]:
        sc, x, kind, normal = box_cloud(dim, dx, ratio, jitter=0.2, seed=7, dummies=False)
        s = load(c, x, kind, normal, radius=ratio * dx)
        configure(c.f, ratio * dx, weight, mode)
        c.st.build()
        ok = c.f.stencil.to_numpy()[:len(x)] == STENCIL_QUADRATIC
        g, l, _ = apply_all(c, u(s["x"]))
        eg = np.linalg.norm(g - grad(s["x"]), axis=1)[ok] / np.pi
        el = np.abs(l - lap(s["x"]))[ok] / (dim * np.pi ** 2)
        rows.append((dx, eg.max(), math.sqrt((eg ** 2).mean()), el.max(),
                     math.sqrt((el ** 2).mean())))
    return np.array(rows)


def orders(rows):
    """Observed orders between successive resolutions, per error column."""
    h = rows[:, 0]
    return np.log(rows[:-1, 1:] / rows[1:, 1:]) / np.log(h[:-1] / h[1:])[:, None]


# Observed orders (box cloud without dummies, fluid jittered +-20 % dx, errors over every
# STENCIL_QUADRATIC particle, walls and corners included; gradient error |g - g_exact| / pi,
# Laplacian error / (dim pi^2); orders between successive resolutions):
#                      grad max    grad rms    lap max      lap rms
#   2D diffuse/gauss   1.96 1.93   1.79 1.89   0.91 0.83    1.48 1.46
#   2D full/spline4    1.68 1.96   2.03 1.93   0.57 0.48    0.95 1.02
#   3D diffuse/gauss   1.72 1.86   1.73 1.82   0.96 1.06    1.60 1.62
#   3D full/spline4    1.70 1.38   1.94 2.00   0.48 -0.05   0.74 0.80
# (2D dx = 0.1, 0.05, 0.025 at ratio 3.0; 3D dx = 1/8, 1/12, 1/16 at ratio 2.5.)
# The gradient is second order, the Laplacian first order in RMS (quadratic consistency gives
# O(h) truncation for second derivatives on an irregular cloud).  The *max* Laplacian error of
# full/spline4 barely converges (3D: 0.194, 0.159, 0.162 -- at interior fluid particles; the
# wall corners converge, 0.19 -> 0.13 -> 0.08): a finer jittered cloud samples worse local
# configurations, and the full-MLS Laplacian is more sensitive to them than the diffuse one.
# Bounds: about 0.2-0.3 below the smallest observed order, so that another jitter seed does not
# flip them; for the max Laplacian of full/spline4 only "does not grow by more than 10 %".
BOUNDS = {  # grad max, grad rms, lap max (None: no growth > 10 %), lap rms
    ("gaussian", "diffuse"): (1.5, 1.5, 0.6, 1.2),
    ("spline4", "full"): (1.2, 1.5, None, 0.6),
}


@pytest.mark.parametrize("dim", (2, 3))
@pytest.mark.parametrize("weight,mode", [("gaussian", "diffuse"), ("spline4", "full")])
def test_convergence(dim, weight, mode):
    rows = convergence(dim, weight, mode)
    p = orders(rows)
    print(f"\n{dim}D {mode}/{weight}\n", np.array2string(rows, precision=3),
          "\norders (grad max, grad rms, lap max, lap rms)\n", np.array2string(p, precision=2))
    for col, bound in enumerate(BOUNDS[(weight, mode)]):
        if bound is None:
            assert np.all(rows[1:, 1 + col] < 1.1 * rows[:-1, 1 + col]), rows
        else:
            assert p[:, col].min() >= bound, (col, p)
    assert rows[-1, 2] < 0.02 and rows[-1, 4] < 0.04    # finest: small errors in absolute terms
