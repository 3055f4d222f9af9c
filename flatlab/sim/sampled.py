"""Robustness studies: the dynamic plant under friction, model errors, noise, delay, saturation.

The paper closes with friction, modelling errors and perturbations as open
questions. This module simulates the torque-driven robot of
:func:`flatlab.models.dynamic_rhs` (true parameters, per robot and per trial)
while the flat controller works with its own nominal parameters, and runs
Monte Carlo sweeps over all of it as one vectorised batch per chunk.

Controller structure (sampled at ``dt``, zero-order hold)
---------------------------------------------------------
1. Measurements: pose ``(x, y, theta)`` plus Gaussian noise; ``v, omega`` from
   the wheel encoders (true wheel speeds) converted with the **nominal** ``r, b``.
2. Flat law (eq. 27) on the measured flat flag, optionally with integral action
   ``+ k_i int(e) dt`` (:class:`Integral`, with anti-windup), and the guarded
   endogenous transformation of :mod:`flatlab.tracking`: ``(u_bar, omega_cmd)``.
3. Actuation (``RobustSetup.actuation``):

   - ``"computed_torque"`` (default): inverse dynamics with the nominal
     parameters for ``dv/dt = u_bar`` and ``domega/dt = bandwidth (omega_cmd - omega)``.
     Exact when the model is right; friction it does not know becomes a
     disturbance.
   - ``"wheel_pi"``: the commanded ``v`` (integral of ``u_bar``) and
     ``omega_cmd`` become wheel-speed set points tracked by a PI loop per wheel
     — needs no model beyond ``r, b``, rejects constant friction in the loop.

4. Torques clipped to the true ``torque_max`` and applied after ``delay`` s.
5. Plant step: wheel friction by the implicit stick-slip update of
   :func:`flatlab.models.stick_slip_friction` (it opposes the wheel speeds at
   the end of the step, can at most stop a wheel and holds a wheel at rest
   while the driving torque stays below the Coulomb torque, however large the
   coefficients), RK4 of the frictionless dynamics under motor minus friction
   torque, and with ``saturate_wheels`` the wheel speeds capped at the true
   ``wheel_speed_max`` (the motor drivers' limit).

All randomness for trial ``i`` comes from ``numpy.random.default_rng([seed, i])``,
so a trial's numbers do not depend on how trials are chunked or where they run
(:func:`sampled_sweep` with a ``dask.distributed`` client gives the local result).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..formation import Formation
from ..models import (
    body_velocity,
    dynamic_rhs,
    friction_torque,
    inverse_dynamics,
    stick_slip_solve,
    stick_slip_terms,
    wheel_speeds,
)
from ..params import PERTURBABLE, RobotParams, check_finite, check_nonnegative, check_positive
from ..paths import guard_direction
from ..tracking import ControllerConfig, FlatGains
from .continuous import (
    FormationResult,
    Plant,
    formation_initial_state,
    formation_stage,
    rk4_step,
    time_grid,
)
from .estimation import Estimation, PoseEstimator
from .parts import TrackingLaw, register_plant
from .summary import ESTIMATION_METRICS, Samples, Summary, kept_formation

__all__ = [
    "ACTUATIONS",
    "DISTRIBUTIONS",
    "Uncertainty",
    "Integral",
    "RobustSetup",
    "RobustResult",
    "sampled_run",
    "DynamicPlant",
    "EncoderSensor",
    "ComputedTorque",
    "WheelSpeedPI",
    "SummaryRecorder",
    "MonteCarloResult",
    "sampled_sweep",
    "friction_disturbance",
    "steady_error",
]

ACTUATIONS = ("computed_torque", "wheel_pi")
DISTRIBUTIONS = ("uniform", "normal")


@dataclass(frozen=True)
class Uncertainty:
    """Relative errors of the true robot parameters, drawn per robot and trial.

    Each field is a spread in [0, 1): with ``distribution="uniform"`` the
    relative error is uniform in ``[-spread, spread]``, with ``"normal"`` it has
    standard deviation ``spread`` (clipped to +-3 sigma). ``r`` is applied to
    each wheel independently (right and left radii differ), the others per robot.

    Parameters
    ----------
    r, b, d, m, I, viscous, coulomb : float
        Spreads of the relative errors of wheel radius, half axle length,
        centre-of-mass offset, mass, yaw inertia, viscous and Coulomb friction:
        in [0, 1) for ``"uniform"``, in [0, 1/3) for ``"normal"``.
    distribution : {"uniform", "normal"}
        Distribution of each relative error.

    Raises
    ------
    ValueError
        If a spread is out of range or the distribution is unknown (the
        message names the field).
    """

    r: float = 0.0
    b: float = 0.0
    d: float = 0.0
    m: float = 0.0
    I: float = 0.0  # noqa: E741
    viscous: float = 0.0
    coulomb: float = 0.0
    distribution: str = "uniform"

    def __post_init__(self) -> None:
        # Normal draws are clipped at 3 sigma: a spread below 1/3 keeps every parameter > 0.
        hi = 1.0 if self.distribution == "uniform" else 1.0 / 3.0
        for name in PERTURBABLE:
            x = check_nonnegative(f"uncertainty.{name} (relative spread)", getattr(self, name))
            if x >= hi:
                raise ValueError(
                    f"uncertainty.{name} (relative spread) must be in [0, {hi:.4g}) for the "
                    f"{self.distribution} distribution, got {x}"
                )
            object.__setattr__(self, name, x)
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(
                f"uncertainty.distribution must be one of {DISTRIBUTIONS}, "
                f"got {self.distribution!r}"
            )

    @property
    def active(self) -> bool:
        return any(getattr(self, n) > 0 for n in PERTURBABLE)

    def sample(self, rng: np.random.Generator, robots: int) -> dict[str, np.ndarray]:
        """Relative errors for one trial: ``{name: (robots,)}``, ``r`` as ``(robots, 2)``."""
        out = {}
        for name in PERTURBABLE:
            spread = getattr(self, name)
            size = (robots, 2) if name == "r" else (robots,)
            if self.distribution == "uniform":
                out[name] = rng.uniform(-1.0, 1.0, size) * spread
            else:
                out[name] = np.clip(rng.standard_normal(size), -3, 3) * spread
        return out


@dataclass(frozen=True)
class Integral:
    """Integral action in flat space: ``delta += k_i int(F_d - F) dt`` per flat output.

    With the PD gains the error obeys ``e''' + rho1 e'' + rho0 e' + k_i e = 0``
    (Hurwitz iff all > 0 and ``rho1 rho0 > k_i``), so a constant acceleration
    disturbance leaves no steady error. Anti-windup: the integrator stops while
    the turn rate is clipped (``omega_max`` or wheel saturation) or the torques
    saturated at the previous step, and ``|int e| <= limit``. It keeps
    integrating while the ``1/v`` guard is on: a robot held at rest by friction
    is exactly the case it must resolve.

    Parameters
    ----------
    ki : tuple of 2 floats
        ``(k_i_x, k_i_y)``, 1/s^3, > 0.
    limit : float
        Clamp of each integrator state, m s, in (0, inf].
    """

    ki: tuple[float, float]
    limit: float = 2.0

    def __post_init__(self) -> None:
        ki = tuple(check_positive(f"integral.ki[{i}]", k) for i, k in enumerate(self.ki))
        if len(ki) != 2:
            raise ValueError(f"integral.ki must be 2 numbers (x, y), got {self.ki!r}")
        object.__setattr__(self, "ki", ki)
        object.__setattr__(self, "limit", check_positive("integral.limit", self.limit,
                                                         allow_inf=True))

    def check(self, gains: FlatGains, who: str = "") -> None:
        """Raise ``ValueError`` if the third-order error dynamics are not Hurwitz."""
        for i, g in enumerate((gains.x, gains.y)):
            if not g.rho1 * g.rho0 > self.ki[i]:
                raise ValueError(
                    f"{who}integral.ki[{i}] = {self.ki[i]} makes e''' + {g.rho1} e'' + "
                    f"{g.rho0} e' + ki e = 0 unstable: need ki < rho1 * rho0 = {g.rho1 * g.rho0}"
                )

    @staticmethod
    def from_poles(poles_x, poles_y, limit: float = 2.0) -> tuple[FlatGains, Integral]:
        """PD gains and integral gains placing three error poles per flat output.

        Uses ``control.place`` on the chain ``[int e, e, e']`` (``control.acker``
        for repeated poles): ``K = [k_i, rho0, rho1]``.
        """
        import control as ct

        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
        B = np.array([[0.0], [0.0], [1.0]])
        ks = []
        for poles in (poles_x, poles_y):
            p = np.asarray(poles, dtype=complex)
            if p.size != 3 or np.any(p.real >= 0):
                raise ValueError(f"need 3 poles in the open left half-plane, got {poles!r}")
            try:
                K = ct.place(A, B, p)
            except ValueError:
                K = ct.acker(A, B, p)
            ks.append(np.real(np.asarray(K)).ravel())
        gains = FlatGains.from_pairs(ks[0][1:], ks[1][1:])
        return gains, Integral((float(ks[0][0]), float(ks[1][0])), limit)


