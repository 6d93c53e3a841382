"""Where paper-b's replan time goes, piece by piece: what a faster replan would have to cut.

Usage::

    python benchmarks/replan_floor.py [--repeats N]

Flies paper-b in closed loop once (after a warm-up flight), keeps every solver call the
planner made (the presolve on the coarse grid and the polish on the full grid of each
replan) and every replan's warm start, then, in the same process:

- **iterations**: re-runs each kept solve ``N`` times (default 9; the median) with its own
  budget and with a budget of one iteration, and prints per grid the time of one more
  iteration (``(t_all - t_one) / (iterations - 1)``, median over the solves with at least 4
  iterations) and the share of each replan's solver time spent polishing;
- **candidates**: the 27 candidate manoeuvres of the initial state (``simulate_candidates``,
  100 RK4 steps of 1 s with the envelope law), per call and per candidate step;
- **warm start**: for each warm replan, the warm start's cost terms on the full grid (the
  previous plan fitted on the new grid) against the terms of the plan that replan made, and
  the fit's largest distance from the previous plan over their overlap.

Timings only: nothing here passes or fails. Results and what they say are in
``docs/benchmarks.md`` ("What the remaining speed goals would need").
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from importlib import resources

import numpy as np

import splinecas
from splinecas import planner as planner_module
from splinecas.candidates import candidate_demands, simulate_candidates
from splinecas.simulation import simulate


def _median_s(fn, repeats: int) -> float:
    fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args(argv)

    from splinecas.bench.run import BlasThreads
    BlasThreads(1).apply()  # as `splinecas run` does
    scenario = splinecas.load_scenario(
        str(resources.files("splinecas") / "scenarios" / "paper-b.yaml"))
    simulate(scenario)  # warm-up: compilation, caches

    calls: list[tuple] = []     # (replan, problem, traj, h_track, z0, kwargs)
    warm: list[tuple] = []      # (t0_s, warm-start terms, fit error m)
    replans: list = []
    solve, plan_on = planner_module.levenberg_marquardt, planner_module.Planner._plan_on

    def kept_solve(problem, traj, h_track, z0, **kwargs):
        calls.append((len(replans), problem, traj, h_track, np.array(z0), kwargs))
        return solve(problem, traj, h_track, z0, **kwargs)

    def kept_plan_on(self, x, t0, reference, field_, u, previous, wind, start, **kwargs):
        plan = plan_on(self, x, t0, reference, field_, u, previous, wind, start, **kwargs)
        replans.append((self, (x, t0, reference, field_, u, previous, wind), plan))
        return plan

    planner_module.levenberg_marquardt = kept_solve
    planner_module.Planner._plan_on = kept_plan_on
    try:
        result = simulate(scenario)
    finally:
        planner_module.levenberg_marquardt = solve
        planner_module.Planner._plan_on = plan_on
    n_replans = len(result.replans)
    for planner, (x, t0, reference, field_, u, previous, wind), plan in replans:
        if previous is None:  # (after the flight: the replans' timings are the loop's own)
            continue
        p0, ic, t_abs, _, _, problem = planner.replan_problem(x, t0, reference, field_, u,
                                                              previous, wind)
        z = planner._warm_start(previous, p0, ic, t_abs)
        if z is not None:
            s = planner.grid.sample(p0, ic, z)
            terms = problem.terms(s.position_m[1:], s.velocity_mps[1:],
                                  s.acceleration_mps2[1:])
            was = previous.at(t_abs[t_abs <= previous.t0_s + previous.horizon_s + 1e-9])
            error = np.linalg.norm(s.position_m[:len(was.position_m)] - was.position_m, axis=1)
            warm.append((t0, terms, plan.terms, float(error.max())))
    print(f"paper-b: {n_replans} replans, {sum(r.iterations for r in result.replans)} "
          f"solver iterations; {len(calls)} solver calls kept")

    # --- iterations, per grid
    per_grid: dict[int, list[float]] = {}
    solver_s = np.zeros(n_replans)
    polish_s = np.zeros(n_replans)
    for replan, problem, traj, h_track, z0, kwargs in calls:
        kwargs = {k: v for k, v in kwargs.items() if k != "deadline"}
        it = solve(problem, traj, h_track, z0, **kwargs).iterations
        t_all = _median_s(functools.partial(solve, problem, traj, h_track, z0, **kwargs),
                          args.repeats)
        n_pts = traj.p.shape[0]
        solver_s[replan] += t_all
        if kwargs.get("model_hessian") is not None:
            polish_s[replan] += t_all
        if it >= 4:
            one = dict(kwargs, max_iterations=1)
            t_one = _median_s(functools.partial(solve, problem, traj, h_track, z0, **one),
                              args.repeats)
            per_grid.setdefault(n_pts, []).append((t_all - t_one) / (it - 1))
    for n_pts, per in sorted(per_grid.items()):
        print(f"  one more iteration on {n_pts} grid points: {statistics.median(per) * 1e6:6.1f} "
              f"us (median over {len(per)} solves; {statistics.median(per) / n_pts * 1e9:.0f} "
              f"ns a point)")
    share = polish_s / np.maximum(solver_s, 1e-12)
    ms = np.array([r.solve_ms for r in result.replans])
    order = np.argsort(ms)
    mid = order[len(order) // 2]
    print(f"  polish share of the solver's time: median {np.median(share):.0%} "
          f"(range {share.min():.0%}-{share.max():.0%}); at the median replan "
          f"({ms[mid]:.2f} ms, {result.replans[mid].iterations} iterations): solver "
          f"{solver_s[mid] * 1e3:.2f} ms, of which polish {polish_s[mid] * 1e3:.2f} ms")

    # --- candidates
    aircraft = replans[0][2].aircraft
    x0 = result.state[0]
    demands, _ = candidate_demands(aircraft, result.inputs[0])
    t_cand = _median_s(functools.partial(simulate_candidates, aircraft, x0, demands, 1.0, 100),
                       args.repeats * 20)
    steps = len(demands) * 100
    print(f"  candidates: {t_cand * 1e3:.3f} ms a replan ({len(demands)} x 100 RK4 steps: "
          f"{t_cand / steps * 1e9:.0f} ns a step)")
    floor_ms = (solver_s + t_cand) * 1e3
    print(f"  the solver calls and the candidates alone: median {np.median(floor_ms):.2f} ms a "
          f"replan (the replans' median {np.median(ms):.2f} ms); at the median replan "
          f"{floor_ms[mid]:.2f} ms of its {ms[mid]:.2f} ms")

    # --- warm start
    print("  warm start (full grid) against the plan made:  t_s  limits  obstacles  "
          "total | made: total | fit error (m)")
    for t0, terms, made, error in warm:
        print(f"    {t0:6.0f} {terms.limits:9.3f} {terms.obstacles:9.3f} {terms.total:9.3f} | "
              f"{made.total:7.3f} | {error:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
