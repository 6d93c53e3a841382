"""Simple NumPy reference implementations: the oracles of the compiled planner code.

These were the package's NumPy code path before the compiled kernels became the only
implementation (issue 15). They are kept here, vectorised and written for clarity, as
independent oracles next to finite differences, SciPy and closed forms: the cost, its gradient
and Gauss-Newton curvature (:class:`ReferenceCost`), the Levenberg-Marquardt solve
(:func:`levenberg_marquardt`), the candidates' envelope protection and batched RK4
(:func:`protect_envelope`, :func:`simulate_candidates`), the tracking law
(:func:`fly_segment`), and the vectorised point-mass model and flatness map that
:mod:`splinecas.aircraft` and :mod:`splinecas.flatness` now compute through the kernels
(:func:`derivative`, :func:`rk4_step`, :func:`integrate`, :func:`flat_state`,
:func:`flat_inputs`, :func:`flat_derivatives`, :func:`limited_quantities`).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from splinecas.aircraft import AircraftParams, _constants, wind_array
from splinecas.candidates import EnvelopeProtection
from splinecas.cost import LIMIT_TOLERANCE, TIE_TOLERANCE, CostProblem, CostTerms, CurvatureTerms
from splinecas.flatness import FlatState, LimitedQuantities
from splinecas.solver import AffineTrajectory, SolveResult

if TYPE_CHECKING:
    from splinecas.planner import Plan
    from splinecas.simulation import TrackingGains


def yukawa(d: NDArray[np.float64], scale: float, decay: float,
           d_min: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Yukawa potential ``A exp(-alpha d) / d`` and its slope, C2-continued below d_min."""
    dc = np.maximum(d, d_min)
    e = scale * np.exp(-decay * dc)
    value = e / dc
    slope = -e * (1.0 + decay * dc) / (dc * dc)
    below = d < d_min
    if below.any():
        ad = decay * d_min
        curvature = scale * math.exp(-ad) * (2.0 + 2.0 * ad + ad * ad) / d_min**3
        h = np.minimum(d - d_min, 0.0)
        value = value + h * (slope + 0.5 * curvature * h)
        slope = slope + curvature * h
    return value, slope


def yukawa_curvature(d: NDArray[np.float64], scale: float, decay: float,
                     d_min: float) -> NDArray[np.float64]:
    """Second derivative of :func:`yukawa` (constant below ``d_min``); always positive."""
    dc = np.maximum(d, d_min)
    ad = decay * dc
    return scale * np.exp(-ad) * (2.0 + 2.0 * ad + ad * ad) / (dc * dc * dc)


def _wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


