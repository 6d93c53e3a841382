"""Fly one encounter set with several methods and measure every run the same way.

Methods (row names):

``none``        no avoidance: the reference flown exactly (``reference.sample(t)``), as the
                campaigns' *unequipped* track;
``splinecas``   :func:`splinecas.simulation.simulate` with the scenario's planner settings;
``splinecas-2s`` the same replanning every 2 s instead of the scenario's ``replan_s`` (not in
                the default set: five times the compute);
``paper``       the same with the paper's configuration: degree-6 Bezier basis
                (``PlannerConfig(basis="bezier", degree=6, control_points=7)``) and the
                paper's long-range penalty shapes (:meth:`splinecas.cost.CostConfig.long_range`);
``mvp``, ``eby``, ``ssd``  BlueSky's detection + resolution (:mod:`.bluesky_peers`) in the
                peer loop (:mod:`.loop`);
``geometric``   the floor (:class:`splinecas.compare.methods.GeometricAvoidance`) in the peer
                loop.

Every run is measured against the same truth (the obstacles' true paths, :func:`truth_paths`:
manoeuvres and recorded tracks included), as the campaigns do
(:func:`splinecas.campaign.evaluate.separation_metrics`, :func:`splinecas.metrics.compute_metrics`):

``los``, ``nmac``                  loss of separation (inside a zone) and NMAC (500 ft / 100 ft);
``min_distance_m``                 smallest distance to an obstacle's centre;
``unequipped_min_distance_m``      the same for the ``none`` track (the *unavoided miss*);
``max_deviation_m``                largest distance from the route (``max_cross_track_m``);
``extra_distance_m``               distance flown over the ground minus the reference's over
                                   the same time (in wind: the integral of the ground speed,
                                   air velocity plus wind);
``return_s``                       time from the last unequipped closest approach until the
                                   aircraft is back within :data:`RETURN_TOLERANCE_M` of the
                                   route for good (0 if it never left or was back before;
                                   None if it is not back by the end of the run);
``manoeuvred``                     ``max_deviation_m`` above :data:`MANOEUVRE_THRESHOLD_M`;
``decision_ms_p50`` / ``_max``     wall time of the method's decisions (a splinecas replan; a
                                   peer's ``decide``: detection + resolution), ms.

The *unnecessary-manoeuvre rate* is the share of encounters whose unavoided miss exceeds
:data:`UNNECESSARY_MISS_M` (500 m) in which the method manoeuvred.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..campaign.encounters import EncounterConfig, campaign_encounter
from ..campaign.evaluate import TruthTrack, separation_metrics
from ..campaign.stats import quantiles, rate, risk_ratio
from ..metrics import json_ready

__all__ = [
    "ALL_METHODS",
    "DEFAULT_METHODS",
    "MANOEUVRE_THRESHOLD_M",
    "RETURN_TOLERANCE_M",
    "UNNECESSARY_MISS_M",
    "CompareSpec",
    "compare_config",
    "evaluate_chunk",
    "measure_track",
    "median_ci",
    "run_compare",
    "summarize",
    "truth_paths",
]

ALL_METHODS = ("none", "splinecas", "splinecas-2s", "paper", "mvp", "eby", "ssd", "geometric")
"""Every method name :func:`run_compare` knows."""

DEFAULT_METHODS = ("none", "splinecas", "paper", "mvp", "eby", "ssd", "geometric")
"""The methods flown by default."""

PEER_METHODS = ("mvp", "eby", "ssd", "geometric")
"""Methods flown by the peer loop."""

MANOEUVRE_THRESHOLD_M = 10.0
"""A run *manoeuvred* when it left the route by more than this, m."""

RETURN_TOLERANCE_M = 10.0
"""Back on the route: within this distance of it, m."""

UNNECESSARY_MISS_M = 500.0
"""An encounter needs no manoeuvre when the unavoided miss exceeds this, m."""


def compare_config(**changes: Any) -> EncounterConfig:
    """The default encounter configuration of a comparison.

    The campaign generator's defaults except ``horizontal_miss_m = (0, 600)`` (campaigns:
    0-300 m), so that about a sixth of the single-intruder encounters miss by more than
    500 m unavoided (the unnecessary-manoeuvre rate has a denominator) while about a quarter
    still lose separation unavoided. ``changes`` sets
    other :class:`~splinecas.campaign.encounters.EncounterConfig` fields.
    """
    values: dict[str, Any] = {"horizontal_miss_m": (0.0, 600.0)}
    values.update(changes)
    return EncounterConfig(**values)


@dataclass(frozen=True)
class CompareSpec:
    """What to compare.

    Parameters
    ----------
    methods : tuple of str
        Method names (:data:`ALL_METHODS`).
    n : int
        Generated encounters (ignored with ``scenario_paths``).
    seed : int
        Campaign seed of the generated encounters.
    config : EncounterConfig
        Generator settings.
    scenario_paths : tuple of str
        Scenario files to fly instead of generated encounters.
    decision_s : float
        Peers' decision period, s.
    lookahead_s : float
        BlueSky's detection look-ahead, s.
    geometric_lookahead_s : float
        The geometric floor's time-to-closest-approach trigger, s.
    """

    methods: tuple[str, ...] = DEFAULT_METHODS
    n: int = 200
    seed: int = 1
    config: EncounterConfig = field(default_factory=compare_config)
    scenario_paths: tuple[str, ...] = ()
    decision_s: float = 1.0
    lookahead_s: float = 60.0
    geometric_lookahead_s: float = 30.0

    def __post_init__(self) -> None:
        bad = [m for m in self.methods if m not in ALL_METHODS]
        if bad or not self.methods:
            raise ValueError(f"methods: expected names among {', '.join(ALL_METHODS)}, got "
                             f"{','.join(self.methods) or 'none at all'}")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"methods: expected each name once, got {','.join(self.methods)}")
        if not self.scenario_paths and any(m in PEER_METHODS for m in self.methods):
            # (the generated encounters' step is known now; a file's is checked in its rows)
            from .loop import decision_problem

            if problem := decision_problem(self.decision_s, self.config.planner.step_s):
                raise ValueError(f"decision_s: {problem}")

    @property
    def size(self) -> int:
        """Number of encounters."""
        return len(self.scenario_paths) if self.scenario_paths else self.n

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (for ``compare.json``)."""
        return {"methods": list(self.methods), "n": self.size, "seed": self.seed,
                "config": None if self.scenario_paths else self.config.to_dict(),
                "scenarios": list(self.scenario_paths), "decision_s": self.decision_s,
                "bluesky_lookahead_s": self.lookahead_s,
                "geometric_lookahead_s": self.geometric_lookahead_s}


