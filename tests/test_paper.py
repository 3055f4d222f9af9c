"""The paper's scenario as data (with sources), consistency checks and the reproduction table."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flatlab import paper
from flatlab.formation import Formation

TABLE_KEYS = {"quantity", "paper", "flatlab", "status", "note", "assumptions"}


@pytest.fixture(scope="module")
def table():
    return paper.reproduction_table()


def _row(table, start):
    rows = [r for r in table if r["quantity"].startswith(start)]
    assert rows, f"no row starting with {start!r}"
    return rows


# --- data and sources -------------------------------------------------------------------------


def _all_reported():
    items = [paper.DURATION, paper.LEADER_START, paper.LEADER_GOAL, paper.OPEN_LOOP_END]
    items += list(paper.TABLE1.values()) + list(paper.EQ24.values())
    items += list(paper.GAINS.values()) + list(paper.TABLE2.values())
    return items


def test_every_reported_value_carries_a_source():
    items = _all_reported()
    assert len(items) == 4 + 6 + 2 + 3 + 2
    for rep in items:
        assert isinstance(rep, paper.Reported)
        assert isinstance(rep.source, str) and len(rep.source.strip()) >= 5, rep
        assert isinstance(rep.unit, str)


@pytest.mark.parametrize(
    "rep, where",
    [
        (paper.TABLE1["x"], "Table 1"),
        (paper.EQ24["x"], "(24)"),
        (paper.EQ24["y"], "(24)"),
        (paper.GAINS["leader"], "4"),
        (paper.TABLE2["follower1"], "Table 2"),
        (paper.TABLE2["follower2"], "Table 2"),
        (paper.OPEN_LOOP_END, "Fig. 3"),
    ],
)
def test_sources_name_where_the_value_is_printed(rep, where):
    assert where in rep.source


def test_values_as_printed():
    assert paper.DURATION.value == 15.0
    assert paper.LEADER_START.value == (0.0, 0.0) and paper.LEADER_GOAL.value == (1.5, 0.5)
    assert paper.TABLE1["theta"].value == (0.0, 0.0)
    for k in ("v", "omega", "u_bar"):
        assert paper.TABLE1[k].value == (0.0, 0.0)
    assert paper.EQ24["x"].value == (0.00001185, -0.0004444, 0.004444)
    assert paper.EQ24["y"].value == (0.000003951, -0.0001481, 0.001481)
    assert paper.GAINS["leader"].value == {"x": (2.0, 1.0), "y": (9.0, 6.0)}
    assert paper.GAINS["follower1"].value == {"x": (3.0, 2.0), "y": (8.0, 5.0)}
    assert paper.GAINS["follower2"].value == {"x": (2.0, 1.0), "y": (9.0, 6.0)}
    f1, f2 = paper.TABLE2["follower1"].value, paper.TABLE2["follower2"].value
    assert (f1["initial"], f1["final"], f1["distance"], f1["bearing"]) == (
        (-0.49, -0.11),
        (1.0, 0.33),
        0.52,
        0.2276,
    )
    assert (f2["initial"], f2["final"], f2["distance"], f2["bearing"]) == (
        (-1.03, -0.22),
        (0.17, 0.5),
        1.054,
        0.2109,
    )
    assert paper.OPEN_LOOP_END.value == (0.78, 1.25)


# --- leader trajectory and formation ----------------------------------------------------------


@pytest.mark.parametrize("axis, row", [("x", 0), ("y", 1)])
def test_leader_trajectory_is_eq24_to_the_printed_digits(axis, row):
    c = paper.leader_trajectory().coefficients
    assert c.shape[1] == 6
    np.testing.assert_allclose(c[row, :3], 0.0, atol=1e-15)  # no t^0..t^2 terms
    for power, printed in zip((5, 4, 3), paper.EQ24[axis].value, strict=True):
        digits = len(repr(abs(printed)).split("e")[0].replace(".", "").lstrip("0"))
        assert float(f"{c[row, power]:.{digits}g}") == printed
        assert c[row, power] == pytest.approx(printed, rel=1e-3)


def test_leader_trajectory_meets_table1():
    tr = paper.leader_trajectory()
    s, u = tr.state(np.array([0.0, 15.0]))
    np.testing.assert_allclose(s[:, :2], [[0.0, 0.0], [1.5, 0.5]], atol=1e-12)
    np.testing.assert_allclose(s[:, 3], 0.0, atol=1e-12)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    np.testing.assert_allclose(s[:, 2], math.atan2(0.5, 1.5), atol=1e-12)  # not Table 1's 0


def test_leader_trajectory_with_headings_meets_table1_theta():
    tr = paper.leader_trajectory(heading0=0.0, headingf=0.0)
    assert tr.degree == 7
    s, _ = tr.state(np.array([0.0, 15.0]))
    np.testing.assert_allclose(s[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(s[:, :2], [[0.0, 0.0], [1.5, 0.5]], atol=1e-12)


def test_paper_formation_uses_table2_and_the_gains():
    fm = paper.formation()
    assert isinstance(fm, Formation)
    assert fm.names == ("leader", "follower1", "follower2")
    np.testing.assert_array_equal(fm.distances[1:], [0.52, 1.054])
    np.testing.assert_array_equal(fm.bearings[1:], [0.2276, 0.2109])
    np.testing.assert_array_equal(fm.rho0, [[2, 9], [3, 8], [2, 9]])
    np.testing.assert_array_equal(fm.rho1, [[1, 6], [2, 5], [1, 6]])
    assert list(fm.parent) == [-1, 0, 0]
    assert fm.bearing_frame == "leader" and fm.reference == "planned"
    other = paper.formation(bearing_frame="follower", reference="measured")
    assert other.bearing_frame == "follower" and other.reference == "measured"


def test_table2_initial_poses():
    p = paper.table2_initial_poses()
    np.testing.assert_array_equal(p, [[0, 0, 0], [-0.49, -0.11, 0], [-1.03, -0.22, 0]])
    np.testing.assert_array_equal(paper.table2_initial_poses(0.5)[:, 2], 0.5)


# --- Table 2 consistency ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def consistency():
    return {(r["robot"], r["end"], r["leader_heading"]): r for r in paper.table2_consistency()}


def test_table2_consistency_rows(consistency):
    assert len(consistency) == 8
    for robot in ("follower1", "follower2"):
        for end in ("initial", "final"):
            for label in ("Table 1 theta = 0", "quintic heading"):
                assert (robot, end, label) in consistency


def test_follower1_is_inconsistent_at_both_ends(consistency):
    for end in ("initial", "final"):
        for label in ("Table 1 theta = 0", "quintic heading"):
            assert consistency[("follower1", end, label)]["consistent"] is False


def test_follower2_final_row_is_inconsistent(consistency):
    for label in ("Table 1 theta = 0", "quintic heading"):
        row = consistency[("follower2", "final", label)]
        assert row["consistent"] is False
    # (0.17, 0.5) is 1.33 m straight behind the goal (1.5, 0.5), not 1.054 m at 0.2109 rad
    row = consistency[("follower2", "final", "Table 1 theta = 0")]
    assert row["implied_distance"] == pytest.approx(1.33)
    assert row["implied_bearing"] == pytest.approx(0.0, abs=1e-12)


def test_follower2_initial_row_is_consistent_under_theta_zero(consistency):
    row = consistency[("follower2", "initial", "Table 1 theta = 0")]
    assert row["consistent"] is True
    assert row["theta"] == 0.0
    assert row["implied_distance"] == pytest.approx(1.054, abs=0.01)
    assert row["implied_bearing"] == pytest.approx(0.2109, abs=0.01)
    np.testing.assert_allclose(row["slot_position"], (-1.03, -0.22), atol=0.01)
    quintic = consistency[("follower2", "initial", "quintic heading")]
    assert quintic["consistent"] is False
    assert quintic["theta"] == pytest.approx(math.atan2(0.5, 1.5))


def test_consistency_slot_positions_are_eq10(consistency):
    row = consistency[("follower1", "final", "quintic heading")]
    a = 0.2276 + row["theta"]
    expect = (1.5 - 0.52 * math.cos(a), 0.5 - 0.52 * math.sin(a))
    np.testing.assert_allclose(row["slot_position"], expect, atol=1e-4)


# --- open-loop fits -----------------------------------------------------------------------------


FIT_DT = 0.05  # the fitted parameters agree with dt = 0.01 to 1e-9; 5x cheaper
END = np.array(paper.OPEN_LOOP_END.value)


@pytest.fixture(scope="module")
def fits():
    return {m: paper.fit_open_loop(m, dt=FIT_DT) for m in ("heading+radius", "table1+differential")}


@pytest.fixture(scope="module")
def family():
    return paper.open_loop_family(dt=FIT_DT)


@pytest.mark.parametrize("model", ["heading+radius", "table1+differential"])
def test_fit_open_loop_reproduces_the_reported_end_point(fits, model):
    fit = fits[model]
    assert fit.model == model
    assert fit.residual < 1e-3
    assert math.hypot(fit.end_point[0] - 0.78, fit.end_point[1] - 1.25) < 1e-3
    assert len(fit.parameters) == 2


def test_fit_heading_radius_parameters(fits):
    fit = fits["heading+radius"]
    assert fit.parameters[0] == pytest.approx(0.691, abs=2e-3)
    assert fit.parameters[1] == pytest.approx(0.932, abs=2e-3)
    assert fit.initial_heading == pytest.approx(math.atan2(0.5, 1.5) + fit.parameters[0])
    assert fit.wheel_scale == (fit.parameters[1], fit.parameters[1])
    # equal radii drive a straight line: the start heading points at the end point
    assert fit.initial_heading == pytest.approx(math.atan2(1.25, 0.78), abs=1e-4)
    # the same start heading measured two ways: from the path (0.691) and from Table 1 (1.013)
    assert fit.heading_from_path == pytest.approx(0.6912, abs=2e-3)
    assert fit.heading_from_table1 == pytest.approx(1.0129, abs=2e-3)


def test_fit_table1_differential_parameters(fits):
    fit = fits["table1+differential"]
    assert fit.initial_heading == 0.0
    assert fit.wheel_scale == tuple(fit.parameters)
    assert fit.wheel_scale[0] > 1.0 > fit.wheel_scale[1]  # the right wheel is the bigger one


def test_fit_is_reproduced_by_the_open_loop_simulator(fits):
    from flatlab.simulate import simulate_open_loop

    for fit in fits.values():
        _, poses = simulate_open_loop(
            paper.leader_trajectory(),
            dt=FIT_DT,
            initial=[[0.0, 0.0, fit.initial_heading]],
            wheel_scale=[fit.wheel_scale],
        )
        np.testing.assert_allclose(poses[-1, 0, :2], fit.end_point, atol=1e-9)


def test_fit_open_loop_rejects_unknown_model_and_bad_heading():
    with pytest.raises(ValueError, match="heading\\+radius"):
        paper.fit_open_loop("radius-only")
    with pytest.raises(ValueError, match="initial_heading"):
        paper.fit_open_loop_at(float("nan"), dt=FIT_DT)
    with pytest.raises(ValueError, match="axle_length"):
        paper.fit_open_loop_at(0.2, axle_length=-0.1, dt=FIT_DT)


def test_family_members_all_reach_the_reported_end_point(family):
    from flatlab.params import RobotParams
    from flatlab.simulate import simulate_open_loop

    assert len(family) >= 4
    setups = {(round(f.initial_heading, 6), f.wheel_scale, f.axle_length) for f in family}
    assert len(setups) == len(family)  # distinct perturbations
    for fit in family:
        assert fit.residual < 1e-3
        # replay each member independently of the fit
        nominal = RobotParams(b=fit.axle_length)
        _, poses = simulate_open_loop(
            paper.leader_trajectory(),
            dt=FIT_DT,
            nominal=nominal,
            initial=[[0.0, 0.0, fit.initial_heading]],
            wheel_scale=[fit.wheel_scale],
        )
        assert np.hypot(*(poses[-1, 0, :2] - END)) < 1e-3


def test_family_spans_headings_and_axle_lengths(family):
    heads = sorted({round(f.initial_heading, 4) for f in family})
    assert heads[0] == 0.0 and heads[-1] == pytest.approx(1.0129, abs=1e-3)
    assert len(heads) >= 4
    assert {f.axle_length for f in family} >= {0.10, 0.15, 0.20}
    # the nominal robot (no perturbation) does not reach the point: the fit is what gets there
    from flatlab.params import RobotParams

    for h in (0.0, paper.path_heading()):
        end = paper._open_loop_end(paper.leader_trajectory(), h, (1.0, 1.0), RobotParams(), FIT_DT)
        assert np.hypot(*(end - END)) > 0.5


def test_family_axle_length_trade_off(family):
    """From Table 1's heading the fitted radius difference is proportional to b."""
    at_zero = sorted((f for f in family if f.initial_heading == 0.0), key=lambda f: f.axle_length)
    assert len(at_zero) == 3
    diff = np.array([f.wheel_scale[0] - f.wheel_scale[1] for f in at_zero])
    b = np.array([f.axle_length for f in at_zero])
    np.testing.assert_allclose(diff / b, diff[0] / b[0], rtol=1e-3)
    mean = [sum(f.wheel_scale) / 2 for f in at_zero]  # the travelled length does not depend on b
    np.testing.assert_allclose(mean, mean[0], rtol=1e-4)


