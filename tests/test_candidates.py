"""Tests of splinecas.candidates (eq. 36 with envelope protection) and of seed selection."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde, rk4_step
from splinecas.candidates import EnvelopeProtection, candidate_demands, simulate_candidates
from splinecas.cost import CostProblem
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference

DEG = math.pi / 180.0
CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
# Banked, climbing, slower than cruise, heading 1 rad.
BANKED = np.array([100.0, -50.0, 900.0, 8.0 * DEG, 1.0, 26.0])
BANKED_INPUTS = np.array([20.0 * DEG, 18.0, 1.1])
DT_S, STEPS = 1.0, 100
LEVELS = ("min", "cur", "max")


@pytest.fixture(scope="module")
def aircraft():
    return aerosonde()


@pytest.fixture(scope="module")
def planner(aircraft):
    return Planner(aircraft)


def cruise_inputs(planner):
    return planner.steady_inputs(CRUISE)


@pytest.fixture(scope="module", params=["cruise", "banked"])
def simulated(request, aircraft, planner):
    state, u = ((CRUISE, cruise_inputs(planner)) if request.param == "cruise"
                else (BANKED, BANKED_INPUTS))
    demands, names = candidate_demands(aircraft, u)
    states, inputs = simulate_candidates(aircraft, state, demands, DT_S, STEPS)
    return request.param, state, u, demands, names, states, inputs


# ---------------------------------------------------------------------------------------------
# demands


@pytest.mark.parametrize("current", [[0.0, 13.4, 1.0], [20.0 * DEG, 18.0, 1.1],
                                     [-1.0, 30.0, 3.0]])  # the last one is clipped
def test_demands_are_the_product_of_min_cur_max(aircraft, current):
    demands, names = candidate_demands(aircraft, np.array(current))
    lim = aircraft.limits
    lo = np.array([lim.bank_rad[0], lim.thrust_n[0], lim.load_factor[0]])
    hi = np.array([lim.bank_rad[1], lim.thrust_n[1], lim.load_factor[1]])
    cur = np.clip(current, lo, hi)
    level = {"min": lo, "cur": cur, "max": hi}
    assert demands.shape == (27, 3) and len(names) == 27
    expected = {}
    for lb, lt, ln in itertools.product(LEVELS, repeat=3):
        expected[f"bank={lb},thrust={lt},n={ln}"] = (level[lb][0], level[lt][1], level[ln][2])
    assert set(names) == set(expected)
    for name, d in zip(names, demands, strict=True):
        np.testing.assert_array_equal(d, expected[name])
    # As a set of rows: exactly {phi_min, phi_c, phi_max} x {T...} x {n...}.
    rows = {tuple(r) for r in demands}
    assert rows == set(itertools.product(*[(lo[i], cur[i], hi[i]) for i in range(3)]))


# ---------------------------------------------------------------------------------------------
# simulated candidates


def test_candidates_shapes_and_start(simulated):
    _, state, _, _, _, states, inputs = simulated
    assert states.shape == (27, STEPS + 1, 6) and inputs.shape == (27, STEPS, 3)
    np.testing.assert_array_equal(states[:, 0], np.broadcast_to(state, (27, 6)))
    assert np.all(np.isfinite(states)) and np.all(np.isfinite(inputs))


def test_candidates_are_the_integration_of_their_applied_inputs(aircraft, simulated):
    """Oracle: RK4 with the returned (zero-order-hold) inputs reproduces the states."""
    _, _, _, _, _, states, inputs = simulated
    x = states[:, 0]
    for i in range(STEPS):
        x = rk4_step(aircraft, x, inputs[:, i], DT_S)
        np.testing.assert_allclose(x, states[:, i + 1], rtol=1e-12, atol=1e-9)


def test_candidates_are_pairwise_distinct(simulated):
    kind, _, _, _, names, states, _ = simulated
    final = states[:, -1, :3]
    dist = np.linalg.norm(final[:, None] - final[None], axis=-1)
    off_diagonal = dist[~np.eye(27, dtype=bool)]
    i, j = np.unravel_index(np.argmin(dist + 1e9 * np.eye(27)), dist.shape)
    assert off_diagonal.min() > 1.0, f"{kind}: {names[i]} and {names[j]} end together"


def test_cruise_candidates_mirror_left_and_right(planner):
    """From wings-level cruise, bank=min and bank=max with the same T, n are mirror images."""
    demands, names = candidate_demands(planner.aircraft, cruise_inputs(planner))
    states, _ = simulate_candidates(planner.aircraft, CRUISE, demands, DT_S, STEPS)
    idx = {n: k for k, n in enumerate(names)}
    for lt, ln in itertools.product(LEVELS, repeat=2):
        left = states[idx[f"bank=min,thrust={lt},n={ln}"]]
        right = states[idx[f"bank=max,thrust={lt},n={ln}"]]
        np.testing.assert_allclose(left[:, [0, 2, 3, 5]], right[:, [0, 2, 3, 5]], atol=1e-6)
        np.testing.assert_allclose(left[:, 1] - CRUISE[1], -(right[:, 1] - CRUISE[1]), atol=1e-6)
        assert abs(left[-1, 1] - right[-1, 1]) > 100.0  # they do turn, in opposite senses
    # The all-current candidate is steady straight and level flight: closed form.
    steady = states[idx["bank=cur,thrust=cur,n=cur"]]
    t = np.arange(STEPS + 1) * DT_S
    np.testing.assert_allclose(steady[:, 0], CRUISE[0] + 30.0 * t, atol=1e-6)
    np.testing.assert_allclose(steady[:, 1:], np.broadcast_to(CRUISE[1:], (STEPS + 1, 5)),
                               atol=1e-6)


def test_candidates_stay_within_the_aircraft_limits(aircraft, simulated):
    kind, _, _, _, _, states, inputs = simulated
    lim = aircraft.limits
    tol = 1e-9
    checks = {
        "speed_mps": states[..., 5], "flight_path_rad": states[..., 3],
        "bank_rad": inputs[..., 0], "thrust_n": inputs[..., 1], "load_factor": inputs[..., 2],
    }
    for name, values in checks.items():
        lo, hi = getattr(lim, name)
        assert values.min() >= lo - tol and values.max() <= hi + tol, (
            f"{kind}: {name} in [{values.min()}, {values.max()}], limits [{lo}, {hi}]")
    # The demands really are extreme: bank, thrust and load factor reach both limits somewhere.
    for q, name in enumerate(("bank_rad", "thrust_n", "load_factor")):
        lo, hi = getattr(lim, name)
        if name == "load_factor":
            continue  # the protection keeps n near 1 (flight-path window), never 0 or 2.5
        assert inputs[..., q].min() == pytest.approx(lo, abs=1e-9)
        assert inputs[..., q].max() == pytest.approx(hi, abs=1e-9)


def test_candidates_respect_limits_at_a_fine_step(aircraft, planner):
    """Same at the planner's 0.2 s grid step, from the cruise state."""
    demands, _ = candidate_demands(aircraft, cruise_inputs(planner))
    states, inputs = simulate_candidates(aircraft, CRUISE, demands, 0.2, 500)
    lim = aircraft.limits
    assert lim.speed_mps[0] <= states[..., 5].min() and states[..., 5].max() <= lim.speed_mps[1]
    assert lim.flight_path_rad[0] <= states[..., 3].min()
    assert states[..., 3].max() <= lim.flight_path_rad[1]
    assert np.all(np.abs(inputs[..., 0]) <= lim.bank_rad[1] + 1e-12)


