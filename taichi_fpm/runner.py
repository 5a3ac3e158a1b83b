"""Run a scene to its end and write the run folder.

``run(scene, out_dir, arch)`` steps a :class:`~taichi_fpm.simulation.Simulation` and writes

- ``log.txt``          human log: backend, particle counts, dx, h0, n0, first dt, one line per
                       frame, warnings (escaped particles, retried steps);
- ``steps.jsonl``      ``StepInfo.record()`` of every step (plus ``wall_s``), flushed per line;
- ``probes.csv``       every 1/probe_fps of simulated time: front, residual_height, max_speed,
                       surface_level (``probes.ProbeWriter``);
- ``animation.mp4``    one frame every 1/fps (2D scenes, unless video is off);
- ``still_tT.png``     stills at ``output.stills``;
- ``fields/``          per-frame particle data (``output.fields``): ``frame_NNNNN.vtu`` indexed
                       by ``fields.pvd`` (ParaView), and/or ``frame_NNNNN.npz``;
- ``checkpoint.npz``   the full state every ``output.checkpoint_interval``, at the end and on
                       Ctrl-C (``--resume`` continues from it);
- ``final_state.npz``  x, v, p, kind, id (+ surface, t, step) of the last (good) state, always;
- ``failure.vtu``      after a NaN or a divergence: the offending particles and neighbours;
- ``summary.json``     the run's metadata: version, git revision, scene file and hash, all
                       resolved parameters, arch, counts, start and end, time per phase, status.

Outputs fall on the first step at or past each frame time (the solver picks dt).  A folder
that holds a run is not overwritten unless asked.  Ctrl-C stops after the step in progress
(video kept, checkpoint written); a :class:`SimulationError` is logged, the last good state is
written and ``run`` returns non-zero; an output that cannot be written (a full disk) stops the
run without touching the last checkpoint.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from . import backend, checkpoint, metadata
from .bodies import TankFrame
from .fields import ESCAPED, FLUID, WALL
from .probes import (ProbeWriter, connected_fluid, front_position, pressure_at, residual_height,
                     runup, wave_gauge)
from .scene import Scene

#: return codes of :func:`run` (and of the CLI)
OK, FAILED, BAD_INPUT, INTERRUPTED = 0, 1, 2, 130
FIELDS_DIR, FIELDS_INDEX, FAILURE_FILE = "fields", "fields.pvd", "failure.vtu"

PROBE_NAMES = ("front", "residual_height", "max_speed", "surface_level", "centroid_x")
OUTPUT_FILES = ("log.txt", "steps.jsonl", "probes.csv", "animation.mp4", "final_state.npz",
                "summary.json")


# -- helpers ----------------------------------------------------------------------------------
def fluid_height(scene: Scene) -> float:
    """Height of the initial water (top of the highest fluid block above the container floor)."""
    top = max(b.upper[-1] for b in scene.fluid_blocks)
    return max(top - scene.container.lower[-1], scene.discretisation.dx)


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
    from .render3d import Camera, Frame3D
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
    from .render import Frame2D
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


def probe_names(scene: Scene) -> list[str]:
    """The probe columns of a scene: the standard ones, then its gauges, run-up, pressures."""
    o = scene.output
    return (list(PROBE_NAMES) + [f"gauge_{g:g}" for g in o.gauges] + (["runup"] if o.runup else [])
            + [f"p_{k}" for k in range(len(o.pressure_points))])


def probe_values(scene: Scene, state: dict, frame=None) -> dict:
    """The probe row of one state (positions of particle centres, m).  ``frame``: the tank's
    :class:`~taichi_fpm.bodies.TankFrame` now: gauges, the run-up wall and pressure points are
    tank-fixed points (in a rolling tank the gauges read along the vertical through them)."""
    x, kind = state["x"], state["kind"]
    fluid = kind == FLUID
    dx = scene.discretisation.dx
    frame = TankFrame(np.zeros(scene.dimension)) if frame is None else frame
    lo = frame.to_world(np.asarray(scene.container.lower, float))
    speed = np.linalg.norm(state["v"][fluid], axis=1) if fluid.any() else np.zeros(0)
    surf = fluid & (state["surface"] != 0)
    body = connected_fluid(x, dx, mask=fluid)     # once for every probe of the row
    row = {
        "front": front_position(x, body, dx, axis=0, min_neighbours=0),
        "residual_height": residual_height(x, body, dx, wall_x=lo[0], floor=lo[-1],
                                           min_neighbours=0),
        "max_speed": float(np.nanmax(speed)) if speed.size else float("nan"),
        "surface_level": float(x[surf, -1].mean()) if surf.any() else float("nan"),
        # the fluid's centre of mass along x in the tank's frame (sloshing: its period)
        "centroid_x": (float("nan") if not fluid.any() else
                       float(x[fluid, 0].mean() - frame.d[0]) if frame.R is None else
                       float(frame.to_tank(x[fluid].mean(axis=0))[0])),
    }
    o = scene.output

    def floor_point(xt):
        """World position of the tank-fixed floor point below tank x = xt."""
        pt = np.array(scene.container.lower, float)
        pt[0] = xt
        return frame.to_world(pt)

    for g in o.gauges:
        at = floor_point(g)
        row[f"gauge_{g:g}"] = wave_gauge(x, body, at[0], dx, floor=at[-1], min_neighbours=0)
    if o.runup:
        at = floor_point(scene.container.upper[0])
        row["runup"] = runup(x, body, at[0], dx, floor=at[-1], min_neighbours=0)
    wet = (kind == FLUID) | ((kind == WALL) & (state["surface"] == 0))
    for k, pt in enumerate(o.pressure_points):
        row[f"p_{k}"] = pressure_at(x, state["p"], wet, frame.to_world(pt), scene.h0)
    return row


def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Progress:
    """One status line on stderr, rewritten in place (\\r) at most ``rate`` times a second; on a
    non-terminal stream a plain line every 10 s instead."""

    def __init__(self, end: float, enabled: bool = True, stream=None, rate: float = 4.0):
        self.end, self.enabled = end, enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = 1.0 / rate if self.tty else 10.0
        self.last = -1e9
        self.width = 0
        self.ref = None        # (wall, t, steps) after the first step: excludes compilation

    def update(self, t: float, steps: int, force: bool = False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.ref is None:
            self.ref = (now, t, steps)
            self.last = now
            return
        if not force and now - self.last < self.every:
            return
        self.last = now
        w0, t0, s0 = self.ref
        el = now - w0
        rate = (steps - s0) / el if el > 0 else 0.0
        # The last step overshoots the end time by up to a dt: nothing is left then.
        left = max(self.end - t, 0.0) * el / (t - t0) if t > t0 else float("nan")
        line = (f"t = {t:.4f} / {self.end:g} s  step {steps}  {rate:.1f} steps/s  "
                f"~{_fmt_time(left)} left")
        if self.tty:
            self.stream.write("\r" + line.ljust(self.width))
            self.width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def clear(self):
        if self.enabled and self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.width = 0


class _Log:
    def __init__(self, path: Path, echo, progress: Progress, append: bool = False):
        self.f = open(path, "a" if append else "w", encoding="utf-8")
        self.echo, self.progress = echo, progress

    def __call__(self, msg: str = "", echo: bool = True):
        self.f.write(msg + "\n")
        self.f.flush()
        if echo and self.echo:
            self.progress.clear()
            self.echo(msg)

    def close(self):
        self.f.close()


def start_backend(arch: str | None, precision: str, announce=None) -> backend.Backend:
    """Start Taichi (or reuse the running instance when ``arch`` is None)."""
    if arch is None:
        try:
            return backend.current()
        except RuntimeError:
            arch = "cpu"
    return backend.init(arch, precision, announce=announce)


def still_name(t: float) -> str:
    return f"still_t{t:.3f}.png"


class RunFolderError(RuntimeError):
    """The run folder cannot be used: it holds another run, or it cannot be written."""


def write_state(path: Path, sim) -> None:
    s = sim.state()
    np.savez(path, x=s["x"], v=s["v"], p=s["p"], kind=s["kind"], id=s["id"],
             surface=s["surface"], t=sim.t, step=sim.step_count)


def _existing_outputs(out: Path) -> list[str]:
    names = [n for n in OUTPUT_FILES + (checkpoint.NAME, FIELDS_INDEX, FAILURE_FILE)
             if (out / n).exists()]
    names += sorted(p.name for p in out.glob("still_t*.png"))
    if (out / FIELDS_DIR).is_dir():
        names.append(FIELDS_DIR + "/")
    return names


def prepare_folder(out: Path, overwrite: bool, resume: bool) -> None:
    """Create ``out`` (and check it can be written); refuse to replace a run in it unless
    ``overwrite``; with ``overwrite``, remove that run's outputs (nothing else)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise RunFolderError(f"cannot write the run folder {out}: {e.strerror or e}") from None
    if resume:
        return
    old = _existing_outputs(out)
    if old and not overwrite:
        raise RunFolderError(f"{out} already holds a run ({', '.join(old[:5])}"
                             f"{', ...' if len(old) > 5 else ''}): pass --overwrite to replace "
                             f"it, --resume to continue it, or --out for another folder")
    for name in old:
        p = out / name.rstrip("/")
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