def test_family_of_a_made_up_heading():
    fit = paper.fit_open_loop_at(-0.4, axle_length=0.3, dt=FIT_DT)
    assert fit.model == "heading+differential" and fit.residual < 1e-3
    assert fit.wheel_scale[0] > fit.wheel_scale[1]  # must turn left, more than from heading 0
    zero = paper.fit_open_loop_at(0.0, axle_length=0.3, dt=FIT_DT)
    assert fit.wheel_scale[0] - fit.wheel_scale[1] > zero.wheel_scale[0] - zero.wheel_scale[1]


# --- reproduction table -----------------------------------------------------------------------


def test_reproduction_table_rows_have_the_documented_keys(table):
    assert len(table) >= 33
    for row in table:
        assert set(row) == TABLE_KEYS
        assert isinstance(row["quantity"], str) and row["quantity"]
        assert row["status"] in paper.STATUSES
        assert isinstance(row["note"], str)
        assert isinstance(row["assumptions"], dict)
    quantities = [r["quantity"] for r in table]
    assert len(set(quantities)) == len(quantities)
    assert {r["status"] for r in table} == set(paper.STATUSES)  # every status is used
    json.dumps(table)  # plain JSON types


def test_reproduction_table_eq24_agrees(table):
    rows = _row(table, "eq. (24)")
    assert len(rows) == 6
    assert all(r["status"] == "agrees" for r in rows)


