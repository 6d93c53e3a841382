"""Behaviour tests of splinecas.planner: tracking, avoidance, local minima, input handling.

Every safety claim is checked against an independent recomputation: obstacle centres are
predicted here by hand (``c0 + v t``) and distances taken from ``plan.samples``; limits are
checked with :func:`splinecas.flatness.flat_state` on the sampled trajectory.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.cost import CostConfig
from splinecas.flatness import flat_state
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import STATUSES, Plan, Planner, PlannerConfig, PlanStatus
from splinecas.reference import LineReference

DEG = math.pi / 180.0
CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
INTRUDER1 = SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="intruder1")
INTRUDER2 = SphereObstacle((2100.0, 10.0, 1000.0), 200.0, (15.0, 0.0, 0.0), id="intruder2")
SCENARIO_B = (INTRUDER1, INTRUDER2)
# Exactly symmetric geometry (everything on y = 0): a seed flown in the x-z plane keeps a
# lateral gradient of exactly zero, so a straight seed is a saddle it cannot leave sideways.
REFERENCE_Y0 = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
CRUISE_Y0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])


# ---------------------------------------------------------------------------------------------
# fixtures and independent checks


@pytest.fixture(scope="module")
def aircraft():
    return aerosonde()


@pytest.fixture(scope="module")
def planner(aircraft):
    return Planner(aircraft)


@pytest.fixture(scope="module")
def free_plan(planner):
    return planner.plan(CRUISE, 0.0, REFERENCE)


@pytest.fixture(scope="module")
def scenario_b_plan(planner):
    return planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)


def predicted_margins(plan, obstacles):
    """Surface distance of every plan point to every obstacle's straight-line prediction."""
    t = plan.t_grid_s
    pos = plan.samples.position_m
    out = []
    for ob in obstacles:
        centre = np.asarray(ob.center_m) + t[:, None] * np.asarray(ob.velocity_mps)
        out.append(np.linalg.norm(pos - centre, axis=1) - ob.radius_m)
    return np.array(out)


def dense_margin_m(plan, obstacles, points=100_001):
    """Smallest surface distance of the plan, evaluated every millisecond or so from its
    first grid point after the start to its end (``Plan.at``; the margin's span), to every
    obstacle's straight-line prediction, m."""
    t = np.linspace(plan.t_grid_s[1], plan.t0_s + plan.horizon_s, points)
    pos = plan.at(t).position_m
    return min(float((np.linalg.norm(pos - (np.asarray(ob.center_m) + np.outer(
        t, ob.velocity_mps)), axis=1) - ob.radius_m).min()) for ob in obstacles)


def limit_violations(aircraft, plan, tol=1e-6):
    """Names of limited quantities that flat_state says leave their interval on the plan."""
    fs = flat_state(aircraft, plan.samples.velocity_mps[1:], plan.samples.acceleration_mps2[1:])
    bad = []
    for name in aircraft.limits.names():
        lo, hi = getattr(aircraft.limits, name)
        values = getattr(fs, name)
        slack = tol * (hi - lo)
        if values.min() < lo - slack or values.max() > hi + slack:
            bad.append(f"{name} in [{values.min():.4g}, {values.max():.4g}] not in [{lo}, {hi}]")
    return bad


def assert_valid_plan(plan, planner):
    assert isinstance(plan, Plan)
    assert plan.status in STATUSES
    s = plan.samples
    for arr in (s.position_m, s.velocity_mps, s.acceleration_mps2, s.jerk_mps3):
        assert arr.shape == (planner.grid.n_steps + 1, 3)
        assert np.all(np.isfinite(arr))
    assert np.all(np.isfinite(plan.free)) and math.isfinite(plan.cost)
    assert not math.isnan(plan.min_margin_m)


def problem_and_seeds(planner, state, t0, reference, obstacles, inputs=None, previous=None):
    """CostProblem, start, initial conditions and seeds exactly as Planner.plan builds them."""
    setup, seeds, names = planner.seeds(state, t0, reference, obstacles, inputs=inputs,
                                        previous=previous)
    return setup.cost, setup.position0_m, setup.initial, seeds, list(names)


# ---------------------------------------------------------------------------------------------
# tracking


def test_on_reference_without_obstacles_stays_on_reference(planner, aircraft, free_plan):
    plan = free_plan
    assert_valid_plan(plan, planner)
    ref_pos = REFERENCE.sample(plan.t_grid_s)[0]
    deviation = np.linalg.norm(plan.samples.position_m - ref_pos, axis=1)
    assert deviation.max() < 1.0
    np.testing.assert_allclose(plan.t_grid_s, np.linspace(0.0, 100.0, 501), atol=1e-9)
    assert plan.min_margin_m == math.inf and plan.within_limits and plan.safe
    assert limit_violations(aircraft, plan) == []


def test_converges_from_100_m_above(planner, aircraft):
    start = CRUISE + np.array([0.0, 0.0, 100.0, 0.0, 0.0, 0.0])
    plan = planner.plan(start, 0.0, REFERENCE)
    assert_valid_plan(plan, planner)
    deviation = np.linalg.norm(plan.samples.position_m - REFERENCE.sample(plan.t_grid_s)[0],
                               axis=1)
    assert deviation[0] == pytest.approx(100.0)
    assert deviation[-1] < 30.0
    # Monotone-ish: it never climbs away, closes steadily until within 25 m, then stays close.
    first_close = int(np.argmax(deviation < 25.0))
    assert 0 < first_close < 0.7 * len(deviation)
    assert np.all(np.diff(deviation[: first_close + 1]) < 0.5)
    assert deviation[first_close:].max() < 25.0
    assert deviation.max() <= 100.0 + 1e-6
    # Without breaking a limit: the plan's flag and an independent check.
    assert plan.within_limits and plan.status != "unsafe"
    assert limit_violations(aircraft, plan) == []


# ---------------------------------------------------------------------------------------------
# avoidance


