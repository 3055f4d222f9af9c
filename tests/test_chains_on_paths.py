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


TURNING_AT_REST = pytest.mark.xfail(
    strict=True,
    reason="a waypoint leg is a spline in time: the first-level slots' direction of motion "
    "still turns as they stop, which the flat law cannot steer at low speed, so the parent "
    "robot ends 0.1-0.25 rad off the heading its child's slot is built from",
)


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=TURNING_AT_REST)
        if n in ("waypoints_stops", "stop_and_reverse")
        else n
        for n in PATHS
    ],
)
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
