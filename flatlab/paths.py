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
- :func:`waypoints` is built the same way: the waypoints between two cusps lie
  on one geometric curve ``G(u)``, an interpolating spline of degree 7 in a
  length-like parameter (``scipy.interpolate.make_interp_spline``), and each leg
  between rest points (the ends and the ``stop_at`` indices) drives its piece of
  the curve with the quintic timing law, ``u`` going from the leg's first to its
  last point. At a forward stop only the speed vanishes: the heading, the
  curvature and its derivatives are continuous through it. At the ends and at
  cusps the curve has zero curvature and zero curvature rate (and the
  ``start_heading`` / ``goal_heading`` direction where given). Every time rate of
  the geometry then vanishes with the speed, which is what a chain of followers
  needs: a follower's slot (eq. 10) is itself such a curve with the same timing,
  so no slot (nor the slot of a follower of a follower) is asked to turn or to
  move sideways at rest. (A spline fitted in time instead, as earlier versions
  did, leaves the curvature changing at a finite rate in time as the speed
  vanishes: the first-level slots then turn at rest and the second-level slots
  jump there.) A quintic fit in time of each leg (zero velocity and acceleration
  at both ends) still gives the directions the leg naturally leaves and arrives
  in, which decide the cusps.

Driving direction
-----------------
At a ``stop_at`` point the robot is at rest, and the flat law cannot turn a
robot at rest: every leg leaving a stop does so along the line of arrival (the
route's curve goes on through the stop, or a cusp leaves back along its
arrival tangent), so the heading is kept through the stop. If the leg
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

from .flatmaps import heading_state
from .jets import heading_jet, jet_sin_cos
from .params import RobotParams, check_finite, check_positive

