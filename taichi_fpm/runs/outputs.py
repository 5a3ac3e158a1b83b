"""Everything a run writes while it runs, and when: probes, frames (video, stills), per-frame
particle data, with their schedule (outputs fall on the first step at or past each time)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..constants import FLUID
from ..render.scene_view import make_frame, make_frame3d, solid_polygons
from ..scene import Scene
from .folder import FIELDS_DIR, FIELDS_INDEX, still_name
from .probe_log import ProbeWriter
from .probes import IntervalPressures, pressures, probe_names, probe_values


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
        n = len(o.pressure_points)     # read after every step: a probe row samples an instant
        self.intervals = IntervalPressures(n, pos.get("pressure_interval")) if n else None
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
        from ..render.video import VideoWriter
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
                "stills": self.stills,        # read by older versions of the resume
                "pvd": self.pvd.entries if self.pvd else None,
                "pressure_interval": self.intervals.state() if self.intervals else None,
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
        due = due_frame or due_probe or bool(due_stills)
        if not due and self.intervals is None:
            return
        st = sim.state() if due else None
        frame = sim.bodies.frame(0, t)
        now = None          # the pressure points now: read once, for the interval and the row
        if self.intervals is not None and info is not None:
            now = pressures(self.scene, st if due else sim.pressure_state(), frame)
            self.intervals.add(now, info.dt)
        if not due:
            return
        fluid = st["kind"] == FLUID
        pv = None
        if due_probe:
            pv = probe_values(self.scene, st, frame, now)
            if self.intervals is not None:
                pv.update(self.intervals.take([pv[f"p_{k}"] for k in range(self.intervals.n)]))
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
            pv = pv or probe_values(self.scene, st, frame, now)
            step_txt = (f"step {info.step:6d}  dt {info.dt:.2e}  umax {info.umax:.3g}  "
                        f"ppe {info.ppe.iterations} it  surface {info.surface}"
                        if info is not None else "initial state")
            self.log(f"t = {t:.4f} s  {step_txt}  front {pv['front']:.4f}  "
                     f"level {pv['surface_level']:.4f}", echo=False)
            self.next_k = max(self.next_k + 1, int(math.floor((t + eps) / self.period)) + 1)
        for s in due_stills:
            self.stills.remove(s)
            if img is not None:
                from ..render.video import save_png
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
