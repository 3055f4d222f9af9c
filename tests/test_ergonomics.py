"""Scenario ergonomics: directions outside [-pi, pi] refused with a hint (degrees typed by
mistake), and start offsets for the followers of ``[formation.shape]``."""

from __future__ import annotations

import math

import pytest
from scenarios import ONE_FOLLOWER, follower, leader

from flatlab.cli import main
from flatlab.scenario import ScenarioError, loads_scenario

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
