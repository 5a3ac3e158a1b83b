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
from typing import Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from .base import (blit, cached_text, color_index, colorbar_label, colormap, draw_colorbar,
                   fit_ticks, font, nice_ticks, pack, rgb, text_rgb, tick_labels, unpack)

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

        self._bg = rgb(background)
        self._plot_bg = rgb(plot_background)
        self._solid = rgb(solid_color)
        self._solid_edge = rgb(solid_edge_color)
        self._nan = rgb(nan_color)
        self._axis = rgb(axis_color)
        self._fg = rgb(text_color)

        # palette: 0..255 colour map, 256 NaN; packed for the splatting
        pal = np.concatenate([self.lut, np.array([self._nan], dtype=np.uint8)], axis=0)
        self._palette = pack(pal)
        self._plot_bg_packed = pack(np.array(self._plot_bg, dtype=np.uint8))

        fs = int(font_size) if font_size else max(10, int(round(H / 40)))
        self._fs = fs
        self._font_label = font(fs)
        self._font_tick = font(max(8, int(round(0.85 * fs))))
        self._font_title = font(max(10, int(round(1.1 * fs))))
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
        a = text_rgb(text, font, (0, 0, 0), (255, 255, 255))
        return a.shape[1], a.shape[0]

    def _labels_width(self, ticks) -> int:
        return max([self._text_size(s, self._font_tick)[0] for s in tick_labels(ticks)] or [0])

    def _fit_ticks(self, lo: float, hi: float, length_px: float, label_px, target: int) -> np.ndarray:
        """Most ticks (<= target) whose spacing in pixels leaves room for the labels.

        label_px(ticks) -> space one label needs along the axis (px)."""
        return fit_ticks(lo, hi, length_px, label_px, target, self._fs)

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
        self._cb_ticks, self._cb_labels = cbt, tick_labels(cbt)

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
            blit(arr, patch, int(x), int(y))

        if self._show_axes:
            ax = np.array(self._axis, dtype=np.uint8)
            # frame just outside the plot area
            arr[max(y0 - 1, 0), max(x0 - 1, 0):x0 + pw + 1] = ax
            arr[min(y0 + ph, H - 1), max(x0 - 1, 0):x0 + pw + 1] = ax
            arr[max(y0 - 1, 0):y0 + ph + 1, max(x0 - 1, 0)] = ax
            arr[max(y0 - 1, 0):y0 + ph + 1, min(x0 + pw, W - 1)] = ax
            # x ticks
            for v, s in zip(self._xt, tick_labels(self._xt)):
                c = int(math.floor(x0 + (v - self.view_lo[0]) * self.scale))
                c = min(max(c, x0), x0 + pw - 1)
                arr[y0 + ph + 1:y0 + ph + 1 + tl, c] = ax
                p = text_rgb(s, self._font_tick, self._fg, self._bg)
                put(p, c - p.shape[1] // 2, y0 + ph + 1 + tl + gap)
            p = text_rgb("x [m]", self._font_label, self._fg, self._bg)
            put(p, x0 + (pw - p.shape[1]) // 2, y0 + ph + 1 + tl + gap + self._tick_h + gap)
            # y ticks
            for v, s in zip(self._yt, tick_labels(self._yt)):
                r = int(math.floor(y0 + (self.view_hi[1] - v) * self.scale))
                r = min(max(r, y0), y0 + ph - 1)
                arr[r, x0 - 1 - tl:x0 - 1] = ax
                p = text_rgb(s, self._font_tick, self._fg, self._bg)
                put(p, x0 - 1 - tl - gap - p.shape[1], r - p.shape[0] // 2)
            p = text_rgb("y [m]", self._font_label, self._fg, self._bg, rotate=True)
            ytw = max([text_rgb(s, self._font_tick, self._fg, self._bg).shape[1]
                       for s in tick_labels(self._yt)] or [0])
            put(p, x0 - 1 - tl - gap - ytw - gap - p.shape[1], y0 + (ph - p.shape[0]) // 2)

        if self._show_colorbar:
            draw_colorbar(arr, self.colorbar_rect, self.lut, self.vmin, self.vmax,
                           self._cb_ticks, self._cb_labels, colorbar_label(self.field_label, self.unit),
                           self._font_tick, self._font_label, self._fg, self._bg, self._axis, tl, gap)

        self._static = pack(arr)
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
        colors = np.where(edge[rows, cols], pack(np.array(self._solid_edge, np.uint8)),
                          pack(np.array(self._solid, np.uint8))).astype(np.uint32)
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
        return cached_text(self._text_cache, (kind, text), text, font, self._fg, self._bg)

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
            blit(frame, p, x0, text_y)
        if time is not None:
            p = self._text_patch(self.time_format.format(float(time)), "label")
            tx = x0 + pw - p.shape[1]
            if title:
                tx = max(tx, x0 + title_w + 2 * self._fs)
            blit(frame, p, tx, text_y + (self._title_h - p.shape[0]))
        return unpack(frame)

    __call__ = draw

    def _estimate_diameter(self, x: np.ndarray) -> float:
        good = x[np.isfinite(x).all(axis=1)]
        if len(good) >= 2:
            ext = good.max(axis=0) - good.min(axis=0)
            area = float(ext[0] * ext[1])
            if area > 0.0:
                return math.sqrt(area / len(good))
        return 3.0 / self.scale  # fall back to 3 px
