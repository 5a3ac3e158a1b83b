"""A run that goes wrong stops at once and says where; nothing is lost or deleted silently.

Each test drives a coarse hydrostatic tank (428 particles) into one failure: a NaN, a pressure
solve that does not converge (retried with a smaller dt, then a stop), a particle that leaves
the grid (kept and counted), a divergence (dt below dt_min).  The failed step is undone, so the
fields hold the last good state.
"""
import numpy as np
import pytest

from taichi_fpm import cli
from taichi_fpm.solver.ppe import SolveResult
from taichi_fpm.constants import ESCAPED, FLUID
from taichi_fpm.scene import load_scene
from taichi_fpm.solver.simulation import Simulation, SimulationError

TANK = "scenes/hydrostatic_tank.yaml"
COARSE = ["discretisation.dx=0.02"]


def tank(*extra, log=None):
    logs = [] if log is None else log
    sim = Simulation(load_scene(TANK, COARSE + list(extra)), log=logs.append)
    return sim, logs


def fluid_index(sim, top=True):
    st = sim.state()
    fl = np.flatnonzero(st["kind"] == FLUID)
    k = fl[np.argmax(st["x"][fl, 1])] if top else fl[0]
    return int(k), int(st["id"][k])


def test_nan_stops_at_once_with_the_neighbourhood_and_keeps_the_last_good_state():
    sim, _ = tank()
    for _ in range(2):
        sim.step()
    good = sim.state()
    k, pid = fluid_index(sim, top=False)
    real = sim.stepper.intermediate_velocity

    def poisoned(*a):       # one intermediate velocity goes NaN, as a broken stencil would
        real(*a)
        sim.f.u_tilde[int(sim.f.index_of[pid])] = [np.nan, np.nan]

    sim.stepper.intermediate_velocity = poisoned
    with pytest.raises(SimulationError) as e:
        sim.step()
    msg = str(e.value)
    assert "step 3, t = 0.00300 s" in msg and "non-finite" in msg
    assert "offending particle: id" in msg and "particles within h0" in msg
    assert "last good state (t = 0.00200 s, step 2)" in msg
    d = e.value.diagnostic
    assert d["offending"].sum() >= 1 and len(d["x"]) > d["offending"].sum()
    # no retry with a smaller dt for a NaN, and the fields are back at step 2, bit for bit
    assert sim.retries == 0 and sim.step_count == 2
    now = sim.state()
    order = np.argsort(now["id"]), np.argsort(good["id"])
    for key in ("x", "v", "p", "kind"):
        assert np.array_equal(now[key][order[0]], good[key][order[1]]), key


def test_unconverged_solve_is_redone_with_half_the_dt_bitwise():
    a, logs = tank()
    b, _ = tank()
    dt = a.dt
    real, calls = a.stepper.solve_pressure, []

    def flaky(*args):       # the first solve "fails"; the redone step must start from scratch
        res = real(*args)
        calls.append(res)
        return SolveResult(False, res.iterations, 1.0, 0) if len(calls) == 1 else res

    a.stepper.solve_pressure = flaky
    info = a.step()
    assert info.retries == 1 and a.retries == 1 and info.dt == dt / 2
    assert any("redoing the step with dt" in m for m in logs)
    b.step(dt / 2)
    sa, sb = a.state(), b.state()
    for key in ("x", "v", "p", "id"):
        assert np.array_equal(sa[key], sb[key]), key
    assert a.t == b.t and a.step_count == b.step_count == 1


def test_solve_that_never_converges_stops_after_the_retries():
    sim, logs = tank("solver.max_iterations=1", "solver.tolerance=1e-14", "solver.retries=2")
    x0 = sim.state()["x"].copy()
    with pytest.raises(SimulationError, match=r"did not converge, even after 2 retries with dt "
                                              r"halved down to 2\.500e-04 s"):
        sim.step()
    assert sum("redoing the step" in m for m in logs) == 2
    assert sim.step_count == 0 and np.array_equal(sim.state()["x"], x0)


def test_escaped_particle_is_kept_counted_and_reported():
    sim, logs = tank()
    sim.step()
    k, pid = fluid_index(sim)
    sim.f.state.x[k] = [0.2, 50.0]           # far above the grid's headroom
    info = sim.step()
    assert info.escaped == 1 and sim.counts()["escaped"] == 1
    assert sim.counts()["fluid"] == 199
    assert any(f"id {pid}" in m and "left the cell grid" in m for m in logs)
    st = sim.state()
    j = int(np.flatnonzero(st["id"] == pid)[0])
    assert st["kind"][j] == ESCAPED and st["x"][j, 1] > 49     # where it left, not deleted
    sim.step()                                # and the run goes on without it
    assert sim.escaped == 1 and len(sim.state()["x"]) == 428


