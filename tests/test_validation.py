"""Validation data loaders and the dam-break / run-up error metrics (docs/method.md §7.2, §7.4)."""
import math

import numpy as np
import pytest

from taichi_fpm.cases import data, metrics, plots

L, G = 0.146, 9.81
SQ2 = math.sqrt(2 * G / L)   # T = t * SQ2
SQ1 = math.sqrt(G / L)       # tau = t * SQ1


# -- data -----------------------------------------------------------------------------------------
def test_martin_moyce_front_data():
    T, Z = data.load_martin_moyce_front()
    assert T.shape == Z.shape == (15,)
    assert (T[0], Z[0]) == (0.41, 1.11)
    assert (T[-1], Z[-1]) == (3.33, 4.11)
    assert np.all(np.diff(T) > 0) and np.all(np.diff(Z) > 0)
    assert np.count_nonzero(Z <= 4.0) == 14


def test_martin_moyce_height_data():
    tau, H = data.load_martin_moyce_height()
    assert tau.shape == H.shape == (17,)
    assert (tau[0], H[0]) == (0.56, 0.94)
    assert (tau[-1], H[-1]) == (7.40, 0.06)
    assert np.all(np.diff(tau) > 0) and np.all(np.diff(H) < 0)
    assert np.count_nonzero(tau <= 3.5) == 14


def test_chan_street_data():
    kind, e, R = data.load_chan_street()
    assert kind.shape == e.shape == R.shape == (26,)
    assert (kind[0], e[0], R[0]) == ("exp", 0.10, 0.18)
    assert (kind[-1], e[-1], R[-1]) == ("summac", 0.60, 1.59)
    k, e_exp, R_exp = data.load_chan_street("exp")
    assert e_exp.size == 21 and set(k) == {"exp"}
    assert (e_exp[-1], R_exp[-1]) == (0.65, 1.76)
    assert data.load_chan_street("summac")[1].size == 5
    with pytest.raises(ValueError):
        data.load_chan_street("nope")


def test_source_notes():
    assert "Martin" in data.source_notes("martin_moyce_front")
    assert "sqrt(g / a)" in data.source_notes("martin_moyce_height")
    assert "Chan" in data.source_notes("chan_street_1970_runup.csv")


def test_su_mirie():
    assert data.su_mirie_runup(0.0) == 0.0
    assert data.su_mirie_runup(0.25) == pytest.approx(0.5 + 0.03125 + 0.01171875)
    assert data.su_mirie_runup(0.1) == pytest.approx(0.20575)
    assert data.su_mirie_runup(1.0) == pytest.approx(3.25)
    np.testing.assert_allclose(data.su_mirie_runup([0.1, 0.5]), [0.20575, 1.21875])


# -- front ----------------------------------------------------------------------------------------
def _front_curve(delay=0.0, stop_Z=None, n=6000):
    """Front x(t) (m) following the Martin & Moyce curve, delayed by `delay` in T."""
    Te, Ze = data.load_martin_moyce_front()
    Tk = np.concatenate([[0.0], Te, [Te[-1] + 1.0]])
    Zk = np.concatenate([[1.0], Ze, [Ze[-1] + 0.5]])
    t = np.linspace(0.0, 4.0 / SQ2, n)
    Z = np.interp(t * SQ2 - delay, Tk, Zk)
    if stop_Z is not None:
        Z = np.minimum(Z, stop_Z)
    return t, Z * L


def test_front_errors_exact():
    t, x = _front_curve()
    fe = metrics.front_errors(t, x, L, G)
    assert fe.table.shape == (15, 4)
    assert fe.reached.all() and fe.complete
    np.testing.assert_allclose(fe.dT, 0.0, atol=1e-3)
    assert fe.rms < 1e-3
    assert fe.used.sum() == 14 and not fe.used[-1]


def test_front_errors_delay():
    t, x = _front_curve(delay=0.1)
    fe = metrics.front_errors(t, x, L, G)
    np.testing.assert_allclose(fe.dT, 0.1, atol=1e-3)
    assert fe.rms == pytest.approx(0.1, abs=1e-3)
    assert "RMS" in fe.format()


