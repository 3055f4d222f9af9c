"""Figures of the formation study (the paper's Figs. 5-10).

Plot functions take a formation run (:class:`flatlab.simulate.FormationResult`
or :class:`flatlab.simulate.OpenLoopFormation`, anything with ``t``, ``names``,
``state``, ``reference``, ``distance_error`` and ``bearing_error``) or plain
arrays, draw a new figure with the paper's axes (t in s, F1/F2 in m, errors in m
and rad) and return it.

The open-loop data behind Figs. 6-8 (:func:`~flatlab.simulate.slot_trajectories`,
:func:`~flatlab.simulate.open_loop_formation`, :class:`~flatlab.simulate.OpenLoopFormation`)
live in :mod:`flatlab.simulate`; they are re-exported here under their old names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from ..simulate import OpenLoopFormation, open_loop_formation, slot_trajectories
from .core import finish_figure, plot_paths

__all__ = [
    "OpenLoopFormation",
    "slot_trajectories",
    "open_loop_formation",
    "plot_reference_trajectories",
    "plot_flat_tracking",
    "plot_separation_errors",
    "plot_paths_compare",
    "plot_formation_overview",
    "plot_table2_check",
]

_FLAT = ("$F_1 = x$ (m)", "$F_2 = y$ (m)")


# --- figures ---------------------------------------------------------------------------


def _index(result, robots: Sequence[str] | None) -> list[int]:
    names = list(result.names)
    if robots is None:
        return [i for i in range(len(names)) if result.parent[i] >= 0]
    missing = [r for r in robots if r not in names]
    if missing:
        raise ValueError(f"unknown robots {missing}; the run has {names}")
    return [names.index(r) for r in robots]


def _shown(result, robots: Sequence[str] | None) -> list[tuple[int, str]]:
    """``(index, colour)`` of each robot shown; a robot's colour is its index's in the cycle."""
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return [(i, colors[i % len(colors)]) for i in _index(result, robots)]


def plot_reference_trajectories(t, references, names: Sequence[str], *,
                                printed: Mapping[str, Mapping] | None = None,
                                title: str = "Formation reference trajectories"):
    """Reference flat outputs ``F1(t)``, ``F2(t)`` of every robot (the paper's Fig. 5).

    Parameters
    ----------
    t : array_like, shape (n,)
        Time, s.
    references : array_like, shape (n, robots, 2, >=1)
        Flat flags (position used) or positions, shape (n, robots, 2).
    names : sequence of str
        One per robot.
    printed : mapping name -> {"initial": (F1, F2), "final": (F1, F2)}, optional
        Terminal values as printed (Table 1/2), drawn as hollow markers at the
        first and last time.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ref = np.asarray(references, dtype=float)
    pos = ref[..., 0] if ref.ndim == 4 else ref
    t = np.asarray(t, dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8), sharex=True)
    for i, name in enumerate(names):
        for c, ax in enumerate(axes):
            (line,) = ax.plot(t, pos[:, i, c], label=name)
            if printed and name in printed:
                spec = printed[name]
                ax.plot([t[0], t[-1]], [spec["initial"][c], spec["final"][c]], "o", mfc="none",
                        color=line.get_color(), ms=7, mew=1.5)
    if printed:
        axes[0].plot([], [], "o", mfc="none", color="0.3", label="Table 1/2 as printed")
    for c, ax in enumerate(axes):
        ax.set_ylabel(_FLAT[c])
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def plot_flat_tracking(result, *, robots: Sequence[str] | None = None,
                       title: str = "Desired and actual flat outputs"):
    """Desired (dashed) and actual (solid) ``F1``, ``F2`` of the given robots (Figs. 6, 9).

    ``robots`` defaults to every follower.

    Parameters
    ----------
    result : FormationResult
        A formation run.
    robots : sequence of str, optional
        Names of the robots to show (default: every follower).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If a name in ``robots`` is not a robot of the run.
    """
    shown = _shown(result, robots)
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8), sharex=True)
    for i, col in shown:
        for c, ax in enumerate(axes):
            ax.plot(result.t, result.reference[:, i, c, 0], "--", color=col, lw=1.2,
                    label=f"{result.names[i]} desired")
            ax.plot(result.t, result.state[:, i, c], color=col, label=f"{result.names[i]} actual")
    for c, ax in enumerate(axes):
        ax.set_ylabel(_FLAT[c])
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def plot_separation_errors(result, *, robots: Sequence[str] | None = None,
                           title: str = "Separation distance and bearing errors",
                           note: str | None = None):
    """Distance error ``l - l_ref`` (m) and bearing error ``phi - phi_ref`` (rad) (Figs. 7, 8, 10).

    ``robots`` defaults to every follower. The legend sits outside the panels, on the right,
    with ``note`` (a few words on what the curves show, e.g. why they are flat) below it.

    Parameters
    ----------
    result, robots
        The run and the robots shown, as in :func:`plot_flat_tracking`.
    title : str
        Figure title.
    note : str, optional
        Text shown under the legend (wrapped at 34 characters).

    Returns
    -------
    matplotlib.figure.Figure
        The two panels, with the legend (and ``note``) on their right.

    Raises
    ------
    ValueError
        As :func:`plot_flat_tracking` (a name in ``robots`` that is not a robot of the run).
    """
    import textwrap

    shown = _shown(result, robots)
    fig, axes = plt.subplots(1, 2, figsize=(11.5 if note else 10.0, 3.6), sharex=True)
    for i, col in shown:
        axes[0].plot(result.t, result.distance_error[:, i], color=col, label=result.names[i])
        axes[1].plot(result.t, result.bearing_error[:, i], color=col, label=result.names[i])
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.8)
    axes[0].set_ylabel(r"distance error $l - l^{ref}$ (m)")
    axes[1].set_ylabel(r"bearing error $\phi - \phi^{ref}$ (rad)")
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.03, 1.0), borderaxespad=0)
    if note:
        axes[1].text(1.03, 0.72, textwrap.fill(note, 34), transform=axes[1].transAxes,
                     va="top", ha="left", fontsize=8, color="0.25")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes)


