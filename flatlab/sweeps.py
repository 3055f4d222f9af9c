"""Studies built on the tracking simulator: pole-placement sweeps, linearisations, open loop.

Helpers for the notebooks on linearisation (04) and on tracking and pole placement (06):

- :func:`pole_sweep` runs one batched :func:`flatlab.simulate.simulate_tracking`
  over a list of error-pole locations and reports, per pole, the convergence
  time, the peak wheel speed, the peak turn rate and the feedback effort;
- :func:`frozen_linearisations` linearises a plant (``control.linearize``) at
  points along a flat trajectory and measures the controllability of each
  frozen-time linear model (``control.ctrb``);
- :func:`error_prediction` compares a simulated tracking error with the
  analytic solution of eq. (29) once the ``1/v`` guard has released;
- :func:`open_loop_run` replays a fitted open-loop perturbation
  (:func:`flatlab.paper.fit_open_loop`) for plotting.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .simulate import Plant, TrackingResult, simulate_open_loop, simulate_tracking
from .tracking import ControllerConfig, FlatGains, Gains, flat_feedback
from .trajectory import PolynomialTrajectory

if TYPE_CHECKING:  # python-control loads on first use (see flatlab/__init__.py)
    import control as ct

__all__ = [
    "convergence_time",
    "commanded_delta",
    "feedback_effort",
    "unguarded_turn_rate",
    "offset_start",
    "PoleSweep",
    "pole_sweep",
    "FrozenLinearisation",
    "frozen_linearisations",
    "ErrorPrediction",
    "error_prediction",
    "envelope_decay_rate",
    "OpenLoopRun",
    "open_loop_run",
]


def convergence_time(t: np.ndarray, error: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """First time after which ``|error|`` stays below ``tol`` until the end.

    Parameters
    ----------
    t : ndarray, shape (n,)
    error : array_like, shape (n, ...)
        Error magnitude (or signed error) against time.
    tol : float
        Threshold, same unit as ``error``.

    Returns
    -------
    ndarray, shape (...)
        ``t[k]`` for the first sample ``k`` from which every later sample is
        below ``tol`` (``t[0]`` if always below); ``nan`` when the last sample
        is not below.

    Examples
    --------
    >>> t = np.arange(5.0)
    >>> float(convergence_time(t, np.array([3.0, 0.5, 2.0, 0.5, 0.1]), tol=1.0))
    3.0
    """
    t = np.asarray(t, dtype=float)
    above = np.abs(np.asarray(error, dtype=float)) >= tol
    n = len(t)
    # index of the last sample at or above tol (-1 if none)
    last = n - 1 - np.argmax(above[::-1], axis=0)
    last = np.where(above.any(axis=0), last, -1)
    k = last + 1
    return np.where(k < n, t[np.minimum(k, n - 1)], np.nan)


def _rho_arrays(result: TrackingResult, gains) -> tuple[np.ndarray, np.ndarray]:
    """Gains as arrays broadcastable to ``result.error`` (per robot or trial if a list)."""
    glist = [gains] if isinstance(gains, FlatGains) else list(gains)
    rho0 = np.array([g.rho0 for g in glist])
    rho1 = np.array([g.rho1 for g in glist])
    if isinstance(gains, FlatGains):
        return rho0[0], rho1[0]
    if result.error.ndim != 3 or result.error.shape[1] != len(glist):
        raise ValueError(
            f"{len(glist)} gains given for a result with error shape {result.error.shape}"
        )
    return rho0, rho1


def commanded_delta(result: TrackingResult, gains: FlatGains | Sequence[FlatGains]) -> np.ndarray:
    """The new inputs ``delta`` (eq. 27) the law commanded at every sample of ``result``.

    Parameters
    ----------
    result : TrackingResult
        From :func:`flatlab.simulate.simulate_tracking` (single robot, or a
        list of trajectories with one ``gains`` entry each).
    gains : FlatGains or sequence of FlatGains
        The gains of the run.

    Returns
    -------
    ndarray, shape (n, ..., 2)
    """
    rho0, rho1 = _rho_arrays(result, gains)
    X = result.state
    v, th = X[..., 3], X[..., 2]
    actual = np.stack(
        [np.stack([X[..., 0], v * np.cos(th)], -1), np.stack([X[..., 1], v * np.sin(th)], -1)], -2
    )
    return flat_feedback(result.reference, actual, rho0, rho1)


def feedback_effort(result: TrackingResult, gains: FlatGains | Sequence[FlatGains]) -> np.ndarray:
    """Feedback effort ``int |delta - F_d''|^2 dt`` (m^2/s^3), trapezoidal rule.

    ``delta - F_d'' = rho1 e' + rho0 e`` is the part of the commanded flat
    acceleration that corrects the error: zero on a perfectly tracked
    trajectory, so the measure isolates what the gains cost.

    Parameters
    ----------
    result : TrackingResult
    gains : FlatGains or sequence of them (one per robot)

    Returns
    -------
    ndarray, shape (...)
        One value per robot / trial of ``result``.
    """
    fb = commanded_delta(result, gains) - result.reference[..., 2]
    power = np.sum(fb**2, axis=-1)
    h = np.diff(result.t).reshape((-1,) + (1,) * (power.ndim - 1))
    return np.sum(0.5 * h * (power[1:] + power[:-1]), axis=0)


def unguarded_turn_rate(
    result: TrackingResult, gains: FlatGains | Sequence[FlatGains]
) -> np.ndarray:
    """``omega = (delta . e_perp) / v`` with the raw ``1/v``, along the states of ``result``.

    What the endogenous transformation (inverse of eq. 20) would command without
    the guard: ``inf`` (or very large) where ``v`` is (close to) zero.

    Parameters
    ----------
    result, gains
        As :func:`commanded_delta`.

    Returns
    -------
    ndarray, shape (n, ...)
        rad/s; ``+-inf`` where ``v == 0`` and ``delta . e_perp != 0``.
    """
    delta = commanded_delta(result, gains)
    th, v = result.state[..., 2], result.state[..., 3]
    perp = delta[..., 1] * np.cos(th) - delta[..., 0] * np.sin(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        return perp / v


def offset_start(trajectory: PolynomialTrajectory, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Start pose ``[x, y, theta]``: the planned start pose plus ``offset`` (dx, dy, dtheta).

    The planned heading at rest is the limit of the direction of motion
    (:func:`flatlab.trajectory.heading_at_rest`).

    Parameters
    ----------
    trajectory : PolynomialTrajectory
    offset : sequence of 3 float
        ``(dx, dy, dtheta)``, m and rad.

    Returns
    -------
    ndarray, shape (3,)
    """
    off = np.asarray(offset, dtype=float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset must be finite [dx, dy, dtheta], got {offset!r}")
    state, _ = trajectory.state(np.array([trajectory.t0]))
    return state[0, :3] + off


@dataclass(frozen=True)
class PoleSweep:
    """Result of :func:`pole_sweep`: one entry per pole location.

    Attributes
    ----------
    poles : ndarray, shape (k,)
        The (double) error pole of each run, 1/s.
    gains : tuple of FlatGains
        The gains placing them (both flat outputs alike).
    convergence_time : ndarray, shape (k,)
        Time (s) after which ``|F_d - F|`` stays below ``tol``; ``nan`` if never.
    peak_wheel_speed : ndarray, shape (k,)
        ``max |wheel speed|`` over both wheels, rad/s.
    peak_omega : ndarray, shape (k,)
        ``max |omega|`` commanded, rad/s.
    effort : ndarray, shape (k,)
        :func:`feedback_effort`, m^2/s^3.
    final_error : ndarray, shape (k,)
        ``|F_d - F|`` at the end, m.
    clipped_time : ndarray, shape (k,)
        Time (s) during which a limit (turn-rate clip or wheel saturation) acted.
    tol : float
        Convergence threshold, m.
    result : TrackingResult
        The batched run, robot axis ordered as ``poles``.
    """

    poles: np.ndarray
    gains: tuple
    convergence_time: np.ndarray
    peak_wheel_speed: np.ndarray
    peak_omega: np.ndarray
    effort: np.ndarray
    final_error: np.ndarray
    clipped_time: np.ndarray
    tol: float
    result: TrackingResult

    def rows(self) -> list[dict]:
        """One dict per pole (plain floats), for tables."""
        return [
            {
                "pole": float(p),
                "rho0": g.x.rho0,
                "rho1": g.x.rho1,
                "convergence_time": float(tc),
                "peak_wheel_speed": float(w),
                "peak_omega": float(om),
                "effort": float(ef),
                "clipped_time": float(ck),
            }
            for p, g, tc, w, om, ef, ck in zip(
                self.poles,
                self.gains,
                self.convergence_time,
                self.peak_wheel_speed,
                self.peak_omega,
                self.effort,
                self.clipped_time,
                strict=True,
            )
        ]

    def table(self) -> str:
        """The sweep as a fixed-width text table (rounded for stable printing)."""
        head = (
            f"{'pole':>6} {'rho0':>6} {'rho1':>5} {'t_conv (s)':>10} "
            f"{'wheel max (rad/s)':>17} {'|omega| max (rad/s)':>19} "
            f"{'effort (m2/s3)':>14} {'limited (s)':>11}"
        )
        lines = [head]
        for r in self.rows():
            lines.append(
                f"{r['pole']:6.2f} {r['rho0']:6.2f} {r['rho1']:5.2f} "
                f"{r['convergence_time']:10.2f} {r['peak_wheel_speed']:17.1f} "
                f"{r['peak_omega']:19.2f} {r['effort']:14.4f} {r['clipped_time']:11.2f}"
            )
        return "\n".join(lines)


def pole_sweep(
    poles: Sequence[float],
    *,
    trajectory: PolynomialTrajectory | None = None,
    offset=(0.0, -0.10, 0.3),
    config: ControllerConfig | None = None,
    plant: Plant | str = "kinematic",
    dt: float = 0.01,
    duration: float | None = None,
    tol: float = 1e-3,
    start_dt: float | None = None,
    start_window: float = 0.5,
) -> PoleSweep:
    """Move both error poles of both flat outputs and measure the trade-off.

    For each real pole ``p < 0`` the gains place a double pole at ``p``
    (critically damped, ``rho0 = p^2``, ``rho1 = -2 p``, via
    :meth:`Gains.from_poles`) on both flat outputs. All runs start from the
    same perturbed pose and are integrated as **one batch** by
    :func:`flatlab.simulate.simulate_tracking`.

    Parameters
    ----------
    poles : sequence of float
        Real, negative pole locations, 1/s.
    trajectory : PolynomialTrajectory, optional
        Default the paper's leader trajectory (eq. 24).
    offset : array_like, shape (3,)
        Start-pose error ``(dx, dy, dtheta)`` in m, m, rad added to the
        planned start pose (default 10 cm to the right of the start, heading
        0.3 rad off the path).
    config : ControllerConfig, optional
        Guards and limits (one for the whole batch).
    plant : Plant or str
    dt, duration : float
        Step and simulated time (default the trajectory's duration).
    tol : float
        Convergence threshold on ``|F_d - F|``, m.
    start_dt : float, optional
        If given, the first ``start_window`` seconds are simulated again with
        this finer step and the peaks (wheel speed, ``|omega|``) are the larger
        of both runs. Starting from rest, fast poles make the law turn the
        robot within a few milliseconds (``|omega|`` up to
        ``|delta_perp| / v_floor``), a spike that a coarse ``dt`` under-samples.
        Convergence time and effort always come from the full run.
    start_window : float
        Length of the refined start, s.

    Returns
    -------
    PoleSweep
    """
    from .paper import leader_trajectory

    p = np.asarray(poles, dtype=float).ravel()
    if p.size == 0 or not np.all(np.isfinite(p)) or np.any(p >= 0):
        raise ValueError(f"poles must be finite and negative, got {poles!r}")
    traj = leader_trajectory() if trajectory is None else trajectory
    glist = [FlatGains(Gains.from_poles([q, q]), Gains.from_poles([q, q])) for q in p]
    start = offset_start(traj, offset)
    initial = np.broadcast_to(start, (p.size, 3))

    def run(step, length):
        return simulate_tracking(
            [traj] * p.size,
            glist,
            initial=initial,
            dt=step,
            duration=length,
            plant=plant,
            config=config,
        )

    res = run(dt, duration)
    err = res.tracking_error
    steps = np.diff(res.t, prepend=res.t[0])
    peak_wheel = np.abs(res.wheel_speeds).max(axis=(0, 2))
    peak_omega = np.abs(res.inputs[..., 1]).max(axis=0)
    if start_dt is not None:
        fine = run(start_dt, start_window)
        peak_wheel = np.maximum(peak_wheel, np.abs(fine.wheel_speeds).max(axis=(0, 2)))
        peak_omega = np.maximum(peak_omega, np.abs(fine.inputs[..., 1]).max(axis=0))
    return PoleSweep(
        poles=p,
        gains=tuple(glist),
        convergence_time=convergence_time(res.t, err, tol),
        peak_wheel_speed=peak_wheel,
        peak_omega=peak_omega,
        effort=feedback_effort(res, glist),
        final_error=err[-1],
        clipped_time=np.sum(steps[:, None] * res.clipped, axis=0),
        tol=float(tol),
        result=res,
    )


@dataclass(frozen=True)
class FrozenLinearisation:
    """Jacobian linearisations of a plant at points along a trajectory.

    Attributes
    ----------
    t : ndarray, shape (k,)
    state : ndarray, shape (k, n)
        Operating points (the planned states).
    inputs : ndarray, shape (k, m)
    systems : tuple of control.StateSpace
        ``control.linearize`` at each point.
    ctrb_rank : ndarray of int, shape (k,)
        Rank of ``control.ctrb(A, B)`` (numpy's default tolerance).
    ctrb_sigma_min : ndarray, shape (k,)
        Smallest singular value of the controllability matrix: how close
        each frozen model is to losing controllability.
    """

    t: np.ndarray
    state: np.ndarray
    inputs: np.ndarray
    systems: tuple
    ctrb_rank: np.ndarray
    ctrb_sigma_min: np.ndarray

    @property
    def n_states(self) -> int:
        return self.state.shape[1]


def frozen_linearisations(
    trajectory: PolynomialTrajectory, times, sys: ct.NonlinearIOSystem | None = None
) -> FrozenLinearisation:
    """Linearise ``sys`` about the planned state and inputs at each of ``times``.

    Parameters
    ----------
    trajectory : PolynomialTrajectory
    times : array_like, shape (k,)
    sys : control.NonlinearIOSystem, optional
        Default :func:`flatlab.models.extended_nlsys` (states ``x, y, theta,
        v``; inputs ``u_bar, omega``). :func:`flatlab.models.kinematic_nlsys`
        (states ``x, y, theta``; inputs ``v, omega``) also works.

    Returns
    -------
    FrozenLinearisation
    """
    import control as ct

    from .models import extended_nlsys

    sys = extended_nlsys() if sys is None else sys
    t = np.atleast_1d(np.asarray(times, dtype=float))
    state, inputs = trajectory.state(t)
    if sys.nstates == 4:
        xs, us = state, inputs
    elif sys.nstates == 3:  # kinematic unicycle: inputs (v, omega)
        xs, us = state[:, :3], np.stack([state[:, 3], inputs[:, 1]], -1)
    else:
        raise ValueError(f"sys must have 3 (kinematic) or 4 (extended) states, got {sys.nstates}")
    systems, ranks, smin = [], [], []
    for x, u in zip(xs, us, strict=True):
        lin = ct.linearize(sys, x, u)
        C = ct.ctrb(lin.A, lin.B)
        systems.append(lin)
        ranks.append(np.linalg.matrix_rank(C))
        smin.append(np.linalg.svd(C, compute_uv=False)[-1])
    return FrozenLinearisation(t, xs, us, tuple(systems), np.array(ranks), np.array(smin))


@dataclass(frozen=True)
class ErrorPrediction:
    """Simulated tracking error against the analytic solution of eq. (29).

    Attributes
    ----------
    t : ndarray, shape (m,)
        Sample times of the linear window (guard released, no limit active).
    simulated : ndarray, shape (m, 2)
        ``e = F_d - F`` from the simulation.
    predicted : ndarray, shape (m, 2)
        :meth:`Gains.error_response` started from the simulated ``e, e'`` at
        ``t[0]``.
    release : float
        Time the ``1/v`` guard released (start of the window), s.
    end : float
        End of the window (the guard engages again as the robot stops), s.
    decay_rate : ndarray, shape (2,)
        Predicted envelope decay rates ``-max Re(pole)`` of x and y, 1/s.
    """

    t: np.ndarray
    simulated: np.ndarray
    predicted: np.ndarray
    release: float
    end: float
    decay_rate: np.ndarray

    @property
    def max_deviation(self) -> float:
        """``max |simulated - predicted|`` over the window, m."""
        return float(np.abs(self.simulated - self.predicted).max())


def error_prediction(result: TrackingResult, gains: FlatGains) -> ErrorPrediction:
    """Check that a single-robot run obeys eq. (29) between the guard's release and re-engagement.

    While ``|v| >= v_floor`` and no limit acts, the endogenous transformation
    is exact and each flat-output error obeys ``e'' + rho1 e' + rho0 e = 0``;
    the analytic solution from the simulated ``(e, e')`` at the release time
    must then match the simulation up to integration error.

    Raises ``ValueError`` if the run has no such window.

    Parameters
    ----------
    result : TrackingResult
        A single-robot run.
    gains : FlatGains
        The gains of that run.

    Returns
    -------
    ErrorPrediction
    """
    if result.error.ndim != 2:
        raise ValueError("error_prediction needs a single-robot result (error shape (n, 2))")
    free = ~(result.guarded | result.clipped)
    if free.all():
        k0, k1 = 0, len(result.t)
    else:
        start = int(np.argmax(free))
        if not free[start]:
            raise ValueError("the guard or a limit is active during the whole run")
        after = np.nonzero(~free[start:])[0]
        k0, k1 = start, start + (int(after[0]) if after.size else len(result.t) - start)
    t = result.t[k0:k1]
    X = result.state[k0]
    de = result.reference[k0, :, 1] - X[3] * np.array([np.cos(X[2]), np.sin(X[2])])
    e0 = result.error[k0]
    pred = np.stack(
        [g.error_response(t - t[0], e0[i], de[i]) for i, g in enumerate((gains.x, gains.y))], -1
    )
    return ErrorPrediction(
        t=t,
        simulated=result.error[k0:k1],
        predicted=pred,
        release=float(t[0]),
        end=float(t[-1]),
        decay_rate=np.array([gains.x.decay_rate, gains.y.decay_rate]),
    )


def envelope_decay_rate(t: np.ndarray, error: np.ndarray, *, floor: float = 1e-9) -> float:
    """Decay rate (1/s) of the envelope of an oscillating error, from its local peaks.

    Fits ``log |e|`` at the local maxima of ``|e|`` (above ``floor``) with a
    straight line; returns minus its slope. For an underdamped second-order
    error this is ``zeta omega_n = -Re(pole)``. Returns ``nan`` with fewer than
    two peaks (e.g. a non-oscillating, critically damped error).

    Examples
    --------
    >>> t = np.linspace(0, 10, 2001)
    >>> round(envelope_decay_rate(t, np.exp(-0.5 * t) * np.cos(3 * t)), 3)
    0.5

    Parameters
    ----------
    t : ndarray, shape (n,)
    error : ndarray, shape (n,)
    floor : float
        Peaks below this are ignored (round-off).

    Returns
    -------
    float
        1/s, or ``nan``.
    """
    a = np.abs(np.asarray(error, dtype=float))
    t = np.asarray(t, dtype=float)
    k = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > floor)) + 1
    if k.size < 2:
        return float("nan")
    slope = np.polyfit(t[k], np.log(a[k]), 1)[0]
    return float(-slope)