def test_front_errors_interpolates_between_samples():
    # Z rises linearly from 1 to 5 over T in [0, 4]; sampled coarsely (every 0.5 in T)
    T = np.arange(0.0, 4.01, 0.5)
    fe = metrics.front_errors(T / SQ2, (1.0 + T) * L, L, G)
    np.testing.assert_allclose(fe.T_sim, fe.Z - 1.0, atol=1e-12)


def test_front_never_reaches():
    t, x = _front_curve(stop_Z=3.5)
    fe = metrics.front_errors(t, x, L, G)
    np.testing.assert_array_equal(fe.missing, [3.67, 3.89])
    assert not fe.complete
    assert np.isnan(fe.T_sim[-3:]).all() and np.isnan(fe.dT[-3:]).all()
    assert not fe.reached[-3:].any() and fe.reached[:-3].all()
    assert math.isnan(fe.rms)
    assert fe.rms_available < 1e-3
    assert "NOT REACHED" in fe.format()


def test_front_nan_samples_do_not_reach():
    t, x = _front_curve()
    x = x.copy()
    x[len(x) // 2:] = np.nan  # water lost half way
    fe = metrics.front_errors(t, x, L, G)
    assert not fe.complete and fe.reached[0]


def test_front_wall_offset():
    t, x = _front_curve(delay=0.1)
    fe = metrics.front_errors(t, x + 0.05, L, G, wall_x=0.05)
    np.testing.assert_allclose(fe.dT, 0.1, atol=1e-3)


def test_front_bad_input():
    with pytest.raises(ValueError):
        metrics.front_errors([0.0, 1.0], [0.1], L, G)
    with pytest.raises(ValueError):
        metrics.front_errors([1.0, 0.0], [0.1, 0.2], L, G)


# -- height ---------------------------------------------------------------------------------------
def _height_curve(delay=0.0, tau_end=6.0, n=4000):
    tau_e, He = data.load_martin_moyce_height()
    tk = np.concatenate([[0.0], tau_e])
    Hk = np.concatenate([[1.0], He])
    t = np.linspace(0.0, tau_end / SQ1, n)
    H = np.interp(t * SQ1 - delay, tk, Hk)
    return t, H * 2 * L


def test_height_errors_exact():
    t, h = _height_curve()
    he = metrics.height_errors(t, h, L, G)
    assert he.table.shape == (17, 4)
    assert he.used.sum() == 14 and he.complete
    np.testing.assert_allclose(he.dH[he.used], 0.0, atol=1e-4)
    assert he.rms < 1e-4


def test_height_errors_offset_and_delay():
    t, h = _height_curve()
    he = metrics.height_errors(t, h + 0.02 * 2 * L, L, G)   # H raised by 0.02
    np.testing.assert_allclose(he.dH[he.used], 0.02, atol=1e-4)
    assert he.rms == pytest.approx(0.02, abs=1e-4)
    t, h = _height_curve(delay=0.1)
    he = metrics.height_errors(t, h, L, G)
    assert np.all(he.dH[he.used] > 0)  # later collapse: higher column at the data tau


def test_height_errors_short_run():
    t, h = _height_curve(tau_end=3.0)
    he = metrics.height_errors(t, h, L, G)
    np.testing.assert_array_equal(he.missing, [3.06, 3.44])
    assert math.isnan(he.rms) and he.rms_available < 1e-4
    assert "NOT COVERED" in he.format()


# -- run-up ---------------------------------------------------------------------------------------
def test_runup_errors():
    e = np.array([0.1, 0.3, 0.6, 0.2])
    r = metrics.runup_errors(e, data.su_mirie_runup(e))
    np.testing.assert_allclose(r.d_su_mirie, 0.0, atol=1e-15)
    assert r.rms_su_mirie == 0.0
    assert r.cs_e.min() >= 0.1 and r.cs_e.max() <= 0.6 and r.cs_e.size == 19
    r2 = metrics.runup_errors(e, data.su_mirie_runup(e) + 0.05)
    assert r2.rms_su_mirie == pytest.approx(0.05)
    assert math.isfinite(r2.rms_chan_street)


# -- plot -----------------------------------------------------------------------------------------
def test_plot_dam_break(tmp_path):
    pytest.importorskip("matplotlib")
    t, x = _front_curve(delay=0.1, n=500)
    th, h = _height_curve(n=500)
    # one time axis for both series
    h = np.interp(t, th, h)
    out = plots.plot_dam_break(t, x, h, L, G, tmp_path / "sub" / "dam.png", title="test")
    data = open(out, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    out2 = plots.plot_dam_break(t, None, h, L, G, tmp_path / "h_only.png")
    assert open(out2, "rb").read()[:4] == b"\x89PNG"


def test_crest_speed_of_a_sampled_noisy_solitary_wave():
    """A KdV solitary wave H sech^2(k (x - c t)) (H/d = 0.35, as the paper's sweep) at the
    scene's three gauges, sampled every 4 ms with a random phase and 0.1 mm of noise (the
    paper-resolution run's gauge scatter about a smooth crest is 0.08 mm).  The top-10 % fit
    recovers c to 0.5 % in every draw (worst of 50 measured 0.20 %); the largest sample alone
    was off by up to 5.9 %, since the noise moves it over the flat crest."""
    rng = np.random.default_rng(1)
    H, d, g = 0.0525, 0.15, 9.81
    c, k = math.sqrt(g * (H + d)), math.sqrt(3 * H / (4 * d ** 3))
    worst = 0.0
    for _ in range(50):
        t = np.arange(0.0, 2.5, 0.004) + rng.uniform(0.0, 0.004)
        gauges = {x: d + H / np.cosh(k * (x - c * t + 0.5)) ** 2 + rng.normal(0, 1e-4, t.size)
                  for x in (0.8, 1.0, 1.2)}
        worst = max(worst, abs(metrics.crest_speed(t, gauges, still=d) / c - 1))
    assert worst < 0.005, worst
    # the still level defaults to each series' first sample; NaN gaps end the crest window
    y = d + H / np.cosh(k * (1.0 - c * t + 0.5)) ** 2
    y[:10] = np.nan
    assert metrics.crest_time(t, y, d) == pytest.approx((1.5) / c, abs=1e-3)
    assert metrics.crest_speed(t, {1.0: y}) != metrics.crest_speed(t, {1.0: y})    # one gauge: NaN
    clean = {x: d + H / np.cosh(k * (x - c * t + 0.5)) ** 2 for x in (0.8, 1.0, 1.2)}
    assert metrics.crest_speed(t, clean) == pytest.approx(c, rel=0.005)       # still = first sample
    clean[1.4] = np.full(t.size, np.nan)                                 # a dry gauge: left out
    assert metrics.crest_speed(t, clean) == pytest.approx(c, rel=0.005)


def test_slosh_extrema_find_each_wall_in_turn():
    """A damped cosine centroid, sampled at 300 Hz with 0.01 mm noise (the coarse 3D run's
    scatter about a smooth fit: 0.012 mm): every extremum after 0.3 s is found, alternating
    right / left, within 10 ms of its time -- the noise alone moves the largest sample near
    the flat top by up to sqrt(2 * 3 sigma / |x''|) = 10 ms at the last, weakest one (the
    paper states its times to 0.1 s); none within the window of the record's ends."""
    from taichi_fpm.cases.metrics import slosh_extrema
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.5, 1.0 / 300.0)
    T, t1 = 1.15, 0.55
    x = 0.28 + 0.04 * np.exp(-0.3 * t) * np.cos(2 * np.pi * (t - t1) / T)
    x += 1e-5 * rng.standard_normal(t.size)
    ext = slosh_extrema(t, x)
    assert [e[2] for e in ext] == ["right", "left", "right", "left"]
    # the damping moves a damped cosine's extrema earlier by atan(0.3 / w) / w = 10 ms
    w = 2 * np.pi / T
    exact = t1 + T / 2 * np.arange(4) - np.arctan(0.3 / w) / w
    assert np.allclose([e[0] for e in ext], exact, atol=0.01)
    assert slosh_extrema(t[t < 0.62], x[t < 0.62]) == []     # 0.55 is within 0.15 s of the end
    assert slosh_extrema(t, np.full(t.size, 0.3)) == []      # still water: no extremum
    assert slosh_extrema(t, np.full(t.size, np.nan)) == []   # no centroid at all
    square = np.where((t % 1.0) < 0.5, 0.2, 0.3)            # plateaus of 0.5 s > 2 windows
    sides = [e[2] for e in slosh_extrema(t, square)]
    assert sides and all(a != b for a, b in zip(sides, sides[1:]))


# -- Lobovsky et al. (2014) wall pressure ---------------------------------------------------------
def test_lobovsky_data():
    d = data.load_lobovsky()
    assert sorted(d) == [1, 3, 4]
    assert [d[s][0] for s in (1, 3, 4)] == [0.003, 0.03, 0.08]
    assert [d[s][1].size for s in (1, 3, 4)] == [61, 119, 58]
    for z, t, p in d.values():
        assert t.shape == p.shape and np.all(np.diff(t) >= 0)
        assert t[0] < 0.1 and t[-1] > 6.9
    assert d[1][2].max() == 2.843 and d[3][2].max() == 1.518 and d[4][2].max() == 0.827
    notes = data.source_notes("lobovsky")
    assert "Lobovsky" in notes and "sqrt(g / H)" in notes


def test_arrival_time_of_a_ramp_and_a_step():
    t = np.arange(0.0, 3.0, 0.013)
    ramp = np.clip(t - 1.0, 0.0, None)                    # p = t - 1 after t = 1
    assert metrics.arrival_time(t, ramp) == pytest.approx(1.1, abs=1e-12)
    assert metrics.arrival_time(t, ramp, threshold=0.5) == pytest.approx(1.5, abs=1e-12)
    t = np.arange(0.0, 3.0, 0.01)
    step = np.where(t >= 1.0 - 1e-9, 1.0, 0.0)            # samples 0.99 -> 0, 1.00 -> 1
    assert metrics.arrival_time(t, step) == pytest.approx(0.99 + 0.1 * 0.01, abs=1e-12)
    wet = np.where(t < 1.0 - 1e-9, np.nan, 0.8)           # NaN (dry) until wet at 0.8
    assert metrics.arrival_time(t, wet) == pytest.approx(1.0)
    assert math.isnan(metrics.arrival_time(t, 0.05 * np.ones_like(t)))
    # a repeated time on the rise (a digitised vertical stroke) gives that time
    assert metrics.arrival_time([0.0, 1.0, 1.0, 2.0], [0.0, 0.05, 0.9, 1.0]) == 1.0


def test_first_peak_in_the_window_after_arrival():
    t = np.linspace(0.0, 4.0, 4001)
    p = (0.5 * (t > 1.0) + 1.5 * np.exp(-((t - 1.2) / 0.02) ** 2)
         + 3.0 * np.exp(-((t - 2.0) / 0.02) ** 2))
    ta = metrics.arrival_time(t, p)
    tp, pp, i = metrics.first_peak(t, p, ta, window=0.5)
    assert tp == pytest.approx(1.2) and pp == pytest.approx(2.0) and p[i] == pp
    tp, pp, _ = metrics.first_peak(t, p, ta, window=1.5)     # the later, larger peak
    assert tp == pytest.approx(2.0) and pp == pytest.approx(3.5)
    ex = np.abs(t - 1.2) < 0.1                                 # leave the first peak out
    assert metrics.first_peak(t, p, ta, 0.5, exclude=ex)[1] == pytest.approx(0.5, abs=1e-6)
    assert metrics.first_peak(t, p, float("nan"))[2] == -1


def test_time_mean_of_a_plateau_and_of_an_uneven_curve():
    t = np.linspace(0.0, 6.0, 601)
    assert metrics.time_mean(t, np.full(t.size, 0.55), 3.2, 5.0) == pytest.approx(0.55)
    assert metrics.time_mean(t, t, 3.2, 5.0) == pytest.approx(4.1)       # linear: the midpoint
    # unevenly sampled: the time mean, not the sample mean (samples crowd where p = 1)
    tu = np.array([0.0, 3.0, 3.3, 3.31, 3.32, 3.33, 4.0, 6.0])
    assert metrics.time_mean(tu, np.ones(tu.size), 3.2, 5.0) == pytest.approx(1.0)
    pu = np.where(tu <= 3.33, 2.0, 0.0)                    # 2 to 3.33, then a ramp to 0 at 4
    exact = (2.0 * (3.33 - 3.2) + 0.5 * 2.0 * (4.0 - 3.33)) / 1.8
    assert metrics.time_mean(tu, pu, 3.2, 5.0) == pytest.approx(exact)
    p = np.full(t.size, 0.55)
    p[380:390] = np.nan                                    # a gap is bridged
    assert metrics.time_mean(t, p, 3.2, 5.0) == pytest.approx(0.55)
    assert math.isnan(metrics.time_mean(t[t < 4.9], p[t < 4.9], 3.2, 5.0))   # ends too soon


def test_spikiness_counts_single_sample_spikes_not_steps():
    t = np.arange(0.0, 1.0, 0.01)
    p = np.where(t >= 0.3, 0.5, 0.0)                       # a step: no spike, one jump of 0.5
    s = metrics.spikiness(t, p)
    assert (s.spikes_up, s.spikes_down) == (0, 0) and math.isnan(s.max_spike)
    assert s.max_jump == 0.5 and s.t_max_jump == pytest.approx(0.3) and s.samples == 100
    assert s.median_jump == 0.0
    assert metrics.spikiness(t, np.sin(t), t_from=0.505).samples == 50   # from t = 0.5 on
    saw = np.where(np.arange(t.size) % 2, 0.6, 0.4)     # noise: every step 0.2, no lone spike
    assert metrics.spikiness(t, saw).median_jump == pytest.approx(0.2)
    p[50] = 1.6                                            # 3.2x its neighbours' mean: a spike
    p[60] = 1.4                                            # 2.8x: not one
    p[70] = -0.6                                           # below -mean: a spike down
    p[10] = 0.25                                           # before the water: 0.25 > 2 x floor
    p[20] = 0.15                                           # 0.15 < 2 x floor (0.1): not one
    s = metrics.spikiness(t, p)
    assert (s.spikes_up, s.spikes_down) == (2, 1)
    assert s.max_spike == 1.6 and s.t_max_spike == pytest.approx(0.5)
    assert s.max_jump == pytest.approx(1.1)
    mask = metrics.single_sample_spikes(p)     # not 69 or 71, whose neighbours' mean is ~0
    np.testing.assert_array_equal(np.flatnonzero(mask), [10, 50, 70])
    q = p.copy()
    q[49] = np.nan                                         # a NaN neighbour: not judged
    assert not metrics.single_sample_spikes(q)[50]
    assert metrics.spikiness(t[:1], p[:1]).spikes_up == 0


def test_lobovsky_scene_parses_with_probes_at_the_sensors():
    """The shipped scene (parsed only, no simulation): the experiment's tank and column, the
    three probes on the right wall's face at the sensors' heights, to t* = 6."""
    from pathlib import Path
    from taichi_fpm.cases.validate import lobovsky_sensors
    from taichi_fpm.scene import load_scene
    s = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "lobovsky_2014.yaml")
    assert s.dimension == 2 and s.container.open_top and s.container.upper[1] >= 0.9
    assert s.container.lower == (0.0, 0.0) and s.container.upper[0] == data.LOBOVSKY_TANK
    (b,) = s.fluid_blocks
    assert b.lower == (0.0, 0.0) and b.upper == (data.LOBOVSKY_L, data.LOBOVSKY_H)
    assert s.output.pressure_points == [(1.61, 0.003), (1.61, 0.03), (1.61, 0.08)]
    assert lobovsky_sensors(s) == {0: (1, 0.003), 1: (3, 0.03), 2: (4, 0.08)}
    assert s.time.end * math.sqrt(9.81 / 0.3) == pytest.approx(6.0, abs=0.01)
    assert s.discretisation.dx == 0.005
    moved = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "lobovsky_2014.yaml",
                       ["output.pressure_points=[[1.6, 0.003], [1.61, 0.031]]"])
    assert lobovsky_sensors(moved) == {}                    # off the wall, off the height
    assert lobovsky_sensors(load_scene(Path(__file__).resolve().parents[1] / "scenes"
                                       / "dam_break_2d.yaml")) == {}


