"""Tests for splinecas.aircraft against independent oracles.

Oracles: the published Aerosonde values and the drag polar worked out by hand (docs/errata.md),
eq. (2) with the corrected flight-path row written out again here, SciPy's ``solve_ivp`` at
``rtol = 1e-10`` and the closed-form steady coordinated turn (radius ``V^2 / (g tan(phi))``).

The package computes the dynamics through the compiled kernels; the vectorised NumPy version
it replaced lives on in ``tests/reference_impl.py``. The oracle tests of ``derivative``,
``rk4_step`` and ``integrate`` run on both (fixture ``impl``), and the package is held to the
NumPy version to 1e-9 relative.

The last section holds regression tests for integrate() defects found while writing this file.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import reference_impl as oracle
from scipy.integrate import solve_ivp

from splinecas.aircraft import (
    GRAVITY_MPS2,
    AircraftLimits,
    AircraftParams,
    aerosonde,
    derivative,
    get_preset,
    integrate,
    preset_names,
    rk4_step,
)
from splinecas.aircraft import integrate as splinecas_integrate

DEG = math.pi / 180.0


# --------------------------------------------------------------------------------------------
# oracle: eq. (2), corrected flight-path row, written out by hand
# --------------------------------------------------------------------------------------------

def eq2_rhs(params: AircraftParams, state, inputs):
    """x_dot of eq. (2) (docs/errata.md: gamma_dot uses cos(gamma)) for one state, plain math."""
    _, _, _, gamma, chi, speed = (float(v) for v in state)
    phi, thrust, n = (float(v) for v in inputs)
    g, m = params.gravity_mps2, params.mass_kg
    rho, s_ref = params.air_density_kgpm3, params.wing_area_m2
    aspect = params.span_m**2 / s_ref
    k = 1.0 / (math.pi * params.oswald_efficiency * aspect)
    c_l = 2.0 * n * m * g / (rho * s_ref * speed**2)
    c_d = params.cd0 + k * c_l**2
    drag = 0.5 * rho * s_ref * c_d * speed**2
    return np.array([
        speed * math.cos(gamma) * math.cos(chi),
        speed * math.cos(gamma) * math.sin(chi),
        speed * math.sin(gamma),
        g / speed * (n * math.cos(phi) - math.cos(gamma)),
        g / speed * n * math.sin(phi) / math.cos(gamma),
        (thrust - drag) / m - g * math.sin(gamma),
    ])


def random_states(rng, count):
    return np.column_stack([
        rng.uniform(-500, 500, count), rng.uniform(-500, 500, count),
        rng.uniform(500, 1500, count), rng.uniform(-0.4, 0.4, count),
        rng.uniform(-math.pi, math.pi, count), rng.uniform(18.0, 35.0, count),
    ])


def random_inputs(rng, count):
    return np.column_stack([rng.uniform(-0.8, 0.8, count), rng.uniform(0.0, 30.0, count),
                            rng.uniform(0.0, 3.0, count)])


@pytest.fixture(scope="module")
def params():
    return aerosonde()


IMPLEMENTATIONS = {
    "package": SimpleNamespace(derivative=derivative, rk4_step=rk4_step, integrate=integrate),
    "numpy-oracle": SimpleNamespace(derivative=oracle.derivative, rk4_step=oracle.rk4_step,
                                    integrate=oracle.integrate),
}


@pytest.fixture(params=sorted(IMPLEMENTATIONS))
def impl(request):
    """The package's dynamics (compiled kernels) or the NumPy reference version."""
    return IMPLEMENTATIONS[request.param]


# --------------------------------------------------------------------------------------------
# parameters and derived quantities
# --------------------------------------------------------------------------------------------

