"""The schedule that slips (docs/schedule.md): the delayed reference, the slip rule, the
closed loop that keeps the delay, the metrics that report it and the scenario key."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.metrics import compute_metrics
from splinecas.reference import (
    DelayedReference,
    LineReference,
    PacedReference,
    WaypointReference,
    scheduled_reference,
    slipped_delay_s,
)
from splinecas.scenario import ScenarioError, parse_scenario, scenario_to_dict
from splinecas.simulation import DEFAULT_SCHEDULE_SLIP_M, schedule_slip_m, simulate

V = 30.0


def line():
    return LineReference([0.0, 0.0, 1000.0], math.radians(30.0), V)


def circuit(laps=3):
    """A 1 km square flown ``laps`` times (a route that repeats its circuit)."""
    square = [[0, 0, 1000], [1000, 0, 1000], [1000, 1000, 1000], [0, 1000, 1000]]
    return WaypointReference(np.array(square * laps + [[0, 0, 1000]], dtype=float), V, 150.0)


# --- the delayed reference

def test_delayed_reference_samples_the_base_late():
    base = circuit()
    t = np.linspace(-20.0, 400.0, 57)
    for delay in (0.0, 3.7, 120.0):
        ref = DelayedReference(base, delay)
        for got, want in zip(ref.sample(t), base.sample(t - delay), strict=True):
            np.testing.assert_array_equal(got, want)
        assert ref.speed_mps == base.speed_mps and ref.length_m == base.length_m
        assert ref.delay_m == pytest.approx(V * delay)
    pts = base.sample(t)[0] + [5.0, -7.0, 3.0]
    ref = DelayedReference(base, 9.0)
    np.testing.assert_array_equal(ref.cross_track_m(pts), base.cross_track_m(pts))
    np.testing.assert_array_equal(ref.along_track_m(pts), base.along_track_m(pts))


@pytest.mark.parametrize("delay", [-1e-3, math.inf, math.nan, "3"])
def test_delayed_reference_refuses_a_negative_or_non_finite_delay(delay):
    with pytest.raises(ValueError, match="delay_s"):
        DelayedReference(line(), delay)
    with pytest.raises(ValueError, match="base"):
        DelayedReference("line", 1.0)


# --- the local lag

def test_local_lag_on_a_line_is_the_along_track_lag():
    ref = line()
    rng = np.random.default_rng(3)
    t = rng.uniform(0, 300, 40)
    pts = ref.sample(t - rng.uniform(-50, 400, 40) / V)[0] + rng.normal(0, 80, (40, 3))
    np.testing.assert_allclose(ref.local_lag_m(pts, t), ref.along_track_lag_m(pts, t),
                               atol=1e-9)


def test_local_lag_on_a_repeated_circuit_stays_on_its_lap():
    ref = circuit()
    t = np.array([200.0])                          # on the second lap
    behind = ref.sample(t - 40.0 / V)[0] + [0.0, 6.0, 0.0]
    # the nearest point is on the first lap: about one lap (4 km) of false lag
    assert ref.along_track_lag_m(behind, t)[0] > 3000.0
    assert ref.local_lag_m(behind, t)[0] == pytest.approx(40.0, abs=1e-9)


# --- the slip rule, closed form on a straight line

@pytest.mark.parametrize("lost", [0.0, 12.0, 29.9, 30.1, 250.0, 3000.0])
def test_slip_never_leaves_more_than_the_threshold_to_make_up(lost):
    ref = line()
    t = 200.0
    p = ref.sample([t - lost / V])[0][0] + [0.0, 0.0, 20.0]   # lost m behind, 20 m above
    slip = 30.0
    delay = slipped_delay_s(ref, 0.0, p, t, slip)
    # within the threshold the schedule holds; beyond it, it slips to where the aircraft is
    assert delay == pytest.approx(lost / V if lost > slip else 0.0, abs=1e-12)
    assert 0.0 <= V * delay <= lost + 1e-9                       # never more than was lost
    left = DelayedReference(ref, delay).local_lag_m(p, t)[0]
    assert left == pytest.approx(lost if lost <= slip else 0.0, abs=1e-9)
    assert left <= slip


def test_slip_gives_back_delay_when_ahead_and_never_goes_negative():
    ref = line()
    t = 100.0
    on_time = ref.sample([t])[0][0]
    # delayed by 10 s (300 m), the aircraft is only 100 m behind: 200 m ahead of the delay
    p = ref.sample([t - 100.0 / V])[0][0]
    assert slipped_delay_s(ref, 10.0, p, t, 30.0) == pytest.approx(100.0 / V, abs=1e-12)
    # ahead of its original schedule: back to the schedule itself, not earlier
    assert slipped_delay_s(ref, 10.0, on_time + 50 * ref.direction, t, 30.0) == 0.0
    # within the threshold: kept
    p = ref.sample([t - 10.0 - 20.0 / V])[0][0]
    assert slipped_delay_s(ref, 10.0, p, t, 30.0) == 10.0
    # a timed schedule (inf) never slips
    assert slipped_delay_s(ref, 0.0, ref.sample([t - 50.0])[0][0], t, math.inf) == 0.0


def test_slip_on_a_corner_converges_to_the_threshold():
    ref = circuit(1)
    t = 60.0                                     # the reference is in the first corner's arc
    p = ref.sample([t - 300.0 / V])[0][0]        # 300 m behind along the path, on the path
    delay = slipped_delay_s(ref, 0.0, p, t, 30.0)
    left = DelayedReference(ref, delay).local_lag_m(p, t)[0]
    assert 0.0 <= left < 5.0
    assert 0.0 < V * delay <= 300.0 + 1e-9


# --- the schedule a replan hands the planner: slip and pace

def test_scheduled_reference_without_a_pace_is_the_slip():
    ref = line()
    rng = np.random.default_rng(5)
    for _ in range(20):
        t, delay = rng.uniform(0, 300), rng.uniform(0, 20)
        p = ref.sample(t - delay - rng.uniform(-5, 80) / V)[0][0] + rng.normal(0, 20, 3)
        held = DelayedReference(ref, delay)
        for wind, cap in ((None, 31.0), (np.array([-6.0, 0.0, 0.0]), math.inf)):
            got, out = scheduled_reference(ref, held, delay, p, t, 30.0, wind, cap)
            assert got == slipped_delay_s(ref, delay, p, t, 30.0)
            if got == delay:
                assert out is held          # nothing changed: the same object
            elif got == 0.0:
                assert out is ref           # back on the route's own schedule
            else:
                assert isinstance(out, DelayedReference) and out.delay_s == got


def test_scheduled_reference_paces_and_carries_the_delay_it_reached():
    """A paced schedule falls behind as it goes: the next replan starts from the delay it
    reached there (on a line, ``d0 + (t - t0)(1 - s / V)``), not from the delay of the last
    replan; an aircraft ahead of it takes the delay back, never below zero; and a wind in
    which the route needs no more than the cap hands the planner the plain (delayed) route."""
    ref = line()
    d = ref.direction
    head = -7.0 * d                                   # needs 37 m/s of air at 30 over ground
    delay, paced = scheduled_reference(ref, ref, 0.0, ref.sample(10.0)[0][0], 10.0, math.inf,
                                       head, 32.0)
    assert isinstance(paced, PacedReference) and delay == 0.0
    s = 32.0 - 7.0
    assert np.linalg.norm(paced.sample(50.0)[1][0] - head) == pytest.approx(32.0)
    # the aircraft on the paced schedule 10 s later
    p = paced.sample(20.0)[0][0]
    delay, again = scheduled_reference(ref, paced, delay, p, 20.0, math.inf, head, 32.0)
    assert delay == pytest.approx(10.0 * (1 - s / V), abs=1e-9)
    assert again.delay_s == delay and again.t0_s == 20.0
    # 20 m ahead of it: 20 m of delay given back
    p = again.sample(30.0)[0][0] + 20.0 * d
    before = again.delay_at(30.0)
    delay, _ = scheduled_reference(ref, again, delay, p, 30.0, math.inf, head, 32.0)
    assert delay == pytest.approx(before - 20.0 / V, abs=1e-9)
    # calm: the route's own speed needs 30 m/s; the delay reached is kept as a delayed route
    delay, out = scheduled_reference(ref, again, delay, again.sample(40.0)[0][0], 40.0,
                                     math.inf, np.zeros(3), 32.0)
    assert isinstance(out, DelayedReference) and out.delay_s == delay > 0.0
    assert delay == pytest.approx(again.delay_at(40.0), abs=1e-9)
    delay, out = scheduled_reference(ref, ref, 0.0, ref.sample(40.0)[0][0], 40.0, math.inf,
                                     np.zeros(3), 32.0)
    assert out is ref and delay == 0.0


# --- the closed loop

def late_start(slip=None, reference=None, duration=240.0, behind=400.0, extra=None):
    """An aircraft that starts ``behind`` m behind its reference's start, on its line."""
    data = {
        "format": 1, "name": "late", "duration_s": duration, "aircraft": "aerosonde",
        "ownship": {"position_m": [-behind, 0.0, 1000.0], "speed_mps": V, "heading_deg": 0},
        "reference": reference or {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                                   "speed_mps": V},
        "planner": {} if slip is None else {"schedule_slip_m": slip},
    }
    data.update(extra or {})
    return parse_scenario(data)


