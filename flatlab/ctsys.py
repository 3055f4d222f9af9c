"""The flatness tracking law as python-control systems, and the formation loop built from them.

:func:`flat_tracking_controller` exports the law of :mod:`flatlab.tracking`
(eq. 27 and the guarded endogenous transformation) as a ``control.nlsys``:

- state ``v``, the dynamic extension (eq. 19), ``dv/dt = u_bar``;
- inputs the reference flat flag ``xd, yd, xd_dot, yd_dot, xd_ddot, yd_ddot``
  and the measured pose ``x, y, theta``;
- outputs ``v, omega``, the kinematic unicycle's inputs.

Closed with :func:`flatlab.models.kinematic_nlsys` it is the same ODE that
:func:`flatlab.simulate.simulate_formation` integrates with a ``"kinematic"``
plant (the plant's 4th state is the controller's ``v`` here), computed by the
same functions (:func:`flatlab.tracking.tracking_inputs`), so the guards at
``v = 0`` (``v_floor``, ``omega_max``, wheel saturation) act identically.

:func:`formation_closed_loop` builds the whole leader-follower loop with
``control.interconnect`` from python-control objects only: one unicycle and one
controller per robot, and the planned references either as a zero-state
reference system (:func:`formation_reference`) or as external inputs
(:func:`formation_reference_inputs` samples them). Arrays are python-control's:
signals first, ``(n_signals, n_times)``.
"""

from __future__ import annotations

import control as ct
import numpy as np

from .models import kinematic_nlsys
from .params import RobotParams, check_finite
from .paths import guard_direction
from .pcpath import BasisTrajectoryPath, EvalTrajectoryPath, as_flat_path, flat_path
from .tracking import ControllerConfig, FlatGains, tracking_inputs

__all__ = [
    "REFERENCE_SIGNALS",
    "POSE_SIGNALS",
    "flat_tracking_controller",
    "trajectory_reference",
    "as_flat_path",
    "BasisTrajectoryPath",
    "EvalTrajectoryPath",
    "formation_reference",
    "formation_reference_inputs",
    "formation_closed_loop",
    "closed_loop_initial_state",
]

#: Reference inputs of the controller: the flat flag, values then derivatives.
REFERENCE_SIGNALS = ("xd", "yd", "xd_dot", "yd_dot", "xd_ddot", "yd_ddot")
#: Measured-pose inputs of the controller.
POSE_SIGNALS = ("x", "y", "theta")


def _flag_from_signals(u: np.ndarray) -> np.ndarray:
    """``[xd, yd, xd', yd', xd'', yd'']`` (6, ...) -> flag (..., 2, 3)."""
    return np.moveaxis(np.asarray(u, dtype=float).reshape((3, 2) + u.shape[1:]), (0, 1), (-1, -2))


def _signals_from_flag(flag: np.ndarray) -> np.ndarray:
    """flag (..., 2, 3) -> ``[xd, yd, xd', yd', xd'', yd'']`` (6, ...)."""
    flag = np.asarray(flag, dtype=float)[..., :3]
    return np.moveaxis(flag, (-1, -2), (0, 1)).reshape((6,) + flag.shape[:-2])


def flat_tracking_controller(
    gains: FlatGains,
    *,
    config: ControllerConfig | None = None,
    robot: RobotParams | None = None,
    name: str | None = "flat_ctrl",
    plan=None,
    **kwargs,
) -> ct.NonlinearIOSystem:
    """The flatness tracking law (eqs. 25-29) as a ``control.nlsys`` controller.

    Parameters
    ----------
    gains : FlatGains
        ``(rho0, rho1)`` of each flat output, fixed at construction. (They are
        not python-control ``params``: an interconnection merges the ``params``
        of its subsystems into one dict, so per-robot gains would collide.)
    config : ControllerConfig, optional
        ``v_floor``, ``omega_max``, wheel saturation. Default ``ControllerConfig()``.
    robot : RobotParams, optional
        The controller's robot model (wheel saturation only). Default ``RobotParams()``.
    name : str, optional
        System name.
    plan : FlatPath, optional
        The plan the references come from: its driving sign at time ``t``
        (:func:`flatlab.paths.guard_direction`) enables the start-up guard
        :func:`flatlab.tracking.direction_guard`, as in flatlab's simulators
        (with ``config.keep_direction``). Default None: the law of eqs. (27)-(28)
        without it.
    **kwargs
        Other keyword arguments of ``control.nlsys`` (e.g. ``dt``).

    Returns
    -------
    control.NonlinearIOSystem
        State ``v``; inputs :data:`REFERENCE_SIGNALS` then :data:`POSE_SIGNALS`
        (9); outputs ``v, omega``.

    Raises
    ------
    ValueError
        If ``gains`` is not a :class:`~flatlab.tracking.FlatGains`.

    Examples
    --------
    >>> from flatlab.tracking import FlatGains
    >>> ctrl = flat_tracking_controller(FlatGains.from_pairs([2, 1], [9, 6]))
    >>> ctrl.ninputs, ctrl.nstates, ctrl.output_labels
    (9, 1, ['v', 'omega'])
    """
    if not isinstance(gains, FlatGains):
        raise ValueError(f"gains must be a flatlab.tracking.FlatGains, got {type(gains).__name__}")
    config = ControllerConfig() if config is None else config
    robot = RobotParams() if robot is None else robot
    for key in ("inputs", "outputs", "states", "params"):
        if key in kwargs:
            raise ValueError(f"{key} of the tracking controller are fixed, got {key}=...")
    rho0, rho1 = gains.rho0, gains.rho1

    def law(t, x, u):
        u = np.asarray(u, dtype=float)
        state = np.array([u[6], u[7], u[8], x[0]])
        sigma = None if plan is None else float(guard_direction(plan, np.array(float(t))))
        ref = _flag_from_signals(u[:6])
        return tracking_inputs(state, ref, rho0, rho1, config, robot, None, sigma)[0]

    return ct.nlsys(
        lambda t, x, u, p: law(t, x, u)[:1],
        lambda t, x, u, p: np.array([x[0], law(t, x, u)[1]]),
        inputs=list(REFERENCE_SIGNALS + POSE_SIGNALS),
        states=["v"],
        outputs=["v", "omega"],
        name=name,
        **kwargs,
    )


