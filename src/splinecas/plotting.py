"""Figures of a run: the trajectory (the paper's Figs. 3 and 5) and time histories (Figs. 4, 6).

Only this module and :mod:`splinecas.cli` import matplotlib. Figures are built as
:class:`matplotlib.figure.Figure` objects and rendered with the Agg canvas: no pyplot, no
global figure state, so runs can draw in parallel threads or processes.

- :func:`trajectory_figure` / :func:`plot_trajectory`: a 3-D view of the flown trajectory and
  the reference, with each obstacle's protection sphere drawn where the obstacle was at the
  aircraft's closest approach (the aircraft's own position then is marked on its track), and
  the horizontal (x-y) and vertical (x-z) projections with the zones as circles. Intruders'
  tracks are drawn thin from their ``appears_s``. Every view uses the same scale on all axes
  (1 m is 1 m), so the zones are round; the views are padded rather than stretched.
- :func:`time_histories_figure` / :func:`plot_time_histories`: x, y, z (left column) with the
  reference and the obstacles' centres (dashed, dotted, ... from their ``appears_s``), and
  speed, heading and flight-path angle (right column) with the aircraft's limits as thin red
  lines. Replans are short ticks at the bottom of every panel (pop-up replans in purple).
- :func:`write_figures`: both, as ``trajectory.png`` and ``time-histories.png``.
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .metrics import ClosestApproach, closest_approaches

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .simulation import SimulationResult

__all__ = [
    "FIGURE_DPI",
    "FIGURE_SIZE_IN",
    "plot_time_histories",
    "plot_trajectory",
    "time_histories_figure",
    "trajectory_figure",
    "write_figures",
]

FIGURE_SIZE_IN = (12.0, 8.0)
"""Size of both figures, inches."""

FIGURE_DPI = 110
"""Resolution of the PNG files, dots per inch."""

_AIRCRAFT = "C0"
_REFERENCE = "0.45"
_LIMIT = "tab:red"
_POPUP = "tab:purple"
_OBSTACLE_COLOURS = ("C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")
_OBSTACLE_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))
_MIN_ASPECT_3D = (0.3, 0.22)       # smallest horizontal and vertical 3-D extents (fractions)
_MAX_STRIP_IN = 2.4                # tallest wide projection panel, in


def _obstacle_colour(k: int) -> str:
    return _OBSTACLE_COLOURS[k % len(_OBSTACLE_COLOURS)]


def _obstacle_style(k: int) -> Any:
    return _OBSTACLE_STYLES[k % len(_OBSTACLE_STYLES)]


def _new_figure() -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI, layout="constrained")


def _title(result: SimulationResult, what: str) -> str:
    """``NAME: WHAT`` and, below, the scenario's description wrapped to the page width."""
    sc = result.scenario
    desc = textwrap.fill(" ".join(str(getattr(sc, "description", "")).split()), 140)
    return f"{sc.name}: {what}" + (f"\n{desc}" if desc else "")


def _reference_track(result: SimulationResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    pos, vel, _ = result.scenario.reference.sample(np.asarray(result.t_s, dtype=float))
    return np.asarray(pos, dtype=float), np.asarray(vel, dtype=float)


def _obstacle_track(ob: Any, t: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64]]:
    """Times from ``appears_s`` (inclusive) to the end of the run, and the centres then."""
    ts = t[t >= ob.appears_s]
    if ob.appears_s > t[0] and ob.appears_s <= t[-1]:
        ts = np.concatenate([[ob.appears_s], ts])
    return ts, np.asarray(ob.center_at(ts), dtype=float).reshape(-1, 3)


def _approach_label(ob: Any, ca: ClosestApproach) -> str:
    if ca.min_distance_m is None:
        return f"{ob.id} (r = {ob.radius_m:g} m): appears after the run"
    verdict = "VIOLATED" if ca.violated else "clear"
    return (f"{ob.id} zone r = {ob.radius_m:g} m at t = {ca.time_s:.1f} s: "
            f"closest {ca.min_distance_m:.1f} m ({verdict})")


