"""The ``splinecas`` command line.

Subcommands (one ``_cmd_<name>`` function each; :func:`build_parser` wires them up):

``splinecas run [SCENARIO] [--out DIR] [--no-plots]``
    Load a scenario (a YAML/JSON file or a built-in name, default ``paper-b``), fly it in
    closed loop and write ``metrics.json``, ``trajectory.csv`` and, unless ``--no-plots``,
    ``trajectory.png`` and ``time-histories.png`` into ``DIR`` (default
    ``./out/<scenario name>``); print a short summary to stdout. While simulating, a one-line
    percentage is shown on stderr *only when stderr is a terminal* (so logs and pipes stay
    clean).
``splinecas scenarios``
    List the built-in scenarios, one per line: name and description.

Exit status: 0 on success; 2 for a usage error or a scenario that cannot be loaded (unknown
key, wrong type, missing file, unknown built-in, ...: one line ``splinecas: error: ...`` on
stderr, no traceback); 1 when the outputs cannot be written; 130 when interrupted.
:func:`main` returns the status instead of exiting, as console-script entry points expect.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from . import __version__
from .metrics import compute_metrics, write_metrics_json, write_trajectory_csv
from .scenario import ScenarioError, builtin_scenario_names, load_scenario

if TYPE_CHECKING:
    from .scenario import Scenario
    from .simulation import SimulationResult

__all__ = ["DEFAULT_SCENARIO", "build_parser", "format_summary", "main", "simulate"]

PROG = "splinecas"
DEFAULT_SCENARIO = "paper-b"
"""Scenario flown by ``splinecas run`` without an argument."""

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def simulate(scenario: Scenario, *,
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Fly ``scenario`` in closed loop (:func:`splinecas.simulation.simulate`).

    Imported lazily so that ``splinecas scenarios`` does not load the planner; also the seam
    tests replace.
    """
    from .simulation import simulate as _simulate

    return _simulate(scenario, progress=progress)


def _error(message: str, stream: IO[str] | None = None) -> None:
    """Print ``splinecas: error: MESSAGE`` as one line."""
    one_line = " ".join(str(message).split())
    print(f"{PROG}: error: {one_line}", file=stream or sys.stderr)


class _Progress:
    """Progress callback printing ``\\r<label> NN% (T s)`` on a terminal, nothing otherwise."""

    def __init__(self, label: str, stream: IO[str]) -> None:
        self._label = label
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
        self._last = percent
        elapsed = time.perf_counter() - self._start
        self._stream.write(f"\r{self._label} {percent:3d}% ({elapsed:.1f} s)")
        self._stream.flush()

    def close(self) -> None:
        if self._enabled and self._last >= 0:
            self._stream.write("\n")
            self._stream.flush()


def _safe_dir_name(name: str) -> str:
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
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


def _cmd_run(args: argparse.Namespace) -> int:
    """``splinecas run``: load, simulate, write the outputs, print a summary."""
    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, OSError) as exc:
        _error(str(exc))
        return EXIT_USAGE
    out_dir = Path(args.out) if args.out is not None else Path("out") / _safe_dir_name(
        scenario.name)

    progress = _Progress(f"{PROG}: simulating {scenario.name}", sys.stderr)
    try:
        result = simulate(scenario, progress=progress)
    finally:
        progress.close()

    metrics = compute_metrics(result)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        files = [write_metrics_json(metrics, out_dir / "metrics.json"),
                 write_trajectory_csv(result, out_dir / "trajectory.csv")]
        if not args.no_plots:
            from .plotting import write_figures

            files += write_figures(result, out_dir)
    except OSError as exc:
        _error(f"cannot write the outputs to {out_dir}: {exc}")
        return EXIT_FAILURE
    print(format_summary(metrics, out_dir, files))
    return EXIT_OK


def _cmd_scenarios(args: argparse.Namespace) -> int:
    """``splinecas scenarios``: one line per built-in, name and description."""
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser, one subparser per subcommand (each sets ``func``)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Real-time collision avoidance for fixed-wing UAVs with "
                               "B-spline velocity profiles.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", required=True,
                                metavar="COMMAND")

    run = sub.add_parser(
        "run", help="fly a scenario and write metrics, trajectory and figures",
        description="Fly a scenario in closed loop and write metrics.json, trajectory.csv and "
                    "the figures into DIR. Progress is shown on stderr when it is a terminal.")
    run.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO",
                     help=f"scenario file (YAML or JSON) or built-in name "
                          f"(default: {DEFAULT_SCENARIO}; see 'splinecas scenarios')")
    run.add_argument("--out", metavar="DIR", default=None,
                     help="output directory (default: ./out/<scenario name>)")
    run.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    run.set_defaults(func=_cmd_run)

    scenarios = sub.add_parser("scenarios", help="list the built-in scenarios",
                               description="List the built-in scenarios: name and description.")
    scenarios.set_defaults(func=_cmd_scenarios)

    from .bench.run import add_parser as add_bench
    from .campaign.cli import add_parser as add_campaign

    add_bench(sub)
    add_campaign(sub)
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
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:           # --help, --version (0) or a usage error (2)
        return _exit_status(exc.code)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
