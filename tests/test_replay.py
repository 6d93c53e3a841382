"""The replay's data and page, without a browser: what is recorded, read back and embedded."""

from __future__ import annotations

import base64
import dataclasses
import gzip
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
from test_plotting import synthetic_result

from splinecas.metrics import write_trajectory_csv
from splinecas.replay import (
    MAX_FRAMES,
    REPLAY_RECORD,
    ReplayData,
    load_replay,
    obstacle_truth,
    replay_html,
    replay_record,
    write_replay_html,
    write_replay_record,
)
from splinecas.simulation import SimulationResult


def fake_plans(result, every_s=10.0, horizon_s=100.0, step_s=0.2):
    """Plans that are straight lines from the aircraft, each 40 m higher than the last."""
    plans = []
    for n, t0 in enumerate(np.arange(0.0, float(result.t_s[-1]), every_s)):
        i = int(np.argmin(np.abs(result.t_s - t0)))
        tau = np.arange(0.0, horizon_s + 1e-9, step_s)
        pos = result.position_m[i] + np.column_stack([30.0 * tau, 0 * tau, 0 * tau + 40.0 * n])
        plans.append(SimpleNamespace(t0_s=float(t0), grid=SimpleNamespace(step_s=step_s),
                                     samples=SimpleNamespace(position_m=pos)))
    return tuple(plans)


if "obstacle_positions_m" in {f.name for f in dataclasses.fields(SimulationResult)}:
    WorldResult = SimulationResult          # the world model's result has the fields itself
else:
    @dataclasses.dataclass(frozen=True, eq=False)
    class WorldResult(SimulationResult):
        """A result carrying the world model's truth and reports (the agreed field names)."""

        obstacle_ids: tuple = ()
        obstacle_radii_m: np.ndarray = None
        obstacle_appears_s: np.ndarray = None
        obstacle_positions_m: np.ndarray = None
        reported: object = None


@pytest.fixture(scope="module")
def paper_b():
    r = synthetic_result("paper-b")
    return dataclasses.replace(r, plans=fake_plans(r))


def manoeuvring(result):
    """The same run with intruder1 really turning (truth differs from constant velocity)."""
    ids, radii, appears, pos = obstacle_truth(result)
    pos = pos.copy()
    pos[0, :, 1] += 300.0 * np.sin(result.t_s / 40.0)
    # the world model's shape: ``reported.reports[id]`` with arrays (here keyed ``t_s``)
    reported = SimpleNamespace(reports={"intruder1": {
        "t_s": result.t_s[::5], "position_m": pos[0, ::5] + np.array([15.0, -10.0, 5.0])}})
    return WorldResult(result.scenario, result.t_s, result.state, result.inputs,
                       replans=result.replans, plans=result.plans, obstacle_ids=ids,
                       obstacle_radii_m=radii, obstacle_appears_s=appears,
                       obstacle_positions_m=pos, reported=reported)


def test_record_is_strict_json_with_a_plan_per_replan(paper_b):
    record = replay_record(paper_b)
    text = json.dumps(record, allow_nan=False)
    back = json.loads(text)
    assert back["format"] == 1 and back["scenario"] == "paper-b"
    assert len(back["reference_m"]) == paper_b.t_s.size
    assert [o["id"] for o in back["obstacles"]] == ["intruder1", "intruder2"]
    assert back["obstacles"][0]["velocity_mps"] == pytest.approx([-18.0, 0.0, 0.0], abs=1e-6)
    assert len(back["plans"]) == len(paper_b.plans)
    first = back["plans"][1]
    assert first["t0_s"] == pytest.approx(10.0) and first["dt_s"] == pytest.approx(2.0)
    plan_pos = np.asarray(first["position_m"])
    assert plan_pos.shape == (51, 3)                         # 100 s every 2 s, both ends
    assert plan_pos[-1] == pytest.approx(paper_b.plans[1].samples.position_m[-1], abs=0.01)
    assert [r["reason"] for r in back["replans"]][:2] == ["initial", "periodic"]
    assert back["limits"]["bank_deg"] == pytest.approx([-30.0, 30.0])
    assert back["reported"] == {}