@dataclass(frozen=True)
class RobustSetup:
    """Everything a robustness run needs besides the trial count and seed.

    Parameters
    ----------
    formation : Formation
        The robots, their references and PD gains.
    nominal : RobotParams
        The controller's model (computed torque, encoder conversion).
    true : RobotParams, optional
        The real robot before per-trial errors (friction is set here); default
        ``nominal``.
    uncertainty : Uncertainty
        Relative errors of the true parameters, per robot and trial.
    pose_noise : (float, float, float)
        Standard deviation of the pose measurement noise, m, m, rad.
    delay : float
        Actuation delay, s (rounded to whole steps ``dt``).
    actuation : {"computed_torque", "wheel_pi"}
    omega_bandwidth : float
        Turn-rate loop of computed torque, rad/s.
    wheel_pi : (float, float)
        ``(kp, ki)`` of the wheel-speed PI loops, N m s/rad and N m/rad.
    integral : Integral, optional
        Integral action (the disturbance-rejecting variant); ``None`` is the
        paper's PD law.
    config : ControllerConfig
    dt : float
        Control period and RK4 step, s.
    duration : float, optional
        Default: the leader trajectory's duration.
    tolerance : (float, float)
        Formation kept when ``|distance error| <= tolerance[0]`` m and
        ``|bearing error| <= tolerance[1]`` rad at the final time.
    estimation : Estimation, optional
        Sensors (pose fixes, odometry, gyro) and an estimator whose output the law runs
        on instead of the pose plus ``pose_noise`` (:mod:`flatlab.sim.estimation`; then
        ``pose_noise`` must be zero); ``None``: :class:`EncoderSensor`.
    """

    formation: Formation
    nominal: RobotParams = field(default_factory=RobotParams)
    true: RobotParams | None = None
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    pose_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay: float = 0.0
    actuation: str = "computed_torque"
    omega_bandwidth: float = 20.0
    wheel_pi: tuple[float, float] = (0.5, 5.0)
    integral: Integral | None = None
    config: ControllerConfig = field(default_factory=ControllerConfig)
    dt: float = 0.01
    duration: float | None = None
    tolerance: tuple[float, float] = (0.01, 0.02)
    estimation: Estimation | None = None

    def __post_init__(self) -> None:
        if self.actuation not in ACTUATIONS:
            raise ValueError(f"actuation must be one of {ACTUATIONS}, got {self.actuation!r}")
        noise = tuple(check_nonnegative(f"pose_noise[{i}]", s)
                      for i, s in enumerate(self.pose_noise))
        if len(noise) != 3:
            raise ValueError(f"pose_noise must be 3 numbers (m, m, rad), got {self.pose_noise!r}")
        object.__setattr__(self, "pose_noise", noise)
        object.__setattr__(self, "delay", check_nonnegative("delay (s)", self.delay))
        if 0 < self.delay < self.dt / 2:
            raise ValueError(f"delay must be 0 or at least dt/2 = {self.dt / 2} s (whole control "
                             f"periods), got {self.delay}")
        check_positive("omega_bandwidth", self.omega_bandwidth)
        for i, k in enumerate(self.wheel_pi):
            check_nonnegative(f"wheel_pi[{i}]", k)
        check_positive("dt", self.dt)
        tol = tuple(check_positive(f"tolerance[{i}]", x) for i, x in enumerate(self.tolerance))
        object.__setattr__(self, "tolerance", tol)
        if self.integral is not None:
            for name, g in zip(self.formation.names, self.formation.gains, strict=True):
                self.integral.check(g, f"{name}: ")
        if self.estimation is not None:
            if not isinstance(self.estimation, Estimation):
                raise ValueError(f"estimation must be an Estimation or None, got "
                                 f"{self.estimation!r}")
            self.estimation.fix_every(self.dt)  # the fix rate within the control rate
            if any(noise):
                raise ValueError(f"pose_noise must be (0, 0, 0) when estimation is set (the "
                                 f"fixes' noise is estimation.fix_std), got {noise!r}")

    @property
    def true_params(self) -> RobotParams:
        return self.nominal if self.true is None else self.true

    @property
    def delay_steps(self) -> int:
        return int(round(self.delay / self.dt))


