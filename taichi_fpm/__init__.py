"""taichi-fpm: a meshless Finite Pointset Method solver for incompressible free-surface flow.

    import taichi_fpm as fpm
    scene = fpm.load_scene("scenes/dam_break_2d.yaml", {"discretisation.dx": 0.01})
    sim = fpm.Simulation(scene)
    sim.run(until=0.1)
    state = sim.state()          # numpy arrays: state.x, state.v, state.p, state.kind ...
    run = fpm.run(scene, out="renders/dam")      # a whole run folder, as the CLI writes it
    fpm.open_run("renders/dam").probes["front"]

The package is layered (each imports only the layers below it): ``constants``; ``motions``
(prescribed kinematics); ``scene`` (the file format); ``setup`` (particles, bodies);
``solver`` (Taichi fields and kernels, the time step); ``render``; ``runs`` (run folders);
``cases`` (validation data, metrics, sweeps); ``api`` and ``cli``.  Names are imported on
first use, so ``import taichi_fpm`` does not start Taichi.
"""
import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "load_scene": "api", "check": "api", "run": "api", "init": "api", "CheckReport": "api",
    "open_run": "runs.folder", "RunFolder": "runs.folder",
    "Simulation": "solver.simulation", "SimulationError": "solver.simulation",
    "State": "solver.state", "StepInfo": "solver.step",
    "Scene": "scene", "SceneError": "scene",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
