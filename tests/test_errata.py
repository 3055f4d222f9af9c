"""The paper's errata and checked equations as records (flatlab.errata)."""

from __future__ import annotations

import json
import math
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


ERRATA = [
    "(6), (7)",
    "(4) expanded",
    "(5), (6) state list",
    "(9) bearing",
    "(9), (10) heading",
    "(31) follower 2 heading",
    "(9) distance symbol",
    "(21) theta",
    "(22) F2''",
    "(23) and its text",
    "Table 1 theta",
    "Table 2 follower1 initial",
    "Table 2 follower1 final",
    "Table 2 follower2 final",
    "(32)",
    "(33), (34)",
    "Sect. 3C, error of [1]",
    "Sect. 4A text on Fig. 4",
    "(20), (21) and Table 1: v = 0",
    "Sect. 4A on Fig. 3: the open-loop drift",
]


def test_errata_list(records):
    errs, oks = records
    assert [r.where for r in errs] == ERRATA
    assert len(errs) >= 14
    for r in errs:
        assert isinstance(r, er.Erratum)
        assert r.paper and r.correct and r.evidence
        assert r.check in ("symbolic", "numeric")
        assert r.level in ("equation", "table", "text", "omission")
        assert r.passed is True, r.where
    assert {r.level for r in errs} == {"equation", "table", "text", "omission"}
    for r in oks:
        assert isinstance(r, er.Check) and r.verified is True, r.equation
    assert "Table 2 follower2 initial" in [r.equation for r in oks]
    # (20) and (11)-(12) are printed right: they are checks, not errata
    assert "(20)" in [r.equation for r in oks] and "(11), (12)" in [r.equation for r in oks]


@pytest.mark.parametrize("where", ERRATA)
def test_each_check_fails_on_the_printed_form_and_passes_on_the_correct_one(records, where):
    (r,) = [e for e in records[0] if e.where == where]
    assert r.holds(r.paper_form) is False
    assert r.holds(r.correct_form) is True


