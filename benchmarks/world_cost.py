"""What the world costs: wall time of a run in the world as it is against the same encounter in
the world the planner assumes.

``equipped-head-on`` (240 s, replans every 2 s) is flown three ways, alternating, in one
process, after a warm-up:

``old``       the traffic aircraft replaced by a straight intruder at its start state, known
              exactly, calm air (one planner);
``world-1``   the same straight intruder, with the scenario's surveillance and Dryden
              turbulence (one planner: the world's own cost);
``world``     the scenario itself, with turbulence: surveillance, and the traffic aircraft
              flying its own splinecas planner (two planners).

Prints the medians and the ratios against ``old``, and the replan counts (the second
aircraft's planner is most of the difference)::

    python benchmarks/world_cost.py [--turbulence light] [--runs 5] [--cli]

``--cli`` also times what a user waits for: ``splinecas run FILE --out DIR --no-plots`` in a
fresh process per run (start-up, loading, the simulation, metrics and CSV files), the three
worlds written as scenario files.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from splinecas.scenario import load_scenario, parse_scenario, scenario_to_dict
from splinecas.simulation import simulate


def _worlds(turbulence: str) -> dict:
    new = scenario_to_dict(load_scenario("equipped-head-on"))
    new["wind"] = {"velocity_mps": [0, 0, 0], "turbulence": turbulence, "seed": 3}
    tr = new["traffic"][0]
    intruder = {"id": tr["id"], "center_m": tr["start"]["position_m"],
                "speed_mps": tr["start"]["speed_mps"],
                "heading_deg": tr["start"]["heading_deg"], "radius_m": tr["radius_m"]}
    old = copy.deepcopy(new)
    for key in ("surveillance", "wind", "traffic"):
        old.pop(key, None)
    old["obstacles"] = [intruder]
    one = copy.deepcopy(new)
    one.pop("traffic")
    one["obstacles"] = [intruder]
    return {"old": parse_scenario(old, "old"), "world-1": parse_scenario(one, "world-1"),
            "world": parse_scenario(new, "world")}


def _report(title: str, times: dict[str, list[float]], replans: dict[str, int] | None) -> None:
    base = statistics.median(times["old"])
    print(title)
    for name, values in times.items():
        med = statistics.median(values)
        extra = f"  replans {replans[name]:4d}" if replans else ""
        print(f"  {name:8s} {med:6.2f} s  ratio {med / base:4.2f}{extra}  "
              f"runs {[round(v, 2) for v in values]}")


def _cli_times(worlds: dict, runs: int) -> dict[str, list[float]]:
    """Wall time of ``splinecas run FILE --no-plots`` per world, fresh processes, alternating."""
    times: dict[str, list[float]] = {k: [] for k in worlds}
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for name, sc in worlds.items():
            files[name] = Path(tmp) / f"{name}.json"
            files[name].write_text(json.dumps(scenario_to_dict(sc)))
        command = [sys.executable, "-m", "splinecas", "run"]
        for name in worlds:          # warm the compiled-kernel cache once
            subprocess.run([*command, str(files[name]), "--out", f"{tmp}/{name}-warm",
                            "--no-plots"], check=True, capture_output=True)
        for i in range(runs):
            for name in worlds:
                start = time.perf_counter()
                subprocess.run([*command, str(files[name]), "--out", f"{tmp}/{name}-{i}",
                                "--no-plots"], check=True, capture_output=True)
                times[name].append(time.perf_counter() - start)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--turbulence", default="light", choices=("none", "light", "moderate"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--cli", action="store_true",
                    help="also time `splinecas run --no-plots` in fresh processes")
    args = ap.parse_args()
    worlds = _worlds(args.turbulence)
    for sc in worlds.values():          # compile and warm every path once
        simulate(sc, keep_plans=False)
    times: dict[str, list[float]] = {k: [] for k in worlds}
    replans: dict[str, int] = {}
    for _ in range(args.runs):
        for name, sc in worlds.items():
            start = time.perf_counter()
            result = simulate(sc, keep_plans=False)
            times[name].append(time.perf_counter() - start)
            replans[name] = len(result.replans) + sum(len(t.replans) for t in result.traffic)
    _report(f"simulate(): load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
            f"medians of {args.runs} alternating runs, turbulence {args.turbulence}",
            times, replans)
    if args.cli:
        cli = _cli_times(worlds, args.runs)
        _report(f"splinecas run --no-plots (fresh processes): load average "
                f"{os.getloadavg()[0]:.1f}", cli, None)


if __name__ == "__main__":
    main()
