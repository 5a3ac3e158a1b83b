"""Solids that move by a prescribed motion (paper §3.2-3.3): which body moves how, and the
per-step update of the body fields and the analytic boxes of the wall guard.

Bodies: 0 is the container, b = 1.. the obstacles in scene order.  A motion moves either the
whole tank (the container with every obstacle) or one obstacle (a wave paddle is an obstacle
box).  Motions are rigid translations plus at most one rotation per body (a rolling tank);
their kinematics live in :mod:`motion`, their use inside kernels in :mod:`rigid`.
"""
from __future__ import annotations

import numpy as np


def _box_corners(lo, hi) -> np.ndarray:
    """The 2^d corners of the box [lo, hi]."""
    d = len(lo)
    return np.array([[hi[a] if (c >> a) & 1 else lo[a] for a in range(d)] for c in range(2 ** d)])


class TankFrame:
    """The rigid map of a solid at one time: x = c + R (x_ref - p), c = p + d (probes read
    tank-fixed points through it)."""

    def __init__(self, d: np.ndarray, R: np.ndarray = None, pivot: np.ndarray = None):
        self.d, self.R, self.p = d, R, pivot

    def to_world(self, pts) -> np.ndarray:
        pts = np.asarray(pts, float)
        if self.R is None:
            return pts + self.d
        return self.p + self.d + (pts - self.p) @ self.R.T

    def to_tank(self, pts) -> np.ndarray:
        pts = np.asarray(pts, float)
        if self.R is None:
            return pts - self.d
        return self.p + (pts - self.p - self.d) @ self.R