@pytest.mark.parametrize("window_deg", [45.0, 20.0, 90.0])
def test_envelope_protection_holds_heading_change_within_window(aircraft, planner, window_deg):
    prot = EnvelopeProtection(heading_change_rad=window_deg * DEG)
    for state, u in ((CRUISE, cruise_inputs(planner)), (BANKED, BANKED_INPUTS)):
        demands, names = candidate_demands(aircraft, u)
        states, _ = simulate_candidates(aircraft, state, demands, DT_S, STEPS, prot)
        change = states[..., 4] - state[4]
        assert np.abs(change).max() <= window_deg * DEG + 1e-9
        # A held maximum bank breaks to the window's edge and holds the new heading.
        k = names.index("bank=max,thrust=cur,n=cur")
        assert change[k, -1] == pytest.approx(window_deg * DEG, abs=0.02 * window_deg * DEG)
        k = names.index("bank=min,thrust=cur,n=cur")
        assert change[k, -1] == pytest.approx(-window_deg * DEG, abs=0.02 * window_deg * DEG)


def test_envelope_protection_narrower_speed_inset(aircraft, planner):
    prot = EnvelopeProtection(inset_fraction=0.2)
    demands, _ = candidate_demands(aircraft, cruise_inputs(planner))
    states, _ = simulate_candidates(aircraft, CRUISE, demands, DT_S, STEPS, prot)
    lo, hi = aircraft.limits.speed_mps
    inset = 0.2 * (hi - lo)
    # Relaxation towards the inset envelope: never beyond it by more than the approach overshoot.
    assert states[..., 5].max() <= hi - inset + 0.5
    assert states[..., 5].min() >= lo + inset - 0.5


