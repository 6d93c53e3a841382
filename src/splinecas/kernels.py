"""Compiled (Numba) kernels for the replan's hot loops: drop-in twins of NumPy reference code.

Numba is an optional dependency (``pip install splinecas[fast]``). Importing this module never
imports Numba and never compiles anything: the kernels are compiled (or loaded from Numba's
on-disk cache, ``cache=True``) on the first call of :func:`load` or of any public function.
Without Numba :data:`AVAILABLE` is False and every public function raises ``RuntimeError``.

Kernels and the reference each one reproduces (same arguments, same results to rounding;
``tests/test_kernels.py`` checks 1e-9 relative agreement):

- :func:`simulate_candidates_fast` - :func:`splinecas.candidates.simulate_candidates`, the
  batched RK4 of the candidate manoeuvres with the ``_protect`` envelope law.
- :func:`from_problem` - wraps a :class:`splinecas.cost.CostProblem` into a :class:`FastCost`
  whose ``value_and_gradient``, ``batch_total`` and ``terms`` reproduce the problem's methods.
  The underlying kernels :func:`cost_value_and_gradient_fast` and :func:`cost_batch_total_fast`
  take plain arrays (packed by :func:`from_problem`).
- ``FastCost.value_gradient_curvature`` - :meth:`CostProblem.value_gradient_curvature` (the
  Gauss-Newton curvature pieces, ``cost.CurvatureTerms``).
- :func:`levenberg_marquardt_fast` - :func:`splinecas.solver.levenberg_marquardt`, the whole
  solve (value, gradient, model Hessian, damped steps) in one compiled call.

All kernels are ``numba.njit(cache=True, fastmath=False)``: no reassociation, IEEE semantics,
so results agree with NumPy to a few ulps per operation.
"""

from __future__ import annotations

import functools
import importlib.util
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .profile import support_spans

if TYPE_CHECKING:  # pragma: no cover
    from .aircraft import AircraftParams
    from .candidates import EnvelopeProtection
    from .cost import CostProblem, CostTerms

__all__ = [
    "AVAILABLE",
    "FastCost",
    "candidate_fit_targets_fast",
    "cost_batch_total_fast",
    "cost_value_and_gradient_fast",
    "flat_derivatives_fast",
    "fly_segment_fast",
    "from_problem",
    "levenberg_marquardt_fast",
    "load",
    "simulate_candidates_fast",
]

AVAILABLE: bool = importlib.util.find_spec("numba") is not None
"""Whether Numba is installed (checked without importing it)."""

_EPS_MPS = 1e-6  # the regularisation of flatness._core (horizontal speed)

# Layout of the packed scalar parameters of the cost kernels (``FastCost.params``).
(_W_POS, _W_SPEED, _W_LIM, _A_LIM, _ALPHA_LIM, _DMIN_LIM, _CURV_LIM, _W_OBS, _A_OBS, _ALPHA_OBS,
 _DMIN_OBS, _CURV_OBS, _W_HEAD, _W_FPA, _HEAD_D, _GAMMA_D, _G, _INV_M, _HRSC, _KW,
 _EMIN_LIM, _ESPAN_LIM, _WIND_X, _WIND_Y, _WIND_Z, _N_PARAMS) = range(26)
# Layout of the packed parameters of the candidate kernel.
(_S_G, _S_INV_M, _S_HRSC, _S_KW, _S_HEAD0, _S_HCHANGE, _S_TAU, _S_VLO, _S_VHI, _S_GLO, _S_GHI,
 _S_TLO, _S_THI, _S_NLO, _S_NHI, _S_N_PARAMS) = range(16)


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
    cos_g = math.cos(gamma)
    sin_g = math.sin(gamma)
    v_sq = v * v
    drag = hrsc * v_sq + kw * n * n / v_sq
    g_over_v = g / v
    return (v * cos_g * math.cos(chi), v * cos_g * math.sin(chi), v * sin_g,
            g_over_v * (n * cos_p - cos_g), g_over_v * n * sin_p / cos_g,
            (thrust - drag) * inv_m - g * sin_g)


def _protect(p, gamma, chi, v, phi, thrust, n):
    """candidates._protect for one aircraft: the applied ``(phi, T, n)``."""
    g = p[_S_G]
    inv_m = p[_S_INV_M]
    hrsc = p[_S_HRSC]
    kw = p[_S_KW]
    tau = p[_S_TAU]
    dchi = chi - p[_S_HEAD0]
    rate_lo = (-p[_S_HCHANGE] - dchi) / tau
    rate_hi = (p[_S_HCHANGE] - dchi) / tau
    tan_lo = rate_lo * v / g
    tan_hi = rate_hi * v / g
    if abs(phi) < 0.5 * math.pi:  # compare tangents: the arctangents only when clipping
        tan_p = math.tan(phi)
        if tan_p < tan_lo:
            phi = math.atan(tan_lo)
        elif tan_p > tan_hi:
            phi = math.atan(tan_hi)
    else:
        phi = _clip(phi, math.atan(tan_lo), math.atan(tan_hi))
    m = 1.0 / inv_m

    drag = hrsc * v * v + kw * n * n / (v * v)
    sin_g = math.sin(gamma)
    vdot_lo = (p[_S_VLO] - v) / tau
    vdot_hi = (p[_S_VHI] - v) / tau
    vdot = (thrust - drag) / m - g * sin_g
    vdot_target = _clip(vdot, vdot_lo, vdot_hi)
    thrust = _clip(m * (vdot_target + g * sin_g) + drag, p[_S_TLO], p[_S_THI])
    g_hi_eff = p[_S_GHI]
    g_lo_eff = p[_S_GLO]
    if vdot < vdot_lo or vdot > vdot_hi:
        gamma_eq = math.asin(_clip(((thrust - drag) / m - vdot_target) / g, -1.0, 1.0))
        if vdot < vdot_lo:
            g_hi_eff = _minimum(g_hi_eff, gamma_eq)
        else:
            g_lo_eff = _maximum(g_lo_eff, gamma_eq)
    g_lo_eff = _minimum(g_lo_eff, g_hi_eff)

    cos_g = math.cos(gamma)
    cos_p = math.cos(phi)
    gdot = g / v * (n * cos_p - cos_g)
    gdot = _clip(gdot, (g_lo_eff - gamma) / tau, (g_hi_eff - gamma) / tau)
    n = _clip((v * gdot / g + cos_g) / cos_p, p[_S_NLO], p[_S_NHI])
    return phi, thrust, n


def _flat_point(g, inv_m, hrsc, kw, gamma, chi, v, phi, thrust, n):
    """flatness.flat_derivatives for one state and input: velocity and acceleration (6)."""
    d0, d1, d2, g_dot, c_dot, v_dot = _derivative(g, inv_m, hrsc, kw, gamma, chi, v,
                                                  math.cos(phi), math.sin(phi), thrust, n)
    cg, sg, cc, sc = math.cos(gamma), math.sin(gamma), math.cos(chi), math.sin(chi)
    return (d0, d1, d2, v_dot * cg * cc - v * sg * g_dot * cc - v * cg * sc * c_dot,
            v_dot * cg * sc - v * sg * g_dot * sc + v * cg * cc * c_dot,
            v_dot * sg + v * cg * g_dot)


def _flat_derivatives_kernel(g, inv_m, hrsc, kw, states, inputs, wind, vel, acc):
    """flatness.flat_derivatives for rows of ``states`` (M, 6), ``inputs`` (M, 3) in the
    steady ``wind`` (3,): ground velocity and acceleration."""
    for r in range(states.shape[0]):
        vel[r, 0], vel[r, 1], vel[r, 2], acc[r, 0], acc[r, 1], acc[r, 2] = _flat_point(
            g, inv_m, hrsc, kw, states[r, 3], states[r, 4], states[r, 5], inputs[r, 0],
            inputs[r, 1], inputs[r, 2])
        vel[r, 0] += wind[0]
        vel[r, 1] += wind[1]
        vel[r, 2] += wind[2]


