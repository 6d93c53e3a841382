"""Head-on meetings without the rules: the side of the straight-line miss is widened, never
crossed over, and the first move is never towards the threat.

The oracle is the geometry itself: the reference is the x axis, so the lateral offset of the
flown track is its y coordinate, and the side the reference's straight-line miss leaves is
set when the encounter is built (the other aircraft's centre at the closest approach is
placed at a chosen offset across the relative velocity). Each case is also flown or planned
with the preference off, to show that it really is the case the preference is for.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference
from splinecas.rules.compliance import passing_side
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate

SPEED = 30.0
ALT = 1000.0
REFERENCE = LineReference((0.0, 0.0, ALT), 0.0, SPEED)
CRUISE = np.array([0.0, 0.0, ALT, 0.0, 0.0, SPEED])


def intruder_start(miss_m, dz_m, t_cpa_s, velocity):
    """Start of an intruder flying ``velocity`` (2,) whose straight-line closest approach to
    the reference (the x axis at 30 m/s) is at ``t_cpa_s``, ``miss_m`` to the ownship's side
    of it (+ the ownship passes on its left, across the relative velocity) and ``dz_m`` below
    the ownship's level."""
    v = np.asarray(velocity, dtype=float)
    rel = np.array([SPEED, 0.0]) - v
    e = rel / np.hypot(*rel)
    own = np.array([SPEED * t_cpa_s, 0.0])
    # ownship minus intruder at the closest approach is miss * rot90(e)
    at_cpa = own - miss_m * np.array([-e[1], e[0]])
    xy = at_cpa - t_cpa_s * v
    return np.array([xy[0], xy[1], ALT - dz_m])


def straight_miss(start, velocity):
    """The reference's straight-line miss of an intruder (independent of the planner): the
    side (+1 the ownship passes on its left) and the distance, sampled every 0.1 s."""
    t = np.arange(0.0, 200.0, 0.1)
    own = np.stack([SPEED * t, 0 * t, np.full_like(t, ALT)], axis=1)
    other = start + t[:, None] * np.array([velocity[0], velocity[1], 0.0])
    got = passing_side(t, own, other)
    return int(got.side), float(np.min(np.linalg.norm(own - other, axis=1)))


# --- the first plan: a crossing-over seed is no longer taken

# campaign `straight`, head-on family, seed 11, encounter 230: the reference misses the
# intruder's centre by 94 m on the left (inside the 150 m zone), 27 m above it; the best
# seed on the coarse grid turned right and climbed, the side term held the right, and the
# plans stopped at their budget at cost 1.3 until the side flipped at 40 s (a 13 m jog)
VELOCITY_230 = (-32.6, 2.6)
START_230 = intruder_start(94.0, 27.0, 78.6, VELOCITY_230)
INTRUDER_230 = SphereObstacle(tuple(START_230), 150.0, (*VELOCITY_230, 0.0), id="intruder1")


def plan_lateral(plan):
    return plan.samples.position_m[:, 1]


def test_the_encounter_is_built_as_asked():
    side, dist = straight_miss(START_230, VELOCITY_230)
    assert side == 1
    assert dist == pytest.approx(math.hypot(94.0, 27.0), abs=0.5)


def test_the_first_plan_widens_the_miss_rather_than_crossing_over():
    new = Planner(aerosonde()).plan(CRUISE, 0.0, REFERENCE, [INTRUDER_230])
    old = Planner(aerosonde(), PlannerConfig(seed_miss_side_m=None)).plan(
        CRUISE, 0.0, REFERENCE, [INTRUDER_230])
    # the regime: without the preference the first plan crosses over (held right)
    assert old.sides == {"intruder1": -1}
    assert new.sides == {"intruder1": 1}
    assert new.safe
    y = plan_lateral(new)
    t = new.t_grid_s
    assert y.max() > 50.0  # it avoids to the left
    assert y[t < 78.6].min() > -1.0  # and never moves right first
    # widening the miss is the cheaper plan by far (the crossing-over one stopped at its
    # budget: 1.31 against 0.09)
    assert new.cost < 0.5 * old.cost


