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

Two friction treatments
-----------------------
:func:`friction_torque` is the smooth model ``c_v w + c_c tanh(w / w_s)`` used
by the continuous-time :func:`dynamic_rhs` (and so by ``dynamic_nlsys``, the
inverse dynamics and the ``Plant("dynamic")`` of :mod:`flatlab.simulate`). Its
slope at rest is ``c_c / w_s``: a large Coulomb torque makes it stiff, and an
explicit integrator then turns it into a driving torque. The sampled plant of
:mod:`flatlab.robust` uses :func:`stick_slip_friction` instead, an implicit
(backward-Euler) update of exact Coulomb and viscous friction over one step:
the friction torque opposes the wheel speed at the end of the step, it can at
most stop a wheel within a step, and it holds a wheel at rest while the torque
driving it stays below the Coulomb torque (static friction).
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import TYPE_CHECKING

import numpy as np

from .params import RobotParams

if TYPE_CHECKING:  # python-control loads on first use (see flatlab/__init__.py)
    import control as ct

__all__ = [
    "unicycle_rhs",
    "extended_rhs",
    "wheel_speeds",
    "body_velocity",
    "nonholonomic_residual",
    "friction_torque",
    "wheel_mobility",
    "stick_slip_friction",
    "stick_slip_terms",
    "stick_slip_solve",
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
    theta = np.asarray(q, dtype=float)[..., 2]
    u = np.asarray(u, dtype=float)
    v, omega = u[..., 0], u[..., 1]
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


def wheel_mobility(params: RobotParams, r_wheels=None) -> np.ndarray:
    """Wheel accelerations per unit wheel torque, ``A`` with ``dw/dt = A tau + ...``.

    From the dynamic model: a torque ``tau_i`` on wheel ``i`` is a force
    ``tau_i / r_i`` at the ground, ``m dv/dt = F_r + F_l`` and
    ``(I + m d^2) domega/dt = b (F_r - F_l)``, and ``w_i = (v + s_i b omega) / r_i``
    with ``s = (+1, -1)``, so
    ``A_ij = (1/m + s_i s_j b^2 / (I + m d^2)) / (r_i r_j)``: symmetric positive
    definite (the inverse of the wheel-space inertia matrix).

    Parameters
    ----------
    params : RobotParams or ParamArrays
    r_wheels : array_like, shape (..., 2), optional
        Right and left wheel radii, m; default ``params.r`` for both.

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    if r_wheels is None:
        r = np.asarray(params.r, dtype=float)
        r_wheels = np.stack([r, r], axis=-1)
    r_wheels = np.asarray(r_wheels, dtype=float)
    inv_m = 1.0 / np.asarray(params.m, dtype=float)
    rot = np.asarray(params.b, dtype=float) ** 2 / np.asarray(params.yaw_inertia_axle, dtype=float)
    same, cross = inv_m + rot, inv_m - rot
    rr = r_wheels[..., :, None] * r_wheels[..., None, :]
    core = np.stack([np.stack([same, cross], -1), np.stack([cross, same], -1)], -2)
    return core / rr


def _inverse_2x2(a: np.ndarray) -> np.ndarray:
    """Inverses of a stack of 2 x 2 matrices (..., 2, 2), in closed form."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    adj = np.stack([np.stack([a[..., 1, 1], -a[..., 0, 1]], -1),
                    np.stack([-a[..., 1, 0], a[..., 0, 0]], -1)], -2)
    return adj / det[..., None, None]


# The nine active sets of a two-wheel box problem: per wheel 0 = sticking (torque free
# inside the box), +1 / -1 = slipping with the friction torque at +c / -c.
_ACTIVE_SETS = np.array([(a, b) for a in (0, 1, -1) for b in (0, 1, -1)], dtype=float)


