"""Tests for splinecas.splines against independent oracles.

Oracles: a naive Cox-de Boor recursion with the derivative recursion of eq. (17) written here,
SciPy's ``BSpline`` with one-hot coefficients, geomdl's NURBS curves, the closed-form
Bernstein polynomials of eq. (18) and their integrals (docs/errata.md), and
``scipy.integrate.quad``.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from geomdl import NURBS
from numpy.polynomial import Polynomial
from scipy.integrate import quad
from scipy.interpolate import BSpline
from scipy.spatial import ConvexHull

from splinecas.splines import (
    SplineBasis,
    basis_matrix,
    bezier_knots,
    integral_matrix,
    open_uniform_knots,
    parameter_range,
    periodic_uniform_knots,
    validate_knots,
)

DEGREES = range(1, 8)
FIG1_CONTROL = np.array([(1, 2), (2, 3), (3, 2), (4, 4), (5, 4), (6, 0), (7, 3)], dtype=float)


# --------------------------------------------------------------------------------------------
# naive oracle: Cox-de Boor, eqs. (13)-(14), and the derivative recursion, eq. (17)
# --------------------------------------------------------------------------------------------

def naive_basis(t, p, i, x, b):
    """N_i,p(x), right-continuous, left limit at the end of the range b; 0/0 = 0."""
    if p == 0:
        right_continuous = (t[i] <= x) & (x < t[i + 1]) & (x < b)
        left_limit_at_end = (x == b) & (t[i] < x) & (x <= t[i + 1])
        return (right_continuous | left_limit_at_end).astype(float)
    value = np.zeros_like(x)
    if t[i + p] != t[i]:
        value += (x - t[i]) / (t[i + p] - t[i]) * naive_basis(t, p - 1, i, x, b)
    if t[i + p + 1] != t[i + 1]:
        value += (t[i + p + 1] - x) / (t[i + p + 1] - t[i + 1]) * naive_basis(t, p - 1, i + 1,
                                                                              x, b)
    return value


def naive_derivative(t, p, i, k, x, b):
    """k-th derivative of N_i,p by eq. (17)."""
    if k == 0:
        return naive_basis(t, p, i, x, b)
    value = np.zeros_like(x)
    if t[i + p] != t[i]:
        value += naive_derivative(t, p - 1, i, k - 1, x, b) / (t[i + p] - t[i])
    if t[i + p + 1] != t[i + 1]:
        value -= naive_derivative(t, p - 1, i + 1, k - 1, x, b) / (t[i + p + 1] - t[i + 1])
    return p * value


def naive_matrix(t, p, x, k=0):
    t = np.asarray(t, dtype=float)
    n = t.size - p - 1
    return np.column_stack([naive_derivative(t, p, i, k, x, t[n]) for i in range(n)])


# --------------------------------------------------------------------------------------------
# knot vectors and sample points
# --------------------------------------------------------------------------------------------

def random_knots(seed, p, clamped):
    """Nonuniform knots with one interior knot repeated 2..p+1 times (fixed seed)."""
    rng = np.random.default_rng(seed)
    n = 2 * p + 4
    t = np.concatenate(([0.0], np.cumsum(rng.uniform(0.2, 1.0, n + p))))
    r = int(rng.integers(2, p + 2))  # multiplicity of the repeated knot
    j = int(rng.integers(p + 1, n - r + 1))
    t[j : j + r] = t[j]
    if clamped:
        t[: p + 1] = t[p]
        t[-p - 1 :] = t[-p - 1]
    return t


def knot_cases():
    cases = []
    for p in DEGREES:
        cases.append(pytest.param(open_uniform_knots(p + 4, p), p, id=f"open-p{p}"))
        cases.append(pytest.param(periodic_uniform_knots(p + 4, p, -1.0, 2.0), p,
                                  id=f"periodic-p{p}"))
        cases.append(pytest.param(random_knots(100 + p, p, clamped=False), p,
                                  id=f"random-p{p}"))
        cases.append(pytest.param(random_knots(200 + p, p, clamped=True), p,
                                  id=f"random-clamped-p{p}"))
    cases += [
        pytest.param(np.array([0, 0, 0, 1, 1, 2, 3.0]), 2, id="end-knot-repeated"),
        pytest.param(np.array([0, 0, 0, 0.5, 0.5, 0.5, 1, 1, 1.0]), 2, id="interior-C-1"),
        pytest.param(np.array([-1, 0, 0, 0, 2, 5, 5, 7.0]), 3, id="mixed"),
        pytest.param(np.array([0, 0.5, 2, 3.0]), 0, id="degree0"),
    ]
    return cases


def sample_tau(t, p, seed=0):
    a, b = t[p], t[-p - 1]
    rng = np.random.default_rng(seed)
    inside = t[(t >= a) & (t <= b)]
    return np.unique(np.concatenate((np.linspace(a, b, 23), inside, rng.uniform(a, b, 20))))


def assert_close(actual, expected, rel):
    scale = max(1.0, float(np.abs(expected).max(initial=0.0)))
    np.testing.assert_allclose(actual, expected, rtol=rel, atol=rel * scale)


def bernstein(i, p, x):
    return math.comb(p, i) * x**i * (1.0 - x) ** (p - i)


# --------------------------------------------------------------------------------------------
# basis properties
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_partition_of_unity_nonnegativity_local_support(knots, p):
    tau = sample_tau(knots, p)
    values = basis_matrix(knots, p, tau)
    n = knots.size - p - 1
    assert values.shape == (tau.size, n)
    np.testing.assert_allclose(values.sum(axis=1), 1.0, atol=1e-13)
    assert values.min() >= -1e-15
    for i in range(n):
        outside = (tau < knots[i]) | (tau > knots[i + p + 1])
        assert np.all(values[outside, i] == 0.0)
    # at most p + 1 functions are nonzero at any tau
    assert np.all((values > 0).sum(axis=1) <= p + 1)


@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_nurbs_partition_of_unity_and_nonnegativity(knots, p):
    n = knots.size - p - 1
    weights = np.random.default_rng(p).uniform(0.2, 4.0, n)
    tau = sample_tau(knots, p)
    values = basis_matrix(knots, p, tau, weights=weights)
    np.testing.assert_allclose(values.sum(axis=1), 1.0, atol=1e-13)
    assert values.min() >= -1e-15
    for i in range(n):
        outside = (tau < knots[i]) | (tau > knots[i + p + 1])
        assert np.all(values[outside, i] == 0.0)
    # derivatives of a partition of unity sum to zero
    for k in range(1, p + 1):
        d = basis_matrix(knots, p, tau, derivative=k, weights=weights)
        assert_close(d.sum(axis=1), np.zeros(tau.size), 1e-9 * max(1.0, np.abs(d).max()))


@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_values_and_derivatives_match_naive_recursion(knots, p):
    tau = sample_tau(knots, p, seed=1)
    for k in range(p + 1):
        assert_close(basis_matrix(knots, p, tau, derivative=k), naive_matrix(knots, p, tau, k),
                     1e-12)


@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_values_and_derivatives_match_scipy_bspline(knots, p):
    n = knots.size - p - 1
    b = knots[n]
    tau = sample_tau(knots, p, seed=2)
    if knots[n - 1] == b:  # SciPy evaluates an empty span at b (see test_right_end_...)
        tau = tau[tau < b]
    compared = 0
    for k in range(p + 1):
        ours = basis_matrix(knots, p, tau, derivative=k)
        for i in range(n):
            spline = BSpline(knots, np.eye(n)[i], p)
            try:
                spline = spline.derivative(k) if k else spline
            except ValueError as err:  # SciPy refuses piecewise derivatives at repeated knots
                assert "not differentiable" in str(err)
                assert np.any(np.diff(knots[1:-1]) == 0)
                continue
            assert_close(ours[:, i], spline(tau), 1e-12)
            compared += 1
    assert compared >= n  # at least all values were compared


def test_right_end_is_left_limit_where_scipy_returns_zero():
    knots = np.array([0, 0, 0, 1, 1, 2, 3.0])  # b = 1 is repeated: the last span [1, 1] is empty
    a, b = parameter_range(knots, 2)
    assert (a, b) == (0.0, 1.0)
    scipy_at_end = BSpline(knots, np.eye(4), 2)(np.array([b]))
    assert np.all(scipy_at_end == 0.0)  # SciPy's behaviour that this module corrects
    ours = basis_matrix(knots, 2, [b])
    np.testing.assert_allclose(ours, [[0.0, 0.0, 1.0, 0.0]], atol=1e-15)
    before = basis_matrix(knots, 2, [b - 1e-9])
    np.testing.assert_allclose(ours, before, atol=1e-8)
    d_end = basis_matrix(knots, 2, [b], derivative=1)
    np.testing.assert_allclose(d_end, [[0.0, -2.0, 2.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize("p", DEGREES)
def test_end_point_values_are_left_limits(p):
    for knots in (open_uniform_knots(p + 3, p), periodic_uniform_knots(p + 3, p)):
        b = knots[-p - 1]
        for k in range(p + 1):
            at_end = basis_matrix(knots, p, [b], derivative=k)
            near = basis_matrix(knots, p, [b - 1e-7], derivative=k)
            # compare with one Taylor step of the next derivative
            slope = basis_matrix(knots, p, [b], derivative=k + 1) if k < p else 0.0
            assert_close(near, at_end - 1e-7 * slope, 1e-5)


def test_repeated_interior_knot_derivative_is_piecewise():
    knots = np.array([0, 0, 0, 0.5, 0.5, 0.5, 1, 1, 1.0])  # two Bezier pieces
    tau = np.array([0.0, 0.2, 0.49, 0.5, 0.8, 1.0])
    for k in range(3):
        left = basis_matrix(bezier_knots(2), 2, np.clip(2 * tau, 0, 1), derivative=k) * 2.0**k
        right = basis_matrix(bezier_knots(2), 2, np.clip(2 * tau - 1, 0, 1), derivative=k) * 2**k
        expected = np.zeros((tau.size, 6))
        first = tau < 0.5
        expected[first, :3] = left[first]
        expected[~first, 3:] = right[~first]
        assert_close(basis_matrix(knots, 2, tau, derivative=k), expected, 1e-13)


@pytest.mark.parametrize("p", DEGREES)
def test_periodic_knots_domain_and_translation_eq15(p):
    n = p + 5
    knots = periodic_uniform_knots(n, p, start=2.0, end=5.0)
    assert knots.size == n + p + 1
    assert parameter_range(knots, p) == (2.0, 5.0)
    h = 3.0 / (n - p)
    np.testing.assert_allclose(np.diff(knots), h, rtol=1e-13)
    tau = np.linspace(2.0 + h, 5.0, 41)[:-1]
    values = basis_matrix(knots, p, tau)
    shifted = basis_matrix(knots, p, tau - h)
    np.testing.assert_allclose(values[:, 1:], shifted[:, :-1], atol=1e-13)


def test_knot_constructors():
    np.testing.assert_array_equal(bezier_knots(6), [0.0] * 7 + [1.0] * 7)
    np.testing.assert_array_equal(open_uniform_knots(7, 6), bezier_knots(6))
    np.testing.assert_allclose(open_uniform_knots(6, 2, 0.0, 4.0),
                               [0, 0, 0, 1, 2, 3, 4, 4, 4])
    np.testing.assert_allclose(periodic_uniform_knots(5, 2), np.arange(-2, 6) / 3, rtol=1e-15)
    for k in (open_uniform_knots(9, 3), periodic_uniform_knots(9, 3)):
        assert k.size == 9 + 3 + 1
        assert parameter_range(k, 3) == (0.0, 1.0)


# --------------------------------------------------------------------------------------------
# NURBS against geomdl
# --------------------------------------------------------------------------------------------

def geomdl_curve(knots, p, control, weights):
    curve = NURBS.Curve(normalize_kv=False)
    curve.degree = p
    curve.ctrlpts = [list(map(float, row)) for row in control]
    curve.weights = list(map(float, weights))
    curve.knotvector = list(map(float, knots))
    return curve


def geomdl_cases():
    cases = []
    for p in (1, 2, 3, 5, 7):
        cases.append(pytest.param(open_uniform_knots(p + 3, p), p, id=f"open-p{p}"))
        cases.append(pytest.param(periodic_uniform_knots(p + 3, p), p, id=f"periodic-p{p}"))
        cases.append(pytest.param(random_knots(300 + p, p, clamped=True), p,
                                  id=f"random-clamped-p{p}"))
    return cases


@pytest.mark.parametrize(("knots", "p"), geomdl_cases())
def test_nurbs_basis_and_derivatives_match_geomdl(knots, p):
    n = knots.size - p - 1
    weights = np.random.default_rng(7 + p).uniform(0.3, 3.0, n)
    curve = geomdl_curve(knots, p, np.eye(n), weights)  # one-hot control points: curve = basis
    tau = sample_tau(knots, p, seed=3)[::2]
    reference = np.array([curve.derivatives(float(u), order=p) for u in tau])  # (N, p+1, n)
    for k in range(p + 1):
        ours = basis_matrix(knots, p, tau, derivative=k, weights=weights)
        assert_close(ours, reference[:, k, :], 1e-10)


@pytest.mark.parametrize(("knots", "p"), geomdl_cases())
def test_nurbs_curve_point_and_tangent_match_geomdl(knots, p):
    n = knots.size - p - 1
    rng = np.random.default_rng(11 + p)
    weights = rng.uniform(0.3, 3.0, n)
    control = rng.uniform(-5.0, 5.0, (n, 2))
    curve = geomdl_curve(knots, p, control, weights)
    tau = sample_tau(knots, p, seed=4)
    point = basis_matrix(knots, p, tau, weights=weights) @ control
    tangent = basis_matrix(knots, p, tau, derivative=1, weights=weights) @ control
    np.testing.assert_allclose(point, [curve.evaluate_single(float(u)) for u in tau],
                               rtol=1e-10, atol=1e-10)
    reference = np.array([curve.derivatives(float(u), order=1)[1] for u in tau])
    assert_close(tangent, reference, 1e-10)


def test_unit_weights_give_the_bspline_basis():
    knots = random_knots(5, 4, clamped=False)
    tau = sample_tau(knots, 4)
    for k in range(5):
        assert_close(basis_matrix(knots, 4, tau, k, weights=np.ones(knots.size - 5)),
                     basis_matrix(knots, 4, tau, k), 1e-12)


# --------------------------------------------------------------------------------------------
# Bezier / Bernstein, eq. (18), Fig. 1, eq. (26)
# --------------------------------------------------------------------------------------------

def test_degree6_bernstein_closed_forms_eq18():
    x = Polynomial([0.0, 1.0])
    closed = [(1 - x) ** 6, 6 * x * (1 - x) ** 5, 15 * x**2 * (1 - x) ** 4,
              20 * x**3 * (1 - x) ** 3, 15 * x**4 * (1 - x) ** 2, 6 * x**5 * (1 - x), x**6]
    tau = np.linspace(0.0, 1.0, 57)
    for k in range(7):
        expected = np.column_stack([r.deriv(k)(tau) if k else r(tau) for r in closed])
        assert_close(basis_matrix(bezier_knots(6), 6, tau, derivative=k), expected, 1e-12)
        assert_close(SplineBasis.bezier(6).matrix(tau, k), expected, 1e-12)


def test_fig1_bezier_curve_endpoints_tangents_convex_hull():
    knots = bezier_knots(6)
    tau = np.linspace(0.0, 1.0, 501)
    curve = basis_matrix(knots, 6, tau) @ FIG1_CONTROL
    np.testing.assert_allclose(curve[0], FIG1_CONTROL[0], atol=1e-15)
    np.testing.assert_allclose(curve[-1], FIG1_CONTROL[-1], atol=1e-15)
    tangent = basis_matrix(knots, 6, [0.0, 1.0], derivative=1) @ FIG1_CONTROL
    np.testing.assert_allclose(tangent[0], 6 * (FIG1_CONTROL[1] - FIG1_CONTROL[0]), atol=1e-12)
    np.testing.assert_allclose(tangent[1], 6 * (FIG1_CONTROL[6] - FIG1_CONTROL[5]), atol=1e-12)
    hull = ConvexHull(FIG1_CONTROL)
    signed = curve @ hull.equations[:, :2].T + hull.equations[:, 2]  # <= 0 inside
    assert signed.max() <= 1e-12
    # with positive weights the NURBS curve stays in the hull as well
    weights = np.array([1.0, 3.0, 0.5, 2.0, 1.0, 4.0, 1.0])
    rational = basis_matrix(knots, 6, tau, weights=weights) @ FIG1_CONTROL
    assert (rational @ hull.equations[:, :2].T + hull.equations[:, 2]).max() <= 1e-12


def test_initial_conditions_eq26():
    t_h = 40.0
    u0, u0_dot, u0_ddot = 30.0, 0.7, -0.05
    c0 = u0
    c1 = c0 + t_h * u0_dot / 6
    c2 = t_h**2 * u0_ddot / 30 - c0 + 2 * c1
    c = np.array([c0, c1, c2, 31.0, 29.0, 33.0, 30.0])
    basis = SplineBasis.bezier(6)
    at0 = np.array([0.0])
    assert basis.matrix(at0) @ c == pytest.approx([u0], abs=1e-12)
    assert basis.matrix(at0, 1) @ c / t_h == pytest.approx([u0_dot], abs=1e-12)
    assert basis.matrix(at0, 2) @ c / t_h**2 == pytest.approx([u0_ddot], abs=1e-12)


# --------------------------------------------------------------------------------------------
# cumulative integrals
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("p", DEGREES)
def test_bernstein_integral_errata_closed_form(p):
    for t_h in (1.0, 37.5):
        t = np.linspace(0.0, t_h, 31)
        expected = np.column_stack([
            t_h / (p + 1) * sum(bernstein(j, p + 1, t / t_h) for j in range(i + 1, p + 2))
            for i in range(p + 1)
        ])
        assert_close(integral_matrix(t_h * bezier_knots(p), p, t), expected, 1e-14)
    assert_close(SplineBasis.bezier(p).integral([1.0]), np.full((1, p + 1), 1 / (p + 1)), 1e-15)


def _points_between(knots, lo, hi):
    return [float(v) for v in np.unique(knots) if lo < v < hi] or None


@pytest.mark.parametrize(("knots", "p", "weighted"), [
    pytest.param(periodic_uniform_knots(8, 3, -1.0, 2.0), 3, False, id="periodic-p3"),
    pytest.param(random_knots(41, 4, clamped=False), 4, False, id="random-p4"),
    pytest.param(np.array([0, 0, 0, 0.5, 0.5, 0.5, 1, 1, 1.0]), 2, False, id="interior-C-1"),
    pytest.param(open_uniform_knots(8, 3), 3, True, id="nurbs-open-p3"),
    pytest.param(random_knots(42, 5, clamped=False), 5, True, id="nurbs-random-p5"),
    pytest.param(bezier_knots(6), 6, True, id="nurbs-bezier-p6"),
    pytest.param(random_knots(43, 3, clamped=True), 3, "extreme", id="nurbs-ratio100-p3"),
])
def test_integral_matches_quad(knots, p, weighted):
    n = knots.size - p - 1
    a, b = parameter_range(knots, p)
    rng = np.random.default_rng(p)
    weights = None
    if weighted == "extreme":  # weight ratio 100
        weights = np.exp(rng.uniform(np.log(0.05), np.log(5.0), n))
        weights[[0, -1]] = 0.05, 5.0
    elif weighted:
        weights = rng.uniform(0.3, 3.0, n)

    @functools.cache
    def row(s):
        return basis_matrix(knots, p, [s], weights=weights)[0]

    tau = np.array([a, a + 0.31 * (b - a), a + 0.5 * (b - a), a + 0.87 * (b - a), b])
    ours = integral_matrix(knots, p, tau, weights=weights)
    assert np.all(ours[0] == 0.0)
    for k, upper in enumerate(tau[1:], start=1):
        points = _points_between(knots, a, upper)
        expected = [quad(lambda s, i=i: row(s)[i], a, upper, points=points, epsabs=1e-15,
                         epsrel=1e-13, limit=200)[0] for i in range(n)]
        np.testing.assert_allclose(ours[k], expected, rtol=1e-10 if weighted else 1e-12,
                                   atol=1e-14)
    # the integrals of a partition of unity add up to tau - a
    np.testing.assert_allclose(ours.sum(axis=1), tau - a, atol=1e-13)


@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_integral_derivative_is_the_basis(knots, p):
    n = knots.size - p - 1
    a, b = knots[p], knots[n]
    step = 1e-6 * (b - a)
    inner = np.unique(knots)
    tau = np.linspace(a, b, 40)[1:-1]
    tau = tau[np.min(np.abs(tau[:, None] - inner[None, :]), axis=1) > 10 * step]  # off knots
    weights = np.random.default_rng(p).uniform(0.3, 3.0, n)
    for w in (None, weights):
        slope = (integral_matrix(knots, p, tau + step, w)
                 - integral_matrix(knots, p, tau - step, w)) / (2 * step)
        np.testing.assert_allclose(slope, basis_matrix(knots, p, tau, weights=w), atol=1e-7)


@pytest.mark.parametrize(("knots", "p"), knot_cases())
def test_rational_quadrature_with_unit_weights_equals_exact_integral(knots, p):
    tau = sample_tau(knots, p, seed=5)
    exact = integral_matrix(knots, p, tau)
    quadrature = integral_matrix(knots, p, tau, weights=np.full(knots.size - p - 1, 2.5))
    assert_close(quadrature, exact, 1e-13)


# --------------------------------------------------------------------------------------------
# SplineBasis
# --------------------------------------------------------------------------------------------

def test_spline_basis_dataclass():
    basis = SplineBasis.periodic_uniform(9, 3, 0.0, 2.0)
    assert basis.n_basis == 9
    assert basis.domain == (0.0, 2.0)
    assert not basis.is_rational
    assert basis == SplineBasis(tuple(periodic_uniform_knots(9, 3, 0.0, 2.0)), 3)
    assert hash(basis) == hash(SplineBasis(list(periodic_uniform_knots(9, 3, 0.0, 2.0)), 3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        basis.degree = 4  # type: ignore[misc]
    tau = np.linspace(0.0, 2.0, 13)
    knots = np.array(basis.knots)
    np.testing.assert_array_equal(basis.matrix(tau, 2), basis_matrix(knots, 3, tau, 2))
    np.testing.assert_array_equal(basis.integral(tau), integral_matrix(knots, 3, tau))

    weights = np.linspace(1.0, 2.0, 7)
    rational = SplineBasis.open_uniform(7, 4, weights=weights)
    assert rational.is_rational and rational.weights == tuple(weights)
    assert rational.domain == (0.0, 1.0)
    np.testing.assert_array_equal(
        rational.matrix(tau / 2, 1), basis_matrix(open_uniform_knots(7, 4), 4, tau / 2, 1,
                                                  weights))
    np.testing.assert_array_equal(
        rational.integral(tau / 2), integral_matrix(open_uniform_knots(7, 4), 4, tau / 2,
                                                    weights))
    assert SplineBasis.bezier(6).knots == tuple(bezier_knots(6))


# --------------------------------------------------------------------------------------------
# bad input: ValueError naming the argument
# --------------------------------------------------------------------------------------------

GOOD = open_uniform_knots(6, 3)


@pytest.mark.parametrize(("call", "name"), [
    (lambda: basis_matrix([0, 0, 1, 0.5, 1, 1], 1, [0.5]), "knots"),
    (lambda: basis_matrix([[0, 0, 1, 1]], 1, [0.5]), "knots"),
    (lambda: basis_matrix([0, 0, np.inf, 1], 1, [0.5]), "knots"),
    (lambda: basis_matrix([0, 0, 0, 0, 1, 1, 1], 1, [0.5]), "knots"),  # multiplicity 4 > 2
    (lambda: basis_matrix([0, 1, 1, 2], 1, [1.0]), "knots"),  # empty range [1, 1]
    (lambda: validate_knots(GOOD, 3, n_basis=7), "knots"),
    (lambda: basis_matrix(bezier_knots(3), 4, [0.5]), "degree"),  # 8 knots: 3 control points
    (lambda: validate_knots(bezier_knots(6), 6, n_basis=5), "degree"),
    (lambda: open_uniform_knots(3, 4), "degree"),
    (lambda: periodic_uniform_knots(2, 3), "degree"),
    (lambda: SplineBasis.open_uniform(4, 5), "degree"),
    (lambda: basis_matrix(GOOD, 2.5, [0.5]), "degree"),
    (lambda: basis_matrix(GOOD, -1, [0.5]), "degree"),
    (lambda: basis_matrix(GOOD, True, [0.5]), "degree"),
    (lambda: basis_matrix(GOOD, 3, [0.5], weights=[1, 1, 0, 1, 1, 1]), "weights"),
    (lambda: basis_matrix(GOOD, 3, [0.5], weights=[1, 1, -2, 1, 1, 1]), "weights"),
    (lambda: basis_matrix(GOOD, 3, [0.5], weights=[1, 1, np.nan, 1, 1, 1]), "weights"),
    (lambda: basis_matrix(GOOD, 3, [0.5], weights=[1, 1, 1, 1, 1]), "weights"),
    (lambda: integral_matrix(GOOD, 3, [0.5], weights=np.ones((6, 1))), "weights"),
    (lambda: SplineBasis(tuple(GOOD), 3, weights=(1.0,) * 7), "weights"),
    (lambda: basis_matrix(GOOD, 3, [[0.5, 0.6]]), "tau"),
    (lambda: basis_matrix(GOOD, 3, 0.5), "tau"),
    (lambda: basis_matrix(GOOD, 3, [0.5, np.nan]), "tau"),
    (lambda: integral_matrix(GOOD, 3, [np.inf]), "tau"),
    (lambda: basis_matrix(GOOD, 3, [1.0000001]), "tau"),
    (lambda: SplineBasis.bezier(3).matrix([-0.1]), "tau"),
    (lambda: basis_matrix(GOOD, 3, [0.5], derivative=4), "derivative"),
    (lambda: basis_matrix(GOOD, 3, [0.5], derivative=-1), "derivative"),
    (lambda: basis_matrix(GOOD, 3, [0.5], derivative=1.0), "derivative"),
    (lambda: SplineBasis.bezier(2).matrix([0.5], derivative=3), "derivative"),
    (lambda: open_uniform_knots(0, 0), "n_basis"),
    (lambda: periodic_uniform_knots(5, 2, 1.0, 1.0), "end"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError, match=f"^{name}:"):
        call()


def test_decreasing_knots_message():
    with pytest.raises(ValueError, match=r"^knots: expected a nondecreasing sequence"):
        validate_knots([0, 0, 1, 0.5, 1, 1], 1)


# --------------------------------------------------------------------------------------------
# Fig. 1 script
# --------------------------------------------------------------------------------------------

def test_fig1_script_writes_a_png(tmp_path):
    script = Path(__file__).resolve().parents[1] / "docs" / "figures" / "make_fig1.py"
    spec = importlib.util.spec_from_file_location("make_fig1", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.draw_fig1(tmp_path / "fig1.png", n_samples=101, dpi=60)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 10_000
