"""The sampled loop's state estimation (flatlab.sim.estimation): sensors, the EKF, the hook."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from flatlab import paper
from flatlab.robust import RobustSetup, Uncertainty, monte_carlo, simulate_robust
from flatlab.sim.estimation import Estimation, unicycle_jacobians, unicycle_step

FIX_STD = 0.02  # m (and rad): the fixes' noise of the issue's case
FIX_RATE = 10.0  # Hz


@pytest.fixture(scope="module")
def fm():
    return paper.formation()


@pytest.fixture(scope="module")
def both(fm):
    """The paper's formation with 10 Hz fixes of 2 cm: the EKF and the held fix, same noise."""
    out = {}
    for kind in ("ekf", "none"):
        est = Estimation(kind=kind, fix_rate=FIX_RATE, fix_std=(FIX_STD,) * 3)
        out[kind] = simulate_robust(RobustSetup(fm, estimation=est), 20, seed=11, record=False)
    return out


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(4, 3)) * [1.0, 1.0, 3.0]
    v, om, h = rng.normal(size=4), rng.normal(size=4), 0.05
    F, G = unicycle_jacobians(s, v, om, h)
    eps = 1e-6
    # Central differences: truncation ~ eps^2 |f'''| (< 1e-12 here, |f'''| <= h |v| + h^3),
    # round-off ~ 1e-16 / eps = 1e-10; 1e-8 is far above both and far below the entries.
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        fd = (unicycle_step(s + d, v, om, h) - unicycle_step(s - d, v, om, h)) / (2 * eps)
        np.testing.assert_allclose(F[..., :, i], fd, atol=1e-8)
    fd_v = (unicycle_step(s, v + eps, om, h) - unicycle_step(s, v - eps, om, h)) / (2 * eps)
    fd_w = (unicycle_step(s, v, om + eps, h) - unicycle_step(s, v, om - eps, h)) / (2 * eps)
    np.testing.assert_allclose(G[..., :, 0], fd_v, atol=1e-8)
    np.testing.assert_allclose(G[..., :, 1], fd_w, atol=1e-8)


def test_ekf_beats_the_fixes_and_the_held_fix(both):
    ekf, none = both["ekf"].metrics, both["none"].metrics
    # A fix's position error is |(n_x, n_y)|, RMS sqrt(2) * 2 cm; the filter averages many
    # fixes with the odometry between them, so it must do better than one fix, per axis even.
    fix_rms = np.sqrt(2.0) * FIX_STD
    print(f"EKF RMS position error {ekf['rms_estimation_error'].mean(0)} m, held fix "
          f"{none['rms_estimation_error'].mean(0)} m, one fix's RMS {fix_rms:.4f} m")
    assert np.all(ekf["rms_estimation_error"].mean(0) < FIX_STD)
    # The held fix is a fix (RMS sqrt(2) 2 cm) plus the motion since it (< 0.1 s * 0.3 m/s).
    assert np.all(none["rms_estimation_error"].mean(0) > 0.9 * fix_rms)
    # The law on the filtered pose chases less noise: the same noise draws for both kinds
    # (common random numbers), so the comparison is of the estimators alone.
    lead_ekf = ekf["rms_tracking_error"][:, 0]
    lead_none = none["rms_tracking_error"][:, 0]
    print(f"leader's RMS tracking error: EKF {lead_ekf.mean():.5f} m, held fix "
          f"{lead_none.mean():.5f} m")
    assert lead_ekf.mean() < lead_none.mean()
    assert "mean_nees" in ekf and "mean_nees" not in none


@pytest.mark.parametrize("case", ["fixes", "odometry"])
def test_ekf_nees_inside_chi_square_bounds(fm, case):
    """The filter's covariance is its error's: the average NEES of N trials is chi2(3N)/N.

    ``fixes``: the issue's case (10 Hz fixes of 2 cm, the fixes dominate). ``odometry``: rare
    precise fixes and noisy odometry and gyro, where ``Q`` decides the covariance between fixes.
    """
    est = (Estimation(fix_rate=FIX_RATE, fix_std=(FIX_STD,) * 3) if case == "fixes" else
           Estimation(fix_rate=1.0, fix_std=(0.005,) * 3, odometry_std=0.1, gyro_std=0.05))
    N = 50
    res = simulate_robust(RobustSetup(fm, estimation=est), N, seed=5, record=False)
    anees = res.metrics["mean_nees"].mean(0)  # over samples and trials, per robot
    # At one sample the trials' average NEES of a consistent filter is chi2(3N)/N; the
    # average over samples has the same mean and no larger variance (an average of
    # correlated variables), so the one-sample 95 % interval is a conservative one for it.
    lo, hi = chi2.ppf([0.025, 0.975], 3 * N) / N
    print(f"{case}: average NEES {anees} in [{lo:.3f}, {hi:.3f}]")
    assert np.all((lo < anees) & (anees < hi))


