"""Free-surface detection and wet/dry walls, on lattices whose answer is known."""
import numpy as np
import pytest

import math

from _core import box_cloud, configure, core, load
from taichi_fpm.constants import FLUID, WALL
from taichi_fpm.solver.surface import SurfaceDetector
from taichi_fpm.solver.weights import lattice_kernel_sum

DX, RATIO = 0.01, 3.0


@pytest.fixture(scope="module")
def detector():
    return SurfaceDetector(core(2).f)


def _flags(detector, x):
    """Surface flags of an all-fluid cloud.  The kernel-sum and asymmetry tests are switched
    off (sparse 0, beta 0.5), so the cone alone decides."""
    c = core(2)
    s = load(c, x, np.full(len(x), FLUID), radius=RATIO * DX)
    n0 = lattice_kernel_sum(2, RATIO, "gaussian")
    configure(c.f, RATIO * DX, "gaussian", "diffuse", n0=n0, beta=0.5, sparse=0.0,
              asymmetry=0.07, cone=math.cos(math.radians(45.0)))
    detector.detect(cones=True)
    surf = c.f.surface.to_numpy()[:len(x)]
    return {tuple(np.round(p / DX).astype(int)): int(f) for p, f in zip(s["x"], surf)}


def test_the_cone_flags_the_top_row_and_a_droplet_in_it_closes_it(detector):
    """A 21 x 8 block: the top row faces empty space, the rows below do not.  One droplet
    0.8 h0 above the middle of the top row closes that particle's cone (every counted
    neighbour does).  Particles under the top row stay interior either way."""
    block = np.array([(i, j) for i in range(21) for j in range(8)], float) * DX
    drop = np.array([[10 * DX, 7 * DX + 0.8 * RATIO * DX]])
    x = np.vstack([block, drop])
    top, below = (10, 7), (10, 6)
    plain = _flags(detector, block)
    assert plain[top] == 1 and plain[below] == 0
    blocked = _flags(detector, x)
    assert blocked[top] == 0                       # the droplet sits in the 45-degree cone
    inner = [k for k in plain if 2 <= k[0] <= 18 and 2 <= k[1] <= 5]
    assert all(blocked[k] == 0 and plain[k] == 0 for k in inner)


def _wall_flags(detector, x, kind, normal):
    """Wet (0) / dry (1) flags of the wall particles of a box cloud, and their positions."""
    c = core(2)
    s = load(c, x, kind, normal=normal, radius=RATIO * DX)
    configure(c.f, RATIO * DX, "gaussian", "diffuse", n0=lattice_kernel_sum(2, RATIO, "gaussian"),
              beta=0.97, sparse=0.8, asymmetry=0.07, cone=math.cos(math.radians(45.0)))
    detector.detect(cones=True)
    wall = s["kind"] == WALL
    return s["x"][wall], c.f.surface.to_numpy()[:len(s["x"])][wall]


def test_walls_under_water_are_wet_corners_included(detector):
    """A closed 0.2 m box, full, the fluid jittered by +-30 % dx: every wall point is under
    water, the four corners too."""
    sc, x, kind, normal = box_cloud(2, DX, RATIO, jitter=0.3, seed=0, upper=[0.2, 0.2])
    xw, dry = _wall_flags(detector, x, kind, normal)
    corner = np.all((xw < 0.5 * DX) | (xw > 0.2 - 0.5 * DX), axis=1)
    assert corner.sum() == 4
    assert not dry.any(), xw[dry == 1]


@pytest.mark.parametrize("gap", [0.5, 0.7, 0.9, 1.1, 1.5, 2.0])
def test_a_corner_is_judged_like_a_face(detector, gap):
    """The full box's fluid lattice held ``gap`` dx off the floor and the left wall (0.5: the
    lattice as built; more: water pulled back from the walls).  The floor corner is wet or dry
    as the faces beside it are (they turn dry together between 1.2 and 1.4 dx).  A count of
    fluid neighbours (the rule before, 6) kept the corner dry from 0.9 dx, faces wet: under
    0.18 m of water in the Lobovsky case, flipping its neighbours wet and dry."""
    sc, x, kind, normal = box_cloud(2, DX, RATIO, upper=[0.2, 0.2])
    x = x.copy()
    fl = kind == FLUID
    x[fl] += (gap - 0.5) * DX
    keep = ~fl | np.all(x < 0.2 - 0.4 * DX, axis=1)
    xw, dry = _wall_flags(detector, x[keep], kind[keep], normal[keep])
    def at(p):
        return int(dry[np.argmin(np.linalg.norm(xw - np.asarray(p), axis=1))])
    faces = {at([0.0, 0.1]), at([0.1, 0.0]), at([0.0, DX]), at([DX, 0.0])}
    assert faces == {int(gap > 1.3)}
    assert at([0.0, 0.0]) in faces


def test_walls_above_the_water_are_dry(detector):
    """The same box half full: walls more than h0 above the level are dry, those more than
    h0 below it wet, the floor's corners included."""
    sc, x, kind, normal = box_cloud(2, DX, RATIO, jitter=0.3, seed=3, upper=[0.2, 0.2])
    keep = (kind != FLUID) | (x[:, 1] < 0.1)
    xw, dry = _wall_flags(detector, x[keep], kind[keep], normal[keep])
    h0 = RATIO * DX
    assert dry[xw[:, 1] > 0.1 + h0].all()
    assert not dry[xw[:, 1] < 0.1 - h0].any()
