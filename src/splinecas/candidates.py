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

The candidates are simulated together with the batched RK4 integrator of
:mod:`splinecas.aircraft`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .aircraft import AircraftParams, _constants, rk4_step

__all__ = ["EnvelopeProtection", "candidate_demands", "protect_envelope", "simulate_candidates"]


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
    cur = np.clip(current_inputs, lo, hi)
    levels = {"min": lo, "cur": cur, "max": hi}
    demands, names = [], []
    for (lb, ub), (lt, ut), (ln, un) in itertools.product(
            *[[(k, levels[k][i]) for k in ("min", "cur", "max")] for i in range(3)]):
        demands.append((ub, ut, un))
        names.append(f"bank={lb},thrust={lt},n={ln}")
    return np.array(demands), tuple(names)


def protect_envelope(aircraft: AircraftParams, state: NDArray[np.float64],
                     demand: NDArray[np.float64],
                     heading0_rad: float, prot: EnvelopeProtection) -> NDArray[np.float64]:
    """Inputs (B, 3) that follow the demands (B, 3) but keep speed and flight path inside."""
    c = _constants(aircraft)
    lim = aircraft.limits
    gamma, chi, v = state[:, 3], state[:, 4], state[:, 5]
    phi, thrust, n = demand[:, 0], demand[:, 1], demand[:, 2]
    tau = prot.time_constant_s

    # Heading window: bank for a heading rate that relaxes towards the window's edge
    # (level-turn relation chi_dot = g tan(phi) / V).
    dchi = chi - heading0_rad
    rate_lo = (-prot.heading_change_rad - dchi) / tau
    rate_hi = (prot.heading_change_rad - dchi) / tau
    phi = np.clip(phi, np.arctan(rate_lo * v / c.g), np.arctan(rate_hi * v / c.g))
    inset_v = prot.inset_fraction * (lim.speed_mps[1] - lim.speed_mps[0])
    inset_g = prot.inset_fraction * (lim.flight_path_rad[1] - lim.flight_path_rad[0])
    v_lo, v_hi = lim.speed_mps[0] + inset_v, lim.speed_mps[1] - inset_v
    g_lo, g_hi = lim.flight_path_rad[0] + inset_g, lim.flight_path_rad[1] - inset_g
    m = 1.0 / c.inv_m

    # Speed: thrust first, then the flight-path window.
    drag = c.half_rho_s_cd0 * v * v + c.k_w2_over_half_rho_s * n * n / (v * v)
    sin_g = np.sin(gamma)
    vdot_lo, vdot_hi = (v_lo - v) / tau, (v_hi - v) / tau
    vdot = (thrust - drag) / m - c.g * sin_g
    vdot_target = np.clip(vdot, vdot_lo, vdot_hi)
    thrust = np.clip(m * (vdot_target + c.g * sin_g) + drag, lim.thrust_n[0], lim.thrust_n[1])
    # Flight-path angle at which the saturated thrust gives the target speed rate.
    sin_eq = np.clip(((thrust - drag) / m - vdot_target) / c.g, -1.0, 1.0)
    gamma_eq = np.arcsin(sin_eq)
    slow = vdot < vdot_lo
    fast = vdot > vdot_hi
    g_hi_eff = np.where(slow, np.minimum(g_hi, gamma_eq), g_hi)
    g_lo_eff = np.where(fast, np.maximum(g_lo, gamma_eq), g_lo)
    g_lo_eff = np.minimum(g_lo_eff, g_hi_eff)

    # Flight path: load factor.
    cos_g, cos_p = np.cos(gamma), np.cos(phi)
    gdot = c.g / v * (n * cos_p - cos_g)
    gdot = np.clip(gdot, (g_lo_eff - gamma) / tau, (g_hi_eff - gamma) / tau)
    n = np.clip((v * gdot / c.g + cos_g) / cos_p, lim.load_factor[0], lim.load_factor[1])
    return np.stack([phi, thrust, n], axis=-1)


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
        Current state ``[x, y, z, gamma, chi, V]``.
    demands : ndarray, shape (B, 3)
        Held input demands ``[phi, T, n]``.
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
    prot = protection or EnvelopeProtection()
    batch = demands.shape[0]
    states = np.empty((n_steps + 1, batch, 6))
    inputs = np.empty((n_steps, batch, 3))
    x = np.broadcast_to(state0, (batch, 6)).astype(float)
    states[0] = x
    for i in range(n_steps):
        u = protect_envelope(aircraft, x, demands, float(state0[4]), prot)
        x = rk4_step(aircraft, x, u, dt_s, wind_mps)
        inputs[i] = u
        states[i + 1] = x
    return states.transpose(1, 0, 2), inputs.transpose(1, 0, 2)