def trajectory_reference(traj, *, name: str | None = "reference", **kwargs) -> ct.NonlinearIOSystem:
    """A planned flat trajectory as a zero-state ``control.nlsys`` whose outputs are its flag.

    Parameters
    ----------
    traj : FlatPath, control.flatsys.SystemTrajectory or object with ``eval``
        A flatlab plan (``flag(t, order)`` of shape ``(2, order + 1)``), or a
        trajectory :func:`as_flat_path` converts: a python-control
        ``SystemTrajectory`` needs no time interval here (its basis is
        evaluated at the solver's ``t``; give one with ``as_flat_path(traj,
        tf=...)`` to hold the end state beyond it).
    name, **kwargs
        The system name and other keyword arguments of ``control.nlsys``.

    Returns
    -------
    control.NonlinearIOSystem
        No inputs or states; outputs :data:`REFERENCE_SIGNALS` at time ``t``.
    """
    path = flat_path(traj, strict=False)
    return ct.nlsys(
        None,
        lambda t, x, u, p: _signals_from_flag(path.flag(float(t), 2)),
        inputs=0,
        outputs=list(REFERENCE_SIGNALS),
        name=name,
        **kwargs,
    )



def _check_planned(formation) -> None:
    if formation.reference != "planned" or formation.bearing_frame != "leader":
        raise ValueError(
            "formation_closed_loop builds planned references in the leader's bearing frame "
            f"(reference='planned', bearing_frame='leader'), got reference="
            f"{formation.reference!r}, bearing_frame={formation.bearing_frame!r}"
        )


def formation_reference(formation, *, name: str | None = "reference", **kwargs):
    """Every robot's planned reference as one zero-state ``control.nlsys``.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        With planned references in the leader frame (the paper's setting).
    name, **kwargs
        As in :func:`trajectory_reference`.

    Returns
    -------
    control.NonlinearIOSystem
        Outputs ``{robot}_{signal}`` for each robot of ``formation.names`` and
        each of :data:`REFERENCE_SIGNALS`, from
        :meth:`~flatlab.formation.Formation.planned_jets`.

    Raises
    ------
    ValueError
        For measured references or the follower's bearing frame.
    """
    _check_planned(formation)
    labels = [f"{n}_{s}" for n in formation.names for s in REFERENCE_SIGNALS]

    def out(t, x, u, p):
        jets = formation.planned_jets(np.array([float(t)]), 2)[0]  # (robots, 2, 3)
        return _signals_from_flag(jets).T.ravel()

    return ct.nlsys(None, out, inputs=0, outputs=labels, name=name, **kwargs)


def formation_reference_inputs(formation, t) -> np.ndarray:
    """The planned references sampled at ``t``, as the ``U`` of ``input_output_response``.

    Parameters
    ----------
    formation : flatlab.formation.Formation
    t : array_like, shape (n,)
        Times, s.

    Returns
    -------
    ndarray, shape (6 * robots, n)
        Rows ordered as the inputs of
        ``formation_closed_loop(formation, references="input")``. python-control
        interpolates them linearly between samples, so a fine ``t`` is needed for
        the loop to see the plan (the ``"system"`` references are exact).
    """
    _check_planned(formation)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    jets = formation.planned_jets(t, 2)  # (n, robots, 2, 3)
    sig = _signals_from_flag(jets)  # (6, n, robots)
    return np.moveaxis(sig, -1, 0).reshape(-1, t.size)


