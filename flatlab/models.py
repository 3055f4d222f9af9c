"""Differential-drive robot models: kinematics, dynamic extension, dynamics, friction.

All functions are vectorised: a state array has its components on the **last**
axis and any leading shape, e.g. ``(batch, robots, 4)``.

State conventions
-----------------
- kinematic unicycle, eq. (1):       ``q = [x, y, theta]``, inputs ``[v, omega]``
- dynamic extension, eq. (19):       ``[x, y, theta, v]``, inputs ``[u_bar, omega]``
  with ``u_bar = dv/dt``
- dynamic model, eqs. (4)-(7):       ``[x, y, theta, v, omega]``, inputs wheel
  torques ``[tau_r, tau_l]``

The dynamic model is the Lagrange-d'Alembert reduction with the centre of mass a
distance ``d`` ahead of the axle midpoint (x, y)::

    m  (dv/dt - d omega^2)          = (tau_r + tau_l) / r
    (I + m d^2) domega/dt + m d v omega = b (tau_r - tau_l) / r

The paper's eq. (6)/(7) print both torque terms with a minus sign (a positive
torque sum would then slow the robot down); the form above is derived with
sympy in ``flatlab.derivations`` (checked in ``tests/test_derivations.py``) and
listed in the errata notebook.
Wheel friction (viscous + smoothed Coulomb) opposes each wheel's rotation.
"""

from __future__ import annotations

from dataclasses import fields, replace

import control as ct
import numpy as np

from .params import RobotParams

__all__ = [
    "unicycle_rhs",
    "extended_rhs",
    "wheel_speeds",
    "body_velocity",
    "nonholonomic_residual",
    "friction_torque",
    "dynamic_rhs",
    "inverse_dynamics",
    "kinematic_nlsys",
    "extended_nlsys",
    "dynamic_nlsys",
    "robot_params_dict",
]


