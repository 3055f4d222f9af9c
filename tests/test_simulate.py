"""Closed-loop simulation: the leader tracking the paper's trajectory, error decay, the v = 0
guard in rest-to-rest runs, agreement with python-control, batching, RK4."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from flatlab.models import dynamic_rhs, extended_nlsys, extended_rhs
from flatlab.params import RobotParams
from flatlab.simulate import (
    PLANTS,
    Plant,
    TrackingResult,
    half_step_grid,
    rk4,
    simulate_tracking,
    time_grid,
)
from flatlab.tracking import ControllerConfig, FlatGains, tracking_inputs
from flatlab.trajectory import rest_to_rest

PAPER_GAINS = FlatGains.from_pairs([2, 1], [9, 6])
HEADING = math.atan2(0.5, 1.5)  # 0.3218 rad


@pytest.fixture(scope="module")
def paper():
    return rest_to_rest([0, 0], [1.5, 0.5], 15)


def all_finite(result: TrackingResult) -> bool:
    arrays = [result.t, result.state, result.inputs, result.reference, result.error,
              result.wheel_speeds]
    if result.torques is not None:
        arrays.append(result.torques)
    return all(np.all(np.isfinite(a)) for a in arrays)


def flat_velocity_error(result: TrackingResult) -> np.ndarray:
    """e' = F_d' - v (cos theta, sin theta), shape (n, ..., 2)."""
    X = result.state
    vel = X[..., 3:4] * np.stack([np.cos(X[..., 2]), np.sin(X[..., 2])], -1)
    return result.reference[..., 1] - vel


# --- (1) the paper's leader -------------------------------------------------------------------


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize(
    "initial, max_error_bound",
    [(None, 1e-9), ([0.0, 0.0, 0.0], 2e-3)],  # on the trajectory / Table 1's theta = 0
    ids=["on-trajectory", "table1-pose"],
)
def test_leader_tracks_paper_trajectory(paper, plant, initial, max_error_bound):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=initial, plant=plant)
    assert res.t[0] == 0.0 and res.t[-1] == pytest.approx(15.0)
    assert res.final_error < 1e-3
    assert res.max_error < max_error_bound
    np.testing.assert_allclose(res.state[-1, :2], [1.5, 0.5], atol=1e-3)
    assert all_finite(res)
    # the result's bookkeeping is consistent
    np.testing.assert_allclose(res.error, res.reference[..., 0] - res.state[..., :2], atol=0)
    np.testing.assert_allclose(res.tracking_error, np.hypot(*np.moveaxis(res.error, -1, 0)))
    assert res.rms_error <= res.max_error


def test_on_trajectory_run_reproduces_the_plan(paper):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01)
    s, u = paper.state(res.t)
    np.testing.assert_allclose(res.state[:, :2], s[:, :2], atol=1e-9)
    np.testing.assert_allclose(res.state[:, 3], s[:, 3], atol=1e-9)
    moving = np.abs(s[:, 3]) > 1e-6
    np.testing.assert_allclose(res.state[moving, 2], HEADING, atol=1e-9)
    np.testing.assert_allclose(res.inputs[:, 0], u[:, 0], atol=1e-9)


# --- (2) error decay at the rate of the poles -------------------------------------------------


@pytest.mark.parametrize(
    "initial",
    [[0.1, 0.0, HEADING + 0.3], [0.0, -0.1, HEADING - 0.3],
     [-0.1 * math.sin(HEADING), 0.1 * math.cos(HEADING), HEADING + 0.3]],
    ids=["dx+10cm,+0.3rad", "dy-10cm,-0.3rad", "lateral10cm,+0.3rad"],
)
def test_error_decays_at_pole_rate(paper, initial):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=initial)
    t = res.t
    active = res.guarded | res.clipped
    assert active[0]  # starts at rest: guard active
    early = np.nonzero(active & (t < 5.0))[0]
    late = np.nonzero(active & (t >= 5.0))[0]
    i1 = early[-1] + 1  # first sample of the linear regime
    i2 = late[0]  # the guard comes back as the robot stops
    assert t[i1] < 3.0 and t[i2] > 13.0
    assert not active[i1:i2].any()
    e = res.error
    de = flat_velocity_error(res)
    tt = t[i1:i2] - t[i1]
    for k, g in enumerate([PAPER_GAINS.x, PAPER_GAINS.y]):
        analytic = g.error_response(tt, e[i1, k], de[i1, k])
        np.testing.assert_allclose(e[i1:i2, k], analytic, atol=1e-5, rtol=0)
        # the modal quantity z = e' - p e is a pure exponential exp(p_slow t)
        p = g.poles()
        p_fast = p[0] if np.iscomplexobj(p) else p[np.argmin(p.real)]
        z = np.abs(de[i1:i2, k] - np.conj(p_fast) * e[i1:i2, k])
        ok = z > 1e-9  # above the integration round-off
        assert ok.sum() > 300
        slope = np.polyfit(tt[ok], np.log(z[ok]), 1)[0]
        assert slope == pytest.approx(-g.decay_rate, abs=5e-3)


def test_error_envelope_of_underdamped_axis(paper):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=[0.1, 0.0, HEADING + 0.3])
    ex = res.error[:, 0]
    t = res.t
    window = (t > 2.2) & (t < 14.0)
    a = np.abs(ex)
    peaks = np.nonzero(window[1:-1] & (a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    assert len(peaks) >= 4
    slope = np.polyfit(t[peaks], np.log(a[peaks]), 1)[0]
    assert slope == pytest.approx(-PAPER_GAINS.x.decay_rate, abs=0.02)
    # the peaks come every half period pi / omega_d
    omega_d = abs(PAPER_GAINS.x.poles()[0].imag)
    np.testing.assert_allclose(np.diff(t[peaks]), math.pi / omega_d, atol=0.02)


# --- (3) rest-to-rest runs stay finite --------------------------------------------------------

REST_CASES = {
    "table1-pose": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15), [0.0, 0.0, 0.0]),
    "heading-pi": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15), [0.0, 0.0, math.pi]),
    "heading-minus-half-pi": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15),
                              [0.0, 0.0, -math.pi / 2]),
    "offset-and-pi": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15), [-0.1, 0.1, math.pi]),
    "reverse": (lambda: rest_to_rest([1.5, 0.5], [0, 0], 15), [1.5, 0.5, HEADING]),
    "reverse-offset": (lambda: rest_to_rest([1.5, 0.5], [0, 0], 15), [1.55, 0.45, HEADING + 0.2]),
    "short": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 3), [0.05, 0.0, 0.0]),
    "long": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 40), [0.0, 0.05, math.pi]),
    "degree7": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=0.0, headingf=0.0),
                [0.0, 0.0, 0.0]),
    "degree7-off": (lambda: rest_to_rest([0, 0], [1.5, 0.5], 15, heading0=0.0, headingf=0.0),
                    [0.1, -0.1, -math.pi / 2]),
}


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("case", list(REST_CASES))
def test_rest_to_rest_runs_are_finite_and_guarded(case, plant):
    make, initial = REST_CASES[case]
    traj = make()
    cfg = ControllerConfig()
    # simulate past tf so that every robot comes to rest again
    duration = traj.duration + (10.0 if case == "short" else 0.0)
    res = simulate_tracking(traj, PAPER_GAINS, dt=0.02, initial=initial, plant=plant,
                            duration=duration, config=cfg,
                            direction=-1 if case.startswith("reverse") else 1)
    assert all_finite(res)
    assert np.abs(res.inputs[:, 1]).max() <= cfg.omega_max
    if plant == "dynamic":
        assert np.abs(res.state[:, 4]).max() <= cfg.omega_max * 1.05
    assert res.guarded[0]  # starting at rest
    assert res.guarded[-1]  # stopped again at the end
    assert res.guarded.any() and len(res.guard_times) == res.guarded.sum()
    assert res.final_error < 1e-3


def test_reverse_trajectory_is_driven_backwards():
    traj = rest_to_rest([1.5, 0.5], [0, 0], 15)
    res = simulate_tracking(traj, PAPER_GAINS, dt=0.01, initial=[1.5, 0.5, HEADING],
                            direction=-1)
    assert res.state[:, 3].max() <= 1e-9
    assert res.state[:, 3].min() == pytest.approx(-1.875 * math.hypot(1.5, 0.5) / 15, rel=1e-6)
    np.testing.assert_allclose(res.state[:, 2], HEADING, atol=1e-9)
    assert res.final_error < 1e-9


def test_guard_band_matches_v_floor(paper):
    cfg = ControllerConfig(v_floor=0.02)
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, config=cfg)
    np.testing.assert_array_equal(res.guarded, np.abs(res.state[:, 3]) < 0.02)
    np.testing.assert_allclose(res.guard_times, res.t[np.abs(res.state[:, 3]) < 0.02])


def test_omega_max_respected_when_it_binds(paper):
    cfg = ControllerConfig(omega_max=0.5)
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=[0.0, 0.1, -math.pi / 2],
                            config=cfg)
    assert res.clipped.any()
    assert np.abs(res.inputs[:, 1]).max() == pytest.approx(0.5)
    assert all_finite(res)


# --- (4) agreement with python-control --------------------------------------------------------

RTOL = dict(rtol=1e-10, atol=1e-10)


def test_agrees_with_python_control_single_nlsys(paper):
    cfg = ControllerConfig()
    rho0, rho1 = PAPER_GAINS.rho0, PAPER_GAINS.rho1

    def updfcn(t, x, u, params):
        inputs, _, _ = tracking_inputs(x, paper.flag(t, 2), rho0, rho1, cfg)
        return extended_rhs(x, inputs)

    closed = ct.nlsys(updfcn, None, inputs=0, states=["x", "y", "theta", "v"], outputs=4,
                      name="closed_loop")
    x0 = [0.0, 0.0, 0.0, 0.0]  # Table 1's pose: guarded start with a heading error
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.005, initial=x0, config=cfg)
    assert res.guarded[0] and res.guarded[-1]
    resp = ct.input_output_response(closed, res.t, 0, x0, solve_ivp_method="RK45",
                                    solve_ivp_kwargs=RTOL)
    np.testing.assert_allclose(resp.states.T, res.state, atol=1e-6, rtol=0)
    assert np.abs(resp.states[:2, -1] - [1.5, 0.5]).max() < 1e-3


def test_agrees_with_python_control_interconnect(paper):
    cfg = ControllerConfig()
    rho0, rho1 = PAPER_GAINS.rho0, PAPER_GAINS.rho1

    def control_law(t, x, u, params):
        inputs, _, _ = tracking_inputs(u, paper.flag(t, 2), rho0, rho1, cfg)
        return inputs

    controller = ct.nlsys(None, control_law, inputs=["x", "y", "theta", "v"],
                          outputs=["u_bar", "omega"], name="flat_controller")
    robot = extended_nlsys()
    closed = ct.interconnect(
        [robot, controller], inplist=[], inputs=[],
        outlist=["unicycle_ext.x", "unicycle_ext.y", "unicycle_ext.theta", "unicycle_ext.v"],
        outputs=["x", "y", "theta", "v"],
    )
    assert closed.nstates == 4 and closed.ninputs == 0
    # a 0.3 rad heading error at rest; the guard is active at the start (no omega clip:
    # a clip is a kink that fixed-step RK4 resolves only to low order)
    x0 = [0.0, 0.0, HEADING + 0.3, 0.0]
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.005, initial=x0, duration=5.0, config=cfg)
    assert res.guarded[0] and not res.clipped.any()
    assert res.max_error > 1e-4  # the heading error does disturb the position
    resp = ct.input_output_response(closed, res.t, 0, x0, solve_ivp_method="RK45",
                                    solve_ivp_kwargs=RTOL)
    np.testing.assert_allclose(resp.outputs.T, res.state, atol=1e-6, rtol=0)


# --- (5) batches --------------------------------------------------------------------------------


def test_batch_equals_single_runs():
    trajs = [
        rest_to_rest([0, 0], [1.5, 0.5], 15),
        rest_to_rest([-0.49, -0.11], [1.0, 0.33], 15),
        rest_to_rest([-1.03, -0.22], [0.17, 0.5], 15, heading0=0.0, headingf=0.0),
    ]
    follower1 = FlatGains.from_pairs([3, 2], [8, 5])
    gains = [PAPER_GAINS, follower1, FlatGains.from_pairs([2, 1], [9, 6])]
    initial = np.array([[0.0, 0.0, 0.0], [-0.4, -0.1, 0.5], [-1.0, -0.3, math.pi]])
    for plant in PLANTS:
        batch = simulate_tracking(trajs, gains, dt=0.02, initial=initial, plant=plant)
        assert batch.state.shape == (len(batch.t), 3, 4 if plant == "kinematic" else 5)
        assert batch.reference.shape == (len(batch.t), 3, 2, 3)
        assert batch.guarded.shape == (len(batch.t), 3)
        assert batch.final_error.shape == (3,)
        for i in range(3):
            single = simulate_tracking(trajs[i], gains[i], dt=0.02, initial=initial[i],
                                       plant=plant)
            for name in ("state", "inputs", "reference", "error", "wheel_speeds"):
                np.testing.assert_allclose(getattr(batch, name)[:, i], getattr(single, name),
                                           rtol=0, atol=1e-12, err_msg=name)
            np.testing.assert_array_equal(batch.guarded[:, i], single.guarded)
            np.testing.assert_array_equal(batch.clipped[:, i], single.clipped)
            if plant == "dynamic":
                np.testing.assert_allclose(batch.torques[:, i], single.torques, atol=1e-12)


def test_batch_single_gains_broadcast_and_count_mismatch():
    trajs = [rest_to_rest([0, 0], [1, 0], 10), rest_to_rest([0, 1], [1, 1], 10)]
    a = simulate_tracking(trajs, PAPER_GAINS, dt=0.05)
    b = simulate_tracking(trajs, [PAPER_GAINS, PAPER_GAINS], dt=0.05)
    np.testing.assert_array_equal(a.state, b.state)
    with pytest.raises(ValueError, match="gains: expected 2"):
        simulate_tracking(trajs, [PAPER_GAINS] * 3, dt=0.05)


# --- (6) integrator, grids, validation ---------------------------------------------------------


def test_rk4_fourth_order_on_linear_ode():
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    x0 = np.array([1.0, 0.0])
    w, V = np.linalg.eig(A)
    exact = (V @ np.diag(np.exp(w * 2.0)) @ np.linalg.solve(V, x0)).real
    errors = []
    steps = [0.1, 0.05, 0.025, 0.0125]
    for h in steps:
        t = time_grid(2.0, h)
        X = rk4(lambda j, x: A @ x, x0, t)
        assert X.shape == (len(t), 2)
        errors.append(np.abs(X[-1] - exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 4.0, atol=0.15)


def test_rk4_time_dependent_uses_half_step_grid():
    # x' = cos(t), x(0) = 0 -> sin(t); f sees the time through the half-step index
    t = time_grid(3.0, 0.1)
    th = half_step_grid(t)
    X = rk4(lambda j, x: np.cos(th[j]) * np.ones_like(x), np.zeros(3), t)
    assert X.shape == (len(t), 3)
    np.testing.assert_allclose(X[:, 0], np.sin(t), atol=1e-6)
    errors = []
    for h in (0.2, 0.1):
        tg = time_grid(3.0, h)
        thg = half_step_grid(tg)
        Y = rk4(lambda j, x, thg=thg: np.cos(thg[j]) + 0 * x, 0.0, tg)
        errors.append(abs(Y[-1] - np.sin(3.0)))
    assert math.log2(errors[0] / errors[1]) == pytest.approx(4.0, abs=0.3)


def test_rk4_raises_on_blow_up():
    t = time_grid(2.0, 0.1)
    with np.errstate(over="ignore", invalid="ignore"):
        with pytest.raises(FloatingPointError, match="non-finite at step"):
            rk4(lambda j, x: x**2, np.array([1.0]), t)


def test_half_step_grid():
    t = np.array([0.0, 1.0, 3.0])
    np.testing.assert_array_equal(half_step_grid(t), [0.0, 0.5, 1.0, 2.0, 3.0])


def test_time_grid():
    t = time_grid(15.0, 0.01, t0=2.0)
    assert len(t) == 1501 and t[0] == 2.0 and t[-1] == pytest.approx(17.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    assert len(time_grid(1.0, 1.0)) == 2


@pytest.mark.parametrize(
    "duration, dt, match",
    [(0.0, 0.01, "duration must be"), (-1.0, 0.01, "duration must be"),
     (np.inf, 0.01, "duration must be"), (1.0, 0.0, "dt must be"), (1.0, -0.1, "dt must be"),
     (1.0, np.nan, "dt must be"), (1.0, 2.0, r"dt must be in \(0, duration\]")],
)
def test_time_grid_validation(duration, dt, match):
    with pytest.raises(ValueError, match=match):
        time_grid(duration, dt)


def test_time_grid_shorter_last_step():
    t = time_grid(1.0, 0.3, t0=-1.0)
    np.testing.assert_allclose(t, [-1.0, -0.7, -0.4, -0.1, 0.0], atol=1e-15)
    assert t[-1] == 0.0
    # round-off in duration / dt does not create a sliver step
    assert len(time_grid(15.0, 0.1)) == 151
    assert len(time_grid(0.3, 0.1)) == 4


def test_simulate_duration_not_a_multiple_of_dt(paper):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.035, initial=[0.0, 0.0, 0.0])
    assert len(res.t) == 430
    assert res.t[-1] == 15.0 and res.t[-2] == pytest.approx(14.98)
    assert res.final_error < 1e-3 and all_finite(res)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"kind": "wheeled"}, "plant kind must be one of"), ({"kind": ""}, "plant kind"),
     ({"omega_bandwidth": 0.0}, "omega_bandwidth"),
     ({"omega_bandwidth": np.nan}, "omega_bandwidth")],
)
def test_plant_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Plant(**kwargs)


def test_plant_string_and_model():
    assert Plant().n_states == 4 and Plant("dynamic").n_states == 5
    p, q = RobotParams(m=8.0), RobotParams(m=9.0)
    assert Plant("dynamic", params=p).model is p
    assert Plant("dynamic", params=p, nominal=q).model is q
    with pytest.raises(ValueError, match="plant kind"):
        simulate_tracking(rest_to_rest([0, 0], [1, 0], 1), PAPER_GAINS, plant="nope")


@pytest.mark.parametrize(
    "initial, plant",
    [([0.0, 0.0], "kinematic"), ([0.0, 0.0, 0.0, 0.0, 0.0], "kinematic"),
     ([0.0, 0.0, 0.0, 0.0], "dynamic"), ([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "kinematic"),
     (np.zeros((1, 2)), "dynamic")],
)
def test_initial_shape_validation(paper, initial, plant):
    with pytest.raises(ValueError, match="initial must have shape"):
        simulate_tracking(paper, PAPER_GAINS, dt=0.5, initial=initial, plant=plant)


@pytest.mark.parametrize("bad", [[0.0, np.nan, 0.0], [np.inf, 0.0, 0.0]])
def test_initial_must_be_finite(paper, bad):
    with pytest.raises(ValueError, match="initial must be finite"):
        simulate_tracking(paper, PAPER_GAINS, dt=0.5, initial=bad)


def test_initial_full_state_sets_speed(paper):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=[0.0, 0.0, HEADING, 0.05],
                            duration=1.0)
    assert res.state[0, 3] == 0.05
    dyn = simulate_tracking(paper, PAPER_GAINS, dt=0.01, plant="dynamic", duration=1.0,
                            initial=[0.0, 0.0, HEADING, 0.05, 0.3])
    np.testing.assert_array_equal(dyn.state[0], [0.0, 0.0, HEADING, 0.05, 0.3])
    # a pose only: v and omega start from the plan (rest)
    pose = simulate_tracking(paper, PAPER_GAINS, dt=0.01, plant="dynamic", duration=1.0,
                             initial=[0.1, 0.0, 0.2])
    np.testing.assert_allclose(pose.state[0], [0.1, 0.0, 0.2, 0.0, 0.0], atol=1e-15)


# --- the dynamic plant --------------------------------------------------------------------------


def test_dynamic_plant_exact_model_tracks(paper):
    params = RobotParams(viscous=0.0, coulomb=0.0)
    plant = Plant("dynamic", params=params, nominal=params)
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, initial=[0.0, 0.0, 0.0], plant=plant)
    assert res.final_error < 1e-3
    assert res.torques is not None and res.torques.shape == (len(res.t), 2)
    assert np.all(np.isfinite(res.torques))
    # computed torque realises the commanded u_bar exactly
    accel = dynamic_rhs(res.state, res.torques, params)
    np.testing.assert_allclose(accel[:, 3], res.inputs[:, 0], atol=1e-12)
    # and omega follows its command with the inner-loop bandwidth
    np.testing.assert_allclose(accel[:, 4], 20.0 * (res.inputs[:, 1] - res.state[:, 4]),
                               atol=1e-10)
    # wheel speeds are those of the plant's v and omega
    r, b = params.r, params.b
    np.testing.assert_allclose(res.wheel_speeds[:, 0], (res.state[:, 3] + b * res.state[:, 4]) / r)


def test_dynamic_plant_with_friction_and_model_error_still_tracks(paper):
    true = RobotParams(viscous=0.01, coulomb=0.02)
    plant = Plant("dynamic", params=true, nominal=true.scaled(m=1.1, I=0.9))
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, plant=plant)
    assert all_finite(res)
    assert res.max_error < 5e-3
    # The plant's Coulomb friction is stick-slip: near rest the controller's smooth tanh
    # compensation fades below it and static friction holds the robot about 1.4 mm short.
    assert res.final_error < 2e-3
    # friction needs holding torque while moving
    assert np.abs(res.torques).max() > 0.02


def test_torque_limit_is_applied(paper):
    params = RobotParams(torque_max=0.05)
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.01, plant=Plant("dynamic", params=params),
                            initial=[0.1, -0.1, 1.0])
    assert np.abs(res.torques).max() <= 0.05 + 1e-15
    assert all_finite(res)


def test_kinematic_result_has_no_torques(paper):
    res = simulate_tracking(paper, PAPER_GAINS, dt=0.5)
    assert res.torques is None
    assert res.state.shape == (31, 4)
