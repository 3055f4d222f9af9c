"""Hostile input: bounded reads and sizes, sampled stability, divergence, strict JSON, --out sets.

Signals and pipes are tested on the console script in a subprocess; everything else runs the
command in-process (``flatlab.cli.main``) with captured streams.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scenarios import DYNAMIC, ONE_FOLLOWER, follower, leader

import flatlab.outputs
import flatlab.run
from flatlab.cli import main
from flatlab.limits import (
    DEFAULT_MEMORY_LIMIT,
    EXACT_DELAY_STEPS,
    MEMORY_ENV,
    error_loop_radius,
    first_order_radius,
    format_bytes,
    max_stable_dt,
    max_stable_gain,
    memory_estimate,
    parse_bytes,
)
from flatlab.scenario import MAX_FILE_BYTES, ScenarioError, load_scenario, loads_scenario

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("flatlab")

BASE = ONE_FOLLOWER
SMALL = BASE.replace("duration = 15.0", "duration = 2.0\ndt = 0.05")
MONTE_CARLO = DYNAMIC + "[monte_carlo]\ntrials = {trials}\nseed = 1\n"


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def strict_loads(text):
    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def one_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def rejected(capsys, tmp_path, text, *fragments, name="bad.toml", argv=()):
    """Run ``simulate`` on ``text``: exit 2, nothing on stdout, one line holding ``fragments``."""
    path = tmp_path / name
    path.write_text(text)
    rc, out, err = run(capsys, "simulate", path, *argv)
    assert rc == 2, (out, err)
    line = one_line(err)
    assert line.startswith(f"flatlab: error: {path}: ")
    for f in fragments:
        assert f in line, (f, line)
    return line


def no_leftovers(folder):
    return not [p for p in Path(folder).rglob(".flatlab-*")]


# --- reading the file -------------------------------------------------------------------------


def test_a_utf8_bom_is_accepted(tmp_path):
    plain = tmp_path / "plain.toml"
    plain.write_text(BASE)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    a, b = load_scenario(plain), load_scenario(bom)
    assert (a.leader, a.followers, a.duration) == (b.leader, b.followers, b.duration)
    assert loads_scenario("\ufeff" + BASE).followers == a.followers


def test_a_file_over_the_size_limit_is_refused_without_reading_it_all(capsys, tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.write(BASE.encode())
        fh.write(b"#" * (MAX_FILE_BYTES + 10) + b"\n")
    line = rejected(capsys, tmp_path, big.read_text(), "larger than the limit of 16 MiB")
    assert "cannot read scenario file" in line


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_dev_zero_is_read_bounded(capsys):
    t0 = time.perf_counter()
    rc, out, err = run(capsys, "simulate", "/dev/zero")
    assert rc == 2 and out == ""
    assert "/dev/zero: cannot read scenario file: larger than the limit" in one_line(err)
    assert time.perf_counter() - t0 < 20


def test_ten_thousand_followers_fit_the_file_limit():
    rows = [BASE.split("[[followers]]")[0]]
    for i in range(10_000):
        rows.append(
            f'[[followers]]\nname = "follower{i:05d}"\ndistance = {0.5 + i * 1e-3:.4f}\n'
            f"bearing = 0.2276\ngains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}\n"
            f"initial = [{-0.5 - i * 1e-3:.4f}, 0.1, 0.0]\n"
        )
    text = "\n".join(rows)
    assert len(text.encode()) < MAX_FILE_BYTES / 4
    sc = loads_scenario(text)
    assert len(sc.followers) == 10_000


def test_toml_nested_4000_deep_gives_one_clean_line(capsys, tmp_path):
    text = "junk = " + "[" * 4000 + "]" * 4000 + "\n" + BASE
    rejected(capsys, tmp_path, text, "nested too deeply", "at most 16 levels")


def test_nesting_past_the_limit_names_the_key(capsys, tmp_path):
    text = "junk = " + "[" * 20 + "1" + "]" * 20 + "\n" + BASE
    line = rejected(capsys, tmp_path, text, "nested 17 levels deep")
    assert ": junk[0]" in line


def test_a_folder_as_scenario(capsys, tmp_path):
    rc, _, err = run(capsys, "simulate", tmp_path)
    assert rc == 2 and "it is a directory" in one_line(err)


# --- sizes that would overflow or exhaust memory ---------------------------------------------

DURATION, GOAL = "duration = 15.0", "goal = [1.5, 0.5]"


def edited(old: str, new: str) -> str:
    """``BASE`` with the line ``old`` replaced by ``new``."""
    return BASE.replace(old, new)


# case: (scenario text, key the error names, fragments of its message)
SIZES = {
    "duration 1e300": (edited(DURATION, "duration = 1e300"), "duration: ", ["at most 1e+06 s"]),
    "duration 1e7": (edited(DURATION, "duration = 1e7"), "duration: ", ["at most 1e+06 s"]),
    "dt 5e-324": (
        edited(DURATION, DURATION + "\ndt = 5e-324"),
        "duration, dt: ",
        ["unbounded number of steps", MEMORY_ENV],
    ),
    "dt 1e-9": (
        edited(DURATION, DURATION + "\ndt = 1e-9"),
        "duration, dt: ",
        ["1.5e+10 steps x 2 robots", "above the limit of 4 GiB", "a larger dt", MEMORY_ENV],
    ),
    "v_floor 1e300": (
        BASE + "[controller]\nv_floor = 1e300\n",
        "controller.v_floor: ",
        ["[1e-06, 1000] m/s"],
    ),
    "initial 1e300": (
        edited(GOAL, GOAL + "\ninitial = [1e300, 0, 0]"),
        "leader.initial[0]: ",
        ["within +-1e+06 m"],
    ),
    "goal 1e12": (edited(GOAL, "goal = [1e12, 0.5]"), "leader.goal[0]: ", ["within +-1e+06 m"]),
    "distance 1e300": (
        edited("distance = 0.52", "distance = 1e300"),
        "followers[0].distance: ",
        ["(0, 1e+06] m"],
    ),
    "trials 1e9": (
        BASE + MONTE_CARLO.format(trials=1_000_000_000),
        "monte_carlo.trials: ",
        ["GiB", "the Monte Carlo metrics: ", "fewer monte_carlo.trials"],
    ),
    "delay 1e6 s": (
        BASE + DYNAMIC + "delay = 1e6\n",
        "plant.delay: ",
        ["shorter than the run (duration + settle = 15 s)"],
    ),
    "delay 1e5 s in a 1e6 s run": (
        edited(DURATION, "duration = 1e6") + DYNAMIC + "delay = 1e5\n",
        "plant.delay: ",
        ["unstable", "accepted: a delay of at most"],
    ),
}


@pytest.mark.parametrize("case", list(SIZES))
def test_sizes_that_overflow_are_input_errors(capsys, tmp_path, monkeypatch, case):
    text, key, fragments = SIZES[case]

    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    t0 = time.perf_counter()
    rejected(
        capsys, tmp_path, text, f": {key}", *fragments, argv=["--json", "--out", tmp_path / "out"]
    )
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "out").exists() and no_leftovers(tmp_path)


def test_the_memory_limit_can_be_raised_and_lowered(capsys, tmp_path, monkeypatch):
    text = BASE.replace("duration = 15.0", "duration = 15.0\ndt = 1e-6")  # 1.5e7 steps
    sc = loads_scenario(text)
    est = memory_estimate(sc)
    assert 4 << 30 < est.total < 32 << 30
    monkeypatch.setenv(MEMORY_ENV, "64GiB")
    flatlab.limits.check_resources(sc)  # accepted now
    monkeypatch.setenv(MEMORY_ENV, "10KB")
    with pytest.raises(ScenarioError, match="above the limit of 9.77 KiB"):
        flatlab.limits.check_resources(loads_scenario(SMALL))
    monkeypatch.setenv(MEMORY_ENV, "plenty")
    line = rejected(capsys, tmp_path, SMALL, MEMORY_ENV, "such as 4GiB")
    assert "plenty" in line


def test_memory_estimate_grows_with_each_size():
    base = memory_estimate(loads_scenario(SMALL))
    longer = memory_estimate(loads_scenario(SMALL.replace("duration = 2.0", "duration = 20.0")))
    fixed = 2 << 20
    assert longer.total - fixed == pytest.approx(10 * (base.total - fixed), rel=0.05)
    mc = memory_estimate(loads_scenario(SMALL + MONTE_CARLO.format(trials=10_000)))
    assert "the Monte Carlo metrics" in mc.parts and mc.total > base.total
    assert memory_estimate(loads_scenario(SMALL), out=True).total > base.total


@pytest.mark.parametrize("extra", ["", "[controller]\nsaturate_wheels = true\n", DYNAMIC])
def test_memory_estimate_is_above_the_measured_peak(extra):
    """The estimate bounds the peak of numpy's allocations (tracemalloc) in a mid-size run."""
    import tracemalloc

    duration = 10.0 if extra != DYNAMIC else 5.0  # 2001 samples; 501 (a slower loop)
    sc = loads_scenario(
        BASE.replace("duration = 15.0", f"duration = {duration}\ndt = 0.005") + extra
    )
    tracemalloc.start()
    try:
        flatlab.run.run_scenario(sc)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    estimate = memory_estimate(sc).total
    assert peak > 5e5  # a real measurement
    assert peak < estimate, (peak, estimate)
    assert estimate - (2 << 20) < 6 * peak, (peak, estimate)  # not absurdly cautious


