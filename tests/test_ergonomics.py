"""Scenario ergonomics: directions outside [-pi, pi] refused with a hint (degrees typed by
mistake), and start offsets for the followers of ``[formation.shape]``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scenarios import ONE_FOLLOWER, follower, leader

from flatlab.cli import main
from flatlab.scenario import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]
GAINS = "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"


def simulate(capsys, tmp_path, text, *args):
    """``flatlab simulate`` on ``text`` with ``--out``: (exit status, stdout, stderr, out dir)."""
    path = tmp_path / "s.toml"
    path.write_text(text)
    out_dir = tmp_path / "out"
    rc = main(["simulate", str(path), "--out", str(out_dir), *args])
    out, err = capsys.readouterr()
    return rc, out, err, out_dir


def refused(capsys, tmp_path, text, key, *fragments):
    """Exit 2, one line on stderr naming ``key`` (and ``fragments``), nothing written."""
    rc, out, err, out_dir = simulate(capsys, tmp_path, text)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and out == "", (rc, out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"flatlab: error: {tmp_path / 's.toml'}: {key}: "), lines[0]
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert not out_dir.exists() or not any(out_dir.iterdir())
    return lines[0]


def message(text):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "s.toml")
    return str(info.value)


def route(body: str) -> str:
    return f"duration = 10.0\n[leader]\n{body}\n{GAINS}" + follower(distance=0.5, bearing=0.2)


# --- directions in [-pi, pi] ----------------------------------------------------------------

#: (scenario text, key named, value as printed)
DIRECTIONS = [
    (ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 30"), "followers[0].bearing", "30"),
    (ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = -90.0"), "followers[0].bearing",
     "-90"),
    (ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 0.2276\ninitial = [-0.5, -0.1, 45]"),
     "followers[0].initial[2]", "45"),
    (ONE_FOLLOWER.replace("goal = [1.5, 0.5]", "goal = [1.5, 0.5]\ninitial = [0, 0, 3.5]"),
     "leader.initial[2]", "3.5"),
    (route("start = [0, 0]\ngoal = [1, 0]\nstart_heading = 90"), "leader.start_heading", "90"),
    (route("start = [0, 0]\ngoal = [1, 0]\ngoal_heading = -4"), "leader.goal_heading", "-4"),
    (route('path = "waypoints"\npoints = [[0, 0], [1, 0]]\ngoal_heading = 180'),
     "leader.goal_heading", "180"),
    (route('path = "circle"\ncenter = [0, 1]\nradius = 1\nstart_angle = 270'),
     "leader.start_angle", "270"),
]


@pytest.mark.parametrize(("text", "key", "value"), DIRECTIONS)
def test_a_direction_outside_pi_is_refused_by_the_cli(capsys, tmp_path, text, key, value):
    line = refused(capsys, tmp_path, text, key, f"{value} is outside [-pi, pi] rad",
                   "angles are in radians")
    degrees = float(value)
    assert f"{value} degrees is {math.radians(degrees):.4f} rad" in line


@pytest.mark.parametrize(("text", "key", "value"), DIRECTIONS)
def test_a_direction_outside_pi_is_refused_by_loads_scenario(text, key, value):
    msg = message(text)
    assert msg.startswith(f"s.toml: {key}: {value} is outside [-pi, pi] rad; angles are in "
                          f"radians ({value} degrees is ")
    wrapped = math.remainder(float(value), math.tau)
    assert f"{value} rad wrapped into [-pi, pi] is {wrapped:.4f} rad)" in msg
    assert "\n" not in msg


def test_the_documented_message():
    msg = message(ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 30"))
    assert msg == ("s.toml: followers[0].bearing: 30 is outside [-pi, pi] rad; angles are in "
                   "radians (30 degrees is 0.5236 rad; 30 rad wrapped into [-pi, pi] is "
                   "-1.4159 rad)")


def test_far_values_get_a_hint_without_degrees():
    msg = message(ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 999.5"))
    assert "999.5 is outside [-pi, pi] rad" in msg and "degrees" not in msg
    assert "wrapped into [-pi, pi] is" in msg
    msg = message(ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 1e20"))
    assert msg.endswith("1e+20 is outside [-pi, pi] rad; angles are in radians; give the "
                        "direction within [-pi, pi]")


@pytest.mark.parametrize("value", [math.pi, -math.pi, 3.1416, -3.1416, 3.142, 0.0])
def test_directions_at_pi_load(value):
    text = ONE_FOLLOWER.replace("bearing = 0.2276", f"bearing = {value!r}\n"
                                f"initial = [-0.5, -0.1, {value!r}]")
    f = loads_scenario(text).followers[0]
    assert f.bearing == value and f.initial[2] == value  # kept as written, not wrapped
    sc = loads_scenario(route(f"start = [0, 0]\ngoal = [1, 0]\nstart_heading = {value!r}"))
    assert sc.leader.start_heading == value
    sc = loads_scenario(route(f'path = "circle"\ncenter = [0, 1]\nradius = 1\n'
                              f"start_angle = {value!r}"))
    assert sc.leader.start_angle == value


def test_just_beyond_the_slack_is_refused():
    assert "outside [-pi, pi]" in message(ONE_FOLLOWER.replace("bearing = 0.2276",
                                                               "bearing = 3.1421"))


def test_totals_above_pi_still_load():
    # laps is the number of turns a circle or figure-eight drives, not a direction
    sc = loads_scenario(route('path = "circle"\ncenter = [0, 1]\nradius = 1\nlaps = 3.5'))
    assert sc.leader.laps == 3.5
    sc = loads_scenario(route('path = "lemniscate"\ncenter = [0, 0]\nsize = 1\nlaps = 2'))
    assert sc.leader.laps == 2.0
    # a circle's generated bearings reach pi (the slot straight ahead)
    sc = loads_scenario(leader(10.0) + "\n[formation.shape]\nkind = \"circle\"\ncount = 4\n"
                        "spacing = 0.4\ngains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n")
    assert max(f.bearing for f in sc.followers) == pytest.approx(math.pi)


def test_python_specs_check_the_same_range():
    from flatlab.scenario import FollowerSpec, GainSpec

    g = GainSpec(x=(3.0, 2.0), y=(8.0, 5.0))
    assert FollowerSpec("f", "leader", 0.5, math.pi, g).bearing == math.pi
    with pytest.raises(ScenarioError, match=r"bearing: 30 is outside \[-pi, pi\] rad"):
        FollowerSpec("f", "leader", 0.5, 30, g)


# --- start offsets of [formation.shape] -----------------------------------------------------

SHAPE = """
[formation.shape]
kind = "wedge"
count = {count}
spacing = 0.3
gains = {{ x = [4.0, 4.0], y = [4.0, 4.0] }}
"""


def shaped(extra: str = "", count: int = 6, duration: float = 10.0) -> str:
    return "dt = 0.01\n" + leader(duration, goal=(2.0, 1.0)) + SHAPE.format(count=count) + extra


def starts(text: str):
    """(scenario, start states, the slots' start states) of a scenario."""
    from flatlab.run import _initial, scenario_formation
    from flatlab.simulate import formation_initial_state

    sc = loads_scenario(text)
    fm = scenario_formation(sc)
    return sc, _initial(sc, fm), formation_initial_state(fm, None, 4)


def test_without_offsets_the_followers_start_on_their_slots():
    sc, x0, slots = starts(shaped())
    np.testing.assert_array_equal(x0, slots)
    from flatlab.scenario import start_offset

    assert all(start_offset(f) is None for f in sc.followers)


def test_the_start_offset_is_applied_exactly():
    sc, x0, slots = starts(shaped("start_offset = [0.05, -0.03, 0.1]\n"))
    np.testing.assert_array_equal(x0[0], slots[0])  # the leader is not moved
    np.testing.assert_allclose(x0[1:] - slots[1:], np.tile([0.05, -0.03, 0.1, 0.0], (6, 1)),
                               rtol=0, atol=1e-15)


def test_jitter_is_reproducible_and_depends_on_the_seed():
    jitter = "jitter = {{ std = [0.02, 0.03, 0.05], seed = {seed} }}\n"
    _, a, slots = starts(shaped(jitter.format(seed=7)))
    _, b, _ = starts(shaped(jitter.format(seed=7)))
    _, c, _ = starts(shaped(jitter.format(seed=8)))
    np.testing.assert_array_equal(a, b)
    assert np.all(a[1:, :3] != c[1:, :3])
    draws = np.random.default_rng(7).standard_normal((6, 3)) * [0.02, 0.03, 0.05]
    np.testing.assert_allclose(a[1:, :3] - slots[1:, :3], draws, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(a[1:, 3], slots[1:, 3])
    # the default seed is 0, and jitter adds to start_offset
    _, d, _ = starts(shaped("start_offset = [0.1, 0.0, 0.0]\n"
                            "jitter = { std = [0.02, 0.03, 0.05] }\n"))
    zero = np.random.default_rng(0).standard_normal((6, 3)) * [0.02, 0.03, 0.05]
    np.testing.assert_allclose(d[1:, :3] - slots[1:, :3], zero + [0.1, 0.0, 0.0], atol=1e-15)


def test_listed_followers_keep_their_initial_pose():
    extra = follower("scout", distance=0.5, bearing=0.0).replace(
        "gains", "initial = [-0.6, 0.1, 0.2]\ngains")
    text = "dt = 0.01\n" + leader(10.0, goal=(2.0, 1.0)) + extra + SHAPE.format(count=3) + (
        "start_offset = [0.05, 0.0, 0.0]\n")
    sc, x0, slots = starts(text)
    assert sc.robot_names == ("leader", "scout", "f1", "f2", "f3")
    np.testing.assert_array_equal(x0[1], [-0.6, 0.1, 0.2, 0.0])
    np.testing.assert_allclose(x0[2:, 0] - slots[2:, 0], 0.05, atol=1e-15)


def test_a_formation_with_offsets_forms_and_converges(capsys, tmp_path):
    text = shaped("start_offset = [-0.05, 0.02, 0.05]\n"
                  "jitter = { std = [0.04, 0.04, 0.08], seed = 1 }\n", count=8, duration=12.0)
    rc, out, err, out_dir = simulate(capsys, tmp_path, text, "--json")
    assert rc == 0, err
    robots = json.loads(out)["robots"]
    followers = robots[1:]
    assert len(followers) == 8
    assert min(r["max_tracking_error"] for r in followers) > 0.01  # they start off the slots
    assert max(r["final_tracking_error"] for r in followers) < 1e-6  # and reach them
    assert robots[0]["max_tracking_error"] < 1e-9  # the leader starts on its plan


def test_the_example_forms_from_start_offsets():
    from flatlab.run import run_scenario

    sc = loads_scenario((ROOT / "examples" / "wedge_shape.toml").read_text())
    _, res = run_scenario(sc)
    e = res.tracking_error
    assert e[0, 1:].min() > 0.005 and e[0, 1:].max() < 0.25  # a few cm off at the start
    assert e[-1].max() < 1e-9


BAD_OFFSETS = [
    ("start_offset = [0.1, 0.0]", "formation.shape.start_offset",
     "must be an array of 3 numbers [dx, dy, dtheta] in m, m, rad, got an array of 2 items"),
    ('start_offset = [0.1, "a", 0.0]', "formation.shape.start_offset[1]",
     "must be a number in m (dy), got string 'a'"),
    ("start_offset = [nan, 0.0, 0.0]", "formation.shape.start_offset[0]", "finite"),
    ("start_offset = [2e6, 0.0, 0.0]", "formation.shape.start_offset[0]", "+-1e+06 m"),
    ("start_offset = [0.0, 0.0, 10]", "formation.shape.start_offset[2]",
     "10 is outside [-pi, pi] rad; angles are in radians (10 degrees is 0.1745 rad"),
    ("jitter = [0.1, 0.1, 0.1]", "formation.shape.jitter", "must be a table"),
    ("jitter = { seed = 1 }", "formation.shape.jitter.std", "missing required key"),
    ("jitter = { std = [0.1, 0.1, 0.1], sed = 1 }", "formation.shape.jitter.sed",
     "did you mean 'seed'?"),
    ("jitter = { std = [0.1, -0.1, 0.1] }", "formation.shape.jitter.std[1]",
     "must be a standard deviation in [0, inf), got -0.1"),
    ("jitter = { std = [0.1, 0.1, inf] }", "formation.shape.jitter.std[2]", "finite"),
    ("jitter = { std = [0.1, 3e6, 0.1] }", "formation.shape.jitter.std[1]", "+-1e+06 m"),
    ("jitter = { std = [0.1, 0.1, 5] }", "formation.shape.jitter.std[2]",
     "must be a standard deviation in [0, pi] rad, got 5"),
    ("jitter = { std = [0.1, 0.1, 0.1], seed = -1 }", "formation.shape.jitter.seed",
     "must be an integer >= 0, got -1"),
    ("jitter = { std = [0.1, 0.1, 0.1], seed = 1.5 }", "formation.shape.jitter.seed",
     "must be an integer >= 0, got 1.5"),
    ("jitter = { std = [0.1, 0.1, 0.1], seed = true }", "formation.shape.jitter.seed",
     "got boolean true"),
]


@pytest.mark.parametrize(("extra", "key", "fragment"), BAD_OFFSETS)
def test_bad_offsets_are_refused_naming_the_key(capsys, tmp_path, extra, key, fragment):
    text = shaped(extra + "\n")
    msg = message(text)
    assert msg.startswith(f"s.toml: {key}: ") and fragment in msg, msg
    refused(capsys, tmp_path, text, key, fragment)
