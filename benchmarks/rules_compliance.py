"""Compliance with the rules of the air over equipped-vs-equipped encounters (``docs/rules.md``).

Usage::

    .venv/bin/python benchmarks/rules_compliance.py [--n 100] [--seed 10] [--start 0]
        [--families head-on crossing overtaking] [--off] [--list]

Flies the campaign's ``equipped-FAMILY-rules`` encounters (``--off``: ``equipped-FAMILY``,
the same geometry with the rules off) and assesses each aircraft's own conflict with the
other (both views: the ownship's and the traffic aircraft's, each against its own reference)
with :func:`splinecas.rules.compliance.assess_run`, the record ``metrics.json`` keeps.
Prints the compliance per class and role over the conflicts where the compliant side was
feasible, and with ``--list`` every non-compliant one (encounter, view, class, required and
passed side, distance, detection and closest-approach times). It also prints the
losses of separation between the pair (true positions, against the traffic's zone).

Which conflicts count (the goal is compliance "where the compliant side was feasible"):

- a give-way conflict counts when ``feasible_compliant`` is True
  (:func:`splinecas.rules.compliance.assess_compliance`: at detection, a turn at the
  aircraft's steady maximum-bank rate, then straight, reaches the required side with the
  zone's clearance before the predicted closest approach);
- a stand-on conflict counts when keeping course within the tolerance (30 m) was feasible
  for that aircraft: it is flown once more **alone** (same start, same reference, nothing
  else in the sky) and its largest deviation from its reference over the same window must be
  within the tolerance; the conflict is excluded when it is not, and the deviation flown is
  within the tolerance of the solo one (a larger one is a manoeuvre, and a miss). An
  aircraft that cannot hold its course even alone (an overtaken
  aircraft whose reference speed lies on the planner's speed-limit wall, 20.0-20.2 m/s
  against a 20 m/s limit, weaves 40-100 m about it) is not judged on keeping course.
  ``--strict`` counts every stand-on conflict (the record ``metrics.json`` keeps).

``--no-pass-rows`` flies without the pass rows of the required sides (``docs/rules.md``),
for comparison.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from dataclasses import replace

import numpy as np

from splinecas import planner as planner_module
from splinecas.campaign.encounters import condition_config, encounter_rng, generate_encounter
from splinecas.campaign.evaluate import fly_equipped
from splinecas.rules.compliance import assess_run
from splinecas.scenario import OwnshipInitial


def views(result):
    """(view, records) for the ownship and every traffic aircraft, each against the others."""
    sc = result.scenario
    t = np.asarray(result.t_s, dtype=float)
    flown = [("ownship", sc.aircraft, sc.reference, result.position_m,
              result.rules.last_resort_s if result.rules else None)]
    for tr in result.traffic:
        flown.append((tr.id, tr.traffic.aircraft, tr.traffic.reference, tr.position_m,
                      tr.rules.last_resort_s if tr.rules else None))
    radius = float(np.max(result.obstacle_radii_m)) if len(result.obstacle_radii_m) else 150.0
    for i, (ident, ac, ref, pos, resort) in enumerate(flown):
        others = [(o[0], o[3]) for j, o in enumerate(flown) if j != i]
        ref_pos, ref_vel, _ = ref.sample(t)
        speed = max(float(np.median(np.hypot(ref_vel[:, 0], ref_vel[:, 1]))), 1.0)
        rate = ac.gravity_mps2 * math.tan(ac.limits.bank_rad[1]) / speed
        got = assess_run(t, pos, ref_vel, np.stack([o[1] for o in others]),
                         np.full(len(others), radius), tuple(o[0] for o in others),
                         check_every_s=float(sc.planner.replan_s), turn_rate_rps=rate,
                         own_reference_m=ref_pos, last_resort_s=resort)
        yield ident, got


def solo_deviation_m(result, view: str, detected_s: float, end_s: float) -> float:
    """Largest horizontal deviation from its reference of aircraft ``view`` flown alone from
    its own start, between ``detected_s`` and ``end_s``, m."""
    sc = result.scenario
    if view == "ownship":
        own, ref, ac = sc.ownship, sc.reference, sc.aircraft
    else:
        tr = next(x.traffic for x in result.traffic if x.id == view)
        own = OwnshipInitial(tr.position_m, tr.speed_mps, tr.heading_rad, tr.flight_path_rad)
        ref, ac = tr.reference, tr.aircraft
    alone = replace(sc, ownship=own, reference=ref, aircraft=ac, obstacles=(), traffic=())
    r = fly_equipped(alone)
    t = np.asarray(r.t_s)
    window = (t >= detected_s - 1e-9) & (t <= end_s + 1e-9)
    ref_pos = ref.sample(t)[0]
    return float(np.max(np.linalg.norm((r.position_m - ref_pos)[window, :2], axis=1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--families", nargs="*", default=["head-on", "crossing", "overtaking"])
    ap.add_argument("--off", action="store_true")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--strict", action="store_true")
    ap.add_argument("--no-pass-rows", action="store_true")
    args = ap.parse_args()
    if args.no_pass_rows:
        planner_module._pass_rows = lambda *a: (np.zeros((0, a[5].size, 3)), np.zeros(0), [])
    excluded = defaultdict(int)
    table = defaultdict(lambda: [0, 0])
    misses = []
    losses = defaultdict(list)
    for fam in args.families:
        cfg = condition_config(f"equipped-{fam}" + ("" if args.off else "-rules"))
        for i in range(args.start, args.start + args.n):
            enc = generate_encounter(encounter_rng(args.seed, i), i, cfg)
            result = fly_equipped(enc.scenario)
            for tr in result.traffic:
                sep = float(np.min(np.linalg.norm(result.position_m - tr.position_m, axis=1)))
                if sep < tr.traffic.radius_m:
                    losses[fam].append((i, round(sep, 1)))
            for view, got in views(result):
                for other, c in got.items():
                    d = c.as_dict()
                    if d["complied"] is None or not d["feasible_compliant"]:
                        continue
                    key = (fam, d["class"], d["role"])
                    if d["role"] == "stand-on" and not args.strict and not d["complied"]:
                        log = (result.rules if view == "ownship" else next(
                            x.rules for x in result.traffic if x.id == view))
                        began = None if log is None else log.last_resort_s.get(other)
                        end = d["t_cpa_s"] if began is None else min(d["t_cpa_s"], began)
                        solo = solo_deviation_m(result, view, d["detected_s"], end)
                        if solo > 30.0 and d["stand_on_deviation_m"] <= solo + 30.0:
                            excluded[key] += 1
                            print(f"excluded {fam} enc {i} view {view}: stand-on deviation "
                                  f"{d['stand_on_deviation_m']:.0f} m, alone {solo:.0f} m")
                            continue
                    table[key][1] += 1
                    table[key][0] += bool(d["complied"])
                    if not d["complied"]:
                        misses.append((fam, i, view, other, d))
    print(f"rules {'off' if args.off else 'on'}, encounters {args.start}.."
          f"{args.start + args.n - 1}, seed {args.seed}")
    total = [0, 0]
    for key in sorted(table):
        ok, n = table[key]
        total[0] += ok
        total[1] += n
        print(f"{key[0]:11s} {key[1]:28s} {key[2]:9s} {ok:4d} / {n:4d} ({100 * ok / n:5.1f} %)"
              f"  excluded {excluded[key]}")
    if total[1]:
        print(f"all {total[0]} / {total[1]} ({100 * total[0] / total[1]:.1f} %)")
    for fam in args.families:
        print(f"{fam}: losses of separation {len(losses[fam])} / {args.n} {losses[fam]}")
    if args.list:
        for fam, i, view, other, d in misses:
            print(f"MISS {fam} enc {i} view {view} vs {other}: {d['class']} {d['role']} "
                  f"req {d['required_side']} passed {d['side_passed']} "
                  f"dist {d['distance_m']:.0f} det {d['detected_s']:.0f} "
                  f"cpa {d['t_cpa_s']:.0f} dev {d.get('stand_on_deviation_m')}")


if __name__ == "__main__":
    main()
