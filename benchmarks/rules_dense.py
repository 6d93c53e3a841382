"""The dense-airspace scenario: separations, return to the routes, replans and speed.

Usage::

    .venv/bin/python benchmarks/rules_dense.py [--file benchmarks/dense-airspace.yaml]
        [--duration S] [--back-m 30] [--tail-s 60]

Flies the scenario once (no plots) and prints:

- the wall time and how many times faster than real time it flew (the load matters: print
  ``uptime`` next to it), and the process's CPU time (one core);
- every pair of aircraft that came within the larger of their two zones (true positions,
  sampled on the output grid), and the smallest separation of all;
- per aircraft: its largest cross-track distance, the largest over the last ``--tail-s``
  seconds, the final along-track lag (measured locally: the schedule's delay plus the lag
  behind the delayed reference point along its tangent, never projected onto another lap),
  the final schedule delay, whether it is back on its route (below), and its replans by
  reason and the fallbacks among them;
- the medians over the aircraft of the largest cross-track and of the final lateness.

**Back on route** (an aircraft; every one must be): whenever no other aircraft has been in
its way for ``--settle-s`` (60 s), it is within ``--back-m`` (30 m) across and along its
route of where its schedule has it (its reference at ``t - delay``: the direction of flight
counts, and another lap of the circuit does not). Another aircraft is *in its way* at ``t``
when its true path over the next ``--look-s`` (100 s, the planning horizon: an early
avoidance is not held against the aircraft) comes within ``--way-m`` (250 m: the 150 m
zone, the 50 m intent margin, the 20 m buffer and some) of where this aircraft's schedule
has it at the same times. It is checked at every such time of the run, not only at its end;
``free`` is the share of the run it applies to, ``off`` the largest offset then. The earlier
figure (cross-track to the nearest point of the whole route, at most ``--back-m`` over the
last ``--tail-s``) is printed as ``tail xt``.

The scenario is flown ``--look-s`` past its duration (the true paths over the next
``--look-s`` are needed to know whether anyone is in the way at its last moments; without
them an aircraft giving way to another whose pass falls after the end counted as off its
route with nobody in the way) and the return to the routes is judged up to its duration;
losses of separation, the closest pair and the cross-track figures count the whole flight.
``--no-look-past-end`` flies the duration only.

``--slip-m X`` sets every aircraft's ``planner.schedule_slip_m`` (``off``: a timed schedule);
by default the file's.

``--explain`` keeps the plans and prints, for each aircraft not back, every interval it is
off its schedule while nobody is in its way: the worst offset (across, along), then each
plan made from 60 s before the interval to its worst time (start, seed, status, the sides
it held, its largest distance from the schedule, and how far the route turns within its
horizon): a side held through a corner of the route shows as a held side, a turn of 90 deg
and a plan 140-180 m off (``docs/traffic.md``).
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
    ap.add_argument("--way-m", type=float, default=250.0)
    ap.add_argument("--look-s", type=float, default=100.0)
    ap.add_argument("--settle-s", type=float, default=60.0)
    ap.add_argument("--explain", action="store_true")
    ap.add_argument("--no-look-past-end", action="store_true",
                    help="fly only the scenario's duration (the last --look-s seconds are "
                    "then judged on a truncated look-ahead)")
    args = ap.parse_args()
    sc = load_scenario(args.file)
    if args.slip_m is not None:
        slip = False if args.slip_m == "off" else float(args.slip_m)
        sc = replace(sc, planner=replace(sc.planner, schedule_slip_m=slip))
    if args.duration is not None:
        sc = replace(sc, duration_s=args.duration)
    judged_s = sc.duration_s
    if not args.no_look_past_end:
        # whether another aircraft is in the way at t needs the true paths up to t + look_s:
        # fly that much past the end, judge the return to the route up to the end only
        sc = replace(sc, duration_s=judged_s + args.look_s)
    start, cpu = time.perf_counter(), time.process_time()
    r = simulate(sc, keep_plans=args.explain)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    print(f"{sc.name}: {sc.duration_s:.0f} s flown in {wall:.1f} s wall "
          f"({sc.duration_s / wall:.1f}x real time), {cpu:.1f} s CPU "
          f"({sc.duration_s / cpu:.1f}x); the return to the routes judged over the first "
          f"{judged_s:.0f} s")
    flown = [("ownship", sc.reference, r.position_m, r.replans, r.rules, None,
              r.schedule_delay_s)]
    flown += [(tr.id, tr.traffic.reference, tr.position_m, tr.replans, tr.rules,
               tr.traffic.radius_m, tr.schedule_delay_s) for tr in r.traffic]
    plans = {"ownship": r.plans, **{tr.id: tr.plans for tr in r.traffic}}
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
    truth = np.stack([x[2] for x in flown])
    not_back = 0
    largest, lateness, fallbacks = [], [], 0
    reasons_all: Counter[str] = Counter()
    print(f"{'id':8s} {'max xt':>7s} {'tail xt':>7s} {'lag':>7s} {'late s':>6s} {'free':>4s} "
          f"{'off':>6s} {'back':>4s} {'replans':>7s} {'fallb':>5s} {'resort':>6s}  reasons")
    for i, (ident, ref, pos, replans, rules, _, delay) in enumerate(flown):
        xt = np.asarray(ref.cross_track_m(pos), dtype=float)
        late = float(delay[-1])
        lag = ref.speed_mps * late + float(DelayedReference(ref, late).local_lag_m(
            pos[-1:], t[-1:])[0])
        free, off = route_return(t, ref, pos, delay, np.delete(truth, i, axis=0), args)
        free &= t <= judged_s + 1e-9
        back = bool(np.all(off[free] <= args.back_m))
        worst = float(off[free].max()) if free.any() else 0.0
        not_back += not back
        reasons = Counter(str(x.reason) for x in replans)
        reasons_all.update(reasons)
        fb = sum(1 for x in replans if is_fallback(x))
        largest.append(float(xt.max()))
        lateness.append(late)
        fallbacks += fb
        resorts = 0 if rules is None else len(rules.last_resort_s)
        print(f"{ident:8s} {xt.max():7.1f} {xt[tail].max():7.1f} {lag:7.1f} {late:6.1f} "
              f"{free.mean():4.0%} {worst:6.1f} {'yes' if back else 'NO':>4s} {len(replans):7d} "
              f"{fb:5d} {resorts:6d}  {dict(reasons)}")
        if args.explain and not back:
            explain(t, ref, pos, delay, free, off, plans[ident], args)
    n = len(flown)
    print(f"not back on route: {not_back} / {n}; replans {sum(reasons_all.values())} "
          f"({sum(reasons_all.values()) / n:.1f} per aircraft) {dict(reasons_all)}")
    print(f"median largest cross-track {np.median(largest):.1f} m; median lateness "
          f"{np.median(lateness):.1f} s (range {min(lateness):.1f}-{max(lateness):.1f}); "
          f"fallbacks {fallbacks}")


def explain(t, ref, pos, delay, free, off, plans, args) -> None:
    """Print the intervals off the schedule with nobody in the way, and the plans before
    each (module notes)."""
    sched, vel, _ = ref.sample(t - delay)
    tangent = vel / np.linalg.norm(vel, axis=1, keepdims=True)
    rel = pos - sched
    along = np.einsum("ij,ij->i", rel, tangent)
    across = tangent[:, 0] * rel[:, 1] - tangent[:, 1] * rel[:, 0]
    bad = np.flatnonzero(free & (off > args.back_m))
    for run in np.split(bad, np.flatnonzero(np.diff(bad) > 1) + 1):
        j = run[np.argmax(off[run])]
        print(f"    off {t[run[0]]:.0f}-{t[run[-1]]:.0f} s: worst {off[j]:.0f} m at {t[j]:.0f} s "
              f"(across {across[j]:+.0f}, along {along[j]:+.0f})")
        for plan in plans:
            if not t[run[0]] - 60.0 <= plan.t0_s <= t[j]:
                continue
            tt = plan.t_grid_s
            late = float(np.interp(plan.t0_s, t, delay))
            rp, rv, _ = ref.sample(tt - late)
            dev = float(np.linalg.norm(plan.samples.position_m - rp, axis=1).max())
            chi = np.unwrap(np.arctan2(rv[:, 1], rv[:, 0]))
            turn = float(np.degrees(np.ptp(chi)))
            print(f"      plan {plan.t0_s:6.0f} s  {plan.seed:28s} {plan.status!s:15s} "
                  f"held {plan.sides}  {dev:4.0f} m off  route turns {turn:3.0f} deg")


def route_return(t, ref, pos, delay, others, args):
    """When nobody has been in the aircraft's way for ``settle_s`` (bool per sample), and how
    far it is from where its schedule has it then: the larger of the cross-track and the
    along-track offset from its reference at ``t - delay``, m (module notes)."""
    step = float(t[1] - t[0])
    n = len(t)
    sched, vel, _ = ref.sample(t - delay)
    gap = np.linalg.norm(others - sched[None], axis=2).min(axis=0) if len(others) else \
        np.full(n, np.inf)
    hit = np.concatenate([[0], np.cumsum(gap < args.way_m)])
    idx = np.arange(n)
    ahead = np.minimum(idx + round(args.look_s / step) + 1, n)
    in_way = np.concatenate([[0], np.cumsum(hit[ahead] - hit[idx] > 0)])
    free = in_way[idx + 1] - in_way[np.maximum(idx - round(args.settle_s / step), 0)] == 0
    tangent = vel / np.linalg.norm(vel, axis=1, keepdims=True)
    rel = pos - sched
    along = np.einsum("ij,ij->i", rel, tangent)
    across = np.linalg.norm(rel - along[:, None] * tangent, axis=1)
    return free, np.maximum(across, np.abs(along))


if __name__ == "__main__":
    main()
