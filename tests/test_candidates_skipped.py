"""The candidate manoeuvres are left out only where they cannot matter
(``PlannerConfig.candidates_above_cost``).

A replan whose cheap seeds (the reference fit, the reference mended within the limits, the
warm start) are safe and cost at most the threshold on the coarse grid is solved from them
alone. The cost is never negative, so such a plan gives away at most the threshold; wherever a
candidate could matter (a zone on the way or within its buffer, a side required or kept the
other way, a plan made without them that is not safe) the plan must be the one made with every
seed, bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner, PlannerConfig, PlanStatus, SafetyRank
from splinecas.reference import LineReference
from splinecas.scenario import load_scenario
from splinecas.simulation import planner_config_for, simulate

CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
HEAD_ON = SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="head-on")
FAR_ABEAM = SphereObstacle((1500.0, 3000.0, 1000.0), 150.0, (0.0, 0.0, 0.0), id="far")
CHEAP_SEEDS = {"reference", "reference within limits", "previous"}
THRESHOLD = PlannerConfig().candidates_above_cost


@pytest.fixture(scope="module")
def aircraft():
    return aerosonde()


def planners(aircraft, **settings):
    """The planner as configured (the default threshold) and the same one with every seed."""
    return (Planner(aircraft, PlannerConfig(**settings)),
            Planner(aircraft, PlannerConfig(candidates_above_cost=None, **settings)))


def state_on(plan, t_s):
    """The state ``[x, y, z, gamma, chi, V]`` and inputs ``[phi, T, n]`` of ``plan`` at
    ``t_s`` (no wind)."""
    fs = plan.flat_state_at(t_s)
    x = np.concatenate([plan.at(t_s).position_m[0], [float(fs.flight_path_rad[0]),
                                                    float(fs.heading_rad[0]),
                                                    float(fs.speed_mps[0])]])
    u = np.array([float(fs.bank_rad[0]), float(fs.thrust_n[0]), float(fs.load_factor[0])])
    return x, u


@pytest.mark.parametrize("offset_m", [0.0, 20.0])
def test_a_quiet_replan_gives_the_plan_of_every_seed_within_the_threshold(aircraft, offset_m):
    lazy, full = planners(aircraft)
    state = CRUISE + np.array([0.0, offset_m, 0.0, 0.0, 0.0, 0.0])
    first = full.plan(state, 0.0, REFERENCE, [FAR_ABEAM])
    # a warm replan 10 s on, from where the first plan put the aircraft
    x10, u10 = state_on(first, 10.0)
    for previous, t0, x, u in ((None, 0.0, state, None), (first, 10.0, x10, u10)):
        a = lazy.plan(x, t0, REFERENCE, [FAR_ABEAM], inputs=u, previous=previous)
        b = full.plan(x, t0, REFERENCE, [FAR_ABEAM], inputs=u, previous=previous)
        assert a.seed in CHEAP_SEEDS and not a.candidates and b.candidates
        assert a.status == PlanStatus.OPTIMAL and a.safe and b.safe
        assert a.cost <= b.cost + THRESHOLD
        # in practice the same plan: the solver converges to the same optimum from either
        assert np.abs(a.samples.position_m - b.samples.position_m).max() < 0.05


def test_a_conflict_replan_is_made_with_every_seed(aircraft):
    lazy, full = planners(aircraft)
    a = lazy.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON])
    b = full.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON])
    assert a.seed not in CHEAP_SEEDS and a.candidates  # (a candidate seeds the avoidance)
    assert a.seed == b.seed and np.array_equal(a.free, b.free) and a.cost == b.cost


def test_a_safe_plan_without_candidates_is_kept_optimal_or_not(aircraft):
    # no polish: the solve from the reference fit ends at its budget, not "optimal"; it is
    # safe and costs no more than its seed, so it is kept (made again with every seed, such
    # replans gave the same plan in twice the time)
    lazy, full = planners(aircraft, max_iterations=1, polish_max_iterations=0)
    a = lazy.plan(CRUISE, 0.0, REFERENCE)
    b = full.plan(CRUISE, 0.0, REFERENCE)
    assert a.status == b.status == PlanStatus.ITERATION_LIMIT and a.safe and b.safe
    assert not a.candidates and a.seed in CHEAP_SEEDS and b.seed not in CHEAP_SEEDS
    assert a.cost <= b.cost + THRESHOLD


def test_an_unsafe_plan_without_candidates_is_made_again_with_every_seed(aircraft,
                                                                         monkeypatch):
    # the plan made without the candidates judged unsafe (injected: such plans are rare, a
    # seed quiet on the coarse grid whose plan breaks a limit between its points): the
    # candidates are the escape options, and the replan is the one made with every seed
    lazy, full = planners(aircraft)
    b = full.plan(CRUISE, 0.0, REFERENCE, [FAR_ABEAM])
    choose = Planner._choose
    first = []

    def unsafe_first(self, problem, p0, ic, options, *args, **kwargs):
        chosen, searched = choose(self, problem, p0, ic, options, *args, **kwargs)
        if not first:
            first.append(chosen)
            chosen = chosen._replace(rank=SafetyRank.of(-1.0, True))
        return chosen, searched

    monkeypatch.setattr(Planner, "_choose", unsafe_first)
    a = lazy.plan(CRUISE, 0.0, REFERENCE, [FAR_ABEAM])
    assert first and first[0].option.status == PlanStatus.OPTIMAL  # (the attempt without)
    assert a.candidates and a.seed == b.seed and np.array_equal(a.free, b.free) and a.safe


def test_a_cheap_seed_within_a_zone_buffer_brings_the_candidates_back(aircraft):
    # a small fast zone climbing through the path 25 m to the left at t = 40.5 s, between the
    # coarse grid's points: its penalty there is small, but the reference fit passes within
    # its 20 m buffer, so the replan is the one made with every seed
    fast = SphereObstacle((30.0 * 40.5, 35.0, 1000.0 - 120.0 * 40.5), 10.0, (0.0, 0.0, 120.0),
                          id="fast")
    lazy, full = planners(aircraft)
    a = lazy.plan(CRUISE, 0.0, REFERENCE, [fast])
    b = full.plan(CRUISE, 0.0, REFERENCE, [fast])
    assert a.candidates and a.seed == b.seed and np.array_equal(a.free, b.free)
    assert a.safe


@pytest.mark.parametrize("settings", [{"time_budget_s": 1e-9}, {"max_iterations": 0}],
                         ids=["budget-spent", "solver-off"])
def test_a_safe_seed_the_solver_could_not_improve_is_not_made_again(aircraft, settings):
    # a budget spent before the solver's first step, or the solver off: the cheap seed is
    # flown (status seed, safe), not planned a second time with every seed past the budget
    lazy = Planner(aircraft, PlannerConfig(**settings))
    plan = lazy.plan(CRUISE, 0.0, REFERENCE, [FAR_ABEAM])
    assert plan.status == PlanStatus.SEED and plan.safe
    assert not plan.candidates and plan.seed in CHEAP_SEEDS


def test_a_cheap_seed_on_the_other_side_of_a_kept_side_brings_the_candidates_back(aircraft):
    # the previous plan held a side for the obstacle far abeam (made up: either side); the
    # cheap seeds pass it on one side only, so for the other side the replan is the one made
    # with every seed (whose seed choice keeps sides by its hysteresis)
    lazy, full = planners(aircraft)
    first = full.plan(CRUISE, 0.0, REFERENCE, [FAR_ABEAM])
    x10, u10 = state_on(first, 10.0)
    left_out = []
    for side in (-1, 1):
        previous = dataclasses.replace(first, sides={FAR_ABEAM.id: side})
        a = lazy.plan(x10, 10.0, REFERENCE, [FAR_ABEAM], inputs=u10, previous=previous)
        b = full.plan(x10, 10.0, REFERENCE, [FAR_ABEAM], inputs=u10, previous=previous)
        if not a.candidates:
            left_out.append(side)
        else:
            assert a.seed == b.seed and np.array_equal(a.free, b.free)
    assert len(left_out) == 1


def test_a_closed_loop_flies_the_same_avoidance(aircraft):
    # paper-b in closed loop: the conflict replans are made with every seed, the quiet ones
    # (after both passes) without the candidates; the flight is the same to millimetres
    scenario = load_scenario("paper-b")
    runs = [simulate(scenario, planner_config=planner_config_for(
        scenario, candidates_above_cost=threshold)) for threshold in (THRESHOLD, None)]
    seeds = [[plan.seed for plan in run.plans] for run in runs]
    cheap = [i for i, seed in enumerate(seeds[0]) if seed in CHEAP_SEEDS]
    assert len(cheap) >= 5  # (some replans left the candidates out)
    assert any(seed not in CHEAP_SEEDS for seed in seeds[1])
    assert runs[0].t_s.shape == runs[1].t_s.shape
    assert np.abs(runs[0].state[:, :3] - runs[1].state[:, :3]).max() < 0.05
    for run in runs:
        assert all(plan.safe for plan in run.plans)


def test_the_threshold_is_checked(aircraft):
    with pytest.raises(ValueError, match="candidates_above_cost"):
        PlannerConfig(candidates_above_cost=-0.1)
    with pytest.raises(ValueError, match="candidates_above_cost"):
        PlannerConfig(candidates_above_cost=float("nan"))
