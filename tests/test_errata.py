"""The paper's errata and checked equations as records (flatlab.errata)."""

from __future__ import annotations

import json
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm

from flatlab import errata as er
from flatlab import paper
from flatlab.formation import slot_position
from flatlab.tracking import FlatGains, Gains

# --- formatting -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (None, "–"),
        (True, "yes"),
        (np.bool_(False), "no"),
        (3, "3"),
        (0.0, "0"),
        (-0.0, "0"),
        (0.123456, "0.1235"),
        (1.185e-05, "1.185e-05"),
        (3e-17, "< 1e-09"),
        (-2e-12, "< 1e-09"),
        (np.float64(2.5), "2.5"),
        ((0.52, -0.11), "(0.52, -0.11)"),
        ([1, 2.0], "(1, 2)"),
        ({"x": (2.0, 1.0)}, "x: (2, 1)"),
        (complex(-0.5, 1.32288), "-0.5+1.323j"),
        ("text", "text"),
        (math.inf, "inf"),
    ],
)
def test_format_value(value, text):
    assert er.format_value(value) == text


def test_markdown_table_layout_and_escaping():
    rows = [{"a": 1.0, "b": "x | y"}, {"a": None, "b": "line\nbreak", "c": "ignored"}]
    md = er.markdown_table(rows, ["a", "b"], headers={"a": "A (m)"})
    lines = md.splitlines()
    assert lines[0] == "| A (m) | b |"
    assert lines[1] == "|---|---|"
    assert lines[2] == r"| 1 | x \| y |"
    assert lines[3] == "| – | line break |"
    assert len(lines) == 4
    # default columns: the first row's keys
    assert er.markdown_table(rows[:1]).splitlines()[0] == "| a | b |"
    assert er.markdown_table([], ["a"]).splitlines() == ["| a |", "|---|"]


def _toy(holds=lambda x: x > 0, paper_form=-1.0, correct_form=2.0, **kw):
    return er.Erratum("(1)", "p", "c", "numeric", holds, paper_form, correct_form, "v", (1,), **kw)


def test_table_rows_of_records():
    c = er.Check("(2)", "s", "v", False, (2,))
    rows = er.table([_toy(), c])
    assert rows[0] == {
        "id": "",
        "where": "(1)",
        "paper": "p",
        "correct": "c",
        "check": "numeric",
        "passed": True,
        "evidence": "v",
        "level": "equation",
        "equations": [1],
    }
    assert rows[1] == {"equation": "(2)", "statement": "s", "verification": "v", "verified": False}
    with pytest.raises(TypeError, match="Erratum or Check"):
        er.table([{"equation": "(3)"}])


def test_erratum_passes_only_if_its_check_can_fail():
    assert _toy().passed is True
    assert _toy(holds=lambda x: True).passed is False  # accepts the printed form too
    assert _toy(holds=lambda x: x - x == 0).passed is False
    assert _toy(holds=lambda x: x < 0).passed is False  # rejects the correction
    r = _toy()
    assert (r.equation, r.printed, r.verification, r.verified) == ("(1)", "p", "v", True)
    with pytest.raises(ValueError, match="check must be"):
        _toy().__class__("(1)", "p", "c", "visual", bool, 0, 1)
    with pytest.raises(ValueError, match="level must be"):
        _toy(level="figure")


# --- numeric helpers ------------------------------------------------------------------------


