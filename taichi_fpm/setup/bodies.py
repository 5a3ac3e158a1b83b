"""Solids that move by a prescribed motion (paper §3.2-3.3): which body moves how, and each
body's rigid map at any time (numpy).

Bodies: 0 is the container, b = 1.. the obstacles in scene order.  Motions are rigid
translations plus at most one rotation per body (a rolling tank); their kinematics live in
:mod:`taichi_fpm.motions`, the wall particles' motion in :mod:`taichi_fpm.solver.walls`.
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


class BodyMotions:
    """Which body moves how, and its rigid map, velocity and acceleration at any time."""

    def __init__(self, geometry, motions: list):
        """``motions``: [(bodies, motion)] (:func:`taichi_fpm.scene.scene_motions`):
        translations with displacement/velocity/acceleration of t, or at most one rotation
        per body (angle, rates, pivot)."""
        self.geo = geometry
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

    def step_state(self, b: int, t0: float, t1: float) -> dict:
        """Body b over the step t0 -> t1, as the solver's body fields take it: the step's
        displacement, the velocity and acceleration at t1, the box at t1 and, for a rotation,
        the pivot before and after, the rotation at t1 and this step's turn, the angular
        velocity and acceleration at t1 (3-vectors; in 2D about +z)."""
        d0, d1 = self.displacement(b, t0), self.displacement(b, t1)
        u, a = self.kinematics(b, t1)
        s = {"step": d1 - d0, "u": u, "a": a, "lo": self.lo0[b] + d1, "hi": self.hi0[b] + d1}
        m = self.rotation.get(b)
        if m is not None:
            R0, R1 = m.rotation_matrix(t0), m.rotation_matrix(t1)
            s.update(c_old=m.pivot + d0, c=m.pivot + d1, R=R1, dR=R1 @ R0.T,
                     w=self._omega(m, float(m.angular_velocity(t1))),
                     al=self._omega(m, float(m.angular_acceleration(t1))))
        return s
