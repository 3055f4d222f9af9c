"""The MuJoCo plant: generated model, mass properties, open-loop agreement, CLI, scenario errors."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scenarios import ONE_FOLLOWER

from flatlab.mujoco_plant import MujocoOptions, traction_torque
from flatlab.params import RobotParams
from flatlab.scenario import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper_mujoco.toml"
SKIP = "needs MuJoCo: pip install 'flatlab[mujoco]'"


def needs_mujoco():
    return pytest.importorskip("mujoco", reason=SKIP)


def mujoco_text(table: str = "", plant: str = 'model = "mujoco"') -> str:
    return ONE_FOLLOWER + f"\n[robot]\ntorque_max = 1.0\n\n[plant]\n{plant}\n" + table


def simulate_cli(path, *args, timeout: float = 120, cwd=ROOT):
    """``flatlab simulate PATH ARGS`` in a fresh interpreter, as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "flatlab.cli", "simulate", str(path), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


def one_error_line(proc) -> str:
    """The single stderr line of a run that exits 2."""
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


# --- the model ----------------------------------------------------------------------------


def test_model_has_every_robot_of_every_trial_with_limited_motors():
    mujoco = needs_mujoco()
    from flatlab.mujoco_plant import robot_mjcf

    p = RobotParams(torque_max=0.8)
    poses = np.zeros((2, 3, 3))
    poses[..., 0] = np.arange(3)
    xml = robot_mjcf(p.perturbed({}, (2, 3)), np.full((2, 3, 2), p.r), poses)
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.nu == 2 * 6  # two motors per robot
    np.testing.assert_allclose(m.actuator_ctrlrange, np.tile([-0.8, 0.8], (12, 1)))
    assert all(m.actuator_ctrllimited)
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)}
    assert {f"free{k}" for k in range(6)} <= names
    assert {f"right{k}" for k in range(6)} | {f"left{k}" for k in range(6)} <= names
    # wheels on hinges about the body's y axis; free joints for the chassis
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    axes = m.jnt_axis[m.jnt_type == hinge]
    np.testing.assert_allclose(axes, np.tile([0, 1, 0], (12, 1)))
    # without collisions no bumper can touch anything; with them, pairs only within a trial
    assert not m.geom_contype[m.geom_size[:, 0] > p.b].any()
    xml = robot_mjcf(p, np.full((2, 3, 2), p.r), poses, MujocoOptions(collisions=True))
    assert mujoco.MjModel.from_xml_string(xml).npair == 2 * 3


def test_unlimited_torque_gives_unlimited_motors():
    mujoco = needs_mujoco()
    from flatlab.mujoco_plant import robot_mjcf

    xml = robot_mjcf(RobotParams(), np.full((1, 1, 2), 0.05), np.zeros((1, 1, 3)))
    assert not mujoco.MjModel.from_xml_string(xml).actuator_ctrllimited.any()


@pytest.mark.parametrize("caster", ["ball", "slider"])
def test_mass_centre_of_mass_and_yaw_inertia_match_robot_params(caster):
    mujoco = needs_mujoco()
    from flatlab.mujoco_plant import robot_inertia, robot_mjcf

    base = RobotParams(m=8.0, I=0.15, d=0.04, b=0.12, r=0.04)
    rel = {"m": np.array([[0.0, 0.2]]), "I": np.array([[0.1, -0.3]]), "d": np.array([[0.5, 0]])}
    true = base.perturbed(rel, (1, 2))
    poses = np.array([[[0.3, -0.2, 0.7], [1.0, 2.0, -2.5]]])
    xml = robot_mjcf(true, np.full((1, 2, 2), base.r), poses, MujocoOptions(caster=caster))
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for k in range(2):
        got = robot_inertia(m, d, k)
        assert got["m"] == pytest.approx(true.m[0, k], rel=1e-9)
        assert got["d"] == pytest.approx(true.d[0, k], rel=1e-9, abs=1e-12)
        assert got["lateral"] == pytest.approx(0.0, abs=1e-12)
        assert got["I"] == pytest.approx(true.I[0, k], rel=1e-9)


