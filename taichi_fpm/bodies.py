"""Solids that move by a prescribed motion (paper §3.2-3.3): which body moves how, and the
per-step update of the body fields and the analytic boxes of the wall guard.

Bodies: 0 is the container, b = 1.. the obstacles in scene order.  A motion moves either the
whole tank (the container with every obstacle) or one obstacle (a wave paddle is an obstacle
box).  Motions are rigid translations here; their kinematics live in :mod:`motion`.
"""
from __future__ import annotations

import numpy as np


class MovingBodies:
    def __init__(self, fields, geometry, motions: list):
        """``motions``: [(bodies, motion)], ``motion`` with displacement/velocity/acceleration
        of t (arrays of the dimension)."""
        self.f, self.geo = fields, geometry
        self.dim = geometry.dim
        self.motions = motions
        self.lo0 = [geometry.lo.copy()] + [lo.copy() for lo, _ in geometry.obstacles]
        self.hi0 = [geometry.hi.copy()] + [hi.copy() for _, hi in geometry.obstacles]
        self.moving = sorted({b for bodies, _ in motions for b in bodies})

    def __bool__(self):
        return bool(self.motions)

    def displacement(self, b: int, t: float) -> np.ndarray:
        return sum((m.displacement(t) for bodies, m in self.motions if b in bodies),
                   np.zeros(self.dim))

    def kinematics(self, b: int, t: float):
        u, a = np.zeros(self.dim), np.zeros(self.dim)
        for bodies, m in self.motions:
            if b in bodies:
                u, a = u + m.velocity(t), a + m.acceleration(t)
        return u, a

    def extent(self, t_end: float, samples: int = 4001) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest displacement of the container over [0, t_end] (the cell grid
        must cover where the tank goes)."""
        ts = np.linspace(0.0, t_end, samples)
        d = np.array([self.displacement(0, t) for t in ts]) if 0 in self.moving else \
            np.zeros((1, self.dim))
        return d.min(axis=0), d.max(axis=0)

    def update(self, t0: float, t1: float) -> None:
        """Bodies from t0 to t1: this step's displacement, the velocity and acceleration at
        t1, and the boxes at t1 (the wall particles then move by ``Projection.move_walls``)."""
        f = self.f
        for b in self.moving:
            d1 = self.displacement(b, t1)
            u, a = self.kinematics(b, t1)
            f.body_step[b] = (d1 - self.displacement(b, t0)).tolist()
            f.body_u[b], f.body_a[b] = u.tolist(), a.tolist()
            f.box_lo[b], f.box_hi[b] = (self.lo0[b] + d1).tolist(), (self.hi0[b] + d1).tolist()

    def start(self, t: float) -> None:
        """Boxes and wall velocities at time t (a new or resumed run), no displacement."""
        f = self.f
        for b in self.moving:
            d = self.displacement(b, t)
            u, a = self.kinematics(b, t)
            f.body_step[b] = [0.0] * self.dim
            f.body_u[b], f.body_a[b] = u.tolist(), a.tolist()
            f.box_lo[b], f.box_hi[b] = (self.lo0[b] + d).tolist(), (self.hi0[b] + d).tolist()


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
        "table": ("file", "axis")}


def motion_spec(m) -> dict:
    """The plain dict of :func:`motion.make_motion` for a scene's Motion section."""
    spec = {k: getattr(m, k) for k in KEYS[m.type] if getattr(m, k) is not None}
    spec["type"] = m.type
    return spec


def build_motion(m, scene):
    """(bodies, motion) of one scene Motion section; ValueError names what is wrong."""
    from pathlib import Path
    from .motion import make_motion
    if m.axis >= scene.dimension:
        raise ValueError(f"axis {m.axis} does not exist in {scene.dimension}D")
    base = Path(scene.source).parent if scene.source and scene.source[0] != "<" else None
    return (parse_moves(m.moves, len(scene.obstacles)),
            make_motion(motion_spec(m), scene.dimension, base_dir=base))


def scene_motions(scene) -> list:
    """[(bodies, motion)] of a scene (already validated by the scene parser)."""
    return [build_motion(m, scene) for m in scene.motions]
