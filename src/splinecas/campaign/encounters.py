"""Encounter generator: random, reproducible, avoidable encounters as scenario-file mappings.

Each encounter is first a mapping in the scenario file format (``docs/scenario-format.md``,
second edition): :attr:`Encounter.data`, built by :func:`encounter_data` and turned into the
:class:`~splinecas.scenario.Scenario` that is flown by ``splinecas.scenario.parse_scenario``.
So ``--export`` (:func:`write_encounter`) writes exactly what was flown, by construction, and
every world dimension below is a key of the file format, validated by its loader.

Every encounter has the ownship at ``(0, 0, altitude_m)`` flying a straight, level line
reference along +x that starts where the ownship is, at airspeed ``ownship_speed_mps`` (in a
steady wind it crabs so that its ground track stays +x; the reference's speed is then its
ground speed), so the *unequipped* aircraft (no avoidance) flies exactly
``reference.sample(t)``. Each threat is
placed from its sampled geometry at the closest approach of that unequipped track:

``tca_s``
    Time of the closest *horizontal* approach between the reference track and the threat's
    centre (both move in straight lines, so it is unique when their horizontal velocities
    differ).
``horizontal_miss_m``
    Horizontal distance between them at ``tca_s`` (the threat passes on the left, ``side`` +1,
    or on the right, ``side`` -1, of the ownship's track).
``vertical_miss_m``
    Threat altitude minus ownship altitude at ``tca_s`` (signed).
``speed_mps``, ``heading_deg``, ``vertical_rate_mps``
    The intruder's horizontal speed, heading (relative to the ownship's, which is 0) and
    vertical speed.

so the intruder's centre at ``tca_s`` is ``ref(tca) + h * n + v * z`` with ``n`` the horizontal
unit vector perpendicular to the relative horizontal velocity, and at t = 0 it is that point
minus ``velocity * tca``. A static pop-up obstacle is placed the same way (``n`` perpendicular to
the track) and appears ``popup_ahead_s`` before the reference reaches it.

Families (chosen with :attr:`EncounterConfig.family_weights`):

``head_on``       heading ``180 +- head_on_deviation_deg``;
``overtaking``    heading ``0 +- overtaking_deviation_deg``, speed below the ownship's by at
                  least ``min_closing_mps`` (the ownship overtakes);
``crossing``      relative heading uniform in ``crossing_angle_deg`` on either side;
``converging_vertical``  any heading (horizontal closing speed at least ``min_closing_mps``)
                  with a vertical rate in ``vertical_rate_mps``, climbing or descending
                  through the ownship's altitude near ``tca_s``;
``multi``         2 or 3 (``multi_intruders``) intruders of the four families above, each with
                  its own ``tca_s``;
``popup_static``  a static sphere that appears ``popup_ahead_s`` (30-60 s) ahead on or near the
                  path.

Conditions (a draw that breaks one is thrown away and the whole encounter drawn again, so the
distributions above are conditioned on them):

- *warning*: for ``warning_s`` (25 s) after a threat becomes known (t = 0, or ``appears_s`` for a
  pop-up), the unequipped track stays outside its zone. In particular the ownship never starts
  inside a zone.

World dimensions (all off by default; :data:`CONDITIONS` names the presets of the held-out
study's table):

*manoeuvres*  ``turn_rate_deg_s`` (magnitude; left or right at random) from
              ``turn_start_before_tca_s`` before the threat's ``tca_s`` (for
              ``turn_duration_s``, default to the end of the run): a ``manoeuvres`` segment.
              The threat is placed by its *straight* geometry, so the turn is what the planner
              is not told; the warning condition is checked on the true (turning) path.
*surveillance*  a class of :data:`SURVEILLANCE_CLASSES` (``exact``, ``adsb``, ``radar``) or a
              section of the file format; its ``seed`` is drawn per encounter.
*wind*        a steady wind of ``wind_speed_mps`` towards ``wind_direction_deg`` and
              ``turbulence`` (Dryden level; its ``seed`` drawn per encounter).
*rules*       ``right_of_way``: every equipped aircraft applies the rules of the air.
*traffic*     ``equipped_traffic``: each intruder is a traffic aircraft that flies its own
              splinecas planner along its straight path (its reference) instead of an
              obstacle.

Random draws for a dimension happen only when it is switched on, so the default encounters are
those of generator version 1.

Feasibility (recorded, not enforced): an encounter is *feasible* when at least one of a fixed
set of simple escape manoeuvres keeps the aircraft outside every zone (distance to the centre at
least ``radius_m``) until the end of the run. The escapes start ``reaction_s`` after the last
threat becomes known, from the reference state then: keep straight; a level turn at the
aircraft's bank limit (30 deg: 5.7 m/s^2 at 30 m/s, radius 159 m) to the left or right until the
heading has changed by 30, 60, 90, 120, 150 or 180 deg, then straight on; or a straight climb or
descent at ``escape_climb_deg``. Each of these is exactly flyable by the point-mass model at
constant speed (bank is an input, and the load factor 1/cos(30 deg) = 1.15 and the thrust needed
are inside the Aerosonde's limits), so a feasible encounter is certainly avoidable; an
infeasible one may still be (the set is not exhaustive), so the flag is conservative. In a
steady wind the escapes are flown in the air mass, which drifts with the wind; they are checked
against the threats' true paths (turns included; a traffic aircraft on its reference), and
turbulence and surveillance errors are ignored.

Reproducibility: encounter ``i`` of a campaign with seed ``s`` is drawn from
``numpy.random.default_rng(numpy.random.SeedSequence(s, spawn_key=(i,)))`` (:func:`encounter_rng`;
the same stream as ``SeedSequence(s).spawn(i + 1)[i]``), so it does not depend on how many
encounters the campaign has, on the order they are run in or on the machine that runs them.
:data:`GENERATOR_VERSION` changes whenever the same seed would give different encounters.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..aircraft import get_preset
from ..obstacles import SphereObstacle
from ..scenario import PlannerSettings, Scenario, scenario_to_dict
from ..world.wind import TURBULENCE_LEVELS

__all__ = [
    "CONDITIONS",
    "DEFAULT_FAMILY_WEIGHTS",
    "FAMILIES",
    "GENERATOR_VERSION",
    "INTRUDER_FAMILIES",
    "SINGLE_INTRUDER_WEIGHTS",
    "SURVEILLANCE_CLASSES",
    "TURBULENCE_LEVELS",
    "Encounter",
    "EncounterConfig",
    "Threat",
    "campaign_encounter",
    "condition_config",
    "encounter_data",
    "encounter_id",
    "encounter_rng",
    "generate_encounter",
    "generate_encounters",
    "write_encounter",
]

GENERATOR_VERSION = 1
"""Version of the sampling scheme; the same (seed, index, config) gives the same encounter."""

FAMILIES = ("head_on", "overtaking", "crossing", "converging_vertical", "multi", "popup_static")
"""The geometry families, in the order used for sampling."""

INTRUDER_FAMILIES = FAMILIES[:4]
"""Families of a single moving intruder (also the members of ``multi``)."""

DEFAULT_FAMILY_WEIGHTS = {"head_on": 1.0, "overtaking": 1.0, "crossing": 2.0,
                          "converging_vertical": 1.0, "multi": 1.0, "popup_static": 1.0}
"""Relative weights of the families (crossing counts double: it covers every angle)."""

SURVEILLANCE_CLASSES: dict[str, dict[str, float] | None] = {
    "exact": None,
    "adsb": {"update_s": 1.0, "position_sigma_m": 15.0, "altitude_sigma_m": 10.0,
             "velocity_sigma_mps": 1.5, "latency_s": 0.5},
    "radar": {"update_s": 1.0, "position_sigma_m": 50.0, "altitude_sigma_m": 30.0,
              "velocity_sigma_mps": 4.0, "latency_s": 0.5},
}
"""Surveillance classes: the scenario file's ``surveillance`` section (its ``seed`` is drawn
per encounter). ``exact``: no section, the ownship knows every intruder's state exactly."""


