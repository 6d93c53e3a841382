"""Wall time of ``splinecas run paper-b --no-plots``, next to peers measured in the same loop.

Usage::

    python benchmarks/startup.py [--runs N] [--src DIR ...] [--cold] [--scenario NAME]

Each round runs, one after another and in a fresh process each: ``python -c pass``,
``python -c "import numpy"`` and ``python -m splinecas run SCENARIO --no-plots --out TMP``
once for every source tree given with ``--src`` (a folder holding ``splinecas/``, put first
on ``PYTHONPATH``; default: the installed package). The medians over ``--runs`` rounds are
printed with the ratio of each run to ``import numpy`` measured in the same rounds, which
stays comparable when the machine is shared and its speed wanders, and with the CPU time
(user + system) of the process, which waits for no other process. For each run it also
reads the replan times the run wrote to ``metrics.json`` (``solve_ms`` p50 and p99) and
prints their medians.

``--cold`` first copies each source tree without its ``__pycache__`` (where Numba keeps its
compiled kernels) and times one run there: the first run after a fresh install, compilation
included (and prints what it said on stderr, the compile notices).

Timings only: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Wall and CPU seconds (user + system) of one run of ``cmd``, and its stderr."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stderr


def _env(src: str | None) -> dict[str, str]:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
    return env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="rounds (default 5)")
    parser.add_argument("--src", action="append", default=None, metavar="DIR",
                        help="a source tree to time (repeatable; default: the installed one)")
    parser.add_argument("--cold", action="store_true",
                        help="also time one run on a copy without Numba's cache")
    parser.add_argument("--scenario", default="paper-b")
    args = parser.parse_args(argv)
    srcs: list[str | None] = list(args.src) if args.src else [None]
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "out")
        run = [py, "-m", "splinecas", "run", args.scenario, "--no-plots", "--out", out]
        if args.cold:
            for i, src in enumerate(srcs):
                where = Path(src) if src else Path(__import__("splinecas").__file__).parents[1]
                copy = Path(tmp) / f"cold{i}"
                shutil.copytree(where / "splinecas", copy / "splinecas",
                                ignore=shutil.ignore_patterns("__pycache__"))
                wall, cpu, err = _timed(run, _env(str(copy)))
                print(f"cold run ({src or 'installed'}): {wall:.2f} s wall, {cpu:.2f} s CPU")
                for line in err.splitlines():
                    print(f"    stderr: {line}")
        for src in srcs:
            _timed(run, _env(src))  # warm Numba's cache of each tree first
        times: dict[str, list[tuple[float, float]]] = {}
        replans: dict[str, list[tuple[float, float]]] = {}
        peers = {"python -c pass": [py, "-c", "pass"],
                 "python -c 'import numpy'": [py, "-c", "import numpy"]}
        for _ in range(args.runs):
            for name, cmd in peers.items():
                times.setdefault(name, []).append(_timed(cmd, _env(None))[:2])
            for src in srcs:
                name = f"run {args.scenario} ({src or 'installed'})"
                times.setdefault(name, []).append(_timed(run, _env(src))[:2])
                rep = json.loads((Path(out) / "metrics.json").read_text())["replans"]
                replans.setdefault(name, []).append((rep["solve_ms_p50"], rep["solve_ms_p99"]))
    base = statistics.median(w for w, _ in times["python -c 'import numpy'"])
    print(f"medians of {args.runs} rounds (load average {os.getloadavg()[0]:.1f} at the end):")
    for name, values in times.items():
        walls = [w for w, _ in values]
        med = statistics.median(walls)
        print(f"  {name:<44} wall {med:5.2f} s = {med / base:5.1f} x import numpy "
              f"(min {min(walls):.2f}, max {max(walls):.2f}); "
              f"CPU {statistics.median(c for _, c in values):5.2f} s")
    for name, values in replans.items():
        print(f"  {name:<44} replans: solve_ms p50 {statistics.median(a for a, _ in values):.2f},"
              f" p99 {statistics.median(b for _, b in values):.2f} (medians over the runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
