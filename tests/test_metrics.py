"""Error measures and per-robot summaries."""

from __future__ import annotations

import numpy as np
import pytest
from scenarios import FOLLOWER_KEYS, ROBOT_KEYS

from flatlab import paper
from flatlab.metrics import final_max_rms, robot_summaries
from flatlab.simulate import FormationResult, simulate_formation

FOLLOWER = FOLLOWER_KEYS | {"leader"}


def test_final_max_rms_of_known_values():
    x = np.array([[3.0, -1.0], [-4.0, 2.0], [0.0, -2.0]])
    fin, mx, rms = final_max_rms(x)
    np.testing.assert_array_equal(fin, [0.0, 2.0])
    np.testing.assert_array_equal(mx, [4.0, 2.0])
    np.testing.assert_allclose(rms, [np.sqrt(25 / 3), np.sqrt(3.0)])


def test_final_max_rms_along_another_axis():
    x = np.array([[3.0, -4.0, 1.0]])
    fin, mx, rms = final_max_rms(x, axis=1)
    assert fin.tolist() == [1.0] and mx.tolist() == [4.0]
    assert rms[0] == pytest.approx(np.sqrt(26 / 3))


def test_final_max_rms_uses_magnitudes():
    fin, mx, rms = final_max_rms(-np.ones(5))
    assert fin == mx == rms == 1.0


def _fake(guarded, t=None, batch=False):
    """A two-level chain leader -> a -> b with hand-made arrays (n = 4)."""
    t = np.array([0.0, 1.0, 2.0, 3.0]) if t is None else t
    n, R = len(t), 3
    state = np.zeros((n, R, 4))
    state[-1] = [[1.0, 2.0, 0.3, 0.0], [0.5, 1.5, 0.2, 0.0], [0.1, 1.0, 0.1, 0.0]]
    err = np.array([[0.1, 0.3, 0.5], [0.2, 0.1, 0.4], [0.0, 0.2, 0.3], [0.1, 0.0, 0.2]])
    dist = np.array([[0, 0.05, -0.2], [0, 0.02, 0.1], [0, -0.01, 0.05], [0, 0.001, -0.002]])
    bear = np.array([[0, -0.3, 0.4], [0, 0.2, 0.1], [0, 0.01, -0.02], [0, 0.003, 0.004]])
    arrays = {
        "state": state,
        "error": np.stack([err, np.zeros_like(err)], -1),  # |F_d - F| = err
        "distance_error": dist,
        "bearing_error": bear,
        "guarded": np.asarray(guarded, bool),
    }
    if batch:  # trial 1 is the data above, trial 0 something else
        arrays = {k: np.stack([np.full_like(a, 7), a], axis=1) for k, a in arrays.items()}
    shape = arrays["guarded"].shape
    return FormationResult(
        t=t,
        inputs=np.zeros(shape + (2,)),
        reference=np.zeros(shape + (2, 3)),
        wheel_speeds=np.zeros(shape + (2,)),
        clipped=np.zeros(shape, bool),
        names=("leader", "a", "b"),
        parent=np.array([-1, 0, 1]),
        **arrays,
    )


NO_GUARD = np.zeros((4, 3), bool)


def test_robot_summaries_roles_leaders_and_keys():
    rows = robot_summaries(_fake(NO_GUARD))
    assert [r["name"] for r in rows] == ["leader", "a", "b"]
    assert [r["role"] for r in rows] == ["leader", "follower", "follower"]
    assert "leader" not in rows[0] and "final_distance_error" not in rows[0]
    assert rows[1]["leader"] == "leader" and rows[2]["leader"] == "a"
    for r in rows:
        assert ROBOT_KEYS <= set(r) and "guard_time" in r
    for r in rows[1:]:
        assert FOLLOWER <= set(r)


def test_robot_summaries_values():
    rows = robot_summaries(_fake(NO_GUARD))
    assert rows[0]["final_pose"] == [1.0, 2.0, 0.3]
    assert rows[2]["final_pose"] == [0.1, 1.0, 0.1]
    assert rows[2]["final_tracking_error"] == pytest.approx(0.2)
    assert rows[2]["max_tracking_error"] == pytest.approx(0.5)
    assert rows[2]["rms_tracking_error"] == pytest.approx(np.sqrt((0.25 + 0.16 + 0.09 + 0.04) / 4))
    assert rows[1]["final_distance_error"] == pytest.approx(0.001)
    assert rows[2]["final_distance_error"] == pytest.approx(-0.002)  # signed, not |.|
    assert rows[1]["final_bearing_error"] == pytest.approx(0.003)
    assert rows[1]["max_distance_error"] == pytest.approx(0.05)
    assert rows[2]["max_distance_error"] == pytest.approx(0.2)
    assert rows[1]["max_bearing_error"] == pytest.approx(0.3)
    for r in rows:
        for k, v in r.items():
            assert isinstance(v, str | float | list), (k, type(v))


def test_guard_time_counts_the_steps_starting_at_guarded_samples():
    # forward rectangles (flatlab.summary): a sample's guard holds over the step after it
    g = np.zeros((4, 3), bool)
    g[:, 0] = True  # leader guarded throughout: the whole duration
    g[[1, 2], 1] = True  # a: two samples, two steps of 1 s
    g[3, 2] = True  # b: only the last sample, which starts no step
    rows = robot_summaries(_fake(g))
    assert [r["guard_time"] for r in rows] == pytest.approx([3.0, 2.0, 0.0])


def test_guard_time_with_a_short_last_step():
    t = np.array([0.0, 0.5, 1.0, 1.2])
    g = np.zeros((4, 3), bool)
    g[2, 1] = True
    rows = robot_summaries(_fake(g, t=t))
    assert rows[1]["guard_time"] == pytest.approx(0.2)
    assert rows[0]["guard_time"] == 0.0


def test_robot_summaries_pick_a_trial():
    plain = robot_summaries(_fake(NO_GUARD))
    picked = robot_summaries(_fake(NO_GUARD, batch=True), trial=1)
    assert picked == plain
    other = robot_summaries(_fake(NO_GUARD, batch=True), trial=0)
    assert other[1]["final_tracking_error"] == pytest.approx(7 * np.sqrt(2))  # error (7, 7)


def test_robot_summaries_of_a_simulation():
    res = simulate_formation(paper.formation(), initial=paper.table2_initial_poses(), dt=0.05)
    rows = robot_summaries(res)
    for i, r in enumerate(rows):
        assert r["final_tracking_error"] == pytest.approx(float(res.final_error[i]))
        assert r["max_tracking_error"] == pytest.approx(float(res.max_error[i]))
        assert r["rms_tracking_error"] == pytest.approx(float(res.rms_error[i]))
        assert r["final_pose"] == pytest.approx(res.state[-1, i, :3].tolist())
        assert 0.0 <= r["guard_time"] <= 15.0
    assert rows[1]["final_bearing_error"] == pytest.approx(float(res.bearing_error[-1, 1]))
    assert rows[0]["guard_time"] > 0.0  # the leader starts and ends at rest
