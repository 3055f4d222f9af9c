"""[leader] path kinds in scenario files: parsing, errors (exit 2), examples, acceptance."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatlab.formation import slot_position
from flatlab.paths import CurvePath, WaypointPath, path_direction
from flatlab.run import run_scenario, scenario_formation
from flatlab.scenario import ScenarioError, load_scenario, loads_scenario
from flatlab.trajectory import PolynomialTrajectory

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FLATLAB = str(Path(sys.executable).with_name("flatlab"))
GAINS = "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"


def leader(body: str, duration: float = 20.0) -> str:
    return f"duration = {duration}\n[leader]\n{GAINS}{body}\n"


def test_default_path_is_rest_to_rest():
    sc = loads_scenario(leader("start = [0, 0]\ngoal = [1, 1]"))
    assert sc.leader.path == "rest_to_rest"
    assert isinstance(scenario_formation(sc).trajectory, PolynomialTrajectory)


def test_each_path_kind_builds_its_path():
    kinds = {
        'path = "circle"\ncenter = [0, 0]\nradius = 0.5': CurvePath,
        'path = "lemniscate"\ncenter = [0, 0]\nsize = 0.5\nlaps = 2': CurvePath,
        'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\nstop_at = [1]': WaypointPath,
        'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\ntimes = [0, 8, 20]': WaypointPath,
    }
    for body, cls in kinds.items():
        tr = scenario_formation(loads_scenario(leader(body))).trajectory
        assert isinstance(tr, cls) and tr.duration == 20.0
    c = scenario_formation(
        loads_scenario(
            leader(
                'path = "circle"\ncenter = [1, 2]\nradius = 0.5\ndirection = "cw"\n'
                "start_angle = 0.0"
            )
        )
    ).trajectory
    np.testing.assert_allclose(c(np.array(0.0)), [1.5, 2.0], atol=1e-12)
    assert c.sweep < 0


@pytest.mark.parametrize(
    "body, key, match",
    [
        ('path = "waypoints"\npoints = [[0, 0]]', "leader.points", "at least 2"),
        ('path = "waypoints"\npoints = [[0, 0], [0, 0], [1, 1]]', "leader.points[1]", "repeats"),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\nstop_at = [2]',
            "leader.stop_at[0]",
            "interior",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\nstop_at = [0]',
            "leader.stop_at[0]",
            "interior",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\nstop_at = [1.0]',
            "leader.stop_at[0]",
            "integer",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\ntimes = [0, 5, 4]',
            "leader.times[2]",
            "strictly increasing",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\ntimes = [1, 5, 20]',
            "leader.times",
            "start at 0",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\ntimes = [0, 5, 10]',
            "leader.times[2]",
            "equal duration",
        ),
        (
            'path = "waypoints"\npoints = [[0, 0], [1, 0], [1, 1]]\ntimes = [0, 20]',
            "leader.times",
            "one time per point",
        ),
        ('path = "waypoints"', "leader.points", "missing required"),
        ('path = "circle"\ncenter = [0, 0]\nradius = 0', "leader.radius", r"\(0, 1e\+06\] m"),
        (
            'path = "circle"\ncenter = [0, 0]\nradius = 1\nlaps = -1',
            "leader.laps",
            r"\(0, 1e\+06\] laps",
        ),
        ('path = "circle"\nradius = 1', "leader.center", "missing required"),
        (
            'path = "circle"\ncenter = [0, 0]\nradius = 1\ndirection = "up"',
            "leader.direction",
            "'ccw', 'cw'",
        ),
        ('path = "lemniscate"\ncenter = [0, 0]\nsize = -0.2', "leader.size", r"\(0, 1e\+06\] m"),
        (
            'path = "circle"\ncenter = [0, 0]\nradius = 1\npoints = [[0, 0], [1, 1]]',
            "leader.points",
            "not of path = 'circle'",
        ),
        (
            'path = "lemniscate"\ncenter = [0, 0]\nsize = 1\nradius = 1',
            "leader.radius",
            "key of path = 'circle'",
        ),
        ("start = [0, 0]\ngoal = [1, 1]\nlaps = 2", "leader.laps", "not of path = 'rest_to_rest'"),
        ('path = "circle"\nstart = [0, 0]\ngoal = [1, 1]', "leader.start", "rest_to_rest"),
        ("goal = [1, 1]", "leader.start", "missing required"),
        ('path = "spiral"', "leader.path", "one of"),
    ],
)
def test_bad_path_input_names_the_key(body, key, match):
    with pytest.raises(ScenarioError, match=match) as err:
        loads_scenario(leader(body))
    assert err.value.key == key


def test_bad_path_input_is_exit_2_with_one_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(leader('path = "circle"\ncenter = [0, 0]\nradius = -1'))
    out = tmp_path / "out"
    proc = subprocess.run(
        [FLATLAB, "simulate", str(f), "--json", "--out", str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "leader.radius" in proc.stderr
    assert proc.stdout == "" and not out.exists()


NEW_EXAMPLES = ["circle", "figure_eight", "waypoints", "stop_and_reverse"]


def acceptance(sc):
    """Slot errors from the actual final poses, leader goal error, wrong-way samples."""
    fm, res = run_scenario(sc)
    tr, X = fm.trajectory, res.state[-1]
    slot = [
        float(
            np.hypot(
                *(
                    X[i, :2]
                    - slot_position(
                        X[p, :2], X[p, 2], np.array(fm.distances[i]), np.array(fm.bearings[i])
                    )
                )
            )
        )
        for i, p in enumerate(fm.parent)
        if p >= 0
    ]
    goal = float(np.hypot(*(X[0, :2] - tr(np.array(tr.tf)))))
    sgn = path_direction(tr, np.clip(res.t, tr.t0, tr.tf))[:, None]
    late = (res.t > tr.t0 + 0.2 * tr.duration)[:, None]
    wrong = int(((res.state[..., 3] * sgn < -1e-3) & late).sum())
    return slot, goal, wrong, res


@pytest.mark.parametrize("name", NEW_EXAMPLES)
def test_examples_converge(name):
    slot, goal, wrong, res = acceptance(load_scenario(EXAMPLES / f"{name}.toml"))
    assert np.all(np.isfinite(res.state))
    assert max(slot) < 0.01
    assert goal < 0.002
    assert wrong == 0


def test_stop_and_reverse_backs_up_the_whole_formation():
    _, _, _, res = acceptance(load_scenario(EXAMPLES / "stop_and_reverse.toml"))
    v = res.state[..., 3]
    assert v.min(axis=0).max() < -0.05 and v.max(axis=0).min() > 0.05  # every robot both ways


@pytest.mark.parametrize("seed", [3, 4])
def test_unseen_scenarios_converge_from_random_starts(seed):
    rng = np.random.default_rng(seed)
    bodies = [
        'path = "circle"\ncenter = [0, 0]\nradius = 0.5\nlaps = 1.5\ndirection = "cw"',
        'path = "waypoints"\npoints = [[0, 0], [1.0, 0.3], [0.2, 0.6], [0.8, 1.2]]\n'
        "stop_at = [1, 2]",
        "start = [0, 0]\ngoal = [-1.0, 0.7]",
    ]
    for body in bodies:
        x, y = rng.uniform(-0.06, 0.06, 2)
        th = rng.uniform(-math.pi, math.pi)
        text = leader(body + f"\ninitial = [{x}, {y}, {th}]", 30.0).replace(
            "duration = 30.0", "duration = 30.0\nsettle = 3.0"
        )
        text += (
            '[[followers]]\nname = "a"\ndistance = 0.4\nbearing = 0.5\n'
            "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"
            f"initial = [{-0.3 + x}, {-0.2 - y}, {th / 2}]\n"
        )
        slot, goal, wrong, res = acceptance(loads_scenario(text))
        assert np.all(np.isfinite(res.state))
        assert max(slot) < 0.01 and goal < 0.002 and wrong == 0, body


def test_csv_columns_kept_for_a_path_scenario(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [FLATLAB, "simulate", str(EXAMPLES / "figure_eight.toml"), "--json", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [r["name"] for r in doc["robots"]] == ["leader", "trailer"]
    header = (out / "trajectories.csv").read_text().splitlines()[0].split(",")
    for name in ("leader", "trailer"):
        for col in ("x [m]", "y [m]", "theta [rad]", "v [m/s]"):
            assert f"{name}.{col}" in header
    assert header[0] == "t [s]"
