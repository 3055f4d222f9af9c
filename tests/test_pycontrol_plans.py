"""Plans made with python-control, tracked with flatlab; and the linearised closed loop."""

from __future__ import annotations

import math
import warnings

import control as ct
import control.flatsys as fs
import control.optimal as opt
import numpy as np
import pytest

from flatlab.ctsys import (
    POSE_SIGNALS,
    REFERENCE_SIGNALS,
    BasisTrajectoryPath,
    EvalTrajectoryPath,
    as_flat_path,
    flat_tracking_controller,
    trajectory_reference,
)
from flatlab.flatness import UnicycleFlatSystem
from flatlab.models import kinematic_nlsys
from flatlab.simulate import simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains
from flatlab.trajectory import rest_to_rest

H = math.atan2(0.5, 1.5)  # the paper's straight line
GAINS = FlatGains.from_pairs([2.0, 1.0], [9.0, 6.0])
START = np.array([0.2, -0.1, 0.5])  # off the plan, as in tests/test_ctsys.py
TIGHT = {"rtol": 1e-9, "atol": 1e-11}


def paper_plan(basis=None, sys=None):
    """python-control's plan of Table 1 with the line's headings (no warning, same quintic)."""
    sys = UnicycleFlatSystem() if sys is None else sys
    return fs.point_to_point(sys, [0.0, 15.0], [0, 0, H, 0], [0, 0], [1.5, 0.5, H, 0], [0, 0],
                             basis=fs.PolyFamily(6) if basis is None else basis)


def single_loop(ref):
    robot = kinematic_nlsys(name="robot")
    ctrl = flat_tracking_controller(GAINS, name="ctrl")
    conn = [["robot.v", "ctrl.v"], ["robot.omega", "ctrl.omega"]]
    conn += [[f"ctrl.{s}", f"robot.{s}"] for s in POSE_SIGNALS]
    conn += [[f"ctrl.{s}", f"ref.{s}"] for s in REFERENCE_SIGNALS]
    return ct.interconnect([ref, robot, ctrl], connections=conn, inplist=[],
                           outlist=["robot.x", "robot.y", "robot.theta", "ctrl.v"])


# --- a python-control plan as a flatlab plan ------------------------------------------------------


@pytest.mark.parametrize("basis", [fs.PolyFamily(6), fs.PolyFamily(8, 15.0),
                                   fs.BSplineFamily([0, 7.5, 15], 6)], ids=str)
def test_basis_path_flag_is_the_trajectorys(basis):
    """Exact derivatives from the coefficients: equal to python-control's own flag and eval."""
    traj = paper_plan(basis)
    path = as_flat_path(traj, tf=15.0)
    assert isinstance(path, BasisTrajectoryPath) and (path.t0, path.tf) == (0.0, 15.0)
    t = np.linspace(0.5, 14.5, 29)
    x, u = traj.eval(t)
    s, w = path.state(t)
    # Away from rest the same flag through the same reverse map: equal to round-off of the sums.
    np.testing.assert_allclose(s, x.T, atol=1e-12)
    np.testing.assert_allclose(w, u.T, atol=1e-12)
    # Orders above python-control's flaglen (3) come from the basis too: the line's jerk.
    jerk = path.flag(t, 3)[..., 3]
    np.testing.assert_allclose(jerk[:, 1] * 1.5, jerk[:, 0] * 0.5, atol=1e-15)


def test_basis_path_holds_outside_its_interval_and_has_continuous_headings():
    traj = paper_plan()
    path = as_flat_path(traj, tf=15.0)
    ref = rest_to_rest([0, 0], [1.5, 0.5], 15.0)  # the same quintic, exact coefficients
    t = np.linspace(-2.0, 17.0, 77)
    # python-control's coefficients are a least-squares solution: 1e-13 of the move
    np.testing.assert_allclose(path.flag(t, 3), ref.flag(t, 3), atol=1e-13)
    s, _ = path.state(t)
    np.testing.assert_allclose(s[:, 2], H, atol=1e-5)  # the ends too: no jump to 0
    assert np.all(s[t <= 0, 3] == 0) and np.all(s[t >= 15, 3] == 0)
    assert path.degree == 5 and path.duration == 15.0
    np.testing.assert_allclose(path(20.0), [1.5, 0.5], atol=1e-12)


