"""The empty-cone test of free-surface detection, on a lattice whose answer is known."""
import numpy as np
import pytest

import math

from _core import configure, core, load
from taichi_fpm.constants import FLUID
from taichi_fpm.solver.surface import SurfaceDetector
from taichi_fpm.solver.weights import lattice_kernel_sum

DX, RATIO = 0.01, 3.0


@pytest.fixture(scope="module")
def detector():
    return SurfaceDetector(core(2).f)


def _flags(detector, x, cone_spray):
    """Surface flags of an all-fluid cloud.  The kernel-sum and asymmetry tests are switched
    off (sparse 0, beta 0.5), so the cone alone decides."""
    c = core(2)
    s = load(c, x, np.full(len(x), FLUID), radius=RATIO * DX)
    n0 = lattice_kernel_sum(2, RATIO, "gaussian")
    configure(c.f, RATIO * DX, "gaussian", "diffuse", n0=n0, beta=0.5, sparse=0.0,
              asymmetry=0.07, min_wet=6, cone=math.cos(math.radians(45.0)),
              cone_all=0, cone_fluid=0, cone_spray=cone_spray)
    detector.detect(cones=True)
    surf = c.f.surface.to_numpy()[:len(x)]
    return {tuple(np.round(p / DX).astype(int)): int(f) for p, f in zip(s["x"], surf)}


def test_a_droplet_above_closes_the_cone_unless_spray_is_ignored(detector):
    """A 21 x 8 block: the top row faces empty space, the rows below do not.  One droplet
    0.8 h0 above the middle of the top row (kernel sum 1.05, 0.23 n0) closes that particle's
    cone; with cone_spray = 0.5 it no longer does.  Particles under the top row stay interior
    either way: their neighbours above are water (kernel sums over 0.5 n0), not spray."""
    block = np.array([(i, j) for i in range(21) for j in range(8)], float) * DX
    drop = np.array([[10 * DX, 7 * DX + 0.8 * RATIO * DX]])
    x = np.vstack([block, drop])
    top, below = (10, 7), (10, 6)
    plain = _flags(detector, block, 0.0)
    assert plain[top] == 1 and plain[below] == 0
    blocked = _flags(detector, x, 0.0)
    assert blocked[top] == 0                       # the droplet sits in the 45-degree cone
    ignored = _flags(detector, x, 0.5)
    assert ignored[top] == 1 and ignored[below] == 0
    inner = [k for k in plain if 2 <= k[0] <= 18 and 2 <= k[1] <= 5]
    assert all(ignored[k] == 0 for k in inner)