def formation_closed_loop(
    formation,
    *,
    references: str = "system",
    config: ControllerConfig | None = None,
    robot: RobotParams | None = None,
    name: str | None = "formation_loop",
    keep_direction: bool = False,
) -> ct.InterconnectedSystem:
    """The leader-follower closed loop as a ``control.interconnect`` of python-control systems.

    For each robot ``n`` of ``formation.names``: a kinematic unicycle
    :func:`flatlab.models.kinematic_nlsys` named ``n`` and a
    :func:`flat_tracking_controller` named ``n + "_ctrl"`` with the robot's
    gains; the controller reads the robot's pose, the robot takes the
    controller's ``v, omega``.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        Planned references in the leader frame (the paper's setting).
    references : {"system", "input"}
        ``"system"``: a :func:`formation_reference` block inside the loop (no
        inputs; exact plan at every solver step). ``"input"``: the references
        are the loop's inputs ``{robot}_{signal}``, fed with
        :func:`formation_reference_inputs`.
    config : ControllerConfig, optional
        Default ``ControllerConfig(v_floor=formation.v_floor)``, as the simulator.
    robot : RobotParams, optional
        Controller model for wheel saturation.
    name : str, optional
        System name.
    keep_direction : bool
        Give every controller the formation's plan, so that the start-up guard
        acts as in flatlab's simulators (also needs ``config.keep_direction``).
        Default False: the smooth law of eqs. (27)-(28).

    Returns
    -------
    control.InterconnectedSystem
        States ``{robot}_x, {robot}_y, {robot}_theta, {robot}_ctrl_v`` per robot;
        outputs ``{robot}_x, {robot}_y, {robot}_theta, {robot}_v,
        {robot}_omega`` per robot.

    Raises
    ------
    ValueError
        For an unknown ``references`` or an unsupported formation.

    Examples
    --------
    >>> from flatlab import paper
    >>> loop = formation_closed_loop(paper.formation())
    >>> loop.nstates, loop.ninputs, loop.noutputs
    (12, 0, 15)
    """
    if references not in ("system", "input"):
        raise ValueError(f"references must be 'system' or 'input', got {references!r}")
    _check_planned(formation)
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    names = formation.names
    systems, connections, inplist, inputs = [], [], [], []
    for n, gains in zip(names, formation.gains, strict=True):
        ctrl = f"{n}_ctrl"
        systems += [
            kinematic_nlsys(name=n),
            flat_tracking_controller(gains, config=config, robot=robot, name=ctrl,
                                     plan=formation.trajectory if keep_direction else None),
        ]
        connections += [[f"{n}.v", f"{ctrl}.v"], [f"{n}.omega", f"{ctrl}.omega"]]
        connections += [[f"{ctrl}.{s}", f"{n}.{s}"] for s in POSE_SIGNALS]
        if references == "system":
            connections += [[f"{ctrl}.{s}", f"reference.{n}_{s}"] for s in REFERENCE_SIGNALS]
        else:
            inplist += [f"{ctrl}.{s}" for s in REFERENCE_SIGNALS]
            inputs += [f"{n}_{s}" for s in REFERENCE_SIGNALS]
    if references == "system":
        systems.append(formation_reference(formation, name="reference"))
    outlist, outputs = [], []
    for n in names:
        outlist += [f"{n}.x", f"{n}.y", f"{n}.theta", f"{n}_ctrl.v", f"{n}_ctrl.omega"]
        outputs += [f"{n}_{s}" for s in ("x", "y", "theta", "v", "omega")]
    return ct.interconnect(
        systems,
        connections=connections,
        inplist=inplist,
        inputs=inputs or None,
        outlist=outlist,
        outputs=outputs,
        name=name,
    )


def closed_loop_initial_state(loop: ct.InterconnectedSystem, formation, initial=None) -> np.ndarray:
    """``X0`` of :func:`formation_closed_loop` from flatlab's initial poses.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        Built by :func:`formation_closed_loop` for ``formation``.
    formation : flatlab.formation.Formation
    initial : array_like, shape (robots, 3) or (robots, 4), optional
        Poses (or ``[x, y, theta, v]``) in ``formation.names`` order, as for
        :func:`flatlab.simulate.simulate_formation`; the controllers' ``v``
        starts from the plan's speed (0 at rest) unless given. Default: every
        robot on its planned reference.

    Returns
    -------
    ndarray, shape (loop.nstates,)
    """
    from .simulate import formation_initial_state

    x0 = formation_initial_state(formation, initial, 4)
    if x0.ndim != 2:
        raise ValueError(f"initial must describe one trial, shape (robots, 3|4), got {x0.shape}")
    out = np.zeros(loop.nstates)
    for i, n in enumerate(formation.names):
        for j, s in enumerate(("x", "y", "theta")):
            out[loop.find_state(f"{n}_{s}")] = x0[i, j]
        out[loop.find_state(f"{n}_ctrl_v")] = x0[i, 3]
    return np.array([check_finite("initial state", v) for v in out])
