"""The sweep command's pieces: range parsing and what it reads from a run folder."""
import json

import numpy as np
import pytest

from taichi_fpm.probes import ProbeWriter
from taichi_fpm.scene import load_scene
from taichi_fpm.sweep import SweepError, parse_range, summarise


def test_parse_range():
    assert parse_range("a.b=0.1:0.6:6") == ("a.b", pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    assert parse_range("motions[0].height_ratio=0.2,0.25") == ("motions[0].height_ratio",
                                                               [0.2, 0.25])
    for bad in ("a.b", "a=1:2", "a=1:2:0", "a=x,y"):
        with pytest.raises(SweepError):
            parse_range(bad)


def test_summarise_reads_runup_and_crest(tmp_path):
    scene = load_scene("scenes/solitary_wave.yaml")
    t = np.linspace(0, 3, 301)
    runup = 0.15 + 0.09 * np.exp(-((t - 2.5) / 0.1) ** 2)       # R/d = 0.6 at t = 2.5
    gauge = 0.15 + 0.045 * np.exp(-((t - 1.6) / 0.2) ** 2)      # crest H/d = 0.3 at 1.6
    with ProbeWriter(tmp_path / "probes.csv", ["gauge_1", "runup"]) as w:
        for a, b, c in zip(t, gauge, runup):
            w.write(a, gauge_1=b, runup=c)
    (tmp_path / "summary.json").write_text(json.dumps({"status": "finished", "t": 3.0}))
    s = summarise(tmp_path, scene)
    assert s["status"] == "finished"
    assert s["R_over_d"] == pytest.approx(0.6) and s["t_runup"] == pytest.approx(2.5)
    assert s["crest_1_over_d"] == pytest.approx(0.3) and s["t_crest_1"] == pytest.approx(1.6)
