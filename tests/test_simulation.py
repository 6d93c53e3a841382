"""Closed-loop acceptance: every built-in scenario flown end to end through the CLI.

The checks recompute everything from the written files (trajectory.csv, obstacles.csv,
trajectory-<id>.csv, metrics.json) with independent code: closest approaches from the logged
track and the obstacles' true positions, limits from the logged inputs, and the logged track
from the logged bank, load factor, airspeed and wind pushed through eq. (2).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from splinecas.cli import main
from splinecas.metrics import read_obstacles_csv, read_trajectory_csv, write_run_files
from splinecas.scenario import builtin_scenario_names, load_scenario
from splinecas.simulation import simulate

G = 9.81


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Fly every built-in once and write its files (paper-b through `splinecas run`)."""
    out = {}
    for name in builtin_scenario_names():
        folder = tmp_path_factory.mktemp(name)
        if name == "paper-b":
            assert main(["run", name, "--out", str(folder)]) == 0
        else:
            write_run_files(simulate(load_scenario(name), keep_plans=False), folder)
        out[name] = (load_scenario(name), folder)
    return out


def _zones(scenario, folder, t):
    """(id, radius, appears_s, true centre at t) of every obstacle and traffic aircraft."""
    zones = []
    truth = (read_obstacles_csv(folder / "obstacles.csv")
             if (folder / "obstacles.csv").exists() else {})
    for ob in scenario.obstacles:
        if ob.id in truth:
            c = np.column_stack([truth[ob.id][k] for k in ("x_m", "y_m", "z_m")])
            assert np.allclose(truth[ob.id]["t_s"], t)
        else:       # a file without obstacles.csv (the CLI of this branch): straight lines
            assert not ob.is_moving or not scenario.motions
            c = np.asarray(ob.center_m) + np.outer(t, ob.velocity_mps)
        zones.append((ob.id, ob.radius_m, ob.appears_s, c))
    for tr in scenario.traffic:
        other = read_trajectory_csv(folder / f"trajectory-{tr.id}.csv")
        zones.append((tr.id, tr.radius_m, 0.0,
                      np.column_stack([other["x_m"], other["y_m"], other["z_m"]])))
    return zones


def _closest(scenario, log, folder):
    """Per obstacle: min centre distance over t >= appears_s, recomputed from the CSVs."""
    t = log["t_s"]
    pos = np.column_stack([log["x_m"], log["y_m"], log["z_m"]])
    result = {}
    for ident, _, appears, centre in _zones(scenario, folder, t):
        keep = t >= appears - 1e-9
        d = np.linalg.norm(pos[keep] - centre[keep], axis=1)
        result[ident] = (float(d.min()), float(t[keep][np.argmin(d)]))
    return result


