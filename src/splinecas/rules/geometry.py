"""Pairwise encounter geometry shared by the rules: bearings, closest approach, time to loss.

Conventions (those of the whole package): earth axes x, y horizontal, z up, SI units; headings
``chi`` are measured from +x towards +y (counter-clockwise seen from above), so a positive
bearing is to the **left** and a positive horizontal cross product ``a_x b_y - a_y b_x`` means
``b`` lies to the left of ``a``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ClosestApproach", "closest_approach", "cross_z", "time_to_loss_s", "vector3",
           "wrap_angle"]


def vector3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """``value`` as a finite float array of shape (3,), else a ValueError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {value!r}")
    return arr


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi], rad."""
    return math.atan2(math.sin(angle), math.cos(angle))


def cross_z(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64] | float:
    """Vertical component of ``a x b`` over the last axis (only x, y are used), same units."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class ClosestApproach(NamedTuple):
    """Closest approach of two straight-line motions.

    Attributes
    ----------
    t_s : float
        Time from now to the closest approach, s (0 when the pair is already separating).
    distance_m : float
        Distance at that time, m.
    relative_position_m : ndarray, shape (3,)
        Ownship minus intruder at that time, m.
    """

    t_s: float
    distance_m: float
    relative_position_m: NDArray[np.float64]


def closest_approach(relative_position_m: ArrayLike,
                     relative_velocity_mps: ArrayLike) -> ClosestApproach:
    """Closest approach, from now on, of a pair flying straight at constant velocity.

    Parameters
    ----------
    relative_position_m : array_like, shape (3,)
        Ownship position minus intruder position now, m.
    relative_velocity_mps : array_like, shape (3,)
        Ownship velocity minus intruder velocity, m/s.

    Returns
    -------
    ClosestApproach
    """
    r = np.asarray(relative_position_m, dtype=float)
    v = np.asarray(relative_velocity_mps, dtype=float)
    vv = float(v @ v)
    t = 0.0 if vv <= 1e-18 else max(0.0, -float(r @ v) / vv)
    rc = r + v * t
    return ClosestApproach(t, float(math.sqrt(rc @ rc)), rc)


def time_to_loss_s(relative_position_m: ArrayLike, relative_velocity_mps: ArrayLike,
                   radius_m: float) -> float:
    """Time until the pair comes within ``radius_m`` flying straight: the loss of separation.

    Parameters
    ----------
    relative_position_m : array_like, shape (3,)
        Ownship minus intruder position, m.
    relative_velocity_mps : array_like, shape (3,)
        Ownship minus intruder velocity, m/s.
    radius_m : float
        Protection-zone radius, m.

    Returns
    -------
    float
        Seconds until the distance first equals ``radius_m`` (0 if already inside, ``inf``
        if straight flight never brings the pair that close).
    """
    r = np.asarray(relative_position_m, dtype=float)
    v = np.asarray(relative_velocity_mps, dtype=float)
    c = float(r @ r) - radius_m * radius_m
    if c <= 0.0:
        return 0.0
    a = float(v @ v)
    b = float(r @ v)
    if a <= 1e-18 or b >= 0.0:
        return math.inf
    disc = b * b - a * c
    if disc < 0.0:
        return math.inf
    return (-b - math.sqrt(disc)) / a
