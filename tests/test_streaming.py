"""Summaries streamed over every step and recording at output_dt: the same numbers as full runs."""

import csv
import json

import numpy as np
import pytest

from flatlab import bench, kernel, loop, paper
from flatlab.cli import main
from flatlab.formation import Follower, Formation
from flatlab.limits import memory_estimate, output_every
from flatlab.run import run_scenario, summary
from flatlab.scenario import ScenarioError, loads_scenario
from flatlab.simulate import simulate_formation
from flatlab.summary import CORE, summarize

FIELDS = CORE

TEXT = """
duration = 8.0
dt = 0.01
{extra}
[leader]
start = [0.0, 0.0]
goal = [1.5, 0.5]
gains = {{ x = [2.0, 1.0], y = [9.0, 6.0] }}
initial = [0.05, -0.05, 0.0]
[[followers]]
name = "a"
distance = 0.5
bearing = 0.3
gains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}
initial = [-0.6, 0.1, 2.5]
[[followers]]
name = "b"
leader = "a"
distance = 0.4
bearing = -0.4
gains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}
"""


def _chain():
    fm = paper.formation(heading0=0.0, headingf=0.0)
    g = fm.gains
    return Formation(
        fm.trajectory,
        g[0],
        [Follower("a", 0.5, 0.3, g[1]), Follower("b", 0.4, -0.3, g[2], leader="a")],
    )


def _close(a: dict, b: dict, atol=1e-12):
    for name in FIELDS:
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=atol, err_msg=name)


@pytest.mark.parametrize("case", ["paper", "chain", "far-off"])
@pytest.mark.parametrize("every", [1, 7])
def test_streamed_summaries_equal_the_full_run(case, every, monkeypatch):
    pytest.importorskip("numba")
    monkeypatch.setenv("FLATLAB_KERNEL", "numba")  # small runs default to the numpy kernel
    fm, init = paper.formation(), paper.table2_initial_poses()
    if case == "chain":
        fm, init = _chain(), None
    elif case == "far-off":  # bearing errors in every range up to pi, the guard and the clip
        fm, init = bench.formation_of(30, spread=0.6)
        init = init.copy()
        init[:, 2] = np.linspace(-3, 3, 30)
    full = simulate_formation(fm, initial=init, duration=6.0)
    res = loop.simulate_formation_streamed(fm, initial=init, duration=6.0, every=every)
    _close(res.metrics, summarize(full))  # the compiled accumulator = flatlab.summary
    if case == "far-off":
        assert summarize(full)["max_bearing_error"].max() > 3.0
    keep = kernel.recorded_indices(len(full.t), every)
    assert keep[-1] == len(full.t) - 1 and np.all(np.diff(keep) <= every)
    np.testing.assert_array_equal(res.t, full.t[keep])
    for name in ("state", "inputs", "reference", "wheel_speeds", "distance_error", "bearing_error"):
        np.testing.assert_allclose(
            getattr(res, name), getattr(full, name)[keep], rtol=0, atol=1e-12, err_msg=name
        )
    np.testing.assert_array_equal(res.guarded, full.guarded[keep])


def test_the_numpy_fallback_gives_the_same_summaries(monkeypatch):
    pytest.importorskip("numba")
    fm, init = _chain(), None
    monkeypatch.setenv("FLATLAB_KERNEL", "numba")
    a = loop.simulate_formation_streamed(fm, initial=init, duration=5.0, every=5)
    monkeypatch.setenv("FLATLAB_KERNEL", "numpy")
    b = loop.simulate_formation_streamed(fm, initial=init, duration=5.0, every=5)
    _close(a.metrics, b.metrics, atol=1e-9)
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-10)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_output_dt_changes_the_recording_not_the_summary(backend, monkeypatch):
    if backend == "numba":
        pytest.importorskip("numba")
    monkeypatch.setenv("FLATLAB_KERNEL", backend)
    coarse = loads_scenario(TEXT.format(extra="output_dt = 0.25"))
    fine = loads_scenario(TEXT.format(extra=""))
    assert output_every(coarse) == 25 and output_every(fine) == 1
    _, rc = run_scenario(coarse)
    _, rf = run_scenario(fine)
    assert len(rc.t) == 33 and rc.t[-1] == rf.t[-1]  # 800 steps / 25, and the start
    dc, df = summary(coarse, rc), summary(fine, rf)
    assert dc["scenario"]["output_dt"] == 0.25 and df["scenario"]["output_dt"] == 0.01
    assert dc["scenario"]["dt"] == df["scenario"]["dt"] == 0.01
    assert [set(r) for r in dc["robots"]] == [set(r) for r in df["robots"]]
    for a, b in zip(dc["robots"], df["robots"], strict=True):
        for key, value in b.items():
            if isinstance(value, float):
                assert a[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
            else:
                assert a[key] == pytest.approx(value) if key == "final_pose" else a[key] == value


def test_dynamic_plant_runs_are_thinned_after_the_run():
    text = TEXT.format(extra='output_dt = 0.5\n[plant]\nmodel = "dynamic"')
    _, res = run_scenario(loads_scenario(text))
    assert res.summary is not None and len(res.t) == 8 // 0.5 + 1 and res.step == 0.01
    _, full = run_scenario(loads_scenario(text.replace("output_dt = 0.5", "")))
    _close(res.metrics, summarize(full), atol=0)
    np.testing.assert_array_equal(res.state, full.state[::50])


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("0.015", "must be a whole multiple of dt = 0.01 s between dt and the run"),
        ("0.005", "whole multiple"),
        ("9.0", "whole multiple"),
        ("-1", "must be a number in (0, inf) s"),
        ('"0.1"', "got string '0.1'"),
    ],
)
def test_bad_output_dt_names_the_key(value, says):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(TEXT.format(extra=f"output_dt = {value}"), "s.toml")
    assert str(info.value).startswith("s.toml: output_dt: ") and says in str(info.value)


def test_default_output_dt_records_every_step_up_to_100_robots():
    def sc(n, extra=""):
        return loads_scenario(
            TEXT.format(extra=extra).split("[[followers]]")[0]
            + f'[formation.shape]\nkind = "grid"\ncount = {n}\nspacing = 0.5\n'
            "gains = { x = [3.0, 2.0], y = [8.0, 5.0] }\n"
        )

    assert output_every(sc(99)) == 1  # 100 robots: every step, as always
    assert output_every(sc(1000)) == 1  # 1001 robots x 800 steps: below 1e6 samples
    assert output_every(sc(5000)) == 5  # 5001 x 800: every 5th step, about 8e5 samples
    assert output_every(sc(1000, "output_dt = 0.01")) == 1  # unless output_dt says so
    with pytest.MonkeyPatch.context() as mp:  # streaming holds only the recorded samples
        mp.setenv("FLATLAB_KERNEL", "numba")
        pytest.importorskip("numba")
        small = memory_estimate(sc(5000)).total
        full = memory_estimate(sc(5000, "output_dt = 0.01")).total
    assert small < full / 4


def test_the_command_writes_the_recorded_samples(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(TEXT.format(extra="output_dt = 0.5"))
    assert main(["simulate", str(path), "--json", "--out", str(tmp_path / "out")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"]["output_dt"] == 0.5
    with open(tmp_path / "out" / "trajectories.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:5] == [
        "t [s]",
        "leader.x [m]",
        "leader.y [m]",
        "leader.theta [rad]",
        "leader.v [m/s]",
    ]
    assert [float(r[0]) for r in rows[1:]] == pytest.approx(np.arange(0, 8.01, 0.5))
