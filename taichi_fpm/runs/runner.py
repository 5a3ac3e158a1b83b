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

import csv
import json
import math
import signal
import threading
import time
from pathlib import Path

from ..constants import ESCAPED
from ..scene import Scene
from ..solver import backend, checkpoint
from . import metadata
from .folder import FAILURE_FILE, prepare_folder, write_state
from .outputs import Outputs, vtk_point_data
from .probes import probe_names
from .progress import Progress, RunLog

#: return codes of :func:`run` (and of the CLI)
OK, FAILED, BAD_INPUT, INTERRUPTED = 0, 1, 2, 130


def start_backend(arch: str | None, precision: str, announce=None) -> backend.Backend:
    """Start Taichi (or reuse the running instance when ``arch`` is None)."""
    if arch is None:
        try:
            return backend.current()
        except RuntimeError:
            arch = "cpu"
    return backend.init(arch, precision, announce=announce)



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
        _same_probe_columns(out / "probes.csv", scene)
    start_backend(arch, scene.precision)   # a backend that cannot start leaves no folder
    prepare_folder(out, overwrite, resume)
    return _Run(scene, out, video, end_time, progress, echo, ck, params).go()


def _same_probe_columns(path: Path, scene) -> None:
    """A resumed run appends to probes.csv: its columns must be the ones this version
    writes (pressure points gained p_k_mean and p_k_max at 63bf8c1)."""
    if not path.is_file():
        return
    with open(path, newline="") as f:
        old = next(csv.reader(f), None) or []
    want = ["t", *probe_names(scene)]
    if old != want:
        missing = [c for c in want if c not in old]
        raise checkpoint.CheckpointError(
            f"{path}: its columns are not the ones this version writes"
            + (f" (it lacks {', '.join(missing)})" if missing else "")
            + ": continue the run with the version that started it, or start it again")


class _Run:
    def __init__(self, scene, out, video, end_time, progress, echo, ck, params):
        self.scene, self.out, self.video = scene, out, video
        self.end = float(end_time) if end_time is not None else scene.time.end
        self.ck, self.params = ck, params
        self.prog = Progress(self.end, progress)
        self.log = RunLog(out / "log.txt", echo, self.prog, append=ck is not None)
        self.record = metadata.base_record(scene)
        self.record.update(started=metadata.now(), end_time=self.end, resumed_from=None)
        self.sim = self.outputs = self.be = None
        self.status, self.message, self.rc = "finished", "", OK
        self.output_s, self.last_ck = 0.0, None
        self.wall_before = 0.0          # wall time of the run's earlier parts (resume)

    # -- setup --------------------------------------------------------------------------------
    def _start(self):
        from ..solver import Simulation
        scene, log = self.scene, self.log
        self.be = backend.current()        # run() started it
        # the device first: a software Vulkan device must not be read as a GPU (benchmarks)
        log(self.be.describe())
        log(f"scene {scene.name} ({scene.source}), {scene.dimension}D")
        self.sim = sim = Simulation(scene, log=lambda m: log(str(m)))
        c = sim.counts()
        log(f"particles: {c['fluid']} fluid, {c['wall']} wall, {c['dummy']} dummy "
            f"({sim.particles.n} in all)")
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
                sim.stepper.find_neighbours()
                sim.stepper.detect_surface()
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
        from ..solver import SimulationError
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
            rec["arch"] = self.be.record()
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
