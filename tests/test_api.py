"""The public Python API (``import taichi_fpm as fpm``): loading and checking a scene, stepping
a simulation, its state as numpy arrays, a whole run into a folder, reading the folder back;
the README's example; and the kernel sets that simulations share."""
import os
import re
from pathlib import Path

import numpy as np
import pytest

import taichi_fpm as fpm
from taichi_fpm.constants import FLUID, WALL

ROOT = Path(__file__).resolve().parents[1]
DAM = ROOT / "scenes" / "dam_break_2d.yaml"
TANK = ROOT / "scenes" / "hydrostatic_tank.yaml"
COARSE = {"discretisation.dx": 0.0146, "output.resolution": [320, 240]}


def test_load_scene_takes_overrides_as_a_mapping_or_as_set_strings():
    a = fpm.load_scene(DAM, {"discretisation.dx": 0.0146, "output.stills": [0.1, 0.2],
                             "free_surface": {"beta": 0.95}})
    b = fpm.load_scene(DAM, ["discretisation.dx=0.0146", "output.stills=[0.1, 0.2]",
                             "free_surface={beta: 0.95}"])
    assert a == b and a.discretisation.dx == 0.0146 and a.output.stills == [0.1, 0.2]
    assert a.free_surface.beta == 0.95 and isinstance(a, fpm.Scene)
    with pytest.raises(fpm.SceneError, match=r"dam_break_2d.yaml: discretisation.dx: must be "
                                             r"positive"):
        fpm.load_scene(DAM, {"discretisation.dx": -1})


def test_check_reports_the_particles_and_their_neighbours():
    scene = fpm.load_scene(TANK, {"discretisation.dx": 0.02})
    r = fpm.check(scene)
    assert r.counts == {"fluid": 200, "wall": 51, "dummy": 177, "escaped": 0, "merged": 0}
    # an interior lattice particle sees the 25 points (i, j) with i^2 + j^2 < 9 (itself
    # included); next to walls more (wall rows at dx/2, dummies); every one enough for a
    # quadratic fit (12 points)
    assert np.bincount(r.neighbours_fluid).argmax() == 25
    assert r.neighbours_fluid.min() >= 12 and r.neighbours_fluid.max() <= r.capacity
    assert r.capacity == 54 and r.first_dt == pytest.approx(1e-3)
    assert any("neighbours per particle" in line for line in r.lines(scene))


@pytest.fixture(scope="module")
def stepped():
    scene = fpm.load_scene(DAM, COARSE)
    sim = fpm.Simulation(scene, log=lambda m: None)
    infos = [sim.step() for _ in range(3)]
    last = sim.run(until=0.05)
    return scene, sim, infos, last


def test_a_simulation_steps_and_runs_to_a_time(stepped):
    scene, sim, infos, last = stepped
    assert [i.step for i in infos] == [1, 2, 3] and all(i.ppe.converged for i in infos)
    assert 0.05 <= sim.t < 0.05 + sim.dt + 1e-12 and last.step == sim.step_count > 3
    assert isinstance(last, fpm.StepInfo) and last.t == sim.t


def test_the_state_is_numpy_arrays_by_name(stepped):
    scene, sim, _, _ = stepped
    st = sim.state()
    n = sim.particles.n
    assert st.x.shape == (n, 2) and st.v.shape == (n, 2) and st.p.shape == (n,)
    assert st["x"] is st.x and set(st) >= {"x", "v", "p", "kind", "id", "surface"}
    assert st.t == sim.t and st.step == sim.step_count
    assert st.fluid.sum() == sim.counts()["fluid"] and (st.kind == WALL).any()
    assert 0 < st.surface[st.fluid].sum() < st.fluid.sum()
    # in the solver's cell order; by_id gives back the initial order of the particles
    s = st.by_id()
    assert np.array_equal(s.id, np.arange(n)) and np.array_equal(s.kind, sim.particles.kind)
    assert s.t == st.t and np.array_equal(s.x[s.id.argsort()], s.x)


