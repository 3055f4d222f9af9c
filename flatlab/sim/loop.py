"""The closed loop every simulation runs: a frozen :class:`Setup`, :func:`run`, its backends.

A :class:`Setup` holds what a run is made of (the formation, the plant and its schedule,
the laws, the controller settings, the step and duration, the sampled loop's sensor,
actuator and delay); :func:`run` advances it and returns one
:class:`~flatlab.simulate.FormationResult`; :func:`sweep` repeats it over perturbed trials.
How the steps are advanced is a backend's business:

============== =========================================================================
``fused``      the fused RK4 kernel (numpy, or numba when installed) of the kinematic
               plant with planned references and the flatness law; records only every
               ``every``-th sample of long runs and streams the summaries
``continuous`` RK4 with the law inside every stage (any law, measured references, the
               follower frame, the continuous dynamic plant)
``sampled``    sensor -> law -> actuator -> plant once per control period, torques held
               (any registered sampled plant: ``"dynamic"``, ``"mujoco"``, a user's own)
============== =========================================================================

``backend="auto"`` takes the first that :meth:`~Backend.supports` the setup; whether the
fused kernel applies is decided by one predicate, :func:`flatlab.sim.fused.fusable`, which
the memory estimate (:func:`flatlab.limits.streams`) asks too. Whatever the backend, the
summaries are those of :mod:`flatlab.sim.summary` over every step, and ``every`` changes only
which samples are kept.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..formation import Formation
from ..params import RobotParams
from ..paths import guard_direction
from ..tracking import ControllerConfig
from .continuous import (
    DEFAULT_DT,
    Plant,
    formation_initial_state,
    formation_result,
    half_step_grid,
    integrate_formation,
    record_formation,
    time_grid,
)
from .fused import (
    bearing_from_pseudo,
    default_law,
    fusable,
    fused_references,
    kernel_backend,
    numba_run,
    recorded_indices,
    recorded_law,
    thin_result,
    threads_for,
)
from .parts import lookup
from .sampled import MonteCarloResult, RobustSetup, sampled_run, sampled_sweep
from .summary import Samples
from .summary import record as record_blocks

__all__ = [
    "SCHEDULES",
    "Setup",
    "Backend",
    "FusedBackend",
    "ContinuousBackend",
    "SampledBackend",
    "BACKENDS",
    "backend_for",
    "run",
    "sweep",
    "simulate_formation_streamed",
]

#: How the law meets the plant: inside every RK4 stage, or once per control period.
SCHEDULES = ("continuous", "sampled")
#: Plants of the continuous schedule (:class:`flatlab.simulate.Plant`).
CONTINUOUS_PLANTS = ("kinematic", "dynamic")


@dataclass(frozen=True)
class Setup:
    """Everything one closed-loop run is made of (the loop's constant description).

    Parameters
    ----------
    formation : Formation
        The robots, their plans, slots and gains.
    plant : str or flatlab.simulate.Plant
        ``"kinematic"`` (default), ``"dynamic"``, ``"mujoco"`` or another sampled plant
        (registered, an entry point of ``flatlab.plants`` or ``"package.module:Class"``:
        :func:`flatlab.sim.parts.lookup`). On the continuous schedule a
        :class:`~flatlab.simulate.Plant` (with its own nominal model and turn-rate
        bandwidth) may be given instead: it becomes :attr:`continuous_plant`, and
        ``plant`` and ``robot`` its kind and parameters.
    schedule : {"continuous", "sampled"}, optional
        Default ``"continuous"`` on the kinematic plant, ``"sampled"`` on the others
        (as scenario files run them); ``"continuous"`` on ``"dynamic"`` integrates the
        dynamic model with the law inside every stage (:class:`flatlab.simulate.Plant`).
    robot : RobotParams
        The robots' parameters on the continuous schedule (the sampled one takes its
        nominal and true robots from ``sampled``).
    config : ControllerConfig, optional
        Default ``ControllerConfig(v_floor=formation.v_floor)``; on the sampled schedule
        ``sampled.config``.
    law : flatlab.sim.parts.TrackingLaw, optional
        Every robot's tracking law; default the flatness law with the formation's gains.
    follower_law : callable, optional
        The followers' formation law (e.g. :class:`flatlab.laws.DesaiLaw`); default slots.
    dt : float, optional
        Step (continuous) or control period (sampled), s; on the sampled schedule
        ``sampled.dt``.
    duration : float, optional
        Default the plan's duration; on the sampled schedule ``sampled.duration``.
    sampled : flatlab.robust.RobustSetup, optional
        The sampled loop's parts: nominal and true robots, uncertainty, pose noise, delay,
        actuation, integral action (a :class:`flatlab.sim.mujoco.MujocoSetup` for
        MuJoCo). Default: ideal parts with ``robot``, ``config``, ``dt`` and ``duration``.
    seed : int
        Seed of the sampled loop's draws; a single run is trial 0 of it, as in
        :func:`sweep`.
    continuous_plant : flatlab.simulate.Plant, optional
        The continuous schedule's plant; default ``Plant(plant, robot)``.

    Raises
    ------
    ValueError
        For an unknown plant or schedule, or a plant the schedule cannot run.
    """

    formation: Formation
    plant: str = "kinematic"
    schedule: str | None = None
    robot: RobotParams = field(default_factory=RobotParams)
    config: ControllerConfig | None = None
    law: Any = None
    follower_law: Any = None
    dt: float | None = None
    duration: float | None = None
    sampled: RobustSetup | None = None
    seed: int = 0
    continuous_plant: Plant | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if isinstance(self.plant, Plant):
            set_(self, "continuous_plant", self.plant)
            set_(self, "robot", self.plant.params)
            set_(self, "plant", self.plant.kind)
        schedule = self.schedule
        if schedule is None:
            continuous = self.plant == "kinematic" or self.continuous_plant is not None
            schedule = "continuous" if continuous else "sampled"
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
        if schedule == "sampled" and self.continuous_plant is not None:
            raise ValueError("plant: a Plant object runs on the continuous schedule; the "
                             "sampled one takes the plant's name and its parts in sampled")
        set_(self, "schedule", schedule)
        if schedule == "continuous":
            if self.plant not in CONTINUOUS_PLANTS:
                raise ValueError(f"plant: the continuous schedule runs {CONTINUOUS_PLANTS}, "
                                 f"got {self.plant!r}")
            if self.config is None:
                set_(self, "config", ControllerConfig(v_floor=self.formation.v_floor))
            if self.continuous_plant is None:
                set_(self, "continuous_plant", Plant(self.plant, self.robot))
            return
        lookup("plant", self.plant)  # a registered plant, or a plug-in loaded now
        sampled = self.sampled
        if sampled is None:
            config = (ControllerConfig(v_floor=self.formation.v_floor) if self.config is None
                      else self.config)
            sampled = RobustSetup(self.formation, nominal=self.robot, config=config,
                                  dt=DEFAULT_DT if self.dt is None else self.dt,
                                  duration=self.duration)
        for key in ("config", "dt", "duration"):  # the sampled parts hold these: no silent override
            given, held = getattr(self, key), getattr(sampled, key)
            if given is not None and given != held:
                raise ValueError(f"{key}: {given!r} differs from sampled.{key} = {held!r}; on the "
                                 "sampled schedule give it in sampled (a RobustSetup) only")
        set_(self, "sampled", sampled)
        set_(self, "config", sampled.config)
        set_(self, "dt", sampled.dt)
        set_(self, "duration", sampled.duration)

    @property
    def fusable(self) -> bool:
        """Whether the fused kernel runs this setup (:func:`flatlab.sim.fused.fusable`)."""
        fm = self.formation
        return self.schedule == "continuous" and fusable(
            plant=self.plant, reference=fm.reference, bearing_frame=fm.bearing_frame,
            saturate_wheels=self.config.saturate_wheels,
            default=default_law(self.law, self.follower_law, fm.rho0, fm.rho1, self.config))


class Backend(Protocol):
    """How a block of steps is advanced: a name, :meth:`supports` and :meth:`run`."""

    name: str

    def supports(self, setup: Setup) -> bool:
        """Whether this backend can run ``setup``."""

    def run(self, setup: Setup, initial, trials, every: int, record: bool, tick=None,
            recorders=()):
        """The run (see :func:`run` for the arguments)."""


class FusedBackend:
    """The fused RK4 kernel (numpy, or numba): the kinematic plant under the flatness law."""

    name = "fused"

    def supports(self, setup: Setup) -> bool:
        """:attr:`Setup.fusable`."""
        return setup.fusable

    def run(self, setup: Setup, initial, trials, every: int, record: bool, tick=None,
            recorders=()):
        """The run of ``setup`` (the arguments of :func:`run`)."""
        one = initial is None or np.ndim(initial) == 2
        if every > 1 and one and not recorders:  # summaries streamed, every `every`-th kept
            return simulate_formation_streamed(
                setup.formation, duration=setup.duration, dt=setup.dt, initial=initial,
                plant=setup.continuous_plant, config=setup.config, every=every)
        return _integrated(setup, initial, every, recorders, fuse=True)


class ContinuousBackend:
    """RK4 with the law evaluated inside every stage: any law, any reference, both frames."""

    name = "continuous"

    def supports(self, setup: Setup) -> bool:
        """Whether the setup is on the continuous schedule."""
        return setup.schedule == "continuous"

    def run(self, setup: Setup, initial, trials, every: int, record: bool, tick=None,
            recorders=()):
        """The run of ``setup`` (the arguments of :func:`run`)."""
        return _integrated(setup, initial, every, recorders, fuse=False)


def _integrated(setup: Setup, initial, every: int, recorders, fuse: bool):
    """:func:`~flatlab.sim.continuous.integrate_formation` of ``setup``, recorded and thinned."""
    res = integrate_formation(
        setup.formation, duration=setup.duration, dt=setup.dt, initial=initial,
        plant=setup.continuous_plant, config=setup.config, law=setup.law,
        follower_law=setup.follower_law, fuse=fuse)
    record_blocks(res, recorders)
    return thin_result(res, every)


class SampledBackend:
    """Sensor, law, actuator and plant once per control period (any sampled plant)."""

    name = "sampled"

    def supports(self, setup: Setup) -> bool:
        """Whether the setup is on the sampled schedule."""
        return setup.schedule == "sampled"

    def run(self, setup: Setup, initial, trials, every: int, record: bool, tick=None,
            recorders=()):
        """The run of ``setup`` (the arguments of :func:`run`)."""
        if trials is None:  # one run: its recorders see its arrays, without a trial axis
            recorders = tuple(OneTrial(r) for r in recorders)
        res = sampled_run(
            setup.sampled, [0] if trials is None else trials, seed=setup.seed,
            initial=initial, record=record, law=setup.law, plant=setup.plant,
            follower_law=setup.follower_law, tick=tick, recorders=recorders)
        if trials is None and record:
            res = res.trial(0, setup.formation.parent)
        return thin_result(res, every)


class OneTrial:
    """A recorder fed the only trial of a batch of one: ``samples`` without the trial axis."""

    def __init__(self, recorder) -> None:
        self.recorder = recorder

    def record(self, samples: Samples) -> None:
        """Pass ``samples[:, 0]`` (every array but the times) on."""
        self.recorder.record(dataclasses.replace(samples, **{
            f.name: getattr(samples, f.name)[:, 0] for f in dataclasses.fields(samples)
            if f.name not in ("t", "h") and getattr(samples, f.name) is not None}))


#: The backends in the order ``backend="auto"`` tries them.
BACKENDS: tuple[Backend, ...] = (FusedBackend(), ContinuousBackend(), SampledBackend())


def backend_for(setup: Setup, backend: str = "auto") -> Backend:
    """The backend that runs ``setup``: the first that supports it, or the one named.

    Parameters
    ----------
    setup : Setup
    backend : str
        ``"auto"`` or one of the names of :data:`BACKENDS`.

    Returns
    -------
    Backend

    Raises
    ------
    ValueError
        For an unknown name, or a backend that does not support the setup.
    """
    names = tuple(b.name for b in BACKENDS)
    if backend == "auto":
        return next(b for b in BACKENDS if b.supports(setup))
    if backend not in names:
        raise ValueError(f"backend must be 'auto' or one of {names}, got {backend!r}")
    chosen = BACKENDS[names.index(backend)]
    if not chosen.supports(setup):
        raise ValueError(f"backend {backend!r} cannot run this setup (plant {setup.plant!r}, "
                         f"schedule {setup.schedule!r}, law {type(setup.law).__name__})")
    return chosen


def run(setup: Setup, *, initial=None, trials=None, every: int = 1, record: bool = True,
        backend: str = "auto", tick=None, recorders=()):
    """Run the closed loop of ``setup``: the one entry of every simulation.

    Parameters
    ----------
    setup : Setup
    initial : array_like, shape ([trials,] robots, 3|4|5), optional
        Start states; default every robot on its planned reference.
    trials : int or sequence of int, optional
        Sampled schedule only: run these perturbed trials (a count or the indices) and
        return their :class:`~flatlab.robust.RobustResult`; default one run, trial 0 of
        ``setup.seed``, as a :class:`~flatlab.simulate.FormationResult`.
    every : int
        Keep every ``every``-th sample (and the last); the summaries (``metrics``) and
        the reported step stay those of every step.
    record : bool
        Keep the histories (``False``: the summaries only, sampled schedule).
    backend : str
        ``"auto"`` (:func:`backend_for`) or a backend's name.
    tick : callable, optional
        Sampled schedule: called with the fraction of control periods done, every 64
        periods (progress).
    recorders : sequence, optional
        Recorders of the caller's (:class:`flatlab.sim.parts.Recorder`: a
        ``record(samples)`` method), fed :class:`~flatlab.sim.summary.Samples` of every
        step, whatever ``every`` keeps: the sampled schedule each control period as it
        runs (also with ``record=False``), the continuous ones in blocks after the
        integration (with ``every > 1`` the fused kernel then keeps every step in
        memory instead of streaming). They are the caller's objects: read them after
        the run.

    Returns
    -------
    FormationResult or flatlab.robust.RobustResult
    """
    every = max(1, int(every))
    if trials is not None and setup.schedule != "sampled":
        raise ValueError("trials: perturbed trials run on the sampled schedule; on the "
                         "continuous one pass a batch of start states as initial")
    return backend_for(setup, backend).run(setup, initial, trials, every, record, tick,
                                             tuple(recorders))


def sweep(setup: Setup, trials: int, *, chunk_size: int = 500, initial=None,
          client=None, progress=None) -> MonteCarloResult:
    """``trials`` perturbed runs of a sampled setup (:func:`flatlab.robust.monte_carlo`).

    Trial ``i`` draws from ``default_rng([setup.seed, i])``, so trial 0 of a sweep is the
    single :func:`run` of the same setup, on every plant and with every law.

    Parameters
    ----------
    setup : Setup
        On the sampled schedule.
    trials : int
        >= 1.
    chunk_size : int
        Trials per vectorised batch.
    initial : array_like, optional
        Start states shared by all trials.
    client : dask.distributed.Client, optional
        Spread the chunks over a cluster.
    progress : callable, optional
        ``progress(trials_done, trials)``, called as chunks finish.

    Returns
    -------
    flatlab.robust.MonteCarloResult
    """
    if setup.schedule != "sampled":
        raise ValueError("sweep: Monte Carlo trials run on the sampled schedule (plant "
                         f"'dynamic', 'mujoco', ...), got plant {setup.plant!r} "
                         f"on the {setup.schedule} schedule")
    return sampled_sweep(setup.sampled, trials, seed=setup.seed, chunk_size=chunk_size,
                       initial=initial, client=client, law=setup.law,
                       follower_law=setup.follower_law, plant=setup.plant, progress=progress)


def simulate_formation_streamed(
    formation,
    *,
    duration=None,
    dt=None,
    initial=None,
    plant="kinematic",
    config: ControllerConfig | None = None,
    every: int = 1,
):
    """A formation run recorded every ``every`` steps, with summaries over every step.

    On the compiled kernel (numba installed; kinematic plant, planned references in the
    leader's frame, no wheel saturation) only the recorded samples are ever stored: the
    tracking, formation and wheel-speed summaries and the guard time are accumulated in
    the integration. Otherwise the run is :func:`flatlab.simulate.simulate_formation`,
    summarised with :func:`flatlab.sim.summary.summarize` and thinned with :func:`thin_result`.
    Both give the same numbers to rounding.

    Parameters
    ----------
    formation, duration, dt, initial, plant, config
        As :func:`flatlab.simulate.simulate_formation` (one trial: ``initial`` of shape
        (robots, 3|4)).
    every : int
        Steps between recorded samples (the last sample is always recorded).

    Returns
    -------
    flatlab.simulate.FormationResult
        At the recorded samples, its ``summary`` (:data:`flatlab.sim.summary.CORE`) over
        every step and ``dt`` the integration step.
    """
    plant = Plant(plant) if isinstance(plant, str) else plant
    config = ControllerConfig(v_floor=formation.v_floor) if config is None else config
    every = max(1, int(every))
    fused = fusable(plant=plant.kind, reference=formation.reference,
                    bearing_frame=formation.bearing_frame, saturate_wheels=config.saturate_wheels)
    x0 = formation_initial_state(formation, initial, plant.n_states)
    tr = formation.trajectory
    T, h = tr.duration if duration is None else duration, DEFAULT_DT if dt is None else dt
    numba = kernel_backend(None, formation.n_robots * round(T / h)) == "numba"
    if not fused or x0.ndim != 2 or not numba:
        res = integrate_formation(
            formation, duration=duration, dt=dt, initial=initial, plant=plant, config=config
        )
        if res.state.ndim != 3:
            raise ValueError("simulate_formation_streamed runs one trial: initial (robots, 3|4)")
        return thin_result(res, every)
    t = time_grid(T, h, tr.t0)
    n, R = len(t), formation.n_robots
    th = half_step_grid(t)
    refs = fused_references(formation, th, np.arange(R), keep_positions=True)
    keep = recorded_indices(n, every)
    X = np.empty((len(keep), R, 4))
    inputs = np.empty((len(keep), R, 2))
    raw = np.empty((len(keep), R))
    parent = np.asarray(formation.parent, dtype=np.int64)
    followed = np.unique(parent[parent >= 0])
    pslot = np.full(R, -1, dtype=np.int64)
    pslot[followed] = np.arange(len(followed))
    PX = np.zeros((n, max(len(followed), 1), 3))
    stats = np.zeros((R, 9))
    depth = np.asarray(formation.depth)
    levels = [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]
    sigma = guard_direction(tr, th).reshape(len(th), 1)
    guard = config.keep_direction and bool(np.any(sigma))
    bad = numba_run(
        x0.reshape(R, 4),
        t,
        refs,
        formation.rho0,
        formation.rho1,
        config,
        X,
        inputs,
        raw,
        sigma if guard else None,
        threads_for(None, R * (n - 1)),
        levels,
        every,
        (
            parent,
            pslot if len(followed) else np.full(1, -1, dtype=np.int64),
            PX,
            np.nan_to_num(formation.distances),
            np.nan_to_num(formation.bearings),
            plant.params.r,
            plant.params.b,
            stats,
        ),
    )
    if np.any(bad >= 0):
        step = int(bad[bad >= 0].min())
        raise FloatingPointError(
            f"simulation state became non-finite at step {step}, t = {t[step]}"
        )
    tk = t[keep]
    recorded = recorded_law(X, inputs, raw, config)
    planned = formation.planned_jets(tk, 3)[..., :3]
    recorded = record_formation(formation, None, planned, None, X, plant, recorded, None)
    summary = {  # the keys of flatlab.sim.summary.CORE
        "final_tracking_error": stats[:, 0],
        "max_tracking_error": stats[:, 1],
        "rms_tracking_error": np.sqrt(stats[:, 2] / n),
        "final_distance_error": stats[:, 5],
        "max_distance_error": stats[:, 6],
        "final_bearing_error": stats[:, 7],
        "max_bearing_error": bearing_from_pseudo(stats[:, 8]),
        "max_wheel_speed": stats[:, 4],
        "guard_time": stats[:, 3],
    }
    result = formation_result(formation, tk, X, plant, recorded)
    return dataclasses.replace(result, summary=summary, dt=float(t[1] - t[0]))
