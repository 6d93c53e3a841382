"""Surveillance: what an aircraft is told of the moving obstacles and the other aircraft.

Reports are due every ``update_s`` (arrival times ``0, update_s, 2 update_s, ...``). The report
due at ``t_a`` describes the true state at ``t_m = t_a - latency_s`` (it is ``latency_s`` old
when it arrives) with independent Gaussian errors: ``position_sigma_m`` on each horizontal
axis, ``altitude_sigma_m`` on the altitude and ``velocity_sigma_mps`` on each velocity axis. It
is lost with probability ``dropout_probability``, and absent when the target is farther than
``range_m`` from the observer at ``t_m`` or has not appeared yet (``t_m < appears_s``).

Each (observer, target) pair is one :class:`Surveillance` stream with its own
``numpy.random.Generator``; every due report draws its dropout and its six errors whether or
not it is delivered, so the errors a target's reports carry do not depend on where the
observer flies. Static obstacles are not reported: they are known exactly from ``appears_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["Report", "ReportLog", "Surveillance", "SurveillanceSettings"]

StateAt = Callable[[float], tuple[NDArray[np.float64], NDArray[np.float64]]]
"""A function of time, s, giving a true (position_m (3,), velocity_mps (3,))."""


@dataclass(frozen=True)
class SurveillanceSettings:
    """A scenario's ``surveillance`` section (defaults: a perfect 1 s feed).

    Parameters
    ----------
    update_s : float, optional
        Time between reports, s (positive; default 1).
    position_sigma_m : float, optional
        1-sigma error per horizontal axis, m (default 0).
    altitude_sigma_m : float, optional
        1-sigma error of the altitude, m (default 0).
    velocity_sigma_mps : float, optional
        1-sigma error per velocity axis, m/s (default 0).
    latency_s : float, optional
        Age of a report when it arrives, s (default 0).
    range_m : float, optional
        Targets farther away are not reported, m (default: unlimited).
    dropout_probability : float, optional
        Probability that a report is lost, in [0, 1) (default 0).
    seed : int, optional
        Seed of the errors and dropouts (default 0).
    """

    update_s: float = 1.0
    position_sigma_m: float = 0.0
    altitude_sigma_m: float = 0.0
    velocity_sigma_mps: float = 0.0
    latency_s: float = 0.0
    range_m: float = math.inf
    dropout_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("update_s", "position_sigma_m", "altitude_sigma_m", "velocity_sigma_mps",
                     "latency_s", "range_m", "dropout_probability"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or math.isnan(value) or (math.isinf(value) and name != "range_m"):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.update_s > 0.0:
            raise ValueError(f"update_s: expected a number greater than 0, got {self.update_s!r}")
        if not self.range_m > 0.0:
            raise ValueError(f"range_m: expected a number greater than 0, got {self.range_m!r}")
        for name in ("position_sigma_m", "altitude_sigma_m", "velocity_sigma_mps", "latency_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.dropout_probability < 1.0:
            raise ValueError(f"dropout_probability: expected a number in [0, 1), got "
                             f"{self.dropout_probability!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed!r}")

    @property
    def sigmas(self) -> NDArray[np.float64]:
        """The six 1-sigma errors ``(x, y, z, vx, vy, vz)``, m and m/s."""
        p, a, v = self.position_sigma_m, self.altitude_sigma_m, self.velocity_sigma_mps
        return np.array([p, p, a, v, v, v])


@dataclass(frozen=True)
class Report:
    """One delivered surveillance report.

    Parameters
    ----------
    arrival_s : float
        When it reached the observer, s.
    measured_s : float
        The time of the state it describes, s (``arrival_s - latency_s``).
    position_m : ndarray, shape (3,)
        Reported position, m.
    velocity_mps : ndarray, shape (3,)
        Reported velocity, m/s.
    """

    arrival_s: float
    measured_s: float
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]


@dataclass
class ReportLog:
    """The reports one observer received of one target, in arrival order (for figures).

    Parameters
    ----------
    arrival_s : list of float, optional
        Arrival times, s.
    measured_s : list of float, optional
        Times of the states reported, s.
    position_m : list of ndarray, optional
        Reported positions (3,), m.
    velocity_mps : list of ndarray, optional
        Reported velocities (3,), m/s.
    """

    arrival_s: list[float] = field(default_factory=list)
    measured_s: list[float] = field(default_factory=list)
    position_m: list[NDArray[np.float64]] = field(default_factory=list)
    velocity_mps: list[NDArray[np.float64]] = field(default_factory=list)

    def add(self, report: Report) -> None:
        """Append a report."""
        self.arrival_s.append(report.arrival_s)
        self.measured_s.append(report.measured_s)
        self.position_m.append(report.position_m)
        self.velocity_mps.append(report.velocity_mps)

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """``arrival_s`` (R,), ``measured_s`` (R,), ``position_m`` (R, 3), ``velocity_mps``."""
        n = len(self.arrival_s)
        return {"arrival_s": np.array(self.arrival_s, dtype=float),
                "measured_s": np.array(self.measured_s, dtype=float),
                "position_m": np.array(self.position_m, dtype=float).reshape(n, 3),
                "velocity_mps": np.array(self.velocity_mps, dtype=float).reshape(n, 3)}


class Surveillance:
    """One observer's report stream of one target (module notes).

    Parameters
    ----------
    settings : SurveillanceSettings
        Rate, latency, errors, dropouts, range.
    rng : numpy.random.Generator
        The stream's random source (the only one used).
    appears_s : float, optional
        The target is not reported before this time, s.
    """

    def __init__(self, settings: SurveillanceSettings, rng: np.random.Generator,
                 appears_s: float = -math.inf) -> None:
        self.settings = settings
        self.rng = rng
        self.appears_s = float(appears_s)
        self._next = 0                 # index of the next due report
        self._sigmas = settings.sigmas

    def due_after(self, t_s: float) -> float:
        """Arrival time of the next report due after those already drawn, s."""
        return self._next * self.settings.update_s

    def reports(self, until_s: float, target: StateAt, observer: StateAt) -> list[Report]:
        """Draw every report due up to ``until_s`` (inclusive) not drawn before.

        Parameters
        ----------
        until_s : float
            Current time, s.
        target : callable
            The target's true ``(position_m, velocity_mps)`` at a time.
        observer : callable
            The observer's true ``(position_m, velocity_mps)`` at a time (for the range).

        Returns
        -------
        list of Report
            The delivered ones, in time order.
        """
        s = self.settings
        out = []
        while self._next * s.update_s <= until_s + 1e-9:
            arrival = self._next * s.update_s
            self._next += 1
            lost = self.rng.random() < s.dropout_probability
            error = self.rng.standard_normal(6) * self._sigmas
            measured = arrival - s.latency_s
            if lost or measured < self.appears_s - 1e-9:
                continue
            p, v = target(measured)
            if math.isfinite(s.range_m):
                q, _ = observer(measured)
                if float(np.linalg.norm(np.asarray(p) - q)) > s.range_m:
                    continue
            out.append(Report(arrival, measured, np.asarray(p, dtype=float) + error[:3],
                              np.asarray(v, dtype=float) + error[3:]))
        return out