def test_builtins_include_required_scenarios():
    names = set(builtin_scenario_names())
    assert {"paper-a", "paper-b", "turning-intruder", "noisy-head-on", "windy-waypoints",
            "equipped-head-on"} <= names
    assert len(names) >= 10


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_no_zone_entered_and_metrics_match_trajectory(runs, name):
    scenario, folder = runs[name]
    metrics = json.loads((folder / "metrics.json").read_text())
    log = read_trajectory_csv(folder / "trajectory.csv")
    closest = _closest(scenario, log, folder)
    zones = {ident: radius for ident, radius, _, _ in _zones(scenario, folder, log["t_s"])}
    assert metrics["format"] == 1
    assert metrics["scenario"] == scenario.name
    assert metrics["violations"] == 0
    by_id = {o["id"]: o for o in metrics["obstacles"]}
    assert set(by_id) == set(zones) and zones     # every built-in has something to avoid
    for ident, radius in zones.items():
        d_csv, t_csv = closest[ident]
        entry = by_id[ident]
        assert d_csv > radius, f"{ident}: entered the zone ({d_csv:.1f} m)"
        assert entry["violated"] is False
        # metrics may refine between samples: never larger than the sampled minimum
        assert entry["min_distance_m"] <= d_csv + 1e-3
        assert entry["min_distance_m"] >= d_csv - 5.0
        assert abs(entry["time_of_min_s"] - t_csv) <= 0.5
    expected = min(closest[i][0] - r for i, r in zones.items())
    assert metrics["min_clearance_m"] == pytest.approx(expected, abs=5.0)


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_limits_respected(runs, name):
    scenario, folder = runs[name]
    metrics = json.loads((folder / "metrics.json").read_text())
    log = read_trajectory_csv(folder / "trajectory.csv")
    lim = scenario.aircraft.limits
    checks = {
        "speed_mps": (log["speed_mps"], lim.speed_mps),
        "flight_path_deg": (log["flight_path_deg"], np.degrees(lim.flight_path_rad)),
        "bank_deg": (log["bank_deg"], np.degrees(lim.bank_rad)),
        "load_factor": (log["load_factor"], lim.load_factor),
        "thrust_n": (log["thrust_n"], lim.thrust_n),
    }
    for key, (values, (lo, hi)) in checks.items():
        tol = 1e-4 * (hi - lo)
        assert values.min() >= lo - tol, f"{key} below {lo}: {values.min()}"
        assert values.max() <= hi + tol, f"{key} above {hi}: {values.max()}"
    assert metrics["limits"]["exceeded"] == []


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_returns_to_the_reference(runs, name):
    scenario, folder = runs[name]
    log = read_trajectory_csv(folder / "trajectory.csv")
    metrics = json.loads((folder / "metrics.json").read_text())
    end = np.array([[log["x_m"][-1], log["y_m"][-1], log["z_m"][-1]]])
    # Every built-in ends clear of its obstacles (no zone within 1 km of the aircraft), so
    # the aircraft must be back on its reference.
    for ident, radius, _, centre in _zones(scenario, folder, log["t_s"]):
        gap = float(np.linalg.norm(end[0] - centre[-1]))
        assert gap > radius + 1000.0, f"{ident}: the built-in does not end clear ({gap:.0f} m)"
    cross = float(scenario.reference.cross_track_m(end)[0])
    assert metrics["path"]["final_cross_track_m"] == pytest.approx(cross, abs=0.05)
    assert cross < 10.0
    for tr in scenario.traffic:          # the traffic is back on its own reference too
        other = read_trajectory_csv(folder / f"trajectory-{tr.id}.csv")
        last = np.array([[other["x_m"][-1], other["y_m"][-1], other["z_m"][-1]]])
        assert float(tr.reference.cross_track_m(last)[0]) < 10.0