def test_aerosonde_published_values(params):
    assert params.name == "aerosonde"
    assert params.mass_kg == 13.5
    assert params.wing_area_m2 == 0.55
    assert params.span_m == 2.8956
    assert params.cd0 == 0.0434
    assert params.oswald_efficiency == 0.9
    assert params.air_density_kgpm3 == 1.1116
    assert params.gravity_mps2 == GRAVITY_MPS2 == 9.81
    lim = params.limits
    assert lim.speed_mps == (20.0, 33.0)
    assert lim.flight_path_rad == pytest.approx((-15 * DEG, 15 * DEG), rel=1e-15)
    assert lim.bank_rad == pytest.approx((-30 * DEG, 30 * DEG), rel=1e-15)
    assert lim.load_factor == (0.0, 2.5)
    assert lim.thrust_n == (0.0, 22.0)
    np.testing.assert_array_equal(lim.input_low, [-30 * DEG, 0.0, 0.0])
    np.testing.assert_array_equal(lim.input_high, [30 * DEG, 22.0, 2.5])
    assert lim.as_array().shape == (5, 2)
    np.testing.assert_array_equal(lim.as_array()[:, 0],
                                  [getattr(lim, f)[0] for f in AircraftLimits.names()])


def test_derived_aerodynamics_match_hand_calculation(params):
    aspect = 2.8956**2 / 0.55
    assert params.aspect_ratio == pytest.approx(aspect, rel=1e-14)
    assert params.aspect_ratio == pytest.approx(15.24, abs=5e-3)
    k = 1.0 / (math.pi * 0.9 * aspect)
    assert params.induced_drag_factor == pytest.approx(k, rel=1e-14)
    assert params.induced_drag_factor == pytest.approx(0.0232, abs=5e-5)
    # cruise at 30 m/s, n = 1 (docs/errata.md: C_L about 0.48, drag about 13.4 N)
    c_l = 2 * 13.5 * 9.81 / (1.1116 * 0.55 * 30.0**2)
    assert c_l == pytest.approx(0.48, abs=5e-3)
    drag = 0.5 * 1.1116 * 0.55 * 30.0**2 * (0.0434 + k * c_l**2)
    assert float(params.drag_n(30.0, 1.0)) == pytest.approx(drag, rel=1e-13)
    assert float(params.drag_n(30.0, 1.0)) == pytest.approx(13.4, abs=0.05)
    # vectorised and the induced part scales with n^2
    speeds = np.array([20.0, 25.0, 30.0, 33.0])
    d0 = params.drag_n(speeds, 0.0)
    np.testing.assert_allclose(d0, 0.5 * 1.1116 * 0.55 * speeds**2 * 0.0434, rtol=1e-14)
    np.testing.assert_allclose(params.drag_n(speeds, 2.0) - d0,
                               4.0 * (params.drag_n(speeds, 1.0) - d0), rtol=1e-12)


def test_cruise_is_an_equilibrium(params, impl):
    drag = float(params.drag_n(30.0, 1.0))
    d = impl.derivative(params, np.array([10.0, -5.0, 1000.0, 0.0, 0.7, 30.0]),
                   np.array([0.0, drag, 1.0]))
    np.testing.assert_allclose(d[:3], [30 * math.cos(0.7), 30 * math.sin(0.7), 0.0],
                               atol=1e-13)
    np.testing.assert_allclose(d[3:], 0.0, atol=1e-13)


# --------------------------------------------------------------------------------------------
# derivative: eq. (2) and shapes
# --------------------------------------------------------------------------------------------