def test_bytes_parse_and_format():
    assert parse_bytes("4GiB") == DEFAULT_MEMORY_LIMIT
    assert parse_bytes("500MB") == 500_000_000
    assert parse_bytes("2e9") == 2_000_000_000
    for bad in ("", "-1GB", "4 parsecs", "0"):
        with pytest.raises(ValueError, match=MEMORY_ENV):
            parse_bytes(bad)
    assert format_bytes(1.5 * (1 << 30)) == "1.5 GiB"
    assert format_bytes(math.inf) == "an unbounded number of bytes"


# --- sampled stability ------------------------------------------------------------------------


def test_stiff_gains_with_a_coarse_dt_are_rejected_with_the_bound(capsys, tmp_path):
    text = (
        BASE.replace("x = [2.0, 1.0]", "x = [400.0, 40.0]").replace(
            "duration = 15.0", "duration = 15.0\ndt = 0.1"
        )
        + DYNAMIC
    )
    line = rejected(
        capsys,
        tmp_path,
        text,
        ": leader.gains.x: ",
        "[400, 40]",
        "dt = 0.1 s",
        "|s| = 20 rad/s",
        "accepted: dt < 0.05 s",
    )
    assert "numerically unstable" in line


@pytest.mark.parametrize("plant, expected", [("kinematic", 0.1393), ("dynamic", 0.05)])
def test_the_stability_bound(plant, expected):
    bound = max_stable_dt(400.0, 40.0, plant)
    assert bound == pytest.approx(expected, abs=2e-4)
    assert error_loop_radius(400.0, 40.0, 0.99 * bound, plant) < 1.0
    assert error_loop_radius(400.0, 40.0, 1.01 * bound, plant) > 1.0
    if plant == "kinematic":  # RK4's real-axis limit: R(z) = 1 at z = -2.7853
        assert 20 * bound == pytest.approx(2.7853, abs=1e-3)


