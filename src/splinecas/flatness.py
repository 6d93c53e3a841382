"""Differential flatness of the point-mass model: flat-output derivatives -> states and inputs.

The flat output is the position ``(x, y, z)``. From its velocity ``v`` and acceleration ``a``
every state and input of eq. (2) follows (``docs/errata.md``, eqs. 4-9). This module computes them
through the *specific force* ``f = a + g e_z`` that lift and thrust must provide:

- along the velocity, ``s = f . v / V = V_dot + g sin(gamma) = (T - D) / m``;
- across it, the lift per unit mass ``n g``, whose components on the horizontal normal and the
  upward normal are ``q_h = V chi_dot cos(gamma)`` and ``q_u = V gamma_dot + g cos(gamma)``.

So ``n = |(q_h, q_u)| / g``, ``phi = atan2(q_h, q_u)`` and ``T = m s + D(V, n)``, the errata's
formulas written without any ``arcsin`` or ``arctan`` of a ratio. The same expressions give the
analytic Jacobians with respect to ``v`` and ``a`` that the planner's gradient needs.

In wind the flat output's velocity is the **ground** velocity; every function here takes the
wind ``wind_mps`` (Earth axes, m/s, default calm) and works on the air velocity
``v_air = v_ground - wind``. The wind is taken steady over the map (ground and air
accelerations are equal), so speed, flight path, heading and every limit are air-relative.

Near vertical flight (``V_h -> 0``) heading and bank are undefined. ``V_h`` is regularised as
``sqrt(vx^2 + vy^2 + eps^2)`` with ``eps = 1e-6`` m/s, so every output stays finite (no NaN
leaks out); the values there are meaningless, which a fixed-wing aircraft never needs.

Every formula here is computed by the planner's compiled kernels (:mod:`splinecas.kernels`:
``_quantities_kernel``, ``_flat_point``, whose body Python runs around the compiled
``_flat_point_trig``; the rates of :func:`flat_state` are those of eq. (2),
:func:`splinecas.aircraft.derivative`): this module checks and shapes arrays, the kernels hold
the one implementation. Importing it compiles nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from ._checks import real_rows
from .aircraft import (
    AircraftLimits,
    AircraftParams,
    _aircraft,
    _batch_shape,
    _inputs,
    _rates,
    _states,
)

__all__ = ["LIMITED_QUANTITIES", "FlatState", "LimitedQuantities", "flat_derivatives",
           "flat_inputs", "flat_state", "limited_quantities"]

LIMITED_QUANTITIES = AircraftLimits.names()
"""Order of the quantities returned by :func:`limited_quantities` (that of AircraftLimits)."""

_N_LIMITED = len(LIMITED_QUANTITIES)


@dataclass(frozen=True)
class FlatState:
    """States and inputs recovered from the flat output, arrays of the input's batch shape.

    Parameters
    ----------
    speed_mps : ndarray
        Airspeed, m/s.
    flight_path_rad : ndarray
        Air-relative flight-path angle, rad.
    heading_rad : ndarray
        Air-relative heading, rad.
    speed_rate_mps2 : ndarray
        Airspeed rate, m/s^2.
    flight_path_rate_radps : ndarray
        Flight-path rate, rad/s.
    heading_rate_radps : ndarray
        Heading rate, rad/s.
    bank_rad : ndarray
        Bank angle, rad.
    load_factor : ndarray
        Load factor.
    thrust_n : ndarray
        Thrust, N.
    """

    speed_mps: NDArray[np.float64]
    flight_path_rad: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    speed_rate_mps2: NDArray[np.float64]
    flight_path_rate_radps: NDArray[np.float64]
    heading_rate_radps: NDArray[np.float64]
    bank_rad: NDArray[np.float64]
    load_factor: NDArray[np.float64]
    thrust_n: NDArray[np.float64]

    def state(self, position_m: ArrayLike) -> NDArray[np.float64]:
        """The model state ``[x, y, z, gamma, chi, V]`` given the positions.

        Parameters
        ----------
        position_m : array_like, shape (*batch, 3)
            Positions, m, one per recovered state (``batch`` is the shape of the arrays).

        Returns
        -------
        ndarray, shape (*batch, 6)
        """
        # (not required finite: the closed loop tells a NaN state from the result)
        p = real_rows("position_m", position_m, 3, "[x, y, z]", finite=False)
        want = (*np.shape(self.speed_mps), 3)
        if p.shape != want:
            raise ValueError(f"position_m: expected shape {want} (one position per state), "
                             f"got shape {p.shape}")
        return np.concatenate([p, np.stack([self.flight_path_rad, self.heading_rad,
                                            self.speed_mps], axis=-1)], axis=-1)

    def inputs(self) -> NDArray[np.float64]:
        """The model inputs ``[phi, T, n]``, shape (..., 3)."""
        return np.stack([self.bank_rad, self.thrust_n, self.load_factor], axis=-1)


class _Core(NamedTuple):
    """Speed, angles and inputs of a batch (:mod:`splinecas.bench.peers` reads them)."""

    v: NDArray[np.float64]
    gamma: NDArray[np.float64]
    chi: NDArray[np.float64]
    phi: NDArray[np.float64]
    n: NDArray[np.float64]
    thrust: NDArray[np.float64]


def _core(params: AircraftParams, vel: ArrayLike, acc: ArrayLike,
          wind_mps: ArrayLike | None = None) -> _Core:
    """:func:`limited_quantities` without Jacobians, by name (NumPy scalars for one point)."""
    lq = limited_quantities(params, vel, acc, jacobian=False, wind_mps=wind_mps)
    values = dict(zip(LIMITED_QUANTITIES, np.moveaxis(lq.values, -1, 0), strict=True))
    return _Core(values["speed_mps"], values["flight_path_rad"], lq.heading_rad[()],
                 values["bank_rad"], values["load_factor"], values["thrust_n"])


def _validated(name: str, value: ArrayLike) -> NDArray[np.float64]:
    return real_rows(name, value, 3, "[x, y, z]")


def flat_state(params: AircraftParams, velocity_mps: ArrayLike,
               acceleration_mps2: ArrayLike, wind_mps: ArrayLike | None = None) -> FlatState:
    """States and inputs of the point-mass model from the flat output's derivatives.

    Parameters
    ----------
    params : AircraftParams
        The aircraft (mass, drag polar, gravity).
    velocity_mps : array_like, shape (..., 3)
        Earth-axis ground velocity ``(x_dot, y_dot, z_dot)``, m/s.
    acceleration_mps2 : array_like, shape (..., 3)
        Earth-axis acceleration, m/s^2; broadcast against the velocity.
    wind_mps : array_like, shape (3,), optional
        Steady wind, m/s (default calm): the map works on ``velocity_mps - wind_mps``.

    Returns
    -------
    FlatState
        Airspeed ``V`` (m/s), air-relative ``gamma``, ``chi`` (rad), their rates (m/s^2,
        rad/s), bank ``phi`` (rad), load factor ``n`` and thrust ``T`` (N).
    """
    params = _aircraft(params)
    vel = _validated("velocity_mps", velocity_mps)
    acc = _validated("acceleration_mps2", acceleration_mps2)
    _batch_shape("acceleration_mps2", acc.shape, "velocity_mps", vel.shape)
    if wind_mps is not None:
        wind_mps = real_rows("wind_mps", wind_mps, 3, "[w_x, w_y, w_z] (m/s)", ndim=1)
    k = _core(params, vel, acc, wind_mps)
    # the rates are eq. (2)'s at the state and inputs found (air-relative: no wind in them)
    x = np.zeros((*np.shape(k.v), 6))
    x[..., 3], x[..., 4], x[..., 5] = k.gamma, k.chi, k.v
    rates = np.moveaxis(_rates(params, x, np.stack([k.phi, k.thrust, k.n], axis=-1), None),
                        -1, 0)
    return FlatState(speed_mps=k.v, flight_path_rad=k.gamma, heading_rad=k.chi,
                     speed_rate_mps2=rates[5], flight_path_rate_radps=rates[3],
                     heading_rate_radps=rates[4], bank_rad=k.phi, load_factor=k.n,
                     thrust_n=k.thrust)


def flat_inputs(params: AircraftParams, velocity_mps: NDArray[np.float64],
                acceleration_mps2: NDArray[np.float64],
                wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Inputs ``[phi, T, n]`` (..., 3) from ground velocity and acceleration; no input checks.

    The unchecked form of :func:`flat_state`.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    velocity_mps : ndarray, shape (..., 3)
        Ground velocity, m/s.
    acceleration_mps2 : ndarray, shape (..., 3)
        Acceleration, m/s^2.
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm).
    """
    k = _core(params, velocity_mps, acceleration_mps2, wind_mps)
    return np.stack([k.phi, k.thrust, k.n], axis=-1)


