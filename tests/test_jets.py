"""Truncated Taylor arithmetic (jets) and the heading jet, against independent derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P

from flatlab.formation import wrap_angle
from flatlab.jets import heading_jet, jet_div, jet_mul, jet_sin_cos

T = sp.Symbol("t")

coef = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
polys = st.lists(coef, min_size=1, max_size=6)
points = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
orders = st.integers(1, 6)


def poly_jet(c, t0, K):
    """``[p(t0), p'(t0), ..., p^(K)(t0)]`` of the polynomial with coefficients ``c``."""
    c = np.asarray(c, dtype=float)
    return np.array([P.polyval(t0, P.polyder(c, k)) if k < len(c) else 0.0 for k in range(K + 1)])


def sym_poly(c):
    return sum(sp.Float(ci) * T**i for i, ci in enumerate(c))


def sym_jet(expr, t0, K):
    out, e = [], expr
    for _ in range(K + 1):
        out.append(float(e.subs(T, t0)))
        e = sp.diff(e, T)
    return np.array(out)


# --- jet_mul / jet_div / jet_sin_cos ----------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(polys, polys, points, orders)
def test_jet_mul_is_the_jet_of_the_product(a, b, t0, K):
    expected = poly_jet(P.polymul(a, b), t0, K)
    got = jet_mul(poly_jet(a, t0, K), poly_jet(b, t0, K))
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(polys, polys, points, st.integers(1, 5))
def test_jet_div_matches_sympy_quotient(a, b, t0, K):
    b = list(b)
    b0 = P.polyval(t0, b)
    if abs(b0) < 0.5:
        b[0] += 1.0 - b0  # keep the denominator away from zero: b(t0) = 1
    bj = poly_jet(b, t0, K)
    expected = sym_jet(sym_poly(a) / sym_poly(b), t0, K)
    got = jet_div(poly_jet(a, t0, K), bj)
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(polys, polys, points, orders)
def test_jet_div_inverts_jet_mul(a, b, t0, K):
    bj = poly_jet(b, t0, K)
    bj[0] = 1.0 + abs(bj[0])
    aj = poly_jet(a, t0, K)
    q = jet_div(aj, bj)
    # round-off of the product is relative to the size of the terms it sums, not of its result
    scale = jet_mul(np.abs(q), np.abs(bj))
    np.testing.assert_array_less(np.abs(jet_mul(q, bj) - aj), 1e-11 * scale + 1e-12)


@settings(max_examples=15, deadline=None)
@given(polys, points, st.integers(1, 5))
def test_jet_sin_cos_match_sympy_composition(a, t0, K):
    aj = poly_jet(a, t0, K)
    s, c = jet_sin_cos(aj)
    np.testing.assert_allclose(s, sym_jet(sp.sin(sym_poly(a)), t0, K), rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(c, sym_jet(sp.cos(sym_poly(a)), t0, K), rtol=1e-8, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(polys, points, orders)
def test_jet_sin_cos_satisfy_pythagoras(a, t0, K):
    s, c = jet_sin_cos(poly_jet(a, t0, K))
    one = jet_mul(s, s) + jet_mul(c, c)
    np.testing.assert_allclose(one, np.eye(1, K + 1)[0], atol=1e-8)


def test_jets_broadcast_over_leading_axes():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 3, 5))
    b = rng.normal(size=(3, 5)) + np.array([5.0, 0, 0, 0, 0])
    prod = jet_mul(a, b)
    quot = jet_div(a, b)
    assert prod.shape == quot.shape == (4, 3, 5)
    for i in range(4):
        np.testing.assert_allclose(prod[i], jet_mul(a[i], b), rtol=1e-14)
        np.testing.assert_allclose(quot[i], jet_div(a[i], b), rtol=1e-14)


# --- heading_jet ------------------------------------------------------------------------------


@pytest.mark.parametrize("omega", [0.7, -1.3])
@pytest.mark.parametrize("t0", [0.0, 0.4, 2.9])
def test_heading_jet_on_a_circle(omega, t0):
    R, c0, K = 1.7, 0.25, 5
    k = np.arange(K + 1)
    phase = omega * t0 + c0 + k * np.pi / 2
    px = R * omega**k * np.cos(phase)
    py = R * omega**k * np.sin(phase)
    th = heading_jet(px, py)
    assert th.shape == (K,)
    heading = omega * t0 + c0 + math.copysign(np.pi / 2, omega)
    assert abs(wrap_angle(th[0] - heading)) < 1e-12
    np.testing.assert_allclose(th[1:], [omega, 0.0, 0.0, 0.0], atol=1e-12)


def _path():
    cx = [0.1, 0.5, 0.3, -0.2, 0.05]
    cy = [-0.2, 0.2, -0.4, 0.1, 0.02]
    return np.array(cx), np.array(cy)


def _exact_heading(t):
    cx, cy = _path()
    return np.arctan2(P.polyval(t, P.polyder(cy)), P.polyval(t, P.polyder(cx)))


@pytest.mark.parametrize("t0", [0.2, 0.9, 1.6])
def test_heading_jet_on_a_polynomial_path_matches_finite_differences(t0):
    cx, cy = _path()
    K = 4
    th = heading_jet(poly_jet(cx, t0, K), poly_jet(cy, t0, K))
    assert th[0] == pytest.approx(_exact_heading(t0), abs=1e-14)
    h = 1e-3
    ts = t0 + h * np.arange(-2, 3)
    f = np.unwrap(_exact_heading(ts))
    d1 = (f[3] - f[1]) / (2 * h)
    d2 = (f[3] - 2 * f[2] + f[1]) / h**2
    d3 = (f[4] - 2 * f[3] + 2 * f[1] - f[0]) / (2 * h**3)
    assert th[1] == pytest.approx(d1, rel=1e-5, abs=1e-7)
    assert th[2] == pytest.approx(d2, rel=1e-4, abs=1e-5)
    assert th[3] == pytest.approx(d3, rel=1e-3, abs=1e-3)


def test_heading_jet_on_a_polynomial_path_matches_sympy():
    cx, cy = _path()
    K = 5
    expr = sp.atan2(sp.diff(sym_poly(cy), T), sp.diff(sym_poly(cx), T))
    for t0 in (0.3, 1.1):
        th = heading_jet(poly_jet(cx, t0, K), poly_jet(cy, t0, K))
        np.testing.assert_allclose(th, sym_jet(expr, t0, K - 1), rtol=1e-9, atol=1e-9)


def test_heading_jet_v_floor_regularises_the_rate_only_below_the_floor():
    # velocity (0.01, 0), acceleration (0, 0.02): theta' = 0.01 * 0.02 / 0.01**2 = 2
    px = np.array([0.0, 0.01, 0.0])
    py = np.array([0.0, 0.0, 0.02])
    assert heading_jet(px, py)[1] == pytest.approx(2.0)
    assert heading_jet(px, py, v_floor=0.005)[1] == pytest.approx(2.0)  # floor below |v|
    assert heading_jet(px, py, v_floor=0.1)[1] == pytest.approx(0.01 * 0.02 / 0.1**2)
    assert heading_jet(px, py, v_floor=0.1)[0] == 0.0


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_heading_at_start_from_rest_is_the_first_nonzero_derivative(k):
    """p(t) = d t^k: at t = 0 the heading is the limit of the direction of motion, atan2(d)."""
    d = np.array([-0.6, 0.35])
    K = 6
    j = np.zeros((2, K + 1))
    j[:, k] = d * math.factorial(k)
    th = heading_jet(j[0], j[1], v_floor=0.01)
    assert th[0] == pytest.approx(math.atan2(d[1], d[0]), abs=1e-14)
    assert np.all(np.isfinite(th))
    # and it is the limit of atan2(v) just after t = 0
    eps = 1e-4
    v = k * d * eps ** (k - 1)
    assert th[0] == pytest.approx(math.atan2(v[1], v[0]), abs=1e-12)


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_heading_when_stopping_uses_the_alternating_sign(k):
    """p(t) = pf - d (T - t)^k arrives moving along d: p^(k)(T) = -d k! (-1)^k."""
    d = np.array([0.8, -0.3])
    K = 6
    j = np.zeros((2, K + 1))
    j[:, 0] = [1.0, 2.0]
    j[:, k] = -d * math.factorial(k) * (-1) ** k
    arriving = math.atan2(d[1], d[0])
    stop = heading_jet(j[0], j[1], v_floor=0.01, stopping=True)
    assert stop[0] == pytest.approx(arriving, abs=1e-14)
    start = heading_jet(j[0], j[1], v_floor=0.01, stopping=False)
    # (-1)^(k-1) flips the even-order cases only
    expected_start = arriving if k % 2 == 1 else wrap_angle(arriving + np.pi)
    assert abs(wrap_angle(start[0] - expected_start)) < 1e-14
    # the stopping heading is the limit of atan2(v) just before T
    eps = 1e-4
    v = k * d * eps ** (k - 1)
    assert stop[0] == pytest.approx(math.atan2(v[1], v[0]), abs=1e-12)


def test_heading_jet_stopping_broadcasts_per_sample():
    k = 2
    d = np.array([1.0, 0.0])
    j = np.zeros((3, 2, 4))
    j[:, :, k] = d * math.factorial(k)  # p'' = 2 d at rest
    th = heading_jet(j[:, 0], j[:, 1], stopping=np.array([False, True, False]))
    np.testing.assert_allclose(np.cos(th[:, 0]), [1.0, -1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(np.sin(th[:, 0]), 0.0, atol=1e-15)


def test_heading_jet_moving_samples_ignore_the_rest_rule():
    px = np.array([[0.0, 1.0, 5.0, 0.0]])
    py = np.array([[0.0, 1.0, 0.0, 7.0]])
    a = heading_jet(px, py, stopping=True)
    b = heading_jet(px, py, stopping=False)
    np.testing.assert_array_equal(a, b)
    assert a[0, 0] == pytest.approx(np.pi / 4)
