"""Figures of planned flat trajectories and of formation runs seen from above.

Helpers for the overview and trajectory-generation notebooks: planar paths with
heading arrows, speed / turn-rate / acceleration profiles, wheel speeds against
the robot's limit, and formation snapshots with the robots drawn at a few
instants. Every function returns the figure it draws on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from ..models import wheel_speeds
from ..params import RobotParams
from ..trajectory import PolynomialTrajectory
from .core import finish_figure

__all__ = [
    "draw_robot",
    "plot_formation_snapshots",
    "plot_flat_trajectory",
    "plot_paths_with_headings",
    "plot_speed_profiles",
    "plot_wheel_speeds",
]


def _samples(traj: PolynomialTrajectory, n: int) -> np.ndarray:
    if n < 2:
        raise ValueError(f"samples must be >= 2, got {n}")
    return np.linspace(traj.t0, traj.tf, n)


def draw_robot(ax, x: float, y: float, theta: float, *, size: float = 0.06, color="k",
               alpha: float = 0.9):
    """Draw a robot pose as an isosceles triangle pointing along ``theta``.

    Parameters
    ----------
    ax : matplotlib Axes
    x, y : float
        Position, m.
    theta : float
        Heading, rad.
    size : float
        Length of the triangle from the rear edge to the nose, m.
    color, alpha
        Face colour and opacity.

    Returns
    -------
    matplotlib.patches.Polygon
    """
    body = np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]]) * size
    c, s = np.cos(theta), np.sin(theta)
    pts = body @ np.array([[c, s], [-s, c]]) + np.array([x, y])
    patch = Polygon(pts, closed=True, facecolor=color, edgecolor="k", lw=0.6, alpha=alpha,
                    zorder=4)
    ax.add_patch(patch)
    return patch


def plot_formation_snapshots(result, times: Sequence[float] = (0.0, 5.0, 10.0, 15.0), *,
                             trial: int | None = None, size: float = 0.06,
                             title: str = "Formation: paths, references and poses", ax=None):
    """Paths (solid) and references (dashed) of every robot, with poses at ``times``.

    At each instant in ``times`` each robot is drawn as a triangle at its
    actual pose, and a thin grey line joins it to the robot it follows, so the
    shape of the formation can be read off.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult
        Arrays ``(n, [batch,] robots, ...)``.
    times : sequence of float
        Instants (s) at which the robots are drawn (nearest samples).
    trial : int, optional
        Trial index when the result has a batch axis.
    size : float
        Robot triangle size, m.
    title : str
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(9, 4.6))
    X = result.state if trial is None else result.state[:, trial]
    R = result.reference
    if trial is not None:  # planned references may carry a broadcast batch axis of size 1
        R = R[:, trial if R.shape[1] > 1 else 0]
    names = result.names
    parent = np.asarray(result.parent)
    idx = [int(np.argmin(np.abs(result.t - tk))) for tk in times]
    colors = []
    for i, name in enumerate(names):
        (line,) = ax.plot(X[:, i, 0], X[:, i, 1], lw=1.6, label=f"{name}")
        colors.append(line.get_color())
        ax.plot(R[:, i, 0, 0], R[:, i, 1, 0], "--", lw=1, color=line.get_color(),
                label=f"{name} reference")
    for k in idx:
        for i in range(len(names)):
            if parent[i] >= 0:
                p = parent[i]
                ax.plot([X[k, p, 0], X[k, i, 0]], [X[k, p, 1], X[k, i, 1]], color="0.6",
                        lw=0.8, zorder=2)
            draw_robot(ax, X[k, i, 0], X[k, i, 1], X[k, i, 2], size=size, color=colors[i])
        lead = int(np.flatnonzero(parent < 0)[0])
        ax.annotate(f"t = {result.t[k]:g} s", (X[k, lead, 0], X[k, lead, 1]),
                    xytext=(0, 10), textcoords="offset points", ha="center", fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=3, loc="lower right")
    fig.tight_layout()
    return fig


