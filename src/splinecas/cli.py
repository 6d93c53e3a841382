"""The ``splinecas`` command line.

Subcommands (one ``_cmd_<name>`` function each; :func:`build_parser` wires them up; the
user's guide is ``docs/cli.md``):

``splinecas run [SCENARIO] [--out DIR] [--no-plots] [--format png|pdf|svg] [--dpi N]
[--html] [--fail-on-violation]``
    Load a scenario (a YAML/JSON file or a built-in name, default ``paper-b``), fly it in
    closed loop and write ``metrics.json``, ``trajectory.csv``, ``replay.json`` (what
    ``splinecas replay`` needs besides the CSV) and, unless ``--no-plots``, the figures
    ``trajectory``, ``time-histories`` and ``separation-inputs`` in the chosen format into
    ``DIR`` (default ``./out/<scenario name>``); with ``--html`` also the interactive
    ``replay.html``. Print a short summary to stdout. ``DIR`` is checked (and created)
    *before* the simulation: a path that is a file, or a folder that cannot be written, fails
    at once. Before flying, a warning goes to stderr when the scenario looks infeasible from
    the start (:func:`infeasibility_warnings`). While simulating, a one-line percentage is
    shown on stderr *only when stderr is a terminal* and the run has lasted a second (so logs,
    pipes and short runs stay clean). Whatever the planner's kernels print while they compile
    (a one-line notice) goes through to stderr untouched. BLAS uses one thread while
    simulating unless ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` or ``MKL_NUM_THREADS``
    is set.
``splinecas replay OUT_DIR [--out FILE]``
    Write ``OUT_DIR/replay.html`` (or ``FILE``) from a finished run's folder.
``splinecas scenarios``
    List the built-in scenarios, one per line: name and description.

Exit status: 0 on success; 2 for a usage error, a scenario that cannot be loaded (unknown key,
wrong type, missing file, unknown built-in, ...) or an output folder that cannot be used (one
line ``splinecas: error: ...`` on stderr, no traceback); 1 when the outputs cannot be written;
3 with ``--fail-on-violation`` when the aircraft entered a protection zone (the outputs are
written and the summary printed first); 130 when interrupted. :func:`main` returns the status
instead of exiting, as console-script entry points expect.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from . import __version__
from ._checks import out_dir_problem

if TYPE_CHECKING:
    from .scenario import Scenario
    from .simulation import SimulationResult

__all__ = ["DEFAULT_SCENARIO", "EXIT_VIOLATION", "build_parser",
           "format_summary", "infeasibility_warnings", "main", "simulate"]

PROG = "splinecas"
DEFAULT_SCENARIO = "paper-b"
"""Scenario flown by ``splinecas run`` without an argument."""

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_VIOLATION = 3
"""Exit status of ``run --fail-on-violation`` when a protection zone was entered."""

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Environment variables that, when set, leave the BLAS thread count of ``run`` as they say."""



