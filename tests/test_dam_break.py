"""Coarse 2D dam break (800 fluid particles, dx = 7.3 mm) through the collapse, the surge, the
far-wall impact (t = 0.27 s) and the run-up, to t = 0.6 s.

Bounds: the case's acceptance values (front RMS dT <= 0.25, residual height RMS <= 0.05),
applied to the Martin & Moyce points this window covers; no fluid faster than 3 sqrt(2 g H)
(H the initial column height; real impact jets, about twice the surge speed, stay under it);
no two fluid points closer than 0.05 dx; and few fluid points inside the water without a
quadratic fit (each is a p = 0 row there).
"""
import numpy as np
import pytest

from taichi_fpm.cases.metrics import front_errors, height_errors
from taichi_fpm.constants import FLUID
from taichi_fpm.runs.probes import front_position, residual_height
from taichi_fpm.scene import load_scene
from taichi_fpm.solver.simulation import Simulation

L, G = 0.146, 9.81


@pytest.fixture(scope="module")
def run():
    sc = load_scene("scenes/dam_break_2d.yaml", ["discretisation.dx=0.0073", "time.end=0.6"])
    sim = Simulation(sc, log=lambda *a: None)
    t, front, height, infos = [], [], [], []

    def probe():
        s = sim.state()
        fl = s["kind"] == FLUID
        t.append(sim.t)
        front.append(front_position(s["x"], fl, sim.dx))
        height.append(residual_height(s["x"], fl, sim.dx))

    probe()
    while sim.t < sc.time.end - 1e-12:
        infos.append(sim.step())
        probe()
    return np.array(t), np.array(front), np.array(height), infos


def test_collapse_is_stable(run):
    t, front, height, infos = run
    assert all(i.ppe.converged for i in infos)
    # free fall from the column top gives sqrt(2 g 2L) = 2.39 m/s; 25 % margin
    assert max(i.umax for i in infos if i.t <= 0.2) < 1.25 * np.sqrt(2 * G * 2 * L)


def test_the_impact_and_the_run_up_kick_no_particle(run):
    t, front, height, infos = run
    assert t[-1] >= 0.6 - 1e-9
    bound = 3 * np.sqrt(2 * G * 2 * L)                        # 7.18 m/s
    worst = max(infos, key=lambda i: i.umax)
    assert worst.umax < bound, f"{worst.umax:.2f} m/s at t = {worst.t:.4f} s"
    assert sum(i.fast for i in infos) == 0 and infos[-1].escaped == 0


def test_the_cloud_stays_healthy(run):
    """Merging keeps every pair at least discretisation.merge (0.5 dx) apart at the stencils
    (the acceptance value for coincident points is 0.05 dx).  Fallback fits: measured on
    2026-12-16 (6f9c1b2) to 0.6 s, 1.6 % of the fluid-steps in all (the surface's linear fits)
    and 0.019 % inside the water (a p = 0 row there; at most 2 in a step); on 2026-12-25 with
    the scene's cfl 0.2, 0.86 % and 0.001 % (0.90 % and 0 at Eq. 30's 0.12).  Bounds: twice
    the first total, and one fluid-step in a thousand inside the water: room for the cloud's
    variation from one commit to the next, not for a new way to lose the quadratic fit."""
    t, front, height, infos = run
    assert min(i.min_gap_dx for i in infos) >= 0.5 * (1 - 1e-9)
    fluid = 800
    assert np.mean([i.fallback for i in infos]) / fluid <= 0.032
    assert np.mean([i.fallback_interior for i in infos]) / fluid <= 0.001


def test_front_follows_martin_moyce(run):
    t, front, height, infos = run
    fe = front_errors(t, front, L, G)
    reached = fe.Z[fe.reached]
    assert reached.max() >= 3.8          # the surge reaches the far wall (Z = 4) by t = 0.27 s
    assert fe.rms_available <= 0.25, fe.format()


def test_residual_height_follows_martin_moyce(run):
    t, front, height, infos = run
    he = height_errors(t, height, L, G)
    assert np.count_nonzero(he.covered) >= 12
    assert he.rms_available <= 0.05, he.format()
