"""What leaving the candidates out of quiet replans changes, on the bench's replan problems.

Usage::

    python benchmarks/candidates_skipped.py [--thresholds 0.01,0.1] [--repeats 5]

Collects the replan problems of ``splinecas bench`` (the initial state of every built-in
scenario and every closed-loop replan) and plans each with
``PlannerConfig.candidates_above_cost`` set to None (every replan seeded by the candidates, as
the paper does) and to each threshold, in the same process. Per threshold it prints how many
plans are the same bit for bit as with None, how many left the candidates out, the largest
cost increase (absolute: the option's bound is the threshold) and the largest position
difference of the plans that changed, whether any plan lost its safety, and the median and
total replan time (the fastest of ``--repeats`` per problem, thread time) with their ratios to
None.

Timings only: nothing here passes or fails. Results are in ``docs/benchmarks.md`` ("The
candidates only where they can matter").
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from splinecas.bench.problems import collect_problems, planner_for


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--thresholds", default="0.01,0.1",
                    help="comma-separated values of candidates_above_cost (default 0.01,0.1)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    thresholds = [None] + [float(v) for v in args.thresholds.split(",")]
    problems = collect_problems()

    results = {}
    for threshold in thresholds:
        planners = {}
        plans, times, n_left = [], [], 0
        for p in problems:
            name = p.scenario.name
            if name not in planners:
                planners[name] = planner_for(p.scenario, candidates_above_cost=threshold)
            planner = planners[name]
            plan = p.plan(planner)  # (also the warm-up)
            n_left += not plan.candidates
            best = np.inf
            for _ in range(args.repeats):
                t = time.thread_time()
                p.plan(planner)
                best = min(best, time.thread_time() - t)
            plans.append(plan)
            times.append(best * 1e3)
        results[threshold] = (plans, times, n_left)

    base_plans, base_times, _ = results[None]
    print(f"{len(problems)} replan problems of the built-in scenarios; replan time = fastest of "
          f"{args.repeats} (thread time)\n")
    print(f"{'threshold':>10} {'same':>6} {'left out':>9} {'max cost +':>11} "
          f"{'max |dpos| m':>13} {'safety lost':>12} {'p50 ms':>7} {'ratio':>6} "
          f"{'total ms':>9} {'ratio':>6}")
    for threshold in thresholds:
        plans, times, n_left = results[threshold]
        same = sum(np.array_equal(a.free, b.free) and a.cost == b.cost
                   for a, b in zip(plans, base_plans, strict=True))
        changed = [(a, b) for a, b in zip(plans, base_plans, strict=True)
                   if not np.array_equal(a.free, b.free)]
        cost_up = max([a.cost - b.cost for a, b in changed], default=0.0)
        dpos = max([float(np.abs(a.samples.position_m - b.samples.position_m).max())
                    for a, b in changed], default=0.0)
        lost = sum(b.safe and not a.safe for a, b in zip(plans, base_plans, strict=True))
        p50, total = statistics.median(times), sum(times)
        label = "None" if threshold is None else f"{threshold:g}"
        print(f"{label:>10} {same:>6} {n_left:>9} "
              f"{cost_up:>11.3g} {dpos:>13.3g} {lost:>12} {p50:>7.2f} "
              f"{p50 / statistics.median(base_times):>6.2f} {total:>9.0f} "
              f"{total / sum(base_times):>6.2f}")


if __name__ == "__main__":
    main()