def test_reproduction_table_table1(table):
    (row,) = _row(table, "Table 1 theta")
    assert row["status"] == "erratum"
    assert row["paper"] == (0.0, 0.0)
    np.testing.assert_allclose(row["flatlab"], (0.3218, 0.3218))
    for name in ("x", "y", "v", "u_bar", "omega"):
        (row,) = _row(table, f"Table 1 {name} ")
        assert row["status"] == "agrees", row


def test_reproduction_table_table2_statuses(table):
    rows = {r["quantity"]: r["status"] for r in _row(table, "Table 2")}
    assert len(rows) == 8
    agree = [q for q, s in rows.items() if s == "agrees"]
    assert agree == ["Table 2 follower2 initial position vs its l, phi (Table 1 theta = 0)"]
    # its twin under the quintic's heading depends on which heading was meant
    assert rows["Table 2 follower2 initial position vs its l, phi (quintic heading)"] == (
        "assumption"
    )
    # follower 1's final row: the distance fits within rounding, the bearing only a heading of
    # its own (0.100 rad) that the paper never gives
    for label in ("Table 1 theta = 0", "quintic heading"):
        assert rows[f"Table 2 follower1 final position vs its l, phi ({label})"] == "assumption"
    errs = sorted(q for q, s in rows.items() if s == "erratum")
    assert len(errs) == 4 and all("follower1 initial" in q or "follower2 final" in q for q in errs)