class Outputs:
    """Everything a run writes while it runs, and when: probes, frames (video, stills),
    per-frame particle data, with their schedule.  ``position()`` is the part of a checkpoint
    that lets a resumed run continue the same files."""

    def __init__(self, scene: Scene, out: Path, end: float, video: bool, log,
                 position: dict | None = None, bodies=None, start: float = 0.0):
        self.scene, self.out, self.log = scene, out, log
        self.bodies = bodies if bodies else None    # moving solids: drawn where they are
        o = scene.output
        self.period = 1.0 / o.fps
        self.pperiod = 1.0 / max(o.probe_fps, o.fps)
        self.eps = 1e-9 * max(end, 1.0)
        pos = position or {}
        self.next_k, self.next_p = pos.get("next_k", 0), pos.get("next_p", 0)
        self.n_frames, self.n_fields = pos.get("n_frames", 0), pos.get("n_fields", 0)
        # A resumed run draws the scene's stills from the resume time on, not the list the
        # checkpoint kept: that one was cut at the earlier run's end time (and the stills may
        # have changed).  The one at the resume time itself was drawn before the checkpoint.
        self.stills_written = list(pos.get("stills_written", []))
        self.stills = sorted(s for s in o.stills if start - self.eps <= s <= end + 1e-12
                             and still_name(s) not in self.stills_written)
        past = [s for s in o.stills if s < start - self.eps
                and still_name(s) not in self.stills_written]
        if past:
            log(f"stills at {', '.join(f'{s:g}' for s in past)} s lie before the resume time "
                f"({start:.4g} s): not drawn")
        if position:
            for name, size in position["sizes"].items():   # drop what followed the checkpoint
                with open(out / name, "r+b") as f:
                    f.truncate(size)
        self.steps_f = open(out / "steps.jsonl", "a" if position else "w", encoding="utf-8")
        self.probes = ProbeWriter(out / "probes.csv", probe_names(scene), append=bool(position))
        self.formats = set(o.fields)
        self.pvd = None
        if self.formats:
            (out / FIELDS_DIR).mkdir(exist_ok=True)
            if "vtk" in self.formats:
                from .vtk import PvdSeries
                self.pvd = PvdSeries(out / FIELDS_INDEX, pos.get("pvd"))
        self.writer = None
        self.frame = make_frame(scene, self.bodies) if scene.dimension == 2 else \
            make_frame3d(scene)
        if video and o.video:
            self._open_video(position)

    def _open_video(self, position):
        from .render import VideoWriter
        path = self.out / "animation.mp4"
        old = None
        if position and path.exists():
            old = path.with_name("animation.before-resume.mp4")
            os.replace(path, old)
        self.writer = VideoWriter(path, fps=self.scene.output.fps)
        if old is None:
            return
        try:      # the frames up to the checkpoint, re-encoded into the continued video
            import imageio.v2 as iio
            with iio.get_reader(str(old), format="FFMPEG") as r:
                for k, img in enumerate(r.iter_data()):
                    if k >= self.n_frames:
                        break
                    self.writer.append(img)
            old.unlink()
        except Exception as e:  # noqa: BLE001 - a killed run leaves an unreadable MP4
            self.log(f"warning: the video before the checkpoint could not be read ({e}); it is "
                     f"kept as {old.name} and animation.mp4 starts at the resume time")

    def position(self) -> dict:
        self.steps_f.flush()
        return {"next_k": self.next_k, "next_p": self.next_p, "n_frames": self.n_frames,
                "n_fields": self.n_fields, "stills_written": self.stills_written,
                "stills": self.stills,        # unread since 0a4631d; older versions need it
                "pvd": self.pvd.entries if self.pvd else None,
                "sizes": {"steps.jsonl": self.steps_f.tell(),
                          "probes.csv": os.path.getsize(self.out / "probes.csv")}}

    def record_step(self, info, wall_s: float) -> None:
        rec = info.record()
        rec["wall_s"] = wall_s
        self.steps_f.write(json.dumps(rec) + "\n")
        self.steps_f.flush()

    def write(self, sim, info) -> None:
        """The outputs due at the simulation's current time (nothing if none is due)."""
        t, eps = sim.t, self.eps
        due_frame = t >= self.next_k * self.period - eps
        due_probe = t >= self.next_p * self.pperiod - eps
        due_stills = [s for s in self.stills if t >= s - eps]
        if not (due_frame or due_probe or due_stills):
            return
        st = sim.state()
        fluid = st["kind"] == FLUID
        pv = None
        if due_probe:
            pv = probe_values(self.scene, st, sim.bodies.frame(0, t))
            self.probes.write(t, pv)
            self.next_p = max(self.next_p + 1, int(math.floor((t + eps) / self.pperiod)) + 1)
        img = None
        if self.frame is not None and (due_frame or due_stills):
            vals = (st["p"][fluid] if self.scene.output.colour_by == "pressure"
                    else np.linalg.norm(st["v"][fluid], axis=1))
            moving = {}
            if self.bodies is not None and self.scene.dimension == 2:
                moving["solids"] = solid_polygons(self.scene, self.bodies, t)
            img = self.frame.draw(st["x"][fluid], vals, time=t, title=self.scene.name, **moving)
        if due_frame:
            if self.writer is not None:
                self.writer.append(img)
            self._fields(st, t)
            self.n_frames += 1
            pv = pv or probe_values(self.scene, st, sim.bodies.frame(0, t))
            step_txt = (f"step {info.step:6d}  dt {info.dt:.2e}  umax {info.umax:.3g}  "
                        f"ppe {info.ppe.iterations} it  surface {info.surface}"
                        if info is not None else "initial state")
            self.log(f"t = {t:.4f} s  {step_txt}  front {pv['front']:.4f}  "
                     f"level {pv['surface_level']:.4f}", echo=False)
            self.next_k = max(self.next_k + 1, int(math.floor((t + eps) / self.period)) + 1)
        for s in due_stills:
            self.stills.remove(s)
            if img is not None:
                from .render import save_png
                name = still_name(s)
                save_png(img, self.out / name)
                self.stills_written.append(name)

    def _fields(self, st: dict, t: float) -> None:
        if not self.formats:
            return
        stem = f"{FIELDS_DIR}/frame_{self.n_fields:05d}"
        data = field_arrays(st)
        if "npz" in self.formats:
            tmp = self.out / f"{stem}.npz.part"
            with open(tmp, "wb") as f:
                np.savez_compressed(f, t=t, **data)
            os.replace(tmp, self.out / f"{stem}.npz")
        if "vtk" in self.formats:
            from .vtk import write_vtu
            write_vtu(self.out / f"{stem}.vtu", data["x"], point_data=vtk_point_data(data))
            self.pvd.add(t, f"{stem}.vtu")
        self.n_fields += 1

    def close(self) -> list[str]:
        problems = []
        for h in (self.steps_f, self.probes, self.writer):
            if h is not None:
                try:
                    h.close()
                except Exception as e:  # noqa: BLE001 - keep going: the state matters more
                    problems.append(f"closing an output failed: {e}")
        return problems