def test_derivative_equals_eq2_written_by_hand(params, impl):
    rng = np.random.default_rng(1)
    states, inputs = random_states(rng, 200), random_inputs(rng, 200)
    got = impl.derivative(params, states, inputs)
    assert got.shape == (200, 6)
    expected = np.array([eq2_rhs(params, s, u) for s, u in zip(states, inputs, strict=True)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    # single (unbatched) call gives the same rows
    for i in range(5):
        np.testing.assert_allclose(impl.derivative(params, states[i], inputs[i]), expected[i],
                                   rtol=1e-12, atol=1e-12)


def test_derivative_uses_other_parameters(params, impl):
    heavy = params.with_overrides(mass_kg=20.0, air_density_kgpm3=0.9, cd0=0.05)
    rng = np.random.default_rng(2)
    states, inputs = random_states(rng, 20), random_inputs(rng, 20)
    expected = np.array([eq2_rhs(heavy, s, u) for s, u in zip(states, inputs, strict=True)])
    np.testing.assert_allclose(impl.derivative(heavy, states, inputs), expected, rtol=1e-12,
                               atol=1e-12)


def test_derivative_batch_and_broadcasting(params, impl):
    derivative, rk4_step = impl.derivative, impl.rk4_step
    rng = np.random.default_rng(3)
    states, inputs = random_states(rng, 27), random_inputs(rng, 27)
    batch = derivative(params, states, inputs)
    assert batch.shape == (27, 6)
    # one state, 27 inputs
    one = derivative(params, states[0], inputs)
    assert one.shape == (27, 6)
    for i in range(27):
        np.testing.assert_allclose(one[i], eq2_rhs(params, states[0], inputs[i]), rtol=1e-12,
                                   atol=1e-12)
    # 27 states, one input
    held = derivative(params, states, inputs[0])
    assert held.shape == (27, 6)
    np.testing.assert_allclose(held[5], eq2_rhs(params, states[5], inputs[0]), rtol=1e-12,
                               atol=1e-12)
    # outer product (4, 1, 6) x (5, 3) -> (4, 5, 6)
    grid = derivative(params, states[:4, None, :], inputs[:5])
    assert grid.shape == (4, 5, 6)
    np.testing.assert_allclose(grid[2, 3], eq2_rhs(params, states[2], inputs[3]), rtol=1e-12,
                               atol=1e-12)
    # rk4_step keeps the broadcast shape
    assert rk4_step(params, states[:4, None, :], inputs[:5], 0.1).shape == (4, 5, 6)


# --------------------------------------------------------------------------------------------
# integration against solve_ivp
# --------------------------------------------------------------------------------------------

BLOCK_S = 1.0  # inputs are constant over each 1 s block


def block_inputs(t_s):
    """Piecewise-constant manoeuvre: the input on [k, k+1) is a smooth function of k."""
    k = np.floor(np.asarray(t_s, dtype=float) / BLOCK_S + 1e-9)
    phi = 0.45 * np.sin(0.13 * k)
    # n cos(phi) slightly below one: with the load factor as an input the point-mass model
    # has an unstable climb branch (gamma_dot = g/V (1 - cos(gamma)) >= 0 at n cos(phi) = 1),
    # so the manoeuvre is kept on the stable, gently descending side.
    return np.stack([phi, 11.0 + 3.0 * np.sin(0.07 * k + 0.3),
                     (0.997 + 0.01 * np.sin(0.11 * k)) / np.cos(phi)], axis=-1)


STATE0 = np.array([10.0, -20.0, 1000.0, -0.03, 0.4, 28.0])


def reference_run(params, duration_s):
    """solve_ivp (DOP853, rtol = atol = 1e-10) block by block, states at whole seconds."""
    states = [STATE0.copy()]
    x = STATE0.copy()
    for k in range(round(duration_s / BLOCK_S)):
        u = block_inputs(k * BLOCK_S)
        sol = solve_ivp(lambda _t, y, u=u: eq2_rhs(params, y, u), (0.0, BLOCK_S), x,
                        method="DOP853", rtol=1e-10, atol=1e-10)
        assert sol.success
        x = sol.y[:, -1]
        states.append(x)
    return np.array(states)


@pytest.fixture(scope="module")
def reference_60s(params):
    return reference_run(params, 60.0)


def rk4_run(params, dt_s, duration_s, integrate=integrate):
    n_steps = round(duration_s / dt_s)
    t_start = np.arange(n_steps) * dt_s
    # (the package's integrate is told the inputs are per step; the oracle reads the shapes)
    flag = {"per_step": True} if integrate is splinecas_integrate else {}
    out = integrate(params, STATE0, block_inputs(t_start), dt_s, n_steps, **flag)
    assert out.shape == (n_steps + 1, 6)
    per_block = round(BLOCK_S / dt_s)
    return out[::per_block]


def test_integrate_matches_solve_ivp(params, reference_60s, impl):
    rk4 = rk4_run(params, 0.05, 60.0, impl.integrate)
    assert rk4.shape == reference_60s.shape == (61, 6)
    position_error = np.linalg.norm(rk4[:, :3] - reference_60s[:, :3], axis=1).max()
    assert position_error < 1e-3
    np.testing.assert_allclose(rk4[:, 3:], reference_60s[:, 3:], atol=1e-6)
    # the manoeuvre really turned, climbed and changed speed
    assert np.ptp(reference_60s[:, 4]) > 1.0
    assert np.ptp(reference_60s[:, 2]) > 10.0
    assert np.ptp(reference_60s[:, 5]) > 2.0


def test_rk4_is_fourth_order(params, reference_60s, impl):
    errors = []
    for dt in (0.5, 0.25, 0.125):
        rk4 = rk4_run(params, dt, 60.0, impl.integrate)
        errors.append(np.abs(rk4 - reference_60s).max())
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for r in ratios:
        assert 12.0 < r < 20.0, (errors, ratios)
    assert errors[2] > 1e-9  # well above the reference's own error (about 1e-11 here)


def test_rk4_step_is_classical_runge_kutta(params, impl):
    rk4_step, integrate = impl.rk4_step, impl.integrate
    rng = np.random.default_rng(4)
    x, u, h = random_states(rng, 1)[0], random_inputs(rng, 1)[0], 0.3
    k1 = eq2_rhs(params, x, u)
    k2 = eq2_rhs(params, x + 0.5 * h * k1, u)
    k3 = eq2_rhs(params, x + 0.5 * h * k2, u)
    k4 = eq2_rhs(params, x + h * k3, u)
    np.testing.assert_allclose(rk4_step(params, x, u, h), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4),
                               rtol=1e-13, atol=1e-12)
    assert integrate(params, x, u, h, 0).shape == (1, 6)
    np.testing.assert_array_equal(integrate(params, x, u, h, 0)[0], x)


def test_batch_of_27_equals_single_runs(params, impl):
    integrate = impl.integrate
    # three levels per input (eq. 36 style): rows low / cruise / high, columns phi, T, n;
    # moderate levels so that every candidate stays finite over the 10 s run
    levels = np.array([[-0.4, 6.0, 0.9], [0.0, float(params.drag_n(30.0, 1.0)), 1.0],
                       [0.4, 22.0, 1.2]])
    inputs = np.array([[levels[i, 0], levels[j, 1], levels[k, 2]]
                       for i in range(3) for j in range(3) for k in range(3)])
    states = np.tile(np.array([0.0, 0.0, 1000.0, 0.0, 0.2, 30.0]), (27, 1))
    batch = integrate(params, states, inputs, 0.05, 200)
    assert batch.shape == (201, 27, 6)
    assert np.all(np.isfinite(batch))
    assert np.unique(batch[-1].round(6), axis=0).shape[0] == 27  # 27 different outcomes
    for i in range(27):
        single = integrate(params, states[i], inputs[i], 0.05, 200)
        np.testing.assert_allclose(batch[:, i], single, rtol=1e-14, atol=1e-12)
    # per-step inputs for a batch: shape (n_steps, 27, 3)
    per_step = np.broadcast_to(inputs, (200, 27, 3))
    flag = {"per_step": True} if integrate is splinecas_integrate else {}
    np.testing.assert_allclose(integrate(params, states, per_step, 0.05, 200, **flag), batch,
                               rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("bank_deg", [10.0, -25.0, 30.0])
def test_steady_level_turn_is_a_circle(params, bank_deg, impl):
    phi = bank_deg * DEG
    speed, chi0 = 30.0, 0.3
    n = 1.0 / math.cos(phi)
    thrust = float(params.drag_n(speed, n))
    radius = speed**2 / (GRAVITY_MPS2 * math.tan(abs(phi)))
    period = 2 * math.pi * radius / speed
    dt = period / 4000
    x0 = np.array([100.0, 200.0, 1000.0, 0.0, chi0, speed])
    out = impl.integrate(params, x0, np.array([phi, thrust, n]), dt, 4000)
    side = math.copysign(1.0, phi)  # positive bank turns towards +chi (left of +x seen from +z)
    center = x0[:2] + side * radius * np.array([-math.sin(chi0), math.cos(chi0)])
    distance = np.linalg.norm(out[:, :2] - center, axis=1)
    np.testing.assert_allclose(distance, radius, rtol=1e-9)
    np.testing.assert_allclose(out[:, 2], 1000.0, atol=1e-8)
    np.testing.assert_allclose(out[:, 3], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[:, 5], speed, rtol=1e-12)
    # heading rate g tan(phi) / V and back at the start after one period
    np.testing.assert_allclose(out[-1, 4] - chi0, side * 2 * math.pi, rtol=1e-10)
    np.testing.assert_allclose(out[-1, :3], x0[:3], atol=1e-6 * radius)


# --------------------------------------------------------------------------------------------
# presets, overrides and validation
# --------------------------------------------------------------------------------------------

def test_presets(params):
    assert "aerosonde" in preset_names()
    assert get_preset("aerosonde") == params
    with pytest.raises(ValueError, match=r"unknown preset 'cessna'.*aerosonde"):
        get_preset("cessna")


def test_with_overrides(params):
    changed = params.with_overrides(mass_kg=11.0, limits={"bank_rad": (-0.6, 0.6)})
    assert changed.mass_kg == 11.0
    assert changed.limits.bank_rad == (-0.6, 0.6)
    for name in ("speed_mps", "flight_path_rad", "load_factor", "thrust_n"):
        assert getattr(changed.limits, name) == getattr(params.limits, name)
    assert changed.wing_area_m2 == params.wing_area_m2
    # the original is untouched (frozen)
    assert params.mass_kg == 13.5
    assert params.limits.bank_rad == pytest.approx((-30 * DEG, 30 * DEG))
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.mass_kg = 1.0  # type: ignore[misc]
    # the dynamics use the new mass: induced drag scales with the weight squared
    d0 = 0.5 * 1.1116 * 0.55 * 900 * 0.0434
    np.testing.assert_allclose(float(changed.drag_n(30.0, 1.0)) - d0,
                               (11.0 / 13.5) ** 2 * (float(params.drag_n(30.0, 1.0)) - d0),
                               rtol=1e-12)
    x, u = np.array([0, 0, 0, 0.1, 0.0, 25.0]), np.array([0.2, 10.0, 1.2])
    np.testing.assert_allclose(derivative(changed, x, u), eq2_rhs(changed, x, u), rtol=1e-12)
    # limits may also be a whole AircraftLimits
    new_limits = dataclasses.replace(params.limits, thrust_n=(0.0, 30.0))
    assert params.with_overrides(limits=new_limits).limits.thrust_n == (0.0, 30.0)
    with pytest.raises(ValueError, match=r"^limits\.bank_rad"):
        params.with_overrides(limits={"bank_rad": (0.6, -0.6)})


@pytest.mark.parametrize("field", ["mass_kg", "wing_area_m2", "span_m", "cd0",
                                   "oswald_efficiency", "air_density_kgpm3", "gravity_mps2"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_params_reject_non_positive_or_non_finite(params, field, value):
    with pytest.raises(ValueError, match=rf"^{field}"):
        params.with_overrides(**{field: value})


def test_params_reject_bad_limits_object(params):
    with pytest.raises(ValueError, match=r"^limits"):
        dataclasses.replace(params, limits=((0, 1),) * 5)


LIMITS_OK = dict(speed_mps=(20.0, 33.0), flight_path_rad=(-0.2, 0.2), bank_rad=(-0.5, 0.5),
                 load_factor=(0.0, 2.5), thrust_n=(0.0, 22.0))


@pytest.mark.parametrize(("field", "value"), [
    ("speed_mps", (30.0, 30.0)),          # low == high
    ("speed_mps", (33.0, 20.0)),          # low > high
    ("bank_rad", (0.5, -0.5)),
    ("thrust_n", (0.0, float("nan"))),
    ("load_factor", (0.0, 1.0, 2.0)),     # not a pair
    ("speed_mps", (0.0, 30.0)),           # non-positive stall side
    ("flight_path_rad", (-0.2, 1.6)),     # beyond +90 deg
    ("flight_path_rad", (-math.pi, 0.2)),  # beyond -90 deg
    ("bank_rad", (-1.6, 0.5)),
])
def test_limits_validation(field, value):
    AircraftLimits(**LIMITS_OK)  # the baseline is valid
    with pytest.raises(ValueError, match=rf"^limits\.{field}"):
        AircraftLimits(**{**LIMITS_OK, field: value})


@pytest.mark.parametrize(("field", "value"), [("load_factor", (-0.5, 2.5)),
                                              ("thrust_n", (-1.0, 22.0))])
def test_limits_reject_negative_load_factor_and_thrust(field, value):
    with pytest.raises(ValueError, match=r"^limits"):
        AircraftLimits(**{**LIMITS_OK, field: value})


GOOD_STATE = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
GOOD_INPUT = np.array([0.0, 13.4, 1.0])


@pytest.mark.parametrize(("state0", "inputs", "dt", "n_steps", "name"), [
    (GOOD_STATE[:5], GOOD_INPUT, 0.1, 3, "state0"),                   # shape (5,)
    (np.float64(1.0), GOOD_INPUT, 0.1, 3, "state0"),                  # scalar
    (np.where(np.arange(6) == 2, np.nan, GOOD_STATE), GOOD_INPUT, 0.1, 3, "state0"),
    (np.where(np.arange(6) == 0, np.inf, GOOD_STATE), GOOD_INPUT, 0.1, 3, "state0"),
    (np.where(np.arange(6) == 5, 0.0, GOOD_STATE), GOOD_INPUT, 0.1, 3, "state0"),  # V = 0
    (GOOD_STATE, GOOD_INPUT[:2], 0.1, 3, "inputs"),                   # shape (2,)
    (GOOD_STATE, np.array([np.nan, 13.4, 1.0]), 0.1, 3, "inputs"),
    (GOOD_STATE, GOOD_INPUT, 0.0, 3, "dt_s"),
    (GOOD_STATE, GOOD_INPUT, -0.1, 3, "dt_s"),
    (GOOD_STATE, GOOD_INPUT, float("nan"), 3, "dt_s"),
    (GOOD_STATE, GOOD_INPUT, float("inf"), 3, "dt_s"),
    (GOOD_STATE, GOOD_INPUT, 0.1, -1, "n_steps"),
    (GOOD_STATE, GOOD_INPUT, 0.1, 2.5, "n_steps"),
])
def test_integrate_validation(params, state0, inputs, dt, n_steps, name):
    with pytest.raises(ValueError, match=rf"^{name}"):
        integrate(params, state0, inputs, dt, n_steps)


# --------------------------------------------------------------------------------------------
# regressions: defects found while writing this file (fixed in src by the lead meanwhile)
# --------------------------------------------------------------------------------------------

def test_integrate_incompatible_batch_shapes_raise_named_error(params):
    """27 states with 5 held input sets cannot broadcast: a ValueError naming ``inputs``.

    (Before the fix NumPy raised "operands could not be broadcast together with shapes (5,)
    (27,)" from inside derivative() on the first step.)
    """
    states = np.tile(GOOD_STATE, (27, 1))
    with pytest.raises(ValueError, match=r"^inputs"):
        integrate(params, states, np.tile(GOOD_INPUT, (5, 1)), 0.1, 4)
    with pytest.raises(ValueError, match=r"^inputs"):  # per-step inputs, wrong batch
        integrate(params, states, np.zeros((4, 5, 3)), 0.1, 4, per_step=True)


def test_integrate_broadcasts_one_state_against_a_batch_of_inputs(params):
    """One state with 27 held input sets gives 27 trajectories, as in derivative()/rk4_step().

    (Before the fix the output was sized from state0 alone: "could not broadcast input array
    from shape (27,6) into shape (6,)".)
    """
    lo, hi = params.limits.input_low, params.limits.input_high
    inputs = lo + (hi - lo) * np.linspace(0.0, 1.0, 27)[:, None]
    out = integrate(params, GOOD_STATE, inputs, 0.1, 5)
    assert out.shape == (6, 27, 6)
    for i in (0, 13, 26):
        np.testing.assert_allclose(out[:, i], integrate(params, GOOD_STATE, inputs[i], 0.1, 5),
                                   rtol=1e-14)
    # per-step inputs for the same batch: (n_steps, 27, 3) with a (27, 6) state
    per_step = np.broadcast_to(inputs, (5, 27, 3))
    np.testing.assert_allclose(integrate(params, np.tile(GOOD_STATE, (27, 1)), per_step, 0.1, 5,
                                         per_step=True),
                               out, rtol=1e-14)
    # the input array is not modified and state0 is not aliased
    state = GOOD_STATE.copy()
    result = integrate(params, state, inputs, 0.1, 1)
    result[0, 0, 0] = 99.0
    np.testing.assert_array_equal(state, GOOD_STATE)


def test_integrate_nan_step_count_names_n_steps(params):
    """``n_steps=nan`` names the argument (it used to raise "cannot convert float NaN to
    integer")."""
    for bad in (float("nan"), float("inf"), True, "5"):
        with pytest.raises(ValueError, match=r"^n_steps"):
            integrate(params, GOOD_STATE, GOOD_INPUT, 0.1, bad)
    assert integrate(params, GOOD_STATE, GOOD_INPUT, 0.1, np.int64(3)).shape == (4, 6)
    assert integrate(params, GOOD_STATE, GOOD_INPUT, 0.1, 3.0).shape == (4, 6)


# --------------------------------------------------------------------------------------------
# the package (compiled kernels) against the NumPy version it replaced
# --------------------------------------------------------------------------------------------

def relative_error(got, want):
    """Largest difference relative to the largest magnitude of each state component."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    scale = np.maximum(np.abs(want).reshape(-1, want.shape[-1]).max(axis=0), 1e-300)
    return float((np.abs(got - want).reshape(-1, want.shape[-1]) / scale).max())


WIND = np.array([6.0, -4.0, 0.8])


@pytest.mark.parametrize("wind", [None, WIND, WIND * np.linspace(0.0, 1.0, 27)[:, None]])
def test_derivative_and_rk4_step_match_the_numpy_version(params, wind):
    rng = np.random.default_rng(31)
    states, inputs = random_states(rng, 27), random_inputs(rng, 27)
    for x, u in ((states, inputs), (states, inputs[0]), (states[0], inputs)):
        assert relative_error(derivative(params, x, u, wind),
                              oracle.derivative(params, x, u, wind)) < 1e-13
        assert relative_error(rk4_step(params, x, u, 0.2, wind),
                              oracle.rk4_step(params, x, u, 0.2, wind)) < 1e-13
    grid = derivative(params, states[:4, None, :], inputs[:5])
    assert relative_error(grid, oracle.derivative(params, states[:4, None, :], inputs[:5])) < 1e-13


def test_integrate_matches_the_numpy_version(params):
    """Held and per-step inputs, steady and per-step wind, one state against a batch, 400 steps
    of a manoeuvring flight: the same trajectories to 1e-9 relative."""
    rng = np.random.default_rng(32)
    n_steps, dt = 400, 0.05
    states = random_states(rng, 27)
    states[:, 3] = rng.uniform(-0.05, 0.05, 27)
    states[:, 5] = rng.uniform(25.0, 32.0, 27)
    held = random_inputs(rng, 27)
    held[:, 1] = rng.uniform(10.0, 16.0, 27)
    # n cos(phi) just below one: the stable, gently descending side (see block_inputs)
    held[:, 2] = rng.uniform(0.994, 0.998, 27) / np.cos(held[:, 0])
    per_step = held * (1.0 + rng.normal(0.0, [0.02, 0.02, 0.0005], (n_steps, 27, 3)))
    gusts = WIND + rng.normal(0.0, 1.0, (n_steps, 3))
    cases = [(states, held, None), (states, per_step, WIND), (states[0], held, gusts),
             (states, per_step, gusts), (states[3], held[3], None)]
    for x0, u, wind in cases:
        got = integrate(params, x0, u, dt, n_steps, wind_mps=wind, per_step=u is per_step)
        want = oracle.integrate(params, x0, u, dt, n_steps, wind_mps=wind)
        assert np.all(np.isfinite(want))
        assert np.ptp(want[..., 4]) > 0.5  # the flights really turn
        assert relative_error(got, want) < 1e-9  # measured: 0 (the same operations)
    assert integrate(params, states, held, dt, 0).shape == (1, 27, 6)
