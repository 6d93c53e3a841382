"""Profile one replan on the paper-b initial state: NumPy pieces vs the Numba kernels.

Usage::

    python benchmarks/profile_replan.py [--repeats N] [--profile] [--compile-times]

Times, in the same process and on the same inputs, the NumPy reference and the compiled
kernels of :mod:`splinecas.kernels`:

- ``simulate_candidates``: the 27 candidate manoeuvres (100 RK4 steps of 1 s, envelope law);
- one cost value + gradient on the 500-point grid (the solver's inner call);
- one ``batch_total`` of all the seeds (27 candidates at each of the planner's
  ``seed_scales``, the reference and a previous plan);
- a whole ``Planner.plan``: NumPy as shipped (Levenberg-Marquardt, splinecas.solver); the
  kernels wired in with the NumPy LM running on the compiled cost; the kernels with the
  compiled LM (:func:`splinecas.kernels.levenberg_marquardt_fast`); all three give the same
  plan to rounding. The old SciPy L-BFGS-B planner is timed as well, for reference. Cold: the
  paper-b initial state (no previous plan). Warm: 10 s later along the cold plan, with it as
  the previous plan.

Prints medians and 99th percentiles (with few repeats the p99 is the maximum) and the ratio
NumPy / fast. ``--profile`` adds cProfile listings of the NumPy and the fast replans,
``--compile-times`` the kernels' first-call compile time with an empty and a warm Numba cache
(in subprocesses, with a temporary ``NUMBA_CACHE_DIR``). Needs numba (``splinecas[fast]``).
The OpenBLAS/OpenMP thread settings of the environment are printed and left as they are.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np
import scipy

from splinecas import kernels
from splinecas.aircraft import aerosonde
from splinecas.candidates import candidate_demands, simulate_candidates
from splinecas.cost import CostProblem
from splinecas.flatness import flat_derivatives
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Plan, Planner, PlannerConfig
from splinecas.reference import LineReference
from splinecas.solver import AffineTrajectory

# --------------------------------------------------------------------------------------------
# The kernels wired into the planner (a prototype of the wiring; see the report).

class FastPlanner(Planner):
    """:class:`Planner` with the compiled kernels: candidates, cost, and optionally the solver.

    ``_plan`` and ``_seeds`` mirror :class:`Planner`'s with the NumPy calls replaced (marked
    ``# fast``); keep them in step with planner.py. ``solver``: ``"numpy-lm"`` runs
    solver.levenberg_marquardt on the compiled cost (:class:`kernels.FastCost` stands in for
    the CostProblem), ``"fast-lm"`` the compiled twin :func:`kernels.levenberg_marquardt_fast`.
    """

    def __init__(self, aircraft, config=None, *, solver: str = "fast-lm") -> None:
        super().__init__(aircraft, config)
        kernels.load()
        self.solver = solver

    def _plan(self, x, t0, reference, field_, u, previous):
        start = time.perf_counter()
        cfg, grid = self.config, self.grid
        vel0, acc0 = flat_derivatives(self.aircraft, x, u)
        jerk0 = np.zeros(3)
        if previous is not None and previous.t0_s <= t0 <= previous.t0_s + previous.horizon_s:
            jerk0 = previous.at([t0]).jerk_mps3[0]
        ic = np.stack([vel0, acc0, jerk0])
        p0 = x[:3].copy()
        t_abs = t0 + grid.t_s
        ref_pos, ref_vel, _ = reference.sample(t_abs)
        problem = CostProblem(self.aircraft, cfg.cost, ref_pos[1:], ref_vel[1:],
                              field_.centers_at(t_abs[1:]), field_.radii_m)
        problem = kernels.from_problem(problem)                                # fast

        seeds, names = self._seeds(x, u, p0, ic, t_abs, ref_pos, ref_vel, previous)
        samples = grid.sample(p0, ic, seeds)
        costs = problem.batch_total(samples.position_m[:, 1:], samples.velocity_mps[:, 1:],
                                    samples.acceleration_mps2[:, 1:])
        best = int(np.argmin(costs))

        z_opt, iterations, message, status = self._solve(problem, p0, ic, seeds[best],
                                                         start)
        options = [(z_opt, status, message)] if z_opt is not None else []
        options += [(seeds[i], "seed", f"seed {names[i]}") for i in np.argsort(costs)]
        chosen = self._choose(problem, p0, ic, options)
        z, status, message = chosen[0], chosen[1], chosen[2]
        samples = grid.sample(p0, ic, z)
        terms = problem.terms(samples.position_m[1:], samples.velocity_mps[1:],
                              samples.acceleration_mps2[1:])
        margin, within = self._safety(problem, samples)
        if margin < 0 or not within:
            status = "unsafe"
        return Plan(t0, grid, p0, ic, z, samples, terms.total, terms, names[best], iterations,
                    (time.perf_counter() - start) * 1e3, status, margin, within, message,
                    self.aircraft)

    def _seeds(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous):
        cfg, grid = self.config, self.grid
        every = self._every
        demands, names = candidate_demands(self.aircraft, u)
        n_coarse = grid.n_steps // every
        states, applied = kernels.simulate_candidates_fast(                    # fast
            self.aircraft, x, demands, cfg.candidate_step_s, n_coarse, cfg.envelope)
        vel, acc = flat_derivatives(self.aircraft, states[:, 1:], applied)
        w_v = cfg.fit_velocity_weight_s
        z_cand = grid.fit(p0, ic, states[:, 1:, :3], vel, operator=self._fit_coarse,
                          velocity_weight_s=w_v, every=every, target_acceleration_mps2=acc,
                          acceleration_weight_s2=cfg.fit_acceleration_weight_s2)
        z_ref = grid.fit(p0, ic, ref_pos, ref_vel, operator=self._fit_fine, velocity_weight_s=w_v)
        scaled, scaled_names = [], []
        for scale in cfg.seed_scales:
            scaled.append(z_ref + scale * (z_cand - z_ref))
            scaled_names += (list(names) if scale == 1.0 else [f"{n}@{scale:g}" for n in names])
        z_cand = np.concatenate(scaled)
        names = scaled_names
        extra = [z_ref]
        extra_names = ["reference"]
        if previous is not None:
            shifted = self._shift(previous, t_abs)
            if shifted is not None:
                extra.append(grid.fit(p0, ic, shifted[0], shifted[1], operator=self._fit_fine,
                                      velocity_weight_s=w_v))
                extra_names.append("previous")
        seeds = np.concatenate([z_cand, np.stack(extra)])
        return seeds, [*names, *extra_names]

    def _solve(self, problem, p0, ic, z0, start):
        cfg, grid = self.config, self.grid
        if self.solver == "numpy-lm" or cfg.solver != "levenberg-marquardt":
            return super()._solve(problem, p0, ic, z0, start)   # problem is a FastCost here
        if cfg.max_iterations == 0:
            return None, 0, "solver disabled", "seed"
        deadline = math.inf if cfg.time_budget_s is None else start + cfg.time_budget_s
        traj = AffineTrajectory(p0 + grid.pos_ic[1:] @ ic, grid.vel_ic[1:] @ ic,
                                grid.acc_ic[1:] @ ic, grid.pos_free[1:], grid.vel_free[1:],
                                grid.acc_free[1:])
        res = kernels.levenberg_marquardt_fast(problem, traj, self._h_track, z0,   # fast
                                               max_iterations=cfg.max_iterations,
                                               deadline=deadline)
        if not np.all(np.isfinite(res.z)):
            return None, res.iterations, "solver returned non-finite values", "seed"
        return res.z, res.iterations, res.message, res.status


# --------------------------------------------------------------------------------------------

def paper_b():
    """The paper-b initial state: ownship, reference and the two intruders."""
    state = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
    reference = LineReference((0, 10, 1000), 0.0, 30.0)
    obstacles = ObstacleField.from_obstacles([
        SphereObstacle((2000, 10, 1000), 200, (-18, 0, 0)),
        SphereObstacle((2100, 10, 1000), 200, (15, 0, 0)),
    ])
    return state, reference, obstacles


def timed(fn: Callable[[], object], repeats: int, budget_s: float = 60.0) -> np.ndarray:
    """Wall times (s) of ``repeats`` calls (fewer if ``budget_s`` runs out, at least 3)."""
    fn()  # warm-up (compilation, caches)
    out = []
    t_end = time.perf_counter() + budget_s
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
        if i >= 2 and time.perf_counter() > t_end:
            break
    return np.array(out)


def machine() -> str:
    try:
        import numba
        numba_version = numba.__version__
    except ImportError:
        numba_version = "not installed"
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    threads = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                          "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
               if k in os.environ}
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    return "\n".join([
        f"platform : {platform.platform()}  python {platform.python_version()}",
        f"cpu      : {cpu}; cpu_count {os.cpu_count()}, usable {cores}",
        f"versions : numpy {np.__version__}, scipy {scipy.__version__}, numba {numba_version}",
        f"threads  : {threads or 'no thread variables set'}",
        f"load avg : {', '.join(f'{x:.2f}' for x in load)} (other processes share the cores)",
    ])


def compile_times() -> str:
    code = ("import time; from splinecas import kernels; t = time.perf_counter(); "
            "kernels.load(); print(time.perf_counter() - t)")  # numba import + compile/load
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            runs.append(float(out.stdout.split()[-1]))
    imp = subprocess.run([sys.executable, "-c", "import sys, time; import splinecas; "
                          "t = time.perf_counter(); import splinecas.kernels; "
                          "print(time.perf_counter() - t, 'numba' in sys.modules)"],
                         capture_output=True, text=True, check=True)
    seconds, numba_imported = imp.stdout.split()
    return (f"import splinecas.kernels after splinecas: {float(seconds) * 1e3:.1f} ms "
            f"(numba imported: {numba_imported})\n"
            f"kernels.load() (imports numba), empty cache, compiles all: {runs[0]:.1f} s\n"
            f"kernels.load() (imports numba), warm cache, loads:         {runs[1]:.2f} s")


def profile_text(fn: Callable[[], object], n: int = 5, top: int = 18) -> str:
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(n):
        fn()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=200, help="repeats of the fast pieces")
    ap.add_argument("--plan-repeats", type=int, default=30, help="repeats of whole replans")
    ap.add_argument("--profile", action="store_true", help="print cProfile listings")
    ap.add_argument("--compile-times", action="store_true", help="measure compile times")
    args = ap.parse_args(argv)
    if not kernels.AVAILABLE:
        print("numba is not installed: pip install 'splinecas[fast]'")
        return 1
    print(machine())
    if args.compile_times:
        print(compile_times())
    t = time.perf_counter()
    kernels.load()
    print(f"kernels.load() in this process: {time.perf_counter() - t:.2f} s")

    ac = aerosonde()
    x, reference, field_ = paper_b()
    numpy_planner = Planner(ac)
    lbfgsb_planner = Planner(ac, PlannerConfig(solver="scipy-lbfgsb", max_iterations=100))
    numpy_lm_planner = FastPlanner(ac, solver="numpy-lm")
    fast_planner = FastPlanner(ac, solver="fast-lm")

    # Inputs of the pieces, exactly as _plan builds them (with a previous plan: 29 seeds).
    previous = numpy_planner.plan(x, 0.0, reference, field_)
    grid = numpy_planner.grid
    u = numpy_planner.steady_inputs(x)
    vel0, acc0 = flat_derivatives(ac, x, u)
    ic = np.stack([vel0, acc0, previous.at([0.0]).jerk_mps3[0]])
    p0 = x[:3].copy()
    t_abs = grid.t_s
    ref_pos, ref_vel, _ = reference.sample(t_abs)
    problem = CostProblem(ac, numpy_planner.config.cost, ref_pos[1:], ref_vel[1:],
                          field_.centers_at(t_abs[1:]), field_.radii_m)
    fast_cost = kernels.from_problem(problem)
    seeds, _ = numpy_planner._seeds(x, u, p0, ic, t_abs, ref_pos, ref_vel, previous)
    smp = grid.sample(p0, ic, seeds)
    bp, bv, ba = smp.position_m[:, 1:], smp.velocity_mps[:, 1:], smp.acceleration_mps2[:, 1:]
    best = int(np.argmin(problem.batch_total(bp, bv, ba)))
    sp, sv, sa = (np.ascontiguousarray(a[best]) for a in (bp, bv, ba))
    demands, _ = candidate_demands(ac, u)
    cfg = numpy_planner.config
    n_coarse = grid.n_steps // round(cfg.candidate_step_s / cfg.step_s)

    # Warm replan: 10 s along the cold plan, with it as the previous plan.
    t_warm = 10.0
    fs = previous.flat_state_at([t_warm])
    x_warm = fs.state(previous.at([t_warm]).position_m)[0]
    u_warm = fs.inputs()[0]

    n_fast, n_np = args.repeats, max(5, args.repeats // 10)
    rows: list[tuple[str, np.ndarray, np.ndarray, str]] = []
    rows.append(("simulate_candidates (27 x 100 RK4)",
                 timed(lambda: simulate_candidates(ac, x, demands, cfg.candidate_step_s,
                                                   n_coarse, cfg.envelope), n_np),
                 timed(lambda: kernels.simulate_candidates_fast(
                     ac, x, demands, cfg.candidate_step_s, n_coarse, cfg.envelope), n_fast),
                 ""))
    rows.append(("cost value + gradient (500 points)",
                 timed(lambda: problem.value_and_gradient(sp, sv, sa), n_np * 4),
                 timed(lambda: fast_cost.value_and_gradient(sp, sv, sa), n_fast * 4), ""))
    rows.append((f"batch_total ({len(seeds)} seeds x 500 points)",
                 timed(lambda: problem.batch_total(bp, bv, ba), n_np),
                 timed(lambda: fast_cost.batch_total(bp, bv, ba), n_fast), ""))

    def plan_row(label, planner, state, t0, inputs, prev):
        plans = []

        def run():
            plans.append(planner.plan(state, t0, reference, field_, inputs=inputs,
                                      previous=prev))
        times = timed(run, args.plan_repeats, budget_s=90.0)
        p = plans[-1]
        return times, f"{label}: {p.status}, {p.iterations} it, cost {p.cost:.9g}"

    for name, state, t0, inputs, prev in (("cold", x, 0.0, None, None),
                                          ("warm", x_warm, t_warm, u_warm, previous)):
        t_np, info_np = plan_row("numpy LM", numpy_planner, state, t0, inputs, prev)
        t_nl, info_nl = plan_row("kernels + numpy LM", numpy_lm_planner, state, t0, inputs,
                                 prev)
        t_fl, info_fl = plan_row("kernels + compiled LM", fast_planner, state, t0, inputs,
                                 prev)
        t_lb, info_lb = plan_row("numpy L-BFGS-B (old default)", lbfgsb_planner, state, t0,
                                 inputs, prev)
        rows.append((f"Planner.plan {name}: kernels + numpy LM", t_np, t_nl,
                     f"{info_np}; {info_nl}"))
        rows.append((f"Planner.plan {name}: kernels + compiled LM", t_np, t_fl, info_fl))
        rows.append((f"  vs old L-BFGS-B plan ({name})", t_lb, t_fl, info_lb))

    print()
    head = (f"{'piece':46s} {'numpy p50':>11s} {'p99':>9s} {'fast p50':>10s} {'p99':>9s} "
            f"{'ratio':>7s}")
    print(head)
    print("-" * len(head))
    for label, a, b, _ in rows:
        ma, mb = np.median(a), np.median(b)
        print(f"{label:46s} {fmt(ma):>11s} {fmt(np.percentile(a, 99)):>9s} {fmt(mb):>10s} "
              f"{fmt(np.percentile(b, 99)):>9s} {ma / mb:>6.1f}x")
    print("(times per call; p50 = median; numpy pieces over fewer repeats; "
          "p99 is the maximum when there are fewer than 100 repeats)")
    for label, _, _, note in rows:
        if note:
            print(f"  {label}: {note}")

    if args.profile:
        print("\n=== cProfile: NumPy Planner.plan (cold), by own time ===")
        print(profile_text(lambda: numpy_planner.plan(x, 0.0, reference, field_), n=3))
        print("=== cProfile: kernels + compiled LM Planner.plan (cold), by own time ===")
        print(profile_text(lambda: fast_planner.plan(x, 0.0, reference, field_), n=20))
        print("=== cProfile: kernels + compiled LM Planner.plan (warm), by own time ===")
        print(profile_text(lambda: fast_planner.plan(x_warm, t_warm, reference, field_,
                                                     inputs=u_warm, previous=previous), n=20))
    return 0


def fmt(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "-"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.0f} us"


if __name__ == "__main__":
    sys.exit(main())
