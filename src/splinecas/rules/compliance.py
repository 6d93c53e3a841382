"""Compliance with the rules of the air, measured on flown trajectories.

For one conflict (an ownship, an intruder, the :class:`~splinecas.rules.RuleDecision` taken at
its first detection) this module says which side the ownship passed on and whether that obeyed
the rule:

- **side passed** (:func:`passing_side`): at the closest approach after detection, with ``r``
  the ownship minus the intruder and ``v_rel`` the ownship's velocity relative to the intruder
  (central differences of the positions), ``sign(cross_z(v_rel, r))``: +1 the ownship passed
  to the left of the intruder, -1 to its right (the relative frame of
  :mod:`splinecas.rules.classify`; passing *behind* a converging intruder is a side there).
  With ``reference_direction`` the side is measured against that fixed direction instead
  (``sign(cross_z(d, r))``, the ownship's course): the same for head-on and overtaking pairs.
- **complied**: a give-way ownship (or a stand-on one whose last resort was active at
  detection) passed on the required side; a stand-on ownship kept its course, i.e. stayed
  within ``stand_on_tolerance_m`` of its reference (or of the straight line it flew at
  detection) from detection to the closest approach or to the last-resort time. None when no
  rule applied.
- **feasible_compliant**: could a give-way ownship have reached the compliant side? At
  detection, the straight-line miss in the relative frame ``lambda`` must become
  ``side * lambda >= zone_radius``; a turn at ``turn_rate_rps`` (to at most 90 degrees, then
  straight) gives the lateral displacement ``(V / w)(1 - cos w T)`` within the time ``T`` to
  the predicted closest approach, counted by its component across ``v_rel``. Speed changes
  and climbs are ignored, so the estimate is conservative for lateral passes only. None when
  ``turn_rate_rps`` is not given or no rule applied; True for a stand-on ownship (keeping
  course is always possible).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import kernels
from .._checks import real_number
from .classify import ConflictClassifier, EncounterClass, Role, RuleDecision, RulesConfig, Side
from .geometry import cross_z

__all__ = ["ComplianceResult", "PassingSide", "assess_compliance", "assess_run",
           "lateral_reach_m", "pass_sides", "pass_sides_between", "passing_side",
           "reach_across_m", "side_reachable"]


@dataclass(frozen=True)
class PassingSide:
    """Where and on which side a pass happened.

    Attributes
    ----------
    index : int
        Sample of the closest approach.
    t_s : float
        Its time, s.
    distance_m : float
        Distance at the closest approach, m.
    side : Side
        Side passed (module notes); ``Side.NONE`` for a pass through the intruder's centre
        line (lateral miss within the tolerance) or without relative motion.
    lateral_m : float
        Signed lateral miss, m: ``cross_z(u, r)`` with ``u`` the unit direction the side is
        measured against (+: the ownship to the left).
    """

    index: int
    t_s: float
    distance_m: float
    side: Side
    lateral_m: float


def _arrays(t_s: ArrayLike, own: ArrayLike,
            intruder: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(own, dtype=float)
    q = np.asarray(intruder, dtype=float)
    if t.ndim != 1 or t.size < 3 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t_s: expected at least 3 finite, increasing times")
    for name, a in (("own_position_m", p), ("intruder_position_m", q)):
        if a.shape != (t.size, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: expected finite positions of shape ({t.size}, 3), "
                             f"got {a.shape}")
    return t, p, q


def _side_of(lateral: float, tolerance_m: float) -> Side:
    if lateral > tolerance_m:
        return Side.LEFT
    if lateral < -tolerance_m:
        return Side.RIGHT
    return Side.NONE


def passing_side(t_s: ArrayLike, own_position_m: ArrayLike, intruder_position_m: ArrayLike,
                 *, reference_direction: ArrayLike | None = None, start: int = 0,
                 tolerance_m: float = 1e-3) -> PassingSide:
    """The side on which the ownship passed the intruder (module notes).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Sample times, s, increasing.
    own_position_m, intruder_position_m : array_like, shape (N, 3)
        Positions at those times, m.
    reference_direction : array_like, shape (3,), optional
        Measure the side against this horizontal direction (e.g. the ownship's reference
        course) instead of the relative velocity at closest approach.
    start : int
        First sample considered (e.g. the detection), default 0.
    tolerance_m : float
        Lateral misses smaller than this count as no side, m.

    Returns
    -------
    PassingSide
    """
    t, p, q = _arrays(t_s, own_position_m, intruder_position_m)
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) \
            or not 0 <= start < t.size - 1:
        raise ValueError(f"start: expected an index in [0, {t.size - 1}), got {start!r}")
    tol = real_number("tolerance_m", tolerance_m, non_negative=True)
    if reference_direction is not None:
        u = np.asarray(reference_direction, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)) or math.hypot(u[0], u[1]) <= 0:
            raise ValueError("reference_direction: expected 3 finite numbers with a "
                             "horizontal part")
    else:
        u = None
    k, dist, lateral = pass_sides(t[start:], (p - q)[start:], u)
    k = int(k) + start
    return PassingSide(k, float(t[k]), float(dist), _side_of(float(lateral), tol),
                       float(lateral))


def pass_sides(t_s: NDArray[np.float64], relative_m: NDArray[np.float64],
               direction: NDArray[np.float64] | None = None,
               ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Closest approach and signed lateral miss of many relative trajectories at once.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times, s (N >= 2).
    relative_m : ndarray, shape (..., N, 3)
        Ownship minus intruder positions, m.
    direction : ndarray, shape (3,), optional
        Fixed direction to measure the side against; default the relative velocity at the
        closest approach (central differences).

    Returns
    -------
    index : ndarray of int, shape (...)
        Sample of the closest approach.
    distance_m : ndarray, shape (...)
        Distance there, m.
    lateral_m : ndarray, shape (...)
        ``cross_z(u, r) / |u_h|`` there (0 where ``u`` has no horizontal part), m: its sign is
        the side passed (+ left).
    """
    rel = np.asarray(relative_m, dtype=float)
    shape = rel.shape[:-2]
    n = rel.shape[-2]
    k, dist, lateral = pass_sides_between(t_s, rel.reshape(-1, n, 3), np.zeros((1, n, 3)),
                                          direction)
    return k.reshape(shape), dist.reshape(shape), lateral.reshape(shape)


