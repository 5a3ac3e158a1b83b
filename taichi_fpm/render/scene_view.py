"""The picture of a scene: a 2D or 3D frame set up from the scene (view, walls and obstacles,
colour scale), and the solids where their bodies have moved them.  Takes the scene and its
body motions, never the solver."""
from __future__ import annotations

import math

import numpy as np

from ..scene import Scene
from ..setup import fluid_height


def colour_range(scene: Scene) -> tuple[str, str, float, str]:
    """(label, unit, vmax, colour map) for ``output.colour_by``."""
    H = fluid_height(scene)
    g = float(np.linalg.norm(scene.gravity)) or 9.81
    if scene.output.colour_by == "pressure":
        return "pressure", "Pa", scene.material.density * g * H, "plasma"
    return "speed", "m/s", math.sqrt(2.0 * g * H), "viridis"


def make_frame3d(scene: Scene):
    """A :class:`render3d.Frame3D` for a 3D scene: the camera of ``output.camera`` (by default
    one that frames the container), the container's edges, the obstacles translucent."""
    from .frame3d import Camera, Frame3D
    lo = np.array(scene.container.lower, float)
    hi = np.array(scene.container.upper, float)
    cam, res = scene.output.camera, tuple(scene.output.resolution)
    if cam.position is None:
        camera = Camera.fit(lo, hi, fov_deg=cam.fov, aspect=res[0] / res[1], margin=1.25)
        if cam.target is not None:
            camera = Camera(camera.position, cam.target, cam.fov)
    else:
        camera = Camera(cam.position, cam.target if cam.target is not None else 0.5 * (lo + hi),
                        cam.fov)
    label, unit, vmax, cmap = colour_range(scene)
    return Frame3D(camera, resolution=res, field_label=label, unit=unit, vmin=0.0, vmax=vmax,
                   cmap=cmap, container=(lo, hi),
                   obstacles=[(b.lower, b.upper) for b in scene.obstacles],
                   particle_radius=0.5 * scene.discretisation.dx)


def _wall_boxes(scene: Scene):
    """The 2D picture's solids as [(body, (lower, upper))]: thin walls around the container
    (no lid on an open top) on body 0, each obstacle on its own body."""
    lo = np.array(scene.container.lower, float)
    hi = np.array(scene.container.upper, float)
    w = max(1.5 * scene.discretisation.dx, 0.012 * float((hi - lo).max()))  # wall thickness
    boxes = [((lo[0] - w, lo[1] - w), (hi[0] + w, lo[1])),   # floor
             ((lo[0] - w, lo[1]), (lo[0], hi[1])),           # left
             ((hi[0], lo[1]), (hi[0] + w, hi[1]))]           # right
    if not scene.container.open_top:
        boxes.append(((lo[0] - w, hi[1]), (hi[0] + w, hi[1] + w)))
    return [(0, b) for b in boxes] + [(k + 1, (tuple(b.lower), tuple(b.upper)))
                                      for k, b in enumerate(scene.obstacles)]


def solid_polygons(scene: Scene, bodies, t: float) -> list:
    """The 2D picture's solids at time t as world polygons, each moved (and turned) with its
    body's frame."""
    out = []
    for b, (lo, hi) in _wall_boxes(scene):
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        out.append(bodies.frame(b, t).to_world(corners))
    return out


def make_frame(scene: Scene, bodies=None):
    """A :class:`render.Frame2D` for a 2D scene: the container with a margin, thin walls around
    it (no lid on an open top), the obstacles as solid boxes; with moving ``bodies`` the view
    holds wherever the tank goes over the run (the solids are then drawn per frame)."""
    from .frame2d import Frame2D
    lo = np.array(scene.container.lower, float)
    hi = np.array(scene.container.upper, float)
    ext = float((hi - lo).max())
    w = max(1.5 * scene.discretisation.dx, 0.012 * ext)      # wall thickness in the picture
    m = w + 0.03 * ext                                        # margin around the walls
    if bodies:
        lo, hi = bodies.extent(lo - w, hi + w, scene.time.end)
        lo, hi = lo + w, hi - w
    label, unit, vmax, cmap = colour_range(scene)
    return Frame2D(lo - m, hi + m, resolution=tuple(scene.output.resolution), field_label=label,
                   unit=unit, vmin=0.0, vmax=vmax, cmap=cmap,
                   solids=[box for _, box in _wall_boxes(scene)],
                   particle_diameter=scene.discretisation.dx)
