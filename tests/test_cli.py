"""The command line and the run folder (taichi_fpm.cli, taichi_fpm.runs).

Taichi is started once by conftest.py (CPU, f64); the commands run in-process, except one
subprocess test of ``python -m taichi_fpm.cli check``.  Runs use the hydrostatic tank at a coarse
dx (428 particles) for a few dozen steps.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_fpm import cli
from taichi_fpm.runs.probe_log import read_probes

ROOT = Path(__file__).resolve().parents[1]
TANK = str(ROOT / "scenes" / "hydrostatic_tank.yaml")
DAM = str(ROOT / "scenes" / "dam_break_2d.yaml")
COARSE = ["--set", "discretisation.dx=0.02", "--set", "output.resolution=[320,240]"]


@pytest.fixture(scope="module")
def tank_run(tmp_path_factory):
    """One short run of the tank with video and a still, shared by the tests below."""
    out = tmp_path_factory.mktemp("tank")
    rc = cli.main(["run", TANK, *COARSE, "--set", "output.stills=[0.0,0.04]",
                   "--end-time", "0.05", "--out", str(out), "--quiet"])
    return rc, out


@pytest.mark.parametrize("scene, fluid", [(TANK, 800), (DAM, 5832)])
def test_check_prints_counts(scene, fluid, capsys):
    assert cli.main(["check", scene]) == 0
    out = capsys.readouterr().out
    assert f"{fluid} fluid" in out and " wall" in out and " dummy" in out
    for word in ("dx = ", "h0 = ", "n0 = ", "neighbours per particle", "capacity",
                 "expected first dt"):
        assert word in out
    assert out.strip().endswith("ok")


def test_check_bad_scene_exits_2_with_message(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(TANK).read_text().replace("dx: 0.01", "dx: -0.01"))
    assert cli.main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "discretisation.dx" in err and "must be positive" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    # a bad override and a missing file are scene errors too
    assert cli.main(["check", TANK, "--set", "time.cfll=0.1"]) == 2
    assert "did you mean 'cfl'" in capsys.readouterr().err
    assert cli.main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read scene file" in capsys.readouterr().err


def test_check_subprocess():
    env = dict(os.environ)  # conftest set this process's TAICHI_FPM_CACHE
    r = subprocess.run([sys.executable, "-m", "taichi_fpm.cli", "check", TANK,
                        "--set", "discretisation.dx=0.02"],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "200 fluid" in r.stdout and "neighbours per particle" in r.stdout
    r = subprocess.run([sys.executable, "-m", "taichi_fpm.cli", "check", TANK,
                        "--set", "dimension=4"], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2 and "dimension" in r.stderr and "Traceback" not in r.stderr


def test_an_unavailable_backend_is_an_error_and_leaves_no_folder(tmp_path):
    """`--arch cuda` where Taichi has no CUDA: exit 2 with a message naming the option and
    the fallbacks, no traceback, and no run folder (it used to leave a 'crashed' one that
    the retry then refused without --overwrite)."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "taichi_fpm.cli", "run", TANK, *COARSE,
                        "--arch", "cuda", "--end-time", "0.002", "--no-video", "--quiet",
                        "--out", str(out)], capture_output=True, text=True,
                       env=dict(os.environ), cwd=ROOT, timeout=300)
    if r.returncode == 0:
        pytest.skip("this machine has CUDA")
    assert r.returncode == 2, r.stderr
    assert "--arch cuda: Taichi cannot start" in r.stderr and "--arch gpu" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_a_second_backend_in_one_process_is_an_error_and_leaves_no_folder(tmp_path, capsys):
    """conftest started Taichi on the CPU; a run asking for another backend in the same
    process cannot have it: exit 2, and the folder is never made (before, a 'crashed' one
    was left behind, and with --overwrite the old outputs were already gone)."""
    out = tmp_path / "run"
    assert cli.main(["run", TANK, *COARSE, "--arch", "gpu", "--quiet", "--out", str(out)]) == 2
    assert "Taichi already started" in capsys.readouterr().err and not out.exists()


def test_scene_docs(capsys):
    assert cli.main(["scene-docs"]) == 0
    out = capsys.readouterr().out
    assert "`discretisation.dx`" in out and "`output.colour_by`" in out


def test_run_writes_the_run_folder(tank_run):
    rc, out = tank_run
    assert rc == 0
    for name in ("log.txt", "steps.jsonl", "probes.csv", "animation.mp4", "final_state.npz",
                 "summary.json", "still_t0.000.png", "still_t0.040.png"):
        assert (out / name).is_file(), name
    log = (out / "log.txt").read_text()
    assert "precision f64" in log and "200 fluid" in log and "first dt" in log

    steps = [json.loads(s) for s in (out / "steps.jsonl").read_text().splitlines()]
    assert len(steps) >= 40 and steps[-1]["t"] >= 0.05 - 1e-9
    assert [s["step"] for s in steps] == list(range(1, len(steps) + 1))
    assert {"dt", "ppe_iterations", "umax"} <= set(steps[0])

    pr = read_probes(out / "probes.csv")
    assert set(pr) == {"t", "front", "residual_height", "max_speed", "surface_level",
                       "centroid_x"}
    # probes every 1/300 s (output.probe_fps), at the first step past each (dt = 1 ms)
    k = np.arange(16) / 300.0
    assert len(pr["t"]) == 16
    assert np.all(pr["t"] >= k - 1e-9) and np.all(pr["t"] < k + 1e-3 + 1e-9)
    assert np.allclose(pr["front"], 0.39, atol=0.01)        # the last fluid column, x = 0.39
    assert np.allclose(pr["surface_level"][1:], 0.19, atol=0.015)

    import imageio.v2 as iio
    with iio.get_reader(str(out / "animation.mp4"), format="FFMPEG") as r:
        frames = np.stack([f for f in r.iter_data()])
    assert frames.shape[0] == 2 and frames.shape[-1] == 3

    st = np.load(out / "final_state.npz")
    assert {"x", "v", "p", "kind", "id"} <= set(st.files)
    assert st["x"].shape == (428, 2) and sorted(st["id"]) == list(range(428))
    assert float(st["t"]) >= 0.05 - 1e-9

    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "finished" and s["steps"] == len(steps)
    assert s["counts"] == {"fluid": 200, "escaped": 0, "too_fast": 0, "merged": 0, "filled": 0,
                           "wall": 51, "dummy": 177}
    assert s["arch"]["precision"] == "f64" and set(s["timings_s"]) >= {"ppe", "stencils"}


