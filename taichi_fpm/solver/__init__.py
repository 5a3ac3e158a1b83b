"""The solver: Taichi fields (:mod:`.fields`) and the kernels over them -- neighbour search,
MLS stencils, free surface, walls, point cloud, intermediate velocity, pressure equation
(:mod:`.ppe`), projection --, the time step (:mod:`.step`), the simulation (:mod:`.simulation`)
and checkpoints.  Names are imported on first use, so that importing the package does not
start Taichi.
"""
import importlib

_EXPORTS = {"Simulation": "simulation", "SimulationError": "simulation", "StepInfo": "step",
            "PHASES": "step", "Parameters": "params"}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
