"""Error measures and per-robot summaries of simulation results."""

from __future__ import annotations

import numpy as np

from .tracking import FEEDFORWARD_FLOOR

__all__ = [
    "final_max_rms",
    "error_dynamics_residual",
    "settling_time",
    "robot_summaries",
    "planned_wheel_speeds",
    "wheel_speed_warnings",
]


def final_max_rms(x: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Final value, maximum and RMS of ``|x|`` along ``axis`` (time).

    Parameters
    ----------
    x : ndarray
        Errors, time along ``axis``.
    axis : int
        The time axis.

    Returns
    -------
    final, maximum, rms : ndarray
        ``|x|`` at the last sample, its maximum and its root mean square, with
        ``axis`` removed.
    """
    a = np.abs(np.asarray(x, dtype=float))
    return np.take(a, -1, axis=axis), a.max(axis=axis), np.sqrt(np.mean(a**2, axis=axis))


def robot_summaries(result, trial: int | None = None) -> list[dict]:
    """Per-robot summary, as in the ``flatlab simulate --json`` contract.

    The rows of :func:`flatlab.sim.summary.robot_rows` from ``result.metrics`` (the
    summaries over every step, :mod:`flatlab.sim.summary`).

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
    trial : int, optional
        Trial index when the result has a batch axis.

    Returns
    -------
    list of dict
        ``name``, ``role``, ``leader``, ``final_pose``, ``final/max/rms_tracking_error``
        (m), and for followers ``final/max_distance_error`` (m),
        ``final/max_bearing_error`` (rad; the final ones signed), plus ``guard_time``
        (s during which the ``1/v`` guard was active) and ``max_wheel_speed`` (rad/s,
        the largest ``|wheel speed|`` of either wheel).
    """
    from .sim.summary import robot_rows

    metrics, pose = result.metrics, result.state[-1]
    if trial is not None:
        metrics = {k: v[trial] for k, v in metrics.items()}
        pose = pose[trial]
    return robot_rows(result.names, result.parent, metrics, pose)


def _turn_floor(formation) -> float:
    """Speed below which the robots' law fades its reference's turn rate, m/s."""
    return formation.v_floor * (FEEDFORWARD_FLOOR if formation.rest_feedforward else 1.0)


def planned_wheel_speeds(formation, params, samples: int = 1501) -> np.ndarray:
    """Peak wheel speed (rad/s) each robot's *plan* asks for, shape (robots,).

    From the planned flat flags (:meth:`flatlab.formation.Formation.planned_jets`)
    on ``samples`` instants over the leader's motion: ``v = |F'|``,
    ``omega = (F1' F2'' - F2' F1'') / max(v^2, floor^2)`` (the turn rate the law
    keeps as feed-forward near rest, :func:`flatlab.tracking.reference_turn_rate`),
    and the larger wheel
    ``(|v| + b |omega|) / r`` of :func:`flatlab.models.wheel_speeds`.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        The formation whose planned references are checked.
    params : RobotParams
        Robot parameters (``r``, ``b``).
    samples : int, default 1501
        Number of instants over ``[t0, tf]`` of the leader's plan.

    Returns
    -------
    ndarray, shape (robots,)
        Largest planned wheel speed of each robot, rad/s, in ``formation.names`` order.
    """
    from .models import wheel_speeds

    tr = formation.trajectory
    t = np.linspace(tr.t0, tr.tf, int(samples))
    if formation.n_robots > 64 and np.max(formation.depth) <= 1:
        return _planned_wheel_speeds_of_slots(formation, params, t)
    jets = formation.planned_jets(t, 2)  # (n, robots, 2, 3)
    d1, d2 = jets[..., 1], jets[..., 2]
    v2 = d1[..., 0] ** 2 + d1[..., 1] ** 2
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    omega = cross / np.maximum(v2, _turn_floor(formation) ** 2)
    wheels = wheel_speeds(np.sqrt(v2), omega, params)
    return np.nan_to_num(np.abs(wheels), nan=np.inf).max(axis=(0, -1))


def wheel_speed_warnings(formation, result, params, saturate_wheels: bool) -> list[str]:
    """One line per robot whose plan or run exceeds ``params.wheel_speed_max``.

    Nothing when ``saturate_wheels`` is set (the limit is then enforced) or the
    limit is infinite. ``result`` is the run's
    :class:`~flatlab.simulate.FormationResult` (its recorded wheel speeds), or
    ``None`` to check the plan only.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        The formation run.
    result : flatlab.simulate.FormationResult or None
        The run (its recorded wheel speeds), or ``None`` for the plan only.
    params : RobotParams
        The robots' parameters, ``wheel_speed_max`` the limit (rad/s).
    saturate_wheels : bool
        Whether the controller saturates the wheels (then nothing is reported).

    Returns
    -------
    list of str
        One message per robot over the limit (empty when none is).
    """
    limit = float(np.max(params.wheel_speed_max))
    if saturate_wheels or not np.isfinite(limit):
        return []
    plan = planned_wheel_speeds(formation, params)
    run = None
    if result is not None:  # over every step, also of a run that records only some
        peak = np.asarray(result.metrics["max_wheel_speed"])
        run = peak.reshape(-1, peak.shape[-1]).max(axis=0)
    lines = []
    for i, name in enumerate(formation.names):
        ran = None if run is None else float(run[i])
        if plan[i] <= limit and (ran is None or ran <= limit):
            continue
        what = [f"its plan needs {plan[i]:.4g} rad/s"] if plan[i] > limit else []
        if ran is not None and ran > limit:
            what.append(f"the run reached {ran:.4g} rad/s")
        fix = "set [controller] saturate_wheels = true"
        if plan[i] > limit:
            fix += f", or a duration {plan[i] / limit:.3g} times longer"
        lines.append(f"{name}: {' and '.join(what)} at the wheels, above wheel_speed_max = "
                     f"{limit:g} rad/s ({fix})")
    return lines


def _planned_wheel_speeds_of_slots(formation, params, t, block: int = 256) -> np.ndarray:
    """:func:`planned_wheel_speeds` of slots on the leader (depth 1), from its basis.

    Every such slot's flag is affine in the leader's flag and the cos/sin jets of its
    heading (:meth:`flatlab.formation.Formation._slot_basis`), so one pass per block of
    robots replaces a jet per robot (equal to rounding). The larger wheel speed is
    ``(|v| + b |omega|) / r`` (eq. 2).
    """
    P, CS = formation._slot_basis(t, 2)  # (n, 2, 3) each
    dist = np.nan_to_num(formation.distances)
    bear = np.nan_to_num(formation.bearings)
    a, b = dist * np.cos(bear), dist * np.sin(bear)
    c1, c2 = CS[:, 0, 1, None], CS[:, 0, 2, None]  # (n, 1)
    s1, s2 = CS[:, 1, 1, None], CS[:, 1, 2, None]
    px1, px2, py1, py2 = P[:, 0, 1, None], P[:, 0, 2, None], P[:, 1, 1, None], P[:, 1, 2, None]
    vf2 = _turn_floor(formation) ** 2
    peak = np.empty(formation.n_robots)
    for lo in range(0, formation.n_robots, block):
        ra, rb = a[None, lo:lo + block], b[None, lo:lo + block]
        x1 = px1 - ra * c1 + rb * s1
        y1 = py1 - rb * c1 - ra * s1
        x2 = px2 - ra * c2 + rb * s2
        y2 = py2 - rb * c2 - ra * s2
        v2 = x1 * x1 + y1 * y1
        omega = np.abs(x1 * y2 - y1 * x2) / np.maximum(v2, vf2)
        wheel = (np.sqrt(v2) + params.b * omega) / params.r
        peak[lo:lo + block] = np.nan_to_num(wheel, nan=np.inf).max(axis=0)
    return peak


def valid_samples(result, robot: int, margin: int = 3) -> np.ndarray:
    """Samples farther than ``margin`` steps from any guarded or clipped sample."""
    bad = result.guarded[:, robot] | result.clipped[:, robot]
    return ~(np.convolve(bad.astype(float), np.ones(2 * margin + 1), mode="same") > 0)


def error_dynamics_residual(result, robot: int, gains, *, margin: int = 3) -> tuple[float, float]:
    """How well a simulated error obeys ``e'' + rho1 e' + rho0 e = 0`` (eqs. 29, 35).

    Derivatives by central differences on the (uniform) time grid; samples
    within ``margin`` steps of a guarded or clipped sample (where the law is
    deliberately not the linear one) are left out.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult or TrackingResult with a robot axis
    robot : int
        Index of the robot on the result's robot axis.
    gains : flatlab.tracking.FlatGains
        The robot's gains, ``rho0`` and ``rho1`` of shape ``(2,)`` (x, y).
    margin : int
        Samples on each side of a guarded or clipped sample that are left out.

    Returns
    -------
    residual, scale : float
        Max ``|e'' + rho1 e' + rho0 e|`` over the used samples, and the max of
        ``|e''| + |rho1 e'| + |rho0 e|`` there (m/s^2).
    """
    e = result.error[:, robot, :]
    h = float(result.t[1] - result.t[0])
    de = (e[2:] - e[:-2]) / (2 * h)
    dde = (e[2:] - 2 * e[1:-1] + e[:-2]) / h**2
    r0, r1 = gains.rho0, gains.rho1
    res = dde + r1 * de + r0 * e[1:-1]
    scale = np.abs(dde) + np.abs(r1 * de) + np.abs(r0 * e[1:-1])
    ok = valid_samples(result, robot, margin)[1:-1]
    if not ok.any():
        raise ValueError("no sample outside the guarded/clipped spans")
    return float(np.abs(res[ok]).max()), float(scale[ok].max())


def settling_time(gains, *, tol: float = 0.02, horizon: float = 60.0) -> float:
    """Time after which a unit initial error stays within ``tol`` (s), for ``Gains``.

    Uses the closed-form solution of ``e'' + rho1 e' + rho0 e = 0`` from
    ``e(0) = 1, e'(0) = 0``: ``(p2 e^(p1 t) - p1 e^(p2 t)) / (p2 - p1)`` for the
    poles ``p1 != p2``, ``(1 - p t) e^(p t)`` for a double pole.

    Parameters
    ----------
    gains : flatlab.tracking.Gains
        Scalar ``rho0`` (1/s^2) and ``rho1`` (1/s) of one error axis.
    tol : float
        Band around zero, as a fraction of the initial error.
    horizon : float
        Time searched, s, on a grid of 60001 samples.

    Returns
    -------
    float
        The first grid time after the last excursion beyond ``tol``, s (0 if
        none; ``horizon`` if the error is still outside the band there).
    """
    t = np.linspace(0.0, horizon, 60001)
    p1, p2 = np.roots([1.0, gains.rho1, gains.rho0]).astype(complex)
    if abs(p1 - p2) < 1e-9 * max(abs(p1), 1.0):
        e = (1.0 - p1 * t) * np.exp(p1 * t)
    else:
        e = (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)
    out = np.flatnonzero(np.abs(e.real) > tol)
    return float(t[min(out[-1] + 1, len(t) - 1)]) if out.size else 0.0
