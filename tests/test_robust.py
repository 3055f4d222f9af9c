"""Robustness simulator (flatlab.robust): the dynamic plant against the kinematic one, the
steady-error formula under friction and its removal by integral action, every perturbation
switch, seeding and chunking, the Dask path, Monte Carlo summaries, validation, the scenario
sections and the ``monte_carlo`` JSON of ``flatlab simulate``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scenarios import DYNAMIC, ONE_FOLLOWER

import flatlab.paper as paper
from flatlab.cli import main
from flatlab.formation import Formation
from flatlab.params import PERTURBABLE, RobotParams
from flatlab.robust import (
    ACTUATIONS,
    Integral,
    MonteCarloResult,
    RobustResult,
    RobustSetup,
    Uncertainty,
    friction_disturbance,
    monte_carlo,
    simulate_robust,
    steady_error,
)
from flatlab.scenario import ScenarioError, loads_scenario
from flatlab.simulate import simulate_formation
from flatlab.tracking import FlatGains
from flatlab.trajectory import PolynomialTrajectory

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MONTE_CARLO = EXAMPLES / "monte_carlo.toml"
NOMINAL = RobotParams()
FRICTION = NOMINAL.with_(viscous=0.005, coulomb=0.01)  # unknown to the controller
PAPER_GAINS = FlatGains.from_pairs([2.0, 1.0], [9.0, 6.0])
V0 = 0.1  # m/s, cruise speed


@pytest.fixture(scope="module")
def formation():
    return paper.formation()


@pytest.fixture(scope="module")
def short(formation):
    """A 3 s piece of the paper's formation: the perturbation tests' base setup."""
    return RobustSetup(formation, nominal=NOMINAL, duration=3.0)


def cruise(T: float = 20.0) -> Formation:
    """One robot driving along x at constant speed V0 from t = 0 to T."""
    traj = PolynomialTrajectory.from_boundary(0, T, [[0, V0], [0, 0]], [[T * V0, V0], [0, 0]])
    return Formation(traj, PAPER_GAINS, [])


def flat_error(res: RobustResult, trial: int = 0, robot: int = 0) -> np.ndarray:
    """``F_d - F`` of one robot, shape (n, 2)."""
    return res.reference[:, trial, robot, :, 0] - res.state[:, trial, robot, :2]


def same_metrics(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# --- the exact model: the dynamic plant tracks like the kinematic one ---------------------


def test_exact_model_dynamic_plant_tracks_like_the_kinematic_one(formation):
    """nominal == true, nothing perturbed, from the planned start.

    The robust simulator samples the law every dt (zero-order hold) where the kinematic one
    evaluates it continuously; that leaves errors proportional to dt: about 0.05 mm and, at rest
    where 1/v amplifies them, a heading (so bearing) error of 1.2 mrad at dt = 0.01. The
    1 mm / 1 mrad bounds are checked at dt = 0.005, and the first-order scaling between both.
    """
    kin = simulate_formation(formation, dt=0.01)
    runs = {dt: simulate_robust(RobustSetup(formation, nominal=NOMINAL, dt=dt), 1)
            for dt in (0.01, 0.005)}
    fine = runs[0.005]
    m = fine.metrics
    assert np.all(m["final_tracking_error"] < 1e-3) and np.all(m["max_tracking_error"] < 1e-3)
    assert np.all(np.abs(m["final_distance_error"]) < 1e-3)
    assert np.all(np.abs(m["max_distance_error"]) < 1e-3)
    assert np.all(np.abs(m["final_bearing_error"]) < 1e-3)
    assert np.all(m["kept_formation"])
    # the same paths as the kinematic plant (continuous-time law), within 1 mm
    every = int(round(0.01 / 0.005))
    gap = fine.state[::every, 0, :, :2] - kin.state[..., :2]
    assert np.abs(gap).max() < 1e-3
    # the residual comes from sampling the law (zero-order hold): first order in dt
    coarse = runs[0.01].metrics["max_tracking_error"]
    ratio = coarse / m["max_tracking_error"]
    assert np.all((ratio > 1.7) & (ratio < 2.3))
    assert np.all(np.isfinite(fine.torques))


# --- friction: the steady-error formula and integral action --------------------------------


@pytest.fixture(scope="module")
def cruise_runs():
    fm = cruise()
    pd = simulate_robust(RobustSetup(fm, nominal=NOMINAL, true=FRICTION), 1)
    pid = simulate_robust(RobustSetup(fm, nominal=NOMINAL, true=FRICTION,
                                      integral=Integral((1.0, 4.0))), 1)
    return pd, pid


def test_friction_disturbance_formula():
    # each wheel turns at V0 / r and resists with viscous w + coulomb tanh(w / smoothing)
    w = V0 / FRICTION.r
    tau = FRICTION.viscous * w + FRICTION.coulomb * math.tanh(w / FRICTION.coulomb_smoothing)
    assert friction_disturbance(FRICTION, V0) == pytest.approx(2 * tau / (FRICTION.r * FRICTION.m))
    assert friction_disturbance(NOMINAL, V0) == 0.0
    assert steady_error(0.08, 2.0) == pytest.approx(0.04)
    with pytest.raises(ValueError, match="rho0"):
        steady_error(0.08, 0.0)


def test_pd_law_keeps_the_steady_error_w_over_rho0(cruise_runs):
    pd, _ = cruise_runs
    expected = steady_error(friction_disturbance(FRICTION, V0), PAPER_GAINS.x.rho0)
    assert expected > 0.01  # a visible effect: centimetres
    e = flat_error(pd)
    assert e[-1, 0] == pytest.approx(expected, rel=0.03)  # behind, along the track
    assert abs(e[-1, 1]) < 1e-9  # nothing across it on a straight line
    # it is a steady state: the last seconds no longer change
    k = np.searchsorted(pd.t, pd.t[-1] - 2.0)
    assert np.ptp(e[k:, 0]) < 0.01 * expected


def test_integral_action_removes_the_steady_error(cruise_runs):
    pd, pid = cruise_runs
    expected = steady_error(friction_disturbance(FRICTION, V0), PAPER_GAINS.x.rho0)
    e_pd, e_pid = abs(flat_error(pd)[-1, 0]), abs(flat_error(pid)[-1, 0])
    assert e_pid < 1e-3 * expected
    assert e_pid < 1e-3 * e_pd
    final = {k: r.metrics["final_tracking_error"][0, 0] for k, r in (("pd", pd), ("pid", pid))}
    assert final["pid"] < 1e-3 * final["pd"]


@pytest.mark.parametrize("poles_x, poles_y", [
    ([-1.0, -2.0, -3.0], [-2.0, -2.0, -2.0]),                  # distinct / repeated
    ([-1.0, -0.5 + 1.0j, -0.5 - 1.0j], [-4.0, -1.0, -1.0]),    # complex pair / double pole
])
def test_integral_from_poles_places_three_poles(poles_x, poles_y):
    gains, integ = Integral.from_poles(poles_x, poles_y, limit=0.5)
    assert integ.limit == 0.5
    for g, ki, poles in ((gains.x, integ.ki[0], poles_x), (gains.y, integ.ki[1], poles_y)):
        # s^3 + rho1 s^2 + rho0 s + ki has exactly these roots ...
        np.testing.assert_allclose([1.0, g.rho1, g.rho0, ki], np.real(np.poly(poles)), rtol=1e-9)
        # ... as numpy finds them (a triple root only to about eps^(1/3))
        got = np.sort_complex(np.roots([1.0, g.rho1, g.rho0, ki]))
        np.testing.assert_allclose(got, np.sort_complex(np.asarray(poles, complex)), atol=1e-4)
        assert g.rho1 * g.rho0 > ki  # Hurwitz, so check() accepts it
    integ.check(gains)


def test_integral_from_poles_rejects_bad_poles():
    with pytest.raises(ValueError, match="3 poles"):
        Integral.from_poles([-1.0, -2.0], [-1.0, -2.0, -3.0])
    with pytest.raises(ValueError, match="left half-plane"):
        Integral.from_poles([-1.0, -2.0, 0.5], [-1.0, -2.0, -3.0])


@pytest.mark.parametrize("ki", [2.0, 2.5, 100.0])
def test_integral_check_rejects_unstable_pid(ki):
    with pytest.raises(ValueError, match=r"ki\[0\].*unstable.*rho1 \* rho0 = 2"):
        Integral((ki, 1.0)).check(PAPER_GAINS)
    Integral((1.99, 1.0)).check(PAPER_GAINS)  # just inside
    with pytest.raises(ValueError, match="unstable"):  # and RobustSetup checks every robot
        RobustSetup(paper.formation(), integral=Integral((ki, 1.0)))


# --- perturbation switches, seeds, chunking --------------------------------------------------


SWITCHES = {
    "friction": dict(true=FRICTION),
    "uncertainty": dict(uncertainty=Uncertainty(r=0.05)),
    "pose_noise": dict(pose_noise=(0.001, 0.001, 0.002)),
    "delay": dict(delay=0.05),
    "torque_max": dict(true=NOMINAL.with_(torque_max=0.004)),
    "wheel_pi": dict(actuation="wheel_pi", wheel_pi=(0.15, 1.0)),
    "integral": dict(integral=Integral((1.0, 1.0))),
}


def _switched(base: RobustSetup, **changes) -> RobustSetup:
    from dataclasses import replace

    return replace(base, **changes)


@pytest.fixture(scope="module")
def base_metrics(short):
    return simulate_robust(short, 2, seed=1, record=False).metrics


@pytest.mark.parametrize("name", list(SWITCHES))
def test_each_perturbation_switch_changes_the_result(short, base_metrics, name):
    res = simulate_robust(_switched(short, **SWITCHES[name]), 2, seed=1, record=False)
    diff = np.abs(res.metrics["max_tracking_error"] - base_metrics["max_tracking_error"])
    assert diff.max() > 1e-6, f"{name} had no effect"


@pytest.fixture(scope="module")
def perturbed(short):
    return _switched(short, true=FRICTION, uncertainty=Uncertainty(r=0.02, m=0.1, I=0.2, d=0.2),
                     pose_noise=(0.001, 0.001, 0.002), delay=0.02)


def test_same_seed_same_numbers_other_seed_other_numbers(perturbed):
    a = simulate_robust(perturbed, 3, seed=7, record=False).metrics
    b = simulate_robust(perturbed, 3, seed=7, record=False).metrics
    c = simulate_robust(perturbed, 3, seed=8, record=False).metrics
    assert same_metrics(a, b)
    assert not np.array_equal(a["max_tracking_error"], c["max_tracking_error"])
    # trials of one sweep differ from each other too
    assert np.unique(a["max_tracking_error"][:, 0]).size == 3


@pytest.fixture(scope="module")
def local_sweep(perturbed):
    return monte_carlo(perturbed, 9, seed=11, chunk_size=4)


@pytest.mark.parametrize("chunk_size", [1, 3, 7])
def test_trial_numbers_do_not_depend_on_chunking(perturbed, local_sweep, chunk_size):
    other = monte_carlo(perturbed, 9, seed=11, chunk_size=chunk_size)
    assert other.trials == 9
    assert same_metrics(other.metrics, local_sweep.metrics)


def test_a_trial_index_gives_the_same_numbers_alone_or_in_a_sweep(perturbed, local_sweep):
    alone = simulate_robust(perturbed, [5], seed=11, record=False).metrics
    for key, value in alone.items():
        assert np.array_equal(value[0], local_sweep.metrics[key][5]), key


@pytest.mark.parametrize("processes", [False, True], ids=["threads", "processes"])
def test_dask_path_gives_the_local_numbers(perturbed, local_sweep, processes):
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed is not installed (pip install flatlab[dask])")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=processes,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = monte_carlo(perturbed, 9, seed=11, chunk_size=4, client=client)
    assert remote.trials == 9 and remote.seed == 11
    assert remote.names == local_sweep.names
    assert same_metrics(remote.metrics, local_sweep.metrics)


# --- Monte Carlo summaries -------------------------------------------------------------------


def test_monte_carlo_result_percentiles_fraction_and_json(local_sweep):
    mc = local_sweep
    fin = mc.metrics["final_tracking_error"]
    p = mc.percentiles("final_tracking_error")
    assert p.shape == (3, 3)
    np.testing.assert_allclose(p[0], np.median(fin, axis=0))
    np.testing.assert_allclose(p[2], fin.max(axis=0))
    assert np.all(p[0] <= p[1]) and np.all(p[1] <= p[2])
    kept = np.all(mc.metrics["kept_formation"][:, 1:], axis=1)
    assert mc.fraction_kept() == pytest.approx(kept.mean())
    doc = json.loads(json.dumps(mc.to_json()))  # plain JSON types only
    assert doc["trials"] == 9 and doc["seed"] == 11
    assert doc["fraction_kept_formation"] == pytest.approx(mc.fraction_kept())
    assert [r["name"] for r in doc["robots"]] == list(mc.names)
    for i, row in enumerate(doc["robots"]):
        keys = ["final_tracking_error", "max_tracking_error"]
        if i > 0:
            keys += ["final_distance_error", "max_distance_error", "final_bearing_error",
                     "max_bearing_error"]
        else:
            assert "final_distance_error" not in row  # the leader has no formation errors
        for key in keys:
            assert set(row[key]) == {"min", "p50", "p95", "max"}
            assert row[key]["min"] <= row[key]["p50"] <= row[key]["p95"] <= row[key]["max"]
        assert row["final_tracking_error"]["max"] == pytest.approx(fin[:, i].max())


def test_kept_formation_uses_the_tolerance(perturbed):
    loose = simulate_robust(_switched(perturbed, tolerance=(1.0, 1.0)), 2, record=False)
    tight = simulate_robust(_switched(perturbed, tolerance=(1e-9, 1e-9)), 2, record=False)
    assert np.all(loose.metrics["kept_formation"])
    assert not np.any(tight.metrics["kept_formation"][:, 1:])
    assert MonteCarloResult(loose.names, 0, loose.metrics).fraction_kept() == 1.0
    assert MonteCarloResult(tight.names, 0, tight.metrics).fraction_kept() == 0.0


# --- individual perturbations ------------------------------------------------------------------


def test_actuation_delay_increases_the_tracking_error(formation):
    base = RobustSetup(formation, nominal=NOMINAL, duration=6.0)
    errs = [simulate_robust(_switched(base, delay=d), 1, record=False)
            .metrics["max_tracking_error"][0] for d in (0.0, 0.03, 0.06)]
    assert np.all(errs[1] > errs[0]) and np.all(errs[2] > errs[1])
    assert _switched(base, delay=0.03).delay_steps == 3


def test_a_long_delay_destabilises_the_turn_rate_loop(formation):
    """Bandwidth 20 rad/s leaves a delay margin of about (pi/2) / 20 = 80 ms."""
    s = RobustSetup(formation, nominal=NOMINAL, duration=6.0, delay=0.15)
    with np.errstate(all="ignore"), pytest.raises(FloatingPointError, match="non-finite"):
        simulate_robust(s, 1, record=False)


def test_torque_saturation_is_respected(short):
    free = simulate_robust(short, 1)
    tmax = 0.5 * np.abs(free.torques).max()  # N m: half of what the plan needs
    res = simulate_robust(_switched(short, true=NOMINAL.with_(torque_max=tmax)), 1)
    assert np.abs(res.torques).max() <= tmax
    assert np.isclose(np.abs(res.torques).max(), tmax)  # the limit is reached
    assert res.metrics["max_tracking_error"].max() > 10 * free.metrics["max_tracking_error"].max()


def test_pose_noise_is_seeded_and_sized(short):
    noisy = _switched(short, pose_noise=(0.002, 0.002, 0.004))
    a = simulate_robust(noisy, 2, seed=3, record=False).metrics
    b = simulate_robust(noisy, 2, seed=3, record=False).metrics
    c = simulate_robust(noisy, 2, seed=4, record=False).metrics
    assert same_metrics(a, b)
    assert not np.array_equal(a["rms_tracking_error"], c["rms_tracking_error"])
    quiet = simulate_robust(short, 2, seed=3, record=False).metrics
    assert np.all(a["rms_tracking_error"] > quiet["rms_tracking_error"])
    assert np.all(a["rms_tracking_error"] < 0.01)  # millimetre noise: millimetre errors


def test_uniform_draws_stay_within_the_spreads_and_radii_differ_per_wheel():
    spreads = dict(r=0.02, b=0.03, d=0.2, m=0.1, I=0.25, viscous=0.5, coulomb=0.4)
    u = Uncertainty(**spreads)
    assert u.active and not Uncertainty().active
    draws = [u.sample(np.random.default_rng([5, i]), 3) for i in range(50)]
    for name in PERTURBABLE:
        x = np.array([d[name] for d in draws])
        assert x.shape == ((50, 3, 2) if name == "r" else (50, 3))
        assert np.all(np.abs(x) <= spreads[name])
        assert np.abs(x).max() > 0.8 * spreads[name]  # the spread is used
    r = np.array([d["r"] for d in draws])
    assert np.all(r[..., 0] != r[..., 1])  # right and left radii differ
    normal = Uncertainty(m=0.1, distribution="normal")
    m = np.array([normal.sample(np.random.default_rng([5, i]), 2)["m"] for i in range(400)])
    assert np.all(np.abs(m) <= 0.3 + 1e-12)  # clipped at 3 sigma
    assert 0.08 < m.std() < 0.12


def test_wheel_radius_errors_per_wheel_turn_the_robot(formation):
    """Unequal radii make a straight command curve; the feedback corrects it."""
    s = RobustSetup(cruise(6.0), nominal=NOMINAL, uncertainty=Uncertainty(r=0.05))
    res = simulate_robust(s, 1, seed=2)
    assert np.abs(res.state[:, 0, 0, 2]).max() > 1e-4  # it turned
    assert res.metrics["max_tracking_error"][0, 0] < 0.02


# --- invalid settings ----------------------------------------------------------------------


@pytest.mark.parametrize("kwargs, match", [
    (dict(r=1.0), r"uncertainty\.r .*\[0, 1\)"),
    (dict(m=1.5), r"uncertainty\.m .*\[0, 1\)"),
    (dict(b=-0.1), r"uncertainty\.b .*\[0, inf\)"),
    (dict(I=float("nan")), r"uncertainty\.I"),
    (dict(distribution="cauchy"), "distribution must be one of"),
])
def test_invalid_uncertainty(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Uncertainty(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(actuation="voltage"), "actuation must be one of"),
    (dict(delay=-0.01), r"delay .*\[0, inf\)"),
    (dict(pose_noise=(0.1, 0.1)), "pose_noise must be 3 numbers"),
    (dict(pose_noise=(0.1, 0.1, 0.1, 0.1)), "pose_noise must be 3 numbers"),
    (dict(pose_noise=(0.1, -0.1, 0.1)), r"pose_noise\[1\]"),
    (dict(omega_bandwidth=0.0), "omega_bandwidth"),
    (dict(wheel_pi=(-1.0, 1.0)), r"wheel_pi\[0\]"),
    (dict(dt=0.0), "dt"),
    (dict(tolerance=(0.01, 0.0)), r"tolerance\[1\]"),
])
def test_invalid_setup(formation, kwargs, match):
    with pytest.raises(ValueError, match=match):
        RobustSetup(formation, **kwargs)
    assert set(ACTUATIONS) == {"computed_torque", "wheel_pi"}


@pytest.mark.parametrize("kwargs, match", [
    (dict(ki=(0.0, 1.0)), r"ki\[0\]"),
    (dict(ki=(1.0,)), "2 numbers"),
    (dict(ki=(1.0, 1.0), limit=0.0), "limit"),
])
def test_invalid_integral(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Integral(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(trials=0), "trials must be an integer >= 1"),
    (dict(trials=2.5), "trials must be an integer >= 1"),
    (dict(trials=True), "trials must be an integer >= 1"),
    (dict(trials=2, chunk_size=0), "chunk_size must be an integer >= 1"),
    (dict(trials=2, chunk_size=1.5), "chunk_size must be an integer >= 1"),
])
def test_invalid_monte_carlo(short, kwargs, match):
    with pytest.raises(ValueError, match=match):
        monte_carlo(short, **kwargs)


def test_invalid_trial_list(short):
    with pytest.raises(ValueError, match="trials must be"):
        simulate_robust(short, [])


# --- scenario sections ------------------------------------------------------------------------

BASE = ONE_FOLLOWER


def scenario_error(text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text, "x.toml")
    return info.value


@pytest.mark.parametrize("extra, key, words", [
    (DYNAMIC + "[uncertainty]\nr = 1.5\n", "uncertainty.r", "[0, 1)"),
    (DYNAMIC + "[uncertainty]\nm = -0.1\n", "uncertainty.m", "[0, 1)"),
    (DYNAMIC + '[uncertainty]\ndistribution = "cauchy"\n', "uncertainty.distribution",
     "'uniform', 'normal'"),
    (DYNAMIC + "[uncertainty]\nradius = 0.1\n", "uncertainty.radius", "unknown key"),
    ('\n[plant]\nmodel = "dinamic"\n', "plant.model", "did you mean 'dynamic'"),
    ('\n[plant]\nmodel = "dynamic"\nactuation = "voltage"\n', "plant.actuation",
     "'computed_torque', 'wheel_pi'"),
    ('\n[plant]\nmodel = "dynamic"\ndelay = -0.1\n', "plant.delay", "[0, inf)"),
    ('\n[plant]\nmodel = "dynamic"\nwheel_pi = [1.0]\n', "plant.wheel_pi", "array of 2"),
    (DYNAMIC + "[monte_carlo]\ntrials = 0\n", "monte_carlo.trials", "integer >= 1"),
    (DYNAMIC + "[monte_carlo]\ntrials = 1.5\n", "monte_carlo.trials", "integer >= 1"),
    (DYNAMIC + "[monte_carlo]\nchunk_size = 0\n", "monte_carlo.chunk_size", "integer >= 1"),
    (DYNAMIC + "[monte_carlo]\ntolerance = [0.01, 0.0]\n", "monte_carlo.tolerance[1]", "(0, inf)"),
    (DYNAMIC + '[controller]\nvariant = "pid"\nintegral = [5.0, 1.0]\n', "controller.integral[0]",
     "unstable"),
    (DYNAMIC + '[controller]\nvariant = "pdi"\n', "controller.variant", "'pd', 'pid'"),
    (DYNAMIC + "[noise]\npose = [0.1, 0.1]\n", "noise.pose", "array of 3"),
    (DYNAMIC + "[noise]\npose = [0.1, -0.1, 0.1]\n", "noise.pose[1]", "[0, inf)"),
    ("\n[noise]\npose = [0.001, 0.001, 0.002]\n", "noise.pose", 'model = "dynamic"'),
    ("\n[uncertainty]\nm = 0.1\n", "uncertainty", 'model = "dynamic"'),
    ("\n[true_robot]\nviscous = 0.01\n", "true_robot", 'model = "dynamic"'),
    ("\n[plant]\ndelay = 0.02\n", "plant.delay", 'model = "dynamic"'),
    ("\n[monte_carlo]\ntrials = 10\n", "monte_carlo", 'model = "dynamic"'),
    ('\n[controller]\nvariant = "pid"\n', "controller.variant", 'model = "dynamic"'),
    (DYNAMIC + "[true_robot]\nviscous = -1.0\n", "true_robot.viscous", "[0, inf)"),
])
def test_invalid_scenario_sections_name_the_key(extra, key, words):
    err = scenario_error(BASE + extra)
    assert err.key == key, str(err)
    assert words in err.message, str(err)
    assert str(err).startswith(f"x.toml: {key}: ")


def test_settle_must_be_nonnegative():
    err = scenario_error("settle = -1.0\n" + BASE)
    assert err.key == "settle" and "[0, inf)" in err.message


def test_scenario_sections_reach_the_setup():
    from flatlab.run import robust_setup

    sc = loads_scenario("settle = 4.0\n" + BASE + DYNAMIC + """\