def _simulate_kernel(state0, demands, dt, n_steps, p, wind, states, inputs, fit, w_v, w_a):
    """Fill ``states`` (B, n_steps + 1, 6) and ``inputs`` (B, n_steps, 3) in the steady
    ``wind`` (3,) (it carries the positions: RK4 of a constant rate is exact).

    Unless ``fit`` is empty, also fill it (3 n_steps, 3 B) with the seed fit's targets of
    every step's end: position, ``w_v`` times the velocity and ``w_a`` times the
    acceleration (flatness.flat_derivatives of the state with the step's input), in rows,
    for candidate ``b`` and axis ``j`` in column ``3 b + j`` (:func:`candidate_fit_targets_fast`).
    """
    g = p[_S_G]
    inv_m = p[_S_INV_M]
    hrsc = p[_S_HRSC]
    kw = p[_S_KW]
    half = 0.5 * dt
    sixth = dt / 6.0
    for b in range(demands.shape[0]):
        x0, x1, x2, x3, x4, x5 = (state0[0], state0[1], state0[2], state0[3], state0[4],
                                  state0[5])
        states[b, 0, 0], states[b, 0, 1], states[b, 0, 2] = x0, x1, x2
        states[b, 0, 3], states[b, 0, 4], states[b, 0, 5] = x3, x4, x5
        for i in range(n_steps):
            phi, thrust, n = _protect(p, x3, x4, x5, demands[b, 0], demands[b, 1],
                                      demands[b, 2])
            cp = math.cos(phi)
            sp = math.sin(phi)
            # The rates do not depend on the position: stage states carry gamma, chi, V only.
            a0, a1, a2, a3, a4, a5 = _derivative(g, inv_m, hrsc, kw, x3, x4, x5, cp, sp,
                                                 thrust, n)
            b0, b1, b2, b3, b4, b5 = _derivative(g, inv_m, hrsc, kw, x3 + half * a3,
                                                 x4 + half * a4, x5 + half * a5, cp, sp,
                                                 thrust, n)
            c0, c1, c2, c3, c4, c5 = _derivative(g, inv_m, hrsc, kw, x3 + half * b3,
                                                 x4 + half * b4, x5 + half * b5, cp, sp,
                                                 thrust, n)
            d0, d1, d2, d3, d4, d5 = _derivative(g, inv_m, hrsc, kw, x3 + dt * c3,
                                                 x4 + dt * c4, x5 + dt * c5, cp, sp, thrust, n)
            x0 = x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0) + dt * wind[0]
            x1 = x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1) + dt * wind[1]
            x2 = x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2) + dt * wind[2]
            x3 = x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
            x4 = x4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
            x5 = x5 + sixth * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
            states[b, i + 1, 0], states[b, i + 1, 1], states[b, i + 1, 2] = x0, x1, x2
            states[b, i + 1, 3], states[b, i + 1, 4], states[b, i + 1, 5] = x3, x4, x5
            inputs[b, i, 0] = phi
            inputs[b, i, 1] = thrust
            inputs[b, i, 2] = n
            if fit.shape[0]:
                c = 3 * b
                fit[i, c], fit[i, c + 1], fit[i, c + 2] = x0, x1, x2
                v0, v1, v2, a0, a1, a2 = _flat_point(g, inv_m, hrsc, kw, x3, x4, x5, phi,
                                                     thrust, n)
                r = n_steps + i
                v0, v1, v2 = v0 + wind[0], v1 + wind[1], v2 + wind[2]  # ground velocity
                fit[r, c], fit[r, c + 1], fit[r, c + 2] = w_v * v0, w_v * v1, w_v * v2
                r += n_steps
                fit[r, c], fit[r, c + 1], fit[r, c + 2] = w_a * a0, w_a * a1, w_a * a2


def _segment_kernel(x, u, pos, vel, acc, i0, n, integrate_last, step, substeps, kp, kd,
                    lo, hi, p, ps, winds, states, inputs):
    """simulation.fly_segment: fill ``states`` (n, 6) and ``inputs`` (n, 3); returns x, u.

    ``winds`` (n, 3) is the true wind over each output step (or (0, 3): calm); the tracking
    law's flatness inversion uses the known wind in ``p``."""
    g = p[_G]
    inv_m = p[_INV_M]
    hrsc = p[_HRSC]
    kw = p[_KW]
    last = pos.shape[0] - 1
    h = step / substeps
    xs = np.empty(6)
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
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
        fv = _flat_values(p, vx - p[_WIND_X], vy - p[_WIND_Y], vz - p[_WIND_Z], ax, ay, az)
        new = (fv[3], fv[5], fv[4])  # phi, thrust, n
        for c in range(3):
            if math.isfinite(new[c]):
                u[c] = new[c]
            u[c] = _clip(u[c], lo[c], hi[c])  # the protection assumes a legal bank
        prot = _protect(ps, x[3], x[4], x[5], u[0], u[1], u[2])  # envelope protection
        for c in range(3):
            u[c] = _clip(prot[c], lo[c], hi[c])
        for c in range(6):
            states[j, c] = x[c]
        for c in range(3):
            inputs[j, c] = u[c]
        if j < n - 1 or integrate_last:
            cos_p, sin_p = math.cos(u[0]), math.sin(u[0])
            for _ in range(substeps):
                d = _derivative(g, inv_m, hrsc, kw, x[3], x[4], x[5], cos_p, sin_p, u[1], u[2])
                for c in range(6):
                    k1[c] = d[c]
                    xs[c] = x[c] + 0.5 * h * d[c]
                d = _derivative(g, inv_m, hrsc, kw, xs[3], xs[4], xs[5], cos_p, sin_p, u[1],
                                u[2])
                for c in range(6):
                    k2[c] = d[c]
                    xs[c] = x[c] + 0.5 * h * d[c]
                d = _derivative(g, inv_m, hrsc, kw, xs[3], xs[4], xs[5], cos_p, sin_p, u[1],
                                u[2])
                for c in range(6):
                    k3[c] = d[c]
                    xs[c] = x[c] + h * d[c]
                d = _derivative(g, inv_m, hrsc, kw, xs[3], xs[4], xs[5], cos_p, sin_p, u[1],
                                u[2])
                for c in range(6):
                    k4[c] = d[c]
                    x[c] = x[c] + (h / 6.0) * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])
                x[0] += h * wx
                x[1] += h * wy
                x[2] += h * wz


def _yukawa_from(d, dc, e, decay, d_min, curvature):
    """cost.yukawa for one margin ``d`` given ``dc = max(d, d_min)`` and
    ``e = scale exp(-decay dc)``: ``(Y, dY/dd, d2Y/dd2)``, C2 quadratic below ``d_min``."""
    value = e / dc
    slope = -e * (1.0 + decay * dc) / (dc * dc)
    if d < d_min:
        h = d - d_min
        return value + h * (slope + 0.5 * curvature * h), slope + curvature * h, curvature
    ad = decay * dc
    return value, slope, e * (2.0 + 2.0 * ad + ad * ad) / (dc * dc * dc)


def _yukawa(d, scale, decay, d_min, curvature):
    """cost.yukawa for one margin: ``(Y, dY/dd, d2Y/dd2)``."""
    dc = _maximum(d, d_min)
    return _yukawa_from(d, dc, scale * math.exp(-decay * dc), decay, d_min, curvature)


def _limit_pair(x, lo, hi, pct, scale, decay, d_min, curvature, e_min, e_span):
    """Both limit penalties of one quantity ``x`` in ``[lo, hi]`` (cost._limit_penalty):
    ``(Y_lo + Y_hi, slope per unit of x, Gauss-Newton curvature per unit^2)``.

    One exponential serves both margins: ``d_lo + d_hi = 100`` (percent), so
    ``exp(-a d_hi) = exp(-100 a) / exp(-a d_lo)`` (``e_span = exp(-100 a)``; ``e_min`` is
    ``scale exp(-a d_min)``, the clamped value). Agrees with two exponentials to ~1e-14.
    """
    d_lo = (x - lo) * pct
    d_hi = (hi - x) * pct
    big = math.exp(-decay * d_lo)
    if d_lo < d_min:
        y_lo, s_lo, c_lo = _yukawa_from(d_lo, d_min, e_min, decay, d_min, curvature)
    else:
        y_lo, s_lo, c_lo = _yukawa_from(d_lo, d_lo, scale * big, decay, d_min, curvature)
    if d_hi < d_min:
        y_hi, s_hi, c_hi = _yukawa_from(d_hi, d_min, e_min, decay, d_min, curvature)
    else:
        y_hi, s_hi, c_hi = _yukawa_from(d_hi, d_hi, scale * (e_span / big), decay, d_min,
                                        curvature)
    return y_lo + y_hi, (s_lo - s_hi) * pct, (c_lo + c_hi) * pct * pct


