"""Coarse 2D dam break (800 fluid particles, dx = 7.3 mm) over the collapse and the surge,
t <= 0.2 s: the part of the case that runs stably today (docs/solver-notes.md).

Bounds: the issue's acceptance values (front RMS dT <= 0.25, residual height RMS <= 0.05),
applied to the Martin & Moyce points this window covers (Z <= 2.78, tau <= 1.46).  Measured
on 2026-12-14: front RMS 0.156, height RMS 0.029, max speed 2.40 m/s.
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
    sc = load_scene("scenes/dam_break_2d.yaml", ["discretisation.dx=0.0073", "time.end=0.2"])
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
    assert max(i.umax for i in infos) < 1.25 * np.sqrt(2 * G * 2 * L)


def test_front_follows_martin_moyce(run):
    t, front, height, infos = run
    fe = front_errors(t, front, L, G)
    reached = fe.Z[fe.reached]
    assert reached.max() >= 2.7          # the surge gets that far by t = 0.2 s
    assert fe.rms_available <= 0.25, fe.format()


def test_residual_height_follows_martin_moyce(run):
    t, front, height, infos = run
    he = height_errors(t, height, L, G)
    assert np.count_nonzero(he.covered) >= 6
    assert he.rms_available <= 0.05, he.format()
