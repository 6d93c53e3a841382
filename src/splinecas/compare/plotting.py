"""Figures of a comparison: miss distances per method, and deviation against separation."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_deviation_vs_separation", "plot_miss_scatter"]

_COLOURS = {"none": "0.5", "splinecas": "tab:blue", "splinecas-2s": "navy", "paper": "tab:cyan",
            "mvp": "tab:red", "eby": "tab:orange", "ssd": "tab:purple", "geometric": "tab:green"}


_MARKERS = {"splinecas": "o", "splinecas-2s": "o", "paper": "s", "mvp": "D", "eby": "^",
            "ssd": "v", "geometric": "P"}
"""Median markers: distinct shapes, so that coinciding medians (MVP and SSD) stay visible."""


def _by_method(rows: Sequence[Mapping[str, Any]], methods: Sequence[str]
               ) -> dict[str, list[Mapping[str, Any]]]:
    out: dict[str, list[Mapping[str, Any]]] = {m: [] for m in methods}
    for r in rows:
        if not r.get("error") and r["method"] in out and r.get("min_distance_m") is not None \
                and r.get("unequipped_min_distance_m") is not None:
            out[r["method"]].append(r)
    return out


def plot_miss_scatter(rows: Sequence[Mapping[str, Any]], methods: Sequence[str],
                      radius_m: float, path: str | os.PathLike) -> Path:
    """One panel per method: closest approach flown against closest approach unavoided.

    Parameters
    ----------
    rows : sequence of mapping
        Comparison rows (:func:`splinecas.compare.run.evaluate_chunk`).
    methods : sequence of str
        Methods to draw, in order.
    radius_m : float
        Protection-zone radius drawn as the separation line, m.
    path : str or path-like
        Output PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _by_method(rows, methods)
    ncols = min(4, len(methods))
    nrows = math.ceil(len(methods) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 3.4 * nrows), squeeze=False,
                             sharex=True, sharey=True)
    top = 1.0
    for rs in groups.values():
        for r in rs:
            top = max(top, r["unequipped_min_distance_m"], r["min_distance_m"])
    top = min(top, 1500.0)
    for ax, method in zip(axes.flat, methods, strict=False):
        rs = groups[method]
        x = np.array([r["unequipped_min_distance_m"] for r in rs], dtype=float)
        y = np.array([r["min_distance_m"] for r in rs], dtype=float)
        los = np.array([bool(r["los"]) for r in rs], dtype=bool)
        ax.scatter(x[~los], y[~los], s=5, color=_COLOURS.get(method, "k"), alpha=0.5,
                   linewidths=0)
        ax.scatter(x[los], y[los], s=9, color="crimson", marker="x", linewidths=0.8,
                   label=f"LoS ({int(los.sum())})")
        ax.axhline(radius_m, color="k", lw=0.7, ls="--")
        ax.axvline(radius_m, color="k", lw=0.7, ls=":")
        ax.plot([0, top], [0, top], color="0.6", lw=0.6)
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_title(f"{method} (n = {len(rs)})", fontsize=10)
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    for ax in axes.flat[len(methods):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("closest approach without avoidance (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("closest approach flown (m)")
    fig.suptitle(f"Miss distance per method (dashed: zone radius {radius_m:g} m)", fontsize=11)
    return _save(fig, path)


def plot_deviation_vs_separation(rows: Sequence[Mapping[str, Any]], methods: Sequence[str],
                                 radius_m: float, path: str | os.PathLike) -> Path:
    """The trade-off: largest deviation from the route against the closest approach flown.

    Only the encounters that lose separation without avoidance are drawn (the ones that need
    a manoeuvre), one colour per method, with each method's median as a large marker.

    Parameters
    ----------
    rows : sequence of mapping
        Comparison rows.
    methods : sequence of str
        Methods to draw (``none`` is skipped: it never deviates).
    radius_m : float
        Zone radius, m.
    path : str or path-like
        Output PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conflict = {r["index"] for r in rows if not r.get("error") and r.get("unequipped_los")}
    groups = _by_method(rows, methods)
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for method in methods:
        if method == "none":
            continue
        rs = [r for r in groups[method] if r["index"] in conflict]
        if not rs:
            continue
        x = np.array([max(r["max_deviation_m"], 0.1) for r in rs], dtype=float)
        y = np.array([r["min_distance_m"] for r in rs], dtype=float)
        colour = _COLOURS.get(method, "k")
        ax.scatter(x, y, s=6, color=colour, alpha=0.35, linewidths=0)
        ax.scatter([np.median(x)], [np.median(y)], s=110, color=colour, edgecolors="k",
                   marker=_MARKERS.get(method, "o"), zorder=3,
                   label=f"{method}: median {np.median(x):.0f} m off route, "
                         f"{np.median(y):.0f} m miss")
    ax.axhline(radius_m, color="k", lw=0.8, ls="--", label=f"zone radius {radius_m:g} m")
    ax.set_xscale("log")
    ax.set_xlabel("largest deviation from the route (m, log scale)")
    ax.set_ylabel("closest approach flown (m)")
    ax.set_title(f"Deviation against separation ({len(conflict)} encounters that lose "
                 "separation unavoided)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right", framealpha=0.9)
    return _save(fig, path)


def _save(fig: Any, path: str | os.PathLike) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
