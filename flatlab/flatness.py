"""Differential flatness of the unicycle with dynamic extension.

The flat outputs are the position ``F = (x, y)`` (eq. 17). With the dynamic
extension ``dv/dt = u_bar`` (eq. 19) the state ``[x, y, theta, v]`` and inputs
``[u_bar, omega]`` follow from the flat flag ``(F, F', F'')``::

    theta = atan2(y', x')                (forward motion, v > 0)
    v     = sqrt(x'^2 + y'^2)
    u_bar = (x' x'' + y' y'') / v        = F'' . e_theta
    omega = (x' y'' - y' x'') / v^2      = F'' . e_perp / v

and conversely (forward map)::

    x' = v cos(theta),             y' = v sin(theta)
    x'' = u_bar cos(theta) - v omega sin(theta)
    y'' = u_bar sin(theta) + v omega cos(theta)

Errata: the paper's eq. (21) prints ``theta = atan(F1'/F2')`` (arguments
swapped, and ``atan`` loses the quadrant: it cannot tell forward from reverse
motion nor headings beyond +-pi/2); its eq. (22) prints ``y'' = u_bar sin(theta)
- v omega cos(theta)`` (sign slip). Both are verified in
``flatlab.derivations`` and ``tests/test_flatness.py``.

**Reverse motion.** ``direction = -1`` selects ``v < 0``: ``theta = atan2(-y', -x')``.

**At rest** (``|F'| = 0``) the heading is not a function of ``(F, F', F'')``.
:func:`flat_to_state` then takes it from the first higher derivative present in
the flag that is non-zero, ``F^(k)``: near a rest point the velocity behaves like
``F^(k) (t - t*)^(k-1) / (k-1)!``, so the heading tends to the direction of
``F^(k)`` when motion starts and, for even ``k``, to the opposite one when it ends
(a robot braking to a stop has ``F''`` against its heading). The flag alone cannot
tell the two apart; ``heading_at_rest`` resolves it (the candidate nearer to it is
taken) and is the heading itself where the whole flag vanishes. Without it the
start-of-motion limit is used, and 0 where nothing moves. At rest ``omega`` does
not enter the flag (``F'' = u_bar e_theta`` when ``v = 0``), so the reverse map
returns ``omega = 0`` there.

"At rest" is a relative test: ``|F'| <= rest_tol + rest_rtol * max(1, |F|)``,
so the round-off of a polynomial evaluated at the end of a long motion does
not count as motion (its direction would be noise).

Array layouts
-------------
flatlab's batch functions (:func:`state_to_flat`, :func:`flat_to_state`) put the
components on the **last** axis, ``(..., 4)``, as every flatlab array does. At the
python-control boundary (:class:`UnicycleFlatSystem`'s ``forward``, ``reverse``,
``output`` and the trajectories' ``eval``/``response``) the components come
**first**, ``(4,)`` or ``(4, n_times)``, as python-control's own systems have them.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
from control import flatsys

from .models import extended_rhs
from .params import check_finite, check_nonnegative

__all__ = [
    "state_to_flat",
    "flat_to_state",
    "check_direction",
    "UnicycleFlatSystem",
    "RestHeadingWarning",
    "FLAT_PARAMS",
    "REST_HEADING_TOL",
]


def state_to_flat(state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """Forward map: state ``[x, y, theta, v]`` and inputs ``[u_bar, omega]`` -> flat flag.

    Parameters
    ----------
    state : array_like, shape (..., 4)
    inputs : array_like, shape (..., 2)

    Returns
    -------
    ndarray, shape (..., 2, 3)
        ``flag[..., i, k]`` is the k-th time derivative of flat output i
        (i = 0 for x, 1 for y).
    """
    state = np.asarray(state, dtype=float)
    inputs = np.asarray(inputs, dtype=float)
    x, y, theta, v = np.moveaxis(state, -1, 0)
    u_bar, omega = np.moveaxis(inputs, -1, 0)
    c, s = np.cos(theta), np.sin(theta)
    fx = np.stack([x, v * c, u_bar * c - v * omega * s], axis=-1)
    fy = np.stack([y, v * s, u_bar * s + v * omega * c], axis=-1)
    return np.stack([fx, fy], axis=-2)


def flat_to_state(
    flag: np.ndarray,
    *,
    direction: float = 1.0,
    heading_at_rest: np.ndarray | float | None = None,
    rest_tol: float = 1e-12,
    rest_rtol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """Reverse map: flat flag -> state ``[x, y, theta, v]`` and inputs ``[u_bar, omega]``.

    Parameters
    ----------
    flag : array_like, shape (..., 2, K) with K >= 3
        Derivatives of (x, y) up to order K - 1.
    direction : {1, -1}
        Sign of the forward speed: 1 drives forwards, -1 in reverse.
    heading_at_rest : float or array_like, optional
        At rest: the heading where no derivative in the flag is non-zero, and,
        where the first non-zero one has even order, the choice between its
        direction (motion starting) and the opposite one (motion ending): the
        candidate nearer to ``heading_at_rest`` is taken. Default: the
        start-of-motion limit, and 0 where nothing moves.
    rest_tol, rest_rtol : float
        The robot is at rest where ``|F'| <= rest_tol + rest_rtol * max(1, |F|)``
        (m/s, with ``|F|`` in m), and a higher derivative counts as zero below
        the same threshold.

    Returns
    -------
    state : ndarray, shape (..., 4)
    inputs : ndarray, shape (..., 2)
        ``omega`` is 0 at rest: it does not enter the flag when ``v = 0``.

    Examples
    --------
    >>> flag = np.array([[1.0, 0.0, -0.3], [2.0, 0.0, 0.0]])  # at rest, braking towards +x
    >>> flat_to_state(flag)[0][2], flat_to_state(flag, heading_at_rest=0.1)[0][2]
    (np.float64(3.141592653589793), np.float64(0.0))
    """
    flag = np.asarray(flag, dtype=float)
    if flag.ndim < 2 or flag.shape[-2] != 2 or flag.shape[-1] < 3:
        raise ValueError(f"flag must have shape (..., 2, K) with K >= 3, got {flag.shape}")
    direction = check_direction(direction)
    atol = check_nonnegative("rest_tol", rest_tol)
    rtol = check_nonnegative("rest_rtol", rest_rtol)
    if heading_at_rest is not None:
        heading_at_rest = np.asarray(heading_at_rest, dtype=float)
        if not np.all(np.isfinite(heading_at_rest)):
            raise ValueError(f"heading_at_rest must be finite (rad), got {heading_at_rest!r}")
    parts = _reverse_parts(np.moveaxis(flag[..., 0, :], -1, 0), np.moveaxis(flag[..., 1, :], -1, 0),
                           direction, heading_at_rest, atol, rtol)
    return np.stack(parts[:4], axis=-1), np.stack(parts[4:], axis=-1)


def _reverse_parts(fx, fy, direction, hint, atol, rtol):
    """The reverse map on components-first flags: ``fx[k]``, ``fy[k]`` the k-th derivatives.

    ``fx``, ``fy`` have shape ``(K, ...)`` (or ``(K,)``); returns the six arrays
    ``x, y, theta, v, u_bar, omega`` of shape ``(...)``. Arguments are already
    validated. Where every sample moves (the common case, and every sample
    python-control evaluates away from rest) the rest handling is skipped; its
    results are the same as the general branch's, which is the same arithmetic.
    """
    px, py, dx, dy = fx[0], fy[0], fx[1], fy[1]
    radius, speed = np.hypot(fx[:2], fy[:2])  # |F|, |F'|: one call for both
    tol = atol + rtol * np.maximum(1.0, radius)
    moving = speed > tol
    if bool(moving) if moving.ndim == 0 else moving.all():
        # (-dy, -dx and -speed are direction * dy, ... exactly, without the products' cost)
        theta = np.arctan2(dy, dx) if direction > 0 else np.arctan2(-dy, -dx)
        v = speed if direction > 0 else -speed
        c, s = np.cos(theta), np.sin(theta)
        d2x, d2y = fx[2], fy[2]
        return px, py, theta, v, d2x * c + d2y * s, (d2y * c - d2x * s) / v
    # Heading: from F' where moving; at rest from the first non-zero higher derivative,
    # remembering its order (its parity decides whether the flag is ambiguous).
    hx, hy = dx, dy
    order = np.where(moving, 1, 0)
    for k in range(2, len(fx)):
        use = (order == 0) & (np.hypot(fx[k], fy[k]) > tol)
        hx = np.where(use, fx[k], hx)
        hy = np.where(use, fy[k], hy)
        order = np.where(use, k, order)
    defined = order > 0
    theta = np.arctan2(direction * hy, direction * hx)
    if hint is None:
        theta = np.where(defined, theta, 0.0)
    else:
        # Even order at rest: starting along F^(k) or stopping against it; take the nearer.
        flip = (order >= 2) & (order % 2 == 0) & (np.abs(_wrap(theta - hint)) > np.pi / 2)
        theta = np.where(flip, _wrap(theta + np.pi), theta)
        theta = np.where(defined, theta, hint)
    v = np.where(moving, direction * speed, 0.0)
    return (fx[0], fy[0], theta, v) + _heading_inputs(fx[2], fy[2], theta, v, moving)


def _heading_inputs(d2x, d2y, theta, v, moving):
    """``u_bar`` (``F''`` along the heading), ``omega`` (its normal part over ``v``; 0 at rest)."""
    c, s = np.cos(theta), np.sin(theta)
    u_bar = d2x * c + d2y * s
    cross = d2y * c - d2x * s
    return u_bar, np.where(moving, cross / np.where(moving, v, 1.0), 0.0)


def heading_state(flag, theta, v, moving) -> tuple[np.ndarray, np.ndarray]:
    """State and inputs of a flat flag once its heading and signed speed are known.

    The last step of :func:`flat_to_state`, shared with paths that choose the
    heading themselves (:meth:`flatlab.paths.FlatPath.state`): ``u_bar`` is the
    acceleration ``F''`` along the heading, ``omega`` its normal part over ``v``
    (0 where not ``moving``).

    Parameters
    ----------
    flag : ndarray, shape (..., 2, K), K >= 3
        ``(F, F', F'')`` of the two flat outputs.
    theta : ndarray, shape (...)
        Heading, rad.
    v : ndarray, shape (...)
        Signed speed, m/s (0 where not moving).
    moving : ndarray of bool, shape (...)
        Where the robot moves.

    Returns
    -------
    state : ndarray, shape (..., 4)
    inputs : ndarray, shape (..., 2)
    """
    u_bar, omega = _heading_inputs(flag[..., 0, 2], flag[..., 1, 2], theta, v, moving)
    state = np.stack([flag[..., 0, 0], flag[..., 1, 0], theta, v], axis=-1)
    return state, np.stack([u_bar, omega], axis=-1)


def check_direction(direction) -> int:
    """Validate a driving direction.

    Parameters
    ----------
    direction : {1, -1}
        1 drives forwards (``v > 0``), -1 in reverse.

    Returns
    -------
    int
        ``direction`` as 1 or -1.

    Raises
    ------
    ValueError
        For anything else (0.5, 0, True, a string, ...).
    """
    if isinstance(direction, bool | np.bool_) or direction not in (1, -1):
        raise ValueError(f"direction must be 1 (forward) or -1 (reverse), got {direction!r}")
    return int(direction)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class RestHeadingWarning(UserWarning):
    """A rest-to-rest request whose headings the planned motion cannot meet.

    Issued by :meth:`UnicycleFlatSystem.check_rest_to_rest` (and so by
    ``control.flatsys.point_to_point`` on a :class:`UnicycleFlatSystem`).

    Parameters
    ----------
    *args, **kwargs
        The message, as for any ``Warning``.
    """


#: Largest heading difference (rad) between a rest state and the straight line it is left
#: along that does not warn: replayed from the requested heading, a move of length L then
#: misses its goal by about L * 1e-6, a millionth of the move.
REST_HEADING_TOL = 1e-6

#: Keys of :attr:`UnicycleFlatSystem.params` (python-control's ``params`` dict).
FLAT_PARAMS = ("heading_at_rest",)


class UnicycleFlatSystem(flatsys.FlatSystem):
    """The dynamically extended unicycle as a ``control.flatsys.FlatSystem``.

    States ``x, y, theta, v``; inputs ``u_bar, omega``; outputs the full state
    ``x, y, theta, v`` (the output function returns the state, so
    ``control.input_output_response``, ``control.linearize`` and
    ``SystemTrajectory.response`` see 4 outputs); flat outputs ``x, y`` with
    flags of length 3. Works with ``control.flatsys.point_to_point`` and
    ``solve_flat_ocp``. Arrays at this boundary are python-control's: components
    first, ``(4,)`` or ``(4, n_times)``.

    Parameters
    ----------
    direction : {1, -1}, default 1
        Driving direction used by the reverse map (-1: ``v < 0``).
    heading_at_rest : float, optional
        Default of the ``heading_at_rest`` parameter: the heading the reverse map
        returns where the flag does not define one (see :func:`flat_to_state`).
        Without it: the start-of-motion limit, 0 where nothing moves.
    rest_tol, rest_rtol : float
        Rest test of the reverse map, ``|F'| <= rest_tol + rest_rtol max(1, |F|)``.
    params : dict, optional
        python-control parameters; the only key used is ``"heading_at_rest"``
        (overrides the argument of the same name). Parameters given to
        ``point_to_point``, ``forward`` or ``reverse`` override these in turn.
    name : str, optional
        System name (python-control's default naming when None).
    **kwargs
        Other keyword arguments of ``control.nlsys`` (e.g. ``dt``).

    Raises
    ------
    ValueError
        For a direction other than 1 or -1, a non-finite heading or negative
        tolerances. Other ``params`` keys are ignored (python-control hands one
        ``params`` dict to every subsystem of an interconnection).

    Examples
    --------
    >>> import control.flatsys as fs
    >>> sys = UnicycleFlatSystem()
    >>> traj = fs.point_to_point(sys, 15.0, [0, 0, 0.3, 0], [0, 0], [1.5, 0.5, 0.3, 0], [0, 0],
    ...                          basis=fs.PolyFamily(6), params={"heading_at_rest": 0.3})
    >>> x, u = traj.eval([0.0, 7.5, 15.0])
    >>> x.shape, np.round(x[2], 4)
    ((4, 3), array([0.3   , 0.3218, 0.3   ]))
    """

    def __init__(
        self,
        direction: float = 1,
        *,
        heading_at_rest: float | None = None,
        rest_tol: float = 1e-12,
        rest_rtol: float = 1e-10,
        params: dict | None = None,
        name: str | None = "unicycle_flat",
        **kwargs,
    ) -> None:
        self.direction = check_direction(direction)
        self.rest_tol = check_nonnegative("rest_tol", rest_tol)
        self.rest_rtol = check_nonnegative("rest_rtol", rest_rtol)
        merged = _check_flat_params({"heading_at_rest": heading_at_rest}, "")
        merged.update(_check_flat_params(params, "params"))
        for key in ("inputs", "outputs", "states"):
            if key in kwargs:
                raise ValueError(
                    f"{key} of UnicycleFlatSystem are fixed, got {key}={kwargs[key]!r}"
                )
        super().__init__(
            self.forward,
            self.reverse,
            updfcn=lambda t, x, u, params: extended_rhs(x, u),
            inputs=["u_bar", "omega"],
            outputs=["x", "y", "theta", "v"],
            states=["x", "y", "theta", "v"],
            params=merged,
            name=name,
            **kwargs,
        )
        # The outputs are the state. python-control's FlatSystem would install its
        # flat-output function (x, y only); an nlsys whose ``outfcn`` is None outputs
        # its state, which is what create_statefbk_iosystem checks for.
        self.outfcn = None
        self._rest_boundary = None  # see _check_rest_boundary

    def _hint(self, params):
        """``heading_at_rest`` of ``params`` (validated) if given there, else the system's."""
        if params is not None:
            if not isinstance(params, dict):
                raise ValueError(f"params must be a dict, got {type(params).__name__}")
            if "heading_at_rest" in params:
                h = params["heading_at_rest"]
                return None if h is None else check_finite("params['heading_at_rest']", h)
        return self.params.get("heading_at_rest")

    def forward(self, x, u, params=None):
        """Flat flag of a state and input (python-control's ``forward``).

        Mapping a state at rest with ``u_bar = 0`` drops its heading (it does not
        enter the flag). When two such states are mapped one after the other by
        the same caller with the same ``params`` (as ``point_to_point`` maps its
        boundary states), and a straight line between them cannot meet their
        headings, a :class:`RestHeadingWarning` says so (see
        :meth:`check_rest_to_rest`).

        Parameters
        ----------
        x : array_like, shape (4,) or (4, n)
            ``[x, y, theta, v]``, components first.
        u : array_like, shape (2,) or (2, n)
            ``[u_bar, omega]``.
        params : dict, optional
            ``heading_at_rest`` is validated; the map itself has no parameters.

        Returns
        -------
        zflag : list of 2 ndarrays, each shape (3,) or (3, n)
            ``zflag[i][k]``: k-th derivative of flat output i (x, then y).
        """
        self._hint(params)
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.shape[:1] != (4,) or u.shape[:1] != (2,) or x.shape[1:] != u.shape[1:]:
            raise ValueError(
                "x must have shape (4,) or (4, n) and u (2,) or (2, n), "
                f"got {x.shape} and {u.shape}"
            )
        px, py, theta, v = x
        u_bar, omega = u
        c, s = np.cos(theta), np.sin(theta)
        vw = v * omega
        zflag = [np.array([px, v * c, u_bar * c - vw * s]),
                 np.array([py, v * s, u_bar * s + vw * c])]
        # (|x| + |y| bounds the rest test's max(1, |F|) - 1: a cheap filter before the test)
        if x.ndim == 1 and abs(v) <= self.rest_tol + self.rest_rtol * (1.0 + abs(px) + abs(py)):
            self._check_rest_boundary(x, zflag, params)
        else:
            self._rest_boundary = None
        return zflag

    def reverse(self, zflag, params=None):
        """State and input of a flat flag (python-control's ``reverse``).

        Parameters
        ----------
        zflag : sequence of 2 array_like, each shape (K,) or (K, n), K >= 3
            Derivatives of x and of y.
        params : dict, optional
            ``{"heading_at_rest": theta}`` overrides the system's
            :attr:`params` (see :func:`flat_to_state` for its meaning).

        Returns
        -------
        x : ndarray, shape (4,) or (4, n)
            ``[x, y, theta, v]``.
        u : ndarray, shape (2,) or (2, n)
            ``[u_bar, omega]``; ``omega = 0`` at rest.
        """
        if len(zflag) != 2:
            raise ValueError(f"zflag must hold 2 flat outputs (x, y), got {len(zflag)}")
        zx = np.asarray(zflag[0], dtype=float)
        zy = np.asarray(zflag[1], dtype=float)
        if zx.shape != zy.shape:
            raise ValueError(
                f"zflag[0] and zflag[1] must have the same shape, got {zx.shape} and {zy.shape}"
            )
        if zx.ndim not in (1, 2) or zx.shape[0] < 3:
            raise ValueError(
                f"zflag[i] must have shape (K,) or (K, n) with K >= 3, got {zx.shape}"
            )
        x, y, theta, v, u_bar, omega = _reverse_parts(
            zx, zy, self.direction, self._hint(params), self.rest_tol, self.rest_rtol
        )
        return np.array([x, y, theta, v]), np.array([u_bar, omega])

    def check_rest_to_rest(self, x0, xf, params=None, *, stacklevel: int = 2) -> bool:
        """Warn if a rest-to-rest plan between ``x0`` and ``xf`` cannot keep their headings.

        Between two states at rest with zero inputs (``v = 0``, ``u_bar = 0``)
        the flat flag fixes the positions only: the headings do not enter it.
        Such a plan (``point_to_point`` with zero end inputs, the quintic of
        :func:`flatlab.trajectory.rest_to_rest`) runs along the straight line,
        so it meets the headings only if they are the line's (turned by pi when
        ``direction = -1``); otherwise the trajectory reads ``heading_at_rest``
        (or 0) at the ends, the line's heading between them, and a robot
        started with the requested heading does not reach the goal.

        Parameters
        ----------
        x0, xf : array_like, shape (4,)
            Start and goal ``[x, y, theta, v]``.
        params : dict, optional
            As for :meth:`reverse` (its ``heading_at_rest`` is named in the message).
        stacklevel : int
            Passed to ``warnings.warn``.

        Returns
        -------
        bool
            True if a :class:`RestHeadingWarning` was issued: a heading differs
            from the line's by more than :data:`REST_HEADING_TOL`. Two states at
            one point with different headings also warn (the plan cannot turn
            at rest).
        """
        p0 = np.asarray(x0, dtype=float)[:3]
        pf = np.asarray(xf, dtype=float)[:3]
        d = pf[:2] - p0[:2]
        length = float(np.hypot(d[0], d[1]))
        if length > self._rest_tolerance(pf):
            line = float(np.arctan2(self.direction * d[1], self.direction * d[0]))
            miss = [abs(float(_wrap(h - line))) for h in (p0[2], pf[2])]
            where = f"the straight line's heading {line:.6g} rad"
        else:
            line = float(p0[2])
            miss = [0.0, abs(float(_wrap(pf[2] - p0[2])))]
            where = "a plan that does not move (it cannot turn at rest)"
        if max(miss) <= REST_HEADING_TOL:
            return False
        hint = self._hint(params)
        ends = "0" if hint is None else f"heading_at_rest = {hint:.6g}"
        warnings.warn(
            f"rest-to-rest plan from {p0[:2].tolist()} heading {p0[2]:.6g} rad to "
            f"{pf[:2].tolist()} heading {pf[2]:.6g} rad: at rest with zero inputs the heading "
            f"is not in the flat flag, and the plan follows {where}, so the requested headings "
            f"are not met (the trajectory reads {ends} at the ends). Request the line's heading "
            f"(and pass params={{'heading_at_rest': {line:.6g}}} so that the rest samples read "
            "it), or plan the turn with the degree-7 flatlab.trajectory.rest_to_rest(start, goal, "
            "duration, heading0=..., headingf=...).",
            RestHeadingWarning,
            stacklevel=stacklevel + 1,
        )
        return True

    def _rest_tolerance(self, x):
        return self.rest_tol + self.rest_rtol * max(1.0, float(np.hypot(x[0], x[1])))

    def _check_rest_boundary(self, x, zflag, params) -> None:
        """Pair consecutive rest boundaries mapped by one caller, and check the pair."""
        tol = self._rest_tolerance(x)
        if not (abs(x[3]) <= tol and np.hypot(zflag[0][2], zflag[1][2]) <= tol):
            # moving, or F'' carries the heading
            self._rest_boundary = None
            return
        # point_to_point maps x0, then xf, from two places in one frame with one params
        # dict: the same frame object, a later instruction, the same params.
        try:
            caller = sys._getframe(2)
        except ValueError:  # called from the outermost frame: no caller to pair with
            self._rest_boundary = None
            return
        mark = (id(caller), caller.f_code, caller.f_lasti, id(params))
        prev = self._rest_boundary
        self._rest_boundary = (mark, x.copy())
        if prev is None or params is None:
            return
        (fid, code, lasti, pid), x0 = prev
        if (fid, code, pid) == mark[:2] + mark[3:] and lasti < mark[2]:
            self._rest_boundary = None
            self.check_rest_to_rest(x0, x, params, stacklevel=4)


def _check_flat_params(params, where: str) -> dict:
    """``params`` as a dict of known keys with valid values (None and {} allowed)."""
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise ValueError(f"{where} must be a dict, got {type(params).__name__}")
    out = {}
    for key, value in params.items():
        if key not in FLAT_PARAMS:
            continue  # python-control passes one params dict to every subsystem
        if value is not None:
            value = check_finite(f"{where}['{key}']" if where else key, value)
        out[key] = value
    return out
