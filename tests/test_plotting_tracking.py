"""Figure helpers of flatlab.plotting.tracking: each returns a labelled figure."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from flatlab import paper, sweeps
from flatlab.plotting.tracking import (
    plot_closed_loop,
    plot_controllability,
    plot_error_decay,
    plot_error_poles,
    plot_guarded_start,
    plot_open_loop,
    plot_pd_root_locus,
    plot_pole_sweep,
    plot_saturation,
    plot_turn_rate_vs_speed,
    plot_v_floor_transients,
)
from flatlab.simulate import simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains


@pytest.fixture(scope="module")
def gains():
    g = paper.GAINS["leader"].value
    return FlatGains.from_pairs(g["x"], g["y"])


@pytest.fixture(scope="module")
def traj():
    return paper.leader_trajectory()


@pytest.fixture(scope="module")
def run(traj, gains):
    return simulate_tracking(traj, gains, initial=[0.0, 0.0, 0.8])


@pytest.fixture(scope="module")
def sweep_pair():
    free = sweeps.pole_sweep([-1.0, -3.0], duration=4.0, config=ControllerConfig(omega_max=np.inf))
    sat = sweeps.pole_sweep(
        [-1.0, -3.0], duration=4.0, config=ControllerConfig(omega_max=np.inf, saturate_wheels=True)
    )
    return free, sat


def _labels(fig):
    return [ax.get_xlabel() for ax in fig.axes], [ax.get_ylabel() for ax in fig.axes]


def test_turn_rate_vs_speed():
    v = np.logspace(-3, 0, 50)
    fig = plot_turn_rate_vs_speed(v, 0.01 / v, {"a": np.minimum(0.01 / v, 1.0)}, v_floors=[0.01])
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "m/s" in ax.get_xlabel() and "rad/s" in ax.get_ylabel()
    assert len(ax.get_legend().get_texts()) == 2


def test_guarded_start(run, gains):
    raw = sweeps.unguarded_turn_rate(run, gains)
    fig = plot_guarded_start(run, raw, path_heading=0.32, v_floor=0.01, t_max=2.0)
    xl, yl = _labels(fig)
    assert len(fig.axes) == 4
    assert xl[2] == xl[3] == "t (s)"
    assert any("rad/s" in y for y in yl) and any("mm" in y for y in yl)
    assert fig.axes[0].get_xlim()[1] <= 2.2


def test_v_floor_transients(traj, gains):
    runs = {
        f"{vf}": simulate_tracking(
            traj, gains, initial=[0, 0, 0], duration=2.0, config=ControllerConfig(v_floor=vf)
        )
        for vf in (0.01, 0.05)
    }
    fig = plot_v_floor_transients(runs, t_max=2.0, path_heading=0.32)
    assert len(fig.axes) == 4
    assert len(fig.axes[0].get_lines()) == 2


def test_controllability(traj):
    lin = sweeps.frozen_linearisations(traj, np.linspace(0, 15, 31))
    fig = plot_controllability(lin)
    assert len(fig.axes) == 2
    assert fig.axes[1].get_yscale() == "log"
    # the two rest points are marked as rank deficient
    marked = fig.axes[1].get_lines()[1]
    assert len(marked.get_xdata()) == 2


def test_open_loop_has_reproduced_title(traj):
    run = sweeps.open_loop_run(trajectory=traj, initial_heading=0.5)
    fig = plot_open_loop(run, paper_end=paper.OPEN_LOOP_END.value)
    assert "Fig. 3 (reproduced)" in fig._suptitle.get_text()
    xl, yl = _labels(fig)
    assert xl == ["t (s)", "t (s)"] and all("(m)" in y for y in yl)


def test_closed_loop_has_reproduced_title(run):
    fig = plot_closed_loop(run)
    assert "Fig. 4 (reproduced)" in fig._suptitle.get_text()
    assert len(fig.axes) == 4
    assert all("(m)" in ax.get_ylabel() for ax in fig.axes)


def test_error_decay(run, gains):
    pred = sweeps.error_prediction(run, gains)
    fig = plot_error_decay(pred)
    assert all(ax.get_yscale() == "log" for ax in fig.axes)
    assert fig.axes[0].get_ylim()[0] == pytest.approx(1e-10)


def test_error_poles_and_root_locus(gains):
    fig = plot_error_poles({"x": gains.x.closed_loop_tf(), "y": gains.y.closed_loop_tf()})
    assert "Re" in fig.axes[0].get_xlabel()
    fig = plot_pd_root_locus({"x": gains.x, "y": gains.y, "z": gains.x})
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 3
    assert all(len(ax.get_legend().get_texts()) == 1 for ax in visible)


def test_pole_sweep_and_saturation(sweep_pair):
    free, sat = sweep_pair
    fig = plot_pole_sweep(free, limited=sat)
    assert fig.axes[0].get_xscale() == "log"
    assert "rad/s" in fig.axes[0].get_xlabel()
    assert "(s)" in fig.axes[0].get_ylabel()
    fig = plot_saturation(free, sat, index=-1, wheel_speed_max=20.0, t_max=2.0)
    assert len(fig.axes) == 2 and fig.axes[1].get_yscale() == "log"
    assert "-3" in fig._suptitle.get_text()
