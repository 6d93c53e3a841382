"""metrics.json and trajectory.csv: hand-built runs whose answers are known in closed form."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.metrics import (
    TRAJECTORY_COLUMNS,
    closest_approach,
    compute_metrics,
    read_trajectory_csv,
    write_metrics_json,
    write_trajectory_csv,
)
from splinecas.obstacles import SphereObstacle
from splinecas.reference import LineReference
from splinecas.scenario import OwnshipInitial, Scenario
from splinecas.simulation import ReplanRecord, SimulationResult

SPEED = 30.0
DT = 0.7            # not a divisor of the closest-approach times below: minima fall in between
DURATION = 100.1    # 143 steps of 0.7 s


def straight_result(obstacles=(), *, y_m=None, z_m=None, x_shift_m=0.0, inputs=None,
                    replans=(), flight_path_rad=None, speed_mps=None, heading_rad=None,
                    reference=None, dt_s=DT, duration_s=DURATION) -> SimulationResult:
    """The ownship flying +x at 30 m/s from (x_shift, 0, 1000), optionally offset."""
    t = np.arange(0.0, duration_s + 1e-9, dt_s)
    n = t.size
    state = np.zeros((n, 6))
    state[:, 0] = SPEED * t + x_shift_m
    state[:, 1] = 0.0 if y_m is None else y_m
    state[:, 2] = 1000.0 if z_m is None else z_m
    state[:, 3] = 0.0 if flight_path_rad is None else flight_path_rad
    state[:, 4] = 0.0 if heading_rad is None else heading_rad
    state[:, 5] = SPEED if speed_mps is None else speed_mps
    u = np.tile([0.0, 13.4, 1.0], (n, 1)) if inputs is None else inputs
    reference = reference or LineReference((0.0, 0.0, 1000.0), 0.0, SPEED)
    scenario = Scenario(name="hand-built", description="straight line", duration_s=t[-1],
                        aircraft=aerosonde(),
                        ownship=OwnshipInitial(tuple(state[0, :3]), SPEED, 0.0),
                        reference=reference, obstacles=tuple(obstacles), source="<test>")
    return SimulationResult(scenario, t, state, u, tuple(replans))


def closed_form(r0, v):
    """Closest approach of r0 + v t over all t: (t*, distance)."""
    r0, v = np.asarray(r0, float), np.asarray(v, float)
    t_star = -float(r0 @ v) / float(v @ v)
    return t_star, float(np.linalg.norm(r0 + v * t_star))


def test_static_and_moving_obstacles_match_closed_form():
    static = SphereObstacle((1000.0, 300.0, 1050.0), 250.0, id="static")
    head_on = SphereObstacle((2000.0, 100.0, 1000.0), 150.0, (-20.0, 0.0, 0.0), id="head-on")
    crossing = SphereObstacle((1500.0, -600.0, 1000.0), 200.0, (0.0, 20.0, 0.0), id="crossing")
    result = straight_result([static, head_on, crossing])
    m = compute_metrics(result)

    own_v = np.array([SPEED, 0.0, 0.0])
    own_p0 = np.array([0.0, 0.0, 1000.0])
    expected = {}
    for ob in (static, head_on, crossing):
        t_star, d = closed_form(own_p0 - np.asarray(ob.center_m),
                                own_v - np.asarray(ob.velocity_mps))
        expected[ob.id] = (t_star, d)
    assert expected["static"] == pytest.approx((1000 / 30, math.hypot(300, 50)))
    assert expected["head-on"] == pytest.approx((40.0, 100.0))
    for t_star, _ in expected.values():          # all between output samples
        assert abs(t_star / DT - round(t_star / DT)) > 0.05

    by_id = {o["id"]: o for o in m["obstacles"]}
    assert [o["id"] for o in m["obstacles"]] == ["static", "head-on", "crossing"]
    for ob in (static, head_on, crossing):
        t_star, d = expected[ob.id]
        o = by_id[ob.id]
        assert o["min_distance_m"] == pytest.approx(d, abs=1e-4)
        assert o["time_of_min_s"] == pytest.approx(t_star, abs=1e-4)
        assert o["radius_m"] == ob.radius_m
        assert o["violated"] is (d < ob.radius_m)
    assert [by_id[i]["violated"] for i in ("static", "head-on", "crossing")] == [
        False, True, False]
    clearances = [expected[ob.id][1] - ob.radius_m for ob in (static, head_on, crossing)]
    assert m["min_clearance_m"] == pytest.approx(min(clearances), abs=1e-4)
    assert m["min_clearance_m"] == pytest.approx(-50.0, abs=1e-4)
    assert m["violations"] == 1


def test_sample_only_minimum_would_be_wrong():
    """The analytic step minimum is below every sampled distance (oracle: dense sampling)."""
    ob = SphereObstacle((2000.0, 5.0, 1000.0), 150.0, (-20.0, 0.0, 0.0), id="head-on")
    result = straight_result([ob])
    sampled = np.linalg.norm(result.position_m - ob.center_at(result.t_s), axis=1).min()
    got = compute_metrics(result)["obstacles"][0]["min_distance_m"]
    assert got == pytest.approx(5.0, abs=1e-4)
    assert got < sampled - 2.0
    dense_t = np.linspace(0.0, result.t_s[-1], 2_000_001)
    dense_p = np.column_stack([SPEED * dense_t, np.zeros_like(dense_t),
                               np.full_like(dense_t, 1000.0)])
    dense = np.linalg.norm(dense_p - ob.center_at(dense_t), axis=1).min()
    assert got == pytest.approx(dense, abs=1e-3)


def test_late_obstacle_is_measured_from_appears_s():
    # The ownship passes 50 m from it at t = 20 s, before it exists; from t = 30 s (between
    # samples) on it only moves away, so the minimum is at t = 30 s.
    late = SphereObstacle((600.0, 50.0, 1000.0), 100.0, appears_s=30.0, id="late")
    never = SphereObstacle((600.0, 0.0, 1200.0), 100.0, appears_s=1e4, id="never")
    m = compute_metrics(straight_result([late, never]))
    o_late, o_never = m["obstacles"]
    assert o_late["time_of_min_s"] == pytest.approx(30.0, abs=1e-9)
    assert o_late["min_distance_m"] == pytest.approx(math.hypot(30 * 30 - 600, 50), abs=1e-4)
    assert o_late["violated"] is False
    assert o_never["min_distance_m"] is None and o_never["time_of_min_s"] is None
    assert o_never["violated"] is False
    assert m["violations"] == 0
    assert m["min_clearance_m"] == pytest.approx(math.hypot(300, 50) - 100, abs=1e-4)
    # Without the pop-up time the same obstacle is violated at t = 20 s.
    early = SphereObstacle((600.0, 50.0, 1000.0), 100.0, id="early")
    o_early = compute_metrics(straight_result([early]))["obstacles"][0]
    assert o_early["violated"] is True
    assert o_early["time_of_min_s"] == pytest.approx(20.0, abs=1e-9)
    assert o_early["min_distance_m"] == pytest.approx(50.0, abs=1e-4)


def test_closest_approach_function_and_its_validation():
    t = np.array([0.0, 1.0, 2.0])
    p = np.array([[-1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    # (distance, time, track point)
    d, when, point = closest_approach(t, p, (0.5, 0.0, 0.0))
    assert (d, when) == pytest.approx((1.0, 1.5))
    np.testing.assert_allclose(point, [0.5, 1.0, 0.0])
    assert closest_approach(t, p, (0.0, 0.0, 0.0), appears_s=1.5)[:2] == pytest.approx(
        (math.hypot(0.5, 1.0), 1.5))
    assert closest_approach(t, p, (0.0, 0.0, 0.0), appears_s=3.0) is None
    with pytest.raises(ValueError, match=r"^t_s"):
        closest_approach([0.0, 0.0, 1.0], p, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"^points_m"):
        closest_approach(t, p[:2], (0.0, 0.0, 0.0))


def test_no_obstacles_gives_null_clearance():
    m = compute_metrics(straight_result())
    assert m["obstacles"] == [] and m["min_clearance_m"] is None and m["violations"] == 0


def test_cross_track_and_along_track_lag_of_an_offset_trajectory():
    dt = 0.5
    t = np.arange(0.0, 100.0 + 1e-9, dt)
    y = 30.0 + 120.0 * np.exp(-(((t - 30.0) / 10.0) ** 2))    # peak 150 m at t = 30 s
    result = straight_result(y_m=y, z_m=1040.0, x_shift_m=-25.0, dt_s=dt, duration_s=100.0)
    path = compute_metrics(result)["path"]
    assert path["max_cross_track_m"] == pytest.approx(math.hypot(150.0, 40.0), abs=1e-4)
    assert path["final_cross_track_m"] == pytest.approx(50.0, abs=1e-4)
    assert path["final_along_track_lag_m"] == pytest.approx(25.0, abs=1e-4)
    assert path["extra_distance_m"] == pytest.approx(0.0, abs=1e-4)   # speed held at 30 m/s
    # An ownship flying at 31 m/s has flown 1 m/s * 100 s more.
    fast = straight_result(speed_mps=31.0, dt_s=dt, duration_s=100.0)
    assert compute_metrics(fast)["path"]["extra_distance_m"] == pytest.approx(100.0, abs=1e-4)


def test_extra_distance_is_flown_over_the_ground_in_wind():
    """Crabbing along the line in a steady 8 m/s crosswind: 30 m/s over the ground, the
    airspeed sqrt(30^2 + 8^2) = 31.05 m/s, heading into the wind. The distance flown along the
    reference is the reference's own (extra 0 m); the air distance would be 105 m more."""
    dt, duration = 0.5, 100.0
    wind = np.array([0.0, -8.0, 0.0])
    airspeed = math.hypot(SPEED, 8.0)
    heading = math.atan2(8.0, SPEED)               # into the wind from the left
    result = straight_result(speed_mps=airspeed, heading_rad=heading, dt_s=dt,
                             duration_s=duration)
    result = SimulationResult(result.scenario, result.t_s, result.state, result.inputs, (),
                              wind_mps=np.tile(wind, (result.t_s.size, 1)))
    np.testing.assert_allclose(result.velocity_mps, np.tile([SPEED, 0.0, 0.0],
                                                            (result.t_s.size, 1)), atol=1e-9)
    path = compute_metrics(result)["path"]
    assert path["extra_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert (airspeed - SPEED) * duration > 100.0     # what the air distance would have added


def test_limits_exceeded_detection():
    n = straight_result().t_s.size
    u = np.tile([0.0, 13.4, 1.0], (n, 1))
    deg = math.pi / 180
    u[40, 0] = 31.0 * deg                    # bank past +30 deg
    u[41, 0] = 30.5 * deg
    u[50, 0] = -30.0 * deg                   # exactly on the limit: not reported
    u[60, 1] = 22.0 * (1 + 1e-9)             # within the tolerance: not reported
    u[70, 2] = -0.1                          # load factor below 0
    gamma = np.zeros(n)
    gamma[10] = -16.0 * deg                  # flight path below -15 deg
    m = compute_metrics(straight_result(inputs=u, flight_path_rad=gamma))
    by_limit = {e["limit"]: e for e in m["limits"]["exceeded"]}
    assert set(by_limit) == {"bank_deg", "load_factor", "flight_path_deg"}
    bank = by_limit["bank_deg"]
    assert (bank["low"], bank["high"], bank["worst"]) == (-30.0, 30.0, 31.0)
    assert bank["time_s"] == pytest.approx(40 * DT)
    assert by_limit["load_factor"]["worst"] == -0.1
    assert (by_limit["load_factor"]["low"], by_limit["load_factor"]["high"]) == (0.0, 2.5)
    assert by_limit["flight_path_deg"]["worst"] == -16.0
    assert compute_metrics(straight_result())["limits"]["exceeded"] == []
    # The order of the entries is the fixed order of the limit names.
    assert [e["limit"] for e in m["limits"]["exceeded"]] == [
        "flight_path_deg", "bank_deg", "load_factor"]


def test_replan_statistics_against_statistics_module():
    solve = [float(v) for v in np.random.default_rng(3).uniform(0.5, 9.0, 37)]
    statuses = ["optimal"] * 30 + ["iteration-limit"] * 4 + ["seed", "unsafe", "converged"]
    replans = [ReplanRecord(10.0 * i, s, st, 1.0, "c0", 5, "periodic" if i else "initial")
               for i, (s, st) in enumerate(zip(solve, statuses, strict=True))]
    rep = compute_metrics(straight_result(replans=replans))["replans"]
    q = statistics.quantiles(solve, n=100, method="inclusive")
    assert rep["count"] == 37
    assert rep["solve_ms_p50"] == pytest.approx(statistics.median(solve), abs=1e-4)
    assert rep["solve_ms_p99"] == pytest.approx(q[98], abs=1e-4)
    assert rep["solve_ms_max"] == pytest.approx(max(solve), abs=1e-4)
    assert rep["fallbacks"] == 2 and rep["unsafe"] == 1
    assert rep["statuses"]["optimal"] == 30 and rep["reasons"] == {"initial": 1, "periodic": 36}
    empty = compute_metrics(straight_result())["replans"]
    assert empty["count"] == 0
    assert empty["solve_ms_p50"] is None and empty["solve_ms_p99"] is None
    assert empty["solve_ms_max"] is None


def test_fallbacks_read_the_record_fields_not_status_texts():
    from splinecas.metrics import is_fallback

    records = [ReplanRecord(0.0, 1.0, "optimal", 1.0, "c0", 5, "initial"),
               ReplanRecord(2.0, 1.0, "optimal", 1.0, "c0", 0, "periodic",
                            error="RuntimeError: boom"),
               ReplanRecord(4.0, 1.0, "error: a status that only looks like one", 1.0, "c0", 5,
                            "periodic"),
               ReplanRecord(6.0, 1.0, "seed", 1.0, "c0", 5, "periodic")]
    assert [is_fallback(r) for r in records] == [False, True, False, True]
    rep = compute_metrics(straight_result(replans=records))["replans"]
    assert rep["fallbacks"] == 2 and rep["errors"] == 1


def test_a_planner_error_keeps_the_plan_and_is_recorded(monkeypatch):
    from splinecas.planner import Planner
    from splinecas.scenario import load_scenario
    from splinecas.simulation import simulate

    calls = {"n": 0}
    original = Planner.plan

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("solver exploded")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Planner, "plan", failing)
    result = simulate(load_scenario("paper-b"), keep_plans=False)
    bad = result.replans[2]
    assert bad.error == "RuntimeError: solver exploded"
    assert bad.status == result.replans[1].status and bad.iterations == 0
    assert all(r.error is None for i, r in enumerate(result.replans) if i != 2)
    assert compute_metrics(result)["replans"]["errors"] == 1