def test_reproduction_table_open_loop_rows_are_fitted_not_agreeing(table):
    fitted = [r for r in table if r["status"] == "fitted"]
    assert len(fitted) >= 2
    for r in fitted:
        assert r["quantity"].startswith("Fig. 3: open-loop end point")
        np.testing.assert_allclose(r["flatlab"], (0.78, 1.25), atol=1e-3)
        a = r["assumptions"]
        for key in (
            "start_heading",
            "heading_from_path",
            "heading_from_table1",
            "wheel_scale",
            "axle_length_b",
        ):
            assert key in a
    assert not [r for r in table if r["quantity"].startswith("Fig. 3") and r["status"] == "agrees"]
    (nominal,) = _row(table, "Fig. 3: open-loop end point of the nominal robot")
    assert nominal["status"] == "unverifiable"
    np.testing.assert_allclose(nominal["flatlab"]["theta0 = 0.3218 (path)"], (1.5, 0.5), atol=1e-3)
    (heading,) = _row(table, "Fig. 3: open-loop start heading")
    assert heading["status"] == "assumption"
    assert "0.6912 rad from the path heading" in heading["note"]
    assert "1.0129 rad from Table 1's theta = 0" in heading["note"]


def test_reproduction_table_states_both_start_heading_assumptions(table):
    (start,) = _row(table, "closed-loop start poses")
    assert start["status"] == "assumption"
    np.testing.assert_array_equal(np.array(start["flatlab"])[:, 2], 0.0)
    assert "theta0 = 0" in start["note"] and "fitted heading (1.0129 rad" in start["note"]
    closed = [
        r
        for r in table
        if r["quantity"].startswith(("Fig. 4", "Fig. 9", "Fig. 10")) and "start" in r["assumptions"]
    ]
    assert len(closed) >= 6
    assert all("theta0 = 0 rad" in r["assumptions"]["start"] for r in closed)


