"""Scenario files (format 1): validation, conversion to SI dataclasses, built-in scenarios.

A scenario file (YAML or JSON, see ``docs/scenario-format.md``) is checked once, before
anything runs, by pydantic models (unknown keys, missing keys, wrong types, non-finite numbers)
and then by the domain constructors and the cross checks of this module (impossible values).
Every problem is reported as one :class:`ScenarioError` naming the file, the key path and what
was expected, e.g.::

    my.yaml: obstacles[1].radius_m: expected a number greater than 0, got -5 (line 23)

Files use degrees and unit-suffixed keys; the dataclasses returned use SI units and radians.
:func:`scenario_to_dict` is the inverse of :func:`parse_scenario`, so that generated scenarios
can be written to files and read back unchanged.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ._checks import (
    LOCAL_FRAME,
    MAX_OBSTACLE_SAMPLES,
    MAX_STEPS,
    id_problem,
    in_local_frame,
    planner_size_problem,
)
from .aircraft import GRAVITY_MPS2, AircraftLimits, AircraftParams, get_preset, preset_names
from .obstacles import SphereObstacle
from .reference import LineReference, Reference, WaypointReference
from .world.motion import IntruderMotion, Manoeuvre, Motion, RecordedTrack, TrackFileError
from .world.surveillance import SurveillanceSettings
from .world.traffic import TrafficAircraft, pair_radius_m
from .world.wind import TURBULENCE_LEVELS, WindSettings

__all__ = [
    "FORMAT_VERSION",
    "OwnshipInitial",
    "PlannerSettings",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "SettingError",
    "builtin_scenario_names",
    "default_turn_radius_m",
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
    "scenario_warnings",
]

FORMAT_VERSION = 1
"""The scenario-file format this module reads and writes."""

DEFAULT_TURN_BANK_DEG = 20.0
"""Bank angle that sets the default waypoint fillet radius ``V^2 / (g tan(20 deg))``, deg."""

_FILE_SUFFIXES = (".yaml", ".yml", ".json")
_BUILTIN_PREFIX = "builtin:"
_BASES = ("bezier", "bspline")


# ---------------------------------------------------------------------------------------------
# the error

class ScenarioError(ValueError):
    """A scenario that cannot be used, with where and what.

    Parameters
    ----------
    source : str
        The file path, ``"builtin:<name>"`` or ``"<memory>"``.
    key_path : str
        Dotted key path of the offending value, e.g. ``"obstacles[1].radius_m"``; empty for
        problems with the file as a whole (missing file, broken YAML, top level not a mapping).
    expected : str
        What was expected, usually followed by what was found (``"a number greater than 0,
        got -5"``).
    line : int, optional
        1-based line in the file, when known (YAML files).
    column : int, optional
        1-based column, when known (syntax errors).
    problem : str, optional
        What is wrong when it is not a value (``"unknown key"``); the message then reads
        ``KEY.PATH: PROBLEM`` instead of ``KEY.PATH: expected EXPECTED``.
    suggestion : str, optional
        The known key closest to a misspelled one.

    Notes
    -----
    ``str(error)`` is one line: ``SOURCE: KEY.PATH: expected EXPECTED`` followed by
    ``(line L)`` when the line is known; without a key path it is ``SOURCE: expected ...``.
    An unknown key reads ``SOURCE: KEY.PATH: unknown key; did you mean SUGGESTION?``.
    """

    def __init__(self, source: str, key_path: str, expected: str, line: int | None = None,
                 column: int | None = None, problem: str | None = None,
                 suggestion: str | None = None) -> None:
        self.source = source
        self.key_path = key_path
        self.expected = expected
        self.line = line
        self.column = column
        self.problem = problem
        self.suggestion = suggestion
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.source}: {self.key_path}" if self.key_path else self.source
        if self.problem is not None:
            text = f"{where}: {self.problem}"
        else:
            text = f"{where}: expected {self.expected}"
        if self.line is not None:
            text += f" (line {self.line}" + (f", column {self.column})" if self.column else ")")
        return " ".join(text.split())          # always one line

    def __str__(self) -> str:
        return self._text()

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.source, self.key_path, self.expected, self.line, self.column,
                             self.problem, self.suggestion))


class SettingError(ValueError):
    """A value the scenario's dataclasses do not accept, as ``key`` and ``expected``.

    Raised by the constructors of this module (``PlannerSettings``, ``OwnshipInitial``,
    ``Scenario``); the parser turns it into a :class:`ScenarioError` by reading the two
    fields (no message parsing).

    Parameters
    ----------
    key : str
        Key path relative to the object being built (``"replan_s"``, ``"obstacles[2]"``).
    expected : str
        What was expected, and what was found.
    """

    def __init__(self, key: str, expected: str) -> None:
        self.key = key
        self.expected = expected
        super().__init__(f"{key}: expected {expected}" if key else f"expected {expected}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.key, self.expected))


# ---------------------------------------------------------------------------------------------
# small validation helpers for the dataclasses

def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value):
        raise SettingError(name, f"a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value: Any) -> float:
    out = _finite(name, value)
    if not out > 0.0:
        raise SettingError(name, f"a number greater than 0, got {value!r}")
    return out


def _vector3(name: str, value: Any) -> tuple[float, float, float]:
    try:
        items = tuple(value)
    except TypeError:
        items = ()
    if len(items) != 3 or isinstance(value, str):
        raise SettingError(name, f"3 finite numbers [x, y, z], got {value!r}")
    x, y, z = (_finite(name, v) for v in items)
    return x, y, z


def _integer(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise SettingError(name, f"an integer, got {value!r}")
    return int(value)


def _fmt(value: float) -> str:
    """A short rendering of a number for messages."""
    return f"{value:.6g}"


# ---------------------------------------------------------------------------------------------
# the dataclasses

@dataclass(frozen=True)
class OwnshipInitial:
    """The ownship's state at t = 0 s.

    Parameters
    ----------
    position_m : tuple of 3 floats
        Position ``(x, y, z)``, m (``z`` altitude, positive up).
    speed_mps : float
        Airspeed, m/s (positive).
    heading_rad : float
        Heading from the +x axis towards the +y axis, rad (any finite value, not wrapped).
    flight_path_rad : float, optional
        Flight-path angle, rad, ``|flight_path_rad| < pi/2`` (default 0: level).
    """

    position_m: tuple[float, float, float]
    speed_mps: float
    heading_rad: float
    flight_path_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vector3("position_m", self.position_m))
        object.__setattr__(self, "speed_mps", _positive("speed_mps", self.speed_mps))
        object.__setattr__(self, "heading_rad", _finite("heading_rad", self.heading_rad))
        gamma = _finite("flight_path_rad", self.flight_path_rad)
        if not abs(gamma) < 0.5 * math.pi:
            raise SettingError("flight_path_rad", f"an angle inside (-pi/2, pi/2), "
                             f"got {self.flight_path_rad!r}")
        object.__setattr__(self, "flight_path_rad", gamma)

    def state(self) -> NDArray[np.float64]:
        """The state vector ``[x, y, z, gamma, chi, V]`` (m, m, m, rad, rad, m/s), shape (6,)."""
        return np.array([*self.position_m, self.flight_path_rad, self.heading_rad,
                         self.speed_mps], dtype=float)


@dataclass(frozen=True)
class PlannerSettings:
    """Receding-horizon settings (defaults: the paper's values and a degree-6 Bezier profile).

    Parameters
    ----------
    horizon_s : float, optional
        Planning horizon ``t_h``, s; a whole number of steps (default 100).
    step_s : float, optional
        Sampling step ``t_s``, s (default 0.2).
    replan_s : float, optional
        Time between replans, s; a whole number of steps with
        ``step_s <= replan_s <= horizon_s`` (default 10).
    basis : {"bspline", "bezier"}, optional
        Velocity-profile basis (default ``"bspline"``, a clamped uniform B-spline; the paper's
        is ``"bezier"`` with degree 6).
    degree : int, optional
        Polynomial degree of the basis, ``>= 3`` (default 5).
    control_points : int or None, optional
        Number of control points per axis, ``>= degree + 1``; exactly ``degree + 1`` for
        ``"bezier"``. None (default): ``max(12, degree + 1)`` for a B-spline, ``degree + 1``
        for a Bezier.
    schedule_slip_m : float, False or None, optional
        How far behind its timed reference the aircraft may be left to make up, m (positive):
        once it is farther behind, the schedule slips (the reference is delayed) so that the
        planner never asks for more than this (``docs/schedule.md``). False: a timed
        schedule that never slips. None (default): the closed loop's default
        (:func:`splinecas.simulation.schedule_slip_m`).

    Notes
    -----
    This class is the one place where the file's planner settings get their defaults and
    their rules: the file schema only checks types and reads missing keys as these defaults.
    """

    horizon_s: float = 100.0
    step_s: float = 0.2
    replan_s: float = 10.0
    basis: str = "bspline"
    degree: int = 5
    control_points: int | None = None
    schedule_slip_m: float | bool | None = None

    def __post_init__(self) -> None:
        slip = self.schedule_slip_m
        if slip is not None and slip is not False:
            if (isinstance(slip, bool) or not isinstance(slip, (int, float))
                    or not math.isfinite(slip) or slip <= 0):
                raise SettingError("schedule_slip_m", f"a distance > 0 in m, or false (a "
                                   f"schedule that never slips), got {_show(slip)}")
            object.__setattr__(self, "schedule_slip_m", float(slip))
        if self.control_points is None:
            degree = _integer("degree", self.degree)
            object.__setattr__(self, "control_points",
                               degree + 1 if self.basis == "bezier" else max(12, degree + 1))
        for name in ("horizon_s", "step_s", "replan_s"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.replan_s < self.step_s:
            raise SettingError("replan_s", f"at least step_s = {_fmt(self.step_s)} s, "
                             f"got {_fmt(self.replan_s)}")
        if self.horizon_s < self.replan_s:
            raise SettingError("horizon_s", f"at least replan_s = {_fmt(self.replan_s)} s, "
                             f"got {_fmt(self.horizon_s)}")
        # the horizon's size before its whole number of steps: 1e9 s is too long, not a fraction
        if problem := planner_size_problem(self.horizon_s, self.step_s):
            raise SettingError(*problem)
        for name in ("horizon_s", "replan_s"):
            steps = getattr(self, name) / self.step_s
            if abs(steps - round(steps)) > 1e-9:
                raise SettingError(name, f"a whole number of steps of step_s = "
                                 f"{_fmt(self.step_s)} s, got {_fmt(getattr(self, name))} s "
                                 f"({steps:.6g} steps)")
        if self.basis not in _BASES:
            raise SettingError("basis", f"'bezier' or 'bspline', got {self.basis!r}")
        degree = _integer("degree", self.degree)
        if degree < 3:
            raise SettingError("degree", f"an integer >= 3, got {degree}")
        points = _integer("control_points", self.control_points)
        if points < degree + 1:
            raise SettingError("control_points", f"an integer >= degree + 1 = {degree + 1}, "
                             f"got {points}")
        if self.basis == "bezier" and points != degree + 1:
            raise SettingError("control_points", f"degree + 1 = {degree + 1} for basis "
                             f"'bezier' (one polynomial piece), got {points}")
        if problem := planner_size_problem(self.horizon_s, self.step_s, points):
            raise SettingError(*problem)
        object.__setattr__(self, "degree", degree)
        object.__setattr__(self, "control_points", points)

    @property
    def horizon_steps(self) -> int:
        """Number of steps in the horizon, ``horizon_s / step_s``."""
        return round(self.horizon_s / self.step_s)

    @property
    def replan_steps(self) -> int:
        """Number of steps between replans, ``replan_s / step_s``."""
        return round(self.replan_s / self.step_s)


def _speed_within(limits: AircraftLimits, speed: float) -> bool:
    return limits.speed_mps[0] <= speed <= limits.speed_mps[1]


def _scenario_problem(s: Scenario) -> tuple[str, str] | None:
    """The first cross-field problem of a scenario as ``(key path, expected)``, or None."""
    limits = s.aircraft.limits
    lo, hi = limits.speed_mps
    if not _speed_within(limits, s.ownship.speed_mps):
        return ("ownship.speed_mps", f"a speed within the aircraft's limits [{_fmt(lo)}, "
                f"{_fmt(hi)}] m/s, got {_fmt(s.ownship.speed_mps)}")
    g_lo, g_hi = limits.flight_path_rad
    if not g_lo <= s.ownship.flight_path_rad <= g_hi:
        return ("ownship.flight_path_deg", f"an angle within the aircraft's limits "
                f"[{_fmt(math.degrees(g_lo))}, {_fmt(math.degrees(g_hi))}] deg, got "
                f"{_fmt(math.degrees(s.ownship.flight_path_rad))}")
    if not _speed_within(limits, s.reference.speed_mps):
        return ("reference.speed_mps", f"a speed within the aircraft's limits [{_fmt(lo)}, "
                f"{_fmt(hi)}] m/s, got {_fmt(s.reference.speed_mps)}")
    first_use: dict[str, str] = {}
    named = [(f"obstacles[{i}]", ob.id) for i, ob in enumerate(s.obstacles)]
    named += [(f"traffic[{i}]", tr.id) for i, tr in enumerate(s.traffic)]
    for where, ident in named:
        if ident == "ownship":
            return (f"{where}.id", "an id other than 'ownship' (the name the traffic aircraft "
                    "use for the ownship)")
        if ident in first_use:
            return (f"{where}.id", f"a unique id, {ident!r} is already used by "
                    f"{first_use[ident]}")
        first_use[ident] = where
    flyers = [("the ownship", "", np.asarray(s.ownship.position_m), None)]
    flyers += [(f"traffic[{i}] ({tr.id})", f"traffic[{i}]", np.asarray(tr.position_m),
                tr.radius_m) for i, tr in enumerate(s.traffic)]
    for name, _where, pos, _ in flyers:
        for i, ob in enumerate(s.obstacles):
            if ob.appears_s > 0.0:
                continue
            distance = float(np.linalg.norm(pos - np.asarray(ob.center_m)))
            if distance <= ob.radius_m:
                return (f"obstacles[{i}]", f"a protection zone that does not contain {name} at "
                        f"t = 0 s: it is {_fmt(distance)} m from center_m, radius_m is "
                        f"{_fmt(ob.radius_m)}")
    for a in range(len(flyers)):
        for b in range(a + 1, len(flyers)):
            radius = pair_radius_m(flyers[a][3], flyers[b][3])
            distance = float(np.linalg.norm(flyers[a][2] - flyers[b][2]))
            if distance <= radius:
                return (f"{flyers[b][1]}.start.position_m", f"a start at least radius_m = "
                        f"{_fmt(radius)} m from {flyers[a][0]}, got {_fmt(distance)} m")
    return None


def _reference_directions(reference: Reference) -> list[tuple[str, NDArray[np.float64]]]:
    """Unit ground-track directions a reference flies, in flight order, named for messages
    (turns sampled)."""
    if isinstance(reference, LineReference):
        g, h = reference.line_flight_path_rad, reference.line_heading_rad
        return [("the line", np.array([math.cos(g) * math.cos(h), math.cos(g) * math.sin(h),
                                       math.sin(g)]))]
    points = np.asarray(reference.points_m, dtype=float)
    seg = np.diff(points, axis=0)
    dirs = seg / np.linalg.norm(seg, axis=1)[:, None]
    out = []
    for i, d in enumerate(dirs):  # in flight order: each segment, then the turn at its end
        out.append((f"the segment to points_m[{i + 1}]", d))
        if i + 1 < len(dirs):     # the turn at points_m[i + 1], sampled
            for f in np.linspace(0.0, 1.0, 17)[1:-1]:
                between = (1 - f) * d + f * dirs[i + 1]
                norm = np.linalg.norm(between)
                if norm > 1e-9:
                    out.append((f"the turn at points_m[{i + 1}]", between / norm))
    return out


class ScenarioWarning(NamedTuple):
    """Something a valid scenario asks that the aircraft cannot do: it still flies, and
    ``splinecas run`` prints the warning before it does.

    Parameters
    ----------
    key_path : str
        Dotted key path of the value concerned, e.g. ``"traffic[0].reference.speed_mps"``.
    message : str
        What the aircraft cannot do and what it will do instead (one line).
    """

    key_path: str
    message: str

    def __str__(self) -> str:
        return f"{self.key_path}: {self.message}"


def scenario_warnings(scenario: Scenario) -> list[ScenarioWarning]:
    """What a scenario asks that its aircraft cannot fly, in the steady wind.

    A reference's ``speed_mps`` is a ground speed along its path; the airspeed it needs is
    ``|speed * direction - wind|`` along every segment and turn (turns sampled). Where that
    leaves the aircraft's speed limits, the aircraft flies at its limit instead and falls
    behind its reference (a headwind) or runs ahead of it (a tailwind below the minimum
    airspeed). Gusts come on top and are not counted.

    Parameters
    ----------
    scenario : Scenario
        The scenario to check.

    Returns
    -------
    list of ScenarioWarning
        One per reference (the ownship's, then each traffic aircraft's) whose needed airspeed
        leaves the limits, naming the first segment or turn where it does; empty without
        wind or when every reference can be flown.
    """
    if not isinstance(scenario, Scenario):
        hint = " (a name: load_scenario(name) first)" if isinstance(scenario, str) else ""
        raise ValueError(f"scenario: expected a Scenario{hint}, got {type(scenario).__name__}")
    if scenario.wind is None:
        return []
    wind = np.asarray(scenario.wind.velocity_mps, dtype=float)
    refs = [("reference", scenario.reference, scenario.aircraft)]
    refs += [(f"traffic[{i}].reference", tr.reference, tr.aircraft)
             for i, tr in enumerate(scenario.traffic)]
    told = ", ".join(_fmt(v) for v in wind)
    found = []
    for where, reference, aircraft in refs:
        lo, hi = aircraft.limits.speed_mps
        for name, d in _reference_directions(reference):
            air = float(np.linalg.norm(reference.speed_mps * d - wind))
            if lo <= air <= hi:
                continue
            fast = air > hi
            found.append(ScenarioWarning(f"{where}.speed_mps", (
                f"a ground speed of {_fmt(reference.speed_mps)} m/s along {name} needs an "
                f"airspeed of {_fmt(air)} m/s in the wind [{told}] m/s, "
                f"{'above' if fast else 'below'} the aircraft's "
                f"{'largest' if fast else 'smallest'} {_fmt(hi if fast else lo)} m/s: it will "
                f"fly at that limit and "
                f"{'fall behind' if fast else 'run ahead of'} its reference there")))
            break
    return found


@dataclass(frozen=True)
class Scenario:
    """One encounter: aircraft, initial state, reference, obstacles and planner settings.

    Parameters
    ----------
    name : str
        Scenario name (non-empty).
    description : str
        One-line description.
    duration_s : float
        Simulated time, s (positive).
    aircraft : AircraftParams
        The ownship's aircraft.
    ownship : OwnshipInitial
        State at t = 0 s; speed and flight-path angle within the aircraft's limits.
    reference : Reference
        The global trajectory; speed within the aircraft's limits.
    obstacles : tuple of SphereObstacle, optional
        Obstacles and intruders, unique ids; none known at t = 0 may contain the ownship.
    planner : PlannerSettings, optional
        Receding-horizon settings.
    source : str or None, optional
        Where the scenario came from (file path, ``"builtin:<name>"``, ``"<memory>"``); not part
        of equality.
    motions : tuple of Motion, optional
        The true motion of each obstacle (same order), when any obstacle has ``manoeuvres`` or
        a ``track_csv``; empty (default): every obstacle flies its straight line.
    surveillance : SurveillanceSettings or None, optional
        What the aircraft are told of moving obstacles and of each other; None (default):
        their current position and velocity, exactly.
    wind : WindSettings or None, optional
        Steady wind and turbulence; None (default): calm air.
    right_of_way : bool, optional
        The ``rules.right_of_way`` key (stored; see ``docs/world.md``).
    traffic : tuple of TrafficAircraft, optional
        Other equipped aircraft.

    Notes
    -----
    Cross-field problems are reported as ``ValueError`` whose message starts with the
    scenario-file key path (``"obstacles[2]: expected ..."``).
    """

    name: str
    description: str
    duration_s: float
    aircraft: AircraftParams
    ownship: OwnshipInitial
    reference: Reference
    obstacles: tuple[SphereObstacle, ...] = ()
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    source: str | None = field(default=None, compare=False)
    motions: tuple[Motion, ...] = ()
    surveillance: SurveillanceSettings | None = None
    wind: WindSettings | None = None
    right_of_way: bool = False
    traffic: tuple[TrafficAircraft, ...] = ()

    def obstacle_motions(self) -> tuple[Motion, ...]:
        """The true motion of every obstacle, in order (straight lines unless given)."""
        if self.motions:
            return self.motions
        return tuple(IntruderMotion(ob.center_m, ob.velocity_mps) for ob in self.obstacles)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SettingError("name", f"a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise SettingError("description", f"a string, got {self.description!r}")
        object.__setattr__(self, "duration_s", _positive("duration_s", self.duration_s))
        for name, kind in (("aircraft", AircraftParams), ("ownship", OwnshipInitial),
                           ("reference", Reference), ("planner", PlannerSettings)):
            if not isinstance(getattr(self, name), kind):
                raise SettingError(name, f"a {kind.__name__}, "
                                 f"got {type(getattr(self, name)).__name__}")
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, SphereObstacle):
                raise SettingError(f"obstacles[{i}]", f"a SphereObstacle, "
                                 f"got {type(ob).__name__}")
        object.__setattr__(self, "obstacles", obstacles)
        motions = tuple(self.motions)
        if motions and (len(motions) != len(obstacles)
                        or not all(isinstance(m, Motion) for m in motions)):
            raise SettingError("motions", f"one Motion per obstacle ({len(obstacles)}) or none")
        object.__setattr__(self, "motions", motions)
        object.__setattr__(self, "traffic", tuple(self.traffic))
        for name, kind in (("surveillance", SurveillanceSettings), ("wind", WindSettings)):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), kind):
                raise SettingError(name, f"a {kind.__name__} or None")
        for i, tr in enumerate(self.traffic):
            if not isinstance(tr, TrafficAircraft):
                raise SettingError(f"traffic[{i}]", f"a TrafficAircraft, got "
                                   f"{type(tr).__name__}")
        problem = _scenario_problem(self)
        if problem is not None:
            raise SettingError(f"{problem[0]}", f"{problem[1]}")


# ---------------------------------------------------------------------------------------------
# the file schema (pydantic): types, finiteness, signs, unknown and missing keys

def _custom(expected: str) -> PydanticCustomError:
    return PydanticCustomError("expected", expected)


def _length(n: int, what: str) -> AfterValidator:
    def check(value: list[float]) -> list[float]:
        if len(value) != n:
            raise _custom(f"{what}, got {len(value)} item{'s' if len(value) != 1 else ''}")
        return value
    return AfterValidator(check)


def _increasing(value: list[float]) -> list[float]:
    if not value[0] < value[1]:
        raise _custom(f"a pair [low, high] with low < high, got [{_fmt(value[0])}, "
                      f"{_fmt(value[1])}]")
    return value


def _inside(low: float, high: float, what: str) -> AfterValidator:
    def check(value: list[float]) -> list[float]:
        if not (low < value[0] and value[1] < high):
            raise _custom(f"{what}, got [{_fmt(value[0])}, {_fmt(value[1])}]")
        return value
    return AfterValidator(check)


def _not_negative_low(value: list[float]) -> list[float]:
    if value[0] < 0.0:
        raise _custom(f"a pair [low, high] with low >= 0, got [{_fmt(value[0])}, "
                      f"{_fmt(value[1])}]")
    return value


def _positive_low(value: list[float]) -> list[float]:
    if not value[0] > 0.0:
        raise _custom(f"a pair [low, high] with low > 0, got [{_fmt(value[0])}, "
                      f"{_fmt(value[1])}]")
    return value


def _open_angle(value: float) -> float:
    if not -90.0 < value < 90.0:
        raise _custom(f"an angle inside (-90, 90) degrees, got {_fmt(value)}")
    return value


_Num = Annotated[float, Strict(), AllowInfNan(False)]
_Pos = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0)]
_Text = Annotated[str, Strict()]
_Name = Annotated[str, Strict(), Field(min_length=1)]
_Int = Annotated[int, Strict()]
_Angle90 = Annotated[float, Strict(), AllowInfNan(False), AfterValidator(_open_angle)]
_Vec3 = Annotated[list[_Num], _length(3, "a list of 3 numbers [x, y, z]")]


def _in_frame(value: list[float]) -> list[float]:
    if not in_local_frame(value):
        raise _custom(f"{LOCAL_FRAME}, got [{', '.join(_fmt(v) for v in value)}]")
    return value


def _plain_id(value: str) -> str:
    if problem := id_problem(value):
        raise _custom(problem)
    return value


_Id = Annotated[_Name, AfterValidator(_plain_id)]
_Point = Annotated[_Vec3, AfterValidator(_in_frame)]
_Pair = Annotated[list[_Num], _length(2, "a pair of numbers [low, high]"),
                  AfterValidator(_increasing)]
_AnglePair = Annotated[_Pair, _inside(-90.0, 90.0, "a pair [low, high] inside (-90, 90) degrees")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _null_is_the_default(cls, data: Any) -> Any:
        """An optional key written as null, or left empty, means its default (as if left out);
        a required key stays required."""
        if not isinstance(data, Mapping):
            return data
        fields = cls.model_fields
        return {key: value for key, value in data.items()
                if not (value is None and key in fields and not fields[key].is_required())}


class _LimitsModel(_Model):
    speed_mps: Annotated[_Pair, AfterValidator(_positive_low)] | None = None
    flight_path_deg: _AnglePair | None = None
    bank_deg: _AnglePair | None = None
    load_factor: Annotated[_Pair, AfterValidator(_not_negative_low)] | None = None
    thrust_n: Annotated[_Pair, AfterValidator(_not_negative_low)] | None = None


class _AircraftModel(_Model):
    preset: _Text
    mass_kg: _Pos | None = None
    wing_area_m2: _Pos | None = None
    span_m: _Pos | None = None
    cd0: _Pos | None = None
    oswald_efficiency: _Pos | None = None
    air_density_kgpm3: _Pos | None = None
    limits: _LimitsModel | None = None


class _OwnshipModel(_Model):
    position_m: _Point
    speed_mps: _Pos
    heading_deg: _Num
    flight_path_deg: _Angle90 = 0.0


class _LineModel(_Model):
    kind: Literal["line"]
    start_m: _Point
    heading_deg: _Num
    flight_path_deg: _Angle90 = 0.0
    speed_mps: _Pos


class _WaypointsModel(_Model):
    kind: Literal["waypoints"]
    points_m: Annotated[list[_Point], Field(min_length=2)]
    speed_mps: _Pos
    turn_radius_m: _Pos | None = None


_NonNeg = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0)]
_Seed = Annotated[int, Strict(), Field(ge=0)]


class _ManoeuvreModel(_Model):
    start_s: _NonNeg
    duration_s: _Pos
    turn_rate_deg_s: _Num = 0.0
    accel_mps2: _Num = 0.0
    climb_mps: _Num = 0.0


class _SurveillanceModel(_Model):
    update_s: _Pos = 1.0
    position_sigma_m: _NonNeg = 0.0
    altitude_sigma_m: _NonNeg = 0.0
    velocity_sigma_mps: _NonNeg = 0.0
    latency_s: _NonNeg = 0.0
    range_m: _Pos | None = None
    dropout_probability: Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, lt=1.0)] = 0.0
    seed: _Seed = 0


class _WindModel(_Model):
    velocity_mps: _Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    turbulence: Literal[TURBULENCE_LEVELS] = "none"  # type: ignore[valid-type]
    seed: _Seed = 0


class _RulesModel(_Model):
    right_of_way: StrictBool = False


class _TrafficModel(_Model):
    id: _Id
    aircraft: Any = None
    start: _OwnshipModel
    reference: dict[str, Any]
    radius_m: _Pos


class _ObstacleModel(_Model):
    id: _Id | None = None
    center_m: _Point | None = None
    track_csv: _Name | None = None
    manoeuvres: list[_ManoeuvreModel] | None = None
    velocity_mps: _Vec3 | None = None
    speed_mps: _Pos | None = None
    heading_deg: _Num | None = None
    climb_mps: _Num | None = None
    radius_m: _Pos
    appears_s: _Num = 0.0


class _PlannerModel(_Model):
    # Types only: defaults and rules live in PlannerSettings (None: use its default).
    horizon_s: _Pos | None = None
    step_s: _Pos | None = None
    replan_s: _Pos | None = None
    basis: Literal["bezier", "bspline"] | None = None
    degree: _Int | None = None
    control_points: _Int | None = None
    schedule_slip_m: Any = None     # a distance > 0 or false: checked by PlannerSettings


class _ScenarioModel(_Model):
    format: _Int
    name: _Name
    description: _Text = ""
    duration_s: _Pos
    aircraft: Any
    ownship: _OwnshipModel
    reference: dict[str, Any]
    obstacles: list[dict[str, Any]] | None = None
    planner: _PlannerModel | None = None
    surveillance: _SurveillanceModel | None = None
    wind: _WindModel | None = None
    rules: _RulesModel | None = None
    traffic: list[dict[str, Any]] | None = None


# ---------------------------------------------------------------------------------------------
# turning pydantic errors into one ScenarioError

def _join(path: str, segment: str | int) -> str:
    if isinstance(segment, int):
        return f"{path}[{segment}]"
    return f"{path}.{segment}" if path else str(segment)


def _path_of(loc: tuple[Any, ...], prefix: str = "") -> str:
    path = prefix
    for segment in loc:
        path = _join(path, segment if isinstance(segment, (int, str)) else str(segment))
    return path


def _show(value: Any) -> str:
    """How a value found in a file is described in messages."""
    if value is None:
        return "null (nothing)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {text!r}"
    if isinstance(value, (int, float)):
        text = repr(value)
        return text if len(text) <= 40 else f"{text[:12]}...{text[-6:]} ({len(text)} digits)"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    return f"a {type(value).__name__}"


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The schema model that holds the last key of ``loc`` (for listing allowed keys)."""
    current: type[BaseModel] | None = model
    for segment in loc[:-1]:
        if isinstance(segment, int) or current is None:
            continue
        info = current.model_fields.get(segment)
        current = _find_model(info.annotation) if info is not None else None
    return current


def _find_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _find_model(arg)
        if found is not None:
            return found
    return None


_TYPE_WORDS = {
    "float_type": "a number", "float_parsing": "a number", "int_type": "an integer",
    "int_parsing": "an integer", "int_from_float": "an integer", "string_type": "a string",
    "bool_type": "true or false", "list_type": "a list", "tuple_type": "a list",
    "dict_type": "a mapping", "model_type": "a mapping", "model_attributes_type": "a mapping",
}


def _expected_from(error: Mapping[str, Any], model: type[BaseModel]) -> str:
    kind = error["type"]
    value = error.get("input")
    ctx = error.get("ctx") or {}
    loc = tuple(error["loc"])
    if kind == "expected":
        return str(error["msg"])
    if kind == "missing":
        return "a value for this required key, but it is missing"
    if kind == "extra_forbidden":
        holder = _model_at(model, loc)
        allowed = f" (allowed: {', '.join(holder.model_fields)})" if holder else ""
        return f"a known key{allowed}, got unknown key {loc[-1]!r}"
    if kind == "invalid_key":
        return f"a string key, got {_show(value)}"
    if kind in _TYPE_WORDS:
        return f"{_TYPE_WORDS[kind]}, got {_show(value)}"
    if kind == "finite_number":
        return f"a finite number, got {_show(value)}"
    if kind == "greater_than":
        return f"a number greater than {_fmt(ctx.get('gt', 0))}, got {_show(value)}"
    if kind in ("greater_than_equal", "less_than_equal"):
        bound = ctx.get("ge" if kind == "greater_than_equal" else "le")
        # (the key's type, as its bound is written: an int for integer keys)
        what = "an integer" if isinstance(bound, int) and not isinstance(bound, bool) \
            else "a number"
        sign = ">=" if kind == "greater_than_equal" else "<="
        return f"{what} {sign} {_fmt(bound)}, got {_show(value)}"
    if kind == "less_than":
        return f"a number less than {_fmt(ctx.get('lt', 0))}, got {_show(value)}"
    if kind == "literal_error":
        return f"{ctx.get('expected')}, got {_show(value)}"
    if kind == "string_too_short":
        return "a non-empty string"
    if kind == "too_short":
        return f"a list of at least {ctx.get('min_length')} items, got {_show(value)}"
    if kind == "too_long":
        return f"a list of at most {ctx.get('max_length')} items, got {_show(value)}"
    message = str(error.get("msg", kind))
    return message[:1].lower() + message[1:]


def _suggest(word: str, allowed: list[str]) -> str | None:
    """The allowed key closest to a misspelled one (difflib), or None.

    A key's unit suffix says most about what was meant: among the allowed keys with the
    same suffix (``speed_mps`` and ``velocity_mps``: both m/s) the closest wins when it is
    at all alike; otherwise the closest of all (``speed_mps`` alone reads nearest to
    ``seed``)."""
    unit = word.rpartition("_")[2] if "_" in word else None
    same_unit = [key for key in allowed if unit and key.endswith(f"_{unit}")]
    found = difflib.get_close_matches(word, same_unit, n=1, cutoff=0.4)
    if not found:
        found = difflib.get_close_matches(word, allowed, n=1, cutoff=0.6)
    return found[0] if found else None


def _validate(model: type[BaseModel], data: Any, prefix: str, ctx: _Context) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # An unknown key first: a misspelled required key is reported as what it is (the
        # unknown key, with a suggestion), not as the required key missing.
        unknown = [e for e in errors if e["type"] == "extra_forbidden"]
        first = unknown[0] if unknown else errors[0]
        path = _path_of(tuple(first["loc"]), prefix)
        expected = _expected_from(first, model)
        if unknown:
            key = str(first["loc"][-1])
            holder = _model_at(model, tuple(first["loc"]))
            allowed = list(holder.model_fields) if holder else []
            hint = _suggest(key, allowed)
            problem = "unknown key" + (f"; did you mean {hint}?" if hint else
                                       (f" (allowed: {', '.join(allowed)})" if allowed else ""))
            raise ctx.error(path, expected, problem=problem, suggestion=hint) from None
        raise ctx.error(path, expected) from None


@dataclass(frozen=True, eq=False)
class _Context:
    """Where a scenario comes from: the source name and, for YAML files, key lines."""

    source: str
    lines: Mapping[str, int] = field(default_factory=dict)
    base_dir: Path = field(default_factory=Path.cwd)

    def line_of(self, key_path: str) -> int | None:
        path = key_path
        while path:
            if path in self.lines:
                return self.lines[path]
            shorter = re.sub(r"(\.[^.\[\]]+|\[\d+\])$|^[^.\[\]]+$", "", path)
            if shorter == path:  # (a segment the pattern does not know: cut at the last one)
                shorter = path[:max(path.rfind("."), path.rfind("["), 0)]
            path = shorter
        return None

    def error(self, key_path: str, expected: str, problem: str | None = None,
              suggestion: str | None = None) -> ScenarioError:
        return ScenarioError(self.source, key_path, expected, line=self.line_of(key_path),
                             problem=problem, suggestion=suggestion)

    def domain_error(self, exc: ValueError, prefix: str) -> ScenarioError:
        """A ScenarioError from a constructor's error.

        A :class:`SettingError` gives its key (an SI ``_rad`` name becomes the file's
        ``_deg`` key) and expectation; any other ``ValueError`` (a constructor of another
        module refusing a value the schema let through) is reported at ``prefix`` with its
        message as the detail.
        """
        if isinstance(exc, SettingError):
            name = exc.key
            for si, file_key in _SI_TO_FILE_KEYS.items():
                if name == si or name.endswith("." + si):
                    name = name[: len(name) - len(si)] + file_key
            sep = "." if prefix and name and not name.startswith("[") else ""
            return self.error(prefix + sep + name, exc.expected)
        # Another module's constructor: by the project's convention (``_checks``) its message
        # starts with the argument's name; an argument that is also a file key names the key.
        text = " ".join(str(exc).split())
        name, sep, rest = text.partition(": ")
        name = _SI_TO_FILE_KEYS.get(name, name)
        if sep and name in _FOREIGN_ARGUMENTS:
            rest = rest[len("expected "):] if rest.startswith("expected ") else rest
            return self.error(f"{prefix}.{name}" if prefix else name, rest)
        return self.error(prefix, f"a valid value ({text})")


_FOREIGN_ARGUMENTS = frozenset({"points_m", "speed_mps", "turn_radius_m", "start_m",
                                "heading_deg", "flight_path_deg", "center_m", "radius_m",
                                "velocity_mps", "appears_s"})
"""Constructor arguments of other modules that are also scenario-file keys."""

_SI_TO_FILE_KEYS = {"heading_rad": "heading_deg", "flight_path_rad": "flight_path_deg",
                    "bank_rad": "bank_deg"}


# ---------------------------------------------------------------------------------------------
# file model -> dataclasses

def _cos_sin_deg(angle_deg: float) -> tuple[float, float]:
    """``cos`` and ``sin`` of an angle in degrees, exact at multiples of 90 degrees."""
    quarters = angle_deg / 90.0
    if quarters == math.floor(quarters):
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(quarters) % 4]
    rad = math.radians(angle_deg)
    return math.cos(rad), math.sin(rad)


def default_turn_radius_m(speed_mps: float, gravity_mps2: float = GRAVITY_MPS2) -> float:
    """Default waypoint fillet radius ``V^2 / (g tan(20 deg))``, m.

    Parameters
    ----------
    speed_mps : float
        Reference speed, m/s.
    gravity_mps2 : float, optional
        Gravitational acceleration, m/s^2.
    """
    return speed_mps**2 / (gravity_mps2 * math.tan(math.radians(DEFAULT_TURN_BANK_DEG)))


def _min_turn_radius_m(aircraft: AircraftParams, speed_mps: float) -> float | None:
    """Tightest level turn at ``speed_mps`` within the bank limits, m (None: cannot turn)."""
    lo, hi = aircraft.limits.bank_rad
    bank = min(-lo, hi)
    if not bank > 0.0:
        return None
    return speed_mps**2 / (aircraft.gravity_mps2 * math.tan(bank))


def _build_aircraft(raw: Any, ctx: _Context, where: str = "aircraft") -> AircraftParams:
    names = preset_names()
    if isinstance(raw, str):
        if raw not in names:
            raise ctx.error(where, f"a preset name (one of: {', '.join(names)}), "
                            f"got {raw!r}")
        return get_preset(raw)
    if not isinstance(raw, Mapping):
        raise ctx.error(where, f"a preset name (one of: {', '.join(names)}) or a mapping "
                        f"with a preset and overrides, got {_show(raw)}")
    model = _validate(_AircraftModel, raw, where, ctx)
    if model.preset not in names:
        raise ctx.error(f"{where}.preset", f"a preset name (one of: {', '.join(names)}), "
                        f"got {model.preset!r}")
    overrides: dict[str, Any] = {
        key: getattr(model, key) for key in ("mass_kg", "wing_area_m2", "span_m", "cd0",
                                             "oswald_efficiency", "air_density_kgpm3")
        if getattr(model, key) is not None}
    if model.limits is not None:
        limits: dict[str, tuple[float, float]] = {}
        for key, value in model.limits.model_dump(exclude_none=True).items():
            if key.endswith("_deg"):
                limits[key[:-4] + "_rad"] = (math.radians(value[0]), math.radians(value[1]))
            else:
                limits[key] = (value[0], value[1])
        overrides["limits"] = limits
    try:
        return get_preset(model.preset).with_overrides(**overrides)
    except ValueError as exc:
        raise ctx.domain_error(exc, where) from None


def _build_ownship(model: _OwnshipModel, ctx: _Context, where: str = "ownship",
                   ) -> OwnshipInitial:
    try:
        return OwnshipInitial(tuple(model.position_m), model.speed_mps,
                              math.radians(model.heading_deg),
                              math.radians(model.flight_path_deg))
    except ValueError as exc:
        raise ctx.domain_error(exc, where) from None


def _build_reference(raw: dict[str, Any], aircraft: AircraftParams, ctx: _Context,
                     where: str = "reference") -> Reference:
    kinds = {"line": _LineModel, "waypoints": _WaypointsModel}
    if "kind" not in raw:
        raise ctx.error(f"{where}.kind", "'line' or 'waypoints', but the key is missing")
    if not isinstance(raw["kind"], str) or raw["kind"] not in kinds:
        raise ctx.error(f"{where}.kind", f"'line' or 'waypoints', got {_show(raw['kind'])}")
    model = _validate(kinds[raw["kind"]], raw, where, ctx)
    g_lo, g_hi = aircraft.limits.flight_path_rad
    limits_text = (f"within the aircraft's flight-path limits [{_fmt(math.degrees(g_lo))}, "
                   f"{_fmt(math.degrees(g_hi))}] deg")
    if isinstance(model, _LineModel):
        gamma = math.radians(model.flight_path_deg)
        if not g_lo <= gamma <= g_hi:
            raise ctx.error(f"{where}.flight_path_deg",
                            f"an angle {limits_text}, got {_fmt(model.flight_path_deg)}")
        try:
            return LineReference(tuple(model.start_m), math.radians(model.heading_deg),
                                 model.speed_mps, gamma)
        except ValueError as exc:
            raise ctx.domain_error(exc, where) from None

    points = np.asarray(model.points_m, dtype=float)
    for i in range(1, len(points)):
        seg = points[i] - points[i - 1]
        if not np.linalg.norm(seg) > 1e-6:
            raise ctx.error(f"{where}.points_m[{i}]", "a waypoint different from the "
                            f"previous one, got {points[i].tolist()} twice")
        slope = math.atan2(seg[2], math.hypot(seg[0], seg[1]))
        if not g_lo <= slope <= g_hi:
            raise ctx.error(f"{where}.points_m[{i}]", f"a segment from points_m[{i - 1}] "
                            f"with a climb angle {limits_text}, got {_fmt(math.degrees(slope))}"
                            " deg")
    given = model.turn_radius_m is not None
    radius = model.turn_radius_m if given else \
        default_turn_radius_m(model.speed_mps, aircraft.gravity_mps2)
    min_radius = _min_turn_radius_m(aircraft, model.speed_mps)
    if min_radius is not None and radius < min_radius * (1.0 - 1e-9):
        raise ctx.error(f"{where}.turn_radius_m", f"at least {_fmt(min_radius)} m, the "
                        f"aircraft's tightest turn at {_fmt(model.speed_mps)} m/s, got "
                        f"{_fmt(radius)}" + ("" if given else " (the default)"))
    try:
        ref = WaypointReference(points, model.speed_mps, radius)
    except ValueError as exc:
        raise ctx.domain_error(exc, where) from None
    if min_radius is not None:
        for i, used in enumerate(ref.turn_radii_m, start=1):
            if used < min_radius * (1.0 - 1e-9):
                raise ctx.error(f"{where}.points_m[{i}]", f"room for a turn of radius "
                                f"{_fmt(min_radius)} m or more (the aircraft's tightest turn), "
                                f"but the segments around this waypoint only leave "
                                f"{_fmt(float(used))} m")
    return ref


def _build_obstacle(raw: Any, index: int, ctx: _Context,
                    ) -> tuple[SphereObstacle, Motion | None]:
    """The obstacle as the scenario's ``SphereObstacle`` (its state at t = 0) and its motion.

    The motion is None for a straight-line obstacle (the sphere says it all).
    """
    where = f"obstacles[{index}]"
    if not isinstance(raw, Mapping):
        raise ctx.error(where, f"a mapping, got {_show(raw)}")
    model = _validate(_ObstacleModel, raw, where, ctx)
    polar = {key: getattr(model, key) for key in ("speed_mps", "heading_deg", "climb_mps")
             if getattr(model, key) is not None}
    ident = model.id if model.id is not None else f"obstacle{index + 1}"
    if model.track_csv is not None:
        for key in ("center_m", "velocity_mps", *polar, "manoeuvres"):
            if getattr(model, key) is not None:
                raise ctx.error(f"{where}.{key}", "no motion keys next to track_csv (the "
                                f"recorded path is the whole truth): remove {key}")
        path = Path(model.track_csv)
        if not path.is_absolute():
            path = ctx.base_dir / path
        try:
            track = RecordedTrack.from_csv(path, written_as=model.track_csv)
        except TrackFileError as exc:
            raise ctx.error(f"{where}.track_csv", exc.expected) from None
        if track.t_s.size > MAX_STEPS:
            raise ctx.error(f"{where}.track_csv", f"at most {MAX_STEPS} rows, got "
                            f"{track.t_s.size}")
        centre = tuple(float(v) for v in track.position_at(0.0))
        velocity = tuple(float(v) for v in track.velocity_at(0.0))
        try:
            return SphereObstacle(centre, model.radius_m, velocity, model.appears_s,
                                  ident), track
        except ValueError as exc:
            raise ctx.domain_error(exc, where) from None
    if model.center_m is None:
        raise ctx.error(f"{where}.center_m", "a value for this required key (or track_csv), "
                        "but it is missing")
    if model.velocity_mps is not None:
        if polar:
            key = next(iter(polar))
            raise ctx.error(f"{where}.{key}", "either velocity_mps or speed_mps + heading_deg "
                            f"(+ climb_mps), not both: remove {key} or velocity_mps")
        velocity = tuple(model.velocity_mps)
    elif polar:
        for needed, other in (("speed_mps", "heading_deg"), ("heading_deg", "speed_mps")):
            if needed not in polar:
                raise ctx.error(f"{where}.{needed}", f"a value: {needed} is required together "
                                f"with {other if other in polar else 'climb_mps'}")
        cos_h, sin_h = _cos_sin_deg(model.heading_deg)
        speed = model.speed_mps
        velocity = (speed * cos_h, speed * sin_h, model.climb_mps or 0.0)
    else:
        velocity = (0.0, 0.0, 0.0)
    try:
        obstacle = SphereObstacle(tuple(model.center_m), model.radius_m, velocity,
                                  model.appears_s, ident)
    except ValueError as exc:
        raise ctx.domain_error(exc, where) from None
    if not model.manoeuvres:  # (an empty list, as a converter writes for a straight flight)
        return obstacle, None
    if math.hypot(*obstacle.velocity_mps[:2]) == 0.0:
        for k, m in enumerate(model.manoeuvres):
            if m.accel_mps2 != 0.0:  # (along which heading? a static obstacle has none)
                raise ctx.error(f"{where}.manoeuvres[{k}].accel_mps2", "no acceleration for "
                                "an obstacle without a horizontal velocity (it has no heading "
                                "to accelerate along: give velocity_mps, or speed_mps and "
                                f"heading_deg), got {_fmt(m.accel_mps2)}")
    segments = tuple(Manoeuvre(m.start_s, m.duration_s, math.radians(m.turn_rate_deg_s),
                               m.accel_mps2, m.climb_mps) for m in model.manoeuvres)
    try:
        motion = IntruderMotion(obstacle.center_m, obstacle.velocity_mps, segments)
    except ValueError as exc:
        raise ctx.error(f"{where}.manoeuvres", "segments that keep the horizontal speed >= 0 "
                        f"({' '.join(str(exc).split())})") from None
    return obstacle, motion


def _build_planner(model: _PlannerModel | None, ctx: _Context) -> PlannerSettings:
    given = {} if model is None else model.model_dump(exclude_none=True)
    try:
        return PlannerSettings(**given)
    except ValueError as exc:
        raise ctx.domain_error(exc, "planner") from None


def _build_surveillance(model: _SurveillanceModel | None) -> SurveillanceSettings | None:
    if model is None:
        return None
    values = model.model_dump()
    values["range_m"] = math.inf if values["range_m"] is None else values["range_m"]
    return SurveillanceSettings(**values)


def _build_wind(model: _WindModel | None) -> WindSettings | None:
    if model is None:
        return None
    return WindSettings(tuple(model.velocity_mps), model.turbulence, model.seed)


def _build_traffic(raw: Any, index: int, default_aircraft: Any, ctx: _Context,
                   ) -> TrafficAircraft:
    where = f"traffic[{index}]"
    if not isinstance(raw, Mapping):
        raise ctx.error(where, f"a mapping, got {_show(raw)}")
    model = _validate(_TrafficModel, raw, where, ctx)
    aircraft = (_build_aircraft(model.aircraft, ctx, f"{where}.aircraft")
                if model.aircraft is not None else default_aircraft)
    start = _build_ownship(model.start, ctx, f"{where}.start")
    reference = _build_reference(model.reference, aircraft, ctx, f"{where}.reference")
    lo, hi = aircraft.limits.speed_mps
    for key, speed in (("start.speed_mps", start.speed_mps),
                       ("reference.speed_mps", reference.speed_mps)):
        if not lo <= speed <= hi:
            raise ctx.error(f"{where}.{key}", f"a speed within the aircraft's limits "
                            f"[{_fmt(lo)}, {_fmt(hi)}] m/s, got {_fmt(speed)}")
    g_lo, g_hi = aircraft.limits.flight_path_rad
    if not g_lo <= start.flight_path_rad <= g_hi:
        raise ctx.error(f"{where}.start.flight_path_deg", f"an angle within the aircraft's "
                        f"limits [{_fmt(math.degrees(g_lo))}, {_fmt(math.degrees(g_hi))}] deg, "
                        f"got {_fmt(math.degrees(start.flight_path_rad))}")
    return TrafficAircraft(model.id, aircraft, start.position_m, start.speed_mps,
                           start.heading_rad, start.flight_path_rad, reference, model.radius_m)


def _key_that_is_not_a_name(data: Any, path: str = "") -> tuple[str, Any] | None:
    """The first key of a mapping, at any depth, that is not a string, as (the mapping's key
    path, the key), or None (e.g. ``2000: 1``, or ``~:``): every key of the format is a name."""
    if isinstance(data, Mapping):
        for key, value in data.items():
            if not isinstance(key, str):
                return path, key
            if found := _key_that_is_not_a_name(value, _join(path, key)):
                return found
    elif isinstance(data, list):
        for i, item in enumerate(data):
            if found := _key_that_is_not_a_name(item, _join(path, i)):
                return found
    return None


def _parse(data: Any, ctx: _Context) -> Scenario:
    if not isinstance(data, Mapping):
        found = "an empty document" if data is None else _show(data)
        raise ctx.error("", f"a mapping of keys (format, name, duration_s, aircraft, ownship, "
                        f"reference, ...) at the top level, got {found}")
    if bad := _key_that_is_not_a_name(data):
        where, key = bad
        raise ctx.error(where, f"keys that are names, got the key {_show(key)} (quote it if "
                        f"it is meant as a name)")
    if "format" not in data:
        raise ctx.error("format", f"{FORMAT_VERSION} (the format version), but the key is "
                        "missing")
    version = data["format"]
    if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
        raise ctx.error("format", f"{FORMAT_VERSION} (the only format this version of "
                        f"splinecas reads), got {_show(version)}")
    top = _validate(_ScenarioModel, data, "", ctx)
    planner = _build_planner(top.planner, ctx)
    steps = top.duration_s / planner.step_s
    if not steps >= 1.0:
        raise ctx.error("duration_s", f"at least one output step of step_s = "
                        f"{_fmt(planner.step_s)} s, got {_fmt(top.duration_s)} s")
    if not steps <= MAX_STEPS:
        raise ctx.error("duration_s", f"at most {MAX_STEPS} output steps of step_s = "
                        f"{_fmt(planner.step_s)} s ({_fmt(MAX_STEPS * planner.step_s)} s), got "
                        f"{_fmt(top.duration_s)} s ({steps:.3g} steps)")
    count = len(top.obstacles or ()) + len(top.traffic or ())
    for what, n in (("the run", steps + 1), ("the horizon", planner.horizon_steps + 1)):
        if count * n > MAX_OBSTACLE_SAMPLES:
            raise ctx.error("obstacles", f"at most {MAX_OBSTACLE_SAMPLES} obstacle samples "
                            f"(obstacles and traffic x steps of {what}), got {count} x "
                            f"{n:.3g} = {count * n:.3g}")
    aircraft = _build_aircraft(top.aircraft, ctx)
    ownship = _build_ownship(top.ownship, ctx)
    reference = _build_reference(top.reference, aircraft, ctx)
    built = [_build_obstacle(raw, i, ctx) for i, raw in enumerate(top.obstacles or ())]
    obstacles = tuple(ob for ob, _ in built)
    motions: tuple[Motion, ...] = ()
    if any(m is not None for _, m in built):
        motions = tuple(m if m is not None else IntruderMotion(ob.center_m, ob.velocity_mps)
                        for ob, m in built)
    traffic = tuple(_build_traffic(raw, i, aircraft, ctx)
                    for i, raw in enumerate(top.traffic or ()))
    try:
        return Scenario(top.name, top.description, top.duration_s, aircraft, ownship, reference,
                        obstacles, planner, ctx.source, motions=motions,
                        surveillance=_build_surveillance(top.surveillance),
                        wind=_build_wind(top.wind),
                        right_of_way=top.rules.right_of_way if top.rules else False,
                        traffic=traffic)
    except ValueError as exc:
        raise ctx.domain_error(exc, "") from None


def _default_base_dir(source: str) -> Path:
    if source.startswith(_BUILTIN_PREFIX):
        return Path(str(_scenarios_dir()))
    if Path(source).suffix.lower() in _FILE_SUFFIXES:
        return Path(source).parent
    return Path.cwd()


def parse_scenario(data: Mapping[str, Any], source: str = "<memory>", *,
                   base_dir: str | os.PathLike[str] | None = None) -> Scenario:
    """Validate a format-1 mapping (as read from a file) and build the :class:`Scenario`.

    Parameters
    ----------
    data : Mapping
        The scenario as plain data: unit-suffixed keys, degrees (``docs/scenario-format.md``).
    source : str, optional
        Name used in error messages and stored as :attr:`Scenario.source`.
    base_dir : str or path-like, optional
        Folder against which relative ``track_csv`` paths are resolved. Default: the folder
        of ``source`` when it names a scenario file, the package's scenarios for
        ``"builtin:<name>"``, else the current directory.

    Returns
    -------
    Scenario
        In SI units and radians.

    Raises
    ------
    ScenarioError
        At the first problem: unknown or missing key, wrong type, non-finite number or
        impossible value, naming ``source``, the key path and what was expected.
    """
    source = str(source)
    folder = Path(base_dir) if base_dir is not None else _default_base_dir(source)
    return _parse(data, _Context(source, base_dir=folder))


# ---------------------------------------------------------------------------------------------
# reading files

class _Loader(yaml.SafeLoader):
    """Safe YAML loader that reads plain numbers and booleans as YAML 1.2 does.

    PyYAML follows YAML 1.1, where ``045`` is octal (a heading of 045 deg flew 37 deg),
    ``1:30`` is 90 (base 60), ``1e3`` is a string, and ``yes``/``no``/``on``/``off`` are
    booleans (``on:`` was a key ``True``). Here, as in YAML 1.2's core schema: integers are
    decimal (leading zeros allowed) or ``0x``/``0o``/``0b`` prefixed; floats have a point or
    an exponent (or are ``.inf``/``.nan``); base 60 is a string; only
    ``true``/``false`` (any case) are booleans. Underscores between digits stay allowed.
    """


_YAML_TAG = "tag:yaml.org,2002:"
_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers
            if tag not in (_YAML_TAG + "bool", _YAML_TAG + "int", _YAML_TAG + "float")]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver(
    _YAML_TAG + "bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Loader.add_implicit_resolver(
    _YAML_TAG + "int",
    re.compile(r"^(?:[-+]?[0-9][0-9_]*|0x[0-9a-fA-F_]+|0o[0-7_]+|0b[01_]+)$"),
    list("-+0123456789"))
