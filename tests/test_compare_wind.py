"""splinecas.compare in wind, shared observations, BlueSky's prefilter, and the splinecas row's
prediction: each against an independent oracle (closed form, scipy, the world's own classes,
BlueSky's own detection, simulate() called directly)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from splinecas.aircraft import aerosonde, derivative
from splinecas.campaign.encounters import campaign_encounter
from splinecas.compare import Command, GeometricAvoidance, NoAvoidance, Observation, fly_batch
from splinecas.compare.bluesky_peers import BlueSkyResolution
from splinecas.compare.loop import SharedObserver, WorldObserver, _BatchWind, navigation_state
from splinecas.compare.run import compare_config, evaluate_chunk, measure_track
from splinecas.obstacles import SphereObstacle
from splinecas.reference import LineReference
from splinecas.scenario import OwnshipInitial, PlannerSettings, Scenario
from splinecas.simulation import TrackingGains, WindEstimate, simulate
from splinecas.world.wind import WindField, WindSettings

VALUES = {"decision_s": 1.0, "lookahead_s": 60.0, "geometric_lookahead_s": 30.0}


class _Hold:
    """Always the same ground command."""

    name = "hold"

    def __init__(self, command: Command) -> None:
        self.command = command
        self.winds: list = []

    def decide(self, t_s, own_state, intruders, wind_mps=None):
        self.winds.append(wind_mps)
        return self.command


def _windy(wind=(4.0, 6.0, 0.0), turbulence="none", seed=0, heading=0.0, speed=30.0,
           obstacles=(), duration_s=60.0, ground_speed=30.0) -> Scenario:
    return Scenario(name="w", description="", duration_s=duration_s, aircraft=aerosonde(),
                    ownship=OwnshipInitial((0.0, 0.0, 1000.0), speed, heading),
                    reference=LineReference((0.0, 0.0, 1000.0), 0.0, ground_speed),
                    obstacles=tuple(obstacles), planner=PlannerSettings(), source="test",
                    wind=WindSettings(wind, turbulence, seed))


def _crab(ground_speed: float, wind) -> tuple[float, float]:
    """Air heading and airspeed that fly +x at ``ground_speed`` in ``wind`` (wind triangle)."""
    air = np.array([ground_speed - wind[0], -wind[1]])
    return math.atan2(air[1], air[0]), float(np.hypot(*air))


# --------------------------------------------------------------------------------------------
# steady wind: closed forms

def test_steady_wind_moves_a_crabbed_peer_exactly_as_air_plus_wind():
    wind = (4.0, 6.0, 0.0)
    chi, v = _crab(28.0, wind)
    sc = _windy(wind, heading=chi, speed=v)
    run = fly_batch([sc], [_Hold(Command(0.0, 28.0))])[0]
    # the aircraft holds its air heading and airspeed; over the ground it moves at air + wind
    air = v * np.array([math.cos(chi), math.sin(chi), 0.0])
    expected = np.array([0.0, 0.0, 1000.0]) + np.outer(run.t_s, air + np.array(wind))
    np.testing.assert_allclose(run.state[:, :3], expected, atol=1e-6)
    np.testing.assert_allclose(run.state[:, 4], chi, atol=1e-9)
    np.testing.assert_allclose(run.state[:, 5], v, atol=1e-9)
    np.testing.assert_allclose(run.wind_mps, np.tile(wind, (run.t_s.size, 1)), atol=0.0)
    # the ground track is +x at 28 m/s, not the air heading
    assert abs(math.degrees(chi)) > 10.0
    np.testing.assert_allclose(np.diff(run.state[:, 0]) / 0.2, 28.0, atol=1e-6)


def test_autopilot_finds_the_wind_triangle_from_an_uncrabbed_start():
    wind = (-5.0, 7.0, 0.0)
    sc = _windy(wind, heading=0.0, speed=30.0, ground_speed=26.0)
    hold = _Hold(Command(math.radians(20.0), 26.0))
    run = fly_batch([sc], [hold])[0]
    track = math.radians(20.0)
    air = 26.0 * np.array([math.cos(track), math.sin(track)]) - np.array(wind[:2])
    assert run.state[-1, 4] == pytest.approx(math.atan2(air[1], air[0]), abs=1e-4)
    assert run.state[-1, 5] == pytest.approx(float(np.hypot(*air)), abs=1e-3)
    ground = np.diff(run.state[-50:, :2], axis=0) / 0.2
    np.testing.assert_allclose(np.arctan2(ground[:, 1], ground[:, 0]), track, atol=1e-4)
    np.testing.assert_allclose(np.hypot(ground[:, 0], ground[:, 1]), 26.0, atol=1e-3)
    # the method was told the wind estimate: the known steady wind
    np.testing.assert_allclose(hold.winds[-1], wind, atol=1e-12)


def test_navigation_state_is_the_ground_velocity():
    x = np.array([[1.0, 2.0, 3.0, 0.05, 0.4, 27.0]])
    w = np.array([[3.0, -4.0, 0.5]])
    nav = navigation_state(x, w)[0]
    v = 27.0 * np.array([math.cos(0.05) * math.cos(0.4), math.cos(0.05) * math.sin(0.4),
                         math.sin(0.05)]) + w[0]
    assert nav[5] == pytest.approx(np.linalg.norm(v))
    assert nav[4] == pytest.approx(math.atan2(v[1], v[0]))
    assert nav[3] == pytest.approx(math.asin(v[2] / np.linalg.norm(v)))
    np.testing.assert_array_equal(nav[:3], x[0, :3])


def test_extra_distance_in_wind_is_measured_over_the_ground():
    wind = (-1.0, 5.0, 0.0)
    chi, v = _crab(30.0, wind)
    sc = _windy(wind, heading=chi, speed=v)
    run = fly_batch([sc], [_Hold(Command(0.0, 30.0))])[0]
    row = measure_track(sc, run.t_s, run.state, run.inputs, wind_mps=run.wind_mps)
    assert row["extra_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert row["max_deviation_m"] == pytest.approx(0.0, abs=1e-6)
    # integrating the airspeed instead would count the headwind: (v - 30) * 60 s
    calm = measure_track(sc, run.t_s, run.state, run.inputs)
    assert calm["extra_distance_m"] == pytest.approx((v - 30.0) * 60.0, rel=1e-6)


# --------------------------------------------------------------------------------------------
# turbulence: the same gusts as simulate(), the equations of motion, the wind estimate

def test_turbulence_is_simulates_gust_series_and_moves_the_aircraft():
    wind = (3.0, -2.0, 0.0)
    chi, v = _crab(30.0, wind)
    sc = _windy(wind, "moderate", seed=11, heading=chi, speed=v)
    run = fly_batch([sc], [NoAvoidance()])[0]
    sim = simulate(sc, keep_plans=False)
    steady = np.array(wind)
    gust_peer, gust_sim = run.wind_mps - steady, sim.wind_mps - steady
    assert np.abs(gust_sim).max() > 0.5                       # there is turbulence
    # the same body-frame series: identical vertical gusts, identical horizontal magnitudes
    # (the frame is turned to each aircraft's own course)
    np.testing.assert_allclose(gust_peer[:, 2], gust_sim[:, 2], atol=1e-12)
    np.testing.assert_allclose(np.hypot(gust_peer[:, 0], gust_peer[:, 1]),
                               np.hypot(gust_sim[:, 0], gust_sim[:, 1]), atol=1e-9)
    # and the aircraft is moved by it: re-integrate the logged inputs and winds with scipy
    x = run.state[0].copy()
    for k in range(0, 100):
        def rhs(_t, s, k=k):
            return derivative(sc.aircraft, s, run.inputs[k], run.wind_mps[k])
        sol = solve_ivp(rhs, (0.0, 0.2), x, rtol=1e-10, atol=1e-10)
        x = sol.y[:, -1]
        np.testing.assert_allclose(x[:3], run.state[k + 1, :3], atol=1e-4)
    # gusts push the aircraft off the line that calm air keeps it on exactly
    cross = sc.reference.cross_track_m(run.state[:, :3])
    assert cross.max() > 1.0


def test_batch_wind_matches_windfield_and_the_wind_estimate():
    wind = WindSettings((2.0, 5.0, 0.0), "light", 4)
    sc = _windy(wind.velocity_mps, "light", seed=4)
    n = round(sc.duration_s / 0.2)
    bw = _BatchWind([sc], np.array([n]), 0.2, TrackingGains().wind_estimate_s)
    field = WindField(wind, 1000.0, 30.0, 0.2, n + 1, np.random.default_rng([4, 0]))
    est = WindEstimate(wind.velocity_mps)
    rng = np.random.default_rng(0)
    for k in range(n + 1):
        x = np.array([[0.0, 0.0, 1000.0, 0.0, rng.uniform(-3, 3), 28.0]])
        w = bw.at(k, x)
        air = 28.0 * np.array([math.cos(x[0, 4]), math.sin(x[0, 4])])
        course = math.atan2(air[1] + 5.0, air[0] + 2.0)
        np.testing.assert_allclose(w[0], field.at(k, [course])[0], atol=1e-12)
        np.testing.assert_allclose(bw.measure(w)[0], est.update(w, 0.2, 20.0), atol=1e-12)


def test_calm_scenarios_in_a_windy_batch_fly_as_alone():
    calm = Scenario(name="c", description="", duration_s=80.0, aircraft=aerosonde(),
                    ownship=OwnshipInitial((0.0, 0.0, 1000.0), 30.0, 0.0),
                    reference=LineReference((0.0, 0.0, 1000.0), 0.0, 30.0),
                    obstacles=(SphereObstacle((2400.0, 0.0, 1000.0), 150.0, (-30.0, 0.0, 0.0),
                                              0.0, "i"),), planner=PlannerSettings(),
                    source="test")
    windy = _windy((0.0, 6.0, 0.0), "moderate", seed=2)
    alone = fly_batch([calm], [GeometricAvoidance()])[0]
    mixed = fly_batch([windy, calm], [GeometricAvoidance(), GeometricAvoidance()])[1]
    np.testing.assert_array_equal(mixed.state, alone.state)


def test_traffic_is_refused_with_the_reason():
    from splinecas.campaign.encounters import EncounterConfig

    cfg = EncounterConfig(family_weights={"head_on": 1.0}, equipped_traffic=True,
                          intruder_speed_mps=(22.0, 32.0))
    sc = campaign_encounter(1, 0, cfg).scenario
    with pytest.raises(ValueError, match="traffic"):
        fly_batch([sc], [NoAvoidance()])
    row = evaluate_chunk("geometric", [0], 1, cfg, VALUES)[0]
    assert "traffic" in row["error"]


# --------------------------------------------------------------------------------------------
# BlueSky in wind and its prefilter

def test_bluesky_traffic_in_wind_has_air_relative_tas_and_heading():
    method = BlueSkyResolution("MVP", aerosonde())
    own = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])          # navigation: east at 30 m/s
    intr = [Observation("i", np.array([2000.0, 0.0, 1000.0]), np.array([0.0, -25.0, 0.0]),
                        150.0)]
    traf = method.traffic(0.0, own, intr, np.array([5.0, 0.0, 0.0]))
    np.testing.assert_allclose(traf.gs, [30.0, 25.0])
    np.testing.assert_allclose(traf.trk, [90.0, 180.0])
    np.testing.assert_allclose(traf.tas, [25.0, math.hypot(5.0, 25.0)])
    assert traf.hdg[1] == pytest.approx(math.degrees(math.atan2(-5.0, -25.0)) % 360.0)
    calm = method.traffic(0.0, own, intr)
    np.testing.assert_array_equal(calm.tas, calm.gs)


@pytest.mark.parametrize("name", ["MVP", "SSD"])
def test_bluesky_peer_avoids_a_head_on_intruder_in_steady_wind(name):
    from splinecas.compare.loop import RouteGuidance

    wind = (0.0, 8.0, 0.0)
    chi, v = _crab(30.0, wind)
    ob = SphereObstacle((3000.0, 20.0, 1000.0), 150.0, (-30.0, 0.0, 0.0), 0.0, "i")
    sc = _windy(wind, heading=chi, speed=v, obstacles=[ob], duration_s=160.0)
    g = RouteGuidance()
    method = BlueSkyResolution(name, sc.aircraft, route=lambda t, x: g.command(sc, t, x))
    run = fly_batch([sc], [method])[0]
    from splinecas.campaign.evaluate import separation_metrics

    sep = separation_metrics(run.t_s, run.state[:, :3], sc.obstacles)
    unavoided = separation_metrics(run.t_s, sc.reference.sample(run.t_s)[0], sc.obstacles)
    assert unavoided["min_distance_m"] < 30.0
    assert sep["min_distance_m"] > 140.0 and run.resolving.any()
    assert sc.reference.cross_track_m(run.state[-1:, :3])[0] < 10.0


def test_prefilter_never_hides_a_conflict_bluesky_would_detect():
    method = BlueSkyResolution("MVP", aerosonde(), lookahead_s=60.0)
    rng = np.random.default_rng(5)
    cleared = detected = 0
    for _ in range(3000):
        own = np.array([0.0, 0.0, 1000.0, 0.0, rng.uniform(-np.pi, np.pi),
                        rng.uniform(20.0, 33.0)])
        intruders = []
        for j in range(int(rng.integers(1, 4))):
            p = rng.uniform(-4000.0, 4000.0, 2)
            v = rng.uniform(-35.0, 35.0, 2)
            intruders.append(Observation(f"i{j}", np.array([*p, 1000.0 + rng.uniform(-50, 50)]),
                                         np.array([*v, 0.0]), 150.0))
        traf = method.traffic(0.0, own, intruders)
        radius = np.array([150.0] * traf.ntraf)
        conf = method.detect(traf, radius)
        if method.clear_of_conflicts(own, intruders):
            cleared += 1
            assert conf.confpairs == [] and conf.lospairs == []
        detected += bool(conf.confpairs)
    # neither side is vacuous
    assert cleared > 1000 and detected > 100


def test_prefilter_gives_the_same_runs():
    scs = [campaign_encounter(1, i, compare_config()).scenario for i in range(6)]
    for name in ("mvp", "eby"):
        from splinecas.compare.run import _peer

        on = [_peer(name, sc, VALUES) for sc in scs]
        off = [_peer(name, sc, VALUES) for sc in scs]
        for m in off:
            m.prefilter = False
        for a, b in zip(fly_batch(scs, on), fly_batch(scs, off), strict=True):
            np.testing.assert_array_equal(a.state, b.state)


# --------------------------------------------------------------------------------------------
# shared observations

def test_peers_flown_together_are_the_peers_flown_alone():
    cfg = compare_config(turn_rate_deg_s=(3.0, 3.0), surveillance="adsb", max_duration_s=90.0)
    items = [0, 1, 2]
    together = evaluate_chunk(("mvp", "geometric"), items, 3, cfg, VALUES)
    alone = {m: evaluate_chunk(m, items, 3, cfg, VALUES) for m in ("mvp", "geometric")}
    assert len(together) == 6 and not any(r["error"] for r in together)
    for row in together:
        other = next(r for r in alone[row["method"]] if r["index"] == row["index"])
        for key in ("min_distance_m", "max_deviation_m", "extra_distance_m", "los", "nmac"):
            assert row[key] == other[key]


def test_shared_observer_refuses_a_range_limited_surveillance():
    cfg = compare_config(surveillance="adsb")
    sc = campaign_encounter(1, 0, cfg).scenario
    assert not WorldObserver(sc).depends_on_ownship
    shared = SharedObserver(sc)
    first = shared(5.0, sc.ownship.state())
    assert shared(5.0, sc.ownship.state()) is first
    limited = replace(sc, surveillance=replace(sc.surveillance, range_m=2000.0))
    assert WorldObserver(limited).depends_on_ownship
    with pytest.raises(ValueError, match="range"):
        SharedObserver(limited)


# --------------------------------------------------------------------------------------------
# the splinecas row flies the default prediction

def test_splinecas_row_is_simulate_with_the_default_prediction():
    from splinecas.world.prediction import PRESETS, PredictionSettings

    cfg = compare_config(turn_rate_deg_s=(3.0, 3.0), surveillance="adsb", max_duration_s=120.0,
                         family_weights={"crossing": 1.0}, horizontal_miss_m=(0.0, 100.0))
    index = 0
    sc = campaign_encounter(2, index, cfg).scenario
    row = evaluate_chunk("splinecas", [index], 2, cfg, VALUES)[0]
    full = simulate(sc, keep_plans=False, prediction=PredictionSettings())
    base = simulate(sc, keep_plans=False, prediction=PRESETS["baseline"])
    want = measure_track(sc, full.t_s, full.state, full.inputs, full.replans)
    other = measure_track(sc, base.t_s, base.state, base.inputs, base.replans)
    assert row["min_distance_m"] == want["min_distance_m"]
    assert row["max_deviation_m"] == want["max_deviation_m"]
    # the two predictions fly this encounter differently, so the check can fail
    assert abs(want["max_deviation_m"] - other["max_deviation_m"]) > 1.0
    assert any(r.reason == "conflict" for r in full.replans)
