"""The 3D frames' pinhole camera, and the box geometry it projects: corners, faces, edges, and
their pixels (faces by polygon fill with per-pixel depth, edges as thick sampled lines), both
clipped at the near plane."""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np

# box topology: corner k has coordinates (hi if bit d of k else lo) along axis d
BOX_EDGES = [(a, a | (1 << d)) for a in range(8) for d in range(3) if not a & (1 << d)]


def vec3(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def box(b, name: str) -> Tuple[np.ndarray, np.ndarray]:
    try:
        lo, hi = b
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (lower, upper) pair of 3-vectors, got {b!r}") from None
    lo, hi = vec3(lo, f"{name} lower corner"), vec3(hi, f"{name} upper corner")
    if not np.all(hi >= lo):
        raise ValueError(f"{name}: need lower <= upper, got {lo.tolist()} and {hi.tolist()}")
    return lo, hi


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[hi[d] if k & (1 << d) else lo[d] for d in range(3)] for k in range(8)])


def box_faces(lo: np.ndarray, hi: np.ndarray):
    """Yield (4 corners in order, outward unit normal) for the 6 faces."""
    c = box_corners(lo, hi)
    for d in range(3):
        e1, e2 = (d + 1) % 3, (d + 2) % 3
        for side in (0, 1):
            base = side << d
            quad = [base, base | (1 << e1), base | (1 << e1) | (1 << e2), base | (1 << e2)]
            n = np.zeros(3)
            n[d] = 1.0 if side else -1.0
            yield c[quad], n


class Camera:
    """Pinhole camera looking from ``position`` at ``target``.

    ``fov_deg`` is the vertical field of view in degrees, 0 < fov < 180;
    ``up`` is the world direction that appears upwards (must not be parallel
    to the viewing direction).  ``near`` (default 1e-3 x the target distance)
    is the near clipping distance for lines and faces.
    """

    def __init__(self, position: Sequence[float], target: Sequence[float], fov_deg: float = 40.0,
                 up: Sequence[float] = (0.0, 0.0, 1.0), near: Optional[float] = None):
        self.position = vec3(position, "camera position")
        self.target = vec3(target, "camera target")
        fov = float(fov_deg)
        if not (math.isfinite(fov) and 0.0 < fov < 180.0):
            raise ValueError(f"camera fov_deg must lie in (0, 180) degrees, got {fov_deg!r}")
        self.fov_deg = fov
        view = self.target - self.position
        dist = float(np.linalg.norm(view))
        scale = max(float(np.abs(self.position).max()), float(np.abs(self.target).max()), 1e-300)
        if dist <= 1e-12 * scale:
            raise ValueError(f"camera position equals target ({self.position.tolist()}): "
                             "the viewing direction is undefined")
        self.distance = dist
        fwd = view / dist
        up_v = vec3(up, "camera up")
        nu = float(np.linalg.norm(up_v))
        if nu == 0.0:
            raise ValueError("camera up vector must be non-zero")
        right = np.cross(fwd, up_v / nu)
        nr = float(np.linalg.norm(right))
        if nr < 1e-9:
            raise ValueError(f"camera up {tuple(up_v.tolist())} is parallel to the viewing direction "
                             f"{tuple(fwd.round(6).tolist())}; choose another up vector")
        self.forward = fwd
        self.right = right / nr
        self.up = np.cross(self.right, fwd)
        self.near = float(near) if near is not None else 1e-3 * dist
        if not (math.isfinite(self.near) and self.near > 0.0):
            raise ValueError(f"camera near must be > 0, got {near!r}")
        # world -> camera: xc = R (x - position), rows = right, up, forward
        self.rotation = np.stack([self.right, self.up, self.forward])

    def __repr__(self) -> str:
        return (f"Camera(position={tuple(self.position.round(6).tolist())}, "
                f"target={tuple(self.target.round(6).tolist())}, fov_deg={self.fov_deg:g}, "
                f"up={tuple(self.up.round(6).tolist())})")

    @classmethod
    def fit(cls, lo: Sequence[float], hi: Sequence[float], view_dir: Sequence[float] = (1.0, -1.8, 1.0),
            fov_deg: float = 35.0, aspect: float = 16 / 9, up: Sequence[float] = (0.0, 0.0, 1.0),
            margin: float = 1.1) -> "Camera":
        """Camera aimed at the centre of box [lo, hi] from direction ``view_dir``
        (target -> camera), as close as it can be with all 8 corners inside the
        image, shrunk by ``margin`` (> 1 leaves a border) for aspect ratio
        width / height ``aspect``."""
        lo, hi = vec3(lo, "lo"), vec3(hi, "hi")
        d = vec3(view_dir, "view_dir")
        if not np.linalg.norm(d) > 0:
            raise ValueError("view_dir must be non-zero")
        centre = 0.5 * (lo + hi)
        probe = cls(centre + d, centre, fov_deg, up)
        rel = box_corners(lo, hi) - centre
        xc, yc, zc = (rel @ probe.rotation.T).T
        tv = math.tan(math.radians(fov_deg) / 2.0) / float(margin)
        th = tv * float(aspect)
        dist = float(np.max(np.concatenate([np.abs(xc) / th - zc, np.abs(yc) / tv - zc])))
        dist = max(dist, 1e-9 + float(np.max(-zc)) if len(zc) else 1e-9)
        return cls(centre + probe.forward * -dist, centre, fov_deg, up)

    def focal_px(self, height: int) -> float:
        """Focal length in pixels for an image ``height`` pixels high."""
        return 0.5 * float(height) / math.tan(math.radians(self.fov_deg) / 2.0)

    def to_camera(self, x) -> np.ndarray:
        """World points (N, 3) -> camera coordinates (N, 3): right, up, depth."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        # einsum, not matmul: (N, 3) @ (3, 3) through BLAS is slow and thread-hungry
        out = np.einsum("ij,kj->ik", x, self.rotation)
        out -= self.rotation @ self.position
        return out

    def project(self, x, resolution: Tuple[int, int] = (1280, 720)) -> Tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> (continuous pixel coordinates (N, 2) as (col, row), depth (N,)).

        Points with depth <= 0 (behind the camera) get NaN pixel coordinates."""
        W, H = (int(v) for v in resolution)
        xc = self.to_camera(x)
        f = self.focal_px(H)
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0.0, f / np.where(z > 0.0, z, 1.0), np.nan)
        return np.stack([0.5 * W + xc[:, 0] * inv, 0.5 * H - xc[:, 1] * inv], axis=1), z


