"""splinecas.compare: the peer loop, the geometric floor, BlueSky's peers, the table, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.campaign.evaluate import separation_metrics
from splinecas.compare import (
    Command,
    GeometricAvoidance,
    NoAvoidance,
    Observation,
    WorldObserver,
    closest_approach_linear,
    fly_batch,
)
from splinecas.compare.bluesky_peers import BlueSkyResolution
from splinecas.compare.cli import main
from splinecas.compare.run import CompareSpec, summarize
from splinecas.obstacles import SphereObstacle
from splinecas.reference import LineReference
from splinecas.scenario import OwnshipInitial, PlannerSettings, Scenario


def _scenario(obstacles=(), duration_s=120.0, start=(0.0, 0.0, 1000.0), heading=0.0,
              speed=30.0) -> Scenario:
    return Scenario(name="t", description="", duration_s=duration_s, aircraft=aerosonde(),
                    ownship=OwnshipInitial(start, speed, heading),
                    reference=LineReference((0.0, 0.0, 1000.0), 0.0, 30.0),
                    obstacles=tuple(obstacles), planner=PlannerSettings(), source="test")


def _head_on(offset_m: float = 20.0, distance_m: float = 3000.0) -> SphereObstacle:
    # Closing at 60 m/s: closest approach at t = 50 s, offset_m to the left (+y).
    return SphereObstacle((distance_m, offset_m, 1000.0), 150.0, (-30.0, 0.0, 0.0), 0.0,
                          "intruder1")


class _Hold:
    """A method that always commands the same thing (to test the autopilot)."""

    name = "hold"

    def __init__(self, command: Command) -> None:
        self.command = command

    def decide(self, t_s, own_state, intruders, wind_mps=None):
        return self.command


# --------------------------------------------------------------------------------------------
# geometry

def test_closest_approach_linear_matches_closed_form_and_sampling():
    rel = np.array([1000.0, 50.0, -20.0])
    w = np.array([-60.0, 0.0, 0.0])
    tcpa, dcpa = closest_approach_linear(rel, w)
    assert tcpa == pytest.approx(1000.0 / 60.0)
    assert dcpa == pytest.approx(math.hypot(50.0, 20.0))
    rng = np.random.default_rng(3)
    for _ in range(20):
        rel, w = rng.normal(0, 500, 3), rng.normal(0, 30, 3)
        tcpa, dcpa = closest_approach_linear(rel, w)
        t = np.linspace(tcpa - 5, tcpa + 5, 20001)
        d = np.linalg.norm(rel[None] + w[None] * t[:, None], axis=1)
        assert dcpa == pytest.approx(d.min(), abs=1e-3)
        assert t[np.argmin(d)] == pytest.approx(tcpa, abs=1e-3)
    assert closest_approach_linear(rel, np.zeros(3)) == (0.0, pytest.approx(np.linalg.norm(rel)))


def test_world_observer_tells_the_truth_after_appearance_without_surveillance():
    ob = SphereObstacle((100.0, 0.0, 1000.0), 150.0, (1.0, 2.0, 0.5), 10.0, "p")
    sc = _scenario([ob])
    observe = WorldObserver(sc)
    assert observe(5.0, sc.ownship.state()) == []
    seen = observe(20.0, sc.ownship.state())
    assert len(seen) == 1 and seen[0].id == "p" and seen[0].radius_m == 150.0
    np.testing.assert_allclose(seen[0].position_m, [120.0, 40.0, 1010.0])


# --------------------------------------------------------------------------------------------
# loop and autopilot

def test_no_avoidance_flies_the_reference():
    sc = _scenario([_head_on()])
    run = fly_batch([sc], [NoAvoidance()])[0]
    ref = sc.reference.sample(run.t_s)[0]
    assert np.abs(run.state[:, :3] - ref).max() < 1e-6
    assert not run.resolving.any()
    assert run.decision_ms.size == 121               # one decision a second, 0..120 s


def test_route_guidance_brings_an_offset_aircraft_back():
    sc = _scenario(start=(0.0, -200.0, 1000.0), duration_s=150.0)
    run = fly_batch([sc], [NoAvoidance()])[0]
    cross = sc.reference.cross_track_m(run.state[:, :3])
    assert cross[0] == pytest.approx(200.0)
    assert cross[-200:].max() < 5.0                   # back on the line for the last 40 s


def test_autopilot_holds_heading_and_speed_within_limits():
    lim = aerosonde().limits
    for heading_deg, sign in ((60.0, 1.0), (-60.0, -1.0)):
        sc = _scenario(duration_s=60.0)
        run = fly_batch([sc], [_Hold(Command(math.radians(heading_deg), 25.0))])[0]
        assert math.degrees(run.state[-1, 4]) == pytest.approx(heading_deg, abs=0.5)
        assert run.state[-1, 5] == pytest.approx(25.0, abs=0.1)
        assert run.state[-1, 2] == pytest.approx(1000.0, abs=2.0)
        bank = run.inputs[:, 0]
        # A left turn (heading increasing) is a positive bank; a right one negative.
        assert sign * bank[5] > math.radians(25.0)
        assert np.all(np.abs(bank) <= lim.bank_rad[1] + 1e-12)
        assert np.all((run.inputs[:, 2] >= 0.0) & (run.inputs[:, 2] <= lim.load_factor[1]))
        assert np.all((run.state[:, 5] >= lim.speed_mps[0]) & (run.state[:, 5] <= 33.0))


def test_autopilot_climbs_to_and_levels_at_an_altitude():
    sc = _scenario(duration_s=80.0)
    run = fly_batch([sc], [_Hold(Command(0.0, 30.0, 3.0, 1100.0))])[0]
    assert run.state[-1, 2] == pytest.approx(1100.0, abs=1.0)
    vz = run.state[:, 5] * np.sin(run.state[:, 3])
    assert vz.max() == pytest.approx(3.0, abs=0.3)


def test_fly_batch_checks_its_arguments():
    sc = _scenario()
    with pytest.raises(ValueError, match="methods"):
        fly_batch([sc, sc], [NoAvoidance()])
    with pytest.raises(ValueError, match="decision_s"):
        fly_batch([sc], [NoAvoidance()], decision_s=0.3)


def test_batch_equals_one_at_a_time():
    scs = [_scenario([_head_on(o)]) for o in (0.0, 40.0, -80.0)]
    together = fly_batch(scs, [GeometricAvoidance() for _ in scs])
    for sc, run in zip(scs, together, strict=True):
        alone = fly_batch([sc], [GeometricAvoidance()])[0]
        np.testing.assert_allclose(run.state, alone.state, atol=1e-9)


# --------------------------------------------------------------------------------------------
# the geometric floor

def test_geometric_floor_turns_right_avoids_and_returns():
    sc = _scenario([_head_on(0.0)], duration_s=200.0)
    run = fly_batch([sc], [GeometricAvoidance(lookahead_s=30.0)])[0]
    y = run.state[:, 1]
    assert y.min() < -150.0 and y.max() < 1.0        # right of +x is -y
    assert np.all(run.inputs[:, 0] >= -math.radians(30.0) - 1e-12)
    first = int(np.argmax(run.resolving))
    assert first == pytest.approx(50 - 30, abs=2)     # turns when tcpa < 30 s (t = 20 s)
    assert run.inputs[first * 5 + 5, 0] == pytest.approx(-math.radians(30.0), abs=1e-6)
    sep = separation_metrics(run.t_s, run.state[:, :3], sc.obstacles)
    assert not sep["los"] and sep["min_distance_m"] > 150.0
    assert sc.reference.cross_track_m(run.state[-1:, :3])[0] < 10.0


def test_geometric_floor_ignores_a_wide_miss():
    sc = _scenario([_head_on(400.0)])
    run = fly_batch([sc], [GeometricAvoidance()])[0]
    assert not run.resolving.any()


# --------------------------------------------------------------------------------------------
# BlueSky's peers (their code, through the module's adapter)

def _bluesky_detect_own_pairs(method: BlueSkyResolution, t, state, intruders):
    traf = method.traffic(t, state, intruders)
    radius = np.array([150.0] * traf.ntraf)
    conf = method.detect(traf, radius)
    return traf, conf, [p for p in conf.confpairs if p[0] == "OWN"]


def test_bluesky_traffic_mapping_round_trips_the_geometry():
    method = BlueSkyResolution("MVP", aerosonde())
    own = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])         # heading +x = east = 90 deg
    intr = [Observation("i", np.array([3000.0, 400.0, 1010.0]), np.array([0.0, -25.0, 0.0]),
                        150.0)]
    traf = method.traffic(0.0, own, intr)
    assert traf.trk[0] == pytest.approx(90.0)
    assert traf.trk[1] == pytest.approx(180.0)                  # -y = south
    from bluesky.tools.geo import kwikqdrdist
    qdr, dist_nm = kwikqdrdist(traf.lat[0], traf.lon[0], traf.lat[1], traf.lon[1])
    assert dist_nm * 1852.0 == pytest.approx(math.hypot(3000.0, 400.0), rel=1e-6)
    assert qdr == pytest.approx(math.degrees(math.atan2(3000.0, 400.0)), abs=1e-4)


def test_mvp_resolves_a_head_on_conflict_in_bluesky_terms():
    method = BlueSkyResolution("MVP", aerosonde(), lookahead_s=60.0)
    own = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    intr = [Observation("i", np.array([2400.0, 30.0, 1000.0]), np.array([-30.0, 0.0, 0.0]),
                        150.0)]
    traf, conf, pairs = _bluesky_detect_own_pairs(method, 0.0, own, intr)
    assert pairs == [("OWN", "i")]                              # BlueSky: a conflict
    tcpa = float(conf.tcpa[[p[0] == "OWN" for p in conf.confpairs]][0])
    assert tcpa == pytest.approx(40.0, rel=1e-6)
    cmd = method.resolve(traf, conf)
    # The intruder passes 30 m on the left: MVP pushes the ownship right (heading < 0).
    assert cmd.heading_rad < 0.0
    # MVP's resolution: the velocity change that makes the horizontal miss at the CPA the
    # zone radius times the margin, with the erratum factor; recompute it from the geometry.
    d, dabs_h, r = 2400.0, 30.0, 150.0 * 1.05
    dist = math.hypot(2400.0, 30.0)
    erratum = math.cos(math.asin(r / dist) - math.asin(dabs_h / dist))
    dv_mag = (r / erratum - dabs_h) / tcpa
    new_v = np.array([30.0 * math.cos(cmd.heading_rad), 30.0 * math.sin(cmd.heading_rad)])
    new_v *= cmd.speed_mps / 30.0
    assert np.linalg.norm(new_v - [30.0, 0.0]) == pytest.approx(dv_mag, rel=1e-3)
    assert d > 0
    # Flown straight at the resolved velocity, BlueSky's own detection finds no conflict.
    resolved = own.copy()
    resolved[4], resolved[5] = cmd.heading_rad, cmd.speed_mps
    _, _, after = _bluesky_detect_own_pairs(method, 0.0, resolved, intr)
    assert after == []


@pytest.mark.parametrize("name", ["MVP", "EBY", "SSD"])
def test_bluesky_methods_avoid_a_head_on_intruder_in_the_loop(name):
    sc = _scenario([_head_on(20.0)], duration_s=160.0)
    from splinecas.compare.loop import RouteGuidance

    g = RouteGuidance()
    method = BlueSkyResolution(name, sc.aircraft, route=lambda t, x: g.command(sc, t, x))
    run = fly_batch([sc], [method])[0]
    unavoided = separation_metrics(run.t_s, sc.reference.sample(run.t_s)[0], sc.obstacles)
    sep = separation_metrics(run.t_s, run.state[:, :3], sc.obstacles)
    assert unavoided["los"] and unavoided["min_distance_m"] < 30.0
    assert sep["min_distance_m"] > 140.0
    assert run.resolving.any()
    assert not run.resolving[-20:].any()                        # resumed navigation


def test_bluesky_method_names_are_checked():
    with pytest.raises(ValueError, match="method"):
        BlueSkyResolution("VO", aerosonde())


# --------------------------------------------------------------------------------------------
# the summary and the command

def _row(method, index, los, uneq_los, miss, dev, extra, manoeuvred):
    return {"method": method, "index": index, "error": "", "los": los, "nmac": False,
            "min_distance_m": 100.0 if los else 200.0, "unequipped_los": uneq_los,
            "unequipped_nmac": False, "unequipped_min_distance_m": miss,
            "max_deviation_m": dev, "extra_distance_m": extra, "return_s": 5.0,
            "manoeuvred": manoeuvred, "decision_ms_p50": 1.0, "decision_ms_max": 2.0,
            "wall_s": 0.1}


def test_summarize_counts_rates_and_ratios():
    spec = CompareSpec(methods=("none", "geometric"), n=4)
    rows = [_row("none", i, u, u, miss, 0.0, 0.0, False)
            for i, (u, miss) in enumerate([(True, 50.0), (True, 100.0), (False, 600.0),
                                           (False, 800.0)])]
    rows += [_row("geometric", 0, True, True, 50.0, 300.0, 40.0, True),
             _row("geometric", 1, False, True, 100.0, 200.0, 20.0, True),
             _row("geometric", 2, False, False, 600.0, 50.0, 5.0, True),
             _row("geometric", 3, False, False, 800.0, 0.0, 0.0, False)]
    s = summarize(rows, spec)
    g = s["methods"]["geometric"]
    assert (g["los"], g["conflicts"]) == (1, 2)
    assert g["risk_ratio_los"]["value"] == pytest.approx(0.5)
    assert g["unnecessary_manoeuvres"]["count"] == 1
    assert g["unnecessary_manoeuvres"]["n"] == 2
    assert g["extra_distance_m_p50_conflicts"] == pytest.approx(30.0)
    assert s["unequipped"] == {"los": 2, "nmac": 0, "miss_above_500_m": 2}


def test_compare_spec_rejects_unknown_methods():
    with pytest.raises(ValueError, match="methods"):
        CompareSpec(methods=("none", "tcas"))


def test_cli_writes_compare_json(tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["--n", "3", "--seed", "2", "--out", str(out), "--methods",
                 "none,geometric,mvp,splinecas", "--workers", "0", "--quiet"])
    assert code == 0
    data = json.loads((out / "compare.json").read_text())
    assert data["encounters"] == 3
    assert set(data["methods"]) == {"none", "geometric", "mvp", "splinecas"}
    for entry in data["methods"].values():
        assert isinstance(entry["los"], int) and isinstance(entry["nmac"], int)
        for key in ("extra_distance_m_p50", "max_deviation_m_p50"):
            assert isinstance(entry[key], float)
    assert data["methods"]["none"]["extra_distance_m_p50"] == 0.0
    assert isinstance(data["methods"]["mvp"]["decision_ms_p50"], float)
    assert isinstance(data["methods"]["splinecas"]["decision_ms_p50"], float)
    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert len(rows) == 12 and not any(r["error"] for r in rows)
    assert (out / "miss-scatter.png").stat().st_size > 0
    assert "| splinecas |" in capsys.readouterr().out


def test_cli_scenarios_folder_and_bad_arguments(tmp_path, capsys):
    from splinecas.campaign.encounters import campaign_encounter, write_encounter

    folder = tmp_path / "enc"
    for i in range(2):
        write_encounter(campaign_encounter(1, i), folder / f"e{i}.yaml")
    code = main(["--scenarios", str(folder), "--out", str(tmp_path / "o"), "--methods",
                 "none,geometric", "--workers", "0", "--quiet", "--no-plots"])
    assert code == 0
    data = json.loads((tmp_path / "o" / "compare.json").read_text())
    assert data["encounters"] == 2 and data["settings"]["scenarios"][0].endswith("e0.yaml")
    # a bad file sorted first: an error row per method, said under the table; no traceback
    (folder / "a-bad.yaml").write_text("format: 1\n", encoding="utf-8")
    capsys.readouterr()
    code = main(["--scenarios", str(folder), "--out", str(tmp_path / "b"), "--methods",
                 "none,geometric", "--workers", "0", "--quiet"])
    assert code == 0 and (tmp_path / "b" / "miss-scatter.png").is_file()
    out = capsys.readouterr().out
    assert "2 of 6 runs failed and are not in the table" in out
    assert "error: none: ScenarioError:" in out and "a-bad.yaml: name:" in out
    assert main(["--n", "1", "--out", str(tmp_path / "x"), "--methods", "tcas"]) == 2
    assert main(["--scenarios", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "methods" in err and "scenarios" in err


def test_world_observer_tells_the_peers_what_the_simulation_tells_splinecas():
    from splinecas.campaign.encounters import campaign_encounter
    from splinecas.compare.run import compare_config
    from splinecas.simulation import simulate

    config = compare_config(turn_rate_deg_s=(3.0, 3.0), surveillance="adsb",
                            family_weights={"head_on": 1.0}, max_duration_s=40.0)
    sc = campaign_encounter(4, 0, config).scenario
    assert sc.surveillance is not None and sc.surveillance.position_sigma_m == 15.0
    result = simulate(sc, keep_plans=False)
    observe = WorldObserver(sc)
    compared = 0
    for record, told in zip(result.replans, result.reported.told, strict=True):
        seen = {ob.id: ob for ob in observe(record.t_s, result.state[0])}
        for k, ident in enumerate(told.ids):
            centre = told.centers_at([record.t_s])[k, 0]
            np.testing.assert_allclose(seen[ident].position_m, centre, atol=1e-9)
            np.testing.assert_allclose(seen[ident].velocity_mps, told.velocities_mps[k],
                                       atol=1e-12)
            compared += 1
    assert compared >= 3
    # The estimates are not the truth: the reports carry ADS-B-like errors.
    truth = sc.obstacle_motions()[0].position_at(result.replans[-1].t_s)
    last = observe(result.replans[-1].t_s, result.state[0])[0].position_m
    assert 0.0 < np.linalg.norm(last - truth) < 100.0


def test_median_ci_covers_the_median_as_often_as_promised():
    from scipy.stats import binom

    from splinecas.compare.run import median_ci

    rng = np.random.default_rng(8)
    n, trials = 41, 4000
    hits = 0
    for _ in range(trials):
        lo, hi = median_ci(rng.exponential(1.0, n))
        hits += lo <= math.log(2.0) <= hi
    j = int(binom.ppf(0.025, n, 0.5))
    exact = 1.0 - 2.0 * binom.cdf(j - 1, n, 0.5)          # the order statistics' coverage
    assert exact >= 0.95
    assert hits / trials == pytest.approx(exact, abs=0.012)
    assert median_ci([1.0, 2.0, 3.0]) is None                 # too few for 95 %
    assert median_ci([None, float("nan")]) is None
    with pytest.raises(ValueError, match="confidence"):
        median_ci([1.0], confidence=1.0)


def test_summary_pairs_splinecas_with_each_method_on_the_same_encounters():
    spec = CompareSpec(methods=("none", "splinecas", "mvp"), n=3)
    rows = [_row("none", i, True, True, 50.0, 0.0, 0.0, False) for i in range(3)]
    rows += [_row("splinecas", i, False, True, 50.0, 80.0 + i, 10.0 * i, True) for i in range(3)]
    rows += [_row("mvp", i, False, True, 50.0, 70.0, 4.0 * i, True) for i in range(3)]
    rows.append(_row("mvp", 3, False, False, 900.0, 0.0, 100.0, False))   # no splinecas twin
    paired = summarize(rows, spec)["paired_vs_splinecas"]
    assert set(paired) == {"mvp"} and paired["mvp"]["n"] == 3
    assert paired["mvp"]["extra_distance_m_p50"] == pytest.approx(6.0)      # 0, 6, 12
    assert paired["mvp"]["max_deviation_m_p50"] == pytest.approx(11.0)      # 10, 11, 12


def test_measure_track_path_measures_are_compute_metrics_path_in_calm_air():
    from splinecas.campaign.encounters import campaign_encounter
    from splinecas.compare.run import compare_config, measure_track
    from splinecas.metrics import compute_metrics
    from splinecas.simulation import SimulationResult, simulate

    sc = campaign_encounter(1, 3, compare_config(max_duration_s=90.0, horizontal_miss_m=(0.0, 50.0),
                                                 family_weights={"head_on": 1.0})).scenario
    runs = [fly_batch([sc], [GeometricAvoidance()])[0]]
    result = simulate(sc, keep_plans=False)
    for t, state, inputs in ((runs[0].t_s, runs[0].state, runs[0].inputs),
                             (result.t_s, result.state, result.inputs)):
        row = measure_track(sc, t, state, inputs)
        path = compute_metrics(SimulationResult(sc, t, state, inputs))["path"]
        # compute_metrics rounds its JSON numbers to 1e-4
        assert row["max_deviation_m"] == pytest.approx(path["max_cross_track_m"], abs=1e-4)
        assert row["extra_distance_m"] == pytest.approx(path["extra_distance_m"], abs=1e-4)
        assert row["max_deviation_m"] > 1.0                     # they did manoeuvre
