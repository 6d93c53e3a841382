"""The interactive replay of a run: one self-contained ``replay.html``.

What the page shows (see ``docs/replay.md``)
--------------------------------------------
- A 3-D view: the reference (grey, dashed), the flown path (thin), the aircraft at the
  selected time, the **plan in force** then (the last plan made at or before that time, from
  the aircraft onwards), the replans as markers where the aircraft was when it replanned
  (pop-ups in purple), each obstacle's true track and its protection zone at the selected time
  (hidden before ``appears_s``) and, where surveillance reported the obstacle, the reports
  (open markers) with the latest report at that time joined to the true position.
- Separation to each obstacle's centre against time, with the zone radius as a dashed line
  of the obstacle's colour; bank angle, load factor and thrust against time with the
  aircraft's limits (red). A vertical cursor marks the selected time in every panel.
- A time slider, a play/pause button and a speed choice (HTML controls above the plot). A
  slider move redraws the 3-D view (a canvas: a few milliseconds) and moves the 2-D cursors
  (``Plotly.relayout``); nothing else is redrawn.

How it is built
---------------
The page is written by this module, not by :func:`plotly.io.to_html`:

- **the 3-D view** is drawn by the page's own script on a 2-D ``<canvas>`` (orthographic
  projection: drag to turn, shift-drag to pan, wheel to zoom, double-click to reset; hover
  for values; a legend that hides layers), from a compact JSON block (the per-frame
  positions, the reference, the plans, the reports, the replans, the box and its ticks,
  rounded to 0.1 m). It needs no library, so it is on screen in a fraction of a second:
  plotly's WebGL scene (``scatter3d``/``mesh3d``), which the page used before, took more than
  a second to set up in software WebGL (headless or GPU-less machines) on top of plotly.js
  itself, more than the 2 s the page has to open. :func:`replay_figure` and
  :func:`replay_figures` still give the 3-D view as a plotly figure, for a notebook.
- **the 2-D panels** are a plotly figure (:func:`replay_figures`; static arrays float32,
  which plotly writes as base64 typed arrays), drawn once plotly.js has run;
- **plotly.js** is the installed plotly package's own bundle (:func:`plotly_js`), carried
  gzip-compressed and base64-encoded (:func:`plotly_js_packed`, 4.8 MB become 2.0 MB); the
  page unpacks it with the browser's ``DecompressionStream`` while the 3-D view is drawn and
  runs it from a ``blob:`` URL. Nothing is fetched from outside the file: it opens offline.

The frames are decimated to at most :data:`MAX_FRAMES`, so paper-b's page is about 2.1 MB.
Opening it, the 3-D view and the controls come first, then the panels: what is left of the
time is evaluating plotly.js (about a second on a busy 2-core machine, a single task during
which the page does not answer). ``benchmarks/replay_load.py`` measures both times.

Data sources
------------
:meth:`ReplayData.from_result` reads a :class:`~splinecas.simulation.SimulationResult`:
``obstacle_positions_m`` (K, N, 3), ``obstacle_ids``, ``obstacle_radii_m``,
``obstacle_appears_s`` and ``reported`` when the result has them (the world model's truth),
otherwise the scenario's constant-velocity obstacles.
:func:`load_replay` rebuilds the same data from a finished run's folder: ``trajectory.csv``,
``replay.json`` (written by every ``splinecas run``, :func:`write_replay_record`) and, when
present, ``obstacles.csv`` (true positions, columns ``t_s, id, x_m, y_m, z_m``).

``replay.json`` (format 1)
~~~~~~~~~~~~~~~~~~~~~~~~~~
``scenario``, ``description``, ``limits`` (file units: ``bank_deg``, ``load_factor``,
``thrust_n``, ``speed_mps``, ``flight_path_deg``, each ``[low, high]``), ``reference_m``
(the reference position at every ``trajectory.csv`` row), ``obstacles`` (``id``,
``radius_m``, ``appears_s``, ``center_m``, ``velocity_mps``: the scenario's obstacle at
t = 0 s), ``replans`` (``t_s, reason, status, solve_ms, seed, cost, iterations``),
``plans`` (``t0_s``, ``dt_s`` and ``position_m``: the plan's positions every ``dt_s`` over
its horizon) and ``reported`` (``{id: {"t_s": [...], "position_m": [[x, y, z], ...]}}``,
empty without surveillance).
"""

from __future__ import annotations

import base64
import functools
import gzip
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import plotly.graph_objects as go

    from .simulation import SimulationResult

__all__ = [
    "MAX_FRAMES",
    "MAX_PLAN_POINTS",
    "REPLAY_FORMAT",
    "REPLAY_HTML",
    "REPLAY_RECORD",
    "ReplayData",
    "load_replay",
    "obstacle_truth",
    "plotly_js",
    "plotly_js_packed",
    "replay_figure",
    "replay_figures",
    "replay_html",
    "replay_record",
    "write_replay_html",
    "write_replay_record",
]

REPLAY_FORMAT = 1
"""Version of ``replay.json``."""

REPLAY_RECORD = "replay.json"
"""File name of the replay record a run writes."""

REPLAY_HTML = "replay.html"
"""File name of the replay page."""

MAX_FRAMES = 400
"""Most slider positions (frames); longer runs are decimated evenly, and the drawn time
series use the same samples (the file-size budget: plotly.js is 4.8 MB of the 5 MB)."""

PLAN_SAMPLE_S = 2.0
"""Spacing of a plan's stored positions in ``replay.json``, s."""

MAX_PLAN_POINTS = 2500
"""Most plan positions the page carries (all plans together); with more replans, every plan
is thinned by the same whole factor (size budget: about 20 bytes per point)."""

_COLOURS = ("#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22",
            "#17becf")
_AIRCRAFT = "#1f77b4"
_PLAN = "#111111"
_POPUP = "#9467bd"
_LIMIT = "#d62728"
_SCENE_TICKS = 4                        # ticks per 3-D axis
_SPHERE_U, _SPHERE_V = 16, 9            # sphere mesh: points around, rings from pole to pole


@dataclass(frozen=True, eq=False)
class ReplayData:
    """Everything the replay page draws, in SI units (angles in degrees).

    Parameters
    ----------
    scenario : str
        Scenario name.
    description : str
        Scenario description.
    t_s : ndarray, shape (N,)
        Output times, s.
    position_m : ndarray, shape (N, 3)
        Aircraft positions, m.
    reference_m : ndarray, shape (N, 3)
        Reference positions at ``t_s``, m.
    bank_deg, load_factor, thrust_n : ndarray, shape (N,)
        Inputs applied (deg, -, N).
    limits : dict of str to (float, float)
        ``bank_deg``, ``load_factor``, ``thrust_n`` (and others) intervals, file units.
    obstacle_ids : tuple of str
        Obstacle identifiers (K).
    obstacle_radii_m : ndarray, shape (K,)
        Zone radii, m.
    obstacle_appears_s : ndarray, shape (K,)
        When each obstacle becomes known, s.
    obstacle_positions_m : ndarray, shape (K, N, 3)
        True obstacle centres at ``t_s``, m.
    replans : list of dict
        One per replan: ``t_s``, ``reason``, ``status``, ``solve_ms``, ...
    plans : list of (float, float, ndarray)
        ``(t0_s, dt_s, positions (M, 3))`` of each plan, in time order.
    reported : dict of str to (ndarray (M,), ndarray (M, 3))
        Surveillance reports per obstacle id: times, s, and reported positions, m.
    """

    scenario: str
    description: str
    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    reference_m: NDArray[np.float64]
    bank_deg: NDArray[np.float64]
    load_factor: NDArray[np.float64]
    thrust_n: NDArray[np.float64]
    limits: dict[str, tuple[float, float]]
    obstacle_ids: tuple[str, ...]
    obstacle_radii_m: NDArray[np.float64]
    obstacle_appears_s: NDArray[np.float64]
    obstacle_positions_m: NDArray[np.float64]
    replans: list[dict[str, Any]] = field(default_factory=list)
    plans: list[tuple[float, float, NDArray[np.float64]]] = field(default_factory=list)
    reported: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = field(
        default_factory=dict)

    @property
    def separation_m(self) -> NDArray[np.float64]:
        """Distance from the aircraft to each obstacle's centre, m, shape (K, N); NaN before
        the obstacle appears."""
        if not self.obstacle_ids:
            return np.empty((0, self.t_s.size))
        d = np.linalg.norm(self.obstacle_positions_m - self.position_m[None], axis=2)
        return np.where(self.t_s[None, :] >= self.obstacle_appears_s[:, None] - 1e-9, d, np.nan)

    @classmethod
    def from_result(cls, result: SimulationResult) -> ReplayData:
        """The replay data of a run in memory (see the module notes for the fields read).

        Parameters
        ----------
        result : SimulationResult
            A closed-loop run.

        Returns
        -------
        ReplayData
        """
        return _data_from_record(replay_record(result), _result_arrays(result),
                                 obstacle_truth(result))


def _limits_file_units(result: SimulationResult) -> dict[str, list[float]]:
    lim = result.scenario.aircraft.limits
    deg = 180.0 / math.pi
    return {"speed_mps": [float(v) for v in lim.speed_mps],
            "flight_path_deg": [float(v) * deg for v in lim.flight_path_rad],
            "bank_deg": [float(v) * deg for v in lim.bank_rad],
            "load_factor": [float(v) for v in lim.load_factor],
            "thrust_n": [float(v) for v in lim.thrust_n]}


def _round(values: Any, digits: int = 2) -> Any:
    """Nested lists of floats rounded (NaN/inf to None), for JSON."""
    arr = np.asarray(values, dtype=float)
    rounded = np.round(arr, digits)
    out = rounded.tolist()
    if not np.all(np.isfinite(arr)):
        def clean(v: Any) -> Any:
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v if math.isfinite(v) else None
        out = clean(out)
    return out


