"""The complete follower-frame law: eq. (10) with the follower's own heading, (11)-(12) whole."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from flatlab import paper
from flatlab.formation import Follower, Formation
from flatlab.paths import circle
from flatlab.simulate import simulate_formation
from flatlab.tracking import (
    FOLLOWER_FRAME_MIN_COS,
    ControllerConfig,
    FlatGains,
    follower_frame_guard,
    follower_frame_inputs,
)

ROOT = Path(__file__).resolve().parents[1]


def test_derivation_with_sympy():
    """Solving for (u_bar, omega') makes e'' + rho1 e' + rho0 e vanish identically."""
    t = sp.symbols("t")
    ell, phi, r0x, r1x, r0y, r1y = sp.symbols("l phi rho0x rho1x rho0y rho1y", positive=True)
    u, wd = sp.symbols("u_bar omega_dot")
    xj, yj = sp.Function("xj")(t), sp.Function("yj")(t)
    x, y, th, v, om = (sp.Function(n)(t) for n in ("x", "y", "theta", "v", "omega"))
    # the unicycle with dynamic extension, omega a state: x' = v cos, y' = v sin,
    # theta' = omega, v' = u_bar, omega' = omega_dot
    rules = {
        x.diff(t): v * sp.cos(th),
        y.diff(t): v * sp.sin(th),
        th.diff(t): om,
        v.diff(t): u,
        om.diff(t): wd,
    }
    a = phi + th
    e = sp.Matrix([xj - ell * sp.cos(a), yj - ell * sp.sin(a)]) - sp.Matrix([x, y])  # eq. (10)
    de = e.diff(t).subs(rules)
    dde = de.diff(t).subs(rules)
    rho0, rho1 = sp.diag(r0x, r0y), sp.diag(r1x, r1y)
    # the law of flatlab.tracking.follower_frame_inputs, written symbolically
    delta = (
        sp.Matrix([xj.diff(t, 2), yj.diff(t, 2)])
        + ell * om**2 * sp.Matrix([sp.cos(a), sp.sin(a)])
        - v * om * sp.Matrix([-sp.sin(th), sp.cos(th)])
        + rho1 * de
        + rho0 * e
    )
    M = sp.Matrix([[sp.cos(th), -ell * sp.sin(a)], [sp.sin(th), ell * sp.cos(a)]])
    assert sp.simplify(M.det() - ell * sp.cos(phi)) == 0
    # the other convention ([[cos, l sin a], [sin, -l cos a]], -omega') has det -l cos(phi)
    M2 = sp.Matrix([[sp.cos(th), ell * sp.sin(a)], [sp.sin(th), -ell * sp.cos(a)]])
    assert sp.simplify(M2.det() + ell * sp.cos(phi)) == 0
    # M [u, omega'] is exactly the part of p_i'' - p_r'' that holds the inputs
    lin = (-dde).jacobian([u, wd])
    assert sp.simplify(lin - M) == sp.zeros(2, 2)
    sol = M.LUsolve(delta)
    closed = (dde + rho1 * de + rho0 * e).subs({u: sol[0], wd: sol[1]})
    # identically zero: at random points (a wrong sign anywhere gives O(1) residuals)
    rng = np.random.default_rng(0)
    funcs = [xj.diff(t, 2), yj.diff(t, 2), xj.diff(t), yj.diff(t), xj, yj, x, y, th, v, om]
    syms = sp.symbols("q0:11")
    expr = closed.subs(dict(zip(funcs, syms, strict=True)))
    f = sp.lambdify(list(syms) + [ell, phi, r0x, r1x, r0y, r1y], expr, "numpy")
    for _ in range(20):
        vals = list(rng.normal(size=11)) + list(rng.uniform(0.2, 2.0, 6))
        assert np.abs(np.asarray(f(*vals), dtype=float)).max() < 1e-9
    # and the numeric law equals the symbolic solution
    pj = rng.normal(size=(2, 3))
    st = rng.normal(size=4)
    w0 = 0.7
    sub = dict(
        zip(
            funcs,
            [pj[0, 2], pj[1, 2], pj[0, 1], pj[1, 1], pj[0, 0], pj[1, 0], *st, w0],
            strict=True,
        )
    )
    sub.update({ell: 0.5, phi: 0.3, r0x: 3.0, r1x: 2.0, r0y: 8.0, r1y: 5.0})
    expect = [float(sol[i].subs(sub)) for i in (0, 1)]
    ub, wdot, _ = follower_frame_inputs(
        pj, st, w0, 0.5, 0.3, np.array([3.0, 8.0]), np.array([2.0, 5.0])
    )
    np.testing.assert_allclose([ub, wdot], expect, rtol=1e-10)


def test_table2_start_converges():
    fm = paper.formation(bearing_frame="follower")
    assert fm.follower_frame_law == "complete"
    r = simulate_formation(fm, initial=paper.table2_initial_poses())
    assert np.all(np.isfinite(r.state))
    assert r.final_error[1] < 1e-8  # follower1: ~1e-8 m
    # (follower2: 3e-6 m; 3e-7 m without the start-up guard, which holds it back 1 sample)
    assert r.final_error[2] < 1e-5
    assert np.abs(r.distance_error[-1]).max() < 1e-5
    assert np.abs(r.bearing_error[-1]).max() < 1e-5
    # the frozen approximation, from the same start, does not converge
    frozen = simulate_formation(
        replace(fm, follower_frame_law="frozen"),
        initial=paper.table2_initial_poses(),
        config=ControllerConfig(keep_direction=False),
    )
    assert frozen.final_error[1] > 0.1


def test_error_dynamics_hold_exactly_for_the_follower():
    """Flat error of follower1 vs the analytic solution of eq. (29)."""
    fm = paper.formation(bearing_frame="follower")
    r = simulate_formation(
        fm,
        initial=paper.table2_initial_poses(),
        dt=0.002,
        config=ControllerConfig(keep_direction=False),  # the law alone (guard: below)
    )
    e = r.error[:, 1]
    th, v = r.state[:, 1, 2], r.state[:, 1, 3]
    de = r.reference[:, 1, :, 1] - np.stack([v * np.cos(th), v * np.sin(th)], -1)
    g = fm.gains[1]
    for axis, gain in enumerate((g.x, g.y)):
        analytic = gain.error_response(r.t[::50], e[0, axis], de[0, axis])
        np.testing.assert_allclose(e[::50, axis], analytic, atol=1e-6 * abs(e[0, axis]) + 1e-9)


def test_singular_bearing_is_rejected_and_near_it_stays_bounded():
    g = FlatGains.from_pairs([3, 2], [8, 5])
    traj = paper.leader_trajectory() if hasattr(paper, "leader_trajectory") else None
    fm0 = paper.formation(bearing_frame="follower")
    traj = fm0.trajectory if traj is None else traj
    with pytest.raises(ValueError, match=r"followers\[0\].bearing.*cos"):
        Formation(
            traj, fm0.leader_gains, [Follower("f", 0.5, math.pi / 2, g)], bearing_frame="follower"
        )
    # the frozen approximation and the leader frame have no such restriction
    Formation(traj, fm0.leader_gains, [Follower("f", 0.5, math.pi / 2, g)])
    # just inside the accepted range: finite, turn acceleration bounded by the clip
    phi = math.acos(FOLLOWER_FRAME_MIN_COS) - 1e-3
    fm = Formation(traj, fm0.leader_gains, [Follower("f", 0.5, phi, g)], bearing_frame="follower")
    r = simulate_formation(fm, initial=[[0, 0, 0.3], [-0.2, -0.5, 0.0]])
    assert np.all(np.isfinite(r.state))
    assert np.abs(r.inputs[:, 1, 1]).max() <= ControllerConfig().omega_max + 1e-9


def test_follower_frame_on_a_circle_and_measured_reference_and_chain():
    g = FlatGains.from_pairs([3, 2], [8, 5])
    c = circle((0, 0.6), 0.6, 30.0)
    fm0 = paper.formation()
    for ref in ("planned", "measured"):
        fm = Formation(
            c,
            fm0.leader_gains,
            [Follower("a", 0.4, 0.3, g), Follower("b", 0.4, -0.3, g, leader="a")],
            bearing_frame="follower",
            reference=ref,
        )
        r = simulate_formation(
            fm, duration=33.0, dt=0.01, initial=[[0, 0, 0], [-0.45, 0.05, 0.1], [-0.8, 0.3, -0.2]]
        )
        assert np.all(np.isfinite(r.state))
        assert np.abs(r.distance_error[-1]).max() < 1e-3
        assert np.abs(r.bearing_error[-1]).max() < 1e-2


def test_follower_frame_needs_the_kinematic_plant():
    with pytest.raises(ValueError, match="kinematic"):
        simulate_formation(paper.formation(bearing_frame="follower"), plant="dynamic", duration=1.0)


def test_scenario_with_a_singular_bearing_is_exit_2(tmp_path):
    text = (ROOT / "examples" / "paper.toml").read_text()
    text = text.replace('bearing_frame = "leader"', 'bearing_frame = "follower"')
    text = text.replace("bearing = 0.2276", "bearing = 1.5708")
    f = tmp_path / "s.toml"
    f.write_text(text)
    exe = str(Path(sys.executable).with_name("flatlab"))
    proc = subprocess.run([exe, "simulate", str(f), "--json"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "followers[0].bearing" in proc.stderr and proc.stderr.count("\n") == 1


# --- the start-up guard of the complete law -------------------------------------------------


def _runs_backward(res, robot) -> float:
    return float(np.mean(res.state[:, robot, 3] < -1e-3))


def test_guard_is_the_identity_away_from_rest():
    """Random inputs: moving with the plan, free (sigma = 0) or a moving parent: unchanged."""
    rng = np.random.default_rng(3)
    n = 2000
    u, wd = rng.normal(size=n), rng.normal(size=n)
    state = np.stack(
        [rng.normal(size=n), rng.normal(size=n), rng.uniform(-4, 4, n), rng.uniform(-0.1, 0.1, n)],
        -1,
    )
    om = rng.normal(size=n)
    sigma = rng.choice([-1.0, 0.0, 1.0], n)
    pv = rng.normal(scale=0.01, size=(n, 2))
    cfg = ControllerConfig()
    u2, wd2, binds = follower_frame_guard(u, wd, state, om, 0.4, 0.3, sigma, pv, cfg)
    w = sigma * state[:, 3]
    free = (sigma == 0) | (w >= cfg.v_floor) | (np.hypot(pv[:, 0], pv[:, 1]) >= cfg.v_floor)
    assert free.sum() > 1000 and (~free).sum() > 100
    assert not binds[free].any()
    np.testing.assert_array_equal(u2[~binds], u[~binds])
    np.testing.assert_array_equal(wd2[~binds], wd[~binds])
    # where it binds: the speed along the plan's sense cannot fall through zero
    lim = -cfg.startup_rate * w * cfg.v_floor / (cfg.v_floor - w)
    np.testing.assert_allclose((sigma * u2)[binds], lim[binds], rtol=1e-12, atol=1e-15)
    assert np.all((sigma * u)[binds] < lim[binds])


def test_table2_start_drives_off_forwards_with_the_guard():
    fm = paper.formation(bearing_frame="follower")
    x0 = paper.table2_initial_poses()
    off = simulate_formation(fm, initial=x0, config=ControllerConfig(keep_direction=False))
    on = simulate_formation(fm, initial=x0)
    assert _runs_backward(off, 1) > 0.05  # 1 s backing up at up to 1.2 cm/s
    assert _runs_backward(on, 1) == 0.0 and _runs_backward(on, 2) == 0.0
    assert on.guarded[:, 1].any() and not on.guarded[-1, 1]
    assert on.final_error.max() < 1e-5 and np.abs(on.distance_error[-1]).max() < 1e-5


def test_once_the_guard_has_let_go_the_error_obeys_eq_29():
    fm = paper.formation(bearing_frame="follower")
    r = simulate_formation(fm, initial=paper.table2_initial_poses(), dt=0.002)
    last = int(np.flatnonzero(r.guarded[:, 1]).max()) + 1
    assert r.t[last] < 2.0
    e = r.error[last:, 1]
    th, v = r.state[last:, 1, 2], r.state[last:, 1, 3]
    de = r.reference[last:, 1, :, 1] - np.stack([v * np.cos(th), v * np.sin(th)], -1)
    g = fm.gains[1]
    tt = r.t[last:] - r.t[last]
    for axis, gain in enumerate((g.x, g.y)):
        analytic = gain.error_response(tt[::50], e[0, axis], de[0, axis])
        np.testing.assert_allclose(e[::50, axis], analytic, atol=1e-5 * abs(e[0, axis]) + 1e-9)


def test_start_from_rest_on_the_lemniscate_no_longer_backs_up():
    """A chain on the figure-eight, follower frame: the last link backed up for 0.5 s at start."""
    g = FlatGains.from_pairs([3, 2], [8, 5])
    from flatlab.paths import lemniscate

    fm = Formation(
        lemniscate((0, 0), 0.9, 40.0),
        paper.formation().leader_gains,
        [
            Follower("a", 0.4, 0.5, g),
            Follower("c", 0.3, 0.2, g, leader="a"),
            Follower("d", 0.3, -0.3, g, leader="c"),
        ],
        bearing_frame="follower",
    )
    early = slice(0, 300)  # the first 3 s at dt = 0.01
    off = simulate_formation(
        fm, dt=0.01, duration=3.0, config=ControllerConfig(keep_direction=False)
    )
    on = simulate_formation(fm, dt=0.01, duration=3.0)
    assert (off.state[early, 3, 3] < -1e-3).any()
    assert not (on.state[early, 1:, 3] < -1e-3).any()


@pytest.mark.parametrize("bearing, backward", [(0.3, False), (2.8, True)])
def test_heading_is_the_laws_zero_dynamics(bearing, backward):
    """On the zero-error manifold theta' = (p_j' . e_perp) / (l cos phi): behind the parent
    (cos phi > 0) the follower aligns with the parent's motion; ahead of it (cos phi < 0)
    the aligned state is unstable and it ends up driving backwards, whatever the guard."""
    g = FlatGains.from_pairs([3, 2], [8, 5])
    fm = Formation(
        circle((0, 0.8), 0.8, 40.0),
        paper.formation().leader_gains,
        [Follower("f", 0.5, bearing, g)],
        bearing_frame="follower",
    )
    r = simulate_formation(fm)
    assert fm.slot_errors(r.state[-1])[1] < 1e-4  # eq. (10) holds either way
    back = float(np.mean(r.state[:, 1, 3] < -1e-3))
    assert (back > 0.5) if backward else (back == 0.0)
    # the zero dynamics, checked along the run (parent = leader, planned)
    mid = slice(len(r.t) // 4, 3 * len(r.t) // 4)
    th, om = r.state[mid, 1, 2], r.inputs[mid, 1, 1]
    pj = r.reference[mid, 0, :, 1]
    pred = (-pj[:, 0] * np.sin(th) + pj[:, 1] * np.cos(th)) / (0.5 * np.cos(bearing))
    np.testing.assert_allclose(om, pred, atol=1e-4)
