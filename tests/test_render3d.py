"""Tests of the headless 3D renderer (taichi_fpm.render.frame3d); no solver, no display, no Taichi needed."""

import math
import subprocess
import sys

import numpy as np
import pytest

from taichi_fpm.render import colormap
from taichi_fpm.render import Camera, Frame3D, VideoWriter, load_png, save_png

W, H = 320, 240
BG = np.array([255, 255, 255], dtype=np.uint8)
FLAT = dict(ambient=1.0, diffuse=0.0, specular=0.0)  # unshaded: exact colour-map colours


def axis_camera(fov=60.0):
    # looking along +x from (-1, 0, 0), z up: camera right = -y, camera up = +z, depth = x + 1
    return Camera(position=(-1.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), fov_deg=fov, up=(0, 0, 1))


def frame(cam=None, **kw):
    args = dict(resolution=(W, H), vmin=0.0, vmax=1.0, particle_radius=0.02, show_colorbar=False)
    args.update(FLAT)
    args.update(kw)
    return Frame3D(cam or axis_camera(), **args)


def rc(col_row):
    col, row = col_row
    return int(math.floor(row)), int(math.floor(col))


def covered(img):
    return np.any(img != BG, axis=2)


def test_image_shape_dtype_default_resolution():
    f = Frame3D(axis_camera(), particle_radius=0.01)
    img = f.draw(np.zeros((1, 3)), np.array([0.5]), time=0.0)
    assert img.shape == (720, 1280, 3)
    assert img.dtype == np.uint8 and img.flags["C_CONTIGUOUS"]


