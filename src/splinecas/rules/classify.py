"""Classification of an encounter by the rules of the air, and the decision it implies.

The rules (SERA.3210(c), 14 CFR 91.113(e)-(f), for aircraft "at approximately the same level"):

- **head-on** (approaching head-on or approximately so): both give way, each altering course
  to the right;
- **converging**: the aircraft that has the other on its right gives way and avoids passing
  ahead of it; the other (the other on its left) stands on, keeping its course and speed;
- **overtaking** (approaching from behind within 70 degrees of the other's plane of symmetry):
  the overtaking aircraft gives way and alters course to the right; the overtaken one stands
  on;
- an aircraft with the right of way still acts to avoid a collision the other is not avoiding
  (here: when the time to loss of separation drops below a last-resort threshold).

**Side of passing.** Sides are measured in the *relative* frame: with ``r`` the ownship's
position minus the intruder's and ``v_rel`` the ownship's velocity minus the intruder's, the
pass is on side ``sign(cross_z(v_rel, r))`` at closest approach: +1 (:attr:`Side.LEFT`) when the
ownship passes to the left of the intruder, -1 (:attr:`Side.RIGHT`) to its right. For a
head-on or an overtaking pair this is the usual left/right of the ownship's course; for a
converging pair, passing *behind* the intruder is a side too (the right when the intruder
crosses from right to left). Both aircraft of a pair compute the same number for the same pass
(``r`` and ``v_rel`` both change sign), so a pass is coordinated when both see the side the
rule asks for.

Conventions: x, y horizontal, z up, SI units; headings counter-clockwise from +x, bearings
positive to the left (see :mod:`splinecas.rules.geometry`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import real_number
from .geometry import closest_approach, cross_z, time_to_loss_s, vector3, wrap_angle

__all__ = ["ConflictClassifier", "Encounter", "EncounterClass", "Role", "RuleDecision",
           "RulesConfig", "Side", "classify_encounter", "decide", "giving_way_side"]


class EncounterClass(enum.StrEnum):
    """The class of an encounter as seen from the ownship."""

    NONE = "none"                        # not closing, or the intruder is not a moving aircraft
    HEAD_ON = "head-on"
    CONVERGING_RIGHT = "converging-right"  # the intruder converges from the ownship's right
    CONVERGING_LEFT = "converging-left"    # ... from its left
    OVERTAKING = "overtaking"            # the ownship overtakes the intruder
    OVERTAKEN = "overtaken"              # the intruder overtakes the ownship


class Role(enum.StrEnum):
    """The ownship's duty in the encounter."""

    GIVE_WAY = "give-way"
    STAND_ON = "stand-on"
    NONE = "none"  # no right-of-way rule applies (no conflict, or not at the same level)


class Side(enum.IntEnum):
    """A side of passing in the relative frame (module notes): +1 left, -1 right, 0 none."""

    LEFT = 1
    RIGHT = -1
    NONE = 0


RULE_TEXT = {
    EncounterClass.HEAD_ON: "SERA.3210(c)(1) / 91.113(e): head-on, alter course to the right",
    EncounterClass.CONVERGING_RIGHT: "SERA.3210(c)(2) / 91.113(d): converging, the other on "
                                     "the right: give way, do not pass ahead of it",
    EncounterClass.CONVERGING_LEFT: "SERA.3210(c)(2) / 91.113(d): converging, the other on "
                                    "the left: right of way, keep course and speed",
    EncounterClass.OVERTAKING: "SERA.3210(c)(3) / 91.113(f): overtaking, alter course to the "
                               "right",
    EncounterClass.OVERTAKEN: "SERA.3210(c)(3) / 91.113(f): being overtaken, right of way, "
                              "keep course and speed",
    EncounterClass.NONE: "no right-of-way rule: no converging conflict",
}


