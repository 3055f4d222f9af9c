"""python-control trajectories as flatlab plans: ``as_flat_path``.

A ``SystemTrajectory`` planned with python-control (``point_to_point``, ``solve_flat_ocp``), or
anything with ``eval(t) -> (x, u)``, wrapped as a :class:`~flatlab.paths.FlatPath` that the
simulators (:func:`flatlab.simulate.simulate_tracking`) and the python-control controller
(:func:`flatlab.ctsys.trajectory_reference`) take. Re-exported by :mod:`flatlab.ctsys`.
"""

from __future__ import annotations

import math

import numpy as np

from .flatmaps import check_direction, flat_to_state, state_to_flat
from .params import check_finite

__all__ = ["as_flat_path", "flat_path", "BasisTrajectoryPath", "EvalTrajectoryPath"]

# --- python-control trajectories as flatlab paths ------------------------------------------------


def _basis_degree(basis, var: int) -> int:
    """Highest non-vanishing derivative order of flat output ``var`` in ``basis``."""
    degree = getattr(basis, "degree", None)
    if isinstance(degree, list | tuple):  # BSplineFamily: one degree per variable
        return int(degree[var if len(degree) > 1 else 0])
    # PolyFamily(N) and BezierFamily(N) span the polynomials of degree N - 1
    return int(basis.var_ncoefs(var)) - 1


class _PlannedPath:
    """What the two python-control adapters share: horizon, hold outside it, FlatPath members."""

    def __init__(self, t0, tf, sign: int) -> None:
        if t0 is None and tf is not None:
            t0 = 0.0  # python-control's default initial_time
        self.t0 = None if t0 is None else check_finite("t0", t0)
        self.tf = None if tf is None else check_finite("tf", tf)
        if self.t0 is not None and self.tf is not None and not self.tf > self.t0:
            raise ValueError(f"tf must be greater than t0 = {self.t0}, got {self.tf}")
        self.sign = sign

    def _horizon(self) -> tuple[float, float]:
        if self.t0 is None or self.tf is None:
            raise ValueError(
                "this trajectory does not record its time interval: give tf (and t0) to "
                "flatlab.ctsys.as_flat_path (point_to_point's timepts[0], timepts[-1])"
            )
        return self.t0, self.tf

    @property
    def duration(self) -> float:
        t0, tf = self._horizon()
        return tf - t0

    @property
    def speed_scale(self) -> float:
        t0, tf = self._horizon()
        d1 = self.flag(np.linspace(t0, tf, 257), 1)[..., 1]
        peak = float(np.max(np.hypot(d1[..., 0], d1[..., 1])))
        return peak if peak > 0 else 1.0

    def flag(self, t, order: int = 2) -> np.ndarray:
        """Values and derivatives of the flat outputs ``(x, y)`` at ``t``.

        Outside ``[t0, tf]`` (when known) the plan holds its boundary position
        and velocity, as :class:`~flatlab.trajectory.PolynomialTrajectory` does.

        Parameters
        ----------
        t : float or array_like
            Times, s.
        order : int
            Highest derivative returned, >= 0.

        Returns
        -------
        ndarray, shape ``t.shape + (2, order + 1)``
            ``flag[..., i, k]``: k-th derivative of output i (x, then y).
        """
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0:
            raise ValueError(f"order must be an integer >= 0, got {order!r}")
        t = np.asarray(t, dtype=float)
        if self.t0 is None or self.tf is None:
            return self._flag(t, order)
        inside = np.clip(t, self.t0, self.tf)
        out = self._flag(inside, max(order, 1))
        dt_out = t - inside
        out[..., 0] += dt_out[..., None] * out[..., 1]
        out[..., 2:] *= (dt_out == 0)[..., None, None]
        return out[..., : order + 1]

    def __call__(self, t) -> np.ndarray:
        """Flat outputs at ``t``, shape ``t.shape + (2,)``."""
        return self.flag(t, 0)[..., 0]

    def direction(self, t) -> np.ndarray:
        """Driving sign of the plan (its system's ``direction``; +1 without one)."""
        return np.full(np.shape(t), float(self.sign))

    def stopping(self, t) -> np.ndarray:
        """Where the plan comes to rest: at and after ``tf``, as a polynomial plan."""
        return np.asarray(t, dtype=float) >= self._horizon()[1]

    def guard_direction(self, t) -> np.ndarray:
        """The start-up guard's direction: the plan's sign in the first half of ``[t0, tf]``."""
        t0, tf = self._horizon()
        t = np.asarray(t, dtype=float)
        return np.where((t >= t0) & (t < 0.5 * (t0 + tf)), float(self.sign), 0.0)


