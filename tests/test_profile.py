"""Tests for splinecas.profile against independent oracles.

Oracles: the eq. (26) closed form for the degree-6 Bezier (docs/errata.md), SciPy's ``BSpline``
evaluated with the control points from ``control_points()`` (rational splines as the
quotient of two ``BSpline`` objects, derivatives by the quotient rule), numerical integration
(``scipy.integrate.cumulative_simpson`` and ``quad``) and finite differences of the samples.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, quad
from scipy.interpolate import BSpline

from splinecas.profile import ProfileGrid, TrajectorySamples, support_spans
from splinecas.splines import SplineBasis, open_uniform_knots

HORIZON_S, STEP_S = 100.0, 0.2
FORWARD_MPS = np.array([30.0, 0.0, 0.0])

BASES = {
    "bezier6": SplineBasis.bezier(6),
    "cubic10": SplineBasis.open_uniform(10, 3),
    "quintic12": SplineBasis.open_uniform(12, 5),
    "periodic_cubic10": SplineBasis.periodic_uniform(10, 3),
    "periodic_quintic12": SplineBasis.periodic_uniform(12, 5),
    "nurbs_cubic10": SplineBasis.open_uniform(
        10, 3, weights=[1.0, 0.7, 1.6, 0.9, 2.0, 0.5, 1.3, 1.1, 0.8, 1.4]),
    "nurbs_bezier6": SplineBasis.bezier(6, weights=[1.0, 1.8, 0.6, 1.2, 2.5, 0.9, 1.0]),
    "cubic10_on_2_5": SplineBasis.open_uniform(10, 3, start=2.0, end=5.0),
}


@pytest.fixture(scope="module")
def grids():
    return {name: ProfileGrid(basis, HORIZON_S, STEP_S) for name, basis in BASES.items()}


def random_problem(rng, n_free, batch=()):
    """Random initial conditions and free coefficients around 30 m/s forward flight."""
    initial = np.empty((*batch, 3, 3))
    initial[..., 0, :] = FORWARD_MPS + rng.normal(0.0, [2.0, 2.0, 1.0], (*batch, 3))
    initial[..., 1, :] = rng.normal(0.0, 0.5, (*batch, 3))
    initial[..., 2, :] = rng.normal(0.0, 0.1, (*batch, 3))
    free = FORWARD_MPS + rng.normal(0.0, [3.0, 4.0, 1.5], (*batch, n_free, 3))
    p0 = rng.normal(0.0, 100.0, (*batch, 3))
    return p0, initial, free


# --------------------------------------------------------------------------------------------
# independent oracle: SciPy BSpline with the control points, rational via the quotient rule
# --------------------------------------------------------------------------------------------

def oracle(basis: SplineBasis, control, t_s, horizon_s):
    """Velocity, acceleration and jerk of the velocity spline at times t_s (scipy)."""
    knots, p = np.array(basis.knots), basis.degree
    a, b = basis.domain
    rate = (b - a) / horizon_s
    s = np.clip(a + rate * np.asarray(t_s, dtype=float), a, b)
    w = np.ones(basis.n_basis) if basis.weights is None else np.array(basis.weights)
    num = BSpline(knots, w[:, None] * control, p)
    den = BSpline(knots, w, p)
    n0, n1, n2 = num(s), num(s, 1), num(s, 2)
    d0, d1, d2 = den(s)[:, None], den(s, 1)[:, None], den(s, 2)[:, None]
    r0 = n0 / d0
    r1 = (n1 - r0 * d1) / d0
    r2 = (n2 - 2.0 * r1 * d1 - r0 * d2) / d0
    return r0, r1 * rate, r2 * rate**2


# --------------------------------------------------------------------------------------------
# initial conditions (the must-show)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(BASES))
def test_initial_velocity_acceleration_jerk_are_exact(grids, name):
    grid = grids[name]
    rng = np.random.default_rng(100 + list(BASES).index(name))
    for _ in range(5):
        p0, initial, free = random_problem(rng, grid.n_free)
        traj = grid.sample(p0, initial, free)
        assert isinstance(traj, TrajectorySamples)
        for row, got in enumerate((traj.velocity_mps[0], traj.acceleration_mps2[0],
                                   traj.jerk_mps3[0])):
            scale = np.abs(initial[row]).max()
            np.testing.assert_allclose(got, initial[row], rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(traj.position_m[0], p0, rtol=0, atol=1e-12)
        # and the independent oracle agrees at t = 0
        c = grid.control_points(initial, free)
        v, a, j = oracle(BASES[name], c, [0.0], HORIZON_S)
        for row, value in enumerate((v[0], a[0], j[0])):
            np.testing.assert_allclose(value, initial[row], rtol=1e-9,
                                       atol=1e-9 * np.abs(initial[row]).max())


def test_batched_sampling(grids):
    grid = grids["cubic10"]
    rng = np.random.default_rng(3)
    p0, initial, free = random_problem(rng, grid.n_free, batch=(4, 2))
    traj = grid.sample(p0, initial, free)
    assert traj.position_m.shape == (4, 2, grid.n_steps + 1, 3)
    assert traj.jerk_mps3.shape == (4, 2, grid.n_steps + 1, 3)
    one = grid.sample(p0[2, 1], initial[2, 1], free[2, 1])
    np.testing.assert_allclose(traj.position_m[2, 1], one.position_m, rtol=1e-14)
    np.testing.assert_allclose(traj.acceleration_mps2[2, 1], one.acceleration_mps2, rtol=1e-14)
    assert grid.control_points(initial, free).shape == (4, 2, 10, 3)


def test_eq26_closed_form_bezier6(grids):
    grid = grids["bezier6"]
    rng = np.random.default_rng(26)
    th = HORIZON_S
    for _ in range(10):
        _, initial, free = random_problem(rng, grid.n_free)
        c = grid.control_points(initial, free)
        u0, u0_dot, u0_ddot = initial
        c0 = u0
        c1 = th * u0_dot / 6 + c0
        c2 = th**2 * u0_ddot / 30 - c0 + 2 * c1
        np.testing.assert_allclose(c[0], c0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c[1], c1, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(c[2], c2, rtol=1e-11, atol=1e-9)
        np.testing.assert_array_equal(c[3:], free)  # the free coefficients are c_3..c_6
    assert grid.n_free == 4 and grid.ic_map.shape == (7, 3) and grid.free_map.shape == (7, 4)


# --------------------------------------------------------------------------------------------
# consistency: position, velocity, acceleration and jerk
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(BASES))
def test_position_is_integral_of_velocity(grids, name):
    grid = grids[name]
    rng = np.random.default_rng(10)
    p0, initial, free = random_problem(rng, grid.n_free)
    traj = grid.sample(p0, initial, free)
    # Simpson on the 0.2 s samples
    integral = cumulative_simpson(traj.velocity_mps, x=grid.t_s, axis=0, initial=0.0)
    np.testing.assert_allclose(traj.position_m, p0 + integral, rtol=0, atol=1e-4)
    # quad of the independent oracle velocity at a few times, much tighter
    c = grid.control_points(initial, free)
    knots_t = (np.unique(BASES[name].knots) - BASES[name].domain[0]) * HORIZON_S / (
        BASES[name].domain[1] - BASES[name].domain[0])
    for k in (1, 37, 250, 499, 500):
        t = grid.t_s[k]
        for axis in range(3):
            value, _ = quad(lambda x, axis=axis: oracle(BASES[name], c, [x], HORIZON_S)[0][0,
                                                                                          axis],
                            0.0, t, points=[v for v in knots_t if 0 < v < t] or None,
                            epsabs=1e-11, epsrel=1e-13, limit=200)
            np.testing.assert_allclose(traj.position_m[k, axis], p0[axis] + value, rtol=1e-11,
                                       atol=1e-9)


@pytest.mark.parametrize("name", list(BASES))
def test_derivatives_are_finite_differences(grids, name):
    grid = grids[name]
    rng = np.random.default_rng(11)
    p0, initial, free = random_problem(rng, grid.n_free)
    traj = grid.sample(p0, initial, free)
    h = STEP_S
    inner = slice(1, -1)
    fd_acc = (traj.velocity_mps[2:] - traj.velocity_mps[:-2]) / (2 * h)
    fd_jerk = (traj.acceleration_mps2[2:] - traj.acceleration_mps2[:-2]) / (2 * h)
    fd_vel = (traj.position_m[2:] - traj.position_m[:-2]) / (2 * h)
    # A central difference errs by h^2/6 times the third derivative somewhere in the window.
    # The third derivative of the position is the jerk, sampled exactly: a strict bound.
    jerk = traj.jerk_mps3
    bound_vel = h**2 / 6 * np.abs(jerk).max(axis=0)
    assert np.all(np.abs(fd_vel - traj.velocity_mps[inner]) <= 1.001 * bound_vel + 1e-9)
    # third derivative of the velocity = d(jerk)/dt, from the jerk samples' slopes (x 1.5)
    jerk_rate = np.abs(np.diff(jerk, axis=0)).max(axis=0) / h
    bound_acc = h**2 / 6 * jerk_rate
    assert np.all(np.abs(fd_acc - traj.acceleration_mps2[inner]) <= 1.5 * bound_acc + 1e-9)
    # third derivative of the acceleration = d2(jerk)/dt2 (a delta at the knots of a cubic):
    # bounded through the jerk's second differences
    bound_jerk = np.abs(np.diff(jerk, 2, axis=0)).max(axis=0)
    assert np.all(np.abs(fd_jerk - traj.jerk_mps3[inner]) <= 0.5 * bound_jerk + 1e-9)
    # and the bounds are small against the signals themselves
    assert bound_vel.max() < 1e-2 and bound_acc.max() < 1e-2
    # tighter: differences of the oracle velocity with a small step at the grid times
    c = grid.control_points(initial, free)
    t = grid.t_s[5:-5:7]
    dt = 1e-4
    vp, ap, _ = oracle(BASES[name], c, t + dt, HORIZON_S)
    vm, am, _ = oracle(BASES[name], c, t - dt, HORIZON_S)
    np.testing.assert_allclose(traj.acceleration_mps2[5:-5:7], (vp - vm) / (2 * dt), rtol=0,
                               atol=1e-7)
    np.testing.assert_allclose(traj.jerk_mps3[5:-5:7], (ap - am) / (2 * dt), rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", ["bezier6", "cubic10", "nurbs_cubic10", "periodic_cubic10"])
def test_doubling_horizon_halves_time_derivatives(name):
    """Same control points, twice the horizon: same velocity at each tau, a / 2, j / 4, 2 x."""
    short = ProfileGrid(BASES[name], 50.0, 0.25)
    long = ProfileGrid(BASES[name], 100.0, 0.5)
    np.testing.assert_allclose(long.t_s, 2 * short.t_s, rtol=1e-15)
    rng = np.random.default_rng(12)
    c = FORWARD_MPS + rng.normal(0.0, 3.0, (BASES[name].n_basis, 3))

    def parameters(grid):
        # (ic, z) with c = E ic + F z: [E F] is square and invertible
        sol = np.linalg.solve(np.hstack([grid.ic_map, grid.free_map]), c)
        np.testing.assert_allclose(grid.control_points(sol[:3], sol[3:]), c, atol=1e-9)
        return sol[:3], sol[3:]

    ic_s, z_s = parameters(short)
    ic_l, z_l = parameters(long)
    np.testing.assert_allclose(z_l, z_s, atol=1e-9)
    np.testing.assert_allclose(ic_l, ic_s * np.array([[1.0], [0.5], [0.25]]), rtol=1e-9,
                               atol=1e-9)
    a = short.sample(np.zeros(3), ic_s, z_s)
    b = long.sample(np.zeros(3), ic_l, z_l)
    np.testing.assert_allclose(b.velocity_mps, a.velocity_mps, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(b.acceleration_mps2, 0.5 * a.acceleration_mps2, rtol=1e-9,
                               atol=1e-10)
    np.testing.assert_allclose(b.jerk_mps3, 0.25 * a.jerk_mps3, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(b.position_m, 2.0 * a.position_m, rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("name", list(BASES))
def test_samples_equal_scipy_bspline(grids, name):
    grid = grids[name]
    basis = BASES[name]
    rng = np.random.default_rng(13)
    p0, initial, free = random_problem(rng, grid.n_free)
    c = grid.control_points(initial, free)
    assert c.shape == (basis.n_basis, 3)
    traj = grid.sample(p0, initial, free)
    v, a, j = oracle(basis, c, grid.t_s, HORIZON_S)
    np.testing.assert_allclose(traj.velocity_mps, v, rtol=1e-11, atol=1e-10)
    np.testing.assert_allclose(traj.acceleration_mps2, a, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(traj.jerk_mps3, j, rtol=1e-9, atol=1e-12)
    assert grid.t_s.shape == (grid.n_steps + 1,) and grid.n_steps == 500
    assert grid.t_s[-1] == HORIZON_S


@pytest.mark.parametrize("name", ["bezier6", "cubic10", "quintic12", "periodic_cubic10"])
def test_velocity_matrices_equal_scipy_basis(grids, name):
    """vel_ic / vel_free are the scipy basis matrix times the affine maps E and F."""
    grid, basis = grids[name], BASES[name]
    a, b = basis.domain
    s = np.clip(a + (b - a) * grid.t_s / HORIZON_S, a, b)
    design = BSpline(np.array(basis.knots), np.eye(basis.n_basis), basis.degree)(s)
    np.testing.assert_allclose(grid.vel_ic, design @ grid.ic_map, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(grid.vel_free, design @ grid.free_map, rtol=1e-10, atol=1e-12)
    assert not grid.vel_free.flags.writeable


# --------------------------------------------------------------------------------------------
# fit
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["bezier6", "cubic10", "quintic12", "nurbs_cubic10"])
def test_fit_recovers_the_free_coefficients(grids, name):
    grid = grids[name]
    rng = np.random.default_rng(14)
    p0, initial, free = random_problem(rng, grid.n_free)
    traj = grid.sample(p0, initial, free)
    scale = np.abs(free).max()

    got = grid.fit(p0, initial, traj.position_m, traj.velocity_mps)
    assert got.shape == free.shape
    np.testing.assert_allclose(got, free, rtol=0, atol=1e-8 * scale)

    # every 5th row only; targets hold just those rows
    rows = slice(5, None, 5)
    got = grid.fit(p0, initial, traj.position_m[rows], traj.velocity_mps[rows], every=5)
    np.testing.assert_allclose(got, free, rtol=0, atol=1e-8 * scale)
    op = grid.fit_matrix(5.0, every=5)
    got_op = grid.fit(p0, initial, traj.position_m[rows], traj.velocity_mps[rows], every=5,
                      operator=op)
    np.testing.assert_allclose(got_op, got, rtol=1e-14, atol=1e-12)

    # with acceleration targets (full grid and every 5th row)
    got = grid.fit(p0, initial, traj.position_m, traj.velocity_mps,
                   target_acceleration_mps2=traj.acceleration_mps2, acceleration_weight_s2=20.0)
    np.testing.assert_allclose(got, free, rtol=0, atol=1e-8 * scale)
    got = grid.fit(p0, initial, traj.position_m[rows], traj.velocity_mps[rows], every=5,
                   target_acceleration_mps2=traj.acceleration_mps2[rows],
                   acceleration_weight_s2=20.0)
    np.testing.assert_allclose(got, free, rtol=0, atol=1e-8 * scale)


def test_fit_is_least_squares(grids):
    """For a target no spline fits, fit() minimises the documented weighted residual."""
    grid = grids["cubic10"]
    rng = np.random.default_rng(15)
    p0, initial, free = random_problem(rng, grid.n_free)
    traj = grid.sample(p0, initial, free)
    tp = traj.position_m + rng.normal(0.0, 5.0, traj.position_m.shape)
    tv = traj.velocity_mps + rng.normal(0.0, 1.0, traj.velocity_mps.shape)
    w, wa = 3.0, 10.0

    def residual(z):
        x = grid.sample(p0, initial, z)
        return (np.sum((x.position_m[1:] - tp[1:]) ** 2)
                + w**2 * np.sum((x.velocity_mps[1:] - tv[1:]) ** 2)
                + wa**2 * np.sum(x.acceleration_mps2[1:] ** 2))  # zero target: smoothing

    best = grid.fit(p0, initial, tp, tv, velocity_weight_s=w, acceleration_weight_s2=wa)
    base = residual(best)
    for _ in range(10):
        step = rng.normal(0.0, 1e-3, best.shape)
        assert residual(best + step) > base
    # the gradient vanishes: compare with a small symmetric perturbation
    e = np.zeros_like(best)
    e[2, 1] = 1e-4
    assert abs(residual(best + e) - residual(best - e)) < 1e-6 * base
    # a batch of targets
    batch = grid.fit(np.stack([p0, p0]), np.stack([initial, initial]), np.stack([tp, tp]),
                     np.stack([tv, tv]), velocity_weight_s=w, acceleration_weight_s2=wa)
    np.testing.assert_allclose(batch[1], best, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "name"), [
    ((SplineBasis.bezier(6), 0.0, 0.2), "horizon_s"),
    ((SplineBasis.bezier(6), -100.0, 0.2), "horizon_s"),
    ((SplineBasis.bezier(6), float("nan"), 0.2), "horizon_s"),
    ((SplineBasis.bezier(6), float("inf"), 0.2), "horizon_s"),
    ((SplineBasis.bezier(6), 100.0, 0.0), "step_s"),
    ((SplineBasis.bezier(6), 100.0, -0.2), "step_s"),
    ((SplineBasis.bezier(6), 100.0, 0.3), "step_s"),    # 333.3 steps
    ((SplineBasis.bezier(6), 100.0, 300.0), "step_s"),  # less than one step
    ((SplineBasis.bezier(6), 100.0, 70.0), "step_s"),
    ((SplineBasis.bezier(2), 100.0, 0.2), "basis"),     # 3 control points
    ((SplineBasis.open_uniform(3, 1), 100.0, 0.2), "basis"),
    (("bezier", 100.0, 0.2), "basis"),
    ((None, 100.0, 0.2), "basis"),
])
def test_bad_input_names_the_argument(args, name):
    with pytest.raises(ValueError, match=rf"^{name}"):
        ProfileGrid(*args)


def test_four_control_points_are_enough():
    grid = ProfileGrid(SplineBasis.bezier(3), 100.0, 0.2)  # one free coefficient per axis
    assert grid.n_free == 1
    initial = np.array([[30.0, 1.0, 0.0], [0.1, 0.0, 0.2], [0.0, 0.01, 0.0]])
    traj = grid.sample(np.zeros(3), initial, np.array([[25.0, 0.0, 1.0]]))
    np.testing.assert_allclose(traj.velocity_mps[0], initial[0], rtol=1e-12)
    np.testing.assert_allclose(traj.jerk_mps3[0], initial[2], atol=1e-12)


@pytest.mark.parametrize("basis", [SplineBasis.open_uniform(8, 1), SplineBasis.open_uniform(4, 1),
                                   SplineBasis.periodic_uniform(8, 1)])
def test_bug_linear_basis_error_names_basis(basis):
    """BUG (src/splinecas/profile.py, ProfileGrid.__post_init__): a degree-1 basis cannot
    carry an initial jerk, and ProfileGrid does reject it, but only through SplineBasis.matrix's
    own check, so the message is "derivative: expected an integer in [0, degree] = [0, 1],
    got 2": it names an argument the caller never passed instead of ``basis``."""
    with pytest.raises(ValueError, match=r"^basis"):
        ProfileGrid(basis, 100.0, 0.2)


