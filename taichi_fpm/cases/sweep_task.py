"""One run of a sweep as a process of its own: what the local pool and the Dask workers run.

Taichi allows one runtime per process and is not thread-safe (docs/method.md §8.5), so a run is
never a thread of the sweep or of a Dask worker.  :func:`execute` starts
``python -m taichi_fpm.cli run ...`` as a child process with an explicit kernel thread count,
waits for it, passes on a stop request as one SIGINT (the run then writes its checkpoint), and
says how it ended.  The child dies with the thread that started it (Linux), so a worker that
is killed leaves no orphaned run writing into the folder that its retry resumes.

This module imports nothing of the solver or of the scene, so a worker that calls it never
starts Taichi itself; dask is imported only inside :func:`dask_task`.
"""
from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

#: the Dask event topic on which tasks announce that a run starts
TOPIC = "taichi-fpm-sweep"
CHECKPOINT = "checkpoint.npz"     # solver.checkpoint.NAME, not imported: that module needs numpy
MAX_ATTEMPTS = 2                  # a run is retried once after its process or worker died


class RunDied(RuntimeError):
    """The run's process was killed (a signal, not a stop request): worth one retry."""


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to run one value of a sweep (pickled to Dask workers)."""
    index: int
    key: str
    value: float
    scene: str                    # absolute path
    fixed: tuple = ()
    folder: str = ""              # absolute path of the run folder (on the client)
    end_time: float | None = None
    video: bool = False
    arch: str = "cpu"             # cpu | gpu | cuda | vulkan, or auto: gpu where the worker has one
    threads: int | None = None    # kernel threads; None: this node's cores over its run slots
    gather: bool = False          # the worker does not see ``folder``: run in a temporary one
    scene_text: str | None = field(default=None, repr=False)   # gather: the scene file
    files: bytes | None = field(default=None, repr=False)      # gather: the folder to resume

    def label(self) -> str:
        return f"run {self.index} ({self.key} = {self.value:g})"


def command(spec: RunSpec, folder: Path, scene: str, resume: bool, arch: str) -> list[str]:
    """The ``taichi-fpm run`` command line of one run, the same for every pool.  A run folder
    without a checkpoint holds at most what a dead attempt left, so ``--overwrite`` is safe:
    the sweep refused, or cleared, earlier runs before it started."""
    cmd = [sys.executable, "-m", "taichi_fpm.cli", "run", scene,
           *[a for s in spec.fixed for a in ("--set", s)], "--set", f"{spec.key}={spec.value!r}",
           "--quiet", "--arch", arch]
    cmd += ["--resume", str(folder)] if resume else ["--out", str(folder), "--overwrite"]
    cmd += [] if spec.video else ["--no-video"]
    cmd += ["--end-time", repr(spec.end_time)] if spec.end_time else []
    return cmd


def usable_cores() -> int:
    """Cores this process may use (a SLURM or cgroup allocation, not the whole node)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:        # not Linux
        return os.cpu_count() or 1


def has_gpu(resources: dict | None = None) -> bool:
    """A worker has a GPU if it declares one (``dask worker --resources GPU=1``) or sees an
    NVIDIA device; ``--arch auto`` then runs ``--arch gpu`` there."""
    if resources and resources.get("GPU", 0) > 0:
        return True
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    return visible not in ("", "-1") and os.path.exists("/dev/nvidiactl")


def _child_setup():
    """preexec_fn of a run: SIGINT back to its default, so that Python turns it into the run's
    Ctrl-C even where the worker ignores it (``--scheduler local`` does, so that a Ctrl-C in the
    terminal reaches the runs through the client only); and, on Linux, SIGKILL when the thread
    that started the run dies (PR_SET_PDEATHSIG), so a killed worker takes its run with it."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)     # looked up before the fork
        prctl = libc.prctl if sys.platform.startswith("linux") else None
        sigdfl = libc.signal
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def setup():
        sigdfl(int(signal.SIGINT), 0)     # SIG_DFL
        if prctl is not None:
            prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
            if os.getppid() != parent:     # the parent died before the prctl
                os._exit(1)
    return setup


def pack(folder: Path) -> bytes:
    """A run folder as zip bytes (gathering, and shipping a checkpoint to resume)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(folder).as_posix())
    return buf.getvalue()


