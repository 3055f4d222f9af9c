"""Polynomial flat trajectories (eqs. 23-24, Table 1), heading at rest, feasibility."""

from __future__ import annotations

import math
from math import factorial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P

from flatlab.params import RobotParams
from flatlab.trajectory import (
    REST_HEADING,
    Feasibility,
    PolynomialTrajectory,
    StationaryTrajectory,
    feasibility,
    fit_to_limits,
    heading_at_rest,
    rest_to_rest,
)

PAPER_HEADING = math.atan2(0.5, 1.5)


@pytest.fixture(scope="module")
def paper():
    return rest_to_rest([0, 0], [1.5, 0.5], 15)


@pytest.fixture(scope="module")
def paper7():
    return rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=0.0, headingf=0.0)


def sig_round(x, digits):
    """Round to ``digits`` significant figures."""
    return float(f"{x:.{digits - 1}e}")


# --- eq. (24) ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "axis, power, printed",
    [(0, 5, "0.00001185"), (0, 4, "-0.0004444"), (0, 3, "0.004444"),
     (1, 5, "0.000003951"), (1, 4, "-0.0001481"), (1, 3, "0.001481")],
)
def test_eq24_coefficients_to_printed_digits(paper, axis, power, printed):
    digits = len(printed.lstrip("-0.").replace(".", ""))
    assert digits == 4
    assert sig_round(paper.coefficients[axis, power], digits) == float(printed)


def test_eq24_lower_coefficients_vanish_and_exact_values(paper):
    assert paper.coefficients.shape == (2, 6)
    assert paper.degree == 5 and paper.n_outputs == 2 and paper.duration == 15.0
    np.testing.assert_allclose(paper.coefficients[:, :3], 0.0, atol=1e-15)
    T = 15.0
    for axis, L in ((0, 1.5), (1, 0.5)):
        np.testing.assert_allclose(
            paper.coefficients[axis, 3:], [10 * L / T**3, -15 * L / T**4, 6 * L / T**5],
            rtol=1e-12,
        )


