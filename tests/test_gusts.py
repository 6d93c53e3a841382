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

from splinecas import LineReference, Planner, PlannerConfig, aerosonde, simulation
from splinecas.scenario import parse_scenario
from splinecas.simulation import TrackingGains, WindEstimate, fly_segment, simulate
from splinecas.world.prediction import PredictionSettings
from splinecas.world.wind import WindField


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


# --- The own margin that grows while the aircraft drifts from its plans (world/prediction.py,
# docs/wind-drift.md). In moderate turbulence the losses of separation left had one cause: a
# vertical gust held for 10-30 s with the thrust at a limit, the airspeed 3-5 m/s off the
# plans', the closest approach 30-60 m from where every plan had it. The margin then grows with
# the prediction's age at the aircraft's drift beyond a floor (the mean of its ground velocity
# minus its plans' over own_drift_window_s). Held against an oracle recomputed from the flown
# arrays, in a sustained downdraft the thrust cannot beat; calm air keeps the base margin.

# A 4 m/s downdraft from 30 to 60 s: the Aerosonde's excess thrust climbs it at about 2 m/s
# at 30 m/s, so the thrust is at its limit and the aircraft falls off its plans.
DOWNDRAFT_MPS = -4.0
DOWNDRAFT_S = (30.0, 60.0)


def _scenario(turbulence: str):
    return parse_scenario({
        "format": 1, "name": "drift", "duration_s": 90, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        # far off the route: it is told at every replan and never avoided
        "obstacles": [{"id": "far", "center_m": [0, 3000, 1000], "speed_mps": 25,
                       "heading_deg": 0, "radius_m": 150}],
        "wind": {"velocity_mps": [0, 0, 0], "turbulence": turbulence, "seed": 1},
        "planner": {"replan_s": 5}}, "drift.yaml")


