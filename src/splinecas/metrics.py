"""Run metrics (``metrics.json``) and the trajectory table (``trajectory.csv``).

:func:`compute_metrics` turns a :class:`~splinecas.simulation.SimulationResult` into the
format-1 ``metrics.json`` mapping of ``docs/scenario-format.md`` ("Run outputs"); the writers
and :func:`read_trajectory_csv` handle the files. Nothing here prints or plots.

How each number is computed
---------------------------
Closest approach (``obstacles[*].min_distance_m``, ``time_of_min_s``)
    The distance from the aircraft to the obstacle's *true* centre
    (``SimulationResult.obstacle_positions_m``: straight lines, manoeuvres, recorded tracks and
    the traffic aircraft as flown; never what surveillance reported) over ``t >= appears_s``.
    Besides the output samples, every step ``[t_k, t_k+1]`` is minimised analytically with the
    relative position ``p(t) - c(t)`` taken linear within the step: exact for a straight-line
    obstacle and a chord of the aircraft's arc otherwise (the chord sags from the arc by about
    ``V^2 dt^2 / (8 R)``, 3 cm for 30 m/s, 0.2 s and a 150 m turn radius). A step that
    contains ``appears_s`` is measured from the relative position interpolated at
    ``appears_s``. An obstacle that appears after the last sample was never met: its distance
    and time are ``null`` and it is not violated. The traffic aircraft are listed after the
    obstacles, with their ``radius_m``.
``violated``, ``violations``, ``min_clearance_m``
    ``min_distance_m < radius_m``; the count of violated obstacles; the smallest
    ``min_distance_m - radius_m`` (``null`` when no obstacle was met). Each obstacle also
    carries its own ``clearance_m`` (extra key).
``path``
    ``max_cross_track_m`` and ``final_cross_track_m`` are the distances from the output samples
    to the nearest point of the scenario's reference path; ``final_along_track_lag_m`` is how
    far the last sample is behind the reference's own position at the last time (negative:
    ahead): the schedule's final delay as a distance, plus the lag behind the delayed
    reference point measured along that point's tangent (so a route that repeats a circuit is
    never projected onto another lap; on a straight line this is the arc-length difference).
    Extra: ``extra_distance_m``, the distance flown over the ground (the integral of the
    ground speed, trapezoid rule) minus the reference's ``speed * (t_end - t_start)``;
    ``extra_path_m``, ``extra_distance_m + final_along_track_lag_m``: the distance flown
    beyond the route's progress actually made (not lowered by falling behind);
    ``final_schedule_delay_s``, how late the schedule ran at the end (``docs/schedule.md``);
    ``traffic``, the same entries (with ``id``) for each traffic aircraft.
``limits.exceeded``
    One entry per limited quantity (``speed_mps``, ``flight_path_deg``, ``bank_deg``,
    ``load_factor``, ``thrust_n``; file units) whose samples went outside the aircraft's interval
    ``[low, high]`` by more than ``1e-6 * (high - low)`` (so that values sitting on a limit up to
    rounding are not reported). ``worst`` is the sample farthest outside, ``time_s`` (extra key)
    its time. The inputs are checked on every row of ``result.inputs`` (the last row is the
    command at the final time); non-finite samples are ignored.
``rules`` (extra key)
    ``right_of_way``: whether the run applied the rules of the air; ``conflicts``: one entry
    per moving obstacle or traffic aircraft with a conflict (a loss of separation predicted
    within the horizon by the straight-line projection of the true states, classified every
    replan interval with the ownship's course, :func:`splinecas.rules.assess_run`): its
    ``id``, ``class``, ``role``, ``rule``, ``required_side`` and ``side_passed`` (+1 left,
    -1 right of the other aircraft, relative frame, ``docs/rules.md``), ``complied``
    (``null`` when no rule applies), ``feasible_compliant`` (a turn at the bank limit could
    still have made the required side), ``detected_s``, ``t_cpa_s``, ``distance_m``,
    ``stand_on_deviation_m`` and ``last_resort_s`` (when the closed loop's last resort began,
    else ``null``). Computed with the rules on or off, so that compliance can be compared.
``replans``
    ``count`` and the 50th / 99th percentiles (linear interpolation, ``numpy.percentile``) and
    maximum of ``solve_ms``; ``null`` without replans. Extra keys: ``fallbacks`` (replans in which
    the solver's result was not flown: status ``"seed"``, a seed flown because the solution was
    not predicted safe; ``"unsafe"``; or a planner error, ``ReplanRecord.error`` set, counted
    apart in ``errors``; a solve stopped by its iteration or time budget still flies an
    improved, safe plan and is not a fallback),
    ``unsafe`` (status ``"unsafe"``: no plan outside every zone and within the limits was
    found), ``statuses`` and ``reasons`` (counts per status and per reason).

Floats are rounded to 4 decimals (0.1 mm, 0.1 ms, 1e-4 deg); non-finite values become ``null``
and every value is a plain Python type, so the mapping is valid strict JSON.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .planner import PlanStatus
from .reference import DelayedReference, Reference

if TYPE_CHECKING:
    from .simulation import SimulationResult

__all__ = [
    "FORMAT_VERSION",
    "LIMIT_TOLERANCE",
    "OBSTACLE_COLUMNS",
    "TRAJECTORY_COLUMNS",
    "WIND_COLUMNS",
    "ClosestApproach",
    "closest_approach",
    "closest_approaches",
    "compute_metrics",
    "read_obstacles_csv",
    "read_trajectory_csv",
    "write_metrics_json",
    "write_obstacles_csv",
    "write_run_files",
    "write_trajectory_csv",
]

FORMAT_VERSION = 1
"""Version of the ``metrics.json`` and ``trajectory.csv`` formats written here."""

TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "speed_mps", "flight_path_deg",
                      "heading_deg", "bank_deg", "load_factor", "thrust_n")
"""Columns of ``trajectory.csv``, in order."""

WIND_COLUMNS = ("wind_x_mps", "wind_y_mps", "wind_z_mps")
"""Columns appended to ``trajectory.csv`` when the scenario has a ``wind`` section."""

OBSTACLE_COLUMNS = ("t_s", "id", "x_m", "y_m", "z_m")
"""Columns of ``obstacles.csv``, in order."""

LIMIT_TOLERANCE = 1e-6
"""A limit counts as exceeded beyond this fraction of its interval's width."""

