"""Tracking laws beside the flatness law (flatlab.laws) and the comparison machinery."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scenarios
from scipy.optimize import minimize

from flatlab import compare, engine, laws, paper, paths
from flatlab.engine import LawContext, TrackingLaw, law_names, make_law
from flatlab.flatness import flat_to_state
from flatlab.run import run_scenario
from flatlab.scenario import ScenarioError, loads_scenario
from flatlab.simulate import simulate_formation, simulate_tracking
from flatlab.tracking import ControllerConfig, FlatGains

NEW = ("kanayama", "linearized", "dfl_qp")
GAINS = FlatGains.from_pairs((2.0, 1.0), (9.0, 6.0))


def _ctx(options=None, rho0=None, rho1=None, config=None):
    return LawContext(
        np.array([2.0, 9.0]) if rho0 is None else rho0,
        np.array([1.0, 6.0]) if rho1 is None else rho1,
        ControllerConfig() if config is None else config,
        options=dict(options or {}),
    )


def _reverse_route():
    return paths.waypoints([[0.0, 0.0], [1.5, 0.0], [0.9, 0.3], [0.6, 0.5]], 20.0, stop_at=[1])


PATHS = {
    "paper": paper.leader_trajectory(),
    "circle": paths.circle((0.0, 1.0), 1.0, 20.0),
    "figure_eight": paths.lemniscate((0.0, 0.0), 1.0, 30.0),
    "stop_and_reverse": _reverse_route(),
}


# --- registry ----------------------------------------------------------------------------


def test_registry_has_every_law_and_they_fit_the_protocol():
    assert set(("flatness",) + NEW) <= set(law_names())
    for name in NEW:
        law = make_law(name, _ctx())
        assert isinstance(law, TrackingLaw)
        assert type(law).registered_name == name
    with pytest.raises(ValueError, match="law must be one of"):
        make_law("pure_pursuit", _ctx())
    with pytest.raises(ValueError, match="already registered"):
        engine.register_law("kanayama")(
            type("Other", (), {"from_context": classmethod(lambda cls, ctx: cls())})
        )


def test_unknown_and_out_of_range_options_name_the_key():
    with pytest.raises(laws.LawOptionError) as err:
        make_law("kanayama", _ctx({"kq": 1.0}))
    assert err.value.key == "kq" and "kx, ky, ktheta, kv, speed" in str(err.value)
    with pytest.raises(laws.LawOptionError, match="v_eps: must be a number in"):
        make_law("dfl_qp", _ctx({"v_eps": 0.0}))
    with pytest.raises(laws.LawOptionError, match="zeta"):
        make_law("linearized", _ctx({"zeta": float("nan")}))
    assert set(laws.law_options("desai")) == {"a1", "a2", "d", "kv", "exact_ff"}


# --- the reference posture ---------------------------------------------------------------


@pytest.mark.parametrize("name", list(PATHS))
def test_reference_posture_is_the_plans_state(name):
    path = PATHS[name]
    t = np.linspace(path.t0, path.tf, 801)[1:-1]
    flag = path.flag(t, 2)
    state, inputs = path.state(t)
    sign = paths.path_direction(path, t)
    th_r, v_r, u_r, w_r, moving = laws.reference_posture(flag, state[..., 2], sign)
    m = moving & (np.abs(state[..., 3]) > 1e-6)
    assert m.mean() > 0.9
    np.testing.assert_allclose(np.cos(th_r - state[..., 2])[m], 1.0, atol=1e-9)
    np.testing.assert_allclose(v_r[m], state[m, 3], atol=1e-12)
    np.testing.assert_allclose(u_r[m], inputs[m, 0], atol=1e-9)
    np.testing.assert_allclose(w_r[m], inputs[m, 1], rtol=1e-7, atol=1e-9)


def test_reference_posture_at_rest_follows_flat_to_state():
    # at rest, starting along +y: the heading is the direction of F''
    flag = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.3]])
    th, v, u, w, moving = laws.reference_posture(flag, np.array(2.5), np.array(1.0))
    st, inp = flat_to_state(flag)
    assert not moving and v == 0 and w == 0
    np.testing.assert_allclose([th, u], [st[2], inp[0]])
    # nothing moves: the robot's own heading (no heading imposed)
    still = np.zeros((2, 3))
    assert laws.reference_posture(still, np.array(0.7))[0] == pytest.approx(0.7)
    # free sense (sigma = 0): the one nearer the robot's heading
    moving_flag = np.array([[0.0, 0.1, 0.0], [0.0, 0.0, 0.0]])
    th_b, v_b = laws.reference_posture(moving_flag, np.array(3.0), np.array(0.0))[:2]
    assert np.cos(th_b) == pytest.approx(-1.0) and v_b == pytest.approx(-0.1)


def test_matched_frequency_picks_the_slower_output():
    wn, z = laws.matched_frequency(
        np.array([[2.0, 9.0], [16.0, 1.0]]), np.array([[1.0, 6.0], [8.0, 2.0]])
    )
    np.testing.assert_allclose(wn, [np.sqrt(2.0), 1.0])
    np.testing.assert_allclose(z, [1.0 / (2 * np.sqrt(2.0)), 1.0])


# --- equations ---------------------------------------------------------------------------


def test_kanayama_error_dynamics_and_feedforward_sympy():
    sp = pytest.importorskip("sympy")
    t = sp.symbols("t")
    x, y, th, xr, yr, thr = (sp.Function(n)(t) for n in ("x", "y", "th", "xr", "yr", "thr"))
    v, w, vr, wr = sp.symbols("v omega v_r omega_r")
    ex = sp.cos(th) * (xr - x) + sp.sin(th) * (yr - y)
    ey = -sp.sin(th) * (xr - x) + sp.cos(th) * (yr - y)
    subs = {
        x.diff(t): v * sp.cos(th),
        y.diff(t): v * sp.sin(th),
        th.diff(t): w,
        xr.diff(t): vr * sp.cos(thr),
        yr.diff(t): vr * sp.sin(thr),
        thr.diff(t): wr,
    }
    dex = ex.diff(t).subs(subs)
    dey = ey.diff(t).subs(subs)
    eth = thr - th
    assert sp.simplify(dex - (w * ey - v + vr * sp.cos(eth))) == 0
    assert sp.simplify(dey - (-w * ex + vr * sp.sin(eth))) == 0
    # linearisation of Kanayama's closed loop at v_r = V, omega_r = 0 with the matched gains
    s, wn, z, V = sp.symbols("s omega_n zeta V", positive=True)
    kx, ky, kt = 2 * z * wn, wn**2 / V**2, 2 * z * wn / V
    e = sp.Matrix(sp.symbols("e1 e2 e3"))
    om = V * (ky * e[1] + kt * sp.sin(e[2]))
    vv = V * sp.cos(e[2]) + kx * e[0]
    f = sp.Matrix([om * e[1] - vv + V * sp.cos(e[2]), -om * e[0] + V * sp.sin(e[2]), -om])
    A = f.jacobian(e).subs({k: 0 for k in e})
    char = sp.factor((s * sp.eye(3) - A).det())
    assert sp.expand(char - (s + 2 * z * wn) * (s**2 + 2 * z * wn * s + wn**2)) == 0


def test_linearized_gain_schedule_places_the_poles_sympy():
    sp = pytest.importorskip("sympy")
    s, z, g = sp.symbols("s zeta g", positive=True)
    vr, wr = sp.symbols("v_r omega_r", real=True)
    a = sp.sqrt(wr**2 + g * vr**2)
    k1 = k3 = 2 * z * a
    k2 = g * vr
    A = sp.Matrix([[0, wr, 0], [-wr, 0, vr], [0, 0, 0]])
    B = sp.Matrix([[1, 0], [0, 0], [0, 1]])
    K = sp.Matrix([[-k1, 0, 0], [0, -k2, -k3]])
    char = (s * sp.eye(3) - (A + B * K)).det()
    assert sp.simplify(sp.expand(char - (s + 2 * z * a) * (s**2 + 2 * z * a * s + a**2))) == 0


def test_linearized_law_matches_the_frozen_linear_system_numerically():
    # the law's (v, omega) near the reference against w = -K e of the linear design
    law = make_law("linearized", _ctx({"zeta": 0.7, "g": 30.0}))
    vr, wr, thr = 0.3, 0.4, 0.2
    flag = np.array(
        [
            [0.0, vr * np.cos(thr), -vr * wr * np.sin(thr)],
            [0.0, vr * np.sin(thr), vr * wr * np.cos(thr)],
        ]
    )
    k1, k2, k3 = law.gains(vr, wr)
    a = np.sqrt(wr**2 + 30.0 * vr**2)
    np.testing.assert_allclose([k1, k2, k3], [1.4 * a, 9.0, 1.4 * a])
    A = np.array([[0, wr, 0], [-wr, 0, vr], [0, 0, 0]])
    B = np.array([[1, 0], [0, 0], [0, 1.0]])
    K = np.array([[k1, 0, 0], [0, k2, k3]])
    poles = np.sort_complex(np.linalg.eigvals(A - B @ K))
    want = np.sort_complex(np.concatenate([[-2 * 0.7 * a], np.roots([1, 1.4 * a, a**2])]))
    np.testing.assert_allclose(poles, want, atol=1e-9)
    # the law itself: (v, omega) = (v_r cos e3 + k1 e1, omega_r + k2 e2 + k3 e3)
    e = np.array([0.01, -0.02, 0.03])
    state = np.array(
        [
            -e[0] * np.cos(thr - e[2]) + e[1] * np.sin(thr - e[2]),
            -e[0] * np.sin(thr - e[2]) - e[1] * np.cos(thr - e[2]),
            thr - e[2],
            0.0,
        ]
    )
    ex, ey, eth = laws.posture_error(state, flag[:, 0], thr)
    np.testing.assert_allclose([ex, ey, eth], e, atol=1e-12)
    (u, w), _, _ = law(state, flag)
    np.testing.assert_allclose(w, wr + k2 * e[1] + k3 * e[2], rtol=1e-12)


def test_dfl_qp_closed_form_is_the_qp_minimiser():
    rng = np.random.default_rng(3)
    law = make_law("dfl_qp", _ctx({"v_eps": 0.05}, config=ControllerConfig(omega_max=1.5)))
    eps = 0.05**2
    for _ in range(20):
        state = np.array([*rng.normal(size=2), rng.uniform(-3, 3), rng.normal(scale=0.1)])
        ref = rng.normal(scale=0.3, size=(2, 3))
        (u, w), _, _ = law(state, ref)
        th, v = state[2], state[3]
        et, en = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
        delta = (
            ref[:, 2]
            + np.array([1.0, 6.0]) * (ref[:, 1] - v * et)
            + np.array([2.0, 9.0]) * (ref[:, 0] - state[:2])
        )
        w_r = laws.reference_posture(ref, th)[3]

        def cost(z, delta=delta, et=et, en=en, v=v, w_r=w_r):
            s = delta - z[0] * et - v * z[1] * en
            return s @ s + eps * (z[1] - w_r) ** 2

        best = minimize(cost, [0.0, 0.0], bounds=[(None, None), (-1.5, 1.5)], tol=1e-14)
        np.testing.assert_allclose([u, w], best.x, atol=1e-6)
        assert cost([u, w]) <= best.fun + 1e-12


def test_dfl_qp_is_defined_at_rest_and_exact_when_moving():
    law = make_law("dfl_qp", _ctx({"v_eps": 0.02}, config=ControllerConfig(omega_max=np.inf)))
    flat = make_law("flatness", _ctx(config=ControllerConfig(omega_max=np.inf)))
    ref = np.array([[0.1, 0.2, 0.05], [0.0, 0.1, -0.02]])
    (u, w), guarded, _ = law(np.array([0.0, 0.0, 0.3, 0.0]), ref)
    assert np.isfinite([u, w]).all() and guarded
    assert w == pytest.approx(laws.reference_posture(ref, 0.3)[3])  # omega_r at v = 0
    fast = np.array([0.0, 0.0, 0.3, 2.0])  # v^2 >> eps: the exact inversion of eq. (20)
    np.testing.assert_allclose(law(fast, ref)[0], flat(fast, ref)[0], rtol=2e-4)


def test_desai_regulates_separation_and_bearing_first_order():
    ctx = LawContext(
        np.array([[2.0, 9.0], [3.0, 8.0]]),
        np.array([[1.0, 6.0], [2.0, 5.0]]),
        ControllerConfig(omega_max=np.inf),
        options={"a1": 1.3, "a2": 0.7},
    )
    law = laws.DesaiLaw(ctx, [np.nan, 0.5], [np.nan, 0.4])
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(10):
        par = np.array([*rng.normal(size=2), rng.uniform(-3, 3), rng.uniform(0.05, 0.4)])
        wp = rng.normal(scale=0.5)
        fol = np.array([*(par[:2] + rng.normal(scale=0.4, size=2)), rng.uniform(-3, 3), 0.0])
        # with the follower at the commanded speed: l' and psi' are the first-order loops
        (u, w), _, _ = law(fol, par, np.array([0.0, wp]), 1)
        sep, psi = law.separation(fol, par)
        v_cmd = u / law.kv[1]  # u_bar = k_v (v_cmd - v) with v = 0 and a parent at u = 0
        fol2 = fol + h * np.array([v_cmd * np.cos(fol[2]), v_cmd * np.sin(fol[2]), w, 0.0])
        par2 = par + h * np.array([par[3] * np.cos(par[2]), par[3] * np.sin(par[2]), wp, 0.0])
        sep2, psi2 = law.separation(fol2, par2)
        np.testing.assert_allclose((sep2 - sep) / h, 1.3 * (law.l_d[1] - sep), atol=1e-4)
        dpsi = (psi2 - psi + np.pi) % (2 * np.pi) - np.pi
        want = 0.7 * ((law.psi_d[1] - psi + np.pi) % (2 * np.pi) - np.pi)
        np.testing.assert_allclose(dpsi / h, want, atol=1e-4)


def test_desai_exact_feedforward_is_the_derivative_of_v_cmd():
    """exact_ff = 1: dv_cmd/dt equals the finite-difference rate of v_cmd along the loops
    (follower at v_cmd, parent at a constant acceleration and turn rate); the default, the
    parent's acceleration only, misses it while the formation turns."""
    ctx = LawContext(
        np.array([[2.0, 9.0], [3.0, 8.0]]),
        np.array([[1.0, 6.0], [2.0, 5.0]]),
        ControllerConfig(omega_max=np.inf),
        options={"a1": 1.3, "a2": 0.7, "exact_ff": 1},
    )
    law = laws.DesaiLaw(ctx, [np.nan, 0.5], [np.nan, 0.4])
    approx = laws.DesaiLaw(
        LawContext(ctx.rho0, ctx.rho1, ctx.config, options={"a1": 1.3, "a2": 0.7}),
        [np.nan, 0.5],
        [np.nan, 0.4],
    )
    rng = np.random.default_rng(11)
    h = 1e-5
    misses = []
    for _ in range(10):
        par = np.array([*rng.normal(size=2), rng.uniform(-3, 3), rng.uniform(0.05, 0.4)])
        up, wp = rng.normal(scale=0.2), rng.normal(scale=0.5)
        fol = np.array([*(par[:2] + rng.normal(scale=0.4, size=2)), rng.uniform(-3, 3), 0.0])

        def step(fol, par, sign, up=up, wp=wp):  # central differences: both moved by +-h
            v_cmd, _, w = law.commands(fol, par, np.array([up, wp]), 1)
            f = fol + sign * h * np.array([v_cmd * np.cos(fol[2]), v_cmd * np.sin(fol[2]), w, 0.0])
            p = par + sign * h * np.array(
                [par[3] * np.cos(par[2]), par[3] * np.sin(par[2]), wp, up]
            )
            return law.commands(f, p, np.array([up, wp]), 1)[0]

        rate = (step(fol, par, 1.0) - step(fol, par, -1.0)) / (2 * h)
        _, dv, _ = law.commands(fol, par, np.array([up, wp]), 1)
        # central differences of O(1) functions with h = 1e-5: error ~h^2 + 1e-16 / h
        np.testing.assert_allclose(dv, rate, atol=1e-6)
        misses.append(abs(approx.commands(fol, par, np.array([up, wp]), 1)[1] - rate))
    assert max(misses) > 1e-2
    with pytest.raises(laws.LawOptionError, match="0 or 1"):
        laws.DesaiLaw(LawContext(ctx.rho0, ctx.rho1, options={"exact_ff": 0.5}), [0, 1], [0, 1])


