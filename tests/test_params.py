"""Validation of :class:`flatlab.params.RobotParams`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flatlab.params import RobotParams, check_finite, check_nonnegative, check_positive

# field -> accepted range as printed in the error message
RANGES = {
    "r": "(0, inf)",
    "b": "(0, inf)",
    "d": "[0, inf)",
    "m": "(0, inf)",
    "I": "(0, inf)",
    "wheel_speed_max": "(0, inf]",
    "torque_max": "(0, inf]",
    "viscous": "[0, inf)",
    "coulomb": "[0, inf)",
    "coulomb_smoothing": "(0, inf)",
}
POSITIVE = [k for k, v in RANGES.items() if v.startswith("(0")]
NONNEGATIVE = [k for k, v in RANGES.items() if v.startswith("[0")]
INF_ALLOWED = ["wheel_speed_max", "torque_max"]
FINITE_ONLY = [k for k in RANGES if k not in INF_ALLOWED]


def test_fields_are_the_documented_ones():
    assert [f.name for f in dataclasses.fields(RobotParams)] == list(RANGES)


def test_defaults_are_valid_and_physical():
    p = RobotParams()
    for name in RANGES:
        value = getattr(p, name)
        assert isinstance(value, float), name
        assert value >= 0, name
    assert p.r > 0 and p.b > 0 and p.m > 0 and p.I > 0
    assert math.isfinite(p.wheel_speed_max)
    # the quintic of the paper (peak 0.198 m/s) must be feasible for the default robot
    assert 0.2 / p.r < p.wheel_speed_max


def test_yaw_inertia_axle_is_parallel_axis_theorem():
    p = RobotParams(m=4.0, I=0.3, d=0.1)
    assert p.yaw_inertia_axle == pytest.approx(0.3 + 4.0 * 0.01, rel=1e-15)
    assert RobotParams(d=0.0).yaw_inertia_axle == RobotParams(d=0.0).I


@pytest.mark.parametrize(
    "name, value",
    [("r", 0.0), ("r", -0.05), ("b", 0.0), ("b", -1.0), ("m", 0.0), ("m", -1.0),
     ("I", 0.0), ("I", -0.2), ("d", -1e-9), ("d", -0.05), ("viscous", -0.1),
     ("coulomb", -1.0), ("coulomb_smoothing", 0.0), ("wheel_speed_max", 0.0),
     ("wheel_speed_max", -20.0), ("torque_max", 0.0), ("torque_max", -math.inf)],
)
def test_out_of_range_value_names_parameter_and_range(name, value):
    with pytest.raises(ValueError) as exc:
        RobotParams(**{name: value})
    msg = str(exc.value)
    assert f"RobotParams.{name} " in msg
    assert RANGES[name] in msg
    assert repr(value) in msg


@pytest.mark.parametrize("name", list(RANGES))
def test_nan_rejected_in_every_field(name):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} \(") as exc:
        RobotParams(**{name: math.nan})
    assert "nan" in str(exc.value)


@pytest.mark.parametrize("name", FINITE_ONLY)
@pytest.mark.parametrize("value", [math.inf, -math.inf])
def test_inf_rejected_where_not_allowed(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} \(") as exc:
        RobotParams(**{name: value})
    assert "finite" in str(exc.value) or RANGES[name] in str(exc.value)


@pytest.mark.parametrize("name", INF_ALLOWED)
def test_inf_allowed_for_limits(name):
    p = RobotParams(**{name: math.inf})
    assert getattr(p, name) == math.inf


@pytest.mark.parametrize("name", list(RANGES))
@pytest.mark.parametrize("value", [True, False])
def test_bools_rejected(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} \(.*real number"):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", ["r", "d", "wheel_speed_max"])
@pytest.mark.parametrize("value", ["abc", "", None, [0.1], (1 + 0j), np.array([0.1, 0.2])])
def test_non_numbers_rejected(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} \("):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", ["r", "m", "wheel_speed_max"])
def test_numeric_strings_rejected(name):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} \("):
        RobotParams(**{name: "0.5"})


def test_numpy_bool_rejected():
    with pytest.raises(ValueError, match=r"RobotParams\.r \("):
        RobotParams(r=np.bool_(True))


@pytest.mark.parametrize(
    "value, expected",
    [(np.float64(0.07), 0.07), (np.float32(0.07), 0.07), (np.array(0.07), 0.07), (1, 1.0)],
)
def test_numpy_scalars_and_ints_are_converted_to_float(value, expected):
    p = RobotParams(r=value)
    assert type(p.r) is float
    assert p.r == pytest.approx(expected, rel=1e-6)


def test_frozen():
    p = RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.r = 0.1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.wheel_speed_max = math.inf  # type: ignore[misc]
    assert p.r == 0.05


def test_hashable_and_equal_by_value():
    assert RobotParams(r=0.04) == RobotParams(r=0.04)
    assert hash(RobotParams(r=0.04)) == hash(RobotParams(r=0.04))
    assert RobotParams(r=0.04) != RobotParams(r=0.05)


def test_with_returns_validated_copy():
    p = RobotParams()
    q = p.with_(b=0.3, m=12)
    assert (q.b, q.m) == (0.3, 12.0)
    assert p.b == 0.15 and p.m == 10.0  # original untouched
    assert q.r == p.r
    with pytest.raises(ValueError, match=r"RobotParams\.m .*\(0, inf\)"):
        p.with_(m=0)
    with pytest.raises(ValueError, match=r"RobotParams\.d .*\[0, inf\)"):
        p.with_(d=-0.01)
    with pytest.raises(TypeError):
        p.with_(not_a_field=1.0)


def test_scaled_multiplies_and_revalidates():
    p = RobotParams(r=0.05, b=0.2)
    q = p.scaled(r=1.02, b=0.5)
    assert q.r == pytest.approx(0.051, rel=1e-15)
    assert q.b == pytest.approx(0.1, rel=1e-15)
    assert q.m == p.m
    with pytest.raises(ValueError, match=r"RobotParams\.r .*\(0, inf\)"):
        p.scaled(r=-1.0)
    with pytest.raises(ValueError, match=r"RobotParams\.I "):
        p.scaled(I=0.0)
    assert p.scaled(torque_max=2.0).torque_max == math.inf


@given(
    r=st.floats(1e-3, 1.0), b=st.floats(1e-3, 1.0), m=st.floats(1e-2, 100.0),
    k=st.floats(0.1, 10.0),
)
def test_scaled_property(r, b, m, k):
    p = RobotParams(r=r, b=b, m=m)
    q = p.scaled(r=k, m=k)
    assert q.r == pytest.approx(r * k, rel=1e-14)
    assert q.m == pytest.approx(m * k, rel=1e-14)
    assert q.b == b


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_check_positive_matches_definition(x):
    ok = math.isfinite(x) and x > 0
    if ok:
        assert check_positive("q", x) == x
    else:
        with pytest.raises(ValueError, match=r"^q must be"):
            check_positive("q", x)
    ok_inf = (not math.isnan(x)) and x > 0
    if ok_inf:
        assert check_positive("q", x, allow_inf=True) == x
    else:
        with pytest.raises(ValueError, match=r"^q must be"):
            check_positive("q", x, allow_inf=True)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_check_nonnegative_and_finite(x):
    if math.isfinite(x):
        assert check_finite("q", x) == x
    else:
        with pytest.raises(ValueError, match="q must be a finite real number"):
            check_finite("q", x)
    if math.isfinite(x) and x >= 0:
        assert check_nonnegative("q", x) == x
    else:
        with pytest.raises(ValueError, match=r"^q must be"):
            check_nonnegative("q", x)
