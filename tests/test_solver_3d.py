"""The same solver in 3D: a coarse hydrostatic tank stays at rest with hydrostatic pressure,
and a coarse 3D dam break with its barrier starts to collapse like the 2D one.

The reference pressure is rho g (h_s - z) with h_s the level of the top particle row, as in
test_solver.py.  dt_max is raised to 5 ms for the tank (water at rest has no CFL limit; the
force limit of Eq. 31 allows 12 ms): 1 s in 200 steps keeps the test short.
"""
import numpy as np
import pytest

from taichi_fpm.constants import FLUID
from taichi_fpm.scene import load_scene
from taichi_fpm.solver.simulation import Simulation

RHO, G = 1000.0, 9.81


@pytest.fixture(scope="module")
def tank3d():
    sc = load_scene("scenes/hydrostatic_tank_3d.yaml",
                    ["discretisation.dx=0.02", "container.upper=[0.2, 0.12, 0.16]",
                     "fluid_blocks=[{lower: [0, 0, 0], upper: [0.2, 0.12, 0.1]}]",
                     "time.dt_max=0.005"])
    sim = Simulation(sc, log=lambda *a: None)
    s0 = sim.state()
    level0 = s0["x"][s0["kind"] == FLUID, 2].max()
    infos = [sim.step() for _ in range(200)]
    return sim, level0, infos


def test_3d_tank_stays_at_rest(tank3d):
    sim, level0, infos = tank3d
    assert sim.t == pytest.approx(1.0)
    # issue bound: |u| <= 2 % of sqrt(g h); the 2D solver does ~1e-7 m/s, bound 1e-3 of it here
    assert max(i.umax for i in infos) < 1e-3 * np.sqrt(G * level0)
    assert all(i.ppe.converged for i in infos)


def test_3d_tank_pressure_is_hydrostatic(tank3d):
    sim, level0, _ = tank3d
    st = sim.state()
    fl = st["kind"] == FLUID
    exact = RHO * G * (level0 - st["x"][fl, 2])
    rms = np.sqrt(np.mean((st["p"][fl] - exact) ** 2)) / (RHO * G * level0)
    assert rms < 0.02                     # the bound (2 % of rho g h)
    level = st["x"][fl, 2].max()
    assert abs(level - level0) < 0.05 * sim.dx
    # only the top layer is free surface
    assert not (st["surface"][fl] & (st["x"][fl, 2] < level0 - 1.5 * sim.dx)).any()


def test_3d_dam_break_passes_the_barrier_and_is_drawn(tmp_path):
    """A coarse 3D dam break (dx 14.6 mm, 2,000 fluid) through the runner to t = 0.2 s, past
    the front's impact on the barrier (t = 0.14 s): no particle lost, and no kick.  The bound
    on the fastest fluid, 12 m/s, is 3.5 times the surge front's 2 sqrt(g 2L) = 3.4 m/s (impact
    jets reach 2-3 times it).  Measured at 06adb6e: 3.21 m/s; with the clamp of negative
    pressures and the cone options that the scene set until then, 3.19 m/s (an older solver
    kicked to 25 m/s here without them).  The run folder has its 3D frames (video, a still)
    and VTK fields."""
    import json
    from taichi_fpm import cli
    from taichi_fpm.render import load_png
    rc = cli.main(["run", "scenes/dam_break_3d_obstacle.yaml", "--set", "discretisation.dx=0.0146",
                   "--set", "output.stills=[0.0]", "--set", "output.resolution=[320,240]",
                   "--set", "output.fields=[vtk]", "--end-time", "0.2", "--out", str(tmp_path),
                   "--quiet"])
    assert rc == 0
    st = np.load(tmp_path / "final_state.npz")
    fl = st["kind"] == FLUID
    assert fl.sum() > 1900 and np.isfinite(st["v"]).all()     # none escaped
    steps = [json.loads(s) for s in (tmp_path / "steps.jsonl").read_text().splitlines()]
    assert max(s["umax"] for s in steps) < 12.0
    assert steps[-1]["escaped"] == 0
    x0_top = 0.292 - 0.0073                                     # initial lattice top
    assert st["x"][fl, 0].max() > 0.304                          # water beyond the barrier
    assert st["x"][fl, 2].max() < x0_top                         # the column has fallen
    img = load_png(tmp_path / "still_t0.000.png")
    assert img.shape == (240, 320, 3) and (img != 255).any()
    assert (tmp_path / "animation.mp4").stat().st_size > 0
    assert (tmp_path / "fields" / "frame_00000.vtu").is_file()
