"""Scene files: the schema (:mod:`.schema`), reading YAML and ``--set`` overrides
(:mod:`.loading`), validation (:mod:`.parse`), the memory budget (:mod:`.budget`), the key
reference (:mod:`.docs`) and the scene's motions (:mod:`.motions`).

This package is the only code that knows the file format.  Bad input never starts a run: it
raises :class:`SceneError` naming the file, the key path and what was expected.
"""
from .budget import (available_memory, bytes_per_cell, bytes_per_particle, default_capacity,
                     estimate_memory, estimate_particles)
from .docs import key_default, scene_docs
from .loading import apply_override, load_scene
from .motions import parse_moves, scene_motions
from .parse import parse_scene
from .schema import REQUIRED, Scene, SceneError

__all__ = ["Scene", "SceneError", "REQUIRED", "load_scene", "parse_scene", "apply_override",
           "scene_docs", "key_default", "scene_motions", "parse_moves", "estimate_particles",
           "estimate_memory", "bytes_per_particle", "bytes_per_cell", "default_capacity",
           "available_memory"]
