"""Histograms of a Monte Carlo sweep: how the final errors spread over the trials."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

__all__ = ["PANELS", "log_bins", "plot_monte_carlo"]

#: (metric, axis label, followers only, logarithmic bins) of each panel.
PANELS: tuple[tuple[str, str, bool, bool], ...] = (
    ("final_tracking_error", "final tracking error [m]", False, True),
    ("final_distance_error", "final |distance error| [m]", True, True),
    ("final_bearing_error", "final |bearing error| [rad]", True, True),
    ("max_wheel_speed", "max wheel speed [rad/s]", False, False),
)


def log_bins(values: np.ndarray, bins: int = 30, floor: float = 1e-12) -> np.ndarray:
    """Logarithmically spaced bin edges covering the finite positive ``values``.

    Errors of a sweep span decades, so equal-width bins would put nearly every
    trial in the first one. Values below ``floor`` are counted at ``floor``.

    Parameters
    ----------
    values : ndarray
        Samples of any shape; non-finite ones are ignored.
    bins : int
        Number of bins.
    floor : float
        Smallest edge, > 0.

    Returns
    -------
    ndarray, shape (bins + 1,)
        Geometric edges from the smallest to just above the largest value
        (widened by 2 each way when all values are equal; ``floor`` to
        ``10 floor`` when there are none).
    """
    v = np.asarray(values, dtype=float)
    v = np.maximum(v[np.isfinite(v)], floor)
    if v.size == 0:
        return np.geomspace(floor, 10 * floor, bins + 1)
    lo, hi = v.min(), v.max()
    if hi <= lo * 1.0001:
        lo, hi = lo / 2, hi * 2
    return np.geomspace(lo, hi * 1.0001, bins + 1)


def plot_monte_carlo(
    mc,
    *,
    tolerance: Sequence[float] | None = None,
    bins: int = 30,
    title: str = "Monte Carlo",
):
    """One histogram panel per metric of :data:`PANELS`, one colour per robot.

    Robot ``i`` gets colour ``i`` of matplotlib's property cycle, as in the
    other figures of ``--out``. Errors are binned logarithmically (they span
    decades), the peak wheel speed linearly; non-finite values are left out.

    Parameters
    ----------
    mc : flatlab.robust.MonteCarloResult
        Per-trial metrics ``(trials, robots)``.
    tolerance : (distance m, bearing rad), optional
        Drawn as vertical lines on the distance and bearing panels.
    bins : int
        Bins per panel (log-spaced, shared by the robots of a panel).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 6.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    floor = 1e-12
    for ax, (key, label, followers, log) in zip(axes.flat, PANELS, strict=True):
        values = np.abs(np.asarray(mc.metrics[key], dtype=float))
        robots = range(1, len(mc.names)) if followers else range(len(mc.names))
        robots = [i for i in robots if i < values.shape[1]]
        if not robots:
            ax.text(0.5, 0.5, "no followers", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlabel(label)
            continue
        if log:
            edges = log_bins(values[:, robots], bins, floor)
        else:
            finite = values[:, robots][np.isfinite(values[:, robots])]
            lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
            edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
        for i in robots:
            v = np.maximum(values[np.isfinite(values[:, i]), i], floor)
            ax.hist(
                v,
                bins=edges,
                histtype="step",
                lw=1.5,
                color=colors[i % len(colors)],
                label=mc.names[i],
            )
            ax.axvline(np.median(v), color=colors[i % len(colors)], lw=0.8, ls=":")
        if tolerance is not None and key in ("final_distance_error", "final_bearing_error"):
            tol = tolerance[0] if "distance" in key else tolerance[1]
            ax.axvline(tol, color="k", lw=1.0, ls="--", label=f"tolerance {tol:g}")
        if log:
            ax.set_xscale("log")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel(label)
        ax.set_ylabel("trials")
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{title} (dotted: medians)")
    fig.tight_layout()
    return fig
