"""Profile one replan on the paper-b initial state: the compiled pieces and whole replans.

Usage::

    python benchmarks/profile_replan.py [--repeats N] [--profile] [--compile-times] [--oracle]

Times, in one process and on the same inputs:

- ``simulate_candidates``: the 27 candidate manoeuvres (100 RK4 steps of 1 s, envelope law);
- one cost value + gradient on the 500-point grid (the solver's inner call);
- one ``batch_total`` of all the seeds (27 candidates at each of the planner's
  ``seed_scales``, the reference and a previous plan);
- a whole ``Planner.plan``, cold (the paper-b initial state, no previous plan) and warm (10 s
  later along the cold plan, with it as the previous plan), with the Levenberg-Marquardt
  solver and with SciPy's L-BFGS-B (``solver="scipy-lbfgsb"``) for reference.

``--oracle`` also times the simple NumPy versions of the pieces kept in
``tests/reference_impl.py`` (the test suite's oracles, formerly the package's NumPy path) and
prints the ratio. ``--profile`` adds cProfile listings of the replans, ``--compile-times``
the kernels' compile time with an empty and a warm Numba cache (in subprocesses, with a
temporary ``NUMBA_CACHE_DIR``). The OpenBLAS/OpenMP thread settings of the environment are
printed and left as they are.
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
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference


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
            "kernels.load('planner'); kernels.load('tracking'); "
            "print(time.perf_counter() - t)")  # numba import + compile/load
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
    ap.add_argument("--repeats", type=int, default=200, help="repeats of the pieces")
    ap.add_argument("--plan-repeats", type=int, default=30, help="repeats of whole replans")
    ap.add_argument("--profile", action="store_true", help="print cProfile listings")
    ap.add_argument("--compile-times", action="store_true", help="measure compile times")
    ap.add_argument("--oracle", action="store_true",
                    help="also time the NumPy oracles of tests/reference_impl.py")
    args = ap.parse_args(argv)
    print(machine())
    if args.compile_times:
        print(compile_times())
    t = time.perf_counter()
    kernels.load()
    print(f"kernels.load() in this process: {time.perf_counter() - t:.2f} s")

    ac = aerosonde()
    x, reference, field_ = paper_b()
    planner = Planner(ac)
    lbfgsb_planner = Planner(ac, PlannerConfig(solver="scipy-lbfgsb", max_iterations=100))

    # Inputs of the pieces, exactly as the planner builds them (with a previous plan).
    previous = planner.plan(x, 0.0, reference, field_)
    grid, cfg = planner.grid, planner.config
    u = planner.steady_inputs(x)
    setup, seeds, _ = planner.seeds(x, 0.0, reference, field_, inputs=u, previous=previous)
    p0, ic, problem = setup.position0_m, setup.initial, setup.cost
    smp = grid.sample(p0, ic, seeds)
    bp, bv, ba = smp.position_m[:, 1:], smp.velocity_mps[:, 1:], smp.acceleration_mps2[:, 1:]
    best = int(np.argmin(problem.batch_total(bp, bv, ba)))
    sp, sv, sa = (np.ascontiguousarray(a[best]) for a in (bp, bv, ba))
    demands, _ = candidate_demands(ac, u)
    n_coarse = grid.n_steps // round(cfg.candidate_step_s / cfg.step_s)

    # Warm replan: 10 s along the cold plan, with it as the previous plan.
    t_warm = 10.0
    fs = previous.flat_state_at([t_warm])
    x_warm = fs.state(previous.at([t_warm]).position_m)[0]
    u_warm = fs.inputs()[0]

    n = args.repeats
    oracle = None
    if args.oracle:
        sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
        import reference_impl as oracle
    pieces = [
        ("simulate_candidates (27 x 100 RK4)",
         lambda: simulate_candidates(ac, x, demands, cfg.candidate_step_s, n_coarse,
                                     cfg.envelope),
         None if oracle is None else lambda: oracle.simulate_candidates(
             ac, x, demands, cfg.candidate_step_s, n_coarse, cfg.envelope)),
        ("cost value + gradient (500 points)", lambda: problem.value_and_gradient(sp, sv, sa),
         None if oracle is None else lambda: ref_cost.value_and_gradient(sp, sv, sa)),
        (f"batch_total ({len(seeds)} seeds x 500 points)",
         lambda: problem.batch_total(bp, bv, ba),
         None if oracle is None else lambda: ref_cost.batch_total(bp, bv, ba)),
    ]
    ref_cost = None if oracle is None else oracle.ReferenceCost(problem)
    print()
    head = f"{'piece':46s} {'p50':>10s} {'p99':>10s} {'oracle p50':>11s} {'ratio':>7s}"
    print(head)
    print("-" * len(head))
    for label, fn, ref in pieces:
        times = timed(fn, n)
        line = f"{label:46s} {fmt(np.median(times)):>10s} {fmt(np.percentile(times, 99)):>10s}"
        if ref is not None:
            ref_times = timed(ref, max(5, n // 10))
            line += (f" {fmt(np.median(ref_times)):>11s} "
                     f"{np.median(ref_times) / np.median(times):>6.1f}x")
        print(line)
    for name, state, t0, inputs, prev in (("cold", x, 0.0, None, None),
                                          ("warm", x_warm, t_warm, u_warm, previous)):
        for label, pl in (("Levenberg-Marquardt", planner), ("L-BFGS-B", lbfgsb_planner)):
            plans = []
            times = timed(lambda pl=pl, state=state, t0=t0, inputs=inputs, prev=prev, out=plans:
                          out.append(pl.plan(state, t0, reference, field_, inputs=inputs,
                                             previous=prev)), args.plan_repeats, 90.0)
            p = plans[-1]
            print(f"{'Planner.plan ' + name + ', ' + label:46s} {fmt(np.median(times)):>10s} "
                  f"{fmt(np.percentile(times, 99)):>10s}   {p.status}, {p.iterations} it, "
                  f"cost {p.cost:.9g}")
    print("(times per call; p50 = median; p99 is the maximum below 100 repeats)")

    if args.profile:
        print("\n=== cProfile: Planner.plan (cold), by own time ===")
        print(profile_text(lambda: planner.plan(x, 0.0, reference, field_), n=20))
        print("=== cProfile: Planner.plan (warm), by own time ===")
        print(profile_text(lambda: planner.plan(x_warm, t_warm, reference, field_,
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
