"""Compare whole campaigns of source trees, alternating fresh processes (for a shared machine).

Usage::

    python benchmarks/campaign_ab.py OLD/src NEW/src [--rounds 3] [--n 300] [--seed 3]
                                     [--workers 1] [--condition straight] [--plots]

Each round runs, for every tree in turn (the order alternates between rounds), ``python -m
splinecas campaign --n N --seed S --workers W --quiet`` in a fresh process with ``PYTHONPATH``
set to the tree and a fresh output directory, and records its wall time and the CPU time of
the process and its workers (user + system). It prints, per tree, the medians over rounds
and, for every tree after the first, the median of the per-round ratios to the first tree;
and it checks that every tree wrote the same rows in every non-timing column
(:data:`splinecas.campaign.evaluate.TIMING_COLUMNS` aside) as the first. Run each tree once
first so that Numba's caches are warm (compilation is not excluded). Figures are left out
unless ``--plots``.

With ``--worker-loop`` each round instead runs, per tree, one fresh process that sets itself
up as a local worker does (``runner._worker_init``: BLAS on one thread, the kernels loaded),
flies one encounter untimed and then encounters ``0 .. N-1`` of the campaign in a loop, and
reports the CPU time per encounter: the campaign's per-encounter cost without its start, end
and parent process (steadier on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

_ROWS = r"""
import json, sys
from splinecas.campaign.evaluate import TIMING_COLUMNS
from splinecas.campaign.runner import read_rows
rows = [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in read_rows(sys.argv[1])]
print(json.dumps(rows))
"""


def _run(src: str, out: str, args: argparse.Namespace) -> tuple[float, float]:
    """Wall and CPU time (s) of one campaign of the tree ``src`` into ``out``."""
    env = dict(os.environ, PYTHONPATH=src)
    cmd = [sys.executable, "-m", "splinecas", "campaign", "--n", str(args.n), "--seed",
           str(args.seed), "--workers", str(args.workers), "--condition", args.condition,
           "--out", out, "--quiet"]
    if not args.plots:
        cmd.append("--no-plots")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


_WORKER_LOOP = r"""
import json, sys, time
from splinecas.campaign.runner import _worker_init
_worker_init()
from splinecas.campaign.encounters import condition_config
from splinecas.campaign.evaluate import evaluate_index
n, seed, condition = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
cfg = condition_config(condition)
evaluate_index(seed, 10**6, cfg)  # (the planner built, every lazy piece warm)
start = time.process_time()
for i in range(n):
    evaluate_index(seed, i, cfg)
print(json.dumps({"cpu_ms": (time.process_time() - start) / n * 1e3}))
"""


def _worker_loop(src: str, args: argparse.Namespace) -> float:
    """CPU time per encounter (ms) of a worker-like process of the tree ``src``."""
    env = dict(os.environ, PYTHONPATH=src, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", _WORKER_LOOP, str(args.n), str(args.seed),
                           args.condition], env=env, check=True, capture_output=True, text=True)
    return float(json.loads(done.stdout.strip().splitlines()[-1])["cpu_ms"])


def _rows(src: str, out: str) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=src)
    done = subprocess.run([sys.executable, "-c", _ROWS, out], env=env, check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trees", nargs="+", help="source directories (the first is the base)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--n", type=int, default=300)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--condition", default="straight")
    parser.add_argument("--plots", action="store_true", help="draw the campaign figures too")
    parser.add_argument("--worker-loop", action="store_true",
                        help="CPU per encounter of a worker-like loop instead of campaigns")
    args = parser.parse_args(argv)
    if args.worker_loop:
        loops: dict[str, list[float]] = {t: [] for t in args.trees}
        for r in range(args.rounds):
            for tree in (args.trees if r % 2 == 0 else args.trees[::-1]):
                loops[tree].append(_worker_loop(tree, args))
                print(f"round {r + 1} {tree}: {loops[tree][-1]:.2f} ms an encounter "
                      f"(load {os.getloadavg()[0]:.2f})", flush=True)
        for tree in args.trees:
            ratio = statistics.median(a / b for a, b in zip(loops[tree], loops[args.trees[0]],
                                                             strict=True))
            print(f"{tree}: CPU per encounter median {statistics.median(loops[tree]):.2f} ms; "
                  f"ratio to the first tree {ratio:.3f}")
        return 0
    results: dict[str, list[tuple[float, float]]] = {t: [] for t in args.trees}
    same = {t: True for t in args.trees[1:]}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = args.trees if r % 2 == 0 else args.trees[::-1]
            outs = {}
            for k, tree in enumerate(order):
                out = os.path.join(tmp, f"r{r}-{args.trees.index(tree)}-{k}")
                results[tree].append(_run(tree, out, args))
                outs[tree] = out
                wall, cpu = results[tree][-1]
                print(f"round {r + 1} {tree}: wall {wall:.1f} s, CPU {cpu:.1f} s "
                      f"(load {os.getloadavg()[0]:.2f})", flush=True)
            base = _rows(args.trees[0], outs[args.trees[0]])
            for tree in args.trees[1:]:
                same[tree] &= _rows(tree, outs[tree]) == base
    base = results[args.trees[0]]
    for tree in args.trees:
        walls = [w for w, _ in results[tree]]
        cpus = [c for _, c in results[tree]]
        line = (f"{tree}: wall median {statistics.median(walls):.1f} s, "
                f"CPU median {statistics.median(cpus):.1f} s")
        if tree != args.trees[0]:
            wr = statistics.median(a[0] / b[0] for a, b in zip(results[tree], base, strict=True))
            cr = statistics.median(a[1] / b[1] for a, b in zip(results[tree], base, strict=True))
            line += (f"; ratios to the first tree: wall {wr:.3f}, CPU {cr:.3f}; rows "
                     f"{'the same' if same[tree] else 'DIFFERENT'}")
        print(line)
    return 0 if all(same.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
