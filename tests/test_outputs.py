"""What a run folder holds: per-frame particle data (VTK, npz), checkpoints and --resume, run
metadata, refusal to overwrite, and a disk that fills up.

Three short runs of the coarse dam break (dx = 14.6 mm, 200 fluid particles, 40 steps, stills
at 0.01 and 0.03 s, a pressure point): A to t = 0.04 s; B to 0.02 s and then resumed to 0.04 s; C to 0.04 s
again.  A and B must agree bit
for bit (resume), and so must A and C (determinism).
"""
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from taichi_fpm import cli
from taichi_fpm.solver import checkpoint
from taichi_fpm.runs.probe_log import read_probes



@pytest.fixture
def meshio():
    """Only the tests that read VTK files back need meshio (the test extra installs it)."""
    return pytest.importorskip("meshio")

ROOT = Path(__file__).resolve().parents[1]
DAM = str(ROOT / "scenes" / "dam_break_2d.yaml")
OPTS = ["--set", "discretisation.dx=0.0146", "--set", "output.resolution=[320,240]",
        "--set", "output.checkpoint_interval=0.01", "--set", "output.fields=[vtk,npz]",
        "--set", "output.fps=60", "--set", "output.stills=[0.01,0.03]",
        "--set", "output.pressure_points=[[0.0, 0.02]]", "--set", "output.probe_fps=140",
        "--quiet"]


def run(*args):
    return cli.main(["run", DAM, *OPTS, *map(str, args)])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    a, b, c = (tmp_path_factory.mktemp(n) for n in "abc")
    assert run("--end-time", 0.04, "--out", a) == 0
    assert run("--end-time", 0.02, "--out", b) == 0
    assert checkpoint.load(b)["meta"]["step"] == 20
    assert run("--end-time", 0.04, "--resume", b) == 0
    assert run("--end-time", 0.04, "--out", c, "--no-video") == 0
    return a, b, c