def test_point_on_axis_lands_at_image_centre():
    f = frame()
    np.testing.assert_allclose(f.to_pixel([[0.0, 0.0, 0.0]])[0], [W / 2, H / 2], atol=1e-9)
    np.testing.assert_allclose(f.to_pixel([[3.0, 0.0, 0.0]])[0], [W / 2, H / 2], atol=1e-9)
    img = f.draw(np.array([[0.0, 0.0, 0.0]]), np.array([1.0]))
    np.testing.assert_array_equal(img[H // 2, W // 2], f.lut[-1])
    # the disc is centred: its covered pixels' mean position is the centre pixel
    rows, cols = np.nonzero(covered(img))
    assert abs(rows.mean() - H // 2) < 0.01 and abs(cols.mean() - W // 2) < 0.01


def test_off_axis_point_at_analytic_pinhole_pixel():
    fov = 50.0
    f = frame(axis_camera(fov))
    p = np.array([[0.5, 0.2, 0.1]])  # depth 1.5, camera x = -0.2 (y points left), camera y = 0.1
    fpx = (H / 2) / math.tan(math.radians(fov) / 2)
    col, row = W / 2 + fpx * (-0.2) / 1.5, H / 2 - fpx * 0.1 / 1.5
    np.testing.assert_allclose(f.to_pixel(p)[0], [col, row], atol=1e-9)
    img = f.draw(p, np.array([0.0]))
    np.testing.assert_array_equal(img[rc((col, row))], f.lut[0])
    # an oblique camera against a hand-built orthonormal basis
    pos, tgt = np.array([1.0, -2.0, 1.5]), np.array([0.2, 0.3, 0.1])
    cam = Camera(pos, tgt, 40.0, up=(0, 0, 1))
    fw = (tgt - pos) / np.linalg.norm(tgt - pos)
    rt = np.cross(fw, [0, 0, 1])
    rt /= np.linalg.norm(rt)
    up = np.cross(rt, fw)
    q = np.array([0.4, 0.1, 0.3])
    d = q - pos
    fpx = (H / 2) / math.tan(math.radians(40.0) / 2)
    expect = [W / 2 + fpx * (d @ rt) / (d @ fw), H / 2 - fpx * (d @ up) / (d @ fw)]
    np.testing.assert_allclose(cam.project(q[None], (W, H))[0][0], expect, rtol=1e-12)


def test_nearer_sphere_occludes_farther_in_any_order():
    f = frame()
    near, far = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    for pts, vals in (([near, far], [0.0, 1.0]), ([far, near], [1.0, 0.0])):
        img = f.draw(np.array(pts), np.array(vals))
        np.testing.assert_array_equal(img[H // 2, W // 2], f.lut[0])  # the near one's colour
    # z-buffer: the image does not depend on the particle order
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.3, 0.3, (400, 3)) + [0.5, 0.0, 0.0]
    v = rng.random(400)
    g = frame(ambient=0.3, diffuse=0.7, specular=0.3)
    perm = rng.permutation(400)
    np.testing.assert_array_equal(g.draw(x, v), g.draw(x[perm], v[perm]))


def test_apparent_radius_shrinks_as_one_over_depth():
    f = frame(particle_radius=0.05)
    fpx = f.focal_px
    radii = []
    for depth in (1.0, 2.0, 4.0):
        img = f.draw(np.array([[depth - 1.0, 0.0, 0.0]]), np.array([0.5]))
        r = math.sqrt(covered(img).sum() / math.pi)
        assert abs(r - fpx * 0.05 / depth) < 0.6, (depth, r)
        radii.append(r)
    assert abs(radii[0] / radii[1] - 2.0) < 0.1 and abs(radii[1] / radii[2] - 2.0) < 0.2
    np.testing.assert_allclose(f.radius_px([[1.0, 0.0, 0.0]]), [fpx * 0.05 / 2.0])


def test_values_map_to_colormap_ends_and_clip():
    f = frame(vmin=-2.0, vmax=3.0, cmap="viridis")
    pts = np.array([[0.0, 0.3, 0.0], [0.0, 0.1, 0.0], [0.0, -0.1, 0.0], [0.0, -0.3, 0.0]])
    img = f.draw(pts, np.array([-2.0, 3.0, -10.0, 10.0]))
    lut = colormap("viridis")
    got = np.array([img[rc(p)] for p in f.to_pixel(pts)])
    np.testing.assert_array_equal(got, [lut[0], lut[-1], lut[0], lut[-1]])
    np.testing.assert_array_equal(f.value_to_color([-2.0, 3.0]), [lut[0], lut[-1]])
    # shaded spheres keep the hue: every pixel is the map colour times a shade (+ white highlight)
    g = frame(vmin=-2.0, vmax=3.0, cmap="viridis", ambient=0.3, diffuse=0.7, specular=0.0,
              particle_radius=0.1)
    img = g.draw(pts[:1], np.array([3.0]))
    px = img[covered(img)].astype(float)
    ratio = px / lut[-1].astype(float)
    assert np.all(np.ptp(ratio, axis=1) < 0.03) and ratio.max() > 0.9 and ratio.min() < 0.5


def test_points_behind_the_camera_are_not_drawn():
    f = frame()
    empty = f.draw(np.zeros((0, 3)), np.zeros(0))
    behind = np.array([[-2.0, 0.2, 0.1], [-1.0, 0.0, 0.0], [-1.0 + 0.01, 0.0, 0.0]])  # at/just in front
    img = f.draw(behind, np.ones(3))
    np.testing.assert_array_equal(img, empty)
    assert np.isnan(f.to_pixel(behind[:1])).all()
    # far outside the view: culled as well
    img = f.draw(np.array([[0.0, 50.0, 0.0], [0.0, 0.0, -50.0]]), np.ones(2))
    np.testing.assert_array_equal(img, empty)


def test_partly_visible_sphere_at_the_border():
    f = frame(particle_radius=0.2)
    rpx = f.focal_px * 0.2  # at depth 1
    xc = (W / 2 + 0.5 * rpx) / f.focal_px  # centre half a radius right of the image
    x = f.camera.position + f.camera.rotation.T @ np.array([xc, 0.0, 1.0])
    col = f.to_pixel(x[None])[0][0]
    assert col > W
    img = f.draw(x[None], np.array([1.0]))
    cov = covered(img)
    assert cov[:, -1].any() and not cov[:, : W // 2].any()
    assert abs(cov[H // 2].sum() - 0.5 * rpx) <= 1.5


def test_colorbar_and_time_label_drawn():
    f = frame(show_colorbar=True, field_label="pressure", unit="Pa", vmin=0.0, vmax=5000.0, cmap="turbo")
    a = f.draw(np.zeros((0, 3)), np.zeros(0), time=None)
    b = f.draw(np.zeros((0, 3)), np.zeros(0), time=0.4)
    c = f.draw(np.zeros((0, 3)), np.zeros(0), time=0.5, title="Dam break")
    bx, by, bw, bh = f.colorbar_rect
    assert bx + bw < W and by + bh <= H
    bar = a[by:by + bh, bx:bx + bw]
    assert len(np.unique(bar.reshape(-1, 3), axis=0)) > 50
    lut = colormap("turbo")
    assert np.abs(bar[0, bw // 2].astype(int) - lut[-1]).max() <= 8  # top = vmax
    assert np.abs(bar[-1, bw // 2].astype(int) - lut[0]).max() <= 8
    labels = a[by:by + bh, bx + bw + 2:]
    assert (labels.sum(axis=2) < 300).sum() > 50  # tick labels and unit label
    top = slice(0, H // 6)
    assert not np.array_equal(a[top], b[top])  # time label
    assert not np.array_equal(b[top, : W // 2], c[top, : W // 2])  # title (left)
    assert (b[top] != BG).any(axis=2).sum() > 30
    np.testing.assert_array_equal(a[H // 6:], c[H // 6:])  # text only at the top


def test_empty_particle_arrays():
    f = frame(container=((0.0, -0.2, -0.2), (0.5, 0.2, 0.2)), particle_radius=None)
    for x in (np.zeros((0, 3)), [], np.zeros(0)):
        img = f.draw(x, None, time=0.0)
        assert img.shape == (H, W, 3)
    assert f.particle_radius is None  # not estimated from nothing
    img = f.draw(np.zeros((0, 3)), np.zeros(0))
    assert img.shape == (H, W, 3)


def test_nan_values_and_positions_do_not_crash():
    f = frame()
    pts = np.array([[0.0, 0.2, 0.0], [0.0, -0.2, 0.0], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0]])
    with np.errstate(all="raise"):
        img = f.draw(pts, np.array([np.nan, 0.5, 0.2, 0.1]), time=0.1)
    nan_px = img[rc(f.to_pixel(pts[:1])[0])].astype(int)
    assert np.array_equal(nan_px, [255, 0, 255])  # NaN values: nan_color (magenta)
    assert np.abs(colormap("viridis").astype(int) - nan_px).sum(axis=1).min() > 100
    f.draw(pts[:2], np.array([np.inf, -np.inf]))  # clipped to the map ends
    f.draw(np.full((3, 3), np.nan), np.full(3, np.nan))  # all positions NaN: nothing drawn


def test_bad_camera_raises_clear_errors():
    with pytest.raises(ValueError, match="position equals target"):
        Camera((1.0, 2.0, 3.0), (1.0, 2.0, 3.0), 45.0)
    for fov in (0.0, 180.0, -10.0, 200.0, float("nan")):
        with pytest.raises(ValueError, match=r"fov_deg must lie in \(0, 180\)"):
            Camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), fov)
    with pytest.raises(ValueError, match="parallel"):
        Camera((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), 45.0, up=(0, 0, 1))
    with pytest.raises(ValueError, match="3 finite numbers"):
        Camera((0.0, 0.0), (1.0, 0.0, 0.0), 45.0)
    with pytest.raises(TypeError):
        Frame3D("not a camera")
    f = frame()
    with pytest.raises(ValueError):
        f.draw(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError):
        f.draw(np.zeros((3, 3)), np.zeros(4))


def test_container_edges_and_translucent_obstacle():
    cam = Camera((-1.0, -0.8, 0.7), (0.25, 0.0, 0.0), 50.0)
    box = ((0.0, -0.2, -0.2), (0.5, 0.2, 0.2))
    obst = ((0.3, -0.05, -0.2), (0.35, 0.05, -0.1))
    kw = dict(resolution=(W, H), show_colorbar=False, particle_radius=0.03, edge_color="#000000")
    f = Frame3D(cam, container=box, obstacles=[obst], **kw)
    img = f.draw(np.zeros((0, 3)), np.zeros(0))
    # a front top corner of the tank is drawn in the edge colour
    corner = f.to_pixel([[0.0, -0.2, 0.2]])[0]
    r, c = rc(corner)
    assert (img[r - 1:r + 2, c - 1:c + 2].sum(axis=2) == 0).any()
    # obstacle front faces are grey and translucent: a particle behind shows through, tinted
    centre = np.array([[0.325, 0.0, -0.15]])
    r, c = rc(f.to_pixel(centre)[0])
    face = img[r, c].astype(int)
    assert face[0] == face[1] == face[2] and 100 < face[0] < 250
    g = Frame3D(cam, container=box, obstacles=[obst], **kw, **FLAT)
    behind = centre + 0.5 * (centre - cam.position)  # on the same ray, behind the obstacle
    tinted = g.draw(behind, np.array([1.0]))[r, c].astype(int)
    bare = Frame3D(cam, **kw, **FLAT).draw(behind, np.array([1.0]))[r, c].astype(int)
    np.testing.assert_array_equal(bare, g.lut[-1])
    assert np.abs(tinted - bare).max() > 20 and np.abs(tinted - face).max() > 20
    # a particle in front of the obstacle is not tinted
    front = centre + 0.5 * (cam.position - centre)
    assert np.array_equal(g.draw(front, np.array([1.0]))[r, c], g.lut[-1])
    # an edge hidden by a particle is drawn faintly (hidden_edge_alpha) over it
    e = np.array([[0.25, -0.2, 0.2]])  # middle of the front top edge
    r, c = rc(f.to_pixel(e)[0])
    np.testing.assert_array_equal(g.draw(np.zeros((0, 3)), np.zeros(0))[r, c], [0, 0, 0])
    occluder = e + 0.2 * (cam.position - e)
    shown = g.draw(occluder, np.array([1.0]))[r, c].astype(float)
    np.testing.assert_allclose(shown, 0.75 * g.lut[-1], atol=1.0)  # default alpha 0.25, black edge
    h = Frame3D(cam, container=box, **kw, **FLAT, hidden_edge_alpha=0.0)
    np.testing.assert_array_equal(h.draw(occluder, np.array([1.0]))[r, c], h.lut[-1])
    # an edge in front of a particle is drawn over it
    behind_edge = e + 0.5 * (e - cam.position)
    np.testing.assert_array_equal(h.draw(behind_edge, np.array([1.0]))[r, c], [0, 0, 0])


def test_camera_fit_keeps_box_in_view():
    lo, hi = (0.0, 0.0, 0.0), (0.584, 0.146, 0.438)
    cam = Camera.fit(lo, hi, view_dir=(1.0, -1.5, 0.8), fov_deg=35.0, aspect=W / H, margin=1.1)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pix, depth = cam.project(corners, (W, H))
    assert np.all(depth > 0)
    assert np.all((pix[:, 0] >= 0) & (pix[:, 0] <= W) & (pix[:, 1] >= 0) & (pix[:, 1] <= H))
    # tight: some corner touches the (margin-shrunk) border
    half = np.abs(pix - [W / 2, H / 2]) / [W / 2, H / 2]
    assert abs(half.max() - 1 / 1.1) < 1e-6


def test_png_and_mp4_output(tmp_path):
    f = frame(show_colorbar=True, container=((0.0, -0.3, -0.3), (0.6, 0.3, 0.3)))
    rng = np.random.default_rng(1)
    x = rng.uniform([0.05, -0.25, -0.25], [0.55, 0.25, 0.0], (300, 3))
    img = f.draw(x, x[:, 2] + 0.25, time=0.4, title="png")
    path = save_png(img, tmp_path / "sub" / "frame3d.png")
    np.testing.assert_array_equal(load_png(path), img)
    pytest.importorskip("imageio_ffmpeg")
    with VideoWriter(tmp_path / "movie3d.mp4", fps=10) as vw:
        for k in range(3):
            vw.append(f.draw(x + [0.0, 0.0, 0.02 * k], x[:, 2], 0.1 * k))
    assert vw.n_frames == 3 and (tmp_path / "movie3d.mp4").stat().st_size > 1000


def test_many_particles_fast_enough_and_no_taichi_import():
    code = ("import sys, time, numpy as np; from taichi_fpm.render import Camera, Frame3D;"
            "f = Frame3D(Camera((-1, -1, 1), (0.5, 0.5, 0.5), 40), resolution=(640, 360), particle_radius=0.01);"
            "x = np.random.default_rng(0).random((20000, 3)); f.draw(x, x[:, 2], 0.0);"
            "t = time.perf_counter(); f.draw(x, x[:, 2], 0.0); dt = time.perf_counter() - t;"
            "print('taichi' in sys.modules, 'matplotlib' in sys.modules, dt)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    ti, mpl, dt = out.stdout.split()
    assert ti == "False" and mpl == "False"
    assert float(dt) < 1.0  # generous: ~0.02 s here
