"""Giving way where the reference itself passes on the wrong side: the pass rows.

Two regimes the side term measured from the reference missed (``docs/rules.md``): a slower
aircraft ahead drifting across the course onto the side the rule asks for (holding the
reference overtakes it on the wrong side, clear of its zone), and a crossing aircraft whose
straight-line miss is ahead of it (speeding up along the reference passes ahead). Each test
checks the regime without the pass rows first. The side passed is computed here from the
plan's positions and the obstacle's motion directly (``sign(cross_z(v_rel, r))`` at the
closest approach), not with the planner's own helper.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_rules_recovery import FAST  # the unavoidable 80 m/s head-on

from splinecas import planner as planner_module
from splinecas import simulation
from splinecas.aircraft import aerosonde
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner
from splinecas.reference import LineReference
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate
from splinecas.world.prediction import PRESETS

CRUISE = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
# 20.6 m/s ahead, 95 m to the left and 18 m lower, heading 9.5 deg to the right: it
# crosses the course (campaign overtaking encounter 12, seed 10)
DRIFTING = SphereObstacle((642.1, 94.5, 982.1), 150.0,
                          (20.61 * np.cos(-0.165), 20.61 * np.sin(-0.165), 0.0), id="slow")
# from the right at 32 m/s, heading 46.7 deg, 49 m higher: its straight-line miss is 98 m
# ahead of it (campaign crossing encounter 20, seed 10)
CROSSING = SphereObstacle((524.7, -1814.5, 1049.0), 150.0,
                          (32.0 * np.cos(0.8147), 32.0 * np.sin(0.8147), 0.0), id="crosser")


@pytest.fixture(scope="module")
def planner():
    return Planner(aerosonde())


def pass_side_and_distance(plan, obstacle):
    """(side, horizontal distance) at the plan's closest approach: +1 when the ownship
    passes to the left of the obstacle in the relative frame, -1 to its right."""
    t = plan.t_grid_s
    p = plan.samples.position_m
    c = np.asarray(obstacle.center_m) + np.outer(t, obstacle.velocity_mps)
    r = (p - c)[:, :2]
    k = int(np.argmin(np.hypot(r[:, 0], r[:, 1])))
    v_rel = plan.samples.velocity_mps[k, :2] - np.asarray(obstacle.velocity_mps)[:2]
    cross = v_rel[0] * r[k, 1] - v_rel[1] * r[k, 0]
    return int(np.sign(cross)), float(np.hypot(*r[k]))


@pytest.mark.parametrize("obstacle", [DRIFTING, CROSSING], ids=["overtaking", "crossing"])
def test_the_pass_rows_give_way_on_the_rules_side(planner, obstacle):
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [obstacle], sides={obstacle.id: -1})
    side, dist = pass_side_and_distance(plan, obstacle)
    assert side == -1
    assert plan.safe and dist >= obstacle.radius_m
    assert plan.sides == {obstacle.id: -1}


def test_the_crossing_pass_is_behind_the_crosser(planner):
    plan = planner.plan(CRUISE, 0.0, REFERENCE, [CROSSING], sides={"crosser": -1})
    t = plan.t_grid_s
    c = np.asarray(CROSSING.center_m) + np.outer(t, CROSSING.velocity_mps)
    # the crosser moves +y: when it crosses the ownship's track (x axis) the ownship is
    # still short of the crossing point
    k = int(np.argmin(np.abs(c[:, 1] - plan.samples.position_m[:, 1])))
    assert plan.samples.position_m[k, 0] < c[k, 0] - 100.0


def test_no_pass_rows_without_a_required_side(planner, monkeypatch):
    """Rules off (no ``sides``; the jog fix holds the seed's own side), the plans are those
    of the planner without the rows."""
    plain = planner.plan(CRUISE, 0.0, REFERENCE, [DRIFTING, CROSSING])
    monkeypatch.setattr(planner_module, "_pass_rows",
                        lambda *a: (np.zeros((0, a[5].size, 3)), np.zeros(0), []))
    other = planner.plan(CRUISE, 0.0, REFERENCE, [DRIFTING, CROSSING])
    np.testing.assert_array_equal(plain.control_points, other.control_points)
    assert plain.sides == other.sides


def test_a_negative_allowance_asks_for_an_offset(planner):
    """The compiled term with a negative allowance equals the formula: charged until the
    offset towards the side reaches -a."""
    setup, seeds, names = planner.seeds(CRUISE, 0.0, REFERENCE, [DRIFTING])
    z = seeds[list(names).index("reference")]
    s = planner.grid.sample(setup.position0_m, setup.initial, z)
    pos, vel, acc = s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:]
    n = pos.shape[0]
    d = np.zeros((1, n, 3))
    d[0, n // 2: n // 2 + 10] = (0.0, -1.0, 0.0)
    base = setup.cost
    sided = replace(base, side_directions=d, side_allowance_m=np.array([-40.0]))
    off = -(pos[:, 1] - base.desired_position_m[:, 1])  # offset to the right, m
    want = sided.config.side_weight / n * sum(
        max(0.0, 40.0 - off[k]) ** 2 for k in range(n // 2, n // 2 + 10))
    assert want > 0.1
    assert sided.side_value(pos) == pytest.approx(want, rel=1e-12)
    got = sided.terms(pos, vel, acc).position - base.terms(pos, vel, acc).position
    assert got == pytest.approx(want, rel=1e-10)
    with pytest.raises(ValueError, match="side_allowance_m"):
        _ = replace(base, side_directions=d, side_allowance_m=np.array([np.nan])).params


def pair(name, start, heading_deg, speed_mps, duration_s):
    """The ownship on the x axis at 30 m/s and one equipped aircraft on a straight line,
    both with the rules on."""
    line = {"kind": "line", "start_m": start, "heading_deg": heading_deg,
            "speed_mps": speed_mps}
    return parse_scenario({
        "format": 1, "name": name, "description": name, "duration_s": duration_s,
        "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "rules": {"right_of_way": True},
        "traffic": [{"id": "other", "aircraft": "aerosonde",
                     "start": {"position_m": start, "speed_mps": speed_mps,
                               "heading_deg": heading_deg},
                     "reference": line, "radius_m": 150}]})


# the campaign's equipped encounters (seed 10) that passed on the wrong side before: an
# overtaken aircraft drifting across the course (overtaking 70) and a crosser from the right
# whose straight-line miss is ahead of it (crossing 20)
PAIRS = {"overtaking": ([650.38028, -15.00734, 967.056], -4.4649, 21.296, 112.0),
         "crossing": ([524.70294, -1814.52288, 1049.007], 46.6796, 31.9776, 117.0)}


def fly(kind, fixed=True):
    """Fly a pair; ``fixed=False``: without the pass rows and without the side check of a
    kept plan (``simulation._passes_on``), and with the other predicted from its track, not
    along its broadcast plan (the regime these encounters were found in: with intent the
    overtaking pair passes on the rule's side even without the pass rows)."""
    rows, check = planner_module._pass_rows, simulation._passes_on
    prediction = PRESETS["full"]
    if not fixed:
        planner_module._pass_rows = lambda *a: (np.zeros((0, a[5].size, 3)), np.zeros(0), [])
        simulation._passes_on = lambda *a: True
        prediction = replace(prediction, predict_intent=False)
    try:
        return simulate(pair(kind, *PAIRS[kind]), keep_plans=False, prediction=prediction)
    finally:
        planner_module._pass_rows, simulation._passes_on = rows, check


def side_passed(run):
    """The ownship's side of passing the other at the closest approach (relative frame) and
    the distance there."""
    rel = run.position_m - run.traffic[0].position_m
    k = int(np.argmin(np.linalg.norm(rel, axis=1)))
    v = np.gradient(rel, run.t_s, axis=0)[k]
    return int(np.sign(v[0] * rel[k, 1] - v[1] * rel[k, 0])), float(np.linalg.norm(rel[k]))


@pytest.fixture(scope="module")
def runs():
    return {kind: fly(kind) for kind in PAIRS}


@pytest.mark.parametrize("kind", sorted(PAIRS))
def test_without_pass_rows_the_give_way_aircraft_passes_on_the_wrong_side(kind):
    side, dist = side_passed(fly(kind, fixed=False))
    assert side == 1 and dist > 150.0


@pytest.mark.parametrize("kind", sorted(PAIRS))
def test_the_give_way_aircraft_passes_on_the_rules_side(runs, kind):
    run = runs[kind]
    side, dist = side_passed(run)
    assert side == -1 and dist > 150.0
    first = run.rules.first["other"][1]
    assert str(first.role) == "give-way" and int(first.side) == -1


@pytest.mark.parametrize("kind", sorted(PAIRS))
def test_the_stand_on_aircraft_keeps_its_course_throughout(runs, kind):
    """It stands on: the give-way turn away must not end its conflict mid-manoeuvre (the pair
    is judged closing on the courses), or it avoids the give-way aircraft as a plain
    obstacle (overtaking 70: 164 m off its course)."""
    run = runs[kind]
    tr = run.traffic[0]
    ref = tr.traffic.reference.sample(run.t_s)[0]
    assert np.max(np.linalg.norm((tr.position_m - ref)[:, :2], axis=1)) < 30.0
    assert not tr.rules.last_resort_s




def test_an_unreachable_side_is_not_forced_after_an_unavoidable_conflict():
    """An intruder at 80 m/s 300 m ahead (zone 100 m, 2.7 s to contact): no side can be
    reached, so none is required: the rules change no plan; once it is 500 m behind, the
    aircraft is within 50 m of its route (its escape's offset) and only closes on it, as
    with the rules off (held to the right before, it swerved 82 m)."""
    runs, sides = {}, {}
    for rules in (False, True):
        sc = replace(parse_scenario(FAST), right_of_way=rules)
        run = simulate(sc, prediction=PRESETS["full"])
        ob = run.obstacle_positions_m[0]
        behind = (ob[:, 0] < run.position_m[:, 0]) & (
            np.linalg.norm(run.position_m - ob, axis=1) > 500.0)
        k0 = int(np.argmax(behind))
        assert behind[k0]
        off = np.abs(sc.reference.cross_track_m(run.position_m[k0:]))
        runs[rules] = float(off.max())
        assert off.max() <= off[0] + 1.0  # (no new deviation once past)
        sides[rules] = [r.sides for r in run.plans[:6]]
    assert sides[True] == sides[False]  # (the jog fix's own sides only: none required)
    assert runs[True] < 50.0
    assert runs[True] == pytest.approx(runs[False], abs=1.0)
