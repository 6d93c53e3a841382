"""One encounter -> one flat row: the equipped run, the unequipped run, their metrics.

The *equipped* aircraft flies the scenario in closed loop (:func:`splinecas.simulation.simulate`):
its planner works from what surveillance tells it, in the wind, with every traffic aircraft
flying its own planner. The *unequipped* world is the same world without avoidance: the ownship
flies its reference exactly (``reference.sample(t)``) and so does every traffic aircraft, while
obstacles follow their true paths, which do not depend on the ownship.

Every separation is measured against TRUE positions, never against reports: the run's
``obstacle_positions_m`` (K, N, 3) when the simulation provides them (manoeuvres, recorded
tracks, traffic as flown), else each obstacle's straight path (:func:`truth_tracks`). Both
tracks are measured the same way against every obstacle, from the time it exists
(``t >= appears_s``), with the relative position taken linear within each output step (exact
for straight-line motion):

``*_min_distance_m``
    The smallest distance to an obstacle's centre; ``*_min_clearance_m`` is the smallest
    distance minus the zone radius (``radius_m``: the zone of the obstacle with the smallest
    clearance).
``*_cpa_horizontal_m``, ``*_cpa_vertical_m``
    Horizontal and vertical separation at that closest approach (to the obstacle with the
    smallest clearance).
``*_los``
    Loss of separation: the distance to some obstacle's centre fell below its radius.
``*_nmac``
    Near mid-air collision: at some time the horizontal separation from some obstacle's centre
    was below 500 ft (152.4 m) *and* the vertical separation below 100 ft (30.48 m). Checked
    exactly for each step: the step's horizontal-distance interval and vertical interval are
    intersected. (A static pop-up obstacle's centre stands in for an aircraft there too.)

Path and planner columns come from the equipped run: ``max_cross_track_m``,
``final_cross_track_m``, ``extra_distance_m``, ``final_along_track_lag_m``, ``extra_path_m``
(the extra distance plus the final lag: falling behind does not lower it, so in wind it is the
honest cost of the detour) and ``final_schedule_delay_s`` as in ``metrics.json``; ``replans``;
``solve_ms_p50`` and ``solve_ms_max`` (timing); ``fallbacks``, the replans in which the
solver's result was not flown (:func:`splinecas.metrics.is_fallback`: ``"seed"``, ``"unsafe"``
or an error); ``unsafe_replans``; ``replan_errors``, the replans that raised and kept the plan
being flown (``replans.errors`` of ``metrics.json``: a planner bug, never a normal outcome);
``limits_exceeded`` (comma-separated names).

World columns: ``turn_rate_deg_s`` and ``turn_start_s`` (the first threat's turn),
``wind_speed_mps``, ``turbulence``, ``surveillance`` (class), ``traffic`` (equipped traffic
aircraft), ``told_error_max_m`` and ``cpa_prediction_error_m`` (what the ownship was told vs
what happened, :func:`told_errors`). ``file`` names the scenario file of a ``--scenarios``
campaign.

A task that raises anywhere is still a row (:func:`error_row`): ``error`` holds
``"Type: message"`` (for a bad scenario file, the loader's one line naming file, key and
expectation) and the measured columns are null. ``wall_s`` is the wall time of the row (timing).
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..metrics import compute_metrics, json_ready
from .encounters import (
    GENERATOR_VERSION,
    Encounter,
    EncounterConfig,
    campaign_encounter,
    encounter_id,
)

__all__ = [
    "NMAC_HORIZONTAL_M",
    "NMAC_VERTICAL_M",
    "ROW_COLUMNS",
    "TIMING_COLUMNS",
    "TruthTrack",
    "error_row",
    "evaluate_encounter",
    "evaluate_file",
    "evaluate_index",
    "evaluate_scenario",
    "nmac_occurs",
    "separation_metrics",
    "told_errors",
    "truth_tracks",
    "unequipped_tracks",
]

NMAC_HORIZONTAL_M = 152.4
"""NMAC horizontal threshold, m (500 ft)."""

NMAC_VERTICAL_M = 30.48
"""NMAC vertical threshold, m (100 ft)."""


_DECIMALS = 4

ROW_COLUMNS: tuple[tuple[str, str], ...] = (
    ("index", "int"), ("id", "str"), ("file", "str"), ("seed", "int"), ("generator_version", "int"),
    ("family", "str"), ("n_obstacles", "int"), ("duration_s", "float"), ("tca_s", "float"),
    ("horizontal_miss_m", "float"), ("miss_side", "int"), ("vertical_miss_m", "float"),
    ("intruder_speed_mps", "float"), ("intruder_heading_deg", "float"),
    ("vertical_rate_mps", "float"), ("appears_s", "float"), ("last_tca_s", "float"),
    ("feasible", "bool"), ("escape", "str"), ("tries", "int"), ("radius_m", "float"),
    ("turn_rate_deg_s", "float"), ("turn_start_s", "float"), ("wind_speed_mps", "float"),
    ("turbulence", "str"), ("surveillance", "str"), ("traffic", "int"),
    ("told_error_max_m", "float"), ("cpa_prediction_error_m", "float"),
    ("equipped_min_distance_m", "float"), ("equipped_min_clearance_m", "float"),
    ("equipped_cpa_horizontal_m", "float"), ("equipped_cpa_vertical_m", "float"),
    ("equipped_time_of_min_s", "float"), ("equipped_los", "bool"), ("equipped_nmac", "bool"),
    ("unequipped_min_distance_m", "float"), ("unequipped_min_clearance_m", "float"),
    ("unequipped_cpa_horizontal_m", "float"), ("unequipped_cpa_vertical_m", "float"),
    ("unequipped_time_of_min_s", "float"), ("unequipped_los", "bool"),
    ("unequipped_nmac", "bool"),
    ("max_cross_track_m", "float"), ("final_cross_track_m", "float"),
    ("extra_distance_m", "float"), ("final_along_track_lag_m", "float"),
    ("extra_path_m", "float"), ("final_schedule_delay_s", "float"), ("replans", "int"),
    ("solve_ms_p50", "float"),
    ("solve_ms_max", "float"), ("fallbacks", "int"), ("unsafe_replans", "int"),
    ("replan_errors", "int"), ("limits_exceeded", "str"), ("error", "str"), ("wall_s", "float"),
)
"""The row's columns and kinds (``int``, ``float``, ``bool``, ``str``), in order."""

