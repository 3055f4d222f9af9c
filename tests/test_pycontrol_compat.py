"""python-control's functions called on flatlab's objects, as a python-control user would."""

from __future__ import annotations

import math
import warnings

import control as ct
import control.flatsys as fs
import control.optimal as opt
import numpy as np
import pytest

from flatlab.flatness import RestHeadingWarning, UnicycleFlatSystem, state_to_flat
from flatlab.models import (
    dynamic_nlsys,
    dynamic_rhs,
    extended_nlsys,
    extended_rhs,
    kinematic_nlsys,
    robot_params_dict,
)
from flatlab.params import RobotParams
from flatlab.tracking import Gains
from flatlab.trajectory import rest_to_rest

H = math.atan2(0.5, 1.5)  # the straight line's heading


def paper_line(sys, basis, **kwargs):
    """``point_to_point`` on the paper's 15 s rest-to-rest line from (0, 0) to (1.5, 0.5)."""
    return fs.point_to_point(sys, 15.0, [0, 0, H, 0], [0, 0], [1.5, 0.5, H, 0], [0, 0],
                             basis=basis, **kwargs)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# --- UnicycleFlatSystem as an I/O system -------------------------------------------------------


def test_input_output_response_has_four_outputs():
    sys = UnicycleFlatSystem()
    T = np.linspace(0.0, 4.0, 81)
    U = np.vstack([0.2 * np.cos(T), 0.3 * np.sin(2 * T)])
    resp = ct.input_output_response(sys, T, U, [0.0, 0.0, 0.3, 0.1])
    assert resp.outputs.shape == (4, T.size)
    assert resp.output_labels == ["x", "y", "theta", "v"]
    np.testing.assert_array_equal(resp.outputs, resp.states)
    ref = ct.input_output_response(extended_nlsys(), T, U, [0.0, 0.0, 0.3, 0.1])
    np.testing.assert_allclose(resp.states, ref.states, atol=1e-12)


@pytest.mark.parametrize("theta, v", [(0.3, 0.5), (2.5, -0.2), (-1.0, 1.5)])
def test_linearize_where_moving(theta, v):
    sys = UnicycleFlatSystem()
    x0, u0 = np.array([0.1, 0.2, theta, v]), np.array([0.05, 0.3])
    lin = ct.linearize(sys, x0, u0)
    c, s = math.cos(theta), math.sin(theta)
    A = np.zeros((4, 4))
    A[0, 2], A[0, 3], A[1, 2], A[1, 3] = -v * s, c, v * c, s
    np.testing.assert_allclose(lin.A, A, atol=1e-6)
    np.testing.assert_allclose(lin.B, [[0, 0], [0, 0], [0, 1], [1, 0]], atol=1e-6)
    np.testing.assert_allclose(lin.C, np.eye(4), atol=1e-12)
    assert np.linalg.matrix_rank(ct.ctrb(lin.A, lin.B)) == 4


def test_linearize_at_rest_is_uncontrollable():
    """v = 0: the Jacobian linearisation exists but loses a direction (Brockett)."""
    lin = ct.linearize(UnicycleFlatSystem(), [0.0, 0.0, 0.4, 0.0], [0.0, 0.0])
    assert np.linalg.matrix_rank(ct.ctrb(lin.A, lin.B)) == 3
    lin_k = ct.linearize(kinematic_nlsys(), [0.0, 0.0, 0.4], [0.0, 0.0])
    assert np.linalg.matrix_rank(ct.ctrb(lin_k.A, lin_k.B)) == 2


