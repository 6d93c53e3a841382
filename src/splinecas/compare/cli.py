"""The ``splinecas compare`` subcommand: several avoidance methods on one encounter set.

``splinecas compare [--n N --seed S | --scenarios DIR] --out OUT [--methods ...] [--workers N]``
writes into OUT:

- ``compare.json``: ``{"encounters": N, "methods": {name: {"los": int, "nmac": int,
  "extra_distance_m_p50": float, "max_deviation_m_p50": float, "decision_ms_p50": float, ...}},
  "unequipped": ..., "settings": ..., "timing": ...}``;
- ``rows.jsonl``: one line per (method, encounter);
- ``table.md``: the table printed on the terminal;
- ``miss-scatter.png`` and ``deviation-vs-separation.png`` (unless ``--no-plots``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "format_table", "main", "run"]

from .._checks import out_dir_problem
from ..campaign.cli import (
    PROG,
    _error,
    _non_negative_float,
    _non_negative_int,
    _positive_float,
    generator_options_problem,
)

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2

GENERATOR_OPTIONS = ("seed", "horizontal_miss_m", "turn_rate_deg_s", "surveillance",
                     "wind_speed_mps", "turbulence")
"""The options (``args`` attributes) that set the generated encounters: refused with
``--scenarios``."""


def _methods(text: str) -> tuple[str, ...]:
    from .run import ALL_METHODS

    names = tuple(m.strip().lower() for m in text.split(",") if m.strip())
    bad = [m for m in names if m not in ALL_METHODS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"expected names among {','.join(ALL_METHODS)} "
                                         f"separated by commas, got {text!r}")
    return names


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``compare`` subcommand to an ``argparse`` subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (its ``func`` default is :func:`run`).
    """
    from .run import DEFAULT_METHODS

    p = subparsers.add_parser(
        "compare", help="several avoidance methods on the same encounters",
        description="Fly one encounter set (generated, or a folder of scenario files) with "
                    "several avoidance methods -- no avoidance, splinecas, the paper's "
                    "configuration, BlueSky's MVP / Eby / SSD, a geometric right turn -- on "
                    "the same aircraft model, and write one table (OUT/compare.json, "
                    "OUT/table.md) and figures.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--n", type=_non_negative_int, default=None, metavar="N",
                     help="generated encounters (default 200)")
    src.add_argument("--scenarios", default=None, metavar="DIR",
                     help="fly every scenario file (*.yaml, *.yml, *.json) in DIR instead")
    p.add_argument("--seed", type=_non_negative_int, default=None, metavar="S",
                   help="seed of the generated encounters (default 1)")
    p.add_argument("--out", required=True, metavar="OUT", help="output folder")
    p.add_argument("--methods", type=_methods, default=DEFAULT_METHODS, metavar="LIST",
                   help=f"comma-separated methods (default {','.join(DEFAULT_METHODS)})")
    p.add_argument("--workers", type=_non_negative_int, default=None, metavar="N",
                   help="worker processes (default: all local cores; 0: in this process)")
    p.add_argument("--horizontal-miss-m", type=_non_negative_float, nargs=2, default=None,
                   metavar=("LO", "HI"),
                   help="generated encounters' unavoided horizontal miss range, m "
                        "(default 0 600)")
    p.add_argument("--turn-rate-deg-s", type=_positive_float, default=None, metavar="W",
                   help="generated intruders start a turn at W deg/s (left or right) 5-40 s "
                        "before closest approach, unknown to every method (default: "
                        "straight)")
    p.add_argument("--surveillance", choices=("exact", "adsb", "radar"), default=None,
                   help="what the ownship is told of the generated intruders (default exact; "
                        "adsb: 1 s reports, 15 m, 1.5 m/s, 0.5 s latency; radar: 50 m, 4 m/s)")
    p.add_argument("--wind-speed-mps", type=_positive_float, default=None, metavar="W",
                   help="generated encounters fly in a steady wind of W m/s from any direction "
                        "(known to every method; default calm)")
    p.add_argument("--turbulence", choices=("none", "light", "moderate", "severe"),
                   default=None,
                   help="Dryden turbulence in the generated encounters (not known to any "
                        "method; default none)")
    p.add_argument("--decision-s", type=_positive_float, default=1.0, metavar="T",
                   help="peers' decision period, s (default 1, BlueSky's ASAS period)")
    p.add_argument("--lookahead-s", type=_positive_float, default=60.0, metavar="T",
                   help="BlueSky's conflict-detection look-ahead, s (default 60)")
    p.add_argument("--geometric-lookahead-s", type=_positive_float, default=30.0, metavar="T",
                   help="the geometric floor turns when time to closest approach < T, s "
                        "(default 30)")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
    return p


def _fmt_ci(entry: dict[str, Any]) -> str:
    if entry.get("ci95") is None:
        return f"{entry['count']}/{entry['n']}"
    lo, hi = entry["ci95"]
    return f"{entry['count']} ({100 * lo:.1f}-{100 * hi:.1f} %)"