def test_printed_follower_reference_on_a_circle():
    """Leader on a circle: eqs. (10)-(12) against the analytic derivatives of eq. (10)."""
    R, w, dist, phi = 2.0, 0.3, 0.7, 0.4
    t = np.linspace(0.0, 10.0, 41)
    th = w * t + np.pi / 2  # heading of a counter-clockwise circle
    lead = np.stack(
        [
            np.stack([R * np.cos(w * t), -R * w * np.sin(w * t), -R * w**2 * np.cos(w * t)], -1),
            np.stack([R * np.sin(w * t), R * w * np.cos(w * t), -R * w**2 * np.sin(w * t)], -1),
        ],
        -2,
    )
    theta = np.stack([th, np.full_like(t, w), np.zeros_like(t)], -1)
    ref = er.printed_follower_reference(lead, theta, dist, phi)
    a = phi + th
    np.testing.assert_allclose(ref[:, :, 0], slot_position(lead[:, :, 0], th, np.array(dist), phi))
    np.testing.assert_allclose(ref[:, 0, 1], -R * w * np.sin(w * t) + dist * w * np.sin(a))
    np.testing.assert_allclose(ref[:, 1, 1], R * w * np.cos(w * t) - dist * w * np.cos(a))
    np.testing.assert_allclose(ref[:, 0, 2], -R * w**2 * np.cos(w * t) + dist * w**2 * np.cos(a))
    np.testing.assert_allclose(ref[:, 1, 2], -R * w**2 * np.sin(w * t) + dist * w**2 * np.sin(a))


def test_check_reference_derivatives_on_a_turning_plan():
    fm = paper.formation(heading0=0.0, headingf=0.0)
    out = er.check_reference_derivatives(fm, np.arange(0.0, 15.0 + 1e-9, 0.01), robot=2)
    assert max(out["printed_vs_jets"]) < 1e-12
    assert max(out["fd_vs_jets"]) < 1e-5
    assert out["max_heading_rate"] > 0.05  # the plan really turns
    assert 0.5 < out["fraction_used"] < 1.0
    with pytest.raises(ValueError, match="follower"):
        er.check_reference_derivatives(fm, np.linspace(0, 15, 11), robot=0)


def _exact_response(g: Gains, e0: float, de0: float, n: int, h: float) -> np.ndarray:
    """e(k h) of e'' + rho1 e' + rho0 e = 0, propagated exactly by expm(A h)."""
    step = expm(np.array([[0.0, 1.0], [-g.rho0, -g.rho1]]) * h)
    x = np.empty((n, 2))
    x[0] = e0, de0
    for k in range(1, n):
        x[k] = step @ x[k - 1]
    return x[:, 0]


def _synthetic_run(gains: FlatGains, n: int = 2001, h: float = 0.005):
    t = h * np.arange(n)
    e = np.stack(
        [_exact_response(gains.x, 0.3, -0.1, n, h), _exact_response(gains.y, -0.2, 0.4, n, h)], -1
    )
    guarded = np.zeros((n, 1), dtype=bool)
    guarded[:10] = True
    return SimpleNamespace(
        t=t, error=e[:, None, :], guarded=guarded, clipped=np.zeros((n, 1), dtype=bool)
    )


def test_error_dynamics_residual_detects_the_right_gains():
    g = FlatGains.from_pairs((2.0, 1.0), (9.0, 6.0))
    run = _synthetic_run(g)
    res, scale = er.error_dynamics_residual(run, 0, g)
    assert scale > 0.1 and res < 1e-4 * scale
    wrong = FlatGains.from_pairs((3.0, 2.0), (8.0, 5.0))
    res_w, scale_w = er.error_dynamics_residual(run, 0, wrong)
    assert res_w > 1e-2 * scale_w
    run.guarded[:] = True
    with pytest.raises(ValueError, match="no sample"):
        er.error_dynamics_residual(run, 0, g)


def test_settling_time_of_a_double_pole():
    # (1 + 3 t) exp(-3 t) = 0.02 at t = 1.944 s
    assert er.settling_time(Gains(9.0, 6.0)) == pytest.approx(1.944, abs=0.02)
    assert er.settling_time(Gains(2.0, 1.0)) > 7.0


# --- the records ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def records():
    pytest.importorskip("sympy")
    return er.errata(), er.checked_correct()


ERRATA = {
    "E1": "(6), (7)",
    "E2": "(4) expanded",
    "E3": "(5), (6) state list",
    "E4": "(9) bearing",
    "E5": "(9), (10) heading",
    "E6": "(31) follower 2 heading",
    "E8": "(21) theta",
    "E9": "(22) F2''",
    "E11": "Table 1 theta",
    "E12": "Table 2 follower1 initial",
    "E14": "Table 2 follower2 final",
    "E15": "(32)",
    "E16": "(33), (34)",
    "E17": "Sect. 3C, error of [1]",
    "E19": "(20), (21) and Table 1: v = 0",
    "E21": "Sect. 3C: 'asymptotically stable for all disturbances'",
}