def test_horizon_must_be_known():
    traj = paper_plan()
    with pytest.raises(ValueError, match="tf"):
        as_flat_path(traj)
    with pytest.raises(ValueError, match="tf"):
        simulate_tracking(traj, GAINS)  # no duration: the plan's horizon is unknown
    with pytest.raises(ValueError, match="tf must be greater than t0"):
        as_flat_path(traj, t0=2.0, tf=1.0)
    with pytest.raises(ValueError, match="SystemTrajectory"):
        as_flat_path(object())
    spline = as_flat_path(paper_plan(fs.BSplineFamily([0, 7.5, 15], 6)))
    assert (spline.t0, spline.tf) == (0.0, 15.0)  # a B-spline's breakpoints give it
    mine = rest_to_rest([0, 0], [1, 0], 5.0)
    assert as_flat_path(mine) is mine


def test_eval_path_from_any_object_with_eval():
    traj = paper_plan()

    class Sampled:  # anything with eval(t) -> (x, u), python-control's layout
        t0, tf = 0.0, 15.0

        def eval(self, t):
            return traj.eval(t)

    path = as_flat_path(Sampled())
    assert isinstance(path, EvalTrajectoryPath)
    t = np.linspace(0.5, 14.5, 15)
    np.testing.assert_allclose(path.flag(t, 2), as_flat_path(traj, tf=15).flag(t, 2), atol=1e-12)
    with pytest.raises(ValueError, match="order must be <= 2"):
        path.flag(t, 3)
    s, _ = path.state(t, direction=-1)
    np.testing.assert_allclose(np.cos(s[:, 2]), -np.cos(H), atol=1e-9)
    assert np.all(s[:, 3] < 0)


# --- tracked by flatlab ------------------------------------------------------------------


def test_python_control_plan_tracks_in_simulate_tracking():
    """The plan of point_to_point drives flatlab's loop exactly as flatlab's own quintic."""
    traj = paper_plan()
    mine = simulate_tracking(rest_to_rest([0, 0], [1.5, 0.5], 15.0), GAINS, initial=START)
    theirs = simulate_tracking(traj, GAINS, initial=START, duration=15.0)
    # references equal to 1e-13 m (the least-squares coefficients); the loop does not amplify it
    np.testing.assert_allclose(theirs.state, mine.state, atol=1e-10)
    assert np.abs(theirs.error[-1]).max() < 1e-3  # and it converges onto the plan


def test_python_control_plan_tracks_in_the_ctsys_loop():
    """trajectory_reference(SystemTrajectory): the python-control loop against simulate_tracking."""
    traj = paper_plan()
    loop = single_loop(trajectory_reference(traj, name="ref"))
    sim = simulate_tracking(traj, GAINS, initial=START, duration=6.0, dt=0.001)
    T = sim.t[::100]
    resp = ct.input_output_response(loop, T, 0, np.append(START, 0.0), solve_ivp_kwargs=TIGHT)
    # 1e-5: RK4 at 1 ms steps across the omega clip's kink, as in tests/test_ctsys.py
    np.testing.assert_allclose(resp.outputs.T, sim.state[::100], atol=1e-5)