def test_scenario_b_keeps_every_point_outside_both_zones(planner, aircraft, scenario_b_plan):
    plan = scenario_b_plan
    assert_valid_plan(plan, planner)
    margins = predicted_margins(plan, SCENARIO_B)
    assert margins.min() > 0.0, f"predicted intrusion {margins.min():.1f} m"
    # the margin is swept between grid points: at most the points' own, at least the path's
    assert plan.min_margin_m <= margins[:, 1:].min()
    assert plan.min_margin_m == pytest.approx(dense_margin_m(plan, SCENARIO_B), abs=0.05)
    assert plan.safe and limit_violations(aircraft, plan) == []
    # It is a real encounter: the straight line meets intruder1 head-on inside the horizon
    # (contact at t = 37.5 s); intruder2 (overtaken at 15 m/s) is only reached after 100 s.
    straight = predicted_margins(dataclasses.replace(
        plan, samples=dataclasses.replace(plan.samples,
                                          position_m=REFERENCE.sample(plan.t_grid_s)[0])),
        SCENARIO_B)
    assert straight[0].min() < -190.0 and straight[1].min() > 0.0


@pytest.mark.parametrize("offset_m", [0.0, 50.0, 150.0])
def test_static_sphere_ahead_is_avoided(planner, aircraft, offset_m):
    ob = SphereObstacle((2000.0, 10.0 + offset_m, 1000.0), 200.0, id="sphere")
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [ob])
    assert_valid_plan(plan, planner)
    margin = predicted_margins(plan, [ob]).min()
    assert margin > 0.0, f"offset {offset_m}: predicted intrusion {margin:.1f} m"
    assert plan.safe and limit_violations(aircraft, plan) == []


@pytest.mark.parametrize(("centre_x", "radius", "velocity_x"),
                         [(1000.0, 150.0, 0.0), (1500.0, 300.0, -20.0)],
                         ids=["static-1000m", "head-on-intruder"])
def test_candidate_seeding_escapes_the_straight_seed_local_minimum(planner, centre_x, radius,
                                                                  velocity_x):
    """The straight seed optimised alone stays in its symmetry plane and ends in the zone."""
    ob = SphereObstacle((centre_x, 0.0, 1000.0), radius, (velocity_x, 0.0, 0.0), id="on-path")
    problem, p0, ic, seeds, names = problem_and_seeds(planner, CRUISE_Y0, 0.0, REFERENCE_Y0, [ob])
    for straight in ("reference", "bank=cur,thrust=cur,n=cur"):
        z = planner._solve(problem, p0, ic, seeds[names.index(straight)],
                           math.inf).z
        assert z is not None
        samples = planner.grid.sample(p0, ic, z)
        alone = float(problem.obstacle_margin_m(samples.position_m[1:]).min())
        assert alone < 0.0, f"{straight} alone escaped ({alone:.1f} m)"
        assert np.abs(samples.position_m[:, 1]).max() < 1e-6  # never left the symmetry plane
    plan = planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, [ob])
    assert_valid_plan(plan, planner)
    assert plan.seed.startswith(("bank=min", "bank=max"))  # a lateral seed
    assert predicted_margins(plan, [ob]).min() > 0.0


def test_head_on_intruder_on_path_is_avoided_within_limits(planner, aircraft):
    """REGRESSION (Levenberg-Marquardt solver): the head-on case of the local-minimum test is
    avoided (26.8 m outside the zone) but the solution banks 30.15 deg, past the 30 deg limit,
    so the plan is returned "unsafe". SciPy's L-BFGS-B reached a plan 31.4 m out and within
    limits; the LM solve converges (106 iterations with a 200 budget) to the same 30.17 deg,
    so this is the penalised cost's minimum: the obstacle penalty outweighs the limit one."""
    ob = SphereObstacle((1500.0, 0.0, 1000.0), 300.0, (-20.0, 0.0, 0.0), id="on-path")
    plan = planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, [ob])
    assert_valid_plan(plan, planner)
    assert predicted_margins(plan, [ob]).min() > 0.0
    assert limit_violations(aircraft, plan) == [] and plan.safe


def test_planner_does_not_stop_at_a_seed_trapped_in_the_symmetry_plane(aircraft):
    """A seed in the symmetry plane only dives under this sphere: optimised alone it ends
    outside the zone but past the speed and thrust limits (a saddle: its lateral gradient is
    exactly zero). The planner must still return a safe plan. (With the L-BFGS-B solver and
    unscaled seeds the least-cost seed was such a seed and the plan came back "unsafe".)
    The paper's stiff Bezier basis is used: with the default B-spline even the dive stays
    within the limits."""
    planner = Planner(aircraft, PlannerConfig(basis="bezier", degree=6, control_points=7))
    ob = SphereObstacle((2500.0, 0.0, 1000.0), 300.0, id="on-path")
    problem, p0, ic, seeds, names = problem_and_seeds(planner, CRUISE_Y0, 0.0, REFERENCE_Y0, [ob])
    z = planner._solve(problem, p0, ic, seeds[names.index("bank=cur,thrust=min,n=cur")],
                       math.inf).z
    samples = planner.grid.sample(p0, ic, z)
    margin, within = planner._safety(problem, samples)
    assert np.abs(samples.position_m[:, 1]).max() < 1e-6 and not (margin >= 0 and within)
    plan = planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, [ob])
    assert_valid_plan(plan, planner)
    assert plan.safe, (f"status {plan.status}, margin {plan.min_margin_m:.1f} m, "
                       f"within limits {plan.within_limits}, cost {plan.cost:.1f}")


def test_bspline_basis_plans_scenario_b_safely(aircraft):
    planner = Planner(aircraft, PlannerConfig(basis="bspline", degree=3, control_points=10))
    plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert_valid_plan(plan, planner)
    assert plan.control_points.shape == (10, 3)
    assert predicted_margins(plan, SCENARIO_B).min() > 0.0
    assert plan.safe and limit_violations(aircraft, plan) == []


