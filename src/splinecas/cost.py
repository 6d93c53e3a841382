"""The planner's cost (paper eqs. 27-35) and its analytic gradient.

For a sampled local trajectory on the grid points ``k = 1..N``::

    J = (1/N) sum_k [ w_pos |p_k - p_k^d|^2 + w_speed |v_k - v_k^d|^2
                      + w_limit sum_j Y_lim(d_jk) + w_obstacle sum_o Y_obs(d_ok) ]
        + w_heading wrap(chi_N^d - chi_N)^2 + w_flight_path (gamma_N^d - gamma_N)^2

- ``Y(d) = A exp(-alpha d) / d`` is the Yukawa potential (eqs. 27, 29). Below ``d_min`` it is
  continued by its second-order Taylor polynomial at ``d_min`` instead of the paper's flat
  clamp: a flat clamp has zero gradient, so a gradient solver that found itself inside a zone
  or past a limit could not leave; the quadratic keeps the value finite, the gradient pointing
  out and growing with the depth of the violation.
- Limit margins (eq. 28, as corrected in ``ERRATA.md``): for a quantity ``x`` limited to
  ``[lo, hi]`` the two margins ``100 (x - lo) / (hi - lo)`` and ``100 (hi - x) / (hi - lo)``
  (percent of the interval) each get a penalty, for speed, flight-path angle, bank, load factor
  and thrust.
- Obstacle margin (eqs. 29, 34): distance to the sphere's surface minus a safety buffer.
- The running sum is divided by N (a time average) so that the weights do not depend on the
  grid resolution; the paper's plain sum is the same up to scaling the weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._checks import real_number
from .aircraft import AircraftParams
from .flatness import limited_quantities

__all__ = ["CostConfig", "CostProblem", "CostTerms", "CurvatureTerms", "yukawa",
           "yukawa_curvature"]


@dataclass(frozen=True)
class CostConfig:
    """Weights and penalty shapes of the cost.

    The defaults were chosen by experiment on the closed loop (see ``docs/method.md``,
    "Choosing the weights"): tracking weights so that a 100 m offset is recovered within about
    a third of the horizon without approaching a limit; penalties that are walls at the
    buffer and at the last few percent of each limit, so that a plan keeps the buffer and the
    limits while tracking within a few percent of the hard-constrained optimum.
    :meth:`long_range` gives the earlier, wider-margin shapes.

    Parameters
    ----------
    position_weight : float
        ``w_pos``, per m^2.
    speed_weight : float
        ``w_speed``, per (m/s)^2.
    limit_weight : float
        ``w_limit`` multiplying the limit penalties.
    limit_scale : float
        ``A_p`` of the limit penalty.
    limit_decay_per_pct : float
        ``alpha_p``, per percent of margin.
    limit_margin_min_pct : float
        ``d_min`` of the limit penalty, percent.
    obstacle_weight : float
        ``w_obstacle`` multiplying the obstacle penalties.
    obstacle_scale : float
        ``A_ob``, m (the potential is ``A exp(-alpha d) / d``).
    obstacle_decay_per_m : float
        ``alpha_ob``, per m.
    obstacle_margin_min_m : float
        ``d_min`` of the obstacle penalty, m.
    obstacle_buffer_m : float
        Extra clearance added to every protection zone's radius inside the cost, m: the
        closed loop tracks the plan with a small error, so the plan keeps a buffer.
    heading_weight : float
        ``lambda_t lambda_h``, per rad^2.
    flight_path_weight : float
        ``lambda_t lambda_f``, per rad^2.
    """

    position_weight: float = 1.0e-4
    speed_weight: float = 2.0e-3
    limit_weight: float = 1.0
    limit_scale: float = 200.0
    limit_decay_per_pct: float = 2.0
    limit_margin_min_pct: float = 1.0
    obstacle_weight: float = 1.0
    obstacle_scale: float = 3.0
    obstacle_decay_per_m: float = 0.5
    obstacle_margin_min_m: float = 1.0
    obstacle_buffer_m: float = 20.0
    heading_weight: float = 1.0
    flight_path_weight: float = 1.0

    @classmethod
    def long_range(cls, **overrides: float) -> CostConfig:
        """The first default's penalty shapes: an obstacle potential that reaches about 100 m
        past the buffer (``A = 2000``, ``alpha = 0.05 /m``) and gentler limit walls
        (``alpha = 0.5 /%``).

        Plans then turn away earlier and keep 40-85 m beyond the buffer on the built-in
        scenarios instead of about 1 m, at about twice the tracking cost of the
        hard-constrained optimum; the solve is less stiff (p90 24 iterations instead of
        45-60). ``overrides`` sets other fields.
        """
        values = {"obstacle_scale": 2.0e3, "obstacle_decay_per_m": 0.05,
                  "limit_decay_per_pct": 0.5}
        values.update(overrides)
        return cls(**values)

    def __post_init__(self) -> None:
        for f in fields(self):
            real_number(f.name, getattr(self, f.name), non_negative=True)
        for name in ("limit_margin_min_pct", "obstacle_margin_min_m", "limit_scale"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive number")


LIMIT_TOLERANCE = 1e-6
"""A limit counts as kept within this fraction of its range (:meth:`CostProblem.safety`)."""
TIE_TOLERANCE = 1e-9
"""Relative difference below which two costs count as equal in :meth:`CostProblem.argmin`."""


def yukawa(d: NDArray[np.float64], scale: float, decay: float,
           d_min: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Yukawa potential ``A exp(-alpha d) / d`` and its derivative, C2-continued below d_min.

    Parameters
    ----------
    d : ndarray
        Margins (same unit as ``1 / decay`` and ``d_min``).
    scale, decay, d_min : float
        ``A``, ``alpha`` and the margin below which the tangent line is used.

    Returns
    -------
    value, slope : ndarray
        ``Y(d)`` and ``dY/dd``.
    """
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