def _fmt(value: Any, digits: int = 0) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _fmt_ratio(entry: dict[str, Any]) -> str:
    if entry.get("value") is None:
        return "-"
    lo, hi = entry["ci95"]
    return f"{entry['value']:.3f} ({lo:.3f}-{hi:.3f})"


def format_table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (one row per method).

    Parameters
    ----------
    summary : dict
        The ``compare.json`` mapping (:func:`splinecas.compare.run.summarize`).
    """
    header = ("| method | LoS (95 % CI) | NMAC (95 % CI) | risk ratio LoS (95 % CI) | extra "
              "distance p50 / p95, m | in conflicts: extra distance p50 (95 % CI), m | in "
              "conflicts: max deviation p50, m | return to route p50, s (not back) | "
              "unnecessary manoeuvres | decision p50 / max, ms |")
    lines = [header, "|" + "---|" * 10]
    for name, m in summary["methods"].items():
        un = m["unnecessary_manoeuvres"]
        unnecessary = (f"{un['count']}/{un['n']}" if un["n"] else "-")
        ci = m.get("extra_distance_m_p50_conflicts_ci95")
        ci_text = "" if not ci or name == "none" else f" ({ci[0]:.1f} to {ci[1]:.1f})"
        lines.append(
            f"| {name} | {_fmt_ci(m['los_rate'])} | {_fmt_ci(m['nmac_rate'])} | "
            f"{_fmt_ratio(m['risk_ratio_los']) if name != 'none' else '1'} | "
            f"{_fmt(m['extra_distance_m_p50'], 1)} / {_fmt(m['extra_distance_m_p95'], 1)} | "
            f"{_fmt(m['extra_distance_m_p50_conflicts'], 1)}{ci_text} | "
            f"{_fmt(m['max_deviation_m_p50_conflicts'], 0)} | "
            f"{_fmt(m['return_s_p50_conflicts'], 0)} ({m['not_returned']}) | {unnecessary} | "
            f"{_fmt(m['decision_ms_p50'], 2)} / {_fmt(m['decision_ms_max'], 1)} |")
    un = summary["unequipped"]
    timing = summary.get("timing", {})
    lines.append("")
    lines.append(f"{summary['encounters']} encounters; {un['los']} lose separation and "
                 f"{un['nmac']} are NMACs without avoidance ('in conflicts' columns: those "
                 f"{un['los']}); {un['miss_above_500_m']} miss by more than 500 m unavoided "
                 "(the unnecessary-manoeuvre denominator)."
                 + (f" Wall time {timing['wall_s']:.0f} s on {timing['workers']} worker(s)."
                    if timing.get("wall_s") is not None else ""))
    paired = summary.get("paired_vs_splinecas") or {}
    if paired:
        lines.append("")
        lines.append("splinecas minus each method on the same encounters that lose separation "
                     "unavoided (median paired difference, 95 % CI):")
        lines.append("")
        lines.append("| method | encounters | extra distance, m | largest deviation, m |")
        lines.append("|---|---|---|---|")
        for name, entry in paired.items():
            cells = []
            for key in ("extra_distance_m", "max_deviation_m"):
                value, ci = entry.get(f"{key}_p50"), entry.get(f"{key}_p50_ci95")
                cells.append("-" if value is None else f"{value:+.1f}" + (
                    f" ({ci[0]:+.1f} to {ci[1]:+.1f})" if ci else ""))
            lines.append(f"| {name} | {entry['n']} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the ``compare`` subcommand; returns the exit status (0; 1 on a write error or when
    every run of a method failed; 2 on bad arguments or an unusable ``--out``; 130 when
    interrupted).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of :func:`add_parser`'s subcommand.
    """
    from .run import CompareSpec, compare_config, read_scenario_dir, run_compare

    out_dir = Path(args.out)
    if problem := out_dir_problem(args.out):  # (before any work, as splinecas run says it)
        _error(problem)
        return EXIT_USAGE
    try:
        paths: tuple[str, ...] = ()
        if args.scenarios is not None:
            if problem := generator_options_problem(args, GENERATOR_OPTIONS):
                raise ValueError(problem)
            paths = read_scenario_dir(args.scenarios)
        changes = {}
        if args.horizontal_miss_m is not None:
            changes["horizontal_miss_m"] = tuple(args.horizontal_miss_m)
        if args.turn_rate_deg_s is not None:
            changes["turn_rate_deg_s"] = (args.turn_rate_deg_s, args.turn_rate_deg_s)
        if args.surveillance is not None:
            changes["surveillance"] = args.surveillance
        if args.wind_speed_mps is not None:
            changes["wind_speed_mps"] = (args.wind_speed_mps, args.wind_speed_mps)
        if args.turbulence is not None:
            changes["turbulence"] = args.turbulence
        spec = CompareSpec(methods=tuple(args.methods), n=200 if args.n is None else args.n,
                           seed=1 if args.seed is None else args.seed,
                           config=compare_config(**changes),
                           scenario_paths=paths, decision_s=args.decision_s,
                           lookahead_s=args.lookahead_s,
                           geometric_lookahead_s=args.geometric_lookahead_s)
        missing = _missing_peers(spec.methods)
        if missing:
            _error(missing)
            return EXIT_USAGE
    except ValueError as exc:
        _error(_in_option_words(str(exc)))
        return EXIT_USAGE

    # the folder is made and tried before anything is flown (a file in the way, a folder
    # that cannot be written), as splinecas campaign and run do
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        _error(f"--out: cannot write to the folder {out_dir}: {exc.strerror or exc}")
        return EXIT_USAGE
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    last = [-math.inf]

    def progress(line: str) -> None:
        # one redrawn line on a terminal; in a log or a pipe a whole line every 30 s at most
        # (as splinecas campaign writes its progress), not carriage returns
        if args.quiet:
            return
        if tty:
            print(f"\r{line}", end="", file=sys.stderr, flush=True)
        elif time.monotonic() - last[0] >= 30.0:
            last[0] = time.monotonic()
            print(line, file=sys.stderr, flush=True)

    try:
        result = run_compare(spec, workers=args.workers, progress=progress)
    except KeyboardInterrupt:
        if created:                              # (made for this run, and still empty)
            with contextlib.suppress(OSError):
                out_dir.rmdir()
        print(f"\n{PROG}: interrupted; nothing written", file=sys.stderr)
        return 130
    if not args.quiet and tty:
        print(file=sys.stderr)
    summary = result["summary"]
    table = format_table(summary)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "compare.json").write_text(json.dumps(summary, indent=2) + "\n",
                                              encoding="utf-8")
        with open(out_dir / "rows.jsonl", "w", encoding="utf-8") as f:
            for row in result["rows"]:
                f.write(json.dumps(row) + "\n")
        (out_dir / "table.md").write_text(table + "\n", encoding="utf-8")
        if not args.no_plots:
            from .plotting import plot_deviation_vs_separation, plot_miss_scatter

            radius = _radius(spec)
            plot_miss_scatter(result["rows"], spec.methods, radius, out_dir / "miss-scatter.png")
            plot_deviation_vs_separation(result["rows"], spec.methods, radius,
                                         out_dir / "deviation-vs-separation.png")
    except OSError as exc:
        _error(f"cannot write to {out_dir}: {exc}")
        return EXIT_FAILURE
    print(table)
    failed = [r for r in result["rows"] if r.get("error")]
    if failed:  # (left out of the table: say how many, and why the first ones failed)
        print(f"{len(failed)} of {len(result['rows'])} runs failed and are not in the table "
              f"(rows.jsonl has every error):")
        for row in failed[:3]:
            print(f"error: {row.get('method')}: {row['error']}")
    print(f"wrote {out_dir}/compare.json")
    empty = [m for m, entry in summary["methods"].items() if entry["errors"] and not entry["n"]]
    if empty:  # (a method of which every run failed has no row to compare: not a success)
        _error(f"every run of {', '.join(empty)} failed: nothing was measured for "
               f"{'it' if len(empty) == 1 else 'them'} (rows.jsonl has the errors)")
        return EXIT_FAILURE
    return EXIT_OK


