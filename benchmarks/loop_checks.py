"""Count the closed loop's plan-check predictions per campaign encounter (work, not time).

Usage::

    python benchmarks/loop_checks.py [--n 100] [--seed 3]

Flies default-campaign encounters ``0 .. n-1`` of ``--seed`` in one process set up as a
campaign worker is (BLAS on one thread if the environment says so, the kernels loaded, the
heap frozen) and prints, per encounter, how many times the obstacle predictions behind the
plan checks ran (:meth:`splinecas.obstacles.ObstacleField.surface_distance_m` and
:meth:`~splinecas.obstacles.ObstacleField.margins_at`, each call one prediction of a whole
field along the rest of a plan), the thread time spent in them (ms) and the CPU time of the
encounter (ms). A count does not move with the machine's load, so two trees (``PYTHONPATH``)
can be compared on it directly; the times only as ratios of alternating runs.
"""

from __future__ import annotations

import argparse
import collections
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()

    from splinecas import kernels

    kernels.load_long_lived("planner", "tracking")
    from splinecas.campaign.evaluate import evaluate_index
    from splinecas.obstacles import ObstacleField

    counts: collections.Counter[str] = collections.Counter()
    spent: collections.Counter[str] = collections.Counter()

    def counted(name: str):
        real = getattr(ObstacleField, name)

        def call(self, *a, **k):
            start = time.thread_time()
            try:
                return real(self, *a, **k)
            finally:
                spent[name] += time.thread_time() - start
                counts[name] += 1
        return call

    for name in ("surface_distance_m", "margins_at"):
        setattr(ObstacleField, name, counted(name))
    evaluate_index(args.seed, 0)  # (untimed: the first encounter of a process warms up)
    counts.clear()
    spent.clear()
    start = time.process_time()
    for i in range(1, args.n + 1):
        evaluate_index(args.seed, i)
    cpu = (time.process_time() - start) / args.n * 1e3
    for name in ("surface_distance_m", "margins_at"):
        print(f"{name}: {counts[name] / args.n:.2f} calls, "
              f"{spent[name] / args.n * 1e3:.3f} ms an encounter")
    print(f"CPU {cpu:.1f} ms an encounter ({args.n} encounters of seed {args.seed})")


if __name__ == "__main__":
    main()