def plot_flat_trajectory(traj: PolynomialTrajectory, *, samples: int = 751,
                         orders: Sequence[int] = (0, 1, 2),
                         title: str = "Flat outputs and their derivatives"):
    """Flat outputs ``F1 = x``, ``F2 = y`` of a trajectory and their derivatives against t.

    One column per output, one row per derivative order (values in m, m/s,
    m/s^2, ...), sampled over ``[t0, tf]``; see
    :func:`flatlab.plotting.plot_flat_outputs`.

    Parameters
    ----------
    traj : PolynomialTrajectory
        The plan (any :class:`~flatlab.paths.FlatPath` works).
    samples : int
        Number of evenly spaced samples over ``[t0, tf]``, >= 2.
    orders : sequence of int
        Derivative orders to show, one row each (at most 4).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .core import plot_flat_outputs

    t = _samples(traj, samples)
    fig = plot_flat_outputs(t, traj.flag(t, max(orders)), orders=tuple(orders), title=title)
    for ax in fig.axes:
        ax.set_xlim(traj.t0, traj.tf)
    return fig


def plot_paths_with_headings(trajectories: Mapping[str, PolynomialTrajectory], *,
                             arrows: int = 11, arrow_length: float = 0.08,
                             samples: int = 601, heading_panel: bool = True,
                             title: str = "Planned paths and headings"):
    """Planar paths of flat trajectories with heading arrows (and the heading against t).

    The heading is the one the endogenous transformation gives
    (:meth:`PolynomialTrajectory.state`), including its limit at rest points,
    so the arrows at the two ends show the headings a rest-to-rest plan really
    starts and ends with.

    Parameters
    ----------
    trajectories : mapping label -> PolynomialTrajectory
    arrows : int
        Number of heading arrows per path, evenly spaced in time (ends included).
    arrow_length : float
        Arrow length, m.
    samples : int
        Samples per path.
    heading_panel : bool
        Add a second panel with the heading ``theta`` (rad) against t (s).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        Axes: the path (x, y in m, equal aspect), then optionally theta against t.
    """
    if heading_panel:
        fig, (ax, axh) = plt.subplots(2, 1, figsize=(8, 6.2), height_ratios=(1.7, 1))
    else:
        fig, ax = plt.subplots(figsize=(8, 4))
    tips = []
    for label, traj in trajectories.items():
        t = _samples(traj, samples)
        state, _ = traj.state(t)
        (line,) = ax.plot(state[:, 0], state[:, 1], label=label)
        ta = np.linspace(traj.t0, traj.tf, arrows)
        sa, _ = traj.state(ta)
        u, v = arrow_length * np.cos(sa[:, 2]), arrow_length * np.sin(sa[:, 2])
        ax.quiver(sa[:, 0], sa[:, 1], u, v, color=line.get_color(), angles="xy",
                  scale_units="xy", scale=1, width=0.003, headwidth=4, zorder=3)
        tips.append(np.stack([sa[:, 0] + u, sa[:, 1] + v], -1))
        if heading_panel:
            axh.plot(t, state[:, 2], color=line.get_color(), label=label)
    ax.update_datalim(np.concatenate(tips))
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left")
    if heading_panel:
        axh.set_xlabel("t (s)")
        axh.set_ylabel(r"heading $\theta$ (rad)")
    fig.tight_layout()
    return fig


def plot_speed_profiles(trajectories: Mapping[str, PolynomialTrajectory], *,
                        samples: int = 751, title: str = "Speed, turn rate and acceleration"):
    """``v``, ``omega`` and ``u_bar`` of flat trajectories against t (three panels).

    Parameters
    ----------
    trajectories : mapping label -> PolynomialTrajectory
    samples : int
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        Three axes: ``v`` (m/s), ``omega`` (rad/s), ``u_bar`` (m/s^2).
    """
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), sharex=True)
    for label, traj in trajectories.items():
        t = _samples(traj, samples)
        state, inputs = traj.state(t)
        axes[0].plot(t, state[:, 3], label=label)
        axes[1].plot(t, inputs[:, 1], label=label)
        axes[2].plot(t, inputs[:, 0], label=label)
    for ax, ylabel in zip(axes, (r"$v$ (m/s)", r"$\omega$ (rad/s)", r"$\bar u$ (m/s$^2$)"),
                          strict=True):
        ax.set_ylabel(ylabel)
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes[0])


def plot_wheel_speeds(trajectories: Mapping[str, PolynomialTrajectory],
                      params: RobotParams | None = None, *, samples: int = 751,
                      title: str = "Wheel speeds against the limit"):
    """Right and left wheel speeds (eq. 2) of flat trajectories, with the limit.

    Parameters
    ----------
    trajectories : mapping label -> PolynomialTrajectory
    params : RobotParams, optional
        Robot whose radius, half axle and ``wheel_speed_max`` are used
        (default ``RobotParams()``).
    samples : int
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        One axes: wheel speed (rad/s) against t (s); solid right, dotted left
        wheel, dashed horizontal lines at ``+-wheel_speed_max``.
    """
    p = RobotParams() if params is None else params
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, traj in trajectories.items():
        t = _samples(traj, samples)
        state, inputs = traj.state(t)
        w = wheel_speeds(state[:, 3], inputs[:, 1], p)
        (line,) = ax.plot(t, w[:, 0], label=f"{label}")
        ax.plot(t, w[:, 1], ":", color=line.get_color(), lw=2)
    if np.isfinite(p.wheel_speed_max):
        for sign in (1, -1):
            ax.axhline(sign * p.wheel_speed_max, color="k", ls="--", lw=1,
                       label="limit" if sign > 0 else None)
    ax.set_ylabel("wheel speed (rad/s)")
    ax.set_title(title)
    return finish_figure(fig, xlabel="t (s)", axes=ax, legend=ax)
