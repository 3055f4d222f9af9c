"""Per-robot summaries of a closed-loop run: the one place they are computed.

Every schedule and backend feeds the same :class:`Summary` (the continuous loop with
its recorded arrays in one block, the sampled loop one control period at a time); the
compiled kernel accumulates :data:`CORE` inside its loop into the same keys and is
tested equal to it. The names are the ones of ``flatlab simulate --json``'s
``robots[]``, of ``FormationResult.metrics`` and of the ``monte_carlo`` statistics.

Conventions (one for every producer):

- ``final_distance_error`` / ``final_bearing_error`` are *signed*: ``l - l_ref`` (m) and
  ``wrap(phi - phi_ref)`` (rad) at the last sample; ``max_*`` and ``rms_*`` are of the
  absolute values; tracking errors are Euclidean distances ``|F_d - F|`` (m).
- Time integrals (``guard_time``, ``effort``, ``input_effort``) are the rectangle rule
  forward in time: the value at sample ``k`` counts for ``t[k + 1] - t[k]`` (what a
  sampled controller holds over its period), the last sample for nothing.
- ``max_wheel_speed`` is the largest ``|wheel speed|`` of either wheel, rad/s.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["CORE", "METRICS", "ESTIMATION_METRICS", "Samples", "Summary", "blocks", "record",
           "summarize", "kept_formation", "robot_rows"]

#: The summaries every backend provides (the compiled kernel's streamed set).
CORE = (
    "final_tracking_error",
    "max_tracking_error",
    "rms_tracking_error",
    "final_distance_error",
    "max_distance_error",
    "final_bearing_error",
    "max_bearing_error",
    "max_wheel_speed",
    "guard_time",
)
#: Every summary :class:`Summary` computes (``effort`` only where torques exist).
METRICS = CORE + ("rms_distance_error", "rms_bearing_error", "input_effort", "effort")
#: With an estimator (:mod:`flatlab.sim.estimation`): the pose estimate's RMS and largest
#: position error (m) and, for the EKF, the mean NEES of the pose.
ESTIMATION_METRICS = ("rms_estimation_error", "max_estimation_error", "mean_nees")


@dataclass(frozen=True)
class Samples:
    """A block of ``m`` consecutive samples of a run, as every recorder sees it.

    Arrays are ``(m, [trials,] robots, ...)``, at every step of the run whatever is kept
    of it (``output_dt``): the continuous backends pass the run in blocks of time, the
    sampled one each control period as it happens.

    Attributes
    ----------
    t : ndarray, shape (m,)
        Sample times, s.
    h : ndarray, shape (m,)
        Time from each sample to the next, s (0 after the run's last sample).
    state : ndarray, shape (m, ..., 4|5)
        ``[x, y, theta, v(, omega)]``.
    reference : ndarray, shape (m, ..., 2, 3)
        The reference flags ``F_d, F_d', F_d''`` (x and y rows).
    error : ndarray, shape (m, ..., 2)
        ``F_d - F``, m.
    inputs : ndarray, shape (m, ..., 2)
        The law's ``[u_bar, omega]``.
    wheel_speeds : ndarray, shape (m, ..., 2)
        Right and left wheel speeds, rad/s.
    guarded : ndarray of bool, shape (m, ...)
        Whether the near-rest guard acted.
    distance_error, bearing_error : ndarray, shape (m, ...) or None
        Signed formation errors ``l - l_ref`` (m) and ``wrap(phi - phi_ref)`` (rad),
        0 for the leader; ``None`` for robots without a formation.
    torques : ndarray, shape (m, ..., 2) or None
        Wheel torques, N m, where the plant has them.
    """

    t: np.ndarray
    h: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    inputs: np.ndarray
    wheel_speeds: np.ndarray
    guarded: np.ndarray
    distance_error: np.ndarray | None = None
    bearing_error: np.ndarray | None = None
    torques: np.ndarray | None = None

    @property
    def tracking_error(self) -> np.ndarray:
        """``|F_d - F|``, shape ``(m, ...)``, m."""
        e = self.error
        return np.hypot(e[..., 0], e[..., 1])


def blocks(result, block: int = 1 << 18) -> Iterator[Samples]:
    """A recorded run as consecutive :class:`Samples` blocks of about ``block`` values.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult or TrackingResult
        With histories at every step.
    block : int
        Samples x robots (x trials) per block (bounds the temporaries).

    Yields
    ------
    Samples
    """
    t = np.asarray(result.t, dtype=float)
    h = np.append(np.diff(t), 0.0)
    step = max(1, block // max(1, int(np.prod(result.guarded.shape[1:]))))
    derr = getattr(result, "distance_error", None)
    berr = getattr(result, "bearing_error", None)
    torques = result.torques
    for lo in range(0, len(t), step):
        b = slice(lo, lo + step)
        yield Samples(
            t=t[b], h=h[b], state=result.state[b], reference=result.reference[b],
            error=result.error[b], inputs=result.inputs[b], wheel_speeds=result.wheel_speeds[b],
            guarded=result.guarded[b],
            distance_error=None if derr is None else derr[b],
            bearing_error=None if berr is None else berr[b],
            torques=None if torques is None else torques[b])


def record(result, recorders, block: int = 1 << 18) -> None:
    """Feed a recorded run to ``recorders`` (each has ``record(samples)``), block by block.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult or TrackingResult
    recorders : sequence of recorders (:class:`flatlab.sim.parts.Recorder`)
    block : int
        As :func:`blocks`.
    """
    if recorders:
        for samples in blocks(result, block):
            for rec in recorders:
                rec.record(samples)


class Summary:
    """Streamed per-robot summaries: the recorder every run is reported by.

    Feed it blocks of :class:`Samples` with :meth:`record` (the recorder interface,
    :class:`flatlab.sim.parts.Recorder`), or the arrays themselves with :meth:`add`.

    Parameters
    ----------
    shape : tuple of int
        The shape of one sample's per-robot values, ``([trials,] robots)``.

    Examples
    --------
    >>> import numpy as np
    >>> s = Summary((2,))
    >>> s.add(np.array([0.1, 0.0]), tracking=np.array([[1.0, 0.0], [3.0, 0.0]]),
    ...       wheels=np.ones((2, 2, 2)), guarded=np.zeros((2, 2), bool))
    >>> float(s.metrics()["rms_tracking_error"][0]) == float(np.sqrt(5.0))
    True
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = tuple(shape)
        z = np.zeros(self.shape)
        self.samples = 0
        self._sum2: dict[str, np.ndarray] = {}
        self._max: dict[str, np.ndarray] = {}
        self._final: dict[str, np.ndarray] = {}
        self._integral: dict[str, np.ndarray] = {"guard_time": z.copy()}
        self._max_wheel = z.copy()

    def _error(self, key: str, values: np.ndarray) -> None:
        a = np.abs(values)
        if key not in self._sum2:
            self._sum2[key] = np.zeros(self.shape)
            self._max[key] = np.zeros(self.shape)
        self._sum2[key] += np.sum(a * a, axis=0)
        np.maximum(self._max[key], a.max(axis=0), out=self._max[key])
        self._final[key] = np.array(values[-1], dtype=float)

    def _integrate(self, key: str, w: np.ndarray, values: np.ndarray) -> None:
        self._integral.setdefault(key, np.zeros(self.shape))
        self._integral[key] += np.sum(w * values, axis=0)

    def add(self, h, *, tracking, wheels, guarded, distance=None, bearing=None, inputs=None,
            torques=None) -> None:
        """Take a block of ``m`` consecutive samples.

        Parameters
        ----------
        h : array_like, shape (m,)
            Time from each sample to the next, s (0 after the run's last sample).
        tracking : ndarray, shape (m, *shape)
            ``|F_d - F|``, m.
        wheels : ndarray, shape (m, *shape, 2)
            Wheel speeds, rad/s.
        guarded : ndarray of bool, shape (m, *shape)
            Whether the near-rest guard was active.
        distance, bearing : ndarray, shape (m, *shape), optional
            Signed formation errors, m and rad (0 for the leader).
        inputs : ndarray, shape (m, *shape, 2), optional
            The law's ``[u_bar, omega]``.
        torques : ndarray, shape (m, *shape, 2), optional
            Wheel torques, N m.
        """
        tracking = np.asarray(tracking, dtype=float)
        m = tracking.shape[0]
        w = np.asarray(h, dtype=float).reshape((m,) + (1,) * len(self.shape))
        self.samples += m
        self._error("tracking", tracking)
        for key, values in (("distance", distance), ("bearing", bearing)):
            if values is not None:
                self._error(key, np.asarray(values, dtype=float))
        np.maximum(self._max_wheel, np.abs(wheels).max(axis=(0, -1)), out=self._max_wheel)
        self._integrate("guard_time", w, guarded)
        if inputs is not None:
            self._integrate("input_effort", w, (np.asarray(inputs) ** 2).sum(axis=-1))
        if torques is not None:
            self._integrate("effort", w, (np.asarray(torques) ** 2).sum(axis=-1))

    def record(self, samples: Samples) -> None:
        """Take a block of :class:`Samples` (the recorder interface).

        Parameters
        ----------
        samples : Samples
        """
        self.add(samples.h, tracking=samples.tracking_error, wheels=samples.wheel_speeds,
                 guarded=samples.guarded, distance=samples.distance_error,
                 bearing=samples.bearing_error, inputs=samples.inputs, torques=samples.torques)

    def metrics(self) -> dict[str, np.ndarray]:
        """The summaries so far, each of shape :attr:`shape` (keys of :data:`METRICS`).

        Returns
        -------
        dict of str to ndarray
        """
        n = max(self.samples, 1)
        m = {}
        for key in ("tracking", "distance", "bearing"):
            if key in self._sum2:
                m[f"final_{key}_error"] = self._final[key]
                m[f"max_{key}_error"] = self._max[key].copy()
                m[f"rms_{key}_error"] = np.sqrt(self._sum2[key] / n)
        m["max_wheel_speed"] = self._max_wheel.copy()
        m |= {k: v.copy() for k, v in self._integral.items()}
        return m


def summarize(result, block: int = 1 << 18) -> dict[str, np.ndarray]:
    """:class:`Summary` of a recorded run over every recorded sample.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult or TrackingResult
        With histories (``t``, ``error``, ``wheel_speeds``, ``guarded``, ``inputs``;
        ``distance_error``/``bearing_error`` and ``torques`` where present).
    block : int
        Samples x robots per block (bounds the temporaries).

    Returns
    -------
    dict of str to ndarray
        The keys of :data:`METRICS`, each ``([trials,] robots)``.
    """
    s = Summary(result.guarded.shape[1:])
    record(result, [s], block)
    return s.metrics()


def kept_formation(metrics: dict, tolerance: tuple[float, float]) -> np.ndarray:
    """Whether each robot ends within ``tolerance`` = (m, rad) of its slot.

    Parameters
    ----------
    metrics : dict
        Summaries with ``final_distance_error`` and ``final_bearing_error``.
    tolerance : (float, float)
        Distance (m) and bearing (rad) tolerance.

    Returns
    -------
    ndarray of bool
    """
    return (np.abs(metrics["final_distance_error"]) <= tolerance[0]) & (
        np.abs(metrics["final_bearing_error"]) <= tolerance[1]
    )


def robot_rows(names, parent, metrics: dict, final_pose) -> list[dict]:
    """The ``robots[]`` rows of ``flatlab simulate --json`` from one run's summaries.

    Parameters
    ----------
    names : sequence of str
        Robot names, leader first.
    parent : array_like of int
        Index of each robot's parent, -1 for the leader.
    metrics : dict of str to ndarray
        Summaries of one run, each ``(robots,)``.
    final_pose : array_like, shape (robots, >= 3)
        Each robot's state at the end.

    Returns
    -------
    list of dict
        ``name``, ``role``, ``final_pose``, ``final/max/rms_tracking_error`` (m),
        ``guard_time`` (s), ``max_wheel_speed`` (rad/s); for followers also ``leader``,
        ``final_distance_error``, ``final_bearing_error`` (signed, m and rad),
        ``max_distance_error`` and ``max_bearing_error``; with an estimator the keys of
        :data:`ESTIMATION_METRICS` it has.
    """
    cols = {k: np.asarray(v, dtype=float).tolist() for k, v in metrics.items()}
    pose = np.asarray(final_pose, dtype=float)[:, :3].tolist()
    follower_keys = ("final_distance_error", "final_bearing_error", "max_distance_error",
                     "max_bearing_error")  # fmt: skip
    out = []
    for i, name in enumerate(names):
        row = {
            "name": name,
            "role": "leader" if parent[i] < 0 else "follower",
            "final_pose": pose[i],
            "final_tracking_error": cols["final_tracking_error"][i],
            "max_tracking_error": cols["max_tracking_error"][i],
            "rms_tracking_error": cols["rms_tracking_error"][i],
            "guard_time": cols["guard_time"][i],
            "max_wheel_speed": cols["max_wheel_speed"][i],
        }
        if parent[i] >= 0:
            row["leader"] = names[parent[i]]
            row |= {k: cols[k][i] for k in follower_keys if k in cols}
        row |= {k: cols[k][i] for k in ESTIMATION_METRICS if k in cols}
        out.append(row)
    return out