def test_load_replay_round_trip_with_the_constant_velocity_fallback(tmp_path, paper_b):
    write_trajectory_csv(paper_b, tmp_path / "trajectory.csv")
    write_replay_record(paper_b, tmp_path / REPLAY_RECORD)
    data = load_replay(tmp_path)
    direct = ReplayData.from_result(paper_b)
    assert data.t_s == pytest.approx(direct.t_s)
    assert np.abs(data.position_m - direct.position_m).max() < 1e-5
    assert np.abs(data.obstacle_positions_m - direct.obstacle_positions_m).max() < 1e-3
    ob = paper_b.scenario.obstacles[0]
    assert data.obstacle_positions_m[0, 100] == pytest.approx(ob.center_at(data.t_s[100]),
                                                              abs=1e-3)
    assert np.nanmin(data.separation_m[0]) == pytest.approx(np.nanmin(direct.separation_m[0]),
                                                            abs=1e-3)
    assert np.abs(data.bank_deg - direct.bank_deg).max() < 1e-5
    assert len(data.plans) == len(direct.plans)


def test_load_replay_reads_the_truth_from_obstacles_csv(tmp_path, paper_b):
    world = manoeuvring(paper_b)
    write_trajectory_csv(world, tmp_path / "trajectory.csv")
    write_replay_record(world, tmp_path / REPLAY_RECORD)
    _, _, _, pos = obstacle_truth(world)
    with (tmp_path / "obstacles.csv").open("w") as fh:
        fh.write("t_s,id,x_m,y_m,z_m\n")
        for i, t in enumerate(world.t_s):
            for k, oid in enumerate(world.obstacle_ids):
                fh.write(f"{t:.6f},{oid},{pos[k, i, 0]:.6f},{pos[k, i, 1]:.6f},"
                         f"{pos[k, i, 2]:.6f}\n")
    data = load_replay(tmp_path)
    assert np.abs(data.obstacle_positions_m - pos).max() < 1e-4
    # not the constant-velocity prediction: the intruder really turned
    ob = paper_b.scenario.obstacles[0]
    assert np.abs(data.obstacle_positions_m[0, :, 1] - ob.center_at(data.t_s)[:, 1]).max() > 250
    assert data.reported["intruder1"][1][0] == pytest.approx(pos[0, 0] + [15, -10, 5], abs=0.01)


def test_from_result_prefers_the_worlds_truth_and_reports(paper_b):
    world = manoeuvring(paper_b)
    data = ReplayData.from_result(world)
    assert data.obstacle_positions_m == pytest.approx(world.obstacle_positions_m)
    assert set(data.reported) == {"intruder1"}
    t_rep, p_rep = data.reported["intruder1"]
    assert t_rep.size == world.t_s[::5].size and p_rep.shape == (t_rep.size, 3)


def test_load_replay_names_what_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        load_replay(tmp_path / "nope")
    (tmp_path / "trajectory.csv").write_text("x")
    with pytest.raises(FileNotFoundError, match=REPLAY_RECORD):
        load_replay(tmp_path)


def _payload(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', page,
                  re.S)
    return json.loads(m.group(1))