@pytest.mark.parametrize("name", builtin_scenario_names())
def test_logged_inputs_reproduce_the_logged_track(runs, name):
    """Bank and load factor through eq. (2), with the logged airspeed and wind, give the
    logged (ground) track."""
    _, folder = runs[name]
    log = read_trajectory_csv(folder / "trajectory.csv")
    wind = (np.column_stack([log["wind_x_mps"], log["wind_y_mps"], log["wind_z_mps"]])
            if "wind_x_mps" in log else np.zeros((len(log["t_s"]), 3)))
    t = log["t_s"]
    speed = log["speed_mps"]
    phi = np.radians(log["bank_deg"])
    n = log["load_factor"]
    pos = np.column_stack([log["x_m"], log["y_m"], log["z_m"]])
    gamma0 = np.radians(log["flight_path_deg"])
    chi0 = np.unwrap(np.radians(log["heading_deg"]))

    def rhs(v, gam, chi, ph, nn, w=(0.0, 0.0, 0.0)):
        return (np.array([v * math.cos(gam) * math.cos(chi) + w[0],
                          v * math.cos(gam) * math.sin(chi) + w[1], v * math.sin(gam) + w[2]]),
                G / v * (nn * math.cos(ph) - math.cos(gam)),
                G / v * nn * math.sin(ph) / math.cos(gam))

    window = 50  # 10 s windows, re-anchored on the log
    worst_pos, worst_angle = 0.0, 0.0
    for start in range(0, len(t) - 1, window):
        p, gam, chi = pos[start].copy(), gamma0[start], chi0[start]
        for k in range(start, min(start + window, len(t) - 1)):
            dt = t[k + 1] - t[k]
            sub = 8
            h = dt / sub
            for j in range(sub):  # RK4 with speed interpolated linearly inside the step
                def v_at(frac, k=k):
                    return speed[k] + frac * (speed[k + 1] - speed[k])
                f0 = j / sub
                w = wind[k]                    # held over the step
                k1 = rhs(v_at(f0), gam, chi, phi[k], n[k], w)
                k2 = rhs(v_at(f0 + 0.5 / sub), gam + 0.5 * h * k1[1], chi + 0.5 * h * k1[2],
                         phi[k], n[k], w)
                k3 = rhs(v_at(f0 + 0.5 / sub), gam + 0.5 * h * k2[1], chi + 0.5 * h * k2[2],
                         phi[k], n[k], w)
                k4 = rhs(v_at(f0 + 1.0 / sub), gam + h * k3[1], chi + h * k3[2], phi[k], n[k],
                         w)
                p = p + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                gam = gam + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                chi = chi + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            worst_pos = max(worst_pos, float(np.linalg.norm(p - pos[k + 1])))
            worst_angle = max(worst_angle, abs(gam - gamma0[k + 1]), abs(chi - chi0[k + 1]))
    assert worst_pos < 1.0, f"track not reproduced: {worst_pos:.3f} m"
    assert worst_angle < math.radians(0.5)


def test_paper_b_head_on_passed_and_slower_overtaken(runs):
    scenario, folder = runs["paper-b"]
    log = read_trajectory_csv(folder / "trajectory.csv")
    t = log["t_s"]
    x = log["x_m"]
    closest = _closest(scenario, log, folder)
    i1 = next(o for o in scenario.obstacles if o.velocity_mps[0] < 0)
    i2 = next(o for o in scenario.obstacles if o.velocity_mps[0] > 0)
    assert closest[i1.id][0] > 200.0 and closest[i2.id][0] > 200.0
    # passed: the aircraft ends beyond both intruders along x (head-on one behind it)
    x1_end = i1.center_m[0] + i1.velocity_mps[0] * t[-1]
    x2_end = i2.center_m[0] + i2.velocity_mps[0] * t[-1]
    assert x[-1] > x1_end and x[-1] > x2_end
    # overtaken: the aircraft was behind intruder2 at the start and ahead at the end
    assert x[0] < i2.center_m[0]
    cross = scenario.reference.cross_track_m(
        np.column_stack([x, log["y_m"], log["z_m"]])[-1:])[0]
    assert cross < 10.0
    pngs = sorted(p.name for p in folder.glob("*.png"))
    assert len(pngs) >= 2


@pytest.mark.parametrize("warning_s", [8.0, 6.0])
def test_late_pop_up_is_avoided_within_limits(warning_s):
    """A 150 m sphere popping up on the path only `warning_s` before its edge: the default
    basis cannot turn that fast, the planner's finer-basis fallback must, and the tracking
    law's envelope protection keeps the flown aircraft inside its limits throughout."""
    from splinecas.obstacles import ObstacleField
    from splinecas.scenario import parse_scenario
    from splinecas.simulation import simulate

    appears = 50.0
    data = {"format": 1, "name": "late-pop-up", "duration_s": 140, "aircraft": "aerosonde",
            "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
            "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                          "speed_mps": 30},
            "obstacles": [{"id": "late", "radius_m": 150, "appears_s": appears,
                           "center_m": [30 * (appears + warning_s) + 150, 0, 1000]}]}
    scenario = parse_scenario(data, "late-pop-up")
    result = simulate(scenario)
    field_ = ObstacleField.from_obstacles(scenario.obstacles)
    seen = result.t_s >= appears
    d = field_.center_distance_m(result.position_m[seen], result.t_s[seen])[0]
    assert d.min() > 150.0
    lim = scenario.aircraft.limits
    for values, (lo, hi) in ((result.speed_mps, lim.speed_mps),
                             (result.flight_path_rad, lim.flight_path_rad),
                             (result.bank_rad, lim.bank_rad),
                             (result.load_factor, lim.load_factor),
                             (result.thrust_n, lim.thrust_n)):
        assert np.all(np.isfinite(values))
        assert values.min() >= lo - 1e-9 and values.max() <= hi + 1e-9
    assert any("finer basis" in p.message for p in result.plans)


