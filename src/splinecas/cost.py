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
- Limit margins (eq. 28, as corrected in ``docs/errata.md``): for a quantity ``x`` limited to
  ``[lo, hi]`` the two margins ``100 (x - lo) / (hi - lo)`` and ``100 (hi - x) / (hi - lo)``
  (percent of the interval) each get a penalty, for speed, flight-path angle, bank, load factor
  and thrust.
- Obstacle margin (eqs. 29, 34): distance to the sphere's surface minus a safety buffer.
- The running sum is divided by N (a time average) so that the weights do not depend on the
  grid resolution; the paper's plain sum is the same up to scaling the weights.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import kernels
from ._checks import real_number
from .aircraft import AircraftLimits, AircraftParams

__all__ = ["LIMIT_TOLERANCE", "TIE_TOLERANCE", "CostConfig", "CostProblem", "CostTerms",
           "CurvatureTerms"]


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
    side_weight : float
        ``w_side`` of the side-of-passing term, per m^2 (:attr:`CostProblem.side_directions`,
        ``docs/rules.md``). The term is a wall, a quadratic hinge: 1.0 is 10^4 times
        ``position_weight``, so that a few metres the wrong way already cost (0.1 left 1 m
        wrong-way jogs). It acts only on problems with side directions; 0 disables it.
    side_pass_window_s : float
        Half-width of the window around the best seed's closest approach on which a
        *required* side (the rules of the air) is also held by the pass itself, s: the plan's
        offset across the relative velocity must reach the zone and buffer beyond the other
        aircraft's predicted centre there (a negative allowance, ``docs/rules.md``). Without
        it a plan that holds its reference, or speeds up along it, passes on the wrong side at
        no cost when the other drifts across (measured: 12 of 14 misses).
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
    side_weight: float = 1.0
    side_pass_window_s: float = 2.0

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

    def obstacle_cutoff_m(self, tolerance: float = 1e-13) -> float:
        """Margin beyond the buffer past which an obstacle's weighted penalty is below
        ``tolerance`` at every grid point, m (inf without decay).

        The compiled cost skips the penalty past the cutoff of 1e-30 (no exponential is
        evaluated for far obstacles; the plans do not change), and the planner keeps only the
        static obstacles within the cutoff of 1e-13 of its plan
        (:meth:`splinecas.planner.Planner.plan`).
        """
        a, alpha = self.obstacle_scale * self.obstacle_weight, self.obstacle_decay_per_m
        if a <= tolerance:
            return self.obstacle_margin_min_m
        if alpha <= 0.0:
            return math.inf
        # A exp(-alpha d) / d <= tol  <=  d >= (ln(A / tol) - ln d) / alpha, from d >= d_min
        d = max(self.obstacle_margin_min_m, 1.0)
        for _ in range(60):
            d = max(d, (math.log(a / tolerance) - math.log(d)) / alpha)
            if a * math.exp(-alpha * d) / d <= tolerance:
                break
        return d

    def __post_init__(self) -> None:
        for f in fields(self):
            # stored as floats: an int weight (position_weight=1) made Numba compile the
            # kernels again, for another argument type, inside the first replan (8 s)
            object.__setattr__(self, f.name, real_number(f.name, getattr(self, f.name),
                                                         non_negative=True))
        for name in ("limit_margin_min_pct", "obstacle_margin_min_m", "limit_scale"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: expected a positive number")


class _cached:
    """``functools.cached_property`` without its lock (Python 3.11 takes one on every first
    access: a microsecond each, and a replan builds several problems): the value is computed
    once per instance and stored in its ``__dict__``, which later look-ups read directly."""

    def __init__(self, func):
        self.func = func
        self.name = func.__name__
        self.__doc__ = func.__doc__

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, instance, owner=None):
        if instance is None:
            return self
        value = self.func(instance)
        instance.__dict__[self.name] = value
        return value


LIMIT_TOLERANCE = 1e-6
"""A limit counts as kept within this fraction of its range (:meth:`CostProblem.safety`)."""
TIE_TOLERANCE = 1e-9
"""Relative difference below which two costs count as equal in :meth:`CostProblem.argmin`."""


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