_DECIMALS = 4
_FALLBACK_STATUSES = (PlanStatus.SEED, PlanStatus.UNSAFE)


def is_fallback(record: Any) -> bool:
    """Whether a replan did not fly the solver's result.

    Parameters
    ----------
    record : ReplanRecord
        A replan. Its fields are read: ``error`` set (the planner raised and the plan being
        flown was kept), or ``status`` ``"seed"`` (a seed flown because the solution was not
        predicted safe) or ``"unsafe"`` (nothing safe found). A solve stopped by its
        iteration or time budget still flies an improved, safe plan and is not a fallback.
    """
    if getattr(record, "error", None) is not None:
        return True
    return str(getattr(record, "status", record)) in _FALLBACK_STATUSES


@dataclass(frozen=True)
class ClosestApproach:
    """The closest approach of the aircraft to one obstacle's centre.

    Parameters
    ----------
    id : str
        The obstacle's identifier.
    radius_m : float
        Radius of its protection zone, m.
    min_distance_m : float or None
        Smallest centre distance over ``t >= appears_s``, m; None if the obstacle appeared
        after the run ended.
    time_s : float or None
        Time of the closest approach, s.
    aircraft_m : tuple of 3 floats or None
        Aircraft position at that time (linear within the step), m.
    center_m : tuple of 3 floats or None
        Obstacle centre at that time, m.
    """

    id: str
    radius_m: float
    min_distance_m: float | None
    time_s: float | None
    aircraft_m: tuple[float, float, float] | None
    center_m: tuple[float, float, float] | None

    @property
    def violated(self) -> bool:
        """True when the aircraft entered the protection zone."""
        return self.min_distance_m is not None and self.min_distance_m < self.radius_m

    @property
    def clearance_m(self) -> float | None:
        """``min_distance_m - radius_m``, m (negative inside the zone)."""
        return None if self.min_distance_m is None else self.min_distance_m - self.radius_m