class ReferenceCost:
    """NumPy evaluation of a :class:`splinecas.cost.CostProblem` (same methods and results)."""

    def __init__(self, problem: CostProblem) -> None:
        self.problem = problem
        self.aircraft = problem.aircraft
        self.config = problem.config
        self.desired_position_m = problem.desired_position_m
        self.desired_velocity_mps = problem.desired_velocity_mps
        self.obstacle_centers_m = problem.obstacle_centers_m
        self.obstacle_radii_m = problem.obstacle_radii_m
        self.wind_mps = np.zeros(3) if problem.wind_mps is None else problem.wind_mps
        vd = self.desired_velocity_mps[-1] - self.wind_mps
        self._heading_d = math.atan2(vd[1], vd[0])
        self._gamma_d = math.atan2(vd[2], math.hypot(vd[0], vd[1]))
        lim = self.aircraft.limits.as_array()
        self._lim_lo = lim[:, 0]
        self._lim_pct = 100.0 / (lim[:, 1] - lim[:, 0])
        self._lim_hi = lim[:, 1]
        self._zone_m = self.obstacle_radii_m[:, None] + self.config.obstacle_buffer_m
        if problem.obstacle_margins_m is not None:  # the predictions' uncertainty margins
            self._zone_m = self._zone_m + problem.obstacle_margins_m
        self._n = self.desired_position_m.shape[0]
        self.n_obstacles = problem.n_obstacles
        self.obstacle_margin_m = problem.obstacle_margin_m  # plain NumPy in the package too

    def safety(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> tuple[float, bool]:
        """``(margin_m, within_limits)`` of one trajectory (CostProblem.safety)."""
        margin = math.inf
        if self.n_obstacles:
            margin = float(min(self.obstacle_margin_m(pos).min(), self._swept_margin_m(pos)))
        values = limited_quantities(self.aircraft, vel, acc, jacobian=False,
                                    wind_mps=self.wind_mps).values
        tol = LIMIT_TOLERANCE * (self._lim_hi - self._lim_lo)
        within = bool(np.all(values >= self._lim_lo - tol) and np.all(values <= self._lim_hi + tol))
        return margin, within

    def _swept_margin_m(self, pos: NDArray[np.float64]) -> float:
        """Smallest margin between grid points: the relative position linear within each step,
        its closest point by projection (vectorised over obstacles and steps)."""
        rel = pos[None, :, :] - self.obstacle_centers_m  # (K, N, 3)
        a, d = rel[:, :-1], np.diff(rel, axis=1)
        dd = np.einsum("knj,knj->kn", d, d)
        s = np.clip(-np.einsum("knj,knj->kn", a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        nearest = a + s[..., None] * d
        gap = np.sqrt(np.einsum("knj,knj->kn", nearest, nearest))
        return float((gap - self.obstacle_radii_m[:, None]).min()) if gap.size else math.inf

    def terms(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
              acc: NDArray[np.float64]) -> CostTerms:
        """The weighted cost terms of one trajectory sampled on grid points 1..N (N, 3)."""
        return self._evaluate(pos, vel, acc, gradient=False)[0]

    def batch_total(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                    acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """Total cost of a batch of trajectories (B, N, 3) -> (B,); no gradient."""
        cfg = self.config
        inv_n = 1.0 / self._n
        e = pos - self.desired_position_m
        j = cfg.position_weight * inv_n * np.einsum("bnj,bnj->b", e, e)
        e = vel - self.desired_velocity_mps
        j += cfg.speed_weight * inv_n * np.einsum("bnj,bnj->b", e, e)
        lq = limited_quantities(self.aircraft, vel, acc, jacobian=False, wind_mps=self.wind_mps)
        j += cfg.limit_weight * inv_n * self._limit_penalty(lq.values)[0].sum(axis=(-1, -2))
        if self.n_obstacles:
            rel = pos[:, None, :, :] - self.obstacle_centers_m
            dist = np.sqrt(np.einsum("bknj,bknj->bkn", rel, rel))
            y, _ = yukawa(dist - self._zone_m, cfg.obstacle_scale, cfg.obstacle_decay_per_m,
                          cfg.obstacle_margin_min_m)
            j += cfg.obstacle_weight * inv_n * y.sum(axis=(-1, -2))
        dh = _wrap(self._heading_d - lq.heading_rad[:, -1])
        dg = self._gamma_d - lq.values[:, -1, 1]
        j += cfg.heading_weight * dh * dh + cfg.flight_path_weight * dg * dg
        return np.where(np.isfinite(j), j, np.inf)

    def argmin(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> int:
        """Index of the least cost in a batch, ties to the lowest index (CostProblem.argmin)."""
        costs = self.batch_total(pos, vel, acc)
        best = float(costs.min()) if costs.size else math.inf
        if not math.isfinite(best):
            return 0
        return int(np.flatnonzero(costs <= best + TIE_TOLERANCE * (1.0 + best))[0])

    def value_and_gradient(
        self, pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Cost and its gradients w.r.t. positions, velocities, accelerations."""
        terms, grads, _ = self._evaluate(pos, vel, acc, gradient=True)
        return terms.total, grads[0], grads[1], grads[2]

    def value_gradient_curvature(
        self, pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64]
    ) -> tuple[float, tuple[NDArray[np.float64], ...], CurvatureTerms]:
        """Total cost, its gradients (d_pos, d_vel, d_acc) and the Gauss-Newton curvature."""
        terms, grads, curvature = self._evaluate(pos, vel, acc, gradient=True, curvature=True)
        return terms.total, grads, curvature

    def _limit_penalty(self, values: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        cfg = self.config
        d_lo = (values - self._lim_lo) * self._lim_pct
        d_hi = (self._lim_hi - values) * self._lim_pct
        y_lo, s_lo = yukawa(d_lo, cfg.limit_scale, cfg.limit_decay_per_pct,
                            cfg.limit_margin_min_pct)
        y_hi, s_hi = yukawa(d_hi, cfg.limit_scale, cfg.limit_decay_per_pct,
                            cfg.limit_margin_min_pct)
        return y_lo + y_hi, (s_lo - s_hi) * self._lim_pct

    def _evaluate(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                  acc: NDArray[np.float64], gradient: bool, curvature: bool = False):
        cfg = self.config
        inv_n = 1.0 / self._n
        e_pos = pos - self.desired_position_m
        e_vel = vel - self.desired_velocity_mps
        j_pos = cfg.position_weight * inv_n * float(np.einsum("nj,nj->", e_pos, e_pos))
        j_speed = cfg.speed_weight * inv_n * float(np.einsum("nj,nj->", e_vel, e_vel))

        lq = limited_quantities(self.aircraft, vel, acc, jacobian=gradient,
                                wind_mps=self.wind_mps)
        y_lim, dy_lim = self._limit_penalty(lq.values)
        j_lim = cfg.limit_weight * inv_n * float(y_lim.sum())

        j_obs = 0.0
        if self.n_obstacles:
            rel = pos[None, :, :] - self.obstacle_centers_m
            dist = np.sqrt(np.einsum("knj,knj->kn", rel, rel))
            y_obs, dy_obs = yukawa(dist - self._zone_m, cfg.obstacle_scale,
                                   cfg.obstacle_decay_per_m, cfg.obstacle_margin_min_m)
            j_obs = cfg.obstacle_weight * inv_n * float(y_obs.sum())

        dh = float(_wrap(self._heading_d - lq.heading_rad[-1]))
        dg = self._gamma_d - float(lq.values[-1, 1])
        j_term = cfg.heading_weight * dh * dh + cfg.flight_path_weight * dg * dg
        terms = CostTerms(j_pos, j_speed, j_lim, j_obs, j_term)
        if not gradient:
            return terms, None, None

        g_pos = (2.0 * cfg.position_weight * inv_n) * e_pos
        if self.n_obstacles:
            w = (cfg.obstacle_weight * inv_n) * dy_obs / np.maximum(dist, 1e-9)
            g_pos += np.einsum("kn,knj->nj", w, rel)
        dlim = (cfg.limit_weight * inv_n) * dy_lim  # (N, 5)
        g_vel = (2.0 * cfg.speed_weight * inv_n) * e_vel + np.einsum(
            "nq,nqj->nj", dlim, lq.d_velocity)
        g_acc = np.einsum("nq,nqj->nj", dlim, lq.d_acceleration)
        g_vel[-1] += -2.0 * cfg.heading_weight * dh * lq.d_heading_d_velocity[-1]
        g_vel[-1] += -2.0 * cfg.flight_path_weight * dg * lq.d_velocity[-1, 1]
        if not curvature:
            return terms, (g_pos, g_vel, g_acc), None

        if self.n_obstacles:
            # Exact Hessian of Y(|p - c| - r) w.r.t. p: Y'' u u^T + Y' (I - u u^T) / |p - c|.
            safe = np.maximum(dist, 1e-9)
            unit = rel / safe[..., None]
            scale = cfg.obstacle_weight * inv_n
            w2 = scale * yukawa_curvature(dist - self._zone_m, cfg.obstacle_scale,
                                          cfg.obstacle_decay_per_m, cfg.obstacle_margin_min_m)
            w1 = scale * dy_obs / safe
            c_pos = np.einsum("kn,kna,knb->nab", w2 - w1, unit, unit)
            c_pos += w1.sum(axis=0)[:, None, None] * np.eye(3)
        else:
            c_pos = np.zeros((self._n, 3, 3))
        d_lo = (lq.values - self._lim_lo) * self._lim_pct
        d_hi = (self._lim_hi - lq.values) * self._lim_pct
        y2 = (yukawa_curvature(d_lo, cfg.limit_scale, cfg.limit_decay_per_pct,
                               cfg.limit_margin_min_pct)
              + yukawa_curvature(d_hi, cfg.limit_scale, cfg.limit_decay_per_pct,
                                 cfg.limit_margin_min_pct))
        gh, gg = lq.d_heading_d_velocity[-1], lq.d_velocity[-1, 1]
        c_term = 2.0 * (cfg.heading_weight * np.outer(gh, gh)
                        + cfg.flight_path_weight * np.outer(gg, gg))
        curv = CurvatureTerms(c_pos, (cfg.limit_weight * inv_n) * y2 * self._lim_pct**2,
                              lq.d_velocity, lq.d_acceleration, c_term)
        return terms, (g_pos, g_vel, g_acc), curv


def _gradient(problem: CostProblem, traj: AffineTrajectory, z: NDArray[np.float64]):
    pos, vel, acc = traj.sample(z)
    f, gp, gv, ga = problem.value_and_gradient(pos, vel, acc)
    return f, (traj.p.T @ gp + traj.v.T @ gv + traj.a.T @ ga).ravel()


def _gradient_and_hessian(problem: CostProblem, traj: AffineTrajectory,
                          h_track: NDArray[np.float64], z: NDArray[np.float64]):
    pos, vel, acc = traj.sample(z)
    f, (gp, gv, ga), c = problem.value_gradient_curvature(pos, vel, acc)
    grad = traj.p.T @ gp + traj.v.T @ gv + traj.a.T @ ga  # (n_free, 3)
    m = z.shape[0]
    # Obstacles: sum_n P_ni P_nj C_n[a, b]
    h = np.einsum("ni,nj,nab->iajb", traj.p, traj.p, c.position, optimize=True)
    # Limits: J[n, q, (i, a)] = dq/dv_a V_ni + dq/da_a A_ni, weighted by Y''.
    jac = (c.d_velocity[:, :, None, :] * traj.v[:, None, :, None]
           + c.d_acceleration[:, :, None, :] * traj.a[:, None, :, None])
    jac = jac.reshape(-1, 3 * m) * np.sqrt(c.limit_weights).reshape(-1, 1)
    h = h.reshape(3 * m, 3 * m) + jac.T @ jac
    last = traj.v[-1]
    h += np.einsum("i,j,ab->iajb", last, last, c.terminal_velocity).reshape(3 * m, 3 * m)
    return f, grad.ravel(), h + h_track


def levenberg_marquardt(problem: CostProblem, traj: AffineTrajectory,
                        h_track: NDArray[np.float64], z0: NDArray[np.float64], *,
                        max_iterations: int, deadline: float = math.inf,
                        rel_tol: float = 1e-7,
                        model_hessian: NDArray[np.float64] | None = None) -> SolveResult:
    """Levenberg-Marquardt from z0 (solver.levenberg_marquardt's arguments and results)."""
    shape = z0.shape
    z = z0.ravel().copy()
    borrowed = model_hessian is not None  # until its step fails or one is accepted
    if borrowed:
        f, g = _gradient(problem, traj, z.reshape(shape))
        h = np.array(model_hessian, dtype=float)
    else:
        f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
    mu, nu = 1.0, 2.0  # start half-damped: seeds are often far from the optimum
    status, message = "iteration-limit", "iteration budget reached"
    it = 0
    while it < max_iterations:
        if time.perf_counter() > deadline:
            status, message = "time-limit", "time budget reached"
            break
        it += 1
        try:
            # Cholesky both solves and proves the damped model positive definite.
            chol = np.linalg.cholesky(h + mu * h_track)
            step = -np.linalg.solve(chol.T, np.linalg.solve(chol, g))
        except np.linalg.LinAlgError:
            if borrowed:  # the given model does not fit here: make the model at z
                f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
                borrowed = False
                continue
            mu, nu = mu * nu, nu * 2.0
            continue
        predicted = -(g @ step + 0.5 * step @ (h @ step))
        if not (math.isfinite(predicted) and predicted > 0):
            status, message = "optimal", "no descent direction left (stationary point)"
            break
        if mu <= 1.0 and predicted <= rel_tol * (1.0 + abs(f)):
            # At most half-damped, the model promises no decrease worth a trial point.
            status, message = "optimal", "predicted decrease below tolerance"
            break
        z_new = z + step
        pos, vel, acc = traj.sample(z_new.reshape(shape))
        f_new = float(problem.batch_total(pos[None], vel[None], acc[None])[0])
        actual = f - f_new
        if math.isfinite(f_new) and actual > 0:
            z = z_new
            if actual <= rel_tol * (1.0 + abs(f)) or predicted <= rel_tol * (1.0 + abs(f)):
                f = f_new
                status, message = "optimal", "relative decrease below tolerance"
                break
            f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
            borrowed = False
            rho = actual / predicted
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        elif borrowed:  # the given model's step failed: make the model at z instead
            f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
            borrowed = False
        else:
            mu, nu = mu * nu, nu * 2.0
            if mu > 1e12:
                status, message = "optimal", "no decrease possible (local minimum)"
                break
    return SolveResult(z.reshape(shape), float(f), it, status, message, h)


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
    """The candidates with envelope protection (candidates.simulate_candidates's results)."""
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


def fly_segment(aircraft: AircraftParams, x: NDArray[np.float64], u: NDArray[np.float64],
                plan: Plan, i0: int, n: int, integrate_last: bool, gains: TrackingGains,
                step_s: float, *, wind_mps: NDArray[np.float64] | None = None,
                known_wind_mps: NDArray[np.float64] | None = None):
    """The tracking law over n output steps (simulation.fly_segment's arguments and results)."""
    lo, hi = aircraft.limits.input_low, aircraft.limits.input_high
    kp, kd = gains.position_per_s2, gains.velocity_per_s
    h = step_s / gains.substeps
    smp = plan.samples
    last = plan.grid.n_steps
    winds = wind_array("wind_mps", wind_mps, n)
    known = None if known_wind_mps is None else np.asarray(known_wind_mps, dtype=float)
    if known is not None and (known.shape != (3,) or not np.all(np.isfinite(known))):
        raise ValueError(f"known_wind_mps: expected None or 3 finite numbers, "
                         f"got {known_wind_mps!r}")
    states = np.empty((n, 6))
    inputs = np.empty((n, 3))
    for j in range(n):
        i = min(i0 + j, last)
        wind = None if winds is None else winds[j]
        v_now = _velocity(x) if wind is None else _velocity(x) + wind  # ground velocity
        a_cmd = (smp.acceleration_mps2[i] + kp * (smp.position_m[i] - x[:3])
                 + kd * (smp.velocity_mps[i] - v_now))
        # inverted on the true air velocity (ground minus the true wind), as the kernel does
        u_new = flat_inputs(aircraft, v_now, a_cmd, None if wind is None else wind)
        # Inputs within their limits first: the protection's load factor assumes a legal bank.
        u_new = np.clip(np.where(np.isfinite(u_new), u_new, u), lo, hi)
        u = np.clip(protect_envelope(aircraft, x[None], u_new[None], float(x[4]),
                                     gains.envelope)[0],
                    lo, hi)
        states[j] = x
        inputs[j] = u
        if j < n - 1 or integrate_last:
            for _ in range(gains.substeps):
                x = rk4_step(aircraft, x, u, h, wind)
    return states, inputs, x, u


def _velocity(x: NDArray[np.float64]) -> NDArray[np.float64]:
    cg = math.cos(x[3])
    return np.array([x[5] * cg * math.cos(x[4]), x[5] * cg * math.sin(x[4]),
                     x[5] * math.sin(x[3])])


def limited_quantities(params: AircraftParams, vel: NDArray[np.float64],
                       acc: NDArray[np.float64], jacobian: bool = True,
                       wind_mps: NDArray[np.float64] | None = None) -> LimitedQuantities:
    """flatness.limited_quantities in NumPy: values and Jacobians of the limited quantities.

    Parameters
    ----------
    params : AircraftParams
        The aircraft.
    vel, acc : ndarray, shape (..., 3)
        Ground velocity (m/s) and acceleration (m/s^2); not checked (inner loop).
    jacobian : bool
        When False the derivative arrays are returned empty (shape (0,)).
    wind_mps : ndarray, shape (3,), optional
        Steady wind, m/s (default calm). The quantities are those of the air velocity
        ``vel - wind``; their derivatives with respect to ``vel`` are the same as with respect
        to the air velocity.
    """
    c = _constants(params)
    vel = _air(vel, wind_mps)
    k = core(params, vel, acc)
    values = np.stack([k.v, k.gamma, k.phi, k.n, k.thrust], axis=-1)
    if not jacobian:
        empty = np.empty(0)
        return LimitedQuantities(values, empty, empty, k.chi, empty)

    vx, vy, vz = vel[..., 0], vel[..., 1], vel[..., 2]
    ax, ay, fz = acc[..., 0], acc[..., 1], acc[..., 2] + c.g
    zero = np.zeros_like(vx)
    v, vh, s, q_h, q_u, n = k.v, k.vh, k.s, k.q_h, k.q_u, k.n
    v2, vh2 = v * v, vh * vh

    d_v = vel / v[..., None]                                      # dV/dvel
    d_vh = np.stack([vx / vh, vy / vh, zero], axis=-1)             # dVh/dvel
    d_gamma = np.stack([-vz * vx, -vz * vy, vh2], axis=-1) / (vh * v2)[..., None]
    d_chi = np.stack([-vy, vx, zero], axis=-1) / vh2[..., None]
    f = np.stack([ax, ay, fz], axis=-1)
    ds_dv = f / v[..., None] - (s / v2)[..., None] * vel
    ds_da = d_v
    cross = q_h * vh
    dqh_dv = np.stack([ay, -ax, zero], axis=-1) / vh[..., None] - (cross / vh2)[..., None] * d_vh
    dqh_da = np.stack([-vy, vx, zero], axis=-1) / vh[..., None]
    num = q_u * vh
    e_z = np.array([0.0, 0.0, 1.0])
    dnum_dv = fz[..., None] * d_v - vz[..., None] * ds_dv - s[..., None] * e_z
    dnum_da = v[..., None] * e_z - vz[..., None] * ds_da
    dqu_dv = dnum_dv / vh[..., None] - (num / vh2)[..., None] * d_vh
    dqu_da = dnum_da / vh[..., None]
    lift2 = np.maximum(q_h * q_h + q_u * q_u, 1e-300)
    lift = np.sqrt(lift2)
    dn_dv = (q_h[..., None] * dqh_dv + q_u[..., None] * dqu_dv) / (c.g * lift)[..., None]
    dn_da = (q_h[..., None] * dqh_da + q_u[..., None] * dqu_da) / (c.g * lift)[..., None]
    dphi_dv = (q_u[..., None] * dqh_dv - q_h[..., None] * dqu_dv) / lift2[..., None]
    dphi_da = (q_u[..., None] * dqh_da - q_h[..., None] * dqu_da) / lift2[..., None]
    dd_dspeed = 2.0 * c.half_rho_s_cd0 * v - 2.0 * c.k_w2_over_half_rho_s * n * n / (v2 * v)
    dd_dn = 2.0 * c.k_w2_over_half_rho_s * n / v2
    m = 1.0 / c.inv_m
    dt_dv = m * ds_dv + dd_dspeed[..., None] * d_v + dd_dn[..., None] * dn_dv
    dt_da = m * ds_da + dd_dn[..., None] * dn_da

    d_velocity = np.stack([d_v, d_gamma, dphi_dv, dn_dv, dt_dv], axis=-2)
    d_acceleration = np.stack([np.zeros_like(d_v), np.zeros_like(d_v), dphi_da, dn_da, dt_da],
                              axis=-2)
    return LimitedQuantities(values, d_velocity, d_acceleration, k.chi, d_chi)


# --------------------------------------------------------------------------------------------
# the point-mass model (eq. 2, corrected) and its flatness map, vectorised
# --------------------------------------------------------------------------------------------

EPS_MPS = 1e-6
"""The regularisation of the horizontal speed, ``V_h = sqrt(vx^2 + vy^2 + eps^2)``, m/s."""


def derivative(params: AircraftParams, state: NDArray[np.float64],
               inputs: NDArray[np.float64],
               wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """aircraft.derivative: ``[x_dot, y_dot, z_dot, gamma_dot, chi_dot, V_dot]`` (..., 6)."""
    c = _constants(params)
    gamma, chi, v = state[..., 3], state[..., 4], state[..., 5]
    phi, thrust, n = inputs[..., 0], inputs[..., 1], inputs[..., 2]
    cos_g, sin_g = np.cos(gamma), np.sin(gamma)
    v_sq = v * v
    drag = c.half_rho_s_cd0 * v_sq + c.k_w2_over_half_rho_s * n * n / v_sq
    g_over_v = c.g / v
    out = np.empty(np.broadcast_shapes(state.shape, (*inputs.shape[:-1], 6)))
    out[..., 0] = v * cos_g * np.cos(chi)
    out[..., 1] = v * cos_g * np.sin(chi)
    out[..., 2] = v * sin_g
    out[..., 3] = g_over_v * (n * np.cos(phi) - cos_g)
    out[..., 4] = g_over_v * n * np.sin(phi) / cos_g
    out[..., 5] = (thrust - drag) * c.inv_m - c.g * sin_g
    if wind_mps is not None:
        out[..., :3] += wind_mps
    return out


def rk4_step(params: AircraftParams, state: NDArray[np.float64], inputs: NDArray[np.float64],
             dt_s: float, wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """aircraft.rk4_step: one classical Runge-Kutta step, inputs and wind held.

    The rates do not depend on the position, and a held wind adds a constant rate to it, of
    which RK4 is exact: the wind's displacement ``dt_s * wind`` is added after the step (as
    the kernels' one RK4 step does; the same sum in exact arithmetic)."""
    k1 = derivative(params, state, inputs)
    k2 = derivative(params, state + 0.5 * dt_s * k1, inputs)
    k3 = derivative(params, state + 0.5 * dt_s * k2, inputs)
    k4 = derivative(params, state + dt_s * k3, inputs)
    out = state + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if wind_mps is not None:
        out[..., :3] += dt_s * np.asarray(wind_mps, dtype=float)
    return out


def integrate(params: AircraftParams, state0: NDArray[np.float64], inputs: NDArray[np.float64],
              dt_s: float, n_steps: int,
              wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """aircraft.integrate (valid arguments only): the states (n_steps + 1, *batch, 6)."""
    state, u = np.asarray(state0, dtype=float), np.asarray(inputs, dtype=float)
    wind = wind_array("wind_mps", wind_mps, n_steps)
    per_step = u.ndim == state.ndim + 1 and u.shape[0] == n_steps
    batch = np.broadcast_shapes(state.shape[:-1], u.shape[1:-1] if per_step else u.shape[:-1])
    state = np.broadcast_to(state, (*batch, 6)).copy()
    out = np.empty((n_steps + 1, *batch, 6))
    out[0] = state
    for i in range(n_steps):
        state = rk4_step(params, state, u[i] if per_step else u, dt_s,
                         None if wind is None else wind[i])
        out[i + 1] = state
    return out


def _air(velocity: NDArray[np.float64], wind_mps: NDArray[np.float64] | None):
    """The air velocity ``v_ground - wind`` (the velocity itself in calm air)."""
    return velocity if wind_mps is None else velocity - np.asarray(wind_mps, dtype=float)


class Core(NamedTuple):
    """The flat state and the quantities the map goes through."""

    v: NDArray[np.float64]       # speed
    vh: NDArray[np.float64]      # horizontal speed (regularised)
    gamma: NDArray[np.float64]
    chi: NDArray[np.float64]
    s: NDArray[np.float64]       # specific force along the velocity
    q_h: NDArray[np.float64]     # lift per mass, horizontal normal
    q_u: NDArray[np.float64]     # lift per mass, upward normal
    n: NDArray[np.float64]
    phi: NDArray[np.float64]
    thrust: NDArray[np.float64]
    v_dot: NDArray[np.float64]   # rates: along the velocity s = V_dot + g sin(gamma), across
    gamma_dot: NDArray[np.float64]  # it q_u = V gamma_dot + g cos(gamma)
    chi_dot: NDArray[np.float64]    # and q_h = V chi_dot cos(gamma)


def core(params: AircraftParams, vel: NDArray[np.float64], acc: NDArray[np.float64]) -> Core:
    """The flat state of air velocity and acceleration (..., 3), broadcast (eqs. 4-9 through the
    specific force, see :mod:`splinecas.flatness`)."""
    vel, acc = np.broadcast_arrays(np.asarray(vel, dtype=float), np.asarray(acc, dtype=float))
    c = _constants(params)
    vx, vy, vz = vel[..., 0], vel[..., 1], vel[..., 2]
    ax, ay, fz = acc[..., 0], acc[..., 1], acc[..., 2] + c.g
    vh2 = vx * vx + vy * vy + EPS_MPS**2
    vh = np.sqrt(vh2)
    speed = np.sqrt(vh2 + vz * vz)
    s = (vx * ax + vy * ay + vz * fz) / speed
    q_h = (vx * ay - vy * ax) / vh
    q_u = (speed * fz - vz * s) / vh
    lift = np.hypot(q_h, q_u)
    n = lift / c.g
    thrust = s / c.inv_m + c.half_rho_s_cd0 * speed * speed + c.k_w2_over_half_rho_s * n * n / (
        speed * speed)
    sin_g, cos_g = vz / speed, vh / speed
    return Core(speed, vh, np.arctan2(vz, vh), np.arctan2(vy, vx), s, q_h, q_u, n,
                np.arctan2(q_h, q_u), thrust, s - c.g * sin_g, (q_u - c.g * cos_g) / speed,
                q_h / vh)


def flat_state(params: AircraftParams, velocity_mps: NDArray[np.float64],
               acceleration_mps2: NDArray[np.float64],
               wind_mps: NDArray[np.float64] | None = None) -> FlatState:
    """flatness.flat_state (valid arguments only)."""
    k = core(params, _air(np.asarray(velocity_mps, dtype=float), wind_mps), acceleration_mps2)
    return FlatState(speed_mps=k.v, flight_path_rad=k.gamma, heading_rad=k.chi,
                     speed_rate_mps2=k.v_dot, flight_path_rate_radps=k.gamma_dot,
                     heading_rate_radps=k.chi_dot, bank_rad=k.phi, load_factor=k.n,
                     thrust_n=k.thrust)


def flat_inputs(params: AircraftParams, velocity_mps: NDArray[np.float64],
                acceleration_mps2: NDArray[np.float64],
                wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """flatness.flat_inputs: ``[phi, T, n]`` (..., 3)."""
    k = core(params, _air(velocity_mps, wind_mps), acceleration_mps2)
    return np.stack([k.phi, k.thrust, k.n], axis=-1)


def flat_derivatives(params: AircraftParams, state: NDArray[np.float64],
                     inputs: NDArray[np.float64],
                     wind_mps: NDArray[np.float64] | None = None,
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """flatness.flat_derivatives: ground velocity and acceleration (..., 3) of state and input."""
    d = derivative(params, state, inputs, wind_mps)
    gamma, chi, v = state[..., 3], state[..., 4], state[..., 5]
    g_dot, c_dot, v_dot = d[..., 3], d[..., 4], d[..., 5]
    cg, sg, cc, sc = np.cos(gamma), np.sin(gamma), np.cos(chi), np.sin(chi)
    acc = np.stack([
        v_dot * cg * cc - v * sg * g_dot * cc - v * cg * sc * c_dot,
        v_dot * cg * sc - v * sg * g_dot * sc + v * cg * cc * c_dot,
        v_dot * sg + v * cg * g_dot,
    ], axis=-1)
    return d[..., :3], acc


def pass_sides(t_s: NDArray[np.float64], relative_m: NDArray[np.float64],
               direction: NDArray[np.float64] | None = None,
               ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`splinecas.rules.compliance.pass_sides` as NumPy computed it before its kernel
    (``kernels._pass_sides_kernel``): the closest approach of each relative trajectory
    (..., N, 3), the distance there and the signed lateral miss against the relative velocity
    there (NumPy's ``np.gradient`` formulas at that sample) or a fixed ``direction``."""
    shape = relative_m.shape[:-2]
    n = relative_m.shape[-2]
    rel = relative_m.reshape(-1, n, 3)
    d2 = np.einsum("mnj,mnj->mn", rel, rel)
    k = np.argmin(d2, axis=1)
    rows = np.arange(rel.shape[0])
    r = rel[rows, k]
    if direction is None:
        u = _derivative_at(t_s, rel, rows, k)
    else:
        u = np.broadcast_to(direction, r.shape)
    h = np.hypot(u[:, 0], u[:, 1])
    cross = u[:, 0] * r[:, 1] - u[:, 1] * r[:, 0]
    lateral = np.where(h > 1e-12, cross / np.where(h > 1e-12, h, 1.0), 0.0)
    return k.reshape(shape), np.sqrt(d2[rows, k]).reshape(shape), lateral.reshape(shape)


def _derivative_at(t_s: NDArray[np.float64], f: NDArray[np.float64], rows: NDArray[np.int64],
                   k: NDArray[np.int64]) -> NDArray[np.float64]:
    """``np.gradient(f, t_s, axis=1)[rows, k]`` of trajectories ``f`` (M, N, 3), (M, 3)."""
    t = np.asarray(t_s, dtype=float)
    n = t.size
    km = np.maximum(k - 1, 0)
    kp = np.minimum(k + 1, n - 1)
    f0, fm, fp = f[rows, k], f[rows, km], f[rows, kp]
    hs = (t[k] - t[km])[:, None]
    hd = (t[kp] - t[k])[:, None]
    inner = ((k > 0) & (k < n - 1))[:, None]
    a = np.where(inner, hs, 1.0)
    b = np.where(inner, hd, 1.0)
    centred = (a * a * fp + (b * b - a * a) * f0 - b * b * fm) / (a * b * (a + b))
    forward = (fp - f0) / np.where(hd > 0, hd, 1.0)
    backward = (f0 - fm) / np.where(hs > 0, hs, 1.0)
    return np.where(inner, centred, np.where((k == 0)[:, None], forward, backward))
