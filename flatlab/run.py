"""Run a scenario: build its formation and its loop, run it, summarise and judge the result.

The glue between :mod:`flatlab.scenario` (validated input) and the loop
(:mod:`flatlab.sim.loop`): :func:`build_setup` is the one place a scenario becomes a
:class:`~flatlab.sim.loop.Setup`; :func:`summary` is the JSON document of a run. The
files of ``--out`` are written by :mod:`flatlab.outputs`.
"""

from __future__ import annotations

import numpy as np

from .formation import Follower, Formation
from .metrics import robot_summaries
from .simulate import (
    DEFAULT_DT,
    FormationResult,
    formation_initial_state,
)
from .tracking import ControllerConfig, FlatGains

__all__ = [
    "DEFAULT_DT",
    "scenario_formation",
    "robust_setup",
    "build_setup",
    "run_scenario",
    "run_monte_carlo",
    "summary",
    "diverged_summary",
    "run_divergence",
    "monte_carlo_divergence",
]

def _gains(spec) -> FlatGains:
    return FlatGains.from_pairs(spec.x, spec.y)


def scenario_formation(sc) -> Formation:
    """The :class:`~flatlab.formation.Formation` a scenario describes.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).

    Returns
    -------
    Formation
        The leader's planned trajectory and gains, the followers (name,
        distance, bearing, gains, leader) and the ``[formation]`` and
        ``[controller]`` options; on the kinematic plant the follower-frame
        bearing uses the complete law, on the dynamic plant the frozen one.
    """
    traj = sc.leader.trajectory(sc.duration)
    followers = [
        Follower(f.name, f.distance, f.bearing, _gains(f.gains), leader=f.leader)
        for f in sc.followers
    ]
    return Formation(
        traj,
        _gains(sc.leader.gains),
        followers,
        bearing_frame=sc.formation.bearing_frame,
        reference=sc.formation.reference,
        leader_name=sc.leader.name,
        v_floor=sc.controller.v_floor,
        rest_feedforward=sc.controller.feedforward,
        # the complete follower-frame law runs on the kinematic plant; the dynamic plant's
        # simulator evaluates the follower frame with the frozen approximation
        follower_frame_law="complete" if sc.plant.model == "kinematic" else "frozen",
    )


def robust_setup(sc, fm: Formation | None = None):
    """The :class:`flatlab.robust.RobustSetup` of a scenario with ``[plant] model = "dynamic"``.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    fm : Formation, optional
        The scenario's formation, if already built (default:
        :func:`scenario_formation`).

    Returns
    -------
    flatlab.robust.RobustSetup
        Nominal and true robot parameters, the ``[uncertainty]`` spreads, pose
        noise, plant (delay, actuation, bandwidth, wheel PI gains), the integral
        term of the ``"pid"`` variant, the controller options, ``dt`` (default
        :data:`~flatlab.simulate.DEFAULT_DT`), ``duration + settle`` and the
        Monte Carlo tolerance (default ``(0.01, 0.02)``).
    """
    from .robust import Integral, RobustSetup

    fm = scenario_formation(sc) if fm is None else fm
    c = sc.controller
    mc = sc.monte_carlo
    return RobustSetup(
        fm,
        nominal=sc.robot,
        true=sc.true_robot,
        uncertainty=sc.uncertainty,
        pose_noise=sc.noise.pose,
        delay=sc.plant.delay,
        actuation=sc.plant.actuation,
        omega_bandwidth=sc.plant.omega_bandwidth,
        wheel_pi=sc.plant.wheel_pi,
        integral=Integral(c.integral, c.integral_limit) if c.variant == "pid" else None,
        config=_config(sc),
        dt=DEFAULT_DT if sc.dt is None else sc.dt,
        duration=sc.duration + sc.settle,
        tolerance=(0.01, 0.02) if mc is None else mc.tolerance,
        estimation=_estimation(sc),
    )


