"""The client side of a sweep, for either pool: submit the runs, print one line as each starts
and ends (value, worker, wall time, status, and the count of done/running/queued), bring
gathered folders home, and turn Ctrl-C into a stop that leaves a sweep to resume."""
from __future__ import annotations

import queue
import time
from pathlib import Path

from .sweep_task import unpack

SWEEP_LOG = "sweep.log"          # the progress lines, kept beside sweep.csv
STOP_WAIT_S = 120                # after Ctrl-C: how long the running runs may take to stop


def drive(specs, pool, sw, say) -> tuple[dict, bool]:
    """Run ``specs`` on ``pool``; returns ({index: result}, interrupted).  A result is
    ``sweep_task.execute``'s dict, or {exit_code: None, error: why} for a run that failed
    twice or lost its worker twice.  The first Ctrl-C stops the sweep (queued runs do not
    start, running ones write their checkpoints); a second one stops waiting for them."""
    events = pool.events
    labels = {s.index: s.label() for s in specs}
    for s in specs:
        pool.submit(s).add_done_callback(lambda f, i=s.index: events.put(("done", i, f)))
    queued, running, results = set(labels), {}, {}
    interrupted, waited, t0 = False, 0.0, time.perf_counter()

    def counts() -> str:          # with the time into the sweep: the pool's overhead shows
        return (f"at {time.perf_counter() - t0:.0f} s [{len(results)} done, {len(running)} "
                f"running, {len(queued)} queued]")

    def started(ev) -> None:
        i = ev["index"]
        if i in results:          # the event came after the result
            return
        queued.discard(i)
        running[i] = ev
        again = (f" again (attempt {ev['attempt']}, "
                 f"{'from its checkpoint' if ev.get('resumed') else 'from the start'})"
                 if ev["attempt"] > 1 else (" from its checkpoint" if ev.get("resumed") else ""))
        say(f"{labels[i]} started{again} on {ev['worker']}, {ev['threads']} thread"
            f"{'s' if ev['threads'] != 1 else ''}, --arch {ev['arch']} {counts()}")

    def ended(i, fut) -> None:
        ev = running.pop(i, {})
        queued.discard(i)
        try:
            res = fut.result()
        except BaseException as e:  # noqa: BLE001 - a run that died twice, a cancelled one
            res = ({"exit_code": None, "not_started": True} if _cancelled(fut, e)
                   else {"exit_code": None, "error": f"{type(e).__name__}: {e}"})
        if res.get("lost"):
            res = dict(res, error=res["lost"])
        results[i] = res
        if res.get("files") is not None:          # gathered: the run folder comes home
            unpack(res["files"], sw.folder(i))
        if res.get("log"):
            with open(Path(sw.folder(i)).with_suffix(".out"), "a", encoding="utf-8") as f:
                f.write(res["log"])
        worker = res.get("worker") or ev.get("worker", "?")
        if res.get("not_started"):
            say(f"{labels[i]} not started (the sweep was interrupted) {counts()}")
        elif res.get("error"):
            say(f"{labels[i]} FAILED on {worker}: {res['error']} {counts()}")
        else:
            say(f"{labels[i]} {sw.status(i) or 'ended without a summary'} on {worker} in "
                f"{res['wall_s']:.1f} s (exit {res['exit_code']}) {counts()}")

    while len(results) < len(specs):
        try:
            try:
                ev = events.get(timeout=0.5)
            except queue.Empty:
                if interrupted:
                    waited += 0.5
                    if waited > STOP_WAIT_S:
                        say(f"runs still running {STOP_WAIT_S} s after the interrupt: not "
                            f"waiting for them")
                        break
                continue
            if isinstance(ev, dict):
                started(ev)
            else:
                ended(ev[1], ev[2])
        except KeyboardInterrupt:
            if interrupted:
                say("second Ctrl-C: not waiting for the running runs (each still stops after "
                    "its step and writes its checkpoint)")
                break
            interrupted = True
            say(f"interrupted: {len(queued)} queued runs will not start; waiting for the "
                f"{len(running)} running ones to write their checkpoints (Ctrl-C again not to "
                f"wait)")
            pool.interrupt()
    return results, interrupted


def _cancelled(fut, exc) -> bool:
    from concurrent.futures import CancelledError
    return isinstance(exc, CancelledError) or getattr(fut, "status", None) == "cancelled"