@dataclass(frozen=True, kw_only=True)
class RobustResult(FormationResult):
    """A sampled-data run of many trials: a :class:`~flatlab.simulate.FormationResult`
    with a trial axis, per-trial metrics and the friction history.

    The engine's one result type: arrays ``(n, trials, robots, ...)``. ``metrics`` keys:
    ``final/max/rms_tracking_error`` (m), ``final/max/rms_distance_error`` (m),
    ``final/max/rms_bearing_error`` (rad), ``max_wheel_speed`` (rad/s), ``effort``
    (integral of the squared torques, N^2 m^2 s), ``input_effort`` (integral of
    ``u_bar^2 + omega_cmd^2``), ``guard_time`` (s), ``kept_formation`` (bool); they are
    accumulated at every sample (:class:`SummaryRecorder`), also when the histories are
    not kept. Histories (``record=True``; otherwise ``None``): ``t (n,)``,
    ``state (n, trials, robots, 5)``, ``reference (n, trials, robots, 2, 3)``, ``error``,
    ``torques``, ``inputs`` (``u_bar``, ``omega_cmd``), ``wheel_speeds``
    ``(n, trials, robots, 2)``, ``distance_error``, ``bearing_error``, ``guarded``,
    ``clipped`` ``(n, trials, robots)``, and ``friction`` ``(n, trials, robots, 2)``: the
    wheel friction torque acting from sample ``k`` to ``k + 1`` (it opposes the wheel
    speeds at ``k + 1``).

    Attributes
    ----------
    names : tuple of str
        Robot names, leader first.
    trials : ndarray of int, shape (trials,)
        Indices of the trials run (trial ``i`` is seeded with ``[seed, i]``).
    metrics : dict of str to ndarray
        The per-trial metrics above, each ``(trials, robots)``.
    t, state, reference, error, torques, inputs, wheel_speeds : ndarray or None
        Histories, with the shapes above (``error``, ``torques``, ``inputs``:
        ``(n, trials, robots, 2)``); ``None`` unless recorded.
    distance_error, bearing_error, guarded, clipped : ndarray or None
        Histories ``(n, trials, robots)`` (m, rad, bool, bool); ``None``
        unless recorded.
    parent : ndarray of int or None
        Index of each robot's parent (-1 for the leader).
    friction : ndarray or None
        Wheel friction torques ``(n, trials, robots, 2)`` (N m) acting from sample
        ``k`` to ``k + 1``; ``None`` unless recorded.
    estimate : ndarray or None
        With ``RobustSetup.estimation``: the pose ``(n, trials, robots, 3)`` the law ran
        on; ``None`` unless recorded.
    nees : ndarray or None
        With an ``"ekf"`` estimation: the normalised estimation error squared of the
        pose ``(n, trials, robots)``; ``None`` unless recorded. With estimation the
        metrics have ``rms/max_estimation_error`` (m) too, and ``mean_nees`` for the
        filter (:meth:`flatlab.sim.estimation.PoseEstimator.metrics`).
    summary, dt
        As :class:`~flatlab.simulate.FormationResult` (set when thinned).
    extras : dict
        What the plant reports besides states, one entry per trial for each key
        (MuJoCo's ``"collisions"``); :meth:`trial` picks one.
    """

    trials: np.ndarray
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    friction: np.ndarray | None = None

    def trial(self, j: int, parent: np.ndarray) -> FormationResult:
        """Histories of the ``j``-th trial of this run as a :class:`FormationResult`.

        ``parent`` is :attr:`Formation.parent`. Needs ``record=True``.
        """
        if self.state is None:
            raise ValueError("this run was not recorded (record=False)")
        ref = self.reference[:, j]
        # with an estimator the run's summaries hold its metrics too, which the histories
        # alone cannot give: keep them (they are over every step, as summarize's)
        summary = ({k: v[j] for k, v in self.metrics.items() if k != "kept_formation"}
                   if "rms_estimation_error" in self.metrics else None)
        return FormationResult(
            summary=summary,
            extras={k: v[j] for k, v in self.extras.items()},
            t=self.t, state=self.state[:, j], inputs=self.inputs[:, j], reference=ref,
            error=ref[..., 0] - self.state[:, j, :, :2], wheel_speeds=self.wheel_speeds[:, j],
            guarded=self.guarded[:, j], clipped=self.clipped[:, j], torques=self.torques[:, j],
            names=self.names, parent=parent, distance_error=self.distance_error[:, j],
            bearing_error=self.bearing_error[:, j],
            estimate=None if self.estimate is None else self.estimate[:, j],
            nees=None if self.nees is None else self.nees[:, j],
        )