def test_validate_wall_pressure_on_the_experiment_itself(tmp_path, capsys):
    """The experiment's own curves as the 'simulation' (sampled at 1000/s): every error 0 to
    the sampling, no spike; a spike put on sensor 3's peak is reported as one."""
    from pathlib import Path
    from taichi_fpm.cases.validate import validate
    from taichi_fpm.scene import load_scene
    s = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "lobovsky_2014.yaml")
    rgh = 1000.0 * 9.81 * 0.3
    t = np.arange(0.0, 1.05, 0.001)
    ts = t * math.sqrt(9.81 / 0.3)
    exp = data.load_lobovsky()
    pr = {"t": t}
    for k, sensor in enumerate((1, 3, 4)):
        _, te, pe = exp[sensor]
        pr[f"p_{k}"] = np.interp(ts, te, pe) * rgh
    validate(s, pr, tmp_path)
    text = capsys.readouterr().out
    assert "Lobovsky" in text and text.count("diff +0.0") + text.count("diff -0.0") >= 7
    assert (tmp_path / "validation.png").read_bytes()[:4] == b"\x89PNG"
    i = int(np.argmin(np.abs(ts - 2.774)))
    pr["p_1"][i] = 5.0 * rgh
    validate(s, pr, tmp_path)
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("3 ")][0]
    assert "1/0" in line and "yes" in line and "5.000" in line


