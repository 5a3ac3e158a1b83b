"""Prescribed rigid motions (taichi_fpm.motion): piston wave-maker (Eqs. 33-36), sway, roll,
recorded tables, the make_motion factory. numpy only."""
import math

import numpy as np
import pytest

from taichi_fpm.motions import (PistonSolitary, Roll, Rotation, Sway, Table, Translation,
                               make_motion)

D = 0.15                                   # the paper's depth, m
RATIOS = [0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6]


def eq34(H, d):
    return 2.0 * d * math.sqrt(4.0 * H / (3.0 * d))


def eq35(H, d, g=9.81):
    C = math.sqrt(g * (H + d))
    return 2.0 / C * math.sqrt(4.0 * d ** 3 / (3.0 * H)) * (3.8 + H / d)


def eq36_residual(zeta, t, H, d, g=9.81):
    """zeta - RHS of Eq. 36, written as printed (S, T from Eqs. 34, 35)."""
    C = math.sqrt(g * (H + d))
    S, T = eq34(H, d), eq35(H, d, g)
    arg = math.sqrt(3.0 * H / (4.0 * d ** 3)) * (C * (t - T / 2) - (zeta - S / 2))
    return zeta - math.sqrt(4.0 * H / (3.0 * d)) * d * (1.0 + np.tanh(arg))


def raw_zeta(p, t):
    """Eq. 36's zeta recovered from the implemented displacement (undo the tail removal)."""
    z = p.displacement(t)[..., p.axis]
    return z / p.scale + p.zeta0 if p.tail == "subtract" else z


# -- piston: Eqs. 33-36 -------------------------------------------------------------------------
@pytest.mark.parametrize("ratio", RATIOS)
def test_piston_stroke_period_speed_eqs_34_35(ratio):
    H = ratio * D
    p = PistonSolitary(H, D)
    assert p.S == pytest.approx(eq34(H, D), rel=1e-14)
    assert p.T == pytest.approx(eq35(H, D), rel=1e-14)
    assert p.C == pytest.approx(math.sqrt(9.81 * (H + D)), rel=1e-14)
    # Eq. 34 is the difference of Eq. 33's limits: xi(+-inf) = +-S/2
    assert p.zeta36(1e3) - p.zeta36(-1e3) == pytest.approx(p.S, rel=1e-14)


@pytest.mark.parametrize("tail", ["subtract", "keep"])
@pytest.mark.parametrize("ratio", [0.1, 0.3, 0.6])
def test_piston_trajectory_satisfies_eq36(ratio, tail):
    H = ratio * D
    p = PistonSolitary(H, D, tail=tail)
    t = np.linspace(0.0, p.T, 2001)
    zeta = raw_zeta(p, t)
    res = eq36_residual(zeta, t, H, D)
    assert np.abs(res).max() <= 1e-12 * p.S
    # ... and Eq. 33 (the unshifted form) with xi = zeta - S/2 at tau = t - T/2
    k = math.sqrt(3 * H / (4 * D ** 3))
    xi, tau = zeta - p.S / 2, t - p.T / 2
    res33 = xi - math.sqrt(4 * H / (3 * D)) * D * np.tanh(k * (p.C * tau - xi))
    assert np.abs(res33).max() <= 1e-12 * p.S
    # the paddle is half-way at T/2 (the truncation point of Eq. 35)
    assert p.displacement(p.T / 2)[0] == pytest.approx(p.S / 2, rel=1e-12)


