"""A scene's ``motions`` sections bound to the motion library (:mod:`taichi_fpm.motions`):
which bodies each moves, the motion built from its keys, and the checks across motions.

Bodies: 0 is the container, b = 1.. the obstacles in scene order.  A motion moves either the
whole tank (the container with every obstacle) or one obstacle (a wave paddle is an obstacle
box).  Numpy only (no Taichi): scene loading builds every motion once to check it.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np

from ..motions import MOTION_KEYS, make_motion
from .schema import Motion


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


def rotates(m) -> bool:
    return m.type == "roll" or (m.type == "table" and m.kind == "angle")


_SCENE_KEYS = {f.name for f in fields(Motion)}


def motion_spec(m) -> dict:
    """The plain dict of :func:`~taichi_fpm.motions.make_motion` for a scene's Motion section:
    the scene keys that the motion's type reads (``MOTION_KEYS``); a rotation's axis is the
    scene key ``rotation_axis`` (``axis`` is the direction of a translation)."""
    required, optional = MOTION_KEYS[m.type]
    spec = {}
    for k in sorted(required | optional):
        name = "rotation_axis" if (k == "axis" and rotates(m)) else k
        if name in _SCENE_KEYS and getattr(m, name) is not None:
            v = getattr(m, name)
            spec[k] = list(v) if isinstance(v, tuple) else v
    if m.type == "table" and m.kind == "displacement":
        spec.pop("kind")
    spec["type"] = m.type
    return spec


def build_motion(m, scene):
    """(bodies, motion) of one scene Motion section; ValueError names what is wrong."""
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
