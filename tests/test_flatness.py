"""Flat maps of the dynamically extended unicycle (eqs. 17-22) and the FlatSystem export."""

from __future__ import annotations

import math

import control as ct
import control.flatsys as fs
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from flatlab.flatness import UnicycleFlatSystem, flat_to_state, state_to_flat
from flatlab.models import extended_rhs
from flatlab.trajectory import rest_to_rest

PAPER_HEADING = math.atan2(0.5, 1.5)


def wrap(a):
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def angle_diff(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


speeds = st.one_of(st.floats(1e-3, 20.0), st.floats(-20.0, -1e-3))
coords = st.floats(-100.0, 100.0)
rates = st.floats(-10.0, 10.0)


# --- round trips --------------------------------------------------------------------------


@given(x=coords, y=coords, theta=st.floats(-20.0, 20.0), v=speeds, u_bar=rates, omega=rates)
def test_state_flat_state_round_trip(x, y, theta, v, u_bar, omega):
    s = np.array([x, y, theta, v])
    u = np.array([u_bar, omega])
    flag = state_to_flat(s, u)
    assert flag.shape == (2, 3)
    direction = 1 if v > 0 else -1
    s2, u2 = flat_to_state(flag, direction=direction)
    assert s2[0] == x and s2[1] == y
    assert -np.pi < s2[2] <= np.pi
    assert angle_diff(s2[2], wrap(theta)) < 1e-12
    assert s2[3] == pytest.approx(v, rel=1e-12, abs=1e-13)
    assert u2[0] == pytest.approx(u_bar, rel=1e-10, abs=1e-10)
    # omega = cross / v: round-off ~ eps (|u_bar| + |v omega|) / |v|
    assert u2[1] == pytest.approx(omega, rel=1e-9, abs=1e-9)


@given(x=coords, y=coords, theta=st.floats(-4.0, 4.0), v=speeds, u_bar=rates, omega=rates)
def test_wrong_direction_gives_opposite_heading_and_speed(x, y, theta, v, u_bar, omega):
    flag = state_to_flat(np.array([x, y, theta, v]), np.array([u_bar, omega]))
    direction = -1 if v > 0 else 1  # the other branch of the reverse map
    s2, u2 = flat_to_state(flag, direction=direction)
    assert angle_diff(s2[2], theta + np.pi) < 1e-12
    assert s2[3] == pytest.approx(-v, rel=1e-12)
    assert u2[0] == pytest.approx(-u_bar, rel=1e-10, abs=1e-10)
    assert u2[1] == pytest.approx(omega, rel=1e-9, abs=1e-9)  # turn rate is branch-free


flag_entries = st.floats(-50.0, 50.0)


@given(
    p=st.tuples(coords, coords),
    d1=st.tuples(flag_entries, flag_entries),
    d2=st.tuples(flag_entries, flag_entries),
    direction=st.sampled_from([1, -1]),
)
def test_flat_state_flat_round_trip(p, d1, d2, direction):
    assume(math.hypot(*d1) > 1e-3)
    flag = np.array([[p[0], d1[0], d2[0]], [p[1], d1[1], d2[1]]])
    s, u = flat_to_state(flag, direction=direction)
    assert np.sign(s[3]) == direction
    back = state_to_flat(s, u)
    scale = 1.0 + np.abs(flag).max()
    np.testing.assert_allclose(back[:, 0], flag[:, 0], rtol=0, atol=0)
    np.testing.assert_allclose(back[:, 1], flag[:, 1], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(back[:, 2], flag[:, 2], rtol=0, atol=1e-11 * scale)


@settings(max_examples=25)
@given(n=st.integers(1, 4), m=st.integers(1, 3), seed=st.integers(0, 2**32 - 1))
def test_maps_are_vectorised(n, m, seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-2, 2, (n, m, 4))
    s[..., 3] = rng.uniform(0.1, 2.0, (n, m))
    u = rng.uniform(-1, 1, (n, m, 2))
    flag = state_to_flat(s, u)
    assert flag.shape == (n, m, 2, 3)
    s2, u2 = flat_to_state(flag)
    assert s2.shape == (n, m, 4) and u2.shape == (n, m, 2)
    for i in range(n):
        for j in range(m):
            np.testing.assert_array_equal(flag[i, j], state_to_flat(s[i, j], u[i, j]))
            si, ui = flat_to_state(flag[i, j])
            np.testing.assert_array_equal(s2[i, j], si)
            np.testing.assert_array_equal(u2[i, j], ui)


@pytest.mark.parametrize("shape", [(3,), (2,), (2, 2), (3, 3)])
def test_flat_to_state_rejects_bad_flag_shape(shape):
    with pytest.raises(ValueError, match=r"flag must have shape \(\.\.\., 2, K\) with K >= 3"):
        flat_to_state(np.zeros(shape))


@pytest.mark.parametrize("direction", [0, 2, 0.5, -1.5])
def test_flat_to_state_rejects_bad_direction(direction):
    with pytest.raises(ValueError, match="direction must be 1"):
        flat_to_state(np.ones((2, 3)), direction=direction)


# --- against a numerically integrated trajectory -------------------------------------------


def _integrated_trajectory():
    def inputs(t):
        return np.array([0.3 * np.cos(0.7 * t), 0.6 + 0.4 * np.sin(1.3 * t)])

    sol = solve_ivp(
        lambda t, z: extended_rhs(z, inputs(t)),
        (0.0, 6.0),
        [0.2, -0.1, 0.4, 0.8],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        dense_output=True,
    )
    assert sol.success
    return sol, inputs


def test_flag_equals_numerical_derivatives_of_integrated_trajectory():
    sol, inputs = _integrated_trajectory()
    h = 1e-3
    times = np.linspace(0.5, 5.5, 21)
    for t in times:
        z = sol.sol(t)
        flag = state_to_flat(z, inputs(t))
        xm, x0, xp = (sol.sol(t + k * h)[:2] for k in (-1, 0, 1))
        np.testing.assert_allclose(flag[:, 0], x0, atol=1e-14)
        np.testing.assert_allclose(flag[:, 1], (xp - xm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(flag[:, 2], (xp - 2 * x0 + xm) / h**2, atol=1e-5)


def test_paper_eq22_y_second_derivative_sign_slip():
    """The paper prints y'' = u_bar sin(theta) - v omega cos(theta); the true sign is +."""
    sol, inputs = _integrated_trajectory()
    h = 1e-3
    mismatch = []
    for t in np.linspace(0.5, 5.5, 21):
        x, y, theta, v = sol.sol(t)
        u_bar, omega = inputs(t)
        ym, y0, yp = (sol.sol(t + k * h)[1] for k in (-1, 0, 1))
        ydd_numeric = (yp - 2 * y0 + ym) / h**2
        ydd_paper = u_bar * np.sin(theta) - v * omega * np.cos(theta)
        ydd_flatlab = u_bar * np.sin(theta) + v * omega * np.cos(theta)
        assert ydd_flatlab == pytest.approx(ydd_numeric, abs=1e-5)
        assert ydd_flatlab == state_to_flat(sol.sol(t), inputs(t))[1, 2]
        mismatch.append(abs(ydd_paper - ydd_numeric))
        # the discrepancy is exactly the sign-flipped term 2 v omega cos(theta)
        assert abs(ydd_paper - ydd_numeric) == pytest.approx(
            abs(2 * v * omega * np.cos(theta)), abs=1e-5
        )
    assert max(mismatch) > 0.1


def test_paper_eq22_x_second_derivative_is_right():
    sol, inputs = _integrated_trajectory()
    h = 1e-3
    for t in np.linspace(0.5, 5.5, 11):
        x, y, theta, v = sol.sol(t)
        u_bar, omega = inputs(t)
        xm, x0, xp = (sol.sol(t + k * h)[0] for k in (-1, 0, 1))
        xdd_paper = u_bar * np.cos(theta) - v * omega * np.sin(theta)
        assert xdd_paper == pytest.approx((xp - 2 * x0 + xm) / h**2, abs=1e-5)


def test_reverse_map_of_integrated_trajectory_recovers_state():
    sol, inputs = _integrated_trajectory()
    for t in np.linspace(0.0, 6.0, 13):
        z = sol.sol(t)
        s, u = flat_to_state(state_to_flat(z, inputs(t)))
        np.testing.assert_allclose(s[:2], z[:2], atol=1e-14)
        assert angle_diff(s[2], z[2]) < 1e-12
        assert s[3] == pytest.approx(z[3], rel=1e-12)
        np.testing.assert_allclose(u, inputs(t), atol=1e-12)


# --- eq. (21) heading -------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [0.3, 1.2, 2.0, 2.9, -2.9, -2.0, -1.2, -0.3])
@pytest.mark.parametrize("v", [0.5, -0.5])
def test_paper_eq21_atan_heading_is_wrong(theta, v):
    flag = state_to_flat(np.array([0.0, 0.0, theta, v]), np.array([0.1, 0.2]))
    f1d, f2d = flag[0, 1], flag[1, 1]
    # flatlab: atan2 with the right argument order and the driving direction
    s, _ = flat_to_state(flag, direction=1 if v > 0 else -1)
    assert angle_diff(s[2], theta) < 1e-12
    direction = 1 if v > 0 else -1
    assert angle_diff(np.arctan2(direction * f2d, direction * f1d), theta) < 1e-12
    # paper eq. (21): theta = atan(F1'/F2') -- swapped arguments
    paper = np.arctan(f1d / f2d)
    assert angle_diff(paper, theta) > 0.1
    # even with the arguments in the right order atan loses the half plane
    corrected_order = np.arctan(f2d / f1d)
    assert (angle_diff(corrected_order, theta) < 1e-12) == (abs(theta) < np.pi / 2)
    # and atan2 without the driving direction is off by pi in reverse
    plain = np.arctan2(f2d, f1d)
    assert angle_diff(plain, theta) == pytest.approx(0.0 if v > 0 else np.pi, abs=1e-12)


@pytest.mark.parametrize("theta", [2.0, -2.0, 2.9, -2.9])
def test_atan_cannot_represent_headings_beyond_half_pi(theta):
    flag = state_to_flat(np.array([0.0, 0.0, theta, 1.0]), np.array([0.0, 0.0]))
    f1d, f2d = flag[0, 1], flag[1, 1]
    assert abs(np.arctan(f2d / f1d)) <= np.pi / 2
    assert abs(np.arctan(f1d / f2d)) <= np.pi / 2
    assert angle_diff(np.arctan(f2d / f1d), theta) == pytest.approx(np.pi, abs=1e-12)
    assert angle_diff(flat_to_state(flag)[0][2], theta) < 1e-12


# --- at rest ------------------------------------------------------------------------------------


@pytest.mark.parametrize("acc", [(0.3, -0.4), (-1.0, 0.0), (0.0, 2.0), (-0.2, -0.2)])
@pytest.mark.parametrize("direction", [1, -1])
def test_heading_at_rest_taken_from_second_derivative(acc, direction):
    flag = np.array([[1.0, 0.0, acc[0]], [2.0, 0.0, acc[1]]])
    s, u = flat_to_state(flag, direction=direction)
    expected = math.atan2(direction * acc[1], direction * acc[0])
    assert s[2] == pytest.approx(expected, abs=1e-15)
    assert s[3] == 0.0
    assert u[1] == 0.0
    # u_bar = F'' . e_theta = direction |F''|
    assert u[0] == pytest.approx(direction * math.hypot(*acc), rel=1e-14)
    # and the state maps back to the same flag
    np.testing.assert_allclose(state_to_flat(s, u), flag, atol=1e-15)


def test_heading_at_rest_from_third_derivative_and_fallback():
    jerk_only = np.array([[0.0, 0.0, 0.0, -1.0], [0.0, 0.0, 0.0, 1.0]])
    s, u = flat_to_state(jerk_only)
    assert s[2] == pytest.approx(3 * np.pi / 4, abs=1e-15)
    np.testing.assert_array_equal(u, [0.0, 0.0])
    # nothing moves: default heading 0, or the supplied one
    still = np.zeros((2, 3))
    assert flat_to_state(still)[0][2] == 0.0
    assert flat_to_state(still, heading_at_rest=0.7)[0][2] == 0.7
    # an explicit heading_at_rest does not override a heading the flag defines
    assert flat_to_state(jerk_only, heading_at_rest=0.7)[0][2] == pytest.approx(3 * np.pi / 4)


def test_heading_at_rest_vectorised_fallback():
    flags = np.zeros((3, 2, 3))
    flags[1, :, 1] = [0.0, 1.0]  # moving north
    s, _ = flat_to_state(flags, heading_at_rest=np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(s[:, 2], [0.1, np.pi / 2, 0.3])


# --- FlatSystem export --------------------------------------------------------------------------


def test_unicycle_flat_system_is_a_flatsys():
    sys = UnicycleFlatSystem()
    assert isinstance(sys, fs.FlatSystem)
    assert isinstance(sys, ct.NonlinearIOSystem)
    assert (sys.ninputs, sys.nstates, sys.noutputs) == (2, 4, 4)
    x = np.array([0.1, 0.2, 0.5, 0.7])
    u = np.array([0.3, -0.2])
    zflag = sys.forward(x, u)
    np.testing.assert_allclose(np.stack(zflag), state_to_flat(x, u))
    x2, u2 = sys.reverse(zflag)
    np.testing.assert_allclose(x2, x, atol=1e-14)
    np.testing.assert_allclose(u2, u, atol=1e-13)
    np.testing.assert_allclose(sys.dynamics(0.0, x, u), extended_rhs(x, u))


@pytest.fixture(scope="module")
def p2p():
    h = PAPER_HEADING
    traj = fs.point_to_point(
        UnicycleFlatSystem(), 15, x0=[0, 0, h, 0], u0=[0, 0], xf=[1.5, 0.5, h, 0], uf=[0, 0],
        basis=fs.PolyFamily(6),
    )
    return traj


def test_point_to_point_matches_rest_to_rest(p2p):
    t = np.linspace(0.0, 15.0, 101)
    x, u = p2p.eval(t)
    s, w = rest_to_rest([0, 0], [1.5, 0.5], 15).state(t)
    moving = np.abs(s[:, 3]) > 1e-9
    assert moving.sum() == 99
    np.testing.assert_allclose(x[0], s[:, 0], atol=1e-9)
    np.testing.assert_allclose(x[1], s[:, 1], atol=1e-9)
    np.testing.assert_allclose(x[2, moving], s[moving, 2], atol=1e-9)
    np.testing.assert_allclose(x[3], s[:, 3], atol=1e-9)
    np.testing.assert_allclose(u[0], w[:, 0], atol=1e-9)
    np.testing.assert_allclose(u[1], w[:, 1], atol=1e-9)
    # the straight line keeps the heading atan2(0.5, 1.5) while moving
    np.testing.assert_allclose(x[2, moving], PAPER_HEADING, atol=1e-9)


def test_point_to_point_coefficients_are_eq24(p2p):
    cx, cy = (np.asarray(c) for c in p2p.coeffs)
    np.testing.assert_allclose(cx[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(cy[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(cx[3:], [0.004444, -0.0004444, 0.00001185], rtol=1e-3)
    np.testing.assert_allclose(cy[3:], [0.001481, -0.0001481, 0.000003951], rtol=1e-3)
    ref = rest_to_rest([0, 0], [1.5, 0.5], 15).coefficients
    np.testing.assert_allclose(cx, ref[0], atol=1e-13)
    np.testing.assert_allclose(cy, ref[1], atol=1e-13)


def test_point_to_point_reverse_direction():
    h = PAPER_HEADING
    traj = fs.point_to_point(
        UnicycleFlatSystem(direction=-1), 15, x0=[1.5, 0.5, h, 0], u0=[0, 0], xf=[0, 0, h, 0],
        uf=[0, 0], basis=fs.PolyFamily(6),
    )
    t = np.linspace(0.5, 14.5, 57)
    x, u = traj.eval(t)
    assert np.all(x[3] < 0)  # drives backwards
    np.testing.assert_allclose(x[2], h, atol=1e-9)  # facing the start->goal direction reversed
    s, w = rest_to_rest([1.5, 0.5], [0, 0], 15).state(t, direction=-1)
    np.testing.assert_allclose(x.T, s, atol=1e-9)
    np.testing.assert_allclose(u[0], w[:, 0], atol=1e-9)
    # omega = cross / v amplifies the least-squares round-off of point_to_point near rest
    np.testing.assert_allclose(u[1], w[:, 1], atol=1e-7)


# --- the fast maps against the reference implementation ------------------------------------------


def _reference_flat_to_state(flag, direction=1, heading_at_rest=None, rest_tol=1e-12,
                             rest_rtol=1e-10):
    """The reverse map as flatlab computed it before the fast path (the oracle).

    Written out in full on the (..., 2, K) layout, one ``np.where`` per case, so
    that the components-first implementation is checked against an independent text.
    """
    flag = np.asarray(flag, dtype=float)
    d1 = flag[..., :, 1]
    speed = np.hypot(d1[..., 0], d1[..., 1])
    tol = rest_tol + rest_rtol * np.maximum(1.0, np.hypot(flag[..., 0, 0], flag[..., 1, 0]))
    moving = speed > tol
    hx, hy = d1[..., 0].copy(), d1[..., 1].copy()
    order = np.where(moving, 1, 0)
    for k in range(2, flag.shape[-1]):
        dk = flag[..., :, k]
        use = (order == 0) & (np.hypot(dk[..., 0], dk[..., 1]) > tol)
        hx = np.where(use, dk[..., 0], hx)
        hy = np.where(use, dk[..., 1], hy)
        order = np.where(use, k, order)
    defined = order > 0
    theta = np.arctan2(direction * hy, direction * hx)
    if heading_at_rest is None:
        theta = np.where(defined, theta, 0.0)
    else:
        hint = np.asarray(heading_at_rest, dtype=float)
        flip = (order >= 2) & (order % 2 == 0) & (np.abs(wrap(theta - hint)) > np.pi / 2)
        theta = np.where(flip, wrap(theta + np.pi), theta)
        theta = np.where(defined, theta, hint)
    v = np.where(moving, direction * speed, 0.0)
    d2 = flag[..., :, 2]
    c, s = np.cos(theta), np.sin(theta)
    u_bar = d2[..., 0] * c + d2[..., 1] * s
    cross = d2[..., 1] * c - d2[..., 0] * s
    omega = np.where(moving, cross / np.where(moving, v, 1.0), 0.0)
    return (np.stack([flag[..., 0, 0], flag[..., 1, 0], theta, v], axis=-1),
            np.stack([u_bar, omega], axis=-1))


def _random_flags(rng, n, K):
    """Flags of every kind: moving, slow, at rest with F'' or only F''' / F'''' set, all zero."""
    flag = rng.normal(scale=2.0, size=(n, 2, K))
    kind = rng.integers(0, 6, n)
    flag[kind == 1, :, 1] *= 1e-6  # slow but moving
    flag[kind >= 2, :, 1] = 0.0  # exactly at rest
    flag[kind >= 3, :, 2] = 0.0  # ... and no acceleration
    if K > 3:
        flag[kind >= 4, :, 3] = 0.0
    flag[kind == 5] = np.where(np.arange(K) == 0, flag[kind == 5], 0.0)  # nothing moves
    return flag


# Same operands, same operations in the same order: equal up to one rounding of a libm
# function (numpy may evaluate sin/cos in a SIMD loop on some CPUs and layouts).
ULPS = 4 * np.finfo(float).eps


def _assert_same(new, ref):
    (s1, u1), (s2, u2) = new, ref
    np.testing.assert_array_equal(s1[..., :2], s2[..., :2])
    np.testing.assert_allclose(s1[..., 2], s2[..., 2], rtol=0, atol=ULPS * np.pi)
    np.testing.assert_allclose(s1[..., 3], s2[..., 3], rtol=ULPS, atol=0)
    # at rest the discrete outcomes are exact: v = 0, omega = 0
    rest = s2[..., 3] == 0
    assert np.array_equal(s1[..., 3] == 0, rest)
    assert np.all(u1[..., 1][rest] == 0)
    np.testing.assert_allclose(u1, u2, rtol=1e3 * ULPS, atol=1e3 * ULPS)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), K=st.integers(3, 5), direction=st.sampled_from([1, -1]),
       hint=st.one_of(st.none(), st.floats(-4.0, 4.0)))
def test_fast_reverse_equals_the_reference(seed, K, direction, hint):
    """flat_to_state and UnicycleFlatSystem.reverse, batch and one sample, against the oracle."""
    rng = np.random.default_rng(seed)
    flag = _random_flags(rng, 64, K)
    ref = _reference_flat_to_state(flag, direction, hint)
    _assert_same(flat_to_state(flag, direction=direction, heading_at_rest=hint), ref)
    sys = UnicycleFlatSystem(direction, heading_at_rest=hint)
    x, u = sys.reverse([flag[:, 0, :].T, flag[:, 1, :].T])
    _assert_same((x.T, u.T), ref)
    for i in (0, 1, 2, 3, 4, 5, 17, 63):
        xi, ui = sys.reverse(flag[i])  # one sample, as python-control calls it
        _assert_same((xi, ui), (ref[0][i], ref[1][i]))
        np.testing.assert_array_equal(xi, x[:, i])
        np.testing.assert_array_equal(ui, u[:, i])


def test_fast_reverse_keeps_the_rest_cases():
    """v = 0 exactly: the hint, the start-of-motion limit, the braking flip, omega = 0."""
    sys = UnicycleFlatSystem()
    stop = [np.array([1.0, 0.0, -0.3]), np.array([2.0, 0.0, 0.0])]  # F'' against +x
    assert sys.reverse(stop)[0][2] == np.pi  # read as starting along -x
    x, u = sys.reverse(stop, {"heading_at_rest": 0.1})  # braking while facing +x
    assert x[2] == 0.0 and x[3] == 0.0 and u[1] == 0.0 and u[0] == pytest.approx(-0.3)
    still = [np.array([1.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])]
    assert sys.reverse(still)[0][2] == 0.0
    assert sys.reverse(still, {"heading_at_rest": -2.0})[0][2] == -2.0
    jerk = [np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0])]
    assert sys.reverse(jerk)[0][2] == pytest.approx(np.pi / 4)
    assert UnicycleFlatSystem(-1).reverse(jerk)[0][2] == pytest.approx(-3 * np.pi / 4)
    with pytest.raises(ValueError, match="K >= 3"):
        sys.reverse([np.zeros(2), np.zeros(2)])
    with pytest.raises(ValueError, match="params must be a dict"):
        sys.reverse(still, [0.1])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_fast_forward_equals_state_to_flat(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(4, 50))
    x[3, :10] = 0.0  # at rest
    u = rng.normal(size=(2, 50))
    ref = state_to_flat(x.T, u.T)  # (50, 2, 3)
    sys = UnicycleFlatSystem()
    z = np.stack(sys.forward(x, u))  # (2, 3, 50)
    np.testing.assert_array_equal(z[:, 0], ref[:, :, 0].T)
    np.testing.assert_allclose(z.transpose(2, 0, 1), ref, rtol=ULPS, atol=ULPS)
    for i in (0, 11, 49):
        np.testing.assert_array_equal(np.stack(sys.forward(x[:, i], u[:, i])), z[..., i])
