"""Drawing a differential-drive robot, and the figures of the robot-model notebooks.

:func:`draw_robot` draws one robot (body, two wheels, axle, the reference point
``(x, y)`` at the axle midpoint and the centre of mass a distance ``d`` ahead) at
a pose on given axes; other figures reuse it to show poses along a path.
:func:`plot_robot_geometry` is the paper's Fig. 1 with every symbol annotated.
The remaining helpers hold the boilerplate of the model and flatness notebooks
(paths with robots, friction curves, signals against time, wrapped angles).

Lengths are in metres, angles in radians; a pose is ``(x, y, theta)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Arc, FancyArrowPatch, Polygon

from ..models import friction_torque
from ..params import RobotParams
from .core import finish_figure

__all__ = [
    "robot_geometry",
    "draw_robot",
    "plot_robot_geometry",
    "plot_robot_paths",
    "plot_friction",
    "plot_signals",
    "plot_angles",
    "wrap_angle",
]


def wrap_angle(angle) -> np.ndarray:
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    angle : float or array_like

    Returns
    -------
    ndarray
        Same shape as ``angle``.

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    a = np.asarray(angle, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _frame(theta: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the body frame: forward (heading) and left (along the axle)."""
    fwd = np.array([np.cos(theta), np.sin(theta)])
    return fwd, np.array([-fwd[1], fwd[0]])


def _rectangle(centre, fwd, left, half_length: float, half_width: float) -> np.ndarray:
    """Corners (4, 2) of a rectangle aligned with ``fwd``/``left`` around ``centre``."""
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    return np.array([centre + a * half_length * fwd + c * half_width * left for a, c in signs])


def robot_geometry(pose, params: RobotParams | None = None, scale: float = 1.0) -> dict:
    """World coordinates of a robot's parts at ``pose``.

    The body frame has its origin at the reference point ``(x, y)`` (the axle
    midpoint), its first axis along the heading ``theta`` and its second along
    the axle to the left. The wheels (radius ``r``) sit at ``-+b`` on the second
    axis, the centre of mass at ``d`` on the first. ``scale`` multiplies every
    length about the reference point (to draw robots larger or smaller than life).

    Parameters
    ----------
    pose : array_like, shape (3,)
        ``(x, y, theta)`` in m, m, rad.
    params : RobotParams, optional
        Geometry ``r, b, d``; default ``RobotParams()``.
    scale : float
        Drawing scale, > 0.

    Returns
    -------
    dict[str, ndarray]
        ``reference`` (2,), ``cm`` (2,), ``wheel_right_centre`` and
        ``wheel_left_centre`` (2,), ``wheel_right`` and ``wheel_left`` (4, 2)
        corner lists, ``axle`` (2, 2) end points (right, left), ``body`` (5, 2)
        outline (a rectangle with a pointed nose), ``forward`` and ``left`` (2,)
        unit vectors of the body frame.

    Examples
    --------
    >>> g = robot_geometry((1.0, 2.0, np.pi / 2), RobotParams(b=0.2))
    >>> np.round(g["wheel_left_centre"], 6).tolist()
    [0.8, 2.0]
    """
    p = RobotParams() if params is None else params
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale!r}")
    x, y, theta = (float(c) for c in np.asarray(pose, dtype=float)[:3])
    P = np.array([x, y])
    fwd, left = _frame(theta)
    r, b, d = scale * p.r, scale * p.b, scale * p.d
    wheel_w = 0.35 * min(r, b)
    back, front, half = -0.6 * b, d + 0.6 * b, 0.75 * b
    nose = front - 0.3 * b
    body = np.array(
        [P + u * fwd + w * left for u, w in
         ((back, half), (back, -half), (nose, -half), (front, 0.0), (nose, half))]
    )
    right_c, left_c = P - b * left, P + b * left
    return {
        "reference": P,
        "cm": P + d * fwd,
        "wheel_right_centre": right_c,
        "wheel_left_centre": left_c,
        "wheel_right": _rectangle(right_c, fwd, left, r, wheel_w / 2),
        "wheel_left": _rectangle(left_c, fwd, left, r, wheel_w / 2),
        "axle": np.array([right_c, left_c]),
        "body": body,
        "forward": fwd,
        "left": left,
    }


