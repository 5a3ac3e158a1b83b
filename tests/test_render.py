"""Tests of the headless 2D renderer (taichi_fpm.render); no solver, no display needed."""

import subprocess
import sys

import numpy as np
import pytest

from taichi_fpm.render import (
    Frame2D,
    VideoWriter,
    available_colormaps,
    colormap,
    load_png,
    nice_ticks,
    save_png,
)

WHITE = np.array([255, 255, 255], dtype=np.uint8)


def small_frame(**kw):
    args = dict(view_lo=(0.0, 0.0), view_hi=(2.0, 1.0), resolution=(640, 360),
                vmin=0.0, vmax=1.0, particle_diameter=0.04)
    args.update(kw)
    return Frame2D(**args)


def pixel_of(f, x, y):
    col, row = f.to_pixel(np.array([[x, y]]))[0]
    return int(np.floor(row)), int(np.floor(col))


def test_frame_shape_dtype_default_resolution():
    f = Frame2D((0.0, 0.0), (1.6, 0.9))
    img = f.draw(np.zeros((0, 2)), np.zeros(0), 0.0)
    assert img.shape == (720, 1280, 3)
    assert img.dtype == np.uint8
    assert img.flags["C_CONTIGUOUS"]
    x0, y0, pw, ph = f.plot_rect
    # letterbox keeps the aspect ratio of the world box
    assert abs(pw / ph - 1.6 / 0.9) < 0.02
    assert 0 <= x0 and x0 + pw <= 1280 and 0 <= y0 and y0 + ph <= 720


def test_disc_at_known_position_y_up():
    f = small_frame()
    img = f.draw(np.array([[0.5, 0.25]]), np.array([1.0]), time=None)
    r, c = pixel_of(f, 0.5, 0.25)
    top = f.lut[-1]
    np.testing.assert_array_equal(img[r, c], top)
    # disc radius ~ 0.02 m * scale px: neighbours within the disc are coloured too
    rad = 0.02 * f.scale
    assert rad > 3
    for dr, dc in [(2, 0), (-2, 0), (0, 2), (0, -2)]:
        np.testing.assert_array_equal(img[r + dr, c + dc], top)
    # y up: the particle is in the lower half of the plot area, the mirror position is empty
    x0, y0, pw, ph = f.plot_rect
    assert r > y0 + ph / 2
    r_m, c_m = pixel_of(f, 0.5, 0.75)
    np.testing.assert_array_equal(img[r_m, c_m], WHITE)
    # outside the disc it is background
    np.testing.assert_array_equal(img[r, c + int(rad) + 3], WHITE)
    # expected centre from the definition: world -> pixel
    assert c == int(np.floor(x0 + 0.5 * f.scale))
    assert r == int(np.floor(y0 + (1.0 - 0.25) * f.scale))


def test_vmin_vmax_map_to_colormap_ends_and_clip():
    f = small_frame(vmin=-2.0, vmax=3.0, cmap="viridis")
    pts = np.array([[0.25, 0.5], [0.75, 0.5], [1.25, 0.5], [1.75, 0.5]])
    img = f.draw(pts, np.array([-2.0, 3.0, -10.0, 10.0]), time=0.0)
    lut = colormap("viridis")
    got = np.array([img[pixel_of(f, *p)] for p in pts])
    np.testing.assert_array_equal(got[0], lut[0])
    np.testing.assert_array_equal(got[1], lut[-1])
    np.testing.assert_array_equal(got[2], lut[0])  # clipped below
    np.testing.assert_array_equal(got[3], lut[-1])  # clipped above
    # the viridis ends: dark purple and yellow
    assert lut[0][2] > lut[0][1] and lut[-1][0] > 200 and lut[-1][1] > 200
    # value_to_color agrees with what is drawn
    np.testing.assert_array_equal(f.value_to_color([-2.0, 3.0]), got[:2])