def test_too_heavy_wheels_are_refused_naming_the_key():
    needs_mujoco()
    from flatlab.mujoco_plant import robot_mjcf

    with pytest.raises(ValueError, match=r"plant\.mujoco\.wheel_mass"):
        robot_mjcf(
            RobotParams(),
            np.full((1, 1, 2), 0.05),
            np.zeros((1, 1, 3)),
            MujocoOptions(wheel_mass=4.9),
        )
    with pytest.raises(ValueError, match=r"plant\.mujoco\.wheel_mass.*yaw inertia"):
        robot_mjcf(
            RobotParams(I=0.01),
            np.full((1, 1, 2), 0.05),
            np.zeros((1, 1, 3)),
            MujocoOptions(wheel_mass=0.5),
        )


# --- open loop against flatlab's dynamic model ----------------------------------------------


def test_straight_line_open_loop_matches_the_dynamic_model_within_the_wheel_inertia():
    """Equal torques, 1 s: the distance differs by the wheels' and the ball's spin inertia.

    flatlab's wheels are massless; MuJoCo's have ``J = m_w r^2 / 2`` each, which adds
    ``2 J / r^2 = m_w`` to the mass the motors accelerate, and the rolling ball adds
    ``0.4 m_ball`` if it rolls. The rest is contact: the soft contact lets the tyres sink
    a fraction of a millimetre (a smaller rolling radius, so more force per torque, about
    +0.2 %) and the ball partly slides. Tolerance: distance and speed within 0.5 % of the
    inertia prediction, the path straight to 0.1 mm and 1e-4 rad.
    """
    needs_mujoco()
    from flatlab.mujoco_plant import open_loop

    p = RobotParams()
    tau = np.full((100, 2), 0.04)
    a = open_loop(p, tau, 0.01, start=(0.2, -0.1, 0.5))
    b = open_loop(p, tau, 0.01, start=(0.2, -0.1, 0.5), plant="dynamic")
    mw = MujocoOptions().wheel_mass
    ratio = p.m / (p.m + mw + 0.4 * 0.5 * mw)
    dist_a = np.hypot(*(a[-1, :2] - a[0, :2]))
    dist_b = np.hypot(*(b[-1, :2] - b[0, :2]))
    assert dist_a / dist_b == pytest.approx(ratio, rel=5e-3)
    assert a[-1, 3] / b[-1, 3] == pytest.approx(ratio, rel=5e-3)
    assert dist_a < dist_b  # the wheels' inertia is the larger effect
    assert abs(a[-1, 2] - 0.5) < 1e-4
    lateral = -np.sin(0.5) * (a[-1, 0] - 0.2) + np.cos(0.5) * (a[-1, 1] + 0.1)
    assert abs(lateral) < 1e-4


def test_turning_open_loop_agrees_with_the_dynamic_model():
    needs_mujoco()
    from flatlab.mujoco_plant import open_loop

    p = RobotParams()
    tau = np.zeros((150, 2))
    tau[:50] = 0.05
    tau[50:] = [0.06, 0.03]
    a = open_loop(p, tau, 0.01)
    b = open_loop(p, tau, 0.01, plant="dynamic")
    assert np.abs(a[:, :2] - b[:, :2]).max() < 0.01  # m, after 1.5 s and 0.22 m
    assert abs(a[-1, 2] - b[-1, 2]) < 0.02 * abs(b[-1, 2])


def test_hinge_friction_is_reported_as_the_torque_that_acted():
    needs_mujoco()
    from flatlab.mujoco_plant import MujocoPlant

    p = RobotParams(viscous=0.01)
    plant = MujocoPlant(p.perturbed({}, (1, 1)), np.full((1, 1, 2), p.r))
    x0 = np.array([[[0.0, 0.0, 0.0, 0.2, 0.0]]])
    state = plant.start(x0)
    w0 = plant.wheel_rates(state).copy()
    np.testing.assert_allclose(w0, 0.2 / p.r, rtol=1e-6)
    state, tau_f = plant.step(state, np.zeros((1, 1, 2)), 0.01)
    w1 = plant.wheel_rates(state)
    np.testing.assert_allclose(tau_f, 0.01 * w1, rtol=1e-3)  # at the end of the period
    assert np.all(w1 < w0)


