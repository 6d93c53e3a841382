"""Replan problems for the benchmark, and the numeric form every method solves.

A :class:`ReplanProblem` is everything :meth:`splinecas.planner.Planner.plan` receives at one
replan: the state, the time, the reference, the obstacles, the current inputs and the plan being
flown. Two sets are collected from the built-in scenarios:

- ``"initial"``: the initial state of every scenario (t = 0, steady inputs, no previous plan);
- ``"closed-loop"``: the states at which :func:`splinecas.simulation.simulate` replans, rebuilt
  from the simulation result exactly as the loop passed them to the planner (state at the
  replan time, the inputs held over the previous step, the previous plan flown). The loop's
  first replan is the initial problem again and is not repeated.

:class:`ProblemData` is the numeric problem on a :class:`splinecas.profile.ProfileGrid`: start
position, initial conditions (velocity, acceleration, jerk, computed exactly as the planner
does), the reference and the predicted obstacle centres on the grid. Every method is scored on
the same :class:`ProblemData` by :func:`evaluate`:

- *tracking cost*: ``terms.position + terms.speed`` of splinecas's own cost (its weights, the
  time average over grid points ``1..N``), without any penalty term;
- *clearance*: the smallest predicted distance to the protection zones' surfaces over grid
  points ``1..N`` (no buffer; negative inside), ``inf`` without obstacles;
- *limit excess*: the largest excursion of speed, flight path, bank, load factor or thrust
  beyond its interval, as a fraction of the interval width (0 when within limits).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..cost import CostProblem
from ..flatness import limited_quantities
from ..obstacles import ObstacleField
from ..planner import Plan, Planner, PlannerConfig
from ..profile import ProfileGrid, TrajectorySamples
from ..reference import Reference
from ..scenario import Scenario, builtin_scenario_names, load_scenario

__all__ = [
    "Evaluation",
    "ProblemData",
    "ReplanProblem",
    "closed_loop_problems",
    "collect_problems",
    "evaluate",
    "initial_problem",
    "problem_data",
]

ZONE_TOLERANCE_M = 1e-2
"""A trajectory counts as entering a zone when its clearance is below minus this, m."""
LIMIT_TOLERANCE = 1e-4
"""A trajectory counts as exceeding a limit beyond this fraction of the interval width."""


@dataclass(frozen=True, eq=False)
class ReplanProblem:
    """The inputs of one call of :meth:`splinecas.planner.Planner.plan`.

    Parameters
    ----------
    scenario : Scenario
        The scenario (aircraft, reference, obstacles, planner settings).
    kind : str
        ``"initial"`` or ``"closed-loop"``.
    index : int
        Index of the replan in the closed loop (0 for the initial problem).
    t_s : float
        Replan time, s.
    state : ndarray, shape (6,)
        ``[x, y, z, gamma, chi, V]`` (m, rad, m/s).
    inputs : ndarray, shape (3,)
        ``[phi, T, n]`` current inputs (rad, N, -).
    previous : Plan or None
        The plan being flown (warm start and initial jerk), None at the start.
    reason : str
        ``"initial"``, ``"periodic"`` or ``"pop-up"``.
    """

    scenario: Scenario
    kind: str
    index: int
    t_s: float
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    previous: Plan | None
    reason: str

    @property
    def name(self) -> str:
        """A short label, ``"<scenario>@<t> s"``."""
        return f"{self.scenario.name}@{self.t_s:g}s"

    @property
    def reference(self) -> Reference:
        """The scenario's reference trajectory."""
        return self.scenario.reference

    @property
    def obstacles(self) -> ObstacleField:
        """The obstacles known at the replan time."""
        return ObstacleField.from_obstacles(self.scenario.obstacles).known_at(self.t_s)

    def plan(self, planner: Planner) -> Plan:
        """Solve the problem with splinecas (what the benchmark times)."""
        return planner.plan(self.state, self.t_s, self.reference, self.obstacles,
                            inputs=self.inputs, previous=self.previous, allow_inside=True)


def planner_for(scenario: Scenario, **overrides: object) -> Planner:
    """A :class:`Planner` configured from the scenario's ``planner`` section."""
    from ..simulation import planner_config_for

    return Planner(scenario.aircraft, planner_config_for(scenario, **overrides))


def initial_problem(scenario: Scenario) -> ReplanProblem:
    """The replan problem at a scenario's initial state."""
    x = scenario.ownship.state()
    planner = planner_for(scenario)
    return ReplanProblem(scenario, "initial", 0, 0.0, x, planner.steady_inputs(x), None,
                         "initial")


def closed_loop_problems(scenario: Scenario, *, limit: int | None = None) -> list[ReplanProblem]:
    """The problems at which the closed loop replans (after the initial one).

    Runs :func:`splinecas.simulation.simulate` once.

    Parameters
    ----------
    scenario : Scenario
        The scenario to fly.
    limit : int, optional
        Keep at most this many problems, evenly spread over the run.
    """
    from ..simulation import simulate

    result = simulate(scenario, keep_plans=True)
    step = scenario.planner.step_s
    x0 = scenario.ownship.state()
    steady = planner_for(scenario).steady_inputs(x0)
    out: list[ReplanProblem] = []
    for i, record in enumerate(result.replans):
        if i == 0:
            continue  # identical to the initial problem
        k = round(record.t_s / step)
        # The loop replans at step k before computing that step's inputs: the inputs it
        # passes are the ones applied on the previous step.
        u = result.inputs[k - 1] if k > 0 else steady
        previous = result.plans[i - 1] if len(result.plans) == len(result.replans) else None
        out.append(ReplanProblem(scenario, "closed-loop", i, float(record.t_s),
                                 result.state[k].copy(), np.asarray(u, float).copy(), previous,
                                 record.reason))
    if limit is not None and len(out) > limit:
        keep = np.unique(np.linspace(0, len(out) - 1, max(limit, 1)).round().astype(int))
        out = [out[j] for j in keep]
    return out


