"""Standard figures of a tracking or formation run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "style",
    "finish_figure",
    "plot_paths",
    "plot_flat_outputs",
    "plot_tracking_errors",
    "plot_formation_errors",
    "save_figure",
]

_STYLE = {
    "figure.figsize": (7.0, 4.0),
    "figure.dpi": 100,
    "savefig.dpi": 130,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "font.size": 10,
}


def style() -> None:
    """Apply flatlab's plot style (readable at report width) to matplotlib."""
    plt.rcParams.update(_STYLE)


def _names(result, n: int) -> Sequence[str]:
    names = getattr(result, "names", ())
    return names if len(names) == n else [f"robot {i}" for i in range(n)]


def _robots(arr: np.ndarray, trial: int | None) -> np.ndarray:
    """Collapse to (time, robots, ...): pick a trial when a batch axis is present."""
    return arr if trial is None else arr[:, trial]


def finish_figure(fig, title: str | None = None, *, xlabel: str | None = None, axes=(),
                  legend=(), rect=None):
    """The end every figure helper shares: axis labels, legends, title and layout.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to finish.
    title : str, optional
        Figure title (``suptitle``); none when omitted.
    xlabel : str, optional
        Set as the x label of every axes in ``axes``.
    axes : Axes or array of Axes
        The panels that get ``xlabel`` (e.g. a bottom row).
    legend : Axes or array of Axes
        The panels that get a legend (font size 8) of their labelled artists.
    rect : (float, float, float, float), optional
        Area of the figure the panels are laid out in (room for a figure legend).

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    for ax in np.ravel(axes):
        ax.set_xlabel(xlabel)
    for ax in np.ravel(legend):
        ax.legend(fontsize=8)
    if title is not None:
        fig.suptitle(title)
    fig.tight_layout(rect=rect)
    return fig


def plot_paths(result, *, trial: int | None = None, ax=None, title: str = "Paths",
               show_reference: bool = True, heading_every: float | None = None):
    """Planar paths of all robots (solid) and their references (dashed).

    Starts are marked with circles, ends with squares.

    Parameters
    ----------
    result : FormationResult or TrackingResult
        A run: ``t``, ``state`` ``(n, robots, 4 or 5)``, ``reference``, ``error``
        and ``names`` (batched runs carry a trial axis after time).
    trial : int, optional
        The trial to show when the arrays have a trial axis.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (default: a new figure).
    title : str
        Axes title.
    show_reference : bool
        Also draw the reference paths.
    heading_every : float, optional
        Draw a heading arrow every this many seconds (default: none).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.5, 4.5))
    X = _robots(result.state, trial)
    R = _robots(result.reference, trial)
    if X.ndim == 2:
        X, R = X[:, None], R[:, None]
    for i, name in enumerate(_names(result, X.shape[1])):
        (line,) = ax.plot(X[:, i, 0], X[:, i, 1], color=f"C{i % 10}", label=name)
        if show_reference:
            ax.plot(R[:, i, 0, 0], R[:, i, 1, 0], "--", color=line.get_color(), lw=1,
                    label=f"{name} reference")
        ax.plot(X[0, i, 0], X[0, i, 1], "o", color=line.get_color(), ms=4)
        ax.plot(X[-1, i, 0], X[-1, i, 1], "s", color=line.get_color(), ms=4)
        if heading_every:
            step = max(1, int(round(heading_every / (result.t[1] - result.t[0]))))
            k = slice(0, None, step)
            ax.quiver(X[k, i, 0], X[k, i, 1], np.cos(X[k, i, 2]), np.sin(X[k, i, 2]),
                      color=line.get_color(), angles="xy", scale=25, width=0.004)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=2)
    return fig


def plot_flat_outputs(t, flag, *, labels=("$F_1 = x$", "$F_2 = y$"), orders=(0, 1, 2),
                      actual=None, title: str = "Flat outputs"):
    """Flat outputs and their derivatives, one column per output, one row per order.

    ``flag`` has shape (n, 2, K); ``actual`` optionally (n, 2) positions drawn over
    the order-0 row.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times, s.
    flag : array_like, shape (n, 2, K)
        ``flag[:, i, k]``: the k-th derivative of flat output i (m/s^k).
    labels : tuple of 2 str
        Axis labels of the two outputs.
    orders : sequence of int
        Derivative orders to show (rows), each < K and <= 4.
    actual : array_like, shape (n, 2), optional
        Actual positions, m, drawn dashed in the order-0 row.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    flag = np.asarray(flag)
    units = ["m", "m/s", "m/s$^2$", "m/s$^3$", "m/s$^4$"]
    names = ["", "velocity", "acceleration", "jerk", "snap"]
    fig, axes = plt.subplots(len(orders), 2, figsize=(8, 2.2 * len(orders)), sharex=True,
                             squeeze=False)
    for r, k in enumerate(orders):
        for c in range(2):
            ax = axes[r, c]
            ax.plot(t, flag[:, c, k], label="desired" if actual is not None else None)
            if actual is not None and k == 0:
                ax.plot(t, actual[:, c], "--", label="actual")
                ax.legend(fontsize=8)
            ax.set_ylabel(f"{labels[c]} {names[k]} ({units[k]})" if k else f"{labels[c]} (m)")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes[-1])


def plot_tracking_errors(result, *, trial: int | None = None, log: bool = False,
                         title: str = "Tracking errors $e = F^d - F$"):
    """Flat-output tracking errors ``e_x``, ``e_y`` of every robot against time.

    Parameters
    ----------
    result, trial
        The run and the trial shown, as in :func:`plot_paths`.
    log : bool
        Plot ``|e|`` on a log scale.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    E = _robots(result.error, trial)
    if E.ndim == 2:
        E = E[:, None]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharex=True)
    for i, name in enumerate(_names(result, E.shape[1])):
        for c, ax in enumerate(axes):
            y = np.abs(E[:, i, c]) if log else E[:, i, c]
            ax.plot(result.t, y, color=f"C{i % 10}", label=name)
    for c, ax in enumerate(axes):
        ax.set_ylabel(("$|e_1|$" if c == 0 else "$|e_2|$") if log else
                      ("$e_1 = x^d - x$ (m)" if c == 0 else "$e_2 = y^d - y$ (m)"))
        if log:
            ax.set_yscale("log")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def plot_formation_errors(result, *, trial: int | None = None,
                          title: str = "Formation errors"):
    """Distance error ``l - l_ref`` and bearing error ``phi - phi_ref`` of each follower.

    Parameters
    ----------
    result : FormationResult
        A formation run (``distance_error``, ``bearing_error``: ``(n, robots)``,
        the leader's column unused).
    trial : int, optional
        The trial to show when the arrays have a trial axis.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    D = _robots(result.distance_error, trial)
    B = _robots(result.bearing_error, trial)
    names = _names(result, D.shape[1])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharex=True)
    for i in range(1, D.shape[1]):
        # robot i's colour in every figure (not the cycle's next one: the leader has no line)
        axes[0].plot(result.t, D[:, i], color=f"C{i % 10}", label=names[i])
        axes[1].plot(result.t, B[:, i], color=f"C{i % 10}", label=names[i])
    axes[0].set_ylabel(r"distance error $l - l^{ref}$ (m)")
    axes[1].set_ylabel(r"bearing error $\phi - \phi^{ref}$ (rad)")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def save_figure(fig, path: str | Path) -> Path:
    """Save ``fig`` (PNG by extension) and close it; returns the path.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure; it is closed after saving.
    path : str or Path
        Destination; the format follows the extension.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
