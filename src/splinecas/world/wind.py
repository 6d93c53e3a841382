"""Wind: a steady wind plus Dryden turbulence (MIL-HDBK-1797 / MIL-F-8785C).

The wind is the air mass's velocity over the ground; the flown aircraft moves at its air
velocity plus the wind. The steady part is known to the planner; the turbulence is not.

Dryden turbulence
-----------------
Gust velocities ``u`` (along the flight direction), ``v`` (lateral) and ``w`` (vertical) are
independent stationary Gaussian processes with the one-sided spectra of MIL-HDBK-1797 (``omega``
in rad/s, airspeed ``V``, ``int_0^inf Phi d omega = sigma^2``)::

    Phi_u = sigma_u^2 2 L_u / (pi V) / (1 + (L_u omega / V)^2)
    Phi_v = sigma_v^2 2 L_v / (pi V) (1 + 12 (L_v omega / V)^2) / (1 + 4 (L_v omega / V)^2)^2

and ``Phi_w`` as ``Phi_v`` with ``L_w, sigma_w``. They are the outputs of the forming filters
``H_u = sigma_u sqrt(2 L_u / (pi V)) / (1 + L_u s / V)`` and
``H_v = sigma_v sqrt(2 L_v / (pi V)) (1 + 2 sqrt(3) L_v s / V) / (1 + 2 L_v s / V)^2`` driven by
white noise of two-sided intensity ``pi``. Each filter (in controller canonical form, as
``scipy.signal.TransferFunction.to_ss`` would give it) is discretised *exactly* for a
white-noise input (the state transition ``expm(A dt)`` and the noise covariance of Van Loan's
method), so the samples have the continuous process's covariance at every lag, whatever the
step (the recursion itself is a plain loop: ``scipy.signal.dlsim`` spent 0.1 s on a 240 s
run).

Intensities and scale lengths (altitude ``h`` in ft, from the aircraft's initial altitude):
- ``h <= 1000 ft`` (low altitude): ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v =
  sigma_w / (0.177 + 0.000823 h)^0.4``, ``L_w = h / 2``, ``L_u = 2 L_v =
  h / (0.177 + 0.000823 h)^1.2`` with the wind at 20 ft ``W20`` = 15 / 30 / 45 kt for light /
  moderate / severe;
- ``h >= 2000 ft``: ``sigma_u = sigma_v = sigma_w`` from the probability-of-exceedance curves
  of MIL-F-8785C figure 7 (1e-2 light, 1e-3 moderate, 1e-5 severe), ``L_u = 2 L_v = 2 L_w =
  1750 ft``;
- in between, sigma and L are interpolated linearly in altitude.

Simplifications (documented in ``docs/world.md``): the intensities and scale lengths are
fixed at the initial altitude, ``V`` is the aircraft's initial airspeed (frozen turbulence
crossed at that speed), the gust frame turns with the flown heading, angular gust rates are
not modelled, and gusts move the aircraft (ground velocity = air velocity + wind) without
entering the air-relative rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

__all__ = ["TURBULENCE_LEVELS", "DrydenTurbulence", "WindField", "WindSettings",
           "dryden_parameters", "dryden_psd"]

FT = 0.3048
"""One foot, m."""
KNOT = 0.514444
"""One knot, m/s."""

TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
"""The turbulence levels of a scenario's ``wind.turbulence``."""

_W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
# MIL-F-8785C figure 7: sigma (ft/s) against altitude (ft) for the exceedance probabilities
# 1e-2 (light), 1e-3 (moderate) and 1e-5 (severe).
_POE_ALT_FT = np.array([500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0,
                        55000.0, 65000.0, 75000.0, 80000.0])
_POE_SIGMA_FTPS = {
    "light": np.array([6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0]),
    "moderate": np.array([8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0]),
    "severe": np.array([15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1]),
}


