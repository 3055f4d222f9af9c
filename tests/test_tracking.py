"""Flatness tracking law (eqs. 25-29): gains <-> poles, the v = 0 guard, clipping."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flatlab.flatness import state_to_flat
from flatlab.models import wheel_speeds
from flatlab.params import RobotParams
from flatlab.tracking import (
    SATURATION_ROOM_RATE,
    ControllerConfig,
    FlatGains,
    Gains,
    endogenous_inputs,
    flat_feedback,
    tracking_inputs,
)

# (rho0, rho1) -> poles, damping ratio, natural frequency; the paper's gain sets
PAPER_GAINS = [
    # leader x: rho0 = 2, rho1 = 1
    ((2.0, 1.0), [-0.5 - 1.3229j, -0.5 + 1.3229j], 0.3536, 1.4142),
    # leader y: rho0~ = 9, rho1~ = 6
    ((9.0, 6.0), [-3.0, -3.0], 1.0, 3.0),
    # follower1 x: rho0 = 3, rho1 = 2
    ((3.0, 2.0), [-1.0 - 1.4142j, -1.0 + 1.4142j], 0.5774, 1.7321),
    # follower1 y: rho0~ = 8, rho1~ = 5
    ((8.0, 5.0), [-2.5 - 1.3229j, -2.5 + 1.3229j], 0.8839, 2.8284),
]


def sort_poles(p):
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


@pytest.mark.parametrize("rho, poles, zeta, wn", PAPER_GAINS)
def test_paper_gains_poles_damping_frequency(rho, poles, zeta, wn):
    g = Gains(*rho)
    np.testing.assert_allclose(sort_poles(g.poles()), sort_poles(poles), atol=5e-5)
    assert g.damping_ratio == pytest.approx(zeta, abs=5e-5)
    assert g.natural_frequency == pytest.approx(wn, abs=5e-5)
    assert g.decay_rate == pytest.approx(-max(np.real(poles)), abs=1e-12)
    # all roots of eq. (29) in the open left half-plane
    assert np.all(np.real(g.poles()) < 0)


@pytest.mark.parametrize("rho, poles, zeta, wn", PAPER_GAINS)
def test_poles_agree_with_python_control(rho, poles, zeta, wn):
    g = Gains(*rho)
    sys = g.error_system()
    np.testing.assert_allclose(sort_poles(ct.poles(sys)), sort_poles(g.poles()), atol=1e-7)
    wn_c, zeta_c, p_c = g.damp()
    np.testing.assert_allclose(wn_c, g.natural_frequency, rtol=1e-7)
    np.testing.assert_allclose(zeta_c, g.damping_ratio, rtol=1e-7)
    np.testing.assert_allclose(sort_poles(p_c), sort_poles(g.poles()), atol=1e-7)
    wn_d, zeta_d, _ = ct.damp(sys, doprint=False)
    np.testing.assert_allclose(wn_d, wn_c)
    np.testing.assert_allclose(zeta_d, zeta_c)
    # characteristic polynomial s^2 + rho1 s + rho0
    np.testing.assert_allclose(np.poly(sys.A), [1.0, rho[1], rho[0]], rtol=1e-12)


def test_double_pole_returned_exactly():
    np.testing.assert_array_equal(Gains(9.0, 6.0).poles(), [-3.0, -3.0])
    np.testing.assert_array_equal(Gains(4.0, 5.0).poles(), [-4.0, -1.0])  # sorted, real


def test_flat_gains_from_pairs():
    fg = FlatGains.from_pairs([2, 1], [9, 6])
    assert fg.x == Gains(2.0, 1.0) and fg.y == Gains(9.0, 6.0)
    np.testing.assert_array_equal(fg.rho0, [2.0, 9.0])
    np.testing.assert_array_equal(fg.rho1, [1.0, 6.0])
    with pytest.raises(ValueError, match="unstable"):
        FlatGains.from_pairs([2, 1], [9, -6])


# --- from_poles / from_damping ------------------------------------------------------------------

neg = st.floats(-30.0, -0.05)


@settings(max_examples=80)
@given(p1=neg, gap=st.floats(1e-3, 10.0))
def test_from_poles_real_distinct_round_trip(p1, gap):
    p2 = p1 * (1 + gap)
    assume(p2 > -300)
    g = Gains.from_poles([p1, p2])
    assert g.rho0 == pytest.approx(p1 * p2, rel=1e-9)
    assert g.rho1 == pytest.approx(-(p1 + p2), rel=1e-9)
    np.testing.assert_allclose(np.sort(g.poles().real), np.sort([p1, p2]), rtol=1e-7)
    assert g.damping_ratio >= 1.0


@given(p=neg)
def test_from_poles_double_round_trip(p):
    g = Gains.from_poles([p, p])
    assert g.rho0 == pytest.approx(p * p, rel=1e-10)
    assert g.rho1 == pytest.approx(-2 * p, rel=1e-10)
    assert g.damping_ratio == pytest.approx(1.0, rel=1e-9)
    np.testing.assert_allclose(g.poles(), [p, p], rtol=1e-4)


@given(a=neg, b=st.floats(1e-3, 30.0))
def test_from_poles_complex_pair_round_trip(a, b):
    g = Gains.from_poles([complex(a, b), complex(a, -b)])
    assert g.rho0 == pytest.approx(a * a + b * b, rel=1e-10)
    assert g.rho1 == pytest.approx(-2 * a, rel=1e-10)
    np.testing.assert_allclose(sort_poles(g.poles()), sort_poles([complex(a, -b), complex(a, b)]),
                               rtol=1e-8, atol=1e-8)
    assert g.damping_ratio < 1.0
    assert g.decay_rate == pytest.approx(-a, rel=1e-10)


@given(rho0=st.floats(0.01, 100.0), rho1=st.floats(0.01, 100.0))
def test_gains_poles_gains_round_trip(rho0, rho1):
    g = Gains(rho0, rho1)
    p = g.poles()
    assume(np.ptp(p.real) > 1e-3 * abs(p.real).max() or np.iscomplexobj(p) or p[0] == p[1])
    h = Gains.from_poles(p)
    assert h.rho0 == pytest.approx(rho0, rel=1e-7)
    assert h.rho1 == pytest.approx(rho1, rel=1e-7)


@pytest.mark.parametrize("poles", [[-1.0, 1.0], [0.0, -1.0], [0.5 + 1j, 0.5 - 1j], [1j, -1j]])
def test_from_poles_rejects_non_left_half_plane(poles):
    with pytest.raises(ValueError, match="open left half-plane"):
        Gains.from_poles(poles)


@pytest.mark.parametrize("poles", [[-1.0], [-1.0, -2.0, -3.0], []])
def test_from_poles_rejects_wrong_count(poles):
    with pytest.raises(ValueError, match="poles must be 2 values"):
        Gains.from_poles(poles)


@pytest.mark.parametrize(
    "poles", [[-0.2251737410686307, -0.225173741068631], [-0.09799974899866776,
                                                          -0.09799974899866798]]
)
def test_from_poles_nearly_repeated(poles):
    g = Gains.from_poles(poles)
    assert g.rho0 == pytest.approx(poles[0] * poles[1], rel=1e-9)
    assert g.rho1 == pytest.approx(-(poles[0] + poles[1]), rel=1e-9)


def test_from_poles_rejects_non_conjugate_pair():
    with pytest.raises(ValueError):
        Gains.from_poles([-1 + 1j, -2 + 1j])


@given(zeta=st.floats(0.05, 5.0), wn=st.floats(0.05, 20.0))
def test_from_damping_round_trip(zeta, wn):
    g = Gains.from_damping(zeta, wn)
    assert g.rho0 == pytest.approx(wn**2, rel=1e-14)
    assert g.rho1 == pytest.approx(2 * zeta * wn, rel=1e-14)
    assert g.damping_ratio == pytest.approx(zeta, rel=1e-12)
    assert g.natural_frequency == pytest.approx(wn, rel=1e-12)
    expected_rate = zeta * wn if zeta <= 1 else wn * (zeta - math.sqrt(zeta**2 - 1))
    assert g.decay_rate == pytest.approx(expected_rate, rel=1e-6)


def test_from_damping_paper_leader_x():
    g = Gains.from_damping(1 / (2 * math.sqrt(2)), math.sqrt(2))
    assert g.rho0 == pytest.approx(2.0) and g.rho1 == pytest.approx(1.0)


@pytest.mark.parametrize(
    "zeta, wn, match",
    [(0.0, 1.0, "damping_ratio"), (-0.5, 1.0, "damping_ratio"), (0.7, 0.0, "natural_frequency"),
     (0.7, np.nan, "natural_frequency"), (np.inf, 1.0, "damping_ratio")],
)
def test_from_damping_rejects(zeta, wn, match):
    with pytest.raises(ValueError, match=match):
        Gains.from_damping(zeta, wn)


@pytest.mark.parametrize(
    "rho0, rho1, kind",
    [(-1.0, 1.0, "unstable"), (1.0, -1.0, "unstable"), (-1.0, -1.0, "unstable"),
     (0.0, -1.0, "unstable"), (-2.0, 0.0, "unstable"),
     (0.0, 1.0, "marginally stable"), (1.0, 0.0, "marginally stable"),
     (0.0, 0.0, "marginally stable")],
)
def test_unstable_and_marginal_gains_rejected(rho0, rho1, kind):
    with pytest.raises(ValueError) as exc:
        Gains(rho0, rho1)
    msg = str(exc.value)
    assert kind in msg
    if kind == "unstable":
        assert "marginally" not in msg
    assert f"rho0 = {rho0}" in msg and f"rho1 = {rho1}" in msg
    assert "left half-plane" in msg


@pytest.mark.parametrize("rho0, rho1", [(np.nan, 1.0), (1.0, np.inf), ("x", 1.0), (None, 1.0)])
def test_non_finite_gains_rejected(rho0, rho1):
    with pytest.raises(ValueError, match="rho[01] must be a finite real number"):
        Gains(rho0, rho1)


# --- error system, responses, transfer functions ---------------------------------------------


@pytest.mark.parametrize("rho", [p[0] for p in PAPER_GAINS] + [(0.5, 1.5)])
def test_error_system_dcgain(rho):
    g = Gains(*rho)
    sys = g.error_system()
    assert sys.dcgain() == pytest.approx(-1.0 / rho[0], rel=1e-12)
    assert sys.input_labels == ["w"] and sys.output_labels == ["e"]
    assert sys.state_labels == ["e", "e_dot"]
    # a constant disturbance w settles at e = -w / rho0
    t = np.linspace(0, 60, 6001)
    resp = ct.forced_response(sys, t, 0.3 * np.ones_like(t))
    assert resp.outputs[-1] == pytest.approx(-0.3 / rho[0], rel=1e-6)


def closed_form(rho0, rho1, t, e0, de0):
    disc = rho1**2 - 4 * rho0
    a = -rho1 / 2
    if abs(disc) < 1e-14:
        return (e0 + (de0 - a * e0) * t) * np.exp(a * t)
    if disc > 0:
        r = math.sqrt(disc) / 2
        p1, p2 = a + r, a - r
        c1 = (de0 - p2 * e0) / (p1 - p2)
        c2 = e0 - c1
        return c1 * np.exp(p1 * t) + c2 * np.exp(p2 * t)
    w = math.sqrt(-disc) / 2
    return np.exp(a * t) * (e0 * np.cos(w * t) + (de0 - a * e0) / w * np.sin(w * t))


@pytest.mark.parametrize("rho", [(2.0, 1.0), (9.0, 6.0), (3.0, 2.0), (8.0, 5.0), (1.0, 5.0)])
@pytest.mark.parametrize("e0, de0", [(0.1, 0.0), (0.0, 1.0), (-0.05, 0.3)])
def test_error_response_is_closed_form_solution(rho, e0, de0):
    g = Gains(*rho)
    t = np.linspace(0.0, 12.0, 1201)
    e = g.error_response(t, e0, de0)
    assert e.shape == t.shape
    np.testing.assert_allclose(e, closed_form(*rho, t, e0, de0), atol=1e-12)
    assert e[0] == e0


def test_error_response_time_origin():
    g = Gains(2.0, 1.0)
    t = np.linspace(1.0, 5.0, 41)
    np.testing.assert_allclose(g.error_response(t, 0.1, 0.0), closed_form(2.0, 1.0, t, 0.1, 0.0),
                               atol=1e-12)


@pytest.mark.parametrize("t", [np.array([0.0, 0.1, 1.0, 3.0]), np.float64(2.0)])
def test_error_response_arbitrary_times(t):
    g = Gains(9.0, 6.0)
    np.testing.assert_allclose(g.error_response(t, 0.1, 0.0), closed_form(9.0, 6.0, t, 0.1, 0.0),
                               atol=1e-12)


@pytest.mark.parametrize("rho", [(2.0, 1.0), (9.0, 6.0), (3.0, 2.0), (8.0, 5.0)])
def test_closed_loop_tf(rho):
    g = Gains(*rho)
    tf = g.closed_loop_tf()
    np.testing.assert_allclose(sort_poles(ct.poles(tf)), sort_poles(g.poles()), atol=1e-7)
    np.testing.assert_allclose(ct.zeros(tf), [-rho[0] / rho[1]], rtol=1e-12)
    assert tf.dcgain() == pytest.approx(1.0, rel=1e-12)
    # a double integrator with PD feedback has exactly this transfer function
    plant = ct.tf([1], [1, 0, 0])
    pd = ct.tf([rho[1], rho[0]], [1])
    loop = ct.feedback(plant * pd, 1)
    w = np.array([0.1, 1.0, 3.0, 10.0])
    np.testing.assert_allclose(loop(1j * w), tf(1j * w), rtol=1e-10)


# --- the law -------------------------------------------------------------------------------


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5))
def test_flat_feedback_formula(seed, n):
    rng = np.random.default_rng(seed)
    ref = rng.normal(size=(n, 2, 3))
    actual = rng.normal(size=(n, 2, 2))
    rho0 = rng.uniform(0.1, 10, (n, 2))
    rho1 = rng.uniform(0.1, 10, (n, 2))
    delta = flat_feedback(ref, actual, rho0, rho1)
    assert delta.shape == (n, 2)
    for k in range(n):
        for i in range(2):
            e = ref[k, i, 0] - actual[k, i, 0]
            de = ref[k, i, 1] - actual[k, i, 1]
            expected = ref[k, i, 2] + rho1[k, i] * de + rho0[k, i] * e
            assert delta[k, i] == pytest.approx(expected, rel=1e-14, abs=1e-14)
    # scalar gains broadcast; extra flag columns are ignored
    d2 = flat_feedback(np.concatenate([ref, ref], -1), np.concatenate([actual, ref], -1), 2.0, 1.0)
    d3 = flat_feedback(ref, actual, np.full((n, 2), 2.0), np.full((n, 2), 1.0))
    np.testing.assert_allclose(d2, d3, rtol=1e-15)


def test_flat_feedback_on_reference_is_feedforward():
    ref = np.array([[1.0, 0.2, -0.3], [2.0, -0.1, 0.4]])
    np.testing.assert_array_equal(flat_feedback(ref, ref[:, :2], 2.0, 1.0), ref[:, 2])


NO_CLIP = ControllerConfig(v_floor=0.01, omega_max=math.inf)


@given(
    theta=st.floats(-4.0, 4.0),
    v=st.one_of(st.floats(0.01, 5.0), st.floats(-5.0, -0.01)),
    d1=st.floats(-10.0, 10.0),
    d2=st.floats(-10.0, 10.0),
)
def test_endogenous_inputs_realise_delta_exactly(theta, v, d1, d2):
    state = np.array([0.3, -0.2, theta, v])
    delta = np.array([d1, d2])
    inputs, guarded, clipped = endogenous_inputs(delta, state, NO_CLIP)
    assert not guarded and not clipped
    flag = state_to_flat(state, inputs)
    np.testing.assert_allclose(flag[:, 2], delta, atol=1e-11 * (1 + np.abs(delta).max()))


@given(
    theta=st.floats(-4.0, 4.0),
    v=st.floats(-0.00999, 0.00999),
    d1=st.floats(-10.0, 10.0),
    d2=st.floats(-10.0, 10.0),
)
def test_guard_below_v_floor(theta, v, d1, d2):
    cfg = NO_CLIP
    state = np.array([0.0, 0.0, theta, v])
    delta = np.array([d1, d2])
    (u_bar, omega), guarded, clipped = endogenous_inputs(delta, state, cfg)
    assert guarded and not clipped
    c, s = math.cos(theta), math.sin(theta)
    perp = d2 * c - d1 * s
    assert u_bar == pytest.approx(d1 * c + d2 * s, abs=1e-12)  # along-track still exact
    assert abs(omega) <= abs(perp) / cfg.v_floor * (1 + 1e-12)
    assert omega == pytest.approx(perp * v / cfg.v_floor**2, rel=1e-12, abs=1e-300)
    assert np.isfinite(omega)


def test_guard_is_continuous_odd_and_zero_at_rest():
    cfg = NO_CLIP
    delta = np.array([0.4, 1.1])
    theta = 0.3
    half = np.array([1e-9, 0.005, 0.01 - 1e-12, 0.01, 0.02])
    v = np.concatenate([-half[::-1], [0.0], half])
    state = np.stack([np.zeros_like(v), np.zeros_like(v), np.full_like(v, theta), v], -1)
    inputs, guarded, clipped = endogenous_inputs(delta, state, cfg)
    omega = inputs[:, 1]
    np.testing.assert_array_equal(guarded, np.abs(v) < cfg.v_floor)
    assert guarded.sum() == 7
    assert not clipped.any()
    assert omega[5] == 0.0
    np.testing.assert_allclose(omega, -omega[::-1], atol=1e-15)  # odd in v
    perp = delta[1] * math.cos(theta) - delta[0] * math.sin(theta)
    outside = np.abs(v) >= cfg.v_floor
    np.testing.assert_allclose(omega[outside], perp / v[outside], rtol=1e-12)
    # continuous across v_floor: the two formulas agree there
    assert omega[8] == pytest.approx(omega[9], rel=1e-9)
    # linear fade inside the band
    assert omega[7] == pytest.approx(perp * 0.005 / cfg.v_floor**2, rel=1e-12)


@pytest.mark.parametrize("omega_max", [0.1, 1.0, 5.0])
def test_omega_max_clipping(omega_max):
    cfg = ControllerConfig(omega_max=omega_max)
    state = np.array([[0, 0, 0.0, 0.2], [0, 0, 0.0, -0.2], [0, 0, 0.0, 0.2]])
    delta = np.array([[0.0, 10.0], [0.0, 10.0], [0.0, 1e-4]])
    inputs, guarded, clipped = endogenous_inputs(delta, state, cfg)
    np.testing.assert_array_equal(clipped, [True, True, False])
    assert not guarded.any()
    np.testing.assert_allclose(inputs[:2, 1], [omega_max, -omega_max])
    assert inputs[2, 1] == pytest.approx(1e-4 / 0.2)
    np.testing.assert_allclose(inputs[:, 0], 0.0, atol=1e-15)


@settings(max_examples=150)
@given(
    theta=st.floats(-4.0, 4.0),
    v_frac=st.floats(-1.0, 1.0),
    d1=st.floats(-50.0, 50.0),
    d2=st.floats(-50.0, 50.0),
    wmax=st.floats(1.0, 50.0),
)
def test_saturate_wheels_keeps_wheel_speeds_within_limit(theta, v_frac, d1, d2, wmax):
    p = RobotParams(r=0.05, b=0.15, wheel_speed_max=wmax)
    v_max = wmax * p.r
    v = v_frac * v_max
    cfg = ControllerConfig(saturate_wheels=True, omega_max=math.inf)
    state = np.array([0.0, 0.0, theta, v])
    inputs, guarded, clipped = endogenous_inputs(np.array([d1, d2]), state, cfg, p)
    w = wheel_speeds(v, inputs[1], p)
    assert np.all(np.abs(w) <= wmax * (1 + 1e-12))
    if abs(v) >= v_max and inputs[0] * v > 0:
        pytest.fail("u_bar would push |v| past the limit")
    # where the limit is not active the law is unchanged
    free_in, _, free_clip = endogenous_inputs(np.array([d1, d2]), state, NO_CLIP)
    if not clipped:
        np.testing.assert_array_equal(inputs, free_in)


def test_saturate_wheels_holds_speed_at_limit():
    p = RobotParams(r=0.05, b=0.15, wheel_speed_max=20.0)  # v_max = 1 m/s
    cfg = ControllerConfig(saturate_wheels=True)
    delta = np.array([1.0, 2.0])
    state = np.array([[0, 0, 0.3, 1.0], [0, 0, 0.3, -1.0], [0, 0, 0.3 + np.pi, -1.0]])
    inputs, _, clipped = endogenous_inputs(delta, state, cfg, p)
    # forward at the limit with a turn wanted (perp > 0): no turning room, so the robot slows
    # down at SATURATION_ROOM_RATE times its excess over max(v_max - b |omega_wanted|, v_max / 2)
    perp = delta[1] * np.cos(0.3) - delta[0] * np.sin(0.3)
    excess = 1.0 - max(1.0 - p.b * min(perp / 1.0, cfg.omega_max), 0.5)
    np.testing.assert_allclose(inputs[0], [-SATURATION_ROOM_RATE * excess, 0.0])
    # reverse at the limit: u_bar > 0 slows it down and is kept; omega must be 0
    assert inputs[1, 0] > 0 and inputs[1, 1] == 0.0
    # reverse at the limit, accelerating backwards: slowed down instead (u_bar > 0)
    assert inputs[2, 0] > 0.0
    assert clipped.all()
    # at the limit with no turn wanted, the speed is only held
    along = np.array([np.cos(0.3), np.sin(0.3)])
    held, _, _ = endogenous_inputs(along, state[:1], cfg, p)
    np.testing.assert_allclose(held[0], [0.0, 0.0], atol=1e-15)
    w = wheel_speeds(state[:, 3], inputs[:, 1], p)
    assert np.abs(w).max() <= 20.0 + 1e-12


def test_saturate_wheels_defaults_to_default_params():
    cfg = ControllerConfig(saturate_wheels=True, omega_max=math.inf)
    state = np.array([0.0, 0.0, 0.0, 0.5])
    a = endogenous_inputs(np.array([0.0, 100.0]), state, cfg)
    b = endogenous_inputs(np.array([0.0, 100.0]), state, cfg, RobotParams())
    np.testing.assert_array_equal(a[0], b[0])
    p = RobotParams()
    assert a[0][1] == pytest.approx((p.wheel_speed_max * p.r - 0.5) / p.b)


def test_tracking_inputs_is_flat_feedback_then_endogenous():
    rng = np.random.default_rng(5)
    state = rng.normal(size=(6, 4))
    ref = rng.normal(size=(6, 2, 3))
    rho0, rho1 = np.array([2.0, 9.0]), np.array([1.0, 6.0])
    cfg = ControllerConfig(v_floor=0.05, omega_max=3.0)
    got = tracking_inputs(state, ref, rho0, rho1, cfg)
    actual = state_to_flat(state, np.zeros((6, 2)))[..., :2]
    delta = flat_feedback(ref, actual, rho0, rho1)
    want = endogenous_inputs(delta, state, cfg)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)


def test_tracking_inputs_on_reference_reproduce_planned_inputs():
    from flatlab.trajectory import rest_to_rest

    traj = rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=0.0, headingf=0.0)
    t = np.linspace(1.0, 14.0, 27)
    s, u = traj.state(t)
    inputs, guarded, clipped = tracking_inputs(s, traj.flag(t, 2), 2.0, 1.0)
    assert not guarded.any() and not clipped.any()
    np.testing.assert_allclose(inputs, u, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"v_floor": 0.0}, r"v_floor must be in \(0, inf\)"),
     ({"v_floor": -0.01}, r"v_floor must be in \(0, inf\)"),
     ({"v_floor": np.nan}, "v_floor must be a finite"),
     ({"v_floor": np.inf}, "v_floor must be a finite"),
     ({"omega_max": 0.0}, r"omega_max must be in \(0, inf\]"),
     ({"omega_max": -1.0}, r"omega_max must be in \(0, inf\]"),
     ({"omega_max": np.nan}, r"omega_max must be in \(0, inf\]")],
)
def test_controller_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ControllerConfig(**kwargs)


def test_controller_config_accepts_unlimited_omega_and_converts():
    cfg = ControllerConfig(v_floor=1, omega_max=math.inf)
    assert cfg.omega_max == math.inf
    assert type(cfg.v_floor) is float and cfg.v_floor == 1.0


def test_tracking_inputs_extra_term_is_added_to_delta():
    state = np.array([[0.1, 0.2, 0.4, 0.5], [0.0, 0.0, -1.0, 0.003]])
    ref = np.array([[[0.2, 0.3, 0.1], [0.1, 0.0, -0.2]]] * 2)
    extra = np.array([[0.05, -0.02], [0.3, 0.1]])
    got = tracking_inputs(state, ref, 2.0, 1.0, NO_CLIP, None, extra)
    actual = state_to_flat(state, np.zeros((2, 2)))[..., :2]
    want = endogenous_inputs(flat_feedback(ref, actual, 2.0, 1.0) + extra, state, NO_CLIP,
                             ref=ref)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    assert not np.allclose(got[0], tracking_inputs(state, ref, 2.0, 1.0, NO_CLIP)[0])
