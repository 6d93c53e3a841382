"""Fixed-wing point-mass aircraft: parameters, limits, presets, dynamics and integration.

The model is eq. (2) of the paper with the flight-path row corrected (``docs/errata.md``)::

    x_dot     = V cos(gamma) cos(chi) + w_x
    y_dot     = V cos(gamma) sin(chi) + w_y
    z_dot     = V sin(gamma)          + w_z
    gamma_dot = (g / V) (n cos(phi) - cos(gamma))
    chi_dot   = (g / V) n sin(phi) / cos(gamma)
    V_dot     = (T - D(V, n)) / m - g sin(gamma)

State vectors are ``[x, y, z, gamma, chi, V]`` (m, m, m, rad, rad, m/s) and input vectors
``[phi, T, n]`` (rad, N, -). ``gamma``, ``chi`` and ``V`` are **air-relative** (flight-path
angle, heading and airspeed); the position moves with the ground velocity, the air velocity
plus the wind ``w`` (m/s, default calm). The air-relative rates do not see the wind: a gust's
acceleration of the air mass is not fed into them (a point-mass simplification, exact for a
steady wind). ``z`` is altitude, positive up; heading ``chi`` is measured from
the +x axis towards the +y axis. Every function here accepts a leading batch of aircraft so
that the planner can simulate its 27 candidate manoeuvres in one call.

The dynamics are computed by the planner's compiled kernels (``kernels._derivative``, looped
over the batch by ``splinecas._batch``): this module checks and shapes the arrays, the kernels
hold the one implementation of eq. (2). Importing it compiles nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from functools import cache, lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import MAX_OBSTACLE_SAMPLES, MAX_STEPS, instance_of, real_number, real_rows

__all__ = [
    "GRAVITY_MPS2",
    "INPUT_NAMES",
    "STATE_NAMES",
    "AircraftLimits",
    "AircraftParams",
    "aerosonde",
    "derivative",
    "get_preset",
    "integrate",
    "preset_names",
    "rk4_step",
    "wind_array",
]

GRAVITY_MPS2 = 9.81
"""Gravitational acceleration used throughout, m/s^2."""

STATE_NAMES = ("x_m", "y_m", "z_m", "flight_path_rad", "heading_rad", "speed_mps")
INPUT_NAMES = ("bank_rad", "thrust_n", "load_factor")
_NX, _NU = len(STATE_NAMES), len(INPUT_NAMES)


def _interval(name: str, value: ArrayLike) -> tuple[float, float]:
    """Validate a ``(low, high)`` pair of finite floats with ``low < high``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or not arr[0] < arr[1]:
        raise ValueError(f"{name}: expected a pair (low, high) of finite numbers with low < high, "
                         f"got {value!r}")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class AircraftLimits:
    """Closed intervals ``(low, high)`` the aircraft must stay within.

    Parameters
    ----------
    speed_mps : tuple of float
        Airspeed, m/s.
    flight_path_rad : tuple of float
        Flight-path angle, rad.
    bank_rad : tuple of float
        Bank angle, rad.
    load_factor : tuple of float
        Load factor ``n = L / (m g)``, dimensionless.
    thrust_n : tuple of float
        Thrust, N.
    """

    speed_mps: tuple[float, float]
    flight_path_rad: tuple[float, float]
    bank_rad: tuple[float, float]
    load_factor: tuple[float, float]
    thrust_n: tuple[float, float]

    def __post_init__(self) -> None:
        for name in self.names():
            object.__setattr__(self, name, _interval(f"limits.{name}", getattr(self, name)))
        if self.speed_mps[0] <= 0.0:
            raise ValueError(f"limits.speed_mps: expected a positive lower speed, "
                             f"got {self.speed_mps[0]}")
        half_pi = 0.5 * math.pi
        if not (-half_pi < self.flight_path_rad[0] and self.flight_path_rad[1] < half_pi):
            raise ValueError("limits.flight_path_rad: expected an interval inside (-pi/2, pi/2)")
        if not (-half_pi < self.bank_rad[0] and self.bank_rad[1] < half_pi):
            raise ValueError("limits.bank_rad: expected an interval inside (-pi/2, pi/2)")
        for name in ("load_factor", "thrust_n"):
            if getattr(self, name)[0] < 0.0:
                raise ValueError(f"limits.{name}: expected a non-negative lower limit, "
                                 f"got {getattr(self, name)[0]}")

    @staticmethod
    def names() -> tuple[str, ...]:
        """Names of the limited quantities, in a fixed order used by the cost and metrics."""
        return ("speed_mps", "flight_path_rad", "bank_rad", "load_factor", "thrust_n")

    def as_array(self) -> NDArray[np.float64]:
        """Limits as an array of shape ``(len(names()), 2)`` in the order of :meth:`names`."""
        return np.array([getattr(self, name) for name in self.names()], dtype=float)

    @property
    def input_low(self) -> NDArray[np.float64]:
        """Lower input bounds ``[phi, T, n]``."""
        return np.array([self.bank_rad[0], self.thrust_n[0], self.load_factor[0]])

    @property
    def input_high(self) -> NDArray[np.float64]:
        """Upper input bounds ``[phi, T, n]``."""
        return np.array([self.bank_rad[1], self.thrust_n[1], self.load_factor[1]])


