"""Moving walls (setup.bodies, motions/, solver.walls): a slowly rolled tank keeps its
water level and hydrostatic, a slowly swayed tank carries its water along, and a coarse solitary wave from the piston paddle runs up the far wall.

The run-up regression uses a 1.0 m tank (the wave meets the wall sooner than in the paper's
2.25 m one) at dx = 15 mm, 10 particles over the depth; its tolerance is stated below.
"""
import math

import numpy as np
import pytest

from taichi_fpm.constants import FLUID, WALL
from taichi_fpm.scene import SceneError, load_scene
from taichi_fpm.solver.simulation import Simulation
from taichi_fpm.cases.data import su_mirie_runup


def test_rolled_tank_keeps_its_water_level_and_hydrostatic():
    """A tank rolled slowly about its floor centre (12 deg amplitude ramped over 2 s, period
    4 s, so 6 deg at t = 1 s, turning at 0.052 rad/s): the walls follow the rotation exactly,
    the water stays inside the turned tank, its surface stays level in the world frame and
    the pressure hydrostatic below it."""
    sc = load_scene("scenes/hydrostatic_tank.yaml",
                    ["discretisation.dx=0.02", "time.dt_max=0.002",
                     "motions=[{moves: tank, type: roll, amplitude_deg: 12.0, period: 4.0, "
                     "ramp_periods: 0.5, pivot: [0.2, 0.0]}]",
                     "output.pressure_points=[[0.05, 0.05], [0.35, 0.05]]"])
    sim = Simulation(sc, log=lambda m: None)
    st0 = sim.state()
    while sim.t < 1.0 - 1e-9:
        sim.step()
    st = sim.state()
    roll = sim.bodies.rotation[0]
    assert math.degrees(roll.angle(sim.t)) == pytest.approx(6.0, rel=1e-9)

    def walls(s):
        w = s["kind"] == WALL
        o = np.argsort(s["id"][w])
        return s["x"][w][o], s["v"][w][o], s["normal"][w][o]
    x0, _, n0 = walls(st0)
    x, v, n = walls(st)
    # rigid: positions, velocities (omega x r) and normals, to rounding over 500 steps
    assert np.abs(x - roll.transform(x0, sim.t)).max() < 1e-12
    assert np.abs(v - roll.point_velocity(x, sim.t)).max() < 1e-12
    assert np.abs(n - n0 @ roll.rotation_matrix(sim.t).T).max() < 1e-12
    fl = st["kind"] == FLUID
    frame = sim.bodies.frame(0, sim.t)
    xt = frame.to_tank(st["x"][fl])
    lo, hi = np.array(sc.container.lower), np.array(sc.container.upper)
    guard = sc.discretisation.wall_guard * sc.discretisation.dx
    assert min((xt - lo).min(), (hi[0] - xt[:, 0]).min()) >= guard * (1 - 1e-9)
    # level surface: the tank is tilted by tan 6 deg = 0.105; the water by < a tenth of that
    # (measured 0.002 at dx = 10 mm)
    surf = fl & (st["surface"] != 0)
    slope = np.polyfit(st["x"][surf][:, 0], st["x"][surf][:, 1], 1)[0]
    assert abs(slope) < 0.0105, slope
    # hydrostatic below the mean surface level.  The walls' angular acceleration (0.26 rad/s^2
    # at r <= 0.25 m) drives a dynamic pressure of order rho alpha r L = 20 Pa, 1 % of
    # rho g h: that is the bound (measured 0.19 % RMS at dx = 10 mm)
    rho, g, h = 1000.0, 9.81, 0.2
    eta = st["x"][surf][:, 1].mean()
    inner = fl & (st["surface"] == 0)
    err = st["p"][inner] - rho * g * (eta - st["x"][inner][:, 1])
    assert np.sqrt(np.mean(err ** 2)) < 0.01 * rho * g * h
    # the tank-fixed pressure points: their difference is rho g times their height
    # difference in the world frame (307.6 Pa here), to the same 20 Pa
    from taichi_fpm.runs.probes import probe_values
    pv = probe_values(sc, st, frame)
    pts = frame.to_world(np.array(sc.output.pressure_points))
    expected = rho * g * (pts[1, 1] - pts[0, 1])
    assert expected == pytest.approx(307.6, abs=0.1)
    assert pv["p_0"] - pv["p_1"] == pytest.approx(expected, abs=20.0)


