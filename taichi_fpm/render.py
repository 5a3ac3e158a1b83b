"""Headless 2D renderer for particle fields (PNG frames and MP4 videos).

The renderer is deliberately decoupled from the solver: it only takes plain
numpy arrays (positions in metres and one scalar per particle), so it can be
used for live output, for post-processing of saved snapshots, or in tests.

Example
-------
>>> frame = Frame2D(view_lo=(0.0, 0.0), view_hi=(3.22, 1.0), vmax=3.0,
...                 solids=[((-0.02, -0.02), (3.24, 0.0))], particle_diameter=0.01)
>>> img = frame.draw(x, speed, time=0.4, title="Dam break")   # (720, 1280, 3) uint8
>>> save_png(img, "renders/dam_break_0040.png")
>>> with VideoWriter("renders/dam_break.mp4", fps=30) as video:
...     for x, speed, t in snapshots:
...         video.append(frame.draw(x, speed, t))

Implementation notes
--------------------
* Everything that does not change between frames (axes, ticks, labels, the
  colour bar, the solid walls) is rasterised once in ``Frame2D.__init__``.
* A frame is a packed ``uint32`` RGBA image.  Particles are splatted as a
  precomputed disc stamp (pixel offsets within the disc radius) with a single
  vectorised fancy-index assignment, so the cost is O(N * stamp size).
* Colour maps are small embedded lookup tables (sampled from the reference
  matplotlib maps every 5th of 256 entries, max. error < 4/255) that are
  linearly interpolated to 256 entries; matplotlib is *not* needed.
* Text is drawn with Pillow (scalable default font with Pillow >= 10.1,
  otherwise the bitmap default font).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "Frame2D",
    "VideoWriter",
    "save_png",
    "load_png",
    "colormap",
    "available_colormaps",
    "nice_ticks",
]

# --------------------------------------------------------------------------
# colour maps
# --------------------------------------------------------------------------

# Control points are the reference 256-entry tables at indices 0, 5, ..., 255,
# hex encoded (RRGGBB); they are linearly interpolated back to 256 entries.
_CMAP_HEX: Dict[str, Tuple[str, ...]] = {
    "viridis": (  # max abs error vs. reference LUT: 0.9/255
        "44015446085c471063481769481d6f482475472a7a46307e453781433d844142873f4889"
        "3d4e8a3a538b38598c355e8d33638d31688e2e6d8e2c718e2a768e297b8e27808e25848e"
        "23898e218e8d20928c1f978b1e9c891fa18821a58524aa8328ae802eb37c35b7793dbc74"
        "46c06f50c46a5ac86465cb5e70cf577cd25089d54895d840a2da37b0dd2fbddf26cae11f"
        "d8e219e5e419f1e51dfde725"
    ),
    "plasma": (  # max abs error vs. reference LUT: 2.0/255
        "0d08871b068d2605912f059638049a41049d4903a05102a35901a56100a76900a87100a8"
        "7801a88004a88707a68e0ca49511a19c179ea21d9aa82296ae2892b42e8dba3388bf3984"
        "c43e7fc9447acd4a76d24f71d6556dda5b69de6164e26660e66c5ce97257ed7953f07f4f"
        "f3854bf58c46f79342f99a3efba139fca835fdaf31feb72dfebe2afdc627fcce25fbd724"
        "f8df25f6e826f3f027f0f921"
    ),
    "inferno": (  # max abs error vs. reference LUT: 1.1/255
        "00000402020c0504170a072210092d160b391e0c45260c512f0a5b380962400a67490b6a"
        "510e6c59106e61136e69166e71196e781c6d801f6c88226a902568982766a02a63a82e5f"
        "b0315bb73557bf3952c63d4dcc4248d34743d94d3ddf5337e45a31e9612bed6925f1711f"
        "f47918f78212f98b0bfa9407fb9d07fca60cfcb014fbba1ffac42af8cd37f6d746f4e156"
        "f2ea69f2f27df5f992fcffa4"
    ),
    "magma": (  # max abs error vs. reference LUT: 0.8/255
        "00000402020b0504160907200e0b2b140e361a104221114e29115a311165390f6e420f75"
        "4a107952137c5a167e6219806a1c81721f81792282812581892881912b81992d80a1307e"
        "aa337db2357bba3878c23b75ca3e72d2426fd9466be04c67e75263ec5860f1605df4695c"
        "f7725cf97b5dfb8560fc8e64fd9869fea16efeaa74feb47bfebd82fec68afecf92fed89a"
        "fde2a3fdebacfcf4b6fcfdbf"
    ),
    "cividis": (  # max abs error vs. reference LUT: 3.9/255
        "00224e002656002a5f002d68003070083370163770203a6f273e6e2e416d34456c3a486c"
        "3f4c6c444f6c49536c4e566c535a6d575d6d5c616e60646f656870696b716d6f72727274"
        "7676767a7a787e7d788381798885788d8878928c789690779b9476a09875a59c74aaa073"
        "afa471b5a86fbaac6dbfb06bc4b468c9b965cfbd62d4c15fdac65bdfca57e5cf52ead34c"
        "f0d846f6dd3ffce236fee838"
    ),
    "turbo": (  # max abs error vs. reference LUT: 0.9/255
        "30123b36215f3b2f803f3e9c424bb54559cb4666dd4773eb4680f6458cfd4099ff38a5fb"
        "2fb2f427bee91fc9dd1ad4d018ddc21ae4b622ebaa2ff19b3ff68a52fa7a65fd6979fe59"
        "8bff4b9cfe40a9fb39b7f735c3f134d0ea34dbe236e5d938eecf3af5c53afaba39fdae35"
        "fea130fe932afc8423f9751df46617ef5811e84b0ce14109d83706ce2d04c32503b71d02"
        "a916019b0f018b09027a0403"
    ),
    "coolwarm": (  # max abs error vs. reference LUT: 1.8/255
        "3b4cc04055c8465ecf4c66d6536edd5977e35f7fe86687ed6c8ff17396f57a9df881a4fb"
        "88abfd8fb1fe96b7ff9dbdffa3c2feaac7fdb1cbfcb7cff9bed2f6c4d5f3cad8efcfdaea"
        "d5dbe5dadce0dfdbd9e4d9d2e9d5cbedd2c3f0cdbbf2c9b4f5c4acf6bea4f7b89cf7b194"
        "f7aa8cf6a385f59c7df39475f08b6eed8366e97a5fe57058e16751dc5d4ad65244d0473d"
        "ca3b37c32e31bb1b2cb40426"
    ),
    "rdbu_r": (  # max abs error vs. reference LUT: 2.5/255
        "0530610a3b7010457e15508d1b5a9c2065ab276eb02e77b53480b93b88be4291c24f9bc7"
        "5fa5cd6eaed27eb8d78dc2dc9bc9e0a7d0e4b3d6e8c0dcebcce2efd5e7f1ddebf2e4eef4"
        "ecf2f5f3f5f6f8f4f2f9efe9fae9dffbe4d6fcdecdfcd7c2fbccb4f9c2a7f7b799f5ac8b"
        "f2a17fec9374e6866ae17860db6b55d55d4cce4f45c6413ebf3338b82531b1182ba21328"
        "930e2684092476052167001f"
    ),
}

_CMAP_ALIASES = {"rdbu": "rdbu_r", "diverging": "coolwarm", "grey": "gray", "greys": "gray"}

_LUT_CACHE: Dict[str, np.ndarray] = {}


def available_colormaps() -> Tuple[str, ...]:
    """Names accepted by :func:`colormap` (case-insensitive)."""
    return tuple(sorted(list(_CMAP_HEX) + ["gray"]))


def colormap(cmap: Union[str, np.ndarray, Sequence] = "viridis", n: int = 256) -> np.ndarray:
    """Return a colour map as an ``(n, 3)`` uint8 lookup table.

    ``cmap`` is either a name (see :func:`available_colormaps`; append ``_r``
    to reverse a map) or an array-like of RGB control points, uint8 (0..255)
    or float (0..1), which is linearly interpolated to ``n`` entries.
    """
    if isinstance(cmap, str):
        key = cmap.strip().lower()
        key = _CMAP_ALIASES.get(key, key)
        cache_key = f"{key}:{n}"
        if cache_key in _LUT_CACHE:
            return _LUT_CACHE[cache_key].copy()
        reverse = False
        if key not in _CMAP_HEX and key != "gray" and key.endswith("_r"):
            key, reverse = key[:-2], True
            key = _CMAP_ALIASES.get(key, key)
        if key == "gray":
            pts = np.array([[0, 0, 0], [255, 255, 255]], dtype=np.float64)
        elif key in _CMAP_HEX:
            s = "".join(_CMAP_HEX[key])
            pts = np.frombuffer(bytes.fromhex(s), dtype=np.uint8).reshape(-1, 3).astype(np.float64)
        else:
            raise ValueError(f"unknown colour map {cmap!r}; available: {', '.join(available_colormaps())}")
        if reverse:
            pts = pts[::-1]
        lut = _interp_lut(pts, n)
        _LUT_CACHE[cache_key] = lut
        return lut.copy()
    pts = np.asarray(cmap, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4) or pts.shape[0] < 2:
        raise ValueError("a custom colour map must be an (M, 3) array of RGB control points, M >= 2")
    pts = pts[:, :3]
    if pts.max() <= 1.0:
        pts = pts * 255.0
    return _interp_lut(pts, n)


def _interp_lut(pts: np.ndarray, n: int) -> np.ndarray:
    tp = np.linspace(0.0, 1.0, pts.shape[0])
    t = np.linspace(0.0, 1.0, n)
    lut = np.stack([np.interp(t, tp, pts[:, c]) for c in range(3)], axis=1)
    return np.clip(np.rint(lut), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------

def _pack(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB -> (...) uint32 packed RGBA (native byte order, alpha 255)."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    rgba = np.empty(rgb.shape[:-1] + (4,), dtype=np.uint8)
    rgba[..., :3] = rgb
    rgba[..., 3] = 255
    return rgba.view(np.uint32)[..., 0]


def _unpack(packed: np.ndarray) -> np.ndarray:
    """(H, W) uint32 packed -> contiguous (H, W, 3) uint8."""
    packed = np.ascontiguousarray(packed)
    return np.ascontiguousarray(packed.view(np.uint8).reshape(packed.shape + (4,))[..., :3])


def _rgb(color) -> Tuple[int, int, int]:
    if isinstance(color, str):
        s = color.lstrip("#")
        if len(s) != 6:
            raise ValueError(f"colour {color!r} must be '#rrggbb'")
        return tuple(int(s[i:i + 2], 16) for i in (0, 2, 4))  # type: ignore[return-value]
    c = [float(v) for v in color][:3]
    if len(c) != 3:
        raise ValueError(f"colour {color!r} must have 3 components")
    if max(c) <= 1.0 and any(0.0 < v < 1.0 for v in c):
        c = [v * 255.0 for v in c]
    return tuple(int(round(min(max(v, 0.0), 255.0))) for v in c)  # type: ignore[return-value]


def nice_ticks(lo: float, hi: float, target: int = 5) -> np.ndarray:
    """'Nice' tick values (steps of 1, 2, 2.5 or 5 times a power of ten) within [lo, hi]."""
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return np.array([])
    if hi < lo:
        lo, hi = hi, lo
    span = hi - lo
    if span <= 0.0:
        return np.array([lo])
    raw = span / max(target - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = mag
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * mag >= raw * 0.999:
            step = m * mag
            break
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    ticks = np.arange(first, last + 1) * step
    ticks[np.abs(ticks) < step * 1e-9] = 0.0
    return ticks


def _tick_labels(ticks: np.ndarray) -> list:
    if len(ticks) == 0:
        return []
    amax = float(np.max(np.abs(ticks)))
    step = float(np.min(np.diff(ticks))) if len(ticks) > 1 else (amax or 1.0)
    if amax >= 1e5 or (0.0 < amax < 1e-3):
        return [f"{t:.3g}" for t in ticks]
    dec = max(0, -int(math.floor(math.log10(step) + 1e-9))) if step > 0 else 0
    # steps like 0.25 need one more decimal than their magnitude suggests
    if step > 0 and abs(round(step * 10 ** dec) - step * 10 ** dec) > 1e-6:
        dec += 1
    return [f"{t + 0.0:.{dec}f}" for t in ticks]


_FONT_CACHE: Dict[int, object] = {}


def _font(size: int):
    from PIL import ImageFont

    size = int(size)
    if size not in _FONT_CACHE:
        font = None
        for path in _font_candidates():
            try:
                font = ImageFont.truetype(path, size)
                break
            except (OSError, ImportError):
                continue
        if font is None:
            try:
                font = ImageFont.load_default(size=size)  # Pillow >= 10.1 (FreeType)
            except TypeError:  # older Pillow: fixed-size bitmap font
                font = ImageFont.load_default()
        _FONT_CACHE[size] = font
    return _FONT_CACHE[size]


def _font_candidates() -> list:
    """DejaVu Sans (full Unicode coverage, e.g. for '—', '°', 'ρ') from the system
    font path or matplotlib's bundled copy (located without importing matplotlib)."""
    paths = ["DejaVuSans.ttf"]  # resolved by FreeType/Pillow in the system font folders
    try:
        import importlib.util

        spec = importlib.util.find_spec("matplotlib")
        for loc in (spec.submodule_search_locations or []) if spec else []:
            paths.append(str(Path(loc) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"))
    except (ImportError, ValueError):
        pass
    return paths


def _text_rgb(text: str, font, fg, bg, rotate: bool = False) -> np.ndarray:
    """Rasterise a line of text on a solid background -> (h, w, 3) uint8."""
    from PIL import Image, ImageDraw

    try:
        ascent, descent = font.getmetrics()
        height = ascent + descent
    except AttributeError:  # bitmap font
        height = font.getbbox("Ag")[3]
    left, _, right, _ = font.getbbox(text) if text else (0, 0, 0, 0)
    width = max(1, int(math.ceil(right - min(left, 0))) + 1)
    img = Image.new("RGB", (width, int(height) + 1), tuple(bg))
    ImageDraw.Draw(img).text((-min(left, 0), 0), text, font=font, fill=tuple(fg))
    if rotate:
        img = img.rotate(90, expand=True)
    return np.asarray(img, dtype=np.uint8)


def _blit(dst: np.ndarray, patch: np.ndarray, x: int, y: int) -> None:
    """Copy a 2D (packed) or 3D patch into dst at column x, row y, clipped."""
    h, w = patch.shape[:2]
    H, W = dst.shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + w, W), min(y + h, H)
    if x1 <= x0 or y1 <= y0:
        return
    dst[y0:y1, x0:x1] = patch[y0 - y:y1 - y, x0 - x:x1 - x]


def color_index(values, vmin: float, vmax: float) -> np.ndarray:
    """Scalar values -> indices into a 257-entry palette (0..255: colour map, 256: NaN).

    vmin maps to 0, vmax to 255 (rounded; values outside are clipped to the
    ends).  Shared by :class:`Frame2D` and :class:`taichi_fpm.render3d.Frame3D`.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)  # not modified
    span = vmax - vmin
    inv = 255.0 / span if span != 0.0 else 0.0
    t = (v - vmin) * inv
    nan = np.isnan(t)
    has_nan = bool(nan.any())
    if has_nan:
        t[nan] = 0.0
    np.clip(t, 0.0, 255.0, out=t)
    t += 0.5
    idx = t.astype(np.intp)
    np.minimum(idx, 255, out=idx)
    if has_nan:
        idx[nan] = 256
    return idx


def _fit_ticks(lo: float, hi: float, length_px: float, label_px, target: int, fs: float) -> np.ndarray:
    """Most 'nice' ticks (<= target) in [lo, hi] whose spacing along an axis of
    ``length_px`` pixels leaves room for the labels (``label_px(ticks)`` px each,
    plus 0.8 font sizes)."""
    best = nice_ticks(lo, hi, 2)
    for n in range(target, 1, -1):
        t = nice_ticks(lo, hi, n)
        if len(t) < 2:
            return t
        step_px = (t[1] - t[0]) / (hi - lo) * length_px
        if step_px >= label_px(t) + 0.8 * fs:
            return t
        best = t
    return best


def _colorbar_label(field_label: str, unit: str) -> str:
    return f"{field_label} [{unit}]" if unit else field_label


def _draw_colorbar(arr: np.ndarray, rect, lut: np.ndarray, vmin: float, vmax: float, ticks, labels,
                   label: str, font_tick, font_label, fg, bg, axis, tick_len: int, gap: int) -> None:
    """Draw a vertical colour bar (top = vmax) with a 1-px frame, ticks and tick
    labels on its right and the rotated ``label`` right of those, into the
    (H, W, 3) uint8 image ``arr``.  ``rect`` = (x, y, width, height) of the bar."""
    H, W = arr.shape[:2]
    bx, by, bw, bh = rect
    span = (vmax - vmin) or 1.0
    # row k (top = vmax) shows the colour of the value at the pixel centre
    t = 1.0 - (np.arange(bh) + 0.5) / bh
    idx = np.clip(np.rint(t * 255), 0, 255).astype(np.intp)
    arr[by:by + bh, bx:bx + bw] = lut[idx][:, None, :]
    ax = np.array(axis, dtype=np.uint8)
    arr[by - 1, bx - 1:bx + bw + 1] = ax
    arr[min(by + bh, H - 1), bx - 1:bx + bw + 1] = ax
    arr[by - 1:by + bh + 1, bx - 1] = ax
    arr[by - 1:by + bh + 1, min(bx + bw, W - 1)] = ax
    lab_w = 0
    for v, s in zip(ticks, labels):
        r = int(round(by + (1.0 - (v - vmin) / span) * bh))
        r = min(max(r, by), by + bh - 1)
        arr[r, bx + bw + 1:bx + bw + 1 + tick_len] = ax
        p = _text_rgb(s, font_tick, fg, bg)
        lab_w = max(lab_w, p.shape[1])
        _blit(arr, p, int(bx + bw + 1 + tick_len + gap), int(r - p.shape[0] // 2))
    p = _text_rgb(label, font_label, fg, bg, rotate=True)
    _blit(arr, p, int(bx + bw + 1 + tick_len + gap + lab_w + gap), int(by + (bh - p.shape[0]) // 2))


def _cached_text(cache: Dict, key, text: str, font, fg, bg) -> np.ndarray:
    """Packed (uint32) patch of one line of text, memoised in ``cache`` (cleared above 256 entries)."""
    p = cache.get(key)
    if p is None:
        p = _pack(_text_rgb(text, font, fg, bg))
        if len(cache) > 256:
            cache.clear()
        cache[key] = p
    return p


# --------------------------------------------------------------------------
# frame renderer
# --------------------------------------------------------------------------

class Frame2D:
    """Renders 2D particle fields into RGB images with axes and a colour bar.

    Parameters
    ----------
    view_lo, view_hi : world box (m) to show; the aspect ratio is kept
        (letterbox) and y points up.
    resolution : (width, height) of the image in pixels.
    field_label, unit : colour bar label, e.g. ``"speed"`` and ``"m/s"``.
    vmin, vmax : value range of the colour map; values outside are clipped to
        the colour map ends, NaN is drawn in ``nan_color``.
    cmap : colour map name (``viridis``, ``plasma``, ``inferno``, ``magma``,
        ``cividis``, ``turbo``, ``coolwarm``, ``rdbu_r``, ``gray``; ``_r``
        suffix reverses) or an (M, 3) array of RGB control points.
    solids : iterable of ``(lower, upper)`` world boxes drawn as filled grey
        walls / obstacles on top of the particles.
    particle_diameter : disc diameter in metres; ``None`` estimates it once
        from the first frame (bounding-box area / particle count).
    """

    def __init__(
        self,
        view_lo: Sequence[float],
        view_hi: Sequence[float],
        resolution: Tuple[int, int] = (1280, 720),
        field_label: str = "speed",
        unit: str = "m/s",
        vmin: float = 0.0,
        vmax: float = 1.0,
        cmap: Union[str, np.ndarray] = "viridis",
        solids: Iterable = (),
        particle_diameter: Optional[float] = None,
        *,
        background="#ffffff",
        plot_background="#ffffff",
        solid_color="#a8a8a8",
        solid_edge_color="#5a5a5a",
        nan_color="#ff00ff",
        axis_color="#303030",
        text_color="#202020",
        font_size: Optional[int] = None,
        time_format: str = "t = {:.3f} s",
        show_axes: bool = True,
        show_colorbar: bool = True,
    ):
        lo = np.asarray(view_lo, dtype=np.float64).reshape(-1)[:2]
        hi = np.asarray(view_hi, dtype=np.float64).reshape(-1)[:2]
        if lo.shape != (2,) or hi.shape != (2,) or not np.all(hi > lo):
            raise ValueError(f"need view_lo < view_hi (2D), got {view_lo!r}, {view_hi!r}")
        W, H = (int(v) for v in resolution)
        if W < 64 or H < 48:
            raise ValueError(f"resolution {resolution!r} too small (min 64x48)")
        self.view_lo, self.view_hi = lo, hi
        self.width, self.height = W, H
        self.field_label, self.unit = str(field_label), str(unit)
        self.vmin, self.vmax = float(vmin), float(vmax)
        if not (math.isfinite(self.vmin) and math.isfinite(self.vmax)):
            raise ValueError("vmin/vmax must be finite")
        self.lut = colormap(cmap, 256)
        self.time_format = time_format
        self.particle_diameter = None if particle_diameter is None else float(particle_diameter)
        self.solids = [(np.asarray(a, dtype=np.float64).reshape(-1)[:2],
                        np.asarray(b, dtype=np.float64).reshape(-1)[:2]) for a, b in solids]

        self._bg = _rgb(background)
        self._plot_bg = _rgb(plot_background)
        self._solid = _rgb(solid_color)
        self._solid_edge = _rgb(solid_edge_color)
        self._nan = _rgb(nan_color)
        self._axis = _rgb(axis_color)
        self._fg = _rgb(text_color)

        # palette: 0..255 colour map, 256 NaN; packed for the splatting
        pal = np.concatenate([self.lut, np.array([self._nan], dtype=np.uint8)], axis=0)
        self._palette = _pack(pal)
        self._plot_bg_packed = _pack(np.array(self._plot_bg, dtype=np.uint8))

        fs = int(font_size) if font_size else max(10, int(round(H / 40)))
        self._fs = fs
        self._font_label = _font(fs)
        self._font_tick = _font(max(8, int(round(0.85 * fs))))
        self._font_title = _font(max(10, int(round(1.1 * fs))))
        self._text_cache: Dict[Tuple[str, str], np.ndarray] = {}
        self._show_axes = bool(show_axes)
        self._show_colorbar = bool(show_colorbar)

        self._layout()
        self._build_static()
        self._build_solids()
        self._stamp_radius_px: Optional[float] = None
        if self.particle_diameter is not None:
            self._make_stamp(self.particle_diameter)

    # ---------------------------------------------------------------- layout
    def _text_size(self, text: str, font) -> Tuple[int, int]:
        a = _text_rgb(text, font, (0, 0, 0), (255, 255, 255))
        return a.shape[1], a.shape[0]

    def _labels_width(self, ticks) -> int:
        return max([self._text_size(s, self._font_tick)[0] for s in _tick_labels(ticks)] or [0])

    def _fit_ticks(self, lo: float, hi: float, length_px: float, label_px, target: int) -> np.ndarray:
        """Most ticks (<= target) whose spacing in pixels leaves room for the labels.

        label_px(ticks) -> space one label needs along the axis (px)."""
        return _fit_ticks(lo, hi, length_px, label_px, target, self._fs)

    def _layout(self) -> None:
        W, H, fs = self.width, self.height, self._fs
        pad = max(4, int(round(0.6 * fs)))
        gap = max(2, int(round(0.3 * fs)))
        self._tick_len = max(3, int(round(0.35 * fs)))
        _, line_h = self._text_size("Ag", self._font_label)
        _, tick_h = self._text_size("0.5", self._font_tick)
        _, title_h = self._text_size("Ag", self._font_title)
        self._title_h = title_h
        bar_w = max(8, int(round(1.1 * fs)))
        cb_gap = max(8, int(round(1.2 * fs)))
        ext = self.view_hi - self.view_lo

        xt = nice_ticks(self.view_lo[0], self.view_hi[0], 6)
        yt = nice_ticks(self.view_lo[1], self.view_hi[1], 5)
        cbt = nice_ticks(self.vmin, self.vmax, 6)
        # margins depend on the label widths, tick density on the plot size: iterate
        for _ in range(4):
            ytw, cbw = self._labels_width(yt), self._labels_width(cbt)
            if self._show_axes:
                left = pad + line_h + gap + ytw + gap + self._tick_len
                bottom = self._tick_len + gap + tick_h + gap + line_h + pad
            else:
                left, bottom = pad, pad
            top = pad + title_h + gap
            right = (cb_gap + bar_w + self._tick_len + gap + cbw + gap + line_h + pad
                     if self._show_colorbar else pad)
            aw, ah = W - left - right, H - top - bottom
            if aw < 16 or ah < 16:
                raise ValueError(f"resolution {W}x{H} too small for the labels (font size {fs})")
            scale = min(aw / ext[0], ah / ext[1])
            pw = max(1, min(aw, int(round(ext[0] * scale))))
            ph = max(1, min(ah, int(round(ext[1] * scale))))
            bh = min(max(ph, 8 * fs), H - 2 * pad)
            xt = self._fit_ticks(self.view_lo[0], self.view_hi[0], ext[0] * scale,
                                 self._labels_width, 6)
            new_yt = self._fit_ticks(self.view_lo[1], self.view_hi[1], ext[1] * scale,
                                     lambda t: 1.5 * tick_h, 5)
            new_cbt = (self._fit_ticks(self.vmin, self.vmax, bh, lambda t: 1.5 * tick_h, 6)
                       if self.vmax > self.vmin else cbt)
            done = self._labels_width(new_yt) <= ytw and self._labels_width(new_cbt) <= cbw
            yt, cbt = new_yt, new_cbt
            if done:
                break

        x0 = left + (aw - pw) // 2
        y0 = top + (ah - ph) // 2
        self.scale = float(scale)  # pixels per metre
        self.plot_rect = (int(x0), int(y0), int(pw), int(ph))  # x, y (top-left), width, height
        self._pad, self._gap, self._line_h, self._tick_h = pad, gap, line_h, tick_h
        by = max(pad, min(y0 + (ph - bh) // 2, H - pad - bh))
        self.colorbar_rect = (int(x0 + pw + cb_gap), int(by), int(bar_w), int(bh))
        self._xt, self._yt = xt, yt
        self._cb_ticks, self._cb_labels = cbt, _tick_labels(cbt)

    def to_pixel(self, x: np.ndarray) -> np.ndarray:
        """World positions (N, 2) in m -> continuous pixel coordinates (N, 2) as (col, row).

        Pixel (col, row) covers [col, col + 1) x [row, row + 1); row 0 is the top.
        """
        x = np.asarray(x, dtype=np.float64).reshape(-1, 2)
        x0, y0, _, _ = self.plot_rect
        px = x0 + (x[:, 0] - self.view_lo[0]) * self.scale
        py = y0 + (self.view_hi[1] - x[:, 1]) * self.scale
        return np.stack([px, py], axis=1)

    def value_to_color(self, values) -> np.ndarray:
        """Scalar values -> (N, 3) uint8 colours as drawn (NaN -> nan_color)."""
        idx = self._color_index(np.asarray(values, dtype=np.float64).reshape(-1))
        pal = np.concatenate([self.lut, np.array([self._nan], dtype=np.uint8)], axis=0)
        return pal[idx]

    # --------------------------------------------------------- static layer
    def _build_static(self) -> None:
        from PIL import Image, ImageDraw

        W, H = self.width, self.height
        img = Image.new("RGB", (W, H), self._bg)
        d = ImageDraw.Draw(img)
        x0, y0, pw, ph = self.plot_rect
        d.rectangle([x0, y0, x0 + pw - 1, y0 + ph - 1], fill=self._plot_bg)
        arr = np.array(img)
        tl, gap = self._tick_len, self._gap

        def put(patch, x, y):
            _blit(arr, patch, int(x), int(y))

        if self._show_axes:
            ax = np.array(self._axis, dtype=np.uint8)
            # frame just outside the plot area
            arr[max(y0 - 1, 0), max(x0 - 1, 0):x0 + pw + 1] = ax
            arr[min(y0 + ph, H - 1), max(x0 - 1, 0):x0 + pw + 1] = ax
            arr[max(y0 - 1, 0):y0 + ph + 1, max(x0 - 1, 0)] = ax
            arr[max(y0 - 1, 0):y0 + ph + 1, min(x0 + pw, W - 1)] = ax
            # x ticks
            for v, s in zip(self._xt, _tick_labels(self._xt)):
                c = int(math.floor(x0 + (v - self.view_lo[0]) * self.scale))
                c = min(max(c, x0), x0 + pw - 1)
                arr[y0 + ph + 1:y0 + ph + 1 + tl, c] = ax
                p = _text_rgb(s, self._font_tick, self._fg, self._bg)
                put(p, c - p.shape[1] // 2, y0 + ph + 1 + tl + gap)
            p = _text_rgb("x [m]", self._font_label, self._fg, self._bg)
            put(p, x0 + (pw - p.shape[1]) // 2, y0 + ph + 1 + tl + gap + self._tick_h + gap)
            # y ticks
            for v, s in zip(self._yt, _tick_labels(self._yt)):
                r = int(math.floor(y0 + (self.view_hi[1] - v) * self.scale))
                r = min(max(r, y0), y0 + ph - 1)
                arr[r, x0 - 1 - tl:x0 - 1] = ax
                p = _text_rgb(s, self._font_tick, self._fg, self._bg)
                put(p, x0 - 1 - tl - gap - p.shape[1], r - p.shape[0] // 2)
            p = _text_rgb("y [m]", self._font_label, self._fg, self._bg, rotate=True)
            ytw = max([_text_rgb(s, self._font_tick, self._fg, self._bg).shape[1]
                       for s in _tick_labels(self._yt)] or [0])
            put(p, x0 - 1 - tl - gap - ytw - gap - p.shape[1], y0 + (ph - p.shape[0]) // 2)

        if self._show_colorbar:
            _draw_colorbar(arr, self.colorbar_rect, self.lut, self.vmin, self.vmax,
                           self._cb_ticks, self._cb_labels, _colorbar_label(self.field_label, self.unit),
                           self._font_tick, self._font_label, self._fg, self._bg, self._axis, tl, gap)

        self._static = _pack(arr)
        self._frame = np.empty_like(self._static)

    def _polygon_mask(self, polygons) -> np.ndarray:
        """Plot-area mask of convex world polygons ((K, 2) corner arrays, either order)."""
        x0, y0, pw, ph = self.plot_rect
        mask = np.zeros((ph, pw), dtype=bool)
        for P in polygons:
            P = np.asarray(P, dtype=np.float64).reshape(-1, 2)
            c = (P[:, 0] - self.view_lo[0]) * self.scale
            r = (self.view_hi[1] - P[:, 1]) * self.scale
            c0, c1 = max(int(math.floor(c.min())), 0), min(int(math.ceil(c.max())), pw)
            r0, r1 = max(int(math.floor(r.min())), 0), min(int(math.ceil(r.max())), ph)
            if c1 <= c0 or r1 <= r0:
                continue
            cc, rr = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
            a_c, a_r, b_c, b_r = c, r, np.roll(c, -1), np.roll(r, -1)
            sign = np.sign(np.sum(a_c * b_r - b_c * a_r)) or 1.0
            inside = np.ones(cc.shape, dtype=bool)
            for k in range(len(P)):
                inside &= sign * ((b_c[k] - a_c[k]) * (rr - a_r[k])
                                  - (b_r[k] - a_r[k]) * (cc - a_c[k])) >= 0.0
            mask[r0:r1, c0:c1] |= inside
        return mask

    def _solid_layer(self, mask: np.ndarray):
        """Frame indices and colours of the solid pixels of a plot-area mask (edges darker)."""
        x0, y0, pw, ph = self.plot_rect
        inner = mask.copy()
        inner[1:, :] &= mask[:-1, :]
        inner[:-1, :] &= mask[1:, :]
        inner[:, 1:] &= mask[:, :-1]
        inner[:, :-1] &= mask[:, 1:]
        edge = mask & ~inner
        rows, cols = np.nonzero(mask)
        flat = (rows + y0) * self.width + (cols + x0)
        colors = np.where(edge[rows, cols], _pack(np.array(self._solid_edge, np.uint8)),
                          _pack(np.array(self._solid, np.uint8))).astype(np.uint32)
        return flat.astype(np.intp), colors

    def _build_solids(self) -> None:
        x0, y0, pw, ph = self.plot_rect
        mask = np.zeros((ph, pw), dtype=bool)
        for lo, hi in self.solids:
            c = np.array([(lo[0] - self.view_lo[0]) * self.scale, (hi[0] - self.view_lo[0]) * self.scale])
            r = np.array([(self.view_hi[1] - hi[1]) * self.scale, (self.view_hi[1] - lo[1]) * self.scale])
            c0, c1 = int(math.floor(c.min() + 1e-6)), int(math.ceil(c.max() - 1e-6))
            r0, r1 = int(math.floor(r.min() + 1e-6)), int(math.ceil(r.max() - 1e-6))
            c1, r1 = max(c1, c0 + 1), max(r1, r0 + 1)  # thin walls: at least one pixel
            c0, c1 = max(c0, 0), min(c1, pw)
            r0, r1 = max(r0, 0), min(r1, ph)
            if c1 > c0 and r1 > r0:
                mask[r0:r1, c0:c1] = True
        self._solid_mask = mask
        self._solid_idx, self._solid_val = self._solid_layer(mask)

    def _make_stamp(self, diameter: float) -> None:
        r = 0.5 * float(diameter) * self.scale
        # A pixel belongs to the disc when its centre lies within r + 0.5 px of the
        # (pixel-centred) particle: touching discs then close up without a lattice of gaps.
        re = r + 0.5
        R = int(math.floor(re))
        dy, dx = np.mgrid[-R:R + 1, -R:R + 1]
        inside = dx * dx + dy * dy <= re * re + 1e-9
        inside[R, R] = True  # at least one pixel
        self._R = R
        pad = 2 * R
        x0, y0, pw, ph = self.plot_rect
        self._cw, self._ch = pw + 2 * pad, ph + 2 * pad
        self._canvas = np.empty((self._ch, self._cw), dtype=np.uint32)
        self._stamp = (dy[inside] * self._cw + dx[inside]).astype(np.intp)
        self._stamp_radius_px = r
        self.particle_diameter = float(diameter)

    # -------------------------------------------------------------- drawing
    def _color_index(self, v: np.ndarray) -> np.ndarray:
        return color_index(v, self.vmin, self.vmax)

    def _text_patch(self, text: str, kind: str) -> np.ndarray:
        font = self._font_title if kind == "title" else self._font_label
        return _cached_text(self._text_cache, (kind, text), text, font, self._fg, self._bg)

    def draw(self, x, values=None, time: Optional[float] = None, title: Optional[str] = None,
             solids=None) -> np.ndarray:
        """Render one frame.

        x : (N, 2) positions in m; values : (N,) scalars (``None``: one colour,
        the middle of the colour map); time : simulated time in s (``None``:
        no time label); title : optional text above the plot; solids : this
        frame's walls as convex world polygons ((K, 2) corners each) instead of
        the constructor's boxes (moving and turning tanks).
        Returns an (H, W, 3) uint8 RGB image.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"x must have shape (N, 2), got {x.shape}")
        n = x.shape[0]
        if values is None:
            cidx = np.full(n, 128, dtype=np.intp)
        else:
            v = np.array(values, dtype=np.float64).reshape(-1)  # copy: modified in place
            if v.shape[0] != n:
                raise ValueError(f"values has {v.shape[0]} entries for {n} particles")
            cidx = self._color_index(v)

        if self._stamp_radius_px is None:
            self._make_stamp(self._estimate_diameter(x))

        frame = self._frame
        np.copyto(frame, self._static)
        x0, y0, pw, ph = self.plot_rect
        canvas = self._canvas
        canvas.fill(self._plot_bg_packed)
        if n:
            pad = 2 * self._R
            R = self._R
            # integer pixel of each centre, in canvas coordinates
            cx = np.floor((x[:, 0] - self.view_lo[0]) * self.scale + 1e-9)
            cy = np.floor((self.view_hi[1] - x[:, 1]) * self.scale + 1e-9)
            ok = (cx >= -R) & (cx < pw + R) & (cy >= -R) & (cy < ph + R)  # NaN -> False
            if not ok.all():
                cx, cy, cidx = cx[ok], cy[ok], cidx[ok]
            centre = (cy.astype(np.intp) + pad) * self._cw + (cx.astype(np.intp) + pad)
            col = self._palette[cidx]
            flat = canvas.reshape(-1)
            if self._stamp.size == 1:
                flat[centre] = col
            else:
                flat[centre[:, None] + self._stamp[None, :]] = col[:, None]
        pad = 2 * self._R
        frame[y0:y0 + ph, x0:x0 + pw] = canvas[pad:pad + ph, pad:pad + pw]
        idx, val = (self._solid_idx, self._solid_val) if solids is None else \
            self._solid_layer(self._polygon_mask(solids))
        if idx.size:
            frame.reshape(-1)[idx] = val

        # per-frame text above the plot: title left, time right
        text_y = y0 - 1 - self._gap - self._title_h
        title_w = 0
        if title:
            p = self._text_patch(str(title), "title")
            title_w = p.shape[1]
            _blit(frame, p, x0, text_y)
        if time is not None:
            p = self._text_patch(self.time_format.format(float(time)), "label")
            tx = x0 + pw - p.shape[1]
            if title:
                tx = max(tx, x0 + title_w + 2 * self._fs)
            _blit(frame, p, tx, text_y + (self._title_h - p.shape[0]))
        return _unpack(frame)

    __call__ = draw

    def _estimate_diameter(self, x: np.ndarray) -> float:
        good = x[np.isfinite(x).all(axis=1)]
        if len(good) >= 2:
            ext = good.max(axis=0) - good.min(axis=0)
            area = float(ext[0] * ext[1])
            if area > 0.0:
                return math.sqrt(area / len(good))
        return 3.0 / self.scale  # fall back to 3 px


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------

