"""Leader paths beyond the straight line: waypoint routes, circles, figure-eights.

Every path here starts and ends at rest and is a flat-output trajectory
``F(t) = (x(t), y(t))`` usable wherever the leader's
:class:`~flatlab.trajectory.PolynomialTrajectory` is: it has the same
``flag(t, order)``, ``__call__``, ``state(t, direction=...)``, ``t0``, ``tf``,
``duration``, ``degree`` and ``speed_scale`` (the :class:`FlatPath` protocol),
plus the driving direction of each segment (:meth:`direction`) and the
end-of-segment phases (:meth:`stopping`, :meth:`guard_direction`) that the
formation references and the tracking law's start-up guard use.

Construction
------------
- :func:`circle` and :func:`lemniscate` compose a geometric curve ``p(a)`` with a
  rest-to-rest timing law: the angle ``a(t) = a0 + A s(t)`` where
  ``s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5`` (``tau = (t - t0) / T``) is the
  quintic smooth step of eq. (23) (``s'`` and ``s''`` vanish at both ends). All
  derivatives are exact: the jet of ``a`` is linear in the jet of ``s`` and the
  trigonometric curves are evaluated with :func:`flatlab.jets.jet_sin_cos`
  (chain rule in truncated Taylor arithmetic). On a straight segment the same
  construction is exactly the paper's quintic.
- :func:`waypoints` fits, on each leg between rest points (the ends and the
  ``stop_at`` indices), an interpolating spline in time
  (``scipy.interpolate.make_interp_spline``). A first quintic fit (``k = 5``,
  zero velocity and acceleration at both ends) gives the direction the leg
  naturally leaves and arrives in; the leg is then fitted with ``k = 11`` and, at
  both rest ends, a jerk along the end direction (the path's ``start_heading`` /
  ``goal_heading`` where given) and zero 4th and 5th derivatives. Near a rest end
  the velocity is then ``J d (t - t_end)^2 / 2`` plus terms of order 5: the heading has settled
  to ``d`` before the speed drops below the tracking law's guard speed, below
  which the law no longer turns the robot.

Driving direction
-----------------
At a ``stop_at`` point the robot is at rest, and the flat law cannot turn a
robot at rest: every leg leaving a stop does so along the line of arrival (its
jerk condition), so the heading is kept through the stop. If the leg
would leave against the arrival direction of travel (negative dot product of its
unconstrained departure and the arrival velocity directions), it is driven in
the opposite sense from the previous leg: the robot backs up with its heading
kept (a cusp, not a U-turn). ``direction(t)`` is +1 on forward legs
and -1 on reversed ones; :meth:`state` returns ``theta`` and the signed ``v``
accordingly (``theta = atan2(F') + pi`` and ``v = -|F'|`` on a reversed leg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .flatness import heading_state
from .jets import heading_jet, jet_sin_cos
from .params import RobotParams, check_finite, check_positive

__all__ = [
    "FlatPath",
    "SegmentedPath",
    "CurvePath",
    "WaypointPath",
    "circle",
    "lemniscate",
    "waypoints",
    "smooth_step",
    "path_direction",
    "path_stopping",
    "guard_direction",
    "path_feasibility",
]


@runtime_checkable
class FlatPath(Protocol):
    """What the formation, the simulators and the plots need of a leader's plan.

    :class:`~flatlab.trajectory.PolynomialTrajectory` and every path of this
    module satisfy it. ``flag(t, order)`` has shape ``t.shape + (2, order + 1)``
    (``flag[..., i, k]`` the k-th derivative of output i); outside ``[t0, tf]``
    the plan holds its boundary position and velocity.

    Parameters
    ----------
    *args, **kwargs
        None: a protocol is not instantiated; ``isinstance(obj, FlatPath)``
        checks that ``obj`` has the members below.

    Attributes
    ----------
    t0, tf : float
        Start and end of the plan, s.
    duration : float
        ``tf - t0``, s.
    degree : int
        Highest derivative order the plan carries.
    speed_scale : float
        Peak speed ``|F'|`` of the plan, m/s (1 for a plan at rest).
    """

    t0: float
    tf: float

    @property
    def duration(self) -> float: ...

    @property
    def degree(self) -> int: ...

    @property
    def speed_scale(self) -> float: ...

    def flag(self, t, order: int = 2) -> np.ndarray: ...

    def __call__(self, t) -> np.ndarray: ...

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]: ...


def smooth_step(tau, order: int) -> np.ndarray:
    """Jet of the quintic smooth step ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` in ``tau``.

    ``tau`` is clipped to [0, 1] (``s`` holds 0 before, 1 after). Returns shape
    ``tau.shape + (order + 1,)``, derivatives with respect to ``tau``.

    Parameters
    ----------
    tau : array_like
        Normalised time, dimensionless (any real values).
    order : int
        Highest derivative, >= 0 (orders above 5 are zero).

    Returns
    -------
    ndarray, shape ``tau.shape + (order + 1,)``
        ``out[..., k] = d^k s / d tau^k``; every derivative is 0 outside [0, 1].
    """
    raw = np.asarray(tau, dtype=float)
    tau = np.clip(raw, 0.0, 1.0)
    c = np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])
    out = np.zeros(tau.shape + (order + 1,))
    for k in range(min(order, 5) + 1):
        out[..., k] = np.polynomial.polynomial.polyval(tau, c)
        c = np.polynomial.polynomial.polyder(c)
    # Outside [0, 1] the step holds its end value: every derivative vanishes there.
    out[..., 1:] *= ((raw >= 0.0) & (raw <= 1.0))[..., None]
    return out


class SegmentedPath:
    """Shared behaviour of the paths: heading, state, direction phases, feasibility.

    Subclasses provide ``t0``, ``tf``, ``flag(t, order)``, ``degree`` and the
    segment boundaries ``_bounds`` (rest instants, increasing, first ``t0`` and
    last ``tf``) with one driving sign per segment in ``_signs``.
    """

    t0: float
    tf: float
    _bounds: np.ndarray
    _signs: np.ndarray

    @property
    def duration(self) -> float:
        return self.tf - self.t0

    @property
    def rest_times(self) -> np.ndarray:
        """The instants the plan is at rest (segment ends), s."""
        return np.array(self._bounds, dtype=float)

    @property
    def speed_scale(self) -> float:
        """Peak ``|F'|`` on 513 samples (m/s; 1 for a path at rest)."""
        t = np.linspace(self.t0, self.tf, 513)
        peak = float(np.max(np.linalg.norm(self.flag(t, 1)[..., 1], axis=-1)))
        return peak if peak > 0 else 1.0

    def __call__(self, t) -> np.ndarray:
        """Flat outputs at ``t``, shape ``t.shape + (2,)``."""
        return self.flag(t, 0)[..., 0]

    def _segment(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        i = np.searchsorted(self._bounds, t, side="right") - 1
        return np.clip(i, 0, len(self._signs) - 1)

    def direction(self, t) -> np.ndarray:
        """Driving sign (+1 forward, -1 reversed) of the segment containing each ``t``.

        A rest instant belongs to the segment that starts there (the last
        segment keeps ``tf``).
        """
        return self._signs[self._segment(t)].astype(float)

    def stopping(self, t) -> np.ndarray:
        """True in the second half of each segment (coming to rest) and after ``tf``."""
        t = np.asarray(t, dtype=float)
        i = self._segment(t)
        mid = 0.5 * (self._bounds[i] + self._bounds[i + 1])
        return (t >= mid) | (t >= self.tf)

    def guard_direction(self, t) -> np.ndarray:
        """The direction the tracking law keeps: the segment's sign while it speeds up, else 0.

        See :func:`flatlab.tracking.direction_guard`. 0 (free) in the second half
        of every segment, where the plan comes to rest and small corrections in
        either sense are part of settling, and outside ``[t0, tf]``.
        """
        t = np.asarray(t, dtype=float)
        inside = (t >= self.t0) & (t <= self.tf)
        return np.where(self.stopping(t) | ~inside, 0.0, self.direction(t))

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """State ``[x, y, theta, v]`` and inputs ``[u_bar, omega]`` along the path.

        ``theta`` follows the direction of travel turned by pi on reversed
        segments; ``v`` is signed. At rest the heading is the limit of the
        direction of motion (the first non-zero derivative, its sign flipped
        where the motion comes to rest) and ``omega = 0``. ``direction = -1``
        reverses every segment.
        """
        if direction not in (1, -1):
            raise ValueError(f"direction must be 1 (forward) or -1 (reverse), got {direction!r}")
        t = np.asarray(t, dtype=float)
        flag = self.flag(t, max(self.degree, 2))
        sign = direction * self.direction(t)
        tol = 1e-9 * self.speed_scale
        with np.errstate(over="ignore", invalid="ignore"):  # only the heading itself is used
            theta = heading_jet(
                flag[..., 0, :], flag[..., 1, :], rest_tol=tol, stopping=self.stopping(t)
            )[..., 0]
        theta = np.where(sign < 0, np.pi - np.mod(np.pi - (theta + np.pi), 2 * np.pi), theta)
        speed = np.hypot(flag[..., 0, 1], flag[..., 1, 1])
        moving = speed > tol
        return heading_state(flag, theta, np.where(moving, sign * speed, 0.0), moving)

    def feasibility(self, params: RobotParams | None = None, **kwargs):
        """:func:`flatlab.trajectory.feasibility` of this path (peak wheel speeds)."""
        from .trajectory import feasibility

        return feasibility(self, params, **kwargs)


@dataclass(frozen=True, eq=False)
class CurvePath(SegmentedPath):
    """A closed trigonometric curve traversed once or more, rest to rest.

    ``kind`` ``"circle"``: ``p = center + radius (cos a, sin a)``;
    ``"lemniscate"`` (Gerono's figure-eight): ``p = center + size (sin a, sin(2a) / 2)``.
    The angle is ``a(t) = start_angle + sweep s((t - t0) / duration)`` with the
    quintic smooth step ``s``. Build with :func:`circle` or :func:`lemniscate`.

    Parameters
    ----------
    kind : {"circle", "lemniscate"}
        The curve.
    center : tuple of float
        ``(x, y)`` of the centre, m.
    scale : float
        The radius (circle) or half-width ``size`` (lemniscate), m.
    start_angle : float
        Curve parameter ``a`` at ``t0``, rad.
    sweep : float
        Total change of ``a`` over ``[t0, tf]``, rad (``2 pi laps``; negative
        clockwise).
    t0, tf : float
        Start and end times, s, ``tf > t0``.

    Raises
    ------
    ValueError
        If ``kind`` is unknown or ``tf <= t0``.
    """

    kind: str
    center: tuple[float, float]
    scale: float
    start_angle: float
    sweep: float
    t0: float
    tf: float
    _bounds: np.ndarray = field(init=False, repr=False)
    _signs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in ("circle", "lemniscate"):
            raise ValueError(f"kind must be 'circle' or 'lemniscate', got {self.kind!r}")
        if self.tf <= self.t0:
            raise ValueError(f"tf must be greater than t0 = {self.t0}, got {self.tf}")
        object.__setattr__(self, "_bounds", np.array([self.t0, self.tf], dtype=float))
        object.__setattr__(self, "_signs", np.array([1.0]))

    @property
    def degree(self) -> int:
        """Orders that carry the heading at rest (the smooth step's degree)."""
        return 5

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives at ``t``, shape ``t.shape + (2, order + 1)`` (exact jets)."""
        if order < 0:
            raise ValueError(f"order must be >= 0, got {order}")
        t = np.asarray(t, dtype=float)
        T = self.duration
        ds = smooth_step((t - self.t0) / T, order)
        ds = ds / T ** np.arange(order + 1)  # d^k s / dt^k
        a = self.sweep * ds
        a[..., 0] += self.start_angle
        cx, cy = self.center
        if self.kind == "circle":
            sn, cs = jet_sin_cos(a)
            x, y = self.scale * cs, self.scale * sn
        else:
            sn, _ = jet_sin_cos(a)
            sn2, _ = jet_sin_cos(2.0 * a)
            x, y = self.scale * sn, 0.5 * self.scale * sn2
        x[..., 0] += cx
        y[..., 0] += cy
        return np.stack([x, y], axis=-2)

    def stretched(self, factor: float) -> CurvePath:
        """The same curve traversed ``factor`` times slower."""
        k = check_positive("factor", factor)
        return CurvePath(
            self.kind,
            self.center,
            self.scale,
            self.start_angle,
            self.sweep,
            self.t0,
            self.t0 + k * self.duration,
        )


def _check_point(value, name: str) -> tuple[float, float]:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be [x, y] with finite numbers (m), got {value!r}")
    return float(p[0]), float(p[1])


def circle(
    center=(0.0, 0.0),
    radius: float = 0.5,
    duration: float = 20.0,
    *,
    laps: float = 1.0,
    start_angle: float = -math.pi / 2,
    direction: str = "ccw",
    t0: float = 0.0,
) -> CurvePath:
    """A circle of ``radius`` about ``center``, ``laps`` times, rest to rest in ``duration``.

    The robot starts at angle ``start_angle`` on the circle (default ``-pi/2``,
    the bottom, heading +x for ``"ccw"``) and ends there after whole laps.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre ``[x, y]``, m, finite.
    radius : float
        m, > 0.
    duration : float
        Time from rest to rest, s, > 0.
    laps : float
        Number of turns, > 0 (a fraction ends elsewhere on the circle).
    start_angle : float
        Polar angle of the start point about ``center``, rad.
    direction : {"ccw", "cw"}
        Sense of travel.
    t0 : float
        Start time, s.

    Returns
    -------
    CurvePath
        The circle, at rest at ``t0`` and ``t0 + duration``.

    Raises
    ------
    ValueError
        If an argument is out of range (the message names it).

    Examples
    --------
    >>> c = circle((0, 0), 0.5, 20.0)
    >>> np.round(c(np.array([0.0, 10.0, 20.0])), 6) + 0.0
    array([[ 0. , -0.5],
           [ 0. ,  0.5],
           [ 0. , -0.5]])
    """
    center = _check_point(center, "center")
    r = check_positive("radius (m)", radius)
    n = check_positive("laps", laps)
    T = check_positive("duration (s)", duration)
    a0 = check_finite("start_angle (rad)", start_angle)
    if direction not in ("ccw", "cw"):
        raise ValueError(f"direction must be 'ccw' or 'cw', got {direction!r}")
    sweep = (1.0 if direction == "ccw" else -1.0) * 2.0 * math.pi * n
    return CurvePath("circle", center, r, a0, sweep, float(t0), float(t0) + T)


def lemniscate(
    center=(0.0, 0.0),
    size: float = 0.6,
    duration: float = 30.0,
    *,
    laps: float = 1.0,
    t0: float = 0.0,
) -> CurvePath:
    """A figure-eight (Gerono's lemniscate) through ``center``, x spanning ``center +- size``.

    ``p(a) = center + size (sin a, sin(2a) / 2)`` for ``a`` from 0 to
    ``2 pi laps``: it starts and ends at ``center`` heading ``pi/4``, first into
    the lobe at ``+x``.

    Parameters
    ----------
    center : array_like, shape (2,)
        The crossing point ``[x, y]``, m, finite.
    size : float
        Half-width in x, m, > 0 (the height is ``size``).
    duration : float
        Time from rest to rest, s, > 0.
    laps : float
        Number of traversals, > 0.
    t0 : float
        Start time, s.

    Returns
    -------
    CurvePath
        The figure-eight, at rest at ``t0`` and ``t0 + duration``.

    Raises
    ------
    ValueError
        If an argument is out of range (the message names it).
    """
    center = _check_point(center, "center")
    A = check_positive("size (m)", size)
    n = check_positive("laps", laps)
    T = check_positive("duration (s)", duration)
    return CurvePath("lemniscate", center, A, 0.0, 2.0 * math.pi * n, float(t0), float(t0) + T)


@dataclass(frozen=True, eq=False)
class WaypointPath(SegmentedPath):
    """Piecewise-spline route through waypoints; rest at the ends and at ``stop_at``.

    Build with :func:`waypoints`. ``legs`` holds one
    :class:`scipy.interpolate.BSpline` per leg (2-D values, time as argument),
    ``_bounds`` the rest instants and ``_signs`` each leg's driving sign.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The waypoints, m.
    times : ndarray, shape (n,)
        Absolute arrival times at the waypoints, s, increasing.
    stop_at : tuple of int
        Interior waypoint indices where the robot rests, sorted.
    legs : tuple of scipy.interpolate.BSpline
        One spline per leg between consecutive rest points.
    _bounds : ndarray, shape (legs + 1,)
        Rest instants, s: ``t0``, the stops, ``tf``.
    _signs : ndarray, shape (legs,)
        Driving sign of each leg (+1 forward, -1 reversed).
    _headings : tuple
        ``(start_heading, goal_heading)`` the route was built with (rad or
        ``None``), kept for :meth:`stretched`.
    """

    points: np.ndarray
    times: np.ndarray
    stop_at: tuple[int, ...]
    legs: tuple
    _bounds: np.ndarray
    _signs: np.ndarray

    @property
    def t0(self) -> float:  # type: ignore[override]
        return float(self._bounds[0])

    @property
    def tf(self) -> float:  # type: ignore[override]
        return float(self._bounds[-1])

    @property
    def degree(self) -> int:
        return max(spl.k for spl in self.legs)

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives at ``t``, shape ``t.shape + (2, order + 1)``."""
        if order < 0:
            raise ValueError(f"order must be >= 0, got {order}")
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self.t0, self.tf)
        seg = self._segment(tc)
        out = np.zeros(t.shape + (2, order + 1))
        for i, spl in enumerate(self.legs):
            m = seg == i
            if not np.any(m):
                continue
            ti = tc[m]
            for k in range(min(order, spl.k) + 1):
                out[m, :, k] = spl(ti, nu=k)
        return out

    def stretched(self, factor: float) -> WaypointPath:
        """The same route driven ``factor`` times slower."""
        k = check_positive("factor", factor)
        t0 = self.t0
        return waypoints(
            self.points,
            (self.tf - t0) * k,
            times=t0 + (self.times - t0) * k,
            stop_at=self.stop_at,
            t0=0.0,
            _headings=self._headings,
        )

    _headings: tuple = field(default=(None, None), repr=False)


def _inverse_smooth_step(frac: np.ndarray) -> np.ndarray:
    """``tau`` with ``s(tau) = frac`` (the quintic smooth step is increasing on [0, 1])."""
    tau = np.linspace(0.0, 1.0, 20001)
    return np.interp(frac, smooth_step(tau, 0)[..., 0], tau)


def _leg_spline(tk, pk, start_jerk=None, end_jerk=None):
    """Interpolating spline of one rest-to-rest leg.

    Without jerks: ``k = 5`` with zero velocity and acceleration at both ends.
    With them: ``k = 11``, also the given jerk and zero 4th and 5th derivatives at both ends.
    """
    from scipy.interpolate import make_interp_spline

    zero = np.zeros(2)
    left = [(1, zero), (2, zero)]
    right = [(1, zero), (2, zero)]
    k = 5
    if start_jerk is not None or end_jerk is not None:
        k = 11
        left += [(3, zero if start_jerk is None else start_jerk), (4, zero), (5, zero)]
        right += [(3, zero if end_jerk is None else end_jerk), (4, zero), (5, zero)]
    return make_interp_spline(tk, pk, k=k, bc_type=(left, right))


def _end_direction(spl, t, end: bool) -> np.ndarray:
    """Unit direction of travel at a rest end of a leg (first non-zero derivative)."""
    for k in range(1, spl.k + 1):
        d = np.asarray(spl(t, nu=k), dtype=float)
        n = float(np.hypot(*d))
        if n > 1e-12:
            return ((-1.0) ** (k - 1) if end else 1.0) * d / n
    return np.zeros(2)


def waypoints(
    points,
    duration: float,
    *,
    times=None,
    stop_at=(),
    start_heading=None,
    goal_heading=None,
    t0: float = 0.0,
    _headings=None,
) -> WaypointPath:
    """A route through ``points`` in order, at rest at both ends and at ``stop_at``.

    Parameters
    ----------
    points : array_like, shape (n, 2), n >= 2
        Waypoints, m; consecutive points must differ.
    duration : float
        s, > 0.
    times : array_like, shape (n,), optional
        Arrival times relative to the start, strictly increasing, first 0,
        last ``duration``. Default: each leg (between rest points) takes a share
        of ``duration`` proportional to its chord length, and inside a leg the
        points are reached when a rest-to-rest quintic timing along the chord
        length would reach them.
    stop_at : sequence of int
        Interior indices (1 .. n - 2) where the robot comes to rest. A leg that
        leaves a stop against the arrival direction is driven backwards with
        the heading kept (a cusp).
    start_heading, goal_heading : float, optional
        Heading (rad) at the start and at the goal, at rest.
    t0 : float
        Start time, s; ``times`` are shifted by it.
    _headings : tuple, optional
        ``(start_heading, goal_heading)``, overriding both (used by
        :meth:`WaypointPath.stretched`).

    Returns
    -------
    WaypointPath
        Degree-11 spline legs (rest ends with a jerk along the leg's end
        directions, so the heading is defined at rest).

    Raises
    ------
    ValueError
        If ``points``, ``times`` or ``stop_at`` are malformed, consecutive
        points coincide, ``duration`` is not positive or a heading is not
        finite (the message names the argument).

    Examples
    --------
    >>> w = waypoints([[0, 0], [1, 0], [0.4, 0.0]], 12.0, stop_at=[1])
    >>> w.direction(np.array([1.0, 11.0])).tolist()
    [1.0, -1.0]
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2 or not np.all(np.isfinite(P)):
        raise ValueError(
            f"points must be a list of [x, y] pairs of finite numbers (m), got {points!r}"
        )
    n = len(P)
    if n < 2:
        raise ValueError(f"points must hold at least 2 waypoints, got {n}")
    chords = np.hypot(*np.diff(P, axis=0).T)
    if np.any(chords <= 1e-9):
        i = int(np.argmax(chords <= 1e-9))
        raise ValueError(
            f"points[{i}] and points[{i + 1}] coincide: consecutive waypoints must differ"
        )
    T = check_positive("duration (s)", duration)
    stops = []
    for s in stop_at:
        if isinstance(s, bool) or not isinstance(s, int | np.integer):
            raise ValueError(f"stop_at must hold integer indices, got {s!r}")
        if not 1 <= int(s) <= n - 2:
            raise ValueError(
                f"stop_at index {int(s)} is not an interior waypoint (accepted 1 .. {n - 2}; "
                "the ends are always rest points)"
            )
        stops.append(int(s))
    if len(set(stops)) != len(stops):
        raise ValueError(f"stop_at must not repeat an index, got {list(stop_at)}")
    stops = sorted(stops)
    rests = [0] + stops + [n - 1]
    if times is None:
        cum = np.concatenate([[0.0], np.cumsum(chords)])
        tk = np.empty(n)
        total = cum[-1]
        for a, b in zip(rests[:-1], rests[1:], strict=True):
            ta, tb = T * cum[a] / total, T * cum[b] / total
            frac = (cum[a : b + 1] - cum[a]) / (cum[b] - cum[a])
            tk[a : b + 1] = ta + (tb - ta) * _inverse_smooth_step(frac)
        tk[0], tk[-1] = 0.0, T
    else:
        tk = np.asarray(times, dtype=float)
        if tk.shape != (n,) or not np.all(np.isfinite(tk)):
            raise ValueError(f"times must hold {n} finite numbers (one per point), got {times!r}")
        if np.any(np.diff(tk) <= 0):
            raise ValueError(f"times must be strictly increasing, got {tk.tolist()}")
        if tk[0] != 0.0 or not math.isclose(tk[-1], T, rel_tol=1e-12, abs_tol=1e-12):
            raise ValueError(
                f"times must start at 0 and end at duration = {T:g} s, got {tk[0]:g} .. {tk[-1]:g}"
            )
        tk = tk.copy()
        tk[-1] = T
    tk = tk + float(t0)
    if _headings is not None:
        start_heading, goal_heading = _headings

    def jerk_along(h, a, b):
        L = float(np.sum(chords[a:b]))
        j = 60.0 * L / (tk[b] - tk[a]) ** 3
        return j * np.array([math.cos(h), math.sin(h)])

    def unit(h):
        return np.array([math.cos(h), math.sin(h)])

    legs = []
    signs = []
    prev_dir = None
    for i, (a, b) in enumerate(zip(rests[:-1], rests[1:], strict=True)):
        tl, pl = tk[a : b + 1], P[a : b + 1]
        base = _leg_spline(tl, pl)  # unconstrained quintic: where the leg wants to go
        sign = 1.0
        if prev_dir is not None:
            # Leaving a stop the heading is kept (the flat law cannot turn a robot at rest).
            # Against the arrival direction the leg is a cusp: driven in the other sense,
            # leaving backwards along the line of arrival; otherwise forwards along it.
            cusp = float(_end_direction(base, tl[0], end=False) @ prev_dir) < 0
            sign = -signs[-1] if cusp else signs[-1]
            d0 = -prev_dir if cusp else prev_dir
        elif start_heading is not None:
            d0 = unit(check_finite("start_heading (rad)", start_heading))
        else:
            d0 = _end_direction(base, tl[0], end=False)
        if i == len(rests) - 2 and goal_heading is not None:
            d1 = unit(check_finite("goal_heading (rad)", goal_heading))
        else:
            d1 = _end_direction(base, tl[-1], end=True)
        # Rest ends along d: velocity ~ J d (t - t_end)^2 / 2 + O(|t - t_end|^5), so the heading
        # has settled to d while the speed is still above the law's guard speed.
        # Jerk magnitudes: the unconstrained fit's own (the quintic's 60 L / T^3 if nil).
        J = 60.0 * float(np.sum(chords[a:b])) / (tl[-1] - tl[0]) ** 3
        j0, j1 = (float(np.hypot(*base(tq, nu=3))) or J for tq in (tl[0], tl[-1]))
        spl = _leg_spline(tl, pl, j0 * d0, j1 * d1)
        legs.append(spl)
        signs.append(sign)
        prev_dir = _end_direction(spl, tl[-1], end=True)
    bounds = tk[rests]
    return WaypointPath(
        P.copy(),
        tk,
        tuple(stops),
        tuple(legs),
        bounds,
        np.array(signs),
        (start_heading, goal_heading),
    )


# --- dispatch for plans that may be plain polynomials --------------------------------------


def _dispatch(path, method: str, t, polynomial):
    """``path.<method>(t)`` where the plan has that method, else ``polynomial(t)`` (as floats)."""
    own = getattr(path, method, None)
    return own(t) if callable(own) else polynomial(np.asarray(t, dtype=float))


def path_direction(path, t) -> np.ndarray:
    """Driving sign of ``path`` at ``t`` (+1 for a :class:`PolynomialTrajectory`).

    Parameters
    ----------
    path : FlatPath
        A plan; its ``direction`` method is used if it has one.
    t : array_like
        Times, s.

    Returns
    -------
    ndarray, shape of ``t``
        +1.0 (forward) or -1.0 (reversed).
    """
    return _dispatch(path, "direction", t, lambda t: np.ones(np.shape(t)))


def path_stopping(path, t) -> np.ndarray:
    """Where the plan is coming to rest (a polynomial: only at and after ``tf``).

    Parameters
    ----------
    path : FlatPath
        A plan; its ``stopping`` method is used if it has one (paths: the
        second half of every segment).
    t : array_like
        Times, s.

    Returns
    -------
    ndarray of bool, shape of ``t``
    """
    return _dispatch(path, "stopping", t, lambda t: t >= path.tf)


def guard_direction(path, t) -> np.ndarray:
    """The direction the tracking law's start-up guard keeps at ``t`` (0: free).

    For a :class:`~flatlab.trajectory.PolynomialTrajectory`: +1 in the first
    half of ``[t0, tf]``, 0 afterwards (the motion comes to rest there).

    Parameters
    ----------
    path : FlatPath
        A plan; its ``guard_direction`` method is used if it has one.
    t : array_like
        Times, s.

    Returns
    -------
    ndarray, shape of ``t``
        +1.0, -1.0 (the direction kept) or 0.0 (no guard).
    """
    def first_half(t):
        return np.where((t >= path.t0) & (t < 0.5 * (path.t0 + path.tf)), 1.0, 0.0)

    return _dispatch(path, "guard_direction", t, first_half)


def path_feasibility(path, params: RobotParams | None = None, **kwargs):
    """:func:`flatlab.trajectory.feasibility` of any path (per-segment direction respected).

    Parameters
    ----------
    path : FlatPath
        A polynomial trajectory or a path of this module.
    params : RobotParams, optional
        Default ``RobotParams()``.
    **kwargs
        ``samples``, ``direction``, ``rest_tol`` of
        :func:`flatlab.trajectory.feasibility`.

    Returns
    -------
    flatlab.trajectory.Feasibility
        Peak speed, turn rate, acceleration and wheel speeds, rest instants and
        the stretch factor that would make the path feasible.
    """
    from .trajectory import feasibility

    return feasibility(path, params, **kwargs)