def test_errata_json(records):
    doc = json.loads(json.dumps([r.to_json() for r in records[0]]))
    assert len(doc) == len(ERRATA)
    for e in doc:
        assert set(e) == {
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


def test_heading_record_accepts_both_consistent_readings(records):
    """(9)/(10): theta_j in both (flatlab's default) or theta_i in both are right."""
    import sympy as sp

    r = _by(records, "(9), (10) heading")
    th_i, th_j = sp.symbols("theta_i theta_j", real=True)
    assert r.paper_form == (th_j, th_i)
    assert r.holds((th_j, th_j)) and r.holds((th_i, th_i))
    assert not r.holds((th_i, th_j))
    assert "bearing_frame='leader'" in r.correct and "bearing_frame='follower'" in r.correct
    assert "theta_i = theta_j" in r.evidence
    assert "converge" not in r.evidence  # evidence about the paper, not a simulation outcome
    eq31 = _by(records, "(31) follower 2 heading")
    assert eq31.holds(sp.Symbol("theta_i2", real=True))  # follower 2's own heading
    assert eq31.holds(sp.Symbol("theta_j", real=True))
    assert not eq31.holds(sp.Symbol("theta_i1", real=True))


def test_bearing_and_state_records_reject_other_wrong_forms(records):
    import sympy as sp

    from flatlab import derivations

    g = derivations.formation_geometry().symbols
    r = _by(records, "(9) bearing")
    # the sign of atan2's arguments matters: atan2(y_i - y_j, x_i - x_j) - theta is off by pi
    assert not r.holds(sp.atan2(g["y_i"] - g["y_j"], g["x_i"] - g["x_j"]) - g["theta"])
    st = _by(records, "(5), (6) state list")
    swapped = dict(st.correct_form)
    x1, x2 = list(st.correct_form)[:2]
    swapped[x1], swapped[x2] = st.correct_form[x2], st.correct_form[x1]
    assert not st.holds(swapped)


def test_numeric_records_reject_other_wrong_forms(records):
    theta = _by(records, "(21) theta")
    assert not theta.holds(lambda d1, d2: np.arctan(d2 / d1))  # quadrant lost for F1' < 0
    e32 = _by(records, "(32)")
    assert not e32.holds(lambda ref, actual: actual - ref)  # wrong sign: diverges
    assert not e32.holds(lambda ref, actual: 0.0 * ref)
    assert e32.holds(lambda ref, actual: ref - actual)
    k = _by(records, "(23) and its text")
    assert not k.holds((0, 1, 2, 3, 4))  # a quartic cannot meet six conditions
    assert not k.holds((0, 1, 2, 3, 4, 5, 6))  # a septic is not fixed by them
    zero = _by(records, "Sect. 4A text on Fig. 4")
    assert not zero.holds(1.9)  # the y axis' settling time is not the answer
    assert zero.correct_form > 7.0
    v0 = _by(records, "(20), (21) and Table 1: v = 0")
    assert not v0.holds(v0.correct_form[:1].tolist() + [0.0])  # one sample at rest is enough
    assert v0.holds(v0.correct_form[len(v0.correct_form) // 2 :][:10])
    cause = _by(records, "Sect. 4A on Fig. 3: the open-loop drift")
    for member in (
        paper.fit_open_loop_at(paper.path_heading()),
        paper.fit_open_loop_at(0.0, axle_length=0.2),
    ):  # other family members
        assert cause.holds((member.initial_heading, member.wheel_scale, member.axle_length))
    assert not cause.holds((0.0, (1.0, 1.0), 0.15))


def test_table1_theta_erratum_states_the_path_heading(records):
    rec = _by(records, "Table 1 theta")
    assert f"{math.atan2(0.5, 1.5):.4f}" in rec.correct
    assert rec.level == "table"
    assert not rec.holds((0.0, 0.3218))


def test_table2_records_agree_with_the_consistency_check(records):
    errs, _ = records
    bad = {(r["robot"], r["end"]) for r in paper.table2_consistency()}
    good = {(r["robot"], r["end"]) for r in paper.table2_consistency() if r["consistent"]}
    flagged = {tuple(r.where.split()[2:4]) for r in errs if r.where.startswith("Table 2")}
    assert flagged == bad - good


def test_about_zero_seconds_reports_three_significant_digits(records):
    rec = _by(records, "Sect. 4A text on Fig. 4")
    run = er._paper_run("leader")
    lead_max_mm = 1e3 * float(run.max_error[0])
    assert f"below {lead_max_mm:.3g} mm" in rec.correct
    assert lead_max_mm > 0.5 and "below 0.5 mm" not in rec.correct


def test_coverage_of_every_equation(records):
    rows = er.coverage()
    assert [r["equation"] for r in rows] == [f"({n})" for n in range(1, 36)]
    status = {r["equation"]: r["status"] for r in rows}
    assert "not checked" not in status.values()
    assert status["(6)"] == "erratum" and status["(32)"] == "erratum"
    assert status["(35)"] == "correct"
    assert status["(20)"] == "erratum in part"  # right as printed, but v = 0 is left out
    assert status["(21)"] == "erratum in part" and status["(22)"] == "erratum in part"


def test_table_of_errata_renders(records):
    errs, _ = records
    md = er.markdown_table(er.table(errs), ["where", "paper", "correct", "check", "passed"])
    assert md.count("\n") == len(errs) + 1
    assert "| (32) |" in md


@pytest.mark.parametrize("pair", [(2.0, 1.0), (9.0, 6.0), (8.0, 5.0), (1.0, 3.0)])
def test_settling_time_matches_the_numeric_response(pair):
    g = Gains(*pair)
    ts = er.settling_time(g)
    h = 1e-3
    e = np.abs(_exact_response(g, 1.0, 0.0, int((ts + 5.0) / h), h))
    t = h * np.arange(len(e))
    assert e[t >= ts + 1e-3].max() <= 0.02 + 1e-6
    assert e[(t > ts - 0.05) & (t < ts)].max() > 0.02 - 1e-3