def pass_sides_between(t_s: NDArray[np.float64], own_m: NDArray[np.float64],
                       other_m: NDArray[np.float64],
                       direction: NDArray[np.float64] | None = None,
                       ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`pass_sides` of every pair ``own_m[b] - other_m[k]`` without forming the
    relative trajectories (one compiled pass, ``kernels._pass_sides_kernel``).

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times, s (N >= 2).
    own_m : ndarray, shape (B, N, 3)
        Ownship positions (e.g. the planner's seeds), m.
    other_m : ndarray, shape (K, N, 3)
        Intruder positions at the same times, m.
    direction : ndarray, shape (3,), optional
        As in :func:`pass_sides`.

    Returns
    -------
    index, distance_m, lateral_m : ndarray, shape (B, K)
        As in :func:`pass_sides`, per pair.
    """
    t = kernels.carray(t_s)
    own = kernels.carray(own_m)
    other = kernels.carray(other_m)
    shape = (own.shape[0], other.shape[0])
    u = _NO_DIRECTION if direction is None else kernels.carray(np.reshape(direction, 3))
    index = np.empty(shape, dtype=np.int64)
    dist = np.empty(shape)
    lateral = np.empty(shape)
    kernels.need("_pass_sides_kernel")(t, own, other, u, index, dist, lateral)
    return index, dist, lateral


_NO_DIRECTION = np.empty(0)  # (never written)


def _derivative_at(t_s: NDArray[np.float64], f: NDArray[np.float64], rows: NDArray[np.int64],
                   k: NDArray[np.int64]) -> NDArray[np.float64]:
    """``np.gradient(f, t_s, axis=1)[rows, k]``: the derivative of each trajectory ``f``
    (M, N, 3) at its sample ``k`` only, (M, 3) (the formulas :func:`pass_sides` uses,
    ``kernels._gradient_at``)."""
    rows = np.require(rows, np.int64, ("C", "W"))
    k = np.require(np.broadcast_to(k, rows.shape), np.int64, ("C", "W"))
    out = np.empty((rows.shape[0], 3))
    kernels.need("_derivative_at_kernel")(kernels.carray(t_s), kernels.carray(f), rows, k, out)
    return out


def lateral_reach_m(time_s: float, speed_mps: float, turn_rate_rps: float) -> float:
    """Lateral displacement of a turn at constant rate to 90 degrees, then straight, m.

    ``(V / w)(1 - cos w T)`` while ``w T <= pi / 2``, then ``V / w + V (T - pi / (2 w))``.

    Parameters
    ----------
    time_s : float
        Duration, s (negative counts as 0).
    speed_mps : float
        Speed, m/s.
    turn_rate_rps : float
        Turn rate, rad/s (positive).
    """
    t = max(0.0, time_s)
    w = turn_rate_rps
    if w * t <= 0.5 * math.pi:
        return speed_mps / w * (1.0 - math.cos(w * t))
    return speed_mps / w + speed_mps * (t - 0.5 * math.pi / w)


def reach_across_m(time_s: float, own_velocity_mps: NDArray[np.float64],
                   relative_direction: NDArray[np.float64], turn_rate_rps: float) -> float:
    """:func:`lateral_reach_m` in ``time_s`` at the own horizontal speed, counted by the
    module's rule across the unit horizontal relative direction ``relative_direction``
    (at least a fifth of it), m (module notes)."""
    speed = math.hypot(own_velocity_mps[0], own_velocity_mps[1])
    across = max(0.2, abs(float(own_velocity_mps[:2] @ relative_direction[:2]))
                 / max(speed, 1e-9))
    return lateral_reach_m(time_s, speed, turn_rate_rps) * across


def side_reachable(relative_m: NDArray[np.float64], relative_velocity_mps: NDArray[np.float64],
                   own_velocity_mps: NDArray[np.float64], radius_m: float, side: int,
                   turn_rate_rps: float) -> bool | None:
    """Whether passing on ``side`` (+1 left, -1 right, relative frame) with ``radius_m`` of
    clearance is within reach before the closest approach: the straight-line miss of
    ``relative_m`` (own minus other) at ``relative_velocity_mps`` must become ``side * miss >=
    radius_m`` by a turn at ``turn_rate_rps`` to 90 deg then straight (:func:`reach_across_m`).
    None when the relative or the own horizontal velocity is zero."""
    hv = math.hypot(relative_velocity_mps[0], relative_velocity_mps[1])
    speed = math.hypot(own_velocity_mps[0], own_velocity_mps[1])
    if hv <= 1e-12 or speed <= 1e-12:
        return None
    e = np.array([relative_velocity_mps[0] / hv, relative_velocity_mps[1] / hv, 0.0])
    t_cpa = max(0.0, -float(relative_m[:2] @ relative_velocity_mps[:2]) / hv**2)
    miss = float(cross_z(e, relative_m))  # lateral miss of straight flight, relative frame
    need = max(0.0, radius_m - side * miss)
    return reach_across_m(t_cpa, own_velocity_mps, e, turn_rate_rps) >= need


@dataclass(frozen=True)
class ComplianceResult:
    """One conflict's compliance with the rules (module notes).

    Attributes
    ----------
    encounter : EncounterClass
        Class decided at detection.
    role : Role
        The ownship's role at detection.
    rule : str
        The rule applied.
    required_side : Side
        The side the rule asked for (``Side.NONE`` for stand-on).
    side_passed : Side
        The side the ownship passed on.
    complied : bool or None
        Whether the ownship obeyed the rule (None when no rule applied).
    feasible_compliant : bool or None
        Whether compliance was judged feasible at detection (module notes).
    detected_s : float
        Time of detection, s.
    t_cpa_s : float
        Time of the closest approach after detection, s.
    distance_m : float
        Distance at closest approach, m.
    stand_on_deviation_m : float or None
        A stand-on ownship's largest deviation from its course before the closest approach
        (or the last resort), m.
    """

    encounter: EncounterClass
    role: Role
    rule: str
    required_side: Side
    side_passed: Side
    complied: bool | None
    feasible_compliant: bool | None
    detected_s: float
    t_cpa_s: float
    distance_m: float
    stand_on_deviation_m: float | None = None

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping, for ``metrics.json``."""
        return {"class": str(self.encounter), "role": str(self.role), "rule": self.rule,
                "required_side": int(self.required_side), "side_passed": int(self.side_passed),
                "complied": self.complied, "feasible_compliant": self.feasible_compliant,
                "detected_s": self.detected_s, "t_cpa_s": self.t_cpa_s,
                "distance_m": self.distance_m,
                "stand_on_deviation_m": self.stand_on_deviation_m}


def assess_compliance(t_s: ArrayLike, own_position_m: ArrayLike,
                      intruder_position_m: ArrayLike, decision: RuleDecision,
                      detected_s: float, zone_radius_m: float, *,
                      own_reference_m: ArrayLike | None = None,
                      stand_on_tolerance_m: float = 30.0,
                      last_resort_s: float | None = None,
                      turn_rate_rps: float | None = None) -> ComplianceResult:
    """Whether the ownship obeyed the rule decided at the conflict's first detection.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Sample times, s.
    own_position_m, intruder_position_m : array_like, shape (N, 3)
        Flown (true) positions, m.
    decision : RuleDecision
        The decision at first detection (:meth:`ConflictClassifier.first_decision`).
    detected_s : float
        Time of that detection, s (within ``t_s``).
    zone_radius_m : float
        Protection-zone radius, m (for the feasibility estimate).
    own_reference_m : array_like, shape (N, 3), optional
        The ownship's reference positions; a stand-on ownship's deviation is measured from
        them. Default: from the straight line it flew at detection.
    stand_on_tolerance_m : float
        Largest deviation that still counts as keeping course, m (default 30: the tracking
        error of the closed loop plus the buffer-sized adjustments of routine replans).
    last_resort_s : float, optional
        Time at which a stand-on ownship's last resort began, s: its deviation is only
        measured before it.
    turn_rate_rps : float, optional
        The ownship's sustained turn rate, rad/s (e.g. ``g tan(bank_max) / V``), for
        ``feasible_compliant``.

    Returns
    -------
    ComplianceResult
    """
    if not isinstance(decision, RuleDecision):
        raise ValueError(f"decision: expected a RuleDecision, got {type(decision).__name__}")
    t, p, q = _arrays(t_s, own_position_m, intruder_position_m)
    t_det = real_number("detected_s", detected_s)
    if not t[0] - 1e-9 <= t_det <= t[-1] + 1e-9:
        raise ValueError(f"detected_s: expected a time within [{t[0]}, {t[-1]}] s, got {t_det}")
    radius = real_number("zone_radius_m", zone_radius_m, positive=True)
    tol = real_number("stand_on_tolerance_m", stand_on_tolerance_m, non_negative=True)
    i_det = min(int(np.searchsorted(t, t_det - 1e-9)), t.size - 2)
    passed = passing_side(t, p, q, start=i_det)
    role, required = decision.role, decision.side
    base = dict(encounter=decision.encounter, role=role, rule=decision.rule,
                required_side=required, side_passed=passed.side, detected_s=float(t[i_det]),
                t_cpa_s=passed.t_s, distance_m=passed.distance_m)
    if role is Role.NONE or decision.encounter is EncounterClass.NONE:
        return ComplianceResult(complied=None, feasible_compliant=None, **base)
    if role is Role.STAND_ON and not decision.last_resort:
        end = passed.index
        if last_resort_s is not None:
            end = min(end, int(np.searchsorted(t, real_number("last_resort_s", last_resort_s))))
        window = slice(i_det, max(end, i_det) + 1)
        if own_reference_m is not None:
            ref = np.asarray(own_reference_m, dtype=float)
            if ref.shape != p.shape or not np.all(np.isfinite(ref)):
                raise ValueError(f"own_reference_m: expected finite positions of shape "
                                 f"{p.shape}")
            dev = np.linalg.norm((p - ref)[window, :2], axis=1)
        else:
            v = np.gradient(p, t, axis=0)[i_det]
            h = math.hypot(v[0], v[1])
            if h <= 1e-12:
                raise ValueError("own_position_m: the ownship does not move at detection")
            dev = np.abs(cross_z(v / h, p[window] - p[i_det]))
        worst = float(np.max(dev))
        return ComplianceResult(complied=worst <= tol, feasible_compliant=True,
                                stand_on_deviation_m=worst, **base)
    feasible = None
    if turn_rate_rps is not None and required is not Side.NONE:
        w = real_number("turn_rate_rps", turn_rate_rps, positive=True)
        rel = p - q
        feasible = side_reachable(rel[i_det], np.gradient(rel, t, axis=0)[i_det],
                                  np.gradient(p, t, axis=0)[i_det], radius, int(required), w)
    return ComplianceResult(complied=passed.side == required, feasible_compliant=feasible,
                            **base)


def assess_run(t_s: ArrayLike, own_position_m: ArrayLike, own_course_mps: ArrayLike,
               intruder_positions_m: ArrayLike, zone_radii_m: ArrayLike,
               intruder_ids: tuple[str, ...] | list[str], *, check_every_s: float = 1.0,
               config: RulesConfig | None = None, lookahead_s: float = 100.0,
               turn_rate_rps: float | None = None,
               own_reference_m: ArrayLike | None = None,
               stand_on_tolerance_m: float = 30.0,
               last_resort_s: Mapping[str, float] | None = None,
               ) -> dict[str, ComplianceResult]:
    """Every conflict of a flown run and its compliance: what ``metrics.json`` records.

    Replays a :class:`~splinecas.rules.ConflictClassifier` over the run (every
    ``check_every_s``, with the true positions and their finite-difference velocities), takes
    each intruder's decision at first detection and assesses it (:func:`assess_compliance`).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Output times, s.
    own_position_m : array_like, shape (N, 3)
        The ownship's true positions, m.
    own_course_mps : array_like, shape (N, 3)
        The ownship's course at each time (its reference velocity), m/s.
    intruder_positions_m : array_like, shape (K, N, 3)
        True positions of the other aircraft (``SimulationResult.obstacle_positions_m``), m.
    zone_radii_m : array_like, shape (K,)
        Their protection radii, m.
    intruder_ids : sequence of str, length K
        Their ids.
    check_every_s : float
        Classification interval, s (default 1; the closed loop's replan interval is fine).
    config, lookahead_s
        As for :class:`~splinecas.rules.ConflictClassifier`.
    turn_rate_rps, own_reference_m, stand_on_tolerance_m
        As for :func:`assess_compliance`.
    last_resort_s : mapping of str to float, optional
        Per intruder id, when the closed loop's last resort against it began, s (its
        ``RulesLog.last_resort_s``): a stand-on ownship's course keeping is judged before it.

    Returns
    -------
    dict
        ``{intruder_id: ComplianceResult}`` for the intruders with a detected conflict.
    """
    t, p, _ = _arrays(t_s, own_position_m, own_position_m)
    course = np.asarray(own_course_mps, dtype=float)
    q = np.asarray(intruder_positions_m, dtype=float)
    radii = np.asarray(zone_radii_m, dtype=float).reshape(-1)
    ids = tuple(intruder_ids)
    if course.shape != p.shape or not np.all(np.isfinite(course)):
        raise ValueError(f"own_course_mps: expected finite velocities of shape {p.shape}")
    if q.ndim != 3 or q.shape[1:] != p.shape or not np.all(np.isfinite(q)):
        raise ValueError(f"intruder_positions_m: expected finite positions of shape "
                         f"(K, {p.shape[0]}, 3), got {q.shape}")
    if radii.shape != (q.shape[0],) or len(ids) != q.shape[0] or not np.all(radii > 0):
        raise ValueError(f"zone_radii_m, intruder_ids: expected {q.shape[0]} positive radii "
                         f"and ids")
    every = real_number("check_every_s", check_every_s, positive=True)
    clf = ConflictClassifier(config, lookahead_s)
    v_int = np.gradient(q, t, axis=1)
    next_t = t[0]
    for n in range(t.size - 1):
        if t[n] + 1e-9 < next_t:
            continue
        next_t = t[n] + every
        for k, name in enumerate(ids):
            if np.hypot(*(q[k, n, :2] - p[n, :2])) <= 1e-6:
                continue
            try:
                clf.update(name, float(t[n]), p[n], course[n], q[k, n], v_int[k, n], radii[k])
            except ValueError:  # no horizontal course at this sample: skip it
                continue
    out: dict[str, ComplianceResult] = {}
    for k, name in enumerate(ids):
        first = clf.first_decision(name)
        if first is None:
            continue
        t_det, decision = first
        resort = None if last_resort_s is None else last_resort_s.get(name)
        out[name] = assess_compliance(t, p, q[k], decision, t_det, float(radii[k]),
                                      own_reference_m=own_reference_m,
                                      stand_on_tolerance_m=stand_on_tolerance_m,
                                      last_resort_s=resort, turn_rate_rps=turn_rate_rps)
    return out