_Loader.add_implicit_resolver(
    _YAML_TAG + "float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$"
               r"|^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"
               r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$"),
    list("-+0123456789."))


def _yaml_int(loader: _Loader, node: yaml.ScalarNode) -> int:
    """An integer as YAML 1.2 reads it: decimal unless prefixed ``0x``, ``0o`` or ``0b``."""
    text = str(loader.construct_scalar(node)).replace("_", "")
    sign = -1 if text.startswith("-") else 1
    digits = text.lstrip("+-")
    base = {"0x": 16, "0o": 8, "0b": 2}.get(digits[:2].lower(), 10)
    return sign * int(digits if base == 10 else digits[2:], base)


_Loader.add_constructor(_YAML_TAG + "int", _yaml_int)


def _index_yaml(node: yaml.Node, path: str, lines: dict[str, int], seen: set[int],
                source: str) -> None:
    """Record the line of every key path and reject duplicate keys."""
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        first_line: dict[str, int] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag.endswith(":merge"):
                continue
            key = key_node.value
            sub = _join(path, key)
            line = key_node.start_mark.line + 1
            if key in first_line:
                raise ScenarioError(source, sub, f"each key at most once, but {key!r} is "
                                    f"repeated (first on line {first_line[key]})", line=line)
            first_line[key] = line
            lines.setdefault(sub, line)
            _index_yaml(value_node, sub, lines, seen, source)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            sub = _join(path, i)
            lines.setdefault(sub, item.start_mark.line + 1)
            _index_yaml(item, sub, lines, seen, source)