def test_errata_list(records):
    errs, oks = records
    assert [(r.id, r.where) for r in errs] == list(ERRATA.items())
    for r in errs:
        assert isinstance(r, er.Erratum)
        assert r.paper and r.correct and r.evidence
        assert r.check in ("symbolic", "numeric")
        assert r.level in ("equation", "table", "text", "omission")
        assert r.passed is True, r.where
    assert {r.level for r in errs} == {"equation", "table", "text", "omission"}
    for r in oks:
        assert isinstance(r, er.Check) and r.verified is True, r.equation
    names = [r.equation for r in oks]
    assert "Table 2 follower2 initial" in names
    # (20) and (11)-(12) are printed right: they are checks, not errata
    assert "(20)" in names and "(11), (12)" in names
    # the withdrawn E7 and E10 are checks now
    assert "(9) distance" in names and "(23) powers" in names


def test_ids_are_never_reused():
    ids = set(er.IDS.values())
    gone = {w["id"] for w in er.withdrawn()}
    assert gone == {"E7", "E10", "E13", "E18", "E20"}
    assert not ids & gone
    assert ids | gone == {f"E{n}" for n in range(1, 22)}  # E1..E21, every number once
    for w in er.withdrawn():
        assert w["status"] in {"correct", *paper.STATUSES} and w["reason"] and w["now"]
        assert w["where"] not in er.IDS


def test_errata_json(records):
    doc = json.loads(json.dumps([r.to_json() for r in records[0]]))
    assert [e["id"] for e in doc] == list(ERRATA)
    for e in doc:
        assert set(e) == {
            "id",
            "where",
            "paper",
            "correct",
            "check",
            "passed",
            "evidence",
            "level",
            "equations",
        }
        assert e["passed"] is True


def _by(records, where):
    return next(r for r in records[0] if r.where == where)