@dataclass(frozen=True)
class RulesConfig:
    """Thresholds of the classification, each with its reason.

    Parameters
    ----------
    head_on_deg : float
        Head-on when each aircraft sees the other within this angle of its nose, deg (default
        20). Then the heading difference is within 40 deg of reciprocal, a meeting in which
        neither has the other clearly on one side; SERA says only "head-on or approximately
        so". Beyond it one aircraft has the other clearly on its right and the converging rule
        splits the duties.
    overtaking_deg : float
        The ownship overtakes when the intruder sees it more than this angle from its nose
        (and they are closing), deg (default 110); it is overtaken when it sees the intruder
        so. SERA.3210(c)(3) defines overtaking
        as approaching from the rear "on a line forming an angle of less than 70 degrees with
        the plane of symmetry of the latter": 180 - 70 = 110 deg, the arc of a sidelight.
    same_level_m : float
        "At approximately the same level" when the vertical separation, now or at the
        predicted closest approach, is below this, m (default 152.4 = 500 ft, the offset
        between VFR and IFR semicircular cruising levels: aircraft closer than that are not
        separated by the level system).
    hysteresis_deg : float
        Angular band that a geometry must cross beyond a boundary before the class changes,
        deg (default 5): surveillance bearing noise of 1-2 deg and the few degrees a course
        changes between replans then cannot make the class flicker.
    hysteresis_m : float
        The same band for the same-level test, m (default 15: a few seconds of a 3 m/s
        climb, and about the noise of a barometric altitude report).
    last_resort_s : float
        A stand-on aircraft manoeuvres when the time to loss of separation falls below this,
        s (default 20). An aircraft at 30 m/s banked 30 deg needs about 8 s to move one 150 m
        zone radius sideways (``sqrt(2 R / (g tan 30))``), plus 2-3 s to roll in and up to a
        replan interval before it acts; 20 s keeps that with margin while leaving the give-way
        aircraft the first move (at typical closing speeds of 30-60 m/s it is 0.6-1.2 km).
    min_speed_mps : float
        An intruder slower than this horizontally is not treated as an aircraft in motion
        (no rule applies; plain avoidance), m/s (default 1).
    latch : bool
        Keep the class found at first detection of a conflict until the pair stops closing
        (default True). SERA.3210(c)(3)(i): later changes of relative position do not absolve
        the overtaking aircraft "until it is entirely past and clear"; and the avoidance itself
        changes the geometry (an aircraft turning right in a head-on soon sees the other on
        its left, i.e. "converging from the left"), so without a latch the roles would swap
        mid-manoeuvre. The side a give-way decision found at detection is held as well.
    head_on_keep_miss_m : float
        A head-on pair whose straight-line miss already passes left to left by at least this
        keeps that side and widens it, m (default 50; ``inf``: always to the right). The miss
        is one number for the pair (relative frame), so both aircraft take the same side: the
        coordination of the rule is kept, and the pair does not cross over. Forcing the
        cross-over measured worse: over 200 equipped head-on encounters, 8 losses of
        separation in 17 with 100-150 m misses on the left, none without the rules.
    """

    head_on_deg: float = 20.0
    overtaking_deg: float = 110.0
    same_level_m: float = 152.4
    hysteresis_deg: float = 5.0
    hysteresis_m: float = 15.0
    last_resort_s: float = 20.0
    min_speed_mps: float = 1.0
    latch: bool = True
    head_on_keep_miss_m: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "latch":
                if not isinstance(self.latch, bool):
                    raise ValueError(f"latch: expected True or False, got {self.latch!r}")
                continue
            if f.name == "head_on_keep_miss_m" and self.head_on_keep_miss_m == math.inf:
                continue
            real_number(f.name, getattr(self, f.name), non_negative=True)
        if not 0 < self.head_on_deg < 90:
            raise ValueError(f"head_on_deg: expected an angle in (0, 90), got {self.head_on_deg}")
        if not 90 <= self.overtaking_deg < 180:
            raise ValueError(f"overtaking_deg: expected an angle in [90, 180), "
                             f"got {self.overtaking_deg}")