@dataclass(frozen=True)
class OpenLoopRun:
    """An open-loop run of one robot (feedforward wheel speeds only).

    Attributes
    ----------
    t : ndarray, shape (n,)
    pose : ndarray, shape (n, 3)
        Actual ``[x, y, theta]``.
    reference : ndarray, shape (n, 2)
        Desired flat outputs ``F_d = (x_d, y_d)``.
    initial_heading : float
    wheel_scale : tuple of float
        True/nominal wheel radius, right and left.
    """

    t: np.ndarray
    pose: np.ndarray
    reference: np.ndarray
    initial_heading: float
    wheel_scale: tuple

    @property
    def end_point(self) -> np.ndarray:
        """Final ``(x, y)``, m."""
        return self.pose[-1, :2]


def open_loop_run(
    fit=None,
    *,
    initial_heading: float | None = None,
    wheel_scale=None,
    trajectory: PolynomialTrajectory | None = None,
    dt: float = 0.01,
) -> OpenLoopRun:
    """Replay an open-loop perturbation on the leader's trajectory.

    Parameters
    ----------
    fit : flatlab.paper.OpenLoopFit, optional
        Supplies ``initial_heading`` and ``wheel_scale`` (explicit arguments
        override it). Without either the robot starts on the plan's heading
        with exact wheels (and then tracks it perfectly).
    initial_heading : float, optional
        Start heading, rad.
    wheel_scale : (float, float), optional
        True/nominal radius, right and left.
    trajectory : PolynomialTrajectory, optional
        Default the paper's leader trajectory.
    dt : float

    Returns
    -------
    OpenLoopRun
    """
    from .paper import leader_trajectory

    traj = leader_trajectory() if trajectory is None else trajectory
    planned = offset_start(traj)
    heading = (
        initial_heading
        if initial_heading is not None
        else (fit.initial_heading if fit is not None else float(planned[2]))
    )
    scale = (
        wheel_scale
        if wheel_scale is not None
        else (fit.wheel_scale if fit is not None else (1.0, 1.0))
    )
    x0 = np.array([[planned[0], planned[1], heading]])
    t, poses = simulate_open_loop(traj, dt=dt, initial=x0, wheel_scale=[tuple(scale)])
    return OpenLoopRun(
        t=t,
        pose=poses[:, 0],
        reference=traj(t),
        initial_heading=float(heading),
        wheel_scale=tuple(float(s) for s in scale),
    )
