"""flatlab.plotting.montecarlo: histograms of a Monte Carlo sweep."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np

from flatlab.plotting.montecarlo import PANELS, log_bins, plot_monte_carlo


def test_log_bins_cover_the_finite_values():
    v = np.array([1e-6, 3e-4, 2e-2, np.inf, np.nan, 0.0])
    edges = log_bins(v, bins=10, floor=1e-9)
    assert len(edges) == 11
    assert edges[0] <= 1e-9 and edges[-1] >= 2e-2
    assert np.all(np.diff(np.log(edges)) > 0)
    same = log_bins(np.full(5, 0.1))
    assert same[0] < 0.1 < same[-1]


def _sweep(trials=50, robots=3, seed=0):
    rng = np.random.default_rng(seed)
    metrics = {key: 10 ** rng.uniform(-5, -2, (trials, robots)) for key, *_ in PANELS}
    metrics["max_wheel_speed"] = rng.uniform(3, 6, (trials, robots))
    if robots > 1:
        metrics["final_tracking_error"][0, 1] = np.inf  # a diverged trial is left out
    return SimpleNamespace(names=("leader", "f1", "f2"), metrics=metrics, trials=trials)


def test_one_panel_per_metric_one_histogram_per_robot():
    mc = _sweep()
    fig = plot_monte_carlo(mc, tolerance=(0.01, 0.05), title="t")
    axes = fig.axes
    assert len(axes) == len(PANELS)
    labels = [ax.get_xlabel() for ax in axes]
    assert labels == [label for _, label, *_ in PANELS]
    for ax, (key, _, followers, log) in zip(axes, PANELS, strict=True):
        assert ax.get_xscale() == ("log" if log else "linear")
        names = [t.get_text() for t in ax.get_legend().get_texts()]
        robots = ["f1", "f2"] if followers else ["leader", "f1", "f2"]
        assert names[: len(robots)] == robots
        assert len(ax.patches) == len(robots)  # one step histogram per robot
        if key in ("final_distance_error", "final_bearing_error"):
            assert names[-1].startswith("tolerance")
    plt.close(fig)


def test_no_followers():
    mc = _sweep(robots=1)
    mc.names = ("leader",)
    fig = plot_monte_carlo(mc)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert texts.count("no followers") == 2
    plt.close(fig)
