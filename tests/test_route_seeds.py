"""The seeds that keep an aircraft on a route with corners, and on it past another aircraft.

- Where the reference turns within the horizon, its least-squares fit breaks the limits
  (a fillet takes about as long as a knot span); the planner then also seeds from the fit
  brought within the limits, and plans the corner to the optimum that an independent solver
  (SciPy's L-BFGS-B, started from the same fit, run to convergence) finds.
- Where a seed that follows the reference crosses another aircraft's zone and the cheapest
  seed turns away for the whole horizon, the planner starts from the one whose solve ends
  lower (the solve from each, run to the end, is the oracle).
"""

from __future__ import annotations

import math

import numpy as np

from splinecas.aircraft import aerosonde
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference, WaypointReference

AC = aerosonde()
SPEED = 30.0
# a square corner 330 m ahead (11 s), the default 20 deg fillet (247 m)
CORNER = WaypointReference(np.array([[0.0, 0.0, 1000.0], [600.0, 0.0, 1000.0],
                                     [600.0, 2000.0, 1000.0]]), SPEED,
                           SPEED**2 / (9.81 * math.tan(math.radians(20.0))))
START = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, SPEED])


def _within_limits(planner, setup, z):
    s = planner.grid.sample(setup.position0_m, setup.initial, z)
    return setup.cost.safety(s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:])[1]


def test_a_corner_breaks_the_fit_and_the_seed_within_limits_is_added():
    planner = Planner(AC)
    seeds = planner.seeds(START, 0.0, CORNER)
    names = list(seeds.names)
    # the regime: the plain fit of the turning reference breaks a limit
    assert not _within_limits(planner, seeds.setup, seeds.coefficients[names.index("reference")])
    assert "reference within limits" in names
    z = seeds.coefficients[names.index("reference within limits")]
    assert _within_limits(planner, seeds.setup, z)


def test_a_straight_reference_flown_on_track_gets_no_extra_seed():
    planner = Planner(AC)
    line = LineReference([0.0, 0.0, 1000.0], 0.0, SPEED)
    names = planner.seeds(START, 0.0, line).names
    assert "reference within limits" not in names
    assert names[-1] == "reference"


def test_the_corner_is_planned_to_the_optimum_an_independent_solver_finds():
    planner = Planner(AC)
    plan = planner.plan(START, 0.0, CORNER)
    assert str(plan.status) == "optimal"
    assert plan.within_limits
    # the oracle: L-BFGS-B from the plain fit, with a budget it does not reach
    oracle = Planner(AC, PlannerConfig(solver="scipy-lbfgsb", max_iterations=5000,
                                       fallback_control_points=None)).plan(START, 0.0, CORNER)
    assert oracle.within_limits
    assert plan.cost <= oracle.cost * 1.01 + 1e-4
    # and the corner is flown: never more than 40 m from the route (the fillet is cut)
    assert float(np.max(CORNER.cross_track_m(plan.samples.position_m))) < 40.0


def _crossed_corner():
    """The corner, and an aircraft crossing the route 30 s ahead, just past the corner (its
    zone on the reference: every seed that follows the route crosses it)."""
    pos = CORNER.sample(np.array([30.0]))[0][0]
    velocity = np.array([SPEED, 0.0, 0.0])
    other = SphereObstacle(tuple(pos - 30.0 * velocity), 150.0, tuple(velocity), id="other")
    return ObstacleField.from_obstacles([other])


def test_the_seed_whose_solve_ends_lower_is_the_one_solved():
    planner = Planner(AC)
    field_ = _crossed_corner()
    seeds = planner.seeds(START, 0.0, CORNER, field_)
    setup = seeds.setup
    p0, ic = setup.position0_m, setup.initial
    every = planner._every
    coarse = planner._cost_on(slice(every, None, every), setup.t_abs_s,
                              setup.reference_position_m, setup.reference_velocity_mps,
                              field_, np.zeros(3))
    samples = planner._coarse_samples(p0, ic, seeds.coefficients)
    cheapest, _ = planner._cheapest_seed(coarse, seeds.coefficients, samples)
    chosen = planner._best_seed(coarse, p0, ic, seeds.coefficients)

    def solved(i):
        sol = planner._solve(setup.cost, p0, ic, seeds.coefficients[i], math.inf,
                             coarse)
        s = planner.grid.sample(p0, ic, sol.z)
        return setup.cost.terms(s.position_m[1:], s.velocity_mps[1:],
                                s.acceleration_mps2[1:]).total, str(sol.status)

    # the regime: the cheapest seed flies on past the corner and its solve stalls there
    assert chosen != cheapest
    stalled, status = solved(cheapest)
    assert status == "iteration-limit" and stalled > 50.0
    found, status = solved(chosen)
    assert status == "optimal" and found < 0.1 * stalled
    plan = planner.plan(START, 0.0, CORNER, field_)
    # (the replan also holds the side the seed passes on: a solve of its own)
    assert plan.safe and plan.seed == seeds.names[chosen]
    assert plan.cost < 0.1 * stalled
