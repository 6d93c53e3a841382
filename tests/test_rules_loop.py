"""The rules of the air in the closed loop: who gives way passes on the rule's side, who
stands on keeps its course until its last resort, nobody enters a zone; metrics.json records
each conflict."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.metrics import compute_metrics
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate

BASE = {
    "format": 1, "duration_s": 200, "aircraft": "aerosonde",
    "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
    "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0, "speed_mps": 30},
}


def scenario(name, rules, **extra):
    data = {**BASE, "name": name, "description": name, **extra}
    if rules:
        data["rules"] = {"right_of_way": True}
    return parse_scenario(data)


def head_on(rules):
    # uav2 30 m to the ownship's right: left to themselves both would pass on the left
    return scenario("equipped-head-on-right", rules, traffic=[{
        "id": "uav2", "aircraft": "aerosonde",
        "start": {"position_m": [4000, -30, 1000], "speed_mps": 30, "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4000, -30, 1000], "heading_deg": 180,
                      "speed_mps": 30},
        "radius_m": 150}])


def crossing(rules, from_left):
    sign = 1 if from_left else -1
    return scenario("crossing-left" if from_left else "crossing-right", rules, obstacles=[{
        "id": "crosser", "center_m": [2400, sign * 2000, 1000], "speed_mps": 25,
        "heading_deg": -90 * sign, "radius_m": 150}])


@pytest.fixture(scope="module")
def head_on_runs():
    return {rules: simulate(head_on(rules), keep_plans=False) for rules in (False, True)}


def closest(own, other):
    d = np.linalg.norm(own - other, axis=1)
    k = int(np.argmin(d))
    return k, float(d[k])


def test_equipped_head_on_both_keep_right(head_on_runs):
    run = head_on_runs[True]
    own, uav2 = run.position_m, run.traffic[0].position_m
    k, dist = closest(own, uav2)
    assert dist > 150.0
    # each passed the other on its own right: the ownship (flying +x) is on uav2's -y side
    assert own[k, 1] < uav2[k, 1] - 100.0
    conflict = compute_metrics(run)["rules"]["conflicts"][0]
    assert conflict["class"] == "head-on" and conflict["required_side"] == -1
    assert conflict["side_passed"] == -1 and conflict["complied"] is True
    first = run.traffic[0].rules.first["ownship"][1]
    assert str(first.encounter) == "head-on" and int(first.side) == -1


def test_without_rules_the_same_pair_passes_on_the_left(head_on_runs):
    run = head_on_runs[False]
    conflict = compute_metrics(run)["rules"]["conflicts"][0]
    assert compute_metrics(run)["rules"]["right_of_way"] is False
    assert conflict["side_passed"] == 1 and conflict["complied"] is False
    assert run.rules is None
    _, dist = closest(run.position_m, run.traffic[0].position_m)
    assert dist > 150.0


def test_converging_from_the_right_gives_way_behind():
    run = simulate(crossing(True, from_left=False), keep_plans=False)
    m = compute_metrics(run)
    conflict = m["rules"]["conflicts"][0]
    assert conflict["class"] == "converging-right" and conflict["role"] == "give-way"
    assert conflict["required_side"] == -1 == conflict["side_passed"]
    assert m["violations"] == 0
    # behind: at the closest approach the crosser (moving +y) is ahead of the ownship in y
    k, _ = closest(run.position_m, run.obstacle_positions_m[0])
    assert run.obstacle_positions_m[0, k, 1] > run.position_m[k, 1]


def test_stand_on_keeps_course_then_avoids_as_a_last_resort():
    """Converging from the left, an intruder that never gives way: the ownship holds its
    course until the last resort, then avoids it and stays outside its zone."""
    run = simulate(crossing(True, from_left=True), keep_plans=False)
    m = compute_metrics(run)
    assert m["violations"] == 0
    resort = run.rules.last_resort_s["crosser"]
    tca = 80.0
    assert tca - 45.0 <= resort <= tca - 20.0
    assert run.rules.left_out["crosser"] >= 3
    before = run.t_s < resort

    def deviation(r):
        return np.linalg.norm(r.position_m - r.scenario.reference.sample(r.t_s)[0], axis=1)

    assert np.max(deviation(run)[before]) < 1.0  # kept its course and speed
    conflict = m["rules"]["conflicts"][0]
    assert conflict["role"] == "stand-on" and conflict["complied"] is True
    assert conflict["last_resort_s"] == pytest.approx(resort)
    # without the rules the same aircraft manoeuvres from the start
    free = simulate(crossing(False, from_left=True), keep_plans=False)
    assert np.max(deviation(free)[before]) > 10.0
