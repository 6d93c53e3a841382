"""Tests for splinecas.flatness against independent oracles.

Oracles: eq. (2) (flight-path row corrected, docs/errata.md) integrated with SciPy's ``solve_ivp``,
with the flat output's velocity and acceleration written out here by the chain rule from the
ODE right-hand side; the forward integration (``aircraft.integrate``) of the inputs that
flatness computes along a spline trajectory; central finite differences for the Jacobians;
closed-form cruise and coordinated level turn.

The package computes the map through the compiled kernels; the vectorised NumPy version it
replaced lives on in ``tests/reference_impl.py``. The oracle tests run on both (fixture
``impl``), and the package is held to the NumPy version to 1e-9 relative on random flight.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import reference_impl as oracle
from scipy.integrate import solve_ivp

import splinecas
from splinecas import flatness
from splinecas.aircraft import GRAVITY_MPS2, AircraftLimits, aerosonde, integrate
from splinecas.flatness import (
    LIMITED_QUANTITIES,
    FlatState,
    flat_derivatives,
    flat_inputs,
    flat_state,
    limited_quantities,
)
from splinecas.profile import ProfileGrid
from splinecas.splines import SplineBasis

G = GRAVITY_MPS2


@pytest.fixture(scope="module")
def params():
    return aerosonde()


IMPLEMENTATIONS = {
    "package": SimpleNamespace(flat_state=flat_state, flat_inputs=flat_inputs,
                               flat_derivatives=flat_derivatives, integrate=integrate),
    "numpy-oracle": SimpleNamespace(flat_state=oracle.flat_state, flat_inputs=oracle.flat_inputs,
                                    flat_derivatives=oracle.flat_derivatives,
                                    integrate=oracle.integrate),
}


@pytest.fixture(params=sorted(IMPLEMENTATIONS))
def impl(request):
    """The package's flatness map (compiled kernels) or the NumPy reference version."""
    return IMPLEMENTATIONS[request.param]


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------
# oracle: eq. (2) and the flat output's derivatives by the chain rule, written out here
# --------------------------------------------------------------------------------------------

def eq2(params, state, inputs):
    """Right-hand side of eq. (2) (corrected), vectorised over leading axes."""
    gamma, chi, v = state[..., 3], state[..., 4], state[..., 5]
    phi, thrust, n = inputs[..., 0], inputs[..., 1], inputs[..., 2]
    m, rho, s_ref = params.mass_kg, params.air_density_kgpm3, params.wing_area_m2
    k = 1.0 / (math.pi * params.oswald_efficiency * params.span_m**2 / s_ref)
    c_l = 2.0 * n * m * G / (rho * s_ref * v**2)
    drag = 0.5 * rho * s_ref * v**2 * (params.cd0 + k * c_l**2)
    return np.stack([
        v * np.cos(gamma) * np.cos(chi),
        v * np.cos(gamma) * np.sin(chi),
        v * np.sin(gamma),
        G / v * (n * np.cos(phi) - np.cos(gamma)),
        G / v * n * np.sin(phi) / np.cos(gamma),
        (thrust - drag) / m - G * np.sin(gamma),
    ], axis=-1)


def flat_output_derivatives(params, state, inputs):
    """Velocity and acceleration of (x, y, z): d/dt of V (cos g cos c, cos g sin c, sin g)."""
    rates = eq2(params, state, inputs)
    gamma, chi, v = state[..., 3], state[..., 4], state[..., 5]
    g_dot, c_dot, v_dot = rates[..., 3], rates[..., 4], rates[..., 5]
    unit = np.stack([np.cos(gamma) * np.cos(chi), np.cos(gamma) * np.sin(chi), np.sin(gamma)],
                    axis=-1)
    d_unit_d_gamma = np.stack([-np.sin(gamma) * np.cos(chi), -np.sin(gamma) * np.sin(chi),
                               np.cos(gamma)], axis=-1)
    d_unit_d_chi = np.stack([-np.cos(gamma) * np.sin(chi), np.cos(gamma) * np.cos(chi),
                             np.zeros_like(chi)], axis=-1)
    acc = (v_dot[..., None] * unit
           + v[..., None] * (g_dot[..., None] * d_unit_d_gamma + c_dot[..., None] * d_unit_d_chi))
    return rates[..., :3], acc, rates


