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

import math

import control as ct
import numpy as np

from .flatness import check_direction, flat_to_state, state_to_flat
from .models import kinematic_nlsys
from .params import RobotParams, check_finite
from .paths import guard_direction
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
    path = _flat_path(traj, strict=False)
    return ct.nlsys(
        None,
        lambda t, x, u, p: _signals_from_flag(path.flag(float(t), 2)),
        inputs=0,
        outputs=list(REFERENCE_SIGNALS),
        name=name,
        **kwargs,
    )


# --- python-control trajectories as flatlab paths ------------------------------------------------


def _basis_degree(basis, var: int) -> int:
    """Highest non-vanishing derivative order of flat output ``var`` in ``basis``."""
    degree = getattr(basis, "degree", None)
    if isinstance(degree, list | tuple):  # BSplineFamily: one degree per variable
        return int(degree[var if len(degree) > 1 else 0])
    # PolyFamily(N) and BezierFamily(N) span the polynomials of degree N - 1
    return int(basis.var_ncoefs(var)) - 1


class _PlannedPath:
    """What the two python-control adapters share: horizon, hold outside it, FlatPath members."""

    def __init__(self, t0, tf, sign: int) -> None:
        if t0 is None and tf is not None:
            t0 = 0.0  # python-control's default initial_time
        self.t0 = None if t0 is None else check_finite("t0", t0)
        self.tf = None if tf is None else check_finite("tf", tf)
        if self.t0 is not None and self.tf is not None and not self.tf > self.t0:
            raise ValueError(f"tf must be greater than t0 = {self.t0}, got {self.tf}")
        self.sign = sign

    def _horizon(self) -> tuple[float, float]:
        if self.t0 is None or self.tf is None:
            raise ValueError(
                "this trajectory does not record its time interval: give tf (and t0) to "
                "flatlab.ctsys.as_flat_path (point_to_point's timepts[0], timepts[-1])"
            )
        return self.t0, self.tf

    @property
    def duration(self) -> float:
        t0, tf = self._horizon()
        return tf - t0

    @property
    def speed_scale(self) -> float:
        t0, tf = self._horizon()
        d1 = self.flag(np.linspace(t0, tf, 257), 1)[..., 1]
        peak = float(np.max(np.hypot(d1[..., 0], d1[..., 1])))
        return peak if peak > 0 else 1.0

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives of the flat outputs ``(x, y)`` at ``t``.

        Outside ``[t0, tf]`` (when known) the plan holds its boundary position
        and velocity, as :class:`~flatlab.trajectory.PolynomialTrajectory` does.

        Parameters
        ----------
        t : float or array_like
            Times, s.
        order : int
            Highest derivative returned, >= 0.

        Returns
        -------
        ndarray, shape ``t.shape + (2, order + 1)``
            ``flag[..., i, k]``: k-th derivative of output i (x, then y).
        """
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0:
            raise ValueError(f"order must be an integer >= 0, got {order!r}")
        t = np.asarray(t, dtype=float)
        if self.t0 is None or self.tf is None:
            return self._flag(t, order)
        inside = np.clip(t, self.t0, self.tf)
        out = self._flag(inside, max(order, 1))
        dt_out = t - inside
        out[..., 0] += dt_out[..., None] * out[..., 1]
        out[..., 2:] *= (dt_out == 0)[..., None, None]
        return out[..., : order + 1]

    def __call__(self, t) -> np.ndarray:
        """Flat outputs at ``t``, shape ``t.shape + (2,)``."""
        return self.flag(t, 0)[..., 0]

    def direction(self, t) -> np.ndarray:
        """Driving sign of the plan (its system's ``direction``; +1 without one)."""
        return np.full(np.shape(t), float(self.sign))

    def stopping(self, t) -> np.ndarray:
        """Where the plan comes to rest: at and after ``tf``, as a polynomial plan."""
        return np.asarray(t, dtype=float) >= self._horizon()[1]

    def guard_direction(self, t) -> np.ndarray:
        """The start-up guard's direction: the plan's sign in the first half of ``[t0, tf]``."""
        t0, tf = self._horizon()
        t = np.asarray(t, dtype=float)
        return np.where((t >= t0) & (t < 0.5 * (t0 + tf)), float(self.sign), 0.0)


# python-control's least-squares coefficients meet their end conditions only to about 1e-9 of
# the move for an unscaled polynomial basis (its matrix has condition ~ T^N): a speed below
# this fraction of the peak is rest, and a derivative whose displacement over the plan is below
# it of the move's is such a residual, not a direction (true leading terms are of the move's size).
_RESIDUAL = 1e-6


class BasisTrajectoryPath(_PlannedPath):
    """A python-control ``SystemTrajectory`` as a flatlab plan (:class:`~flatlab.paths.FlatPath`).

    The flat outputs are evaluated from the trajectory's coefficients and basis,
    ``z_i^(k)(t) = sum_j coeffs[i][j] basis.eval_deriv(j, k, t, var=i)``, so every
    derivative order is exact (not limited to the trajectory's ``flaglen``).
    The flat outputs must be the position ``(x, y)``, as for
    :class:`~flatlab.flatness.UnicycleFlatSystem`.

    Parameters
    ----------
    traj : control.flatsys.SystemTrajectory
        From ``point_to_point`` or ``solve_flat_ocp``: ``basis``, ``coeffs`` (2
        flat outputs) and ``system`` (whose ``direction``, if any, is the
        driving sign).
    t0, tf : float, optional
        The plan's time interval, s (python-control does not store it: the first
        and last of the ``timepts`` given to the planner; ``t0`` defaults to 0,
        python-control's default, when ``tf`` is given). Default: a B-spline
        basis's first and last breakpoints; otherwise unknown, and then the
        basis is evaluated at any ``t`` and the members that need the interval
        (``duration``, ``state``, ``speed_scale``) raise ``ValueError``.

    Raises
    ------
    ValueError
        If ``traj`` does not have 2 flat outputs, or ``tf <= t0``.
    """

    def __init__(self, traj, t0: float | None = None, tf: float | None = None) -> None:
        coeffs = [np.asarray(c, dtype=float) for c in traj.coeffs]
        if len(coeffs) != 2:
            raise ValueError(
                f"traj must have 2 flat outputs (x, y), got {len(coeffs)} coefficient vectors"
            )
        basis = traj.basis
        if (t0 is None or tf is None) and hasattr(basis, "breakpoints"):
            bp = np.asarray(basis.breakpoints, dtype=float)
            t0 = float(bp.min()) if t0 is None else t0
            tf = float(bp.max()) if tf is None else tf
        system = getattr(traj, "system", None)
        super().__init__(t0, tf, int(getattr(system, "direction", 1)))
        self.traj = traj
        self.basis = basis
        self.coeffs = coeffs
        self._degrees = [_basis_degree(basis, i) for i in range(2)]
        params = getattr(traj, "params", None) or {}
        self.heading_at_rest = params.get("heading_at_rest")

    @property
    def degree(self) -> int:
        """Highest derivative order the basis carries."""
        return max(self._degrees)

    def _flag(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.zeros(t.shape + (2, order + 1))
        for i, c in enumerate(self.coeffs):
            for k in range(min(order, self._degrees[i]) + 1):
                out[..., i, k] = sum(c[j] * self.basis.eval_deriv(j, k, t, var=i)
                                     for j in range(c.size))
        return out

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """State ``[x, y, theta, v]`` and inputs ``[u_bar, omega]`` (components last).

        As :meth:`flatlab.trajectory.PolynomialTrajectory.state`: at rest the
        heading is the limit of the direction of motion at the nearer end
        (from the first derivative that does not vanish there), so the ends of
        a rest-to-rest plan carry the headings it leaves and arrives with; a
        plan that never moves faces its ``heading_at_rest`` parameter (else 0).

        Parameters
        ----------
        t : array_like
            Times, s.
        direction : {1, -1}
            Multiplies the plan's own driving sign.

        Returns
        -------
        state : ndarray, shape ``t.shape + (4,)``
        inputs : ndarray, shape ``t.shape + (2,)``
        """
        sign = check_direction(direction) * self.sign
        t0, tf = self._horizon()
        t = np.asarray(t, dtype=float)
        tol = _RESIDUAL * self.speed_scale
        state, inputs = flat_to_state(self.flag(t, 2), direction=sign, rest_tol=tol)
        h0, hf = (self._end_heading(t0, sign, False), self._end_heading(tf, sign, True))
        at_rest = np.abs(state[..., 3]) <= tol
        state[..., 2] = np.where(at_rest, np.where(t >= 0.5 * (t0 + tf), hf, h0), state[..., 2])
        state[..., 3] = np.where(at_rest, 0.0, state[..., 3])
        return state, inputs

    def _end_heading(self, t_end: float, sign: int, end: bool) -> float:
        """Limit of the heading at a rest end: along ``F^(k)``, ``(-1)^(k-1) F^(k)`` at the end."""
        T = self.duration
        flag = self.flag(t_end, max(self.degree, 1))
        # A derivative counts if its displacement |F^(k)| T^k / k! is above _RESIDUAL of the move's.
        scale = _RESIDUAL * self.speed_scale * T
        for k in range(1, flag.shape[-1]):
            dk = flag[:, k]
            if np.hypot(dk[0], dk[1]) * T**k / math.factorial(k) > scale:
                s = sign * ((-1.0) ** (k - 1) if end else 1.0)
                return math.atan2(s * dk[1], s * dk[0])
        return 0.0 if self.heading_at_rest is None else float(self.heading_at_rest)


class EvalTrajectoryPath(_PlannedPath):
    """Any trajectory with ``eval(t) -> (x, u)`` as a flatlab plan (a ``FlatPath``).

    ``eval`` must return python-control's layout for the unicycle: ``x`` of
    shape ``(4, n)`` (``[x, y, theta, v]``) and ``u`` of shape ``(2, n)``
    (``[u_bar, omega]``). The flat flag ``(F, F', F'')`` then follows from the
    forward map (:func:`flatlab.flatness.state_to_flat`), exactly, so orders
    above 2 are not available (the tracking law needs 2).

    Parameters
    ----------
    traj : object
        With ``eval(t)``, ``t`` a 1-D array of times.
    t0, tf : float, optional
        The plan's time interval, s. Default ``traj.t0``, ``traj.tf`` if it has
        them; otherwise unknown (see :class:`BasisTrajectoryPath`).

    Raises
    ------
    ValueError
        If ``tf <= t0``, or (on use) ``eval`` returns other shapes.
    """

    degree = 2

    def __init__(self, traj, t0: float | None = None, tf: float | None = None) -> None:
        t0 = getattr(traj, "t0", None) if t0 is None else t0
        tf = getattr(traj, "tf", None) if tf is None else tf
        super().__init__(t0, tf, 1)
        self.traj = traj

    def _eval(self, t: np.ndarray):
        flat = np.atleast_1d(t).ravel()
        x, u = self.traj.eval(flat)
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        if x.shape != (4, flat.size) or u.shape != (2, flat.size):
            raise ValueError(
                f"traj.eval(t) must return x of shape (4, {flat.size}) and u of shape "
                f"(2, {flat.size}), got {x.shape} and {u.shape}"
            )
        return x.T.reshape(t.shape + (4,)), u.T.reshape(t.shape + (2,))

    def _flag(self, t: np.ndarray, order: int) -> np.ndarray:
        if order > 2:
            raise ValueError(
                f"order must be <= 2 for a trajectory known through eval (x, u), got {order}"
            )
        return state_to_flat(*self._eval(t))[..., : order + 1]

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The trajectory's own state and inputs (components last).

        Parameters
        ----------
        t : array_like
            Times, s (clipped to ``[t0, tf]`` when known, the plan then at rest).
        direction : {1, -1}
            -1 reads the same flat path driven the other way: heading + pi,
            ``v`` and ``u_bar`` negated, ``omega`` kept.

        Returns
        -------
        state : ndarray, shape ``t.shape + (4,)``
        inputs : ndarray, shape ``t.shape + (2,)``
        """
        sign = check_direction(direction)
        t = np.asarray(t, dtype=float)
        if self.t0 is not None and self.tf is not None:
            t = np.clip(t, self.t0, self.tf)
        state, inputs = self._eval(t)
        if sign < 0:
            state[..., 2] = np.mod(state[..., 2], 2 * np.pi) - np.pi
            state[..., 3] *= -1.0
            inputs[..., 0] *= -1.0
        return state, inputs


def _flat_path(traj, t0=None, tf=None, duration=None, *, strict: bool):
    if hasattr(traj, "flag"):
        return traj
    if all(hasattr(traj, a) for a in ("basis", "coeffs", "flaglen")):
        path = BasisTrajectoryPath(traj, t0, tf)
    elif callable(getattr(traj, "eval", None)):
        path = EvalTrajectoryPath(traj, t0, tf)
    else:
        raise ValueError(
            "traj must be a flatlab plan (with flag(t, order)), a python-control "
            "SystemTrajectory, or have eval(t) -> (x, u); got "
            f"{type(traj).__name__}"
        )
    if path.tf is None and duration is not None:
        path.t0 = 0.0 if path.t0 is None else path.t0
        path.tf = path.t0 + check_finite("duration", duration)
        if not path.tf > path.t0:
            raise ValueError(f"duration must be positive, got {duration!r}")
    if strict:
        path._horizon()
    return path


def as_flat_path(traj, *, t0: float | None = None, tf: float | None = None,
                 duration: float | None = None):
    """A trajectory as the flatlab plan the simulators and controllers take.

    - a flatlab plan (anything with ``flag(t, order)``: a
      :class:`~flatlab.trajectory.PolynomialTrajectory`, a path of
      :mod:`flatlab.paths`) is returned as it is;
    - a python-control ``SystemTrajectory`` (``point_to_point``,
      ``solve_flat_ocp``) becomes a :class:`BasisTrajectoryPath`: its flag comes
      from its coefficients and basis, exact at every order;
    - anything else with ``eval(t) -> (x, u)`` (the unicycle's state and
      input, components first) becomes an :class:`EvalTrajectoryPath`: its flag
      comes from the forward map, up to order 2.

    Any other iterable of trajectories gives a list (one plan per robot).

    Parameters
    ----------
    traj : trajectory or sequence of trajectories
    t0, tf : float, optional
        Time interval of a python-control trajectory, s (it does not store one;
        a B-spline basis's breakpoints give it).
    duration : float, optional
        Where the interval is not known otherwise: ``tf = t0 + duration``,
        ``t0`` 0 unless given (python-control's default ``initial_time``).

    Returns
    -------
    FlatPath or list of FlatPath

    Raises
    ------
    ValueError
        For an object of none of these kinds, or when the interval of a
        python-control trajectory is not known (give ``tf`` or ``duration``).

    Examples
    --------
    >>> import control.flatsys as fs
    >>> from flatlab.flatness import UnicycleFlatSystem
    >>> h = np.arctan2(0.5, 1.5)
    >>> traj = fs.point_to_point(UnicycleFlatSystem(), [0, 15], [0, 0, h, 0], [0, 0],
    ...                          [1.5, 0.5, h, 0], [0, 0], basis=fs.PolyFamily(6))
    >>> path = as_flat_path(traj, tf=15)
    >>> np.round(path(7.5), 6), np.round(path.state(15.0)[0][2], 6)
    (array([0.75, 0.25]), np.float64(0.321751))
    """
    single = (hasattr(traj, "flag") or hasattr(traj, "coeffs")
              or callable(getattr(traj, "eval", None)))
    if not single and hasattr(traj, "__iter__"):  # one plan per robot
        return [as_flat_path(tr, t0=t0, tf=tf, duration=duration) for tr in traj]
    return _flat_path(traj, t0, tf, duration, strict=True)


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