def _estimation(sc):
    """The :class:`flatlab.sim.estimation.Estimation` of ``[sensors]`` and ``[estimator]``.

    None without ``[sensors]``; with sensors but no ``[estimator]`` the law reads the
    latest fix as it is (``kind = "none"``).
    """
    s = sc.sensors
    if s is None:
        return None
    from .sim.estimation import Estimation

    est = sc.estimator
    kind = "none" if est is None else est.kind
    return Estimation(kind=kind, fix_rate=s.pose_rate, fix_std=s.pose_std,
                      odometry_std=s.odometry_std, gyro_std=s.gyro_std, gyro_bias=s.gyro_bias,
                      **({} if est is None else {"initial_std": est.initial_std}))


def _config(sc) -> ControllerConfig:
    return ControllerConfig(
        v_floor=sc.controller.v_floor,
        omega_max=sc.controller.omega_max,
        saturate_wheels=sc.controller.saturate_wheels,
        rest_feedforward=sc.controller.rest_feedforward,
    )


def _laws(sc, fm: Formation) -> dict:
    """``law=`` / ``follower_law=`` keywords of the scenario's laws; none for the defaults.

    The defaults (``law = "flatness"`` without gains, ``follower_law = "slot"``) pass
    nothing, so the simulators run exactly as without these keys (fused kernel included).
    """
    from .laws import scenario_follower_law, scenario_law

    kw = {}
    law = scenario_law(sc, fm, _config(sc))
    if law is not None:
        kw["law"] = law
    follower = scenario_follower_law(sc, fm, _config(sc))
    if follower is not None:
        kw["follower_law"] = follower
    return kw


def _initial(sc, fm: Formation, n_states: int = 4) -> np.ndarray:
    """Start states ``(robots, n_states)``: on the plan, at a given pose, or off the slot.

    A robot with an ``initial`` pose starts there at rest; a follower of
    ``[formation.shape]`` with a start offset (:func:`flatlab.scenario.start_offset`)
    starts with its slot's state shifted by the offset (pose only, its speeds kept);
    the others on their planned references.
    """
    from .scenario import start_offset

    x0 = formation_initial_state(fm, None, n_states)
    given = {sc.leader.name: sc.leader.initial} | {f.name: f.initial for f in sc.followers}
    shifted = {f.name: off for f in sc.followers if (off := start_offset(f)) is not None}
    for i, name in enumerate(fm.names):
        if given.get(name) is not None:
            x0[i, :3] = given[name]
            x0[i, 3:] = 0.0  # a robot placed by hand starts at rest
        elif name in shifted:
            x0[i, :3] += shifted[name]
    return x0


def build_setup(sc):
    """The :class:`flatlab.sim.loop.Setup` of a scenario: the one place a scenario becomes a loop.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).

    Returns
    -------
    flatlab.sim.loop.Setup
        The formation (:func:`scenario_formation`), the plant (``[plant] model``; the
        kinematic plant on the continuous schedule, the others sampled with
        :func:`robust_setup`, and the ``[plant.mujoco]`` options on MuJoCo), the laws of
        ``[controller]`` and ``[formation] follower_law``, the controller settings,
        ``dt``, ``duration + settle`` and the seed of ``[monte_carlo]`` (0 without it):
        the single run is trial 0 of the sweep.
    """
    from .sim.loop import Setup

    fm = scenario_formation(sc)
    seed = 0 if sc.monte_carlo is None else sc.monte_carlo.seed
    sampled = None
    if sc.plant.model != "kinematic":
        sampled = robust_setup(sc, fm)
        if sc.plant.model == "mujoco":
            from .sim.mujoco import MujocoSetup

            sampled = MujocoSetup.from_setup(sampled, sc.plant.mujoco)
    return Setup(fm, plant=sc.plant.model, robot=sc.robot, config=_config(sc), dt=sc.dt,
                 duration=sc.duration + sc.settle, sampled=sampled, seed=seed,
                 **_laws(sc, fm))