def _wrap(angle):
    """cost._wrap for a scalar: to (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


def _flat_values(p, vx, vy, vz, ax, ay, az):
    """flatness._core for one point: speed, flight path, bank, load factor, thrust, and the
    quantities the Jacobian reuses."""
    g = p[_G]
    fz = az + g
    vh2 = vx * vx + vy * vy + _EPS_MPS * _EPS_MPS
    vh = math.sqrt(vh2)
    v = math.sqrt(vh2 + vz * vz)
    s = (vx * ax + vy * ay + vz * fz) / v
    q_h = (vx * ay - vy * ax) / vh
    q_u = (v * fz - vz * s) / vh
    n = math.sqrt(q_h * q_h + q_u * q_u) / g
    thrust = s / p[_INV_M] + p[_HRSC] * v * v + p[_KW] * n * n / (v * v)
    gamma = math.atan2(vz, vh)
    phi = math.atan2(q_h, q_u)
    return v, vh, gamma, phi, n, thrust, s, q_h, q_u, fz


def _flat_jacobian(p, vx, vy, vz, ax, ay, fz, v, vh, s, q_h, q_u, n, jv, ja):
    """flatness.limited_quantities' Jacobians for one point into ``jv``, ``ja`` (5, 3).

    Rows: speed, flight path, bank, load factor, thrust; ``jv`` w.r.t. velocity, ``ja`` w.r.t.
    acceleration. Divisions are done once as reciprocals (agrees with NumPy to a few ulps).
    """
    g = p[_G]
    kw = p[_KW]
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
    dd_dspeed = 2.0 * p[_HRSC] * v - 2.0 * kw * n * n / (v2 * v)
    dd_dn = 2.0 * kw * n / v2
    m = 1.0 / p[_INV_M]
    jv[4, 0] = m * dsx + dd_dspeed * dvx + dd_dn * jv[3, 0]
    jv[4, 1] = m * dsy + dd_dspeed * dvy + dd_dn * jv[3, 1]
    jv[4, 2] = m * dsz + dd_dspeed * dvz + dd_dn * jv[3, 2]
    ja[4, 0] = m * dvx + dd_dn * ja[3, 0]
    ja[4, 1] = m * dvy + dd_dn * ja[3, 1]
    ja[4, 2] = m * dvz + dd_dn * ja[3, 2]
    for j in range(3):
        ja[0, j] = 0.0
        ja[1, j] = 0.0


def _limit_values(p, lim, v, gamma, phi, n, thrust, dy, d2y):
    """The limit penalties of one point: their sum; slopes and curvatures into ``dy``, ``d2y``."""
    a, alpha, dmin, curv = p[_A_LIM], p[_ALPHA_LIM], p[_DMIN_LIM], p[_CURV_LIM]
    e_min, e_span = p[_EMIN_LIM], p[_ESPAN_LIM]
    y0, dy[0], d2y[0] = _limit_pair(v, lim[0, 0], lim[1, 0], lim[2, 0], a, alpha, dmin, curv,
                                    e_min, e_span)
    y1, dy[1], d2y[1] = _limit_pair(gamma, lim[0, 1], lim[1, 1], lim[2, 1], a, alpha, dmin,
                                    curv, e_min, e_span)
    y2, dy[2], d2y[2] = _limit_pair(phi, lim[0, 2], lim[1, 2], lim[2, 2], a, alpha, dmin, curv,
                                    e_min, e_span)
    y3, dy[3], d2y[3] = _limit_pair(n, lim[0, 3], lim[1, 3], lim[2, 3], a, alpha, dmin, curv,
                                    e_min, e_span)
    y4, dy[4], d2y[4] = _limit_pair(thrust, lim[0, 4], lim[1, 4], lim[2, 4], a, alpha, dmin,
                                    curv, e_min, e_span)
    return y0 + y1 + y2 + y3 + y4


def _cost_value(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc):
    """The five weighted cost terms of one trajectory (N, 3), no derivatives."""
    inv_n = 1.0 / pos.shape[0]
    s_pos, s_vel = _tracking_sums(des_pos, des_vel, pos, vel)
    s_lim, s_obs, _, j_term = _penalty_sums_below(p, lim, centers, zone, pos, vel, acc, 0.0,
                                                  math.inf)
    return (p[_W_POS] * inv_n * s_pos, p[_W_SPEED] * inv_n * s_vel, p[_W_LIM] * inv_n * s_lim,
            p[_W_OBS] * inv_n * s_obs, j_term)


def _tracking_sums(des_pos, des_vel, pos, vel):
    """Sums of squared position and velocity errors over the points."""
    s_pos = 0.0
    s_vel = 0.0
    for k in range(pos.shape[0]):
        e0 = pos[k, 0] - des_pos[k, 0]
        e1 = pos[k, 1] - des_pos[k, 1]
        e2 = pos[k, 2] - des_pos[k, 2]
        s_pos += e0 * e0 + e1 * e1 + e2 * e2
        f0 = vel[k, 0] - des_vel[k, 0]
        f1 = vel[k, 1] - des_vel[k, 1]
        f2 = vel[k, 2] - des_vel[k, 2]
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
    a_o, alpha_o, dmin_o, curv_o = p[_A_OBS], p[_ALPHA_OBS], p[_DMIN_OBS], p[_CURV_OBS]
    dy = np.empty(5)  # slopes and curvatures of _limit_values, not needed here
    d2y = np.empty(5)
    s_lim = 0.0
    s_obs = 0.0
    gamma = 0.0
    vx = vy = 0.0
    for k in range(n_pts):
        if k % 8 == 7 and base + (p[_W_LIM] * s_lim + p[_W_OBS] * s_obs) * inv_n > bound:
            return s_lim, s_obs, False, 0.0
        vx = vel[k, 0] - p[_WIND_X]  # the air velocity
        vy = vel[k, 1] - p[_WIND_Y]
        vz = vel[k, 2] - p[_WIND_Z]
        v, _, gamma, phi, n, thrust, _, _, _, _ = _flat_values(p, vx, vy, vz, acc[k, 0],
                                                               acc[k, 1], acc[k, 2])
        s_lim += _limit_values(p, lim, v, gamma, phi, n, thrust, dy, d2y)
        for o in range(n_obs):
            r0 = pos[k, 0] - centers[o, k, 0]
            r1 = pos[k, 1] - centers[o, k, 1]
            r2 = pos[k, 2] - centers[o, k, 2]
            dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            s_obs += _yukawa(dist - zone[o], a_o, alpha_o, dmin_o, curv_o)[0]
    dh = _wrap(p[_HEAD_D] - math.atan2(vy, vx))
    dg = p[_GAMMA_D] - gamma
    return s_lim, s_obs, True, p[_W_HEAD] * dh * dh + p[_W_FPA] * dg * dg


def _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, mode,
               gp, gv, ga, jvs, jas, wlim, wobs, wtan, robs):
    """Cost of one trajectory on grid points 1..N (arrays (N, 3)).

    ``mode`` 0: value only; 1: also the gradients into ``gp``, ``gv``, ``ga`` (N, 3); 2: also the
    per-point Gauss-Newton pieces for :func:`_gn_hessian`: Jacobians ``jvs``, ``jas`` (N, 5, 3),
    limit curvatures ``wlim`` (N, 5), obstacle curvatures ``wobs`` (K, N), the obstacles'
    ``w Y'(d) / dist`` (K, N, the curvature across the direction) and unit directions ``robs``
    (K, N, 3). Returns the five weighted terms and the terminal (dh, dg, d_chi (3,)).
    """
    n_pts = pos.shape[0]
    n_obs = centers.shape[0]
    inv_n = 1.0 / n_pts
    dy = np.empty(5)
    d2y = np.empty(5)
    jv = np.empty((5, 3))
    ja = np.empty((5, 3))
    s_pos = 0.0
    s_vel = 0.0
    s_lim = 0.0
    s_obs = 0.0
    c_pos = 2.0 * p[_W_POS] * inv_n
    c_vel = 2.0 * p[_W_SPEED] * inv_n
    c_lim = p[_W_LIM] * inv_n
    c_obs = p[_W_OBS] * inv_n
    chi_n = 0.0
    gamma_n = 0.0
    dchi = np.zeros(3)
    dgam = np.zeros(3)
    for k in range(n_pts):
        e0 = pos[k, 0] - des_pos[k, 0]
        e1 = pos[k, 1] - des_pos[k, 1]
        e2 = pos[k, 2] - des_pos[k, 2]
        s_pos += e0 * e0 + e1 * e1 + e2 * e2
        f0 = vel[k, 0] - des_vel[k, 0]
        f1 = vel[k, 1] - des_vel[k, 1]
        f2 = vel[k, 2] - des_vel[k, 2]
        s_vel += f0 * f0 + f1 * f1 + f2 * f2
        vx = vel[k, 0] - p[_WIND_X]  # the air velocity: limits and terminal angles
        vy = vel[k, 1] - p[_WIND_Y]
        vz = vel[k, 2] - p[_WIND_Z]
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
                for q in range(5):
                    w = c_lim * dy[q]
                    acc_v += w * jv[q, j]
                    acc_a += w * ja[q, j]
                gv[k, j] = acc_v
                ga[k, j] = acc_a
            gv[k, 0] += c_vel * f0
            gv[k, 1] += c_vel * f1
            gv[k, 2] += c_vel * f2
            if mode == 2:
                for q in range(5):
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
            y_o, s_o, c_o = _yukawa(dist - zone[o], p[_A_OBS], p[_ALPHA_OBS], p[_DMIN_OBS],
                                    p[_CURV_OBS])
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
        if k == n_pts - 1:
            chi_n = math.atan2(vy, vx)
            gamma_n = gamma
    dh = _wrap(p[_HEAD_D] - chi_n)
    dg = p[_GAMMA_D] - gamma_n
    j_term = p[_W_HEAD] * dh * dh + p[_W_FPA] * dg * dg
    if mode >= 1:
        wh = -2.0 * p[_W_HEAD] * dh
        wf = -2.0 * p[_W_FPA] * dg
        for j in range(3):
            gv[n_pts - 1, j] += wh * dchi[j]
            gv[n_pts - 1, j] += wf * dgam[j]
    terms = (p[_W_POS] * inv_n * s_pos, p[_W_SPEED] * inv_n * s_vel, c_lim * s_lim,
             c_obs * s_obs, j_term)
    return terms, dh, dg, dchi, dgam


def _vg_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, gp, gv, ga):
    dummy3 = np.empty((0, 0, 0))
    dummy2 = np.empty((0, 0))
    terms, _, _, _, _ = _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, 1,
                                   gp, gv, ga, dummy3, dummy3, dummy2, dummy2, dummy2, dummy3)
    return terms[0] + terms[1] + terms[2] + terms[3] + terms[4]


def _batch_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, out):
    """Terms (B, 5) of a batch (B, N, 3) into ``out``."""
    for b in range(pos.shape[0]):
        terms = _cost_value(p, lim, des_pos, des_vel, centers, zone, pos[b], vel[b], acc[b])
        for t in range(5):
            out[b, t] = terms[t]


def _safety_kernel(p, lim, centers, radii, pos, vel, acc, tol):
    """:meth:`FastCost.safety`: the smallest zone margin and whether the limits hold."""
    margin = math.inf
    within = True
    for k in range(pos.shape[0]):
        v, _, gamma, phi, n, thrust, _, _, _, _ = _flat_values(
            p, vel[k, 0] - p[_WIND_X], vel[k, 1] - p[_WIND_Y], vel[k, 2] - p[_WIND_Z],
            acc[k, 0], acc[k, 1], acc[k, 2])
        if within:
            q = 0
            for value in (v, gamma, phi, n, thrust):
                if not (value >= lim[0, q] - tol[q] and value <= lim[1, q] + tol[q]):
                    within = False
                q += 1
        for o in range(centers.shape[0]):
            r0 = pos[k, 0] - centers[o, k, 0]
            r1 = pos[k, 1] - centers[o, k, 1]
            r2 = pos[k, 2] - centers[o, k, 2]
            margin = _minimum(margin, math.sqrt(r0 * r0 + r1 * r1 + r2 * r2) - radii[o])
    return margin, within


def _argmin_kernel(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc, tie):
    """:meth:`FastCost.argmin` of a batch (B, N, 3): branch and bound.

    The tracking terms of all trajectories come first (cheap); they bound each total from
    below, so trajectories are then completed in order of that bound, skipped once it passes
    the least total found (plus the tie tolerance), and dropped as soon as their running
    penalties do. Costs within ``tie (1 + best)`` of the least are ties, won by the lowest
    index; non-finite totals never win (index 0 if none is finite).
    """
    n = pos.shape[0]
    inv_n = 1.0 / pos.shape[1]
    tracking = np.empty(n)
    for b in range(n):
        s_pos, s_vel = _tracking_sums(des_pos, des_vel, pos[b], vel[b])
        tracking[b] = p[_W_POS] * inv_n * s_pos + p[_W_SPEED] * inv_n * s_vel
    total = np.full(n, np.inf)
    best = math.inf
    for b in np.argsort(tracking):
        bound = best + tie * (1.0 + best)
        if tracking[b] > bound:
            break  # sorted: no later one can win either
        s_lim, s_obs, finished, j_term = _penalty_sums_below(p, lim, centers, zone, pos[b],
                                                             vel[b], acc[b], tracking[b],
                                                             bound)
        if not finished:
            continue
        j = tracking[b] + p[_W_LIM] * inv_n * s_lim
        j += p[_W_OBS] * inv_n * s_obs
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


def _penalty_hessian(h_track, pf_t, pf, vf, af, spans, jvs, jas, wlim, cpos, cterm, h):
    """solver._gradient_and_hessian's model Hessian (nz, nz), ``z`` flattened row-major.

    ``h_track`` + limits ``sum w J J^T`` (Gauss-Newton) + obstacles ``sum_n P_ni P_nj C_n``
    (exact in position, ``cpos`` (N, 3, 3)) + the terminal curvature ``cterm`` (3, 3) on the
    last velocity. Both sums are BLAS products: the limit rows of each run of grid points
    with the same B-spline support (``spans`` rows ``[k0, k1, first, count]``, see
    :func:`support_spans`) touch only ``3 count`` coefficients, so each run is one small
    ``U^T U``; the obstacles are six weighted Grams ``P^T diag(C_ab) P``.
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
        u = np.empty((5 * (k1 - k0), m))
        row = 0
        for k in range(k0, k1):
            for q in range(5):
                sw = math.sqrt(wlim[k, q])  # Y'' > 0: the Yukawa and its continuation are convex
                for i in range(na):
                    bv = vf[k, a0 + i] * sw
                    ba = af[k, a0 + i] * sw
                    for j in range(3):
                        u[row, 3 * i + j] = jvs[k, q, j] * bv + jas[k, q, j] * ba
                row += 1
        g = np.dot(u.T, u)
        base = 3 * a0
        for r in range(m):
            for c in range(m):
                h[base + r, base + c] += g[r, c]
    if cpos.shape[0] and np.any(cpos != 0.0):
        wp = np.empty((n_pts, n_free))
        for a in range(3):
            for b in range(a, 3):
                for k in range(n_pts):
                    c_ab = cpos[k, a, b]
                    for i in range(n_free):
                        wp[k, i] = pf[k, i] * c_ab
                g = np.dot(pf_t, wp)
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
    wh = 2.0 * p[_W_HEAD]
    wf = 2.0 * p[_W_FPA]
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
                                         2, gp, gv, ga, jvs, jas, wlim, wobs, wtan, robs)
    _curvature(p, n_obs, wobs, wtan, robs, dchi, dgam, cpos, cterm)
    return terms[0] + terms[1] + terms[2] + terms[3] + terms[4]