def _robust_run(dt, gains=(400.0, 40.0), duration=3.0, keep_direction=False):
    """The dynamic plant through the API (no scenario validation), leader 5 cm off.

    The bound is the linear loop's (eqs. (27)-(29)); the start-up direction guard,
    a bounded correction near rest, is off unless asked for.
    """
    from flatlab.formation import Formation
    from flatlab.robust import RobustSetup, simulate_robust
    from flatlab.tracking import ControllerConfig, FlatGains
    from flatlab.trajectory import rest_to_rest

    fm = Formation(
        rest_to_rest((0, 0), (1.5, 0.5), duration), FlatGains.from_pairs(gains, (9.0, 6.0)), []
    )
    config = ControllerConfig(v_floor=fm.v_floor, keep_direction=keep_direction)
    setup = RobustSetup(fm, dt=dt, duration=duration, config=config)
    with np.errstate(all="ignore"):
        try:
            res = simulate_robust(setup, 1, initial=[[0.05, 0.0, 0.0]])
        except FloatingPointError:
            return math.inf
    return float(res.metrics["max_tracking_error"].max())


def test_the_bound_separates_runs_that_converge_from_runs_that_diverge():
    """Either side of the computed bound, on the real (nonlinear) dynamic simulator."""
    bound = max_stable_dt(400.0, 40.0, "dynamic")
    assert _robust_run(0.8 * bound) < 0.1
    assert _robust_run(1.25 * bound) > 1e3
    # with the guard the unstable side is held near rest, but it still does not converge
    assert _robust_run(0.8 * bound, keep_direction=True) < 0.1
    assert _robust_run(1.25 * bound, keep_direction=True) > 0.1