def test_colorbar_region_nonblank():
    f = small_frame(field_label="pressure", unit="Pa", vmin=0.0, vmax=5000.0, cmap="turbo")
    img = f.draw(np.zeros((0, 2)), np.zeros(0), time=0.4)
    bx, by, bw, bh = f.colorbar_rect
    assert bx + bw < img.shape[1] and by + bh <= img.shape[0]
    bar = img[by:by + bh, bx:bx + bw]
    assert len(np.unique(bar.reshape(-1, 3), axis=0)) > 50
    lut = colormap("turbo")
    # top of the bar is vmax, bottom vmin
    assert np.abs(bar[0, bw // 2].astype(int) - lut[-1]).max() <= 8
    assert np.abs(bar[-1, bw // 2].astype(int) - lut[0]).max() <= 8
    # tick labels and the unit label right of the bar: dark text pixels
    labels = img[by:by + bh, bx + bw + 2:]
    assert (labels.sum(axis=2) < 300).sum() > 100


def test_time_and_title_text_drawn():
    f = small_frame()
    a = f.draw(np.zeros((0, 2)), np.zeros(0), time=None)
    b = f.draw(np.zeros((0, 2)), np.zeros(0), time=0.4)
    c = f.draw(np.zeros((0, 2)), np.zeros(0), time=0.4, title="Dam break")
    d = f.draw(np.zeros((0, 2)), np.zeros(0), time=0.5, title="Dam break")
    y0 = f.plot_rect[1]
    assert not np.array_equal(a[:y0], b[:y0])
    assert not np.array_equal(b[:y0], c[:y0])
    assert not np.array_equal(c[:y0], d[:y0])
    # text only above the plot area; the plot area itself is untouched
    np.testing.assert_array_equal(a[y0:], d[y0:])


def test_solids_drawn_grey_over_particles():
    wall = ((0.9, 0.0), (1.1, 0.5))
    f = small_frame(solids=[wall, ((0.0, 0.0), (2.0, 1e-4))])  # thin floor still visible
    img = f.draw(np.array([[1.0, 0.25]]), np.array([0.5]), time=None)
    r, c = pixel_of(f, 1.0, 0.25)
    px = img[r, c].astype(int)
    assert px[0] == px[1] == px[2] and 60 < px[0] < 220  # grey wall on top of the particle
    x0, y0, pw, ph = f.plot_rect
    floor = img[y0 + ph - 1, x0 + 5:x0 + pw - 5].astype(int)
    assert np.all(floor[:, 0] == floor[:, 1]) and np.all(floor[:, 0] < 220)


def test_per_frame_solids_are_turned_polygons_instead_of_the_boxes():
    f = small_frame(solids=[((0.0, 0.0), (0.2, 0.2))])
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    square = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]) @ \
        np.array([[c, -s], [s, c]]).T + [1.5, 0.5]
    img = f.draw(np.zeros((0, 2)), np.zeros(0), solids=[square])

    def grey(x, y):
        px = img[pixel_of(f, x, y)].astype(int)
        return px[0] == px[1] == px[2] and px[0] < 220
    assert grey(1.5, 0.5) and grey(1.5 + 0.13, 0.5)   # centre; its corner now on +x (0.141)
    assert not grey(1.5 + 0.09, 0.5 + 0.09)           # the unturned corner is outside
    assert not grey(0.1, 0.1)                          # the constructor's box is not drawn...
    img = f.draw(np.zeros((0, 2)), np.zeros(0))
    assert grey(0.1, 0.1)                              # ...but is without per-frame solids


def test_nan_values_do_not_crash_and_have_distinct_colour():
    f = small_frame()
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [np.nan, 0.5]])
    with np.errstate(all="raise"):
        img = f.draw(pts, np.array([np.nan, 0.5, 0.2]), time=0.1)
    nan_px = img[pixel_of(f, 0.5, 0.5)].astype(int)
    assert np.array_equal(nan_px, [255, 0, 255])
    dist = np.abs(colormap("viridis").astype(int) - nan_px).sum(axis=1)
    assert dist.min() > 100
    # all-NaN and inf values also work
    f.draw(pts[:2], np.array([np.nan, np.inf]), time=0.2)


