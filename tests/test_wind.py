"""Wind in the dynamics, the flatness map, the cost, the planner and the tracking law.

Oracles: eq. (2) with the wind term written by hand and integrated with SciPy's ``solve_ivp``;
the exact statement that a steady wind only carries the positions (air-relative states equal
to the calm run, positions shifted by ``w t``); flatness round trips; the calm-air functions
evaluated on ``v - wind``; finite differences; and a closed-loop flight of a straight
reference in a steady wind (tracked, airspeed within limits, ground speed != airspeed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_impl as oracle
from reference_impl import ReferenceCost
from scipy.integrate import solve_ivp

from splinecas.aircraft import aerosonde, integrate, rk4_step
from splinecas.candidates import (
    EnvelopeProtection,
    candidate_demands,
    candidate_fit_targets,
    simulate_candidates,
)
from splinecas.cost import CostConfig, CostProblem
from splinecas.flatness import flat_derivatives, flat_inputs, flat_state, limited_quantities
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference
from splinecas.simulation import TrackingGains, fly_segment

WIND = np.array([6.0, 5.0, 0.0])


@pytest.fixture(scope="module")
def params():
    return aerosonde()


def eq2_with_wind(params, y, u, w):
    """Eq. (2) (flight-path row corrected) plus the wind on the position rates, plain math."""
    _, _, _, gamma, chi, v = y
    phi, thrust, n = u
    g, m = params.gravity_mps2, params.mass_kg
    q_s = 0.5 * params.air_density_kgpm3 * params.wing_area_m2 * v * v
    k = 1.0 / (math.pi * params.oswald_efficiency * params.span_m**2 / params.wing_area_m2)
    drag = q_s * params.cd0 + k * (n * m * g) ** 2 / q_s
    return [v * math.cos(gamma) * math.cos(chi) + w[0],
            v * math.cos(gamma) * math.sin(chi) + w[1],
            v * math.sin(gamma) + w[2],
            g / v * (n * math.cos(phi) - math.cos(gamma)),
            g / v * n * math.sin(phi) / math.cos(gamma),
            (thrust - drag) / m - g * math.sin(gamma)]


X0 = np.array([0.0, 0.0, 1000.0, 0.02, 0.3, 28.0])
U_BLOCKS = np.array([[0.3, 15.0, 1.05], [-0.2, 14.0, 1.0], [0.0, 11.0, 1.0]])


def test_integrate_in_steady_and_varying_wind_matches_solve_ivp(params):
    dt, per_block = 0.05, 200  # three 10 s blocks of held inputs
    inputs = np.repeat(U_BLOCKS, per_block, axis=0)
    winds = np.repeat(np.array([[6.0, -3.0, 0.5], [-4.0, 2.0, 0.0], [0.0, 7.0, -0.3]]),
                      per_block, axis=0)
    for wind in (WIND, winds):
        rk4 = integrate(params, X0, inputs, dt, inputs.shape[0], wind_mps=wind, per_step=True)
        x = X0.copy()
        for b in range(3):
            w = wind if wind.ndim == 1 else wind[b * per_block]
            sol = solve_ivp(lambda _t, y, u=U_BLOCKS[b], w=w: eq2_with_wind(params, y, u, w),
                            (0.0, 10.0), x, method="DOP853", rtol=1e-10, atol=1e-10)
            x = sol.y[:, -1]
            got = rk4[(b + 1) * per_block]
            assert np.linalg.norm(got[:3] - x[:3]) < 1e-3
            np.testing.assert_allclose(got[3:], x[3:], atol=1e-6)
    # the wind moved the aircraft by its integral (20, 60, 2) m; nothing else changed
    calm = integrate(params, X0, inputs, dt, inputs.shape[0], per_step=True)
    np.testing.assert_allclose(rk4[-1, :3], calm[-1, :3] + dt * winds.sum(axis=0), atol=1e-9)
    np.testing.assert_allclose(rk4[:, 3:], calm[:, 3:], atol=1e-12)


def test_steady_wind_only_carries_the_positions(params):
    """Exact for any manoeuvre: air-relative states as in calm air, positions + w t."""
    demands, _ = candidate_demands(params, np.array([0.0, 13.4, 1.0]))
    calm_s, calm_u = simulate_candidates(params, X0, demands, 1.0, 60)
    wind_s, wind_u = simulate_candidates(params, X0, demands, 1.0, 60, wind_mps=WIND)
    np.testing.assert_allclose(wind_s[..., 3:], calm_s[..., 3:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(wind_u, calm_u)
    t = np.arange(61.0)
    np.testing.assert_allclose(wind_s[..., :3], calm_s[..., :3] + t[:, None] * WIND,
                               rtol=0, atol=1e-9)
    one = rk4_step(params, X0, U_BLOCKS[0], 0.2, WIND)
    np.testing.assert_allclose(one[:3], rk4_step(params, X0, U_BLOCKS[0], 0.2)[:3] + 0.2 * WIND,
                               atol=1e-12)


def test_candidates_in_wind_equal_the_numpy_oracle(params):
    demands, _ = candidate_demands(params, np.array([0.1, 14.0, 1.0]))
    ref = oracle.simulate_candidates(params, X0, demands, 1.0, 40, EnvelopeProtection(), WIND)
    got = simulate_candidates(params, X0, demands, 1.0, 40, EnvelopeProtection(), WIND)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)
    targets = candidate_fit_targets(params, X0, demands, 1.0, 40, EnvelopeProtection(), 5.0,
                                    200.0, WIND)
    vel, acc = flat_derivatives(params, ref[0][:, 1:], ref[1], WIND)
    # column 3 b + j, rows: positions, 5 vel, 200 acc
    np.testing.assert_allclose(targets[40:80, 0::3].T, 5.0 * vel[..., 0], atol=1e-9)
    np.testing.assert_allclose(targets[80:, 1::3].T, 200.0 * acc[..., 1], atol=1e-7)


def test_flatness_round_trip_in_wind(params):
    rng = np.random.default_rng(5)
    count = 300
    states = np.column_stack([
        rng.uniform(-1e3, 1e3, (count, 3)), rng.uniform(-0.3, 0.3, count),
        rng.uniform(-math.pi, math.pi, count), rng.uniform(20.0, 33.0, count)])
    inputs = np.column_stack([rng.uniform(-0.5, 0.5, count), rng.uniform(0.0, 22.0, count),
                              rng.uniform(0.5, 2.0, count)])
    vel, acc = flat_derivatives(params, states, inputs, WIND)
    g, c, v = states[:, 3], states[:, 4], states[:, 5]
    air = np.column_stack([v * np.cos(g) * np.cos(c), v * np.cos(g) * np.sin(c), v * np.sin(g)])
    np.testing.assert_allclose(vel, air + WIND, atol=1e-12)
    _, acc_calm = flat_derivatives(params, states, inputs)
    np.testing.assert_allclose(acc, acc_calm, atol=1e-12)  # steady wind: same acceleration
    fs = flat_state(params, vel, acc, WIND)
    np.testing.assert_allclose(fs.speed_mps, v, rtol=1e-12)
    np.testing.assert_allclose(fs.flight_path_rad, g, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (fs.heading_rad - c))), 0.0, atol=1e-12)
    np.testing.assert_allclose(fs.inputs(), inputs[:, [0, 1, 2]], atol=1e-9)
    np.testing.assert_allclose(flat_inputs(params, vel, acc, WIND), inputs, atol=1e-9)
    # the ground speed is not the airspeed
    assert np.abs(np.linalg.norm(vel, axis=1) - v).max() > 3.0
    with pytest.raises(ValueError, match="wind_mps"):
        flat_state(params, vel, acc, [1.0, 2.0])


def _cost_case(params, wind):
    rng = np.random.default_rng(3)
    n = 40
    t = np.arange(1, n + 1) * 0.5
    pos = np.column_stack([30.0 * t, 2.0 * np.sin(t / 3), 1000.0 + 0.5 * t])
    vel = np.column_stack([30.0 + rng.normal(0, 0.3, n), rng.normal(0, 0.5, n),
                           np.full(n, 0.5)])
    acc = rng.normal(0, 0.4, (n, 3))
    centers = np.array([[[400.0, 40.0, 1000.0]] * n])
    problem = CostProblem(params, CostConfig(), pos + 3.0, vel + 0.2, centers,
                          np.array([30.0]), wind)
    return problem, pos, vel, acc


def test_cost_in_wind_uses_the_air_velocity(params):
    compiled, pos, vel, acc = _cost_case(params, WIND)
    problem = ReferenceCost(compiled)
    lq = limited_quantities(params, vel, acc, jacobian=False, wind_mps=WIND)
    calm = limited_quantities(params, vel - WIND, acc, jacobian=False)
    np.testing.assert_array_equal(lq.values, calm.values)
    # the limit term equals the calm cost's on the air velocity
    calm_problem = ReferenceCost(CostProblem(params, CostConfig(), problem.desired_position_m,
                                             problem.desired_velocity_mps - WIND,
                                             problem.obstacle_centers_m,
                                             problem.obstacle_radii_m))
    assert problem.terms(pos, vel, acc).limits == pytest.approx(
        calm_problem.terms(pos, vel - WIND, acc).limits, rel=1e-13)
    assert problem.terms(pos, vel, acc).terminal == pytest.approx(
        calm_problem.terms(pos, vel - WIND, acc).terminal, rel=1e-12, abs=1e-15)
    # analytic gradient against central differences
    j, gp, gv, ga = problem.value_and_gradient(pos, vel, acc)
    h = 1e-5
    for arr, grad in ((vel, gv), (acc, ga)):
        for k, i in ((0, 0), (17, 1), (39, 0), (39, 1), (20, 2)):
            up, dn = arr.copy(), arr.copy()
            up[k, i] += h
            dn[k, i] -= h
            args_up = (pos, up, acc) if arr is vel else (pos, vel, up)
            args_dn = (pos, dn, acc) if arr is vel else (pos, vel, dn)
            fd = (problem.value_and_gradient(*args_up)[0]
                  - problem.value_and_gradient(*args_dn)[0]) / (2 * h)
            assert grad[k, i] == pytest.approx(fd, rel=1e-5, abs=1e-6)
    # the compiled cost agrees
    jf, gpf, gvf, gaf = compiled.value_and_gradient(pos, vel, acc)
    assert jf == pytest.approx(j, rel=1e-12)
    for a, b in ((gpf, gp), (gvf, gv), (gaf, ga)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert compiled.safety(pos, vel, acc) == problem.safety(pos, vel, acc)
    assert compiled.terms(pos, vel, acc).limits == pytest.approx(
        problem.terms(pos, vel, acc).limits, rel=1e-12)


def _fly_line_in_wind(params, law, wind, known, duration_s=120.0):
    """Plan every 10 s and track a straight eastbound 30 m/s (ground) reference in wind with
    the tracking law ``law`` ("compiled": the package's, "oracle": reference_impl's)."""
    reference = LineReference([0.0, 0.0, 1000.0], 0.0, 30.0)
    planner = Planner(params, PlannerConfig())
    ground = np.array([30.0, 0.0, 0.0])
    air = ground - (np.zeros(3) if known is None else known)
    x = np.array([0.0, 0.0, 1000.0, 0.0, math.atan2(air[1], air[0]), np.linalg.norm(air)])
    u = planner.steady_inputs(x)
    fly = fly_segment if law == "compiled" else oracle.fly_segment
    gains, step = TrackingGains(), 0.2
    per = round(10.0 / step)
    states, plans = [], []
    plan = None
    for r in range(round(duration_s / 10.0)):
        plan = planner.plan(x, r * 10.0, reference, inputs=u, previous=plan, wind_mps=known)
        plans.append(plan)
        seg_wind = wind if wind is None or wind.ndim == 1 else wind[r * per:(r + 1) * per]
        seg, _, x, u = fly(params, x, u, plan, 0, per, True, gains, step, wind_mps=seg_wind,
                           known_wind_mps=known)
        states.append(seg)
    return np.concatenate(states), plans


@pytest.mark.parametrize("law", ["compiled", "oracle"])
def test_closed_loop_tracks_a_line_in_steady_wind(params, law):
    states, plans = _fly_line_in_wind(params, law, WIND, WIND)
    t = np.arange(states.shape[0]) * 0.2
    cross_track = np.abs(states[:, 1])
    along = states[:, 0] - 30.0 * t
    assert cross_track.max() < 1.0
    assert np.abs(along).max() < 1.0
    assert np.abs(states[:, 2] - 1000.0).max() < 1.0
    lo, hi = params.limits.speed_mps
    assert np.all((states[:, 5] >= lo) & (states[:, 5] <= hi))
    # airspeed about |(24, -5)| = 24.5 m/s while the ground speed is 30 m/s
    np.testing.assert_allclose(states[20:, 5], math.hypot(24.0, 5.0), atol=0.2)
    ground = np.gradient(states[:, :2], 0.2, axis=0)
    np.testing.assert_allclose(np.linalg.norm(ground[5:-5], axis=1), 30.0, atol=0.2)
    # crabbed into the wind: heading about atan2(-5, 24)
    np.testing.assert_allclose(states[20:, 4], math.atan2(-5.0, 24.0), atol=0.02)
    for plan in plans:
        assert plan.safe and plan.within_limits
        np.testing.assert_array_equal(plan.wind_mps, WIND)
        fs = plan.flat_state_at(plan.t_grid_s[::50])
        assert np.all(fs.speed_mps < 26.0)  # air-relative: not the 30 m/s ground speed


def test_a_headwind_needs_airspeed_the_limit_term_sees(params):
    """Ground speed 30 m/s into a 6 m/s headwind needs 36 m/s of air: past the 33 m/s limit,
    which the cost sees only through the wind (the plan then flies slower than the reference)."""
    reference = LineReference([0.0, 0.0, 1000.0], 0.0, 30.0)
    planner = Planner(params, PlannerConfig())
    x = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    headwind = np.array([-6.0, 0.0, 0.0])
    plan = planner.plan(x, 0.0, reference, wind_mps=headwind)
    calm = planner.plan(x, 0.0, reference)
    fs = plan.flat_state_at(plan.t_grid_s)
    assert fs.speed_mps.max() <= params.limits.speed_mps[1] + 1e-6
    assert plan.within_limits
    assert plan.terms.limits > calm.terms.limits
    ground_speed = np.linalg.norm(plan.samples.velocity_mps, axis=1)
    assert ground_speed.max() < 27.5  # at most 33 - 6 (plus the limit term's give)


@pytest.mark.parametrize("wind", [(-4.6, 0.0, 0.0), (-3.0, -2.5, 0.0)])
def test_a_paced_schedule_asks_no_more_airspeed_than_the_cap(params, wind):
    """Told a headwind in which the timed schedule (30 m/s over the ground) needs 34.6 m/s
    or 33.5 m/s of air against the 33 m/s limit, the plan cannot keep it: it flies near the
    top of the envelope (the limit term on) and ends the horizon 65-235 m behind. Paced to
    97 % of the limit (``PacedReference``), the schedule asks 32.01 m/s in that wind (the
    closed form ``|v - w|`` along it), and the plan follows it to within 2 m at the horizon's
    end at no more than the cap's airspeed there."""
    from splinecas.reference import PacedReference

    w = np.array(wind)
    timed = LineReference([0.0, 0.0, 1000.0], 0.0, 30.0)
    cap = 0.97 * params.limits.speed_mps[1]
    paced = PacedReference(timed, w, cap, span_s=100.0)
    planner = Planner(params, PlannerConfig())
    for v0 in (30.0, 32.0):
        x = np.array([0.0, 0.0, 1000.0, 0.0, math.atan2(-w[1], 30.0 - w[0]), v0])
        results = {}
        for name, ref in (("timed", timed), ("paced", paced)):
            plan = planner.plan(x, 0.0, ref, wind_mps=w)
            assert plan.safe and plan.within_limits
            air = plan.flat_state_at(plan.t_grid_s).speed_mps
            off = np.linalg.norm(plan.samples.position_m - ref.sample(plan.t_grid_s)[0], axis=1)
            results[name] = (air, off, plan.terms.limits)
        air, off, limits = results["timed"]
        assert off[-1] > 60.0 and air[-100:].max() > 32.4 and limits > 0.02, (off[-1], limits)
        air, off, limits = results["paced"]
        need = np.linalg.norm(paced.sample(np.linspace(0.0, 100.0, 11))[1] - w, axis=1)
        np.testing.assert_allclose(need, cap, atol=1e-9)
        assert off[-1] < 2.0 and air[-100:].max() < cap + 0.25 and limits < 0.01, (
            off[-1], air[-100:].max(), limits)


