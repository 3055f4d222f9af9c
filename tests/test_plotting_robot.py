"""Robot drawing and model-notebook figures (flatlab.plotting.robot)."""

from __future__ import annotations

import math

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.patches import Polygon

from flatlab.params import RobotParams
from flatlab.plotting.robot import (
    draw_robot,
    plot_angles,
    plot_friction,
    plot_robot_geometry,
    plot_robot_paths,
    plot_signals,
    robot_geometry,
    wrap_angle,
)

PARAMS = RobotParams(r=0.07, b=0.2, d=0.08)
POSES = [(0.0, 0.0, 0.0), (1.0, -2.0, 0.7), (-0.3, 0.5, -2.5), (2.0, 1.0, math.pi)]


def _centroid(poly: Polygon) -> np.ndarray:
    xy = poly.get_xy()
    return xy[:-1].mean(axis=0) if np.allclose(xy[0], xy[-1]) else xy.mean(axis=0)


# --- geometry --------------------------------------------------------------------------------


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("scale", [1.0, 0.5, 3.0])
def test_wheels_at_plus_minus_b_perpendicular_to_heading(pose, scale):
    g = robot_geometry(pose, PARAMS, scale)
    P = np.array(pose[:2])
    heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
    for side, sign in (("wheel_left_centre", 1.0), ("wheel_right_centre", -1.0)):
        offset = g[side] - P
        assert np.linalg.norm(offset) == pytest.approx(scale * PARAMS.b)
        assert offset @ heading == pytest.approx(0.0, abs=1e-12)
        # left wheel to the left of the heading: positive cross product
        cross = heading[0] * offset[1] - heading[1] * offset[0]
        assert np.sign(cross) == sign
    np.testing.assert_allclose(g["reference"], P)
    np.testing.assert_allclose(g["axle"], [g["wheel_right_centre"], g["wheel_left_centre"]])


@pytest.mark.parametrize("pose", POSES)
def test_cm_is_d_ahead_and_wheels_are_2r_long(pose):
    g = robot_geometry(pose, PARAMS)
    heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
    np.testing.assert_allclose(g["cm"], np.array(pose[:2]) + PARAMS.d * heading, atol=1e-12)
    for side in ("wheel_left", "wheel_right"):
        corners = g[side]
        along = (corners - corners.mean(axis=0)) @ heading
        assert along.max() - along.min() == pytest.approx(2 * PARAMS.r)
        np.testing.assert_allclose(corners.mean(axis=0), g[f"{side}_centre"], atol=1e-12)
    # the body's nose points along the heading, beyond the CM
    nose = g["body"][np.argmax((g["body"] - g["reference"]) @ heading)]
    assert (nose - g["reference"]) @ heading > PARAMS.d


def test_right_wheel_is_the_faster_one_in_a_left_turn():
    # eq. (2): omega > 0 speeds up the right wheel; the right wheel is on the outside of the turn
    g = robot_geometry((0.0, 0.0, 0.0), PARAMS)
    centre_of_turn = np.array([0.0, 1.0])  # a left turn about a point on the left
    r_right = np.linalg.norm(g["wheel_right_centre"] - centre_of_turn)
    r_left = np.linalg.norm(g["wheel_left_centre"] - centre_of_turn)
    assert r_right > r_left


def test_geometry_rejects_bad_scale_and_defaults_params():
    with pytest.raises(ValueError, match="scale"):
        robot_geometry((0, 0, 0), PARAMS, scale=0.0)
    g = robot_geometry((0, 0, 0))
    assert np.linalg.norm(g["wheel_left_centre"]) == pytest.approx(RobotParams().b)


# --- draw_robot ------------------------------------------------------------------------------


@pytest.mark.parametrize("pose", POSES)
def test_draw_robot_places_wheel_patches(pose):
    fig, ax = plt.subplots()
    art = draw_robot(ax, pose, PARAMS, scale=2.0, color="C2")
    g = robot_geometry(pose, PARAMS, 2.0)
    for side in ("wheel_left", "wheel_right"):
        assert isinstance(art[side], Polygon)
        assert art[side].get_gid() == side
        np.testing.assert_allclose(_centroid(art[side]), g[f"{side}_centre"], atol=1e-12)
        assert art[side] in ax.patches
    np.testing.assert_allclose(np.column_stack(art["axle"].get_data()), g["axle"])
    np.testing.assert_allclose(np.ravel(art["reference"].get_data()), pose[:2])
    np.testing.assert_allclose(np.ravel(art["cm"].get_data()), g["cm"])
    assert matplotlib.colors.same_color(art["body"].get_facecolor()[:3], "C2")


