"""The closed loop's kept plan-check gaps give what recomputing them gives, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate


def _scenario(obstacles):
    return parse_scenario({
        "format": 1, "name": "caches", "duration_s": 120, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "planner": {"replan_s": 2}, "obstacles": obstacles}, "caches.yaml")


FAR = {"id": "far", "center_m": [3000, 2500, 1000], "speed_mps": 25, "heading_deg": 180,
       "radius_m": 150}
HEAD_ON = {"id": "head-on", "center_m": [2500, 40, 1000], "speed_mps": 25,
           "heading_deg": 180, "radius_m": 150}
STATIC = {"id": "block", "center_m": [1800, -900, 1000], "radius_m": 100}
LATE = {"id": "late", "center_m": [2600, 300, 1000], "radius_m": 80, "appears_s": 40}


def _random_field(rng: np.random.Generator) -> ObstacleField:
    obstacles = []
    for k in range(int(rng.integers(1, 6))):
        moving = rng.random() < 0.7
        obstacles.append(SphereObstacle(
            tuple(rng.normal(0, 2000, 3)), float(rng.uniform(50, 200)),
            tuple(rng.normal(0, 30, 3)) if moving else (0.0, 0.0, 0.0), 0.0, f"o{k}",
            float(rng.uniform(0, 50)), float(rng.normal(0, 0.05)) if rng.random() < 0.5 else 0.0,
            float(rng.uniform(0, 60)), float(rng.uniform(0, 30)), float(rng.uniform(0, 3)),
            float(rng.uniform(30, 200))))
    return ObstacleField.from_obstacles(obstacles)


def test_gap_rows_are_pointwise_and_per_obstacle_bit_for_bit():
    # what the kept rows rely on: a later grid point's gaps, and the moving obstacles' rows,
    # are what the shorter path and the moving subset give, to the last bit (turns, margins)
    rng = np.random.default_rng(7)
    for _ in range(200):
        field_ = _random_field(rng)
        n = int(rng.integers(1, 502))
        times = 10.0 + 0.2 * np.arange(n)
        path = rng.normal(0, 3000, (n, 3))
        rows = field_.surface_distance_m(path, times) - field_.margins_at(times)
        i0 = int(rng.integers(0, n))
        later = field_.surface_distance_m(path[i0:], times[i0:]) - field_.margins_at(times[i0:])
        assert later.tobytes() == rows[:, i0:].tobytes()
        moving = ~field_.is_static
        if moving.any():
            sub = field_.subset(moving)
            gaps = (sub.surface_distance_m(path, times) - sub.margins_at(times)).min(axis=0)
            assert gaps.tobytes() == rows[moving].min(axis=0).tobytes()


def test_predicts_as_compares_every_prediction_number():
    obstacles = [SphereObstacle((1.0, 2.0, 3.0), 50.0, (10.0, 0.0, 0.0), 0.0, "a", 5.0),
                 SphereObstacle((9.0, 2.0, 3.0), 60.0)]
    field_ = ObstacleField.from_obstacles(obstacles)
    assert field_.predicts_as(field_)
    assert field_.predicts_as(ObstacleField.from_obstacles(obstacles))
    # ids and appearance times do not enter a prediction
    renamed = [SphereObstacle((1.0, 2.0, 3.0), 50.0, (10.0, 0.0, 0.0), 7.0, "b", 5.0),
               obstacles[1]]
    assert field_.predicts_as(ObstacleField.from_obstacles(renamed))
    for other in ([SphereObstacle((1.0, 2.0, 3.0), 50.0, (10.0, 0.0, 0.0), 0.0, "a", 5.5),
                   obstacles[1]],
                  [obstacles[0], SphereObstacle((9.0, 2.0, 3.0), 60.0 + 1e-12)],
                  [obstacles[0], SphereObstacle((9.0, 2.0, 3.0), 60.0, margin_m=1.0)],
                  obstacles[:1], obstacles[::-1]):
        assert not field_.predicts_as(ObstacleField.from_obstacles(other))


@pytest.mark.parametrize("obstacles", [[FAR], [FAR, STATIC], [HEAD_ON, STATIC], [FAR, LATE]],
                         ids=["far", "far-static", "head-on-static", "pop-up"])
def test_kept_gaps_fly_the_same_as_recomputed(monkeypatch, obstacles):
    # the quiet checks and the settled conflict check read each plan's gap rows, kept from
    # the check after its replan; recomputed at every check (no field predicts as another),
    # the flight is the same bit for bit: replans, their reasons, the skips and the states
    scenario = _scenario(obstacles)
    calls = []
    margins_at = ObstacleField.margins_at

    def counted(self, t_s):
        calls.append(1)
        return margins_at(self, t_s)

    monkeypatch.setattr(ObstacleField, "margins_at", counted)
    kept = simulate(scenario, keep_plans=False)
    n_kept = len(calls)
    monkeypatch.setattr(ObstacleField, "predicts_as", lambda self, other: False)
    again = simulate(scenario, keep_plans=False)
    assert n_kept < len(calls) - n_kept  # (the kept rows were read)
    assert kept.quiet_skips == again.quiet_skips
    assert [(r.t_s, r.reason, r.cost, r.seed) for r in kept.replans] == \
        [(r.t_s, r.reason, r.cost, r.seed) for r in again.replans]
    assert kept.state.tobytes() == again.state.tobytes()
    if obstacles[0] is FAR:
        assert kept.quiet_skips > 0


def test_a_plan_kept_at_a_pop_up_is_checked_against_the_new_target(monkeypatch):
    # a replan on a moving target's appearance that keeps the plan flown (_keep_flying can)
    # leaves the same plan checked against a new field: the settled conflict check must see
    # the new target at its next 1 s check, not read the gaps of the field before it
    import splinecas.simulation as sim

    scenario = parse_scenario({
        "format": 1, "name": "kept-at-pop-up", "duration_s": 40, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "planner": {"replan_s": 10},
        "obstacles": [{"id": "late", "center_m": [2200, 0, 1000], "speed_mps": 20,
                       "heading_deg": 180, "radius_m": 150, "appears_s": 15}]},
        "kept.yaml")
    keep_flying = sim._keep_flying

    def keep_at_the_pop_up(f, t, told, x, u, new, extra):
        if abs(t - 15.0) < 1e-9:
            return f.plan.cost  # keep the plan flown, made before the target appeared
        return keep_flying(f, t, told, x, u, new, extra)

    monkeypatch.setattr(sim, "_keep_flying", keep_at_the_pop_up)
    result = simulate(scenario, keep_plans=False)
    replans = [(round(r.t_s, 3), r.reason) for r in result.replans]
    assert (15.0, "pop-up") in replans
    after = [(t, why) for t, why in replans if t > 15.0]
    assert after and after[0][1] == "conflict" and after[0][0] <= 16.0 + 1e-9, replans