@pytest.mark.parametrize("ratio", RATIOS)
def test_piston_starts_at_rest_at_zero_and_ends_at_stroke(ratio):
    """Start-at-rest convention: Eq. 36 itself gives zeta(0) = zeta0 ~ 5e-4 S (the tanh tail),
    and zeta(T) = S - zeta0; tail="subtract" maps [zeta0, S - zeta0] linearly onto [0, S]."""
    H = ratio * D
    p = PistonSolitary(H, D)
    tail = 0.5 * (1.0 + math.tanh(-3.8))                 # ~5.0e-4
    assert p.zeta0 / p.S == pytest.approx(tail, rel=0.01)
    assert p.zeta36(p.T) == pytest.approx(p.S - p.zeta0, rel=1e-13)
    assert p.scale == pytest.approx(p.S / (p.S - 2 * p.zeta0), rel=1e-15)
    assert p.displacement(0.0)[0] == 0.0
    assert p.displacement(p.T)[0] == pytest.approx(p.S, rel=1e-13)
    for t in (-1.0, -1e-9):
        np.testing.assert_array_equal(p.displacement(t), [0.0, 0.0])
        np.testing.assert_array_equal(p.velocity(t), [0.0, 0.0])
        np.testing.assert_array_equal(p.acceleration(t), [0.0, 0.0])
    for t in (p.T + 1e-9, p.T + 5.0):
        assert p.displacement(t)[0] == pytest.approx(p.S, rel=1e-13)
        assert p.velocity(t)[0] == 0.0 and p.acceleration(t)[0] == 0.0
    # the velocity at the start is small but not zero (inherent in the paper's truncation)
    # (Goring's law at k u ~ -3.8: v0 / v_peak = (1 + eps) s / (1 + eps s), s = sech^2 3.8)
    v0 = p.velocity(0.0)[0] / p.peak_velocity
    s = 1.0 / math.cosh(3.8) ** 2
    assert v0 == pytest.approx((1 + ratio) * s / (1 + ratio * s), rel=0.01)
    assert 2e-3 < v0 < 4e-3
    # tail="keep": exactly Eq. 36, at rest at its end values (continuous)
    q = PistonSolitary(H, D, tail="keep")
    assert q.scale == 1.0
    assert q.displacement(-1.0)[0] == q.displacement(0.0)[0] == pytest.approx(q.zeta0, rel=1e-14)
    assert q.displacement(q.T + 1)[0] == pytest.approx(q.S - q.zeta0, rel=1e-13)


@pytest.mark.parametrize("tail", ["subtract", "keep"])
@pytest.mark.parametrize("ratio", [0.1, 0.25, 0.6])
def test_piston_velocity_goring_law_and_finite_differences(ratio, tail):
    H = ratio * D
    p = PistonSolitary(H, D, tail=tail)
    # Goring's closed form: dxi/dt = C eta / (d + eta), eta = H sech^2(k (C tau - xi))
    t = np.linspace(0.0, p.T, 1001)
    xi = raw_zeta(p, t) - p.S / 2
    k = math.sqrt(3 * H / (4 * D ** 3))
    eta = H / np.cosh(k * (p.C * (t - p.T / 2) - xi)) ** 2
    v = p.velocity(t)[:, 0]
    np.testing.assert_allclose(v, p.scale * p.C * eta / (D + eta), rtol=1e-12)
    # the peak, at T/2, is C H / (d + H)
    assert p.velocity(p.T / 2)[0] == pytest.approx(p.scale * p.C * H / (D + H), rel=1e-13)
    assert p.peak_velocity == pytest.approx(p.velocity(p.T / 2)[0], rel=1e-14)
    assert v.max() <= p.peak_velocity * (1 + 1e-14) and np.all(v > 0)
    # central finite differences (interior points)
    h = 1e-4 * p.T
    ti = np.linspace(h, p.T - h, 401)
    fd = (p.displacement(ti + h)[:, 0] - p.displacement(ti - h)[:, 0]) / (2 * h)
    np.testing.assert_allclose(p.velocity(ti)[:, 0], fd, rtol=1e-6)
    fda = (p.velocity(ti + h)[:, 0] - p.velocity(ti - h)[:, 0]) / (2 * h)
    a = p.acceleration(ti)[:, 0]
    np.testing.assert_allclose(a, fda, rtol=1e-6, atol=1e-9 * np.abs(a).max())
    assert p.acceleration(p.T / 2)[0] == pytest.approx(0.0, abs=1e-12)