actuation = "wheel_pi"
wheel_pi = [0.2, 2.0]
delay = 0.03
omega_bandwidth = 12.0
[true_robot]
viscous = 0.004
[uncertainty]
r = 0.01
distribution = "normal"
[noise]
pose = [0.001, 0.002, 0.003]
[controller]
variant = "pid"
integral = [1.0, 2.0]
integral_limit = 0.5
[monte_carlo]
trials = 3
tolerance = [0.02, 0.04]
""")
    s = robust_setup(sc)
    assert s.actuation == "wheel_pi" and s.wheel_pi == (0.2, 2.0) and s.omega_bandwidth == 12.0
    assert s.delay == 0.03 and s.delay_steps == 3
    assert s.true_params.viscous == 0.004 and s.nominal.viscous == 0.0
    assert s.uncertainty.r == 0.01 and s.uncertainty.distribution == "normal"
    assert s.pose_noise == (0.001, 0.002, 0.003)
    assert s.integral == Integral((1.0, 2.0), 0.5)
    assert s.duration == pytest.approx(19.0) and s.tolerance == (0.02, 0.04)
    assert s.dt == 0.01  # flatlab's default step
    pd = robust_setup(loads_scenario(BASE + DYNAMIC))
    assert pd.integral is None and pd.actuation == "computed_torque" and pd.true is None


def test_scenario_holds_the_robust_uncertainty_it_draws_from():
    from flatlab.run import robust_setup

    sc = loads_scenario(BASE + DYNAMIC + "[uncertainty]\nr = 0.01\nm = 0.2\n")
    assert isinstance(sc.uncertainty, Uncertainty)
    assert robust_setup(sc).uncertainty is sc.uncertainty
    same = Uncertainty(r=0.01, m=0.2)
    a = sc.uncertainty.sample(np.random.default_rng([4, 1]), 3)
    b = same.sample(np.random.default_rng([4, 1]), 3)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert sc.uncertainty.active and not loads_scenario(BASE + DYNAMIC).uncertainty.active


# --- the command line --------------------------------------------------------------------------


def simulate_json(capsys, path) -> dict:
    rc = main(["simulate", str(path), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


def check_monte_carlo_doc(mc: dict, trials: int, names) -> None:
    assert mc["trials"] == trials
    assert 0.0 <= mc["fraction_kept_formation"] <= 1.0
    assert [r["name"] for r in mc["robots"]] == list(names)
    for i, row in enumerate(mc["robots"]):
        keys = ["final_tracking_error", "max_tracking_error", "max_wheel_speed"]
        if i:
            keys += ["final_distance_error", "max_distance_error", "final_bearing_error",
                     "max_bearing_error"]
        for key in keys:
            p = row[key]
            # the final formation errors are signed (l - l_ref, wrap(phi - phi_ref)), the rest
            # are magnitudes
            low = -math.inf if key in ("final_distance_error", "final_bearing_error") else 0.0
            assert low <= p["min"] <= p["p50"] <= p["p95"] <= p["max"] < math.inf, (
                row["name"], key)


def test_cli_monte_carlo_example_runs_1000_trials(capsys):
    doc = simulate_json(capsys, MONTE_CARLO)
    names = ["leader", "follower1", "follower2"]
    assert [r["name"] for r in doc["robots"]] == names  # trial 0, as for any scenario
    assert doc["scenario"]["plant"] == "dynamic" and doc["scenario"]["controller"] == "pid"
    mc = doc["monte_carlo"]
    assert mc["seed"] == 2026
    check_monte_carlo_doc(mc, 1000, names)
    # the example's perturbations are mild: every trial ends within centimetres
    for row in mc["robots"]:
        assert row["final_tracking_error"]["max"] < 0.05


def test_cli_monte_carlo_json_is_reproducible(capsys, tmp_path):
    text = MONTE_CARLO.read_text().replace("trials = 1000", "trials = 12")
    text = text.replace("settle = 5.0", "settle = 0.0")
    assert "trials = 12" in text
    path = tmp_path / "mc12.toml"
    path.write_text(text)
    first = simulate_json(capsys, path)
    second = simulate_json(capsys, path)
    check_monte_carlo_doc(first["monte_carlo"], 12, ["leader", "follower1", "follower2"])
    assert first["monte_carlo"] == second["monte_carlo"]
    assert first["robots"] == second["robots"]


# --- friction that only dissipates, saturation that clips ---------------------------------


def kinetic_energy(res: RobustResult, params: RobotParams) -> np.ndarray:
    """1/2 m v^2 + 1/2 (I + m d^2) omega^2, shape (n, trials, robots)."""
    v, om = res.state[..., 3], res.state[..., 4]
    return 0.5 * params.m * v**2 + 0.5 * params.yaw_inertia_axle * om**2


@pytest.mark.parametrize("actuation", ACTUATIONS)
def test_friction_power_is_never_positive(formation, actuation):
    """Paper-sized and absurd friction: the torque acting over each step opposes the wheel
    speeds it ends with, and stays within the Coulomb + viscous bound."""
    for true in (FRICTION, NOMINAL.with_(viscous=50.0, coulomb=30.0)):
        setup = RobustSetup(formation, nominal=NOMINAL, true=true, duration=4.0,
                            actuation=actuation, uncertainty=Uncertainty(coulomb=0.5, r=0.02),
                            pose_noise=(0.001, 0.001, 0.002))
        res = simulate_robust(setup, 3, seed=1, initial=[[0.1, -0.1, 0.5], [-0.6, 0.0, 0.0],
                                                         [-1.0, -0.3, -0.4]])
        power = -(res.friction[:-1] * res.wheel_speeds[1:]).sum(-1)
        assert power.max() <= 1e-12
        assert np.abs(res.friction).max() <= true.coulomb * 1.5 + true.viscous * np.abs(
            res.wheel_speeds).max() + 1e-9


def test_coasting_robot_loses_energy_monotonically_and_stops():
    """No motor torque (torque_max tiny), a robot launched at speed: friction only slows it."""
    traj = PolynomialTrajectory.from_boundary(0, 3, [[0, 0], [0, 0]], [[0, 0], [0, 0]])
    solo = Formation(traj, PAPER_GAINS, [])
    true = NOMINAL.with_(coulomb=0.05, viscous=0.001, torque_max=1e-12)
    res = simulate_robust(RobustSetup(solo, nominal=NOMINAL, true=true, duration=3.0), 1,
                          initial=[[0.0, 0.0, 0.0, 0.5, 1.0]])
    ke = kinetic_energy(res, true)[:, 0, 0]
    assert ke[0] > 0.1
    assert np.all(np.diff(ke) <= 1e-12 * ke[0])
    assert ke[-1] == 0.0  # stopped for good: static friction holds it, no creep
    stop = np.argmax(ke == 0.0)
    np.testing.assert_array_equal(res.state[stop:, 0, 0, :2], res.state[-1:, 0, 0, :2].repeat(
        len(res.t) - stop, 0))


def test_huge_coulomb_friction_keeps_the_robots_put():
    """coulomb = 1e6 N m: the explicit smooth model once drove the robots kilometres away;
    static friction now holds them where they start, and nothing diverges."""
    fm = paper.formation()
    initial = [[0.0, 0.0, 0.0], [-0.49, -0.11, 0.0], [-1.03, -0.22, 0.0]]
    for true in (NOMINAL.with_(coulomb=1e6), NOMINAL.with_(coulomb=1e6, viscous=1e6)):
        for actuation in ACTUATIONS:
            res = simulate_robust(RobustSetup(fm, nominal=NOMINAL, true=true, duration=15.0,
                                              actuation=actuation), 1, initial=initial)
            assert np.all(np.isfinite(res.state))
            moved = np.abs(res.state[..., :2] - res.state[:1, ..., :2]).max()
            assert moved < 1e-9, (actuation, moved)
            assert np.all(res.state[..., 3:] == 0.0)


def test_friction_is_a_disturbance_below_static_friction_and_none_above():
    """Cruise under paper-sized friction keeps the steady error w / rho0 of the smooth model
    (the wheels slip all the way, where tanh(w / w_s) = 1 to 1e-30)."""
    res = simulate_robust(RobustSetup(cruise(15.0), nominal=NOMINAL, true=FRICTION), 1)
    e1 = flat_error(res)[-1, 0]
    expected = steady_error(friction_disturbance(FRICTION, V0), PAPER_GAINS.x.rho0)
    assert e1 == pytest.approx(expected, rel=1e-3)


def peak_wheels(res) -> float:
    return float(np.abs(res.wheel_speeds).max())


STIFF = FlatGains.from_pairs([400.0, 40.0], [400.0, 40.0])
FAR = [[-1.0, 1.0, 3.0], [2.0, -1.0, 1.0]]


def stiff_pair(bearing_frame: str = "leader") -> Formation:
    from flatlab.formation import Follower
    from flatlab.trajectory import rest_to_rest

    traj = rest_to_rest([0.0, 0.0], [1.5, 0.5], 15.0)
    return Formation(traj, STIFF, [Follower("f1", 0.52, 0.2276, STIFF)],
                     bearing_frame=bearing_frame)


@pytest.mark.parametrize("limit", [20.0, 5.0])
def test_saturated_kinematic_plant_never_exceeds_the_wheel_limit(limit):
    """Stiff gains far from the plan used to reach several times the limit."""
    from flatlab.simulate import Plant
    from flatlab.tracking import ControllerConfig

    params = NOMINAL.with_(wheel_speed_max=limit)
    for frame in ("leader", "follower"):
        fm = stiff_pair(frame)
        free = simulate_formation(fm, dt=0.01, initial=FAR, plant=Plant("kinematic", params))
        assert peak_wheels(free) > 2 * limit  # the case is a real test of the limit
        sat = simulate_formation(fm, dt=0.01, initial=FAR, plant=Plant("kinematic", params),
                                 config=ControllerConfig(saturate_wheels=True))
        assert peak_wheels(sat) <= limit * (1 + 1e-12)
        assert np.abs(sat.state[..., 3]).max() <= limit * params.r * (1 + 1e-12)
        assert sat.clipped.any()
        # The leader still gets there. (A follower driven at the speed limit keeps no margin
        # to turn, omega <= (v_max - |v|) / b = 0, and the law does not slow it down to make
        # room: with these stiff gains it ends metres off its slot, before and after the
        # clipping became exact.)
        assert sat.tracking_error[-1, 0] < 1e-2


@pytest.mark.parametrize("actuation", ACTUATIONS)
def test_saturated_dynamic_plant_never_exceeds_the_wheel_limit(actuation):
    from flatlab.tracking import ControllerConfig

    fm = stiff_pair()
    true = NOMINAL.with_(viscous=0.005, coulomb=0.01)
    kw = dict(nominal=NOMINAL, true=true, duration=15.0, actuation=actuation)
    free = simulate_robust(RobustSetup(fm, **kw), 1, initial=FAR)
    assert peak_wheels(free) > 40.0
    sat = simulate_robust(RobustSetup(fm, config=ControllerConfig(saturate_wheels=True), **kw),
                          2, initial=FAR, seed=3)
    assert peak_wheels(sat) <= NOMINAL.wheel_speed_max * (1 + 1e-12)
    assert sat.metrics["max_wheel_speed"].max() <= NOMINAL.wheel_speed_max * (1 + 1e-12)


def test_saturated_dynamic_formation_plant_never_exceeds_the_wheel_limit():
    """simulate_formation's continuous dynamic plant clips the same way."""
    from flatlab.simulate import Plant
    from flatlab.tracking import ControllerConfig

    fm = stiff_pair()
    sat = simulate_formation(fm, dt=0.005, initial=FAR, plant=Plant("dynamic", NOMINAL),
                             config=ControllerConfig(saturate_wheels=True))
    assert peak_wheels(sat) <= NOMINAL.wheel_speed_max * (1 + 1e-12)