def test_reproduction_table_gains_claim_is_checked(table):
    gains = (
        _row(table, "leader gains")
        + _row(table, "follower1 gains")
        + _row(table, "follower2 gains")
    )
    assert len(gains) == 3
    for r in gains:
        assert r["status"] == "agrees"
        assert "left half-plane" in r["quantity"]
        assert all(complex(p).real < 0 for p in r["flatlab"])


def test_reproduction_table_qualitative_claims(table):
    (zero,) = _row(table, "Fig. 4: the leader 'reaches the desired trajectory in about 0 s'")
    assert zero["status"] == "agrees"  # the former E18: true from the paper's start
    (at0, fitted) = zero["flatlab"].values()  # both start headings, named
    assert at0 == "0.517 mm" and fitted.endswith(" mm") and float(fitted.split()[0]) > 1.0
    assert "theta0 = 0" in list(zero["flatlab"])[0] and "1.0129" in list(zero["flatlab"])[1]
    (settle,) = _row(table, "eq. (29) with the leader's gains: 2 % settling time")
    assert settle["status"] == "unverifiable" and settle["flatlab"][0] > 7.0
    assert "not a claim of the paper" in settle["quantity"]
    fail = _row(table, "Fig. 6:")
    assert len(fail) == 2 and all(r["status"] == "agrees" for r in fail)
    assert all(min(r["flatlab"].values()) > 0.05 for r in fail)
    f7, f8 = _row(table, "Fig. 7:") + _row(table, "Fig. 8:")
    assert f7["status"] == f8["status"] == "assumption"  # one mechanism, one status
    assert f7["note"] == f8["note"]
    for r in (f7, f8):  # rigid motion: the errors at 15 s are those at the start
        for run in r["flatlab"].values():
            np.testing.assert_allclose(run["t = 15 s"], run["t = 0"], atol=2e-4)
    # follower 1's open-loop distance error is its Table 2 initial row's inconsistency
    d1 = f7["flatlab"]["nominal robots, theta0 = 0"]["t = 0"][0]
    assert d1 == pytest.approx(math.hypot(0.49, 0.11) - 0.52, abs=1e-4)
    (cost,) = _row(table, "Sects. 1, 5")
    assert cost["status"] == "unverifiable"
    (v0,) = _row(table, "eq. (20)")
    assert v0["status"] == "erratum" and v0["flatlab"] == (0.0, 0.0)


