"""Figures of the tracking, linearisation and pole-placement studies (notebooks 04 and 06).

Every function takes results (from :mod:`flatlab.simulate` or :mod:`flatlab.sweeps`)
or plain arrays, draws a new figure with labelled axes in SI units and returns it.
"""

from __future__ import annotations

from collections.abc import Mapping

import control as ct
import matplotlib.pyplot as plt
import numpy as np

from .core import finish_figure

__all__ = [
    "plot_turn_rate_vs_speed",
    "plot_guarded_start",
    "plot_v_floor_transients",
    "plot_controllability",
    "plot_open_loop",
    "plot_closed_loop",
    "plot_error_decay",
    "plot_error_poles",
    "plot_pd_root_locus",
    "plot_pole_sweep",
    "plot_saturation",
]

_FLAT = ("$F_1 = x$", "$F_2 = y$")


def _xy_panels(rows: int = 1):
    """``x`` beside ``y`` (``rows`` such pairs) on a shared time axis: ``(fig, axes)``."""
    return plt.subplots(rows, 2, figsize=(10, 3.8 if rows == 1 else 6.0), sharex=True)


def _desired_actual(axes, t, desired, actual, label: str) -> None:
    """Desired (solid) and actual (dashed) ``x`` on ``axes[0]``, ``y`` on ``axes[1]``."""
    for c, ax in enumerate(axes):
        ax.plot(t, desired[:, c], label="desired")
        ax.plot(t, actual[:, c], "--", label=label)
        ax.set_ylabel(f"{_FLAT[c]} (m)")


def _shade(ax, t, mask, label=None, color="0.85"):
    """Shade the time spans where ``mask`` is true."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(
            t[a],
            t[min(b, len(t) - 1)],
            color=color,
            lw=0,
            label=label if k == 0 else None,
            zorder=0,
        )


def plot_turn_rate_vs_speed(
    v,
    raw,
    guarded: Mapping[str, np.ndarray],
    *,
    v_floors=(),
    title: str = r"Turn rate $\omega = \delta_\perp / v$ near $v = 0$",
):
    """``|omega|`` of the raw ``1/v`` formula against the guarded ones, versus speed ``v``.

    Parameters
    ----------
    v : array_like, shape (n,)
        Speeds, m/s (plotted on a log axis).
    raw : array_like, shape (n,)
        ``delta_perp / v``, rad/s.
    guarded : mapping label -> array_like, shape (n,)
        Guarded turn rates, rad/s.
    v_floors : sequence of float
        Drawn as vertical lines.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.loglog(v, np.abs(raw), "k--", lw=1.5, label=r"raw $\delta_\perp / v$")
    for (label, w), vf in zip(
        guarded.items(), list(v_floors) + [None] * len(guarded), strict=False
    ):
        (line,) = ax.loglog(v, np.abs(w), label=label)
        if vf is not None:
            ax.axvline(vf, color=line.get_color(), lw=0.8, ls=":")
    ax.set_xlabel("speed $v$ (m/s)")
    ax.set_ylabel(r"$|\omega|$ (rad/s)")
    ax.set_title(title)
    return finish_figure(fig, legend=ax)