def test_torque_limit_is_honoured_in_the_record(formation):
    true = FRICTION.with_(torque_max=0.02)
    res = simulate_robust(RobustSetup(formation, nominal=NOMINAL, true=true, duration=5.0,
                                      delay=0.02), 1, initial=[[0.2, 0.1, 1.0],
                                                               [-0.6, 0.0, 0.0],
                                                               [-1.0, -0.3, 0.0]])
    assert np.abs(res.torques).max() <= 0.02
    assert np.isclose(np.abs(res.torques).max(), 0.02)  # the limit was reached


# --- max_wheel_speed in the JSON and the infeasible-plan warning --------------------------

FAST = """\
duration = {duration}
[leader]
start = [0.0, 0.0]
goal = [1.5, 0.5]
gains = {{ x = [2.0, 1.0], y = [9.0, 6.0] }}
[[followers]]
name = "follower1"
distance = 0.52
bearing = 0.2276
gains = {{ x = [3.0, 2.0], y = [8.0, 5.0] }}
"""


def test_planned_wheel_speeds_match_the_trajectory_feasibility(formation):
    """The leader's planned peak is feasibility()'s; a rest-to-rest quintic peaks at
    15/8 L/T / r (no turning), and halving the duration doubles it."""
    from flatlab.metrics import planned_wheel_speeds
    from flatlab.trajectory import feasibility

    peaks = planned_wheel_speeds(formation, NOMINAL)
    lead = feasibility(formation.trajectory, NOMINAL).peak_wheel_speed
    assert peaks[0] == pytest.approx(lead, rel=1e-6)
    assert peaks[0] == pytest.approx(15 / 8 * math.hypot(1.5, 0.5) / 15 / NOMINAL.r, rel=1e-6)
    assert np.all(peaks[1:] >= peaks[0] * 0.99)  # the followers move as far, and turn