def unpack(data: bytes, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        z.extractall(folder)


def execute(spec: RunSpec, *, attempt: int = 1, slots: int = 1, worker: str = "local",
            resources: dict | None = None, stop=lambda: False, notify=lambda event: None) -> dict:
    """Run ``spec`` in a child process and wait for it.  ``slots``: runs this node holds at a
    time (the kernel threads default to its cores over them).  ``stop()`` is polled: when it
    turns true the run gets one SIGINT and ends with a checkpoint (exit 130).  ``notify`` gets
    the start event.  Returns {index, exit_code, worker, wall_s, attempt, resumed, threads,
    arch, log, files}; raises :class:`RunDied` when the child was killed by a signal."""
    base = {"index": spec.index, "worker": worker, "attempt": attempt}
    if stop():                    # asked to stop while queued: never start
        return dict(base, exit_code=None, not_started=True)
    tmp = Path(tempfile.mkdtemp(prefix="taichi-fpm-run-")) if spec.gather else None
    try:
        folder, scene = Path(spec.folder), spec.scene
        if tmp is not None:
            folder = tmp / Path(spec.folder).name
            if spec.files:
                unpack(spec.files, folder)
            if spec.scene_text is not None:
                scene = str(tmp / Path(spec.scene).name)
                Path(scene).write_text(spec.scene_text, encoding="utf-8")
        resume = (folder / CHECKPOINT).is_file()
        threads = spec.threads or max(1, usable_cores() // max(1, slots))
        arch = spec.arch if spec.arch != "auto" else ("gpu" if has_gpu(resources) else "cpu")
        cmd = command(spec, folder, scene, resume, arch)
        env = dict(os.environ, TAICHI_FPM_THREADS=str(threads))
        notify(dict(base, event="start", resumed=resume, threads=threads, arch=arch))
        log_path = folder.parent / f"{folder.name}.out"
        folder.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        with open(log_path, "a", encoding="utf-8") as log:
            log.write(f"# attempt {attempt} on {worker}: {' '.join(cmd)}\n")
            log.flush()
            # its own session: a Ctrl-C in the client's terminal reaches the run once, through
            # stop(), not twice (the second would abandon the step in progress)
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True, preexec_fn=_child_setup())
            asked = False
            while True:
                try:
                    rc = proc.wait(timeout=0.5)
                    break
                except subprocess.TimeoutExpired:
                    pass
                if not asked and _safe(stop):
                    proc.send_signal(signal.SIGINT)
                    asked = True
        wall = time.perf_counter() - t0
        if rc < 0 and not asked:
            raise RunDied(f"{spec.label()}: its process died of {signal.Signals(-rc).name} on "
                          f"{worker} after {wall:.0f} s")
        out = dict(base, exit_code=rc, wall_s=wall, resumed=resume, threads=threads, arch=arch,
                   log=None, files=None)
        if tmp is not None:       # results come home with the result
            out.update(files=pack(folder), log=log_path.read_text(encoding="utf-8"))
        return out
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _safe(stop) -> bool:
    """A stop flag that cannot be read (the scheduler went away) does not stop the run."""
    try:
        return bool(stop())
    except Exception:  # noqa: BLE001 - any failure to ask means: no request
        return False


# -- on a Dask worker ---------------------------------------------------------------------------
def sees(path: str, text: str) -> bool:
    """Whether this worker sees the client's ``sweep.json`` (a shared file system)."""
    try:
        return Path(path).read_text(encoding="utf-8") == text
    except OSError:
        return False


def workers_of(client) -> dict:
    """{address: info} of every worker (recent clients list only five unless asked)."""
    try:
        return client.scheduler_info(n_workers=-1)["workers"]
    except TypeError:             # distributed before n_workers: lists them all
        return client.scheduler_info()["workers"]


def dask_task(spec: RunSpec, sweep_id: str) -> dict:
    """The Dask task of one run: its attempt number (kept on the scheduler, so that a run is
    tried at most twice whatever the scheduler's ``allowed-failures``), the run slots of this
    node (every worker on the same host), the sweep's stop event, and the start event."""
    from distributed import Event, Variable, get_client, get_worker
    w, c = get_worker(), get_client()
    counter = Variable(f"{sweep_id}-attempts-{spec.index}", client=c)
    attempt = int(counter.get()) + 1
    counter.set(attempt)
    name = str(w.address) if w.name in (None, w.address) else f"{w.name} ({w.address})"
    if attempt > MAX_ATTEMPTS:
        return {"index": spec.index, "worker": name, "attempt": attempt, "exit_code": None,
                "lost": f"lost its worker or process {attempt - 1} times: not tried again"}
    slots = sum(i.get("nthreads", 1) for i in workers_of(c).values()
                if i.get("host") == w.ip) or 1
    stop_event = Event(f"{sweep_id}-stop", client=c)
    return execute(spec, attempt=attempt, slots=slots, worker=name,
                   resources=dict(w.state.total_resources), stop=stop_event.is_set,
                   notify=lambda ev: w.log_event(TOPIC, {"sweep": sweep_id, "run": ev}))


def with_files(spec: RunSpec, folder: Path) -> RunSpec:
    """Gathering: the spec carries the run folder when it holds a checkpoint to resume."""
    return replace(spec, files=pack(folder) if (folder / CHECKPOINT).is_file() else None)
