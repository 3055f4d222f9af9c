"""The tracking law as python-control systems: controller, references, the interconnected loop."""

from __future__ import annotations

import dataclasses

import control as ct
import numpy as np
import pytest

from flatlab import paper
from flatlab.ctsys import (
    POSE_SIGNALS,
    REFERENCE_SIGNALS,
    closed_loop_initial_state,
    flat_tracking_controller,
    formation_closed_loop,
    formation_reference,
    formation_reference_inputs,
    trajectory_reference,
)
from flatlab.models import kinematic_nlsys
from flatlab.simulate import simulate_formation, simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains, tracking_inputs
from flatlab.trajectory import rest_to_rest

GAINS = FlatGains.from_pairs([2.0, 1.0], [9.0, 6.0])
TIGHT = {"rtol": 1e-9, "atol": 1e-11}
STEP, STRIDE = 0.0002, 250


def _random_inputs(rng, n):
    ref = rng.normal(size=(n, 2, 3))
    pose = rng.normal(size=(n, 3))
    v = rng.normal(scale=0.3, size=n)
    v[:5] = [0.0, 1e-4, -3e-3, 0.01, -0.02]  # at rest, inside and at the guard
    return ref, pose, v


@pytest.mark.parametrize(
    "config", [ControllerConfig(), ControllerConfig(v_floor=0.05, omega_max=1.0)]
)
def test_controller_is_flatlabs_law(config):
    rng = np.random.default_rng(4)
    ref, pose, v = _random_inputs(rng, 200)
    ctrl = flat_tracking_controller(GAINS, config=config)
    state = np.concatenate([pose, v[:, None]], axis=1)
    expected, guarded, clipped = tracking_inputs(state, ref, GAINS.rho0, GAINS.rho1, config)
    assert guarded.any() and (config.omega_max == np.inf or clipped.any())
    for i in range(len(v)):
        u = np.concatenate([ref[i].T.ravel(), pose[i]])  # xd, yd, xd', yd', xd'', yd''
        np.testing.assert_allclose(ctrl.dynamics(0.0, [v[i]], u), [expected[i, 0]], rtol=1e-14)
        np.testing.assert_allclose(ctrl.output(0.0, [v[i]], u), [v[i], expected[i, 1]], rtol=1e-14)
    assert np.all(np.abs(expected[:, 1]) <= config.omega_max)


def test_controller_signals():
    ctrl = flat_tracking_controller(GAINS, name="c")
    assert ctrl.input_labels == list(REFERENCE_SIGNALS + POSE_SIGNALS)
    assert ctrl.state_labels == ["v"]
    assert ctrl.output_labels == ["v", "omega"]
    assert ctrl.name == "c"
    with pytest.raises(ValueError, match="gains must be a flatlab.tracking.FlatGains"):
        flat_tracking_controller((2.0, 1.0))
    with pytest.raises(ValueError, match="inputs of the tracking controller are fixed"):
        flat_tracking_controller(GAINS, inputs=3)


def test_controller_linearises_to_the_endogenous_map():
    """d omega / d F_d'' at v != 0: the row e_perp / v of eq. (20) inverted."""
    theta, v = 0.4, 0.3
    ctrl = flat_tracking_controller(GAINS)
    u0 = np.zeros(9)
    u0[8] = theta
    lin = ct.linearize(ctrl, [v], u0)
    c, s = np.cos(theta), np.sin(theta)
    # inputs 4, 5 are xd'', yd'': u_bar = delta . e_theta (B row), omega = delta . e_perp / v (D)
    np.testing.assert_allclose(lin.B[0, 4:6], [c, s], atol=1e-6)
    np.testing.assert_allclose(lin.D[1, 4:6], [-s / v, c / v], atol=1e-5)
    # the speed feedback: d u_bar / d v = -rho1 (velocity error along the heading)
    expected = -(GAINS.rho1[0] * c * c + GAINS.rho1[1] * s * s)
    np.testing.assert_allclose(lin.A[0, 0], expected, atol=1e-6)


def test_single_robot_loop_matches_simulate_tracking():
    traj = rest_to_rest([0.0, 0.0], [1.5, 0.5], 15.0)
    ref = trajectory_reference(traj, name="ref")
    robot = kinematic_nlsys(name="robot")
    ctrl = flat_tracking_controller(GAINS, name="ctrl")
    conn = [["robot.v", "ctrl.v"], ["robot.omega", "ctrl.omega"]]
    conn += [[f"ctrl.{s}", f"robot.{s}"] for s in POSE_SIGNALS]
    conn += [[f"ctrl.{s}", f"ref.{s}"] for s in REFERENCE_SIGNALS]
    loop = ct.interconnect(
        [ref, robot, ctrl],
        connections=conn,
        inplist=[],
        outlist=["robot.x", "robot.y", "robot.theta", "ctrl.v"],
    )
    start = np.array([0.2, -0.1, 0.5])
    sim = simulate_tracking(traj, GAINS, initial=start, duration=6.0, dt=0.001)
    T = sim.t[::100]
    resp = ct.input_output_response(loop, T, 0, np.append(start, 0.0), solve_ivp_kwargs=TIGHT)
    # 1e-5: RK4 at 1 ms steps across the omega clip's kink (the start turns at omega_max)
    assert sim.clipped.any()
    np.testing.assert_allclose(resp.outputs.T, sim.state[::100], atol=1e-5)
    assert np.abs(resp.outputs[:2, -1] - traj(6.0)).max() < 0.02  # and it converges