def field_arrays(st: dict) -> dict:
    """Per-particle data of a frame: position, velocity, pressure, kind, id, surface flag."""
    return {"x": st["x"], "v": st["v"], "p": st["p"], "kind": st["kind"].astype(np.int32),
            "id": st["id"].astype(np.int32), "surface": st["surface"].astype(np.int32)}


def vtk_point_data(d: dict) -> dict:
    return {"velocity": d["v"], "speed": np.linalg.norm(d["v"], axis=1), "pressure": d["p"],
            "kind": d["kind"], "id": d["id"], "free_surface": d["surface"]}


class _Interrupts:
    """Ctrl-C asks the run to stop after the step in progress (the state stays consistent);
    a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.requested, self._old = False, None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


# -- the run ----------------------------------------------------------------------------------
def run(scene: Scene, out_dir=None, arch: str | None = "cpu", video: bool = True,
        end_time: float | None = None, progress: bool = True, *, echo=print,
        overwrite: bool = False, resume: bool = False) -> int:
    """Run ``scene`` to ``end_time`` (default ``scene.time.end``); outputs go to ``out_dir``
    (default ``renders/<scene.name>``), which must not hold another run unless ``overwrite``.
    ``resume``: continue the run in ``out_dir`` from its checkpoint.  ``arch``: cpu, gpu,
    cuda, vulkan, or None to use the Taichi instance already started.  ``echo`` prints the
    log's main lines (None: quiet).  Returns OK, FAILED or INTERRUPTED; raises RunFolderError
    or CheckpointError, before anything runs, when the folder or its checkpoint cannot be
    used, and backend.BackendError when the backend asked for cannot start."""
    out = Path(out_dir) if out_dir is not None else Path("renders") / scene.name
    ck = None
    params = metadata.scene_parameters(scene)
    if resume:
        ck = checkpoint.load(out)
        diff = metadata.incompatible(ck["meta"]["parameters"], params)
        if diff:
            raise checkpoint.CheckpointError(
                f"{out / checkpoint.NAME} was written by a different scene; changed: "
                + "; ".join(diff[:6]) + (" ..." if len(diff) > 6 else ""))
    start_backend(arch, scene.precision)   # a backend that cannot start leaves no folder
    prepare_folder(out, overwrite, resume)
    return _Run(scene, out, video, end_time, progress, echo, ck, params).go()


class _Run:
    def __init__(self, scene, out, video, end_time, progress, echo, ck, params):
        self.scene, self.out, self.video = scene, out, video
        self.end = float(end_time) if end_time is not None else scene.time.end
        self.ck, self.params = ck, params
        self.prog = Progress(self.end, progress)
        self.log = _Log(out / "log.txt", echo, self.prog, append=ck is not None)
        self.record = metadata.base_record(scene)
        self.record.update(started=metadata.now(), end_time=self.end, resumed_from=None)
        self.sim = self.outputs = self.be = None
        self.status, self.message, self.rc = "finished", "", OK
        self.output_s, self.last_ck = 0.0, None
        self.wall_before = 0.0          # wall time of the run's earlier parts (resume)

    # -- setup --------------------------------------------------------------------------------
    def _start(self):
        from .simulation import Simulation
        scene, log = self.scene, self.log
        self.be = backend.current()        # run() started it
        log(f"scene {scene.name} ({scene.source}), {scene.dimension}D")
        log(self.be.describe())
        self.sim = sim = Simulation(scene, log=lambda m: log(str(m)))
        c = sim.counts()
        log(f"particles: {c['fluid']} fluid, {c['wall']} wall, {c['dummy']} dummy "
            f"({c['fluid'] + c['escaped'] + c['wall'] + c['dummy']} in all)")
        log(f"dx = {sim.dx:g} m, h0 = {sim.h0:g} m (support ratio "
            f"{scene.discretisation.support_ratio:g}), n0 = {sim.n0:.6g}, neighbour capacity "
            f"{sim.f.max_neighbours}")
        position = None
        if self.ck is not None:
            checkpoint.restore(sim, self.ck)
            runner = self.ck["meta"]["runner"]
            position = runner["outputs"]
            self.wall_before = runner.get("wall_s", 0.0)
            # the solver's phase times go on through a checkpoint; so must the outputs'
            self.output_s = runner.get("output_s", 0.0)
            self.record["resumed_from"] = {"t": sim.t, "step": sim.step_count}
            log(f"resumed from {self.out / checkpoint.NAME} at t = {sim.t:.5f} s, step "
                f"{sim.step_count}")
        log(f"{'next' if self.ck else 'expected first'} dt = {sim.dt:.3e} s; end time "
            f"{self.end:g} s; outputs every {1.0 / scene.output.fps:.4g} s")
        self.outputs = Outputs(scene, self.out, self.end, self.video, log, position,
                               bodies=self.sim.bodies, start=sim.t)
        ci = scene.output.checkpoint_interval
        self.next_c = int(math.floor(sim.t / ci + 1e-9)) + 1 if ci > 0 else None
        if self.ck is None:
            try:   # surface flags for the initial frame (step 1 redoes this)
                sim.cells.update(sim.h0)
                sim.surface.detect()
            except Exception:  # noqa: BLE001 - only the initial surface_level depends on it
                pass
            self.outputs.write(sim, None)

    def _checkpoint(self):
        t0 = time.perf_counter()
        runner = {"outputs": self.outputs.position(),
                  "wall_s": self.wall_before + time.perf_counter() - self.wall0,
                  "output_s": self.output_s}
        checkpoint.save(self.out / checkpoint.NAME, self.sim, runner, self.params)
        self.last_ck = (self.sim.t, self.sim.step_count)
        self.output_s += time.perf_counter() - t0

    # -- the loop -----------------------------------------------------------------------------
    def go(self) -> int:
        from .simulation import SimulationError
        self.wall0 = time.perf_counter()
        sim = None
        try:
            with _Interrupts() as stop:
                self._start()
                sim, out, eps = self.sim, self.outputs, self.outputs.eps
                ci = self.scene.output.checkpoint_interval
                while sim.t < self.end - eps and not stop.requested:
                    w = time.perf_counter()
                    try:
                        info = sim.step()
                    except SimulationError as e:
                        self._failed(e)
                        break
                    w1 = time.perf_counter()
                    out.record_step(info, w1 - w)
                    out.write(sim, info)
                    if self.next_c is not None and sim.t >= self.next_c * ci - eps:
                        self._checkpoint()
                        self.next_c = int(math.floor((sim.t + eps) / ci)) + 1
                    self.output_s += time.perf_counter() - w1
                    self.prog.update(sim.t, sim.step_count)
                if stop.requested:
                    raise KeyboardInterrupt
                self.prog.update(sim.t, sim.step_count, force=True)
        except KeyboardInterrupt:
            self.status, self.rc = "interrupted", INTERRUPTED
            if self.sim is not None and self.sim.recover():
                self.log("the step in progress was undone")
            self.message = (f"interrupted at t = {self.sim.t:.4f} s, step {self.sim.step_count}"
                            if self.sim is not None else "interrupted before the first step")
            self.log(self.message)
        except SimulationError as e:      # from the constructor
            self._failed(e)
        except OSError as e:             # an output could not be written (disk full, ...)
            self.status, self.rc = "failed", FAILED
            kept = (f"the last checkpoint (t = {self.last_ck[0]:.5f} s, step {self.last_ck[1]}) "
                    f"is intact in {self.out / checkpoint.NAME}" if self.last_ck
                    else "no checkpoint had been written yet")
            self.message = f"writing the outputs failed: {e}; {kept}"
            self.log(f"error: {self.message}")
        except BaseException as e:
            self.status, self.message = "crashed", f"{type(e).__name__}: {e}"
            self.rc = FAILED
            try:
                self.log(f"error: {self.message}", echo=False)
                first = next((ln for ln in self.message.splitlines() if ln.strip()), self.message)
                self.log.echo and self.log.echo(f"error: {first} (details in log.txt)")
            finally:
                self._finish()
            raise
        self._finish()
        return self.rc

    def _failed(self, e):
        self.status, self.message, self.rc = "failed", str(e), FAILED
        self.log(f"error: {e}")
        diag = getattr(e, "diagnostic", None)
        if diag is not None:
            try:
                from .vtk import write_vtu
                pd = vtk_point_data(diag)
                pd["offending"] = diag["offending"]
                write_vtu(self.out / FAILURE_FILE, diag["x"], point_data=pd)
                self.log(f"the offending particles and their neighbours: {FAILURE_FILE}")
            except (OSError, ValueError) as we:
                self.log(f"warning: could not write {FAILURE_FILE}: {we}")

    # -- the end ------------------------------------------------------------------------------
    def _finish(self):
        sim, log, out = self.sim, self.log, self.out
        self.prog.clear()
        if sim is not None:
            for what, fn in ((checkpoint.NAME, self._final_checkpoint),
                             ("final_state.npz", lambda: write_state(out / "final_state.npz", sim))):
                try:
                    fn()
                except Exception as e:  # noqa: BLE001 - report, keep what is there
                    log(f"warning: could not write {what}: {e}")
        if self.outputs is not None:
            for problem in self.outputs.close():
                log(f"warning: {problem}")
        wall = time.perf_counter() - self.wall0
        total = self.wall_before + wall   # the steps and timings count every part of the run
        rec = self.record
        rec.update(status=self.status, exit_code=self.rc, message=self.message,
                   ended=metadata.now(), wall_s=wall, wall_s_total=total)
        if sim is not None:
            steps = sim.step_count
            timings = dict(sim.timings, output=self.output_s)
            rec.update({
                "t": sim.t, "steps": steps, "steps_per_s": steps / total if total > 0 else None,
                "timings_s": timings,
                "timings_ms_per_step": {k: 1e3 * v / steps for k, v in timings.items()}
                if steps else {},
                "counts": sim.counts(), "escaped_ids": self._escaped_ids(),
                "retried_steps": sim.retries, "dx": sim.dx, "h0": sim.h0, "n0": sim.n0,
                "frames": self.outputs.n_frames if self.outputs else 0,
                "stills": self.outputs.stills_written if self.outputs else [],
                "checkpoint": ({"t": self.last_ck[0], "step": self.last_ck[1]}
                               if self.last_ck else None)})
        if self.be is not None:
            rec["arch"] = {"requested": self.be.requested, "arch": self.be.arch,
                           "precision": self.be.precision}
        try:
            with open(out / "summary.json", "w", encoding="utf-8") as f:
                json.dump(rec, f, indent=2)
        except OSError as e:
            log(f"warning: could not write summary.json: {e}")
        if sim is not None:
            ph = ", ".join(f"{k} {v:.2f}" for k, v in rec["timings_s"].items())
            part = f", {wall:.1f} s of it in this part" if self.wall_before else ""
            log(f"{self.status}: t = {sim.t:.4f} s after {sim.step_count} steps in {total:.1f} s "
                f"wall{part} ({ph} s)")
        else:
            log(f"{self.status} after {wall:.1f} s")
        log(f"outputs in {out}")
        log.close()

    def _final_checkpoint(self):
        """The state at the end (finished or interrupted) is a checkpoint too, so a run can be
        continued to a later end time; after a failure the last good checkpoint stays."""
        if self.status in ("finished", "interrupted") and self.outputs is not None and \
                (self.last_ck is None or self.last_ck[1] != self.sim.step_count):
            self._checkpoint()

    def _escaped_ids(self) -> list[int]:
        if not self.sim.escaped:
            return []
        st = self.sim.state()
        return sorted(int(i) for i in st["id"][st["kind"] == ESCAPED])