def test_swayed_tank_carries_its_water():
    # a = A (2 pi / T)^2 = 0.002 * 1.58 = 3 mm/s^2: the water must follow the tank rigidly
    sc = load_scene("scenes/hydrostatic_tank.yaml",
                    ["discretisation.dx=0.02", "motions=[{moves: tank, type: sway, amplitude: "
                     "0.002, period: 5.0, ramp_periods: 1.0}]"])
    sim = Simulation(sc, log=lambda m: None)
    walls0 = sim.state()
    w0 = walls0["x"][walls0["kind"] == WALL][np.argsort(walls0["id"][walls0["kind"] == WALL])]
    for _ in range(500):
        info = sim.step()
    st = sim.state()
    fl, wl = st["kind"] == FLUID, st["kind"] == WALL
    u_tank = sim.bodies.kinematics(0, sim.t)[0]
    d_tank = sim.bodies.displacement(0, sim.t)
    assert abs(u_tank[0]) > 2e-4                     # the tank is moving
    w = st["x"][wl][np.argsort(st["id"][wl])]
    assert np.allclose(w - w0, d_tank, atol=1e-12)   # walls moved rigidly by D(t)
    # The water's mean velocity is the tank's, up to the sloshing that the ramp's start (an
    # acceleration step a0 = 2 A w / T_ramp = 1e-3 m/s^2) sets off: the surface swings about
    # the tilt a0/g, moving the centre of mass by (a0/g) L^2/(12 h) = 6.8e-6 m at the first
    # mode's w1 = 7.86 rad/s, i.e. up to 5.3e-5 m/s.  Bound: twice that.
    mean = st["v"][fl].mean(axis=0)
    assert abs(mean[0] - u_tank[0]) < 1.1e-4, (mean, u_tank)
    assert abs(mean[1]) < 1e-5
    # and the pressure stays hydrostatic to the tilt of the surface (a/g L / h ~ 0.1 %)
    level = st["x"][fl, 1].max()
    exact = 1000.0 * 9.81 * (level - st["x"][fl, 1])
    assert np.sqrt(np.mean((st["p"][fl] - exact) ** 2)) < 0.01 * 1000.0 * 9.81 * level
    assert info.ppe.converged and info.penetration == 0


def test_solitary_wave_runs_up_the_wall(tmp_path):
    from taichi_fpm import cli
    from taichi_fpm.runs.probe_log import read_probes
    e = 0.3
    rc = cli.main(["run", "scenes/solitary_wave.yaml", "--set", "discretisation.dx=0.015",
                   "--set", "container.upper=[1.0, 0.45]",
                   "--set", "fluid_blocks=[{lower: [0.0, 0.0], upper: [1.0, 0.15]}]",
                   "--set", f"motions[0].height_ratio={e}", "--set", "output.gauges=[0.5]",
                   "--set", "time.dt_max=0.002",
                   "--end-time", "1.85", "--out", str(tmp_path), "--quiet", "--no-video"])
    assert rc == 0
    pr = read_probes(tmp_path / "probes.csv")
    d = 0.15
    R = (np.nanmax(pr["runup"]) - d) / d
    crest = (np.nanmax(pr["gauge_0.5"]) - d) / (e * d)
    # At 10 particles over the depth the wave loses some height on its way: measured here
    # R/d = 0.640 (-4 % from Su & Mirie's 0.665) and a crest of 0.97 H; with dt_max 1 ms and
    # before the sixth-round fixes the same case gave 0.589 (-11 %), so the coarse figure moves
    # by ~8 % with details.  Bounds: 20 % for the run-up, 15 % for the crest (the gauge reads
    # particle tops, +-dx/2 = +-17 % of H here).  dt_max 2 ms halves the steps (Eq. 30-31
    # allow 9 ms here).
    assert abs(R / su_mirie_runup(e) - 1.0) < 0.20, R
    assert abs(crest - 1.0) < 0.15, crest
    t_peak = pr["t"][np.nanargmax(pr["runup"])]
    assert 1.5 < t_peak < 1.8