def test_quadratic_basis_is_accepted():
    grid = ProfileGrid(SplineBasis.open_uniform(8, 2), 100.0, 0.2)
    initial = np.array([[30.0, 1.0, 0.0], [0.1, 0.0, 0.2], [0.0, 0.01, 0.0]])
    traj = grid.sample(np.zeros(3), initial, np.full((5, 3), 20.0))
    np.testing.assert_allclose(traj.velocity_mps[0], initial[0], rtol=1e-12)
    np.testing.assert_allclose(traj.acceleration_mps2[0], initial[1], atol=1e-12)
    np.testing.assert_allclose(traj.jerk_mps3[0], initial[2], atol=1e-12)


def test_grid_is_immutable(grids):
    grid = grids["bezier6"]
    with pytest.raises(AttributeError):
        grid.horizon_s = 10.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        grid.pos_free[0, 0] = 1.0


@pytest.mark.parametrize("basis", [SplineBasis.open_uniform(12, 5), SplineBasis.open_uniform(9, 3),
                                   SplineBasis.bezier(6),
                                   SplineBasis(tuple(open_uniform_knots(8, 4)), 4,
                                               weights=(1, 2, 1, 0.5, 1, 3, 1, 1))])
def test_support_spans_cover_every_nonzero(basis):
    """Each run's column range holds all the nonzeros of its rows, for B-spline, Bezier and
    NURBS maps; runs tile the rows; a B-spline row touches at most degree + 1 columns."""
    grid = ProfileGrid(basis, 100.0, 0.2)
    v, a = grid.vel_free[1:], grid.acc_free[1:]
    spans = grid.solver_spans
    np.testing.assert_array_equal(spans, support_spans(v, a))
    assert spans[0, 0] == 0 and spans[-1, 1] == len(v)
    np.testing.assert_array_equal(spans[1:, 0], spans[:-1, 1])
    for k0, k1, first, count in spans:
        inside = np.zeros(v.shape[1], dtype=bool)
        inside[first:first + count] = True
        assert not np.any(v[k0:k1, ~inside]) and not np.any(a[k0:k1, ~inside])
        if basis.weights is None and len(basis.knots) > 2 * (basis.degree + 1):
            assert count <= basis.degree + 1
    assert not spans.flags.writeable


def test_support_spans_of_zero_rows_and_gaps():
    m = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 2.0]])
    np.testing.assert_array_equal(support_spans(m), [[0, 1, 0, 0], [1, 3, 1, 1], [3, 4, 0, 3]])
