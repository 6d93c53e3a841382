r"""B-spline, NURBS and Bernstein basis matrices: values, derivatives and cumulative integrals.

This module implements section III and IV-A/B of the paper: the discretised basis matrices
``R``, ``R'``, ``R''`` and ``R^int`` of eq. (23)-(24), computed once, offline, so that the
on-line profile evaluation is a matrix product. Everything is a function of the dimensionless
curve parameter ``tau``; the profile module maps time onto it (``t = t_h tau``, eqs. 20-21).

Definitions
-----------
A knot vector ``U = [u_0, ..., u_m]`` is a nondecreasing sequence; with degree ``p`` there are
``n_basis = m - p`` basis functions (``m = n + p + 1`` in the paper, with ``n + 1`` control
points). The B-spline basis is the Cox-de Boor recursion, eqs. (13)-(14)::

    N_i,0(tau) = 1 if u_i <= tau < u_{i+1} else 0
    N_i,p(tau) = (tau - u_i) / (u_{i+p} - u_i) N_i,p-1(tau)
                 + (u_{i+p+1} - tau) / (u_{i+p+1} - u_{i+1}) N_{i+1},p-1(tau)

with the convention ``0 / 0 = 0``. Its derivatives follow eq. (17)::

    N_i,p^(k) = p (N_i,p-1^(k-1) / (u_{i+p} - u_i) - N_{i+1},p-1^(k-1) / (u_{i+p+1} - u_{i+1}))

The rational (NURBS) basis is eq. (12) as corrected in ``docs/errata.md`` (the printed extra
``C_i`` is a typo)::

    R_i,p(tau) = w_i N_i,p(tau) / W(tau),     W(tau) = sum_j w_j N_j,p(tau)

and its derivatives come from differentiating ``w_i N_i = R_i W`` with Leibniz' rule
(Piegl & Tiller, *The NURBS Book*, eq. 4.8 applied to the basis)::

    R_i^(k) = (w_i N_i^(k) - sum_{j=1..k} binom(k, j) W^(j) R_i^(k-j)) / W

A Bezier curve of degree ``p`` is the special case ``U = [0]*(p+1) + [1]*(p+1)`` with unit
weights; its basis is the Bernstein basis ``B_i,p(tau) = binom(p, i) tau^i (1 - tau)^(p-i)``
(eq. 18 for ``p = 6``). The position profile needs the *cumulative* integral (``docs/errata.md``,
eq. 22): ``integral_a^tau N_i(s) ds``; for the Bernstein basis on ``[0, 1]``::

    integral_0^tau B_i,p(s) ds = 1 / (p + 1) * sum_{j=i+1..p+1} B_j,p+1(tau)

Conventions
-----------
* The valid parameter range is ``[a, b] = [u_p, u_{m-p}]`` (``knots[degree]``,
  ``knots[-degree-1]``); ``tau`` outside it raises ``ValueError``.
* Inside ``[a, b)`` values are right-continuous (eq. 13). At ``tau = b`` the value is the
  limit from the left, so partition of unity holds at the end point. SciPy's ``BSpline``
  gets this right only when the last knot span is non-empty: for knots such as
  ``[0, 0, 0, 1, 1, 2, 3]`` (degree 2, ``b = 1`` repeated) it evaluates the empty span
  ``[1, 1]`` and returns all zeros at ``tau = b``. We evaluate ``tau = b`` on the mirrored
  knot vector ``-U[::-1]`` at ``-b``, where SciPy's right-continuous search picks the last
  non-empty span.
* Derivatives are piecewise: at an interior knot of multiplicity ``m_k`` the basis is only
  ``C^(p - m_k)``, and the derivative there is the right-hand one. SciPy's
  ``BSpline.derivative`` refuses such knot vectors ("not differentiable"), so eq. (17) is
  applied to the identity coefficient matrix here (``0 / 0 = 0``, the coefficient of an
  identically zero function) and the result is evaluated with SciPy's ``BSpline``.
* Non-rational integrals use ``BSpline.antiderivative`` (exact). Rational integrals have no
  closed form and use composite Gauss-Legendre quadrature (``2 p + 8`` nodes per panel,
  panels per knot span doubled until converged), accumulated span by span (see
  :func:`integral_matrix`).

All functions are vectorised over ``tau``. Inputs are validated once at the public boundary;
errors are ``ValueError`` whose message starts with the argument name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline

from ._checks import MAX_CONTROL_POINTS, MAX_HORIZON_STEPS

__all__ = [
    "SplineBasis",
    "basis_matrix",
    "bezier_knots",
    "integral_matrix",
    "open_uniform_knots",
    "parameter_range",
    "periodic_uniform_knots",
    "validate_knots",
]


# --------------------------------------------------------------------------------------------
# validation (public boundary only)
# --------------------------------------------------------------------------------------------

MAX_TAU = MAX_HORIZON_STEPS + 1
"""Most parameter values a basis matrix is evaluated at: the points of the longest planning
grid (``splinecas._checks.MAX_HORIZON_STEPS``). 1e8 of them asked for gigabytes."""


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or int(value) < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_count(value: object) -> int:
    """A number of basis functions, 1 to ``MAX_CONTROL_POINTS`` (the planner's limit)."""
    n = _check_int("n_basis", value, 1)
    if n > MAX_CONTROL_POINTS:
        raise ValueError(f"n_basis: expected at most {MAX_CONTROL_POINTS} basis functions "
                         f"(the planner's most control points), got {n}")
    return n


def _check_degree(degree: object) -> int:
    if isinstance(degree, bool) or not isinstance(degree, Integral) or int(degree) < 0:
        raise ValueError(f"degree: expected a non-negative integer, got {degree!r}")
    if int(degree) >= MAX_CONTROL_POINTS:  # (a degree p needs p + 1 basis functions)
        raise ValueError(f"degree: expected at most {MAX_CONTROL_POINTS - 1} (a degree p "
                         f"needs p + 1 of the planner's at most {MAX_CONTROL_POINTS} control "
                         f"points), got {degree!r}")
    return int(degree)


def _check_interval(start: object, end: object) -> tuple[float, float]:
    for name, value in (("start", start), ("end", end)):
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
            raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if not float(start) < float(end):
        raise ValueError(f"end: expected end > start, got start={start!r}, end={end!r}")
    return float(start), float(end)


def validate_knots(
    knots: ArrayLike, degree: int, n_basis: int | None = None
) -> NDArray[np.float64]:
    """Check a knot vector against a degree (and optionally a number of basis functions).

    Parameters
    ----------
    knots : array_like, shape (m + 1,)
        Knot vector ``U``, dimensionless curve parameter. Must be 1-D, finite and
        nondecreasing; no knot value may be repeated more than ``degree + 1`` times (a higher
        multiplicity only produces identically zero basis functions).
    degree : int
        Polynomial degree ``p >= 0``.
    n_basis : int, optional
        Expected number of basis functions (control points), ``len(knots) - degree - 1``.

    Returns
    -------
    ndarray of float, shape (m + 1,)
        A float copy of the knots.

    Raises
    ------
    ValueError
        ``degree: ...`` for a degree that is not a non-negative integer, or too high for the
        number of knots / control points (at least ``degree + 1`` basis functions, that is
        ``2 (degree + 1)`` knots, are needed); ``n_basis: ...`` for an invalid count;
        ``knots: ...`` for a knot vector that is not 1-D finite, is decreasing somewhere, has
        the wrong length for ``n_basis``, has a knot of multiplicity above ``degree + 1``, or
        an empty parameter range ``knots[degree] == knots[-degree-1]``.
    """
    p = _check_degree(degree)
    try:
        t = np.array(knots, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"knots: expected a 1-D sequence of finite numbers, got {knots!r}"
        ) from None
    if t.ndim != 1:
        raise ValueError(f"knots: expected a 1-D sequence, got an array of shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("knots: expected finite numbers, got NaN or infinity")
    steps = np.diff(t)
    if np.any(steps < 0):
        i = int(np.flatnonzero(steps < 0)[0])
        raise ValueError(
            f"knots: expected a nondecreasing sequence, but knots[{i + 1}] = {t[i + 1]!r} < "
            f"knots[{i}] = {t[i]!r}"
        )
    if n_basis is not None:
        nb = _check_int("n_basis", n_basis, 1)
        if nb < p + 1:
            raise ValueError(
                f"degree: degree {p} is too high for {nb} control points "
                f"(a degree-{p} spline needs at least {p + 1})"
            )
        if t.size != nb + p + 1:
            raise ValueError(
                f"knots: expected n_basis + degree + 1 = {nb + p + 1} knots, got {t.size}"
            )
    if t.size < 2 * (p + 1):
        raise ValueError(
            f"degree: degree {p} is too high for {t.size} knots, i.e. {t.size - p - 1} control "
            f"points (a degree-{p} spline needs at least {p + 1} control points, "
            f"{2 * (p + 1)} knots)"
        )
    if t.size - p - 1 > MAX_CONTROL_POINTS:
        raise ValueError(f"knots: expected at most {MAX_CONTROL_POINTS} basis functions (the "
                         f"planner's most control points), got {t.size - p - 1}")
    values, counts = np.unique(t, return_counts=True)
    if counts.max() > p + 1:
        j = int(np.argmax(counts))
        raise ValueError(
            f"knots: knot value {values[j]!r} is repeated {int(counts[j])} times; at most "
            f"degree + 1 = {p + 1} is allowed"
        )
    if not t[p] < t[-p - 1]:
        raise ValueError(
            f"knots: empty parameter range [knots[{p}], knots[{-p - 1}]] = [{t[p]!r}, "
            f"{t[-p - 1]!r}]"
        )
    return t


def _check_weights(weights: ArrayLike | None, n_basis: int) -> NDArray[np.float64] | None:
    if weights is None:
        return None
    try:
        w = np.array(weights, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"weights: expected {n_basis} positive numbers, got {weights!r}") from None
    if w.shape != (n_basis,):
        raise ValueError(
            f"weights: expected shape ({n_basis},) (one weight per basis function), "
            f"got shape {w.shape}"
        )
    if not np.all(np.isfinite(w)):
        raise ValueError("weights: expected finite numbers, got NaN or infinity")
    if np.any(w <= 0):
        raise ValueError(f"weights: expected positive numbers, got minimum {w.min()!r}")
    return w


def _check_derivative(derivative: object, degree: int) -> int:
    if (isinstance(derivative, bool) or not isinstance(derivative, Integral)
            or not 0 <= int(derivative) <= degree):
        raise ValueError(
            f"derivative: expected an integer in [0, degree] = [0, {degree}], got {derivative!r}"
        )
    return int(derivative)


def _check_tau(tau: ArrayLike, a: float, b: float) -> NDArray[np.float64]:
    size = tau.size if isinstance(tau, np.ndarray) else None  # (before any copy of it)
    try:
        x = np.array(tau, dtype=float) if size is None or size <= MAX_TAU else None
    except (TypeError, ValueError):
        raise ValueError(f"tau: expected a 1-D array of numbers, got {tau!r}") from None
    if x is None or x.size > MAX_TAU:
        raise ValueError(f"tau: expected at most {MAX_TAU} parameter values (a planning "
                         f"grid's points), got {size if x is None else x.size}")
    if x.ndim != 1:
        raise ValueError(f"tau: expected a 1-D array of parameter values, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("tau: expected finite numbers, got NaN or infinity")
    if x.size and (x.min() < a or x.max() > b):
        raise ValueError(
            f"tau: values must lie in the parameter range [{a!r}, {b!r}], got values in "
            f"[{x.min()!r}, {x.max()!r}]"
        )
    return x


# --------------------------------------------------------------------------------------------
# unchecked kernels
# --------------------------------------------------------------------------------------------

def _evaluate(t: NDArray, k: int, c: NDArray, x: NDArray, right: float) -> NDArray:
    """Evaluate the spline (t, c, k) at x: right-continuous, left limit at x == right."""
    c = c[: t.size - k - 1]
    out = np.empty((x.size, c.shape[1]))
    at_end = x >= right
    inner = ~at_end
    if inner.any():
        out[inner] = BSpline(t, c, k, extrapolate=False)(x[inner])
    if at_end.any():
        # s(x) = s~(-x) with s~ = (-t[::-1], c[::-1], k); SciPy's right-continuous span search
        # at -right picks the last non-empty span of the original knots: the left limit.
        out[at_end] = BSpline(-t[::-1], c[::-1], k, extrapolate=False)(-x[at_end])
    return out


def _derivative_coefficients(
    t: NDArray, k: int, c: NDArray, nu: int
) -> tuple[NDArray, int, NDArray]:
    """Knots, degree, coefficients of the nu-th derivative of the spline (t, c, k), eq. (17)."""
    for _ in range(nu):
        span = t[k + 1 : -1] - t[1 : -k - 1]
        positive = span > 0
        scale = np.where(positive, k / np.where(positive, span, 1.0), 0.0)
        c = scale[:, None] * (c[1:] - c[:-1])
        t = t[1:-1]
        k -= 1
    return t, k, c


def _bspline_basis(t: NDArray, p: int, x: NDArray, nu: int) -> NDArray:
    n = t.size - p - 1
    td, kd, cd = _derivative_coefficients(t, p, np.eye(n), nu)
    return _evaluate(td, kd, cd, x, t[n])


def _nurbs_basis(t: NDArray, p: int, w: NDArray, x: NDArray, nu: int) -> NDArray:
    weighted = [w * _bspline_basis(t, p, x, j) for j in range(nu + 1)]  # w_i N_i^(j)
    total = [a.sum(axis=1, keepdims=True) for a in weighted]  # W^(j)
    rational: list[NDArray] = []
    for k in range(nu + 1):
        value = weighted[k].copy()
        for j in range(1, k + 1):
            value -= math.comb(k, j) * total[j] * rational[k - j]
        rational.append(value / total[0])
    return rational[nu]


def _basis(t: NDArray, p: int, w: NDArray | None, x: NDArray, nu: int) -> NDArray:
    return _bspline_basis(t, p, x, nu) if w is None else _nurbs_basis(t, p, w, x, nu)


def _bspline_integral(t: NDArray, p: int, x: NDArray) -> NDArray:
    n = t.size - p - 1
    anti = BSpline(t, np.eye(n), p).antiderivative()
    a, b = t[p], t[n]
    values = _evaluate(anti.t, anti.k, anti.c, np.concatenate(([a], x)), b)
    return values[1:] - values[:1]


def _nurbs_integral(
    t: NDArray,
    p: int,
    w: NDArray,
    x: NDArray,
    panels: tuple[int, ...] = (2, 4, 8, 16, 32, 64),
    tol: float = 1e-14,
) -> NDArray:
    """Cumulative rational integrals by composite Gauss-Legendre quadrature per knot span.

    The number of panels per span doubles through `panels` until every span integral changes
    by less than `tol` times the span length; the partial span [span start, x] uses the same
    panel count.
    """
    n = t.size - p - 1
    nodes, gauss_w = np.polynomial.legendre.leggauss(2 * p + 8)
    breaks = np.unique(t[p : n + 1])  # distinct knots in [a, b]: the non-empty spans
    lo, hi = breaks[:-1], breaks[1:]

    def composite(left: NDArray, right: NDArray, pieces: int) -> NDArray:
        """Integrals over [left_r, right_r], each split into `pieces` Gauss-Legendre panels."""
        edges = left[:, None] + (right - left)[:, None] * np.linspace(0.0, 1.0, pieces + 1)
        half = 0.5 * np.diff(edges, axis=1)  # (rows, pieces)
        points = (edges[:, :-1] + half)[..., None] + half[..., None] * nodes  # inside a span
        values = _nurbs_basis(t, p, w, points.ravel(), 0).reshape(*points.shape, n)
        return np.einsum("rm,q,rmqn->rn", half, gauss_w, values)

    pieces = panels[0]
    full = composite(lo, hi, pieces)
    for finer_pieces in panels[1:]:
        finer = composite(lo, hi, finer_pieces)
        change = np.abs(finer - full).max(axis=1)
        full, pieces = finer, finer_pieces
        if np.all(change <= tol * (hi - lo)):
            break
    cumulative = np.vstack((np.zeros((1, n)), np.cumsum(full, axis=0)))  # int_a^{lo[s]}
    span = np.clip(np.searchsorted(breaks, x, side="right") - 1, 0, lo.size - 1)
    return cumulative[span] + composite(lo[span], x, pieces)


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------

def parameter_range(knots: ArrayLike, degree: int) -> tuple[float, float]:
    """The valid parameter range ``[a, b] = [knots[degree], knots[-degree-1]]``.

    Parameters
    ----------
    knots : array_like, shape (m + 1,)
        Knot vector, dimensionless (see :func:`validate_knots`).
    degree : int
        Polynomial degree ``p >= 0``.

    Returns
    -------
    (a, b) : tuple of float
        Start and end of the domain on which the ``p + 1`` nonzero basis functions of every
        span sum to one, dimensionless.
    """
    t = validate_knots(knots, degree)
    p = int(degree)
    return float(t[p]), float(t[-p - 1])


def basis_matrix(
    knots: ArrayLike,
    degree: int,
    tau: ArrayLike,
    derivative: int = 0,
    weights: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """B-spline or NURBS basis functions (or a derivative) at parameter values ``tau``.

    Without weights, entry ``[k, i]`` is ``N_i,p^(d)(tau_k)``, eqs. (13)-(14) and (17); with
    weights it is ``R_i,p^(d)(tau_k)`` with ``R_i,p = w_i N_i,p / sum_j w_j N_j,p`` (eq. 12,
    corrected) and its derivatives by Leibniz' rule::

        R_i^(d) = (w_i N_i^(d) - sum_{j=1..d} binom(d, j) W^(j) R_i^(d-j)) / W,
        W^(j) = sum_l w_l N_l^(j)

    The transpose of this matrix is the paper's ``R`` (``derivative=0``), ``R'`` (1) and
    ``R''`` (2) of eq. (23); profiles are ``u = R @ c``.

    Parameters
    ----------
    knots : array_like, shape (m + 1,)
        Nondecreasing knot vector, dimensionless (open, periodic or nonuniform; interior knots
        may be repeated up to ``degree + 1`` times).
    degree : int
        Polynomial degree ``p >= 0``.
    tau : array_like, shape (N,)
        Curve parameter values in ``[knots[p], knots[-p-1]]``, dimensionless.
    derivative : int, optional
        Derivative order ``d`` with respect to ``tau``, ``0 <= d <= p`` (default 0). Units of
        the result are ``1 / tau^d``; divide by ``t_h^d`` for time derivatives (eq. 20-21).
    weights : array_like, shape (m - p,), optional
        Positive NURBS weights, one per basis function; ``None`` (default) for the
        non-rational basis.

    Returns
    -------
    ndarray, shape (N, m - p)
        Basis values. Right-continuous at interior knots; at ``tau = knots[-p-1]`` the limit
        from the left, so rows sum to one for ``d = 0`` everywhere.

    Raises
    ------
    ValueError
        On invalid ``knots``, ``degree``, ``tau``, ``derivative`` or ``weights``; the message
        starts with the argument name.

    Examples
    --------
    >>> basis_matrix(bezier_knots(2), 2, [0.0, 0.5, 1.0])
    array([[1.  , 0.  , 0.  ],
           [0.25, 0.5 , 0.25],
           [0.  , 0.  , 1.  ]])
    """
    t = validate_knots(knots, degree)
    p = int(degree)
    w = _check_weights(weights, t.size - p - 1)
    nu = _check_derivative(derivative, p)
    x = _check_tau(tau, t[p], t[-p - 1])
    return _basis(t, p, w, x, nu)


def integral_matrix(
    knots: ArrayLike,
    degree: int,
    tau: ArrayLike,
    weights: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Cumulative integrals of the basis functions from the start of the parameter range.

    Entry ``[k, i]`` is ``integral_a^{tau_k} N_i,p(s) ds`` (or ``R_i,p`` with weights), with
    ``a = knots[p]``: the cumulative form of eq. (22) required by ``docs/errata.md``. For a
    degree-``p`` Bernstein basis on ``[0, 1]`` this is
    ``1/(p+1) * sum_{j=i+1..p+1} B_j,p+1(tau)``. On a horizon ``t_h`` the position is
    ``x = x_0 + t_h * integral_matrix(...) @ c`` for ``tau = t / t_h``.

    Non-rational bases use SciPy's exact ``BSpline.antiderivative``. Rational bases have no
    closed-form integral; they use composite Gauss-Legendre quadrature: each non-empty knot
    span is cut into 2, 4, ..., 64 equal panels of ``2 p + 8`` nodes each (exact for
    polynomials of degree ``4 p + 15``), doubling until every span integral changes by less
    than ``1e-14`` times the span length, and the span integrals are accumulated; the partial
    span ``[span start, tau_k]`` uses the same panels. A single ``2 p + 8``-node rule per
    span is not enough: next to a knot of full multiplicity, where ``W(tau)`` jumps, one rule
    was only 1e-6 accurate for weights in ``[0.3, 3]``, while 8 panels reached 1e-16. The
    result agrees with a 1024-panel reference to about 1e-14 relative for weight ratios up
    to 100.

    Parameters
    ----------
    knots : array_like, shape (m + 1,)
        Nondecreasing knot vector, dimensionless.
    degree : int
        Polynomial degree ``p >= 0``.
    tau : array_like, shape (N,)
        Upper integration limits in ``[knots[p], knots[-p-1]]``, dimensionless.
    weights : array_like, shape (m - p,), optional
        Positive NURBS weights; ``None`` (default) for the non-rational basis.

    Returns
    -------
    ndarray, shape (N, m - p)
        Cumulative integrals, in units of ``tau``.

    Raises
    ------
    ValueError
        On invalid ``knots``, ``degree``, ``tau`` or ``weights``; the message starts with the
        argument name.
    """
    t = validate_knots(knots, degree)
    p = int(degree)
    w = _check_weights(weights, t.size - p - 1)
    x = _check_tau(tau, t[p], t[-p - 1])
    return _bspline_integral(t, p, x) if w is None else _nurbs_integral(t, p, w, x)


def open_uniform_knots(
    n_basis: int, degree: int, start: float = 0.0, end: float = 1.0
) -> NDArray[np.float64]:
    """Open (clamped) uniform knot vector.

    ``[start]*(p+1) + interior + [end]*(p+1)`` with ``n_basis - p - 1`` evenly spaced interior
    knots: the curve starts at the first and ends at the last control point.

    Parameters
    ----------
    n_basis : int
        Number of basis functions / control points, ``>= degree + 1``.
    degree : int
        Polynomial degree ``p >= 0``.
    start, end : float, optional
        Parameter range ``[start, end]``, dimensionless (default ``[0, 1]``).

    Returns
    -------
    ndarray, shape (n_basis + degree + 1,)
        The knots. ``n_basis = degree + 1`` gives the Bezier knots.
    """
    p = _check_degree(degree)
    n = _check_count(n_basis)
    a, b = _check_interval(start, end)
    if n < p + 1:
        raise ValueError(f"degree: degree {p} is too high for n_basis = {n} (needs {p + 1})")
    return np.concatenate((np.full(p, a), np.linspace(a, b, n - p + 1), np.full(p, b)))


def periodic_uniform_knots(
    n_basis: int, degree: int, start: float = 0.0, end: float = 1.0
) -> NDArray[np.float64]:
    """Periodic (unclamped) uniform knot vector whose valid range is exactly ``[start, end]``.

    Knots are ``u_j = start + (j - p) h`` for ``j = 0 .. n_basis + p`` with
    ``h = (end - start) / (n_basis - p)``, so ``knots[p] = start`` and ``knots[-p-1] = end``.
    Each basis function is a translate of the previous one, eq. (15):
    ``N_i,p(tau) = N_i-1,p(tau - h)``.

    Parameters
    ----------
    n_basis : int
        Number of basis functions / control points, ``>= degree + 1``.
    degree : int
        Polynomial degree ``p >= 0``.
    start, end : float, optional
        Valid parameter range, dimensionless (default ``[0, 1]``).

    Returns
    -------
    ndarray, shape (n_basis + degree + 1,)
        The knots (the first and last ``p`` lie outside ``[start, end]``).
    """
    p = _check_degree(degree)
    n = _check_count(n_basis)
    a, b = _check_interval(start, end)
    if n < p + 1:
        raise ValueError(f"degree: degree {p} is too high for n_basis = {n} (needs {p + 1})")
    h = (b - a) / (n - p)
    knots = a + (np.arange(n + p + 1) - p) * h
    knots[p], knots[n] = a, b  # exact end points despite rounding
    return knots


def bezier_knots(degree: int) -> NDArray[np.float64]:
    """Bezier (Bernstein) knot vector ``[0]*(p+1) + [1]*(p+1)``.

    Parameters
    ----------
    degree : int
        Polynomial degree ``p >= 0``; the basis has ``p + 1`` functions
        ``B_i,p(tau) = binom(p, i) tau^i (1 - tau)^(p-i)`` (eq. 18 for ``p = 6``).

    Returns
    -------
    ndarray, shape (2 p + 2,)
    """
    p = _check_degree(degree)
    return np.concatenate((np.zeros(p + 1), np.ones(p + 1)))


@dataclass(frozen=True)
class SplineBasis:
    """A validated spline basis: knots, degree and optional NURBS weights.

    Parameters
    ----------
    knots : sequence of float
        Nondecreasing knot vector, dimensionless (stored as a tuple).
    degree : int
        Polynomial degree ``p >= 0``.
    weights : sequence of float, optional
        Positive NURBS weights, one per basis function (stored as a tuple); ``None`` for a
        non-rational basis.

    Examples
    --------
    >>> basis = SplineBasis.bezier(6)
    >>> basis.n_basis, basis.domain
    (7, (0.0, 1.0))
    >>> basis.matrix([0.0, 1.0]).sum(axis=1)
    array([1., 1.])
    """

    knots: tuple[float, ...]
    degree: int
    weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        t = validate_knots(self.knots, self.degree)
        p = int(self.degree)
        w = _check_weights(self.weights, t.size - p - 1)
        object.__setattr__(self, "knots", tuple(float(v) for v in t))
        object.__setattr__(self, "degree", p)
        object.__setattr__(self, "weights", None if w is None else tuple(float(v) for v in w))

    @classmethod
    def bezier(cls, degree: int, weights: ArrayLike | None = None) -> SplineBasis:
        """Bernstein basis of degree ``p`` on ``[0, 1]`` (``p + 1`` functions)."""
        return cls(tuple(bezier_knots(degree)), degree, weights)

    @classmethod
    def open_uniform(
        cls, n_basis: int, degree: int, start: float = 0.0, end: float = 1.0,
        weights: ArrayLike | None = None,
    ) -> SplineBasis:
        """Clamped uniform basis, see :func:`open_uniform_knots`."""
        return cls(tuple(open_uniform_knots(n_basis, degree, start, end)), degree,
                   weights)

    @classmethod
    def periodic_uniform(
        cls, n_basis: int, degree: int, start: float = 0.0, end: float = 1.0,
        weights: ArrayLike | None = None,
    ) -> SplineBasis:
        """Unclamped uniform basis with domain ``[start, end]``, see
        :func:`periodic_uniform_knots`."""
        return cls(tuple(periodic_uniform_knots(n_basis, degree, start, end)), degree,
                   weights)

    @property
    def n_basis(self) -> int:
        """Number of basis functions (control points), ``len(knots) - degree - 1``."""
        return len(self.knots) - self.degree - 1

    @property
    def domain(self) -> tuple[float, float]:
        """Valid parameter range ``(knots[degree], knots[-degree-1])``, dimensionless."""
        return self.knots[self.degree], self.knots[-self.degree - 1]

    @property
    def is_rational(self) -> bool:
        """True when weights are given (NURBS basis)."""
        return self.weights is not None

    def matrix(self, tau: ArrayLike, derivative: int = 0) -> NDArray[np.float64]:
        """Basis values or derivatives at ``tau``; see :func:`basis_matrix`.

        Parameters
        ----------
        tau : array_like, shape (N,)
            Parameter values in :attr:`domain`, dimensionless.
        derivative : int, optional
            Derivative order with respect to ``tau``, ``0 .. degree``.

        Returns
        -------
        ndarray, shape (N, n_basis)
        """
        nu = _check_derivative(derivative, self.degree)
        x = _check_tau(tau, *self.domain)
        return _basis(np.array(self.knots), self.degree, self._weights_array(), x, nu)

    def integral(self, tau: ArrayLike) -> NDArray[np.float64]:
        """Cumulative integrals from ``domain[0]`` to ``tau``; see :func:`integral_matrix`.

        Parameters
        ----------
        tau : array_like, shape (N,)
            Upper limits in :attr:`domain`, dimensionless.

        Returns
        -------
        ndarray, shape (N, n_basis)
        """
        x = _check_tau(tau, *self.domain)
        t, w = np.array(self.knots), self._weights_array()
        return _bspline_integral(t, self.degree, x) if w is None else _nurbs_integral(
            t, self.degree, w, x)

    def _weights_array(self) -> NDArray[np.float64] | None:
        return None if self.weights is None else np.array(self.weights)