def _candidates(records, rid):
    """(wrong, right) forms for erratum ``rid``: plausible misreadings the check must reject
    besides the printed form, and two equivalent correct forms it must accept."""
    import sympy as sp

    from flatlab import derivations as der

    r = _by(records, ERRATA[rid])
    if rid == "E1":
        s = der.lagrange_dalembert_dynamics().symbols
        m, inertia, rr, b, d = s["m"], s["I"], s["r"], s["b"], s["d"]
        v, w, tr, tl = s["v"], s["omega"], s["tau_r"], s["tau_l"]
        vdot = d * w**2 + (tr + tl) / (rr * m)
        wdot = (b * (tr - tl) / rr - m * d * v * w) / (inertia + m * d**2)
        wrong = [
            (vdot, -wdot),  # only v' fixed
            (vdot, (b * (tr - tl) / rr - m * d * v * w) / inertia),  # parallel-axis term lost
            (-d * w**2 + (tr + tl) / (rr * m), wdot),  # centripetal sign
        ]
        right = [
            (vdot, wdot),
            (
                (rr * m * d * w**2 + tr + tl) / (rr * m),
                (b * (tr - tl) - rr * m * d * v * w) / (rr * (inertia + m * d**2)),
            ),
        ]
    elif rid == "E2":
        terms, lam = r.correct_form
        printed_terms, printed_lam = r.paper_form
        wrong = [(terms, printed_lam), (printed_terms, lam), ((terms[0],), lam)]
        right = [r.correct_form, ((terms[0] + terms[1],), lam)]
    elif rid == "E3":
        c = r.correct_form
        x1, x2, x3, x4, x5 = list(c)
        F1, F2 = sp.symbols("F_1 F_2", real=True)
        wrong = [
            {**c, x1: c[x2], x2: c[x1]},  # x and y swapped
            {**c, x1: c[x3], x3: c[x1]},  # x and theta swapped
            {**c, x4: c[x5], x5: c[x4]},  # v and omega swapped
        ]
        right = [c, {**c, x1: F1, x2: F2}]  # eq. (17): F1 = x, F2 = y
    elif rid == "E4":
        g = der.formation_geometry().symbols
        xj, yj, xi, yi, th = g["x_j"], g["y_j"], g["x_i"], g["y_i"], g["theta"]
        wrong = [
            sp.atan2(yi - yj, xi - xj) - th,  # arguments reversed: off by pi
            sp.atan2(yj - yi, xj - xi) + th,  # heading added
            sp.pi - sp.atan2(yj - yi, xj - xi) - th,
        ]
        right = [
            sp.atan2(yj - yi, xj - xi) - th,
            sp.pi + sp.atan2(yi - yj, xi - xj) - th + 2 * sp.pi,
        ]
    elif rid == "E5":
        th_i, th_j, th_1 = sp.symbols("theta_i theta_j theta_i1", real=True)
        wrong = [(th_i, th_j), (th_j, th_1), (th_j, sp.Integer(0))]
        right = [(th_j, th_j), (th_i, th_i)]
    elif rid == "E6":
        th_j, th_1, th_2 = sp.symbols("theta_j theta_i1 theta_i2", real=True)
        wrong = [sp.Integer(0), -th_j, th_1 + th_2]
        right = [th_j, th_2]
    elif rid == "E8":
        wrong = [
            lambda d1, d2: np.arctan(d2 / d1),  # quadrant lost for F1' < 0
            lambda d1, d2: np.arctan2(d1, d2),  # arguments swapped
            lambda d1, d2: np.arccos(d1 / np.hypot(d1, d2)),  # sign of theta lost
        ]
        right = [
            lambda d1, d2: np.arctan2(d2, d1),
            lambda d1, d2: 2.0 * np.arctan(d2 / (np.hypot(d1, d2) + d1)),  # half-angle form
        ]
    elif rid == "E9":
        s = der.flat_maps().symbols
        th, v, ub, w = s["theta"], s["v"], s["ubar"], s["omega"]
        wrong = [
            ub * sp.cos(th) - v * w * sp.sin(th),  # F1'' written for F2''
            ub * sp.sin(th) + w * sp.cos(th),  # v dropped
            ub * sp.sin(th) - v * w * sp.sin(th),
        ]
        right = [ub * sp.sin(th) + v * w * sp.cos(th), sp.cos(th) * (ub * sp.tan(th) + v * w)]
    elif rid == "E11":
        h = math.atan2(0.5, 1.5)
        wrong = [(0.0, h), (math.atan2(1.5, 0.5),) * 2, (h, h + math.pi)]
        right = [(h, h), (h + 2 * math.pi, h - 2 * math.pi)]
    elif rid in ("E12", "E14"):
        name = "follower1" if rid == "E12" else "follower2"
        spec = paper.TABLE2[name].value
        lead = np.array(paper.LEADER_START.value if rid == "E12" else paper.LEADER_GOAL.value)

        def slot(heading, sign=1.0, bearing=spec["bearing"]):
            a = bearing + heading
            return lead - sign * spec["distance"] * np.array([math.cos(a), math.sin(a)])

        wrong = [slot(0.0, sign=-1.0), slot(0.0, bearing=-spec["bearing"]), slot(0.6)]
        right = [slot(0.0), slot(paper.path_heading())]
    elif rid == "E15":
        wrong = [lambda ref, a: a - ref, lambda ref, a: 0.0 * ref, lambda ref, a: ref - ref]
        right = [lambda ref, a: ref - a, lambda ref, a: -(a - ref)]
    elif rid == "E16":
        f = er._eq33_34_forms()
        wrong = [
            f["reference_vs_leader"],
            f["leader_feedforward"],
            (f["correct"][0], f["correct"][0]),
        ]
        right = [f["correct"], f["correct_eq12"]]
    elif rid == "E17":
        e, F_d = sp.symbols("e_s F_L^d", real=True)
        wrong = [e - F_d, F_d, 2 * F_d - e]
        right = [F_d - e, -(e - F_d)]
    elif rid == "E19":
        t = np.linspace(0.0, 15.0, 1501)
        wrong = [t[:-1], t[1:], np.array([7.5, 15.0])]  # from t = 0; up to t = 15 s; the goal
        right = [t[1:-1], np.arange(1, 1500) * 0.01]
    elif rid == "E21":
        w, r0, r1 = sp.symbols("w rho_0 rho_1", positive=True)
        wrong = [w / r0, -w / r1, -w]  # sign; the damping gain; no gain
        right = [-w / r0, -w * r1 / (r0 * r1)]
    else:  # pragma: no cover
        raise KeyError(rid)
    return r, wrong, right