def _trial_draws(setup: RobustSetup, trials: np.ndarray, seed: int, n: int, robots: int):
    """Relative parameter errors and noise of each trial, from its own generator.

    With ``setup.estimation`` the trial's sensor noise follows from the same generator
    (:meth:`flatlab.sim.estimation.Estimation.draw`, stacked on a trial axis), else ``None``.
    """
    rel = {name: [] for name in PERTURBABLE}
    noise = np.zeros((n, len(trials), robots, 3)) if any(setup.pose_noise) else None
    est = setup.estimation
    sensed = []
    for j, i in enumerate(trials):
        rng = np.random.default_rng([int(seed), int(i)])
        draw = setup.uncertainty.sample(rng, robots)
        for name in PERTURBABLE:
            rel[name].append(draw[name])
        if noise is not None:
            noise[:, j] = rng.standard_normal((n, robots, 3)) * np.array(setup.pose_noise)
        if est is not None:
            sensed.append(est.draw(rng, n, robots, est.fix_every(setup.dt)))
    draws = None
    if est is not None:  # the trial axis after the time axis: (n, trials, robots, ...)
        draws = {k: np.stack([d[k] for d in sensed], axis=0 if k == "initial" else 1)
                 for k in sensed[0]}
    return {k: np.array(v) for k, v in rel.items()}, noise, draws


def sampled_run(
    setup: RobustSetup,
    trials: int | Sequence[int] = 1,
    *,
    seed: int = 0,
    initial=None,
    record: bool = True,
    law: TrackingLaw | None = None,
    plant: str = "dynamic",
    follower_law=None,
    tick=None,
    recorders=(),
) -> RobustResult:
    """The ``"sampled"`` backend's run: the arguments and result of
    :func:`flatlab.robust.simulate_robust`, its public entry (through
    :func:`flatlab.sim.loop.run`).

    Parameters
    ----------
    setup, trials, seed, initial, record, law, plant, follower_law, tick
        As :func:`flatlab.robust.simulate_robust`.
    recorders : sequence, optional
        More recorders fed each control period (:func:`flatlab.sim.loop.run`).

    Returns
    -------
    RobustResult
    """
    from .parts import lookup

    plant_class = lookup("plant", plant)
    fm = setup.formation
    idx = np.arange(trials) if isinstance(trials, int | np.integer) else np.asarray(trials)
    if idx.ndim != 1 or idx.size == 0:
        raise ValueError(f"trials must be a positive count or a list of indices, got {trials!r}")
    B, R, h = idx.size, fm.n_robots, setup.dt
    t = time_grid(fm.trajectory.duration if setup.duration is None else setup.duration, h,
                  fm.trajectory.t0)
    n = len(t)
    jets = fm.planned_jets(t, 3)
    planned = jets[..., :3][:, None]  # (n, 1, R, 2, 3): shared by all trials
    from .continuous import planned_heading_accel

    theta_dd = planned_heading_accel(jets, fm.heading_floor, t >= fm.trajectory.tf)[:, None]
    # the plan's driving sign, for the law's start-up guard (flatlab.tracking.direction_guard)
    sigma = guard_direction(fm.trajectory, t)[:, None, None]
    rel, noise, sensed = _trial_draws(setup, idx, seed, n, R)
    nominal = setup.nominal
    # Right and left wheels of one robot may differ in radius: keep both radii,
    # and their mean as the robot's r.
    true = setup.true_params.perturbed({k: v.mean(-1) if k == "r" else v
                                        for k, v in rel.items()}, (B, R))
    r_wheels = setup.true_params.r * (1.0 + rel["r"])  # (B, R, 2)
    stage = formation_stage(fm, Plant("dynamic", nominal), setup.config, fm.rho0, fm.rho1, law,
                            follower_law)
    x0 = np.broadcast_to(formation_initial_state(fm, initial, 5), (B, R, 5)).copy()
    body = plant_class.from_setup(setup, true, r_wheels)
    state = body.start(x0)
    sensor = EncoderSensor(nominal, noise)
    if setup.estimation is not None:  # the law runs on the estimate (flatlab.sim.estimation)
        sensor = PoseEstimator(setup.estimation, nominal, sensed, x0, t, h, record)
    if setup.actuation == "computed_torque":
        actuator = ComputedTorque(nominal, setup.omega_bandwidth)
    else:
        actuator = WheelSpeedPI(nominal, setup.wheel_pi, x0[..., 3], setup.config.saturate_wheels)

    integ = np.zeros((B, R, 2))
    ki = None if setup.integral is None else np.array(setup.integral.ki)
    nd = setup.delay_steps
    pending = [np.zeros((B, R, 2)) for _ in range(nd)]
    acc = SummaryRecorder(n, B, R, record, recorders)
    torque_saturated = np.zeros((B, R), dtype=bool)  # at the previous control step
    for k in range(n):
        if tick is not None and k % 64 == 0:
            tick(k / n)
        x = body.pose(state)
        true_wheels = body.wheel_rates(state)
        meas, wheels = sensor.measure(k, x, true_wheels)  # EncoderSensor: wheels is true_wheels
        extra = None if ki is None else ki * integ
        refs, inputs, guarded, clipped = stage(planned[k], theta_dd[k], meas, extra, sigma[k])
        if ki is not None:  # conditional integration + clamp (anti-windup)
            e = refs[..., 0] - meas[..., :2]
            hold = (clipped | torque_saturated)[..., None]
            integ = np.clip(integ + np.where(hold, 0.0, h * e), -setup.integral.limit,
                            setup.integral.limit)
        tau = actuator.torques(inputs, meas, wheels, h)
        limit = body.torque_limit
        torque_saturated = np.any(np.abs(tau) > limit, axis=-1)
        tau = np.clip(tau, -limit, limit)
        if nd:
            pending.append(tau)
            tau = pending.pop(0)
        derr, berr = fm.formation_errors(x)
        if k < n - 1:
            state, tau_f = body.step(state, tau, t[k + 1] - t[k])
        else:
            tau_f = np.zeros_like(tau)
        acc.add(k, t, x, refs, tau, derr, berr, true_wheels, guarded, inputs, clipped, tau_f)
    if not np.all(np.isfinite(body.pose(state))):
        raise FloatingPointError("robust simulation became non-finite; check gains and limits")
    res = acc.result(fm.names, idx, t, setup.tolerance, fm.parent)
    if setup.estimation is not None:
        res = replace(res, metrics=res.metrics | sensor.metrics(),
                      estimate=sensor.estimate if record else None,
                      nees=sensor.nees if record else None)
    extras = getattr(body, "extras", None)  # what the plant reports besides states, per trial
    return res if extras is None else replace(res, extras=extras())