# --------------------------------------------------------------------------------------------
# one run -> one row

def _return_time(t: np.ndarray, cross: np.ndarray, t_cpa: float) -> float | None:
    off = np.flatnonzero(cross > RETURN_TOLERANCE_M)
    if off.size == 0:
        return 0.0
    last = int(off[-1])
    if last == t.size - 1:
        return None
    return max(0.0, float(t[last + 1]) - t_cpa)


def measure_track(scenario: Any, t_s: np.ndarray, state: np.ndarray, inputs: np.ndarray,
                  replans: tuple = (), wind_mps: np.ndarray | None = None) -> dict[str, Any]:
    """Separation and route measures of one flown track (see the module notes).

    Parameters
    ----------
    scenario : Scenario
        The encounter (truth: its obstacles; the route: its reference).
    t_s : ndarray, shape (N,)
        Times, s.
    state : ndarray, shape (N, 6)
        States ``[x, y, z, gamma, chi, V]``.
    inputs : ndarray, shape (N, 3)
        Inputs ``[phi, T, n]``.
    replans : tuple of ReplanRecord, optional
        splinecas's replans (not used by these measures; the decision times are taken from
        them by the caller).
    wind_mps : ndarray, shape (N, 3), optional
        The wind at the aircraft on each step, m/s (None: calm; ``state`` then holds the
        ground velocity).

    Returns
    -------
    dict
    """
    from ..simulation import SimulationResult

    t = np.asarray(t_s, dtype=float)
    p = np.asarray(state[:, :3], dtype=float)
    truth = truth_paths(scenario, t)
    sep = separation_metrics(t, p, truth)
    ref_track = scenario.reference.sample(t)[0]
    unequipped = separation_metrics(t, ref_track, truth)
    # The path measures of splinecas.metrics ("path": max_cross_track_m, extra_distance_m),
    # without the rest of compute_metrics (its rules and limit checks: a few per cent of a
    # peer run); a test holds them to compute_metrics. In wind the distance is integrated
    # over the ground (metrics integrates the airspeed, but the route is a ground path).
    if wind_mps is None:
        speed = np.asarray(state[:, 5], dtype=float)
    else:
        flown = SimulationResult(scenario, t, state, inputs, wind_mps=np.asarray(wind_mps))
        speed = np.linalg.norm(flown.velocity_mps, axis=1)
    extra = (float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))
             - float(scenario.reference.speed_mps) * float(t[-1] - t[0]))
    cross = np.asarray(scenario.reference.cross_track_m(p), dtype=float)
    max_cross = float(np.max(cross))
    t_cpa = _last_cpa_s(t, ref_track, truth)
    return {"los": sep["los"], "nmac": sep["nmac"], "min_distance_m": sep["min_distance_m"],
            "min_clearance_m": sep["min_clearance_m"],
            "unequipped_min_distance_m": unequipped["min_distance_m"],
            "unequipped_los": unequipped["los"], "unequipped_nmac": unequipped["nmac"],
            "max_deviation_m": max_cross,
            "extra_distance_m": extra,
            "return_s": _return_time(t, cross, t_cpa),
            "manoeuvred": bool(max_cross > MANOEUVRE_THRESHOLD_M)}


