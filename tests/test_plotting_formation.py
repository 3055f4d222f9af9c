"""Formation figures (flatlab.plotting.formation) and the open-loop formation data behind them."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from flatlab import paper, simulate_formation
from flatlab.plotting import formation as plotting_formation
from flatlab.plotting.formation import (
    plot_flat_tracking,
    plot_formation_overview,
    plot_paths_compare,
    plot_reference_trajectories,
    plot_separation_errors,
    plot_table2_check,
)
from flatlab.simulate import (
    OpenLoopFormation,
    open_loop_formation,
    simulate_open_loop,
    slot_trajectories,
)
from flatlab.trajectory import PolynomialTrajectory, heading_at_rest


@pytest.fixture(scope="module")
def formation():
    return paper.formation()


@pytest.fixture(scope="module")
def closed_loop(paper_formation_run):
    return paper_formation_run


@pytest.fixture(scope="module")
def open_loop(formation):
    init = paper.table2_initial_poses()[:, :2]
    return open_loop_formation(formation, initial_xy=init, heading_error=0.5,
                               wheel_scale=(0.95, 0.95), dt=0.05)


# --- data helpers ---------------------------------------------------------------------------


def test_open_loop_helpers_keep_their_old_names_in_plotting():
    assert plotting_formation.open_loop_formation is open_loop_formation
    assert plotting_formation.slot_trajectories is slot_trajectories
    assert plotting_formation.OpenLoopFormation is OpenLoopFormation


def test_slot_trajectories_are_the_planned_references(formation):
    trajs = slot_trajectories(formation)
    assert len(trajs) == formation.n_robots
    assert all(isinstance(tr, PolynomialTrajectory) for tr in trajs)
    np.testing.assert_array_equal(trajs[0].coefficients, formation.trajectory.coefficients)
    t = np.linspace(-1.0, 16.0, 97)  # also outside [t0, tf]
    ref = formation.planned_references(t)
    for i, tr in enumerate(trajs):
        np.testing.assert_allclose(tr.flag(t, 2), ref[:, i], atol=1e-12)


def test_slot_trajectories_reject_a_turning_leader():
    curved = paper.formation(heading0=0.0, headingf=0.0)
    with pytest.raises(ValueError, match="not translated copies"):
        slot_trajectories(curved)


def test_open_loop_without_perturbation_follows_the_plan(formation):
    run = open_loop_formation(formation, dt=0.05)
    assert isinstance(run, OpenLoopFormation)
    assert run.state.shape == (len(run.t), 3, 3)
    assert run.reference.shape == (len(run.t), 3, 2, 3)
    assert run.tracking_error.max() < 1e-6
    assert np.abs(run.distance_error).max() < 1e-6
    assert np.abs(run.bearing_error).max() < 1e-6
    path = heading_at_rest(formation.trajectory)[0]
    np.testing.assert_allclose(run.initial_heading, path)


def test_open_loop_leader_matches_simulate_open_loop(formation, open_loop):
    tr = formation.trajectory
    h = heading_at_rest(tr)[0] + 0.5
    _, poses = simulate_open_loop(tr, dt=0.05, initial=[[0.0, 0.0, h]],
                                  wheel_scale=[(0.95, 0.95)])
    np.testing.assert_allclose(open_loop.state[:, 0], poses[:, 0], atol=1e-12)


def test_open_loop_robots_move_rigidly_together(open_loop):
    """Same wheel speeds and heading offset for every robot: relative positions are fixed."""
    rel = open_loop.state[:, 1:, :2] - open_loop.state[:, :1, :2]
    assert np.ptp(rel, axis=0).max() < 1e-9
    assert np.ptp(open_loop.distance_error, axis=0).max() < 1e-9
    # but the formation is wrong: the leader's heading error rotates the bearing
    assert np.abs(open_loop.bearing_error[:, 1:]).min() > 0.4
    # and nobody reaches its planned end point
    assert open_loop.tracking_error[-1].min() > 0.1


def test_open_loop_formation_checks_initial_shape(formation):
    with pytest.raises(ValueError, match="initial_xy"):
        open_loop_formation(formation, initial_xy=np.zeros((2, 2)))


# --- figures --------------------------------------------------------------------------------


def test_plot_reference_trajectories(formation):
    t = np.linspace(0, 15, 31)
    printed = {n: paper.TABLE2[n].value for n in ("follower1", "follower2")}
    fig = plot_reference_trajectories(t, formation.planned_references(t), formation.names,
                                      printed=printed, title="Fig. 5 (reproduced)")
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 2
    assert [ax.get_xlabel() for ax in axes] == ["t (s)", "t (s)"]
    assert "(m)" in axes[0].get_ylabel() and "(m)" in axes[1].get_ylabel()
    assert fig._suptitle.get_text() == "Fig. 5 (reproduced)"
    # 3 reference lines, 2 printed marker pairs, 1 legend proxy on the first axis
    assert len(axes[0].get_lines()) == 3 + 2 + 1
    # positions alone (n, robots, 2) are accepted too
    fig2 = plot_reference_trajectories(t, formation.planned_references(t)[..., 0],
                                       formation.names)
    assert len(fig2.axes[0].get_lines()) == 3


def test_plot_flat_tracking_and_errors(closed_loop, open_loop):
    for run in (closed_loop, open_loop):
        fig = plot_flat_tracking(run, title="Fig. 9 (reproduced)")
        assert len(fig.axes) == 2
        assert len(fig.axes[0].get_lines()) == 4  # desired + actual per follower
        fig = plot_separation_errors(run, robots=["follower2"], title="Fig. 8 (reproduced)")
        ax_d, ax_b = fig.axes
        assert "(m)" in ax_d.get_ylabel() and "(rad)" in ax_b.get_ylabel()
        assert len(ax_d.get_lines()) == 2  # follower2 + zero line
        np.testing.assert_allclose(ax_b.get_lines()[0].get_ydata(), run.bearing_error[:, 2])


def test_plot_unknown_robot_raises(closed_loop):
    with pytest.raises(ValueError, match="unknown robots"):
        plot_separation_errors(closed_loop, robots=["follower9"])


def test_plot_paths_compare_and_overview(closed_loop):
    fig = plot_paths_compare({"a": closed_loop, "b": closed_loop}, title="frames")
    assert len(fig.axes) == 2
    assert [ax.get_title() for ax in fig.axes] == ["a", "b"]
    assert all(ax.get_legend() is None for ax in fig.axes)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == list(closed_loop.names) + ["reference"]
    batch = simulate_formation(paper.formation(), dt=0.05,
                               initial=np.stack([paper.table2_initial_poses()] * 2))
    fig = plot_paths_compare({"single": closed_loop, "trial 1": (batch, 1)})
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_xdata(), batch.state[:, 1, 0, 0])
    fig = plot_formation_overview(closed_loop, title="overview")
    ax0, ax1 = fig.axes
    assert ax1.get_yscale() == "log"
    assert "(m)" in ax1.get_ylabel()
    assert min(line.get_ydata().min() for line in ax1.get_lines()) >= 1e-9


def test_plot_table2_check():
    rows = paper.table2_consistency()
    leader = {"initial": paper.LEADER_START.value, "final": paper.LEADER_GOAL.value}
    fig = plot_table2_check(rows, leader, title="Table 2")
    assert [ax.get_title() for ax in fig.axes] == ["initial positions", "final positions"]
    assert all(ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)" for ax in fig.axes)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["leader", "follower1 printed", "follower2 printed",
                      "slot, Table 1 theta = 0", "slot, quintic heading"]
    styles = [line.get_linestyle() for line in fig.axes[0].get_lines()
              if len(line.get_xdata()) == 2]
    assert styles.count("-") == 1  # the one consistent row: follower2 initial, theta = 0
