"""The tracking law's start-up guard: forward where the plan is forward, exact law elsewhere."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatlab import paper
from flatlab.paths import guard_direction, waypoints
from flatlab.run import run_scenario
from flatlab.scenario import load_scenario, loads_scenario
from flatlab.simulate import simulate_formation, simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains, direction_guard, tracking_inputs
from flatlab.trajectory import rest_to_rest

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper.toml"
G = FlatGains.from_pairs([2.0, 1.0], [9.0, 6.0])
CFG = ControllerConfig()


def paper_with_leader_at(pose) -> str:
    text = PAPER_TOML.read_text()
    return text.replace("initial = [0.0, 0.0, 0.0]", f"initial = {list(pose)}", 1)


# --- the guard itself -------------------------------------------------------------------


def test_guard_is_the_identity_when_free_or_moving_with_the_plan():
    rng = np.random.default_rng(0)
    u, perp, om = rng.normal(size=(3, 500))
    v = rng.uniform(CFG.v_floor, 1.0, 500)  # w = sigma v >= v_floor
    for sigma, vv in ((1.0, v), (-1.0, -v), (0.0, rng.normal(size=500))):
        u2, om2 = direction_guard(u, perp, om, vv, sigma, CFG)
        assert np.array_equal(u2, u) and np.array_equal(om2, om)


def test_guard_keeps_the_speed_from_crossing_zero_and_turns_toward_delta():
    # at rest, the flat law asks to accelerate straight backwards: the guard holds v = 0
    # and turns (positive angle: delta slightly to the left of straight behind)
    u, perp = np.array([-1.0]), np.array([0.1])
    u2, om2 = direction_guard(u, perp, np.array([0.0]), np.array([0.0]), 1.0, CFG)
    assert u2[0] == 0.0
    assert om2[0] == pytest.approx(CFG.turn_gain * math.atan2(0.1, -1.0))
    # moving the wrong way: pushed back toward rest
    u3, _ = direction_guard(u, perp, np.array([0.0]), np.array([-0.02]), 1.0, CFG)
    assert u3[0] > 0
    # below the guard speed, braking is limited to -k_v w v_f / (v_f - w)
    w = 0.5 * CFG.v_floor
    u4, _ = direction_guard(np.array([-5.0]), perp, np.array([0.0]), np.array([w]), 1.0, CFG)
    assert u4[0] == pytest.approx(-CFG.startup_rate * w * 2.0)
    # a round-off delta does not steer
    _, om5 = direction_guard(
        np.array([-1e-17]), np.array([1e-17]), np.array([0.0]), np.array([0.0]), 1.0, CFG
    )
    assert om5[0] == 0.0


def test_guard_is_odd_in_the_direction():
    # reversing the plan's sense and the robot (theta + pi, -v) mirrors the guard
    rng = np.random.default_rng(1)
    u, perp, om = rng.normal(size=(3, 200))
    v = rng.uniform(-0.02, 0.02, 200)
    a = direction_guard(u, perp, om, v, 1.0, CFG)
    b = direction_guard(-u, -perp, om, -v, -1.0, CFG)
    np.testing.assert_allclose(b[0], -a[0])
    np.testing.assert_allclose(b[1], a[1])


# --- the paper's case is unchanged ------------------------------------------------------


def test_paper_run_is_bit_for_bit_the_unguarded_law():
    sc = load_scenario(PAPER_TOML)
    _, guarded = run_scenario(sc)
    fm = paper.formation()
    res_off = simulate_formation(
        fm, initial=guarded.state[0], config=ControllerConfig(keep_direction=False)
    )
    assert np.array_equal(guarded.state, res_off.state)


def test_fused_and_general_paths_agree_with_the_guard_active():
    # the guard in the fused kernel and in the general path: same numbers
    traj = rest_to_rest([0, 0], [1.5, 0.5], 15)
    init = np.array([[0.05, -0.05, math.pi], [0.0, 0.1, 2.0]])
    fused = simulate_tracking([traj, traj], [G, G], initial=init, dt=0.01)
    general = simulate_tracking(
        [traj, traj],
        [G, G],
        initial=init,
        dt=0.01,
        config=ControllerConfig(saturate_wheels=True, omega_max=5.0),
    )
    # saturate_wheels forces the general path; the default robot's wheel limit is not reached
    # (the only clipping is omega_max during the turn in place, in both runs)
    assert np.abs(general.wheel_speeds).max() < 0.9 * 20.0
    np.testing.assert_array_equal(fused.clipped, general.clipped)
    np.testing.assert_allclose(fused.state, general.state, atol=1e-9)
    assert fused.state[:, :, 3].min() > -1e-3  # and both drive forwards


# --- off-plan starts drive forwards -----------------------------------------------------


@pytest.mark.parametrize(
    "pose",
    [[0.05, -0.05, 0.0], [0.0, 0.0, math.pi], [-0.05, 0.05, -math.pi / 2], [0.03, 0.06, 2.5]],
)
def test_off_plan_leader_converges_driving_forwards(pose):
    fm, res = run_scenario(loads_scenario(paper_with_leader_at(pose)))
    v = res.state[:, 0, 3]
    assert v.min() > -1e-3  # never backs along the path (allowing mm/s settling)
    plan_heading = math.atan2(0.5, 1.5)
    assert abs(math.remainder(res.state[-1, 0, 2] - plan_heading, 2 * math.pi)) < 0.01
    assert res.final_error[0] < 2e-3
    assert np.all(np.isfinite(res.state))


def test_seven_centimetre_case_without_the_guard_drives_backwards():
    # the behaviour the guard removes, reproduced
    sc = loads_scenario(paper_with_leader_at([0.05, -0.05, 0.0]))
    from flatlab.run import _initial, scenario_formation

    fm = scenario_formation(sc)
    res = simulate_formation(
        fm, initial=_initial(sc, fm), config=ControllerConfig(keep_direction=False)
    )
    assert np.mean(res.state[:, 0, 3] < 0) > 0.9
    assert (
        abs(math.remainder(res.state[-1, 0, 2] - (math.atan2(0.5, 1.5) - math.pi), 2 * math.pi))
        < 0.01
    )


def test_once_aligned_the_error_obeys_eq_29():
    """After the start-up, e(t) is the analytic solution of e'' + rho1 e' + rho0 e = 0."""
    traj = rest_to_rest([0, 0], [1.5, 0.5], 15)
    res = simulate_tracking(traj, G, initial=[0.05, -0.05, math.pi], dt=0.005)
    v, th = res.state[:, 3], res.state[:, 2]
    # guard off: speed above v_floor along the plan from t1 on (until the plan slows down)
    k1 = int(np.argmax(res.t >= 4.0))
    k2 = int(np.argmax(res.t >= 12.0))
    assert np.all(v[k1:k2] > CFG.v_floor)
    e = res.error[k1:k2]
    de = res.reference[k1:k2, :, 1] - np.stack([v * np.cos(th), v * np.sin(th)], -1)[k1:k2]
    # the law's inputs there are exactly eqs. (27)-(28): the guard changes nothing
    sigma = guard_direction(traj, res.t[k1:k2])
    assert np.any(sigma != 0)
    x, r = res.state[k1:k2], res.reference[k1:k2]
    plain = tracking_inputs(x, r, G.rho0, G.rho1)[0]
    np.testing.assert_array_equal(plain, tracking_inputs(x, r, G.rho0, G.rho1, direction=sigma)[0])
    np.testing.assert_allclose(plain, res.inputs[k1:k2], rtol=0, atol=1e-13)  # fused kernel
    tt = res.t[k1:k2] - res.t[k1]
    for axis, g in enumerate((G.x, G.y)):
        analytic = g.error_response(tt, e[0, axis], de[0, axis])
        scale = max(abs(e[0, axis]), abs(de[0, axis]), 1e-6)
        np.testing.assert_allclose(e[:, axis], analytic, atol=1e-6 * scale + 1e-10)
    assert np.abs(e[0]).max() > 1e-4  # a real transient was checked, not zeros