def test_piston_start_axis_dim_and_point_api():
    p = PistonSolitary(0.045, D, axis=1, start=0.5, dim=3)
    q = PistonSolitary(0.045, D)
    for t in (0.0, 0.5, 0.9, 1.7, 3.0):
        d = p.displacement(t)
        assert d.shape == (3,) and d[0] == d[2] == 0.0
        assert d[1] == pytest.approx(q.displacement(t - 0.5)[0], rel=1e-15, abs=1e-18)
        assert p.velocity(t)[1] == pytest.approx(q.velocity(t - 0.5)[0], rel=1e-15, abs=1e-18)
    assert p.displacement(np.array([0.1, 1.0])).shape == (2, 3)
    x0 = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.3]])
    xt = p.transform(x0, 1.2)
    np.testing.assert_allclose(xt - x0, np.tile(p.displacement(1.2), (2, 1)))
    np.testing.assert_allclose(p.point_velocity(xt, 1.2), np.tile(p.velocity(1.2), (2, 1)))
    np.testing.assert_allclose(p.point_acceleration(xt, 1.2), np.tile(p.acceleration(1.2),
                                                                       (2, 1)))
    assert isinstance(p, Translation) and not p.is_rotation
    with pytest.raises(ValueError):
        p.transform(np.zeros((2, 2)), 0.0)


def test_piston_newton_robust():
    for ratio in (1e-4, 0.6, 0.9, 2.0, 5.0):        # eps >= 1: bisection safeguard
        p = PistonSolitary(ratio * D, D)
        tau = np.concatenate([np.linspace(-3 * p.T, 3 * p.T, 501), [-1e6, 1e6, 0.0]])
        u = p._solve_u(tau)
        res = u + p.a * np.tanh(p.k * u) - p.C * tau
        assert np.all(np.abs(res) <= 1e-13 * (np.abs(p.C * tau) + p.a))
        assert np.all(np.isfinite(p.velocity(np.linspace(0, p.T, 11))))
    with pytest.raises(ValueError):
        PistonSolitary(-0.01, D)
    with pytest.raises(ValueError):
        PistonSolitary(0.01, D, tail="drop")


# -- sway ---------------------------------------------------------------------------------------
def _fd_check(q, dq, ddq, ts, h=1e-5, rtol=1e-6, atol=1e-8):
    for t in ts:
        np.testing.assert_allclose(dq(t), (q(t + h) - q(t - h)) / (2 * h), rtol=rtol, atol=atol)
        np.testing.assert_allclose(ddq(t), (dq(t + h) - dq(t - h)) / (2 * h), rtol=rtol,
                                   atol=atol)


