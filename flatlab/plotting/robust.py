"""Figures of the robustness study (notebook 09): friction, parameter errors, Monte Carlo.

Plot functions take :class:`flatlab.robust.RobustResult` runs (recorded with
``record=True`` where histories are drawn), :class:`flatlab.robust.MonteCarloResult`
sweeps, or the small summaries computed by the helpers below, draw a new figure
with labelled axes (t in s, errors in m or mm and rad) and return it.

Per-trial metrics are arrays ``(trials, robots)`` with the leader first.
"Worst" means the largest absolute value over the robots that the quantity
concerns: every robot for tracking errors, wheel speeds and effort, the
followers for distance and bearing errors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from .core import finish_figure

__all__ = [
    "QUANTITIES",
    "worst_case",
    "percentile_bands",
    "time_bands",
    "errors_at",
    "plot_cruise_errors",
    "plot_friction_runs",
    "plot_sensitivity",
    "plot_percentile_bands",
    "plot_error_histograms",
    "plot_robustness_cost",
]

#: History quantities of a recorded run: name -> (axis label, unit, scale to the unit).
QUANTITIES = {
    "tracking_error": (r"tracking error $|F^d - F|$", "mm", 1e3),
    "distance_error": (r"distance error $|l - l^{ref}|$", "mm", 1e3),
    "bearing_error": (r"bearing error $|\phi - \phi^{ref}|$", "rad", 1.0),
}
_METRIC_UNITS = {"tracking": ("mm", 1e3), "distance": ("mm", 1e3), "bearing": ("rad", 1.0)}


def _followers_only(key: str) -> bool:
    return "distance" in key or "bearing" in key or "kept" in key


def worst_case(metrics: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    """Worst robot of a per-trial metric: ``max |metrics[key]|`` over the robots, shape (trials,).

    Distance and bearing errors are taken over the followers only (the leader's are 0).

    Parameters
    ----------
    metrics : mapping
        Per-trial metrics, each ``(trials, robots)``
        (:attr:`flatlab.robust.RobustResult.metrics`).
    key : str
        E.g. ``"final_bearing_error"`` or ``"max_wheel_speed"``.

    Returns
    -------
    ndarray, shape (trials,)
        The largest ``|value|`` over the robots (followers only for distance,
        bearing and ``kept`` metrics), in the metric's unit.
    """
    a = np.abs(np.asarray(metrics[key], dtype=float))
    if _followers_only(key):
        a = a[:, 1:]
    return a.max(axis=1)


def percentile_bands(values, q: Sequence[float] = (5, 50, 95), axis: int = 1) -> np.ndarray:
    """Percentiles of ``values`` over the trial ``axis``, shape ``(len(q),) + rest``.

    Parameters
    ----------
    values : array_like
        Samples, e.g. ``(n, trials)``.
    q : sequence of float
        Percentiles in [0, 100].
    axis : int
        The trial axis, reduced away.

    Returns
    -------
    ndarray
        ``numpy.percentile(values, q, axis=axis)``: shape ``(len(q),)`` followed
        by the shape of ``values`` without ``axis``.
    """
    return np.percentile(np.asarray(values, dtype=float), q, axis=axis)


def _history(result, quantity: str) -> np.ndarray:
    """Absolute history of the worst robot, shape (n, trials)."""
    if result.state is None:
        raise ValueError("the run has no histories: simulate it with record=True")
    if quantity == "tracking_error":
        h = result.tracking_error
    elif quantity in ("distance_error", "bearing_error"):
        h = getattr(result, quantity)[..., 1:]
    else:
        raise ValueError(f"quantity must be one of {tuple(QUANTITIES)}, got {quantity!r}")
    return np.abs(h).max(axis=-1)


def time_bands(result, q: Sequence[float] = (5, 50, 95),
               quantities: Sequence[str] = tuple(QUANTITIES)) -> dict[str, np.ndarray]:
    """Percentile bands over trials of the worst robot's errors at every sample.

    Parameters
    ----------
    result : RobustResult
        Recorded run (``record=True``) of several trials.
    q : sequence of float
        Percentiles, e.g. ``(5, 50, 95)``.
    quantities : sequence of str
        Keys of :data:`QUANTITIES`.

    Returns
    -------
    dict
        ``{"t": (n,), quantity: (len(q), n), ...}``: small enough to keep when
        the histories themselves are dropped.
    """
    out = {"t": np.asarray(result.t)}
    for name in quantities:
        out[name] = percentile_bands(_history(result, name), q, axis=1)
    return out


def errors_at(result, t: float, trial: int = 0) -> dict[str, np.ndarray]:
    """Tracking, distance and bearing errors of every robot at the sample nearest ``t``.

    Returns ``{"t": sample time, "tracking_error", "distance_error",
    "bearing_error": (robots,)}`` in m and rad (signed distance and bearing errors).

    Parameters
    ----------
    result : RobustResult
        A recorded run (``record=True``).
    t : float
        Time, s; the nearest sample is used.
    trial : int
        Trial index.

    Returns
    -------
    dict
        ``"t"`` (float, s) and the three error arrays, each ``(robots,)``.

    Raises
    ------
    ValueError
        If the run has no recorded histories.
    """
    if result.state is None:
        raise ValueError("the run has no histories: simulate it with record=True")
    k = int(np.argmin(np.abs(result.t - t)))
    return {"t": float(result.t[k]),
            "tracking_error": result.tracking_error[k, trial],
            "distance_error": result.distance_error[k, trial],
            "bearing_error": result.bearing_error[k, trial]}


def _arrival(ax, t_arrival, label=None):
    if t_arrival is not None:
        ax.axvline(t_arrival, color="0.5", lw=0.8, ls=":", label=label)


def _plain_log_axis(axis) -> None:
    """Log ticks at 1, 2, 5 x 10^k labelled as plain numbers (readable over a short range)."""
    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def plot_cruise_errors(results: Mapping[str, object], expected: float | None = None, *,
                       robot: int = 0, trial: int = 0,
                       title: str = "Constant-speed cruise with unknown wheel friction"):
    """Along-track flat error ``e_1 = x_d - x`` of one robot against time, one line per run.

    Parameters
    ----------
    results : mapping label -> RobustResult
        Recorded runs of a straight cruise along ``x``.
    expected : float, optional
        Predicted steady along-track error ``w / rho0``, m: drawn as a dashed line.
    robot : int
        Index of the robot shown.
    trial : int
        Trial shown of each run.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    for label, res in results.items():
        e = res.reference[:, trial, robot, 0, 0] - res.state[:, trial, robot, 0]
        ax.plot(res.t, 1e3 * e, label=label)
    if expected is not None:
        ax.axhline(1e3 * expected, color="k", ls="--", lw=1,
                   label=rf"$w/\rho_0$ = {1e3 * expected:.1f} mm")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel(r"along-track error $e_1 = x^d - x$ (mm)")
    ax.set_title(title)
    return finish_figure(fig, xlabel="t (s)", axes=ax, legend=ax)


def plot_friction_runs(results: Mapping[str, object], *, planned_heading: float | None = None,
                       t_arrival: float | None = None, trial: int = 0,
                       title: str = "The paper's formation with unknown wheel friction"):
    """Leader tracking error and heading, followers' distance and bearing errors, per run.

    Parameters
    ----------
    results : mapping label -> RobustResult
        Recorded runs of the same formation (leader first).
    planned_heading : float, optional
        The plan's heading, rad, drawn on the heading panel.
    t_arrival : float, optional
        End of the manoeuvre, s, drawn as a dotted line.
    trial : int
        Index, in each run's trials, of the one drawn.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4), sharex=True)
    colors = {label: f"C{i}" for i, label in enumerate(results)}
    for label, res in results.items():
        c = colors[label]
        axes[0, 0].semilogy(res.t, np.maximum(1e3 * res.tracking_error[:, trial, 0], 1e-3),
                            color=c, label=label)
        axes[0, 1].plot(res.t, res.state[:, trial, 0, 2], color=c, label=label)
        for i, ls in zip(range(1, len(res.names)), ("-", "--", ":", "-."), strict=False):
            name = res.names[i]
            axes[1, 0].plot(res.t, 1e3 * res.distance_error[:, trial, i], color=c, ls=ls,
                            label=f"{label}, {name}")
            axes[1, 1].plot(res.t, res.bearing_error[:, trial, i], color=c, ls=ls,
                            label=f"{label}, {name}")
    if planned_heading is not None:
        axes[0, 1].axhline(planned_heading, color="k", ls="--", lw=1, label="planned heading")
    axes[0, 0].set_ylabel("leader tracking error (mm)")
    axes[0, 0].set_ylim(bottom=1e-3)
    axes[0, 1].set_ylabel(r"leader heading $\theta$ (rad)")
    axes[1, 0].set_ylabel(r"distance error $l - l^{ref}$ (mm)")
    axes[1, 1].set_ylabel(r"bearing error $\phi - \phi^{ref}$ (rad)")
    for ax in axes.flat:
        _arrival(ax, t_arrival, label="arrival" if ax is axes[0, 1] else None)
    names = next(iter(results.values())).names[1:]
    styles = [Line2D([], [], color="0.3", ls=ls, label=name)
              for name, ls in zip(names, ("-", "--", ":", "-."), strict=False)]
    axes[1, 1].legend(handles=styles, fontsize=8)
    return finish_figure(fig, title, xlabel="t (s)", axes=axes[1], legend=axes[0, 1])


def plot_sensitivity(results: Mapping[str, Mapping[float, Mapping[str, np.ndarray]]], *,
                     baseline: Mapping[str, np.ndarray] | None = None, log: bool = True,
                     title: str = "Sensitivity to one parameter error at a time"):
    """Grouped bars: worst final and maximum errors for each parameter and relative error.

    Parameters
    ----------
    results : mapping parameter -> {relative error: metrics}
        ``metrics`` as :attr:`flatlab.robust.RobustResult.metrics` of a
        one-trial run (trial 0 is used), e.g. ``{"r": {-0.2: m1, 0.2: m2}, ...}``.
    baseline : metrics, optional
        The exact-model run, drawn as a horizontal line in every panel.
    log : bool
        Logarithmic value axis (errors span several decades).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    params = list(results)
    levels = sorted({lev for row in results.values() for lev in row})
    width = 0.8 / max(len(levels), 1)
    fig, axes = plt.subplots(2, 3, figsize=(11, 6.0), sharex=True)
    for r, kind in enumerate(("final", "max")):
        for c, (qty, (unit, scale)) in enumerate(_METRIC_UNITS.items()):
            ax = axes[r, c]
            key = f"{kind}_{qty}_error"
            for j, lev in enumerate(levels):
                vals = [scale * worst_case(results[p][lev], key)[0] if lev in results[p]
                        else np.nan for p in params]
                x = np.arange(len(params)) + (j - (len(levels) - 1) / 2) * width
                ax.bar(x, vals, width, color=f"C{j}", label=f"{100 * lev:+.0f} %")
            if baseline is not None:
                ax.axhline(scale * worst_case(baseline, key)[0], color="k", ls="--", lw=1,
                           label="exact model")
            if log:
                ax.set_yscale("log")
                _plain_log_axis(ax.yaxis)
            ax.set_title(f"{kind} {qty} error", fontsize=10)
            ax.set_ylabel(f"worst robot ({unit})")
            ax.set_xticks(np.arange(len(params)), params)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    finish_figure(fig, title, xlabel="parameter with a relative error", axes=axes[1],
                  rect=(0, 0, 0.9, 1))
    fig.legend(handles, labels, loc="center right", fontsize=9, title="relative error",
               title_fontsize=9)
    return fig


def plot_percentile_bands(bands: Mapping[str, Mapping[str, np.ndarray]], *,
                          quantities: Sequence[str] = tuple(QUANTITIES),
                          tolerance: Mapping[str, float] | None = None,
                          t_arrival: float | None = None, log: bool = True,
                          title: str = "Monte Carlo: errors over time (worst robot)"):
    """Median and percentile band over trials of each run's errors against time.

    Parameters
    ----------
    bands : mapping label -> :func:`time_bands` output
        Three percentiles each (low, median, high).
    quantities : sequence of str
        Keys of :data:`QUANTITIES`, one panel each.
    tolerance : mapping quantity -> float, optional
        Tolerances in m / rad, drawn as horizontal lines.
    t_arrival : float, optional
        End of the manoeuvre, s, drawn as a dotted line.
    log : bool
        Logarithmic value axes.
    title : str
        Figure title (the band's meaning is appended).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, len(quantities), figsize=(4.0 * len(quantities), 3.8),
                             sharex=True, squeeze=False)
    axes = axes[0]
    for i, (label, b) in enumerate(bands.items()):
        t = b["t"]
        for ax, qty in zip(axes, quantities, strict=True):
            scale = QUANTITIES[qty][2]
            lo, med, hi = (scale * np.maximum(b[qty][k], 1e-12) for k in (0, 1, -1))
            ax.fill_between(t, lo, hi, color=f"C{i}", alpha=0.25, lw=0)
            ax.plot(t, med, color=f"C{i}", label=label)
    for ax, qty in zip(axes, quantities, strict=True):
        name, unit, scale = QUANTITIES[qty]
        if tolerance is not None and qty in tolerance:
            ax.axhline(scale * tolerance[qty], color="k", ls="--", lw=1, label="tolerance")
        if log:
            ax.set_yscale("log")
        floor = {"mm": 1e-3, "rad": 1e-4}[unit]
        ax.set_ylim(bottom=floor)
        _arrival(ax, t_arrival)
        ax.set_ylabel(f"{name} ({unit})")
    title += " — line: median, band: 5-95 %"
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def plot_error_histograms(sweeps: Mapping[str, object], *,
                          keys: Sequence[str] = ("final_distance_error", "final_bearing_error"),
                          tolerance: Sequence[float] | None = None, bins: int = 30,
                          title: str = "Monte Carlo: final formation errors (worst follower)"):
    """Histograms over trials of the worst follower's errors, one colour per sweep.

    Parameters
    ----------
    sweeps : mapping label -> MonteCarloResult
    keys : sequence of str
        Per-trial metrics, one panel each (logarithmic bins).
    tolerance : sequence of float, optional
        One tolerance per key (m, rad), drawn as a dashed line.
    bins : int
        Number of logarithmic bins per panel.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, len(keys), figsize=(4.8 * len(keys), 3.6), squeeze=False)
    axes = axes[0]
    for c, (ax, key) in enumerate(zip(axes, keys, strict=True)):
        unit = "rad" if "bearing" in key else ("rad/s" if "wheel" in key else "m")
        data = {label: worst_case(mc.metrics, key) for label, mc in sweeps.items()}
        pos = np.concatenate([d[d > 0] for d in data.values()])
        lo, hi = (pos.min(), pos.max()) if pos.size else (1e-6, 1.0)
        edges = np.geomspace(lo * 0.9, hi * 1.1, bins + 1)
        for i, (label, d) in enumerate(data.items()):
            ax.hist(np.clip(d, edges[0], None), bins=edges, color=f"C{i}", alpha=0.5,
                    label=f"{label} ({d.size} trials)")
        if tolerance is not None:
            ax.axvline(tolerance[c], color="k", ls="--", lw=1, label="tolerance")
        ax.set_xscale("log")
        ax.set_xlabel(f"{key.replace('_', ' ')} ({unit})")
        ax.set_ylabel("trials")
    return finish_figure(fig, title, legend=axes[0])