def plot_guarded_start(
    result,
    raw_omega,
    *,
    path_heading: float | None = None,
    t_max: float = 3.0,
    v_floor: float | None = None,
    omega_floor: float = 1e-4,
    title: str = "Start from rest with the 1/v guard",
):
    """The first seconds of a run: speed, turn rate (guarded vs raw), heading, error.

    Parameters
    ----------
    result : TrackingResult
        Single-robot run.
    raw_omega : array_like, shape (n,)
        :func:`flatlab.sweeps.unguarded_turn_rate` of the run.
    path_heading : float, optional
        Drawn as the heading the plan starts with, rad.
    t_max : float
        Right end of the time axis, s.
    v_floor : float, optional
        Drawn on the speed panel, m/s.
    omega_floor : float
        Lower limit of the (log) turn-rate axis, rad/s.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = result.t
    k = t <= t_max
    fig, axes = plt.subplots(2, 2, figsize=(9.5, 6.0), sharex=True)
    ax = axes[0, 0]
    ax.plot(t[k], result.state[k, 3], label="$v$")
    ax.plot(t[k], np.hypot(*result.reference[k, :, 1].T), "--", label="planned $v_d$")
    if v_floor is not None:
        ax.axhline(v_floor, color="C3", lw=0.8, ls=":", label=r"$v_{floor}$")
    ax.set_ylabel("speed $v$ (m/s)")
    ax = axes[0, 1]
    with np.errstate(invalid="ignore"):
        ax.semilogy(t[k], np.abs(raw_omega[k]), "k--", lw=1.2, label=r"raw $\delta_\perp/v$")
    ax.semilogy(t[k], np.abs(result.inputs[k, 1]), label="guarded (applied)")
    ax.set_ylim(bottom=omega_floor)
    ax.set_ylabel(r"$|\omega|$ (rad/s)")
    ax = axes[1, 0]
    ax.plot(t[k], result.state[k, 2], label=r"$\theta$")
    if path_heading is not None:
        ax.axhline(path_heading, color="C1", ls="--", lw=1, label="path heading")
    ax.set_ylabel(r"heading $\theta$ (rad)")
    ax = axes[1, 1]
    ax.plot(t[k], 1e3 * result.tracking_error[k], label=r"$|F^d - F|$")
    ax.set_ylabel("tracking error (mm)")
    for ax in axes.flat:
        _shade(ax, t[k], result.guarded[k], label="guard active")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes[1], legend=axes)


def plot_v_floor_transients(
    results: Mapping[str, object],
    *,
    t_max: float = 4.0,
    path_heading: float | None = None,
    title: str = r"Effect of $v_{floor}$ on the start transient",
):
    """Start transients of single-robot runs that differ in ``v_floor``.

    Parameters
    ----------
    results : mapping label -> TrackingResult
    t_max : float
        Right end of the time axis, s.
    path_heading : float, optional
        Drawn on the heading panel, rad.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(2, 2, figsize=(9.5, 6.0), sharex=True)
    for label, res in results.items():
        k = res.t <= t_max
        axes[0, 0].plot(res.t[k], res.state[k, 3], label=label)
        axes[0, 1].plot(res.t[k], res.inputs[k, 1], label=label)
        axes[1, 0].plot(res.t[k], res.state[k, 2], label=label)
        axes[1, 1].plot(res.t[k], 1e3 * res.tracking_error[k], label=label)
    if path_heading is not None:
        axes[1, 0].axhline(path_heading, color="k", ls="--", lw=0.8, label="path heading")
    axes[0, 0].set_ylabel("speed $v$ (m/s)")
    axes[0, 1].set_ylabel(r"turn rate $\omega$ (rad/s)")
    axes[1, 0].set_ylabel(r"heading $\theta$ (rad)")
    axes[1, 1].set_ylabel("tracking error (mm)")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes[1], legend=axes)