def test_sway_derivatives_and_ramp():
    A, T = 0.05, 1.0
    s = Sway(A, T, phase=0.3, ramp_periods=2.0)
    ts = [0.13, 0.77, 1.41, 1.99, 2.3, 3.7, 10.2]          # away from t = 0 and t = 2T
    _fd_check(s.displacement, s.velocity, s.acceleration, ts, atol=1e-7)
    w = 2 * math.pi / T
    for t in (0.5, 1.3):                                   # during the ramp: A t / (2T)
        assert s.displacement(t)[0] == pytest.approx(A * t / 2 * math.sin(w * t + 0.3), rel=1e-14)
    for t in (2.0, 2.6, 7.1):                              # full amplitude
        assert s.displacement(t)[0] == pytest.approx(A * math.sin(w * t + 0.3), rel=1e-14)
    # at rest before t = 0, starts at 0 (ramp)
    np.testing.assert_array_equal(s.displacement(-0.5), [0.0, 0.0])
    np.testing.assert_array_equal(s.velocity(-0.5), [0.0, 0.0])
    assert s.displacement(0.0)[0] == 0.0
    # at the ramp's end (T_r = 2 s) A' drops from A / T_r to 0: the velocity jumps by
    # -A sin(w T_r + phase) / T_r, the acceleration by -2 A w cos(w T_r + phase) / T_r
    e = 1e-9
    jump_v = s.velocity(2 + e)[0] - s.velocity(2 - e)[0]
    assert jump_v == pytest.approx(-A * math.sin(w * 2 + 0.3) / 2.0, rel=1e-6)
    jump = s.acceleration(2 + e)[0] - s.acceleration(2 - e)[0]
    assert jump == pytest.approx(-2 * A * w * math.cos(w * 2 + 0.3) / 2.0, rel=1e-5)
    # with phase 0 and a whole number of ramp periods (the paper's case) the velocity is
    # continuous at both ends of the ramp (sin = 0 there); only the acceleration jumps
    sp = Sway(A, T, ramp_periods=2)
    assert sp.velocity(0.0)[0] == 0.0
    assert sp.velocity(2 - e)[0] == pytest.approx(sp.velocity(2 + e)[0], abs=1e-7)
    assert sp.acceleration(2 + e)[0] - sp.acceleration(2 - e)[0] == pytest.approx(-A * w,
                                                                                 rel=1e-6)
    # no ramp: plain sinusoid from t = 0 (impulsive start), A sin(phase) at t = 0
    s0 = Sway(A, T, phase=0.3, ramp_periods=0, axis=2, dim=3)
    assert s0.displacement(0.0)[2] == pytest.approx(A * math.sin(0.3))
    assert s0.displacement(-1.0)[2] == pytest.approx(A * math.sin(0.3))
    assert s0.velocity(0.0)[2] == pytest.approx(A * w * math.cos(0.3))
    _fd_check(s0.displacement, s0.velocity, s0.acceleration, [0.2, 1.7], atol=1e-7)
    x = np.zeros((4, 3))
    np.testing.assert_allclose(s0.point_acceleration(x, 0.4), np.tile(s0.acceleration(0.4),
                                                                      (4, 1)))
    # the paper's sloshing excitation: ramp 2 periods, 0.05 m, T = 1.0 s
    m = make_motion({"type": "sway", "amplitude": 0.05, "period": 1.0, "ramp_periods": 2}, 2)
    assert isinstance(m, Sway) and m.ramp_time == 2.0 and m.displacement(2.25)[0] == \
        pytest.approx(0.05)


# -- roll ---------------------------------------------------------------------------------------
def test_roll_angle_derivatives():
    r = Roll(5.0, 1.2, pivot=(0.2, 0.1), phase=0.4, ramp_periods=1.5)
    _fd_check(r.angle, r.angular_velocity, r.angular_acceleration, [0.3, 1.1, 2.5, 5.0],
              atol=1e-8)
    assert r.angle(2.5) == pytest.approx(math.radians(5.0) * math.sin(2 * math.pi * 2.5 / 1.2
                                                                      + 0.4))
    assert r.angle(-1.0) == 0.0 and r.angular_velocity(-1.0) == 0.0
    assert isinstance(r.angle(0.3), float) and r.angle(np.array([0.1, 0.2])).shape == (2,)


@pytest.mark.parametrize("dim", [2, 3])
def test_roll_points_on_circle(dim):
    pivot = np.array([0.2, 0.1] if dim == 2 else [0.2, 0.05, 0.1])
    r = Roll(8.0, 1.0, pivot=pivot)
    t = 0.1                                    # omega > 0
    w = r.angular_velocity(t)
    assert w > 0
    rad = 0.3
    phi = np.linspace(0, 2 * np.pi, 13)[:-1]
    if dim == 2:
        rel = np.column_stack([rad * np.cos(phi), rad * np.sin(phi)])
    else:                                      # circle in the x-z plane (about the y axis)
        rel = np.column_stack([rad * np.cos(phi), np.full_like(phi, 0.02), rad * np.sin(phi)])
    x = pivot + rel
    v = r.point_velocity(x, t)
    inplane = [0, 1] if dim == 2 else [0, 2]
    rp = rel[:, inplane]
    vp = v[:, inplane]
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), w * rad, rtol=1e-13)
    np.testing.assert_allclose(np.einsum("ij,ij->i", vp, rp), 0.0, atol=1e-15)
    # counter-clockwise in (x, up) for a positive omega, in 2D and (default axis) in 3D
    cross = rp[:, 0] * vp[:, 1] - rp[:, 1] * vp[:, 0]
    np.testing.assert_allclose(cross, w * rad ** 2, rtol=1e-13)
    # acceleration: tangential alpha r and centripetal -omega^2 r
    a = r.point_acceleration(x, t)
    al = r.angular_acceleration(t)
    ap = a[:, inplane]
    np.testing.assert_allclose(np.einsum("ij,ij->i", ap, rp) / rad, -w * w * rad, rtol=1e-12)
    np.testing.assert_allclose((rp[:, 0] * ap[:, 1] - rp[:, 1] * ap[:, 0]) / rad, al * rad,
                               rtol=1e-12)


