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
  previous plan fitted on the new grid) against the plan that replan made; the fit's largest
  distance from the previous plan over their overlap; the largest limit excess (as a fraction
  of the limit's range) and whether it lies on the overlap or on the new tail (the last
  seconds, which the previous plan did not cover and the fit flies straight); the smallest
  clearance of the warm start over the overlap, of the previous plan over the same times,
  and of the warm start over the tail (m outside the nearest zone).

Timings only: nothing here passes or fails. Results and what they say are in
``docs/benchmarks.md`` ("What the remaining speed goals would need").
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from importlib import resources

import numpy as np

import splinecas
from splinecas import planner as planner_module
from splinecas.candidates import candidate_demands, simulate_candidates
from splinecas.flatness import flat_state
from splinecas.simulation import simulate


def _median_s(fn, repeats: int) -> float:
    fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def _limit_excess(aircraft, velocity_mps, acceleration_mps2) -> np.ndarray:
    """Per sample, the largest excess over a limit as a fraction of that limit's range."""
    state = flat_state(aircraft, velocity_mps, acceleration_mps2)
    out = np.zeros(len(velocity_mps))
    for name, value in (("speed_mps", state.speed_mps), ("flight_path_rad",
                                                         state.flight_path_rad),
                        ("bank_rad", state.bank_rad), ("load_factor", state.load_factor),
                        ("thrust_n", state.thrust_n)):
        low, high = getattr(aircraft.limits, name)
        out = np.maximum(out, np.maximum(low - value, value - high) / (high - low))
    return np.maximum(out, 0.0)


def _clearance(field_, t_s, position_m) -> np.ndarray:
    """Per sample, the distance outside the nearest zone, m."""
    centers = field_.centers_at(t_s)
    radii = np.asarray(field_.radii_m, dtype=float).reshape(len(field_), -1)[:, :1]
    return (np.linalg.norm(position_m[None] - centers, axis=2) - radii).min(axis=0)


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
            overlap = int(np.count_nonzero(t_abs <= previous.t0_s + previous.horizon_s + 1e-9))
            was = previous.at(t_abs[:overlap])
            error = np.linalg.norm(s.position_m[:overlap] - was.position_m, axis=1)
            excess = _limit_excess(planner.aircraft, s.velocity_mps, s.acceleration_mps2)
            worst = int(np.argmax(excess))
            gap = _clearance(field_, t_abs, s.position_m)
            gap_was = _clearance(field_, t_abs[:overlap], was.position_m)
            tail = float(gap[overlap:].min()) if overlap < t_abs.size else math.inf
            warm.append((t0, terms, plan.terms, float(error.max()), float(excess[worst]),
                         "tail" if worst >= overlap else "overlap", float(gap[:overlap].min()),
                         float(gap_was.min()), tail))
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
    print("  warm start (full grid) against the plan made:")
    print("       t_s    limits  obstacles     total |  made | fit error m | limit excess, where "
          "| clearance m: overlap, previous plan, tail")
    for t0, terms, made, error, excess, where, gap, gap_was, tail in warm:
        print(f"    {t0:6.0f} {terms.limits:9.3f} {terms.obstacles:10.3f} {terms.total:9.3f} | "
              f"{made.total:5.3f} | {error:11.2f} | {excess:6.3f} {where:>7s}      | "
              f"{gap:7.1f} {gap_was:7.1f} {tail:7.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