class _Downdraft(WindField):
    """Turbulent air (the closed loop's turbulent path) whose only gust is a downdraft."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        step = args[3]
        g = np.zeros_like(self.gusts_body_mps)
        t = np.arange(g.shape[0]) * step
        g[(t >= DOWNDRAFT_S[0]) & (t < DOWNDRAFT_S[1]), 2] = DOWNDRAFT_MPS
        self.gusts_body_mps = g


def _told_margins(result):
    """(replan time, told margin at the epoch, told margin 20 s later) of the intruder."""
    out = []
    for rec, told in zip(result.replans, result.reported.told, strict=True):
        m = told.margins_at(np.array([rec.t_s, rec.t_s + 20.0]))[0]
        out.append((rec.t_s, float(m[0]), float(m[1])))
    return out


def _drift_oracle(result, t_s: float, window_s: float) -> float:
    """The aircraft's mean ground velocity minus its plans' over the window before ``t_s``,
    recomputed from the flown states, winds and plans (a naive loop)."""
    step = result.t_s[1] - result.t_s[0]
    k = round(t_s / step)
    rows = range(max(0, k - round(window_s / step)), k)
    if not rows:
        return 0.0
    total = np.zeros(3)
    for j in rows:
        x = result.state[j]
        air = x[5] * np.array([math.cos(x[3]) * math.cos(x[4]),
                               math.cos(x[3]) * math.sin(x[4]), math.sin(x[3])])
        plan = [p for p in result.plans if p.t0_s <= j * step + 1e-9][-1]
        i = min(round((j * step - plan.t0_s) / step), plan.grid.n_steps)
        total += air + result.wind_mps[j] - plan.samples.velocity_mps[i]
    return float(np.linalg.norm(total / len(rows)))


def test_the_margin_grows_in_a_downdraft_the_thrust_cannot_beat(monkeypatch):
    monkeypatch.setattr(simulation, "WindField", _Downdraft)
    settings = PredictionSettings()
    result = simulate(_scenario("light"), prediction=settings)
    thrust_top = result.scenario.aircraft.limits.thrust_n[1]
    in_draft = (result.t_s >= DOWNDRAFT_S[0] + 5) & (result.t_s < DOWNDRAFT_S[1])
    # the premise: the thrust is at its limit for most of the downdraft
    assert np.mean(result.thrust_n[in_draft] >= thrust_top - 0.5) > 0.5
    grown = 0
    for t, at_epoch, later in _told_margins(result):
        base = settings.own_error_turbulence_m
        assert at_epoch == pytest.approx(base, abs=1e-9)  # the base margin at the replan
        drift = _drift_oracle(result, t, settings.own_drift_window_s)
        rate = max(drift - settings.own_drift_floor_mps, 0.0)
        expect = min(math.hypot(base, rate * 20.0), base + settings.own_drift_cap_m)
        assert later == pytest.approx(expect, rel=1e-6, abs=1e-6), (t, drift)
        if DOWNDRAFT_S[0] + 10 <= t <= DOWNDRAFT_S[1]:
            assert drift > 2.0, (t, drift)                 # it cannot follow its plans
            assert later > base + 5.0, (t, later)
            grown += 1
        if t < DOWNDRAFT_S[0]:
            assert later == pytest.approx(base), t         # gust-free: the base margin
    assert grown >= 4


def test_calm_air_keeps_no_own_margin():
    """In calm air the own margin is zero, whatever the drift settings."""
    for settings in (PredictionSettings(), PredictionSettings(own_drift_gain=3.0,
                                                              own_drift_floor_mps=0.0)):
        result = simulate(_scenario("none"), prediction=settings, keep_plans=False)
        for _t, at_epoch, later in _told_margins(result):
            assert at_epoch == 0.0 and later == 0.0


def test_without_the_drift_term_the_margin_is_the_constant_floor(monkeypatch):
    monkeypatch.setattr(simulation, "WindField", _Downdraft)
    result = simulate(_scenario("light"), prediction=PredictionSettings(own_drift_gain=0.0),
                      keep_plans=False)
    for _t, at_epoch, later in _told_margins(result):
        assert at_epoch == pytest.approx(40.0) and later == pytest.approx(40.0)


def test_own_margin_rate():
    s = PredictionSettings(own_drift_gain=1.5, own_drift_floor_mps=1.0)
    assert s.own_margin_rate_mps(3.0, turbulent=True) == pytest.approx(3.0)  # 1.5 (3 - 1)
    assert s.own_margin_rate_mps(0.99, turbulent=True) == 0.0
    assert s.own_margin_rate_mps(1.0, turbulent=True) == 0.0
    assert s.own_margin_rate_mps(3.0, turbulent=False) == 0.0
    assert s.own_margin_rate_mps(math.nan, turbulent=True) == 0.0


@pytest.mark.parametrize("name", ["own_drift_gain", "own_drift_floor_mps", "own_drift_cap_m",
                                  "own_drift_window_s"])
def test_bad_drift_settings_are_refused(name):
    with pytest.raises(ValueError, match=name):
        PredictionSettings(**{name: -1.0})


def test_a_straight_prediction_made_at_the_start_grows_from_the_replan():
    """A scenario's intruder known exactly has its epoch at the run's start: moved to the
    replan's time along its line it is the same motion, and its margin grows from there."""
    from splinecas.obstacles import ObstacleField, SphereObstacle
    from splinecas.simulation import _with_own_drift

    o = SphereObstacle((100.0, -50.0, 1000.0), 150.0, (3.0, 25.0, -1.0), id="i",
                       margin_m=40.0, margin_cap_m=40.0)
    grown = _with_own_drift(o, 60.0, 2.0, 40.0)
    t = np.array([0.0, 60.0, 70.0, 90.0, 200.0])
    before, after = (ObstacleField.from_obstacles([x]) for x in (o, grown))
    np.testing.assert_allclose(after.centers_at(t), before.centers_at(t), rtol=0, atol=1e-9)
    expect = np.minimum(np.hypot(40.0, 2.0 * np.maximum(t - 60.0, 0.0)), 80.0)
    np.testing.assert_allclose(after.margins_at(t)[0], expect, rtol=1e-12)
    # a track's prediction (its epoch its estimate's time) keeps its epoch and its own growth
    track = SphereObstacle((0.0, 0.0, 1000.0), 150.0, (25.0, 0.0, 0.0), id="t", epoch_s=59.5,
                           margin_m=55.0, margin_rate_mps=1.5, margin_cap_m=150.0)
    g = _with_own_drift(track, 60.0, 2.0, 40.0)
    assert g.epoch_s == 59.5 and g.center_m == track.center_m
    assert g.margin_rate_mps == pytest.approx(2.5) and g.margin_cap_m == 150.0