@dataclass(frozen=True)
class WindSettings:
    """A scenario's ``wind`` section.

    Parameters
    ----------
    velocity_mps : tuple of 3 floats
        Steady wind (the air mass's velocity over the ground), m/s.
    turbulence : {"none", "light", "moderate", "severe"}
        Dryden turbulence level.
    seed : int
        Seed of the turbulence.
    """

    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str = "none"
    seed: int = 0

    def __post_init__(self) -> None:
        v = np.asarray(self.velocity_mps, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity_mps: expected 3 finite numbers, got "
                             f"{self.velocity_mps!r}")
        object.__setattr__(self, "velocity_mps", tuple(float(x) for x in v))
        if self.turbulence not in TURBULENCE_LEVELS:
            raise ValueError(f"turbulence: expected one of {', '.join(TURBULENCE_LEVELS)}, "
                             f"got {self.turbulence!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed!r}")


def dryden_parameters(level: str, altitude_m: float) -> tuple[NDArray[np.float64],
                                                               NDArray[np.float64]]:
    """Dryden intensities and scale lengths at an altitude (module notes).

    Parameters
    ----------
    level : {"none", "light", "moderate", "severe"}
        Turbulence level.
    altitude_m : float
        Height above ground, m (clipped to at least 10 ft).

    Returns
    -------
    sigma_mps : ndarray, shape (3,)
        RMS gust velocities ``(sigma_u, sigma_v, sigma_w)``, m/s.
    scale_m : ndarray, shape (3,)
        Scale lengths ``(L_u, L_v, L_w)``, m.
    """
    if level not in TURBULENCE_LEVELS:
        raise ValueError(f"level: expected one of {', '.join(TURBULENCE_LEVELS)}, got {level!r}")
    if level == "none":
        return np.zeros(3), np.full(3, 1750.0 * FT)
    h = max(float(altitude_m) / FT, 10.0)

    def low(hh: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        sw = 0.1 * _W20_KT[level] * KNOT / FT            # ft/s
        su = sw / (0.177 + 0.000823 * hh) ** 0.4
        lu = hh / (0.177 + 0.000823 * hh) ** 1.2
        return np.array([su, su, sw]), np.array([lu, lu / 2.0, hh / 2.0])

    def high(hh: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        s = float(np.interp(hh, _POE_ALT_FT, _POE_SIGMA_FTPS[level]))
        return np.full(3, s), np.array([1750.0, 875.0, 875.0])

    if h <= 1000.0:
        sigma, scale = low(h)
    elif h >= 2000.0:
        sigma, scale = high(h)
    else:
        f = (h - 1000.0) / 1000.0
        (s0, l0), (s1, l1) = low(1000.0), high(2000.0)
        sigma, scale = (1 - f) * s0 + f * s1, (1 - f) * l0 + f * l1
    return sigma * FT, scale * FT


def dryden_psd(omega_rad_s: ArrayLike, sigma_mps: float, scale_m: float, airspeed_mps: float,
               longitudinal: bool) -> NDArray[np.float64]:
    """The one-sided Dryden spectrum ``Phi(omega)``, (m/s)^2 / (rad/s) (module notes).

    Parameters
    ----------
    omega_rad_s : array_like
        Angular frequencies, rad/s.
    sigma_mps, scale_m, airspeed_mps : float
        Intensity, m/s; scale length, m; airspeed, m/s.
    longitudinal : bool
        True for ``Phi_u`` (first order), False for ``Phi_v`` / ``Phi_w``.
    """
    x = scale_m * np.asarray(omega_rad_s, dtype=float) / airspeed_mps
    base = sigma_mps**2 * 2.0 * scale_m / (math.pi * airspeed_mps)
    if longitudinal:
        return base / (1.0 + x**2)
    return base * (1.0 + 12.0 * x**2) / (1.0 + 4.0 * x**2) ** 2


class StateSpace(NamedTuple):
    """A strictly proper continuous-time filter ``x' = A x + B w``, ``y = C x``."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]


def _forming_filter(sigma: float, scale: float, speed: float,
                    longitudinal: bool) -> StateSpace:
    """The Dryden forming filter in controller canonical form (what
    ``scipy.signal.TransferFunction(num, den).to_ss()`` gives; a test holds it to that).

    Written out because importing ``scipy.signal`` for two transfer functions cost 1-2 s of
    every turbulent run's start-up, more than the rest of the world together.
    """
    tau = scale / speed
    gain = sigma * math.sqrt(2.0 * scale / (math.pi * speed))
    if longitudinal:  # gain / (tau s + 1)
        return StateSpace(np.array([[-1.0 / tau]]), np.array([[1.0]]),
                          np.array([[gain / tau]]))
    # gain (2 sqrt(3) tau s + 1) / (4 tau^2 s^2 + 4 tau s + 1), monic denominator
    a2 = 4.0 * tau**2
    return StateSpace(np.array([[-4.0 * tau / a2, -1.0 / a2], [1.0, 0.0]]),
                      np.array([[1.0], [0.0]]),
                      np.array([[gain * 2.0 * math.sqrt(3.0) * tau / a2, gain / a2]]))


def _discretise(ss: StateSpace, dt: float, intensity: float,
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact transition and process-noise covariance for white noise (Van Loan)."""
    a = np.asarray(ss.A, dtype=float)
    b = np.asarray(ss.B, dtype=float)
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = intensity * b @ b.T
    m[n:, n:] = a.T
    e = scipy.linalg.expm(m * dt)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    return phi, 0.5 * (q + q.T)


def stationary_covariance(ss: StateSpace, intensity: float) -> NDArray[np.float64]:
    """The state covariance ``P`` of a stable filter driven by white noise (Lyapunov)."""
    a = np.asarray(ss.A, dtype=float)
    b = np.asarray(ss.B, dtype=float)
    return scipy.linalg.solve_continuous_lyapunov(a, -intensity * b @ b.T)


_WHITE_INTENSITY = math.pi     # two-sided PSD of the driving noise for one-sided Phi = |H|^2


class DrydenTurbulence:
    """Sampled Dryden gusts ``(u, v, w)`` at a fixed step (module notes).

    Parameters
    ----------
    level : {"none", "light", "moderate", "severe"}
        Turbulence level.
    altitude_m : float
        Height above ground, m.
    airspeed_mps : float
        Airspeed at which the frozen turbulence is crossed, m/s (positive).
    step_s : float
        Sampling step, s (positive).
    """

    def __init__(self, level: str, altitude_m: float, airspeed_mps: float,
                 step_s: float) -> None:
        if not (math.isfinite(airspeed_mps) and airspeed_mps > 0):
            raise ValueError(f"airspeed_mps: expected a positive number, got {airspeed_mps!r}")
        if not (math.isfinite(step_s) and step_s > 0):
            raise ValueError(f"step_s: expected a positive number, got {step_s!r}")
        self.level = level
        self.sigma_mps, self.scale_m = dryden_parameters(level, altitude_m)
        self.airspeed_mps = float(airspeed_mps)
        self.step_s = float(step_s)
        if level == "none":
            self.filters: tuple[StateSpace, ...] = ()
            self._discrete: tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...] = ()
            self._recursions: tuple[tuple[NDArray[np.float64], ...], ...] = ()
            return
        self.filters = tuple(_forming_filter(float(s), float(lg), self.airspeed_mps, j == 0)
                             for j, (s, lg) in enumerate(zip(self.sigma_mps, self.scale_m,
                                                             strict=True)))
        self._discrete = tuple(_discretise(f, self.step_s, _WHITE_INTENSITY)
                               for f in self.filters)
        recursions = []
        for ss, (phi, q) in zip(self.filters, self._discrete, strict=True):
            dim = phi.shape[0]
            p0 = stationary_covariance(ss, _WHITE_INTENSITY)
            recursions.append((phi, np.linalg.cholesky(q + 1e-18 * np.trace(q) * np.eye(dim)),
                               np.asarray(ss.C, dtype=float).reshape(-1),
                               np.linalg.cholesky(p0 + 1e-18 * np.trace(p0) * np.eye(dim))))
        self._recursions = tuple(recursions)

    def sample(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """``n`` consecutive gust samples from the stationary distribution, m/s, shape (n, 3).

        Parameters
        ----------
        n : int
            Number of samples (one per ``step_s``).
        rng : numpy.random.Generator
            The random source (the only one used).
        """
        out = np.zeros((n, 3))
        if self.level == "none" or n <= 0:
            return out
        for j, (phi, q_chol, c, p_chol) in enumerate(self._recursions):
            dim = phi.shape[0]
            x = p_chol @ rng.standard_normal(dim)          # stationary start: no transient
            noise = rng.standard_normal((n, dim)) @ q_chol.T
            # x_{k+1} = phi x_k + w_k, y_k = c x_k (phi is 1x1 or 2x2: a plain loop is
            # several times faster than scipy.signal.dlsim here)
            if dim == 1:
                a = float(phi[0, 0])
                xs = np.empty(n)
                xk = float(x[0])
                for k in range(n):
                    xs[k] = xk
                    xk = a * xk + noise[k, 0]
                out[:, j] = c[0] * xs
            else:
                (a11, a12), (a21, a22) = phi
                c1, c2 = c
                x1, x2 = float(x[0]), float(x[1])
                col = out[:, j]
                for k in range(n):
                    col[k] = c1 * x1 + c2 * x2
                    x1, x2 = (a11 * x1 + a12 * x2 + noise[k, 0],
                              a21 * x1 + a22 * x2 + noise[k, 1])
        return out


class WindField:
    """The wind met by one aircraft: steady wind plus its own turbulence series.

    Parameters
    ----------
    settings : WindSettings or None
        The scenario's wind (None: calm).
    altitude_m : float
        The aircraft's initial altitude, m (sets the Dryden parameters).
    airspeed_mps : float
        Its initial airspeed, m/s.
    step_s : float
        Output step, s.
    n_steps : int
        Number of output steps to generate.
    rng : numpy.random.Generator
        Random source of this aircraft's turbulence.
    """

    def __init__(self, settings: WindSettings | None, altitude_m: float, airspeed_mps: float,
                 step_s: float, n_steps: int, rng: np.random.Generator) -> None:
        self.steady_mps = np.array(settings.velocity_mps if settings else (0.0, 0.0, 0.0))
        level = settings.turbulence if settings else "none"
        self.turbulence = DrydenTurbulence(level, altitude_m, airspeed_mps, step_s)
        self.gusts_body_mps = self.turbulence.sample(n_steps, rng)
        self.turbulent = level != "none"
        self.calm = not self.turbulent and not np.any(self.steady_mps)

    def at(self, k0: int, heading_rad: ArrayLike) -> NDArray[np.float64]:
        """The wind (steady + gusts turned to earth axes) for steps ``k0, k0+1, ...``, m/s.

        Parameters
        ----------
        k0 : int
            First output step.
        heading_rad : array_like, shape (n,)
            The heading of the gust frame at each step, rad.

        Returns
        -------
        ndarray, shape (n, 3)
        """
        chi = np.asarray(heading_rad, dtype=float).reshape(-1)
        n = chi.size
        g = np.zeros((n, 3))
        avail = self.gusts_body_mps[k0:k0 + n]
        g[:len(avail)] = avail
        c, s = np.cos(chi), np.sin(chi)
        earth = np.column_stack([g[:, 0] * c - g[:, 1] * s, g[:, 0] * s + g[:, 1] * c, g[:, 2]])
        return self.steady_mps[None, :] + earth