# ---------------------------------------------------------------------------------------------
# bad input: a clear ValueError at the boundary


@pytest.mark.parametrize(("state", "match"), [
    ([0.0, 10.0, 1000.0, 0.0, 0.0, math.nan], r"^state:"),
    ([0.0, 10.0, 1000.0, 0.0, math.inf, 30.0], r"^state:"),
    ([0.0, 10.0, 1000.0, 0.0, 30.0], r"^state:"),
    ([[0.0, 10.0, 1000.0, 0.0, 0.0, 30.0]], r"^state:"),
    ([0.0, 10.0, 1000.0, 0.0, 0.0, -30.0], r"^state:"),
    ([0.0, 10.0, 1000.0, 0.5 * math.pi, 0.0, 30.0], r"^state:"),
    (["0", "10", "1000", "0", "0", "30"], r"^state: expected 6 finite numbers"),
    ([True] * 6, r"^state: expected 6 finite numbers"),
    (np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0], dtype=complex), r"^state: expected 6"),
    ([0.0, 10.0, 1e160, 0.0, 0.0, 30.0], r"^state: expected a position with coordinates"),
])
def test_bad_state_is_rejected(planner, state, match):
    with pytest.raises(ValueError, match=match):
        planner.plan(state, 0.0, REFERENCE)


def test_bad_arguments_are_rejected(planner, free_plan):
    with pytest.raises(ValueError, match=r"^reference:"):
        planner.plan(CRUISE, 0.0, "line")
    with pytest.raises(ValueError, match=r"^reference:"):
        planner.plan(CRUISE, 0.0, REFERENCE.sample)
    with pytest.raises(ValueError, match=r"^t_s:"):
        planner.plan(CRUISE, math.nan, REFERENCE)
    with pytest.raises(ValueError, match=r"^inputs:"):
        planner.plan(CRUISE, 0.0, REFERENCE, inputs=[0.0, 13.0])
    with pytest.raises(ValueError, match=r"^inputs: expected a bank angle"):
        planner.plan(CRUISE, 0.0, REFERENCE, inputs=[100.0, 13.0, 1.0])   # degrees, not rad
    with pytest.raises(ValueError, match=r"^inputs: expected a bank angle"):
        planner.plan(CRUISE, 0.0, REFERENCE, inputs=[0.0, -1.0, 1.0])
    with pytest.raises(ValueError, match=r"^t_s: expected a time within 1e\+12 s"):
        planner.plan(CRUISE, 1e16, REFERENCE)
    with pytest.raises(ValueError, match=r"^allow_inside: expected True or False"):
        planner.plan(CRUISE, 0.0, REFERENCE, allow_inside="no")
    with pytest.raises(ValueError, match=r"^envelope: expected an instance of"):
        PlannerConfig(envelope=None)
    with pytest.raises(ValueError, match=r"^cost: expected position_weight or speed_weight"):
        PlannerConfig(cost=CostConfig(position_weight=0.0, speed_weight=0.0))
    with pytest.raises(ValueError, match=r"^previous:"):
        planner.plan(CRUISE, 0.0, REFERENCE, previous=free_plan.samples)
    with pytest.raises(ValueError, match=r"^obstacles\[0\]:"):
        planner.plan(CRUISE, 0.0, REFERENCE, [((2000.0, 0.0, 1000.0), 200.0)])
    with pytest.raises(ValueError, match=r"^radius_m:"):
        planner.plan(CRUISE, 0.0, REFERENCE, [SphereObstacle((2000.0, 0.0, 1000.0), -5.0)])
    with pytest.raises(ValueError, match=r"^aircraft:"):
        Planner("aerosonde")
    with pytest.raises(ValueError, match=r"^basis:"):
        PlannerConfig(basis="polynomial")
    with pytest.raises(ValueError, match=r"^control_points:"):
        PlannerConfig(basis="bezier", degree=6, control_points=9)


def test_sizes_that_cannot_be_run_are_rejected_before_any_array():
    # a horizon of 1e9 s asked for 37 GiB, 100,000 control points for 75 GiB (MemoryError)
    with pytest.raises(ValueError, match=r"^horizon_s: expected at most 100000 steps"):
        PlannerConfig(horizon_s=1e9)
    with pytest.raises(ValueError, match=r"^control_points: expected at most 200"):
        PlannerConfig(control_points=100_000)
    with pytest.raises(ValueError, match=r"^fallback_control_points:"):
        PlannerConfig(fallback_control_points=0)


def test_a_basis_finer_than_the_fallback_plans_without_one():
    # degree 7 with 40 control points is finer than the fallback's 32: there is no finer
    # basis to fall back to, and the configuration is not an error (degree 40 raised before)
    PlannerConfig(degree=40, control_points=41)
    plan = Planner(aerosonde(), PlannerConfig(degree=7, control_points=40)).plan(
        CRUISE, 0.0, REFERENCE)
    assert plan.safe and not plan.finer_basis
    assert plan.control_points.shape == (40, 3)


def test_aircraft_inside_an_obstacle_is_rejected_naming_it(planner):
    inside = SphereObstacle((50.0, 10.0, 1000.0), 200.0, id="blob")
    other = SphereObstacle((3000.0, 10.0, 1000.0), 100.0, id="far")
    with pytest.raises(ValueError, match=r"^state:.*'blob'"):
        planner.plan(CRUISE, 0.0, REFERENCE, [other, inside])
    # A moving obstacle that is around the aircraft at t_s = 20 s (not at t = 0).
    mover = SphereObstacle((-580.0, 10.0, 1000.0), 100.0, (30.0, 0.0, 0.0), id="mover")
    with pytest.raises(ValueError, match=r"'mover'"):
        planner.plan(CRUISE, 20.0, REFERENCE, [mover])


