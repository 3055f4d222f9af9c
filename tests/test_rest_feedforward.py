"""Below v_floor the flat law keeps its reference's turn rate as feed-forward.

Without it, the regularised ``1/v`` turned a robot that tracks exactly at only
``(v / v_floor)^2`` of its reference's rate while it came to rest, and every robot on a
curve ended off its reference (the circle example's followers by 0.7 mm). See the
module docstring of :mod:`flatlab.tracking`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatlab.formation import Follower, Formation
from flatlab.paths import circle, lemniscate, waypoints
from flatlab.run import build_setup
from flatlab.scenario import load_scenario
from flatlab.sim.loop import Setup, run
from flatlab.tracking import (
    FEEDFORWARD_FLOOR,
    ControllerConfig,
    FlatGains,
    endogenous_inputs,
    reference_turn_rate,
    tracking_inputs,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
VF = 0.01
NO_CLIP = ControllerConfig(v_floor=VF, omega_max=math.inf, rest_feedforward=True)
EPS = np.finfo(float).eps


def _circle_flag(radius, speed, accel, angle):
    """Flat flag ``(F, F', F'')`` of a point moving ccw on a circle: ``omega_d = v / R``."""
    t = np.array([-math.sin(angle), math.cos(angle)])  # tangent
    n = np.array([-math.cos(angle), -math.sin(angle)])  # towards the centre
    pos = radius * -n
    d1 = speed * t
    d2 = accel * t + speed**2 / radius * n
    return np.stack([pos, d1, d2], -1)  # (2, 3)


@settings(max_examples=200, deadline=None)
@given(radius=st.floats(0.1, 10.0), speed=st.floats(0.1, 2.0), accel=st.floats(-1.0, 1.0),
       angle=st.floats(-math.pi, math.pi))
def test_reference_turn_rate_is_the_heading_rate(radius, speed, accel, angle):
    flag = _circle_flag(radius, speed, accel, angle)
    got = float(reference_turn_rate(flag[:, 1], flag[:, 2], VF))
    # F' x F'' cancels the tangential products (|v| |v'| <= 2): an absolute error of a few
    # eps |v| (|v'| + v^2 / R), divided by v^2 >= 0.01, is below 1e-12 of v / R >= 0.01.
    assert got == pytest.approx(speed / radius, rel=1e-12, abs=0.0)


def test_reference_turn_rate_vanishes_at_rest_and_is_bounded_below_its_floor():
    floor = FEEDFORWARD_FLOOR * VF
    assert float(reference_turn_rate([0.0, 0.0], [1.0, 2.0], VF)) == 0.0
    # F' of a tenth of the floor, F'' across it: |omega_d| = |F'| |F''| / floor^2 < |F''| / floor
    got = float(reference_turn_rate([0.1 * floor, 0.0], [0.0, 0.5], VF))
    assert got == pytest.approx(0.1 * floor * 0.5 / floor**2, rel=1e-14)
    assert abs(got) < 0.5 / floor


@settings(max_examples=200, deadline=None)
@given(radius=st.floats(0.2, 5.0), speed=st.floats(FEEDFORWARD_FLOOR * VF * 2, 0.999 * VF),
       accel=st.floats(-0.5, 0.5), angle=st.floats(-math.pi, math.pi),
       reverse=st.booleans())
def test_a_robot_on_its_reference_turns_with_it_below_v_floor(radius, speed, accel, angle,
                                                              reverse):
    flag = _circle_flag(radius, speed, accel, angle)
    theta = math.atan2(flag[1, 1], flag[0, 1])
    v = speed
    if reverse:  # the same motion backing up: heading turned by pi, v < 0
        theta, v = theta + math.pi, -speed
    state = np.array([flag[0, 0], flag[1, 0], theta, v])
    (u_bar, omega), guarded, _ = tracking_inputs(state, flag, 4.0, 3.0, NO_CLIP)
    assert guarded
    # on the reference: omega = omega_d = v / R and u_bar = dv/dt along the heading. The
    # feedback left is rounding: rho1 |F' - v e_theta| ~ eps |F'| and perp carries eps |F''|,
    # scaled by v / v_floor^2 < 1 / v_floor: below 1e-11 rad/s for |F''| < 1 m/s^2.
    assert omega == pytest.approx(speed / radius, abs=1e-11)
    assert u_bar == pytest.approx(accel * (-1.0 if reverse else 1.0), abs=1e-11)
    # without the feed-forward the same robot turned at (v / v_floor)^2 of that
    off = dataclasses.replace(NO_CLIP, rest_feedforward=False)
    (_, omega_off), _, _ = tracking_inputs(state, flag, 4.0, 3.0, off)
    assert omega_off == pytest.approx((speed / VF) ** 2 * speed / radius, rel=1e-6, abs=1e-11)


@settings(max_examples=200, deadline=None)
@given(theta=st.floats(-4.0, 4.0), d1=st.floats(-5.0, 5.0), d2=st.floats(-5.0, 5.0),
       ref=st.tuples(*[st.floats(-2.0, 2.0)] * 4), sign=st.sampled_from([-1.0, 1.0]))
def test_the_law_is_continuous_at_v_floor(theta, d1, d2, ref, sign):
    flag = np.array([[0.0, ref[0], ref[1]], [0.0, ref[2], ref[3]]])
    delta = np.array([d1, d2])
    below = endogenous_inputs(delta, np.array([0, 0, theta, sign * VF * (1 - 1e-12)]), NO_CLIP,
                              ref=flag)[0]
    above = endogenous_inputs(delta, np.array([0, 0, theta, sign * VF * (1 + 1e-12)]), NO_CLIP,
                              ref=flag)[0]
    # |d omega / d v| <= |perp| / v^2 + 2 |omega_d| / v_floor with |perp| <= 7.1 m/s^2 and
    # |omega_d| <= |F''| / (2 FEEDFORWARD_FLOOR v_floor) (= 1.4e5 rad/s here): over the
    # 2e-14 m/s between the two speeds that is below 1e-6 rad/s, plus rounding.
    assert np.allclose(below, above, rtol=0, atol=1e-6)


def test_without_the_feedforward_the_law_is_the_regularised_inversion():
    off = dataclasses.replace(NO_CLIP, rest_feedforward=False)
    state = np.array([[0.0, 0.0, 0.3, 0.004], [0.0, 0.0, -1.0, -0.002]])
    delta = np.array([[0.2, -0.1], [0.05, 0.3]])
    flag = np.array([[[0.0, 0.003, 0.1], [0.0, 0.002, -0.4]]] * 2)
    got = endogenous_inputs(delta, state, off, ref=flag)[0]
    perp = delta[:, 1] * np.cos(state[:, 2]) - delta[:, 0] * np.sin(state[:, 2])
    np.testing.assert_array_equal(got[:, 1], perp * state[:, 3] / VF**2)
    np.testing.assert_array_equal(got, endogenous_inputs(delta, state, off)[0])


# --- whole runs -------------------------------------------------------------------------


def _final_heading_error(fm, res) -> np.ndarray:
    """Each robot's final heading minus its reference's last direction of travel, rad.

    The direction at the last sample where the reference still moves faster than twice
    the feed-forward's floor (2e-5 m/s): closer to rest the law no longer turns with its
    reference (``FEEDFORWARD_FLOOR``). After that sample a quintic rest-to-rest timing drives
    ``L (Delta / T)^3 10`` more, with ``30 (L / T) (Delta / T)^2 = 2e-5``: under 1 um for
    these plans, so the plan turns by less than its curvature (< 3 / m) times that.
    """
    d1 = res.reference[..., 1]  # (n, robots, 2)
    speed = np.hypot(d1[..., 0], d1[..., 1])
    fast = speed > 2 * FEEDFORWARD_FLOOR * fm.v_floor
    last = len(speed) - 1 - np.argmax(fast[::-1], axis=0)  # per robot
    robots = np.arange(speed.shape[1])
    theta = np.arctan2(d1[last, robots, 1], d1[last, robots, 0])
    err = res.state[-1, :, 2] - theta
    return np.abs((err + np.pi) % (2 * np.pi) - np.pi)


def _three(path, bearings=(2.6, -2.6), distance=0.4):
    g = FlatGains.from_pairs((4.0, 4.0), (4.0, 4.0))
    return Formation(path, g, [Follower(f"f{i}", distance, b, g) for i, b in
                               enumerate(bearings)])


def _ends(fm, duration, **kw):
    """Final tracking errors (m) and heading errors (rad) with the feed-forward on and off."""
    out = {}
    for ff in (True, False):
        cfg = ControllerConfig(v_floor=fm.v_floor, rest_feedforward=ff)
        planned = dataclasses.replace(fm, rest_feedforward=ff)  # slots planned for the law
        res = run(Setup(planned, duration=duration, dt=0.01, config=cfg, **kw))
        out[ff] = (res.error[-1], _final_heading_error(fm, res))
    return out


CASES = {
    # made-up plans, none of them an example: a tight circle, a figure-eight, a route
    # stopping on a bend, and a chain of two links on a circle
    "circle": lambda: _three(circle((0.0, 0.5), 0.5, 30.0, laps=1.25)),
    "figure-eight": lambda: _three(lemniscate((1.0, 0.0), 1.2, 40.0), (2.8, -2.8), 0.3),
    "route with a stop on a bend": lambda: _three(
        waypoints([[0, 0], [1.0, 0.3], [1.6, 1.0], [1.4, 2.0]], 24.0, stop_at=[2])),
    "chain on a circle": lambda: Formation(
        circle((0.0, 1.0), 1.0, 40.0), FlatGains.from_pairs((4.0, 4.0), (4.0, 4.0)),
        [Follower("a", 0.3, 2.8, FlatGains.from_pairs((4.0, 4.0), (4.0, 4.0))),
         Follower("b", 0.3, 2.8, FlatGains.from_pairs((4.0, 4.0), (4.0, 4.0)), leader="a")]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_robots_on_curved_plans_end_on_their_references(case):
    fm = dataclasses.replace(CASES[case](), rest_feedforward=True)
    ends = _ends(fm, fm.trajectory.duration + 2.0)
    err, head = np.hypot(*ends[True][0].T), ends[True][1]
    # Every robot starts on its plan, so what is left at rest is RK4's global error at
    # dt = 0.01 s (dt^4 = 1e-8 on dynamics of order 1) and what the plan turns below the
    # feed-forward's floor of 1e-5 m/s: curvature x the tenths of a micrometre driven
    # there, < 1e-6 rad, moving a robot by far less. The issue asks for 1e-6 m. The
    # heading is compared with the reference's direction a little before rest (see
    # _final_heading_error: < 3e-6 rad of turn after it).
    assert np.all(err < 1e-8), err
    assert np.all(head < 1e-5), head
    # and never further off than the regularised law alone left it (which on these plans
    # ends 5e-11 m to 1.1e-5 m off: lagging where the curvature is large near a rest)
    off = np.hypot(*ends[False][0].T)
    assert np.all(err <= np.maximum(off, 1e-8)), (err, off)


def test_the_circle_example_ends_on_its_slots():
    from flatlab.scenario import loads_scenario

    text = (EXAMPLES / "circle.toml").read_text()
    setup = build_setup(loads_scenario(text.replace("[formation]", "[controller]\n"
                                                    "rest_feedforward = true\n[formation]")))
    res = run(setup)
    err = np.hypot(*res.error[-1].T)
    # The followers start 0.25 m off (right) and converge by t = 20 s; coming to rest they
    # keep their slot to the RK4 error and the feed-forward floor's share (module docstring).
    assert np.all(err < 1e-6), err
    assert np.all(np.abs(res.distance_error[-1]) < 1e-6)
    assert np.all(np.abs(res.bearing_error[-1]) < 1e-5)
    off = run(build_setup(load_scenario(EXAMPLES / "circle.toml")))  # the default: off
    assert np.hypot(*off.error[-1].T)[1:].min() > 1e-6


@pytest.mark.parametrize("case", ["circle", "chain on a circle"])
def test_the_backends_agree_with_the_feedforward(case, monkeypatch):
    fm = dataclasses.replace(CASES[case](), rest_feedforward=True)
    setup = Setup(fm, duration=fm.trajectory.duration + 1.0, dt=0.01,
                  config=ControllerConfig(v_floor=fm.v_floor, rest_feedforward=True))
    ref = run(setup, backend="continuous")
    backends = ["numpy"]
    try:
        import numba  # noqa: F401

        backends.append("numba")
    except ImportError:
        pass
    for kernel in backends:
        monkeypatch.setenv("FLATLAB_KERNEL", kernel)
        got = run(setup, backend="fused")
        # the same law and RK4; the kernels take cos and sin by other routes and the slot
        # references from the leader's basis (equal to rounding): 1e-9 m over 4,000 steps
        np.testing.assert_allclose(got.state, ref.state, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.inputs, ref.inputs, rtol=0, atol=1e-7)


def test_the_scenario_key():
    base = (EXAMPLES / "circle.toml").read_text()
    from flatlab.errors import ScenarioError
    from flatlab.scenario import loads_scenario

    off = build_setup(loads_scenario(base))
    on = build_setup(loads_scenario(base.replace('[formation]', '[controller]\n'
                                                 'rest_feedforward = true\n[formation]')))
    assert on.config.rest_feedforward and not off.config.rest_feedforward
    assert on.formation.rest_feedforward and not off.formation.rest_feedforward
    with pytest.raises(ScenarioError) as err:
        loads_scenario(base.replace('[formation]', '[controller]\nrest_feedforward = 1\n'
                                    '[formation]'))
    assert err.value.key == "controller.rest_feedforward"