@pytest.mark.parametrize("law", ["compiled", "oracle"])
def test_turbulent_wind_per_step_is_flown(params, law):
    """Light turbulence (first-order gusts, 0.3 m/s rms, 5 s correlation) on the steady wind:
    the aircraft keeps within a few metres of the line (the law knows only the steady part).

    (At 1 m/s rms the loop strays 90-130 m, in calm air as in wind, and some replans from
    the disturbed states end "unsafe" on the limits: a weakness of today's loop in gusts, not
    of the wind model; reported, not hidden here.)"""
    rng = np.random.default_rng(8)
    n, a = 600, math.exp(-0.2 / 5.0)
    gust = np.zeros((n, 3))
    for k in range(1, n):
        gust[k] = a * gust[k - 1] + math.sqrt(1 - a * a) * rng.normal(0.0, 1.0, 3)
    wind = WIND + 0.3 * gust
    states, _ = _fly_line_in_wind(params, law, wind, WIND)
    assert 0.5 < np.abs(states[:, 1]).max() < 10.0  # disturbed, and still tracking
    lo, hi = params.limits.speed_mps
    assert np.all((states[:, 5] >= lo) & (states[:, 5] <= hi))


def test_fly_segment_in_wind_equals_the_numpy_oracle(params):
    reference = LineReference([0.0, 0.0, 1000.0], 0.2, 28.0)
    planner = Planner(params, PlannerConfig())
    x = np.array([3.0, -2.0, 1002.0, 0.0, 0.1, 26.0])
    u = planner.steady_inputs(x)
    plan = planner.plan(x, 0.0, reference, inputs=u, wind_mps=WIND)
    winds = WIND + np.random.default_rng(1).normal(0.0, 1.0, (40, 3))
    for wind, known in ((WIND, WIND), (winds, WIND), (WIND, None), (None, WIND)):
        ref = oracle.fly_segment(params, x, u, plan, 0, 40, True, TrackingGains(), 0.2,
                                 wind_mps=wind, known_wind_mps=known)
        fast = fly_segment(params, x, u, plan, 0, 40, True, TrackingGains(), 0.2,
                           wind_mps=wind, known_wind_mps=known)
        for a, b in zip(fast, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-9)
    with pytest.raises(ValueError, match="wind_mps"):
        fly_segment(params, x, u, plan, 0, 40, True, TrackingGains(), 0.2,
                    wind_mps=np.zeros((39, 3)))


def test_planner_rejects_a_bad_wind(params):
    planner = Planner(params)
    reference = LineReference([0.0, 0.0, 1000.0], 0.0, 30.0)
    with pytest.raises(ValueError, match="wind_mps"):
        planner.plan([0, 0, 1000, 0, 0, 30], 0.0, reference, wind_mps=[1.0, math.nan, 0.0])
