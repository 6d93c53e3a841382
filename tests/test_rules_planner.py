"""Planner.plan(..., sides=): the plan passes on the required side, outside every zone, with
no first move the other way; seeds are filtered to compliant ones; the boundary checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner, PlannerConfig, SideRequest
from splinecas.reference import LineReference
from splinecas.rules.shaping import seed_sides

CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
HEAD_ON = SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="intruder1")
OVERTAKEN = SphereObstacle((1200.0, 10.0, 1000.0), 200.0, (12.0, 0.0, 0.0), id="intruder2")


@pytest.fixture(scope="module")
def planner():
    return Planner(aerosonde())


def passed_side(plan, obstacles):
    """The side (relative frame) and distance of the plan's closest approach to each."""
    t = plan.t_grid_s
    centers = np.stack([ob.center_at(t) for ob in obstacles])
    sides, _, dist = seed_sides(t, plan.samples.position_m[None], centers)
    return sides[0], dist[0]


def wrong_way_m(plan, side_of_offset):
    """How far the plan moves across the reference to the side opposite ``side_of_offset``
    (+1: +y) before its largest offset."""
    y = plan.samples.position_m[:, 1] - 10.0
    k = int(np.argmax(np.abs(y)))
    assert np.sign(y[k]) == side_of_offset
    return max(0.0, float(np.max(-side_of_offset * y[:k + 1])))


@pytest.mark.parametrize("side", [-1, 1])
def test_head_on_passes_on_the_required_side_outside_the_zone(planner, side):
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON], sides={"intruder1": side})
    got, dist = passed_side(plan, [HEAD_ON])
    assert got[0] == side
    assert plan.safe and dist[0] >= HEAD_ON.radius_m
    assert plan.sides == {"intruder1": side}
    # for a head-on pair the relative-frame side is the ownship's own left/right
    assert wrong_way_m(plan, side) < 1.0


def test_overtaking_on_the_right_against_the_planners_own_choice(planner):
    """A head-on intruder and a slower one ahead (closest approaches at 42 and 67 s): required
    to pass both on the right, the plan does, outside both zones."""
    free = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON, OVERTAKEN])
    ruled = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON, OVERTAKEN],
                         sides={"intruder1": -1, "intruder2": -1})
    got, dist = passed_side(ruled, [HEAD_ON, OVERTAKEN])
    assert list(got) == [-1, -1]
    assert ruled.safe and np.all(dist >= 200.0)
    assert ruled.cost < 1.2 * free.cost  # the rule costs little here


def test_the_jog_fix_holds_the_best_seeds_side(planner):
    """No rule: the plan keeps the side of its best seed from the start (no first move
    towards the threat); without the fix the 12-point basis drifts 28 m the wrong way."""
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON])
    side = int(np.sign(plan.samples.position_m[np.argmax(np.abs(
        plan.samples.position_m[:, 1] - 10.0)), 1] - 10.0))
    assert wrong_way_m(plan, side) < 1.0
    assert plan.sides == {"intruder1": passed_side(plan, [HEAD_ON])[0][0]}
    off = Planner(aerosonde(), PlannerConfig(seed_side_reach_m=None)).plan(
        CRUISE, 0.0, REFERENCE, [HEAD_ON])
    assert wrong_way_m(off, side) > 10.0 and off.sides == {}
    assert plan.safe and off.safe


def test_far_obstacles_get_no_side(planner):
    far = SphereObstacle((1500.0, 1500.0, 1000.0), 150.0, id="far")
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [far])
    assert plan.sides == {}


def test_a_window_in_the_past_is_no_requirement(planner):
    a = planner.plan(CRUISE, 10.0, REFERENCE, [HEAD_ON],
                     sides={"intruder1": SideRequest(1, 0.0, 5.0)})
    b = planner.plan(CRUISE, 10.0, REFERENCE, [HEAD_ON])
    np.testing.assert_array_equal(a.free, b.free)


def test_the_seeds_are_restricted_to_compliant_ones(planner):
    """With a required left pass the seed is a left turn: the solve starts on the side of
    the wall it must end on."""
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON], sides={"intruder1": 1})
    assert plan.seed.startswith("bank=max")  # a left turn
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON], sides={"intruder1": -1})
    assert plan.seed.startswith("bank=min")


@pytest.mark.parametrize("sides, match", [
    ({"nobody": 1}, "no obstacle"),
    ({"intruder1": 2}, "side of -1, 0 or"),
    ({"intruder1": True}, "side of -1, 0 or"),
    ({"intruder1": SideRequest(1, 5.0, 1.0)}, "start_s <= end_s"),
    ({"intruder1": SideRequest(1, math.nan)}, "start_s <= end_s"),
    ([("intruder1", 1)], "mapping"),
])
def test_sides_are_checked(planner, sides, match):
    with pytest.raises(ValueError, match=match):
        planner.plan(CRUISE, 0.0, REFERENCE, [HEAD_ON], sides=sides)


def test_a_side_for_an_obstacle_not_yet_known_is_ignored(planner):
    later = SphereObstacle((2000.0, 10.0, 1000.0), 200.0, appears_s=50.0, id="popup")
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [later], sides={"popup": 1})
    assert plan.sides == {}
