"""Progress of a long run: one status line rewritten in place, and the run's log file."""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path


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


class RunLog:
    """log.txt, written line by line; the main lines are echoed (the progress line cleared)."""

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
