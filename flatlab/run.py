"""Run a scenario: build its formation, simulate it, write its outputs.

The glue between :mod:`flatlab.scenario` (validated input), the simulators and
the ``flatlab simulate`` command.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .formation import Follower, Formation
from .metrics import robot_summaries
from .simulate import (
    DEFAULT_DT,
    FormationResult,
    Plant,
    formation_initial_state,
    simulate_formation,
)
from .tracking import ControllerConfig, FlatGains

__all__ = [
    "DEFAULT_DT",
    "scenario_formation",
    "robust_setup",
    "run_scenario",
    "run_monte_carlo",
    "summary",
    "write_outputs",
]




def _gains(spec) -> FlatGains:
    return FlatGains.from_pairs(spec.x, spec.y)


def scenario_formation(sc) -> Formation:
    """The :class:`~flatlab.formation.Formation` a scenario describes."""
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
        # the complete follower-frame law runs on the kinematic plant; the dynamic plant's
        # simulator evaluates the follower frame with the frozen approximation
        follower_frame_law="complete" if sc.plant.model == "kinematic" else "frozen",
    )


def robust_setup(sc, fm: Formation | None = None):
    """The :class:`flatlab.robust.RobustSetup` of a scenario with ``[plant] model = "dynamic"``."""
    from .robust import Integral, RobustSetup, Uncertainty

    fm = scenario_formation(sc) if fm is None else fm
    u = sc.uncertainty
    c = sc.controller
    mc = sc.monte_carlo
    return RobustSetup(
        fm,
        nominal=sc.robot,
        true=sc.true_robot,
        uncertainty=Uncertainty(u.r, u.b, u.d, u.m, u.I, u.viscous, u.coulomb, u.distribution),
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
    )


def _config(sc) -> ControllerConfig:
    return ControllerConfig(
        v_floor=sc.controller.v_floor,
        omega_max=sc.controller.omega_max,
        saturate_wheels=sc.controller.saturate_wheels,
    )


def _initial(sc, fm: Formation, n_states: int = 4) -> np.ndarray:
    x0 = formation_initial_state(fm, None, n_states)
    given = {sc.leader.name: sc.leader.initial} | {f.name: f.initial for f in sc.followers}
    for i, name in enumerate(fm.names):
        if given.get(name) is not None:
            x0[i, :3] = given[name]
            x0[i, 3:] = 0.0  # a robot placed by hand starts at rest
    return x0


def run_scenario(sc) -> tuple[Formation, FormationResult]:
    """Simulate a scenario; returns the formation and its result.

    With ``[plant] model = "dynamic"`` this is trial 0 of the scenario's
    perturbations (:func:`flatlab.robust.simulate_robust`); see
    :func:`run_monte_carlo` for the sweep.
    """
    fm = scenario_formation(sc)
    if sc.plant.model == "dynamic":
        from .robust import simulate_robust

        seed = 0 if sc.monte_carlo is None else sc.monte_carlo.seed
        res = simulate_robust(robust_setup(sc, fm), [0], seed=seed, initial=_initial(sc, fm, 5))
        return fm, res.trial(0, fm.parent)
    res = simulate_formation(
        fm,
        duration=sc.duration + sc.settle,
        dt=sc.dt,
        initial=_initial(sc, fm),
        plant=Plant("kinematic", sc.robot),
        config=_config(sc),
    )
    return fm, res


def run_monte_carlo(sc, client=None):
    """The scenario's ``[monte_carlo]`` sweep (:func:`flatlab.robust.monte_carlo`)."""
    from .robust import monte_carlo

    if sc.monte_carlo is None:
        raise ValueError("the scenario has no [monte_carlo] table")
    fm = scenario_formation(sc)
    mc = sc.monte_carlo
    return monte_carlo(robust_setup(sc, fm), mc.trials, seed=mc.seed, chunk_size=mc.chunk_size,
                       initial=_initial(sc, fm, 5), client=client)


def summary(sc, result: FormationResult) -> dict:
    """The ``--json`` document: ``{"scenario": ..., "robots": [...]}``."""
    return {
        "scenario": {"source": str(sc.source), "name": sc.name, "duration": sc.duration,
                     "settle": sc.settle,
                     "dt": float(result.t[1] - result.t[0]), "robots": len(result.names),
                     "plant": sc.plant.model, "controller": sc.controller.variant,
                     "bearing_frame": sc.formation.bearing_frame,
                     "reference": sc.formation.reference},
        "robots": robot_summaries(result),
    }


_COLUMNS = [
    ("x", "m"), ("y", "m"), ("theta", "rad"), ("v", "m/s"), ("x_ref", "m"), ("y_ref", "m"),
    ("e_x", "m"), ("e_y", "m"), ("u_bar", "m/s^2"), ("omega", "rad/s"),
    ("wheel_right", "rad/s"), ("wheel_left", "rad/s"), ("distance_error", "m"),
    ("bearing_error", "rad"), ("guard", "0/1"),
]


def _table(result: FormationResult) -> tuple[list[str], np.ndarray]:
    cols = [result.state[..., 0], result.state[..., 1], result.state[..., 2],
            result.state[..., 3], result.reference[..., 0, 0], result.reference[..., 1, 0],
            result.error[..., 0], result.error[..., 1], result.inputs[..., 0],
            result.inputs[..., 1], result.wheel_speeds[..., 0], result.wheel_speeds[..., 1],
            result.distance_error, result.bearing_error, result.guarded.astype(float)]
    data = np.stack(cols, axis=-1)  # (n, robots, columns)
    header = ["t [s]"] + [f"{name}.{c} [{u}]" for name in result.names for c, u in _COLUMNS]
    return header, np.concatenate([result.t[:, None], data.reshape(len(result.t), -1)], axis=1)


def write_outputs(sc, result: FormationResult, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``trajectories.csv``, ``summary.json`` and the standard PNG figures.

    Everything is written to a temporary folder first and moved into
    ``out_dir`` only when complete, so a failure leaves nothing half-written.
    """
    import matplotlib

    matplotlib.use("Agg")
    from .plotting import (
        plot_formation_errors,
        plot_paths,
        plot_tracking_errors,
        save_figure,
        style,
    )

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".flatlab-", dir=out.parent))
    try:
        header, table = _table(result)
        with open(tmp / "trajectories.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(np.round(table, 9).tolist())
        (tmp / "summary.json").write_text(json.dumps(summary(sc, result), indent=2) + "\n")
        style()
        save_figure(plot_paths(result, title=f"Paths ({sc.name or Path(sc.source).stem})"),
                    tmp / "paths.png")
        save_figure(plot_tracking_errors(result), tmp / "tracking_errors.png")
        if len(result.names) > 1:
            save_figure(plot_formation_errors(result), tmp / "formation_errors.png")
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
            written.append(out / f.name)
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
