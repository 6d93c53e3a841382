"""Campaign statistics: rates with confidence intervals, risk ratios, distributions, summary.

Intervals
---------
Rates (loss of separation, NMAC) get the exact **Clopper-Pearson** interval: it never covers
less than its level, and it is honest about zero counts (0 events in ``n`` gives ``[0, u]`` with
``u = 1 - (alpha/2)^(1/n)``, about ``3.7 / n`` at 95 %). :func:`wilson` is available too.

The **risk ratio** is ``rate_equipped / rate_unequipped``. The two rates come from the *same*
encounters (a paired design), so intervals that assume independent groups do not apply exactly.
The interval reported as ``ci95`` is valid whatever the dependence between the two: it combines
two Clopper-Pearson intervals at level ``1 - alpha/2`` each (Bonferroni),

    [ L_eq / U_uneq ,  U_eq / L_uneq ],

which contains the true ratio whenever both rate intervals contain their rates, an event of
probability at least ``1 - alpha``. It is conservative, and it handles a zero equipped count
(lower bound 0, upper bound finite) without any correction. When the unequipped count is zero
the ratio is undefined: value and bounds are ``null``. For reference the usual **Katz**
log interval (independent groups) is also given as ``katz_ci95``; with a zero count it uses the
Haldane-Anscombe correction (0.5 added to each of the four cells), as documented there.

Distributions are summarised by quantiles (linear interpolation, ``numpy.quantile``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import scipy.stats

from ..metrics import json_ready

__all__ = [
    "QUANTILES",
    "SUMMARY_FORMAT",
    "clopper_pearson",
    "katz_interval",
    "quantiles",
    "rate",
    "risk_ratio",
    "round_floats",
    "summarize_rows",
    "wilson",
]

SUMMARY_FORMAT = 1
"""Version of the ``summary.json`` layout."""

QUANTILES = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0)
"""Quantiles reported for each distribution."""

_DECIMALS = 6


def _check_counts(k: int, n: int) -> tuple[int, int]:
    for name, value in (("k", k), ("n", n)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
    if k > n:
        raise ValueError(f"k: expected at most n = {n}, got {k}")
    return int(k), int(n)


def _check_confidence(confidence: float) -> float:
    if not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    return float(confidence)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion.

    Parameters
    ----------
    k : int
        Events.
    n : int
        Trials (positive).
    confidence : float, optional
        Confidence level.

    Returns
    -------
    (low, high)
        ``low = B(alpha/2; k, n-k+1)`` (0 when ``k = 0``) and ``high = B(1-alpha/2; k+1, n-k)``
        (1 when ``k = n``), ``B`` the beta quantile.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        raise ValueError("n: expected at least one trial")
    alpha = 1.0 - _check_confidence(confidence)
    low = 0.0 if k == 0 else float(scipy.stats.beta.ppf(alpha / 2.0, k, n - k + 1))
    high = 1.0 if k == n else float(scipy.stats.beta.ppf(1.0 - alpha / 2.0, k + 1, n - k))
    return low, high


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (no continuity correction).

    Parameters
    ----------
    k : int
        Events.
    n : int
        Trials (positive).
    confidence : float, optional
        Confidence level.

    Returns
    -------
    (low, high)
    """
    k, n = _check_counts(k, n)
    if n == 0:
        raise ValueError("n: expected at least one trial")
    z = float(scipy.stats.norm.ppf(0.5 + 0.5 * _check_confidence(confidence)))
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(k: int, n: int, confidence: float = 0.95) -> dict[str, Any]:
    """A count, its rate and its Clopper-Pearson interval, as a JSON-ready mapping.

    Parameters
    ----------
    k : int
        Events.
    n : int
        Trials.
    confidence : float, optional
        Confidence level.

    Returns
    -------
    dict
        ``count``, ``n``, ``rate`` (None when ``n = 0``), ``ci95`` (``[low, high]`` or None)
        and ``method``.
    """
    k, n = _check_counts(k, n)
    if n == 0:
        return {"count": k, "n": 0, "rate": None, "ci95": None, "method": "clopper-pearson"}
    low, high = clopper_pearson(k, n, confidence)
    return {"count": k, "n": n, "rate": k / n, "ci95": [low, high], "method": "clopper-pearson"}


