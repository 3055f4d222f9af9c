"""Symbolic derivations (flatlab.derivations) against the numeric models (flatlab.models)."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from scipy.integrate import solve_ivp  # noqa: E402

from flatlab import derivations as der  # noqa: E402
from flatlab import models  # noqa: E402
from flatlab.params import RobotParams  # noqa: E402

RNG_SEED = 20240611


def _random_params(rng: np.random.Generator, **extra) -> RobotParams:
    return RobotParams(
        r=rng.uniform(0.02, 0.2),
        b=rng.uniform(0.05, 0.5),
        d=rng.uniform(0.0, 0.3),
        m=rng.uniform(1.0, 50.0),
        I=rng.uniform(0.01, 2.0),
        **extra,
    )


@pytest.fixture(scope="module")
def dyn():
    return der.lagrange_dalembert_dynamics()


@pytest.fixture(scope="module")
def reduced_fn(dyn):
    s = dyn.symbols
    args = (s["v"], s["omega"], s["tau_r"], s["tau_l"], s["m"], s["I"], s["d"], s["r"], s["b"])
    return sp.lambdify(args, [dyn.vdot, dyn.omegadot], "numpy")


# --- Lagrange-d'Alembert derivation ------------------------------------------------------


def test_derived_reduced_dynamics_is_the_expected_closed_form(dyn):
    s = dyn.symbols
    m, inertia, r, b, d = s["m"], s["I"], s["r"], s["b"], s["d"]
    v, w, tr, tl = s["v"], s["omega"], s["tau_r"], s["tau_l"]
    assert der.is_zero(dyn.vdot - (d * w**2 + (tr + tl) / (r * m)))
    assert der.is_zero(dyn.omegadot - (b * (tr - tl) / r - m * d * v * w) / (inertia + m * d**2))


def test_derived_dynamics_equals_models_dynamic_rhs(reduced_fn):
    """Key check: flatlab.models.dynamic_rhs (friction off) is the derived model."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        p = _random_params(rng)
        n = 50
        state = np.column_stack(
            [
                rng.uniform(-5, 5, n),
                rng.uniform(-5, 5, n),
                rng.uniform(-np.pi, np.pi, n),
                rng.uniform(-2, 2, n),
                rng.uniform(-3, 3, n),
            ]
        )
        tau = rng.uniform(-2, 2, (n, 2))
        rhs = models.dynamic_rhs(state, tau, p)
        vdot, wdot = reduced_fn(state[:, 3], state[:, 4], tau[:, 0], tau[:, 1],
                                p.m, p.I, p.d, p.r, p.b)
        np.testing.assert_allclose(rhs[:, 3], vdot, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rhs[:, 4], wdot, rtol=1e-12, atol=1e-12)
        kin = models.unicycle_rhs(state[:, :3], state[:, 3:])
        np.testing.assert_allclose(rhs[:, :3], kin, rtol=0, atol=1e-14)


def test_paper_eq6_differs_from_derived_exactly_in_torque_signs(reduced_fn):
    cmp_ = der.compare_dynamics()
    status = {(t.equation, t.term): t.status for t in cmp_.terms}
    assert status == {
        ("vdot", "drift"): "match",
        ("vdot", "tau_r"): "sign flip",
        ("vdot", "tau_l"): "sign flip",
        ("omegadot", "drift"): "match",
        ("omegadot", "tau_r"): "sign flip",
        ("omegadot", "tau_l"): "sign flip",
    }
    assert cmp_.torque_signs_flipped
    assert cmp_.paper_equals_derived_with_negated_torques
    assert cmp_.eq7_consistent_with_eq6
    assert der.is_zero(cmp_.eq7_residual)
    assert der.is_zero(cmp_.kinematic_rows_residual)

    # numerically: eq. (6) at tau equals the derived model at -tau, and not at +tau
    pap = der.paper_dynamics()
    ps = pap.symbols
    f6 = sp.lambdify(
        (ps["x3"], ps["x4"], ps["x5"], ps["u1"], ps["u2"], ps["m"], ps["I"], ps["d"],
         ps["R"], ps["b"]),
        list(pap.eq6[3:, 0]),
        "numpy",
    )
    rng = np.random.default_rng(RNG_SEED + 1)
    p = _random_params(rng)
    v, w, tr, tl = rng.uniform(-1, 1, (4, 30))
    paper = np.array(f6(0.0, v, w, tr, tl, p.m, p.I, p.d, p.r, p.b))
    derived_neg = np.array(reduced_fn(v, w, -tr, -tl, p.m, p.I, p.d, p.r, p.b))
    derived = np.array(reduced_fn(v, w, tr, tl, p.m, p.I, p.d, p.r, p.b))
    np.testing.assert_allclose(paper, derived_neg, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(paper - derived)) > 1e-3


