"""Pole-placement sweeps, frozen linearisations, error prediction and open-loop replays."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from flatlab import paper, sweeps
from flatlab.models import dynamic_nlsys, kinematic_nlsys
from flatlab.simulate import simulate_open_loop, simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains, Gains
from flatlab.trajectory import heading_at_rest

PATH_HEADING = math.atan2(0.5, 1.5)


@pytest.fixture(scope="module")
def traj():
    return paper.leader_trajectory()


@pytest.fixture(scope="module")
def leader_gains():
    g = paper.GAINS["leader"].value
    return FlatGains.from_pairs(g["x"], g["y"])


@pytest.fixture(scope="module")
def heading_run(traj, leader_gains):
    """Leader from rest on the start point with a 0.5 rad heading error."""
    return simulate_tracking(traj, leader_gains, initial=[0.0, 0.0, PATH_HEADING + 0.5])


@pytest.fixture(scope="module")
def small_sweep():
    return sweeps.pole_sweep([-1.0, -3.0], duration=8.0, config=ControllerConfig(omega_max=np.inf))


# --- convergence_time ---------------------------------------------------------------------


def test_convergence_time_last_crossing():
    t = np.arange(6.0)
    e = np.array([5.0, 0.1, 3.0, 0.5, 0.2, 0.1])
    assert sweeps.convergence_time(t, e, tol=1.0) == 3.0


def test_convergence_time_always_below_and_never():
    t = np.arange(4.0)
    assert sweeps.convergence_time(t, np.zeros(4), tol=1.0) == 0.0
    assert np.isnan(sweeps.convergence_time(t, np.array([0.0, 0.0, 0.0, 2.0]), tol=1.0))


def test_convergence_time_vectorised_and_signed():
    t = np.arange(4.0)
    e = np.array([[2.0, -2.0], [0.1, -2.0], [0.1, -0.1], [0.1, 0.1]])
    np.testing.assert_array_equal(sweeps.convergence_time(t, e, tol=1.0), [1.0, 2.0])


# --- quantities derived from a run --------------------------------------------------------


def test_delta_and_effort_vanish_on_the_plan(traj, leader_gains):
    res = simulate_tracking(traj, leader_gains, duration=5.0)
    delta = sweeps.commanded_delta(res, leader_gains)
    np.testing.assert_allclose(delta, res.reference[..., 2], atol=1e-9)
    assert sweeps.feedback_effort(res, leader_gains) < 1e-12


def test_delta_matches_the_law_and_effort_positive(heading_run, leader_gains):
    res = heading_run
    delta = sweeps.commanded_delta(res, leader_gains)
    v, th = res.state[:, 3], res.state[:, 2]
    de = res.reference[:, :, 1] - np.stack([v * np.cos(th), v * np.sin(th)], -1)
    expected = res.reference[:, :, 2] + leader_gains.rho1 * de + leader_gains.rho0 * res.error
    np.testing.assert_allclose(delta, expected, atol=1e-12)
    assert sweeps.feedback_effort(res, leader_gains) > 0


def test_unguarded_turn_rate_equals_applied_where_exact(heading_run, leader_gains):
    res = heading_run
    raw = sweeps.unguarded_turn_rate(res, leader_gains)
    exact = ~(res.guarded | res.clipped)
    assert exact.sum() > 100
    np.testing.assert_allclose(raw[exact], res.inputs[exact, 1], rtol=1e-9, atol=1e-12)
    # inside the guard band the raw formula exceeds the applied turn rate
    inside = res.guarded & (np.abs(res.inputs[:, 1]) > 1e-6)
    assert np.all(np.abs(raw[inside]) >= np.abs(res.inputs[inside, 1]) - 1e-12)


def test_batch_gains_must_match_result(small_sweep, leader_gains):
    with pytest.raises(ValueError, match="gains"):
        sweeps.commanded_delta(small_sweep.result, [leader_gains] * 3)


def test_offset_start(traj):
    np.testing.assert_allclose(sweeps.offset_start(traj), [0.0, 0.0, PATH_HEADING], atol=1e-12)
    np.testing.assert_allclose(
        sweeps.offset_start(traj, (0.1, -0.2, 0.3)), [0.1, -0.2, PATH_HEADING + 0.3], atol=1e-12
    )
    with pytest.raises(ValueError, match="offset"):
        sweeps.offset_start(traj, (0.1, 0.2))
    with pytest.raises(ValueError, match="offset"):
        sweeps.offset_start(traj, (0.1, np.nan, 0.0))


# --- pole_sweep ------------------------------------------------------------------------------


def test_pole_sweep_gains_are_critically_damped(small_sweep):
    for p, g in zip(small_sweep.poles, small_sweep.gains, strict=True):
        for axis in (g.x, g.y):
            assert axis.rho0 == pytest.approx(p**2)
            assert axis.rho1 == pytest.approx(-2 * p)
            assert axis.damping_ratio == pytest.approx(1.0)


def test_pole_sweep_trade_off(small_sweep):
    sw = small_sweep
    assert sw.result.state.shape[1] == 2  # one batch, robots = poles
    assert np.all(np.isfinite(sw.convergence_time))
    assert sw.convergence_time[1] < sw.convergence_time[0]
    assert sw.effort[1] > sw.effort[0]
    assert sw.peak_wheel_speed[1] > sw.peak_wheel_speed[0]
    assert np.all(sw.final_error < sw.tol)
    np.testing.assert_array_equal(sw.clipped_time, 0.0)
    # all runs start from the same offset pose
    np.testing.assert_allclose(
        sw.result.state[0, :, :3], np.tile([0.0, -0.1, PATH_HEADING + 0.3], (2, 1)), atol=1e-12
    )


def test_pole_sweep_start_refinement_only_raises_peaks(small_sweep):
    fine = sweeps.pole_sweep(
        [-1.0, -3.0],
        duration=8.0,
        config=ControllerConfig(omega_max=np.inf),
        start_dt=1e-3,
        start_window=0.3,
    )
    assert np.all(fine.peak_wheel_speed >= small_sweep.peak_wheel_speed)
    assert np.all(fine.peak_omega >= small_sweep.peak_omega)
    np.testing.assert_array_equal(fine.convergence_time, small_sweep.convergence_time)
    np.testing.assert_array_equal(fine.effort, small_sweep.effort)


def test_pole_sweep_saturation_respects_the_limit():
    sat = sweeps.pole_sweep(
        [-4.0], duration=4.0, config=ControllerConfig(omega_max=np.inf, saturate_wheels=True)
    )
    assert sat.peak_wheel_speed[0] <= 20.0 + 1e-9
    assert sat.clipped_time[0] > 0


def test_pole_sweep_table_and_rows(small_sweep):
    rows = small_sweep.rows()
    assert [r["pole"] for r in rows] == [-1.0, -3.0]
    assert set(rows[0]) >= {"convergence_time", "peak_wheel_speed", "peak_omega", "effort"}
    lines = small_sweep.table().splitlines()
    assert len(lines) == 3 and "t_conv" in lines[0]
    assert lines[2].split()[0] == "-3.00"


@pytest.mark.parametrize("bad", [[], [0.0], [-1.0, 0.5], [np.nan]])
def test_pole_sweep_rejects_bad_poles(bad):
    with pytest.raises(ValueError, match="poles"):
        sweeps.pole_sweep(bad)


# --- frozen linearisations ------------------------------------------------------------------


def test_frozen_linearisation_loses_rank_at_rest(traj):
    lin = sweeps.frozen_linearisations(traj, [0.0, 7.5, 15.0])
    np.testing.assert_array_equal(lin.ctrb_rank, [3, 4, 3])
    assert lin.n_states == 4
    assert lin.ctrb_sigma_min[0] < 1e-12 < lin.ctrb_sigma_min[1]
    v, th = lin.state[1, 3], lin.state[1, 2]
    A = lin.systems[1].A
    np.testing.assert_allclose(A[:2, 2], [-v * np.sin(th), v * np.cos(th)], atol=1e-6)
    np.testing.assert_allclose(A[:2, 3], [np.cos(th), np.sin(th)], atol=1e-6)
    np.testing.assert_allclose(lin.systems[1].B, [[0, 0], [0, 0], [0, 1], [1, 0]], atol=1e-9)


def test_frozen_linearisation_kinematic(traj):
    lin = sweeps.frozen_linearisations(traj, [0.0, 7.5], kinematic_nlsys())
    np.testing.assert_array_equal(lin.ctrb_rank, [2, 3])
    assert lin.inputs.shape == (2, 2)
    assert lin.n_states == 3
    # the kinematic model's inputs are (v, omega) of the plan
    np.testing.assert_allclose(
        lin.inputs[1],
        traj.state(np.array([7.5]))[0][0, 3:4].tolist() + [traj.state(np.array([7.5]))[1][0, 1]],
        atol=1e-12,
    )


def test_frozen_linearisation_rejects_other_plants(traj):
    with pytest.raises(ValueError, match="states"):
        sweeps.frozen_linearisations(traj, [1.0], dynamic_nlsys())


# --- error prediction and decay -----------------------------------------------------------


def test_error_prediction_matches_eq29(heading_run, leader_gains):
    pred = sweeps.error_prediction(heading_run, leader_gains)
    assert 0.0 < pred.release < 3.0 and 12.0 < pred.end < 15.0
    assert pred.max_deviation < 1e-8
    np.testing.assert_allclose(pred.decay_rate, [0.5, 3.0])
    assert pred.simulated.shape == pred.predicted.shape == (len(pred.t), 2)


def test_error_prediction_on_the_plan_is_zero(traj, leader_gains):
    res = simulate_tracking(traj, leader_gains, duration=5.0)
    pred = sweeps.error_prediction(res, leader_gains)
    assert pred.max_deviation < 1e-9


def test_error_prediction_needs_single_robot(small_sweep):
    with pytest.raises(ValueError, match="single-robot"):
        sweeps.error_prediction(small_sweep.result, small_sweep.gains[0])


def test_envelope_decay_rate():
    t = np.linspace(0.0, 12.0, 3001)
    g = Gains(2.0, 1.0)
    e = g.error_response(t, 1e-3, 0.0)
    assert sweeps.envelope_decay_rate(t, e) == pytest.approx(g.decay_rate, rel=1e-2)
    assert np.isnan(sweeps.envelope_decay_rate(t, np.exp(-t)))


# --- open loop ----------------------------------------------------------------------------


def test_open_loop_run_unperturbed_follows_the_plan(traj):
    run = sweeps.open_loop_run(trajectory=traj)
    assert run.initial_heading == pytest.approx(heading_at_rest(traj)[0])
    assert run.wheel_scale == (1.0, 1.0)
    np.testing.assert_allclose(run.end_point, paper.LEADER_GOAL.value, atol=1e-6)
    np.testing.assert_allclose(run.reference[-1], paper.LEADER_GOAL.value, atol=1e-12)


def test_open_loop_run_uses_fit_and_overrides(traj):
    fit = SimpleNamespace(initial_heading=1.0, wheel_scale=(0.95, 0.95))
    run = sweeps.open_loop_run(fit, trajectory=traj)
    _, poses = simulate_open_loop(traj, initial=[[0.0, 0.0, 1.0]], wheel_scale=[(0.95, 0.95)])
    np.testing.assert_allclose(run.pose, poses[:, 0], atol=1e-12)
    other = sweeps.open_loop_run(fit, initial_heading=0.0, wheel_scale=(1.1, 0.9), trajectory=traj)
    assert other.initial_heading == 0.0 and other.wheel_scale == (1.1, 0.9)
    assert not np.allclose(other.end_point, run.end_point)