def _plan_positions(plan: Any) -> tuple[float, float, NDArray[np.float64]] | None:
    """``(t0_s, dt_s, positions)`` of a plan, every about :data:`PLAN_SAMPLE_S` seconds."""
    try:
        pos = np.asarray(plan.samples.position_m, dtype=float)
        step = float(plan.grid.step_s)
        t0 = float(plan.t0_s)
    except AttributeError:
        return None
    stride = max(1, round(PLAN_SAMPLE_S / step))
    picked = pos[::stride]
    if (pos.shape[0] - 1) % stride:
        picked = np.vstack([picked, pos[-1:]])      # keep the horizon's end
    return t0, step * stride, picked


def _reported_tracks(result: SimulationResult, ids: Sequence[str],
                     ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Surveillance reports per obstacle id, from ``result.reported`` when present.

    Accepted shapes: the world model's ``Reported`` (an object whose ``reports`` maps each
    id to arrays ``arrival_s``, ``measured_s``, ``position_m``, ...), a mapping ``id -> item``
    or a sequence of items in obstacle order; each item has ``position_m`` (M, 3) and a time
    (M,), as attributes or keys: ``arrival_s`` (when the report reached the ownship: the
    replay shows, at time t, the latest report that had *arrived*, i.e. what the ownship knew
    then), else ``t_s``, else ``measured_s``. Anything else is ignored: the replay then shows
    the truth only.
    """
    reported = getattr(result, "reported", None)
    if reported is not None and not isinstance(reported, Mapping | Sequence):
        reported = getattr(reported, "reports", None)
    if reported is None:
        return {}
    if isinstance(reported, Mapping):
        items = [(str(k), v) for k, v in reported.items()]
    elif isinstance(reported, Sequence) and not isinstance(reported, str | bytes):
        items = list(zip(ids, reported, strict=False))
    else:
        return {}
    out = {}
    for key, item in items:
        if item is None:
            continue
        get = item.get if isinstance(item, Mapping) else (lambda n, i=item: getattr(i, n, None))
        t = next((v for v in (get("arrival_s"), get("t_s"), get("measured_s"))
                  if v is not None), None)
        p = get("position_m")
        if p is None:
            p = get("positions_m")
        if t is None or p is None:
            continue
        t = np.asarray(t, dtype=float).reshape(-1)
        p = np.asarray(p, dtype=float)
        if p.shape == (t.size, 3) and t.size:
            order = np.argsort(t, kind="stable")
            out[key] = (t[order], p[order])
    return out


def obstacle_truth(result: SimulationResult) -> tuple[tuple[str, ...], NDArray[np.float64],
                                                          NDArray[np.float64],
                                                          NDArray[np.float64]]:
    """The obstacles' truth in a run: ``(ids, radii_m, appears_s, positions_m (K, N, 3))``.

    The result's ``obstacle_ids``, ``obstacle_radii_m``, ``obstacle_appears_s`` and
    ``obstacle_positions_m`` (the world model's true positions at every output time) when it
    has them with consistent shapes; otherwise the scenario's obstacles at constant velocity
    (``center_at``), which is the truth for scenarios without manoeuvres.

    Parameters
    ----------
    result : SimulationResult
        A closed-loop run.

    Returns
    -------
    tuple
        ``(tuple of str, ndarray (K,) m, ndarray (K,) s, ndarray (K, N, 3) m)``.
    """
    t = np.asarray(result.t_s, dtype=float)
    positions = getattr(result, "obstacle_positions_m", None)
    obstacles = tuple(result.scenario.obstacles)
    if positions is not None:
        positions = np.asarray(positions, dtype=float)
        k = positions.shape[0] if positions.ndim == 3 else -1
        ids = tuple(str(i) for i in getattr(result, "obstacle_ids", ()))
        radii = np.asarray(getattr(result, "obstacle_radii_m", ()), dtype=float).reshape(-1)
        appears = np.asarray(getattr(result, "obstacle_appears_s", ()), dtype=float).reshape(-1)
        if (positions.shape[1:] == (t.size, 3) and len(ids) == k and radii.size == k
                and appears.size == k):
            return ids, radii, appears, positions
    ids = tuple(ob.id for ob in obstacles)
    radii = np.array([ob.radius_m for ob in obstacles], dtype=float)
    appears = np.array([ob.appears_s for ob in obstacles], dtype=float)
    positions = (np.stack([np.asarray(ob.center_at(t), dtype=float).reshape(-1, 3)
                           for ob in obstacles]) if obstacles else np.empty((0, t.size, 3)))
    return ids, radii, appears, positions


def replay_record(result: SimulationResult) -> dict[str, Any]:
    """The ``replay.json`` mapping of a run (see the module notes).

    Parameters
    ----------
    result : SimulationResult
        A closed-loop run.

    Returns
    -------
    dict
        Plain JSON values.
    """
    t = np.asarray(result.t_s, dtype=float)
    ref, _, _ = result.scenario.reference.sample(t)
    ids, radii, appears, positions = obstacle_truth(result)
    defined = {ob.id: ob for ob in result.scenario.obstacles}
    obstacles = []
    for k, oid in enumerate(ids):
        ob = defined.get(oid)
        if ob is not None and hasattr(ob, "center_m"):
            centre, velocity = ob.center_m, getattr(ob, "velocity_mps", (0.0, 0.0, 0.0))
        else:         # traffic or a recorded track: its straight line through the first steps
            centre = positions[k, 0]
            velocity = ((positions[k, 1] - positions[k, 0]) / (t[1] - t[0]) if t.size > 1
                        else np.zeros(3))
            centre = np.asarray(centre) - np.asarray(velocity) * t[0]
        obstacles.append({"id": oid, "radius_m": float(radii[k]), "appears_s": float(appears[k]),
                          "center_m": _round(centre, 3), "velocity_mps": _round(velocity, 4)})
    replans = []
    for r in result.replans:
        error = getattr(r, "error", None)
        replans.append({"t_s": float(r.t_s), "reason": str(r.reason), "status": str(r.status),
                        "solve_ms": _round(r.solve_ms, 3), "seed": str(r.seed),
                        "cost": _round(r.cost, 4), "iterations": int(r.iterations),
                        **({"error": str(error)} if error else {})})
    plans = []
    for plan in result.plans:
        found = _plan_positions(plan)
        if found is not None:
            t0, dt, pos = found
            plans.append({"t0_s": t0, "dt_s": dt, "position_m": _round(pos, 2)})
    reported = {key: {"t_s": _round(tr, 3), "position_m": _round(pr, 2)}
                for key, (tr, pr) in _reported_tracks(result, ids).items()}
    return {"format": REPLAY_FORMAT, "scenario": result.scenario.name,
            "description": " ".join(str(result.scenario.description).split()),
            "limits": _limits_file_units(result),
            "reference_m": _round(np.asarray(ref, dtype=float), 3),
            "obstacles": obstacles, "replans": replans, "plans": plans, "reported": reported}


def write_replay_record(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Write :func:`replay_record` as JSON.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    out = Path(path)
    out.write_text(json.dumps(replay_record(result), separators=(",", ":"), allow_nan=False),
                   encoding="utf-8")
    return out


def _result_arrays(result: SimulationResult) -> dict[str, NDArray[np.float64]]:
    deg = 180.0 / math.pi
    return {"t_s": np.asarray(result.t_s, dtype=float),
            "position_m": np.asarray(result.position_m, dtype=float),
            "bank_deg": np.asarray(result.bank_rad, dtype=float) * deg,
            "load_factor": np.asarray(result.load_factor, dtype=float),
            "thrust_n": np.asarray(result.thrust_n, dtype=float)}


def _data_from_record(record: Mapping[str, Any], arrays: Mapping[str, NDArray[np.float64]],
                      truth: tuple[tuple[str, ...], NDArray[np.float64], NDArray[np.float64],
                                   NDArray[np.float64]]) -> ReplayData:
    ids, radii, appears, positions = truth
    t = np.asarray(arrays["t_s"], dtype=float)
    ref = np.asarray(record["reference_m"], dtype=float).reshape(-1, 3)
    if ref.shape[0] != t.size:
        raise ValueError(f"replay record: expected {t.size} reference positions (one per "
                         f"trajectory row), got {ref.shape[0]}")
    plans = [(float(p["t0_s"]), float(p["dt_s"]),
              np.asarray(p["position_m"], dtype=float).reshape(-1, 3))
             for p in record.get("plans", ())]
    reported = {str(k): (np.asarray(v["t_s"], dtype=float).reshape(-1),
                         np.asarray(v["position_m"], dtype=float).reshape(-1, 3))
                for k, v in dict(record.get("reported", {})).items()}
    limits = {str(k): (float(v[0]), float(v[1])) for k, v in dict(record["limits"]).items()}
    return ReplayData(
        scenario=str(record["scenario"]), description=str(record.get("description", "")),
        t_s=t, position_m=np.asarray(arrays["position_m"], dtype=float), reference_m=ref,
        bank_deg=np.asarray(arrays["bank_deg"], dtype=float),
        load_factor=np.asarray(arrays["load_factor"], dtype=float),
        thrust_n=np.asarray(arrays["thrust_n"], dtype=float), limits=limits,
        obstacle_ids=tuple(ids), obstacle_radii_m=np.asarray(radii, dtype=float),
        obstacle_appears_s=np.asarray(appears, dtype=float),
        obstacle_positions_m=np.asarray(positions, dtype=float),
        replans=[dict(r) for r in record.get("replans", ())], plans=plans, reported=reported)


def _read_obstacles_csv(path: Path, ids: Sequence[str], t: NDArray[np.float64],
                        ) -> NDArray[np.float64] | None:
    """True centres (K, N, 3) at ``t`` from ``obstacles.csv``; None if an id is missing."""
    import csv

    with path.open(encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader, [])]
        rows = [row for row in reader if row]
    try:
        col = {name: header.index(name) for name in ("t_s", "id", "x_m", "y_m", "z_m")}
    except ValueError:
        raise ValueError(f"{path}: expected the columns t_s, id, x_m, y_m, z_m, got "
                         f"{','.join(header)}") from None
    by_id: dict[str, list[list[float]]] = {}
    for row in rows:
        by_id.setdefault(row[col["id"]].strip(), []).append(
            [float(row[col[c]]) for c in ("t_s", "x_m", "y_m", "z_m")])
    out = np.empty((len(ids), t.size, 3))
    for k, key in enumerate(ids):
        if key not in by_id:
            return None
        table = np.asarray(by_id[key], dtype=float)
        table = table[np.argsort(table[:, 0], kind="stable")]
        for j in range(3):
            out[k, :, j] = np.interp(t, table[:, 0], table[:, j + 1])
    return out


def load_replay(out_dir: str | os.PathLike) -> ReplayData:
    """The replay data of a finished run, from its output folder.

    Parameters
    ----------
    out_dir : str or path-like
        A folder written by ``splinecas run``: ``trajectory.csv`` and ``replay.json`` are
        needed; ``obstacles.csv`` is used for the true obstacle positions when present
        (otherwise the scenario's constant-velocity obstacles from ``replay.json``).

    Returns
    -------
    ReplayData

    Raises
    ------
    FileNotFoundError
        When ``out_dir`` is not a folder or a needed file is missing (the message names it).
    ValueError
        When a file does not have the expected content.
    """
    from .metrics import read_trajectory_csv

    folder = Path(out_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"out_dir: expected a run's output folder, {folder} is not a "
                                f"folder")
    for name in ("trajectory.csv", REPLAY_RECORD):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"out_dir: {folder / name} is missing (a run with this "
                                    f"version of splinecas writes it)")
    record = json.loads((folder / REPLAY_RECORD).read_text(encoding="utf-8"))
    if not isinstance(record, dict) or record.get("format") != REPLAY_FORMAT:
        raise ValueError(f"{folder / REPLAY_RECORD}: expected a replay record of format "
                         f"{REPLAY_FORMAT}")
    table = read_trajectory_csv(folder / "trajectory.csv")
    t = table["t_s"]
    arrays = {"t_s": t,
              "position_m": np.column_stack([table["x_m"], table["y_m"], table["z_m"]]),
              "bank_deg": table["bank_deg"], "load_factor": table["load_factor"],
              "thrust_n": table["thrust_n"]}
    obstacles = record.get("obstacles", [])
    ids = tuple(str(o["id"]) for o in obstacles)
    radii = np.array([float(o["radius_m"]) for o in obstacles], dtype=float)
    appears = np.array([float(o["appears_s"]) for o in obstacles], dtype=float)
    positions = None
    if (folder / "obstacles.csv").is_file() and ids:
        positions = _read_obstacles_csv(folder / "obstacles.csv", ids, t)
    if positions is None:
        positions = np.stack([np.asarray(o["center_m"], dtype=float)[None, :]
                              + np.asarray(o["velocity_mps"], dtype=float)[None, :] * t[:, None]
                              for o in obstacles]) if ids else np.empty((0, t.size, 3))
    return _data_from_record(record, arrays, (ids, radii, appears, positions))


# --------------------------------------------------------------------------------- the page

def _frame_indices(n: int) -> NDArray[np.int64]:
    """Indices of the samples used as slider positions (first and last always in)."""
    stride = max(1, math.ceil((n - 1) / (MAX_FRAMES - 1))) if n > 1 else 1
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _unit_sphere() -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (V, 3) and triangles (F, 3) of a UV sphere of radius 1."""
    verts = [(0.0, 0.0, 1.0)]
    for ring in range(1, _SPHERE_V):
        theta = math.pi * ring / _SPHERE_V
        for seg in range(_SPHERE_U):
            phi = 2.0 * math.pi * seg / _SPHERE_U
            verts.append((math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                          math.cos(theta)))
    verts.append((0.0, 0.0, -1.0))
    faces = []
    u = _SPHERE_U
    last = len(verts) - 1
    for seg in range(u):
        faces.append((0, 1 + seg, 1 + (seg + 1) % u))
    for ring in range(_SPHERE_V - 2):
        a0 = 1 + ring * u
        b0 = a0 + u
        for seg in range(u):
            a, a1 = a0 + seg, a0 + (seg + 1) % u
            b, b1 = b0 + seg, b0 + (seg + 1) % u
            faces += [(a, b, b1), (a, b1, a1)]
    base = 1 + (_SPHERE_V - 2) * u
    for seg in range(u):
        faces.append((base + seg, last, base + (seg + 1) % u))
    return np.asarray(verts, dtype=float), np.asarray(faces, dtype=np.int64)


def _f32(values: Any) -> NDArray[np.float32]:
    return np.asarray(values, dtype=np.float32)


def _scene_ranges(data: ReplayData) -> tuple[dict[str, list[float]], dict[str, float], float]:
    """Axis ranges, aspect ratio and vertical exaggeration of the 3-D view.

    The box covers the aircraft, the reference and the zones (where met). Horizontal axes
    share one scale; the vertical range covers the aircraft's altitudes (at least 10 m either
    side) and the zones, up to 0.3 of the longest horizontal side, and the box is at least
    0.12 of that side high, so a thin flight is stretched upwards (the factor is shown in the
    axis title; the zones are then ellipsoids).
    """
    pts = [data.position_m, data.reference_m]
    sep = data.separation_m
    for k in range(len(data.obstacle_ids)):
        seen = np.isfinite(sep[k])
        if seen.any():
            near = seen & (sep[k] <= np.nanmin(sep[k]) + 3.0 * data.obstacle_radii_m[k])
            c = data.obstacle_positions_m[k, near]
            r = data.obstacle_radii_m[k]
            pts += [c - r, c + r]
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo) * 1.05, 1.0)
    base = max(half[0], half[1])
    half[:2] = np.maximum(half[:2], 0.25 * base)
    # vertical: the aircraft's own motion decides, at least 10 m either side
    zlo = min(data.position_m[:, 2].min(), data.reference_m[:, 2].min())
    zhi = max(data.position_m[:, 2].max(), data.reference_m[:, 2].max())
    zhalf = max(0.5 * (zhi - zlo) * 1.3, 10.0, min(half[2], 0.3 * base))
    zc = 0.5 * (zlo + zhi) if zhalf > half[2] else centre[2]
    ranges = {"x": [centre[0] - half[0], centre[0] + half[0]],
              "y": [centre[1] - half[1], centre[1] + half[1]],
              "z": [zc - zhalf, zc + zhalf]}
    shown_z = max(zhalf, 0.12 * base)
    exaggeration = shown_z / zhalf
    aspect = {"x": half[0] / base * 2.0, "y": half[1] / base * 2.0, "z": shown_z / base * 2.0}
    return ranges, aspect, exaggeration