def test_particles_outside_view_and_auto_diameter():
    f = Frame2D((0.0, 0.0), (1.0, 1.0), resolution=(320, 240))  # particle_diameter=None
    rng = np.random.default_rng(0)
    x = rng.uniform(-2.0, 3.0, size=(2000, 2))
    img = f.draw(x, rng.random(2000), time=1.0)
    assert img.shape == (240, 320, 3)
    assert f.particle_diameter > 0
    # nothing drawn outside the plot area: margins outside axes/labels stay background
    x0, y0, pw, ph = f.plot_rect
    assert np.all(img[y0 + 2:y0 + ph - 2, x0 + pw + 2:f.colorbar_rect[0] - 2] == 255)


def test_bad_input_shapes():
    f = small_frame()
    with pytest.raises(ValueError):
        f.draw(np.zeros((3, 3)), np.zeros(3), 0.0)
    with pytest.raises(ValueError):
        f.draw(np.zeros((3, 2)), np.zeros(4), 0.0)
    with pytest.raises(ValueError):
        Frame2D((1.0, 0.0), (0.0, 1.0))
    # values=None: uniform colour
    img = f.draw(np.array([[1.0, 0.5]]), None, 0.0)
    np.testing.assert_array_equal(img[pixel_of(f, 1.0, 0.5)], f.lut[128])


def test_save_png_roundtrip(tmp_path):
    f = small_frame()
    rng = np.random.default_rng(1)
    img = f.draw(rng.random((500, 2)) * [2.0, 1.0], rng.random(500), 0.4, title="roundtrip")
    path = save_png(img, tmp_path / "sub" / "frame.png")
    assert path.exists() and path.stat().st_size > 0
    back = load_png(path)
    np.testing.assert_array_equal(back, img)
    from PIL import Image

    with Image.open(path) as im:
        assert im.size == (640, 360) and im.mode == "RGB"


def test_mp4_written_and_readable(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    f = Frame2D((0.0, 0.0), (2.0, 1.0), resolution=(321, 181), particle_diameter=0.05)  # odd size
    path = tmp_path / "movie.mp4"
    rng = np.random.default_rng(2)
    x = rng.random((300, 2)) * [0.5, 1.0]
    with VideoWriter(path, fps=10) as vw:
        for k in range(10):
            vw.append(f.draw(x + [0.1 * k, 0.0], x[:, 1], 0.1 * k))
        assert vw.n_frames == 10
    vw.close()  # second close is a no-op
    with pytest.raises(RuntimeError):
        vw.append(np.zeros((180, 320, 3), np.uint8))
    assert path.exists() and path.stat().st_size > 1000
    reader = imageio.get_reader(str(path), format="FFMPEG")
    try:
        frames = [fr for fr in reader]
    finally:
        reader.close()
    assert len(frames) == 10
    assert frames[0].shape == (182, 322, 3)  # padded to even size for yuv420p
    # content survives encoding (first frame: white plot area around the particles)
    assert frames[0].mean() > 150


def test_video_writer_rejects_size_change(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    vw = VideoWriter(tmp_path / "a.mp4", fps=5)
    vw.append(np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ValueError):
        vw.append(np.zeros((32, 64, 3), np.uint8))
    vw.close()
    vw.close()


def test_colormaps_match_reference_when_matplotlib_available():
    names = available_colormaps()
    for n in ("viridis", "plasma", "turbo", "coolwarm"):
        assert n in names
    for n in names:
        lut = colormap(n)
        assert lut.shape == (256, 3) and lut.dtype == np.uint8
    np.testing.assert_array_equal(colormap("viridis_r"), colormap("viridis")[::-1])
    mpl = pytest.importorskip("matplotlib")
    for n in ("viridis", "plasma", "inferno", "magma", "turbo", "coolwarm"):
        ref = np.rint(mpl.colormaps[n](np.arange(256))[:, :3] * 255)
        assert np.abs(colormap(n).astype(int) - ref).max() <= 3, n


def test_nice_ticks():
    np.testing.assert_allclose(nice_ticks(0.0, 1.0, 6), [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    t = nice_ticks(-0.05, 3.25, 6)
    assert t[0] >= -0.05 and t[-1] <= 3.25 and 0.0 in t
    assert len(nice_ticks(5.0, 5.0)) == 1


def test_render_module_does_not_import_matplotlib():
    code = "import sys, taichi_fpm.render as r; r.Frame2D((0,0),(1,1),resolution=(200,150)).draw([[0.5,0.5]],[0.5],0.0);" \
           "print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