def _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p, lim,
                         des_pos, des_vel, centers, zone, hessian, g, h, tm):
    """solver._gradient_and_hessian at ``z`` (n_free, 3): the cost; ``g`` (nz,), ``h`` unless
    ``hessian`` is False, and the five cost terms into ``tm``."""
    n_pts = pos_ic.shape[0]
    n_free = z.shape[0]
    n_obs = centers.shape[0]
    pos = np.empty((n_pts, 3))
    vel = np.empty((n_pts, 3))
    acc = np.empty((n_pts, 3))
    gp = np.empty((n_pts, 3))
    gv = np.empty((n_pts, 3))
    ga = np.empty((n_pts, 3))
    jvs = np.empty((n_pts, 5, 3))
    jas = np.empty((n_pts, 5, 3))
    wlim = np.empty((n_pts, 5))
    wobs = np.empty((n_obs, n_pts))
    wtan = np.empty((n_obs, n_pts))
    robs = np.empty((n_obs, n_pts, 3))
    cpos = np.empty((n_pts, 3, 3))
    cterm = np.empty((3, 3))
    gz = np.empty((n_free, 3))
    _samples(z, pos_ic, vel_ic, acc_ic, pf, vf, af, pos, vel, acc)
    terms, _, _, dchi, dgam = _cost_eval(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc,
                                         2 if hessian else 1, gp, gv, ga, jvs, jas, wlim, wobs,
                                         wtan, robs)
    _free_gradient(pf, vf, af, gp, gv, ga, gz)
    for i in range(n_free):
        for j in range(3):
            g[3 * i + j] = gz[i, j]
    if hessian:
        _curvature(p, n_obs, wobs, wtan, robs, dchi, dgam, cpos, cterm)
        _penalty_hessian(h_track, pf_t, pf, vf, af, spans, jvs, jas, wlim, cpos, cterm, h)
    for t in range(5):
        tm[t] = terms[t]
    return terms[0] + terms[1] + terms[2] + terms[3] + terms[4]


