"""Campaigns over a user's own encounter set, the executor loop, world dimensions, converters.

Oracles: hand-written scenario files whose outcome is known from their geometry (an intruder on
a collision course loses separation without avoidance and not with it; one passing 600 m away
never does); dense brute-force sampling for closest approaches of curved true paths; closed
forms of the WGS-84 ellipsoid for the coordinate conversion.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from splinecas.campaign import CampaignError, EncounterConfig, campaign_encounter, run_campaign
from splinecas.campaign.cli import add_parser
from splinecas.campaign.cli import run as cli_run
from splinecas.campaign.convert import (
    WGS84_A_M,
    WGS84_F,
    geodetic_to_local,
    manoeuvres_from_controls,
    write_track_csv,
)
from splinecas.campaign.encounters import (
    CONDITIONS,
    SINGLE_INTRUDER_WEIGHTS,
    _escape_tracks,
    _own_track,
    condition_config,
    write_encounter,
)
from splinecas.campaign.evaluate import TruthTrack, separation_metrics
from splinecas.campaign.runner import (
    ExecutorHandle,
    InlineExecutor,
    ScenarioSetSpec,
    drive,
    read_rows,
    scenario_files,
)
from splinecas.obstacles import SphereObstacle
from splinecas.scenario import load_scenario, parse_scenario

OVERRIDES = (("max_iterations", 5),)

_HEADER = """format: 1
duration_s: 44
aircraft: aerosonde
ownship: {position_m: [0, 0, 1000], speed_mps: 30, heading_deg: 0}
reference: {kind: line, start_m: [0, 0, 1000], heading_deg: 0, speed_mps: 30}
planner: {horizon_s: 30}
"""

# name -> (text, unequipped LoS, equipped LoS); None: the file is bad
SET = {
    "a-collision.yaml": (_HEADER + "name: collision\nobstacles:\n  - {id: intruder1, center_m: "
                         "[1500, 0, 1000], velocity_mps: [-20, 0, 0], radius_m: 150}\n",
                         True, False),
    "b-clear.yaml": (_HEADER + "name: clear\nobstacles:\n  - {id: intruder1, center_m: "
                     "[1500, 600, 1000], velocity_mps: [-20, 0, 0], radius_m: 150}\n",
                     False, False),
    "c-crossing.json": (json.dumps({
        "format": 1, "name": "crossing-json", "duration_s": 44, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "obstacles": [{"id": "crosser", "center_m": [900, -750, 1000],
                       "velocity_mps": [0, 25, 0], "radius_m": 150}],
        "planner": {"horizon_s": 30}}), True, False),
    "d-bad.yml": (_HEADER.replace("heading_deg: 0}", "heading_deg: 0, bank_deg: 3}", 1)
                  + "name: bad\n", None, None),
}


@pytest.fixture(scope="module")
def encounter_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("set")
    for name, (text, _, _) in SET.items():
        (root / name).write_text(text, encoding="utf-8")
    (root / "notes.txt").write_text("not a scenario\n")
    (root / "tracks").mkdir()
    (root / "tracks" / "ignored.yaml").write_text("not: flown\n")
    return root


@pytest.fixture(scope="module")
def set_run(encounter_set: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("set-out")
    result = run_campaign(out, ScenarioSetSpec(str(encounter_set), planner_overrides=OVERRIDES),
                          workers=2, plots=True)
    return out, result


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["campaign", *argv])


# --------------------------------------------------------------------------------------------
# flying your own encounter set

def test_scenario_files_are_the_sorted_scenario_files_of_the_folder(encounter_set):
    assert scenario_files(encounter_set) == tuple(sorted(SET))
    with pytest.raises(CampaignError, match="expected a directory of scenario files"):
        scenario_files(encounter_set / "missing")
    empty = encounter_set.parent / "empty-set"
    empty.mkdir(exist_ok=True)
    with pytest.raises(CampaignError, match=r"at least one \.yaml"):
        scenario_files(empty)


def test_hand_written_set_gives_the_known_outcomes(set_run, encounter_set):
    out, result = set_run
    assert result.complete
    rows = read_rows(out)
    assert [r["file"] for r in rows] == sorted(SET)
    for row in rows:
        _, unequipped, equipped = SET[row["file"]]
        if unequipped is None:
            assert row["equipped_los"] is None and row["unequipped_los"] is None
            assert str(encounter_set / row["file"]) in row["error"]
            assert "ownship" in row["error"] and "bank_deg" in row["error"]
            continue
        assert row["error"] == "", row["error"]
        assert row["unequipped_los"] is unequipped, row["file"]
        assert row["equipped_los"] is equipped, row["file"]
        assert row["radius_m"] == 150.0 and row["family"] == "file"
    by_file = {r["file"]: r for r in rows}
    assert by_file["a-collision.yaml"]["id"] == "collision"
    # the collision course: the unequipped track passes through the intruder's centre
    assert by_file["a-collision.yaml"]["unequipped_min_distance_m"] == pytest.approx(0.0,
                                                                                     abs=1e-6)
    assert by_file["b-clear.yaml"]["unequipped_min_distance_m"] == pytest.approx(600.0, abs=1e-6)
    s = result.summary
    assert s["encounters"] == 4 and s["errors"]["count"] == 1
    assert s["errors"]["first"][0]["file"] == "d-bad.yml"
    assert s["unequipped"]["los"]["count"] == 2 and s["equipped"]["los"]["count"] == 0
    assert s["risk_ratio_los"]["value"] == 0.0 and s["risk_ratio_los"]["ci95"][1] > 0
    assert s["feasibility"]["unknown"] == 3
    assert s["resolution"]["unequipped_los_feasibility_unknown"] == 2
    assert s["campaign"]["source"] == "scenarios"
    assert pq.read_table(out / "encounters.parquet").to_pylist() == rows
    assert (out / "figures" / "paired.png").stat().st_size > 10_000


def test_set_campaign_resumes_and_refuses_a_changed_set(set_run, encounter_set, tmp_path,
                                                        capsys):
    copy = tmp_path / "set"
    copy.mkdir()
    for name in SET:
        (copy / name).write_text((encounter_set / name).read_text())
    out = tmp_path / "c"
    spec = ScenarioSetSpec(str(copy), planner_overrides=OVERRIDES)
    first = run_campaign(out, spec, workers=0, stop_after=1, plots=False)
    assert not first.complete and first.rows_added == 1
    args = _parse(["--out", str(out), "--resume", "--workers", "0", "--quiet", "--no-plots"])
    assert cli_run(args) == 0
    strip = ("wall_s", "solve_ms_p50", "solve_ms_max")
    rows = [{k: v for k, v in r.items() if k not in strip} for r in read_rows(out)]
    expect = [{k: v for k, v in r.items() if k not in strip} for r in read_rows(set_run[0])]
    assert [r["file"] for r in rows] == [r["file"] for r in expect]
    for a, b in zip(rows, expect, strict=True):
        assert {k: v for k, v in a.items() if k != "error"} == \
            {k: v for k, v in b.items() if k != "error"}
    again = tmp_path / "d"
    run_campaign(again, spec, workers=0, stop_after=1, plots=False)
    (copy / "b-clear.yaml").write_text((encounter_set / "a-collision.yaml").read_text())
    with pytest.raises(CampaignError, match=r"files: 1 added, removed or edited.*b-clear"):
        run_campaign(again, ScenarioSetSpec(str(copy), planner_overrides=OVERRIDES),
                     workers=0, resume=True)
    # a plain --resume (the set named by the manifest alone) hashes the files again too
    (copy / "e-added.yaml").write_text((encounter_set / "a-collision.yaml").read_text())
    assert cli_run(_parse(["--out", str(again), "--resume", "--workers", "0", "--quiet",
                           "--no-plots"])) == 2
    assert "files: 2 added, removed or edited" in capsys.readouterr().err


def test_command_line_with_scenarios(encounter_set, tmp_path, capsys):
    out = tmp_path / "cli"
    base = ["--scenarios", str(encounter_set), "--out", str(out), "--workers", "0",
            "--max-iterations", "5", "--quiet", "--no-plots"]
    assert cli_run(_parse([*base, "--n", "5"])) == 2
    assert "--n: not used with --scenarios" in capsys.readouterr().err
    assert cli_run(_parse([*base, "--export", "1"])) == 2
    assert "export: not used with --scenarios" in capsys.readouterr().err
    assert cli_run(_parse(base)) == 0
    text = capsys.readouterr().out
    assert "4 encounters (1 errors)" in text and "d-bad.yml" in text
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["source"] == "scenarios" and [f["name"] for f in manifest["files"]] == \
        sorted(SET)
    assert cli_run(_parse(["--out", str(out), "--resume", "--seed", "3"])) == 2
    assert "--seed: not used with --scenarios" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# the executor loop

def _boom() -> dict:
    raise RuntimeError("worker lost")


class _Spec:
    """A spec whose odd indices fail inside the executor."""

    def task(self, index):
        return (_boom, ()) if index % 2 else (dict, ({"index": index, "ok": True},))

    def error_row(self, index, error):
        return {"index": index, "error": f"{type(error).__name__}: {error}"}


@pytest.mark.parametrize("kind", ["inline", "threads"])
def test_drive_turns_failed_futures_into_error_rows_and_stops_when_asked(kind):
    executor = InlineExecutor() if kind == "inline" else \
        concurrent.futures.ThreadPoolExecutor(2)
    handle = ExecutorHandle(executor, kind, 2, 3)
    rows: list[dict] = []
    drive(handle, range(6), _Spec(), lambda row: rows.append(row) or True, lambda: None)
    assert sorted(r["index"] for r in rows) == list(range(6))
    assert all(r["error"] == "RuntimeError: worker lost" for r in rows if r["index"] % 2)
    assert all(r.get("ok") for r in rows if r["index"] % 2 == 0)
    stopped: list[dict] = []
    drive(handle, range(100), _Spec(), lambda row: stopped.append(row) or len(stopped) < 4,
          lambda: None)
    assert len(stopped) == 4
    executor.shutdown()


# --------------------------------------------------------------------------------------------
# separations against true paths

def test_truth_tracks_agree_with_straight_obstacles_and_curved_paths_with_dense_sampling():
    t = np.arange(0.0, 60.0 + 1e-9, 0.2)
    own = np.stack([30.0 * t, np.zeros_like(t), np.full_like(t, 1000.0)], axis=-1)
    ob = SphereObstacle((1500.0, 80.0, 1010.0), 150.0, (-20.0, 0.0, 0.0), 3.1, "i")
    straight = separation_metrics(t, own, [ob])
    as_track = separation_metrics(t, own, [TruthTrack("i", 150.0, 3.1, ob.center_at(t))])
    assert as_track == straight
    assert straight["min_distance_m"] == pytest.approx(math.hypot(80.0, 10.0), abs=1e-9)
    # a circular arc: the intruder turns at 6 deg/s round (1500, 400)
    w = math.radians(6.0)
    arc = np.stack([1500.0 + 400.0 * np.cos(w * t), 400.0 + 400.0 * np.sin(w * t - math.pi),
                    np.full_like(t, 1000.0)], axis=-1)
    m = separation_metrics(t, own, [TruthTrack("arc", 150.0, 0.0, arc)])
    fine = np.arange(0.0, 60.0, 0.001)
    own_f = np.stack([30.0 * fine, np.zeros_like(fine)], axis=-1)
    arc_f = np.stack([1500.0 + 400.0 * np.cos(w * fine), 400.0 + 400.0 * np.sin(w * fine
                                                                               - math.pi)],
                     axis=-1)
    brute = float(np.min(np.linalg.norm(own_f - arc_f, axis=1)))
    assert m["min_distance_m"] == pytest.approx(brute, abs=0.5)      # 0.2 s chords of the arc
    assert m["los"] is (brute < 150.0)


# --------------------------------------------------------------------------------------------
# the generator: format dicts, presets, wind

def test_encounters_are_format_dicts_that_parse_to_their_scenario(tmp_path):
    for index in range(8):
        enc = campaign_encounter(3, index)
        assert parse_scenario(enc.to_dict(), "x") == enc.scenario
        path = write_encounter(enc, tmp_path / f"{enc.id}.yaml")
        assert load_scenario(path) == enc.scenario
        enc.to_dict()["name"] = "changed"             # a copy: the encounter keeps its data
        assert enc.data["name"] == enc.id


def test_condition_presets_set_their_fields():
    assert set(CONDITIONS) >= {"straight", "turn3", "turn6", "turn3-replan2", "adsb", "radar",
                               "wind8", "equipped-head-on", "equipped-crossing"}
    straight = condition_config("straight")
    assert straight.condition == "straight" and straight.weights == {
        **{f: 0.0 for f in ("multi", "popup_static")}, **SINGLE_INTRUDER_WEIGHTS}
    assert condition_config("turn6").turn_rate_deg_s == (6.0, 6.0)
    assert condition_config("turn3-replan2").planner.replan_s == 2.0
    assert condition_config("radar").surveillance == "radar"
    head_on = condition_config("equipped-head-on")
    assert head_on.equipped_traffic and head_on.weights["head_on"] == 1.0
    assert sum(head_on.weights.values()) == 1.0
    with pytest.raises(ValueError, match=r"^condition: expected one of"):
        condition_config("turn9")
    with pytest.raises(ValueError, match=r"^surveillance: expected one of"):
        EncounterConfig(surveillance="lidar")
    with pytest.raises(ValueError, match=r"^family_weights: expected no popup_static"):
        EncounterConfig(equipped_traffic=True, intruder_speed_mps=(22.0, 32.0))
    with pytest.raises(ValueError, match=r"^intruder_speed_mps: expected speeds within"):
        EncounterConfig(equipped_traffic=True, family_weights={"head_on": 1.0})
    with pytest.raises(ValueError, match=r"^wind_speed_mps: expected less than"):
        EncounterConfig(wind_speed_mps=(0.0, 30.0))


@pytest.mark.parametrize("wind", [(8.0, 0.0, 0.0), (-8.0, 0.0, 0.0), (3.0, -7.0, 0.0),
                                  (0.0, 8.0, 0.0)])
def test_own_track_in_wind_flies_plus_x_at_its_airspeed(wind):
    cfg = EncounterConfig()
    own = _own_track(cfg, wind)
    air = own.airspeed_mps * np.array([math.cos(own.heading_rad), math.sin(own.heading_rad)])
    ground = air + np.array(wind[:2])
    assert ground[1] == pytest.approx(0.0, abs=1e-12)
    assert ground[0] == pytest.approx(own.speed_mps, rel=1e-12)
    assert 20.0 <= own.speed_mps <= 33.0 and 20.0 <= own.airspeed_mps <= 33.0
    if own.speed_mps < 33.0:                # not capped: the aircraft keeps 30 m/s in the air
        assert own.airspeed_mps == pytest.approx(30.0, rel=1e-6)
    # the "straight" escape, flown in the air mass drifting with the wind, is the reference
    t = np.arange(0.0, 60.0, 0.2)
    names, tracks = _escape_tracks(cfg, own, 10.0, t)
    assert names[0] == "straight"
    expect = np.stack([own.speed_mps * t, np.zeros_like(t), np.full_like(t, 1000.0)], axis=-1)
    assert np.allclose(tracks[0], expect, atol=1e-9)
    # a turn keeps its airspeed: ground speed minus wind has the airspeed's length everywhere
    velocity = np.diff(tracks[1], axis=0) / 0.2 - np.array(wind)
    after = t[1:] > 10.2
    assert np.allclose(np.linalg.norm(velocity[after], axis=1), own.airspeed_mps, rtol=2e-3)


# --------------------------------------------------------------------------------------------
# converters

def test_geodetic_to_local_against_the_ellipsoids_radii():
    e2 = WGS84_F * (2.0 - WGS84_F)
    origin = (0.0, 10.0, 0.0)
    p = geodetic_to_local([0.0, 0.001, 0.0, 0.0], [10.0, 10.0, 10.001, 10.0],
                          [0.0, 0.0, 0.0, 250.0], origin)
    assert np.allclose(p[0], 0.0, atol=1e-6)
    meridian = WGS84_A_M * (1.0 - e2)                  # radius of curvature north at 0 deg
    assert p[1, 1] == pytest.approx(meridian * math.radians(0.001), rel=1e-6)
    assert abs(p[1, 0]) < 1e-6
    assert p[2, 0] == pytest.approx(WGS84_A_M * math.radians(0.001), rel=1e-6)
    assert np.allclose(p[3], [0.0, 0.0, 250.0], atol=1e-6)
    # at 45 deg the east distance shrinks with the parallel's radius N cos(lat)
    lat = math.radians(45.0)
    n = WGS84_A_M / math.sqrt(1.0 - e2 * math.sin(lat) ** 2)
    q = geodetic_to_local([45.0], [0.002], [0.0], (45.0, 0.0, 0.0))
    assert q[0, 0] == pytest.approx(n * math.cos(lat) * math.radians(0.002), rel=1e-6)
    with pytest.raises(ValueError, match=r"^lat_deg: expected latitudes"):
        geodetic_to_local([91.0], [0.0], [0.0], origin)


def test_write_track_csv_round_trips_and_rejects_what_the_loader_would(tmp_path):
    t = np.array([0.0, 1.0, 2.5])
    p = np.array([[0.0, 1.0, 1000.0], [20.0, 1.0, 1000.0], [50.0, 2.0, 1001.0]])
    path = write_track_csv(tmp_path / "tracks" / "a.csv", t, p)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.allclose(data[:, 0], t) and np.allclose(data[:, 1:], p)
    assert path.read_text().splitlines()[0] == "t_s,x_m,y_m,z_m"
    with pytest.raises(ValueError, match=r"^t_s: expected strictly increasing"):
        write_track_csv(tmp_path / "b.csv", t[::-1], p)
    with pytest.raises(ValueError, match=r"^t_s: expected at least two"):
        write_track_csv(tmp_path / "b.csv", t[:1], p[:1])
    with pytest.raises(ValueError, match="finite"):
        write_track_csv(tmp_path / "b.csv", t, p * np.array([1.0, np.nan, 1.0]))


def test_manoeuvres_from_controls():
    segs = manoeuvres_from_controls([0.0, 10.0, 25.0], 60.0, turn_rate_deg_s=[0.0, 3.0, 0.0],
                                    vertical_rate_mps=[1.0, 1.0, -2.0],
                                    initial_vertical_rate_mps=1.0)
    assert segs == [{"start_s": 10.0, "duration_s": 15.0, "turn_rate_deg_s": 3.0},
                    {"start_s": 25.0, "duration_s": 35.0, "climb_mps": -3.0}]
    with pytest.raises(ValueError, match=r"^end_s: "):
        manoeuvres_from_controls([0.0, 10.0], 5.0, turn_rate_deg_s=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"^turn_rate_deg_s: expected 2"):
        manoeuvres_from_controls([0.0, 10.0], 50.0, turn_rate_deg_s=[1.0])


def test_a_larger_n_extends_a_generated_campaign_and_a_smaller_one_is_refused(tmp_path):
    from splinecas.campaign import CampaignSpec
    from splinecas.scenario import PlannerSettings

    fast = EncounterConfig(tca_s=(22.0, 26.0), warning_s=18.0, post_tca_s=2.0,
                           horizontal_miss_m=(0.0, 120.0), popup_ahead_s=(19.0, 21.0),
                           planner=PlannerSettings(horizon_s=30.0))
    out = tmp_path / "grow"
    run_campaign(out, CampaignSpec(2, 4, fast, OVERRIDES), workers=0, plots=False)
    with pytest.raises(CampaignError, match=r"n: 2 in DIR, 1 asked"):
        run_campaign(out, CampaignSpec(1, 4, fast, OVERRIDES), workers=0, resume=True)
    grown = run_campaign(out, CampaignSpec(4, 4, fast, OVERRIDES), workers=0, resume=True,
                         plots=False)
    assert grown.complete and grown.rows_before == 2 and grown.rows_added == 2
    assert json.loads((out / "manifest.json").read_text())["n"] == 4
    fresh = run_campaign(tmp_path / "fresh", CampaignSpec(4, 4, fast, OVERRIDES), workers=0,
                         plots=False)
    strip = ("wall_s", "solve_ms_p50", "solve_ms_max")
    assert [{k: v for k, v in r.items() if k not in strip} for r in read_rows(out)] == \
        [{k: v for k, v in r.items() if k not in strip} for r in read_rows(tmp_path / "fresh")]
    assert {k: v for k, v in grown.summary.items() if k != "timing"} == \
        {k: v for k, v in fresh.summary.items() if k != "timing"}


# --------------------------------------------------------------------------------------------
# the world: manoeuvres, surveillance, traffic measured against the truth

_WORLD = """format: 1
name: {name}
duration_s: 44
aircraft: aerosonde
ownship: {{position_m: [0, 0, 1000], speed_mps: 30, heading_deg: 0}}
reference: {{kind: line, start_m: [0, 0, 1000], heading_deg: 0, speed_mps: 30}}
planner: {{horizon_s: 30}}
"""


def _world_file(tmp_path: Path, name: str, body: str) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(_WORLD.format(name=name) + body, encoding="utf-8")
    return path


def test_unequipped_loss_is_measured_on_the_true_descending_path(tmp_path):
    """Told straight, 300 m above; truly descending onto the ownship's altitude."""
    from splinecas.campaign.evaluate import evaluate_file

    above = ("obstacles:\n  - {id: i1, center_m: [1500, 0, 1300], velocity_mps: [-20, 0, 0], "
             "radius_m: 150")
    straight = _world_file(tmp_path, "straight-above", above + "}\n")
    descends = _world_file(tmp_path, "descends", above + ", manoeuvres: [{start_s: 0, "
                           "duration_s: 25, climb_mps: -12}]}\n")
    row_straight = evaluate_file(str(straight), 0, str(tmp_path), OVERRIDES)
    row_descends = evaluate_file(str(descends), 1, str(tmp_path), OVERRIDES)
    assert row_straight["error"] == "" and row_descends["error"] == ""
    assert row_straight["unequipped_min_distance_m"] == pytest.approx(300.0, abs=1e-6)
    assert not row_straight["unequipped_los"] and not row_straight["equipped_los"]
    # at t = 30 s both are at (900, 0, 1000): the truth is a collision
    assert row_descends["unequipped_min_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert row_descends["unequipped_los"] and row_descends["unequipped_nmac"]
    # told the current state exactly at each replan (every 10 s): the straight prediction of
    # the last replan before the closest approach misses only the end of the descent at 25 s
    assert row_descends["told_error_max_m"] == pytest.approx(0.0, abs=1e-6)
    t_cpa = row_descends["equipped_time_of_min_s"]
    last_replan = 10.0 * math.floor(t_cpa / 10.0)
    expect = 12.0 * (t_cpa - 25.0) if last_replan < 25.0 < t_cpa else 0.0
    assert row_descends["cpa_prediction_error_m"] == pytest.approx(expect, abs=1e-3)


def test_told_errors_against_hand_computed_predictions():
    from types import SimpleNamespace

    from splinecas.campaign.evaluate import told_errors
    from splinecas.obstacles import ObstacleField

    t = np.arange(0.0, 20.0 + 1e-9, 0.5)
    truth = [TruthTrack("a", 100.0, 0.0, np.stack([10.0 * t, 0.5 * t**2, 0 * t], axis=-1))]
    told = []
    replans = []
    for r in (0.0, 10.0):                    # told position 3 m off in x, true velocity
        at_r, v = np.array([10.0 * r + 3.0, 0.5 * r * r, 0.0]), np.array([10.0, r, 0.0])
        told.append(ObstacleField.from_obstacles([SphereObstacle(   # centre given at t = 0
            tuple(at_r - v * r), 100.0, tuple(v), 0.0, "a")]))
        replans.append(SimpleNamespace(t_s=r))
    result = SimpleNamespace(t_s=t, replans=tuple(replans),
                             reported=SimpleNamespace(told=tuple(told)))
    out = told_errors(result, truth, "a", 15.0)
    assert out["told_error_max_m"] == pytest.approx(3.0, abs=1e-9)
    # from the replan at 10 s: predicted y = 50 + 10 * 5 = 100, true 0.5 * 15^2 = 112.5
    assert out["cpa_prediction_error_m"] == pytest.approx(math.hypot(3.0, 12.5), abs=1e-9)
    assert told_errors(SimpleNamespace(t_s=t, replans=()), truth, "a", 15.0) == \
        {"told_error_max_m": None, "cpa_prediction_error_m": None}


def test_traffic_flies_its_reference_without_avoidance_and_reports_are_errors(tmp_path):
    from splinecas.campaign.evaluate import evaluate_file

    traffic = _world_file(tmp_path, "pair", (
        "traffic:\n  - id: uav2\n    aircraft: aerosonde\n"
        "    start: {position_m: [1800, 0, 1000], speed_mps: 30, heading_deg: 180}\n"
        "    reference: {kind: line, start_m: [1800, 0, 1000], heading_deg: 180, "
        "speed_mps: 30}\n    radius_m: 150\n"))
    row = evaluate_file(str(traffic), 0, str(tmp_path), OVERRIDES)
    assert row["error"] == "" and row["traffic"] == 1 and row["n_obstacles"] == 1
    # head-on at 60 m/s closing on the same line: the references meet at t = 30 s
    assert row["unequipped_min_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert row["unequipped_los"] is True
    assert row["equipped_min_distance_m"] > 0.0
    noisy = _world_file(tmp_path, "noisy", (
        "obstacles:\n  - {id: i1, center_m: [1500, 400, 1000], velocity_mps: [-20, 0, 0], "
        "radius_m: 150}\nsurveillance: {update_s: 1.0, position_sigma_m: 50, "
        "altitude_sigma_m: 30, velocity_sigma_mps: 4, latency_s: 0.5, seed: 3}\n"))
    row = evaluate_file(str(noisy), 0, str(tmp_path), OVERRIDES)
    assert row["error"] == "" and row["unequipped_min_distance_m"] == pytest.approx(400.0,
                                                                                   abs=1e-6)
    assert 5.0 < row["told_error_max_m"] < 1000.0          # the track, not the truth


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_condition_encounters_export_to_files_that_reproduce_them(name, tmp_path):
    cfg = condition_config(name)
    for index in range(3):
        enc = campaign_encounter(7, index, cfg)
        path = write_encounter(enc, tmp_path / f"{enc.id}.yaml")
        assert load_scenario(path) == enc.scenario
        data = enc.data
        if cfg.turn_rate_deg_s[1] > 0:
            (seg,) = data["obstacles"][0]["manoeuvres"]
            lo, hi = cfg.turn_rate_deg_s
            assert lo <= abs(seg["turn_rate_deg_s"]) <= hi
            tca = enc.threats[0].tca_s
            assert tca - 40.0 - 1e-9 <= seg["start_s"] <= tca - 5.0 + 1e-9 or seg["start_s"] == 0
            assert seg["start_s"] + seg["duration_s"] == pytest.approx(data["duration_s"])
        if cfg.equipped_traffic:
            assert "traffic" in data and not data["obstacles"]
            assert enc.params()["traffic"] == 1
        if cfg.surveillance != "exact":
            assert data["surveillance"]["position_sigma_m"] in (15.0, 50.0)
            assert isinstance(data["surveillance"]["seed"], int)
        if cfg.has_wind:
            assert np.linalg.norm(data["wind"]["velocity_mps"]) == pytest.approx(8.0, abs=1e-3)


def test_turning_intruder_is_placed_by_its_straight_geometry_then_turns():
    from splinecas.campaign.encounters import _true_centres

    enc = campaign_encounter(7, 0, condition_config("turn6"))
    (seg,) = enc.data["obstacles"][0]["manoeuvres"]
    t = np.arange(0.0, enc.scenario.duration_s, 0.2)
    ((radius, appears, truth),) = _true_centres(enc.scenario, t)
    assert radius == 150.0 and appears == 0.0
    straight = enc.scenario.obstacles[0].center_at(t)
    before = t <= seg["start_s"]
    assert np.allclose(truth[before], straight[before], atol=1e-6)
    assert np.max(np.linalg.norm(truth - straight, axis=1)) > 50.0
    # the turn keeps the speed: a circular arc of radius s / w
    speed = np.linalg.norm(np.diff(truth[~before], axis=0), axis=1) / 0.2
    assert np.allclose(speed, enc.threats[0].speed_mps, rtol=1e-3)


def _doc_blocks() -> list[str]:
    text = (Path(__file__).resolve().parents[1] / "docs" / "campaigns.md").read_text()
    section = text.split("### Converting encounters from elsewhere", 1)[1].split("\n## ", 1)[0]
    return [block.split("```", 1)[0] for block in section.split("```python\n")[1:]]


def test_the_documented_conversions_write_valid_scenario_files(tmp_path, monkeypatch):
    adsb, lincoln = _doc_blocks()
    monkeypatch.chdir(tmp_path)
    # OpenSky-like state vectors: one aircraft flying north through the origin at 25 m/s,
    # one with a single report (skipped), a row without position, a duplicated time
    lat0, lon0 = 47.26, 11.35
    metres_per_deg = 111_200.0
    rows = ["time,icao24,lat,lon,geoaltitude"]
    for k in range(61):
        y = -750.0 + 25.0 * k
        rows.append(f"{1_700_000_000 + k},abc123,{lat0 + y / metres_per_deg:.7f},{lon0},1000")
    rows.append(f"{1_700_000_030},abc123,{lat0:.7f},{lon0},1000")       # duplicate time
    rows.append(f"{1_700_000_005},def456,{lat0},{lon0 + 0.02},900")
    rows.append(f"{1_700_000_006},def456,,,")
    (tmp_path / "states.csv").write_text("\n".join(rows) + "\n")
    exec(compile(adsb, "campaigns.md (ADS-B)", "exec"), {})
    written = sorted(p.name for p in (tmp_path / "my-encounters").glob("*.yaml"))
    assert written == ["adsb-abc123.yaml"]
    scenario = load_scenario(tmp_path / "my-encounters" / "adsb-abc123.yaml")
    assert scenario.duration_s == pytest.approx(60.0)
    assert scenario.surveillance is not None
    # the ownship meets the recorded aircraft where it was half-way through its record
    motion = scenario.obstacle_motions()[0]
    meet = np.asarray(motion.position_at(np.array([30.0])))[0]
    own = scenario.reference.sample(np.array([30.0]))[0][0]
    assert np.linalg.norm(own - meet) < 1.0
    assert np.linalg.norm(meet[:2]) < 5.0 and meet[2] == pytest.approx(1000.0, abs=1.0)
    namespace: dict = {}
    exec(compile(lincoln, "campaigns.md (encounter model)", "exec"), namespace)
    sample = {"duration_s": 80.0,
              "own": {"x_ft": 0.0, "y_ft": 0.0, "alt_ft": 3280.84, "speed_kt": 58.3,
                      "heading_deg": 0.0, "vrate_fpm": 0.0},
              "intruder": {"x_ft": 9000.0, "y_ft": 500.0, "alt_ft": 3400.0, "speed_kt": 50.0,
                           "heading_deg": 180.0, "vrate_fpm": 0.0,
                           "controls": {"t_s": [0.0, 20.0, 40.0],
                                        "turn_rate_deg_s": [0.0, 3.0, 0.0],
                                        "accel_kt_s": [0.0, 0.0, -0.5],
                                        "vrate_fpm": [0.0, -300.0, 0.0]}}}
    data = namespace["lincoln_sample_to_scenario"](sample, "ll-0001")
    scenario = parse_scenario(data, "ll-0001")
    assert [s["start_s"] for s in data["obstacles"][0]["manoeuvres"]] == [20.0, 40.0]
    # the intruder turns through 60 deg between 20 and 40 s, then flies straight
    motion = scenario.obstacle_motions()[0]
    v = np.asarray(motion.velocity_at(np.array([10.0, 50.0])))
    turned = math.degrees(math.atan2(v[1, 1], v[1, 0]) - math.atan2(v[0, 1], v[0, 0])) % 360
    assert turned == pytest.approx(60.0, abs=1e-6)


def test_explain_prints_told_vs_true_replan_by_replan(encounter_set, tmp_path, capsys):
    args = _parse(["--scenarios", str(encounter_set), "--out", str(tmp_path / "x"),
                   "--explain", "0", "--max-iterations", "5"])
    assert cli_run(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("collision: closest approach to intruder1 with avoidance")
    assert "without 0.0 m at 30.0 s (LoS)" in lines[0]
    replans = [line for line in lines[3:] if line.strip()]
    # (the 5-iteration plan at 30 s is unsafe by its limits alone: not replanned before 40 s)
    assert [float(line.split()[0]) for line in replans] == [0.0, 10.0, 20.0, 30.0, 40.0]
    # exact knowledge of a straight intruder: told = true, and every prediction is right
    assert all("(0 m)" in line for line in replans)
    assert cli_run(_parse(["--scenarios", str(encounter_set), "--out", str(tmp_path / "x"),
                           "--explain", "9"])) == 2
    assert "explain: expected an index in 0..3" in capsys.readouterr().err


def test_overtaking_in_a_headwind_redraws_the_wind_instead_of_failing():
    cfg = EncounterConfig(wind_speed_mps=(8.0, 8.0), family_weights={"overtaking": 1.0})
    for index in range(40):
        enc = campaign_encounter(10, index, cfg)
        ground = enc.data["reference"]["speed_mps"]
        threat = enc.threats[0]
        h = math.radians(threat.heading_deg)
        closing = math.hypot(threat.speed_mps * math.cos(h) - ground,
                             threat.speed_mps * math.sin(h))
        assert closing >= cfg.min_closing_mps - 1e-9
        assert threat.speed_mps < ground


def test_a_set_s_recorded_tracks_are_part_of_what_a_resume_compares(encounter_set, tmp_path):
    from splinecas.campaign.runner import _manifest_differences

    folder = tmp_path / "set"
    (folder / "tracks").mkdir(parents=True)
    for name in SET:
        (folder / name).write_text((encounter_set / name).read_text())
    track = folder / "tracks" / "t.csv"
    track.write_text("t_s,x_m,y_m,z_m\n0,0,0,1000\n10,100,0,1000\n")
    (folder / ".DS_Store").write_text("hidden")
    first = ScenarioSetSpec(str(folder)).manifest()
    assert [e["name"] for e in first["support_files"]] == ["tracks/t.csv"]
    assert _manifest_differences(first, ScenarioSetSpec(str(folder)).manifest()) == []
    track.write_text("t_s,x_m,y_m,z_m\n0,0,0,1000\n10,200,0,1000\n")
    (diff,) = _manifest_differences(first, ScenarioSetSpec(str(folder)).manifest())
    assert diff.startswith("other files in the folder (tracks): 1 added, removed or edited")
    # a manifest from before the tracks were recorded is not refused for lacking them
    older = {k: v for k, v in first.items() if k != "support_files"}
    assert _manifest_differences(older, ScenarioSetSpec(str(folder)).manifest()) == []
