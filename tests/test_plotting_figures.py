"""Figure details readers rely on: loci that reach their zero, coincident poles and zeros made
visible, legends outside flat panels, one outline where paths share a pose."""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Polygon

from flatlab import paper
from flatlab.plotting.formation import plot_separation_errors
from flatlab.plotting.robot import plot_robot_paths
from flatlab.plotting.tracking import plot_error_poles, plot_pd_root_locus
from flatlab.simulate import simulate_formation


def test_root_locus_reaches_the_zero():
    g = paper.gains("leader").y  # zero at -rho0/rho1 = -1.5
    fig = plot_pd_root_locus({"leader y": g})
    ax = fig.axes[0]
    z = g.rho0 / g.rho1
    real = np.concatenate(
        [line.get_xdata()[np.abs(line.get_ydata()) < 1e-9] for line in ax.get_lines()
         if line.get_label() == "_locus" and len(line.get_xdata()) > 10]
    )  # fmt: skip
    # the branch between -2z and -z comes within 0.1 % of the zero
    gap = np.min(np.abs(real[(real > -2 * z) & (real < -z)] + z))
    assert gap < 1e-3 * z


def test_pole_zero_map_shows_double_pole_and_shared_zero():
    g = {r: paper.gains(r) for r in ("leader", "follower1")}
    systems = {
        "leader y": g["leader"].y.closed_loop_tf(),
        "follower1 x": g["follower1"].x.closed_loop_tf(),
    }
    fig = plot_error_poles(systems)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "double pole (leader y)" in texts  # s = -3 twice
    assert "zeros of leader y and follower1 x" in texts  # both at -1.5
    rings = [line for line in fig.axes[0].get_lines() if line.get_label() == "_coincident"]
    assert len(rings) == 1 and np.allclose(rings[0].get_xydata(), [[-1.5, 0.0]])


def test_separation_legend_outside_with_note():
    res = simulate_formation(paper.formation(), initial=paper.table2_initial_poses(), duration=2.0,
                             dt=0.02)  # fmt: skip
    fig = plot_separation_errors(res, note="why the lines are flat")
    ax = fig.axes[1]
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    assert box.x0 >= ax.get_window_extent().x1  # right of the panel, not floating inside it
    assert any("why the lines are flat" in t.get_text() for t in ax.texts)


def test_shared_start_drawn_once():
    t = np.linspace(0, 1, 50)
    a = np.stack([t, 0 * t, 0 * t], axis=1)
    b = np.stack([t, 0.3 * t, 0 * t + 0.1], axis=1)
    b[0] = a[0]
    fig = plot_robot_paths({"a": a, "b": b}, n_robots=3)
    bodies = [p for p in fig.axes[0].patches if isinstance(p, Polygon) and p.get_fill()
              and len(p.get_xy()) >= 5]  # fmt: skip
    centres = np.array([p.get_xy()[:5].mean(axis=0) for p in bodies])
    at_origin = np.sum(np.hypot(*centres.T) < 0.1)
    # filled patches: a body and two wheels per robot; 3 + 3 poses with the common start once
    assert at_origin == 1 and len(bodies) == 3 * 5


def test_finish_figure_labels_the_given_panels_only():
    import matplotlib.pyplot as plt

    from flatlab.plotting.core import finish_figure

    fig, axes = plt.subplots(2, 2)
    for ax in axes.flat:
        ax.plot([0, 1], [0, 1], label="line")
    assert finish_figure(fig, "T", xlabel="t (s)", axes=axes[1], legend=axes[0, 1]) is fig
    assert fig.get_suptitle() == "T"
    assert [ax.get_xlabel() for ax in axes.flat] == ["", "", "t (s)", "t (s)"]
    assert [ax.get_legend() is not None for ax in axes.flat] == [False, True, False, False]
    assert axes[0, 1].get_legend().get_texts()[0].get_fontsize() == 8
    fig2, ax = plt.subplots()
    finish_figure(fig2, rect=(0, 0.1, 1, 1))
    assert fig2.get_suptitle() == "" and ax.get_position().y0 > 0.1
