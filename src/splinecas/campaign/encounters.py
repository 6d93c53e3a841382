"""Encounter generator: random, reproducible, avoidable encounters as format-1 scenarios.

Every encounter has the ownship at ``(0, 0, altitude_m)`` flying heading 0 (+x) at
``ownship_speed_mps`` on a straight, level line reference that starts where the ownship is, so
the *unequipped* aircraft (no avoidance) flies exactly ``reference.sample(t)``. Each threat is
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

Feasibility (recorded, not enforced): an encounter is *feasible* when at least one of a fixed
set of simple escape manoeuvres keeps the aircraft outside every zone (distance to the centre at
least ``radius_m``) until the end of the run. The escapes start ``reaction_s`` after the last
threat becomes known, from the reference state then: keep straight; a level turn at the
aircraft's bank limit (30 deg: 5.7 m/s^2 at 30 m/s, radius 159 m) to the left or right until the
heading has changed by 30, 60, 90, 120, 150 or 180 deg, then straight on; or a straight climb or
descent at ``escape_climb_deg``. Each of these is exactly flyable by the point-mass model at
constant speed (bank is an input, and the load factor 1/cos(30 deg) = 1.15 and the thrust needed
are inside the Aerosonde's limits), so a feasible encounter is certainly avoidable; an
infeasible one may still be (the set is not exhaustive), so the flag is conservative.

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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..aircraft import get_preset
from ..obstacles import SphereObstacle
from ..reference import LineReference
from ..scenario import OwnshipInitial, PlannerSettings, Scenario, scenario_to_dict

__all__ = [
    "DEFAULT_FAMILY_WEIGHTS",
    "FAMILIES",
    "GENERATOR_VERSION",
    "INTRUDER_FAMILIES",
    "Encounter",
    "EncounterConfig",
    "Threat",
    "campaign_encounter",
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

_ESCAPE_HEADINGS_DEG = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
_ESCAPE_STEP_S = 0.2


def encounter_id(index: int) -> str:
    """The encounter's identifier, ``enc-000123`` (at least six digits)."""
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

    def __post_init__(self) -> None:
        set_ = object.__setattr__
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
                value = {"horizon_s": value.horizon_s, "step_s": value.step_s,
                         "replan_s": value.replan_s, "basis": value.basis,
                         "degree": value.degree, "control_points": value.control_points}
            elif isinstance(value, tuple):
                value = list(value)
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
            values["planner"] = PlannerSettings(**values["planner"])
        for name in ("tca_s", "horizontal_miss_m", "vertical_miss_m", "intruder_speed_mps",
                     "crossing_angle_deg", "vertical_rate_mps", "multi_intruders",
                     "popup_ahead_s"):
            if name in values:
                values[name] = tuple(values[name])
        return cls(**values)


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
    """

    index: int
    id: str
    family: str
    scenario: Scenario
    threats: tuple[Threat, ...]
    feasible: bool
    escape: str
    tries: int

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
                "feasible": self.feasible, "escape": self.escape, "tries": self.tries}

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a format-1 mapping (:func:`splinecas.scenario.scenario_to_dict`)."""
        return scenario_to_dict(self.scenario)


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
                   ident: str) -> Threat | None:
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
        speed = _uniform(rng, (speed_lo, min(speed_hi,
                                             cfg.ownship_speed_mps - cfg.min_closing_mps)))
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
    rel = np.array([speed * math.cos(h) - cfg.ownship_speed_mps, speed * math.sin(h)])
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


def _place(threat: Threat, cfg: EncounterConfig) -> SphereObstacle:
    """The obstacle whose straight track meets the reference track with the threat's geometry."""
    v_own = cfg.ownship_speed_mps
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


def _warning_ok(obstacles: tuple[SphereObstacle, ...], cfg: EncounterConfig) -> bool:
    v_own = np.array([cfg.ownship_speed_mps, 0.0, 0.0])
    own0 = np.array([0.0, 0.0, cfg.altitude_m])
    for ob in obstacles:
        rel0 = np.asarray(ob.center_m) - own0
        w = np.asarray(ob.velocity_mps) - v_own
        start = max(ob.appears_s, 0.0)
        if _min_distance_linear(rel0, w, start, start + cfg.warning_s) <= ob.radius_m:
            return False
    return True