def test_desai_target_puts_the_axle_on_the_slot():
    ctx = LawContext(np.ones((2, 2)) * 4, np.ones((2, 2)) * 4, options={"d": 0.1})
    law = laws.DesaiLaw(ctx, [np.nan, 0.5], [np.nan, 0.6])
    par = np.array([1.0, 2.0, 0.4, 0.2])
    a = 0.6 + 0.4
    slot = par[:2] - 0.5 * np.array([np.cos(a), np.sin(a)])
    fol = np.array([*slot, 0.4, 0.2])
    sep, psi = law.separation(fol, par)
    np.testing.assert_allclose([sep, psi], [law.l_d[1], law.psi_d[1]], atol=1e-12)
    # in formation behind a straight-driving, accelerating parent: its inputs exactly
    (u, w), _, _ = law(fol, par, np.array([0.03, 0.0]), 1)
    np.testing.assert_allclose([u, w], [0.03, 0.0], atol=1e-12)


# --- equilibrium: zero error on the reference gives the feedforward inputs ------------


@pytest.mark.parametrize("name", NEW + ("flatness",))
@pytest.mark.parametrize("path_name", list(PATHS))
def test_equilibrium_gives_the_feedforward(name, path_name):
    path = PATHS[path_name]
    t = np.linspace(path.t0, path.tf, 401)[1:-1]
    flag = path.flag(t, 2)
    state, inputs = path.state(t)
    v = state[..., 3]
    keep = np.abs(v) > 0.02  # above every law's near-rest band (v_floor, v_eps)
    law = make_law(name, _ctx(config=ControllerConfig(omega_max=np.inf)))
    out, guarded, clipped = law(state[keep], flag[keep], None, paths.guard_direction(path, t)[keep])
    assert not clipped.any()
    np.testing.assert_allclose(out, inputs[keep], rtol=1e-7, atol=1e-9)


