"""[formation.shape]: generated followers, their geometry, and clean errors for bad input."""

import numpy as np
import pytest
import scenarios

from flatlab.cli import main
from flatlab.formation import slot_position
from flatlab.run import scenario_formation
from flatlab.scenario import ScenarioError, loads_scenario
from flatlab.shapes import SHAPES, shape_offsets, shape_slots

BASE = "dt = 0.01\n" + scenarios.leader(10.0)
SHAPE = """
[formation.shape]
kind = "{kind}"
count = {count}
spacing = {spacing}
gains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}
"""


def _text(kind="wedge", count=5, spacing=0.4, extra=""):
    return BASE + SHAPE.format(kind=kind, count=count, spacing=spacing) + extra


def _error(text):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "s.toml")
    return str(info.value)


@pytest.mark.parametrize("kind", SHAPES)
@pytest.mark.parametrize("count", [1, 2, 7, 16])
def test_slots_sit_where_the_geometry_says(kind, count):
    s = 0.35
    off = shape_offsets(kind, count, s)
    d, b = shape_slots(kind, count, s)
    # eq. (10) in the leader frame (heading 0) gives back the offsets
    np.testing.assert_allclose(slot_position(np.zeros(2), 0.0, d, b), off, atol=1e-12)
    assert np.all(d > 0) and np.all((-np.pi < b) & (b <= np.pi))
    # and in a rotated frame the slots rotate with the leader's heading
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    np.testing.assert_allclose(
        slot_position(np.array([1.0, 2.0]), th, d, b), [1.0, 2.0] + off @ rot.T, atol=1e-12
    )
    # every robot (the leader included) is `spacing` or more from every other, and each
    # follower has a neighbour at exactly `spacing`
    pts = np.vstack([[0.0, 0.0], off])
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + 10 * s * np.eye(len(pts))
    np.testing.assert_allclose(gaps[1:].min(axis=1), s, rtol=1e-12)
    assert gaps.min() >= s * (1 - 1e-12)