class EncoderSensor:
    """The sampled loop's sensor: pose with additive noise, speeds from the wheel encoders.

    ``v, omega`` are the true wheel rates converted with the controller's **nominal**
    ``r, b`` (so a wrong wheel radius biases the measured speed, as on a real robot).

    Parameters
    ----------
    nominal : RobotParams
        The controller's model.
    noise : ndarray, shape (n, trials, robots, 3), optional
        The pose noise of every sample (drawn per trial, :func:`_trial_draws`).
    """

    def __init__(self, nominal: RobotParams, noise: np.ndarray | None = None) -> None:
        self.nominal, self.noise = nominal, noise

    def measure(self, k: int, pose: np.ndarray, wheels: np.ndarray):
        """``(meas, wheels)`` at sample ``k``.

        Parameters
        ----------
        k : int
            Sample index.
        pose : ndarray, shape (trials, robots, 5)
            True ``[x, y, theta, v, omega]``.
        wheels : ndarray, shape (trials, robots, 2)
            True wheel rates, rad/s.

        Returns
        -------
        meas : ndarray, shape (trials, robots, 5)
        wheels : ndarray, shape (trials, robots, 2)
            The encoders' reading (exact).
        """
        v_m, om_m = body_velocity(wheels, self.nominal)
        meas = np.concatenate([pose[..., :3], v_m[..., None], om_m[..., None]], axis=-1)
        if self.noise is not None:
            meas[..., :3] += self.noise[k]
        return meas, wheels


class ComputedTorque:
    """Actuator: nominal inverse dynamics for ``v' = u_bar``, ``omega' = w (omega_cmd - omega)``.

    Parameters
    ----------
    nominal : RobotParams
    omega_bandwidth : float
        ``w``, rad/s.
    """

    def __init__(self, nominal: RobotParams, omega_bandwidth: float) -> None:
        self.nominal, self.omega_bandwidth = nominal, omega_bandwidth

    def torques(self, inputs, meas, wheels, h):
        """Wheel torques ``(..., 2)`` for the law's ``[u_bar, omega_cmd]``.

        Parameters
        ----------
        inputs : ndarray, shape (..., 2)
        meas : ndarray, shape (..., 5)
        wheels : ndarray, shape (..., 2)
            Unused.
        h : float
            Unused.

        Returns
        -------
        ndarray, shape (..., 2)
        """
        accel = np.stack([inputs[..., 0],
                          self.omega_bandwidth * (inputs[..., 1] - meas[..., 4])], axis=-1)
        return inverse_dynamics(meas, accel, self.nominal)


class WheelSpeedPI:
    """Actuator: wheel-speed PI loops on the set points of ``v_cmd = int u_bar`` and ``omega_cmd``.

    Parameters
    ----------
    nominal : RobotParams
    gains : (float, float)
        ``(kp, ki)``, N m s/rad and N m/rad.
    v0 : ndarray, shape (trials, robots)
        The commanded speed's start value.
    saturate : bool
        Keep the set points within the wheels' limit.
    """

    def __init__(self, nominal: RobotParams, gains, v0, saturate: bool = False) -> None:
        self.nominal, self.gains, self.saturate = nominal, gains, saturate
        self.v_cmd = np.array(v0, dtype=float)
        self.state = np.zeros(self.v_cmd.shape + (2,))

    def torques(self, inputs, meas, wheels, h):
        """Wheel torques ``(..., 2)``; advances the loops' states by ``h``.

        Parameters
        ----------
        inputs : ndarray, shape (..., 2)
        meas : ndarray, shape (..., 5)
            Unused (the loops act on the encoders).
        wheels : ndarray, shape (..., 2)
            Measured wheel rates, rad/s.
        h : float
            Control period, s.

        Returns
        -------
        ndarray, shape (..., 2)
        """
        nom = self.nominal
        target = wheel_speeds(self.v_cmd, inputs[..., 1], nom)
        if self.saturate:  # set points within the wheels' limit
            target = np.clip(target, -nom.wheel_speed_max, nom.wheel_speed_max)
        err = target - wheels
        kp, kip = self.gains
        tau = kp * err + kip * self.state
        self.state = self.state + h * err
        self.v_cmd = self.v_cmd + h * inputs[..., 0]
        if self.saturate:
            v_lim = nom.wheel_speed_max * nom.r
            self.v_cmd = np.clip(self.v_cmd, -v_lim, v_lim)
        return tau


