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
        # a gust changes the airspeed before any input can answer it: within 0.5 % of V
        v = result.speed_mps
        assert np.all((v >= lo - 0.15) & (v <= hi + 0.15)), (seed, v.min(), v.max())
        statuses = [str(r.status) for r in result.replans]
        assert statuses.count("optimal") >= optimal * len(statuses), (seed, statuses)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_light_turbulence_in_a_steady_wind_keeps_the_line(seed):
    """Light turbulence in an 8 m/s quartering wind: a few tens of metres sideways (before the
    replans started at the aircraft and the vertical wind estimate was dropped, seed 4 strayed
    521 m sideways with 19 of 49 replans not ``optimal``)."""
    result = simulate(_line("light", seed, (5.7, 5.7, 0.0)), keep_plans=False)
    lateral, vertical, along = _errors(result)
    assert lateral < 50.0 and vertical < 150.0 and along < 150.0, (lateral, vertical, along)
    statuses = [str(r.status) for r in result.replans]
    assert statuses.count("optimal") >= 0.95 * len(statuses), statuses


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


def test_wind_estimate_leaves_the_vertical_wind_at_the_known_one():
    """A passing downdraft is not told to the planner as a steady sink (WindEstimate)."""
    est = WindEstimate([3.0, -1.0, 0.5])
    measured = np.tile([6.0, 2.0, -4.0], (500, 1))        # 100 s: five time constants
    est.update(measured, 0.2, 20.0)
    assert est.mps[2] == 0.5
    np.testing.assert_allclose(est.mps[:2], [6.0 - 3.0 * math.exp(-5.0),
                                             2.0 - 3.0 * math.exp(-5.0)], rtol=1e-12)


def test_a_turbulent_replan_starts_where_the_aircraft_is_with_the_plans_motion():
    """Within ``replan_from_plan_m`` of the plan: the aircraft's position, the plan's velocity
    and acceleration (the flatness map in the wind told to the new plan); beyond it, or when
    the plan's state is outside the envelope: the aircraft's own state and inputs."""
    from types import SimpleNamespace

    from splinecas.flatness import flat_state
    from splinecas.simulation import _start_on_plan

    ac = aerosonde()
    ref = LineReference((0.0, 0.0, 1000.0), 0.3, 30.0)
    planner = Planner(ac, PlannerConfig(horizon_s=40.0))
    x0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.3, 30.0])
    plan = planner.plan(x0, 0.0, ref)
    wind = np.array([4.0, -2.0, 0.0])
    i = 25                                          # t = 5 s on the 0.2 s grid
    on = plan.samples.position_m[i]
    aircraft = np.concatenate([on + np.array([30.0, -20.0, 8.0]), [0.02, 0.25, 28.0]])
    f = SimpleNamespace(plan=plan, x=aircraft, u=np.array([0.1, 10.0, 1.0]))
    x, u = _start_on_plan(f, 5.0, 0.2, wind, 150.0)
    fs = flat_state(ac, plan.samples.velocity_mps[i], plan.samples.acceleration_mps2[i], wind)
    np.testing.assert_array_equal(x[:3], aircraft[:3])
    np.testing.assert_allclose(x[3:], fs.state(on)[3:], rtol=1e-12)
    np.testing.assert_allclose(u, np.clip(fs.inputs(), ac.limits.input_low,
                                          ac.limits.input_high), rtol=1e-12)
    far = SimpleNamespace(plan=plan, x=aircraft + np.array([200.0, 0, 0, 0, 0, 0]), u=f.u)
    x, u = _start_on_plan(far, 5.0, 0.2, wind, 150.0)
    assert x is far.x and u is far.u


@pytest.mark.parametrize("index", [233, 1411])
def test_encounters_in_moderate_turbulence_are_avoided_where_the_aircraft_is(index):
    """Generated encounters in an 8 m/s wind with moderate turbulence (campaign seed 10).
    233, a crossing: the aircraft fell 150 m behind its plan in a downdraft, and planned from
    the plan's position it passed 97 m from the intruder (zone 150 m). 1411, an overtaking:
    told a 4 m/s sink by the wind estimate, every replan broke the thrust limit; it passed
    123 m from the intruder and ended 1.4 km off its track."""
    from splinecas.campaign.encounters import campaign_encounter, condition_config

    enc = campaign_encounter(10, index, condition_config("wind8-moderate"))
    result = simulate(enc.scenario, keep_plans=False)
    ob = result.obstacle_positions_m[0]
    gap = np.linalg.norm(result.position_m - ob, axis=1).min()
    assert gap > enc.scenario.obstacles[0].radius_m, gap



def test_a_wind_estimate_that_follows_the_gusts_makes_the_plans_swing():
    """Why the wind estimate averages over 20 s and does not follow the gusts (docs/world.md):
    told the wind of the last 5 s, every replan is made for a different wind and the plain
    line in moderate turbulence swings (seeds 2-4: 75-106 m sideways; with the 20 s
    estimate 11-18 m). The gust the aircraft is in lasts only ``L / V`` (9-18 s at 1000 m);
    a plan lasts 100 s."""
    def lateral(gains):
        result = simulate(_line("moderate", 2), keep_plans=False, gains=gains)
        statuses = [str(r.status) for r in result.replans]
        return _errors(result)[0], statuses.count("optimal") / len(statuses)

    kept, optimal = lateral(TrackingGains())
    assert TrackingGains().wind_estimate_s == 20.0
    assert kept < 30.0 and optimal > 0.95, (kept, optimal)
    swung, _ = lateral(TrackingGains(wind_estimate_s=5.0))
    assert swung > 3.0 * kept, (swung, kept)
