"""The wrong-way jog and the replans of every built-in scenario (``docs/rules.md``).

Usage::

    .venv/bin/python benchmarks/rules_jog.py [--rules] [--variant after|overlap|main|weight=W]
        [--only NAME ...]

Per built-in: the ownship's largest wrong-way excursion before an avoidance
(:func:`splinecas.rules.manoeuvre.wrong_way_excursion_m`), the minimum clearance, the replans
that fell back to a seed or stopped at their iteration budget, and the replans' p99 time (ms,
wall clock: meaningful only as a ratio on a loaded machine). ``--rules`` flies each with
``rules: {right_of_way: true}``. ``--variant overlap`` flies the code before the held sides
were resolved one pass at a time (every held side charged up to its own closest approach);
``main`` that and no side kept between replans (``seed_side_hysteresis=None``: the code
before both changes); ``weight=W`` sets ``CostConfig.side_weight``.

``--campaign CONDITION --n N [--family head-on] [--seed 10]`` flies the first ``N``
encounters of a campaign condition instead (``--family`` keeps only that intruder family,
for the one-intruder conditions) and prints the median, 90th percentile and maximum of the
ownship's jog over them, with the encounters of the largest, and the smallest clearance
(``min_clearance_m``: negative inside a zone); ``--rules`` adds
``rules: {right_of_way: true}``; ``--json PATH`` writes each encounter's jog and clearance;
``--start I`` starts at encounter ``I``; ``--planner FIELD=VALUE ...`` overrides
:class:`splinecas.planner.PlannerConfig` number fields (``None`` for none).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from splinecas import planner as planner_module
from splinecas.metrics import compute_metrics
from splinecas.rules.manoeuvre import lateral_offset_m, wrong_way_excursion_m
from splinecas.scenario import builtin_scenario_names, load_scenario
from splinecas.simulation import planner_config_for, simulate


def campaign(args) -> None:
    """The jog over a campaign condition's encounters (module notes)."""
    from splinecas.campaign.encounters import (
        condition_config,
        encounter_rng,
        generate_encounter,
    )
    from splinecas.campaign.evaluate import fly_equipped

    cfg = condition_config(args.campaign)
    if args.family:
        cfg = replace(cfg, family_weights={args.family.replace("-", "_"): 1.0})
    jogs, clearances = [], []
    for i in range(args.start, args.start + args.n):
        sc = generate_encounter(encounter_rng(args.seed, i), i, cfg).scenario
        if args.rules:
            sc = replace(sc, right_of_way=True)
        r = fly_equipped(sc, args.overrides)
        jogs.append((wrong_way_excursion_m(lateral_offset_m(sc.reference, r.t_s,
                                                            r.position_m)), i))
        clear = compute_metrics(r)["min_clearance_m"]
        clearances.append(np.inf if clear is None else clear)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"condition": args.campaign, "family": args.family, "seed": args.seed,
                       "rules": args.rules,
                       "rows": [{"i": i, "jog_m": float(v), "clearance_m": float(cl)}
                                for (v, i), cl in zip(jogs, clearances, strict=True)]}, f)
    j = np.array([x[0] for x in jogs])
    c = np.array(clearances)
    worst = sorted(jogs, reverse=True)[:5]
    print(f"{args.campaign}{' family ' + args.family if args.family else ''}, rules "
          f"{'on' if args.rules else 'off'}, encounters {args.start}..{args.start + args.n - 1}, "
          f"seed {args.seed}: "
          f"jog median {np.median(j):.1f} m, p90 {np.percentile(j, 90):.1f} m, max "
          f"{j.max():.1f} m; over 3 m: {int(np.sum(j >= 3.0))}; largest "
          f"{[(i, round(float(v), 1)) for v, i in worst]}; smallest clearance "
          f"{c.min():.1f} m, {int(np.sum(c < 0.0))} inside a zone")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rules", action="store_true")
    ap.add_argument("--variant", default="after")
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--campaign")
    ap.add_argument("--family")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--json")
    ap.add_argument("--planner", nargs="*", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    args.overrides = {k: None if v == "None" else float(v)
                      for k, v in (a.split("=", 1) for a in args.planner)}
    if args.campaign:
        campaign(args)
        return
    if args.variant in ("overlap", "main"):
        planner_module._one_side_at_a_time = lambda *a: None
    print(f"variant {args.variant}, rules {'on' if args.rules else 'off'}")
    print(f"{'scenario':18s} {'jog m':>6s} {'clear m':>7s} {'seed':>4s} {'itlim':>5s} "
          f"{'p50 ms':>6s} {'p99 ms':>6s}")
    for name in args.only or builtin_scenario_names():
        sc = load_scenario(name)
        if args.rules:
            sc = replace(sc, right_of_way=True)
        cfg = planner_config_for(sc)
        if args.variant == "main":
            cfg = replace(cfg, seed_side_hysteresis=None)
        if args.variant.startswith("weight="):
            cfg = replace(cfg, cost=replace(cfg.cost, side_weight=float(args.variant[7:])))
        r = simulate(sc, planner_config=cfg, keep_plans=False)
        m = compute_metrics(r)
        jog = wrong_way_excursion_m(lateral_offset_m(sc.reference, r.t_s, r.position_m))
        st = m["replans"]["statuses"]
        solve = np.array([x.solve_ms for x in r.replans])
        print(f"{name:18s} {jog:6.1f} {m['min_clearance_m'] or float('nan'):7.1f} "
              f"{m['replans']['fallbacks']:4d} {st.get('iteration-limit', 0):5d} "
              f"{np.percentile(solve, 50):6.1f} {np.percentile(solve, 99):6.1f}", flush=True)


if __name__ == "__main__":
    main()
