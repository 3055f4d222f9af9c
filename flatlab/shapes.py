"""Formation shapes: the slots of many followers from a kind, a count and a spacing.

A scenario's ``[formation.shape]`` table (docs/scenario.md) generates followers
``f1 .. fN`` around one robot (the leader by default) without listing them. The
geometry is defined in the frame of the robot followed: ``forward`` along its
heading, ``left`` 90 degrees counter-clockwise from it, the robot itself at the
origin. A slot at ``(forward, left)`` is the follower reference of eq. (10) with

    distance = hypot(forward, left),   bearing = atan2(-left, -forward)

(``p_ref = p - distance (cos(bearing + theta), sin(bearing + theta))``: bearing 0 is
straight behind, a positive bearing behind-right). With ``s = spacing`` and
``k = ceil(i / 2)`` for follower ``i = 1 .. N``:

- ``line``: abreast, ``(0, +s k)`` for odd ``i`` (left), ``(0, -s k)`` for even ``i``
  (right): bearing ``-pi/2`` / ``+pi/2``, distance ``s k``;
- ``column``: in file behind, ``(-s i, 0)``: bearing 0, distance ``s i``;
- ``wedge``: a V opening backwards at 45 degrees, the robot followed at its apex,
  ``(-s k / sqrt 2, +-s k / sqrt 2)`` (left arm odd ``i``): distance ``s k``, bearing
  ``-pi/4`` (left) / ``+pi/4`` (right); neighbours on an arm are ``s`` apart;
- ``circle``: evenly on a circle centred on the robot followed, at the radius
  ``R = s / (2 sin(pi / N))`` that puts neighbours ``s`` apart, but never closer to the
  centre than ``s`` (``R = s`` for ``N < 6``, where neighbours are then ``>= s`` apart):
  follower ``i`` at the angle ``pi + 2 pi (i - 1) / N`` from the heading, i.e. follower 1
  straight behind and the others counter-clockwise seen from above (the second on the
  right for ``N >= 3``); bearing ``2 pi (i - 1) / N`` wrapped to ``(-pi, pi]``, distance
  ``R``;
- ``grid``: rows of ``C = ceil(sqrt(N))`` behind the robot followed, centred on its
  track: follower ``i`` in row ``r = (i - 1) // C + 1`` and column
  ``c = (i - 1) % C`` at ``(-s r, s ((C - 1) / 2 - c))`` (column 0 on the left).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SHAPES", "shape_offsets", "shape_slots"]

#: The kinds of ``[formation.shape]``.
SHAPES = ("line", "column", "wedge", "circle", "grid")


def shape_offsets(kind: str, count: int, spacing: float) -> np.ndarray:
    """Slot positions ``(forward, left)`` in the frame of the robot followed, shape (count, 2).

    Parameters
    ----------
    kind : {"line", "column", "wedge", "circle", "grid"}
    count : int
        Number of followers, >= 1.
    spacing : float
        Distance between neighbouring slots, m, > 0.

    Returns
    -------
    ndarray, shape (count, 2)
        Follower ``i`` (1-based) in row ``i - 1``; see the module docstring.
    """
    if kind not in SHAPES:
        raise ValueError(f"kind must be one of {', '.join(map(repr, SHAPES))}, got {kind!r}")
    n = int(count)
    s = float(spacing)
    if n < 1 or not s > 0:
        raise ValueError(f"count must be >= 1 and spacing > 0, got {count!r}, {spacing!r}")
    i = np.arange(1, n + 1)
    k = (i + 1) // 2
    side = np.where(i % 2 == 1, 1.0, -1.0)  # odd: left, even: right
    if kind == "line":
        return np.stack([np.zeros(n), side * s * k], -1)
    if kind == "column":
        return np.stack([-s * i, np.zeros(n)], -1)
    if kind == "wedge":
        arm = s * k / np.sqrt(2.0)
        return np.stack([-arm, side * arm], -1)
    if kind == "circle":
        radius = s if n < 6 else s / (2.0 * np.sin(np.pi / n))
        psi = np.pi + 2.0 * np.pi * (i - 1) / n  # angle of the slot from the heading
        return np.stack([radius * np.cos(psi), radius * np.sin(psi)], -1)
    cols = int(np.ceil(np.sqrt(n)))
    row, col = (i - 1) // cols + 1, (i - 1) % cols
    return np.stack([-s * row, s * ((cols - 1) / 2.0 - col)], -1)


def shape_slots(kind: str, count: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """``(distance, bearing)`` of every slot of a shape (eq. 10), each shape (count,).

    Parameters
    ----------
    kind : str
        One of :data:`SHAPES`.
    count : int
        Followers, >= 1.
    spacing : float
        Distance between neighbouring slots, m.

    Returns
    -------
    distance : ndarray
        ``l_ref``, m.
    bearing : ndarray
        ``phi_ref`` in ``(-pi, pi]``, rad (``atan2(-left, -forward)``).
    """
    off = shape_offsets(kind, count, spacing)
    forward, left = off[:, 0], off[:, 1]
    bearing = np.arctan2(-left, -forward) + 0.0  # (no -0.0)
    if kind == "circle":  # exact multiples of 2 pi / N (atan2 of the rounded offsets is not)
        i = np.arange(int(count))
        bearing = np.pi - np.mod(np.pi - 2.0 * np.pi * i / int(count), 2.0 * np.pi)
    if kind == "line":  # exactly -+pi/2
        bearing = np.where(left > 0, -np.pi / 2, np.pi / 2)
    return np.hypot(forward, left), bearing
