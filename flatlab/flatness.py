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
the flag that is non-zero (the limit of the heading as motion starts from rest),
sets ``omega = 0`` and ``u_bar = F'' . e_theta``. Supply the heading explicitly
with ``heading_at_rest`` when the flag does not contain it.
"""

from __future__ import annotations

import numpy as np
from control import flatsys

from .models import extended_rhs

__all__ = ["state_to_flat", "flat_to_state", "UnicycleFlatSystem"]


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
) -> tuple[np.ndarray, np.ndarray]:
    """Reverse map: flat flag -> state ``[x, y, theta, v]`` and inputs ``[u_bar, omega]``.

    Parameters
    ----------
    flag : array_like, shape (..., 2, K) with K >= 3
        Derivatives of (x, y) up to order K - 1.
    direction : {1, -1}
        Sign of the forward speed: 1 drives forwards, -1 in reverse.
    heading_at_rest : float or array_like, optional
        Heading used where ``|F'| <= rest_tol`` and no higher derivative in the
        flag is non-zero. Default 0.
    rest_tol : float
        Speed (m/s) below which the robot counts as at rest.

    Returns
    -------
    state : ndarray, shape (..., 4)
    inputs : ndarray, shape (..., 2)
    """
    flag = np.asarray(flag, dtype=float)
    if flag.ndim < 2 or flag.shape[-2] != 2 or flag.shape[-1] < 3:
        raise ValueError(f"flag must have shape (..., 2, K) with K >= 3, got {flag.shape}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 (forward) or -1 (reverse), got {direction!r}")
    d1 = flag[..., :, 1]
    d2 = flag[..., :, 2]
    speed = np.hypot(d1[..., 0], d1[..., 1])
    moving = speed > rest_tol
    # Heading: from F' where moving; at rest from the first non-zero higher derivative.
    hx, hy = d1[..., 0].copy(), d1[..., 1].copy()
    for k in range(2, flag.shape[-1]):
        dk = flag[..., :, k]
        use = (np.hypot(hx, hy) <= rest_tol) & (np.hypot(dk[..., 0], dk[..., 1]) > rest_tol)
        hx = np.where(use, dk[..., 0], hx)
        hy = np.where(use, dk[..., 1], hy)
    defined = np.hypot(hx, hy) > rest_tol
    theta = np.arctan2(direction * hy, direction * hx)
    fallback = 0.0 if heading_at_rest is None else heading_at_rest
    theta = np.where(defined, theta, fallback)
    c, s = np.cos(theta), np.sin(theta)
    v = direction * speed
    u_bar = d2[..., 0] * c + d2[..., 1] * s
    cross = d2[..., 1] * c - d2[..., 0] * s
    omega = np.where(moving, cross / np.where(moving, v, 1.0), 0.0)
    state = np.stack([flag[..., 0, 0], flag[..., 1, 0], theta, v], axis=-1)
    return state, np.stack([u_bar, omega], axis=-1)


class UnicycleFlatSystem(flatsys.FlatSystem):
    """The dynamically extended unicycle as a ``control.flatsys.FlatSystem``.

    States ``x, y, theta, v``; inputs ``u_bar, omega``; flat outputs ``x, y``
    with flags of length 3. Works with ``control.flatsys.point_to_point``.

    Parameters
    ----------
    direction : {1, -1}
        Driving direction used by the reverse map.
    name : str

    Examples
    --------
    >>> import control.flatsys as fs
    >>> sys = UnicycleFlatSystem()
    >>> traj = fs.point_to_point(sys, 15.0, [0, 0, 0.3, 0], [0, 0], [1.5, 0.5, 0.3, 0], [0, 0],
    ...                          basis=fs.PolyFamily(6))
    >>> x, u = traj.eval([0.0, 7.5, 15.0])
    >>> x.shape
    (4, 3)
    """

    def __init__(self, direction: float = 1.0, name: str = "unicycle_flat") -> None:
        self.direction = direction
        super().__init__(
            self._forward,
            self._reverse,
            updfcn=lambda t, x, u, params: extended_rhs(x, u),
            inputs=["u_bar", "omega"],
            outputs=["x", "y", "theta", "v"],
            states=["x", "y", "theta", "v"],
            name=name,
        )

    def _forward(self, x, u, params=None):
        flag = state_to_flat(np.asarray(x, float), np.asarray(u, float))
        return [flag[0], flag[1]]

    def _reverse(self, zflag, params=None):
        flag = np.stack([np.asarray(zflag[0], float), np.asarray(zflag[1], float)])
        state, inputs = flat_to_state(flag, direction=self.direction)
        return state, inputs

