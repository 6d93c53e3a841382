"""Tracks from surveillance reports: an interacting-multiple-model filter.

Each target's track runs a bank of linear Kalman filters on the state ``[x, y, z, vx, vy, vz]``,
one per horizontal turn rate of ``TrackerSettings.turn_rates_deg_s``: 0 is the
constant-velocity model, a non-zero rate ``w`` a coordinated turn at that known rate, whose
transition over ``dt`` is linear (the velocity rotates by ``w dt``, the position follows the
arc). The default bank (0, +-3, +-6 deg/s) covers straight flight, standard-rate turns and
steep turns; the mode probabilities say which fits the reports, and the turn-rate estimate
handed to the prediction is their mean ``sum_i mu_i w_i``. Every model has continuous
white-noise acceleration of spectral density ``accel_psd_m2ps3``; the reports measure position
and velocity with their sigmas. A report is applied at its measurement time (reports of one
stream arrive in that order); the estimate handed to the planner is the mixture's prediction
to the replan time, its covariance including the spread between the models. A bank of one
model, ``turn_rates_deg_s=(0,)``, is the plain constant-velocity Kalman filter (the baseline the
project started with). A track that has had no report for ``coast_s`` is dropped.

The filter is the textbook IMM (Blom and Bar-Shalom 1988; the order of filterpy's
``IMMEstimator``: mix, predict each model, update each model, re-weight), with the Joseph-form
covariance update, written here over the whole bank at once: the models are stacked
(``(M, 6)`` states, ``(M, 6, 6)`` covariances) so that one report costs a few batched NumPy
operations. filterpy's ``IMMEstimator`` over its ``KalmanFilter`` objects, which this module
used before and the tests compare it with to 1e-9, loops over the models and the mixing in
Python: about 0.8 ms a report with five models, a fifth of a run with surveillance, against
under 0.1 ms here. The mode weights are re-normalised in the log domain, so a report far from
every model (all likelihoods below the smallest float) keeps the prior weights instead of
dividing zero by zero.

Why a fixed-rate bank and not a coordinated-turn model with the rate in the state (an
extended or unscented filter): every model stays linear and exactly the textbook Kalman
filter, and a rate between two of the bank's is represented by the mixture. Stone Soup is the
richer framework (data association, many trackers), but its object model costs far more per
update than this loop can spend.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import real_number
from .surveillance import Report, SurveillanceSettings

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


@functools.lru_cache(maxsize=256)
def _transitions(dt_s: float, rates_rps: tuple[float, ...]) -> NDArray[np.float64]:
    """:func:`transition` for every rate of a bank, shape (M, 6, 6), read-only (cached:
    report intervals repeat)."""
    f = np.stack([transition(dt_s, w) for w in rates_rps])
    f.flags.writeable = False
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
        self._rates_key = tuple(self._rates.tolist())
        m = self._rates.size
        sig = np.maximum(surveillance.sigmas, _MIN_SIGMA)
        self._r = np.diag(sig**2)
        stay = self.settings.stay_probability
        # Markov matrix: markov[i, j] = P(model j at the next report | model i now)
        self._markov = np.ones((1, 1))
        if m > 1:
            self._markov = np.full((m, m), (1.0 - stay) / (m - 1))
            np.fill_diagonal(self._markov, stay)
        self._x = np.empty((0, 6))          # (M, 6) the models' states
        self._p = np.empty((0, 6, 6))       # (M, 6, 6) their covariances
        self._mu = np.full(m, 1.0 / m)      # mode probabilities
        self.last_s = -math.inf

    @property
    def started(self) -> bool:
        """True once a report has been applied."""
        return bool(self._x.shape[0])

    def _f(self, dt: float) -> NDArray[np.float64]:
        """The bank's transitions over ``dt``."""
        return _transitions(float(dt), self._rates_key)

    def update(self, report: Report) -> None:
        """Apply one report at its measurement time: mix and predict the bank to it (when it
        is later than the last), update every model with it and re-weight the models."""
        z = np.concatenate([report.position_m, report.velocity_mps])
        m = self._rates.size
        if not self.started:
            self._x = np.tile(z, (m, 1))
            self._p = np.tile(self._r, (m, 1, 1))
            self.last_s = report.measured_s
            return
        dt = report.measured_s - self.last_s
        prior = self._mu @ self._markov                      # P(model j at this report)
        if dt > 0.0:
            # mixing: omega[i, j] = P(model i before | model j now)
            omega = self._markov * self._mu[:, None] / prior[None, :]
            x0 = omega.T @ self._x                           # (M, 6) mixed starts
            d = self._x[:, None, :] - x0[None, :, :]         # (i, j, 6)
            p0 = (np.einsum("ij,iab->jab", omega, self._p)
                  + np.einsum("ij,ija,ijb->jab", omega, d, d))
            f = self._f(dt)
            self._x = np.einsum("jab,jb->ja", f, x0)
            self._p = f @ p0 @ f.transpose(0, 2, 1) + self._q(dt)
        # Kalman update of every model (H = I), Joseph form
        y = z[None, :] - self._x
        s = self._p + self._r
        s_inv = np.linalg.inv(s)
        k = self._p @ s_inv
        self._x = self._x + np.einsum("jab,jb->ja", k, y)
        i_k = np.eye(6) - k
        self._p = i_k @ self._p @ i_k.transpose(0, 2, 1) + k @ self._r @ k.transpose(0, 2, 1)
        sign, logdet = np.linalg.slogdet(s)
        log_lik = np.where(sign > 0, -0.5 * (np.einsum("ja,jab,jb->j", y, s_inv, y) + logdet
                                             + 6 * _LOG_2PI), -np.inf)
        with np.errstate(divide="ignore"):
            w = np.log(prior) + log_lik
        top = w.max()
        if np.isfinite(top):
            mu = np.exp(w - top)
            self._mu = mu / mu.sum()
        else:  # no model explains the report: keep the prior weights
            self._mu = prior / prior.sum()
        self.last_s = max(self.last_s, report.measured_s)

    def _q(self, dt: float) -> NDArray[np.float64]:
        return white_noise_q(dt, self.settings.accel_psd_m2ps3)

    def alive(self, t_s: float) -> bool:
        """Whether :meth:`estimate` gives an estimate at ``t_s`` (started, not coasted out)."""
        return self.started and t_s - self.last_s <= self.settings.coast_s

    def estimate(self, t_s: float) -> TrackEstimate | None:
        """The mixture's prediction to ``t_s`` (the filter is not changed); None without a
        track. Each model predicts with its own transition; the mixture's covariance adds the
        spread of the models' predictions."""
        if not self.alive(t_s):
            return None
        dt = max(t_s - self.last_s, 0.0)
        mu = self._mu
        if dt > 0.0:
            f = self._f(dt)
            xs = np.einsum("jab,jb->ja", f, self._x)
            ps = f @ self._p @ f.transpose(0, 2, 1) + self._q(dt)
        else:
            xs, ps = self._x, self._p
        x = mu @ xs
        d = xs - x
        p = np.einsum("j,jab->ab", mu, ps) + np.einsum("j,ja,jb->ab", mu, d, d)
        return TrackEstimate(float(t_s), x[:3].copy(), x[3:].copy(), p,
                             float(mu @ self._rates), mu.copy())