def _replan_marks(data: ReplayData) -> tuple[NDArray[np.float64], list[str], list[str]]:
    """Where the aircraft was at each replan (R, 3), the hover texts and the colours."""
    if data.replans:
        rt = np.array([r["t_s"] for r in data.replans], dtype=float)
        rp = np.column_stack([np.interp(rt, data.t_s, data.position_m[:, j])
                              for j in range(3)])
        popup = np.array([r.get("reason") == "pop-up" for r in data.replans])
        text = [f"replan t = {r['t_s']:.1f} s ({r.get('reason')}): {r.get('status')}, "
                f"{float(r.get('solve_ms') or 0.0):.1f} ms" for r in data.replans]
        return rp, text, np.where(popup, _POPUP, "#9a9a9a").tolist()
    return np.empty((0, 3)), [], []


def _add_scene(fig: go.Figure, data: ReplayData, row: int, col: int) -> None:
    """The 3-D view's traces, in the order of :func:`replay_figure` (the script relies on
    it), into the scene at ``row``, ``col``."""
    import plotly.graph_objects as go

    idx = _frame_indices(data.t_s.size)
    t = data.t_s[idx]
    p = data.position_m[idx]
    ref = data.reference_m[idx]
    k_obs = len(data.obstacle_ids)
    scene = {"row": row, "col": col}
    colours_k = [_COLOURS[k % len(_COLOURS)] for k in range(k_obs)]
    shown0 = [bool(t[0] >= data.obstacle_appears_s[k] - 1e-9) for k in range(k_obs)]
    # 0: the aircraft and every obstacle's centre at the selected time (one trace: fewer WebGL
    # objects is what makes the page open faster)
    c0 = data.obstacle_positions_m[:, idx[0]] if k_obs else np.empty((0, 3))
    marks = np.vstack([p[:1], np.where(np.array(shown0)[:, None], c0, np.nan)]) \
        if k_obs else p[:1]
    fig.add_trace(go.Scatter3d(x=_f32(marks[:, 0]), y=_f32(marks[:, 1]), z=_f32(marks[:, 2]),
                               mode="markers", name="aircraft (obstacle centres: dots)",
                               marker={"size": [9] + [5] * k_obs,
                                       "color": [_AIRCRAFT, *colours_k],
                                       "symbol": ["diamond"] + ["circle"] * k_obs}),
                  **scene)
    fig.add_trace(go.Scatter3d(x=[], y=[], z=[], mode="lines", name="plan in force",
                               line={"color": _PLAN, "width": 4}), **scene)
    fig.add_trace(go.Scatter3d(x=_f32(ref[:, 0]), y=_f32(ref[:, 1]),
                               z=_f32(ref[:, 2]), mode="lines", name="reference",
                               line={"color": "#888888", "width": 2, "dash": "dash"},
                               hoverinfo="skip"), **scene)
    fig.add_trace(go.Scatter3d(x=_f32(p[:, 0]), y=_f32(p[:, 1]), z=_f32(p[:, 2]),
                               mode="lines", name="flown path",
                               line={"color": _AIRCRAFT, "width": 3}, opacity=0.6,
                               customdata=_f32(t),
                               hovertemplate="t = %{customdata:.1f} s<extra>flown</extra>"),
                  **scene)
    rp, text, colours = _replan_marks(data)
    fig.add_trace(go.Scatter3d(x=_f32(rp[:, 0]), y=_f32(rp[:, 1]), z=_f32(rp[:, 2]),
                               mode="markers", name="replans", text=text, hoverinfo="text",
                               # an empty colour array breaks plotly's legend: a colour
                               marker={"size": 2, "color": colours or _POPUP,
                                       "symbol": "circle"}),
                  **scene)
    # 5: every zone in one mesh; a zone not yet known is collapsed onto its centre (no area)
    verts, faces = _unit_sphere()
    nv = verts.shape[0]
    vx, fx, fcol = [], [], []
    for k in range(k_obs):
        r = float(data.obstacle_radii_m[k]) if shown0[k] else 0.0
        vx.append(c0[k][None, :] + r * verts)
        fx.append(faces + k * nv)
        fcol += [colours_k[k]] * faces.shape[0]
    vx_a = np.vstack(vx) if vx else np.empty((0, 3))
    fx_a = np.vstack(fx) if fx else np.empty((0, 3), dtype=np.int64)
    fig.add_trace(go.Mesh3d(x=_f32(vx_a[:, 0]), y=_f32(vx_a[:, 1]), z=_f32(vx_a[:, 2]),
                            i=fx_a[:, 0].astype(np.int32), j=fx_a[:, 1].astype(np.int32),
                            k=fx_a[:, 2].astype(np.int32), facecolor=fcol or None,
                            color=None if fcol else _COLOURS[0], opacity=0.25,
                            name="protection zones (at the selected time)", showlegend=True,
                            hoverinfo="skip", flatshading=True), **scene)
    # 6: every obstacle's true track, NaN between obstacles, coloured per obstacle
    tracks, track_col = [], []
    for k in range(k_obs):
        shown = t >= data.obstacle_appears_s[k] - 1e-9
        c = np.where(shown[:, None], data.obstacle_positions_m[k, idx], np.nan)
        tracks += [c, np.full((1, 3), np.nan)]
        track_col += [colours_k[k]] * (c.shape[0] + 1)
    tr_a = np.vstack(tracks) if tracks else np.empty((0, 3))
    fig.add_trace(go.Scatter3d(x=_f32(tr_a[:, 0]), y=_f32(tr_a[:, 1]), z=_f32(tr_a[:, 2]),
                               mode="lines", name="obstacle tracks (truth)",
                               line={"color": track_col or "#888888", "width": 2,
                                     "dash": "dot"},
                               hoverinfo="skip"), **scene)
    # 7, 8: surveillance reports and the latest report joined to the truth (when reported)
    reported = [k for k, oid in enumerate(data.obstacle_ids) if oid in data.reported]
    if reported:
        pts, cols, when = [], [], []
        for k in reported:
            tr, pr = data.reported[data.obstacle_ids[k]]
            pts.append(pr)
            cols += [colours_k[k]] * pr.shape[0]
            when.append(tr)
        pts_a, when_a = np.vstack(pts), np.concatenate(when)
        fig.add_trace(go.Scatter3d(x=_f32(pts_a[:, 0]), y=_f32(pts_a[:, 1]),
                                   z=_f32(pts_a[:, 2]), mode="markers",
                                   name="surveillance reports", customdata=_f32(when_a),
                                   hovertemplate="report t = %{customdata:.1f} s<extra></extra>",
                                   marker={"size": 2, "color": cols, "symbol": "circle-open"}),
                      **scene)
        fig.add_trace(go.Scatter3d(x=[], y=[], z=[], mode="lines",
                                   name="latest report to truth", line={"color": "#000000",
                                                                        "width": 4}), **scene)