def test_constructor_keywords_and_validation():
    sys = UnicycleFlatSystem(-1, name="rev", heading_at_rest=0.4)
    assert sys.name == "rev" and sys.direction == -1
    assert sys.params == {"heading_at_rest": 0.4}
    assert UnicycleFlatSystem(params={"heading_at_rest": 0.2}).params["heading_at_rest"] == 0.2
    assert UnicycleFlatSystem(dt=0.1).dt == 0.1
    for bad in (0.5, 0, 2, True, "1", None):
        with pytest.raises(ValueError, match="direction must be 1 .* or -1"):
            UnicycleFlatSystem(bad)
    with pytest.raises(ValueError, match="heading_at_rest"):
        UnicycleFlatSystem(params={"heading_at_rest": float("nan")})
    with pytest.raises(ValueError, match="heading_at_rest"):
        UnicycleFlatSystem(heading_at_rest="north")
    with pytest.raises(ValueError, match="heading_at_rest"):
        UnicycleFlatSystem().reverse([[0, 0, 0], [0, 0, 0]], {"heading_at_rest": np.inf})
    with pytest.raises(ValueError, match="rest_tol"):
        UnicycleFlatSystem(rest_tol=-1.0)
    with pytest.raises(ValueError, match="outputs of UnicycleFlatSystem are fixed"):
        UnicycleFlatSystem(outputs=2)