def _empty_document(node: yaml.Node) -> bool:
    """Whether a YAML document holds nothing (``---`` alone, or only comments)."""
    return (isinstance(node, yaml.ScalarNode) and node.tag == _YAML_TAG + "null"
            and not node.value)


def _read_yaml(text: str, source: str) -> tuple[Any, dict[str, int]]:
    lines: dict[str, int] = {}
    loader = _Loader(text)
    try:
        node = loader.get_node() if loader.check_node() else None
        while loader.check_node():  # (an empty document after the scenario, a trailing ---)
            more = loader.get_node()
            if not _empty_document(more):
                raise ScenarioError(source, "", "valid YAML: found another document (expected "
                                    "a single document in the stream)",
                                    line=more.start_mark.line + 1,
                                    column=more.start_mark.column + 1)
        if node is None or _empty_document(node):
            return None, lines
        _index_yaml(node, "", lines, set(), source)
        return loader.construct_document(node), lines
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = str(exc.problem or exc.context or "unreadable text")
        problem = problem[4:] if problem.startswith("but ") else problem
        if exc.problem and exc.context and exc.context_mark and exc.problem_mark \
                and exc.context_mark.line != exc.problem_mark.line:
            problem += f" ({exc.context} from line {exc.context_mark.line + 1})"
        raise ScenarioError(source, "", f"valid YAML: {problem}",
                            line=mark.line + 1 if mark else None,
                            column=mark.column + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise ScenarioError(source, "", f"valid YAML: {exc}") from None
    finally:
        loader.dispose()


class _DuplicateKeys(dict):
    """A JSON object in which a key was repeated."""

    duplicate: str = ""


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    repeated = None
    for key, value in pairs:
        if key in out and repeated is None:
            repeated = key
        out[key] = value
    if repeated is None:
        return out
    marked = _DuplicateKeys(out)
    marked.duplicate = repeated
    return marked


def _find_duplicate(value: Any, path: str) -> tuple[str, str] | None:
    if isinstance(value, _DuplicateKeys):
        return _join(path, value.duplicate), value.duplicate
    children: Iterator[tuple[str | int, Any]]
    if isinstance(value, dict):
        children = iter(value.items())
    elif isinstance(value, list):
        children = iter(enumerate(value))
    else:
        return None
    for key, child in children:
        found = _find_duplicate(child, _join(path, key))
        if found is not None:
            return found
    return None


def _read_json(text: str, source: str) -> Any:
    try:
        data = json.loads(text, object_pairs_hook=_json_object)
    except json.JSONDecodeError as exc:
        raise ScenarioError(source, "", f"valid JSON: {exc.msg}", line=exc.lineno,
                            column=exc.colno) from None
    except RecursionError:
        raise ScenarioError(source, "", "valid JSON: nested too deeply") from None
    found = _find_duplicate(data, "")
    if found is not None:
        raise ScenarioError(source, found[0], f"each key at most once, but {found[1]!r} is "
                            "repeated")
    return data


def _parse_text(text: str, source: str, json_format: bool) -> Scenario:
    folder = _default_base_dir(source)
    if json_format:
        return _parse(_read_json(text, source), _Context(source, base_dir=folder))
    data, lines = _read_yaml(text, source)
    return _parse(data, _Context(source, lines, folder))


def _scenarios_dir() -> Any:
    return resources.files("splinecas").joinpath("scenarios")


def builtin_scenario_names() -> tuple[str, ...]:
    """Names of the scenarios shipped with the package, sorted."""
    return tuple(sorted(entry.name[:-5] for entry in _scenarios_dir().iterdir()
                        if entry.name.endswith(".yaml") and entry.is_file()))


def load_scenario(path_or_name: str | os.PathLike[str]) -> Scenario:
    """Read a scenario from a file or by built-in name.

    Parameters
    ----------
    path_or_name : str or os.PathLike
        A ``.yaml``, ``.yml`` or ``.json`` file, or the name of a built-in scenario
        (:func:`builtin_scenario_names`, optionally written ``"builtin:<name>"``).

    Returns
    -------
    Scenario
        With :attr:`Scenario.source` the path as given or ``"builtin:<name>"``.

    Raises
    ------
    ScenarioError
        If the file is missing or unreadable, is not valid YAML/JSON, or the scenario is
        invalid (see :func:`parse_scenario`).
    ValueError
        ``path_or_name: ...`` for an argument that is neither a string nor a path.
    """
    if isinstance(path_or_name, Scenario):
        raise ValueError("path_or_name: expected a file path or a built-in scenario name, got "
                         "a Scenario (already loaded: use it as it is)")
    text_arg = os.fspath(path_or_name) if isinstance(path_or_name, (str, os.PathLike)) else None
    if not isinstance(text_arg, str):
        raise ValueError(f"path_or_name: expected a file path (str or os.PathLike) or a "
                         f"built-in scenario name, got {type(path_or_name).__name__}")
    path = Path(text_arg)
    if path.suffix.lower() in _FILE_SUFFIXES:
        try:
            text = path.read_text(encoding="utf-8-sig")  # (a Windows editor's BOM: fine)
        except FileNotFoundError:
            raise ScenarioError(text_arg, "", "an existing scenario file, but there is no such "
                                "file") from None
        except UnicodeDecodeError:
            raise ScenarioError(text_arg, "", "a UTF-8 text file") from None
        except OSError as exc:
            raise ScenarioError(text_arg, "", f"a readable scenario file "
                                f"({exc.strerror or exc})") from None
        return _parse_text(text, text_arg, path.suffix.lower() == ".json")
    name = text_arg[len(_BUILTIN_PREFIX):] if text_arg.startswith(_BUILTIN_PREFIX) else text_arg
    names = builtin_scenario_names()
    if name in names:
        source = _BUILTIN_PREFIX + name
        text = _scenarios_dir().joinpath(name + ".yaml").read_text(encoding="utf-8")
        return _parse_text(text, source, json_format=False)
    if path.is_file():
        raise ScenarioError(text_arg, "", "a scenario file ending in .yaml, .yml or .json")
    raise ScenarioError(text_arg, "", f"a scenario file (.yaml, .yml, .json) or a built-in "
                        f"scenario name (one of: {', '.join(names)})")


# ---------------------------------------------------------------------------------------------
# writing: Scenario -> format-1 mapping

def _degrees(angle_rad: float) -> float:
    """Degrees that convert back (``math.radians``) to exactly ``angle_rad``, short if possible.

    Angles read from a file satisfy ``angle_rad == radians(d)`` for the ``d`` written there, so
    a float with that property exists close to ``degrees(angle_rad)``; the shortest one found
    is returned, else ``degrees(angle_rad)`` itself.
    """
    guess = math.degrees(angle_rad)
    for digits in range(16):
        rounded = round(guess, digits)
        if math.radians(rounded) == angle_rad:
            return rounded
    low = high = guess
    for _ in range(64):
        if math.radians(low) == angle_rad:
            return low
        if math.radians(high) == angle_rad:
            return high
        low, high = math.nextafter(low, -math.inf), math.nextafter(high, math.inf)
    return guess


def _aircraft_to_data(aircraft: AircraftParams) -> str | dict[str, Any]:
    if aircraft.name not in preset_names():
        raise ValueError(f"scenario.aircraft: expected an aircraft derived from a preset "
                         f"({', '.join(preset_names())}), got name {aircraft.name!r}")
    preset = get_preset(aircraft.name)
    if aircraft.gravity_mps2 != preset.gravity_mps2:
        raise ValueError("scenario.aircraft: expected the preset's gravity_mps2 (format 1 has "
                         "no key for it)")
    out: dict[str, Any] = {"preset": aircraft.name}
    for key in ("mass_kg", "wing_area_m2", "span_m", "cd0", "oswald_efficiency",
                "air_density_kgpm3"):
        if getattr(aircraft, key) != getattr(preset, key):
            out[key] = getattr(aircraft, key)
    limits: dict[str, list[float]] = {}
    for key in AircraftLimits.names():
        value = getattr(aircraft.limits, key)
        if value != getattr(preset.limits, key):
            if key.endswith("_rad"):
                limits[key[:-4] + "_deg"] = [_degrees(value[0]), _degrees(value[1])]
            else:
                limits[key] = [value[0], value[1]]
    if limits:
        out["limits"] = limits
    return out if len(out) > 1 else aircraft.name


def _reference_to_data(reference: Reference) -> dict[str, Any]:
    if isinstance(reference, LineReference):
        return {"kind": "line", "start_m": list(reference.start_m),
                "heading_deg": _degrees(reference.line_heading_rad),
                "flight_path_deg": _degrees(reference.line_flight_path_rad),
                "speed_mps": reference.speed_mps}
    if isinstance(reference, WaypointReference):
        return {"kind": "waypoints",
                "points_m": [[float(v) for v in p] for p in reference.points_m],
                "speed_mps": reference.speed_mps, "turn_radius_m": reference.turn_radius_m}
    raise ValueError(f"scenario.reference: expected a LineReference or WaypointReference, got "
                     f"{type(reference).__name__}")


def _obstacle_to_data(obstacle: SphereObstacle, motion: Motion | None = None) -> dict[str, Any]:
    if isinstance(motion, RecordedTrack):
        return {"id": obstacle.id, "track_csv": motion.path, "radius_m": obstacle.radius_m,
                "appears_s": obstacle.appears_s}
    out: dict[str, Any] = {"id": obstacle.id, "center_m": list(obstacle.center_m)}
    if obstacle.is_moving:
        out["velocity_mps"] = list(obstacle.velocity_mps)
    out["radius_m"] = obstacle.radius_m
    out["appears_s"] = obstacle.appears_s
    if isinstance(motion, IntruderMotion) and motion.manoeuvres:
        out["manoeuvres"] = [{"start_s": m.start_s, "duration_s": m.duration_s,
                              "turn_rate_deg_s": _degrees(m.turn_rate_rad_s),
                              "accel_mps2": m.accel_mps2, "climb_mps": m.climb_mps}
                             for m in motion.manoeuvres]
    return out


def _traffic_to_data(tr: TrafficAircraft) -> dict[str, Any]:
    return {"id": tr.id, "aircraft": _aircraft_to_data(tr.aircraft),
            "start": {"position_m": list(tr.position_m), "speed_mps": tr.speed_mps,
                      "heading_deg": _degrees(tr.heading_rad),
                      "flight_path_deg": _degrees(tr.flight_path_rad)},
            "reference": _reference_to_data(tr.reference), "radius_m": tr.radius_m}


def _world_to_data(scenario: Scenario) -> dict[str, Any]:
    """The second-edition sections a scenario uses (none for an old-world scenario)."""
    out: dict[str, Any] = {}
    sur = scenario.surveillance
    if sur is not None:
        out["surveillance"] = {
            "update_s": sur.update_s, "position_sigma_m": sur.position_sigma_m,
            "altitude_sigma_m": sur.altitude_sigma_m,
            "velocity_sigma_mps": sur.velocity_sigma_mps, "latency_s": sur.latency_s,
            **({"range_m": sur.range_m} if math.isfinite(sur.range_m) else {}),
            "dropout_probability": sur.dropout_probability, "seed": int(sur.seed)}
    if scenario.wind is not None:
        out["wind"] = {"velocity_mps": list(scenario.wind.velocity_mps),
                       "turbulence": scenario.wind.turbulence, "seed": int(scenario.wind.seed)}
    if scenario.right_of_way:
        out["rules"] = {"right_of_way": True}
    if scenario.traffic:
        out["traffic"] = [_traffic_to_data(tr) for tr in scenario.traffic]
    return out


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a format-1 mapping (unit-suffixed keys, degrees, plain Python types).

    Parameters
    ----------
    scenario : Scenario
        The scenario; its aircraft must be a preset, possibly with overrides.

    Returns
    -------
    dict
        Ready for ``yaml.safe_dump`` or ``json.dump``; ``parse_scenario`` of it gives a
        scenario equal to ``scenario`` field by field (``source`` aside). Optional keys are
        written out explicitly, obstacle velocities as ``velocity_mps`` and the aircraft as
        the preset name plus only the fields that differ from the preset. The second-edition
        sections (``surveillance``, ``wind``, ``rules``, ``traffic``, ``manoeuvres``,
        ``track_csv``) appear only when the scenario uses them; a ``track_csv`` is written as
        the path the scenario was read with (relative paths stay relative to its folder).
    """
    own = scenario.ownship
    planner = scenario.planner
    return {
        "format": FORMAT_VERSION,
        "name": scenario.name,
        "description": scenario.description,
        "duration_s": scenario.duration_s,
        "aircraft": _aircraft_to_data(scenario.aircraft),
        "ownship": {"position_m": list(own.position_m), "speed_mps": own.speed_mps,
                    "heading_deg": _degrees(own.heading_rad),
                    "flight_path_deg": _degrees(own.flight_path_rad)},
        "reference": _reference_to_data(scenario.reference),
        "obstacles": [_obstacle_to_data(ob, m) for ob, m in
                      zip(scenario.obstacles, scenario.motions or [None] * len(scenario.obstacles),
                          strict=True)],
        "planner": {"horizon_s": planner.horizon_s, "step_s": planner.step_s,
                    "replan_s": planner.replan_s, "basis": planner.basis,
                    "degree": planner.degree, "control_points": planner.control_points,
                    **({} if planner.schedule_slip_m is None
                       else {"schedule_slip_m": planner.schedule_slip_m})},
        **_world_to_data(scenario),
    }