# ---------------------------------------------------------------------------------------------
# Equipped aircraft predicted along the plans they broadcast (intent)


def _equipped(rules: bool = False, exact: bool = True, crossing: bool = False, extra=()):
    from splinecas.scenario import parse_scenario, scenario_to_dict

    d = scenario_to_dict(load_scenario("equipped-head-on"))
    if exact:
        d.pop("surveillance")
    d["duration_s"] = 200
    if crossing:   # from the right, meeting the ownship at (3000, 0) at t = 100 s
        tr = d["traffic"][0]
        tr["start"] = {"position_m": [3000, -3000, 1000], "speed_mps": 30, "heading_deg": 90}
        tr["reference"] = {"kind": "line", "start_m": [3000, -3000, 1000], "heading_deg": 90,
                           "speed_mps": 30}
    for ident, pos, heading in extra:
        d["traffic"].append({
            "id": ident, "aircraft": "aerosonde",
            "start": {"position_m": pos, "speed_mps": 30, "heading_deg": heading},
            "reference": {"kind": "line", "start_m": pos, "heading_deg": heading,
                          "speed_mps": 30}, "radius_m": 150})
    if rules:
        d["rules"] = {"right_of_way": True}
    return parse_scenario(d, "equipped")


def test_an_equipped_aircraft_is_told_the_other_along_its_last_broadcast_plan():
    """Oracle: the other's plan made at its last replan before the step, on its own grid,
    plus the offset of its true position from that plan now, fading with e^(-tau/5 s)."""
    from splinecas.world.prediction import PredictionSettings

    fade = PredictionSettings().intent_offset_fade_s
    r = simulate(_equipped(), keep_plans=True)
    peer = r.traffic[0]
    made = np.array([p.t0_s for p in peer.plans])
    checked = 0
    for rec, told in zip(r.replans[1:], r.reported.told[1:], strict=True):
        t = rec.t_s
        plan = peer.plans[int(np.flatnonzero(made < t - 1e-9)[-1])]
        i = round((t - plan.t0_s) / plan.grid.step_s)
        k = round(t / 0.2)
        offset = peer.position_m[k] - plan.samples.position_m[i]
        times = plan.t_grid_s[i:]
        want = plan.samples.position_m[i:] + np.exp(-(times - t) / fade)[:, None] * offset
        got = told.centers_at(times)[list(told.ids).index("uav2")]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
        beyond = told.centers_at([plan.t_grid_s[-1] + 5.0])[0, 0]   # straight past its end
        end_v = (want[-1] - want[-2]) / plan.grid.step_s
        np.testing.assert_allclose(beyond, want[-1] + 5.0 * end_v, rtol=0, atol=1e-6)
        checked += 1
    assert checked > 50