TIMING_COLUMNS = ("solve_ms_p50", "solve_ms_max", "wall_s")
"""Columns that depend on the machine's speed (excluded from determinism checks)."""


def _round(value: Any) -> Any:
    return json_ready(value, _DECIMALS)


def nmac_occurs(t_s: NDArray[np.float64], rel_m: NDArray[np.float64],
                horizontal_m: float = NMAC_HORIZONTAL_M,
                vertical_m: float = NMAC_VERTICAL_M) -> bool:
    """Whether a relative track enters the NMAC cylinder (exact for linear motion per step).

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times, s (only their order matters).
    rel_m : ndarray, shape (N, 3)
        Aircraft position minus obstacle centre at ``t_s``, m.
    horizontal_m : float, optional
        Cylinder radius, m.
    vertical_m : float, optional
        Cylinder half-height, m.

    Returns
    -------
    bool
        True when at some time ``hypot(dx, dy) < horizontal_m`` and ``|dz| < vertical_m``.
    """
    rel = np.asarray(rel_m, dtype=float)
    if rel.shape[0] == 0:
        return False
    h2 = np.einsum("ij,ij->i", rel[:, :2], rel[:, :2])
    inside = (h2 < horizontal_m**2) & (np.abs(rel[:, 2]) < vertical_m)
    if inside.any() or rel.shape[0] < 2:
        return bool(inside.any())
    r0, d = rel[:-1], np.diff(rel, axis=0)
    # Horizontal: |r0h + s dh|^2 < R^2  <=>  a s^2 + b s + c < 0 on s in [0, 1].
    a = np.einsum("ij,ij->i", d[:, :2], d[:, :2])
    b = 2.0 * np.einsum("ij,ij->i", r0[:, :2], d[:, :2])
    c = h2[:-1] - horizontal_m**2
    disc = b * b - 4.0 * a * c
    ok = (a > 0.0) & (disc > 0.0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    safe_a = np.where(ok, a, 1.0)
    still = (a == 0.0) & (c < 0.0)               # no horizontal motion, inside horizontally
    h_lo = np.where(ok, (-b - root) / (2.0 * safe_a), np.where(still, -np.inf, np.inf))
    h_hi = np.where(ok, (-b + root) / (2.0 * safe_a), np.where(still, np.inf, -np.inf))
    # Vertical: |z0 + s dz| < H.
    z0, dz = r0[:, 2], d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = (-vertical_m - z0) / dz
        s2 = (vertical_m - z0) / dz
    moving = dz != 0.0
    v_lo = np.where(moving, np.minimum(s1, s2), np.where(np.abs(z0) < vertical_m, -np.inf,
                                                          np.inf))
    v_hi = np.where(moving, np.maximum(s1, s2), np.where(np.abs(z0) < vertical_m, np.inf,
                                                          -np.inf))
    lo = np.maximum(np.maximum(h_lo, v_lo), 0.0)
    hi = np.minimum(np.minimum(h_hi, v_hi), 1.0)
    return bool(np.any(lo < hi))


@dataclass(frozen=True, eq=False)
class TruthTrack:
    """The true path of one obstacle or aircraft, sampled at a run's output times.

    Parameters
    ----------
    id : str
        Obstacle or aircraft id.
    radius_m : float
        Its protection zone's radius, m.
    appears_s : float
        From when it counts, s.
    positions_m : ndarray, shape (N, 3)
        Its true centre at each output time, m.
    """

    id: str
    radius_m: float
    appears_s: float
    positions_m: NDArray[np.float64]


def _as_track(ob: Any, t: NDArray[np.float64]) -> TruthTrack:
    if isinstance(ob, TruthTrack):
        if np.shape(ob.positions_m) != (t.size, 3):
            raise ValueError(f"obstacles: expected positions of shape ({t.size}, 3) for "
                             f"{ob.id!r}, got {np.shape(ob.positions_m)}")
        return ob
    return TruthTrack(ob.id, float(ob.radius_m), float(ob.appears_s), ob.center_at(t))


def _from_appearance(t: NDArray[np.float64], rel: NDArray[np.float64], appears_s: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The relative track from ``appears_s`` on (the straddling step cut at ``appears_s``)."""
    keep = t >= appears_s
    if not keep.any():
        return None
    k0 = int(np.argmax(keep))
    tt, rr = t[k0:], rel[k0:]
    if k0 > 0 and t[k0] > appears_s:
        s = (appears_s - t[k0 - 1]) / (t[k0] - t[k0 - 1])
        first = rel[k0 - 1] + s * (rel[k0] - rel[k0 - 1])
        tt, rr = np.concatenate([[appears_s], tt]), np.vstack([first, rr])
    return tt, rr


def _closest(tt: NDArray[np.float64], rr: NDArray[np.float64]
             ) -> tuple[float, float, NDArray[np.float64]]:
    """Smallest ``|rel|`` of a piecewise-linear relative track: distance, time, relative vector."""
    if tt.size == 1:
        return float(np.linalg.norm(rr[0])), float(tt[0]), rr[0]
    r0, d = rr[:-1], np.diff(rr, axis=0)
    dd = np.einsum("ij,ij->i", d, d)
    s = np.clip(np.divide(-np.einsum("ij,ij->i", r0, d), dd, out=np.zeros_like(dd),
                          where=dd > 0), 0.0, 1.0)
    closest = r0 + s[:, None] * d
    dist = np.sqrt(np.einsum("ij,ij->i", closest, closest))
    i = int(np.argmin(dist))
    return float(dist[i]), float(tt[i] + s[i] * (tt[i + 1] - tt[i])), closest[i]


def separation_metrics(t_s: NDArray[np.float64], points_m: NDArray[np.float64],
                       obstacles: Any) -> dict[str, Any]:
    """Closest approach, loss of separation and NMAC of a track against obstacles.

    Both the track and each obstacle are known at the output times; between two of them the
    relative position is taken linear (exact for straight-line motion, and what "sampled at the
    output step" means for anything else).

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Strictly increasing times, s.
    points_m : ndarray, shape (N, 3)
        Track positions, m.
    obstacles : sequence of TruthTrack or SphereObstacle
        The obstacles' true paths (a ``SphereObstacle`` stands for its straight,
        constant-velocity path); each counts from its ``appears_s``.

    Returns
    -------
    dict
        ``min_distance_m``, ``min_clearance_m``, ``cpa_horizontal_m``, ``cpa_vertical_m``,
        ``time_of_min_s``, ``radius_m`` and ``obstacle_id`` (of the obstacle with the smallest
        clearance; all None without an obstacle met), ``los`` and ``nmac`` (bool).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(points_m, dtype=float)
    if t.ndim != 1 or t.size == 0 or np.any(np.diff(t) <= 0):
        raise ValueError("t_s: expected a non-empty 1-D array of strictly increasing times")
    if p.shape != (t.size, 3):
        raise ValueError(f"points_m: expected shape ({t.size}, 3), got {p.shape}")
    best: tuple[float, float, float, float, float, float, str] | None = None
    los = nmac = False
    for ob in obstacles:
        track = _as_track(ob, t)
        cut = _from_appearance(t, p - np.asarray(track.positions_m, dtype=float),
                               track.appears_s)
        if cut is None:
            continue
        tt, rr = cut
        dist, when, rel_cpa = _closest(tt, rr)
        clearance = dist - track.radius_m
        los = los or dist < track.radius_m
        if best is None or clearance < best[1]:
            best = (dist, clearance, float(np.hypot(rel_cpa[0], rel_cpa[1])),
                    float(abs(rel_cpa[2])), when, track.radius_m, str(track.id))
        nmac = nmac or nmac_occurs(tt, rr)
    if best is None:
        return {"min_distance_m": None, "min_clearance_m": None, "cpa_horizontal_m": None,
                "cpa_vertical_m": None, "time_of_min_s": None, "radius_m": None,
                "obstacle_id": None, "los": False, "nmac": False}
    return {"min_distance_m": best[0], "min_clearance_m": best[1], "cpa_horizontal_m": best[2],
            "cpa_vertical_m": best[3], "time_of_min_s": best[4], "radius_m": best[5],
            "obstacle_id": best[6], "los": bool(los), "nmac": bool(nmac)}


def _prefixed(prefix: str, values: Mapping[str, Any]) -> dict[str, Any]:
    return {f"{prefix}_{k}": v for k, v in values.items() if k not in ("radius_m", "obstacle_id")}


def _empty_row() -> dict[str, Any]:
    return {name: None for name, _ in ROW_COLUMNS}


def _finish_row(row: Mapping[str, Any]) -> dict[str, Any]:
    return {name: _round(row.get(name)) for name, _ in ROW_COLUMNS}


def error_row(index: int, error: BaseException | str, **known: Any) -> dict[str, Any]:
    """The row of a task that failed: its identity, the error, every measured column null.

    Parameters
    ----------
    index : int
        Row index.
    error : BaseException or str
        What went wrong; an exception becomes ``"Type: message (at file.py:123)"``.

    Other Parameters
    ----------------
    **known : Any
        Columns known anyway (``id``, ``seed``, ``file``, the geometry, ``wall_s``, ...).

    Returns
    -------
    dict
        One value per :data:`ROW_COLUMNS` name.
    """
    if isinstance(error, BaseException):
        last = traceback.extract_tb(error.__traceback__)[-1:] if error.__traceback__ else []
        where = f" (at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
        text = f"{type(error).__name__}: {' '.join(str(error).split())}{where}"
    else:
        text = " ".join(str(error).split())
    row = _empty_row()
    row.update({k: v for k, v in known.items() if k in row})
    row.update({"index": int(index), "error": text or "error"})
    return _finish_row(row)


def truth_tracks(result: Any) -> list[TruthTrack]:
    """Every obstacle's and traffic aircraft's TRUE path in a closed-loop run.

    Parameters
    ----------
    result : SimulationResult
        The run. When it carries ``obstacle_positions_m`` (K, N, 3) with ``obstacle_ids``,
        ``obstacle_radii_m`` and ``obstacle_appears_s`` (the world's truth: manoeuvres, recorded
        tracks, traffic as flown), those are used; otherwise (a run without a world model) every
        obstacle flies the straight line of its scenario entry.

    Returns
    -------
    list of TruthTrack
    """
    t = np.asarray(result.t_s, dtype=float)
    positions = getattr(result, "obstacle_positions_m", None)
    if positions is None:
        return [_as_track(ob, t) for ob in result.scenario.obstacles]
    positions = np.asarray(positions, dtype=float)
    return [TruthTrack(str(ident), float(radius), float(appears), positions[k])
            for k, (ident, radius, appears) in enumerate(zip(
                result.obstacle_ids, np.asarray(result.obstacle_radii_m, dtype=float),
                np.asarray(result.obstacle_appears_s, dtype=float), strict=True))]


def unequipped_tracks(scenario: Any, t_s: NDArray[np.float64], equipped: list[TruthTrack]
                      ) -> tuple[NDArray[np.float64], list[TruthTrack]]:
    """The world without avoidance: the ownship and every traffic aircraft on its reference.

    Parameters
    ----------
    scenario : Scenario
        The scenario flown.
    t_s : ndarray, shape (N,)
        Output times, s.
    equipped : list of TruthTrack
        The true paths of the equipped run (:func:`truth_tracks`). Obstacles do not react to
        the ownship, so theirs are the same without avoidance; a traffic aircraft's is replaced
        by its own reference.

    Returns
    -------
    (ownship positions (N, 3), tracks)
    """
    t = np.asarray(t_s, dtype=float)
    own = scenario.reference.sample(t)[0]
    refs = {str(tr.id): tr.reference for tr in getattr(scenario, "traffic", ()) or ()}
    tracks = [TruthTrack(tr.id, tr.radius_m, tr.appears_s, refs[tr.id].sample(t)[0])
              if tr.id in refs else tr for tr in equipped]
    return own, tracks


def sample_at(t_s: NDArray[np.float64], values: NDArray[np.float64],
              when: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation of sampled vectors ``values`` (N, D) at times ``t_s`` to ``when``
    (a time: shape (D,); M times: (M, D), each row what its time gives alone)."""
    v = np.asarray(values, dtype=float)
    return np.stack([np.interp(when, t_s, v[:, k]) for k in range(v.shape[1])], axis=-1)


def told_errors(result: Any, truth: list[TruthTrack], closest_id: str | None,
                closest_s: float | None) -> dict[str, float | None]:
    """How wrong what the ownship was told was: at its replans, and where it mattered.

    Parameters
    ----------
    result : SimulationResult
        The equipped run; ``result.reported.told`` holds, per replan, the obstacles handed to
        the planner (straight-line predictions from the tracks).
    truth : list of TruthTrack
        The true paths (:func:`truth_tracks`).
    closest_id : str or None
        The obstacle of the equipped closest approach.
    closest_s : float or None
        Its time, s.

    Returns
    -------
    dict
        ``told_error_max_m``: the largest distance, over replans and obstacles, between the
        position the planner was given for the replan's time and the true one, m;
        ``cpa_prediction_error_m``: at the equipped closest approach, the distance between
        where the last replan before it predicted that obstacle and where it really was, m.
        None when the run records nothing told.
    """
    told = tuple(getattr(getattr(result, "reported", None), "told", ()) or ())
    out: dict[str, float | None] = {"told_error_max_m": None, "cpa_prediction_error_m": None}
    if not told:
        return out
    t = np.asarray(result.t_s, dtype=float)
    by_id = {tr.id: tr for tr in truth}
    pairs = list(zip(result.replans, told, strict=False))
    # every track's true centre at every replan time at once, row r for the replan r
    whens = np.array([float(record.t_s) for record, _ in pairs])
    true_at = {ident: sample_at(t, track.positions_m, whens) for ident, track in by_id.items()}
    worst = 0.0
    last = None
    for r, (_, field) in enumerate(pairs):
        when = float(whens[r])
        if len(field):
            centres = field.centers_at([when])[:, 0, :]
            for k, ident in enumerate(field.ids):
                if ident in by_id:
                    worst = max(worst, float(np.linalg.norm(centres[k] - true_at[ident][r])))
        if closest_s is not None and when <= closest_s:
            last = field
    out["told_error_max_m"] = worst
    if last is not None and closest_id in by_id and closest_id in last.ids:
        k = last.ids.index(closest_id)
        predicted = last.centers_at([closest_s])[k, 0, :]
        out["cpa_prediction_error_m"] = float(np.linalg.norm(
            predicted - sample_at(t, by_id[closest_id].positions_m, float(closest_s))))
    return out


def _scenario_columns(scenario: Any) -> dict[str, Any]:
    """World columns read from a scenario (for files; generated encounters know theirs)."""
    out: dict[str, Any] = {"traffic": len(getattr(scenario, "traffic", ()) or ())}
    wind = getattr(scenario, "wind", None)
    velocity = getattr(wind, "velocity_mps", None) if wind is not None else None
    if velocity is not None:
        out["wind_speed_mps"] = float(np.linalg.norm(np.asarray(velocity, dtype=float)))
        out["turbulence"] = str(getattr(wind, "turbulence", "none"))
    return out


def fly_equipped(scenario: Any, planner_overrides: Mapping[str, Any] | None = None) -> Any:
    """The equipped closed-loop run of a campaign row.

    Parameters
    ----------
    scenario : Scenario
        What to fly.
    planner_overrides : mapping, optional
        :class:`splinecas.planner.PlannerConfig` fields, and ``prediction``: the name of a
        :data:`splinecas.world.prediction.PRESETS` entry (default ``full``).

    Returns
    -------
    SimulationResult
    """
    from ..simulation import planner_config_for, simulate
    from ..world.prediction import PRESETS

    overrides = dict(planner_overrides or {})
    prediction = PRESETS[overrides.pop("prediction", "full")]
    config = planner_config_for(scenario, **overrides)
    return simulate(scenario, planner_config=config, keep_plans=False, prediction=prediction)


def evaluate_scenario(scenario: Any, *, planner_overrides: Mapping[str, Any] | None = None
                      ) -> dict[str, Any]:
    """Fly a scenario with and without avoidance and measure both against the truth.

    Parameters
    ----------
    scenario : Scenario
        What to fly.
    planner_overrides : mapping, optional
        :class:`splinecas.planner.PlannerConfig` fields to override for the equipped run, and
        ``prediction`` (:func:`fly_equipped`).

    Returns
    -------
    dict
        The measured columns of a row (not rounded; identity columns absent).
    """
    result = fly_equipped(scenario, planner_overrides)
    t = np.asarray(result.t_s, dtype=float)
    truth = truth_tracks(result)
    row: dict[str, Any] = {}
    equipped = separation_metrics(t, result.position_m, truth)
    row.update(_prefixed("equipped", equipped))
    own, tracks = unequipped_tracks(scenario, t, truth)
    unequipped = separation_metrics(t, own, tracks)
    row.update(_prefixed("unequipped", unequipped))
    row["radius_m"] = equipped["radius_m"] if equipped["radius_m"] is not None else \
        unequipped["radius_m"]
    row.update(told_errors(result, truth, equipped["obstacle_id"], equipped["time_of_min_s"]))
    metrics = compute_metrics(result, rules=False)  # (the row reads none of its rules entry)
    path, replans = metrics["path"], metrics["replans"]
    row.update({
        "max_cross_track_m": path["max_cross_track_m"],
        "final_cross_track_m": path["final_cross_track_m"],
        "extra_distance_m": path.get("extra_distance_m"),
        "final_along_track_lag_m": path.get("final_along_track_lag_m"),
        "extra_path_m": path.get("extra_path_m"),
        "final_schedule_delay_s": path.get("final_schedule_delay_s"),
        "replans": replans["count"],
        "solve_ms_p50": replans["solve_ms_p50"],
        "solve_ms_max": replans["solve_ms_max"],
        "fallbacks": replans["fallbacks"],
        "unsafe_replans": replans["unsafe"],
        "replan_errors": replans["errors"],
        "limits_exceeded": ",".join(e["limit"] for e in metrics["limits"]["exceeded"]),
    })
    return row


def evaluate_encounter(encounter: Encounter, *, seed: int | None = None,
                       planner_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Fly one encounter with and without avoidance and measure both (raises on failure).

    Parameters
    ----------
    encounter : Encounter
        The encounter (:func:`splinecas.campaign.encounters.campaign_encounter`).
    seed : int, optional
        Campaign seed, recorded in the row.
    planner_overrides : mapping, optional
        :class:`splinecas.planner.PlannerConfig` fields to override for the equipped run
        (e.g. ``{"max_iterations": 20}``).

    Returns
    -------
    dict
        One value per :data:`ROW_COLUMNS` name (floats rounded to 4 decimals).
    """
    start = time.perf_counter()
    row = _empty_row()
    row.update({"index": encounter.index, "id": encounter.id, "seed": seed,
                "generator_version": GENERATOR_VERSION, "error": ""})
    row.update(encounter.params())
    row.update(evaluate_scenario(encounter.scenario, planner_overrides=planner_overrides))
    row["radius_m"] = encounter.params().get("radius_m", row["radius_m"])
    row["wall_s"] = time.perf_counter() - start
    return _finish_row(row)


def evaluate_index(seed: int, index: int, config: EncounterConfig | None = None,
                   planner_overrides: Mapping[str, Any] | tuple | None = None
                   ) -> dict[str, Any]:
    """Generate and evaluate encounter ``index`` of the campaign ``seed``; never raises.

    This is the task a generated campaign ships to its workers (local processes or Dask): its
    arguments are small and picklable, and the encounter is regenerated where it runs.

    Parameters
    ----------
    seed : int
        Campaign seed.
    index : int
        Encounter index.
    config : EncounterConfig, optional
        Sampling settings.
    planner_overrides : mapping or tuple of (name, value) pairs, optional
        Planner settings for the equipped run (see :func:`evaluate_encounter`).

    Returns
    -------
    dict
        The row; on any exception the measured columns are null and ``error`` says why.
    """
    start = time.perf_counter()
    try:
        encounter = campaign_encounter(seed, index, config)
        return evaluate_encounter(encounter, seed=seed,
                                  planner_overrides=dict(planner_overrides or {}))
    except Exception as exc:          # recorded, never lost: a failing encounter is a result
        known: dict[str, Any] = {"id": encounter_id(int(index)), "seed": int(seed),
                                 "generator_version": GENERATOR_VERSION}
        try:                                    # the geometry, when generation itself worked
            known.update(campaign_encounter(seed, index, config).params())
        except Exception:
            pass
        known["wall_s"] = time.perf_counter() - start
        return error_row(index, exc, **known)


def evaluate_file(path: str, index: int, root: str | None = None,
                  planner_overrides: Mapping[str, Any] | tuple | None = None
                  ) -> dict[str, Any]:
    """Load and evaluate one scenario file of an encounter set; never raises.

    The task of ``splinecas campaign --scenarios DIR``: the file is read where the task runs
    (so on a Dask cluster ``DIR`` must be visible to the workers at the same path).

    Parameters
    ----------
    path : str
        The scenario file (``.yaml``, ``.yml`` or ``.json``).
    index : int
        Its position in the set (files sorted by name).
    root : str, optional
        The set's directory; the row's ``file`` is the path relative to it.
    planner_overrides : mapping or tuple of (name, value) pairs, optional
        Planner settings for the equipped run.

    Returns
    -------
    dict
        The row, ``file`` naming the file and ``id`` the scenario's name; a file that cannot
        be read or flown is a row whose ``error`` is the loader's one-line message (file, key,
        expectation).
    """
    from ..scenario import load_scenario

    start = time.perf_counter()
    name = os.path.relpath(path, root) if root else os.path.basename(path)
    known: dict[str, Any] = {"id": os.path.splitext(os.path.basename(path))[0], "file": name,
                             "family": "file"}
    try:
        scenario = load_scenario(path)
        known.update({"id": scenario.name, "duration_s": scenario.duration_s,
                      "n_obstacles": len(scenario.obstacles)
                      + len(getattr(scenario, "traffic", ()) or ())})
        known.update(_scenario_columns(scenario))
        row = _empty_row()
        row.update(known)
        row.update({"index": int(index), "error": ""})
        row.update(evaluate_scenario(scenario, planner_overrides=dict(planner_overrides or {})))
        row["wall_s"] = time.perf_counter() - start
        return _finish_row(row)
    except Exception as exc:          # a bad file is a row, never the end of the campaign
        known["wall_s"] = time.perf_counter() - start
        message = str(exc) if type(exc).__name__ == "ScenarioError" else exc
        return error_row(index, message, **known)
