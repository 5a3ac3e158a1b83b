"""The public Python API, re-exported by the package (``import taichi_fpm as fpm``):

    scene = fpm.load_scene("scenes/dam_break_2d.yaml", {"discretisation.dx": 0.01})
    fpm.check(scene)                        # particle counts, neighbours, first dt
    sim = fpm.Simulation(scene)
    sim.step(); sim.run(until=0.2)
    st = sim.state()                        # st.x, st.v, st.p, st.kind, st.surface (numpy)
    run = fpm.run(scene, out="renders/db")  # a whole run folder, as `taichi-fpm run` writes
    fpm.open_run("renders/db").probes["front"]

Names follow the command line (``run``, ``check``) and the usual shape of simulation
libraries: a scene is data, a :class:`Simulation` is stepped, a run folder is opened.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .constants import FLUID, KIND_NAMES, WALL
from .scene import Scene
from .scene import load_scene as _load_scene


def load_scene(path, overrides=None) -> Scene:
    """Read and check a scene file.  ``overrides``: ``["key.path=value", ...]`` as ``--set``
    takes them, or a mapping ``{"key.path": value}`` (lists index as ``motions[0].period``).
    Bad input raises :class:`~taichi_fpm.scene.SceneError` naming the file and the key."""
    if isinstance(overrides, dict):
        import yaml
        overrides = [f"{k}={yaml.safe_dump(v, default_flow_style=True).strip()}"
                     .removesuffix("\n...") for k, v in overrides.items()]
    return _load_scene(path, list(overrides or []))


def init(arch: str = "cpu", precision: str = "f64"):
    """Start Taichi on ``arch`` (cpu, gpu, cuda, vulkan) in ``precision`` (f64, f32), once per
    process; a :class:`Simulation` started without it runs on the CPU."""
    from .solver import backend
    return backend.init(arch, precision, announce=None)


@dataclass(frozen=True)
class CheckReport:
    """What ``taichi-fpm check`` prints: counts by kind, resolution, neighbours, first dt."""
    counts: dict
    removed_in_obstacles: int
    dx: float
    h0: float
    n0: float
    neighbours_fluid: np.ndarray
    neighbours_wall: np.ndarray
    capacity: int
    first_dt: float

    def lines(self, scene: Scene) -> list[str]:
        def stats(a):
            return "-" if a.size == 0 else f"min {a.min()}, mean {a.mean():.1f}, max {a.max()}"
        return [f"dx = {self.dx:g} m, h0 = {self.h0:g} m (support ratio "
                f"{scene.discretisation.support_ratio:g}), n0 = {self.n0:.6g}",
                f"neighbours per particle (within h0): fluid {stats(self.neighbours_fluid)}; "
                f"wall {stats(self.neighbours_wall)}",
                f"neighbour-list capacity: {self.capacity} per particle",
                f"expected first dt: {self.first_dt:.3e} s (dt_max {scene.time.dt_max:g} s); "
                f"end time {scene.time.end:g} s"]


def check(scene: Scene, particles=None) -> CheckReport:
    """Build the scene's particles and neighbour lists (no time step) and report them."""
    from .setup import build_particles
    from .solver import Simulation
    P = particles if particles is not None else build_particles(scene)
    sim = Simulation(scene, particles=P, log=lambda m: None)
    sim.stepper.find_neighbours()
    n = sim.f.n[None]
    nn, kind = sim.f.nnbr.to_numpy()[:n], sim.f.state.kind.to_numpy()[:n]
    report = CheckReport(counts={name: P.count(k) for k, name in KIND_NAMES.items()},
                         removed_in_obstacles=P.removed_in_obstacles, dx=sim.dx, h0=sim.h0,
                         n0=sim.n0, neighbours_fluid=nn[kind == FLUID],
                         neighbours_wall=nn[kind == WALL], capacity=sim.f.max_neighbours,
                         first_dt=sim.dt)
    sim.close()
    return report


def run(scene: Scene, out=None, *, end_time: float = None, arch: str = None,
        video: bool = True, overwrite: bool = False, resume: bool = False,
        progress: bool = False, echo=None):
    """Run ``scene`` into the run folder ``out`` (default ``renders/<scene name>``), as
    ``taichi-fpm run`` does, and return it opened (:func:`open_run`): ``.status``, ``.ok``,
    ``.summary``, ``.probes`` ...  A run that fails still returns its folder (status
    "failed", the reason in ``.summary["message"]``); a folder that cannot be used, a bad
    checkpoint or an unavailable backend raise.  ``arch`` None: the backend already started,
    else the CPU.  ``echo``: a function for the log's main lines (default quiet)."""
    from .runs.folder import open_run as _open
    from .runs.runner import run as _run
    out = Path(out) if out is not None else Path("renders") / scene.name
    _run(scene, out, arch=arch, video=video, end_time=end_time, progress=progress, echo=echo,
         overwrite=overwrite, resume=resume)
    return _open(out)
