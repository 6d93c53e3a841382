"""The ``splinecas campaign`` subcommand: :func:`add_parser` and :func:`run`.

``splinecas campaign --n 10000 --seed 1 --out DIR [--workers N] [--scheduler ADDRESS] [--resume]``

Runs the encounters in parallel on the local cores (default) or on a Dask cluster
(``--scheduler``), streaming one row per encounter to ``DIR/rows/*.parquet``; when every
encounter has a row it writes ``DIR/summary.json``, ``DIR/encounters.parquet``, the figures and
the scenarios of the failures, and prints a short summary. A progress line with the time left is
drawn on stderr (unless ``--quiet``). With ``--resume`` the options not given are taken from the
campaign's manifest; those given must agree with it.

``splinecas campaign --condition turn3 --n 2000 --out DIR`` runs one of the named conditions
(:data:`splinecas.campaign.encounters.CONDITIONS`: manoeuvring intruders, surveillance classes,
wind, equipped traffic).

``splinecas campaign --scenarios SETDIR --out DIR`` flies every scenario file in ``SETDIR``
(sorted by name) instead of generated encounters: the same rows (each naming its file), the same
``summary.json``, the same resume.

``splinecas campaign --seed 1 --out DIR --export 12 345`` writes the scenarios of those
encounters as ``DIR/encounters/enc-000012.yaml``, ... (nothing is flown);
``--explain 12`` flies encounter 12 once and prints what the ownship was told at each replan
vs what happened.

Exit status: 0 done (or stopped by ``--stop-after``); 2 usage error, a campaign that does not
match ``DIR``, a missing optional package or an unreachable scheduler; 1 files that cannot be
written, a dead worker, or a finished campaign in which every encounter is an error row; 130
interrupted (Ctrl-C or SIGTERM: the finished rows are saved).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._checks import out_dir_problem
from ..world.prediction import PRESETS
from .encounters import CONDITIONS

__all__ = ["add_parser", "generator_options_problem", "main", "run"]

PROG = "splinecas"
EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
DEFAULT_N = 10000
DEFAULT_SEED = 1


def _error(message: str) -> None:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


def _finite_float(text: str, *, zero_ok: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value >= 0 if zero_ok else value > 0) or value == float("inf"):
        what = "a finite number >= 0" if zero_ok else "a positive number"
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    return _finite_float(text, zero_ok=False)


def _non_negative_float(text: str) -> float:
    return _finite_float(text, zero_ok=True)


def _weights(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.strip().partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"expected FAMILY=WEIGHT items separated by commas, "
                                             f"got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number as the weight of {name!r}, "
                                             f"got {value!r}") from None
    return out


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``campaign`` subcommand to an ``argparse`` subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (its ``func`` default is :func:`run`).
    """
    p = subparsers.add_parser(
        "campaign", help="safety statistics over many random encounters",
        description="Fly N random encounters with and without avoidance, in parallel on the "
                    "local cores or on a Dask cluster, and write per-encounter rows (Parquet), "
                    "summary.json and figures into DIR. A killed campaign continues with "
                    "--resume.")
    p.add_argument("--n", type=_non_negative_int, default=None, metavar="N",
                   help=f"number of encounters (default {DEFAULT_N}; on --resume: the "
                        "campaign's)")
    p.add_argument("--seed", type=_non_negative_int, default=None, metavar="S",
                   help=f"campaign seed (default {DEFAULT_SEED}; on --resume: the campaign's)")
    p.add_argument("--out", required=True, metavar="DIR", help="campaign directory")
    p.add_argument("--workers", type=_non_negative_int, default=None, metavar="N",
                   help="local worker processes (default: all local cores; 0: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster of this scheduler (tcp://host:8786, or the "
                        "path of a scheduler file) instead of local processes")
    p.add_argument("--resume", action="store_true",
                   help="continue the campaign in DIR: skip the encounters it already has")
    p.add_argument("--scenarios", default=None, metavar="SETDIR",
                   help="fly every scenario file (.yaml, .yml, .json) in SETDIR, sorted by name, "
                        "instead of generated encounters (a file that is not a valid scenario "
                        "is an error row naming it)")
    g = p.add_argument_group("encounters (recorded in DIR/manifest.json)")
    g.add_argument("--condition", default=None, metavar="NAME", choices=sorted(CONDITIONS),
                   help="a named world condition: " + ", ".join(CONDITIONS)
                        + " (docs/campaigns.md); --config and the options below apply on top")
    g.add_argument("--config", default=None, metavar="FILE",
                   help="encounter settings: a JSON or YAML mapping of EncounterConfig fields "
                        "(e.g. tca_s: [40, 90]); the options below apply on top")
    g.add_argument("--radius-m", type=_positive_float, default=None, metavar="R",
                   help="protection-zone radius, m (default 150)")
    g.add_argument("--families", type=_weights, default=None, metavar="SPEC",
                   help="family weights, e.g. head_on=1,crossing=2 (families: head_on, "
                        "overtaking, crossing, converging_vertical, multi, popup_static; "
                        "those not named weigh 0)")
    g.add_argument("--max-duration-s", type=_positive_float, default=None, metavar="T",
                   help="cap on each encounter's duration, s (default: last closest approach "
                        "+ 40 s)")
    g.add_argument("--horizon-s", type=_positive_float, default=None, metavar="T",
                   help="planner horizon written into the scenarios, s (default 100)")
    g.add_argument("--prediction", default=None, metavar="NAME", choices=sorted(PRESETS),
                   help="tracker, prediction, margins and replan triggers of the equipped "
                        "runs: " + ", ".join(PRESETS) + " (default full; baseline: the "
                        "constant-velocity filter, straight predictions, no margins, no "
                        "triggers)")
    g.add_argument("--max-iterations", type=_non_negative_int, default=None, metavar="K",
                   help="planner solver iteration budget for the equipped runs (default: the "
                        "planner's)")
    o = p.add_argument_group("output")
    o.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    o.add_argument("--quiet", action="store_true", help="no progress line")
    o.add_argument("--flush-s", type=_positive_float, default=5.0, metavar="T",
                   help="write finished rows at least this often, s (default 5)")
    o.add_argument("--stop-after", type=_non_negative_int, default=None, metavar="K",
                   help="stop after K new encounters (a controlled interruption)")
    o.add_argument("--export", type=_non_negative_int, nargs="+", default=None,
                   metavar="INDEX", help="only write the scenarios of these encounters to "
                                         "DIR/encounters/ (nothing is flown)")
    o.add_argument("--explain", type=_non_negative_int, default=None, metavar="INDEX",
                   help="fly encounter INDEX of the campaign in DIR (or asked for) once and "
                        "print, replan by replan, what the ownship was told of the obstacle "
                        "it came closest to vs where that obstacle really was")
    p.set_defaults(func=run)
    return p


