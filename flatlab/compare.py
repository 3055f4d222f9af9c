"""Controller comparison: every tracking/formation law on the same paths, robots and disturbances.

A :class:`Case` is a formation (leader plan, slots, gains), its start poses and its run
time; :func:`cases` gives the five used by the comparison notebook (the paper's
formation, an off-trajectory start, a circle, a figure-eight and a stop-and-reverse
route). :func:`run_case` runs one law on one case, on the kinematic plant
(:func:`flatlab.simulate.simulate_formation`) or on the dynamic plant with friction,
parameter errors and pose noise (:func:`flatlab.robust.simulate_robust`, the setup of
:func:`disturbed_setup`); :func:`case_metrics` reduces a run to the numbers of one table
row and :func:`comparison_table` formats a table. :func:`plot_comparison` draws the
paths and the error histories.

Metrics (maxima over the robots unless said): tracking error ``|F_d - F|`` max / rms /
final (m); final heading error against the heading each robot's plan comes to rest with (rad,
:func:`planned_headings`); formation distance and bearing errors of the
followers, rms over the run and final (m, rad); control effort
``sum over robots of int (u_bar^2 + omega^2) dt`` of the law's commands; peak wheel
speed (rad/s); the longest time a robot spends with the law's near-rest guard active
(``guarded``: what it flags is law-specific, see :mod:`flatlab.laws`) and with a limit
cutting its command (``clipped``), s; and the wall time per step (varies run to run).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .formation import Follower, Formation
from .laws import formation_follower_law, formation_law
from .params import RobotParams
from .tracking import ControllerConfig

__all__ = [
    "Case",
    "LAW_SETS",
    "cases",
    "disturbed_setup",
    "run_case",
    "planned_headings",
    "case_metrics",
    "compare_case",
    "comparison_table",
    "Table",
    "comparison_display",
    "timing_display",
    "best_by",
    "winners",
    "winners_display",
    "plot_comparison",
]

#: The law combinations compared: ``(label, tracking law, follower law)``.
LAW_SETS: tuple[tuple[str, str, str], ...] = (
    ("flatness", "flatness", "slot"),
    ("kanayama", "kanayama", "slot"),
    ("linearized", "linearized", "slot"),
    ("dfl_qp", "dfl_qp", "slot"),
    ("flatness+desai", "flatness", "desai"),
)

#: Columns of :func:`case_metrics` (without the timing) and their headings.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("max_err", "max err [m]"),
    ("rms_err", "rms err [m]"),
    ("final_err", "final err [m]"),
    ("final_heading", "final hdg [rad]"),
    ("rms_dist", "rms dist [m]"),
    ("final_dist", "final dist [m]"),
    ("final_bear", "final bear [rad]"),
    ("effort", "effort"),
    ("peak_wheel", "peak wheel [rad/s]"),
    ("guard_time", "guard [s]"),
    ("sat_time", "sat [s]"),
)


#: Time each comparison case runs past the end of its plan, s.
SETTLE = 3.0


@dataclass(frozen=True)
class Case:
    """One comparison scenario.

    Attributes
    ----------
    name : str
        Label of the case in the comparison's tables.
    formation : Formation
    initial : ndarray, shape (robots, 3)
        Start poses (the robots start at rest).
    duration : float
        Run time, s (the plan plus settling).
    """

    name: str
    formation: Formation
    initial: np.ndarray
    duration: float


def _formation(path, slots) -> Formation:
    from . import paper

    followers = [
        Follower(name, dist, bear, paper.gains(gname)) for name, dist, bear, gname in slots
    ]
    return Formation(path, paper.gains("leader"), followers)


def _start(fm: Formation, theta=None) -> np.ndarray:
    """Every robot on its planned start position at rest, heading along its plan."""
    from .simulate import formation_initial_state

    x0 = formation_initial_state(fm, None, 4)[:, :3].copy()
    if theta is not None:
        x0[:, 2] = theta
    return x0


def cases() -> dict[str, Case]:
    """The five scenarios of the comparison notebook, by name.

    - ``"paper"``: the paper's formation from Table 2's start (``theta = 0``), 15 s;
    - ``"off_start"``: the same plan, the leader 10 cm to the right of its start facing
      0.8 rad away from the path, the followers 5 cm off their slots;
    - ``"circle"``: one 1 m circle in 20 s, followers 0.4 m behind-left and behind-right;
    - ``"figure_eight"``: a lemniscate of half-width 1 m in 30 s, one follower behind;
    - ``"stop_and_reverse"``: forwards 1.5 m, stop, back up along a curve (20 s), one
      follower 0.4 m behind.

    Each runs :data:`SETTLE` s past the end of its plan.

    Returns
    -------
    dict of str to Case
    """
    from . import paper, paths

    out = {}
    fm = paper.formation()
    out["paper"] = Case("paper", fm, paper.table2_initial_poses(), 15.0 + SETTLE)
    x0 = _start(fm)
    x0[0] += (0.07, -0.07, 0.8)
    x0[1:, :2] += 0.05
    out["off_start"] = Case("off_start", fm, x0, 15.0 + SETTLE)
    circ = paths.circle((0.0, 1.0), 1.0, 20.0)
    fc = _formation(circ, [("left", 0.4, -0.6, "follower1"), ("right", 0.4, 0.6, "follower2")])
    out["circle"] = Case("circle", fc, _start(fc), 20.0 + SETTLE)
    eight = paths.lemniscate((0.0, 0.0), 1.0, 30.0)
    fe = _formation(eight, [("follower", 0.35, 0.0, "follower1")])
    out["figure_eight"] = Case("figure_eight", fe, _start(fe), 30.0 + SETTLE)
    route = paths.waypoints([[0.0, 0.0], [1.5, 0.0], [0.9, 0.3], [0.6, 0.5]], 20.0, stop_at=[1])
    fr = _formation(route, [("follower", 0.4, 0.0, "follower1")])
    out["stop_and_reverse"] = Case("stop_and_reverse", fr, _start(fr), 20.0 + SETTLE)
    return out


def disturbed_setup(case: Case, dt: float = 0.02):
    """The dynamic plant with friction, parameter errors and pose noise for ``case``.

    Nominal robot :class:`~flatlab.params.RobotParams`; true robots with viscous
    (0.005 N m s/rad) and Coulomb (0.01 N m) wheel friction, wheel radii 2 % and mass
    10 % off (uniform, per robot); pose noise (1 mm, 1 mm, 2 mrad); computed torque.

    Parameters
    ----------
    case : Case
    dt : float
        Control period, s.

    Returns
    -------
    flatlab.robust.RobustSetup
    """
    from .robust import RobustSetup, Uncertainty

    nominal = RobotParams()
    return RobustSetup(
        case.formation,
        nominal=nominal,
        true=nominal.with_(viscous=0.005, coulomb=0.01),
        uncertainty=Uncertainty(r=0.02, m=0.1),
        pose_noise=(0.001, 0.001, 0.002),
        config=ControllerConfig(v_floor=case.formation.v_floor),
        dt=dt,
        duration=case.duration,
    )


def run_case(
    case: Case,
    law: str = "flatness",
    follower_law: str = "slot",
    *,
    plant: str = "kinematic",
    dt: float = 0.02,
    options: dict | None = None,
    seed: int = 7,
):
    """Run one law on one case.

    Parameters
    ----------
    case : Case
    law : str
        A registered tracking law (:func:`flatlab.sim.parts.law_names`).
    follower_law : {"slot", "desai"}
    plant : {"kinematic", "dynamic"}
        ``"dynamic"``: :func:`disturbed_setup`, trial 0 of ``seed``.
    dt : float
        Step / control period, s.
    options : dict, optional
        The tracking law's options.
    seed : int
        Seed of the disturbed run.

    Returns
    -------
    result : flatlab.simulate.FormationResult
    seconds : float
        Wall time of the simulation.
    """
    from .sim.loop import Setup, run

    fm = case.formation
    config = ControllerConfig(v_floor=fm.v_floor)
    tl = formation_law(law, fm, config, RobotParams(), options)
    fl = formation_follower_law(follower_law, fm, config, RobotParams())
    if plant not in ("kinematic", "dynamic"):
        raise ValueError(f"plant must be 'kinematic' or 'dynamic', got {plant!r}")
    sampled = disturbed_setup(case, dt) if plant == "dynamic" else None
    setup = Setup(fm, plant=plant, config=config, law=tl, follower_law=fl, dt=dt,
                  duration=case.duration, sampled=sampled, seed=seed)
    initial = case.initial
    if plant == "dynamic":  # the robots start at rest where the case puts them
        initial = np.zeros((fm.n_robots, 5))
        initial[:, :3] = case.initial
    start = time.perf_counter()
    res = run(setup, initial=initial)
    return res, time.perf_counter() - start


def planned_headings(formation: Formation, t: float, samples: int = 4001) -> np.ndarray:
    """Each robot's planned heading as it comes to rest at time ``t`` (rad).

    The direction of each robot's planned motion at the last instant up to ``t`` where its
    planned speed is at least the formation's ``v_floor`` (turned by pi where the leader's
    plan is driven backwards there). Below that speed no law here turns a robot to follow
    its reference's direction any more (the flatness law's turn fades with ``v``), and
    the planned slots stop rotating with the leader's heading near rest
    (:meth:`flatlab.formation.Formation.planned_jets`), so this is the heading a robot
    that tracks its plan parks with.

    Parameters
    ----------
    formation : Formation
    t : float
    samples : int
        Times sampled on ``[t0, t]``.

    Returns
    -------
    ndarray, shape (robots,)
    """
    from .paths import path_direction

    tr = formation.trajectory
    ts = np.linspace(tr.t0, min(max(t, tr.t0), tr.tf), samples)
    d1 = formation.planned_jets(ts, 1)[..., 1]  # (n, robots, 2)
    speed = np.hypot(d1[..., 0], d1[..., 1])
    fast = speed >= formation.v_floor
    last = np.where(fast.any(0), len(ts) - 1 - np.argmax(fast[::-1], axis=0), 0)
    robots = np.arange(d1.shape[1])
    v = d1[last, robots]
    h = np.arctan2(v[:, 1], v[:, 0]) + np.pi * (path_direction(tr, ts[last]) < 0)
    return (h + np.pi) % (2 * np.pi) - np.pi


def case_metrics(case: Case, res, seconds: float | None = None) -> dict[str, float]:
    """The table row of one run (see the module docstring).

    Parameters
    ----------
    case : Case
    res : flatlab.simulate.FormationResult
    seconds : float, optional
        Wall time of the run: adds ``us_per_step``.

    Returns
    -------
    dict of str to float
    """
    err = np.linalg.norm(res.error, axis=-1)
    t = res.t
    h = np.diff(t)
    fol = slice(1, None)
    head = planned_headings(case.formation, case.formation.trajectory.tf)
    dth = np.abs((res.state[-1, :, 2] - head + np.pi) % (2 * np.pi) - np.pi)
    u = res.inputs
    omega = u[..., 1] if res.torques is None else res.state[..., 4]
    power = u[..., 0] ** 2 + omega**2
    effort = float(np.sum(0.5 * (power[1:] + power[:-1]) * h[:, None]))
    guarded, clipped = res.guarded[:-1], res.clipped[:-1]
    derr, berr = np.abs(res.distance_error[:, fol]), np.abs(res.bearing_error[:, fol])
    row = {
        "max_err": float(err.max()),
        "rms_err": float(np.sqrt(np.mean(err**2, axis=0)).max()),
        "final_err": float(err[-1].max()),
        "final_heading": float(dth.max()),
        "rms_dist": float(np.sqrt(np.mean(derr**2, axis=0)).max()) if derr.size else 0.0,
        "final_dist": float(derr[-1].max()) if derr.size else 0.0,
        "final_bear": float(berr[-1].max()) if berr.size else 0.0,
        "effort": effort,
        "peak_wheel": float(np.abs(res.wheel_speeds).max()),
        "guard_time": float(np.max(np.sum(guarded * h[:, None], axis=0))),
        "sat_time": float(np.max(np.sum(clipped * h[:, None], axis=0))),
    }
    if seconds is not None:
        row["us_per_step"] = 1e6 * seconds / (len(t) - 1)
    return row


def compare_case(case: Case, *, plant: str = "kinematic", dt: float = 0.02, law_sets=LAW_SETS):
    """Every law combination of ``law_sets`` on ``case``.

    Parameters
    ----------
    case : Case
    plant : {"kinematic", "dynamic"}
    dt : float
    law_sets : sequence of (label, law, follower_law)

    Returns
    -------
    rows : dict of str to dict
        :func:`case_metrics` (with ``us_per_step``) by label.
    results : dict of str to FormationResult
    """
    rows, results = {}, {}
    for label, law, follower in law_sets:
        res, sec = run_case(case, law, follower, plant=plant, dt=dt)
        rows[label] = case_metrics(case, res, sec)
        results[label] = res
    return rows, results


def comparison_table(rows: dict, columns=COLUMNS, timing: bool = False) -> str:
    """A fixed-width text table of :func:`compare_case` rows.

    Parameters
    ----------
    rows : dict of str to dict
    columns : sequence of (key, heading)
    timing : bool
        Only the wall time per step (us), instead of ``columns``.

    Returns
    -------
    str
    """
    cols = (("us_per_step", "us/step"),) if timing else tuple(columns)
    width = max(len(k) for k in rows) + 2
    head = "law".ljust(width) + " ".join(h.rjust(max(len(h), 9)) for _, h in cols)
    lines = [head]
    for label, row in rows.items():
        cells = []
        for key, h in cols:
            w = max(len(h), 9)
            cells.append(f"{row[key]:{w}.1f}" if timing else f"{row[key]:{w}.3g}")
        lines.append(label.ljust(width) + " ".join(cells))
    return "\n".join(lines)


class Table:
    """A table a notebook shows as HTML (and the report with it) and everything else as text.

    ``repr`` is the fixed-width text (what a terminal, a doctest or nbval sees);
    ``_repr_html_`` an HTML table with the column's smallest value in bold where asked.

    Parameters
    ----------
    text : str
        The fixed-width text form.
    headings : sequence of str
        Column headings, the label column's first.
    cells : sequence of sequence of str
        Formatted cells per row, the label first.
    caption : str
        Shown above the table.
    best : sequence of int
        Per row, the indices of its cells to show in bold (the winners of their column).
    """

    def __init__(self, text: str, headings, cells, caption: str = "", best=None) -> None:
        self.text = text
        self.headings = tuple(headings)
        self.cells = tuple(tuple(r) for r in cells)
        self.caption = caption
        self.best = tuple(frozenset(b) for b in best) if best is not None else \
            tuple(frozenset() for _ in self.cells)

    def __repr__(self) -> str:
        return (f"{self.caption}\n{self.text}" if self.caption else self.text)

    def _repr_html_(self) -> str:
        from html import escape

        head = "".join(f"<th>{escape(h)}</th>" for h in self.headings)
        body = []
        for row, bold in zip(self.cells, self.best, strict=True):
            tds = [f"<th style=\"text-align: left\">{escape(row[0])}</th>"]
            for j, cell in enumerate(row[1:], start=1):
                text = f"<b>{escape(cell)}</b>" if j in bold else escape(cell)
                tds.append(f"<td style=\"text-align: right\">{text}</td>")
            body.append("<tr>" + "".join(tds) + "</tr>")
        cap = f"<caption>{escape(self.caption)}</caption>" if self.caption else ""
        return (f"<table class=\"flatlab-table\">{cap}<thead><tr>{head}</tr></thead>"
                f"<tbody>{''.join(body)}</tbody></table>")


def comparison_display(rows: dict, caption: str = "", columns=COLUMNS) -> Table:
    """:func:`comparison_table` as a :class:`Table`, each column's smallest value in bold.

    Values are compared as shown (three significant digits), so equal-looking cells are
    all bold or none.

    Parameters
    ----------
    rows : dict of str to dict
        As :func:`compare_case` returns them.
    caption : str
    columns : sequence of (key, heading)

    Returns
    -------
    Table
    """
    cols = tuple(columns)
    cells = [[label] + [f"{row[k]:.3g}" for k, _ in cols] for label, row in rows.items()]
    shown = [[float(c) for c in r[1:]] for r in cells]  # what the reader sees: 3 digits
    low = [min(col) for col in zip(*shown, strict=True)]
    best = [{j + 1 for j, v in enumerate(r) if v == low[j]} for r in shown]
    return Table(comparison_table(rows, cols), ["law"] + [h for _, h in cols], cells, caption,
                 best)


def timing_display(tables: dict) -> Table:
    """Wall time per control step of every law (rows) in every table (columns), us.

    Parameters
    ----------
    tables : dict of str to dict
        ``{table name: rows}`` with rows as :func:`compare_case` returns them.

    Returns
    -------
    Table
    """
    names = list(tables)
    labels = list(next(iter(tables.values())))
    cells = [[label] + [f"{tables[n][label]['us_per_step']:.0f}" for n in names]
             for label in labels]
    width = max(len(x) for x in labels) + 2
    cols = [max(len(n), 9) for n in names]
    text = "\n".join(["law".ljust(width) + " ".join(n.rjust(w) for n, w in zip(names, cols,
                                                                              strict=True))]
                     + [r[0].ljust(width) + " ".join(c.rjust(w) for c, w in zip(r[1:], cols,
                                                                             strict=True))
                        for r in cells])
    return Table(text, ["law"] + names, cells,
                 "wall time per control step, us (this machine, this run)")


def winners_display(tables: dict, keys=None) -> Table:
    """:func:`winners` as a :class:`Table`.

    Parameters
    ----------
    tables : dict of str to dict
        ``{table name: rows}``.
    keys : sequence of str, optional
        Metrics compared; default those of :func:`winners`.

    Returns
    -------
    Table
    """
    keys = winners.__defaults__[0] if keys is None else tuple(keys)
    heads = dict(COLUMNS)
    cells = [[name] + [best_by(rows, k) for k in keys] for name, rows in tables.items()]
    return Table(winners(tables, keys), ["case"] + [heads[k] for k in keys], cells,
                 "the law with the smallest value of each metric")


def best_by(rows: dict, key: str) -> str:
    """The label of the row with the smallest ``key``.

    Parameters
    ----------
    rows : dict of str to dict
    key : str

    Returns
    -------
    str
    """
    return min(rows, key=lambda k: rows[k][key])


def plot_comparison(case: Case, results: dict, disturbed: dict | None = None, title: str = ""):
    """Paths, and the worst robot's tracking error over time per law (nominal, disturbed).

    Parameters
    ----------
    case : Case
    results : dict of str to FormationResult
        Kinematic-plant runs by label.
    disturbed : dict of str to FormationResult, optional
        Dynamic-plant runs by label: a third panel.
    title : str
        Default the case's name.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    panels = 2 if disturbed is None else 3
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4))
    ax = axes[0]
    first = next(iter(results.values()))
    ref = first.reference[..., 0]
    for i in range(ref.shape[1]):
        ax.plot(
            ref[:, i, 0],
            ref[:, i, 1],
            color="0.6",
            lw=4,
            alpha=0.5,
            label="plan" if i == 0 else None,
        )
    for k, (label, res) in enumerate(results.items()):
        for i in range(res.state.shape[1]):
            ax.plot(
                res.state[:, i, 0],
                res.state[:, i, 1],
                color=f"C{k}",
                lw=1,
                label=label if i == 0 else None,
            )
    ax.set(
        xlabel="x [m]",
        ylabel="y [m]",
        aspect="equal",
        title=f"{title or case.name}: paths (kinematic)",
    )
    ax.legend(fontsize=7)
    for bx, runs, name in (
        (axes[1], results, "kinematic"),
        (axes[-1] if disturbed else None, disturbed, "dynamic, disturbed"),
    ):
        if bx is None:
            continue
        for k, (label, res) in enumerate(runs.items()):
            err = np.linalg.norm(res.error, axis=-1).max(axis=-1)
            bx.semilogy(res.t, np.maximum(err, 1e-6), color=f"C{k}", lw=1, label=label)
        bx.set(
            xlabel="t [s]",
            ylabel="max tracking error [m]",
            ylim=(1e-6, 2.0),
            title=f"tracking error, worst robot ({name})",
        )
        bx.legend(fontsize=7)
    fig.tight_layout()
    return fig


def winners(
    tables: dict,
    keys=(
        "max_err",
        "rms_err",
        "final_err",
        "final_heading",
        "rms_dist",
        "final_dist",
        "effort",
        "peak_wheel",
    ),
) -> str:
    """Which law is best (smallest) for each metric of each table.

    Parameters
    ----------
    tables : dict of str to dict
        ``{table name: rows}`` with rows as :func:`compare_case` returns them.
    keys : sequence of str
        Metrics compared (smaller is better).

    Returns
    -------
    str
        One line per table: the best label per metric.
    """
    heads = dict(COLUMNS)
    width = max(len(k) for k in tables) + 2
    cols = [max(len(heads[k]), 14) for k in keys]
    lines = [
        "case".ljust(width) + " ".join(heads[k].rjust(w) for k, w in zip(keys, cols, strict=True))
    ]
    for name, rows in tables.items():
        lines.append(
            name.ljust(width)
            + " ".join(best_by(rows, k).rjust(w) for k, w in zip(keys, cols, strict=True))
        )
    return "\n".join(lines)