__all__ = [
    "FlatPath",
    "PathError",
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


class PathError(ValueError):
    """An argument of a path that cannot be planned; ``key`` names it (``"times[2]"``).

    Parameters
    ----------
    key : str
        The argument, with its index.
    message : str
        What is wrong (the string of the error).
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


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


#: Largest coordinate or length a path accepts, m (:data:`flatlab.limits.MAX_COORDINATE`):
#: beyond, squared distances lose all precision and the spline fits become singular.
MAX_COORDINATE = 1e6
#: Largest magnitude of a heading or start angle, rad (:data:`flatlab.limits.MAX_ANGLE`).
MAX_ANGLE = 1e3


def _check_point(value, name: str) -> tuple[float, float]:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be [x, y] with finite numbers (m), got {value!r}")
    if np.any(np.abs(p) > MAX_COORDINATE):
        raise ValueError(f"{name} must be [x, y] within +-{MAX_COORDINATE:g} m, got {value!r}")
    return float(p[0]), float(p[1])


def _check_length(name: str, value: float) -> float:
    x = check_positive(name, value)
    if x > MAX_COORDINATE:
        raise ValueError(f"{name} must be in (0, {MAX_COORDINATE:g}], got {x!r}")
    return x


def _check_angle(name: str, value: float) -> float:
    x = check_finite(name, value)
    if abs(x) > MAX_ANGLE:
        raise ValueError(f"{name} must be within +-{MAX_ANGLE:g} rad, got {x!r}")
    return x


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
    r = _check_length("radius (m)", radius)
    n = check_positive("laps", laps)
    T = check_positive("duration (s)", duration)
    a0 = _check_angle("start_angle (rad)", start_angle)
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
    A = _check_length("size (m)", size)
    n = check_positive("laps", laps)
    T = check_positive("duration (s)", duration)
    return CurvePath("lemniscate", center, A, 0.0, 2.0 * math.pi * n, float(t0), float(t0) + T)


@dataclass(frozen=True, eq=False)
class WaypointPath(SegmentedPath):
    """Spline route through waypoints; rest at the ends and at ``stop_at``.

    Build with :func:`waypoints`. ``legs`` holds one timed piece of the route's
    curve per leg, ``_bounds`` the rest instants and ``_signs`` each leg's
    driving sign.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The waypoints, m.
    times : ndarray, shape (n,)
        Absolute arrival times at the waypoints, s, increasing.
    stop_at : tuple of int
        Interior waypoint indices where the robot rests, sorted.
    legs : tuple of _TimedLeg
        One per leg between consecutive rest points: a piece of the route's
        curve driven with the quintic timing law (see :func:`_route_legs`).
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

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives at ``t``, shape ``t.shape + (2, order + 1)`` (exact jets)."""
        if order < 0:
            raise ValueError(f"order must be >= 0, got {order}")
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self.t0, self.tf)
        seg = self._segment(tc)
        out = np.zeros(t.shape + (2, order + 1))
        for i, leg in enumerate(self.legs):
            m = seg == i
            if np.any(m):
                out[m] = leg.jet(tc[m], order)
        return out

    @property
    def degree(self) -> int:
        """Orders that carry the heading at rest (the timing law's degree, as for curves)."""
        return 5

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


def _leg_spline(tk, pk):
    """Quintic interpolating spline in time of one leg, at rest at both ends (``k = 5``).

    Only its end directions are used: where the leg naturally leaves and arrives.
    """
    from scipy.interpolate import make_interp_spline

    zero = np.zeros(2)
    ends = [(1, zero), (2, zero)]
    return make_interp_spline(tk, pk, k=5, bc_type=(ends, ends))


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
        Heading (rad) at the start and at the goal, at rest (on a reversed
        last leg the robot arrives backing up with this heading).
    t0 : float
        Start time, s; ``times`` are shifted by it.
    _headings : tuple, optional
        ``(start_heading, goal_heading)``, overriding both (used by
        :meth:`WaypointPath.stretched`).

    Returns
    -------
    WaypointPath
        Legs on a degree-7 curve through the points, each driven rest to rest
        with the quintic timing law (the heading is defined at rest).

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
    if np.any(np.abs(P) > MAX_COORDINATE):
        i = int(np.argmax(np.any(np.abs(P) > MAX_COORDINATE, axis=1)))
        raise ValueError(f"points[{i}] must be [x, y] within +-{MAX_COORDINATE:g} m, got "
                         f"{P[i].tolist()}")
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

    def unit(h):
        return np.array([math.cos(h), math.sin(h)])

    signs = []
    prev_dir = None
    for a, b in zip(rests[:-1], rests[1:], strict=True):
        base = _leg_spline(tk[a : b + 1], P[a : b + 1])  # unconstrained: where the leg wants to go
        sign = 1.0
        if prev_dir is not None:
            # Leaving a stop the heading is kept (the flat law cannot turn a robot at rest).
            # Against the arrival direction the leg is a cusp: driven in the other sense,
            # leaving backwards along the line of arrival; otherwise on along the route.
            cusp = float(_end_direction(base, tk[a], end=False) @ prev_dir) < 0
            sign = -signs[-1] if cusp else signs[-1]
        signs.append(sign)
        prev_dir = _end_direction(base, tk[b], end=True)
    start_dir = goal_dir = None
    if start_heading is not None:
        start_dir = unit(_check_angle("start_heading (rad)", start_heading))
    if goal_heading is not None:  # the heading: the direction of motion turned on a reversed leg
        goal_dir = signs[-1] * unit(_check_angle("goal_heading (rad)", goal_heading))
    legs = _route_legs(P, tk, rests, signs, start_dir, goal_dir)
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
    path, t
        As :func:`path_direction` (``path``'s own ``guard_direction`` method is used
        if it has one).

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


# --- waypoint legs: a curve driven with the quintic timing law ------------------------------


def _compose(curve: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Time jet of ``G(u(t))`` from the curve's derivatives ``G^(m)(u)`` and the jet of ``u``.

    Taylor composition (Faa di Bruno's formula in jet form): with
    ``du = u(t + h) - u(t)``, ``G(u + du) = sum_m G^(m)(u) du^m / m!``, and the
    jet of ``du^m`` is a product of jets (:func:`flatlab.jets.jet_mul`).

    Parameters
    ----------
    curve : ndarray, shape (n, 2, M + 1)
        ``curve[..., m]`` is the m-th derivative of ``G`` with respect to ``u``.
    u : ndarray, shape (n, K + 1)
        Jet of the parameter in time.

    Returns
    -------
    ndarray, shape (n, 2, K + 1)
    """
    from .jets import jet_mul

    K = u.shape[-1]
    du = u.copy()
    du[..., 0] = 0.0
    power = np.zeros_like(u)
    power[..., 0] = 1.0
    out = np.zeros(curve.shape[:-1] + (K,))
    for m in range(min(curve.shape[-1], K)):
        if m:
            power = jet_mul(power, du)
        out += (curve[..., m] / math.factorial(m))[..., None] * power[..., None, :]
    return out


class _TimedLeg:
    """One rest-to-rest waypoint leg: ``p(t) = G(u_a + (u_b - u_a) s((t - t_a) / (t_b - t_a)))``.

    ``G`` is the geometric curve the leg lies on (a spline in a length-like
    parameter ``u``, see :func:`_route_legs`), ``s`` the quintic smooth step of
    eq. (23). As for :class:`CurvePath`, the geometry is a function of ``u`` alone
    and the timing law brings it to rest: the heading and the curvature are those
    of ``G``, and their time rates vanish with the speed.

    Parameters
    ----------
    curve : scipy.interpolate.BSpline
        ``G(u)``, 2-D values.
    ua, ub : float
        Parameter at the leg's start and end.
    ta, tb : float
        Times of the leg's rest ends, s.
    """

    __slots__ = ("curve", "ua", "ub", "ta", "tb")

    def __init__(self, curve, ua: float, ub: float, ta: float, tb: float) -> None:
        self.curve, self.ua, self.ub, self.ta, self.tb = curve, ua, ub, ta, tb

    @property
    def k(self) -> int:
        """Degree of ``G`` in ``u``."""
        return int(self.curve.k)

    def jet(self, t, order: int) -> np.ndarray:
        """Time derivatives 0 .. ``order`` at ``t`` in [ta, tb], shape ``t.shape + (2, order + 1)``.

        The jet of ``u(t)`` composed with the curve's derivatives (:func:`_compose`).
        """
        t = np.asarray(t, dtype=float)
        T = self.tb - self.ta
        u = smooth_step((t.reshape(-1) - self.ta) / T, order) * (
            (self.ub - self.ua) / T ** np.arange(order + 1)
        )
        u[:, 0] += self.ua
        curve = np.stack([self.curve(u[:, 0], nu=m) for m in range(min(order, self.k) + 1)], -1)
        return _compose(curve, u).reshape(t.shape + (2, order + 1))

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        """The ``nu``-th time derivative at ``t``, shape ``t.shape + (2,)``."""
        return self.jet(t, nu)[..., nu]


#: Degree of a waypoint route's curve in its parameter: C^6 at the waypoints, so the
#: references of a chain of depth up to 4 have continuous accelerations there.
_CURVE_DEGREE = 7


def _route_legs(points, times, rests, signs, start_dir=None, goal_dir=None) -> tuple:
    """The legs of a waypoint route: one geometric curve per driving sense, timed per leg.

    The waypoints between two cusps lie on **one** interpolating spline ``G(u)``
    of degree :data:`_CURVE_DEGREE` (``u`` the cumulative chord length at the
    rest points, and at the points inside a leg ``u_a + (u_b - u_a) s(tau_k)``, so
    that each is reached at its time); every leg drives a piece of it from rest
    to rest with the quintic timing law. At a forward stop the route is therefore
    as smooth as anywhere else (heading, curvature and its derivatives continuous):
    only the speed goes to zero. A follower's slot (eq. 10) is then a smooth curve
    timed the same way, and so is the slot of a follower of a follower; none of
    them is asked to turn, or to move sideways, while at rest. (A spline fitted in
    time instead has a curvature that still changes at a finite rate as the speed
    vanishes, i.e. an unbounded rate per unit length: the first-level slots then
    turn at rest and the second-level slots jump.)

    At a cusp the next curve leaves backwards along the arrival tangent. A curve
    end with a prescribed direction ``d`` (``start_heading``, ``goal_heading``,
    the departure of a cusp) has ``G' = d`` and zero 2nd and 3rd derivatives, one
    without has zero 2nd, 3rd and 4th derivatives: either way zero curvature and
    curvature rate, so there every slot of a chain up to depth 2 faces the
    leader's heading.

    Parameters
    ----------
    points, times : ndarray, shape (n, 2), (n,)
        Waypoints (m) and their absolute times (s).
    rests : list of int
        Indices of the rest points (the ends and the stops), increasing.
    signs : sequence of float
        Driving sign of each leg; a change of sign is a cusp.
    start_dir, goal_dir : ndarray, shape (2,), optional
        Unit directions of motion at the start and at the goal.

    Returns
    -------
    tuple of _TimedLeg
    """
    from scipy.interpolate import make_interp_spline

    P, tk = np.asarray(points, float), np.asarray(times, float)
    zero = np.zeros(2)
    half = (_CURVE_DEGREE - 1) // 2
    flat = [(m, zero) for m in range(2, half + 1)]

    def ends(d):
        return [(1, d)] + flat if d is not None else flat + [(half + 1, zero)]

    legs: list[_TimedLeg] = []
    lo, start = 0, start_dir
    cusps = [j for j in range(1, len(signs)) if signs[j] != signs[j - 1]] + [len(signs)]
    for hi in cusps:  # legs lo .. hi - 1 share one curve
        first = rests[lo]
        idx = np.arange(first, rests[hi] + 1)
        u = np.zeros(idx.size)
        for a, b in zip(rests[lo:hi], rests[lo + 1 : hi + 1], strict=True):
            ua = u[a - first]
            ub = ua + float(np.sum(np.hypot(*np.diff(P[a : b + 1], axis=0).T)))
            frac = smooth_step((tk[a : b + 1] - tk[a]) / (tk[b] - tk[a]), 0)[..., 0]
            u[a - first : b - first + 1] = ua + (ub - ua) * frac
            u[b - first] = ub
        crowded = np.flatnonzero(np.diff(u) <= 1e-9 * max(u[-1], 1e-300))
        if crowded.size:  # the timing law puts two points at one place of the curve
            k = int(idx[crowded[0]]) + 1
            raise PathError(f"times[{k}]", f"times[{k}] = {tk[k] - tk[0]:.9g} s is too close to "
                            f"times[{k - 1}] = {tk[k - 1] - tk[0]:.9g} s for the leg's timing "
                            "law to reach the two points at distinct places (their arrival "
                            "times must differ by a share of the leg's time comparable to their "
                            "share of its length)")
        goal = goal_dir if hi == len(signs) else None
        curve = make_interp_spline(u, P[idx], k=_CURVE_DEGREE, bc_type=(ends(start), ends(goal)))
        for a, b in zip(rests[lo:hi], rests[lo + 1 : hi + 1], strict=True):
            legs.append(_TimedLeg(curve, u[a - first], u[b - first], tk[a], tk[b]))
        if hi < len(signs):  # a cusp: back along the arrival tangent
            arrive = np.asarray(curve(u[-1], nu=1), dtype=float)
            start = -arrive / float(np.hypot(*arrive))
        lo = hi
    return tuple(legs)
