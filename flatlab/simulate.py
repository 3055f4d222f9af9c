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
from dataclasses import dataclass, field

import numpy as np

from .models import dynamic_rhs, extended_rhs, inverse_dynamics, wheel_speeds
from .params import RobotParams, check_positive
from .tracking import ControllerConfig, FlatGains, tracking_inputs
from .trajectory import PolynomialTrajectory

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
    "simulate_formation",
    "simulate_open_loop",
    "formation_initial_state",
]

PLANTS = ("kinematic", "dynamic")
#: Default RK4 step, s; with error poles of typical gains (|p| < 10 rad/s) its
#: integration error is far below the tracking errors of interest.
DEFAULT_DT = 0.01
#: Default step for ``bearing_frame="follower"`` formations (see simulate_formation).
FOLLOWER_FRAME_DT = 0.002


def time_grid(duration: float, dt: float, t0: float = 0.0) -> np.ndarray:
    """Grid from ``t0`` to ``t0 + duration`` with step ``dt``.

    When ``duration`` is not a whole number of steps the last step is shorter.
    Raises ``ValueError`` unless ``duration > 0`` and ``0 < dt <= duration``.
    """
    T = check_positive("duration", duration)
    h = check_positive("dt", dt)
    if h > T:
        raise ValueError(f"dt must be in (0, duration] = (0, {T}], got {h}")
    n = int(np.ceil(T / h - 1e-9))
    t = t0 + h * np.arange(n + 1)
    t[-1] = t0 + T
    return t