@register_plant("dynamic")
class DynamicPlant:
    """flatlab's torque-driven robot (eq. 16 with the d offset), per trial and robot.

    True parameters may differ per trial, robot and (radius) wheel. Each step: wheel
    friction by the implicit stick-slip update (:func:`flatlab.models.stick_slip_solve`),
    RK4 of the frictionless dynamics under motor minus friction torque, and with wheel
    saturation the wheel speeds capped at ``wheel_speed_max``.

    Parameters
    ----------
    true : RobotParams
        The real robots, fields broadcastable to ``(trials, robots)``.
    r_wheels : ndarray, shape (trials, robots, 2)
        Right and left wheel radii.
    saturate_wheels : bool
        Cap the wheel speeds (the motor drivers' limit).
    """

    def __init__(self, true: RobotParams, r_wheels: np.ndarray,
                 saturate_wheels: bool = False) -> None:
        self.true, self.r_wheels = true, r_wheels
        self.equal_wheels = not np.any(r_wheels[..., 0] != r_wheels[..., 1])
        # Friction acts through the implicit stick-slip update of step(), so the smooth
        # right-hand side integrated by RK4 carries no friction of its own.
        self.smooth = replace(true, viscous=np.zeros_like(true.viscous),
                              coulomb=np.zeros_like(true.coulomb))
        self.has_friction = bool(np.any(true.viscous > 0) or np.any(true.coulomb > 0))
        self.w_limit = true.wheel_speed_max[..., None] if saturate_wheels else None
        self._friction_terms = {}

    @classmethod
    def from_setup(cls, setup: RobustSetup, true: RobotParams, r_wheels: np.ndarray):
        """The plant of a robustness setup with the trials' true parameters.

        Parameters
        ----------
        setup : RobustSetup
        true : RobotParams
            Fields broadcastable to ``(trials, robots)``.
        r_wheels : ndarray, shape (trials, robots, 2)

        Returns
        -------
        DynamicPlant
        """
        return cls(true, r_wheels, setup.config.saturate_wheels)

    # start, pose and wheel_rates as :class:`flatlab.sim.parts.SampledPlant` documents them:
    # the state is the array ``(trials, robots, 5)`` of true ``[x, y, theta, v, omega]``.

    def start(self, x0):
        """A float copy of the start states ``x0`` ``(trials, robots, 5)``: the state."""
        return np.array(x0, dtype=float)

    def pose(self, state):
        """``state`` itself (it is the true ``[x, y, theta, v, omega]``)."""
        return state

    def wheel_rates(self, state):
        """True wheel rates ``(trials, robots, 2)``, rad/s, of the state's robots."""
        return _wheel_rates(state, self.true, self.r_wheels)

    @property
    def torque_limit(self) -> np.ndarray:
        """``torque_max`` of every robot, shape broadcastable to ``(trials, robots, 2)``."""
        return np.asarray(self.true.torque_max, dtype=float)[..., None]

    def _rhs(self, tau):
        def f(_j, s):
            if self.equal_wheels:
                return dynamic_rhs(s, tau, self.smooth)
            return _dynamic_rhs_wheels(s, tau, self.smooth, self.r_wheels)

        return f

    def step(self, state, tau, h):
        """One step: friction (implicit), RK4 of the rest, the speed limit.

        Parameters
        ----------
        state : ndarray, shape (trials, robots, 5)
        tau : ndarray, shape (trials, robots, 2)
            Motor torques held over the step, N m.
        h : float
            Step, s.

        Returns
        -------
        state : ndarray, shape (trials, robots, 5)
        tau_f : ndarray, shape (trials, robots, 2)
            Wheel friction torques that acted, N m.
        """
        true, r_wheels, x = self.true, self.r_wheels, state
        tau_f = np.zeros_like(tau)
        if self.has_friction:
            # Wheel speeds the step would end with without friction (explicit predictor).
            a = self._rhs(tau)(0, x)[..., 3:]
            ahead = x.copy()
            ahead[..., 3:] += h * a
            if h not in self._friction_terms:  # constant over the run for a fixed step
                self._friction_terms[h] = stick_slip_terms(x.shape[:-1] + (2,), h, true,
                                                           r_wheels)
            tau_f, _, stuck = stick_slip_solve(_wheel_rates(ahead, true, r_wheels),
                                               self._friction_terms[h])
        x = rk4_step(self._rhs(tau - tau_f), x, h)
        if self.has_friction or self.w_limit is not None:
            wheels = _wheel_rates(x, true, r_wheels)
            if self.has_friction:
                # A wheel held by static friction ends at rest, and friction cannot turn a
                # wheel round: what the predictor missed of the nonlinear terms is removed.
                stop = stuck | (tau_f * wheels < 0) & (np.abs(tau_f) > 0)
                wheels = np.where(stop, 0.0, wheels)
            if self.w_limit is not None:  # the motor drivers cap the wheel speed
                wheels = np.clip(wheels, -self.w_limit, self.w_limit)
            rolled = r_wheels * wheels  # ground speed of each wheel
            x[..., 3] = 0.5 * (rolled[..., 0] + rolled[..., 1])
            x[..., 4] = (rolled[..., 0] - rolled[..., 1]) / (2.0 * true.b)
        return x, tau_f