def test_heading_continues_across_pi():
    needs_mujoco()
    from flatlab.mujoco_plant import MujocoPlant

    p = RobotParams()
    plant = MujocoPlant(p.perturbed({}, (1, 1)), np.full((1, 1, 2), p.r))
    state = plant.start(np.array([[[0.0, 0.0, 3.0, 0.0, 1.0]]]))
    for _ in range(50):
        state, _ = plant.step(state, np.zeros((1, 1, 2)), 0.01)
    theta = plant.pose(state)[0, 0, 2]
    assert 3.2 < theta < 3.6  # not wrapped to -pi


def test_collisions_push_or_pass_through_and_are_counted():
    needs_mujoco()
    from flatlab.mujoco_plant import MujocoPlant

    p = RobotParams(torque_max=1.0)
    x0 = np.array([[[0.0, 0.0, 0.0, 0.0, 0.0], [0.6, 0.0, np.pi, 0.0, 0.0]]])
    ends = {}
    for on in (True, False):
        plant = MujocoPlant(
            p.perturbed({}, (1, 2)),
            np.full((1, 2, 2), p.r),
            MujocoOptions(collisions=on),
            ("a", "b"),
        )
        state = plant.start(x0)
        for _ in range(200):
            state, _ = plant.step(state, np.full((1, 2, 2), 0.3), 0.01)
        x = plant.pose(state)[0]
        ends[on] = x[1, 0] - x[0, 0]  # b's x minus a's
        summary = plant.collision_summary()
        assert summary["enabled"] is on
        assert summary["count"] >= 1 and summary["pairs"][0][:2] == ["a", "b"]
        assert summary["contact_time"] > 0
    bumper = p.b + 0.2 * p.r + 0.02
    assert ends[True] > 2 * bumper - 0.01  # held apart by the bumpers
    assert ends[False] < 0  # passed through each other


def test_torque_beyond_traction_is_an_instability_error_not_garbage():
    needs_mujoco()
    from flatlab.run import run_scenario

    sc = loads_scenario(
        ONE_FOLLOWER.replace("distance = 0.52", "distance = 0.52\ninitial = [-0.49, -0.11, 0.0]")
        + '\n[plant]\nmodel = "mujoco"\n'
    )
    with pytest.raises(FloatingPointError, match="torque_max.*traction torque"):
        run_scenario(sc)


def test_slip_starts_where_the_load_transfer_predicts():
    """Equal torques from rest: the wheels grip below slip_torque and spin above it."""
    needs_mujoco()
    from flatlab.mujoco_plant import open_loop, slip_torque, wheel_slip

    p = RobotParams()
    limit = float(slip_torque(p))
    assert limit == pytest.approx(traction_torque(p) / (1 - 0.05 / 0.15))
    for factor, spins in ((0.9, False), (1.1, True)):
        x, w = open_loop(p, np.full((20, 2), factor * limit), 0.01, wheels=True)
        assert bool(np.abs(wheel_slip(x, w, p)).max() > 0.1) == spins, factor


def test_traction_torque_of_the_default_robot():
    # wheels carry m g (1 - d / x_c) with the caster at x_c = max(b, d + b/2) = 0.15 m
    assert traction_torque(RobotParams()) == pytest.approx(1.0 * 9.81 * 10 * (2 / 3) / 2 * 0.05)


# --- scenarios and the CLI ------------------------------------------------------------------


def test_paper_example_on_mujoco_from_the_cli():
    needs_mujoco()
    t0 = time.perf_counter()
    proc = simulate_cli(EXAMPLE, "--json")
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["scenario"]["plant"] == "mujoco"
    leader, *followers = doc["robots"]
    assert leader["final_tracking_error"] < 0.02  # m, to its goal
    assert all(f["final_tracking_error"] < 0.03 for f in followers)  # m, to their slots
    assert doc["collisions"] == {"enabled": True, "count": 0, "contact_time": 0.0, "pairs": []}
    assert wall < 60


