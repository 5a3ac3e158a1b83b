"""The cases of tests/test_vulkan.py: small scenes that each give their results as numpy arrays
or a run folder.  The same functions give the reference (the pytest process: CPU, f64, as
conftest started it) and the result under test (a child process on Vulkan in f32):

    python tests/vulkan_cases.py OUT_DIR [CASE ...]

starts Taichi on Vulkan in f32, runs the cases (default all) into OUT_DIR/<case>/ and writes
OUT_DIR/report.json: the backend (with its device), each case's wall time, or why Vulkan could
not start ({"unavailable": reason}, exit 3).  One child process for all cases: one Taichi start
and one compilation of each kernel set (2D, 3D).

A software Vulkan device (lavapipe) runs a kernel launch in about a millisecond whatever the
particle count (a range loop with runtime bounds runs on a fixed grid of 131,072 threads,
each of which a CPU emulating them pays for; docs/method.md §8.7), so a step of ~150
launches costs ~0.25 s: the cases are sized by their number of steps, not particles.  dt_max is raised above the scenes' 1 ms where Eqs. 30-31 allow it (both backends
run the same scene).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TANK = str(ROOT / "scenes" / "hydrostatic_tank.yaml")
TANK3D = str(ROOT / "scenes" / "hydrostatic_tank_3d.yaml")
DAM = str(ROOT / "scenes" / "dam_break_2d.yaml")

#: the hydrostatic tanks: 20 steps of 5 ms (water at rest has no CFL limit; Eq. 31 allows
#: 12 ms in 2D at dx = 20 mm).  The 3D tank is test_solver_3d's (10 x 6 x 5 fluid).  The tanks
#: compare the precisions at their floor, so the solve goes below it: at the default tolerance
#: (1e-5) the tanks' errors are the solve's, not the precision's, and the speed bounds fail.
TANK_STEPS = 20
TANK_SETS = ["discretisation.dx=0.02", "time.dt_max=0.005", "solver.tolerance=1e-6"]
TANK3D_SETS = ["discretisation.dx=0.02", "container.upper=[0.2, 0.12, 0.16]",
               "fluid_blocks=[{lower: [0, 0, 0], upper: [0.2, 0.12, 0.1]}]",
               "time.dt_max=0.005", "solver.tolerance=1e-6"]
#: the coarse dam break (200 fluid): through the surge's impact on the far wall (the front
#: reaches Z = 3.89 at t = 0.265 s and the wall, Z = 4, at about 0.275 s) to 0.30 s.
#: dt_max 5 ms lets Eq. 30 set dt (1.5-5 ms): 117 steps instead of 300.  Measured on the CPU
#: in f64 to 0.45 s: front RMS dT 0.089 over the 14 stations, residual height RMS 0.046;
#: with dt_max 1 ms 0.101 and 0.049.
DAM_END = 0.30
DAM_SETS = ["discretisation.dx=0.0146", "time.dt_max=0.005"]
#: the rolled tank (a moving wall: omega x r and the centripetal term in Eqs. 8-9 and the
#: wall guard): 4 degrees, period 0.6 s, its amplitude ramped over a quarter period, about
#: the floor centre, to 0.15 s (30 steps), the first turn (4 degrees, the water at up to
#: 0.11 m/s); run through the CLI as a run folder with frames (npz fields, video, a still),
#: checkpoints, and a twin run to half the time and resumed.
ROLL_END, ROLL_HALF = 0.15, 0.075
ROLL_SETS = TANK_SETS + [
    "motions=[{moves: tank, type: roll, amplitude_deg: 4.0, period: 0.6, ramp_periods: 0.25, "
    "pivot: [0.2, 0.0]}]",
    "output.fields=[npz]", "output.fps=20", "output.checkpoint_interval=0.05",
    "output.stills=[0.15]", "output.resolution=[320,240]",
    "output.pressure_points=[[0.2, 0.05]]"]


#: particles and grid cells of the child's kernel sets: the largest case is the dam break
#: (708 particles; its grid, open top included, 16 x 57 cells)
CAPACITY = (1000, 4000)


def _precision() -> str:
    from taichi_fpm.solver import backend
    return backend.current().precision


def _scene(path, sets):
    import taichi_fpm as fpm
    return fpm.load_scene(path, list(sets) + [f"precision={_precision()}"])


def _arrays(sim, **extra) -> dict:
    """The state by id and its time ``t``, with whatever the case adds."""
    st = sim.state().by_id()
    return dict(x=st.x, v=st.v, p=st.p, kind=st.kind, id=st.id, surface=st.surface,
                t=np.float64(sim.t), **extra)


def _steps(sim, n=None, until=None, probe=None) -> dict:
    """Step ``n`` times or to ``until``: per step the max speed, PPE iterations and whether
    the solve converged (and ``probe(sim)``'s values)."""
    rec = {"times": [], "umax": [], "iterations": [], "converged": []}
    while (n is not None and len(rec["times"]) < n) or \
            (until is not None and sim.t < until - 1e-12):
        info = sim.step()
        for k, v in (("times", sim.t), ("umax", info.umax), ("iterations", info.ppe.iterations),
                     ("converged", info.ppe.converged)):
            rec[k].append(v)
        for k, v in (probe(sim) if probe else {}).items():
            rec.setdefault(k, []).append(v)
    return {k: np.asarray(v) for k, v in rec.items()}


def _tank(path, sets, out: Path) -> dict:
    import taichi_fpm as fpm
    sim = fpm.Simulation(_scene(path, sets), log=lambda m: None)
    s0 = sim.state()
    level0 = s0.x[s0.fluid, -1].max()
    rec = _steps(sim, n=TANK_STEPS)
    return _arrays(sim, level0=np.float64(level0), **rec)


def tank2d(out: Path) -> dict:
    return _tank(TANK, TANK_SETS, out)


def tank3d(out: Path) -> dict:
    return _tank(TANK3D, TANK3D_SETS, out)


def dam2d(out: Path) -> dict:
    import taichi_fpm as fpm
    from taichi_fpm.runs.probes import front_position, residual_height
    sim = fpm.Simulation(_scene(DAM, DAM_SETS), log=lambda m: None)

    def probe(s):
        st = s.state()
        return {"front": front_position(st.x, st.fluid, s.dx),
                "height": residual_height(st.x, st.fluid, s.dx)}
    first = probe(sim)
    rec = _steps(sim, until=DAM_END, probe=probe)
    for k in ("front", "height"):       # the series start at t = 0
        rec[k] = np.concatenate([[first[k]], rec[k]])
    rec["times"] = np.concatenate([[0.0], rec["times"]])
    return _arrays(sim, **rec)


def roll(out: Path, twin: bool = True) -> dict:
    """Run folder A to ROLL_END; with ``twin``, B to ROLL_HALF and resumed to ROLL_END."""
    from taichi_fpm import cli
    from taichi_fpm.solver import backend
    be = backend.current()
    base = ["run", TANK, "--arch", be.requested, "--precision", be.precision, "--quiet"]
    for s in ROLL_SETS:
        base += ["--set", s]
    runs = [("A", ["--end-time", ROLL_END, "--out", out / "A"])]
    if twin:
        runs += [("B", ["--end-time", ROLL_HALF, "--out", out / "B"]),
                 ("B resumed", ["--end-time", ROLL_END, "--resume", out / "B"])]
    codes = {}
    for name, opts in runs:
        codes[name] = cli.main(base + [str(o) for o in opts])
    with np.load(out / "A" / "final_state.npz") as z:
        st = {k: z[k] for k in z.files}
    o = np.argsort(st["id"], kind="stable")
    return dict({k: st[k][o] for k in ("x", "v", "p", "kind", "id")},
                exit_codes=np.array([codes[k] for k, _ in runs]))


CASES = {"tank2d": tank2d, "tank3d": tank3d, "dam2d": dam2d, "roll": roll}


def _write(path: Path, report: dict) -> None:
    """Whole or not at all: the test process polls for this file."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(path)


def main(argv) -> int:
    out = Path(argv[0])
    names = argv[1:] or list(CASES)
    out.mkdir(parents=True, exist_ok=True)
    report = {"cases": {}}
    from taichi_fpm.solver import backend
    try:
        be = backend.init("vulkan", "f32", announce=None)
    except backend.BackendError as e:
        report["unavailable"] = str(e.__cause__ or e)     # Taichi's words
        _write(out / "report.json", report)
        return 3
    # one kernel set per dimension for every case, as conftest does (a set compiles for its
    # field shapes: the dam break's 708 particles would not fit the tank's 428)
    from taichi_fpm.solver import pool
    pool.reserve(2, *CAPACITY)
    pool.reserve(3, *CAPACITY)
    report["backend"] = be.record()
    _write(out / "report.json", report)   # Vulkan has started
    for name in names:
        t0 = time.perf_counter()
        (out / name).mkdir(exist_ok=True)
        res = CASES[name](out / name)
        np.savez(out / name / "result.npz", **res)
        report["cases"][name] = {"wall_s": time.perf_counter() - t0}
        _write(out / "report.json", report)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))       # the package of this checkout
    sys.exit(main(sys.argv[1:]))
