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
- A time slider, a play/pause button and a speed choice (HTML controls above the plot). They
  call ``Plotly.update`` on the few 3-D traces that move and move the 2-D cursors; nothing
  else is redrawn.

How it is built
---------------
The page is written by this module, not by :func:`plotly.io.to_html`: plotly.js **inline**
(no CDN: it opens offline; :func:`plotly_js`: the installed plotly's bundle), two figures as
JSON (:func:`replay_figures`: the 3-D view and the 2-D panels; :func:`plotly.io.to_json`,
static arrays float32, which plotly writes as base64 typed arrays), a compact JSON block (the
per-frame positions, the plans and the reports, rounded to 0.1 m) and a short script of this
module's own that draws the 2-D panels, then, as soon as they are on screen, the 3-D view
(with the frame of the slider's time put into the figure first: one render), and drives the
controls. The frames are decimated to at most :data:`MAX_FRAMES`, so paper-b's page is
plotly.js plus about 0.14 MB. Plotly's own animation frames were not used: they repeat every
moving trace in every frame.

What the opening time is spent on (headless Chromium, software WebGL): evaluating plotly.js,
setting up the WebGL scene (shader programs: a few per 3-D trace) and turning the 3-D axes'
text into triangles (plotly's gl3d does that for every tick label and title). Hence: the
2-D panels first (the page is usable before the scene exists), few 3-D traces,
:data:`_SCENE_TICKS` ticks per 3-D axis, fixed margins (auto-expanding ones make plotly draw
everything twice) and the 3-D view at the screen's pixel ratio (plotly's default draws it at
twice that). The JSON is not a cost (parsing the blocks takes about 1 ms).
``benchmarks/replay_load.py`` measures both times ("usable" and "3-D drawn").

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
_SCENE_TICKS = 4                        # ticks per 3-D axis (each label costs time to draw)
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


def replay_figures(data: ReplayData) -> tuple[go.Figure, go.Figure]:
    """The page's two figures at the first time: the 3-D view and the 2-D panels.

    The page draws the panels first (they are cheap, and with them and the controls the page
    is usable) and the 3-D view right after (its WebGL set-up is the slow part); two figures
    also keep a slider move from re-rendering the other one. Traces of the 3-D figure in the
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
    # fixed margins: auto-expanding ones make plotly draw everything twice
    scene.update_layout(template="simple_white", height=_HEIGHT,
                        margin={"l": 0, "r": 0, "t": 24, "b": 0, "autoexpand": False},
                        legend={"x": 0.0, "y": 1.0, "xanchor": "left", "yanchor": "top",
                                "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
                        uirevision="replay")
    panels = make_subplots(rows=4, cols=1, vertical_spacing=0.06, shared_xaxes=True,
                           subplot_titles=_PANEL_TITLES)
    _add_panels(panels, data, col=1)
    panels.update_layout(template="simple_white", height=_HEIGHT,
                         margin={"l": 64, "r": 12, "t": 28, "b": 44, "autoexpand": False},
                         legend={"x": 1.0, "y": 1.0, "xanchor": "right", "yanchor": "top",
                                 "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0.7)"},
                         uirevision="replay")
    return scene, panels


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


def _frames_payload(data: ReplayData, panels: go.Figure) -> dict[str, Any]:
    """The compact per-frame data the page's script reads (``panels``: the 2-D figure, whose
    layout shapes are the time cursors)."""
    idx = _frame_indices(data.t_s.size)
    t = data.t_s[idx]
    verts, _ = _unit_sphere()
    has_reports = any(oid in data.reported for oid in data.obstacle_ids)
    return {
        "t": _round(t, 3),
        "aircraft": _round(data.position_m[idx], 1),
        "obstacles": [{"id": oid, "r": float(data.obstacle_radii_m[k]),
                       "appears": float(data.obstacle_appears_s[k]),
                       "c": _round(data.obstacle_positions_m[k, idx], 1),
                       "rt": _round(data.reported[oid][0], 2) if oid in data.reported else [],
                       "rp": _round(data.reported[oid][1], 1) if oid in data.reported else []}
                      for k, oid in enumerate(data.obstacle_ids)],
        "plans": _thinned_plans(data.plans),
        "sphere": _round(verts, 4),
        "links": 8 if has_reports else None,
        "shapes": len(panels.layout.shapes),
    }


_SCRIPT = """
(function () {
  performance.mark("replay:plotly-js");
  var scene = document.getElementById("replay-scene");
  var panels = document.getElementById("replay-panels");
  var F3 = JSON.parse(document.getElementById("replay-scene-figure").textContent);
  var F2 = JSON.parse(document.getElementById("replay-panels-figure").textContent);
  var D = JSON.parse(document.getElementById("replay-data").textContent);
  var slider = document.getElementById("replay-time");
  var label = document.getElementById("replay-label");
  var play = document.getElementById("replay-play");
  var speed = document.getElementById("replay-speed");
  var note = document.getElementById("replay-scene-note");
  var n = D.t.length, timer = null, sceneDrawn = false, sceneFrame = -1;
  slider.max = String(n - 1);
  function lastAtOrBefore(times, t) {
    var lo = 0, hi = times.length - 1, ans = -1;
    while (lo <= hi) { var mid = (lo + hi) >> 1;
      if (times[mid] <= t + 1e-9) { ans = mid; lo = mid + 1; } else { hi = mid - 1; } }
    return ans;
  }
  var planT0 = D.plans.map(function (p) { return p.t0; });
  // what moves at frame i: {x, y, z} of the 3-D traces in idx, and the cursors' layout keys
  function state(i) {
    var t = D.t[i], a = D.aircraft[i];
    var xs = [], ys = [], zs = [], idx = [];
    // 0: the aircraft and the obstacles' centres (null: not known yet)
    var mx = [a[0]], my = [a[1]], mz = [a[2]];
    // 5: the zones, one mesh; an unknown zone collapses onto its centre
    var vx = [], vy = [], vz = [];
    // 8: each latest report joined to the truth, null between obstacles
    var lx = [], ly = [], lz = [];
    D.obstacles.forEach(function (o) {
      var known = t >= o.appears - 1e-9, c = o.c[i], r = known ? o.r : 0;
      mx.push(known ? c[0] : null); my.push(known ? c[1] : null); mz.push(known ? c[2] : null);
      D.sphere.forEach(function (v) {
        vx.push(c[0] + r * v[0]); vy.push(c[1] + r * v[1]); vz.push(c[2] + r * v[2]);
      });
      var k = known ? lastAtOrBefore(o.rt, t) : -1;
      if (k >= 0) {
        var q = o.rp[k];
        lx.push(q[0], c[0], null); ly.push(q[1], c[1], null); lz.push(q[2], c[2], null);
      }
    });
    xs.push(mx); ys.push(my); zs.push(mz); idx.push(0);
    // 1: the plan in force, from the aircraft's time onwards
    var px = [], py = [], pz = [], j = lastAtOrBefore(planT0, t);
    if (j >= 0) {
      var P = D.plans[j], s = Math.max(0, Math.floor((t - P.t0) / P.dt + 1e-9));
      for (var q = s; q < P.p.length; q++) {
        px.push(P.p[q][0]); py.push(P.p[q][1]); pz.push(P.p[q][2]);
      }
    }
    xs.push(px); ys.push(py); zs.push(pz); idx.push(1);
    if (D.obstacles.length) { xs.push(vx); ys.push(vy); zs.push(vz); idx.push(5); }
    if (D.links !== null) { xs.push(lx); ys.push(ly); zs.push(lz); idx.push(D.links); }
    var lay = {};
    for (var s2 = 0; s2 < D.shapes; s2++) {
      lay["shapes[" + s2 + "].x0"] = t; lay["shapes[" + s2 + "].x1"] = t;
    }
    return {t: t, data: {x: xs, y: ys, z: zs}, layout: lay, idx: idx};
  }
  function draw(i) {
    var st = state(i), done = [Plotly.relayout(panels, st.layout)];
    label.textContent = "t = " + st.t.toFixed(1) + " s";
    if (sceneDrawn) { sceneFrame = i; done.push(Plotly.update(scene, st.data, {}, st.idx)); }
    return Promise.all(done);
  }
  window.replayDraw = function (i) { slider.value = String(i); return draw(+i); };
  slider.addEventListener("input", function () { draw(+slider.value); });
  function stop() {
    if (timer) { clearInterval(timer); timer = null; }
    play.textContent = "\\u25B6 play";
  }
  play.addEventListener("click", function () {
    if (timer) { stop(); return; }
    if (+slider.value >= n - 1) { slider.value = "0"; }
    play.textContent = "\\u275A\\u275A pause";
    var dt = n > 1 ? (D.t[n - 1] - D.t[0]) / (n - 1) : 1;
    timer = setInterval(function () {
      var steps = Math.max(1, Math.round(+speed.value * 0.05 / dt));
      var i = Math.min(n - 1, +slider.value + steps);
      slider.value = String(i); draw(i);
      if (i >= n - 1) { stop(); }
    }, 50);
  });
  function painted() {          // two animation frames: what was drawn is on screen
    return new Promise(function (resolve) {
      requestAnimationFrame(function () { requestAnimationFrame(resolve); });
    });
  }
  // The 2-D panels first: with them and the controls the page is usable; the 3-D view's
  // WebGL set-up (the slow part) follows as soon as they are on screen. Each figure gets
  // its first frame before it is drawn: one render each, not two.
  var st0 = state(0);
  (F2.layout.shapes || []).forEach(function (sh) { sh.x0 = st0.t; sh.x1 = st0.t; });
  label.textContent = "t = " + st0.t.toFixed(1) + " s";
  window.replayReady = Plotly.newPlot(panels, F2.data, F2.layout, F2.config)
    .then(painted).then(function () {
      performance.mark("replay:interactive");
      window.replayReadyMs = performance.now();
      document.body.dataset.replay = "interactive";
    });
  var sceneStarted = null;
  function drawScene() {        // the 3-D view at the slider's time (it may have moved)
    if (sceneStarted) { return sceneStarted; }
    var i = +slider.value, st = state(i);
    st.idx.forEach(function (trace, m) {
      ["x", "y", "z"].forEach(function (a) { F3.data[trace][a] = st.data[a][m]; });
    });
    // at the screen's resolution (plotly's default renders the 3-D view at twice that)
    F3.config.plotGlPixelRatio = Math.min(2, Math.max(1, window.devicePixelRatio || 1));
    sceneStarted = Plotly.newPlot(scene, F3.data, F3.layout, F3.config).then(function () {
      sceneDrawn = true; sceneFrame = i;
      performance.mark("replay:scene-newplot");
      if (+slider.value !== i) { return draw(+slider.value); }
    }).then(painted).then(function () {
      performance.mark("replay:scene");
      window.replaySceneMs = performance.now();
      note.hidden = true;
      document.body.dataset.replay = "ready";
    });
    return sceneStarted;
  }
  // tests may hold the 3-D view back (set window.replayHoldScene before the page runs) and
  // draw it with window.replayDrawScene()
  window.replayDrawScene = drawScene;
  window.replaySceneReady = new Promise(function (resolve, reject) {
    window.replayReady.then(function () {
      if (!window.replayHoldScene) { setTimeout(function () {
        drawScene().then(resolve, reject); }, 0); }
      else { window.replayDrawScene = function () {
        return drawScene().then(function () { resolve(); }, reject); }; }
    }, reject);
  });
  window.replaySceneFrame = function () { return sceneFrame; };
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
#replay-scene, #replay-panels {{ height: {height}px; }}
#replay-panels {{ flex: 1; min-width: 0; }}
#replay-scene-note {{ position: absolute; top: 45%; width: 100%; text-align: center;
  color: #888; font-size: 14px; pointer-events: none; }}
</style></head>
<body>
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
<div id="replay-scene-box"><div id="replay-scene"></div>
<div id="replay-scene-note">drawing the 3-D view&hellip;</div></div>
<div id="replay-panels"></div>
</div>
<script>window.PlotlyConfig = {{MathJaxConfig: "local"}};</script>
<script>{plotlyjs}</script>
<script type="application/json" id="replay-scene-figure">{scene}</script>
<script type="application/json" id="replay-panels-figure">{panels}</script>
<script type="application/json" id="replay-data">{payload}</script>
<script>{script}</script>
</body></html>
"""

def plotly_js() -> tuple[str, str]:
    """The plotly.js the page embeds: ``(source, name)``.

    The installed plotly package's own bundle (``plotly.offline.get_plotlyjs``, about 4.8 MB),
    so the figure and the library that draws it always match. splinecas ships no copy of
    plotly.js: a 3-D partial bundle (1.75 MB, plotly.js-gl3d-dist-min on npm) opened the
    page about twice as fast when tried, but it exists only as an npm package, and a copy
    would be another project's code inside this one.

    Returns
    -------
    tuple of str
        The script and ``"plotly.js X.Y.Z"``.
    """
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    return get_plotlyjs(), f"plotly.js {get_plotlyjs_version()}"


def replay_html(data: ReplayData) -> str:
    """The self-contained replay page (plotly.js inline, see :func:`plotly_js`).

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

    scene, panels = replay_figures(data)
    config = {"displaylogo": False, "responsive": True}
    source, name = plotly_js()

    def embed(fig: go.Figure) -> str:
        obj = json.loads(pio.to_json(fig, validate=False))
        obj["config"] = dict(config)
        if fig is panels:           # its mode bar would cover the titles; drag still zooms
            obj["config"]["displayModeBar"] = False
        # the template's defaults for trace types the figure does not have are dead weight
        template = obj["layout"].get("template", {})
        used = {tr.get("type", "scatter") for tr in obj["data"]}
        template["data"] = {k: v for k, v in template.get("data", {}).items() if k in used}
        return _json(obj)

    return _PAGE.format(title=html.escape(f"{data.scenario}: replay"),
                        scenario=html.escape(data.scenario),
                        description=html.escape(data.description),
                        height=int(panels.layout.height or _HEIGHT),
                        plotlyjs_name=html.escape(name), plotlyjs=source,
                        scene=embed(scene), panels=embed(panels),
                        payload=_json(_frames_payload(data, panels)), script=_SCRIPT)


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
