"""The flat maps of the unicycle with dynamic extension (numpy only).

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
python-control boundary (:class:`flatlab.flatness.UnicycleFlatSystem`'s ``forward``,
``reverse``, ``output`` and the trajectories' ``eval``/``response``) the components
come **first**, ``(4,)`` or ``(4, n_times)``, as python-control's own systems have them.

This module imports numpy only, so the simulators and the command do not load
python-control; :mod:`flatlab.flatness` builds the ``control.flatsys.FlatSystem``
on these maps and re-exports them.
"""

from __future__ import annotations

import numpy as np

from .params import check_nonnegative

__all__ = [
    "state_to_flat",
    "flat_to_state",
    "heading_state",
    "check_direction",
    "reverse_parts",
    "wrap_angle",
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
    parts = reverse_parts(
        np.moveaxis(flag[..., 0, :], -1, 0),
        np.moveaxis(flag[..., 1, :], -1, 0),
        direction,
        heading_at_rest,
        atol,
        rtol,
    )
    return np.stack(parts[:4], axis=-1), np.stack(parts[4:], axis=-1)


def reverse_parts(fx, fy, direction, hint, atol, rtol):
    """The reverse map on components-first flags: ``fx[k]``, ``fy[k]`` the k-th derivatives.

    ``fx``, ``fy`` have shape ``(K, ...)`` (or ``(K,)``); returns the six arrays
    ``x, y, theta, v, u_bar, omega`` of shape ``(...)``. Arguments are already
    validated. Where every sample moves (the common case, and every sample
    python-control evaluates away from rest) the rest handling is skipped; its
    results are the same as the general branch's, which is the same arithmetic.

    Parameters
    ----------
    fx, fy : ndarray, shape (K, ...) or (K,)
        Derivatives 0..K-1 of the flat outputs x and y, components first.
    direction : {1, -1}
        Driving direction (:func:`check_direction`).
    hint : float or None
        ``heading_at_rest`` (see :func:`flat_to_state`).
    atol, rtol : float
        The rest test ``|F'| <= atol + rtol max(1, |F|)``.

    Returns
    -------
    tuple of ndarray
        ``x, y, theta, v, u_bar, omega``, each of shape ``(...)``.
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
        flip = (order >= 2) & (order % 2 == 0) & (np.abs(wrap_angle(theta - hint)) > np.pi / 2)
        theta = np.where(flip, wrap_angle(theta + np.pi), theta)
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


def wrap_angle(a):
    """Angles reduced to [-pi, pi).

    Parameters
    ----------
    a : array_like
        Angles, rad.

    Returns
    -------
    ndarray
        ``a`` modulo 2 pi, in [-pi, pi).
    """
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
