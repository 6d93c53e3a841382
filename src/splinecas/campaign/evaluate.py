"""One encounter -> one flat row: the equipped run, the unequipped track, their metrics.

The *equipped* aircraft flies the scenario in closed loop (:func:`splinecas.simulation.simulate`).
The *unequipped* aircraft flies the reference exactly: its track is ``reference.sample(t)`` on the
same output times. Both tracks are measured the same way against every obstacle, from the time
it exists (``t >= appears_s``), with the relative position taken linear within each output step
(exact for straight-line tracks):

``*_min_distance_m``
    The smallest distance to an obstacle's centre (:func:`splinecas.metrics.closest_approach`);
    ``*_min_clearance_m`` is the smallest distance minus the zone radius.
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
``final_cross_track_m`` and ``extra_distance_m`` as in ``metrics.json``; ``replans``;
``solve_ms_p50`` and ``solve_ms_max`` (timing); ``fallbacks``, the replans in which the
solver's result was not flown (:func:`splinecas.metrics.is_fallback`: ``"seed"``, ``"unsafe"``
or an error);
``unsafe_replans``; ``limits_exceeded`` (comma-separated names).

An encounter that raises anywhere is still a row: ``error`` holds ``"Type: message"`` and the
measured columns are null. ``wall_s`` is the wall time of the whole row (timing).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..metrics import closest_approach, compute_metrics, is_fallback, json_ready
from .encounters import GENERATOR_VERSION, Encounter, EncounterConfig, campaign_encounter

__all__ = [
    "NMAC_HORIZONTAL_M",
    "NMAC_VERTICAL_M",
    "ROW_COLUMNS",
    "TIMING_COLUMNS",
    "evaluate_encounter",
    "evaluate_index",
    "nmac_occurs",
    "separation_metrics",
]

NMAC_HORIZONTAL_M = 152.4
"""NMAC horizontal threshold, m (500 ft)."""

NMAC_VERTICAL_M = 30.48
"""NMAC vertical threshold, m (100 ft)."""


_DECIMALS = 4

ROW_COLUMNS: tuple[tuple[str, str], ...] = (
    ("index", "int"), ("id", "str"), ("seed", "int"), ("generator_version", "int"),
    ("family", "str"), ("n_obstacles", "int"), ("duration_s", "float"), ("tca_s", "float"),
    ("horizontal_miss_m", "float"), ("miss_side", "int"), ("vertical_miss_m", "float"),
    ("intruder_speed_mps", "float"), ("intruder_heading_deg", "float"),
    ("vertical_rate_mps", "float"), ("appears_s", "float"), ("last_tca_s", "float"),
    ("feasible", "bool"), ("escape", "str"), ("tries", "int"),
    ("equipped_min_distance_m", "float"), ("equipped_min_clearance_m", "float"),
    ("equipped_cpa_horizontal_m", "float"), ("equipped_cpa_vertical_m", "float"),
    ("equipped_time_of_min_s", "float"), ("equipped_los", "bool"), ("equipped_nmac", "bool"),
    ("unequipped_min_distance_m", "float"), ("unequipped_min_clearance_m", "float"),
    ("unequipped_cpa_horizontal_m", "float"), ("unequipped_cpa_vertical_m", "float"),
    ("unequipped_time_of_min_s", "float"), ("unequipped_los", "bool"),
    ("unequipped_nmac", "bool"),
    ("max_cross_track_m", "float"), ("final_cross_track_m", "float"),
    ("extra_distance_m", "float"), ("replans", "int"), ("solve_ms_p50", "float"),
    ("solve_ms_max", "float"), ("fallbacks", "int"), ("unsafe_replans", "int"),
    ("limits_exceeded", "str"), ("error", "str"), ("wall_s", "float"),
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


def separation_metrics(t_s: NDArray[np.float64], points_m: NDArray[np.float64],
                       obstacles: Any) -> dict[str, Any]:
    """Closest approach, loss of separation and NMAC of a track against obstacles.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Strictly increasing times, s.
    points_m : ndarray, shape (N, 3)
        Track positions, m.
    obstacles : sequence of SphereObstacle
        The obstacles (each counts from its ``appears_s``).

    Returns
    -------
    dict
        ``min_distance_m``, ``min_clearance_m``, ``cpa_horizontal_m``, ``cpa_vertical_m``,
        ``time_of_min_s`` (None without an obstacle met), ``los`` and ``nmac`` (bool).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(points_m, dtype=float)
    best: tuple[float, float, float, float, float] | None = None
    los = nmac = False
    for ob in obstacles:
        c0 = np.asarray(ob.center_m, dtype=float)
        v = np.asarray(ob.velocity_mps, dtype=float)
        found = closest_approach(t, p, c0, v, ob.appears_s)
        if found is None:
            continue
        dist, when, point = found
        rel_cpa = point - (c0 + v * when)
        clearance = dist - ob.radius_m
        los = los or dist < ob.radius_m
        if best is None or clearance < best[1]:
            best = (dist, clearance, float(np.hypot(rel_cpa[0], rel_cpa[1])),
                    float(abs(rel_cpa[2])), when)
        keep = t >= ob.appears_s
        if not nmac and keep.any():
            k0 = int(np.argmax(keep))
            rel = p[k0:] - (c0[None, :] + v[None, :] * t[k0:, None])
            tt = t[k0:]
            if k0 > 0 and t[k0] > ob.appears_s:          # the step that straddles appears_s
                prev = p[k0 - 1] - (c0 + v * t[k0 - 1])
                s = (ob.appears_s - t[k0 - 1]) / (t[k0] - t[k0 - 1])
                rel = np.vstack([prev + s * (rel[0] - prev), rel])
                tt = np.concatenate([[ob.appears_s], tt])
            nmac = nmac_occurs(tt, rel)
    if best is None:
        return {"min_distance_m": None, "min_clearance_m": None, "cpa_horizontal_m": None,
                "cpa_vertical_m": None, "time_of_min_s": None, "los": False, "nmac": False}
    return {"min_distance_m": best[0], "min_clearance_m": best[1], "cpa_horizontal_m": best[2],
            "cpa_vertical_m": best[3], "time_of_min_s": best[4], "los": bool(los),
            "nmac": bool(nmac)}


