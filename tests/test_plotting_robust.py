"""Figures and summaries of the robustness study (flatlab.plotting.robust)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

import flatlab.paper as paper
from flatlab.params import RobotParams
from flatlab.plotting.robust import (
    QUANTITIES,
    errors_at,
    percentile_bands,
    plot_cruise_errors,
    plot_error_histograms,
    plot_friction_runs,
    plot_percentile_bands,
    plot_robustness_cost,
    plot_sensitivity,
    time_bands,
    worst_case,
)
from flatlab.robust import (
    Integral,
    MonteCarloResult,
    RobustSetup,
    Uncertainty,
    simulate_robust,
)

FRICTION = RobotParams(viscous=0.005, coulomb=0.01)


@pytest.fixture(scope="module")
def setup():
    return RobustSetup(paper.formation(), true=FRICTION, duration=2.0,
                       uncertainty=Uncertainty(r=0.02, m=0.1), pose_noise=(0.001, 0.001, 0.002))


@pytest.fixture(scope="module")
def runs(setup):
    """Two recorded 4-trial runs (PD, PID) of a 2 s piece of the paper's formation."""
    from dataclasses import replace

    return {"PD": simulate_robust(setup, 4, seed=1),
            "PID": simulate_robust(replace(setup, integral=Integral((1.0, 4.0))), 4, seed=1)}


@pytest.fixture(scope="module")
def sweeps(runs):
    return {k: MonteCarloResult(r.names, 1, r.metrics) for k, r in runs.items()}


def lines_with_label(ax, text):
    return [ln for ln in ax.get_lines() if text in str(ln.get_label())]


# --- summaries --------------------------------------------------------------------------------


def test_worst_case_takes_followers_for_formation_errors():
    metrics = {"final_tracking_error": np.array([[3.0, 1.0, 2.0], [0.5, 4.0, -6.0]]),
               "final_bearing_error": np.array([[9.0, 1.0, -2.0], [9.0, 0.1, 0.2]])}
    np.testing.assert_array_equal(worst_case(metrics, "final_tracking_error"), [3.0, 6.0])
    # the leader's column is ignored for distance/bearing (it is 0 in real runs)
    np.testing.assert_array_equal(worst_case(metrics, "final_bearing_error"), [2.0, 0.2])


def test_percentile_bands_over_trials():
    x = np.arange(20.0).reshape(2, 10)  # 2 samples, 10 trials
    b = percentile_bands(x, (0, 50, 100))
    assert b.shape == (3, 2)
    np.testing.assert_allclose(b[:, 0], [0.0, 4.5, 9.0])
    np.testing.assert_allclose(b[:, 1], [10.0, 14.5, 19.0])


def test_time_bands_of_a_recorded_run(runs):
    res = runs["PD"]
    bands = time_bands(res, q=(5, 50, 95))
    assert set(bands) == {"t"} | set(QUANTITIES)
    np.testing.assert_array_equal(bands["t"], res.t)
    for name in QUANTITIES:
        assert bands[name].shape == (3, len(res.t))
        assert np.all(bands[name][0] <= bands[name][1] + 1e-15)
        assert np.all(bands[name][1] <= bands[name][2] + 1e-15)
    worst_track = res.tracking_error.max(axis=-1)  # (n, trials)
    np.testing.assert_allclose(bands["tracking_error"][1], np.median(worst_track, axis=1))
    worst_bearing = np.abs(res.bearing_error[..., 1:]).max(axis=-1)
    np.testing.assert_allclose(bands["bearing_error"][1], np.median(worst_bearing, axis=1))


def test_time_bands_need_histories(setup):
    res = simulate_robust(setup, 2, record=False)
    with pytest.raises(ValueError, match="record=True"):
        time_bands(res)
    with pytest.raises(ValueError, match="record=True"):
        errors_at(res, 1.0)
    with pytest.raises(ValueError, match="quantity must be one of"):
        time_bands(simulate_robust(setup, 1), quantities=("speed",))


def test_errors_at_picks_the_nearest_sample(runs):
    res = runs["PD"]
    e = errors_at(res, 1.004, trial=2)
    k = int(np.argmin(np.abs(res.t - 1.004)))
    assert e["t"] == pytest.approx(res.t[k]) and e["t"] == pytest.approx(1.0)
    np.testing.assert_array_equal(e["tracking_error"], res.tracking_error[k, 2])
    np.testing.assert_array_equal(e["bearing_error"], res.bearing_error[k, 2])
    assert e["distance_error"][0] == 0.0  # the leader


# --- figures ----------------------------------------------------------------------------------


