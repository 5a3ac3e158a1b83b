"""The GPU code path in every CI run: Taichi's Vulkan backend in f32, each case against the CPU
in f64.

Vulkan runs in a child process (one Taichi runtime per process; this one is on the CPU in
f64, as conftest started it): ``tests/vulkan_cases.py`` runs every case there, while this
process computes the same cases with the same functions as the reference.  A machine with no
Vulkan device skips these tests and says why; ``.ci/run`` installs Mesa's software device
(lavapipe) where none is found, and hands on why its install failed (TAICHI_FPM_VULKAN_NOTE).
No test needs a GPU: on a software device the same SPIR-V kernels, f32 arithmetic and
Vulkan-only paths run (accumulators in f32: no f64 on Vulkan, ``Fields.acc``).

Tolerances, and why (measured on lavapipe, 2026-12-16, against the CPU in f64; CPU f32 gave
differences of the same size, the dam break's tables to the digit and the tanks' within 30 %,
so they are f32's, not Vulkan's):

- hydrostatic tanks (20 steps of 5 ms): pressure RMS difference 1e-5 rho g h, max speed
  1e-5 m/s, positions 1e-6 m.  f32 carries 6e-8 relative; the tanks' pressure solve stops at
  a relative residual of 1e-6 (their solver.tolerance; the default is 1e-5), which is the
  floor of either precision's pressure: 10x that.  Measured 9.6e-7 / 1.6e-6 m/s / 1.1e-7 m
  in 2D, 6.7e-7 / 1.2e-6 m/s / 5.9e-8 m in 3D; the CPU in f64 stays at 6e-8 m/s.
- coarse dam break (200 fluid, to 0.30 s, through the far-wall impact): the Martin & Moyce
  stations reached and covered are the same, each station's time within 0.025 (T units) and
  each residual height within 0.025 (H units).  0.025 is a tenth of the front's acceptance
  target (RMS dT 0.25) and half of one particle layer in H (dx / 2L = 0.05): the two runs
  take different dt sequences and their splash differs particle by particle (final positions
  RMS 2 mm), so the probes can differ by a sample or a layer.  Measured: 0.0027 and 0.0050;
  RMS 0.0894 vs 0.0889 (front), 0.0489 vs 0.0483 (height).
- rolled tank (a moving wall, 30 steps): walls within 1e-6 m of the CPU's (f32 rounding of
  ~0.3 m coordinates through 30 rotations: measured 1.8e-7 m); the flow as a whole within a
  percent (below).  Single particles differ more, by thresholds that f32 and f64 roundings
  put a particle on either side of: the initial lattice has its first row dx/2 from each
  wall, exactly the wall guard's distance (0.5 dx), so as the tank turns a corner particle is
  guarded in one precision and not the other (measured: 4-6 mm/s at steps 13, 17, 21 and
  25, gone with a guard of 0.4 dx), and at step 30 the top left corner particle is free
  surface in one and not the other (the kernel-sum test), which moves its neighbour's
  velocity by 0.07 m/s.  So the bounds are on the flow, not on single particles.
- run folder from Vulkan: frames, checkpoint and a run resumed from it bit for bit (Vulkan
  runs reproduce: the reductions sum in block order there too).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import vulkan_cases as vc
from taichi_fpm.cases.metrics import front_errors, height_errors
from taichi_fpm.constants import ESCAPED, FLUID, MERGED, WALL
from taichi_fpm.runs.probe_log import read_probes
from taichi_fpm.solver import device

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RHO, G, L = 1000.0, 9.81, 0.146
CHILD_TIMEOUT_S = 900


@pytest.fixture(scope="module")
def child(tmp_path_factory):
    """The Vulkan process, started first so that it runs while the references are computed."""
    out = tmp_path_factory.mktemp("vulkan")
    env = dict(os.environ)
    # its own cache folder: no two processes write one Taichi cache (conftest)
    env["TAICHI_FPM_CACHE"] = os.path.join(os.environ["TAICHI_FPM_CACHE"], "vulkan")
    log = open(out / "child.log", "w")
    proc = subprocess.Popen([sys.executable, str(HERE / "vulkan_cases.py"), str(out)], cwd=ROOT,
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    yield SimpleNamespace(proc=proc, out=out)
    if proc.poll() is None:
        proc.kill()
    log.close()


def _skip_if_unavailable(child):
    report = child.out / "report.json"
    why = json.loads(report.read_text()).get("unavailable") if report.is_file() else None
    if why:
        found = device.query("vulkan")
        note = os.environ.get("TAICHI_FPM_VULKAN_NOTE", "")
        pytest.skip(f"Taichi cannot start Vulkan ({why}); the Vulkan loader: "
                    f"{found.detail or found.describe()}" + (f"; .ci/run: {note}" if note else ""))


@pytest.fixture(scope="module")
def cpu(child, tmp_path_factory):
    """The same cases on the CPU in f64, in this process."""
    # the child writes its report once Vulkan has started or failed to (a second or two):
    # without a device, skip before computing references
    report = child.out / "report.json"
    for _ in range(600):
        if report.is_file() or child.proc.poll() is not None:
            break
        time.sleep(0.2)
    _skip_if_unavailable(child)
    out = tmp_path_factory.mktemp("cpu")
    res = {}
    for name, case in vc.CASES.items():
        (out / name).mkdir()
        res[name] = case(out / name, twin=False) if name == "roll" else case(out / name)
    return SimpleNamespace(out=out, res=res)


@pytest.fixture(scope="module")
def vk(child, cpu):
    try:
        rc = child.proc.wait(timeout=CHILD_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        child.proc.kill()
        pytest.fail(f"the Vulkan cases ran past {CHILD_TIMEOUT_S} s; log: {child.out}/child.log")
    _skip_if_unavailable(child)
    tail = "\n".join((child.out / "child.log").read_text().splitlines()[-30:])
    assert rc == 0, f"tests/vulkan_cases.py exited {rc}:\n{tail}"
    report = json.loads((child.out / "report.json").read_text())
    res = {name: dict(np.load(child.out / name / "result.npz")) for name in vc.CASES}
    return SimpleNamespace(out=child.out, res=res, report=report)


def _fluid_pair(vk, cpu, name):
    a, b = cpu.res[name], vk.res[name]
    assert np.array_equal(a["id"], b["id"]) and np.array_equal(a["kind"], b["kind"])
    return a, b, a["kind"] == FLUID


def test_the_vulkan_run_names_its_device(vk):
    be = vk.report["backend"]
    assert be["arch"] == "vulkan" and be["precision"] == "f32"
    found = device.query("vulkan")
    assert be["device"] == found.name and be["device_kind"] == found.kind != "unknown"
    if found.kind == "software":          # Mesa's lavapipe, as .ci/run installs it
        assert "llvmpipe" in be["device"] and "not a GPU" in be["device_detail"]
    s = json.loads((vk.out / "roll" / "A" / "summary.json").read_text())
    assert s["arch"] == be
    first = (vk.out / "roll" / "A" / "log.txt").read_text().splitlines()[0]
    assert first.startswith("taichi arch vulkan on ") and be["device"] in first


@pytest.mark.parametrize("name", ["tank2d", "tank3d"])
def test_hydrostatic_tank_in_f32_on_vulkan_is_the_cpus(vk, cpu, name):
    a, b, fl = _fluid_pair(vk, cpu, name)
    assert len(b["times"]) == vc.TANK_STEPS and b["converged"].all()
    rgh = RHO * G * a["level0"]
    assert np.sqrt(np.mean((b["p"][fl] - a["p"][fl]) ** 2)) < 1e-5 * rgh
    assert b["umax"].max() < 1e-5 and a["umax"].max() < 1e-6
    assert np.abs(b["x"] - a["x"]).max() < 1e-6
    assert np.array_equal(b["surface"], a["surface"])
    # and hydrostatic: rho g (level - height), to the same 1e-5
    exact = RHO * G * (a["level0"] - b["x"][fl, -1])
    assert np.sqrt(np.mean((b["p"][fl] - exact) ** 2)) < 1e-5 * rgh


def test_dam_break_front_and_height_on_vulkan_are_the_cpus(vk, cpu):
    a, b = cpu.res["dam2d"], vk.res["dam2d"]
    assert b["converged"].all() and b["t"] >= vc.DAM_END - 1e-9
    # none escaped; points merge where the cloud packs at the impact against the far wall:
    # on the CPU at most 2 % of the fluid (measured 4 of 200 at a09aa64, 2 before), and on
    # Vulkan as on the CPU within two points: a merge is a 0.5 dx threshold that f32 rounding
    # tips at the impact, and the CPU itself in f32 merges 6 where it merges 4 in f64 (22005ad
    # and 31e8f09; Vulkan in f32 5 and 6)
    for r in (a, b):
        assert not (r["kind"] == ESCAPED).any()
    merged = [int((r["kind"] == MERGED).sum()) for r in (a, b)]
    assert merged[0] <= 4 and abs(merged[1] - merged[0]) <= 2, merged
    fa, fb = (front_errors(r["times"], r["front"], L, G) for r in (a, b))
    ha, hb = (height_errors(r["times"], r["height"], L, G) for r in (a, b))
    # through the far-wall impact: every station up to the wall (Z = 4) is reached
    assert fb.reached[fb.used].all() and np.array_equal(fa.reached, fb.reached)
    assert np.abs(fb.T_sim - fa.T_sim)[fb.reached].max() < 0.025, (fa.format(), fb.format())
    assert np.array_equal(ha.covered, hb.covered) and hb.covered.sum() >= 10
    assert np.abs(hb.H_sim - ha.H_sim)[hb.covered].max() < 0.025, (ha.format(), hb.format())
    # within the validation targets (docs/validation.md), as the CPU is
    assert fb.rms_available <= 0.25 and hb.rms_available <= 0.05


def test_rolled_tank_on_vulkan_is_the_cpus(vk, cpu):
    a, b, fl = _fluid_pair(vk, cpu, "roll")
    assert list(b["exit_codes"]) == [0, 0, 0]
    wl = a["kind"] == WALL
    assert np.abs(b["x"][wl] - a["x"][wl]).max() < 1e-6       # the walls, rigidly turned
    assert np.abs(b["x"][fl] - a["x"][fl]).max() < 0.02 * 0.02  # 2 % of dx (measured 0.3 %)
    # the flow as a whole: its mean velocity and its median particle's within 1 % of the
    # fastest fluid's speed (0.11 m/s at 0.15 s; measured 0.8 % and 0.3 %)
    speed = np.linalg.norm(a["v"][fl], axis=1).max()
    assert speed > 0.05
    dv = np.linalg.norm(b["v"][fl] - a["v"][fl], axis=1)
    assert np.linalg.norm(b["v"][fl].mean(0) - a["v"][fl].mean(0)) < 0.01 * speed
    assert np.median(dv) < 0.01 * speed
    # pressure at the tank-fixed point (0.2, 0.05) over time within 2 % of rho g h (the
    # median particle's pressure differs by 4 Pa, 0.2 %; measured at the point: 8 Pa, 0.4 %),
    # and the centre of mass within 1e-5 m (it moves 0.7 mm; measured 4.5e-7 m)
    pa, pb = (read_probes(r / "roll" / "A" / "probes.csv") for r in (cpu.out, vk.out))
    assert np.array_equal(pa["t"], pb["t"]) and len(pa["t"]) == 31
    assert np.abs(pb["p_0"] - pa["p_0"]).max() < 0.02 * RHO * G * 0.2
    assert np.abs(pb["centroid_x"] - pa["centroid_x"]).max() < 1e-5
    assert pa["centroid_x"][-1] - pa["centroid_x"][0] > 5e-4      # the water did move


def test_a_vulkan_run_folder_has_frames_a_checkpoint_and_resumes_bit_for_bit(vk):
    a, b = vk.out / "roll" / "A", vk.out / "roll" / "B"
    for f in (a, b):
        names = sorted(p.name for p in (f / "fields").iterdir())
        assert names == [f"frame_{k:05d}.npz" for k in range(4)]       # 0, 0.05, 0.1, 0.15 s
        assert (f / "animation.mp4").stat().st_size > 0 and (f / "still_t0.150.png").is_file()
    ck = np.load(b / "checkpoint.npz", allow_pickle=False)
    assert ck.files
    log = (b / "log.txt").read_text()
    assert "resumed from" in log and f"t = {vc.ROLL_HALF:.5f} s" in log
    with np.load(a / "final_state.npz") as p, np.load(b / "final_state.npz") as q:
        assert p["x"].dtype == np.float32                   # the run was in f32
        assert all(np.array_equal(p[k], q[k]) for k in p.files)
    for name in sorted(p.name for p in (a / "fields").iterdir()):
        with np.load(a / "fields" / name) as p, np.load(b / "fields" / name) as q:
            assert all(np.array_equal(p[k], q[k]) for k in p.files), name
    assert (a / "probes.csv").read_bytes() == (b / "probes.csv").read_bytes()

    def steps(f):
        recs = [json.loads(s) for s in (f / "steps.jsonl").read_text().splitlines()]
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in recs]
    assert steps(a) == steps(b) and len(steps(a)) == 30
    sb = json.loads((b / "summary.json").read_text())
    assert sb["status"] == "finished" and sb["resumed_from"]["t"] == pytest.approx(vc.ROLL_HALF)


def test_arch_gpu_does_not_take_a_software_device_for_a_gpu(vk):
    """--arch gpu on a machine whose only Vulkan device is lavapipe runs on the CPU, and says
    why (before, it ran there 10-40x slower than the CPU, named as Vulkan)."""
    if vk.report["backend"]["device_kind"] != "software":
        pytest.skip("the Vulkan device here is a GPU")
    code = ("import json; from taichi_fpm.solver import backend; "
            "print(json.dumps(backend.init('gpu', 'f32', announce=None).record()))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    if rec["arch"] == "cuda":
        pytest.skip("this machine has CUDA")
    assert rec["device_kind"] == "cpu" and rec["arch"] in ("x64", "arm64")
    assert "software Vulkan" in r.stderr and "running on the CPU" in r.stderr