def _dimension(ax, a, b, text, offset, color="0.15", fontsize=11):
    """Double-headed dimension arrow from ``a`` to ``b`` with ``text`` beside its middle."""
    arrow = FancyArrowPatch(a, b, arrowstyle="<|-|>", mutation_scale=8, color=color, lw=0.9,
                            shrinkA=0, shrinkB=0, zorder=6)
    ax.add_patch(arrow)
    mid = (np.asarray(a) + np.asarray(b)) / 2 + offset
    label = ax.text(*mid, text, ha="center", va="center", fontsize=fontsize, color=color,
                    zorder=7)
    return arrow, label


def _arrow(ax, start, vec, text, color, text_offset=1.12, fontsize=11):
    arrow = FancyArrowPatch(start, start + vec, arrowstyle="-|>", mutation_scale=12,
                            color=color, lw=1.3, shrinkA=0, shrinkB=0, zorder=5)
    ax.add_patch(arrow)
    label = ax.text(*(start + text_offset * vec), text, ha="center", va="center",
                    fontsize=fontsize, color=color, zorder=7)
    return arrow, label


def draw_robot(ax, pose, params: RobotParams | None = None, *, scale: float = 1.0,
               color="C0", annotate: bool = False, alpha: float = 1.0,
               label: str | None = None, markers: bool = True, zorder: float = 3.0) -> dict:
    """Draw a differential-drive robot at ``pose`` on ``ax``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Axes in metres (use an equal aspect ratio to see the true shape).
    pose : array_like, shape (3,)
        ``(x, y, theta)``: reference point (axle midpoint) and heading.
    params : RobotParams, optional
        Geometry ``r, b, d``; default ``RobotParams()``.
    scale : float
        Drawing scale (see :func:`robot_geometry`).
    color : color
        Body colour (outline, and a light fill).
    annotate : bool
        Also draw the dimensions ``r``, ``b``, ``d``, the heading angle
        ``theta`` (from the world x direction) and the body frame
        ``x_b, y_b``, as in Fig. 1.
    alpha : float
        Opacity of the whole drawing.
    label : str, optional
        Legend label attached to the body.
    markers : bool
        Draw the reference point and the centre of mass.
    zorder : float

    Returns
    -------
    dict[str, matplotlib.artist.Artist]
        ``body``, ``wheel_right``, ``wheel_left`` (patches), ``axle`` (line),
        ``reference`` and ``cm`` (marker lines, if ``markers``); with
        ``annotate`` also ``dim_r``, ``dim_b`` and ``dim_b_right`` (one per
        wheel), ``dim_d``, ``theta_arc``, ``x_b``, ``y_b`` and ``texts`` (a list
        of the text artists).
    """
    g = robot_geometry(pose, params, scale)
    out: dict = {}
    out["body"] = ax.add_patch(Polygon(g["body"], closed=True, facecolor=color, edgecolor=color,
                                       alpha=0.25 * alpha, lw=0, zorder=zorder, label=label))
    ax.add_patch(Polygon(g["body"], closed=True, fill=False, edgecolor=color, alpha=alpha,
                         lw=1.2, zorder=zorder + 0.1))
    for side in ("wheel_right", "wheel_left"):
        out[side] = ax.add_patch(Polygon(g[side], closed=True, facecolor="0.2", edgecolor="0.2",
                                         alpha=alpha, zorder=zorder + 0.2))
        out[side].set_gid(side)
    (out["axle"],) = ax.plot(*g["axle"].T, color="0.2", lw=1.0, alpha=alpha, zorder=zorder + 0.2)
    if markers:
        (out["reference"],) = ax.plot(*g["reference"], "o", ms=4, color="k", alpha=alpha,
                                      zorder=zorder + 0.3)
        (out["cm"],) = ax.plot(*g["cm"], "o", ms=5, mfc="w", mec=color, mew=1.3, alpha=alpha,
                               zorder=zorder + 0.3)
    if annotate:
        out.update(_annotate(ax, g, pose, params, scale))
    return out