def _no_constants(name):
    raise AssertionError(f"non-standard JSON constant {name}")


def test_metrics_json_round_trip(tmp_path):
    obstacles = [SphereObstacle((2000.0, 100.0, 1000.0), 150.0, (-20.0, 0.0, 0.0), id="a"),
                 SphereObstacle((600.0, 0.0, 1200.0), 100.0, appears_s=1e4, id="never")]
    replans = [ReplanRecord(0.0, float("nan"), "optimal", 1.0, "c0", 5, "initial"),
               ReplanRecord(10.0, 2.5, "optimal", 1.0, "c0", 5, "periodic")]
    m = compute_metrics(straight_result(obstacles, replans=replans))
    out = write_metrics_json(m, tmp_path / "metrics.json")
    text = out.read_text(encoding="utf-8")
    back = json.loads(text, parse_constant=_no_constants)
    assert back == m
    assert back["format"] == 1 and back["scenario"] == "hand-built"
    assert back["duration_s"] == pytest.approx(DURATION)
    for key in ("obstacles", "min_clearance_m", "violations", "path", "limits", "replans"):
        assert key in back
    assert set(back["path"]) >= {"max_cross_track_m", "final_cross_track_m",
                                 "final_along_track_lag_m"}
    assert set(back["replans"]) >= {"count", "solve_ms_p50", "solve_ms_p99", "solve_ms_max"}
    assert back["replans"]["solve_ms_max"] == 2.5        # the NaN solve time is left out
    # numpy scalars and NaN written directly are converted too.
    odd = {"a": np.float64(1.234567891), "b": float("nan"), "c": [np.int64(3), np.bool_(True)],
           "d": -0.0}
    write_metrics_json(odd, tmp_path / "odd.json")
    assert json.loads((tmp_path / "odd.json").read_text(), parse_constant=_no_constants) == {
        "a": 1.2346, "b": None, "c": [3, True], "d": 0.0}


