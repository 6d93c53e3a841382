"""Recovery after an unavoidable conflict: no budget-limited replan is flown when the plan
being flown is better on the same problem, and the aircraft comes back without a new large
deviation."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.metrics import compute_metrics
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate
from splinecas.world.prediction import PRESETS

FAST = {"format": 1, "name": "fast-head-on", "description": "80 m/s intruder 300 m ahead",
        "duration_s": 160, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "obstacles": [{"id": "fast", "center_m": [300, 0, 1000], "velocity_mps": [-80, 0, 0],
                       "radius_m": 100}]}


@pytest.mark.parametrize("preset", ["full", "baseline"])
def test_after_an_unavoidable_intruder_the_aircraft_returns_to_its_route(preset):
    run = simulate(parse_scenario(FAST), prediction=PRESETS[preset])
    m = compute_metrics(run)
    assert m["violations"] == 1  # 2.7 s to contact: unavoidable, fair enough
    ob = run.obstacle_positions_m[0]
    behind = (ob[:, 0] < run.position_m[:, 0]) & (
        np.linalg.norm(run.position_m - ob, axis=1) > 500.0)
    k0 = int(np.argmax(behind))
    assert behind[k0] and run.t_s[k0] < 10.0
    ref = run.scenario.reference
    off = np.abs(ref.cross_track_m(run.position_m[k0:]))
    if preset == "full":
        # replanned at every conflict check while its plan enters the zone: once past, it only
        # closes on its route from the escape's offset
        assert off[0] < 50.0 and off.max() <= off[0] + 1.0
        flagged = [(a.t_s, b.t_s) for a, b, plan in zip(run.replans, run.replans[1:],
                                                         run.plans, strict=False)
                   if plan.min_margin_m < 0.0]
        assert flagged and all(later - t <= 1.0 + 1e-9 for t, later in flagged)
    else:
        # the paper's periodic replans: the escape (the manoeuvre that passes farthest from
        # the zone's centre) is held until the next replan, 10 s after it began
        assert off.max() < 400.0
    # (it may slow to fall back onto its schedule after the conflict's full thrust put it
    # ahead: 26.9 m/s at 26 s with the baseline prediction; the limit is 20 m/s)
    assert np.min(run.speed_mps[k0:]) > 26.0
    assert m["path"]["final_cross_track_m"] < 1.0
    # the replan that stopped at its budget with a far worse plan was not flown
    kept = [r for r in run.replans if r.seed.startswith("kept")]
    assert all(r.cost < 0.01 for r in kept)
    assert all(r.status != "iteration-limit" or r.cost < 0.1 for r in run.replans[1:])
