"""Bringing encounter sets from elsewhere: recorded tracks and sampled encounter models.

``splinecas campaign --scenarios DIR`` flies every scenario file in a folder. These helpers turn
the two common sources of encounters into such files (``docs/campaigns.md`` shows whole
conversions):

- **Recorded surveillance** (ADS-B, radar): positions in latitude, longitude and altitude become
  local ``x, y, z`` metres with :func:`geodetic_to_local` (exact WGS-84 geodetic -> ECEF -> local
  east-north-up, so ``x`` is east, ``y`` north, ``z`` up, and a file's heading 90 deg is north),
  and each aircraft's path is written as a ``track_csv`` file with :func:`write_track_csv`.
- **Encounter models** (e.g. the MIT Lincoln Laboratory uncorrelated and correlated encounter
  models, whose samples give each aircraft an initial state and piecewise-constant turn rate,
  acceleration and vertical rate): :func:`manoeuvres_from_controls` turns a sampled control
  history into the ``manoeuvres`` segments of the file format.

The files are plain data: nothing here flies anything, and the scenario loader checks every
file it is given (a bad one is an error row of the campaign, naming the file and the key).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import LOCAL_FRAME, in_local_frame

__all__ = [
    "FEET_M",
    "KNOT_MPS",
    "WGS84_A_M",
    "WGS84_F",
    "geodetic_to_local",
    "manoeuvres_from_controls",
    "write_track_csv",
]

WGS84_A_M = 6378137.0
"""WGS-84 semi-major axis, m."""

WGS84_F = 1.0 / 298.257223563
"""WGS-84 flattening."""

FEET_M = 0.3048
"""One foot, m."""

KNOT_MPS = 1852.0 / 3600.0
"""One knot, m/s."""

_E2 = WGS84_F * (2.0 - WGS84_F)


def _ecef(lat_rad: NDArray[np.float64], lon_rad: NDArray[np.float64],
          h_m: NDArray[np.float64]) -> NDArray[np.float64]:
    n = WGS84_A_M / np.sqrt(1.0 - _E2 * np.sin(lat_rad) ** 2)
    return np.stack([(n + h_m) * np.cos(lat_rad) * np.cos(lon_rad),
                     (n + h_m) * np.cos(lat_rad) * np.sin(lon_rad),
                     (n * (1.0 - _E2) + h_m) * np.sin(lat_rad)], axis=-1)


def geodetic_to_local(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike,
                      origin: Sequence[float]) -> NDArray[np.float64]:
    """Positions in the scenario frame (local east, north, up) from WGS-84 coordinates.

    Parameters
    ----------
    lat_deg, lon_deg : array_like, shape (N,)
        Geodetic latitude and longitude, deg.
    alt_m : array_like, shape (N,)
        Height above the ellipsoid, m (use the same datum for every aircraft; a barometric
        altitude converted to metres is fine when all aircraft report it).
    origin : (lat_deg, lon_deg, alt_m)
        The point that becomes ``(0, 0, 0)``. Pick it near the encounter (and
        ``alt_m = 0`` to keep altitudes as ``z``): the frame is a tangent plane, so ``z``
        departs from the altitude by ``d^2 / (2 R)`` at a distance ``d`` (8 m at 10 km).

    Returns
    -------
    ndarray, shape (N, 3)
        ``x`` east, ``y`` north, ``z`` up, m.
    """
    lat = np.radians(np.atleast_1d(np.asarray(lat_deg, dtype=float)))
    lon = np.radians(np.atleast_1d(np.asarray(lon_deg, dtype=float)))
    h = np.atleast_1d(np.asarray(alt_m, dtype=float))
    if not (lat.shape == lon.shape == h.shape) or lat.ndim != 1:
        raise ValueError(f"lat_deg, lon_deg, alt_m: expected 1-D arrays of one length, got "
                         f"shapes {lat.shape}, {lon.shape}, {h.shape}")
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon)) and np.all(np.isfinite(h))):
        raise ValueError("lat_deg, lon_deg, alt_m: expected finite numbers")
    if np.any(np.abs(lat) > 0.5 * math.pi):
        raise ValueError("lat_deg: expected latitudes within [-90, 90] deg")
    try:
        lat0, lon0, h0 = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise ValueError(f"origin: expected (lat_deg, lon_deg, alt_m), got {origin!r}") from None
    if not (all(math.isfinite(v) for v in (lat0, lon0, h0)) and -90.0 <= lat0 <= 90.0):
        raise ValueError(f"origin: expected finite (lat_deg, lon_deg, alt_m) with a latitude "
                         f"within [-90, 90] deg, got {tuple(origin)!r}")
    lat0, lon0 = math.radians(lat0), math.radians(lon0)
    d = _ecef(lat, lon, h) - _ecef(np.array(lat0), np.array(lon0), np.array(h0))
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    east = -so * d[:, 0] + co * d[:, 1]
    north = -sl * co * d[:, 0] - sl * so * d[:, 1] + cl * d[:, 2]
    up = cl * co * d[:, 0] + cl * so * d[:, 1] + sl * d[:, 2]
    return np.stack([east, north, up], axis=-1)


def write_track_csv(path: str | os.PathLike, t_s: ArrayLike, positions_m: ArrayLike) -> Path:
    """Write a ``track_csv`` file (columns ``t_s, x_m, y_m, z_m``) for a scenario's obstacle.

    Parameters
    ----------
    path : str or path-like
        The file; its folder is created if needed. In the scenario, ``track_csv`` is relative
        to the scenario file's folder.
    t_s : array_like, shape (N,)
        Times, s, strictly increasing (shift recorded times so that the scenario starts at 0).
    positions_m : array_like, shape (N, 3)
        Positions in the scenario frame, m (:func:`geodetic_to_local`).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        Fewer than two rows, times not strictly increasing, or a non-finite value (the loader
        would reject the file; this says so before it is written).
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(positions_m, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t_s: expected at least two times, got shape {t.shape}")
    if p.shape != (t.size, 3):
        raise ValueError(f"positions_m: expected shape ({t.size}, 3), got {p.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise ValueError("t_s, positions_m: expected finite numbers")
    if not in_local_frame(p):
        raise ValueError(f"positions_m: expected {LOCAL_FRAME} (subtract an origin first: "
                         f"geodetic_to_local)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t_s: expected strictly increasing times (sort the reports and drop "
                         "duplicates first)")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = ["t_s,x_m,y_m,z_m"]
    # times as the shortest text that reads back to the same float (with 6 significant
    # digits, 1e5 s and more were rounded to whole seconds and close reports merged)
    lines += [f"{float(ti)!r},{x:.4f},{y:.4f},{z:.4f}" for ti, (x, y, z) in zip(t, p, strict=True)]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def _column(name: str, value: ArrayLike | None, n: int) -> NDArray[np.float64]:
    if value is None:
        return np.zeros(n)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {n} finite numbers (one per change time)")
    return arr


def manoeuvres_from_controls(t_s: ArrayLike, end_s: float, *,
                             turn_rate_deg_s: ArrayLike | None = None,
                             accel_mps2: ArrayLike | None = None,
                             vertical_rate_mps: ArrayLike | None = None,
                             initial_vertical_rate_mps: float = 0.0,
                             decimals: int = 6) -> list[dict[str, Any]]:
    """``manoeuvres`` segments from a piecewise-constant control history.

    Encounter models sample, for each aircraft, the times at which its controls change and
    their new values; control ``k`` holds on ``[t_s[k], t_s[k + 1])`` (the last one until
    ``end_s``). In the file format a segment's ``turn_rate_deg_s`` and ``accel_mps2`` add to
    the intruder's heading and speed rates, and ``climb_mps`` adds to its *initial* vertical
    speed, so an absolute vertical rate ``v`` becomes ``climb_mps = v - initial``.

    Parameters
    ----------
    t_s : array_like, shape (K,)
        Change times, s, strictly increasing, the first at least 0.
    end_s : float
        End of the last segment, s (the scenario's ``duration_s``).
    turn_rate_deg_s : array_like, shape (K,), optional
        Turn rate from each change time, deg/s, + counter-clockwise (towards +y).
    accel_mps2 : array_like, shape (K,), optional
        Horizontal acceleration, m/s^2.
    vertical_rate_mps : array_like, shape (K,), optional
        Absolute vertical speed, m/s.
    initial_vertical_rate_mps : float, optional
        The obstacle's vertical speed at t = 0 (``velocity_mps[2]``), m/s.
    decimals : int, optional
        Rounding of the written numbers.

    Returns
    -------
    list of dict
        One ``{start_s, duration_s, turn_rate_deg_s?, accel_mps2?, climb_mps?}`` per control
        interval that changes anything (zero entries are left out).
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0) \
            or t[0] < 0.0:
        raise ValueError("t_s: expected strictly increasing finite times from 0 s on")
    if not (math.isfinite(end_s) and end_s > t[-1]):
        raise ValueError(f"end_s: expected a time after the last change ({t[-1]:g} s), "
                         f"got {end_s!r}")
    n = t.size
    turn = _column("turn_rate_deg_s", turn_rate_deg_s, n)
    accel = _column("accel_mps2", accel_mps2, n)
    climb = _column("vertical_rate_mps", vertical_rate_mps, n) - float(initial_vertical_rate_mps) \
        if vertical_rate_mps is not None else np.zeros(n)
    ends = np.append(t[1:], end_s)
    out: list[dict[str, Any]] = []
    for k in range(n):
        seg: dict[str, Any] = {"start_s": round(float(t[k]), decimals),
                               "duration_s": round(float(ends[k] - t[k]), decimals)}
        for key, values in (("turn_rate_deg_s", turn), ("accel_mps2", accel),
                            ("climb_mps", climb)):
            value = round(float(values[k]), decimals)
            if value != 0.0:
                seg[key] = value
        if len(seg) > 2:
            out.append(seg)
    return out