class LimitedQuantities(NamedTuple):
    """Values and Jacobians of the limited quantities, for the cost and its gradient."""

    values: NDArray[np.float64]      # (..., Q) in LIMITED_QUANTITIES order (Q of them)
    d_velocity: NDArray[np.float64]  # (..., Q, 3) derivative of each value w.r.t. velocity
    d_acceleration: NDArray[np.float64]  # (..., Q, 3) ... w.r.t. acceleration
    heading_rad: NDArray[np.float64]  # (...)
    d_heading_d_velocity: NDArray[np.float64]  # (..., 3)


def limited_quantities(params: AircraftParams, vel: NDArray[np.float64],
                       acc: NDArray[np.float64], jacobian: bool = True,
                       wind_mps: NDArray[np.float64] | None = None) -> LimitedQuantities:
    """Speed, flight-path angle, bank, load factor and thrust with their Jacobians.

    Computed by the cost's own compiled kernels (``kernels._flat_values`` and
    ``kernels._flat_jacobian``, one implementation).

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    vel, acc : ndarray, shape (..., 3)
        Ground velocity (m/s) and acceleration (m/s^2), broadcast together; not checked.
    jacobian : bool
        When False the derivative arrays are returned empty (shape (0,)).
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm). The quantities are those of the air velocity
        ``vel - wind``; their derivatives with respect to ``vel`` are the same as with respect
        to the air velocity.
    """
    vel, acc = np.broadcast_arrays(np.asarray(vel, dtype=float), np.asarray(acc, dtype=float))
    lead = vel.shape[:-1]
    rows, q = math.prod(lead), _N_LIMITED
    values, chi = np.empty((rows, q)), np.empty(rows)
    jv, ja, dchi = np.empty((rows, q, 3)), np.empty((rows, q, 3)), np.empty((rows, 3))
    kernels.need("_quantities_kernel")(
        kernels.cost_params(params, None, wind_mps=wind_mps),
        kernels.carray(vel.reshape(rows, 3)), kernels.carray(acc.reshape(rows, 3)),
        bool(jacobian), values, jv, ja, chi, dchi)
    if not jacobian:
        empty = np.empty(0)
        return LimitedQuantities(values.reshape(*lead, q), empty, empty, chi.reshape(lead),
                                 empty)
    return LimitedQuantities(values.reshape(*lead, q), jv.reshape(*lead, q, 3),
                             ja.reshape(*lead, q, 3), chi.reshape(lead),
                             dchi.reshape(*lead, 3))


