"""Hostile input, round 3: path, shape, law and MuJoCo keys; plans that fly off or jump; names.

Every case is refused before the run (a validation error or the plan check), so the tests are
fast: the scenario is parsed and, where the plan is judged, planned, but never simulated
(except a few two-second runs of the fuzzing, on a coarse ``dt``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from checks import refused, run_cli
from scenarios import ONE_FOLLOWER, follower, leader

import flatlab.run
from flatlab.errors import ScenarioError, control_characters, escape_controls
from flatlab.limits import (
    MAX_COORDINATE,
    MAX_NAME,
    MAX_TURN_PER_STEP,
    check_plan,
    check_resources,
    scenario_box,
)
from flatlab.scenario import loads_scenario

GAINS = "gains = { x = [2.0, 1.0], y = [9.0, 6.0] }\n"
FGAINS = "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"


run = run_cli  # (exit code, stdout, stderr) of flatlab in this process




def route(body: str, duration: float = 10.0, followers: str = "") -> str:
    """A scenario whose leader has the path table ``body`` (and a follower unless told)."""
    return f"duration = {duration}\n[leader]\n{body}\n{GAINS}" + (
        followers if followers else follower(distance=0.5, bearing=0.2)
    )


def waypoints(points, extra: str = "", duration: float = 10.0, followers: str = "") -> str:
    return route(f'path = "waypoints"\npoints = {points}\n{extra}', duration, followers)


# --- silent wrong results: plans that fly off or jump --------------------------------------


def test_crowded_times_are_refused_naming_the_time(capsys, tmp_path, no_run):
    # times[1] = 1e-6 s for a 1 m leg: the spline through the points flew off (3.5e32 m,
    # "diverged": false); the timing law cannot place the two points apart
    text = waypoints("[[0, 0], [1, 0], [2, 1]]", "times = [0, 1e-6, 10]")
    refused(capsys, tmp_path, text, "leader.times[1]", "cannot be planned", "too close to times[0]")


def test_times_that_make_the_plan_fly_off_name_the_time(capsys, tmp_path, no_run):
    # 0.01 s for the last 1.4 m: the points are apart on the curve, but the curve through
    # them overshoots by kilometres; the leg fastest for its length is blamed
    text = waypoints("[[0, 0], [1, 0], [2, 0], [3, 1]]", "times = [0, 4, 9.99, 10]")
    line = refused(capsys, tmp_path, text, "leader.times[3]", "the plan flies off")
    assert "outside the scenario's geometry" in line


@pytest.mark.parametrize("late", ["9.99", "9.999999999"])
def test_the_time_blamed_is_the_crowded_one(late):
    # 9.99: the plan flies off; 9.999999999: the timing law cannot even separate the points
    text = waypoints("[[0, 0], [1, 0], [2, 0], [3, 1]]", f"times = [0, 4, {late}, 10]")
    with pytest.raises(ScenarioError) as err:
        check_resources(loads_scenario(text, "x.toml"))
    assert err.value.key == "leader.times[3]"


def test_a_route_turning_back_without_a_stop_is_refused(capsys, tmp_path, no_run):
    # [1, 0] -> [0.3, 0] turns back: without stop_at the direction of travel flips by pi in
    # one step, and the follower's slot (0.5 m away) with it (a 1 m jump)
    text = waypoints("[[0, 0], [1, 0], [0.3, 0]]")
    refused(capsys, tmp_path, text, "leader.stop_at", "flips round", "add 1 to stop_at")
    loads_scenario(waypoints("[[0, 0], [1, 0], [0.3, 0]]", "stop_at = [1]"))  # the fix works
    check_resources(loads_scenario(waypoints("[[0, 0], [1, 0], [0.3, 0]]", "stop_at = [1]")))


def test_a_start_heading_against_the_first_leg_is_refused(capsys, tmp_path, no_run):
    text = waypoints("[[0, 0], [1, 0], [2, 0.5]]", "start_heading = 3.14159")
    refused(capsys, tmp_path, text, "leader.start_heading", "in one step of dt = 0.01 s")
    check_resources(loads_scenario(waypoints("[[0, 0], [1, 0], [2, 0.5]]", "start_heading = 0")))


def chain(links: int, distance: float, radius: float = 1.0) -> str:
    rows, parent = [], None
    for i in range(1, links + 1):
        rows.append(follower(f"c{i}", parent, distance, 0.0, (2.0, 3.0), (2.0, 3.0)))
        parent = f"c{i}"
    body = f'path = "circle"\ncenter = [0.0, 0.0]\nradius = {radius}'
    return route(body, 20.0, "".join(rows))


def test_a_chain_too_deep_for_the_circle_names_its_first_failing_link(capsys, tmp_path, no_run):
    # seven 0.2 m links on a 1 m circle: from c5 on the slots swing round faster than the
    # loop samples them (they asked 234-1,728 rad/s and ended 0.05-3.3 m off, exit 0)
    # c5's heading swings round near the rests, and c6's slot, 0.2 m behind it, with it: c6
    # and c7 ended 1.2 and 1.7 m off; a chain of five links tracks within 3 mm
    line = refused(capsys, tmp_path, chain(6, 0.2), "followers[5].distance", "'c5'")
    assert "the slot of 'c6' with it" in line and "link 6 of a chain" in line
    check_resources(loads_scenario(chain(5, 0.2)))


def test_the_examples_pass_the_plan_check():
    from pathlib import Path

    examples = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))
    assert len(examples) >= 8
    for path in examples:
        if "mujoco" in path.name:
            continue
        sc = loads_scenario(path.read_text(), str(path))
        check_plan(sc)


def test_the_plan_check_runs_once_per_scenario(monkeypatch):
    sc = loads_scenario(ONE_FOLLOWER)
    calls = []
    monkeypatch.setattr(flatlab.limits, "check_plan", lambda s, *formation: calls.append(s))
    check_resources(sc)
    check_resources(sc)
    assert len(calls) == 1


def test_a_turn_just_under_the_bound_is_accepted_and_just_over_refused():
    # A circle of radius R in time T with laps n turns the heading at up to
    # 2 pi n * 15/8 / T rad/s (the quintic timing law's peak rate 15/8); at dt = 0.01 s the
    # turn per step crosses MAX_TURN_PER_STEP at n = MAX_TURN_PER_STEP * T / (2 pi 1.875 dt)
    T, dt = 10.0, 0.01
    edge = MAX_TURN_PER_STEP * T / (2 * math.pi * 1.875 * dt)
    for laps, ok in ((0.9 * edge, True), (1.1 * edge, False)):
        body = f'path = "circle"\ncenter = [0, 0]\nradius = 2.0\nlaps = {laps}'
        sc = loads_scenario(f"dt = {dt}\n" + route(body, T, " "))
        if ok:
            check_plan(sc)
        else:
            with pytest.raises(ScenarioError, match="turns by") as err:
                check_plan(sc)
            assert err.value.key == "duration"


def test_the_scene_box_holds_the_geometry_and_the_slots():
    sc = loads_scenario(waypoints("[[0, 0], [2, 0], [2, 3]]"))
    lo, hi = scenario_box(sc)
    assert np.allclose(lo, [-0.5, -0.5]) and np.allclose(hi, [2.5, 3.5])  # + the 0.5 m link
    circle = loads_scenario(route('path = "circle"\ncenter = [1, 2]\nradius = 3', 10.0, " "))
    lo, hi = scenario_box(circle)
    assert np.allclose(lo, [-2, -1]) and np.allclose(hi, [4, 5])


def test_start_equal_to_goal_with_another_heading_is_refused(capsys, tmp_path, no_run):
    text = leader(goal=(0.0, 0.0)).replace(
        "goal = [0.0, 0.0]", "goal = [0.0, 0.0]\ngoal_heading = 1"
    )
    refused(capsys, tmp_path, text, "leader.goal_heading", "start = goal", "cannot turn")
    same = text.replace("goal_heading = 1", f"start_heading = {math.pi}\ngoal_heading = {-math.pi}")
    loads_scenario(same)  # the same heading, at the other end of [-pi, pi]: nothing to do


# --- geometric keys within the documented limits --------------------------------------------

GEOMETRY = [
    ('path = "circle"\ncenter = [1e300, 0]\nradius = 1', "leader.center[0]", "+-1e+06 m"),
    ('path = "circle"\ncenter = [0, 0]\nradius = 1e300', "leader.radius", "(0, 1e+06] m"),
    ('path = "lemniscate"\ncenter = [0, 0]\nsize = 2e6', "leader.size", "(0, 1e+06] m"),
    ('path = "circle"\ncenter = [0, 0]\nradius = 1\nlaps = 1e300', "leader.laps", "1e+06]"),
    (
        'path = "circle"\ncenter = [0, 0]\nradius = 1\nstart_angle = 1e17',
        "leader.start_angle",
        "outside [-pi, pi] rad",
    ),
    ('path = "waypoints"\npoints = [[0, 0], [1e8, 0]]', "leader.points[1][0]", "+-1e+06 m"),
    (
        'path = "waypoints"\npoints = [[0, 0], [1, 0]]\ngoal_heading = -2e3',
        "leader.goal_heading",
        "outside [-pi, pi] rad",
    ),
    ("start = [0, 0]\ngoal = [1, 0]\nstart_heading = 1.26e17", "leader.start_heading", "rad"),
]


@pytest.mark.parametrize(("body", "key", "fragment"), GEOMETRY)
def test_geometric_keys_are_bounded(capsys, tmp_path, no_run, body, key, fragment):
    refused(capsys, tmp_path, route(body), key, fragment)


def test_bearing_and_initial_heading_are_bounded(capsys, tmp_path, no_run):
    text = ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 1.26e17")
    refused(capsys, tmp_path, text, "followers[0].bearing", "[-pi, pi] rad", "1.26e+17")
    text = ONE_FOLLOWER.replace("bearing = 0.2276", "bearing = 0.2276\ninitial = [0, 0, 1e9]")
    refused(capsys, tmp_path, text, "followers[0].initial[2]", "[-pi, pi] rad")
    # directions are in [-pi, pi] (tests/test_ergonomics.py); -999.5 rad was accepted before
    text = ONE_FOLLOWER.replace("0.2276", "-999.5")
    refused(capsys, tmp_path, text, "followers[0].bearing", "[-pi, pi] rad", "-999.5")
    assert loads_scenario(ONE_FOLLOWER.replace("0.2276", "-3.1416")).followers[0].bearing == -3.1416


def test_paths_refuse_far_points_with_a_value_error():
    from flatlab import paths

    with pytest.raises(ValueError, match=r"points\[1\] must be \[x, y\] within \+-1e\+06 m"):
        paths.waypoints([[0, 0], [1e300, 0]], 10.0)
    with pytest.raises(ValueError, match="center must be"):
        paths.circle((0, 2e6), 1.0, 10.0)
    with pytest.raises(ValueError, match=r"radius \(m\) must be in \(0, 1e\+06\]"):
        paths.circle((0, 0), 1e300, 10.0)
    with pytest.raises(ValueError, match="start_heading"):
        paths.waypoints([[0, 0], [1, 0]], 10.0, start_heading=1e17)
    assert MAX_COORDINATE == paths.MAX_COORDINATE


# --- names and messages ---------------------------------------------------------------------

NAMES = {
    "newline forging a line": 'name = "f1\\nflatlab: error: forged"',
    "NUL": 'name = "a\\u0000b"',
    "escape sequence": 'name = "\\u001b[31mred"',
    "line separator": 'name = "a\\u2028b"',
}


@pytest.mark.parametrize("case", list(NAMES))
def test_control_characters_in_names_are_refused_and_escaped(capsys, tmp_path, no_run, case):
    text = ONE_FOLLOWER.replace('name = "f1"', NAMES[case])
    line = refused(capsys, tmp_path, text, "followers[0].name", "no control characters")
    assert not control_characters(line)


def test_a_control_character_in_the_leaders_name_and_a_shape_leader(capsys, tmp_path, no_run):
    text = ONE_FOLLOWER.replace("[leader]\n", '[leader]\nname = "L\\t1"\n')
    refused(capsys, tmp_path, text, "leader.name", "position 1")


def test_a_long_name_is_refused_quickly(capsys, tmp_path, no_run):
    # a 20,000-character name took 100 s and 1.1 GB drawing figures
    text = ONE_FOLLOWER.replace('name = "f1"', f'name = "{"n" * 20_000}"')
    refused(capsys, tmp_path, text, "followers[0].name", f"at most {MAX_NAME} characters", "20000")
    loads_scenario(ONE_FOLLOWER.replace('name = "f1"', f'name = "{"n" * MAX_NAME}"'))


def test_error_lines_escape_control_characters_of_the_file_name(capsys, tmp_path):
    rc, _, err = run(capsys, "simulate", tmp_path / "no\nsuch.toml")
    assert rc == 2 and err.count("\n") == 1 and "no\\nsuch.toml" in err
    assert escape_controls("a\x00\u2028\r") == "a\\x00\\u2028\\r"


def test_shape_errors_name_the_shape_not_a_follower_outside_the_file(capsys, tmp_path, no_run):
    shape = (
        '[formation]\nbearing_frame = "follower"\n[formation.shape]\nkind = "line"\ncount = 4\n'
        "spacing = 0.3\ngains = { x = [4.0, 4.0], y = [4.0, 4.0] }\n"
    )
    text = leader() + shape
    # a 'line' puts its slots abeam (bearing +-pi/2), where the follower-frame law is singular:
    # this was a traceback naming followers[0]
    refused(capsys, tmp_path, text, "formation.shape.kind", "kind = 'line' puts f1", "cos(bearing)")
    pid = (
        leader(x=(8.0, 4.0), y=(8.0, 4.0))
        + shape.replace('bearing_frame = "follower"', "")
        + '[plant]\nmodel = "dynamic"\n[controller]\nvariant = "pid"\nintegral = [20.0, 1.0]\n'
    )
    refused(capsys, tmp_path, pid, "controller.integral[0]", "formation.shape.gains.x")


def test_a_shape_too_deep_for_the_circle_names_the_spacing(no_run):
    # a column on the fifth link of a 0.2 m chain: its first slot is the sixth link, which
    # swings round with c5 (see the chain above); the message names the shape, not followers[5]
    shape = '\n[formation.shape]\nkind = "column"\ncount = 3\nspacing = 0.2\nleader = "c5"\n'
    text = chain(5, 0.2) + shape + FGAINS
    with pytest.raises(ScenarioError, match="and the slot of 'f1' with it") as err:
        check_resources(loads_scenario(text, "x.toml"))
    assert err.value.key == "formation.shape.spacing"


def test_a_short_duration_without_dt_names_duration(capsys, tmp_path, no_run):
    text = ONE_FOLLOWER.replace("duration = 15.0", "duration = 0.001")
    refused(capsys, tmp_path, text, "duration", "default dt = 0.01 s", "no dt is given")


# --- laws' gains and speed scales -----------------------------------------------------------


def with_law(law: str, table: str, dynamic: bool = False) -> str:
    plant = '[plant]\nmodel = "dynamic"\n' if dynamic else ""
    return ONE_FOLLOWER + plant + f'[controller]\nlaw = "{law}"\n[controller.{law}]\n{table}\n'


def test_dfl_qp_speed_scale_is_bounded(capsys, tmp_path, no_run):
    # v_eps = 1e300 raised OverflowError (v_eps^2); 1e-200 underflowed to 0
    for value in ("1e300", "1e-200"):
        text = with_law("dfl_qp", f"v_eps = {value}")
        refused(capsys, tmp_path, text, "controller.dfl_qp.v_eps", "[1e-06, 1000]")


def test_v_floor_underflow_is_refused(capsys, tmp_path, no_run):
    text = ONE_FOLLOWER + "[controller]\nv_floor = 1e-200\n"
    refused(capsys, tmp_path, text, "controller.v_floor", "[1e-06, 1000] m/s")


@pytest.mark.parametrize(
    ("law", "table", "dynamic", "key", "limit"),
    [
        # kx is the rate of e_x' = -kx e_x: RK4 keeps it only while kx dt < 2.785
        ("kanayama", "kx = 1e4", False, "controller.kanayama.kx", "kx < 278 1/s"),
        # sampled and held (dynamic plant): kv dt < 2
        ("linearized", "kv = 300", True, "controller.linearized.kv", "kv < 200 1/s"),
        # ktheta (1/m) sets the rate ktheta * speed
        ("kanayama", "ktheta = 2e3\nspeed = 0.5", False, "controller.kanayama.ktheta", "557 1/m"),
    ],
)
def test_baseline_gains_are_checked_against_dt(
    capsys, tmp_path, no_run, law, table, dynamic, key, limit
):
    line = refused(capsys, tmp_path, with_law(law, table, dynamic), key, limit)
    assert "dt (default) = 0.01 s" in line  # the user set no dt: the message says so


def test_desai_rates_are_checked_against_dt(capsys, tmp_path, no_run):
    text = ONE_FOLLOWER + '[formation]\nfollower_law = "desai"\n[controller.desai]\na1 = 500\n'
    refused(capsys, tmp_path, text, "controller.desai.a1", "a1 < 278 1/s")


def test_law_gains_of_1e300_are_refused(capsys, tmp_path, no_run):
    refused(
        capsys, tmp_path, with_law("kanayama", "ky = 1e300"), "controller.kanayama.ky", "(0, 1e+06]"
    )


# --- MuJoCo ---------------------------------------------------------------------------------


def mujoco_text(table: str) -> str:
    return ONE_FOLLOWER + '\n[robot]\ntorque_max = 1.0\n\n[plant]\nmodel = "mujoco"\n' + table


def test_mujoco_timestep_has_a_floor_and_a_bound_per_period(capsys, tmp_path, no_run):
    pytest.importorskip("mujoco")
    text = mujoco_text("[plant.mujoco]\ntimestep = 1e-9\n")
    refused(capsys, tmp_path, text, "plant.mujoco.timestep", "[1e-05, 0.01] s")
    coarse = mujoco_text("[plant.mujoco]\ntimestep = 1e-5\n").replace(
        "duration = 15.0", "duration = 15.0\ndt = 0.1"
    )
    # 0.1 s / 1e-5 s = 10,000 MuJoCo steps in one control period: past the bound of 1000
    refused(capsys, tmp_path, coarse, "plant.mujoco.timestep", "more than 1000", "0.0001 s")


def test_mujoco_runs_in_bounded_chunks():
    pytest.importorskip("mujoco")
    from flatlab.mujoco_plant import STEP_CHUNK, MujocoOptions, MujocoPlant
    from flatlab.params import RobotParams

    plant = MujocoPlant(
        RobotParams(torque_max=1.0), np.full((1, 1, 2), 0.03), MujocoOptions(timestep=1e-4)
    )
    calls = []
    real = plant.mujoco

    class Counting:
        def __getattr__(self, name):
            return getattr(real, name)

        def mj_step(self, m, d, nstep=1):
            calls.append(nstep)
            real.mj_step(m, d, nstep=nstep)

    plant.mujoco = Counting()
    state = plant.start(np.zeros((1, 1, 5)))
    settle = len(calls)
    plant.step(state, np.zeros((1, 1, 2)), 0.01)  # 100 MuJoCo steps
    assert settle > 1 and max(calls) <= STEP_CHUNK  # no single long call into MuJoCo
    assert sum(calls[settle:]) == 100


# --- outputs that scale ---------------------------------------------------------------------


def test_an_animation_of_many_robots_has_a_compact_legend():
    from types import SimpleNamespace

    from flatlab.plotting.animation import MAX_LEGEND_ROBOTS, animate_formation

    robots, n = 3 * MAX_LEGEND_ROBOTS, 6
    t = np.linspace(0.0, 1.0, n)
    state = np.zeros((n, robots, 3))
    state[..., 0] = t[:, None] + np.arange(robots)[None] * 0.1
    ref = np.repeat(state[..., :2, None], 3, axis=-1)
    names = ["L" * 40] + [f"f{i}" for i in range(1, robots)]
    result = SimpleNamespace(
        t=t, state=state, reference=ref, names=names, parent=np.array([-1] + [0] * (robots - 1))
    )
    anim = animate_formation(result, frames=2)
    ax = anim._fig.axes[0]
    labels = [txt.get_text() for txt in ax.get_legend().get_texts()]
    assert labels == ["L" * 21 + "...", f"{robots - 1} followers"]
    anim._init_draw()
    traces = anim._func(n - 1)[0]  # every path in one artist, a NaN gap between robots
    xy = traces.get_xydata()
    assert np.isnan(xy[:, 0]).sum() == robots
    assert np.allclose(xy[~np.isnan(xy[:, 0])], state[:, :, :2].transpose(1, 0, 2).reshape(-1, 2))


def test_simulate_formation_refuses_an_absurd_duration():
    from flatlab.formation import Follower, Formation
    from flatlab.simulate import simulate_formation
    from flatlab.tracking import FlatGains
    from flatlab.trajectory import rest_to_rest

    g = FlatGains.from_pairs((2.0, 1.0), (9.0, 6.0))
    fm = Formation(rest_to_rest((0, 0), (1, 0), 10.0), g, [Follower("f", 0.5, 0.0, g)])
    # was numpy's "Maximum allowed size exceeded", naming no argument
    with pytest.raises(ValueError, match=r"duration / dt = 1e\+302 steps, more than 2\*\*31"):
        simulate_formation(fm, duration=1e300)


# --- derandomised fuzzing of the path, shape, law and MuJoCo keys ---------------------------

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies
FUZZ = hypothesis.settings(max_examples=20, deadline=None, derandomize=True)

#: Values a hostile user writes: zero, negatives, tiny, ordinary, at and past the limits.
HOSTILE = st.sampled_from(
    [0.0, -1.0, 1e-9, 1e-6, 0.3, 1.0, 2.5, 1e3, 1e6, 2e6, 1.26e17, 1e300, math.inf, math.nan]
)
#: Ordinary values, drawn as often as the hostile ones, so that many scenarios are accepted.
VALUE = st.one_of(st.sampled_from([0.3, 0.5, 1.0, 1.5, 2.0, -0.7]), HOSTILE)
SHORT = "duration = 4.0\ndt = 0.05\n"  # 80 steps: a run of a fuzzed scenario takes well under 1 s


def toml(value) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    return repr(value)


def judged(text: str, prefixes: tuple[str, ...], *, simulate: bool = True):
    """Refused with one line naming a key under ``prefixes``, or run within the scene's bounds."""
    from flatlab.limits import DIVERGENCE_FACTOR, divergence

    try:
        sc = loads_scenario(text, "fuzz.toml")
        check_resources(sc)
    except ScenarioError as err:
        line = str(err)
        assert line.startswith("fuzz.toml: ") and not control_characters(line), line
        assert err.key.startswith(prefixes), line
        return None
    if not simulate:
        return sc
    _, res = flatlab.run.run_scenario(sc)
    if divergence(res) is None:  # exit 0: every position within the scene, widened as judged
        lo, hi = scenario_box(sc)
        reach = (1 + DIVERGENCE_FACTOR) * max(float(np.hypot(*(hi - lo))), 1.0)
        xy = res.state[..., :2]
        assert np.isfinite(res.state).all()
        assert np.all(xy >= lo - reach) and np.all(xy <= hi + reach)
    return sc