def test_the_preference_yields_to_kept_and_required_sides_and_is_checked():
    planner = Planner(aerosonde())
    field_ = ObstacleField.from_obstacles([INTRUDER_230])
    p = planner.replan_problem(CRUISE, 0.0, REFERENCE, field_, planner.steady_inputs(CRUISE),
                               None)
    coarse = planner._cost_on(slice(planner._every, None, planner._every), p.t_abs_s,
                              p.reference_position_m, p.reference_velocity_mps, field_,
                              np.zeros(3))
    keep, band = planner._miss_sides(coarse, field_, p.t_abs_s, p.reference_position_m,
                                     None, ())
    np.testing.assert_array_equal(keep, [1])
    assert band == planner.config.seed_side_hysteresis
    # a side already kept from the previous plan wins, with its own band
    kept = (np.array([-1]), 2.0)
    assert planner._miss_sides(coarse, field_, p.t_abs_s, p.reference_position_m, None,
                               kept) is kept
    # a required side (the rules) is not overridden
    required = np.full((1, p.t_abs_s.size - 1), -1)
    assert planner._miss_sides(coarse, field_, p.t_abs_s, p.reference_position_m, required,
                               ()) == ()
    # a static obstacle is left alone (static holds are the reference's own: docs/rules.md)
    static = ObstacleField.from_obstacles([SphereObstacle((2000.0, 94.0, ALT), 150.0)])
    cs = planner._cost_on(slice(planner._every, None, planner._every), p.t_abs_s,
                          p.reference_position_m, p.reference_velocity_mps, static,
                          np.zeros(3))
    assert planner._miss_sides(cs, static, p.t_abs_s, p.reference_position_m, None, ()) == ()
    with pytest.raises(ValueError, match="seed_miss_side_m"):
        PlannerConfig(seed_miss_side_m=-1.0)


# --- the closed loop


def scenario(obstacles=(), traffic=()):
    return parse_scenario({
        "format": 1, "name": "head-on", "description": "head-on", "duration_s": 160,
        "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, ALT], "speed_mps": SPEED, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, ALT], "heading_deg": 0,
                      "speed_mps": SPEED},
        "obstacles": list(obstacles), "traffic": list(traffic)})


def obstacle(start, velocity):
    return {"id": "intruder1", "center_m": [float(v) for v in start], "radius_m": 150,
            "speed_mps": float(np.hypot(*velocity)),
            "heading_deg": float(np.degrees(np.arctan2(velocity[1], velocity[0])))}


def jog_before_pass(y, side):
    """The largest move to the side opposite ``side`` (+1 left) before the offset first
    reaches 50 m on ``side``, m."""
    reached = np.flatnonzero(side * y >= 50.0)
    assert reached.size, "no avoidance on that side"
    return float(max(0.0, np.max(-side * y[:reached[0]])))


# campaign `straight`, head-on family, seed 11: encounter 294 (a 26 m miss on the left, the
# ownship 38 m below the intruder; 8.1 m the wrong way), 138 (65 m on the right, 6.2 m) and
# 230 (above, 13.0 m). In 294 and 138 the best seed descended and slowed: it passed on the
# miss's side but moved no way across it, so nothing was held, and the solved plan's basis
# lobe went 8-12 m the wrong way before its avoidance.
CASES = {
    "294": ((-32.1, 4.4), 25.7, -38.2, 66.2),
    "138": ((-16.9, 2.2), -64.9, -42.6, 66.4),
    "230": (VELOCITY_230, 94.0, 27.3, 78.6),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_head_on_intruder_is_avoided_without_a_move_towards_it(name):
    velocity, miss, dz, t_cpa = CASES[name]
    start = intruder_start(miss, dz, t_cpa, velocity)
    side, _ = straight_miss(start, velocity)
    r = simulate(scenario([obstacle(start, velocity)]), keep_plans=False)
    y = r.position_m[:, 1]
    assert jog_before_pass(y, side) < 3.0
    other = start + r.t_s[:, None] * np.array([velocity[0], velocity[1], 0.0])
    assert np.min(np.linalg.norm(r.position_m - other, axis=1)) > 150.0


def test_an_equipped_pair_without_the_rules_widens_the_same_miss():
    """Two equipped aircraft head-on, the other 40 m to the ownship's right, rules off: the
    straight-line miss is one number for the pair, so both widen it (each passes the other on
    its left) and neither first moves towards the other."""
    sc = scenario(traffic=[{
        "id": "uav2", "aircraft": "aerosonde",
        "start": {"position_m": [4500, -40, ALT], "speed_mps": SPEED, "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4500, -40, ALT], "heading_deg": 180,
                      "speed_mps": SPEED},
        "radius_m": 150}])
    r = simulate(sc, keep_plans=False)
    own, other = r.position_m, r.traffic[0].position_m
    assert np.min(np.linalg.norm(own - other, axis=1)) > 150.0
    assert int(passing_side(r.t_s, own, other).side) == 1
    assert jog_before_pass(own[:, 1], 1) < 3.0
    # the other flies -x: its left is -y, its offset from its reference (y = -40) is -(y + 40)
    assert jog_before_pass(-(other[:, 1] + 40.0), 1) < 3.0
