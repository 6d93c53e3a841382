"""Record what the closed loop plans, to check that a speed-up leaves the plans unchanged.

Usage::

    python benchmarks/replan_equality.py record OUT.json [--n 50] [--conditions a,b,...]
    python benchmarks/replan_equality.py compare A.json B.json [--rtol 1e-6]

``record`` flies every built-in scenario and ``--n`` campaign encounters (seed 0) of each
condition (``default`` is :class:`splinecas.campaign.encounters.EncounterConfig`'s defaults,
the others :data:`splinecas.campaign.encounters.CONDITIONS` names), equipped, and writes per
run: every replan's time, cost, status, seed and iterations, the traffic's replans, the
smallest separation to each obstacle and the final state, and a digest of every plan made
(the ownship's and the traffic's, in order: its free coefficients, grid samples, cost, seed,
status, iterations, margin, limits and held sides, bit for bit). ``compare`` reads two such
files (e.g. recorded with ``PYTHONPATH`` pointing at two trees) and prints the largest relative
differences and how many plans are the same bit for bit; it exits 1 if any difference exceeds
``--rtol`` or a status, seed or replan count differs (plans that differ only in their last bits
are reported, not failed).
It also prints the total CPU time each recording took (a rough speed ratio, not a timing).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time

import numpy as np

_DIGESTS: list[str] = []


def _digest_plans() -> None:
    """Record a digest of every plan :meth:`splinecas.planner.Planner._plan` returns."""
    from splinecas import planner

    real = planner.Planner._plan

    def recorded(self, *args, **kwargs):
        plan = real(self, *args, **kwargs)
        h = hashlib.sha1(np.ascontiguousarray(plan.free).tobytes())
        h.update(np.ascontiguousarray(plan.samples.position_m).tobytes())
        h.update(repr((plan.cost, plan.seed, str(plan.status), plan.iterations,
                       plan.min_margin_m, plan.within_limits, sorted(plan.sides.items()),
                       plan.message)).encode())
        _DIGESTS.append(h.hexdigest()[:16])
        return plan

    planner.Planner._plan = recorded


def _record_result(result) -> dict:
    reps = [[r.t_s, r.cost, str(r.status), r.seed, r.iterations, r.reason]
            for r in result.replans]
    traffic = []
    for tr in getattr(result, "traffic", ()) or ():
        traffic.append([[r.t_s, r.cost, str(r.status), r.seed, r.iterations]
                        for r in tr.replans])
    seps = []
    pos = np.asarray(result.position_m)
    obs = getattr(result, "obstacle_positions_m", None)
    if obs is not None:
        for k in range(obs.shape[0]):
            d = np.linalg.norm(pos - obs[k], axis=1)
            d = d[np.isfinite(d)]
            seps.append(float(d.min()) if d.size else math.nan)
    plans = list(_DIGESTS)
    _DIGESTS.clear()
    return {"replans": reps, "traffic": traffic, "min_sep_m": seps,
            "final_state": np.asarray(result.state)[-1].tolist(), "plans": plans}


def record(out: str, n: int, conditions: list[str]) -> None:
    from splinecas.campaign.encounters import EncounterConfig, campaign_encounter, condition_config
    from splinecas.campaign.evaluate import fly_equipped
    from splinecas.scenario import builtin_scenario_names, load_scenario
    from splinecas.simulation import simulate

    _digest_plans()
    runs = {}
    cpu = time.process_time()
    for name in builtin_scenario_names():
        runs[f"builtin:{name}"] = _record_result(simulate(load_scenario(name),
                                                          keep_plans=False))
    for cond in conditions:
        cfg = EncounterConfig() if cond == "default" else condition_config(cond)
        for i in range(n):
            enc = campaign_encounter(0, i, cfg)
            runs[f"{cond}:{i}"] = _record_result(fly_equipped(enc.scenario))
    cpu = time.process_time() - cpu
    with open(out, "w") as fh:
        json.dump({"cpu_s": cpu, "runs": runs}, fh)
    print(f"{len(runs)} runs recorded in {cpu:.1f} s CPU -> {out}")


def _rel(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-12)


def compare(a_path: str, b_path: str, rtol: float) -> int:
    a, b = (json.load(open(p)) for p in (a_path, b_path))
    ra, rb = a["runs"], b["runs"]
    worst_cost = worst_sep = worst_state = 0.0
    problems = []
    n_rep = 0
    for key in ra:
        x, y = ra[key], rb.get(key)
        if y is None:
            problems.append(f"{key}: missing")
            continue
        pairs = [(x["replans"], y["replans"]), *zip(x["traffic"], y["traffic"], strict=True)]
        for px, py in pairs:
            if len(px) != len(py):
                problems.append(f"{key}: {len(px)} vs {len(py)} replans")
                continue
            for r, s in zip(px, py, strict=True):
                n_rep += 1
                worst_cost = max(worst_cost, _rel(r[1], s[1]), _rel(r[0], s[0]))
                if r[2:5] != s[2:5]:
                    problems.append(f"{key} t={r[0]}: {r[2:5]} vs {s[2:5]}")
        for u, v in zip(x["min_sep_m"], y["min_sep_m"], strict=True):
            worst_sep = max(worst_sep, _rel(u, v))
        for u, v in zip(x["final_state"], y["final_state"], strict=True):
            worst_state = max(worst_state, _rel(u, v))
    print(f"{len(ra)} runs, {n_rep} replans; largest relative difference: cost {worst_cost:.2e}, "
          f"min separation {worst_sep:.2e}, final state {worst_state:.2e}")
    digests = [(x.get("plans"), rb[key].get("plans")) for key, x in ra.items() if key in rb]
    if all(u is not None and v is not None for u, v in digests):
        n_plans = sum(len(u) for u, _ in digests)
        same = sum(p == q for u, v in digests for p, q in zip(u, v, strict=False))
        print(f"plans the same bit for bit: {same} of {n_plans}")
    print(f"CPU of the recordings: {a['cpu_s']:.1f} s vs {b['cpu_s']:.1f} s "
          f"(ratio {b['cpu_s'] / a['cpu_s']:.2f})")
    for p in problems[:20]:
        print("  ", p)
    bad = problems or max(worst_cost, worst_sep, worst_state) > rtol
    print("DIFFERENT" if bad else "SAME (within rtol)")
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out")
    r.add_argument("--n", type=int, default=50)
    r.add_argument("--conditions", default="default,turn6,wind8,adsb")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--rtol", type=float, default=1e-6)
    args = ap.parse_args()
    if args.cmd == "record":
        record(args.out, args.n, args.conditions.split(","))
    else:
        sys.exit(compare(args.a, args.b, args.rtol))


if __name__ == "__main__":
    main()