def test_reproduction_table_closed_loop_errors_agree(table):
    tracking = [r for r in table if "tracking error converges" in r["quantity"]]
    formation = [r for r in table if "distance / bearing errors converge" in r["quantity"]]
    assert [r["quantity"].split()[2] for r in tracking] == ["leader", "follower1", "follower2"]
    assert [r["quantity"].split()[2] for r in formation] == ["follower1", "follower2"]
    for r in tracking:
        assert r["status"] == "agrees" and 0 <= r["flatlab"] < 1e-3
    for r in formation:
        assert r["status"] == "agrees"
        assert abs(r["flatlab"][0]) < 1e-3 and abs(r["flatlab"][1]) < 1e-3
    (dyn,) = _row(table, "eqs. (29), (35)")
    assert dyn["status"] == "agrees" and max(dyn["flatlab"]) < 1e-3


def test_reproduction_table_rows_the_review_found_missing(table):
    (params,) = _row(table, "robot parameters and plant")
    assert params["status"] == "assumption" and set(params["flatlab"]) >= {"m (kg)", "b (m)"}
    (dist,) = _row(table, "Sect. 3C: the error is 'asymptotically stable for all disturbances'")
    assert dist["status"] == "erratum"
    assert dist["flatlab"]["leader x"] == pytest.approx(-0.5)  # -1 / rho0
    (fig2,) = _row(table, "Fig. 2:")
    assert fig2["status"] == "unverifiable"
    # peak speed of a rest-to-rest quintic: 15 / 8 of the mean speed
    assert fig2["flatlab"][0] == pytest.approx((15 / 8 * 1.5 / 15, 15 / 8 * 0.5 / 15), abs=1e-4)
    (fig5,) = _row(table, "Fig. 5:")
    assert fig5["status"] == "assumption"
    assert fig5["flatlab"]["initial"] == pytest.approx((0.168, 0.338), abs=1e-3)
    (eq23,) = _row(table, "eq. (23)")
    assert eq23["status"] == "agrees" and eq23["flatlab"] is True
    (eq9,) = _row(table, "eq. (9): the distance d^ref")
    assert eq9["status"] == "agrees" and eq9["flatlab"] == (0.52, 1.054)


def test_closed_loop_rows_list_the_guards(table):
    closed = [r for r in table if "law guards" in r["assumptions"]]
    assert len(closed) >= 6
    for r in closed:
        g = r["assumptions"]["law guards"]
        assert "v_floor = 0.01" in g and "omega_max = 5" in g and "direction guard" in g


def test_row_rejects_an_unknown_status():
    with pytest.raises(ValueError, match="status must be one of"):
        paper._row("q", 1, 1, "agree")


# --- the command ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cheap_table():
    return paper.reproduction_table(dt=FIT_DT)


def test_human_table_fits_100_columns_and_shows_the_status(capsys, monkeypatch, cheap_table):
    pytest.importorskip("sympy")
    from flatlab.cli import main

    monkeypatch.setattr(paper, "reproduction_table", lambda **kw: cheap_table)
    assert main(["paper"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(ln) for ln in lines) <= 100
    for row in cheap_table:
        first = next(ln for ln in lines if ln[13:].startswith(row["quantity"][:80]))
        assert first.startswith(row["status"])
    counts = {s: sum(r["status"] == s for r in cheap_table) for s in paper.STATUSES}
    assert (
        f"{len(cheap_table)} quantities: " + ", ".join(f"{n} {s}" for s, n in counts.items()) in out
    )
    assert "errata and omissions" in out and "FAILED" not in out


def test_json_document_has_rows_and_errata(capsys, monkeypatch, cheap_table):
    pytest.importorskip("sympy")
    from flatlab.cli import main

    monkeypatch.setattr(paper, "reproduction_table", lambda **kw: cheap_table)
    assert main(["paper", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"rows", "errata"}
    assert len(doc["rows"]) == len(cheap_table) >= 33
    for row in doc["rows"]:
        assert set(row) == TABLE_KEYS and row["status"] in paper.STATUSES
    assert len(doc["errata"]) >= 14
    for e in doc["errata"]:
        assert {"where", "paper", "correct", "check", "passed"} <= set(e)
        assert e["check"] in ("symbolic", "numeric") and e["passed"] is True
