"""What the 2D and 3D frames share: colour maps, packed RGBA pixels, tick placement, fonts and
text, and the colour bar.

Colour maps are small embedded lookup tables (sampled from the reference matplotlib maps
every 5th of 256 entries, max. error < 4/255) linearly interpolated to 256 entries;
matplotlib is not needed.  Text is drawn with Pillow (scalable default font with
Pillow >= 10.1, otherwise the bitmap default font).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, Sequence, Tuple, Union

import numpy as np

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

def pack(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB -> (...) uint32 packed RGBA (native byte order, alpha 255)."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    rgba = np.empty(rgb.shape[:-1] + (4,), dtype=np.uint8)
    rgba[..., :3] = rgb
    rgba[..., 3] = 255
    return rgba.view(np.uint32)[..., 0]


def unpack(packed: np.ndarray) -> np.ndarray:
    """(H, W) uint32 packed -> contiguous (H, W, 3) uint8."""
    packed = np.ascontiguousarray(packed)
    return np.ascontiguousarray(packed.view(np.uint8).reshape(packed.shape + (4,))[..., :3])


def rgb(color) -> Tuple[int, int, int]:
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


def tick_labels(ticks: np.ndarray) -> list:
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


def font(size: int):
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


def text_rgb(text: str, font, fg, bg, rotate: bool = False) -> np.ndarray:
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


def blit(dst: np.ndarray, patch: np.ndarray, x: int, y: int) -> None:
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


def fit_ticks(lo: float, hi: float, length_px: float, label_px, target: int, fs: float) -> np.ndarray:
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


def colorbar_label(field_label: str, unit: str) -> str:
    return f"{field_label} [{unit}]" if unit else field_label


def draw_colorbar(arr: np.ndarray, rect, lut: np.ndarray, vmin: float, vmax: float, ticks, labels,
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
        p = text_rgb(s, font_tick, fg, bg)
        lab_w = max(lab_w, p.shape[1])
        blit(arr, p, int(bx + bw + 1 + tick_len + gap), int(r - p.shape[0] // 2))
    p = text_rgb(label, font_label, fg, bg, rotate=True)
    blit(arr, p, int(bx + bw + 1 + tick_len + gap + lab_w + gap), int(by + (bh - p.shape[0]) // 2))


def cached_text(cache: Dict, key, text: str, font, fg, bg) -> np.ndarray:
    """Packed (uint32) patch of one line of text, memoised in ``cache`` (cleared above 256 entries)."""
    p = cache.get(key)
    if p is None:
        p = pack(text_rgb(text, font, fg, bg))
        if len(cache) > 256:
            cache.clear()
        cache[key] = p
    return p
