"""Chains of followers on every leader path kind: slots reached from the actual poses.

A second-level follower's planned slot is built from its parent's planned
heading. Near rest that heading must be the one the parent robot really ends
with (the limit of its own direction of motion), else the chain's tail ends
off its slot measured from the actual poses although every robot tracks its
reference. The scenarios are made up here (not the examples).
"""

from __future__ import annotations

import numpy as np
import pytest

from flatlab.paths import path_direction
from flatlab.run import run_scenario, scenario_formation
from flatlab.scenario import loads_scenario

GAINS = "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"

PATHS = {
    "circle_ccw": 'path = "circle"\ncenter = [0.0, 0.7]\nradius = 0.7\nlaps = 1\n'
    'start_angle = -1.5707963267948966\ndirection = "ccw"',
    "circle_cw": 'path = "circle"\ncenter = [0.2, -0.6]\nradius = 0.6\nlaps = 0.75\n'
    'start_angle = 1.2\ndirection = "cw"',
    "lemniscate": 'path = "lemniscate"\ncenter = [0.0, 0.0]\nsize = 0.9\nlaps = 1',
    "waypoints_stops": 'path = "waypoints"\npoints = [[0, 0], [0.9, 0.5], [1.6, 0.1], '
    "[2.3, 0.8]]\nstop_at = [1, 2]",
    "stop_and_reverse": 'path = "waypoints"\npoints = [[0, 0], [1.2, 0.2], [0.7, 0.6], '
    "[0.3, 0.7]]\nstop_at = [1]",
    "straight": "start = [0, 0]\ngoal = [1.4, -0.6]",
}


def chain_scenario(path: str, frame: str, reference: str, duration: float = 40.0) -> str:
    """Leader, two first-level followers and a chain of two behind one of them."""
    text = (
        f"duration = {duration}\nsettle = 4.0\n[leader]\n"
        "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"
        f'{path}\n[formation]\nbearing_frame = "{frame}"\nreference = "{reference}"\n'
    )
    followers = [
        ("a", "leader", 0.4, 0.5),
        ("b", "leader", 0.35, -0.4),
        ("c", "a", 0.3, 0.2),
        ("d", "c", 0.3, -0.3),
    ]
    for name, parent, dist, bearing in followers:
        text += (
            f'[[followers]]\nname = "{name}"\nleader = "{parent}"\ndistance = {dist}\n'
            f"bearing = {bearing}\n{GAINS}"
        )
    return text


def outcome(text: str):
    fm, res = run_scenario(loads_scenario(text))
    tr = fm.trajectory
    slot = fm.slot_errors(res.state[-1])
    goal = float(np.hypot(*(res.state[-1, 0, :2] - tr(np.array(tr.tf)))))
    return fm, res, slot, goal


def wrong_way(fm, res) -> int:
    """Samples after the first fifth of the plan where a robot drives against its leg's sense."""
    tr = fm.trajectory
    sense = path_direction(tr, np.clip(res.t, tr.t0, tr.tf))[:, None]
    late = (res.t > tr.t0 + 0.2 * tr.duration)[:, None]
    return int(((res.state[..., 3] * sense < -1e-3) & late).sum())


@pytest.mark.parametrize("name", list(PATHS))
def test_chain_reaches_its_slots_with_planned_references(name):
    fm, res, slot, goal = outcome(chain_scenario(PATHS[name], "leader", "planned"))
    assert np.all(np.isfinite(res.state))
    assert slot.max() < 0.01, (name, slot)
    assert goal < 0.002
    assert wrong_way(fm, res) == 0


@pytest.mark.parametrize("name", ["circle_cw", "lemniscate"])
@pytest.mark.parametrize("reference", ["planned", "measured"])
def test_chain_in_the_follower_frame_reaches_its_slots(name, reference):
    fm, res, slot, goal = outcome(chain_scenario(PATHS[name], "follower", reference))
    assert slot.max() < 0.01 and goal < 0.002, (name, slot)


@pytest.mark.parametrize("name", ["circle_cw", "waypoints_stops"])
def test_chain_reaches_its_slots_with_measured_references(name):
    _, res, slot, goal = outcome(chain_scenario(PATHS[name], "leader", "measured"))
    assert slot.max() < 0.01, (name, slot)
    assert goal < 0.002


