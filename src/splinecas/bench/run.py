"""``splinecas bench``: splinecas against CasADi/IPOPT and python-control, and how it scales.

:mod:`splinecas.cli` wires :func:`add_parser` and :func:`run` in::

    from .bench.run import add_parser as add_bench_parser
    add_bench_parser(sub)          # sets func=run

What is measured (see ``docs/benchmarks.md``):

1. **Comparison.** The replan problems of :func:`splinecas.bench.problems.collect_problems`
   (every built-in scenario's initial state and the closed loop's replans) are solved by
   splinecas and by the peers of :mod:`splinecas.bench.peers`. Each problem is planned once
   by splinecas untimed (warm-up; it also gives the seed the peers start from), every new
   CasADi NLP is solved once untimed, then splinecas and the CasADi variants are timed
   ``--repeats`` times, interleaved repeat by repeat so that a change of the machine's load
   affects them alike. python-control is solved once per problem on a subset (its solves
   take tens of seconds). Per method: p50 and p99 over problems of the per-problem median
   wall time, the p50 ratio to splinecas on the same problems, the tracking cost relative to
   splinecas (sum over the problems both solved, and the median per-problem ratio; splinecas
   = 100 %), the smallest predicted clearance to a zone over all problems, the number of
   unsafe trajectories (zone entered by more than 1 cm or a limit exceeded by more than 1e-4
   of its interval) and of failures (the solver reported failure or returned nothing; for
   splinecas a plan with status ``"unsafe"``).
2. **Scaling** (splinecas alone). Replan time against the number of obstacles (1, 4, 16, 64
   static spheres placed around a straight path with a fixed seed, 5 fields each) and
   against the number of grid points (100, 500, 2000: ``step_s`` 1, 0.2, 0.05 with a 100 s
   horizon) on the scenarios' initial problems; each case also with the solver off, which
   splits the time into a fixed part (candidates, seed fits, checks) and a per-iteration part.
3. A machine line (platform, CPUs, Python, NumPy, SciPy, CasADi, python-control versions,
   OpenBLAS threads, load average).

Timing runs with every loaded OpenBLAS on one thread (``--blas-threads``, see
:class:`BlasThreads`) and restores the previous setting afterwards.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..aircraft import aerosonde
from ..obstacles import ObstacleField, SphereObstacle
from ..planner import Planner, PlannerConfig
from ..reference import LineReference
from ..scenario import ScenarioError, builtin_scenario_names, load_scenario
from .peers import (
    CasadiPeer,
    PeerResult,
    PythonControlPeer,
    have_casadi,
    have_python_control,
    splinecas_seed,
)
from .problems import (
    Evaluation,
    ProblemData,
    ReplanProblem,
    closed_loop_problems,
    evaluate,
    initial_problem,
    planner_for,
    problem_data,
)

__all__ = [
    "BenchSettings",
    "BlasThreads",
    "add_parser",
    "building_block",
    "format_report",
    "machine_info",
    "random_obstacles",
    "run",
    "run_benchmark",
    "run_scaling",
    "summarize",
]

OBSTACLE_COUNTS = (1, 4, 16, 64)
BLOCK_COUNTS = (2000,)  # a block of buildings: static 30 m spheres (building_block)
GRID_STEPS_S = (1.0, 0.2, 0.05)  # 100, 500, 2000 grid points over 100 s
SPLINECAS = "splinecas"


# ------------------------------------------------------------------------------------------
# command line

def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``bench`` subcommand to an ``argparse`` subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "bench", help="time splinecas against CasADi/IPOPT and python-control",
        description="Solve the built-in scenarios' replan problems with splinecas, CasADi + "
                    "IPOPT (hard constraints) and python-control's flatsys, print the "
                    "comparison table, then splinecas's scaling with obstacles and grid "
                    "points. Peers need 'pip install splinecas[bench]'.")
    p.add_argument("--quick", action="store_true",
                   help="few problems and one repeat (tests and CI); initial states only")
    p.add_argument("--no-peers", action="store_true", help="time splinecas only")
    p.add_argument("--json", metavar="FILE", default=None,
                   help="also write every measurement to FILE (JSON)")
    p.add_argument("--repeats", type=int, default=None, metavar="N",
                   help="timed solves per problem after the warm-up (default 3; --quick: 1)")
    p.add_argument("--scenario", action="append", default=None, metavar="NAME",
                   help="scenario file or built-in name (repeatable; default: all built-ins)")
    p.add_argument("--per-scenario", type=int, default=None, metavar="N",
                   help="at most N closed-loop replans per scenario (default: all)")
    p.add_argument("--python-control-problems", type=int, default=None, metavar="N",
                   help="problems given to python-control, whose solves take seconds "
                        "(default: the initial problems; --quick: 1)")
    p.add_argument("--casadi-reference-start", action="store_true",
                   help="also run CasADi/IPOPT started from the reference fit instead of "
                        "splinecas's seed (IPOPT capped at 500 iterations)")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling tables")
    p.add_argument("--blas-threads", type=int, default=1, metavar="N",
                   help="OpenBLAS threads while timing (default 1, as a real-time planner "
                        "would run; 0: leave the library default)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``splinecas bench`` with parsed arguments; print the tables; return the status."""
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None)
    repeats = (1 if quick else 3) if repeats is None else int(repeats)
    if repeats < 1:
        print("splinecas: error: --repeats: expected a positive integer", file=sys.stderr)
        return 2
    names = getattr(args, "scenario", None)
    settings = BenchSettings(
        scenarios=tuple(names) if names else builtin_scenario_names(),
        closed_loop=not quick,
        per_scenario=getattr(args, "per_scenario", None),
        repeats=repeats,
        peers=not getattr(args, "no_peers", False),
        python_control_problems=getattr(args, "python_control_problems", None)
        if getattr(args, "python_control_problems", None) is not None else (1 if quick else None),
        casadi_reference_start=bool(getattr(args, "casadi_reference_start", False)),
        scaling=not getattr(args, "no_scaling", False),
        quick=quick,
        blas_threads=int(getattr(args, "blas_threads", 1) or 0),
    )
    progress = _progress_printer(sys.stderr)
    try:
        report = run_benchmark(settings, progress=progress)
    except (ScenarioError, OSError) as exc:
        print(f"splinecas: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(format_report(report))
    path = getattr(args, "json", None)
    if path:
        try:
            Path(path).write_text(json.dumps(_jsonable(report), indent=1) + "\n")
        except OSError as exc:
            print(f"splinecas: error: cannot write {path}: {exc}", file=sys.stderr)
            return 1
    return 0


def _progress_printer(stream: IO[str]) -> Callable[[str], None]:
    try:
        enabled = bool(stream.isatty())
    except (AttributeError, ValueError):
        enabled = False

    def show(message: str) -> None:
        if enabled:
            stream.write(f"\rsplinecas bench: {message[:70]:<70}")
            stream.flush()
            if message == "done":
                stream.write("\n")
    return show


# ------------------------------------------------------------------------------------------
# the benchmark

@dataclass(frozen=True)
class BenchSettings:
    """What to run (see :func:`add_parser` for the meaning of each field)."""

    scenarios: tuple[str, ...]
    closed_loop: bool = True
    per_scenario: int | None = None
    repeats: int = 3
    peers: bool = True
    python_control_problems: int | None = None
    casadi_reference_start: bool = False
    scaling: bool = True
    quick: bool = False
    blas_threads: int = 1


@dataclass
class _Record:
    """One method on one problem."""

    method: str
    problem: str
    times_ms: list[float]
    success: bool
    status: str
    iterations: int
    evaluation: Evaluation | None

    @property
    def median_ms(self) -> float:
        return statistics.median(self.times_ms) if self.times_ms else math.nan


@dataclass
class _Method:
    name: str
    label: str
    records: dict[str, _Record] = field(default_factory=dict)
    build_ms: list[float] = field(default_factory=list)
    note: str = ""


def _percentile(values: Sequence[float], q: float) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(np.percentile(v, q)) if v else math.nan


def run_benchmark(settings: BenchSettings,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Collect the problems, time every method, run the scaling study; return the report.

    splinecas and the CasADi variants are interleaved repeat by repeat on each problem, so that
    a change of the machine's load affects them alike. Each problem is first planned once by
    splinecas untimed (warm-up; it also gives the seed the peers start from) and every new
    CasADi NLP is solved once untimed.
    """
    with BlasThreads(settings.blas_threads) as blas:
        report = _run_benchmark(settings, progress, blas)
        report["machine"]["blas_threads"] = blas.apply()
    return report


def _run_benchmark(settings: BenchSettings, progress: Callable[[str], None] | None,
                   blas: BlasThreads) -> dict[str, Any]:
    say = progress or (lambda message: None)
    started = _dt.datetime.now().astimezone()
    load_before = _load_average()
    problems: list[ReplanProblem] = []
    for name in settings.scenarios:
        say(f"collecting problems: {name}")
        scenario = load_scenario(name)
        problems.append(initial_problem(scenario))
        if settings.closed_loop:
            problems.extend(closed_loop_problems(scenario, limit=settings.per_scenario))

    methods: dict[str, _Method] = {SPLINECAS: _Method(SPLINECAS, "splinecas")}
    notes: list[str] = []
    variants: list[_CasadiVariant] = []
    if settings.peers and have_casadi():
        variants.append(_CasadiVariant("casadi-ipopt", "CasADi/IPOPT, hard zones r", None,
                                       "seed", {}))
        variants.append(_CasadiVariant("casadi-ipopt-buffer", "CasADi/IPOPT, hard zones r "
                                       "+ splinecas's cost buffer", "buffer", "seed", {}))
        if settings.casadi_reference_start:
            variants.append(_CasadiVariant("casadi-ipopt-refstart",
                                           "CasADi/IPOPT, hard zones r, reference-fit start",
                                           None, "reference", {"max_iter": 500}))
    elif settings.peers:
        notes.append("casadi-ipopt: not run (casadi is not installed: "
                     "pip install 'splinecas[bench]')")
    for v in variants:
        methods[v.name] = v.method

    planners: dict[str, Planner] = {}
    datas: dict[str, ProblemData] = {}
    seeds: dict[str, tuple[np.ndarray, str]] = {}
    seed_ms: list[float] = []
    spl = methods[SPLINECAS]
    for i, prob in enumerate(problems):
        say(f"problem {i + 1}/{len(problems)} {prob.name}")
        scen = prob.scenario.name
        if scen not in planners:
            planners[scen] = planner_for(prob.scenario)
        planner = planners[scen]
        plan = prob.plan(planner)  # warm-up, and the seed for the peers
        data = problem_data(prob, planner)
        datas[prob.name] = data
        t = time.perf_counter()
        seeds[prob.name] = splinecas_seed(planner, data, plan)
        seed_ms.append((time.perf_counter() - t) * 1e3)
        jobs = [v.prepare(prob, data, seeds[prob.name]) for v in variants]
        blas.apply()  # CasADi brings its own OpenBLAS with its first solver
        times: list[float] = []
        results: list[list[PeerResult]] = [[] for _ in variants]
        for _ in range(settings.repeats):
            t = time.perf_counter()
            plan = prob.plan(planner)
            times.append((time.perf_counter() - t) * 1e3)
            for job, out in zip(jobs, results, strict=True):
                out.append(job())
        spl.records[prob.name] = _Record(SPLINECAS, prob.name, times, plan.status != "unsafe",
                                         plan.status, plan.iterations,
                                         evaluate(data, plan.samples))
        for v, out in zip(variants, results, strict=True):
            last = out[-1]
            v.function_share.extend(r.function_ms / r.solve_ms for r in out
                                    if r.function_ms is not None and r.solve_ms > 0)
            v.method.records[prob.name] = _Record(v.name, prob.name, [r.solve_ms for r in out],
                                                  last.success, last.status, last.iterations,
                                                  last.evaluation)
    for v in variants:
        v.finish()

    if settings.peers:
        if have_python_control():
            chosen = _python_control_problems(problems, settings.python_control_problems)
            methods["python-control"] = _run_python_control(chosen, datas, seeds, say)
        else:
            notes.append("python-control: not run (control is not installed: "
                         "pip install 'splinecas[bench]')")

    scaling: dict[str, Any] = {}
    if settings.scaling:
        scaling = run_scaling(quick=settings.quick, repeats=settings.repeats,
                              scenarios=settings.scenarios, progress=say)
    say("done")
    statuses: dict[str, int] = {}
    for rec in spl.records.values():
        statuses[rec.status] = statuses.get(rec.status, 0) + 1
    seed_note = (f"splinecas's seed, rebuilt for the peers' warm start, is not in their times "
                 f"(p50 {_percentile(seed_ms, 50):.1f} ms)") if seed_ms and settings.peers else ""
    machine = machine_info()
    machine["load_average_start"] = load_before
    machine["load_average_end"] = _load_average()
    return {
        "date": started.isoformat(timespec="seconds"),
        "machine": machine,
        "settings": settings.__dict__,
        "problems": [{"name": p.name, "scenario": p.scenario.name, "kind": p.kind,
                      "t_s": p.t_s, "reason": p.reason, "obstacles": datas[p.name].n_obstacles}
                     for p in problems],
        "summary": summarize(methods),
        "records": {m.name: [_record_dict(r) for r in m.records.values()]
                    for m in methods.values()},
        "build_ms": {m.name: m.build_ms for m in methods.values() if m.build_ms},
        "splinecas_statuses": statuses,
        "notes": [*notes, *([seed_note] if seed_note else []),
                  *[f"{m.name}: {m.note}" for m in methods.values() if m.note]],
        "scaling": scaling,
    }


class _CasadiVariant:
    """One CasADi/IPOPT row: its solvers (one per grid and obstacle count) and records."""

    def __init__(self, name: str, label: str, buffer: str | None, start: str,
                 options: dict[str, Any]) -> None:
        self.name = name
        self.method = _Method(name, label)
        self.buffer = buffer
        self.start = start
        self.options = options
        self.solvers: dict[tuple, CasadiPeer] = {}
        self.starts_used: dict[str, int] = {}
        self.function_share: list[float] = []  # function_ms / solve_ms of every solve

    def prepare(self, prob: ReplanProblem, data: ProblemData,
                seed: tuple[np.ndarray, str]) -> Callable[[], PeerResult]:
        """Build (or reuse) the NLP for this problem; return the timed solve."""
        cfg = data.config
        key = (prob.scenario.aircraft, cfg.basis, cfg.degree, cfg.control_points, cfg.weights,
               cfg.horizon_s, cfg.step_s, cfg.cost, data.n_obstacles)
        fresh = key not in self.solvers
        if fresh:
            buffer_m = cfg.cost.obstacle_buffer_m if self.buffer == "buffer" else 0.0
            self.solvers[key] = CasadiPeer(prob.scenario.aircraft, data, zone_buffer_m=buffer_m,
                                           ipopt_options=self.options)
            self.method.build_ms.append(self.solvers[key].build_ms)
        solver = self.solvers[key]
        if self.start == "seed":
            z0, seed_name = seed
            kind = ("candidate seed" if seed_name.startswith("bank=") else
                    f"{seed_name.split(':')[0]} seed")
        else:
            z0, kind = data.reference_fit(), "reference fit"
        self.starts_used[kind] = self.starts_used.get(kind, 0) + 1
        params = solver.parameters(data)
        if fresh:
            solver.solve(data, z0, params)  # warm-up
        return lambda: solver.solve(data, z0, params)

    def finish(self) -> None:
        used = ", ".join(f"{k} {v}" for k, v in sorted(self.starts_used.items()))
        share = self.function_share
        self.method.note = (f"started from: {used}; {len(self.solvers)} NLPs built; "
                            f"CasADi function evaluations take p50 "
                            f"{100 * _percentile(share, 50):.0f} % of the solve time "
                            f"(the rest is IPOPT itself)")


class BlasThreads:
    """Hold every loaded BLAS (NumPy's, SciPy's, CasADi's OpenBLAS) at a thread count.

    The planner's matrices are small: with OpenBLAS's default of one thread per CPU a replan
    on a loaded 2-CPU machine was measured 3 to 5 times slower than with one thread.
    ``OPENBLAS_NUM_THREADS`` only acts before NumPy is imported, so the libraries are limited
    at run time with threadpoolctl. Call :meth:`apply` again after a library may have been
    loaded (CasADi loads its own with the first IPOPT solver); use as a context manager to
    restore the previous counts.

    Parameters
    ----------
    threads : int or None
        Threads per library; None or 0 leaves them as they are.
    """

    def __init__(self, threads: int | None) -> None:
        self.threads = int(threads or 0)
        self._limits: list[Any] = []

    def apply(self) -> list[int] | None:
        """Limit the libraries loaded so far; return the BLAS thread counts in force (None if
        no count is set or no BLAS is loaded)."""
        from threadpoolctl import threadpool_info, threadpool_limits

        if not self.threads:
            return None
        self._limits.append(threadpool_limits(limits=self.threads, user_api="blas"))
        counts = [int(lib["num_threads"]) for lib in threadpool_info()
                  if lib.get("user_api") == "blas"]
        return counts or None

    def restore(self) -> None:
        """Give every library its thread count from before the first :meth:`apply`."""
        for limit in reversed(self._limits):
            limit.restore_original_limits()
        self._limits.clear()

    def __enter__(self) -> BlasThreads:
        import scipy.linalg  # noqa: F401  (loads SciPy's OpenBLAS)

        self.apply()
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()


def _load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def _python_control_problems(problems: list[ReplanProblem],
                             limit: int | None) -> list[ReplanProblem]:
    initial = [p for p in problems if p.kind == "initial"]
    rest = [p for p in problems if p.kind != "initial"]
    if limit is None:
        return initial
    return (initial + rest)[:max(limit, 0)]


def _run_python_control(problems: list[ReplanProblem], datas: dict[str, ProblemData],
                        seeds: dict[str, tuple[np.ndarray, str]],
                        say: Callable[[str], None]) -> _Method:
    method = _Method("python-control", "python-control flatsys (SLSQP)")
    skipped = 0
    peers: dict[tuple, PythonControlPeer] = {}
    for i, prob in enumerate(problems):
        say(f"python-control {i + 1}/{len(problems)} {prob.name}")
        data = datas[prob.name]
        cfg = data.config
        key = (prob.scenario.aircraft, cfg.basis, cfg.degree, cfg.horizon_s, cfg.step_s)
        if key not in peers:
            try:
                peers[key] = PythonControlPeer(prob.scenario.aircraft, data)
            except ValueError:
                skipped += 1
                continue
        r = peers[key].solve(data, seeds[prob.name][0])
        method.records[prob.name] = _Record(method.name, prob.name, [r.solve_ms], r.success,
                                            r.status, r.iterations, r.evaluation)
    method.note = ("one solve per problem, no warm-up; SLSQP with finite-difference "
                   "gradients, started from splinecas's seed")
    if skipped:
        method.note += f"; {skipped} problems skipped (basis does not fit)"
    return method


def _record_dict(r: _Record) -> dict[str, Any]:
    e = r.evaluation
    return {"problem": r.problem, "times_ms": r.times_ms, "median_ms": r.median_ms,
            "success": r.success, "status": r.status, "iterations": r.iterations,
            "tracking_cost": None if e is None else e.tracking_cost,
            "total_cost": None if e is None else e.total_cost,
            "clearance_m": None if e is None else e.clearance_m,
            "limit_excess": None if e is None else e.limit_excess,
            "safe": None if e is None else e.safe}


def summarize(methods: dict[str, _Method]) -> list[dict[str, Any]]:
    """One summary row per method (the comparison table)."""
    spl = methods[SPLINECAS].records
    rows = []
    for m in methods.values():
        recs = m.records
        times = [r.median_ms for r in recs.values()]
        common = [k for k in recs if k in spl]
        spl_p50 = _percentile([spl[k].median_ms for k in common], 50)
        both = [k for k in common if recs[k].evaluation is not None
                and spl[k].evaluation is not None
                and math.isfinite(recs[k].evaluation.tracking_cost)]
        own = sum(recs[k].evaluation.tracking_cost for k in both)
        ref = sum(spl[k].evaluation.tracking_cost for k in both)
        per_problem = [recs[k].evaluation.tracking_cost / spl[k].evaluation.tracking_cost
                       for k in both if spl[k].evaluation.tracking_cost > 0]
        clear = [r.evaluation.clearance_m for r in recs.values()
                 if r.evaluation is not None and r.evaluation.clearance_m != math.inf]
        rows.append({
            "method": m.name,
            "label": m.label,
            "problems": len(recs),
            "p50_ms": _percentile(times, 50),
            "p99_ms": _percentile(times, 99),
            "ratio_p50": _percentile(times, 50) / spl_p50 if spl_p50 > 0 else math.nan,
            "tracking_pct": 100.0 * own / ref if ref > 0 else math.nan,
            "tracking_p50_pct": 100.0 * _percentile(per_problem, 50),
            "min_clearance_m": min(clear) if clear else math.nan,
            "unsafe": sum(1 for r in recs.values()
                          if r.evaluation is not None and not r.evaluation.safe),
            "failures": sum(1 for r in recs.values() if not r.success or r.evaluation is None),
            "build_ms_p50": _percentile(m.build_ms, 50) if m.build_ms else None,
        })
    return rows


# ------------------------------------------------------------------------------------------
# scaling

def random_obstacles(count: int, seed: int, *, length_m: float = 3000.0,
                     altitude_m: float = 1000.0) -> list[SphereObstacle]:
    """``count`` static spheres placed around the straight path ``y = 0, z = altitude``.

    Centres uniform in ``x`` over ``[400, length_m]`` m, ``y`` in +-500 m and ``z`` within
    +-200 m of the path; radii uniform in 40..120 m (so the start is outside every zone). The
    first ``k`` obstacles of a seed are the same for every ``count >= k``.
    """
    rng = np.random.default_rng(seed)
    c = np.column_stack([rng.uniform(400.0, length_m, 64), rng.uniform(-500.0, 500.0, 64),
                         altitude_m + rng.uniform(-200.0, 200.0, 64)])
    r = rng.uniform(40.0, 120.0, 64)
    return [SphereObstacle(tuple(c[i]), float(r[i]), id=f"o{i}") for i in range(count)]


def building_block(count: int, seed: int, *, altitude_m: float = 1000.0
                   ) -> list[SphereObstacle]:
    """``count`` static 30 m spheres on a jittered grid under and around a straight path.

    A block of buildings: 50 columns 120 m apart along ``x`` from 400 m and rows 75 m apart
    across ``y`` (centred on the path), centres 150 m below the path, except one in 30 (seeded)
    raised to the path's altitude: at flight level the aircraft meets about
    ``count / 30`` zones of 50 m (radius plus the cost's buffer), below it the rest.
    """
    rng = np.random.default_rng(seed)
    rows = math.ceil(count / 50)
    i, j = np.divmod(np.arange(count), rows)
    x = 400.0 + 120.0 * i + rng.uniform(-20.0, 20.0, count)
    y = 75.0 * (j - (rows - 1) / 2) + rng.uniform(-10.0, 10.0, count)
    z = np.where(rng.uniform(size=count) < 1 / 30, altitude_m, altitude_m - 150.0)
    return [SphereObstacle((float(x[k]), float(y[k]), float(z[k])), 30.0, id=f"b{k}")
            for k in range(count)]


def _median_ms(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall time of ``repeats`` calls, ms, and the last call's result."""
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), out


def run_scaling(*, quick: bool, repeats: int, scenarios: Sequence[str],
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """splinecas's replan time against obstacle count and grid size.

    Each case is also timed with the solver switched off (``max_iterations=0``: candidates,
    seed fits, safety checks), which splits the time into a fixed part and a per-iteration
    part, ``(t - t_fixed) / iterations``. The obstacles reach the planner as an
    :class:`~splinecas.obstacles.ObstacleField` built once per field, as in the closed loop.
    """
    say = progress or (lambda message: None)
    aircraft = aerosonde()
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    state = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    planner = Planner(aircraft, PlannerConfig())
    fixed_planner = Planner(aircraft, PlannerConfig(max_iterations=0))
    fields = 1 if quick else 5
    planner.plan(state, 0.0, ref, random_obstacles(1, 0))  # warm-up
    fixed_planner.plan(state, 0.0, ref, random_obstacles(1, 0))
    obstacle_rows = []
    cases = [(count, "random", random_obstacles) for count in OBSTACLE_COUNTS]
    cases += [(count, "block", building_block) for count in BLOCK_COUNTS]
    for count, kind, make in cases:
        say(f"scaling: {count} obstacles ({kind})")
        medians, fixed, per_it, clear, iters, unsafe = [], [], [], [], [], 0
        for seed in range(fields):
            # stacked once, as the closed loop does (2,000 SphereObstacle objects to arrays
            # is a few ms: not part of a replan)
            obs = ObstacleField.from_obstacles(make(count, seed))
            t_ms, plan = _median_ms(lambda o=obs: planner.plan(state, 0.0, ref, o), repeats)
            t0_ms, _ = _median_ms(lambda o=obs: fixed_planner.plan(state, 0.0, ref, o),
                                  repeats)
            medians.append(t_ms)
            fixed.append(t0_ms)
            if plan.iterations:
                per_it.append((t_ms - t0_ms) / plan.iterations)
            clear.append(plan.min_margin_m)
            iters.append(plan.iterations)
            unsafe += plan.status == "unsafe"
        obstacle_rows.append({"obstacles": count, "kind": kind, "fields": fields,
                              "p50_ms": _percentile(medians, 50), "max_ms": max(medians),
                              "fixed_ms_p50": _percentile(fixed, 50),
                              "iterations_p50": _percentile(iters, 50),
                              "ms_per_iteration": _percentile(per_it, 50),
                              "min_clearance_m": min(clear), "unsafe": unsafe})

    problems = [initial_problem(load_scenario(n)) for n in scenarios]
    if quick:
        problems = problems[:2]
    grid_rows = []
    for step in GRID_STEPS_S:
        medians, fixed, per_it, iters = [], [], [], []
        n_points = 0
        note = ""
        for prob in problems:
            say(f"scaling: step {step:g} s, {prob.name}")
            p = planner_for(prob.scenario, step_s=step, horizon_s=100.0)
            n_points = p.grid.n_steps
            prob.plan(p)  # warm-up (first use of this grid)
            p0 = planner_for(prob.scenario, step_s=step, horizon_s=100.0, max_iterations=0)
            prob.plan(p0)
            t_ms, plan = _median_ms(lambda pl=p, pr=prob: pr.plan(pl), repeats)
            t0_ms, _ = _median_ms(lambda pl=p0, pr=prob: pr.plan(pl), repeats)
            medians.append(t_ms)
            fixed.append(t0_ms)
            iters.append(plan.iterations)
            if plan.iterations:
                per_it.append((t_ms - t0_ms) / plan.iterations)
        grid_rows.append({"grid_points": n_points, "step_s": step, "problems": len(problems),
                          "p50_ms": _percentile(medians, 50), "max_ms": max(medians),
                          "fixed_ms_p50": _percentile(fixed, 50),
                          "iterations_p50": _percentile(iters, 50),
                          "ms_per_iteration": _percentile(per_it, 50), "note": note})
    return {"obstacles": obstacle_rows, "grid": grid_rows}


# ------------------------------------------------------------------------------------------
# output

def machine_info() -> dict[str, Any]:
    """Platform, CPU and library versions."""
    import scipy

    def version(module: str) -> str:
        try:
            mod = __import__(module)
        except ImportError:
            return "not installed"
        return str(getattr(mod, "__version__", "?"))

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"platform": platform.platform(), "cpu": cpu or "unknown",
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": version("casadi"), "control": version("control")}


def _f(value: Any, digits: int = 1, suffix: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return f"{value:.{digits}f}{suffix}"


def format_report(report: dict[str, Any]) -> str:
    """The tables ``splinecas bench`` prints."""
    lines = [f"splinecas bench, {report['date']}", ""]
    rows = report["summary"]
    header = ("method", "problems", "p50 ms", "p99 ms", "p50 vs splinecas",
              "tracking cost", "tracking p50", "min clearance m", "unsafe", "failures")
    table = [header]
    for r in rows:
        table.append((r["method"], str(r["problems"]), _f(r["p50_ms"]), _f(r["p99_ms"]),
                      _f(r["ratio_p50"], 2, "x"), _f(r["tracking_pct"], 1, " %"),
                      _f(r["tracking_p50_pct"], 1, " %"), _f(r["min_clearance_m"], 1),
                      str(r["unsafe"]), str(r["failures"])))
    lines += _table(table)
    lines.append("")
    lines.append("p50 vs splinecas: the method's p50 over splinecas's p50 on the same problems "
                 "(> 1: splinecas is faster). tracking cost: position + speed terms of "
                 "splinecas's cost, summed over the problems both solved, splinecas = 100 %; "
                 "tracking p50: median over problems of the per-problem ratio. min clearance: "
                 "smallest predicted distance to a zone surface over the horizon and all "
                 "problems. unsafe: zone entered (> 1 cm) or a limit exceeded (> 1e-4 of its "
                 "range).")
    for r in rows:
        if r.get("build_ms_p50") is not None:
            lines.append(f"{r['method']}: {r['label']}; NLP build p50 "
                         f"{_f(r['build_ms_p50'], 0)} ms (not in the solve times)")
    for note in report["notes"]:
        lines.append(note)
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(report["splinecas_statuses"].items()))
    lines.append(f"splinecas statuses: {statuses}")
    scaling = report.get("scaling") or {}
    if scaling:
        lines += ["", "splinecas replan time against the number of obstacles "
                      "(random: static spheres of 40-120 m around a straight path; block: a "
                      "block of 30 m buildings, see bench.run.building_block; seed-fixed; fixed "
                      "ms: the same replan with the solver off, ms/iteration: the rest per "
                      "solver iteration):"]
        t = [("obstacles", "kind", "fields", "p50 ms", "max ms", "fixed ms", "iterations p50",
              "ms/iteration", "min clearance m", "unsafe")]
        for r in scaling["obstacles"]:
            t.append((str(r["obstacles"]), r.get("kind", "random"), str(r["fields"]),
                      _f(r["p50_ms"]), _f(r["max_ms"]),
                      _f(r["fixed_ms_p50"]), _f(r["iterations_p50"], 0),
                      _f(r["ms_per_iteration"], 2), _f(r["min_clearance_m"]),
                      str(r["unsafe"])))
        lines += _table(t)
        lines += ["", "splinecas replan time against the number of grid points "
                      "(100 s horizon; scenarios' initial problems):"]
        t = [("grid points", "step s", "problems", "p50 ms", "max ms", "fixed ms",
              "iterations p50", "ms/iteration")]
        for r in scaling["grid"]:
            t.append((str(r["grid_points"]), f"{r['step_s']:g}", str(r["problems"]),
                      _f(r["p50_ms"]), _f(r["max_ms"]), _f(r["fixed_ms_p50"]),
                      _f(r["iterations_p50"], 0), _f(r["ms_per_iteration"], 2)))
        lines += _table(t)
        for r in scaling["grid"]:
            if r.get("note"):
                lines.append(f"{r['grid_points']} grid points: {r['note']}")
    m = report["machine"]
    load = ""
    if m.get("load_average_start") is not None:
        load = (f"; load average {m['load_average_start'][0]:g} at start, "
                f"{m['load_average_end'][0]:g} at end")
    threads = m.get("blas_threads")
    blas = (f"OpenBLAS threads {'/'.join(str(t) for t in threads)}" if threads
            else "OpenBLAS threads not set")
    lines += ["", f"machine: {m['platform']}, {m['cpu']}, {m['cpu_count']} CPUs; python "
                  f"{m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, casadi {m['casadi']}, "
                  f"control {m['control']}; {blas}{load}"]
    return "\n".join(lines)


def _table(rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for j, r in enumerate(rows):
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:],
                                                                         strict=True)]
        out.append("  ".join(cells).rstrip())
        if j == 0:
            out.append("  ".join("-" * w for w in widths))
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else (None if math.isnan(v) else str(v))
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    return value
