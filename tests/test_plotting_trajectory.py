"""Figure helpers of flatlab.plotting.trajectory: figures, axes labels and lines."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

import flatlab.paper as paper
from flatlab.params import RobotParams
from flatlab.plotting.trajectory import (
    draw_robot,
    plot_flat_trajectory,
    plot_formation_snapshots,
    plot_paths_with_headings,
    plot_speed_profiles,
    plot_wheel_speeds,
)
from flatlab.simulate import simulate_formation
from flatlab.trajectory import rest_to_rest


@pytest.fixture(scope="module")
def plans():
    return {
        "quintic": paper.leader_trajectory(),
        "degree 7": paper.leader_trajectory(heading0=0.0, headingf=0.0),
    }


@pytest.fixture(scope="module")
def formation_result(paper_formation_run):
    return paper_formation_run


def test_draw_robot_points_along_heading():
    fig, ax = plt.subplots()
    patch = draw_robot(ax, 1.0, 2.0, math.pi / 2, size=0.1)
    xy = patch.get_xy()
    nose = xy[0]
    np.testing.assert_allclose(nose, [1.0, 2.06], atol=1e-12)
    # rear corners symmetric about the heading axis, behind the centre
    np.testing.assert_allclose(xy[1][1], xy[2][1], atol=1e-12)
    assert xy[1][1] < 2.0
    assert patch in ax.patches


def test_formation_snapshots(formation_result):
    times = (0.0, 7.5, 15.0)
    fig = plot_formation_snapshots(formation_result, times, title="snap")
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert ax.get_title() == "snap"
    n_robots = len(formation_result.names)
    labels = [line.get_label() for line in ax.get_lines()]
    for name in formation_result.names:
        assert name in labels and f"{name} reference" in labels
    # one path + one reference per robot, one link per follower and instant
    assert len(ax.get_lines()) == 2 * n_robots + (n_robots - 1) * len(times)
    assert len(ax.patches) == n_robots * len(times)
    assert [t.get_text() for t in ax.texts] == ["t = 0 s", "t = 7.5 s", "t = 15 s"]
    # the last robot triangles sit at the final poses
    final = formation_result.state[-1]
    centres = [p.get_xy()[:3].mean(axis=0) for p in ax.patches[-n_robots:]]
    for i, c in enumerate(centres):
        # the triangle's centroid lies 0.2/3 of its size behind the pose (default size 0.06 m)
        assert np.hypot(*(c - final[i, :2])) == pytest.approx(0.2 / 3 * 0.06)


def test_formation_snapshots_batch_trial(formation_result):
    poses = paper.table2_initial_poses()
    batch = simulate_formation(paper.formation(), initial=np.stack([poses, poses]), dt=0.05)
    fig = plot_formation_snapshots(batch, (0.0, 15.0), trial=1)
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_xydata(),
                               formation_result.state[:, 0, :2], atol=1e-12)


def test_flat_trajectory_rows_and_labels(plans):
    fig = plot_flat_trajectory(plans["quintic"], samples=101, title="Fig. 2 (reproduced)")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 6
    assert fig.axes[0].get_ylabel() == "$F_1 = x$ (m)"
    assert fig.axes[3].get_ylabel() == "$F_2 = y$ velocity (m/s)"
    assert fig.axes[5].get_ylabel() == "$F_2 = y$ acceleration (m/s$^2$)"
    assert fig.axes[-1].get_xlabel() == "t (s)"
    assert fig.axes[0].get_xlim() == (0.0, 15.0)
    assert fig._suptitle.get_text() == "Fig. 2 (reproduced)"
    x = fig.axes[0].get_lines()[0].get_ydata()
    assert x[0] == pytest.approx(0.0, abs=1e-12) and x[-1] == pytest.approx(1.5)


def test_flat_trajectory_rejects_too_few_samples(plans):
    with pytest.raises(ValueError, match="samples"):
        plot_flat_trajectory(plans["quintic"], samples=1)


def test_paths_with_headings(plans):
    fig = plot_paths_with_headings(plans, arrows=5, samples=51)
    assert isinstance(fig, Figure)
    ax, axh = fig.axes[:2]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert axh.get_xlabel() == "t (s)" and axh.get_ylabel() == r"heading $\theta$ (rad)"
    assert [line.get_label() for line in ax.get_lines()] == list(plans)
    assert len(ax.collections) == 2  # one quiver per plan
    quintic_heading = axh.get_lines()[0].get_ydata()
    np.testing.assert_allclose(quintic_heading, math.atan2(0.5, 1.5), atol=1e-9)
    septic_heading = axh.get_lines()[1].get_ydata()
    assert abs(septic_heading[0]) < 1e-9 and abs(septic_heading[-1]) < 1e-9
    # the arrow tips are inside the view
    x0, x1 = ax.get_xlim()
    assert x1 >= 1.5 + 0.08 * math.cos(math.atan2(0.5, 1.5)) - 1e-9 and x0 <= 0.0


def test_paths_without_heading_panel(plans):
    fig = plot_paths_with_headings(plans, heading_panel=False, samples=21)
    assert len(fig.axes) == 1


def test_speed_profiles(plans):
    fig = plot_speed_profiles(plans, samples=101)
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == [
        r"$v$ (m/s)", r"$\omega$ (rad/s)", r"$\bar u$ (m/s$^2$)"
    ]
    assert all(a.get_xlabel() == "t (s)" for a in axes)
    assert all(len(a.get_lines()) == len(plans) for a in axes)
    v = axes[0].get_lines()[0].get_ydata()
    assert v.max() == pytest.approx(1.875 * math.hypot(1.5, 0.5) / 15, rel=1e-3)
    np.testing.assert_allclose(axes[1].get_lines()[0].get_ydata(), 0.0, atol=1e-9)


def test_wheel_speeds_and_limit():
    params = RobotParams()
    fast = rest_to_rest([0, 0], [1.5, 0.5], 1.0)
    fig = plot_wheel_speeds({"fast": fast}, params, samples=201)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "t (s)" and ax.get_ylabel() == "wheel speed (rad/s)"
    lines = ax.get_lines()
    assert len(lines) == 4  # right, left, +limit, -limit
    assert lines[0].get_label() == "fast" and lines[2].get_label() == "limit"
    assert lines[2].get_ydata()[0] == params.wheel_speed_max
    assert lines[0].get_ydata().max() > params.wheel_speed_max


def test_wheel_speeds_without_limit():
    params = RobotParams(wheel_speed_max=math.inf)
    fig = plot_wheel_speeds({"paper": paper.leader_trajectory()}, params, samples=51)
    assert len(fig.axes[0].get_lines()) == 2