def collect_problems(names: Sequence[str] | None = None, *, closed_loop: bool = True,
                     per_scenario: int | None = None) -> list[ReplanProblem]:
    """Initial-state and closed-loop replan problems of built-in (or named) scenarios.

    Parameters
    ----------
    names : sequence of str, optional
        Scenario files or built-in names (default: every built-in scenario).
    closed_loop : bool
        Also collect the closed-loop replans (one simulation per scenario).
    per_scenario : int, optional
        At most this many closed-loop problems per scenario.
    """
    names = builtin_scenario_names() if names is None else tuple(names)
    problems: list[ReplanProblem] = []
    for name in names:
        scenario = load_scenario(name)
        problems.append(initial_problem(scenario))
        if closed_loop:
            problems.extend(closed_loop_problems(scenario, limit=per_scenario))
    return problems


@dataclass(frozen=True, eq=False)
class ProblemData:
    """A replan problem in numbers, on a profile grid (what every method optimises).

    Attributes
    ----------
    problem : ReplanProblem
        The source problem.
    grid : ProfileGrid
        Parameterisation and grid.
    config : PlannerConfig
        splinecas's planner configuration (supplies the cost weights).
    position0_m : ndarray, shape (3,)
        Start position, m.
    initial : ndarray, shape (3, 3)
        Initial velocity, acceleration and jerk (rows) per axis, as the planner computes them.
    desired_position_m, desired_velocity_mps : ndarray, shape (N, 3)
        The reference on grid points ``1..N``.
    obstacle_centers_m : ndarray, shape (K, N, 3)
        Predicted centres of the known obstacles on grid points ``1..N``.
    obstacle_radii_m : ndarray, shape (K,)
        Protection radii, m.
    cost : CostProblem
        splinecas's cost on this problem (used to score every method).
    """

    problem: ReplanProblem
    grid: ProfileGrid
    config: PlannerConfig
    position0_m: NDArray[np.float64]
    initial: NDArray[np.float64]
    desired_position_m: NDArray[np.float64]
    desired_velocity_mps: NDArray[np.float64]
    obstacle_centers_m: NDArray[np.float64]
    obstacle_radii_m: NDArray[np.float64]
    cost: CostProblem

    @property
    def n_obstacles(self) -> int:
        return int(self.obstacle_radii_m.shape[0])

    def sample(self, free: NDArray[np.float64]) -> TrajectorySamples:
        """The trajectory of free coefficients ``free`` (n_free, 3) on the grid."""
        return self.grid.sample(self.position0_m, self.initial, free)

    def reference_fit(self) -> NDArray[np.float64]:
        """Free coefficients that best fit the reference (the planner's "reference" seed)."""
        ref_pos = np.vstack([self.position0_m, self.desired_position_m])
        ref_vel = np.vstack([self.initial[0], self.desired_velocity_mps])
        return self.grid.fit(self.position0_m, self.initial, ref_pos, ref_vel,
                             velocity_weight_s=self.config.fit_velocity_weight_s)


def problem_data(problem: ReplanProblem, planner: Planner) -> ProblemData:
    """The numeric problem ``planner`` solves for ``problem`` (same grid, same initial state).

    Built by :meth:`splinecas.planner.Planner.replan_problem`, the planner's own setup.
    """
    rp = planner.replan_problem(problem.state, problem.t_s, problem.reference,
                                problem.obstacles, problem.inputs, problem.previous)
    cost = rp.cost
    return ProblemData(problem, planner.grid, planner.config, rp.position0_m, rp.initial,
                       cost.desired_position_m, cost.desired_velocity_mps,
                       cost.obstacle_centers_m, np.asarray(cost.obstacle_radii_m, float), cost)


@dataclass(frozen=True)
class Evaluation:
    """How good one trajectory is on one problem (identical scoring for every method).

    Attributes
    ----------
    tracking_cost : float
        ``terms.position + terms.speed`` of splinecas's cost.
    total_cost : float
        splinecas's full cost (with its penalties), for reference.
    clearance_m : float
        Smallest predicted distance to a zone surface over grid points 1..N, m (inf if none).
    limit_excess : float
        Largest limit excursion as a fraction of the interval width (0 within limits).
    """

    tracking_cost: float
    total_cost: float
    clearance_m: float
    limit_excess: float

    @property
    def safe(self) -> bool:
        """No zone entry (beyond 1 cm) and no limit excursion (beyond 1e-4 of the interval)."""
        return self.clearance_m >= -ZONE_TOLERANCE_M and self.limit_excess <= LIMIT_TOLERANCE


def evaluate(data: ProblemData, samples: TrajectorySamples) -> Evaluation:
    """Score a trajectory sampled on ``data.grid`` (arrays (N + 1, 3))."""
    pos = samples.position_m[1:]
    vel = samples.velocity_mps[1:]
    acc = samples.acceleration_mps2[1:]
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
            and np.all(np.isfinite(acc))):
        return Evaluation(math.inf, math.inf, -math.inf, math.inf)
    terms = data.cost.terms(pos, vel, acc)
    clearance = math.inf
    if data.n_obstacles:
        clearance = float(data.cost.obstacle_margin_m(pos).min())
    lim = data.problem.scenario.aircraft.limits.as_array()
    values = limited_quantities(data.problem.scenario.aircraft, vel, acc,
                                jacobian=False).values
    width = lim[:, 1] - lim[:, 0]
    excess = np.maximum(lim[:, 0] - values, values - lim[:, 1]) / width
    return Evaluation(terms.position + terms.speed, terms.total, clearance,
                      max(0.0, float(excess.max())))
