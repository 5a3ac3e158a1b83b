"""Headless 3D renderer for particle fields (PNG stills and MP4 videos).

Like :mod:`taichi_fpm.render` (whose colour maps, colour bar, fonts, text,
:class:`~taichi_fpm.render.VideoWriter` and :func:`~taichi_fpm.render.save_png`
it reuses), it takes plain numpy arrays and needs neither a display nor a
Taichi instance.

Example
-------
>>> cam = Camera.fit((0, 0, 0), (0.584, 0.146, 0.438), view_dir=(0.9, -1.6, 0.8), fov_deg=35)
>>> frame = Frame3D(cam, resolution=(1280, 720), vmax=2.0, particle_radius=0.0027,
...                 container=((0, 0, 0), (0.584, 0.146, 0.438)),
...                 obstacles=[((0.35, 0.05, 0.0), (0.37, 0.1, 0.05))])
>>> img = frame.draw(x, speed, time=0.4, title="Dam break 3D")   # (720, 1280, 3) uint8
>>> save_png(img, "renders/dam_break_3d_0040.png")
>>> with VideoWriter("renders/dam_break_3d.mp4", fps=30) as video:
...     for x, speed, t in snapshots:
...         video.append(frame.draw(x, speed, t))

Design
------
* Pinhole camera: ``fov_deg`` is the *vertical* field of view, the principal
  point is the image centre ``(W/2, H/2)`` and pixel ``(col, row)`` covers
  ``[col, col+1) x [row, row+1)`` with row 0 at the top (as in ``Frame2D``).
  A point at camera coordinates ``(xc, yc, zc)`` (right, up, depth) lands at
  ``col = W/2 + f xc / zc``, ``row = H/2 - f yc / zc`` with
  ``f = (H/2) / tan(fov/2)`` pixels.
* Particles are sphere impostors: each visible particle is splatted as a
  disc of radius ``f r / zc`` pixels (centre snapped to its pixel; the
  perspective elongation of off-axis spheres is neglected) from a cached
  per-radius stencil (radii binned in 1/4 px).  Every stencil pixel carries
  the sphere normal, so each fragment has its own depth ``zc - r n_z`` and its
  own Lambert + ambient + Blinn-Phong shade (light fixed in camera space).
* Depth test: fragments are packed into int64 keys
  ``depth (23 bits) | particle (24 bits) | shade (16 bits)`` and reduced into a
  z-buffer with one ``np.minimum.at`` (fast since numpy 1.25), so the nearest
  fragment wins, intersecting spheres intersect correctly and the result
  does not depend on the particle order.  At most 2**24 visible particles.
* Culling: particles with non-finite positions, with centres closer than
  ``max(particle_radius, camera.near)`` in depth (behind or at the camera) or
  wholly outside the image are skipped.  Apparent radii are capped at
  ``max_radius_px`` (very close particles are drawn too small, not huge).
* NaN values are drawn in ``nan_color`` (magenta by default), as in Frame2D;
  +-inf are clipped to the colour map ends.
* Geometry (the camera is fixed per Frame3D, so all of it is rasterised once
  in ``__init__``): the container's edges are drawn as lines and its back
  faces (seen from the camera: the far walls / floor) as faint translucent
  faces baked into the background; obstacles are drawn as translucent,
  Lambert-shaded front faces and edges.  Lines and faces are depth tested
  against the particles' z-buffer: occluded edge pixels are drawn faintly
  (``hidden_edge_alpha``), faces are blended only over what lies behind them.
* Overlays: the colour bar (right, vertically centred), the title (top left)
  and the time label (top right) are opaque panels in the background colour
  drawn over the scene; keep the scene clear of the right margin (see
  ``Camera.fit``'s ``margin``).
"""

from __future__ import annotations

import math
from typing import Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from .base import (blit, cached_text, color_index, colorbar_label, colormap, draw_colorbar,
                   fit_ticks, font, nice_ticks, pack, rgb, text_rgb, tick_labels, unpack)
from .camera import Camera, box, box_faces, edge_pixels, rasterise_face, vec3
from .video import VideoWriter, load_png, save_png

__all__ = ["Camera", "Frame3D", "VideoWriter", "save_png", "load_png"]