def test_forward_reverse_take_python_control_layout():
    rng = np.random.default_rng(2)
    sys = UnicycleFlatSystem()
    x = np.vstack([rng.normal(size=(3, 50)), rng.uniform(0.1, 1.0, 50)])
    u = rng.normal(size=(2, 50))
    zflag = sys.forward(x, u)
    assert [z.shape for z in zflag] == [(3, 50), (3, 50)]
    for i in (0, 17, 49):
        single = sys.forward(x[:, i], u[:, i])
        np.testing.assert_allclose(np.stack(single), np.stack(zflag)[:, :, i], rtol=1e-15)
    x2, u2 = sys.reverse(zflag)
    assert x2.shape == (4, 50) and u2.shape == (2, 50)
    np.testing.assert_allclose(_wrap(x2[2] - x[2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(x2[[0, 1, 3]], x[[0, 1, 3]], rtol=1e-12)
    np.testing.assert_allclose(u2, u, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        sys.forward(x.T, u.T)
    with pytest.raises(ValueError, match="2 flat outputs"):
        sys.reverse([zflag[0]])


def test_docstrings_of_forward_and_reverse():
    for meth in (UnicycleFlatSystem.forward, UnicycleFlatSystem.reverse):
        doc = meth.__doc__ or ""
        assert "Parameters\n" in doc and "Returns\n" in doc


# --- round trips and the heading at rest ---------------------------------------------------------


@pytest.mark.parametrize("theta", [-2.8, -0.4, 0.0, 1.1, 3.0])
@pytest.mark.parametrize("u_bar", [0.0, 0.7, -0.7])
def test_round_trip_at_rest_with_the_heading_supplied(theta, u_bar):
    sys = UnicycleFlatSystem()
    x, u = np.array([0.3, -0.2, theta, 0.0]), np.array([u_bar, 0.0])
    x2, u2 = sys.reverse(sys.forward(x, u), {"heading_at_rest": theta})
    assert abs(_wrap(x2[2] - theta)) < 1e-12
    np.testing.assert_allclose(u2, u, atol=1e-15)
    # without the hint: braking (u_bar < 0) is read as starting the other way
    x3, u3 = sys.reverse(sys.forward(x, u))
    if u_bar > 0:
        assert abs(_wrap(x3[2] - theta)) < 1e-12
    elif u_bar < 0:
        assert abs(_wrap(x3[2] - theta - np.pi)) < 1e-12 and u3[0] == pytest.approx(-u_bar)
    else:
        assert x3[2] == 0.0


def test_rest_test_is_relative():
    """Round-off speeds of 1e-11 m/s at 1.5 m are rest: the hint, not noise, gives the heading."""
    sys = UnicycleFlatSystem()
    zflag = [np.array([1.5, -3e-11, 0.0]), np.array([0.5, 1e-11, 0.0])]
    x, u = sys.reverse(zflag, {"heading_at_rest": 0.3})
    assert x[2] == 0.3 and x[3] == 0.0 and u[1] == 0.0
    # an absolute 1e-12 test would have taken atan2(1e-11, -3e-11)
    x_abs, _ = UnicycleFlatSystem(rest_rtol=0.0).reverse(zflag, {"heading_at_rest": 0.3})
    assert x_abs[2] == pytest.approx(math.atan2(1e-11, -3e-11))
    # genuine slow motion far from the origin is still motion
    x, _ = sys.reverse([np.array([1.5, 1e-6, 0.0]), np.array([0.5, 1e-6, 0.0])])
    assert x[2] == pytest.approx(np.pi / 4) and x[3] == pytest.approx(math.sqrt(2) * 1e-6)


@pytest.mark.parametrize(
    "basis",
    [
        fs.PolyFamily(6),
        fs.PolyFamily(8),
        fs.BezierFamily(8, 15.0),
        fs.BSplineFamily([0, 7.5, 15], 6),
    ],
    ids=str,
)
def test_point_to_point_prescribed_heading_is_continuous(basis):
    sys = UnicycleFlatSystem()
    traj = paper_line(sys, basis, params={"heading_at_rest": H})
    t = np.linspace(0.0, 15.0, 301)
    x, u = traj.eval(t)
    np.testing.assert_allclose(x[2], H, atol=1e-6)  # ends included: no jump to 0
    np.testing.assert_allclose(x[:, [0, -1]].T, [[0, 0, H, 0], [1.5, 0.5, H, 0]], atol=1e-9)
    # the system's own default serves the same purpose
    traj2 = paper_line(UnicycleFlatSystem(heading_at_rest=H), basis)
    np.testing.assert_allclose(traj2.eval(t)[0][2], H, atol=1e-6)


def test_point_to_point_turning_from_rest_is_continuous():
    """Start along 0, arrive along pi/2: F'' = u_bar e_theta at each end carries the headings."""
    sys = UnicycleFlatSystem(heading_at_rest=np.pi / 4)
    traj = fs.point_to_point(
        sys,
        10.0,
        [0, 0, 0.0, 0],
        [0.05, 0],
        [1.0, 1.0, np.pi / 2, 0],
        [-0.05, 0],
        basis=fs.PolyFamily(8),
    )
    t = np.linspace(0.0, 10.0, 2001)
    x, u = traj.eval(t)
    assert abs(x[2, 0]) < 1e-9 and abs(x[2, -1] - np.pi / 2) < 1e-9
    assert np.abs(np.diff(x[2])).max() < 0.01  # no jump anywhere, ends included
    assert u[0, 0] == pytest.approx(0.05) and u[0, -1] == pytest.approx(-0.05)


def test_system_trajectory_response():
    traj = paper_line(UnicycleFlatSystem(), fs.PolyFamily(6))
    T = np.linspace(0.0, 15.0, 31)
    resp = traj.response(T)
    assert resp.outputs.shape == (4, 31) and resp.output_labels == ["x", "y", "theta", "v"]
    np.testing.assert_array_equal(resp.outputs, resp.states)


def test_solve_flat_ocp_runs_on_the_flat_system():
    sys = UnicycleFlatSystem(heading_at_rest=H)
    cost = opt.quadratic_cost(sys, np.zeros((4, 4)), np.diag([1.0, 1.0]))  # input effort
    traj = fs.solve_flat_ocp(
        sys,
        np.linspace(0, 15, 6),
        [0, 0, H, 0],
        [0, 0],
        cost,
        terminal_cost=opt.quadratic_cost(sys, 1e3 * np.eye(4), None, x0=[1.5, 0.5, H, 0]),
        basis=fs.PolyFamily(8, 15.0),
    )
    x, _ = traj.eval([0.0, 15.0])
    np.testing.assert_allclose(x[:, 0], [0, 0, H, 0], atol=1e-9)
    np.testing.assert_allclose(x[:2, 1], [1.5, 0.5], atol=0.01)
    assert np.all(np.isfinite(x))


# --- flatlab trajectories as python-control trajectories ----------------------------------------


def test_polynomial_trajectory_eval_matches_system_trajectory():
    mine = rest_to_rest([0, 0], [1.5, 0.5], 15.0)
    theirs = paper_line(UnicycleFlatSystem(heading_at_rest=H), fs.PolyFamily(6))
    t = np.linspace(0.0, 15.0, 61)
    (x1, u1), (x2, u2) = mine.eval(t), theirs.eval(t)
    assert x1.shape == (4, 61) and u1.shape == (2, 61)
    np.testing.assert_allclose(x1, x2, atol=1e-9)
    np.testing.assert_allclose(u1, u2, atol=1e-8)


def test_polynomial_trajectory_response_and_headings_at_rest():
    traj = rest_to_rest([0, 0], [1.5, 0.5], 15.0, heading0=0.0, headingf=1.0)
    resp = traj.response(np.linspace(0.0, 15.0, 301))
    assert isinstance(resp, ct.TimeResponseData)
    assert resp.state_labels == ["x", "y", "theta", "v"] and resp.input_labels == ["u_bar", "omega"]
    theta = resp.states[2]
    assert theta[0] == pytest.approx(0.0, abs=1e-12) and theta[-1] == pytest.approx(1.0)
    assert np.abs(np.diff(theta)).max() < 0.05
    t, y = resp  # python-control's tuple form
    assert y.shape == (4, 301)
    with pytest.raises(ValueError, match="direction"):
        traj.eval([0.0], direction=0.5)


# --- the plant nlsys factories -------------------------------------------------------------------


def test_dynamic_nlsys_honours_params_of_input_output_response():
    sys = dynamic_nlsys()
    assert sys.params == robot_params_dict(RobotParams())
    T = np.linspace(0.0, 1.0, 11)
    U = np.full((2, 11), 0.1)
    base = ct.input_output_response(sys, T, U, np.zeros(5))
    heavy = ct.input_output_response(sys, T, U, np.zeros(5), params={"m": 20.0})
    # v' = (tau_r + tau_l) / (r m): twice the mass, half the speed
    assert base.states[3, -1] == pytest.approx(0.2 / (0.05 * 10.0), rel=1e-9)
    assert heavy.states[3, -1] == pytest.approx(0.5 * base.states[3, -1], rel=1e-9)
    x, tau = np.array([0, 0, 0.2, 0.3, 0.1]), np.array([0.2, -0.1])
    rough = RobotParams(viscous=0.01, coulomb=0.02)
    np.testing.assert_allclose(
        sys.dynamics(0, x, tau, params={"viscous": 0.01, "coulomb": 0.02}),
        dynamic_rhs(x, tau, rough),
        rtol=1e-15,
    )
    np.testing.assert_allclose(
        dynamic_nlsys(rough).dynamics(0, x, tau), dynamic_rhs(x, tau, rough), rtol=1e-15
    )
    with pytest.raises(ValueError, match="m"):
        ct.input_output_response(sys, T, U, np.zeros(5), params={"m": -1.0})
    with pytest.raises(ValueError, match="unknown robot parameter"):
        dynamic_nlsys({"mass": 2.0})


def test_dynamic_nlsys_linearize_uses_params():
    sys = dynamic_nlsys()
    x0, u0 = [0, 0, 0, 0.2, 0], [0, 0]
    a = ct.linearize(sys, x0, u0)
    b = ct.linearize(sys, x0, u0, params={"r": 0.1})
    assert b.B[3, 0] == pytest.approx(0.5 * a.B[3, 0], rel=1e-6)  # dv'/dtau = 1 / (r m)


def test_factories_take_python_control_keywords():
    k = kinematic_nlsys(name="k", dt=0)
    assert k.name == "k" and k.noutputs == 3
    e = extended_nlsys(name=None)
    assert e.noutputs == 4 and e.name.startswith("sys")
    z, w = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.5, 0.6])
    np.testing.assert_allclose(e.dynamics(0, z, w), extended_rhs(z, w))
    np.testing.assert_allclose(e.output(0, z, w), z)
    with pytest.raises(ValueError, match="states of this system are fixed"):
        kinematic_nlsys(states=2)


# --- Gains as python-control objects ----------------------------------------------------------


@pytest.mark.parametrize("rho", [(2.0, 1.0), (9.0, 6.0), (4.0, 5.0)])
def test_gains_poles_is_a_method_like_python_control(rho):
    g = Gains(*rho)
    sys = g.error_system()
    np.testing.assert_allclose(np.sort_complex(g.poles()), np.sort_complex(sys.poles()), atol=1e-6)
    np.testing.assert_allclose(
        np.sort_complex(g.poles()), np.sort_complex(ct.poles(sys)), atol=1e-6
    )


def test_state_to_flat_is_the_forward_map_transposed():
    x = np.array([[0.1, 0.2, 0.5, 0.7], [1.0, -1.0, 2.0, -0.3]])
    u = np.array([[0.3, -0.2], [0.0, 0.4]])
    z = UnicycleFlatSystem().forward(x.T, u.T)
    np.testing.assert_allclose(np.stack(z).transpose(2, 0, 1), state_to_flat(x, u))


# --- rest-to-rest headings the plan cannot meet --------------------------------------------------


def test_table1_as_written_warns_and_the_warning_is_true():
    """Headings 0 at both ends of a line along 0.3218 rad: warned, and the replay misses."""
    sys = UnicycleFlatSystem()
    with pytest.warns(RestHeadingWarning, match="heading_at_rest") as record:
        traj = fs.point_to_point(sys, 15, [0, 0, 0, 0], [0, 0], [1.5, 0.5, 0, 0], [0, 0])
    assert len(record) == 1
    message = str(record[0].message)
    assert "rest_to_rest" in message and "heading0" in message and "0.321751" in message
    assert record[0].filename == __file__  # points at the user's call
    t = np.linspace(0.0, 15.0, 1501)
    x, u = traj.eval(t)
    assert x[2, 0] == 0.0 and x[2, -1] == 0.0 and x[2, 750] == pytest.approx(H)
    replay = ct.input_output_response(sys, t, u, x[:, 0], solve_ivp_kwargs={"rtol": 1e-9})
    miss = np.hypot(*(replay.states[:2, -1] - [1.5, 0.5]))
    assert miss > 0.4  # the straight drive along 0 rad ends about 0.5 m from the goal


@pytest.mark.parametrize("hint", [None, H])
@pytest.mark.parametrize("basis", [fs.PolyFamily(6), fs.BSplineFamily([0, 7.5, 15], 6)], ids=str)
def test_consistent_rest_to_rest_does_not_warn(hint, basis):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RestHeadingWarning)
        paper_line(UnicycleFlatSystem(heading_at_rest=hint), basis)
        # reverse motion: the robot faces away from the goal, along the line turned by pi
        fs.point_to_point(UnicycleFlatSystem(-1), 15.0, [1.5, 0.5, H, 0], [0, 0], [0, 0, H, 0],
                          [0, 0], basis=basis)
        # a start with u_bar != 0 carries its heading in F'': no rest-to-rest pair
        fs.point_to_point(UnicycleFlatSystem(heading_at_rest=np.pi / 4), 10.0, [0, 0, 0.0, 0],
                          [0.05, 0], [1.0, 1.0, np.pi / 2, 0], [-0.05, 0], basis=fs.PolyFamily(8))


def test_rest_heading_check_cases():
    sys = UnicycleFlatSystem()
    assert not sys.check_rest_to_rest([0, 0, H, 0], [1.5, 0.5, H + 1e-7, 0])  # within the tol
    with pytest.warns(RestHeadingWarning):
        assert sys.check_rest_to_rest([0, 0, H, 0], [1.5, 0.5, H + 1e-3, 0])  # the goal's only
    with pytest.warns(RestHeadingWarning, match="does not move"):
        assert sys.check_rest_to_rest([1, 1, 0, 0], [1, 1, 0.5, 0])  # turning on the spot
    with pytest.warns(RestHeadingWarning):  # driving backwards along the line's own heading
        assert UnicycleFlatSystem(-1).check_rest_to_rest([0, 0, H, 0], [1.5, 0.5, H, 0])
    with pytest.warns(RestHeadingWarning, match="heading_at_rest = 0.2"):
        sys.check_rest_to_rest([0, 0, 0, 0], [1, 1, 0, 0], {"heading_at_rest": 0.2})


def test_rest_states_mapped_apart_are_not_paired():
    """Only two rest states mapped one after the other by one caller are a request."""
    sys = UnicycleFlatSystem()
    params = sys.params
    with warnings.catch_warnings():
        warnings.simplefilter("error", RestHeadingWarning)
        for x in ([0, 0, 0, 0], [1.5, 0.5, 0, 0]):  # one call site, twice
            sys.forward(x, [0, 0], params)

        def one(x):
            return sys.forward(x, [0, 0], params)

        one([0, 0, 0, 0])
        one([1.5, 0.5, 0, 0])  # two frames
        sys.forward([0, 0, 0, 0], [0, 0], params)
        sys.forward([1, 0, 0, 0.5], [0, 0], params)  # moving: breaks the pair
        sys.forward([1.5, 0.5, 0, 0], [0, 0], params)
        sys.forward([0, 0, 0, 0], [0, 0])
        sys.forward([1.5, 0.5, 0, 0], [0, 0])  # no params: not python-control's call
    with pytest.warns(RestHeadingWarning):
        sys.forward([0, 0, 0, 0], [0, 0], params)
        sys.forward([1.5, 0.5, 0, 0], [0, 0], params)


# --- python-control's state-feedback and equilibrium helpers -------------------------------------


def test_create_statefbk_iosystem_without_warning():
    sys = UnicycleFlatSystem()
    assert sys.outfcn is None  # python-control's mark of "the output is the state"
    x, u = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.5, 0.6])
    np.testing.assert_array_equal(sys.output(0.0, x, u), x)
    lin = ct.linearize(sys, [0, 0, 0.3, 0.5], [0, 0])
    K, _, _ = ct.lqr(lin, np.eye(4), np.eye(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl, loop = ct.create_statefbk_iosystem(sys, K)
    # regulating to a moving operating point from a small offset: the closed loop converges
    T = np.linspace(0.0, 10.0, 101)
    xd = np.vstack([0.5 * np.cos(0.3) * T, 0.5 * np.sin(0.3) * T, np.full_like(T, 0.3),
                    np.full_like(T, 0.5)])
    resp = ct.input_output_response(loop, T, np.vstack([xd, np.zeros((2, T.size))]),
                                    [0.05, -0.05, 0.35, 0.5])
    # LQR poles -0.71 ... -0.87: a 7 cm start error decays by about exp(-7) in 10 s
    assert np.abs(resp.states[:, -1] - xd[:, -1]).max() < 0.01


@pytest.mark.parametrize("factory", ["kinematic_nlsys", "extended_nlsys", "dynamic_nlsys"])
def test_the_model_factories_declare_their_outputs_as_the_state(factory):
    import flatlab.models as models

    sys = getattr(models, factory)()
    assert sys.outfcn is None and sys.noutputs == sys.nstates
    x = np.linspace(0.1, 0.5, sys.nstates)
    np.testing.assert_array_equal(sys.output(0.0, x, np.zeros(sys.ninputs)), x)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "cannot verify system output is system state" no more
        ct.create_statefbk_iosystem(sys, np.zeros((sys.ninputs, sys.nstates)))


def test_find_eqpt_with_the_state_as_outputs():
    """Equilibria: v = u_bar = omega = 0 at any pose. Fixing all four outputs asks 8 equations."""
    sys = UnicycleFlatSystem()
    pose = [1.0, 2.0, 0.3, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x, u = ct.find_eqpt(sys, [0.5, 1.0, 0.3, 0.2], [0.1, 0.1], y0=pose, iy=[0, 1])
    np.testing.assert_allclose(x[:2], pose[:2], atol=1e-9)
    np.testing.assert_allclose([x[3], *u], 0.0, atol=1e-9)
    # iy=[0, 1, 2, 3] with every derivative zero: 8 equations in 6 unknowns. python-control
    # warns about the count and scipy's default method cannot take a non-square system ...
    plain = ct.nlsys(lambda t, x, u, p: extended_rhs(x, u), None, inputs=2, states=4, outputs=4)
    for system in (sys, plain):  # ... for python-control's own systems just the same
        with pytest.warns(UserWarning, match="number of constraints"):
            with pytest.raises(TypeError, match="mismatch between the input and output shape"):
                ct.find_eqpt(system, [0.5, 1, 0.3, 0.2], [0.1, 0.1], y0=pose, iy=[0, 1, 2, 3])
    # the least-squares method takes it
    with pytest.warns(UserWarning, match="number of constraints"):
        x, u = ct.find_eqpt(sys, [0.5, 1, 0.3, 0.2], [0.1, 0.1], y0=pose, iy=[0, 1, 2, 3],
                            root_method="lm")
    np.testing.assert_allclose(x, pose, atol=1e-9)
    np.testing.assert_allclose(u, 0.0, atol=1e-9)
