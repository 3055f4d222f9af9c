"""Every erratum and omission of the paper, and every equation checked correct, as records.

"Multiple Mobile Robotic Formation Control Based on Differential Flatness" is
checked equation by equation, eqs. (1)-(35), and table by table:

- :func:`errata` lists what is printed wrong or left out, as :class:`Erratum`
  records: where, what the paper prints, what is right, and a check. The
  check is a function ``holds(form) -> bool`` applied to a candidate form (a
  sympy expression, a number, a function, a simulation setup) with the
  paper's printed form and the corrected one stored next to it; a record has
  ``passed`` only if the check rejects the printed form and accepts the
  corrected one, so a check that cannot fail never passes. ``check`` says
  whether it decides by sympy simplification (``"symbolic"``, built on
  :mod:`flatlab.derivations`) or by computation (``"numeric"``: the paper's
  data, open- and closed-loop simulations, python-control responses).
  :meth:`Erratum.to_json` gives the ``errata`` entries of ``flatlab paper
  --json``.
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
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from . import paper
from .flatmaps import state_to_flat
from .formation import separation_bearing, slot_position, wrap_angle
from .metrics import error_dynamics_residual, settling_time, valid_samples
from .simulate import simulate_formation
from .tracking import ControllerConfig, flat_feedback
from .trajectory import heading_at_rest

__all__ = [
    "Erratum",
    "Check",
    "errata",
    "withdrawn",
    "IDS",
    "TEX",
    "WITHDRAWN",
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


def _alias(name: str) -> property:
    """A read-only attribute that is another name for attribute ``name``."""
    return property(lambda self: getattr(self, name), doc=f"Same as :attr:`{name}`.")


@dataclass(frozen=True)
class Erratum:
    """Something the paper prints wrong or leaves out, with a check that can fail.

    The check is a function applied to a *form* (an expression, a number, a
    function, a setup): :attr:`holds` returns True when the form is right. A
    record has ``passed`` only if the check rejects the paper's printed form
    and accepts the corrected one, so a check that could not fail does not
    pass.

    Attributes
    ----------
    where : str
        An equation (``"(6), (7)"``), a table row or a passage of text.
    paper : str
        What the paper prints (or omits).
    correct : str
        What is right.
    check : {"symbolic", "numeric"}
        How :attr:`holds` decides: sympy simplification or a numeric computation.
    holds : callable
        ``holds(form) -> bool``: is ``form`` right?
    paper_form, correct_form
        The printed and the corrected form, the arguments :attr:`holds` is given.
    evidence : str
        What the check computes, with the numbers it found.
    equations : tuple of int
        Equation numbers the record concerns (may be empty for tables/text).
    level : {"equation", "table", "text", "omission"}
    id : str
        The record's stable number, ``"E1"`` ... (:func:`errata` sets it; a
        number is never reused, see :func:`withdrawn`).
    paper_tex, correct_tex : str
        :attr:`paper` and :attr:`correct` typeset: the same text, symbol by
        symbol, as Markdown with the maths in LaTeX between ``$...$`` (prose
        stays prose; ``v'`` is ``\\dot v``). Written in the part of LaTeX that
        both MathJax and matplotlib's mathtext parse, with no ``|`` (it would
        end a Markdown table cell). :func:`errata` sets them from :data:`TEX`
        where the text is fixed; records whose text carries computed numbers
        (Table 2 rows, E19) set them where the text is made. Empty on records
        built by hand; :func:`table` with ``tex=True`` falls back to the ASCII
        text then.
    """

    where: str
    paper: str
    correct: str
    check: str
    holds: Callable = field(repr=False, compare=False)
    paper_form: object = field(repr=False, compare=False)
    correct_form: object = field(repr=False, compare=False)
    evidence: str = ""
    equations: tuple = ()
    level: str = "equation"
    id: str = ""
    paper_tex: str = ""
    correct_tex: str = ""

    def __post_init__(self) -> None:
        if self.check not in ("symbolic", "numeric"):
            raise ValueError(f"check must be 'symbolic' or 'numeric', got {self.check!r}")
        if self.level not in ("equation", "table", "text", "omission"):
            raise ValueError(f"level must be equation, table, text or omission, got {self.level!r}")

    @cached_property
    def passed(self) -> bool:
        """The check rejects the printed form and accepts the corrected one (computed once)."""
        return bool(not self.holds(self.paper_form) and self.holds(self.correct_form))

    # names of the earlier record layout, kept for existing code
    equation = _alias("where")
    printed = _alias("paper")
    verification = _alias("evidence")
    verified = _alias("passed")

    def to_json(self) -> dict:
        """``id, where, paper, correct, check, passed, evidence, level, equations`` (JSON types)."""
        return {
            "id": self.id,
            "where": self.where,
            "paper": self.paper,
            "correct": self.correct,
            "check": self.check,
            "passed": self.passed,
            "evidence": self.evidence,
            "level": self.level,
            "equations": list(self.equations),
        }


@dataclass(frozen=True)
class Check:
    """Something the paper prints right, with the check that shows it.

    Attributes
    ----------
    equation : str
        Where it is printed (an equation or table label).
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

    Parameters
    ----------
    value : object
        A number, bool, ``None``, string or a tuple, list or dict of them.
    tiny : float
        Magnitudes of floats below it print as ``"< {tiny:g}"``.

    Returns
    -------
    str
        The cell text.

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