def test_mujoco_keys_reach_the_plant():
    needs_mujoco()
    sc = loads_scenario(
        mujoco_text(
            "[plant.mujoco]\ntimestep = 0.002\nfriction = [0.8, 0.01, "
            '0.001]\ncaster = "slider"\ncollisions = true\n'
            "wheel_mass = 0.2\n"
        )
    )
    o = sc.plant.mujoco
    assert (o.timestep, o.friction, o.caster, o.collisions, o.wheel_mass) == (
        0.002,
        (0.8, 0.01, 0.001),
        "slider",
        True,
        0.2,
    )
    assert o.condim == 6
    assert loads_scenario(mujoco_text()).plant.mujoco == MujocoOptions()


def test_mujoco_scenario_with_uncertainty_and_monte_carlo_runs():
    needs_mujoco()
    from flatlab.run import run_monte_carlo

    sc = loads_scenario(
        mujoco_text("[uncertainty]\nm = 0.1\nr = 0.01\n\n[monte_carlo]\ntrials = 2\nseed = 3\n")
    )
    mc = run_monte_carlo(sc)
    assert mc.metrics["final_tracking_error"].shape == (2, 2)
    assert np.all(mc.metrics["final_tracking_error"] < 0.03)


BAD = [
    ("[plant.mujoco]\ntimestep = -0.001\n", "plant.mujoco.timestep", "[1e-05, 0.01]"),
    ("[plant.mujoco]\ntimestep = 0.003\n", "plant.mujoco.timestep", "divide"),
    ("[plant.mujoco]\ntimestep = 'fast'\n", "plant.mujoco.timestep", "number"),
    ("[plant.mujoco]\nfriction = [1.0, 0.0]\n", "plant.mujoco.friction", "3 numbers"),
    ("[plant.mujoco]\nfriction = [0.0, 0.0, 0.0]\n", "plant.mujoco.friction[0]", "(0, 10]"),
    ("[plant.mujoco]\nfriction = [1.0, -1.0, 0.0]\n", "plant.mujoco.friction[1]", "[0, 1]"),
    ("[plant.mujoco]\ncaster = 'wheel'\n", "plant.mujoco.caster", "'ball', 'slider'"),
    ("[plant.mujoco]\ncollisions = 'yes'\n", "plant.mujoco.collisions", "boolean"),
    ("[plant.mujoco]\nwheel_mass = 0\n", "plant.mujoco.wheel_mass", "(0, inf)"),
    ("[plant.mujoco]\ntimestap = 0.001\n", "plant.mujoco.timestap", "did you mean 'timestep'"),
]


@pytest.mark.parametrize("table, key, text", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_mujoco_options_name_the_key(table, key, text):
    needs_mujoco()
    with pytest.raises(ScenarioError) as err:
        loads_scenario(mujoco_text(table), "x.toml")
    assert err.value.key == key
    assert str(err.value).startswith(f"x.toml: {key}: ")
    assert text in err.value.message


def test_mujoco_table_needs_the_mujoco_model():
    with pytest.raises(ScenarioError) as err:
        loads_scenario(mujoco_text("[plant.mujoco]\ntimestep = 0.001\n", 'model = "dynamic"'))
    assert err.value.key == "plant.mujoco"


def test_missing_mujoco_is_a_clear_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    with pytest.raises(ScenarioError) as err:
        loads_scenario(mujoco_text(), "x.toml")
    assert err.value.key == "plant.model"
    assert "flatlab[mujoco]" in err.value.message


def test_bad_option_from_the_cli_is_one_line_and_exit_2(tmp_path):
    needs_mujoco()
    path = tmp_path / "bad.toml"
    path.write_text(mujoco_text("[plant.mujoco]\ntimestep = 0.02\n"))
    proc = simulate_cli(path, timeout=60)
    assert f"{path}: plant.mujoco.timestep: " in one_error_line(proc)
    assert proc.stdout == ""


def test_wheels_spinning_from_the_cli_is_one_line_naming_torque_max(tmp_path):
    """The paper's example without its torque limit: a clean diverged run, MuJoCo kept quiet."""
    needs_mujoco()
    path = tmp_path / "spin.toml"
    path.write_text(
        "\n".join(
            line for line in EXAMPLE.read_text().splitlines() if not line.startswith("torque_max")
        )
    )
    line = one_error_line(simulate_cli(path, cwd=tmp_path))  # MuJoCo's warning is not printed
    assert "diverged" in line and "robot.torque_max" in line
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # nor logged to a file