def run_scenario(sc) -> tuple[Formation, FormationResult]:
    """Simulate a scenario; returns the formation and its result.

    With ``[plant] model = "dynamic"`` this is trial 0 of the scenario's
    perturbations (:func:`flatlab.robust.simulate_robust`); see
    :func:`run_monte_carlo` for the sweep.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).

    Returns
    -------
    fm : Formation
        The scenario's formation (:func:`scenario_formation`).
    result : FormationResult
        The run over ``duration + settle`` s; robots given an ``initial`` pose
        start there at rest, the others on their reference.

    Raises
    ------
    flatlab.scenario.ScenarioError
        If the run would exceed the memory limit
        (:func:`flatlab.limits.check_resources`).
    """
    from .limits import check_resources, output_every
    from .sim.loop import run

    check_resources(sc)
    setup = build_setup(sc)
    fm = setup.formation
    n_states = 4 if setup.schedule == "continuous" else 5
    return fm, run(setup, initial=_initial(sc, fm, n_states), every=output_every(sc))


def run_monte_carlo(sc, client=None, progress=None):
    """The scenario's ``[monte_carlo]`` sweep (:func:`flatlab.robust.monte_carlo`).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    client : dask.distributed.Client, optional
        Passed on to :func:`flatlab.robust.monte_carlo` to spread the chunks
        of trials over workers (default: run them here, one after the other).
    progress : callable, optional
        ``progress(trials_done, trials)`` as chunks finish (:class:`flatlab.progress.Progress`).

    Returns
    -------
    flatlab.robust.MonteCarloResult
        The per-trial, per-robot metrics of ``monte_carlo.trials`` trials,
        seeded with ``monte_carlo.seed``.

    Raises
    ------
    ValueError
        If the scenario has no ``[monte_carlo]`` table.
    flatlab.scenario.ScenarioError
        If the sweep would exceed the memory limit.
    """
    from .limits import check_resources
    from .sim.loop import sweep

    if sc.monte_carlo is None:
        raise ValueError("the scenario has no [monte_carlo] table")
    check_resources(sc)
    setup = build_setup(sc)
    mc = sc.monte_carlo
    return sweep(setup, mc.trials, chunk_size=mc.chunk_size,
                 initial=_initial(sc, setup.formation, 5), client=client, progress=progress)


def summary(sc, result: FormationResult, mc=None) -> dict:
    """The ``--json`` document: ``{"scenario": ..., "robots": [...], "diverged": false}``.

    With ``mc`` (a :class:`flatlab.robust.MonteCarloResult`) it adds the
    ``"monte_carlo"`` statistics. Values may still be non-finite here; see
    :func:`strict_json`.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    result : FormationResult
        The scenario's run (:func:`run_scenario`).
    mc : flatlab.robust.MonteCarloResult, optional
        The scenario's sweep, if one was run.

    Returns
    -------
    dict
        ``"scenario"`` (source, name, duration, settle, dt, robots, plant,
        controller, bearing_frame, reference), ``"robots"``
        (:func:`flatlab.metrics.robot_summaries`), ``"diverged": False`` and,
        with ``mc``, ``"monte_carlo"``.
    """
    dt = result.step
    doc = {
        "scenario": {"source": str(sc.source), "name": sc.name, "duration": sc.duration,
                     "settle": sc.settle,
                     "dt": dt, "output_dt": _output_dt(sc, dt), "robots": len(result.names),
                     "plant": sc.plant.model, "controller": sc.controller.variant,
                     "bearing_frame": sc.formation.bearing_frame,
                     "reference": sc.formation.reference},
        "robots": robot_summaries(result),
        "diverged": False,
    }
    doc |= result.extras  # what the plant reports (MuJoCo's bumper "collisions")
    if mc is not None:
        doc["monte_carlo"] = mc.to_json()
    return doc


def _output_dt(sc, dt: float) -> float:
    from .limits import output_every

    return dt * output_every(sc)


