"""Run a scene to its end and write the run folder.

``run(scene, out_dir, arch)`` steps a :class:`~taichi_fpm.simulation.Simulation` and writes

- ``log.txt``          human log: backend, particle counts, dx, h0, n0, first dt, one line per frame;
- ``steps.jsonl``      ``StepInfo.record()`` of every step (plus ``wall_s``), flushed per line;
- ``probes.csv``       every 1/probe_fps of simulated time: front, residual_height, max_speed,
                       surface_level (``probes.ProbeWriter``);
- ``animation.mp4``    one frame every 1/fps (2D scenes, unless video is off);
- ``still_tT.png``     stills at ``output.stills``;
- ``final_state.npz``  x, v, p, kind, id (+ surface, t, step) of the last state, always;
- ``summary.json``     status, steps, wall time, time per phase, counts, backend.

Outputs fall on the first step at or past each frame time (the solver picks dt).  Ctrl-C stops
cleanly (video kept, final state written); a :class:`SimulationError` is logged, the state at
the failure is written and ``run`` returns non-zero.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import backend
from .fields import FLUID
from .probes import ProbeWriter, front_position, residual_height
from .scene import Scene

#: return codes of :func:`run`
OK, FAILED, INTERRUPTED = 0, 1, 130

PROBE_NAMES = ("front", "residual_height", "max_speed", "surface_level")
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


def make_frame(scene: Scene):
    """A :class:`render.Frame2D` for a 2D scene: the container with a margin, thin walls around
    it (no lid on an open top), the obstacles as solid boxes."""
    from .render import Frame2D
    lo = np.array(scene.container.lower, float)
    hi = np.array(scene.container.upper, float)
    ext = float((hi - lo).max())
    w = max(1.5 * scene.discretisation.dx, 0.012 * ext)      # wall thickness in the picture
    m = w + 0.03 * ext                                        # margin around the walls
    solids = [((lo[0] - w, lo[1] - w), (hi[0] + w, lo[1])),   # floor
              ((lo[0] - w, lo[1]), (lo[0], hi[1])),           # left
              ((hi[0], lo[1]), (hi[0] + w, hi[1]))]           # right
    if not scene.container.open_top:
        solids.append(((lo[0] - w, hi[1]), (hi[0] + w, hi[1] + w)))
    solids += [(tuple(b.lower), tuple(b.upper)) for b in scene.obstacles]
    label, unit, vmax, cmap = colour_range(scene)
    return Frame2D(lo - m, hi + m, resolution=tuple(scene.output.resolution), field_label=label,
                   unit=unit, vmin=0.0, vmax=vmax, cmap=cmap, solids=solids,
                   particle_diameter=scene.discretisation.dx)


def probe_values(scene: Scene, state: dict) -> dict:
    """The probe row of one state (positions of particle centres, m)."""
    x, kind = state["x"], state["kind"]
    fluid = kind == FLUID
    dx = scene.discretisation.dx
    lo = scene.container.lower
    speed = np.linalg.norm(state["v"][fluid], axis=1) if fluid.any() else np.zeros(0)
    surf = fluid & (state["surface"] != 0)
    return {
        "front": front_position(x, fluid, dx, axis=0),
        "residual_height": residual_height(x, fluid, dx, wall_x=lo[0], floor=lo[-1]),
        "max_speed": float(np.nanmax(speed)) if speed.size else float("nan"),
        "surface_level": float(x[surf, -1].mean()) if surf.any() else float("nan"),
    }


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
        left = (self.end - t) * el / (t - t0) if t > t0 else float("nan")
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
    def __init__(self, path: Path, echo, progress: Progress):
        self.f = open(path, "w", encoding="utf-8")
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


def write_state(path: Path, sim) -> None:
    s = sim.state()
    np.savez(path, x=s["x"], v=s["v"], p=s["p"], kind=s["kind"], id=s["id"],
             surface=s["surface"], t=sim.t, step=sim.step_count)


# -- the run ----------------------------------------------------------------------------------
def run(scene: Scene, out_dir=None, arch: str | None = "cpu", video: bool = True,
        end_time: float | None = None, progress: bool = True, *, echo=print) -> int:
    """Run ``scene`` to ``end_time`` (default ``scene.time.end``); outputs go to ``out_dir``
    (default ``renders/<scene.name>``).  ``arch``: cpu, gpu, cuda, vulkan, or None to use the
    Taichi instance already started.  ``echo`` prints the log's main lines (None: quiet).
    Returns 0 (finished), 1 (SimulationError) or 130 (interrupted)."""
    from .simulation import Simulation, SimulationError

    out = Path(out_dir) if out_dir is not None else Path("renders") / scene.name
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUT_FILES:
        (out / name).unlink(missing_ok=True)
    for old in out.glob("still_t*.png"):
        old.unlink()
    end = float(end_time) if end_time is not None else scene.time.end
    prog = Progress(end, progress)
    log = _Log(out / "log.txt", echo, prog)
    wall0 = time.perf_counter()
    status, message, rc = "finished", "", OK
    sim = steps_f = probes = writer = frame = None
    n_frames, stills_written = 0, []
    be = None
    try:
        be = start_backend(arch, scene.precision)
        log(f"scene {scene.name} ({scene.source}), {scene.dimension}D")
        log(be.describe())
        sim = Simulation(scene, log=lambda m: log(str(m)))
        c = sim.counts()
        log(f"particles: {c['fluid']} fluid, {c['wall']} wall, {c['dummy']} dummy "
            f"({sum(c.values())} in all)")
        log(f"dx = {sim.dx:g} m, h0 = {sim.h0:g} m (support ratio "
            f"{scene.discretisation.support_ratio:g}), n0 = {sim.n0:.6g}, neighbour capacity "
            f"{sim.f.max_neighbours}")
        log(f"expected first dt = {sim.dt:.3e} s; end time {end:g} s; outputs every "
            f"{1.0 / scene.output.fps:.4g} s")
        steps_f = open(out / "steps.jsonl", "w", encoding="utf-8")
        probes = ProbeWriter(out / "probes.csv", PROBE_NAMES)
        want_video = video and scene.output.video
        if scene.dimension == 2:
            frame = make_frame(scene)
            if want_video:
                from .render import VideoWriter
                writer = VideoWriter(out / "animation.mp4", fps=scene.output.fps)
        elif want_video or scene.output.stills:
            log("note: frames are drawn for 2D scenes only: no video or stills")
        period = 1.0 / scene.output.fps
        pperiod = 1.0 / max(scene.output.probe_fps, scene.output.fps)
        stills = sorted(s for s in scene.output.stills if s <= end + 1e-12)
        eps = 1e-9 * max(end, 1.0)
        next_k = 0            # index of the next frame time k * period
        next_p = 0            # index of the next probe time k * pperiod

        def output(info):
            nonlocal next_k, next_p, n_frames
            t = sim.t
            due_frame = t >= next_k * period - eps
            due_probe = t >= next_p * pperiod - eps
            due_stills = [s for s in stills if t >= s - eps]
            if not (due_frame or due_probe or due_stills):
                return
            st = sim.state()
            fluid = st["kind"] == FLUID
            if due_probe:
                pv = probe_values(scene, st)
                probes.write(t, pv)
                next_p = max(next_p + 1, int(math.floor((t + eps) / pperiod)) + 1)
            img = None
            if frame is not None and (due_frame or due_stills):
                vals = (st["p"][fluid] if scene.output.colour_by == "pressure"
                        else np.linalg.norm(st["v"][fluid], axis=1))
                img = frame.draw(st["x"][fluid], vals, time=t, title=scene.name)
            if due_frame:
                if writer is not None:
                    writer.append(img)
                n_frames += 1
                pv = probe_values(scene, st) if not due_probe else pv
                step_txt = (f"step {info.step:6d}  dt {info.dt:.2e}  umax {info.umax:.3g}  "
                            f"ppe {info.ppe.iterations} it  surface {info.surface}"
                            if info is not None else "initial state")
                log(f"t = {t:.4f} s  {step_txt}  front {pv['front']:.4f}  "
                    f"level {pv['surface_level']:.4f}", echo=False)
                next_k = max(next_k + 1, int(math.floor((t + eps) / period)) + 1)
            for s in due_stills:
                stills.remove(s)
                if img is not None:
                    from .render import save_png
                    name = f"still_t{s:.3f}.png"
                    save_png(img, out / name)
                    stills_written.append(name)

        try:   # surface flags for the initial frame (step 1 redoes this)
            sim.cells.update(sim.h0)
            sim.surface.detect()
        except Exception:  # noqa: BLE001 - only the initial surface_level depends on it
            pass
        output(None)
        while sim.t < end - eps:
            step_wall = time.perf_counter()
            try:
                info = sim.step()
            except SimulationError as e:
                status, message, rc = "failed", str(e), FAILED
                log(f"error: {e}")
                break
            rec = info.record()
            rec["wall_s"] = time.perf_counter() - step_wall
            steps_f.write(json.dumps(rec) + "\n")
            steps_f.flush()
            output(info)
            prog.update(sim.t, sim.step_count)
        else:
            prog.update(sim.t, sim.step_count, force=True)
    except KeyboardInterrupt:
        status, rc = "interrupted", INTERRUPTED
        message = (f"interrupted at t = {sim.t:.4f} s, step {sim.step_count}" if sim is not None
                   else "interrupted before the first step")
        log(message)
    except SimulationError as e:      # from the constructor
        status, message, rc = "failed", str(e), FAILED
        log(f"error: {e}")
    except BaseException as e:
        status, message = "crashed", f"{type(e).__name__}: {e}"
        try:
            log(f"error: {message}", echo=False)
            first = next((ln for ln in message.splitlines() if ln.strip()), message)
            log.echo and log.echo(f"error: {first} (details in log.txt)")
        finally:
            _finish(out, log, prog, sim, steps_f, probes, writer, status, message, wall0, end,
                    be, n_frames, stills_written)
        raise
    _finish(out, log, prog, sim, steps_f, probes, writer, status, message, wall0, end, be,
            n_frames, stills_written)
    return rc


def _finish(out, log, prog, sim, steps_f, probes, writer, status, message, wall0, end, be,
            n_frames, stills_written):
    prog.clear()
    for h in (steps_f, probes, writer):
        if h is not None:
            try:
                h.close()
            except Exception as e:  # noqa: BLE001 - keep going: the state matters more
                log(f"warning: closing an output failed: {e}")
    wall = time.perf_counter() - wall0
    summary = {"status": status, "message": message, "scene": None, "end_time": end,
               "wall_s": wall}
    if sim is not None:
        try:
            write_state(out / "final_state.npz", sim)
        except Exception as e:  # noqa: BLE001
            log(f"warning: could not write final_state.npz: {e}")
        steps = sim.step_count
        summary.update({
            "scene": sim.scene.name, "t": sim.t, "steps": steps,
            "steps_per_s": steps / wall if wall > 0 else None,
            "timings_s": dict(sim.timings),
            "timings_ms_per_step": {k: 1e3 * v / steps for k, v in sim.timings.items()}
            if steps else {},
            "counts": sim.counts(), "dx": sim.dx, "h0": sim.h0, "n0": sim.n0,
            "frames": n_frames, "stills": stills_written})
    if be is not None:
        summary["arch"] = {"requested": be.requested, "arch": be.arch, "precision": be.precision}
    with open(out / "summary.json", "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2)
    if sim is not None:
        ph = ", ".join(f"{k} {v:.2f}" for k, v in sim.timings.items())
        log(f"{status}: t = {sim.t:.4f} s after {sim.step_count} steps in {wall:.1f} s "
            f"wall ({ph} s)")
    else:
        log(f"{status} after {wall:.1f} s")
    log(f"outputs in {out}")
    log.close()
