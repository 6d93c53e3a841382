"""Why an encounter lost separation in turbulence: the chain of replans before the loss.

Usage::

    python benchmarks/turbulence_losses.py CAMPAIGN_DIR [--index I ...] [--wind-estimate-s T]

Reads a campaign's rows (``splinecas campaign --out CAMPAIGN_DIR``), re-flies each encounter
with a loss of separation (or the ``--index`` ones) from its generated scenario, and prints per
encounter one line for the run and one per replan: the status and seed, the aircraft's lag
behind its timed schedule and its cross-track and height offsets from the route, its airspeed,
the airspeed the timed schedule asks for in the wind the planner was told (the reference's
ground velocity minus that wind; ``need``) against the speed limit, the most airspeed the plan
itself asks in that wind over its first 30 s (``plan``), the schedule's delay in force
(``delay``: a paced or slipped schedule runs late), the told wind, and the smallest
predicted gap of the plan outside ``radius + margin`` (negative: the plan itself eats the
margin), and ``grow``: how fast the margins told grow with the prediction's age (m/s; in
turbulence the aircraft's drift from its plans widens them while it cannot follow). The
line for the run names the first replan that was not ``optimal`` and the lag
then: in the losses looked at, that is where a chain of ``iteration-limit`` / ``seed`` /
``unsafe`` replans began. A ``kept: the plan being flown`` line is a replan whose new plan
was worse than the plan flown, judged on that plan: in 5 of the 6 losses of the
``wind8-moderate`` development set (seed 12, 2,000 encounters) a chain of 5-21 of them ran
(``conflict`` replans one a second): the conflict check judges the plan moved to where the
aircraft is and found it in conflict, while the plan kept, judged where it itself runs, still
showed a positive ``gap``.
"""

from __future__ import annotations

import argparse
import glob
import json
import os

import numpy as np


def _rows(directory: str):
    import pandas as pd

    files = sorted(glob.glob(os.path.join(directory, "rows", "*.parquet")))
    return pd.concat(pd.read_parquet(f) for f in files).sort_values("index")


def explain(seed: int, index: int, condition: str, gains) -> list[str]:
    from splinecas.campaign.encounters import campaign_encounter, condition_config
    from splinecas.simulation import simulate

    enc = campaign_encounter(seed, index, condition_config(condition))
    sc = enc.scenario
    r = simulate(sc, gains=gains)
    t = r.t_s
    dist = np.linalg.norm(r.position_m[None] - r.obstacle_positions_m, axis=2).min(axis=0)
    ref = sc.reference.sample(t)[0]
    top = sc.aircraft.limits.speed_mps[1]
    lines, first = [], None
    for rec, plan, told in zip(r.replans, r.plans, r.reported.told, strict=True):
        k = min(round(rec.t_s / (t[1] - t[0])), t.size - 1)
        x = r.state[k]
        heading = np.arctan2(*(sc.reference.sample(t[k:k + 1])[1][0][[1, 0]]))
        d = r.position_m[k] - ref[k]
        lag = -(d[0] * np.cos(heading) + d[1] * np.sin(heading))
        cross = -d[0] * np.sin(heading) + d[1] * np.cos(heading)
        tt = plan.t0_s + plan.grid.t_s
        moving = ~told.is_static
        gap = (float(np.min(told.subset(moving).surface_distance_m(plan.samples.position_m, tt)
                            - told.subset(moving).margins_at(tt))) if moving.any() else np.inf)
        if first is None and str(rec.status) != "optimal" and "kept" not in rec.seed:
            first = (rec.t_s, lag)
        grow = float(told.prediction[:, 4].max()) if len(told) else 0.0
        told_wind = np.zeros(3) if plan.wind_mps is None else np.asarray(plan.wind_mps)
        wind = np.array2string(np.round(told_wind[:2], 1))
        # the airspeed the schedule asks for: the reference's ground velocity in the told wind
        need = float(np.linalg.norm(sc.reference.sample(t[k:k + 1])[1][0] - told_wind))
        # the most airspeed the plan itself asks in that wind, over its first 30 s
        early = plan.t_grid_s[plan.t_grid_s <= plan.t0_s + 30.0]
        asked = (float(np.max(plan.flat_state_at(early).speed_mps))
                 if plan.aircraft is not None else float("nan"))
        lines.append(f"  {rec.t_s:6.1f} {rec.reason:9s} {rec.status!s:15s} "
                     f"{rec.seed[:26]:26s} lag {lag:6.0f} m  cross {cross:6.0f} m  "
                     f"dz {d[2]:5.0f} m  V {x[5]:4.1f} need {need:4.1f}/{top:.0f} "
                     f"plan {asked:4.1f} delay {r.schedule_delay_s[k]:5.1f} s  told {wind:12s} "
                     f"gap {gap:7.1f} m  grow {grow:4.1f} m/s  d {dist[k]:6.0f} m")
    head = (f"encounter {index}: closest {dist.min():.1f} m at {t[dist.argmin()]:.1f} s, "
            f"{len(r.replans)} replans; first replan not optimal: "
            + ("none" if first is None else f"{first[0]:.1f} s, {first[1]:.0f} m behind "
               "the schedule"))
    return [head, *lines]


def main(argv=None) -> int:
    from splinecas.simulation import TrackingGains

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign")
    ap.add_argument("--index", type=int, nargs="*")
    ap.add_argument("--wind-estimate-s", type=float, default=None,
                    help="fly with this wind-estimate time constant (default: the gains')")
    args = ap.parse_args(argv)
    with open(os.path.join(args.campaign, "manifest.json")) as fh:
        manifest = json.load(fh)
    seed, condition = manifest["seed"], manifest["config"]["condition"]
    idx = args.index
    if not idx:
        rows = _rows(args.campaign)
        idx = rows[rows.equipped_los]["index"].tolist()
    gains = (TrackingGains() if args.wind_estimate_s is None
             else TrackingGains(wind_estimate_s=args.wind_estimate_s))
    for i in idx:
        print("\n".join(explain(seed, int(i), condition, gains)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