@pytest.mark.parametrize("rid", list(ERRATA))
def test_each_check_rejects_the_printed_form_and_misreadings_and_accepts_correct_ones(records, rid):
    r, wrong, right = _candidates(records, rid)
    assert r.holds(r.paper_form) is False
    assert r.holds(r.correct_form) is True
    assert len(wrong) >= 2 and len(right) >= 2
    for k, form in enumerate(wrong):
        assert r.holds(form) is False, (rid, "wrong", k)
    for k, form in enumerate(right):
        assert r.holds(form) is True, (rid, "right", k)


def test_heading_record_states_both_readings(records):
    r = _by(records, "(9), (10) heading")
    assert "bearing_frame='leader'" in r.correct and "bearing_frame='follower'" in r.correct
    assert "theta_i = theta_j" in r.evidence
    assert "converge" not in r.evidence  # evidence about the paper, not a simulation outcome


def test_quintic_powers_hold_only_for_the_quintic_of_eq24():
    assert paper.quintic_powers_hold((1, 2, 3, 4, 5)) and paper.quintic_powers_hold(range(6))
    for wrong in [(0, 1, 2, 3, 4, 6), (0, 1, 2, 5, 6, 7), (0, 1, 2, 3, 4), (1, 2, 3, 4, 5, 6)]:
        assert not paper.quintic_powers_hold(wrong), wrong


def test_plan_speed_is_the_quintics():
    traj = paper.leader_trajectory()
    t = np.linspace(0.0, 15.0, 151)
    state, _ = traj.state(t)
    np.testing.assert_allclose(er._plan_speed(t), state[:, 3], atol=1e-12)
    assert er._plan_speed(np.array([0.0, 15.0])).tolist() == [0.0, 0.0]


def test_disturbance_record_matches_python_control(records):
    import control as ct

    for robot in paper.GAINS:
        for g in (paper.gains(robot).x, paper.gains(robot).y):
            assert float(np.real(ct.dcgain(g.error_system()))) == pytest.approx(-1.0 / g.rho0)


def test_table1_theta_erratum_states_the_path_heading(records):
    rec = _by(records, "Table 1 theta")
    assert f"{math.atan2(0.5, 1.5):.4f}" in rec.correct
    assert rec.level == "table"


def test_table2_records_agree_with_the_consistency_check(records):
    errs, _ = records
    cons = paper.table2_consistency()
    wrong_distance = {(r["robot"], r["end"]) for r in cons if not r["distance_consistent"]}
    flagged = {tuple(r.where.split()[2:4]) for r in errs if r.where.startswith("Table 2")}
    assert flagged == wrong_distance == {("follower1", "initial"), ("follower2", "final")}
    # follower 1's final row fits a heading of its own (0.100 rad): no erratum
    (f1,) = {
        r["implied_heading"] for r in cons if r["robot"] == "follower1" and r["end"] == "final"
    }
    assert f1 == pytest.approx(0.1001, abs=1e-4)


def test_table2_tolerances_come_from_the_printed_digits():
    tol = paper.table2_tolerances("follower1")
    # positions to 0.01 m: half-diagonal 0.005 sqrt(2); distance 0.52 to 0.01 m
    assert tol["position"] == pytest.approx(0.005 * math.sqrt(2))
    assert tol["distance"] == pytest.approx(0.005 * math.sqrt(2) + 0.005)
    assert paper.table2_tolerances("follower2")["distance"] == pytest.approx(
        0.005 * math.sqrt(2) + 0.0005
    )