# ---------------------------------------------------------------------------------------------
# seed selection in the planner


def _seed_costs(planner, state, reference, obstacles):
    """Every seed's cost with CostProblem.batch_total: on the coarse grid (every
    candidate_step_s, where the planner picks its seed) and on the full grid."""
    field = ObstacleField.from_obstacles(obstacles).known_at(0.0)
    setup, seeds, names = planner.seeds(state, 0.0, reference, field)
    p0, ic, t_abs, ref_pos, ref_vel, problem = setup
    s = planner.grid.sample(p0, ic, seeds)
    costs = problem.batch_total(s.position_m[:, 1:], s.velocity_mps[:, 1:],
                                s.acceleration_mps2[:, 1:])
    every = round(planner.config.candidate_step_s / planner.config.step_s)
    rows = slice(every, None, every)
    coarse = CostProblem(planner.aircraft, planner.config.cost, ref_pos[rows], ref_vel[rows],
                         field.centers_at(t_abs[rows]), field.radii_m)
    coarse_costs = coarse.batch_total(s.position_m[:, rows], s.velocity_mps[:, rows],
                                      s.acceleration_mps2[:, rows])
    return names, coarse_costs, costs


@pytest.mark.parametrize("geometry", ["scenario-b", "static-far-side", "free"])
def test_planner_starts_from_the_least_cost_seed(planner, geometry):
    reference = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
    obstacles = {
        "scenario-b": [SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0)),
                       SphereObstacle((2100.0, 10.0, 1000.0), 200.0, (15.0, 0.0, 0.0))],
        "static-far-side": [SphereObstacle((2500.0, 160.0, 1000.0), 250.0)],
        "free": [],
    }[geometry]
    names, coarse_costs, costs = _seed_costs(planner, CRUISE, reference, obstacles)
    # The 27 candidates (possibly also scaled towards the reference fit) and the reference.
    scales = getattr(planner.config, "seed_scales", (1.0,))
    assert len(names) == 27 * len(scales) + 1 and names[-1] == "reference"
    assert set(candidate_demands(planner.aircraft, cruise_inputs(planner))[1]) <= set(names)
    assert np.all(np.isfinite(costs)) and np.all(np.isfinite(coarse_costs))
    # every seed ranked (the default leaves the candidates out where the other seeds
    # already cost less than candidates_above_cost: tests/test_candidates_skipped.py)
    ranked = Planner(planner.aircraft, PlannerConfig(candidates_above_cost=None))
    plan = ranked.plan(CRUISE, 0.0, reference, obstacles)
    least = coarse_costs.min()  # ties within 1e-9 go to the lowest index
    best = int(np.flatnonzero(coarse_costs <= least + 1e-9 * (1 + least))[0])
    assert plan.seed == names[best]
    # The solution is no worse than its seed, nor than any seed on the full grid.
    assert plan.cost <= costs[best] * (1 + 1e-9)
    assert plan.cost <= costs.min() * (1 + 1e-9)
    # by default, no worse than the best seed by more than the threshold
    lazy = planner.plan(CRUISE, 0.0, reference, obstacles)
    assert lazy.cost <= costs.min() * (1 + 1e-9) + planner.config.candidates_above_cost
    if obstacles:
        # With an obstacle on the path the straight seeds are far from the best ones.
        straight = costs[names.index("bank=cur,thrust=cur,n=cur")]
        assert costs.min() < straight