@pytest.mark.parametrize("axis", [None, 1, (1.0, 2.0, -0.5)])
def test_roll_material_points_against_finite_differences(axis):
    dim = 2 if axis is None else 3
    pivot = np.zeros(dim) + 0.1
    r = Roll(10.0, 0.9, pivot=pivot, phase=0.2, ramp_periods=1.0, axis=axis)
    rng = np.random.default_rng(1)
    x0 = rng.random((20, dim))
    R = r.rotation_matrix(0.7)
    np.testing.assert_allclose(R @ R.T, np.eye(dim), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    h = 1e-5
    for t in (0.35, 0.7, 1.6):
        xt = r.transform(x0, t)
        np.testing.assert_allclose(np.linalg.norm(xt - pivot, axis=1),
                                   np.linalg.norm(x0 - pivot, axis=1), rtol=1e-13)
        fdv = (r.transform(x0, t + h) - r.transform(x0, t - h)) / (2 * h)
        fda = (r.transform(x0, t + h) - 2 * xt + r.transform(x0, t - h)) / h ** 2
        np.testing.assert_allclose(r.point_velocity(xt, t), fdv, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(r.point_acceleration(xt, t), fda, rtol=1e-4, atol=2e-5)
    assert r.is_rotation and isinstance(r, Rotation)
    np.testing.assert_allclose(r.transform(x0, 0.0), x0, atol=1e-15)   # theta(0) = 0 (ramp)


def test_roll_3d_default_axis_lifts_plus_x():
    r = Roll(10.0, 1.0, pivot=(0.0, 0.0, 0.0))
    x = r.transform(np.array([[1.0, 0.0, 0.0]]), 0.25)      # theta = +10 deg
    assert x[0, 2] == pytest.approx(math.sin(math.radians(10.0)))
    r2 = Roll(10.0, 1.0, pivot=(0.0, 0.0))
    assert r2.transform(np.array([[1.0, 0.0]]), 0.25)[0, 1] == pytest.approx(x[0, 2])
    with pytest.raises(ValueError):
        Roll(10.0, 1.0, pivot=(0.0, 0.0), axis=1)            # no axis in 2D


# -- tables -------------------------------------------------------------------------------------
def _write(path, text):
    path.write_text(text)
    return path


def test_table_reproduces_sine(tmp_path):
    t = np.arange(0.0, 7.0 + 1e-12, 0.05)
    lines = ["t,value"] + [f"{a:.17g},{b:.17g}" for a, b in zip(t, np.sin(t))]
    f = _write(tmp_path / "sin.csv", "\n".join(lines) + "\n")
    m = Table(f)
    assert isinstance(m, Table) and isinstance(m, Translation)
    tq = np.linspace(0.0, 7.0, 997)
    np.testing.assert_allclose(m.displacement(tq)[:, 0], np.sin(tq), atol=1e-4)
    np.testing.assert_allclose(m.velocity(tq)[:, 0], np.cos(tq), atol=1e-3)
    np.testing.assert_allclose(m.acceleration(tq)[:, 0], -np.sin(tq), atol=2e-2)
    # the measured errors are far below those bounds
    assert np.abs(m.displacement(tq)[:, 0] - np.sin(tq)).max() < 1e-6
    # constant outside the range, zero velocity
    assert m.displacement(-1.0)[0] == 0.0 and m.velocity(-1.0)[0] == 0.0
    assert m.displacement(9.0)[0] == pytest.approx(math.sin(7.0))
    assert m.velocity(9.0)[0] == 0.0 and m.acceleration(9.0)[0] == 0.0
    # C^1 and C^2 at the knots (a spline)
    e = 1e-9
    for tk in t[3:8]:
        assert m.velocity(tk - e)[0] == pytest.approx(m.velocity(tk + e)[0], abs=1e-7)
        assert m.acceleration(tk - e)[0] == pytest.approx(m.acceleration(tk + e)[0], abs=1e-6)


def test_table_exact_for_cubics_nonuniform():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.02, 0.2, 40))
    y = t ** 3 - 2 * t + 0.5
    m = Table((t, y), axis=1, dim=3)
    tq = np.linspace(t[0], t[-1], 301)
    np.testing.assert_allclose(m.displacement(tq)[:, 1], tq ** 3 - 2 * tq + 0.5, atol=1e-10)
    np.testing.assert_allclose(m.velocity(tq)[:, 1], 3 * tq ** 2 - 2, atol=1e-9)
    np.testing.assert_allclose(m.acceleration(tq)[:, 1], 6 * tq, atol=1e-7)
    two = Table(([0.0, 1.0], [0.0, 2.0]))                 # two rows: a straight line
    assert two.displacement(0.25)[0] == pytest.approx(0.5) and two.velocity(0.5)[0] == 2.0
    three = Table(([0.0, 1.0, 3.0], [1.0, 2.0, 10.0]))    # three rows: the parabola
    assert three.displacement(2.0)[0] == pytest.approx(5.0)  # y = t^2 + 1