_GENERATOR_OPTIONS = ("n", "seed", "config", "condition", "radius_m", "families",
                      "max_duration_s", "horizon_s")


def generator_options_problem(args: argparse.Namespace, names: Sequence[str]) -> str | None:
    """The usage error of generator options given with ``--scenarios`` (``names``: the
    attributes of ``args`` that set generated encounters, None when not given), or None.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments of ``campaign`` or ``compare``.
    names : sequence of str
        Attribute names of the generator options.

    Returns
    -------
    str or None
        ``--seed, ...: not used with --scenarios ...``, naming those given.
    """
    given = [f"--{name.replace('_', '-')}" for name in names
             if getattr(args, name, None) is not None]
    if not given:
        return None
    return f"{', '.join(given)}: not used with --scenarios (the encounters are the files)"


def _spec_from_args(args: argparse.Namespace, base: Any | None) -> Any:
    """The campaign asked for: the manifest's (``base``) with the options given on top."""
    from .runner import ScenarioSetSpec

    if args.scenarios is not None or isinstance(base, ScenarioSetSpec):
        return _set_spec_from_args(args, base)
    return _generated_spec_from_args(args, base)


def _set_spec_from_args(args: argparse.Namespace, base: Any | None) -> Any:
    from .runner import CampaignSpec, ScenarioSetSpec

    if problem := generator_options_problem(args, _GENERATOR_OPTIONS):
        raise ValueError(problem)
    if isinstance(base, CampaignSpec):
        raise ValueError("scenarios: the campaign in DIR flies generated encounters, not a "
                         "directory of scenario files")
    overrides = _overrides(args, base)
    # the set as it is now (listed and hashed again): a resume compares it with the manifest
    # and refuses a file added, removed or edited since (not the manifest with itself)
    directory = base.directory if base is not None and args.scenarios is None else args.scenarios
    return ScenarioSetSpec(directory, planner_overrides=tuple(overrides.items()))