@dataclass(frozen=True)
class Encounter:
    """The geometry of one ownship-intruder pair at one instant (horizontal angles in rad).

    Attributes
    ----------
    bearing_own_rad : float
        Bearing of the intruder from the ownship's nose (+ left), rad.
    bearing_intruder_rad : float
        Bearing of the ownship from the intruder's nose (+ left), rad.
    range_rate_mps : float
        Rate of change of the distance, m/s (negative: closing).
    vertical_separation_m : float
        Smaller of the vertical separation now and at the predicted closest approach, m.
    crossing : float
        ``cross_z(v_own, v_intruder)`` normalised by both speeds (+: the intruder moves to the
        ownship's left), the sine of the crossing angle.
    intruder_moving : bool
        The intruder's horizontal speed is at least ``min_speed_mps``.
    """

    bearing_own_rad: float
    bearing_intruder_rad: float
    range_rate_mps: float
    vertical_separation_m: float
    crossing: float
    intruder_moving: bool

    @classmethod
    def from_states(cls, own_position_m: ArrayLike, own_velocity_mps: ArrayLike,
                    intruder_position_m: ArrayLike, intruder_velocity_mps: ArrayLike,
                    min_speed_mps: float = 1.0) -> Encounter:
        """The geometry of a pair from positions (m) and velocities (m/s), shape (3,) each.

        Raises ValueError when the ownship has no horizontal speed (no heading to measure
        bearings from) or the two positions coincide horizontally.
        """
        po = vector3("own_position_m", own_position_m)
        vo = vector3("own_velocity_mps", own_velocity_mps)
        pi = vector3("intruder_position_m", intruder_position_m)
        vi = vector3("intruder_velocity_mps", intruder_velocity_mps)
        so, si = math.hypot(vo[0], vo[1]), math.hypot(vi[0], vi[1])
        if so <= 1e-9:
            raise ValueError("own_velocity_mps: expected a horizontal speed above zero")
        d = pi - po
        rng = math.hypot(d[0], d[1])
        if rng <= 1e-9:
            raise ValueError("intruder_position_m: expected a horizontal distance from the "
                             "ownship above zero")
        chi_o = math.atan2(vo[1], vo[0])
        chi_i = math.atan2(vi[1], vi[0]) if si > 1e-9 else chi_o
        b_own = wrap_angle(math.atan2(d[1], d[0]) - chi_o)
        b_int = wrap_angle(math.atan2(-d[1], -d[0]) - chi_i)
        rel_v = vi - vo
        rate = float(d @ rel_v) / float(math.sqrt(d @ d))
        cpa = closest_approach(po - pi, vo - vi)
        dz = min(abs(float(d[2])), abs(float(cpa.relative_position_m[2])))
        crossing = float(cross_z(vo, vi)) / (so * si) if si > 1e-9 else 0.0
        return cls(b_own, b_int, rate, dz, crossing, si >= min_speed_mps)


def _in_class(g: Encounter, cls: EncounterClass, cfg: RulesConfig, delta: float) -> bool:
    """Whether ``g`` lies in the region of ``cls`` widened by ``delta`` rad (narrowed when
    negative), taking the classes before it in ``_ORDER`` as excluded."""
    if cls is EncounterClass.OVERTAKING:
        return abs(g.bearing_intruder_rad) > math.radians(cfg.overtaking_deg) - delta
    if cls is EncounterClass.OVERTAKEN:
        return abs(g.bearing_own_rad) > math.radians(cfg.overtaking_deg) - delta
    if cls is EncounterClass.HEAD_ON:
        head = math.radians(cfg.head_on_deg) + delta
        return abs(g.bearing_own_rad) <= head and abs(g.bearing_intruder_rad) <= head
    if cls is EncounterClass.CONVERGING_RIGHT:
        return g.bearing_own_rad < delta
    if cls is EncounterClass.CONVERGING_LEFT:
        return g.bearing_own_rad > -delta
    return False


_ORDER = (EncounterClass.OVERTAKING, EncounterClass.OVERTAKEN, EncounterClass.HEAD_ON,
          EncounterClass.CONVERGING_RIGHT, EncounterClass.CONVERGING_LEFT)