# ---------------------------------------------------------------------------------------------
# awkward legal input: a valid plan, no exception


def test_obstacle_reachable_only_at_the_horizon_end(planner, aircraft):
    ob = SphereObstacle((3100.0, 10.0, 1000.0), 200.0)
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [ob])
    assert_valid_plan(plan, planner)
    assert predicted_margins(plan, [ob]).min() > 0.0
    assert plan.safe and limit_violations(aircraft, plan) == []


def test_obstacle_behind_the_aircraft(planner, free_plan):
    ob = SphereObstacle((-800.0, 10.0, 1000.0), 200.0)
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [ob])
    assert_valid_plan(plan, planner)
    assert plan.safe
    assert plan.min_margin_m <= predicted_margins(plan, [ob])[:, 1:].min()
    assert plan.min_margin_m == pytest.approx(dense_margin_m(plan, [ob]), abs=0.05)
    assert plan.min_margin_m > 500.0
    deviation = np.linalg.norm(plan.samples.position_m - free_plan.samples.position_m, axis=1)
    assert deviation.max() < 1.0  # it does not change the plan


def test_obstacle_not_yet_appeared_is_ignored(planner, free_plan):
    ob = SphereObstacle((1000.0, 10.0, 1000.0), 200.0, appears_s=5.0)
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [ob])
    assert_valid_plan(plan, planner)
    assert plan.min_margin_m == math.inf
    np.testing.assert_allclose(plan.samples.position_m, free_plan.samples.position_m, atol=1e-9)
    # Known once it has appeared: the same call at t = 5 s plans around it.
    later = planner.plan(CRUISE + np.array([150.0, 0, 0, 0, 0, 0]), 5.0, REFERENCE, [ob])
    assert math.isfinite(later.min_margin_m)


def test_allow_inside_returns_a_flagged_plan(planner):
    ob = SphereObstacle((50.0, 10.0, 1000.0), 200.0, id="blob")
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [ob], allow_inside=True)
    assert_valid_plan(plan, planner)
    assert plan.min_margin_m < 0.0 and not plan.safe and plan.status == "unsafe"
    assert plan.min_margin_m <= predicted_margins(plan, [ob])[:, 1:].min()
    assert plan.min_margin_m == pytest.approx(dense_margin_m(plan, [ob]), abs=0.05)


def test_previous_plan_is_used_as_warm_start(planner, scenario_b_plan):
    prev = scenario_b_plan
    t1 = 10.0
    fs = prev.flat_state_at([t1])
    state = fs.state(prev.at([t1]).position_m)[0]
    inputs = fs.inputs()[0]
    _, _, ic, _, names = problem_and_seeds(planner, state, t1, REFERENCE, SCENARIO_B, inputs,
                                           previous=prev)
    assert names[-1] == "previous" and names[-2] == "reference"
    plan = planner.plan(state, t1, REFERENCE, SCENARIO_B, inputs=inputs, previous=prev)
    assert_valid_plan(plan, planner)
    np.testing.assert_allclose(plan.initial[2], prev.at([t1]).jerk_mps3[0], atol=1e-12)
    np.testing.assert_allclose(plan.initial, ic, atol=1e-12)
    assert predicted_margins(plan, SCENARIO_B).min() > 0.0 and plan.safe
    # A previous plan that does not cover now gives no "previous" seed and no error.
    _, _, _, _, names = problem_and_seeds(planner, state, 150.0, REFERENCE, [], inputs,
                                          previous=prev)
    assert "previous" not in names
    assert_valid_plan(planner.plan(state, 150.0, REFERENCE, previous=prev), planner)


def test_degenerate_previous_seed_gives_finite_output(planner, aircraft):
    """A previous plan flown the opposite way: its seed has to reverse through near-zero speed."""
    backwards = planner.plan(np.array([0.0, 10.0, 1000.0, 0.0, math.pi, 30.0]), 0.0, REFERENCE)
    _, p0, ic, seeds, names = problem_and_seeds(planner, CRUISE, 5.0, REFERENCE, [],
                                                previous=backwards)
    k = names.index("previous")
    s = planner.grid.sample(p0, ic, seeds[k])
    # degenerate indeed: it slows far below the stall speed to turn around
    assert np.linalg.norm(s.velocity_mps, axis=1).min() < 0.6 * aircraft.limits.speed_mps[0]
    plan = planner.plan(CRUISE, 5.0, REFERENCE, previous=backwards)
    assert_valid_plan(plan, planner)
    assert plan.seed != "previous" and plan.safe
    assert limit_violations(aircraft, plan) == []


def test_non_finite_previous_plan_is_rejected(planner, free_plan):
    """Formerly a BUG: a Plan with non-finite coefficients passed the boundary check; its jerk
    became the initial jerk and the planner returned NaN samples. It is bad input, rejected
    at the boundary with the argument's name."""
    for name in ("free", "initial", "position0_m"):
        value = getattr(free_plan, name)
        broken = dataclasses.replace(free_plan, **{name: np.full_like(value, np.nan)})
        with pytest.raises(ValueError, match=r"^previous: expected a plan with finite"):
            planner.plan(CRUISE, 5.0, REFERENCE, previous=broken)


def test_fit_velocity_weight_is_honoured_by_the_seeds(aircraft):
    """BUG: Planner._seeds passes the precomputed fit operator (built with
    config.fit_velocity_weight_s) but not the weight itself to ProfileGrid.fit, which then
    scales the velocity targets by its default 5 s. With any other weight the seeds are wrong:
    even the exactly representable straight reference is fitted 50-400 m off."""
    for weight in (1.0, 20.0):
        planner = Planner(aircraft, PlannerConfig(fit_velocity_weight_s=weight))
        _, p0, ic, seeds, names = problem_and_seeds(planner, CRUISE, 0.0, REFERENCE, [])
        ref_pos = REFERENCE.sample(planner.grid.t_s)[0]
        for name in ("reference", "bank=cur,thrust=cur,n=cur"):
            s = planner.grid.sample(p0, ic, seeds[names.index(name)])
            err = np.abs(s.position_m - ref_pos).max()
            assert err < 1e-6, f"weight {weight}: seed {name} is {err:.1f} m off the line"