def test_run_writes_a_folder_that_open_run_reads_back(stepped, tmp_path):
    """fpm.run gives the run folder the CLI writes, and its final state is the stepped
    simulation's state at the same step, bit for bit (another kernel set, the same bits)."""
    scene, sim, _, _ = stepped
    scene = fpm.load_scene(DAM, dict(COARSE, **{"output.fields": ["npz"],
                                                "output.checkpoint_interval": 0}))
    run = fpm.run(scene, out=tmp_path / "db", end_time=0.05, video=False)
    assert isinstance(run, fpm.RunFolder) and run.ok and run.status == "finished"
    assert run.summary["steps"] == sim.step_count == len(run.steps["t"])
    assert np.all(np.diff(run.probes["t"]) > 0) and run.probes["t"][0] == 0.0
    assert np.allclose(run.frames, [0.0, 1 / 30], atol=2e-3)    # frames every 1/30 s to 0.05 s
    f0 = run.frame(0)
    assert isinstance(f0, fpm.State) and np.array_equal(f0.by_id().x, sim.particles.x)
    end = run.final_state()
    now = sim.state()
    assert end.step == now.step and end.t == now.t
    for k in ("x", "v", "p", "kind", "id", "surface"):
        assert np.array_equal(end.by_id()[k], now.by_id()[k]), k
    assert fpm.open_run(tmp_path / "db").summary == run.summary
    with pytest.raises(IndexError):
        run.frame(2)


def test_open_run_refuses_a_folder_without_a_run(tmp_path):
    from taichi_fpm.runs.folder import RunFolderError
    with pytest.raises(RunFolderError, match="not a run folder"):
        fpm.open_run(tmp_path)


def test_a_reused_kernel_set_gives_the_bits_of_a_fresh_one():
    """Kernel sets are handed from one simulation to the next: the later one must not see
    anything of the earlier (here a swayed tank, whose body fields move the walls)."""
    scene = fpm.load_scene(TANK, {"discretisation.dx": 0.02})
    swayed = fpm.load_scene(TANK, {"discretisation.dx": 0.02, "motions": [
        {"moves": "tank", "type": "sway", "amplitude": 0.02, "period": 0.5}]})

    def run(sc, steps):
        sim = fpm.Simulation(sc, log=lambda m: None)
        for _ in range(steps):
            sim.step()
        return sim.state().by_id(), sim.kernels

    a, ka = run(scene, 15)
    del ka
    run(swayed, 15)
    b, kb = run(scene, 15)
    c, kc = run(scene, 15)
    assert kb is kc                               # the set was handed on, not rebuilt
    for k in ("x", "v", "p", "surface"):
        assert np.array_equal(a[k], b[k]) and np.array_equal(b[k], c[k]), k


def test_two_live_simulations_do_not_share_their_fields():
    scene = fpm.load_scene(TANK, {"discretisation.dx": 0.02})
    a = fpm.Simulation(scene, log=lambda m: None)
    b = fpm.Simulation(fpm.load_scene(TANK, {"discretisation.dx": 0.02,
                                             "gravity": [0.0, -20.0]}), log=lambda m: None)
    assert a.kernels is not b.kernels
    for _ in range(5):
        a.step()
        b.step()
    pa, pb = a.state().by_id().p, b.state().by_id().p
    a.close()
    with pytest.raises(fpm.SimulationError, match="closed"):
        a.step()
    ref = fpm.Simulation(scene, log=lambda m: None)     # takes a's set: no third one
    assert ref.kernels is a.kernels
    for _ in range(5):
        ref.step()
    assert np.array_equal(pa, ref.state().by_id().p) and not np.array_equal(pa, pb)


def readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- tested by tests/test_api.py -->\n```python\n(.*?)```", text, re.S)
    assert m, "README.md lost its tested example"
    return m.group(1)


def test_the_readme_example_runs(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    os.symlink(ROOT / "scenes", tmp_path / "scenes")
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(readme_example(), "README.md", "exec"), namespace)
    png = tmp_path / "dam_break_pressure.png"
    assert png.stat().st_size > 10_000                 # a figure, not an empty file
    st = namespace["state"]
    assert st.t >= 0.1 and st.fluid.sum() == 200
