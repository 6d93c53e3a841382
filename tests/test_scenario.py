"""Scenario files: built-ins, defaults, round trips and the validation messages."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from splinecas.aircraft import GRAVITY_MPS2, aerosonde
from splinecas.obstacles import SphereObstacle
from splinecas.reference import LineReference, WaypointReference
from splinecas.scenario import (
    OwnshipInitial,
    PlannerSettings,
    Scenario,
    ScenarioError,
    builtin_scenario_names,
    load_scenario,
    parse_scenario,
    scenario_to_dict,
)
from splinecas.world.motion import RecordedTrack

BUILTINS = ("climbing-intruder", "crossing", "equipped-head-on", "noisy-head-on", "paper-a",
            "paper-b", "three-intruders", "turning-intruder", "waypoint-turn", "windy-waypoints")
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "src" / "splinecas" / "scenarios"

BASE: dict[str, Any] = {
    "format": 1,
    "name": "test",
    "duration_s": 100,
    "aircraft": "aerosonde",
    "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
    "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0, "speed_mps": 30},
    "obstacles": [
        {"center_m": [2000, 0, 1000], "radius_m": 200},
        {"center_m": [3000, 500, 1000], "speed_mps": 10, "heading_deg": 90, "radius_m": 100},
    ],
}


def base() -> dict[str, Any]:
    return copy.deepcopy(BASE)


def assert_field_equal(a: Scenario, b: Scenario) -> None:
    for f in dataclasses.fields(Scenario):
        if f.name != "source":
            assert getattr(a, f.name) == getattr(b, f.name), f.name
    assert a == b


# ---------------------------------------------------------------------------------------------
# built-ins

def test_builtin_names_are_the_shipped_files() -> None:
    assert builtin_scenario_names() == BUILTINS
    assert tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))) == BUILTINS


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_round_trips(name: str, tmp_path: Path) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert s.source == f"builtin:{name}"
    assert s.description and "\n" not in s.description
    raw = yaml.safe_load((SCENARIO_DIR / f"{name}.yaml").read_text())
    assert raw["format"] == 1 and raw["name"] == name
    assert load_scenario(f"builtin:{name}") == s
    assert load_scenario(SCENARIO_DIR / f"{name}.yaml") == s

    data = scenario_to_dict(s)
    again = parse_scenario(data)
    assert_field_equal(again, s)
    assert scenario_to_dict(again) == data

    yaml_path = tmp_path / "s.yaml"
    yaml_path.write_text(yaml.safe_dump(data, sort_keys=False))
    from_yaml = load_scenario(yaml_path)
    assert_field_equal(from_yaml, s)
    assert from_yaml.source == str(yaml_path)

    json_path = tmp_path / "s.json"
    json_path.write_text(json.dumps(data, indent=2))
    assert_field_equal(load_scenario(str(json_path)), s)


def closest_approach(p0: np.ndarray, v0: np.ndarray, c0: np.ndarray,
                     vc: np.ndarray) -> tuple[float, float]:
    """Closed-form time and distance of closest approach of two straight-line motions."""
    r, w = c0 - p0, vc - v0
    t = -float(r @ w) / float(w @ w)
    return t, float(np.linalg.norm(r + t * w))


# (obstacle id, time of closest approach when the ownship flies the reference line, s)
ENCOUNTERS = {
    "paper-b": [("intruder1", 2000 / 48), ("intruder2", 2100 / 15)],
    "paper-a": [("popup", 100.0)],
    "crossing": [("crosser", 80.0)],
    "climbing-intruder": [("climber", 70.0)],
    "three-intruders": [("head-on", 50.0), ("crossing-left", 85.0),
                        ("converging-behind-right", 120.0)],
}


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_builtin_line_encounters_are_real_conflicts(name: str) -> None:
    s = load_scenario(name)
    ref = s.reference
    assert isinstance(ref, LineReference)
    h, g, v = ref.line_heading_rad, ref.line_flight_path_rad, ref.speed_mps
    v_ref = v * np.array([math.cos(g) * math.cos(h), math.cos(g) * math.sin(h), math.sin(g)])
    by_id = {ob.id: ob for ob in s.obstacles}
    assert set(by_id) == {i for i, _ in ENCOUNTERS[name]}
    for ob_id, t_meet in ENCOUNTERS[name]:
        ob = by_id[ob_id]
        t, d = closest_approach(np.array(ref.start_m), v_ref, np.array(ob.center_m),
                                np.array(ob.velocity_mps))
        assert t == pytest.approx(t_meet, abs=1.0)
        assert d < 0.25 * ob.radius_m               # flying the reference would collide
        assert max(ob.appears_s, 0.0) < t < s.duration_s - 60.0


def test_builtins_are_physically_reasonable() -> None:
    aero = aerosonde()
    for name in BUILTINS:
        s = load_scenario(name)
        assert s.aircraft == aero
        assert s.ownship.speed_mps == s.reference.speed_mps == 30.0
        own = np.array(s.ownship.position_m)
        for ob in s.obstacles:
            # nothing known at t = 0 contains the ownship, with a wide margin
            assert np.linalg.norm(own - np.array(ob.center_m)) > ob.radius_m + 1000.0
            assert np.linalg.norm(ob.velocity_mps) <= 45.0
            assert 100.0 <= ob.radius_m <= 200.0
        # the reference starts where (or, for paper-a, 100 m below where) the ownship is
        start = s.reference.sample(np.array([0.0]))[0][0]
        expected_offset = [0, 0, 100] if name == "paper-a" else [0, 0, 0]
        np.testing.assert_allclose(own - start, expected_offset)


def test_paper_b_is_the_papers_section_v_b() -> None:
    s = load_scenario("paper-b")
    assert s.duration_s == 240.0
    assert s.ownship == OwnshipInitial((0.0, 10.0, 1000.0), 30.0, 0.0, 0.0)
    assert s.reference == LineReference((0.0, 10.0, 1000.0), 0.0, 30.0, 0.0)
    i1, i2 = s.obstacles
    assert (i1.id, i1.center_m, i1.radius_m, i1.appears_s) == ("intruder1", (2000.0, 10.0, 1000.0),
                                                               200.0, 0.0)
    assert (i2.id, i2.center_m, i2.radius_m, i2.appears_s) == ("intruder2", (2100.0, 10.0, 1000.0),
                                                               200.0, 0.0)
    assert i1.velocity_mps == (-18.0, 0.0, 0.0)        # heading pi rad, 18 m/s
    assert i2.velocity_mps == (15.0, 0.0, 0.0)         # heading 0 rad, 15 m/s
    assert math.atan2(i1.velocity_mps[1], i1.velocity_mps[0]) == pytest.approx(math.pi)
    assert s.planner == PlannerSettings(100.0, 0.2, 10.0)


def test_paper_a_pop_up_gives_warning() -> None:
    s = load_scenario("paper-a")
    (ob,) = s.obstacles
    assert ob.appears_s == 60.0 and ob.radius_m == 150.0 and not ob.is_moving
    assert s.reference.cross_track_m(np.array(ob.center_m))[0] == pytest.approx(0.0)
    assert s.ownship.position_m[2] - ob.center_m[2] == 100.0
    ref_at_popup = s.reference.sample(np.array([ob.appears_s]))[0][0]
    gap = np.linalg.norm(np.array(ob.center_m) - ref_at_popup) - ob.radius_m
    assert 900.0 < gap < 1300.0                        # about 30 to 40 s of warning at 30 m/s


def test_waypoint_turn_obstacle_sits_on_the_turn() -> None:
    s = load_scenario("waypoint-turn")
    ref = s.reference
    assert isinstance(ref, WaypointReference)
    np.testing.assert_array_equal(ref.points_m[:3], [[0, 0, 1000], [3000, 0, 1000],
                                                     [3000, 3000, 1000]])
    radius = 30.0**2 / (GRAVITY_MPS2 * math.tan(math.radians(20.0)))
    assert ref.turn_radius_m == pytest.approx(radius)      # the default, about 252 m
    (ob,) = s.obstacles
    assert ob.appears_s == 0.0 and not ob.is_moving and ob.radius_m == 120.0
    # closed form: the fillet is a circle of that radius centred (R, R) inside the corner
    centre = np.array([3000.0 - radius, radius])
    on_arc = abs(np.linalg.norm(np.array(ob.center_m[:2]) - centre) - radius)
    assert on_arc < 0.5 * ob.radius_m
    assert ref.cross_track_m(np.array(ob.center_m))[0] == pytest.approx(on_arc, abs=1e-6)


# ---------------------------------------------------------------------------------------------
# conversions and defaults

def test_defaults_are_applied() -> None:
    data = base()
    data["obstacles"].insert(1, {"id": "named", "center_m": [0, 3000, 1000], "radius_m": 50})
    s = parse_scenario(data)
    assert [ob.id for ob in s.obstacles] == ["obstacle1", "named", "obstacle3"]
    assert all(ob.appears_s == 0.0 for ob in s.obstacles)
    assert s.obstacles[0].velocity_mps == (0.0, 0.0, 0.0)
    assert s.ownship.flight_path_rad == 0.0
    assert s.reference.line_flight_path_rad == 0.0
    assert s.planner == PlannerSettings(horizon_s=100.0, step_s=0.2, replan_s=10.0,
                                        basis="bspline", degree=5, control_points=12)
    assert (s.planner.horizon_steps, s.planner.replan_steps) == (500, 50)
    assert s.description == ""
    assert s.source == "<memory>"
    assert s.aircraft == aerosonde()


def test_planner_extension_keys() -> None:
    data = base()
    data["planner"] = {"basis": "bezier", "degree": 4}
    assert parse_scenario(data).planner.control_points == 5      # bezier: degree + 1
    data["planner"] = {"basis": "bspline", "degree": 3, "control_points": 10, "horizon_s": 60,
                       "step_s": 0.5, "replan_s": 5}
    assert parse_scenario(data).planner == PlannerSettings(60.0, 0.5, 5.0, "bspline", 3, 10)


def test_speed_and_heading_give_the_velocity_vector() -> None:
    data = base()
    data["obstacles"] = [
        {"center_m": [2000, 0, 1000], "speed_mps": 20, "heading_deg": 30, "climb_mps": 2,
         "radius_m": 100},
        {"center_m": [0, 2000, 1000], "speed_mps": 18, "heading_deg": 180, "radius_m": 100},
        {"center_m": [0, -2000, 1000], "speed_mps": 12, "heading_deg": -90, "radius_m": 100},
        {"center_m": [0, 5000, 1000], "velocity_mps": [1, -2, 0.5], "radius_m": 100},
    ]
    a, b, c, d = parse_scenario(data).obstacles
    assert a.velocity_mps == pytest.approx((10.0 * math.sqrt(3.0), 10.0, 2.0), abs=1e-12)
    assert b.velocity_mps == (-18.0, 0.0, 0.0)         # exact at multiples of 90 degrees
    assert c.velocity_mps == (0.0, -12.0, 0.0)
    assert d.velocity_mps == (1.0, -2.0, 0.5)


def test_angles_are_converted_to_radians() -> None:
    data = base()
    data["ownship"].update(heading_deg=45, flight_path_deg=-3)
    data["reference"].update(heading_deg=-30, flight_path_deg=2)
    s = parse_scenario(data)
    assert s.ownship.heading_rad == pytest.approx(math.pi / 4)
    assert s.ownship.flight_path_rad == pytest.approx(-math.pi / 60)
    np.testing.assert_allclose(s.ownship.state(), [0, 0, 1000, -math.pi / 60, math.pi / 4, 30])
    _, vel, _ = s.reference.sample(np.array([1.0]))
    gamma, chi = math.radians(2), math.radians(-30)
    np.testing.assert_allclose(vel[0], 30 * np.array([math.cos(gamma) * math.cos(chi),
                                                      math.cos(gamma) * math.sin(chi),
                                                      math.sin(gamma)]))


def test_aircraft_overrides() -> None:
    data = base()
    data["aircraft"] = {"preset": "aerosonde", "mass_kg": 11.0,
                        "limits": {"bank_deg": [-35, 35], "thrust_n": [0, 25]}}
    a = parse_scenario(data).aircraft
    ref = aerosonde()
    assert a.mass_kg == 11.0 and a.span_m == ref.span_m
    assert a.limits.bank_rad == pytest.approx((-math.radians(35), math.radians(35)))
    assert a.limits.thrust_n == (0.0, 25.0)
    assert a.limits.speed_mps == ref.limits.speed_mps
    again = parse_scenario(scenario_to_dict(parse_scenario(data)))
    assert again.aircraft == a
    assert scenario_to_dict(parse_scenario(base()))["aircraft"] == "aerosonde"


def test_waypoint_reference_and_default_turn_radius() -> None:
    data = base()
    data["reference"] = {"kind": "waypoints", "speed_mps": 25,
                         "points_m": [[0, 0, 1000], [2000, 0, 1000], [2000, 2000, 1050]]}
    ref = parse_scenario(data).reference
    assert isinstance(ref, WaypointReference)
    assert ref.turn_radius_m == pytest.approx(625.0 / (9.81 * math.tan(math.radians(20.0))))
    data["reference"]["turn_radius_m"] = 300
    assert parse_scenario(data).reference.turn_radius_m == 300.0


@pytest.mark.parametrize("seed", range(5))
def test_random_angles_round_trip_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    data = base()
    data["ownship"]["heading_deg"] = float(rng.uniform(-720, 720))
    data["ownship"]["flight_path_deg"] = float(rng.uniform(-14, 14))
    data["reference"]["heading_deg"] = float(rng.uniform(-180, 180))
    data["reference"]["flight_path_deg"] = float(rng.uniform(-14, 14))
    data["aircraft"] = {"preset": "aerosonde",
                        "limits": {"bank_deg": [float(rng.uniform(-40, -20)),
                                                float(rng.uniform(20, 40))]}}
    data["obstacles"][1]["heading_deg"] = float(rng.uniform(-180, 180))
    s = parse_scenario(data)
    assert_field_equal(parse_scenario(scenario_to_dict(s)), s)
    assert_field_equal(parse_scenario(json.loads(json.dumps(scenario_to_dict(s)))), s)


def test_yaml_exponent_file(tmp_path: Path) -> None:
    path = tmp_path / "e.yaml"
    path.write_text(yaml.safe_dump(base()).replace("radius_m: 200", "radius_m: 2e2"))
    assert load_scenario(path).obstacles[0].radius_m == 200.0


def test_programmatic_scenario_is_checked() -> None:
    own = OwnshipInitial((0.0, 0.0, 1000.0), 30.0, 0.0)
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    ob = SphereObstacle((50.0, 0.0, 1000.0), 100.0)
    with pytest.raises(ValueError, match=r"^obstacles\[0\]: expected"):
        Scenario("x", "", 100.0, aerosonde(), own, ref, (ob,))
    later = SphereObstacle((50.0, 0.0, 1000.0), 100.0, appears_s=5.0)
    assert Scenario("x", "", 100.0, aerosonde(), own, ref, [later]).obstacles == (later,)
    with pytest.raises(ValueError, match=r"^replan_s: expected"):
        PlannerSettings(replan_s=0.1)
    with pytest.raises(ValueError, match=r"^speed_mps: expected"):
        OwnshipInitial((0.0, 0.0, 0.0), -1.0, 0.0)


# ---------------------------------------------------------------------------------------------
# errors

def test_error_form() -> None:
    err = ScenarioError("a.yaml", "obstacles[1].radius_m", "a number greater than 0, got -5",
                        line=7)
    assert isinstance(err, ValueError)
    assert str(err) == "a.yaml: obstacles[1].radius_m: expected a number greater than 0, got -5 " \
                       "(line 7)"
    assert (err.source, err.key_path, err.expected, err.line) == \
        ("a.yaml", "obstacles[1].radius_m", "a number greater than 0, got -5", 7)
    copy_ = pickle.loads(pickle.dumps(err))
    assert str(copy_) == str(err) and copy_.key_path == err.key_path
    assert str(ScenarioError("b.json", "", "valid JSON")) == "b.json: expected valid JSON"


def _set(path: tuple[Any, ...], value: Any):
    def mutate(d: dict[str, Any]) -> None:
        for key in path[:-1]:
            d = d[key]
        d[path[-1]] = value
    return mutate


def _drop(path: tuple[Any, ...]):
    def mutate(d: dict[str, Any]) -> None:
        for key in path[:-1]:
            d = d[key]
        del d[path[-1]]
    return mutate


BAD_CASES = {
    "unknown top-level key": (_set(("colour",), "red"), "colour", "unknown key 'colour'"),
    "unknown nested key": (_set(("obstacles", 1, "radius"), 3), "obstacles[1].radius",
                           "unknown key 'radius'"),
    "unknown planner key": (_set(("planner",), {"horizon": 5}), "planner.horizon", "unknown"),
    "string for a number": (_set(("obstacles", 0, "radius_m"), "200"), "obstacles[0].radius_m",
                            "a number"),
    "bool for a number": (_set(("duration_s",), True), "duration_s", "a number"),
    "string in a vector": (_set(("ownship", "position_m"), [0, "0", 1000]),
                           "ownship.position_m[1]", "a number"),
    "short vector": (_set(("reference", "start_m"), [0, 0]), "reference.start_m",
                     "3 numbers"),
    "negative radius": (_set(("obstacles", 0, "radius_m"), -5), "obstacles[0].radius_m",
                        "greater than 0"),
    "zero speed": (_set(("ownship", "speed_mps"), 0), "ownship.speed_mps", "greater than 0"),
    "zero reference speed": (_set(("reference", "speed_mps"), 0), "reference.speed_mps",
                             "greater than 0"),
    "zero duration": (_set(("duration_s",), 0), "duration_s", "greater than 0"),
    "zero step": (_set(("planner",), {"step_s": 0}), "planner.step_s", "greater than 0"),
    "replan shorter than step": (_set(("planner",), {"replan_s": 0.1}), "planner.replan_s",
                                 "at least step_s"),
    "horizon shorter than replan": (_set(("planner",), {"horizon_s": 5}), "planner.horizon_s",
                                    "at least replan_s"),
    "horizon not whole steps": (_set(("planner",), {"horizon_s": 100.1}), "planner.horizon_s",
                                "whole number of steps"),
    "replan not whole steps": (_set(("planner",), {"replan_s": 10.1}), "planner.replan_s",
                               "whole number of steps"),
    "degree too low": (_set(("planner",), {"degree": 2}), "planner.degree", ">= 3"),
    "too few control points": (_set(("planner",), {"basis": "bspline", "degree": 5,
                                                   "control_points": 5}),
                               "planner.control_points", ">= degree + 1"),
    "bezier control points": (_set(("planner",), {"basis": "bezier", "degree": 6,
                                                   "control_points": 9}),
                              "planner.control_points", "degree + 1 = 7"),
    "unknown basis": (_set(("planner",), {"basis": "nurbs"}), "planner.basis", "'bspline'"),
    "float degree": (_set(("planner",), {"degree": 6.0}), "planner.degree", "an integer"),
    "ownship inside obstacle": (_set(("obstacles", 1, "center_m"), [60, 50, 1000]),
                                "obstacles[1]", "contain the ownship"),
    "ownship on an obstacle surface": (_set(("obstacles", 0, "center_m"), [200, 0, 1000]),
                                       "obstacles[0]", "contain the ownship"),
    "missing section": (_drop(("ownship",)), "ownship", "missing"),
    "missing required key": (_drop(("obstacles", 1, "radius_m")), "obstacles[1].radius_m",
                             "missing"),
    "missing reference kind": (_drop(("reference", "kind")), "reference.kind", "missing"),
    "unknown reference kind": (_set(("reference", "kind"), "circle"), "reference.kind",
                               "'line' or 'waypoints'"),
    "unknown preset": (_set(("aircraft",), "cessna"), "aircraft", "aerosonde"),
    "unknown preset in mapping": (_set(("aircraft",), {"preset": "cessna"}), "aircraft.preset",
                                  "aerosonde"),
    "aircraft mapping without preset": (_set(("aircraft",), {"mass_kg": 10}), "aircraft.preset",
                                        "missing"),
    "reversed limits": (_set(("aircraft",), {"preset": "aerosonde",
                                             "limits": {"bank_deg": [30, -30]}}),
                        "aircraft.limits.bank_deg", "low < high"),
    "bank limit past 90": (_set(("aircraft",), {"preset": "aerosonde",
                                                "limits": {"bank_deg": [-95, 30]}}),
                           "aircraft.limits.bank_deg", "(-90, 90)"),
    "negative mass": (_set(("aircraft",), {"preset": "aerosonde", "mass_kg": -1}),
                      "aircraft.mass_kg", "greater than 0"),
    "ownship faster than the aircraft": (_set(("ownship", "speed_mps"), 40), "ownship.speed_mps",
                                         "within the aircraft's limits"),
    "format 2": (_set(("format",), 2), "format", "1"),
    "missing format": (_drop(("format",)), "format", "missing"),
    "duplicate ids": (_set(("obstacles", 1, "id"), "obstacle1"), "obstacles[1].id", "unique"),
    # obstacles[1] has speed_mps + heading_deg already
    "velocity and speed": (_set(("obstacles", 1, "velocity_mps"), [1, 0, 0]),
                           "obstacles[1].speed_mps", "not both"),
    "speed without heading": (_drop(("obstacles", 1, "heading_deg")), "obstacles[1].heading_deg",
                              "together with speed_mps"),
    "obstacles not a list": (_set(("obstacles",), {"a": 1}), "obstacles", "a list"),
    "empty name": (_set(("name",), ""), "name", "non-empty"),
    "turn radius too tight": (_set(("reference",), {"kind": "waypoints", "speed_mps": 30,
                                                    "turn_radius_m": 100,
                                                    "points_m": [[0, 0, 1000], [2000, 0, 1000],
                                                                 [2000, 2000, 1000]]}),
                              "reference.turn_radius_m", "tightest turn"),
    "path reversal": (_set(("reference",), {"kind": "waypoints", "speed_mps": 30,
                                            "points_m": [[0, 0, 1000], [2000, 0, 1000],
                                                         [0, 0, 1000]]}),
                      "reference.points_m", "reverses"),       # raised by WaypointReference
    "coincident waypoints": (_set(("reference",), {"kind": "waypoints", "speed_mps": 30,
                                                   "points_m": [[0, 0, 1000], [0, 0, 1000]]}),
                             "reference.points_m[1]", "different"),
    # second edition: every new key validated at load
    "negative sigma": (_set(("surveillance",), {"position_sigma_m": -1}),
                       "surveillance.position_sigma_m", ">= 0"),
    "dropout of one": (_set(("surveillance",), {"dropout_probability": 1.0}),
                       "surveillance.dropout_probability", "less than 1"),
    "zero update": (_set(("surveillance",), {"update_s": 0}), "surveillance.update_s",
                    "greater than 0"),
    "unknown turbulence": (_set(("wind",), {"turbulence": "extreme"}), "wind.turbulence",
                           "'severe'"),
    "wind of two numbers": (_set(("wind",), {"velocity_mps": [3, 4]}), "wind.velocity_mps",
                            "3 numbers"),
    "negative wind seed": (_set(("wind",), {"seed": -1}), "wind.seed", ">= 0"),
    "rules not a bool": (_set(("rules",), {"right_of_way": "yes"}), "rules.right_of_way",
                         "true or false"),
    "zero-length manoeuvre": (_set(("obstacles", 1, "manoeuvres"),
                                   [{"start_s": 5, "duration_s": 0, "turn_rate_deg_s": 3}]),
                              "obstacles[1].manoeuvres[0].duration_s", "greater than 0"),
    "manoeuvre to a negative speed": (_set(("obstacles", 1, "manoeuvres"),
                                           [{"start_s": 0, "duration_s": 30, "accel_mps2": -1}]),
                                      "obstacles[1].manoeuvres", "speed >= 0"),
    "unknown manoeuvre key": (_set(("obstacles", 1, "manoeuvres"),
                                   [{"start_s": 0, "duration_s": 3, "turn_rate": 3}]),
                              "obstacles[1].manoeuvres[0].turn_rate", "known key"),
    "track and centre": (_set(("obstacles", 1, "track_csv"), "x.csv"),
                         "obstacles[1].center_m", "track_csv"),
    "missing track file": (lambda d: d["obstacles"].__setitem__(
        1, {"track_csv": "nowhere.csv", "radius_m": 50}),
        "obstacles[1].track_csv", "does not exist"),
    "traffic without radius": (_set(("traffic",), [{
        "id": "uav2", "start": {"position_m": [4000, 0, 1000], "speed_mps": 30,
                                "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4000, 0, 1000], "heading_deg": 180,
                      "speed_mps": 30}}]), "traffic[0].radius_m", "required"),
    "traffic too fast": (_set(("traffic",), [{
        "id": "uav2", "start": {"position_m": [4000, 0, 1000], "speed_mps": 60,
                                "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4000, 0, 1000], "heading_deg": 180,
                      "speed_mps": 30}, "radius_m": 150}]), "traffic[0].start.speed_mps",
        "within the aircraft's limits"),
    "traffic id taken": (_set(("traffic",), [{
        "id": "obstacle1", "start": {"position_m": [4000, 0, 1000], "speed_mps": 30,
                                     "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4000, 0, 1000], "heading_deg": 180,
                      "speed_mps": 30}, "radius_m": 150}]), "traffic[0].id", "unique"),
    "reserved id": (_set(("obstacles", 0, "id"), "ownship"), "obstacles[0].id", "'ownship'"),
    "acceleration of a static obstacle": (_set(("obstacles", 0, "manoeuvres"), [
        {"start_s": 0, "duration_s": 5, "accel_mps2": 2}]), "obstacles[0].manoeuvres[0].accel_mps2",
        "no heading to accelerate along"),
    "id with a path separator": (_set(("obstacles", 0, "id"), "uav/2"), "obstacles[0].id",
                                 "an id without /"),
    "id with a line break": (_set(("obstacles", 0, "id"), "a\nb"), "obstacles[0].id",
                             "control characters"),
    "traffic id with a path": (_set(("traffic",), [{
        "id": "../x", "start": {"position_m": [4000, 0, 1000], "speed_mps": 30,
                                "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4000, 0, 1000], "heading_deg": 180,
                      "speed_mps": 30}, "radius_m": 150}]), "traffic[0].id",
        "trajectory-<id>.csv"),
    "traffic on top of the ownship": (_set(("traffic",), [{
        "id": "uav2", "start": {"position_m": [100, 0, 1000], "speed_mps": 30,
                                "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [100, 0, 1000], "heading_deg": 180,
                      "speed_mps": 30}, "radius_m": 150}]), "traffic[0].start.position_m",
        "at least radius_m"),
    "absurd duration": (_set(("duration_s",), 1e12), "duration_s", "at most 1000000 output"),
    "position far outside a local frame": (_set(("ownship", "position_m"), [1e300, 0, 1000]),
                                           "ownship.position_m", "within 1e+08 m"),
    "obstacle far outside a local frame": (_set(("obstacles", 0, "center_m"), [0, -2e8, 0]),
                                           "obstacles[0].center_m", "within 1e+08 m"),
    "certain dropout": (_set(("surveillance",), {"dropout_probability": 1.0}),
                        "surveillance.dropout_probability", "a number less than 1, got 1"),
    "duration below one step": (_set(("duration_s",), 1e-9), "duration_s",
                                "at least one output step"),
    "absurd horizon": (_set(("planner",), {"horizon_s": 1e9, "replan_s": 10}),
                       "planner.horizon_s", "at most 100000 steps"),
    "absurd control points": (_set(("planner",), {"control_points": 100000}),
                              "planner.control_points", "at most 200"),
    "absurd obstacle count": (_set(("obstacles",), [{"center_m": [5000 + 10 * i, 0, 1000],
                                                     "radius_m": 1} for i in range(40000)]),
                              "obstacles", "obstacle samples"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_values_are_rejected_with_file_and_key_path(case: str, tmp_path: Path) -> None:
    mutate, key_path, fragment = BAD_CASES[case]
    data = base()
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.source == str(path)
    assert err.key_path == key_path
    if err.problem is not None:       # an unknown key says so, not "expected"
        assert err.problem.startswith("unknown key")
        assert str(err).startswith(f"{path}: {key_path}: unknown key")
    else:
        assert str(err).startswith(f"{path}: {key_path}: expected ")
    assert fragment in err.expected
    assert "\n" not in str(err)
    # the same data in memory gives the same key path
    with pytest.raises(ScenarioError) as again:
        parse_scenario(data, "mem")
    assert again.value.key_path == key_path and again.value.source == "mem"


def _yaml_text() -> str:
    return yaml.safe_dump(base(), sort_keys=False)


@pytest.mark.parametrize("literal, shown", [(".nan", "nan"), (".NaN", "nan"), (".inf", "inf"),
                                            ("-.inf", "-inf")])
def test_non_finite_yaml_numbers(literal: str, shown: str, tmp_path: Path) -> None:
    text = _yaml_text()
    assert text.count("radius_m: 200") == 1
    path = tmp_path / "nan.yaml"
    path.write_text(text.replace("radius_m: 200", f"radius_m: {literal}"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == "obstacles[0].radius_m"
    assert f"a finite number, got {shown}" in str(info.value)
    line = next(i for i, row in enumerate(path.read_text().splitlines(), 1) if literal in row)
    assert info.value.line == line and str(info.value).endswith(f"(line {line})")


def test_nan_in_memory() -> None:
    data = base()
    data["ownship"]["position_m"][2] = math.nan
    with pytest.raises(ScenarioError, match=r"^<memory>: ownship\.position_m\[2\]: expected a "
                                            r"finite number"):
        parse_scenario(data)


def test_broken_yaml_reports_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("format: 1\nname: x\nownship:\n  speed_mps: 30\n  heading_deg: [0, 1\n"
                    "reference: {}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.key_path == "" and err.line is not None
    assert str(err).startswith(f"{path}: expected valid YAML")
    assert f"line {err.line}" in str(err)
    path.write_text("format: 1\nname: x\n  duration_s: 3\n")
    with pytest.raises(ScenarioError, match=r"valid YAML.*\(line 3, column \d+\)"):
        load_scenario(path)


def test_duplicate_yaml_key_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text(_yaml_text().replace("  speed_mps: 30\n", "  speed_mps: 30\n  speed_mps: 31\n",
                                         1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == "ownship.speed_mps"
    assert "repeated" in info.value.expected


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(missing)
    assert str(info.value).startswith(f"{missing}: expected an existing scenario file")
    with pytest.raises(ScenarioError, match=r"built-in scenario name .*paper-b"):
        load_scenario("paper-z")


@pytest.mark.parametrize("text, found", [("- 1\n- 2\n", "a list"), ("", "an empty document"),
                                         ("just text\n", "the string")])
def test_top_level_must_be_a_mapping(text: str, found: str, tmp_path: Path) -> None:
    path = tmp_path / "top.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == ""
    assert "mapping" in info.value.expected and found in info.value.expected


def test_json_file_with_a_bad_value(tmp_path: Path) -> None:
    data = base()
    data["obstacles"][1]["radius_m"] = -3
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: obstacles[1].radius_m: expected a number "
                                      "greater than 0, got -3")
    path.write_text(json.dumps(data).replace("-3", "NaN"))
    with pytest.raises(ScenarioError, match=r"obstacles\[1\]\.radius_m: expected a finite"):
        load_scenario(path)


def test_broken_and_duplicate_json(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"format": 1,\n "name": }')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.line == 2 and "valid JSON" in info.value.expected
    path.write_text('{"format": 1, "ownship": {"speed_mps": 1, "speed_mps": 2}}')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == "ownship.speed_mps"


def test_documented_example_parses() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenario-format.md").read_text()
    block = doc.split("## Example", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    s = parse_scenario(yaml.safe_load(block), "docs")
    paper = load_scenario("paper-b")
    assert s.obstacles == paper.obstacles
    assert (s.ownship, s.reference, s.planner) == (paper.ownship, paper.reference, paper.planner)


# ---------------------------------------------------------------------------------------------
# second edition: misspellings, track files, round trips


def test_a_misspelled_required_key_is_reported_as_unknown_with_a_suggestion(tmp_path):
    data = base()
    data["ownship"]["sped_mps"] = data["ownship"].pop("speed_mps")
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.key_path == "ownship.sped_mps"
    assert err.suggestion == "speed_mps"
    assert str(err).startswith(f"{path}: ownship.sped_mps: unknown key; did you mean "
                               "speed_mps?")
    assert "missing" not in str(err)


@pytest.mark.parametrize(("section", "typo", "meant"), [
    ("wind", "speed_mps", "velocity_mps"),  # (difflib alone: "seed")
    ("ownship", "heading", "heading_deg"),
    ("planner", "horizon_m", "horizon_s"),  # (no key in metres alike: the name decides)
])
def test_an_unknown_key_is_matched_by_its_unit_first(tmp_path, section, typo, meant):
    data = base()
    data.setdefault(section, {})[typo] = 1.0
    path = tmp_path / "unit.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == f"{section}.{typo}"
    assert info.value.suggestion == meant


def test_structured_errors_carry_key_and_expectation_from_the_settings():
    from splinecas.scenario import SettingError

    with pytest.raises(SettingError) as info:
        PlannerSettings(horizon_s=100.0, step_s=0.2, replan_s=0.3)
    assert info.value.key == "replan_s" and "whole number of steps" in info.value.expected
    data = base()
    data["planner"] = {"replan_s": 0.3}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "mem")
    assert err.value.key_path == "planner.replan_s"
    assert err.value.expected == info.value.expected      # one rule, one text


def test_planner_defaults_live_in_one_place():
    data = base()
    data["planner"] = {"basis": "bezier", "degree": 6}
    assert parse_scenario(data).planner == PlannerSettings(basis="bezier", degree=6)
    assert parse_scenario(data).planner.control_points == 7
    assert parse_scenario(base()).planner == PlannerSettings()
    assert PlannerSettings().control_points == 12


def _track(tmp_path, text):
    (tmp_path / "tracks").mkdir(exist_ok=True)
    (tmp_path / "tracks" / "t.csv").write_text(text, encoding="utf-8")
    data = base()
    data["obstacles"][1] = {"id": "rec", "track_csv": "tracks/t.csv", "radius_m": 100}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_track_csv_is_read_relative_to_the_scenario_file(tmp_path, monkeypatch):
    path = _track(tmp_path, "t_s,x_m,y_m,z_m\n0,3000,500,1000\n10,3000,600,1000\n"
                            "20,2900,700,1010\n")
    monkeypatch.chdir("/")
    scenario = load_scenario(path)
    motion = scenario.obstacle_motions()[1]
    assert isinstance(motion, RecordedTrack)
    assert np.allclose(motion.position_at(15.0), [2950, 650, 1005])
    assert scenario.obstacles[1].center_m == (3000.0, 500.0, 1000.0)
    assert scenario.obstacles[1].velocity_mps == (0.0, 10.0, 0.0)
    back = scenario_to_dict(scenario)
    assert back["obstacles"][1]["track_csv"] == "tracks/t.csv"
    assert parse_scenario(back, str(path)) == scenario


@pytest.mark.parametrize("text", [
    "x_m,y_m,z_m,t_s\n1,2,3,0\n4,5,6,5\n",                                # columns by name
    ",t_s,x_m,y_m,z_m,callsign\n0,0,1,2,3,\"AB,12\"\n1,5,4,5,6,\"AB,12\"\n",  # index, quotes
    "\ufefft_s, x_m, y_m, z_m\r\n0, 1, 2, 3\r\n\r\n5, 4, 5, 6\r\n",         # BOM, spaces, CRLF
])
def test_a_track_csv_as_spreadsheets_and_pandas_write_it_is_read(tmp_path, text):
    path = _track(tmp_path, text)
    track = load_scenario(path).motions[1]
    assert np.array_equal(track.t_s, [0.0, 5.0])
    assert np.array_equal(track.position_m, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize(("text", "fragment"), [
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n", "at least 2 rows"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n5,1,2,3\n4,1,2,3\n", "strictly increasing"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n5,1,nan,3\n", "finite"),
    ("t,x,y,z\n0,1,2,3\n5,1,2,3\n", "header"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n5,1,2\n", "4 cells on line 3"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n5,1,abc,3\n", "numbers for t_s,x_m,y_m,z_m on line 3"),
    ("t_s,x_m,x_m,z_m\n0,1,2,3\n5,1,2,3\n", "(x_m twice; no y_m)"),
    ("# a comment\nt_s,x_m,y_m,z_m\n0,1,2,3\n5,1,2,3\n", "no t_s, x_m, y_m, z_m"),
    ("t_s,x_m,y_m,z_m\n\n0,1,2,3\n\n5,1,2,3\n5,1,2,3\n", "but line 6 does not come"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n5,1e300,2,3\n", "within 1e+08 m of the origin"),
])
def test_a_bad_track_csv_is_rejected_before_anything_runs(tmp_path, text, fragment):
    path = _track(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key_path == "obstacles[1].track_csv"
    assert fragment in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).startswith(str(path))


def test_second_edition_round_trip():
    data = base()
    data["obstacles"][1]["manoeuvres"] = [{"start_s": 5, "duration_s": 10,
                                           "turn_rate_deg_s": 3, "climb_mps": 1}]
    data["surveillance"] = {"update_s": 1, "position_sigma_m": 15, "altitude_sigma_m": 10,
                            "velocity_sigma_mps": 1.5, "latency_s": 0.5, "range_m": 8000,
                            "dropout_probability": 0.05, "seed": 7}
    data["wind"] = {"velocity_mps": [0.5, -4, 0], "turbulence": "light", "seed": 3}
    data["rules"] = {"right_of_way": True}
    data["traffic"] = [{"id": "uav2", "aircraft": "aerosonde",
                        "start": {"position_m": [4000, 0, 1000], "speed_mps": 30,
                                  "heading_deg": 180},
                        "reference": {"kind": "line", "start_m": [4000, 0, 1000],
                                      "heading_deg": 180, "speed_mps": 30},
                        "radius_m": 150}]
    scenario = parse_scenario(data)
    assert scenario.surveillance.latency_s == 0.5 and scenario.wind.turbulence == "light"
    assert scenario.right_of_way and scenario.traffic[0].id == "uav2"
    assert scenario.motions[1].manoeuvres[0].turn_rate_rad_s == pytest.approx(math.radians(3))
    again = parse_scenario(json.loads(json.dumps(scenario_to_dict(scenario))))
    assert_field_equal(scenario, again)


def test_old_files_have_none_of_the_new_sections():
    scenario = parse_scenario(base())
    assert scenario.motions == () and scenario.traffic == ()
    assert scenario.surveillance is None and scenario.wind is None
    assert not scenario.right_of_way
    assert set(scenario_to_dict(scenario)) == {"format", "name", "description", "duration_s",
                                               "aircraft", "ownship", "reference", "obstacles",
                                               "planner"}


# ---------------------------------------------------------------------------------------------
# YAML as YAML 1.2 reads it, nulls, keys that are not names

YAML_TEXT = """\
format: 1
name: yaml-rules
duration_s: {duration}
aircraft: aerosonde
ownship: {{position_m: [0, 0, 1000], speed_mps: 30, heading_deg: {heading}}}
reference: {{kind: line, start_m: [0, 0, 1000], heading_deg: {heading}, speed_mps: 30}}
{extra}"""


def _yaml(tmp_path: Path, heading: str = "0", duration: str = "60", extra: str = "") -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(YAML_TEXT.format(heading=heading, duration=duration, extra=extra),
                    encoding="utf-8")
    return path


@pytest.mark.parametrize(("text", "degrees"), [("045", 45.0), ("010", 10.0), ("0270", 270.0),
                                               ("090", 90.0), ("4_5", 45.0), ("0x2D", 45.0)])
def test_zero_padded_headings_are_decimal_not_octal(tmp_path, text, degrees):
    s = load_scenario(_yaml(tmp_path, heading=text))
    assert s.ownship.heading_rad == pytest.approx(math.radians(degrees), abs=1e-15)


def test_base_60_is_not_a_number_and_yes_no_on_off_are_not_booleans(tmp_path):
    with pytest.raises(ScenarioError, match=r"duration_s: expected a number, got the string "
                                            r"'1:30'"):
        load_scenario(_yaml(tmp_path, duration="1:30"))
    with pytest.raises(ScenarioError, match=r"rules.right_of_way: expected true or false, got "
                                            r"the string 'yes'"):
        load_scenario(_yaml(tmp_path, extra="rules: {right_of_way: yes}\n"))
    assert load_scenario(_yaml(tmp_path, extra="rules: {right_of_way: True}\n")).right_of_way
    obstacle = "obstacles:\n  - {id: no, center_m: [3000, 0, 1000], radius_m: 100}\n"
    assert load_scenario(_yaml(tmp_path, extra=obstacle)).obstacles[0].id == "no"


@pytest.mark.parametrize("entry", ["{id: a, center_m: [3000, 0, 1000], radius_m: 5, 2000: 1}",
                                   "{1: 2}", "{id: a, center_m: [3000, 0, 1000], radius_m: 5, "
                                             "~: 1}"])
def test_a_key_that_is_not_a_name_is_one_error_not_a_hang(tmp_path, entry):
    with pytest.raises(ScenarioError) as info:
        load_scenario(_yaml(tmp_path, extra=f"obstacles:\n  - {entry}\n"))
    assert info.value.key_path == "obstacles[0]" and info.value.line == 8
    assert "expected keys that are names, got the key" in str(info.value)


def test_an_optional_key_written_as_null_or_left_empty_is_its_default(tmp_path):
    extra = ("description:\n"
             "obstacles:\n  - {center_m: [3000, 0, 1000], radius_m: 100, appears_s: null,\n"
             "     manoeuvres: [{start_s: 5, duration_s: 10, turn_rate_deg_s: ~}]}\n"
             "surveillance: {update_s: null, latency_s: ~, seed: null}\n"
             "wind: {velocity_mps: null, turbulence: null, seed: null}\n"
             "rules: {right_of_way: null}\n")
    s = load_scenario(_yaml(tmp_path, extra=extra))
    assert s.description == "" and s.obstacles[0].appears_s == 0.0
    assert s.right_of_way is False
    assert s.wind is not None and list(s.wind.velocity_mps) == [0.0, 0.0, 0.0]
    assert s.surveillance is not None and s.surveillance.update_s == 1.0
    # a required key stays required
    with pytest.raises(ScenarioError, match=r"duration_s: expected a number, got null"):
        load_scenario(_yaml(tmp_path, duration="null"))


def test_a_trailing_empty_document_is_accepted_a_second_scenario_is_not(tmp_path):
    path = _yaml(tmp_path, extra="---\n")
    assert load_scenario(path).name == "yaml-rules"
    path.write_text(path.read_text() + "name: other\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="found another document"):
        load_scenario(path)
