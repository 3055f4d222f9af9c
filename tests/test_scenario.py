"""Tests for flatlab.scenario: example files, the data model and every error kind."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import pytest
import scenarios

from flatlab.params import RobotParams
from flatlab.scenario import (
    ControllerSpec,
    FollowerSpec,
    FormationSpec,
    GainSpec,
    LeaderSpec,
    Scenario,
    ScenarioError,
    load_scenario,
    loads_scenario,
    parse_scenario,
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

BASE = scenarios.leader() + scenarios.follower("a")


def follower(name: str, leader: str = "leader") -> str:
    return scenarios.follower(name, leader, distance=0.5, bearing=0.0, x=(4.0, 4.0), y=(4.0, 4.0))


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def write(tmp_path: Path, text: str, name: str = "scen.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def error_for(tmp_path: Path, text: str) -> ScenarioError:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.source == str(path)
    assert str(err).startswith(f"{path}: ")
    assert "\n" not in str(err)
    return err


def check(err: ScenarioError, key: str, *fragments: str) -> None:
    assert err.key == key
    text = str(err)
    assert f": {key}: " in text if key else True
    for fragment in fragments:
        assert fragment in text, f"{fragment!r} not in {text!r}"


# --------------------------------------------------------------------------- examples


def test_paper_example_values():
    sc = load_scenario(EXAMPLES / "paper.toml")
    assert sc.duration == 15.0 and sc.dt is None
    assert sc.leader == LeaderSpec(
        start=(0.0, 0.0),
        goal=(1.5, 0.5),
        gains=GainSpec(x=(2.0, 1.0), y=(9.0, 6.0)),
        initial=(0.0, 0.0, 0.0),  # Table 1's start pose, heading 0
    )
    f1, f2 = sc.followers
    assert (f1.name, f1.leader, f1.distance, f1.bearing) == ("follower1", "leader", 0.52, 0.2276)
    assert f1.gains == GainSpec(x=(3.0, 2.0), y=(8.0, 5.0))
    assert f1.initial == (-0.49, -0.11, 0.0)
    assert (f2.name, f2.leader, f2.distance, f2.bearing) == ("follower2", "leader", 1.054, 0.2109)
    assert f2.gains == GainSpec(x=(2.0, 1.0), y=(9.0, 6.0))
    assert f2.initial == (-1.03, -0.22, 0.0)
    assert sc.formation == FormationSpec("leader", "planned")
    assert sc.robot == RobotParams() and sc.controller == ControllerSpec()
    assert sc.robot_names == ("leader", "follower1", "follower2")
    assert sc.name == "paper" and sc.source == str(EXAMPLES / "paper.toml")


def test_chain_example_is_a_chain():
    sc = load_scenario(EXAMPLES / "chain.toml")
    assert sc.robot_names == ("leader", "follower1", "follower2", "follower3")
    assert [f.leader for f in sc.followers] == ["leader", "leader", "follower1"]
    assert sc.parent_indices == (0, 0, 1)
    assert sc.topological_order() == (0, 1, 2)
    assert all(f.initial is not None for f in sc.followers)  # every follower starts off its slot


def test_large_formation_example_is_a_wedge():
    sc = load_scenario(EXAMPLES / "large_formation.toml")
    assert len(sc.followers) == 6
    assert sc.leader.goal == (4.0, 2.0) and sc.duration == 30.0 and sc.dt == 0.01
    assert all(f.leader == "leader" for f in sc.followers)
    left = [f for f in sc.followers if f.name.startswith("left")]
    right = [f for f in sc.followers if f.name.startswith("right")]
    assert [f.distance for f in left] == [f.distance for f in right] == [0.6, 1.2, 1.8]
    assert all(lf.bearing == -rf.bearing < 0 for lf, rf in zip(left, right, strict=True))


def test_off_slot_example_starts_half_a_metre_off_its_slot():
    sc = load_scenario(EXAMPLES / "off_slot.toml")
    f1 = sc.followers[0]
    heading = math.atan2(sc.leader.goal[1], sc.leader.goal[0])  # straight-line quintic
    slot = (-f1.distance * math.cos(heading), -f1.distance * math.sin(heading))
    x, y, theta = f1.initial
    assert math.hypot(x - slot[0], y - slot[1]) == pytest.approx(0.5, abs=1e-3)
    assert abs(theta - heading) == pytest.approx(0.6, abs=1e-3)
    assert sc.followers[1].initial is None


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_parses_and_round_trips_text(path):
    sc = load_scenario(path)
    assert sc == loads_scenario(path.read_text(encoding="utf-8"), str(path))
    assert set(sc.topological_order()) == set(range(len(sc.followers)))


# --------------------------------------------------------------------------- data model


def test_defaults_and_optional_tables():
    sc = loads_scenario(BASE)
    assert sc.source == "<string>" and sc.dt is None and sc.name is None
    assert sc.description == ""
    assert sc.followers[0].leader == "leader" and sc.followers[0].initial is None
    assert sc.controller == ControllerSpec(v_floor=0.01, omega_max=5.0, saturate_wheels=False)
    assert sc.formation.bearing_frame == "leader" and sc.formation.reference == "planned"


def test_zero_followers_and_optional_sections():
    text = BASE.split("[[followers]]")[0] + (
        'name = "x"\n[robot]\nr = 0.04\nwheel_speed_max = inf\n'
        "[controller]\nomega_max = inf\nsaturate_wheels = true\nv_floor = 0.02\n"
        '[formation]\nbearing_frame = "follower"\nreference = "measured"\n'
    )
    text = text.replace("duration = 15.0", 'duration = 15.0\ndt = 0.001\ndescription = "d"')
    sc = loads_scenario(text)
    assert sc.followers == () and sc.robot_names == ("x",) and sc.topological_order() == ()
    assert sc.leader.name == "x" and sc.dt == 0.001 and sc.description == "d"
    assert sc.robot == RobotParams(r=0.04, wheel_speed_max=math.inf)
    assert sc.controller == ControllerSpec(0.02, math.inf, True)
    assert sc.formation == FormationSpec("follower", "measured")


def test_integers_are_numbers_and_become_floats():
    sc = loads_scenario(edit("duration = 15.0", "duration = 15", BASE))
    assert sc.duration == 15.0 and isinstance(sc.duration, float)
    assert isinstance(sc.leader.gains.x[0], float)


def test_topological_order_puts_each_follower_after_its_leader():
    text = BASE + follower("c", "b") + follower("b", "a") + follower("d", "leader")
    sc = loads_scenario(text)
    assert sc.robot_names == ("leader", "a", "c", "b", "d")
    assert sc.parent_indices == (0, 3, 1, 0)
    order = sc.topological_order()
    assert order == (0, 2, 1, 3)
    position = {i: k for k, i in enumerate(order)}
    for i, parent in enumerate(sc.parent_indices):
        if parent > 0:
            assert position[parent - 1] < position[i]


def test_leader_alias_resolves_to_a_renamed_leader():
    text = edit("[leader]\n", '[leader]\nname = "boss"\n') + follower("b", "boss")
    sc = loads_scenario(text)
    assert sc.robot_names == ("boss", "a", "b")
    assert [f.leader for f in sc.followers] == ["boss", "boss"]


def test_python_construction_is_validated_and_frozen():
    g = GainSpec(x=[2, 1], y=(9, 6))
    assert g.x == (2.0, 1.0)
    leader = LeaderSpec(start=[0, 0], goal=[1, 1], gains=g)
    sc = Scenario(10.0, None, leader, [FollowerSpec("f", "leader", 0.5, 0.1, g)])
    assert isinstance(sc.followers, tuple) and sc.source == "<python>"
    with pytest.raises(AttributeError):
        sc.duration = 3.0
    with pytest.raises(ScenarioError) as info:
        FollowerSpec("f", "leader", -1.0, 0.0, g)
    check(info.value, "distance", "(0, inf) m", "got -1.0")
    with pytest.raises(ScenarioError) as info:
        Scenario(10.0, None, leader, [FollowerSpec("f", "g", 0.5, 0.0, g)])
    check(info.value, "followers[0].leader", "unknown robot 'g'")


def test_error_is_a_value_error_and_pickles():
    err = ScenarioError("x.toml", "dt", "must be > 0", line=3)
    assert isinstance(err, ValueError)
    back = pickle.loads(pickle.dumps(err))
    assert (back.source, back.key, back.message, back.line) == ("x.toml", "dt", "must be > 0", 3)
    assert str(back) == "x.toml: dt: must be > 0"
    assert str(ScenarioError("x.toml", "", "bad")) == "x.toml: bad"


def test_parse_scenario_takes_mappings():
    data = {
        "duration": 5,
        "leader": {"start": [0, 0], "goal": [1, 0], "gains": {"x": [1, 2], "y": [1, 2]}},
    }
    assert parse_scenario(data).leader.goal == (1.0, 0.0)
    with pytest.raises(ScenarioError) as info:
        parse_scenario({**data, "duration": -1}, source="mem")
    assert str(info.value) == "mem: duration: must be a number in (0, inf) s, got -1"


# --------------------------------------------------------------------------- file-level errors


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == ""
    assert str(info.value) == f"{path}: cannot read scenario file: no such file"


def test_directory_is_unreadable(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    assert str(tmp_path) in str(info.value) and "cannot read scenario file" in str(info.value)


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert "not UTF-8" in str(info.value) and str(path) in str(info.value)


@pytest.mark.parametrize(
    ("old", "new", "line"),
    [
        ("duration = 15.0", "duration = 15.0 s", 1),
        ("goal = [1.5, 0.5]", "goal = [1.5, 0.5", 5),  # tomllib notices at the next line
        ("distance = 0.52", "distance 0.52", 9),
    ],
)
def test_malformed_toml_reports_the_line(tmp_path, old, new, line):
    err = error_for(tmp_path, edit(old, new))
    check(err, "", "malformed TOML", f"line {line}")
    assert err.line == line


# --------------------------------------------------------------------------- value errors


@pytest.mark.parametrize(
    ("old", "new", "key", "fragments"),
    [
        # wrong type
        ("duration = 15.0", 'duration = "15"', "duration", ["(0, inf) s", "string '15'"]),
        ("bearing = 0.2276", "bearing = true", "followers[0].bearing", ["number", "boolean"]),
        ("distance = 0.52", "distance = [0.52]", "followers[0].distance", ["array"]),
        ("[leader]\n", "[leader]\nname = 3\n", "leader.name", ["non-empty string"]),
        ('name = "a"', 'name = ""', "followers[0].name", ["non-empty string"]),
        ("duration = 15.0", "duration = 15.0\nname = 1", "name", ["must be a string"]),
        # arrays of wrong length or with bad items
        (
            "start = [0.0, 0.0]",
            "start = [0.0]",
            "leader.start",
            ["must be an array of 2 numbers [x, y] in m", "1 item"],
        ),
        ("goal = [1.5, 0.5]", "goal = [1.5, 0.5, 0.0]", "leader.goal", ["2 numbers [x, y]"]),
        ("goal = [1.5, 0.5]", 'goal = [1.5, "a"]', "leader.goal[1]", ["number in m (y)"]),
        (
            'name = "a"',
            'name = "a"\ninitial = [0.0, 0.0]',
            "followers[0].initial",
            ["3 numbers [x, y, theta] in m, m, rad"],
        ),
        ("x = [3.0, 2.0]", "x = 3.0", "followers[0].gains.x", ["2 numbers [rho0, rho1]"]),
        ("x = [3.0, 2.0]", "x = [3.0, false]", "followers[0].gains.x[1]", ["boolean false"]),
        # out of range
        (
            "distance = 0.52",
            "distance = -0.5",
            "followers[0].distance",
            ["must be a number in (0, inf) m, got -0.5"],
        ),
        ("distance = 0.52", "distance = 0", "followers[0].distance", ["(0, inf) m"]),
        ("duration = 15.0", "duration = 0.0", "duration", ["(0, inf) s"]),
        ("duration = 15.0", "duration = 15.0\ndt = 0", "dt", ["(0, duration]"]),
        ("duration = 15.0", "duration = 15.0\ndt = 20.0", "dt", ["(0, duration] = (0, 15.0] s"]),
        # non-finite
        ("distance = 0.52", "distance = nan", "followers[0].distance", ["finite", "nan"]),
        ("distance = 0.52", "distance = inf", "followers[0].distance", ["finite", "inf"]),
        ("bearing = 0.2276", "bearing = -inf", "followers[0].bearing", ["finite", "rad"]),
        ("duration = 15.0", "duration = nan", "duration", ["finite"]),
        ("start = [0.0, 0.0]", "start = [nan, 0.0]", "leader.start[0]", ["finite", "(x)"]),
        ("x = [2.0, 1.0]", "x = [inf, 1.0]", "leader.gains.x[0]", ["finite", "rho0"]),
        # accepted strings
        (
            "duration = 15.0",
            'duration = 15.0\n[formation]\nbearing_frame = "folower"',
            "formation.bearing_frame",
            ["'leader', 'follower'", "did you mean 'follower'?"],
        ),
        (
            "duration = 15.0",
            'duration = 15.0\n[formation]\nreference = "plan"',
            "formation.reference",
            ["'planned', 'measured'", "did you mean 'planned'?"],
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[formation]\nbearing_frame = 1",
            "formation.bearing_frame",
            ["must be one of"],
        ),
        # controller table
        (
            "duration = 15.0",
            "duration = 15.0\n[controller]\nv_floor = 0.0",
            "controller.v_floor",
            ["(0, inf) m/s"],
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[controller]\nomega_max = -1",
            "controller.omega_max",
            ["(0, inf] rad/s"],
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[controller]\nomega_max = nan",
            "controller.omega_max",
            ["finite"],
        ),
        (
            "duration = 15.0",
            'duration = 15.0\n[controller]\nsaturate_wheels = "yes"',
            "controller.saturate_wheels",
            ["boolean (true or false)"],
        ),
        # robot table (RobotParams' validation, located)
        (
            "duration = 15.0",
            "duration = 15.0\n[robot]\nr = 0.0",
            "robot.r",
            ["(0, inf)", "wheel radius"],
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[robot]\nviscous = -1",
            "robot.viscous",
            ["[0, inf)"],
        ),
        ("duration = 15.0", 'duration = 15.0\n[robot]\nm = "10"', "robot.m", ["number", "kg"]),
        ("duration = 15.0", "duration = 15.0\n[robot]\nb = true", "robot.b", ["boolean"]),
        ("duration = 15.0", "duration = 15.0\n[robot]\nI = nan", "robot.I", ["finite"]),
    ],
)
def test_invalid_values(tmp_path, old, new, key, fragments):
    check(error_for(tmp_path, edit(old, new)), key, *fragments)


@pytest.mark.parametrize(
    ("pair", "verdict", "detail"),
    [
        ("[3.0, 0.0]", "marginally stable", "poles on the imaginary axis"),
        ("[0.0, 2.0]", "marginally stable", "pole at s = 0"),
        ("[-1.0, 2.0]", "unstable", "right half-plane"),
        ("[3.0, -2.0]", "unstable", "right half-plane"),
        ("[0.0, 0.0]", "unstable", "double pole at s = 0"),
    ],
)
def test_gains_must_be_hurwitz(tmp_path, pair, verdict, detail):
    err = error_for(tmp_path, edit("x = [3.0, 2.0]", f"x = {pair}"))
    check(err, "followers[0].gains.x", verdict, detail, "Hurwitz", "rho0 > 0 and rho1 > 0")


def test_leader_gains_are_checked_too(tmp_path):
    err = error_for(tmp_path, edit("y = [9.0, 6.0]", "y = [9.0, 0.0]"))
    check(err, "leader.gains.y", "marginally stable (poles on the imaginary axis", "poles")


# --------------------------------------------------------------------------- structure errors


@pytest.mark.parametrize(
    ("old", "new", "key", "suggestion"),
    [
        ("distance = 0.52", "distnce = 0.52", "followers[0].distnce", "distance"),
        ("duration = 15.0", "duration = 15.0\ndtt = 0.1", "dtt", "dt"),
        ("duration = 15.0", "duration = 15.0\n[follower]\nname = 'b'", "follower", "followers"),
        ("goal = [1.5, 0.5]", "goal = [1.5, 0.5]\ninital = [0, 0, 0]", "leader.inital", "initial"),
        ("y = [8.0, 5.0]", "y = [8.0, 5.0], yy = [1, 1]", "followers[0].gains.yy", "y"),
        (
            "duration = 15.0",
            "duration = 15.0\n[formation]\nbearing_fram = 'leader'",
            "formation.bearing_fram",
            "bearing_frame",
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[controller]\nomega_mx = 1.0",
            "controller.omega_mx",
            "omega_max",
        ),
        (
            "duration = 15.0",
            "duration = 15.0\n[robot]\nwheel_speed = 1.0",
            "robot.wheel_speed",
            "wheel_speed_max",
        ),
    ],
)
def test_unknown_keys_suggest_the_closest(tmp_path, old, new, key, suggestion):
    err = error_for(tmp_path, edit(old, new))
    check(err, key, "unknown key", f"did you mean '{suggestion}'?", "accepted keys")


def test_unknown_key_without_close_match_lists_accepted(tmp_path):
    err = error_for(tmp_path, edit("distance = 0.52", "distance = 0.52\nzzz = 1"))
    check(err, "followers[0].zzz", "unknown key (accepted keys: name, leader, distance")
    assert "did you mean" not in str(err)


@pytest.mark.parametrize(
    ("old", "key", "accepted"),
    [
        ("duration = 15.0\n", "duration", "(0, inf) s"),
        ("goal = [1.5, 0.5]\n", "leader.goal", "[x, y] in m"),
        ("gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n", "leader.gains", "rho0"),
        ('name = "a"\n', "followers[0].name", "non-empty string"),
        ("distance = 0.52\n", "followers[0].distance", "(0, inf) m"),
        ("bearing = 0.2276\n", "followers[0].bearing", "rad"),
        ("x = [3.0, 2.0], ", "followers[0].gains.x", "[rho0, rho1]"),
    ],
)
def test_missing_required_keys(tmp_path, old, key, accepted):
    check(error_for(tmp_path, edit(old, "")), key, "missing required key", accepted)


def test_missing_leader_table(tmp_path):
    text = "duration = 1.0\n"
    check(error_for(tmp_path, text), "leader", "missing required key", "[leader]")


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        (edit("[[followers]]", "[followers]"), "followers", "array of tables ([[followers]]"),
        (
            edit("duration = 15.0", "duration = 15.0\nfollowers = 3", BASE.split("[[")[0]),
            "followers",
            "array of tables",
        ),
        (
            edit("duration = 15.0", "duration = 15.0\nfollowers = [1]", BASE.split("[[")[0]),
            "followers[0]",
            "must be a table",
        ),
        (edit("[leader]", "[[leader]]"), "leader", "must be a table ([leader])"),
        (
            edit("gains = { x = [3.0, 2.0], y = [8.0, 5.0] }", "gains = [3.0, 2.0]"),
            "followers[0].gains",
            "must be a table",
        ),
    ],
)
def test_tables_and_arrays_of_tables(tmp_path, text, key, fragment):
    check(error_for(tmp_path, text), key, fragment)


def test_follower_of_unknown_robot(tmp_path):
    err = error_for(tmp_path, BASE + follower("b", "aa"))
    check(err, "followers[1].leader", "unknown robot 'aa'", "did you mean 'a'?", "'leader', 'a'")


@pytest.mark.parametrize(
    ("extra", "key", "cycle"),
    [
        (follower("b", "c") + follower("c", "b"), "followers[1].leader", "b -> c -> b"),
        (follower("b", "b"), "followers[1].leader", "b -> b"),
        (
            follower("b", "d") + follower("c", "b") + follower("d", "c"),
            "followers[1].leader",
            "b -> d -> c -> b",
        ),
    ],
)
def test_cyclic_leader_chains_name_the_cycle(tmp_path, extra, key, cycle):
    err = error_for(tmp_path, BASE + extra)
    check(err, key, "cyclic leader chain", cycle, "must end at the leader robot 'leader'")


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        (
            BASE + follower("a"),
            "followers[1].name",
            "duplicate robot name 'a' (already used by followers[0])",
        ),
        (
            edit("[leader]\n", '[leader]\nname = "a"\n'),
            "followers[0].name",
            "duplicate robot name 'a' (already used by leader)",
        ),
        (BASE + follower("leader"), "followers[1].name", "'leader' is reserved"),
    ],
)
def test_robot_names_must_be_unique(tmp_path, text, key, fragment):
    check(error_for(tmp_path, text), key, fragment)


def test_string_source_is_named(tmp_path):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(edit("distance = 0.52", "distance = -0.5"))
    assert str(info.value) == (
        "<string>: followers[0].distance: must be a number in (0, inf) m, got -0.5"
    )