def test_draw_robot_options():
    fig, ax = plt.subplots()
    art = draw_robot(ax, (0, 0, 0.3), markers=False, label="robot", alpha=0.5)
    assert "reference" not in art and "cm" not in art
    assert art["body"].get_label() == "robot"
    assert "texts" not in art
    art = draw_robot(ax, (0, 0, 0.3), PARAMS, annotate=True)
    texts = {t.get_text() for t in art["texts"]}
    assert {"$b$", "$r$", "$d$", r"$\theta$", "$x_b$", "$y_b$", "CM", "$P = (x, y)$"} <= texts
    for key in ("dim_r", "dim_b", "dim_d", "theta_arc", "x_b", "y_b"):
        assert key in art


def test_draw_robot_dimension_arrows_have_the_right_lengths():
    fig, ax = plt.subplots()
    pose = (0.3, 0.2, 0.9)
    art = draw_robot(ax, pose, PARAMS, annotate=True)

    def length(arrow):
        (a, b) = arrow._posA_posB
        return math.dist(a, b)

    assert length(art["dim_b"]) == pytest.approx(PARAMS.b)
    assert length(art["dim_r"]) == pytest.approx(PARAMS.r)
    assert length(art["dim_d"]) == pytest.approx(PARAMS.d)
    assert art["theta_arc"].theta2 - art["theta_arc"].theta1 == pytest.approx(math.degrees(0.9))


# --- figures ---------------------------------------------------------------------------------


def test_plot_robot_geometry_is_fig1():
    fig = plot_robot_geometry(PARAMS)
    (ax,) = fig.axes
    assert "Fig. 1 (reproduced)" in ax.get_title()
    assert ax.get_xlabel() == "$X$ (m)" and ax.get_ylabel() == "$Y$ (m)"
    texts = {t.get_text() for t in ax.texts}
    assert {"$X$", "$Y$", "$O$", "$b$", "$r$", "$d$", r"$\theta$", "$x_b$", "$y_b$", "CM"} <= texts
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("reference point" in s for s in labels)
    assert any("centre of mass" in s and f"{PARAMS.d:g} m" in s for s in labels)
    assert any(f"{PARAMS.r:g} m" in s and f"{PARAMS.b:g} m" in s for s in labels)
    wheels = [p for p in ax.patches if p.get_gid() in ("wheel_left", "wheel_right")]
    assert len(wheels) == 2
    assert ax.get_aspect() == 1.0


def test_plot_robot_paths_draws_robots_along_each_path():
    t = np.linspace(0, 1, 50)
    a = np.column_stack([t, 0 * t, 0 * t])
    b = np.column_stack([t, t, np.full_like(t, math.pi / 4)])
    fig = plot_robot_paths({"a": a, "b": b}, PARAMS, n_robots=3, scale=0.5, title="T")
    (ax,) = fig.axes
    wheels = [p for p in ax.patches if p.get_gid() == "wheel_left"]
    assert len(wheels) == 6
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b"]
    assert ax.get_title() == "T" and ax.get_xlabel() == "x (m)"
    # the last robot of path b sits at its end point
    g = robot_geometry(b[-1], PARAMS, 0.5)
    np.testing.assert_allclose(_centroid(wheels[-1]), g["wheel_left_centre"], atol=1e-12)


def test_plot_friction_curves():
    p = RobotParams(viscous=0.01, coulomb=0.02)
    fig = plot_friction(p, (0.01, 0.1), wheel_speed_max=2.0, n=201)
    (ax,) = fig.axes
    assert len(ax.lines) == 3
    x, y = ax.lines[0].get_data()
    assert x[0] == -2.0 and x[-1] == 2.0
    assert y[-1] == pytest.approx(0.01 * 2.0 + 0.02 * math.tanh(200.0))
    assert ax.get_xlabel() == "wheel speed (rad/s)" and "N m" in ax.get_ylabel()


def test_plot_signals_and_angles():
    t = np.linspace(0, 10, 101)
    fig = plot_signals(t, {"a": t, "b": -t}, ylabel="v (m/s)", styles={"b": "--"}, title="S")
    (ax,) = fig.axes
    assert [ln.get_label() for ln in ax.lines] == ["a", "b"]
    assert ax.lines[1].get_linestyle() == "--"
    theta = 0.9 * t
    fig = plot_angles(t, {"p1": {"x": theta}, "p2": {"x": theta, "y": -theta}},
                      styles={"y": {"lw": 4}})
    assert len(fig.axes) == 2
    ax = fig.axes[1]
    assert [a.get_title() for a in fig.axes] == ["p1", "p2"]
    xs, ys = ax.lines[0].get_data()
    finite = np.isfinite(ys)
    assert np.all(ys[finite] <= math.pi) and np.all(ys[finite] > -math.pi)
    assert np.count_nonzero(~finite) >= 1  # broken at the wrap
    assert ax.lines[1].get_linewidth() == 4


def test_wrap_angle():
    a = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 2 * math.pi + 0.1, -0.1])
    np.testing.assert_allclose(wrap_angle(a), [0.0, math.pi, math.pi, math.pi, 0.1, -0.1],
                               atol=1e-12)
