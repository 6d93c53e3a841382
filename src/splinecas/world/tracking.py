"""Tracks from surveillance reports: an interacting-multiple-model filter (filterpy).

One :class:`filterpy.kalman.IMMEstimator` per target runs a bank of linear Kalman filters
(:class:`filterpy.kalman.KalmanFilter`) on the state ``[x, y, z, vx, vy, vz]``, one per
horizontal turn rate of ``TrackerSettings.turn_rates_deg_s``: 0 is the constant-velocity
model, a non-zero rate ``w`` a coordinated turn at that known rate, whose transition over
``dt`` is linear (the velocity rotates by ``w dt``, the position follows the arc). The
default bank (0, +-3, +-6 deg/s) covers straight flight, standard-rate turns and steep turns;
the filter's mode probabilities say which fits the reports, and the turn-rate estimate handed
to the prediction is their mean ``sum_i mu_i w_i``. Every model has continuous white-noise
acceleration of spectral density ``accel_psd_m2ps3`` (``filterpy.common.
Q_continuous_white_noise``); the reports measure position and velocity with their sigmas. A
report is applied at its measurement time (reports of one stream arrive in that order); the
estimate handed to the planner is the mixture's prediction to the replan time, its covariance
including the spread between the models. A bank of one model, ``turn_rates_deg_s=(0,)``, is
the plain constant-velocity Kalman filter (the baseline the project started with). A track that
has had no report for ``coast_s`` is dropped.

Why a fixed-rate bank and not a coordinated-turn model with the rate in the state (an
extended or unscented filter): every model stays linear and exactly the textbook Kalman
filter, so filterpy's tested filters and IMM run unchanged, and a rate between two of the
bank's is represented by the mixture. Why filterpy: a small, dependency-light (NumPy, SciPy)
and widely used implementation; Stone Soup is the richer framework (data association, many
trackers) but its object model costs far more per update than this loop can spend.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .._checks import real_number
from .surveillance import Report, SurveillanceSettings

if TYPE_CHECKING:  # filterpy is imported when the first track starts (it takes ~0.5 s)
    from filterpy.kalman import IMMEstimator, KalmanFilter

_LOG_2PI = math.log(2.0 * math.pi)

__all__ = ["TrackEstimate", "Tracker", "TrackerSettings"]

_MIN_SIGMA = 1e-3      # floor of the measurement sigmas (m, m/s): keeps S invertible


@dataclass(frozen=True)
class TrackerSettings:
    """How a track is estimated from reports.

    Parameters
    ----------
    turn_rates_deg_s : tuple of float
        The bank's horizontal turn rates, deg/s (counter-clockwise positive); ``(0,)`` is the
        constant-velocity Kalman filter.
    stay_probability : float
        Probability that the target keeps its model from one report to the next (the diagonal
        of the IMM's Markov matrix; the rest is shared equally by the other models).
    accel_psd_m2ps3 : float
        Spectral density of every model's white-noise acceleration, m^2/s^3.
    coast_s : float
        Drop the track after this long without a report, s.
    """

    turn_rates_deg_s: tuple[float, ...] = (0.0, 3.0, -3.0, 6.0, -6.0)
    stay_probability: float = 0.95
    accel_psd_m2ps3: float = 1.0
    coast_s: float = 20.0

    def __post_init__(self) -> None:
        rates = self.turn_rates_deg_s
        if (not isinstance(rates, tuple) or not rates
                or any(isinstance(r, bool) or not isinstance(r, (int, float))
                       or not math.isfinite(r) for r in rates)):
            raise ValueError(f"turn_rates_deg_s: expected a non-empty tuple of finite numbers, "
                             f"got {rates!r}")
        if not 0.0 < self.stay_probability <= 1.0:
            raise ValueError(f"stay_probability: expected a number in (0, 1], "
                             f"got {self.stay_probability!r}")
        real_number("accel_psd_m2ps3", self.accel_psd_m2ps3, positive=True)
        real_number("coast_s", self.coast_s, positive=True)

    @classmethod
    def constant_velocity(cls, **overrides: float) -> TrackerSettings:
        """The plain constant-velocity Kalman filter (a bank of one model)."""
        return cls(turn_rates_deg_s=(0.0,), **overrides)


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
        Estimate covariance (m^2, m^2/s, m^2/s^2), the models' spread included.
    turn_rate_rps : float, optional
        Estimated horizontal turn rate, rad/s (counter-clockwise positive; default 0).
    mode_probabilities : ndarray, optional
        The bank's mode probabilities, in the order of ``TrackerSettings.turn_rates_deg_s``.
    """

    t_s: float
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    covariance: NDArray[np.float64]
    turn_rate_rps: float = 0.0
    mode_probabilities: NDArray[np.float64] | None = None

    @property
    def position_sigma_m(self) -> float:
        """Square root of the largest eigenvalue of the position covariance, m."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.covariance[:3, :3]).max(), 0.0)))

    @property
    def velocity_sigma_mps(self) -> float:
        """Square root of the largest eigenvalue of the velocity covariance, m/s."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.covariance[3:, 3:]).max(), 0.0)))


def white_noise_q(dt_s: float, psd_m2ps3: float) -> NDArray[np.float64]:
    """Process noise of continuous white-noise acceleration on ``[x, y, z, vx, vy, vz]``.

    The textbook closed form (``filterpy.common.Q_continuous_white_noise`` with
    ``block_size=3, order_by_dim=False``, which the tests compare it with), written out because
    that function builds it through a block diagonal and a reorder on every call, a tenth of a
    millisecond each, several times per report and bank model.

    Parameters
    ----------
    dt_s : float
        Time step, s.
    psd_m2ps3 : float
        Spectral density of the acceleration, m^2/s^3.

    Returns
    -------
    ndarray, shape (6, 6)
    """
    q = np.empty((6, 6))
    eye = np.eye(3)
    q[:3, :3] = (psd_m2ps3 * dt_s**3 / 3.0) * eye
    q[:3, 3:] = q[3:, :3] = (psd_m2ps3 * dt_s**2 / 2.0) * eye
    q[3:, 3:] = (psd_m2ps3 * dt_s) * eye
    return q


@functools.cache
def _filter_class() -> type:
    """filterpy's Kalman filter, its measurement likelihood from the update's own ``S^-1``.

    filterpy evaluates the likelihood the IMM reads with ``scipy.stats.multivariate_normal``
    (about 1.4 ms a call: it re-factors ``S`` and checks its arguments); the same Gaussian
    log-density from ``S^-1`` and ``det S`` costs microseconds. Made once, when the first
    track starts (filterpy is imported then).
    """
    from filterpy.kalman import KalmanFilter

    class _KalmanFilter(KalmanFilter):
        @property
        def log_likelihood(self) -> float:
            if self._log_likelihood is None:
                y = np.asarray(self.y, dtype=float).reshape(-1)
                sign, logdet = np.linalg.slogdet(self.S)
                self._log_likelihood = (-0.5 * (float(y @ self.SI @ y) + logdet
                                                + y.size * _LOG_2PI)
                                        if sign > 0 else -math.inf)
            return self._log_likelihood

    return _KalmanFilter


def _filter(dim: int) -> KalmanFilter:
    """A filter of :func:`_filter_class` with state and measurement of ``dim``."""
    return _filter_class()(dim_x=dim, dim_z=dim)


def transition(dt_s: float, turn_rate_rps: float = 0.0) -> NDArray[np.float64]:
    """The linear transition over ``dt_s`` of a target turning at a known horizontal rate.

    Parameters
    ----------
    dt_s : float
        Time step, s.
    turn_rate_rps : float, optional
        Horizontal turn rate, rad/s (0: constant velocity).

    Returns
    -------
    ndarray, shape (6, 6)
        ``F`` with ``[x, y, z, vx, vy, vz](t + dt) = F [x, y, z, vx, vy, vz](t)``.
    """
    f = np.eye(6)
    f[2, 5] = dt_s
    w = turn_rate_rps
    if w == 0.0:
        f[0, 3] = f[1, 4] = dt_s
        return f
    s, c = math.sin(w * dt_s), math.cos(w * dt_s)
    one_minus_c = 2.0 * math.sin(0.5 * w * dt_s) ** 2
    f[0, 3], f[0, 4] = s / w, -one_minus_c / w
    f[1, 3], f[1, 4] = one_minus_c / w, s / w
    f[3, 3], f[3, 4] = c, -s
    f[4, 3], f[4, 4] = s, c
    return f


class Tracker:
    """An interacting-multiple-model track of one target (module notes).

    Parameters
    ----------
    surveillance : SurveillanceSettings
        The reports' sigmas (the measurement noise).
    settings : TrackerSettings, optional
        The model bank and its noise (default: constant velocity and turns at +-3, +-6 deg/s).
    """

    def __init__(self, surveillance: SurveillanceSettings,
                 settings: TrackerSettings | None = None) -> None:
        self.settings = settings or TrackerSettings()
        self._rates = np.radians(np.asarray(self.settings.turn_rates_deg_s, dtype=float))
        sig = np.maximum(surveillance.sigmas, _MIN_SIGMA)
        self._r = np.diag(sig**2)
        self._filters: list[KalmanFilter] = []
        self._imm: IMMEstimator | None = None  # filterpy's IMM needs two models or more
        self.last_s = -math.inf

    @property
    def started(self) -> bool:
        """True once a report has been applied."""
        return bool(self._filters)

    @property
    def _mu(self) -> NDArray[np.float64]:
        return np.ones(1) if self._imm is None else np.asarray(self._imm.mu, dtype=float)

    def _start(self, z: NDArray[np.float64]) -> None:
        from filterpy.kalman import IMMEstimator

        filters = []
        for _ in self._rates:
            kf = _filter(6)
            kf.x = z.copy()
            kf.P = self._r.copy()
            kf.H = np.eye(6)
            kf.R = self._r.copy()
            filters.append(kf)
        self._filters = filters
        m = len(filters)
        if m > 1:
            stay = self.settings.stay_probability
            markov = np.full((m, m), (1.0 - stay) / (m - 1))
            np.fill_diagonal(markov, stay)
            self._imm = IMMEstimator(filters, np.full(m, 1.0 / m), markov)

    def update(self, report: Report) -> None:
        """Apply one report at its measurement time."""
        z = np.concatenate([report.position_m, report.velocity_mps])
        if not self._filters:
            self._start(z)
            self.last_s = report.measured_s
            return
        dt = report.measured_s - self.last_s
        estimator = self._imm if self._imm is not None else self._filters[0]
        if dt > 0.0:
            q = self._q(dt)
            for kf, w in zip(self._filters, self._rates, strict=True):
                kf.F = transition(dt, float(w))
                kf.Q = q
            estimator.predict()
        estimator.update(z)
        self.last_s = max(self.last_s, report.measured_s)

    def _q(self, dt: float) -> NDArray[np.float64]:
        return white_noise_q(dt, self.settings.accel_psd_m2ps3)

    def alive(self, t_s: float) -> bool:
        """Whether :meth:`estimate` gives an estimate at ``t_s`` (started, not coasted out)."""
        return bool(self._filters) and t_s - self.last_s <= self.settings.coast_s

    def estimate(self, t_s: float) -> TrackEstimate | None:
        """The mixture's prediction to ``t_s`` (the filter is not changed); None without a
        track. Each model predicts with its own transition; the mixture's covariance adds the
        spread of the models' predictions."""
        if not self.alive(t_s):
            return None
        dt = max(t_s - self.last_s, 0.0)
        q = self._q(dt) if dt > 0 else 0.0
        mu = self._mu
        xs, ps = [], []
        for kf, w in zip(self._filters, self._rates, strict=True):
            f = transition(dt, float(w))
            xs.append(f @ np.asarray(kf.x, dtype=float).reshape(6))
            ps.append(f @ kf.P @ f.T + q)
        x = np.einsum("i,ij->j", mu, np.array(xs))
        p = np.zeros((6, 6))
        for m_i, x_i, p_i in zip(mu, xs, ps, strict=True):
            d = x_i - x
            p += m_i * (p_i + np.outer(d, d))
        return TrackEstimate(float(t_s), x[:3].copy(), x[3:].copy(), p,
                             float(mu @ self._rates), mu.copy())
