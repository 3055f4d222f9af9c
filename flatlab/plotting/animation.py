"""Formations that move: animations of a run, for notebooks (JavaScript) and files (GIF).

Robots are drawn as oriented bodies (the outline of :func:`flatlab.plotting.robot.robot_geometry`)
in one colour each (:func:`robot_colors`, the same colour as in every other flatlab figure),
with the trace of the path driven so far, the planned reference path (dashed), and each
follower's slot link: a grey line from its parent robot to the slot it should occupy (``x``).
With several trials (a Monte Carlo batch) the positions of all trials are drawn as a cloud
around the bodies of one trial, so the spread can be watched as it grows or shrinks.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.collections import PolyCollection

from ..params import RobotParams

__all__ = ["animate_formation", "animation_html", "robot_colors", "save_gif", "gif_timing",
           "MAX_LEGEND_ROBOTS", "GIF_FPS", "GIF_MAX_FRAMES", "GIF_MAX_FRAMES_CROWD"]

# the jshtml player's Font Awesome icons would need the network: plain characters instead
_ICONS = {
    "fa-play fa-flip-horizontal": "&#9664;",
    "fa-fast-backward": "|&#9664;&#9664;",
    "fa-step-backward": "|&#9664;",
    "fa-fast-forward": "&#9654;&#9654;|",
    "fa-step-forward": "&#9654;|",
    "fa-pause": "||",
    "fa-play": "&#9654;",
    "fa-minus": "&minus;",
    "fa-plus": "+",
}


def robot_colors(n: int) -> list[str]:
    """The colour of robot ``0 .. n-1`` (leader first) in every flatlab figure.

    Parameters
    ----------
    n : int
        Number of robots.

    Returns
    -------
    list of str
        Matplotlib colour-cycle names ``"C0"``, ``"C1"``, ... (repeating after ten).
    """
    return [f"C{i % 10}" for i in range(n)]


def _outline(params: RobotParams, scale: float) -> np.ndarray:
    """Body outline (5, 2) in the body frame: along the heading, along the axle (left)."""
    b, d = scale * params.b, scale * params.d
    back, front, half = -0.6 * b, d + 0.6 * b, 0.75 * b
    nose = front - 0.3 * b
    return np.array([(back, half), (back, -half), (nose, -half), (front, 0.0), (nose, half)])


#: Above this many robots an animation draws all paths as one artist and its legend has two
#: entries (the leader, "N followers"): a 301-entry legend took minutes to draw per frame.
MAX_LEGEND_ROBOTS = 12
#: Frames per second of the animation ``flatlab simulate --animate`` writes.
GIF_FPS = 5
#: At most this many frames in that animation: a longer run plays faster than real time (its
#: title says how much faster), so the file and the time to draw it stay bounded.
GIF_MAX_FRAMES = 200
#: The bound above :data:`MAX_LEGEND_ROBOTS` robots, where every frame draws hundreds of bodies.
GIF_MAX_FRAMES_CROWD = 40


def gif_timing(duration: float, robots: int = 1, *, fps: int = GIF_FPS,
               max_frames: int = GIF_MAX_FRAMES):
    """Frames and speed-up of an animation of a ``duration``-second run played at ``fps``.

    Real time (one second of the run per second of playback) while that needs at most
    ``max_frames`` frames (:data:`GIF_MAX_FRAMES_CROWD` above :data:`MAX_LEGEND_ROBOTS`
    robots); beyond, that many frames and the run played faster.

    Parameters
    ----------
    duration : float
        Simulated time, s (>= 0).
    robots : int
        Robots drawn.
    fps : int
        Frames per second of playback, >= 1.
    max_frames : int
        >= 2.

    Returns
    -------
    frames : int
        Frames to draw, >= 2.
    speedup : float
        Simulated seconds per second of playback (1.0: real time).

    Examples
    --------
    >>> gif_timing(15.0)
    (76, 1.0)
    >>> frames, speedup = gif_timing(60.0, fps=10)
    >>> frames, round(speedup, 3)
    (200, 3.015)
    >>> gif_timing(15.0, robots=300)[0]
    40
    """
    if not duration >= 0 or fps < 1 or max_frames < 2:
        raise ValueError(f"duration must be >= 0, fps >= 1 and max_frames >= 2, got {duration!r}, "
                         f"{fps!r}, {max_frames!r}")
    if robots > MAX_LEGEND_ROBOTS:
        max_frames = min(max_frames, GIF_MAX_FRAMES_CROWD)
    frames = max(2, int(round(duration * fps)) + 1)
    if frames <= max_frames:
        return frames, 1.0
    return max_frames, duration * fps / (max_frames - 1)
#: Longest robot name shown in a legend, characters (longer ones end in "...").
MAX_LABEL = 24


def _short(name: str) -> str:
    return name if len(name) <= MAX_LABEL else name[: MAX_LABEL - 3] + "..."


def _joined(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Paths ``xy`` (n, robots, 2) as one polyline with a NaN gap between robots."""
    gap = np.full((1,) + xy.shape[1:], np.nan)
    pts = np.concatenate([xy, gap]).transpose(1, 0, 2).reshape(-1, 2)
    return pts[:, 0], pts[:, 1]