def _add_panels(fig: go.Figure, data: ReplayData, col: int) -> None:
    """The 2-D panels (separation, bank, load factor, thrust: rows 1-4 of column ``col``) and
    their time cursors (one layout shape per panel)."""
    import plotly.graph_objects as go

    idx = _frame_indices(data.t_s.size)
    t = data.t_s[idx]
    k_obs = len(data.obstacle_ids)
    sep = data.separation_m[:, idx]
    max_r = float(data.obstacle_radii_m.max()) if k_obs else 0.0
    for k, oid in enumerate(data.obstacle_ids):
        colour = _COLOURS[k % len(_COLOURS)]
        fig.add_trace(go.Scatter(x=_f32(t), y=_f32(sep[k]), mode="lines", name=f"{oid}",
                                 line={"color": colour, "width": 2}, legendgroup=oid,
                                 showlegend=True,
                                 hovertemplate=f"{oid}: %{{y:.1f}} m at %{{x:.1f}} s"
                                               "<extra></extra>"), row=1, col=col)
        fig.add_trace(go.Scatter(x=[float(t[0]), float(t[-1])],
                                 y=[float(data.obstacle_radii_m[k])] * 2, mode="lines",
                                 line={"color": colour, "width": 1.2, "dash": "dash"},
                                 name=f"{oid} zone radius", showlegend=False, hoverinfo="name"),
                      row=1, col=col)
    if data.replans:
        _, text, colours = _replan_marks(data)
        rt = [float(r["t_s"]) for r in data.replans]
        fig.add_trace(go.Scatter(x=rt, y=[0.0] * len(rt), mode="markers", name="replans (2-D)",
                                 showlegend=False, text=text, hoverinfo="text",
                                 marker={"symbol": "triangle-up", "size": 7, "color": colours}),
                      row=1, col=col)
    if k_obs:
        finite = sep[np.isfinite(sep)]
        top = min(float(finite.max()) if finite.size else 5 * max_r, 5.0 * max_r)
        fig.update_yaxes(range=[-0.04 * top, top * 1.04], row=1, col=col)
    inputs = (("bank_deg", data.bank_deg[idx], 2), ("load_factor", data.load_factor[idx], 3),
              ("thrust_n", data.thrust_n[idx], 4))
    for name, values, row in inputs:
        fig.add_trace(go.Scatter(x=_f32(t), y=_f32(values), mode="lines", showlegend=False,
                                 name=name, line={"color": _AIRCRAFT, "width": 1.6}),
                      row=row, col=col)
        if name in data.limits:
            low, high = data.limits[name]
            for bound in (low, high):
                fig.add_trace(go.Scatter(x=[float(t[0]), float(t[-1])], y=[bound, bound],
                                         mode="lines", showlegend=False,
                                         name=f"{name} limit {bound:g}", hoverinfo="name",
                                         line={"color": _LIMIT, "width": 1, "dash": "dot"}),
                              row=row, col=col)
            span = high - low
            vals = values[np.isfinite(values)]
            vlo = min(low, float(vals.min()) if vals.size else low)
            vhi = max(high, float(vals.max()) if vals.size else high)
            fig.update_yaxes(range=[vlo - 0.06 * span, vhi + 0.06 * span], row=row, col=col)
    fig.update_xaxes(range=[float(t[0]), float(t[-1])], col=col)
    fig.update_xaxes(title_text="time (s)", row=4, col=col)
    # one cursor shape per 2-D panel, moved by the script
    for row in range(1, 5):
        fig.add_vline(x=float(t[0]), line={"color": "#555555", "width": 1}, row=row, col=col)



def _scene_layout(fig: go.Figure, data: ReplayData, domain_x: Sequence[float]) -> None:
    """Axes, aspect and camera of the 3-D view, and the note on its vertical scale."""
    ranges, aspect, exaggeration = _scene_ranges(data)
    # The 3-D axes' text is turned into triangles in the browser (plotly's gl3d vectorises
    # every tick label and title: with software WebGL, most of the scene's opening time), so
    # few ticks and short titles; the vertical scale is told in an ordinary 2-D annotation.
    ticks = {"nticks": _SCENE_TICKS, "tickfont": {"size": 10}}
    fig.update_scenes(xaxis={"title": "x (m)", "range": ranges["x"], **ticks},
                      yaxis={"title": "y (m)", "range": ranges["y"], **ticks},
                      zaxis={"title": "z (m)", "range": ranges["z"], **ticks},
                      aspectmode="manual", aspectratio=aspect,
                      domain={"x": list(domain_x), "y": [0.0, 1.0]},
                      camera={"eye": {"x": -0.35, "y": -2.0, "z": 1.1}})
    if exaggeration > 1.05:
        fig.add_annotation(text=f"vertical scale x{exaggeration:.3g} (zones drawn as "
                                f"ellipsoids)", xref="paper", yref="paper",
                           x=domain_x[0] + 0.01, y=0.0,
                           xanchor="left", yanchor="bottom", showarrow=False,
                           font={"size": 11, "color": "#444444"})


_PANEL_TITLES = ("separation to each obstacle's centre (m)", "bank angle (deg)",
                 "load factor (-)", "thrust (N)")
_HEIGHT = 700