_ESCAPE_HEADINGS_DEG = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
_ESCAPE_STEP_S = 0.2


SINGLE_INTRUDER_WEIGHTS = {"head_on": 1.0, "overtaking": 1.0, "crossing": 2.0,
                           "converging_vertical": 1.0}
"""The family weights of the condition presets: one intruder, every geometry."""

_REPLAN_2S = {"horizon_s": 100.0, "step_s": 0.2, "replan_s": 2.0}

CONDITIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "straight": ("straight intruder, exact knowledge",
                 {"family_weights": SINGLE_INTRUDER_WEIGHTS}),
    "turn3": ("the intruder starts a 3 deg/s turn 5-40 s before closest approach",
              {"family_weights": SINGLE_INTRUDER_WEIGHTS, "turn_rate_deg_s": (3.0, 3.0)}),
    "turn6": ("the same at 6 deg/s",
              {"family_weights": SINGLE_INTRUDER_WEIGHTS, "turn_rate_deg_s": (6.0, 6.0)}),
    "turn3-replan2": ("turn3 with replans every 2 s",
                      {"family_weights": SINGLE_INTRUDER_WEIGHTS, "turn_rate_deg_s": (3.0, 3.0),
                       "planner": _REPLAN_2S}),
    "adsb": ("reports with ADS-B-like errors (1 s, 15 m, 1.5 m/s, 0.5 s latency)",
             {"family_weights": SINGLE_INTRUDER_WEIGHTS, "surveillance": "adsb"}),
    "radar": ("reports with radar-like errors (1 s, 50 m, 4 m/s, 0.5 s latency)",
              {"family_weights": SINGLE_INTRUDER_WEIGHTS, "surveillance": "radar"}),
    "wind8": ("steady 8 m/s wind from any direction (known to the planner)",
              {"family_weights": SINGLE_INTRUDER_WEIGHTS, "wind_speed_mps": (8.0, 8.0)}),
    "wind8-moderate": ("steady 8 m/s wind plus moderate Dryden turbulence (not known)",
                       {"family_weights": SINGLE_INTRUDER_WEIGHTS,
                        "wind_speed_mps": (8.0, 8.0), "turbulence": "moderate"}),
    "turn6-replan2": ("turn6 with replans every 2 s",
                      {"family_weights": SINGLE_INTRUDER_WEIGHTS, "turn_rate_deg_s": (6.0, 6.0),
                       "planner": _REPLAN_2S}),
    "mixed": ("all mixed: the intruder may turn at 0-6 deg/s, ADS-B-like reports, 8 m/s wind "
              "and moderate turbulence",
              {"family_weights": SINGLE_INTRUDER_WEIGHTS, "turn_rate_deg_s": (0.0, 6.0),
               "surveillance": "adsb", "wind_speed_mps": (8.0, 8.0),
               "turbulence": "moderate"}),
    "equipped-head-on": ("both aircraft equipped with splinecas, head-on",
                         {"family_weights": {"head_on": 1.0}, "equipped_traffic": True,
                          "intruder_speed_mps": (22.0, 32.0)}),
    "equipped-crossing": ("both aircraft equipped with splinecas, crossing",
                          {"family_weights": {"crossing": 1.0}, "equipped_traffic": True,
                           "intruder_speed_mps": (22.0, 32.0)}),
    # the overtaken aircraft at least 5 % above the Aerosonde's 20 m/s minimum airspeed (a
    # schedule within 1 % of a limit leaves its planner no speed to manoeuvre with, and no pilot
    # cruises on the stall margin); with min_closing_mps = 8 that is 21-22 m/s
    "equipped-overtaking": ("both aircraft equipped with splinecas, the ownship overtaking",
                            {"family_weights": {"overtaking": 1.0}, "equipped_traffic": True,
                             "intruder_speed_mps": (21.0, 23.0)}),
    "equipped-head-on-rules": ("equipped-head-on, both aircraft under the rules of the air",
                               {"family_weights": {"head_on": 1.0}, "equipped_traffic": True,
                                "intruder_speed_mps": (22.0, 32.0), "right_of_way": True}),
    "equipped-crossing-rules": ("equipped-crossing, both aircraft under the rules of the air",
                                {"family_weights": {"crossing": 1.0}, "equipped_traffic": True,
                                 "intruder_speed_mps": (22.0, 32.0), "right_of_way": True}),
    "equipped-overtaking-rules": ("equipped-overtaking, both under the rules of the air",
                                  {"family_weights": {"overtaking": 1.0},
                                   "equipped_traffic": True,
                                   "intruder_speed_mps": (21.0, 23.0), "right_of_way": True}),
    "equipped-head-on-replan2": ("equipped-head-on with replans every 2 s",
                                 {"family_weights": {"head_on": 1.0},
                                  "equipped_traffic": True,
                                  "intruder_speed_mps": (22.0, 32.0), "planner": _REPLAN_2S}),
    "equipped-crossing-replan2": ("equipped-crossing with replans every 2 s",
                                  {"family_weights": {"crossing": 1.0},
                                   "equipped_traffic": True,
                                   "intruder_speed_mps": (22.0, 32.0),
                                   "planner": _REPLAN_2S}),
}
"""Named presets, one per condition of the earlier held-out study: name -> (description, the
:class:`EncounterConfig` fields it sets). 150 m zones, the Aerosonde at 30 m/s."""


def condition_config(name: str, base: EncounterConfig | None = None) -> EncounterConfig:
    """The encounter settings of a named condition (:data:`CONDITIONS`).

    Parameters
    ----------
    name : str
        A key of :data:`CONDITIONS`.
    base : EncounterConfig, optional
        Settings the preset is applied on top of (default: the defaults).

    Returns
    -------
    EncounterConfig
        With ``condition`` set to ``name``.
    """
    if name not in CONDITIONS:
        raise ValueError(f"condition: expected one of {', '.join(CONDITIONS)}, got {name!r}")
    data = (base or EncounterConfig()).to_dict()
    data.update(CONDITIONS[name][1])
    data["condition"] = name
    return EncounterConfig.from_dict(data)


def encounter_id(index: int) -> str:
    """The encounter's identifier, ``enc-000123`` (at least six digits).

    Parameters
    ----------
    index : int
        Encounter index.

    Returns
    -------
    str
    """
    return f"enc-{index:06d}"


def _pair(name: str, value: Any, *, low: float = -math.inf, allow_equal: bool = True,
          integer: bool = False) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (low, high) of numbers, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a > b or (not allow_equal and a == b):
        raise ValueError(f"{name}: expected finite numbers with low <= high, got {value!r}")
    if a < low:
        raise ValueError(f"{name}: expected low >= {low:g}, got {value!r}")
    if integer:
        if a != int(a) or b != int(b):
            raise ValueError(f"{name}: expected whole numbers, got {value!r}")
        return int(a), int(b)
    return a, b