def test_trajectory_csv_header_and_round_trip(tmp_path):
    n = straight_result().t_s.size
    rng = np.random.default_rng(7)
    heading = rng.uniform(-3 * math.pi, 3 * math.pi, n)
    heading[:3] = (math.pi, -math.pi, 0.0)
    u = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(0, 22, n),
                         rng.uniform(0, 2.5, n)])
    gamma = rng.uniform(-0.2, 0.2, n)
    result = straight_result(y_m=rng.normal(0, 100, n), inputs=u, heading_rad=heading,
                             flight_path_rad=gamma, speed_mps=rng.uniform(20, 33, n))
    path = write_trajectory_csv(result, tmp_path / "trajectory.csv")
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == ("t_s,x_m,y_m,z_m,speed_mps,flight_path_deg,heading_deg,bank_deg,"
                        "load_factor,thrust_n")
    assert len(lines) == n + 1
    back = read_trajectory_csv(path)
    assert tuple(back) == TRAJECTORY_COLUMNS
    deg = 180 / math.pi
    expected = {"t_s": result.t_s, "x_m": result.position_m[:, 0],
                "y_m": result.position_m[:, 1], "z_m": result.position_m[:, 2],
                "speed_mps": result.speed_mps, "flight_path_deg": gamma * deg,
                "bank_deg": u[:, 0] * deg, "load_factor": u[:, 2], "thrust_n": u[:, 1]}
    for name, values in expected.items():
        np.testing.assert_allclose(back[name], values, rtol=0, atol=1e-6, err_msg=name)
    h = back["heading_deg"]
    assert np.all((h > -180.0) & (h <= 180.0))
    assert h[0] == 180.0 and h[1] == 180.0 and h[2] == 0.0
    # Same direction as the state heading (compare on the circle).
    diff = np.angle(np.exp(1j * (h / deg - heading)))
    np.testing.assert_allclose(diff, 0.0, atol=1e-7)


def test_read_trajectory_csv_rejects_a_wrong_header(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t, x\n0, 1\n")
    with pytest.raises(ValueError, match=r"^path: expected"):
        read_trajectory_csv(bad)


def test_compute_metrics_rejects_inconsistent_results():
    good = straight_result()
    bad = SimulationResult(good.scenario, good.t_s, good.state[:-1], good.inputs)
    with pytest.raises(ValueError, match=r"^result: expected state"):
        compute_metrics(bad)
    backwards = SimulationResult(good.scenario, good.t_s[::-1], good.state, good.inputs)
    with pytest.raises(ValueError, match=r"^result: expected t_s"):
        compute_metrics(backwards)


def test_metrics_without_the_rules_entry_are_the_same_otherwise():
    # a head-on intruder: the rules entry has a conflict to leave out
    result = straight_result([SphereObstacle((3000.0, 40.0, 1000.0), 150.0, (-30.0, 0.0, 0.0),
                                             id="intruder")])
    full = compute_metrics(result)
    assert full["rules"]["conflicts"]
    short = compute_metrics(result, rules=False)
    assert "rules" not in short
    assert short == {k: v for k, v in full.items() if k != "rules"}
