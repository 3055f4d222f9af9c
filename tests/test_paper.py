"""The paper's scenario as data (with sources), consistency checks and the reproduction table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlab import paper
from flatlab.formation import Formation

TABLE_KEYS = {"quantity", "paper", "flatlab", "agrees", "note"}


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


# --- open-loop fit ----------------------------------------------------------------------------


FIT_DT = 0.05  # the fitted parameters agree with dt = 0.01 to 1e-9; 5x cheaper


@pytest.fixture(scope="module")
def fits():
    return {m: paper.fit_open_loop(m, dt=FIT_DT) for m in ("heading+radius", "table1+differential")}


@pytest.mark.parametrize("model", ["heading+radius", "table1+differential"])
def test_fit_open_loop_reproduces_the_reported_end_point(fits, model):
    fit = fits[model]
    assert fit.model == model
    assert fit.residual < 1e-3
    assert math.hypot(fit.end_point[0] - 0.78, fit.end_point[1] - 1.25) < 1e-3
    assert len(fit.parameters) == 2


def test_fit_heading_radius_parameters(fits, table):
    fit = fits["heading+radius"]
    (row,) = _row(table, "Fig. 3")  # the table's own fit (dt = 0.01) reports the same values
    assert f"heading error {fit.parameters[0]:.4f} rad" in row["note"]
    assert f"wheel radius x {fit.parameters[1]:.4f}" in row["note"]
    assert fit.parameters[0] == pytest.approx(0.691, abs=2e-3)
    assert fit.parameters[1] == pytest.approx(0.932, abs=2e-3)
    assert fit.initial_heading == pytest.approx(math.atan2(0.5, 1.5) + fit.parameters[0])
    assert fit.wheel_scale == (fit.parameters[1], fit.parameters[1])


def test_fit_table1_differential_parameters(fits):
    fit = fits["table1+differential"]
    assert fit.initial_heading == 0.0
    assert fit.wheel_scale == tuple(fit.parameters)
    assert fit.wheel_scale[0] > 1.0 > fit.wheel_scale[1]  # the right wheel is the bigger one


def test_fit_is_reproduced_by_the_open_loop_simulator(fits):
    from flatlab.simulate import simulate_open_loop

    fit = fits["heading+radius"]
    _, poses = simulate_open_loop(
        paper.leader_trajectory(),
        dt=FIT_DT,
        initial=[[0.0, 0.0, fit.initial_heading]],
        wheel_scale=[fit.wheel_scale],
    )
    np.testing.assert_allclose(poses[-1, 0, :2], fit.end_point, atol=1e-9)


def test_fit_open_loop_rejects_unknown_model():
    with pytest.raises(ValueError, match="heading\\+radius"):
        paper.fit_open_loop("radius-only")


# --- reproduction table -----------------------------------------------------------------------


def test_reproduction_table_rows_have_the_documented_keys(table):
    assert len(table) > 20
    for row in table:
        assert set(row) == TABLE_KEYS
        assert isinstance(row["quantity"], str) and row["quantity"]
        assert row["agrees"] in (True, False, None)
        assert isinstance(row["note"], str)
    quantities = [r["quantity"] for r in table]
    assert len(set(quantities)) == len(quantities)


def test_reproduction_table_eq24_agrees(table):
    rows = _row(table, "eq. (24)")
    assert len(rows) == 6
    assert all(r["agrees"] is True for r in rows)


def test_reproduction_table_table1_theta_disagrees_with_a_note(table):
    (row,) = _row(table, "Table 1 theta")
    assert row["agrees"] is False
    assert row["paper"] == (0.0, 0.0)
    np.testing.assert_allclose(row["flatlab"], (0.3218, 0.3218))
    assert "erratum" in row["note"]


def test_reproduction_table_table1_other_states_agree(table):
    for name in ("x", "y", "v", "u_bar", "omega"):
        (row,) = _row(table, f"Table 1 {name} ")
        assert row["agrees"] is True, row


def test_reproduction_table_table2_flags(table):
    rows = _row(table, "Table 2")
    assert len(rows) == 8
    agree = [r for r in rows if r["agrees"]]
    assert len(agree) == 1
    assert "follower2 initial" in agree[0]["quantity"] and "theta = 0" in agree[0]["quantity"]


def test_reproduction_table_open_loop_and_gains(table):
    (row,) = _row(table, "Fig. 3")
    assert row["agrees"] is True
    np.testing.assert_allclose(row["flatlab"], (0.78, 1.25), atol=1e-3)
    assert "assumption" in row["note"]
    gains = [r for r in table if "gains -> error poles" in r["quantity"]]
    assert len(gains) == 3
    for r in gains:
        assert r["agrees"] is None
        assert all(complex(p).real < 0 for p in r["flatlab"])


def test_reproduction_table_closed_loop_errors_agree(table):
    tracking = [r for r in table if "final tracking error" in r["quantity"]]
    formation = [r for r in table if "final distance / bearing error" in r["quantity"]]
    assert [r["quantity"].split()[0] for r in tracking] == ["leader", "follower1", "follower2"]
    assert [r["quantity"].split()[0] for r in formation] == ["follower1", "follower2"]
    for r in tracking:
        assert r["agrees"] is True and 0 <= r["flatlab"] < 1e-3
    for r in formation:
        assert r["agrees"] is True
        assert abs(r["flatlab"][0]) < 1e-3 and abs(r["flatlab"][1]) < 1e-3
