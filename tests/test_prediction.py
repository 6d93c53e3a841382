"""Predictions from tracks: turning paths, margins from the covariance, replans on conflict."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.integrate

from splinecas.campaign.encounters import campaign_encounter, condition_config
from splinecas.campaign.evaluate import separation_metrics, truth_tracks
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.simulation import simulate
from splinecas.world.prediction import (
    PRESETS,
    PredictionSettings,
    predict_exact,
    predict_track,
)
from splinecas.world.tracking import TrackEstimate


def _estimate(rate_deg_s=0.0, sigma_p=10.0, sigma_v=1.0):
    cov = np.diag([sigma_p**2, (0.5 * sigma_p) ** 2, 1.0, sigma_v**2, (0.5 * sigma_v) ** 2, 0.1])
    return TrackEstimate(12.0, np.array([100.0, 50.0, 1000.0]), np.array([-20.0, 5.0, 0.0]),
                         cov, math.radians(rate_deg_s))


def test_a_turning_track_is_predicted_along_its_arc_onto_a_new_heading():
    settings = PredictionSettings()
    ob = predict_track(_estimate(3.0), 150.0, "i1", 0.0, settings)
    assert ob.turn_rate_rps == pytest.approx(math.radians(3.0))
    assert ob.turn_for_s == pytest.approx(30.0)           # 90 deg at 3 deg/s
    assert ob.epoch_s == 12.0 and ob.center_m == (100.0, 50.0, 1000.0)
    # the field's prediction against the same motion integrated by solve_ivp
    w, v0 = ob.turn_rate_rps, np.array(ob.velocity_mps)

    def rhs(t, y):
        om = w if t < 30.0 else 0.0
        return [y[3], y[4], y[5], -om * y[4], om * y[3], 0.0]

    ages = np.array([0.0, 10.0, 30.0, 55.0])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, 55.0), [*ob.center_m, *v0], t_eval=ages,
                                    rtol=1e-10, atol=1e-10, max_step=0.05)
    got = ObstacleField.from_obstacles([ob]).centers_at(12.0 + ages)[0]
    np.testing.assert_allclose(got, sol.y[:3].T, atol=1e-4)
    # a rate below the threshold, or turns switched off: straight
    assert predict_track(_estimate(0.5), 150.0, "i1", 0.0, settings).turn_rate_rps == 0.0
    off = replace(settings, predict_turns=False)
    assert predict_track(_estimate(3.0), 150.0, "i1", 0.0, off).turn_rate_rps == 0.0


def test_margins_come_from_the_covariance_and_grow_with_age():
    settings = PredictionSettings(margin_sigmas=2.0, margin_cap_m=120.0)
    ob = predict_track(_estimate(sigma_p=10.0, sigma_v=1.5), 150.0, "i1", 0.0, settings)
    assert ob.margin_m == pytest.approx(20.0)               # 2 sigma of the larger axis
    assert ob.margin_rate_mps == pytest.approx(3.0)
    field = ObstacleField.from_obstacles([ob])
    m = field.margins_at(12.0 + np.array([0.0, 10.0, 100.0]))[0]
    np.testing.assert_allclose(m, [20.0, math.hypot(20.0, 30.0), 120.0])
    assert field.max_margin_m == 120.0
    # the aircraft's own tracking error adds to the margin, not below its floor
    assert settings.own_margin_m(1.0) == 0.0
    assert settings.own_margin_m(8.0) == pytest.approx(16.0)
    # in turbulence at least the floor, and still capped above it
    assert settings.own_margin_m(1.0, turbulent=True) == settings.own_error_turbulence_m == 40.0
    assert settings.own_margin_m(8.0, turbulent=True) == 40.0
    assert PredictionSettings(own_error_cap_m=60.0).own_margin_m(25.0, True) == 50.0
    assert PredictionSettings(own_error_cap_m=60.0).own_margin_m(90.0, True) == 60.0
    assert PRESETS["baseline"].own_margin_m(30.0, turbulent=True) == 0.0
    extra = predict_track(_estimate(), 150.0, "i1", 0.0, settings, extra_margin_m=16.0)
    assert extra.margin_m == pytest.approx(ob.margin_m + 16.0)


def test_exact_knowledge_measures_the_turn_from_the_velocity_history():
    settings = PredictionSettings()
    w = math.radians(-4.0)
    v_now = np.array([20.0 * math.cos(w), 20.0 * math.sin(w), 0.0])
    ob = predict_exact(np.array([0.0, 0.0, 900.0]), v_now, np.array([20.0, 0.0, 0.0]), 30.0,
                       100.0, "x", 0.0, settings)
    assert ob.turn_rate_rps == pytest.approx(w) and ob.margin_m == 0.0
    straight = predict_exact(np.zeros(3), v_now, v_now, 30.0, 100.0, "x", 0.0, settings)
    assert straight.turn_rate_rps == 0.0 and straight.turn_for_s == math.inf


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="margin_sigmas"):
        PredictionSettings(margin_sigmas=-1.0)
    with pytest.raises(ValueError, match="monitor_s"):
        PredictionSettings(monitor_s=0.0)
    with pytest.raises(ValueError, match="prediction"):
        simulate(campaign_encounter(10, 0, condition_config("straight")).scenario,
                 prediction="full")
    assert PRESETS["baseline"].monitor_s is None and not PRESETS["baseline"].predict_turns
    with pytest.raises(ValueError, match="turn_for_s"):
        SphereObstacle((0, 0, 0), 10.0, turn_for_s=-1.0)


def _fly(scenario, preset):
    r = simulate(scenario, keep_plans=False, prediction=PRESETS[preset])
    return r, separation_metrics(np.asarray(r.t_s), r.position_m, truth_tracks(r))


@pytest.mark.parametrize("index", [18, 26])
def test_a_turn_after_a_replan_is_seen_and_avoided(index):
    """Encounters where the intruder's 3 deg/s turn took the planner of straight projections
    and 10 s replans inside the zone: the prediction and the conflict replans keep clear."""
    scenario = campaign_encounter(10, index, condition_config("turn3")).scenario
    radius = scenario.obstacles[0].radius_m
    _, before = _fly(scenario, "baseline")
    assert before["min_distance_m"] < radius                 # the case is a real one
    result, after = _fly(scenario, "full")
    assert after["min_distance_m"] > radius
    assert any(r.reason == "conflict" for r in result.replans)


def test_straight_exact_encounters_are_flown_as_before():
    """In the world the planner assumes, nothing changes: no conflict replans, no margins."""
    for index in range(3):
        scenario = campaign_encounter(10, index, condition_config("straight")).scenario
        base, m_base = _fly(scenario, "baseline")
        full, m_full = _fly(scenario, "full")
        assert not any(r.reason == "conflict" for r in full.replans)
        assert all(told.max_margin_m == 0.0 for told in full.reported.told)
        np.testing.assert_allclose(full.position_m, base.position_m, atol=1e-6)
        assert m_full["min_distance_m"] == pytest.approx(m_base["min_distance_m"])