@FUZZ
@hypothesis.given(
    kind=st.sampled_from(["waypoints", "circle", "lemniscate", "rest_to_rest"]),
    xs=st.lists(VALUE, min_size=2, max_size=4),
    a=VALUE,
    b=VALUE,
    heading=st.one_of(st.none(), VALUE),
    stop=st.booleans(),
)
def test_fuzzed_paths_are_refused_by_key_or_run_in_bounds(kind, xs, a, b, heading, stop):
    if kind == "waypoints":
        pts = [[x, (-1.0) ** i * min(abs(b), 3.0) * (i % 2)] for i, x in enumerate(xs)]
        body = f'path = "waypoints"\npoints = {toml(pts)}\n'
        body += "stop_at = [1]\n" if stop and len(pts) > 2 else ""
        body += f"start_heading = {toml(heading)}\n" if heading is not None else ""
    elif kind == "circle":
        body = f'path = "circle"\ncenter = {toml([a, 0.0])}\nradius = {toml(b)}\n'
        body += f"start_angle = {toml(heading)}\n" if heading is not None else ""
    elif kind == "lemniscate":
        body = f'path = "lemniscate"\ncenter = [0.0, {toml(a)}]\nsize = {toml(b)}\n'
        body += f"laps = {toml(xs[0])}\n"
    else:
        body = f"start = {toml([a, 0.0])}\ngoal = {toml([b, xs[0]])}\n"
        body += f"goal_heading = {toml(heading)}\n" if heading is not None else ""
    judged(SHORT + route(body, 4.0).split("\n", 1)[1], ("leader.", "duration"))