def flat_derivatives(params: AircraftParams, state: NDArray[np.float64],
                     inputs: NDArray[np.float64],
                     wind_mps: NDArray[np.float64] | None = None,
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The forward map: velocity and acceleration of the flat output from state and inputs.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    state : ndarray, shape (..., 6)
        ``[x, y, z, gamma, chi, V]``.
    inputs : ndarray, shape (..., 3)
        ``[phi, T, n]``.
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm).

    Returns
    -------
    velocity_mps, acceleration_mps2 : ndarray, shape (..., 3)
        Ground velocity (air velocity plus wind) and acceleration.
    """
    params = _aircraft(params)
    state, inputs = _states("state", state), _inputs("inputs", inputs)
    _batch_shape("inputs", inputs.shape, "state", state.shape)
    if wind_mps is not None:
        wind_mps = real_rows("wind_mps", wind_mps, 3, "[w_x, w_y, w_z] (m/s)", ndim=1)
    return _flat_derivatives(params, state, inputs, wind_mps)


def _flat_derivatives(params: AircraftParams, state: NDArray[np.float64],
                      inputs: NDArray[np.float64], wind_mps: NDArray[np.float64] | None,
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`flat_derivatives` of checked arrays (the planner's one point per replan)."""
    state, inputs = np.asarray(state, dtype=float), np.asarray(inputs, dtype=float)
    c = kernels._base_cost_params_of(params, None)  # (g, 1/m and the drag polar: cached)
    # the planner's one point per replan: the scalar kernel's body run by Python (the same
    # libm functions and IEEE operations: the same bits), which calls the compiled
    # _flat_point_trig of the candidates; _flat_point itself never compiles (0.5 s of a
    # first run). Its body from the module's dispatcher: kernels.need would build a
    # CPython-callable twin dispatcher that nothing calls (1 ms of the first replan)
    point = kernels.python_body("_flat_point")
    if state.shape == (6,) and inputs.shape == (3,):  # (one point: every replan's start)
        _, _, _, gamma, chi, v = state.tolist()
        out = point(c.g, c.inv_m, c.hrsc, c.kw, gamma, chi, v, *inputs.tolist())
        vel, acc = np.array(out[:3]), np.array(out[3:])
        if wind_mps is not None:
            vel = vel + wind_mps
        return vel, acc
    lead = np.broadcast_shapes(state.shape[:-1], inputs.shape[:-1])
    x = np.broadcast_to(state, (*lead, 6)).reshape(-1, 6)[:, 3:].tolist()  # Python floats:
    u = np.broadcast_to(inputs, (*lead, 3)).reshape(-1, 3).tolist()       # fast scalar math
    out = np.array([point(c.g, c.inv_m, c.hrsc, c.kw, *xr, *ur)
                    for xr, ur in zip(x, u, strict=True)]).reshape(*lead, 6)
    vel, acc = out[..., :3], out[..., 3:]
    if wind_mps is not None:
        vel = vel + wind_mps
    return vel, acc