def test_kicked_particle_leaves_the_flow_and_does_not_set_dt():
    # the tank is 0.3 m high: the default limit is 10 sqrt(2 g 0.3) = 24.3 m/s; one removal
    # of 200 fluid particles is within a budget of 1 % (the default 0.2 % is 0.4 of one)
    sim, logs = tank("solver.max_too_fast=0.01")
    assert sim.speed_limit == pytest.approx(10 * (2 * 9.81 * 0.3) ** 0.5)
    sim.step()
    k, pid = fluid_index(sim, top=False)
    sim.f.state.v[k] = [0.0, 60.0]
    info = sim.step()
    assert info.fast == 1 and info.fast_id == pid and info.fast_speed > sim.speed_limit
    assert sim.counts()["too_fast"] == 1 and sim.counts()["escaped"] == 1
    assert any(f"id {pid}" in m and "faster than solver.max_speed" in m for m in logs)
    # the rest of the flow sets dt (the kick, 6 cm through the water in one step, stirs its
    # neighbours to ~5 m/s: below the limit, so they stay)
    assert info.umax < sim.speed_limit and sim.dt == sim.dt_after(info)
    st = sim.state()
    assert st["kind"][np.flatnonzero(st["id"] == pid)[0]] == ESCAPED
    sim.step()
    assert sim.escaped == 1


def test_kicks_beyond_the_budget_stop_the_run_as_diverging():
    # 200 fluid particles, max_too_fast 0.01: two removed particles are allowed, three are not
    sim, _ = tank("solver.max_too_fast=0.01")
    sim.step()
    st = sim.state()
    fl = np.flatnonzero(st["kind"] == FLUID)
    top = fl[np.argsort(-st["x"][fl, 1])[:9:4]]   # three of the top row, apart: thrown into
    for k in top:                                 # the air, they meet no point to merge with
        sim.f.state.v[int(k)] = [0.0, 60.0]
    with pytest.raises(SimulationError, match=r"more than solver\.max_too_fast = 0\.01") as e:
        sim.step()
    assert "diverging" in str(e.value) and sim.step_count == 1 and sim.too_fast == 0


def test_ballistic_droplets_set_dt_by_their_clearance_and_stop_at_a_thin_plate():
    """Three droplets thrown at 20 m/s towards a plate 5 mm thick, above the water.  Alone in
    the air they have no stencil, so they limit dt by half their clearance (h0 - dx/2 here:
    1.25 ms, so dt stays at dt_max, 1 ms, where Eq. 30 would give 0.12 h0 / 20 = 0.36 ms);
    near the plate the clearance shrinks, dt with it, and none passes the plate although an
    unobstructed flight would have carried them 0.3 m beyond it.  They start 7 mm apart so
    that their 20 mm steps meet the plate at different phases."""
    sim, _ = tank("container.upper=[0.4, 0.45]", "time.dt_max=0.001",
                  "obstacles=[{lower: [0.30, 0.22], upper: [0.305, 0.45]}]")
    st = sim.state()
    top = np.flatnonzero(st["kind"] == FLUID)[np.argsort(-st["x"][st["kind"] == FLUID, 1])[:3]]
    for k, (x0, y0) in zip(top, [(0.150, 0.25), (0.157, 0.32), (0.164, 0.39)]):
        sim.f.state.x[int(k)] = [x0, y0]
        sim.f.state.v[int(k)] = [20.0, 0.0]
    ids = st["id"][top]
    for _ in range(3):
        info = sim.step()
        assert sim.dt == 1e-3 and info.free_rate > 0
    while sim.t < 0.02:
        sim.step()
    st = sim.state()
    x = st["x"][np.isin(st["id"], ids)]
    assert (x[:, 0] < 0.30).all() and (x[:, 0] > 0.27).all(), x   # at the plate, not past


def test_divergence_names_the_fastest_particle():
    sim, _ = tank("time.dt_min=5e-4", "solver.max_speed=0")
    k, pid = fluid_index(sim)
    sim.f.state.v[k] = [0.0, 20.0]
    with pytest.raises(SimulationError, match=r"fell below time\.dt_min") as e:
        sim.step()
    assert f"offending particle: id {pid} fluid" in str(e.value)
    assert sim.step_count == 0


def test_run_writes_failure_vtu_and_last_good_state(tmp_path, monkeypatch):
    meshio = pytest.importorskip("meshio")
    real = Simulation.step

    def step(self, dt=None):
        if self.step_count == 2:
            st = self.state()
            text, diag = self.neighbourhood(np.array([5]), st)
            err = SimulationError(f"step 3: test NaN{text}")
            err.diagnostic = diag
            raise err
        return real(self, dt)

    monkeypatch.setattr(Simulation, "step", step)
    rc = cli.main(["run", TANK, "--set", COARSE[0], "--set", "output.resolution=[320,240]",
                   "--end-time", "0.01", "--out", str(tmp_path), "--quiet", "--no-video"])
    assert rc == 1
    m = meshio.read(tmp_path / "failure.vtu")
    assert m.point_data["offending"].sum() == 1 and len(m.points) > 1
    assert int(np.load(tmp_path / "final_state.npz")["step"]) == 2
    assert "failure.vtu" in (tmp_path / "log.txt").read_text()