def closest_approach(t_s: ArrayLike, points_m: ArrayLike, center_m: ArrayLike,
                     velocity_mps: ArrayLike = (0.0, 0.0, 0.0), appears_s: float = -math.inf,
                     ) -> tuple[float, float, NDArray[np.float64]] | None:
    """Closest approach of a sampled track to a point moving at constant velocity.

    The relative position is taken linear within each step (see the module notes).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Strictly increasing sample times, s.
    points_m : array_like, shape (N, 3)
        Track positions at ``t_s``, m.
    center_m : array_like, shape (3,)
        The moving point at t = 0 s, m.
    velocity_mps : array_like, shape (3,), optional
        Its constant velocity, m/s.
    appears_s : float, optional
        Only times ``t >= appears_s`` count, s (default: all).

    Returns
    -------
    (distance_m, time_s, track_point_m) or None
        The smallest distance, m, its time, s, and the track position then, m (shape (3,));
        None when no sample time reaches ``appears_s``.
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(points_m, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t_s: expected a non-empty 1-D array of strictly increasing finite times")
    if p.shape != (t.size, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"points_m: expected finite values of shape ({t.size}, 3), got {p.shape}")
    c0 = np.asarray(center_m, dtype=float)
    v = np.asarray(velocity_mps, dtype=float)
    if c0.shape != (3,) or v.shape != (3,):
        raise ValueError("center_m, velocity_mps: expected 3 numbers each")
    return _closest_approach(t, p, c0, v, float(appears_s))


def _closest_approach(t: NDArray[np.float64], p: NDArray[np.float64], c0: NDArray[np.float64],
                      v: NDArray[np.float64], appears_s: float,
                      ) -> tuple[float, float, NDArray[np.float64]] | None:
    return _closest_sampled(t, p, c0[None, :] + v[None, :] * t[:, None], appears_s)


def _closest_sampled(t: NDArray[np.float64], p: NDArray[np.float64], q: NDArray[np.float64],
                     appears_s: float) -> tuple[float, float, NDArray[np.float64]] | None:
    """Closest approach of track ``p`` to sampled positions ``q`` (both (N, 3) at ``t``)."""
    if t[-1] < appears_s:
        return None
    rel = p - q
    if t.size == 1:
        return float(np.linalg.norm(rel[0])), float(t[0]), p[0].copy()
    r0, d = rel[:-1], np.diff(rel, axis=0)
    dt = np.diff(t)
    keep = t[1:] >= appears_s
    s_low = np.clip((appears_s - t[:-1]) / dt, 0.0, 1.0)
    dd = np.einsum("ij,ij->i", d, d)
    s_free = np.divide(-np.einsum("ij,ij->i", r0, d), dd, out=np.zeros_like(dd), where=dd > 0)
    s = np.clip(s_free, s_low, 1.0)
    closest = r0 + s[:, None] * d
    dist = np.sqrt(np.einsum("ij,ij->i", closest, closest))
    dist[~keep] = np.inf
    i = int(np.argmin(dist))
    point = p[i] + s[i] * (p[i + 1] - p[i])
    return float(dist[i]), float(t[i] + s[i] * dt[i]), point


def _check_result(result: SimulationResult) -> None:
    t = np.asarray(result.t_s)
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("result: expected t_s to be a non-empty 1-D array of strictly "
                         "increasing finite times")
    if np.shape(result.state) != (n, 6) or not np.all(np.isfinite(result.state)):
        raise ValueError(f"result: expected state to hold finite values of shape ({n}, 6), "
                         f"got {np.shape(result.state)}")
    if np.shape(result.inputs) != (n, 3):
        raise ValueError(f"result: expected inputs of shape ({n}, 3), "
                         f"got {np.shape(result.inputs)}")


def closest_approaches(result: SimulationResult) -> list[ClosestApproach]:
    """The closest approach to each obstacle's and traffic aircraft's true position.

    In the order of ``result.obstacle_ids`` (the scenario's obstacles, then its traffic).

    Parameters
    ----------
    result : SimulationResult
        A closed-loop run.

    Returns
    -------
    list of ClosestApproach
    """
    _check_result(result)
    return _closest_approaches(result)


def _closest_approaches(result: SimulationResult) -> list[ClosestApproach]:
    t = np.asarray(result.t_s, dtype=float)
    p = np.asarray(result.position_m, dtype=float)
    truth = np.asarray(result.obstacle_positions_m, dtype=float)
    out = []
    for ident, radius, appears, q in zip(result.obstacle_ids, result.obstacle_radii_m,
                                         result.obstacle_appears_s, truth, strict=True):
        found = _closest_sampled(t, p, q, float(appears))
        if found is None:
            out.append(ClosestApproach(ident, float(radius), None, None, None, None))
            continue
        dist, when, point = found
        i = min(int(np.searchsorted(t, when, side="right")) - 1, t.size - 2) if t.size > 1 else 0
        frac = (when - t[i]) / (t[i + 1] - t[i]) if t.size > 1 else 0.0
        centre = q[i] + frac * (q[i + 1] - q[i]) if t.size > 1 else q[0]
        out.append(ClosestApproach(ident, float(radius), dist, when,
                                   (float(point[0]), float(point[1]), float(point[2])),
                                   (float(centre[0]), float(centre[1]), float(centre[2]))))
    return out


def _percentile(values: NDArray[np.float64], q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def _limit_quantities(result: SimulationResult) -> list[tuple[str, NDArray[np.float64],
                                                             tuple[float, float], float]]:
    """(file name, SI samples, SI interval, SI -> file-unit factor) per limited quantity."""
    lim = result.scenario.aircraft.limits
    deg = 180.0 / math.pi
    return [
        ("speed_mps", np.asarray(result.speed_mps, dtype=float), lim.speed_mps, 1.0),
        ("flight_path_deg", np.asarray(result.flight_path_rad, dtype=float),
         lim.flight_path_rad, deg),
        ("bank_deg", np.asarray(result.bank_rad, dtype=float), lim.bank_rad, deg),
        ("load_factor", np.asarray(result.load_factor, dtype=float), lim.load_factor, 1.0),
        ("thrust_n", np.asarray(result.thrust_n, dtype=float), lim.thrust_n, 1.0),
    ]


def _limits_exceeded(result: SimulationResult) -> list[dict[str, Any]]:
    t = np.asarray(result.t_s, dtype=float)
    exceeded = []
    for name, values, (low, high), factor in _limit_quantities(result):
        tol = LIMIT_TOLERANCE * (high - low)
        outside = np.maximum(values - high, low - values)
        outside = np.where(np.isfinite(outside), outside, -np.inf)
        i = int(np.argmax(outside))
        if outside[i] > tol:
            exceeded.append({"limit": name, "low": low * factor, "high": high * factor,
                             "worst": float(values[i]) * factor, "time_s": float(t[i])})
    return exceeded


def _track_path(ref: Reference, t: NDArray[np.float64], p: NDArray[np.float64],
                velocity_mps: NDArray[np.float64], delay_s: NDArray[np.float64]
                ) -> dict[str, Any]:
    cross = np.asarray(ref.cross_track_m(p), dtype=float)
    delay = float(delay_s[-1])
    # how far behind the reference's own position the last sample is: the schedule's delay
    # as a distance plus the lag behind the delayed reference point, along that point's own
    # tangent (never projected onto another lap of a repeating route)
    local = DelayedReference(ref, delay).local_lag_m(p[-1:], t[-1])
    lag = float(ref.speed_mps) * delay + float(local[0])
    # over the ground, as the reference's distance is: in wind the airspeed is not the speed
    # along the path
    speed = np.linalg.norm(np.asarray(velocity_mps, dtype=float), axis=1)
    flown_m = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))    # trapezoid rule
    extra = flown_m - float(ref.speed_mps) * float(t[-1] - t[0])
    return {
        "max_cross_track_m": float(np.max(cross)),
        "final_cross_track_m": float(cross[-1]),
        "final_along_track_lag_m": lag,
        "extra_distance_m": extra,
        "extra_path_m": extra + lag,
        "final_schedule_delay_s": delay,
    }


def _path_metrics(result: SimulationResult) -> dict[str, Any]:
    t = np.asarray(result.t_s, dtype=float)
    out = _track_path(result.scenario.reference, t, np.asarray(result.position_m, dtype=float),
                      result.velocity_mps, result.schedule_delay_s)
    out["traffic"] = [{"id": tr.id, **_track_path(tr.traffic.reference, t,
                                                  np.asarray(tr.position_m, dtype=float),
                                                  tr.velocity_mps,
                                                  tr.schedule_delay_s)}
                      for tr in result.traffic]
    return out


def _replan_metrics(result: SimulationResult) -> dict[str, Any]:
    solve = np.array([r.solve_ms for r in result.replans], dtype=float)
    solve = solve[np.isfinite(solve)]
    return {
        "count": len(result.replans),
        "skipped_quiet": result.quiet_skips,
        "solve_ms_p50": _percentile(solve, 50.0),
        "solve_ms_p99": _percentile(solve, 99.0),
        "solve_ms_max": float(solve.max()) if solve.size else None,
        "fallbacks": sum(1 for r in result.replans if is_fallback(r)),
        "errors": sum(1 for r in result.replans if getattr(r, "error", None) is not None),
        "unsafe": sum(1 for r in result.replans if r.status == PlanStatus.UNSAFE),
        "statuses": dict(Counter(str(r.status) for r in result.replans)),
        "reasons": dict(Counter(str(r.reason) for r in result.replans)),
    }


def compute_metrics(result: SimulationResult, *, rules: bool = True) -> dict[str, Any]:
    """The format-1 ``metrics.json`` mapping of a run (see the module notes).

    Parameters
    ----------
    result : SimulationResult
        A closed-loop run: times ``t_s`` (N,) in s, states (N, 6) and inputs (N, 3) in SI units,
        its scenario (obstacles, reference, aircraft limits) and replans.
    rules : bool, optional
        Include the ``rules`` entry (default). Its compliance assessment is most of the
        metrics' time (about 3 % of a campaign encounter); a caller that does not read it (a
        campaign row) leaves it out. Every other entry is the same either way.

    Returns
    -------
    dict
        Plain JSON-serialisable values (floats rounded to 4 decimals, ``None`` for missing or
        non-finite values).
    """
    _check_result(result)
    approaches = _closest_approaches(result)
    obstacles = [{"id": a.id, "radius_m": a.radius_m, "min_distance_m": a.min_distance_m,
                  "time_of_min_s": a.time_s, "violated": a.violated,
                  "clearance_m": a.clearance_m} for a in approaches]
    clearances = [a.clearance_m for a in approaches if a.clearance_m is not None]
    metrics = {
        "format": FORMAT_VERSION,
        "scenario": result.scenario.name,
        "source": result.scenario.source,
        "duration_s": float(result.scenario.duration_s),
        "obstacles": obstacles,
        "min_clearance_m": min(clearances) if clearances else None,
        "violations": sum(1 for a in approaches if a.violated),
        "path": _path_metrics(result),
        "limits": {"exceeded": _limits_exceeded(result)},
        "replans": _replan_metrics(result),
    }
    if rules:
        metrics["rules"] = _rules_metrics(result)
    return json_ready(metrics)


def _rules_metrics(result: SimulationResult) -> dict[str, Any]:
    """The ``rules`` entry: each conflict with a moving obstacle or aircraft, assessed."""
    from .rules.compliance import assess_run

    scenario = result.scenario
    t = np.asarray(result.t_s, dtype=float)
    positions = np.asarray(result.obstacle_positions_m, dtype=float)
    moving = [k for k in range(positions.shape[0])
              if np.ptp(positions[k], axis=0).max() > 1e-6] if t.size > 1 else []
    log = getattr(result, "rules", None)
    out: dict[str, Any] = {"right_of_way": bool(getattr(scenario, "right_of_way", False)),
                           "conflicts": []}
    if not moving:
        return out
    ref_pos, ref_vel, _ = scenario.reference.sample(t)
    ac = scenario.aircraft
    speed = max(float(np.median(np.hypot(ref_vel[:, 0], ref_vel[:, 1]))), 1.0)
    turn_rate = ac.gravity_mps2 * math.tan(ac.limits.bank_rad[1]) / speed
    ids = tuple(result.obstacle_ids[k] for k in moving)
    got = assess_run(t, result.position_m, ref_vel, positions[moving],
                     np.asarray(result.obstacle_radii_m, dtype=float)[moving], ids,
                     check_every_s=float(scenario.planner.replan_s), turn_rate_rps=turn_rate,
                     own_reference_m=ref_pos,
                     last_resort_s=None if log is None else log.last_resort_s)
    for ident in ids:
        if ident in got:
            entry = {"id": ident, **got[ident].as_dict(),
                     "last_resort_s": None if log is None else log.last_resort_s.get(ident)}
            out["conflicts"].append(entry)
    return out


def json_ready(value: Any, decimals: int = _DECIMALS) -> Any:
    """``value`` as plain Python types for strict JSON, recursively.

    Floats are rounded to ``decimals``, non-finite floats become None, ``-0.0`` becomes 0.0,
    NumPy scalars and arrays become Python numbers and lists.
    """
    if isinstance(value, Mapping):
        return {str(k): json_ready(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_ready(v, decimals) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if not math.isfinite(x):
            return None
        x = round(x, decimals)
        return 0.0 if x == 0.0 else x          # no "-0.0" in the file
    return value


def write_metrics_json(metrics: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write a metrics mapping as strict JSON (indented, UTF-8, trailing newline).

    Parameters
    ----------
    metrics : mapping
        Usually the output of :func:`compute_metrics`; numpy values and non-finite floats are
        converted as there.
    path : str or path-like
        Output file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    out = Path(path)
    text = json.dumps(json_ready(metrics), indent=2, allow_nan=False)
    out.write_text(text + "\n", encoding="utf-8")
    return out


def _trajectory_table(result: Any, wind: bool = False) -> NDArray[np.float64]:
    deg = 180.0 / math.pi
    heading = np.round(np.asarray(result.heading_rad, dtype=float) * deg, 6)
    heading = 180.0 - np.mod(180.0 - heading, 360.0)          # wrapped to (-180, 180]
    p = np.asarray(result.position_m, dtype=float)
    return np.column_stack([
        np.asarray(result.t_s, dtype=float), p[:, 0], p[:, 1], p[:, 2],
        np.asarray(result.speed_mps, dtype=float),
        np.asarray(result.flight_path_rad, dtype=float) * deg, heading,
        np.asarray(result.bank_rad, dtype=float) * deg,
        np.asarray(result.load_factor, dtype=float), np.asarray(result.thrust_n, dtype=float),
        *((np.asarray(result.wind_mps, dtype=float),) if wind else ()),
    ])


def _has_wind(result: Any) -> bool:
    scenario = getattr(result, "scenario", None)
    return scenario is not None and getattr(scenario, "wind", None) is not None


def _no_negative_zero(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """``values`` with what rounds to zero at 6 decimals from below set to 0, so that a CSV
    says 0.000000, not -0.000000 (as ``metrics.json`` writes no -0.0)."""
    return np.where((values < 0.0) & (values > -5e-7), 0.0, values)


def _write_table(path: str | os.PathLike, columns: tuple[str, ...],
                 table: NDArray[np.float64]) -> Path:
    out = Path(path)
    with out.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(columns) + "\n")
        np.savetxt(fh, _no_negative_zero(table), fmt="%.6f", delimiter=",")
    return out


def write_trajectory_csv(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Write ``trajectory.csv``: one row per output sample, columns :data:`TRAJECTORY_COLUMNS`.

    Angles are in degrees, heading wrapped to (-180, 180]; every value is written with
    6 decimals (1 um, 1e-6 deg). The header line is the column names joined by commas. When
    the scenario has a ``wind`` section the columns :data:`WIND_COLUMNS` follow (the wind at
    the aircraft on each step, gusts included, m/s); ``x, y, z`` stay ground positions and
    ``speed_mps`` the airspeed.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    _check_result(result)
    wind = _has_wind(result)
    columns = TRAJECTORY_COLUMNS + (WIND_COLUMNS if wind else ())
    return _write_table(path, columns, _trajectory_table(result, wind))


def write_obstacles_csv(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Write ``obstacles.csv``: every obstacle's and traffic aircraft's true position.

    One row per (output step, obstacle), time-major, columns :data:`OBSTACLE_COLUMNS`
    (static obstacles included, before their ``appears_s`` too); 6 decimals.

    Parameters
    ----------
    result : SimulationResult
        The run (``obstacle_ids``, ``obstacle_positions_m``).
    path : str or path-like
        Output file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    _check_result(result)
    t = np.asarray(result.t_s, dtype=float)
    q = _no_negative_zero(np.asarray(result.obstacle_positions_m, dtype=float))  # (K, N, 3)
    ids = list(result.obstacle_ids)
    out = Path(path)
    with out.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(OBSTACLE_COLUMNS) + "\n")
        for j, ident in enumerate(ids):
            if "," in ident or "\n" in ident or '"' in ident:
                ids[j] = '"' + ident.replace('"', '""') + '"'
        lines = []
        for n in range(t.size):
            for j, ident in enumerate(ids):
                x, y, z = q[j, n]
                lines.append(f"{t[n]:.6f},{ident},{x:.6f},{y:.6f},{z:.6f}\n")
        fh.write("".join(lines))
    return out


def read_obstacles_csv(path: str | os.PathLike) -> dict[str, dict[str, NDArray[np.float64]]]:
    """Read an ``obstacles.csv`` back.

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`write_obstacles_csv`.

    Returns
    -------
    dict of str to dict of str to ndarray
        Per id, float arrays ``t_s``, ``x_m``, ``y_m``, ``z_m`` (N,), in file order.
    """
    import csv

    src = Path(path)
    out: dict[str, dict[str, list[float]]] = {}
    with src.open(encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        header = tuple(next(reader, ()))
        if header != OBSTACLE_COLUMNS:
            raise ValueError(f"path: expected {src} to start with the header "
                             f"{','.join(OBSTACLE_COLUMNS)!r}, got {','.join(header)!r}")
        for row in reader:
            entry = out.setdefault(row[1], {k: [] for k in ("t_s", "x_m", "y_m", "z_m")})
            for key, cell in zip(("t_s", "x_m", "y_m", "z_m"), (row[0], *row[2:5]), strict=True):
                entry[key].append(float(cell))
    return {ident: {k: np.array(v) for k, v in cols.items()} for ident, cols in out.items()}


def write_run_files(result: SimulationResult, out_dir: str | os.PathLike,
                    metrics: Mapping[str, Any] | None = None) -> list[Path]:
    """Write the run's data files into ``out_dir`` (format 1, second edition).

    ``metrics.json``, ``trajectory.csv``, ``obstacles.csv`` (the header alone when there are
    no obstacles or traffic) and one ``trajectory-<id>.csv`` per traffic aircraft (the
    ownship's columns).

    Parameters
    ----------
    result : SimulationResult
        The run.
    out_dir : str or path-like
        An existing folder.
    metrics : mapping, optional
        The run's :func:`compute_metrics`, when the caller has it already (computed if not).

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(out_dir)
    metrics = compute_metrics(result) if metrics is None else metrics
    files = [write_metrics_json(metrics, folder / "metrics.json"),
             write_trajectory_csv(result, folder / "trajectory.csv")]
    # (always: a script reads it whatever the scenario; its header alone when nothing flies)
    files.append(write_obstacles_csv(result, folder / "obstacles.csv"))
    wind = _has_wind(result)
    columns = TRAJECTORY_COLUMNS + (WIND_COLUMNS if wind else ())
    for tr in result.traffic:
        files.append(_write_table(folder / f"trajectory-{tr.id}.csv", columns,
                                  _trajectory_table(tr, wind)))
    return files


def read_trajectory_csv(path: str | os.PathLike) -> dict[str, NDArray[np.float64]]:
    """Read a ``trajectory.csv`` (or a ``trajectory-<id>.csv``) back.

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`write_trajectory_csv`.

    Returns
    -------
    dict of str to ndarray
        One float array (N,) per column of :data:`TRAJECTORY_COLUMNS` (and of
        :data:`WIND_COLUMNS` when present), in file units.
    """
    src = Path(path)
    with src.open(encoding="utf-8") as fh:
        header = fh.readline().strip()
        columns = tuple(header.split(","))
        if columns not in (TRAJECTORY_COLUMNS, TRAJECTORY_COLUMNS + WIND_COLUMNS):
            raise ValueError(f"path: expected {src} to start with the header "
                             f"{','.join(TRAJECTORY_COLUMNS)!r} (optionally followed by "
                             f"{','.join(WIND_COLUMNS)!r}), got {header!r}")
        table = np.loadtxt(fh, delimiter=",", dtype=float, ndmin=2)
    if table.size == 0:
        table = np.empty((0, len(columns)))
    if table.shape[1] != len(columns):
        raise ValueError(f"path: expected {len(columns)} columns in {src}, "
                         f"got {table.shape[1]}")
    return {name: table[:, j].copy() for j, name in enumerate(columns)}
