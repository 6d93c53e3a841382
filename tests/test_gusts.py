"""The closed loop in turbulence and in a wind the planner is not told (docs/world.md).

Bounds, and why: the Aerosonde's excess thrust climbs it at about 2 m/s at 30 m/s and idle
glides it at about 3 m/s, while MIL-HDBK-1797 vertical gusts at 1000 m have 2.2 (light) and
3.2 m/s (moderate) rms and last ``L_w / V``, about 18 s: no law can hold height through them
at constant airspeed, and the tracking law gives height first (``speed_window_mps``), so the
height excursions are tens of metres. The lateral channel costs no energy (bank) and stays
within a few tens of metres in light turbulence. Before this version the same runs strayed
330 m sideways and 1.4 km along the track (light, seed 3), with 13 of 49 replans ``unsafe``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas import LineReference, Planner, PlannerConfig, aerosonde
from splinecas.scenario import parse_scenario
from splinecas.simulation import TrackingGains, WindEstimate, fly_segment, simulate


def _line(turbulence: str, seed: int, steady=(0.0, 0.0, 0.0)):
    return parse_scenario({
        "format": 1, "name": "gusts", "duration_s": 240, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "wind": {"velocity_mps": list(steady), "turbulence": turbulence, "seed": seed},
        "planner": {"replan_s": 5}}, "gusts.yaml")


def _errors(result):
    ref, _, _ = result.scenario.reference.sample(result.t_s)
    d = result.position_m - ref
    return np.abs(d[:, 1]).max(), np.abs(d[:, 2]).max(), np.abs(d[:, 0]).max()


# (turbulence, lateral bound m, vertical bound m, least fraction of optimal replans); the
# first three seeds, not chosen (seed 4 is worse: see docs/world.md, known limits)
CASES = [("light", 40.0, 100.0, 0.9), ("moderate", 150.0, 150.0, 0.7)]


@pytest.mark.parametrize(("turbulence", "lateral_m", "vertical_m", "optimal"), CASES)
def test_turbulence_is_ridden_not_chased(turbulence, lateral_m, vertical_m, optimal):
    ac = aerosonde()
    lo, hi = ac.limits.speed_mps
    for seed in (1, 2, 3):
        result = simulate(_line(turbulence, seed), keep_plans=False)
        gusts = result.wind_mps
        assert np.std(gusts[:, 2]) > 1.0               # the gusts really are there
        lateral, vertical, _ = _errors(result)
        assert lateral < lateral_m, (seed, lateral)
        assert vertical < vertical_m, (seed, vertical)
        v = result.speed_mps
        assert np.all((v >= lo - 0.05) & (v <= hi + 0.05)), (seed, v.min(), v.max())
        statuses = [str(r.status) for r in result.replans]
        assert statuses.count("optimal") >= optimal * len(statuses), (seed, statuses)


def test_light_turbulence_in_a_steady_wind_keeps_the_line():
    result = simulate(_line("light", 3, (5.7, 5.7, 0.0)), keep_plans=False)
    lateral, vertical, along = _errors(result)
    assert lateral < 40.0 and vertical < 100.0 and along < 150.0
    assert all(str(r.status) == "optimal" for r in result.replans)


def _fly_tailwind(estimate: bool, tailwind_mps: float, duration_s: float = 240.0):
    """Replan every 5 s along an eastbound 30 m/s line in a steady tailwind the planner is not
    told; with ``estimate`` it is told the :class:`WindEstimate` of the measured wind."""
    ac = aerosonde()
    planner = Planner(ac, PlannerConfig())
    reference = LineReference([0.0, 0.0, 1000.0], 0.0, 30.0)
    wind = np.array([tailwind_mps, 0.0, 0.0])
    x = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    u = planner.steady_inputs(x)
    gains, step, per = TrackingGains(), 0.2, 25
    est = WindEstimate(np.zeros(3))
    plan, states = None, []
    for r in range(round(duration_s / 5.0)):
        told = est.mps.copy() if estimate else None
        plan = planner.plan(x, r * 5.0, reference, inputs=u, previous=plan, wind_mps=told)
        seg, _, x, u = fly_segment(ac, x, u, plan, 0, per, True, gains, step, wind_mps=wind,
                                   known_wind_mps=told)
        # measured wind: ground velocity (satellite navigation) minus air velocity
        est.update(np.repeat(wind[None], per, axis=0), step, gains.wind_estimate_s)
        states.append(seg)
    states = np.concatenate(states)
    t = np.arange(states.shape[0]) * step
    return states[:, 0] - 30.0 * t, est.mps


@pytest.mark.parametrize("tailwind_mps", [2.0, 4.0])
def test_an_unknown_steady_wind_no_longer_lags(tailwind_mps):
    along, estimate = _fly_tailwind(True, tailwind_mps)
    np.testing.assert_allclose(estimate, [tailwind_mps, 0.0, 0.0], atol=1e-3)
    assert np.abs(along[-300:]).max() < 10.0           # the last minute: on schedule
    assert np.abs(along).max() < 60.0
    blind, _ = _fly_tailwind(False, tailwind_mps)
    assert np.abs(blind[-300:]).max() > 150.0          # without it: the old lag


def test_wind_estimate_keeps_a_steady_wind_exactly_and_averages_gusts():
    steady = np.array([5.7, 5.7, 0.0])
    est = WindEstimate(steady)
    est.update(np.repeat(steady[None], 1000, axis=0), 0.2, 20.0)
    np.testing.assert_array_equal(est.mps, steady)      # calm / known wind: bit for bit
    rng = np.random.default_rng(4)
    est = WindEstimate(np.zeros(3))
    est.update(steady + rng.normal(0.0, 2.0, (3000, 3)), 0.2, 20.0)
    # white noise of 2 m/s through a 20 s filter at 0.2 s: sigma 2 sqrt(0.2 / 40) = 0.14 m/s
    np.testing.assert_allclose(est.mps, steady, atol=0.6)
    est = WindEstimate(np.zeros(3))
    est.update(np.repeat(steady[None], 100, axis=0), 0.2, 20.0)   # one time constant
    np.testing.assert_allclose(est.mps, steady * (1.0 - math.exp(-1.0)), rtol=1e-12)


@pytest.mark.parametrize(("name", "value"), [("wind_estimate_s", 0.0),
                                             ("replan_from_plan_m", math.nan),
                                             ("speed_window_mps", -1.0)])
def test_bad_turbulence_gains_are_refused(name, value):
    with pytest.raises(ValueError, match=name):
        TrackingGains(**{name: value})


def test_obstacles_are_told_in_the_aircraft_frame():
    """A plan that starts ``offset`` from the aircraft sees every obstacle moved by
    ``-offset``: the plan's start keeps the aircraft's distance to each of them, at every
    time, moving, turning or static."""
    from splinecas import SphereObstacle
    from splinecas.obstacles import ObstacleField
    from splinecas.simulation import _relative_to

    told = ObstacleField.from_obstacles([
        SphereObstacle((900.0, 40.0, 1000.0), 150.0, (-20.0, 3.0, 0.5), 0.0, "a",
                       epoch_s=10.0, turn_rate_rps=0.05, turn_for_s=20.0, margin_m=12.0),
        SphereObstacle((300.0, -200.0, 980.0), 60.0, (0.0, 0.0, 0.0), 0.0, "b")])
    aircraft = np.array([120.0, 15.0, 1003.0])
    plan_start = np.array([190.0, 2.0, 1010.0])
    moved = _relative_to(told, aircraft - plan_start)
    times = np.linspace(0.0, 60.0, 31)
    path = np.repeat(aircraft[None], times.size, axis=0)
    np.testing.assert_allclose(
        moved.surface_distance_m(path - aircraft + plan_start, times),
        told.surface_distance_m(path, times), atol=1e-9)
    np.testing.assert_array_equal(moved.margins_at(times), told.margins_at(times))
    assert moved.ids == told.ids
    np.testing.assert_array_equal(told.centers_m[0], [900.0, 40.0, 1000.0])  # not changed


def test_a_crossing_in_moderate_turbulence_is_avoided_where_the_aircraft_is():
    """A generated crossing in an 8 m/s wind with moderate turbulence (campaign seed 10,
    encounter 233) in which the aircraft fell 150 m behind its plan in a downdraft: planned
    from the plan's position it passed 97 m from the intruder (zone 150 m); planned in the
    aircraft's frame it keeps outside the zone."""
    from splinecas.campaign.encounters import campaign_encounter, condition_config

    enc = campaign_encounter(10, 233, condition_config("wind8-moderate"))
    result = simulate(enc.scenario, keep_plans=False)
    ob = result.obstacle_positions_m[0]
    gap = np.linalg.norm(result.position_m - ob, axis=1).min()
    assert gap > enc.scenario.obstacles[0].radius_m, gap
