"""Truncated Taylor arithmetic ("jets") on arrays of time derivatives.

A jet is an array whose **last** axis holds a signal and its time derivatives,
``a[..., k] = d^k a / dt^k``. Products, quotients and sin/cos of jets follow
the Leibniz rule, so derived signals (a heading from a velocity, an offset
rotated by that heading) get exact higher derivatives without symbolic algebra
or finite differences. The formation module uses them to differentiate
follower references to whatever order a chain of followers needs.
"""

from __future__ import annotations

from math import comb

import numpy as np

__all__ = ["jet_mul", "jet_div", "jet_sin_cos", "heading_jet"]


def _orders_first(*arrays: np.ndarray) -> list[np.ndarray]:
    """Broadcast, then copy with the derivative axis first: every order a contiguous slab."""
    arrays = np.broadcast_arrays(*(np.asarray(x, float) for x in arrays))
    n = arrays[0].ndim
    return [np.ascontiguousarray(x.transpose((n - 1,) + tuple(range(n - 1)))) for x in arrays]


def _orders_last(x: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_orders_first` (a view)."""
    return x.transpose(tuple(range(1, x.ndim)) + (0,))


def jet_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Derivatives of the product: ``(ab)^(k) = sum_i C(k, i) a^(i) b^(k-i)``.

    Parameters
    ----------
    a, b : ndarray, shape (..., K)
        Jets: ``a[..., k]`` is the k-th time derivative.

    Returns
    -------
    ndarray, shape (..., K)
        The jet of ``a * b`` to the same order.
    """
    a, b = _orders_first(a, b)
    out = np.zeros_like(a)
    for k in range(a.shape[0]):
        for i in range(k + 1):
            out[k] += comb(k, i) * a[i] * b[k - i]
    return _orders_last(out)


def jet_div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Derivatives of ``a / b`` (``b[..., 0]`` must be non-zero).

    Parameters
    ----------
    a, b : ndarray, shape (..., K)
        Jets of the numerator and the denominator.

    Returns
    -------
    ndarray, shape (..., K)
        The jet of ``a / b`` to the same order.
    """
    a, b = _orders_first(a, b)
    out = np.zeros_like(a)
    for k in range(a.shape[0]):
        acc = a[k].copy()
        for i in range(1, k + 1):
            acc -= comb(k, i) * b[i] * out[k - i]
        out[k] = acc / b[0]
    return _orders_last(out)


def jet_sin_cos(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets of ``sin(a)`` and ``cos(a)``, from ``s' = c a'`` and ``c' = -s a'``.

    Parameters
    ----------
    a : ndarray, shape (..., K)
        Jet of an angle, rad.

    Returns
    -------
    sin, cos : ndarray, shape (..., K)
        Jets of ``sin(a)`` and ``cos(a)``.
    """
    (a,) = _orders_first(a)
    s = np.zeros_like(a)
    c = np.zeros_like(a)
    s[0], c[0] = np.sin(a[0]), np.cos(a[0])
    for k in range(1, a.shape[0]):
        for i in range(k):
            w = comb(k - 1, i) * a[k - i]
            s[k] += w * c[i]
            c[k] -= w * s[i]
    return _orders_last(s), _orders_last(c)


def heading_jet(
    px: np.ndarray,
    py: np.ndarray,
    *,
    v_floor: float = 0.0,
    rest_tol: float = 1e-12,
    stopping=False,
    rest_limits: bool = False,
) -> np.ndarray:
    """Jet of the heading ``theta = atan2(y', x')`` of a planar motion.

    Parameters
    ----------
    px, py : ndarray, shape (..., K + 1)
        Position jets.
    v_floor : float
        ``|p'|^2`` is replaced by ``max(|p'|^2, v_floor^2)`` in the heading
        rate ``theta' = (x' y'' - y' x'') / |p'|^2`` (the same regularisation as
        the tracking law's ``1/v``); 0 leaves it exact (and singular at rest).
    rest_tol : float
        At rest (``|p'| <= rest_tol``) the heading is taken from the first
        non-zero higher derivative ``p^(k)``, the limit of the direction of
        motion: ``p^(k)`` itself when starting, ``(-1)^(k-1) p^(k)`` where
        ``stopping`` (the motion comes to rest there).
    stopping : bool or ndarray of bool, broadcastable to the sample shape
    rest_limits : bool
        At rest, return the limits of the heading rates (from the first
        non-zero derivative on) instead of ``0 / max(v_floor^2, ...)``.

    Returns
    -------
    ndarray, shape (..., K)
    """
    vx, vy = np.asarray(px, float)[..., 1:], np.asarray(py, float)[..., 1:]
    hx, hy = vx[..., 0].copy(), vy[..., 0].copy()
    for k in range(1, vx.shape[-1]):
        use = (np.hypot(hx, hy) <= rest_tol) & (np.hypot(vx[..., k], vy[..., k]) > rest_tol)
        sign = np.where(stopping, (-1.0) ** k, 1.0)  # p^(k+1) is velocity's k-th derivative
        hx = np.where(use, sign * vx[..., k], hx)
        hy = np.where(use, sign * vy[..., k], hy)
    out = np.zeros_like(vx)
    out[..., 0] = np.arctan2(hy, hx)
    if vx.shape[-1] > 1:
        d = lambda j: j[..., 1:]  # noqa: E731 - derivative of a jet drops one order
        cross = jet_mul(vx[..., :-1], d(vy)) - jet_mul(vy[..., :-1], d(vx))
        speed2 = jet_mul(vx[..., :-1], vx[..., :-1]) + jet_mul(vy[..., :-1], vy[..., :-1])
        speed2[..., 0] = np.maximum(speed2[..., 0], max(v_floor**2, 1e-300))
        out[..., 1:] = jet_div(cross, speed2)
        if rest_limits:
            _rest_rates(out, vx, vy, rest_tol)
    return out


def _rest_rates(out: np.ndarray, vx: np.ndarray, vy: np.ndarray, rest_tol: float) -> None:
    """Heading rates at rest, in place: the limits, not ``0 / v_floor^2``.

    Where ``p'`` vanishes and ``p^(m+1)`` is its first non-zero derivative,
    ``p'(t) = (t - t_r)^m w(t)`` with ``w^(j)(t_r) = j! / (j + m)! p^(j+m+1)(t_r)``
    and ``w(t_r) != 0``: the heading is that of ``w`` (up to a constant pi) and so
    are its rates, exact without regularisation. Orders the jet cannot provide
    (``j + m`` beyond it) are 0.
    """
    K = vx.shape[-1]
    flat = out.reshape(-1, K)  # a view: ``out`` is a fresh contiguous array
    vx, vy = vx.reshape(-1, K), vy.reshape(-1, K)
    rest = np.hypot(vx[:, 0], vy[:, 0]) <= rest_tol
    if not rest.any():
        return
    nz = np.hypot(vx, vy) > rest_tol
    rest &= nz.any(axis=-1)  # (a motion that never starts keeps rates 0)
    if not rest.any():
        return
    rows = np.flatnonzero(rest)
    ux, uy = vx[rows], vy[rows]
    m = np.argmax(nz[rows], axis=-1)  # first non-zero order (never 0: those are at rest)
    j = np.arange(K)
    src = np.minimum(j + m[:, None], K - 1)
    scale = np.where(j + m[:, None] < K, _shift_scale(j, m), 0.0)
    wx = np.take_along_axis(ux, src, -1) * scale
    wy = np.take_along_axis(uy, src, -1) * scale
    zero = np.zeros(wx.shape[:-1] + (1,))  # w as the derivative of a position jet
    px, py = np.concatenate([zero, wx], -1), np.concatenate([zero, wy], -1)
    rates = heading_jet(px, py, rest_tol=0.0)  # |w(t_r)| > 0: exact, no floor
    flat[rows, 1:] = rates[:, 1:]


def _shift_scale(j: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``j! / (j + m)!`` for every order ``j`` and shift ``m`` (shape (len(m), len(j)))."""
    from math import factorial

    K = len(j)
    table = np.array([[factorial(a) / factorial(a + b) for a in range(K)] for b in range(K)])
    return table[np.asarray(m)]
