"""Error measures and per-robot summaries of simulation results."""

from __future__ import annotations

import numpy as np

__all__ = ["final_max_rms", "robot_summaries"]


def final_max_rms(x: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Final value, maximum and RMS of ``|x|`` along ``axis`` (time).

    Parameters
    ----------
    x : ndarray
        Errors, time along ``axis``.
    axis : int
        The time axis.

    Returns
    -------
    final, maximum, rms : ndarray
        ``|x|`` at the last sample, its maximum and its root mean square, with
        ``axis`` removed.
    """
    a = np.abs(np.asarray(x, dtype=float))
    return np.take(a, -1, axis=axis), a.max(axis=axis), np.sqrt(np.mean(a**2, axis=axis))


def robot_summaries(result, trial: int | None = None) -> list[dict]:
    """Per-robot summary, as in the ``flatlab simulate --json`` contract.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
    trial : int, optional
        Trial index when the result has a batch axis.

    Returns
    -------
    list of dict
        ``name``, ``role``, ``leader``, ``final_pose``, ``final/max/rms_tracking_error``
        (m), and for followers ``final/max_distance_error`` (m),
        ``final/max_bearing_error`` (rad), plus ``guard_time`` (s during which the
        ``1/v`` guard was active).
    """
    pick = (lambda a: a) if trial is None else (lambda a: a[:, trial])
    err = pick(result.tracking_error)
    state = pick(result.state)
    dist = pick(result.distance_error)
    bear = pick(result.bearing_error)
    guarded = pick(result.guarded)
    dt = np.diff(result.t, prepend=result.t[0])
    fin, mx, rms = final_max_rms(err)
    out = []
    for i, name in enumerate(result.names):
        row = {
            "name": name,
            "role": "leader" if result.parent[i] < 0 else "follower",
            "final_pose": [float(v) for v in state[-1, i, :3]],
            "final_tracking_error": float(fin[i]),
            "max_tracking_error": float(mx[i]),
            "rms_tracking_error": float(rms[i]),
            "guard_time": float(np.sum(dt * guarded[:, i])),
        }
        if result.parent[i] >= 0:
            row["leader"] = result.names[result.parent[i]]
            row["final_distance_error"] = float(dist[-1, i])
            row["final_bearing_error"] = float(bear[-1, i])
            row["max_distance_error"] = float(np.abs(dist[:, i]).max())
            row["max_bearing_error"] = float(np.abs(bear[:, i]).max())
        out.append(row)
    return out