def test_closed_loop_delay_never_negative_nor_more_than_lost():
    sc = late_start(slip=30)
    r = simulate(sc, keep_plans=False)
    d = np.asarray(r.schedule_delay_s)
    assert d.shape == r.t_s.shape and np.all(d >= 0.0)
    lost = sc.reference.along_track_lag_m(r.position_m, r.t_s)
    assert np.all(V * d <= lost + 1.0)
    assert d.max() > 0.0                        # it did slip: 400 m is more than 30 m
    m = compute_metrics(r)["path"]
    assert m["final_schedule_delay_s"] == pytest.approx(d[-1], abs=1e-3)
    assert m["final_along_track_lag_m"] == pytest.approx(lost[-1], abs=1e-3)
    # it ends on its delayed schedule (at most 30 m to make up after each slip)
    assert abs(lost[-1] - V * d[-1]) < 5.0
    assert sc.reference.cross_track_m(r.position_m).max() < 1.0


def test_a_slip_that_never_triggers_flies_the_timed_schedule_exactly():
    off = simulate(late_start(slip=False, duration=60.0), keep_plans=False)
    never = simulate(late_start(slip=1e6, duration=60.0), keep_plans=False)
    np.testing.assert_array_equal(off.state, never.state)
    assert not np.any(off.schedule_delay_s) and not np.any(never.schedule_delay_s)
    slipped = simulate(late_start(slip=DEFAULT_SCHEDULE_SLIP_M, duration=60.0),
                       keep_plans=False)
    assert slipped.schedule_delay_s[-1] == pytest.approx(400.0 / V, abs=0.5)