def test_desai_in_formation_on_a_straight_plan_is_its_parents_motion():
    fm = paper.formation()
    law = laws.formation_follower_law("desai", fm, ControllerConfig(omega_max=np.inf))
    t = np.linspace(1.0, 14.0, 50)
    st, inp = fm.trajectory.state(t)
    # followers with their off-axis point on target and the leader's heading
    for i in (1, 2):
        a = fm.bearings[i] + st[:, 2]
        fol = st.copy()
        fol[:, :2] = st[:, :2] - fm.distances[i] * np.stack([np.cos(a), np.sin(a)], -1)
        out, _, _ = law(fol, st, inp, i)
        np.testing.assert_allclose(out, inp, atol=1e-9)


# --- convergence ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NEW)
@pytest.mark.parametrize("path_name", ["circle", "figure_eight", "paper"])
def test_each_law_converges_from_an_offset_while_the_reference_moves(name, path_name):
    path = PATHS[path_name]
    x0 = path.state(np.array([path.t0]))[0][0].copy()
    x0[:2] += (0.04, -0.03)
    x0[2] += 0.2
    law = make_law(name, _ctx({"speed": 0.2} if name != "dfl_qp" else {}))
    res = simulate_tracking(path, GAINS, dt=0.02, initial=x0[:3], law=law)
    e = np.linalg.norm(res.error, axis=-1)
    mid = np.searchsorted(res.t, path.t0 + 0.75 * (path.tf - path.t0))
    assert e[0] == pytest.approx(0.05)
    assert e[mid] < 0.1 * e[0]
    assert np.isfinite(res.state).all()