# python-control's least-squares coefficients meet their end conditions only to about 1e-9 of
# the move for an unscaled polynomial basis (its matrix has condition ~ T^N): a speed below
# this fraction of the peak is rest, and a derivative whose displacement over the plan is below
# it of the move's is such a residual, not a direction (true leading terms are of the move's size).
_RESIDUAL = 1e-6


class BasisTrajectoryPath(_PlannedPath):
    """A python-control ``SystemTrajectory`` as a flatlab plan (:class:`~flatlab.paths.FlatPath`).

    The flat outputs are evaluated from the trajectory's coefficients and basis,
    ``z_i^(k)(t) = sum_j coeffs[i][j] basis.eval_deriv(j, k, t, var=i)``, so every
    derivative order is exact (not limited to the trajectory's ``flaglen``).
    The flat outputs must be the position ``(x, y)``, as for
    :class:`~flatlab.flatness.UnicycleFlatSystem`.

    Parameters
    ----------
    traj : control.flatsys.SystemTrajectory
        From ``point_to_point`` or ``solve_flat_ocp``: ``basis``, ``coeffs`` (2
        flat outputs) and ``system`` (whose ``direction``, if any, is the
        driving sign).
    t0, tf : float, optional
        The plan's time interval, s (python-control does not store it: the first
        and last of the ``timepts`` given to the planner; ``t0`` defaults to 0,
        python-control's default, when ``tf`` is given). Default: a B-spline
        basis's first and last breakpoints; otherwise unknown, and then the
        basis is evaluated at any ``t`` and the members that need the interval
        (``duration``, ``state``, ``speed_scale``) raise ``ValueError``.

    Raises
    ------
    ValueError
        If ``traj`` does not have 2 flat outputs, or ``tf <= t0``.
    """

    def __init__(self, traj, t0: float | None = None, tf: float | None = None) -> None:
        coeffs = [np.asarray(c, dtype=float) for c in traj.coeffs]
        if len(coeffs) != 2:
            raise ValueError(
                f"traj must have 2 flat outputs (x, y), got {len(coeffs)} coefficient vectors"
            )
        basis = traj.basis
        if (t0 is None or tf is None) and hasattr(basis, "breakpoints"):
            bp = np.asarray(basis.breakpoints, dtype=float)
            t0 = float(bp.min()) if t0 is None else t0
            tf = float(bp.max()) if tf is None else tf
        system = getattr(traj, "system", None)
        super().__init__(t0, tf, int(getattr(system, "direction", 1)))
        self.traj = traj
        self.basis = basis
        self.coeffs = coeffs
        self._degrees = [_basis_degree(basis, i) for i in range(2)]
        params = getattr(traj, "params", None) or {}
        self.heading_at_rest = params.get("heading_at_rest")

    @property
    def degree(self) -> int:
        """Highest derivative order the basis carries."""
        return max(self._degrees)

    def _flag(self, t: np.ndarray, order: int) -> np.ndarray:
        out = np.zeros(t.shape + (2, order + 1))
        for i, c in enumerate(self.coeffs):
            for k in range(min(order, self._degrees[i]) + 1):
                out[..., i, k] = sum(c[j] * self.basis.eval_deriv(j, k, t, var=i)
                                     for j in range(c.size))
        return out

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """State ``[x, y, theta, v]`` and inputs ``[u_bar, omega]`` (components last).

        As :meth:`flatlab.trajectory.PolynomialTrajectory.state`: at rest the
        heading is the limit of the direction of motion at the nearer end
        (from the first derivative that does not vanish there), so the ends of
        a rest-to-rest plan carry the headings it leaves and arrives with; a
        plan that never moves faces its ``heading_at_rest`` parameter (else 0).

        Parameters
        ----------
        t : array_like
            Times, s.
        direction : {1, -1}
            Multiplies the plan's own driving sign.

        Returns
        -------
        state : ndarray, shape ``t.shape + (4,)``
        inputs : ndarray, shape ``t.shape + (2,)``
        """
        sign = check_direction(direction) * self.sign
        t0, tf = self._horizon()
        t = np.asarray(t, dtype=float)
        tol = _RESIDUAL * self.speed_scale
        state, inputs = flat_to_state(self.flag(t, 2), direction=sign, rest_tol=tol)
        h0, hf = (self._end_heading(t0, sign, False), self._end_heading(tf, sign, True))
        at_rest = np.abs(state[..., 3]) <= tol
        state[..., 2] = np.where(at_rest, np.where(t >= 0.5 * (t0 + tf), hf, h0), state[..., 2])
        state[..., 3] = np.where(at_rest, 0.0, state[..., 3])
        return state, inputs

    def _end_heading(self, t_end: float, sign: int, end: bool) -> float:
        """Limit of the heading at a rest end: along ``F^(k)``, ``(-1)^(k-1) F^(k)`` at the end."""
        T = self.duration
        flag = self.flag(t_end, max(self.degree, 1))
        # A derivative counts if its displacement |F^(k)| T^k / k! is above _RESIDUAL of the move's.
        scale = _RESIDUAL * self.speed_scale * T
        for k in range(1, flag.shape[-1]):
            dk = flag[:, k]
            if np.hypot(dk[0], dk[1]) * T**k / math.factorial(k) > scale:
                s = sign * ((-1.0) ** (k - 1) if end else 1.0)
                return math.atan2(s * dk[1], s * dk[0])
        return 0.0 if self.heading_at_rest is None else float(self.heading_at_rest)