def _number(name: str, value: Any, *, low: float = 0.0, strict: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (x <= low if strict else x < low):
        raise ValueError(f"{name}: expected a finite number {'>' if strict else '>='} {low:g}, "
                         f"got {value!r}")
    return x


@dataclass(frozen=True)
class EncounterConfig:
    """How encounters are sampled (ranges are uniform ``(low, high)``).

    Parameters
    ----------
    radius_m : float
        Protection-zone radius of every threat, m (the paper uses 200).
    tca_s : (float, float)
        Time of the closest horizontal approach of the unequipped track, s.
    horizontal_miss_m : (float, float)
        Horizontal miss distance at ``tca_s``, m (side left or right with equal odds).
    vertical_miss_m : (float, float)
        Magnitude of the vertical miss at ``tca_s``, m (above or below with equal odds).
    intruder_speed_mps : (float, float)
        Intruder horizontal speed, m/s.
    head_on_deviation_deg : float
        Head-on intruders fly ``180 +- this``, deg.
    overtaking_deviation_deg : float
        Overtaken intruders fly ``0 +- this``, deg.
    crossing_angle_deg : (float, float)
        Magnitude of a crossing intruder's relative heading, deg (sign random).
    vertical_rate_mps : (float, float)
        Magnitude of a converging intruder's vertical speed, m/s (climb or descent).
    multi_intruders : (int, int)
        Number of intruders of the ``multi`` family.
    popup_ahead_s : (float, float)
        How long before the reference reaches a pop-up obstacle it appears, s.
    min_closing_mps : float
        Smallest horizontal closing speed of an intruder, m/s (it makes ``tca_s`` well defined).
    warning_s : float
        The unequipped track stays outside a zone this long after the threat is known, s.
    post_tca_s : float
        The run lasts until the last ``tca_s`` plus this, s (rounded up to a whole second).
    max_duration_s : float or None
        Cap on the run's duration, s (None: no cap). Short caps make quick test campaigns.
    ownship_speed_mps : float
        Ownship and reference speed, m/s.
    altitude_m : float
        Ownship altitude, m.
    family_weights : mapping of str to float
        Relative weight of each family in :data:`FAMILIES` (missing ones weigh 0); stored as a
        tuple of ``(family, weight)`` pairs in :data:`FAMILIES` order.
    aircraft : str
        Aircraft preset name.
    planner : PlannerSettings
        The scenarios' planner section (horizon, step, replan period).
    reaction_s : float
        Delay before an escape manoeuvre of the feasibility check starts, s.
    escape_climb_deg : float
        Flight-path angle of the climb and descent escapes, deg (capped by the aircraft).
    max_tries : int
        Draws per encounter before giving up (only an impossible configuration needs many).
    condition : str
        Name of the preset these settings came from (:data:`CONDITIONS`), or ``""``; recorded
        in the manifest and the summary, it changes nothing by itself.
    turn_rate_deg_s : (float, float)
        Magnitude of each intruder's turn rate, deg/s (left or right with equal odds);
        ``(0, 0)``: intruders fly straight. The turn is a ``manoeuvres`` segment of the
        scenario file: the ownship is never told.
    turn_start_before_tca_s : (float, float)
        How long before its ``tca_s`` an intruder starts turning, s (not before t = 0).
    turn_duration_s : float or None
        How long the turn lasts, s (None: to the end of the run).
    surveillance : str or mapping
        A class of :data:`SURVEILLANCE_CLASSES` (``exact``, ``adsb``, ``radar``) or a
        ``surveillance`` section of the file format (without ``seed``).
    wind_speed_mps : (float, float)
        Steady wind speed, m/s (``(0, 0)``: calm air, no ``wind`` section).
    wind_direction_deg : (float, float)
        Direction the air mass moves *towards*, deg from +x towards +y (the ownship flies +x).
    turbulence : str
        Dryden turbulence level (:data:`TURBULENCE_LEVELS`), with a wind section only.
    equipped_traffic : bool
        Every intruder is a traffic aircraft flying its own splinecas planner (``traffic`` in
        the file): its reference is its straight path. Intruder families only (no pop-ups) and
        intruder speeds within the aircraft's limits.
    right_of_way : bool
        Every equipped aircraft applies the rules of the air (``rules: {right_of_way: true}``
        in the file). It draws nothing: the same seed gives the same encounters either way.
    """

    radius_m: float = 150.0
    tca_s: tuple[float, float] = (40.0, 90.0)
    horizontal_miss_m: tuple[float, float] = (0.0, 300.0)
    vertical_miss_m: tuple[float, float] = (0.0, 60.0)
    intruder_speed_mps: tuple[float, float] = (15.0, 35.0)
    head_on_deviation_deg: float = 15.0
    overtaking_deviation_deg: float = 10.0
    crossing_angle_deg: tuple[float, float] = (30.0, 150.0)
    vertical_rate_mps: tuple[float, float] = (1.0, 4.0)
    multi_intruders: tuple[int, int] = (2, 3)
    popup_ahead_s: tuple[float, float] = (30.0, 60.0)
    min_closing_mps: float = 8.0
    warning_s: float = 25.0
    post_tca_s: float = 40.0
    max_duration_s: float | None = None
    ownship_speed_mps: float = 30.0
    altitude_m: float = 1000.0
    family_weights: Any = field(default_factory=lambda: dict(DEFAULT_FAMILY_WEIGHTS))
    aircraft: str = "aerosonde"
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    reaction_s: float = 1.0
    escape_climb_deg: float = 10.0
    max_tries: int = 1000
    condition: str = ""
    turn_rate_deg_s: tuple[float, float] = (0.0, 0.0)
    turn_start_before_tca_s: tuple[float, float] = (5.0, 40.0)
    turn_duration_s: float | None = None
    surveillance: Any = "exact"
    wind_speed_mps: tuple[float, float] = (0.0, 0.0)
    wind_direction_deg: tuple[float, float] = (0.0, 360.0)
    turbulence: str = "none"
    equipped_traffic: bool = False
    right_of_way: bool = False

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        self._check_world()
        set_(self, "radius_m", _number("radius_m", self.radius_m))
        set_(self, "tca_s", _pair("tca_s", self.tca_s, low=0.0))
        set_(self, "horizontal_miss_m", _pair("horizontal_miss_m", self.horizontal_miss_m,
                                              low=0.0))
        set_(self, "vertical_miss_m", _pair("vertical_miss_m", self.vertical_miss_m, low=0.0))
        set_(self, "intruder_speed_mps", _pair("intruder_speed_mps", self.intruder_speed_mps,
                                               low=0.0))
        if self.intruder_speed_mps[1] <= 0.0:
            raise ValueError("intruder_speed_mps: expected a positive high end")
        for name in ("head_on_deviation_deg", "overtaking_deviation_deg"):
            set_(self, name, _number(name, getattr(self, name), strict=False))
        set_(self, "crossing_angle_deg", _pair("crossing_angle_deg", self.crossing_angle_deg,
                                               low=0.0))
        if self.crossing_angle_deg[1] > 180.0:
            raise ValueError(f"crossing_angle_deg: expected angles within [0, 180] deg, got "
                             f"{self.crossing_angle_deg!r}")
        set_(self, "vertical_rate_mps", _pair("vertical_rate_mps", self.vertical_rate_mps,
                                              low=0.0))
        set_(self, "multi_intruders", _pair("multi_intruders", self.multi_intruders, low=1,
                                            integer=True))
        set_(self, "popup_ahead_s", _pair("popup_ahead_s", self.popup_ahead_s, low=0.0))
        for name in ("min_closing_mps", "warning_s", "post_tca_s", "reaction_s"):
            set_(self, name, _number(name, getattr(self, name), strict=False))
        if self.max_duration_s is not None:
            set_(self, "max_duration_s", _number("max_duration_s", self.max_duration_s))
        set_(self, "ownship_speed_mps", _number("ownship_speed_mps", self.ownship_speed_mps))
        set_(self, "altitude_m", _number("altitude_m", self.altitude_m, low=-math.inf))
        set_(self, "escape_climb_deg", _number("escape_climb_deg", self.escape_climb_deg))
        if isinstance(self.max_tries, bool) or not isinstance(self.max_tries, int) \
                or self.max_tries < 1:
            raise ValueError(f"max_tries: expected a positive integer, got {self.max_tries!r}")
        set_(self, "family_weights", _weights(self.family_weights))
        aircraft = get_preset(self.aircraft)          # raises for an unknown preset
        lo, hi = aircraft.limits.speed_mps
        if not lo <= self.ownship_speed_mps <= hi:
            raise ValueError(f"ownship_speed_mps: expected a speed within the aircraft's limits "
                             f"[{lo:g}, {hi:g}] m/s, got {self.ownship_speed_mps:g}")
        if not isinstance(self.planner, PlannerSettings):
            raise ValueError(f"planner: expected a PlannerSettings, got "
                             f"{type(self.planner).__name__}")
        weights = dict(self.family_weights)
        if (weights.get("overtaking", 0.0) > 0.0 or weights.get("multi", 0.0) > 0.0) and \
                self.intruder_speed_mps[0] > self.ownship_speed_mps - self.min_closing_mps:
            raise ValueError("intruder_speed_mps: expected a low end at most ownship_speed_mps - "
                             "min_closing_mps, so that overtaking intruders (also members of "
                             "multi) can be drawn")
        if weights.get("popup_static", 0.0) > 0.0 and self.popup_ahead_s[0] > self.tca_s[1]:
            raise ValueError("popup_ahead_s: expected a low end at most the high end of tca_s")
        if self.equipped_traffic:
            if weights.get("popup_static", 0.0) > 0.0:
                raise ValueError("family_weights: expected no popup_static with "
                                 "equipped_traffic (a pop-up obstacle is not an aircraft)")
            if not (lo <= self.intruder_speed_mps[0] and self.intruder_speed_mps[1] <= hi):
                raise ValueError(f"intruder_speed_mps: expected speeds within the aircraft's "
                                 f"limits [{lo:g}, {hi:g}] m/s with equipped_traffic, got "
                                 f"{self.intruder_speed_mps!r}")
        if isinstance(self.surveillance, Mapping):
            self._check_sections()

    def _check_sections(self) -> None:
        """Check the scenario sections these settings write that nothing above checks (a
        ``surveillance`` mapping) by the scenario loader's rules, on a scenario assembled as
        every encounter's is: a bad key or value is refused here, not in every encounter."""
        from ..scenario import ScenarioError, parse_scenario

        own = _own_track(self, (0.0, 0.0, 0.0))
        data = encounter_data("config", "", self.planner.horizon_s, self, own, [],
                              {**self.surveillance, "seed": 0}, None)
        try:
            parse_scenario(data, "config")
        except ScenarioError as exc:
            raise ValueError(" ".join(str(exc).split())) from None

    def _check_world(self) -> None:
        """Validate the world's dimensions (manoeuvres, surveillance, wind, traffic)."""
        set_ = object.__setattr__
        if not isinstance(self.condition, str):
            raise ValueError(f"condition: expected a string, got {self.condition!r}")
        set_(self, "turn_rate_deg_s", _pair("turn_rate_deg_s", self.turn_rate_deg_s, low=0.0))
        set_(self, "turn_start_before_tca_s", _pair("turn_start_before_tca_s",
                                                    self.turn_start_before_tca_s, low=0.0))
        if self.turn_duration_s is not None:
            set_(self, "turn_duration_s", _number("turn_duration_s", self.turn_duration_s))
        if isinstance(self.surveillance, str):
            if self.surveillance not in SURVEILLANCE_CLASSES:
                raise ValueError(f"surveillance: expected one of "
                                 f"{', '.join(SURVEILLANCE_CLASSES)} or a surveillance section, "
                                 f"got {self.surveillance!r}")
        elif isinstance(self.surveillance, Mapping):
            if "seed" in self.surveillance:
                raise ValueError("surveillance: expected no seed (each encounter draws its own)")
            set_(self, "surveillance", dict(self.surveillance))
        else:
            raise ValueError(f"surveillance: expected a class name or a mapping, got "
                             f"{self.surveillance!r}")
        set_(self, "wind_speed_mps", _pair("wind_speed_mps", self.wind_speed_mps, low=0.0))
        set_(self, "wind_direction_deg", _pair("wind_direction_deg", self.wind_direction_deg))
        if self.turbulence not in TURBULENCE_LEVELS:
            raise ValueError(f"turbulence: expected one of {', '.join(TURBULENCE_LEVELS)}, got "
                             f"{self.turbulence!r}")
        if self.wind_speed_mps[1] >= self.ownship_speed_mps:
            raise ValueError(f"wind_speed_mps: expected less than ownship_speed_mps = "
                             f"{self.ownship_speed_mps:g} (the ownship must make way), got "
                             f"{self.wind_speed_mps!r}")
        if not isinstance(self.equipped_traffic, bool):
            raise ValueError(f"equipped_traffic: expected true or false, got "
                             f"{self.equipped_traffic!r}")
        if not isinstance(self.right_of_way, bool):
            raise ValueError(f"right_of_way: expected true or false, got "
                             f"{self.right_of_way!r}")

    @property
    def has_wind(self) -> bool:
        """Whether the encounters carry a ``wind`` section (steady wind or turbulence)."""
        return self.wind_speed_mps[1] > 0.0 or self.turbulence != "none"

    @property
    def weights(self) -> dict[str, float]:
        """The family weights as a mapping."""
        return dict(self.family_weights)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (what a campaign's manifest stores)."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "family_weights":
                value = {k: float(w) for k, w in value}
            elif name == "planner":
                value = _planner_section(value)
            elif isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, dict):
                value = dict(value)
            out[name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EncounterConfig:
        """The inverse of :meth:`to_dict` (unknown keys are an error)."""
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"config: unknown keys {', '.join(unknown)}")
        values = dict(data)
        if isinstance(values.get("planner"), Mapping):
            known = {f.name for f in fields(PlannerSettings)}
            bad = sorted(set(values["planner"]) - known)
            if bad:
                raise ValueError(f"config: planner: unknown keys {', '.join(map(str, bad))} "
                                 f"(known: {', '.join(sorted(known))})")
            values["planner"] = PlannerSettings(**values["planner"])
        for name in ("tca_s", "horizontal_miss_m", "vertical_miss_m", "intruder_speed_mps",
                     "crossing_angle_deg", "vertical_rate_mps", "multi_intruders",
                     "popup_ahead_s", "turn_rate_deg_s", "turn_start_before_tca_s",
                     "wind_speed_mps", "wind_direction_deg"):
            if name in values:
                if not isinstance(values[name], (list, tuple)):
                    raise ValueError(f"config: {name}: expected a range [low, high], got "
                                     f"{values[name]!r}")
                values[name] = tuple(values[name])
        return cls(**values)


def _planner_section(p: PlannerSettings) -> dict[str, Any]:
    """The scenario file's ``planner`` section of these settings (the manifest records the
    same mapping); ``schedule_slip_m`` only when set, so that the encounters and manifests
    of the settings without it are those written before it existed."""
    out = {"horizon_s": p.horizon_s, "step_s": p.step_s, "replan_s": p.replan_s,
           "basis": p.basis, "degree": p.degree, "control_points": p.control_points}
    if p.schedule_slip_m is not None:
        out["schedule_slip_m"] = p.schedule_slip_m
    return out


def _weights(value: Any) -> tuple[tuple[str, float], ...]:
    try:
        items = dict(value.items() if isinstance(value, Mapping) else value)
    except (TypeError, ValueError):
        raise ValueError(f"family_weights: expected a mapping of family to weight, "
                         f"got {value!r}") from None
    unknown = sorted(set(items) - set(FAMILIES))
    if unknown:
        raise ValueError(f"family_weights: expected families among {', '.join(FAMILIES)}, got "
                         f"{', '.join(map(str, unknown))}")
    out = []
    for fam in FAMILIES:
        w = items.get(fam, 0.0)
        out.append((fam, _number(f"family_weights[{fam}]", w, strict=False)))
    if not sum(w for _, w in out) > 0.0:
        raise ValueError("family_weights: expected at least one positive weight")
    return tuple(out)


@dataclass(frozen=True)
class Threat:
    """The sampled geometry of one obstacle of an encounter (see the module notes).

    Parameters
    ----------
    id : str
        The obstacle's id in the scenario.
    family : str
        ``head_on``, ``overtaking``, ``crossing``, ``converging_vertical`` or ``popup_static``.
    tca_s : float
        Time of the closest horizontal approach of the unequipped track, s.
    horizontal_miss_m : float
        Horizontal miss at ``tca_s``, m (>= 0).
    side : int
        +1: the threat passes on the ownship's left (+y side of its track); -1: on its right.
    vertical_miss_m : float
        Threat altitude minus ownship altitude at ``tca_s``, m.
    speed_mps : float
        Horizontal speed, m/s (0 for a static obstacle).
    heading_deg : float or None
        Heading relative to the ownship's, deg (None for a static obstacle).
    vertical_rate_mps : float
        Vertical speed, m/s.
    appears_s : float
        When the threat becomes known, s.
    turn_rate_deg_s : float, optional
        Its turn rate while it manoeuvres, deg/s (+ counter-clockwise; 0: straight).
    turn_start_s : float or None, optional
        When the turn starts, s (None: no turn).
    """

    id: str
    family: str
    tca_s: float
    horizontal_miss_m: float
    side: int
    vertical_miss_m: float
    speed_mps: float
    heading_deg: float | None
    vertical_rate_mps: float
    appears_s: float
    turn_rate_deg_s: float = 0.0
    turn_start_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain mapping."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class Encounter:
    """One sampled encounter: its scenario and how it was drawn.

    Parameters
    ----------
    index : int
        Index in the campaign.
    id : str
        ``enc-000123``; also the scenario's name.
    family : str
        One of :data:`FAMILIES`.
    scenario : Scenario
        The format-1 scenario to fly.
    threats : tuple of Threat
        The geometry of each obstacle, in scenario order (by ``tca_s``).
    feasible : bool
        Whether an escape manoeuvre of the feasibility check clears every zone.
    escape : str
        The first such manoeuvre (``"straight"``, ``"left-90"``, ``"climb"``, ...) or ``""``.
    tries : int
        Draws needed to meet the warning condition.
    data : dict
        The scenario as a file-format mapping (what ``--export`` writes; ``scenario`` is
        ``parse_scenario(data)``).
    wind_mps : tuple of 3 floats
        The steady wind, m/s.
    surveillance : str
        The surveillance class (or ``"custom"``).
    turbulence : str
        The turbulence level (``"none"`` in calm air).
    traffic : int
        How many intruders are equipped traffic aircraft.
    """

    index: int
    id: str
    family: str
    scenario: Scenario
    threats: tuple[Threat, ...]
    feasible: bool
    escape: str
    tries: int
    data: dict[str, Any] = field(default_factory=dict)
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    surveillance: str = "exact"
    turbulence: str = "none"
    traffic: int = 0

    @property
    def primary(self) -> Threat:
        """The threat met first (smallest ``tca_s``)."""
        return self.threats[0]

    def params(self) -> dict[str, Any]:
        """Flat geometry parameters (those of :attr:`primary`, plus counts), for tables."""
        p = self.primary
        return {"family": self.family, "n_obstacles": len(self.threats),
                "duration_s": self.scenario.duration_s, "tca_s": p.tca_s,
                "horizontal_miss_m": p.horizontal_miss_m, "miss_side": p.side,
                "vertical_miss_m": p.vertical_miss_m,
                "intruder_speed_mps": p.speed_mps if p.family != "popup_static" else None,
                "intruder_heading_deg": p.heading_deg, "vertical_rate_mps": p.vertical_rate_mps,
                "appears_s": p.appears_s, "last_tca_s": max(t.tca_s for t in self.threats),
                "feasible": self.feasible, "escape": self.escape, "tries": self.tries,
                "radius_m": self.scenario_radius_m,
                "turn_rate_deg_s": p.turn_rate_deg_s if p.turn_start_s is not None else None,
                "turn_start_s": p.turn_start_s,
                "wind_speed_mps": float(np.linalg.norm(self.wind_mps)),
                "turbulence": self.turbulence, "surveillance": self.surveillance,
                "traffic": self.traffic}

    @property
    def scenario_radius_m(self) -> float:
        """The zone radius of the encounter's threats, m."""
        entries = list(self.data.get("obstacles") or []) + list(self.data.get("traffic") or [])
        return float(entries[0]["radius_m"]) if entries else math.nan

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a file-format mapping (a deep copy of :attr:`data`)."""
        import copy

        return copy.deepcopy(self.data)


# --------------------------------------------------------------------------------------------
# sampling

def encounter_rng(seed: int, index: int) -> np.random.Generator:
    """The random stream of encounter ``index`` of a campaign with ``seed``.

    Parameters
    ----------
    seed : int
        Campaign seed (non-negative).
    index : int
        Encounter index (non-negative).
    """
    for name, value in (("seed", seed), ("index", index)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def _uniform(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    return float(rng.uniform(pair[0], pair[1])) if pair[1] > pair[0] else float(pair[0])


def _sign(rng: np.random.Generator) -> int:
    return 1 if rng.random() < 0.5 else -1


def _draw_intruder(rng: np.random.Generator, family: str, cfg: EncounterConfig,
                   ident: str, v_track: float) -> Threat | None:
    """One intruder's geometry (None: this draw has too little horizontal closing speed)."""
    speed_lo, speed_hi = cfg.intruder_speed_mps
    tca = round(_uniform(rng, cfg.tca_s), 3)
    miss_h = round(_uniform(rng, cfg.horizontal_miss_m), 3)
    side = _sign(rng)
    miss_v = round(_sign(rng) * _uniform(rng, cfg.vertical_miss_m), 3)
    rate = 0.0
    if family == "head_on":
        heading = 180.0 + _uniform(rng, (-cfg.head_on_deviation_deg, cfg.head_on_deviation_deg))
        speed = _uniform(rng, (speed_lo, speed_hi))
    elif family == "overtaking":
        heading = _uniform(rng, (-cfg.overtaking_deviation_deg, cfg.overtaking_deviation_deg))
        speed = _uniform(rng, (speed_lo, min(speed_hi, v_track - cfg.min_closing_mps)))
    elif family == "crossing":
        heading = _sign(rng) * _uniform(rng, cfg.crossing_angle_deg)
        speed = _uniform(rng, (speed_lo, speed_hi))
    elif family == "converging_vertical":
        heading = _uniform(rng, (-180.0, 180.0))
        speed = _uniform(rng, (speed_lo, speed_hi))
        rate = round(_sign(rng) * _uniform(rng, cfg.vertical_rate_mps), 4)
    else:
        raise ValueError(f"family: expected one of {', '.join(INTRUDER_FAMILIES)}, got {family!r}")
    heading, speed = round(heading, 4), round(speed, 4)
    h = math.radians(heading)
    rel = np.array([speed * math.cos(h) - v_track, speed * math.sin(h)])
    if np.hypot(*rel) < max(cfg.min_closing_mps, 1e-6):
        return None
    return Threat(ident, family, tca, miss_h, side, miss_v, speed, heading, rate, 0.0)


def _draw_popup(rng: np.random.Generator, cfg: EncounterConfig, ident: str) -> Threat:
    tca = _uniform(rng, (max(cfg.tca_s[0], cfg.popup_ahead_s[0]), cfg.tca_s[1]))
    ahead = _uniform(rng, (cfg.popup_ahead_s[0], min(cfg.popup_ahead_s[1], tca)))
    tca, ahead = round(tca, 3), round(ahead, 3)
    miss_h = round(_uniform(rng, cfg.horizontal_miss_m), 3)
    side = _sign(rng)
    miss_v = round(_sign(rng) * _uniform(rng, cfg.vertical_miss_m), 3)
    return Threat(ident, "popup_static", tca, miss_h, side, miss_v, 0.0, None, 0.0,
                  max(0.0, round(tca - ahead, 3)))


def _place(threat: Threat, cfg: EncounterConfig, v_own: float) -> SphereObstacle:
    """The obstacle whose straight track meets the reference track with the threat's geometry.

    ``v_own`` is the reference's ground speed along +x, m/s.
    """
    own_at_tca = np.array([v_own * threat.tca_s, 0.0, cfg.altitude_m])
    if threat.heading_deg is None:                      # static: perpendicular to the track
        velocity = np.zeros(3)
        normal = np.array([0.0, 1.0])
    else:
        h = math.radians(threat.heading_deg)
        velocity = np.array([threat.speed_mps * math.cos(h), threat.speed_mps * math.sin(h),
                             threat.vertical_rate_mps])
        rel = velocity[:2] - np.array([v_own, 0.0])
        normal = np.array([-rel[1], rel[0]]) / np.hypot(rel[0], rel[1])
        if normal[1] < 0.0 or (normal[1] == 0.0 and normal[0] < 0.0):
            normal = -normal                           # side +1 is the ownship's left (+y)
    at_tca = own_at_tca + np.array([*(threat.side * threat.horizontal_miss_m * normal),
                                    threat.vertical_miss_m])
    centre = at_tca - velocity * threat.tca_s
    return SphereObstacle(tuple(float(c) for c in centre), cfg.radius_m,
                          tuple(float(v) for v in velocity), threat.appears_s, threat.id)


def _min_distance_linear(p0: NDArray[np.float64], w: NDArray[np.float64], t0: float,
                         t1: float) -> float:
    """Smallest ``|p0 + w t|`` over ``t`` in ``[t0, t1]`` (closed form)."""
    ww = float(w @ w)
    t = 0.0 if ww == 0.0 else -float(p0 @ w) / ww
    t = min(max(t, t0), t1)
    return float(np.linalg.norm(p0 + w * t))


def _warning_ok(obstacles: tuple[SphereObstacle, ...], cfg: EncounterConfig,
                v_track: float) -> bool:
    """Whether the unequipped track stays outside every straight threat's zone for warning_s."""
    v_own = np.array([v_track, 0.0, 0.0])
    own0 = np.array([0.0, 0.0, cfg.altitude_m])
    for ob in obstacles:
        rel0 = np.asarray(ob.center_m) - own0
        w = np.asarray(ob.velocity_mps) - v_own
        start = max(ob.appears_s, 0.0)
        if _min_distance_linear(rel0, w, start, start + cfg.warning_s) <= ob.radius_m:
            return False
    return True


@dataclass(frozen=True)
class _OwnTrack:
    """The unequipped ownship: ground speed along +x, the wind, its airspeed and air heading."""

    speed_mps: float
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading_rad: float = 0.0
    airspeed_mps: float = 30.0


def _own_track(cfg: EncounterConfig, wind: tuple[float, float, float]) -> _OwnTrack:
    """Fly +x over the ground at airspeed ``ownship_speed_mps`` in a steady ``wind``.

    The ground speed is kept within the aircraft's speed limits (the scenario loader checks a
    reference's speed against them): in a strong tailwind the ground speed is capped at the
    top of the range and the aircraft flies slower through the air, in a strong headwind
    raised to the bottom and it flies faster.
    """
    v = cfg.ownship_speed_mps
    wx, wy, _ = wind
    if wx == 0.0 and wy == 0.0:
        return _OwnTrack(v, wind, 0.0, v)
    lo, hi = get_preset(cfg.aircraft).limits.speed_mps
    ground = round(min(max(wx + math.sqrt(v * v - wy * wy), lo), hi), 6)
    air = (ground - wx, -wy)                       # crab so that the ground track is +x
    return _OwnTrack(ground, wind, math.atan2(air[1], air[0]), math.hypot(*air))


def _escape_tracks(cfg: EncounterConfig, own: _OwnTrack, t_start: float,
                   t_s: NDArray[np.float64]) -> tuple[list[str], NDArray[np.float64]]:
    """Positions (M, N, 3) of the escape manoeuvres at times ``t_s``, and their names.

    Each escape is flown at constant airspeed in the air mass (a turn at the bank limit is a
    circle there), which drifts with the steady wind; before ``t_start`` it is the reference.
    """
    aircraft = get_preset(cfg.aircraft)
    v = own.airspeed_mps
    lo, hi = aircraft.limits.bank_rad
    bank = min(-lo, hi)
    omega = aircraft.gravity_mps2 * math.tan(bank) / v       # turn rate, rad/s
    g_lo, g_hi = aircraft.limits.flight_path_rad
    climb = min(math.radians(cfg.escape_climb_deg), g_hi)
    descent = max(-math.radians(cfg.escape_climb_deg), g_lo)
    tau = np.maximum(t_s - t_start, 0.0)
    n_moves = 1 + 2 * len(_ESCAPE_HEADINGS_DEG) + 2
    # written in place, each value by the formula it always had (the arrays of a generation
    # were 1.6 ms of its 3 ms): the displacements in the air-mass frame, heading 0, per
    # escape and axis, then the tracks from them
    move = np.zeros((n_moves, 3, t_s.size))
    names: list[str] = ["straight"]
    move[0, 0] = v * tau
    row = 1
    for angle_deg in _ESCAPE_HEADINGS_DEG:
        turn = math.radians(angle_deg)
        t_turn = turn / omega
        in_turn = np.minimum(tau, t_turn)
        after = tau - in_turn
        x = (v / omega) * np.sin(omega * in_turn) + after * v * math.cos(turn)
        lateral = (v / omega) * (1.0 - np.cos(omega * in_turn)) + after * v * math.sin(turn)
        for sign, label in ((1.0, "left"), (-1.0, "right")):  # (the same but for y's sign)
            move[row, 0] = x
            move[row, 1] = sign * lateral
            names.append(f"{label}-{angle_deg:g}")
            row += 1
    for gamma, label in ((climb, "climb"), (descent, "descend")):
        move[row, 0] = tau * v * math.cos(gamma)
        move[row, 2] = tau * v * math.sin(gamma)
        names.append(label)
        row += 1
    c, s_ = math.cos(own.heading_rad), math.sin(own.heading_rad)
    start = np.array([own.speed_mps * min(t_start, float(t_s[-1])), 0.0, cfg.altitude_m])
    wind = np.asarray(own.wind_mps, dtype=float)
    mx, my, mz = move[:, 0], move[:, 1], move[:, 2]
    # rotated to the heading, from the start, drifting with the wind after t_start
    tracks = np.empty((n_moves, t_s.size, 3))
    tracks[..., 0] = start[0] + (c * mx - s_ * my) + wind[0] * tau
    tracks[..., 1] = start[1] + (s_ * mx + c * my) + wind[1] * tau
    tracks[..., 2] = start[2] + mz + wind[2] * tau
    # before t_start: the reference
    early = t_s <= t_start
    tracks[:, early, 0] = own.speed_mps * np.minimum(t_s[early], t_start)
    tracks[:, early, 1] = 0.0
    tracks[:, early, 2] = cfg.altitude_m
    return names, tracks


def _feasibility(truth: list[tuple[float, float, NDArray[np.float64]]],
                 t: NDArray[np.float64], cfg: EncounterConfig, own: _OwnTrack
                 ) -> tuple[bool, str]:
    """Whether an escape clears every zone; ``truth``: (radius, appears_s, centres (N, 3))."""
    t_start = max(max(appears for _, appears, _ in truth), 0.0) + cfg.reaction_s
    names, tracks = _escape_tracks(cfg, own, t_start, t)
    clear = np.ones(len(names), dtype=bool)
    for radius, appears, centre in truth:
        dist = np.linalg.norm(tracks - centre[None], axis=-1)       # (M, N)
        dist = np.where(t[None, :] >= appears, dist, np.inf)
        clear &= dist.min(axis=1) >= radius
    hits = np.flatnonzero(clear)
    return (True, names[int(hits[0])]) if hits.size else (False, "")


def _true_centres(scenario: Scenario, t: NDArray[np.float64]
                  ) -> list[tuple[float, float, NDArray[np.float64]]]:
    """(radius, appears_s, true centre at ``t``) of every threat the unequipped ownship meets.

    Obstacles move along their true path (manoeuvres included); a traffic aircraft, which
    avoids nobody when nobody is equipped, along its own reference.
    """
    out = []
    true_motions = getattr(scenario, "obstacle_motions", None)
    motions = true_motions() if callable(true_motions) else [None] * len(scenario.obstacles)
    for ob, motion in zip(scenario.obstacles, motions, strict=True):
        centre = ob.center_at(t) if motion is None else \
            np.asarray(motion.position_at(t), dtype=float)
        out.append((float(ob.radius_m), float(ob.appears_s), centre))
    for tr in getattr(scenario, "traffic", ()) or ():
        out.append((float(tr.radius_m), 0.0, tr.reference.sample(t)[0]))
    return out


def generate_encounter(rng: np.random.Generator, index: int = 0,
                       config: EncounterConfig | None = None) -> Encounter:
    """Draw one encounter.

    Parameters
    ----------
    rng : numpy.random.Generator
        The random stream (consumed); see :func:`encounter_rng` for a campaign's streams.
    index : int, optional
        Index of the encounter (sets its id ``enc-000123``).
    config : EncounterConfig, optional
        Sampling ranges and settings (default: :class:`EncounterConfig`).

    Returns
    -------
    Encounter
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"index: expected a non-negative integer, got {index!r}")
    cfg = EncounterConfig() if config is None else config
    if not isinstance(cfg, EncounterConfig):
        raise ValueError(f"config: expected an EncounterConfig, got {type(cfg).__name__}")
    return _generate(rng, int(index), cfg)


def _draw_world(rng: np.random.Generator, cfg: EncounterConfig) -> tuple[float, float, float]:
    """The steady wind of one encounter, m/s (drawn only when the config has wind)."""
    if cfg.wind_speed_mps[1] == 0.0:
        return (0.0, 0.0, 0.0)
    speed = round(_uniform(rng, cfg.wind_speed_mps), 3)
    direction = math.radians(round(_uniform(rng, cfg.wind_direction_deg), 3))
    return (round(speed * math.cos(direction), 4), round(speed * math.sin(direction), 4), 0.0)


def _draw_turns(rng: np.random.Generator, threats: list[Threat], cfg: EncounterConfig,
                duration_s: float) -> list[Threat]:
    """Give each moving threat its turn (when the config asks for turns)."""
    if cfg.turn_rate_deg_s[1] == 0.0:
        return threats
    out = []
    for th in threats:
        if th.heading_deg is None:
            out.append(th)
            continue
        rate = round(_sign(rng) * _uniform(rng, cfg.turn_rate_deg_s), 4)
        start = round(max(0.0, th.tca_s - _uniform(rng, cfg.turn_start_before_tca_s)), 3)
        if rate == 0.0 or start >= duration_s:
            out.append(th)
        else:
            out.append(replace(th, turn_rate_deg_s=rate, turn_start_s=start))
    return out


def _duration(threats: list[Threat], cfg: EncounterConfig) -> float:
    duration = float(math.ceil(max(th.tca_s for th in threats) + cfg.post_tca_s))
    return duration if cfg.max_duration_s is None else min(duration, cfg.max_duration_s)


def _heading_speed(velocity: NDArray[np.float64]) -> tuple[float, float, float]:
    """Heading (deg), speed (m/s) and flight-path angle (deg) of a velocity."""
    speed = float(np.linalg.norm(velocity))
    heading = math.degrees(math.atan2(velocity[1], velocity[0]))
    gamma = math.degrees(math.asin(velocity[2] / speed)) if speed > 0 else 0.0
    return round(heading, 6), round(speed, 6), round(gamma, 6)


def _threat_entry(ob: SphereObstacle, th: Threat, cfg: EncounterConfig,
                  wind: tuple[float, float, float], duration_s: float) -> tuple[str, dict]:
    """The file-format entry of one threat: (``obstacles`` or ``traffic``, mapping)."""
    if cfg.equipped_traffic and th.heading_deg is not None:
        ground = np.asarray(ob.velocity_mps, dtype=float)
        air = ground - np.asarray(wind)
        heading, airspeed, gamma = _heading_speed(air)
        g_heading, g_speed, g_gamma = _heading_speed(ground)
        start = [float(c) for c in ob.center_m]
        return "traffic", {
            "id": ob.id, "aircraft": cfg.aircraft,
            "start": {"position_m": start, "speed_mps": airspeed, "heading_deg": heading,
                      "flight_path_deg": gamma},
            "reference": {"kind": "line", "start_m": start, "heading_deg": g_heading,
                          "flight_path_deg": g_gamma, "speed_mps": g_speed},
            "radius_m": ob.radius_m}
    entry: dict[str, Any] = {"id": ob.id, "center_m": [float(c) for c in ob.center_m]}
    if ob.is_moving:
        entry["velocity_mps"] = [float(v) for v in ob.velocity_mps]
    entry["radius_m"] = ob.radius_m
    entry["appears_s"] = ob.appears_s
    if th.turn_start_s is not None:
        length = duration_s - th.turn_start_s if cfg.turn_duration_s is None else \
            cfg.turn_duration_s
        entry["manoeuvres"] = [{"start_s": th.turn_start_s, "duration_s": round(length, 3),
                                "turn_rate_deg_s": th.turn_rate_deg_s}]
    return "obstacles", entry


def _surveillance_section(rng: np.random.Generator, cfg: EncounterConfig
                          ) -> tuple[str, dict[str, Any] | None]:
    if isinstance(cfg.surveillance, str):
        base = SURVEILLANCE_CLASSES[cfg.surveillance]
        label = cfg.surveillance
    else:
        base, label = cfg.surveillance, "custom"
    if base is None:
        return label, None
    return label, {**base, "seed": int(rng.integers(0, 2**31 - 1))}


def encounter_data(scenario_name: str, description: str, duration_s: float,
                   cfg: EncounterConfig, own: _OwnTrack, entries: list[tuple[str, dict]],
                   surveillance: dict[str, Any] | None, wind_seed: int | None
                   ) -> dict[str, Any]:
    """Assemble an encounter's scenario as a file-format mapping (``docs/scenario-format.md``).

    Parameters
    ----------
    scenario_name : str
        The scenario's ``name``.
    description : str
        Its ``description``.
    duration_s : float
        Simulated time, s.
    cfg : EncounterConfig
        Aircraft, altitude, speed and planner settings.
    own : _OwnTrack
        The ownship's ground speed along +x, the steady wind and its crab heading.
    entries : list of (str, dict)
        ``("obstacles", entry)`` or ``("traffic", entry)`` per threat.
    surveillance : dict or None
        The ``surveillance`` section (None: exact knowledge).
    wind_seed : int or None
        Seed of the turbulence (with a ``wind`` section).

    Returns
    -------
    dict
        Plain data, ready for ``yaml.safe_dump`` and ``parse_scenario``.
    """
    start = [0.0, 0.0, float(cfg.altitude_m)]
    data: dict[str, Any] = {
        "format": 1, "name": scenario_name, "description": description,
        "duration_s": duration_s, "aircraft": cfg.aircraft,
        "ownship": {"position_m": list(start), "speed_mps": round(own.airspeed_mps, 6),
                    "heading_deg": round(math.degrees(own.heading_rad), 9)
                    if own.heading_rad else 0.0, "flight_path_deg": 0.0},
        "reference": {"kind": "line", "start_m": list(start), "heading_deg": 0.0,
                      "flight_path_deg": 0.0, "speed_mps": round(own.speed_mps, 6)},
        "obstacles": [e for kind, e in entries if kind == "obstacles"],
        "planner": _planner_section(cfg.planner),
    }
    traffic = [e for kind, e in entries if kind == "traffic"]
    if traffic:
        data["traffic"] = traffic
    if surveillance is not None:
        data["surveillance"] = surveillance
    if cfg.has_wind:
        data["wind"] = {"velocity_mps": list(own.wind_mps), "turbulence": cfg.turbulence}
        if wind_seed is not None:
            data["wind"]["seed"] = wind_seed
    if cfg.right_of_way:
        data["rules"] = {"right_of_way": True}
    return data


def _sampled_warning_ok(scenario: Scenario, cfg: EncounterConfig) -> bool:
    """The warning condition checked on a 0.1 s grid against the true paths (manoeuvres)."""
    t = np.arange(0.0, scenario.duration_s + 1e-9, 0.1)
    own = scenario.reference.sample(t)[0]
    for radius, appears, centre in _true_centres(scenario, t):
        start = max(appears, 0.0)
        window = (t >= start) & (t <= start + cfg.warning_s)
        if window.any() and np.min(np.linalg.norm(own[window] - centre[window], axis=1)) <= \
                radius:
            return False
    return True


def _generate(rng: np.random.Generator, index: int, cfg: EncounterConfig) -> Encounter:
    from ..scenario import parse_scenario

    names = [f for f, _ in cfg.family_weights]
    weights = np.array([w for _, w in cfg.family_weights])
    family = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    ident = encounter_id(index)
    tries = 0
    while True:
        if tries >= cfg.max_tries:
            raise ValueError(f"config: no {family} encounter meeting the warning condition "
                             f"(warning_s = {cfg.warning_s:g} s) in {cfg.max_tries} draws")
        tries += 1
        # the wind is part of the draw: a strong headwind can leave an overtaking intruder no
        # speed that is slower than the ownship's ground speed by min_closing_mps
        own = _own_track(cfg, _draw_world(rng, cfg))
        drawn = _draw_threats(rng, family, cfg, own.speed_mps)
        if drawn is None:
            continue
        threats = [replace(th, id=f"{'popup' if th.family == 'popup_static' else 'intruder'}"
                                  f"{k + 1}")
                   for k, th in enumerate(sorted(drawn, key=lambda th: th.tca_s))]
        obstacles = tuple(_place(th, cfg, own.speed_mps) for th in threats)
        if not _warning_ok(obstacles, cfg, own.speed_mps):
            continue
        duration = _duration(threats, cfg)
        threats = _draw_turns(rng, threats, cfg, duration)
        entries = [_threat_entry(ob, th, cfg, own.wind_mps, duration)
                   for ob, th in zip(obstacles, threats, strict=True)]
        data = encounter_data(ident, _describe(family, threats), duration, cfg, own, entries,
                              None, None)
        if any(th.turn_start_s is not None for th in threats):
            if not _sampled_warning_ok(parse_scenario(data, f"campaign:{ident}"), cfg):
                continue
        break
    label, surveillance = _surveillance_section(rng, cfg)
    wind_seed = int(rng.integers(0, 2**31 - 1)) if cfg.turbulence != "none" else None
    data = encounter_data(ident, _describe(family, threats), duration, cfg, own, entries,
                          surveillance, wind_seed)
    scenario = parse_scenario(data, f"campaign:{ident}")
    t = np.arange(0.0, duration + 0.5 * _ESCAPE_STEP_S, _ESCAPE_STEP_S)
    feasible, escape = _feasibility(_true_centres(scenario, t), t, cfg, own)
    return Encounter(index, ident, family, scenario, tuple(threats), feasible, escape, tries,
                     data, own.wind_mps, label, cfg.turbulence,
                     sum(1 for kind, _ in entries if kind == "traffic"))


def _draw_threats(rng: np.random.Generator, family: str, cfg: EncounterConfig,
                  v_track: float) -> list[Threat] | None:
    if family == "popup_static":
        return [_draw_popup(rng, cfg, "popup")]
    if family == "multi":
        lo, hi = cfg.multi_intruders
        count = int(rng.integers(lo, hi + 1))
        out = []
        for k in range(count):
            member = INTRUDER_FAMILIES[int(rng.integers(len(INTRUDER_FAMILIES)))]
            threat = _draw_intruder(rng, member, cfg, f"intruder{k + 1}", v_track)
            if threat is None:
                return None
            out.append(threat)
        return out
    threat = _draw_intruder(rng, family, cfg, "intruder1", v_track)
    return None if threat is None else [threat]


def _describe(family: str, threats: list[Threat]) -> str:
    parts = []
    for th in threats:
        side = "left" if th.side > 0 else "right"
        what = (f"{th.id} ({th.family}) static, appears at {th.appears_s:g} s"
                if th.heading_deg is None else
                f"{th.id} ({th.family}) heading {th.heading_deg:g} deg at {th.speed_mps:g} m/s"
                + (f", vertical rate {th.vertical_rate_mps:g} m/s" if th.vertical_rate_mps else ""))
        parts.append(f"{what}; horizontal CPA at {th.tca_s:g} s, {th.horizontal_miss_m:g} m on "
                     f"the {side}, {th.vertical_miss_m:g} m vertical")
    return f"Campaign encounter ({family}): " + "; ".join(parts)


def campaign_encounter(seed: int, index: int, config: EncounterConfig | None = None
                       ) -> Encounter:
    """Encounter ``index`` of the campaign with ``seed`` (independent of the campaign's size).

    Parameters
    ----------
    seed : int
        Campaign seed.
    index : int
        Encounter index.
    config : EncounterConfig, optional
        Sampling settings.
    """
    return generate_encounter(encounter_rng(seed, index), index, config)


def generate_encounters(seed: int, n: int, config: EncounterConfig | None = None, *,
                        start: int = 0) -> Iterator[Encounter]:
    """Encounters ``start .. start + n - 1`` of the campaign with ``seed``, lazily.

    Parameters
    ----------
    seed : int
        Campaign seed.
    n : int
        How many.
    config : EncounterConfig, optional
        Sampling settings.
    start : int, optional
        First index.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n: expected a non-negative integer, got {n!r}")
    for i in range(start, start + int(n)):
        yield campaign_encounter(seed, i, config)


def write_encounter(encounter: Encounter | Scenario, path: str | os.PathLike) -> Path:
    """Write an encounter's scenario as a format-1 YAML file (``splinecas run`` reads it).

    Parameters
    ----------
    encounter : Encounter or Scenario
        What to write.
    path : str or path-like
        Output ``.yaml`` file; its directory is created if needed.

    Returns
    -------
    Path
        The file written.
    """
    import yaml

    if isinstance(encounter, Encounter):
        scenario, data = encounter.scenario, encounter.to_dict()
    elif isinstance(encounter, Scenario):
        scenario, data = encounter, scenario_to_dict(encounter)
    else:
        raise ValueError(f"encounter: expected an Encounter or a Scenario, got "
                         f"{type(encounter).__name__}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"# {scenario.name}: written by splinecas.campaign (generator version " \
             f"{GENERATOR_VERSION})\n"
    text = yaml.safe_dump(data, sort_keys=False, width=100)
    out.write_text(header + text, encoding="utf-8")
    return out