class CurvatureTerms(NamedTuple):
    """Pieces of the Gauss-Newton Hessian of the cost, per grid point (N points).

    For the limit penalties ``Y(d(v, a))`` the second derivatives of the margins are dropped
    (Gauss-Newton: ``Y''(d) grad d grad d^T``, positive semi-definite because ``Y'' > 0``). The
    obstacle penalties' Hessian with respect to position is exact (it can be indefinite: the
    solver's damping takes care of that).
    """

    position: NDArray[np.float64]         # (N, 3, 3) obstacle Hessian w.r.t. position (exact)
    limit_weights: NDArray[np.float64]    # (N, 5) weighted Y'' of each limited quantity
    d_velocity: NDArray[np.float64]       # (N, 5, 3) Jacobians of the limited quantities
    d_acceleration: NDArray[np.float64]   # (N, 5, 3)
    terminal_velocity: NDArray[np.float64]  # (3, 3) terminal-term curvature w.r.t. v_N


def _wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


class CostTerms(NamedTuple):
    """The cost split into its terms (each already weighted); ``total`` is their sum."""

    position: float
    speed: float
    limits: float
    obstacles: float
    terminal: float

    @property
    def total(self) -> float:
        return self.position + self.speed + self.limits + self.obstacles + self.terminal


@dataclass(frozen=True, eq=False)
class CostProblem:
    """The cost of one replan: desired trajectory and predicted obstacles on the grid.

    All arrays cover grid points ``1..N`` (the start point is fixed by the initial state).

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft (limits, drag polar).
    config : CostConfig
        Weights and penalty shapes.
    desired_position_m, desired_velocity_mps : ndarray, shape (N, 3)
        The reference on the grid.
    obstacle_centers_m : ndarray, shape (K, N, 3)
        Predicted obstacle centres on the grid.
    obstacle_radii_m : ndarray, shape (K,)
        Protection radii, m.
    wind_mps : ndarray, shape (3,), optional
        The known steady wind, m/s (default calm). Positions and velocities are
        ground-relative; the limit terms and the terminal heading and flight path are those of
        the air velocity ``v - wind`` (the desired ones of ``v_desired - wind``, the crab that
        flies the reference's track).
    """

    aircraft: AircraftParams
    config: CostConfig
    desired_position_m: NDArray[np.float64]
    desired_velocity_mps: NDArray[np.float64]
    obstacle_centers_m: NDArray[np.float64]
    obstacle_radii_m: NDArray[np.float64]
    wind_mps: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        wind = np.zeros(3) if self.wind_mps is None else np.asarray(self.wind_mps, dtype=float)
        object.__setattr__(self, "wind_mps", wind)
        vd = self.desired_velocity_mps[-1] - wind
        set_ = object.__setattr__
        set_(self, "_heading_d", math.atan2(vd[1], vd[0]))
        set_(self, "_gamma_d", math.atan2(vd[2], math.hypot(vd[0], vd[1])))
        lim = self.aircraft.limits.as_array()
        set_(self, "_lim_lo", lim[:, 0])
        set_(self, "_lim_pct", 100.0 / (lim[:, 1] - lim[:, 0]))
        set_(self, "_lim_hi", lim[:, 1])
        set_(self, "_zone_m", self.obstacle_radii_m[:, None] + self.config.obstacle_buffer_m)
        set_(self, "_n", self.desired_position_m.shape[0])

    @property
    def n_obstacles(self) -> int:
        return self.obstacle_radii_m.shape[0]

    def obstacle_margin_m(self, position_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Distance outside each protection zone (negative inside), (..., K, N)."""
        rel = position_m[..., None, :, :] - self.obstacle_centers_m
        return np.sqrt(np.einsum("...j,...j->...", rel, rel)) - self.obstacle_radii_m[:, None]

    def safety(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> tuple[float, bool]:
        """Whether one trajectory (N, 3) is safe: ``(margin_m, within_limits)``.

        ``margin_m`` is the smallest distance outside a protection zone (no buffer; negative
        inside; inf without obstacles); ``within_limits`` whether speed, flight path, bank,
        load factor and thrust stay within their limits to ``LIMIT_TOLERANCE`` of each range.
        """
        margin = math.inf
        if self.n_obstacles:
            margin = float(self.obstacle_margin_m(pos).min())
        values = limited_quantities(self.aircraft, vel, acc, jacobian=False,
                                    wind_mps=self.wind_mps).values
        tol = LIMIT_TOLERANCE * (self._lim_hi - self._lim_lo)
        within = bool(np.all(values >= self._lim_lo - tol) and np.all(values <= self._lim_hi + tol))
        return margin, within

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
        """Index of the trajectory of least cost in a batch (B, N, 3).

        Costs within ``TIE_TOLERANCE (1 + J_min)`` of the least are ties, won by the lowest
        index: mirror-symmetric seeds (left and right of a head-on intruder) cost the same up
        to rounding, and the choice must not depend on how the sums were rounded (the
        compiled twin rounds differently, and stops scoring a trajectory once it has lost).
        Index 0 if no cost is finite.
        """
        costs = self.batch_total(pos, vel, acc)
        best = float(costs.min()) if costs.size else math.inf
        if not math.isfinite(best):
            return 0
        return int(np.flatnonzero(costs <= best + TIE_TOLERANCE * (1.0 + best))[0])

    def value_and_gradient(
        self, pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Total cost and its gradients w.r.t. the sampled positions, velocities, accelerations.

        Returns
        -------
        cost : float
        d_pos, d_vel, d_acc : ndarray, shape (N, 3)
        """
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
