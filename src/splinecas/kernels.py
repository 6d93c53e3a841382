"""The planner's hot loops, written once: scalar kernels compiled with Numba.

Every algorithm of the replan's inner loop exists once, here: the point-mass derivative and
RK4, the candidates' envelope protection, the flatness values and Jacobians, the Yukawa
penalties, the cost with its gradient and Gauss-Newton curvature, the branch-and-bound seed
choice, the safety check, the Levenberg-Marquardt solve and the closed loop's tracking law.
The modules that own each concept call them (:mod:`splinecas.cost`,
:mod:`splinecas.candidates`, :mod:`splinecas.solver`, :func:`splinecas.simulation.fly_segment`);
the simple NumPy versions they replaced live on in ``tests/reference_impl.py`` as oracles.

Scalars reach the kernels as named structures, not packed arrays: :class:`CostParams` (weights,
penalty shapes, the aircraft's drag polar, the desired terminal angles and the known wind) and
:class:`ProtectParams` (the envelope protection), both ``NamedTuple`` types that Numba
compiles to typed tuples with attribute access; the solver's state between calls is a
structured array of dtype :data:`LM_STATE`. A field cannot be read at a stale position.

Importing this module imports no Numba and compiles nothing. :func:`load` (called by the first
:class:`~splinecas.planner.Planner`) compiles the kernels a planner uses, with
``cache=True``: the machine code is cached on disk, so only the first run after an install (or
a change of this file) compiles, and it says so on stderr (``compiling the planner's kernels,
once, ~N s``). Under ``NUMBA_DISABLE_JIT=1`` the same code runs as
plain Python (slowly), which is how to step through it in a debugger.

All kernels are ``numba.njit(cache=True, fastmath=False, error_model="numpy")``: no
reassociation, IEEE semantics; a division by zero gives an infinity or NaN as in NumPy (which
the callers' finiteness checks handle) instead of raising, so the compiled code carries no
zero-divisor checks (4 % less code in the solve, and nothing changes where none is zero).
The kernels only compiled code calls also have no CPython wrapper (:data:`_PYTHON_CALLED`).
Each formula is written once; where a caller needs a value alone (the seed choice, the
solver's trial steps), it calls a helper that does that part of the arithmetic only
(``_yukawa_value_from``, ``_limit_pair_value``), which the full helpers call too: asked for
the value of a full helper, Numba's division checks kept the compiler from dropping the rest
(measured: the seeds' scores took 30 % longer).
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import sys
import time
import types
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from .aircraft import AircraftParams
    from .candidates import EnvelopeProtection
    from .cost import CostConfig

__all__ = ["AVAILABLE", "LM_STATE", "CostParams", "ProtectParams", "carray", "cost_params",
           "load", "need", "protect_params", "python_body"]

AVAILABLE: bool = importlib.util.find_spec("numba") is not None
"""Whether Numba is installed (checked without importing it)."""

_EPS_MPS = 1e-6  # the regularisation of flatness._core (horizontal speed)

N_TERMS = 5
"""Cost terms, in this order: position (with the side-of-passing term), speed, limits,
obstacles, terminal (:class:`splinecas.cost.CostTerms`). Arrays of terms are this long and
totals sum them in this order."""

N_LIMITS = 5
"""Limited quantities, in this order: airspeed, flight-path angle, bank, load factor, thrust
(the columns of the limit table ``lim`` and the rows of the flatness Jacobians ``jv``,
``ja``)."""


class CostParams(NamedTuple):
    """The scalars of the cost kernels (and of the flatness values they share), and the
    side-of-passing term's arrays (always arrays, empty without the term: one Numba type)."""

    w_pos: float        # position weight, 1/m^2
    w_speed: float      # velocity weight, 1/(m/s)^2
    w_lim: float        # limit-penalty weight
    a_lim: float        # limit Yukawa scale A
    alpha_lim: float    # limit Yukawa decay, 1/%
    dmin_lim: float     # limit d_min, %
    curv_lim: float     # limit Yukawa curvature below d_min
    emin_lim: float     # a_lim exp(-alpha_lim dmin_lim): the clamped exponential
    espan_lim: float    # exp(-100 alpha_lim): the two margins of a limit sum to 100 %
    w_obs: float        # obstacle-penalty weight
    a_obs: float        # obstacle Yukawa scale A, m
    alpha_obs: float    # obstacle Yukawa decay, 1/m
    dmin_obs: float     # obstacle d_min, m
    curv_obs: float     # obstacle Yukawa curvature below d_min
    cut_obs: float      # margin past which the obstacle penalty (< 1e-30) is dropped, m
    w_head: float       # terminal heading weight, 1/rad^2
    w_fpa: float        # terminal flight-path weight, 1/rad^2
    head_d: float       # desired terminal (air) heading, rad
    gamma_d: float      # desired terminal (air) flight path, rad
    g: float            # gravity, m/s^2
    inv_m: float        # 1 / mass, 1/kg
    hrsc: float         # 0.5 rho S C_D0, kg/m
    kw: float           # k W^2 / (0.5 rho S), N m^2/s^2 (induced drag times V^2 / n^2)
    wind_x: float       # the known steady wind, m/s
    wind_y: float
    wind_z: float
    # The side-of-passing term (cost.CostProblem.side_directions): its weight, 1/m^2, the
    # directions (S, N, 3) towards each required side per grid point (zero rows: inactive)
    # and the allowances (S,), m. Arrays, not scalars: each replan has its own.
    w_side: float = 0.0
    side_dir: Any = None
    side_allow: Any = None


class ProtectParams(NamedTuple):
    """The scalars of the envelope protection (:func:`_protect`)."""

    g: float
    inv_m: float
    hrsc: float
    kw: float
    head0: float        # initial heading, rad
    hchange: float      # largest heading change, rad
    tau: float          # relaxation time, s
    vlo: float          # protected airspeed window, m/s
    vhi: float
    glo: float          # protected flight-path window, rad
    ghi: float
    tlo: float          # thrust limits, N
    thi: float
    nlo: float          # load-factor limits
    nhi: float


LM_STATE = np.dtype([("cost", "f8"), ("mu", "f8"), ("nu", "f8"), ("iterations", "i8"),
                     ("status", "i8"), ("initialised", "i8")])
"""The Levenberg-Marquardt state carried between calls of the solve kernel."""


def carray(a: Any) -> NDArray[np.float64]:
    """``a`` as a writable C-contiguous float64 array (a copy only if it is not one already).

    Every array reaches the kernels in this one layout, so that each kernel compiles for one
    signature (a read-only or strided array is another Numba type: another compilation).

    Parameters
    ----------
    a : array_like
        The values.
    """
    # (the common case first, as cheaply as Python allows: a replan passes about 60 arrays
    # here; NumPy's float64 dtype is one object, and one flags object answers both tests)
    if isinstance(a, np.ndarray) and (a.dtype is _F64 or a.dtype == _F64):
        flags = a.flags
        if flags.c_contiguous and flags.writeable:
            return a
    return np.array(a, dtype=np.float64, order="C")


_F64 = np.dtype(np.float64)


def _yukawa_curvature(scale: float, decay: float, d_min: float) -> float:
    """The quadratic's curvature below ``d_min``: ``Y''(d_min)``."""
    ad = decay * d_min
    return scale * math.exp(-ad) * (2.0 + 2.0 * ad + ad * ad) / d_min**3


def cost_params(aircraft: AircraftParams, config: CostConfig | None = None,
                heading_d_rad: float = 0.0, flight_path_d_rad: float = 0.0,
                wind_mps: NDArray[np.float64] | None = None,
                side_directions: NDArray[np.float64] | None = None,
                side_allowance_m: NDArray[np.float64] | None = None) -> CostParams:
    """The :class:`CostParams` of an aircraft and a cost.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft (drag polar, mass, gravity).
    config : CostConfig or None
        Weights and penalty shapes; None gives zero weights (the tracking law's flatness).
    heading_d_rad : float
        Desired terminal air heading, rad.
    flight_path_d_rad : float
        Desired terminal air flight-path angle, rad.
    wind_mps : ndarray, shape (3,), optional
        The known steady wind, m/s (default calm).
    side_directions : ndarray, shape (S, N, 3), optional
        The side-of-passing term's unit directions per grid point (zero where inactive;
        :attr:`splinecas.cost.CostProblem.side_directions`). Default: no term.
    side_allowance_m : ndarray, shape (S,), optional
        Its allowances, m (default zeros).
    """
    if wind_mps is None:
        w0 = w1 = w2 = 0.0
    else:
        w0, w1, w2 = np.asarray(wind_mps, dtype=np.float64).reshape(3).tolist()
    if side_directions is None:
        sdir = _NO_SIDE_DIR
        sallow = _NO_SIDE_ALLOW
    else:
        sdir = carray(side_directions)  # (the kernels only read it)
        if sdir.ndim != 3 or sdir.shape[2] != 3:
            raise ValueError(f"side_directions: expected shape (S, N, 3), got {sdir.shape}")
        sallow = (np.zeros(sdir.shape[0]) if side_allowance_m is None
                  else carray(side_allowance_m).reshape(sdir.shape[0]))
    w_side = float(config.side_weight) if config is not None and sdir.shape[0] else 0.0
    if config is None:  # (the tracking law's flatness: no terminal angles)
        heading_d_rad = flight_path_d_rad = 0.0
    # (the fields replaced in the cached base, by position: NamedTuple._replace costs 4 us,
    # twice the rest; the positions come from the field names, _CHANGED)
    values = list(_base_cost_params_of(aircraft, config))
    (values[_I_HEAD_D], values[_I_GAMMA_D], values[_I_WIND_X], values[_I_WIND_Y],
     values[_I_WIND_Z], values[_I_W_SIDE], values[_I_SIDE_DIR], values[_I_SIDE_ALLOW]) = (
        float(heading_d_rad), float(flight_path_d_rad), w0, w1, w2, w_side, sdir, sallow)
    return tuple.__new__(CostParams, values)


(_I_HEAD_D, _I_GAMMA_D, _I_WIND_X, _I_WIND_Y, _I_WIND_Z, _I_W_SIDE, _I_SIDE_DIR,
 _I_SIDE_ALLOW) = (CostParams._fields.index(name) for name in (
     "head_d", "gamma_d", "wind_x", "wind_y", "wind_z", "w_side", "side_dir", "side_allow"))
_I_HEAD0 = ProtectParams._fields.index("head0")


_NO_SIDE_DIR = np.zeros((0, 0, 3))  # no side term: empty arrays (one Numba type), never written
_NO_SIDE_ALLOW = np.zeros(0)


def _base_cost_params_of(aircraft: AircraftParams, config: CostConfig | None) -> CostParams:
    """:func:`_base_cost_params`, first looked up by identity (hashing the two frozen
    dataclasses is most of the cached call's cost, and a planner passes the same two)."""
    key = (id(aircraft), id(config))
    hit = _BASE_BY_ID.get(key)
    if hit is not None and hit[0] is aircraft and hit[1] is config:
        return hit[2]
    params = _base_cost_params(aircraft, config)
    if len(_BASE_BY_ID) >= 64:
        _BASE_BY_ID.clear()
    _BASE_BY_ID[key] = (aircraft, config, params)  # (holding both: an id is not reused)
    return params


_BASE_BY_ID: dict[tuple[int, int], tuple[Any, Any, CostParams]] = {}


