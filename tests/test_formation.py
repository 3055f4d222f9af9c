"""Leader-follower geometry, formation structure, planned references and formation runs."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flatlab import paper
from flatlab.formation import (
    Follower,
    Formation,
    separation_bearing,
    slot_position,
    wrap_angle,
)
from flatlab.run import run_scenario
from flatlab.scenario import load_scenario
from flatlab.simulate import (
    FormationResult,
    formation_initial_state,
    simulate_formation,
    simulate_open_loop,
)
from flatlab.tracking import ControllerConfig, FlatGains
from flatlab.trajectory import PolynomialTrajectory, rest_to_rest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
G = FlatGains.from_pairs((4.0, 4.0), (4.0, 4.0))
MM, MRAD = 1e-3, 1e-3

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
angles = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
distances = st.floats(1e-3, 10.0, allow_nan=False, allow_infinity=False)


def paper_straight():
    return rest_to_rest((0.0, 0.0), (1.5, 0.5), 15.0)


def curved7():
    return rest_to_rest((0.0, 0.0), (1.5, 0.5), 15.0, heading0=0.0, headingf=1.0)


# --- geometry ---------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(finite, finite, angles, distances, angles)
def test_separation_bearing_inverts_slot_position(px, py, theta, dist, bearing):
    p = np.array([px, py])
    slot = slot_position(p, theta, dist, bearing)
    d, b = separation_bearing(p, slot, theta)
    assert d == pytest.approx(dist, rel=1e-9, abs=1e-9)
    assert -np.pi < b <= np.pi
    assert abs(wrap_angle(b - bearing)) < 1e-7 / min(dist, 1.0)


@settings(max_examples=200, deadline=None)
@given(finite, finite, finite, finite, angles)
def test_slot_position_inverts_separation_bearing(px, py, fx, fy, theta):
    assume(math.hypot(px - fx, py - fy) > 1e-3)
    p, f = np.array([px, py]), np.array([fx, fy])
    d, b = separation_bearing(p, f, theta)
    np.testing.assert_allclose(slot_position(p, theta, d, b), f, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(-3.0, 3.0), distances, st.floats(-3.0, 3.0))
def test_paper_eq9_is_not_the_inverse_of_eq10(px, py, theta, dist, bearing):
    """Eq. (9), pi - atan2(yi - yj, xi - xj) - theta_j, returns -phi - 2 theta on eq. (10)."""
    xj, yj = px, py
    xi, yi = slot_position(np.array([px, py]), theta, dist, bearing)
    eq9 = np.pi - math.atan2(yi - yj, xi - xj) - theta
    assert abs(wrap_angle(eq9 - (-bearing - 2.0 * theta))) < 1e-7 / min(dist, 1.0)
    _, ours = separation_bearing(np.array([xj, yj]), np.array([xi, yi]), theta)
    assert abs(wrap_angle(ours - bearing)) < 1e-7 / min(dist, 1.0)


def test_paper_eq9_differs_from_phi_on_table2_numbers():
    theta, dist, phi = 0.3, 0.52, 0.2276
    xi, yi = slot_position(np.array([0.0, 0.0]), theta, dist, phi)
    eq9 = wrap_angle(np.pi - math.atan2(yi, xi) - theta)
    assert eq9 == pytest.approx(-phi - 2 * theta)
    assert abs(eq9 - phi) > 1.0
    assert separation_bearing(np.zeros(2), np.array([xi, yi]), theta)[1] == pytest.approx(phi)


def test_slot_position_is_eq10_and_vectorised():
    parent = np.array([[1.0, 2.0], [0.0, 0.0]])
    theta = np.array([0.0, np.pi / 2])
    out = slot_position(parent, theta, np.array([1.0, 2.0]), np.array([0.0, 0.0]))
    np.testing.assert_allclose(out, [[0.0, 2.0], [0.0, -2.0]], atol=1e-15)
    # positive bearing: behind-right of the heading
    right = slot_position(np.zeros(2), 0.0, 1.0, 0.5)
    assert right[0] < 0 and right[1] < 0


# --- validation -------------------------------------------------------------------------------


def _fm(followers, **kw):
    return Formation(paper_straight(), G, followers, **kw)


def test_unknown_leader_is_rejected_with_its_name():
    with pytest.raises(ValueError, match="'a'.*unknown robot 'ghost'"):
        _fm([Follower("a", 0.5, 0.0, G, leader="ghost")])


def test_cycle_is_rejected_and_named():
    with pytest.raises(ValueError, match="cycle") as exc:
        _fm([Follower("a", 0.5, 0.0, G, leader="b"), Follower("b", 0.5, 0.0, G, leader="a")])
    assert "a -> b -> a" in str(exc.value) or "b -> a -> b" in str(exc.value)
    with pytest.raises(ValueError, match="a -> a"):
        _fm([Follower("a", 0.5, 0.0, G, leader="a")])


def test_cycle_reached_through_a_tail_names_the_cycle():
    with pytest.raises(ValueError, match="cycle") as exc:
        _fm(
            [
                Follower("d", 0.5, 0.0, G, leader="a"),
                Follower("a", 0.5, 0.0, G, leader="b"),
                Follower("b", 0.5, 0.0, G, leader="a"),
            ]
        )
    assert "a -> b -> a" in str(exc.value)


@pytest.mark.parametrize(
    "followers, leader_name",
    [
        ([Follower("a", 0.5, 0.0, G), Follower("a", 0.6, 0.1, G)], "leader"),
        ([Follower("boss", 0.5, 0.0, G, leader="boss")], "boss"),
    ],
)
def test_duplicate_names_are_rejected(followers, leader_name):
    with pytest.raises(ValueError, match="unique"):
        _fm(followers, leader_name=leader_name)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"bearing_frame": "follwer"}, "bearing_frame"),
        ({"reference": "actual"}, "reference"),
        ({"v_floor": 0.0}, "v_floor"),
    ],
)
def test_bad_options_are_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        _fm([Follower("a", 0.5, 0.0, G)], **kw)


@pytest.mark.parametrize("distance", [0.0, -0.5, math.nan, math.inf])
def test_follower_distance_must_be_positive_and_finite(distance):
    with pytest.raises(ValueError, match="distance"):
        Follower("a", distance, 0.0, G)


@pytest.mark.parametrize("bearing", [math.nan, math.inf])
def test_follower_bearing_must_be_finite(bearing):
    with pytest.raises(ValueError, match="bearing"):
        Follower("a", 0.5, bearing, G)


def test_follower_name_must_be_a_nonempty_string():
    with pytest.raises(ValueError, match="name"):
        Follower("", 0.5, 0.0, G)


# --- structure --------------------------------------------------------------------------------


@pytest.mark.parametrize("perm", [(0, 1, 2, 3), (3, 2, 1, 0), (2, 0, 3, 1), (1, 3, 0, 2)])
def test_dependency_order_for_chains_in_any_file_order(perm):
    spec = [
        Follower("a", 0.5, 0.1, G),
        Follower("b", 0.6, 0.2, G, leader="a"),
        Follower("c", 0.7, 0.3, G, leader="b"),
        Follower("e", 0.8, 0.4, G),
    ]
    fm = _fm([spec[i] for i in perm])
    names = fm.names
    assert names[0] == "leader" and sorted(names[1:]) == ["a", "b", "c", "e"]
    pos = {n: i for i, n in enumerate(names)}
    assert pos["a"] < pos["b"] < pos["c"]
    parent = fm.parent
    expect_parent = {
        "leader": -1,
        "a": pos["leader"],
        "b": pos["a"],
        "c": pos["b"],
        "e": pos["leader"],
    }
    assert [int(parent[pos[n]]) for n in names] == [expect_parent[n] for n in names]
    assert all(parent[i] < i for i in range(1, len(names)))
    depth = {n: int(fm.depth[pos[n]]) for n in names}
    assert depth == {"leader": 0, "a": 1, "b": 2, "c": 3, "e": 1}
    levels = [sorted(names[i] for i in lv) for lv in fm.levels]
    assert levels == [["leader"], ["a", "e"], ["b"], ["c"]]
    by_name = {f.name: f for f in spec}
    np.testing.assert_array_equal(fm.distances[1:], [by_name[n].distance for n in names[1:]])
    np.testing.assert_array_equal(fm.bearings[1:], [by_name[n].bearing for n in names[1:]])
    assert np.isnan(fm.distances[0]) and np.isnan(fm.bearings[0])
    assert fm.n_robots == 5 and fm.rho0.shape == fm.rho1.shape == (5, 2)


def test_gains_follow_the_dependency_order():
    g1, g2 = FlatGains.from_pairs((1, 2), (3, 4)), FlatGains.from_pairs((5, 6), (7, 8))
    fm = _fm([Follower("b", 0.5, 0.0, g2, leader="a"), Follower("a", 0.5, 0.0, g1)])
    assert fm.names == ("leader", "a", "b")
    np.testing.assert_array_equal(fm.rho0, [[4, 4], [1, 3], [5, 7]])
    np.testing.assert_array_equal(fm.rho1, [[4, 4], [2, 4], [6, 8]])


# --- planned references -----------------------------------------------------------------------


INTERIOR = np.linspace(2.0, 13.0, 12)


def _heading(vx, vy):
    return np.arctan2(vy, vx)


def test_paper_follower_references_are_slots_of_the_leader_plan():
    fm = paper.formation()
    J = fm.planned_jets(INTERIOR, 2)
    lead = fm.trajectory.flag(INTERIOR, 2)
    np.testing.assert_allclose(J[:, 0], lead, atol=1e-15)
    theta = fm.trajectory.state(INTERIOR)[0][:, 2]
    for i in (1, 2):
        slot = slot_position(lead[..., 0], theta, fm.distances[i], fm.bearings[i])
        np.testing.assert_allclose(J[:, i, :, 0], slot, atol=1e-12)
        # straight path: the slot moves with the leader's velocity and acceleration
        np.testing.assert_allclose(J[:, i, :, 1:], lead[..., 1:], atol=1e-12)


def _fd_check(fm, t, order=2, h=1e-4):
    """k-th derivative of every planned reference against central differences of the (k-1)-th."""
    J = fm.planned_jets(t, order + 1)
    Jp, Jm = fm.planned_jets(t + h, order + 1), fm.planned_jets(t - h, order + 1)
    for k in range(1, order + 1):
        fd = (Jp[..., k - 1] - Jm[..., k - 1]) / (2 * h)
        scale = 1.0 + np.abs(J[..., k]).max()
        np.testing.assert_allclose(J[..., k], fd, atol=1e-6 * scale, err_msg=f"order {k}")


def test_planned_derivatives_match_finite_differences_paper():
    _fd_check(paper.formation(), INTERIOR)


def test_planned_derivatives_match_finite_differences_curved_chain():
    fm = Formation(
        curved7(), G, [Follower("b", 0.4, -0.3, G, leader="a"), Follower("a", 0.5, 0.4, G)]
    )
    assert list(fm.depth) == [0, 1, 2]
    _fd_check(fm, INTERIOR)
    J = fm.planned_jets(INTERIOR, 2)
    # the depth-2 reference is the slot of the depth-1 follower's planned motion at its heading
    a, b = J[:, 1], J[:, 2]
    assert np.hypot(a[:, 0, 1], a[:, 1, 1]).min() > 0.02  # a moves: its heading is defined
    slot = slot_position(a[..., 0], _heading(a[:, 0, 1], a[:, 1, 1]), 0.4, -0.3)
    np.testing.assert_allclose(b[..., 0], slot, atol=1e-12)
    # and a is the slot of the leader at the leader's heading (which turns: a != leader + const)
    lead = fm.trajectory.flag(INTERIOR, 1)
    th = _heading(lead[:, 0, 1], lead[:, 1, 1])
    assert np.ptp(th) > 0.3
    np.testing.assert_allclose(a[..., 0], slot_position(lead[..., 0], th, 0.5, 0.4), atol=1e-12)


def test_planned_jets_leave_no_nan_up_to_the_requested_order():
    fm = Formation(
        curved7(),
        G,
        [
            Follower("a", 0.5, 0.4, G),
            Follower("b", 0.4, 0.0, G, "a"),
            Follower("c", 0.3, 0.0, G, "b"),
        ],
    )
    t = np.linspace(-1.0, 17.0, 73)
    for order in (1, 2, 3):
        J = fm.planned_jets(t, order)
        assert J.shape == (len(t), 4, 2, order + 1)
        assert np.all(np.isfinite(J))


def test_planned_positions_with_order_zero():
    fm = paper.formation()
    t = np.array([0.0, 7.0, 15.0])
    J0 = fm.planned_jets(t, 0)
    assert J0.shape == (3, 3, 2, 1)
    np.testing.assert_allclose(J0[..., 0], fm.planned_jets(t, 2)[..., 0], atol=1e-12)


def _start_heading_free():
    """Degree-7 plan with a goal heading only: zero jerk at t0, the snap sets the heading."""
    return rest_to_rest((0.0, 0.0), (1.5, 0.5), 15.0, headingf=1.0)


@pytest.mark.parametrize("plan", ["quintic", "start_heading_free"])
def test_planned_positions_do_not_depend_on_the_requested_order(plan):
    tr = paper_straight() if plan == "quintic" else _start_heading_free()
    fm = Formation(tr, G, [Follower("a", 0.5, 0.0, G), Follower("b", 0.4, 0.3, G, "a")])
    t = np.array([0.0, 1e-3, 7.5, 15.0, 16.0])
    ref = fm.planned_jets(t, 4)[..., 0]
    for order in (1, 2, 3):
        np.testing.assert_allclose(
            fm.planned_jets(t, order)[..., 0], ref, atol=1e-6, err_msg=f"order {order}"
        )


def test_default_start_is_on_the_reference_for_a_goal_heading_only_plan():
    fm = Formation(_start_heading_free(), G, [Follower("a", 0.5, 0.0, G)])
    r = simulate_formation(fm, dt=0.01, duration=1.0)
    assert r.tracking_error[0].max() < 1e-9


def test_rest_extension_beyond_tf_and_before_t0():
    fm = paper.formation()
    ends = fm.planned_jets(np.array([0.0, 15.0]), 2)
    out = fm.planned_jets(np.array([-2.0, 16.0, 30.0]), 2)
    np.testing.assert_allclose(out[0], ends[0], atol=1e-15)
    np.testing.assert_allclose(out[1], ends[1], atol=1e-15)
    np.testing.assert_allclose(out[2], ends[1], atol=1e-15)
    np.testing.assert_allclose(out[..., 1:], 0.0, atol=1e-14)


def test_final_slot_is_continuous_at_tf_on_a_curved_plan():
    """At tf the heading is the stopping limit: the slot does not jump there."""
    fm = Formation(curved7(), G, [Follower("a", 0.5, 0.4, G), Follower("b", 0.4, 0.0, G, "a")])
    J = fm.planned_jets(np.array([15.0 - 1e-4, 15.0, 15.5]), 2)[..., 0]
    np.testing.assert_allclose(J[0], J[1], atol=1e-4)  # a wrong rest heading moves it ~0.3 m
    np.testing.assert_allclose(J[2], J[1], atol=1e-15)


def _moving_turning_end():
    start = np.zeros((2, 3))
    end = np.array([[1.0, 0.2, 0.0], [1.0, 0.1, 0.05]])  # position, velocity, acceleration
    return PolynomialTrajectory.from_boundary(0.0, 5.0, start, end)


def test_constant_velocity_extension_beyond_tf_keeps_velocity_and_zeroes_acceleration():
    fm = Formation(_moving_turning_end(), G, [Follower("a", 0.5, 0.3, G)])
    at_tf = fm.planned_jets(np.array([5.0]), 2)[0]
    later = fm.planned_jets(np.array([7.0]), 2)[0]
    assert np.hypot(*at_tf[:, :, 1].T).min() > 0.1 and abs(at_tf[0, 1, 2]) > 0.01  # moving, turning
    # the leader moves on at constant velocity; its followers keep their slots on it
    # (test_references_stay_on_their_slots_beyond_tf), at its now constant heading
    np.testing.assert_allclose(later[0, :, 0], at_tf[0, :, 0] + 2.0 * at_tf[0, :, 1], atol=1e-12)
    np.testing.assert_allclose(later[..., 1], np.broadcast_to(at_tf[0, :, 1], (2, 2)), atol=1e-12)
    np.testing.assert_allclose(later[..., 2], 0.0, atol=1e-15)
    # the leader's extension is its polynomial's own extension
    np.testing.assert_allclose(later[0], fm.trajectory.flag(7.0, 2), atol=1e-12)


def test_references_stay_on_their_slots_beyond_tf():
    fm = Formation(_moving_turning_end(), G, [Follower("a", 0.5, 0.3, G)])
    t = np.array([5.0, 6.0, 7.0])
    J = fm.planned_jets(t, 1)
    theta = fm.trajectory.state(t)[0][:, 2]
    state = np.concatenate([J[..., 0], np.broadcast_to(theta[:, None, None], (3, 2, 1))], -1)
    derr, berr = fm.formation_errors(state)
    np.testing.assert_allclose(derr, 0.0, atol=1e-9)
    np.testing.assert_allclose(berr, 0.0, atol=1e-9)


@pytest.mark.parametrize("frame", ["leader", "follower"])
def test_formation_errors_vanish_on_the_slots(frame):
    fm = Formation(
        curved7(),
        G,
        [Follower("a", 0.5, 0.4, G), Follower("b", 0.4, -0.3, G, "a"), Follower("c", 0.6, -0.2, G)],
        bearing_frame=frame,
    )
    J = fm.planned_jets(INTERIOR, 1)
    heading = _heading(J[..., 0, 1], J[..., 1, 1])  # each robot's planned heading
    if frame == "follower":  # own-heading geometry: slots built with the follower's heading
        par = fm.parent
        pos = J[..., 0].copy()
        for i in range(1, fm.n_robots):
            heading[:, i] = heading[:, par[i]]
            pos[:, i] = slot_position(
                pos[:, par[i]], heading[:, i], fm.distances[i], fm.bearings[i]
            )
    else:
        pos = J[..., 0]
    state = np.concatenate([pos, heading[..., None]], -1)
    derr, berr = fm.formation_errors(state)
    np.testing.assert_allclose(derr, 0.0, atol=1e-12)
    np.testing.assert_allclose(berr, 0.0, atol=1e-12)
    # and are the displacement along the separation when a follower is moved
    state[:, 1, :2] += 0.01 * (state[:, 1, :2] - state[:, 0, :2]) / 0.5
    derr, _ = fm.formation_errors(state)
    np.testing.assert_allclose(derr[:, 1], 0.01, atol=1e-12)


# --- formation simulations --------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_run():
    return simulate_formation(paper.formation(), initial=paper.table2_initial_poses(), dt=0.01)


def test_paper_formation_converges(paper_run):
    r = paper_run
    assert r.names == ("leader", "follower1", "follower2")
    assert r.t[-1] == pytest.approx(15.0)
    assert np.all(np.abs(r.distance_error[-1, 1:]) < MM)
    assert np.all(np.abs(r.bearing_error[-1, 1:]) < MRAD)
    assert np.all(r.final_error < MM)
    # it did start off its references: Table 2 is not on the slots of the path heading
    assert np.all(r.tracking_error[0, 1:] > 0.1)
    assert np.abs(r.distance_error[0, 1:]).max() > 0.01


def test_paper_formation_result_shapes_and_finiteness(paper_run):
    r = paper_run
    n = len(r.t)
    assert isinstance(r, FormationResult)
    assert n == 1501
    assert r.state.shape == (n, 3, 4)
    assert r.inputs.shape == (n, 3, 2)
    assert r.reference.shape == (n, 3, 2, 3)
    assert r.error.shape == (n, 3, 2)
    assert r.wheel_speeds.shape == (n, 3, 2)
    assert r.guarded.shape == r.clipped.shape == (n, 3)
    assert r.distance_error.shape == r.bearing_error.shape == (n, 3)
    assert r.tracking_error.shape == (n, 3)
    assert r.final_error.shape == r.max_error.shape == r.rms_error.shape == (3,)
    assert list(r.parent) == [-1, 0, 0]
    assert r.torques is None
    for a in (
        r.state,
        r.inputs,
        r.reference,
        r.error,
        r.wheel_speeds,
        r.distance_error,
        r.bearing_error,
    ):
        assert np.all(np.isfinite(a))
    np.testing.assert_allclose(r.error, r.reference[..., 0] - r.state[..., :2], atol=1e-15)
    np.testing.assert_array_equal(r.distance_error[:, 0], 0.0)
    np.testing.assert_array_equal(r.bearing_error[:, 0], 0.0)
    np.testing.assert_allclose(r.state[0, :, :3], paper.table2_initial_poses())


def test_paper_formation_converges_with_measured_references(paper_run):
    r = simulate_formation(
        paper.formation(reference="measured"), initial=paper.table2_initial_poses(), dt=0.01
    )
    assert np.all(np.abs(r.distance_error[-1, 1:]) < MM)
    assert np.all(np.abs(r.bearing_error[-1, 1:]) < MRAD)
    assert np.all(r.final_error < MM)
    assert np.all(np.isfinite(r.state))
    # the leader does not depend on the reference source; the followers' runs do
    np.testing.assert_allclose(r.state[:, 0], paper_run.state[:, 0], atol=1e-12)
    assert np.abs(r.state[:, 1:] - paper_run.state[:, 1:]).max() > 1e-4


def test_chain_example_converges_to_its_slots():
    fm, r = run_scenario(load_scenario(EXAMPLES / "chain.toml"))
    assert r.names == ("leader", "follower1", "follower2", "follower3")
    assert r.names[r.parent[3]] == "follower1"
    assert list(fm.depth) == [0, 1, 1, 2]
    assert np.abs(r.distance_error[0, 1:]).max() > 0.05  # starts off its slots
    assert np.all(np.abs(r.distance_error[-1]) < MM)
    assert np.all(np.abs(r.bearing_error[-1]) < MRAD)
    assert np.all(r.final_error < MM)


def test_python_chain_of_three_followers_converges():
    followers = [
        Follower("b", 0.4, 0.0, G, leader="a"),
        Follower("c", 0.6, -0.5, G),
        Follower("a", 0.5, 0.4, G),
    ]
    fm = Formation(rest_to_rest((0.0, 0.0), (3.0, 1.0), 20.0), G, followers)
    assert fm.names == ("leader", "c", "a", "b")
    x0 = formation_initial_state(fm)[:, :3]
    x0[1:] += [[-0.2, -0.1, 0.3], [-0.1, 0.2, -0.2], [-0.15, 0.15, 0.0]]
    r = simulate_formation(fm, initial=x0, dt=0.01)
    assert r.tracking_error[0, 1:].min() > 0.1
    assert np.all(np.abs(r.distance_error[-1]) < MM)
    assert np.all(np.abs(r.bearing_error[-1]) < MRAD)
    assert np.all(r.final_error < MM)


def test_depth2_follower_on_a_curved_plan_reaches_its_reference_after_a_hold():
    fm = Formation(curved7(), G, [Follower("a", 0.5, 0.4, G), Follower("b", 0.4, 0.0, G, "a")])
    r = simulate_formation(fm, dt=0.01, duration=25.0)
    assert np.all(np.isfinite(r.state))
    assert r.final_error[2] < MM
    assert r.max_error[0] < MM


# --- bearing_frame = "follower" ---------------------------------------------------------------


def test_follower_frame_on_slot_stays_on_slot_straight_path():
    """Followers on their slots with the leader's heading: both frames give the same run.

    Resolved with dt = 1 ms (see the xfail below for the default step) on the first 1.5 s,
    which include the low-speed phase where the own-heading loop is stiffest.
    """
    x0 = formation_initial_state(paper.formation())
    assert np.ptp(x0[:, 2]) == 0.0  # every robot starts with the leader's heading
    kw = {"initial": x0, "dt": 0.001, "duration": 1.5}
    own = simulate_formation(paper.formation(bearing_frame="follower"), **kw)
    lead = simulate_formation(paper.formation(), **kw)
    np.testing.assert_allclose(own.state, lead.state, atol=1e-9)
    np.testing.assert_allclose(own.reference, lead.reference, atol=1e-9)
    assert np.abs(own.distance_error).max() < 1e-9
    assert np.abs(own.bearing_error).max() < 1e-9
    assert own.max_error.max() < 1e-9


def test_follower_frame_on_slot_stays_on_slot_at_default_dt():
    # the default step of the follower frame (FOLLOWER_FRAME_DT) resolves its stiff loop
    x0 = formation_initial_state(paper.formation())
    own = simulate_formation(paper.formation(bearing_frame="follower"), initial=x0)
    assert own.t[1] - own.t[0] == pytest.approx(0.002)
    assert np.abs(own.bearing_error).max() < 1e-6
    assert np.abs(own.distance_error).max() < 1e-6


def test_frozen_follower_frame_at_dt_001_drifts_by_about_a_centimetre():
    # why the follower frame has its own default step: with the frozen approximation, at
    # 0.01 s on-slot followers drift; the complete law (omega a state) does not
    x0 = formation_initial_state(paper.formation())
    fm = paper.formation(bearing_frame="follower")
    frozen = simulate_formation(replace(fm, follower_frame_law="frozen"), initial=x0, dt=0.01)
    assert 1e-3 < np.abs(frozen.distance_error).max() < 5e-2
    own = simulate_formation(fm, initial=x0, dt=0.01)
    assert np.abs(own.distance_error).max() < 1e-9


def test_follower_frame_from_table2_start_differs_and_follower1_does_not_converge(paper_run):
    """Characterisation of the literal eq. (10) from Table 2's start (heading 0 assumed).

    The leader is unaffected; follower2 still settles near its slot; follower1 ends far from
    its reference, driving in reverse: the own-heading geometry does not converge here.
    """
    fm = paper.formation(bearing_frame="follower")
    r = simulate_formation(
        replace(fm, follower_frame_law="frozen"), initial=paper.table2_initial_poses(), dt=0.01,
        config=ControllerConfig(keep_direction=False),
    )
    assert np.all(np.isfinite(r.state))
    np.testing.assert_allclose(r.state[:, 0], paper_run.state[:, 0], atol=1e-12)
    assert np.abs(r.state[-1, 1:, :2] - paper_run.state[-1, 1:, :2]).max() > 0.1
    assert r.final_error[1] > 0.1
    assert abs(r.bearing_error[-1, 1]) > 1.0
    assert r.state[-1, 1, 3] < -0.1  # still moving, backwards, at t = 15 s
    assert r.final_error[2] < 5 * MM
    assert abs(r.distance_error[-1, 2]) < 5 * MM


# --- batch axis -------------------------------------------------------------------------------


def _batch_initial(B, seed=1):
    rng = np.random.default_rng(seed)
    base = paper.table2_initial_poses()
    return base + rng.normal(scale=[0.05, 0.05, 0.1], size=(B, 3, 3))


@pytest.mark.parametrize("B", [1, 4])
def test_batch_equals_separate_runs_planned(B):
    init = _batch_initial(B)
    fm = paper.formation()
    batch = simulate_formation(fm, initial=init, dt=0.01)
    n = len(batch.t)
    assert batch.state.shape == (n, B, 3, 4)
    assert batch.reference.shape == (n, B, 3, 2, 3)
    assert batch.inputs.shape == batch.error.shape == batch.wheel_speeds.shape == (n, B, 3, 2)
    assert batch.distance_error.shape == batch.guarded.shape == (n, B, 3)
    assert batch.final_error.shape == (B, 3)
    for b in range(B):
        one = simulate_formation(fm, initial=init[b], dt=0.01)
        for name in (
            "state",
            "inputs",
            "reference",
            "error",
            "wheel_speeds",
            "distance_error",
            "bearing_error",
        ):
            np.testing.assert_allclose(
                getattr(batch, name)[:, b], getattr(one, name), atol=1e-12, rtol=0, err_msg=name
            )
        np.testing.assert_array_equal(batch.guarded[:, b], one.guarded)


def test_batch_reference_has_the_batch_axis():
    init = _batch_initial(3)
    r = simulate_formation(paper.formation(), initial=init, dt=0.1, duration=1.0)
    assert r.reference.shape == (len(r.t), 3, 3, 2, 3)
    np.testing.assert_array_equal(r.reference[:, 2], r.reference[:, 0])  # planned: shared


@pytest.mark.parametrize("kw", [{"reference": "measured"}, {"bearing_frame": "follower"}])
def test_batch_of_one_equals_a_single_run_with_per_step_references(kw):
    init = _batch_initial(1, seed=3)
    fm = paper.formation(**kw)
    batch = simulate_formation(fm, initial=init, dt=0.01, duration=3.0)
    one = simulate_formation(fm, initial=init[0], dt=0.01, duration=3.0)
    assert batch.state.shape == (len(one.t), 1, 3, 4)
    np.testing.assert_allclose(batch.state[:, 0], one.state, atol=1e-12, rtol=0)
    np.testing.assert_allclose(batch.reference[:, 0], one.reference, atol=1e-12, rtol=0)


def test_batch_equals_separate_runs_measured():
    B = 4
    init = _batch_initial(B, seed=2)
    fm = paper.formation(reference="measured")
    batch = simulate_formation(fm, initial=init, dt=0.01, duration=4.0)
    assert np.all(np.isfinite(batch.state))
    for b in range(B):
        one = simulate_formation(fm, initial=init[b], dt=0.01, duration=4.0)
        np.testing.assert_allclose(batch.state[:, b], one.state, atol=1e-12, rtol=0)
        np.testing.assert_allclose(batch.reference[:, b], one.reference, atol=1e-12, rtol=0)


def test_initial_shape_is_checked():
    with pytest.raises(ValueError, match="initial"):
        simulate_formation(paper.formation(), initial=np.zeros((2, 3)), dt=0.1)
    with pytest.raises(ValueError, match="finite"):
        simulate_formation(paper.formation(), initial=np.full((3, 3), np.nan), dt=0.1)


def test_formation_initial_state_is_on_the_planned_references():
    fm = paper.formation()
    x0 = formation_initial_state(fm)
    ref0 = fm.planned_references(np.array([0.0]))[0]
    np.testing.assert_allclose(x0[:, :2], ref0[..., 0], atol=1e-15)
    np.testing.assert_allclose(x0[:, 2], math.atan2(0.5, 1.5), atol=1e-12)
    np.testing.assert_allclose(x0[:, 3], 0.0, atol=1e-12)
    batch = formation_initial_state(fm, np.zeros((5, 3, 3)))
    assert batch.shape == (5, 3, 4)
    np.testing.assert_array_equal(batch[..., :3], 0.0)


# --- open loop --------------------------------------------------------------------------------


def test_open_loop_without_perturbation_follows_the_plan():
    tr = paper_straight()
    t, poses = simulate_open_loop(tr, dt=0.01)
    assert poses.shape == (len(t), 1, 3)
    plan, _ = tr.state(t)
    assert np.hypot(*(poses[:, 0, :2] - plan[:, :2]).T).max() < 1e-6
    assert np.abs(wrap_angle(poses[:, 0, 2] - plan[:, 2])).max() < 1e-6


def test_open_loop_follows_a_curved_plan():
    tr = curved7()
    t, poses = simulate_open_loop(tr, dt=0.01)
    plan, _ = tr.state(t)
    # 1e-4, not 1e-6: the plan's omega is set to 0 at the rest points (its limit there is
    # ~0.024 rad/s on this plan), an O(dt) error in the first and last RK4 steps
    assert np.hypot(*(poses[:, 0, :2] - plan[:, :2]).T).max() < 1e-4


@pytest.mark.parametrize("k", [0.8, 1.0, 1.25])
def test_open_loop_wheel_scale_scales_the_straight_line(k):
    tr = paper_straight()
    heading = math.atan2(0.5, 1.5)
    _, poses = simulate_open_loop(tr, dt=0.01, initial=[[0.0, 0.0, heading]], wheel_scale=[(k, k)])
    np.testing.assert_allclose(poses[-1, 0, :2], [1.5 * k, 0.5 * k], atol=1e-6)
    assert poses[-1, 0, 2] == pytest.approx(heading, abs=1e-9)


def test_open_loop_batches_over_wheel_scales():
    tr = paper_straight()
    heading = math.atan2(0.5, 1.5)
    scales = np.array([[[0.9, 0.9]], [[1.1, 1.1]]])  # (batch, robots, 2)
    _, poses = simulate_open_loop(tr, dt=0.01, initial=[[0.0, 0.0, heading]], wheel_scale=scales)
    assert poses.shape[1:] == (2, 1, 3)
    np.testing.assert_allclose(poses[-1, :, 0, :2], [[1.35, 0.45], [1.65, 0.55]], atol=1e-6)


def test_open_loop_unequal_wheels_curve_away():
    tr = paper_straight()
    _, poses = simulate_open_loop(tr, dt=0.01, wheel_scale=[(1.05, 0.95)])
    assert poses[-1, 0, 2] > math.atan2(0.5, 1.5) + 0.1  # right wheel faster: turns left
