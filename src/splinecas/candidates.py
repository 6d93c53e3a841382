"""The 27 extreme-input candidate trajectories that seed the solver (paper, section IV-G).

Each candidate holds one combination of ``{min, current, max}`` bank, thrust and load factor
(eq. 36) from the current state, so that the maximum-performance manoeuvre on each axis is
always among the seeds. Held literally over a 100 s horizon, most of these inputs leave the
flight envelope (a held ``n_max`` loops the aircraft, ``T_min`` stalls it), which would make
the seeds useless and the flatness map singular. The inputs are therefore *demands* passed
through an envelope protection, the way a fixed-wing autopilot protects its envelope:

- speed: thrust is adjusted (within its limits) so that the speed relaxes towards the speed
  envelope instead of crossing it; when thrust alone cannot do it, the flight-path window is
  narrowed to the angle at which it can;
- flight path: the load factor is adjusted (within its limits) so that the flight-path angle
  relaxes towards its window with time constant ``tau``;
- heading: the bank is reduced so that the heading change from the start relaxes towards
  ``+-heading_change_rad`` instead of circling. A held maximum bank then means "break left (or
  right) as hard as possible and hold the new heading", a manoeuvre a smooth velocity spline
  can represent, where 100 s of circling cannot be fitted at all and would leave the solver
  without lateral seeds (a symmetric head-on geometry then has no way to break symmetry).

The candidates are simulated together, in one compiled pass (:mod:`splinecas.kernels`: the
protection law ``_protect`` and RK4 of the model of :mod:`splinecas.aircraft`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import kernels
from ._checks import real_number
from .aircraft import AircraftParams

__all__ = ["EnvelopeProtection", "candidate_demands", "candidate_fit_targets",
           "simulate_candidates"]


@dataclass(frozen=True)
class EnvelopeProtection:
    """Parameters of the candidates' envelope protection.

    Parameters
    ----------
    inset_fraction : float
        The protected envelope is the aircraft's speed and flight-path intervals shrunk by this
        fraction of their width on each side.
    time_constant_s : float
        Relaxation time towards the protected envelope, s.
    heading_change_rad : float
        Largest heading change from the initial heading, rad.
    """

    inset_fraction: float = 0.08
    time_constant_s: float = 2.0
    heading_change_rad: float = 0.25 * np.pi

    def __post_init__(self) -> None:
        inset = real_number("inset_fraction", self.inset_fraction, non_negative=True)
        if not inset < 0.5:  # (0.5 shrinks each interval to its middle point)
            raise ValueError(f"inset_fraction: expected a number in [0, 0.5), got {inset!r}")
        object.__setattr__(self, "inset_fraction", inset)
        object.__setattr__(self, "time_constant_s",
                           real_number("time_constant_s", self.time_constant_s, positive=True))
        object.__setattr__(self, "heading_change_rad",  # (inf: no heading bound)
                           real_number("heading_change_rad", self.heading_change_rad,
                                       positive=True, allow_inf=True))


def candidate_demands(aircraft: AircraftParams,
                      current_inputs: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                   tuple[str, ...]]:
    """The 27 input demands of eq. (36) and their names.

    Parameters
    ----------
    aircraft : AircraftParams
        Supplies the input limits.
    current_inputs : ndarray, shape (3,)
        Current ``[phi, T, n]`` (clipped to the limits).

    Returns
    -------
    demands : ndarray, shape (27, 3)
    names : tuple of str
        ``"bank=min,thrust=cur,n=max"`` style names, in the same order.
    """
    lo, hi = aircraft.limits.input_low, aircraft.limits.input_high
    levels = np.empty((3, 3))  # (level, input)
    levels[0] = lo
    levels[1] = np.minimum(np.maximum(current_inputs, lo), hi)  # (np.clip's arithmetic)
    levels[2] = hi
    # (once per replan: a flat take costs a third of stacking and fancy indexing)
    return levels.take(_FLAT), _NAMES


_LEVEL_NAMES = ("min", "cur", "max")
_LEVELS = np.array(list(itertools.product(range(3), repeat=3)))  # (27, 3): level per input
_FLAT = _LEVELS * 3 + np.arange(3)  # (27, 3): the flat index of (level, input) in levels
_NAMES = tuple(f"bank={_LEVEL_NAMES[b]},thrust={_LEVEL_NAMES[t]},n={_LEVEL_NAMES[n]}"
               for b, t, n in _LEVELS)


def simulate_candidates(aircraft: AircraftParams, state0: NDArray[np.float64],
                        demands: NDArray[np.float64], dt_s: float, n_steps: int,
                        protection: EnvelopeProtection | None = None,
                        wind_mps: NDArray[np.float64] | None = None,
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulate every demand from the same state with envelope protection.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft.
    state0 : ndarray, shape (6,)
        Current state ``[x, y, z, gamma, chi, V]`` (m, m, m, rad, rad, m/s).
    demands : ndarray, shape (B, 3)
        Held input demands ``[phi, T, n]`` (rad, N, -).
    dt_s : float
        Integration and output step, s.
    n_steps : int
        Number of steps.
    protection : EnvelopeProtection, optional
        Protection parameters (defaults).
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm): it carries the positions along.

    Returns
    -------
    states : ndarray, shape (B, n_steps + 1, 6)
    inputs : ndarray, shape (B, n_steps, 3)
        The inputs actually applied on each step (zero-order hold).
    """
    x0 = kernels.carray(state0)
    dem = kernels.carray(demands)
    n = int(n_steps)
    states = np.empty((dem.shape[0], n + 1, 6))
    inputs = np.empty((dem.shape[0], n, 3))
    kernels.need("_simulate_kernel")(
        x0, dem, float(dt_s), n,
        kernels.protect_params(aircraft, protection or EnvelopeProtection(), float(x0[4])),
        _wind3(wind_mps), states, inputs, np.empty((0, 0)), 0.0, 0.0)
    return states, inputs