class CostTerms(NamedTuple):
    """The cost split into its terms (each already weighted); ``total`` is their sum.

    ``position`` includes the side-of-passing term when the problem has one (a penalty on
    the position's offset from the reference too; :meth:`CostProblem.side_value` gives it
    alone)."""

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
    Every evaluation runs the compiled kernels of :mod:`splinecas.kernels` (one
    implementation: a single trajectory is a batch of one).

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft (limits, drag polar).
    config : CostConfig
        Weights and penalty shapes.
    desired_position_m : ndarray, shape (N, 3)
        The reference's positions on the grid, m.
    desired_velocity_mps : ndarray, shape (N, 3)
        The reference's (ground) velocities on the grid, m/s.
    obstacle_centers_m : ndarray, shape (K, N, 3)
        Predicted obstacle centres on the grid, m.
    obstacle_radii_m : ndarray, shape (K,)
        Protection radii, m.
    wind_mps : ndarray, shape (3,), optional
        The known steady wind, m/s (default calm). Positions and velocities are
        ground-relative; the limit terms and the terminal heading and flight path are those of
        the air velocity ``v - wind`` (the desired ones of ``v_desired - wind``, the crab that
        flies the reference's track).
    obstacle_margins_m : ndarray, shape (K, N), optional
        Uncertainty margins of the predictions on the grid, m (default none): the cost keeps
        ``radius + margin + obstacle_buffer_m`` clear; :meth:`safety` measures to the radius.
    side_directions : ndarray, shape (S, N, 3), optional
        The side-of-passing term (``docs/rules.md``): for each of S required sides, the unit
        vector ``d_sn`` at each grid point that points towards that side, zero where the
        requirement is inactive (after the closest approach). The term is
        ``(side_weight / N) sum_s sum_n max(0, -(p_n - p_n^d) . d_sn - a_s)^2``, counted in
        the position term. Default None: no term.
    side_allowance_m : ndarray, shape (S,), optional
        The allowances ``a_s``, m (default zeros): the wrong-way offset charged from. A
        negative allowance asks for an offset of at least ``-a_s`` towards the side (the
        pass rows of a required side, ``docs/rules.md``).
    """

    aircraft: AircraftParams
    config: CostConfig
    desired_position_m: NDArray[np.float64]
    desired_velocity_mps: NDArray[np.float64]
    obstacle_centers_m: NDArray[np.float64]
    obstacle_radii_m: NDArray[np.float64]
    wind_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    obstacle_margins_m: NDArray[np.float64] | None = None
    side_directions: NDArray[np.float64] | None = None
    side_allowance_m: NDArray[np.float64] | None = None

    @_cached
    def params(self) -> kernels.CostParams:
        """The kernels' scalars: weights, shapes, drag polar, desired terminal air angles (and
        the side-of-passing term's arrays)."""
        # (Python floats: the same IEEE differences as NumPy's, at a tenth of the cost)
        wx = wy = wz = 0.0
        if self.wind_mps is not None:
            wx, wy, wz = np.asarray(self.wind_mps, dtype=float).reshape(3).tolist()
        vx, vy, vz = np.asarray(self.desired_velocity_mps[-1], dtype=float).tolist()
        vx, vy, vz = vx - wx, vy - wy, vz - wz
        sdir, sallow = self._side_arrays
        return kernels.cost_params(self.aircraft, self.config, math.atan2(vy, vx),
                                   math.atan2(vz, math.hypot(vx, vy)), (wx, wy, wz),
                                   sdir, sallow)

    @_cached
    def _side_arrays(self) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """The side term's arrays, checked against the grid (None, None without the term)."""
        if self.side_directions is None:
            return None, None
        n = self.desired_position_m.shape[0]
        d = np.array(self.side_directions, dtype=float)
        if d.ndim != 3 or d.shape[1:] != (n, 3) or not np.isfinite(d).all():
            raise ValueError(f"side_directions: expected finite values of shape (S, {n}, 3), "
                             f"got {d.shape}")
        a = (np.zeros(d.shape[0]) if self.side_allowance_m is None
             else np.array(self.side_allowance_m, dtype=float).reshape(-1))
        if a.shape != (d.shape[0],) or not np.isfinite(a).all():
            raise ValueError(f"side_allowance_m: expected {d.shape[0]} finite numbers")
        return d, a

    def side_value(self, pos: NDArray[np.float64]) -> float:
        """The side-of-passing term alone (weighted) of one trajectory's positions (N, 3)."""
        d, a = self._side_arrays
        if d is None or not d.shape[0]:
            return 0.0
        u = -np.einsum("nj,snj->sn", np.asarray(pos, dtype=float) - self.desired_position_m,
                       d) - a[:, None]
        h = np.where(np.any(d != 0.0, axis=2), np.maximum(u, 0.0), 0.0)
        return self.config.side_weight / pos.shape[0] * float(np.sum(h * h))

    @_cached
    def limit_table(self) -> NDArray[np.float64]:
        """Rows: lower limits, upper limits, ``100 / (hi - lo)``; columns in the order of
        :meth:`splinecas.aircraft.AircraftLimits.names`, shape (3, N_LIMITS)."""
        return _limit_table(self.aircraft.limits)

    @_cached
    def _arrays(self) -> tuple[NDArray[np.float64], ...]:
        """The kernels' arrays after the scalars: limits, reference, centres, zone radii."""
        # writable C-contiguous copies: one array type per argument, so that nothing compiles
        # again for read-only or strided inputs (ObstacleField's arrays are read-only)
        # (no copy of arrays that already are: the kernels only read them)
        n = self.desired_position_m.shape[0]
        centers = _f64(self.obstacle_centers_m).reshape(-1, n, 3)
        zone = np.empty(centers.shape[:2])
        zone[:] = np.asarray(self.obstacle_radii_m, dtype=float)[:, None] + \
            self.config.obstacle_buffer_m
        if self.obstacle_margins_m is not None:
            zone += np.asarray(self.obstacle_margins_m, dtype=float).reshape(zone.shape)
        return (self.limit_table, _f64(self.desired_position_m),
                _f64(self.desired_velocity_mps), centers, zone)

    @_cached
    def _radii(self) -> NDArray[np.float64]:
        """The protection radii per obstacle and grid point (K, N), for the safety kernel."""
        radii = np.empty((self.n_obstacles, self.desired_position_m.shape[0]))
        radii[:] = np.asarray(self.obstacle_radii_m, dtype=float)[:, None]
        return radii

    def with_sides(self, side_directions: NDArray[np.float64],
                   side_allowance_m: NDArray[np.float64]) -> CostProblem:
        """This problem with another side-of-passing term (``side_directions``,
        ``side_allowance_m`` as in the constructor).

        The derived arrays that do not depend on the sides (limits, reference, obstacle
        centres and zones) are shared with this problem instead of built again: the planner
        adds the held sides to each replan's full and coarse problems."""
        out = replace(self, side_directions=side_directions, side_allowance_m=side_allowance_m)
        for name in ("limit_table", "_arrays", "_radii"):
            if name in self.__dict__:  # (the _cached values computed so far)
                out.__dict__[name] = self.__dict__[name]
        return out

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles K."""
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
        lim, _, _, centers, _ = self._arrays
        margin, within = kernels.need("_safety_kernel")(
            self.params, lim, centers, self._radii,
            _f64(pos), _f64(vel), _f64(acc), _limit_tolerance(self.aircraft.limits))
        return float(margin), bool(within)

    def batch_terms(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                    acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """The five weighted terms (position, speed, limits, obstacles, terminal) of a batch of
        trajectories (B, N, 3) -> (B, N_TERMS): the one evaluation of the cost's value."""
        out = np.empty((pos.shape[0], kernels.N_TERMS))
        kernels.need("_batch_kernel")(self.params, *self._arrays, _f64(pos), _f64(vel),
                                      _f64(acc), out)
        return out

    def terms(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
              acc: NDArray[np.float64]) -> CostTerms:
        """The weighted cost terms of one trajectory sampled on grid points 1..N (N, 3)."""
        return CostTerms(*(float(t) for t in self.batch_terms(pos[None], vel[None],
                                                              acc[None])[0]))

    def batch_total(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
                    acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """Total cost of a batch of trajectories (B, N, 3) -> (B,); non-finite costs as inf."""
        t = self.batch_terms(pos, vel, acc)
        j = t[:, 0] + t[:, 1]
        j += t[:, 2]
        j += t[:, 3]
        j += t[:, 4]
        return np.where(np.isfinite(j), j, np.inf)

    def argmin(self, pos: NDArray[np.float64], vel: NDArray[np.float64],
               acc: NDArray[np.float64]) -> int:
        """Index of the trajectory of least cost in a batch (B, N, 3).

        Costs within ``TIE_TOLERANCE (1 + J_min)`` of the least are ties, won by the lowest
        index: mirror-symmetric seeds (left and right of a head-on intruder) cost the same up
        to rounding, and the choice must not depend on how the sums were rounded. The kernel
        stops scoring a trajectory once it has lost (branch and bound). Index 0 if no cost is
        finite.
        """
        # the kernel takes points first, (N, B, 3): no copy when the batch is a transposed
        # view of such an array (as the planner's seed samples are)
        return int(kernels.need("_argmin_kernel")(
            self.params, *self._arrays, *(_f64(np.asarray(a).transpose(1, 0, 2))
                                          for a in (pos, vel, acc)), TIE_TOLERANCE))

    def value_and_gradient(
        self, pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Total cost and its gradients w.r.t. the sampled positions, velocities, accelerations.

        Returns
        -------
        cost : float
        d_pos, d_vel, d_acc : ndarray, shape (N, 3)
        """
        gp, gv, ga = np.empty(pos.shape), np.empty(pos.shape), np.empty(pos.shape)
        j = kernels.need("_vg_kernel")(self.params, *self._arrays, _f64(pos), _f64(vel),
                                       _f64(acc), gp, gv, ga)
        return j, gp, gv, ga

    __call__ = value_and_gradient

    def value_gradient_curvature(
        self, pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64]
    ) -> tuple[float, tuple[NDArray[np.float64], ...], CurvatureTerms]:
        """Total cost, its gradients (d_pos, d_vel, d_acc) and the Gauss-Newton curvature."""
        n = pos.shape[0]
        gp, gv, ga = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        n_lim = kernels.N_LIMITS
        jvs, jas = np.empty((n, n_lim, 3)), np.empty((n, n_lim, 3))
        wlim, cpos, cterm = np.empty((n, n_lim)), np.empty((n, 3, 3)), np.empty((3, 3))
        j = kernels.need("_vgc_kernel")(self.params, *self._arrays, _f64(pos), _f64(vel),
                                        _f64(acc), gp, gv, ga, jvs, jas, wlim, cpos, cterm)
        return j, (gp, gv, ga), CurvatureTerms(cpos, wlim, jvs, jas, cterm)


_f64 = kernels.carray


@functools.lru_cache(maxsize=64)
def _limit_tolerance(limits: AircraftLimits) -> NDArray[np.float64]:
    """:meth:`CostProblem.safety`'s tolerance per limit, ``LIMIT_TOLERANCE`` of each range
    (cached: shared, never written)."""
    lim = _limit_table(limits)
    return LIMIT_TOLERANCE * (lim[1] - lim[0])


@functools.lru_cache(maxsize=64)
def _limit_table(limits: AircraftLimits) -> NDArray[np.float64]:
    """:attr:`CostProblem.limit_table` of some limits (cached: shared, never written)."""
    lim = limits.as_array()
    return np.ascontiguousarray(np.stack([lim[:, 0], lim[:, 1],
                                          100.0 / (lim[:, 1] - lim[:, 0])]))