class MovingBodies:
    def __init__(self, fields, geometry, motions: list):
        """``motions``: [(bodies, motion)]: translations with displacement/velocity/acceleration
        of t, or at most one rotation per body (angle, rates, pivot; see :mod:`motion`)."""
        self.f, self.geo = fields, geometry
        self.dim = geometry.dim
        self.motions = [(bodies, m) for bodies, m in motions if not m.is_rotation]
        self.rotation = {b: m for bodies, m in motions if m.is_rotation for b in bodies}
        self.lo0 = [geometry.lo.copy()] + [lo.copy() for lo, _ in geometry.obstacles]
        self.hi0 = [geometry.hi.copy()] + [hi.copy() for _, hi in geometry.obstacles]
        self.moving = sorted({b for bodies, _ in motions for b in bodies})

    def __bool__(self):
        return bool(self.moving)

    def displacement(self, b: int, t: float) -> np.ndarray:
        """The translation d(t) of body b (its rotation, if any, is about the pivot + d)."""
        return sum((m.displacement(t) for bodies, m in self.motions if b in bodies),
                   np.zeros(self.dim))

    def kinematics(self, b: int, t: float):
        u, a = np.zeros(self.dim), np.zeros(self.dim)
        for bodies, m in self.motions:
            if b in bodies:
                u, a = u + m.velocity(t), a + m.acceleration(t)
        return u, a

    def frame(self, b: int, t: float) -> TankFrame:
        m = self.rotation.get(b)
        d = self.displacement(b, t)
        return TankFrame(d) if m is None else TankFrame(d, m.rotation_matrix(t), m.pivot)

    def extent(self, lo, hi, t_end: float, samples: int = 4001) -> tuple[np.ndarray, np.ndarray]:
        """The box that holds the container's box [lo, hi] wherever it goes over [0, t_end]
        (the cell grid must cover it)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if 0 not in self.moving:
            return lo, hi
        pts = np.concatenate([self.frame(0, t).to_world(_box_corners(lo, hi))
                              for t in np.linspace(0.0, t_end, samples)])
        return np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))

    def top_speed(self, t_end: float, samples: int = 4001) -> float:
        """The largest wall speed over [0, t_end] (a rotation's at the container's farthest
        corner from its pivot)."""
        ts = np.linspace(0.0, t_end, samples)
        top = 0.0
        for b in self.moving:
            u = np.array([np.linalg.norm(self.kinematics(b, t)[0]) for t in ts])
            m = self.rotation.get(b)
            if m is not None:
                reach = max(float(np.linalg.norm(c - m.pivot)) for c in self._corners(b))
                u = u + np.abs(np.array([float(m.angular_velocity(t)) for t in ts])) * reach
            top = max(top, float(u.max()))
        return top

    def _corners(self, b: int) -> np.ndarray:
        return _box_corners(self.lo0[b], self.hi0[b])

    def _omega(self, m, rate: float) -> list:
        """A rate about the rotation axis as a 3-vector (2D: about +z)."""
        return [0.0, 0.0, rate] if self.dim == 2 else (rate * m.axis).tolist()

    def _set(self, b: int, t0: float, t1: float) -> None:
        f = self.f
        d0, d1 = self.displacement(b, t0), self.displacement(b, t1)
        u, a = self.kinematics(b, t1)
        f.body_step[b] = (d1 - d0).tolist()
        f.body_u[b], f.body_a[b] = u.tolist(), a.tolist()
        f.box_lo[b], f.box_hi[b] = (self.lo0[b] + d1).tolist(), (self.hi0[b] + d1).tolist()
        m = self.rotation.get(b)
        f.body_rot[b] = int(m is not None)
        if m is not None:
            R0, R1 = m.rotation_matrix(t0), m.rotation_matrix(t1)
            f.body_c_old[b], f.body_c[b] = (m.pivot + d0).tolist(), (m.pivot + d1).tolist()
            f.body_R[b], f.body_dR[b] = R1.tolist(), (R1 @ R0.T).tolist()
            f.body_w[b] = self._omega(m, float(m.angular_velocity(t1)))
            f.body_al[b] = self._omega(m, float(m.angular_acceleration(t1)))

    def update(self, t0: float, t1: float) -> None:
        """Bodies from t0 to t1: this step's displacement (and turn), the velocity and
        acceleration at t1, and the boxes at t1 (the wall particles then move by
        ``Projection.move_walls``)."""
        for b in self.moving:
            self._set(b, t0, t1)

    def start(self, t: float) -> None:
        """Boxes and wall velocities at time t (a new or resumed run), no displacement."""
        for b in self.moving:
            self._set(b, t, t)


def parse_moves(text: str, n_obstacles: int) -> list[int]:
    """'tank' -> [0, 1, .., n]; 'obstacle N' -> [N + 1].  ValueError otherwise."""
    words = str(text).split()
    if words == ["tank"]:
        return list(range(n_obstacles + 1))
    if len(words) == 2 and words[0] == "obstacle" and words[1].isdigit():
        k = int(words[1])
        if k < n_obstacles:
            return [k + 1]
        raise ValueError(f"there is no obstacle {k} (the scene has {n_obstacles}, counted from 0)")
    raise ValueError(f"expected 'tank' or 'obstacle N', got {text!r}")


#: the Motion keys each type reads (the others keep their defaults and are ignored)
KEYS = {"piston_solitary": ("height_ratio", "depth", "axis", "start"),
        "sway": ("amplitude", "period", "phase", "ramp_periods", "axis"),
        "roll": ("amplitude_deg", "period", "phase", "ramp_periods", "pivot", "rotation_axis"),
        "table": ("file", "axis", "kind", "pivot", "rotation_axis")}


def _rotates(m) -> bool:
    return m.type == "roll" or (m.type == "table" and m.kind == "angle")


def motion_spec(m) -> dict:
    """The plain dict of :func:`motion.make_motion` for a scene's Motion section (a rotation
    takes ``rotation_axis`` as its axis; the translation ``axis`` is then not used)."""
    keys = [k for k in KEYS[m.type] if k != ("axis" if _rotates(m) else "rotation_axis")]
    spec = {k: getattr(m, k) for k in keys if getattr(m, k) is not None}
    if "rotation_axis" in spec:
        spec["axis"] = list(spec.pop("rotation_axis"))
    if "pivot" in spec:
        spec["pivot"] = list(spec["pivot"])
    if m.type == "table" and m.kind == "displacement":
        spec.pop("kind")
    spec["type"] = m.type
    return spec


def build_motion(m, scene):
    """(bodies, motion) of one scene Motion section; ValueError names what is wrong."""
    from pathlib import Path
    from .motion import make_motion
    if m.axis >= scene.dimension:
        raise ValueError(f"axis {m.axis} does not exist in {scene.dimension}D")
    base = Path(scene.source).parent if scene.source and scene.source[0] != "<" else None
    motion = make_motion(motion_spec(m), scene.dimension, base_dir=base)
    # the geometry is built at the reference position: a motion must start there
    off = float(np.max(np.abs(motion.angle(0.0) if motion.is_rotation else
                              motion.displacement(0.0))))
    if off > 1e-12:
        raise ValueError(f"the motion is {off:.3g} {'rad' if motion.is_rotation else 'm'} from "
                         "its reference position at t = 0 (the tank is built there): ramp it "
                         "up (ramp_periods > 0) or give phase 0")
    return parse_moves(m.moves, len(scene.obstacles)), motion


def scene_motions(scene) -> list:
    """[(bodies, motion)] of a scene; ValueError (with the motion's index) where one body
    would rotate twice."""
    out = [build_motion(m, scene) for m in scene.motions]
    turned = set()
    for i, (bodies, motion) in enumerate(out):
        if motion.is_rotation:
            if turned & set(bodies):
                raise ValueError(f"motions[{i}]: a body can have one rotation only")
            turned |= set(bodies)
    # a translation of some of the bodies a rotation turns would stay in world axes while
    # they turn (a paddle's stroke in a rolling tank): not supported
    for i, (bodies, motion) in enumerate(out):
        for j, (rbodies, rot) in enumerate(out):
            if not motion.is_rotation and rot.is_rotation and set(bodies) & set(rbodies) \
                    and not set(rbodies) <= set(bodies):
                raise ValueError(f"motions[{i}]: it translates part of what motions[{j}] "
                                 "turns (a paddle in a rolling tank); its stroke would stay "
                                 "in world axes, which is not supported")
    return out