@pytest.mark.parametrize("duration, warned", [(15.0, False), (0.2, True)])
def test_max_wheel_speed_in_json_and_a_warning_when_the_plan_is_infeasible(
        tmp_path, capsys, duration, warned):
    path = tmp_path / "fast.toml"
    path.write_text(FAST.format(duration=duration))
    assert main(["simulate", str(path), "--json"]) == 0
    out, err = capsys.readouterr()
    robots = json.loads(out)["robots"]
    peaks = [r["max_wheel_speed"] for r in robots]
    assert all(isinstance(p, float) and p > 0 for p in peaks)
    lines = [ln for ln in err.splitlines() if ln]
    if warned:
        assert min(peaks) > 200.0  # 296 rad/s against a 20 rad/s limit
        assert len(lines) == 2
        assert all(ln.startswith("flatlab: warning: ") and "wheel_speed_max = 20 rad/s" in ln
                   and "saturate_wheels" in ln for ln in lines)
        assert lines[0].startswith("flatlab: warning: leader: its plan needs 296")
    else:
        assert max(peaks) < 20.0 and lines == []
    # saturated: the limit is enforced, no warning, and the JSON shows it
    path.write_text(FAST.format(duration=duration) + "[controller]\nsaturate_wheels = true\n")
    assert main(["simulate", str(path), "--json"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert max(r["max_wheel_speed"] for r in json.loads(out)["robots"]) <= 20.0 * (1 + 1e-12)


def test_max_wheel_speed_of_the_dynamic_plant_is_the_recorded_one(tmp_path, capsys):
    path = tmp_path / "dyn.toml"
    path.write_text(FAST.format(duration=15.0) + '[plant]\nmodel = "dynamic"\n')
    assert main(["simulate", str(path), "--json"]) == 0
    robots = json.loads(capsys.readouterr()[0])["robots"]
    sc = loads_scenario(path.read_text(), str(path))
    from flatlab.run import run_scenario

    _, res = run_scenario(sc)
    for i, r in enumerate(robots):
        assert r["max_wheel_speed"] == pytest.approx(np.abs(res.wheel_speeds[:, i]).max())


def test_continuous_dynamic_plant_friction_only_dissipates():
    """simulate_formation's dynamic plant (law evaluated inside RK4) applies the same
    stick-slip update at the end of each step: unknown Coulomb friction of 1e6 N m used to
    drive the robots kilometres away; they now stay within a millimetre of their start."""
    from flatlab.simulate import Plant

    fm = paper.formation()
    start = paper.table2_initial_poses()
    plant = Plant("dynamic", NOMINAL.with_(coulomb=1e6, viscous=1e3), nominal=NOMINAL)
    res = simulate_formation(fm, plant=plant, initial=start)
    assert np.all(np.isfinite(res.state))
    assert np.abs(res.state[..., :2] - res.state[:1, ..., :2]).max() < 2e-3
    assert np.abs(res.state[..., 3]).max() == 0.0  # every wheel held at every sample
    # paper-sized friction: still a tracking controller, as with the smooth model
    res = simulate_formation(fm, plant=Plant("dynamic", FRICTION, nominal=NOMINAL))
    assert res.tracking_error[-1].max() < 0.05 and np.all(np.isfinite(res.state))
