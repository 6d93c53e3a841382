"""Compare the replan time of source trees, alternating fresh processes (for a shared machine).

Usage::

    python benchmarks/replan_ab.py OLD/src NEW/src [--rounds 5] [--per-scenario 4]
                                   [--repeats 3] [--encounters 10] [--scenario NAME]

Each round runs, for every tree in turn, a fresh process with ``PYTHONPATH`` set to it that
(1) plans the bench's replan problems (``splinecas.bench.problems.collect_problems``: every
built-in scenario's initial state and up to ``--per-scenario`` closed-loop replans), each
``--repeats`` times, keeping the fastest (thread time), and (2) evaluates ``--encounters``
default-campaign encounters (``evaluate_index(0, i)``, CPU time per encounter). It prints, per
tree, the medians over rounds of the replan p50 and mean (ms) and of the encounter time (ms),
and the medians over rounds of each tree's ratio to the first tree of the same round. Run
once first so that Numba's caches are warm in every tree (compilation is not excluded).

With ``--scenario NAME`` (e.g. ``paper-b``) each child instead flies that scenario's closed
loop ``--repeats`` times and reports the replans' ``solve_ms`` p50 and p99 as ``splinecas run``
writes them to ``metrics.json``, of its first run (a fresh process, as ``splinecas run`` flies
it: ``first``) and the medians over the repeats after it, the CPU time of one run,
and the p50 and p99 of the same replans planned again, each the fastest of 5 in thread time
(steadier than wall times when other work shares the cores).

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

_SCENARIO_CHILD = r"""
import json, sys, time
import numpy as np
from splinecas.metrics import compute_metrics
from splinecas.cli import simulate  # as `splinecas run` does (BLAS on one thread)
from splinecas.scenario import load_scenario
name, repeats = sys.argv[1], int(sys.argv[2])
sc = load_scenario(name)
first = compute_metrics(simulate(sc))["replans"]  # (what `splinecas run` writes: a fresh process)
p50, p99 = [], []
t = time.process_time()
for _ in range(repeats):
    rep = compute_metrics(simulate(sc))["replans"]
    p50.append(rep["solve_ms_p50"])
    p99.append(rep["solve_ms_p99"])
cpu = (time.process_time() - t) / repeats
# the same replans again, each the fastest of 5 in thread time (steadier on a busy machine)
from splinecas import planner as planner_module
calls = []
plan = planner_module.Planner.plan
def record(self, *a, **k):
    calls.append((self, a, k))
    return plan(self, *a, **k)
planner_module.Planner.plan = record
simulate(sc)
planner_module.Planner.plan = plan
best = []
for pl, a, k in calls:
    ts = []
    for _ in range(5):
        t = time.thread_time()
        pl.plan(*a, **k)
        ts.append(time.thread_time() - t)
    best.append(min(ts) * 1e3)
print(json.dumps({"first_p50": first["solve_ms_p50"], "first_p99": first["solve_ms_p99"],
                  "p50": float(np.median(p50)), "p99": float(np.median(p99)),
                  "cpu_ms": cpu * 1e3, "best_p50": float(np.median(best)),
                  "best_p99": float(np.percentile(best, 99))}))
"""

KEYS = ("p50", "mean", "encounter")
SCENARIO_KEYS = ("first_p50", "first_p99", "p50", "p99", "cpu_ms", "best_p50", "best_p99")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", nargs="+")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--per-scenario", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--encounters", type=int, default=10)
    ap.add_argument("--scenario", default=None,
                    help="time this scenario's closed-loop replans instead (metrics.json's)")
    args = ap.parse_args()
    keys = KEYS if args.scenario is None else SCENARIO_KEYS
    runs: dict[str, list[dict]] = {s: [] for s in args.src}
    for r in range(args.rounds):
        for src in args.src:
            env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
            child = ([_CHILD, str(args.per_scenario), str(args.repeats), str(args.encounters)]
                     if args.scenario is None else
                     [_SCENARIO_CHILD, args.scenario, str(args.repeats)])
            out = subprocess.run([sys.executable, "-c", *child], env=env,
                                 capture_output=True, text=True, check=True)
            runs[src].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1} {src}: {runs[src][-1]}", flush=True)
    first = args.src[0]
    labels = (("replan p50 ms", "mean ms", "encounter ms") if args.scenario is None else
              ("first p50", "first p99", "solve_ms p50", "solve_ms p99", "run CPU ms",
               "best-of-5 p50", "p99"))
    print(f"{'tree':32s} " + " ".join(f"{lab:>13s}" for lab in labels)
          + f"   ratio to the first tree ({', '.join(keys)})")
    for src in args.src:
        med = {k: float(np.median([x[k] for x in runs[src]])) for k in keys}
        ratio = {k: float(np.median([x[k] / y[k] for x, y in zip(runs[src], runs[first],
                                                                  strict=True)]))
                 for k in keys}
        print(f"{src:32s} " + " ".join(f"{med[k]:13.3f}" for k in keys) + "   "
              + " ".join(f"{ratio[k]:.3f}" for k in keys))
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
