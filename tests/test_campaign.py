"""Encounter campaigns: generator geometry, metrics, statistics, runner, resume and Dask.

Oracles: the sampled geometry is checked by brute force on a fine time grid; NMAC by dense
sampling; intervals against SciPy (``binomtest(...).proportion_ci``, ``relative_risk``);
campaigns against each other (same seed, serial vs processes vs a real Dask cluster,
interrupted + resumed vs uninterrupted). Campaigns here are tiny and short (a fast encounter
configuration and a 5-iteration solver budget).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import scipy.stats
from scipy.stats.contingency import relative_risk

from splinecas.campaign import (
    FAMILIES,
    TIMING_COLUMNS,
    CampaignError,
    CampaignSpec,
    EncounterConfig,
    campaign_encounter,
    clopper_pearson,
    evaluate_index,
    generate_encounter,
    generate_encounters,
    read_rows,
    risk_ratio,
    run_campaign,
    summarize_rows,
    wilson,
    write_encounter,
)
from splinecas.campaign.cli import add_parser
from splinecas.campaign.cli import run as cli_run
from splinecas.campaign.evaluate import ROW_COLUMNS, nmac_occurs, separation_metrics
from splinecas.campaign.runner import _require
from splinecas.campaign.stats import katz_interval
from splinecas.obstacles import SphereObstacle
from splinecas.scenario import PlannerSettings, load_scenario, scenario_to_dict

# Encounters that reach their closest approach within ~28 s: horizon 30 s, a miss inside the
# zone (so the unequipped aircraft loses separation), a solver budget of 5 iterations.
FAST = EncounterConfig(tca_s=(22.0, 26.0), warning_s=18.0, post_tca_s=2.0,
                       horizontal_miss_m=(0.0, 120.0), popup_ahead_s=(19.0, 21.0),
                       planner=PlannerSettings(horizon_s=30.0))
OVERRIDES = (("max_iterations", 5),)
N = 6


def _spec(n: int = N, seed: int = 11) -> CampaignSpec:
    return CampaignSpec(n, seed, FAST, OVERRIDES)


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def _strip_summary(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "timing"}


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory: pytest.TempPathFactory):
    """An uninterrupted campaign on two local worker processes."""
    out = tmp_path_factory.mktemp("reference")
    result = run_campaign(out, _spec(), workers=2, plots=True)
    return out, result


# --------------------------------------------------------------------------------------------
# generator

def test_same_seed_same_encounters_and_independent_of_size():
    a = [scenario_to_dict(e.scenario) for e in generate_encounters(5, 12)]
    b = [scenario_to_dict(e.scenario) for e in generate_encounters(5, 12)]
    assert a == b
    first = [scenario_to_dict(e.scenario) for e in generate_encounters(5, 4)]
    assert first == a[:4]
    assert scenario_to_dict(campaign_encounter(5, 7).scenario) == a[7]
    other = [scenario_to_dict(e.scenario) for e in generate_encounters(6, 12)]
    assert all(x != y for x, y in zip(a, other, strict=True))
    assert [e.id for e in generate_encounters(5, 3, start=122)] == \
        ["enc-000122", "enc-000123", "enc-000124"]


def test_generator_passed_in_is_reproducible():
    one = generate_encounter(np.random.default_rng(42), 3)
    two = generate_encounter(np.random.default_rng(42), 3)
    assert scenario_to_dict(one.scenario) == scenario_to_dict(two.scenario)
    assert one.id == "enc-000003" and one.scenario.name == "enc-000003"
    with pytest.raises(ValueError, match=r"^rng: "):
        generate_encounter(42, 0)       # type: ignore[arg-type]


def _brute_force_cpa(scenario, ob, t_lo: float, t_hi: float):
    t = np.arange(t_lo, t_hi, 0.001)
    own = scenario.reference.sample(t)[0]
    rel = ob.center_at(t) - own
    h = np.hypot(rel[:, 0], rel[:, 1])
    k = int(np.argmin(h))
    return t[k], h[k], rel[k]


def test_geometry_matches_brute_force_closest_approach():
    cfg = EncounterConfig()
    seen = Counter()
    for enc in generate_encounters(2, 90, cfg):
        seen[enc.family] += 1
        s = enc.scenario
        assert s.ownship.position_m == s.reference.start_m
        for th, ob in zip(enc.threats, s.obstacles, strict=True):
            assert th.id == ob.id and ob.radius_m == cfg.radius_m
            t_cpa, h_cpa, rel = _brute_force_cpa(s, ob, th.tca_s - 2.0, th.tca_s + 2.0)
            assert t_cpa == pytest.approx(th.tca_s, abs=2e-3)
            assert h_cpa == pytest.approx(th.horizontal_miss_m, abs=1e-3)
            assert rel[2] == pytest.approx(th.vertical_miss_m, abs=0.02)
            if th.horizontal_miss_m > 1.0 and abs(rel[1]) > 1.0:
                assert np.sign(rel[1]) == th.side
            lo, hi = cfg.horizontal_miss_m
            assert lo <= th.horizontal_miss_m <= hi
            assert cfg.vertical_miss_m[0] <= abs(th.vertical_miss_m) <= cfg.vertical_miss_m[1]
            assert cfg.tca_s[0] <= th.tca_s <= cfg.tca_s[1]
            # warning: the unequipped track is outside the zone for warning_s after it is known
            t = np.arange(ob.appears_s, ob.appears_s + cfg.warning_s, 0.01)
            gap = np.linalg.norm(s.reference.sample(t)[0] - ob.center_at(t), axis=1)
            assert gap.min() > ob.radius_m
            _check_family(th, ob, cfg)
        assert s.duration_s == math.ceil(max(th.tca_s for th in enc.threats) + cfg.post_tca_s)
        if enc.family == "multi":
            assert cfg.multi_intruders[0] <= len(enc.threats) <= cfg.multi_intruders[1]
            assert [th.tca_s for th in enc.threats] == sorted(th.tca_s for th in enc.threats)
        else:
            assert len(enc.threats) == 1 and enc.threats[0].family == enc.family
    assert set(seen) == set(FAMILIES)


def _check_family(th, ob, cfg: EncounterConfig) -> None:
    v = np.asarray(ob.velocity_mps)
    if th.family == "popup_static":
        assert not ob.is_moving
        ahead = th.tca_s - ob.appears_s
        assert cfg.popup_ahead_s[0] - 1e-6 <= ahead <= cfg.popup_ahead_s[1] + 1e-6
        return
    speed = math.hypot(v[0], v[1])
    heading = math.degrees(math.atan2(v[1], v[0]))
    assert speed == pytest.approx(th.speed_mps, abs=1e-9)
    assert cfg.intruder_speed_mps[0] <= speed <= cfg.intruder_speed_mps[1]
    assert v[2] == th.vertical_rate_mps
    if th.family == "head_on":
        assert abs(abs(heading) - 180.0) <= cfg.head_on_deviation_deg + 1e-6
    elif th.family == "overtaking":
        assert abs(heading) <= cfg.overtaking_deviation_deg + 1e-6
        assert speed <= cfg.ownship_speed_mps - cfg.min_closing_mps
    elif th.family == "crossing":
        lo, hi = cfg.crossing_angle_deg
        assert lo - 1e-6 <= abs(heading) <= hi + 1e-6
    elif th.family == "converging_vertical":
        assert cfg.vertical_rate_mps[0] <= abs(v[2]) <= cfg.vertical_rate_mps[1]


def test_family_weights_are_respected():
    only = EncounterConfig(family_weights={"head_on": 1.0})
    assert {e.family for e in generate_encounters(0, 20, only)} == {"head_on"}
    counts = Counter(e.family for e in generate_encounters(1, 700))
    weights = EncounterConfig().weights
    total = sum(weights.values())
    expected = [700 * weights[f] / total for f in FAMILIES]
    chi2 = scipy.stats.chisquare([counts[f] for f in FAMILIES], expected)
    assert chi2.pvalue > 1e-3
    with pytest.raises(ValueError, match=r"^family_weights: "):
        EncounterConfig(family_weights={"loop": 1.0})
    with pytest.raises(ValueError, match=r"^tca_s: "):
        EncounterConfig(tca_s=(50.0, 40.0))


def test_feasibility_flag():
    # Head-on, no miss, closest approach 6 s away: a turn at 30 deg bank moves the aircraft
    # about 0.5 * 5.7 * 6^2 = 100 m sideways, less than the 150 m zone: infeasible.
    late = EncounterConfig(tca_s=(6.0, 6.0), warning_s=0.0, horizontal_miss_m=(0.0, 0.0),
                           vertical_miss_m=(0.0, 0.0), family_weights={"head_on": 1.0},
                           reaction_s=0.0)
    assert not any(e.feasible for e in generate_encounters(0, 5, late))
    early = EncounterConfig(tca_s=(60.0, 60.0), horizontal_miss_m=(0.0, 0.0),
                            family_weights={"head_on": 1.0})
    for enc in generate_encounters(0, 5, early):
        assert enc.feasible and enc.escape not in ("", "straight")
    # "straight" exactly when the reference track itself stays clear (independent measure)
    for enc in generate_encounters(3, 40):
        s = enc.scenario
        t = np.arange(0.0, s.duration_s + 0.1, 0.2)
        clear = not separation_metrics(t, s.reference.sample(t)[0], s.obstacles)["los"]
        assert (enc.escape == "straight") == clear


def test_written_encounter_reruns_with_splinecas_run(tmp_path):
    from splinecas.cli import main

    enc = campaign_encounter(1, 4, EncounterConfig(max_duration_s=8.0))
    path = write_encounter(enc, tmp_path / "enc.yaml")
    again = load_scenario(path)
    assert again == enc.scenario
    assert scenario_to_dict(again) == scenario_to_dict(enc.scenario)
    assert main(["run", str(path), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["scenario"] == "enc-000004"
    assert [o["id"] for o in metrics["obstacles"]] == [ob.id for ob in enc.scenario.obstacles]


# --------------------------------------------------------------------------------------------
# metrics

def test_nmac_exact_per_step_against_dense_sampling():
    t = np.array([0.0, 1.0])
    # Crosses the cylinder between two samples that are both outside it.
    assert nmac_occurs(t, np.array([[-200.0, 0.0, 0.0], [200.0, 0.0, 0.0]]))
    assert not nmac_occurs(t, np.array([[-200.0, 153.0, 0.0], [200.0, 153.0, 0.0]]))
    assert not nmac_occurs(t, np.array([[-200.0, 0.0, 31.0], [200.0, 0.0, 31.0]]))
    assert nmac_occurs(t, np.array([[0.0, 100.0, -80.0], [0.0, 100.0, 80.0]]))
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        rel = rng.uniform([-400, -400, -80], [400, 400, 80], size=(2, 3))
        s = np.linspace(0.0, 1.0, 20001)[:, None]
        dense = rel[0] + s * (rel[1] - rel[0])
        h = np.hypot(dense[:, 0], dense[:, 1])
        margin = np.minimum(152.4 - h, 30.48 - np.abs(dense[:, 2]))
        if abs(margin.max()) < 0.05:          # grazing: dense sampling cannot decide
            continue
        checked += 1
        assert nmac_occurs(t, rel) == bool(margin.max() > 0)
    assert checked > 300


def test_separation_metrics_closed_form():
    t = np.arange(0.0, 100.1, 0.5)
    track = np.column_stack([30.0 * t, np.zeros_like(t), np.full_like(t, 1000.0)])
    ob = SphereObstacle((1500.0, 80.0, 1020.0), 150.0, id="s")
    m = separation_metrics(t, track, [ob])
    assert m["min_distance_m"] == pytest.approx(math.hypot(80.0, 20.0))
    assert m["cpa_horizontal_m"] == pytest.approx(80.0)
    assert m["cpa_vertical_m"] == pytest.approx(20.0)
    assert m["time_of_min_s"] == pytest.approx(50.0)
    assert m["los"] and m["nmac"]
    # appearing after the aircraft has passed: never met closer than at appears_s
    late = SphereObstacle((1500.0, 80.0, 1020.0), 150.0, appears_s=60.0, id="late")
    m = separation_metrics(t, track, [late])
    assert m["time_of_min_s"] == pytest.approx(60.0)
    assert not m["los"] and not m["nmac"]


def test_evaluate_row_unequipped_is_the_reference_and_errors_are_rows():
    row = evaluate_index(11, 0, FAST, OVERRIDES)
    enc = campaign_encounter(11, 0, FAST)
    s = enc.scenario
    t = np.arange(0.0, s.duration_s + 1e-9, s.planner.step_s)
    expect = separation_metrics(t, s.reference.sample(t)[0], s.obstacles)
    assert row["unequipped_min_distance_m"] == pytest.approx(expect["min_distance_m"], abs=1e-4)
    assert row["unequipped_los"] == expect["los"] and row["error"] == ""
    assert row["index"] == 0 and row["id"] == "enc-000000" and row["seed"] == 11
    # the path columns: the extra path is the extra distance plus the final lag (flown along a
    # line reference here), and the schedule never slipped (no schedule_slip_m)
    assert row["extra_path_m"] == pytest.approx(
        row["extra_distance_m"] + row["final_along_track_lag_m"], abs=1e-3)
    assert row["final_schedule_delay_s"] == 0.0
    bad = evaluate_index(11, 1, FAST, (("max_iterations", -1),))
    assert bad["error"].startswith("ValueError: max_iterations")
    assert bad["index"] == 1 and bad["family"] == campaign_encounter(11, 1, FAST).family
    assert bad["equipped_los"] is None


def test_replans_that_raised_are_counted_in_the_row_and_the_summary(monkeypatch):
    """A replan that raises keeps the plan being flown (the loop never stops); the row counts
    it, the summary adds it up and the terminal summary says so."""
    from splinecas.campaign.cli import format_summary
    from splinecas.planner import Planner

    clean = evaluate_index(11, 0, FAST, OVERRIDES)
    assert clean["replan_errors"] == 0
    real_plan, calls = Planner.plan, []

    def plan_then_raise(self, *args, **kwargs):
        calls.append(1)
        if len(calls) > 1:  # the initial plan works, every later replan raises
            raise FloatingPointError("injected")
        return real_plan(self, *args, **kwargs)

    monkeypatch.setattr(Planner, "plan", plan_then_raise)
    row = evaluate_index(11, 0, FAST, OVERRIDES)
    assert row["error"] == "" and row["replans"] >= 2
    assert row["replan_errors"] == row["replans"] - 1
    summary = summarize_rows([row, {**clean, "index": 1}])
    assert summary["replans"]["errors"] == row["replan_errors"]
    assert summary["replans"]["encounters_with_errors"] == 1
    text = format_summary(summary, Path("out"))
    assert f"planner errors: {row['replan_errors']} replans in 1 encounter raised" in text
    assert "planner errors" not in format_summary(summarize_rows([clean]), Path("out"))


# --------------------------------------------------------------------------------------------
# statistics

@pytest.mark.parametrize(("k", "n"), [(0, 10), (5, 10), (10, 10), (3, 1000), (1, 7)])
def test_proportion_intervals_match_scipy(k, n):
    exact = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="exact")
    assert clopper_pearson(k, n) == pytest.approx((exact.low, exact.high), rel=1e-9, abs=1e-12)
    score = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert wilson(k, n) == pytest.approx((score.low, score.high), rel=1e-9, abs=1e-12)


def test_katz_matches_scipy_relative_risk():
    ratio, lo, hi, corrected = katz_interval(5, 100, 20, 120)
    ref = relative_risk(5, 100, 20, 120)
    ci = ref.confidence_interval(0.95)
    assert not corrected
    assert (ratio, lo, hi) == pytest.approx((ref.relative_risk, ci.low, ci.high), rel=1e-9)
    ratio, lo, hi, corrected = katz_interval(0, 100, 20, 100)
    assert corrected and ratio == pytest.approx((0.5 / 101) / (20.5 / 101)) and lo > 0


def test_risk_ratio_bonferroni_interval_and_zero_counts():
    rr = risk_ratio(3, 40, 1000)
    eq = scipy.stats.binomtest(3, 1000).proportion_ci(0.975, method="exact")
    un = scipy.stats.binomtest(40, 1000).proportion_ci(0.975, method="exact")
    assert rr["value"] == pytest.approx(3 / 40)
    assert rr["ci95"] == pytest.approx([eq.low / un.high, eq.high / un.low], rel=1e-9)
    zero = risk_ratio(0, 40, 1000)
    assert zero["value"] == 0.0 and zero["ci95"][0] == 0.0
    assert 0.0 < zero["ci95"][1] < 1.0 and math.isfinite(zero["ci95"][1])
    assert risk_ratio(0, 0, 1000)["value"] is None and risk_ratio(0, 0, 1000)["ci95"] is None


def test_risk_ratio_interval_covers_with_paired_data():
    # Equipped events happen only in encounters where the unequipped one had an event: a
    # strongly dependent pair. True ratio 0.1; the interval must cover it >= 95 % of the time.
    rng = np.random.default_rng(3)
    covered = 0
    trials = 300
    for _ in range(trials):
        un = rng.random(400) < 0.2
        eq = un & (rng.random(400) < 0.1)
        ci = risk_ratio(int(eq.sum()), int(un.sum()), 400)["ci95"]
        covered += ci[0] <= 0.1 <= ci[1]
    assert covered / trials >= 0.95


def _row(index: int, **values) -> dict:
    base = {"index": index, "family": "crossing", "error": "", "feasible": True,
            "equipped_los": False, "unequipped_los": False, "equipped_nmac": False,
            "unequipped_nmac": False, "replans": 3, "fallbacks": 0, "unsafe_replans": 0,
            "limits_exceeded": "", "max_cross_track_m": 10.0, "final_cross_track_m": 1.0,
            "extra_distance_m": 2.0}
    for side in ("equipped", "unequipped"):
        for key in ("min_distance_m", "min_clearance_m", "cpa_horizontal_m", "cpa_vertical_m"):
            base[f"{side}_{key}"] = 300.0
    base.update(values)
    return base


def test_summary_counts_and_order_independence():
    rows = [_row(0, unequipped_los=True), _row(1, unequipped_los=True, equipped_los=True),
            _row(2, equipped_los=True), _row(3, unequipped_los=True, feasible=False,
                                              equipped_los=True),
            _row(4, error="RuntimeError: boom"), _row(5, unequipped_nmac=True)]
    s = summarize_rows(rows)
    assert s["encounters"] == 6 and s["evaluated"] == 5 and s["errors"]["indices"] == [4]
    assert s["equipped"]["los"]["count"] == 3 and s["unequipped"]["los"]["count"] == 3
    assert s["risk_ratio_los"]["value"] == 1.0
    assert s["unequipped"]["nmac"]["count"] == 1 and s["equipped"]["nmac"]["count"] == 0
    res = s["resolution"]
    assert res["unequipped_los_feasible"] == 2 and res["unresolved_indices"] == [1]
    assert res["induced_indices"] == [2] and not res["holds"]
    assert s["feasibility"]["infeasible_indices"] == [3]
    assert summarize_rows(rows[::-1]) == s
    assert json.loads(json.dumps(s)) == s
    # a user's set: no escape check, so conflicts of unknown feasibility; lost ones mean the
    # resolution cannot be said to hold (it said true)
    unknown = [_row(0, unequipped_los=True, equipped_los=True, feasible=None),
               _row(1, unequipped_los=True, feasible=None)]
    res = summarize_rows(unknown)["resolution"]
    assert res["holds"] is None and res["equipped_los_among_unknown"] == 1
    assert summarize_rows([_row(0, unequipped_los=True, feasible=None)])["resolution"][
        "holds"] is True


# --------------------------------------------------------------------------------------------
# campaigns

def test_campaign_outputs(reference_run):
    out, result = reference_run
    assert result.complete and result.rows_added == N
    s = result.summary
    for key in ("encounters", "equipped", "unequipped", "risk_ratio_los", "risk_ratio_nmac",
                "timing"):
        assert key in s
    assert s["encounters"] == N
    assert set(s["equipped"]["los"]) >= {"count", "rate", "ci95"}
    assert s["unequipped"]["los"]["count"] >= 3          # the fast encounters miss inside
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == s
    rows = read_rows(out)
    assert [r["index"] for r in rows] == list(range(N))
    assert pq.read_table(out / "encounters.parquet").to_pylist() == rows
    for name in ("closest-approach.png", "miss-distance.png", "paired.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["n"] == N and manifest["seed"] == 11 and manifest["generator_version"] == 1
    assert {f.name for f in (out / "failures").glob("*.yaml")} == \
        {f"{r['id']}.yaml" for r in rows if r["equipped_los"] or r["error"]}


def test_same_seed_same_rows_and_summary(reference_run, tmp_path):
    out, result = reference_run
    serial = run_campaign(tmp_path / "serial", _spec(), workers=0, plots=False)
    assert _strip(read_rows(tmp_path / "serial")) == _strip(read_rows(out))
    assert _strip_summary(serial.summary) == _strip_summary(result.summary)
    other = run_campaign(tmp_path / "other", _spec(seed=12), workers=0, plots=False)
    assert _strip_summary(other.summary) != _strip_summary(result.summary)


def _part_indices(out: Path) -> list[int]:
    out_rows = []
    for part in sorted((out / "rows").glob("part-*.parquet")):
        out_rows += pq.read_table(part, columns=["index"]).column("index").to_pylist()
    return out_rows


def test_stopped_campaign_resumes_without_repeats(reference_run, tmp_path):
    out = tmp_path / "c"
    first = run_campaign(out, _spec(), workers=2, stop_after=2, plots=False)
    assert not first.complete and first.rows_added == 2 and first.summary is None
    assert len(_part_indices(out)) == 2
    with pytest.raises(CampaignError, match="already holds a campaign"):
        run_campaign(out, _spec(), workers=0)
    with pytest.raises(CampaignError, match="seed"):
        run_campaign(out, _spec(seed=99), workers=0, resume=True)
    with pytest.raises(CampaignError, match=r"config\.radius_m"):
        run_campaign(out, CampaignSpec(N, 11, replace(FAST, radius_m=100.0), OVERRIDES),
                     workers=0, resume=True)
    (out / ".lock").write_text(str(os.getpid()))            # a live process holds it
    with pytest.raises(CampaignError, match="being written by another campaign process"):
        run_campaign(out, _spec(), workers=0, resume=True)
    (out / ".lock").unlink()
    second = run_campaign(out, _spec(), workers=0, resume=True, plots=False)
    assert second.complete and second.rows_before == 2 and second.rows_added == N - 2
    indices = _part_indices(out)
    assert sorted(indices) == list(range(N))                   # each exactly once
    assert _strip(read_rows(out)) == _strip(read_rows(reference_run[0]))
    assert _strip_summary(second.summary) == _strip_summary(reference_run[1].summary)


def test_killed_campaign_resumes_exactly(reference_run, tmp_path):
    """SIGKILL the whole command (parent and worker) mid-run, then --resume."""
    out = tmp_path / "killed"
    config = tmp_path / "fast.json"
    config.write_text(json.dumps(FAST.to_dict()))
    n = 2 * N
    cmd = [sys.executable, "-m", "splinecas.campaign.cli", "--n", str(n), "--seed", "11",
           "--out", str(out), "--workers", "1", "--config", str(config), "--max-iterations",
           "5", "--flush-s", "0.05", "--quiet", "--no-plots"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "rows").is_dir() and len(_part_indices(out)) >= 1:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        if proc.stderr:
            proc.stderr.close()
    saved = _part_indices(out)
    assert 1 <= len(saved) < n and len(set(saved)) == len(saved)
    assert (out / ".lock").is_file()                        # stale: its process is gone
    # on --resume the command line takes n, seed and the settings from the manifest
    args = _parse(["--out", str(out), "--resume", "--workers", "0", "--quiet", "--no-plots"])
    assert cli_run(args) == 0
    assert sorted(_part_indices(out)) == list(range(n))            # each exactly once
    rows = _strip(read_rows(out))
    assert rows[:N] == _strip(read_rows(reference_run[0]))        # index i does not depend on n
    assert rows[-1] == _strip([evaluate_index(11, n - 1, FAST, OVERRIDES)])[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["encounters"] == n and summary["campaign"]["n"] == n


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["campaign", *argv])


def test_campaign_on_a_local_dask_cluster(reference_run, tmp_path):
    """A real scheduler and worker, started here on loopback, give the local run's results."""
    scheduler_file = tmp_path / "scheduler.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
             "--port", "0", "--no-dashboard", "--scheduler-file", str(scheduler_file)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60.0
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert scheduler_file.is_file(), "the scheduler did not start"
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
             str(scheduler_file), "--host", "127.0.0.1", "--nworkers", "2", "--nthreads", "1",
             "--no-dashboard", "--local-directory", str(tmp_path / "dask-worker")],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(scheduler_file=str(scheduler_file), timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            address = client.scheduler.address
        assert address.startswith("tcp://127.0.0.1:")
        out = tmp_path / "dask"
        result = run_campaign(out, _spec(), scheduler=address, plots=False)
        assert result.complete
        assert _strip(read_rows(out)) == _strip(read_rows(reference_run[0]))
        assert _strip_summary(result.summary) == _strip_summary(reference_run[1].summary)
        assert result.summary["timing"]["last_session"]["executor"] == "dask"
        assert result.summary["timing"]["last_session"]["workers"] == 2
        # the scheduler file works as the address too (and resuming a complete campaign
        # runs nothing)
        again = run_campaign(out, _spec(), scheduler=str(scheduler_file), resume=True,
                             plots=False)
        assert again.complete and again.rows_added == 0
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=30)