def test_a_delay_the_loop_cannot_take_is_rejected(capsys, tmp_path):
    text = BASE + DYNAMIC + "delay = 0.5\n"
    rejected(
        capsys, tmp_path, text, ": plant.delay: ", "0.5 s (50 steps", "accepted: a delay of at most"
    )


def test_a_turn_rate_loop_too_fast_for_dt(capsys, tmp_path):
    text = (
        BASE.replace("duration = 15.0", "duration = 15.0\ndt = 0.05")
        + DYNAMIC
        + ("omega_bandwidth = 50.0\n")
    )
    rejected(capsys, tmp_path, text, ": plant.omega_bandwidth: ", "omega_bandwidth * dt < 2")


def test_delay_loops_long_and_short():
    # without delay the turn-rate loop is stable up to gain 2; each step of delay lowers it
    assert max_stable_gain(0) == pytest.approx(2.0, abs=1e-9)
    assert max_stable_gain(1) == pytest.approx(1.0, abs=1e-6)
    assert max_stable_gain(2) < max_stable_gain(1)
    # past EXACT_DELAY_STEPS the continuous delay margin judges: bw tau < pi/2
    n = EXACT_DELAY_STEPS + 10
    assert first_order_radius(0.9 * (math.pi / 2) / (n + 0.5), n) < 1.0
    assert first_order_radius(1.1 * (math.pi / 2) / (n + 0.5), n) > 1.0


# --- divergence and strict JSON ---------------------------------------------------------------


def test_strict_json_replaces_non_finite_values():
    doc, bad = flatlab.outputs.strict_json(
        {
            "a": [1.0, math.nan],
            "b": {"c": math.inf},
            "d": "x",
            "e": np.float64(-math.inf),
            "f": np.int64(3),
        }
    )
    assert doc == {"a": [1.0, None], "b": {"c": None}, "d": "x", "e": None, "f": 3}
    assert bad == ["a[1]", "b.c", "e"]
    json.dumps(doc, allow_nan=False)


def _far_away(monkeypatch, metres):
    """run_scenario whose leader drifts away linearly to ``metres`` (finite, no NaN)."""
    real = flatlab.run.run_scenario

    def drifting(sc):
        fm, res = real(sc)
        ramp = np.linspace(0.0, metres, len(res.t))
        res.state[:, 0, 0] += ramp
        res.error[:, 0, 0] -= ramp
        return fm, res

    monkeypatch.setattr(flatlab.run, "run_scenario", drifting)


def test_a_run_that_drifts_far_away_is_a_divergence(capsys, tmp_path, monkeypatch):
    _far_away(monkeypatch, 1e9)
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", out_dir)
    assert rc == 2
    line = one_line(err)
    assert f"{path}: dt, leader.gains: the simulation diverged" in line
    assert "'leader'" in line and "scene size" in line
    doc = strict_loads(out)
    assert doc["diverged"] is True and "diverged" in doc["divergence"]
    assert doc["robots"][0]["max_tracking_error"] > 1e8
    assert not out_dir.exists() and no_leftovers(tmp_path)


def test_a_small_drift_is_not_a_divergence(capsys, tmp_path, monkeypatch):
    _far_away(monkeypatch, 2.0)  # within 10 x the scene size
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    rc, out, _ = run(capsys, "simulate", path, "--json")
    assert rc == 0 and strict_loads(out)["diverged"] is False