def rasterise_face(cam: "Camera", size: Tuple[int, int], quad_world: np.ndarray, n_world: np.ndarray):
    """Pixels (flat indices) covered by a planar polygon and their depths, near-plane clipped."""
    from PIL import Image, ImageDraw

    W, H = size
    f = cam.focal_px(H)
    pc = cam.to_camera(quad_world)
    # Sutherland-Hodgman against z >= near
    out = []
    for i in range(len(pc)):
        a, b = pc[i], pc[(i + 1) % len(pc)]
        ina, inb = a[2] >= cam.near, b[2] >= cam.near
        if ina:
            out.append(a)
        if ina != inb:
            t = (cam.near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    if len(out) < 3:
        return np.empty(0, np.intp), np.empty(0, np.float32)
    poly = np.array(out)
    cols = 0.5 * W + f * poly[:, 0] / poly[:, 2]
    rows = 0.5 * H - f * poly[:, 1] / poly[:, 2]
    lim = 4.0 * (W + H)  # keep Pillow's integer maths sane for near-plane vertices
    pts = [(float(np.clip(c - 0.5, -lim, lim)), float(np.clip(r - 0.5, -lim, lim)))
           for c, r in zip(cols, rows)]
    img = Image.new("L", (W, H), 0)
    ImageDraw.Draw(img).polygon(pts, fill=255)
    idx = np.flatnonzero(np.asarray(img).reshape(-1))
    if idx.size == 0:
        return idx.astype(np.intp), np.empty(0, np.float32)
    # depth by ray-plane intersection: n_c . X = h with X = zc * (dx, dy, 1)
    n_c = cam.rotation @ n_world
    h = float(n_c @ pc[0])
    r, c = np.divmod(idx, W)
    dxr = (c + 0.5 - 0.5 * W) / f
    dyr = -(r + 0.5 - 0.5 * H) / f
    den = n_c[0] * dxr + n_c[1] * dyr + n_c[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = h / den
    ok = np.isfinite(z) & (z > 0)
    return idx[ok].astype(np.intp), z[ok].astype(np.float32)


def edge_pixels(cam: "Camera", size: Tuple[int, int], lo: np.ndarray, hi: np.ndarray, w: int):
    """Flat pixel indices and depths of the 12 box edges (near-plane clipped, ``w`` px thick)."""
    W, H = size
    f = cam.focal_px(H)
    corners = cam.to_camera(box_corners(lo, hi))
    o = np.arange(w) - (w - 1) / 2.0
    oc, orow = (a.ravel() for a in np.meshgrid(o, o))
    pix, dep = [], []
    for i, j in BOX_EDGES:
        a, b = corners[i].copy(), corners[j].copy()
        if a[2] < cam.near and b[2] < cam.near:
            continue
        if a[2] < cam.near or b[2] < cam.near:
            t = (cam.near - a[2]) / (b[2] - a[2])
            p = a + t * (b - a)
            if a[2] < cam.near:
                a = p
            else:
                b = p
        pa = np.array([f * a[0] / a[2], -f * a[1] / a[2]])
        pb = np.array([f * b[0] / b[2], -f * b[1] / b[2]])
        n = int(min(np.ceil(2.0 * np.hypot(*(pb - pa))), 8 * (W + H))) + 2
        t = np.linspace(0.0, 1.0, n)[:, None]
        s = a + t * (b - a)
        col = 0.5 * W + f * s[:, 0] / s[:, 2]
        row = 0.5 * H - f * s[:, 1] / s[:, 2]
        c = np.floor(col[:, None] + oc[None, :]).ravel()
        r = np.floor(row[:, None] + orow[None, :]).ravel()
        z = np.repeat(s[:, 2], len(oc))
        ok = (c >= 0) & (c < W) & (r >= 0) & (r < H)
        pix.append((r[ok] * W + c[ok]).astype(np.intp))
        dep.append(z[ok])
    if not pix:
        return np.empty(0, np.intp), np.empty(0, np.float32)
    pix, dep = np.concatenate(pix), np.concatenate(dep)
    order = np.lexsort((dep, pix))  # per pixel the nearest sample first
    pix, dep = pix[order], dep[order]
    first = np.ones(len(pix), dtype=bool)
    first[1:] = pix[1:] != pix[:-1]
    return pix[first], dep[first].astype(np.float32)