def plot_controllability(lin, *, title: str = "Jacobian linearisation along the leader's plan"):
    """Time-varying entries of ``A(t)`` and the controllability of each frozen model.

    Parameters
    ----------
    lin : flatlab.sweeps.FrozenLinearisation
        Linearisations of the extended (4-state) or kinematic (3-state) unicycle.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    A = np.array([s.A for s in lin.systems])
    fig, axes = _xy_panels()
    ax = axes[0]
    ax.plot(lin.t, A[:, 0, 2], label=r"$A_{x\theta} = -v \sin\theta$")
    ax.plot(lin.t, A[:, 1, 2], label=r"$A_{y\theta} = v \cos\theta$")
    ax.set_ylabel("entry of $A(t)$ (m/s)")
    ax.set_title(r"$A(t) = \partial f / \partial x$ along the plan")
    ax = axes[1]
    ax.semilogy(lin.t, np.maximum(lin.ctrb_sigma_min, 1e-18), label=r"$\sigma_{min}$")
    full = lin.ctrb_rank == lin.n_states
    ax.semilogy(
        lin.t[~full],
        np.maximum(lin.ctrb_sigma_min[~full], 1e-18),
        "rx",
        ms=8,
        label=f"rank < {lin.n_states}",
    )
    ax.set_ylabel("smallest singular value of ctrb(A, B)")
    ax.set_title("frozen-time controllability")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes)


def plot_open_loop(
    run, *, paper_end=None, title: str = "Fig. 3 (reproduced): leader's open-loop response"
):
    """Desired against actual flat outputs ``x(t)``, ``y(t)`` of an open-loop run.

    Parameters
    ----------
    run : flatlab.sweeps.OpenLoopRun
    paper_end : (float, float), optional
        The end point the paper reports, m, marked at the final time.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _xy_panels()
    _desired_actual(axes, run.t, run.reference, run.pose, "actual (open loop)")
    if paper_end is not None:
        for c, ax in enumerate(axes):
            ax.plot(run.t[-1], paper_end[c], "ks", ms=6, mfc="none", label="paper's end point")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes)


def plot_closed_loop(
    result, *, title: str = "Fig. 4 (reproduced): leader with the flatness controller"
):
    """Desired against actual ``x(t)``, ``y(t)`` (top) and the errors ``e = F^d - F`` (bottom).

    Parameters
    ----------
    result : TrackingResult
        Single-robot run.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _xy_panels(rows=2)
    _desired_actual(axes[0], result.t, result.reference[..., 0], result.state, "actual")
    for c in range(2):
        ax = axes[1, c]
        ax.plot(result.t, result.error[:, c], color="C2")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(f"error $e_{c + 1} = F_{c + 1}^d - F_{c + 1}$ (m)")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes[1], legend=axes[0])


def plot_error_decay(
    pred, *, floor: float = 1e-10, title: str = "Error decay after the guard releases"
):
    """Simulated ``|e|`` against the analytic solution of eq. (29), log axis.

    A dotted line ``A exp(-decay_rate t)``, the smallest such curve above the
    simulated error, shows the predicted envelope rate.

    Parameters
    ----------
    pred : flatlab.sweeps.ErrorPrediction
    floor : float
        Values below it are not drawn (integration round-off), m.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    tt = pred.t - pred.t[0]
    fig, axes = _xy_panels()
    for c, ax in enumerate(axes):
        sim = np.abs(pred.simulated[:, c])
        pr = np.abs(pred.predicted[:, c])
        ax.semilogy(
            pred.t, np.where(pr > floor, pr, np.nan), lw=3, alpha=0.4, label="eq. (29), analytic"
        )
        ax.semilogy(pred.t, np.where(sim > floor, sim, np.nan), "k", lw=0.9, label="simulated")
        ok = sim > 100 * floor
        scale = (sim[ok] * np.exp(pred.decay_rate[c] * tt[ok])).max() if ok.any() else floor
        env = scale * np.exp(-pred.decay_rate[c] * tt)
        ax.semilogy(
            pred.t,
            np.where(env > floor, env, np.nan),
            ":",
            color="C3",
            label=rf"$\propto e^{{-{pred.decay_rate[c]:.3g} t}}$",
        )
        ax.set_ylim(bottom=floor)
        ax.set_ylabel(f"$|e_{c + 1}|$ (m)")
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes)


