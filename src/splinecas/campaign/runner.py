"""Running a campaign: local processes or a Dask cluster, streaming rows to Parquet, resuming.

Layout of a campaign directory ``DIR``:

``manifest.json``
    What the campaign is: ``n``, ``seed``, ``generator_version``, the encounter configuration
    and the planner overrides (or the scenario files and their SHA-256). Written first;
    ``resume`` refuses a directory whose manifest differs from the campaign asked for, except
    for a generated campaign asked with a larger ``n``, which it extends (encounter ``i`` does
    not depend on ``n``).
``rows/part-*.parquet``
    The per-encounter rows (:data:`splinecas.campaign.evaluate.ROW_COLUMNS`), in completion
    order, keyed by ``index``. Rows are buffered in the parent process and written every
    ``batch_rows`` rows or ``flush_s`` seconds, and whenever the run stops (finished,
    interrupted, failed); each part is written to a temporary file and renamed, so a part is
    either complete or absent. A campaign killed outright loses at most the rows of the last
    ``flush_s`` seconds, which ``resume`` runs again; nothing is run twice into the rows.
``sessions.jsonl``
    One line per run or resume: rows added, workers, wall time (timing only).
``encounters.parquet``
    All rows sorted by index (written when the campaign is complete).
``summary.json``
    :func:`splinecas.campaign.stats.summarize_rows` plus a ``timing`` key (the only part that
    depends on the machine).
``figures/*.png``, ``failures/enc-*.yaml``
    The campaign figures, and the scenarios of the encounters worth a second look (equipped
    loss of separation, errors) so that ``splinecas run failures/enc-000123.yaml`` replays them.

Two kinds of campaign share all of this: :class:`CampaignSpec` (generated encounters; a task is
``evaluate_index(seed, index, config, overrides)``, a few hundred bytes, and the encounter is
regenerated where it runs) and :class:`ScenarioSetSpec` (every scenario file of a folder; a task
is ``evaluate_file(path, index, root, overrides)`` and the file is read where it runs).

Parallelism: one windowed loop (:func:`drive`) over anything with the ``concurrent.futures``
``submit`` interface (:func:`open_executor`): :class:`InlineExecutor` in this process
(``workers=0``), a ``ProcessPoolExecutor`` with the ``spawn`` start method (no state inherited
by fork; workers ignore SIGINT so that Ctrl-C is handled once, by the parent), or a Dask
cluster through ``distributed.Client.get_executor()``. At most a few tasks per slot are in
flight, so stopping is prompt; a task whose future fails (a killed Dask worker) becomes an
error row through the spec's one error-row builder, a dead local process stops the run with
the finished rows saved. pyarrow and distributed are imported only inside the functions that
need them.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import json
import math
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from .. import __version__
from .._checks import is_integer
from .encounters import (
    GENERATOR_VERSION,
    EncounterConfig,
    campaign_encounter,
    encounter_id,
    write_encounter,
)
from .evaluate import ROW_COLUMNS, TIMING_COLUMNS, error_row, evaluate_file, evaluate_index
from .stats import quantiles, round_floats, summarize_rows

__all__ = [
    "MANIFEST_FORMAT",
    "SCENARIO_SUFFIXES",
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "ExecutorHandle",
    "InlineExecutor",
    "ProgressLine",
    "ScenarioSetSpec",
    "SchedulerError",
    "WorkerDiedError",
    "arrow_schema",
    "drive",
    "load_spec",
    "open_executor",
    "read_manifest",
    "read_rows",
    "run_campaign",
    "scenario_files",
]

MANIFEST_FORMAT = 1
"""Version of ``manifest.json``."""

MANIFEST_NAME = "manifest.json"
ROWS_DIR = "rows"
SESSIONS_NAME = "sessions.jsonl"
SUMMARY_NAME = "summary.json"
CONSOLIDATED_NAME = "encounters.parquet"
FAILURES_DIR = "failures"
FIGURES_DIR = "figures"
MAX_FAILURE_FILES = 200

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class CampaignError(ValueError):
    """A campaign that cannot start or continue (mismatched manifest, missing package, ...)."""


class WorkerDiedError(CampaignError):
    """A local worker process died; the rows finished before are saved."""


# --------------------------------------------------------------------------------------------
# what a campaign is

def _check_overrides(overrides: Any) -> tuple[tuple[str, Any], ...]:
    """Planner overrides as sorted ``(name, value)`` pairs of known PlannerConfig fields (and
    ``prediction``: the name of a :data:`splinecas.world.prediction.PRESETS` entry).

    A value that changes nothing is left out: ``prediction: full`` (the equipped runs'
    default) and a PlannerConfig field at its default, unless the scenario's ``planner``
    section sets that field too (there the override does change it). So asking for the
    default is the same campaign as not asking."""
    items = overrides.items() if isinstance(overrides, Mapping) else overrides
    pairs = tuple(sorted((str(k), v) for k, v in items))
    if pairs:
        from ..planner import PlannerConfig
        from ..scenario import PlannerSettings

        from_scenario = set(PlannerSettings.__dataclass_fields__)
        defaults = {f.name: f.default for f in PlannerConfig.__dataclass_fields__.values()
                    if f.name not in from_scenario}
        defaults["prediction"] = "full"
        pairs = tuple((k, v) for k, v in pairs
                      if not (k in defaults and type(v) is type(defaults[k])
                              and v == defaults[k]))
    if pairs:
        from ..planner import PlannerConfig
        from ..world.prediction import PRESETS

        known = set(PlannerConfig.__dataclass_fields__) | {"prediction"}
        for k, v in pairs:
            if k == "prediction" and v not in PRESETS:
                raise ValueError(f"prediction: expected one of {', '.join(PRESETS)}, got {v!r}")
        unknown = [k for k, _ in pairs if k not in known]
        if unknown:
            raise ValueError(f"planner_overrides: unknown PlannerConfig fields "
                             f"{', '.join(unknown)}")
        for _, value in pairs:
            if not isinstance(value, (int, float, str, bool)) and value is not None:
                raise ValueError("planner_overrides: expected plain values (numbers, "
                                 "strings) so that the manifest can record them")
    return pairs


@dataclass(frozen=True)
class CampaignSpec:
    """The identity of a campaign: what ``resume`` checks.

    Parameters
    ----------
    n : int
        Number of encounters (indices ``0 .. n - 1``).
    seed : int
        Campaign seed.
    config : EncounterConfig
        Sampling settings.
    planner_overrides : tuple of (str, value) pairs
        :class:`splinecas.planner.PlannerConfig` fields set for every equipped run.
    """

    n: int
    seed: int
    config: EncounterConfig = field(default_factory=EncounterConfig)
    planner_overrides: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        for name in ("n", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not isinstance(self.config, EncounterConfig):
            raise ValueError(f"config: expected an EncounterConfig, got "
                             f"{type(self.config).__name__}")
        object.__setattr__(self, "planner_overrides", _check_overrides(self.planner_overrides))

    def manifest(self) -> dict[str, Any]:
        """The ``manifest.json`` mapping."""
        return {"format": MANIFEST_FORMAT, "kind": "splinecas-campaign", "source": "generator",
                "n": self.n,
                "seed": self.seed, "generator_version": GENERATOR_VERSION,
                "config": self.config.to_dict(),
                "planner_overrides": dict(self.planner_overrides),
                "splinecas_version": __version__}

    @classmethod
    def from_manifest(cls, data: Mapping[str, Any]) -> CampaignSpec:
        """The spec a manifest describes (its generator version must be this one's)."""
        if data.get("generator_version") != GENERATOR_VERSION:
            raise CampaignError(f"manifest: expected generator_version {GENERATOR_VERSION}, got "
                                f"{data.get('generator_version')!r}: this campaign was made by "
                                f"another version of the encounter generator")
        for key in ("n", "seed"):  # (as written: an integer; "2" is a damaged manifest)
            if not is_integer(data[key]):
                raise ValueError(f"{key}: expected an integer, got {data[key]!r}")
        return cls(data["n"], data["seed"], EncounterConfig.from_dict(data["config"]),
                   tuple(dict(data.get("planner_overrides") or {}).items()))

    def identity(self) -> dict[str, Any]:
        """What the summary reports about the campaign (no timing, no paths)."""
        return {"source": "generator", "n": self.n, "seed": self.seed,
                "generator_version": GENERATOR_VERSION, "condition": self.config.condition,
                "radius_m": self.config.radius_m,
                "family_weights": dict(self.config.family_weights),
                "planner_overrides": dict(self.planner_overrides)}

    def task(self, index: int) -> tuple[Callable[..., dict[str, Any]], tuple[Any, ...]]:
        """The function and arguments that compute row ``index`` (small and picklable)."""
        return evaluate_index, (self.seed, index, self.config, self.planner_overrides)

    def error_row(self, index: int, error: BaseException) -> dict[str, Any]:
        """Row ``index`` when its task itself failed (e.g. a Dask worker was killed)."""
        return error_row(index, error, id=encounter_id(index), seed=self.seed,
                         generator_version=GENERATOR_VERSION)

    def zone_radius_m(self, rows: Sequence[Mapping[str, Any]]) -> float:
        """The protection-zone radius drawn in the figures, m."""
        return self.config.radius_m

    def write_failures(self, rows: Sequence[Mapping[str, Any]], out_dir: Path) -> list[Path]:
        """Scenario files of the rows worth a second look (equipped LoS or an error)."""
        files = []
        worth = [r for r in rows if r["error"] or r["equipped_los"]][:MAX_FAILURE_FILES]
        for r in worth:
            with contextlib.suppress(Exception):       # a failure to regenerate is in `error`
                enc = campaign_encounter(self.seed, int(r["index"]), self.config)
                files.append(write_encounter(enc, out_dir / FAILURES_DIR / f"{enc.id}.yaml"))
        return files


SCENARIO_SUFFIXES = (".yaml", ".yml", ".json")
"""File endings of the scenario files a ``--scenarios DIR`` campaign flies."""


def scenario_files(directory: str | os.PathLike) -> tuple[str, ...]:
    """The scenario files directly in ``directory``, sorted by name.

    Parameters
    ----------
    directory : str or path-like
        The encounter set's folder (sub-folders are not searched, so a folder of recorded
        tracks next to the files is left alone).

    Returns
    -------
    tuple of str
        File names (not paths) ending in ``.yaml``, ``.yml`` or ``.json`` (any case), hidden
        files (a name starting with a dot) left out.

    Raises
    ------
    CampaignError
        If ``directory`` is not a folder or holds no scenario file.
    """
    root = Path(directory)
    if not root.is_dir():
        raise CampaignError(f"scenarios: expected a directory of scenario files, got "
                            f"{os.fspath(directory)!r}")
    # (hidden files skipped: an editor's backup, or macOS's ._x.yaml beside every x.yaml)
    names = tuple(sorted(p.name for p in root.iterdir()
                         if p.is_file() and p.suffix.lower() in SCENARIO_SUFFIXES
                         and not p.name.startswith(".")))
    if not names:
        raise CampaignError(f"scenarios: expected at least one .yaml, .yml or .json file in "
                            f"{os.fspath(directory)}")
    return names


def _support_files(root: Path, scenario_names: set[str]) -> tuple[tuple[str, str], ...]:
    """(relative path, SHA-256) of every file under ``root`` but its scenario files, sorted,
    hidden files and folders left out."""
    found = []
    try:
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(root)
            if (any(part.startswith(".") for part in rel.parts) or not path.is_file()
                    or (len(rel.parts) == 1 and rel.name in scenario_names)):
                continue
            found.append((rel.as_posix(), _recorded_digest(path)))
    except OSError as exc:
        raise CampaignError(f"scenarios: cannot read {exc.filename}: {exc.strerror}") from None
    return tuple(found)


def _file_digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


UNREADABLE = "unreadable"
"""What the manifest records instead of the SHA-256 of a file that could not be read (the
file's row is an error row saying why; a resume after it became readable sees it changed)."""


def _recorded_digest(path: Path) -> str:
    """The SHA-256 of ``path``, or :data:`UNREADABLE`: one file that cannot be read is one
    error row when it is flown, not the refusal of the whole set."""
    try:
        return _file_digest(path)
    except OSError:
        return UNREADABLE


@dataclass(frozen=True)
class ScenarioSetSpec:
    """A campaign over a user's own encounter set: every scenario file in a directory.

    Row ``i`` is the ``i``-th file by name. Each file is read and checked where its task runs;
    a file that is not a valid scenario is an error row naming the file, the key and what was
    expected (it never stops the campaign). The manifest records each file's name and SHA-256,
    so ``resume`` refuses a set that changed.

    Parameters
    ----------
    directory : str
        The folder (stored absolute).
    files : tuple of str
        File names in it, sorted (default: :func:`scenario_files`).
    planner_overrides : tuple of (str, value) pairs
        :class:`splinecas.planner.PlannerConfig` fields set for every equipped run.
    digests : tuple of str
        SHA-256 of each file (default: computed now; ``"unreadable"`` for a file that cannot
        be read, whose row is then an error row).
    support : tuple of (str, str) pairs, optional
        Every other file under the folder (its ``track_csv`` files, say) as (path relative to
        the folder, SHA-256), hidden ones left out (default: computed now); the manifest
        records them too, so that a resume refuses a set whose recorded tracks changed.
    """

    directory: str
    files: tuple[str, ...] = ()
    planner_overrides: tuple[tuple[str, Any], ...] = ()
    digests: tuple[str, ...] = ()
    support: tuple[tuple[str, str], ...] | None = None

    def __post_init__(self) -> None:
        root = Path(self.directory).resolve()
        object.__setattr__(self, "directory", str(root))
        files = tuple(self.files) or scenario_files(root)
        object.__setattr__(self, "files", files)
        if not self.digests:
            object.__setattr__(self, "digests",
                               tuple(_recorded_digest(root / name) for name in files))
        if len(self.digests) != len(files):
            raise ValueError("digests: expected one per file")
        if self.support is None:
            object.__setattr__(self, "support", _support_files(root, set(files)))
        object.__setattr__(self, "planner_overrides", _check_overrides(self.planner_overrides))

    @property
    def n(self) -> int:
        """Number of files (rows)."""
        return len(self.files)

    def manifest(self) -> dict[str, Any]:
        """The ``manifest.json`` mapping."""
        return {"format": MANIFEST_FORMAT, "kind": "splinecas-campaign", "source": "scenarios",
                "n": self.n, "scenarios_dir": self.directory,
                "files": [{"name": f, "sha256": d}
                          for f, d in zip(self.files, self.digests, strict=True)],
                "support_files": [{"name": f, "sha256": d} for f, d in self.support],
                "planner_overrides": dict(self.planner_overrides),
                "splinecas_version": __version__}

    @classmethod
    def from_manifest(cls, data: Mapping[str, Any]) -> ScenarioSetSpec:
        """The spec a manifest describes (the files as recorded, not as they are now)."""
        entries = list(data.get("files") or [])
        support = tuple((str(e["name"]), str(e["sha256"]))
                        for e in data.get("support_files") or [])
        return cls(str(data["scenarios_dir"]), tuple(str(e["name"]) for e in entries),
                   tuple(dict(data.get("planner_overrides") or {}).items()),
                   tuple(str(e["sha256"]) for e in entries), support)

    def identity(self) -> dict[str, Any]:
        """What the summary reports about the campaign."""
        return {"source": "scenarios", "n": self.n, "scenarios_dir": self.directory,
                "planner_overrides": dict(self.planner_overrides)}

    def task(self, index: int) -> tuple[Callable[..., dict[str, Any]], tuple[Any, ...]]:
        """The function and arguments that compute row ``index``."""
        return evaluate_file, (str(Path(self.directory) / self.files[index]), index,
                               self.directory, self.planner_overrides)

    def error_row(self, index: int, error: BaseException) -> dict[str, Any]:
        """Row ``index`` when its task itself failed."""
        name = self.files[index]
        return error_row(index, error, id=Path(name).stem, file=name, family="file")

    def zone_radius_m(self, rows: Sequence[Mapping[str, Any]]) -> float:
        """The most common zone radius of the rows (drawn in the figures), m."""
        from collections import Counter

        radii = Counter(float(r["radius_m"]) for r in rows if r.get("radius_m") is not None)
        return radii.most_common(1)[0][0] if radii else 150.0

    def write_failures(self, rows: Sequence[Mapping[str, Any]], out_dir: Path) -> list[Path]:
        """Nothing to write: the files worth a second look are the user's own (rows name them)."""
        return []


def _damaged(path: Any, why: str) -> CampaignError:
    return CampaignError(f"manifest: {path} is damaged ({why}); restore it from a copy, or "
                         f"move the folder aside and start the campaign again (its rows "
                         f"cannot be matched to a campaign without it)")


def load_spec(data: Mapping[str, Any], path: Any = MANIFEST_NAME
              ) -> CampaignSpec | ScenarioSetSpec:
    """The spec of a ``manifest.json`` of either kind of campaign.

    Parameters
    ----------
    data : mapping
        The manifest (:func:`read_manifest`).
    path : str or path-like, optional
        Where it was read (named in the message of a damaged one).

    Returns
    -------
    CampaignSpec or ScenarioSetSpec

    Raises
    ------
    CampaignError
        A manifest of another generator version, or a damaged one (a key missing or of
        the wrong kind).
    """
    if not isinstance(data, Mapping):
        raise _damaged(path, f"expected a JSON object, got a {type(data).__name__}")
    try:
        if data.get("source") == "scenarios":
            return ScenarioSetSpec.from_manifest(data)
        return CampaignSpec.from_manifest(data)
    except CampaignError:
        raise
    except KeyError as exc:
        raise _damaged(path, f"no {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise _damaged(path, " ".join(str(exc).split())) from None


def _manifest_differences(found: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    keys = ("source", "n", "seed", "generator_version", "config", "scenarios_dir", "files",
            "support_files", "planner_overrides")
    diffs = []
    for key in keys:
        a, b = found.get(key), wanted.get(key)
        if key == "source":
            a, b = a or "generator", b or "generator"
        if key == "config" and isinstance(a, Mapping) and isinstance(b, Mapping):
            # a manifest written before a setting existed meant its default
            a = {**EncounterConfig().to_dict(), **a}
            diffs += [f"config.{k}: {a.get(k)!r} in DIR, {b.get(k)!r} asked"
                      for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        elif key == "support_files" and a is None:
            continue  # (a manifest written before they were recorded)
        elif key == "planner_overrides" and a != b:
            # (a manifest written before a default value was left out recorded it)
            with contextlib.suppress(ValueError, TypeError, AttributeError):
                a = dict(_check_overrides(a or {}))
            if a != b:
                diffs.append(f"{key}: {a!r} in DIR, {b!r} asked")
        elif key in ("files", "support_files") and isinstance(a, list) and isinstance(b, list):
            old = {e.get("name"): e.get("sha256") for e in a if isinstance(e, Mapping)}
            new = {e.get("name"): e.get("sha256") for e in b if isinstance(e, Mapping)}
            changed = sorted(name for name in set(old) | set(new)
                             if old.get(name) != new.get(name))
            if changed:
                shown = ", ".join(str(c) for c in changed[:5])
                what = "files" if key == "files" else "other files in the folder (tracks)"
                diffs.append(f"{what}: {len(changed)} added, removed or edited since the "
                             f"campaign started ({shown}{', ...' if len(changed) > 5 else ''})")
        elif a != b:
            diffs.append(f"{key}: {a!r} in DIR, {b!r} asked")
    return diffs


def read_manifest(out_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The campaign's ``manifest.json``, or None when the directory holds none.

    Parameters
    ----------
    out_dir : str or path-like
        The campaign directory.

    Returns
    -------
    dict or None
    """
    path = Path(out_dir) / MANIFEST_NAME
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"manifest: cannot read {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _damaged(path, f"not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise _damaged(path, f"expected a JSON object, got a {type(data).__name__}")
    if data.get("kind") != "splinecas-campaign":
        raise _damaged(path, f"expected kind 'splinecas-campaign', got {data.get('kind')!r}")
    return data


def _write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# Parquet rows

def _require(module: str, what: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise CampaignError(f"{what} needs the optional package {module.split('.')[0]}; "
                            f"install it with: pip install 'splinecas[campaign]'") from None


def arrow_schema() -> Any:
    """The pyarrow schema of a row (:data:`ROW_COLUMNS`)."""
    pa = _require("pyarrow", "writing campaign rows")
    kinds = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    return pa.schema([pa.field(name, kinds[kind]) for name, kind in ROW_COLUMNS])


def _part_files(out_dir: Path) -> list[Path]:
    rows = out_dir / ROWS_DIR
    if not rows.is_dir():
        return []
    return sorted(p for p in rows.iterdir() if p.name.startswith("part-")
                  and p.name.endswith(".parquet"))


def read_rows(out_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Every row saved in a campaign directory, sorted by index, each index once.

    Parameters
    ----------
    out_dir : str or path-like
        The campaign directory.

    Returns
    -------
    list of dict
        Rows (:data:`ROW_COLUMNS`); should an index occur in several parts, the first part
        (by name) wins.
    """
    ds = _require("pyarrow.dataset", "reading campaign rows")
    paths = [str(p) for p in _part_files(Path(out_dir))]
    if not paths:
        return []
    names = [name for name, _ in ROW_COLUMNS]
    # every part in one scan (one file at a time cost about 3 ms a part: a 10,000-encounter
    # campaign writes 50-300 of them, and a campaign's end reads them all), in the order of
    # the parts and of the rows in each, which the fragment and batch indices give
    order = ["__fragment_index", "__batch_index"]
    try:
        table = ds.dataset(paths, format="parquet", schema=arrow_schema()).to_table(
            columns=names + order)
    except (OSError, ValueError) as exc:          # (pyarrow's errors are one or the other)
        raise _damaged_part(paths, names, exc) from None
    columns = table.to_pydict()
    fragment, batch, index = columns[order[0]], columns[order[1]], columns["index"]
    first: dict[int, int] = {}
    for r in sorted(range(table.num_rows), key=lambda r: (fragment[r], batch[r])):
        first.setdefault(int(index[r]), r)  # (sorted is stable: row order within a batch)
    return [{name: columns[name][first[i]] for name in names} for i in sorted(first)]


def _damaged_part(paths: Sequence[str], names: Sequence[str],
                  error: BaseException) -> CampaignError:
    """The error naming the first part of ``paths`` that cannot be read as rows (each part
    read on its own, as they are all read together), and what to do."""
    import pyarrow.dataset as ds

    bad, why = paths[0], error
    for path in paths:
        try:
            ds.dataset([path], format="parquet", schema=arrow_schema()).to_table(columns=names)
        except (OSError, ValueError) as exc:
            bad, why = path, exc
            break
    return CampaignError(
        f"rows: {bad} is damaged ({' '.join(str(why).split())[:200]}); rename it to "
        f"{Path(bad).name}.damaged (or delete it) and continue with --resume: the encounters "
        f"it held are flown again")


class _PartWriter:
    """Buffers rows and writes them as Parquet parts (temporary file, then rename)."""

    def __init__(self, out_dir: Path, batch_rows: int, flush_s: float) -> None:
        self._dir = out_dir / ROWS_DIR
        self._dir.mkdir(parents=True, exist_ok=True)
        for stale in self._dir.glob(".part-*.tmp"):         # left by a killed run
            stale.unlink(missing_ok=True)
        self._session = f"{datetime.now(UTC):%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:6]}"
        self._seq = 0
        self._rows: list[dict[str, Any]] = []
        self._batch = batch_rows
        self._flush_s = flush_s
        self._last = time.monotonic()
        self._schema = arrow_schema()
        self.written = 0

    def add(self, row: dict[str, Any]) -> None:
        self._rows.append(row)
        if len(self._rows) >= self._batch:
            self.flush()

    def maybe_flush(self) -> None:
        if self._rows and time.monotonic() - self._last >= self._flush_s:
            self.flush()

    def flush(self) -> None:
        self._last = time.monotonic()
        if not self._rows:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self._rows, schema=self._schema)
        name = f"part-{self._session}-{self._seq:05d}.parquet"
        tmp = self._dir / f".{name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self._dir / name)
        self._seq += 1
        self.written += len(self._rows)
        self._rows = []


# --------------------------------------------------------------------------------------------
# progress

def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--:--"
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class ProgressLine:
    """A one-line progress report on a stream: done/total, rate, elapsed and time left.

    On a terminal the line is redrawn in place (at most every ``interval_s``); elsewhere (a log
    file) a full line is printed every ``log_interval_s``.

    Parameters
    ----------
    total : int
        Encounters in the campaign.
    done : int
        Encounters already done before this run (a resume).
    stream : file-like, optional
        Where to write (e.g. ``sys.stderr``); None disables the report.
    interval_s : float, optional
        Smallest time between redraws on a terminal, s.
    log_interval_s : float, optional
        Time between lines when the stream is not a terminal, s.
    """

    def __init__(self, total: int, done: int = 0, stream: IO[str] | None = None, *,
                 interval_s: float = 0.25, log_interval_s: float = 30.0) -> None:
        self.total = total
        self.done = done
        self._start_done = done
        self._stream = stream
        try:
            self._tty = bool(stream is not None and stream.isatty())
        except (AttributeError, ValueError):
            self._tty = False
        self._interval = interval_s if self._tty else log_interval_s
        self._t0 = time.monotonic()
        self._last = -math.inf
        self.los = [0, 0]
        self.errors = 0
        self._drawn = False

    def text(self) -> str:
        """The current line."""
        elapsed = time.monotonic() - self._t0
        new = self.done - self._start_done
        rate = new / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        pct = 100.0 * self.done / self.total if self.total else 100.0
        return (f"campaign: {self.done}/{self.total} ({pct:.1f}%) | {rate:.2f} enc/s | elapsed "
                f"{_clock(elapsed)} | ETA {_clock(left)} | LoS equipped {self.los[0]} "
                f"unequipped {self.los[1]} | errors {self.errors}")

    def update(self, row: Mapping[str, Any] | None = None, *, force: bool = False) -> None:
        """Count a finished row and redraw if it is time."""
        if row is not None:
            self.done += 1
            self.los[0] += bool(row.get("equipped_los"))
            self.los[1] += bool(row.get("unequipped_los"))
            self.errors += bool(row.get("error"))
        if self._stream is None:
            return
        now = time.monotonic()
        if not force and now - self._last < self._interval:
            return
        self._last = now
        if self._tty:
            self._stream.write("\r" + self.text() + "\x1b[K")
            self._drawn = True
        else:
            self._stream.write(self.text() + "\n")
        self._stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        if self._stream is None:
            return
        self.update(force=True)
        if self._tty and self._drawn:
            self._stream.write("\n")
            self._stream.flush()


# --------------------------------------------------------------------------------------------
# executors: one windowed loop over anything with concurrent.futures' submit()

def die_with_parent() -> None:
    """In a worker process: end when the process that started it ends, however it ends.

    A parent killed with ``kill -9`` (which the docs suggest before ``--resume``) left its
    workers running, 230 MB each, indefinitely. On Linux the kernel sends this process
    SIGTERM when its parent exits (``prctl(PR_SET_PDEATHSIG)``); elsewhere nothing is done."""
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # (the parent ended before the request was made)
        os._exit(1)


def _worker_init() -> None:
    """Local worker set-up: end with the parent (:func:`die_with_parent`); leave Ctrl-C to
    the parent, which stops the pool itself; load the kernels and keep the objects loaded so
    far out of the garbage collector's passes (:func:`splinecas.kernels.load_long_lived`). A
    kernel that fails to load is left to the encounters, whose rows then carry the error as
    before."""
    import signal

    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .. import kernels

    kernels.load_long_lived("planner", "tracking")


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Child processes start with one BLAS/OpenMP thread each (one encounter per core)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    for key in _THREAD_VARIABLES:
        os.environ.setdefault(key, "1")
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def default_workers() -> int:
    """The local cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                          # not on Linux
        return max(1, os.cpu_count() or 1)


class InlineExecutor(concurrent.futures.Executor):
    """An executor that runs each task in the calling process when it is submitted.

    It gives the in-process campaign (``workers=0``) the same ``submit`` / future interface as
    a process pool or a Dask cluster, so one loop (:func:`drive`) serves all three.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any
               ) -> concurrent.futures.Future:
        """Run ``fn(*args, **kwargs)`` now; return a finished future holding its outcome."""
        future: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:            # stored like a pool would; KeyboardInterrupt too
            if not isinstance(exc, Exception):
                raise
            future.set_exception(exc)
        return future


@dataclass(frozen=True)
class ExecutorHandle:
    """An open executor and how the campaign describes it.

    Parameters
    ----------
    executor : concurrent.futures.Executor
        Anything with ``submit(fn, *args)`` returning ``concurrent.futures.Future`` objects.
    kind : str
        ``"serial"``, ``"processes"`` or ``"dask"`` (recorded in ``sessions.jsonl``).
    workers : int
        Parallel slots (processes or Dask worker threads; 0 in-process).
    window : int
        Tasks kept in flight (a few per slot: enough to keep every slot busy, few enough that a
        stop is prompt).
    """

    executor: Any
    kind: str
    workers: int
    window: int


@contextlib.contextmanager
def open_executor(workers: int, scheduler: Any = None) -> Iterator[ExecutorHandle]:
    """The executor a campaign runs on: in-process, local processes or a Dask cluster.

    Parameters
    ----------
    workers : int
        Local worker processes; 0 runs every task in this process. Ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or scheduler file (connected here and closed at the end), or
        a connected client (left open): tasks go to that cluster through
        ``distributed.Client.get_executor()``.

    Yields
    ------
    ExecutorHandle
        Shut down (pending tasks cancelled) when the block ends.
    """
    if scheduler is not None:
        client = _dask_client(scheduler) if isinstance(scheduler, str) else scheduler
        try:
            threads = sum(client.nthreads().values()) or 1
            executor = client.get_executor(pure=False)
            yield ExecutorHandle(executor, "dask", threads, max(4 * threads, 16))
        finally:
            if client is not scheduler:
                client.close()
        return
    if workers == 0:
        yield ExecutorHandle(InlineExecutor(), "serial", 0, 1)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with _single_threaded_children():
        pool = ProcessPoolExecutor(max_workers=workers,
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init)
        try:
            yield ExecutorHandle(pool, "processes", workers, max(2 * workers, 4))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def drive(handle: ExecutorHandle, todo: Iterable[int], spec: Any,
          sink: Callable[[dict[str, Any]], bool], tick: Callable[[], None],
          poll_s: float = 0.5) -> None:
    """Run the tasks of ``todo`` on an executor, at most ``handle.window`` in flight.

    Parameters
    ----------
    handle : ExecutorHandle
        Where the tasks run (:func:`open_executor`).
    todo : iterable of int
        Row indices to compute.
    spec : CampaignSpec or ScenarioSetSpec
        Gives each index's task (``spec.task(index)``) and the row of a task whose future
        failed (``spec.error_row(index, exc)``: a dead Dask worker, an unpicklable result).
    sink : callable
        Receives each finished row, in completion order; returning False stops the run.
    tick : callable
        Called after every wait (at least every ``poll_s``): flushing, progress.
    poll_s : float, optional
        Longest wait for a finished task before ``tick`` runs, s.

    Raises
    ------
    WorkerDiedError
        A local worker process died (the pool is broken; the rows finished are kept).
    """
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = iter(todo)
    inflight: dict[concurrent.futures.Future, int] = {}

    def refill() -> None:
        while len(inflight) < handle.window:
            index = next(pending, None)
            if index is None:
                return
            fn, args = spec.task(index)
            inflight[handle.executor.submit(fn, *args)] = index

    try:
        refill()
        while inflight:
            done, _ = wait(list(inflight), timeout=poll_s, return_when=FIRST_COMPLETED)
            for fut in done:
                index = inflight.pop(fut)
                try:
                    row = fut.result()
                except BrokenProcessPool:
                    raise WorkerDiedError("a local worker process died (out of memory?); the "
                                          "rows finished so far are saved: rerun with "
                                          "--resume") from None
                except Exception as exc:          # e.g. KilledWorker: recorded, not lost
                    row = spec.error_row(index, exc)
                if not sink(row):
                    return
            tick()
            refill()
    finally:
        for fut in inflight:
            fut.cancel()


SCHEDULER_TIMEOUT_S = 30.0
"""Longest wait for a Dask scheduler to answer, s (connection and first reply together)."""


class SchedulerError(CampaignError):
    """A ``scheduler`` that is not a reachable Dask scheduler (its message starts with
    ``scheduler:``)."""


def _scheduler_address(scheduler: str) -> str:
    """The address a ``scheduler`` argument names: itself, or the ``address`` of the scheduler
    file it is the path of; SchedulerError when it is neither a valid address nor a readable
    scheduler file."""
    from distributed.comm.addressing import parse_address, parse_host_port

    if os.path.isfile(scheduler):
        try:
            address = json.loads(Path(scheduler).read_text(encoding="utf-8"))["address"]
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise SchedulerError(f"scheduler: expected a Dask scheduler file (JSON with an "
                                 f"address) in {scheduler}: {type(exc).__name__}: {exc}"
                                 ) from None
        if not isinstance(address, str):
            raise SchedulerError(f"scheduler: expected an address string in the scheduler "
                                 f"file {scheduler}, got {address!r}")
    else:
        address = scheduler
    expected = (f"expected an address such as tcp://host:8786 or the path of a scheduler "
                f"file, got {scheduler!r}")
    scheme, location = parse_address(address)
    if "://" not in address and ("/" in address or os.sep in address or ":" not in address):
        raise SchedulerError(f"scheduler: {expected} (no such file)")
    if scheme in ("tcp", "tls", "ws", "wss"):
        try:
            parse_host_port(location)
        except ValueError as exc:
            raise SchedulerError(f"scheduler: {expected} ({exc})") from None
    return address


async def _probe_scheduler(address: str, timeout_s: float) -> None:
    """Connect to ``address`` and ask who it is; raises unless a Dask scheduler answers."""
    from distributed.comm import connect
    from distributed.security import Security

    comm = await connect(address, timeout=timeout_s,
                         **Security().get_connection_args("client"))
    try:
        await comm.write({"op": "identity"})
        reply = await comm.read()
    finally:
        comm.abort()
    if not isinstance(reply, Mapping) or reply.get("type") != "Scheduler":
        kind = reply.get("type") if isinstance(reply, Mapping) else type(reply).__name__
        raise OSError(f"it answered as {kind!r}, not as a scheduler")


def _dask_client(scheduler: str, timeout_s: float | None = None) -> Any:
    """A ``distributed.Client`` of the scheduler ``scheduler`` names (an address or a
    scheduler file), within ``timeout_s`` (default :data:`SCHEDULER_TIMEOUT_S`) s.

    The address is first asked who it is, with one deadline over connecting and the reply:
    ``Client`` bounds only the connection, and a server that accepts it but does not speak
    Dask's protocol (a web server, the scheduler's dashboard port) held it forever or sent
    bytes read as frame lengths of exabytes."""
    import asyncio

    distributed = _require("distributed", "--scheduler")
    timeout = SCHEDULER_TIMEOUT_S if timeout_s is None else float(timeout_s)
    address = _scheduler_address(scheduler)
    shown = address if address == scheduler else f"{address} (from {scheduler})"
    try:
        asyncio.run(asyncio.wait_for(_probe_scheduler(address, timeout), timeout))
    except TimeoutError:
        raise SchedulerError(f"scheduler: no answer from a Dask scheduler at {shown} within "
                             f"{timeout:g} s (is it the scheduler's port, not its "
                             f"dashboard's?)") from None
    except Exception as exc:   # refused, closed, or bytes that are not Dask's protocol
        raise SchedulerError(f"scheduler: cannot connect to a Dask scheduler at {shown} "
                             f"({type(exc).__name__}: {' '.join(str(exc).split())})"
                             ) from None
    try:
        return distributed.Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"scheduler: cannot connect to the Dask scheduler at {shown} "
                             f"({type(exc).__name__}: {exc})") from None


# --------------------------------------------------------------------------------------------
# the campaign

@dataclass(frozen=True)
class CampaignResult:
    """What :func:`run_campaign` did.

    Parameters
    ----------
    out_dir : Path
        The campaign directory.
    complete : bool
        Every index ``0 .. n - 1`` has a row (and the summary was written).
    rows_before : int
        Rows already saved when this run started.
    rows_added : int
        Rows this run added.
    summary : dict or None
        The summary written (None when not complete).
    files : tuple of Path
        Files written at the end (summary, consolidated rows, figures, failure scenarios).
    """

    out_dir: Path
    complete: bool
    rows_before: int
    rows_added: int
    summary: dict[str, Any] | None
    files: tuple[Path, ...] = ()


def _prepare(out_dir: Path, spec: CampaignSpec | ScenarioSetSpec, resume: bool) -> set[int]:
    wanted = spec.manifest()
    found = read_manifest(out_dir)
    if found is None:
        if _part_files(out_dir):
            raise CampaignError(f"out: {out_dir} holds campaign rows but no {MANIFEST_NAME}; "
                                "choose another directory")
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_json_atomic(out_dir / MANIFEST_NAME, wanted)
        return set()
    if not resume:
        raise CampaignError(f"out: {out_dir} already holds a campaign; pass --resume to "
                            "continue it, or choose another directory")
    load_spec(found, out_dir / MANIFEST_NAME)        # (a damaged one is said so, not diffed)
    diffs = _manifest_differences(found, wanted)
    grows = isinstance(spec, CampaignSpec) and isinstance(found.get("n"), int) and \
        spec.n > found["n"] and diffs == [f"n: {found['n']!r} in DIR, {spec.n!r} asked"]
    if grows:
        # encounter i does not depend on n: a larger n extends the campaign
        _write_json_atomic(out_dir / MANIFEST_NAME, wanted)
    elif diffs:
        raise CampaignError(f"resume: the campaign in {out_dir} is not the one asked for ("
                            + "; ".join(diffs) + ")")
    done = {int(r["index"]) for r in read_rows(out_dir)}
    stray = sorted(i for i in done if not 0 <= i < spec.n)
    if stray:
        raise CampaignError(f"resume: {out_dir} holds rows outside 0..{spec.n - 1} "
                            f"(e.g. {stray[0]})")
    return done


LOCK_GRACE_S = 5.0
"""A lock file without a readable process id younger than this (s) is held: a process is
creating it (where hard links are not available, a lock exists for a moment before its pid is
written)."""


def _lock_holder(lock: Path) -> int | None:
    """The pid holding ``lock`` (-1: one being created), or None when the lock is stale (its
    process no longer runs, or it has no pid and is older than :data:`LOCK_GRACE_S`)."""
    try:
        text = lock.read_text(encoding="utf-8").strip()
        age = time.time() - lock.stat().st_mtime
    except FileNotFoundError:
        return None
    except OSError:
        text, age = "", 0.0
    pid = int(text) if text.isdigit() else 0
    if pid > 0:
        return pid if _alive(pid) else None
    return -1 if age < LOCK_GRACE_S else None


def _place_lock(lock: Path) -> bool:
    """Create ``lock`` holding this process's id, in one step: the pid goes to a temporary file
    that is then hard-linked as the lock (which fails if one exists), so a lock is never seen
    empty. Returns False when a lock exists."""
    tmp = lock.with_name(f"{lock.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(str(os.getpid()), encoding="utf-8")
    try:
        os.link(tmp, lock)
        return True
    except FileExistsError:
        return False
    except OSError:               # no hard links here: create, then write (see LOCK_GRACE_S)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(str(os.getpid()))
        return True
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _directory_lock(out_dir: Path) -> Iterator[None]:
    """One campaign process per directory at a time (a second one would repeat encounters)."""
    lock = out_dir / ".lock"
    for _ in range(3):
        if _place_lock(lock):
            break
        holder = _lock_holder(lock)
        if holder is not None:
            which = "starting" if holder < 0 else f"pid {holder}"
            raise CampaignError(f"out: {out_dir} is being written by another campaign "
                                f"process ({which}); wait for it or stop it")
        # left by a process that no longer runs: moved aside first, so that of two processes
        # taking it over only one removes it, and a lock placed meanwhile is put back
        aside = lock.with_name(f"{lock.name}.{uuid.uuid4().hex[:8]}.stale")
        try:
            os.rename(lock, aside)
        except FileNotFoundError:
            continue
        if _lock_holder(aside) is not None:
            with contextlib.suppress(OSError):
                os.link(aside, lock)
            aside.unlink(missing_ok=True)
            raise CampaignError(f"out: {out_dir} is being written by another campaign "
                                f"process; wait for it or stop it")
        aside.unlink(missing_ok=True)
    else:
        raise CampaignError(f"out: cannot lock {out_dir}")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _append_session(out_dir: Path, record: Mapping[str, Any]) -> None:
    with (out_dir / SESSIONS_NAME).open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(round_floats(dict(record), 3)) + "\n")


def _read_sessions(out_dir: Path) -> list[dict[str, Any]]:
    path = out_dir / SESSIONS_NAME
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(line))
    return out


def _timing(rows: Sequence[Mapping[str, Any]], sessions: Sequence[Mapping[str, Any]]
            ) -> dict[str, Any]:
    wall = [r["wall_s"] for r in rows]
    total_wall = sum(float(s.get("wall_s") or 0.0) for s in sessions)
    last = sessions[-1] if sessions else {}
    rate = (last.get("rows_added") or 0) / last["wall_s"] if last.get("wall_s") else None
    return round_floats({
        "sessions": len(sessions),
        "campaign_wall_s": total_wall,
        "last_session": {"wall_s": last.get("wall_s"), "rows_added": last.get("rows_added"),
                         "workers": last.get("workers"), "executor": last.get("executor"),
                         "encounters_per_s": rate,
                         "projected_wall_s_for_10000": 1e4 / rate if rate else None},
        "encounter_wall_s": quantiles(wall),
        "encounter_wall_s_sum": float(sum(w for w in wall if w is not None)),
        "solve_ms_p50": quantiles(r["solve_ms_p50"] for r in rows),
        "solve_ms_max": quantiles(r["solve_ms_max"] for r in rows),
        "columns": list(TIMING_COLUMNS),
    }, 4)


def _finish(out_dir: Path, spec: CampaignSpec | ScenarioSetSpec, plots: bool, export: bool,
            rows: list[dict[str, Any]]) -> tuple[dict[str, Any], list[Path]]:
    """The complete campaign's summary, consolidated rows and figures from its ``rows``
    (:func:`read_rows` of ``out_dir``)."""
    pa = _require("pyarrow", "writing campaign rows")
    pq = _require("pyarrow.parquet", "writing campaign rows")
    summary = summarize_rows(rows, campaign=spec.identity())
    summary["timing"] = _timing(rows, _read_sessions(out_dir))
    files = []
    path = out_dir / SUMMARY_NAME
    _write_json_atomic(path, summary)
    files.append(path)
    consolidated = out_dir / CONSOLIDATED_NAME
    tmp = out_dir / f".{CONSOLIDATED_NAME}.tmp"
    pq.write_table(pa.Table.from_pylist(rows, schema=arrow_schema()), tmp)
    os.replace(tmp, consolidated)
    files.append(consolidated)
    if plots:
        from .plotting import write_campaign_figures

        files += write_campaign_figures(rows, out_dir / FIGURES_DIR, spec.zone_radius_m(rows))
    if export:
        files += spec.write_failures(rows, out_dir)
    return summary, files


def run_campaign(out_dir: str | os.PathLike, spec: CampaignSpec | ScenarioSetSpec, *,
                 workers: int | None = None, scheduler: str | None = None,
                 resume: bool = False, batch_rows: int = 200,
                 flush_s: float = 5.0, stop_after: int | None = None,
                 progress: IO[str] | None = None, plots: bool = True,
                 export_failures: bool = True) -> CampaignResult:
    """Run (or continue) a campaign into ``out_dir``.

    Parameters
    ----------
    out_dir : str or path-like
        Campaign directory (created if needed; see the module notes for its layout).
    spec : CampaignSpec or ScenarioSetSpec
        The campaign: generated encounters, or every scenario file of a directory.
    workers : int, optional
        Local worker processes (default: the local cores); 0 runs in this process. Ignored
        with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) or the path of its scheduler
        file; the encounters then run on that cluster's workers.
    resume : bool, optional
        Continue the campaign saved in ``out_dir``: its manifest must match ``spec``; encounters
        with a saved row are skipped. Without it a directory holding a campaign is refused.
    batch_rows : int, optional
        Rows per Parquet part (at most).
    flush_s : float, optional
        Longest time a finished row waits in memory before it is written, s.
    stop_after : int, optional
        Stop after this many new rows (a controlled interruption, for tests and trials).
    progress : file-like, optional
        Stream for the progress line (None: no progress).
    plots : bool, optional
        Draw the figures when the campaign is complete.
    export_failures : bool, optional
        Write the scenarios of the encounters with an equipped loss of separation or an error.

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignError
        A directory holding another campaign, a missing optional package, an unreachable
        scheduler, a dead worker process.
    """
    if not isinstance(spec, (CampaignSpec, ScenarioSetSpec)):
        raise ValueError(f"spec: expected a CampaignSpec or a ScenarioSetSpec, got "
                         f"{type(spec).__name__}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 0):
        raise ValueError(f"workers: expected a non-negative integer, got {workers!r}")
    if stop_after is not None and (not isinstance(stop_after, int) or stop_after < 0):
        raise ValueError(f"stop_after: expected a non-negative integer, got {stop_after!r}")
    if not isinstance(batch_rows, int) or batch_rows < 1:
        raise ValueError(f"batch_rows: expected a positive integer, got {batch_rows!r}")
    if not (isinstance(flush_s, (int, float)) and flush_s >= 0):
        raise ValueError(f"flush_s: expected a non-negative number, got {flush_s!r}")
    arrow_schema()                                   # fail early without pyarrow
    # the scheduler is reached before DIR is touched: one that is not there leaves no
    # manifest behind to be refused by the next run
    client = _dask_client(scheduler) if scheduler is not None else None
    try:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with _directory_lock(out):
            return _run_locked(out, spec, workers, client, resume, batch_rows, flush_s,
                               stop_after, progress, plots, export_failures)
    finally:
        if client is not None:
            client.close()


def _run_locked(out: Path, spec: CampaignSpec | ScenarioSetSpec, workers: int | None,
                scheduler: Any, resume: bool, batch_rows: int, flush_s: float,
                stop_after: int | None, progress: IO[str] | None, plots: bool,
                export_failures: bool) -> CampaignResult:
    done = _prepare(out, spec, resume)
    todo = [i for i in range(spec.n) if i not in done]
    n_workers = default_workers() if workers is None else workers
    writer = _PartWriter(out, batch_rows, flush_s)
    bar = ProgressLine(spec.n, len(done), progress)
    added = 0
    started = time.monotonic()
    session: dict[str, Any] = {"started": datetime.now(UTC).isoformat(timespec="seconds"),
                               "executor": "dask" if scheduler is not None else
                               ("serial" if n_workers == 0 else "processes"),
                               "workers": None if scheduler is not None else n_workers,
                               "rows_before": len(done)}

    def sink(row: dict[str, Any]) -> bool:
        nonlocal added
        writer.add(row)
        added += 1
        bar.update(row)
        return stop_after is None or added < stop_after

    def tick() -> None:
        writer.maybe_flush()
        bar.update()

    try:
        if stop_after != 0 and todo:
            with open_executor(n_workers, scheduler) as handle:
                session["workers"] = handle.workers
                drive(handle, todo, spec, sink, tick)
    finally:
        writer.flush()
        bar.close()
        session.update({"wall_s": time.monotonic() - started, "rows_added": writer.written})
        _append_session(out, session)
    rows = read_rows(out) if len(done) + added >= spec.n else []
    if len(rows) != spec.n:  # (read_rows gives each index once)
        return CampaignResult(out, False, len(done), added, None)
    summary, files = _finish(out, spec, plots, export_failures, rows)
    return CampaignResult(out, True, len(done), added, summary, tuple(files))