def _overrides(args: argparse.Namespace, base: Any | None) -> dict[str, Any]:
    """The equipped runs' settings: the campaign's in DIR, then those asked for."""
    overrides = dict(base.planner_overrides) if base is not None else {}
    if args.max_iterations is not None:
        overrides["max_iterations"] = args.max_iterations
    if args.prediction is not None:
        overrides["prediction"] = args.prediction
    return overrides


def _generated_spec_from_args(args: argparse.Namespace, base: Any | None) -> Any:
    from dataclasses import replace

    from .encounters import EncounterConfig, condition_config
    from .runner import CampaignSpec

    config = base.config if base is not None else EncounterConfig()
    settings = _read_config(args.config) if args.config is not None else {}
    condition = _condition_asked(args.condition, settings)
    if condition is not None:
        config = condition_config(condition, EncounterConfig() if base is None else
                                  EncounterConfig.from_dict({**config.to_dict(),
                                                             "condition": ""}))
    if settings:
        try:
            config = EncounterConfig.from_dict({**config.to_dict(), **settings})
        except ValueError as exc:  # (every --config problem says where it is)
            message = str(exc)
            raise ValueError(message if message.startswith("config: ")
                             else f"config: {message}") from None
    changes: dict[str, Any] = {}
    if args.radius_m is not None:
        changes["radius_m"] = args.radius_m
    if args.families is not None:
        changes["family_weights"] = args.families
    if args.max_duration_s is not None:
        changes["max_duration_s"] = args.max_duration_s
    if args.horizon_s is not None:
        changes["planner"] = replace(config.planner, horizon_s=args.horizon_s,
                                     replan_s=min(config.planner.replan_s, args.horizon_s))
    if changes:
        config = replace(config, **changes)
    overrides = _overrides(args, base)
    n = args.n if args.n is not None else (base.n if base is not None else DEFAULT_N)
    seed = args.seed if args.seed is not None else (base.seed if base is not None
                                                    else DEFAULT_SEED)
    return CampaignSpec(n, seed, config, tuple(overrides.items()))


def _condition_asked(option: str | None, settings: dict[str, Any]) -> str | None:
    """The named condition to start from: ``--condition``, or the ``condition`` key of a
    ``--config`` file (taken out of ``settings``), which means the same preset: a file that
    only named it would have labelled its campaign with a condition it does not fly. An
    empty name is no preset (and labels the campaign so)."""
    if settings.get("condition", "") == "":  # (no preset: what EncounterConfig.to_dict()
        return option                          # writes; the file's settings say the rest)
    named = settings.pop("condition")
    if named not in CONDITIONS:
        raise ValueError(f"config: condition: expected one of {', '.join(CONDITIONS)} (the "
                         f"preset the file's settings apply on top of), got {named!r}")
    if option is not None and option != named:
        raise ValueError(f"config: condition: {named!r} in the file, --condition {option!r} "
                         f"asked: expected one of them, or the same")
    return named