def _annotate(ax, g, pose, params, scale) -> dict:
    p = RobotParams() if params is None else params
    P, fwd, left = g["reference"], g["forward"], g["left"]
    b, r = scale * p.b, scale * p.r
    texts = []
    out = {}
    # b: reference point to each wheel centre, drawn just behind the axle
    behind = -0.4 * b * fwd
    for key, side in (("dim_b", "wheel_left_centre"), ("dim_b_right", "wheel_right_centre")):
        centre = g[side]
        out[key], t = _dimension(ax, P + behind, centre + behind, "$b$",
                                 -0.17 * b * fwd + 0.1 * (centre - P))
        texts.append(t)
    # r: wheel radius, from the right wheel centre to its front, outside the wheel
    out_side = -0.3 * b * left
    c = g["wheel_right_centre"]
    out["dim_r"], t = _dimension(ax, c + out_side, c + r * fwd + out_side, "$r$",
                                 -0.15 * b * left)
    texts.append(t)
    # d: reference point to CM, drawn beside the heading axis
    side = -0.28 * b * left
    out["dim_d"], t = _dimension(ax, P + side, g["cm"] + side, "$d$", -0.14 * b * left)
    texts.append(t)
    # body frame
    length = 1.9 * b
    out["x_b"], t = _arrow(ax, P, length * fwd, "$x_b$", "C3")
    texts.append(t)
    out["y_b"], t = _arrow(ax, P, 0.75 * length * left, "$y_b$", "C3", text_offset=1.2)
    texts.append(t)
    # heading angle theta from the world x direction
    theta = float(np.asarray(pose, dtype=float)[2])
    rad = 1.2 * b
    ax.plot([P[0], P[0] + 1.5 * rad], [P[1], P[1]], ls="--", lw=0.8, color="0.4", zorder=4)
    arc = Arc(P, 2 * rad, 2 * rad, theta1=min(0.0, np.degrees(theta)),
              theta2=max(0.0, np.degrees(theta)), color="0.15", lw=0.9, zorder=6)
    out["theta_arc"] = ax.add_patch(arc)
    half = theta / 2
    texts.append(ax.text(P[0] + 1.15 * rad * np.cos(half), P[1] + 1.15 * rad * np.sin(half),
                         r"$\theta$", ha="left", va="center", fontsize=12, zorder=7))
    for target, where, text in ((P, P - 1.25 * b * fwd + 0.3 * b * left, "$P = (x, y)$"),
                                (g["cm"], g["cm"] + 0.9 * b * fwd + 0.75 * b * left, "CM")):
        texts.append(ax.annotate(text, xy=target, xytext=where, fontsize=10, ha="center",
                                 va="center", zorder=7,
                                 arrowprops={"arrowstyle": "-", "lw": 0.7, "color": "0.3",
                                             "shrinkA": 2, "shrinkB": 3}))
    out["texts"] = texts
    return out