def test_linearized_law_stops_correcting_when_the_reference_rests():
    # theory: every gain of the schedule vanishes with v_r = omega_r = 0 (local LTV law)
    path = PATHS["paper"]
    law = make_law("linearized", _ctx())
    x0 = np.array([0.05, -0.05, 0.0])
    res = simulate_tracking(path, GAINS, dt=0.02, initial=x0, law=law, duration=0.5)
    assert np.abs(res.inputs[0]).max() < 1e-9  # at t0 the reference rests
    assert np.linalg.norm(res.error[0]) == pytest.approx(np.hypot(0.05, 0.05))


def test_desai_followers_converge_on_the_paper_formation():
    fm = paper.formation()
    law = laws.formation_follower_law("desai", fm)
    res = simulate_formation(
        fm, initial=paper.table2_initial_poses(), dt=0.02, duration=15.0, follower_law=law
    )
    assert np.linalg.norm(res.error[0, 1:], axis=-1).min() > 0.1
    assert np.abs(res.distance_error[-1, 1:]).max() < 1e-3
    assert np.abs(res.bearing_error[-1, 1:]).max() < 1e-3


@pytest.mark.parametrize("name", NEW)
def test_laws_run_on_the_dynamic_plant(name):
    case = compare.cases()["paper"]
    res, _ = compare.run_case(case, name, "slot", plant="dynamic", dt=0.02)
    err = np.linalg.norm(res.error, axis=-1)
    assert np.isfinite(res.state).all()
    assert err[len(err) // 2 :].max() < 0.1 and err.max() < 0.34


# --- scenarios ---------------------------------------------------------------------------

BASE = (
    "dt = 0.02\n"
    + scenarios.leader(15.0)
    + scenarios.follower("f1", distance=0.5, bearing=0.5)
    + "initial = [-0.5, -0.2, 0.0]\n"
)


def _error(text):
    with pytest.raises(ScenarioError) as err:
        loads_scenario(BASE + text, "x.toml")
    return str(err.value)


@pytest.mark.parametrize(
    ("text", "start"),
    [
        ('[controller]\nlaw = "kanayma"', "x.toml: controller.law: must be one of"),
        (
            '[controller]\nlaw = "kanayama"\n[controller.kanayama]\nkq = 1.0',
            "x.toml: controller.kanayama.kq: law 'kanayama' takes no option 'kq'",
        ),
        (
            '[controller]\nlaw = "dfl_qp"\n[controller.dfl_qp]\nv_eps = -1',
            "x.toml: controller.dfl_qp.v_eps: must be a number in [1e-06, 1000]",
        ),
        (
            '[controller]\nlaw = "kanayama"\n[controller.linearized]\nzeta = 1.0',
            "x.toml: controller.linearized: gains of law 'linearized', but controller.law",
        ),
        ("[controller]\nkanayama = 3", "x.toml: controller.kanayama: must be a table"),
        ("[controller.flatness]\nkx = 1", "x.toml: controller.flatness: law 'flatness' takes no"),
        ('[formation]\nfollower_law = "dsai"', "x.toml: formation.follower_law: must be one of"),
        ("[controller.desai]\nd = 0.1", "x.toml: controller.desai: gains of follower_law 'desai'"),
        (
            '[formation]\nfollower_law = "desai"\n[controller.desai]\nd = "a"',
            "x.toml: controller.desai.d: must be a number",
        ),
        (
            '[formation]\nfollower_law = "desai"\nbearing_frame = "follower"',
            "x.toml: formation.follower_law: 'desai' measures",
        ),
        (
            '[formation]\nbearing_frame = "follower"\n[controller]\nlaw = "kanayama"',
            "x.toml: controller.law: bearing_frame = 'follower'",
        ),
        (
            '[plant]\nmodel = "dynamic"\n[controller]\nlaw = "linearized"\nvariant = "pid"',
            "x.toml: controller.variant: 'pid' adds integral action",
        ),
    ],
)
def test_scenario_key_errors(text, start):
    assert _error(text).startswith(start)


def test_scenario_laws_and_gains_are_read():
    sc = loads_scenario(
        BASE + '[controller]\nlaw = "kanayama"\n[controller.kanayama]\n'
        'kx = 2\nspeed = 0.3\n[formation]\nfollower_law = "desai"\n'
        "[controller.desai]\nd = 0.05\n",
        "x.toml",
    )
    assert sc.controller.law == "kanayama" and sc.controller.law_options == {
        "kx": 2.0,
        "speed": 0.3,
    }
    assert sc.formation.follower_law == "desai" and sc.controller.desai_options == {"d": 0.05}
    fm, res = run_scenario(sc)
    assert np.isfinite(res.state).all()
    assert np.abs(res.distance_error[-1, 1]) < 0.01


def test_explicit_default_law_is_the_default_run():
    a = run_scenario(loads_scenario(BASE, "a.toml"))[1]
    b = run_scenario(
        loads_scenario(
            BASE + '[controller]\nlaw = "flatness"\n[formation]\nfollower_law = "slot"\n', "b.toml"
        )
    )[1]
    assert np.array_equal(a.state, b.state) and np.array_equal(a.inputs, b.inputs)


@pytest.mark.parametrize("law", NEW)
def test_every_law_runs_from_a_scenario_on_the_dynamic_plant_with_desai(law):
    sc = loads_scenario(
        BASE + f'[controller]\nlaw = "{law}"\n[formation]\nfollower_law = '
        '"desai"\n[plant]\nmodel = "dynamic"\n',
        "x.toml",
    )
    fm, res = run_scenario(sc)
    assert np.isfinite(res.state).all()
    assert np.linalg.norm(res.error[-1], axis=-1).max() < 0.05


def test_cli_exit_2_names_the_key(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "bad.toml"
    path.write_text(BASE + '[controller]\nlaw = "kanayama"\n[controller.kanayama]\nkz = 1\n')
    out = subprocess.run(
        [sys.executable, "-m", "flatlab.cli", "simulate", str(path)], capture_output=True, text=True
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.kanayama.kz" in lines[0]


# --- comparison machinery ----------------------------------------------------------------


def test_case_metrics_and_table():
    case = compare.cases()["paper"]
    rows, results = compare.compare_case(
        case, law_sets=(("flatness", "flatness", "slot"), ("kanayama", "kanayama", "slot"))
    )
    row = rows["flatness"]
    res = results["flatness"]
    err = np.linalg.norm(res.error, axis=-1)
    assert row["max_err"] == pytest.approx(err.max())
    assert row["final_err"] == pytest.approx(err[-1].max())
    power = res.inputs[..., 0] ** 2 + res.inputs[..., 1] ** 2
    assert row["effort"] == pytest.approx(np.trapezoid(power, res.t, axis=0).sum())
    heads = compare.planned_headings(case.formation, case.formation.trajectory.tf)
    np.testing.assert_allclose(heads, np.arctan2(0.5, 1.5), atol=1e-9)
    text = compare.comparison_table(rows)
    assert text.splitlines()[0].startswith("law") and len(text.splitlines()) == 3
    assert compare.best_by(rows, "effort") in rows


def test_comparison_tables_as_html_and_text():
    """The notebook's tables: HTML with each column's smallest value in bold, the same
    numbers as the text table, names escaped; the timing table has one column per case."""
    import html
    import re

    inf = float("inf")
    rows = {
        "flatness": {k: 1.0 for k, _ in compare.COLUMNS} | {"us_per_step": 12.3},
        "a<b": {k: 2.0 for k, _ in compare.COLUMNS} | {"max_err": 0.5, "us_per_step": 45.6},
    }
    t = compare.comparison_display(rows, caption="kinematic plant")
    assert repr(t) == "kinematic plant\n" + compare.comparison_table(rows)
    page = t._repr_html_()
    assert "<caption>kinematic plant</caption>" in page and "a&lt;b" in page and "a<b" not in page
    body = page.split("<tbody>")[1]
    cells = re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", body)
    n = len(compare.COLUMNS) + 1
    first, second = cells[:n], cells[n:2 * n]
    assert second[1] == "<b>0.5</b>" and first[1] == "1"  # max_err: the other law wins
    assert first[2] == "<b>1</b>" and second[2] == "2"  # rms_err: flatness wins
    assert len(re.findall("<tr>", body)) == 2
    tables = {"paper": rows, "circle": {k: dict(v, us_per_step=inf) for k, v in rows.items()}}
    timing = compare.timing_display(tables)
    assert timing.headings == ("law", "paper", "circle")
    assert timing.cells[0][:2] == ("flatness", "12") and timing.cells[1][1] == "46"
    assert "paper" in repr(timing).splitlines()[1]
    win = compare.winners_display(tables)
    assert repr(win).endswith(compare.winners(tables))
    assert html.unescape(win._repr_html_()).count("a<b") == 2  # max err in both tables


# --- limits and generated scenarios --------------------------------------------------------


@pytest.mark.parametrize("name", NEW)
def test_wheel_saturation_holds_the_speed_and_limits_the_turn(name):
    from flatlab.params import RobotParams

    model = RobotParams()
    v_max = model.wheel_speed_max * model.r
    cfg = ControllerConfig(saturate_wheels=True)
    law = make_law(name, LawContext(np.array([2.0, 9.0]), np.array([1.0, 6.0]), cfg, model))
    # far ahead and to the side of a fast reference: the law wants to speed up and turn
    ref = np.array([[2.0, 1.5, 0.5], [1.0, 0.0, 0.5]])
    (u, w), _, clipped = law(np.array([0.0, 0.0, 0.0, v_max]), ref)
    assert u <= 0.0 and w == 0.0 and clipped  # no room left for either
    (u, w), _, _ = law(np.array([0.0, 0.0, 0.0, 0.5 * v_max]), ref)
    assert abs(w) <= (v_max - 0.5 * v_max) / model.b + 1e-12


hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies


@hypothesis.settings(max_examples=12, deadline=None, derandomize=True)
@hypothesis.given(
    law=st.sampled_from(("flatness",) + NEW),
    follower=st.sampled_from(("slot", "desai")),
    key=st.sampled_from(("kx", "ky", "ktheta", "kv", "speed", "zeta", "g", "v_eps", "a1", "d")),
    value=st.one_of(st.floats(-1.0, 5.0), st.just(float("inf")), st.text(max_size=2)),
    dynamic=st.booleans(),
)
def test_generated_law_scenarios_run_or_name_the_key(law, follower, key, value, dynamic):
    table = "desai" if key in ("a1", "d") else law
    text = BASE.replace("duration = 15.0", "duration = 4.0").replace("dt = 0.02", "dt = 0.05")
    literal = json.dumps(value, ensure_ascii=False) if isinstance(value, str) else repr(value)
    text += f'[controller]\nlaw = "{law}"\n[controller.{table}]\n{key} = {literal}\n'
    text += f'[formation]\nfollower_law = "{follower}"\n'
    if dynamic:
        text += '[plant]\nmodel = "dynamic"\n'
    try:
        sc = loads_scenario(text, "g.toml")
    except ScenarioError as err:
        assert str(err).startswith("g.toml: controller.")
        return
    assert isinstance(value, float) and 0 < value < np.inf
    assert key in laws.law_options(table)
    assert table != "desai" or follower == "desai"
    _, res = run_scenario(sc)
    assert np.isfinite(res.state).all()


@pytest.mark.parametrize(
    ("law", "follower"), [("kanayama", "slot"), ("linearized", "desai"), ("dfl_qp", "slot")]
)
def test_monte_carlo_runs_the_scenarios_law(law, follower):
    from flatlab.run import run_monte_carlo

    text = BASE.replace("duration = 15.0", "duration = 6.0").replace("dt = 0.02", "dt = 0.05")
    mc_text = (
        '[plant]\nmodel = "dynamic"\n[uncertainty]\nm = 0.1\n[monte_carlo]\ntrials = 3\nseed = 4\n'
    )
    flat = run_monte_carlo(loads_scenario(text + mc_text, "m.toml"))
    kan = run_monte_carlo(
        loads_scenario(
            text + mc_text + f'[controller]\nlaw = "{law}"\n'
            f'[formation]\nfollower_law = "{follower}"\n',
            "m.toml",
        )
    )
    assert flat.trials == kan.trials == 3
    assert np.isfinite(kan.metrics["max_tracking_error"]).all()
    assert not np.allclose(flat.metrics["rms_tracking_error"], kan.metrics["rms_tracking_error"])