def _lm_kernel(z, g, h, st, tm, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans, h_track, p,
               lim, des_pos, des_vel, centers, zone, n_steps, max_iterations, rel_tol):
    """Up to ``n_steps`` iterations of solver.levenberg_marquardt, state carried in arrays.

    ``z`` (n_free, 3), ``g`` (nz,), ``h`` (nz, nz), ``tm`` (5,) hold the current point, its
    gradient, model Hessian and cost terms; ``st`` = [cost, mu, nu, iterations, status,
    initialised]. Initialised: 0 no, 1 yes, 2 no but ``h`` holds the model Hessian to start
    with, 3 yes and still on that model (replaced by the model at ``z`` if its step fails).
    Status: 0 running, 1 stationary point, 2 relative decrease below tolerance, 3 no decrease
    possible, 4 predicted decrease below tolerance (all "optimal"); the caller reports
    "iteration-limit" or "time-limit" when still 0.
    """
    n_free = z.shape[0]
    nz = 3 * n_free
    n_pts = pos_ic.shape[0]
    if st[5] == 0.0 or st[5] == 2.0:  # start (2: with the model Hessian given in h)
        st[0] = _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans,
                                     h_track, p, lim, des_pos, des_vel, centers, zone,
                                     st[5] == 0.0, g, h, tm)
        st[1] = 1.0  # start half-damped: seeds are often far from the optimum
        st[2] = 2.0
        st[3] = 0.0
        st[4] = 0.0
        st[5] = 3.0 if st[5] == 2.0 else 1.0  # 3: running on the given model
    f, mu, nu, it = st[0], st[1], st[2], int(st[3])
    status = 0
    a = np.empty((nz, nz))
    work = np.empty((nz, nz))
    rhs = np.empty(nz)
    step = np.empty(nz)
    hs = np.empty(nz)
    zt = np.empty((n_free, 3))
    pos = np.empty((n_pts, 3))
    vel = np.empty((n_pts, 3))
    acc = np.empty((n_pts, 3))
    done = 0
    while it < max_iterations and done < n_steps:
        done += 1
        it += 1
        for r in range(nz):
            rhs[r] = -g[r]
            for c in range(nz):
                a[r, c] = h[r, c] + mu * h_track[r, c]
        if not _cholesky_solve(a, rhs, work, step):
            if st[5] == 3.0:  # the given model does not fit here: make the model at z
                f = _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans,
                                         h_track, p, lim, des_pos, des_vel, centers, zone,
                                         True, g, h, tm)
                st[5] = 1.0
                continue
            mu, nu = mu * nu, nu * 2.0
            continue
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
        if mu <= 1.0 and predicted <= rel_tol * (1.0 + abs(f)):
            status = 4
            break
        for i in range(n_free):
            for j in range(3):
                zt[i, j] = z[i, j] + step[3 * i + j]
        _samples(zt, pos_ic, vel_ic, acc_ic, pf, vf, af, pos, vel, acc)
        terms = _cost_value(p, lim, des_pos, des_vel, centers, zone, pos, vel, acc)
        f_new = terms[0] + terms[1]
        f_new += terms[2]
        f_new += terms[3]
        f_new += terms[4]
        if not math.isfinite(f_new):
            f_new = math.inf
        actual = f - f_new
        if math.isfinite(f_new) and actual > 0.0:
            for i in range(n_free):
                for j in range(3):
                    z[i, j] = zt[i, j]
            for t in range(5):
                tm[t] = terms[t]
            if actual <= rel_tol * (1.0 + abs(f)) or predicted <= rel_tol * (1.0 + abs(f)):
                f = f_new
                status = 2
                break
            f = _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans,
                                     h_track, p, lim, des_pos, des_vel, centers, zone, True,
                                     g, h, tm)
            st[5] = 1.0
            rho = actual / predicted
            t = 2.0 * rho - 1.0
            mu *= max(1.0 / 3.0, 1.0 - t * t * t)
            nu = 2.0
        elif st[5] == 3.0:  # rejected on the given model: make the model at z instead
            f = _lm_gradient_hessian(z, pos_ic, vel_ic, acc_ic, pf_t, pf, vf, af, spans,
                                     h_track, p, lim, des_pos, des_vel, centers, zone, True,
                                     g, h, tm)
            st[5] = 1.0
        else:
            mu, nu = mu * nu, nu * 2.0
            if mu > 1e12:
                status = 3
                break
    st[0], st[1], st[2], st[3], st[4] = f, mu, nu, it, status


# Kernel bodies in dependency order (callees first): :func:`load` compiles them in this order.
_KERNELS = ("_maximum", "_minimum", "_clip", "_derivative", "_flat_point",
            "_flat_derivatives_kernel", "_protect", "_simulate_kernel", "_segment_kernel",
            "_yukawa_from", "_yukawa", "_limit_pair", "_wrap", "_flat_values", "_flat_jacobian",
            "_limit_values", "_tracking_sums", "_penalty_sums_below", "_cost_value",
            "_cost_eval", "_vg_kernel", "_batch_kernel", "_safety_kernel", "_argmin_kernel",
            "_samples", "_free_gradient",
            "_penalty_hessian", "_cholesky_solve", "_curvature", "_vgc_kernel",
            "_lm_gradient_hessian", "_lm_kernel")


@functools.cache
def _dispatchers() -> dict[str, Any]:
    if not AVAILABLE:
        raise RuntimeError("splinecas.kernels: numba is not installed; install the 'fast' "
                           "extra (pip install 'splinecas[fast]') or use the NumPy code path")
    try:
        import numba
    except Exception as exc:  # a broken installation (e.g. an unsupported NumPy)
        raise RuntimeError(f"splinecas.kernels: numba failed to import: {exc}") from exc
    namespace = globals()
    out = {}
    for name in _KERNELS:
        fn = namespace[name]
        if not isinstance(fn, numba.core.registry.CPUDispatcher):
            fn = numba.njit(cache=True, fastmath=False)(fn)
            namespace[name] = fn  # callers compiled later resolve the dispatcher by name
        out[name] = fn
    return out