def classify_encounter(geometry: Encounter, config: RulesConfig | None = None,
                       current: EncounterClass | None = None,
                       current_same_level: bool | None = None) -> tuple[EncounterClass, bool]:
    """The class of an encounter and whether the pair is at about the same level.

    The classes are tested in the order overtaking, overtaken, head-on, converging from the
    right, from the left; the first whose region holds the geometry wins.

    Parameters
    ----------
    geometry : Encounter
        The pair's geometry.
    config : RulesConfig, optional
        Thresholds (defaults).
    current, current_same_level : optional
        The class and level test found last time (hysteresis): the current class's region
        is widened by ``hysteresis_deg`` and every other region narrowed by it, so a geometry
        must cross a boundary by the band before the class changes; likewise the level test
        by ``hysteresis_m``.

    Returns
    -------
    (EncounterClass, bool)
        ``NONE`` when the pair is not closing or the intruder is not moving.
    """
    cfg = config or RulesConfig()
    band_m = cfg.hysteresis_m if current_same_level is not None else 0.0
    level = cfg.same_level_m + (band_m if current_same_level else -band_m)
    same_level = geometry.vertical_separation_m < level
    if geometry.range_rate_mps >= 0.0 or not geometry.intruder_moving:
        return EncounterClass.NONE, same_level
    band = math.radians(cfg.hysteresis_deg)
    sticky = current is not None and current is not EncounterClass.NONE
    for cls in _ORDER:
        delta = 0.0 if not sticky else (band if cls is current else -band)
        if _in_class(geometry, cls, cfg, delta):
            return cls, same_level
    for cls in _ORDER:  # inside every narrowed band: the nominal regions decide
        if _in_class(geometry, cls, cfg, 0.0):
            return cls, same_level
    return EncounterClass.CONVERGING_RIGHT, same_level  # bearing exactly 0, not head-on


