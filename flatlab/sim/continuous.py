"""Fixed-step closed-loop simulation, vectorised over robots (and trials).

Every array carries robots (and optionally a batch of trials) on its leading
axes: a kinematic plant's state is ``(..., 4)`` = ``[x, y, theta, v]`` (``v``
is the state of the dynamic extension), a dynamic plant's ``(..., 5)`` =
``[x, y, theta, v, omega]``. One RK4 step advances all of them with a handful of
numpy operations; nothing in the step loops over robots.

Time-dependent inputs (reference flags) are evaluated once, before the loop, on
the half-step grid ``t0, t0 + h/2, t1, ...`` that RK4 visits, so the step loop
does only the arithmetic of the closed loop. Inputs, errors and guard flags are
recomputed after integration, vectorised over all samples at once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ..models import (
    body_velocity,
    dynamic_rhs,
    extended_rhs,
    inverse_dynamics,
    stick_slip_friction,
    wheel_speeds,
)
from ..params import RobotParams, check_positive
from ..paths import guard_direction
from ..tracking import ControllerConfig, FlatGains, tracking_inputs, tracking_with_velocity
from ..trajectory import PolynomialTrajectory
from .fused import (
    TableReferences,
    default_law,
    fusable,
    fused_references,
    fused_rk4,
    recorded_law,
)
from .parts import FlatnessLaw, TrackingLaw
from .summary import summarize

__all__ = [
    "rk4",
    "rk4_step",
    "formation_stage",
    "time_grid",
    "half_step_grid",
    "Plant",
    "TrackingResult",
    "closed_loop_rhs",
    "simulate_tracking",
    "PLANTS",
    "FormationResult",
    "integrate_formation",
    "formation_initial_state",
]

PLANTS = ("kinematic", "dynamic")
#: Default RK4 step, s; with error poles of typical gains (|p| < 10 rad/s) its
#: integration error is far below the tracking errors of interest.
DEFAULT_DT = 0.01
#: Default step for ``bearing_frame="follower"`` formations (see integrate_formation).
FOLLOWER_FRAME_DT = 0.002


def time_grid(duration: float, dt: float, t0: float = 0.0) -> np.ndarray:
    """Grid from ``t0`` to ``t0 + duration`` with step ``dt``.

    When ``duration`` is not a whole number of steps the last step is shorter.
    Raises ``ValueError`` unless ``duration > 0``, ``0 < dt <= duration`` and the grid has
    at most 2**31 steps.

    Parameters
    ----------
    duration : float
        s, > 0.
    dt : float
        Step, s, in (0, duration].
    t0 : float
        Start time, s.

    Returns
    -------
    ndarray, shape (n,)
    """
    T = check_positive("duration", duration)
    h = check_positive("dt", dt)
    if h > T:
        raise ValueError(f"dt must be in (0, duration] = (0, {T}], got {h}")
    if T / h > 2**31:  # the grid alone would be 16 GiB; numpy's own error names no argument
        raise ValueError(f"duration / dt = {T / h:.3g} steps, more than 2**31 (duration = {T:g} "
                         f"s, dt = {h:g} s): use a shorter duration or a larger dt")
    n = int(np.ceil(T / h - 1e-9))
    t = t0 + h * np.arange(n + 1)
    t[-1] = t0 + T
    return t


def half_step_grid(t: np.ndarray) -> np.ndarray:
    """``[t0, (t0 + t1)/2, t1, ...]``: the times RK4 evaluates, shape ``(2 len(t) - 1,)``.

    Parameters
    ----------
    t : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (2 n - 1,)
    """
    out = np.empty(2 * len(t) - 1)
    out[0::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


def rk4(f: Callable[[int, np.ndarray], np.ndarray], x0: np.ndarray, t: np.ndarray,
        project: Callable[[np.ndarray, float], np.ndarray] | None = None) -> np.ndarray:
    """Classical fixed-step Runge-Kutta 4 on an array state of any shape.

    Parameters
    ----------
    f : callable ``f(j, x) -> dx/dt``
        Right-hand side evaluated at half-step index ``j`` (time
        ``half_step_grid(t)[j]``): ``2k`` at ``t[k]``, ``2k + 1`` at the midpoint.
    x0 : ndarray, any shape
    t : ndarray, shape (n,)
        Increasing sample times.
    project : callable ``project(x, h) -> x``, optional
        Applied after every step of size ``h`` (e.g. friction and a wheel-speed
        limit, :meth:`Plant.end_of_step`).

    Returns
    -------
    ndarray, shape (n,) + x0.shape

    Raises
    ------
    FloatingPointError
        If the state stops being finite (names the step and time).
    """
    x = np.array(x0, dtype=float)
    out = np.empty((len(t),) + x.shape)
    out[0] = x
    for k in range(len(t) - 1):
        x = rk4_step(f, x, t[k + 1] - t[k], 2 * k)
        if project is not None:
            x = project(x, t[k + 1] - t[k])
        out[k + 1] = x
    if not np.all(np.isfinite(out[-1])):
        bad = int(np.argmax(~np.all(np.isfinite(out.reshape(len(t), -1)), axis=1)))
        raise FloatingPointError(f"simulation state became non-finite at step {bad}, t = {t[bad]}")
    return out


def rk4_step(f: Callable[[int, np.ndarray], np.ndarray], x: np.ndarray, h: float, j: int = 0):
    """One RK4 step of size ``h`` from half-step index ``j`` (see :func:`rk4`).

    Parameters
    ----------
    f : callable ``f(j, x) -> dx/dt``
    x : ndarray
        State at half-step index ``j``.
    h : float
        Step, s.
    j : int
        Half-step index of the start (``2k`` for sample ``k``).

    Returns
    -------
    ndarray
        The state one step later.
    """
    k1 = f(j, x)
    k2 = f(j + 1, x + 0.5 * h * k1)
    k3 = f(j + 1, x + 0.5 * h * k2)
    k4 = f(j + 2, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass(frozen=True)
class Plant:
    """What the controller drives.

    Parameters
    ----------
    kind : {"kinematic", "dynamic"}
        ``"kinematic"``: the unicycle with dynamic extension, eq. (19).
        ``"dynamic"``: the torque-driven model with friction; the flat law's
        ``(u_bar, omega)`` is realised by computed torque using the
        controller's ``nominal`` parameters, with ``d omega/dt`` commanded as
        ``omega_bandwidth * (omega_cmd - omega)``.
    params : RobotParams
        The true robot (integration).
    nominal : RobotParams, optional
        The controller's model of the robot; default ``params``.
    omega_bandwidth : float
        Inner turn-rate loop bandwidth, rad/s (dynamic plant only).
    """

    kind: str = "kinematic"
    params: RobotParams = field(default_factory=RobotParams)
    nominal: RobotParams | None = None
    omega_bandwidth: float = 20.0

    def __post_init__(self) -> None:
        if self.kind not in PLANTS:
            raise ValueError(f"plant kind must be one of {PLANTS}, got {self.kind!r}")
        check_positive("omega_bandwidth", self.omega_bandwidth)
        # Wheel friction of the dynamic plant acts at the end of each step (stick-slip,
        # end_of_step), so the right-hand side integrated by RK4 is frictionless.
        p = self.params
        rough = self.kind == "dynamic" and (p.viscous > 0 or p.coulomb > 0)
        object.__setattr__(self, "_smooth", p.with_(viscous=0.0, coulomb=0.0) if rough else p)

    @property
    def model(self) -> RobotParams:
        return self.params if self.nominal is None else self.nominal

    @property
    def n_states(self) -> int:
        return 4 if self.kind == "kinematic" else 5

    def rhs(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """State derivative for the controller's ``inputs = [u_bar, omega_cmd]``."""
        if self.kind == "kinematic":
            return extended_rhs(x, inputs)
        return dynamic_rhs(x, self.torques(x, inputs), self._smooth)

    def end_of_step(self, saturate_wheels: bool = False, limit=None):
        """``project(x, h)`` for :func:`rk4`, or ``None`` when there is nothing to do.

        Dynamic plant with friction: the implicit stick-slip update of
        :func:`flatlab.models.stick_slip_friction` on the step's end speeds (the
        friction torque, held over the step, changes the speeds by ``dv`` and the
        pose by ``h dv / 2`` along the heading); then, with ``saturate_wheels``,
        ``limit`` (default :meth:`speed_limit`; a law with states of its own after the
        plant's, :class:`FollowerFrameStage`, gives its own).
        """
        rough = self._smooth is not self.params
        if not (rough or saturate_wheels):
            return None
        p = self.params
        limit = self.speed_limit if limit is None else limit

        def project(x: np.ndarray, h: float) -> np.ndarray:
            if rough:
                x = np.array(x, dtype=float)
                v, om = x[..., 3], x[..., 4]
                _, w_new, _ = stick_slip_friction(wheel_speeds(v, om, p), h, p)
                v_new, om_new = body_velocity(w_new, p)
                dv, dom = v_new - v, om_new - om
                x[..., 0] += 0.5 * h * dv * np.cos(x[..., 2])
                x[..., 1] += 0.5 * h * dv * np.sin(x[..., 2])
                x[..., 2] += 0.5 * h * dom
                x[..., 3], x[..., 4] = v_new, om_new
            return limit(x) if saturate_wheels else x

        return project

    def speed_limit(self, x: np.ndarray) -> np.ndarray:
        """``x`` with the wheel speeds clipped to ``params.wheel_speed_max`` (the motors' limit).

        Kinematic plant: ``|v| <= wheel_speed_max r`` (the turn rate is limited by the
        law, :class:`~flatlab.tracking.ControllerConfig`); dynamic plant: each wheel.
        """
        p = self.params
        x = np.array(x, dtype=float)
        if self.kind == "kinematic":
            v_max = p.wheel_speed_max * p.r
            x[..., 3] = np.clip(x[..., 3], -v_max, v_max)
            return x
        return _clip_wheels(x, p)

    def torques(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Computed torques ``[tau_r, tau_l]`` (dynamic plant), clipped to ``torque_max``."""
        accel = np.stack(
            [inputs[..., 0], self.omega_bandwidth * (inputs[..., 1] - x[..., 4])], axis=-1
        )
        tau = inverse_dynamics(x, accel, self.model)
        return np.clip(tau, -self.params.torque_max, self.params.torque_max)


def _clip_wheels(x: np.ndarray, p: RobotParams) -> np.ndarray:
    """A copy of ``x`` (``[x, y, theta, v, omega, ...]``) with each wheel within its limit."""
    x = np.array(x, dtype=float)
    wheels = np.clip(wheel_speeds(x[..., 3], x[..., 4], p), -p.wheel_speed_max,
                     p.wheel_speed_max)
    x[..., 3] = p.r * (wheels[..., 0] + wheels[..., 1]) / 2.0
    x[..., 4] = p.r * (wheels[..., 0] - wheels[..., 1]) / (2.0 * p.b)
    return x


def closed_loop_rhs(plant: Plant, refs: np.ndarray, rho0, rho1, config: ControllerConfig,
                    direction: np.ndarray | None = None, law=None):
    """RHS ``f(j, x)`` for :func:`rk4`: reference flags ``refs[j]`` tracked by the flat law.

    ``refs`` has shape ``(2 n - 1, ..., 2, 3)`` on the half-step grid;
    ``direction`` (optional, ``(2 n - 1, ...)`` broadcastable) the plan's driving
    sign for the law's start-up guard (:func:`flatlab.tracking.direction_guard`).

    Parameters
    ----------
    plant : Plant
    refs : ndarray, shape (2 n - 1, ..., 2, 3)
    rho0, rho1 : array_like, broadcastable to (..., 2)
    config : ControllerConfig
    direction : ndarray, optional
        The plan's driving sign on the half-step grid.
    law : flatlab.sim.parts.TrackingLaw, optional
        Default the flatness law with ``rho0``, ``rho1`` (:class:`flatlab.sim.parts.FlatnessLaw`).

    Returns
    -------
    callable
        ``f(j, x) -> dx/dt``.
    """
    model = plant.model
    sig = (lambda j: None) if direction is None else (lambda j: direction[j])  # noqa: E731
    if law is not None and not isinstance(law, FlatnessLaw):

        def f(j: int, x: np.ndarray) -> np.ndarray:
            return plant.rhs(x, law(x, refs[j], None, sig(j))[0])

        return f
    if plant.kind == "kinematic":  # eq. (19): dx/dt, dy/dt are the law's F' = v (cos, sin)

        def f(j: int, x: np.ndarray) -> np.ndarray:
            inputs, _, _, vel = tracking_with_velocity(x, refs[j], rho0, rho1, config, model,
                                                       None, sig(j))
            return np.concatenate([vel, inputs[..., ::-1]], axis=-1)

        return f

    def f(j: int, x: np.ndarray) -> np.ndarray:
        inputs, _, _ = tracking_inputs(x, refs[j], rho0, rho1, config, model, None, sig(j))
        return plant.rhs(x, inputs)

    return f


@dataclass(frozen=True)
class TrackingResult:
    """Sampled closed-loop run. Leading axis time, then the robot/batch axes ``...``.

    Attributes
    ----------
    t : (n,)
    state : (n, ..., 4 or 5)
    inputs : (n, ..., 2)            ``[u_bar, omega]`` commanded by the flat law
    reference : (n, ..., 2, 3)      desired flat flag
    error : (n, ..., 2)             ``F_d - F`` (eq. 25)
    wheel_speeds : (n, ..., 2)      right, left, rad/s (of the commanded ``v, omega``)
    guarded : (n, ...) bool         the ``1/v`` guard was active (``|v| < v_floor``)
    clipped : (n, ...) bool         ``omega`` clipped or ``u_bar`` held by a limit
    torques : (n, ..., 2) or None   dynamic plant only
    """

    t: np.ndarray
    state: np.ndarray
    inputs: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    wheel_speeds: np.ndarray
    guarded: np.ndarray
    clipped: np.ndarray
    torques: np.ndarray | None = None

    @property
    def tracking_error(self) -> np.ndarray:
        """Euclidean position error ``|F_d - F|``, m, shape (n, ...)."""
        return np.hypot(self.error[..., 0], self.error[..., 1])

    @property
    def final_error(self) -> np.ndarray:
        return self.tracking_error[-1]

    @property
    def max_error(self) -> np.ndarray:
        return self.tracking_error.max(axis=0)

    @property
    def rms_error(self) -> np.ndarray:
        return np.sqrt(np.mean(self.tracking_error**2, axis=0))

    @property
    def guard_times(self) -> np.ndarray:
        """Sample times at which the guard was active for any robot."""
        g = self.guarded.reshape(len(self.t), -1).any(axis=1)
        return self.t[g]


def _stack_references(trajectories, times: np.ndarray) -> np.ndarray:
    if hasattr(trajectories, "flag"):
        return trajectories.flag(times, 2)
    return np.stack([tr.flag(times, 2) for tr in trajectories], axis=-3)


def simulate_tracking(
    trajectory: PolynomialTrajectory | Sequence[PolynomialTrajectory],
    gains: FlatGains | Sequence[FlatGains],
    *,
    duration: float | None = None,
    dt: float = 0.01,
    initial=None,
    plant: Plant | str = "kinematic",
    config: ControllerConfig | None = None,
    direction: float = 1.0,
    law: TrackingLaw | None = None,
) -> TrackingResult:
    """Simulate robots tracking flat trajectories with the flatness law.

    Parameters
    ----------
    trajectory : PolynomialTrajectory or sequence of them (one per robot)
    gains : FlatGains or sequence of them (one per robot)
    duration : float, optional
        Simulated time from the trajectory's ``t0``; default its duration.
    dt : float
        RK4 step, s.
    initial : array_like, shape (..., 3) / (..., 4) / (..., 5), optional
        Initial pose ``[x, y, theta]`` (``v``, ``omega`` then start from the plan)
        or a full plant state. Default: on the trajectory.
    plant : Plant or {"kinematic", "dynamic"}
    config : ControllerConfig, optional
    direction : {1, -1}
        The sense the plan is meant to be driven in (multiplying each path's own
        segment signs): the law's start-up guard keeps it
        (:func:`flatlab.tracking.direction_guard`; off with
        ``ControllerConfig(keep_direction=False)``).
    law : flatlab.sim.parts.TrackingLaw, optional
        Default the flatness law with ``gains`` (and the fused kernel where it applies).

    Returns
    -------
    TrackingResult
    """
    from ..pcpath import as_flat_path  # python-control trajectories (flatlab.ctsys.as_flat_path)

    trajectory = as_flat_path(trajectory, duration=duration)
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 (forward) or -1 (reverse), got {direction!r}")
    plant = Plant(plant) if isinstance(plant, str) else plant
    config = ControllerConfig() if config is None else config
    single = hasattr(trajectory, "flag")  # one plan (a polynomial or a flatlab.paths path)
    trajs = [trajectory] if single else list(trajectory)
    glist = [gains] * len(trajs) if isinstance(gains, FlatGains) else list(gains)
    if len(glist) != len(trajs):
        raise ValueError(f"gains: expected {len(trajs)} (one per trajectory), got {len(glist)}")
    t0 = trajs[0].t0
    T = max(tr.tf for tr in trajs) - t0 if duration is None else duration
    t = time_grid(T, dt, t0)
    th = half_step_grid(t)
    refs = _stack_references(trajectory if single else trajs, th)
    sigma = direction * (guard_direction(trajectory, th) if single
                         else np.stack([guard_direction(tr, th) for tr in trajs], -1))
    rho0 = np.array([g.rho0 for g in glist])
    rho1 = np.array([g.rho1 for g in glist])
    if single:
        rho0, rho1 = rho0[0], rho1[0]
    x0 = _initial_state(trajs, initial, plant.n_states, t0, single)
    if fusable(plant=plant.kind, saturate_wheels=config.saturate_wheels,
               default=default_law(law, None, rho0, rho1, config)):
        R = len(trajs)
        r0, r1 = np.broadcast_to(rho0, (R, 2)), np.broadcast_to(rho1, (R, 2))
        table = TableReferences(refs.reshape(len(refs), R, 2, -1)[..., :3], r0, r1, np.arange(R))
        X, recorded = _fused(x0, t, table, r0, r1, config, sigma.reshape(len(th), -1))
    else:
        X = _integrate(closed_loop_rhs(plant, refs, rho0, rho1, config, sigma, law), x0, t,
                       plant, config)
        recorded = None if law is None else law(X, refs[0::2], None, sigma[0::2])
    return _record(plant, t, X, refs[0::2], rho0, rho1, config, recorded, sigma[0::2])


def _initial_state(trajs, initial, n_states: int, t0: float, single: bool) -> np.ndarray:
    planned = []
    for tr in trajs:
        s, u = tr.state(np.array([t0]))
        planned.append(np.concatenate([s[0], u[0, 1:]]))  # x, y, theta, v, omega
    planned = np.array(planned)
    if initial is not None:
        init = np.asarray(initial, dtype=float)
        init = np.broadcast_to(init, (len(trajs), init.shape[-1])) if init.ndim == 1 else init
        if init.shape[-1] not in (3, n_states) or init.shape[0] != len(trajs):
            raise ValueError(
                f"initial must have shape ({len(trajs)}, 3) pose or ({len(trajs)}, {n_states}) "
                f"state, got {np.shape(initial)}"
            )
        if not np.all(np.isfinite(init)):
            raise ValueError("initial must be finite")
        planned = planned.copy()
        planned[:, : init.shape[-1]] = init
    x0 = planned[:, :n_states]
    return x0[0] if single else x0


def _record(plant: Plant, t, X, refs, rho0, rho1, config, recorded=None,
            direction=None) -> TrackingResult:
    if recorded is None:
        recorded = tracking_inputs(X, refs, rho0, rho1, config, plant.model, None, direction)
    inputs, guarded, clipped = recorded
    omega = inputs[..., 1] if plant.kind == "kinematic" else X[..., 4]
    return _result(TrackingResult, plant, t, X, refs, inputs, guarded, clipped,
                   wheel_speeds(X[..., 3], omega, plant.params))


def _result(cls, plant: Plant, t, X, refs, inputs, guarded, clipped, wheels, **more):
    """A ``cls`` (:class:`TrackingResult`, or one with ``more``) of ``X`` and the law's doing."""
    return cls(t=t, state=X, inputs=inputs, reference=refs, error=refs[..., 0] - X[..., :2],
               wheel_speeds=wheels, guarded=guarded, clipped=clipped,
               torques=plant.torques(X, inputs) if plant.kind == "dynamic" else None, **more)


# --- formations -------------------------------------------------------------------------


@dataclass(frozen=True)
class FormationResult(TrackingResult):
    """A formation run: :class:`TrackingResult` plus formation errors.

    Robot axis ordered as ``names`` (leader first). Extra attributes:
    ``names``, ``parent`` (index of each robot's parent, -1 for the leader),
    ``distance_error`` and ``bearing_error`` (n, ..., robots): ``l - l_ref`` in m
    and ``wrap(phi - phi_ref)`` in rad, 0 for the leader.

    Attributes
    ----------
    t, state, inputs, reference, error, wheel_speeds, guarded, clipped, torques
        As :class:`TrackingResult`, at the recorded samples.
    names : tuple of str
    parent : ndarray of int, shape (robots,)
    distance_error, bearing_error : ndarray, shape (n, ..., robots)
    summary : dict or None
        The summaries over *every* step when only some are recorded (``output_dt``):
        what :attr:`metrics` returns. ``None``: every step is recorded, and
        :attr:`metrics` is computed from the arrays.
    dt : float or None
        The step of the run, s, when the recorded samples are further apart.
    extras : dict
        What the plant reports besides the states (MuJoCo's ``"collisions"``).
    estimate : ndarray or None
        With an estimator (:mod:`flatlab.sim.estimation`): the pose ``(n, ..., robots, 3)``
        the law ran on, at the recorded samples.
    nees : ndarray or None
        With the EKF: the normalised estimation error squared of that pose
        ``(n, ..., robots)``.
    """

    names: tuple[str, ...] = ()
    parent: np.ndarray | None = None
    distance_error: np.ndarray | None = None
    bearing_error: np.ndarray | None = None
    summary: dict | None = None
    dt: float | None = None
    extras: dict = field(default_factory=dict)
    estimate: np.ndarray | None = None
    nees: np.ndarray | None = None

    @cached_property
    def metrics(self) -> dict[str, np.ndarray]:
        """Per-robot summary of the run over every step, each ``([batch,] robots)``.

        :func:`flatlab.sim.summary.summarize` (keys :data:`flatlab.sim.summary.METRICS`: the
        names of the JSON's ``robots[]`` and of the Monte Carlo statistics), or the
        summaries streamed over every step when only some steps are recorded.
        """
        return summarize(self) if self.summary is None else self.summary

    @property
    def step(self) -> float:
        """The run's step, s (:attr:`dt`, or the spacing of the recorded samples)."""
        return float(self.t[1] - self.t[0]) if self.dt is None else float(self.dt)


def formation_stage(formation, plant: Plant, config: ControllerConfig, rho0, rho1, law=None,
                    follower_law=None):
    """The closed-loop law of a formation as ``stage(planned, theta_dd, x, extra, direction)``.

    ``stage`` returns ``(refs, inputs, guarded, clipped)``.

    Evaluates the references level by level (a chain's links in order), each
    level as one vectorised operation over its robots. ``direction`` (the plan's
    driving sign, broadcastable to ``x.shape[:-1]``) enables the law's start-up
    guard.

    Parameters
    ----------
    formation : flatlab.formation.Formation
    plant : Plant
    config : ControllerConfig
    rho0, rho1 : ndarray, shape (robots, 2)
    law : flatlab.sim.parts.TrackingLaw, optional
        The law applied to every level; default the flatness law with ``rho0``,
        ``rho1`` and ``config`` (:class:`flatlab.sim.parts.FlatnessLaw`).
    follower_law : callable, optional
        A formation law for the followers, ``follower_law(x_i, x_parent, u_parent, level)
        -> (inputs, guarded, clipped)`` on their own and their parents' measured states
        and the parents' inputs (:class:`flatlab.laws.DesaiLaw`); the leader keeps
        ``law``. Default: every follower tracks its slot reference with ``law``.

    Returns
    -------
    callable
        ``stage(planned, theta_dd, x, extra=None, direction=None)``.
    """
    from ..jets import jet_sin_cos

    model = plant.model
    law = FlatnessLaw(rho0, rho1, config, model) if law is None else law
    par = formation.parent
    dist = np.nan_to_num(formation.distances)
    bear = np.nan_to_num(formation.bearings)
    measured = formation.reference == "measured"
    own_frame = formation.bearing_frame == "follower"
    levels = formation.levels
    # Measured references are the parents' actual motion, not a plan. Near rest a parent's
    # turn fades with its speed, so its followers' slots swing round to its heading there;
    # a follower whose law followed that turn rate would spin on the spot and carry its own
    # followers' slots round with it. Followers on measured references therefore run the
    # regularised law alone below v_floor (tracking.ControllerConfig.rest_feedforward).
    slot_law = law
    if measured and isinstance(law, FlatnessLaw) and law.config.rest_feedforward:
        slot_law = FlatnessLaw(law.rho0, law.rho1,
                               replace(law.config, rest_feedforward=False), law.model)

    def stage(planned, theta_dd, x, extra=None, direction=None):
        if measured or own_frame:  # written per level below: one copy per trial
            refs = np.broadcast_to(planned, x.shape[:-1] + planned.shape[-2:]).copy()
        else:
            refs = planned
        shape = x.shape[:-1]
        inputs = np.empty(shape + (2,))
        guarded = np.empty(shape, dtype=bool)
        clipped = np.empty(shape, dtype=bool)
        for k, level in enumerate(levels):
            if k > 0 and (measured or own_frame):
                p = par[level]
                if measured:
                    xp, up = x[..., p, :], inputs[..., p, :]
                    th, v = xp[..., 2], xp[..., 3]
                    c, s = np.cos(th), np.sin(th)
                    acc_par, acc_perp = up[..., 0], v * up[..., 1]
                    src = np.stack(
                        [np.stack([xp[..., 0], v * c, acc_par * c - acc_perp * s], -1),
                         np.stack([xp[..., 1], v * s, acc_par * s + acc_perp * c], -1)], -2
                    )
                    omega_p = up[..., 1]
                else:
                    src = refs[..., p, :, :]
                if own_frame:
                    zero = np.zeros(shape)[..., level]
                    frame = np.stack([x[..., level, 2], zero, zero], -1)
                else:
                    frame = np.stack([th, omega_p, np.broadcast_to(theta_dd[..., p], th.shape)], -1)
                frame = frame + np.stack([bear[level], 0 * bear[level], 0 * bear[level]], -1)
                sn, cs = jet_sin_cos(frame)
                refs[..., level, 0, :] = src[..., 0, :] - dist[level, None] * cs
                refs[..., level, 1, :] = src[..., 1, :] - dist[level, None] * sn
            sig = None if direction is None else np.broadcast_to(direction, shape)[..., level]
            if k > 0 and follower_law is not None:
                u, g, cl = follower_law(x[..., level, :], x[..., par[level], :],
                                        inputs[..., par[level], :], level)
            else:
                u, g, cl = (law if k == 0 else slot_law)(
                    x[..., level, :], refs[..., level, :, :], level, sig,
                    None if extra is None else extra[..., level, :])
            inputs[..., level, :], guarded[..., level], clipped[..., level] = u, g, cl
        return refs, inputs, guarded, clipped

    return stage


def integrate_formation(
    formation,
    *,
    duration: float | None = None,
    dt: float | None = None,
    initial=None,
    plant: Plant | str = "kinematic",
    config: ControllerConfig | None = None,
    law: TrackingLaw | None = None,
    follower_law=None,
    fuse: bool = True,
) -> FormationResult:
    """The run of a formation by the ``continuous`` and ``fused`` backends.

    The arguments and result of :func:`flatlab.simulate.simulate_formation`, its public
    entry (through :func:`flatlab.sim.loop.run`); ``fuse=False`` keeps to the general
    path of RK4 with the law in every stage even where the fused kernel applies.

    Parameters
    ----------
    formation, duration, dt, initial, plant, config, law, follower_law, fuse
        As :func:`flatlab.simulate.simulate_formation`.

    Returns
    -------
    FormationResult
    """
    plant = Plant(plant) if isinstance(plant, str) else plant
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    tr = formation.trajectory
    if dt is None:
        dt = FOLLOWER_FRAME_DT if formation.bearing_frame == "follower" else DEFAULT_DT
    t = time_grid(tr.duration if duration is None else duration, dt, tr.t0)
    rho0 = formation.rho0
    rho1 = formation.rho1
    if formation.bearing_frame == "follower" and formation.follower_frame_law == "complete":
        if law is not None or follower_law is not None:
            raise ValueError("bearing_frame = 'follower' with the complete law runs its own "
                             "flatness law (omega a controller state) with the formation's "
                             "gains; to pass a law, use follower_frame_law = 'frozen'")
        stage = FollowerFrameStage(formation, plant, config)
    else:
        stage = formation_stage(formation, plant, config, rho0, rho1, law, follower_law)
    n = plant.n_states
    own = getattr(stage, "n_states", 0)  # the law's own states, after the plant's
    x0 = formation_initial_state(formation, initial, n + own)
    nb = x0.ndim - 2  # batch dims
    planned_frame = formation.reference == "planned" and formation.bearing_frame == "leader"
    fused = fuse and fusable(plant=plant.kind, reference=formation.reference,
                    bearing_frame=formation.bearing_frame,
                    saturate_wheels=config.saturate_wheels,
                    default=default_law(law, follower_law, rho0, rho1, config))
    # The fused kernel builds its references itself: the jets are needed on the samples only.
    samples = t if fused else half_step_grid(t)
    jets = formation.planned_jets(samples, 3)
    planned = jets[..., :3]
    # the plan's driving sign on the half-step grid, for the law's start-up guard
    sigma = guard_direction(tr, half_step_grid(t))
    # theta'' of the plan: only measured references in the leader frame use it
    if formation.reference == "measured" and formation.bearing_frame == "leader":
        theta_dd = planned_heading_accel(jets, formation.heading_floor, samples >= tr.tf)
    else:
        theta_dd = np.zeros(jets.shape[:2])
    planned = planned.reshape(planned.shape[:1] + (1,) * nb + planned.shape[1:])
    theta_dd = theta_dd.reshape(theta_dd.shape[:1] + (1,) * nb + theta_dd.shape[1:])
    recorded = None
    sigma = sigma.reshape(sigma.shape[:1] + (1,) * (nb + 1))
    if fused:
        X, recorded = _fused_formation(formation, x0, t, config, sigma)
    else:
        if planned_frame and follower_law is None:
            f = closed_loop_rhs(plant, planned, rho0, rho1, config, sigma, law)
        else:

            def f(j, x):
                out = stage(planned[j], theta_dd[j], x, None, sigma[j])
                dx = plant.rhs(x[..., :n], out[1])
                return np.concatenate([dx, out[4]], -1) if own else dx

        X = _integrate(f, x0, t, plant, config, getattr(stage, "speed_limit", None))
        planned, theta_dd = planned[0::2], theta_dd[0::2]
    sigma = sigma[0::2]
    recorded = record_formation(formation, stage, planned, theta_dd, X, plant, recorded, sigma)
    if own:  # the plant's state is recorded; the law's (a turn rate) is in the inputs
        X = np.ascontiguousarray(X[..., :n])
    return formation_result(formation, t, X, plant, recorded)


def formation_result(formation, t, X, plant: Plant, recorded) -> FormationResult:
    """The :class:`FormationResult` of states ``X`` and what :func:`record_formation` returned."""
    refs, inputs, guarded, clipped, derr, berr, wheels = recorded
    return _result(FormationResult, plant, t, X, refs, inputs, guarded, clipped, wheels,
                   names=formation.names, parent=formation.parent, distance_error=derr,
                   bearing_error=berr)


#: Samples x robots per block when recording a run: temporaries of this size are reused by
#: the allocator, where fresh large ones cost page faults (more than the arithmetic).
_BLOCK = 1 << 18


def record_formation(formation, stage, planned, theta_dd, X, plant: Plant, recorded=None,
                      direction=None):
    """References, inputs, guard flags, formation errors and wheel speeds, in time blocks.

    ``recorded``: ``(inputs, guarded, clipped)`` already known (fused kernel), with
    planned references: the law is not evaluated again.
    """
    from ..formation import errors_from_terms

    shape = X.shape[:-1]
    if recorded is None:
        inputs = np.empty(shape + (2,))
        guarded = np.empty(shape, dtype=bool)
        clipped = np.empty(shape, dtype=bool)
    else:
        inputs, guarded, clipped = recorded
    derr, berr = np.empty(shape), np.empty(shape)
    wheels = np.empty(shape + (2,))
    terms = formation._error_terms()
    refs = None
    step = max(1, _BLOCK // max(1, int(np.prod(shape[1:]))))
    for lo in range(0, len(X), step):
        b = slice(lo, lo + step)
        given = planned[b]
        if recorded is None:
            r, inputs[b], guarded[b], clipped[b] = stage(
                given, theta_dd[b], X[b], None, None if direction is None else direction[b])[:4]
        else:
            r = given
        if r is not given:  # references built from the state: one copy per trial
            refs = np.empty(shape + r.shape[-2:]) if refs is None else refs
            refs[b] = r
        derr[b], berr[b] = errors_from_terms(X[b], terms)
        omega = inputs[b, ..., 1] if plant.kind == "kinematic" else X[b, ..., 4]
        wheels[b] = wheel_speeds(X[b, ..., 3], omega, plant.params)
    if refs is None:  # planned: shared by the trials
        refs = np.broadcast_to(planned, shape + planned.shape[-2:])
    return refs, inputs, guarded, clipped, derr, berr, wheels


def _integrate(f, x0: np.ndarray, t: np.ndarray, plant: Plant, config: ControllerConfig,
               limit=None) -> np.ndarray:
    """:func:`rk4` of ``f`` from ``x0`` with the plant's :meth:`~Plant.end_of_step`.

    With ``config.saturate_wheels`` the start state too is within ``limit`` (default the
    plant's :meth:`~Plant.speed_limit`).
    """
    if config.saturate_wheels:
        x0 = (plant.speed_limit if limit is None else limit)(x0)
    return rk4(f, x0, t, plant.end_of_step(config.saturate_wheels, limit))


def _fused(x0: np.ndarray, t: np.ndarray, refs, rho0, rho1, config: ControllerConfig,
           direction=None):
    """States ``(n,) + x0.shape`` of the fused kernel and ``(inputs, guarded, clipped)``.

    ``refs`` the kernel's references, ``rho0``, ``rho1`` ``(agents, 2)``, ``direction`` the
    plan's driving sign ``(2 n - 1, 1 | agents)`` or ``None``.
    """
    X, inputs, raw = fused_rk4(x0.reshape(-1, 4), t, refs, rho0, rho1, config,
                                record_inputs=True, direction=direction)
    shape = (len(t),) + x0.shape[:-1]
    X = X.reshape(shape + (4,))
    return X, recorded_law(X, inputs.reshape(shape + (2,)), raw.reshape(shape), config)


def _fused_formation(formation, x0: np.ndarray, t: np.ndarray, config: ControllerConfig,
                     direction=None):
    """States ``(n, [batch,] robots, 4)`` of a planned, leader-frame formation (fused kernel).

    Also returns ``(inputs, guarded, clipped)`` at every sample.
    """
    R = formation.n_robots
    robot = np.tile(np.arange(R), x0.size // (4 * R))
    th = half_step_grid(t)
    sig = None if direction is None else np.asarray(direction).reshape(len(th), -1)[:, :1]
    return _fused(x0, t, fused_references(formation, th, robot), formation.rho0[robot],
                  formation.rho1[robot], config, sig)


def planned_heading_accel(jets: np.ndarray, v_floor: float, stopping) -> np.ndarray:
    """theta'' of every robot's planned motion, shape (n, robots) (nan where unavailable)."""
    from ..jets import heading_jet

    h = heading_jet(jets[..., 0, :], jets[..., 1, :], v_floor=v_floor, stopping=stopping[:, None])
    return np.nan_to_num(h[..., 2]) if h.shape[-1] > 2 else np.zeros(h.shape[:-1])


#: Bound on the complete follower-frame law's turn acceleration, in units of omega_max per s.
_OMEGA_DOT_PER_OMEGA_MAX = 10.0


class FollowerFrameStage:
    """The complete follower-frame law of a formation, a stage with a state of its own.

    ``stage(planned, theta_dd, x, extra, direction)`` as :func:`formation_stage`'s, with
    ``x`` ``(..., robots, 5)`` = ``[x, y, theta, v, omega]``: the kinematic plant's state
    and, after it, the law's own (:attr:`n_states`), every follower's turn rate
    ``omega`` (the leader's is unused). Returns ``(refs, inputs, guarded, clipped,
    rates)``, ``rates`` ``(..., robots, 1)`` the law's ``omega'`` (0 for the leader),
    the derivative of its state. Only the leader's planned flag ``planned[..., 0, :,
    :]`` is read. ``direction`` (the plan's driving sign, broadcastable to
    ``x.shape[:-1]``) enables the start-up guards:
    :func:`flatlab.tracking.direction_guard` for the leader and
    :func:`flatlab.tracking.follower_frame_guard` for the followers (``guarded`` marks
    where the latter acted). With ``config.saturate_wheels`` a follower's ``omega``
    stops growing at ``(v_max - |v|) / b`` and its ``u_bar`` is held where the wheels
    are at their limit (``v_max = wheel_speed_max r`` of ``plant.params``), as the slot
    law's :func:`flatlab.tracking.endogenous_inputs` does.

    Raises ``ValueError`` on a plant other than the kinematic one.
    """

    #: The law's own states per robot, after the plant's (the followers' turn rate).
    n_states = 1

    def __init__(self, formation, plant: Plant, config: ControllerConfig) -> None:
        if plant.kind != "kinematic":
            raise ValueError(
                "bearing_frame = 'follower' with the complete law (omega a controller state) "
                "runs on the kinematic plant; use plant 'kinematic' or follower_frame_law = "
                "'frozen'"
            )
        self.config, self.model, self.params = config, plant.model, plant.params
        self.parent, self.rho0, self.rho1 = formation.parent, formation.rho0, formation.rho1
        self.dist, self.bear = np.nan_to_num(formation.distances), np.nan_to_num(formation.bearings)
        self.measured = formation.reference == "measured"
        self.levels = formation.levels[1:]

    def __call__(self, planned, theta_dd, x, extra=None, direction=None):
        from ..tracking import follower_frame_guard, follower_frame_inputs

        config, model, lim, par = self.config, self.model, self.params, self.parent
        rho0, rho1, dist, bear = self.rho0, self.rho1, self.dist, self.bear
        wmax = config.omega_max
        wdmax = _OMEGA_DOT_PER_OMEGA_MAX * wmax
        v_max = lim.wheel_speed_max * lim.r
        lead = planned[..., 0, :, :]
        shape = x.shape[:-1]
        refs = np.empty(shape + (2, 3))
        u, w, wd = np.empty(shape), np.empty(shape), np.zeros(shape)
        guarded, clipped = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool)
        inp, g, cl = tracking_inputs(x[..., 0, :4], lead, rho0[0], rho1[0], config, model, None,
                                     None if direction is None else direction[..., 0])
        refs[..., 0, :, :] = lead
        u[..., 0], w[..., 0], guarded[..., 0], clipped[..., 0] = inp[..., 0], inp[..., 1], g, cl
        for level in self.levels:
            p = par[level]
            if self.measured:  # the parent's flag: p, v e_theta, u e_theta + v w e_perp
                xp, up, wp = x[..., p, :], u[..., p], w[..., p]
                vp, cp, sp = xp[..., 3], np.cos(xp[..., 2]), np.sin(xp[..., 2])
                src = np.stack([np.stack([xp[..., 0], vp * cp, up * cp - vp * wp * sp], -1),
                                np.stack([xp[..., 1], vp * sp, up * sp + vp * wp * cp], -1)], -2)
            else:
                src = refs[..., p, :, :]
            om = x[..., level, 4]
            uu, raw, ref = follower_frame_inputs(src, x[..., level, :4], om, dist[level],
                                                 bear[level], rho0[level], rho1[level])
            if direction is not None and config.keep_direction:  # the start-up guard
                sig = np.broadcast_to(direction, shape)[..., level]
                uu, raw, guarded[..., level] = follower_frame_guard(
                    uu, raw, x[..., level, :4], om, dist[level], bear[level], sig, src[..., 1],
                    config)
            wdc = np.clip(raw, -wdmax, wdmax)
            hold = np.zeros(uu.shape, dtype=bool)
            if config.saturate_wheels:  # |v| + b |omega| <= v_max: both wheels within limits
                vf = x[..., level, 3]
                wlim = np.minimum(wmax, np.maximum(v_max - np.abs(vf), 0.0) / lim.b)
                hold = (np.abs(vf) + lim.b * np.abs(om) >= v_max) & (uu * vf > 0)
                uu = np.where(hold, 0.0, uu)
            else:
                wlim = wmax
            wdc = np.where((np.abs(om) >= wlim) & (om * wdc > 0), 0.0, wdc)  # |omega| <= max
            refs[..., level, :, :] = ref
            u[..., level], w[..., level], wd[..., level] = uu, om, wdc
            clipped[..., level] = (wdc != raw) | hold
        return refs, np.stack([u, w], -1), guarded, clipped, wd[..., None]

    def speed_limit(self, x: np.ndarray) -> np.ndarray:
        """``x`` with the wheels within their limit: the followers' ``v`` and ``omega`` (the
        law's state), the leader's ``v`` (its ``omega`` is an input)."""
        p = self.params
        x = np.array(x, dtype=float)
        x[..., 1:, :] = _clip_wheels(x[..., 1:, :], p)
        x[..., 0, 3] = np.clip(x[..., 0, 3], -p.wheel_speed_max * p.r, p.wheel_speed_max * p.r)
        return x


def formation_initial_state(formation, initial=None, n_states: int = 4) -> np.ndarray:
    """Initial states ``([batch,] robots, n_states)`` from poses or states.

    Robots without a given state start on their planned reference (heading at
    rest from the plan's direction of motion).

    Parameters
    ----------
    formation : flatlab.formation.Formation
    initial : array_like, shape ([batch,] robots, 3 | 4 | 5), optional
        Poses or full states in ``formation.names`` order.
    n_states : int
        4 (kinematic plant) or 5 (dynamic plant).

    Returns
    -------
    ndarray, shape ([batch,] robots, n_states)
    """
    from ..flatmaps import flat_to_state

    planned0 = formation.planned_references(np.array([formation.trajectory.t0]))[0]
    R = formation.n_robots
    s, u = flat_to_state(planned0)
    theta0 = np.array(
        [formation.trajectory.state(np.array([formation.trajectory.t0]))[0][0, 2]] * R
    )
    rest = np.abs(s[:, 3]) <= 1e-12
    s[:, 2] = np.where(rest, theta0, s[:, 2])
    base = np.concatenate([s, u[:, 1:]], axis=-1)[:, :n_states]
    if initial is None:
        return base
    init = np.asarray(initial, dtype=float)
    if init.ndim < 2 or init.shape[-2] != R or init.shape[-1] not in (3, 4, n_states):
        raise ValueError(
            f"initial must have shape ([batch,] {R}, 3) poses or ([batch,] {R}, {n_states}) "
            f"states in the order {formation.names}, got {init.shape}"
        )
    if not np.all(np.isfinite(init)):
        raise ValueError("initial must be finite")
    x0 = np.broadcast_to(base, init.shape[:-2] + base.shape).copy()
    x0[..., : init.shape[-1]] = init
    return x0