def _as_rgb_uint8(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"frame must be (H, W, 3) or (H, W, 4), got {a.shape}")
    a = a[:, :, :3]
    if a.dtype != np.uint8:
        if np.issubdtype(a.dtype, np.floating) and np.nanmax(a) <= 1.0:
            a = a * 255.0
        a = np.clip(np.nan_to_num(a), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def save_png(frame, path) -> Path:
    """Write an (H, W, 3) uint8 frame as PNG (parent folders are created)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(_as_rgb_uint8(frame)).save(path, format="PNG")
    return path


def load_png(path) -> np.ndarray:
    """Read a PNG back as (H, W, 3) uint8."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


class VideoWriter:
    """MP4 (H.264, yuv420p) writer on top of imageio-ffmpeg.

    Frames are padded (edge-replicated) to even width/height, as yuv420p
    requires; all frames must have the same size.  Usable as a context
    manager; ``close()`` may be called more than once.
    """

    def __init__(self, path, fps: float = 30.0, quality: Optional[float] = 8, codec: str = "libx264"):
        self.path = Path(path)
        self.fps = float(fps)
        if not self.fps > 0:
            raise ValueError("fps must be > 0")
        self.quality = quality
        self.codec = codec
        self.n_frames = 0
        self._writer = None
        self._shape: Optional[Tuple[int, int]] = None
        self._closed = False

    def append(self, frame) -> None:
        if self._closed:
            raise RuntimeError(f"VideoWriter for {self.path} is closed")
        a = _as_rgb_uint8(frame)
        h, w = a.shape[:2]
        if h % 2 or w % 2:
            a = np.pad(a, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self._writer is None:
            import imageio.v2 as iio

            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = iio.get_writer(
                str(self.path), format="FFMPEG", mode="I", fps=self.fps, codec=self.codec,
                pixelformat="yuv420p", quality=self.quality, macro_block_size=1,
                ffmpeg_log_level="error",
            )
            self._shape = a.shape[:2]
        elif a.shape[:2] != self._shape:
            raise ValueError(f"frame size {a.shape[1]}x{a.shape[0]} differs from the first "
                             f"frame's {self._shape[1]}x{self._shape[0]}")
        self._writer.append_data(a)
        self.n_frames += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