def test_page_is_self_contained_and_small(tmp_path, paper_b):
    path = write_replay_html(manoeuvring(paper_b), tmp_path / "replay.html")
    page = path.read_text(encoding="utf-8")
    # the installed plotly's own bundle, inline (splinecas ships no plotly.js of its own)
    from plotly.offline import get_plotlyjs_version

    assert f'data-plotlyjs="plotly.js {get_plotlyjs_version()}"' in page
    # plotly.js is carried gzip-compressed: the page is well under the 5 MB budget
    assert path.stat().st_size < 2_500_000
    from splinecas.replay import plotly_js

    m = re.search(r'<script type="application/gzip;base64" id="replay-plotlyjs">(.*?)</script>',
                  page, re.S)
    assert gzip.decompress(base64.b64decode(m.group(1))).decode("utf-8") == plotly_js()[0]
    assert not re.search(r"<script[^>]+src=", page)           # no script fetched
    assert not re.search(r"<link[^>]+href=", page)            # no style sheet either
    payload = _payload(page)
    n = len(payload["t"])
    assert 100 < n <= MAX_FRAMES
    assert payload["t"][0] == pytest.approx(0.0) and payload["t"][-1] == pytest.approx(240.0)
    assert np.asarray(payload["aircraft"]).shape == (n, 3)
    obs = payload["obstacles"]
    assert [o["id"] for o in obs] == ["intruder1", "intruder2"]
    assert np.asarray(obs[0]["c"]).shape == (n, 3)
    assert len(obs[0]["rt"]) == world_reports(paper_b) and obs[1]["rt"] == []
    assert len(payload["plans"]) == len(paper_b.plans)
    assert np.asarray(payload["reference"]).shape == (n, 3)
    assert [o["colour"] for o in obs] == ["#ff7f0e", "#2ca02c"]
    replans = payload["replans"]
    assert len(replans) == len(paper_b.replans)
    assert replans[0]["text"].startswith("replan t = ")
    # the 3-D view's box holds the flight; its vertical stretch is the figure's
    view = payload["view"]
    for a, axis in enumerate("xyz"):
        lo = view["centre"][a] - view["half"][a] * view["base"] / (
            view["exaggeration"] if axis == "z" else 1.0)
        hi = 2 * view["centre"][a] - lo
        pos = np.asarray(payload["aircraft"])[:, a]
        assert lo <= pos.min() and pos.max() <= hi
        assert all(lo - 1e-6 <= v <= hi + 1e-6 for v in view["ticks"][axis])
        assert 2 <= len(view["ticks"][axis]) <= 6


def world_reports(result) -> int:
    return result.t_s[::5].size


def test_figure_panels_and_trace_order(paper_b):
    from splinecas.replay import replay_figure

    data = ReplayData.from_result(paper_b)
    fig = replay_figure(data)
    names = [tr.name for tr in fig.data]
    assert names[0].startswith("aircraft") and names[1:5] == ["plan in force", "reference",
                                                               "flown path", "replans"]
    assert fig.data[5].type == "mesh3d" and "zones" in names[5]
    assert "tracks" in names[6]
    # few WebGL objects: the 3-D view has 7 traces whatever the number of obstacles
    assert sum(tr.type in ("scatter3d", "mesh3d") for tr in fig.data) == 7
    # at t = 0 both intruders are known: their zones are full spheres of radius 200 m
    z = np.asarray(fig.data[5].z, dtype=float)
    half = z.size // 2
    for part, k in ((z[:half], 0), (z[half:], 1)):
        centre = data.obstacle_positions_m[k, 0, 2]
        assert part.max() - centre == pytest.approx(200.0, abs=0.01)
    titles = [a.text for a in fig.layout.annotations]
    for want in ("separation", "bank angle", "load factor", "thrust"):
        assert any(want in t for t in titles)
    # limit lines on the input panels, zone radii on the separation panel
    limit_y = {round(tr.y[0], 6) for tr in fig.data if tr.name and "limit" in tr.name}
    assert {-30.0, 30.0, 0.0, 2.5, 22.0} <= limit_y
    radius = [tr for tr in fig.data if tr.name == "intruder1 zone radius"]
    assert radius and list(radius[0].y) == [200.0, 200.0]
    # the 3-D scene's vertical range shows the flight (not only the 400 m zones)
    z0, z1 = fig.layout.scene.zaxis.range
    assert z0 <= data.position_m[:, 2].min() and data.position_m[:, 2].max() <= z1
    assert len(fig.layout.shapes) == 4                        # one time cursor per 2-D panel


def test_no_obstacles_still_gives_a_page(paper_b):
    empty = dataclasses.replace(paper_b.scenario, obstacles=())
    r = SimulationResult(empty, paper_b.t_s, paper_b.state, paper_b.inputs, paper_b.replans)
    page = replay_html(ReplayData.from_result(r))
    assert _payload(page)["obstacles"] == []


