"""Polynomial flat-output trajectories, the paper's leader trajectory, feasibility.

A :class:`PolynomialTrajectory` holds one polynomial per flat output in the
local time ``tau = t - t0`` (so its coefficients compare directly with the
paper's eq. (24), which is written in ``t`` with ``t0 = 0``).

Heading at rest
---------------
A rest-to-rest quintic (position given, velocity and acceleration zero at both
ends, eq. (23) with Table 1) is ``p(t) = p0 + (pf - p0) s(t)`` with a scalar
``s``: it drives a straight line, so its heading is ``atan2(yf - y0, xf - x0)``
throughout (0.3218 rad for the paper) and Table 1's ``theta = 0`` at both ends
cannot hold. :func:`rest_to_rest` with ``heading0`` / ``headingf`` builds a
degree-7 polynomial that also prescribes the jerk at each end along the wanted
heading: starting from rest the velocity grows like ``F''' t^2 / 2``, so the
heading tends to ``atan2(F''')`` (the prescribed one) while ``v`` and
``u_bar`` are zero at the ends. ``omega`` stays bounded but does not vanish:
just after the start it tends to ``cross(F''', F'''') / (3 |F'''|^2)`` (the
snap across the heading), while :func:`flatlab.flatness.flat_to_state`
reports ``omega = 0`` at the rest instant itself; adding ``snap = 0``
conditions (degree 9, :meth:`PolynomialTrajectory.from_boundary`) removes the jump.

Degenerate moves
----------------
A move too small for the arithmetic (``goal`` within round-off of ``start``,
or a speed whose square would underflow) is no move: :func:`rest_to_rest`
returns a :class:`StationaryTrajectory` that stays at ``start`` facing
``heading0`` (else ``headingf``, else :data:`REST_HEADING` = 0 rad, along +x).
Tolerances on derivatives are relative to the polynomial's own displacement
scale, so a 1e-9 m move or a 5e4 s manoeuvre keeps the headings of the
same motion at any other scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import factorial

import numpy as np

from .flatmaps import check_direction, flat_to_state
from .models import wheel_speeds
from .params import RobotParams, check_finite, check_positive

__all__ = [
    "PolynomialTrajectory",
    "StationaryTrajectory",
    "REST_HEADING",
    "rest_to_rest",
    "heading_at_rest",
    "Feasibility",
    "feasibility",
    "fit_to_limits",
]


@dataclass(frozen=True)
class PolynomialTrajectory:
    """Flat-output trajectory: one polynomial per output in ``tau = t - t0``.

    Parameters
    ----------
    coefficients : ndarray, shape (n_outputs, degree + 1)
        ``coefficients[i, n]`` multiplies ``tau**n`` in output i.
    t0, tf : float
        Time interval. Outside it the trajectory is extended with the boundary
        position and velocity (constant velocity, higher derivatives zero),
        which for a rest-to-rest motion means standing still.
    """

    coefficients: np.ndarray
    t0: float
    tf: float

    def __post_init__(self) -> None:
        c = np.array(self.coefficients, dtype=float)
        if c.ndim != 2 or not np.all(np.isfinite(c)):
            raise ValueError("coefficients must be a finite 2-D array (n_outputs, degree + 1)")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)
        t0 = check_finite("t0", self.t0)
        tf = check_finite("tf", self.tf)
        if tf <= t0:
            raise ValueError(f"tf must be greater than t0 = {t0}, got {tf}")
        object.__setattr__(self, "t0", t0)
        object.__setattr__(self, "tf", tf)

    @classmethod
    def from_boundary(cls, t0: float, tf: float, start, end) -> PolynomialTrajectory:
        """Lowest-degree polynomials meeting derivative conditions at both ends.

        Parameters
        ----------
        t0, tf : float
        start, end : array_like, shape (n_outputs, k0) and (n_outputs, kf)
            ``start[i, j]`` is the j-th derivative of output i at ``t0``
            (j = 0 the value). Any number of derivatives at each end; the
            degree is ``k0 + kf - 1``.

        Examples
        --------
        >>> traj = PolynomialTrajectory.from_boundary(0, 15, [[0, 0, 0]], [[1.5, 0, 0]])
        >>> np.round(1e4 * traj.coefficients[0, 3:], 4)
        array([44.4444, -4.4444,  0.1185])
        """
        start = np.atleast_2d(np.asarray(start, dtype=float))
        end = np.atleast_2d(np.asarray(end, dtype=float))
        if start.shape[0] != end.shape[0]:
            raise ValueError(
                f"start and end must have the same number of outputs, got {start.shape[0]} "
                f"and {end.shape[0]}"
            )
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
            raise ValueError("boundary conditions must be finite")
        T = check_finite("tf", tf) - check_finite("t0", t0)
        if T <= 0:
            raise ValueError(f"tf must be greater than t0 = {t0}, got {tf}")
        k0, kf = start.shape[1], end.shape[1]
        n = k0 + kf
        # The start conditions fix the low coefficients exactly (c_j = F^(j)(t0) / j!);
        # the end conditions then determine the upper ones.
        low = start / np.array([factorial(j) for j in range(k0)])
        A = np.array([derivative_row(T, j, n) for j in range(kf)])
        rhs = end - (A[:, :k0] @ low.T).T
        high = np.linalg.solve(A[:, k0:], rhs.T).T
        return cls(np.concatenate([low, high], axis=1), t0, tf)

    @property
    def speed_scale(self) -> float:
        """Peak ``|F'|`` over [t0, tf] on 257 samples (m/s; 1 for a trajectory at rest)."""
        t = np.linspace(self.t0, self.tf, 257)
        d1 = self.flag(t, 1)[..., 1]
        peak = float(np.max(np.linalg.norm(d1, axis=-1)))
        return peak if peak > 0 else 1.0

    @property
    def n_outputs(self) -> int:
        return self.coefficients.shape[0]

    @property
    def degree(self) -> int:
        return self.coefficients.shape[1] - 1

    @property
    def duration(self) -> float:
        return self.tf - self.t0

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives at times ``t``.

        Parameters
        ----------
        t : float or array_like, shape (n,)
        order : int
            Highest derivative returned (>= 0).

        Returns
        -------
        ndarray, shape t.shape + (n_outputs, order + 1)
            ``flag[..., i, k]`` is the k-th derivative of output i.
        """
        if order < 0:
            raise ValueError(f"order must be >= 0, got {order}")
        if order == 0:  # the extension outside [t0, tf] needs the velocity
            return self.flag(t, 1)[..., :1]
        t = np.asarray(t, dtype=float)
        tau = np.clip(t - self.t0, 0.0, self.duration)
        ncoef = self.coefficients.shape[1]
        powers = tau[..., None] ** np.arange(ncoef)  # (..., ncoef)
        out = np.empty(t.shape + (self.n_outputs, order + 1))
        c = self.coefficients
        for k in range(order + 1):
            out[..., k] = powers @ c.T if c.shape[1] else 0.0
            c = c[:, 1:] * np.arange(1, c.shape[1])  # differentiate
            powers = powers[..., : max(c.shape[1], 0)]
        # Outside the interval: hold the boundary position/velocity (constant velocity).
        dt_out = np.where(t < self.t0, t - self.t0, np.where(t > self.tf, t - self.tf, 0.0))
        if order >= 1:
            out[..., 0] += dt_out[..., None] * out[..., 1]
            if order >= 2:
                out[..., 2:] *= (dt_out == 0)[..., None, None]
        return out

    def __call__(self, t) -> np.ndarray:
        """Flat outputs at ``t``, shape ``t.shape + (n_outputs,)``."""
        return self.flag(t, 0)[..., 0]

    def stretched(self, factor: float) -> PolynomialTrajectory:
        """The same path traversed ``factor`` times slower: ``F(t0 + (t - t0) / factor)``.

        Velocities scale by ``1 / factor``, accelerations by ``1 / factor**2``;
        for a rest-to-rest motion the path and the rest conditions are kept.
        """
        k = check_positive("factor", factor)
        scale = k ** -np.arange(self.coefficients.shape[1], dtype=float)
        return PolynomialTrajectory(self.coefficients * scale, self.t0, self.t0 + k * self.duration)

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """State ``[x, y, theta, v]`` and inputs ``[u_bar, omega]`` along the trajectory.

        The heading at rest is resolved from the first non-zero derivative
        (:func:`heading_at_rest`), so the rest-to-rest ends get the heading the
        motion actually starts and ends with.
        """
        t = np.asarray(t, dtype=float)
        flag = self.flag(t, 2)
        h0, hf = heading_at_rest(self, direction=direction)
        at_end = t >= self.tf - 0.5 * self.duration
        fallback = np.where(at_end, hf, h0)
        # Speeds below 1e-9 of the peak are rest: there F' is round-off, and its
        # direction (and omega = cross / v^2) would be noise.
        tol = 1e-9 * self.speed_scale
        state, inputs = flat_to_state(flag, direction=direction, rest_tol=tol)
        # At rest the end-aware limit replaces the start-of-motion one of flat_to_state.
        at_rest = np.abs(state[..., 3]) <= tol
        state[..., 2] = np.where(at_rest, fallback, state[..., 2])
        state[..., 3] = np.where(at_rest, 0.0, state[..., 3])
        return state, inputs

    # --- python-control views: components first, as control.flatsys.SystemTrajectory --------
    def eval(self, t, *, direction: float = 1) -> tuple[np.ndarray, np.ndarray]:
        """State and input at times ``t``, as ``control.flatsys.SystemTrajectory.eval``.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times, s.
        direction : {1, -1}
            Driving direction (``v > 0`` or ``v < 0``).

        Returns
        -------
        x : ndarray, shape (4, n)
            ``[x, y, theta, v]`` (python-control's layout, components first; the
            transpose of :meth:`state`'s). Headings at rest are the limits of
            motion at each end (:func:`heading_at_rest`), so they are continuous.
        u : ndarray, shape (2, n)
            ``[u_bar, omega]``.
        """
        self._check_planar()
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise ValueError(f"t must be a 1-D array of times, got shape {t.shape}")
        state, inputs = self.state(t, direction=check_direction(direction))
        return state.T.copy(), inputs.T.copy()

    def response(self, t, *, direction: float = 1, transpose: bool = False,
                 return_x: bool = False, squeeze: bool | None = None):
        """The trajectory as a ``control.TimeResponseData``, as ``SystemTrajectory.response``.

        Parameters
        ----------
        t : array_like, shape (n,)
            Times, s.
        direction : {1, -1}
            Driving direction.
        transpose, return_x, squeeze
            As in ``control.flatsys.SystemTrajectory.response``.

        Returns
        -------
        control.TimeResponseData
            ``time``, ``states`` and ``outputs`` (both ``[x, y, theta, v]``,
            shape (4, n)), ``inputs`` (``[u_bar, omega]``, shape (2, n)), with
            the signal labels of :class:`flatlab.flatness.UnicycleFlatSystem`.
        """
        import control as ct

        from .flatness import UnicycleFlatSystem

        x, u = self.eval(t, direction=direction)
        sys = UnicycleFlatSystem(direction)
        return ct.TimeResponseData(
            np.atleast_1d(np.asarray(t, dtype=float)), x.copy(), x, u, issiso=False,
            input_labels=sys.input_labels, output_labels=sys.output_labels,
            state_labels=sys.state_labels, sysname=sys.name, transpose=transpose,
            return_x=return_x, squeeze=squeeze,
        )

    def _check_planar(self) -> None:
        if self.n_outputs != 2:
            raise ValueError(
                f"the unicycle's state needs 2 flat outputs (x, y), got {self.n_outputs}"
            )


#: Heading (rad) of a plan that never moves and was given none.
REST_HEADING = 0.0
# Smallest speed (m/s) of a move: below it v^2 underflows and the flat maps lose the heading.
_SPEED_FLOOR = 1e4 * math.sqrt(np.finfo(float).tiny)


@dataclass(frozen=True)
class StationaryTrajectory(PolynomialTrajectory):
    """A plan that stays at one point over ``[t0, tf]``, facing ``heading`` (rad).

    What :func:`rest_to_rest` returns when there is nothing to do; its heading
    at rest (:func:`heading_at_rest`) is ``heading`` at both ends.

    Parameters
    ----------
    coefficients : ndarray, shape (n_outputs, degree + 1)
        Only the constant column may be non-zero (the point, m).
    t0, tf : float
        Time interval, s.
    heading : float, default REST_HEADING
        The heading the robot keeps, rad (finite).
    """

    heading: float = REST_HEADING

    def __post_init__(self) -> None:
        super().__post_init__()
        if np.any(self.coefficients[:, 1:]):
            raise ValueError("a StationaryTrajectory has only constant coefficients")
        object.__setattr__(self, "heading", check_finite("heading", self.heading))


def _displacement_scale(traj: PolynomialTrajectory) -> float:
    """``max_j |c_j| T^j`` over outputs and ``j >= 1``: how far the polynomial moves, m."""
    c = traj.coefficients[:, 1:]
    if c.size == 0:
        return 0.0
    with np.errstate(over="ignore"):
        powers = traj.duration ** np.arange(1, c.shape[1] + 1, dtype=float)
        return float(np.max(np.abs(c) * powers))


def derivative_row(tau: float, j: int, n: int) -> np.ndarray:
    """Row of the j-th derivative of ``[1, tau, ..., tau^(n-1)]``."""
    row = np.zeros(n)
    for p in range(j, n):
        row[p] = factorial(p) / factorial(p - j) * tau ** (p - j)
    return row


def heading_at_rest(
    traj: PolynomialTrajectory, *, direction: float = 1.0, tol: float = 1e-12
) -> tuple[float, float]:
    """Headings at ``t0`` and ``tf`` as limits of the direction of motion.

    Near a rest point the velocity behaves like ``F^(k) (t - t*)^(k-1) / (k-1)!``
    with ``F^(k)`` the first non-zero derivative, so the heading tends to the
    direction of ``F^(k)`` at the start and of ``(-1)^(k-1) F^(k)`` at the end
    (reversed again for ``direction = -1``). "Non-zero" is relative: the
    derivative's displacement ``|F^(k)| T^k / k!`` must exceed ``tol`` times the
    polynomial's own displacement scale ``max_j |c_j| T^j``, so the answer does
    not depend on the units or the size of the move. A trajectory that never
    moves has the heading of a :class:`StationaryTrajectory`, else
    :data:`REST_HEADING`, at both ends.

    Parameters
    ----------
    traj : PolynomialTrajectory
        With 2 flat outputs.
    direction : {1, -1}
    tol : float
        Relative threshold: derivatives whose displacement is below ``tol`` times
        the polynomial's displacement scale count as zero.

    Returns
    -------
    heading0, headingf : float
        Rad; a never-moving trajectory gives its stationary heading at both ends.
    """
    if traj.n_outputs != 2:
        raise ValueError(f"heading needs 2 flat outputs (x, y), got {traj.n_outputs}")
    scale = _displacement_scale(traj)
    if not scale > 0:
        h = traj.heading if isinstance(traj, StationaryTrajectory) else REST_HEADING
        return h, h
    T = traj.duration
    out = []
    for t, sign_end in ((traj.t0, False), (traj.tf, True)):
        flag = traj.flag(t, max(traj.degree, 1))
        heading = math.nan
        for k in range(1, flag.shape[-1]):
            dk = flag[:, k]
            if np.hypot(dk[0], dk[1]) * (T**k / factorial(k)) > tol * scale:
                sgn = (-1.0) ** (k - 1) if sign_end else 1.0
                sgn *= direction
                heading = math.atan2(sgn * dk[1], sgn * dk[0])
                break
        out.append(heading)
    return out[0], out[1]


def rest_to_rest(
    start,
    goal,
    duration: float,
    *,
    t0: float = 0.0,
    heading0: float | None = None,
    headingf: float | None = None,
    jerk: float | None = None,
) -> PolynomialTrajectory:
    """Rest-to-rest flat trajectory from ``start`` to ``goal`` (x, y in m).

    Without headings: the quintic of eqs. (23)-(24) (zero velocity and
    acceleration at both ends) — a straight line at constant heading.

    With ``heading0`` and/or ``headingf`` (rad): a degree-7 polynomial with zero
    velocity and acceleration and the jerk of magnitude ``jerk`` (m/s^3) along
    the prescribed heading at that end (a free end heading keeps zero jerk).
    The default ``jerk`` is the straight quintic's, ``60 |pf - p0| / T^3``.

    A move too small for the arithmetic -- ``|pf - p0|`` within round-off of the
    positions, or a mean speed ``|pf - p0| / T`` whose square underflows -- is no
    move: the result is a :class:`StationaryTrajectory` at ``start`` facing
    ``heading0`` (else ``headingf``, else :data:`REST_HEADING`); a robot cannot
    turn on a flat plan that does not move, so ``headingf`` is then not reached.

    Parameters
    ----------
    start, goal : array_like, shape (2,)
    duration : float
        ``tf - t0``, s, > 0.
    t0 : float
        Start time, s.
    heading0, headingf : float, optional
        Heading at the start and at the goal, rad; ``None`` leaves that end's
        heading free (zero jerk there).
    jerk : float, optional
        Magnitude of the end jerk along a prescribed heading, m/s^3, > 0; used
        only with a heading. Default ``60 |pf - p0| / T^3``.

    Returns
    -------
    PolynomialTrajectory
        Degree 5 without headings, degree 7 with one or both; a
        :class:`StationaryTrajectory` when there is nothing to move.

    Raises
    ------
    ValueError
        If ``start`` or ``goal`` is not ``[x, y]``, or ``duration`` or
        ``jerk`` is not positive.
    """
    p0 = np.asarray(start, dtype=float)
    pf = np.asarray(goal, dtype=float)
    if p0.shape != (2,) or pf.shape != (2,):
        raise ValueError(f"start and goal must be [x, y], got {p0.tolist()} and {pf.tolist()}")
    T = check_positive("duration", duration)
    zeros = np.zeros(2)
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(pf))):
        raise ValueError("boundary conditions must be finite")
    move = float(np.hypot(*(pf - p0)))
    roundoff = 4.0 * np.finfo(float).eps * float(np.max(np.abs(np.concatenate([p0, pf]))))
    if move <= roundoff or move / T <= _SPEED_FLOOR:
        for name, h in (("heading0", heading0), ("headingf", headingf)):
            if h is not None:
                check_finite(name, h)
        facing = heading0 if heading0 is not None else headingf
        coefficients = np.zeros((2, 6))
        coefficients[:, 0] = p0
        return StationaryTrajectory(coefficients, t0, t0 + T,
                                    REST_HEADING if facing is None else float(facing))
    if heading0 is None and headingf is None:
        return PolynomialTrajectory.from_boundary(
            t0, t0 + T, np.stack([p0, zeros, zeros], 1), np.stack([pf, zeros, zeros], 1)
        )
    if jerk is None:
        jerk = 60.0 * move / T**3
    j = check_positive("jerk", jerk)

    def jerk_vec(h):
        return zeros if h is None else j * np.array([math.cos(h), math.sin(h)])

    return PolynomialTrajectory.from_boundary(
        t0,
        t0 + T,
        np.stack([p0, zeros, zeros, jerk_vec(heading0)], 1),
        np.stack([pf, zeros, zeros, jerk_vec(headingf)], 1),
    )


@dataclass(frozen=True)
class Feasibility:
    """Peaks of a trajectory against a robot's limits (see :func:`feasibility`).

    Parameters
    ----------
    peak_speed, peak_omega, peak_u_bar : float
        Peaks of ``|v|`` (m/s), ``|omega|`` (rad/s) and ``|u_bar|`` (m/s^2).
    peak_wheel_speed, wheel_speed_max : float
        Peak wheel speed and the robot's limit, rad/s.
    rest_times : ndarray
        Sample times where the trajectory is at rest, s.
    stretch_needed : float
        Time-stretch factor that makes the trajectory feasible (>= 1).
    """

    peak_speed: float
    peak_omega: float
    peak_u_bar: float
    peak_wheel_speed: float
    wheel_speed_max: float
    rest_times: np.ndarray
    stretch_needed: float

    @property
    def feasible(self) -> bool:
        """Peak wheel speed within the limit (to a relative 1e-9, for exact fits)."""
        return self.peak_wheel_speed <= self.wheel_speed_max * (1.0 + 1e-9)

    def __str__(self) -> str:
        rest = ", ".join(f"{t:.3g}" for t in self.rest_times) or "none"
        return (
            f"peak v = {self.peak_speed:.4f} m/s, peak |omega| = {self.peak_omega:.4f} rad/s, "
            f"peak |u_bar| = {self.peak_u_bar:.4f} m/s^2, peak wheel speed = "
            f"{self.peak_wheel_speed:.3f} / {self.wheel_speed_max:.3g} rad/s "
            f"({'feasible' if self.feasible else 'infeasible'}); v = 0 at t = {rest}"
        )


def feasibility(
    traj: PolynomialTrajectory,
    params: RobotParams | None = None,
    *,
    samples: int = 1501,
    direction: float = 1.0,
    rest_tol: float = 1e-9,
) -> Feasibility:
    """Peak speed, turn rate, acceleration and wheel speeds of a flat trajectory.

    ``rest_times`` lists the sample instants where ``|v| <= rest_tol`` (m/s)
    (the ends of a rest-to-rest motion; the flatness law is singular there).
    ``stretch_needed`` is the factor for :meth:`PolynomialTrajectory.stretched`
    that brings the peak wheel speed to the limit (1 if already feasible):
    wheel speeds scale exactly as ``1 / factor``.

    Parameters
    ----------
    traj : PolynomialTrajectory
    params : RobotParams, optional
        Default ``RobotParams()``.
    samples : int
        Number of evenly spaced samples over ``[t0, tf]``, >= 2.
    direction : {1, -1}
    rest_tol : float
        Speed below which a sample counts as rest, m/s.

    Returns
    -------
    Feasibility
    """
    p = RobotParams() if params is None else params
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    t = np.linspace(traj.t0, traj.tf, samples)
    state, inputs = traj.state(t, direction=direction)
    v, u_bar, omega = state[:, 3], inputs[:, 0], inputs[:, 1]
    wheels = np.abs(wheel_speeds(v, omega, p)).max(axis=-1)
    peak = float(wheels.max())
    stretch = max(1.0, peak / p.wheel_speed_max) if math.isfinite(p.wheel_speed_max) else 1.0
    return Feasibility(
        peak_speed=float(np.abs(v).max()),
        peak_omega=float(np.abs(omega).max()),
        peak_u_bar=float(np.abs(u_bar).max()),
        peak_wheel_speed=peak,
        wheel_speed_max=p.wheel_speed_max,
        rest_times=t[np.abs(v) <= rest_tol],
        stretch_needed=stretch,
    )


def fit_to_limits(
    traj: PolynomialTrajectory, params: RobotParams, **kwargs
) -> PolynomialTrajectory:
    """Stretch ``traj`` in time just enough for its wheel speeds to respect the limit.

    Parameters
    ----------
    traj : PolynomialTrajectory
    params : RobotParams
        The robot whose ``wheel_speed_max`` is to be respected.
    **kwargs
        Passed to :func:`feasibility`.

    Returns
    -------
    PolynomialTrajectory
        ``traj.stretched(factor)`` with the smallest sufficient factor (``traj``
        itself stretched by 1 if already feasible).
    """
    return traj.stretched(feasibility(traj, params, **kwargs).stretch_needed)