@dataclass(frozen=True)
class AircraftParams:
    """Point-mass aircraft parameters (SI units).

    Parameters
    ----------
    name : str
        Human-readable name.
    mass_kg : float
        Total mass, kg.
    wing_area_m2 : float
        Reference wing area S, m^2.
    span_m : float
        Wing span b, m.
    cd0 : float
        Zero-lift (minimum) drag coefficient C_D0.
    oswald_efficiency : float
        Oswald efficiency e; the induced-drag factor is ``k = 1 / (pi e AR)``.
    air_density_kgpm3 : float
        Air density rho, kg/m^3 (taken constant over the altitudes flown).
    limits : AircraftLimits
        Operating limits.
    gravity_mps2 : float, optional
        Gravitational acceleration, m/s^2.
    """

    name: str
    mass_kg: float
    wing_area_m2: float
    span_m: float
    cd0: float
    oswald_efficiency: float
    air_density_kgpm3: float
    limits: AircraftLimits
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        for name in ("mass_kg", "wing_area_m2", "span_m", "cd0", "oswald_efficiency",
                     "air_density_kgpm3", "gravity_mps2"):
            object.__setattr__(self, name, real_number(name, getattr(self, name), positive=True))
        if not isinstance(self.limits, AircraftLimits):
            raise ValueError(f"limits: expected an AircraftLimits, "
                             f"got {type(self.limits).__name__}")

    @property
    def aspect_ratio(self) -> float:
        """Wing aspect ratio ``b^2 / S``."""
        return self.span_m**2 / self.wing_area_m2

    @property
    def induced_drag_factor(self) -> float:
        """Induced-drag factor ``k = 1 / (pi e AR)``."""
        return 1.0 / (math.pi * self.oswald_efficiency * self.aspect_ratio)

    def drag_n(self, speed_mps: ArrayLike, load_factor: ArrayLike) -> NDArray[np.float64]:
        """Aerodynamic drag ``D = 0.5 rho S (C_D0 + k C_L^2) V^2``, N.

        Parameters
        ----------
        speed_mps : array_like
            Airspeed V, m/s (positive).
        load_factor : array_like
            Load factor n; the lift coefficient is ``C_L = 2 n m g / (rho S V^2)``.
        """
        v = np.asarray(speed_mps, dtype=float)
        n = np.asarray(load_factor, dtype=float)
        q_s = 0.5 * self.air_density_kgpm3 * self.wing_area_m2 * v * v
        weight = self.mass_kg * self.gravity_mps2
        return q_s * self.cd0 + self.induced_drag_factor * (n * weight) ** 2 / q_s

    def with_overrides(self, **changes: Any) -> AircraftParams:
        """A copy with some fields replaced (validated again); ``limits`` may be a mapping."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: not an aircraft parameter; expected one of "
                             f"{', '.join(sorted(known))}")
        limits = changes.pop("limits", None)
        if isinstance(limits, dict):
            bad = sorted(set(limits) - set(AircraftLimits.names()))
            if bad:
                raise ValueError(f"limits.{bad[0]}: not an aircraft limit; expected one of "
                                 f"{', '.join(AircraftLimits.names())}")
            limits = replace(self.limits, **limits)
        if limits is not None:
            changes["limits"] = limits
        return replace(self, **changes)


def aerosonde() -> AircraftParams:
    """The Aerosonde UAV (full fuel), the paper's aircraft.

    Values and sources (see ``docs/errata.md``):

    - mass 13.5 kg: AeroSim blockset Aerosonde model; Beard & McLain, *Small Unmanned Aircraft*,
      1st ed. (full fuel; 8.5 kg empty).
    - wing area 0.55 m^2, span 2.8956 m (aspect ratio 15.24): AeroSim; Beard & McLain.
    - C_D0 = 0.0434: AeroSim ``CDmin``.
    - Oswald efficiency 0.9 (k = 0.0232): Beard & McLain.
    - air density 1.1116 kg/m^3: ISA at 1000 m.
    - speed 20-33 m/s: stall about 19 m/s at C_Lmax 1.2, plus 1 m/s; 33 m/s is the estimated
      maximum level speed of the real propulsion system.
    - flight-path angle +-15 deg: estimated.
    - bank +-30 deg: the Beard & McLain autopilot limit.
    - load factor 0 to 2.5: estimated from C_Lmax at 30 m/s.
    - thrust 0 to 22 N: the AeroSim and Beard & McLain propulsion models give 21-25 N at 30 m/s;
      the lower end is taken (thrust is modelled as a direct input with constant bounds).

    Cruise at 30 m/s and 1000 m: C_L about 0.48 and drag about 13.4 N.
    """
    deg = math.pi / 180.0
    return AircraftParams(
        name="aerosonde",
        mass_kg=13.5,
        wing_area_m2=0.55,
        span_m=2.8956,
        cd0=0.0434,
        oswald_efficiency=0.9,
        air_density_kgpm3=1.1116,
        limits=AircraftLimits(
            speed_mps=(20.0, 33.0),
            flight_path_rad=(-15.0 * deg, 15.0 * deg),
            bank_rad=(-30.0 * deg, 30.0 * deg),
            load_factor=(0.0, 2.5),
            thrust_n=(0.0, 22.0),
        ),
    )


_PRESETS = {"aerosonde": aerosonde}


def preset_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_preset`."""
    return tuple(sorted(_PRESETS))