def plot_error_poles(
    systems: Mapping[str, object], *, title: str = "Poles and zeros of the closed loops"
):
    """``control.pole_zero_plot`` of several systems on one complex plane.

    Parameters
    ----------
    systems : mapping label -> LTI system
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ct.pole_zero_plot(list(systems.values()), ax=ax, label=list(systems.keys()))
    ax.axvline(0.0, color="k", lw=0.6)
    _mark_coincident(ax, systems)
    ymax = max(float(np.abs(np.imag(ct.poles(s))).max()) for s in systems.values())
    ax.set_ylim(-1.6 * ymax - 0.1, 1.6 * ymax + 0.1)
    ax.set_xlabel(r"Re $s$ (1/s)")
    ax.set_ylabel(r"Im $s$ (1/s)")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper left", ncol=2)
    return finish_figure(fig)


def _mark_coincident(ax, systems: Mapping[str, object], decimals: int = 6) -> None:
    """Make coincident poles and zeros visible: a repeated pole is labelled with its
    multiplicity, and zeros of different systems at one place get concentric rings."""
    colours = {}
    for line in ax.get_lines():
        colours.setdefault(line.get_label(), line.get_color())
    zeros: dict[complex, list[str]] = {}
    for label, sys in systems.items():
        col = colours.get(label, "k")
        p = np.round(np.asarray(ct.poles(sys), dtype=complex), decimals - 3)
        values, counts = np.unique(p, return_counts=True)
        for v, c in zip(values, counts, strict=True):
            if c > 1:
                ax.annotate(f"double pole ({label})" if c == 2 else f"{c}-fold pole ({label})",
                            (v.real, v.imag), xytext=(6, 8), textcoords="offset points",
                            fontsize=7, color=col)  # fmt: skip
        for z in np.round(np.asarray(ct.zeros(sys), dtype=complex), decimals):
            zeros.setdefault(complex(z), []).append(label)
    for z, labels in zeros.items():
        for k, label in enumerate(labels[1:], start=1):
            ax.plot(z.real, z.imag, "o", mfc="none", mec=colours.get(label, "k"), ms=7 + 5 * k,
                    mew=1.2, label="_coincident")  # fmt: skip
        if len(labels) > 1:
            ax.annotate("zeros of " + " and ".join(labels), (z.real, z.imag), xytext=(-6, -14),
                        textcoords="offset points", fontsize=7, ha="right")  # fmt: skip


def plot_pd_root_locus(
    gains: Mapping[str, object],
    *,
    k_max: float = 3.0,
    title: str = r"Root locus of $\rho_1 (s + \rho_0/\rho_1) / s^2$",
):
    """Root locus of the double integrator under PD feedback, one panel per gain pair.

    The loop ``L(s) = k (s + z) / s^2`` with the zero ``-z = -rho0 / rho1`` fixed:
    ``k = rho1`` gives the chosen error poles (circled). The poles leave the
    origin on a circle of radius ``z`` about ``-z`` and meet again on the real
    axis at ``-2 z`` (``k = 4 z``); as ``k`` grows further one branch ends at the zero
    and the other leaves to the left. The gain runs from 0 to ``max(k_max * rho1, 6 z)``
    finely, then on to ``10^4 z`` (so the branch visibly reaches the zero).

    Parameters
    ----------
    gains : mapping label -> Gains
    k_max : float
        Largest gain drawn, as a multiple of ``rho1`` (at least ``6 z``).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = len(gains)
    cols = min(n, 2)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4 * rows), squeeze=False)
    for ax, (label, g) in zip(axes.flat, gains.items(), strict=False):
        z = g.rho0 / g.rho1
        loop = ct.tf([1.0, z], [1.0, 0.0, 0.0])
        top = max(k_max * g.rho1, 6.0 * z)
        # on to a very large gain, so the real branch visibly reaches the zero at -z
        tail = np.geomspace(top, 1e4 * z, 300)
        ks = np.unique(np.concatenate([np.linspace(0.0, top, 800), tail, [4.0 * z]]))
        ct.root_locus(loop, gains=ks, ax=ax)
        for line in ax.get_lines():
            line.set_label("_locus")
        p = g.poles()
        (mark,) = ax.plot(
            np.real(p),
            np.imag(p),
            "o",
            color="C3",
            ms=9,
            mfc="none",
            label=rf"$k = \rho_1 = {g.rho1:g}$",
        )
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_xlim(-3.2 * z, 0.6 * z)
        ax.set_ylim(-1.6 * z, 1.6 * z)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{label}: zero at {-z:.3g}", fontsize=10)
        ax.set_xlabel(r"Re $s$ (1/s)")
        ax.set_ylabel(r"Im $s$ (1/s)")
        ax.legend(handles=[mark], fontsize=8, loc="upper left")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return finish_figure(fig, title)


