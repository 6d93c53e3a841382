"""Campaign figures (matplotlib ``Figure`` objects on the Agg canvas, no pyplot).

- :func:`closest_approach_figure`: histograms of the closest approach (distance to the
  nearest obstacle centre) with and without avoidance, the zone radius marked: unequipped as
  a light filled area, equipped as a bold outline on top, so overlapping bins stay legible.
- :func:`miss_distance_figure`: horizontal against vertical separation at the closest approach,
  unequipped and equipped side by side, with the protection zone (a sphere: the quarter circle
  ``h^2 + v^2 = R^2``) and the NMAC box (152.4 m by 30.48 m).
- :func:`paired_figure`: each encounter's closest approach with avoidance against without it.

:func:`write_campaign_figures` writes all three as PNG (default), PDF or SVG files.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .evaluate import NMAC_HORIZONTAL_M, NMAC_VERTICAL_M

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["closest_approach_figure", "miss_distance_figure", "paired_figure",
           "write_campaign_figures"]

_DPI = 110
_EQUIPPED = "#1f77b4"
_UNEQUIPPED = "#d62728"


def _figure(width_in: float, height_in: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=_DPI, layout="constrained")


def _column(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows
                     if not r.get("error")], dtype=float)


def _counts(rows: Sequence[Mapping[str, Any]], prefix: str) -> str:
    ok = [r for r in rows if not r.get("error")]
    los = sum(1 for r in ok if r[f"{prefix}_los"])
    nmac = sum(1 for r in ok if r[f"{prefix}_nmac"])
    return f"LoS {los}/{len(ok)}, NMAC {nmac}"


def closest_approach_figure(rows: Sequence[Mapping[str, Any]], radius_m: float) -> Figure:
    """Histograms of the closest approach with and without avoidance.

    Parameters
    ----------
    rows : sequence of mapping
        Campaign rows.
    radius_m : float
        Protection-zone radius, m (marked).
    """
    eq = _column(rows, "equipped_min_distance_m")
    un = _column(rows, "unequipped_min_distance_m")
    fig = _figure(8.0, 4.5)
    ax = fig.add_subplot()
    finite = np.concatenate([eq[np.isfinite(eq)], un[np.isfinite(un)]])
    top = max(float(np.quantile(finite, 0.98)) if finite.size else 0.0, 2.5 * radius_m)
    bins = np.linspace(0.0, top, 61)
    # Overlaps stay legible: the unequipped counts are a light filled area, the equipped ones
    # an outline on top (no blending of two fills into an unlabelled third colour).
    ax.hist(np.clip(un[np.isfinite(un)], 0, top), bins=bins, histtype="stepfilled",
            facecolor=_UNEQUIPPED, alpha=0.3, edgecolor="none",
            label=f"unequipped (flies the reference): {_counts(rows, 'unequipped')}")
    ax.hist(np.clip(un[np.isfinite(un)], 0, top), bins=bins, histtype="step",
            color=_UNEQUIPPED, linewidth=0.8, alpha=0.8)
    ax.hist(np.clip(eq[np.isfinite(eq)], 0, top), bins=bins, histtype="step",
            color=_EQUIPPED, linewidth=2.0,
            label=f"equipped (avoidance): {_counts(rows, 'equipped')}")
    ax.axvline(radius_m, color="k", lw=1.2, ls="--", label=f"zone radius {radius_m:g} m")
    ax.set_xlabel("closest approach to an obstacle centre, m (last bin: this or more)")
    ax.set_ylabel("encounters")
    if len(eq) > 50:
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _pos: f"{value:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel("encounters (log scale)")
    ax.set_title(f"Closest approach over {len(eq)} encounters")
    ax.legend(fontsize=8, loc="upper right")
    return fig


def miss_distance_figure(rows: Sequence[Mapping[str, Any]], radius_m: float) -> Figure:
    """Horizontal vs vertical separation at the closest approach, without and with avoidance.

    Parameters
    ----------
    rows : sequence of mapping
        Campaign rows.
    radius_m : float
        Protection-zone radius, m.
    """
    fig = _figure(11.0, 4.8)
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    lim_h = 2.5 * radius_m
    lim_v = max(1.2 * radius_m, 100.0)
    theta = np.linspace(0.0, 0.5 * np.pi, 100)
    for ax, prefix, colour, title in ((axes[0], "unequipped", _UNEQUIPPED, "without avoidance"),
                                      (axes[1], "equipped", _EQUIPPED, "with avoidance")):
        h = _column(rows, f"{prefix}_cpa_horizontal_m")
        v = _column(rows, f"{prefix}_cpa_vertical_m")
        los = np.array([bool(r[f"{prefix}_los"]) for r in rows if not r.get("error")])
        keep = np.isfinite(h) & np.isfinite(v)
        ax.scatter(np.minimum(h[keep & ~los], lim_h), np.minimum(v[keep & ~los], lim_v), s=6,
                   color=colour, alpha=0.5, lw=0, label="no loss of separation")
        ax.scatter(np.minimum(h[keep & los], lim_h), np.minimum(v[keep & los], lim_v), s=14,
                   color="k", marker="x", lw=0.8, label="loss of separation")
        ax.plot(radius_m * np.cos(theta), radius_m * np.sin(theta), "k--", lw=1,
                label=f"zone ({radius_m:g} m sphere)")
        ax.plot([0, NMAC_HORIZONTAL_M, NMAC_HORIZONTAL_M], [NMAC_VERTICAL_M, NMAC_VERTICAL_M, 0],
                color="#9467bd", lw=1.2, label="NMAC (152.4 m, 30.48 m)")
        ax.set_xlim(0, lim_h * 1.02)
        ax.set_ylim(0, lim_v * 1.02)
        ax.set_xlabel("horizontal separation at closest approach, m")
        ax.set_title(f"{title}: {_counts(rows, prefix)}", fontsize=10)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("vertical separation at closest approach, m")
    fig.suptitle("Miss distances (values beyond the axes are drawn on the edge)", fontsize=11)
    return fig


def paired_figure(rows: Sequence[Mapping[str, Any]], radius_m: float) -> Figure:
    """Each encounter's closest approach with avoidance against without it.

    Parameters
    ----------
    rows : sequence of mapping
        Campaign rows.
    radius_m : float
        Protection-zone radius, m.
    """
    un = _column(rows, "unequipped_min_distance_m")
    eq = _column(rows, "equipped_min_distance_m")
    keep = np.isfinite(un) & np.isfinite(eq)
    top = 3.0 * radius_m
    fig = _figure(6.0, 5.5)
    ax = fig.add_subplot()
    ax.scatter(np.minimum(un[keep], top), np.minimum(eq[keep], top), s=6, alpha=0.5, lw=0,
               color=_EQUIPPED)
    ax.plot([0, top], [0, top], color="0.6", lw=0.8, label="no change")
    ax.axhline(radius_m, color="k", ls="--", lw=1, label=f"zone radius {radius_m:g} m")
    ax.axvline(radius_m, color="k", ls="--", lw=1)
    ax.set_xlim(0, top * 1.02)
    ax.set_ylim(0, top * 1.02)
    ax.set_aspect("equal")
    ax.set_xlabel("closest approach without avoidance, m")
    ax.set_ylabel("closest approach with avoidance, m")
    ax.set_title("Per encounter (values beyond the axes on the edge)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def write_campaign_figures(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike,
                           radius_m: float, *, fmt: str = "png",
                           dpi: float | None = None) -> list[Path]:
    """Write ``closest-approach``, ``miss-distance`` and ``paired`` figures.

    Parameters
    ----------
    rows : sequence of mapping
        Campaign rows.
    out_dir : str or path-like
        Output directory (created if needed).
    radius_m : float
        Protection-zone radius, m.
    fmt : {"png", "pdf", "svg"}, optional
        File format and extension (default PNG).
    dpi : float, optional
        Resolution, dots per inch (default 110).

    Returns
    -------
    list of Path
        The files written (none when every row is an error row).
    """
    from ..plotting import save_figure

    dpi = dpi or _DPI
    rows = [r for r in rows if not r.get("error")]  # (an error row has no separations)
    if not rows:  # every encounter failed: nothing to draw (the summary says why)
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [save_figure(closest_approach_figure(rows, radius_m), out / f"closest-approach.{fmt}",
                        fmt, dpi),
            save_figure(miss_distance_figure(rows, radius_m), out / f"miss-distance.{fmt}",
                        fmt, dpi),
            save_figure(paired_figure(rows, radius_m), out / f"paired.{fmt}", fmt, dpi)]