def get_preset(name: str) -> AircraftParams:
    """The aircraft preset called ``name``.

    Parameters
    ----------
    name : str
        One of :func:`preset_names`.
    """
    if not isinstance(name, str):
        raise ValueError(f"name: expected a preset name (one of {', '.join(preset_names())}), "
                         f"got {name!r}")
    if name not in _PRESETS:
        raise ValueError(f"name: unknown preset {name!r}; expected one of "
                         f"{', '.join(preset_names())}")
    return _preset(name)


@cache
def _preset(name: str) -> AircraftParams:
    """A preset, built once (frozen: every caller may share it; building and checking one
    took about 50 us, and a campaign encounter asks for it three times or more)."""
    return _PRESETS[name]()


@dataclass(frozen=True)
class _DynamicsConstants:
    """Scalars of the model in the form the inner loop uses (no attribute look-ups)."""

    g: float
    inv_m: float
    half_rho_s_cd0: float
    k_w2_over_half_rho_s: float

    @classmethod
    def of(cls, params: AircraftParams) -> _DynamicsConstants:
        half_rho_s = 0.5 * params.air_density_kgpm3 * params.wing_area_m2
        weight = params.mass_kg * params.gravity_mps2
        return cls(params.gravity_mps2, 1.0 / params.mass_kg, half_rho_s * params.cd0,
                   params.induced_drag_factor * weight**2 / half_rho_s)


@lru_cache(maxsize=64)
def _constants(params: AircraftParams) -> _DynamicsConstants:
    return _DynamicsConstants.of(params)