def test_reverse_leg_backs_up_and_forward_leg_does_not():
    p = waypoints([[0, 0], [1.2, 0.0], [0.4, 0.4]], 24.0, stop_at=[1])
    res = simulate_tracking(p, G, initial=[0.02, -0.03, 0.4], duration=27.0, dt=0.01)
    sign = p.direction(np.clip(res.t, 0, 24))
    v = res.state[:, 3]
    assert (v * sign).min() > -1e-3
    assert v[sign < 0].min() < -0.05
    assert np.hypot(*(res.state[-1, :2] - [0.4, 0.4])) < 2e-3


def test_cli_json_before_after_paper_unchanged(tmp_path):
    exe = str(Path(sys.executable).with_name("flatlab"))
    out = subprocess.run(
        [exe, "simulate", str(PAPER_TOML), "--json"], capture_output=True, text=True, check=True
    ).stdout
    doc = json.loads(out)
    leader = doc["robots"][0]
    assert leader["final_tracking_error"] < 1e-6
    assert leader["final_pose"][0] == pytest.approx(1.5, abs=1e-6)


def test_dynamic_plant_drives_forward_after_an_off_plan_start():
    """The torque-driven plant gets the start-up guard too: the 7 cm off-start drives forwards."""
    from flatlab.run import run_scenario
    from flatlab.scenario import loads_scenario

    text = (ROOT / "examples" / "paper.toml").read_text()
    text = text.replace("initial = [0.0, 0.0, 0.0]", "initial = [0.05, -0.05, 0.0]", 1)
    fm, res = run_scenario(loads_scenario(text + '\n[plant]\nmodel = "dynamic"\n'))
    v = res.state[..., 3]
    assert np.mean(v[:, 0] < -1e-6) < 0.02  # only the start-up transient, if at all
    assert abs(np.cos(res.state[-1, 0, 2] - 0.3218)) > 0.999  # ends along the plan, not reversed
    assert np.cos(res.state[-1, 0, 2] - 0.3218) > 0
    assert np.abs(fm.slot_errors(res.state)[-1]).max() < 0.01
