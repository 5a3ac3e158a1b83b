"""Compare two sets of run folders bit for bit, for a change that must not move the numerics
(a refactor): each subfolder of A against the one of the same name in B, by final_state.npz,
fields/*.npz, steps.jsonl (wall times aside) and probes.csv (--skip-pressure-probes leaves
the p_k columns out).  Exit 1 if any differs.

    benchmarks/reference_runs.sh . /tmp/before      # on the old commit
    benchmarks/reference_runs.sh . /tmp/after       # on the new one
    python benchmarks/compare_runs.py /tmp/before /tmp/after
"""
import json, sys
from pathlib import Path
import numpy as np

def steps(p):
    out = []
    for s in (p / "steps.jsonl").read_text().splitlines():
        r = json.loads(s); r.pop("wall_s", None); out.append(r)
    return out

def probes(p, skip_p):
    lines = (p / "probes.csv").read_text().splitlines()
    hdr = lines[0].split(",")
    keep = [i for i, h in enumerate(hdr) if not (skip_p and h.startswith("p_"))]
    return [[ln.split(",")[i] for i in keep] for ln in lines]

def npz_equal(a, b):
    with np.load(a) as x, np.load(b) as y:
        return sorted(x.files) == sorted(y.files) and all(np.array_equal(x[k], y[k]) for k in x.files)

A, B = Path(sys.argv[1]), Path(sys.argv[2])
skip_p = "--skip-pressure-probes" in sys.argv
bad = 0
for run in sorted(d.name for d in A.iterdir() if d.is_dir()):
    a, b = A / run, B / run
    res = {}
    res["final_state"] = npz_equal(a / "final_state.npz", b / "final_state.npz")
    res["steps"] = steps(a) == steps(b)
    res["probes"] = probes(a, skip_p) == probes(b, skip_p)
    fa = sorted(p.name for p in (a / "fields").glob("*.npz"))
    res["fields"] = fa == sorted(p.name for p in (b / "fields").glob("*.npz")) and all(
        npz_equal(a / "fields" / n, b / "fields" / n) for n in fa)
    ok = all(res.values())
    bad += not ok
    print(f"{run:12s} {'EQUAL' if ok else 'DIFFERENT'}  " + " ".join(f"{k}={'ok' if v else 'DIFF'}" for k, v in res.items())
          + f"  ({len(steps(a))} steps, {len(fa)} frames)")
sys.exit(1 if bad else 0)
