"""The wrong-way jog: its measure against hand-made offsets, and the held sides' behaviour in
the planner (one pass at a time, the side kept between replans) and in the closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.metrics import is_fallback
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner, PlannerConfig, PlanStatus, _one_side_at_a_time
from splinecas.reference import LineReference
from splinecas.rules.manoeuvre import lateral_offset_m, wrong_way_excursion_m
from splinecas.rules.shaping import seed_sides
from splinecas.scenario import load_scenario
from splinecas.simulation import simulate

# --- the measure


def bump(t, t0, width, height):
    return height * np.exp(-(((t - t0) / width) ** 2))


def test_a_clean_avoidance_has_no_jog():
    t = np.linspace(0, 100, 1001)
    assert wrong_way_excursion_m(bump(t, 50, 10, -200)) == 0.0


def test_the_jog_is_the_opposite_lobe_before_the_avoidance():
    t = np.linspace(0, 100, 1001)
    y = bump(t, 20, 4, 7.0) + bump(t, 50, 10, -200)  # 7 m left, then 200 m right
    assert wrong_way_excursion_m(y) == pytest.approx(7.0, abs=0.05)


def test_a_same_side_wobble_and_the_return_after_an_avoidance_are_no_jog():
    t = np.linspace(0, 200, 2001)
    # 5 m right first (same side as the avoidance), 200 m right, an overshoot left on return
    y = bump(t, 20, 4, -5.0) + bump(t, 60, 10, -200) + bump(t, 100, 8, 10.0)
    assert wrong_way_excursion_m(y) == 0.0


def test_between_two_avoidances_only_the_lobes_after_the_first_count():
    t = np.linspace(0, 200, 2001)
    # right 200 m, back across the reference (1.5 m), a 4 m drift right, then 200 m left:
    # the jog before the second avoidance is 4 m (the overshoot is on its own side)
    y = (bump(t, 40, 10, -200) + bump(t, 75, 4, 1.5) + bump(t, 95, 5, -4.0)
         + bump(t, 140, 10, 200))
    assert wrong_way_excursion_m(y) == pytest.approx(4.0, abs=0.05)


def test_small_wobbles_without_an_avoidance_are_no_jog():
    assert wrong_way_excursion_m(3.0 * np.sin(np.linspace(0, 20, 500))) == 0.0
    with pytest.raises(ValueError, match="avoidance_m"):
        wrong_way_excursion_m([0.0, 1.0], avoidance_m=0.0)
    with pytest.raises(ValueError, match="lateral_m"):
        wrong_way_excursion_m([0.0, np.nan])


def test_the_lateral_offset_is_positive_to_the_left():
    ref = LineReference((0.0, 0.0, 1000.0), np.pi / 2, 30.0)  # flying +y: left is -x
    t = np.array([0.0, 10.0])
    p0, _, _ = ref.sample(t)
    p = p0 + np.array([[-5.0, 3.0, 0.0], [4.0, 0.0, 7.0]])
    np.testing.assert_allclose(lateral_offset_m(ref, t, p), [5.0, -4.0])


# --- one pass at a time


def test_opposite_sides_are_held_one_pass_at_a_time():
    """Row 0 holds right (-y) up to point 4, row 1 left (+y) up to point 9: on points 0..4 only
    row 0 holds; row 1 starts at point 5, charged from where the seed is then (30 m right)."""
    n = 10
    d = np.zeros((2, n, 3))
    d[0, :5, 1] = -1.0
    d[1, :, 1] = 1.0
    allowance = np.zeros(2)
    offset = np.zeros((n, 3))
    offset[:, 1] = -np.linspace(0, 60, n)  # the seed swerves right
    _one_side_at_a_time(d, allowance, np.array([4, 9]), offset)
    assert np.all(d[0, :5, 1] == -1.0)
    assert np.all(d[1, :5] == 0.0) and np.all(d[1, 5:, 1] == 1.0)
    assert allowance[1] == pytest.approx(-offset[5, 1])
    assert allowance[0] == 0.0


def test_same_sides_and_passes_already_over_are_left_alone():
    n = 6
    d = np.zeros((2, n, 3))
    d[:, :, 1] = -1.0
    before = d.copy()
    _one_side_at_a_time(d, np.zeros(2), np.array([2, 5]), np.zeros((n, 3)))
    np.testing.assert_array_equal(d, before)
    d[0, 1:] = 0.0
    d[0, 0, 1] = 1.0  # opposite, but its closest approach is the plan's start (receding)
    before = d.copy()
    _one_side_at_a_time(d, np.zeros(2), np.array([0, 5]), np.zeros((n, 3)))
    np.testing.assert_array_equal(d, before)


# --- the side kept between replans

CRUISE = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
DEAD_AHEAD = SphereObstacle((2000.0, 0.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="intruder1")


def pass_side(plan):
    t = plan.t_grid_s
    sides, _, dist = seed_sides(t, plan.samples.position_m[None],
                                DEAD_AHEAD.center_at(t)[None])
    return int(sides[0, 0]), float(dist[0, 0])


def test_a_dead_centre_pass_keeps_the_side_held_before():
    """Head-on dead centre: left and right cost about the same. Without hysteresis the next
    replan, 1 s later, takes one side; when the previous plan held the other, it keeps that."""
    x = CRUISE.copy()
    x[0] = 30.0
    free = Planner(aerosonde(), PlannerConfig(seed_side_hysteresis=None))
    chosen = pass_side(free.plan(x, 1.0, REFERENCE, [DEAD_AHEAD]))[0]
    assert chosen in (-1, 1)
    planner = Planner(aerosonde())
    previous = planner.plan(CRUISE, 0.0, REFERENCE, [DEAD_AHEAD], sides={"intruder1": -chosen})
    assert previous.sides == {"intruder1": -chosen}
    nxt = planner.plan(x, 1.0, REFERENCE, [DEAD_AHEAD], previous=previous)
    got, dist = pass_side(nxt)
    assert got == -chosen and dist >= DEAD_AHEAD.radius_m and nxt.safe
    assert nxt.sides == {"intruder1": -chosen}


def test_the_hysteresis_is_checked():
    with pytest.raises(ValueError, match="seed_side_hysteresis"):
        PlannerConfig(seed_side_hysteresis=-1.0)


# --- the closed loop


@pytest.fixture(scope="module")
def paper_b():
    sc = load_scenario("paper-b")
    return sc, simulate(sc, keep_plans=False)


def test_paper_b_flies_no_seed_and_no_stiff_replan(paper_b):
    """Held right for the head-on intruder and left for the overtaken one, the replan at 20 s
    used to stop at its budget on both grids and fly a seed (cost 62.9)."""
    _, r = paper_b
    assert not any(is_fallback(x) for x in r.replans)
    assert all(x.status == PlanStatus.OPTIMAL for x in r.replans if x.t_s <= 60.0)


def test_paper_b_has_no_move_towards_either_threat(paper_b):
    sc, r = paper_b
    y = lateral_offset_m(sc.reference, r.t_s, r.position_m)
    assert wrong_way_excursion_m(y) < 3.0
    assert y.min() < -150.0 and y.max() > 150.0  # it did avoid both, on opposite sides


# --- a stand-on aircraft and a give-way aircraft that is turning


def test_giving_way_side_sees_a_turn_towards_the_rules_side():
    """The ownship (east at 30 m/s) has an intruder converging from its left (moving south).
    The intruder must pass behind it; a turn to the right (its heading towards -x) moves the
    straight-line miss that way, a turn to the left does not count, nor no turn."""
    from splinecas.rules.classify import EncounterClass, Side, decide, giving_way_side
    from splinecas.rules.compliance import passing_side

    own, course = np.array([0.0, 0.0, 1000.0]), np.array([30.0, 0.0, 0.0])
    other = np.array([1500.0, 1500.0, 1000.0])
    v_det = np.array([0.0, -30.0, 0.0])
    assert decide(own, course, other, v_det, 150.0).encounter is EncounterClass.CONVERGING_LEFT

    def turned(deg):
        a = np.radians(-90.0 + deg)
        return 30.0 * np.array([np.cos(a), np.sin(a), 0.0])

    behind = giving_way_side(EncounterClass.CONVERGING_LEFT, own, course, other, turned(-20),
                             v_det, 150.0)
    assert behind is not Side.NONE
    # the oracle: fly both straight, the intruder now 400 m further west (it passes behind)
    t = np.linspace(0.0, 120.0, 1201)
    p = own + t[:, None] * course
    q = other + np.array([-400.0, 0.0, 0.0]) + t[:, None] * v_det
    assert int(passing_side(t, p, q).side) == int(behind)
    assert giving_way_side(EncounterClass.CONVERGING_LEFT, own, course, other, turned(20),
                           v_det, 150.0) is Side.NONE
    assert giving_way_side(EncounterClass.CONVERGING_LEFT, own, course, other, v_det,
                           v_det, 150.0) is Side.NONE
    assert giving_way_side(EncounterClass.HEAD_ON, own, course, other, turned(-20),
                           v_det, 150.0) is Side.NONE


def test_an_equipped_crossing_pair_under_the_rules_stands_on_and_passes_behind():
    """Campaign encounter 8 of equipped-crossing-rules (seed 10): the give-way aircraft turned
    slowly, the stand-on ownship's straight-line check tripped its last resort and turned it
    the other way, and the pair passed ahead (243 m, side +1). Judged on the give-way
    aircraft's own plan (its intent), the ownship keeps its course and the other passes
    behind it."""
    from splinecas.campaign.encounters import condition_config, encounter_rng, generate_encounter
    from splinecas.campaign.evaluate import fly_equipped
    from splinecas.rules.compliance import passing_side

    enc = generate_encounter(encounter_rng(10, 8), 8,
                             condition_config("equipped-crossing-rules"))
    r = fly_equipped(enc.scenario)
    other = r.traffic[0]
    assert r.rules.first["intruder1"][1].role.value == "stand-on"
    assert other.rules.first["ownship"][1].side == -1  # the give-way's side
    got = passing_side(r.t_s, other.position_m, r.position_m)
    assert int(got.side) == -1
    sep = np.linalg.norm(r.position_m - other.position_m, axis=1)
    assert sep.min() >= other.traffic.radius_m
    ref = r.scenario.reference.sample(r.t_s)[0]
    assert np.max(np.linalg.norm(r.position_m - ref, axis=1)) < 30.0  # stood on
    assert "intruder1" not in r.rules.last_resort_s