_EMPTY = np.iinfo(np.int64).max
_DEPTH_BITS = 23
_DEPTH_MAX = (1 << _DEPTH_BITS) - 1
_PID_BITS = 24
_PID_MAX = (1 << _PID_BITS) - 1
_MAX_FRAGMENTS = 4_000_000  # per np.minimum.at call (bounds the temporaries)


class Frame3D:
    """Renders 3D particle fields as shaded spheres into RGB images.

    Parameters
    ----------
    camera : :class:`Camera` (fixed for the lifetime of the frame).
    resolution : (width, height) in pixels.
    field_label, unit : colour bar label, e.g. ``"speed"`` and ``"m/s"``.
    vmin, vmax : value range of the colour map (clipped at the ends; NaN is
        drawn in ``nan_color``).
    cmap : colour map name or (M, 3) control points, see
        :func:`taichi_fpm.render.colormap`.
    container : ``(lower, upper)`` world box of the tank (edges + faint back
        faces), or None.
    obstacles : iterable of ``(lower, upper)`` boxes (translucent faces + edges).
    particle_radius : sphere radius in metres; ``None`` estimates it once
        from the first non-empty frame (half the mean spacing, bounding box
        volume / count).
    ambient, diffuse, specular, shininess, light_dir : shading; ``light_dir``
        points towards the light in camera coordinates (right, up, depth),
        the default lights from the upper left behind the viewer.
        ``ambient=1, diffuse=0, specular=0`` gives flat colour-map colours.
    """

    def __init__(
        self,
        camera: Camera,
        resolution: Tuple[int, int] = (1280, 720),
        field_label: str = "speed",
        unit: str = "m/s",
        vmin: float = 0.0,
        vmax: float = 1.0,
        cmap: Union[str, np.ndarray] = "viridis",
        container=None,
        obstacles: Iterable = (),
        particle_radius: Optional[float] = None,
        *,
        background="#ffffff",
        nan_color="#ff00ff",
        edge_color="#3c3c3c",
        obstacle_color="#8c8c8c",
        obstacle_alpha: float = 0.45,
        container_alpha: float = 0.08,
        hidden_edge_alpha: float = 0.25,
        edge_width: int = 2,
        ambient: float = 0.35,
        diffuse: float = 0.65,
        specular: float = 0.25,
        shininess: float = 40.0,
        light_dir: Sequence[float] = (-0.45, 0.6, -0.65),
        max_radius_px: int = 64,
        axis_color="#303030",
        text_color="#202020",
        font_size: Optional[int] = None,
        time_format: str = "t = {:.3f} s",
        show_colorbar: bool = True,
    ):
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
        W, H = (int(v) for v in resolution)
        if W < 64 or H < 48:
            raise ValueError(f"resolution {resolution!r} too small (min 64x48)")
        self.camera = camera
        self.width, self.height = W, H
        self.field_label, self.unit = str(field_label), str(unit)
        self.vmin, self.vmax = float(vmin), float(vmax)
        if not (math.isfinite(self.vmin) and math.isfinite(self.vmax)):
            raise ValueError("vmin/vmax must be finite")
        self.lut = colormap(cmap, 256)
        self.time_format = time_format
        self.container = None if container is None else box(container, "container")
        self.obstacles = [box(b, f"obstacle {k}") for k, b in enumerate(obstacles)]
        if particle_radius is not None and not (math.isfinite(float(particle_radius)) and particle_radius > 0):
            raise ValueError(f"particle_radius must be > 0, got {particle_radius!r}")
        self.particle_radius = None if particle_radius is None else float(particle_radius)
        self.max_radius_px = max(1, int(max_radius_px))
        self.focal_px = camera.focal_px(H)
        self.center = (0.5 * W, 0.5 * H)  # principal point, continuous pixel coordinates

        self._bg = rgb(background)
        self._nan = rgb(nan_color)
        self._edge = rgb(edge_color)
        self._obst = rgb(obstacle_color)
        self._axis = rgb(axis_color)
        self._fg = rgb(text_color)
        self._obst_alpha = float(obstacle_alpha)
        self._cont_alpha = float(container_alpha)
        self._hidden_alpha = float(hidden_edge_alpha)
        self._edge_width = max(1, int(edge_width))
        self._ambient, self._diffuse = float(ambient), float(diffuse)
        self._specular, self._shininess = float(specular), float(shininess)
        ld = vec3(light_dir, "light_dir")
        self._light = ld / (np.linalg.norm(ld) or 1.0)

        pal = np.concatenate([self.lut, np.array([self._nan], dtype=np.uint8)], axis=0)
        self._pal_f = pal.astype(np.float32)
        self._stencils: Dict[int, tuple] = {}
        self._zkey = np.empty(0, dtype=np.int64)

        fs = int(font_size) if font_size else max(10, int(round(H / 40)))
        self._fs = fs
        self._font_label = font(fs)
        self._font_tick = font(max(8, int(round(0.85 * fs))))
        self._font_title = font(max(10, int(round(1.1 * fs))))
        self._text_cache: Dict[Tuple[str, str], np.ndarray] = {}
        self._show_colorbar = bool(show_colorbar)
        self._pad = max(4, int(round(0.6 * fs)))
        self._gap = max(2, int(round(0.3 * fs)))

        self._build_background()
        self._build_colorbar()
        self._build_geometry()

    # ------------------------------------------------------------- helpers
    def value_to_color(self, values) -> np.ndarray:
        """Scalar values -> (N, 3) uint8 colour-map colours before shading (NaN -> nan_color)."""
        return self._pal_f[color_index(values, self.vmin, self.vmax)].astype(np.uint8)

    def to_pixel(self, x) -> np.ndarray:
        """World positions (N, 3) -> continuous pixel coordinates (N, 2) as (col, row); NaN behind the camera."""
        return self.camera.project(x, (self.width, self.height))[0]

    def radius_px(self, x) -> np.ndarray:
        """Apparent sphere radius in pixels (f r / depth, before the ``max_radius_px`` cap)."""
        if self.particle_radius is None:
            raise ValueError("particle_radius is not known yet (set it or draw a frame first)")
        z = self.camera.to_camera(x)[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.focal_px * self.particle_radius / z

    def _face_shade(self, n_world: np.ndarray) -> float:
        l_world = self.camera.rotation.T @ self._light
        return min(1.0, self._ambient + self._diffuse * max(0.0, float(n_world @ l_world)))

    # ------------------------------------------------------ static layers
    def _build_background(self) -> None:
        """Background colour plus the container's back faces (behind all particles inside it)."""
        bg = np.empty((self.height * self.width, 3), dtype=np.float32)
        bg[:] = self._bg
        if self.container is not None and self._cont_alpha > 0.0:
            lo, hi = self.container
            for quad, n in box_faces(lo, hi):
                if float(n @ (quad[0] - self.camera.position)) <= 0.0:
                    continue  # front face: would hide the particles
                idx, _ = rasterise_face(self.camera, (self.width, self.height), quad, n)
                col = np.array(self._obst, np.float32) * self._face_shade(n)
                bg[idx] = (1.0 - self._cont_alpha) * bg[idx] + self._cont_alpha * col
        bg = np.clip(np.rint(bg), 0, 255).astype(np.uint8).reshape(self.height, self.width, 3)
        self._background = pack(bg)

    def _build_colorbar(self) -> None:
        self.colorbar_rect = None
        self._panel = None
        if not self._show_colorbar:
            return
        W, H, fs, pad, gap = self.width, self.height, self._fs, self._pad, self._gap
        tl = max(3, int(round(0.35 * fs)))
        line_h = text_rgb("Ag", self._font_label, (0, 0, 0), (255, 255, 255)).shape[0]
        tick_h = text_rgb("0.5", self._font_tick, (0, 0, 0), (255, 255, 255)).shape[0]
        bar_w = max(8, int(round(1.1 * fs)))
        bh = min(max(int(round(0.55 * H)), 8 * fs), H - 2 * pad - 2)
        if self.vmax > self.vmin:
            ticks = fit_ticks(self.vmin, self.vmax, bh, lambda t: 1.5 * tick_h, 6, fs)
        else:
            ticks = nice_ticks(self.vmin, self.vmax, 6)
        labels = tick_labels(ticks)
        lab_w = max([text_rgb(s, self._font_tick, (0, 0, 0), (255, 255, 255)).shape[1]
                     for s in labels] or [0])
        width = bar_w + 1 + tl + gap + lab_w + gap + line_h
        bx = W - pad - width
        by = (H - bh) // 2
        if bx < W // 2:
            raise ValueError(f"resolution {W}x{H} too small for the colour bar (font size {fs})")
        self.colorbar_rect = (int(bx), int(by), int(bar_w), int(bh))
        arr = np.empty((H, W, 3), dtype=np.uint8)
        arr[:] = self._bg
        draw_colorbar(arr, self.colorbar_rect, self.lut, self.vmin, self.vmax, ticks, labels,
                       colorbar_label(self.field_label, self.unit), self._font_tick, self._font_label,
                       self._fg, self._bg, self._axis, tl, gap)
        x0, y0 = bx - 1 - gap, max(by - 1 - gap - tick_h // 2, 0)
        x1, y1 = W, min(by + bh + 1 + gap + tick_h // 2, H)
        self.panel_rect = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))  # opaque overlay
        self._panel = pack(arr[y0:y1, x0:x1])

    def _build_geometry(self) -> None:
        # obstacle front faces: nearest one per pixel
        fp, fz, fc = [], [], []
        for lo, hi in self.obstacles:
            for quad, n in box_faces(lo, hi):
                if float(n @ (quad[0] - self.camera.position)) >= 0.0:
                    continue  # back face (hidden by the front faces of the same box)
                idx, z = rasterise_face(self.camera, (self.width, self.height), quad, n)
                fp.append(idx)
                fz.append(z)
                fc.append(np.repeat(np.array(self._obst, np.float32)[None] * self._face_shade(n), len(idx), 0))
        if fp:
            p, z, c = np.concatenate(fp), np.concatenate(fz), np.concatenate(fc)
            order = np.lexsort((z, p))
            p, z, c = p[order], z[order], c[order]
            first = np.ones(len(p), dtype=bool)
            first[1:] = p[1:] != p[:-1]
            self._face_pix, self._face_z, self._face_rgb = p[first], z[first], c[first]
        else:
            self._face_pix = np.empty(0, np.intp)
            self._face_z = np.empty(0, np.float32)
            self._face_rgb = np.empty((0, 3), np.float32)
        # edges of the container and the obstacles
        ep, ez = [], []
        for lo, hi in ([self.container] if self.container is not None else []) + self.obstacles:
            p, z = edge_pixels(self.camera, (self.width, self.height), lo, hi, self._edge_width)
            ep.append(p)
            ez.append(z)
        if ep:
            p, z = np.concatenate(ep), np.concatenate(ez)
            order = np.lexsort((z, p))
            p, z = p[order], z[order]
            first = np.ones(len(p), dtype=bool)
            first[1:] = p[1:] != p[:-1]
            self._edge_pix, self._edge_z = p[first], z[first]
        else:
            self._edge_pix, self._edge_z = np.empty(0, np.intp), np.empty(0, np.float32)
        self._edge_packed = pack(np.array(self._edge, np.uint8))

    # ------------------------------------------------------------ stencils
    def _stencil(self, key: int):
        """Offsets (dx, dy), depth offsets n_z and packed light codes for radius key/4 px."""
        st = self._stencils.get(key)
        if st is None:
            r = key / 4.0
            R = int(math.floor(r))
            dy, dx = np.mgrid[-R:R + 1, -R:R + 1]
            inside = dx * dx + dy * dy <= r * r + 1e-9
            inside[R, R] = True
            dx, dy = dx[inside].astype(np.int64), dy[inside].astype(np.int64)
            re = r + 0.5
            nx, ny = dx / re, -dy / re
            nz = np.sqrt(np.maximum(0.0, 1.0 - nx * nx - ny * ny))
            n = np.stack([nx, ny, -nz], axis=1)  # towards the viewer
            l = self._light
            diff = np.maximum(0.0, n @ l)
            h = l + np.array([0.0, 0.0, -1.0])
            h /= np.linalg.norm(h) or 1.0
            spec = np.maximum(0.0, n @ h) ** self._shininess
            shade = np.clip(self._ambient + self._diffuse * diff, 0.0, 1.0)
            sq = np.rint(shade * 255.0).astype(np.int64)
            pq = np.rint(np.clip(self._specular * spec, 0.0, 1.0) * 255.0).astype(np.int64)
            st = (dx, dy, nz, sq | (pq << 8), R)
            self._stencils[key] = st
        return st

    # -------------------------------------------------------------- drawing
    def _text_patch(self, text: str, kind: str) -> np.ndarray:
        font = self._font_title if kind == "title" else self._font_label
        return cached_text(self._text_cache, (kind, text), text, font, self._fg, self._bg)

    def _estimate_radius(self, x: np.ndarray) -> float:
        good = x[np.isfinite(x).all(axis=1)]
        if len(good) >= 2:
            ext = np.sort(good.max(axis=0) - good.min(axis=0))
            if ext[0] > 0.0:
                return 0.5 * float(np.cbrt(np.prod(ext) / len(good)))
            if ext[1] > 0.0:
                return 0.5 * math.sqrt(ext[1] * ext[2] / len(good))
        return 2.0 * self.camera.distance / self.focal_px  # ~2 px at the target

    def draw(self, x, values=None, time: Optional[float] = None, title: Optional[str] = None) -> np.ndarray:
        """Render one frame.

        x : (N, 3) positions in m; values : (N,) scalars (``None``: one colour,
        the middle of the colour map); time : simulated time in s (``None``:
        no time label); title : optional text at the top left.
        Returns an (H, W, 3) uint8 RGB image.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3:
            if x.size == 0:
                x = x.reshape(0, 3)
            else:
                raise ValueError(f"x must have shape (N, 3), got {x.shape}")
        n = x.shape[0]
        if values is None:
            cidx = np.full(n, 128, dtype=np.intp)
        else:
            v = np.asarray(values, dtype=np.float64).reshape(-1)
            if v.shape[0] != n:
                raise ValueError(f"values has {v.shape[0]} entries for {n} particles")
            cidx = color_index(v, self.vmin, self.vmax)
        if self.particle_radius is None and n:
            self.particle_radius = self._estimate_radius(x)

        W, H = self.width, self.height
        frame = self._background.copy().reshape(-1)
        zbuf = None
        if n:
            zbuf = self._draw_particles(x, cidx, frame)
        if self._face_pix.size or self._edge_pix.size:
            if zbuf is None:
                zbuf = np.full(W * H, np.inf, dtype=np.float32)
            self._draw_geometry(frame, zbuf)

        frame = frame.reshape(H, W)
        if self._panel is not None:
            px, py, _, _ = self.panel_rect
            blit(frame, self._panel, px, py)
        pad = self._pad
        if title:
            blit(frame, self._text_patch(str(title), "title"), pad, pad)
        if time is not None:
            p = self._text_patch(self.time_format.format(float(time)), "label")
            blit(frame, p, W - pad - p.shape[1], pad)
        return unpack(frame)

    __call__ = draw

    def _draw_particles(self, x: np.ndarray, cidx: np.ndarray, frame: np.ndarray) -> Optional[np.ndarray]:
        """Splat the spheres into ``frame`` (flat packed); returns the depth buffer (flat, inf = empty)."""
        W, H, f = self.width, self.height, self.focal_px
        cam, rad = self.camera, self.particle_radius
        xc = cam.to_camera(x)
        z = xc[:, 2]
        with np.errstate(invalid="ignore"):
            keep = z > max(rad, cam.near)  # NaN -> False
        if not keep.all():
            xc, z, cidx = xc[keep], z[keep], cidx[keep]
        if len(z) == 0:
            return None
        inv = f / z
        col = 0.5 * W + xc[:, 0] * inv
        row = 0.5 * H - xc[:, 1] * inv
        rpx = np.minimum(rad * inv, float(self.max_radius_px))
        rkey = np.rint(rpx * 4.0).astype(np.int64)
        np.maximum(rkey, 1, out=rkey)
        ext = np.floor(rkey / 4.0 + 1e-9)
        with np.errstate(invalid="ignore"):
            ci = np.floor(col)
            ri = np.floor(row)
            keep = (ci + ext >= 0) & (ci - ext < W) & (ri + ext >= 0) & (ri - ext < H)
        if not keep.all():
            z, cidx, ci, ri, rkey = z[keep], cidx[keep], ci[keep], ri[keep], rkey[keep]
        m = len(z)
        if m == 0:
            return None
        if m > _PID_MAX:
            raise ValueError(f"{m} visible particles: at most {_PID_MAX} per frame are supported")

        # canvas padding: a kept centre may lie up to one stencil extent outside the image and
        # its stencil reaches one more extent beyond, so pad by twice the largest extent
        P = 2 * int(math.floor(rkey.max() / 4.0 + 1e-9))
        cw, ch = W + 2 * P, H + 2 * P
        if self._zkey.size < cw * ch:
            self._zkey = np.empty(cw * ch, dtype=np.int64)
        zkey = self._zkey[:cw * ch]
        zkey.fill(_EMPTY)

        zlo = float(z.min()) - 1.001 * rad  # margin: zq >= dz for every fragment despite rounding
        zhi = float(z.max())
        qs = _DEPTH_MAX / max(zhi - zlo, 1e-30 * max(abs(zhi), 1.0))
        zq = np.floor((z - zlo) * qs).astype(np.int64)
        np.clip(zq, 0, _DEPTH_MAX, out=zq)
        centre = (ri.astype(np.int64) + P) * cw + (ci.astype(np.int64) + P)
        base = (zq << 40) | (np.arange(m, dtype=np.int64) << 16)

        order = np.argsort(rkey, kind="stable")
        keys_sorted = rkey[order]
        bounds = np.flatnonzero(np.diff(keys_sorted)) + 1
        starts = np.concatenate([[0], bounds])
        stops = np.concatenate([bounds, [m]])
        for s0, s1 in zip(starts, stops):
            dx, dy, nz, light, _ = self._stencil(int(keys_sorted[s0]))
            off = dy * cw + dx
            # key = (zq - dz) << 40 | pid << 16 | light, built as A[:, None] - B[None, :]
            dzq = np.floor(rad * nz * qs).astype(np.int64)
            bvec = (dzq << 40) - light
            step = max(1, _MAX_FRAGMENTS // len(off))
            for c0 in range(s0, s1, step):
                idx = order[c0:min(c0 + step, s1)]
                pix = (centre[idx][:, None] + off[None, :]).ravel()
                key = (base[idx][:, None] - bvec[None, :]).ravel()
                np.minimum.at(zkey, pix, key)

        inner = zkey.reshape(ch, cw)[P:P + H, P:P + W]
        mask = inner != _EMPTY
        k = inner[mask]
        cov = np.flatnonzero(mask)
        pid = (k >> 16) & _PID_MAX
        shade = (k & 0xFF).astype(np.float32) * np.float32(1.0 / 255.0)
        spec = ((k >> 8) & 0xFF).astype(np.float32)
        rgb = self._pal_f[cidx[pid]]
        rgb *= shade[:, None]
        rgb += spec[:, None]
        np.minimum(rgb, 255.0, out=rgb)
        rgb += 0.5
        frame[cov] = pack(rgb.astype(np.uint8))
        if not (self._face_pix.size or self._edge_pix.size):
            return None  # nothing to depth-test against the particles
        zbuf = np.full(W * H, np.inf, dtype=np.float32)
        zbuf[cov] = (zlo + (k >> 40).astype(np.float64) / qs).astype(np.float32)
        return zbuf

    def _draw_geometry(self, frame: np.ndarray, zbuf: np.ndarray) -> None:
        tol = np.float32(0.1 * (self.particle_radius or 0.0))
        if self._face_pix.size:
            p = self._face_pix
            sel = self._face_z < zbuf[p] + tol  # face in front of what is drawn there
            if sel.any():
                p = p[sel]
                old = frame[p].view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)
                a = self._obst_alpha
                new = (1.0 - a) * old + a * self._face_rgb[sel] + 0.5
                frame[p] = pack(np.clip(new, 0, 255).astype(np.uint8))
        if self._edge_pix.size:
            p = self._edge_pix
            vis = self._edge_z <= zbuf[p] + tol
            frame[p[vis]] = self._edge_packed
            if self._hidden_alpha > 0.0 and not vis.all():
                q = p[~vis]
                old = frame[q].view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)
                a = self._hidden_alpha
                new = (1.0 - a) * old + a * np.array(self._edge, np.float32) + 0.5
                frame[q] = pack(np.clip(new, 0, 255).astype(np.uint8))