def test_table_angle_and_columns(tmp_path):
    f = _write(tmp_path / "roll.csv", "# a recorded roll\ntime,x,theta\n0,0,0\n0.5,1,2\n"
               "1.0,2,4\n1.5,3,6\n2.0,4,8\n")
    m = Table(f, kind="angle", column="theta", pivot=(0.0, 0.0))
    assert m.is_rotation and isinstance(m, Table)
    assert m.angle(1.25) == pytest.approx(math.radians(5.0))
    assert m.angular_velocity(1.0) == pytest.approx(math.radians(4.0))
    x = m.transform(np.array([[1.0, 0.0]]), 2.0)
    np.testing.assert_allclose(x, [[math.cos(math.radians(8)), math.sin(math.radians(8))]])
    d = Table(f, column="x")
    assert d.displacement(0.75)[0] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="several value columns"):
        Table(f)
    with pytest.raises(ValueError, match="'y' not in header"):
        Table(f, column="y")
    with pytest.raises(ValueError, match="pivot"):
        Table(f, kind="angle", column="theta")
    with pytest.raises(ValueError, match="kind"):
        Table(f, kind="velocity")


@pytest.mark.parametrize("text, match", [
    ("t,value\n0,0\n0.2,1\n0.1,2\n", r"row 4: time 0.1 is before"),
    ("t,value\n0,0\n0.1,1\n0.1,2\n", r"row 4: time 0.1 repeats"),
    ("t,value\n0,0\n0.1,nan\n0.2,2\n", r"row 3: non-finite value"),
    ("t,value\n0,0\n0.1,abc\n", r"row 3: not a number"),
    ("t,value\n0,0\n", r"at least 2 rows, got 1"),
    ("t,value\n", r"at least 2 rows, got 0"),
    ("0,0\n0.1,1\n", r"row 1: expected a header row"),
    ("t,value\n0,0\n0.1\n", r"row 3: 1 fields"),
    ("", r"empty motion table"),
])
def test_table_errors_name_file_and_row(tmp_path, text, match):
    f = _write(tmp_path / "bad.csv", text)
    with pytest.raises(ValueError, match=match) as e:
        Table(f)
    assert str(f) in str(e.value)


def test_table_missing_file_and_bad_arrays(tmp_path):
    with pytest.raises(ValueError, match="nope.csv: motion table file not found"):
        Table(tmp_path / "nope.csv")
    with pytest.raises(ValueError, match="<arrays>: index 1: non-finite time"):
        Table(([0.0, np.nan], [0.0, 1.0]))
    with pytest.raises(ValueError, match="differ in length"):
        Table(([0.0, 1.0], [0.0]))