def test_non_finite_results_become_null_with_a_flag(capsys, tmp_path, monkeypatch):
    real = flatlab.run.run_scenario

    def poisoned(sc):
        fm, res = real(sc)
        res.state[-5:, 1, :] = np.inf
        res.error[-5:, 1, :] = np.nan
        return fm, res

    monkeypatch.setattr(flatlab.run, "run_scenario", poisoned)
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    rc, out, err = run(capsys, "simulate", path, "--json")
    assert rc == 2 and "diverged" in one_line(err)
    doc = strict_loads(out)
    assert doc["diverged"] is True
    assert doc["robots"][1]["final_tracking_error"] is None
    assert "robots[1].final_tracking_error" in doc["non_finite"]


def test_a_run_that_blows_up_prints_a_strict_document(capsys, tmp_path):
    # a wheel-speed PI far too stiff: the state overflows inside the simulator
    text = SMALL.replace("goal = [1.5, 0.5]", "goal = [1.5, 0.5]\ninitial = [0.1, 0.0, 0.0]") + (
        DYNAMIC + 'actuation = "wheel_pi"\nwheel_pi = [50.0, 0.0]\n'
    )
    path = tmp_path / "pi.toml"
    path.write_text(text)
    rc, out, err = run(capsys, "simulate", path, "--json")
    assert rc == 2
    line = one_line(err)
    assert "diverged" in line and "plant.wheel_pi" in line
    doc = strict_loads(out)
    assert doc["diverged"] is True
    assert [r["name"] for r in doc["robots"]] == ["leader", "f1"]
    assert all(r["final_pose"] is None for r in doc["robots"])


def test_huge_start_values_never_print_infinity(capsys, tmp_path):
    text = BASE.replace("goal = [1.5, 0.5]", "goal = [1.5, 0.5]\ninitial = [9e5, 0, 0]")
    path = tmp_path / "far.toml"
    path.write_text(text.replace("duration = 15.0", "duration = 2.0\ndt = 0.05"))
    rc, out, err = run(capsys, "simulate", path, "--json")
    assert rc in (0, 2)
    if out:
        strict_loads(out)
    if rc == 2:
        one_line(err)


# --- --out ------------------------------------------------------------------------------------