def katz_interval(k1: int, n1: int, k2: int, n2: int,
                  confidence: float = 0.95) -> tuple[float, float, float, bool]:
    """Katz log interval of the risk ratio ``(k1/n1) / (k2/n2)`` (independent groups).

    With a zero count (``k1``, ``k2``, ``n1 - k1`` or ``n2 - k2``) 0.5 is added to each of the
    four cells (Haldane-Anscombe), i.e. ``k -> k + 0.5`` and ``n -> n + 1`` in both groups.

    Parameters
    ----------
    k1, n1 : int
        Events and trials of the numerator group.
    k2, n2 : int
        Events and trials of the denominator group.
    confidence : float, optional
        Confidence level.

    Returns
    -------
    (ratio, low, high, corrected)
        The (possibly corrected) ratio, its bounds and whether the correction was applied.
    """
    k1, n1 = _check_counts(k1, n1)
    k2, n2 = _check_counts(k2, n2)
    if n1 == 0 or n2 == 0:
        raise ValueError("n1, n2: expected at least one trial in each group")
    z = float(scipy.stats.norm.ppf(0.5 + 0.5 * _check_confidence(confidence)))
    corrected = min(k1, k2, n1 - k1, n2 - k2) == 0
    a, m1, c, m2 = (k1 + 0.5, n1 + 1.0, k2 + 0.5, n2 + 1.0) if corrected else (k1, n1, k2, n2)
    ratio = (a / m1) / (c / m2)
    se = math.sqrt(max(1.0 / a - 1.0 / m1 + 1.0 / c - 1.0 / m2, 0.0))
    return ratio, ratio * math.exp(-z * se), ratio * math.exp(z * se), corrected


def risk_ratio(k_equipped: int, k_unequipped: int, n: int,
               confidence: float = 0.95) -> dict[str, Any]:
    """Risk ratio of paired rates with a dependence-free interval (see the module notes).

    Parameters
    ----------
    k_equipped : int
        Events with avoidance.
    k_unequipped : int
        Events without avoidance, on the same ``n`` encounters.
    n : int
        Encounters.
    confidence : float, optional
        Confidence level.

    Returns
    -------
    dict
        ``value`` (None when ``k_unequipped = 0``), ``ci95`` ``[low, high]`` (None when
        undefined), ``method``, ``katz_ci95`` and ``katz_corrected``.
    """
    _check_counts(k_equipped, n)
    _check_counts(k_unequipped, n)
    conf = _check_confidence(confidence)
    out: dict[str, Any] = {"value": None, "ci95": None,
                           "method": "bonferroni-clopper-pearson", "katz_ci95": None,
                           "katz_corrected": None}
    if n == 0 or k_unequipped == 0:
        return out
    half = 1.0 - (1.0 - conf) / 2.0
    lo_e, hi_e = clopper_pearson(k_equipped, n, half)
    lo_u, hi_u = clopper_pearson(k_unequipped, n, half)
    out["value"] = k_equipped / k_unequipped
    out["ci95"] = [lo_e / hi_u, hi_e / lo_u]
    _, k_lo, k_hi, corrected = katz_interval(k_equipped, n, k_unequipped, n, conf)
    out["katz_ci95"] = [k_lo, k_hi]
    out["katz_corrected"] = corrected
    return out