@pytest.mark.parametrize("name", ["circle_ccw", "lemniscate", "stop_and_reverse", "straight"])
def test_planned_chain_slots_are_continuous_through_the_end(name):
    """No jump at tf: the slot just before the end is where the held slot is."""
    fm = scenario_formation(loads_scenario(chain_scenario(PATHS[name], "leader", "planned")))
    tf = fm.trajectory.tf
    J = fm.planned_jets(np.array([tf - 1e-3, tf, tf + 2.0]), 1)
    # (a slot still moving at tf covers < 0.1 mm in 1 ms; a wrong rest heading moves it cm)
    np.testing.assert_allclose(J[0, :, :, 0], J[1, :, :, 0], atol=2e-4)
    np.testing.assert_array_equal(J[2, :, :, 0], J[1, :, :, 0])
    np.testing.assert_array_equal(J[2, :, :, 1], 0.0)


@pytest.mark.parametrize("name", ["circle_ccw", "waypoints_stops"])
def test_planned_chain_jets_are_derivatives_near_rest(name):
    """Before each stop (speeds below v_floor) velocity = d/dt position, up to depth 2.

    With the heading rate regularised there (the former planned headings) the
    mismatch was 1.6 mm/s for a first-level follower and 0.15 m/s for the next.
    """
    fm = scenario_formation(loads_scenario(chain_scenario(PATHS[name], "leader", "planned")))
    tr = fm.trajectory
    rests = getattr(tr, "rest_times", np.array([tr.t0, tr.tf]))
    robots = fm.depth <= 2
    for t_r in rests[1:]:
        t = np.linspace(t_r - 1.5, t_r - 1e-3, 3001)
        J = fm.planned_jets(t, 2)[:, robots]
        fd = np.gradient(J[..., 0], t[1] - t[0], axis=0)[2:-2]
        assert np.abs(fd - J[2:-2, ..., 1]).max() < 5e-5


def test_final_heading_of_a_followed_follower_is_its_planned_limit():
    """The parent robot ends along the limit of its planned motion, which the plan uses."""
    fm, res, slot, _ = outcome(chain_scenario(PATHS["circle_ccw"], "leader", "planned"))
    tf = fm.trajectory.tf
    P = fm.planned_jets(np.array([tf - 1e-3, tf]), 1)[:, 1, :, 0]  # follower "a"
    d = P[1] - P[0]
    planned = np.arctan2(d[1], d[0])
    actual = res.state[-1, 1, 2]
    assert abs(np.angle(np.exp(1j * (actual - planned)))) < 0.02


def test_heading_rates_at_rest_are_the_limits():
    """p = (t^3, t^4) from rest: theta = atan(4 t / 3), so theta' = 4/3, theta''' = -2 (4/3)^3."""
    from flatlab.jets import heading_jet

    px = np.array([0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0])
    py = np.array([0.0, 0.0, 0.0, 0.0, 24.0, 0.0, 0.0])
    th = heading_jet(px, py, rest_limits=True)
    np.testing.assert_allclose(th[:4], [0.0, 4 / 3, 0.0, -2 * (4 / 3) ** 3], atol=1e-12)
    assert heading_jet(px, py)[1] == 0.0  # without: the regularised 0 / v_floor^2


