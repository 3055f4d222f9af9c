"""Open-loop runs: robots driven by their plan's feedforward alone, without feedback.

The wheel speeds come from each plan's ``(v, omega)`` through the nominal robot, and the
true robot (other radii, a wheel scale) integrates them: the "open-loop response" of the
paper's Figs. 3 and 6-8, and the slot plans of a whole formation. No law runs here, so
this is not a schedule of the closed loop (:mod:`flatlab.sim`); it uses its RK4 and grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .params import RobotParams
from .sim.continuous import half_step_grid, rk4, time_grid
from .trajectory import PolynomialTrajectory

__all__ = ["simulate_open_loop", "OpenLoopFormation", "slot_trajectories", "open_loop_formation"]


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

    Parameters
    ----------
    trajectories : PolynomialTrajectory or sequence of them (one per robot)
    duration : float, optional
        From the first trajectory's ``t0``; default its duration.
    dt : float
        RK4 step, s.
    initial : array_like, shape (..., robots, 3), optional
        Start poses; default the planned ones.
    true_params, nominal : RobotParams, optional
        The robot that moves and the model the wheel speeds are computed with.
    wheel_scale : array_like, broadcastable to (..., robots, 2)
        True/nominal wheel radius, right and left.

    Returns
    -------
    t : ndarray, shape (n,)
    poses : ndarray, shape (n, ..., robots, 3)
    """
    from .models import body_velocity, unicycle_rhs, wheel_speeds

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


# --- open loop of a whole formation (the data of the paper's Figs. 6-8) ----------------


@dataclass(frozen=True)
class OpenLoopFormation:
    """A formation driven open loop: every robot replays its plan's wheel speeds.

    Attributes
    ----------
    t : ndarray, shape (n,)
    names : tuple of str
        Robot names, leader first (:attr:`flatlab.formation.Formation.names`).
    parent : ndarray, shape (robots,)
        Index of the robot each one follows (-1 for the leader).
    state : ndarray, shape (n, robots, 3)
        Actual poses ``[x, y, theta]``.
    reference : ndarray, shape (n, robots, 2, 3)
        Planned flat flags ``(F, F', F'')`` (the desired trajectories).
    distance_error, bearing_error : ndarray, shape (n, robots)
        ``l - l_ref`` (m) and ``wrap(phi - phi_ref)`` (rad) to the actual
        parent, 0 for the leader.
    initial_heading : ndarray, shape (robots,)
        Start headings used, rad.
    """

    t: np.ndarray
    names: tuple
    parent: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    distance_error: np.ndarray
    bearing_error: np.ndarray
    initial_heading: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """``F_d - F``, shape (n, robots, 2), m."""
        return self.reference[..., 0] - self.state[..., :2]

    @property
    def tracking_error(self) -> np.ndarray:
        """``|F_d - F|``, shape (n, robots), m."""
        e = self.error
        return np.hypot(e[..., 0], e[..., 1])


def slot_trajectories(formation, *, samples: int = 301, tol: float = 1e-9) -> list:
    """Planned references of all robots as polynomial trajectories (leader first).

    When the leader's plan is a straight line (as the rest-to-rest quintic of
    eq. (24)) and bearings are measured from the leader's heading, every slot is
    a constant translation of the leader's plan, so a follower's planned
    reference is the leader's polynomial with a shifted constant term, exactly.

    Parameters
    ----------
    formation : flatlab.formation.Formation
    samples : int
        Times at which the offsets are checked to be constant.
    tol : float
        Largest accepted variation of an offset, m.

    Returns
    -------
    list of PolynomialTrajectory
        In :attr:`Formation.names` order.

    Raises
    ------
    ValueError
        If some slot moves relative to the leader (a turning leader path).
    """
    tr = formation.trajectory
    t = np.linspace(tr.t0, tr.tf, samples)
    pos = formation.planned_references(t)[..., 0]  # (n, robots, 2)
    offset = pos - pos[:, :1]
    spread = float(np.ptp(offset, axis=0).max())
    if spread > tol:
        raise ValueError(
            f"the slots move relative to the leader along its plan (offsets vary by "
            f"{spread:.3g} m): their references are not translated copies of the plan"
        )
    out = []
    for off in offset[0]:
        c = np.array(tr.coefficients)
        c[:, 0] += off
        out.append(PolynomialTrajectory(c, tr.t0, tr.tf))
    return out


def open_loop_formation(formation, *, initial_xy=None, heading_error: float = 0.0,
                        wheel_scale=(1.0, 1.0), dt: float = 0.01) -> OpenLoopFormation:
    """Drive every robot of a formation with its planned wheel speeds only.

    Each robot starts at ``initial_xy`` with its own path heading plus
    ``heading_error`` and has its wheel radii scaled by ``wheel_scale`` (the
    same perturbation for every robot: the robots are identical). Distance and
    bearing errors are measured to the *actual* parent.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        Leader-frame formation on a straight plan (see :func:`slot_trajectories`).
    initial_xy : array_like, shape (robots, 2), optional
        Start positions; default the planned ones.
    heading_error : float
        Start heading minus the path heading, rad.
    wheel_scale : (float, float)
        True/nominal radius of the right and left wheels.
    dt : float
        RK4 step, s.

    Returns
    -------
    OpenLoopFormation
    """
    from .trajectory import heading_at_rest

    trajs = slot_trajectories(formation)
    headings = np.array([heading_at_rest(tr)[0] + heading_error for tr in trajs])
    start = np.array([tr(np.array(tr.t0)) for tr in trajs])
    xy = start if initial_xy is None else np.asarray(initial_xy, dtype=float)
    if xy.shape != start.shape:
        raise ValueError(f"initial_xy must have shape {start.shape}, got {xy.shape}")
    poses0 = np.column_stack([xy, headings])
    scale = np.broadcast_to(np.asarray(wheel_scale, dtype=float), (len(trajs), 2))
    t, poses = simulate_open_loop(trajs, dt=dt, initial=poses0, wheel_scale=scale)
    derr, berr = formation.formation_errors(poses)
    return OpenLoopFormation(
        t=t,
        names=formation.names,
        parent=formation.parent,
        state=poses,
        reference=formation.planned_references(t),
        distance_error=derr,
        bearing_error=berr,
        initial_heading=headings,
    )
