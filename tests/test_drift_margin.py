"""The own margin that grows while the aircraft drifts from its plans (world/prediction.py).

In moderate turbulence the losses of separation that were left all had one cause: a vertical
gust held for 10-30 s with the thrust at a limit, the airspeed 3-5 m/s off the plans', and the
closest approach 30-60 m from where every plan had it. The margin for the aircraft's own error
then grows with the prediction's age at the aircraft's drift (the mean of its ground velocity
minus its plans' over the last ``own_drift_window_s``). These tests hold that margin against
an oracle recomputed from the flown arrays, in a sustained downdraft the thrust cannot beat,
and check that calm air and a plain gust-free turbulent run keep the base margin.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas import simulation
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate
from splinecas.world.prediction import PredictionSettings
from splinecas.world.wind import WindField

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