def test_table1_boundary_values_except_heading(paper):
    start = paper.flag(0.0, 2)
    end = paper.flag(15.0, 2)
    np.testing.assert_allclose(start, [[0, 0, 0], [0, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(end, [[1.5, 0, 0], [0.5, 0, 0]], atol=1e-13)
    s, u = paper.state(np.array([0.0, 15.0]))
    np.testing.assert_allclose(s[:, 3], 0.0, atol=1e-13)  # v
    np.testing.assert_allclose(u, 0.0, atol=1e-13)  # u_bar, omega


def test_coefficients_are_read_only(paper):
    with pytest.raises(ValueError):
        paper.coefficients[0, 0] = 1.0


# --- from_boundary ------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    k0=st.integers(1, 4),
    kf=st.integers(1, 4),
    n_out=st.integers(1, 3),
    t0=st.floats(-10.0, 10.0),
    T=st.floats(0.5, 30.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_from_boundary_meets_arbitrary_conditions(k0, kf, n_out, t0, T, seed):
    rng = np.random.default_rng(seed)
    start = rng.uniform(-5, 5, (n_out, k0))
    end = rng.uniform(-5, 5, (n_out, kf))
    traj = PolynomialTrajectory.from_boundary(t0, t0 + T, start, end)
    assert traj.degree == k0 + kf - 1
    assert traj.n_outputs == n_out
    np.testing.assert_allclose(traj.flag(t0, k0 - 1), start, rtol=0, atol=1e-8)
    np.testing.assert_allclose(traj.flag(t0 + T, kf - 1), end, rtol=0, atol=1e-8)


def test_from_boundary_single_output_1d_input_and_docstring_example():
    traj = PolynomialTrajectory.from_boundary(0, 15, [[0, 0, 0]], [[1.5, 0, 0]])
    np.testing.assert_allclose(
        np.round(traj.coefficients[0, 3:], 8), [0.00444444, -0.00044444, 0.00001185]
    )
    lin = PolynomialTrajectory.from_boundary(2.0, 4.0, [1.0], [5.0])  # 1-D: one output
    assert lin.coefficients.shape == (1, 2)
    np.testing.assert_allclose(lin.coefficients, [[1.0, 2.0]])
    assert lin(3.0)[0] == pytest.approx(3.0)


@pytest.mark.parametrize(
    "start, end, match",
    [([[0, 0], [1, 1]], [[1, 0]], "same number of outputs"),
     ([[0, np.nan]], [[1, 0]], "finite"),
     ([[0, 0]], [[np.inf, 0]], "finite")],
)
def test_from_boundary_bad_conditions(start, end, match):
    with pytest.raises(ValueError, match=match):
        PolynomialTrajectory.from_boundary(0, 1, start, end)


@pytest.mark.parametrize("t0, tf", [(1.0, 1.0), (2.0, 1.0), (0.0, -3.0)])
def test_tf_must_exceed_t0(t0, tf):
    with pytest.raises(ValueError, match="tf must be greater than t0"):
        PolynomialTrajectory.from_boundary(t0, tf, [[0]], [[1]])
    with pytest.raises(ValueError, match="tf must be greater than t0"):
        PolynomialTrajectory([[0.0, 1.0]], t0, tf)


@pytest.mark.parametrize(
    "coefficients, t0, tf, match",
    [([0.0, 1.0], 0, 1, "2-D"), ([[[0.0]]], 0, 1, "2-D"), ([[np.nan, 1.0]], 0, 1, "finite"),
     ([[0.0, 1.0]], 0, np.inf, "tf must be a finite"), ([[0.0, 1.0]], np.nan, 1, "t0 must be")],
)
def test_polynomial_trajectory_validation(coefficients, t0, tf, match):
    with pytest.raises(ValueError, match=match):
        PolynomialTrajectory(coefficients, t0, tf)


# --- flag ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def generic():
    rng = np.random.default_rng(7)
    return PolynomialTrajectory(rng.normal(size=(2, 8)), 1.0, 3.0)


@pytest.mark.parametrize("order", [0, 1, 2, 3, 4, 7, 8, 10])
def test_flag_matches_numpy_polynomial_derivatives(generic, order):
    t = np.linspace(1.0, 3.0, 41)
    flag = generic.flag(t, order)
    assert flag.shape == (41, 2, order + 1)
    for i in range(2):
        for k in range(order + 1):
            c = P.polyder(generic.coefficients[i], k) if k else generic.coefficients[i]
            expected = P.polyval(t - 1.0, c) if k <= 7 else np.zeros_like(t)
            np.testing.assert_allclose(flag[:, i, k], expected, rtol=1e-12, atol=1e-10)


def test_flag_matches_finite_differences(paper7):
    t = np.linspace(0.5, 14.5, 29)
    h = 1e-4
    f = paper7.flag(t, 4)
    fp, fm = paper7.flag(t + h, 4), paper7.flag(t - h, 4)
    np.testing.assert_allclose(f[..., 1:], (fp[..., :-1] - fm[..., :-1]) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(
        f[..., 2], (fp[..., 0] - 2 * f[..., 0] + fm[..., 0]) / h**2, atol=1e-6
    )


def test_flag_vectorised_shapes(paper):
    assert paper.flag(3.0).shape == (2, 3)
    assert paper.flag(3.0, 0).shape == (2, 1)
    assert paper.flag(np.linspace(0, 15, 5)).shape == (5, 2, 3)
    grid = np.linspace(0, 15, 12).reshape(3, 4)
    f = paper.flag(grid, 4)
    assert f.shape == (3, 4, 2, 5)
    for i in range(3):
        for j in range(4):
            np.testing.assert_allclose(f[i, j], paper.flag(grid[i, j], 4), rtol=1e-12,
                                       atol=1e-15)
    assert paper(grid).shape == (3, 4, 2)
    np.testing.assert_array_equal(paper(grid), f[..., 0])
    assert paper([1.0, 2.0]).shape == (2, 2)


def test_flag_negative_order_rejected(paper):
    with pytest.raises(ValueError, match="order must be >= 0"):
        paper.flag(1.0, -1)


def test_outside_interval_holds_rest(paper):
    before = paper.flag(np.array([-5.0, -0.1]), 3)
    after = paper.flag(np.array([15.1, 40.0]), 3)
    np.testing.assert_allclose(before[..., 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(after[..., 0], [[1.5, 0.5]] * 2, atol=1e-13)
    np.testing.assert_allclose(before[..., 1:], 0.0, atol=1e-15)
    np.testing.assert_allclose(after[..., 1:], 0.0, atol=1e-13)


@pytest.fixture(scope="module")
def moving_ends():
    # non-zero velocity at both ends
    return PolynomialTrajectory.from_boundary(0, 2, [[0, 1], [0, 0.5]], [[3, 1], [1, -0.5]])


def test_outside_interval_extends_with_constant_velocity(moving_ends):
    f = moving_ends.flag(np.array([-1.0, 3.0]), 3)
    np.testing.assert_allclose(f[0, :, 0], [-1.0, -0.5], atol=1e-14)
    np.testing.assert_allclose(f[1, :, 0], [4.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(f[0, :, 1], [1.0, 0.5], atol=1e-14)
    np.testing.assert_allclose(f[1, :, 1], [1.0, -0.5], atol=1e-12)
    np.testing.assert_array_equal(f[..., 2:], 0.0)
    s, u = moving_ends.state(np.array([-1.0, 3.0]))
    np.testing.assert_allclose(u, 0.0, atol=1e-12)  # coasting: no acceleration, no turning


def test_position_outside_interval_independent_of_order(moving_ends):
    t = np.array([-1.0, 3.0])
    np.testing.assert_allclose(moving_ends(t), moving_ends.flag(t, 1)[..., 0], atol=1e-12)


# --- heading at rest -----------------------------------------------------------------------------


def test_quintic_heading_at_rest_is_line_direction(paper):
    h0, hf = heading_at_rest(paper)
    assert h0 == pytest.approx(0.3218, abs=5e-5)
    assert h0 == pytest.approx(PAPER_HEADING, abs=1e-12)
    assert hf == pytest.approx(PAPER_HEADING, abs=1e-12)
    # so Table 1's theta = 0 at both ends is impossible for the quintic
    assert abs(h0) > 0.3 and abs(hf) > 0.3
    s, _ = paper.state(np.linspace(0, 15, 151))
    np.testing.assert_allclose(s[:, 2], PAPER_HEADING, atol=1e-9)


def test_heading_at_rest_reverse_differs_by_pi(paper, paper7):
    for traj in (paper, paper7):
        fwd = heading_at_rest(traj)
        rev = heading_at_rest(traj, direction=-1)
        for a, b in zip(fwd, rev, strict=True):
            assert abs(np.angle(np.exp(1j * (b - a)))) == pytest.approx(np.pi, abs=1e-12)
    s_f, _ = paper.state(np.linspace(0, 15, 31))
    s_r, _ = paper.state(np.linspace(0, 15, 31), direction=-1)
    np.testing.assert_allclose(np.abs(np.angle(np.exp(1j * (s_r[:, 2] - s_f[:, 2])))), np.pi,
                               atol=1e-9)
    np.testing.assert_allclose(s_r[:, 3], -s_f[:, 3], atol=1e-15)


def test_heading_at_rest_never_moving_is_the_default_and_needs_two_outputs():
    still = PolynomialTrajectory([[1.0, 0.0], [2.0, 0.0]], 0, 1)
    assert heading_at_rest(still) == (REST_HEADING, REST_HEADING) == (0.0, 0.0)
    with pytest.raises(ValueError, match="2 flat outputs"):
        heading_at_rest(PolynomialTrajectory([[0.0, 1.0]], 0, 1))


@pytest.mark.parametrize("h0, hf", [(0.0, 0.0), (1.0, -2.0), (np.pi, 0.5), (-np.pi / 2, 3.0)])
def test_rest_to_rest_prescribed_headings(h0, hf):
    traj = rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=h0, headingf=hf)
    assert traj.degree == 7
    got = heading_at_rest(traj)
    assert abs(np.angle(np.exp(1j * (got[0] - h0)))) < 1e-9
    assert abs(np.angle(np.exp(1j * (got[1] - hf)))) < 1e-9
    f0, ff = traj.flag(0.0, 3), traj.flag(15.0, 3)
    np.testing.assert_allclose(f0[:, 0], [0, 0], atol=1e-14)
    np.testing.assert_allclose(ff[:, 0], [1.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(f0[:, 1:3], 0.0, atol=1e-14)
    np.testing.assert_allclose(ff[:, 1:3], 0.0, atol=1e-12)
    jerk = 60 * math.hypot(1.5, 0.5) / 15**3
    np.testing.assert_allclose(f0[:, 3], jerk * np.array([np.cos(h0), np.sin(h0)]), atol=1e-12)
    np.testing.assert_allclose(ff[:, 3], jerk * np.array([np.cos(hf), np.sin(hf)]), atol=1e-12)


def test_one_free_end_heading_keeps_zero_jerk():
    traj = rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=0.0)
    np.testing.assert_allclose(traj.flag(0.0, 3)[:, 3], [60 * math.hypot(1.5, 0.5) / 15**3, 0],
                               atol=1e-12)
    np.testing.assert_allclose(traj.flag(15.0, 3)[:, 3], 0.0, atol=1e-12)
    assert heading_at_rest(traj)[0] == pytest.approx(0.0, abs=1e-12)


def test_table1_heading_trajectory_meets_table1(paper7):
    assert heading_at_rest(paper7) == pytest.approx((0.0, 0.0), abs=1e-12)
    s, u = paper7.state(np.array([0.0, 15.0]))
    np.testing.assert_allclose(s[:, :2], [[0, 0], [1.5, 0.5]], atol=1e-12)
    np.testing.assert_allclose(s[:, 2], 0.0, atol=1e-12)  # theta = 0
    np.testing.assert_allclose(s[:, 3], 0.0, atol=1e-12)  # v = 0
    np.testing.assert_allclose(u, 0.0, atol=1e-12)  # u_bar = 0, omega = 0


def _near_end_times(offsets):
    offsets = np.asarray(offsets)
    return np.concatenate([offsets, np.linspace(0, 15, 1501), 15 - offsets])


def test_table1_heading_trajectory_omega_bounded_near_ends(paper7):
    # distances from the ends at which v is either below the rest threshold or well above
    # the round-off of the polynomial evaluation
    t = _near_end_times([0.0, 1e-12, 1e-9, 1e-7, 1e-6, 1e-3, 1e-2, 0.1])
    s, u = paper7.state(t)
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(u))
    assert np.abs(u[:, 1]).max() < 0.2  # exact peak is 0.0983 rad/s (near the ends)
    np.testing.assert_allclose(s[:, 3][[0, 1, 2]], 0.0, atol=1e-12)
    # heading tends to the prescribed 0 at both ends
    assert np.abs(s[:8, 2]).max() < 1e-2 and np.abs(s[-8:, 2]).max() < 1e-2
    assert np.all(s[:, 3] >= 0)


def test_table1_heading_trajectory_omega_bounded_everywhere(paper7):
    t = _near_end_times(np.geomspace(1e-8, 1e-3, 61))
    _, u = paper7.state(t)
    assert np.abs(u[:, 1]).max() < 0.2


def test_table1_heading_trajectory_omega_continuous_inside(paper7):
    t = np.linspace(1e-3, 15 - 1e-3, 3001)
    _, u = paper7.state(t)
    # omega is a smooth function of t away from the rest points
    assert np.abs(np.diff(u[:, 1])).max() < 1e-3


# --- rest_to_rest validation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, kwargs, match",
    [(([0, 0, 0], [1, 1], 1), {}, r"start and goal must be \[x, y\]"),
     (([0, 0], [[1, 1]], 1), {}, r"start and goal must be \[x, y\]"),
     (([0, 0], [1, 1], 0), {}, r"duration must be in \(0, inf\)"),
     (([0, 0], [1, 1], -2), {}, r"duration must be in \(0, inf\)"),
     (([0, 0], [1, 1], np.inf), {}, "duration must be a finite"),
     (([0, 0], [1, 1], np.nan), {}, "duration must be a finite"),
     (([0, np.nan], [1, 1], 1), {}, "boundary conditions must be finite"),
     (([0, 0], [1, np.inf], 1), {}, "boundary conditions must be finite"),
     (([0, 0], [1, 1], 1), {"heading0": 0.0, "jerk": 0.0}, r"jerk must be in \(0, inf\)"),
     (([0, 0], [1, 1], 1), {"heading0": np.nan}, "boundary conditions must be finite"),
     (([0, 0], [1, 1], 1), {"t0": np.inf}, "must be a finite")],
)
def test_rest_to_rest_bad_inputs(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        rest_to_rest(*args, **kwargs)


def test_rest_to_rest_with_t0_offset(paper):
    shifted = rest_to_rest([0, 0], [1.5, 0.5], 15, t0=4.0)
    assert (shifted.t0, shifted.tf) == (4.0, 19.0)
    np.testing.assert_array_equal(shifted.coefficients, paper.coefficients)
    t = np.linspace(0, 15, 16)
    np.testing.assert_allclose(shifted.flag(t + 4.0), paper.flag(t), atol=1e-15)


# --- feasibility, stretching -------------------------------------------------------------------


@pytest.mark.parametrize(
    "start, goal, T", [([0, 0], [1.5, 0.5], 15), ([0, 0], [1.5, 0.0], 0.5), ([1, -2], [-3, 4], 40)]
)
def test_feasibility_of_straight_quintic(start, goal, T):
    p = RobotParams(r=0.05, wheel_speed_max=20.0)
    traj = rest_to_rest(start, goal, T)
    f = feasibility(traj, p)
    assert isinstance(f, Feasibility)
    L = math.dist(start, goal)
    assert f.peak_speed == pytest.approx(1.875 * L / T, rel=1e-12)
    assert f.peak_u_bar == pytest.approx(10 * L / (T**2 * math.sqrt(3)), rel=1e-4)
    assert f.peak_omega < 1e-6  # straight line: no turning (up to round-off near rest)
    assert f.peak_wheel_speed == pytest.approx(f.peak_speed / p.r, rel=1e-9)
    np.testing.assert_allclose(f.rest_times, [traj.t0, traj.tf])
    assert f.feasible == (f.peak_wheel_speed <= 20.0)
    assert f.stretch_needed == pytest.approx(max(1.0, f.peak_wheel_speed / 20.0), rel=1e-12)
    text = str(f)
    assert ("infeasible" in text) != f.feasible and "v = 0 at t = " in text


def test_paper_trajectory_is_feasible(paper):
    f = feasibility(paper)
    assert f.feasible and f.stretch_needed == 1.0
    np.testing.assert_array_equal(f.rest_times, [0.0, 15.0])
    assert f.peak_speed == pytest.approx(0.19764235376, rel=1e-9)


def test_feasibility_unlimited_wheels_needs_no_stretch():
    traj = rest_to_rest([0, 0], [100, 0], 0.1)
    f = feasibility(traj, RobotParams(wheel_speed_max=math.inf))
    assert f.feasible and f.stretch_needed == 1.0


def test_feasibility_samples_validation(paper):
    with pytest.raises(ValueError, match="samples must be >= 2"):
        feasibility(paper, samples=1)


def test_feasibility_of_turning_trajectory_uses_both_wheels(paper7):
    p = RobotParams(r=0.05, b=0.15)
    f = feasibility(paper7, p)
    assert f.peak_omega > 0.05
    assert f.peak_wheel_speed > f.peak_speed / p.r
    assert f.peak_wheel_speed <= (f.peak_speed + p.b * f.peak_omega) / p.r + 1e-12


@pytest.mark.parametrize("k", [0.5, 2.0, 3.7])
def test_stretched(paper, k):
    s = paper.stretched(k)
    assert s.t0 == paper.t0 and s.tf == pytest.approx(15 * k)
    np.testing.assert_allclose(s(s.t0), [0, 0], atol=1e-15)
    np.testing.assert_allclose(s(s.tf), [1.5, 0.5], atol=1e-12)
    f0, f1 = feasibility(paper), feasibility(s)
    assert f1.peak_speed == pytest.approx(f0.peak_speed / k, rel=1e-12)
    assert f1.peak_u_bar == pytest.approx(f0.peak_u_bar / k**2, rel=1e-9)
    tau = np.linspace(0, 15, 31)
    np.testing.assert_allclose(s(k * tau), paper(tau), atol=1e-12)


@pytest.mark.parametrize("factor", [0.0, -1.0, np.nan, np.inf])
def test_stretched_rejects_bad_factor(paper, factor):
    with pytest.raises(ValueError, match="factor must be"):
        paper.stretched(factor)


def test_fit_to_limits_makes_infeasible_exactly_feasible():
    p = RobotParams(wheel_speed_max=20.0, r=0.05)
    fast = rest_to_rest([0, 0], [1.5, 0.0], 0.5)
    f = feasibility(fast, p)
    assert not f.feasible
    assert f.peak_wheel_speed == pytest.approx(1.875 * 1.5 / 0.5 / 0.05)  # 112.5 rad/s
    fitted = fit_to_limits(fast, p)
    g = feasibility(fitted, p)
    assert g.feasible
    assert abs(g.peak_wheel_speed - 20.0) < 1e-6
    assert fitted.duration == pytest.approx(0.5 * 112.5 / 20.0, rel=1e-12)
    np.testing.assert_allclose(fitted(fitted.tf), [1.5, 0.0], atol=1e-12)


def test_fit_to_limits_keeps_feasible_trajectory(paper):
    same = fit_to_limits(paper, RobotParams())
    assert same.duration == paper.duration
    np.testing.assert_allclose(same.coefficients, paper.coefficients, rtol=1e-15)


def test_fit_to_limits_turning_trajectory():
    p = RobotParams(wheel_speed_max=5.0)
    traj = rest_to_rest([0, 0], [1.5, 0.5], 3, heading0=1.0, headingf=-1.0)
    assert not feasibility(traj, p).feasible
    g = feasibility(fit_to_limits(traj, p), p)
    assert abs(g.peak_wheel_speed - 5.0) < 1e-6


@given(coef=st.lists(st.floats(-3, 3), min_size=2, max_size=7), k=st.floats(0.2, 5.0))
def test_stretched_derivative_scaling_property(coef, k):
    traj = PolynomialTrajectory([coef, coef[::-1]], 0.0, 2.0)
    s = traj.stretched(k)
    tau = np.linspace(0.0, 2.0, 5)
    f, g = traj.flag(tau, 3), s.flag(k * tau, 3)
    scale = k ** -np.arange(4.0)
    np.testing.assert_allclose(g, f * scale, rtol=1e-9, atol=1e-9)


def test_derivative_row_matches_factorial_formula():
    # from_boundary with only derivatives at t0 reproduces the Taylor coefficients f^(j)/j!
    start = [[1.0, 2.0, 6.0, 24.0]]
    traj = PolynomialTrajectory.from_boundary(0, 1, start, [[0.0]])
    np.testing.assert_allclose(
        traj.coefficients[0, :4], [s / factorial(j) for j, s in enumerate(start[0])], atol=1e-12
    )


# --- degenerate plans: zero, tiny and very slow moves --------------------------------------


@pytest.mark.parametrize(
    "start, goal, duration",
    [((0, 0), (0, 0), 2.0), ((3.0, -1.0), (3.0, -1.0), 15.0), ((0, 0), (1e-300, 0), 2.0),
     ((1e6, 1e6), (1e6 + 1e-10, 1e6), 15.0), ((0, 0), (1e-160, 1e-160), 5e4)],
)
def test_a_move_too_small_for_the_arithmetic_stays_put(start, goal, duration):
    traj = rest_to_rest(start, goal, duration)
    assert isinstance(traj, StationaryTrajectory)
    t = np.linspace(-1.0, duration + 1.0, 101)
    state, inputs = traj.state(t)
    assert np.all(np.isfinite(state)) and np.all(np.isfinite(inputs))
    np.testing.assert_array_equal(state[:, :2], np.broadcast_to(start, (101, 2)))
    assert np.all(state[:, 2] == REST_HEADING) and np.all(state[:, 3] == 0.0)
    assert np.all(inputs == 0.0)
    assert heading_at_rest(traj) == (REST_HEADING, REST_HEADING)


def test_a_zero_move_keeps_the_given_heading():
    traj = rest_to_rest((1.0, 2.0), (1.0, 2.0), 5.0, heading0=1.2, headingf=-0.4)
    assert heading_at_rest(traj) == (1.2, 1.2)
    assert np.all(traj.state(np.linspace(0, 5, 11))[0][:, 2] == 1.2)
    assert heading_at_rest(rest_to_rest((0, 0), (0, 0), 5.0, headingf=-0.4)) == (-0.4, -0.4)
    with pytest.raises(ValueError, match="heading0 must be a finite"):
        rest_to_rest((0, 0), (0, 0), 5.0, heading0=math.nan)


@pytest.mark.parametrize("size", [1e-12, 1e-9, 1.0, 1e6])
@pytest.mark.parametrize("duration", [0.5, 15.0, 5e4])
def test_headings_do_not_depend_on_the_size_or_pace_of_a_move(size, duration):
    """The same straight move at any scale: the paper's path heading at both ends and on
    every sample, with and without prescribed end headings."""
    goal = (1.5 * size, 0.5 * size)
    traj = rest_to_rest((0, 0), goal, duration)
    assert not isinstance(traj, StationaryTrajectory)
    h0, hf = heading_at_rest(traj)
    assert h0 == pytest.approx(PAPER_HEADING, abs=1e-9)
    assert hf == pytest.approx(PAPER_HEADING, abs=1e-9)
    theta = traj.state(np.linspace(0, duration, 301))[0][:, 2]
    np.testing.assert_allclose(theta, PAPER_HEADING, atol=1e-6)
    shaped = rest_to_rest((0, 0), goal, duration, heading0=0.0, headingf=-0.5)
    np.testing.assert_allclose(heading_at_rest(shaped), (0.0, -0.5), atol=1e-9)
    # a tiny move with prescribed headings stays tiny (no millimetre-sized loop)
    reach = np.abs(shaped(np.linspace(0, duration, 301))).max()
    assert reach < 3 * size


def test_follower_slots_stay_where_the_leader_faces():
    """A 1e-9 m leader move used to swing a follower's slot to the front at the stop; a
    leader that does not move at all keeps the slots behind its given heading."""
    from flatlab.formation import Follower, Formation
    from flatlab.tracking import FlatGains

    g = FlatGains.from_pairs([2, 1], [9, 6])
    for size, duration in ((1e-9, 2.0), (1e-9, 15.0), (1.0, 5e4), (1.5, 15.0)):
        fm = Formation(rest_to_rest((0, 0), (size, 0), duration), g, [Follower("f", 0.5, 0.0, g)])
        t = np.linspace(-1.0, duration + 1.0, 2001)
        lead, slot = fm.planned_jets(t, 2)[:, 0, :, 0], fm.planned_jets(t, 2)[:, 1, :, 0]
        behind = lead[:, 0] - slot[:, 0]
        np.testing.assert_allclose(behind, 0.5, rtol=1e-9)
        np.testing.assert_allclose(slot[:, 1], 0.0, atol=1e-12)
    still = Formation(rest_to_rest((1.0, 1.0), (1.0, 1.0), 10.0, heading0=math.pi / 2), g,
                      [Follower("f", 0.5, 0.0, g), Follower("g", 1.0, 0.3, g)])
    jets = still.planned_jets(np.linspace(-1, 11, 97), 2)
    np.testing.assert_allclose(jets[:, 1, :, 0], np.broadcast_to([1.0, 0.5], (97, 2)),
                               atol=1e-12)
    np.testing.assert_allclose(jets[:, 2, :, 0],
                               np.broadcast_to([1.0 + math.sin(0.3), 1.0 - math.cos(0.3)],
                                               (97, 2)), atol=1e-12)
    assert np.all(jets[..., 1:] == 0.0)  # nobody moves


@pytest.mark.parametrize("goal", [(0.0, 0.0), (1e-300, 0.0)])
def test_a_formation_with_nothing_to_do_stays_put(goal):
    from flatlab.formation import Follower, Formation
    from flatlab.simulate import simulate_formation
    from flatlab.tracking import FlatGains

    g = FlatGains.from_pairs([2, 1], [9, 6])
    fm = Formation(rest_to_rest((0.0, 0.0), goal, 15.0), g, [Follower("f", 0.52, 0.2276, g)])
    res = simulate_formation(fm, dt=0.05)
    assert np.all(np.isfinite(res.state))
    np.testing.assert_array_equal(res.state, np.broadcast_to(res.state[0], res.state.shape))
    assert res.state[0, 0, 2] == REST_HEADING
    np.testing.assert_allclose(res.state[0, 1, :2],
                               [-0.52 * math.cos(0.2276), -0.52 * math.sin(0.2276)], atol=1e-15)


@pytest.mark.parametrize("goal, duration", [("[0.0, 0.0]", "15.0"), ("[1e-300, 0.0]", "15.0"),
                                            ("[1.5, 0.5]", "5e4")])
def test_scenarios_with_degenerate_plans_build_a_finite_start(goal, duration):
    """These said "initial must be finite" although no initial was given."""
    from flatlab.run import _initial, scenario_formation
    from flatlab.scenario import loads_scenario

    sc = loads_scenario(f"duration = {duration}\n[leader]\nstart = [0.0, 0.0]\ngoal = {goal}\n"
                        "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n[[followers]]\n"
                        'name = "f1"\ndistance = 0.52\nbearing = 0.2276\n'
                        "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n")
    x0 = _initial(sc, scenario_formation(sc))
    assert np.all(np.isfinite(x0))
    expected = REST_HEADING if duration == "15.0" else PAPER_HEADING
    np.testing.assert_allclose(x0[:, 2], expected, atol=1e-12)