@pytest.mark.parametrize("rules", [False, True])
@pytest.mark.parametrize("crossing", [False, True])
@pytest.mark.parametrize("exact", [True, False])
def test_two_equipped_aircraft_on_a_collision_course_keep_their_zones(rules, crossing, exact):
    sc = _equipped(rules=rules, exact=exact, crossing=crossing)
    r = simulate(sc, keep_plans=False)
    d = np.linalg.norm(r.position_m - r.traffic[0].position_m, axis=1)
    assert d.min() >= sc.traffic[0].radius_m
    flown = np.linalg.norm(r.position_m[0] - r.traffic[0].position_m[0]) - d.min()
    assert flown > 1000.0        # they did meet (the geometry is a real conflict)


def test_the_replan_order_does_not_change_what_the_aircraft_are_told():
    """Every aircraft replanning at a step is told the others' plans as broadcast before that
    step: listing the traffic in another order flies the same trajectories."""
    extra = [("x0", [1500, 1500, 1000], -90.0), ("x1", [2500, -1400, 1000], 100.0)]
    a = simulate(_equipped(rules=True, extra=extra), keep_plans=False)
    b = simulate(_equipped(rules=True, extra=extra[::-1]), keep_plans=False)
    np.testing.assert_allclose(a.position_m, b.position_m, rtol=0, atol=1e-6)
    ta = {tr.id: tr.position_m for tr in a.traffic}
    tb = {tr.id: tr.position_m for tr in b.traffic}
    assert ta.keys() == tb.keys()
    for ident in ta:
        np.testing.assert_allclose(ta[ident], tb[ident], rtol=0, atol=1e-6)


def test_a_scenario_far_from_the_origin_flies_as_it_does_at_the_origin(tmp_path):
    # UTM-sized coordinates (easting 450 km, northing 5,400 km): the frame is local, and
    # nothing in the loop may depend on where its origin is
    from importlib import resources

    import yaml

    data = yaml.safe_load((resources.files("splinecas") / "scenarios" / "paper-a.yaml")
                          .read_text())
    shift = np.array([450_000.0, 5_400_000.0, 0.0])
    data["ownship"]["position_m"] = (np.array(data["ownship"]["position_m"]) + shift).tolist()
    data["reference"]["start_m"] = (np.array(data["reference"]["start_m"]) + shift).tolist()
    for ob in data["obstacles"]:
        ob["center_m"] = (np.array(ob["center_m"]) + shift).tolist()
    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(data))
    near, far = simulate(load_scenario("paper-a")), simulate(load_scenario(path))
    assert len(far.replans) == len(near.replans)
    np.testing.assert_allclose(far.state[:, :3] - shift, near.state[:, :3], atol=1e-3)
    np.testing.assert_allclose(far.state[:, 3:], near.state[:, 3:], atol=1e-6)


def test_fly_segment_checks_its_arrays_before_the_compiled_loop_indexes_them():
    from splinecas import LineReference, Planner, TrackingGains
    from splinecas.aircraft import aerosonde
    from splinecas.simulation import fly_segment

    ac = aerosonde()
    planner = Planner(ac)
    state = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    plan = planner.plan(state, 0.0, LineReference((0, 0, 1000), 0.0, 30.0))
    u = planner.steady_inputs(state)
    for x, inputs, match in ((state[:5], u, r"^x: expected 6"), (state, u[:2], r"^u: expected 3"),
                             (np.append(state, 1.0), u, r"^x: expected 6")):
        with pytest.raises(ValueError, match=match):
            fly_segment(ac, x, inputs, plan, 0, 5, True, TrackingGains(), 0.2)
    with pytest.raises(ValueError, match=r"^n: expected an integer >= 0"):
        fly_segment(ac, state, u, plan, 0, -1, True, TrackingGains(), 0.2)
    with pytest.raises(ValueError, match=r"^plan: expected a Plan"):
        fly_segment(ac, state, u, plan.samples, 0, 5, True, TrackingGains(), 0.2)
    states, inputs, x_end, _ = fly_segment(ac, state, u, plan, 0, 5, True, TrackingGains(), 0.2)
    assert states.shape == (5, 6) and np.all(np.isfinite(states)) and x_end[0] > state[0]
