"""Every erratum of the paper, and every equation checked correct, as records.

"Multiple Mobile Robotic Formation Control Based on Differential Flatness" is
checked equation by equation, eqs. (1)-(35), and table by table:

- :func:`errata` lists what is printed wrong, as :class:`Erratum` records
  (where, what is printed, what is right, how it was verified and whether that
  check passed, ``verified`` being computed, never typed in). The equation-level
  findings about eqs. (4)-(12) and (20)-(22) come from the sympy derivations of
  :func:`flatlab.derivations.errata`; the table- and text-level ones (Table 1's
  heading, Table 2's rows, the formation controller eqs. (30)-(34), the
  "about 0 s" of Sect. 4A, ...) are computed here from :mod:`flatlab.paper`.
- :func:`checked_correct` lists what was checked and found right, as
  :class:`Check` records.
- :func:`coverage` gives, for every equation number 1-35, its status and the
  records that cover it.
- :func:`table` and :func:`markdown_table` turn records (or any rows of dicts)
  into display rows and a Markdown table (no pandas needed).

A few numeric helpers used by the checks are public, because the notebooks use
them too: :func:`printed_follower_reference` (eqs. (10)-(12) as printed),
:func:`check_reference_derivatives` (flatlab's jets against eqs. (11)-(12) and
finite differences), :func:`error_dynamics_residual` (does a simulated error
satisfy eq. (29)/(35)?) and :func:`settling_time`.

The symbolic records need sympy (the ``notebooks`` or ``test`` extra).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import paper
from .flatness import state_to_flat
from .formation import separation_bearing, slot_position
from .jets import heading_jet
from .simulate import simulate_formation
from .tracking import flat_feedback
from .trajectory import heading_at_rest

__all__ = [
    "Erratum",
    "Check",
    "errata",
    "checked_correct",
    "coverage",
    "table",
    "markdown_table",
    "format_value",
    "printed_follower_reference",
    "check_reference_derivatives",
    "error_dynamics_residual",
    "settling_time",
]


@dataclass(frozen=True)
class Erratum:
    """Something the paper prints wrong.

    Attributes
    ----------
    equation : str
        Where: an equation (``"(6), (7)"``), a table row or a passage of text.
    printed : str
        What the paper prints.
    correct : str
        What is right.
    verification : str
        How the statement ``correct`` was checked.
    verified : bool
        Whether that check passed (computed).
    equations : tuple of int
        Equation numbers the record concerns (may be empty for tables/text).
    level : {"equation", "table", "text"}
    """

    equation: str
    printed: str
    correct: str
    verification: str
    verified: bool
    equations: tuple = ()
    level: str = "equation"


@dataclass(frozen=True)
class Check:
    """Something the paper prints right, with the check that shows it.

    Attributes
    ----------
    equation : str
    statement : str
        What holds.
    verification : str
    verified : bool
        Whether the check passed (computed).
    equations : tuple of int
    """

    equation: str
    statement: str
    verification: str
    verified: bool
    equations: tuple = ()


# --- formatting ---------------------------------------------------------------------------


def format_value(value, *, tiny: float = 1e-9) -> str:
    """Short, machine-stable text for a table cell.

    Floats get 4 significant digits; magnitudes below ``tiny`` (round-off
    level) print as ``"< 1e-09"``; booleans as yes/no, ``None`` as a dash;
    tuples, lists and dicts element by element.

    Examples
    --------
    >>> format_value((0.52, 3.1e-17, True))
    '(0.52, < 1e-09, yes)'
    """
    if value is None:
        return "–"
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if v == 0.0:
            return "0"
        if not math.isfinite(v):
            return str(v)
        if abs(v) < tiny:
            return f"< {tiny:.0e}"
        return f"{v:.4g}"
    if isinstance(value, complex | np.complexfloating):
        return f"{value.real:.4g}{value.imag:+.4g}j"
    if isinstance(value, tuple | list | np.ndarray):
        return "(" + ", ".join(format_value(v, tiny=tiny) for v in value) + ")"
    if isinstance(value, Mapping):
        return "; ".join(f"{k}: {format_value(v, tiny=tiny)}" for k, v in value.items())
    return str(value)


def markdown_table(rows: Iterable[Mapping], columns: Sequence[str] | None = None, *,
                   headers: Mapping[str, str] | None = None) -> str:
    """A Markdown table of ``rows`` (dicts), cells formatted by :func:`format_value`.

    Parameters
    ----------
    rows : iterable of mapping
    columns : sequence of str, optional
        Keys to show, in order; default the keys of the first row.
    headers : mapping key -> str, optional
        Column titles (default the keys).

    Returns
    -------
    str
        Display it in a notebook with ``IPython.display.Markdown``.
    """
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    headers = dict(headers or {})

    def cell(v) -> str:
        text = v if isinstance(v, str) else format_value(v)
        return text.replace("|", r"\|").replace("\n", " ")

    lines = ["| " + " | ".join(cell(headers.get(c, c)) for c in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def table(records: Iterable | None = None) -> list[dict]:
    """Display rows of records: :class:`Erratum` and :class:`Check` (default :func:`errata`).

    Errata give ``equation, printed, correct, verification, verified``; checks
    ``equation, statement, verification, verified``.
    """
    records = errata() if records is None else records
    rows = []
    for r in records:
        if isinstance(r, Erratum):
            rows.append({"equation": r.equation, "printed": r.printed, "correct": r.correct,
                         "verification": r.verification, "verified": r.verified})
        elif isinstance(r, Check):
            rows.append({"equation": r.equation, "statement": r.statement,
                         "verification": r.verification, "verified": r.verified})
        else:
            raise TypeError(f"expected Erratum or Check records, got {type(r).__name__}")
    return rows


# --- numeric helpers ----------------------------------------------------------------------


def printed_follower_reference(leader_flag, theta, distance: float, bearing: float) -> np.ndarray:
    """Eqs. (10)-(12) as printed: a follower reference and its first two derivatives.

    Parameters
    ----------
    leader_flag : array_like, shape (..., 2, >=3)
        ``(x_j, y_j)`` with first and second derivatives.
    theta : array_like, shape (..., >=3)
        The heading used in eq. (10) and its first two derivatives, rad.
    distance, bearing : float
        ``l_ref`` (m) and ``phi_ref`` (rad).

    Returns
    -------
    ndarray, shape (..., 2, 3)
        ``x_ref, y_ref`` of eq. (10) with the derivatives of eqs. (11), (12).
    """
    F = np.asarray(leader_flag, dtype=float)
    th = np.asarray(theta, dtype=float)
    a = bearing + th[..., 0]
    s, c = np.sin(a), np.cos(a)
    w, dw = th[..., 1], th[..., 2]
    x = np.stack([F[..., 0, 0] - distance * c,
                  F[..., 0, 1] + distance * s * w,
                  F[..., 0, 2] + distance * (dw * s + w**2 * c)], -1)
    y = np.stack([F[..., 1, 0] - distance * s,
                  F[..., 1, 1] - distance * c * w,
                  F[..., 1, 2] - distance * (dw * c - w**2 * s)], -1)
    return np.stack([x, y], -2)


def check_reference_derivatives(formation, t, robot: int = 1) -> dict:
    """Compare a follower's planned reference derivatives three ways.

    flatlab's jets (:meth:`Formation.planned_jets`) are compared with the
    printed eqs. (10)-(12) (evaluated with the parent's planned heading jet)
    and with central finite differences of the jets' own position and
    velocity. Finite differences are used only where the parent moves faster
    than ``2 v_floor``: below ``v_floor`` the heading rate is regularised by
    design (see :mod:`flatlab.tracking`), so there the jets are not exact
    derivatives.

    Parameters
    ----------
    formation : flatlab.formation.Formation
        Leader-frame formation.
    t : array_like, shape (n,)
        Uniform time grid, s.
    robot : int
        Index of the follower (in :attr:`Formation.names` order).

    Returns
    -------
    dict
        ``printed_vs_jets`` (max |difference| of orders 0, 1, 2; m, m/s, m/s^2),
        ``fd_vs_jets`` (orders 1, 2), ``scale`` (max |F'|, max |F''|),
        ``fraction_used`` (share of samples in the finite-difference comparison)
        and ``max_heading_rate`` (rad/s).
    """
    t = np.asarray(t, dtype=float)
    h = float(t[1] - t[0])
    jets = formation.planned_jets(t, 3)
    parent = int(formation.parent[robot])
    if parent < 0:
        raise ValueError("robot must be a follower (the leader has no slot)")
    P = jets[:, parent]
    theta = heading_jet(P[:, 0, :], P[:, 1, :], v_floor=formation.v_floor,
                        stopping=t >= formation.trajectory.tf)
    F = jets[:, robot, :, :3]
    printed = printed_follower_reference(P[..., :3], theta[..., :3],
                                         formation.distances[robot], formation.bearings[robot])
    speed = np.hypot(P[:, 0, 1], P[:, 1, 1])
    used = speed > 2.0 * formation.v_floor
    used[[0, -1]] = False
    fd1 = np.gradient(F[..., 0], h, axis=0)
    fd2 = np.gradient(F[..., 1], h, axis=0)
    return {
        "printed_vs_jets": tuple(float(np.abs(printed[..., k] - F[..., k]).max())
                                 for k in range(3)),
        "fd_vs_jets": (float(np.abs(fd1 - F[..., 1])[used].max()),
                       float(np.abs(fd2 - F[..., 2])[used].max())),
        "scale": (float(np.abs(F[..., 1]).max()), float(np.abs(F[..., 2]).max())),
        "fraction_used": float(used.mean()),
        "max_heading_rate": float(np.abs(theta[:, 1]).max()),
    }


def _valid(result, robot: int, margin: int = 3) -> np.ndarray:
    """Samples farther than ``margin`` steps from any guarded or clipped sample."""
    bad = result.guarded[:, robot] | result.clipped[:, robot]
    return ~(np.convolve(bad.astype(float), np.ones(2 * margin + 1), mode="same") > 0)


def error_dynamics_residual(result, robot: int, gains, *, margin: int = 3) -> tuple[float, float]:
    """How well a simulated error obeys ``e'' + rho1 e' + rho0 e = 0`` (eqs. 29, 35).

    Derivatives by central differences on the (uniform) time grid; samples
    within ``margin`` steps of a guarded or clipped sample (where the law is
    deliberately not the linear one) are left out.

    Parameters
    ----------
    result : flatlab.simulate.FormationResult or TrackingResult with a robot axis
    robot : int
    gains : flatlab.tracking.FlatGains

    Returns
    -------
    residual, scale : float
        Max ``|e'' + rho1 e' + rho0 e|`` over the used samples, and the max of
        ``|e''| + |rho1 e'| + |rho0 e|`` there (m/s^2).
    """
    e = result.error[:, robot, :]
    h = float(result.t[1] - result.t[0])
    de = (e[2:] - e[:-2]) / (2 * h)
    dde = (e[2:] - 2 * e[1:-1] + e[:-2]) / h**2
    r0, r1 = gains.rho0, gains.rho1
    res = dde + r1 * de + r0 * e[1:-1]
    scale = np.abs(dde) + np.abs(r1 * de) + np.abs(r0 * e[1:-1])
    ok = _valid(result, robot, margin)[1:-1]
    if not ok.any():
        raise ValueError("no sample outside the guarded/clipped spans")
    return float(np.abs(res[ok]).max()), float(scale[ok].max())


def settling_time(gains, *, tol: float = 0.02, horizon: float = 60.0) -> float:
    """Time after which a unit initial error stays within ``tol`` (s), for ``Gains``.

    Uses the closed-form solution of ``e'' + rho1 e' + rho0 e = 0`` from
    ``e(0) = 1, e'(0) = 0``: ``(p2 e^(p1 t) - p1 e^(p2 t)) / (p2 - p1)`` for the
    poles ``p1 != p2``, ``(1 - p t) e^(p t)`` for a double pole.
    """
    t = np.linspace(0.0, horizon, 60001)
    p1, p2 = np.roots([1.0, gains.rho1, gains.rho0]).astype(complex)
    if abs(p1 - p2) < 1e-9 * max(abs(p1), 1.0):
        e = (1.0 - p1 * t) * np.exp(p1 * t)
    else:
        e = (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)
    out = np.flatnonzero(np.abs(e.real) > tol)
    return float(t[min(out[-1] + 1, len(t) - 1)]) if out.size else 0.0


# --- the paper's runs, shared by the checks ---------------------------------------------------


@lru_cache(maxsize=4)
def _paper_run(bearing_frame: str = "leader", dt: float | None = None):
    """The paper's closed loop from Table 2's start (``dt=None``: the simulator's default).

    The follower frame is run with the frozen approximation (reference at the measured
    heading, its theta_i terms dropped, no start-up guard): the law this record has always
    characterised. The complete follower-frame law converges from the same start
    (:func:`flatlab.tracking.follower_frame_inputs`).
    """
    from dataclasses import replace

    from .tracking import ControllerConfig

    fm = paper.formation(bearing_frame=bearing_frame)
    config = None
    if bearing_frame == "follower":
        fm = replace(fm, follower_frame_law="frozen")
        config = ControllerConfig(v_floor=fm.v_floor, keep_direction=False)
    return simulate_formation(fm, initial=paper.table2_initial_poses(), dt=dt, config=config)


def _flat_accel_vs_delta(result, robot: int, target: int) -> float:
    """Max |F''_target - delta_robot| over the robot's unguarded samples."""
    fm = paper.formation()
    g = fm.gains[robot]
    X = result.state
    flags = state_to_flat(X[..., :4], result.inputs)  # (n, robots, 2, 3)
    delta = flat_feedback(result.reference[:, robot], flags[:, robot], g.rho0, g.rho1)
    ok = _valid(result, robot)
    return float(np.abs(flags[:, target, :, 2] - delta)[ok].max())


def _digits(printed: float) -> int:
    mantissa = repr(abs(printed)).split("e")[0].replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


# --- records ------------------------------------------------------------------------------------


def _numbers(text: str) -> tuple:
    return tuple(int(n) for n in re.findall(r"\((\d+)\)", text))


def _symbolic_records() -> tuple[list, list]:
    from . import derivations as der

    errs, checks = [], []
    for r in der.errata():
        if r.correct.startswith("as printed"):
            checks.append(Check(r.equation, r.correct, r.verification, r.verified,
                                _numbers(r.equation)))
        else:
            errs.append(Erratum(r.equation, r.printed, r.correct, r.verification, r.verified,
                                _numbers(r.equation), "equation"))
    return errs, checks


def _table1_theta() -> Erratum:
    h0, hf = heading_at_rest(paper.leader_trajectory())
    h7 = heading_at_rest(paper.leader_trajectory(heading0=0.0, headingf=0.0))
    straight = math.atan2(paper.LEADER_GOAL.value[1], paper.LEADER_GOAL.value[0])
    return Erratum(
        "Table 1 theta",
        "theta = 0 rad at t = 0 and at t = 15 s",
        f"the rest-to-rest quintic of eq. (24) is a straight line: theta = atan2(0.5, 1.5) = "
        f"{straight:.4f} rad at both ends (and throughout); a degree-7 plan with the jerk "
        "prescribed at the ends (paper.leader_trajectory(heading0=0, headingf=0)) meets theta = 0",
        "heading at rest of eq. (24) as the limit of the direction of motion "
        f"(trajectory.heading_at_rest): ({h0:.4f}, {hf:.4f}) rad; of the degree-7 plan: "
        f"{format_value(tuple(h7))} rad",
        bool(abs(h0 - straight) < 1e-9 and abs(hf - straight) < 1e-9
             and abs(h7[0]) < 1e-9 and abs(h7[1]) < 1e-9),
        (), "table",
    )


def _eq23() -> Erratum:
    traj = paper.leader_trajectory()
    ok = True
    for k, axis in enumerate(("x", "y")):
        for power, p in zip((5, 4, 3), paper.EQ24[axis].value, strict=True):
            q = traj.coefficients[k, power]
            ok &= float(f"{q:.{_digits(p)}g}") == p
    low = np.abs(traj.coefficients[:, :3]).max()
    h0, _ = heading_at_rest(traj)
    return Erratum(
        "(23) and its text",
        "'six terminal conditions for the six states x, y, theta, v, u_bar, omega', so a "
        "fifth-order polynomial; coefficients a_k, b_k with k = [1, ..., 5]",
        "each quintic has six coefficients a_0..a_5 (k = 0..5), fixed by F, F', F'' at both "
        "ends (three per end and output); theta and omega at rest are not free conditions "
        "(theta is the limit of the direction of motion), so Table 1's theta cannot be imposed; "
        "a_0 = b_0 = 0 only because the start is the origin",
        f"PolynomialTrajectory.from_boundary with F, F', F'' at t = 0, 15 s reproduces eq. (24) "
        f"to its printed digits ({ok}); a_0..a_2, b_0..b_2 = 0 (max {format_value(low)}); "
        f"its start "
        f"heading is {h0:.4f} rad, not Table 1's 0",
        bool(ok and low < 1e-12 and abs(h0) > 0.1),
        (23,), "equation",
    )


def _table2() -> tuple[list, list]:
    errs, checks = [], []
    rows = paper.table2_consistency()
    for name, rep in paper.TABLE2.items():
        spec = rep.value
        for end in ("initial", "final"):
            pair = [r for r in rows if r["robot"] == name and r["end"] == end]
            th0, thq = pair
            where = f"Table 2 {name} {end}"
            printed = (f"F1, F2 = {format_value(spec[end])} m with d_ref = {spec['distance']} m, "
                       f"phi_ref = {spec['bearing']} rad")
            implied = (f"the printed position implies l = {th0['implied_distance']:.4f} m and "
                       f"phi = {th0['implied_bearing']:.4f} rad (theta = 0) or "
                       f"{thq['implied_bearing']:.4f} rad (theta = {thq['theta']:.4f})")
            how = ("inverse of eq. (10) (formation.separation_bearing) with the leader at its "
                   "Table 1 position and heading 0 (Table 1) or the quintic's 0.3218 rad; "
                   "consistent means within 0.01 m and 0.01 rad (paper.table2_consistency)")
            gap = [float(np.hypot(*np.subtract(r["slot_position"], spec[end]))) for r in pair]
            if th0["consistent"] or thq["consistent"]:
                which = "Table 1's theta = 0" if th0["consistent"] else "the quintic heading"
                checks.append(Check(where, f"consistent with its d_ref, phi_ref under {which}; "
                                    + implied, how + f"; slot {min(gap):.4f} m from the printed "
                                    "position", min(gap) < 0.01, ()))
            else:
                errs.append(Erratum(
                    where, printed,
                    f"the slot of eq. (10) is {format_value(th0['slot_position'])} m "
                    f"(theta = 0) or {format_value(thq['slot_position'])} m (quintic heading); "
                    + implied, how + f"; the slots are {gap[0]:.4f} m and {gap[1]:.4f} m from "
                    "the printed position", min(gap) > 0.01, (), "table"))
    return errs, checks


def _naming() -> Erratum:
    lead = np.array(paper.LEADER_START.value)
    ok = True
    for spec in (r.value for r in paper.TABLE2.values()):
        for th in (0.0, 0.3218):
            p = slot_position(lead, th, np.array(spec["distance"]), spec["bearing"])
            d, _ = separation_bearing(lead, p, th)
            ok &= abs(float(d) - spec["distance"]) < 1e-12
    return Erratum(
        "(9) distance symbol",
        "the distance is d^ref in eq. (9), Table 2's header and Sect. 4B, but l^ref in the text "
        "of Sect. 2C, eqs. (10)-(12), (30)-(31) and the captions of Figs. 7, 8, 10",
        "one quantity, one symbol: d^ref of eq. (9) is the l^ref of eq. (10)",
        "the distance of eq. (9) evaluated at the slot of eq. (10) equals l^ref for Table 2's "
        f"distances and bearings ({ok})",
        bool(ok), (9,), "text",
    )


def _eq30_31() -> Erratum:
    lead = np.array(paper.LEADER_START.value)
    f2 = paper.TABLE2["follower2"].value
    moved = np.hypot(*(slot_position(lead, 0.0, np.array(f2["distance"]), f2["bearing"])
                       - slot_position(lead, 0.3, np.array(f2["distance"]), f2["bearing"])))
    lf, ff = _paper_run("leader"), _paper_run("follower")
    ok = bool(moved > 1e-3 and ff.final_error[1] > 0.1 and lf.final_error[1:].max() < 1e-3)
    return Erratum(
        "(30), (31)",
        "F_ref^{fs} = F - l^{refs} (cos(phi^{refs} + theta_i1), sin(phi^{refs} + theta_i1)) for "
        "both followers s = 1, 2: the heading of follower 1 (theta_i, a follower's own heading, "
        "as in eq. (10))",
        "F_ref^{fs} = F_j - l^{refs} (cos(phi^{refs} + theta_j), sin(phi^{refs} + theta_j)) with "
        "the leader's heading theta_j (the bearing of eq. (9) is measured from it): an explicit "
        "reference whose derivatives (11)-(12) follow from the leader's motion",
        "with theta_i1 in (31), follower 2's slot moves when only follower 1 turns "
        f"({moved:.3f} m for a 0.3 rad turn); simulating the paper's formation from Table 2's "
        "start with each follower's own heading (bearing_frame='follower', frozen law: the "
        "theta_i terms of (11)-(12) dropped) leaves follower1 "
        f"{ff.final_error[1]:.3f} m off its reference at 15 s, with the leader's heading all "
        f"errors are < 1 mm",
        ok, (30, 31), "equation",
    )


def _eq32() -> Erratum:
    run = _paper_run("leader")
    F = run.state[..., :2]
    printed_zero = bool(np.all(F - F == 0.0))
    fm = paper.formation()
    worst = max(r / s for r, s in (error_dynamics_residual(run, i, fm.gains[i])
                                   for i in (1, 2)))
    return Erratum(
        "(32)",
        "e_1^{f1} = F_1^{f1} - F_1^{f1}, e_2^{f1} = F_2^{f1} - F_2^{f1} (and the same for f2): "
        "the same symbol twice",
        "e^{fs} = F_ref^{fs} - F^{fs}: the reference of (30)-(31) minus the follower's actual "
        "flat output, as in eq. (25)",
        "the printed differences vanish identically (so (33) would be pure feedforward, the "
        "open loop of Figs. 6-8); with e = F_ref - F the simulated follower errors satisfy "
        f"eq. (35) (largest residual {worst:.1e} of the terms' size)",
        bool(printed_zero and worst < 1e-3), (32,), "equation",
    )


def _eq33_34() -> Erratum:
    run = _paper_run("leader")
    own = max(_flat_accel_vs_delta(run, i, i) for i in (1, 2))
    leader = min(_flat_accel_vs_delta(run, i, 0) for i in (1, 2))
    return Erratum(
        "(33), (34)",
        "delta^{fs} = F''^{fs} + rho_1^{fs} e'^{fs} + rho_0^{fs} e^{fs}; "
        "F''^{fs} - delta^{fs} = F''^{fs} - F''_1 = e''^{fs}: the reference's and the "
        "follower's accelerations share one symbol, and the follower's actual F'' appears "
        "without its superscript (it reads as the leader's F''_1)",
        "delta^{fs} = F''_ref^{fs} + rho_1^{fs} e'^{fs} + rho_0^{fs} e^{fs}; "
        "F''_ref^{fs} - delta^{fs} = F''_ref^{fs} - F''^{fs} = e''^{fs} (the follower's own "
        "acceleration equals its delta, eq. (26))",
        f"in the paper's closed loop each follower's actual F'' equals its own delta "
        f"(max difference {format_value(own)} m/s^2 where the 1/v guard is off) but not "
        f"the leader's F'' (differs by up to {leader:.3f} m/s^2)",
        bool(own < 1e-9 and leader > 1e-3), (33, 34), "equation",
    )


def _about_zero_seconds() -> Erratum:
    run = _paper_run("leader")
    g = paper.formation().leader_gains
    tx, ty = settling_time(g.x), settling_time(g.y)
    lead_max = float(run.max_error[0])
    return Erratum(
        "Sect. 4A text on Fig. 4",
        "the flatness controller 'reaches the desired trajectory in about 0 s'",
        "the leader starts at its planned position, so there is no transient to speak of "
        f"(its position error stays below {1e3 * lead_max:.1f} mm); from an initial error the "
        f"designed error dynamics (29) need {tx:.1f} s (x) and {ty:.1f} s (y) to settle to 2 %",
        "closed-loop simulation from Table 1's start pose; 2 % settling time of "
        "e'' + rho1 e' + rho0 e = 0 from e(0) = 1, e'(0) = 0 with the leader's gains "
        "(closed-form solution, errata.settling_time)",
        bool(lead_max < 1e-3 and tx > 1.0 and ty > 1.0), (), "text",
    )


@lru_cache(maxsize=1)
def _errata() -> tuple:
    sym, _ = _symbolic_records()
    t2, _ = _table2()
    return tuple(sym + [_eq23(), _table1_theta()] + t2
                 + [_naming(), _eq30_31(), _eq32(), _eq33_34(), _about_zero_seconds()])


def errata() -> list[Erratum]:
    """Every erratum found, equation-level first, then tables and text.

    Returns
    -------
    list of Erratum
        A fresh list; each ``verified`` flag is computed (sympy derivations,
        the paper's data, closed-loop simulations at the simulator's default step).
    """
    return list(_errata())


# --- checked, correct ----------------------------------------------------------------------


def _symbolic_checks() -> list:
    import sympy as sp

    from . import derivations as der

    dyn = der.lagrange_dalembert_dynamics()
    cmp_ = der.compare_dynamics()
    pap = der.paper_dynamics()
    flat = der.verify_flat_maps()
    s = dyn.symbols
    r, b = s["r"], s["b"]
    wheels = sp.simplify(dyn.E.T * dyn.S - sp.Matrix([[1, b], [1, -b]]) / r)
    u = [pap.symbols["u1"], pap.symbols["u2"]]
    affine = all(der.is_zero(sp.diff(row, ui, uj)) for row in pap.eq6 for ui in u for uj in u)

    def zero(prefix):
        keys = [k for k in flat if k.startswith(prefix)]
        return bool(keys) and all(flat[k] == 0 for k in keys)

    return [
        Check("(1), (8)", "kinematic model q' = S(q) (v, omega) for the leader and each "
              "follower", "S spans the null space of the constraint (3), A S = 0; rows 1-3 of "
              "eq. (6) (with x1 = x) equal S(q) (v, omega)",
              bool(der.is_zero(dyn.A * dyn.S) and der.is_zero(cmp_.kinematic_rows_residual)),
              (1, 8)),
        Check("(2)", "wheel speeds (1/r) [[1, b], [1, -b]] (v, omega)",
              "E(q) of eq. (4) is the transpose of the Jacobian of the wheel speeds in q': "
              "E^T S = (1/r) [[1, b], [1, -b]]; the wheel power tau . w equals dT/dt",
              bool(der.is_zero(wheels) and der.is_zero(dyn.power_residual)), (2,)),
        Check("(3)", "no side slip: x' sin(theta) - y' cos(theta) = 0, A = [sin, -cos, 0]",
              "A S = 0 symbolically", bool(der.is_zero(dyn.A * dyn.S)), (3,)),
        Check("(4) general form", "M q'' + V q' = E tau - A^T lambda with the printed M, V, E",
              "Lagrange-d'Alembert derivation: M, V (Christoffel symbols) and E agree entrywise; "
              "V q' is the Euler-Lagrange velocity term",
              bool(cmp_.M_matches and cmp_.V_matches and cmp_.E_matches
                   and der.is_zero(dyn.velocity_term - dyn.V * dyn.qdot)), (4,)),
        Check("(5)", "control-affine form x' = f(x) + g(x) u",
              "every row of eq. (6) has zero second derivative in (u1, u2)", bool(affine), (5,)),
        Check("(13)-(16)", "definition of flatness; for the unicycle alpha, beta exist with "
              "q = 1 and alpha' = f(alpha, beta) holds identically",
              "the reverse map (21, corrected) along arbitrary F1(t), F2(t) satisfies (19) "
              "identically; forward o reverse and reverse o forward are the identity (v > 0)",
              zero("eq16_") and zero("forward_of_reverse_") and zero("reverse_of_forward_"),
              (13, 14, 15, 16)),
        Check("(17)-(19)", "flat output F = (x, y), F' = (v cos, v sin), dynamic extension "
              "v' = u_bar", "derivatives of F along (19) equal the forward map",
              zero("forward_") and flat["forward_xdot_matches_eq19"] == 0, (17, 18, 19)),
        Check("(21) v, u_bar, omega", "v = |F'|, u_bar = F' . F'' / |F'|, omega = "
              "(F1' F2'' - F2' F1'') / |F'|^2", "printed rows minus the derived reverse map",
              all(flat[f"eq21_printed_{k}_matches"] == 0 for k in ("v", "ubar", "omega")),
              (21,)),
        Check("(22) except F2''", "F1, F2, F1', F2', F1'' in terms of the state",
              "printed rows minus the derived forward map",
              all(flat[f"eq22_printed_{k}_matches"] == 0
                  for k in ("x", "y", "xdot", "ydot", "xddot")), (22,)),
    ]


def _numeric_checks() -> list:
    traj = paper.leader_trajectory()
    ok24 = True
    for k, axis in enumerate(("x", "y")):
        for power, p in zip((5, 4, 3), paper.EQ24[axis].value, strict=True):
            ok24 &= float(f"{traj.coefficients[k, power]:.{_digits(p)}g}") == p
    state, inputs = traj.state(np.array([traj.t0, traj.tf]))
    ends = np.column_stack([state[:, [0, 1, 3]], inputs[:, [1, 0]]])  # x, y, v, omega, u_bar
    want = np.array([[paper.TABLE1[k].value[i] for k in ("x", "y", "v", "omega", "u_bar")]
                     for i in (0, 1)])
    run = _paper_run("leader")
    fm = paper.formation()
    res = [error_dynamics_residual(run, i, fm.gains[i]) for i in range(3)]
    acc = [_flat_accel_vs_delta(run, i, i) for i in range(3)]
    poles = np.concatenate([np.concatenate([g.x.poles, g.y.poles]) for g in fm.gains])
    return [
        Check("(24)", "leader trajectory coefficients", "rest-to-rest quintic from Table 1's "
              "positions (zero velocity and acceleration at both ends) rounded to the printed "
              "significant digits", bool(ok24), (24,)),
        Check("Table 1 x, y, v, omega, u_bar", "terminal positions (0, 0) -> (1.5, 0.5) m, at "
              "rest at both ends", "state and inputs of eq. (24) at t = 0, 15 s",
              bool(np.allclose(ends, want, atol=1e-9)), ()),
        Check("(25)-(29)", "e = F^d - F; delta = F^d'' + rho1 e' + rho0 e realised as F'' = "
              "delta; error dynamics e'' + rho1 e' + rho0 e = 0, stable for the printed gains",
              "paper's closed loop (leader): F'' of the robot equals delta "
              f"(max {format_value(acc[0])} m/s^2 outside the 1/v guard), the simulated error "
              f"obeys (29) (residual {res[0][0] / res[0][1]:.1e} of the terms' size); all "
              "error poles of the Sect. 4 gains in the open left half-plane",
              bool(acc[0] < 1e-9 and res[0][0] < 1e-3 * res[0][1] and np.all(poles.real < 0)),
              (25, 26, 27, 28, 29)),
        Check("(35)", "follower error dynamics e'' + rho1^{fs} e' + rho0^{fs} e = 0",
              "paper's closed loop from Table 2's start, leader-frame references: both "
              "followers' errors obey (35) (residuals "
              + ", ".join(f"{r / s:.1e}" for r, s in res[1:]) + " of the terms' size)",
              bool(all(r < 1e-3 * s for r, s in res[1:])), (35,)),
    ]


@lru_cache(maxsize=1)
def _checked() -> tuple:
    _, sym = _symbolic_records()
    _, t2 = _table2()
    return tuple(_symbolic_checks() + sym + _numeric_checks() + t2)


def checked_correct() -> list[Check]:
    """What was checked and found right (eqs. and table rows), as :class:`Check` records."""
    return list(_checked())


def coverage() -> list[dict]:
    """Status of every equation (1)-(35): ``equation``, ``status``, ``records``.

    ``status`` is ``"correct"``, ``"erratum"`` or ``"erratum in part"`` (an
    erratum in one row, the rest checked correct); ``records`` names the
    records covering it.
    """
    errs, oks = errata(), checked_correct()
    rows = []
    for n in range(1, 36):
        e = [r.equation for r in errs if n in r.equations]
        c = [r.equation for r in oks if n in r.equations]
        status = ("erratum in part" if e and c else "erratum" if e
                  else "correct" if c else "not checked")
        rows.append({"equation": f"({n})", "status": status, "records": "; ".join(e + c)})
    return rows