def test_validate_reports_the_point_cloud_from_the_steps(tmp_path, capsys):
    """With a steps.jsonl beside the probes, validate says how many steps had fallbacks and
    penetration corrections, how many rows were left ill posed, and where the fastest fluid
    was; a step file of an older run (no ``ill_posed_left``) reads as none left."""
    import json
    from pathlib import Path
    from taichi_fpm.cases.validate import validate
    from taichi_fpm.scene import load_scene
    s = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "lobovsky_2014.yaml")
    t = np.arange(0.0, 1.05, 0.001)
    pr = {"t": t, **{f"p_{k}": np.zeros_like(t) for k in range(3)}}
    steps = [dict(step=1, t=0.001, umax=0.5, fallback=0, penetration=1, ill_posed_left=0),
             dict(step=2, t=0.002, umax=3.25, fallback=4, penetration=0, ill_posed_left=2),
             dict(step=3, t=0.003, umax=1.0, fallback=2, penetration=0)]
    (tmp_path / "steps.jsonl").write_text("".join(json.dumps(r) + "\n" for r in steps))
    validate(s, pr, tmp_path)
    text = capsys.readouterr().out
    assert "3 steps: 66.7 % with a fallback stencil, 33.3 % with a penetration correction" in text
    assert "mean fallbacks per step 2.00" in text
    assert "after the merges (extrapolated, docs/method.md §1.12): 1 steps, 2 rows in all" in text
    assert "fastest fluid 3.25 m/s at t = 0.0020 s (step 2)" in text


def test_sloshing_validate_reports_each_periods_largest_step(tmp_path, capsys):
    """The period peaks of the probe samples, and of p_0_max (every step): an impact of one
    step between two samples shows only in the second."""
    from pathlib import Path
    from taichi_fpm.cases.validate import _validate_sloshing
    from taichi_fpm.scene import load_scene
    s = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "sloshing_model_b.yaml")
    t = np.arange(0, 601) / 300.0                 # two whole periods of 1 s
    p = 1000.0 + 100.0 * np.sin(2 * np.pi * t)
    peak = p + np.where(np.abs(t - 1.5) < 1e-3, 25000.0, 0.0)   # a burst between samples
    _validate_sloshing(s, {"t": t, "p_0": p, "p_0_mean": p, "p_0_max": peak}, tmp_path)
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("period")]
    assert len(lines) == 2
    assert "every step:    1100.0 Pa" in lines[0]
    assert "every step:   26000.0 Pa (the row at t = 1.500 s)" in lines[1], lines[1]
