"""Waypoint routes as a geometric curve driven with the quintic timing law.

The property chains of followers need: every time rate of the route's
geometry (heading, curvature) vanishes with the speed at each rest, as on a
circle, so a follower's slot, and its own follower's slot, never turn or jump
while at rest. The routes here are made up for these tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from checks import assert_jets_match_differences

from flatlab.jets import heading_jet
from flatlab.paths import circle, waypoints

ROUTES = {
    "three_stops_timed": lambda: waypoints(
        [[0, 0], [1, 0.3], [2, 0.1], [3, 0.5], [3.8, 0.4]],
        45.0,
        times=[0, 12, 22, 35, 45],
        stop_at=[1, 2, 3],
    ),
    "two_cusps": lambda: waypoints(
        [[0, 0], [1.4, 0.2], [0.8, 0.6], [1.8, 1.0]], 40.0, stop_at=[1, 2]
    ),
    "no_stop_headings": lambda: waypoints(
        [[0, 0], [0.7, 0.6], [1.5, -0.2], [2.0, 0.4]], 30.0, start_heading=-0.4, goal_heading=1.2
    ),
}


def curvature_and_rate(path, t):
    """Signed curvature of the flat output and its time derivative (exact jets)."""
    f = path.flag(t, 4)
    th = heading_jet(f[..., 0, :], f[..., 1, :], rest_tol=0.0)
    speed = np.hypot(f[..., 0, 1], f[..., 1, 1])
    kappa = th[..., 1] / speed
    dspeed = (f[..., 0, 1] * f[..., 0, 2] + f[..., 1, 1] * f[..., 1, 2]) / speed
    return kappa, (th[..., 2] - kappa * dspeed) / speed


@pytest.mark.parametrize("name", list(ROUTES))
def test_high_order_jets_match_finite_differences(name):
    """The composed jets (curve derivatives with the timing law's) up to the 6th order."""
    p = ROUTES[name]()
    t = np.linspace(p.t0 + 0.4, p.tf - 0.4, 23)
    t = t[np.min(np.abs(t[:, None] - p.rest_times[None, :]), axis=1) > 0.2]
    t = t[np.min(np.abs(t[:, None] - p.times[None, :]), axis=1) > 0.05]  # (knots)
    assert_jets_match_differences(p, t, 6, 1e-4)


@pytest.mark.parametrize("name", list(ROUTES))
def test_curvature_per_unit_length_stays_bounded_at_every_rest(name):
    """d kappa / d sigma = (d kappa / dt) / speed stays bounded approaching each rest.

    So d kappa / dt vanishes with the speed, as on a circle. The former spline in
    time gave 1e4 - 7e4 /m^2 at 0.05 s from these rests (growing like 1 / speed).
    """
    p = ROUTES[name]()
    for t_r in p.rest_times:
        for side in (-1, 1):
            if not p.t0 <= t_r + side * 0.5 <= p.tf:
                continue
            t = t_r + side * np.array([0.5, 0.2, 0.1, 0.05])
            f = p.flag(t, 1)
            kappa, rate = curvature_and_rate(p, t)
            per_length = np.abs(rate) / np.hypot(f[..., 0, 1], f[..., 1, 1])
            assert np.all(np.isfinite(kappa)) and np.abs(kappa).max() < 10.0
            assert per_length.max() < 5.0, (t_r, side, per_length)
            assert per_length[-1] <= 1.1 * per_length[0] + 0.05, (t_r, side, per_length)
    # a circle: constant curvature, no rate at all
    c = circle((0, 0.7), 0.7, 40.0)
    _, rate = curvature_and_rate(c, np.array([0.5, 0.05]))
    np.testing.assert_allclose(rate, 0.0, atol=1e-12)


def test_a_forward_stop_keeps_heading_and_curvature_continuous():
    p = ROUTES["three_stops_timed"]()
    for t_r in p.rest_times[1:-1]:
        eps = 1e-3
        k_before, _ = curvature_and_rate(p, np.array([t_r - eps]))
        k_after, _ = curvature_and_rate(p, np.array([t_r + eps]))
        assert abs(k_before[0] - k_after[0]) < 1e-3
        th = p.state(np.array([t_r - eps, t_r, t_r + eps]))[0][:, 2]
        assert np.ptp(th) < 1e-5
        assert p.direction(np.array([t_r - 1.0, t_r + 1.0])).tolist() == [1.0, 1.0]


def test_ends_and_cusps_have_zero_curvature():
    p = ROUTES["two_cusps"]()
    assert p.direction(np.array([1.0, 20.0, 39.0])).tolist() == [1.0, -1.0, 1.0]
    for t_r in p.rest_times:
        for side in (-1, 1):
            if p.t0 <= t_r + side * 1e-3 <= p.tf:
                kappa, _ = curvature_and_rate(p, np.array([t_r + side * 1e-3]))
                assert abs(kappa[0]) < 1e-3
        # heading kept through each cusp
        if p.t0 < t_r < p.tf:
            th = p.state(np.array([t_r - 1e-3, t_r + 1e-3]))[0][:, 2]
            assert abs(math.remainder(th[1] - th[0], 2 * math.pi)) < 1e-4


def test_goal_heading_on_a_reversed_last_leg_is_the_robots_heading():
    """Backing into the goal: the robot ends with goal_heading (not goal_heading + pi)."""
    p = waypoints([[0, 0], [1.2, 0], [0.3, 0.3]], 20.0, stop_at=[1], goal_heading=-0.2)
    assert p.direction(np.array([p.tf])).tolist() == [-1.0]
    state, _ = p.state(np.array([p.tf - 0.5, p.tf]))
    assert state[0, 3] < 0
    assert state[1, 2] == pytest.approx(-0.2, abs=1e-9)
    # ... and forwards the same key means the heading too
    q = waypoints([[0, 0], [1.2, 0.3]], 20.0, goal_heading=0.6, start_heading=-0.3)
    np.testing.assert_allclose(q.state(np.array([q.t0, q.tf]))[0][:, 2], [-0.3, 0.6], atol=1e-9)


def test_waypoints_reached_at_their_times_on_a_route_with_stops_and_cusps():
    p = ROUTES["two_cusps"]()
    np.testing.assert_allclose(p(p.times), p.points, atol=1e-12)
    q = ROUTES["three_stops_timed"]()
    np.testing.assert_allclose(q(np.array([0.0, 12.0, 22.0, 35.0, 45.0])), q.points, atol=1e-12)
