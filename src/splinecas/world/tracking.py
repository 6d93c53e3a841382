"""Tracks from surveillance reports: a constant-velocity Kalman filter (filterpy).

The baseline estimator: one :class:`filterpy.kalman.KalmanFilter` per target with
the state ``[x, y, z, vx, vy, vz]``, a constant-velocity transition and continuous white-noise
acceleration of spectral density ``accel_psd_m2ps3`` (``filterpy.common.
Q_continuous_white_noise``), measuring position and velocity with the report's sigmas. A report
is applied at its measurement time (reports of one stream arrive in that order); the estimate
handed to the planner is the filter's prediction to the replan time. The filter is
initialised from the first report (covariance: the report's). A track that has had no report
for ``coast_s`` is dropped.

Why filterpy: a small, dependency-light (NumPy, SciPy) and widely used implementation of the
textbook filter; Stone Soup is the richer framework (data association, many trackers) but its
object model costs far more per update than this loop can spend and pulls in many packages.
The next issue (a better estimator) can replace :class:`Tracker` behind the same two calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from .surveillance import Report, SurveillanceSettings

__all__ = ["TrackEstimate", "Tracker"]

_MIN_SIGMA = 1e-3      # floor of the measurement sigmas (m, m/s): keeps S invertible


@dataclass(frozen=True)
class TrackEstimate:
    """A track's estimate at one time.

    Parameters
    ----------
    t_s : float
        Time of the estimate, s.
    position_m : ndarray, shape (3,)
        Estimated position, m.
    velocity_mps : ndarray, shape (3,)
        Estimated velocity, m/s.
    covariance : ndarray, shape (6, 6)
        Estimate covariance (m^2, m^2/s, m^2/s^2).
    """

    t_s: float
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    covariance: NDArray[np.float64]

    @property
    def position_sigma_m(self) -> float:
        """Square root of the largest eigenvalue of the position covariance, m."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.covariance[:3, :3]).max(), 0.0)))


def _transition(dt: float) -> NDArray[np.float64]:
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)
    return f


class Tracker:
    """A constant-velocity Kalman track of one target (module notes).

    Parameters
    ----------
    settings : SurveillanceSettings
        The reports' sigmas (the measurement noise).
    accel_psd_m2ps3 : float, optional
        Spectral density of the white-noise acceleration, m^2/s^3 (default 1).
    coast_s : float, optional
        Drop the track after this long without a report, s (default 20).
    """

    def __init__(self, settings: SurveillanceSettings, accel_psd_m2ps3: float = 1.0,
                 coast_s: float = 20.0) -> None:
        self.accel_psd = float(accel_psd_m2ps3)
        self.coast_s = float(coast_s)
        sig = np.maximum(settings.sigmas, _MIN_SIGMA)
        self._r = np.diag(sig**2)
        self._kf: KalmanFilter | None = None
        self.last_s = -math.inf

    @property
    def started(self) -> bool:
        """True once a report has been applied."""
        return self._kf is not None

    def update(self, report: Report) -> None:
        """Apply one report at its measurement time."""
        z = np.concatenate([report.position_m, report.velocity_mps])
        if self._kf is None:
            kf = KalmanFilter(dim_x=6, dim_z=6)
            kf.x = z.copy()
            kf.P = self._r.copy()
            kf.H = np.eye(6)
            kf.R = self._r.copy()
            self._kf = kf
            self.last_s = report.measured_s
            return
        dt = report.measured_s - self.last_s
        if dt > 0.0:
            self._kf.predict(F=_transition(dt), Q=self._q(dt))
        self._kf.update(z)
        self.last_s = max(self.last_s, report.measured_s)

    def _q(self, dt: float) -> NDArray[np.float64]:
        return Q_continuous_white_noise(dim=2, dt=dt, spectral_density=self.accel_psd,
                                        block_size=3, order_by_dim=False)

    def alive(self, t_s: float) -> bool:
        """Whether :meth:`estimate` gives an estimate at ``t_s`` (started, not coasted out)."""
        return self._kf is not None and t_s - self.last_s <= self.coast_s

    def estimate(self, t_s: float) -> TrackEstimate | None:
        """The prediction to ``t_s`` (the filter itself is not changed); None without a track."""
        if not self.alive(t_s):
            return None
        dt = max(t_s - self.last_s, 0.0)
        f = _transition(dt)
        x = f @ self._kf.x.reshape(6)
        p = f @ self._kf.P @ f.T + (self._q(dt) if dt > 0 else 0.0)
        return TrackEstimate(float(t_s), x[:3].copy(), x[3:].copy(), p)