def _prefixed(prefix: str, values: Mapping[str, Any]) -> dict[str, Any]:
    return {f"{prefix}_{k}": v for k, v in values.items()}


def _empty_row() -> dict[str, Any]:
    return {name: None for name, _ in ROW_COLUMNS}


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
    from ..simulation import planner_config_for, simulate

    start = time.perf_counter()
    scenario = encounter.scenario
    row = _empty_row()
    row.update({"index": encounter.index, "id": encounter.id, "seed": seed,
                "generator_version": GENERATOR_VERSION, "error": ""})
    row.update(encounter.params())

    config = planner_config_for(scenario, **dict(planner_overrides or {}))
    result = simulate(scenario, planner_config=config, keep_plans=False)
    t = np.asarray(result.t_s, dtype=float)
    row.update(_prefixed("equipped", separation_metrics(t, result.position_m,
                                                        scenario.obstacles)))
    reference_track = scenario.reference.sample(t)[0]
    row.update(_prefixed("unequipped", separation_metrics(t, reference_track,
                                                          scenario.obstacles)))

    metrics = compute_metrics(result)
    path, replans = metrics["path"], metrics["replans"]
    row.update({
        "max_cross_track_m": path["max_cross_track_m"],
        "final_cross_track_m": path["final_cross_track_m"],
        "extra_distance_m": path.get("extra_distance_m"),
        "replans": len(result.replans),
        "solve_ms_p50": replans["solve_ms_p50"],
        "solve_ms_max": replans["solve_ms_max"],
        "fallbacks": sum(1 for r in result.replans if is_fallback(r.status)),
        "unsafe_replans": sum(1 for r in result.replans if r.status == "unsafe"),
        "limits_exceeded": ",".join(e["limit"] for e in metrics["limits"]["exceeded"]),
    })
    row["wall_s"] = time.perf_counter() - start
    return {name: _round(row[name]) for name, _ in ROW_COLUMNS}


def evaluate_index(seed: int, index: int, config: EncounterConfig | None = None,
                   planner_overrides: Mapping[str, Any] | tuple | None = None
                   ) -> dict[str, Any]:
    """Generate and evaluate encounter ``index`` of the campaign ``seed``; never raises.

    This is the task a campaign ships to its workers (local processes or Dask): its arguments
    are small and picklable, and the encounter is regenerated where it runs.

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
        row = _empty_row()
        last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        where = f" (at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
        row.update({"index": int(index), "id": f"enc-{int(index):06d}", "seed": int(seed),
                    "generator_version": GENERATOR_VERSION,
                    "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}{where}",
                    "wall_s": time.perf_counter() - start})
        try:                                    # the geometry, when generation itself worked
            row.update(campaign_encounter(seed, index, config).params())
        except Exception:
            pass
        return {name: _round(row[name]) for name, _ in ROW_COLUMNS}
