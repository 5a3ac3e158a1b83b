"""Where a sweep's runs go: the local pool (the default) or a Dask cluster (``--scheduler``).

Both pools take :class:`~.sweep_task.RunSpec` s and give futures whose result is
:func:`~.sweep_task.execute`'s dict; both put each run's start event on ``events`` (a queue the
sweep reads) and stop on :meth:`interrupt`: queued runs are cancelled, running ones get one
SIGINT through their stop flag and end with a checkpoint.  A run whose process dies is retried
once (the local pool here, Dask through ``retries=1``); a run whose Dask worker dies is
rescheduled by the scheduler and its task refuses a third attempt (``sweep_task.dask_task``).
"""
from __future__ import annotations

import logging
import queue
import signal
import threading
import uuid
from concurrent.futures import ThreadPoolExecutor

from .sweep_task import (TOPIC, RunDied, RunSpec, dask_task, execute, sees, usable_cores,
                         workers_of)

CONNECT_TIMEOUT_S = 20


class PoolError(ValueError):
    """A pool that cannot start: dask missing, a scheduler that cannot be reached."""


class LocalPool:
    """``jobs`` runs at a time on this machine, each a child process started from a thread of
    this one (the threads only wait: Taichi runs in the children)."""

    def __init__(self, jobs: int):
        self.jobs = max(1, int(jobs))
        self.events: queue.Queue = queue.Queue()
        self.gather = False
        self._stop = threading.Event()
        self._ex = ThreadPoolExecutor(self.jobs, thread_name_prefix="taichi-fpm-run")
        self._futures = []

    def describe(self) -> str:
        return (f"{self.jobs} at a time on this machine, {usable_cores()} cores "
                f"(runs written in place)")

    def submit(self, spec: RunSpec):
        f = self._ex.submit(self._run, spec)
        self._futures.append(f)
        return f

    def _run(self, spec: RunSpec) -> dict:
        kw = dict(slots=self.jobs, worker="local", stop=self._stop.is_set, notify=self.events.put)
        try:
            return execute(spec, attempt=1, **kw)
        except RunDied:
            return execute(spec, attempt=2, **kw)       # a second death propagates

    def interrupt(self) -> None:
        self._stop.set()
        for f in self._futures:
            f.cancel()            # only those not yet started

    def close(self) -> None:
        self._ex.shutdown(wait=False, cancel_futures=True)


class DaskPool:
    """Runs as tasks on a Dask cluster: ``address`` of a running scheduler, or ``local`` for a
    :class:`LocalCluster` of ``jobs`` single-thread process workers on this machine."""

    def __init__(self, address: str, jobs: int = 2, gather: bool | None = None):
        try:
            import dask
            from distributed import Client, Event, LocalCluster
        except ImportError as e:
            raise PoolError(f"--scheduler needs dask.distributed, which is not installed "
                            f"({e.name or e}): pip install 'dask[distributed]' (or pip "
                            f"install -e '.[cluster]')") from None
        self.cluster = None
        self.events: queue.Queue = queue.Queue()
        if address == "local":
            # retried once elsewhere, then failed: the scheduler's allowed-failures (the tasks
            # also count their attempts, for schedulers configured otherwise)
            # Its workers ignore SIGINT (they inherit that): a Ctrl-C in the terminal reaches
            # every process of the group, and a worker that died of it would lose its run
            # without a checkpoint; the client stops the runs instead (sweep_task.execute).
            main = threading.current_thread() is threading.main_thread()
            old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
            try:
                with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
                    self.cluster = LocalCluster(n_workers=max(1, int(jobs)),
                                                threads_per_worker=1, processes=True,
                                                dashboard_address=":0",
                                                silence_logs=logging.ERROR)
            finally:
                if main:
                    signal.signal(signal.SIGINT, old)
            address = self.cluster.scheduler_address
        try:
            # checked first: a Client given a malformed address leaves the process's event
            # loop unusable for the next Client (distributed 2026.11)
            from distributed.comm import get_address_host_port
            get_address_host_port(address)
            self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            self._close_cluster()
            raise PoolError(f"--scheduler {address}: cannot reach a Dask scheduler there "
                            f"({type(e).__name__}: {e}); give the address its scheduler "
                            f"prints (tcp://host:8786) or 'local'") from None
        self.address, self.gather = address, gather
        self.sweep_id = f"taichi-fpm-{uuid.uuid4().hex[:12]}"
        self._stop = Event(f"{self.sweep_id}-stop", client=self.client)
        self._futures = []
        self.client.subscribe_topic(TOPIC, self._on_event)

    def _on_event(self, event) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        # the scheduler stamps the message with its own keys: the run's event is nested
        if isinstance(msg, dict) and msg.get("sweep") == self.sweep_id:
            self.events.put(msg["run"])

    def dashboard(self) -> str | None:
        """The dashboard's address when the scheduler serves one (it needs bokeh)."""
        try:
            if "dashboard" in self.client.scheduler_info().get("services", {}):
                return self.client.dashboard_link
        except Exception:  # noqa: BLE001 - a dashboard is optional
            pass
        return None

    def describe(self) -> str:
        info = workers_of(self.client)
        where = "a LocalCluster" if self.cluster else f"the Dask scheduler at {self.address}"
        slots = sum(w.get("nthreads", 1) for w in info.values())
        home = ("gathered back to this machine" if self.gather
                else "written in place, a shared file system")
        return f"on {where}, {len(info)} workers, {slots} run slots ({home})"

    def decide_gather(self, sweep_json, echo) -> None:
        """Shared file system or not: every worker is asked whether it sees the sweep's
        ``sweep.json`` at the client's path (``--gather`` skips the question)."""
        if self.gather:
            return
        if not workers_of(self.client):
            echo("waiting for a Dask worker to join ...")
            self.client.wait_for_workers(1)
        seen = self.client.run(sees, str(sweep_json), sweep_json.read_text(encoding="utf-8"))
        self.gather = not all(seen.values())
        if self.gather:
            blind = sorted(a for a, ok in seen.items() if not ok)
            echo(f"{len(blind)} of {len(seen)} workers do not see {sweep_json.parent} "
                 f"({', '.join(blind[:3])}): each run is written on its worker and its folder "
                 f"sent back here when it ends")

    def submit(self, spec: RunSpec):
        from distributed import Variable
        Variable(f"{self.sweep_id}-attempts-{spec.index}", client=self.client).set(0)
        f = self.client.submit(dask_task, spec, self.sweep_id, retries=1, pure=False,
                               key=f"{self.sweep_id}-run-{spec.index:03d}")
        self._futures.append(f)
        return f

    def interrupt(self) -> None:
        """Stop: running tasks see the event and SIGINT their run; a queued task sees it
        when it starts and returns at once without running (cancelling it instead would race
        with its start, and a cancelled running task's result, its exit code, would be lost)."""
        self._stop.set()

    def close(self) -> None:
        from distributed import Variable
        try:
            self.client.unsubscribe_topic(TOPIC)
            for f in self._futures:     # the attempt counters would outlive the sweep
                Variable(f"{self.sweep_id}-attempts-{int(f.key.rsplit('-', 1)[1])}",
                         client=self.client).delete()
            self._stop.clear()
            self.client.close()
        finally:
            self._close_cluster()

    def _close_cluster(self) -> None:
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None


def make_pool(scheduler: str | None, jobs: int, gather: bool = False):
    return LocalPool(jobs) if scheduler is None else DaskPool(scheduler, jobs, gather or None)