def markdown_table(
    rows: Iterable[Mapping],
    columns: Sequence[str] | None = None,
    *,
    headers: Mapping[str, str] | None = None,
) -> str:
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

    lines = [
        "| " + " | ".join(cell(headers.get(c, c)) for c in columns) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def table(records: Iterable | None = None, *, tex: bool = False) -> list[dict]:
    """Display rows of records: :class:`Erratum` and :class:`Check` (default :func:`errata`).

    Errata give the keys of :meth:`Erratum.to_json` (``id, where, paper,
    correct, check, passed, evidence, level, equations``); checks ``equation,
    statement, verification, verified``.

    Parameters
    ----------
    records : iterable of Erratum or Check, optional
        The records to show (default :func:`errata`); other objects are skipped.
    tex : bool
        If true, an erratum's ``paper`` and ``correct`` cells are its typeset
        forms :attr:`Erratum.paper_tex` and :attr:`Erratum.correct_tex` (maths
        between ``$...$``, for :func:`markdown_table` in a notebook), or the
        ASCII text where a record has none. Default: the ASCII text.

    Returns
    -------
    list of dict
        One row per record, in the given order.
    """
    records = errata() if records is None else records
    rows = []
    for r in records:
        if isinstance(r, Erratum):
            row = r.to_json()
            if tex:
                row["paper"] = r.paper_tex or r.paper
                row["correct"] = r.correct_tex or r.correct
            rows.append(row)
        elif isinstance(r, Check):
            rows.append(
                {
                    "equation": r.equation,
                    "statement": r.statement,
                    "verification": r.verification,
                    "verified": r.verified,
                }
            )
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
    x = np.stack(
        [
            F[..., 0, 0] - distance * c,
            F[..., 0, 1] + distance * s * w,
            F[..., 0, 2] + distance * (dw * s + w**2 * c),
        ],
        -1,
    )
    y = np.stack(
        [
            F[..., 1, 0] - distance * s,
            F[..., 1, 1] - distance * c * w,
            F[..., 1, 2] - distance * (dw * c - w**2 * s),
        ],
        -1,
    )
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
    theta = formation.planned_heading_jets(t, parent, 3)  # the heading the slots are built on
    F = jets[:, robot, :, :3]
    printed = printed_follower_reference(
        P[..., :3], theta[..., :3], formation.distances[robot], formation.bearings[robot]
    )
    speed = np.hypot(P[:, 0, 1], P[:, 1, 1])
    used = speed > 2.0 * formation.v_floor
    used[[0, -1]] = False
    fd1 = np.gradient(F[..., 0], h, axis=0)
    fd2 = np.gradient(F[..., 1], h, axis=0)
    return {
        "printed_vs_jets": tuple(
            float(np.abs(printed[..., k] - F[..., k]).max()) for k in range(3)
        ),
        "fd_vs_jets": (
            float(np.abs(fd1 - F[..., 1])[used].max()),
            float(np.abs(fd2 - F[..., 2])[used].max()),
        ),
        "scale": (float(np.abs(F[..., 1]).max()), float(np.abs(F[..., 2]).max())),
        "fraction_used": float(used.mean()),
        "max_heading_rate": float(np.abs(theta[:, 1]).max()),
    }


# --- the paper's runs, shared by the checks ---------------------------------------------------


@lru_cache(maxsize=4)
def _paper_run(bearing_frame: str = "leader", dt: float | None = None):
    """The paper's closed loop from Table 2's start (``dt=None``: the simulator's default)."""
    return simulate_formation(
        paper.formation(bearing_frame=bearing_frame), initial=paper.table2_initial_poses(), dt=dt
    )


def _flat_accel_vs_delta(result, robot: int, target: int) -> float:
    """Max |F''_target - delta_robot| over the robot's unguarded samples."""
    fm = paper.formation()
    g = fm.gains[robot]
    X = result.state
    flags = state_to_flat(X[..., :4], result.inputs)  # (n, robots, 2, 3)
    delta = flat_feedback(result.reference[:, robot], flags[:, robot], g.rho0, g.rho1)
    ok = valid_samples(result, robot)
    return float(np.abs(flags[:, target, :, 2] - delta)[ok].max())


def _digits(printed: float) -> int:
    mantissa = repr(abs(printed)).split("e")[0].replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


# --- records ------------------------------------------------------------------------------------
#
# Each erratum is built from a check function ``holds(form) -> bool`` and two forms: the
# paper's and the corrected one. The tests apply every check to both forms.


def _numbers(text: str) -> tuple:
    return tuple(int(n) for n in re.findall(r"\((\d+)\)", text))


def _symbolic_records() -> list:
    """The "as printed" findings of :func:`flatlab.derivations.errata` (checks, not errata)."""
    from . import derivations as der

    return [
        Check(r.equation, r.correct, r.verification, r.verified, _numbers(r.equation))
        for r in der.errata()
        if r.correct.startswith("as printed")
    ]


def _sym():
    import sympy as sp

    from . import derivations as der

    return sp, der


def _torque_signs() -> Erratum:
    sp, der = _sym()
    dyn, pap = der.lagrange_dalembert_dynamics(), der.paper_dynamics()
    s = dyn.symbols
    m, inertia, r, b, d = s["m"], s["I"], s["r"], s["b"], s["d"]
    v, w, tr, tl = s["v"], s["omega"], s["tau_r"], s["tau_l"]
    R = pap.symbols["R"]

    def holds(form) -> bool:
        vdot, wdot = form
        return der.is_zero(vdot - dyn.vdot) and der.is_zero(wdot - dyn.omegadot)

    printed = (pap.vdot.xreplace({R: r}), pap.omegadot.xreplace({R: r}))
    correct = (
        d * w**2 + (tr + tl) / (r * m),
        (b * (tr - tl) / r - m * d * v * w) / (inertia + m * d**2),
    )
    return Erratum(
        "(6), (7)",
        "v' = d omega^2 - (tau_r + tau_l)/(R m_o); omega' = (-d m_o v omega - (b/R)(tau_r - "
        "tau_l))/(d^2 m_o + I_o); B of (7) carries the same signs",
        "v' = d omega^2 + (tau_r + tau_l)/(r m); omega' = (b (tau_r - tau_l)/r - m d v "
        "omega)/(I + m d^2); B of (7) with the opposite sign (R is the wheel radius r)",
        "symbolic",
        holds,
        printed,
        correct,
        "the candidate (v', omega') minus the Lagrange-d'Alembert derivation "
        "(derivations.lagrange_dalembert_dynamics: S^T (M q'' + V q' - E tau) = 0 solved for "
        f"v', omega') simplifies to 0; printed minus derived v' = "
        f"{sp.simplify(printed[0] - dyn.vdot)}",
        (6, 7),
        "equation",
    )


def _eq4_terms() -> Erratum:
    sp, der = _sym()
    dyn, pap = der.lagrange_dalembert_dynamics(), der.paper_dynamics()
    lam = dyn.symbols["lambda"]
    target = dyn.M * dyn.qddot + dyn.velocity_term
    n_constraints = dyn.A.shape[0]

    def holds(form) -> bool:
        terms, multiplier = form
        if any(t.shape != (3, 1) for t in terms) or multiplier.shape != (n_constraints, 1):
            return False
        return der.is_zero(sum(terms, sp.zeros(3, 1)) - target)

    printed = (
        (sp.Matrix(pap.M * dyn.qddot), sp.Matrix(pap.V), sp.Matrix(pap.V * dyn.qdot)),
        sp.Matrix(pap.lambda_printed),
    )
    correct = ((sp.Matrix(pap.M * dyn.qddot), sp.Matrix(pap.V * dyn.qdot)), sp.Matrix([lam]))
    return Erratum(
        "(4) expanded",
        "M q'' + V + V q' = E tau - [sin, -cos, 0]^T [lambda1, lambda2, lambda3]^T; "
        "'A^T(q) in R^(m x n)'",
        "M q'' + V q' = E tau - A^T(q) lambda: V once, and one constraint (3), so a scalar "
        "lambda with A^T = [sin, -cos, 0]^T (3 x 1); A(q) in R^(m x n)",
        "symbolic",
        holds,
        printed,
        correct,
        "each left-hand term must be a 3-vector summing to the derived M q'' + V q' "
        f"(Christoffel form), and lambda must have one entry per row of A ({n_constraints}); "
        "the printed bare V is 3 x 3 and the printed lambda has 3 entries",
        (4,),
        "equation",
    )


def _state_list() -> Erratum:
    sp, der = _sym()
    pap = der.paper_dynamics()
    x1, x2, x3, x4, x5 = pap.state
    physical = pap.state_assignment

    x = sp.Symbol("x", real=True)
    y, theta, v, w = (physical[k] for k in (x2, x3, x4, x5))
    F1, F2 = sp.symbols("F_1 F_2", real=True)  # eq. (17): the flat outputs are x and y
    rate = {x: v * sp.cos(theta), y: v * sp.sin(theta), theta: w}  # eq. (1)
    rate |= {F1: rate[x], F2: rate[y]}

    def holds(form) -> bool:
        if set(form) != set(pap.state):
            return False
        rows = pap.eq6.xreplace(form)
        return all(der.is_zero(rows[k] - rate.get(form[pap.state[k]], sp.nan)) for k in range(3))

    correct = {x1: x, **physical}
    return Erratum(
        "(5), (6) state list",
        "state variables x2 = y, x3 = theta, x4 = v, x5 = omega",
        "x1 = x, x2 = y, x3 = theta, x4 = v, x5 = omega",
        "symbolic",
        holds,
        dict(physical),
        correct,
        "every state x1..x5 of (7) must be assigned, and with the assignment the first three "
        "rows of (6) must equal the rates of (1): (x, y, theta)' = (v cos, v sin, omega)",
        (5, 6),
        "equation",
    )


def _geometry_symbols():
    sp, der = _sym()
    fg = der.formation_geometry()
    g = fg.symbols
    return sp, der, fg, g["x_j"], g["y_j"], g["x_i"], g["y_i"], g["theta"], g["l"], g["phi"]


def _nonzero_somewhere(sp, expr) -> bool:
    """``expr`` is visibly nonzero at one of three fixed points (a proof it is not identically 0).

    The free symbols get fixed values in (0.3, 1.7); a value above 1e-9 (far above the ~1e-15
    of a 15-digit evaluation of these O(1) trig expressions) at any point settles the question
    without sympy's slow failing simplification. A zero everywhere tried proves nothing: the
    caller then asks sympy.
    """
    expr = sp.sympify(expr)
    free = sorted(expr.free_symbols, key=str)
    f = sp.lambdify(free, expr, "numpy")
    points = 0.3 + 1.4 * ((np.arange(3)[:, None] * 5 + np.arange(len(free))[None, :] * 3) % 11) / 10
    with np.errstate(all="ignore"):
        values = [complex(f(*p)) for p in points]
    return any(abs(v) > 1e-9 for v in values)


def _cos_sin(sp, angle):
    """cos and sin of ``angle``, with one ``+-atan2(Y, X)`` term written as ``(X, Y) / r``.

    ``r = sqrt(X^2 + Y^2)`` is simplified on its own (``sin^2 = 1 - cos^2`` in the
    radicand), which spares sympy the slow search through the expanded angle sums.
    """
    terms = sp.Add.make_args(angle)
    arcs = [(c, z) for z in terms for c in (1, -1) if isinstance(c * z, sp.atan2)]
    if len(arcs) != 1:
        return sp.expand_trig(sp.cos(angle)), sp.expand_trig(sp.sin(angle))
    c, z = arcs[0]
    Y, X = (c * z).args
    rest = angle - z
    r2 = sp.expand(X**2 + Y**2).replace(  # sin^2 = 1 - cos^2, then expand: l^2 for a slot
        lambda e: e.is_Pow and e.exp == 2 and isinstance(e.base, sp.sin),
        lambda e: 1 - sp.cos(e.base.args[0]) ** 2,
    )
    r = sp.sqrt(sp.expand(r2))
    ca, sa = X / r, c * Y / r  # cos and sin of z = c atan2(Y, X)
    return (
        sp.expand_trig(ca * sp.cos(rest) - sa * sp.sin(rest)),
        sp.expand_trig(sa * sp.cos(rest) + ca * sp.sin(rest)),
    )


def _returns_phi(sp, der, bearing, phi) -> bool:
    """cos and sin of ``bearing`` equal those of ``phi`` identically."""
    dc, ds = _cos_sin(sp, bearing)
    dc, ds = dc - sp.cos(phi), ds - sp.sin(phi)
    if _nonzero_somewhere(sp, dc) or _nonzero_somewhere(sp, ds):
        return False
    return der.is_zero(dc) and der.is_zero(ds)


def _eq9_bearing() -> Erratum:
    sp, der, fg, xj, yj, xi, yi, theta, ell, phi = _geometry_symbols()
    place = {xi: fg.follower_reference[0], yi: fg.follower_reference[1]}

    def holds(bearing) -> bool:
        return _returns_phi(sp, der, bearing.xreplace(place), phi)

    return Erratum(
        "(9) bearing",
        "phi_ref = pi - atan2(y_i - y_j, x_i - x_j) - theta_j",
        "phi_ref = atan2(y_j - y_i, x_j - x_i) - theta (mod 2 pi), theta the heading of (10)",
        "symbolic",
        holds,
        fg.paper_bearing,
        fg.bearing,
        "the candidate bearing evaluated at the follower placed by (10) must return phi "
        "(cos and sin, sympy); the printed form returns -phi - 2 theta, equal to phi only where "
        f"{fg.consistency_condition}",
        (9, 10),
        "equation",
    )


def _heading_pair(sp, theta_bearing, theta_reference, xj, yj, ell, phi):
    """Bearing of eq. (9) (atan2 form) from ``theta_bearing`` at the (10) slot built with
    ``theta_reference``."""
    a = phi + theta_reference
    xi, yi = xj - ell * sp.cos(a), yj - ell * sp.sin(a)
    return sp.atan2(yj - yi, xj - xi) - theta_bearing


def _eq9_10_heading() -> Erratum:
    sp, der, _, xj, yj, _, _, _, ell, phi = _geometry_symbols()
    th_i, th_j = sp.symbols("theta_i theta_j", real=True)

    def holds(form) -> bool:
        h9, h10 = form
        return _returns_phi(sp, der, _heading_pair(sp, h9, h10, xj, yj, ell, phi), phi)

    residual = sp.simplify(sp.cos(_heading_pair(sp, th_j, th_i, xj, yj, ell, phi)) - sp.cos(phi))
    return Erratum(
        "(9), (10) heading",
        "(9) measures phi_ref from the leader's heading theta_j, (10)-(12) place the reference "
        "with the follower's theta_i (and set theta_ref = theta_i)",
        "one heading in both. Both readings are implementable: the leader's theta_j in (9) and "
        "(10) (flatlab's default, bearing_frame='leader') or the follower's theta_i in both "
        "(bearing_frame='follower')",
        "symbolic",
        holds,
        (th_j, th_i),
        (th_j, th_j),
        "the bearing of (9) (atan2 form, from its heading) at the slot of (10) (built with its "
        "heading) must return phi_ref identically (sympy); with theta_j in (9) and theta_i in "
        f"(10) cos(bearing) - cos(phi) = {residual}, zero only when theta_i = theta_j",
        (9, 10),
        "equation",
    )


def _eq31_heading() -> Erratum:
    sp, der, _, xj, yj, _, _, _, ell, phi = _geometry_symbols()
    th_j, th_1, th_2 = sp.symbols("theta_j theta_i1 theta_i2", real=True)
    lead = np.array(paper.LEADER_START.value)
    f2 = paper.TABLE2["follower2"].value
    moved = float(
        np.hypot(
            *(
                slot_position(lead, 0.0, np.array(f2["distance"]), f2["bearing"])
                - slot_position(lead, 0.3, np.array(f2["distance"]), f2["bearing"])
            )
        )
    )

    def holds(h) -> bool:  # follower 2's reference heading under either reading of (9)
        return any(
            _returns_phi(sp, der, _heading_pair(sp, frame, h, xj, yj, ell, phi), phi)
            for frame in (th_j, th_2)
        )

    return Erratum(
        "(31) follower 2 heading",
        "F_ref^{f2} = F - l^{ref2} (cos(phi^{ref2} + theta_i1), sin(phi^{ref2} + theta_i1)): "
        "follower 2's reference turns with follower 1's heading",
        "theta_j, the leader's heading (flatlab's default), or theta_i2, follower 2's own "
        "(eq. (10) read literally, bearing_frame='follower'); never theta_i1",
        "symbolic",
        holds,
        th_1,
        th_j,
        "follower 2's reference built with the candidate heading must return phi^{ref2} from "
        "(9) measured from theta_j or from theta_i2 (sympy); theta_i1 matches neither. "
        f"Numerically: with theta_i1 a 0.3 rad turn of follower 1 alone moves follower 2's "
        f"slot by {moved:.3f} m",
        (31,),
        "equation",
    )


def _distance_check() -> Check:
    """Former E7: ``d^ref`` of (9) and ``l^ref`` of (10) are one quantity under two names."""
    sp, der, fg, xj, yj, xi, yi, theta, ell, phi = _geometry_symbols()
    a = phi + theta
    slot = {xi: xj - ell * sp.cos(a), yi: yj - ell * sp.sin(a)}
    ok = der.is_zero(fg.distance.xreplace(slot) - ell)
    return Check(
        "(9) distance",
        "the distance formula of (9) inverts the distance of (10): sqrt((x_j - x_i)^2 + "
        "(y_j - y_i)^2) at the slot of (10) is l^ref. The paper names it d^ref in (9), Table 2 "
        "and Sect. 4B and l^ref elsewhere: two names for one quantity, no value depends on it",
        "sympy: the formula of (9) at the slot of (10) minus l^ref simplifies to 0",
        bool(ok),
        (9,),
    )


def _eq30_check() -> Check:
    """(30) is eq. (10) for follower 1 with its own heading: right in the follower frame."""
    sp, der, _, xj, yj, _, _, _, ell, phi = _geometry_symbols()
    th_1 = sp.Symbol("theta_i1", real=True)
    ok = _returns_phi(sp, der, _heading_pair(sp, th_1, th_1, xj, yj, ell, phi), phi)
    return Check(
        "(30)",
        "follower 1's reference F - l^{ref1} (cos, sin)(phi^{ref1} + theta_i1) is eq. (10) for "
        "s = 1; with (9) measured from theta_i1 as well (bearing_frame='follower') it is "
        "consistent (the heading mismatch of (9) and (10) is the (9), (10) record)",
        "sympy: the bearing of (9) (atan2 form) from theta_i1 at the slot built with theta_i1 "
        "returns phi^{ref1}",
        bool(ok),
        (30,),
    )


def _eq21_theta() -> Erratum:
    theta = np.linspace(-np.pi, np.pi, 73)[1:-1] + 1e-3
    speed = np.array([0.05, 1.0])[:, None]

    def holds(f) -> bool:
        with np.errstate(divide="ignore", invalid="ignore"):
            got = f(speed * np.cos(theta), speed * np.sin(theta))
        return bool(np.all(np.isfinite(got)) and np.abs(wrap_angle(got - theta)).max() < 1e-9)

    return Erratum(
        "(21) theta",
        "theta = tan^-1(F1' / F2')",
        "theta = atan2(F2', F1') (forward motion, v > 0)",
        "numeric",
        holds,
        lambda d1, d2: np.arctan(d1 / d2),
        lambda d1, d2: np.arctan2(d2, d1),
        "the candidate applied to F' = v (cos theta, sin theta) must return theta (mod 2 pi) "
        "for 70 headings around the circle and v = 0.05, 1 m/s; the printed form gives "
        "pi/2 - theta (mod pi), and atan(F2'/F1') would still miss by pi for F1' < 0",
        (21,),
        "equation",
    )


def _eq22_yddot() -> Erratum:
    sp, der = _sym()
    fm = der.flat_maps()
    s = fm.symbols
    theta, v, ubar, w = s["theta"], s["v"], s["ubar"], s["omega"]
    t = sp.Symbol("t", real=True)
    V, TH = sp.Function("V", real=True)(t), sp.Function("Theta", real=True)(t)
    derived = (
        sp.diff(V * sp.sin(TH), t)
        .subs({V.diff(t): ubar, TH.diff(t): w})
        .xreplace({V: v, TH: theta})
    )

    def holds(form) -> bool:
        return der.is_zero(form - derived)

    printed = ubar * sp.sin(theta) - v * w * sp.cos(theta)
    return Erratum(
        "(22) F2''",
        "y'' = u_bar sin theta - v omega cos theta",
        "y'' = u_bar sin theta + v omega cos theta",
        "symbolic",
        holds,
        printed,
        ubar * sp.sin(theta) + v * w * sp.cos(theta),
        "the candidate minus d/dt (v sin theta) along (19) (v' = u_bar, theta' = omega) must "
        f"simplify to 0; printed minus derived = {sp.simplify(printed - derived)}",
        (22,),
        "equation",
    )


def _eq23_check() -> Check:
    """Former E10: k = 1..5 is right for Table 1's start at the origin."""
    ok = paper.quintic_powers_hold((1, 2, 3, 4, 5)) and paper.quintic_powers_hold(
        (0, 1, 2, 3, 4, 5)
    )
    wrong = not any(paper.quintic_powers_hold(p) for p in ((0, 1, 2, 3, 4, 6), (0, 1, 2, 5, 6, 7)))
    return Check(
        "(23) powers",
        "F = sum_k a_k t^k with k = 1..5: with Table 1's start at the origin a_0 = 0, and the "
        "six states at each end (x, y; v, theta; u_bar, omega) are F, F', F'' there",
        "Table 1's boundary problem solved with k = 1..5 (and with k = 0..5) is met exactly "
        "and gives eq. (24) to the printed digits; powers (0, 1, 2, 3, 4, 6) and (0, 1, 2, 5, "
        "6, 7) also meet the six conditions but not eq. (24)",
        bool(ok and wrong),
        (23,),
    )


def _table1_theta() -> Erratum:
    traj = paper.leader_trajectory()
    h = np.array(heading_at_rest(traj))
    goal, start = np.array(paper.LEADER_GOAL.value), np.array(paper.LEADER_START.value)
    straight = math.atan2(*(goal - start)[::-1])

    def holds(thetas) -> bool:
        return bool(np.abs(wrap_angle(np.asarray(thetas, dtype=float) - h)).max() < 1e-6)

    return Erratum(
        "Table 1 theta",
        "theta = 0 rad at t = 0 and at t = 15 s",
        f"theta = atan2(0.5, 1.5) = {straight:.4f} rad at both ends (the quintic is a straight "
        "line); a degree-7 plan, paper.leader_trajectory(heading0=0, headingf=0), meets theta = 0",
        "numeric",
        holds,
        paper.TABLE1["theta"].value,
        (straight, straight),
        "the candidate headings must equal the plan's heading at rest (limit of the direction "
        f"of motion, trajectory.heading_at_rest: {format_value(tuple(h))} rad)",
        (),
        "table",
    )


def _table2_holds(pos, lead, spec, tol) -> bool:
    """A Table 2 position is right for its row: distance and bearing within rounding.

    The distance is checked against ``d_ref`` for any heading; the bearing against ``phi_ref``
    with the formation's heading at that end as the paper gives it: Table 1's 0, or the plan's
    heading (eq. (24), a straight line).
    """
    p = np.asarray(pos, dtype=float)
    for th in (0.0, paper.path_heading()):
        d, b = separation_bearing(lead, p, th)
        if (
            abs(d - spec["distance"]) <= tol["distance"]
            and abs(wrap_angle(b - spec["bearing"])) <= tol["bearing"]
        ):
            return True
    return False


def _table2() -> tuple[list, list]:
    """Table 2's rows: errata (the distance fails for every heading), checks (consistent).

    A row whose distance fits but whose bearing fits only a heading the paper never gives
    (follower 1's final row: 0.100 rad, a heading of its own that eq. (10) would use) is
    neither: it is the assumption row of :func:`flatlab.paper.reproduction_table` and the
    withdrawn E13 of :func:`withdrawn`.
    """
    errs, checks = [], []
    ph = paper.path_heading()
    leader = {
        "initial": np.array(paper.LEADER_START.value),
        "final": np.array(paper.LEADER_GOAL.value),
    }
    for name, rep in paper.TABLE2.items():
        spec = rep.value
        tol = paper.table2_tolerances(name)
        for end in ("initial", "final"):
            lead = leader[end]

            def holds(pos, lead=lead, spec=spec, tol=tol) -> bool:
                return _table2_holds(pos, lead, spec, tol)

            where = f"Table 2 {name} {end}"
            printed = spec[end]
            a = spec["bearing"]
            slot0 = (
                float(lead[0] - spec["distance"] * math.cos(a)),
                float(lead[1] - spec["distance"] * math.sin(a)),
            )
            d0, b0 = separation_bearing(lead, np.array(printed), 0.0)
            dq, bq = separation_bearing(lead, np.array(printed), ph)
            how = (
                "the candidate position's distance from the leader must be within "
                f"{tol['distance']:.4f} m of d_ref and its bearing (inverse of eq. (10)) within "
                f"{tol['bearing']:.4f} rad of phi_ref, with the leader heading 0 (Table 1) or "
                f"{ph:.4f} rad (the plan): the rounding of the printed digits "
                "(paper.table2_tolerances); the printed position is "
                f"{float(d0):.4f} m from the leader, at bearing {float(b0):.4f} rad (heading 0) "
                f"or {float(bq):.4f} rad (heading {ph:.4f})"
            )
            if holds(printed):
                checks.append(Check(where, "consistent with its d_ref, phi_ref", how, True, ()))
                continue
            if abs(d0 - spec["distance"]) <= tol["distance"]:
                continue  # a heading of the follower's own would fit: not an erratum
            errs.append(
                Erratum(
                    where,
                    f"F1, F2 = {format_value(printed)} m with d_ref = {spec['distance']} m, "
                    f"phi_ref = {spec['bearing']} rad",
                    f"the printed position is {float(d0):.4f} m from the leader, not "
                    f"{spec['distance']} m, whatever the heading: if the distance and bearing "
                    f"columns are right, the slot of eq. (10) is {format_value(slot0)} m "
                    f"(leader heading 0) or {format_value(_slot(lead, spec, ph))} m "
                    f"(heading {ph:.4f} rad)",
                    "numeric",
                    holds,
                    printed,
                    slot0,
                    how,
                    (),
                    "table",
                    paper_tex=rf"$F_1, F_2 = {format_value(printed)}$ m with "
                    rf"$d_{{\mathrm{{ref}}}} = {spec['distance']}$ m, "
                    rf"$\phi_{{\mathrm{{ref}}}} = {spec['bearing']}$ rad",
                    correct_tex=f"the printed position is {float(d0):.4f} m from the leader, not "
                    f"{spec['distance']} m, whatever the heading: if the distance and bearing "
                    f"columns are right, the slot of eq. (10) is ${format_value(slot0)}$ m "
                    f"(leader heading 0) or ${format_value(_slot(lead, spec, ph))}$ m "
                    f"(heading {ph:.4f} rad)",
                )
            )
    return errs, checks


def _slot(lead, spec, heading: float) -> tuple:
    a = spec["bearing"] + heading
    return (
        float(lead[0] - spec["distance"] * math.cos(a)),
        float(lead[1] - spec["distance"] * math.sin(a)),
    )


def _eq32() -> Erratum:
    fm = paper.formation()
    g = fm.gains[1]
    h = 0.005
    t = np.arange(0.0, paper.DURATION.value + h / 2, h)
    ref = fm.planned_jets(t, 2)[:, 1]  # follower1's planned reference, (n, 2, 3)
    start = np.array(paper.TABLE2["follower1"].value["initial"])
    rho0, rho1 = np.array([g.x.rho0, g.y.rho0]), np.array([g.x.rho1, g.y.rho1])

    @np.errstate(over="ignore", invalid="ignore")
    def holds(e) -> bool:
        # law (33) with the candidate error: F'' = F_ref'' + rho1 e(F_ref', F') + rho0 e(F_ref, F)
        # from Table 2's start at the plan's speed; symplectic Euler on the 5 ms grid
        F, dF = start.copy(), ref[0, :, 1].copy()
        e0 = float(np.hypot(*(ref[0, :, 0] - F)))
        for k in range(len(t) - 1):
            dF += h * (ref[k, :, 2] + rho1 * e(ref[k, :, 1], dF) + rho0 * e(ref[k, :, 0], F))
            F += h * dF
        return bool(np.hypot(*(ref[-1, :, 0] - F)) < 1e-3 * e0)

    e_start = float(np.hypot(*(ref[0, :, 0] - start)))
    return Erratum(
        "(32)",
        "e_1^{f1} = F_1^{f1} - F_1^{f1}, e_2^{f1} = F_2^{f1} - F_2^{f1} (and the same for f2): "
        "the same symbol twice, so every error is identically zero",
        "e^{fs} = F_ref^{fs} - F^{fs}: the reference of (30)-(31) minus the follower's actual "
        "flat output, as in eq. (25)",
        "numeric",
        holds,
        lambda ref_, actual: actual - actual,
        lambda ref_, actual: ref_ - actual,
        "follower 1's flat outputs driven by law (33) with the candidate error, from Table 2's "
        f"start ({e_start:.4f} m off its reference), must end within 0.1 % of that offset at "
        "15 s; the printed e = F - F is zero off the trajectory too, so (33) is pure "
        "feedforward and the offset never shrinks",
        (32, 33),
        "equation",
    )


@lru_cache(maxsize=1)
def _eq33_34_forms() -> dict:
    """Symbols and candidate forms ``(A, X)`` for the (33)-(34) record, first flat output.

    ``A`` is the feed-forward term of delta in (33), ``X`` what (34) subtracts from the
    reference's acceleration (the follower's own F''). The leader's ``F_j(t)`` and heading
    ``theta(t)`` and the follower's ``F(t)`` are arbitrary functions of time; the reference
    is the first row of (30)/(31).
    """
    import sympy as sp

    t = sp.Symbol("t", real=True)
    ell, r0, r1 = sp.symbols("l rho_0 rho_1", positive=True)
    phi = sp.Symbol("phi", real=True)
    Fj, th, F = (sp.Function(n, real=True)(t) for n in ("F_j", "theta", "F"))
    ref = Fj - ell * sp.cos(phi + th)  # (30)/(31), first row
    e = ref - F  # (32) corrected
    a = phi + th
    eq12 = Fj.diff(t, 2) + ell * (th.diff(t, 2) * sp.sin(a) + th.diff(t) ** 2 * sp.cos(a))
    feedback = r1 * e.diff(t) + r0 * e
    return {
        "t": t,
        "rho": (r0, r1),
        "reference": ref,
        "error": e,
        "follower": F,
        "feedback": feedback,
        "printed": (F.diff(t, 2), Fj.diff(t, 2)),
        "reference_vs_leader": (ref.diff(t, 2), Fj.diff(t, 2)),
        "leader_feedforward": (Fj.diff(t, 2), F.diff(t, 2)),
        "correct": (ref.diff(t, 2), F.diff(t, 2)),
        "correct_eq12": (eq12, eq12 + feedback),
    }


def _eq33_34() -> Erratum:
    import sympy as sp

    f = _eq33_34_forms()
    t, F, e = f["t"], f["follower"], f["error"]
    r0, r1 = f["rho"]

    def zero(expr) -> bool:
        # polynomial in the derivatives and in sin/cos of phi, theta(t): expanding (with the
        # angle sums expanded) decides it; sympy.simplify takes ~20 s on these and is not needed
        return sp.expand(sp.expand_trig(expr)) == 0

    def holds(form) -> bool:
        A, X = form
        delta = A + f["feedback"]  # (33) with the candidate feed-forward
        realised = {F.diff(t, 2): delta}  # the follower's F'' is delta (eq. (26))
        closed = (e.diff(t, 2) + r1 * e.diff(t) + r0 * e).xreplace(realised)
        return zero(closed) and zero(sp.sympify(X).xreplace(realised) - delta)

    return Erratum(
        "(33), (34)",
        "'let F''^{fs} = delta^{fs}'; delta^{fs} = F''^{fs} + rho_1 e' + rho_0 e (33); "
        "F''^{fs} - delta^{fs} = F''^{fs} - F''_1 = e''^{fs} (34): the follower's realised "
        "acceleration and its reference's share the symbol F''^{fs}, and (34) subtracts F''_1, "
        "the leader's symbol",
        "delta^{fs} = F''_ref^{fs} + rho_1^{fs} e'^{fs} + rho_0^{fs} e^{fs}; F''_ref^{fs} - "
        "delta^{fs} = F''_ref^{fs} - F''^{fs} = e''^{fs}, F''^{fs} the follower's own "
        "acceleration (= delta^{fs})",
        "symbolic",
        holds,
        f["printed"],
        f["correct"],
        "for arbitrary leader F_j(t), heading theta(t) and follower F(t), with the reference of "
        "(30)/(31) and e = F_ref - F, the candidate feed-forward A in delta = A + rho_1 e' + "
        "rho_0 e must give e'' + rho_1 e' + rho_0 e = 0 identically once the follower realises "
        "F'' = delta, and the candidate subtrahend of (34) must equal delta (sympy). Read as "
        "printed, A = F''^{fs} is the realised F'' (leaving e'' = 0 required), and F''_1 "
        "differs from delta; the leader's F''_j as feed-forward misses the l theta'' and "
        "l theta'^2 terms of eq. (12)",
        (33, 34),
        "equation",
    )


def _error_sign() -> Erratum:
    import sympy as sp

    from . import derivations as der

    e, F_d = sp.symbols("e_s F_L^d", real=True)

    def holds(actual) -> bool:  # the follower's actual F in terms of e_s and F_L^d
        return der.is_zero((F_d - actual) - e)

    return Erratum(
        "Sect. 3C, error of [1]",
        "e_s = F_L^d - F_f, and e_s' = f_d(e_s + F_L^d, u(e_s + F_L^d)) - f(F_L^d, u(t))",
        "with e_s = F_L^d - F_f the follower's state is F_L^d - e_s: e_s' = f_d(F_L^d - e_s, "
        "u(F_L^d - e_s)) - f(F_L^d, u(t)) up to the sign convention of e_s",
        "symbolic",
        holds,
        e + F_d,
        F_d - e,
        "the candidate actual state substituted into the stated definition e_s = F_L^d - F_f "
        "must give back e_s (sympy); e_s + F_L^d gives -e_s",
        (),
        "text",
    )


def _plan_speed(t) -> np.ndarray:
    """Speed of the rest-to-rest quintic from Table 1 in closed form, m/s.

    ``v(t) = 30 L t^2 (T - t)^2 / T^5`` with ``L`` the straight distance of Table 1 and
    ``T = 15 s``: exactly zero at both ends, positive in between.
    """
    T = paper.DURATION.value
    L = float(np.hypot(*np.subtract(paper.LEADER_GOAL.value, paper.LEADER_START.value)))
    t = np.asarray(t, dtype=float)
    return 30.0 * L * t**2 * (T - t) ** 2 / T**5


def _v_zero() -> Erratum:
    T = paper.DURATION.value
    t = np.linspace(0.0, T, 1501)  # the run of Fig. 4 on a 10 ms grid
    floor = ControllerConfig().v_floor

    def holds(times) -> bool:
        # eq. (20)'s matrix [[cos, -v sin], [sin, v cos]] has determinant v: the inverse of
        # (21) exists exactly where v != 0. The candidate gives the times the law inverts it.
        times = np.asarray(times, dtype=float)
        inside = (times >= 0.0) & (times <= T)
        return bool(times.size and inside.all() and np.all(_plan_speed(times) != 0.0))

    slow = float(t[np.flatnonzero(_plan_speed(t) >= floor)[0]])
    return Erratum(
        "(20), (21) and Table 1: v = 0",
        "after eq. (20): F'' is linear in (u_bar, omega) 'only if v not zero'; yet the plan "
        "(Table 1, eq. (24)) starts and ends at v = 0 and the law (21) runs from t = 0 to 15 s",
        "the inverse of (20) (omega = delta_perp / v in (21)) exists on the open interval "
        "0 < t < 15 s only: a rest-to-rest plan needs a rule at and near its ends, which the "
        "paper does not give (flatlab bounds 1/v below v_floor = "
        f"{floor:g} m/s, which the plan's speed stays under for the first and the last "
        f"{slow:.2f} s)",
        "numeric",
        holds,
        t,
        t[1:-1],
        "the determinant of eq. (20)'s matrix is v; along the plan v(t) = 30 L t^2 (15 - t)^2 "
        "/ 15^5 (closed form, Table 1's L = |(1.5, 0.5)| m), exactly 0 at t = 0 and 15 s and "
        "positive in between: every time the candidate inverts (20) at must have v != 0",
        (20, 21),
        "omission",
        paper_tex=r"after eq. (20): $\ddot F$ is linear in $(\bar u, \omega)$ 'only if $v$ not "
        r"zero'; yet the plan (Table 1, eq. (24)) starts and ends at $v = 0$ and the law (21) "
        r"runs from $t = 0$ to 15 s",
        correct_tex=r"the inverse of (20) ($\omega = \delta_{\perp} / v$ in (21)) exists on the "
        r"open interval $0 < t < 15$ s only: a rest-to-rest plan needs a rule at and near its "
        r"ends, which the paper does not give (flatlab bounds $1/v$ below "
        rf"$v_{{\mathrm{{floor}}}} = {floor:g}$ m/s, which the plan's speed stays under for "
        f"the first and the last {slow:.2f} s)",
    )


def _disturbance() -> Erratum:
    import control as ct
    import sympy as sp

    from . import derivations as der

    w, r0, r1, s = sp.symbols("w rho_0 rho_1 s", positive=True)
    # a constant acceleration disturbance w on the robot (F'' = delta + w) turns (29) into
    # e'' + rho1 e' + rho0 e = -w; the final-value theorem gives the limit of e
    limit = sp.limit(s * (-w / s) / (s**2 + r1 * s + r0), s, 0)

    def holds(form) -> bool:  # the limit of e(t) under a constant disturbance w
        return der.is_zero(sp.sympify(form) - limit)

    g = paper.formation().leader_gains
    dc = float(np.real(ct.dcgain(g.x.error_system())))
    T = np.linspace(0.0, 40.0, 4001)
    resp = ct.forced_response(g.x.error_system(), T, U=0.01 * np.ones_like(T))
    final = float(np.ravel(resp.outputs)[-1])
    return Erratum(
        "Sect. 3C: 'asymptotically stable for all disturbances'",
        "the error of the tracking law 'is asymptotically stable for all disturbances': the "
        "error goes to zero whatever the disturbance",
        "not for a persistent one: a constant acceleration disturbance w gives e'' + rho_1 e' "
        "+ rho_0 e = -w and e(t) -> -w / rho_0, a steady error; the law rejects decaying "
        "disturbances and initial errors, not constant ones (that would need integral action)",
        "symbolic",
        holds,
        sp.Integer(0),
        -w / r0,
        "the candidate limit of e(t) must equal the final value s E(s) at s -> 0 of (29) with "
        "the constant input -w (sympy: -w/rho_0). With the leader's x gains (rho_0 = 2) "
        f"python-control gives dcgain = {dc:.3g} and a 0.01 m/s^2 disturbance leaves "
        f"{1e3 * final:.3g} mm at 40 s",
        (),
        "text",
    )


#: Stable numbers of the errata: ``where`` -> ``"E<n>"``. Numbers are never reused;
#: withdrawn ones are in :data:`WITHDRAWN`.
IDS = {
    "(6), (7)": "E1",
    "(4) expanded": "E2",
    "(5), (6) state list": "E3",
    "(9) bearing": "E4",
    "(9), (10) heading": "E5",
    "(31) follower 2 heading": "E6",
    "(21) theta": "E8",
    "(22) F2''": "E9",
    "Table 1 theta": "E11",
    "Table 2 follower1 initial": "E12",
    "Table 2 follower2 final": "E14",
    "(32)": "E15",
    "(33), (34)": "E16",
    "Sect. 3C, error of [1]": "E17",
    "(20), (21) and Table 1: v = 0": "E19",
    "Sect. 3C: 'asymptotically stable for all disturbances'": "E21",
}


#: The typeset forms of the errata whose text is fixed: id -> (``paper_tex``, ``correct_tex``),
#: each the record's ``paper`` and ``correct`` text symbol by symbol, with the maths in LaTeX
#: between ``$...$`` (see :class:`Erratum`). E12, E14 and E19 carry computed numbers and are
#: typeset where their text is made.
TEX = {
    "E1": (
        r"$\dot v = d\omega^2 - (\tau_r + \tau_l)/(R m_o)$; "
        r"$\dot\omega = (-d m_o v\omega - (b/R)(\tau_r - \tau_l))/(d^2 m_o + I_o)$; "
        r"$B$ of (7) carries the same signs",
        r"$\dot v = d\omega^2 + (\tau_r + \tau_l)/(r m)$; "
        r"$\dot\omega = (b(\tau_r - \tau_l)/r - m d v\omega)/(I + m d^2)$; "
        r"$B$ of (7) with the opposite sign ($R$ is the wheel radius $r$)",
    ),
    "E2": (
        r"$M\ddot q + V + V\dot q = E\tau - [\sin, -\cos, 0]^T "
        r"[\lambda_1, \lambda_2, \lambda_3]^T$; "
        r"'$A^T(q) \in \mathbb{R}^{m \times n}$'",
        r"$M\ddot q + V\dot q = E\tau - A^T(q)\lambda$: $V$ once, and one constraint (3), so a "
        r"scalar $\lambda$ with $A^T = [\sin, -\cos, 0]^T$ ($3 \times 1$); "
        r"$A(q) \in \mathbb{R}^{m \times n}$",
    ),
    "E3": (
        r"state variables $x_2 = y$, $x_3 = \theta$, $x_4 = v$, $x_5 = \omega$",
        r"$x_1 = x$, $x_2 = y$, $x_3 = \theta$, $x_4 = v$, $x_5 = \omega$",
    ),
    "E4": (
        r"$\phi_{\mathrm{ref}} = \pi - \mathrm{atan2}(y_i - y_j, x_i - x_j) - \theta_j$",
        r"$\phi_{\mathrm{ref}} = \mathrm{atan2}(y_j - y_i, x_j - x_i) - \theta"
        r"\ (\mathrm{mod}\ 2\pi)$, $\theta$ the heading of (10)",
    ),
    "E5": (
        r"(9) measures $\phi_{\mathrm{ref}}$ from the leader's heading $\theta_j$, (10)-(12) "
        r"place the reference with the follower's $\theta_i$ (and set "
        r"$\theta_{\mathrm{ref}} = \theta_i$)",
        r"one heading in both. Both readings are implementable: the leader's $\theta_j$ in (9) "
        r"and (10) (flatlab's default, `bearing_frame='leader'`) or the follower's $\theta_i$ "
        r"in both (`bearing_frame='follower'`)",
    ),
    "E6": (
        r"$F_{\mathrm{ref}}^{f2} = F - l^{\mathrm{ref}2} "
        r"(\cos(\phi^{\mathrm{ref}2} + \theta_{i1}), "
        r"\sin(\phi^{\mathrm{ref}2} + \theta_{i1}))$: follower 2's reference turns with "
        r"follower 1's heading",
        r"$\theta_j$, the leader's heading (flatlab's default), or $\theta_{i2}$, follower 2's "
        r"own (eq. (10) read literally, `bearing_frame='follower'`); never $\theta_{i1}$",
    ),
    "E8": (
        r"$\theta = \tan^{-1}(\dot F_1 / \dot F_2)$",
        r"$\theta = \mathrm{atan2}(\dot F_2, \dot F_1)$ (forward motion, $v > 0$)",
    ),
    "E9": (
        r"$\ddot y = \bar u \sin\theta - v\omega\cos\theta$",
        r"$\ddot y = \bar u \sin\theta + v\omega\cos\theta$",
    ),
    "E11": (
        r"$\theta = 0$ rad at $t = 0$ and at $t = 15$ s",
        r"$\theta = \mathrm{atan2}(0.5, 1.5) = 0.3218$ rad at both ends (the quintic is a "
        r"straight line); a degree-7 plan, `paper.leader_trajectory(heading0=0, headingf=0)`, "
        r"meets $\theta = 0$",
    ),
    "E15": (
        r"$e_1^{f1} = F_1^{f1} - F_1^{f1}$, $e_2^{f1} = F_2^{f1} - F_2^{f1}$ (and the same for "
        r"$f2$): the same symbol twice, so every error is identically zero",
        r"$e^{fs} = F_{\mathrm{ref}}^{fs} - F^{fs}$: the reference of (30)-(31) minus the "
        r"follower's actual flat output, as in eq. (25)",
    ),
    "E16": (
        r"'let $\ddot F^{fs} = \delta^{fs}$'; "
        r"$\delta^{fs} = \ddot F^{fs} + \rho_1 \dot e + \rho_0 e$ (33); "
        r"$\ddot F^{fs} - \delta^{fs} = \ddot F^{fs} - \ddot F_1 = \ddot e^{fs}$ (34): the "
        r"follower's realised acceleration and its reference's share the symbol "
        r"$\ddot F^{fs}$, and (34) subtracts $\ddot F_1$, the leader's symbol",
        r"$\delta^{fs} = \ddot F_{\mathrm{ref}}^{fs} + \rho_1^{fs} \dot e^{fs} "
        r"+ \rho_0^{fs} e^{fs}$; "
        r"$\ddot F_{\mathrm{ref}}^{fs} - \delta^{fs} = \ddot F_{\mathrm{ref}}^{fs} - \ddot F^{fs} "
        r"= \ddot e^{fs}$, $\ddot F^{fs}$ the follower's own acceleration ($= \delta^{fs}$)",
    ),
    "E17": (
        r"$e_s = F_L^d - F_f$, and "
        r"$\dot e_s = f_d(e_s + F_L^d, u(e_s + F_L^d)) - f(F_L^d, u(t))$",
        r"with $e_s = F_L^d - F_f$ the follower's state is $F_L^d - e_s$: "
        r"$\dot e_s = f_d(F_L^d - e_s, u(F_L^d - e_s)) - f(F_L^d, u(t))$ up to the sign "
        r"convention of $e_s$",
    ),
    "E21": (
        r"the error of the tracking law 'is asymptotically stable for all disturbances': the "
        r"error goes to zero whatever the disturbance",
        r"not for a persistent one: a constant acceleration disturbance $w$ gives "
        r"$\ddot e + \rho_1 \dot e + \rho_0 e = -w$ and $e(t) \to -w / \rho_0$, a steady error; "
        r"the law rejects decaying disturbances and initial errors, not constant ones (that "
        r"would need integral action)",
    ),
}

#: Former errata, withdrawn on review: id -> (former ``where``, status now, where it is now, why).
WITHDRAWN = {
    "E7": (
        "(9) distance symbol",
        "correct",
        "checked_correct() '(9) distance'; reproduction row 'eq. (9): d^ref ...'",
        "a notation slip (d^ref and l^ref name one distance), not an error: the formula of (9) "
        "inverts (10), and no check can tell two spellings apart",
    ),
    "E10": (
        "(23) and its text",
        "correct",
        "checked_correct() '(23) powers'; reproduction row 'eq. (23): powers k = 1..5 ...'",
        "for Table 1's start at the origin k = 1..5 solves the boundary problem exactly and "
        "gives eq. (24); the former check needed a start the paper does not have",
    ),
    "E13": (
        "Table 2 follower1 final",
        "assumption",
        "reproduction rows 'Table 2 follower1 final position ...'",
        "the printed position is within rounding of d_ref, and its bearing is phi_ref for a "
        "follower heading of 0.100 rad: eq. (10) uses the follower's own heading, which the "
        "paper never gives, so the row cannot be shown wrong",
    ),
    "E18": (
        "Sect. 4A text on Fig. 4",
        "agrees",
        "reproduction row 'Fig. 4: the leader reaches the desired trajectory in about 0 s'",
        "from the paper's start the leader is on its plan from t = 0 (error below a "
        "millimetre), so 'about 0 s' holds; the settling time from an initial error is "
        "flatlab's hypothetical, not a claim of the paper",
    ),
    "E20": (
        "Sect. 4A on Fig. 3: the open-loop drift",
        "unverifiable",
        "reproduction rows 'Fig. 3: ...' (nominal robot unverifiable, family fitted) and "
        "'robot parameters and plant'",
        "the paper names no cause; a cause fitted to the reported end point is accepted by "
        "construction, so it cannot be checked",
    ),
}


def withdrawn() -> list[dict]:
    """Former errata withdrawn on review: ``id, where, status, now, reason`` each.

    Their numbers are not reused: :func:`errata` keeps the others' ids (E1 ... E21, with
    these gaps).

    Returns
    -------
    list of dict
    """
    return [
        {"id": k, "where": w, "status": st, "now": now, "reason": why}
        for k, (w, st, now, why) in WITHDRAWN.items()
    ]


@lru_cache(maxsize=1)
def _errata() -> tuple:
    from dataclasses import replace

    t2, _ = _table2()
    records = (
        [
            _torque_signs(),
            _eq4_terms(),
            _state_list(),
            _eq9_bearing(),
            _eq9_10_heading(),
            _eq31_heading(),
            _eq21_theta(),
            _eq22_yddot(),
            _table1_theta(),
        ]
        + t2
        + [_eq32(), _eq33_34(), _error_sign(), _v_zero(), _disturbance()]
    )
    out = []
    for r in records:
        rid = IDS[r.where]
        paper_tex, correct_tex = TEX.get(rid, (r.paper_tex, r.correct_tex))
        out.append(replace(r, id=rid, paper_tex=paper_tex, correct_tex=correct_tex))
    return tuple(out)


def errata() -> list[Erratum]:
    """Every erratum and omission found: equations first, then tables, text and omissions.

    Returns
    -------
    list of Erratum
        A fresh list; each ``passed`` is computed on first access (sympy, the
        paper's data, closed-loop simulations at the simulator's default step).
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
        Check(
            "(1), (8)",
            "kinematic model q' = S(q) (v, omega) for the leader and each follower",
            "S spans the null space of the constraint (3), A S = 0; rows 1-3 of "
            "eq. (6) (with x1 = x) equal S(q) (v, omega)",
            bool(der.is_zero(dyn.A * dyn.S) and der.is_zero(cmp_.kinematic_rows_residual)),
            (1, 8),
        ),
        Check(
            "(2)",
            "wheel speeds (1/r) [[1, b], [1, -b]] (v, omega)",
            "E(q) of eq. (4) is the transpose of the Jacobian of the wheel speeds in q': "
            "E^T S = (1/r) [[1, b], [1, -b]]; the wheel power tau . w equals dT/dt",
            bool(der.is_zero(wheels) and der.is_zero(dyn.power_residual)),
            (2,),
        ),
        Check(
            "(3)",
            "no side slip: x' sin(theta) - y' cos(theta) = 0, A = [sin, -cos, 0]",
            "A S = 0 symbolically",
            bool(der.is_zero(dyn.A * dyn.S)),
            (3,),
        ),
        Check(
            "(4) general form",
            "M q'' + V q' = E tau - A^T lambda with the printed M, V, E",
            "Lagrange-d'Alembert derivation: M, V (Christoffel symbols) and E agree entrywise; "
            "V q' is the Euler-Lagrange velocity term",
            bool(
                cmp_.M_matches
                and cmp_.V_matches
                and cmp_.E_matches
                and der.is_zero(dyn.velocity_term - dyn.V * dyn.qdot)
            ),
            (4,),
        ),
        Check(
            "(5)",
            "control-affine form x' = f(x) + g(x) u",
            "every row of eq. (6) has zero second derivative in (u1, u2)",
            bool(affine),
            (5,),
        ),
        Check(
            "(13)-(16)",
            "definition of flatness; for the unicycle alpha, beta exist with "
            "q = 1 and alpha' = f(alpha, beta) holds identically",
            "the reverse map (21, corrected) along arbitrary F1(t), F2(t) satisfies (19) "
            "identically; forward o reverse and reverse o forward are the identity (v > 0)",
            zero("eq16_") and zero("forward_of_reverse_") and zero("reverse_of_forward_"),
            (13, 14, 15, 16),
        ),
        Check(
            "(17)-(19)",
            "flat output F = (x, y), F' = (v cos, v sin), dynamic extension v' = u_bar",
            "derivatives of F along (19) equal the forward map",
            zero("forward_") and flat["forward_xdot_matches_eq19"] == 0,
            (17, 18, 19),
        ),
        Check(
            "(21) v, u_bar, omega",
            "v = |F'|, u_bar = F' . F'' / |F'|, omega = (F1' F2'' - F2' F1'') / |F'|^2",
            "printed rows minus the derived reverse map",
            all(flat[f"eq21_printed_{k}_matches"] == 0 for k in ("v", "ubar", "omega")),
            (21,),
        ),
        Check(
            "(22) except F2''",
            "F1, F2, F1', F2', F1'' in terms of the state",
            "printed rows minus the derived forward map",
            all(
                flat[f"eq22_printed_{k}_matches"] == 0 for k in ("x", "y", "xdot", "ydot", "xddot")
            ),
            (22,),
        ),
    ]


def _numeric_checks() -> list:
    traj = paper.leader_trajectory()
    ok24 = True
    for k, axis in enumerate(("x", "y")):
        for power, p in zip((5, 4, 3), paper.EQ24[axis].value, strict=True):
            ok24 &= float(f"{traj.coefficients[k, power]:.{_digits(p)}g}") == p
    state, inputs = traj.state(np.array([traj.t0, traj.tf]))
    ends = np.column_stack([state[:, [0, 1, 3]], inputs[:, [1, 0]]])  # x, y, v, omega, u_bar
    want = np.array(
        [[paper.TABLE1[k].value[i] for k in ("x", "y", "v", "omega", "u_bar")] for i in (0, 1)]
    )
    run = _paper_run("leader")
    fm = paper.formation()
    res = [error_dynamics_residual(run, i, fm.gains[i]) for i in range(3)]
    acc = [_flat_accel_vs_delta(run, i, i) for i in range(3)]
    poles = np.array([p for g in fm.gains for p in paper._poles(g.x) + paper._poles(g.y)])
    return [
        Check(
            "(24)",
            "leader trajectory coefficients",
            "rest-to-rest quintic from Table 1's "
            "positions (zero velocity and acceleration at both ends) rounded to the printed "
            "significant digits",
            bool(ok24),
            (24,),
        ),
        Check(
            "Table 1 x, y, v, omega, u_bar",
            "terminal positions (0, 0) -> (1.5, 0.5) m, at rest at both ends",
            "state and inputs of eq. (24) at t = 0, 15 s",
            bool(np.allclose(ends, want, atol=1e-9)),
            (),
        ),
        Check(
            "(25)-(29)",
            "e = F^d - F; delta = F^d'' + rho1 e' + rho0 e realised as F'' = "
            "delta; error dynamics e'' + rho1 e' + rho0 e = 0, stable for the printed gains",
            "paper's closed loop (leader): F'' of the robot equals delta "
            f"(max {format_value(acc[0])} m/s^2 outside the 1/v guard), the simulated error "
            f"obeys (29) (residual {res[0][0] / res[0][1]:.1e} of the terms' size); all "
            "error poles of the Sect. 4 gains in the open left half-plane",
            bool(acc[0] < 1e-9 and res[0][0] < 1e-3 * res[0][1] and np.all(poles.real < 0)),
            (25, 26, 27, 28, 29),
        ),
        Check(
            "(35)",
            "follower error dynamics e'' + rho1^{fs} e' + rho0^{fs} e = 0",
            "paper's closed loop from Table 2's start, leader-frame references: both "
            "followers' errors obey (35) (residuals "
            + ", ".join(f"{r / s:.1e}" for r, s in res[1:])
            + " of the terms' size)",
            bool(all(r < 1e-3 * s for r, s in res[1:])),
            (35,),
        ),
    ]


@lru_cache(maxsize=1)
def _checked() -> tuple:
    sym = _symbolic_records()
    _, t2 = _table2()
    return tuple(
        _symbolic_checks()
        + sym
        + [_distance_check(), _eq30_check(), _eq23_check()]
        + _numeric_checks()
        + t2
    )


def checked_correct() -> list[Check]:
    """What was checked and found right (eqs. and table rows), as :class:`Check` records.

    Returns
    -------
    list of Check
        Symbolic checks of the derivations, numeric checks on the paper's runs
        and the Table 2 rows, each with its computed ``verified`` flag (cached
        after the first call).
    """
    return list(_checked())


def coverage() -> list[dict]:
    """Status of every equation (1)-(35): ``equation``, ``status``, ``records``.

    ``status`` is ``"correct"``, ``"erratum"`` or ``"erratum in part"`` (an
    erratum in one row, the rest checked correct); ``records`` names the
    records covering it.

    Returns
    -------
    list of dict
        35 rows, ``{"equation": "(n)", "status": ..., "records": "a; b"}``;
        an equation no record covers has status ``"not checked"``.
    """
    errs, oks = errata(), checked_correct()
    rows = []
    for n in range(1, 36):
        e = [r.equation for r in errs if n in r.equations]
        c = [r.equation for r in oks if n in r.equations]
        status = (
            "erratum in part" if e and c else "erratum" if e else "correct" if c else "not checked"
        )
        rows.append({"equation": f"({n})", "status": status, "records": "; ".join(e + c)})
    return rows
