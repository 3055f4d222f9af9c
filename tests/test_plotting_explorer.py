"""Tests for flatlab.plotting.explorer: gains <-> poles <-> damping <-> responses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatlab.plotting.explorer import (
    explore,
    plot_exploration,
    plot_explorer_grid,
)
from flatlab.tracking import Gains


@pytest.mark.parametrize("zeta, wn", [(0.3, 1.0), (0.7, 2.0), (1.0, 3.0), (2.0, 0.8)])
def test_setting_is_consistent(zeta, wn):
    ex = explore(zeta, wn, formation=False)
    assert ex.gains.rho0 == pytest.approx(wn**2) and ex.gains.rho1 == pytest.approx(2 * zeta * wn)
    assert ex.damping_ratio == pytest.approx(zeta) and ex.natural_frequency == pytest.approx(wn)
    # the poles are the roots of s^2 + rho1 s + rho0
    np.testing.assert_allclose(np.polyval([1, ex.gains.rho1, ex.gains.rho0], ex.poles), 0,
                               atol=1e-9)  # fmt: skip
    # the response is the analytic solution of eq. (29)
    np.testing.assert_allclose(ex.error, ex.gains.error_response(ex.t, 0.1, 0.0), atol=1e-9)
    # settling: inside the 2 % band from then on, outside just before
    band = 0.02 * 0.1
    k = np.searchsorted(ex.t, ex.settling_time)
    assert np.all(np.abs(ex.error[k:]) <= band) and abs(ex.error[k - 1]) > band
    expected_overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)) if zeta < 1 else 0.0
    assert ex.overshoot == pytest.approx(expected_overshoot, abs=2e-3)


def test_gains_route_and_double_pole():
    ex = explore(gains=Gains(9.0, 6.0), formation=False)
    np.testing.assert_array_equal(ex.poles, [-3.0, -3.0])
    assert "poles -3, -3" in ex.summary() and "zeta = 1," in ex.summary()


def test_slow_setting_never_settles_within_horizon():
    ex = explore(1.0, 0.2, horizon=5.0, formation=False)
    assert math.isinf(ex.settling_time)


def test_formation_run_uses_the_gains():
    fast, slow = explore(1.0, 2.0), explore(1.0, 0.4)
    d_fast = np.max(np.abs(fast.formation.distance_error[-1]))
    d_slow = np.max(np.abs(slow.formation.distance_error[-1]))
    assert d_fast < d_slow  # faster poles pull the followers onto their slots sooner
    fig = plot_exploration(fast)
    assert len(fig.axes) == 3


def test_bad_input():
    with pytest.raises(ValueError, match="damping_ratio"):
        explore(0.7)
    with pytest.raises(ValueError, match="not both"):
        explore(0.7, 1.0, gains=Gains(1.0, 1.0))
    with pytest.raises(ValueError, match="e0"):
        explore(0.7, 1.0, e0=0.0, formation=False)
    with pytest.raises(ValueError, match="damping_ratio"):
        explore(-0.5, 1.0, formation=False)


def test_grid():
    fig, table = plot_explorer_grid((0.5, 1.0), (1.0, 2.0, 3.0))
    assert len(fig.axes) == 6 and len(table) == 6
    assert [round(ex.natural_frequency, 9) for ex in table] == [1, 1, 2, 2, 3, 3]


def test_widgets_stay_consistent():
    w = pytest.importorskip("ipywidgets")
    from flatlab.plotting.explorer import explorer_widgets

    box = explorer_widgets(zeta=0.7, omega_n=1.0, formation=False)
    (zeta, wn), (r0, r1) = (b.children for b in box.children[0].children)
    assert isinstance(zeta, w.FloatSlider)
    wn.value = 2.0
    assert r0.value == pytest.approx(4.0, abs=0.01) and r1.value == pytest.approx(2.8, abs=0.01)
    r1.value = 8.0  # rho0 = 4, rho1 = 8: zeta = 2, omega_n = 2
    assert zeta.value == pytest.approx(2.0, abs=0.05) and wn.value == pytest.approx(2.0, abs=0.05)
    assert "rho1 = 8" in box.children[1].value
