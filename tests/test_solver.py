"""Projection solver regression: a coarse hydrostatic tank must stay at rest.

The reference pressure is rho g (h_s - y) with h_s the initial level of the top particle row:
that is where the method imposes p = 0 (docs/method.md §1.6).  Measured against the block top
instead, the error is dx / (2 H) by construction (2.5 % here), which says nothing about the
solver.
"""
import numpy as np
import pytest

from taichi_fpm.constants import FLUID, ROW_EXTRAPOLATED, STENCIL_QUADRATIC
from taichi_fpm.scene import load_scene
from taichi_fpm.solver.simulation import Simulation, SimulationError

RHO, G = 1000.0, 9.81


@pytest.fixture(scope="module")
def tank():
    # 20 x 10 particles, 0.6 s of simulated time (about 600 steps at dt_max = 1 ms)
    sc = load_scene("scenes/hydrostatic_tank.yaml",
                    ["discretisation.dx=0.02", "time.end=0.6", "container.upper=[0.4, 0.3]"])
    sim = Simulation(sc, log=lambda *a: None)
    s0 = sim.state()
    fl0 = s0["kind"] == FLUID
    level0 = s0["x"][fl0, 1].max()
    infos = []
    while sim.t < sc.time.end - 1e-12:
        infos.append(sim.step())
    return sim, level0, infos


def test_tank_stays_at_rest(tank):
    sim, level0, infos = tank
    h = level0
    # |u| <= 1 % of sqrt(g h) is the bound; the solver does 2e-7 m/s (the PPE tolerance,
    # 1e-5, sets it: 2e-8 at 1e-6): bound 1e-4 of it
    assert max(i.umax for i in infos) < 1e-4 * np.sqrt(G * h)
    assert all(i.ppe.converged for i in infos)


def test_tank_pressure_is_hydrostatic(tank):
    sim, level0, infos = tank
    s = sim.state()
    fl = s["kind"] == FLUID
    err = s["p"][fl] - RHO * G * (level0 - s["x"][fl, 1])
    rms = np.sqrt(np.mean(err ** 2)) / (RHO * G * level0)
    # issue bound 1 %; measured 2.5e-6: the PPE tolerance (1e-5) sets the floor, bound 1e-4
    assert rms < 1e-4, rms


def test_tank_surface_level_and_flags(tank):
    sim, level0, infos = tank
    s = sim.state()
    fl = s["kind"] == FLUID
    y = s["x"][fl, 1]
    assert abs(y.max() - level0) < 0.5 * sim.dx
    flagged = s["surface"][fl] == 1
    # nothing below the top two layers is free surface
    assert not np.any(flagged & (y < level0 - 1.5 * sim.dx))
    assert flagged.sum() >= 0.8 * (0.4 / sim.dx)   # (nearly) the whole top row is


def test_divergence_stops_with_a_message():
    sc = load_scene("scenes/hydrostatic_tank.yaml",
                    ["discretisation.dx=0.02", "time.dt_min=1e-3", "time.dt_max=2e-3",
                     "gravity=[2000.0, -9.81]"])
    sim = Simulation(sc, log=lambda *a: None)
    with pytest.raises(SimulationError, match=r"step \d+, t = "):
        for _ in range(50):
            sim.step()


def test_two_runs_are_bitwise_identical():
    """Neighbour order is sorted and BiCGSTAB sums in block order: no run-to-run noise."""
    def run():
        sc = load_scene("scenes/dam_break_2d.yaml", ["discretisation.dx=0.0146"])
        sim = Simulation(sc, log=lambda *a: None)
        for _ in range(30):
            sim.step()
        s = sim.state()
        o = np.argsort(s["id"])
        return s["x"][o], s["v"][o], s["p"][o]
    a, b = run(), run()
    for u, v in zip(a, b):
        assert np.array_equal(u, v)


def test_the_multigrid_preconditioned_solve_needs_few_iterations(tank):
    """The first solve is cold (p = 0 at t = 0, hydrostatics in one solve).  In the scene's
    tank (dx = 1 cm, 800 fluid) it took 112 plain BiCGSTAB iterations and takes 8 with the
    cell-grid multigrid, the default (measured 2026-12-16); the speed issue's bound is 15.
    Later solves start from p^n and need a few."""
    sim, level0, infos = tank
    assert sim.scene.solver.preconditioner == "multigrid"
    assert max(i.ppe.iterations for i in infos) <= 15
    first = {}
    for pre in ("multigrid", "jacobi"):
        sc = load_scene("scenes/hydrostatic_tank.yaml", [f"solver.preconditioner={pre}"])
        first[pre] = Simulation(sc, log=lambda *a: None).step().ppe
    assert first["multigrid"].converged and first["multigrid"].iterations <= 15, first
    assert first["jacobi"].iterations > 5 * first["multigrid"].iterations, first