def test_the_documented_examples():
    d, b = shape_slots("line", 3, 0.5)  # left, right, left
    np.testing.assert_allclose(d, [0.5, 0.5, 1.0])
    np.testing.assert_allclose(b, [-np.pi / 2, np.pi / 2, -np.pi / 2])
    d, b = shape_slots("column", 3, 0.5)
    np.testing.assert_allclose(d, [0.5, 1.0, 1.5])
    np.testing.assert_array_equal(b, 0.0)
    d, b = shape_slots("wedge", 4, 0.5)
    np.testing.assert_allclose(d, [0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(b, [-np.pi / 4, np.pi / 4, -np.pi / 4, np.pi / 4])
    d, b = shape_slots("circle", 4, 1.0)  # behind, right, ahead, left
    np.testing.assert_allclose(d, 1.0)
    d8, _ = shape_slots("circle", 8, 1.0)
    np.testing.assert_allclose(d8, 1 / (2 * np.sin(np.pi / 8)))
    np.testing.assert_allclose(b, [0.0, np.pi / 2, np.pi, -np.pi / 2], atol=1e-15)
    off = shape_offsets("grid", 5, 1.0)  # 3 columns: rows at 1 and 2 behind
    np.testing.assert_allclose(off, [[-1, 1], [-1, 0], [-1, -1], [-2, 1], [-2, 0]])


def test_generated_followers_come_after_the_listed_ones():
    extra = scenarios.follower("scout", distance=0.5, bearing=0.0)
    sc = loads_scenario(_text("column", 3, 0.3, extra.replace("[[", "\n[[")))
    assert sc.robot_names == ("leader", "scout", "f1", "f2", "f3")
    assert [f.leader for f in sc.followers] == ["leader"] * 4
    np.testing.assert_allclose([f.distance for f in sc.followers[1:]], [0.3, 0.6, 0.9])
    # around a listed follower: a chain
    sc = loads_scenario(
        _text("line", 2, 0.3, extra).replace("spacing = 0.3\n", 'spacing = 0.3\nleader = "scout"\n')
    )
    assert [f.leader for f in sc.followers] == ["leader", "scout", "scout"]
    fm = scenario_formation(sc)
    assert fm.depth.tolist() == [0, 1, 2, 2]


def test_a_shape_equals_the_same_followers_written_out():
    n = 2000
    shaped = loads_scenario(_text("grid", n, 0.25))
    d, b = shape_slots("grid", n, 0.25)
    listed = BASE + "".join(
        f'[[followers]]\nname = "f{i + 1}"\ndistance = {float(d[i])!r}\nbearing = {float(b[i])!r}\n'
        "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"
        for i in range(n)
    )
    written = loads_scenario(listed)
    assert shaped.followers == written.followers
    assert shaped.robot_names == written.robot_names


@pytest.mark.parametrize(
    ("change", "key", "says"),
    [
        ({"count": 0}, "formation.shape.count", "must be an integer in 1 .. 100000, got 0"),
        ({"count": '"5"'}, "formation.shape.count", "got string '5'"),
        ({"count": "true"}, "formation.shape.count", "got boolean true"),
        ({"count": 2.5}, "formation.shape.count", "got 2.5"),
        ({"count": 100001}, "formation.shape.count", "1 .. 100000"),
        ({"kind": '"wegde"'}, "formation.shape.kind", "did you mean 'wedge'?"),
        ({"spacing": -1}, "formation.shape.spacing", "must be a number in (0, inf) m"),
        ({"spacing": "nan"}, "formation.shape.spacing", "finite"),
        ({"spacing": 5e5}, "formation.shape.spacing", "more than 1e+06 m"),
    ],
)
def test_bad_shape_values_name_the_key(change, key, says):
    values = {"kind": '"wedge"', "count": 5, "spacing": 0.4} | change
    text = BASE + (
        f"[formation.shape]\nkind = {values['kind']}\ncount = {values['count']}\n"
        f"spacing = {values['spacing']}\n"
        "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"
    )
    msg = _error(text)
    assert msg.startswith(f"s.toml: {key}: "), msg
    assert says in msg


def test_other_shape_errors():
    assert "s.toml: formation.shape.gains: missing required key" in _error(
        BASE + '[formation.shape]\nkind = "line"\ncount = 2\nspacing = 0.5\n'
    )
    assert "formation.shape.spcing: unknown key; did you mean 'spacing'?" in _error(
        _text().replace("spacing =", "spcing =")
    )
    assert "s.toml: formation.shpe: unknown key; did you mean 'shape'?" in _error(
        _text().replace("formation.shape", "formation.shpe")
    )
    msg = _error(_text().replace("gains = { x = [3.0", "gains = { x = [-3.0"))
    assert msg.startswith("s.toml: formation.shape.gains.x: ") and "unstable" in msg
    msg = _error(_text().replace("dt = 0.01", "dt = 0.5").replace("[3.0, 2.0]", "[400, 40]"))
    assert msg.startswith("s.toml: formation.shape.gains.x: ") and "accepted: dt <" in msg
    msg = _error(_text().replace("spacing = 0.4\n", 'spacing = 0.4\nleader = "scuot"\n'))
    assert msg.startswith("s.toml: formation.shape.leader: unknown robot 'scuot'")


def test_names_may_not_clash_with_generated_ones():
    clash = scenarios.follower("f3", distance=0.5, bearing=0.0)
    msg = _error(_text(count=5, extra=clash))
    assert msg.startswith(
        "s.toml: followers[0].name: 'f3' is a name [formation.shape] generates (f1 .. f5)"
    )
    assert loads_scenario(_text(count=2, extra=clash)).robot_names[-1] == "f2"  # no clash
    msg = _error(_text().replace("[leader]\n", '[leader]\nname = "f1"\n'))
    assert msg.startswith("s.toml: leader.name: 'f1' is a name [formation.shape] generates")


def test_the_command_refuses_a_bad_shape_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(_text(count=-3))
    assert main(["simulate", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml: formation.shape.count: must be an integer" in err[0]


def test_a_generated_formation_runs_and_keeps_its_slots(tmp_path, capsys):
    path = tmp_path / "ok.toml"
    path.write_text(_text("circle", 6, 0.5))
    assert main(["simulate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "7 robots" in out and "f6" in out