# --------------------------------------------------------------------------------------------
# round trip 1: eq. (2) integrated by SciPy -> flat output -> states and inputs
# --------------------------------------------------------------------------------------------

def schedule(t):
    """Smoothly time-varying inputs [phi, T, n].

    ``n cos(phi)`` is kept just below one: with the load factor as an input, n cos(phi) >= 1
    makes the model climb without bound (gamma_dot = g/V (n cos(phi) - cos(gamma)) > 0 for
    ever) until it stalls within 60 s; this schedule stays in 26-34 m/s and |gamma| < 4 deg.
    """
    t = np.asarray(t, dtype=float)
    phi = 0.4 * np.sin(0.1 * t)
    thrust = 12.0 + 3.0 * np.sin(0.05 * t)
    n = (0.998 + 0.01 * np.cos(0.07 * t)) / np.cos(phi)
    return np.stack([phi, thrust, n], axis=-1)


@pytest.fixture(scope="module")
def ode_run(params):
    x0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.2, 30.0])
    sol = solve_ivp(lambda t, y: eq2(params, y, schedule(t)), (0.0, 60.0), x0,
                    rtol=1e-10, atol=1e-10, dense_output=True)
    assert sol.success
    t = np.linspace(0.0, 60.0, 601)
    states = sol.sol(t).T
    inputs = schedule(t)
    return t, states, inputs