def _read_config(path: str) -> dict[str, Any]:
    # (read by the scenario files' YAML rules: YAML 1.2 numbers and booleans, no repeated key)
    from ..scenario import ScenarioError, _read_yaml

    try:
        data, _ = _read_yaml(Path(path).read_text(encoding="utf-8-sig"), path)
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"config: expected a readable JSON or YAML file, {path}: {exc}") \
            from None
    except ScenarioError as exc:
        raise ValueError(f"config: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"config: expected a mapping of EncounterConfig fields in {path}")
    return data


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the campaign like Ctrl-C (rows flushed), in the main thread only."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:                     # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _fmt_rate(entry: dict[str, Any]) -> str:
    if entry["rate"] is None:
        return f"{entry['count']}/{entry['n']}"
    lo, hi = entry["ci95"]
    return f"{entry['count']}/{entry['n']} = {entry['rate']:.4g} (95% CI {lo:.3g} .. {hi:.3g})"


def _fmt_ratio(entry: dict[str, Any]) -> str:
    if entry["value"] is None:
        return "undefined (no unequipped event)"
    lo, hi = entry["ci95"]
    return f"{entry['value']:.4g} (95% CI {lo:.3g} .. {hi:.3g})"


def format_summary(summary: dict[str, Any], out_dir: Path) -> str:
    """A few lines for the terminal about a finished campaign."""
    eq, un = summary["equipped"], summary["unequipped"]
    res = summary["resolution"]
    timing = summary.get("timing", {})
    lines = [
        f"{summary['encounters']} encounters ({summary['errors']['count']} errors), "
        f"{summary['feasibility']['infeasible']} flagged infeasible"
        + (f", {summary['feasibility']['unknown']} of unknown feasibility"
           if summary["feasibility"].get("unknown") else ""),
        f"loss of separation: equipped {_fmt_rate(eq['los'])}; unequipped "
        f"{_fmt_rate(un['los'])}",
        f"NMAC: equipped {_fmt_rate(eq['nmac'])}; unequipped {_fmt_rate(un['nmac'])}",
        f"risk ratio LoS {_fmt_ratio(summary['risk_ratio_los'])}; NMAC "
        f"{_fmt_ratio(summary['risk_ratio_nmac'])}",
        f"feasible conflicts (unequipped LoS): {res['unequipped_los_feasible']}, still LoS "
        f"with avoidance: {res['equipped_los_among_them']}"
        + (f" (indices {res['unresolved_indices'][:10]})" if res["unresolved_indices"] else "")
        + (f"; of unknown feasibility: {res['unequipped_los_feasibility_unknown']}, still LoS "
           f"with avoidance: {res['equipped_los_among_unknown']}"
           if res.get("unequipped_los_feasibility_unknown") else "")
        + f"; induced LoS: {res['induced_los']}",
    ]
    replans = summary.get("replans", {})
    if replans.get("errors"):
        k = replans["encounters_with_errors"]
        lines.append(f"planner errors: {replans['errors']} replans in {k} "
                     f"encounter{'s' if k != 1 else ''} raised and kept the plan being flown "
                     f"(column replan_errors)")
    if timing.get("campaign_wall_s") is not None:
        lines.append(f"wall time {timing['campaign_wall_s']:.1f} s over {timing['sessions']} "
                     f"session(s)")
    for entry in summary["errors"]["first"][:3]:
        lines.append(f"error: {entry['error']}")
    lines.append(f"wrote {out_dir}/summary.json")
    return "\n".join(lines)


# options that do nothing without a campaign to fly (given with --export or --explain, they
# would be ignored without a word)
_FLYING_OPTIONS = ("resume", "stop_after", "scheduler", "workers")


def _one_off_problem(args: argparse.Namespace) -> str | None:
    """Why ``--export`` / ``--explain`` cannot take the other options given, or None."""
    if not args.export and args.explain is None:
        return None
    if args.export and args.explain is not None:
        return "--export, --explain: expected one of them (each is a command of its own)"
    what = "--export" if args.export else "--explain"
    given = [f"--{name.replace('_', '-')}" for name in _FLYING_OPTIONS
             if getattr(args, name) not in (None, False)]
    if given:
        return (f"{what}: not used with {', '.join(given)} ({what} flies no campaign: it "
                f"{'writes scenarios' if args.export else 'flies one encounter here'})")
    return None


def _campaign_of(args: argparse.Namespace, out_dir: Path, what: str) -> Any:
    """The campaign ``--export`` / ``--explain`` read from: DIR's, refused if the options given
    describe another one (its encounters would be written or explained as DIR's), or the one
    the options describe when DIR holds none."""
    from .runner import _manifest_differences, load_spec, read_manifest

    found = read_manifest(out_dir)
    base = load_spec(found, out_dir / "manifest.json") if found is not None else None
    spec = _spec_from_args(args, base)
    if found is not None:
        diffs = _manifest_differences(found, spec.manifest())
        if diffs:
            raise ValueError(f"{what}: the campaign in {out_dir} is not the one asked for ("
                             + "; ".join(diffs) + "); leave those options out to use its "
                             "settings, or choose another --out")
    return spec


def _index_problem(what: str, indices: Sequence[int], n: int) -> str | None:
    bad = [i for i in indices if not 0 <= i < n]
    if not bad:
        return None
    expected = f"an index in 0..{n - 1}" if n else "no index (the campaign has no encounter)"
    return f"{what}: expected {expected}, got {bad[0]}"


def _export(args: argparse.Namespace, out_dir: Path) -> int:
    from .encounters import campaign_encounter, write_encounter
    from .runner import CampaignError, CampaignSpec

    try:
        if args.scenarios is not None:
            raise ValueError("--export: not used with --scenarios (the files are the scenarios)")
        spec = _campaign_of(args, out_dir, "--export")
        if not isinstance(spec, CampaignSpec):
            raise ValueError(f"--export: the campaign in {out_dir} flies scenario files; they "
                             f"are in {spec.directory}")
        if problem := _index_problem("--export", args.export, spec.n):
            raise ValueError(problem)
    except ValueError as exc:
        _error(str(exc))
        return EXIT_USAGE
    try:
        for index in args.export:
            path = write_encounter(campaign_encounter(spec.seed, index, spec.config),
                                   out_dir / "encounters" / f"enc-{index:06d}.yaml")
            print(path)
    except CampaignError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except OSError as exc:
        _error(f"cannot write to {out_dir}: {exc}")
        return EXIT_FAILURE
    return EXIT_OK


def _explain(args: argparse.Namespace, out_dir: Path) -> int:
    from ..scenario import ScenarioError, load_scenario
    from .encounters import campaign_encounter
    from .explain import explain_encounter, format_explanation
    from .runner import CampaignSpec

    try:
        spec = _campaign_of(args, out_dir, "--explain")
        if problem := _index_problem("--explain", [args.explain], spec.n):
            raise ValueError(problem)
        if isinstance(spec, CampaignSpec):
            scenario = campaign_encounter(spec.seed, args.explain, spec.config).scenario
        else:
            scenario = load_scenario(Path(spec.directory) / spec.files[args.explain])
    except (ValueError, ScenarioError) as exc:
        _error(str(exc))
        return EXIT_USAGE
    info = explain_encounter(scenario, planner_overrides=dict(spec.planner_overrides))
    print(format_explanation(info))
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    """Run the ``campaign`` subcommand (see the module notes).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (:func:`add_parser`).

    Returns
    -------
    int
        The exit status.
    """
    from .runner import (
        SchedulerError,
        WorkerDiedError,
        load_spec,
        read_manifest,
        run_campaign,
    )

    out_dir = Path(args.out)
    if problem := out_dir_problem(args.out):  # (before any work, as splinecas run says it)
        _error(problem)
        return EXIT_USAGE
    if problem := _one_off_problem(args):
        _error(problem)
        return EXIT_USAGE
    if args.export:
        return _export(args, out_dir)
    if args.explain is not None:
        return _explain(args, out_dir)
    try:
        found = read_manifest(out_dir) if args.resume else None
        if args.resume and found is None and all(
                getattr(args, name) is None for name in ("n", "seed", "scenarios", "condition",
                                                         "config")):
            # (nothing to continue and nothing asked: a mistyped DIR started 10,000 default
            # encounters there)
            raise ValueError(f"--resume: no campaign to continue in {out_dir} (no "
                             f"manifest.json); start one by naming it (--n, --seed, "
                             f"--scenarios, --condition or --config)")
        base = load_spec(found, out_dir / "manifest.json") if found is not None else None
        spec = _spec_from_args(args, base)
    except ValueError as exc:
        _error(str(exc))
        return EXIT_USAGE
    try:
        with _sigterm_as_interrupt():
            result = run_campaign(out_dir, spec, workers=args.workers, scheduler=args.scheduler,
                                  resume=args.resume, flush_s=args.flush_s,
                                  stop_after=args.stop_after,
                                  progress=None if args.quiet else sys.stderr,
                                  plots=not args.no_plots)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; the finished encounters are saved in {out_dir}: continue "
              f"with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except WorkerDiedError as exc:
        _error(str(exc))
        return EXIT_FAILURE
    except SchedulerError as exc:           # (its message names the argument: the option)
        _error(f"--{exc}")
        return EXIT_USAGE
    except ValueError as exc:               # CampaignError: mismatch, missing package, ...
        _error(str(exc))
        return EXIT_USAGE
    except OSError as exc:
        _error(f"cannot write the campaign to {out_dir}: {exc}")
        return EXIT_FAILURE
    if not result.complete:
        print(f"stopped with {result.rows_before + result.rows_added}/{spec.n} encounters "
              f"saved in {out_dir}; continue with --resume")
        return EXIT_OK
    print(format_summary(result.summary, out_dir))
    if result.summary["encounters"] and \
            result.summary["errors"]["count"] == result.summary["encounters"]:
        # (a campaign that measured nothing is not a success, for a script or a batch job)
        _error(f"every encounter is an error row: nothing was measured (the first: "
               f"{result.summary['errors']['first'][0]['error']})")
        return EXIT_FAILURE
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m splinecas.campaign.cli ...``: the subcommand on its own.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments of ``splinecas campaign`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    parser = argparse.ArgumentParser(prog=f"{PROG} campaign")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    try:
        args = parser.parse_args(["campaign", *(sys.argv[1:] if argv is None else argv)])
    except SystemExit as exc:
        return int(exc.code or 0) if isinstance(exc.code, int) or exc.code is None else 2
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