def _summary_text(approaches: list[ClosestApproach], result: SimulationResult) -> str:
    lines = [f"{len(result.t_s)} samples, {float(result.t_s[-1] - result.t_s[0]):g} s"]
    for ca in approaches:
        if ca.min_distance_m is None:
            lines.append(f"{ca.id}: not met")
        else:
            lines.append(f"{ca.id}: {ca.min_distance_m:.1f} m / {ca.radius_m:g} m "
                         f"at {ca.time_s:.1f} s" + ("  VIOLATED" if ca.violated else ""))
    clear = [ca.clearance_m for ca in approaches if ca.clearance_m is not None]
    if clear:
        lines.append(f"min clearance {min(clear):.1f} m")
    cross = result.scenario.reference.cross_track_m(np.asarray(result.position_m, dtype=float))
    lines.append(f"max cross-track {float(np.max(cross)):.1f} m")
    return "\n".join(lines)


def _padded_limits(lo: NDArray[np.float64], hi: NDArray[np.float64],
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Limits of an equal-scale 3-D box around ``[lo, hi]`` that is not too thin.

    The longer horizontal extent sets the scale; x and y get at least
    ``_MIN_ASPECT_3D[0]`` of it and z at least ``_MIN_ASPECT_3D[1]``.
    """
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * 1.04
    base = max(half[0], half[1], 1.0)
    half[:2] = np.maximum(half[:2], _MIN_ASPECT_3D[0] * base)
    half[2] = max(half[2], _MIN_ASPECT_3D[1] * base)
    return centre - half, centre + half


def _draw_sphere(ax: Any, centre: tuple[float, float, float], radius_m: float,
                 colour: str) -> None:
    u = np.linspace(0.0, 2.0 * np.pi, 25)
    v = np.linspace(0.0, np.pi, 13)
    x = centre[0] + radius_m * np.outer(np.cos(u), np.sin(v))
    y = centre[1] + radius_m * np.outer(np.sin(u), np.sin(v))
    z = centre[2] + radius_m * np.outer(np.ones_like(u), np.cos(v))
    ax.plot_surface(x, y, z, color=colour, alpha=0.12, linewidth=0, shade=False)
    ax.plot_wireframe(x, y, z, color=colour, alpha=0.55, linewidth=0.5, rstride=2, cstride=2)


def _vertical_abscissa(result: SimulationResult, along_x: bool,
                       ) -> tuple[Callable[[NDArray[np.float64]], NDArray[np.float64]], str]:
    """The horizontal coordinate of the vertical projection: x, or the reference's arc length."""
    if along_x:
        return (lambda q: np.asarray(q, dtype=float).reshape(-1, 3)[:, 0]), "x (m)"
    ref = result.scenario.reference
    return (lambda q: np.asarray(ref.along_track_m(q), dtype=float).reshape(-1),
            "distance along the reference (m)")


def trajectory_figure(result: SimulationResult) -> Figure:
    """The 3-D trajectory with its horizontal and vertical projections (paper Figs. 3 and 5).

    When the flight is mostly along x (as in the paper) the 3-D view sits above a wide x-y
    and a wide x-z panel. Otherwise (a turning reference, say) the x-y panel takes the right
    half of the page and the vertical projection is the altitude against the distance along
    the reference.

    Parameters
    ----------
    result : SimulationResult
        The run; positions in m.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle
    from matplotlib.ticker import MaxNLocator

    t = np.asarray(result.t_s, dtype=float)
    p = np.asarray(result.position_m, dtype=float)
    ref, _ = _reference_track(result)
    obstacles = tuple(result.scenario.obstacles)
    approaches = closest_approaches(result)
    tracks = [_obstacle_track(ob, t) for ob in obstacles]

    # The views cover the aircraft, the reference and the zones at closest approach; intruder
    # tracks are clipped to them. Every view has the same scale on all its axes.
    lo = np.minimum(p.min(axis=0), ref.min(axis=0))
    hi = np.maximum(p.max(axis=0), ref.max(axis=0))
    for ob, ca in zip(obstacles, approaches, strict=True):
        if ca.center_m is not None:
            lo = np.minimum(lo, np.asarray(ca.center_m) - ob.radius_m)
            hi = np.maximum(hi, np.asarray(ca.center_m) + ob.radius_m)
    lo3, hi3 = _padded_limits(lo, hi)
    span = np.maximum(hi - lo, 1.0)

    # Layout: projections as tall as their equal-scale extent needs.
    width_in = 0.88 * FIGURE_SIZE_IN[0]
    heights = [width_in * span[j] * 1.1 / span[0] for j in (1, 2)]
    along_x = heights[0] <= _MAX_STRIP_IN
    fig = _new_figure()
    if along_x:
        heights = [min(max(h, 1.1), _MAX_STRIP_IN) for h in heights]
        grid = fig.add_gridspec(3, 1, height_ratios=(
            max(FIGURE_SIZE_IN[1] - 2.4 - sum(heights), 2.5), *heights))
        ax3 = fig.add_subplot(grid[0], projection="3d")
        ax_xy = fig.add_subplot(grid[1])
        ax_v = fig.add_subplot(grid[2])
    else:
        grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0), height_ratios=(1.6, 1.0))
        ax3 = fig.add_subplot(grid[0, 0], projection="3d")
        ax_v = fig.add_subplot(grid[1, 0])
        ax_xy = fig.add_subplot(grid[:, 1])
    abscissa, abscissa_label = _vertical_abscissa(result, along_x)

    # 3-D view.
    ax3.plot(ref[:, 0], ref[:, 1], ref[:, 2], color=_REFERENCE, linestyle="--", linewidth=1.0)
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=_AIRCRAFT, linewidth=1.8)
    ax3.scatter(*p[0], color=_AIRCRAFT, marker="o", s=18)
    for k, (ob, ca, (_, c)) in enumerate(zip(obstacles, approaches, tracks, strict=True)):
        colour = _obstacle_colour(k)
        if ob.is_moving and len(c):
            inside = np.all((c >= lo3) & (c <= hi3), axis=1)
            c = np.where(inside[:, None], c, np.nan)            # 3-D lines are not clipped
            ax3.plot(c[:, 0], c[:, 1], c[:, 2], color=colour, linestyle=_obstacle_style(k),
                     linewidth=0.9)
        if ca.center_m is not None and ca.aircraft_m is not None:
            _draw_sphere(ax3, ca.center_m, ob.radius_m, colour)
            ax3.scatter(*ca.aircraft_m, color=colour, marker="o", s=22, edgecolor="k",
                        linewidth=0.5, depthshade=False)
    ax3.set_xlim(lo3[0], hi3[0])
    ax3.set_ylim(lo3[1], hi3[1])
    ax3.set_zlim(lo3[2], hi3[2])
    ax3.set_box_aspect(tuple(hi3 - lo3), zoom=1.75 if along_x else 1.2)
    ax3.view_init(elev=22.0, azim=-62.0)
    for axis, bins in ((ax3.xaxis, 5), (ax3.yaxis, 4), (ax3.zaxis, 3)):
        axis.set_major_locator(MaxNLocator(bins))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z, altitude (m)")
    ax3.set_title("3-D view (zones at the time of closest approach)", fontsize=10)

    # Projections: (axes, horizontal coordinate, vertical coordinate) as functions of points.
    def xy_h(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 0]

    def xy_v(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 1]

    def z_of(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 2]

    views = ((ax_xy, xy_h, xy_v, "x (m)", "y (m)", True),
             (ax_v, abscissa, z_of, abscissa_label, "z, altitude (m)", along_x))
    for ax, h_of, v_of, h_label, v_label, draw_tracks in views:
        ax.plot(h_of(ref), v_of(ref), color=_REFERENCE, linestyle="--", linewidth=1.0,
                label="reference")
        ax.plot(h_of(p), v_of(p), color=_AIRCRAFT, linewidth=1.6, label="aircraft")
        ax.plot(h_of(p[:1]), v_of(p[:1]), color=_AIRCRAFT, marker="o", markersize=4,
                linestyle="none", label="start")
        for k, (ob, ca, (_, c)) in enumerate(zip(obstacles, approaches, tracks, strict=True)):
            colour = _obstacle_colour(k)
            if draw_tracks and ob.is_moving and len(c):
                # added as a plain artist: intruder tracks do not widen the view
                ax.add_artist(Line2D(h_of(c), v_of(c), color=colour,
                                     linestyle=_obstacle_style(k), linewidth=0.9,
                                     label=f"{ob.id} track"))
            if ca.center_m is None or ca.aircraft_m is None:
                continue
            centre = np.asarray(ca.center_m)
            craft = np.asarray(ca.aircraft_m)
            ch, cv = float(h_of(centre)[0]), float(v_of(centre)[0])
            ah, av = float(h_of(craft)[0]), float(v_of(craft)[0])
            ax.add_patch(Circle((ch, cv), ob.radius_m, facecolor=colour, alpha=0.18,
                                edgecolor=colour, linewidth=1.2, label=_approach_label(ob, ca)))
            ax.plot([ah, ch], [av, cv], color=colour, linewidth=0.8, linestyle=":")
            ax.plot(ah, av, color=colour, marker="o", markersize=5, markeredgecolor="k",
                    markeredgewidth=0.5, linestyle="none")
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.02)
        ax.set_xlabel(h_label)
        ax.set_ylabel(v_label)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    ax_xy.set_title("horizontal projection (x-y)", fontsize=10)
    ax_v.set_title("vertical projection (x-z)" if along_x
                   else "vertical profile along the reference", fontsize=10)
    fig.text(0.01, 0.93 if along_x else 0.90, _summary_text(approaches, result), fontsize=8.5,
             va="top", ha="left", family="monospace", color="0.2")
    handles, labels = ax_xy.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=_legend_columns(labels),
               fontsize=8, frameon=False)
    fig.suptitle(_title(result, "trajectory"), fontsize=11)
    return fig


def _legend_columns(labels: list[str], max_chars: int = 150) -> int:
    """As many columns as fit in about ``max_chars`` characters of legend text."""
    n = max(len(labels), 1)
    for rows in range(1, n + 1):
        cols = -(-n // rows)
        widest = [max((len(labels[r * cols + c]) for r in range(rows)
                       if r * cols + c < n), default=0) for c in range(cols)]
        if sum(widest) + 6 * cols <= max_chars:
            return cols
    return 1


def _replan_ticks(ax: Any, result: SimulationResult) -> None:
    times = np.array([r.t_s for r in result.replans], dtype=float)
    if not times.size:
        return
    popup = np.array([r.reason == "pop-up" for r in result.replans], dtype=bool)
    trans = ax.get_xaxis_transform()
    ax.vlines(times[~popup], 0.0, 0.06, transform=trans, color="0.35", linewidth=0.8, alpha=0.6)
    if popup.any():
        ax.vlines(times[popup], 0.0, 0.12, transform=trans, color=_POPUP, linewidth=1.2,
                  alpha=0.9)


def time_histories_figure(result: SimulationResult) -> Figure:
    """Position, speed, heading and flight-path angle against time (paper Figs. 4 and 6).

    Parameters
    ----------
    result : SimulationResult
        The run (SI units; angles drawn in degrees).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    deg = 180.0 / math.pi
    t = np.asarray(result.t_s, dtype=float)
    p = np.asarray(result.position_m, dtype=float)
    ref, ref_vel = _reference_track(result)
    ref_speed = np.linalg.norm(ref_vel, axis=1)
    ref_heading = np.unwrap(np.arctan2(ref_vel[:, 1], ref_vel[:, 0])) * deg
    ref_gamma = np.arcsin(np.clip(ref_vel[:, 2] / np.maximum(ref_speed, 1e-12), -1, 1)) * deg
    limits = result.scenario.aircraft.limits
    obstacles = tuple(result.scenario.obstacles)
    max_radius = max((ob.radius_m for ob in obstacles), default=0.0)

    fig = _new_figure()
    axes = fig.subplots(3, 2, sharex=True)
    # Left column: position with the reference and the obstacles' centres.
    for j, (ax, name) in enumerate(zip(axes[:, 0], ("x (m)", "y (m)", "z, altitude (m)"),
                                       strict=True)):
        ax.plot(t, ref[:, j], color=_REFERENCE, linestyle="--", linewidth=0.9)
        # x: everything is in view; y and z: the obstacles' lines are clipped to the band the
        # aircraft and the reference use, widened by the largest zone radius, so that the
        # aircraft's deviation stays readable.
        values = [p[:, j], ref[:, j]]
        for k, ob in enumerate(obstacles):
            ts, c = _obstacle_track(ob, t)
            if len(ts):
                ax.plot(ts, c[:, j], color=_obstacle_colour(k), linestyle=_obstacle_style(k),
                        linewidth=1.3, scaley=False)
                values.append(c[:, j])
        ax.plot(t, p[:, j], color=_AIRCRAFT, linewidth=1.6)
        low = min(float(v.min()) for v in values)
        high = max(float(v.max()) for v in values)
        if j > 0:
            low = max(low, min(p[:, j].min(), ref[:, j].min()) - max_radius)
            high = min(high, max(p[:, j].max(), ref[:, j].max()) + max_radius)
        pad = max(0.05 * (high - low), 1.0)
        ax.set_ylim(low - pad, high + pad)
        ax.set_ylabel(name)
    # Right column: speed, heading, flight path, with limits where they exist.
    heading = np.unwrap(np.asarray(result.heading_rad, dtype=float)) * deg
    right = (
        ("speed (m/s)", np.asarray(result.speed_mps, dtype=float), ref_speed, limits.speed_mps,
         1.0),
        ("heading ψ (deg)", heading, ref_heading, None, deg),
        ("flight-path angle γ (deg)", np.asarray(result.flight_path_rad, dtype=float) * deg,
         ref_gamma, limits.flight_path_rad, deg),
    )
    for ax, (name, values, ref_values, interval, factor) in zip(axes[:, 1], right, strict=True):
        ax.plot(t, ref_values, color=_REFERENCE, linestyle="--", linewidth=0.9)
        ax.plot(t, values, color=_AIRCRAFT, linewidth=1.6)
        if interval is not None:
            for bound in interval:
                ax.axhline(bound * factor, color=_LIMIT, linewidth=0.7, alpha=0.8)
        ax.set_ylabel(name)
    approaches = closest_approaches(result)
    for ax in axes.flat:
        ax.grid(True, linewidth=0.4, alpha=0.5)
        ax.set_xlim(t[0], t[-1])
        _replan_ticks(ax, result)
        for k, ca in enumerate(approaches):
            if ca.time_s is not None:
                ax.axvline(ca.time_s, color=_obstacle_colour(k), linewidth=0.8, alpha=0.6,
                           linestyle=(0, (1, 2)))
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")

    handles = [Line2D([], [], color=_AIRCRAFT, linewidth=1.6, label="aircraft"),
               Line2D([], [], color=_REFERENCE, linestyle="--", linewidth=0.9,
                      label="reference")]
    handles += [Line2D([], [], color=_obstacle_colour(k), linestyle=_obstacle_style(k),
                       linewidth=1.3, label=f"{ob.id} centre"
                       + (f" (from {ob.appears_s:g} s)" if ob.appears_s > t[0] else ""))
                for k, ob in enumerate(obstacles)]
    if any(ca.time_s is not None for ca in approaches):
        handles.append(Line2D([], [], color="0.3", linewidth=0.8, linestyle=(0, (1, 2)),
                              label="closest approach (obstacle colour)"))
    handles.append(Line2D([], [], color=_LIMIT, linewidth=0.7, label="aircraft limits"))
    if result.replans:
        handles.append(Line2D([], [], color="0.35", linewidth=0.8, label="replans (ticks)"))
        if any(r.reason == "pop-up" for r in result.replans):
            handles.append(Line2D([], [], color=_POPUP, linewidth=1.2,
                                  label="pop-up replans"))
    fig.legend(handles=handles, loc="outside lower center",
               ncol=_legend_columns([h.get_label() for h in handles]), fontsize=8,
               frameon=False)
    fig.suptitle(_title(result, "time histories"), fontsize=11)
    return fig


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = Path(path)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=FIGURE_DPI, format="png")
    return out


def plot_trajectory(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Draw :func:`trajectory_figure` into a PNG file.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output PNG file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    return _save(trajectory_figure(result), path)


def plot_time_histories(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Draw :func:`time_histories_figure` into a PNG file.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output PNG file; its directory must exist.

    Returns
    -------
    Path
        The file written.
    """
    return _save(time_histories_figure(result), path)


def write_figures(result: SimulationResult, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``trajectory.png`` and ``time-histories.png`` into ``out_dir`` (created if needed).

    Parameters
    ----------
    result : SimulationResult
        The run.
    out_dir : str or path-like
        Output directory.

    Returns
    -------
    list of Path
        The files written, in that order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [plot_trajectory(result, out / "trajectory.png"),
            plot_time_histories(result, out / "time-histories.png")]
