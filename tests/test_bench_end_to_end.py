"""The end-to-end benchmark case runs on tiny sizes and reports what a user waits for."""

import pytest

from flatlab import bench


@pytest.fixture(scope="module")
def e2e():
    return bench.end_to_end_case(4, 40, steps=20)


def test_end_to_end_case_measures_the_command_and_the_library(e2e):
    assert e2e["startup"] > 0
    assert set(e2e["cli"]) == {
        "4 robots, listed",
        "40 robots, [formation.shape]",
        "40 robots, [formation.shape], --out",
        "40 robots, listed",
    }
    for row in e2e["cli"].values():
        assert row["seconds"] > 0 and row["peak_rss"] > 1e6 and row["net"] > 0
        assert row["ns_per_robot_step"] == pytest.approx(row["net"] / (row["robots"] * 20) * 1e9)
    assert {r["robots"] for r in e2e["library"].values()} == {4, 40}
    assert all(r["bytes_per_robot_step"] > 0 for r in e2e["library"].values())
    assert e2e["python_control"] > 0 and e2e["ratio"] > 0


def test_the_scenario_text_is_the_formation(tmp_path):
    from flatlab.run import scenario_formation
    from flatlab.scenario import loads_scenario

    fm, initial = bench.formation_of(12)
    sc = loads_scenario(bench._scenario_text(fm, initial, duration=2.0))
    got = scenario_formation(sc)
    assert got.names == fm.names
    assert (got.distances[1:] == fm.distances[1:]).all()
    assert (got.rho0 == fm.rho0).all() and (got.rho1 == fm.rho1).all()
    assert sc.followers[3].initial == tuple(initial[4])
    shaped = loads_scenario(bench._scenario_text(fm, None, shape=30, duration=2.0))
    assert len(shaped.followers) == 30


def test_report_leads_with_end_to_end_and_targets_wait_for_full_sizes(e2e):
    text = bench.end_to_end_table(e2e)
    assert text.startswith("End to end") and "python-control / flatlab" in text
    tg = bench.targets({"planning": [], "closed_loop": [], "end_to_end": e2e})
    assert len(tg) == 4 and all(t["met"] is None for t in tg)  # tiny sizes: not judged