@pytest.mark.parametrize("kwargs, field", [
    ({"kind": "ukf"}, "estimation.kind"),
    ({"fix_rate": 0.0}, "estimation.fix_rate"),
    ({"fix_rate": -1.0}, "estimation.fix_rate"),
    ({"fix_std": (-0.1, 0.02, 0.02)}, r"estimation.fix_std\[0\]"),
    ({"fix_std": (0.02, 0.0, 0.02)}, r"estimation.fix_std\[1\]"),
    ({"fix_std": (0.02, 0.02)}, "estimation.fix_std"),
    ({"odometry_std": 1.0}, "estimation.odometry_std"),
    ({"odometry_std": -0.1}, "estimation.odometry_std"),
    ({"gyro_std": -0.01}, "estimation.gyro_std"),
    ({"gyro_bias": float("nan")}, "estimation.gyro_bias"),
    ({"initial_std": (0.0, 0.0, 0.0)}, r"estimation.initial_std\[0\]"),
])
def test_bad_values_refused(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Estimation(**kwargs)


def test_bad_setups_refused(fm):
    with pytest.raises(ValueError, match=r"estimation.fix_rate.*1/dt = 100"):
        RobustSetup(fm, dt=0.01, estimation=Estimation(fix_rate=200.0))
    with pytest.raises(ValueError, match="pose_noise"):
        RobustSetup(fm, pose_noise=(0.01, 0.01, 0.0), estimation=Estimation())
    # "none" needs no invertible covariance: exact fixes are allowed
    Estimation(kind="none", fix_std=(0.0, 0.0, 0.0), initial_std=(0.0, 0.0, 0.0))
    RobustSetup(fm, dt=0.01, estimation=Estimation(fix_rate=100.0))  # every period


def test_same_seed_same_numbers_and_chunking_independent(fm):
    setup = RobustSetup(fm, duration=2.0, uncertainty=Uncertainty(r=0.02),
                        estimation=Estimation())
    a = simulate_robust(setup, 3, seed=4, record=False).metrics
    b = simulate_robust(setup, 3, seed=4, record=False).metrics
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    c = simulate_robust(setup, 3, seed=5, record=False).metrics
    assert not np.array_equal(a["rms_estimation_error"], c["rms_estimation_error"])
    # trial 3 alone equals trial 3 of a sweep in chunks of 2 (its own generator)
    alone = simulate_robust(setup, [3], seed=4, record=False).metrics
    sweep = monte_carlo(setup, 5, seed=4, chunk_size=2).metrics
    for key in ("rms_estimation_error", "max_estimation_error", "mean_nees",
                "rms_tracking_error"):
        np.testing.assert_array_equal(alone[key][0], sweep[key][3])


def test_held_fix_and_histories(fm):
    est = Estimation(kind="none", fix_rate=FIX_RATE)
    res = simulate_robust(RobustSetup(fm, duration=1.0, estimation=est), 2, seed=1)
    every = est.fix_every(0.01)
    assert every == 10
    k = np.arange(len(res.t))
    # between fixes the law sees the last fix unchanged
    np.testing.assert_array_equal(res.estimate, res.estimate[k - k % every])
    assert res.nees is None
    err = np.hypot(*np.moveaxis(res.estimate[..., :2] - res.state[..., :2], -1, 0))
    np.testing.assert_allclose(res.metrics["max_estimation_error"], err.max(0), rtol=1e-12)
    ekf = simulate_robust(RobustSetup(fm, duration=1.0, estimation=Estimation()), 2, seed=1)
    assert ekf.estimate.shape == ekf.state.shape[:-1] + (3,)
    np.testing.assert_allclose(ekf.metrics["mean_nees"], ekf.nees.mean(0), rtol=1e-12)


def test_wheel_pi_with_model_errors(fm):
    setup = RobustSetup(fm, actuation="wheel_pi", uncertainty=Uncertainty(r=0.01, m=0.1),
                        duration=5.0, estimation=Estimation())
    m = simulate_robust(setup, 4, seed=2, record=False, plant="dynamic").metrics
    assert np.all(np.isfinite(m["rms_tracking_error"]))
    # the radius error biases odometry (1 % of ~0.1 m/s), the fixes bound it: still below one fix
    assert np.all(m["rms_estimation_error"] < np.sqrt(2.0) * FIX_STD)


def test_mujoco_plant(fm):
    pytest.importorskip("mujoco")
    # torque_max below MuJoCo's traction limit as in the project's MuJoCo scenarios: with
    # noisy poses near rest the law asks for torques the wheels' grip cannot pass
    nominal = replace(RobustSetup(fm).nominal, torque_max=2.0)
    m = {}
    for kind in ("ekf", "none"):
        setup = RobustSetup(fm, nominal=nominal, duration=4.0, estimation=Estimation(kind=kind))
        m[kind] = simulate_robust(setup, 3, seed=3, record=False, plant="mujoco").metrics
        assert np.all(np.isfinite(m[kind]["rms_estimation_error"]))
    print(f"MuJoCo: RMS estimation error EKF {m['ekf']['rms_estimation_error'].mean(0)}, held "
          f"fix {m['none']['rms_estimation_error'].mean(0)}; RMS tracking error EKF "
          f"{m['ekf']['rms_tracking_error'].mean(0)}, held fix "
          f"{m['none']['rms_tracking_error'].mean(0)}")
    # The wheels slip on MuJoCo's contacts, which the filter's odometry model does not know,
    # so its estimate is not always better than a fix there; the law on it still chases
    # less noise than on the held fix (the same noise draws for both).
    assert np.all(m["ekf"]["rms_tracking_error"].mean(0) < m["none"]["rms_tracking_error"].mean(0))


def test_without_estimation_nothing_changes(fm):
    """estimation=None is the loop without an estimator: the same numbers as a setup without it.

    (When the field was added the run was also pinned to numbers computed before it; the
    law's rest feed-forward has since changed them in the last digits.)
    """
    s = RobustSetup(fm, pose_noise=(0.01, 0.01, 0.01), uncertainty=Uncertainty(r=0.02, m=0.1),
                    duration=3.0)
    r = simulate_robust(s, 3, seed=7)
    assert r.estimate is None and "rms_estimation_error" not in r.metrics
    assert "mean_nees" not in r.metrics
    # while the same setup with an estimator runs on what it gives (the held fixes here)
    with_est = simulate_robust(replace(s, pose_noise=(0.0, 0.0, 0.0),
                                       estimation=Estimation(kind="none")), 3, seed=7)
    assert not np.array_equal(with_est.state, r.state)