def test_plot_cruise_errors(runs):
    fig = plot_cruise_errors(runs, expected=0.04)
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "t (s)" and "(mm)" in ax.get_ylabel()
    assert len(lines_with_label(ax, "PD")) == 1 and len(lines_with_label(ax, "PID")) == 1
    (ref,) = lines_with_label(ax, "40.0 mm")
    np.testing.assert_allclose(ref.get_ydata(), 40.0)
    res = runs["PD"]
    y = lines_with_label(ax, "PD")[0].get_ydata()
    np.testing.assert_allclose(y, 1e3 * (res.reference[:, 0, 0, 0, 0] - res.state[:, 0, 0, 0]))


def test_plot_friction_runs(runs):
    fig = plot_friction_runs(runs, planned_heading=0.32, t_arrival=1.5)
    axes = fig.axes
    assert len(axes) == 4
    assert "mm" in axes[0].get_ylabel() and axes[0].get_yscale() == "log"
    assert "heading" in axes[1].get_ylabel() and "(rad)" in axes[1].get_ylabel()
    assert "distance" in axes[2].get_ylabel() and "bearing" in axes[3].get_ylabel()
    assert axes[2].get_xlabel() == axes[3].get_xlabel() == "t (s)"
    # one line per run in the leader panels, one per run and follower in the formation panels
    assert len(lines_with_label(axes[1], "PD")) == 1
    assert len(lines_with_label(axes[3], "PID, follower")) == 2
    assert lines_with_label(axes[1], "planned heading")
    legend = [t.get_text() for t in axes[3].get_legend().get_texts()]
    assert legend == ["follower1", "follower2"]


def test_plot_sensitivity(runs):
    m = runs["PD"].metrics
    one = {k: v[:1] for k, v in m.items()}
    other = {k: 2 * v[1:2] for k, v in m.items()}
    fig = plot_sensitivity({"r": {-0.2: one, 0.2: other}, "m": {0.2: one}}, baseline=one)
    axes = [ax for ax in fig.axes if ax.get_title()]
    assert len(axes) == 6
    titles = [ax.get_title() for ax in axes]
    assert titles[0] == "final tracking error" and titles[-1] == "max bearing error"
    ax = axes[0]
    heights = [p.get_height() for p in ax.patches]
    assert len(heights) == 4  # 2 parameters x 2 levels
    assert heights[0] == pytest.approx(1e3 * worst_case(one, "final_tracking_error")[0])
    assert heights[2] == pytest.approx(1e3 * worst_case(other, "final_tracking_error")[0])
    assert np.isnan(heights[1])  # m was not run at -20 %
    assert [t.get_text() for t in axes[3].get_xticklabels()] == ["r", "m"]  # bottom row
    assert lines_with_label(ax, "exact model")
    legend = fig.legends[0]
    assert {"-20 %", "+20 %", "exact model"} == {t.get_text() for t in legend.get_texts()}


def test_plot_percentile_bands(runs):
    bands = {k: time_bands(r) for k, r in runs.items()}
    fig = plot_percentile_bands(bands, tolerance={"bearing_error": 0.05}, t_arrival=1.0)
    assert len(fig.axes) == 3
    for ax, name in zip(fig.axes, QUANTITIES, strict=True):
        assert QUANTITIES[name][1] in ax.get_ylabel()
        assert len(ax.collections) == 2  # one band per run
        assert ax.get_xlabel() == "t (s)"
    np.testing.assert_allclose(lines_with_label(fig.axes[2], "tolerance")[0].get_ydata(), 0.05)
    med = lines_with_label(fig.axes[0], "PD")[0].get_ydata()
    np.testing.assert_allclose(med, 1e3 * np.maximum(bands["PD"]["tracking_error"][1], 1e-12))


def test_plot_error_histograms(sweeps):
    fig = plot_error_histograms(sweeps, tolerance=(0.01, 0.05))
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert ax.get_xscale() == "log" and ax.get_ylabel() == "trials"
        counts = [p.get_height() for p in ax.patches]
        assert sum(counts) == pytest.approx(2 * 4)  # two sweeps of four trials
    assert "(m)" in fig.axes[0].get_xlabel() and "(rad)" in fig.axes[1].get_xlabel()
    assert lines_with_label(fig.axes[1], "tolerance")


def test_plot_robustness_cost(sweeps):
    fig = plot_robustness_cost(sweeps, wheel_speed_max=20.0)
    ax_wheel, ax_effort = fig.axes
    assert "rad/s" in ax_wheel.get_ylabel() and "effort" in ax_effort.get_ylabel()
    assert [t.get_text() for t in ax_wheel.get_xticklabels()] == ["PD", "PID"]
    assert ax_effort.get_yscale() == "log"
    assert ax_wheel.get_ylim()[1] == pytest.approx(22.0)
    assert lines_with_label(ax_wheel, "wheel-speed limit")
    # the median line of each box is the median of the worst robot per trial
    medians = [ln for ln in ax_wheel.get_lines() if ln.get_color() == "k"]
    expected = [np.median(worst_case(mc.metrics, "max_wheel_speed")) for mc in sweeps.values()]
    np.testing.assert_allclose([ln.get_ydata()[0] for ln in medians], expected)
