"""Setup: what a scene becomes before the time loop -- the initial particles and the analytic
geometry (:mod:`.geometry`), and the bodies' prescribed motions (:mod:`.bodies`).  Numpy only."""
from .bodies import BodyMotions, TankFrame
from .geometry import Geometry, Particles, build_particles, dummy_layer_count, fluid_height

__all__ = ["BodyMotions", "TankFrame", "Geometry", "Particles", "build_particles",
           "dummy_layer_count", "fluid_height"]