def stick_slip_friction(
    wheels_free: np.ndarray, h: float, params: RobotParams, r_wheels=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Implicit Coulomb + viscous wheel friction over one step of length ``h``.

    ``wheels_free`` are the wheel speeds the step would end with without
    friction; a friction torque ``tau_f`` held over the step changes them to
    ``w+ = wheels_free - h A tau_f`` (``A`` from :func:`wheel_mobility`). The
    friction torque is ``tau_f = c_v w+ + tau_c`` with, per wheel, either
    ``w+_i = 0`` and ``|tau_c,i| <= c_c`` (sticking: static friction holds the
    wheel) or ``tau_c,i = c_c sign(w+_i)`` (slipping). These are the optimality
    conditions of ``min 1/2 tau_c' G tau_c - tau_c' u`` over the box
    ``|tau_c| <= c_c``, with ``G = h (M + h V)^-1``, ``u = (M + h V)^-1 M wheels_free``,
    ``M = A^-1``, ``V = c_v I``: a strictly convex problem solved exactly by
    checking its nine active sets (vectorised). Consequences, whatever the
    friction coefficients and ``h``: ``tau_f,i w+_i >= 0`` (friction never does
    positive work at the end of the step), a wheel that friction stops ends the
    step at rest rather than reversed, and the kinetic energy
    ``1/2 w' M w`` after friction is at most that without it.

    Parameters
    ----------
    wheels_free : array_like, shape (..., 2)
        Right and left wheel speeds at the end of the step without friction, rad/s.
    h : float
        Step, s.
    params : RobotParams or ParamArrays
        ``viscous``, ``coulomb`` and the inertia parameters (arrays over ``...``).
    r_wheels : array_like, shape (..., 2), optional
        Per-wheel radii (default ``params.r``).

    Returns
    -------
    tau_f : ndarray, shape (..., 2)
        Friction torque on each wheel over the step, N m (subtract it from the
        motor torque).
    wheels : ndarray, shape (..., 2)
        The wheel speeds at the end of the step, ``w+``.
    stuck : ndarray of bool, shape (..., 2)
        Wheels held at rest by static friction.
    """
    w = np.asarray(wheels_free, dtype=float)
    return _stick_slip_solve(w, *stick_slip_terms(w.shape, h, params, r_wheels))


def stick_slip_terms(shape, h: float, params: RobotParams, r_wheels=None) -> tuple:
    """What :func:`stick_slip_friction` needs besides the speeds, for wheel speeds of ``shape``.

    Constant over a run with a fixed step; compute it once and pass it to
    :func:`stick_slip_solve` (the sampled plant of :mod:`flatlab.robust` does).
    Returns ``(P, G, viscous, coulomb)`` with ``P = (M + h V)^-1 M`` and
    ``G = h (M + h V)^-1``, shapes ``shape[:-1] + (2, 2)`` and ``shape``.

    Parameters
    ----------
    shape : tuple of int
        Shape of the wheel-speed arrays, ``(..., 2)``.
    h : float
        Step, s.
    params : RobotParams or ParamArrays
        ``viscous``, ``coulomb`` and the inertia parameters.
    r_wheels : array_like, shape (..., 2), optional
        Per-wheel radii (default ``params.r``).

    Returns
    -------
    tuple
        ``(P, G, viscous, coulomb)`` for :func:`stick_slip_solve`.
    """
    shape = tuple(shape)
    A = np.broadcast_to(wheel_mobility(params, r_wheels), shape[:-1] + (2, 2))
    M = _inverse_2x2(A)

    def per_wheel(value):
        a = np.asarray(value, dtype=float)
        return np.broadcast_to(a[..., None] if a.ndim else a, shape)

    visc, coul = per_wheel(params.viscous), per_wheel(params.coulomb)
    K_inv = _inverse_2x2(M + h * visc[..., :, None] * np.eye(2))  # (M + h V)^-1
    return K_inv @ M, h * K_inv, visc, coul


def stick_slip_solve(wheels_free, terms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`stick_slip_friction` with ``terms`` from :func:`stick_slip_terms`.

    Parameters
    ----------
    wheels_free : array_like, shape (..., 2)
        Right and left wheel speeds at the end of the step without friction, rad/s.
    terms : tuple
        ``(P, G, viscous, coulomb)`` from :func:`stick_slip_terms` for the same shape.

    Returns
    -------
    tau_f, wheels_end, stuck
        As :func:`stick_slip_friction`: the friction torques held over the step
        (N m, ``(..., 2)``), the wheel speeds at its end (rad/s) and which wheels
        static friction holds at rest (bool).
    """
    return _stick_slip_solve(np.asarray(wheels_free, dtype=float), *terms)


def _stick_slip_solve(w, P, G, visc, coul):
    u = np.stack([P[..., 0, 0] * w[..., 0] + P[..., 0, 1] * w[..., 1],
                  P[..., 1, 0] * w[..., 0] + P[..., 1, 1] * w[..., 1]], -1)
    # Candidates: (..., 9, 2). Fixed wheels carry +-c; each free wheel is solved from w+_i = 0.
    # G is symmetric (M is, V is diagonal).
    sets = _ACTIVE_SETS
    c = coul[..., None, :]
    tau = sets * c
    free0, free1 = sets[:, 0] == 0, sets[:, 1] == 0
    g00, g01, g11 = G[..., None, 0, 0], G[..., None, 0, 1], G[..., None, 1, 1]
    u0, u1 = u[..., None, 0], u[..., None, 1]
    both = free0 & free1
    det_g = g00 * g11 - g01 * g01
    t0 = np.where(free0, (u0 - g01 * tau[..., 1]) / g00, tau[..., 0])
    t1 = np.where(free1, (u1 - g01 * tau[..., 0]) / g11, tau[..., 1])
    t0 = np.where(both, (g11 * u0 - g01 * u1) / det_g, t0)
    t1 = np.where(both, (g00 * u1 - g01 * u0) / det_g, t1)
    tau = np.stack([t0, t1], -1)
    w_end = np.stack([u0 - g00 * t0 - g01 * t1, u1 - g01 * t0 - g11 * t1], -1)
    gd = np.stack([G[..., 0, 0], G[..., 1, 1]], -1)[..., None, :]
    excess = np.where(sets == 0, gd * np.maximum(np.abs(tau) - c, 0.0),
                      np.maximum(-sets * w_end, 0.0))
    best = np.argmin(excess.sum(-1), axis=-1)[..., None, None]
    tau_c = np.take_along_axis(tau, best, -2)[..., 0, :]
    w_end = np.take_along_axis(w_end, best, -2)[..., 0, :]
    stuck = (_ACTIVE_SETS[best[..., 0, 0]] == 0) & (coul > 0)
    w_end = np.where(stuck, 0.0, w_end)
    return visc * w_end + tau_c, w_end, stuck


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
    import control as ct

    return ct.nlsys(
        lambda t, x, u, params: unicycle_rhs(x, u),
        None,  # the outputs are the state: python-control can verify it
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
    import control as ct

    return ct.nlsys(
        lambda t, x, u, params: extended_rhs(x, u),
        None,  # the outputs are the state: python-control can verify it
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
    import control as ct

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
        None,  # the outputs are the state: python-control can verify it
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
