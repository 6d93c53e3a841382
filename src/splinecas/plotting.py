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
- :func:`separation_inputs_figure` / :func:`plot_separation_inputs`: the distance from the
  aircraft to each obstacle's centre against time with the zone radius (dashed, the obstacle's
  colour) and the closest approach marked, and the inputs (bank angle, load factor, thrust)
  with the aircraft's limits.
- :func:`write_figures`: all three, as ``trajectory``, ``time-histories`` and
  ``separation-inputs`` in PNG, PDF or SVG.

Readable axes: no axis uses an offset (``1e-6`` above the ticks), and every quantity gets a
minimum span (:data:`MIN_SPANS`), so a heading that wanders by 1e-6 deg is drawn as a flat
line, not as noise blown up to fill the panel. When the flight's vertical motion is small
against its length (paper-b climbs 8 m over 7 km), the 3-D view and the vertical projection
stretch the vertical scale (the factor is in their titles) instead of drawing a flat line;
the zones are then cut to the visible altitudes.

Obstacle positions are the run's truth (:func:`splinecas.replay.obstacle_truth`: the result's
``obstacle_positions_m`` when the world model filled it, else the scenario's constant-velocity
obstacles).
"""

from __future__ import annotations

import math
import os
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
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
    "FIGURE_FORMATS",
    "FIGURE_SIZE_IN",
    "MIN_SPANS",
    "FigureWorkers",
    "plot_separation_inputs",
    "plot_time_histories",
    "plot_trajectory",
    "save_figure",
    "separation_inputs_figure",
    "time_histories_figure",
    "trajectory_figure",
    "write_figures",
]

FIGURE_SIZE_IN = (12.0, 8.0)
"""Size of both figures, inches."""

FIGURE_DPI = 110
"""Default resolution of the PNG files, dots per inch."""

FIGURE_FORMATS = ("png", "pdf", "svg")
"""File formats :func:`write_figures` writes."""

MIN_SPANS = {"position_m": 20.0, "speed_mps": 2.0, "angle_deg": 2.0, "load_factor": 0.2,
             "thrust_n": 2.0, "separation_m": 50.0}
"""Smallest vertical span of a time-history panel, per quantity (file units)."""

_MIN_Z_HALF_M = 10.0               # smallest half-height of a stretched vertical axis, m
_STRETCH_BELOW = 0.05              # stretch when the vertical motion is below this fraction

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


@dataclass(frozen=True)
class _Obstacle:
    """One obstacle or traffic aircraft as the figures draw it (from the run's truth)."""

    id: str
    radius_m: float
    appears_s: float
    is_moving: bool
    track_t_s: NDArray[np.float64]       # from appears_s (inclusive) to the end
    track_m: NDArray[np.float64]         # the true centres then, (M, 3)


def _obstacles(result: SimulationResult) -> list[_Obstacle]:
    """Every obstacle and traffic aircraft of the run, with its true track.

    The track starts at ``appears_s`` (the centre there interpolated between the samples).
    """
    from .replay import obstacle_truth

    t = np.asarray(result.t_s, dtype=float)
    out = []
    for oid, radius, appears, pos in zip(*obstacle_truth(result), strict=True):
        keep = t >= appears
        ts, c = t[keep], pos[keep]
        if t[0] < appears <= t[-1] and not np.isclose(ts[0], appears):
            first = np.array([np.interp(appears, t, pos[:, j]) for j in range(3)])
            ts, c = np.concatenate([[appears], ts]), np.vstack([first, c])
        moving = bool(np.ptp(pos, axis=0).max() > 1e-6) if pos.size else False
        out.append(_Obstacle(str(oid), float(radius), float(appears), moving, ts, c))
    return out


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


def _vertical_view(p: NDArray[np.float64], ref: NDArray[np.float64], lo3: NDArray[np.float64],
                   hi3: NDArray[np.float64]) -> tuple[tuple[float, float], float, float]:
    """Vertical limits, box height (in horizontal metres) and stretch factor of the 3-D view.

    At true scale when the aircraft's and the reference's altitude range is at least
    ``_STRETCH_BELOW`` of the longest horizontal extent; otherwise the limits hug that range
    (at least ``_MIN_Z_HALF_M`` either side) and the box keeps the smallest 3-D height, so the
    vertical scale is stretched by the returned factor.
    """
    zlo = float(min(p[:, 2].min(), ref[:, 2].min()))
    zhi = float(max(p[:, 2].max(), ref[:, 2].max()))
    base = float(max(hi3[0] - lo3[0], hi3[1] - lo3[1]))
    if zhi - zlo >= _STRETCH_BELOW * base:
        return (float(lo3[2]), float(hi3[2])), float(hi3[2] - lo3[2]), 1.0
    half = max(0.5 * (zhi - zlo) * 1.3, _MIN_Z_HALF_M)
    centre = 0.5 * (zlo + zhi)
    box = _MIN_ASPECT_3D[1] * base
    return (centre - half, centre + half), box, box / (2.0 * half)


def _no_offset(ax: Any) -> None:
    """Plain tick labels: no ``1e-6`` offset or scientific multiplier above an axis."""
    from matplotlib.ticker import ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):
        formatter = axis.get_major_formatter()
        if isinstance(formatter, ScalarFormatter):
            formatter.set_useOffset(False)
            formatter.set_scientific(False)