def _path_legend(fig, names: Sequence[str], *, ncol: int | None = None) -> None:
    """One legend for path panels: a colour per robot and the dashed reference style."""
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    handles = [Line2D([], [], color=colors[i % len(colors)], label=n) for i, n in enumerate(names)]
    handles.append(Line2D([], [], color="0.35", ls="--", lw=1, label="reference"))
    fig.legend(handles=handles, loc="lower center", ncol=ncol or len(handles), fontsize=9)


def plot_paths_compare(results: Mapping[str, object], *, title: str = "Paths"):
    """Paths of several runs side by side, one panel per run.

    ``results`` maps a panel title to a result, or to ``(result, trial)`` for
    one trial of a batched run. Solid: actual paths (circle at the start,
    square at the end); dashed: references. The robots of the first run name
    the shared legend.

    Parameters
    ----------
    results : mapping of str to result or (result, int)
        Panel title -> run (or run and trial), at least one.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    items = [(label, run if isinstance(run, tuple) else (run, None))
             for label, run in results.items()]
    fig, axes = plt.subplots(1, len(items), figsize=(5.2 * len(items), 5.0), squeeze=False)
    for ax, (label, (res, trial)) in zip(axes[0], items, strict=True):
        plot_paths(res, ax=ax, title=label, trial=trial)
        ax.get_legend().remove()
    _path_legend(fig, items[0][1][0].names)
    return finish_figure(fig, title, rect=(0, 0.07, 1, 1))


def plot_formation_overview(result, *, title: str = "Formation", floor: float = 1e-9):
    """Paths (left) and every robot's tracking error ``|F_d - F|`` on a log axis (right).

    Errors below ``floor`` (m) are drawn at ``floor``.

    Parameters
    ----------
    result : FormationResult
        A formation run.
    title : str
        Figure title.
    floor : float
        Smallest error drawn, m, > 0.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.6),
                                   gridspec_kw={"width_ratios": [1.2, 1]})
    plot_paths(result, ax=ax0, title="paths (dashed: references)")
    ax0.get_legend().remove()
    err = np.maximum(result.tracking_error, floor)
    for i, name in enumerate(result.names):
        ax1.semilogy(result.t, err[:, i], label=name)
    ax1.set_ylim(floor / 2, None)
    ax1.set_ylabel(r"tracking error $|F^d - F|$ (m)")
    ax1.set_title(f"tracking errors (floor {floor:g} m)")
    ax1.legend(fontsize=8, ncol=2)
    return finish_figure(fig, title, xlabel="t (s)", axes=ax1)


def plot_table2_check(rows: Sequence[Mapping], leader: Mapping[str, Sequence[float]], *,
                      title: str = "Table 2: printed positions against the slots of eq. (10)"):
    """Printed Table 2 positions (crosses) against the slots implied by their l, phi columns.

    One panel per end; slots computed with each leader heading in ``rows``
    (circle: the first heading, square: the second); each printed position is
    joined to its slots by a solid line where the row is consistent, a dotted
    one where it is not.

    Parameters
    ----------
    rows : sequence of mapping
        :func:`flatlab.paper.table2_consistency` rows (``robot``, ``end``,
        ``leader_heading``, ``theta``, ``printed_position``, ``slot_position``,
        ``consistent``).
    leader : mapping end -> (x, y)
        The leader's position at ``"initial"`` and ``"final"``.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ends = ("initial", "final")
    robots = list(dict.fromkeys(r["robot"] for r in rows))
    headings = list(dict.fromkeys((r["leader_heading"], r["theta"]) for r in rows))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    marks = ("o", "s", "D", "^")
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.6))
    for ax, end in zip(axes, ends, strict=True):
        lx, ly = leader[end]
        ax.plot(lx, ly, "k*", ms=11, label="leader")
        for i, name in enumerate(robots, start=1):
            col = colors[i % len(colors)]
            for r in rows:
                if r["robot"] != name or r["end"] != end:
                    continue
                k = headings.index((r["leader_heading"], r["theta"]))
                px, py = r["printed_position"]
                sx, sy = r["slot_position"]
                ax.plot(sx, sy, marks[k % len(marks)], color=col, mfc="none", ms=8, mew=1.5)
                ax.plot([px, sx], [py, sy], "-" if r["consistent"] else ":", color=col, lw=1)
            px, py = next(r["printed_position"] for r in rows
                          if r["robot"] == name and r["end"] == end)
            ax.plot(px, py, "x", color=col, ms=9, mew=2, label=f"{name} printed")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{end} positions")
        ax.set_aspect("equal", adjustable="datalim")
    handles, labels = axes[0].get_legend_handles_labels()
    for k, (label, _) in enumerate(headings):
        handles.append(Line2D([], [], marker=marks[k % len(marks)], color="0.3", mfc="none",
                              ls="none", label=f"slot, {label}"))
        labels.append(f"slot, {label}")
    fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8)
    return finish_figure(fig, title, rect=(0, 0.08, 1, 1))
