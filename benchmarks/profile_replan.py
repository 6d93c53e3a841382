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
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference

# --------------------------------------------------------------------------------------------
# The kernels wired into the planner (a prototype of the wiring; see the report).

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
    numpy_planner = Planner(ac, PlannerConfig(use_kernels=False))
    lbfgsb_planner = Planner(ac, PlannerConfig(solver="scipy-lbfgsb", max_iterations=100,
                                               use_kernels=False))
    fast_planner = Planner(ac, PlannerConfig(use_kernels=True))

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
        t_fl, info_fl = plan_row("compiled kernels", fast_planner, state, t0, inputs, prev)
        t_lb, info_lb = plan_row("numpy L-BFGS-B (old default)", lbfgsb_planner, state, t0,
                                 inputs, prev)
        rows.append((f"Planner.plan {name}: numpy vs compiled", t_np, t_fl,
                     f"{info_np}; {info_fl}"))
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