def plot_robot_geometry(params: RobotParams | None = None, pose=(0.42, 0.3, 0.55), *,
                        title: str = "Fig. 1 (reproduced): differential-drive robot"):
    """The paper's Fig. 1: a differential-drive robot in the world frame, annotated.

    Draws the world frame ``X, Y``, the robot at ``pose`` at true scale with its
    wheels (radius ``r``) at ``b`` either side of the reference point
    ``P = (x, y)``, the centre of mass ``CM`` a distance ``d`` ahead, the
    heading ``theta`` and the body frame ``x_b, y_b``.

    Parameters
    ----------
    params : RobotParams, optional
        Default ``RobotParams()``.
    pose : array_like, shape (3,)
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    p = RobotParams() if params is None else params
    fig, ax = plt.subplots(figsize=(6.5, 5.2))
    pose = np.asarray(pose, dtype=float)
    reach = 2.2 * p.b + p.d
    span = max(pose[0], pose[1]) + reach
    for vec, name in (((1.0, 0.0), "$X$"), ((0.0, 1.0), "$Y$")):
        _arrow(ax, np.zeros(2), 0.55 * span * np.asarray(vec), name, "0.1", text_offset=1.08,
               fontsize=12)
    ax.text(-0.02 * span, -0.02 * span, "$O$", ha="right", va="top", fontsize=11)
    draw_robot(ax, pose, p, annotate=True, color="C0")
    ax.plot([], [], "o", ms=4, color="k", label="reference point $P=(x, y)$ (axle midpoint)")
    ax.plot([], [], "o", ms=5, mfc="w", mec="C0", mew=1.3, label=f"centre of mass CM ($d$ = "
            f"{p.d:g} m ahead)")
    ax.plot([], [], "s", color="0.2", label=f"wheels ($r$ = {p.r:g} m, $b$ = {p.b:g} m)")
    ax.set_xlim(-0.08 * span, pose[0] + reach)
    ax.set_ylim(-0.08 * span, pose[1] + reach)
    ax.set_aspect("equal")
    ax.set_xlabel("$X$ (m)")
    ax.set_ylabel("$Y$ (m)")
    ax.legend(loc="upper left", fontsize=8.5)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_robot_paths(paths: Mapping[str, np.ndarray], params: RobotParams | None = None, *,
                     n_robots: int = 5, scale: float = 1.0, ax=None, title: str = "Paths",
                     colors: Sequence | None = None):
    """Planar paths with the robot drawn at a few poses along each (a square marks the end).

    Parameters
    ----------
    paths : mapping str -> ndarray, shape (n, >= 3)
        Label -> poses ``x, y, theta`` (further columns are ignored).
    params : RobotParams, optional
        Geometry of the drawn robots.
    n_robots : int
        Robots drawn per path, evenly spaced in sample index (ends included); a pose another
        path has already drawn (e.g. a common start) is drawn once.
    scale : float
        Drawing scale of the robots.
    ax : matplotlib.axes.Axes, optional
    title : str
    colors : sequence of colors, optional
        One per path; default the colour cycle.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.5, 4.5))
    p = RobotParams() if params is None else params
    drawn: list[np.ndarray] = []  # poses already drawn: paths that share one (a common start)
    near = 0.5 * scale * p.b  # show a single robot there, not outlines on top of each other
    for i, (name, states) in enumerate(paths.items()):
        X = np.asarray(states, dtype=float)
        color = colors[i] if colors is not None else f"C{i}"
        ax.plot(X[:, 0], X[:, 1], color=color, lw=1.6, label=name, zorder=5)
        ax.plot(*X[-1, :2], "s", color=color, ms=4, zorder=5)
        for k in np.linspace(0, len(X) - 1, max(n_robots, 0)).round().astype(int):
            pose = X[k, :3]
            if any(np.hypot(*(pose[:2] - q[:2])) < near
                   and abs(wrap_angle(pose[2] - q[2])) < 0.2 for q in drawn):
                continue
            drawn.append(pose)
            draw_robot(ax, pose, params, scale=scale, color=color, markers=False, alpha=0.8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


def plot_friction(params: RobotParams, smoothings: Sequence[float] = (0.01, 0.05, 0.2), *,
                  wheel_speed_max: float = 1.0, n: int = 801,
                  title: str = "Wheel friction: viscous + tanh-smoothed Coulomb"):
    """Friction torque against wheel speed for several Coulomb smoothing speeds.

    Parameters
    ----------
    params : RobotParams
        ``viscous`` and ``coulomb`` are used; ``coulomb_smoothing`` is replaced
        by each value of ``smoothings``.
    smoothings : sequence of float
        Smoothing speeds, rad/s.
    wheel_speed_max : float
        The plot spans ``[-wheel_speed_max, wheel_speed_max]`` rad/s.
    n : int
        Samples.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    w = np.linspace(-wheel_speed_max, wheel_speed_max, n)
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for s in smoothings:
        tau = friction_torque(w, params.with_(coulomb_smoothing=s))
        ax.plot(w, tau, label=f"smoothing {s:g} rad/s")
    ideal = params.viscous * w + params.coulomb * np.sign(w)
    ideal[np.abs(w) < 1e-12] = np.nan
    ax.plot(w, ideal, "k--", lw=1, label="viscous + sign (not smoothed)")
    ax.set_ylabel("friction torque (N m)")
    ax.set_title(title)
    return finish_figure(fig, xlabel="wheel speed (rad/s)", axes=ax, legend=ax)


def plot_signals(t, signals: Mapping[str, np.ndarray], *, ylabel: str, title: str = "",
                 styles: Mapping[str, str] | None = None, xlabel: str = "t (s)", ax=None):
    """Several signals against time on one axes.

    Parameters
    ----------
    t : array_like, shape (n,)
    signals : mapping str -> array_like, shape (n,)
        Label -> values.
    ylabel, title, xlabel : str
    styles : mapping str -> str, optional
        Label -> matplotlib format string (e.g. ``"--"``).
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(6.5, 3.6))
    styles = styles or {}
    for name, y in signals.items():
        ax.plot(t, y, styles.get(name, "-"), label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    if ax.figure is fig and len(fig.axes) == 1:
        fig.tight_layout()
    return fig


def _broken(t, angle, jump: float = np.pi / 2):
    """Wrapped angle with NaNs inserted where consecutive samples jump by more than ``jump``.

    Wrapping (and one-argument arctangents) make angles jump by 2 pi (or pi); breaking the
    line there keeps the plot from drawing vertical strokes across it.
    """
    t = np.asarray(t, dtype=float)
    a = wrap_angle(angle)
    jumps = np.flatnonzero(np.abs(np.diff(a)) > jump)
    return np.insert(t, jumps + 1, np.nan), np.insert(a, jumps + 1, np.nan)


def plot_angles(t, panels: Mapping[str, Mapping[str, np.ndarray]], *,
                ylabel: str = r"heading $\theta$ (rad)",
                styles: Mapping[str, str | Mapping] | None = None, suptitle: str = ""):
    """Angles against time, wrapped to ``(-pi, pi]``, one panel per case.

    Lines are broken where consecutive samples jump by more than ``pi / 2``
    (wrapping, or the ``pi`` jumps of a one-argument arctangent).

    Parameters
    ----------
    t : array_like, shape (n,)
    panels : mapping str -> mapping str -> array_like, shape (n,)
        Panel title -> (label -> angles in rad).
    ylabel : str
    styles : mapping str -> str or mapping, optional
        Label -> matplotlib format string, or a dict of ``Axes.plot`` keyword
        arguments (e.g. ``{"lw": 5, "alpha": 0.3}``).
    suptitle : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    styles = styles or {}
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 3.8), sharey=True, squeeze=False)
    for ax, (title, series) in zip(axes[0], panels.items(), strict=True):
        for name, a in series.items():
            style = styles.get(name, "-")
            args, kw = ((style,), {}) if isinstance(style, str) else ((), dict(style))
            ax.plot(*_broken(t, a), *args, label=name, **kw)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("t (s)")
        ax.set_yticks(np.pi * np.array([-1, -0.5, 0, 0.5, 1]),
                      [r"$-\pi$", r"$-\pi/2$", "0", r"$\pi/2$", r"$\pi$"])
    axes[0, 0].set_ylabel(ylabel)
    handles, labels = [], []
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=8)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout(rect=(0, 0.08 + 0.05 * ((len(labels) - 1) // 3), 1, 1))
    return fig