def test_command_line_errors_and_export(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli_run(_parse(["--out", str(out), "--seed", "4", "--export", "3", "17"])) == 0
    written = sorted(p.name for p in (out / "encounters").glob("*.yaml"))
    assert written == ["enc-000003.yaml", "enc-000017.yaml"]
    assert load_scenario(out / "encounters" / "enc-000017.yaml") == \
        campaign_encounter(4, 17).scenario
    capsys.readouterr()
    run_dir = tmp_path / "r"
    config = tmp_path / "fast.yaml"
    config.write_text("tca_s: [22, 26]\nwarning_s: 18\npost_tca_s: 2\n"
                      "popup_ahead_s: [19, 21]\nplanner: {horizon_s: 30}\n")
    base = ["--out", str(run_dir), "--n", "2", "--seed", "5", "--config", str(config),
            "--max-iterations", "5", "--workers", "0", "--quiet", "--no-plots"]
    assert cli_run(_parse([*base, "--stop-after", "1"])) == 0
    assert "continue with --resume" in capsys.readouterr().out
    assert cli_run(_parse(base)) == 2                     # not resuming: refused
    err = capsys.readouterr().err
    assert err.startswith("splinecas: error: out: ") and err.count("\n") == 1
    assert cli_run(_parse([*base, "--resume", "--radius-m", "90"])) == 2
    assert "config.radius_m: 150.0 in DIR, 90.0 asked" in capsys.readouterr().err
    assert cli_run(_parse([*base, "--resume"])) == 0
    text = capsys.readouterr().out
    assert "2 encounters" in text and "risk ratio LoS" in text
    assert cli_run(_parse(["--out", str(tmp_path / "x"), "--families", "loops=1"])) == 2
    assert capsys.readouterr().err.startswith("splinecas: error: family_weights: ")


def test_missing_optional_package_is_one_clear_error():
    with pytest.raises(CampaignError, match=r"pip install 'splinecas\[campaign\]'"):
        _require("pyarrow_not_installed_here", "writing campaign rows")


def test_read_rows_keeps_the_first_of_each_index_by_part_and_row(tmp_path):
    import pyarrow as pa

    from splinecas.campaign.evaluate import error_row
    from splinecas.campaign.runner import arrow_schema

    (tmp_path / "rows").mkdir()
    assert read_rows(tmp_path) == []

    def part(name, rows):
        table = pa.Table.from_pylist([error_row(i, "x", wall_s=w) for i, w in rows],
                                     schema=arrow_schema())
        pq.write_table(table, tmp_path / "rows" / name)

    # parts are read in name order; within a part, in row order
    part("part-b-00000.parquet", [(1, 2.0), (2, 2.0)])
    part("part-a-00000.parquet", [(3, 1.0), (1, 1.0), (3, 9.0)])
    part("part-a-00001.parquet", [(0, 1.0), (2, 1.0)])
    rows = read_rows(tmp_path)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert [r["wall_s"] for r in rows] == [1.0, 1.0, 1.0, 1.0]
    assert list(rows[0]) == [name for name, _ in ROW_COLUMNS]


def test_a_local_worker_loads_the_kernels_and_freezes_its_heap():
    code = ("import gc, signal\n"
            "from splinecas import kernels\n"
            "from splinecas.campaign.runner import _worker_init\n"
            "_worker_init()\n"
            "print(gc.get_freeze_count() > 100000, sorted(kernels._loaded),\n"
            "      signal.getsignal(signal.SIGINT) is signal.SIG_IGN, gc.isenabled())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["True", "['planner',", "'tracking']", "True", "True"]


@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_ends_when_its_parent_is_killed(tmp_path):
    import signal
    import subprocess
    import time

    pid_file = tmp_path / "worker.pid"
    # the parent starts a worker that asks to die with it, then waits to be killed
    code = (
        "import multiprocessing as mp, sys, time\n"
        "from splinecas.campaign.runner import die_with_parent\n"
        "def work(path):\n"
        "    die_with_parent()\n"
        "    open(path, 'w').write(str(__import__('os').getpid()))\n"
        "    time.sleep(60)\n"
        "if __name__ == '__main__':\n"
        "    mp.get_context('spawn').Process(target=work, args=(sys.argv[1],)).start()\n"
        "    time.sleep(60)\n")
    script = tmp_path / "parent.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script), str(pid_file)])
    try:
        for _ in range(300):
            if pid_file.exists() and pid_file.read_text():
                break
            time.sleep(0.1)
        worker = int(pid_file.read_text())
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        for _ in range(100):
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            os.kill(worker, signal.SIGKILL)
            pytest.fail("the worker outlived its killed parent")
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_config_file_is_read_by_the_scenario_files_yaml_rules(tmp_path):
    from splinecas.campaign.cli import _read_config

    path = tmp_path / "c.yaml"
    path.write_text("radius_m: 0150\nmax_duration_s: 1e3\n", encoding="utf-8")
    assert _read_config(str(path)) == {"radius_m": 150, "max_duration_s": 1000.0}
    path.write_text("radius_m: 150\nradius_m: 200\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"^config: .*radius_m: expected each key at most once"):
        _read_config(str(path))


def test_geodetic_to_local_checks_its_origin():
    from splinecas.campaign.convert import geodetic_to_local

    for origin in ((95.0, 0.0, 0.0), (math.nan, 0.0, 0.0)):
        with pytest.raises(ValueError, match=r"^origin: expected finite"):
            geodetic_to_local([1.0], [1.0], [0.0], origin)


def test_a_config_with_a_wrong_shape_is_one_error():
    from splinecas.campaign.encounters import EncounterConfig

    with pytest.raises(ValueError, match=r"^config: tca_s: expected a range \[low, high\]"):
        EncounterConfig.from_dict({"tca_s": 40})
    with pytest.raises(ValueError, match=r"^config: planner: unknown keys bogus"):
        EncounterConfig.from_dict({"planner": {"bogus": 1}})
