"""Compare the replan time of source trees, alternating fresh processes (for a shared machine).

Usage::

    python benchmarks/replan_ab.py OLD/src NEW/src [--rounds 5] [--per-scenario 4]
                                   [--repeats 3] [--encounters 10]

Each round runs, for every tree in turn, a fresh process with ``PYTHONPATH`` set to it that
(1) plans the bench's replan problems (``splinecas.bench.problems.collect_problems``: every
built-in scenario's initial state and up to ``--per-scenario`` closed-loop replans), each
``--repeats`` times, keeping the fastest (thread time), and (2) evaluates ``--encounters``
default-campaign encounters (``evaluate_index(0, i)``, CPU time per encounter). It prints, per
tree, the medians over rounds of the replan p50 and mean (ms) and of the encounter time (ms),
and the medians over rounds of each tree's ratio to the first tree of the same round. Run
once first so that Numba's caches are warm in every tree (compilation is not excluded).

(Two trees cannot share one process: their kernels' parameter types are two classes of one
name, which sends Numba's dispatcher to its slow path on every call.)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

_CHILD = r"""
import json, sys, time
import numpy as np
from splinecas.bench.problems import collect_problems, planner_for
from splinecas.campaign.evaluate import evaluate_index
per, repeats, n_enc = (int(v) for v in sys.argv[1:4])
problems = collect_problems(per_scenario=per)
planners = {}
for p in problems:
    if p.scenario.name not in planners:
        planners[p.scenario.name] = planner_for(p.scenario)
    p.plan(planners[p.scenario.name])
best = []
for p in problems:
    ts = []
    for _ in range(repeats):
        t = time.thread_time()
        p.plan(planners[p.scenario.name])
        ts.append(time.thread_time() - t)
    best.append(min(ts))
evaluate_index(0, 0)
t = time.process_time()
for i in range(1, n_enc + 1):
    evaluate_index(0, i)
enc = (time.process_time() - t) / max(n_enc, 1)
print(json.dumps({"p50": float(np.median(best)) * 1e3, "mean": float(np.mean(best)) * 1e3,
                  "encounter": enc * 1e3, "problems": len(problems)}))
"""

KEYS = ("p50", "mean", "encounter")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", nargs="+")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--per-scenario", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--encounters", type=int, default=10)
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {s: [] for s in args.src}
    for r in range(args.rounds):
        for src in args.src:
            env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
            out = subprocess.run([sys.executable, "-c", _CHILD, str(args.per_scenario),
                                  str(args.repeats), str(args.encounters)], env=env,
                                 capture_output=True, text=True, check=True)
            runs[src].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1} {src}: {runs[src][-1]}", flush=True)
    first = args.src[0]
    print(f"{'tree':32s} {'replan p50 ms':>14s} {'mean ms':>8s} {'encounter ms':>13s}   "
          f"ratio to the first tree (p50, mean, encounter)")
    for src in args.src:
        med = {k: float(np.median([x[k] for x in runs[src]])) for k in KEYS}
        ratio = {k: float(np.median([x[k] / y[k] for x, y in zip(runs[src], runs[first],
                                                                  strict=True)]))
                 for k in KEYS}
        print(f"{src:32s} {med['p50']:14.3f} {med['mean']:8.3f} {med['encounter']:13.1f}   "
              f"{ratio['p50']:.3f} {ratio['mean']:.3f} {ratio['encounter']:.3f}")


if __name__ == "__main__":
    main()