def replay_figure(data: ReplayData) -> go.Figure:
    """The replay as one plotly figure at the first time, e.g. for a notebook
    (``replay_figure(data).show()``); the page draws the same traces as two figures
    (:func:`replay_figures`).

    Traces, in order: 0 the aircraft and the obstacles' centres (markers), 1 plan in force,
    2 reference, 3 flown path, 4 replan markers, 5 every zone (one mesh), 6 every obstacle's
    track; with reports, 7 the reports and 8 the latest report joined to the truth; then the
    2-D panels. The 3-D view has few traces on purpose: each is a WebGL object, and setting
    them up is most of the 3-D view's opening time.

    Parameters
    ----------
    data : ReplayData
        What to draw.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    from plotly.subplots import make_subplots

    fig = make_subplots(
        rows=4, cols=2, column_widths=[0.58, 0.42], horizontal_spacing=0.07,
        vertical_spacing=0.05, shared_xaxes=True,
        specs=[[{"type": "scene", "rowspan": 4}, {"type": "xy"}], [None, {"type": "xy"}],
               [None, {"type": "xy"}], [None, {"type": "xy"}]],
        subplot_titles=("", *_PANEL_TITLES))
    _add_scene(fig, data, row=1, col=1)
    _add_panels(fig, data, col=2)
    _scene_layout(fig, data, (0.0, 0.56))
    title = f"<b>{data.scenario}</b>: replay"
    if data.description:
        title += f"<br><span style='font-size:12px'>{data.description}</span>"
    fig.update_layout(template="simple_white", title={"text": title, "x": 0.01},
                      height=_HEIGHT,
                      margin={"l": 10, "r": 10, "t": 70, "b": 40, "autoexpand": False},
                      legend={"x": 0.0, "y": 0.98, "xanchor": "left", "yanchor": "top",
                              "font": {"size": 10}, "bgcolor": "rgba(255,255,255,0.6)"},
                      uirevision="replay")
    return fig


def _panels_figure(data: ReplayData) -> go.Figure:
    """The 2-D panels as one plotly figure: rows separation, bank, load factor, thrust, and
    one time cursor (a layout shape) per panel."""
    from plotly.subplots import make_subplots

    panels = make_subplots(rows=4, cols=1, vertical_spacing=0.06, shared_xaxes=True,
                           subplot_titles=_PANEL_TITLES)
    _add_panels(panels, data, col=1)
    # fixed margins: auto-expanding ones make plotly draw everything twice
    panels.update_layout(template="simple_white", height=_HEIGHT,
                         margin={"l": 64, "r": 12, "t": 28, "b": 44, "autoexpand": False},
                         legend={"x": 1.0, "y": 1.0, "xanchor": "right", "yanchor": "top",
                                 "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
                         uirevision="replay")
    return panels


def replay_figures(data: ReplayData) -> tuple[go.Figure, go.Figure]:
    """The replay's 3-D view and 2-D panels as two plotly figures at the first time.

    The page draws the panels figure; its 3-D view is the page's own canvas drawing of the
    same things (plotly's WebGL scene took longer to open than the goal allows), and the
    3-D figure here is for a notebook or for a static image. Traces of the 3-D figure in the
    order of :func:`replay_figure` (0-6, with reports 7-8); the panels' figure holds the 2-D
    traces and one time cursor (a layout shape) per panel.

    Parameters
    ----------
    data : ReplayData
        What to draw.

    Returns
    -------
    tuple of plotly.graph_objects.Figure
        ``(scene, panels)``.
    """
    from plotly.subplots import make_subplots

    scene = make_subplots(rows=1, cols=1, specs=[[{"type": "scene"}]])
    _add_scene(scene, data, row=1, col=1)
    _scene_layout(scene, data, (0.0, 1.0))
    scene.update_layout(template="simple_white", height=_HEIGHT,
                        margin={"l": 0, "r": 0, "t": 24, "b": 0, "autoexpand": False},
                        legend={"x": 0.0, "y": 1.0, "xanchor": "left", "yanchor": "top",
                                "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
                        uirevision="replay")
    return scene, _panels_figure(data)


def _thinned_plans(plans: Sequence[tuple[float, float, NDArray[np.float64]]],
                   ) -> list[dict[str, Any]]:
    """The plans for the page, at most :data:`MAX_PLAN_POINTS` positions in all."""
    total = sum(pos.shape[0] for _, _, pos in plans)
    stride = max(1, math.ceil(total / MAX_PLAN_POINTS))
    out = []
    for t0, dt, pos in plans:
        picked = pos[::stride]
        if (pos.shape[0] - 1) % stride:
            picked = np.vstack([picked, pos[-1:]])        # keep the horizon's end
        out.append({"t0": t0, "dt": dt * stride, "p": _round(picked, 1)})
    return out


def _nice_ticks(lo: float, hi: float, count: int = _SCENE_TICKS) -> list[float]:
    """About ``count`` round tick values inside ``[lo, hi]``."""
    span = hi - lo
    if not span > 0:
        return [round(lo, 1)]
    raw = span / count
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    ticks = [first + q * step for q in range(int((hi - first) / step + 1e-9) + 1)]
    return [round(v) if step >= 1 else round(v, 6) for v in ticks]


def _view_payload(data: ReplayData) -> dict[str, Any]:
    """The 3-D view's box, scale, ticks and opening camera (see :func:`_scene_ranges`)."""
    ranges, aspect, exaggeration = _scene_ranges(data)
    centre = [0.5 * (ranges[a][0] + ranges[a][1]) for a in "xyz"]
    base = (ranges["x"][1] - ranges["x"][0]) / aspect["x"]
    eye = (-1.25, -1.75, 1.8)                  # from behind the start, to the left, above
    return {"centre": _round(centre, 2), "base": round(base, 3),
            "half": [round(aspect[a] / 2.0, 6) for a in "xyz"],
            "exaggeration": round(exaggeration, 6),
            "ticks": {a: _nice_ticks(*ranges[a]) for a in "xyz"},
            "azimuth": round(math.atan2(eye[1], eye[0]), 6),
            "elevation": round(math.atan2(eye[2], math.hypot(eye[0], eye[1])), 6)}


def _frames_payload(data: ReplayData, panels: go.Figure) -> dict[str, Any]:
    """The data the page's script reads: per frame the aircraft's and every obstacle's
    position, the reference, the plans, the reports, the replans and the 3-D view's box
    (``panels``: the 2-D figure, whose layout shapes are the time cursors)."""
    idx = _frame_indices(data.t_s.size)
    t = data.t_s[idx]
    rp, text, _ = _replan_marks(data)
    return {
        "t": _round(t, 3),
        "aircraft": _round(data.position_m[idx], 1),
        "reference": _round(data.reference_m[idx], 1),
        "obstacles": [{"id": oid, "r": float(data.obstacle_radii_m[k]),
                       "appears": float(data.obstacle_appears_s[k]),
                       "colour": _COLOURS[k % len(_COLOURS)],
                       "c": _round(data.obstacle_positions_m[k, idx], 1),
                       "rt": _round(data.reported[oid][0], 2) if oid in data.reported else [],
                       "rp": _round(data.reported[oid][1], 1) if oid in data.reported else []}
                      for k, oid in enumerate(data.obstacle_ids)],
        "plans": _thinned_plans(data.plans),
        "replans": [{"t": float(r["t_s"]), "p": _round(rp[m], 1),
                     "popup": r.get("reason") == "pop-up", "text": text[m]}
                    for m, r in enumerate(data.replans)],
        "view": _view_payload(data),
        "shapes": len(panels.layout.shapes),
    }


_SCRIPT = r"""
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("replay-data").textContent);
  var box = document.getElementById("replay-scene-box");
  var canvas = document.getElementById("replay-scene");
  var tip = document.getElementById("replay-tip");
  var legend = document.getElementById("replay-legend");
  var panels = document.getElementById("replay-panels");
  var slider = document.getElementById("replay-time");
  var label = document.getElementById("replay-label");
  var play = document.getElementById("replay-play");
  var speed = document.getElementById("replay-speed");
  var note = document.getElementById("replay-panels-note");
  var ctx = canvas.getContext("2d");
  var V = D.view, n = D.t.length, timer = null, frame = 0, panelsDrawn = false;
  var PLAN = "#111111", AIRCRAFT = "#1f77b4", POPUP = "#9467bd", REF = "#888888";
  slider.max = String(n - 1);
  function lastAtOrBefore(times, t) {
    var lo = 0, hi = times.length - 1, ans = -1;
    while (lo <= hi) { var mid = (lo + hi) >> 1;
      if (times[mid] <= t + 1e-9) { ans = mid; lo = mid + 1; } else { hi = mid - 1; } }
    return ans;
  }
  var planT0 = D.plans.map(function (p) { return p.t0; });

  // ------------------------------------------------------------------ what frame i shows
  function state(i) {
    var t = D.t[i], out = {t: t, aircraft: D.aircraft[i], plan: [], zones: [], links: []};
    var j = lastAtOrBefore(planT0, t);
    if (j >= 0) {             // the plan in force, from the aircraft's time onwards
      var P = D.plans[j], s = Math.max(0, Math.floor((t - P.t0) / P.dt + 1e-9));
      out.plan = P.p.slice(s);
    }
    D.obstacles.forEach(function (o, k) {
      if (t < o.appears - 1e-9) { return; }
      var c = o.c[i];
      out.zones.push({k: k, c: c, r: o.r});
      var m = lastAtOrBefore(o.rt, t);
      if (m >= 0) { out.links.push({k: k, q: o.rp[m], c: c}); }
    });
    return out;
  }

  // ------------------------------------------------------------------------- the camera
  // Orthographic. Box coordinates: horizontal (x - cx) / base, vertical (z - cz) * ex / base.
  var cam = {az: V.azimuth, el: V.elevation, zoom: 1, px: 0, py: 0};
  var W = 0, H = 0, dpr = 1, fit = 1, R = null, U = null, F = null;
  function toBox(p) {
    return [(p[0] - V.centre[0]) / V.base, (p[1] - V.centre[1]) / V.base,
            (p[2] - V.centre[2]) * V.exaggeration / V.base];
  }
  function axes() {
    var ce = Math.cos(cam.el), e = [ce * Math.cos(cam.az), ce * Math.sin(cam.az), Math.sin(cam.el)];
    F = [-e[0], -e[1], -e[2]];
    var r = [F[1], -F[0], 0], rn = Math.hypot(r[0], r[1]) || 1;
    R = [r[0] / rn, r[1] / rn, 0];
    U = [R[1] * F[2] - R[2] * F[1], R[2] * F[0] - R[0] * F[2], R[0] * F[1] - R[1] * F[0]];
  }
  function projB(b) {          // box coordinates to CSS pixels
    var s = fit * cam.zoom;
    return [W / 2 + cam.px + s * (b[0] * R[0] + b[1] * R[1] + b[2] * R[2]),
            H / 2 + cam.py - s * (b[0] * U[0] + b[1] * U[1] + b[2] * U[2])];
  }
  function proj(p) { return projB(toBox(p)); }
  var corners = [];
  [-1, 1].forEach(function (a) { [-1, 1].forEach(function (b) { [-1, 1].forEach(function (c) {
    corners.push([a * V.half[0], b * V.half[1], c * V.half[2]]); }); }); });
  function refit() {          // the box fills the canvas at zoom 1
    axes();
    var xs = corners.map(function (c) { return c[0] * R[0] + c[1] * R[1] + c[2] * R[2]; });
    var ys = corners.map(function (c) { return c[0] * U[0] + c[1] * U[1] + c[2] * U[2]; });
    var w = Math.max.apply(null, xs) - Math.min.apply(null, xs);
    var h = Math.max.apply(null, ys) - Math.min.apply(null, ys);
    fit = Math.min((W - 90) / (w || 1), (H - 90) / (h || 1));
  }
  function resize() {
    var r = canvas.getBoundingClientRect();
    dpr = Math.min(2, Math.max(1, window.devicePixelRatio || 1));
    W = Math.max(1, r.width); H = Math.max(1, r.height);
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
    refit();
  }

  // ---------------------------------------------------------------------------- drawing
  var hidden = {};
  var hoverables = [];
  function clip(a, b) {        // the part of segment a-b (box coordinates) inside the box
    var t0 = 0, t1 = 1;
    for (var i = 0; i < 3; i++) {
      var d = b[i] - a[i], h = V.half[i] * 1.0001;
      if (Math.abs(d) < 1e-12) { if (Math.abs(a[i]) > h) { return null; } continue; }
      var u = (-h - a[i]) / d, w = (h - a[i]) / d;
      if (u > w) { var tmp = u; u = w; w = tmp; }
      t0 = Math.max(t0, u); t1 = Math.min(t1, w);
      if (t0 > t1) { return null; }
    }
    return [t0, t1];
  }
  function polyline(pts, colour, width, dash, alpha) {
    // clipped to the box, as an axis range clips a plot
    ctx.beginPath();
    var prev = null, pen = false;
    for (var q = 0; q < pts.length; q++) {
      if (pts[q] === null) { prev = null; pen = false; continue; }
      var b = toBox(pts[q]);
      if (prev === null) { prev = b; continue; }
      var c = clip(prev, b);
      if (c === null) { pen = false; prev = b; continue; }
      var s0 = projB([prev[0] + c[0] * (b[0] - prev[0]), prev[1] + c[0] * (b[1] - prev[1]),
                      prev[2] + c[0] * (b[2] - prev[2])]);
      var s1 = projB([prev[0] + c[1] * (b[0] - prev[0]), prev[1] + c[1] * (b[1] - prev[1]),
                      prev[2] + c[1] * (b[2] - prev[2])]);
      if (!pen || c[0] > 0) { ctx.moveTo(s0[0], s0[1]); }
      ctx.lineTo(s1[0], s1[1]);
      pen = c[1] >= 1;
      prev = b;
    }
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.globalAlpha = alpha || 1;
    ctx.setLineDash(dash || []); ctx.stroke(); ctx.setLineDash([]); ctx.globalAlpha = 1;
  }
  function dot(p, r, fill, stroke) {
    var s = proj(p);
    ctx.beginPath(); ctx.arc(s[0], s[1], r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 1; ctx.stroke(); }
    return s;
  }
  function ellipse(c, radius, flat, fill, stroke, dash) {
    // the outline of an ellipsoid (semi-axes r, r, r * ex) or of its equator (flat) seen
    // along the camera: the image of the unit ball under the projection
    var a = radius / V.base * fit * cam.zoom, cz = flat ? 0 : a * V.exaggeration;
    var m0 = [R[0] * a, R[1] * a, R[2] * cz], m1 = [U[0] * a, U[1] * a, U[2] * cz];
    var sxx = m0[0] * m0[0] + m0[1] * m0[1] + m0[2] * m0[2];
    var syy = m1[0] * m1[0] + m1[1] * m1[1] + m1[2] * m1[2];
    var sxy = -(m0[0] * m1[0] + m0[1] * m1[1] + m0[2] * m1[2]);    // screen y points down
    var mid = 0.5 * (sxx + syy), d = Math.sqrt(0.25 * (sxx - syy) * (sxx - syy) + sxy * sxy);
    var ang = 0.5 * Math.atan2(2 * sxy, sxx - syy), s = proj(c);
    ctx.beginPath();
    ctx.ellipse(s[0], s[1], Math.sqrt(mid + d), Math.sqrt(Math.max(0, mid - d)), ang, 0,
                2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 1; ctx.setLineDash(dash || []);
      ctx.stroke(); ctx.setLineDash([]); }
  }
  function rgba(hex, a) {
    var v = parseInt(hex.slice(1), 16);
    return "rgba(" + (v >> 16) + "," + ((v >> 8) & 255) + "," + (v & 255) + "," + a + ")";
  }
  function drawBox() {
    var h = V.half, e = [-F[0], -F[1], -F[2]];
    ctx.lineWidth = 1; ctx.strokeStyle = "#d0d0d0";
    ctx.beginPath();
    corners.forEach(function (c, i) { corners.forEach(function (d, j) {
      var diff = (c[0] !== d[0]) + (c[1] !== d[1]) + (c[2] !== d[2]);
      if (diff === 1 && i < j) { var a = projB(c), b = projB(d);
        ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); } }); });
    ctx.stroke();
    // floor grid at the ticks
    var zb = -h[2], centre = projB([0, 0, 0]);
    ctx.strokeStyle = "#eeeeee"; ctx.beginPath();
    V.ticks.x.forEach(function (x) { var b = toBox([x, 0, 0])[0];
      var a = projB([b, -h[1], zb]), c = projB([b, h[1], zb]);
      ctx.moveTo(a[0], a[1]); ctx.lineTo(c[0], c[1]); });
    V.ticks.y.forEach(function (y) { var b = toBox([0, y, 0])[1];
      var a = projB([-h[0], b, zb]), c = projB([h[0], b, zb]);
      ctx.moveTo(a[0], a[1]); ctx.lineTo(c[0], c[1]); });
    ctx.stroke();
    // tick labels on the box edges nearest the viewer, pushed away from the box's centre
    var nx = e[0] < 0 ? -h[0] : h[0], ny = e[1] < 0 ? -h[1] : h[1];
    ctx.fillStyle = "#444444"; ctx.font = "11px sans-serif";
    ctx.textAlign = "center"; ctx.textBaseline = "middle";
    function text(b, s, push) {
      var p = projB(b), dx = p[0] - centre[0], dy = p[1] - centre[1];
      var l = Math.hypot(dx, dy) || 1;
      ctx.fillText(s, p[0] + push * dx / l, p[1] + push * dy / l);
    }
    V.ticks.x.forEach(function (x) { text([toBox([x, 0, 0])[0], ny, zb], String(x), 16); });
    V.ticks.y.forEach(function (y) { text([nx, toBox([0, y, 0])[1], zb], String(y), 20); });
    V.ticks.z.forEach(function (z) {
      text([-nx, -ny, toBox([0, 0, z])[2]], String(z), 24); });
    ctx.font = "12px sans-serif"; ctx.fillStyle = "#222222";
    text([0, ny, zb], "x (m)", 34);
    text([nx, 0, zb], "y (m)", 40);
    var top = projB([-nx, -ny, h[2]]);
    ctx.fillText("z (m)", top[0], top[1] - 36);
  }
  function draw3d() {
    var st = state(frame);
    hoverables = [];
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, H);
    ctx.lineJoin = "round"; ctx.lineCap = "round";
    drawBox();
    D.obstacles.forEach(function (o, k) {
      if (hidden.tracks || hidden["o" + k]) { return; }
      var pts = o.c.map(function (c, m) { return D.t[m] >= o.appears - 1e-9 ? c : null; });
      polyline(pts, o.colour, 1.5, [2, 4], 0.9);
    });
    if (!hidden.reference) { polyline(D.reference, REF, 1.5, [7, 5]); }
    if (!hidden.flown) {
      // up to the selected time, then faint: where it will fly
      polyline(D.aircraft.slice(0, frame + 1), AIRCRAFT, 2, null, 0.8);
      polyline(D.aircraft.slice(frame), AIRCRAFT, 1.5, null, 0.3);
      for (var m = 0; m < n; m += 2) {
        hoverables.push({s: proj(D.aircraft[m]), text: "flown: t = " + D.t[m].toFixed(1) + " s",
                         weight: 0.6});
      }
    }
    if (!hidden.replans) {
      D.replans.forEach(function (r) {
        var s = dot(r.p, r.popup ? 3.5 : 2.5, r.popup ? POPUP : "#9a9a9a", null);
        hoverables.push({s: s, text: r.text, weight: 1});
      });
    }
    if (!hidden.reports) {
      D.obstacles.forEach(function (o, k) {
        if (hidden["o" + k]) { return; }
        o.rp.forEach(function (p, m) {
          var s = dot(p, 2, null, rgba(o.colour, 0.7));
          hoverables.push({s: s, text: o.id + " report t = " + o.rt[m].toFixed(1) + " s",
                           weight: 0.8});
        });
      });
    }
    if (!hidden.zones) {
      st.zones.forEach(function (z) {
        if (hidden["o" + z.k]) { return; }
        // a zone wholly outside the box is not drawn (its centre and track are)
        var b = toBox(z.c), rb = z.r / V.base;
        if (Math.abs(b[0]) > V.half[0] + rb || Math.abs(b[1]) > V.half[1] + rb) { return; }
        var col = D.obstacles[z.k].colour;
        ellipse(z.c, z.r, false, rgba(col, 0.16), rgba(col, 0.75));
        ellipse(z.c, z.r, true, null, rgba(col, 0.55), [4, 3]);
      });
    }
    st.zones.forEach(function (z) {
      if (hidden["o" + z.k]) { return; }
      var o = D.obstacles[z.k], s = dot(z.c, 4, o.colour, "#ffffff");
      var dd = Math.hypot(z.c[0] - st.aircraft[0], z.c[1] - st.aircraft[1],
                          z.c[2] - st.aircraft[2]);
      hoverables.push({s: s, text: o.id + " at t = " + st.t.toFixed(1) + " s: "
                       + dd.toFixed(0) + " m from the aircraft (zone " + o.r + " m)", weight: 2});
    });
    if (!hidden.links) {
      st.links.forEach(function (l) {
        if (!hidden["o" + l.k]) { polyline([l.q, l.c], "#000000", 2.5); }
      });
    }
    if (!hidden.plan && st.plan.length) {
      polyline([st.aircraft].concat(st.plan), PLAN, 3);
    }
    var a = proj(st.aircraft);
    ctx.beginPath();
    ctx.moveTo(a[0], a[1] - 8); ctx.lineTo(a[0] + 6, a[1]); ctx.lineTo(a[0], a[1] + 8);
    ctx.lineTo(a[0] - 6, a[1]); ctx.closePath();
    ctx.fillStyle = AIRCRAFT; ctx.fill(); ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 1.5;
    ctx.stroke();
    hoverables.push({s: a, text: "aircraft at t = " + st.t.toFixed(1) + " s, z = "
                     + st.aircraft[2].toFixed(1) + " m", weight: 3});
    // the distance to each known obstacle at the selected time, top right (a projection
    // cannot show whether the aircraft is in front of a zone or inside it)
    ctx.font = "12px sans-serif"; ctx.textAlign = "right"; ctx.textBaseline = "top";
    st.zones.forEach(function (z, m) {
      var o = D.obstacles[z.k];
      var dd = Math.hypot(z.c[0] - st.aircraft[0], z.c[1] - st.aircraft[1],
                          z.c[2] - st.aircraft[2]);
      ctx.fillStyle = dd < o.r ? "#d62728" : o.colour;
      ctx.fillText(o.id + ": " + dd.toFixed(0) + " m from the centre (zone " + o.r + " m)"
                   + (dd < o.r ? ", INSIDE" : ""), W - 8, 6 + 16 * m);
    });
    if (V.exaggeration > 1.05) {
      ctx.font = "11px sans-serif"; ctx.fillStyle = "#444444";
      ctx.textAlign = "left"; ctx.textBaseline = "bottom";
      ctx.fillText("vertical scale x" + V.exaggeration.toPrecision(3).replace(/\.?0+$/, "")
                   + " (zones drawn as ellipsoids)", 8, H - 6);
    }
    ctx.font = "11px sans-serif"; ctx.fillStyle = "#888888"; ctx.textAlign = "right";
    ctx.textBaseline = "bottom";
    ctx.fillText("drag: rotate, shift-drag: pan, wheel: zoom, double-click: reset", W - 8, H - 6);
    drawnState = st;
  }
  var drawnState = null, pending = false;
  function redraw() {          // at most one 3-D draw per animation frame
    if (pending) { return; }
    pending = true;
    requestAnimationFrame(function () { pending = false; draw3d(); });
  }

  // ------------------------------------------------------------------- legend and hover
  var items = [["plan", "plan in force", PLAN, "line"],
               ["aircraft", "aircraft", AIRCRAFT, "diamond"],
               ["reference", "reference", REF, "dash"],
               ["flown", "flown path", AIRCRAFT, "line"],
               ["replans", "replans (pop-ups purple)", POPUP, "dot"]];
  if (D.obstacles.length) {
    items.push(["zones", "protection zones (at the selected time)", D.obstacles[0].colour, "zone"],
               ["tracks", "obstacle tracks (truth)", D.obstacles[0].colour, "dash"]);
  }
  if (D.obstacles.some(function (o) { return o.rt.length; })) {
    items.push(["reports", "surveillance reports", D.obstacles[0].colour, "ring"],
               ["links", "latest report to truth", "#000000", "line"]);
  }
  D.obstacles.forEach(function (o, k) { items.push(["o" + k, o.id, o.colour, "zone"]); });
  items.forEach(function (it) {
    var row = document.createElement("div");
    row.className = "replay-item"; row.dataset.layer = it[0];
    var sw = document.createElement("span");
    sw.className = "replay-swatch replay-" + it[3]; sw.style.color = it[2];
    row.appendChild(sw); row.appendChild(document.createTextNode(it[1]));
    if (it[0] !== "aircraft") {
      row.addEventListener("click", function () {
        hidden[it[0]] = !hidden[it[0]]; row.classList.toggle("off", !!hidden[it[0]]); redraw();
      });
    }
    legend.appendChild(row);
  });
  var drag = null;
  canvas.addEventListener("pointerdown", function (ev) {
    drag = {x: ev.clientX, y: ev.clientY, pan: ev.shiftKey || ev.button !== 0};
    canvas.setPointerCapture(ev.pointerId); tip.hidden = true;
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  canvas.addEventListener("pointermove", function (ev) {
    if (drag) {
      var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      drag.x = ev.clientX; drag.y = ev.clientY;
      if (drag.pan) { cam.px += dx; cam.py += dy; }
      else { cam.az -= dx * 0.008;
        cam.el = Math.max(-1.55, Math.min(1.55, cam.el + dy * 0.008)); axes(); }
      redraw(); return;
    }
    var r = canvas.getBoundingClientRect(), x = ev.clientX - r.left, y = ev.clientY - r.top;
    var best = null, bd = 100;
    hoverables.forEach(function (h) {
      var d = (h.s[0] - x) * (h.s[0] - x) + (h.s[1] - y) * (h.s[1] - y);
      d = d / (h.weight * h.weight);
      if (d < bd) { bd = d; best = h; }
    });
    if (best) { tip.textContent = best.text; tip.style.left = (x + 12) + "px";
      tip.style.top = (y + 8) + "px"; tip.hidden = false; } else { tip.hidden = true; }
  });
  canvas.addEventListener("pointerleave", function () { tip.hidden = true; });
  canvas.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    var f = Math.exp(-ev.deltaY * 0.0015), r = canvas.getBoundingClientRect();
    var x = ev.clientX - r.left - W / 2, y = ev.clientY - r.top - H / 2;
    cam.px = x - (x - cam.px) * f; cam.py = y - (y - cam.py) * f;      // zoom about the pointer
    cam.zoom *= f; redraw();
  }, {passive: false});
  canvas.addEventListener("dblclick", function () {
    cam = {az: V.azimuth, el: V.elevation, zoom: 1, px: 0, py: 0}; refit(); redraw();
  });
  if (window.ResizeObserver) {
    new ResizeObserver(function () { resize(); redraw(); }).observe(box);
  }

  // ------------------------------------------------------------------------- the panels
  function cursors(t) {
    var lay = {};
    for (var s = 0; s < D.shapes; s++) { lay["shapes[" + s + "].x0"] = t;
      lay["shapes[" + s + "].x1"] = t; }
    return lay;
  }
  function show(i) {
    frame = i;
    label.textContent = "t = " + D.t[i].toFixed(1) + " s";
    redraw();
    return panelsDrawn ? Plotly.relayout(panels, cursors(D.t[i])) : Promise.resolve();
  }
  window.replayDraw = function (i) {
    slider.value = String(i);
    return show(+i).then(function () { return new Promise(function (r) {
      requestAnimationFrame(function () { r(); }); }); });
  };
  slider.addEventListener("input", function () { show(+slider.value); });
  function stop() {
    if (timer) { clearInterval(timer); timer = null; }
    play.textContent = "\u25B6 play";
  }
  play.addEventListener("click", function () {
    if (timer) { stop(); return; }
    if (+slider.value >= n - 1) { slider.value = "0"; }
    play.textContent = "\u275A\u275A pause";
    var dt = n > 1 ? (D.t[n - 1] - D.t[0]) / (n - 1) : 1;
    timer = setInterval(function () {
      var steps = Math.max(1, Math.round(+speed.value * 0.05 / dt));
      var i = Math.min(n - 1, +slider.value + steps);
      slider.value = String(i); show(i);
      if (i >= n - 1) { stop(); }
    }, 50);
  });
  function painted() {          // two animation frames: what was drawn is on screen
    return new Promise(function (resolve) {
      requestAnimationFrame(function () { requestAnimationFrame(resolve); });
    });
  }
  // The 3-D view first (this script draws it: no library), then plotly.js (unpacked from
  // the page) and the 2-D panels at the slider's time then.
  // plotly.js: unpacked while the 3-D view is drawn (the browser decompresses off the main
  // thread), run once the view is on screen
  var unpacked = fetch("data:application/gzip;base64,"
                       + document.getElementById("replay-plotlyjs").textContent)
    .then(function (r) {
      return new Response(r.body.pipeThrough(new DecompressionStream("gzip"))).blob();
    });
  function loadPlotly() {
    return unpacked.then(function (b) {
      return new Promise(function (resolve, reject) {
        var s = document.createElement("script");
        s.src = URL.createObjectURL(new Blob([b], {type: "text/javascript"}));
        s.onload = function () { URL.revokeObjectURL(s.src); resolve(); };
        s.onerror = function () { reject(new Error("plotly.js did not load")); };
        document.head.appendChild(s);
      });
    }).then(function () { performance.mark("replay:plotly-js"); });
  }
  resize();
  label.textContent = "t = " + D.t[0].toFixed(1) + " s";
  draw3d();
  window.replaySceneReady = painted().then(function () {
    performance.mark("replay:scene");
    window.replaySceneMs = performance.now();
  });
  var panelsStarted = null;
  function drawPanels() {
    if (panelsStarted) { return panelsStarted; }
    var F2 = JSON.parse(document.getElementById("replay-panels-figure").textContent);
    var t = D.t[frame];
    (F2.layout.shapes || []).forEach(function (sh) { sh.x0 = t; sh.x1 = t; });
    panelsStarted = Plotly.newPlot(panels, F2.data, F2.layout, F2.config).then(function () {
      panelsDrawn = true; note.hidden = true;
      if (D.t[frame] !== t) { return Plotly.relayout(panels, cursors(D.t[frame])); }
    }).then(painted).then(function () {
      performance.mark("replay:interactive");
      window.replayReadyMs = performance.now();
      document.body.dataset.replay = "ready";
    });
    return panelsStarted;
  }
  document.body.dataset.replay = "scene";
  // tests may hold plotly.js and the panels back (window.replayHoldPanels, set before the
  // page runs) and let them come with window.replayDrawPanels()
  window.replayReady = window.replaySceneReady.then(function () {
    if (!window.replayHoldPanels) { return loadPlotly().then(drawPanels); }
    return new Promise(function (resolve, reject) {
      window.replayDrawPanels = function () {
        return loadPlotly().then(drawPanels).then(resolve, reject); };
    });
  });
  window.replayReady.catch(function (err) {
    note.textContent = "the 2-D panels could not be drawn: " + err;
    console.error(err);
  });
  window.replayView = {
    frame: function () { return frame; },
    drawn: function () { return JSON.parse(JSON.stringify(drawnState)); },
    project: function (p) { return proj(p); },
    canvasOffset: function () { var r = canvas.getBoundingClientRect(); return [r.left, r.top]; }
  };
})();
"""

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 8px; color: #222; }}
#replay-title {{ margin: 2px 10px; font-size: 15px; }}
#replay-title span {{ font-weight: normal; font-size: 12px; color: #555; }}
#replay-controls {{ display: flex; gap: 12px; align-items: center; margin: 4px 10px; }}
#replay-time {{ flex: 1; }}
#replay-label {{ font-family: monospace; min-width: 9em; }}
#replay-plots {{ display: flex; height: {height}px; }}
#replay-scene-box {{ flex: 0 0 57%; position: relative; }}
#replay-scene {{ width: 100%; height: 100%; display: block; cursor: grab; touch-action: none; }}
#replay-panels-box {{ flex: 1; min-width: 0; position: relative; }}
#replay-panels {{ height: {height}px; }}
#replay-panels-note {{ position: absolute; top: 45%; width: 100%; text-align: center;
  color: #888; font-size: 14px; pointer-events: none; }}
#replay-legend {{ position: absolute; left: 6px; top: 4px; font-size: 11px;
  background: rgba(255,255,255,0.75); padding: 2px 4px; user-select: none; }}
