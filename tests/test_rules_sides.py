"""The side-of-passing estimate (``rules.compliance.pass_sides``) against independent oracles,
and the planner's early return when nothing needs a held side."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference
from splinecas.rules.compliance import pass_sides


def _naive(t, rel):
    """The definition, one trajectory at a time: argmin of the distance, np.gradient over the
    whole trajectory, the cross product there."""
    flat = rel.reshape(-1, t.size, 3)
    k, dist, lat = [], [], []
    for r in flat:
        d = np.linalg.norm(r, axis=1)
        i = int(np.argmin(d))
        u = np.gradient(r, t, axis=0)[i]
        k.append(i)
        dist.append(d[i])
        lat.append((u[0] * r[i, 1] - u[1] * r[i, 0]) / np.hypot(u[0], u[1]))
    shape = rel.shape[:-2]
    return (np.array(k).reshape(shape), np.array(dist).reshape(shape),
            np.array(lat).reshape(shape))


@pytest.mark.parametrize("uniform", [True, False])
def test_pass_sides_matches_the_gradient_of_the_whole_trajectory(uniform):
    rng = np.random.default_rng(3)
    n = 60
    t = np.linspace(0.0, 30.0, n) if uniform else np.sort(rng.uniform(0.0, 30.0, n))
    b, k = 7, 3
    # curved relative tracks (random quadratics), some with the closest approach at an end
    a0 = rng.normal(0, 300, (b, k, 1, 3))
    a1 = rng.normal(0, 30, (b, k, 1, 3))
    a2 = rng.normal(0, 1, (b, k, 1, 3))
    tt = t[None, None, :, None]
    rel = a0 + a1 * (tt - 15.0) + a2 * (tt - 15.0) ** 2
    got = pass_sides(t, rel)
    want = _naive(t, rel)
    ends = (got[0] == 0) | (got[0] == n - 1)
    assert ends.any() and (~ends).any()  # both the inside formula and the one-sided ends
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-9, atol=1e-9)


def test_pass_sides_closed_form_straight_pass():
    # own minus intruder: x from -1000 to +1000 at 40 m/s, 120 m to the left (+y); the pass
    # is at t = 25 s, 120 m away, on the left (+1) of the relative velocity (+x)
    t = np.arange(0.0, 50.01, 0.5)
    rel = np.stack([-1000.0 + 40.0 * t, np.full_like(t, 120.0), np.zeros_like(t)], axis=1)
    k, dist, lat = pass_sides(t, np.stack([rel, rel * [1, -1, 1]]))
    assert t[k[0]] == pytest.approx(25.0) and t[k[1]] == pytest.approx(25.0)
    np.testing.assert_allclose(dist, [120.0, 120.0])
    np.testing.assert_allclose(lat, [120.0, -120.0])


def test_hold_sides_returns_early_and_unchanged_without_a_moving_obstacle_in_reach(
        monkeypatch):
    """Far from every moving obstacle the side hold returns the replan's own problems (the
    same objects: no side term added) and holds nothing; on the path it holds a side."""
    real = Planner._hold_sides
    seen = []

    def spy(self, problem, coarse, *args):
        out = real(self, problem, coarse, *args)
        seen.append((out[0] is problem and out[1] is coarse, out[2]))
        return out

    monkeypatch.setattr(Planner, "_hold_sides", spy)
    planner = Planner(aerosonde())
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    x = [0, 0, 1000, 0, 0, 30]
    far = SphereObstacle((1500.0, 3000.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="far")
    plan = planner.plan(x, 0.0, ref, [far])
    assert plan.sides == {} and seen == [(True, {})]  # 3 km off the path: nothing held
    near = SphereObstacle((2500.0, 1.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="near")
    plan = planner.plan(x, 0.0, ref, [near])
    unchanged, held = seen[-1]
    assert not unchanged and held.get("near") in (-1, 1)  # on the path: its side is held
    assert plan.sides.get("near") == held["near"]


def _lobes_with_and_without_hold(obstacle, left_m):
    """The plan's wrong-way lobe (the largest move opposite to its pass, before the pass, m)
    and its held sides, with the side hold (``seed_side_reach_m`` 150) and without (None),
    on a 30 m/s line from the origin; both plans must really avoid and keep their margin."""
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    lobes, sides = {}, {}
    for reach in (150.0, None):
        plan = Planner(aerosonde(), PlannerConfig(seed_side_reach_m=reach)).plan(
            [0, 0, 1000, 0, 0, 30], 0.0, ref, [obstacle])
        y = plan.samples.position_m[:, 1]
        k = int(np.argmax(np.abs(y)))
        side = np.sign(y[k])
        assert abs(y[k]) >= 150.0 + 20.0 - abs(left_m) - 1.0  # a real avoidance
        assert plan.min_margin_m >= 0.0
        lobes[reach] = float(np.max(-side * y[:k + 1]))
        sides[reach] = dict(plan.sides)
        if reach is not None:
            sides["side"] = int(side)
    return lobes, sides


@pytest.mark.parametrize("ahead_m, left_m, speed_mps", [(2500.0, 0.0, -20.0),
                                                        (2500.0, 20.0, -20.0),
                                                        (1300.0, 30.0, 10.0)])
def test_an_intruder_is_passed_without_a_move_the_other_way_first(ahead_m, left_m, speed_mps):
    # the reference is the x axis: the lateral offset is y (+ left); an intruder (150 m zone)
    # head-on or being overtaken on the path; the plan's wrong-way lobe is the largest move
    # opposite to its pass before the pass. Without the hold the 12-point basis's optimum has
    # one (8-16 m here); the seeds that start the solve (a quarter of a full-bank turn) pass
    # these intruders out of reach, so the hold must see that the reference runs into them.
    intruder = SphereObstacle((ahead_m, left_m, 1000.0), 150.0, (speed_mps, 0.0, 0.0), id="i")
    lobes, sides = _lobes_with_and_without_hold(intruder, left_m)
    assert sides[150.0] == {"i": sides["side"]}
    assert lobes[150.0] < 1.0
    assert lobes[None] > 5.0  # the regime: without the hold the lobe is there


@pytest.mark.parametrize("ahead_m, left_m", [(1200.0, 0.0), (1200.0, 30.0), (1200.0, -60.0)])
def test_a_static_pop_up_is_passed_without_a_move_the_other_way_first(ahead_m, left_m):
    # paper-a's pop-up (a 150 m sphere on the path, 40 s ahead): the 12-point basis's optimum
    # rings on both sides of the avoidance (a 28-31 m lobe the other way first, docs/rules.md);
    # the hold, which the reference's pass within reach triggers, leaves under 3 m
    popup = SphereObstacle((ahead_m, left_m, 1000.0), 150.0, id="popup")
    lobes, sides = _lobes_with_and_without_hold(popup, left_m)
    assert sides[150.0] == {"popup": sides["side"]} and sides[None] == {}
    assert lobes[150.0] < 3.0
    assert lobes[None] > 5.0  # the regime: without the hold the lobe is there


def test_a_static_obstacle_off_the_reference_holds_no_side():
    # the reference passes 400 m from it (beyond the zone, the buffer and the 150 m reach)
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    tower = SphereObstacle((1200.0, 550.0, 1000.0), 150.0, id="tower")
    plan = Planner(aerosonde()).plan([0, 0, 1000, 0, 0, 30], 0.0, ref, [tower])
    assert plan.sides == {}


@pytest.mark.parametrize("name", ["equipped-head-on", "noisy-head-on"])
def test_built_ins_fly_their_avoidance_without_a_move_the_other_way(name):
    """ADS-B tracks and 1 s conflict replans: 8.1 and 2.9 m before the hold saw that the
    reference runs into the intruder."""
    from splinecas.metrics import is_fallback
    from splinecas.rules.manoeuvre import lateral_offset_m, wrong_way_excursion_m
    from splinecas.scenario import load_scenario
    from splinecas.simulation import simulate

    sc = load_scenario(name)
    r = simulate(sc, keep_plans=False)
    y = lateral_offset_m(sc.reference, r.t_s, r.position_m)
    assert np.abs(y).max() > 50.0  # it did avoid
    assert wrong_way_excursion_m(y) < 3.0
    assert not any(is_fallback(x) for x in r.replans)


def test_a_side_held_is_remembered_across_replans_that_hold_none():
    # an equipped intruder's avoidance can take it out of reach for a few replans: nothing is
    # held then, and when the conflict comes back the other side may be the cheaper one. The
    # side held last is kept by the seed hysteresis for seed_side_memory_s after the last
    # plan that held it.
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    x = [0, 0, 1000, 0, 0, 30]
    near = SphereObstacle((2500.0, 1.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="i")
    far = SphereObstacle((2500.0, 3000.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="i")
    planner = Planner(aerosonde(), PlannerConfig(seed_side_memory_s=30.0))
    first = planner.plan(x, 0.0, ref, [near])
    side = first.sides["i"]
    assert first.side_memory == {"i": (side, 0.0)}
    lapse = planner.plan(x, 2.0, ref, [far], previous=first)
    assert lapse.sides == {} and lapse.side_memory == {"i": (side, 0.0)}
    field_ = ObstacleField.from_obstacles([near])
    keep, band = planner._sides_kept(lapse, field_, 4.0, None)
    np.testing.assert_array_equal(keep, [side])
    # older evidence than the last plan's: half the band (a turning intruder may have made
    # the other side the right one since)
    assert band == 0.5 * planner.config.seed_side_hysteresis
    assert planner._sides_kept(first, field_, 2.0, None)[1] == planner.config.seed_side_hysteresis
    assert planner._sides_kept(lapse, field_, 30.5, None) == ()  # forgotten after 30 s
    assert planner._side_memory(lapse, 30.5, {}) == {}
    # a plan that holds a side: only its own sides are kept, at the full band
    again = planner.plan(x, 4.0, ref, [near], previous=lapse)
    assert again.sides and set(again.side_memory) == {"i"}
    keep, band = planner._sides_kept(again, field_, 6.0, None)
    np.testing.assert_array_equal(keep, [again.sides["i"]])
    assert band == planner.config.seed_side_hysteresis
    # without the memory only the previous plan's own sides are kept (none here)
    short = Planner(aerosonde(), PlannerConfig(seed_side_memory_s=None))
    assert short._sides_kept(short.plan(x, 2.0, ref, [far], previous=first), field_, 4.0,
                             None) == ()


@pytest.mark.parametrize("name, rules", [("paper-a", False), ("waypoint-turn", False),
                                         ("windy-waypoints", False), ("windy-waypoints", True)])
def test_static_built_ins_fly_their_avoidance_without_a_move_the_other_way(name, rules):
    """Before static obstacles were held: paper-a 30.4 m, waypoint-turn 16.5 m,
    windy-waypoints 7.9 m the wrong way first. windy-waypoints once flew a constant-bank seed
    (cost 107) over the plan it had (cost about 1 on the same problem) and left its route by
    320 m: a seed fallback no longer replaces a better, safe plan being flown."""
    from dataclasses import replace

    from splinecas.metrics import is_fallback
    from splinecas.rules.manoeuvre import lateral_offset_m, wrong_way_excursion_m
    from splinecas.scenario import load_scenario
    from splinecas.simulation import simulate

    sc = load_scenario(name)
    if rules:
        sc = replace(sc, right_of_way=True)
    r = simulate(sc, keep_plans=False)
    y = lateral_offset_m(sc.reference, r.t_s, r.position_m)
    assert np.abs(y).max() > 50.0  # it did avoid
    assert wrong_way_excursion_m(y) < 3.0
    assert not any(is_fallback(x) for x in r.replans)
    assert np.max(sc.reference.cross_track_m(r.position_m)) < 260.0


def test_an_equipped_head_on_pair_without_the_rules_keeps_its_side_across_a_lapse():
    """Campaign equipped-head-on, seed 11, encounter 6, rules off, each aircraft predicting
    the other from its track (straight): both turn right at 7 s, the straight projections
    clear and both hold nothing at 17 s, and at 23 s the conflict is back with the left side
    cheaper: a 30 m move right, then the pass on the left. The side held at 7 s is
    remembered (seed_side_memory_s, off by default) and kept. Predicted along each other's
    broadcast plan (the default) the pair jogged 4.5 m with or without the memory. Since a
    side is also held when the reference itself passes on the best seed's side (the seed need
    not move across the course: ``docs/rules.md``), the side stays held through the lapse:
    no jog with or without the memory, the intent or the preference for the miss's side
    (measured 0.0-0.1 m; 30.0 m before both)."""
    from splinecas.campaign.encounters import (
        condition_config,
        encounter_rng,
        generate_encounter,
    )
    from splinecas.rules.manoeuvre import lateral_offset_m, wrong_way_excursion_m
    from splinecas.simulation import planner_config_for, simulate
    from splinecas.world.prediction import PRESETS

    sc = generate_encounter(encounter_rng(11, 6), 6, condition_config("equipped-head-on")).scenario
    jog = {}
    for intent, memory, miss in ((False, 30.0, None), (False, None, None), (True, None, None),
                                 (False, None, 10.0), (True, None, 10.0)):
        r = simulate(sc, planner_config=planner_config_for(sc, seed_side_memory_s=memory,
                                                           seed_miss_side_m=miss),
                     keep_plans=False,
                     prediction=replace(PRESETS["full"], predict_intent=intent))
        y = lateral_offset_m(sc.reference, r.t_s, r.position_m)
        assert np.abs(y).max() > 50.0
        jog[intent, memory, miss] = wrong_way_excursion_m(y)
    assert max(jog.values()) < 3.0


@pytest.mark.parametrize("uniform", [True, False])
def test_the_derivative_at_one_sample_is_numpys_gradient_there(uniform):
    """Every sample, the two ends included, against np.gradient of the whole trajectory (the
    same formulas, written differently for uneven steps: equal to rounding)."""
    from splinecas.rules.compliance import _derivative_at

    rng = np.random.default_rng(5)
    n = 9
    t = np.linspace(0.0, 8.0, n) if uniform else np.sort(rng.uniform(0.0, 8.0, n))
    f = rng.normal(0.0, 100.0, (3 * n, n, 3))
    rows = np.arange(3 * n)
    k = np.tile(np.arange(n), 3)
    np.testing.assert_allclose(_derivative_at(t, f, rows, k),
                               np.gradient(f, t, axis=1)[rows, k], rtol=1e-12, atol=1e-9)
