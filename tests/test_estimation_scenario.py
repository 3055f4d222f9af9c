"""``[sensors]`` and ``[estimator]`` in scenario files: loading, bad input, outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatlab.errors import ScenarioError
from flatlab.run import build_setup, robust_setup, run_scenario, summary
from flatlab.scenario import loads_scenario
from flatlab.sim.estimation import Estimation
from flatlab.sim.loop import run, sweep

ROOT = Path(__file__).resolve().parents[1]

BASE = """
duration = 6.0
[leader]
start = [0.0, 0.0]
goal = [0.8, 0.3]
gains = { x = [9.0, 6.0], y = [9.0, 6.0] }
[[followers]]
name = "f1"
distance = 0.3
bearing = 2.5
gains = { x = [9.0, 6.0], y = [9.0, 6.0] }
[plant]
model = "dynamic"
"""
SENSORS = """
[sensors]
pose = { rate = 10.0, std = [0.02, 0.02, 0.02] }
odometry = { std = 0.02 }
gyro = { std = 0.01, bias = 0.0 }
"""


def _load(text: str):
    return loads_scenario(text, source="test.toml")


def test_the_tables_become_the_sampled_loops_estimation():
    sc = _load(BASE + SENSORS + '[estimator]\nkind = "ekf"\ninitial_std = [0.01, 0.01, 0.05]\n')
    est = robust_setup(sc).estimation
    assert est == Estimation(kind="ekf", fix_rate=10.0, fix_std=(0.02, 0.02, 0.02),
                             odometry_std=0.02, gyro_std=0.01, gyro_bias=0.0,
                             initial_std=(0.01, 0.01, 0.05))


def test_sensors_without_an_estimator_give_the_law_the_held_fix():
    sc = _load(BASE + SENSORS)
    assert robust_setup(sc).estimation.kind == "none"
    assert robust_setup(_load(BASE)).estimation is None


def test_defaults_of_each_sensor():
    sc = _load(BASE + "[sensors]\npose = { rate = 5.0 }\n[estimator]\n")
    est = robust_setup(sc).estimation
    assert (est.kind, est.fix_rate, est.fix_std, est.odometry_std, est.gyro_std,
            est.gyro_bias) == ("ekf", 5.0, (0.02, 0.02, 0.02), 0.02, 0.01, 0.0)


@pytest.mark.parametrize("extra, key", [
    ("[sensors]\npose = { rate = 0.0 }\n", "sensors.pose.rate"),
    ("[sensors]\npose = { rate = -3 }\n", "sensors.pose.rate"),
    ("[sensors]\npose = { rate = 101.0 }\n", "sensors.pose.rate"),  # above 1/dt = 100 Hz
    ("[sensors]\npose = { rate = true }\n", "sensors.pose.rate"),
    ("[sensors]\npose = { std = [0.02, -1e-3, 0.02] }\n", "sensors.pose.std[1]"),
    ("[sensors]\npose = { std = [0.02, 0.02] }\n", "sensors.pose.std"),
    ("[sensors]\npose = { std = [0.0, 0.02, 0.02] }\n[estimator]\n", "sensors.pose.std[0]"),
    ("[sensors]\nodometry = { std = 1.0 }\n", "sensors.odometry.std"),
    ("[sensors]\nodometry = { std = -0.1 }\n", "sensors.odometry.std"),
    ("[sensors]\ngyro = { std = nan }\n", "sensors.gyro.std"),
    ("[sensors]\ngyro = { bias = inf }\n", "sensors.gyro.bias"),
    ("[sensors]\ngyro = { sdt = 0.1 }\n", "sensors.gyro.sdt"),
    ("[sensors]\nlidar = { rate = 1 }\n", "sensors.lidar"),
    ("[sensors]\npose = 3\n", "sensors.pose"),
    ("[estimator]\nkind = 'ekf'\n", "estimator"),  # no sensor to estimate from
    (SENSORS + "[estimator]\nkind = 'ukf'\n", "estimator.kind"),
    (SENSORS + "[estimator]\nkind = 'kalman'\n", "estimator.kind"),
    (SENSORS + "[estimator]\ninitial_std = [0.0, 0.1, 0.1]\n", "estimator.initial_std[0]"),
    (SENSORS + "[noise]\npose = [0.01, 0.01, 0.01]\n", "noise.pose"),
])
def test_bad_sensing_names_its_key(extra, key):
    with pytest.raises(ScenarioError) as err:
        _load(BASE + extra)
    assert err.value.key == key, str(err.value)
    assert "\n" not in str(err.value)


def test_the_kinematic_plant_refuses_sensors():
    with pytest.raises(ScenarioError) as err:
        _load(BASE.replace('"dynamic"', '"kinematic"') + SENSORS)
    assert err.value.key == "sensors" and "dynamic" in str(err.value)


def test_the_json_and_the_sweep_report_the_estimate():
    sc = _load(BASE + SENSORS + "[estimator]\n[monte_carlo]\ntrials = 4\nseed = 5\n")
    fm, res = run_scenario(sc)
    doc = summary(sc, res)
    for row in doc["robots"]:
        # the EKF's RMS position error below the fixes' own (sqrt(2) x 2 cm = 28 mm)
        assert 0 < row["rms_estimation_error"] <= row["max_estimation_error"]
        assert row["rms_estimation_error"] < 0.028
        assert row["mean_nees"] > 0
    setup = build_setup(sc)
    mc = sweep(setup, 4)
    stats = mc.to_json()["robots"]
    for key in ("rms_estimation_error", "max_estimation_error", "mean_nees"):
        assert key in stats[0]
    # the single run is trial 0 of the sweep, estimate included
    for i, row in enumerate(doc["robots"]):
        assert row["rms_estimation_error"] == mc.metrics["rms_estimation_error"][0, i]
        assert row["mean_nees"] == mc.metrics["mean_nees"][0, i]


def test_held_fix_has_no_nees_and_tracks_worse_than_the_filter():
    held = run(build_setup(_load(BASE + SENSORS)))
    ekf = run(build_setup(_load(BASE + SENSORS + "[estimator]\n")))
    assert "mean_nees" not in held.metrics
    # same seed, same sensor noise: the filter's estimate is better than the held fix
    assert np.all(ekf.metrics["rms_estimation_error"] < held.metrics["rms_estimation_error"])


def test_the_cli_prints_and_writes_the_estimate(tmp_path):
    path = tmp_path / "est.toml"
    path.write_text(BASE + SENSORS + "[estimator]\n")
    env_py = sys.executable
    out = subprocess.run([env_py, "-m", "flatlab.cli", "simulate", str(path)],
                         capture_output=True, text=True, check=True).stdout
    assert "rms est err [m]" in out and "mean NEES" in out
    doc = json.loads(subprocess.run([env_py, "-m", "flatlab.cli", "simulate", str(path),
                                     "--json"], capture_output=True, text=True,
                                    check=True).stdout)
    assert {"rms_estimation_error", "max_estimation_error", "mean_nees"} <= set(doc["robots"][0])


def test_a_bad_sensor_from_a_file_exits_2_with_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + "[sensors]\npose = { rate = 1e6 }\n")
    proc = subprocess.run([sys.executable, "-m", "flatlab.cli", "simulate", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "sensors.pose.rate" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_the_example_runs():
    from flatlab.scenario import load_scenario

    sc = load_scenario(ROOT / "examples" / "estimation.toml")
    _, res = run_scenario(sc)
    assert np.all(res.metrics["rms_estimation_error"] < 0.028)


def test_the_mujoco_plant_runs_on_the_estimate():
    pytest.importorskip("mujoco", reason="needs 'flatlab[mujoco]'")
    text = (ROOT / "examples" / "paper_mujoco.toml").read_text().replace(
        "duration = 15.0", "duration = 4.0")
    sc = _load(text + SENSORS + "[estimator]\n")
    _, res = run_scenario(sc)
    # 10 Hz fixes of 2 cm: the estimate stays well inside the fixes' own 28 mm (RMS)
    assert np.all(res.metrics["rms_estimation_error"] < 0.028)
    assert np.all(np.isfinite(res.metrics["mean_nees"]))


@pytest.mark.parametrize("kind", ["ekf", "none"])
def test_out_writes_the_estimate_beside_the_pose(tmp_path, kind):
    import csv

    path = tmp_path / "est.toml"
    path.write_text(BASE + SENSORS + f"[estimator]\nkind = '{kind}'\n")
    subprocess.run([sys.executable, "-m", "flatlab.cli", "simulate", str(path), "--out",
                    str(tmp_path / "out")], capture_output=True, text=True, check=True)
    rows = list(csv.reader(open(tmp_path / "out" / "trajectories.csv")))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    for name in ("leader", "f1"):
        x, xe = head.index(f"{name}.x [m]"), head.index(f"{name}.x_est [m]")
        nees = data[:, head.index(f"{name}.nees [1]")]
        # the estimate is near the pose (10 Hz fixes of 2 cm; the CSV rounds to 1e-9 m)
        assert 0 < np.abs(data[:, x] - data[:, xe]).max() < 0.1
        assert np.all(np.isnan(nees)) if kind == "none" else np.all(nees >= 0)