def _wheel_rates(x, true, r_wheels):
    """True wheel angular rates for unequal right/left radii, shape (..., 2)."""
    v, omega = x[..., 3], x[..., 4]
    return np.stack([v + true.b * omega, v - true.b * omega], -1) / r_wheels


def _dynamic_rhs_wheels(s, tau, true, r_wheels):
    """dynamic_rhs with separate right/left wheel radii (radius errors per wheel)."""
    # Wheel forces F = tau / r_wheel: replace the common-radius terms.
    theta, v, omega = s[..., 2], s[..., 3], s[..., 4]
    wheels = _wheel_rates(s, true, r_wheels)
    force = (tau - friction_torque(wheels, true)) / r_wheels
    vdot = true.d * omega**2 + (force[..., 0] + force[..., 1]) / true.m
    wdot = (true.b * (force[..., 0] - force[..., 1]) - true.m * true.d * v * omega) / (
        true.yaw_inertia_axle
    )
    return np.stack([v * np.cos(theta), v * np.sin(theta), omega, vdot, wdot], axis=-1)


class SummaryRecorder:
    """The sampled loop's recorder: a :class:`flatlab.sim.summary.Summary` and the caller's
    recorders fed one :class:`~flatlab.sim.summary.Samples` at every sample, and the
    histories if asked.

    Parameters
    ----------
    n : int
        Samples.
    B, R : int
        Trials and robots.
    record : bool
        Keep the full histories too.
    recorders : sequence, optional
        More recorders (``record(samples)``, :class:`flatlab.sim.parts.Recorder`).
    """

    def __init__(self, n, B, R, record, recorders=()):
        self.n, self.record = n, record
        self.summary = Summary((B, R))
        self.recorders = (self.summary, *recorders)
        if record:
            shapes = {"state": (5,), "reference": (2, 3), "torques": (2,), "inputs": (2,),
                      "friction": (2,),
                      "wheel_speeds": (2,), "distance_error": (), "bearing_error": (),
                      "guarded": (), "clipped": ()}
            self.hist = {key: np.empty((n, B, R) + shape, dtype=bool if key in
                                       ("guarded", "clipped") else float)
                         for key, shape in shapes.items()}

    def add(self, k, t, x, refs, tau, derr, berr, wheels, guarded, inputs, clipped, tau_f):
        """Take sample ``k``.

        Parameters
        ----------
        k : int
            Sample index.
        t : ndarray, shape (n,)
        x : ndarray, shape (trials, robots, 5)
            True states.
        refs : ndarray, shape (trials, robots, 2, 3)
        tau : ndarray, shape (trials, robots, 2)
            Applied motor torques.
        derr, berr : ndarray, shape (trials, robots)
            Formation distance and bearing errors.
        wheels : ndarray, shape (trials, robots, 2)
        guarded, clipped : ndarray of bool, shape (trials, robots)
        inputs : ndarray, shape (trials, robots, 2)
            The law's ``[u_bar, omega_cmd]``.
        tau_f : ndarray, shape (trials, robots, 2)
            Friction torques from ``k`` to ``k + 1``.
        """
        h = (t[k + 1] - t[k]) if k < self.n - 1 else 0.0
        one = np.newaxis
        samples = Samples(t=t[k:k + 1], h=np.array([h]), state=x[one], reference=refs[one],
                          error=(refs[..., 0] - x[..., :2])[one], inputs=inputs[one],
                          wheel_speeds=wheels[one], guarded=guarded[one],
                          distance_error=derr[one], bearing_error=berr[one], torques=tau[one])
        for rec in self.recorders:
            rec.record(samples)
        if self.record:
            for key, val in (("state", x), ("reference", refs), ("torques", tau),
                             ("distance_error", derr), ("bearing_error", berr),
                             ("inputs", inputs), ("wheel_speeds", wheels),
                             ("guarded", guarded), ("clipped", clipped), ("friction", tau_f)):
                self.hist[key][k] = val

    def result(self, names, idx, t, tolerance, parent=None) -> RobustResult:
        """The run's :class:`RobustResult`.

        Parameters
        ----------
        names : sequence of str
        idx : ndarray of int
            Trial indices.
        t : ndarray, shape (n,)
        tolerance : (float, float)
            Distance (m) and bearing (rad) tolerance of ``kept_formation``.
        parent : ndarray of int, optional
            Each robot's parent (:attr:`Formation.parent`).

        Returns
        -------
        RobustResult
        """
        m = self.summary.metrics()
        m["kept_formation"] = kept_formation(m, tolerance)
        base = dict.fromkeys(("state", "inputs", "reference", "error", "wheel_speeds",
                              "guarded", "clipped"))
        if self.record:
            hist = dict(self.hist)
            hist["error"] = hist["reference"][..., 0] - hist["state"][..., :2]
        else:
            hist = {}
        return RobustResult(names=tuple(names), trials=idx, metrics=m, parent=parent,
                            t=t if self.record else None, **(base | hist))