def simulate(scenario: Scenario, *,
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Fly ``scenario`` in closed loop (:func:`splinecas.simulation.simulate`).

    Imported lazily so that ``splinecas scenarios`` does not load the planner; also the seam
    tests replace. BLAS runs on the calling thread meanwhile, unless the environment sets
    its thread count (one of :data:`BLAS_THREAD_VARIABLES`): the run's matrices are small
    (the planner's fits, at most 1500 x 30), and on a busy machine BLAS worker threads spin
    waiting for a core (measured on the shared 2-core machine: 13 % less CPU time per run and
    a third of the replans' p99).
    """
    from .simulation import simulate as _simulate

    if any(os.environ.get(name) for name in BLAS_THREAD_VARIABLES):
        return _simulate(scenario, progress=progress)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _simulate(scenario, progress=progress)


def _error(message: str, stream: IO[str] | None = None) -> None:
    """Print ``splinecas: error: MESSAGE`` as one line."""
    one_line = " ".join(str(message).split())
    print(f"{PROG}: error: {one_line}", file=stream or sys.stderr)


class _Progress:
    """Progress callback printing ``\\r<label> NN% (T s)`` on a terminal, nothing otherwise.

    Nothing is printed before ``delay_s`` seconds have passed (a short run shows no line).
    """

    def __init__(self, label: str, stream: IO[str], delay_s: float = 0.0) -> None:
        self._label = label
        self._delay_s = float(delay_s)
        self._stream = stream
        try:
            self._enabled = bool(stream.isatty())
        except (AttributeError, ValueError):
            self._enabled = False
        self._last = -1
        self._start = time.perf_counter()

    def __call__(self, fraction: float) -> None:
        if not self._enabled:
            return
        percent = int(max(0.0, min(1.0, float(fraction))) * 100.0)
        if percent == self._last:
            return
        elapsed = time.perf_counter() - self._start
        if elapsed < self._delay_s:
            return
        self._last = percent
        self._stream.write(f"\r{self._label} {percent:3d}% ({elapsed:.1f} s)")
        self._stream.flush()

    def close(self) -> None:
        if self._enabled and self._last >= 0:
            self._stream.write("\n")
            self._stream.flush()


def _safe_dir_name(name: str) -> str:
    """A folder name for a scenario's name: its letters and digits of any script, dots and
    dashes, anything else one underscore (an all-CJK name became "scenario" when only ASCII
    was kept, so two such runs shared, and overwrote, one folder)."""
    cleaned = re.sub(r"[^\w.-]+", "_", name).strip("._")
    return cleaned or "scenario"


def _fmt(value: Any, unit: str = "", digits: int = 1) -> str:
    if value is None:
        return "n/a"
    return f"{value:.{digits}f}{unit}"


def format_summary(metrics: dict[str, Any], out_dir: Path, files: Sequence[Path]) -> str:
    """A short human summary of a run's metrics (what ``splinecas run`` prints).

    Parameters
    ----------
    metrics : dict
        The mapping of :func:`splinecas.metrics.compute_metrics`.
    out_dir : Path
        Where the files went.
    files : sequence of Path
        The files written.

    Returns
    -------
    str
        Several lines, no trailing newline.
    """
    lines = [f"{metrics['scenario']}: {_fmt(metrics['duration_s'], ' s')} flown"]
    obstacles = metrics["obstacles"]
    if obstacles:
        lines.append("closest approach to each obstacle (centre distance / zone radius):")
        width = max(len(o["id"]) for o in obstacles)
        for o in obstacles:
            if o["min_distance_m"] is None:
                lines.append(f"  {o['id']:<{width}}  never met (appears after the run), "
                             f"zone {_fmt(o['radius_m'], ' m')}")
                continue
            verdict = "  VIOLATED" if o["violated"] else ""
            lines.append(f"  {o['id']:<{width}}  {_fmt(o['min_distance_m'], ' m')} at "
                         f"t = {_fmt(o['time_of_min_s'], ' s')}, zone "
                         f"{_fmt(o['radius_m'], ' m')}{verdict}")
        lines.append(f"min clearance {_fmt(metrics['min_clearance_m'], ' m')}, "
                     f"violations {metrics['violations']}")
    else:
        lines.append("no obstacles")
    path = metrics["path"]
    lines.append(f"path: max cross-track {_fmt(path['max_cross_track_m'], ' m')}, final "
                 f"cross-track {_fmt(path['final_cross_track_m'], ' m')}, final along-track lag "
                 f"{_fmt(path['final_along_track_lag_m'], ' m')}")
    rep = metrics["replans"]
    line = f"replans: {rep['count']}"
    if rep["count"]:
        line += (f", solve ms p50 {_fmt(rep['solve_ms_p50'], digits=2)}"
                 f" / p99 {_fmt(rep['solve_ms_p99'], digits=2)}"
                 f" / max {_fmt(rep['solve_ms_max'], digits=2)}")
        if rep.get("fallbacks"):
            line += f" ({rep['fallbacks']} fell back to a seed or an unsafe plan)"
    lines.append(line)
    if rep.get("errors"):
        # the loop kept flying the plan it had; say so rather than let the run look normal
        lines.append(f"planner errors: {rep['errors']} replans raised and kept the plan being "
                     f"flown (replans[].error in replay.json)")
    exceeded = metrics["limits"]["exceeded"]
    if exceeded:
        lines.append("limits exceeded: " + "; ".join(
            f"{e['limit']} worst {e['worst']:g} (limits {e['low']:g} .. {e['high']:g})"
            + (f" at t = {e['time_s']:g} s" if e.get("time_s") is not None else "")
            for e in exceeded))
    else:
        lines.append("limits exceeded: none")
    lines.append(f"files written to {out_dir}: " + ", ".join(f.name for f in files))
    return "\n".join(lines)


_ESCAPE_STEP_S = 0.5


def infeasibility_warnings(scenario: Scenario) -> list[str]:
    """Warnings for a scenario that looks impossible to fly clear from the start.

    The check flies 27 idealised escape manoeuvres from the ownship's initial state, the
    extremes of what the aircraft may do (the paper's candidate idea): every combination of a
    turn at the bank limit left, right or none (the bank capped where the load factor limit
    binds, ``n = 1 / cos(phi)``), a climb, level or descent at the flight-path limit, and the
    lowest, initial or highest airspeed, each reached at once and held (circular arcs in
    closed form). Only obstacles known at ``t = 0`` count, moving at their constant velocity
    (what the planner is told then), over ``min(duration_s, horizon_s)``. Taking effect at
    once makes every manoeuvre better than the aircraft can fly, so when *all 27* enter a
    zone, avoidance is very unlikely: the scenario is then reported as infeasible from the
    start. It is a warning, not an error (the run still shows what happens), and it cannot
    prove feasibility: no warning does not mean the encounter can be solved.

    Parameters
    ----------
    scenario : Scenario
        The scenario to check.

    Returns
    -------
    list of str
        One line per warning (empty when the check finds nothing).
    """
    import numpy as np

    known = [ob for ob in scenario.obstacles if ob.appears_s <= 0.0]
    if not known:
        return []
    lim = scenario.aircraft.limits
    x0 = scenario.ownship.state()
    p0, chi0, v0 = x0[:3], float(x0[4]), float(x0[5])
    g = 9.80665
    n_max = float(lim.load_factor[1])
    bank = float(max(abs(lim.bank_rad[0]), abs(lim.bank_rad[1])))
    if n_max > 1.0:
        bank = min(bank, math.acos(1.0 / n_max))
    horizon = min(float(scenario.duration_s), float(scenario.planner.horizon_s))
    t = np.arange(0.0, horizon + 1e-9, _ESCAPE_STEP_S)
    centres = np.stack([np.asarray(ob.center_at(t), dtype=float).reshape(-1, 3)
                        for ob in known])                                    # (K, T, 3)
    radii = np.array([ob.radius_m for ob in known], dtype=float)
    best = (math.inf, "", 0.0)              # (deepest intrusion, id, time) of the best one
    for speed in sorted({float(lim.speed_mps[0]), v0, float(lim.speed_mps[1])}):
        for gamma in (float(lim.flight_path_rad[0]), 0.0, float(lim.flight_path_rad[1])):
            horizontal = speed * math.cos(gamma)
            for side in (-1.0, 0.0, 1.0):
                omega = side * g * math.tan(bank) / speed
                chi = chi0 + omega * t
                if omega == 0.0:
                    dx, dy = horizontal * t * math.cos(chi0), horizontal * t * math.sin(chi0)
                else:
                    r = horizontal / omega
                    dx = r * (np.sin(chi) - math.sin(chi0))
                    dy = -r * (np.cos(chi) - math.cos(chi0))
                path = np.column_stack([p0[0] + dx, p0[1] + dy,
                                        p0[2] + speed * math.sin(gamma) * t])
                inside = radii[:, None] - np.linalg.norm(centres - path[None], axis=2)
                k, i = np.unravel_index(int(np.argmax(inside)), inside.shape)
                depth = float(inside[k, i])
                if depth <= 0.0:
                    return []                    # one manoeuvre stays clear: no warning
                if depth < best[0]:
                    best = (depth, known[k].id, float(t[i]))
    depth, oid, when = best
    return [f"the scenario looks infeasible from the start: none of 27 limit manoeuvres "
            f"(bank {math.degrees(bank):.0f} deg left/right/none, flight path at its limits "
            f"or level, speed {lim.speed_mps[0]:g}/{v0:g}/{lim.speed_mps[1]:g} m/s, taking "
            f"effect at once) keeps out of the zones known at t = 0; the best still enters "
            f"{oid}'s zone by {depth:.0f} m at t = {when:.1f} s"]


def _warn(message: str) -> None:
    one_line = " ".join(str(message).split())
    print(f"{PROG}: warning: {one_line}", file=sys.stderr)


def _check_out_dir(out_dir: Path) -> str | None:
    """Create ``out_dir`` if needed; a one-line reason when it cannot be used, else None."""
    if problem := out_dir_problem(out_dir):
        return problem
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"--out: cannot create the folder {out_dir}: {exc.strerror or exc}"
    if not os.access(out_dir, os.W_OK | os.X_OK):
        return f"--out: the folder {out_dir} is not writable"
    return None


def _needs_plotly(option: str) -> str | None:
    try:
        import plotly  # noqa: F401
    except ImportError:
        return (f"{option} needs plotly, which is not installed: "
                f"pip install 'splinecas[viz]' (or pip install plotly)")
    return None


def _cmd_run(args: argparse.Namespace) -> int:
    """``splinecas run``: check, load, simulate, write the outputs, print a summary."""
    if args.html and (problem := _needs_plotly("--html")):
        _error(problem)
        return EXIT_USAGE
    from .metrics import compute_metrics, write_run_files
    from .scenario import ScenarioError, load_scenario, scenario_warnings

    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, OSError) as exc:
        _error(str(exc))
        return EXIT_USAGE
    out_dir = Path(args.out) if args.out is not None else Path("out") / _safe_dir_name(
        scenario.name)
    if problem := _check_out_dir(out_dir):
        _error(problem)
        return EXIT_USAGE
    for flaw in scenario_warnings(scenario):
        _warn(f"{scenario.source}: {flaw}")
    for warning in infeasibility_warnings(scenario):
        _warn(warning)

    from . import kernels

    kernels.load_long_lived()
    progress = _Progress(f"{PROG}: simulating {scenario.name}", sys.stderr, delay_s=1.0)
    try:
        result = simulate(scenario, progress=progress)
    finally:
        progress.close()
    if args.no_plots:
        workers_or_none = None
    else:
        from .plotting import FigureWorkers

        # Forked after the flight, not before: beside the flight, their imports and the
        # copy-on-write faults of a forked heap took paper-b's replans in metrics.json from
        # p99 6 ms to 14-22 ms (two cores); now they import while the files are written.
        workers_or_none = FigureWorkers.start()
    with workers_or_none or contextlib.nullcontext() as workers:
        metrics = compute_metrics(result)
        from .replay import REPLAY_HTML, REPLAY_RECORD, write_replay_record

        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            if workers is not None:  # drawn while the other files are written
                workers.submit(result, out_dir, args.format, args.dpi)
            files = [*write_run_files(result, out_dir, metrics),
                     write_replay_record(result, out_dir / REPLAY_RECORD)]
            if not args.no_plots:
                from .plotting import write_figures

                files += write_figures(result, out_dir, fmt=args.format, dpi=args.dpi,
                                       workers=workers)
            if args.html:
                from .replay import write_replay_html

                files.append(write_replay_html(result, out_dir / REPLAY_HTML))
        except OSError as exc:
            _error(f"cannot write the outputs to {out_dir}: {exc}")
            return EXIT_FAILURE
    print(format_summary(metrics, out_dir, files))
    if args.fail_on_violation and metrics["violations"]:
        _error(f"--fail-on-violation: {metrics['violations']} protection zone(s) entered")
        return EXIT_VIOLATION
    return EXIT_OK


def _cmd_replay(args: argparse.Namespace) -> int:
    """``splinecas replay``: the replay page of a finished run."""
    if problem := _needs_plotly("replay"):
        _error(problem)
        return EXIT_USAGE
    from .replay import REPLAY_HTML, load_replay, write_replay_html

    try:
        data = load_replay(args.out_dir)
    except (OSError, ValueError, KeyError) as exc:
        _error(f"cannot read the run in {args.out_dir}: {exc}")
        return EXIT_USAGE
    target = Path(args.out) if args.out is not None else Path(args.out_dir) / REPLAY_HTML
    try:
        written = write_replay_html(data, target)
    except OSError as exc:
        _error(f"cannot write {target}: {exc}")
        return EXIT_FAILURE
    print(f"{written} ({written.stat().st_size / 1e6:.2f} MB)")
    return EXIT_OK


def _dpi(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of dots per inch, "
                                         f"got {text!r}") from None
    if not 30 <= value <= 1200:
        raise argparse.ArgumentTypeError(f"expected 30 to 1200 dots per inch, got {value}")
    return value


def _cmd_scenarios(args: argparse.Namespace) -> int:
    """``splinecas scenarios``: one line per built-in, name and description."""
    from .scenario import ScenarioError, builtin_scenario_names, load_scenario

    names = builtin_scenario_names()
    width = max((len(n) for n in names), default=0)
    status = EXIT_OK
    for name in names:
        try:
            description = load_scenario(name).description
        except ScenarioError as exc:      # a broken built-in: say so, keep listing
            description = f"(cannot be loaded: {' '.join(str(exc).split())})"
            status = EXIT_FAILURE
        print(f"{name:<{width}}  {' '.join(str(description).split())}")
    return status


_LAZY_COMMANDS = ("bench", "campaign", "compare")
"""Subcommands whose modules load the most (planner, peers, campaign runner): their parsers
are built only when the command line may name them."""


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser, one subparser per subcommand (each sets ``func``).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments it will parse. When their command is ``run``, ``replay`` or
        ``scenarios``, the other subcommands are registered by name only (their modules are
        not imported: argparse shows their help only for ``--help`` or without a command).
        Default: every subcommand in full.
    """
    from .plotting import FIGURE_FORMATS

    parser = argparse.ArgumentParser(
        prog=PROG, description="Real-time collision avoidance for fixed-wing UAVs with "
                               "B-spline velocity profiles.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", required=True,
                                metavar="COMMAND")

    run = sub.add_parser(
        "run", help="fly a scenario and write metrics, trajectory and figures",
        description="Fly a scenario in closed loop and write metrics.json, trajectory.csv, "
                    "replay.json and the figures into DIR. Progress is shown on stderr when "
                    "it is a terminal. Exit status: 0 done, 1 outputs not written, 2 usage or "
                    f"scenario error, {EXIT_VIOLATION} a zone entered with --fail-on-violation.")
    run.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO",
                     help=f"scenario file (YAML or JSON) or built-in name "
                          f"(default: {DEFAULT_SCENARIO}; see 'splinecas scenarios')")
    run.add_argument("--out", metavar="DIR", default=None,
                     help="output directory (default: ./out/<scenario name>)")
    run.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    run.add_argument("--format", choices=FIGURE_FORMATS, default="png",
                     help="figure file format (default: png; pdf and svg are vector)")
    run.add_argument("--dpi", type=_dpi, default=None, metavar="N",
                     help="figure resolution, dots per inch (default: 110 for png; pdf and "
                          "svg keep their vector parts and rasterise nothing)")
    run.add_argument("--html", action="store_true",
                     help="also write replay.html, the interactive replay (needs plotly)")
    run.add_argument("--fail-on-violation", action="store_true",
                     help=f"exit with status {EXIT_VIOLATION} when the aircraft entered a "
                          f"protection zone (after writing everything)")
    run.set_defaults(func=_cmd_run)

    replay = sub.add_parser(
        "replay", help="write the interactive replay of a finished run",
        description="Write replay.html, a self-contained interactive replay (plotly.js "
                    "inline, opens offline), from the folder of a finished run: it needs "
                    "trajectory.csv and replay.json, and uses obstacles.csv when present.")
    replay.add_argument("out_dir", metavar="OUT_DIR", help="the run's output folder")
    replay.add_argument("--out", metavar="FILE", default=None,
                        help="where to write the page (default: OUT_DIR/replay.html)")
    replay.set_defaults(func=_cmd_replay)

    scenarios = sub.add_parser("scenarios", help="list the built-in scenarios",
                               description="List the built-in scenarios: name and description.")
    scenarios.set_defaults(func=_cmd_scenarios)

    command = next((a for a in argv or () if not a.startswith("-")), None)
    if command in sub.choices:
        for name in _LAZY_COMMANDS:
            sub.add_parser(name)  # never parsed: the command line names another command
        return parser
    from .bench.run import add_parser as add_bench
    from .campaign.cli import add_parser as add_campaign
    from .compare.cli import add_parser as add_compare

    add_bench(sub)
    add_campaign(sub)
    add_compare(sub)
    return parser


def _exit_status(code: Any) -> int:
    if code is None:
        return EXIT_OK
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return EXIT_FAILURE


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (see the module notes).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:           # --help, --version (0) or a usage error (2)
        return _exit_status(exc.code)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of stdout left (``splinecas scenarios | head -1``): nothing more to say
        # there, and no traceback; what the command writes to files is written by now
        try:  # (Python's own flush of stdout at exit would raise again)
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):  # a stdout without a file descriptor (captured)
            pass
        return EXIT_OK
