"""The unicycle with dynamic extension as a python-control flat system.

:class:`UnicycleFlatSystem` is a ``control.flatsys.FlatSystem`` whose ``forward``
and ``reverse`` are the flat maps of :mod:`flatlab.flatmaps` (:func:`state_to_flat`,
:func:`flat_to_state`, re-exported here). The maps themselves, the paper's errata in
eqs. (21)-(22), reverse motion and the heading at rest are documented there.
Importing this module imports python-control; the simulators and the command use
:mod:`flatlab.flatmaps` and do not.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
from control import flatsys

from .flatmaps import (
    check_direction,
    flat_to_state,
    heading_state,
    reverse_parts,
    state_to_flat,
    wrap_angle,
)
from .models import extended_rhs
from .params import check_finite, check_nonnegative

__all__ = [
    "state_to_flat",
    "flat_to_state",
    "heading_state",
    "check_direction",
    "UnicycleFlatSystem",
    "RestHeadingWarning",
    "FLAT_PARAMS",
    "REST_HEADING_TOL",
]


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
        zflag = [
            np.array([px, v * c, u_bar * c - vw * s]),
            np.array([py, v * s, u_bar * s + vw * c]),
        ]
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
            raise ValueError(f"zflag[i] must have shape (K,) or (K, n) with K >= 3, got {zx.shape}")
        x, y, theta, v, u_bar, omega = reverse_parts(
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
            miss = [abs(float(wrap_angle(h - line))) for h in (p0[2], pf[2])]
            where = f"the straight line's heading {line:.6g} rad"
        else:
            line = float(p0[2])
            miss = [0.0, abs(float(wrap_angle(pf[2] - p0[2])))]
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