def _radius(spec: Any) -> float:
    if not spec.scenario_paths:
        return float(spec.config.radius_m)
    from ..scenario import ScenarioError, load_scenario

    for path in spec.scenario_paths:  # (the first file that loads: a bad one is an error row)
        try:
            radii = [ob.radius_m for ob in load_scenario(path).obstacles]
        except (ScenarioError, OSError):
            continue
        return float(min(radii)) if radii else 0.0
    return 0.0


def _missing_peers(methods: Sequence[str]) -> str | None:
    """Why a requested BlueSky method cannot run here (one line), or None."""
    from .bluesky_peers import bluesky_available

    for m in methods:
        if m in ("mvp", "eby", "ssd"):
            why = bluesky_available(m.upper())
            if why is not None:
                return (f"methods: {m} needs BlueSky (pip install 'splinecas[peers]'): {why}")
    return None


_OPTIONS = {"decision_s": "--decision-s", "lookahead_s": "--lookahead-s",
            "geometric_lookahead_s": "--geometric-lookahead-s", "methods": "--methods",
            "n": "--n", "seed": "--seed"}
"""The command-line option of each :class:`CompareSpec` setting its messages name."""


def _in_option_words(message: str) -> str:
    """A ``setting: ...`` message of :class:`CompareSpec` naming the option given instead
    (``decision_s: ...`` reads ``--decision-s: ...``)."""
    name, sep, rest = message.partition(": ")
    return f"{_OPTIONS[name]}: {rest}" if sep and name in _OPTIONS else message


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m splinecas.compare ...``: the subcommand on its own.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``splinecas compare`` (default ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(prog=PROG)  # (the subcommand adds " compare")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    try:
        args = parser.parse_args(["compare", *(sys.argv[1:] if argv is None else argv)])
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