def load() -> None:
    """Import Numba and compile the kernels now (or load them from the cache).

    Without it the first call of each kernel pays its compilation. Raises ``RuntimeError``
    when Numba is missing or broken; a planner can use that to fall back to NumPy.
    """
    k = _dispatchers()
    # One tiny call per public kernel triggers its compilation for the planner's types.
    from .aircraft import aerosonde
    from .candidates import EnvelopeProtection, candidate_demands

    ac = aerosonde()
    x0 = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
    demands, _ = candidate_demands(ac, np.array([0.0, 13.4, 1.0]))
    simulate_candidates_fast(ac, x0, demands[:1], 1.0, 1)
    candidate_fit_targets_fast(ac, x0, demands[:1], 1.0, 1, EnvelopeProtection(), 1.0, 1.0)
    p = np.zeros(_N_PARAMS)
    p[_G], p[_INV_M], p[_DMIN_LIM], p[_DMIN_OBS], p[_A_LIM], p[_A_OBS] = 9.81, 0.1, 1, 1, 1, 1
    calm = np.zeros(3)
    lim = np.array([[0.0] * 5, [1.0] * 5, [1.0] * 5])
    e = np.zeros((1, 3))
    e[0, 0] = 30.0
    c = np.zeros((1, 1, 3))
    zone = np.zeros(1)
    k["_vg_kernel"](p, lim, e, e, c, zone, e, e, e, e.copy(), e.copy(), e.copy())
    k["_batch_kernel"](p, lim, e, e, c, zone, e[None], e[None], e[None], np.empty((1, 5)))
    strided = np.zeros((1, 2, 3))[:, 1:]  # the planner passes samples[:, 1:] views
    k["_batch_kernel"](p, lim, e, e, c, zone, strided, strided, strided, np.empty((1, 5)))
    k["_flat_derivatives_kernel"](1.0, 1.0, 1.0, 1.0, x0[None], np.ones((1, 3)), calm,
                                  np.empty((1, 3)), np.empty((1, 3)))
    for view in (e, np.zeros((2, 3))[1:]):  # grid samples are passed as [1:] views
        k["_safety_kernel"](p, lim, c, zone, view, view, view, np.zeros(5))
    e2 = np.zeros((2, 3))
    # the planner passes strided views of one product (Planner._coarse_samples)
    for batch in (e2[None], np.zeros((3, 2, 2, 3)).transpose(0, 2, 1, 3)[0]):
        k["_argmin_kernel"](p, lim, e2, e2, np.zeros((0, 2, 3)), zone, batch, batch, batch,
                            1e-9)
    k["_vgc_kernel"](p, lim, e, e, c, zone, e, e, e, e.copy(), e.copy(), e.copy(),
                     np.empty((1, 5, 3)), np.empty((1, 5, 3)), np.empty((1, 5)),
                     np.empty((1, 3, 3)), np.empty((3, 3)))
    seg = np.zeros((2, 3))
    seg[:, 0] = 30.0
    ps = _protection_params(ac, EnvelopeProtection(heading_change_rad=math.inf), 0.0)
    k["_segment_kernel"](x0.copy(), np.array([0.0, 13.4, 1.0]), seg, seg, seg, 0, 1, True, 0.2,
                         1, 0.1, 0.1, np.zeros(3), np.ones(3) * 30, p, ps, np.zeros((1, 3)),
                         np.empty((1, 6)), np.empty((1, 3)))
    spans = np.array([[0, 1, 0, 1]])
    for writable in (True, False):  # the coarse maps are copies, the full grid's frozen
        pf = np.ones((1, 1))
        pf.setflags(write=writable)
        spans.setflags(write=writable)
        k["_lm_kernel"](np.zeros((1, 3)), np.empty(3), np.empty((3, 3)), np.zeros(6),
                        np.zeros(5), e, e, e,
                        np.ones((1, 1)), pf, pf, pf, spans, np.eye(3), p, lim, e, e, c, zone,
                        0, 0, 1e-7)


def _need(name: str) -> Any:
    return _dispatchers()[name]


# ============================================================================================
# Public drop-in wrappers.