def half_step_grid(t: np.ndarray) -> np.ndarray:
    """``[t0, (t0 + t1)/2, t1, ...]``: the times RK4 evaluates, shape ``(2 len(t) - 1,)``."""
    out = np.empty(2 * len(t) - 1)
    out[0::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


def rk4(f: Callable[[int, np.ndarray], np.ndarray], x0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Classical fixed-step Runge-Kutta 4 on an array state of any shape.

    Parameters
    ----------
    f : callable ``f(j, x) -> dx/dt``
        Right-hand side evaluated at half-step index ``j`` (time
        ``half_step_grid(t)[j]``): ``2k`` at ``t[k]``, ``2k + 1`` at the midpoint.
    x0 : ndarray, any shape
    t : ndarray, shape (n,)
        Increasing sample times.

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
        out[k + 1] = x
    if not np.all(np.isfinite(out[-1])):
        bad = int(np.argmax(~np.all(np.isfinite(out.reshape(len(t), -1)), axis=1)))
        raise FloatingPointError(f"simulation state became non-finite at step {bad}, t = {t[bad]}")
    return out


def rk4_step(f: Callable[[int, np.ndarray], np.ndarray], x: np.ndarray, h: float, j: int = 0):
    """One RK4 step of size ``h`` from half-step index ``j`` (see :func:`rk4`)."""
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
        return dynamic_rhs(x, self.torques(x, inputs), self.params)

    def torques(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Computed torques ``[tau_r, tau_l]`` (dynamic plant), clipped to ``torque_max``."""
        accel = np.stack(
            [inputs[..., 0], self.omega_bandwidth * (inputs[..., 1] - x[..., 4])], axis=-1
        )
        tau = inverse_dynamics(x, accel, self.model)
        return np.clip(tau, -self.params.torque_max, self.params.torque_max)


def closed_loop_rhs(plant: Plant, refs: np.ndarray, rho0, rho1, config: ControllerConfig):
    """RHS ``f(j, x)`` for :func:`rk4`: reference flags ``refs[j]`` tracked by the flat law.

    ``refs`` has shape ``(2 n - 1, ..., 2, 3)`` on the half-step grid.
    """
    model = plant.model

    def f(j: int, x: np.ndarray) -> np.ndarray:
        inputs, _, _ = tracking_inputs(x, refs[j], rho0, rho1, config, model)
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
    if isinstance(trajectories, PolynomialTrajectory):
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

    Returns
    -------
    TrackingResult
    """
    plant = Plant(plant) if isinstance(plant, str) else plant
    config = ControllerConfig() if config is None else config
    single = isinstance(trajectory, PolynomialTrajectory)
    trajs = [trajectory] if single else list(trajectory)
    glist = [gains] * len(trajs) if isinstance(gains, FlatGains) else list(gains)
    if len(glist) != len(trajs):
        raise ValueError(f"gains: expected {len(trajs)} (one per trajectory), got {len(glist)}")
    t0 = trajs[0].t0
    T = max(tr.tf for tr in trajs) - t0 if duration is None else duration
    t = time_grid(T, dt, t0)
    refs = _stack_references(trajectory if single else trajs, half_step_grid(t))
    rho0 = np.array([g.rho0 for g in glist])
    rho1 = np.array([g.rho1 for g in glist])
    if single:
        rho0, rho1 = rho0[0], rho1[0]
    x0 = _initial_state(trajs, initial, plant.n_states, t0, single)
    X = rk4(closed_loop_rhs(plant, refs, rho0, rho1, config), x0, t)
    return _record(plant, t, X, refs[0::2], rho0, rho1, config)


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


def _record(plant: Plant, t, X, refs, rho0, rho1, config) -> TrackingResult:
    inputs, guarded, clipped = tracking_inputs(X, refs, rho0, rho1, config, plant.model)
    v = X[..., 3]
    actual = np.stack([X[..., 0], X[..., 1]], -1)
    error = refs[..., 0] - actual
    omega = inputs[..., 1] if plant.kind == "kinematic" else X[..., 4]
    torques = plant.torques(X, inputs) if plant.kind == "dynamic" else None
    return TrackingResult(
        t=t,
        state=X,
        inputs=inputs,
        reference=refs,
        error=error,
        wheel_speeds=wheel_speeds(v, omega, plant.params),
        guarded=guarded,
        clipped=clipped,
        torques=torques,
    )


# --- formations -------------------------------------------------------------------------


@dataclass(frozen=True)
class FormationResult(TrackingResult):
    """A formation run: :class:`TrackingResult` plus formation errors.

    Robot axis ordered as ``names`` (leader first). Extra attributes:
    ``names``, ``parent`` (index of each robot's parent, -1 for the leader),
    ``distance_error`` and ``bearing_error`` (n, ..., robots): ``l - l_ref`` in m
    and ``wrap(phi - phi_ref)`` in rad, 0 for the leader.
    """

    names: tuple[str, ...] = ()
    parent: np.ndarray | None = None
    distance_error: np.ndarray | None = None
    bearing_error: np.ndarray | None = None


def formation_stage(formation, plant: Plant, config: ControllerConfig, rho0, rho1):
    """``stage(planned, theta_dd, x, extra=None) -> (refs, inputs, guarded, clipped)``.

    Evaluates the references level by level (a chain's links in order), each
    level as one vectorised operation over its robots.
    """
    from .jets import jet_sin_cos

    model = plant.model
    par = formation.parent
    dist = np.nan_to_num(formation.distances)
    bear = np.nan_to_num(formation.bearings)
    measured = formation.reference == "measured"
    own_frame = formation.bearing_frame == "follower"

    def stage(planned, theta_dd, x, extra=None):
        if measured or own_frame:  # written per level below: one copy per trial
            refs = np.broadcast_to(planned, x.shape[:-1] + planned.shape[-2:]).copy()
        else:
            refs = planned
        shape = x.shape[:-1]
        inputs = np.empty(shape + (2,))
        guarded = np.empty(shape, dtype=bool)
        clipped = np.empty(shape, dtype=bool)
        for k, level in enumerate(formation.levels):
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
            u, g, cl = tracking_inputs(
                x[..., level, :], refs[..., level, :, :], rho0[level], rho1[level], config, model,
                None if extra is None else extra[..., level, :],
            )
            inputs[..., level, :], guarded[..., level], clipped[..., level] = u, g, cl
        return refs, inputs, guarded, clipped

    return stage


def simulate_formation(
    formation,
    *,
    duration: float | None = None,
    dt: float | None = None,
    initial=None,
    plant: Plant | str = "kinematic",
    config: ControllerConfig | None = None,
) -> FormationResult:
    """Simulate a whole formation, optionally many trials at once.

    Parameters
    ----------
    formation : flatlab.formation.Formation
    duration : float, optional
        From the leader trajectory's ``t0``; default its duration.
    dt : float, optional
        RK4 step, s. Default 0.01; 0.002 with ``bearing_frame="follower"``,
        whose reference moves with the follower's own heading: that loop is
        stiff near ``v = v_floor`` and RK4 at 0.01 s lets on-slot followers
        drift by about 1 cm.
    initial : array_like, shape (robots, 3|4|5) or (batch, robots, 3|4|5), optional
        Initial poses (or full states) in :attr:`Formation.names` order.
        Default: every robot on its planned reference. A leading batch axis
        runs independent trials in the same integration.
    plant : Plant or {"kinematic", "dynamic"}
    config : ControllerConfig, optional

    Returns
    -------
    FormationResult
        Arrays shaped ``(n, [batch,] robots, ...)``.
    """
    plant = Plant(plant) if isinstance(plant, str) else plant
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    tr = formation.trajectory
    if dt is None:
        dt = FOLLOWER_FRAME_DT if formation.bearing_frame == "follower" else DEFAULT_DT
    t = time_grid(tr.duration if duration is None else duration, dt, tr.t0)
    th = half_step_grid(t)
    jets = formation.planned_jets(th, 3)
    planned = jets[..., :3]
    theta_dd = _planned_heading_accel(jets, formation.v_floor, th >= tr.tf)
    x0 = formation_initial_state(formation, initial, plant.n_states)
    nb = x0.ndim - 2  # batch dims
    planned = planned.reshape(planned.shape[:1] + (1,) * nb + planned.shape[1:])
    theta_dd = theta_dd.reshape(theta_dd.shape[:1] + (1,) * nb + theta_dd.shape[1:])
    rho0 = formation.rho0
    rho1 = formation.rho1
    stage = formation_stage(formation, plant, config, rho0, rho1)
    if formation.reference == "planned" and formation.bearing_frame == "leader":
        f = closed_loop_rhs(plant, planned, rho0, rho1, config)
    else:

        def f(j, x):
            return plant.rhs(x, stage(planned[j], theta_dd[j], x)[1])

    X = rk4(f, x0, t)
    refs, inputs, guarded, clipped = stage(planned[0::2], theta_dd[0::2], X)
    refs = np.broadcast_to(refs, X.shape[:-1] + refs.shape[-2:])  # one copy per trial
    derr, berr = formation.formation_errors(X)
    v = X[..., 3]
    omega = inputs[..., 1] if plant.kind == "kinematic" else X[..., 4]
    return FormationResult(
        t=t,
        state=X,
        inputs=inputs,
        reference=refs,
        error=refs[..., 0] - X[..., :2],
        wheel_speeds=wheel_speeds(v, omega, plant.params),
        guarded=guarded,
        clipped=clipped,
        torques=plant.torques(X, inputs) if plant.kind == "dynamic" else None,
        names=formation.names,
        parent=formation.parent,
        distance_error=derr,
        bearing_error=berr,
    )


def _planned_heading_accel(jets: np.ndarray, v_floor: float, stopping) -> np.ndarray:
    """theta'' of every robot's planned motion, shape (n, robots) (nan where unavailable)."""
    from .jets import heading_jet

    h = heading_jet(jets[..., 0, :], jets[..., 1, :], v_floor=v_floor, stopping=stopping[:, None])
    return np.nan_to_num(h[..., 2]) if h.shape[-1] > 2 else np.zeros(h.shape[:-1])


def formation_initial_state(formation, initial=None, n_states: int = 4) -> np.ndarray:
    """Initial states ``([batch,] robots, n_states)`` from poses or states.

    Robots without a given state start on their planned reference (heading at
    rest from the plan's direction of motion).
    """
    from .flatness import flat_to_state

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


# --- open loop ----------------------------------------------------------------------------


def simulate_open_loop(
    trajectories: PolynomialTrajectory | Sequence[PolynomialTrajectory],
    *,
    duration: float | None = None,
    dt: float = 0.01,
    initial=None,
    true_params: RobotParams | None = None,
    nominal: RobotParams | None = None,
    wheel_scale=(1.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Drive robots with the plan's feedforward wheel speeds only (no feedback).

    The wheel speeds are computed from each trajectory's ``(v, omega)`` with the
    ``nominal`` parameters; the robot then moves with the ``true_params`` and
    right/left wheel radii scaled by ``wheel_scale`` (array broadcastable to
    ``(..., robots, 2)``), starting from ``initial`` poses ``(..., robots, 3)``.
    This is the "open-loop response" of the paper's Figs. 3 and 6-8.

    Returns
    -------
    t : ndarray, shape (n,)
    poses : ndarray, shape (n, ..., robots, 3)
    """
    from .models import body_velocity, unicycle_rhs

    trajs = [trajectories] if isinstance(trajectories, PolynomialTrajectory) else trajectories
    nom = RobotParams() if nominal is None else nominal
    true = nom if true_params is None else true_params
    t0 = trajs[0].t0
    t = time_grid(max(tr.tf for tr in trajs) - t0 if duration is None else duration, dt, t0)
    th = half_step_grid(t)
    plan = [tr.state(th) for tr in trajs]
    wheels = np.stack([wheel_speeds(s[:, 3], u[:, 1], nom) for s, u in plan], axis=1)
    scale = np.asarray(wheel_scale, dtype=float)
    start = np.stack([s[0, :3] for s, _ in plan])
    x0 = start if initial is None else np.asarray(initial, dtype=float)
    if x0.shape[-2:] != (len(trajs), 3) or not np.all(np.isfinite(x0)):
        raise ValueError(f"initial must be finite poses of shape (..., {len(trajs)}, 3)")
    x0 = np.broadcast_to(x0, np.broadcast_shapes(x0.shape, scale.shape[:-1] + (1,))).copy()

    def f(j, x):
        v, omega = body_velocity(wheels[j] * scale, true)
        return unicycle_rhs(x, np.stack([v, omega], -1))

    return t, rk4(f, x0, t)