def plot_pole_sweep(
    sweep, *, limited=None, title: str = "Pole placement: convergence against cost"
):
    """Convergence time against peak wheel speed (left) and feedback effort (right).

    Parameters
    ----------
    sweep : flatlab.sweeps.PoleSweep
    limited : flatlab.sweeps.PoleSweep, optional
        A second sweep (e.g. with wheel saturation) drawn with other markers.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.0), sharey=True)
    series = [("unlimited", sweep, "o-")]
    if limited is not None:
        series.append(("wheels saturated", limited, "s--"))
    for label, sw, fmt in series:
        for ax, xs in zip(axes, (sw.peak_wheel_speed, sw.effort), strict=True):
            ax.plot(xs, sw.convergence_time, fmt, label=label)
    for ax, xs in zip(axes, (sweep.peak_wheel_speed, sweep.effort), strict=True):
        for p, x, y in zip(sweep.poles, xs, sweep.convergence_time, strict=True):
            ax.annotate(f"{p:g}", (x, y), textcoords="offset points", xytext=(5, 4), fontsize=8)
        ax.set_xscale("log")
    axes[0].set_xlabel("peak wheel speed (rad/s)")
    axes[1].set_xlabel(r"feedback effort $\int |\delta - \ddot F^d|^2 dt$ (m$^2$/s$^3$)")
    axes[0].set_ylabel(f"convergence time to {1e3 * sweep.tol:g} mm (s)")
    return finish_figure(fig, title + " (labels: double pole, 1/s)", legend=axes)


def plot_saturation(
    free,
    limited,
    *,
    index: int = -1,
    wheel_speed_max: float | None = None,
    t_max: float = 3.0,
    title: str = "Wheel-speed saturation",
):
    """Wheel speeds and tracking error of one sweep entry, without and with saturation.

    Parameters
    ----------
    free, limited : flatlab.sweeps.PoleSweep
        Same poles, without and with ``ControllerConfig(saturate_wheels=True)``.
    index : int
        Which pole of the sweeps to show.
    wheel_speed_max : float, optional
        The limit, rad/s, drawn as lines.
    t_max : float
        Right end of the time axis, s.
    title : str
        Figure title; the pole shown is appended to it.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _xy_panels()
    for label, sw, ls in (("unlimited", free, "-"), ("saturated", limited, "--")):
        r = sw.result
        k = r.t <= t_max
        w = r.wheel_speeds[k, index]
        axes[0].plot(r.t[k], w[:, 0], ls, color="C0", label=f"right, {label}")
        axes[0].plot(r.t[k], w[:, 1], ls, color="C1", label=f"left, {label}")
        axes[1].semilogy(r.t[k], r.tracking_error[k, index], ls, color="k", label=label)
    if wheel_speed_max is not None:
        for s in (1, -1):
            axes[0].axhline(s * wheel_speed_max, color="C3", lw=0.8, ls=":")
    axes[1].axhline(free.tol, color="C3", lw=0.8, ls=":", label=f"{1e3 * free.tol:g} mm")
    axes[0].set_ylabel("wheel speed (rad/s)")
    axes[1].set_ylabel(r"tracking error $|F^d - F|$ (m)")
    title = f"{title} (double pole at {free.poles[index]:g} 1/s)"
    return finish_figure(fig, title, xlabel="t (s)", axes=axes, legend=axes)