@dataclass(frozen=True)
class RuleDecision:
    """What the rules ask of the ownship in one encounter.

    Attributes
    ----------
    encounter : EncounterClass
        The class.
    same_level : bool
        At about the same level (else no right-of-way rule applies).
    role : Role
        Give way, stand on, or none.
    side : Side
        The side of passing the ownship must take (relative frame, module notes), or
        ``Side.NONE`` when any side will do (stand-on, no rule).
    last_resort : bool
        A stand-on ownship must manoeuvre now: the time to loss of separation is below
        ``last_resort_s`` and the other is not (known to be) giving way. ``side`` is then the
        side of the predicted straight-line miss (widen it), or for a dead-centre miss the
        side the give-way aircraft is asked for.
    time_to_los_s : float
        Time to loss of separation used, s (inf: none predicted).
    rule : str
        The rule applied, for records.
    """

    encounter: EncounterClass
    same_level: bool
    role: Role
    side: Side
    last_resort: bool
    time_to_los_s: float
    rule: str

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping (strings, numbers, booleans; inf as None)."""
        return {"class": str(self.encounter), "same_level": self.same_level,
                "role": str(self.role), "side": int(self.side), "last_resort": self.last_resort,
                "time_to_los_s": None if math.isinf(self.time_to_los_s) else self.time_to_los_s,
                "rule": self.rule}


def _side_behind(crossing: float) -> Side:
    """The side on which the ownship passes behind an intruder whose motion has lateral
    component ``crossing`` (+: moving to the ownship's left): see the module notes."""
    if crossing > 0:
        return Side.RIGHT
    if crossing < 0:
        return Side.LEFT
    return Side.RIGHT  # parallel: keep to the right, like a head-on or overtaking pass


def _decision(cls: EncounterClass, same_level: bool, crossing: float, miss_m: float,
              t_los: float, cfg: RulesConfig, other_giving_way: bool | None) -> RuleDecision:
    if cls is EncounterClass.NONE or not same_level:
        rule = RULE_TEXT[EncounterClass.NONE] if cls is EncounterClass.NONE else \
            "no right-of-way rule: not at about the same level"
        return RuleDecision(cls, same_level, Role.NONE, Side.NONE, False, t_los, rule)
    rule = RULE_TEXT[cls]
    if cls is EncounterClass.HEAD_ON and miss_m >= cfg.head_on_keep_miss_m:
        return RuleDecision(cls, True, Role.GIVE_WAY, Side.LEFT, False, t_los,
                            rule + f"; already passing left to left ({miss_m:.0f} m): "
                                   f"widen it")
    if cls in (EncounterClass.HEAD_ON, EncounterClass.OVERTAKING):
        return RuleDecision(cls, True, Role.GIVE_WAY, Side.RIGHT, False, t_los, rule)
    if cls is EncounterClass.CONVERGING_RIGHT:
        return RuleDecision(cls, True, Role.GIVE_WAY, _side_behind(crossing), False, t_los,
                            rule)
    # stand-on: converging from the left, or being overtaken
    last = t_los < cfg.last_resort_s and other_giving_way is not True
    side = Side.NONE
    if last:
        # Widen the predicted miss on the side it already has: the miss is the same number
        # for both aircraft of the pair (relative frame), so a late give-way aircraft widening
        # it too adds to the manoeuvre. Only a dead-centre miss takes the side the give-way
        # aircraft is asked for. (Taking that side always put the ownship in front of an
        # overtaker closing from the right rear in three-intruders: a -13.6 m loss.)
        if abs(miss_m) > 1.0:
            side = Side.LEFT if miss_m > 0 else Side.RIGHT
        else:
            side = Side.RIGHT if cls is EncounterClass.OVERTAKEN else _side_behind(-crossing)
        rule += f"; last resort: time to loss of separation {t_los:.1f} s"
    return RuleDecision(cls, True, Role.STAND_ON, side, last, t_los, rule)


def decide(own_position_m: ArrayLike, own_velocity_mps: ArrayLike,
           intruder_position_m: ArrayLike, intruder_velocity_mps: ArrayLike,
           zone_radius_m: float, time_to_los_s: float | None = None, *,
           config: RulesConfig | None = None, encounter: EncounterClass | None = None,
           same_level: bool | None = None,
           other_giving_way: bool | None = None) -> RuleDecision:
    """The rules' decision for one pair (stateless; :class:`ConflictClassifier` adds memory).

    Parameters
    ----------
    own_position_m, intruder_position_m : array_like, shape (3,)
        Positions, m.
    own_velocity_mps, intruder_velocity_mps : array_like, shape (3,)
        Velocities, m/s. For the ownship its *course* is the better input during a manoeuvre
        (e.g. the reference velocity): the avoidance must not reclassify itself.
    zone_radius_m : float
        Protection-zone radius of the pair, m.
    time_to_los_s : float, optional
        Time to loss of separation, s; default: straight-line projection of both velocities
        (:func:`splinecas.rules.geometry.time_to_loss_s`).
    config : RulesConfig, optional
        Thresholds.
    encounter, same_level : optional
        A class (and level test) decided earlier, e.g. latched: used instead of classifying.
    other_giving_way : bool, optional
        True when the other aircraft is known to be giving way (intent broadcast): a stand-on
        ownship then never takes last-resort action. None (unknown) counts as not giving way
        once the straight-line projection still predicts a loss of separation.

    Returns
    -------
    RuleDecision
    """
    cfg = config or RulesConfig()
    radius = real_number("zone_radius_m", zone_radius_m, positive=True)
    geometry = Encounter.from_states(own_position_m, own_velocity_mps, intruder_position_m,
                                     intruder_velocity_mps, cfg.min_speed_mps)
    if time_to_los_s is None:
        t_los = time_to_loss_s(np.subtract(own_position_m, intruder_position_m),
                               np.subtract(own_velocity_mps, intruder_velocity_mps), radius)
    else:
        if isinstance(time_to_los_s, bool) or not isinstance(time_to_los_s, (int, float)) \
                or math.isnan(time_to_los_s) or time_to_los_s < 0:
            raise ValueError(f"time_to_los_s: expected a non-negative number or inf, "
                             f"got {time_to_los_s!r}")
        t_los = float(time_to_los_s)
    if encounter is None:
        encounter, level = classify_encounter(geometry, cfg)
        same_level = level if same_level is None else same_level
    elif same_level is None:
        same_level = classify_encounter(geometry, cfg)[1]
    rel_v = np.subtract(own_velocity_mps, intruder_velocity_mps)
    cpa = closest_approach(np.subtract(own_position_m, intruder_position_m), rel_v)
    h = math.hypot(rel_v[0], rel_v[1])
    miss = float(cross_z(rel_v, cpa.relative_position_m)) / h if h > 1e-9 else 0.0
    return _decision(EncounterClass(encounter), bool(same_level), geometry.crossing, miss,
                     t_los, cfg, other_giving_way)


_MIRROR = {EncounterClass.CONVERGING_LEFT: EncounterClass.CONVERGING_RIGHT,
           EncounterClass.OVERTAKEN: EncounterClass.OVERTAKING}


def _miss_m(relative_position_m: NDArray[np.float64], relative_velocity_mps: NDArray[np.float64]
            ) -> float:
    """Signed horizontal straight-line miss (relative frame, + left), m."""
    h = math.hypot(relative_velocity_mps[0], relative_velocity_mps[1])
    return float(cross_z(relative_velocity_mps, relative_position_m)) / h if h > 1e-9 else 0.0


def giving_way_side(encounter: EncounterClass, own_position_m: ArrayLike,
                    own_course_mps: ArrayLike, intruder_position_m: ArrayLike,
                    intruder_velocity_mps: ArrayLike, intruder_velocity_at_detection_mps: ArrayLike,
                    zone_radius_m: float, *, config: RulesConfig | None = None,
                    threshold_m: float = 10.0) -> Side:
    """The side a give-way aircraft is seen giving way on, for a stand-on ownship's last resort.

    A stand-on ownship (``encounter`` converging from the left, or overtaken) that must act
    after all should not fight a give-way aircraft that is already turning: the pass side is
    one number for the pair, so if the ownship widens the predicted miss on the side it has
    while the other moves it the rule's way, the two manoeuvres cancel and the pair can end
    on the wrong side (measured: an equipped crossing pair passed ahead, 243 m, after the
    stand-on's last resort turned left against the give-way's right turn). The other is seen
    giving way when its velocity change since the conflict was detected moved the straight-line
    miss (from the current positions, the ownship on its course) by at least ``threshold_m``
    towards the side its rule asks for.

    Parameters
    ----------
    encounter : EncounterClass
        The ownship's class of the encounter (latched).
    own_position_m, intruder_position_m : array_like, shape (3,)
        Current positions, m.
    own_course_mps : array_like, shape (3,)
        The ownship's course (reference velocity), m/s.
    intruder_velocity_mps, intruder_velocity_at_detection_mps : array_like, shape (3,)
        The other's velocity now and when the conflict was detected, m/s.
    zone_radius_m : float
        Protection radius of the pair, m.
    config : RulesConfig, optional
        Thresholds.
    threshold_m : float
        How far the other's change must have moved the miss, m (default 10: well above the
        miss jitter of a filtered track, well below the 150 m a give-way pass needs).

    Returns
    -------
    Side
        The give-way aircraft's required side (relative frame, the same number for both
        aircraft), or ``Side.NONE`` when the encounter has no give-way aircraft or it is not
        seen giving way.
    """
    cls = EncounterClass(encounter)
    if cls not in _MIRROR:
        return Side.NONE
    thr = real_number("threshold_m", threshold_m, non_negative=True)
    own = np.asarray(own_position_m, dtype=float)
    course = np.asarray(own_course_mps, dtype=float)
    other = np.asarray(intruder_position_m, dtype=float)
    v_now = np.asarray(intruder_velocity_mps, dtype=float)
    v_det = np.asarray(intruder_velocity_at_detection_mps, dtype=float)
    theirs = decide(other, v_det, own, course, zone_radius_m, config=config,
                    encounter=_MIRROR[cls], same_level=True)
    side = int(theirs.side)
    if not side:
        return Side.NONE
    rel = own - other
    moved = _miss_m(rel, course - v_now) - _miss_m(rel, course - v_det)
    return Side(side) if side * moved >= thr else Side.NONE


@dataclass
class _Track:
    cls: EncounterClass
    same_level: bool
    latched: bool
    first: RuleDecision | None
    first_t_s: float | None


class ConflictClassifier:
    """Classifies each intruder's encounter over successive replans, without flicker.

    One instance per ownship; call :meth:`update` for each intruder at each replan. The class
    follows the geometry with hysteresis (:func:`classify_encounter`); once a conflict is
    detected (a loss of separation predicted within ``lookahead_s``) and ``config.latch``
    is set, the class and level test are held until the pair stops closing.

    Parameters
    ----------
    config : RulesConfig, optional
        Thresholds.
    lookahead_s : float
        A predicted loss of separation within this time is a conflict, s (default 100, the
        planner's horizon).
    """

    def __init__(self, config: RulesConfig | None = None, lookahead_s: float = 100.0) -> None:
        if config is not None and not isinstance(config, RulesConfig):
            raise ValueError(f"config: expected RulesConfig, got {type(config).__name__}")
        self.config = config or RulesConfig()
        self.lookahead_s = real_number("lookahead_s", lookahead_s, positive=True)
        self._tracks: dict[str, _Track] = {}

    def update(self, intruder_id: str, t_s: float, own_position_m: ArrayLike,
               own_velocity_mps: ArrayLike, intruder_position_m: ArrayLike,
               intruder_velocity_mps: ArrayLike, zone_radius_m: float,
               time_to_los_s: float | None = None,
               other_giving_way: bool | None = None,
               detection_time_s: float | None = None) -> RuleDecision:
        """The decision for one intruder now (arguments as in :func:`decide`; ``t_s`` in s).

        ``detection_time_s`` (s, optional): the time to the predicted conflict by which it is
        detected (latched, first decision), when that is judged more widely than the loss of
        separation ``time_to_los_s`` that the last resort uses (e.g. the zone plus the
        planner's buffer); default ``time_to_los_s``.

        Returns
        -------
        RuleDecision
        """
        cfg = self.config
        radius = real_number("zone_radius_m", zone_radius_m, positive=True)
        geometry = Encounter.from_states(own_position_m, own_velocity_mps, intruder_position_m,
                                         intruder_velocity_mps, cfg.min_speed_mps)
        if time_to_los_s is None:
            time_to_los_s = time_to_loss_s(
                np.subtract(own_position_m, intruder_position_m),
                np.subtract(own_velocity_mps, intruder_velocity_mps), radius)
        track = self._tracks.get(intruder_id)
        closing = geometry.range_rate_mps < 0.0
        if track is not None and track.latched and closing:
            cls, level = track.cls, track.same_level
        else:
            cls, level = classify_encounter(
                geometry, cfg, None if track is None else track.cls,
                None if track is None else track.same_level)
            if track is None:
                track = _Track(cls, level, False, None, None)
                self._tracks[intruder_id] = track
            track.cls, track.same_level, track.latched = cls, level, False
        decision = decide(own_position_m, own_velocity_mps, intruder_position_m,
                          intruder_velocity_mps, radius, time_to_los_s, config=cfg,
                          encounter=cls, same_level=level, other_giving_way=other_giving_way)
        if (track.latched and closing and track.first is not None
                and decision.role is Role.GIVE_WAY and track.first.role is Role.GIVE_WAY):
            # the side found at detection is held too (the avoidance changes the miss)
            decision = replace(decision, side=track.first.side, rule=track.first.rule)
        detect = decision.time_to_los_s
        if detection_time_s is not None:
            if (isinstance(detection_time_s, bool)
                    or not isinstance(detection_time_s, (int, float))
                    or math.isnan(detection_time_s) or detection_time_s < 0):
                raise ValueError(f"detection_time_s: expected a non-negative number or inf, "
                                 f"got {detection_time_s!r}")
            detect = min(detect, float(detection_time_s))
        conflict = closing and detect <= self.lookahead_s
        if conflict and cls is not EncounterClass.NONE:
            track.latched = cfg.latch
            if track.first is None:
                track.first, track.first_t_s = decision, float(t_s)
        return decision

    def first_decision(self, intruder_id: str) -> tuple[float, RuleDecision] | None:
        """``(t_s, decision)`` at the first detection of a conflict with this intruder, or
        None if none was detected; for compliance (:func:`splinecas.rules.assess_compliance`).
        """
        track = self._tracks.get(intruder_id)
        if track is None or track.first is None or track.first_t_s is None:
            return None
        return track.first_t_s, track.first

    def forget(self, intruder_id: str) -> None:
        """Drop an intruder's history (it left surveillance)."""
        self._tracks.pop(intruder_id, None)

    @property
    def intruder_ids(self) -> tuple[str, ...]:
        """The intruders seen so far."""
        return tuple(self._tracks)
