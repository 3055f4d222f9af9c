"""Wheel friction of the sampled dynamic plant (flatlab.models.stick_slip_friction): the
implicit update's optimality conditions, that it never does positive work, never raises the
kinetic energy, never turns a wheel round, and that static friction holds a wheel whose
driving torque is below the Coulomb torque, for any coefficients (including absurd ones)."""

from __future__ import annotations

import numpy as np
import pytest

from flatlab.models import dynamic_rhs, stick_slip_friction, wheel_mobility
from flatlab.params import RobotParams

H = 0.01
# Wheels coupled through the body (1/m != b^2 / (I + m d^2)), unequal to the defaults.
COUPLED = RobotParams(r=0.04, b=0.2, d=0.1, m=8.0, I=0.15)


def speeds(n: int, seed: int = 0) -> np.ndarray:
    """Wheel speeds over many scales and signs, including exact zeros."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((n, 2)) * rng.choice([1e-6, 1e-2, 1.0, 50.0], size=(n, 1))
    w[rng.random((n, 2)) < 0.1] = 0.0
    return w


def kinetic(w: np.ndarray, params: RobotParams) -> np.ndarray:
    """Kinetic energy 1/2 w' M w with M = A^-1, J."""
    M = np.linalg.inv(wheel_mobility(params))
    return 0.5 * np.einsum("...i,ij,...j->...", w, M, w)


def test_wheel_mobility_matches_the_dynamic_model():
    """A is d(wheel acceleration)/d(wheel torque) of dynamic_rhs, at rest (no coupling terms)."""
    p = COUPLED
    s = np.zeros(5)
    a_cols = []
    for tau in np.eye(2):
        acc = dynamic_rhs(s, tau, p)[3:]
        a_cols.append([(acc[0] + p.b * acc[1]) / p.r, (acc[0] - p.b * acc[1]) / p.r])
    np.testing.assert_allclose(wheel_mobility(p), np.array(a_cols).T, rtol=1e-12)
    np.testing.assert_allclose(wheel_mobility(p), wheel_mobility(p).T)
    assert np.all(np.linalg.eigvalsh(wheel_mobility(p)) > 0)


@pytest.mark.parametrize("coulomb", [0.0, 0.01, 1.0, 1e6])
@pytest.mark.parametrize("viscous", [0.0, 0.005, 1e6])
def test_friction_update_satisfies_stick_slip_laws(coulomb, viscous):
    p = COUPLED.with_(coulomb=coulomb, viscous=viscous)
    w = speeds(4000)
    tau_f, w_end, stuck = stick_slip_friction(w, H, p)
    A = wheel_mobility(p)
    # The end speeds are those the friction torque, held over the step, produces.
    np.testing.assert_allclose(
        w_end, w - H * tau_f @ A.T, rtol=1e-9, atol=1e-12 * (1 + np.abs(w).max())
    )
    tau_c = tau_f - viscous * w_end
    assert np.all(np.abs(tau_c) <= coulomb * (1 + 1e-9) + 1e-12)
    # sticking wheels end at rest; slipping ones carry the full Coulomb torque against w+
    assert np.all(w_end[stuck] == 0.0)
    slip = ~stuck & (coulomb > 0) & (w_end != 0)
    np.testing.assert_allclose(tau_c[slip], coulomb * np.sign(w_end[slip]), rtol=1e-9)
    # friction power at the end of the step is never positive
    assert np.all(tau_f * w_end >= -1e-12 * np.abs(w).max())
    # and the kinetic energy after friction is at most that before
    ke0, ke1 = kinetic(w, p), kinetic(w_end, p)
    assert np.all(ke1 <= ke0 * (1 + 1e-12) + 1e-300)


@pytest.mark.parametrize("params", [RobotParams(), COUPLED])
def test_coulomb_friction_never_turns_a_wheel_round(params):
    """Without viscous friction the update only shrinks each wheel's speed towards 0."""
    w = speeds(4000, seed=3)
    for c in (0.001, 0.01, 0.1, 1e6):
        _, w_end, _ = stick_slip_friction(w, H, params.with_(coulomb=c))
        assert np.all(w_end * w >= 0.0), c
        assert np.all(np.abs(w_end) <= np.abs(w) + 1e-12 * np.abs(w).max()), c


def test_huge_coulomb_friction_stops_every_wheel_within_one_step():
    w = speeds(1000, seed=5)
    tau_f, w_end, stuck = stick_slip_friction(w, H, COUPLED.with_(coulomb=1e6))
    assert np.all(stuck) and np.all(w_end == 0.0)
    # the friction it took is exactly the impulse that stops the wheels: M w / h
    M = np.linalg.inv(wheel_mobility(COUPLED))
    np.testing.assert_allclose(tau_f, w @ M.T / H, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "fraction, moves", [(0.5, False), (0.99, False), (1.01, True), (3.0, True)]
)
def test_static_friction_holds_a_wheel_below_the_coulomb_torque(fraction, moves):
    """Robot at rest, a motor torque on the right wheel only: it moves only above Coulomb."""
    p = RobotParams(coulomb=0.02)
    tau = np.array([fraction * p.coulomb, 0.0])
    free = H * wheel_mobility(p) @ tau  # the speeds the torque would give in one step
    _, w_end, stuck = stick_slip_friction(free, H, p)
    if moves:
        assert w_end[0] > 0 and not stuck[0]
        # it accelerates with the torque in excess of friction
        np.testing.assert_allclose(
            w_end[0], H * wheel_mobility(p)[0, 0] * (tau[0] - p.coulomb), rtol=1e-9
        )
    else:
        assert np.all(w_end == 0.0) and np.all(stuck)


def test_no_friction_changes_nothing():
    w = speeds(500)
    tau_f, w_end, stuck = stick_slip_friction(w, H, RobotParams())
    assert np.all(tau_f == 0.0) and not stuck.any()
    np.testing.assert_allclose(w_end, w, rtol=1e-12, atol=1e-15)


def test_parameter_arrays_broadcast_per_robot():
    """One set of coefficients per robot (ParamArrays), the same as one call per robot."""
    p = COUPLED.with_(coulomb=0.05, viscous=0.01)
    rel = {
        "coulomb": np.array([[-0.5, 0.0, 2.0]]),
        "viscous": np.array([[0.0, 1.0, -0.9]]),
        "m": np.array([[0.1, -0.2, 0.0]]),
    }
    arrays = p.perturbed(rel, (1, 3))
    w = speeds(3, seed=7).reshape(1, 3, 2)
    tau, w_end, _ = stick_slip_friction(w, H, arrays)
    for i in range(3):
        one = p.with_(
            coulomb=p.coulomb * (1 + rel["coulomb"][0, i]),
            viscous=p.viscous * (1 + rel["viscous"][0, i]),
            m=p.m * (1 + rel["m"][0, i]),
        )
        t1, w1, _ = stick_slip_friction(w[0, i], H, one)
        np.testing.assert_allclose(tau[0, i], t1, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(w_end[0, i], w1, rtol=1e-12, atol=1e-15)
