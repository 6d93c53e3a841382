"""How well ``PlannerConfig.time_budget_s`` bounds a replan's wall time.

Usage::

    python benchmarks/time_budget.py [--obstacles 1009] [--rounds 5] [--seed 0]

Two replans are timed with each budget (none, 100, 30 and 10 ms): a crowded sky with no safe
plan (``--obstacles`` moving spheres of 60 m scattered ahead of the aircraft, the search for
a safe seed and the finer-basis fallback both run without a budget) and paper-b's first
replan (two intruders, a safe plan). It prints the median and the largest wall time of
``--rounds`` replans each (after one untimed replan), the ratio of the median to the
unbounded one's in the same process, the plan's status and what the budget left out (from
``Plan.message``). The candidates, the seed choice, the side shaping and the safety check of
the solution and the best seed always run, so a budget below their cost is exceeded by it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from splinecas import LineReference, Planner, PlannerConfig, SphereObstacle, aerosonde
from splinecas.planner import PlanStatus

sys.path.insert(0, str(Path(__file__).resolve().parent))
from profile_replan import paper_b  # (the bench's own paper-b replan)

BUDGETS_S = (None, 0.1, 0.03, 0.01)


def crowded(n: int, seed: int) -> tuple[np.ndarray, LineReference, list[SphereObstacle]]:
    """A state, a reference and ``n`` moving 60 m spheres scattered ahead (seeded)."""
    rng = np.random.default_rng(seed)
    low, high = [-300.0, -300.0, 900.0], [3000.0, 300.0, 1100.0]
    obstacles = []
    for i in range(n):
        centre = rng.uniform(low, high)
        while np.linalg.norm(centre - [0.0, 0.0, 1000.0]) < 80.0:  # (not inside at the start)
            centre = rng.uniform(low, high)
        velocity = rng.uniform(-20.0, 20.0, 3) * [1.0, 1.0, 0.0]
        obstacles.append(SphereObstacle(tuple(centre), 60.0, velocity_mps=tuple(velocity),
                                        id=f"m{i}"))
    state = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    return state, LineReference((0.0, 0.0, 1000.0), 0.0, 30.0), obstacles


def left_out(plan) -> str:
    """What the budget cut short or left out, from a plan's stages and message."""
    parts = []
    if any(stage.status == PlanStatus.TIME_LIMIT for stage in plan.stages):
        parts.append("solver stopped")
    if "not every seed checked" in plan.message:
        parts.append("seed search")
    if "the finer basis not tried" in plan.message:
        parts.append("finer basis")
    return ", ".join(parts) or "-"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--obstacles", type=int, default=1009, help="moving spheres (default 1009)")
    p.add_argument("--rounds", type=int, default=5, help="timed replans per cell (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the crowded sky (default 0)")
    args = p.parse_args()
    cases = {f"{args.obstacles} moving, no safe plan": crowded(args.obstacles, args.seed),
             "paper-b, first replan": paper_b()}
    print(f"{'case':32} {'budget':>8} {'median ms':>10} {'max ms':>9} {'x unbounded':>12}  "
          f"status    left out")
    for name, (state, reference, obstacles) in cases.items():
        unbounded = None
        for budget in BUDGETS_S:
            planner = Planner(aerosonde(), PlannerConfig(time_budget_s=budget))
            plan = planner.plan(state, 0.0, reference, obstacles, allow_inside=True)
            times = []
            for _ in range(args.rounds):
                start = time.perf_counter()
                plan = planner.plan(state, 0.0, reference, obstacles, allow_inside=True)
                times.append((time.perf_counter() - start) * 1e3)
            median = statistics.median(times)
            unbounded = median if budget is None else unbounded
            shown = "none" if budget is None else f"{budget * 1e3:g} ms"
            print(f"{name:32} {shown:>8} {median:10.1f} {max(times):9.1f} "
                  f"{median / unbounded:12.2f}  {plan.status!s:9} {left_out(plan)}")


if __name__ == "__main__":
    main()