def test_printed_matrices_of_eq4(dyn):
    cmp_ = der.compare_dynamics()
    assert cmp_.M_matches and cmp_.V_matches and cmp_.E_matches
    assert len(cmp_.eq4_expanded_issues) == 3
    assert any("printed twice" in s for s in cmp_.eq4_expanded_issues)
    assert any("scalar" in s for s in cmp_.eq4_expanded_issues)


def test_inertia_matrix_symmetric_positive_definite(dyn):
    M = dyn.M
    assert der.is_zero(M - M.T)
    minors = [sp.simplify(M[:k, :k].det()) for k in (1, 2, 3)]
    assert all(mi.is_positive for mi in minors), minors
    m, inertia = dyn.symbols["m"], dyn.symbols["I"]
    assert der.is_zero(minors[2] - m**2 * inertia)
    s = dyn.symbols
    fM = sp.lambdify((s["theta"], s["m"], s["I"], s["d"]), M, "numpy")
    rng = np.random.default_rng(RNG_SEED + 2)
    for _ in range(50):
        p = _random_params(rng)
        Mn = np.array(fM(rng.uniform(-np.pi, np.pi), p.m, p.I, p.d), dtype=float)
        assert np.all(np.linalg.eigvalsh(Mn) > 0)


def test_constraint_and_null_space(dyn):
    assert der.is_zero(dyn.S.T * dyn.A.T)
    assert der.is_zero(dyn.A * dyn.S)
    assert dyn.A.shape == (1, 3)
    assert dyn.S.shape == (3, 2)


def test_coriolis_matrix(dyn):
    """V q' is the Euler-Lagrange velocity term and dM/dt - 2V is skew-symmetric."""
    assert der.is_zero(dyn.velocity_term - dyn.V * dyn.qdot)
    s = dyn.symbols
    Mdot = dyn.M.diff(s["theta"]) * s["thetadot"]
    N = Mdot - 2 * dyn.V
    assert der.is_zero(N + N.T)


def test_reduced_equations_and_energy_balance(dyn):
    s = dyn.symbols
    sol = {s["vdot"]: dyn.vdot, s["omegadot"]: dyn.omegadot}
    assert der.is_zero(dyn.reduced.xreplace(sol))
    assert dyn.power_residual == 0
    m, inertia, d = s["m"], s["I"], s["d"]
    v, w = s["v"], s["omega"]
    expected = m * (v**2 + d**2 * w**2) / 2 + inertia * w**2 / 2
    assert der.is_zero(dyn.kinetic_energy_reduced - expected)


# --- energy along simulated trajectories ----------------------------------------------------


def _kinetic_energy(v, w, p: RobotParams):
    return 0.5 * p.m * (v**2 + p.d**2 * w**2) + 0.5 * p.I * w**2


def _simulate_free(p: RobotParams, s0, t_end=5.0):
    sol = solve_ivp(
        lambda t, s: models.dynamic_rhs(s, np.zeros(2), p),
        (0.0, t_end),
        s0,
        rtol=1e-10,
        atol=1e-12,
        t_eval=np.linspace(0.0, t_end, 401),
    )
    assert sol.success
    return sol


def test_energy_conserved_without_torque_and_friction():
    p = RobotParams(r=0.05, b=0.15, d=0.1, m=10.0, I=0.2)
    sol = _simulate_free(p, [0.0, 0.0, 0.3, 0.4, 2.0])
    v, w = sol.y[3], sol.y[4]
    energy = _kinetic_energy(v, w, p)
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-8
    # the offset d couples v and omega, so the test is not trivial
    assert np.ptp(v) > 0.05 and np.ptp(w) > 0.05
    # the CM-offset form is the same function as 0.5 m v^2 + 0.5 (I + m d^2) omega^2
    axle_form = 0.5 * p.m * v**2 + 0.5 * p.yaw_inertia_axle * w**2
    np.testing.assert_allclose(axle_form, energy, rtol=1e-13)
    # while translational and rotational energy alone are not conserved
    assert np.ptp(0.5 * p.m * v**2) > 1e-2


