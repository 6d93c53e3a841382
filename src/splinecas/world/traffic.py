"""Traffic: other aircraft that fly their own splinecas planner and reference.

Each traffic aircraft is flown by the closed loop of :func:`splinecas.simulation.simulate` in
lock-step with the ownship: same output step, its own :class:`~splinecas.planner.Planner`,
its own reference and its own replans, seeing every other aircraft (ownship included) and the
moving obstacles through the scenario's surveillance (or exactly, without one), and the static
obstacles exactly. :func:`pair_radius_m` gives the zone each pair keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import id_problem
from ..aircraft import AircraftParams
from ..reference import Reference

__all__ = ["TrafficAircraft", "pair_radius_m"]


@dataclass(frozen=True)
class TrafficAircraft:
    """One equipped traffic aircraft of a scenario's ``traffic`` section.

    Parameters
    ----------
    id : str
        Identifier (unique among obstacles and traffic).
    aircraft : AircraftParams
        Its aircraft.
    position_m : tuple of 3 floats
        Position at t = 0 s, m.
    speed_mps : float
        Airspeed at t = 0 s, m/s.
    heading_rad : float
        Heading at t = 0 s, rad.
    flight_path_rad : float
        Flight-path angle at t = 0 s, rad.
    reference : Reference
        The global trajectory it flies.
    radius_m : float
        The zone it keeps from every other aircraft, and every other aircraft from it, m.
    """

    id: str
    aircraft: AircraftParams
    position_m: tuple[float, float, float]
    speed_mps: float
    heading_rad: float
    flight_path_rad: float
    reference: Reference
    radius_m: float

    def __post_init__(self) -> None:
        if problem := id_problem(self.id):
            raise ValueError(f"id: expected {problem}")
        p = np.asarray(self.position_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"position_m: expected 3 finite numbers, got {self.position_m!r}")
        object.__setattr__(self, "position_m", tuple(float(x) for x in p))
        for name in ("speed_mps", "radius_m"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a number greater than 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not abs(float(self.flight_path_rad)) < 0.5 * math.pi:
            raise ValueError(f"flight_path_rad: expected an angle inside (-pi/2, pi/2), got "
                             f"{self.flight_path_rad!r}")

    def state(self) -> NDArray[np.float64]:
        """The state ``[x, y, z, gamma, chi, V]`` at t = 0 s (m, rad, m/s), shape (6,)."""
        return np.array([*self.position_m, self.flight_path_rad, self.heading_rad,
                         self.speed_mps], dtype=float)


def pair_radius_m(radius_i_m: float | None, radius_j_m: float | None) -> float:
    """The zone kept between two aircraft, m.

    Parameters
    ----------
    radius_i_m, radius_j_m : float or None
        The two aircraft's ``radius_m``, m; ``None`` stands for the ownship (which has no
        ``radius_m`` of its own).

    Returns
    -------
    float
        The ownship and a traffic aircraft keep that aircraft's ``radius_m``; two traffic
        aircraft keep the larger of their two radii.
    """
    radii = [r for r in (radius_i_m, radius_j_m) if r is not None]
    if not radii:
        raise ValueError("radius_i_m, radius_j_m: expected at least one traffic radius")
    return float(max(radii))