def test_plan_from_a_banked_turn_without_previous_plan(planner, aircraft):
    """From a steady 10 deg banked turn with no previous plan (initial jerk taken as zero) the
    plan must stay within limits. (With the L-BFGS-B solver it overshot the thrust limit.)"""
    phi = 10.0 * DEG
    n = 1.0 / math.cos(phi)
    inputs = [phi, float(aircraft.drag_n(30.0, n)), n]
    state = np.array([0.0, 10.0, 1000.0, 0.0, 0.3, 30.0])
    plan = planner.plan(state, 0.0, REFERENCE, inputs=inputs)
    assert_valid_plan(plan, planner)
    assert plan.within_limits, limit_violations(aircraft, plan)


# ---------------------------------------------------------------------------------------------
# Plan API


def test_plan_at_matches_samples_on_the_grid(scenario_b_plan):
    plan = scenario_b_plan
    at = plan.at(plan.t_grid_s)
    s = plan.samples
    np.testing.assert_allclose(at.position_m, s.position_m, rtol=1e-12, atol=1e-8)
    np.testing.assert_allclose(at.velocity_mps, s.velocity_mps, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(at.acceleration_mps2, s.acceleration_mps2, atol=1e-10)
    np.testing.assert_allclose(at.jerk_mps3, s.jerk_mps3, atol=1e-10)
    # Between grid points: velocity is the derivative of position (central difference).
    t = np.array([12.34, 55.5, 99.0])
    h = 1e-3
    fd = (plan.at(t + h).position_m - plan.at(t - h).position_m) / (2 * h)
    np.testing.assert_allclose(plan.at(t).velocity_mps, fd, atol=1e-6)
    np.testing.assert_allclose(plan.at([0.0]).position_m[0], CRUISE[:3], atol=1e-12)
    np.testing.assert_allclose(plan.at(0.0).velocity_mps[0], [30.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("t", [-0.5, 100.01, [10.0, 120.0], math.nan])
def test_plan_at_outside_horizon_names_t_s(scenario_b_plan, t):
    with pytest.raises(ValueError, match=r"^t_s:"):
        scenario_b_plan.at(t)


def test_plan_flat_state_terms_and_bookkeeping(planner, aircraft, scenario_b_plan):
    plan = scenario_b_plan
    t = np.linspace(0.0, 100.0, 137)
    fs = plan.flat_state_at(t)
    lim = aircraft.limits
    tol = 1e-6
    for name in lim.names():
        lo, hi = getattr(lim, name)
        values = getattr(fs, name)
        assert values.shape == t.shape
        assert values.min() >= lo - tol * (hi - lo) and values.max() <= hi + tol * (hi - lo)
    assert fs.state(plan.at(t).position_m).shape == (137, 6)
    assert sum(plan.terms) == pytest.approx(plan.cost, rel=1e-12)
    assert plan.terms.total == pytest.approx(plan.cost, rel=1e-12)
    problem = problem_and_seeds(planner, CRUISE, 0.0, REFERENCE, SCENARIO_B)[0]
    s = plan.samples
    again = problem.terms(s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:])
    np.testing.assert_allclose(np.array(plan.terms), np.array(again), rtol=1e-9, atol=1e-15)
    assert plan.solve_ms > 0.0
    # the budget applies to the presolve and to the polish
    assert 0 <= plan.iterations <= 2 * planner.config.max_iterations
    assert plan.status in STATUSES and plan.status != "unsafe"
    assert plan.horizon_s == 100.0 and plan.t0_s == 0.0
    assert plan.control_points.shape == (planner.config.control_points, 3)
    assert plan.seed in problem_and_seeds(planner, CRUISE, 0.0, REFERENCE, SCENARIO_B)[4]
    # Plans are immutable.
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.cost = 0.0


def test_zero_iteration_budget_returns_the_best_seed(aircraft):
    """Without a solve the plan is the seed of least cost on the coarse grid (here safe),
    with status SEED and no solver stage."""
    planner = Planner(aircraft, PlannerConfig(max_iterations=0))
    plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert_valid_plan(plan, planner)
    assert plan.iterations == 0 and plan.stages == ()
    assert plan.status == PlanStatus.SEED == "seed" and plan.safe
    setup, seeds, names = planner.seeds(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    every = planner._every
    rows = slice(every, None, every)
    coarse = planner._cost_on(rows, setup.t_abs_s, setup.reference_position_m,
                              setup.reference_velocity_mps,
                              ObstacleField.from_obstacles(SCENARIO_B), np.zeros(3))
    s = planner.grid.sample(setup.position0_m, setup.initial, seeds)
    costs = coarse.batch_total(s.position_m[:, rows], s.velocity_mps[:, rows],
                               s.acceleration_mps2[:, rows])
    best = int(np.argmin(costs))
    assert plan.seed == names[best] and plan.message == f"seed {names[best]} (solver disabled)"
    np.testing.assert_array_equal(plan.free, seeds[best])


def test_candidate_step_equal_to_grid_step_plans(aircraft):
    """candidate_step_s == step_s (every grid row fitted) is legal and plans safely."""
    planner = Planner(aircraft, PlannerConfig(step_s=1.0, candidate_step_s=1.0))
    plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert_valid_plan(plan, planner)
    assert predicted_margins(plan, SCENARIO_B).min() > 0.0


def test_presolve_failure_is_polished_from_the_seed(monkeypatch, aircraft):
    """A presolve that raises must not lose the replan: the full-grid solve starts from the
    seed, the plan is still safe, and its stages say what happened."""
    import splinecas.planner as planner_module

    original = planner_module.levenberg_marquardt
    calls = []

    def first_call_fails(problem, traj, *args, **kwargs):
        calls.append(problem)
        if len(calls) == 1:  # the presolve is the first solve of a replan
            raise FloatingPointError("injected")
        return original(problem, traj, *args, **kwargs)

    planner = Planner(aircraft)
    reference_plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert [stage.grid for stage in reference_plan.stages] == ["coarse", "full"]
    assert all(stage.error is None for stage in reference_plan.stages)
    monkeypatch.setattr(planner_module, "levenberg_marquardt", first_call_fails)
    plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert len(calls) == 2
    coarse, full = plan.stages
    assert (coarse.grid, coarse.iterations, coarse.status, coarse.error) == (
        "coarse", 0, None, "injected")
    assert full.grid == "full" and full.error is None and full.iterations > 0
    assert plan.message.startswith("presolve failed (injected); 0 iterations on the coarse")
    assert plan.safe and plan.status in (PlanStatus.OPTIMAL, PlanStatus.ITERATION_LIMIT)
    # the same optimum, found the long way
    assert plan.cost == pytest.approx(reference_plan.cost, rel=1e-3)


def test_polish_budget(aircraft):
    """polish_max_iterations bounds the full-grid polish after a presolve; 0 flies the
    presolved plan (reported as "iteration-limit"), still safe here."""
    with pytest.raises(ValueError, match="polish_max_iterations"):
        PlannerConfig(polish_max_iterations=-1)
    with pytest.raises(ValueError, match="polish_max_iterations"):
        PlannerConfig(polish_max_iterations=True)
    plan = Planner(aircraft, PlannerConfig(polish_max_iterations=0)).plan(
        CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert ", 0 on the full grid" in plan.message
    assert plan.status == "iteration-limit" and plan.safe
    full = Planner(aircraft, PlannerConfig(polish_max_iterations=200)).plan(
        CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert full.cost <= plan.cost


# ---------------------------------------------------------------------------------------------
# many static obstacles: culled with a k-d tree, the same plan


@pytest.mark.parametrize("seed", [0, 1])
def test_culling_many_static_obstacles_gives_the_plan_of_all_of_them(aircraft, monkeypatch,
                                                                      seed):
    """A block of 600 buildings (bench.run.building_block): the culled replan (the default
    above CULL_ABOVE static obstacles) equals the replan on all of them, to the penalty
    solver's tolerance (the sums over obstacles are rounded in another order); its margin is
    measured to every obstacle (brute force here)."""
    import splinecas.planner as planner_module
    from splinecas.bench.run import building_block

    obstacles = building_block(600, seed)
    planner = Planner(aircraft)
    culled = planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, obstacles)
    monkeypatch.setattr(planner_module, "CULL_ABOVE", 10_000)
    full = planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, obstacles)
    assert culled.cost == pytest.approx(full.cost, rel=1e-6)
    np.testing.assert_allclose(culled.samples.position_m, full.samples.position_m, atol=0.05)
    assert (culled.status, culled.seed) == (full.status, full.seed)
    # a detour (the reference runs into raised buildings; straight flight costs ~1e-19)
    assert full.cost > 1e-4 and culled.safe
    assert culled.min_margin_m <= predicted_margins(culled, obstacles).min()
    assert culled.min_margin_m == pytest.approx(dense_margin_m(culled, obstacles, 5001),
                                                abs=0.05)


def test_the_culled_margin_spans_the_same_points_as_the_planner_s(aircraft):
    # a static zone 40 m behind the start: the margin is the plan's from its first grid point
    # after the start on, with 1 static obstacle as with 41 (the cull's own check of every
    # static obstacle counted the start point too: 40 m against 46 m)
    behind = SphereObstacle((-60.0, 0.0, 1000.0), 20.0, id="behind")
    far = [SphereObstacle((5000.0 + 100.0 * k, 3000.0, 1000.0), 10.0, id=f"far{k}")
           for k in range(40)]
    planner = Planner(aircraft)
    margins = [planner.plan(CRUISE_Y0, 0.0, REFERENCE_Y0, obstacles).min_margin_m
               for obstacles in ([behind], [behind, *far])]
    assert margins[0] == pytest.approx(margins[1], abs=1e-9)
    assert margins[0] > 40.0 + 1.0  # (the start, at 40 m, is not part of the plan's span)


@pytest.mark.parametrize("x0_m", [7008.0, 7024.0, 7040.0])
def test_safe_plan_stays_outside_a_small_fast_zone_between_grid_points(aircraft, x0_m):
    """A 20 m zone closing head-on at 280 m/s moves 56 m per 0.2 s step, more than its
    diameter: a plan judged on the grid points alone can fly through it. The reported margin
    must be the plan's own, checked every millisecond."""
    planner = Planner(aircraft)
    state = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    zone = SphereObstacle((x0_m, 0.0, 1000.0), 20.0, velocity_mps=(-250.0, 0.0, 0.0), id="fast")
    plan = planner.plan(state, 0.0, LineReference((0.0, 0.0, 1000.0), 0.0, 30.0), [zone])
    dense = dense_margin_m(plan, [zone])
    assert plan.min_margin_m == pytest.approx(dense, abs=0.05)
    assert plan.safe and dense > 0.0


def test_a_plan_is_read_only(scenario_b_plan):
    """A plan edited where it is flown must not reach the next replan (``previous``) unseen:
    its arrays refuse writes, and so do a pickled copy's."""
    import pickle

    plan = scenario_b_plan
    for array in (plan.free, plan.initial, plan.position0_m, plan.wind_mps,
                  plan.samples.position_m, plan.samples.jerk_mps3):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0
    copy = pickle.loads(pickle.dumps(plan))
    np.testing.assert_array_equal(copy.free, plan.free)
    assert not copy.free.flags.writeable
    assert not copy.grid.pos_free.flags.writeable and not copy.grid.t_s.flags.writeable


def test_a_budget_spent_before_the_first_step_flies_the_seed(aircraft):
    """The solver made no step: the plan is the seed, and says so (not ``time-limit``)."""
    obstacle = SphereObstacle((2000.0, 0.0, 1000.0), 200.0, velocity_mps=(-18.0, 0.0, 0.0))
    spent = Planner(aircraft, PlannerConfig(time_budget_s=1e-9)).plan(CRUISE, 0.0, REFERENCE,
                                                                      [obstacle])
    disabled = Planner(aircraft, PlannerConfig(max_iterations=0)).plan(CRUISE, 0.0, REFERENCE,
                                                                       [obstacle])
    assert (spent.status, spent.iterations) == (PlanStatus.SEED, 0)
    assert "time budget reached before the solver's first step" in spent.message
    np.testing.assert_array_equal(spent.free, disabled.free)


def test_the_time_budget_covers_the_search_for_a_safe_plan(aircraft):
    """With no safe plan, a replan searches every seed, then plans again with the finer basis;
    past its budget it flies the safest it has looked at and says what it left out."""
    closing = SphereObstacle((420.0, 0.0, 1000.0), 200.0, velocity_mps=(-60.0, 0.0, 0.0),
                             id="unavoidable")
    unbounded = Planner(aircraft).plan(CRUISE, 0.0, REFERENCE, [closing])
    assert unbounded.status == PlanStatus.UNSAFE
    assert "time budget" not in unbounded.message
    bounded = Planner(aircraft, PlannerConfig(time_budget_s=1e-9)).plan(CRUISE, 0.0, REFERENCE,
                                                                        [closing])
    assert bounded.status == PlanStatus.UNSAFE and not bounded.finer_basis
    assert "not every seed checked: time budget reached" in bounded.message
    assert "the finer basis not tried: time budget reached" in bounded.message
    assert np.isfinite(bounded.samples.position_m).all()
    assert bounded.min_margin_m < 0.0  # (flagged: the intrusion it predicts)


class _Custom(LineReference):
    """A user's reference: the line's samples, then ``change`` applied to them."""

    def __init__(self, change):
        super().__init__((0.0, 0.0, 1000.0), 0.0, 30.0)
        self._change = change

    def sample(self, t_s):
        return self._change(*super().sample(t_s))


@pytest.mark.parametrize(("change", "expected"), [
    (lambda p, v, a: (np.where(p[:, :1] > 899.0, np.nan, p), v, a),
     r"reference: _Custom.sample: expected finite pos_m, got \d+ non-finite rows, the first "
     r"\[nan, nan, nan\] at t = 30"),
    (lambda p, v, a: (p[:-1], v, a), r"reference: _Custom.sample: expected pos_m of shape "
                                     r"\(501, 3\)"),
    (lambda p, v, a: (p, v.tolist(), np.full_like(a, np.inf)), r"expected finite acc_mps2"),
    (lambda p, v, a: (p, v), r"a tuple \(pos_m, vel_mps, acc_mps2\), got tuple"),
])
def test_a_reference_that_samples_garbage_is_named(planner, change, expected):
    """A user's Reference subclass whose samples are not finite (N + 1, 3) numbers is refused
    with its name (a NaN made every plan NaN; a short array failed deep inside)."""
    with pytest.raises(ValueError, match=expected):
        planner.plan(CRUISE, 0.0, _Custom(change))


def test_a_reference_sampled_in_single_precision_plans_as_in_double(planner):
    double = planner.plan(CRUISE, 0.0, _Custom(lambda p, v, a: (p, v, a)))
    single = planner.plan(CRUISE, 0.0, _Custom(
        lambda p, v, a: (p.astype(np.float32), v.astype(np.float32), a)))
    np.testing.assert_allclose(single.samples.position_m, double.samples.position_m, atol=0.05)


def test_seeds_checks_its_arguments_as_plan_does(planner):
    with pytest.raises(ValueError, match=r"state: expected 6 finite numbers"):
        planner.seeds(CRUISE[:5], 0.0, REFERENCE)
    with pytest.raises(ValueError, match=r"reference: expected a Reference"):
        planner.seeds(CRUISE, 0.0, "line")
    inside = SphereObstacle((50.0, 10.0, 1000.0), 200.0, id="blob")
    seeds = planner.seeds(CRUISE, 0.0, REFERENCE, [inside])  # (diagnostics: allowed inside)
    assert seeds.coefficients.shape[0] == len(seeds.names)


def test_a_previous_plan_cut_short_is_refused(planner, scenario_b_plan):
    samples = scenario_b_plan.samples
    cut = dataclasses.replace(scenario_b_plan, samples=dataclasses.replace(
        samples, jerk_mps3=samples.jerk_mps3[:10]))
    with pytest.raises(ValueError, match=r"previous: expected a plan with finite coefficients "
                                         r"and samples on its grid"):
        planner.plan(CRUISE, 0.0, REFERENCE, previous=cut)


@pytest.mark.parametrize(("kwargs", "expected"), [
    (dict(horizon_s=100.1), r"horizon_s: expected a whole number of steps of step_s = 0.2 s, "
                            r"got 100.1 s"),
    (dict(candidate_step_s=0.3), r"candidate_step_s: expected a whole multiple of step_s"),
    (dict(candidate_step_s=0.6), r"candidate_step_s: expected to divide the horizon \(100 s\)"),
    (dict(degree=True), r"degree: expected an integer >= 3, got True"),
])
def test_planner_config_names_the_setting_at_fault(kwargs, expected):
    with pytest.raises(ValueError, match=expected):
        PlannerConfig(**kwargs)


def test_planner_config_takes_numpy_integers():
    config = PlannerConfig(control_points=np.int64(12), max_iterations=np.int32(30),
                           degree=np.int64(5))
    assert config.control_points == 12 and config.max_iterations == 30


def test_planning_leaves_the_callers_arrays_writable(planner):
    state, wind = CRUISE.copy(), np.array([3.0, -1.0, 0.0])
    plan = planner.plan(state, 0.0, REFERENCE, wind_mps=wind)
    assert state.flags.writeable and wind.flags.writeable
    wind[0] = 99.0  # the plan keeps its own copy
    assert plan.wind_mps[0] == 3.0


def test_safety_ranks_order_zones_then_limits():
    from splinecas.planner import SafetyRank

    out_within, out_over = SafetyRank.of(5.0, True), SafetyRank.of(0.0, False)
    in_within, in_over = SafetyRank.of(-1.0, True), SafetyRank.of(-1.0, False)
    assert out_within.safe and not out_over.safe and not in_within.safe
    # outside every zone first, then within the limits
    assert out_within.safer_than(out_over) and out_over.safer_than(in_within)
    assert in_within.safer_than(in_over) and not in_over.safer_than(in_within)
    assert not out_within.safer_than(SafetyRank.of(50.0, True))  # (both safe: equal)
    # both inside: every metre of depth counts, then the limits
    assert SafetyRank.of(-95.0, False).safer_than(SafetyRank.of(-96.0, True))
    assert not SafetyRank.of(-96.0, True).safer_than(SafetyRank.of(-95.0, False))


@pytest.mark.parametrize(("times", "expected"), [
    ([], r"t_s: expected a number or a non-empty 1-D array of times \(s\), got shape \(0,\)"),
    ("10", r"t_s: expected finite times \(s\)"),
    (True, r"t_s: expected finite times \(s\)"),
    ([1j], r"t_s: expected finite times \(s\)"),
    ([[1.0, 2.0]], r"got shape \(1, 2\)"),
    ([200.0], r"t_s: expected times within \[0.0, 100.0\] s"),
])
def test_plan_at_names_bad_times(free_plan, times, expected):
    with pytest.raises(ValueError, match=expected):
        free_plan.at(times)
    with pytest.raises(ValueError, match=expected):
        free_plan.flat_state_at(times)


def test_plan_at_takes_a_number_or_times(free_plan):
    one = free_plan.at(10)
    assert one.position_m.shape == (1, 3)
    np.testing.assert_array_equal(one.position_m, free_plan.at([10.0, 20.0]).position_m[:1])


def _one_side_at_a_time_by_pairs(directions, allowance_m, k_cpa, seed_offset_m):
    """The trim of opposite held sides written pair by pair (the oracle of the vectorised
    ``planner._one_side_at_a_time``)."""
    order = np.argsort(k_cpa, kind="stable")
    for i, r in enumerate(order):
        trimmed = False
        for q in order[:i]:
            if k_cpa[q] == 0:
                continue
            if (np.einsum("nj,nj->n", directions[r], directions[q]) < -1e-9).any():
                directions[r, :k_cpa[q] + 1] = 0.0
                trimmed = True
        on = np.flatnonzero(np.any(directions[r] != 0.0, axis=1))
        if trimmed and on.size:
            allowance_m[r] = max(allowance_m[r],
                                 -float(np.dot(seed_offset_m[on[0]], directions[r, on[0]])))


@pytest.mark.parametrize("seed", range(6))
def test_one_side_at_a_time_equals_the_pairwise_trim(seed):
    from splinecas.planner import _one_side_at_a_time

    rng = np.random.default_rng(seed)
    s, n = 12, 60
    k_cpa = rng.integers(0, n, s)
    k_cpa[:2] = 0  # (passed already)
    directions = np.zeros((s, n, 3))
    for i in range(s):  # each side held on the points up to its closest approach
        directions[i, :k_cpa[i] + 1, 1] = rng.choice([-1.0, 1.0])
    allowance = rng.uniform(-50.0, 0.0, s)
    offset = rng.normal(0.0, 30.0, (n, 3))
    d1, a1 = directions.copy(), allowance.copy()
    _one_side_at_a_time(d1, a1, k_cpa, offset)
    d2, a2 = directions.copy(), allowance.copy()
    _one_side_at_a_time_by_pairs(d2, a2, k_cpa, offset)
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(d1, directions)  # (some sides were trimmed)


def test_a_budget_not_reached_gives_the_unbounded_plan(aircraft):
    """The solver runs in chunks of iterations under a budget: the same iterations, the same
    plan to the bit, when the budget is not reached."""
    free = Planner(aircraft).plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    bounded = Planner(aircraft, PlannerConfig(time_budget_s=60.0)).plan(CRUISE, 0.0, REFERENCE,
                                                                        SCENARIO_B)
    assert bounded.iterations == free.iterations > 5
    np.testing.assert_array_equal(bounded.free, free.free)
    assert bounded.status == free.status


def test_the_scipy_solver_says_when_the_budget_stopped_it(aircraft):
    planner = Planner(aircraft, PlannerConfig(solver="scipy-lbfgsb", time_budget_s=1e-9))
    plan = planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    assert [(s.status, s.message) for s in plan.stages] == [
        (PlanStatus.TIME_LIMIT, "time budget reached")]
    assert "StopIteration" not in plan.message


@pytest.mark.parametrize("wind", ["x", [1.0, 2.0], [True, False, False], [np.nan, 0.0, 0.0]])
def test_plan_names_a_bad_wind(planner, wind):
    with pytest.raises(ValueError, match=r"^wind_mps: expected 3 finite numbers"):
        planner.plan(CRUISE, 0.0, REFERENCE, wind_mps=wind)


def test_an_infinite_time_budget_is_no_budget(aircraft):
    free = Planner(aircraft).plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)
    endless = Planner(aircraft, PlannerConfig(time_budget_s=math.inf)).plan(
        CRUISE, 0.0, REFERENCE, SCENARIO_B)
    np.testing.assert_array_equal(endless.free, free.free)
    with pytest.raises(ValueError, match="time_budget_s: expected a positive number"):
        PlannerConfig(time_budget_s=0.0)