def _escape_tracks(cfg: EncounterConfig, t_start: float, t_s: NDArray[np.float64]
                   ) -> tuple[list[str], NDArray[np.float64]]:
    """Positions (M, N, 3) of the escape manoeuvres at times ``t_s``, and their names."""
    aircraft = get_preset(cfg.aircraft)
    v = cfg.ownship_speed_mps
    lo, hi = aircraft.limits.bank_rad
    bank = min(-lo, hi)
    omega = aircraft.gravity_mps2 * math.tan(bank) / v       # turn rate, rad/s
    g_lo, g_hi = aircraft.limits.flight_path_rad
    climb = min(math.radians(cfg.escape_climb_deg), g_hi)
    descent = max(-math.radians(cfg.escape_climb_deg), g_lo)
    tau = np.maximum(t_s - t_start, 0.0)
    x_start = v * t_start
    names: list[str] = ["straight"]
    base = np.stack([v * t_s, np.zeros_like(t_s), np.full_like(t_s, cfg.altitude_m)], axis=-1)
    tracks = [base]
    for angle_deg in _ESCAPE_HEADINGS_DEG:
        turn = math.radians(angle_deg)
        t_turn = turn / omega
        in_turn = np.minimum(tau, t_turn)
        after = tau - in_turn
        for sign, label in ((1.0, "left"), (-1.0, "right")):
            x = x_start + (v / omega) * np.sin(omega * in_turn) + after * v * math.cos(turn)
            y = sign * ((v / omega) * (1.0 - np.cos(omega * in_turn)) + after * v * math.sin(turn))
            tracks.append(np.stack([x, y, np.full_like(t_s, cfg.altitude_m)], axis=-1))
            names.append(f"{label}-{angle_deg:g}")
    for gamma, label in ((climb, "climb"), (descent, "descend")):
        x = x_start + tau * v * math.cos(gamma)
        z = cfg.altitude_m + tau * v * math.sin(gamma)
        tracks.append(np.stack([x, np.zeros_like(t_s), z], axis=-1))
        names.append(label)
    return names, np.stack(tracks)


def _feasibility(obstacles: tuple[SphereObstacle, ...], duration_s: float,
                 cfg: EncounterConfig) -> tuple[bool, str]:
    t_start = max(max(ob.appears_s for ob in obstacles), 0.0) + cfg.reaction_s
    t = np.arange(0.0, duration_s + 0.5 * _ESCAPE_STEP_S, _ESCAPE_STEP_S)
    names, tracks = _escape_tracks(cfg, t_start, t)
    clear = np.ones(len(names), dtype=bool)
    for ob in obstacles:
        centre = ob.center_at(t)                                    # (N, 3)
        dist = np.linalg.norm(tracks - centre[None], axis=-1)       # (M, N)
        dist = np.where(t[None, :] >= ob.appears_s, dist, np.inf)
        clear &= dist.min(axis=1) >= ob.radius_m
    hits = np.flatnonzero(clear)
    return (True, names[int(hits[0])]) if hits.size else (False, "")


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


def _generate(rng: np.random.Generator, index: int, cfg: EncounterConfig) -> Encounter:
    names = [f for f, _ in cfg.family_weights]
    weights = np.array([w for _, w in cfg.family_weights])
    family = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    tries = 0
    while True:
        if tries >= cfg.max_tries:
            raise ValueError(f"config: no {family} encounter meeting the warning condition "
                             f"(warning_s = {cfg.warning_s:g} s) in {cfg.max_tries} draws")
        tries += 1
        drawn = _draw_threats(rng, family, cfg)
        if drawn is None:
            continue
        threats = [replace(th, id=f"{'popup' if th.family == 'popup_static' else 'intruder'}"
                                  f"{k + 1}")
                   for k, th in enumerate(sorted(drawn, key=lambda th: th.tca_s))]
        obstacles = tuple(_place(th, cfg) for th in threats)
        if _warning_ok(obstacles, cfg):
            break
    duration = float(math.ceil(max(th.tca_s for th in threats) + cfg.post_tca_s))
    if cfg.max_duration_s is not None:
        duration = min(duration, cfg.max_duration_s)
    feasible, escape = _feasibility(obstacles, duration, cfg)
    ident = encounter_id(index)
    start = (0.0, 0.0, cfg.altitude_m)
    scenario = Scenario(
        name=ident,
        description=_describe(family, threats),
        duration_s=duration,
        aircraft=get_preset(cfg.aircraft),
        ownship=OwnshipInitial(start, cfg.ownship_speed_mps, 0.0),
        reference=LineReference(start, 0.0, cfg.ownship_speed_mps),
        obstacles=obstacles,
        planner=cfg.planner,
        source=f"campaign:{ident}",
    )
    return Encounter(index, ident, family, scenario, tuple(threats), feasible, escape, tries)


def _draw_threats(rng: np.random.Generator, family: str,
                  cfg: EncounterConfig) -> list[Threat] | None:
    if family == "popup_static":
        return [_draw_popup(rng, cfg, "popup")]
    if family == "multi":
        lo, hi = cfg.multi_intruders
        count = int(rng.integers(lo, hi + 1))
        out = []
        for k in range(count):
            member = INTRUDER_FAMILIES[int(rng.integers(len(INTRUDER_FAMILIES)))]
            threat = _draw_intruder(rng, member, cfg, f"intruder{k + 1}")
            if threat is None:
                return None
            out.append(threat)
        return out
    threat = _draw_intruder(rng, family, cfg, "intruder1")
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

    scenario = encounter.scenario if isinstance(encounter, Encounter) else encounter
    if not isinstance(scenario, Scenario):
        raise ValueError(f"encounter: expected an Encounter or a Scenario, got "
                         f"{type(encounter).__name__}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"# {scenario.name}: written by splinecas.campaign (generator version " \
             f"{GENERATOR_VERSION})\n"
    text = yaml.safe_dump(scenario_to_dict(scenario), sort_keys=False, width=100)
    out.write_text(header + text, encoding="utf-8")
    return out