def test_solve_flat_ocp_plan_tracks():
    """An optimal plan of python-control, tracked from an offset start."""
    sys = UnicycleFlatSystem(heading_at_rest=H)
    cost = opt.quadratic_cost(sys, np.zeros((4, 4)), np.diag([1.0, 1.0]))
    term = opt.quadratic_cost(sys, 1e3 * np.eye(4), None, x0=[1.5, 0.5, H, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's precision-loss note
        traj = fs.solve_flat_ocp(sys, np.linspace(0, 15, 6), [0, 0, H, 0], [0, 0], cost,
                                 terminal_cost=term, basis=fs.PolyFamily(8, 15.0))
    res = simulate_tracking(traj, GAINS, initial=START, duration=15.0)
    x, _ = traj.eval(res.t[::100])
    np.testing.assert_allclose(res.reference[::100, :, 0], x[:2].T, atol=1e-12)
    assert np.abs(res.error[-1]).max() < 1e-3


def test_reversed_python_control_plan_is_driven_backwards():
    traj = fs.point_to_point(UnicycleFlatSystem(-1), [0.0, 15.0], [1.5, 0.5, H, 0], [0, 0],
                             [0, 0, H, 0], [0, 0], basis=fs.PolyFamily(6))
    path = as_flat_path(traj, tf=15.0)
    assert path.guard_direction(1.0) == -1.0 and path.guard_direction(10.0) == 0.0
    res = simulate_tracking(traj, GAINS, duration=15.0)
    assert np.all(res.state[5:-5, 3] < 0)
    np.testing.assert_allclose(res.state[:, 2], H, atol=1e-6)  # facing away from the goal


# --- the linearised closed loop ------------------------------------------------------------------


def _flat_transform(theta, v, u_bar, omega):
    """T = d(x, y, x', y') / d(x, y, theta, v) and its time derivative along the reference."""
    c, s = math.cos(theta), math.sin(theta)
    T = np.eye(4)
    T[2:, 2:] = [[-v * s, c], [v * c, s]]
    dT_dtheta = np.zeros((4, 4))
    dT_dtheta[2:, 2:] = [[-v * c, -s], [-v * s, c]]
    dT_dv = np.zeros((4, 4))
    dT_dv[2:, 2:] = [[-s, 0.0], [c, 0.0]]
    return T, dT_dtheta * omega + dT_dv * u_bar


def _linearised_loop(gains, flag, state, inputs):
    robot = kinematic_nlsys(name="robot")
    ctrl = flat_tracking_controller(gains, config=ControllerConfig(omega_max=np.inf), name="ctrl")
    conn = [["robot.v", "ctrl.v"], ["robot.omega", "ctrl.omega"]]
    conn += [[f"ctrl.{s}", f"robot.{s}"] for s in POSE_SIGNALS]
    loop = ct.interconnect([robot, ctrl], connections=conn,
                           inplist=[f"ctrl.{s}" for s in REFERENCE_SIGNALS],
                           outlist=["robot.x", "robot.y", "robot.theta", "ctrl.v"])
    u0 = flag.T.ravel()  # xd, yd, xd', yd', xd'', yd''
    return ct.linearize(loop, state, u0).A


@pytest.mark.parametrize("t", [2.0, 7.5, 11.0])
def test_linearised_closed_loop_and_the_transform(t):
    """ct.linearize of the loop is T^-1 A_cl T - T^-1 dT/dt, with A_cl the gains' error system.

    In flat coordinates xi = (x, y, x', y') the loop is xi' = A_cl (xi - xi_d) + xi_d'
    exactly (v above v_floor, no clip); differentiating T(z) z' = ... at the reference
    gives the Jacobian in the state z = (x, y, theta, v). The poles are the gains' only
    where dT/dt = 0: theta_d' = omega_d = 0 and v_d' = u_bar_d = 0, i.e. F_d'' = 0.
    """
    gains = FlatGains.from_pairs([2.0, 3.0], [12.0, 7.0])  # distinct poles -1, -2, -3, -4
    ref = rest_to_rest([0, 0], [1.5, 0.5], 15.0, heading0=0.0, headingf=1.0)  # a turning plan
    flag = ref.flag(t, 2)
    state, inputs = ref.state(t)
    A = _linearised_loop(gains, flag, state, inputs)
    T, dT = _flat_transform(state[2], state[3], inputs[0], inputs[1])
    rho0, rho1 = gains.rho0, gains.rho1
    A_cl = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.diag(rho0), -np.diag(rho1)]])
    expected = np.linalg.solve(T, A_cl @ T - dT)
    # ct.linearize's one-sided differences (eps = 1e-6) err by ~ eps |f''| / 2; omega = cross / v
    # makes |f''| ~ 2 |df/dv| / v, a relative error eps / v, and ~ eps elsewhere
    np.testing.assert_allclose(A, expected, rtol=10 * 1e-6 / state[3], atol=1e-5)
    poles = np.sort_complex(np.concatenate([gains.x.poles(), gains.y.poles()]))
    frozen = np.sort_complex(np.linalg.eigvals(A))
    assert np.abs(np.linalg.norm(flag[:, 2])) > 1e-4  # the plan accelerates here
    assert np.abs(frozen - poles).max() > 1e-2  # so the frozen-time poles are not the gains'


def test_linearised_closed_loop_has_the_gains_poles_without_acceleration():
    gains = FlatGains.from_pairs([2.0, 3.0], [12.0, 7.0])
    theta, v = 0.4, 0.3  # constant velocity along 0.4 rad: F_d'' = 0
    flag = np.array([[1.0, v * math.cos(theta), 0.0], [2.0, v * math.sin(theta), 0.0]])
    A = _linearised_loop(gains, flag, np.array([1.0, 2.0, theta, v]), np.zeros(2))
    poles = np.sort_complex(np.concatenate([gains.x.poles(), gains.y.poles()]))
    # simple poles: eigenvalue errors of the order of the Jacobian's, 1e-6 (see above)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), poles, atol=1e-4)
