"""Leader paths (flatlab.paths): geometry, exact derivatives, rest ends, direction, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from checks import assert_jets_match_differences

from flatlab import FlatGains, Follower, Formation, simulate_formation
from flatlab.formation import slot_position
from flatlab.paths import (
    FlatPath,
    circle,
    guard_direction,
    lemniscate,
    smooth_step,
    waypoints,
)
from flatlab.trajectory import feasibility, rest_to_rest

PATHS = {
    "circle": lambda: circle((0.2, -0.1), 0.6, 24.0),
    "circle-cw-2laps": lambda: circle((0, 0), 0.4, 40.0, laps=2, direction="cw", start_angle=0.3),
    "lemniscate": lambda: lemniscate((0.5, 0.5), 0.8, 36.0),
    "waypoints": lambda: waypoints([[0, 0], [1, 0.5], [2, 0], [2.5, 1]], 25.0),
    "cusp": lambda: waypoints([[0, 0], [1.2, 0.0], [0.4, 0.4]], 20.0, stop_at=[1]),
    "headings": lambda: waypoints([[0, 0], [1, 1]], 12.0, start_heading=0.0, goal_heading=0.0),
}


@pytest.mark.parametrize("name", list(PATHS))
def test_derivatives_match_finite_differences(name):
    p = PATHS[name]()
    t = np.linspace(p.t0 + 0.3, p.tf - 0.3, 41)
    t = t[np.min(np.abs(t[:, None] - p.rest_times[None, :]), axis=1) > 0.05]
    assert_jets_match_differences(p, t, 3, 1e-5)


@pytest.mark.parametrize("name", list(PATHS))
def test_every_path_starts_and_ends_at_rest_and_is_a_flat_path(name):
    p = PATHS[name]()
    assert isinstance(p, FlatPath)
    ends = p.flag(np.array([p.t0, p.tf]), 2)
    np.testing.assert_allclose(ends[..., 1:], 0.0, atol=1e-12)
    state, inputs = p.state(np.linspace(p.t0, p.tf, 201))
    assert np.all(np.isfinite(state)) and np.all(np.isfinite(inputs))
    assert state[0, 3] == 0.0 and state[-1, 3] == 0.0
    # beyond the ends: held at rest
    out = p.flag(np.array([p.t0 - 1.0, p.tf + 1.0]), 2)
    np.testing.assert_allclose(out, ends, atol=1e-12)


def test_smooth_step_is_the_papers_quintic_on_a_straight_line():
    # p0 + (pf - p0) s(t/T) is eq. (23)-(24)'s rest-to-rest quintic
    T = 15.0
    t = np.linspace(0, T, 31)
    s = smooth_step(t / T, 0)[..., 0]
    line = np.array([1.5, 0.5])[None, :] * s[:, None]
    np.testing.assert_allclose(line, rest_to_rest([0, 0], [1.5, 0.5], T)(t), atol=1e-12)


def test_circle_geometry():
    c = circle((0.2, -0.1), 0.6, 24.0)
    xy = c(np.linspace(0, 24, 301))
    np.testing.assert_allclose(np.hypot(xy[:, 0] - 0.2, xy[:, 1] + 0.1), 0.6, atol=1e-12)
    np.testing.assert_allclose(xy[0], [0.2, -0.7], atol=1e-12)  # the bottom
    np.testing.assert_allclose(xy[-1], xy[0], atol=1e-12)
    state, _ = c.state(np.array([0.0, 12.0]))
    assert state[0, 2] == pytest.approx(0.0, abs=1e-12)  # ccw from the bottom: heading +x
    assert math.cos(state[1, 2]) == pytest.approx(-1.0, abs=1e-12)  # at the top, heading -x
    cw = circle((0, 0), 0.5, 20.0, direction="cw")
    assert math.cos(cw.state(np.array([0.0]))[0][0, 2]) == pytest.approx(-1.0, abs=1e-12)


def test_lemniscate_spans_center_plus_minus_size_and_returns():
    p = lemniscate((0.5, 0.5), 0.8, 36.0)
    xy = p(np.linspace(0, 36, 4001))
    assert xy[:, 0].max() == pytest.approx(1.3, abs=1e-6)
    assert xy[:, 0].min() == pytest.approx(-0.3, abs=1e-6)
    np.testing.assert_allclose(xy[[0, -1]], [[0.5, 0.5], [0.5, 0.5]], atol=1e-12)
    assert p.state(np.array([0.0]))[0][0, 2] == pytest.approx(math.pi / 4, abs=1e-12)


def test_waypoints_pass_through_points_at_their_times():
    pts = [[0, 0], [1, 0.5], [2, 0], [2.5, 1]]
    p = waypoints(pts, 25.0, times=[0, 8, 16, 25])
    np.testing.assert_allclose(p(np.array([0.0, 8.0, 16.0, 25.0])), pts, atol=1e-12)
    # default times: by arc length, increasing, 0 .. duration
    q = waypoints(pts, 25.0)
    assert q.times[0] == 0 and q.times[-1] == 25.0 and np.all(np.diff(q.times) > 0)
    np.testing.assert_allclose(q(q.times), pts, atol=1e-12)


def test_stop_at_rests_and_a_cusp_backs_up_with_the_heading_kept():
    p = PATHS["cusp"]()
    t_stop = p.times[1]
    flag = p.flag(np.array([t_stop]), 2)[0]
    np.testing.assert_allclose(flag[:, 1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(flag[:, 0], [1.2, 0.0], atol=1e-12)
    assert p.direction(np.array([t_stop - 1, t_stop + 1])).tolist() == [1.0, -1.0]
    state, _ = p.state(np.array([t_stop - 1e-3, t_stop, t_stop + 1e-3, t_stop + 2.0]))
    np.testing.assert_allclose(state[:2, 2], 0.0, atol=1e-9)  # heading kept through the cusp
    assert abs(state[2, 2]) < 1e-3  # and continuous after it
    assert state[0, 3] > 0 and state[2, 3] < 0 and state[3, 3] < 0  # signed v: backing up
    # the guard keeps the reverse sense while the second leg speeds up, free when it stops
    assert guard_direction(p, np.array([1.0, t_stop + 1.0, p.tf - 0.5])).tolist() == [1, -1, 0]


def test_forward_stop_keeps_the_direction():
    p = waypoints([[0, 0], [1, 0], [2, 0.5]], 20.0, stop_at=[1])
    assert p.direction(np.array([1.0, 19.0])).tolist() == [1.0, 1.0]


def test_headings_at_rest_ends():
    p = PATHS["headings"]()
    state, _ = p.state(np.array([0.0, 12.0]))
    np.testing.assert_allclose(state[:, 2], 0.0, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(points=[[0, 0]]), "at least 2"),
        (dict(points=[[0, 0], [0, 0], [1, 1]]), "coincide"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], stop_at=[0]), "stop_at index 0"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], stop_at=[2]), "stop_at index 2"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], stop_at=[1.5]), "integer"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], times=[0, 5, 4]), "strictly increasing"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], times=[0, 5, 9]), "end at duration"),
        (dict(points=[[0, 0], [1, 0], [2, 0]], times=[0, 10]), "3 finite numbers"),
    ],
)
def test_waypoint_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        waypoints(duration=10.0, **kwargs)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: circle((0, 0), 0.0, 10.0), "radius"),
        (lambda: circle((0, 0), 1.0, 10.0, laps=0), "laps"),
        (lambda: circle((0, 0), 1.0, 10.0, direction="up"), "direction"),
        (lambda: lemniscate((0, 0), -1.0, 10.0), "size"),
        (lambda: lemniscate((0, 0), 1.0, 10.0, laps=-1), "laps"),
    ],
)
def test_curve_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_feasibility_per_path_and_stretch():
    p = circle((0, 0), 0.6, 8.0)
    f = feasibility(p)
    assert f.peak_speed == pytest.approx(1.875 * 2 * math.pi * 0.6 / 8.0, rel=1e-4)
    slow = p.stretched(2.0)
    assert feasibility(slow).peak_wheel_speed == pytest.approx(f.peak_wheel_speed / 2, rel=1e-6)
    assert p.feasibility().peak_speed == f.peak_speed


G = FlatGains.from_pairs([2, 1], [9, 6])
GF = FlatGains.from_pairs([3, 2], [8, 5])


@pytest.mark.parametrize("name", ["circle", "lemniscate", "waypoints", "cusp"])
def test_formation_on_each_path_converges_from_actual_poses(name):
    p = PATHS[name]()
    fm = Formation(p, G, [Follower("f1", 0.4, 0.4, GF), Follower("f2", 0.4, -0.4, GF)])
    res = simulate_formation(fm, duration=p.duration + 5.0)
    X = res.state[-1]
    slots = slot_position(X[0, :2], X[0, 2], np.array([0.4, 0.4]), np.array([0.4, -0.4]))
    assert np.hypot(*(X[1:, :2] - slots).T).max() < 0.01
    assert np.hypot(*(X[0, :2] - p(np.array(p.tf)))) < 0.002
    sgn = p.direction(res.t)[:, None]
    assert (res.state[..., 3] * sgn).min() > -1e-3  # never against the plan's sense


def test_reverse_leg_slots_stay_on_the_same_side_of_the_leader():
    # on the reversed leg the leader's heading is kept, so a slot behind it stays behind
    p = PATHS["cusp"]()
    fm = Formation(p, G, [Follower("f1", 0.4, 0.0, GF)])
    t = np.array([p.times[1] - 2.0, p.times[1] + 0.5])
    jets = fm.planned_jets(t, 2)
    lead_x, f_x = jets[:, 0, 0, 0], jets[:, 1, 0, 0]
    assert np.all(f_x < lead_x)