def _readable_ylim(ax: Any, values: list[NDArray[np.float64]], min_span: float,
                   pad_fraction: float = 0.05) -> None:
    """Y limits around ``values`` that span at least ``min_span``, with plain labels."""
    finite = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in values])
    finite = finite[np.isfinite(finite)]
    if finite.size:
        low, high = float(finite.min()), float(finite.max())
        if high - low < min_span:
            mid = 0.5 * (low + high)
            low, high = mid - 0.5 * min_span, mid + 0.5 * min_span
        pad = pad_fraction * (high - low)
        ax.set_ylim(low - pad, high + pad)
    _no_offset(ax)


def _draw_sphere(ax: Any, centre: tuple[float, float, float], radius_m: float,
                 colour: str, zlim: tuple[float, float] | None = None) -> None:
    u = np.linspace(0.0, 2.0 * np.pi, 25)
    v_top, v_bottom = 0.0, np.pi
    if zlim is not None:     # only the zone's slice inside the box (3-D artists are not clipped)
        v_top = float(np.arccos(np.clip((zlim[1] - centre[2]) / radius_m, -1.0, 1.0)))
        v_bottom = float(np.arccos(np.clip((zlim[0] - centre[2]) / radius_m, -1.0, 1.0)))
        if v_bottom - v_top < 1e-9:
            return
    v = np.linspace(v_top, v_bottom, 13)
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

    p = np.asarray(result.position_m, dtype=float)
    ref, _ = _reference_track(result)
    obstacles = _obstacles(result)
    approaches = closest_approaches(result)
    tracks = [(ob.track_t_s, ob.track_m) for ob in obstacles]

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
    zlim, box_z, stretch = _vertical_view(p, ref, lo3, hi3)
    lo3[2], hi3[2] = zlim

    # Layout: projections as tall as their equal-scale extent needs.
    width_in = 0.88 * FIGURE_SIZE_IN[0]
    heights = [width_in * span[j] * 1.1 / span[0] for j in (1, 2)]
    along_x = heights[0] <= _MAX_STRIP_IN
    fig = _new_figure()
    if along_x:
        heights = [min(max(h, 1.1), _MAX_STRIP_IN) for h in heights]
        if stretch > 1.0:
            heights[1] = 1.6
        grid = fig.add_gridspec(3, 1, height_ratios=(
            max(FIGURE_SIZE_IN[1] - 2.0 - sum(heights), 3.0), *heights))
        ax3 = fig.add_subplot(grid[0], projection="3d")
        ax_xy = fig.add_subplot(grid[1])
        # one x-axis for both projections: a point is at the same place in both, and the
        # equal-scale horizontal view then widens its y range, not its x range
        ax_v = fig.add_subplot(grid[2], sharex=ax_xy)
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
            _draw_sphere(ax3, ca.center_m, ob.radius_m, colour, zlim)
            ax3.scatter(*ca.aircraft_m, color=colour, marker="o", s=22, edgecolor="k",
                        linewidth=0.5, depthshade=False)
    ax3.set_xlim(lo3[0], hi3[0])
    ax3.set_ylim(lo3[1], hi3[1])
    ax3.set_zlim(lo3[2], hi3[2])
    ax3.set_box_aspect((hi3[0] - lo3[0], hi3[1] - lo3[1], box_z), zoom=2.0 if along_x else 1.2)
    ax3.view_init(elev=22.0, azim=-62.0)
    for axis, bins in ((ax3.xaxis, 5), (ax3.yaxis, 4), (ax3.zaxis, 3)):
        axis.set_major_locator(MaxNLocator(bins))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z, altitude (m)")
    ax3.set_title("3-D view (zones at the time of closest approach" + (
        f"; vertical scale x{stretch:.3g}, zones cut to the box)" if stretch > 1.0 else ")"),
        fontsize=10)

    # Projections: (axes, horizontal coordinate, vertical coordinate) as functions of points.
    def xy_h(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 0]

    def xy_v(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 1]

    def z_of(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(q, dtype=float).reshape(-1, 3)[:, 2]

    views = ((ax_xy, xy_h, xy_v, "x (m)", "y (m)", True, False),
             (ax_v, abscissa, z_of, abscissa_label, "z, altitude (m)", along_x, stretch > 1.0))
    for ax, h_of, v_of, h_label, v_label, draw_tracks, stretched in views:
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
        if stretched:
            ax.set_ylim(*zlim)
            ax.margins(x=0.02)
        else:
            ax.set_aspect("equal", adjustable="datalim")
            ax.margins(0.02)
        _no_offset(ax)
        ax.set_xlabel(h_label)
        ax.set_ylabel(v_label)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    ax_xy.set_title("horizontal projection (x-y)", fontsize=10)
    v_title = "vertical projection (x-z)" if along_x else "vertical profile along the reference"
    if stretch > 1.0:
        v_title += " (vertical scale stretched: zones drawn as their cut through these altitudes)"
    ax_v.set_title(v_title, fontsize=10)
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
    obstacles = _obstacles(result)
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
            ts, c = ob.track_t_s, ob.track_m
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
        _readable_ylim(ax, [np.array([low, high])], MIN_SPANS["position_m"])
        ax.set_ylabel(name)
    # Right column: speed, heading, flight path, with limits where they exist.
    heading = np.unwrap(np.asarray(result.heading_rad, dtype=float)) * deg
    right = (
        ("speed (m/s)", np.asarray(result.speed_mps, dtype=float), ref_speed, limits.speed_mps,
         1.0, MIN_SPANS["speed_mps"]),
        ("heading ψ (deg)", heading, ref_heading, None, deg, MIN_SPANS["angle_deg"]),
        ("flight-path angle γ (deg)", np.asarray(result.flight_path_rad, dtype=float) * deg,
         ref_gamma, limits.flight_path_rad, deg, MIN_SPANS["angle_deg"]),
    )
    for ax, (name, values, ref_values, interval, factor, min_span) in zip(axes[:, 1], right,
                                                                          strict=True):
        ax.plot(t, ref_values, color=_REFERENCE, linestyle="--", linewidth=0.9)
        ax.plot(t, values, color=_AIRCRAFT, linewidth=1.6)
        shown = [values, ref_values]
        if interval is not None:
            for bound in interval:
                ax.axhline(bound * factor, color=_LIMIT, linewidth=0.7, alpha=0.8)
            shown.append(np.asarray(interval, dtype=float) * factor)
        _readable_ylim(ax, shown, min_span)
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


def separation_inputs_figure(result: SimulationResult) -> Figure:
    """Separation to each obstacle and the inputs against time, with zone radii and limits.

    Top: the distance from the aircraft to each obstacle's centre (from its ``appears_s``),
    the zone radius as a dashed line in the obstacle's colour and the closest approach marked
    and labelled; the vertical range stops at five zone radii so that the passes are readable
    (the start of a head-on encounter, kilometres away, runs off the top). Below: bank angle,
    load factor and thrust with the aircraft's limits (red); replans are ticks at the bottom.

    Parameters
    ----------
    result : SimulationResult
        The run (SI units; the bank angle drawn in degrees).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    from .replay import obstacle_truth

    deg = 180.0 / math.pi
    t = np.asarray(result.t_s, dtype=float)
    p = np.asarray(result.position_m, dtype=float)
    ids, radii, appears, centres = obstacle_truth(result)
    approaches = {ca.id: ca for ca in closest_approaches(result)}
    limits = result.scenario.aircraft.limits
    fig = _new_figure()
    axes = fig.subplots(4, 1, sharex=True, height_ratios=(1.6, 1.0, 1.0, 1.0))
    ax_sep = axes[0]
    handles = []
    tops = []
    for k, oid in enumerate(ids):
        colour = _obstacle_colour(k)
        known = t >= appears[k] - 1e-9
        d = np.where(known, np.linalg.norm(centres[k] - p, axis=1), np.nan)
        ax_sep.plot(t, d, color=colour, linewidth=1.6)
        if np.isfinite(d).any():
            i = int(np.nanargmin(d))
            when, dist = float(t[i]), float(d[i])
            ca = approaches.get(oid)
            if ca is not None and ca.min_distance_m is not None:   # metrics.json's numbers
                when, dist = float(ca.time_s), float(ca.min_distance_m)
            ax_sep.plot(when, dist, marker="o", color=colour, markeredgecolor="k",
                        markeredgewidth=0.5, linestyle="none")
            verdict = "VIOLATED" if dist < radii[k] else "clear"
            # below the point (under the zone line, where the curves do not go unless the zone
            # was entered), centred on it but kept inside the axes; on a white box
            span = float(t[-1] - t[0]) or 1.0
            where = (when - float(t[0])) / span
            ha = "left" if where < 0.12 else "right" if where > 0.88 else "center"
            below = dist > 0.45 * radii[k]
            ax_sep.annotate(f"{dist:.1f} m at {when:.1f} s ({verdict})", (when, dist),
                            xytext=(0, -9 if below else 9), textcoords="offset points",
                            ha=ha, va="top" if below else "bottom", fontsize=8, color=colour,
                            fontweight="bold", zorder=5,
                            bbox={"boxstyle": "round,pad=0.2", "facecolor": "white",
                                  "edgecolor": "none", "alpha": 0.85})
            tops.append(5.0 * radii[k])
        handles.append(Line2D([], [], color=colour, linewidth=1.6,
                              label=f"{oid}: centre distance"))
    # one dashed line per distinct radius: in the obstacle's colour, black when shared
    for radius in sorted(set(np.round(radii, 6).tolist())):
        owners = [k for k in range(len(ids)) if abs(radii[k] - radius) < 1e-6]
        colour = _obstacle_colour(owners[0]) if len(owners) == 1 else "k"
        ax_sep.axhline(radius, color=colour, linewidth=1.0, linestyle="--")
        who = ids[owners[0]] if len(owners) == 1 else ", ".join(ids[k] for k in owners)
        handles.append(Line2D([], [], color=colour, linewidth=1.0, linestyle="--",
                              label=f"zone radius {radius:g} m ({who})"))
    if tops:
        ax_sep.set_ylim(0.0, max(tops))
    else:
        ax_sep.text(0.5, 0.5, "no obstacles", transform=ax_sep.transAxes, ha="center",
                    va="center", color="0.4")
        ax_sep.set_ylim(0.0, 1.0)
    ax_sep.set_ylabel("separation (m)")
    _no_offset(ax_sep)
    inputs = (
        ("bank angle φ (deg)", np.asarray(result.bank_rad, dtype=float) * deg,
         np.asarray(limits.bank_rad, dtype=float) * deg, MIN_SPANS["angle_deg"]),
        ("load factor n (-)", np.asarray(result.load_factor, dtype=float),
         np.asarray(limits.load_factor, dtype=float), MIN_SPANS["load_factor"]),
        ("thrust T (N)", np.asarray(result.thrust_n, dtype=float),
         np.asarray(limits.thrust_n, dtype=float), MIN_SPANS["thrust_n"]),
    )
    for ax, (name, values, interval, min_span) in zip(axes[1:], inputs, strict=True):
        # zero-order hold: each input is applied over its step
        ax.step(t, values, where="post", color=_AIRCRAFT, linewidth=1.4)
        for bound in interval:
            ax.axhline(bound, color=_LIMIT, linewidth=0.8, alpha=0.9)
        _readable_ylim(ax, [values, interval], min_span)
        ax.set_ylabel(name)
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.5)
        ax.set_xlim(t[0], t[-1])
        _replan_ticks(ax, result)
    axes[-1].set_xlabel("time (s)")
    handles += [Line2D([], [], color=_AIRCRAFT, linewidth=1.4, label="input applied"),
                Line2D([], [], color=_LIMIT, linewidth=0.8, label="aircraft limits")]
    if result.replans:
        handles.append(Line2D([], [], color="0.35", linewidth=0.8, label="replans (ticks)"))
    fig.legend(handles=handles, loc="outside lower center",
               ncol=_legend_columns([h.get_label() for h in handles]), fontsize=8,
               frameon=False)
    fig.suptitle(_title(result, "separation and inputs"), fontsize=11)
    return fig


def _check_format(fmt: str) -> None:
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")


def save_figure(fig: Figure, path: str | os.PathLike, fmt: str = "png",
                dpi: float | None = None) -> Path:
    """Render ``fig`` on the Agg canvas into a PNG, PDF or SVG file (no pyplot).

    SVG keeps its text as text; PDF embeds its fonts as TrueType (Type 42: publishers' PDF
    checks reject the Type 3 fonts matplotlib writes by default); PDF and SVG carry no
    creation date, so a rerun writes the same bytes.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path-like
        Output file; its directory must exist.
    fmt : {"png", "pdf", "svg"}, optional
        File format (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default :data:`FIGURE_DPI`).

    Returns
    -------
    Path
        The file written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    _check_format(fmt)
    if dpi is not None and not (isinstance(dpi, int | float) and 0 < dpi < 10_000):
        raise ValueError(f"dpi: expected a positive number of dots per inch, got {dpi!r}")
    out = Path(path)
    FigureCanvasAgg(fig)
    # svg: keep text as text; pdf/svg metadata without dates, so reruns give the same bytes
    rc = {"svg.fonttype": "none", "svg.hashsalt": "splinecas"} if fmt == "svg" else (
        {"pdf.fonttype": 42} if fmt == "pdf" else {})
    metadata = {"CreationDate": None} if fmt == "pdf" else (
        {"Date": None} if fmt == "svg" else None)
    import matplotlib

    with matplotlib.rc_context(rc):
        fig.savefig(out, dpi=dpi or FIGURE_DPI, format=fmt, metadata=metadata)
    return out


def plot_trajectory(result: SimulationResult, path: str | os.PathLike, *, fmt: str = "png",
                    dpi: float | None = None) -> Path:
    """Draw :func:`trajectory_figure` into a file.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output file; its directory must exist.
    fmt : {"png", "pdf", "svg"}, optional
        File format (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default :data:`FIGURE_DPI`; for PDF and SVG it only sets
        the size of rasterised parts, of which there are none).

    Returns
    -------
    Path
        The file written.
    """
    return save_figure(trajectory_figure(result), path, fmt, dpi)


def plot_time_histories(result: SimulationResult, path: str | os.PathLike, *,
                        fmt: str = "png", dpi: float | None = None) -> Path:
    """Draw :func:`time_histories_figure` into a file.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output file; its directory must exist.
    fmt : {"png", "pdf", "svg"}, optional
        File format (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default :data:`FIGURE_DPI`).

    Returns
    -------
    Path
        The file written.
    """
    return save_figure(time_histories_figure(result), path, fmt, dpi)


def plot_separation_inputs(result: SimulationResult, path: str | os.PathLike, *,
                           fmt: str = "png", dpi: float | None = None) -> Path:
    """Draw :func:`separation_inputs_figure` into a file.

    Parameters
    ----------
    result : SimulationResult
        The run.
    path : str or path-like
        Output file; its directory must exist.
    fmt : {"png", "pdf", "svg"}, optional
        File format (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default :data:`FIGURE_DPI`).

    Returns
    -------
    Path
        The file written.
    """
    return save_figure(separation_inputs_figure(result), path, fmt, dpi)


_FIGURES = (("trajectory", plot_trajectory), ("time-histories", plot_time_histories),
            ("separation-inputs", plot_separation_inputs))
_WORKER_SHARES = (("trajectory", "separation-inputs"), ("time-histories",))
"""How :class:`FigureWorkers` splits the figures over two processes (about equal CPU time:
0.4 + 0.25 s against 0.4 s for paper-b)."""


def write_figures(result: SimulationResult, out_dir: str | os.PathLike, *, fmt: str = "png",
                  dpi: float | None = None, workers: FigureWorkers | None = None) -> list[Path]:
    """Write ``trajectory``, ``time-histories`` and ``separation-inputs`` into ``out_dir``.

    Parameters
    ----------
    result : SimulationResult
        The run.
    out_dir : str or path-like
        Output directory (created if needed).
    fmt : {"png", "pdf", "svg"}, optional
        File format and extension (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default :data:`FIGURE_DPI`).
    workers : FigureWorkers, optional
        Processes started earlier that draw the figures in parallel (the same files); a
        figure a worker could not draw is drawn here.

    Returns
    -------
    list of Path
        The files written, in that order.
    """
    _check_format(fmt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    drawn = workers.collect(result, out, fmt, dpi) if workers is not None else {}
    return [drawn.get(name) or plot(result, out / f"{name}.{fmt}", fmt=fmt, dpi=dpi)
            for name, plot in _FIGURES]


class FigureWorkers:
    """Two processes that draw a run's figures while its other files are written.

    A run's figures cost about as much CPU as the run itself (paper-b: 1 s of matplotlib's
    text and tick layout, 0.5 s to import it, against 0.8 s to fly); on two cores, forked
    once the run has flown, the workers import matplotlib and draw the three figures on both
    cores while the run's other files are written. (Forked before the flight they imported
    beside it, and their imports and the copy-on-write faults of the forked heap took
    paper-b's replan times in ``metrics.json`` from p99 6 ms to 14-22 ms, for the same wall
    time.)
    Forking needs Linux (``fork``; macOS's system libraries are not fork-safe) and at least
    two usable CPUs of which one is idle (the 1-minute load average at most the CPUs less
    one): elsewhere :meth:`start` returns None and the figures are drawn in the calling
    process. Use as a context manager; the workers never outlive it.
    """

    def __init__(self, processes: list[Any], connections: list[Any]) -> None:
        self._processes = processes
        self._connections = connections
        self._job: tuple[Any, Path, str, float | None] | None = None
        self._sent: list[Any] = []

    @classmethod
    def start(cls) -> FigureWorkers | None:
        """Fork the workers, or return None where forking is unsafe or pointless."""
        import multiprocessing
        import warnings

        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cpus = os.cpu_count() or 1
        if (sys.platform != "linux" or cpus < 2
                or "fork" not in multiprocessing.get_all_start_methods()):
            return None
        try:  # on busy cores the workers only add their own imports (measured: 20 % slower)
            if os.getloadavg()[0] > cpus - 1.0:
                return None
        except OSError:
            pass
        ctx = multiprocessing.get_context("fork")
        processes, connections = [], []
        with warnings.catch_warnings():
            # Python 3.12+ warns on fork() with threads; the only other threads here are
            # OpenBLAS's, which its own fork handler stops, and the workers call no BLAS
            warnings.simplefilter("ignore", DeprecationWarning)
            for _ in _WORKER_SHARES:
                here, there = ctx.Pipe()
                proc = ctx.Process(target=_figure_worker, args=(there,), daemon=True)
                try:
                    proc.start()
                except OSError:  # no processes left: draw here
                    break
                there.close()
                processes.append(proc)
                connections.append(here)
        if not processes:
            return None
        return cls(processes, connections)

    def submit(self, result: SimulationResult, out: Path, fmt: str, dpi: float | None
               ) -> None:
        """Send the workers their shares of the figures of ``result`` (drawn meanwhile).

        ``out`` must exist. :func:`write_figures` with the same arguments collects them."""
        self._job = (result, Path(out), fmt, dpi)
        self._sent = []
        for conn, names in zip(self._connections, _WORKER_SHARES, strict=False):
            try:
                conn.send((names, result, Path(out), fmt, dpi))
                self._sent.append(conn)
            except (OSError, EOFError, ValueError):  # a worker gone: its share is drawn here
                pass

    def collect(self, result: SimulationResult, out: Path, fmt: str, dpi: float | None
                ) -> dict[str, Path]:
        """The figures the workers wrote for these arguments (submitted now if not yet), by
        name; a figure missing from it was not drawn."""
        job = self._job
        if job is None or job[0] is not result or job[1:] != (Path(out), fmt, dpi):
            self.submit(result, out, fmt, dpi)
        drawn: dict[str, Path | None] = {}
        for conn in self._sent:
            try:
                drawn.update(conn.recv())
            except (OSError, EOFError):
                pass
        self._job, self._sent = None, []
        return {name: path for name, path in drawn.items() if path is not None}

    def close(self) -> None:
        """Stop the workers (they exit at once when idle)."""
        for conn in self._connections:
            try:
                conn.send(None)
            except (OSError, EOFError, ValueError):
                pass
            conn.close()
        for proc in self._processes:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join()
        self._connections, self._processes = [], []

    def __enter__(self) -> FigureWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _figure_worker(conn: Any) -> None:
    """A worker's life: import matplotlib, then draw what it is sent until told to stop.

    It answers each job with ``{name: path or None}``: None for a figure it failed to draw
    (the parent draws that one itself, so a real error surfaces there, as without workers)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    import matplotlib.figure  # noqa: F401  (the import this worker exists to do early)
    import mpl_toolkits.mplot3d  # noqa: F401
    from matplotlib.backends import backend_agg  # noqa: F401

    plots = dict(_FIGURES)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        names, result, out, fmt, dpi = job
        done: dict[str, Path | None] = {}
        for name in names:
            try:
                done[name] = plots[name](result, out / f"{name}.{fmt}", fmt=fmt, dpi=dpi)
            except Exception:  # drawn again by the parent, which reports the error
                done[name] = None
        conn.send(done)