.replay-item {{ cursor: pointer; line-height: 16px; }}
.replay-item.off {{ opacity: 0.35; }}
.replay-swatch {{ display: inline-block; width: 18px; height: 9px; margin-right: 5px;
  vertical-align: middle; box-sizing: border-box; }}
.replay-line {{ border-bottom: 3px solid; height: 6px; }}
.replay-dash {{ border-bottom: 2px dashed; height: 6px; }}
.replay-dot {{ width: 7px; height: 7px; border-radius: 50%; background: currentColor;
  margin: 0 11px 0 5px; }}
.replay-ring {{ width: 7px; height: 7px; border-radius: 50%; border: 1px solid;
  margin: 0 11px 0 5px; }}
.replay-zone {{ border-radius: 50%; border: 1px solid; background: currentColor;
  opacity: 0.6; width: 14px; height: 9px; margin: 0 9px 0 2px; }}
.replay-diamond {{ width: 8px; height: 8px; background: currentColor;
  transform: rotate(45deg); margin: 0 10px 0 5px; }}
#replay-tip {{ position: absolute; pointer-events: none; background: rgba(255,255,255,0.95);
  border: 1px solid #999; font-size: 12px; padding: 2px 5px; white-space: nowrap; }}
</style></head>
<body data-replay="loading">
<div id="replay-title"><b>{scenario}</b>: replay <span>{description}</span></div>
<div id="replay-controls">
<button id="replay-play" type="button">&#9654; play</button>
<label>speed <select id="replay-speed">
<option value="1">x1</option><option value="5">x5</option>
<option value="10" selected>x10</option><option value="30">x30</option></select></label>
<input id="replay-time" type="range" min="0" max="0" step="1" value="0"
 aria-label="time">