@functools.lru_cache(maxsize=64)
def _base_cost_params(aircraft: AircraftParams, config: CostConfig | None) -> CostParams:
    """The :class:`CostParams` of an aircraft and a cost that do not change between replans
    (calm air, no side term, zero desired angles); cached: both are frozen and hashable."""
    from .aircraft import _constants

    c = _constants(aircraft)
    model = dict(g=c.g, inv_m=c.inv_m, hrsc=c.half_rho_s_cd0, kw=c.k_w2_over_half_rho_s,
                 wind_x=0.0, wind_y=0.0, wind_z=0.0, side_dir=_NO_SIDE_DIR,
                 side_allow=_NO_SIDE_ALLOW)
    if config is None:
        return CostParams(**dict.fromkeys(CostParams._fields, 0.0) | model)
    cfg = config
    return CostParams(
        w_pos=cfg.position_weight, w_speed=cfg.speed_weight, w_lim=cfg.limit_weight,
        a_lim=cfg.limit_scale, alpha_lim=cfg.limit_decay_per_pct,
        dmin_lim=cfg.limit_margin_min_pct,
        curv_lim=_yukawa_curvature(cfg.limit_scale, cfg.limit_decay_per_pct,
                                   cfg.limit_margin_min_pct),
        emin_lim=cfg.limit_scale * math.exp(-cfg.limit_decay_per_pct * cfg.limit_margin_min_pct),
        espan_lim=math.exp(-100.0 * cfg.limit_decay_per_pct),
        w_obs=cfg.obstacle_weight, a_obs=cfg.obstacle_scale, alpha_obs=cfg.obstacle_decay_per_m,
        dmin_obs=cfg.obstacle_margin_min_m,
        curv_obs=_yukawa_curvature(cfg.obstacle_scale, cfg.obstacle_decay_per_m,
                                   cfg.obstacle_margin_min_m),
        cut_obs=cfg.obstacle_cutoff_m(1e-30),
        w_head=cfg.heading_weight, w_fpa=cfg.flight_path_weight,
        head_d=0.0, gamma_d=0.0, w_side=0.0, **model)


def protect_params(aircraft: AircraftParams, prot: EnvelopeProtection,
                   heading0_rad: float) -> ProtectParams:
    """The :class:`ProtectParams` of an aircraft and envelope protection.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft (limits, drag polar).
    prot : EnvelopeProtection
        The protection's settings.
    heading0_rad : float
        The heading the heading window is centred on, rad.
    """
    key = (id(aircraft), id(prot))
    hit = _PROTECT_BY_ID.get(key)
    if hit is None or hit[0] is not aircraft or hit[1] is not prot:
        if len(_PROTECT_BY_ID) >= 64:
            _PROTECT_BY_ID.clear()
        hit = _PROTECT_BY_ID[key] = (aircraft, prot, _base_protect_params(aircraft, prot))
    values = list(hit[2])
    values[_I_HEAD0] = float(heading0_rad)
    return tuple.__new__(ProtectParams, values)


_PROTECT_BY_ID: dict[tuple[int, int], tuple[Any, Any, ProtectParams]] = {}
"""(:func:`protect_params`' identity look-up before the hashing one, as
:func:`_base_cost_params_of`)"""


@functools.lru_cache(maxsize=64)
def _base_protect_params(aircraft: AircraftParams, prot: EnvelopeProtection) -> ProtectParams:
    """:func:`protect_params` with a zero initial heading (cached: both are frozen)."""
    from .aircraft import _constants

    c = _constants(aircraft)
    lim = aircraft.limits
    inset_v = prot.inset_fraction * (lim.speed_mps[1] - lim.speed_mps[0])
    inset_g = prot.inset_fraction * (lim.flight_path_rad[1] - lim.flight_path_rad[0])
    return ProtectParams(
        g=c.g, inv_m=c.inv_m, hrsc=c.half_rho_s_cd0, kw=c.k_w2_over_half_rho_s,
        head0=0.0, hchange=float(prot.heading_change_rad),
        tau=float(prot.time_constant_s),
        vlo=lim.speed_mps[0] + inset_v, vhi=lim.speed_mps[1] - inset_v,
        glo=lim.flight_path_rad[0] + inset_g, ghi=lim.flight_path_rad[1] - inset_g,
        tlo=lim.thrust_n[0], thi=lim.thrust_n[1], nlo=lim.load_factor[0],
        nhi=lim.load_factor[1])


# ============================================================================================
# Kernel bodies. Plain Python here; :func:`load` replaces each by its njit dispatcher in the
# module namespace (callees first), so that importing this module needs no Numba.

def _maximum(a: float, b: float) -> float:
    """``np.maximum`` for scalars (NaN propagates)."""
    return a if (a >= b or a != a) else b