def derivative(params: AircraftParams, state: NDArray[np.float64],
               inputs: NDArray[np.float64],
               wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Time derivative of the state, eq. (2) corrected.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    state : ndarray, shape (..., 6)
        ``[x, y, z, gamma, chi, V]`` in m, m, m, rad, rad, m/s.
    inputs : ndarray, shape (..., 3)
        ``[phi, T, n]`` in rad, N and dimensionless; broadcast against ``state``.
    wind_mps : ndarray, shape (3,) or (..., 3), optional
        Wind velocity in Earth axes, m/s (default calm); added to the position rates.

    Returns
    -------
    ndarray, shape (..., 6)
        ``[x_dot, y_dot, z_dot, gamma_dot, chi_dot, V_dot]``.
    """
    params = _aircraft(params)
    state, inputs = _states("state", state), _inputs("inputs", inputs)
    lead = _batch_shape("inputs", inputs.shape, "state", state.shape)
    wind = None if wind_mps is None else _wind("wind_mps", wind_mps, lead)
    return _rates(params, state, inputs, wind)


def _rates(params: AircraftParams, state: NDArray[np.float64], inputs: NDArray[np.float64],
           wind_mps: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """:func:`derivative` of checked float arrays (the wind's batch within theirs)."""
    from . import _batch, kernels

    lead = np.broadcast_shapes(state.shape[:-1], inputs.shape[:-1])
    out = np.empty((math.prod(lead), _NX))
    _batch.need("_derivative_rows")(
        kernels.cost_params(params, None),
        kernels.carray(np.broadcast_to(state, (*lead, _NX)).reshape(-1, _NX)),
        kernels.carray(np.broadcast_to(inputs, (*lead, _NU)).reshape(-1, _NU)), out)
    out = out.reshape(*lead, _NX)
    if wind_mps is not None:
        out[..., :3] += wind_mps
    return out


def rk4_step(params: AircraftParams, state: NDArray[np.float64], inputs: NDArray[np.float64],
             dt_s: float, wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """One classical Runge-Kutta step of length ``dt_s`` with the inputs (and wind) held.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    state : ndarray, shape (..., 6)
        ``[x, y, z, gamma, chi, V]``.
    inputs : ndarray, shape (..., 3)
        ``[phi, T, n]``, broadcast against ``state``.
    dt_s : float
        Step, s.
    wind_mps : ndarray, shape (3,) or (..., 3), optional
        Wind in Earth axes, m/s (default calm).

    Returns
    -------
    ndarray, shape (..., 6)
        The state after the step.
    """
    params = _aircraft(params)
    state, inputs = _states("state", state), _inputs("inputs", inputs)
    dt = real_number("dt_s", dt_s, positive=True)
    lead = _batch_shape("inputs", inputs.shape, "state", state.shape)
    wind = np.zeros(3) if wind_mps is None else _wind("wind_mps", wind_mps)
    lead = _batch_shape("wind_mps", wind.shape, "state and inputs", (*lead, _NX))
    return _rk4(params, state, inputs[None], wind[None], dt, 1, lead)[1]


def integrate(params: AircraftParams, state0: ArrayLike, inputs: ArrayLike, dt_s: float,
              n_steps: int, wind_mps: ArrayLike | None = None, *,
              per_step: bool = False) -> NDArray[np.float64]:
    """Integrate a batch of aircraft with fixed-step RK4.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    state0 : array_like, shape (..., 6)
        Initial states.
    inputs : array_like, shape (..., 3), or (n_steps, ..., 3) with ``per_step``
        Inputs held over the whole run, or with ``per_step`` one set per step (zero-order
        hold). Batch shapes broadcast: one state with 27 held input sets gives 27
        trajectories, whatever ``n_steps`` is.
    dt_s : float
        Step, s (positive).
    n_steps : int
        Number of steps (non-negative).
    wind_mps : array_like, shape (3,) or (n_steps, 3), optional
        Wind in Earth axes, m/s: steady, or one value per step held over it (default calm).
    per_step : bool, optional
        Whether ``inputs`` has one set per step along its first axis (default False: held).
        The flag, not the shapes, decides: one state with ``n_steps`` held input sets is a
        batch of ``n_steps`` trajectories.

    Returns
    -------
    ndarray, shape (n_steps + 1, *batch, 6)
        The states at ``t = 0, dt_s, ..., n_steps * dt_s``.
    """
    params = _aircraft(params)
    state = _states("state0", state0)
    u = _inputs("inputs", inputs)
    real_number("dt_s", dt_s, positive=True)
    if (isinstance(n_steps, bool) or not isinstance(n_steps, (int, float, np.integer))
            or not math.isfinite(n_steps) or int(n_steps) != n_steps or n_steps < 0):
        raise ValueError(f"n_steps: expected a non-negative integer, got {n_steps!r}")
    n_steps = int(n_steps)
    if not isinstance(per_step, (bool, np.bool_)):
        raise ValueError(f"per_step: expected True or False, got {per_step!r}")
    if per_step and (u.ndim < 2 or u.shape[0] != n_steps):
        raise ValueError(f"inputs: expected one set per step, shape ({n_steps}, ..., {_NU}) "
                         f"(per_step=True), got shape {u.shape}")
    held_shape = u.shape[1:-1] if per_step else u.shape[:-1]
    try:
        batch = np.broadcast_shapes(state.shape[:-1], held_shape)
    except ValueError:
        raise ValueError(f"inputs: expected a batch shape compatible with state0's "
                         f"{state.shape[:-1]}, got {held_shape}") from None
    # the states returned, (n_steps + 1) x batch of them: the run limits of the scenario files
    if n_steps > MAX_STEPS or (n_steps + 1) * math.prod(batch) > MAX_OBSTACLE_SAMPLES:
        raise ValueError(f"n_steps: expected at most {MAX_STEPS} steps and {MAX_OBSTACLE_SAMPLES} "
                         f"states in all ((n_steps + 1) x batch), got {n_steps} steps of a "
                         f"batch {batch}")
    wind = wind_array("wind_mps", wind_mps, n_steps)
    held = u if per_step else u[None]
    winds = np.zeros((1, 3)) if wind is None else wind
    return _rk4(params, state, held, winds.reshape(-1, *(1,) * len(batch), 3), float(dt_s),
                n_steps, batch)


def _rk4(params: AircraftParams, state: NDArray[np.float64], inputs: NDArray[np.float64],
         winds: NDArray[np.float64], dt_s: float, n_steps: int,
         batch: tuple[int, ...]) -> NDArray[np.float64]:
    """RK4 of ``state`` (*batch, 6) with ``inputs`` and ``winds`` (1 or n_steps, *batch, 3),
    each broadcast over the batch and held over a step: the states (n_steps + 1, *batch, 6)."""
    from . import _batch, kernels

    rows = math.prod(batch)

    def per_step(a: NDArray[np.float64]) -> NDArray[np.float64]:
        """(S, *batch-broadcastable, 3) as (S, 1 or rows, 3) without copying a held value."""
        s = a.shape[0]
        if all(d == 1 for d in a.shape[1:-1]):
            return kernels.carray(a.reshape(s, 1, 3))
        return kernels.carray(np.broadcast_to(a, (s, *batch, 3)).reshape(s, rows, 3))

    out = np.empty((n_steps + 1, rows, _NX))
    _batch.need("_rk4_rows")(kernels.cost_params(params, None),
                             kernels.carray(np.broadcast_to(state, (*batch, _NX))
                                            .reshape(rows, _NX)),
                             per_step(inputs), per_step(winds), dt_s, out)
    return out.reshape(n_steps + 1, *batch, _NX)


def wind_array(name: str, wind_mps: ArrayLike | None,
               n_steps: int) -> NDArray[np.float64] | None:
    """Validate a wind given as None (calm), shape (3,) (steady) or (n_steps, 3) (per step).

    Parameters
    ----------
    name : str
        The argument's name, for the error message.
    wind_mps : array_like or None
        The wind, m/s.
    n_steps : int
        Number of steps.

    Returns
    -------
    ndarray, shape (n_steps, 3), or None
        The wind per step (a steady wind repeated), or None for calm air.
    """
    if wind_mps is None:
        return None
    w = np.asarray(wind_mps)
    if w.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected None, shape (3,) or ({n_steps}, 3) of finite "
                         f"numbers, got {wind_mps!r}")
    w = w.astype(float, copy=False)
    if w.shape == (3,):
        w = np.broadcast_to(w, (n_steps, 3))
    elif w.shape != (n_steps, 3):
        raise ValueError(f"{name}: expected None, shape (3,) or ({n_steps}, 3), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"{name}: expected finite values")
    return w


def _aircraft(params: Any) -> AircraftParams:
    return instance_of("params", params, AircraftParams,
                       "an AircraftParams (e.g. get_preset(\"aerosonde\"))")


def _states(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """States ``(..., 6)`` of finite numbers with a positive airspeed (the rates divide by
    it: V = 0 gave NaN and -inf rates)."""
    state = real_rows(name, value, _NX, "[x, y, z, gamma, chi, V]")
    if not (state[5] > 0 if state.ndim == 1 else (state[..., 5] > 0).all()):
        raise ValueError(f"{name}: expected a positive speed V (last component), got "
                         f"{float(state[..., 5].min())!r}")
    return state


def _inputs(name: str, value: ArrayLike) -> NDArray[np.float64]:
    return real_rows(name, value, _NU, "[phi, T, n]")


def _wind(name: str, value: ArrayLike, lead: tuple[int, ...] | None = None
          ) -> NDArray[np.float64]:
    """A wind (3,) or (..., 3) of finite numbers, m/s; with ``lead``, its batch within it."""
    wind = real_rows(name, value, 3, "[w_x, w_y, w_z] (m/s)")
    if lead is not None and _broadcast(wind.shape[:-1], lead) != lead:
        raise ValueError(f"{name}: expected shape (3,) or a batch within the states' {lead}, "
                         f"got shape {wind.shape}")
    return wind


def _broadcast(a: tuple[int, ...], b: tuple[int, ...]) -> tuple[int, ...] | None:
    try:
        return np.broadcast_shapes(a, b)
    except ValueError:
        return None


def _batch_shape(name: str, shape: tuple[int, ...], other_name: str,
                 other: tuple[int, ...]) -> tuple[int, ...]:
    """The broadcast batch shape of two arrays of rows (their shapes), else ValueError
    naming ``name``."""
    if shape[:-1] == other[:-1]:  # (one state and one input set: every replan's start)
        return shape[:-1]
    lead = _broadcast(shape[:-1], other[:-1])
    if lead is None:
        raise ValueError(f"{name}: expected a batch shape compatible with {other_name}'s "
                         f"{other[:-1]}, got {shape[:-1]}")
    return lead