def test_coverage_of_every_equation(records):
    rows = er.coverage()
    assert [r["equation"] for r in rows] == [f"({n})" for n in range(1, 36)]
    status = {r["equation"]: r["status"] for r in rows}
    assert "not checked" not in status.values()
    assert status["(6)"] == "erratum" and status["(32)"] == "erratum"
    assert status["(35)"] == "correct" and status["(23)"] == "correct"
    assert status["(30)"] == "correct" and status["(31)"] == "erratum"  # E6 is about (31) only
    assert status["(20)"] == "erratum in part"  # right as printed, but v = 0 is left out
    assert status["(21)"] == "erratum in part" and status["(22)"] == "erratum in part"


def test_table_of_errata_renders(records):
    errs, _ = records
    md = er.markdown_table(er.table(errs), ["id", "where", "paper", "correct", "check", "passed"])
    assert md.count("\n") == len(errs) + 1
    assert "| E15 | (32) |" in md


# --- the typeset forms ----------------------------------------------------------------------


def _math(text):
    """The ``$...$`` pieces of a typeset cell (the odd-numbered parts between dollars)."""
    assert text.count("$") % 2 == 0, text
    return text.split("$")[1::2]


def _outside_math_words(text):
    return set(re.findall(r"[A-Za-z]+", text))


def _ascii_for_comparison(text):
    """The ASCII text with its two spellings the typeset form writes differently: ``->``, ``x``."""
    text = text.replace("->", r"\to")
    return re.sub(r"(?<=\w) x (?=\w)", r" \\times ", text)


def _forms(r):
    return (("paper", r.paper, r.paper_tex), ("correct", r.correct, r.correct_tex))


def test_every_erratum_has_both_typeset_forms(records):
    errs, _ = records
    rows = er.table(errs, tex=True)
    assert [row["id"] for row in rows] == list(ERRATA)  # every id of the table, none left out
    for r, row in zip(errs, rows, strict=True):
        assert r.paper_tex and r.correct_tex, r.id
        assert (row["paper"], row["correct"]) == (r.paper_tex, r.correct_tex)
        # the JSON (flatlab paper --json) keeps the ASCII text
        assert (r.to_json()["paper"], r.to_json()["correct"]) == (r.paper, r.correct)
        assert "$" not in r.paper + r.correct
    assert set(er.TEX) <= set(ERRATA)
    # the fixed-text records take theirs from TEX; the three with computed numbers make their own
    assert set(ERRATA) - set(er.TEX) == {"E12", "E14", "E19"}
    for rid, (p, c) in er.TEX.items():
        r = next(x for x in errs if x.id == rid)
        assert (r.paper_tex, r.correct_tex) == (p, c)


def test_typeset_forms_parse_as_mathtext(records):
    from matplotlib.mathtext import MathTextParser

    parser = MathTextParser("path")
    errs, _ = records
    pieces = 0
    for r in errs:
        for name, _, tex in _forms(r):
            for piece in _math(tex):
                assert piece.strip(), (r.id, name)
                assert piece.count("{") == piece.count("}"), (r.id, name, piece)
                depth = 0
                for ch in piece:
                    depth += {"{": 1, "}": -1}.get(ch, 0)
                    assert depth >= 0, (r.id, name, piece)
                assert piece.count(r"\left") == piece.count(r"\right"), (r.id, name, piece)
                parser.parse(f"${piece}$")  # raises ValueError on what mathtext cannot typeset
                pieces += 1
    assert pieces > 60