def test_empty_out_is_an_error(capsys, tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    for cmd in (["simulate", path, "--out", ""], ["report", "--out", ""]):
        rc, out, err = run(capsys, *cmd)
        assert rc == 2 and out == ""
        assert "--out: must name a folder, got an empty string" in one_line(err)


def test_out_onto_a_file_fails_before_running(capsys, tmp_path, monkeypatch):
    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    rc, _, err = run(capsys, "simulate", path, "--out", blocker)
    assert rc == 2 and "exists and is not a folder" in one_line(err)
    assert blocker.read_text() == "x"


def test_out_replaces_the_previous_set(capsys, tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "notes.txt").write_text("mine")
    two = tmp_path / "two.toml"
    two.write_text(SMALL)
    rc, _, _ = run(capsys, "simulate", two, "--out", out_dir)
    assert rc == 0
    first = {p.name for p in out_dir.iterdir()}
    assert "formation_errors.png" in first
    listed = json.loads((out_dir / "summary.json").read_text())["files"]
    assert set(listed) == first - {"notes.txt", flatlab.outputs.RECORD_NAME}
    alone = tmp_path / "alone.toml"
    alone.write_text(SMALL.split("[[followers]]")[0])
    rc, _, _ = run(capsys, "simulate", alone, "--out", out_dir)
    assert rc == 0
    second = {p.name for p in out_dir.iterdir()}
    assert "formation_errors.png" not in second  # the first run's, now stale
    assert (out_dir / "notes.txt").read_text() == "mine"
    assert second == set(json.loads((out_dir / "summary.json").read_text())["files"]) | {
        "notes.txt", flatlab.outputs.RECORD_NAME
    }
    assert no_leftovers(tmp_path)


def _first_run(capsys, tmp_path):
    """A folder holding one flatlab run's outputs, and the small scenario that wrote them."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "out"
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 0, err
    return path, out_dir


def _snapshot(folder):
    return {p.name: (p.read_bytes() if p.is_file() else None) for p in folder.iterdir()}


def test_out_never_deletes_a_file_listed_by_an_edited_summary(capsys, tmp_path):
    path, out_dir = _first_run(capsys, tmp_path)
    (out_dir / "precious.txt").write_text("mine")
    doc = json.loads((out_dir / "summary.json").read_text())
    doc["files"].append("precious.txt")  # summary.json is the user's to edit ...
    (out_dir / "summary.json").write_text(json.dumps(doc))
    before = _snapshot(out_dir)
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    # ... so it is no longer flatlab's own, and the folder is refused whole, before the run
    assert rc == 2 and "summary.json was not written there by flatlab" in one_line(err)
    assert _snapshot(out_dir) == before and no_leftovers(tmp_path)


def test_out_never_deletes_a_file_named_in_a_forged_record(capsys, tmp_path):
    path, out_dir = _first_run(capsys, tmp_path)
    (out_dir / "precious.txt").write_text("mine")
    (out_dir / "notes.md").write_text("also mine")
    record = out_dir / flatlab.outputs.RECORD_NAME
    rec = json.loads(record.read_text())
    rec["files"]["precious.txt"] = "0" * 64  # named, but not with the bytes it holds
    rec["files"]["notes.md"] = rec["files"]["summary.json"]  # another file's digest
    record.write_text(json.dumps(rec))
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 0, err
    assert (out_dir / "precious.txt").read_text() == "mine"
    assert (out_dir / "notes.md").read_text() == "also mine"


@pytest.mark.parametrize("name", ["paths.png", "summary.json", "trajectories.csv"])
def test_out_refuses_a_users_file_of_an_output_name(capsys, tmp_path, monkeypatch, name):
    def never(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(flatlab.run, "run_scenario", never)
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / name).write_bytes(b"the user's own")
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", out_dir)
    assert rc == 2 and out == ""
    line = one_line(err)
    assert f"{name} was not written there by flatlab" in line and "--out" in line
    assert _snapshot(out_dir) == {name: b"the user's own"} and no_leftovers(tmp_path)


def test_out_refuses_a_folder_of_an_output_name_before_writing(capsys, tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "out"
    (out_dir / "summary.json").mkdir(parents=True)
    (out_dir / "summary.json" / "inside.txt").write_text("x")
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and "summary.json was not written there by flatlab" in one_line(err)
    assert sorted(p.name for p in out_dir.iterdir()) == ["summary.json"]
    assert (out_dir / "summary.json" / "inside.txt").read_text() == "x"


def test_out_rechecks_the_folder_before_moving_anything(capsys, tmp_path, monkeypatch):
    path, out_dir = _first_run(capsys, tmp_path)
    real = flatlab.outputs.write_files

    def meanwhile(sc, result, folder, *a, **k):  # a user's file appears during the run
        names = real(sc, result, folder, *a, **k)
        (out_dir / "paths.png").write_bytes(b"drawn by hand")
        return names

    monkeypatch.setattr(flatlab.outputs, "write_files", meanwhile)
    before = _snapshot(out_dir)
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and "paths.png was not written there by flatlab" in one_line(err)
    before["paths.png"] = b"drawn by hand"
    assert _snapshot(out_dir) == before and no_leftovers(tmp_path)


def test_a_signal_after_the_outputs_are_in_says_so(capsys, tmp_path, monkeypatch):
    from flatlab.cli import Terminated

    def late(*a, **k):  # runs after the commit: the feasibility warnings
        raise Terminated

    monkeypatch.setattr(flatlab.metrics, "wheel_speed_warnings", late)
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "out"
    rc, _, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 143
    assert one_line(err) == f"flatlab: terminated (SIGTERM); the outputs in {out_dir} are complete"
    assert (out_dir / "summary.json").is_file() and no_leftovers(tmp_path)


def test_a_new_out_folder_gets_ordinary_permissions(capsys, tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "a" / "b" / "run"
    rc, _, _ = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 0
    mask = os.umask(0)
    os.umask(mask)
    assert out_dir.stat().st_mode & 0o777 == 0o777 & ~mask


def test_a_failed_write_leaves_nothing(capsys, tmp_path, monkeypatch):
    def broken(sc, result, folder, mc=None, doc=None, **options):
        (Path(folder) / "trajectories.csv").write_text("half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(flatlab.outputs, "write_files", broken)
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    out_dir = tmp_path / "deep" / "run"
    rc, out, err = run(capsys, "simulate", path, "--out", out_dir)
    assert rc == 2 and "No space left on device" in one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.toml"]


def test_large_runs_write_arrays_and_spread_figures(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(flatlab.outputs, "netcdf_available", lambda: False)  # the npz fallback
    rows = [SMALL.split("[[followers]]")[0]]
    for i in range(flatlab.outputs.CSV_MAX_ROBOTS + 1):
        rows.append(
            f'[[followers]]\nname = "f{i}"\ndistance = {0.5 + 0.01 * i}\n'
            f"bearing = 0.3\ngains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}\n"
        )
    path = tmp_path / "many.toml"
    path.write_text("\n".join(rows))
    out_dir = tmp_path / "out"
    rc, out, err = run(capsys, "simulate", path, "--json", "--out", out_dir)
    assert rc == 0, err
    names = {p.name for p in out_dir.iterdir()}
    assert "trajectories.npz" in names and "trajectories.csv" not in names
    assert {"paths.png", "tracking_errors.png", "formation_errors.png"} <= names
    data = np.load(out_dir / "trajectories.npz")
    assert data["x"].shape == (len(data["t"]), flatlab.outputs.CSV_MAX_ROBOTS + 2)
    assert list(data["names"][:2]) == ["leader", "f0"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_report_into_a_read_only_folder(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc, out, err = run(capsys, "report", "--out", ro / "reports")
        assert rc == 2 and "cannot write" in one_line(err)
    finally:
        ro.chmod(0o700)


def test_report_out_errors_are_clean(capsys, tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    rc, out, err = run(capsys, "report", "--out", blocker)
    assert rc == 2 and out == ""
    assert f"--out {blocker}: exists and is not a folder" in one_line(err)
    rc, out, err = run(capsys, "report", "--out", blocker / "sub")
    assert rc == 2 and "cannot write" in one_line(err)
    assert blocker.read_text() == "x"


# --- signals and pipes (the console script) ---------------------------------------------------

LONG = (
    "dt = 0.01\n"
    + leader(900.0, goal=(4.0, 2.0), x=(4.0, 4.0), y=(4.0, 4.0))
    + follower("a", distance=0.6, bearing=0.5, x=(4.0, 4.0), y=(4.0, 4.0))
    + "initial = [-0.6, 0.3, 0.0]\n"
)


@pytest.mark.parametrize(
    "sig, status, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_during_out_leaves_nothing(tmp_path, sig, status, word):
    path = tmp_path / "long.toml"
    path.write_text(LONG)
    out_dir = tmp_path / "new" / "run"
    proc = subprocess.Popen(
        [str(EXE), "simulate", str(path), "--out", str(out_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not list((tmp_path / "new").glob(".flatlab-*")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    assert list((tmp_path / "new").glob(".flatlab-*")), "the run never staged its output"
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 10
    assert proc.returncode == status, err
    assert one_line(err) == f"flatlab: {word} ({sig.name}); nothing written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


def test_a_closed_stdout_is_not_an_error(tmp_path):
    path = tmp_path / "small.toml"
    # 4 s keeps the plan within the wheels' limit, so stderr has no feasibility warning either
    path.write_text(BASE.replace("duration = 15.0", "duration = 4.0\ndt = 0.05"))
    for extra in ([], ["--json"]):
        proc = subprocess.run(
            f"'{EXE}' simulate '{path}' {' '.join(extra)} | head -1",
            shell=True,
            capture_output=True,
            text=True,
            timeout=120,
            executable="/bin/bash",
        )
        assert proc.stderr == "", proc.stderr
        assert len(proc.stdout.splitlines()) == 1
    proc = subprocess.run(
        ["/bin/bash", "-c", f"set -o pipefail; '{EXE}' simulate '{path}' --json | head -c 1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0 and proc.stderr == ""