<span id="replay-label">t = 0.0 s</span>
</div>
<div id="replay-plots" data-plotlyjs="{plotlyjs_name}">
<div id="replay-scene-box"><canvas id="replay-scene" aria-label="3-D view"></canvas>
<div id="replay-legend"></div><div id="replay-tip" hidden></div></div>
<div id="replay-panels-box"><div id="replay-panels"></div>
<div id="replay-panels-note">drawing the panels&hellip;</div></div>
</div>
<script type="application/json" id="replay-data">{payload}</script>
<script type="application/json" id="replay-panels-figure">{panels}</script>
<script type="application/gzip;base64" id="replay-plotlyjs">{plotlyjs}</script>
<script>window.PlotlyConfig = {{MathJaxConfig: "local"}};</script>
<script>{script}</script>
</body></html>
"""


def plotly_js() -> tuple[str, str]:
    """The plotly.js the page embeds: ``(source, name)``.

    The installed plotly package's own bundle (``plotly.offline.get_plotlyjs``, about 4.8 MB),
    so the figure and the library that draws it always match. splinecas ships no copy of
    plotly.js. The page holds it gzip-compressed (:func:`plotly_js_packed`).

    Returns
    -------
    tuple of str
        The script and ``"plotly.js X.Y.Z"``.
    """
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    return get_plotlyjs(), f"plotly.js {get_plotlyjs_version()}"


@functools.cache
def plotly_js_packed() -> tuple[str, str]:
    """:func:`plotly_js` gzip-compressed and base64-encoded, as the page carries it.

    The page unpacks it with the browser's ``DecompressionStream`` and runs it from a
    ``blob:`` URL (nothing is fetched from outside the file); 4.8 MB of plotly.js become
    about 2.0 MB of page.

    Returns
    -------
    tuple of str
        The packed script and ``"plotly.js X.Y.Z"``.
    """
    source, name = plotly_js()
    packed = base64.b64encode(gzip.compress(source.encode("utf-8"), 9, mtime=0))
    return packed.decode("ascii"), name


def replay_html(data: ReplayData) -> str:
    """The self-contained replay page.

    The 3-D view is drawn by the page's own script on a 2-D canvas, before plotly.js is
    even unpacked; the 2-D panels are a plotly figure (:func:`replay_figures`), drawn once
    plotly.js (inline, compressed: :func:`plotly_js_packed`) has run.

    Parameters
    ----------
    data : ReplayData
        What to draw.

    Returns
    -------
    str
        A complete HTML document.
    """
    import html

    import plotly.io as pio

    panels = _panels_figure(data)
    packed, name = plotly_js_packed()
    obj = json.loads(pio.to_json(panels, validate=False))
    # its mode bar would cover the titles; drag still zooms
    obj["config"] = {"displaylogo": False, "responsive": True, "displayModeBar": False}
    # the template's defaults for trace types the figure does not have are dead weight
    template = obj["layout"].get("template", {})
    used = {tr.get("type", "scatter") for tr in obj["data"]}
    template["data"] = {k: v for k, v in template.get("data", {}).items() if k in used}
    return _PAGE.format(title=html.escape(f"{data.scenario}: replay"),
                        scenario=html.escape(data.scenario),
                        description=html.escape(data.description),
                        height=int(panels.layout.height or _HEIGHT),
                        plotlyjs_name=html.escape(name), plotlyjs=packed,
                        panels=_json(obj), payload=_json(_frames_payload(data, panels)),
                        script=_SCRIPT)


def _json(obj: Any) -> str:
    """Compact JSON that is safe inside a ``<script>`` element."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def write_replay_html(data: ReplayData | SimulationResult, path: str | os.PathLike) -> Path:
    """Write :func:`replay_html` to ``path``.

    Parameters
    ----------
    data : ReplayData or SimulationResult
        What to draw (a result is converted with :meth:`ReplayData.from_result`).
    path : str or path-like
        Output file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    if not isinstance(data, ReplayData):
        data = ReplayData.from_result(data)
    out = Path(path)
    out.write_text(replay_html(data), encoding="utf-8")
    return out