@pytest.mark.parametrize("motion, msg", [
    ("{moves: tank, type: sway, period: 1.0}", "amplitude"),
    ("{moves: obstacle 3, type: sway, amplitude: 0.01, period: 1.0}", "no obstacle 3"),
    ("{moves: lid, type: sway, amplitude: 0.01, period: 1.0}", "'tank' or 'obstacle N'"),
    ("{moves: tank, type: sway, amplitude: 0.01, period: 1.0, axis: 2}", "axis 2"),
    ("{moves: tank, type: table, file: missing.csv}", "missing.csv"),
    # the tank is built at the reference position: a motion must start there
    ("{moves: tank, type: sway, amplitude: 0.01, period: 1.0, phase: 1.0, ramp_periods: 0}",
     "from its reference position"),
    ("{moves: tank, type: roll, amplitude_deg: 5, period: 1.0}", "pivot"),
    ("{moves: tank, type: roll, amplitude_deg: 5, period: 1.0, pivot: [0.2, 0],"
     " rotation_axis: [0, 0, 1]}", "rotation_axis"),
])
def test_bad_motions_are_refused(motion, msg):
    with pytest.raises(SceneError, match=msg) as e:
        load_scene("scenes/hydrostatic_tank.yaml", [f"motions=[{motion}]"])
    assert "motions[0]" in str(e.value)


def test_a_paddle_in_a_rolling_tank_is_refused():
    paddle = "{moves: obstacle 0, type: piston_solitary, height_ratio: 0.3, depth: 0.15}"
    roll = "{moves: tank, type: roll, amplitude_deg: 2, period: 2.0, ramp_periods: 1, " \
           "pivot: [1.0, 0.0]}"
    with pytest.raises(SceneError, match="paddle in a rolling tank") as e:
        load_scene("scenes/solitary_wave.yaml", [f"motions=[{paddle}, {roll}]"])
    assert "motions[0]" in str(e.value)


def test_a_body_rotates_once():
    roll = "{moves: tank, type: roll, amplitude_deg: 5, period: 1.0, pivot: [0.2, 0]}"
    with pytest.raises(SceneError, match="one rotation only") as e:
        load_scene("scenes/hydrostatic_tank.yaml", [f"motions=[{roll}, {roll}]"])
    assert "motions[1]" in str(e.value)


@pytest.mark.slow   # 35 s; resume is covered bitwise in test_outputs.py, this adds the moving tank
def test_resume_with_a_moving_tank_is_bitwise(tmp_path):
    from taichi_fpm import cli
    opts = ["--set", "discretisation.dx=0.02", "--set", "output.resolution=[320,240]",
            "--set", "motions=[{moves: tank, type: sway, amplitude: 0.01, period: 0.5}]",
            "--set", "output.checkpoint_interval=0.01", "--quiet", "--no-video"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main(["run", "scenes/hydrostatic_tank.yaml", *opts, "--end-time", "0.04",
                     "--out", str(a)]) == 0
    assert cli.main(["run", "scenes/hydrostatic_tank.yaml", *opts, "--end-time", "0.02",
                     "--out", str(b)]) == 0
    assert cli.main(["run", "scenes/hydrostatic_tank.yaml", *opts, "--end-time", "0.04",
                     "--resume", str(b)]) == 0
    with np.load(a / "final_state.npz") as p, np.load(b / "final_state.npz") as q:
        assert all(np.array_equal(p[k], q[k]) for k in p.files)
    assert (a / "probes.csv").read_bytes() == (b / "probes.csv").read_bytes()