@dataclass(frozen=True)
class MonteCarloResult:
    """Per-trial metrics of a sweep, ``metrics[name]`` shaped (trials, robots).

    Attributes
    ----------
    names : tuple of str
        Robot names, leader first.
    seed : int
        The sweep seed (trial ``i`` draws from ``default_rng([seed, i])``).
    metrics : dict of str to ndarray
        The metrics of :class:`RobustResult`, concatenated over the chunks, each
        ``(trials, robots)``.
    """

    names: tuple[str, ...]
    seed: int
    metrics: dict[str, np.ndarray]

    @property
    def trials(self) -> int:
        return next(iter(self.metrics.values())).shape[0]

    def percentiles(self, name: str, q=(50, 95, 100)) -> np.ndarray:
        """Percentiles over trials, shape (len(q), robots); 100 is the maximum."""
        return np.percentile(self.metrics[name], q, axis=0)

    def fraction_kept(self) -> float:
        """Fraction of trials in which every follower ends within the tolerance."""
        return float(np.mean(np.all(self.metrics["kept_formation"][:, 1:], axis=1)))

    def to_json(self) -> dict:
        """The ``"monte_carlo"`` object of ``flatlab simulate --json``."""
        keys = ("final_tracking_error", "max_tracking_error", "final_distance_error",
                "max_distance_error", "final_bearing_error", "max_bearing_error",
                "max_wheel_speed") + tuple(k for k in ESTIMATION_METRICS if k in self.metrics)
        robots = []
        for i, name in enumerate(self.names):
            row = {"name": name}
            for key in keys:
                if "distance" in key or "bearing" in key:
                    if i == 0:
                        continue
                p = self.percentiles(key, (0, 50, 95, 100))[:, i]
                row[key] = {"min": float(p[0]), "p50": float(p[1]), "p95": float(p[2]),
                            "max": float(p[3])}
            robots.append(row)
        return {"trials": self.trials, "seed": self.seed,
                "fraction_kept_formation": self.fraction_kept(), "robots": robots}


def _chunk_metrics(setup: RobustSetup, trials: np.ndarray, seed: int, initial=None, law=None,
                   follower_law=None, plant: str = "dynamic", tick=None):
    return sampled_run(setup, trials, seed=seed, initial=initial, record=False, law=law,
                           follower_law=follower_law, plant=plant, tick=tick).metrics


def sampled_sweep(
    setup: RobustSetup,
    trials: int,
    *,
    seed: int = 0,
    chunk_size: int = 500,
    initial=None,
    client=None,
    law=None,
    follower_law=None,
    plant: str = "dynamic",
    progress=None,
) -> MonteCarloResult:
    """The sweep of :func:`flatlab.sim.loop.sweep`: the arguments and result of
    :func:`flatlab.robust.monte_carlo`, its public entry.

    The chunks run one after the other here, or as one task each on a Dask ``client``
    (a worker lost mid-sweep has its chunks recomputed on the others; a trial's draws
    depend only on ``(seed, trial)``, so the result does not change).

    Parameters
    ----------
    setup, trials, seed, chunk_size, initial, client, law, follower_law, plant, progress
        As :func:`flatlab.robust.monte_carlo`.

    Returns
    -------
    MonteCarloResult
    """
    if isinstance(trials, bool) or not isinstance(trials, int | np.integer) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    check_finite("seed", seed)
    chunks = [np.arange(s, min(s + chunk_size, trials)) for s in range(0, trials, chunk_size)]
    tell = progress or (lambda done, total: None)
    if client is None:
        parts, done = [], 0
        for c in chunks:
            size = len(c)

            def tick(fraction, done=done, size=size):
                tell(done + int(fraction * size), trials)

            parts.append(_chunk_metrics(setup, c, seed, initial, law, follower_law, plant,
                                        tick if progress is not None else None))
            done += len(c)
            tell(done, trials)
    else:
        from distributed import as_completed

        n = len(chunks)
        futures = client.map(_chunk_metrics, [setup] * n, chunks, [seed] * n, [initial] * n,
                             [law] * n, [follower_law] * n, [plant] * n, pure=False)
        size, done = {f.key: len(c) for f, c in zip(futures, chunks, strict=True)}, 0
        for f in as_completed(futures):
            done += size[f.key]
            tell(done, trials)
        parts = client.gather(futures)
    metrics = {k: np.concatenate([p[k] for p in parts], axis=0) for k in parts[0]}
    return MonteCarloResult(setup.formation.names, int(seed), metrics)


def friction_disturbance(params: RobotParams, speed: float) -> float:
    """Deceleration (m/s^2) that uncompensated wheel friction causes at a steady ``speed``.

    Both wheels turn at ``speed / r``; each resists with
    :func:`flatlab.models.friction_torque`, i.e. a force ``tau_f / r`` at the
    ground: ``w = 2 tau_f / (r m)``.

    Parameters
    ----------
    params : RobotParams
        The true robot (``r``, ``m`` and the friction parameters).
    speed : float
        Forward speed, m/s.

    Returns
    -------
    float
        ``w``, m/s^2, of the sign of ``speed``.
    """
    tau_f = float(friction_torque(np.array([speed / params.r]), params)[0])
    return 2.0 * tau_f / (params.r * params.m)


def steady_error(disturbance: float, rho0: float) -> float:
    """Steady flat-space error of the PD law under a constant acceleration disturbance.

    From ``e'' + rho1 e' + rho0 e = w``: ``e_ss = w / rho0`` (m). Integral action
    makes it zero.

    Parameters
    ----------
    disturbance : float
        Constant acceleration disturbance ``w``, m/s^2
        (e.g. :func:`friction_disturbance`).
    rho0 : float
        Proportional gain of the error dynamics, 1/s^2, > 0.

    Returns
    -------
    float
        ``w / rho0``, m.

    Raises
    ------
    ValueError
        If ``rho0`` is not positive.
    """
    return float(disturbance) / check_positive("rho0", rho0)