def test_typeset_forms_are_safe_in_a_markdown_table(records):
    errs, _ = records
    for r in errs:
        for name, _, tex in _forms(r):
            assert "|" not in tex, (r.id, name)  # would end the cell (escaped, \| is a norm in TeX)
            assert "\n" not in tex and "\\\\" not in tex, (r.id, name)
            assert "$$" not in tex, (r.id, name)  # inline maths only
            for piece in _math(tex):
                assert piece == piece.strip(), (r.id, name, piece)  # "$ x$" is not maths
    md = er.markdown_table(er.table(errs, tex=True), ["id", "where", "paper", "correct"])
    lines = md.splitlines()
    assert len(lines) == len(errs) + 2
    for line, r in zip(lines[2:], errs, strict=True):
        # the only unescaped pipes are the 5 column borders
        assert len(re.findall(r"(?<!\\)\|", line)) == 5, r.id
        assert line.startswith(f"| {r.id} |")
        assert r.correct_tex in line


def test_typeset_forms_say_what_the_ascii_says(records):
    """Symbol by symbol: the same numbers in order, the same signs, the same words, derivatives."""
    errs, _ = records
    for r in errs:
        for name, ascii_, tex in _forms(r):
            a = _ascii_for_comparison(ascii_)
            numbers = r"\d+(?:\.\d+)?"
            assert re.findall(numbers, a) == re.findall(numbers, tex), (r.id, name)
            for sign in "+-=/<>":
                assert a.count(sign) == tex.count(sign), (r.id, name, sign)
            assert _outside_math_words(a) <= _outside_math_words(tex), (r.id, name)
            # a time derivative keeps its order: x'' is \ddot x, x' is \dot x
            second = ascii_.count("''")
            first = len(re.findall(r"\b(?:v|omega|q|F1|F2|e|e_s)'(?!')", ascii_))
            assert tex.count(r"\ddot") == second, (r.id, name)
            assert tex.count(r"\dot") == first, (r.id, name)  # (\ddot is not counted)


def test_typeset_e1_keeps_the_torque_signs(records):
    e1 = next(r for r in records[0] if r.id == "E1")
    assert "- (tau_r + tau_l)/(R m_o)" in e1.paper and "+ (tau_r + tau_l)/(r m)" in e1.correct
    assert r"$\dot v = d\omega^2 - (\tau_r + \tau_l)/(R m_o)$" in e1.paper_tex
    assert r"$\dot v = d\omega^2 + (\tau_r + \tau_l)/(r m)$" in e1.correct_tex
    # omega': the printed minus before (b/R)(tau_r - tau_l), the corrected plus before b(...)/r
    assert r"(-d m_o v\omega - (b/R)(\tau_r - \tau_l))/(d^2 m_o + I_o)" in e1.paper_tex
    assert r"(b(\tau_r - \tau_l)/r - m d v\omega)/(I + m d^2)" in e1.correct_tex
    e9 = next(r for r in records[0] if r.id == "E9")
    assert e9.paper_tex.endswith(r"- v\omega\cos\theta$") and "- v omega" in e9.paper
    assert e9.correct_tex.endswith(r"+ v\omega\cos\theta$") and "+ v omega" in e9.correct


def test_table_tex_falls_back_to_ascii():
    rows = er.table([_toy()], tex=True)
    assert (rows[0]["paper"], rows[0]["correct"]) == ("p", "c")
    rows = er.table([_toy(paper_tex="$p$", correct_tex="$c$")], tex=True)
    assert (rows[0]["paper"], rows[0]["correct"]) == ("$p$", "$c$")
    assert er.table([_toy(paper_tex="$p$")])[0]["paper"] == "p"  # default: the ASCII text


@pytest.mark.parametrize("pair", [(2.0, 1.0), (9.0, 6.0), (8.0, 5.0), (1.0, 3.0)])
def test_settling_time_matches_the_numeric_response(pair):
    g = Gains(*pair)
    ts = er.settling_time(g)
    h = 1e-3
    e = np.abs(_exact_response(g, 1.0, 0.0, int((ts + 5.0) / h), h))
    t = h * np.arange(len(e))
    assert e[t >= ts + 1e-3].max() <= 0.02 + 1e-6
    assert e[(t > ts - 0.05) & (t < ts)].max() > 0.02 - 1e-3