def unicycle_rhs(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Kinematic unicycle, eq. (1): ``dq/dt = S(q) [v, omega]``.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Pose ``[x, y, theta]``.
    u : array_like, shape (..., 2)
        ``[v, omega]``, m/s and rad/s.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    theta, v, omega = q[..., 2], u[..., 0], u[..., 1]
    return np.stack([v * np.cos(theta), v * np.sin(theta), omega], axis=-1)


def extended_rhs(z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unicycle with dynamic extension, eq. (19).

    Parameters
    ----------
    z : array_like, shape (..., 4)
        ``[x, y, theta, v]``.
    w : array_like, shape (..., 2)
        ``[u_bar, omega]`` with ``u_bar = dv/dt``.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    z = np.asarray(z, dtype=float)
    w = np.asarray(w, dtype=float)
    theta, v = z[..., 2], z[..., 3]
    return np.stack([v * np.cos(theta), v * np.sin(theta), w[..., 1], w[..., 0]], axis=-1)


def wheel_speeds(v, omega, params: RobotParams) -> np.ndarray:
    """Wheel angular speeds from body velocities, eq. (2).

    Parameters
    ----------
    v, omega : float or array_like
        Body speed (m/s) and turn rate (rad/s).
    params : RobotParams
        Wheel radius ``r`` and half axle ``b``.

    Returns
    -------
    ndarray, shape (..., 2)
        ``[right, left]`` wheel speeds, rad/s:
        ``(v + b omega) / r`` and ``(v - b omega) / r``.
    """
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    return np.stack([(v + params.b * omega) / params.r, (v - params.b * omega) / params.r], -1)


def body_velocity(wheels: np.ndarray, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`wheel_speeds`: ``(v, omega)`` from ``[right, left]`` wheel speeds.

    Parameters
    ----------
    wheels : array_like, shape (..., 2)
        ``[right, left]`` wheel speeds, rad/s.
    params : RobotParams

    Returns
    -------
    v, omega : ndarray, shape (...)
        m/s and rad/s.
    """
    wheels = np.asarray(wheels, dtype=float)
    wr, wl = wheels[..., 0], wheels[..., 1]
    return params.r * (wr + wl) / 2.0, params.r * (wr - wl) / (2.0 * params.b)


def nonholonomic_residual(q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """Left side of the constraint (3), ``A(q) dq/dt = xdot sin(theta) - ydot cos(theta)``.

    Zero (to integration accuracy) along any trajectory of the unicycle; use it
    to check a simulated or measured trajectory, e.g. with velocities obtained
    by ``numpy.gradient``.

    Parameters
    ----------
    q : array_like, shape (..., 3)
        Poses ``[x, y, theta]``.
    qdot : array_like, shape (..., >=2)
        Their time derivatives.

    Returns
    -------
    ndarray, shape (...)
        The residual, m/s.
    """
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    return qdot[..., 0] * np.sin(q[..., 2]) - qdot[..., 1] * np.cos(q[..., 2])


def friction_torque(wheel_speed, params: RobotParams) -> np.ndarray:
    """Friction torque opposing a wheel turning at ``wheel_speed`` (rad/s).

    ``viscous * w + coulomb * tanh(w / coulomb_smoothing)``: the Coulomb term is
    smoothed so the model stays Lipschitz at ``w = 0`` (a true signum would make
    fixed-step integration chatter at rest-to-rest stops).

    Parameters
    ----------
    wheel_speed : array_like, shape (..., 2)
        Wheel speeds ``[w_r, w_l]``, rad/s.
    params : RobotParams or ParamArrays
        ``viscous`` (N m s/rad), ``coulomb`` (N m) and ``coulomb_smoothing``
        (rad/s): scalars, or arrays of the leading shape ``...`` (one value per
        robot/trial, shared by both wheels).

    Returns
    -------
    ndarray, shape of ``wheel_speed``
        Friction torque of each wheel, N m, of the sign of its speed.
    """
    w = np.asarray(wheel_speed, dtype=float)

    # Parameters may be arrays over robots/trials, shape (...,), for wheel speeds of shape
    # (..., 2): one value serves both wheels. Scalars broadcast as they are.
    def per_wheel(value):
        a = np.asarray(value, dtype=float)
        return a[..., None] if a.ndim else a

    visc, coul = per_wheel(params.viscous), per_wheel(params.coulomb)
    return visc * w + coul * np.tanh(w / per_wheel(params.coulomb_smoothing))


def dynamic_rhs(s: np.ndarray, tau: np.ndarray, params: RobotParams) -> np.ndarray:
    """Reduced dynamic model (corrected eqs. (6)-(7)) with wheel friction.

    Parameters
    ----------
    s : array_like, shape (..., 5)
        ``[x, y, theta, v, omega]``.
    tau : array_like, shape (..., 2)
        Motor torques ``[tau_r, tau_l]``, N m (before friction).
    params : RobotParams or ParamArrays
        Scalars, or arrays broadcastable to the leading shape ``...`` (one value
        per robot/trial, see :meth:`flatlab.params.RobotParams.perturbed`).

    Returns
    -------
    ndarray, shape (..., 5)
    """
    s = np.asarray(s, dtype=float)
    tau = np.asarray(tau, dtype=float)
    theta, v, omega = s[..., 2], s[..., 3], s[..., 4]
    p = params
    net = tau - friction_torque(wheel_speeds(v, omega, p), p)
    vdot = p.d * omega**2 + (net[..., 0] + net[..., 1]) / (p.r * p.m)
    wdot = (p.b * (net[..., 0] - net[..., 1]) / p.r - p.m * p.d * v * omega) / p.yaw_inertia_axle
    return np.stack([v * np.cos(theta), v * np.sin(theta), omega, vdot, wdot], axis=-1)


def inverse_dynamics(s: np.ndarray, accel: np.ndarray, params: RobotParams) -> np.ndarray:
    """Torques that give the body accelerations ``accel = [dv/dt, domega/dt]`` (computed torque).

    Exact inverse of :func:`dynamic_rhs` for the same ``params`` (friction
    included), so ``dynamic_rhs(s, inverse_dynamics(s, a, p), p)[..., 3:] == a``.

    Parameters
    ----------
    s : array_like, shape (..., 5)
        ``[x, y, theta, v, omega]`` (m, m, rad, m/s, rad/s).
    accel : array_like, shape (..., 2)
        Wanted ``[dv/dt, domega/dt]``, m/s^2 and rad/s^2.
    params : RobotParams or ParamArrays
        The model's parameters: scalars, or arrays broadcastable to the
        leading shape ``...``.

    Returns
    -------
    ndarray, shape (..., 2)
        ``[tau_r, tau_l]``, N m.
    """
    s = np.asarray(s, dtype=float)
    accel = np.asarray(accel, dtype=float)
    v, omega = s[..., 3], s[..., 4]
    p = params
    total = p.r * p.m * (accel[..., 0] - p.d * omega**2)
    diff = p.r * (p.yaw_inertia_axle * accel[..., 1] + p.m * p.d * v * omega) / p.b
    tau = np.stack([(total + diff) / 2.0, (total - diff) / 2.0], axis=-1)
    return tau + friction_torque(wheel_speeds(v, omega, p), p)


# --- python-control exports -------------------------------------------------------------
#
# States, inputs and outputs come components-first at this boundary, as python-control has
# them: ``ct.input_output_response(sys, T, U, X0)`` takes ``U`` of shape (ninputs, len(T)).


def _nlsys_kwargs(kwargs: dict, fixed: tuple[str, ...] = ("inputs", "outputs", "states")) -> dict:
    for key in fixed:
        if key in kwargs:
            raise ValueError(f"{key} of this system are fixed, got {key}={kwargs[key]!r}")
    return kwargs


def kinematic_nlsys(name: str | None = "unicycle", **kwargs) -> ct.NonlinearIOSystem:
    """The kinematic unicycle (1) as a ``control.nlsys``.

    Parameters
    ----------
    name : str, optional
        System name (python-control's generated name when None).
    **kwargs
        Other keyword arguments of ``control.nlsys`` (``dt``, ``params``, ...).

    Returns
    -------
    control.NonlinearIOSystem
        States ``x, y, theta``; inputs ``v, omega``; outputs the state.
    """
    return ct.nlsys(
        lambda t, x, u, params: unicycle_rhs(x, u),
        lambda t, x, u, params: np.asarray(x, dtype=float),
        inputs=["v", "omega"],
        states=["x", "y", "theta"],
        outputs=["x", "y", "theta"],
        name=name,
        **_nlsys_kwargs(kwargs),
    )


def extended_nlsys(name: str | None = "unicycle_ext", **kwargs) -> ct.NonlinearIOSystem:
    """The dynamically extended unicycle (19) as a ``control.nlsys``.

    Parameters
    ----------
    name : str, optional
        System name (python-control's generated name when None).
    **kwargs
        Other keyword arguments of ``control.nlsys``.

    Returns
    -------
    control.NonlinearIOSystem
        States ``x, y, theta, v``; inputs ``u_bar, omega``; outputs the state.
    """
    return ct.nlsys(
        lambda t, x, u, params: extended_rhs(x, u),
        lambda t, x, u, params: np.asarray(x, dtype=float),
        inputs=["u_bar", "omega"],
        states=["x", "y", "theta", "v"],
        outputs=["x", "y", "theta", "v"],
        name=name,
        **_nlsys_kwargs(kwargs),
    )


def robot_params_dict(params: RobotParams) -> dict[str, float]:
    """A :class:`~flatlab.params.RobotParams` as python-control's ``params`` dict.

    Parameters
    ----------
    params : RobotParams

    Returns
    -------
    dict
        One entry per field (``r``, ``b``, ``d``, ``m``, ``I``, limits, friction).
    """
    return {f.name: getattr(params, f.name) for f in fields(params)}


def dynamic_nlsys(
    params: RobotParams | dict | None = None, name: str | None = "ddwmr", **kwargs
) -> ct.NonlinearIOSystem:
    """The dynamic model with friction as a ``control.nlsys``.

    The robot's parameters are the system's python-control ``params``: any of
    them given to ``control.input_output_response(..., params={...})`` (or to
    ``linearize``, ``find_operating_point``) replaces the default for that run,
    and is validated as :class:`~flatlab.params.RobotParams` is.

    Parameters
    ----------
    params : RobotParams or dict, optional
        Default parameters: a ``RobotParams``, or a dict of its fields that
        overrides ``RobotParams()``. Default ``RobotParams()``.
    name : str, optional
        System name.
    **kwargs
        Other keyword arguments of ``control.nlsys``.

    Returns
    -------
    control.NonlinearIOSystem
        States ``x, y, theta, v, omega``; inputs ``tau_r, tau_l`` (N m);
        outputs the state.

    Raises
    ------
    ValueError
        For an unknown parameter given here, or an invalid value here or in a
        later ``params=`` (keys that are not robot parameters are left to the
        other subsystems of an interconnection, as python-control does).
    """
    base = RobotParams() if params is None else params
    if isinstance(base, dict):
        base = _robot_params(RobotParams(), base)
    elif not isinstance(base, RobotParams):
        raise ValueError(f"params must be a RobotParams or a dict, got {type(base).__name__}")
    default = robot_params_dict(base)
    cache: dict[tuple, RobotParams] = {}

    def robot(p: dict) -> RobotParams:
        # python-control hands one params dict to every subsystem of an interconnection:
        # keys that are not robot parameters belong to the others.
        key = tuple(sorted((k, v) for k, v in p.items() if k in default))
        if key not in cache:
            cache[key] = _robot_params(base, dict(key))
        return cache[key]

    return ct.nlsys(
        lambda t, x, u, p: dynamic_rhs(x, u, robot(p)),
        lambda t, x, u, p: np.asarray(x, dtype=float),
        inputs=["tau_r", "tau_l"],
        states=["x", "y", "theta", "v", "omega"],
        outputs=["x", "y", "theta", "v", "omega"],
        params=default,
        name=name,
        **_nlsys_kwargs(kwargs, ("inputs", "outputs", "states", "params")),
    )


def _robot_params(base: RobotParams, changes: dict) -> RobotParams:
    names = {f.name for f in fields(base)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise ValueError(f"params: unknown robot parameter(s) {unknown}; accepted: {sorted(names)}")
    return replace(base, **{k: v for k, v in changes.items() if getattr(base, k) != v})