def sliding_tank(slip, *sets):
    """The scene's tank (dx 2 cm) after one step at rest (lists and stencils built), then its
    water set sliding uniformly along the floor, u = (1, 0) m/s, the walls at rest.  Returns
    the simulation, its particle count, and the quadratic-fit fluid points away from the side
    walls (whose normal velocity is 0 under this flow) and, of them, those within h0 of the
    floor."""
    sc = load_scene("scenes/hydrostatic_tank.yaml",
                    ["discretisation.dx=0.02", f"discretisation.wall_slip={str(slip).lower()}",
                     *sets])
    sim = Simulation(sc, log=lambda *a: None)
    sim.step()
    n = sim.f.n[None]
    fluid = sim.f.state.kind.to_numpy()[:n] == FLUID
    v = sim.f.state.v.to_numpy()
    v[:n][fluid] = [1.0, 0.0]
    sim.f.state.v.from_numpy(v)
    x = sim.f.state.x.to_numpy()[:n]
    h0 = sc.discretisation.support_ratio * sc.discretisation.dx
    quad = sim.f.stencil.to_numpy()[:n] == STENCIL_QUADRATIC
    mid = fluid & quad & (x[:, 0] > h0 + 0.03) & (x[:, 0] < 0.4 - h0 - 0.03)
    return sim, n, mid, mid & (x[:, 1] < h0)


@pytest.mark.parametrize("slip, exact", [(True, True), (False, False)])
def test_viscous_term_sees_free_slip_walls(slip, exact):
    """Water sliding uniformly along the floor: under free slip (Eq. 8, the default) its
    Laplacian is zero everywhere, the first layers on the floor included, so Eq. 4 gives
    u~ = u + dt g to rounding.  With ``wall_slip: false`` the floor is no-slip for every term,
    and the viscous term brakes the layers beside it."""
    sim, n, mid, near_floor = sliding_tank(slip, "material.viscosity=1.0")
    dt = 1e-3
    sim.stepper.intermediate_velocity(dt)
    ut = sim.f.u_tilde.to_numpy()[:n]
    assert near_floor.sum() >= 10
    err = np.abs(ut[mid, 0] - 1.0)
    if exact:      # rounding of a Laplacian of about 1 / dx^2 = 2.5e3 times dt nu = 1e-6
        assert err.max() < 1e-9, err.max()
    else:          # braked by order dt nu U / dx^2 = 2.5e-3 beside the floor
        assert np.abs(ut[near_floor, 0] - 1.0).max() > 1e-4


@pytest.mark.parametrize("slip", [True, False])
def test_shifting_taylor_fix_sees_free_slip_walls(slip):
    """The same sliding flow through the shifting's Taylor fix u_i += (dr_i . grad) u_i: under
    free slip the gradient of a uniform u is zero at the floor too, so the fix changes nothing;
    with the walls at their own velocity it reads a shear layer there and feeds it (the 3D
    barrier case's film on the far wall went from 5 to 9.5 m/s that way)."""
    sim, n, mid, near_floor = sliding_tank(slip)
    cloud = sim.stepper.k.cloud
    cloud.speeds()                       # the shift's scale, alpha = U_max dt
    cloud.shift(1e-3)
    dr = sim.f.dr.to_numpy()[:n]
    dv = sim.f.dv.to_numpy()[:n]
    shifted = near_floor & (np.abs(dr[:, 1]) > 1e-9)
    assert shifted.sum() >= 5                       # the fix has something to act on
    change = np.abs(dv[shifted, 0]).max() / np.abs(dr[shifted, 1]).max()   # ~ du/dy read, 1/s
    if slip:     # rounding of a gradient of about 1 / dx = 50 per metre
        assert change < 1e-9, change
    else:        # u jumps from 1 to 0 over about dx: a gradient of order 1 / dx
        assert change > 1.0, change


def test_a_row_left_ill_posed_takes_its_neighbours_pressure_hydrostatically():
    """An interior point whose Laplacian row is still ill posed after the repair's merges
    (``Fields.partner`` >= 0 after the last check) gets the extrapolated row from its fluid
    neighbours.  That row is exact for hydrostatics: the tank (dx 2 cm) stays at rest, and the
    point's pressure is rho g (h_s - y) like every other's, where a p = 0 row would leave a
    hole of 2.4 kPa and set the water moving."""
    sc = load_scene("scenes/hydrostatic_tank.yaml", ["discretisation.dx=0.02"])
    sim = Simulation(sc, log=lambda *a: None)
    f, st = sim.f, sim.stepper
    s0 = sim.state()
    fl0 = s0["kind"] == FLUID
    level0 = s0["x"][fl0, 1].max()
    deep = s0["id"][fl0][np.argmin(np.abs(s0["x"][fl0] - [0.2, 0.05]).sum(1))]
    repair = st.repair_ill_posed

    def repair_and_mark():
        found = repair()
        n = f.n[None]
        partner = np.full(f.capacity, -1, np.int32)
        partner[np.flatnonzero(f.state.id.to_numpy()[:n] == deep)] = 0
        f.partner.from_numpy(partner)
        return found
    st.repair_ill_posed = repair_and_mark
    infos = [sim.step() for _ in range(60)]
    n = f.n[None]
    i = int(np.flatnonzero(f.state.id.to_numpy()[:n] == deep)[0])
    assert f.row.to_numpy()[i] == ROW_EXTRAPOLATED
    assert all(info.ill_posed_left == 1 for info in infos)
    assert max(info.umax for info in infos) < 1e-4 * np.sqrt(G * level0)
    s = sim.state()
    fl = s["kind"] == FLUID
    err = s["p"][fl] - RHO * G * (level0 - s["x"][fl, 1])
    at = np.flatnonzero(s["id"][fl] == deep)[0]
    # the same bound as the tank above (the PPE tolerance sets the floor, ~1e-6 to 1e-5)
    assert abs(err[at]) < 1e-4 * RHO * G * level0, err[at]
    assert np.sqrt(np.mean(err ** 2)) < 1e-4 * RHO * G * level0