@pytest.mark.parametrize("friction", [{"viscous": 0.05}, {"coulomb": 0.02, "viscous": 0.01}])
def test_energy_decreases_with_friction(friction):
    p = RobotParams(r=0.05, b=0.15, d=0.1, m=10.0, I=0.2, **friction)
    sol = _simulate_free(p, [0.0, 0.0, 0.3, 0.4, 2.0])
    energy = _kinetic_energy(sol.y[3], sol.y[4], p)
    moving = energy[:-1] > 1e-6 * energy[0]
    assert np.all(np.diff(energy)[moving] < 0)  # strictly while the robot moves
    assert np.all(np.diff(energy) < 1e-12 * energy[0])  # never increases beyond round-off
    assert energy[-1] < 0.9 * energy[0]


# --- other model functions ------------------------------------------------------------------


def test_inverse_dynamics_is_exact_inverse_with_friction():
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(10):
        p = _random_params(rng, viscous=rng.uniform(0, 0.1), coulomb=rng.uniform(0, 0.1))
        n = 40
        s = np.column_stack(
            [rng.uniform(-1, 1, (n, 2)), rng.uniform(-np.pi, np.pi, n),
             rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)]
        )
        accel = rng.uniform(-2, 2, (n, 2))
        tau = models.inverse_dynamics(s, accel, p)
        np.testing.assert_allclose(models.dynamic_rhs(s, tau, p)[:, 3:], accel,
                                   rtol=1e-10, atol=1e-10)
        tau2 = rng.uniform(-1, 1, (n, 2))
        acc2 = models.dynamic_rhs(s, tau2, p)[:, 3:]
        np.testing.assert_allclose(models.inverse_dynamics(s, acc2, p), tau2,
                                   rtol=1e-10, atol=1e-10)


def test_wheel_speeds_body_velocity_round_trip(dyn):
    rng = np.random.default_rng(RNG_SEED + 4)
    p = _random_params(rng)
    v, w = rng.uniform(-2, 2, (2, 100))
    wheels = models.wheel_speeds(v, w, p)
    v2, w2 = models.body_velocity(wheels, p)
    np.testing.assert_allclose(v2, v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w2, w, rtol=1e-12, atol=1e-12)
    wheels_in = rng.uniform(-20, 20, (100, 2))
    np.testing.assert_allclose(models.wheel_speeds(*models.body_velocity(wheels_in, p), p),
                               wheels_in, rtol=1e-12, atol=1e-12)
    # consistent with the derivation: wheel speeds = E^T q' on the constraint, eq. (2)
    s = dyn.symbols
    nu = sp.Matrix([s["v"], s["omega"]])
    f = sp.lambdify((s["theta"], s["v"], s["omega"], s["r"], s["b"]),
                    list(dyn.E.T * dyn.S * nu), "numpy")
    theta = rng.uniform(-np.pi, np.pi, 100)
    np.testing.assert_allclose(np.column_stack(f(theta, v, w, p.r, p.b)), wheels,
                               rtol=1e-12, atol=1e-12)


def test_nonholonomic_residual():
    def inputs(t):
        return np.array([0.5 + 0.3 * np.sin(t), 0.8 * np.cos(0.7 * t)])

    sol = solve_ivp(lambda t, q: models.unicycle_rhs(q, inputs(t)), (0.0, 10.0),
                    [0.0, 0.0, 0.2], rtol=1e-10, atol=1e-12, dense_output=True)
    t = np.linspace(0.0, 10.0, 2001)
    q = sol.sol(t).T
    qdot = models.unicycle_rhs(q, np.array([inputs(ti) for ti in t]))
    assert np.max(np.abs(models.nonholonomic_residual(q, qdot))) < 1e-12
    # velocities from finite differences of the sampled trajectory
    qdot_fd = np.gradient(q, t, axis=0, edge_order=2)
    assert np.max(np.abs(models.nonholonomic_residual(q, qdot_fd))) < 1e-4
    # sliding sideways (perpendicular to the heading) violates the constraint
    theta = q[:, 2]
    speed = 0.3
    side = np.column_stack([-speed * np.sin(theta), speed * np.cos(theta), np.zeros_like(theta)])
    np.testing.assert_allclose(models.nonholonomic_residual(q, side), -speed, rtol=1e-12)


