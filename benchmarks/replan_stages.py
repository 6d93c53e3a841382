"""Where one replan's time goes: the planner's stages over the benchmark's replan problems.

Usage::

    python benchmarks/replan_stages.py [--repeats N]

Collects the 158 replan problems of ``splinecas bench`` (the initial state of every built-in
scenario and every closed-loop replan), plans each ``N`` times (default 5) and keeps the
fastest, with each planner stage timed by a wrapper (thread time, so other processes on the
machine count less). Prints, per stage, the median over problems, the mean, and the mean over
the 10 problems around the median replan ("near-median": what a typical replan spends).
Stages are nested as the planner calls them (the candidates are inside the seeding).
"""

from __future__ import annotations

import argparse
import collections
import functools
import time

import numpy as np

from splinecas import planner as planner_module
from splinecas.bench.problems import collect_problems, planner_for

STAGES = (("replan_problem", "setup (initial conditions, reference, cost)"),
          ("_seeds", "seeding (candidates, fits, warm start)"),
          ("_best_seed", "seed choice (coarse grid)"),
          ("_solve", "solve (presolve + polish)"),
          ("_choose", "safety check and choice"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    spent: dict[str, float] = collections.defaultdict(float)

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        @functools.wraps(fn)
        def timed(*a, **k):
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                spent[label] += time.thread_time() - t
        setattr(owner, name, timed)

    for name, label in STAGES:
        wrap(planner_module.Planner, name, label)
    wrap(planner_module, "candidate_fit_targets", "  candidates (compiled)")
    problems = collect_problems()
    planners = {}
    for p in problems:
        if p.scenario.name not in planners:
            planners[p.scenario.name] = planner_for(p.scenario)
        p.plan(planners[p.scenario.name])  # warm-up
    per: dict[str, list[float]] = collections.defaultdict(list)
    for p in problems:
        best = None
        for _ in range(args.repeats):
            spent.clear()
            t = time.thread_time()
            p.plan(planners[p.scenario.name])
            total = time.thread_time() - t
            if best is None or total < best[0]:
                best = (total, dict(spent))
        per["total"].append(best[0])
        for label in [lab for _, lab in STAGES] + ["  candidates (compiled)"]:
            per[label].append(best[1].get(label, 0.0))
    total = np.array(per["total"])
    mid = np.argsort(total)[len(total) // 2 - 5: len(total) // 2 + 5]
    print(f"{len(problems)} replan problems, best of {args.repeats}, thread time (ms)")
    print(f"{'stage':46s} {'p50':>7s} {'mean':>7s} {'near-median':>12s}")
    for label in ["total"] + [lab for _, lab in STAGES] + ["  candidates (compiled)"]:
        v = np.array(per[label]) * 1e3
        print(f"{label:46s} {np.median(v):7.3f} {v.mean():7.3f} {v[mid].mean():12.3f}")


if __name__ == "__main__":
    main()