def candidate_fit_targets(aircraft: AircraftParams, state0: NDArray[np.float64],
                          demands: NDArray[np.float64], dt_s: float, n_steps: int,
                          protection: EnvelopeProtection, velocity_weight_s: float,
                          acceleration_weight_s2: float,
                          wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The candidates simulated straight into the seed fit's targets (one compiled pass).

    Equals stacking, for :func:`simulate_candidates` ``(states, inputs)``:
    ``states[:, 1:, :3]``, ``w_v vel`` and ``w_a acc`` with ``vel, acc =
    flatness.flat_derivatives(aircraft, states[:, 1:], inputs, wind_mps)``, as rows
    (``3 n_steps``) by candidate and axis (``3 B`` columns, ``3 b + j``): the layout of a
    single matrix product with :meth:`splinecas.profile.ProfileGrid.fit_matrix`.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft.
    state0 : ndarray, shape (6,)
        Current state.
    demands : ndarray, shape (B, 3)
        Held input demands.
    dt_s : float
        Integration and output step, s.
    n_steps : int
        Number of steps.
    protection : EnvelopeProtection
        Protection parameters.
    velocity_weight_s : float
        ``w_v``, s.
    acceleration_weight_s2 : float
        ``w_a``, s^2.
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm).

    Returns
    -------
    ndarray, shape (3 n_steps, 3 B)
    """
    x0 = kernels.carray(state0)
    dem = kernels.carray(demands)
    n, batch = int(n_steps), dem.shape[0]
    fit = np.empty((3 * n, 3 * batch))
    kernels.need("_simulate_kernel")(
        x0, dem, float(dt_s), n, kernels.protect_params(aircraft, protection, float(x0[4])),
        _wind3(wind_mps), np.empty((batch, n + 1, 6)), np.empty((batch, n, 3)), fit,
        float(velocity_weight_s), float(acceleration_weight_s2))
    return fit


def _wind3(wind_mps: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """A steady wind as a float64 array (3,) (zeros for calm air)."""
    if wind_mps is None:
        return np.zeros(3)
    return kernels.carray(np.reshape(wind_mps, 3))