def _bodies(poses: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """World outlines (robots, 5, 2) of robots at ``poses`` (robots, >= 3)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    u, w = outline[None, :, 0], outline[None, :, 1]
    return np.stack([poses[:, :1] + u * c - w * s, poses[:, 1:2] + u * s + w * c], axis=-1)


def animate_formation(
    result,
    *,
    trial: int = 0,
    frames: int = 40,
    fps: int = 10,
    params: RobotParams | None = None,
    scale: float | None = None,
    spread: bool | None = None,
    show_reference: bool = True,
    title: str = "Formation",
    figsize: tuple[float, float] = (8.0, 5.4),
    dpi: int = 100,
) -> FuncAnimation:
    """Animate a formation (or tracking) run.

    Parameters
    ----------
    result : FormationResult or TrackingResult
        ``state`` shaped (n, robots, >= 3) or, for a batch, (n, trials, robots, >= 3);
        ``reference`` (n, [trials,] robots, 2, K). ``parent`` and ``names`` are used when present.
    trial : int, default 0
        The trial whose robots are drawn as bodies when the result has a trial axis.
    frames : int, default 40
        Number of frames, evenly spaced over the run (first and last sample included), >= 2.
    fps : int, default 10
        Frames per second of playback.
    params : RobotParams, optional
        Geometry of the drawn bodies; default ``RobotParams()``.
    scale : float, optional
        Drawing scale of the bodies; default: the axle half-length becomes 3 % of the
        larger side of the area driven.
    spread : bool, optional
        Draw the positions of every trial as a cloud; default: when there are several trials.
        Above :data:`MAX_LEGEND_ROBOTS` robots the paths, references and clouds are drawn as
        one artist each (in grey, the leader's colour in the legend) and the legend reads
        "leader, N followers"; names longer than 24 characters are shortened in legends.
    show_reference : bool, default True
        Dashed planned paths and the follower slots with their links.
    title : str
    figsize : (float, float)
    dpi : int
        Default 800 x 540 px, the width of flatlab's static figures in the report (and
        of ``--animate``'s GIF). Every frame is embedded: 30 frames of the paper's run
        are about 1.4 MB of HTML (half that at 72 dpi and 5.6 x 3.8 in).

    Returns
    -------
    matplotlib.animation.FuncAnimation
        Its figure is closed (so notebooks do not also show it as a still); show it with
        :func:`animation_html` or write it with :func:`save_gif`.

    Raises
    ------
    ValueError
        If ``frames < 2``, ``fps < 1``, ``trial`` is out of range or the state is not shaped
        as described.
    """
    if frames < 2:
        raise ValueError(f"frames must be >= 2, got {frames}")
    if fps < 1:
        raise ValueError(f"fps must be >= 1, got {fps}")
    X = np.asarray(result.state, dtype=float)
    R = np.asarray(result.reference, dtype=float)
    if X.ndim == 2:  # a single robot without a robot axis
        X, R = X[:, None], R[:, None]
    if X.ndim == 3:
        X, R = X[:, None], R[:, None]
    if X.ndim != 4 or X.shape[-1] < 3:
        raise ValueError(f"state must be (n, [trials,] robots, >= 3), got {np.shape(result.state)}")
    n, trials, robots = X.shape[:3]
    if not 0 <= trial < trials:
        raise ValueError(f"trial must be in 0..{trials - 1}, got {trial}")
    if R.ndim == X.ndim and R.shape[1] != trials:
        R = np.broadcast_to(R, X.shape[:3] + R.shape[3:])
    spread = trials > 1 if spread is None else spread
    t = np.asarray(result.t, dtype=float)
    names = list(getattr(result, "names", ()) or [f"robot {i}" for i in range(robots)])
    parent = getattr(result, "parent", None)
    parent = np.full(robots, -1) if parent is None else np.asarray(parent)
    colors = robot_colors(robots)
    idx = np.unique(np.linspace(0, n - 1, frames).round().astype(int))

    p = RobotParams() if params is None else params
    xy = X[..., :2].reshape(-1, 2)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    extent = float(max(hi - lo)) or 1.0
    if scale is None:
        scale = 0.03 * extent / p.b
    outline = _outline(p, scale)

    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    pad = 0.08 * extent + 1.5 * scale * p.b
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    Xj, Rj = X[:, trial], R[:, trial]
    compact = robots > MAX_LEGEND_ROBOTS
    if compact:  # one artist for all traces and one for all references; a two-entry legend
        if show_reference:
            ax.plot(*_joined(Rj[..., 0]), "--", color="0.5", lw=0.6, alpha=0.6)
        ax.plot([], [], color=colors[0], lw=1.4, label=_short(names[0]))
        followers_line = ax.plot([], [], color="0.35", lw=0.8,
                                 label=f"{robots - 1} followers")[0]  # fmt: skip
        traces = [followers_line]
    else:
        if show_reference:
            for i in range(robots):
                ax.plot(Rj[:, i, 0, 0], Rj[:, i, 1, 0], "--", color=colors[i], lw=0.8, alpha=0.6)
        traces = [ax.plot([], [], color=colors[i], lw=1.4, label=_short(names[i]))[0]
                  for i in range(robots)]  # fmt: skip
    clouds = []
    if spread and compact:
        clouds = [ax.plot([], [], ".", color="0.3", ms=2, alpha=0.35, zorder=2)[0]]
    elif spread:
        clouds = [
            ax.plot([], [], ".", color=colors[i], ms=2, alpha=0.35, zorder=2)[0]
            for i in range(robots)
        ]
    followers = np.flatnonzero(parent >= 0)
    links = ax.plot([], [], color="0.45", lw=0.9, zorder=3)[0]
    slots = ax.plot([], [], "x", color="0.25", ms=5, zorder=3)[0]
    bodies = PolyCollection(
        _bodies(Xj[0, :, :3], outline), facecolors=colors, edgecolors="k", linewidths=0.6,
        alpha=0.85, zorder=4,
    )  # fmt: skip
    ax.add_collection(bodies)
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.legend(fontsize=7, loc="lower right", ncol=2 if robots > 4 else 1)
    fig.tight_layout()

    def draw(k: int):
        pose = Xj[k, :, :3]
        if compact:
            traces[0].set_data(*_joined(Xj[: k + 1, :, :2]))
        else:
            for i, line in enumerate(traces):
                line.set_data(Xj[: k + 1, i, 0], Xj[: k + 1, i, 1])
        if compact and clouds:
            clouds[0].set_data(X[k, ..., 0].ravel(), X[k, ..., 1].ravel())
        else:
            for i, cloud in enumerate(clouds):
                cloud.set_data(X[k, :, i, 0], X[k, :, i, 1])
        bodies.set_verts(_bodies(pose, outline))
        if show_reference and followers.size:
            par, slot = pose[parent[followers], :2], Rj[k, followers, :, 0]
            gaps = np.full((followers.size, 3, 2), np.nan)
            gaps[:, 0], gaps[:, 1] = par, slot
            links.set_data(gaps[..., 0].ravel(), gaps[..., 1].ravel())
            slots.set_data(slot[:, 0], slot[:, 1])
        clock.set_text(f"t = {t[k]:.1f} s" + (f", {trials} trials" if spread else ""))
        return [*traces, *clouds, bodies, links, slots, clock]

    anim = FuncAnimation(fig, draw, frames=idx, interval=1000 / fps, blit=False)
    anim.flatlab_fps = fps
    plt.close(fig)
    return anim


def animation_html(anim: FuncAnimation, *, autoplay: bool = True) -> str:
    """The animation as self-contained HTML with a player (works offline).

    matplotlib's ``to_jshtml`` with its icons replaced by plain characters (they come from a
    web font otherwise) and, with ``autoplay``, playback started when the page loads.

    Parameters
    ----------
    anim : FuncAnimation
        E.g. from :func:`animate_formation`.
    autoplay : bool, default True

    Returns
    -------
    str
        Show it in a notebook with ``IPython.display.HTML(...)``.
    """
    fps = getattr(anim, "flatlab_fps", None)
    with plt.rc_context({"savefig.dpi": anim._fig.dpi}):  # frames at the figure's own dpi
        page = anim.to_jshtml(fps=fps, default_mode="loop")
    page = re.sub(r'<link rel="stylesheet"[^>]*font-awesome[^>]*>', "", page)
    for cls, text in _ICONS.items():
        page = page.replace(f'<i class="fa {cls}"></i>', text)
    if autoplay:
        ids = re.findall(r"\banim([0-9a-f]{16,})\s*=\s*new Animation", page)
        if ids:
            page += (
                f"<script>setTimeout(function() {{ if (typeof anim{ids[0]} !== 'undefined') "
                f"{{ anim{ids[0]}.play_animation(); }} }}, 400);</script>"
            )
    return page


def save_gif(anim: FuncAnimation, path: str | Path, *, fps: int | None = None) -> Path:
    """Write the animation as an animated GIF (Pillow); returns the path.

    Parameters
    ----------
    anim : FuncAnimation
    path : path-like
        Output file, conventionally ``*.gif``.
    fps : int, optional
        Default: the rate the animation was made with (10 if unknown).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    rate = fps or getattr(anim, "flatlab_fps", None) or 10
    anim.save(path, writer=PillowWriter(fps=rate), dpi=anim._fig.dpi)
    return path