def test_stills_tiles_the_chosen_stills_in_their_order(tank_run, tmp_path, capsys):
    """`taichi-fpm stills`: each tile is its still shrunk by block means, in the order of
    --times; a time the run has no still for, or a shrink larger than a still, is refused
    with a message."""
    from taichi_fpm.render.montage import shrink
    from taichi_fpm.render import load_png
    _, out = tank_run
    sheet_path = tmp_path / "sheet.png"
    assert cli.main(["stills", str(out), "--out", str(sheet_path), "--times", "0.04", "0",
                     "--columns", "2", "--shrink", "2"]) == 0
    sheet = load_png(sheet_path)
    tiles = [shrink(load_png(out / n), 2) for n in ("still_t0.040.png", "still_t0.000.png")]
    h, w = tiles[0].shape[:2]
    assert sheet.shape == (8 + h + 8, 8 + 2 * (w + 8), 3)
    assert np.array_equal(sheet[8:8 + h, 8:8 + w], tiles[0])
    assert np.array_equal(sheet[8:8 + h, 16 + w:16 + 2 * w], tiles[1])
    assert np.all(sheet[:8] == 255)
    assert cli.main(["stills", str(out), "--times", "0.5"]) == 2
    assert "no still at t = 0.5 s (stills at 0, 0.04)" in capsys.readouterr().err
    assert cli.main(["stills", str(tmp_path)]) == 2
    assert "no still_t*.png" in capsys.readouterr().err
    assert cli.main(["stills", str(out), "--shrink", "1000"]) == 2
    assert "--shrink 1000 is larger than still_t0.000.png (320 x 240 px)" in capsys.readouterr().err


def test_shrink_is_a_block_mean():
    from taichi_fpm.render.montage import shrink
    a = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    b = shrink(a, 2)
    assert b.shape == (2, 3, 3)
    assert b[1, 2, 0] == round(a[2:4, 4:6, 0].mean())


def test_run_no_video(tmp_path):
    rc = cli.main(["run", TANK, *COARSE, "--end-time", "0.005", "--out", str(tmp_path),
                   "--no-video", "--quiet"])
    assert rc == 0
    assert not (tmp_path / "animation.mp4").exists()
    assert (tmp_path / "final_state.npz").is_file() and (tmp_path / "probes.csv").is_file()


def test_run_simulation_error_writes_state(tmp_path, monkeypatch, capsys):
    from taichi_fpm.solver.simulation import Simulation, SimulationError
    real = Simulation.step

    def step(self, dt=None):
        if self.step_count >= 3:
            raise SimulationError(f"step {self.step_count + 1}: test failure")
        return real(self, dt)

    monkeypatch.setattr(Simulation, "step", step)
    rc = cli.main(["run", TANK, *COARSE, "--end-time", "0.05", "--out", str(tmp_path),
                   "--quiet"])
    assert rc == 1
    st = np.load(tmp_path / "final_state.npz")
    assert st["x"].shape == (428, 2) and int(st["step"]) == 3
    assert "test failure" in (tmp_path / "log.txt").read_text()
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and "test failure" in s["message"] and s["steps"] == 3
    assert len((tmp_path / "steps.jsonl").read_text().splitlines()) == 3
    assert (tmp_path / "animation.mp4").is_file()          # closed and readable
    assert "FAILED" in capsys.readouterr().out


def test_run_interrupt_finishes_cleanly(tmp_path, monkeypatch):
    from taichi_fpm.solver.simulation import Simulation

    def step(self, dt=None):   # Ctrl-C during the first step (no step kernels to compile)
        raise KeyboardInterrupt

    monkeypatch.setattr(Simulation, "step", step)
    rc = cli.main(["run", TANK, *COARSE, "--end-time", "0.05", "--out", str(tmp_path),
                   "--quiet", "--no-video"])
    assert rc == 130
    assert int(np.load(tmp_path / "final_state.npz")["step"]) == 0
    assert "interrupted at t = 0.0000 s" in (tmp_path / "log.txt").read_text()
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "interrupted"


def test_validate_pipeline(tmp_path, capsys):
    rc = cli.main(["validate", "dam_break_2d", "--set", "discretisation.dx=0.0146",
                   "--set", "output.resolution=[320,240]", "--end-time", "0.04",
                   "--out", str(tmp_path), "--quiet", "--no-video"])
    out = capsys.readouterr().out
    assert rc in (0, 1), out       # the dam break itself may still fail
    assert "T_exp" in out and "H_exp" in out and "RMS" in out
    assert (tmp_path / "validation.png").is_file()