def plot_robustness_cost(sweeps: Mapping[str, object], *, wheel_speed_max: float | None = None,
                         title: str = "The cost of robustness (worst robot per trial)"):
    """Box plots over trials of the worst robot's peak wheel speed and control effort.

    Parameters
    ----------
    sweeps : mapping label -> MonteCarloResult
    wheel_speed_max : float, optional
        Wheel-speed limit, rad/s, drawn as a dashed line.
    title : str
        Figure title (the boxes' meaning is appended).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    labels = list(sweeps)
    panels = ((axes[0], "max_wheel_speed", "max wheel speed (rad/s)", False),
              (axes[1], "effort", r"effort $\int (\tau_r^2 + \tau_l^2)\,dt$ (N$^2$ m$^2$ s)",
               True))
    for ax, key, ylabel, log in panels:
        data = [worst_case(sweeps[k].metrics, key) for k in labels]
        box = ax.boxplot(data, whis=(5, 95), patch_artist=True, flierprops={"markersize": 3},
                         medianprops={"color": "k"})
        for i, patch in enumerate(box["boxes"]):
            patch.set_facecolor(f"C{i}")
            patch.set_alpha(0.6)
        ax.set_xticks(np.arange(1, len(labels) + 1), labels, fontsize=9)
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
            _plain_log_axis(ax.yaxis)
    if wheel_speed_max is not None:
        axes[0].axhline(wheel_speed_max, color="C3", ls="--", lw=1, label="wheel-speed limit")
        axes[0].set_ylim(0, 1.1 * wheel_speed_max)
        axes[0].legend(fontsize=8, loc="center left")
    return finish_figure(fig, title + " — box: quartiles, whiskers: 5-95 %, dots: beyond")