@pytest.fixture(scope="module")
def paper_runs():
    fm = paper.formation()
    init = paper.table2_initial_poses()
    # 0.2 ms steps: the clip at omega_max makes RK4's error at 1 ms steps 6e-5 rad
    sim = simulate_formation(fm, initial=init, duration=3.0, dt=STEP)
    loop = formation_closed_loop(fm)
    T = sim.t[::STRIDE]
    X0 = closed_loop_initial_state(loop, fm, init)
    resp = ct.input_output_response(loop, T, 0, X0, solve_ivp_kwargs=TIGHT)
    return fm, init, sim, loop, T, X0, resp


def test_formation_loop_matches_simulate_formation(paper_runs):
    fm, _, sim, loop, T, _, resp = paper_runs
    assert (loop.nstates, loop.ninputs, loop.noutputs) == (12, 0, 15)
    out = resp.outputs.reshape(3, 5, -1)  # robot, [x, y, theta, v, omega], time
    state = sim.state[::STRIDE]  # (n, robots, 4)
    np.testing.assert_allclose(np.moveaxis(out[:, :4], -1, 0), state, atol=1e-5)
    np.testing.assert_allclose(out[:, 4].T, sim.inputs[::STRIDE, :, 1], atol=1e-3)
    # the followers start off their slots with the guard and the clip active
    assert sim.guarded[:, 1:].any() and sim.clipped[:, 1:].any()


def test_formation_loop_with_reference_inputs(paper_runs):
    fm, _, _, _, T, X0, resp = paper_runs
    loop = formation_closed_loop(fm, references="input")
    assert loop.ninputs == 18
    assert loop.input_labels[:6] == [f"leader_{s}" for s in REFERENCE_SIGNALS]
    fine = np.linspace(T[0], T[-1], 50 * (len(T) - 1) + 1)
    U = formation_reference_inputs(fm, fine)
    assert U.shape == (18, fine.size)
    inp = ct.input_output_response(loop, fine, U, X0, solve_ivp_kwargs=TIGHT)
    # linear interpolation of the sampled plan: close to the exact reference block
    np.testing.assert_allclose(inp.outputs[:, ::50], resp.outputs, atol=2e-3)


def test_reference_block_outputs_the_planned_jets():
    fm = paper.formation()
    ref = formation_reference(fm)
    t = 4.2
    jets = fm.planned_jets(np.array([t]), 2)[0]  # (robots, 2, 3)
    y = ref.output(t, [], [])
    np.testing.assert_allclose(y.reshape(3, 3, 2).transpose(0, 2, 1), jets, rtol=1e-15)
    U = formation_reference_inputs(fm, [t])
    np.testing.assert_allclose(U[:, 0], y, rtol=1e-15)


def test_initial_state_mapping(paper_runs):
    fm, init, _, loop, *_ = paper_runs
    X0 = closed_loop_initial_state(loop, fm, init)
    for i, n in enumerate(fm.names):
        np.testing.assert_array_equal(
            X0[[loop.find_state(f"{n}_{s}") for s in ("x", "y", "theta")]], init[i]
        )
        assert X0[loop.find_state(f"{n}_ctrl_v")] == 0.0  # at rest on a rest-to-rest plan
    on_plan = closed_loop_initial_state(loop, fm)
    np.testing.assert_allclose(on_plan[[0, 1]], fm.planned_jets(np.array([0.0]), 2)[0, 0, :, 0])
    with pytest.raises(ValueError, match="one trial"):
        closed_loop_initial_state(loop, fm, np.zeros((2, 3, 3)))


def test_unsupported_formations_and_options():
    fm = paper.formation()
    with pytest.raises(ValueError, match="references must be 'system' or 'input'"):
        formation_closed_loop(fm, references="table")
    measured = dataclasses.replace(fm, reference="measured")
    with pytest.raises(ValueError, match="reference='planned', bearing_frame='leader'"):
        formation_closed_loop(measured)
    own = dataclasses.replace(fm, bearing_frame="follower")
    with pytest.raises(ValueError, match="bearing_frame='follower'"):
        formation_reference_inputs(own, [0.0])
