"""The dense-airspace scenario: separations, return to the routes, replans and speed.

Usage::

    .venv/bin/python benchmarks/rules_dense.py [--file benchmarks/dense-airspace.yaml]
        [--duration S] [--back-m 30] [--tail-s 60]

Flies the scenario once (no plots) and prints:

- the wall time and how many times faster than real time it flew (the load matters: print
  ``uptime`` next to it);
- every pair of aircraft that came within the larger of their two zones (true positions,
  sampled on the output grid), and the smallest separation of all;
- per aircraft: its largest cross-track distance, the largest over the last ``--tail-s``
  seconds, the final along-track lag (measured locally: the schedule's delay plus the lag
  behind the delayed reference point along its tangent, never projected onto another lap),
  the final schedule delay, whether it is back on its route (cross-track at most ``--back-m``
  over the whole tail), and its replans by reason and the fallbacks among them;
- the medians over the aircraft of the largest cross-track and of the final lateness.

``--slip-m X`` sets every aircraft's ``planner.schedule_slip_m`` (``off``: a timed schedule);
by default the file's.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from dataclasses import replace
from itertools import combinations

import numpy as np

from splinecas.metrics import is_fallback
from splinecas.reference import DelayedReference
from splinecas.scenario import load_scenario
from splinecas.simulation import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", default="benchmarks/dense-airspace.yaml")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--back-m", type=float, default=30.0)
    ap.add_argument("--tail-s", type=float, default=60.0)
    ap.add_argument("--slip-m", default=None)
    args = ap.parse_args()
    sc = load_scenario(args.file)
    if args.slip_m is not None:
        slip = False if args.slip_m == "off" else float(args.slip_m)
        sc = replace(sc, planner=replace(sc.planner, schedule_slip_m=slip))
    if args.duration is not None:
        sc = replace(sc, duration_s=args.duration)
    start = time.perf_counter()
    r = simulate(sc, keep_plans=False)
    wall = time.perf_counter() - start
    print(f"{sc.name}: {sc.duration_s:.0f} s flown in {wall:.1f} s wall "
          f"({sc.duration_s / wall:.1f}x real time)")
    flown = [("ownship", sc.reference, r.position_m, r.replans, r.rules, None,
              r.schedule_delay_s)]
    flown += [(tr.id, tr.traffic.reference, tr.position_m, tr.replans, tr.rules,
               tr.traffic.radius_m, tr.schedule_delay_s) for tr in r.traffic]
    radius = max(x[5] for x in flown if x[5] is not None)
    t = np.asarray(r.t_s)
    losses, closest = [], (np.inf, "", "")
    for a, b in combinations(flown, 2):
        d = np.linalg.norm(a[2] - b[2], axis=1)
        i = int(np.argmin(d))
        if d[i] < closest[0]:
            closest = (float(d[i]), a[0], b[0])
        if d[i] < radius:
            losses.append((a[0], b[0], round(float(d[i]), 1), round(float(t[i]), 1)))
    print(f"losses of separation (< {radius:.0f} m): {len(losses)} {losses}")
    print(f"closest pair: {closest[1]}-{closest[2]} {closest[0]:.1f} m")
    tail = t >= t[-1] - args.tail_s
    not_back = 0
    largest, lateness, fallbacks = [], [], 0
    reasons_all: Counter[str] = Counter()
    print(f"{'id':8s} {'max xt':>7s} {'tail xt':>7s} {'lag':>7s} {'late s':>6s} {'back':>4s} "
          f"{'replans':>7s} {'fallb':>5s} {'resort':>6s}  reasons")
    for ident, ref, pos, replans, rules, _, delay in flown:
        xt = np.asarray(ref.cross_track_m(pos), dtype=float)
        late = float(delay[-1])
        lag = ref.speed_mps * late + float(DelayedReference(ref, late).local_lag_m(
            pos[-1:], t[-1:])[0])
        back = bool(xt[tail].max() <= args.back_m)
        not_back += not back
        reasons = Counter(str(x.reason) for x in replans)
        reasons_all.update(reasons)
        fb = sum(1 for x in replans if is_fallback(x))
        largest.append(float(xt.max()))
        lateness.append(late)
        fallbacks += fb
        resorts = 0 if rules is None else len(rules.last_resort_s)
        print(f"{ident:8s} {xt.max():7.1f} {xt[tail].max():7.1f} {lag:7.1f} {late:6.1f} "
              f"{'yes' if back else 'NO':>4s} {len(replans):7d} {fb:5d} {resorts:6d}  "
              f"{dict(reasons)}")
    n = len(flown)
    print(f"not back on route: {not_back} / {n}; replans {sum(reasons_all.values())} "
          f"({sum(reasons_all.values()) / n:.1f} per aircraft) {dict(reasons_all)}")
    print(f"median largest cross-track {np.median(largest):.1f} m; median lateness "
          f"{np.median(lateness):.1f} s (range {min(lateness):.1f}-{max(lateness):.1f}); "
          f"fallbacks {fallbacks}")


if __name__ == "__main__":
    main()
