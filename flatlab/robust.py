"""Robustness studies: the formation under friction, model errors, noise, delay and saturation.

:func:`simulate_robust` and :func:`monte_carlo` are :func:`flatlab.sim.loop.run` and
:func:`flatlab.sim.loop.sweep` of a sampled :class:`~flatlab.sim.loop.Setup`; the sampled
schedule itself (sensor, law, actuator, delay and plant once per control period, the
per-trial draws, the dynamic plant) is :mod:`flatlab.sim.sampled`, whose parts are
re-exported here so code written against ``flatlab.robust`` keeps working.
"""

from __future__ import annotations

from collections.abc import Sequence

from .sim.estimation import Estimation
from .sim.loop import Setup, run, sweep
from .sim.parts import TrackingLaw
from .sim.sampled import (
    ACTUATIONS,
    DISTRIBUTIONS,
    ComputedTorque,
    DynamicPlant,
    EncoderSensor,
    Integral,
    MonteCarloResult,
    RobustResult,
    RobustSetup,
    SummaryRecorder,
    Uncertainty,
    WheelSpeedPI,
    friction_disturbance,
    steady_error,
)

__all__ = [
    "ACTUATIONS",
    "DISTRIBUTIONS",
    "Uncertainty",
    "Integral",
    "Estimation",
    "RobustSetup",
    "RobustResult",
    "simulate_robust",
    "DynamicPlant",
    "EncoderSensor",
    "ComputedTorque",
    "WheelSpeedPI",
    "SummaryRecorder",
    "MonteCarloResult",
    "monte_carlo",
    "friction_disturbance",
    "steady_error",
]


def _setup(setup: RobustSetup, plant: str, law, follower_law, seed: int) -> Setup:
    return Setup(setup.formation, plant=plant, schedule="sampled", sampled=setup, law=law,
                 follower_law=follower_law, seed=seed)


def simulate_robust(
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
) -> RobustResult:
    """Simulate ``trials`` perturbed copies of the formation under sampled-data control.

    At every control sample the sensor (:class:`EncoderSensor`) measures, the law runs on
    the measurement, the actuator (:class:`ComputedTorque` or :class:`WheelSpeedPI`) turns
    its command into wheel torques, which are clipped to the motors' limit, delayed, and
    held while the plant advances one period; a :class:`SummaryRecorder` keeps the
    metrics. This is the ``"sampled"`` backend of :func:`flatlab.sim.loop.run`.

    Parameters
    ----------
    setup : RobustSetup
    trials : int or sequence of int
        Number of trials, or the trial indices to run (a chunk of a sweep).
    seed : int
        Seed of the whole sweep; trial ``i`` uses ``default_rng([seed, i])``.
    initial : array_like, shape (robots, 3|5) or (trials, robots, 3|5), optional
        Start states; default every robot on its planned reference.
    record : bool
        Keep the full histories (memory ``~ n * trials * robots * 80`` bytes).
    law : flatlab.sim.parts.TrackingLaw, optional
        Default the flatness law with the formation's gains and ``setup.config``.
    plant : str
        A sampled-data plant (:func:`flatlab.sim.parts.lookup`): ``"dynamic"``
        (:class:`DynamicPlant`, the default), ``"mujoco"``, one added with
        :func:`flatlab.sim.parts.register_plant`, an entry point of ``flatlab.plants``
        or a ``"package.module:Class"`` name.
    follower_law : callable, optional
        The followers' formation law (:func:`flatlab.sim.continuous.formation_stage`).
    tick : callable, optional
        Called with the fraction of control periods done, every 64 periods (progress).

    Returns
    -------
    RobustResult
    """
    return run(_setup(setup, plant, law, follower_law, seed), trials=trials, initial=initial,
               record=record, tick=tick)


def monte_carlo(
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
    """Run ``trials`` perturbed trials in chunks, locally or on a Dask cluster.

    :func:`flatlab.sim.loop.sweep` of the sampled setup.

    Parameters
    ----------
    setup : RobustSetup
    trials : int
        Number of trials, >= 1.
    seed : int
        Sweep seed (trial ``i`` draws from ``default_rng([seed, i])``).
    chunk_size : int
        Trials per vectorised batch (memory and parallelism granularity).
    initial : array_like, shape (robots, 3|5), optional
        Start states shared by all trials (default on the plan).
    client : dask.distributed.Client, optional
        Run the chunks on this cluster (``pip install flatlab[dask]``); the
        result is identical to the local run with the same seed.
    law, follower_law, plant : optional
        As :func:`simulate_robust`.
    progress : callable, optional
        Called as ``progress(trials_done, trials)`` during and after each chunk (here:
        a chunk's trials counted in proportion to its control periods done; on a
        cluster: as each chunk's result arrives, in any order).

    Returns
    -------
    MonteCarloResult

    Notes
    -----
    On a cluster every chunk is one task: a worker lost mid-sweep has its chunks
    recomputed by Dask on the others (up to ``distributed.scheduler.allowed-failures``
    times), and since a trial's draws depend only on ``(seed, trial)`` the result does
    not change.
    """
    return sweep(_setup(setup, plant, law, follower_law, seed), trials, chunk_size=chunk_size,
                 initial=initial, client=client, progress=progress)