def _ivp_reference(rhs, x0, T, U):
    def u_of(t):
        return np.array([np.interp(t, T, row) for row in U])

    sol = solve_ivp(lambda t, x: rhs(x, u_of(t)), (T[0], T[-1]), x0, t_eval=T,
                    rtol=1e-10, atol=1e-12)
    assert sol.success
    return sol.y


def test_nlsys_agree_with_solve_ivp():
    T = np.linspace(0.0, 4.0, 401)
    tol = {"rtol": 1e-10, "atol": 1e-12}

    U_kin = np.vstack([0.5 + 0.2 * np.sin(T), 0.6 * np.cos(1.3 * T)])
    x0 = np.array([0.1, -0.2, 0.3])
    resp = ct.input_output_response(models.kinematic_nlsys(), T, U_kin, x0,
                                    solve_ivp_kwargs=tol)
    ref = _ivp_reference(models.unicycle_rhs, x0, T, U_kin)
    np.testing.assert_allclose(resp.states, ref, rtol=0, atol=1e-6)

    p = RobotParams(viscous=0.01, coulomb=0.005)
    U_dyn = np.vstack([0.2 + 0.1 * np.sin(2 * T), 0.15 - 0.1 * np.cos(T)])
    s0 = np.array([0.0, 0.0, 0.1, 0.2, 0.0])
    resp = ct.input_output_response(models.dynamic_nlsys(p), T, U_dyn, s0,
                                    solve_ivp_kwargs=tol)
    ref = _ivp_reference(lambda s, u: models.dynamic_rhs(s, u, p), s0, T, U_dyn)
    np.testing.assert_allclose(resp.states, ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(resp.outputs, ref, rtol=0, atol=1e-6)
    assert np.ptp(ref[3]) > 0.1  # the robot actually moves

    U_ext = np.vstack([0.1 * np.cos(T), 0.5 * np.sin(T)])
    z0 = np.array([0.0, 0.0, 0.0, 0.3])
    resp = ct.input_output_response(models.extended_nlsys(), T, U_ext, z0,
                                    solve_ivp_kwargs=tol)
    ref = _ivp_reference(models.extended_rhs, z0, T, U_ext)
    np.testing.assert_allclose(resp.states, ref, rtol=0, atol=1e-6)


# --- flatness maps ----------------------------------------------------------------------


def test_flat_map_checks_simplify_to_zero():
    checks = der.verify_flat_maps()
    assert len(checks) >= 30
    nonzero = {k: v for k, v in checks.items() if v != 0}
    assert not nonzero


def test_flat_maps_numerically_against_models():
    fm = der.flat_maps()
    s = fm.symbols
    fwd = sp.lambdify((s["theta"], s["v"], s["ubar"], s["omega"]), list(fm.forward[2:, 0]),
                      "numpy")
    rev = sp.lambdify((s["xdot"], s["ydot"], s["xddot"], s["yddot"]),
                      list(fm.reverse[2:, 0]), "numpy")
    rng = np.random.default_rng(RNG_SEED + 5)
    theta = rng.uniform(-np.pi, np.pi, 200)
    v = rng.uniform(0.05, 2.0, 200)
    ubar, omega = rng.uniform(-1, 1, (2, 200))
    flag = np.array(fwd(theta, v, ubar, omega))
    # first derivatives are the extended model's velocities
    z = np.column_stack([np.zeros(200), np.zeros(200), theta, v])
    zdot = models.extended_rhs(z, np.column_stack([ubar, omega]))
    np.testing.assert_allclose(flag[:2].T, zdot[:, :2], rtol=1e-12, atol=1e-12)
    th2, v2, u2, w2 = rev(*flag)
    np.testing.assert_allclose(np.cos(th2), np.cos(theta), atol=1e-12)
    np.testing.assert_allclose(np.sin(th2), np.sin(theta), atol=1e-12)
    np.testing.assert_allclose([v2, u2, w2], [v, ubar, omega], rtol=1e-10, atol=1e-10)
    assert der.is_zero(fm.decoupling_det - s["v"])


def test_paper_flat_maps_are_wrong_where_claimed():
    fm, pf = der.flat_maps(), der.paper_flat_maps()
    s = fm.symbols
    sub = {s["theta"]: 2.5, s["v"]: 1.0, s["ubar"]: 0.3, s["omega"]: 0.7}
    flag = {k: e.xreplace(sub) for k, e in zip(fm.flag[2:, 0], fm.forward[2:, 0], strict=True)}
    th_printed = float(pf.reverse[2].xreplace(flag))
    th_correct = float(fm.reverse[2].xreplace(flag))
    assert math.isclose(th_correct, 2.5, abs_tol=1e-12)
    assert not math.isclose(math.cos(th_printed), math.cos(2.5), abs_tol=1e-3)
    # arguments swapped back, a one-argument arctangent still loses the quadrant
    swapped = math.atan(float(flag[s["ydot"]] / flag[s["xdot"]]))
    assert math.isclose(swapped, 2.5 - math.pi, abs_tol=1e-12)
    ydd_printed = float(pf.forward[5].xreplace(sub))
    ydd_correct = float(fm.forward[5].xreplace(sub))
    assert math.isclose(ydd_correct - ydd_printed, 2 * 1.0 * 0.7 * math.cos(2.5), rel_tol=1e-12)


# --- formation geometry -----------------------------------------------------------------


def test_formation_geometry():
    fg = der.formation_geometry()
    assert set(fg.checks) >= {"inverse_cos_phi", "inverse_sin_phi", "inverse_distance",
                              "eq11_x", "eq11_y", "eq12_x", "eq12_y"}
    assert all(v == 0 for v in fg.checks.values()), fg.checks
    sym = fg.symbols
    assert fg.paper_bearing_equivalent == -sym["phi"] - 2 * sym["theta"]
    for row in fg.numeric:
        assert row["correct_recovers_phi"]
        assert row["eq9_equals_minus_phi_minus_2theta"]
        special = abs(math.sin(row["phi"] + row["theta"])) < 1e-9
        assert row["eq9_recovers_phi"] == special
    assert any(not r["eq9_recovers_phi"] for r in fg.numeric)


def test_formation_bearing_round_trip_numeric():
    fg = der.formation_geometry()
    sym = fg.symbols
    f_ref = sp.lambdify((sym["x_j"], sym["y_j"], sym["theta"], sym["l"], sym["phi"]),
                        list(fg.follower_reference), "numpy")
    f_b = sp.lambdify((sym["x_j"], sym["y_j"], sym["x_i"], sym["y_i"], sym["theta"]),
                      [fg.bearing, fg.paper_bearing], "numpy")
    rng = np.random.default_rng(RNG_SEED + 6)
    xj, yj, th, phi = rng.uniform(-3, 3, (4, 100))
    ell = rng.uniform(0.1, 2, 100)
    xi, yi = f_ref(xj, yj, th, ell, phi)
    correct, printed = f_b(xj, yj, xi, yi, th)

    def wrap(a):
        return np.angle(np.exp(1j * a))

    np.testing.assert_allclose(wrap(correct - phi), 0, atol=1e-10)
    np.testing.assert_allclose(wrap(printed - (-phi - 2 * th)), 0, atol=1e-10)
    np.testing.assert_allclose(np.hypot(xj - xi, yj - yi), ell, rtol=1e-12)


# --- errata ---------------------------------------------------------------------------------


def test_errata_entries_verified():
    items = der.errata()
    assert all(isinstance(e, der.Erratum) for e in items)
    by_eq = {e.equation: e for e in items}
    required = ["(6), (7)", "(4) expanded", "(5), (6) state list", "(21) theta",
                "(22) F2''", "(9) bearing", "(11), (12)"]
    for key in required:
        assert key in by_eq, key
        assert by_eq[key].verified is True, by_eq[key]
    assert all(e.verified for e in items)
    assert "+ v omega cos theta" in by_eq["(22) F2''"].correct
    assert "atan2" in by_eq["(21) theta"].correct
    assert "as printed" in by_eq["(11), (12)"].correct
    with pytest.raises(AttributeError):
        items[0].verified = False  # frozen
    items.clear()
    assert der.errata()  # a fresh list each call