def steps(folder):
    recs = [json.loads(s) for s in (folder / "steps.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("wall_s")
    return recs


def same_outputs(x, y):
    """Every output of two run folders, bit for bit (wall times aside)."""
    assert steps(x) == steps(y)
    assert (x / "probes.csv").read_bytes() == (y / "probes.csv").read_bytes()
    assert (x / "fields.pvd").read_text() == (y / "fields.pvd").read_text()
    fx = sorted(p.name for p in (x / "fields").iterdir())
    assert fx == sorted(p.name for p in (y / "fields").iterdir()) and len(fx) == 6
    for name in fx:
        if name.endswith(".vtu"):
            assert (x / "fields" / name).read_bytes() == (y / "fields" / name).read_bytes()
        else:
            with np.load(x / "fields" / name) as p, np.load(y / "fields" / name) as q:
                assert all(np.array_equal(p[k], q[k]) for k in p.files)
    with np.load(x / "final_state.npz") as p, np.load(y / "final_state.npz") as q:
        assert all(np.array_equal(p[k], q[k]) for k in p.files)


def test_resumed_run_matches_the_uninterrupted_one_bitwise(runs):
    a, b, _ = runs
    same_outputs(a, b)
    import imageio.v2 as iio
    counts = [iio.get_reader(str(f / "animation.mp4"), format="FFMPEG").count_frames()
              for f in (a, b)]
    assert counts == [3, 3]          # the video was continued, not restarted
    # the still after B's first end time (0.02 s) is drawn by the resumed run, as in A
    for name in ("still_t0.010.png", "still_t0.030.png"):
        assert (b / name).read_bytes() == (a / name).read_bytes(), name
    log = (b / "log.txt").read_text()
    assert "resumed from" in log and "t = 0.02000 s, step 20" in log
    sb = json.loads((b / "summary.json").read_text())
    assert sb["resumed_from"] == {"t": pytest.approx(0.02), "step": 20} and sb["steps"] == 40
    # the summary counts the whole run, both parts: steps, their rate and every phase time
    # (the output time used to restart at 0 on resume, the rate to divide 40 steps by one part)
    assert sb["wall_s_total"] > sb["wall_s"]
    assert sb["steps_per_s"] == pytest.approx(40 / sb["wall_s_total"])
    first = re.search(r"finished: .*output ([\d.]+) s\)", log)
    assert sb["timings_s"]["output"] > float(first.group(1)) > 0


def test_two_runs_write_identical_outputs(runs):
    a, _, c = runs
    same_outputs(a, c)


def test_a_pressure_point_is_read_after_every_step(runs):
    """p_0 is the row's instant, which is also the last step of the row's interval: so the
    interval's largest value is at least p_0, and its mean is at most that.  The point sits
    under the column at the left wall, wet throughout.  (The resumed run B, whose checkpoint
    fell inside an interval (rows every 1/140 s, steps of 1 ms), agrees bit for bit: the test
    above.)"""
    a, _, _ = runs
    pr = read_probes(a / "probes.csv")
    p, mean, peak = (np.asarray(pr[k]) for k in ("p_0", "p_0_mean", "p_0_max"))
    assert len(p) == 6 and np.isfinite(p).all()
    assert mean[0] == p[0] and peak[0] == p[0]        # the initial row: no steps yet
    assert (peak >= p).all() and (mean <= peak).all()
    assert (peak[1:] > mean[1:]).any()            # intervals of several steps, not one


def test_vtk_frames_open_and_match_the_npz_frames(runs, meshio):
    a = runs[0]
    pvd = (a / "fields.pvd").read_text()
    names = [ln.split('file="')[1].split('"')[0] for ln in pvd.splitlines() if "DataSet" in ln]
    times = [float(ln.split('timestep="')[1].split('"')[0]) for ln in pvd.splitlines()
             if "DataSet" in ln]
    assert len(names) == 3 and np.all(np.diff(times) > 0) and times[0] == 0.0
    for name in names:
        m = meshio.read(a / name)
        with np.load(a / name.replace(".vtu", ".npz")) as z:
            assert np.array_equal(m.points[:, :2], z["x"]) and not m.points[:, 2].any()
            assert np.array_equal(m.point_data["pressure"], z["p"])
            assert np.array_equal(m.point_data["velocity"][:, :2], z["v"])
            assert np.array_equal(m.point_data["kind"], z["kind"])
            assert np.array_equal(m.point_data["free_surface"], z["surface"])
            assert np.array_equal(m.point_data["id"], z["id"])


def test_a_written_frame_is_the_solver_state(tmp_path, meshio):
    from taichi_fpm.runs.outputs import field_arrays, vtk_point_data
    from taichi_fpm.scene import load_scene
    from taichi_fpm.solver.simulation import Simulation
    from taichi_fpm.runs.vtk import write_vtu
    sim = Simulation(load_scene(DAM, ["discretisation.dx=0.0146"]), log=lambda m: None)
    for _ in range(5):
        sim.step()
    st = sim.state()
    d = field_arrays(st)
    write_vtu(tmp_path / "f.vtu", d["x"], vtk_point_data(d))
    m = meshio.read(tmp_path / "f.vtu")
    assert np.array_equal(m.points[:, :2], st["x"])
    assert np.array_equal(m.point_data["velocity"][:, :2], st["v"])
    assert np.array_equal(m.point_data["pressure"], st["p"])
    assert np.allclose(m.point_data["speed"], np.linalg.norm(st["v"], axis=1), rtol=0, atol=0)
    assert np.array_equal(m.point_data["free_surface"], st["surface"])
    assert np.abs(st["p"]).max() > 0 and len(m.points) == len(st["x"])


def test_metadata(runs):
    a = runs[0]
    s = json.loads((a / "summary.json").read_text())
    assert s["status"] == "finished" and s["exit_code"] == 0
    assert s["taichi_fpm_version"] and s["scene_file"].endswith("dam_break_2d.yaml")
    assert s["scene_sha256"] == hashlib.sha256(Path(DAM).read_bytes()).hexdigest()
    assert s["git"] is None or len(s["git"]["revision"]) == 40
    p = s["parameters"]
    assert p["discretisation"]["dx"] == 0.0146 and p["output"]["fields"] == ["vtk", "npz"]
    assert p["time"]["cfl"] == 0.2                           # the scene's value
    assert p["time"]["force_factor"] == 0.24                 # a default, resolved
    assert s["arch"]["precision"] == "f64" and s["counts"]["fluid"] == 200
    assert {"advect", "neighbours", "stencils", "ppe", "project", "output"} == set(s["timings_s"])
    assert s["started"] <= s["ended"] and s["checkpoint"]["step"] == 40
    # the device is on record, and first in the log: the CPU's model here
    from taichi_fpm.solver import backend, device
    assert s["arch"] == backend.current().record()
    assert s["arch"]["device"] == device.cpu_model() and s["arch"]["device_kind"] == "cpu"
    first = (a / "log.txt").read_text().splitlines()[0]
    assert first == backend.current().describe() and device.cpu_model() in first


def test_existing_run_is_not_overwritten(runs, tmp_path, capsys):
    a = runs[0]
    before = (a / "probes.csv").read_bytes()
    assert run("--end-time", 0.01, "--out", a) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--overwrite" in err and "--resume" in err
    assert (a / "probes.csv").read_bytes() == before
    (tmp_path / "notes.txt").write_text("mine")
    assert run("--end-time", 0.002, "--out", tmp_path, "--no-video") == 0
    assert run("--end-time", 0.002, "--out", tmp_path, "--no-video", "--overwrite") == 0
    assert (tmp_path / "notes.txt").read_text() == "mine"     # only the run's files go


def test_resume_refuses_another_scene_or_no_checkpoint(runs, tmp_path, capsys):
    b = runs[1]
    rc = cli.main(["run", DAM, *OPTS, "--set", "discretisation.dx=0.02", "--resume", str(b)])
    assert rc == 2 and "discretisation.dx: 0.0146 -> 0.02" in capsys.readouterr().err
    assert run("--resume", tmp_path) == 2
    assert "no checkpoint there" in capsys.readouterr().err


def test_resume_refuses_probes_written_with_other_columns(runs, tmp_path, capsys):
    """A run of a version without p_0_mean and p_0_max cannot be continued into its file."""
    import shutil
    old = tmp_path / "old"
    shutil.copytree(runs[0], old)
    lines = (old / "probes.csv").read_text().splitlines()
    head = lines[0].split(",")
    keep = [i for i, h in enumerate(head) if not h.endswith(("_mean", "_max"))]
    (old / "probes.csv").write_text("\n".join(",".join(ln.split(",")[i] for i in keep)
                                               for ln in lines) + "\n")
    before = (old / "probes.csv").read_bytes()
    assert run("--end-time", 0.05, "--resume", old) == 2
    err = capsys.readouterr().err
    assert "probes.csv: its columns are not the ones this version writes" in err
    assert "p_0_mean, p_0_max" in err and (old / "probes.csv").read_bytes() == before


def folder_digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("where", ["middle", "end"])
def test_a_damaged_checkpoint_is_refused_in_one_line_and_nothing_changes(runs, tmp_path, capsys,
                                                                          where):
    """100 bytes flipped in the middle of checkpoint.npz (a member's data: its CRC fails) or
    at its end (the zip directory): --resume exits 2 with one line naming the file, and every
    file of the run folder stays as it was."""
    import shutil
    b = tmp_path / "run"
    shutil.copytree(runs[1], b)
    ck = b / "checkpoint.npz"
    data = bytearray(ck.read_bytes())
    at = len(data) // 2 if where == "middle" else len(data) - 100
    data[at:at + 100] = bytes(v ^ 0xFF for v in data[at:at + 100])
    ck.write_bytes(bytes(data))
    before = folder_digest(b)
    capsys.readouterr()
    assert run("--end-time", 0.05, "--resume", b) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(ck) in err[0] and ("damaged" in err[0] or
                                                  "not a readable" in err[0]), err
    assert folder_digest(b) == before


def test_a_checkpoint_older_than_a_key_reads_it_as_its_default():
    """A checkpoint written before a key existed lacks it: resuming with the key at its
    default (the old behaviour) is the same scene; with another value it is not."""
    from taichi_fpm.runs import metadata
    from taichi_fpm.scene import load_scene
    now = metadata.scene_parameters(load_scene(DAM))
    old = json.loads(json.dumps(now))
    del old["discretisation"]["merge"]
    assert metadata.incompatible(old, now) == []
    other = metadata.scene_parameters(load_scene(DAM, ["discretisation.merge=0.3"]))
    assert metadata.incompatible(old, other) == ["discretisation.merge: 0.5 -> 0.3"]
    del old["discretisation"]["dx"]                      # a required key has no default
    assert metadata.incompatible(old, now) == ["discretisation.dx: None -> 0.0027"]


def test_unwritable_run_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert run("--end-time", 0.002, "--out", blocker / "run") == 2
    assert "cannot write the run folder" in capsys.readouterr().err


def test_full_disk_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    import errno
    real, calls = np.savez, []

    def savez(f, *a, **k):       # the second checkpoint finds the disk full, half-way through
        calls.append(1)
        if len(calls) == 2:
            f.write(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(f, *a, **k)

    monkeypatch.setattr(checkpoint.np, "savez", savez)
    rc = run("--end-time", 0.05, "--out", tmp_path, "--no-video")
    assert rc == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and "No space left on device" in s["message"]
    assert "last checkpoint (t = 0.01000 s, step 10) is intact" in s["message"]
    ck = checkpoint.load(tmp_path)
    assert ck["meta"]["step"] == 10 and not (tmp_path / "checkpoint.npz.part").exists()
    assert len(read_probes(tmp_path / "probes.csv")["t"]) > 0


def test_progress_line_never_counts_below_zero(monkeypatch):
    """The last step overshoots the end time by up to a dt; the line then says 0 s left (the
    3D run's last line read "~-2s left")."""
    import io
    import itertools
    from taichi_fpm.runs import runner
    clock = itertools.chain([0.0, 10.0, 20.0], itertools.repeat(20.0))
    monkeypatch.setattr(runner.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    p = runner.Progress(end=1.0, stream=out)
    p.update(0.0, 0)                       # reference point: compilation excluded
    p.update(0.5, 5, force=True)
    p.update(1.05, 10, force=True)         # old formula: -0.95 s, printed "-1s"
    lines = out.getvalue().splitlines()
    assert lines[0].endswith("~10s left"), lines
    assert lines[1].endswith("~0s left"), lines