@FUZZ
@hypothesis.given(
    kind=st.sampled_from(["line", "column", "wedge", "circle", "grid", "ring"]),
    count=st.sampled_from([1, 3, 7, 0, -2, 100_001, 2.5, "3"]),
    spacing=VALUE,
    frame=st.sampled_from(["leader", "follower"]),
    on_circle=st.booleans(),
)
def test_fuzzed_shapes_are_refused_by_key_or_planned(kind, count, spacing, frame, on_circle):
    path = (
        'path = "circle"\ncenter = [0.0, 0.0]\nradius = 0.5\n'
        if on_circle
        else "start = [0.0, 0.0]\ngoal = [1.5, 0.5]\n"
    )
    shape = (
        f'[formation]\nbearing_frame = "{frame}"\n[formation.shape]\nkind = "{kind}"\n'
        f"count = {toml(count) if not isinstance(count, str) else repr(count)}\n"
        f"spacing = {toml(spacing)}\n{FGAINS}"
    )
    text = f"{SHORT}[leader]\n{path}{GAINS}" + shape
    judged(text, ("formation.", "leader."), simulate=False)


@FUZZ
@hypothesis.given(
    law=st.sampled_from(["kanayama", "linearized", "dfl_qp"]),
    key=st.sampled_from(["kx", "ky", "ktheta", "kv", "speed", "zeta", "g", "v_eps"]),
    value=VALUE,
    dynamic=st.booleans(),
)
def test_fuzzed_law_gains_are_refused_by_key_or_run_in_bounds(law, key, value, dynamic):
    from flatlab.laws import law_options

    if key not in law_options(law):
        key = next(iter(law_options(law)))
    text = SHORT + ONE_FOLLOWER.split("\n", 1)[1]
    text += '[plant]\nmodel = "dynamic"\n' if dynamic else ""
    text += f'[controller]\nlaw = "{law}"\n[controller.{law}]\n{key} = {toml(value)}\n'
    judged(text, (f"controller.{law}.",))