def quantiles(values: Iterable[float | None]) -> dict[str, Any] | None:
    """Quantiles (:data:`QUANTILES`), mean and count of the finite values, or None if none.

    Parameters
    ----------
    values : iterable of float or None
        The values (None and non-finite ones are left out).

    Returns
    -------
    dict or None
        ``n``, ``mean``, ``min``, ``p01`` ... ``p99``, ``max``.
    """
    arr = np.array([v for v in values if v is not None], dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return None
    qs = np.quantile(arr, QUANTILES)
    out: dict[str, Any] = {"n": int(arr.size), "mean": float(arr.mean())}
    for q, v in zip(QUANTILES, qs, strict=True):
        key = "min" if q == 0.0 else "max" if q == 1.0 else f"p{round(q * 100):02d}"
        out[key] = float(v)
    return out


def round_floats(value: Any, decimals: int = _DECIMALS) -> Any:
    """Round every float in a nested structure (for JSON); see :func:`metrics.json_ready`.

    Parameters
    ----------
    value : Any
        Nested mappings, sequences and numbers.
    decimals : int, optional
        Decimals kept.

    Returns
    -------
    Any
    """
    return json_ready(value, decimals)


def _count(rows: Sequence[Mapping[str, Any]], key: str) -> int:
    return sum(1 for r in rows if r.get(key))


def _side(rows: Sequence[Mapping[str, Any]], prefix: str, confidence: float) -> dict[str, Any]:
    n = len(rows)
    return {
        "los": rate(_count(rows, f"{prefix}_los"), n, confidence),
        "nmac": rate(_count(rows, f"{prefix}_nmac"), n, confidence),
        "min_distance_m": quantiles(r[f"{prefix}_min_distance_m"] for r in rows),
        "min_clearance_m": quantiles(r[f"{prefix}_min_clearance_m"] for r in rows),
        "cpa_horizontal_m": quantiles(r[f"{prefix}_cpa_horizontal_m"] for r in rows),
        "cpa_vertical_m": quantiles(r[f"{prefix}_cpa_vertical_m"] for r in rows),
    }


def _indices(rows: Iterable[Mapping[str, Any]], limit: int | None = None) -> list[int]:
    out = [int(r["index"]) for r in rows]
    return out if limit is None else out[:limit]


def summarize_rows(rows: Iterable[Mapping[str, Any]], *, campaign: Mapping[str, Any] | None = None,
                   confidence: float = 0.95, list_limit: int = 1000) -> dict[str, Any]:
    """The deterministic part of ``summary.json`` from the per-encounter rows.

    Parameters
    ----------
    rows : iterable of mapping
        Rows of :func:`splinecas.campaign.evaluate.evaluate_index` (any order; sorted by index
        here).
    campaign : mapping, optional
        Campaign identity copied into the summary (seed, generator version, radius, ...).
    confidence : float, optional
        Confidence level of every interval (the keys say ``ci95`` whatever it is).
    list_limit : int, optional
        At most this many indices in each list of encounters.

    Returns
    -------
    dict
        JSON-ready, floats rounded to 6 decimals; no timing (the runner adds ``timing``).
    """
    ordered = sorted(rows, key=lambda r: int(r["index"]))
    errors = [r for r in ordered if r.get("error")]
    ok = [r for r in ordered if not r.get("error")]
    n = len(ok)
    k_eq_los, k_un_los = _count(ok, "equipped_los"), _count(ok, "unequipped_los")
    k_eq_nmac, k_un_nmac = _count(ok, "equipped_nmac"), _count(ok, "unequipped_nmac")

    conflicts = [r for r in ok if r["unequipped_los"] and r.get("feasible") is True]
    unresolved = [r for r in conflicts if r["equipped_los"]]
    unknown_conflicts = [r for r in ok if r["unequipped_los"] and r.get("feasible") is None]
    induced = [r for r in ok if r["equipped_los"] and not r["unequipped_los"]]
    infeasible = [r for r in ok if r.get("feasible") is False]
    unknown = [r for r in ok if r.get("feasible") is None]
    # whether avoidance resolved every feasible conflict; None when none of those was lost
    # but conflicts of unknown feasibility were (a user's set has no escape check)
    holds: bool | None = not unresolved
    if holds and any(r["equipped_los"] for r in unknown_conflicts):
        holds = None

    families: dict[str, dict[str, Any]] = {}
    for r in ok:
        fam = families.setdefault(str(r["family"]), {
            "encounters": 0, "equipped_los": 0, "unequipped_los": 0, "equipped_nmac": 0,
            "unequipped_nmac": 0, "infeasible": 0})
        fam["encounters"] += 1
        for key in ("equipped_los", "unequipped_los", "equipped_nmac", "unequipped_nmac"):
            fam[key] += bool(r[key])
        fam["infeasible"] += r.get("feasible") is False

    summary: dict[str, Any] = {
        "format": SUMMARY_FORMAT,
        "kind": "splinecas-campaign-summary",
        "campaign": dict(campaign or {}),
        "encounters": len(ordered),
        "evaluated": n,
        "errors": {"count": len(errors), "indices": _indices(errors, list_limit),
                   "first": [{"index": int(r["index"]), "error": r["error"],
                              **({"file": r["file"]} if r.get("file") else {})}
                             for r in errors[:10]]},
        "equipped": _side(ok, "equipped", confidence),
        "unequipped": _side(ok, "unequipped", confidence),
        "risk_ratio_los": risk_ratio(k_eq_los, k_un_los, n, confidence),
        "risk_ratio_nmac": risk_ratio(k_eq_nmac, k_un_nmac, n, confidence),
        "resolution": {
            "unequipped_los": k_un_los,
            "unequipped_los_feasible": len(conflicts),
            "equipped_los_among_them": len(unresolved),
            "unresolved_indices": _indices(unresolved, list_limit),
            "holds": holds,
            "unequipped_los_feasibility_unknown": len(unknown_conflicts),
            "equipped_los_among_unknown": sum(1 for r in unknown_conflicts
                                              if r["equipped_los"]),
            "induced_los": len(induced),
            "induced_indices": _indices(induced, list_limit),
        },
        "feasibility": {"feasible": n - len(infeasible) - len(unknown),
                        "infeasible": len(infeasible), "unknown": len(unknown),
                        "infeasible_indices": _indices(infeasible, list_limit)},
        "by_family": {name: families[name] for name in sorted(families)},
        "path": {
            "max_cross_track_m": quantiles(r["max_cross_track_m"] for r in ok),
            "final_cross_track_m": quantiles(r["final_cross_track_m"] for r in ok),
            "extra_distance_m": quantiles(r["extra_distance_m"] for r in ok),
            "extra_path_m": quantiles(r.get("extra_path_m") for r in ok),
            "final_schedule_delay_s": quantiles(r.get("final_schedule_delay_s") for r in ok),
        },
        "replans": {
            "total": int(sum(r["replans"] or 0 for r in ok)),
            "fallbacks": int(sum(r["fallbacks"] or 0 for r in ok)),
            "unsafe": int(sum(r["unsafe_replans"] or 0 for r in ok)),
            "errors": int(sum(r.get("replan_errors") or 0 for r in ok)),
            "encounters_with_fallbacks": sum(1 for r in ok if r["fallbacks"]),
            "encounters_with_errors": sum(1 for r in ok if r.get("replan_errors")),
            "encounters_with_limits_exceeded": sum(1 for r in ok if r["limits_exceeded"]),
        },
        "confidence": confidence,
    }
    return round_floats(summary)