def test_reports_in_the_world_models_shape(paper_b):
    """``result.reported.reports[id]`` with ``arrival_s`` / ``measured_s`` / ``position_m``:
    the replay keys each report by its arrival (what the ownship knew then)."""
    world = manoeuvring(paper_b)
    measured = world.t_s[::5]
    told = world.obstacle_positions_m[0, ::5]
    reports = SimpleNamespace(reports={"intruder1": {
        "arrival_s": measured + 0.5, "measured_s": measured, "position_m": told,
        "velocity_mps": np.zeros_like(told)}}, told=())
    shaped = dataclasses.replace(world, reported=reports)
    data = ReplayData.from_result(shaped)
    t_rep, p_rep = data.reported["intruder1"]
    assert t_rep == pytest.approx(measured + 0.5)
    assert p_rep == pytest.approx(told, abs=0.01)
    record = replay_record(shaped)
    assert record["reported"]["intruder1"]["t_s"][:2] == pytest.approx([0.5, 1.5])


def test_many_replans_are_thinned_to_the_size_budget(paper_b):
    from splinecas.replay import MAX_PLAN_POINTS

    many = dataclasses.replace(paper_b, plans=fake_plans(paper_b, every_s=2.0))
    data = ReplayData.from_result(many)
    assert sum(pos.shape[0] for _, _, pos in data.plans) > 2 * MAX_PLAN_POINTS
    plans = _payload(replay_html(data))["plans"]
    assert len(plans) == len(data.plans)
    assert sum(len(p["p"]) for p in plans) <= MAX_PLAN_POINTS + len(plans)
    for sent, (t0, dt, pos) in zip(plans, data.plans, strict=True):
        assert sent["t0"] == t0 and sent["dt"] > dt                  # coarser, same start
        assert sent["p"][0] == pytest.approx(pos[0], abs=0.06)
        assert sent["p"][-1] == pytest.approx(pos[-1], abs=0.06)       # horizon's end kept


def test_the_page_draws_the_panels_with_plotly_and_the_3d_view_itself(paper_b):
    """The page carries the 2-D panels as a plotly figure and the 3-D view as data for its
    own canvas drawing; :func:`replay_figures` still gives both as plotly figures."""
    from splinecas.replay import replay_figure, replay_figures

    data = ReplayData.from_result(manoeuvring(paper_b))
    scene, panels = replay_figures(data)
    whole = replay_figure(data)
    three_d = [tr for tr in whole.data if tr.type in ("scatter3d", "mesh3d")]
    assert [tr.name for tr in scene.data] == [tr.name for tr in three_d]
    assert len(scene.data) == 9                              # with reports: 7 and 8
    assert all(tr.type == "scatter" for tr in panels.data)
    assert len(panels.data) == len(whole.data) - len(three_d)
    assert len(panels.layout.shapes) == 4 and not scene.layout.shapes
    page = replay_html(data)
    assert "replay-scene-figure" not in page
    m = re.search(r'<script type="application/json" id="replay-panels-figure">(.*?)</script>',
                  page, re.S)
    fig = json.loads(m.group(1))
    assert {tr["type"] for tr in fig["data"]} == {"scatter"}
    # the template keeps only the defaults of the trace types drawn
    assert set(fig["layout"]["template"]["data"]) <= {"scatter"}
    assert fig["config"]["displaylogo"] is False
    assert _payload(page)["shapes"] == 4


def test_nice_ticks():
    from splinecas.replay import _nice_ticks

    assert _nice_ticks(-3.0, 7050.0) == [0, 2000, 4000, 6000]
    assert _nice_ticks(990.0, 1012.0) == [990, 1000, 1010]
    assert _nice_ticks(0.0, 0.9) == pytest.approx([0.0, 0.25, 0.5, 0.75])
    assert _nice_ticks(5.0, 5.0) == [5.0]