@FUZZ
@hypothesis.given(
    timestep=st.one_of(st.sampled_from([0.001, 0.002, 0.0005, 1e-5, 1e-4, 0.01]), HOSTILE),
    friction=st.one_of(
        st.sampled_from([[1.0, 0.0, 0.0], [0.8, 0.01, 0.001]]),
        st.lists(st.one_of(st.sampled_from([1.0, 0.0, 0.01]), HOSTILE), min_size=3, max_size=3),
    ),
    mass=st.one_of(st.just(0.1), VALUE),
    dt=st.sampled_from([0.01, 0.02, 0.05]),
)
def test_fuzzed_mujoco_options_are_refused_by_key_or_consistent(timestep, friction, mass, dt):
    pytest.importorskip("mujoco")
    from flatlab.mujoco_plant import MAX_SUBSTEPS, MIN_TIMESTEP

    table = (
        f"[plant.mujoco]\ntimestep = {toml(timestep)}\nfriction = {toml(friction)}\n"
        f"wheel_mass = {toml(mass)}\n"
    )
    text = mujoco_text(table).replace("duration = 15.0", f"duration = 15.0\ndt = {dt}")
    sc = judged(text, ("plant.mujoco.",), simulate=False)
    if sc is not None:  # accepted: within the documented ranges, a whole number of steps
        opt = sc.plant.mujoco
        steps = dt / opt.timestep
        assert MIN_TIMESTEP <= opt.timestep <= 0.01 and round(steps) <= MAX_SUBSTEPS
        assert abs(steps - round(steps)) < 1e-6 * steps
        assert 0 < opt.wheel_mass < math.inf and all(math.isfinite(f) for f in opt.friction)


def test_on_a_grid_coarser_than_dt_flips_and_fast_turns_are_still_found(monkeypatch):
    # past PLAN_SAMPLES robot-samples the plan is sampled more coarsely than dt: a flip is then
    # a turn of more than pi/2 that the derivatives do not explain, a fast turn its rate x dt
    monkeypatch.setattr(flatlab.limits, "PLAN_SAMPLES", 400)  # 200 samples over 10 s: h = 5 dt
    with pytest.raises(ScenarioError, match="flips round") as err:
        check_plan(loads_scenario(waypoints("[[0, 0], [1, 0], [0.3, 0]]")))
    assert err.value.key == "leader.stop_at"
    check_plan(loads_scenario(waypoints("[[0, 0], [1, 0], [0.3, 0]]", "stop_at = [1]")))
    fast = 'path = "circle"\ncenter = [0, 0]\nradius = 2.0\nlaps = 50'  # 0.59 rad per step
    with pytest.raises(ScenarioError, match="turns by") as err:
        check_plan(loads_scenario("dt = 0.01\n" + route(fast, 10.0, " ")))
    assert err.value.key == "duration"
