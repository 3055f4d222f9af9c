"""Gains, poles, damping and the responses they give: the logic of the explorer notebook.

One setting is a damping ratio ``zeta`` and a natural frequency ``omega_n`` of the error
dynamics ``e'' + rho1 e' + rho0 e = 0`` (eq. 29), equivalently the gains
``rho0 = omega_n**2``, ``rho1 = 2 zeta omega_n`` or the two error poles. :func:`explore`
computes everything that follows from one setting: the poles, the error's
response to an initial offset (``control.initial_response``) with its 2 % settling time and
overshoot, and the paper's three-robot formation run with those gains on every robot.
:func:`plot_exploration` draws one setting, :func:`plot_explorer_grid` a small grid of them
(the static rendering the HTML report shows), and :func:`explorer_widgets` wires sliders for
gains and for damping/frequency together (ipywidgets, live in Jupyter).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import matplotlib.pyplot as plt
import numpy as np

from ..tracking import FlatGains, Gains

__all__ = [
    "Exploration",
    "explore",
    "explorer_widgets",
    "plot_exploration",
    "plot_explorer_grid",
]

SETTLING_BAND = 0.02  # fraction of the initial error: the 2 % settling time


@dataclass(frozen=True)
class Exploration:
    """Everything that follows from one gain setting (see :func:`explore`).

    Attributes
    ----------
    gains : Gains
        ``rho0, rho1`` (the same on both flat outputs and every robot).
    damping_ratio, natural_frequency : float
        ``zeta = rho1 / (2 sqrt(rho0))`` and ``omega_n = sqrt(rho0)`` (rad/s) of the
        second-order polynomial (``control.damp`` gives these per pole, which differs once the
        poles are real and distinct).
    poles : ndarray, shape (2,)
        The error poles (complex).
    t, error : ndarray, shape (n,)
        Time (s) and the error ``e(t)`` (m) from ``e(0) = e0``, ``e'(0) = 0``.
    settling_time : float
        Last time ``|e|`` leaves the band ``2 % * |e0|`` (s); ``inf`` if it never enters it.
    overshoot : float
        ``max(-e) / e0`` (fraction of the initial error crossed beyond zero), >= 0.
    formation : FormationResult or None
        The paper's formation run from Table 2's start with these gains.
    """

    gains: Gains
    damping_ratio: float
    natural_frequency: float
    poles: np.ndarray
    t: np.ndarray
    error: np.ndarray
    settling_time: float
    overshoot: float
    formation: object | None = None

    def summary(self) -> str:
        """One line: gains, poles, damping, frequency, settling time and overshoot."""
        p = ", ".join(_fmt_pole(z) for z in self.poles)
        settling = (
            f"> {self.t[-1]:g} s"
            if math.isinf(self.settling_time)
            else f"{self.settling_time:.3g} s"
        )
        line = (
            f"rho0 = {self.gains.rho0:.4g}, rho1 = {self.gains.rho1:.4g} | poles {p} | "
            f"zeta = {self.damping_ratio:.3g}, omega_n = {self.natural_frequency:.3g} rad/s | "
            f"settling (2 %) {settling}, overshoot {100 * self.overshoot:.3g} %"
        )
        if self.formation is not None:
            worst = float(np.max(np.abs(self.formation.distance_error[-1])))
            line += f" | formation: final distance error {worst:.2e} m"
        return line


def _fmt_pole(z: complex) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-9:
        return f"{z.real:.3g}"
    return f"{z.real:.3g}{z.imag:+.3g}j"


def explore(
    damping_ratio: float | None = None,
    natural_frequency: float | None = None,
    *,
    gains: Gains | None = None,
    e0: float = 0.1,
    horizon: float = 10.0,
    formation: bool = True,
    duration: float = 15.0,
    dt: float = 0.02,
) -> Exploration:
    """Poles, error response, settling and a formation run for one gain setting.

    Give either ``damping_ratio`` and ``natural_frequency`` or ``gains``.

    Parameters
    ----------
    damping_ratio : float, optional
        ``zeta`` > 0.
    natural_frequency : float, optional
        ``omega_n`` > 0, rad/s.
    gains : Gains, optional
        ``rho0, rho1`` instead of ``zeta, omega_n``.
    e0 : float, default 0.1
        Initial error (m) of the error response, != 0.
    horizon : float, default 10
        Length (s) of the error response, > 0.
    formation : bool, default True
        Also simulate the paper's formation (Table 2 start) with these gains on every robot.
    duration, dt : float
        Length and step (s) of the formation run.

    Returns
    -------
    Exploration

    Raises
    ------
    ValueError
        If neither or both ways of giving the setting are used, or a value is out of range.
    """
    if gains is None:
        if damping_ratio is None or natural_frequency is None:
            raise ValueError("give damping_ratio and natural_frequency, or gains")
        gains = Gains.from_damping(damping_ratio, natural_frequency)
    elif damping_ratio is not None or natural_frequency is not None:
        raise ValueError("give damping_ratio and natural_frequency, or gains, not both")
    if not (math.isfinite(e0) and e0 != 0):
        raise ValueError(f"e0 must be a finite, non-zero error (m), got {e0!r}")
    if not horizon > 0:
        raise ValueError(f"horizon must be > 0 (s), got {horizon!r}")
    poles = gains.poles()  # exact roots (an eigenvalue solver splits a double pole)
    t = np.linspace(0.0, horizon, 801)
    resp = ct.initial_response(gains.error_system(), T=t, X0=[e0, 0.0])
    error = np.asarray(resp.outputs, dtype=float).ravel()
    outside = np.flatnonzero(np.abs(error) > SETTLING_BAND * abs(e0))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = math.inf
    else:
        settling = float(t[outside[-1] + 1])
    overshoot = max(0.0, float(np.max(-np.sign(e0) * error)) / abs(e0))
    run = _formation_run(gains, duration, dt) if formation else None
    return Exploration(
        gains=gains,
        damping_ratio=gains.damping_ratio,
        natural_frequency=gains.natural_frequency,
        poles=np.sort_complex(np.asarray(poles, dtype=complex)),
        t=t,
        error=error,
        settling_time=settling,
        overshoot=overshoot,
        formation=run,
    )


def _formation_run(gains: Gains, duration: float, dt: float):
    from dataclasses import replace

    from .. import paper
    from ..formation import Formation
    from ..simulate import simulate_formation

    both = FlatGains(gains, gains)
    base = paper.formation()
    fm = Formation(
        base.trajectory,
        both,
        [replace(f, gains=both) for f in base.followers],
        bearing_frame=base.bearing_frame,
        reference=base.reference,
    )
    return simulate_formation(fm, initial=paper.table2_initial_poses(), duration=duration, dt=dt)


def plot_exploration(ex: Exploration, *, title: str | None = None):
    """One setting in three panels: the pole map, the error response, the formation's errors.

    Parameters
    ----------
    ex : Exploration
    title : str, optional
        Default: the gains and the damping.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ncols = 3 if ex.formation is not None else 2
    fig, axes = plt.subplots(1, ncols, figsize=(4.0 * ncols, 3.4))
    ax = axes[0]
    zeta_lines = (0.3, 0.7, 1.0)
    reach = 1.3 * max(float(np.max(np.abs(ex.poles))), 1.0)
    for z in zeta_lines:
        ang = math.acos(min(z, 1.0))
        ax.plot([0, -reach * math.cos(ang)], [0, reach * math.sin(ang)], ":", color="0.6", lw=0.8)
        ax.text(-reach * math.cos(ang), reach * math.sin(ang), f"ζ={z:g}", fontsize=7, color="0.4")
    ax.plot(ex.poles.real, ex.poles.imag, "x", color="C3", ms=9, mew=2, label="error poles")
    ax.axvline(0.0, color="k", lw=0.6)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlim(-reach, 0.15 * reach)
    ax.set_ylim(-reach, reach)
    ax.set_xlabel("Re s (1/s)")
    ax.set_ylabel("Im s (rad/s)")
    ax.set_title("poles")
    ax = axes[1]
    e0 = ex.error[0]
    ax.plot(ex.t, ex.error, color="k")
    ax.axhspan(-SETTLING_BAND * abs(e0), SETTLING_BAND * abs(e0), color="C2", alpha=0.2, lw=0,
               label="±2 % band")  # fmt: skip
    if math.isfinite(ex.settling_time):
        ax.axvline(ex.settling_time, color="C2", ls="--", lw=1,
                   label=f"settles at {ex.settling_time:.2g} s")  # fmt: skip
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error e (m)")
    ax.set_title(f"error from e(0) = {e0:g} m")
    ax.legend(fontsize=7, loc="upper right")
    if ex.formation is not None:
        ax = axes[2]
        res = ex.formation
        for i in range(1, len(res.names)):
            ax.plot(res.t, np.abs(res.distance_error[:, i]) + 1e-12, color=f"C{i % 10}",
                    label=res.names[i])  # fmt: skip
        ax.set_yscale("log")
        ax.set_ylim(1e-8, 2.0)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|distance error| (m)")
        ax.set_title("paper's formation, these gains")
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(
        title
        or f"ρ0 = {ex.gains.rho0:.3g}, ρ1 = {ex.gains.rho1:.3g}  (ζ = {ex.damping_ratio:.2g}, "
        f"ωn = {ex.natural_frequency:.2g} rad/s)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def plot_explorer_grid(
    damping_ratios: Sequence[float] = (0.3, 0.7, 1.0, 2.0),
    natural_frequencies: Sequence[float] = (0.5, 1.0, 2.0),
    *,
    e0: float = 0.1,
    horizon: float = 10.0,
):
    """The static explorer: error responses for a grid of damping ratios and frequencies.

    One panel per ``(omega_n, zeta)``: the response ``e(t)`` from ``e(0) = e0``, the 2 % band,
    and the gains, poles and settling time written in it.

    Parameters
    ----------
    damping_ratios : sequence of float
        Columns.
    natural_frequencies : sequence of float
        Rows, rad/s.
    e0, horizon : float
        As in :func:`explore`.

    Returns
    -------
    fig : matplotlib.figure.Figure
    table : list of Exploration
        Row by row, the settings drawn (without formation runs).
    """
    rows, cols = len(natural_frequencies), len(damping_ratios)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 1.9 * rows), sharex=True,
                             sharey=True, squeeze=False)  # fmt: skip
    table = []
    for r, wn in enumerate(natural_frequencies):
        for c, zeta in enumerate(damping_ratios):
            ex = explore(zeta, wn, e0=e0, horizon=horizon, formation=False)
            table.append(ex)
            ax = axes[r, c]
            ax.axhspan(-SETTLING_BAND * e0, SETTLING_BAND * e0, color="C2", alpha=0.2, lw=0)
            ax.plot(ex.t, ex.error, color="k", lw=1.2)
            ts = f"> {horizon:g} s" if math.isinf(ex.settling_time) else f"{ex.settling_time:.2g} s"
            ax.text(
                0.97, 0.95,
                f"ρ0={ex.gains.rho0:.3g} ρ1={ex.gains.rho1:.3g}\n"
                f"poles {', '.join(_fmt_pole(p) for p in ex.poles)}\nTs {ts}",
                transform=ax.transAxes, ha="right", va="top", fontsize=6.5,
            )  # fmt: skip
            if r == 0:
                ax.set_title(f"ζ = {zeta:g}", fontsize=9)
            if c == 0:
                ax.set_ylabel(f"ωn = {wn:g}\ne (m)", fontsize=8)
            if r == rows - 1:
                ax.set_xlabel("t (s)", fontsize=8)
    fig.suptitle(f"Error response from e(0) = {e0:g} m: damping across, frequency down",
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    return fig, table


def explorer_widgets(*, zeta: float = 0.7, omega_n: float = 1.0, formation: bool = True):
    """Sliders for ``(rho0, rho1)`` and ``(zeta, omega_n)``, kept consistent, and live plots.

    Moving a gain slider moves the damping/frequency sliders to match and the other way round;
    every change redraws :func:`plot_exploration` and its one-line summary.

    Parameters
    ----------
    zeta, omega_n : float
        Starting setting.
    formation : bool, default True
        Include the formation run (about a second per change).

    Returns
    -------
    ipywidgets.VBox
        Display it in a notebook.

    Raises
    ------
    ImportError
        With an install hint, if ipywidgets is missing.
    """
    try:
        import ipywidgets as w
        from IPython.display import display
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            f"{exc}; the explorer needs ipywidgets: pip install 'flatlab[notebooks]'"
        ) from None
    g = Gains.from_damping(zeta, omega_n)
    style = {"description_width": "8em"}
    s_zeta = w.FloatSlider(value=zeta, min=0.1, max=3.0, step=0.05, description="damping ζ",
                           style=style, continuous_update=False)  # fmt: skip
    s_wn = w.FloatSlider(value=omega_n, min=0.2, max=4.0, step=0.05, description="ωn (rad/s)",
                         style=style, continuous_update=False)  # fmt: skip
    s_r0 = w.FloatSlider(value=g.rho0, min=0.04, max=16.0, step=0.01, description="ρ0 (1/s²)",
                         style=style, continuous_update=False)  # fmt: skip
    s_r1 = w.FloatSlider(value=g.rho1, min=0.04, max=24.0, step=0.01, description="ρ1 (1/s)",
                         style=style, continuous_update=False)  # fmt: skip
    text = w.HTML()
    out = w.Output()
    busy = [False]

    def redraw(gains: Gains) -> None:
        ex = explore(gains=gains, formation=formation)
        text.value = f"<code>{ex.summary()}</code>"
        with out:
            out.clear_output(wait=True)
            fig = plot_exploration(ex)
            display(fig)
            plt.close(fig)

    def from_damping(_change) -> None:
        if busy[0]:
            return
        busy[0] = True
        gains = Gains.from_damping(s_zeta.value, s_wn.value)
        s_r0.value, s_r1.value = gains.rho0, gains.rho1
        busy[0] = False
        redraw(gains)

    def from_gains(_change) -> None:
        if busy[0]:
            return
        busy[0] = True
        gains = Gains(s_r0.value, s_r1.value)
        s_zeta.value, s_wn.value = gains.damping_ratio, gains.natural_frequency
        busy[0] = False
        redraw(gains)

    for s in (s_zeta, s_wn):
        s.observe(from_damping, names="value")
    for s in (s_r0, s_r1):
        s.observe(from_gains, names="value")
    redraw(g)
    return w.VBox([w.HBox([w.VBox([s_zeta, s_wn]), w.VBox([s_r0, s_r1])]), text, out])