# -- factory ------------------------------------------------------------------------------------
def test_make_motion_builds_each_type(tmp_path):
    p = make_motion({"type": "piston_solitary", "height_ratio": 0.3, "depth": 0.15}, 2)
    assert isinstance(p, PistonSolitary) and p.H == pytest.approx(0.045) and p.dim == 2
    p2 = make_motion({"type": "piston_solitary", "height": 0.045, "depth": 0.15,
                      "start": 0.2, "tail": "keep", "axis": 0, "g": 9.8}, 3)
    assert p2.start == 0.2 and p2.tail == "keep" and p2.dim == 3 and p2.g == 9.8
    s = make_motion({"type": "sway", "amplitude": 0.05, "period": 1.1}, 3)
    assert isinstance(s, Sway) and s.ramp_periods == 2.0 and s.dim == 3
    r = make_motion({"type": "roll", "amplitude_deg": 4, "period": 1.0, "pivot": [0.2, 0.1]}, 2)
    assert isinstance(r, Roll) and r.amplitude == pytest.approx(math.radians(4))
    r3 = make_motion({"type": "roll", "amplitude_deg": 4, "period": 1.0,
                      "pivot": [0.2, 0.0, 0.1], "axis": 0}, 3)
    np.testing.assert_array_equal(r3.axis, [1.0, 0.0, 0.0])
    _write(tmp_path / "m.csv", "t,value\n0,0\n1,0.1\n2,0.0\n")
    tb = make_motion({"type": "table", "file": "m.csv"}, 2, base_dir=tmp_path)
    assert isinstance(tb, Translation) and tb.displacement(1.0)[0] == pytest.approx(0.1)
    ta = make_motion({"type": "table", "file": str(tmp_path / "m.csv"), "kind": "angle",
                      "pivot": [0, 0], "units": "rad"}, 2)
    assert ta.angle(1.0) == pytest.approx(0.1)


@pytest.mark.parametrize("spec, key", [
    ({"type": "sway", "amplitude": 0.05, "period": 1.0, "ramp": 2}, "'ramp'"),
    ({"type": "sway", "amplitude": 0.05}, "'period'"),
    ({"type": "sway", "amplitude": "big", "period": 1.0}, "'amplitude'"),
    ({"type": "sway", "amplitude": 0.05, "period": -1.0}, "'period'"),
    ({"type": "sway", "amplitude": 0.05, "period": 1.0, "axis": 2}, "'axis'"),
    ({"type": "sway", "amplitude": 0.05, "period": 1.0, "ramp_periods": -1}, "'ramp_periods'"),
    ({"type": "piston_solitary", "depth": 0.15}, "'height_ratio'"),
    ({"type": "piston_solitary", "depth": 0.15, "height": 0.03, "height_ratio": 0.2},
     "'height_ratio'"),
    ({"type": "piston_solitary", "height_ratio": 0.2}, "'depth'"),
    ({"type": "piston_solitary", "depth": 0.15, "height_ratio": -0.2}, "'height_ratio'"),
    ({"type": "piston_solitary", "depth": 0.15, "height_ratio": 0.2, "tail": "x"}, "'tail'"),
    ({"type": "roll", "amplitude_deg": 4, "period": 1.0, "pivot": [0.0]}, "'pivot'"),
    ({"type": "roll", "amplitude_deg": 4, "period": 1.0, "pivot": [0, 0], "axis": 1}, "'axis'"),
    ({"type": "table"}, "'file'"),
    ({"type": "table", "file": "x.csv", "kind": "speed"}, "'kind'"),
    ({"type": "table", "file": "x.csv", "kind": "angle"}, "'pivot'"),
    ({"type": "table", "file": "x.csv", "pivot": [0, 0]}, "'pivot'"),
    ({"type": "wobble"}, "'type'"),
    ({"amplitude": 1.0}, "'type'"),
])
def test_make_motion_errors_name_the_key(spec, key):
    with pytest.raises(ValueError, match=key):
        make_motion(spec, 2)
