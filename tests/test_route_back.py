"""An aircraft flying a corner of its route stays on it past another aircraft that its route
already clears.

In the dense-airspace scenario (equipped aircraft, each predicted along the plan it
broadcast) an aircraft mid-way through a corner of its circuit, with
another aircraft's predicted path clearing its route by 40-90 m beyond the zone and the
buffer some 80-100 s ahead, planned 100-180 m off its route: the wrong-way jog fix held the
side it passes the other on, and that wall across a turning reference (which a plan within
the limits cannot follow exactly) pushed the plan off the corner. The oracle is the route
itself and the plan made with no other aircraft at all: the other aircraft needs no
avoidance, so the plan must fly the corner as if it were not there.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import ObstacleField, SampledPath, SphereObstacle
from splinecas.planner import Planner
from splinecas.reference import WaypointReference

AC = aerosonde()
SPEED = 30.0
BANK = math.radians(20.0)
# east 600 m, then a right turn to the south (the default 20 deg fillet)
CORNER = WaypointReference(np.array([[0.0, 0.0, 1000.0], [600.0, 0.0, 1000.0],
                                     [600.0, -3000.0, 1000.0]]), SPEED,
                           SPEED**2 / (9.81 * math.tan(BANK)))


def _in_the_turn(planner: Planner, t0: float):
    """On the reference at ``t0`` (in its fillet), banked as it is."""
    p, v, _ = CORNER.sample(np.array([t0]))
    x0 = np.array([*p[0], 0.0, math.atan2(v[0, 1], v[0, 0]), SPEED])
    u = planner.steady_inputs(x0).copy()
    u[0], u[2] = -BANK, 1.0 / math.cos(BANK)
    return x0, u


def _oncoming(t0: float, lateral_m: float, radius_m: float = 150.0) -> ObstacleField:
    """An equipped aircraft flying north, ``lateral_m`` east of the southbound leg, abeam of
    the reference 85 s after ``t0``, predicted along its broadcast plan (a path)."""
    tc = t0 + 85.0
    q = CORNER.sample(np.array([tc]))[0][0].copy()
    q[0] += lateral_m
    w = np.array([0.0, SPEED, 0.0])
    times = t0 + np.arange(0.0, 130.0, 0.5)
    path = SampledPath(t0, 0.5, q[None] + (times - tc)[:, None] * w[None])
    return ObstacleField.from_obstacles([SphereObstacle(tuple(q + (t0 - tc) * w), radius_m,
                                                        tuple(w), id="other", epoch_s=t0,
                                                        path=path)])


def _off_route_m(plan) -> float:
    return float(np.max(np.linalg.norm(
        plan.samples.position_m - CORNER.sample(plan.t_grid_s)[0], axis=1)))


@pytest.mark.parametrize("t0", [13.0, 16.0, 19.0])
@pytest.mark.parametrize("lateral_m", [-260.0, 260.0])
def test_a_corner_is_flown_as_if_an_aircraft_the_route_clears_were_not_there(t0, lateral_m):
    planner = Planner(AC)
    x0, u = _in_the_turn(planner, t0)
    field_ = _oncoming(t0, lateral_m)
    alone = planner.plan(x0, t0, CORNER, inputs=u)
    plan = planner.plan(x0, t0, CORNER, field_, inputs=u)
    # the regime: the route clears the other's zone and the buffer by 90 m
    ref_pos = CORNER.sample(plan.t_grid_s)[0]
    clear = float(field_.surface_distance_m(ref_pos, plan.t_grid_s).min())
    assert 100.0 < clear < 150.0
    assert str(plan.status) == "optimal"
    assert _off_route_m(plan) <= _off_route_m(alone) + 5.0
    assert (float(np.max(CORNER.cross_track_m(plan.samples.position_m)))
            <= float(np.max(CORNER.cross_track_m(alone.samples.position_m))) + 5.0)


def test_an_aircraft_the_route_runs_into_still_has_its_side_held():
    planner = Planner(AC)
    x0, u = _in_the_turn(planner, 16.0)
    plan = planner.plan(x0, 16.0, CORNER, _oncoming(16.0, 120.0), inputs=u)
    assert plan.sides  # the jog fix holds the side of the avoidance
    clear = _oncoming(16.0, 120.0).surface_distance_m(plan.samples.position_m, plan.t_grid_s)
    assert float(clear.min()) > 0.0


@pytest.mark.parametrize("t0", [3.0, 5.0, 8.0])
def test_a_side_held_past_a_corner_does_not_swing_the_plan_wide(t0):
    """Before a corner, an equipped aircraft on the next leg whose path the route runs into
    by a few metres of the buffer (outside its zone) is passed on the side held, flying the
    corner as the plan with no other aircraft does.

    The side was held on every grid point up to the pass, across the reference's course:
    before and through the corner, where no plan within the limits follows the timed
    reference exactly, that wall charged the corner's own tracking error, and the plan
    swung 560-650 m off the route (the dense benchmark: 60-160 m excursions after one such
    replan). It is now held on the pass's own leg only, once the course has settled there.
    """
    planner = Planner(AC)
    x0, u = _in_the_turn(planner, t0)
    field_ = _oncoming(t0, -160.0)
    alone = planner.plan(x0, t0, CORNER, inputs=u)
    plan = planner.plan(x0, t0, CORNER, field_, inputs=u)
    # the regime: the route runs into the buffer (20 m) by 10 m, outside the zone, and the
    # side of that pass is held
    ref_pos = CORNER.sample(plan.t_grid_s)[0]
    clear = float(field_.surface_distance_m(ref_pos, plan.t_grid_s).min())
    assert 5.0 < clear < 15.0
    assert plan.sides == {"other": 1}
    # the plan keeps the buffer and flies the corner as if alone
    assert float(field_.surface_distance_m(plan.samples.position_m, plan.t_grid_s).min()) >= 20.0
    assert _off_route_m(plan) <= _off_route_m(alone) + 15.0


@pytest.mark.parametrize("t0", [3.0, 8.0])
@pytest.mark.parametrize("lateral_m", [-160.0, -120.0])
def test_a_required_side_past_a_corner_does_not_swing_the_plan_wide(t0, lateral_m):
    """The same with the side required by the rules of the air (give way): the other
    aircraft on the next leg, 120-160 m from the route (its zone is 150 m), is passed on the
    side asked for, outside its zone and the buffer, and the corner is flown as the plan
    with no other aircraft flies it. Held across the reference's course through the corner,
    the plans went 550-670 m off the route (stopped at their iteration budget)."""
    planner = Planner(AC)
    x0, u = _in_the_turn(planner, t0)
    field_ = _oncoming(t0, lateral_m)
    alone = planner.plan(x0, t0, CORNER, inputs=u)
    plan = planner.plan(x0, t0, CORNER, field_, inputs=u, sides={"other": 1})
    assert plan.sides == {"other": 1}
    gaps = field_.surface_distance_m(plan.samples.position_m, plan.t_grid_s)
    assert float(gaps.min()) >= 20.0
    # passed on the side asked for: +1, the other's left in the relative frame
    k = int(np.argmin(np.linalg.norm(plan.samples.position_m
                                     - field_.centers_at(plan.t_grid_s)[0], axis=1)))
    rel = plan.samples.position_m[k] - field_.centers_at(plan.t_grid_s)[0][k]
    v_rel = (plan.samples.velocity_mps[k] - np.array([0.0, SPEED, 0.0]))
    assert np.sign(v_rel[0] * rel[1] - v_rel[1] * rel[0]) == 1
    assert _off_route_m(plan) <= _off_route_m(alone) + 15.0


def _corner_meeting(lateral_m: float):
    """The closed loop: the ownship east 600 m, then south, the rules of the air on, a
    schedule that slips (30 m); an equipped aircraft flying north ``lateral_m`` east of the
    southbound leg, abeam of the ownship's schedule at about 100 s."""
    from splinecas.scenario import parse_scenario

    tc = 100.0
    start_y = -(tc * SPEED - 600.0) - SPEED * tc
    return parse_scenario({
        "format": 1, "name": "corner-meeting", "description": "a meeting past a corner",
        "duration_s": 160.0, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": SPEED, "heading_deg": 0},
        "reference": {"kind": "waypoints", "speed_mps": SPEED,
                      "points_m": [[0, 0, 1000], [600, 0, 1000], [600, -4000, 1000]]},
        "planner": {"schedule_slip_m": 30.0}, "rules": {"right_of_way": True},
        "traffic": [{"id": "uav2", "aircraft": "aerosonde", "radius_m": 150,
                     "start": {"position_m": [600 + lateral_m, start_y, 1000],
                               "speed_mps": SPEED, "heading_deg": 90},
                     "reference": {"kind": "line", "start_m": [600 + lateral_m, start_y, 1000],
                                   "heading_deg": 90, "speed_mps": SPEED}}]})


def test_in_the_closed_loop_a_pass_past_a_corner_keeps_the_aircraft_on_its_schedule():
    """An equipped aircraft on the next leg, 160 m east of it (its straight course misses the
    zone, its plan runs into the buffer): the ownship passes it and stays within 45 m of
    where its schedule has it for the whole flight (30 m of which is the corner itself:
    the same corner flown alone), and within 30 m once the other has passed. Held across
    the corner, the side swung the aircraft 134 m off its schedule at 31 s, 70 s before
    the pass."""
    from splinecas.simulation import simulate

    run = simulate(_corner_meeting(160.0), keep_plans=False)
    t = run.t_s
    schedule = run.scenario.reference.sample(t - run.schedule_delay_s)[0]
    off = np.linalg.norm(run.position_m - schedule, axis=1)
    gap = np.linalg.norm(run.position_m - run.traffic[0].position_m, axis=1)
    k = int(np.argmin(gap))
    # the regime: a pass 160-200 m apart, about 100 s in, after the corner (20 s)
    assert 150.0 < gap[k] < 200.0
    assert 80.0 < t[k] < 120.0
    assert float(off.max()) <= 45.0
    assert float(off[t > t[k] + 10.0].max()) <= 30.0
