"""The paper's errata and checked equations as records (flatlab.errata)."""

from __future__ import annotations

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


def test_table_rows_of_records():
    e = er.Erratum("(1)", "p", "c", "v", True, (1,))
    c = er.Check("(2)", "s", "v", False, (2,))
    rows = er.table([e, c])
    assert rows[0] == {"equation": "(1)", "printed": "p", "correct": "c", "verification": "v",
                       "verified": True}
    assert rows[1] == {"equation": "(2)", "statement": "s", "verification": "v",
                       "verified": False}
    with pytest.raises(TypeError, match="Erratum or Check"):
        er.table([{"equation": "(3)"}])


# --- numeric helpers ------------------------------------------------------------------------


def test_printed_follower_reference_on_a_circle():
    """Leader on a circle: eqs. (10)-(12) against the analytic derivatives of eq. (10)."""
    R, w, dist, phi = 2.0, 0.3, 0.7, 0.4
    t = np.linspace(0.0, 10.0, 41)
    th = w * t + np.pi / 2  # heading of a counter-clockwise circle
    lead = np.stack([
        np.stack([R * np.cos(w * t), -R * w * np.sin(w * t), -R * w**2 * np.cos(w * t)], -1),
        np.stack([R * np.sin(w * t), R * w * np.cos(w * t), -R * w**2 * np.sin(w * t)], -1),
    ], -2)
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
    e = np.stack([_exact_response(gains.x, 0.3, -0.1, n, h),
                  _exact_response(gains.y, -0.2, 0.4, n, h)], -1)
    guarded = np.zeros((n, 1), dtype=bool)
    guarded[:10] = True
    return SimpleNamespace(t=t, error=e[:, None, :], guarded=guarded,
                           clipped=np.zeros((n, 1), dtype=bool))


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


def test_every_record_is_verified(records):
    errs, oks = records
    assert errs and oks
    for r in errs:
        assert isinstance(r, er.Erratum) and r.verified is True, r.equation
        assert r.printed and r.correct and r.verification
        assert r.level in ("equation", "table", "text")
    for r in oks:
        assert isinstance(r, er.Check) and r.verified is True, r.equation


def test_errata_cover_the_known_findings(records):
    errs, oks = records
    names = [r.equation for r in errs]
    for expected in ("(6), (7)", "(4) expanded", "(5), (6) state list", "(21) theta",
                     "(22) F2''", "(9) bearing", "(9), (10) heading", "(23) and its text",
                     "Table 1 theta", "(9) distance symbol", "(30), (31)", "(32)",
                     "(33), (34)", "Sect. 4A text on Fig. 4"):
        assert expected in names
    table2 = [n for n in names if n.startswith("Table 2")]
    assert sorted(table2) == ["Table 2 follower1 final", "Table 2 follower1 initial",
                              "Table 2 follower2 final"]
    assert "Table 2 follower2 initial" in [r.equation for r in oks]
    # (20) and (11)-(12) are printed right: they are checks, not errata
    assert "(20)" in [r.equation for r in oks] and "(20)" not in names


def test_table1_theta_erratum_states_the_path_heading(records):
    errs, _ = records
    rec = next(r for r in errs if r.equation == "Table 1 theta")
    assert f"{math.atan2(0.5, 1.5):.4f}" in rec.correct
    assert rec.level == "table"


def test_table2_records_agree_with_the_consistency_check(records):
    errs, _ = records
    bad = {(r["robot"], r["end"]) for r in paper.table2_consistency()}
    good = {(r["robot"], r["end"]) for r in paper.table2_consistency() if r["consistent"]}
    flagged = {tuple(r.equation.split()[2:4]) for r in errs if r.equation.startswith("Table 2")}
    assert flagged == bad - good


def test_coverage_of_every_equation(records):
    rows = er.coverage()
    assert [r["equation"] for r in rows] == [f"({n})" for n in range(1, 36)]
    status = {r["equation"]: r["status"] for r in rows}
    assert "not checked" not in status.values()
    assert status["(6)"] == "erratum" and status["(32)"] == "erratum"
    assert status["(20)"] == "correct" and status["(35)"] == "correct"
    assert status["(21)"] == "erratum in part" and status["(22)"] == "erratum in part"


def test_table_of_errata_renders(records):
    errs, _ = records
    md = er.markdown_table(er.table(errs), ["equation", "printed", "correct", "verified"])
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


def test_follower_frame_failure_does_not_depend_on_the_step():
    """The (30)-(31) record runs the follower frame at the default step; 0.01 s agrees."""
    from dataclasses import replace

    from flatlab import simulate_formation
    from flatlab.tracking import ControllerConfig

    fm = replace(paper.formation(bearing_frame="follower"), follower_frame_law="frozen")
    cfg = ControllerConfig(keep_direction=False)
    runs = [simulate_formation(fm, initial=paper.table2_initial_poses(), dt=dt, config=cfg)
            for dt in (None, 0.01)]
    assert runs[0].t[1] - runs[0].t[0] < 0.01
    assert min(r.final_error[1] for r in runs) > 0.1
    assert abs(runs[0].final_error[1] - runs[1].final_error[1]) < 0.01