def truth_paths(scenario: Any, t_s: np.ndarray) -> list[TruthTrack]:
    """Every obstacle's TRUE path at ``t_s`` (its manoeuvres or recorded track included).

    Obstacles do not react to the ownship, so these are the same for every method and for
    the unequipped track.

    Parameters
    ----------
    scenario : Scenario
        The encounter.
    t_s : ndarray, shape (N,)
        Times, s.

    Returns
    -------
    list of TruthTrack
    """
    t = np.asarray(t_s, dtype=float)
    return [TruthTrack(ob.id, float(ob.radius_m), float(ob.appears_s),
                       np.asarray(motion.position_at(t), dtype=float))
            for ob, motion in zip(scenario.obstacles, scenario.obstacle_motions(), strict=True)]


def _last_cpa_s(t: np.ndarray, ref_track: np.ndarray, truth: Sequence[TruthTrack]) -> float:
    """Latest time of closest approach of the unequipped track to any obstacle, s."""
    latest = 0.0
    for ob in truth:
        found = separation_metrics(t, ref_track, [ob])["time_of_min_s"]
        if found is not None:
            latest = max(latest, float(found))
    return latest


def _timing(ms: Iterable[float]) -> dict[str, Any]:
    arr = np.asarray(list(ms), dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {"decisions": 0, "decision_ms_p50": None, "decision_ms_max": None}
    return {"decisions": int(arr.size), "decision_ms_p50": float(np.median(arr)),
            "decision_ms_max": float(arr.max())}


def _encounter(item: Any, seed: int, config: EncounterConfig) -> tuple[int, str, str, Any]:
    """(index, id, family, scenario) of a work item: an index or a scenario path."""
    if isinstance(item, tuple):
        index, path = item
        from ..scenario import load_scenario
        from .loop import traffic_problem

        sc = load_scenario(path)
        if problem := traffic_problem(sc):  # (every method's row: its measures miss traffic)
            raise ValueError(f"scenarios: {path}: {problem}")
        return index, sc.name, "", sc
    enc = campaign_encounter(seed, int(item), config)
    return enc.index, enc.id, enc.family, enc.scenario


def _planner_overrides(method: str) -> dict[str, Any]:
    if method == "paper":
        from ..cost import CostConfig

        return {"basis": "bezier", "degree": 6, "control_points": 7,
                "cost": CostConfig.long_range()}
    return {}


def _peer(method: str, scenario: Any, spec_values: Mapping[str, float]) -> Any:
    from .loop import RouteGuidance
    from .methods import GeometricAvoidance, NoAvoidance

    if method == "geometric":
        return GeometricAvoidance(lookahead_s=spec_values["geometric_lookahead_s"])
    if method == "none":
        return NoAvoidance()
    from .bluesky_peers import BlueSkyResolution

    guidance = RouteGuidance()
    return BlueSkyResolution(method.upper(), scenario.aircraft,
                             lookahead_s=spec_values["lookahead_s"],
                             route=lambda t, x: guidance.command(scenario, t, x), name=method)


def _error_row(method: str, index: int, ident: str, exc: BaseException) -> dict[str, Any]:
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" (at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
    return {"method": method, "index": index, "id": ident,
            "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}{where}"}


def evaluate_chunk(method: str | tuple[str, ...], items: Sequence[Any], seed: int,
                   config: EncounterConfig, spec_values: Mapping[str, float]
                   ) -> list[dict[str, Any]]:
    """Fly ``items`` with ``method``; one row per method and encounter (an encounter that
    fails is a row whose ``error`` says why).

    Parameters
    ----------
    method : str or tuple of str
        A name of :data:`ALL_METHODS`, or several of :data:`PEER_METHODS`, flown together
        in one batch of the peer loop and sharing each encounter's observations.
    items : sequence
        Encounter indices of the generated set, or ``(index, path)`` pairs of scenario files.
    seed : int
        Seed of the generated set.
    config : EncounterConfig
        Generator settings.
    spec_values : mapping
        ``decision_s``, ``lookahead_s`` and ``geometric_lookahead_s`` (see
        :class:`CompareSpec`).

    Returns
    -------
    list of dict
    """
    rows: list[dict[str, Any]] = []
    encounters = []
    for item in items:
        try:
            encounters.append(_encounter(item, seed, config))
        except Exception as exc:
            index = item[0] if isinstance(item, tuple) else int(item)
            rows.extend(_error_row(m, index, f"enc-{index:06d}", exc)
                        for m in (method if isinstance(method, tuple) else (method,)))
    base = {"method": method, "error": ""}
    if isinstance(method, tuple) or method in PEER_METHODS:
        peers = method if isinstance(method, tuple) else (method,)
        bad = [m for m in peers if m not in PEER_METHODS]
        if bad:
            raise ValueError(f"method: expected peer methods ({', '.join(PEER_METHODS)}) "
                             f"together, got {','.join(peers)}")
        return rows + _evaluate_peers(peers, encounters, items, seed, config, spec_values)
    from ..simulation import planner_config_for, simulate

    for index, ident, family, sc in encounters:
        start = time.perf_counter()
        row = {**base, "index": index, "id": ident, "family": family}
        try:
            if method == "none":
                t = np.arange(round(sc.duration_s / sc.planner.step_s) + 1) * sc.planner.step_s
                pos, vel, acc = sc.reference.sample(t)
                from ..flatness import flat_state

                fs = flat_state(sc.aircraft, vel, acc)
                row.update(measure_track(sc, t, fs.state(pos), fs.inputs()))
                row.update(_timing(()))
            else:
                flown = sc
                if method == "splinecas-2s":
                    flown = replace(sc, planner=replace(sc.planner, replan_s=2.0))
                config_ = planner_config_for(flown, **_planner_overrides(method))
                result = simulate(flown, planner_config=config_, keep_plans=False)
                row.update(measure_track(sc, result.t_s, result.state, result.inputs,
                                         result.replans, _wind_of(sc, result.wind_mps)))
                row.update(_timing(r.solve_ms for r in result.replans))
        except Exception as exc:
            row = _error_row(method, index, ident, exc)
        row["wall_s"] = time.perf_counter() - start
        rows.append(row)
    return rows


def _peer_observers(scenarios: Sequence[Any], n_methods: int) -> list[Any]:
    """Observers for ``n_methods`` copies of each scenario (method-major order): one shared
    :class:`~.loop.SharedObserver` per encounter when what is told does not depend on the
    ownship, else one :class:`~.loop.WorldObserver` per copy."""
    from .loop import SharedObserver, WorldObserver

    per_encounter: list[Any] = []
    for sc in scenarios:
        per_encounter.append(None if WorldObserver(sc).depends_on_ownship
                             else SharedObserver(sc))
    return [shared if shared is not None else WorldObserver(sc)
            for _ in range(n_methods)
            for sc, shared in zip(scenarios, per_encounter, strict=True)]


def _evaluate_peers(methods: tuple[str, ...], encounters: Sequence[tuple[int, str, str, Any]],
                    items: Sequence[Any], seed: int, config: EncounterConfig,
                    spec_values: Mapping[str, float]) -> list[dict[str, Any]]:
    """Fly every peer method of ``methods`` on ``encounters`` in one batch of the peer loop.

    The methods fly each encounter in lock-step and share its observations (the same
    reports and tracks, computed once: :class:`~.loop.SharedObserver`). A row's ``wall_s`` is
    the batch's wall time divided by its rows.
    """
    import warnings

    from .loop import fly_batch

    rows: list[dict[str, Any]] = []
    groups: dict[Any, list[tuple[int, str, str, Any]]] = {}
    for enc in encounters:
        groups.setdefault((enc[3].aircraft, enc[3].planner.step_s), []).append(enc)
    for group in groups.values():
        start = time.perf_counter()
        scenarios = [e[3] for e in group]
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                runs = fly_batch([sc for _ in methods for sc in scenarios],
                                 [_peer(m, sc, spec_values) for m in methods
                                  for sc in scenarios],
                                 decision_s=spec_values["decision_s"],
                                 observers=_peer_observers(scenarios, len(methods)))
        except Exception as exc:          # one bad scenario: fly the group one by one
            if len(group) > 1:
                for e in group:
                    rows.extend(evaluate_chunk(methods, [_item_of(e, items)], seed, config,
                                               spec_values))
                continue
            rows.extend(_error_row(m, group[0][0], group[0][1], exc) for m in methods)
            continue
        wall = (time.perf_counter() - start) / len(runs)
        for j, method in enumerate(methods):
            for (index, ident, family, sc), run in zip(group, runs[j * len(group):
                                                                    (j + 1) * len(group)],
                                                       strict=True):
                row = {"method": method, "error": "", "index": index, "id": ident,
                       "family": family}
                try:
                    row.update(measure_track(sc, run.t_s, run.state, run.inputs,
                                             wind_mps=_wind_of(sc, run.wind_mps)))
                    row.update(_timing(run.decision_ms))
                    row["resolving_decisions"] = int(np.count_nonzero(run.resolving))
                except Exception as exc:
                    row = _error_row(method, index, ident, exc)
                row["wall_s"] = wall
                rows.append(row)
    return rows


def _wind_of(scenario: Any, wind_mps: np.ndarray) -> np.ndarray | None:
    """The flown wind of a windy scenario, None in calm air (measured as before)."""
    return None if getattr(scenario, "wind", None) is None else wind_mps


def _item_of(enc: tuple[int, str, str, Any], items: Sequence[Any]) -> Any:
    for item in items:
        if (item[0] if isinstance(item, tuple) else int(item)) == enc[0]:
            return item
    raise ValueError(f"items: no work item for encounter {enc[0]}")


# --------------------------------------------------------------------------------------------
# the whole comparison

def _chunks(items: Sequence[Any], size: int) -> list[list[Any]]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def _chunk_size(method: str | tuple[str, ...], n: int, workers: int) -> int:
    """Encounters per task: the peer loop is batched (bigger chunks pay its per-step overhead
    once for more encounters; each chunk of every peer method is at most ~400 runs), the
    closed-loop rows are one process call per encounter (small chunks balance the pool)."""
    if isinstance(method, tuple) or method in PEER_METHODS:
        k = len(method) if isinstance(method, tuple) else 1
        return max(1, min(max(1, 400 // k), math.ceil(n / max(2 * workers, 1))))
    return max(1, min(25, math.ceil(n / max(4 * workers, 1))))


def run_compare(spec: CompareSpec, *, workers: int | None = None,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fly every method on every encounter; the rows and the summary.

    Parameters
    ----------
    spec : CompareSpec
        What to compare.
    workers : int, optional
        Worker processes (default: the local cores; 0 or 1: in this process).
    progress : callable, optional
        Called with a short line after each finished chunk.

    Returns
    -------
    dict
        ``{"rows": [...], "summary": {...}}`` (see :func:`summarize`).
    """
    if spec.scenario_paths:
        items: list[Any] = [(i, p) for i, p in enumerate(spec.scenario_paths)]
    else:
        items = list(range(spec.n))
    workers = os.cpu_count() or 1 if workers is None else int(workers)
    values = {"decision_s": spec.decision_s, "lookahead_s": spec.lookahead_s,
              "geometric_lookahead_s": spec.geometric_lookahead_s}
    peers = tuple(m for m in spec.methods if m in PEER_METHODS)
    own = [m for m in spec.methods if m not in PEER_METHODS]
    # The peers fly together (one batch per chunk, sharing each encounter's observations).
    tasks: list[tuple[Any, list[Any]]] = [
        (m, chunk) for m in own for chunk in _chunks(items, _chunk_size(m, len(items), workers))]
    if peers:
        tasks += [(peers, chunk)
                  for chunk in _chunks(items, _chunk_size(peers, len(items), workers))]
    # The long tasks first (the peers' batches, then the closed loops), so the pool's last
    # tasks are short.
    order = {"splinecas-2s": 1, "splinecas": 1, "paper": 2, "none": 6}
    tasks.sort(key=lambda task: order.get(task[0], 0) if isinstance(task[0], str) else 0)
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()
    done = 0
    if workers <= 1:
        for method, chunk in tasks:
            rows.extend(evaluate_chunk(method, chunk, spec.seed, spec.config, values))
            done += 1
            if progress is not None:
                progress(f"{done}/{len(tasks)} chunks, {time.perf_counter() - start:.0f} s")
    else:
        from ..campaign.runner import die_with_parent

        with ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent) as pool:
            futures = {pool.submit(evaluate_chunk, m, chunk, spec.seed, spec.config, values): m
                       for m, chunk in tasks}
            from concurrent.futures import as_completed

            for future in as_completed(futures):
                rows.extend(future.result())
                done += 1
                if progress is not None:
                    progress(f"{done}/{len(tasks)} chunks, {time.perf_counter() - start:.0f} s")
    wall = time.perf_counter() - start
    rows.sort(key=lambda r: (spec.methods.index(r["method"]), r["index"]))
    summary = summarize(rows, spec)
    summary["timing"] = {"wall_s": wall, "workers": workers,
                         "cpu_s_per_method": {m: sum(r.get("wall_s") or 0.0 for r in rows
                                                     if r["method"] == m)
                                              for m in spec.methods}}
    return {"rows": rows, "summary": json_ready(summary)}


def median_ci(values: Iterable[Any], confidence: float = 0.95) -> list[float] | None:
    """Distribution-free confidence interval of a median (order statistics).

    The interval ``[x_(j), x_(n-j+1)]`` of the sorted finite values with ``j`` the smallest
    count whose binomial(n, 1/2) probability of fewer successes is below
    ``(1 - confidence) / 2``: it covers the population median with probability at least
    ``confidence`` for any continuous distribution.

    Parameters
    ----------
    values : iterable of float or None
        The sample (None and non-finite values are left out).
    confidence : float
        Coverage, in (0, 1).

    Returns
    -------
    list of 2 floats or None
        ``[low, high]``, or None when the sample is too small for that coverage.
    """
    from scipy.stats import binom

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    arr = np.sort(np.array([v for v in values if v is not None], dtype=float))
    arr = arr[np.isfinite(arr)]
    n = arr.size
    if n == 0:
        return None
    j = int(binom.ppf((1.0 - confidence) / 2.0, n, 0.5))
    if j < 1:
        return None
    return [float(arr[j - 1]), float(arr[n - j])]


def _stat(values: Iterable[Any], key: str) -> float | None:
    q = quantiles(values)
    return None if q is None else q[key]


def summarize(rows: Sequence[Mapping[str, Any]], spec: CompareSpec) -> dict[str, Any]:
    """The comparison's summary: one entry per method (the ``compare.json`` shape).

    Parameters
    ----------
    rows : sequence of mapping
        Rows of :func:`evaluate_chunk`.
    spec : CompareSpec
        What was compared.

    Returns
    -------
    dict
        ``{"encounters": N, "settings": {...}, "methods": {name: {...}}}``; per method:
        ``los``, ``nmac`` (counts), ``los_rate`` / ``nmac_rate`` (with Clopper-Pearson
        intervals), ``risk_ratio_los`` / ``risk_ratio_nmac`` against ``none`` on the same
        encounters, ``extra_distance_m_p50`` / ``_p95``, ``max_deviation_m_p50`` / ``_p95``,
        the same over the encounters that lose separation unavoided (``*_conflicts``),
        ``return_s_p50``, ``not_returned``, ``unnecessary_manoeuvres`` (count, of the
        encounters with an unavoided miss above 500 m, with its interval),
        ``decision_ms_p50`` (median over encounters of each encounter's median decision
        time) and ``decision_ms_max``, ``errors``.
    """
    n = spec.size
    by_method: dict[str, list[Mapping[str, Any]]] = {m: [] for m in spec.methods}
    for row in rows:
        by_method.setdefault(row["method"], []).append(row)
    # The unequipped LoS/NMAC of each encounter, from any row that measured it.
    uneq_los: dict[int, bool] = {}
    uneq_nmac: dict[int, bool] = {}
    uneq_miss: dict[int, float] = {}
    for row in rows:
        if not row.get("error") and row.get("unequipped_los") is not None:
            uneq_los[row["index"]] = bool(row["unequipped_los"])
            uneq_nmac[row["index"]] = bool(row["unequipped_nmac"])
            if row.get("unequipped_min_distance_m") is not None:
                uneq_miss[row["index"]] = float(row["unequipped_min_distance_m"])
    out: dict[str, Any] = {"encounters": n, "settings": spec.to_dict(),
                           "unequipped": {"los": sum(uneq_los.values()),
                                          "nmac": sum(uneq_nmac.values()),
                                          "miss_above_500_m": sum(1 for v in uneq_miss.values()
                                                                  if v > UNNECESSARY_MISS_M)},
                           "methods": {}}
    for method, mrows in by_method.items():
        ok = [r for r in mrows if not r.get("error")]
        k_los = sum(1 for r in ok if r["los"])
        k_nmac = sum(1 for r in ok if r["nmac"])
        idx = [r["index"] for r in ok]
        u_los = sum(1 for i in idx if uneq_los.get(i))
        u_nmac = sum(1 for i in idx if uneq_nmac.get(i))
        wide = [r for r in ok if (r.get("unequipped_min_distance_m") or 0.0) > UNNECESSARY_MISS_M]
        unnecessary = sum(1 for r in wide if r["manoeuvred"])
        timing = [r.get("decision_ms_p50") for r in ok]
        conflicts = [r for r in ok if uneq_los.get(r["index"])]
        out["methods"][method] = {
            "n": len(ok), "errors": len(mrows) - len(ok),
            "los": k_los, "nmac": k_nmac,
            "los_rate": rate(k_los, len(ok)), "nmac_rate": rate(k_nmac, len(ok)),
            "risk_ratio_los": risk_ratio(k_los, u_los, len(ok)),
            "risk_ratio_nmac": risk_ratio(k_nmac, u_nmac, len(ok)),
            "min_distance_m_p50": _stat((r["min_distance_m"] for r in ok), "p50"),
            "extra_distance_m_p50": _stat((r["extra_distance_m"] for r in ok), "p50"),
            "extra_distance_m_p95": _stat((r["extra_distance_m"] for r in ok), "p95"),
            "max_deviation_m_p50": _stat((r["max_deviation_m"] for r in ok), "p50"),
            "max_deviation_m_p95": _stat((r["max_deviation_m"] for r in ok), "p95"),
            "conflicts": len(conflicts),
            "extra_distance_m_p50_conflicts": _stat((r["extra_distance_m"] for r in conflicts),
                                                    "p50"),
            "extra_distance_m_p50_conflicts_ci95": median_ci(r["extra_distance_m"]
                                                             for r in conflicts),
            "max_deviation_m_p50_conflicts": _stat((r["max_deviation_m"] for r in conflicts),
                                                   "p50"),
            "return_s_p50": _stat((r["return_s"] for r in ok), "p50"),
            "return_s_p50_conflicts": _stat((r["return_s"] for r in conflicts), "p50"),
            "not_returned": sum(1 for r in ok if r["return_s"] is None),
            "manoeuvred": sum(1 for r in ok if r["manoeuvred"]),
            "unnecessary_manoeuvres": rate(unnecessary, len(wide)),
            "decision_ms_p50": _stat(timing, "p50"),
            "decision_ms_max": max((r["decision_ms_max"] for r in ok
                                    if r.get("decision_ms_max") is not None), default=None),
            "wall_s_per_encounter_p50": _stat((r.get("wall_s") for r in mrows), "p50"),
        }
    out["paired_vs_splinecas"] = _paired(by_method, uneq_los)
    return out


def _paired(by_method: Mapping[str, Sequence[Mapping[str, Any]]],
            uneq_los: Mapping[int, bool]) -> dict[str, Any]:
    """splinecas minus each other method on the same encounters that lose separation
    unavoided: the median paired difference of extra distance and of largest deviation, m,
    with their distribution-free 95 % intervals."""
    if "splinecas" not in by_method:
        return {}
    own = {r["index"]: r for r in by_method["splinecas"]
           if not r.get("error") and uneq_los.get(r["index"])}
    out: dict[str, Any] = {}
    for method, mrows in by_method.items():
        if method in ("splinecas", "none"):
            continue
        pairs = [(own[r["index"]], r) for r in mrows
                 if not r.get("error") and r["index"] in own]
        entry: dict[str, Any] = {"n": len(pairs)}
        for key in ("extra_distance_m", "max_deviation_m"):
            diff = [a[key] - b[key] for a, b in pairs]
            entry[f"{key}_p50"] = float(np.median(diff)) if diff else None
            entry[f"{key}_p50_ci95"] = median_ci(diff)
        out[method] = entry
    return out


def with_methods(spec: CompareSpec, methods: Sequence[str]) -> CompareSpec:
    """A copy of ``spec`` with other methods."""
    return replace(spec, methods=tuple(methods))


def read_scenario_dir(directory: str | os.PathLike) -> tuple[str, ...]:
    """The paths of an encounter set's scenario files, as ``splinecas campaign --scenarios``
    reads the folder (:func:`splinecas.campaign.runner.scenario_files`: ``*.yaml``, ``*.yml``,
    ``*.json`` directly in it, hidden files left out, sorted by name).

    Raises
    ------
    ValueError
        When the folder does not exist or holds no scenario file.
    """
    from ..campaign.runner import scenario_files

    return tuple(str(Path(directory) / name) for name in scenario_files(directory))