def _minimum(a: float, b: float) -> float:
    """``np.minimum`` for scalars (NaN propagates)."""
    return a if (a <= b or a != a) else b


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` for scalars: ``minimum(maximum(x, lo), hi)``."""
    return _minimum(_maximum(x, lo), hi)


def _derivative(g, inv_m, hrsc, kw, gamma, chi, v, cos_p, sin_p, thrust, n):
    """aircraft.derivative for one aircraft, ``cos(phi)`` and ``sin(phi)`` given: the 6 rates."""
    return _rates(g, inv_m, hrsc, kw, math.cos(gamma), math.sin(gamma), math.cos(chi),
                  math.sin(chi), v, cos_p, sin_p, thrust, n)


def _rates(g, inv_m, hrsc, kw, cos_g, sin_g, cos_c, sin_c, v, cos_p, sin_p, thrust, n):
    """:func:`_derivative` with the cosines and sines of gamma and chi given."""
    v_sq = v * v
    drag = hrsc * v_sq + kw * n * n / v_sq
    g_over_v = g / v
    return (v * cos_g * cos_c, v * cos_g * sin_c, v * sin_g,
            g_over_v * (n * cos_p - cos_g), g_over_v * n * sin_p / cos_g,
            (thrust - drag) * inv_m - g * sin_g)


def _protect(p, gamma, chi, v, phi, thrust, n):
    """candidates._protect for one aircraft: the applied ``(phi, T, n)``."""
    return _protect_in(p, p.vlo, p.vhi, gamma, chi, v, phi, thrust, n)


def _protect_in(p, vlo, vhi, gamma, chi, v, phi, thrust, n):
    """:func:`_protect` with the protected airspeed window ``[vlo, vhi]`` given, m/s."""
    tan_p = math.tan(phi) if abs(phi) < 0.5 * math.pi else 0.0
    return _protect_trig(p, vlo, vhi, gamma, chi, v, phi, tan_p, thrust, n, math.sin(gamma),
                         math.cos(gamma))


def _protect_trig(p, vlo, vhi, gamma, chi, v, phi, tan_p, thrust, n, sin_g, cos_g):
    """:func:`_protect_in` with ``tan(phi)`` (when ``|phi| < pi/2``), ``sin(gamma)`` and
    ``cos(gamma)`` given."""
    phi, thrust, n, _, _ = _protect_sc(p, vlo, vhi, gamma, chi, v, phi, tan_p, thrust, n, sin_g,
                                       cos_g)
    return phi, thrust, n


def _protect_sc(p, vlo, vhi, gamma, chi, v, phi, tan_p, thrust, n, sin_g, cos_g):
    """:func:`_protect_trig` that also returns the applied bank's cosine and sine:
    ``(phi, T, n, cos(phi), sin(phi))`` (the candidates' step needs both, and the law computes
    the cosine anyway: one ``sincos`` instead of a ``cos`` here and a ``sincos`` there)."""
    g = p.g
    inv_m = p.inv_m
    hrsc = p.hrsc
    kw = p.kw
    tau = p.tau
    dchi = chi - p.head0
    rate_lo = (-p.hchange - dchi) / tau
    rate_hi = (p.hchange - dchi) / tau
    tan_lo = rate_lo * v / g
    tan_hi = rate_hi * v / g
    if abs(phi) < 0.5 * math.pi:  # compare tangents: the arctangents only when clipping
        if tan_p < tan_lo:
            phi = math.atan(tan_lo)
        elif tan_p > tan_hi:
            phi = math.atan(tan_hi)
    else:
        phi = _clip(phi, math.atan(tan_lo), math.atan(tan_hi))
    m = 1.0 / inv_m

    drag = hrsc * v * v + kw * n * n / (v * v)
    vdot_lo = (vlo - v) / tau
    vdot_hi = (vhi - v) / tau
    vdot = (thrust - drag) / m - g * sin_g
    vdot_target = _clip(vdot, vdot_lo, vdot_hi)
    thrust = _clip(m * (vdot_target + g * sin_g) + drag, p.tlo, p.thi)
    g_hi_eff = p.ghi
    g_lo_eff = p.glo
    if vdot < vdot_lo or vdot > vdot_hi:
        gamma_eq = math.asin(_clip(((thrust - drag) / m - vdot_target) / g, -1.0, 1.0))
        if vdot < vdot_lo:
            g_hi_eff = _minimum(g_hi_eff, gamma_eq)
        else:
            g_lo_eff = _maximum(g_lo_eff, gamma_eq)
    g_lo_eff = _minimum(g_lo_eff, g_hi_eff)

    cos_p = math.cos(phi)
    sin_p = math.sin(phi)
    gdot = g / v * (n * cos_p - cos_g)
    gdot = _clip(gdot, (g_lo_eff - gamma) / tau, (g_hi_eff - gamma) / tau)
    n = _clip((v * gdot / g + cos_g) / cos_p, p.nlo, p.nhi)
    return phi, thrust, n, cos_p, sin_p


def _flat_point(g, inv_m, hrsc, kw, gamma, chi, v, phi, thrust, n):
    """flatness.flat_derivatives for one state and input: velocity and acceleration (6)."""
    return _flat_point_trig(g, inv_m, hrsc, kw, math.cos(gamma), math.sin(gamma), math.cos(chi),
                            math.sin(chi), v, math.cos(phi), math.sin(phi), thrust, n)


def _flat_point_trig(g, inv_m, hrsc, kw, cg, sg, cc, sc, v, cos_p, sin_p, thrust, n):
    """:func:`_flat_point` with the cosines and sines of gamma, chi and phi given."""
    d0, d1, d2, g_dot, c_dot, v_dot = _rates(g, inv_m, hrsc, kw, cg, sg, cc, sc, v, cos_p,
                                             sin_p, thrust, n)
    return (d0, d1, d2, v_dot * cg * cc - v * sg * g_dot * cc - v * cg * sc * c_dot,
            v_dot * cg * sc - v * sg * g_dot * sc + v * cg * cc * c_dot,
            v_dot * sg + v * cg * g_dot)


def _simulate_kernel(state0, demands, dt, n_steps, p, wind, states, inputs, fit, w_v, w_a):
    """Fill ``states`` (B, n_steps + 1, 6) and ``inputs`` (B, n_steps, 3) in the steady
    ``wind`` (3,) (it carries the positions: RK4 of a constant rate is exact).

    Unless ``fit`` is empty, also fill it (3 n_steps, 3 B) with the seed fit's targets of
    every step's end: position, ``w_v`` times the velocity and ``w_a`` times the
    acceleration (flatness.flat_derivatives of the state with the step's input), in rows,
    for candidate ``b`` and axis ``j`` in column ``3 b + j``
    (:func:`splinecas.candidates.candidate_fit_targets`).
    """
    g = p.g
    inv_m = p.inv_m
    hrsc = p.hrsc
    kw = p.kw
    for b in range(demands.shape[0]):
        x0, x1, x2, x3, x4, x5 = (state0[0], state0[1], state0[2], state0[3], state0[4],
                                  state0[5])
        states[b, 0, 0], states[b, 0, 1], states[b, 0, 2] = x0, x1, x2
        states[b, 0, 3], states[b, 0, 4], states[b, 0, 5] = x3, x4, x5
        # each state's trigonometry once: the protection, the first stage and the fit's
        # flatness at the step's end share it (the demanded bank's tangent is constant)
        phi_d = demands[b, 0]
        tan_d = math.tan(phi_d) if abs(phi_d) < 0.5 * math.pi else 0.0
        cg, sg, cc, sc = math.cos(x3), math.sin(x3), math.cos(x4), math.sin(x4)
        for i in range(n_steps):
            phi, thrust, n, cp, sp = _protect_sc(p, p.vlo, p.vhi, x3, x4, x5, phi_d, tan_d,
                                                 demands[b, 1], demands[b, 2], sg, cg)
            x0, x1, x2, x3, x4, x5 = _rk4_step(g, inv_m, hrsc, kw, x0, x1, x2, x3, x4, x5,
                                               cg, sg, cc, sc, cp, sp, thrust, n, dt,
                                               wind[0], wind[1], wind[2])
            cg, sg, cc, sc = math.cos(x3), math.sin(x3), math.cos(x4), math.sin(x4)
            states[b, i + 1, 0], states[b, i + 1, 1], states[b, i + 1, 2] = x0, x1, x2
            states[b, i + 1, 3], states[b, i + 1, 4], states[b, i + 1, 5] = x3, x4, x5
            inputs[b, i, 0] = phi
            inputs[b, i, 1] = thrust
            inputs[b, i, 2] = n
            if fit.shape[0]:
                c = 3 * b
                fit[i, c], fit[i, c + 1], fit[i, c + 2] = x0, x1, x2
                v0, v1, v2, a0, a1, a2 = _flat_point_trig(g, inv_m, hrsc, kw, cg, sg, cc, sc,
                                                          x5, cp, sp, thrust, n)
                r = n_steps + i
                v0, v1, v2 = v0 + wind[0], v1 + wind[1], v2 + wind[2]  # ground velocity
                fit[r, c], fit[r, c + 1], fit[r, c + 2] = w_v * v0, w_v * v1, w_v * v2
                r += n_steps
                fit[r, c], fit[r, c + 1], fit[r, c + 2] = w_a * a0, w_a * a1, w_a * a2


def _rk4_step(g, inv_m, hrsc, kw, x0, x1, x2, x3, x4, x5, cg, sg, cc, sc, cp, sp, thrust, n,
              h, wx, wy, wz):
    """One classical RK4 step of the point-mass model (eq. 2) with the inputs held and a
    steady wind ``(wx, wy, wz)`` carrying the position (RK4 of a constant rate is exact):
    the new state. ``cg, sg, cc, sc`` are the cosines and sines of ``x3`` (gamma) and
    ``x4`` (chi); ``cp, sp`` of the bank. The rates do not depend on the position, so the
    stage states carry gamma, chi and V only. The one RK4 of the package: the candidates,
    the closed loop's tracking and :func:`splinecas.aircraft.integrate` call it."""
    half = 0.5 * h
    sixth = h / 6.0
    a0, a1, a2, a3, a4, a5 = _rates(g, inv_m, hrsc, kw, cg, sg, cc, sc, x5, cp, sp, thrust, n)
    b0, b1, b2, b3, b4, b5 = _derivative(g, inv_m, hrsc, kw, x3 + half * a3, x4 + half * a4,
                                         x5 + half * a5, cp, sp, thrust, n)
    c0, c1, c2, c3, c4, c5 = _derivative(g, inv_m, hrsc, kw, x3 + half * b3, x4 + half * b4,
                                         x5 + half * b5, cp, sp, thrust, n)
    d0, d1, d2, d3, d4, d5 = _derivative(g, inv_m, hrsc, kw, x3 + h * c3, x4 + h * c4,
                                         x5 + h * c5, cp, sp, thrust, n)
    return (x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0) + h * wx,
            x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1) + h * wy,
            x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2) + h * wz,
            x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
            x4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4),
            x5 + sixth * (a5 + 2.0 * b5 + 2.0 * c5 + d5))


def _segment_kernel(x, u, pos, vel, acc, i0, n, integrate_last, step, substeps, kp, kd,
                    lo, hi, p, ps, winds, states, inputs, v_window):
    """simulation.fly_segment: fill ``states`` (n, 6) and ``inputs`` (n, 3); returns x, u.

    ``winds`` (n, 3) is the true wind over each output step (or (0, 3): calm); the tracking
    law inverts flatness on the aircraft's true air velocity (ground minus true wind).
    ``v_window`` (m/s, ``inf``: off) narrows the protected airspeed window to the plan's
    airspeed (its ground velocity minus the known wind in ``p``) plus or minus it."""
    g = p.g
    inv_m = p.inv_m
    hrsc = p.hrsc
    kw = p.kw
    last = pos.shape[0] - 1
    h = step / substeps
    for j in range(n):
        i = min(i0 + j, last)
        gam, chi, v = x[3], x[4], x[5]
        cg = math.cos(gam)
        wx = wy = wz = 0.0
        if winds.shape[0]:
            wx, wy, wz = winds[j, 0], winds[j, 1], winds[j, 2]
        # ground velocity: the air velocity plus the true wind
        vx = v * cg * math.cos(chi) + wx
        vy = v * cg * math.sin(chi) + wy
        vz = v * math.sin(gam) + wz
        ax = acc[i, 0] + kp * (pos[i, 0] - x[0]) + kd * (vel[i, 0] - vx)
        ay = acc[i, 1] + kp * (pos[i, 1] - x[1]) + kd * (vel[i, 1] - vy)
        az = acc[i, 2] + kp * (pos[i, 2] - x[2]) + kd * (vel[i, 2] - vz)
        # the aircraft's true air velocity: the inputs that give it a_cmd as it really flies
        fv = _flat_values(p, vx - wx, vy - wy, vz - wz, ax, ay, az)
        new = (fv[3], fv[5], fv[4])  # phi, thrust, n
        for c in range(3):
            if math.isfinite(new[c]):
                u[c] = new[c]
            u[c] = _clip(u[c], lo[c], hi[c])  # the protection assumes a legal bank
        vlo, vhi = ps.vlo, ps.vhi
        if v_window < math.inf:
            # speed before height: when thrust cannot hold both (an up- or downdraft the
            # aircraft cannot out-climb), give up height rather than airspeed (as TECS does)
            rx, ry, rz = vel[i, 0] - p.wind_x, vel[i, 1] - p.wind_y, vel[i, 2] - p.wind_z
            v_ref = math.sqrt(rx * rx + ry * ry + rz * rz)
            vlo = _clip(v_ref - v_window, ps.vlo, ps.vhi)
            vhi = _clip(v_ref + v_window, ps.vlo, ps.vhi)
        prot = _protect_in(ps, vlo, vhi, x[3], x[4], x[5], u[0], u[1], u[2])  # envelope
        for c in range(3):
            u[c] = _clip(prot[c], lo[c], hi[c])
        for c in range(6):
            states[j, c] = x[c]
        for c in range(3):
            inputs[j, c] = u[c]
        if j < n - 1 or integrate_last:
            cos_p, sin_p = math.cos(u[0]), math.sin(u[0])
            for _ in range(substeps):
                x[0], x[1], x[2], x[3], x[4], x[5] = _rk4_step(
                    g, inv_m, hrsc, kw, x[0], x[1], x[2], x[3], x[4], x[5], math.cos(x[3]),
                    math.sin(x[3]), math.cos(x[4]), math.sin(x[4]), cos_p, sin_p, u[1], u[2],
                    h, wx, wy, wz)


def _yukawa_slope(dc, e, decay):
    """``dY/dd`` of ``Y = e / d`` at ``dc`` (``e = scale exp(-decay dc)``)."""
    return -e * (1.0 + decay * dc) / (dc * dc)


def _yukawa_value_from(d, dc, e, decay, d_min, curvature):
    """cost.yukawa's value for one margin ``d`` given ``dc = max(d, d_min)`` and
    ``e = scale exp(-decay dc)``: C2 quadratic below ``d_min``."""
    value = e / dc
    if d < d_min:
        h = d - d_min
        return value + h * (_yukawa_slope(dc, e, decay) + 0.5 * curvature * h)
    return value


def _yukawa_from(d, dc, e, decay, d_min, curvature):
    """:func:`_yukawa_value_from` with its derivatives: ``(Y, dY/dd, d2Y/dd2)``."""
    value = _yukawa_value_from(d, dc, e, decay, d_min, curvature)
    slope = _yukawa_slope(dc, e, decay)
    if d < d_min:
        return value, slope + curvature * (d - d_min), curvature
    ad = decay * dc
    return value, slope, e * (2.0 + 2.0 * ad + ad * ad) / (dc * dc * dc)


def _yukawa(d, scale, decay, d_min, curvature):
    """cost.yukawa for one margin: ``(Y, dY/dd, d2Y/dd2)``."""
    dc = _maximum(d, d_min)
    return _yukawa_from(d, dc, scale * math.exp(-decay * dc), decay, d_min, curvature)


def _yukawa_value(d, scale, decay, d_min, curvature):
    """The value alone of :func:`_yukawa` (its arithmetic only: no derivatives)."""
    dc = _maximum(d, d_min)
    return _yukawa_value_from(d, dc, scale * math.exp(-decay * dc), decay, d_min, curvature)


def _limit_margins(x, lo, hi, pct, scale, decay, d_min, e_min, e_span):
    """The two margins of a quantity ``x`` in ``[lo, hi]`` (percent), each with its clamped
    margin and exponential for :func:`_yukawa_from`: ``(d_lo, dc_lo, e_lo, d_hi, dc_hi,
    e_hi)``.

    One exponential serves both margins: ``d_lo + d_hi = 100`` (percent), so
    ``exp(-a d_hi) = exp(-100 a) / exp(-a d_lo)`` (``e_span = exp(-100 a)``; ``e_min`` is
    ``scale exp(-a d_min)``, the clamped value). Agrees with two exponentials to ~1e-14.
    """
    d_lo = (x - lo) * pct
    d_hi = (hi - x) * pct
    big = math.exp(-decay * d_lo)
    if d_lo < d_min:
        dc_lo, e_lo = d_min, e_min
    else:
        dc_lo, e_lo = d_lo, scale * big
    if d_hi < d_min:
        dc_hi, e_hi = d_min, e_min
    else:
        dc_hi, e_hi = d_hi, scale * (e_span / big)
    return d_lo, dc_lo, e_lo, d_hi, dc_hi, e_hi


def _limit_pair(x, lo, hi, pct, scale, decay, d_min, curvature, e_min, e_span):
    """Both limit penalties of one quantity ``x`` in ``[lo, hi]`` (cost._limit_penalty):
    ``(Y_lo + Y_hi, slope per unit of x, Gauss-Newton curvature per unit^2)``."""
    d_lo, dc_lo, e_lo, d_hi, dc_hi, e_hi = _limit_margins(x, lo, hi, pct, scale, decay, d_min,
                                                          e_min, e_span)
    y_lo, s_lo, c_lo = _yukawa_from(d_lo, dc_lo, e_lo, decay, d_min, curvature)
    y_hi, s_hi, c_hi = _yukawa_from(d_hi, dc_hi, e_hi, decay, d_min, curvature)
    return y_lo + y_hi, (s_lo - s_hi) * pct, (c_lo + c_hi) * pct * pct


def _limit_pair_value(x, lo, hi, pct, scale, decay, d_min, curvature, e_min, e_span):
    """The value alone of :func:`_limit_pair` (its arithmetic only: no derivatives)."""
    d_lo, dc_lo, e_lo, d_hi, dc_hi, e_hi = _limit_margins(x, lo, hi, pct, scale, decay, d_min,
                                                          e_min, e_span)
    return (_yukawa_value_from(d_lo, dc_lo, e_lo, decay, d_min, curvature)
            + _yukawa_value_from(d_hi, dc_hi, e_hi, decay, d_min, curvature))


def _wrap(angle):
    """cost._wrap for a scalar: to (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def _flat_values(p, vx, vy, vz, ax, ay, az):
    """flatness._core for one point: speed, flight path, bank, load factor, thrust, and the
    quantities the Jacobian reuses."""
    g = p.g
    fz = az + g
    vh2 = vx * vx + vy * vy + _EPS_MPS * _EPS_MPS
    vh = math.sqrt(vh2)
    v = math.sqrt(vh2 + vz * vz)
    s = (vx * ax + vy * ay + vz * fz) / v
    q_h = (vx * ay - vy * ax) / vh
    q_u = (v * fz - vz * s) / vh
    n = math.sqrt(q_h * q_h + q_u * q_u) / g
    thrust = s / p.inv_m + p.hrsc * v * v + p.kw * n * n / (v * v)
    gamma = math.atan2(vz, vh)
    phi = math.atan2(q_h, q_u)
    return v, vh, gamma, phi, n, thrust, s, q_h, q_u, fz


def _flat_jacobian(p, vx, vy, vz, ax, ay, fz, v, vh, s, q_h, q_u, n, jv, ja):
    """The limited quantities' Jacobians for one point into ``jv``, ``ja`` (N_LIMITS, 3).

    Rows: speed, flight path, bank, load factor, thrust; ``jv`` w.r.t. velocity, ``ja`` w.r.t.
    acceleration. Divisions are done once as reciprocals (agrees with NumPy to a few ulps).
    """
    g = p.g
    kw = p.kw
    iv = 1.0 / v
    ih = 1.0 / vh
    v2 = v * v
    vh2 = vh * vh
    dvx, dvy, dvz = vx * iv, vy * iv, vz * iv                # dV/dvel
    dhx, dhy = vx * ih, vy * ih                              # dVh/dvel
    inv = 1.0 / (vh * v2)
    jv[0, 0], jv[0, 1], jv[0, 2] = dvx, dvy, dvz
    jv[1, 0], jv[1, 1], jv[1, 2] = -vz * vx * inv, -vz * vy * inv, vh2 * inv
    sv = s / v2
    dsx, dsy, dsz = ax * iv - sv * vx, ay * iv - sv * vy, fz * iv - sv * vz   # ds/dvel
    cr = q_h * vh / vh2
    dqh_vx, dqh_vy = ay * ih - cr * dhx, -ax * ih - cr * dhy  # dqh/dvel (z: 0)
    dqh_ax, dqh_ay = -vy * ih, vx * ih                       # dqh/dacc (z: 0)
    nm = q_u * vh / vh2
    dqu_vx = (fz * dvx - vz * dsx) * ih - nm * dhx
    dqu_vy = (fz * dvy - vz * dsy) * ih - nm * dhy
    dqu_vz = (fz * dvz - vz * dsz - s) * ih
    dqu_ax, dqu_ay, dqu_az = -vz * dvx * ih, -vz * dvy * ih, (v - vz * dvz) * ih
    lift2 = _maximum(q_h * q_h + q_u * q_u, 1e-300)
    igl = 1.0 / (g * math.sqrt(lift2))
    il2 = 1.0 / lift2
    jv[3, 0] = (q_h * dqh_vx + q_u * dqu_vx) * igl
    jv[3, 1] = (q_h * dqh_vy + q_u * dqu_vy) * igl
    jv[3, 2] = (q_u * dqu_vz) * igl
    ja[3, 0] = (q_h * dqh_ax + q_u * dqu_ax) * igl
    ja[3, 1] = (q_h * dqh_ay + q_u * dqu_ay) * igl
    ja[3, 2] = (q_u * dqu_az) * igl
    jv[2, 0] = (q_u * dqh_vx - q_h * dqu_vx) * il2
    jv[2, 1] = (q_u * dqh_vy - q_h * dqu_vy) * il2
    jv[2, 2] = (-q_h * dqu_vz) * il2
    ja[2, 0] = (q_u * dqh_ax - q_h * dqu_ax) * il2
    ja[2, 1] = (q_u * dqh_ay - q_h * dqu_ay) * il2
    ja[2, 2] = (-q_h * dqu_az) * il2
    dd_dspeed = 2.0 * p.hrsc * v - 2.0 * kw * n * n / (v2 * v)
    dd_dn = 2.0 * kw * n / v2
    m = 1.0 / p.inv_m
    jv[4, 0] = m * dsx + dd_dspeed * dvx + dd_dn * jv[3, 0]
    jv[4, 1] = m * dsy + dd_dspeed * dvy + dd_dn * jv[3, 1]
    jv[4, 2] = m * dsz + dd_dspeed * dvz + dd_dn * jv[3, 2]
    ja[4, 0] = m * dvx + dd_dn * ja[3, 0]
    ja[4, 1] = m * dvy + dd_dn * ja[3, 1]
    ja[4, 2] = m * dvz + dd_dn * ja[3, 2]
    for j in range(3):
        ja[0, j] = 0.0
        ja[1, j] = 0.0


def _quantities_kernel(p, vel, acc, jacobian, values, jv, ja, chi, dchi):
    """flatness.limited_quantities for rows (M, 3): values (M, N_LIMITS), air heading (M,)
    and, when ``jacobian``, the Jacobians (M, N_LIMITS, 3) and the heading's (M, 3)."""
    for r in range(vel.shape[0]):
        vx = vel[r, 0] - p.wind_x
        vy = vel[r, 1] - p.wind_y
        vz = vel[r, 2] - p.wind_z
        v, vh, gamma, phi, n, thrust, s, q_h, q_u, fz = _flat_values(p, vx, vy, vz, acc[r, 0],
                                                                      acc[r, 1], acc[r, 2])
        values[r, 0], values[r, 1], values[r, 2] = v, gamma, phi
        values[r, 3], values[r, 4] = n, thrust
        chi[r] = math.atan2(vy, vx)
        if jacobian:
            _flat_jacobian(p, vx, vy, vz, acc[r, 0], acc[r, 1], fz, v, vh, s, q_h, q_u, n,
                           jv[r], ja[r])
            vh2 = vh * vh
            dchi[r, 0], dchi[r, 1], dchi[r, 2] = -vy / vh2, vx / vh2, 0.0


def _limit_values(p, lim, v, gamma, phi, n, thrust, dy, d2y):
    """The limit penalties of one point (speed, flight path, bank, load factor, thrust): their
    sum; their slopes and curvatures into ``dy``, ``d2y`` (N_LIMITS,), unless both are None (the
    value alone, :func:`_limit_pair_value`: Numba compiles that case apart)."""
    a, alpha, dmin, curv = p.a_lim, p.alpha_lim, p.dmin_lim, p.curv_lim
    e_min, e_span = p.emin_lim, p.espan_lim
    total = 0.0
    q = 0
    for x in (v, gamma, phi, n, thrust):
        if dy is None:
            total += _limit_pair_value(x, lim[0, q], lim[1, q], lim[2, q], a, alpha, dmin, curv,
                                       e_min, e_span)
        else:
            y, dy[q], d2y[q] = _limit_pair(x, lim[0, q], lim[1, q], lim[2, q], a, alpha, dmin,
                                           curv, e_min, e_span)
            total += y
        q += 1
    return total


def _cost_value(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc):
    """The five weighted cost terms of one trajectory (N, 3), no derivatives."""
    inv_n = 1.0 / pos.shape[0]
    s_pos, s_vel = _tracking_sums(des_pos, des_vel, pos, vel)
    s_lim, s_obs, _, j_term = _penalty_sums_below(p, lim, centers, zone, pos, vel, acc, 0.0,
                                                  math.inf)
    j_pos = p.w_pos * inv_n * s_pos
    if p.w_side > 0.0:  # the side-of-passing term counts with the position term
        j_pos += p.w_side * inv_n * _side_sum(p, des_pos, pos)
    return (j_pos, p.w_speed * inv_n * s_vel, p.w_lim * inv_n * s_lim,
            p.w_obs * inv_n * s_obs, j_term)


def _side_hinge(p, des_pos, pos, s, k):
    """The side-of-passing hinge ``max(0, -(p_k - p_k^ref) . d_sk - a_s)`` (0 where inactive)."""
    d0 = p.side_dir[s, k, 0]
    d1 = p.side_dir[s, k, 1]
    d2 = p.side_dir[s, k, 2]
    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        return 0.0
    u = -((pos[k, 0] - des_pos[k, 0]) * d0 + (pos[k, 1] - des_pos[k, 1]) * d1
          + (pos[k, 2] - des_pos[k, 2]) * d2) - p.side_allow[s]
    return u if u > 0.0 else 0.0


def _side_sum(p, des_pos, pos):
    """Sum of the squared side-of-passing hinges over rows and grid points (unweighted)."""
    total = 0.0
    for s in range(p.side_dir.shape[0]):
        for k in range(pos.shape[0]):
            h = _side_hinge(p, des_pos, pos, s, k)
            total += h * h
    return total


def _side_curvature(p, des_pos, pos, cpos):
    """Add the side-of-passing term's Hessian in position, ``(2 w / N) d d^T`` on every
    point where a hinge is open (exact off its corner), to ``cpos`` (N, 3, 3)."""
    if p.w_side <= 0.0:
        return
    c = 2.0 * p.w_side / pos.shape[0]
    for s in range(p.side_dir.shape[0]):
        for k in range(pos.shape[0]):
            if _side_hinge(p, des_pos, pos, s, k) > 0.0:
                for a in range(3):
                    for b in range(3):
                        cpos[k, a, b] += c * p.side_dir[s, k, a] * p.side_dir[s, k, b]


def _tracking_errors(des_pos, des_vel, pos, vel, k):
    """Position and velocity errors from the reference at point ``k``: ``(e0, e1, e2, f0, f1,
    f2)``."""
    return (pos[k, 0] - des_pos[k, 0], pos[k, 1] - des_pos[k, 1], pos[k, 2] - des_pos[k, 2],
            vel[k, 0] - des_vel[k, 0], vel[k, 1] - des_vel[k, 1], vel[k, 2] - des_vel[k, 2])


def _tracking_sums(des_pos, des_vel, pos, vel):
    """Sums of squared position and velocity errors over the points."""
    s_pos = 0.0
    s_vel = 0.0
    for k in range(pos.shape[0]):
        e0, e1, e2, f0, f1, f2 = _tracking_errors(des_pos, des_vel, pos, vel, k)
        s_pos += e0 * e0 + e1 * e1 + e2 * e2
        s_vel += f0 * f0 + f1 * f1 + f2 * f2
    return s_pos, s_vel


def _penalty_sums_below(p, lim, centers, zone, pos, vel, acc, base, bound):
    """Sums of the limit and obstacle penalties over the points, and the weighted terminal
    term: ``(s_lim, s_obs, finished, j_term)``.

    Every penalty is positive, so once ``base`` plus the weighted running sums exceeds
    ``bound`` (checked every 8 points) the total cannot end below it: the partial sums are
    returned with ``finished`` False and no terminal term.
    """
    n_pts = pos.shape[0]
    n_obs = centers.shape[0]
    inv_n = 1.0 / n_pts
    a_o, alpha_o, dmin_o, curv_o = p.a_obs, p.alpha_obs, p.dmin_obs, p.curv_obs
    s_lim = 0.0
    s_obs = 0.0
    gamma = 0.0
    vx = vy = 0.0
    for k in range(n_pts):
        if k % 8 == 7 and base + (p.w_lim * s_lim + p.w_obs * s_obs) * inv_n > bound:
            return s_lim, s_obs, False, 0.0
        vx = vel[k, 0] - p.wind_x  # the air velocity
        vy = vel[k, 1] - p.wind_y
        vz = vel[k, 2] - p.wind_z
        v, _, gamma, phi, n, thrust, _, _, _, _ = _flat_values(p, vx, vy, vz, acc[k, 0],
                                                               acc[k, 1], acc[k, 2])
        s_lim += _limit_values(p, lim, v, gamma, phi, n, thrust, None, None)  # values only
        for o in range(n_obs):
            r0 = pos[k, 0] - centers[o, k, 0]
            r1 = pos[k, 1] - centers[o, k, 1]
            r2 = pos[k, 2] - centers[o, k, 2]
            gap = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) - zone[o, k]
            if gap <= p.cut_obs:  # beyond it the penalty is below 1e-30
                s_obs += _yukawa_value(gap, a_o, alpha_o, dmin_o, curv_o)
    dh = _wrap(p.head_d - math.atan2(vy, vx))
    dg = p.gamma_d - gamma
    return s_lim, s_obs, True, p.w_head * dh * dh + p.w_fpa * dg * dg


def _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, mode,
               gp, gv, ga, jvs, jas, wlim, wobs, wtan, robs, scratch):
    """Cost of one trajectory on grid points 1..N (arrays (N, 3)).

    ``centers`` (K, N, 3) are the obstacles' predicted centres and ``zone`` (K, N) the radius
    the cost keeps clear of at each point (protection radius, uncertainty margin and buffer).
    ``mode`` 0: value only; 1: also the gradients into ``gp``, ``gv``, ``ga`` (N, 3); 2: also the
    per-point Gauss-Newton pieces for :func:`_gn_hessian`: Jacobians ``jvs``, ``jas`` (N, N_LIMITS,
    3), limit curvatures ``wlim`` (N, N_LIMITS), obstacle curvatures ``wobs`` (K, N), the obstacles'
    ``w Y'(d) / dist`` (K, N, the curvature across the direction) and unit directions ``robs``
    (K, N, 3). ``scratch`` holds the per-point buffers (:func:`_cost_scratch`; the solver
    allocates them once per solve, not once per evaluation). Returns the five weighted terms
    and the terminal (dh, dg, d_chi (3,), d_gamma (3,)), the last two views of ``scratch``.
    """
    n_pts = pos.shape[0]
    n_obs = centers.shape[0]
    inv_n = 1.0 / n_pts
    dy, d2y, jv, ja, dchi, dgam = scratch
    s_pos = 0.0
    s_vel = 0.0
    s_lim = 0.0
    s_obs = 0.0
    s_side = 0.0
    c_pos = 2.0 * p.w_pos * inv_n
    c_vel = 2.0 * p.w_speed * inv_n
    c_lim = p.w_lim * inv_n
    c_obs = p.w_obs * inv_n
    chi_n = 0.0
    gamma_n = 0.0
    for j in range(3):
        dchi[j] = 0.0
        dgam[j] = 0.0
    for k in range(n_pts):
        e0, e1, e2, f0, f1, f2 = _tracking_errors(des_pos, des_vel, pos, vel, k)
        s_pos += e0 * e0 + e1 * e1 + e2 * e2
        s_vel += f0 * f0 + f1 * f1 + f2 * f2
        vx = vel[k, 0] - p.wind_x  # the air velocity: limits and terminal angles
        vy = vel[k, 1] - p.wind_y
        vz = vel[k, 2] - p.wind_z
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        v, vh, gamma, phi, n, thrust, s, q_h, q_u, fz = _flat_values(p, vx, vy, vz, ax, ay, az)
        s_lim += _limit_values(p, lim, v, gamma, phi, n, thrust, dy, d2y)
        if mode >= 1:
            _flat_jacobian(p, vx, vy, vz, ax, ay, fz, v, vh, s, q_h, q_u, n, jv, ja)
            gp[k, 0] = c_pos * e0
            gp[k, 1] = c_pos * e1
            gp[k, 2] = c_pos * e2
            for j in range(3):
                acc_v = 0.0
                acc_a = 0.0
                for q in range(N_LIMITS):
                    w = c_lim * dy[q]
                    acc_v += w * jv[q, j]
                    acc_a += w * ja[q, j]
                gv[k, j] = acc_v
                ga[k, j] = acc_a
            gv[k, 0] += c_vel * f0
            gv[k, 1] += c_vel * f1
            gv[k, 2] += c_vel * f2
            if mode == 2:
                for q in range(N_LIMITS):
                    wlim[k, q] = c_lim * d2y[q]
                    for j in range(3):
                        jvs[k, q, j] = jv[q, j]
                        jas[k, q, j] = ja[q, j]
            if k == n_pts - 1:
                vh2 = vh * vh
                dchi[0] = -vy / vh2
                dchi[1] = vx / vh2
                dchi[2] = 0.0
                for j in range(3):
                    dgam[j] = jv[1, j]
        for o in range(n_obs):
            r0 = pos[k, 0] - centers[o, k, 0]
            r1 = pos[k, 1] - centers[o, k, 1]
            r2 = pos[k, 2] - centers[o, k, 2]
            dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if dist - zone[o, k] > p.cut_obs:  # the penalty is below 1e-30 there
                if mode == 2:
                    wobs[o, k] = 0.0
                    wtan[o, k] = 0.0
                    robs[o, k, 0] = 0.0
                    robs[o, k, 1] = 0.0
                    robs[o, k, 2] = 0.0
                continue
            y_o, s_o, c_o = _yukawa(dist - zone[o, k], p.a_obs, p.alpha_obs, p.dmin_obs,
                                    p.curv_obs)
            s_obs += y_o
            if mode >= 1:
                w = c_obs * s_o / _maximum(dist, 1e-9)
                gp[k, 0] += w * r0
                gp[k, 1] += w * r1
                gp[k, 2] += w * r2
                if mode == 2:
                    inv_d = 1.0 / _maximum(dist, 1e-9)
                    wobs[o, k] = c_obs * c_o
                    wtan[o, k] = c_obs * s_o * inv_d
                    robs[o, k, 0] = r0 * inv_d
                    robs[o, k, 1] = r1 * inv_d
                    robs[o, k, 2] = r2 * inv_d
        if p.w_side > 0.0:  # the side-of-passing hinges at this point
            for q in range(p.side_dir.shape[0]):
                h_q = _side_hinge(p, des_pos, pos, q, k)
                if h_q > 0.0:
                    s_side += h_q * h_q
                    if mode >= 1:
                        w = -2.0 * p.w_side * inv_n * h_q
                        gp[k, 0] += w * p.side_dir[q, k, 0]
                        gp[k, 1] += w * p.side_dir[q, k, 1]
                        gp[k, 2] += w * p.side_dir[q, k, 2]
        if k == n_pts - 1:
            chi_n = math.atan2(vy, vx)
            gamma_n = gamma
    dh = _wrap(p.head_d - chi_n)
    dg = p.gamma_d - gamma_n
    j_term = p.w_head * dh * dh + p.w_fpa * dg * dg
    if mode >= 1:
        wh = -2.0 * p.w_head * dh
        wf = -2.0 * p.w_fpa * dg
        for j in range(3):
            gv[n_pts - 1, j] += wh * dchi[j]
            gv[n_pts - 1, j] += wf * dgam[j]
    terms = (p.w_pos * inv_n * s_pos + p.w_side * inv_n * s_side, p.w_speed * inv_n * s_vel,
             c_lim * s_lim, c_obs * s_obs, j_term)
    return terms, dh, dg, dchi, dgam


def _cost_scratch():
    """The per-point buffers of :func:`_cost_eval`: ``dy``, ``d2y`` (N_LIMITS,), ``jv``, ``ja``
    (N_LIMITS, 3), ``dchi``, ``dgam`` (3,)."""
    return (np.empty(N_LIMITS), np.empty(N_LIMITS), np.empty((N_LIMITS, 3)),
            np.empty((N_LIMITS, 3)), np.zeros(3), np.zeros(3))


def _vg_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, gp, gv, ga):
    dummy3 = np.empty((0, 0, 0))
    dummy2 = np.empty((0, 0))
    terms, _, _, _, _ = _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, 1,
                                   gp, gv, ga, dummy3, dummy3, dummy2, dummy2, dummy2, dummy3,
                                   _cost_scratch())
    return _total(terms)


def _batch_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, out):
    """Terms (B, N_TERMS) of a batch (B, N, 3) into ``out``."""
    for b in range(pos.shape[0]):
        terms = _cost_value(p, lim, des_pos, des_vel, centers, zone, pos[b], vel[b], acc[b])
        for t in range(N_TERMS):
            out[b, t] = terms[t]


def _safety_kernel(p, lim, centers, radii, pos, vel, acc, tol):
    """:meth:`CostProblem.safety`: the smallest margin outside the zones ``radii`` (K, N) and
    whether the limits hold.

    The margin is swept between grid points: within each step the relative position and the
    radius are taken linear in time, so a small zone closing fast cannot pass between two
    points unseen. (The grid points' own distances are computed as they are, so a closest
    approach at a grid point gives the same margin to the last bit.)
    """
    within = True
    for k in range(pos.shape[0]):
        v, _, gamma, phi, n, thrust, _, _, _, _ = _flat_values(
            p, vel[k, 0] - p.wind_x, vel[k, 1] - p.wind_y, vel[k, 2] - p.wind_z,
            acc[k, 0], acc[k, 1], acc[k, 2])
        q = 0
        for value in (v, gamma, phi, n, thrust):
            if not (value >= lim[0, q] - tol[q] and value <= lim[1, q] + tol[q]):
                within = False
            q += 1
        if not within:
            break
    margin = math.inf
    for o in range(centers.shape[0]):
        a0 = a1 = a2 = 0.0
        for k in range(pos.shape[0]):
            r0 = pos[k, 0] - centers[o, k, 0]
            r1 = pos[k, 1] - centers[o, k, 1]
            r2 = pos[k, 2] - centers[o, k, 2]
            margin = _minimum(margin, math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) - radii[o, k])
            if k > 0:
                # the step from the previous point: its nearest point to the zone's centre,
                # when that is strictly inside the step (else an end point decides)
                d0, d1, d2 = r0 - a0, r1 - a1, r2 - a2
                ad = a0 * d0 + a1 * d1 + a2 * d2
                dd = d0 * d0 + d1 * d1 + d2 * d2
                if ad < 0.0 and -ad < dd:
                    s = -ad / dd
                    c0, c1, c2 = a0 + s * d0, a1 + s * d1, a2 + s * d2
                    margin = _minimum(margin, math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
                                      - (radii[o, k - 1] + s * (radii[o, k] - radii[o, k - 1])))
            a0, a1, a2 = r0, r1, r2
    return margin, within


def _argmin_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, tie):
    """:meth:`CostProblem.argmin` of a batch given points first, (N, B, 3): branch and bound.

    (Points first is the layout of the planner's one matrix product for all seeds; each
    trajectory is copied to a contiguous (N, 3) buffer when it is scored.)
    The tracking terms of all trajectories come first (cheap); they bound each total from
    below, so trajectories are then completed in order of that bound, skipped once it passes
    the least total found (plus the tie tolerance), and dropped as soon as their running
    penalties do. Costs within ``tie (1 + best)`` of the least are ties, won by the lowest
    index; non-finite totals never win (index 0 if none is finite).
    """
    n = pos.shape[1]
    n_pts = pos.shape[0]
    inv_n = 1.0 / n_pts
    tracking = np.empty(n)
    bp = np.empty((n_pts, 3))
    bv = np.empty((n_pts, 3))
    ba = np.empty((n_pts, 3))
    for b in range(n):
        _take(pos, b, bp)
        _take(vel, b, bv)
        s_pos, s_vel = _tracking_sums(des_pos, des_vel, bp, bv)
        tracking[b] = p.w_pos * inv_n * s_pos + p.w_speed * inv_n * s_vel
        if p.w_side > 0.0:  # the side term counts with the position term (a bound as well)
            tracking[b] += p.w_side * inv_n * _side_sum(p, des_pos, bp)
    total = np.full(n, np.inf)
    best = math.inf
    taken = np.zeros(n, dtype=np.bool_)
    for _ in range(n):
        # the next by its lower bound: a selection, not a sort (it usually stops after a few,
        # and Numba's argsort compiles a quicksort, about 1.4 s of the first run)
        b = -1
        for c in range(n):
            if not taken[c] and (b < 0 or tracking[c] < tracking[b]):
                b = c
        taken[b] = True
        bound = best + tie * (1.0 + best)
        if tracking[b] > bound:
            break  # in order: no later one can win either
        _take(pos, b, bp)
        _take(vel, b, bv)
        _take(acc, b, ba)
        s_lim, s_obs, finished, j_term = _penalty_sums_below(p, lim, centers, zone, bp, bv, ba,
                                                             tracking[b], bound)
        if not finished:
            continue
        j = tracking[b] + p.w_lim * inv_n * s_lim
        j += p.w_obs * inv_n * s_obs
        j += j_term
        if math.isfinite(j):
            total[b] = j
            if j < best:
                best = j
    threshold = best + tie * (1.0 + best)
    for b in range(n):
        if total[b] <= threshold:
            return b
    return 0


def _take(x, b, out):
    """``out[:] = x[:, b]`` for ``x`` (N, B, 3)."""
    for k in range(x.shape[0]):
        out[k, 0] = x[k, b, 0]
        out[k, 1] = x[k, b, 1]
        out[k, 2] = x[k, b, 2]


def _samples(z, pos_ic, vel_ic, acc_ic, pf, vf, af, pos, vel, acc):
    """Grid samples ``X_ic + X_free @ z`` of position, velocity and acceleration."""
    n_free = z.shape[0]
    for k in range(pos_ic.shape[0]):
        for j in range(3):
            sp = pos_ic[k, j]
            sv = vel_ic[k, j]
            sa = acc_ic[k, j]
            for i in range(n_free):
                sp += pf[k, i] * z[i, j]
                sv += vf[k, i] * z[i, j]
                sa += af[k, i] * z[i, j]
            pos[k, j] = sp
            vel[k, j] = sv
            acc[k, j] = sa


def _free_gradient(pf, vf, af, gp, gv, ga, gz):
    """Chain rule to the free coefficients: ``P^T gp + V^T gv + A^T ga`` (n_free, 3)."""
    n_free = gz.shape[0]
    for i in range(n_free):
        for j in range(3):
            gz[i, j] = 0.0
    for k in range(pf.shape[0]):
        for i in range(n_free):
            p_ki, v_ki, a_ki = pf[k, i], vf[k, i], af[k, i]
            for j in range(3):
                gz[i, j] += p_ki * gp[k, j] + v_ki * gv[k, j] + a_ki * ga[k, j]


def _penalty_hessian(h_track, pf_t, pf, vf, af, spans, jvs, jas, wlim, cpos, cterm, h, buf,
                     gbuf):
    """solver._gradient_and_hessian's model Hessian (nz, nz), ``z`` flattened row-major.

    ``h_track`` + limits ``sum w J J^T`` (Gauss-Newton) + obstacles ``sum_n P_ni P_nj C_n``
    (exact in position, ``cpos`` (N, 3, 3)) + the terminal curvature ``cterm`` (3, 3) on the
    last velocity. Both sums are BLAS products: the limit rows of each run of grid points
    with the same B-spline support (``spans`` rows ``[k0, k1, first, count]``, see
    :func:`support_spans`) touch only ``3 count`` coefficients, so each run is one small
    ``U^T U``; the obstacles are six weighted Grams ``P^T diag(C_ab) P``. ``buf`` is a flat
    scratch array for the rows and ``gbuf`` one for the products (:func:`_lm_workspace`:
    ``np.dot`` into it, the same BLAS call as allocating the product, without the
    allocation).
    """
    n_free = pf.shape[1]
    nz = 3 * n_free
    n_pts = pf.shape[0]
    for r in range(nz):
        for c in range(nz):
            h[r, c] = h_track[r, c]
    for s in range(spans.shape[0]):
        k0, k1, a0, na = spans[s, 0], spans[s, 1], spans[s, 2], spans[s, 3]
        m = 3 * na
        n_rows = N_LIMITS * (k1 - k0)
        u = buf[:n_rows * m].reshape((n_rows, m))
        row = 0
        for k in range(k0, k1):
            for q in range(N_LIMITS):
                sw = math.sqrt(wlim[k, q])  # Y'' > 0: the Yukawa and its continuation are convex
                for i in range(na):
                    bv = vf[k, a0 + i] * sw
                    ba = af[k, a0 + i] * sw
                    for j in range(3):
                        u[row, 3 * i + j] = jvs[k, q, j] * bv + jas[k, q, j] * ba
                row += 1
        g = np.dot(u.T, u, gbuf[:m * m].reshape((m, m)))
        base = 3 * a0
        for r in range(m):
            for c in range(m):
                h[base + r, base + c] += g[r, c]
    curved = False  # (np.any(cpos != 0.0) without an array)
    for k in range(n_pts):
        for a in range(3):
            for b in range(3):
                if cpos[k, a, b] != 0.0:
                    curved = True
    if curved:
        wp = buf[:n_pts * n_free].reshape((n_pts, n_free))
        for a in range(3):
            for b in range(a, 3):
                for k in range(n_pts):
                    c_ab = cpos[k, a, b]
                    for i in range(n_free):
                        wp[k, i] = pf[k, i] * c_ab
                g = np.dot(pf_t, wp, gbuf[:n_free * n_free].reshape((n_free, n_free)))
                for i in range(n_free):
                    for i2 in range(n_free):
                        h[3 * i + a, 3 * i2 + b] += g[i, i2]
                        if b != a:
                            h[3 * i + b, 3 * i2 + a] += g[i, i2]
    last = n_pts - 1
    for i in range(n_free):
        for i2 in range(n_free):
            vv = vf[last, i] * vf[last, i2]
            for j in range(3):
                for j2 in range(3):
                    h[3 * i + j, 3 * i2 + j2] += vv * cterm[j, j2]


def _cholesky_solve(h, b, work, x):
    """Solve ``h x = b`` for symmetric positive definite ``h``; False if not positive."""
    nz = h.shape[0]
    for r in range(nz):
        for c in range(nz):
            work[r, c] = h[r, c]
    for j in range(nz):
        d = work[j, j]
        for m in range(j):
            d -= work[j, m] * work[j, m]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        work[j, j] = d
        for r in range(j + 1, nz):
            s = work[r, j]
            for m in range(j):
                s -= work[r, m] * work[j, m]
            work[r, j] = s / d
    for r in range(nz):
        s = b[r]
        for m in range(r):
            s -= work[r, m] * x[m]
        x[r] = s / work[r, r]
    for r in range(nz - 1, -1, -1):
        s = x[r]
        for m in range(r + 1, nz):
            s -= work[m, r] * x[m]
        x[r] = s / work[r, r]
    return True


def _curvature(p, n_obs, wobs, wtan, robs, dchi, dgam, cpos, cterm):
    """cost.CurvatureTerms' obstacle Hessian in position (N, 3, 3) and terminal (3, 3)."""
    n_pts = cpos.shape[0]
    for k in range(n_pts):
        for a in range(3):
            for b in range(3):
                cpos[k, a, b] = 0.0
        for o in range(n_obs):
            w = wobs[o, k] - wtan[o, k]
            for a in range(3):
                for b in range(3):
                    cpos[k, a, b] += w * robs[o, k, a] * robs[o, k, b]
            for a in range(3):
                cpos[k, a, a] += wtan[o, k]
    wh = 2.0 * p.w_head
    wf = 2.0 * p.w_fpa
    for a in range(3):
        for b in range(3):
            cterm[a, b] = wh * dchi[a] * dchi[b] + wf * dgam[a] * dgam[b]


def _vgc_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, gp, gv, ga, jvs, jas,
                wlim, cpos, cterm):
    """Value, gradients and Gauss-Newton curvature (CostProblem.value_gradient_curvature)."""
    n_obs = centers.shape[0]
    n_pts = pos.shape[0]
    wobs = np.empty((n_obs, n_pts))
    wtan = np.empty((n_obs, n_pts))
    robs = np.empty((n_obs, n_pts, 3))
    terms, _, _, dchi, dgam = _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc,
                                         2, gp, gv, ga, jvs, jas, wlim, wobs, wtan, robs,
                                         _cost_scratch())
    _curvature(p, n_obs, wobs, wtan, robs, dchi, dgam, cpos, cterm)
    _side_curvature(p, des_pos, pos, cpos)
    return _total(terms)


def _total(terms):
    """The cost: ``terms[0] + terms[1] + ...``, summed in that order (N_TERMS terms)."""
    total = terms[0]
    for t in range(1, N_TERMS):
        total += terms[t]
    return total


def _finite_total(first, terms):
    """``first + terms[1] + ...``, summed in that order (inf when not finite): a trial step's
    total, with ``first`` the position term (or that term with the side term), the same order
    on every path so that the solve's path does not depend on which ran."""
    total = first
    for t in range(1, N_TERMS):
        total += terms[t]
    return total if math.isfinite(total) else math.inf


def _lm_workspace(n_pts, n_free, n_obs, spans):
    """The scratch arrays of one solve (:func:`_lm_kernel`), allocated once per call instead
    of once per iteration: the per-point pieces of the cost's derivatives (``gp``, ``gv``,
    ``ga`` (N, 3), ``jvs``, ``jas`` (N, N_LIMITS, 3), ``wlim`` (N, N_LIMITS), ``wobs``,
    ``wtan`` (K, N), ``robs`` (K, N, 3)), the curvatures ``cpos`` (N, 3, 3) and ``cterm``
    (3, 3), the free gradient (n_free, 3), the flat buffers the Hessian's rows and products
    are built in (:func:`_penalty_hessian`) and the cost's per-point buffers
    (:func:`_cost_scratch`)."""
    rows = 0
    squares = n_free * n_free  # (the obstacles' Grams)
    for s in range(spans.shape[0]):
        rows = max(rows, 15 * (spans[s, 1] - spans[s, 0]) * spans[s, 3])
        squares = max(squares, 9 * spans[s, 3] * spans[s, 3])
    rows = max(rows, n_pts * n_free)  # (the obstacles' weighted rows)
    return (np.empty((n_pts, 3)), np.empty((n_pts, 3)), np.empty((n_pts, 3)),
            np.empty((n_pts, N_LIMITS, 3)), np.empty((n_pts, N_LIMITS, 3)),
            np.empty((n_pts, N_LIMITS)),
            np.empty((n_obs, n_pts)), np.empty((n_obs, n_pts)), np.empty((n_obs, n_pts, 3)),
            np.empty((n_pts, 3, 3)), np.empty((3, 3)), np.empty((n_free, 3)), np.empty(rows),
            np.empty(squares), _cost_scratch())


def _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p, lim,
                         des_pos, des_vel, centers, zone, hessian, g, h, pos, vel, acc,
                         sampled, work, f, tol):
    """solver._gradient_and_hessian at ``z`` (n_free, 3): the cost terms, their sum and the
    gradient ``g`` (nz,) and (with ``hessian``) model Hessian ``h`` (nz, nz). ``pos``, ``vel``,
    ``acc`` (N, 3) receive the samples of ``z``; with ``sampled`` they hold them already.
    ``work`` holds the scratch arrays (:func:`_lm_workspace`).

    With a finite ``f`` (the current cost of a solve) the point is a trial step: ``g`` and
    ``h`` are written only if it is accepted and the solve goes on (it decreases the cost by
    more than ``tol``), and its total is summed as :func:`_cost_value` sums it (the side term
    in that order), so that the solve's path does not depend on which evaluation ran.

    Returns ``(terms, total, trial_total, written)``: the five terms, their sum, the trial's
    total (non-finite as inf) and whether ``g`` and ``h`` were written.
    """
    gp, gv, ga, jvs, jas, wlim, wobs, wtan, robs, cpos, cterm, gz, buf, gbuf, scratch = work
    if not sampled:
        _samples(z, pos_ic, vel_ic, acc_ic, pf, vf, af, pos, vel, acc)
    terms, _, _, dchi, dgam = _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel,
                                         acc, 2 if hessian else 1, gp, gv, ga, jvs, jas, wlim,
                                         wobs, wtan, robs, scratch)
    total = _total(terms)
    trial = math.isfinite(f)
    j_pos = terms[0]
    if trial and p.w_side > 0.0:
        n_pts = pos.shape[0]
        s_pos, _ = _tracking_sums(des_pos, des_vel, pos, vel)
        j_pos = p.w_pos * (1.0 / n_pts) * s_pos
        j_pos += p.w_side * (1.0 / n_pts) * _side_sum(p, des_pos, pos)
    f_new = _finite_total(j_pos, terms)
    written = True
    if trial:
        written = math.isfinite(f_new) and f - f_new > tol
    if written:  # the gradient and model Hessian from the pieces
        _free_gradient(pf, vf, af, gp, gv, ga, gz)
        for i in range(gz.shape[0]):
            for j in range(3):
                g[3 * i + j] = gz[i, j]
        if hessian:
            _curvature(p, wobs.shape[0], wobs, wtan, robs, dchi, dgam, cpos, cterm)
            _side_curvature(p, des_pos, pos, cpos)
            _penalty_hessian(h_track, pf_t, pf, vf, af, spans, jvs, jas, wlim, cpos, cterm, h,
                             buf, gbuf)
    return (j_pos, terms[1], terms[2], terms[3], terms[4]), terms, total, f_new, written


def _lm_kernel(z, g, h, st, tm, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p,
               lim, des_pos, des_vel, centers, zone, n_steps, max_iterations, rel_tol):
    """Up to ``n_steps`` iterations of solver.levenberg_marquardt, state carried in arrays.

    ``z`` (n_free, 3), ``g`` (nz,), ``h`` (nz, nz), ``tm`` (N_TERMS,) hold the current point, its
    gradient, model Hessian and cost terms; ``st`` is a one-element array of dtype
    :data:`LM_STATE` (cost, mu, nu, iterations, status, initialised). Initialised: 0 no,
    1 yes, 2 no but ``h`` holds the model Hessian to start
    with, 3 yes and still on that model (replaced by the model at ``z`` if its step fails).
    Status: 0 running, 1 stationary point, 2 relative decrease below tolerance, 3 no decrease
    possible, 4 predicted decrease below tolerance (all "optimal"); the caller reports
    "iteration-limit" or "time-limit" when still 0.

    A trial step whose predicted decrease is above the tolerance is evaluated with its
    derivatives at once (accepted, it is the next point, and the solve goes on unless its
    decrease is below the tolerance); one below it, which ends the solve once accepted, by
    its value alone.
    """
    n_free = z.shape[0]
    nz = 3 * n_free
    n_pts = pos_ic.shape[0]
    # the flags of _lm_gradient_hessian as run-time booleans: called with the constants True
    # and False, Numba compiles it (the largest function here) once per combination; always
    # True whatever the sizes (n_pts >= 0), but not a constant to the compiler
    yes = n_pts >= 0
    no = not yes
    inf = math.inf
    pos = np.empty((n_pts, 3))
    vel = np.empty((n_pts, 3))
    acc = np.empty((n_pts, 3))
    work = _lm_workspace(n_pts, n_free, centers.shape[0], spans)
    if st[0].initialised == 0 or st[0].initialised == 2:  # start (2: model Hessian given in h)
        _, terms, total, _, _ = _lm_gradient_hessian(
            z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p, lim, des_pos,
            des_vel, centers, zone, st[0].initialised == 0, g, h, pos, vel, acc, no, work, inf,
            0.0)
        for t in range(N_TERMS):
            tm[t] = terms[t]
        st[0].cost = total
        st[0].mu = 1.0  # start half-damped: seeds are often far from the optimum
        st[0].nu = 2.0
        st[0].iterations = 0
        st[0].status = 0
        st[0].initialised = 3 if st[0].initialised == 2 else 1  # 3: running on the given model
    f, mu, nu, it = st[0].cost, st[0].mu, st[0].nu, st[0].iterations
    status = 0
    a = np.empty((nz, nz))
    work_c = np.empty((nz, nz))
    rhs = np.empty(nz)
    step = np.empty(nz)
    hs = np.empty(nz)
    zt = np.empty((n_free, 3))
    done = 0
    while it < max_iterations and done < n_steps:
        done += 1
        it += 1
        for r in range(nz):
            rhs[r] = -g[r]
            for c in range(nz):
                a[r, c] = h[r, c] + mu * h_track[r, c]
        model_at_z = False  # replace the given model by the one at z (then try again)
        if not _cholesky_solve(a, rhs, work_c, step):
            if st[0].initialised != 3:
                mu, nu = mu * nu, nu * 2.0
                continue
            model_at_z = True  # the given model does not fit here
        else:
            gs = 0.0
            shs = 0.0
            for r in range(nz):
                acc_r = 0.0
                for c in range(nz):
                    acc_r += h[r, c] * step[c]
                hs[r] = acc_r
                gs += g[r] * step[r]
                shs += step[r] * acc_r
            predicted = -(gs + 0.5 * shs)
            if not (math.isfinite(predicted) and predicted > 0.0):
                status = 1
                break
            tol = rel_tol * (1.0 + abs(f))
            if mu <= 1.0 and predicted <= tol:
                status = 4
                break
            for i in range(n_free):
                for j in range(3):
                    zt[i, j] = z[i, j] + step[3 * i + j]
            _samples(zt, pos_ic, vel_ic, acc_ic, pf, vf, af, pos, vel, acc)
            if predicted <= tol:  # accepted, this step ends the solve: its value suffices
                value = _cost_value(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc)
                f_new = _finite_total(value[0], value)
                terms = value
                total = f_new
                written = False
            else:  # (pos, vel, acc hold the samples of zt)
                value, terms, total, f_new, written = _lm_gradient_hessian(
                    zt, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p, lim,
                    des_pos, des_vel, centers, zone, yes, g, h, pos, vel, acc, yes, work, f,
                    tol)
            actual = f - f_new
            if math.isfinite(f_new) and actual > 0.0:
                for i in range(n_free):
                    for j in range(3):
                        z[i, j] = zt[i, j]
                if not written:  # (converged)
                    for t in range(N_TERMS):
                        tm[t] = value[t]
                    f = f_new
                    status = 2
                    break
                for t in range(N_TERMS):
                    tm[t] = terms[t]
                f = total
                st[0].initialised = 1
                rho = actual / predicted
                t = 2.0 * rho - 1.0
                mu *= max(1.0 / 3.0, 1.0 - t * t * t)
                nu = 2.0
            elif st[0].initialised == 3:  # rejected on the given model: the model at z
                model_at_z = True
            else:
                mu, nu = mu * nu, nu * 2.0
                if mu > 1e12:
                    status = 3
                    break
        if model_at_z:
            _, terms, total, _, _ = _lm_gradient_hessian(
                z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p, lim, des_pos,
                des_vel, centers, zone, yes, g, h, pos, vel, acc, no, work, inf, 0.0)
            for t in range(N_TERMS):
                tm[t] = terms[t]
            f = total
            st[0].initialised = 1
    st[0].cost = f
    st[0].mu = mu
    st[0].nu = nu
    st[0].iterations = it
    st[0].status = status


def _gradient_at(t, k, fm, f0, fp):
    """``np.gradient(f, t)[k]`` from the values ``fm, f0, fp`` at samples ``k - 1, k, k + 1``
    (clipped to the ends): NumPy's formulas, second order inside, first order at the ends,
    with NumPy's arithmetic element by element."""
    n = t.shape[0]
    km = k - 1 if k > 0 else 0
    kp = k + 1 if k < n - 1 else n - 1
    hs = t[k] - t[km]  # the step back (0 at the first sample)
    hd = t[kp] - t[k]  # the step forward (0 at the last)
    if k > 0 and k < n - 1:
        return (hs * hs * fp + (hd * hd - hs * hs) * f0 - hd * hd * fm) / (hs * hd * (hs + hd))
    if k == 0:
        return (fp - f0) / (hd if hd > 0 else 1.0)
    return (f0 - fm) / (hs if hs > 0 else 1.0)


def _derivative_at_kernel(t, f, rows, k, out):
    """rules.compliance._derivative_at: ``np.gradient(f, t, axis=1)[rows, k]`` of ``f``
    (M, N, 3) at one sample per row into ``out`` (len(rows), 3) (:func:`_gradient_at`)."""
    n = t.shape[0]
    for i in range(rows.shape[0]):
        r = rows[i]
        kk = k[i]
        km = kk - 1 if kk > 0 else 0
        kp = kk + 1 if kk < n - 1 else n - 1
        for j in range(3):
            out[i, j] = _gradient_at(t, kk, f[r, km, j], f[r, kk, j], f[r, kp, j])


def _pass_sides_kernel(t, own, other, direction, index, distance, lateral):
    """rules.compliance.pass_sides of the relative trajectories ``own[b] - other[k]`` (own
    (B, N, 3), other (K, N, 3)): for each pair the sample of the closest approach
    ``index`` (B, K), the distance there ``distance`` (m) and ``lateral`` (m), the signed
    miss ``cross_z(u, r) / |u_h|`` with ``u`` the relative velocity there (NumPy's
    ``np.gradient`` formulas at that sample: second order inside, first order at the ends)
    or, when ``direction`` (3,) is not empty, that fixed direction; 0 where ``u`` has no
    horizontal part.

    The arithmetic of the NumPy version it replaced element by element (the squared
    distance summed as ``np.einsum`` sums three components, ``(x^2 + z^2) + y^2``; the
    first of equal minima; NaN wins as in ``np.argmin``), so that the sides and distances
    are the same to the last bit (``tests/reference_impl.py`` keeps that version).
    """
    n = t.shape[0]
    fixed = direction.shape[0] == 3
    for b in range(own.shape[0]):
        for q in range(other.shape[0]):
            k = 0
            best = math.inf
            for i in range(n):
                r0 = own[b, i, 0] - other[q, i, 0]
                r1 = own[b, i, 1] - other[q, i, 1]
                r2 = own[b, i, 2] - other[q, i, 2]
                d2 = (r0 * r0 + r2 * r2) + r1 * r1  # (the order of np.einsum's SIMD loop)
                if d2 != d2:  # (np.argmin: the first NaN)
                    k = i
                    best = d2
                    break
                if i == 0 or d2 < best:
                    k = i
                    best = d2
            r0 = own[b, k, 0] - other[q, k, 0]
            r1 = own[b, k, 1] - other[q, k, 1]
            if fixed:
                u0, u1 = direction[0], direction[1]
            else:
                km = k - 1 if k > 0 else 0
                kp = k + 1 if k < n - 1 else n - 1
                u0 = _gradient_at(t, k, own[b, km, 0] - other[q, km, 0], r0,
                                  own[b, kp, 0] - other[q, kp, 0])
                u1 = _gradient_at(t, k, own[b, km, 1] - other[q, km, 1], r1,
                                  own[b, kp, 1] - other[q, kp, 1])
            h = math.hypot(u0, u1)
            index[b, q] = k
            distance[b, q] = math.sqrt(best)
            lateral[b, q] = (u0 * r1 - u1 * r0) / h if h > 1e-12 else 0.0


# Kernel bodies in dependency order (callees first), compiled in this order.
_KERNELS = ("_maximum", "_minimum", "_clip", "_rates", "_derivative", "_flat_point_trig",
            "_flat_point", "_protect_sc", "_protect_trig", "_protect_in", "_protect", "_rk4_step",
            "_simulate_kernel", "_segment_kernel", "_yukawa_slope", "_yukawa_value_from",
            "_yukawa_from", "_yukawa", "_yukawa_value", "_limit_margins", "_limit_pair",
            "_limit_pair_value", "_wrap", "_flat_values", "_flat_jacobian", "_quantities_kernel",
            "_limit_values",
            "_tracking_errors", "_tracking_sums", "_penalty_sums_below", "_side_hinge",
            "_side_sum", "_side_curvature",
            "_cost_value", "_cost_scratch", "_cost_eval", "_vg_kernel", "_batch_kernel",
            "_safety_kernel", "_take", "_argmin_kernel", "_samples", "_free_gradient",
            "_penalty_hessian", "_cholesky_solve", "_curvature", "_vgc_kernel",
            "_total", "_finite_total", "_lm_workspace", "_lm_gradient_hessian",
            "_lm_kernel", "_gradient_at", "_derivative_at_kernel", "_pass_sides_kernel")

_PYTHON_CALLED = ("_simulate_kernel", "_batch_kernel", "_safety_kernel", "_argmin_kernel",
                  "_lm_kernel", "_vg_kernel", "_vgc_kernel", "_segment_kernel",
                  "_quantities_kernel", "_flat_point_trig", "_protect", "_pass_sides_kernel",
                  "_derivative_at_kernel")
"""The kernels the package calls from Python (``_flat_point_trig`` from ``_flat_point``'s body,
which :func:`splinecas.flatness.flat_derivatives` runs in Python). Only these are compiled
with the CPython wrapper that converts Python arguments; every other kernel is called by
compiled code only and is compiled without it (``no_cpython_wrapper``, ``no_cfunc_wrapper``:
the wrappers were a sixth of a first run's compile time). :func:`need` gives Python a
separately compiled and cached copy with the wrapper of any of those."""

_OPTIONS = {"cache": True, "fastmath": False, "error_model": "numpy"}

COMPILE_ESTIMATE_S = {"planner": 15, "gradient": 3, "tracking": 2}
"""Seconds of one core each part's first compilation took (the notice's ~N; measured as CPU
time, Numba 0.68: 14.7 s for the planner since its internal kernels have no Python wrappers,
19.1 s before; a machine shared with other work takes longer)."""


@functools.cache
def _dispatchers() -> dict[str, Any]:
    if not AVAILABLE:
        raise RuntimeError("splinecas.kernels: numba is not installed "
                           "(pip install 'numba>=0.59'; it is a dependency of splinecas)")
    try:
        import numba
    except Exception as exc:  # a broken installation (e.g. an unsupported NumPy)
        raise RuntimeError(f"splinecas.kernels: numba failed to import: {exc}") from exc
    namespace = globals()
    out = {}
    for name in _KERNELS:
        fn = namespace[name]
        if not isinstance(fn, numba.core.registry.CPUDispatcher):
            internal = {} if name in _PYTHON_CALLED else {"no_cpython_wrapper": True,
                                                           "no_cfunc_wrapper": True}
            fn = numba.njit(**_OPTIONS, **internal)(fn)
            namespace[name] = fn  # callers compiled later resolve the dispatcher by name
        out[name] = fn
    return out


@functools.cache
def need(name: str) -> Any:
    """A compiled kernel that Python can call (compiled on its first call if :func:`load` did
    not).

    For a kernel that only compiled code calls (not in :data:`_PYTHON_CALLED`), this is a copy
    of its body compiled with the CPython wrapper and cached under its own name
    (``NAME__py``): the dispatcher in this module's namespace has no wrapper, and calling it
    from Python would crash.

    Parameters
    ----------
    name : str
        The kernel body's name in this module (e.g. ``"_lm_kernel"``).
    """
    fn = _dispatchers()[name]
    if name in _PYTHON_CALLED or not hasattr(fn, "py_func"):  # (NUMBA_DISABLE_JIT: plain)
        return fn
    import numba

    body = fn.py_func
    twin = types.FunctionType(body.__code__, body.__globals__, f"{name}__py",
                              body.__defaults__, body.__closure__)
    twin.__qualname__ = twin.__name__
    twin.__doc__ = body.__doc__
    return numba.njit(**_OPTIONS)(twin)


def python_body(name: str) -> Any:
    """The Python function of a kernel body, to run uncompiled (the compiled kernels it calls
    are resolved by name in this module, so they run compiled).

    Parameters
    ----------
    name : str
        The kernel body's name in this module (e.g. ``"_flat_point"``).
    """
    fn = _dispatchers()[name]
    return getattr(fn, "py_func", fn)  # (NUMBA_DISABLE_JIT: the function itself)


def _cache_is_warm(names: tuple[str, ...]) -> bool:
    """Whether Numba's on-disk cache holds every kernel of ``names`` for this source file.

    Numba keeps an index per function next to its cached machine code, stamped with this
    file's modification time and size (read here through Numba's private cache object; on any
    surprise the cache counts as cold). With NUMBA_DISABLE_JIT nothing compiles at all.
    """
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return True
    try:
        for name in names:
            # Numba's index of the cached overloads; empty when missing or stale
            if not need(name)._cache._cache_file._load_index():
                return False
    except Exception:  # another Numba's private layout: assume cold, and say so
        return False
    return True


_PLANNER_KERNELS = ("_simulate_kernel", "_batch_kernel", "_safety_kernel", "_argmin_kernel",
                    "_lm_kernel", "_pass_sides_kernel")
_GRADIENT_KERNELS = ("_vg_kernel",)
_TRACKING_KERNELS = ("_segment_kernel",)
_loaded: set[str] = set()


def load(part: str = "planner") -> float:
    """Compile the kernels one part of a run uses (or load them from Numba's disk cache).

    Parameters
    ----------
    part : {"planner", "gradient", "tracking"}
        ``"planner"``: the candidates, the cost, the seed choice, the safety check and the
        Levenberg-Marquardt solver (a :class:`~splinecas.planner.Planner` calls this when it
        is built, so that no replan's ``solve_ms`` includes compilation); ``"gradient"``: the
        cost's value and gradient (for SciPy's L-BFGS-B solver); ``"tracking"``: the closed
        loop's tracking law (:func:`splinecas.simulation.fly_segment`). Kernels no part uses
        (the Gauss-Newton curvature for diagnostics) compile on their first call.

    Returns
    -------
    float
        Seconds spent compiling or loading (0 when already loaded in this process).

    Raises
    ------
    RuntimeError
        When Numba is missing or broken.
    """
    if part in _loaded:
        return 0.0
    names = {"planner": _PLANNER_KERNELS, "gradient": _GRADIENT_KERNELS,
             "tracking": _TRACKING_KERNELS}.get(part)
    if names is None:
        raise ValueError(f"part: expected 'planner', 'gradient' or 'tracking', got {part!r}")
    start = time.perf_counter()
    _dispatchers()
    if not _cache_is_warm(names):
        print(f"splinecas: compiling the {part}'s kernels, once, "
              f"~{COMPILE_ESTIMATE_S[part]} s", file=sys.stderr, flush=True)
    {"planner": _warm_planner, "gradient": _warm_gradient, "tracking": _warm_tracking}[part]()
    _loaded.add(part)
    return time.perf_counter() - start


def load_long_lived(*parts: str) -> None:
    """Load the kernels of ``parts`` (see :func:`load`) for a process that flies many replans
    from here on, then keep every object loaded so far out of the garbage collector's passes.

    A heap after the imports and the kernels holds about 150,000 long-lived objects that the
    collector tracks (Numba's above all), and each full collection walks them all: 70-100 ms,
    once every 50-150 campaign encounters (0.7-1.1 ms an encounter on average, 2-3 % of one).
    The collector is off while they load (nothing it could free is made there), and
    ``gc.freeze`` then moves them to the permanent generation, which the collector skips;
    only reference cycles among them could leak, and modules and compiled kernels live as
    long as the process anyway. Nothing computed changes. A part that fails to load is left
    to its first use, which raises as it would have.

    Parameters
    ----------
    *parts : str
        Parts of :func:`load` (default: ``"planner"`` and ``"tracking"``, what a closed-loop
        run uses).
    """
    import gc

    gc.disable()
    try:
        for part in parts or ("planner", "tracking"):
            load(part)
    except Exception:  # (e.g. Numba missing: the first planner built says so)
        pass
    finally:
        gc.freeze()
        gc.enable()


def _warm_planner() -> None:
    """One tiny call per kernel (every array C-contiguous and writable, see :func:`carray`)."""
    from .aircraft import aerosonde
    from .candidates import EnvelopeProtection, candidate_demands
    from .cost import CostConfig

    k = _dispatchers()
    ac = aerosonde()
    x0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    demands, _ = candidate_demands(ac, np.array([0.0, 13.4, 1.0]))
    pp = protect_params(ac, EnvelopeProtection(), 0.0)
    calm = np.zeros(3)
    for fit in (np.empty((0, 0)), np.empty((3, 3))):
        k["_simulate_kernel"](x0, demands[:1], 1.0, 1, pp, calm, np.empty((1, 2, 6)),
                              np.empty((1, 1, 3)), fit, 1.0, 1.0)
    # flatness.flat_derivatives (each replan's initial condition) runs _flat_point in Python,
    # which calls this (compiled with the candidates above; loaded here from the cache)
    k["_flat_point_trig"](9.81, 0.07, 0.5, 0.3, 1.0, 0.0, 1.0, 0.0, 30.0, 1.0, 0.0, 13.0, 1.0)
    p = cost_params(ac, CostConfig())
    lim = np.array([[0.0] * 5, [1.0] * 5, [1.0] * 5])
    e = np.zeros((1, 3))
    e[0, 0] = 30.0
    c = np.zeros((1, 1, 3))
    zone = np.zeros((1, 1))
    k["_batch_kernel"](p, lim, e, e, c, zone, e[None], e[None], e[None], np.empty((1, N_TERMS)))
    k["_safety_kernel"](p, lim, c, zone, e, e, e, np.zeros(N_LIMITS))
    e2 = np.zeros((2, 3))
    k["_argmin_kernel"](p, lim, e2, e2, np.zeros((0, 2, 3)), np.zeros((0, 2)), e2[:, None],
                        e2[:, None], e2[:, None], 1e-9)
    pf = np.ones((1, 1))
    k["_lm_kernel"](np.zeros((1, 3)), np.empty(3), np.empty((3, 3)), np.zeros(1, LM_STATE),
                    np.zeros(N_TERMS), e, e, e, pf, pf, pf, pf, np.array([[0, 1, 0, 1]]),
                    np.eye(3),
                    p, lim, e, e, c, zone, 0, 0, 1e-7)
    k["_pass_sides_kernel"](np.arange(2.0), e2[None], e2[None], np.empty(0),
                            np.empty((1, 1), dtype=np.int64), np.empty((1, 1)),
                            np.empty((1, 1)))


def _warm_gradient() -> None:
    """The value-and-gradient kernel (SciPy's L-BFGS-B solver uses it)."""
    from .aircraft import aerosonde
    from .cost import CostConfig

    e = np.zeros((1, 3))
    e[0, 0] = 30.0
    need("_vg_kernel")(cost_params(aerosonde(), CostConfig()),
                       np.array([[0.0] * 5, [1.0] * 5, [1.0] * 5]), e, e, np.zeros((1, 1, 3)),
                       np.zeros((1, 1)), e, e, e, e.copy(), e.copy(), e.copy())


def _warm_tracking() -> None:
    from .aircraft import aerosonde
    from .candidates import EnvelopeProtection

    ac = aerosonde()
    seg = np.zeros((2, 3))
    seg[:, 0] = 30.0
    ps = protect_params(ac, EnvelopeProtection(heading_change_rad=math.inf), 0.0)
    for winds in (np.zeros((0, 3)), np.zeros((1, 3))):
        need("_segment_kernel")(np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0]),
                                np.array([0.0, 13.4, 1.0]), seg, seg, seg, 0, 1, True, 0.2, 1,
                                0.1, 0.1, np.zeros(3), np.ones(3) * 30, cost_params(ac), ps,
                                winds, np.empty((1, 6)), np.empty((1, 3)), math.inf)
