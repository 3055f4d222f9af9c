"""Symbolic derivations behind flatlab's models, and checks of the paper's equations.

This module needs sympy, an optional dependency of flatlab: install the
``notebooks`` or ``test`` extra (``pip install flatlab[notebooks]``).

Everything returned is a sympy object, a small frozen dataclass of sympy
objects, or a dict of sympy expressions, so a notebook can display it directly.
The numbering follows the paper ("Multiple Mobile Robotic Formation Control
Based on Differential Flatness", Sects. 2-3, eqs. (1)-(22)).

Contents
--------
- :func:`lagrange_dalembert_dynamics` derives the dynamic model of a
  differential-drive robot whose centre of mass lies a distance ``d`` ahead of
  the axle midpoint: ``M(q)``, ``V(q, q')``, ``E(q)``, ``A(q)``, ``S(q)`` and the
  reduced equations solved for ``v'`` and ``omega'``::

      v'     = d omega^2 + (tau_r + tau_l) / (r m)
      omega' = (b (tau_r - tau_l) / r - m d v omega) / (I + m d^2)

- :func:`paper_dynamics` holds eqs. (4), (6) and (7) as printed and
  :func:`compare_dynamics` compares them with the derivation term by term
  (the printed torque terms have the wrong sign).
- :func:`flat_maps`, :func:`paper_flat_maps` and :func:`verify_flat_maps` cover
  the flatness maps (18)-(22) of the dynamically extended unicycle (19).
- :func:`formation_geometry` checks the leader-follower geometry (9)-(12).
- :func:`errata` collects the findings as :class:`Erratum` records whose
  ``verified`` flags are computed from the sympy results.

All builders are cached, so repeated calls are cheap; the returned objects are
immutable (dicts are returned as fresh copies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

__all__ = [
    "DynamicsDerivation",
    "PaperDynamics",
    "TermComparison",
    "DynamicsComparison",
    "FlatMaps",
    "PaperFlatMaps",
    "FormationGeometry",
    "Erratum",
    "is_zero",
    "lagrange_dalembert_dynamics",
    "paper_dynamics",
    "compare_dynamics",
    "flat_maps",
    "paper_flat_maps",
    "verify_flat_maps",
    "formation_geometry",
    "errata",
]

# --- shared symbols ---------------------------------------------------------------------

_t = sp.Symbol("t", real=True)
_m = sp.Symbol("m", positive=True)
_I = sp.Symbol("I", positive=True)
_r = sp.Symbol("r", positive=True)
_b = sp.Symbol("b", positive=True)
_d = sp.Symbol("d", nonnegative=True)
_R = sp.Symbol("R", positive=True)  # the paper's name for r in eqs. (6)-(7)
_tau_r, _tau_l = sp.symbols("tau_r tau_l", real=True)
_x, _y, _theta = sp.symbols("x y theta", real=True)
_xd, _yd, _thd = sp.symbols("xdot ydot thetadot", real=True)
_xdd, _ydd, _thdd = sp.symbols("xddot yddot thetaddot", real=True)
_v, _omega = sp.symbols("v omega", real=True)
_vd, _omegad = sp.symbols("vdot omegadot", real=True)
_ubar = sp.Symbol("ubar", real=True)
_lam = sp.Symbol("lambda", real=True)


def is_zero(expr) -> bool:
    """Return True if ``expr`` (a sympy expression or matrix) simplifies to zero.

    Parameters
    ----------
    expr : sympy.Expr or sympy.MatrixBase or number
        Expression or matrix to test; every matrix entry must vanish.

    Returns
    -------
    bool
        ``True`` only if sympy proves the expression is identically zero.
    """
    if isinstance(expr, sp.MatrixBase):
        return all(is_zero(e) for e in expr)
    e = sp.sympify(expr)
    if e == 0:
        return True
    return bool(sp.simplify(e) == 0)


def _tidy(expr: sp.Expr) -> sp.Expr:
    """Torque-free part plus the factored torque part (for display)."""
    e = sp.expand(sp.simplify(expr))
    drift = sp.simplify(e.xreplace({_tau_r: 0, _tau_l: 0}))
    return drift + sp.factor(sp.simplify(e - drift))


def _simp_matrix(mat: sp.MatrixBase) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(mat.applyfunc(sp.simplify))


# --- 1. Lagrange-d'Alembert derivation ------------------------------------------------------


@dataclass(frozen=True)
class DynamicsDerivation:
    """Result of :func:`lagrange_dalembert_dynamics`.

    Attributes
    ----------
    symbols : dict[str, sympy.Symbol]
        Symbols used below, by name (``m, I, r, b, d, x, y, theta, xdot, ...``).
    q, qdot, qddot : sympy.ImmutableMatrix
        Generalised coordinates ``(x, y, theta)`` of the axle midpoint and their
        first and second derivatives (as plain symbols).
    kinetic_energy : sympy.Expr
        ``T(q, q')`` of the rigid body with its centre of mass at
        ``(x + d cos theta, y + d sin theta)``; the Lagrangian is ``T``.
    M : sympy.ImmutableMatrix
        Inertia matrix, the Hessian of ``T`` in ``q'`` (3 x 3).
    V : sympy.ImmutableMatrix
        Coriolis/centripetal matrix built from the Christoffel symbols of ``M``;
        ``V q'`` is the velocity term of the Euler-Lagrange equations (3 x 3).
    velocity_term : sympy.ImmutableMatrix
        ``d/dt(dT/dq') - dT/dq - M q''`` (3 x 1); equals ``V q'``.
    E : sympy.ImmutableMatrix
        Input matrix (3 x 2), the transpose of the Jacobian of the wheel angular
        speeds with respect to ``q'`` (virtual power of the wheel torques).
    A : sympy.ImmutableMatrix
        Constraint row ``[sin theta, -cos theta, 0]`` (1 x 3), ``A q' = 0``.
    S : sympy.ImmutableMatrix
        Null-space basis ``[[cos, 0], [sin, 0], [0, 1]]`` (3 x 2), ``A S = 0``.
    equations_of_motion : sympy.ImmutableMatrix
        ``M q'' + V q' - E tau + A^T lambda`` (3 x 1); zero along motions.
    reduced : sympy.ImmutableMatrix
        ``S^T (M q'' + V q' - E tau)`` with ``q' = S nu`` and
        ``q'' = S' nu + S nu'``, ``nu = (v, omega)`` (2 x 1); zero along motions.
    vdot, omegadot : sympy.Expr
        ``reduced = 0`` solved for ``v'`` and ``omega'``.
    constraint_force : sympy.Expr
        The multiplier ``lambda`` (lateral wheel force) along a motion.
    kinetic_energy_reduced : sympy.Expr
        ``T`` with ``q' = S nu``: ``m (v^2 + d^2 omega^2) / 2 + I omega^2 / 2``.
    power_residual : sympy.Expr
        ``dT/dt - (tau_r w_r + tau_l w_l)`` along the reduced dynamics, with the
        wheel speeds ``w_{r,l} = (v +- b omega) / r``; simplifies to zero.
    """

    symbols: dict
    q: sp.ImmutableMatrix
    qdot: sp.ImmutableMatrix
    qddot: sp.ImmutableMatrix
    kinetic_energy: sp.Expr
    M: sp.ImmutableMatrix
    V: sp.ImmutableMatrix
    velocity_term: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    A: sp.ImmutableMatrix
    S: sp.ImmutableMatrix
    equations_of_motion: sp.ImmutableMatrix
    reduced: sp.ImmutableMatrix
    vdot: sp.Expr
    omegadot: sp.Expr
    constraint_force: sp.Expr
    kinetic_energy_reduced: sp.Expr
    power_residual: sp.Expr


def _christoffel_matrix(M: sp.MatrixBase, q, qd) -> sp.Matrix:
    """``V[k, j] = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i``."""
    n = len(q)
    V = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            V[k, j] = sum(
                sp.Rational(1, 2)
                * (M[k, j].diff(q[i]) + M[k, i].diff(q[j]) - M[i, j].diff(q[k]))
                * qd[i]
                for i in range(n)
            )
    return V


@lru_cache(maxsize=1)
def lagrange_dalembert_dynamics() -> DynamicsDerivation:
    """Derive the dynamic model of a differential-drive robot (paper eqs. (4)-(7)).

    The generalised coordinates are the axle midpoint and heading,
    ``q = (x, y, theta)``; the centre of mass (mass ``m``, yaw inertia ``I``
    about it) sits at ``(x + d cos theta, y + d sin theta)``. The wheels (radius
    ``r``, a distance ``b`` either side of the midpoint) are driven by torques
    ``tau_r, tau_l``, and the wheels do not slip sideways,
    ``A(q) q' = x' sin theta - y' cos theta = 0``.

    Steps: the Lagrangian is the kinetic energy ``T``; ``M`` is its Hessian in
    ``q'``; the Euler-Lagrange velocity term is compared with ``V q'`` for the
    Christoffel-symbol matrix ``V``; ``E`` follows from the virtual power of the
    torques, ``tau . w`` with wheel speeds ``w = (1/r) [[cos, sin, b],
    [cos, sin, -b]] q'``; the equations ``M q'' + V q' = E tau - A^T lambda``
    are pre-multiplied by ``S^T`` (``S^T A^T = 0`` removes ``lambda``) and
    ``q' = S nu``, ``q'' = S' nu + S nu'`` are substituted.

    Returns
    -------
    DynamicsDerivation
        With ``vdot = d omega^2 + (tau_r + tau_l) / (r m)`` and
        ``omegadot = (b (tau_r - tau_l) / r - m d v omega) / (I + m d^2)``.

    Examples
    --------
    >>> dyn = lagrange_dalembert_dynamics()
    >>> dyn.vdot
    d*omega**2 + (tau_l + tau_r)/(m*r)
    """
    m, inertia, r, b, d = _m, _I, _r, _b, _d
    t = _t
    # coordinates as functions of time for the Euler-Lagrange operator
    X, Y, TH = (sp.Function(n, real=True)(t) for n in ("x", "y", "theta"))
    qf = [X, Y, TH]
    xc = X + d * sp.cos(TH)
    yc = Y + d * sp.sin(TH)
    T_f = m / 2 * (xc.diff(t) ** 2 + yc.diff(t) ** 2) + inertia / 2 * TH.diff(t) ** 2

    to_plain = {}
    for f, s0, s1, s2 in zip(
        qf, (_x, _y, _theta), (_xd, _yd, _thd), (_xdd, _ydd, _thdd), strict=True
    ):
        to_plain[f.diff(t, 2)] = s2
        to_plain[f.diff(t)] = s1
        to_plain[f] = s0

    q = sp.Matrix([_x, _y, _theta])
    qd = sp.Matrix([_xd, _yd, _thd])
    qdd = sp.Matrix([_xdd, _ydd, _thdd])

    T = sp.expand(T_f.xreplace(to_plain))
    M = _simp_matrix(sp.hessian(T, list(qd)))

    el = sp.Matrix(
        [sp.diff(sp.diff(T_f, f.diff(t)), t) - sp.diff(T_f, f) for f in qf]
    ).xreplace(to_plain)
    velocity_term = _simp_matrix(sp.expand(el - M * qdd))
    V = _simp_matrix(_christoffel_matrix(M, list(q), list(qd)))

    c, s = sp.cos(_theta), sp.sin(_theta)
    wheel_rates = sp.Matrix([[c, s, b], [c, s, -b]]) * qd / r
    E = sp.ImmutableMatrix(wheel_rates.jacobian(qd).T)
    A = sp.ImmutableMatrix([[s, -c, 0]])
    S = sp.ImmutableMatrix([[c, 0], [s, 0], [0, 1]])

    tau = sp.Matrix([_tau_r, _tau_l])
    eom = sp.ImmutableMatrix(M * qdd + V * qd - E * tau + A.T * _lam)

    nu = sp.Matrix([_v, _omega])
    nud = sp.Matrix([_vd, _omegad])
    qd_sub = S * nu
    qdd_sub = S.diff(_theta) * _omega * nu + S * nud
    on_constraint = dict(zip(qd, qd_sub, strict=True))
    V_nu = V.xreplace(on_constraint)
    reduced = _simp_matrix(sp.expand(S.T * (M * qdd_sub + V_nu * qd_sub - E * tau)))

    sol = sp.solve(list(reduced), [_vd, _omegad], dict=True)[0]
    vdot = _tidy(sol[_vd])
    omegadot = _tidy(sol[_omegad])
    accel = {_vd: vdot, _omegad: omegadot}

    # multiplier: A A^T = 1, so lambda = A (E tau - M q'' - V q') on the motion
    lam_expr = (A * (E * tau - M * qdd_sub - V_nu * qd_sub))[0, 0]
    constraint_force = sp.simplify(sp.expand(lam_expr.xreplace(accel)))

    T_red = sp.simplify(T.xreplace(on_constraint))
    wheels = sp.Matrix([_v + b * _omega, _v - b * _omega]) / r
    power = (tau.T * wheels)[0, 0]
    dT = T_red.diff(_v) * vdot + T_red.diff(_omega) * omegadot
    power_residual = sp.simplify(dT - power)

    symbols = {
        str(sym): sym
        for sym in (
            m, inertia, r, b, d, _tau_r, _tau_l, _x, _y, _theta, _xd, _yd, _thd,
            _xdd, _ydd, _thdd, _v, _omega, _vd, _omegad, _lam,
        )
    }
    return DynamicsDerivation(
        symbols=symbols,
        q=sp.ImmutableMatrix(q),
        qdot=sp.ImmutableMatrix(qd),
        qddot=sp.ImmutableMatrix(qdd),
        kinetic_energy=T,
        M=M,
        V=V,
        velocity_term=velocity_term,
        E=E,
        A=A,
        S=S,
        equations_of_motion=eom,
        reduced=reduced,
        vdot=vdot,
        omegadot=omegadot,
        constraint_force=constraint_force,
        kinetic_energy_reduced=T_red,
        power_residual=power_residual,
    )


# --- 2. the paper's printed dynamics -----------------------------------------------------


@dataclass(frozen=True)
class PaperDynamics:
    """The paper's eqs. (4), (6) and (7) as printed (result of :func:`paper_dynamics`).

    Attributes
    ----------
    symbols : dict[str, sympy.Symbol]
        Symbols by name, including the state ``x1..x5``, inputs ``u1, u2`` and
        the paper's ``R`` (wheel radius in (6)-(7); ``r`` in (2), (4)).
    M, V, E : sympy.ImmutableMatrix
        The matrices of the expanded eq. (4) (``m_o, I_o`` written ``m, I``).
    A_T_printed : sympy.ImmutableMatrix
        The printed constraint factor ``[sin, -cos, 0]^T``, a 1 x 3 row.
    lambda_printed : sympy.ImmutableMatrix
        The printed multiplier ``[lambda_1, lambda_2, lambda_3]^T`` (3 x 1).
    state_assignment : dict
        The state list below eq. (5) as printed, ``{x2: y, x3: theta, x4: v,
        x5: omega}`` (``x1`` is missing).
    state : sympy.ImmutableMatrix
        ``(x1, ..., x5)``, the state vector of eq. (7).
    eq6 : sympy.ImmutableMatrix
        Right-hand side of eq. (6) in ``x1..x5, u1, u2`` (5 x 1).
    eq7_A, eq7_B : sympy.ImmutableMatrix
        ``A(x)`` (5 x 5) and ``B`` (5 x 2) of eq. (7), including the ``1/R``.
    eq7 : sympy.ImmutableMatrix
        ``A(x) x + B u`` (5 x 1).
    vdot, omegadot : sympy.Expr
        The last two rows of eq. (6) in physical symbols ``v, omega, tau_r,
        tau_l`` and ``R``.
    """

    symbols: dict
    M: sp.ImmutableMatrix
    V: sp.ImmutableMatrix
    E: sp.ImmutableMatrix
    A_T_printed: sp.ImmutableMatrix
    lambda_printed: sp.ImmutableMatrix
    state_assignment: dict
    state: sp.ImmutableMatrix
    eq6: sp.ImmutableMatrix
    eq7_A: sp.ImmutableMatrix
    eq7_B: sp.ImmutableMatrix
    eq7: sp.ImmutableMatrix
    vdot: sp.Expr
    omegadot: sp.Expr


@lru_cache(maxsize=1)
def paper_dynamics() -> PaperDynamics:
    """Return the paper's dynamic model, eqs. (4), (6), (7), exactly as printed.

    Eq. (6)::

        x4' = d x5^2 - (u1 + u2) / (R m)
        x5' = (-d m x4 x5 - (b / R) (u1 - u2)) / (d^2 m + I)

    and eq. (7) ``x' = A(x) x + B u`` with the printed ``A(x)`` and ``B``.

    Returns
    -------
    PaperDynamics
    """
    m, inertia, b, d, R = _m, _I, _b, _d, _R
    x1, x2, x3, x4, x5 = sp.symbols("x1:6", real=True)
    u1, u2 = sp.symbols("u1 u2", real=True)
    c, s = sp.cos(_theta), sp.sin(_theta)
    M = sp.ImmutableMatrix(
        [[m, 0, -d * m * s], [0, m, d * m * c], [-d * m * s, d * m * c, d**2 * m + inertia]]
    )
    V = sp.ImmutableMatrix(
        [[0, 0, -d * m * _thd * c], [0, 0, -d * m * _thd * s], [0, 0, 0]]
    )
    E = sp.ImmutableMatrix([[c, c], [s, s], [b, -b]]) / _r
    A_T_printed = sp.ImmutableMatrix([[s, -c, 0]])  # "[sin, -cos, 0]^T" of a column
    lambda_printed = sp.ImmutableMatrix(sp.symbols("lambda1:4", real=True))
    Jz = d**2 * m + inertia
    eq6 = sp.ImmutableMatrix(
        [
            x4 * sp.cos(x3),
            x4 * sp.sin(x3),
            x5,
            d * x5**2 - (u1 + u2) / (R * m),
            (-d * m * x4 * x5 - b / R * (u1 - u2)) / Jz,
        ]
    )
    eq7_A = sp.ImmutableMatrix(
        [
            [0, 0, 0, sp.cos(x3), 0],
            [0, 0, 0, sp.sin(x3), 0],
            [0, 0, 0, 0, 1],
            [0, 0, 0, 0, d * x5],
            [0, 0, 0, -d * m * x5 / Jz, 0],
        ]
    )
    eq7_B = sp.ImmutableMatrix(
        [[0, 0], [0, 0], [0, 0], [-1 / m, -1 / m], [-b / Jz, b / Jz]]
    ) / R
    state = sp.ImmutableMatrix([x1, x2, x3, x4, x5])
    eq7 = sp.ImmutableMatrix(eq7_A * state + eq7_B * sp.Matrix([u1, u2]))
    phys = {x3: _theta, x4: _v, x5: _omega, u1: _tau_r, u2: _tau_l}
    symbols = {
        str(sym): sym
        for sym in (m, inertia, b, d, R, _r, x1, x2, x3, x4, x5, u1, u2, _theta, _thd)
    }
    return PaperDynamics(
        symbols=symbols,
        M=M,
        V=V,
        E=E,
        A_T_printed=A_T_printed,
        lambda_printed=lambda_printed,
        state_assignment={x2: _y, x3: _theta, x4: _v, x5: _omega},
        state=state,
        eq6=eq6,
        eq7_A=eq7_A,
        eq7_B=eq7_B,
        eq7=eq7,
        vdot=eq6[3].xreplace(phys),
        omegadot=eq6[4].xreplace(phys),
    )


@dataclass(frozen=True)
class TermComparison:
    """One term of the reduced dynamics, derived versus printed in eq. (6).

    Attributes
    ----------
    equation : str
        ``"vdot"`` or ``"omegadot"``.
    term : str
        ``"drift"`` (torque-free part), ``"tau_r"`` or ``"tau_l"`` (coefficient).
    derived, printed : sympy.Expr
        The term from :func:`lagrange_dalembert_dynamics` and from eq. (6)
        (with ``R = r``).
    status : str
        ``"match"``, ``"sign flip"`` (printed = -derived) or ``"differs"``.
    """

    equation: str
    term: str
    derived: sp.Expr
    printed: sp.Expr
    status: str


@dataclass(frozen=True)
class DynamicsComparison:
    """Result of :func:`compare_dynamics`.

    Attributes
    ----------
    terms : tuple[TermComparison, ...]
        Drift and torque coefficients of ``v'`` and ``omega'``.
    torque_signs_flipped : bool
        Both drift terms match and every torque coefficient has the opposite sign.
    paper_equals_derived_with_negated_torques : bool
        Eq. (6) at ``tau`` equals the derived model at ``-tau`` identically.
    eq7_residual : sympy.ImmutableMatrix
        ``eq7 - eq6`` (5 x 1), zero: eq. (7) is consistent with eq. (6).
    eq7_consistent_with_eq6 : bool
    kinematic_rows_residual : sympy.ImmutableMatrix
        Rows 1-3 of eq. (6) (with ``x1 = x``, ...) minus ``S(q) nu`` of eq. (1).
    M_difference, V_difference, E_difference : sympy.ImmutableMatrix
        Printed minus derived matrices of eq. (4).
    M_matches, V_matches, E_matches : bool
    eq4_expanded_issues : tuple[str, ...]
        Defects of the expanded eq. (4) found by shape checks: the ``V`` matrix
        appears a second time as a stand-alone 3 x 3 term (not a 3 x 1 vector),
        and the constraint term is a 1 x 3 row times a 3-vector ``lambda``
        (a scalar) although ``A(q)`` has one row, so ``lambda`` is a scalar and
        ``A^T lambda`` a 3 x 1 column.
    """

    terms: tuple
    torque_signs_flipped: bool
    paper_equals_derived_with_negated_torques: bool
    eq7_residual: sp.ImmutableMatrix
    eq7_consistent_with_eq6: bool
    kinematic_rows_residual: sp.ImmutableMatrix
    M_difference: sp.ImmutableMatrix
    V_difference: sp.ImmutableMatrix
    E_difference: sp.ImmutableMatrix
    M_matches: bool
    V_matches: bool
    E_matches: bool
    eq4_expanded_issues: tuple


def _eq4_shape_issues(paper: PaperDynamics, dyn: DynamicsDerivation) -> tuple:
    issues = []
    qdd = sp.Matrix(dyn.qddot)
    lhs_terms = paper.M * qdd  # 3 x 1
    try:
        _ = lhs_terms + paper.V  # the stand-alone copy of V in the expanded form
    except sp.ShapeError:
        issues.append(
            "the V matrix is printed twice; the first copy is a stand-alone 3x3 matrix "
            "added to 3x1 vectors (shape error); it must appear once, as V(q, q') q'"
        )
    constraint = paper.A_T_printed * paper.lambda_printed
    n_constraints = dyn.A.shape[0]
    if constraint.shape != (3, 1):
        issues.append(
            f"the constraint term [sin, -cos, 0]^T [lambda1, lambda2, lambda3]^T has shape "
            f"{constraint.shape[0]}x{constraint.shape[1]}, not 3x1"
        )
    if paper.lambda_printed.shape[0] != n_constraints:
        issues.append(
            f"A(q) has {n_constraints} row (one nonholonomic constraint), so lambda is a "
            f"scalar, not a {paper.lambda_printed.shape[0]}-vector; the term is A^T(q) lambda "
            "with A^T = [sin, -cos, 0]^T a 3x1 column"
        )
    return tuple(issues)


def _classify(derived, printed) -> str:
    if is_zero(printed - derived):
        return "match"
    if not is_zero(derived) and is_zero(printed + derived):
        return "sign flip"
    return "differs"


@lru_cache(maxsize=1)
def _compare_dynamics() -> DynamicsComparison:
    dyn = lagrange_dalembert_dynamics()
    pap = paper_dynamics()
    to_r = {_R: _r}
    derived = {"vdot": dyn.vdot, "omegadot": dyn.omegadot}
    printed = {"vdot": pap.vdot.xreplace(to_r), "omegadot": pap.omegadot.xreplace(to_r)}
    no_tau = {_tau_r: 0, _tau_l: 0}
    terms = []
    for eq in ("vdot", "omegadot"):
        de, pe = sp.expand(derived[eq]), sp.expand(printed[eq])
        dd = sp.factor(de.xreplace(no_tau))
        pd = sp.factor(pe.xreplace(no_tau))
        terms.append(TermComparison(eq, "drift", dd, pd, _classify(dd, pd)))
        for name, sym in (("tau_r", _tau_r), ("tau_l", _tau_l)):
            dc, pc = sp.factor(de.coeff(sym)), sp.factor(pe.coeff(sym))
            terms.append(TermComparison(eq, name, dc, pc, _classify(dc, pc)))
    flipped = all(
        tc.status == ("match" if tc.term == "drift" else "sign flip") for tc in terms
    )
    neg = {_tau_r: -_tau_r, _tau_l: -_tau_l}
    negated = all(
        is_zero(printed[eq] - derived[eq].xreplace(neg)) for eq in ("vdot", "omegadot")
    )

    eq7_res = _simp_matrix(pap.eq7 - pap.eq6)
    x1, x2, x3, x4, x5 = pap.state
    phys = {x1: _x, x2: _y, x3: _theta, x4: _v, x5: _omega}
    kin = sp.Matrix(pap.eq6[:3, 0]).xreplace(phys) - dyn.S * sp.Matrix([_v, _omega])
    M_diff = _simp_matrix(pap.M - dyn.M)
    V_diff = _simp_matrix(pap.V - dyn.V)
    E_diff = _simp_matrix(pap.E - dyn.E)
    return DynamicsComparison(
        terms=tuple(terms),
        torque_signs_flipped=flipped,
        paper_equals_derived_with_negated_torques=negated,
        eq7_residual=eq7_res,
        eq7_consistent_with_eq6=is_zero(eq7_res),
        kinematic_rows_residual=_simp_matrix(kin),
        M_difference=M_diff,
        V_difference=V_diff,
        E_difference=E_diff,
        M_matches=is_zero(M_diff),
        V_matches=is_zero(V_diff),
        E_matches=is_zero(E_diff),
        eq4_expanded_issues=_eq4_shape_issues(pap, dyn),
    )


def compare_dynamics() -> DynamicsComparison:
    """Compare the printed eqs. (4), (6), (7) with :func:`lagrange_dalembert_dynamics`.

    Findings: the drift terms of eq. (6) agree with the derivation but both
    torque terms have the wrong sign (the printed model equals the derived one
    with ``tau -> -tau``); eq. (7) is consistent with eq. (6); the printed ``M``,
    ``V`` and ``E`` of eq. (4) agree with the derived ones (``I_o`` is the yaw
    inertia about the centre of mass, since ``M[2, 2] = d^2 m + I``), while the
    expanded eq. (4) prints ``V`` twice and uses a 3-vector ``lambda``.

    Returns
    -------
    DynamicsComparison
    """
    return _compare_dynamics()


# --- 3. flatness maps ----------------------------------------------------------------------


@dataclass(frozen=True)
class FlatMaps:
    """Flatness maps of the dynamically extended unicycle (19) (from :func:`flat_maps`).

    Attributes
    ----------
    symbols : dict[str, sympy.Symbol]
    state : sympy.ImmutableMatrix
        ``(x, y, theta, v)``.
    inputs : sympy.ImmutableMatrix
        ``(ubar, omega)`` with ``ubar = v'``.
    flag : sympy.ImmutableMatrix
        Flat outputs and derivatives ``(x, y, xdot, ydot, xddot, yddot)``.
    forward : sympy.ImmutableMatrix
        ``flag`` as a function of state and inputs (6 x 1), eq. (22) corrected.
    reverse : sympy.ImmutableMatrix
        ``(x, y, theta, v, ubar, omega)`` as functions of ``flag`` (6 x 1),
        eq. (21) corrected: ``theta = atan2(ydot, xdot)``, ``v = sqrt(xdot^2 +
        ydot^2)`` (forward motion), ``ubar = (xdot xddot + ydot yddot) / v``,
        ``omega = (xdot yddot - ydot xddot) / v^2``.
    decoupling : sympy.ImmutableMatrix
        ``d(xddot, yddot) / d(ubar, omega) = [[cos, -v sin], [sin, v cos]]``,
        eq. (20).
    decoupling_det : sympy.Expr
        ``v``: the map is singular at ``v = 0``.
    """

    symbols: dict
    state: sp.ImmutableMatrix
    inputs: sp.ImmutableMatrix
    flag: sp.ImmutableMatrix
    forward: sp.ImmutableMatrix
    reverse: sp.ImmutableMatrix
    decoupling: sp.ImmutableMatrix
    decoupling_det: sp.Expr


@lru_cache(maxsize=1)
def flat_maps() -> FlatMaps:
    """Forward and reverse flatness maps of the extended unicycle (19).

    Returns
    -------
    FlatMaps
        Forward map ``(x, y, theta, v; ubar, omega) -> (x, y, x', y', x'', y'')``
        and its inverse for ``v > 0``.
    """
    c, s = sp.cos(_theta), sp.sin(_theta)
    forward = sp.ImmutableMatrix(
        [_x, _y, _v * c, _v * s, _ubar * c - _v * _omega * s, _ubar * s + _v * _omega * c]
    )
    speed = sp.sqrt(_xd**2 + _yd**2)
    reverse = sp.ImmutableMatrix(
        [
            _x,
            _y,
            sp.atan2(_yd, _xd),
            speed,
            (_xd * _xdd + _yd * _ydd) / speed,
            (_xd * _ydd - _yd * _xdd) / (_xd**2 + _yd**2),
        ]
    )
    D = sp.ImmutableMatrix(sp.Matrix(forward[4:, 0]).jacobian([_ubar, _omega]))
    symbols = {
        str(sym): sym for sym in (_x, _y, _theta, _v, _ubar, _omega, _xd, _yd, _xdd, _ydd)
    }
    return FlatMaps(
        symbols=symbols,
        state=sp.ImmutableMatrix([_x, _y, _theta, _v]),
        inputs=sp.ImmutableMatrix([_ubar, _omega]),
        flag=sp.ImmutableMatrix([_x, _y, _xd, _yd, _xdd, _ydd]),
        forward=forward,
        reverse=reverse,
        decoupling=D,
        decoupling_det=sp.simplify(D.det()),
    )


@dataclass(frozen=True)
class PaperFlatMaps:
    """Eqs. (20)-(22) as printed (from :func:`paper_flat_maps`).

    Attributes
    ----------
    reverse : sympy.ImmutableMatrix
        Eq. (21), ``(x, y, theta, v, ubar, omega)`` from the flag, with the
        printed ``theta = atan(xdot / ydot)``.
    forward : sympy.ImmutableMatrix
        Eq. (22), the flag from the state, with the printed
        ``yddot = ubar sin theta - v omega cos theta``.
    decoupling : sympy.ImmutableMatrix
        The matrix of eq. (20).
    """

    reverse: sp.ImmutableMatrix
    forward: sp.ImmutableMatrix
    decoupling: sp.ImmutableMatrix


@lru_cache(maxsize=1)
def paper_flat_maps() -> PaperFlatMaps:
    """Return the paper's eqs. (20), (21) and (22) exactly as printed.

    Eq. (21) prints ``theta = tan^-1(F1' / F2')``: the arguments are swapped
    (it gives ``pi/2 - theta`` modulo ``pi``) and a one-argument arctangent
    cannot recover the quadrant. Eq. (22) prints ``F2'' = ubar sin theta -
    v omega cos theta``; differentiating ``y' = v sin theta`` gives ``+``.

    Returns
    -------
    PaperFlatMaps
    """
    c, s = sp.cos(_theta), sp.sin(_theta)
    speed = sp.sqrt(_xd**2 + _yd**2)
    reverse = sp.ImmutableMatrix(
        [
            _x,
            _y,
            sp.atan(_xd / _yd),
            speed,
            (_xd * _xdd + _yd * _ydd) / speed,
            (_xd * _ydd - _yd * _xdd) / (_xd**2 + _yd**2),
        ]
    )
    forward = sp.ImmutableMatrix(
        [_x, _y, _v * c, _v * s, _ubar * c - _v * _omega * s, _ubar * s - _v * _omega * c]
    )
    decoupling = sp.ImmutableMatrix([[c, -_v * s], [s, _v * c]])
    return PaperFlatMaps(reverse=reverse, forward=forward, decoupling=decoupling)


@lru_cache(maxsize=1)
def _verify_flat_maps() -> dict:
    fm = flat_maps()
    pf = paper_flat_maps()
    t = _t
    checks: dict[str, sp.Expr] = {}

    # eqs. (18)-(20): differentiate the flat outputs along (19)
    Xf, Yf, THf, Vf = (sp.Function(n, real=True)(t) for n in ("X", "Y", "Theta", "V"))
    along = {
        Xf.diff(t): Vf * sp.cos(THf),
        Yf.diff(t): Vf * sp.sin(THf),
        THf.diff(t): _omega,
        Vf.diff(t): _ubar,
    }
    back = {THf: _theta, Vf: _v, Xf: _x, Yf: _y}
    xdot = Xf.diff(t).subs(along)
    ydot = Yf.diff(t).subs(along)
    xddot = xdot.diff(t).subs(along).xreplace(back)
    yddot = ydot.diff(t).subs(along).xreplace(back)
    derived_flag = [xdot.xreplace(back), ydot.xreplace(back), xddot, yddot]
    for name, expr, k in zip(
        ("xdot", "ydot", "xddot", "yddot"), derived_flag, range(2, 6), strict=True
    ):
        checks[f"forward_{name}_matches_eq19"] = sp.simplify(fm.forward[k] - expr)
    for i in range(2):
        for j in range(2):
            checks[f"eq20_printed_matches_derived_{i}{j}"] = sp.simplify(
                pf.decoupling[i, j] - fm.decoupling[i, j]
            )
    checks["eq20_det_minus_v"] = sp.simplify(fm.decoupling_det - _v)

    # forward o reverse = identity on flags with (xdot, ydot) != 0
    rev = dict(zip(fm.state, fm.reverse[:4, 0], strict=True))
    rev.update(zip(fm.inputs, fm.reverse[4:, 0], strict=True))
    names = ("x", "y", "xdot", "ydot", "xddot", "yddot")
    for name, f_k, flag_k in zip(names, fm.forward, fm.flag, strict=True):
        checks[f"forward_of_reverse_{name}"] = sp.simplify(f_k.xreplace(rev) - flag_k)

    # reverse o forward = identity on states with v > 0 (theta modulo 2 pi)
    vp = sp.Symbol("v", positive=True)
    fwd = {k: e.xreplace({_v: vp}) for k, e in zip(fm.flag, fm.forward, strict=True)}
    r_of_f = [e.xreplace(fwd) for e in fm.reverse]
    checks["reverse_of_forward_x"] = sp.simplify(r_of_f[0] - _x)
    checks["reverse_of_forward_y"] = sp.simplify(r_of_f[1] - _y)
    checks["reverse_of_forward_cos_theta"] = sp.simplify(sp.cos(r_of_f[2]) - sp.cos(_theta))
    checks["reverse_of_forward_sin_theta"] = sp.simplify(sp.sin(r_of_f[2]) - sp.sin(_theta))
    checks["reverse_of_forward_v"] = sp.simplify(r_of_f[3] - vp)
    checks["reverse_of_forward_ubar"] = sp.simplify(r_of_f[4] - _ubar)
    checks["reverse_of_forward_omega"] = sp.simplify(r_of_f[5] - _omega)

    # eq. (16): the reverse map along any flat trajectory satisfies (19) identically
    F1, F2 = (sp.Function(n, real=True)(t) for n in ("F1", "F2"))
    flag_t = {
        _x: F1, _y: F2, _xd: F1.diff(t), _yd: F2.diff(t),
        _xdd: F1.diff(t, 2), _ydd: F2.diff(t, 2),
    }
    th_t, v_t, u_t, w_t = (fm.reverse[k].xreplace(flag_t) for k in range(2, 6))
    checks["eq16_xdot"] = sp.simplify(F1.diff(t) - v_t * sp.cos(th_t))
    checks["eq16_ydot"] = sp.simplify(F2.diff(t) - v_t * sp.sin(th_t))
    checks["eq16_thetadot"] = sp.simplify(th_t.diff(t) - w_t)
    checks["eq16_vdot"] = sp.simplify(v_t.diff(t) - u_t)

    # eq. (21) as printed
    fwd_real = dict(zip(fm.flag, fm.forward, strict=True))
    th_printed = pf.reverse[2].xreplace(fwd_real)
    checks["eq21_printed_theta_is_pi/2_minus_theta_mod_pi"] = sp.simplify(
        sp.tan(th_printed) * sp.tan(_theta) - 1
    )
    neg, pos = sp.Symbol("n", positive=True), sp.Symbol("p", positive=True)
    # even with the arguments in the right order, atan(ydot/xdot) is off by pi
    # when xdot < 0 (here second quadrant: xdot = -n, ydot = p)
    checks["eq21_atan_quadrant_offset_is_pi"] = sp.simplify(
        sp.atan2(pos, -neg) - sp.atan(pos / -neg) - sp.pi
    )
    for k, name in zip(range(3, 6), ("v", "ubar", "omega"), strict=True):
        checks[f"eq21_printed_{name}_matches"] = sp.simplify(pf.reverse[k] - fm.reverse[k])

    # eq. (22) as printed
    for k, name in zip(range(0, 5), names[:5], strict=True):
        checks[f"eq22_printed_{name}_matches"] = sp.simplify(pf.forward[k] - fm.forward[k])
    checks["eq22_yddot_printed_minus_correct_plus_2_v_omega_cos"] = sp.simplify(
        pf.forward[5] - fm.forward[5] + 2 * _v * _omega * sp.cos(_theta)
    )
    return checks


def verify_flat_maps() -> dict:
    """Check the flatness maps (16)-(22) symbolically.

    Every value is a sympy expression that simplifies to 0 when the check
    passes (test with ``expr == 0`` or :func:`is_zero`). The keys cover:

    - ``forward_*_matches_eq19``: the forward map is the time derivative of the
      flat outputs along (19);
    - ``eq20_*``: the printed decoupling matrix (20) is the Jacobian of
      ``(x'', y'')`` with respect to ``(ubar, omega)``; its determinant is ``v``;
    - ``forward_of_reverse_*``: forward o reverse is the identity (for
      ``(x', y') != 0``);
    - ``reverse_of_forward_*``: reverse o forward is the identity for ``v > 0``
      (``theta`` modulo ``2 pi``, via its cosine and sine);
    - ``eq16_*``: the reverse map along any flat trajectory ``F1(t), F2(t)``
      satisfies (19) identically;
    - ``eq21_printed_theta_is_pi/2_minus_theta_mod_pi``: ``tan(theta_printed)
      tan(theta) = 1``, i.e. the printed ``atan(F1'/F2')`` is ``pi/2 - theta``
      modulo ``pi``, not ``theta``;
    - ``eq21_atan_quadrant_offset_is_pi``: for ``x' < 0 < y'``,
      ``atan2(y', x') - atan(y'/x') = pi``, so a one-argument arctangent loses
      the quadrant even with the arguments swapped back;
    - ``eq21_printed_*_matches`` / ``eq22_printed_*_matches``: rows printed
      correctly;
    - ``eq22_yddot_printed_minus_correct_plus_2_v_omega_cos``: the printed
      ``y''`` differs from the correct one by ``-2 v omega cos theta``.

    Returns
    -------
    dict[str, sympy.Expr]
        A fresh dict on every call.
    """
    return dict(_verify_flat_maps())


# --- 4. formation geometry ------------------------------------------------------------------


@dataclass(frozen=True)
class FormationGeometry:
    """Leader-follower geometry, eqs. (9)-(12) (from :func:`formation_geometry`).

    Attributes
    ----------
    symbols : dict[str, sympy.Symbol]
        ``xj, yj, xi, yi, theta, l, phi`` (``l > 0``).
    follower_reference : sympy.ImmutableMatrix
        Eq. (10): ``p_j - l (cos(phi + theta), sin(phi + theta))``.
    bearing : sympy.Expr
        The bearing that inverts eq. (10),
        ``atan2(yj - yi, xj - xi) - theta`` (modulo ``2 pi``).
    distance : sympy.Expr
        ``sqrt((xj - xi)^2 + (yj - yi)^2)``.
    paper_bearing : sympy.Expr
        Eq. (9) as printed, ``pi - atan2(yi - yj, xi - xj) - theta``.
    paper_bearing_equivalent : sympy.Expr
        What eq. (9) returns for a follower placed by eq. (10):
        ``-phi - 2 theta`` (modulo ``2 pi``).
    consistency_condition : sympy.Eq
        Eq. (9) inverts eq. (10) only where ``sin(phi + theta) = 0`` (follower
        due east or west of the leader).
    checks : dict[str, sympy.Expr]
        Symbolic residuals, each simplifying to 0: ``inverse_*`` (the bearing and
        distance invert eq. (10)), ``eq9_*`` (eq. (9) gives ``-phi - 2 theta``),
        ``eq11_*`` and ``eq12_*`` (printed minus derived first and second time
        derivatives of eq. (10) with ``theta = theta(t)`` and constant
        ``l, phi``; zero, so eqs. (11) and (12) are right).
    numeric : tuple[dict, ...]
        Sample points ``(xj, yj, theta, l, phi)`` with the bearing recovered by
        the correct inverse, by eq. (9) and ``-phi - 2 theta`` (all wrapped to
        ``(-pi, pi]``) and whether eq. (9) recovered ``phi``.
    """

    symbols: dict
    follower_reference: sp.ImmutableMatrix
    bearing: sp.Expr
    distance: sp.Expr
    paper_bearing: sp.Expr
    paper_bearing_equivalent: sp.Expr
    consistency_condition: sp.Eq
    checks: dict
    numeric: tuple


def _wrap(angle: float) -> float:
    """Wrap to ``(-pi, pi]``."""
    a = math.remainder(angle, 2.0 * math.pi)
    return math.pi if a == -math.pi else a


def _angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(_wrap(a - b)) < tol


@lru_cache(maxsize=1)
def _formation_geometry() -> FormationGeometry:
    xj, yj, xi, yi = sp.symbols("x_j y_j x_i y_i", real=True)
    theta, phi = sp.symbols("theta phi", real=True)
    ell = sp.Symbol("l", positive=True)
    alpha = phi + theta
    ref = sp.ImmutableMatrix([xj - ell * sp.cos(alpha), yj - ell * sp.sin(alpha)])
    bearing = sp.atan2(yj - yi, xj - xi) - theta
    distance = sp.sqrt((xj - xi) ** 2 + (yj - yi) ** 2)
    paper = sp.pi - sp.atan2(yi - yj, xi - xj) - theta
    place = {xi: ref[0], yi: ref[1]}
    checks: dict[str, sp.Expr] = {}

    b_sub = bearing.xreplace(place)
    checks["inverse_cos_phi"] = sp.simplify(sp.expand_trig(sp.cos(b_sub)) - sp.cos(phi))
    checks["inverse_sin_phi"] = sp.simplify(sp.expand_trig(sp.sin(b_sub)) - sp.sin(phi))
    checks["inverse_distance"] = sp.simplify(distance.xreplace(place) - ell)

    equivalent = -phi - 2 * theta
    p_sub = paper.xreplace(place)
    checks["eq9_cos_equals_cos(-phi-2theta)"] = sp.simplify(
        sp.expand_trig(sp.cos(p_sub)) - sp.cos(equivalent)
    )
    checks["eq9_sin_equals_sin(-phi-2theta)"] = sp.simplify(
        sp.expand_trig(sp.sin(p_sub)) - sp.sin(equivalent)
    )
    # -phi - 2 theta = phi (mod 2 pi)  <=>  sin(phi + theta) = 0:
    # cos and sin of the difference of the two angles, 2 (phi + theta)
    checks["eq9_error_angle_is_2(phi+theta)"] = sp.simplify(
        sp.cos(phi - equivalent) - sp.cos(2 * alpha)
    )

    # eqs. (11)-(12) with time-varying leader position and heading
    t = _t
    XJ, YJ, TH = (sp.Function(n, real=True)(t) for n in ("x_j", "y_j", "theta"))
    ref_t = sp.Matrix(
        [XJ - ell * sp.cos(phi + TH), YJ - ell * sp.sin(phi + TH)]
    )
    d1 = ref_t.diff(t)
    d2 = ref_t.diff(t, 2)
    a_t = phi + TH
    thd, thdd = TH.diff(t), TH.diff(t, 2)
    eq11 = [XJ.diff(t) + ell * sp.sin(a_t) * thd, YJ.diff(t) - ell * sp.cos(a_t) * thd]
    eq12 = [
        XJ.diff(t, 2) + ell * (thdd * sp.sin(a_t) + thd**2 * sp.cos(a_t)),
        YJ.diff(t, 2) - ell * (thdd * sp.cos(a_t) - thd**2 * sp.sin(a_t)),
    ]
    for k, name in enumerate("xy"):
        checks[f"eq11_{name}"] = sp.simplify(eq11[k] - d1[k])
        checks[f"eq12_{name}"] = sp.simplify(eq12[k] - d2[k])

    # numeric spot checks
    f_ref = sp.lambdify((xj, yj, theta, ell, phi), list(ref), "math")
    f_bear = sp.lambdify((xj, yj, xi, yi, theta), bearing, "math")
    f_pap = sp.lambdify((xj, yj, xi, yi, theta), paper, "math")
    points = (
        (0.0, 0.0, 0.0, 0.52, 0.2276),
        (1.5, 0.5, 0.3, 1.0, 0.7),
        (-2.0, 1.0, 2.5, 0.8, -1.2),
        (0.3, -0.4, -1.0, 1.054, 2.9),
        (0.0, 0.0, 0.4, 1.0, -0.4),  # special case: phi + theta = 0
        (1.0, 2.0, 1.0, 0.5, math.pi - 1.0),  # special case: phi + theta = pi
    )
    rows = []
    for pxj, pyj, pth, pl, pphi in points:
        pxi, pyi = f_ref(pxj, pyj, pth, pl, pphi)
        rec = f_bear(pxj, pyj, pxi, pyi, pth)
        pap = f_pap(pxj, pyj, pxi, pyi, pth)
        rows.append(
            {
                "x_j": pxj, "y_j": pyj, "theta": pth, "l": pl, "phi": _wrap(pphi),
                "bearing_correct": _wrap(rec),
                "bearing_eq9": _wrap(pap),
                "minus_phi_minus_2theta": _wrap(-pphi - 2 * pth),
                "correct_recovers_phi": _angle_close(rec, pphi),
                "eq9_recovers_phi": _angle_close(pap, pphi),
                "eq9_equals_minus_phi_minus_2theta": _angle_close(pap, -pphi - 2 * pth),
            }
        )
    symbols = {str(s): s for s in (xj, yj, xi, yi, theta, ell, phi)}
    return FormationGeometry(
        symbols=symbols,
        follower_reference=ref,
        bearing=bearing,
        distance=distance,
        paper_bearing=paper,
        paper_bearing_equivalent=equivalent,
        consistency_condition=sp.Eq(sp.sin(alpha), 0),
        checks=checks,
        numeric=tuple(rows),
    )


def formation_geometry() -> FormationGeometry:
    """Check the leader-follower geometry of eqs. (9)-(12).

    The follower reference of eq. (10) is ``p_i = p_j - l (cos(phi + theta),
    sin(phi + theta))``. Its inverse is ``l = |p_j - p_i|`` and
    ``phi = atan2(yj - yi, xj - xi) - theta`` (mod ``2 pi``). The printed
    eq. (9), ``phi = pi - atan2(yi - yj, xi - xj) - theta_j``, returns
    ``-phi - 2 theta`` for such a follower and so is inconsistent with eq. (10)
    unless ``sin(phi + theta) = 0``. Eqs. (11) and (12), the first and second
    time derivatives of eq. (10) for constant ``l, phi`` and ``theta = theta(t)``,
    are correct.

    Returns
    -------
    FormationGeometry
        With fresh copies of ``checks`` and ``numeric`` rows.
    """
    fg = _formation_geometry()
    return FormationGeometry(
        symbols=dict(fg.symbols),
        follower_reference=fg.follower_reference,
        bearing=fg.bearing,
        distance=fg.distance,
        paper_bearing=fg.paper_bearing,
        paper_bearing_equivalent=fg.paper_bearing_equivalent,
        consistency_condition=fg.consistency_condition,
        checks=dict(fg.checks),
        numeric=tuple(dict(r) for r in fg.numeric),
    )


# --- 5. errata ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Erratum:
    """One finding about a printed equation of the paper.

    Attributes
    ----------
    equation : str
        Equation number(s), e.g. ``"(6), (7)"``.
    printed : str
        What the paper prints.
    correct : str
        The corrected form (or "as printed" if the check found no error).
    verification : str
        How the check was done.
    verified : bool
        Whether the sympy (and numeric) checks confirmed the statement
        ``correct`` (computed, not asserted).
    """

    equation: str
    printed: str
    correct: str
    verification: str
    verified: bool


@lru_cache(maxsize=1)
def _errata() -> tuple:
    dyn = lagrange_dalembert_dynamics()
    pap = paper_dynamics()
    cmp_ = compare_dynamics()
    flat = _verify_flat_maps()
    fg = _formation_geometry()
    out = []

    expected_vdot = _d * _omega**2 + (_tau_r + _tau_l) / (_r * _m)
    expected_wdot = (_b * (_tau_r - _tau_l) / _r - _m * _d * _v * _omega) / (_I + _m * _d**2)
    out.append(
        Erratum(
            equation="(6), (7)",
            printed="v' = d omega^2 - (tau_r + tau_l)/(R m_o); "
            "omega' = (-d m_o v omega - (b/R)(tau_r - tau_l))/(d^2 m_o + I_o); "
            "B of (7) = (1/R)[[0,0],[0,0],[0,0],[-1/m_o,-1/m_o],[-b,b]/(d^2 m_o + I_o)]",
            correct="v' = d omega^2 + (tau_r + tau_l)/(r m); "
            "omega' = (b (tau_r - tau_l)/r - m d v omega)/(I + m d^2); "
            "B of (7) with the opposite sign (R is the wheel radius r)",
            verification="Lagrange-d'Alembert derivation: S^T (M q'' + V q' - E tau) = 0 with "
            "q' = S nu, q'' = S' nu + S nu', solved for v', omega'; drift terms agree, every "
            "torque coefficient of (6) is the negative of the derived one; (7) equals (6) "
            "identically; dT/dt equals the wheel power tau . w",
            verified=bool(
                cmp_.torque_signs_flipped
                and cmp_.paper_equals_derived_with_negated_torques
                and cmp_.eq7_consistent_with_eq6
                and is_zero(dyn.vdot - expected_vdot)
                and is_zero(dyn.omegadot - expected_wdot)
                and is_zero(dyn.power_residual)
            ),
        )
    )
    out.append(
        Erratum(
            equation="(4) expanded",
            printed="M q'' + V + V q' = (1/r)[[cos, cos], [sin, sin], [b, -b]] tau "
            "- [sin, -cos, 0]^T [lambda1, lambda2, lambda3]^T; text: 'A^T(q) in R^(m x n)'",
            correct="M q'' + V q' = E tau - A^T(q) lambda with V once, one constraint so a "
            "scalar lambda and A^T = [sin, -cos, 0]^T (3x1); A(q) in R^(m x n). The printed "
            "M, V (Christoffel form) and E are right, with I_o the yaw inertia about the CM",
            verification="M = Hessian of T in q'; V from the Christoffel symbols of M and V q' "
            "equal to the Euler-Lagrange velocity term; E from the virtual power of the wheel "
            "torques; printed M, V, E compared entrywise; shape checks of the printed terms: "
            + "; ".join(cmp_.eq4_expanded_issues),
            verified=bool(
                cmp_.M_matches
                and cmp_.V_matches
                and cmp_.E_matches
                and is_zero(dyn.velocity_term - dyn.V * dyn.qdot)
                and len(cmp_.eq4_expanded_issues) == 3
            ),
        )
    )
    x1 = pap.state[0]
    missing = set(pap.state) - set(pap.state_assignment)
    out.append(
        Erratum(
            equation="(5), (6) state list",
            printed="state variables x2 = y, x3 = theta, x4 = v, x5 = omega",
            correct="x1 = x, x2 = y, x3 = theta, x4 = v, x5 = omega",
            verification="the state vector of (7) is (x1, ..., x5) but only x2..x5 are "
            "assigned; with x1 = x the first three rows of (6) equal S(q) nu of (1)",
            verified=bool(missing == {x1} and is_zero(cmp_.kinematic_rows_residual)),
        )
    )
    theta_ok = all(
        flat[k] == 0
        for k in (
            "eq21_printed_theta_is_pi/2_minus_theta_mod_pi",
            "eq21_atan_quadrant_offset_is_pi",
            "reverse_of_forward_cos_theta",
            "reverse_of_forward_sin_theta",
            "forward_of_reverse_xdot",
            "forward_of_reverse_ydot",
        )
    )
    out.append(
        Erratum(
            equation="(21) theta",
            printed="theta = tan^-1(F1' / F2')",
            correct="theta = atan2(F2', F1') (forward motion, v > 0)",
            verification="with F1' = v cos theta, F2' = v sin theta: tan(theta_printed) "
            "tan(theta) = 1, so the printed value is pi/2 - theta (mod pi); atan(F2'/F1') is "
            "off by pi when F1' < 0; atan2 makes forward o reverse and reverse o forward "
            "the identity (v > 0)",
            verified=bool(theta_ok),
        )
    )
    out.append(
        Erratum(
            equation="(22) F2''",
            printed="y'' = u_bar sin theta - v omega cos theta",
            correct="y'' = u_bar sin theta + v omega cos theta",
            verification="differentiating y' = v sin theta along (19) (v' = u_bar, "
            "theta' = omega); printed minus correct = -2 v omega cos theta; x'' is right",
            verified=bool(
                flat["eq22_yddot_printed_minus_correct_plus_2_v_omega_cos"] == 0
                and flat["forward_yddot_matches_eq19"] == 0
                and flat["eq22_printed_xddot_matches"] == 0
            ),
        )
    )
    out.append(
        Erratum(
            equation="(20)",
            printed="[x'', y'']^T = [[cos, -v sin], [sin, v cos]] [u_bar, omega]^T",
            correct="as printed; det = v, singular at v = 0",
            verification="Jacobian of the derived (x'', y'') in (u_bar, omega); determinant",
            verified=bool(
                flat["eq20_det_minus_v"] == 0
                and all(flat[f"eq20_printed_matches_derived_{i}{j}"] == 0
                        for i in range(2) for j in range(2))
            ),
        )
    )
    numeric = fg.numeric
    generic = [r for r in numeric if abs(math.sin(r["phi"] + r["theta"])) > 1e-6]
    special = [r for r in numeric if abs(math.sin(r["phi"] + r["theta"])) <= 1e-6]
    eq9_ok = (
        all(fg.checks[k] == 0 for k in fg.checks if k.startswith(("eq9", "inverse")))
        and all(r["correct_recovers_phi"] for r in numeric)
        and all(r["eq9_equals_minus_phi_minus_2theta"] for r in numeric)
        and all(not r["eq9_recovers_phi"] for r in generic)
        and all(r["eq9_recovers_phi"] for r in special)
        and bool(generic)
        and bool(special)
    )
    out.append(
        Erratum(
            equation="(9) bearing",
            printed="phi_ref = pi - atan2(y_i - y_j, x_i - x_j) - theta_j",
            correct="phi_ref = atan2(y_j - y_i, x_j - x_i) - theta (mod 2 pi), theta being "
            "the heading used in (10); the distance is named d_ref in (9) and l_ref in (10)",
            verification="substituting (10) into (9): cos and sin of the printed bearing equal "
            "those of -phi - 2 theta, which equals phi only if sin(phi + theta) = 0; the "
            "atan2 form recovers phi and l; numeric spot checks at generic and special points",
            verified=bool(eq9_ok),
        )
    )
    # heading used in (9) versus (10): recover phi with the wrong heading
    th_i, th_j = 0.3, 1.1
    p_phi, p_l = 0.5, 1.0
    xi_n = -p_l * math.cos(p_phi + th_i)
    yi_n = -p_l * math.sin(p_phi + th_i)
    rec_j = math.atan2(-yi_n, -xi_n) - th_j
    out.append(
        Erratum(
            equation="(9), (10) heading",
            printed="(9) subtracts the leader heading theta_j; (10)-(12) use the follower "
            "heading theta_i (and (10) sets theta_ref = theta_i)",
            correct="one heading in both; the bearing recovered from positions equals the "
            "phi of (10) only if it is measured from the same heading",
            verification=f"numeric: follower placed by (10) with theta_i = {th_i}, "
            f"phi = {p_phi}; atan2 bearing minus theta_j = {th_j} gives "
            f"{_wrap(rec_j):.4f} = phi + theta_i - theta_j",
            verified=bool(
                not _angle_close(rec_j, p_phi)
                and _angle_close(rec_j, p_phi + th_i - th_j)
            ),
        )
    )
    out.append(
        Erratum(
            equation="(11), (12)",
            printed="x_ref' = x_j' + l sin(phi + theta) theta', y_ref' = y_j' - l cos(phi + "
            "theta) theta'; x_ref'' = x_j'' + l (theta'' sin + theta'^2 cos), y_ref'' = "
            "y_j'' - l (theta'' cos - theta'^2 sin)",
            correct="as printed (constant l_ref, phi_ref)",
            verification="first and second time derivatives of (10) with x_j(t), y_j(t), "
            "theta(t) minus the printed forms simplify to 0",
            verified=bool(
                all(fg.checks[k] == 0 for k in ("eq11_x", "eq11_y", "eq12_x", "eq12_y"))
            ),
        )
    )
    return tuple(out)


def errata() -> list[Erratum]:
    """Collect the findings about eqs. (4)-(22) as a list of :class:`Erratum`.

    Entries: (6)/(7) torque signs; (4) expanded-form typos (M, V, E themselves
    are right); (5)/(6) state list missing ``x1 = x``; (21) ``theta`` arctangent
    argument order and quadrant; (22) sign of ``v omega cos theta``; (20) status
    (right); (9) bearing inconsistent with (10); (9)/(10) heading subscripts;
    (11)/(12) status (right). Each ``verified`` flag is computed from the sympy
    results of :func:`compare_dynamics`, :func:`verify_flat_maps` and
    :func:`formation_geometry`.

    Returns
    -------
    list[Erratum]
        A fresh list; render with e.g. ``pandas.DataFrame(map(vars, errata()))``
        or ``dataclasses.asdict``.
    """
    return list(_errata())