def flat_derivatives_fast(aircraft: AircraftParams, state: NDArray[np.float64],
                          inputs: NDArray[np.float64],
                          wind_mps: NDArray[np.float64] | None = None,
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Compiled :func:`splinecas.flatness.flat_derivatives` (same arguments and results).

    ``state`` (..., 6) and ``inputs`` (..., 3) with the same leading shape; returns velocity
    and acceleration (..., 3), m/s and m/s^2.
    """
    from .aircraft import _constants

    state = np.asarray(state, dtype=float)
    inputs = np.asarray(inputs, dtype=float)
    if state.shape[:-1] != inputs.shape[:-1]:
        raise ValueError(f"inputs: expected the leading shape of state {state.shape[:-1]}, "
                         f"got {inputs.shape[:-1]}")
    c = _constants(aircraft)
    lead = state.shape[:-1]
    rows = np.ascontiguousarray(state.reshape(-1, 6))
    vel = np.empty((rows.shape[0], 3))
    acc = np.empty((rows.shape[0], 3))
    _need("_flat_derivatives_kernel")(c.g, c.inv_m, c.half_rho_s_cd0, c.k_w2_over_half_rho_s,
                                      rows, np.ascontiguousarray(inputs.reshape(-1, 3)),
                                      _wind3(wind_mps), vel, acc)
    return vel.reshape(*lead, 3), acc.reshape(*lead, 3)


def simulate_candidates_fast(aircraft: AircraftParams, state0: NDArray[np.float64],
                             demands: NDArray[np.float64], dt_s: float, n_steps: int,
                             protection: EnvelopeProtection | None = None,
                             wind_mps: NDArray[np.float64] | None = None,
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Compiled :func:`splinecas.candidates.simulate_candidates` (same arguments and results).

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
        Envelope-protection parameters (defaults).
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm).

    Returns
    -------
    states : ndarray, shape (B, n_steps + 1, 6)
    inputs : ndarray, shape (B, n_steps, 3)
        The inputs applied on each step (zero-order hold).
    """
    from .candidates import EnvelopeProtection

    kernel = _need("_simulate_kernel")
    prot = protection or EnvelopeProtection()
    x0 = np.ascontiguousarray(state0, dtype=float)
    dem = np.ascontiguousarray(demands, dtype=float)
    p = _protection_params(aircraft, prot, float(x0[4]))
    n = int(n_steps)
    states = np.empty((dem.shape[0], n + 1, 6))
    inputs = np.empty((dem.shape[0], n, 3))
    kernel(x0, dem, float(dt_s), n, p, _wind3(wind_mps), states, inputs, np.empty((0, 0)),
           0.0, 0.0)
    return states, inputs


def candidate_fit_targets_fast(aircraft: AircraftParams, state0: NDArray[np.float64],
                               demands: NDArray[np.float64], dt_s: float, n_steps: int,
                               protection: EnvelopeProtection, velocity_weight_s: float,
                               acceleration_weight_s2: float,
                               wind_mps: NDArray[np.float64] | None = None,
                               ) -> NDArray[np.float64]:
    """The candidates simulated straight into the seed fit's targets (one compiled pass).

    Equals stacking, for :func:`splinecas.candidates.simulate_candidates` ``(states,
    inputs)``: ``states[:, 1:, :3]``, ``w_v vel`` and ``w_a acc`` with ``vel, acc =
    flatness.flat_derivatives(aircraft, states[:, 1:], inputs)``, as rows
    (``3 n_steps``) by candidate and axis (``3 B`` columns, ``3 b + j``): the layout of a
    single matrix product with :meth:`splinecas.profile.ProfileGrid.fit_matrix`.
    """
    x0 = np.ascontiguousarray(state0, dtype=float)
    dem = np.ascontiguousarray(demands, dtype=float)
    n, batch = int(n_steps), dem.shape[0]
    fit = np.empty((3 * n, 3 * batch))
    _need("_simulate_kernel")(x0, dem, float(dt_s), n,
                              _protection_params(aircraft, protection, float(x0[4])),
                              _wind3(wind_mps), np.empty((batch, n + 1, 6)),
                              np.empty((batch, n, 3)), fit,
                              float(velocity_weight_s), float(acceleration_weight_s2))
    return fit


def _protection_params(aircraft: AircraftParams, prot: Any,
                       heading0_rad: float) -> NDArray[np.float64]:
    """The packed parameters of :func:`_protect` (candidates.protect_envelope)."""
    from .aircraft import _constants

    c = _constants(aircraft)
    lim = aircraft.limits
    inset_v = prot.inset_fraction * (lim.speed_mps[1] - lim.speed_mps[0])
    inset_g = prot.inset_fraction * (lim.flight_path_rad[1] - lim.flight_path_rad[0])
    p = np.empty(_S_N_PARAMS)
    p[_S_G], p[_S_INV_M], p[_S_HRSC], p[_S_KW] = (c.g, c.inv_m, c.half_rho_s_cd0,
                                                  c.k_w2_over_half_rho_s)
    p[_S_HEAD0], p[_S_HCHANGE], p[_S_TAU] = heading0_rad, prot.heading_change_rad, \
        prot.time_constant_s
    p[_S_VLO], p[_S_VHI] = lim.speed_mps[0] + inset_v, lim.speed_mps[1] - inset_v
    p[_S_GLO], p[_S_GHI] = lim.flight_path_rad[0] + inset_g, lim.flight_path_rad[1] - inset_g
    p[_S_TLO], p[_S_THI] = lim.thrust_n
    p[_S_NLO], p[_S_NHI] = lim.load_factor
    return p


def fly_segment_fast(aircraft: AircraftParams, x: NDArray[np.float64], u: NDArray[np.float64],
                     plan: Any, i0: int, n: int, integrate_last: bool, gains: Any,
                     step_s: float, *, wind_mps: NDArray[np.float64] | None = None,
                     known_wind_mps: NDArray[np.float64] | None = None):
    """Compiled :func:`splinecas.simulation.fly_segment` (same arguments and results)."""
    from .aircraft import _constants, wind_array

    kernel = _need("_segment_kernel")
    c = _constants(aircraft)
    p = np.zeros(_N_PARAMS)
    p[_G], p[_INV_M], p[_HRSC], p[_KW] = (c.g, c.inv_m, c.half_rho_s_cd0,
                                          c.k_w2_over_half_rho_s)
    p[_WIND_X], p[_WIND_Y], p[_WIND_Z] = _wind3(known_wind_mps)
    winds = wind_array("wind_mps", wind_mps, int(n))
    winds = np.zeros((0, 3)) if winds is None else np.ascontiguousarray(winds)
    smp = plan.samples
    x = np.array(x, dtype=float)
    u = np.array(u, dtype=float)
    ps = _protection_params(aircraft, gains.envelope, 0.0)
    states = np.empty((int(n), 6))
    inputs = np.empty((int(n), 3))
    kernel(x, u, _f64(smp.position_m), _f64(smp.velocity_mps), _f64(smp.acceleration_mps2),
           int(i0), int(n), bool(integrate_last), float(step_s), int(gains.substeps),
           float(gains.position_per_s2), float(gains.velocity_per_s),
           np.ascontiguousarray(aircraft.limits.input_low),
           np.ascontiguousarray(aircraft.limits.input_high), p, ps, winds, states, inputs)
    return states, inputs, x, u


def _yukawa_curvature(scale: float, decay: float, d_min: float) -> float:
    """The quadratic's curvature below ``d_min``, computed exactly as in cost.yukawa."""
    ad = decay * d_min
    return scale * math.exp(-ad) * (2.0 + 2.0 * ad + ad * ad) / d_min**3


def cost_value_and_gradient_fast(params: NDArray[np.float64], limits: NDArray[np.float64],
                                 desired_position_m: NDArray[np.float64],
                                 desired_velocity_mps: NDArray[np.float64],
                                 obstacle_centers_m: NDArray[np.float64],
                                 zone_radii_m: NDArray[np.float64], pos: NDArray[np.float64],
                                 vel: NDArray[np.float64], acc: NDArray[np.float64],
                                 ) -> tuple[float, NDArray[np.float64], NDArray[np.float64],
                                            NDArray[np.float64]]:
    """Compiled :meth:`CostProblem.value_and_gradient` on packed arrays (see :func:`from_problem`).

    Parameters
    ----------
    params : ndarray, shape (20,)
        Packed scalars (:attr:`FastCost.params`).
    limits : ndarray, shape (3, 5)
        Rows: lower limits, upper limits, ``100 / (hi - lo)`` (per unit of each quantity).
    desired_position_m, desired_velocity_mps : ndarray, shape (N, 3)
        The reference on grid points 1..N, m and m/s.
    obstacle_centers_m : ndarray, shape (K, N, 3)
        Predicted obstacle centres, m.
    zone_radii_m : ndarray, shape (K,)
        Protection radius plus the cost's buffer, m.
    pos, vel, acc : ndarray, shape (N, 3)
        The sampled trajectory (m, m/s, m/s^2), C-contiguous float64.

    Returns
    -------
    cost : float
    d_pos, d_vel, d_acc : ndarray, shape (N, 3)
    """
    kernel = _need("_vg_kernel")
    gp = np.empty(pos.shape)
    gv = np.empty(pos.shape)
    ga = np.empty(pos.shape)
    j = kernel(params, limits, desired_position_m, desired_velocity_mps, obstacle_centers_m,
               zone_radii_m, pos, vel, acc, gp, gv, ga)
    return j, gp, gv, ga


def cost_batch_total_fast(params: NDArray[np.float64], limits: NDArray[np.float64],
                          desired_position_m: NDArray[np.float64],
                          desired_velocity_mps: NDArray[np.float64],
                          obstacle_centers_m: NDArray[np.float64],
                          zone_radii_m: NDArray[np.float64], pos: NDArray[np.float64],
                          vel: NDArray[np.float64], acc: NDArray[np.float64],
                          ) -> NDArray[np.float64]:
    """Compiled cost terms of a batch (B, N, 3) -> (B, 5) (position, speed, limits, obstacles,
    terminal), arguments as :func:`cost_value_and_gradient_fast`."""
    kernel = _need("_batch_kernel")
    out = np.empty((pos.shape[0], 5))
    kernel(params, limits, desired_position_m, desired_velocity_mps, obstacle_centers_m,
           zone_radii_m, pos, vel, acc, out)
    return out


def _wind3(wind_mps: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """A steady wind as a float64 array (3,) (zeros for calm air)."""
    if wind_mps is None:
        return np.zeros(3)
    return np.ascontiguousarray(wind_mps, dtype=np.float64).reshape(3)


def _f64(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(a, dtype=np.float64)


def _as64(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """float64 without copying (the kernels take any strides)."""
    return np.asarray(a, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class FastCost:
    """Compiled twin of one :class:`~splinecas.cost.CostProblem` (build with :func:`from_problem`).

    Its methods take and return what the problem's methods do, so it can stand in for the
    problem wherever the planner evaluates the cost (``batch_total``, ``terms``,
    ``value_and_gradient``, ``n_obstacles``, ``obstacle_margin_m``). Arrays of any strides are
    used in place (no copy); other dtypes are converted to float64.
    """

    problem: CostProblem
    params: NDArray[np.float64]
    limits: NDArray[np.float64]
    desired_position_m: NDArray[np.float64]
    desired_velocity_mps: NDArray[np.float64]
    obstacle_centers_m: NDArray[np.float64]
    zone_radii_m: NDArray[np.float64]

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles (as :attr:`CostProblem.n_obstacles`)."""
        return self.problem.n_obstacles

    def obstacle_margin_m(self, position_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`CostProblem.obstacle_margin_m` (the NumPy code: called once per option)."""
        return self.problem.obstacle_margin_m(position_m)

    def _args(self) -> tuple[NDArray[np.float64], ...]:
        return (self.params, self.limits, self.desired_position_m, self.desired_velocity_mps,
                self.obstacle_centers_m, self.zone_radii_m)

    def value_and_gradient(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                           acc: NDArray[np.float64]):
        """:meth:`CostProblem.value_and_gradient`: ``(cost, d_pos, d_vel, d_acc)``."""
        return cost_value_and_gradient_fast(*self._args(), _as64(pos), _as64(vel), _as64(acc))

    __call__ = value_and_gradient

    def value_gradient_curvature(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                                 acc: NDArray[np.float64]):
        """:meth:`CostProblem.value_gradient_curvature`: ``(cost, (d_pos, d_vel, d_acc),
        CurvatureTerms)``."""
        from .cost import CurvatureTerms

        kernel = _need("_vgc_kernel")
        pos, vel, acc = _as64(pos), _as64(vel), _as64(acc)
        n = pos.shape[0]
        gp, gv, ga = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        jvs, jas = np.empty((n, 5, 3)), np.empty((n, 5, 3))
        wlim, cpos, cterm = np.empty((n, 5)), np.empty((n, 3, 3)), np.empty((3, 3))
        j = kernel(*self._args(), pos, vel, acc, gp, gv, ga, jvs, jas, wlim, cpos, cterm)
        return j, (gp, gv, ga), CurvatureTerms(cpos, wlim, jvs, jas, cterm)

    def batch_terms(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                    acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """The five weighted terms of a batch (B, N, 3) -> (B, 5)."""
        return cost_batch_total_fast(*self._args(), _as64(pos), _as64(vel), _as64(acc))

    def batch_total(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                    acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`CostProblem.batch_total`: (B, N, 3) -> (B,), non-finite costs as inf."""
        t = self.batch_terms(pos, vel, acc)
        j = t[:, 0] + t[:, 1]
        j += t[:, 2]
        j += t[:, 3]
        j += t[:, 4]
        return np.where(np.isfinite(j), j, np.inf)

    def argmin(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> int:
        """:meth:`CostProblem.argmin`: the same index, without finishing the costs of
        trajectories that are already known to lose (see :func:`_argmin_kernel`)."""
        from .cost import TIE_TOLERANCE

        return int(_need("_argmin_kernel")(*self._args(), _as64(pos), _as64(vel), _as64(acc),
                                           TIE_TOLERANCE))

    def safety(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> tuple[float, bool]:
        """:meth:`CostProblem.safety` of one trajectory (N, 3)."""
        from .cost import LIMIT_TOLERANCE

        lim = self.limits
        radii = _f64(self.problem.obstacle_radii_m)
        margin, within = _need("_safety_kernel")(
            self.params, lim, self.obstacle_centers_m, radii, _as64(pos), _as64(vel),
            _as64(acc), LIMIT_TOLERANCE * (lim[1] - lim[0]))
        return float(margin), bool(within)

    def terms(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
              acc: NDArray[np.float64]) -> CostTerms:
        """:meth:`CostProblem.terms` of one trajectory (N, 3)."""
        from .cost import CostTerms

        t = self.batch_terms(pos[None], vel[None], acc[None])[0]
        return CostTerms(*(float(x) for x in t))


def from_problem(problem: CostProblem) -> FastCost:
    """Pack a :class:`~splinecas.cost.CostProblem` for the compiled cost kernels.

    Parameters
    ----------
    problem : CostProblem
        The replan's cost (weights, limits, reference and obstacles on the grid).

    Returns
    -------
    FastCost
        Callable as ``problem.value_and_gradient``; also ``batch_total`` and ``terms``.
    """
    from .aircraft import _constants

    _need("_vg_kernel")  # fail early (RuntimeError) without numba
    cfg = problem.config
    c = _constants(problem.aircraft)
    p = np.empty(_N_PARAMS)
    p[_W_POS], p[_W_SPEED] = cfg.position_weight, cfg.speed_weight
    p[_W_LIM], p[_A_LIM], p[_ALPHA_LIM], p[_DMIN_LIM] = (
        cfg.limit_weight, cfg.limit_scale, cfg.limit_decay_per_pct, cfg.limit_margin_min_pct)
    p[_CURV_LIM] = _yukawa_curvature(cfg.limit_scale, cfg.limit_decay_per_pct,
                                     cfg.limit_margin_min_pct)
    p[_EMIN_LIM] = cfg.limit_scale * math.exp(-cfg.limit_decay_per_pct * cfg.limit_margin_min_pct)
    p[_ESPAN_LIM] = math.exp(-100.0 * cfg.limit_decay_per_pct)
    p[_W_OBS], p[_A_OBS], p[_ALPHA_OBS], p[_DMIN_OBS] = (
        cfg.obstacle_weight, cfg.obstacle_scale, cfg.obstacle_decay_per_m,
        cfg.obstacle_margin_min_m)
    p[_CURV_OBS] = _yukawa_curvature(cfg.obstacle_scale, cfg.obstacle_decay_per_m,
                                     cfg.obstacle_margin_min_m)
    p[_W_HEAD], p[_W_FPA] = cfg.heading_weight, cfg.flight_path_weight
    p[_HEAD_D], p[_GAMMA_D] = problem._heading_d, problem._gamma_d
    p[_G], p[_INV_M], p[_HRSC], p[_KW] = (c.g, c.inv_m, c.half_rho_s_cd0,
                                          c.k_w2_over_half_rho_s)
    p[_WIND_X], p[_WIND_Y], p[_WIND_Z] = problem.wind_mps
    limits = _f64(np.stack([problem._lim_lo, problem._lim_hi, problem._lim_pct]))
    centers = _f64(problem.obstacle_centers_m).reshape(-1, problem._n, 3)
    zone = _f64(problem._zone_m[:, 0]) if problem.n_obstacles else np.zeros(0)
    return FastCost(problem, p, limits, _f64(problem.desired_position_m),
                    _f64(problem.desired_velocity_mps), centers, zone)


_LM_MESSAGES = {1: "no descent direction left (stationary point)",
                2: "relative decrease below tolerance",
                3: "no decrease possible (local minimum)",
                4: "predicted decrease below tolerance"}


def levenberg_marquardt_fast(cost: FastCost, traj: Any, h_track: NDArray[np.float64],
                             z0: NDArray[np.float64], *, max_iterations: int,
                             deadline: float = math.inf, rel_tol: float = 1e-7,
                             model_hessian: NDArray[np.float64] | None = None) -> Any:
    """Compiled :func:`splinecas.solver.levenberg_marquardt` (same arguments and result).

    The same algorithm step by step: the Gauss-Newton model of
    :meth:`CostProblem.value_gradient_curvature` (exact obstacle Hessian), damping
    ``mu H_track`` with Nielsen's rule from ``mu = 1``, trial points scored by the value only,
    the same stopping rules, statuses and messages. The whole solve runs in one compiled call
    when ``deadline`` is infinite; otherwise one iteration per call, the deadline checked
    before each iteration as in the reference.

    Parameters
    ----------
    cost : FastCost
        The replan's cost (:func:`from_problem`).
    traj : solver.AffineTrajectory
        Offsets ``pos0, vel0, acc0`` (N, 3) and maps ``p, v, a`` (N, n_free) of the samples.
    h_track : ndarray, shape (3 n_free, 3 n_free)
        Tracking Hessian, also the damping metric.
    z0 : ndarray, shape (n_free, 3)
        Starting coefficients, m/s.
    max_iterations : int
        Iteration budget (accepted and rejected steps both count).
    deadline : float
        ``time.perf_counter()`` value after which the solve stops.
    rel_tol : float
        Converged when a step's decrease is below ``rel_tol * (1 + |J|)``.
    model_hessian : ndarray, shape (3 n_free, 3 n_free), optional
        Model Hessian for the first step instead of the one at ``z0``.

    Returns
    -------
    solver.SolveResult
    """
    import time

    from .solver import SolveResult

    kernel = _need("_lm_kernel")
    shape = np.shape(z0)
    z = np.array(z0, dtype=np.float64).reshape(shape).copy()
    nz = z.size
    g = np.empty(nz)
    h = np.empty((nz, nz))
    st = np.zeros(6)
    terms = np.zeros(5)
    if model_hessian is not None:
        h[:] = model_hessian
        st[5] = 2.0
    pf, vf, af = _f64(traj.p), _f64(traj.v), _f64(traj.a)
    spans = traj.spans if traj.spans is not None else support_spans(vf, af)
    args = (_f64(traj.pos0), _f64(traj.vel0), _f64(traj.acc0), np.ascontiguousarray(pf.T), pf,
            vf, af, spans,
            _f64(h_track), cost.params, cost.limits, cost.desired_position_m,
            cost.desired_velocity_mps, cost.obstacle_centers_m, cost.zone_radii_m)
    max_it = int(max_iterations)
    timed_out = False
    if math.isinf(deadline):
        kernel(z, g, h, st, terms, *args, max_it, max_it, float(rel_tol))
    else:
        kernel(z, g, h, st, terms, *args, 0, max_it, float(rel_tol))  # initial point
        while int(st[3]) < max_it and st[4] == 0.0:
            if time.perf_counter() > deadline:
                timed_out = True
                break
            kernel(z, g, h, st, terms, *args, 1, max_it, float(rel_tol))
    code = int(st[4])
    if code:
        status, message = "optimal", _LM_MESSAGES[code]
    elif timed_out:
        status, message = "time-limit", "time budget reached"
    else:
        status, message = "iteration-limit", "iteration budget reached"
    from .cost import CostTerms

    return SolveResult(z, float(st[0]), int(st[3]), status, message, h,
                       CostTerms(*(float(t) for t in terms)))