def diverged_summary(sc, reason: str) -> dict:
    """The ``--json`` document of a run that stopped on a non-finite state: every value null.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    reason : str
        Why the run stopped; stored as ``"divergence"``.

    Returns
    -------
    dict
        The layout of :func:`summary` (robots in the formation's order, every
        metric ``None``), with ``"diverged": True`` and ``"divergence": reason``.
    """
    from .limits import scenario_dt

    fm_order = [sc.leader.name] + [sc.followers[i].name for i in sc.topological_order()]
    leader_of = {f.name: f.leader for f in sc.followers}
    robots = []
    for name in fm_order:
        row = {"name": name, "role": "leader" if name == sc.leader.name else "follower",
               "final_pose": None, "final_tracking_error": None, "max_tracking_error": None,
               "rms_tracking_error": None}
        if name in leader_of:
            row |= {"leader": leader_of[name], "final_distance_error": None,
                    "final_bearing_error": None}
        robots.append(row)
    return {
        "scenario": {"source": str(sc.source), "name": sc.name, "duration": sc.duration,
                     "settle": sc.settle, "dt": scenario_dt(sc),
                     "output_dt": _output_dt(sc, scenario_dt(sc)),
                     "robots": len(robots),
                     "plant": sc.plant.model, "controller": sc.controller.variant,
                     "bearing_frame": sc.formation.bearing_frame,
                     "reference": sc.formation.reference},
        "robots": robots,
        "diverged": True,
        "divergence": reason,
    }


def _gains_key(sc, name: str) -> str:
    if name == sc.leader.name:
        return "leader.gains"
    index = {f.name: i for i, f in enumerate(sc.followers)}
    return f"followers[{index[name]}].gains"


def remedy(sc) -> str:
    """What to change when a run of ``sc`` diverged."""
    extra = ""
    if sc.plant.model != "kinematic":
        extra = (", smaller plant.wheel_pi gains" if sc.plant.actuation == "wheel_pi"
                 else ", a lower plant.omega_bandwidth")
        extra += ", a shorter plant.delay" if sc.plant.delay else ""
    return f"use a smaller dt or slower gains{extra}"


def run_divergence(sc, result: FormationResult) -> tuple[str, str] | None:
    """``(keys, message)`` if the run diverged (:func:`flatlab.limits.divergence`), else None.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    result : FormationResult
        The scenario's run.

    Returns
    -------
    tuple of (str, str) or None
        ``None`` for a bounded run; else the scenario keys to change (``dt``
        and the diverging robot's gains) and a one-line message naming the
        robot, the error, the time and the remedy.
    """
    from .limits import DIVERGENCE_FACTOR, divergence, planned_scene_size

    # With reference = "measured" the recorded references are built from the robots as
    # measured and move with a diverging one (and the box of them with it): judge against
    # the plan's scene instead.
    scene = (planned_scene_size(scenario_formation(sc), result)
             if sc.formation.reference == "measured" else None)
    d = divergence(result, scene)
    if d is None:
        return None
    size = "a non-finite value" if d["error"] is None else f"{d['error']:.3g} m"
    return (f"dt, {_gains_key(sc, d['robot'])}",
            f"the simulation diverged: the tracking error of {d['robot']!r} reached {size} at "
            f"t = {d['time']:.4g} s (more than {DIVERGENCE_FACTOR:g} x the scene size of "
            f"{d['scene']:.3g} m); {remedy(sc)}")


def monte_carlo_divergence(sc, mc, result: FormationResult) -> tuple[str, str] | None:
    """``(keys, message)`` if some Monte Carlo trials diverged, else None.

    A trial diverged when some robot's ``max_tracking_error`` is non-finite or
    above :data:`~flatlab.limits.DIVERGENCE_FACTOR` times the scene size of
    ``result``.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    mc : flatlab.robust.MonteCarloResult
        The scenario's sweep.
    result : FormationResult
        The scenario's nominal run (it sets the scene size).

    Returns
    -------
    tuple of (str, str) or None
        ``None`` if no trial diverged; else the keys to change and a one-line
        message with the count of diverged trials and the remedy.
    """
    from .limits import DIVERGENCE_FACTOR, planned_scene_size, scene_size

    err = mc.metrics["max_tracking_error"]  # (trials, robots)
    scene = (planned_scene_size(scenario_formation(sc), result)  # as in run_divergence
             if sc.formation.reference == "measured" else scene_size(result))
    bound = DIVERGENCE_FACTOR * scene
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(err) | (err > bound)
    count = int(np.any(bad, axis=1).sum())
    if not count:
        return None
    return ("dt, plant, uncertainty",
            f"{count} of {mc.trials} Monte Carlo trials diverged (a tracking error above "
            f"{bound:.3g} m or non-finite); {remedy(sc)}, or smaller [uncertainty] spreads")