class EvalTrajectoryPath(_PlannedPath):
    """Any trajectory with ``eval(t) -> (x, u)`` as a flatlab plan (a ``FlatPath``).

    ``eval`` must return python-control's layout for the unicycle: ``x`` of
    shape ``(4, n)`` (``[x, y, theta, v]``) and ``u`` of shape ``(2, n)``
    (``[u_bar, omega]``). The flat flag ``(F, F', F'')`` then follows from the
    forward map (:func:`flatlab.flatness.state_to_flat`), exactly, so orders
    above 2 are not available (the tracking law needs 2).

    Parameters
    ----------
    traj : object
        With ``eval(t)``, ``t`` a 1-D array of times.
    t0, tf : float, optional
        The plan's time interval, s. Default ``traj.t0``, ``traj.tf`` if it has
        them; otherwise unknown (see :class:`BasisTrajectoryPath`).

    Raises
    ------
    ValueError
        If ``tf <= t0``, or (on use) ``eval`` returns other shapes.
    """

    degree = 2

    def __init__(self, traj, t0: float | None = None, tf: float | None = None) -> None:
        t0 = getattr(traj, "t0", None) if t0 is None else t0
        tf = getattr(traj, "tf", None) if tf is None else tf
        super().__init__(t0, tf, 1)
        self.traj = traj

    def _eval(self, t: np.ndarray):
        flat = np.atleast_1d(t).ravel()
        x, u = self.traj.eval(flat)
        x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
        if x.shape != (4, flat.size) or u.shape != (2, flat.size):
            raise ValueError(
                f"traj.eval(t) must return x of shape (4, {flat.size}) and u of shape "
                f"(2, {flat.size}), got {x.shape} and {u.shape}"
            )
        return x.T.reshape(t.shape + (4,)), u.T.reshape(t.shape + (2,))

    def _flag(self, t: np.ndarray, order: int) -> np.ndarray:
        if order > 2:
            raise ValueError(
                f"order must be <= 2 for a trajectory known through eval (x, u), got {order}"
            )
        return state_to_flat(*self._eval(t))[..., : order + 1]

    def state(self, t, *, direction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The trajectory's own state and inputs (components last).

        Parameters
        ----------
        t : array_like
            Times, s (clipped to ``[t0, tf]`` when known, the plan then at rest).
        direction : {1, -1}
            -1 reads the same flat path driven the other way: heading + pi,
            ``v`` and ``u_bar`` negated, ``omega`` kept.

        Returns
        -------
        state : ndarray, shape ``t.shape + (4,)``
        inputs : ndarray, shape ``t.shape + (2,)``
        """
        sign = check_direction(direction)
        t = np.asarray(t, dtype=float)
        if self.t0 is not None and self.tf is not None:
            t = np.clip(t, self.t0, self.tf)
        state, inputs = self._eval(t)
        if sign < 0:
            state[..., 2] = np.mod(state[..., 2], 2 * np.pi) - np.pi
            state[..., 3] *= -1.0
            inputs[..., 0] *= -1.0
        return state, inputs


def flat_path(traj, t0=None, tf=None, duration=None, *, strict: bool):
    """:func:`as_flat_path` of one trajectory; ``strict``: its time interval must be known.

    Parameters
    ----------
    traj : trajectory
    t0, tf, duration : float, optional
        As :func:`as_flat_path`.
    strict : bool
        Raise when the interval is unknown (else it is left open until first use).

    Returns
    -------
    FlatPath
    """
    if hasattr(traj, "flag"):
        return traj
    if all(hasattr(traj, a) for a in ("basis", "coeffs", "flaglen")):
        path = BasisTrajectoryPath(traj, t0, tf)
    elif callable(getattr(traj, "eval", None)):
        path = EvalTrajectoryPath(traj, t0, tf)
    else:
        raise ValueError(
            "traj must be a flatlab plan (with flag(t, order)), a python-control "
            "SystemTrajectory, or have eval(t) -> (x, u); got "
            f"{type(traj).__name__}"
        )
    if path.tf is None and duration is not None:
        path.t0 = 0.0 if path.t0 is None else path.t0
        path.tf = path.t0 + check_finite("duration", duration)
        if not path.tf > path.t0:
            raise ValueError(f"duration must be positive, got {duration!r}")
    if strict:
        path._horizon()
    return path


def as_flat_path(traj, *, t0: float | None = None, tf: float | None = None,
                 duration: float | None = None):
    """A trajectory as the flatlab plan the simulators and controllers take.

    - a flatlab plan (anything with ``flag(t, order)``: a
      :class:`~flatlab.trajectory.PolynomialTrajectory`, a path of
      :mod:`flatlab.paths`) is returned as it is;
    - a python-control ``SystemTrajectory`` (``point_to_point``,
      ``solve_flat_ocp``) becomes a :class:`BasisTrajectoryPath`: its flag comes
      from its coefficients and basis, exact at every order;
    - anything else with ``eval(t) -> (x, u)`` (the unicycle's state and
      input, components first) becomes an :class:`EvalTrajectoryPath`: its flag
      comes from the forward map, up to order 2.

    Any other iterable of trajectories gives a list (one plan per robot).

    Parameters
    ----------
    traj : trajectory or sequence of trajectories
    t0, tf : float, optional
        Time interval of a python-control trajectory, s (it does not store one;
        a B-spline basis's breakpoints give it).
    duration : float, optional
        Where the interval is not known otherwise: ``tf = t0 + duration``,
        ``t0`` 0 unless given (python-control's default ``initial_time``).

    Returns
    -------
    FlatPath or list of FlatPath

    Raises
    ------
    ValueError
        For an object of none of these kinds, or when the interval of a
        python-control trajectory is not known (give ``tf`` or ``duration``).

    Examples
    --------
    >>> import control.flatsys as fs
    >>> from flatlab.flatness import UnicycleFlatSystem
    >>> h = np.arctan2(0.5, 1.5)
    >>> traj = fs.point_to_point(UnicycleFlatSystem(), [0, 15], [0, 0, h, 0], [0, 0],
    ...                          [1.5, 0.5, h, 0], [0, 0], basis=fs.PolyFamily(6))
    >>> path = as_flat_path(traj, tf=15)
    >>> np.round(path(7.5), 6), np.round(path.state(15.0)[0][2], 6)
    (array([0.75, 0.25]), np.float64(0.321751))
    """
    single = (hasattr(traj, "flag") or hasattr(traj, "coeffs")
              or callable(getattr(traj, "eval", None)))
    if not single and hasattr(traj, "__iter__"):  # one plan per robot
        return [as_flat_path(tr, t0=t0, tf=tf, duration=duration) for tr in traj]
    return flat_path(traj, t0, tf, duration, strict=True)