def test_round_trip_ode_to_flat_state(params, ode_run, impl):
    _, states, inputs = ode_run
    # the run really manoeuvres: banks both ways, turns by almost pi (the heading passes +pi,
    # where atan2 wraps), changes speed
    assert np.ptp(inputs[:, 0]) > 0.7 and np.ptp(states[:, 4]) > 2.5
    assert states[:, 4].max() > math.pi
    assert np.ptp(states[:, 5]) > 5.0 and np.all(states[:, 5] > 20.0)
    vel, acc, rates = flat_output_derivatives(params, states, inputs)
    fs = impl.flat_state(params, vel, acc)
    phi_err = np.abs(fs.bank_rad - inputs[:, 0]).max()
    n_err = np.abs(fs.load_factor - inputs[:, 2]).max()
    thrust_err = np.abs(fs.thrust_n - inputs[:, 1]).max()
    assert phi_err < 1e-6, phi_err
    assert n_err < 1e-6, n_err
    assert thrust_err < 1e-4, thrust_err
    np.testing.assert_allclose(fs.speed_mps, states[:, 5], rtol=1e-12)
    np.testing.assert_allclose(fs.flight_path_rad, states[:, 3], atol=1e-12)
    np.testing.assert_allclose(wrap(fs.heading_rad - states[:, 4]), 0.0, atol=1e-12)
    np.testing.assert_allclose(fs.speed_rate_mps2, rates[:, 5], atol=1e-10)
    np.testing.assert_allclose(fs.flight_path_rate_radps, rates[:, 3], atol=1e-10)
    np.testing.assert_allclose(fs.heading_rate_radps, rates[:, 4], atol=1e-10)
    # FlatState helpers and the unchecked fast path agree
    np.testing.assert_allclose(fs.inputs(), inputs, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(impl.flat_inputs(params, vel, acc), fs.inputs())
    rebuilt = fs.state(states[:, :3])
    assert rebuilt.shape == (601, 6)
    np.testing.assert_allclose(rebuilt[:, [0, 1, 2, 3, 5]], states[:, [0, 1, 2, 3, 5]],
                               rtol=1e-12, atol=1e-12)


def test_round_trip_positions_differentiate_to_flat_velocity(params, ode_run):
    """The dense solution's position is the integral of the velocity used above."""
    t, states, inputs = ode_run
    vel, _, _ = flat_output_derivatives(params, states, inputs)
    fs = flat_state(params, vel, np.zeros_like(vel))
    # dz/dt = V sin(gamma) from the dense output by central differences
    dz = np.gradient(states[:, 2], t, edge_order=2)
    np.testing.assert_allclose(dz[1:-1], (fs.speed_mps * np.sin(fs.flight_path_rad))[1:-1],
                               atol=1e-3)


def test_flat_derivatives_round_trip(params, impl):
    """State + inputs -> (vel, acc) by flat_derivatives -> flat_state gives them back."""
    rng = np.random.default_rng(11)
    count = 500
    states = np.column_stack([
        rng.uniform(-1e3, 1e3, (count, 3)), rng.uniform(-0.4, 0.4, count),
        rng.uniform(-math.pi, math.pi, count), rng.uniform(18.0, 40.0, count)])
    inputs = np.column_stack([rng.uniform(-1.2, 1.2, count), rng.uniform(0.0, 40.0, count),
                              rng.uniform(0.2, 3.0, count)])
    vel, acc = impl.flat_derivatives(params, states, inputs)
    vel_o, acc_o, _ = flat_output_derivatives(params, states, inputs)
    np.testing.assert_allclose(vel, vel_o, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(acc, acc_o, rtol=1e-12, atol=1e-11)
    fs = impl.flat_state(params, vel, acc)
    np.testing.assert_allclose(fs.speed_mps, states[:, 5], rtol=1e-12)
    np.testing.assert_allclose(fs.flight_path_rad, states[:, 3], atol=1e-12)
    np.testing.assert_allclose(wrap(fs.heading_rad - states[:, 4]), 0.0, atol=1e-12)
    np.testing.assert_allclose(fs.bank_rad, inputs[:, 0], atol=1e-10)
    np.testing.assert_allclose(fs.load_factor, inputs[:, 2], rtol=1e-10)
    np.testing.assert_allclose(fs.thrust_n, inputs[:, 1], atol=1e-9)
    # batch shape (27, 6) with (3,) broadcasting
    v27, a27 = impl.flat_derivatives(params, states[:27], inputs[0])
    assert v27.shape == a27.shape == (27, 3)


# --------------------------------------------------------------------------------------------
# round trip 2 (the converse): spline trajectory -> inputs -> forward integration
# --------------------------------------------------------------------------------------------

def fly_inputs_of_spline(params, grid, free, impl):
    """Inputs from flatness along a spline from level 30 m/s flight, then RK4 at 0.02 s."""
    initial = np.array([[30.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    p0 = np.array([0.0, 0.0, 1000.0])
    traj = grid.sample(p0, initial, free)
    fs = impl.flat_state(params, traj.velocity_mps, traj.acceleration_mps2)
    inputs = fs.inputs()
    assert np.all(np.isfinite(inputs))
    x0 = fs.state(traj.position_m)[0]
    np.testing.assert_allclose(x0, [0.0, 0.0, 1000.0, 0.0, 0.0, 30.0], atol=1e-12)
    dt = 0.02
    n_steps = round(grid.horizon_s / dt)
    t_mid = (np.arange(n_steps) + 0.5) * dt  # inputs interpolated linearly at step midpoints
    held = np.column_stack([np.interp(t_mid, grid.t_s, inputs[:, k]) for k in range(3)])
    flag = {"per_step": True} if impl.integrate is integrate else {}  # (the oracle: shapes)
    flown = impl.integrate(params, x0, held, dt, n_steps, **flag)
    at_grid = flown[np.round(grid.t_s / dt).astype(int)]
    np.testing.assert_allclose(at_grid[:, 5], fs.speed_mps, atol=1e-3)
    np.testing.assert_allclose(at_grid[:, 3], fs.flight_path_rad, atol=1e-4)
    np.testing.assert_allclose(wrap(at_grid[:, 4] - fs.heading_rad), 0.0, atol=1e-4)
    return traj, fs, np.linalg.norm(at_grid[:, :3] - traj.position_m, axis=1)


def test_spline_inputs_fly_the_spline(params, impl):
    """The paper's Bezier, 100 s horizon, 0.2 s grid: a gentle S-turn of ~110 m and a 30 m
    climb at ~30 m/s (random small free coefficients)."""
    grid = ProfileGrid(SplineBasis.bezier(6), 100.0, 0.2)
    rng = np.random.default_rng(7)
    free = np.column_stack([
        30.0 + rng.normal(0.0, 0.3, 4),                        # forward flight ~30 m/s
        np.array([4.0, 4.0, 0.0, 0.0]) + rng.normal(0.0, 0.2, 4),  # lateral S-turn
        np.array([1.05, 1.05, 0.0, 0.0]) + rng.normal(0.0, 0.05, 4),  # climb
    ])
    traj, _, error = fly_inputs_of_spline(params, grid, free, impl)
    offset = traj.position_m[-1] - traj.position_m[0]
    assert 80.0 < offset[1] < 150.0 and 20.0 < offset[2] < 40.0  # the intended manoeuvre
    assert error.max() < 0.5, error.max()
    # measured: about 3e-4 m, limited by the linear interpolation of the 0.2 s input samples
    assert error.max() < 5e-3, error.max()


def test_spline_inputs_fly_a_sharper_bspline_manoeuvre(params, impl):
    """Cubic B-spline (10 control points): a weave sweeping ~340 m sideways at up to ~12 deg
    of bank with a 100 m climb, thrust up to ~22 N."""
    grid = ProfileGrid(SplineBasis.open_uniform(10, 3), 100.0, 0.2)
    rng = np.random.default_rng(7)
    m = grid.n_free
    free = np.column_stack([30.0 + rng.normal(0.0, 0.3, m),
                            12.0 * np.sin(np.linspace(0.5, 2 * np.pi, m)) + rng.normal(0.0, 0.2, m),
                            np.r_[np.full(m - 2, 1.5), 0.0, 0.0]])
    traj, fs, error = fly_inputs_of_spline(params, grid, free, impl)
    assert np.ptp(traj.position_m[:, 1]) > 300.0
    assert np.abs(fs.bank_rad).max() > 0.17
    assert error.max() < 0.5, error.max()
    assert error.max() < 0.02, error.max()  # measured: about 7e-3 m


# --------------------------------------------------------------------------------------------
# Jacobians of the limited quantities
# --------------------------------------------------------------------------------------------

def random_flight_points(rng, count):
    speed = rng.uniform(15.0, 40.0, count)
    gamma = rng.uniform(-0.6, 0.6, count)
    chi = rng.uniform(-math.pi, math.pi, count)
    vel = speed[:, None] * np.column_stack([np.cos(gamma) * np.cos(chi),
                                            np.cos(gamma) * np.sin(chi), np.sin(gamma)])
    acc = rng.normal(0.0, 3.0, (count, 3))
    return vel, acc


def central_difference(fun, x, h):
    """d fun / d x for fun: (3,) -> (q,), returns (q, 3)."""
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_limited_quantities_values_equal_flat_state(params):
    rng = np.random.default_rng(5)
    vel, acc = random_flight_points(rng, 100)
    lq = limited_quantities(params, vel, acc)
    fs = flat_state(params, vel, acc)
    assert LIMITED_QUANTITIES == ("speed_mps", "flight_path_rad", "bank_rad", "load_factor",
                                  "thrust_n") == AircraftLimits.names()
    assert lq.values.shape == (100, 5)
    for j, name in enumerate(LIMITED_QUANTITIES):
        np.testing.assert_allclose(lq.values[:, j], getattr(fs, name), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(lq.heading_rad, fs.heading_rad, atol=1e-15)
    # and the NumPy version of both agrees (values and Jacobians)
    ref = oracle.limited_quantities(params, vel, acc)
    np.testing.assert_allclose(lq.values, ref.values, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lq.d_velocity, ref.d_velocity, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lq.d_acceleration, ref.d_acceleration, rtol=1e-9, atol=1e-12)
    bare = limited_quantities(params, vel, acc, jacobian=False)
    np.testing.assert_array_equal(bare.values, lq.values)
    assert bare.d_velocity.shape == (0,)


def test_limited_quantities_jacobians_equal_finite_differences(params):
    rng = np.random.default_rng(6)
    vel, acc = random_flight_points(rng, 40)
    lq = limited_quantities(params, vel, acc)
    assert lq.d_velocity.shape == lq.d_acceleration.shape == (40, 5, 3)
    assert lq.d_heading_d_velocity.shape == (40, 3)
    worst = 0.0
    for i in range(40):
        def of_vel(v, i=i):
            return limited_quantities(params, v, acc[i], jacobian=False).values

        def of_acc(a, i=i):
            return limited_quantities(params, vel[i], a, jacobian=False).values

        def heading(v, i=i):
            return np.atleast_1d(limited_quantities(params, v, acc[i], jacobian=False)
                                 .heading_rad)

        for analytic, numeric in (
                (lq.d_velocity[i], central_difference(of_vel, vel[i], 1e-4)),
                (lq.d_acceleration[i], central_difference(of_acc, acc[i], 1e-4)),
                (lq.d_heading_d_velocity[i][None], central_difference(heading, vel[i], 1e-4))):
            for row_a, row_n in zip(analytic, numeric, strict=True):
                scale = max(np.abs(row_n).max(), 1e-3)
                rel = np.abs(row_a - row_n).max() / scale
                worst = max(worst, rel)
                assert rel < 1e-6, (i, row_a, row_n)
    # the speed and flight path do not depend on the acceleration
    np.testing.assert_array_equal(lq.d_acceleration[:, :2], 0.0)
    assert worst < 1e-6


def test_jacobians_broadcast_over_a_grid(params):
    rng = np.random.default_rng(8)
    vel, acc = random_flight_points(rng, 12)
    lq = limited_quantities(params, vel.reshape(3, 4, 3), acc.reshape(3, 4, 3))
    flat = limited_quantities(params, vel, acc)
    assert lq.values.shape == (3, 4, 5) and lq.d_velocity.shape == (3, 4, 5, 3)
    np.testing.assert_allclose(lq.d_velocity.reshape(12, 5, 3), flat.d_velocity, rtol=1e-14)
    np.testing.assert_allclose(lq.d_acceleration.reshape(12, 5, 3), flat.d_acceleration,
                               rtol=1e-14)


# --------------------------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------------------------

def test_cruise(params, impl):
    fs = impl.flat_state(params, np.array([30.0, 0.0, 0.0]), np.zeros(3))
    assert float(fs.load_factor) == pytest.approx(1.0, rel=1e-14)
    assert float(fs.bank_rad) == 0.0
    assert float(fs.flight_path_rad) == 0.0 and float(fs.heading_rad) == 0.0
    assert float(fs.speed_mps) == pytest.approx(30.0, rel=1e-14)
    assert float(fs.thrust_n) == pytest.approx(float(params.drag_n(30.0, 1.0)), rel=1e-13)
    assert float(fs.thrust_n) == pytest.approx(13.4, abs=0.05)
    # a steady straight climb at 5 deg: T = D(V, cos(gamma)) + m g sin(gamma)
    gamma = 5 * math.pi / 180
    fs = impl.flat_state(params, 30.0 * np.array([0.0, math.cos(gamma), math.sin(gamma)]),
                         np.zeros(3))
    assert float(fs.heading_rad) == pytest.approx(math.pi / 2, rel=1e-14)
    assert float(fs.flight_path_rad) == pytest.approx(gamma, rel=1e-13)
    assert float(fs.load_factor) == pytest.approx(math.cos(gamma), rel=1e-13)
    assert float(fs.thrust_n) == pytest.approx(
        float(params.drag_n(30.0, math.cos(gamma))) + 13.5 * G * math.sin(gamma), rel=1e-13)


@pytest.mark.parametrize("radius_m", [150.0, 400.0, -250.0])
def test_coordinated_level_turn(params, radius_m, impl):
    speed = 30.0
    fs = impl.flat_state(params, np.array([speed, 0.0, 0.0]),
                         np.array([0.0, speed**2 / radius_m, 0.0]))
    phi = math.atan(speed**2 / (G * radius_m))
    assert float(fs.bank_rad) == pytest.approx(phi, rel=1e-13)
    assert float(fs.load_factor) == pytest.approx(1.0 / math.cos(phi), rel=1e-13)
    assert float(fs.heading_rate_radps) == pytest.approx(speed / radius_m, rel=1e-13)
    assert float(fs.flight_path_rate_radps) == pytest.approx(0.0, abs=1e-14)
    assert float(fs.speed_rate_mps2) == pytest.approx(0.0, abs=1e-14)
    assert float(fs.thrust_n) == pytest.approx(
        float(params.drag_n(speed, 1.0 / math.cos(phi))), rel=1e-13)


# --------------------------------------------------------------------------------------------
# degenerate and invalid input
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("vel", "acc"), [
    ((0.0, 0.0, 30.0), (0.0, 0.0, 0.0)),     # vertical climb
    ((0.0, 0.0, -30.0), (1.0, -2.0, 3.0)),   # vertical dive, accelerating
    ((1e-9, -1e-9, 30.0), (0.5, 0.5, 0.0)),  # almost vertical
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),      # V = 0
    ((0.0, 0.0, 0.0), (1.0, 2.0, -3.0)),
])
def test_degenerate_points_stay_finite(params, vel, acc):
    fs = flat_state(params, vel, acc)
    for name, value in vars(fs).items():
        assert np.all(np.isfinite(value)), name
    lq = limited_quantities(params, np.array(vel), np.array(acc))
    for name, value in lq._asdict().items():
        assert np.all(np.isfinite(value)), name
    assert np.all(np.isfinite(flat_inputs(params, np.array(vel), np.array(acc))))
    if vel[2] > 0 and vel[0] == 0:
        assert float(fs.flight_path_rad) == pytest.approx(math.pi / 2, abs=1e-6)
        assert float(fs.speed_mps) == pytest.approx(30.0, rel=1e-12)


@pytest.mark.parametrize(("vel", "acc", "name"), [
    ((np.nan, 0.0, 0.0), (0.0, 0.0, 0.0), "velocity_mps"),
    ((30.0, np.inf, 0.0), (0.0, 0.0, 0.0), "velocity_mps"),
    ((30.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), "velocity_mps"),
    (30.0, (0.0, 0.0, 0.0), "velocity_mps"),
    ((30.0, 0.0, 0.0), (0.0, np.nan, 0.0), "acceleration_mps2"),
    ((30.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "acceleration_mps2"),
    ((30.0, 0.0, 0.0), np.zeros((2, 2)), "acceleration_mps2"),
])
def test_bad_input_is_named(params, vel, acc, name):
    with pytest.raises(ValueError, match=rf"^{name}"):
        flat_state(params, vel, acc)


def test_broadcasting_of_flat_state(params):
    vel = np.array([[30.0, 0.0, 0.0], [0.0, 25.0, 1.0]])
    fs = flat_state(params, vel, np.zeros(3))
    assert fs.bank_rad.shape == (2,)
    fs = flat_state(params, vel[:, None, :], np.zeros((4, 3)))
    assert fs.thrust_n.shape == (2, 4)


# --------------------------------------------------------------------------------------------
# the package (compiled kernels) against the NumPy version it replaced
# --------------------------------------------------------------------------------------------

def assert_close_per_field(got, want, rtol=1e-9):
    """Equal to ``rtol`` relative to each field's magnitude over the sample; returns the worst."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    scale = max(float(np.abs(want).max()), 1e-300)
    worst = float(np.abs(got - want).max()) / scale
    assert worst <= rtol, worst
    return worst


CORNERS = (np.array([[0.0, 0.0, 30.0], [1e-9, -1e-9, -30.0], [0.0, 0.0, 0.0]]),
           np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [1.0, 2.0, -3.0]]))
"""Vertical, almost vertical and zero-speed flight: velocities and accelerations."""


@pytest.mark.parametrize("wind", [None, np.array([4.0, -7.0, 0.5])])
def test_flat_state_matches_the_numpy_version(params, wind):
    """Velocities of 15-40 m/s in every direction up to +-0.6 rad of climb, accelerations up to
    about 1 g: every field to 1e-9 of its magnitude (measured: at most 5e-16)."""
    rng = np.random.default_rng(21)
    vel, acc = random_flight_points(rng, 2000)
    acc *= 3.0
    fs = flat_state(params, vel, acc, wind)
    ref = oracle.flat_state(params, vel, acc, wind)
    worst = max(assert_close_per_field(getattr(fs, f), getattr(ref, f))
                for f in FlatState.__dataclass_fields__)
    assert worst < 1e-14
    # at the corners the heading rate is q_h / V_h there and (g / V) n sin(phi) / cos(gamma)
    # here, cos(gamma) ~ 3e-8: agreement to 3e-9 (values a fixed-wing never needs); the rest
    # as above
    fs, ref = flat_state(params, *CORNERS, wind), oracle.flat_state(params, *CORNERS, wind)
    for f in FlatState.__dataclass_fields__:
        assert np.all(np.isfinite(getattr(fs, f))), f
        assert_close_per_field(getattr(fs, f), getattr(ref, f),
                               rtol=1e-8 if f == "heading_rate_radps" else 1e-12)
    np.testing.assert_allclose(flat_inputs(params, vel, acc, wind),
                               oracle.flat_inputs(params, vel, acc, wind), rtol=1e-12,
                               atol=1e-12)
    # every field of the private core too (splinecas.bench.peers reads it)
    vel, acc = np.vstack([vel, CORNERS[0]]), np.vstack([acc, CORNERS[1]])
    k = flatness._core(params, vel, acc, wind)
    k_ref = oracle.core(params, oracle._air(vel, wind), acc)
    for name in k._fields:
        assert_close_per_field(getattr(k, name), getattr(k_ref, name), rtol=1e-13)


def test_flat_state_shapes_match_the_numpy_version(params):
    """Broadcast batch shapes, and one point gives NumPy scalars as before."""
    rng = np.random.default_rng(22)
    vel, acc = random_flight_points(rng, 12)
    for v, a in ((vel.reshape(3, 4, 3), acc.reshape(3, 4, 3)), (vel[:, None, :], acc[:5]),
                 (vel[0], acc[0]), (vel[0], acc)):
        fs, ref = flat_state(params, v, a), oracle.flat_state(params, v, a)
        for f in FlatState.__dataclass_fields__:
            got, want = getattr(fs, f), getattr(ref, f)
            assert np.shape(got) == np.shape(want), f
            assert np.ndim(got) or isinstance(got, np.floating), f
            assert_close_per_field(got, want)
    assert flat_state(params, np.zeros((0, 3)), np.zeros((0, 3))).thrust_n.shape == (0,)


@pytest.mark.parametrize("wind", [None, np.array([-3.0, 5.0, 1.0])])
def test_flat_derivatives_match_the_numpy_version(params, wind):
    rng = np.random.default_rng(23)
    count = 300
    states = np.column_stack([
        rng.uniform(-1e3, 1e3, (count, 3)), rng.uniform(-0.6, 0.6, count),
        rng.uniform(-4.0, 4.0, count), rng.uniform(15.0, 40.0, count)])
    inputs = np.column_stack([rng.uniform(-1.4, 1.4, count), rng.uniform(0.0, 40.0, count),
                              rng.uniform(0.0, 3.0, count)])
    for x, u in ((states, inputs), (states[:7], inputs[0]), (states[0], inputs[0]),
                 (states[:4, None, :], inputs[:5])):
        vel, acc = flat_derivatives(params, x, u, wind)
        vel_ref, acc_ref = oracle.flat_derivatives(params, x, u, wind)
        assert vel.shape == vel_ref.shape and acc.shape == acc_ref.shape
        assert_close_per_field(vel, vel_ref, rtol=1e-12)
        assert_close_per_field(acc, acc_ref, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# the compiled loops are recompiled when a kernel they call changes
# --------------------------------------------------------------------------------------------

def test_batch_loops_recompile_when_kernels_change(tmp_path):
    """Numba's disk cache tracks only the file of the cached function; the batch loops are
    keyed on ``kernels.py`` too, so an edited kernel reaches them (in a copy of the package,
    three processes: compile, recompile after editing ``kernels._derivative``, load)."""
    copy = tmp_path / "splinecas"
    shutil.copytree(Path(splinecas.__file__).parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__", "scenarios"))
    code = ("import numpy as np\n"
            "from splinecas.aircraft import aerosonde, derivative\n"
            "d = derivative(aerosonde(), np.array([0, 0, 0, 0.1, 0.2, 30.0]),"
            " np.array([0.1, 13.0, 1.0]))\n"
            "print(repr(float(d[2])))\n")

    def run():
        done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                              text=True, timeout=300,
                              env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
        assert done.returncode == 0, done.stderr
        return float(done.stdout), done.stderr

    z_dot, first = run()
    assert z_dot == pytest.approx(30.0 * math.sin(0.1), rel=1e-14)
    assert "splinecas: compiling the batch loop derivative_rows" in first
    source = copy / "kernels.py"
    text = source.read_text()
    assert text.count("v * sin_g,") == 1
    source.write_text(text.replace("v * sin_g,", "v * sin_g + 1.0,"))
    changed, second = run()
    assert changed == pytest.approx(z_dot + 1.0, rel=1e-14)
    assert "derivative_rows" in second
    again, third = run()
    assert again == changed and "compiling" not in third
