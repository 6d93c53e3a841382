"""Tests of splinecas.rules against closed-form encounter geometry and hand-made trajectories."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from splinecas.rules import (
    ConflictClassifier,
    EncounterClass,
    Role,
    RuleDecision,
    RulesConfig,
    Side,
    active_until,
    assess_compliance,
    closest_approach,
    compliant_seed_mask,
    decide,
    passing_side,
    seed_sides,
    side_curvature,
    side_directions,
    side_penalty,
    time_to_loss_s,
)

Z = 1000.0


def velocity(speed, heading_deg, vz=0.0):
    h = math.radians(heading_deg)
    return np.array([speed * math.cos(h), speed * math.sin(h), vz])


def both(p1, v1, p2, v2, radius=150.0, **kw):
    """The decision of each aircraft of a pair about the other."""
    return decide(p1, v1, p2, v2, radius, **kw), decide(p2, v2, p1, v1, radius, **kw)


# ---------------------------------------------------------------------------------------------
# closed-form geometry


def test_time_to_loss_matches_closed_form():
    # 1000 m apart, closing at 50 m/s, radius 200 m: (1000 - 200) / 50 = 16 s
    assert time_to_loss_s([-1000, 0, 0], [50, 0, 0], 200.0) == pytest.approx(16.0)
    # 100 m lateral offset: the chord half-length is sqrt(200^2 - 100^2)
    expected = (1000.0 - math.sqrt(200.0**2 - 100.0**2)) / 50.0
    assert time_to_loss_s([-1000, 100, 0], [50, 0, 0], 200.0) == pytest.approx(expected)
    assert time_to_loss_s([-1000, 250, 0], [50, 0, 0], 200.0) == math.inf  # misses
    assert time_to_loss_s([1000, 0, 0], [50, 0, 0], 200.0) == math.inf     # separating
    assert time_to_loss_s([100, 0, 0], [50, 0, 0], 200.0) == 0.0           # inside


def test_closest_approach_closed_form():
    cpa = closest_approach([-1000, 100, 0], [50, 0, 0])
    assert cpa.t_s == pytest.approx(20.0)
    assert cpa.distance_m == pytest.approx(100.0)
    np.testing.assert_allclose(cpa.relative_position_m, [0, 100, 0], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# classification and decisions


def test_head_on_pair_both_give_way_to_the_right():
    own, intr = both([0, 0, Z], velocity(30, 0), [2000, 0, Z], velocity(18, 180))
    for d in (own, intr):
        assert d.encounter is EncounterClass.HEAD_ON
        assert d.role is Role.GIVE_WAY
        assert d.side is Side.RIGHT
        assert d.same_level and not d.last_resort
    assert own.time_to_los_s == pytest.approx((2000 - 150) / 48)


def test_nearly_head_on_within_threshold_and_not_beyond():
    # intruder 10 deg off reciprocal and 5 deg off the nose: still head-on
    own = decide([0, 0, Z], velocity(30, 0), [2000, 175, Z], velocity(25, 190), 150)
    assert own.encounter is EncounterClass.HEAD_ON
    # a 60 deg crossing from the right is not head-on
    p = [1000, -1000 * math.tan(math.radians(60)) * 0 - 800, Z]
    own = decide([0, 0, Z], velocity(30, 0), p, velocity(30, 120), 150)
    assert own.encounter is EncounterClass.CONVERGING_RIGHT


def test_converging_from_the_right_ownship_gives_way_behind():
    # 90 deg crossing on a collision course: the intruder comes from the right, moving left
    own, intr = both([0, 0, Z], velocity(30, 0), [1000, -1000, Z], velocity(30, 90))
    assert own.encounter is EncounterClass.CONVERGING_RIGHT
    assert own.role is Role.GIVE_WAY
    assert own.side is Side.RIGHT  # behind an intruder moving to the left: the right side
    assert intr.encounter is EncounterClass.CONVERGING_LEFT
    assert intr.role is Role.STAND_ON and intr.side is Side.NONE and not intr.last_resort


def test_converging_from_the_right_moving_right_passes_behind_on_the_left():
    # intruder ahead-right, coming towards the ownship while moving further right: its stern
    # is to the left of its track as the ownship sees it
    own = decide([0, 0, Z], velocity(30, 0), [1000, -200, Z], velocity(30, -120), 150)
    assert own.encounter is EncounterClass.CONVERGING_RIGHT
    assert own.side is Side.LEFT


def test_overtaking_gives_way_right_and_overtaken_stands_on():
    own, intr = both([0, 0, Z], velocity(30, 0), [600, 20, Z], velocity(15, 0))
    assert own.encounter is EncounterClass.OVERTAKING
    assert own.role is Role.GIVE_WAY and own.side is Side.RIGHT
    assert intr.encounter is EncounterClass.OVERTAKEN
    assert intr.role is Role.STAND_ON


def test_different_levels_and_diverging_pairs_have_no_rule():
    high = decide([0, 0, Z], velocity(30, 0), [2000, 0, Z + 300], velocity(18, 180), 150)
    assert high.encounter is EncounterClass.HEAD_ON and not high.same_level
    assert high.role is Role.NONE and high.side is Side.NONE
    # a climbing intruder that will be level at the closest approach counts as same level
    climbing = decide([0, 0, Z], velocity(30, 0), [2400, 0, Z - 300], velocity(18, 180, 6.0),
                      150)
    assert climbing.same_level and climbing.role is Role.GIVE_WAY
    away = decide([0, 0, Z], velocity(30, 0), [-500, 0, Z], velocity(18, 180), 150)
    assert away.encounter is EncounterClass.NONE and away.role is Role.NONE


def test_stand_on_last_resort_only_when_late_and_not_given_way():
    args = ([0, 0, Z], velocity(30, 0), [1000, 1000, Z], velocity(30, -90), 150)
    early = decide(*args, 30.0)
    late = decide(*args, 10.0)
    known = decide(*args, 10.0, other_giving_way=True)
    assert early.role is Role.STAND_ON and not early.last_resort and early.side is Side.NONE
    assert late.last_resort and late.side is Side.RIGHT
    assert not known.last_resort
    # a dead-centre miss: the side agrees with the one the give-way aircraft is asked for
    other = decide(args[2], args[3], args[0], args[1], 150)
    assert other.role is Role.GIVE_WAY and other.side == late.side
    # straight flight would take the ownship 42 m behind the intruder (which crosses 60 m
    # ahead of it), the left side in the relative frame: the last resort widens that miss
    offset = decide([0, 0, Z], velocity(30, 0), [1060, 1000, Z], velocity(30, -90), 150, 10.0)
    assert offset.last_resort and offset.side is Side.LEFT


def test_decide_rejects_bad_input():
    with pytest.raises(ValueError, match="zone_radius_m"):
        decide([0, 0, 0], [30, 0, 0], [1000, 0, 0], [-30, 0, 0], -1.0)
    with pytest.raises(ValueError, match="own_velocity_mps"):
        decide([0, 0, 0], [0, 0, 3], [1000, 0, 0], [-30, 0, 0], 150.0)
    with pytest.raises(ValueError, match="time_to_los_s"):
        decide([0, 0, 0], [30, 0, 0], [1000, 0, 0], [-30, 0, 0], 150.0, -2.0)
    with pytest.raises(ValueError, match="head_on_deg"):
        RulesConfig(head_on_deg=95.0)


# ---------------------------------------------------------------------------------------------
# hysteresis and latch


def oscillating_classes(config, n=30, amplitude_deg=3.0):
    """Classes over replans of an intruder whose bearing oscillates around the 20 deg head-on
    boundary (it is 3 km ahead and flies the reciprocal; no conflict, so no latch)."""
    clf = ConflictClassifier(config, lookahead_s=1.0)
    out = []
    for i in range(n):
        b = math.radians(config.head_on_deg + amplitude_deg * (-1) ** i)
        p = [3000 * math.cos(b), 3000 * math.sin(b), Z]
        out.append(clf.update("x", float(i), [0, 0, Z], velocity(30, 0), p,
                              velocity(30, 180), 150).encounter)
    return out


def test_hysteresis_keeps_the_class_around_a_boundary():
    held = oscillating_classes(RulesConfig(latch=False))
    # the first replan sees 23 deg (converging from the left) and the class stays there
    assert set(held) == {EncounterClass.CONVERGING_LEFT}
    # the same geometry without the band flips every replan: the test can tell
    raw = oscillating_classes(RulesConfig(latch=False, hysteresis_deg=0.0))
    assert raw[0] is EncounterClass.CONVERGING_LEFT and raw[1] is EncounterClass.HEAD_ON
    assert sum(a is not b for a, b in itertools.pairwise(raw)) == len(raw) - 1


def test_hysteresis_lets_a_real_change_through():
    clf = ConflictClassifier(RulesConfig(latch=False), lookahead_s=1.0)
    for bearing in (0.0, 10.0, 24.0, 40.0):
        b = math.radians(bearing)
        d = clf.update("x", 0.0, [0, 0, Z], velocity(30, 0),
                       [3000 * math.cos(b), 3000 * math.sin(b), Z], velocity(30, 180), 150)
    assert d.encounter is EncounterClass.CONVERGING_LEFT


def test_latch_holds_the_head_on_class_while_the_ownship_turns_away():
    def run(latch):
        clf = ConflictClassifier(RulesConfig(latch=latch))
        classes = []
        # the ownship turns right by up to 45 deg as it gives way; the intruder flies on
        for i, turn in enumerate((0, 10, 25, 45, 45)):
            t = 5.0 * i
            p_own = [30 * t, -4.0 * t * i, Z]
            p_int = [2000 - 18 * t, 0, Z]
            d = clf.update("i1", t, p_own, velocity(30, -turn), p_int, velocity(18, 180), 150)
            classes.append(d.encounter)
        return classes, clf

    latched, clf = run(True)
    assert set(latched) == {EncounterClass.HEAD_ON}
    t0, first = clf.first_decision("i1")
    assert t0 == 0.0 and first.side is Side.RIGHT
    free, _ = run(False)
    assert free[-1] is EncounterClass.CONVERGING_LEFT  # what the latch prevents


def test_latch_released_once_past():
    clf = ConflictClassifier()
    clf.update("i1", 0.0, [0, 0, Z], velocity(30, 0), [2000, 0, Z], velocity(18, 180), 150)
    d = clf.update("i1", 60.0, [1800, -250, Z], velocity(30, 0), [920, 0, Z],
                   velocity(18, 180), 150)
    assert d.encounter is EncounterClass.NONE
    assert clf.first_decision("i1")[1].encounter is EncounterClass.HEAD_ON
    assert clf.first_decision("nobody") is None


# ---------------------------------------------------------------------------------------------
# side passed and compliance on hand-made trajectories


def head_on_tracks(offset_m, n=201):
    """Ownship east at 30 m/s swerving to lateral ``offset_m`` (+ left) and back; intruder
    west at 18 m/s on the track; closest approach at t = 2000 / 48 s."""
    t = np.linspace(0.0, 80.0, n)
    tc = 2000.0 / 48.0
    own = np.stack([30 * t, offset_m * np.exp(-(((t - tc) / 12.0) ** 2)), np.full(n, Z)], 1)
    intr = np.stack([2000 - 18 * t, np.zeros(n), np.full(n, Z)], 1)
    return t, own, intr


@pytest.mark.parametrize(("offset", "side"), [(-250.0, Side.RIGHT), (250.0, Side.LEFT)])
def test_passing_side_head_on(offset, side):
    t, own, intr = head_on_tracks(offset)
    got = passing_side(t, own, intr)
    assert got.side is side
    assert got.t_s == pytest.approx(2000 / 48, abs=0.5)
    assert abs(got.lateral_m) == pytest.approx(250.0, rel=0.02)
    # the same side against the ownship's course, and from the intruder's point of view
    assert passing_side(t, own, intr, reference_direction=[1, 0, 0]).side is side
    assert passing_side(t, intr, own).side is side


def crossing_tracks(behind: bool, n=401):
    """Ownship east; intruder from the right moving north (left), 90 deg. The ownship passes
    behind it by slowing to 20 m/s, or ahead by speeding up to 40 m/s."""
    t = np.linspace(0.0, 80.0, n)
    speed = 20.0 if behind else 40.0
    own = np.stack([speed * t, np.zeros(n), np.full(n, Z)], 1)
    intr = np.stack([np.full(n, 1000.0), -1000 + 30 * t, np.full(n, Z)], 1)
    return t, own, intr


def test_passing_behind_a_crossing_intruder_is_the_right_side():
    t, own, intr = crossing_tracks(behind=True)
    assert passing_side(t, own, intr).side is Side.RIGHT
    assert passing_side(t, intr, own).side is Side.RIGHT  # the pair agrees
    t, own, intr = crossing_tracks(behind=False)
    assert passing_side(t, own, intr).side is Side.LEFT


def test_compliance_of_a_head_on_give_way():
    t, own, intr = head_on_tracks(-250.0)
    d = decide(own[0], [30, 0, 0], intr[0], [-18, 0, 0], 150)
    good = assess_compliance(t, own, intr, d, 0.0, 150, turn_rate_rps=0.2)
    assert good.complied and good.side_passed is Side.RIGHT and good.feasible_compliant
    t, own, intr = head_on_tracks(250.0)
    bad = assess_compliance(t, own, intr, d, 0.0, 150, turn_rate_rps=0.2)
    assert bad.complied is False and bad.side_passed is Side.LEFT
    # detected 2 s before the closest approach: no aircraft moves 150 m sideways in time
    late = assess_compliance(t, own, intr, d, 2000 / 48 - 2, 150, turn_rate_rps=0.2)
    assert late.feasible_compliant is False
    assert bad.as_dict()["complied"] is False


def test_compliance_of_a_stand_on():
    t, own, intr = crossing_tracks(behind=True)
    # seen from the intruder (the ownship on its left): it stands on
    d = decide(intr[0], [0, 30, 0], own[0], [20, 0, 0], 150)
    assert d.role is Role.STAND_ON
    kept = assess_compliance(t, intr, own, d, 0.0, 150)
    assert kept.complied and kept.stand_on_deviation_m == pytest.approx(0.0, abs=1e-6)
    swerved = intr.copy()
    swerved[:, 0] += 80.0 * np.clip((t - 10.0) / 10.0, 0.0, 1.0)
    moved = assess_compliance(t, swerved, own, d, 0.0, 150)
    assert moved.complied is False and moved.stand_on_deviation_m == pytest.approx(80.0)
    # a last resort that began at 12 s excuses what came after it
    excused = assess_compliance(t, swerved, own, d, 0.0, 150, last_resort_s=12.0)
    assert excused.complied


def test_no_rule_no_compliance_verdict():
    t, own, intr = head_on_tracks(-250.0)
    high = intr + np.array([0.0, 0.0, 400.0])
    d = decide(own[0], [30, 0, 0], high[0], [-18, 0, 0], 150)
    assert assess_compliance(t, own, high, d, 0.0, 150).complied is None


def test_compliance_rejects_bad_input():
    t, own, intr = head_on_tracks(-250.0)
    d = decide(own[0], [30, 0, 0], intr[0], [-18, 0, 0], 150)
    with pytest.raises(ValueError, match="detected_s"):
        assess_compliance(t, own, intr, d, 500.0, 150)
    with pytest.raises(ValueError, match="own_position_m"):
        assess_compliance(t, own[:-1], intr, d, 0.0, 150)
    with pytest.raises(ValueError, match="decision"):
        assess_compliance(t, own, intr, "head-on", 0.0, 150)
    assert isinstance(d, RuleDecision)


# ---------------------------------------------------------------------------------------------
# the planner-side prototype: side term and seed filter


def test_side_directions_point_across_the_course_to_the_side():
    d = side_directions(velocity(30, 0), [velocity(18, 180), velocity(30, 90), velocity(25, 90),
                                          velocity(40, 0)], [-1, 0, -1, -1])
    np.testing.assert_allclose(d[0], [0, -1, 0], atol=1e-12)  # head-on, right
    np.testing.assert_allclose(d[1], 0.0)                     # no side asked
    np.testing.assert_allclose(d[2], [0, -1, 0], atol=1e-12)  # behind a crosser from the right
    # overtaken by a faster aircraft passing on its right (side -1 for the pair): move left
    np.testing.assert_allclose(d[3], [0, 1, 0], atol=1e-12)
    # a displacement along d moves the relative-frame lateral miss towards the side
    e = velocity(30, 0) - velocity(25, 90)
    assert np.array([-e[1], e[0], 0.0]) @ d[2] < 0  # towards side -1


def side_case(seed=3):
    rng = np.random.default_rng(seed)
    n = 60
    ref = np.stack([np.arange(1, n + 1) * 6.0, np.zeros(n), np.full(n, Z)], 1)
    pos = ref + rng.normal(0, 40, (n, 3))
    dirs = side_directions(velocity(30, 0), [velocity(18, 180), velocity(20, 120)], [-1, 1])
    act = active_until(np.arange(1, n + 1) * 0.2, [8.0, 5.0])
    return pos, ref, dirs, act


def test_side_penalty_gradient_matches_finite_differences():
    pos, ref, dirs, act = side_case()
    u = -np.einsum("nj,kj->kn", pos - ref, dirs)
    # the regimes are all present: wrong side and active, compliant and active, inactive
    assert np.any((u > 1) & act) and np.any((u < -1) & act) and np.any(~act)
    _, grad = side_penalty(pos, ref, dirs, act, 1e-3)
    h = 1e-5
    fd = np.zeros_like(pos)
    for i in range(pos.shape[0]):
        for j in range(3):
            e = np.zeros_like(pos)
            e[i, j] = h
            fd[i, j] = (side_penalty(pos + e, ref, dirs, act, 1e-3)[0]
                        - side_penalty(pos - e, ref, dirs, act, 1e-3)[0]) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-10)
    assert np.abs(grad).max() > 1e-6


def test_side_curvature_matches_finite_differences_of_the_gradient():
    pos, ref, dirs, act = side_case(5)
    hess = side_curvature(pos, ref, dirs, act, 1e-3)
    h = 1e-5
    for i in (0, 7, 30):
        for j in range(3):
            e = np.zeros_like(pos)
            e[i, j] = h
            fd = (side_penalty(pos + e, ref, dirs, act, 1e-3)[1][i]
                  - side_penalty(pos - e, ref, dirs, act, 1e-3)[1][i]) / (2 * h)
            np.testing.assert_allclose(hess[i, :, j], fd, rtol=1e-6, atol=1e-12)
    assert np.abs(hess).max() > 0


def test_side_penalty_is_zero_on_the_compliant_side_only():
    t, right, _ = head_on_tracks(-250.0)
    _, left, _ = head_on_tracks(250.0)
    ref = np.stack([30 * t, np.zeros_like(t), np.full_like(t, Z)], 1)
    dirs = side_directions([30, 0, 0], [[-18, 0, 0]], [-1])
    act = active_until(t, [2000 / 48])
    assert side_penalty(right, ref, dirs, act, 1e-3)[0] == 0.0
    assert side_penalty(left, ref, dirs, act, 1e-3)[0] > 1.0


def test_seed_filter_keeps_the_compliant_swerve():
    t, right, intr = head_on_tracks(-250.0)
    _, left, _ = head_on_tracks(250.0)
    seeds = np.stack([left, right])
    centers = intr[None]
    sides, tc, _ = seed_sides(t, seeds, centers)
    assert sides.tolist() == [[1], [-1]]
    np.testing.assert_allclose(tc[:, 0], 2000 / 48, atol=0.5)
    assert compliant_seed_mask(t, seeds, centers, [-1]).tolist() == [False, True]
    assert compliant_seed_mask(t, seeds, centers, [0]).tolist() == [True, True]
    # a seed passing 2 km away complies with any side when clear_m says so
    far = left.copy()
    far[:, 1] = 1500.0
    mask = compliant_seed_mask(t, np.stack([far, right]), centers, [-1], clear_m=1000.0)
    assert mask.tolist() == [True, True]


def test_same_level_test_has_hysteresis():
    cfg = RulesConfig(latch=False)
    clf = ConflictClassifier(cfg, lookahead_s=1.0)
    levels = []
    for dz in (100.0, 160.0, 145.0, 170.0, 140.0, 160.0):
        d = clf.update("x", 0.0, [0, 0, Z], velocity(30, 0), [3000, 0, Z + dz],
                       velocity(18, 180), 150)
        levels.append(d.same_level)
    # same level at 100 m; 160 m is inside the 152.4 + 15 m band, 170 m beyond it; coming
    # back, 145 m is not yet below 152.4 - 15 m, 140 m is not either
    assert levels == [True, True, True, False, False, False]


def test_classifier_rejects_bad_config():
    with pytest.raises(ValueError, match="config"):
        ConflictClassifier({"latch": True})
    with pytest.raises(ValueError, match="lookahead_s"):
        ConflictClassifier(lookahead_s=0.0)


def test_assess_run_finds_each_conflict_and_its_compliance():
    from splinecas.rules import assess_run

    t = np.linspace(0.0, 120.0, 601)
    own = np.stack([30 * t, 250 * np.exp(-(((t - 40) / 12) ** 2))
                    - 250 * np.exp(-(((t - 62.5) / 12) ** 2)), np.full_like(t, Z)], 1)
    head_on = np.stack([3000 - 18 * t, np.zeros_like(t), np.full_like(t, Z)], 1)
    slower = np.stack([600 + 15 * t, np.zeros_like(t), np.full_like(t, Z)], 1)
    high = np.stack([4000 - 20 * t, np.zeros_like(t), np.full_like(t, Z + 160)], 1)
    far = head_on + np.array([0.0, 2000.0, 0.0])  # never a conflict
    course = np.tile([30.0, 0.0, 0.0], (t.size, 1))
    got = assess_run(t, own, course, np.stack([head_on, slower, high, far]),
                     [150, 150, 200, 150], ["h", "o", "x", "f"], check_every_s=2.0)
    assert got["h"].encounter is EncounterClass.HEAD_ON and got["h"].complied
    assert got["o"].encounter is EncounterClass.OVERTAKING
    assert got["o"].side_passed is Side.LEFT and got["o"].complied is False
    # 160 m above a 200 m zone: a conflict, but not at the same level, so no rule
    assert got["x"].role is Role.NONE and got["x"].complied is None
    assert "f" not in got


def test_docs_example_runs_and_says_what_it_claims(capsys):
    import re
    from pathlib import Path

    page = Path(__file__).resolve().parents[1] / "docs" / "rules.md"
    (block,) = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)[:1]
    exec(compile(block, str(page), "exec"), {"__name__": "__docs__"})
    out = capsys.readouterr().out
    assert "head-on give-way -1 False" in out
    assert "'side_passed': -1, 'complied': True, 'feasible_compliant': True" in out


def test_plan_time_to_loss_against_closed_form():
    from splinecas.rules import plan_time_to_loss_s

    t = np.linspace(0.0, 60.0, 301)
    plan = np.stack([30 * t, np.zeros_like(t), np.full_like(t, Z)], 1)
    ahead = np.stack([2000 - 18 * t, np.zeros_like(t), np.full_like(t, Z)], 1)
    aside = ahead + np.array([0.0, 400.0, 0.0])
    got = plan_time_to_loss_s(t, plan, np.stack([ahead, aside]), [200.0, 200.0])
    # the first grid time at which 2000 - 48 t < 200, i.e. after 37.5 s
    assert got[0] == pytest.approx(37.6, abs=1e-9)
    assert got[1] == math.inf
