"""One encounter looked at closely: what the ownship was told at each replan vs what happened.

:func:`explain_encounter` flies a scenario in closed loop and lines up, for the obstacle (or
traffic aircraft) of the equipped closest approach, the position and velocity the planner was
given at each replan with the true ones, and the straight-line prediction of each replan at the
time of the closest approach with where the obstacle really was then. ``splinecas campaign
--out DIR --explain INDEX`` prints it for an encounter of a campaign.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .evaluate import fly_equipped, separation_metrics, truth_tracks, unequipped_tracks
from .evaluate import sample_at as _interp

__all__ = ["explain_encounter", "format_explanation"]


def explain_encounter(scenario: Any, *, planner_overrides: Mapping[str, Any] | None = None
                      ) -> dict[str, Any]:
    """Fly ``scenario`` once with avoidance and compare what each replan was told with the truth.

    Parameters
    ----------
    scenario : Scenario
        The encounter.
    planner_overrides : mapping, optional
        :class:`splinecas.planner.PlannerConfig` fields for the run.

    Returns
    -------
    dict
        ``equipped`` and ``unequipped`` separation metrics (see
        :func:`splinecas.campaign.evaluate.separation_metrics`); ``obstacle``: the id of the
        equipped closest approach; ``replans``: one entry per replan with ``t_s``, ``status``,
        ``told_position_m``, ``true_position_m``, ``told_velocity_mps``, ``true_velocity_mps``
        (None when the obstacle was not known then), ``predicted_at_cpa_m`` and its error
        ``prediction_error_at_cpa_m`` (the replan's straight-line prediction at the time of the
        closest approach vs the truth), and ``own_position_m``.
    """
    result = fly_equipped(scenario, planner_overrides)
    t = np.asarray(result.t_s, dtype=float)
    truth = truth_tracks(result)
    equipped = separation_metrics(t, result.position_m, truth)
    own_u, tracks_u = unequipped_tracks(scenario, t, truth)
    unequipped = separation_metrics(t, own_u, tracks_u)
    ident, t_cpa = equipped["obstacle_id"], equipped["time_of_min_s"]
    track = next((tr for tr in truth if tr.id == ident), None)
    told = tuple(getattr(getattr(result, "reported", None), "told", ()) or ())
    replans = []
    for k, record in enumerate(result.replans):
        when = float(record.t_s)
        entry: dict[str, Any] = {
            "t_s": when, "status": str(record.status), "error": getattr(record, "error", None),
            "own_position_m": _interp(t, result.position_m, when).tolist(),
            "told_position_m": None, "told_velocity_mps": None, "true_position_m": None,
            "true_velocity_mps": None, "predicted_at_cpa_m": None,
            "prediction_error_at_cpa_m": None}
        if track is not None:
            pos = np.asarray(track.positions_m, dtype=float)
            entry["true_position_m"] = _interp(t, pos, when).tolist()
            entry["true_velocity_mps"] = _interp(t[1:], np.diff(pos, axis=0)
                                                 / np.diff(t)[:, None], when).tolist()
        field = told[k] if k < len(told) else None
        if field is not None and ident in field.ids and track is not None:
            j = field.ids.index(ident)
            entry["told_position_m"] = field.centers_at([when])[j, 0].tolist()
            entry["told_velocity_mps"] = np.asarray(field.velocities_mps[j]).tolist()
            if t_cpa is not None:
                predicted = field.centers_at([t_cpa])[j, 0]
                entry["predicted_at_cpa_m"] = predicted.tolist()
                entry["prediction_error_at_cpa_m"] = float(np.linalg.norm(
                    predicted - _interp(t, np.asarray(track.positions_m), t_cpa)))
        replans.append(entry)
    own_cpa = _interp(t, result.position_m, t_cpa).tolist() if t_cpa is not None else None
    true_cpa = (_interp(t, np.asarray(track.positions_m), t_cpa).tolist()
                if track is not None and t_cpa is not None else None)
    return {"scenario": scenario.name, "obstacle": ident, "equipped": equipped,
            "unequipped": unequipped, "own_at_cpa_m": own_cpa, "obstacle_at_cpa_m": true_cpa,
            "replans": replans}


def _vec(values: Any) -> str:
    return "-" if values is None else "(" + ", ".join(f"{v:.0f}" for v in values) + ")"


def format_explanation(info: Mapping[str, Any]) -> str:
    """A few lines for the terminal from :func:`explain_encounter`.

    Parameters
    ----------
    info : mapping
        What :func:`explain_encounter` returned.

    Returns
    -------
    str
    """
    eq, un = info["equipped"], info["unequipped"]
    lines = [f"{info['scenario']}: closest approach to {info['obstacle']} with avoidance "
             f"{eq['min_distance_m']:.1f} m at {eq['time_of_min_s']:.1f} s "
             f"(zone {eq['radius_m']:g} m, {'LoS' if eq['los'] else 'no LoS'}); without "
             f"{un['min_distance_m']:.1f} m at {un['time_of_min_s']:.1f} s "
             f"({'LoS' if un['los'] else 'no LoS'})",
             f"at the closest approach: ownship {_vec(info['own_at_cpa_m'])}, "
             f"{info['obstacle']} truly at {_vec(info['obstacle_at_cpa_m'])}",
             "replan  status           told position -> true position (error)      "
             "told velocity / true velocity   predicted at CPA (error)"]
    for r in info["replans"]:
        told, true = r["told_position_m"], r["true_position_m"]
        err = (f"{np.linalg.norm(np.subtract(told, true)):.0f} m" if told is not None
               and true is not None else "-")
        pred = (f"{_vec(r['predicted_at_cpa_m'])} ({r['prediction_error_at_cpa_m']:.0f} m)"
                if r["predicted_at_cpa_m"] is not None else "-")
        lines.append(f"{r['t_s']:6.1f}  {r['status'][:15]:15s}  {_vec(told)} -> {_vec(true)} "
                     f"({err})  {_vec(r['told_velocity_mps'])} / {_vec(r['true_velocity_mps'])}"
                     f"  {pred}")
    return "\n".join(lines)