def test_back_on_a_repeated_circuit_with_the_slip():
    ref = {"kind": "waypoints", "speed_mps": V,
           "points_m": [[0, 0, 1000], [1500, 0, 1000], [1500, 1500, 1000],
                        [0, 1500, 1000]] * 3 + [[0, 0, 1000]]}
    runs = {}
    for slip in (30, False):
        sc = late_start(slip=slip, reference=ref, duration=420.0, behind=600.0)
        r = simulate(sc, keep_plans=False)
        runs[slip] = (r, sc.reference.cross_track_m(r.position_m)[np.asarray(r.t_s) >= 60.0])
    # 600 m late on a timed schedule it cuts the corners by hundreds of metres (measured
    # 520 m); slipped, it flies them
    assert runs[False][1].max() > 150.0
    assert runs[30][1].max() < 25.0
    m = compute_metrics(runs[30][0])["path"]
    assert 0.0 < m["final_schedule_delay_s"] <= 600.0 / V
    # the lag is local (the nearest-point projection can land on another lap)
    assert 0.0 < m["final_along_track_lag_m"] < 600.0
    assert m["extra_path_m"] == pytest.approx(m["extra_distance_m"]
                                              + m["final_along_track_lag_m"], abs=1e-3)


# --- the setting

def test_schedule_slip_key_is_validated_and_round_trips():
    assert late_start(slip=25).planner.schedule_slip_m == 25.0
    assert late_start(slip=False).planner.schedule_slip_m is False
    assert late_start().planner.schedule_slip_m is None
    for bad in (-5, 0, True, "30", math.inf):
        with pytest.raises(ScenarioError, match="schedule_slip_m"):
            late_start(slip=bad)
    again = parse_scenario(scenario_to_dict(late_start(slip=25)))
    assert again.planner.schedule_slip_m == 25.0
    assert "schedule_slip_m" not in scenario_to_dict(late_start())["planner"]


def test_default_slip_policy():
    assert schedule_slip_m(late_start()) == math.inf                 # timed by default
    assert schedule_slip_m(late_start(slip=False)) == math.inf
    assert schedule_slip_m(late_start(slip=12.5)) == 12.5
    assert DEFAULT_SCHEDULE_SLIP_M == 30.0
