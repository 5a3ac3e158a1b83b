"""Headless rendering of particle fields: 2D frames (:mod:`.frame2d`), 3D frames with a pinhole
camera (:mod:`.frame3d`, :mod:`.camera`), what they share (:mod:`.base`), PNG and MP4 writing
(:mod:`.video`), a scene's picture (:mod:`.scene_view`) and still montages (:mod:`.montage`).
Rendering takes numpy arrays and the scene, never the solver.
"""
from .base import available_colormaps, colormap, nice_ticks
from .camera import Camera
from .frame2d import Frame2D
from .frame3d import Frame3D
from .video import VideoWriter, load_png, save_png

__all__ = ["Frame2D", "Frame3D", "Camera", "VideoWriter", "save_png", "load_png", "colormap",
           "available_colormaps", "nice_ticks"]