def test_circle_example_with_a_second_level_follower():
    """examples/circle.toml plus a follower behind "left": 125 mm off before, now < 2 mm."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "examples" / "circle.toml").read_text()
    text += '[[followers]]\nname = "tail"\nleader = "left"\ndistance = 0.4\nbearing = 0.0\n' + GAINS
    for ref in ("planned", "measured"):
        fm, res, slot, goal = outcome(text.replace('reference = "planned"', f'reference = "{ref}"'))
        assert slot.max() < 0.005 and goal < 0.002, (ref, slot)


# --- made-up routes with stops and cusps, a chain three links deep ---------------------------

ROUTES = {
    "three_stops_timed": 'path = "waypoints"\npoints = [[0, 0], [1, 0.3], [2, 0.1], [3, 0.5], '
    "[3.8, 0.4]]\nstop_at = [1, 2, 3]\ntimes = [0, 12, 22, 35, 45]",
    "two_cusps": 'path = "waypoints"\npoints = [[0, 0], [1.4, 0.2], [0.8, 0.6], [1.8, 1.0]]\n'
    "stop_at = [1, 2]",
    "back_into_goal": 'path = "waypoints"\npoints = [[0, 0], [1.2, 0.0], [0.3, 0.3]]\n'
    "stop_at = [1]\nstart_heading = 0.1\ngoal_heading = -0.2",
}
#: depth 3, bearings on both sides and one slot ahead of the leader (bearing near pi)
DEEP = [
    ("f1", "leader", 0.3, 0.5),
    ("f2", "f1", 0.25, -0.6),
    ("f3", "f2", 0.25, 0.4),
    ("g", "leader", 0.3, -2.6),
]


def deep_scenario(path: str, reference: str) -> str:
    text = (
        "duration = 45.0\nsettle = 4.0\n[leader]\ngains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"
        f'{path}\n[formation]\nreference = "{reference}"\n'
    )
    for name, parent, dist, bearing in DEEP:
        text += (
            f'[[followers]]\nname = "{name}"\nleader = "{parent}"\ndistance = {dist}\n'
            f"bearing = {bearing}\n{GAINS}"
        )
    return text


def planned_wheel_peak(fm) -> np.ndarray:
    """Peak planned wheel speed per robot, rad/s (default robot: r = 0.05 m, b = 0.15 m)."""
    tr = fm.trajectory
    J = fm.planned_jets(np.linspace(tr.t0, tr.tf, 6001), 2)
    v, a = J[..., 1], J[..., 2]
    v2 = v[..., 0] ** 2 + v[..., 1] ** 2
    omega = (v[..., 0] * a[..., 1] - v[..., 1] * a[..., 0]) / np.maximum(v2, 1e-10)
    return ((np.sqrt(v2) + 0.15 * np.abs(np.where(v2 > 1e-10, omega, 0.0))) / 0.05).max(0)


@pytest.mark.parametrize(
    "name, reference",
    [(n, "planned") for n in ROUTES] + [("three_stops_timed", "measured")],
)
def test_deep_chain_on_routes_with_stops_and_cusps(name, reference):
    text = deep_scenario(ROUTES[name], reference)
    fm = scenario_formation(loads_scenario(text))
    assert int(fm.depth.max()) == 3
    # every robot's plan is drivable (within the wheels' 20 rad/s): a fair test of the law
    assert planned_wheel_peak(fm).max() < 20.0
    fm, res, slot, goal = outcome(text)
    assert slot.max() < 0.01, (name, slot)
    assert goal < 0.002
    if reference == "planned":
        # (measured references pass each parent's transients down the chain: the third
        # link chases its parent's actual heading near the stops, a few cm/s backwards)
        assert wrong_way(fm, res) == 0


@pytest.mark.parametrize("name", ["waypoints_stops", "stop_and_reverse"])
def test_planned_slots_and_parent_headings_are_continuous_through_every_stop(name):
    """No robot of a chain is asked to jump or to turn in place at a stop.

    The former spline-in-time legs turned the first-level slot's heading by
    1.4 rad at the first stop of ``waypoints_stops``, and moved the slot of its
    follower 38 cm in an instant.
    """
    fm = scenario_formation(loads_scenario(chain_scenario(PATHS[name], "leader", "planned")))
    tr = fm.trajectory
    for t_r in tr.rest_times[1:-1]:
        t = np.array([t_r - 1e-6, t_r, t_r + 1e-6])
        J = fm.planned_jets(t, 1)
        np.testing.assert_allclose(J[0, ..., 0], J[2, ..., 0], atol=1e-9)
        np.testing.assert_allclose(J[..., 1], 0.0, atol=1e-9)  # all at rest
        for robot in sorted(set(fm.parent[fm.parent >= 0].tolist())):
            th = fm.planned_heading_jets(t, robot, 1)[:, 0]
            assert abs(np.angle(np.exp(1j * (th[2] - th[0])))) < 1e-3, (t_r, robot, th)
