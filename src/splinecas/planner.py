"""The local trajectory planner: candidates -> best seed -> gradient solve -> :class:`Plan`.

One replan (paper, sections IV-C to IV-G):

1. the initial conditions (velocity, acceleration, jerk) come from the current state and inputs;
2. the reference and the known obstacles are sampled on the horizon grid (moving obstacles by
   straight-line projection);
3. seeds: the 27 extreme-input candidates (:mod:`splinecas.candidates`) fitted to the
   parameterisation, the previous plan shifted to now, and the reference itself fitted;
4. the seed of least cost starts a Levenberg-Marquardt solve on the exact gradient and a
   Gauss-Newton Hessian (:mod:`splinecas.solver`) under an iteration and time budget;
5. the plan returned is the best *safe* trajectory among the solution and the seeds: outside
   every protection zone, then within the limits, then of least cost; ``Plan.status`` says
   which it was.

:meth:`Planner.plan` checks its input once and never raises for legal input afterwards.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from . import kernels
from ._checks import (
    LOCAL_FRAME,
    MAX_CONTROL_POINTS,
    MAX_TIME_S,
    all_finite,
    in_local_frame,
    is_integer,
    planner_size_problem,
    real_array,
    real_number,
    real_vector,
)
from .aircraft import AircraftParams
from .candidates import EnvelopeProtection, candidate_demands, candidate_fit_targets
from .cost import CostConfig, CostProblem, CostTerms
from .flatness import FlatState, _flat_derivatives, flat_state
from .obstacles import ObstacleField, SphereObstacle
from .profile import ProfileGrid, TrajectorySamples, support_spans
from .reference import Reference
from .rules.compliance import pass_sides_between
from .rules.shaping import on_pass_leg, seed_sides
from .solver import AffineTrajectory, levenberg_marquardt
from .splines import SplineBasis

__all__ = ["STATUSES", "Plan", "PlanStatus", "Planner", "PlannerConfig", "ReplanSetup",
           "SafetyRank", "SeedSet", "SideRequest", "SolveStage"]

class PlanStatus(enum.StrEnum):
    """How a plan was found (:attr:`Plan.status`); each equals its string value."""

    OPTIMAL = "optimal"
    """The solver converged."""
    ITERATION_LIMIT = "iteration-limit"
    """The iteration budget was reached (still an improvement on the seed)."""
    TIME_LIMIT = "time-limit"
    """The time budget was reached (still an improvement on the seed)."""
    SEED = "seed"
    """The solver did not improve on the seeds: the best safe seed is returned."""
    UNSAFE = "unsafe"
    """No trajectory found that stays outside every zone and within the limits."""


STATUSES = tuple(PlanStatus)

CULL_ABOVE = 32
"""With more static obstacles than this a replan runs on those near the aircraft's paths."""
_CULL_SLACK_M = 0.0  # extra width of the first cull around the probes, m
_CULL_ROUNDS = 3
_PROBE_OFFSET_M = 500.0  # Planner._probed: how much closer a seed must track to be probed, m
_PROBE_ITERATIONS = 20   # Planner._probed: iterations of the coarse solve from each seed
"""Every :class:`PlanStatus`, in order."""


class SolveStage(NamedTuple):
    """One stage of a replan's solve (:attr:`Plan.stages`).

    Attributes
    ----------
    grid : {"coarse", "full"}
        The grid the stage ran on: the presolve on the coarse grid (every
        ``candidate_step_s``), the polish or the whole solve on the full grid.
    iterations : int
        Iterations of the stage.
    status : PlanStatus or None
        The solver's outcome (``OPTIMAL``, ``ITERATION_LIMIT``, ``TIME_LIMIT``); None if the
        stage failed.
    message : str
        The solver's message.
    error : str or None
        Why the stage failed (an exception's text, non-finite values), else None.
    """

    grid: str
    iterations: int
    status: PlanStatus | None
    message: str
    error: str | None = None


class SafetyRank(NamedTuple):
    """How safe a trajectory is, for ranking (:meth:`safer_than`; the planner keeps the first
    of options that are not safer than one another).

    Staying out of the protection zones comes before staying within the limits: ``depth``
    is ``min(margin, 0)`` (0 outside every zone, else minus the deepest intrusion, m), then
    ``within_limits``. A trajectory is safe when its rank is ``(0, True)``, the greatest.
    """

    depth_m: float
    within_limits: bool

    @classmethod
    def of(cls, margin_m: float, within_limits: bool) -> SafetyRank:
        """The rank of a trajectory ``margin_m`` outside the nearest zone (negative inside)."""
        return cls(min(margin_m, 0.0), bool(within_limits))

    @property
    def safe(self) -> bool:
        """Outside every zone and within the limits."""
        return self.depth_m >= 0.0 and self.within_limits

    def safer_than(self, other: SafetyRank) -> bool:
        """Whether this rank is safer than ``other``: the shallower intrusion (none is the
        shallowest), then within the limits. When no option is safe, every metre of depth
        counts: in an unavoidable head-on every option passes near the zone's centre, and the
        one that passes farthest from it is the one to fly (a tolerance of 10 % of the depth
        flew 4 m from the centre where a turn gave 16 m)."""
        return (self.depth_m, self.within_limits) > (other.depth_m, other.within_limits)


class SideRequest(NamedTuple):
    """A required side of passing for one obstacle (:meth:`Planner.plan`'s ``sides``).

    Attributes
    ----------
    side : int
        +1: pass on the obstacle's left, -1: on its right, in the relative frame
        (``docs/rules.md``: the sign of ``cross_z(v_rel, r)`` at the closest approach); 0: none.
    start_s, end_s : float
        The absolute times within which the requirement holds, s (default always). The
        planner applies it on the grid times in the window up to the predicted closest
        approach.
    """

    side: int
    start_s: float = -math.inf
    end_s: float = math.inf


class GridMaps(NamedTuple):
    """The affine maps of the samples on some grid rows: ``X = X_ic @ ic + X_free @ z``."""

    pos_ic: NDArray[np.float64]
    pos_free: NDArray[np.float64]
    vel_ic: NDArray[np.float64]
    vel_free: NDArray[np.float64]
    acc_ic: NDArray[np.float64]
    acc_free: NDArray[np.float64]


class Option(NamedTuple):
    """A candidate answer of one replan: coefficients, the status it would have, a message."""

    z: NDArray[np.float64]
    status: PlanStatus
    message: str


class Chosen(NamedTuple):
    """An option with its samples and safety (:meth:`Planner._choose`)."""

    option: Option
    samples: TrajectorySamples
    margin_m: float
    within_limits: bool
    rank: SafetyRank


@dataclass(frozen=True)
class PlannerConfig:
    """Configuration of a :class:`Planner` (defaults: the paper's).

    Parameters
    ----------
    horizon_s : float
        Planning horizon, s (paper: 100).
    step_s : float
        Grid step at which the cost is evaluated, s (paper: 0.2).
    basis : {"bspline", "bezier", "nurbs"}
        Velocity-profile basis: a clamped uniform B-spline (default), the paper's Bezier, or a
        NURBS with ``weights``. The default departs from the paper: with three control points
        fixed by the initial state, a degree-6 Bezier has four left to shape the whole 100 s,
        too stiff to roll out of a bank or to avoid and return gently; a quintic B-spline with
        12 control points has local control (knots every 14 s).
    degree : int
        Spline degree (>= 3; default 5; paper: 6).
    control_points : int
        Control points per axis (>= degree + 1; default 12; Bezier: degree + 1).
    weights : tuple of float, optional
        NURBS weights, one per control point (only for ``basis="nurbs"``).
    cost : CostConfig
        Cost weights and penalty shapes.
    solver : {"levenberg-marquardt", "scipy-lbfgsb"}
        The gradient solver: splinecas's Levenberg-Marquardt on the Gauss-Newton model
        (default), or SciPy's L-BFGS-B with the analytic gradient (the baseline), run on
        coefficients preconditioned by the tracking Hessian.
    max_iterations : int
        Iteration budget of the solver (of the presolve; of the whole solve without one).
    time_budget_s : float or None
        Wall-time budget of a replan, s, from the start of :meth:`Planner.plan` (None or inf:
        none). The seed choice's probes and the reference mended within the limits end by
        half of it; past it the solver stops, and the search of the other seeds for a safe
        one stops; the finer-basis fallback starts only when a second replan fits in what is
        left (the plan's message says what was left out). The candidates (where they are
        needed, ``candidates_above_cost``), the seed choice, the side shaping and the safety
        check of the solution and the best seed always run.
        Default None: only the iteration budget applies, so that results do not depend on
        the machine's load (campaigns must be reproducible); onboard use should set it.
    candidate_step_s : float
        Integration step of the candidate manoeuvres, s (a multiple of ``step_s``): a seed needs
        shape, not precision.
    fit_velocity_weight_s : float
        Weight of velocity errors (s) relative to position errors when fitting seeds.
    fit_acceleration_weight_s2 : float
        Weight of acceleration errors (s^2) when fitting candidates: a low-degree spline cannot
        follow the sharp onset of an extreme manoeuvre, and without this term the least-squares
        fit oscillates past the aircraft's limits.
    seed_scales : tuple of float
        Each candidate also seeds at these fractions of the way from the reference fit to the
        candidate's fit (1.0 is the candidate itself). A held extreme manoeuvre fitted over the
        whole horizon ends far from the reference and usually past a limit; what it offers the
        solver is its direction (left, right, over, under), which a fraction keeps.
    candidates_above_cost : float or None
        The candidate manoeuvres are simulated only when they could matter: when the best of
        the other seeds (the reference fit, the reference mended within the limits, the warm
        start) costs more than this on the coarse grid, comes within a zone's buffer
        (``CostConfig.obstacle_buffer_m``) or breaks a limit there, passes an obstacle whose
        side is kept (the seed hysteresis) on the other side, or a side is required (the
        rules); and whenever the plan made without them is not safe (then the replan is made
        again with every seed). The solve only lowers the cost, and the cost is never
        negative, so a replan that leaves them out gives away at most this much cost.
        Default 0.1 (with the default weights, a mean position error of 32 m over the
        horizon); None: the candidates seed every replan (the paper's method).
    envelope : EnvelopeProtection
        Envelope protection used by the candidates.
    fallback_control_points : int or None
        When no safe plan is found with the B-spline basis, plan once more with this many
        control points (a finer basis: knots every 3.5 s instead of 14 s) and keep the safer
        of the two. The default basis cannot turn hard within a few seconds; with pop-ups 8 s
        or less before the zone, it ended inside it (-1.7 m at 8 s, -42 m at 6 s) where the
        32-point basis clears (+63 m, +42 m). None disables it; ignored for Bezier and NURBS
        and when it is not above ``control_points`` (a basis as fine or finer already).
    presolve : bool
        Levenberg-Marquardt only: solve first on the coarse grid (every ``candidate_step_s``,
        where the seeds are scored), then polish on the full grid from there. The optimum is
        the full grid's (the polish runs to the same tolerance); the coarse iterations cost a
        fifth as much, and the polish usually needs one or two steps.
    polish_max_iterations : int
        Iteration budget of the polish after a successful presolve (default 10). Next to a
        zone's wall the solve is stiff and the polish could take 20-60 iterations of the full
        grid for a last 0.4 % of cost; with 10 the slowest replans of the benchmark stay under
        about 8 ms, and a capped polish reports ``"iteration-limit"``.
    seed_side_reach_m : float or None
        The wrong-way jog fix (``docs/rules.md``): for a moving obstacle without a required
        side that the best seed or the reference passes within its zone and buffer plus this
        distance, m, and for a static one that the reference runs into (within its zone and
        buffer), the plan is held by the cost's side term (``CostConfig.side_weight``) to
        the side the seed passes on, up to its closest approach. Default 150 m; None disables
        it.
    seed_side_hysteresis : float or None
        Once a plan held a side for the jog fix, the next replan keeps it: its best seed is
        the best one passing on that side when that costs at most this much more (relative,
        on the coarse grid) than the best seed overall. Default 4.0; None disables it.
    seed_side_memory_s : float or None
        How long a side held for the jog fix is remembered after the last plan that held
        it, s. When the previous plan held no side, the remembered ones are kept by the seed
        hysteresis at half its band. An equipped aircraft's avoidance can take it out of
        reach for a few replans (both hold nothing); when the conflict comes back the other
        side may be the cheaper one, and the plan first moved towards it. Default None: only
        the previous plan's sides are kept (30 s is measured in ``docs/rules.md``: fewer
        such jogs, but it moves plans of single unequipped intruders too).
    seed_miss_side_m : float or None
        Widen the miss, do not cross over: for a moving obstacle that the reference runs into
        (within its zone and the buffer, the closest approach inside the horizon) and passes
        at least this far from its centre, m, with no side required or kept from the
        previous plan, the best seed is the best one passing on the side of the reference's
        own miss when it costs at most ``1 + seed_side_hysteresis`` times the best seed (on
        the coarse grid). Extreme-input seeds rank the two sides poorly: a head-on intruder
        missed by 94 m on the left was passed on the right (a climbing right turn was the
        cheapest seed), at 14 times the cost of the pass on the left, until the side flipped
        40 s later, 13 m the wrong way. Two aircraft see the same miss on the same side, so
        they also pass each other on the same side. Default 10 m; None disables it (so does
        ``seed_side_hysteresis=None``).
    """

    horizon_s: float = 100.0
    step_s: float = 0.2
    basis: str = "bspline"
    degree: int = 5
    control_points: int = 12
    weights: tuple[float, ...] | None = None
    cost: CostConfig = field(default_factory=CostConfig)
    solver: str = "levenberg-marquardt"
    max_iterations: int = 60
    time_budget_s: float | None = None
    candidate_step_s: float = 1.0
    fit_velocity_weight_s: float = 5.0
    fit_acceleration_weight_s2: float = 200.0
    seed_scales: tuple[float, ...] = (0.25, 0.5, 1.0)
    candidates_above_cost: float | None = 0.1
    envelope: EnvelopeProtection = field(default_factory=EnvelopeProtection)
    fallback_control_points: int | None = 32
    presolve: bool = True
    polish_max_iterations: int = 10
    seed_side_reach_m: float | None = 150.0
    seed_side_hysteresis: float | None = 4.0
    seed_side_memory_s: float | None = None
    seed_miss_side_m: float | None = 10.0

    def __post_init__(self) -> None:
        for name, kind in (("cost", CostConfig), ("envelope", EnvelopeProtection)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name}: expected an instance of {kind.__name__}, got "
                                 f"{type(getattr(self, name)).__name__}")
        if self.cost.position_weight == 0.0 and self.cost.speed_weight == 0.0:
            # (the tracking terms' Hessian is the solver's damping metric: it must be definite)
            raise ValueError("cost: expected position_weight or speed_weight > 0 (the tracking "
                             "terms' Hessian is the solver's damping metric), got both 0")
        fallback = self.fallback_control_points
        if fallback is not None and (not is_integer(fallback) or fallback < 1
                                     or fallback > MAX_CONTROL_POINTS):
            raise ValueError(f"fallback_control_points: expected None or an integer from 1 to "
                             f"{MAX_CONTROL_POINTS} (used only when above control_points), "
                             f"got {fallback!r}")
        if self.basis not in ("bezier", "bspline", "nurbs"):
            raise ValueError(f"basis: expected 'bezier', 'bspline' or 'nurbs', got {self.basis!r}")
        if not is_integer(self.degree) or self.degree < 3:
            raise ValueError(f"degree: expected an integer >= 3, got {self.degree!r}")
        if not is_integer(self.control_points) or self.control_points < self.degree + 1:
            raise ValueError(f"control_points: expected an integer >= degree + 1 = "
                             f"{self.degree + 1}, got {self.control_points!r}")
        if self.basis == "bezier" and self.control_points != self.degree + 1:
            raise ValueError(f"control_points: a Bezier basis has degree + 1 = {self.degree + 1} "
                             f"control points, got {self.control_points}")
        if (self.weights is None) != (self.basis != "nurbs"):
            raise ValueError("weights: expected NURBS weights exactly when basis is 'nurbs'")
        if self.solver not in ("levenberg-marquardt", "scipy-lbfgsb"):
            raise ValueError(f"solver: expected 'levenberg-marquardt' or 'scipy-lbfgsb', "
                             f"got {self.solver!r}")
        for name in ("max_iterations", "polish_max_iterations"):
            value = getattr(self, name)
            if not is_integer(value) or value < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {value!r}")
        if not isinstance(self.presolve, bool):
            raise ValueError(f"presolve: expected True or False, got {self.presolve!r}")
        for name in ("horizon_s", "step_s", "time_budget_s", "candidate_step_s",
                     "fit_velocity_weight_s", "fit_acceleration_weight_s2"):
            value = getattr(self, name)
            if not (name == "time_budget_s" and value is None):
                # (a budget of inf is no budget, as None)
                real_number(name, value, positive=True, allow_inf=name == "time_budget_s")
        if problem := planner_size_problem(self.horizon_s, self.step_s, self.control_points):
            raise ValueError(f"{problem[0]}: expected {problem[1]}")
        for name in ("seed_side_reach_m", "seed_side_hysteresis", "seed_side_memory_s",
                     "seed_miss_side_m", "candidates_above_cost"):
            if getattr(self, name) is not None:
                real_number(name, getattr(self, name), non_negative=True)
        if (not isinstance(self.seed_scales, tuple) or not self.seed_scales
                or any(isinstance(v, bool) or not isinstance(v, (int, float))
                       or not 0 < v <= 1 for v in self.seed_scales)):
            raise ValueError(f"seed_scales: expected a non-empty tuple of numbers in (0, 1], "
                             f"got {self.seed_scales!r}")
        n = self.horizon_s / self.step_s
        if abs(n - round(n)) > 1e-9 * n:
            raise ValueError(f"horizon_s: expected a whole number of steps of step_s = "
                             f"{self.step_s:g} s, got {self.horizon_s:g} s")
        ratio = self.candidate_step_s / self.step_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"candidate_step_s: expected a whole multiple of step_s = "
                             f"{self.step_s:g} s, got {self.candidate_step_s:g} s")
        if round(n) % round(ratio):
            raise ValueError(f"candidate_step_s: expected to divide the horizon "
                             f"({self.horizon_s:g} s) into whole steps, got "
                             f"{self.candidate_step_s:g} s")

    def make_basis(self) -> SplineBasis:
        """The velocity-profile basis this configuration describes."""
        if self.basis == "bezier":
            return SplineBasis.bezier(self.degree)
        basis = SplineBasis.open_uniform(self.control_points, self.degree)
        if self.basis == "nurbs":
            return SplineBasis(basis.knots, self.degree, weights=self.weights)
        return basis


@dataclass(frozen=True, eq=False)
class Plan:
    """A local trajectory over the horizon, with how it was found.

    Parameters
    ----------
    t0_s : float
        Start time, s.
    grid : ProfileGrid
        The parameterisation (basis, horizon, grid).
    position0_m : ndarray, shape (3,)
        Start position, m.
    initial : ndarray, shape (3, 3)
        Initial velocity, acceleration and jerk (rows) per axis.
    free : ndarray, shape (n_free, 3)
        Free coefficients.
    samples : TrajectorySamples
        Position, velocity, acceleration, jerk on the grid ``t_grid_s``.
    cost : float
        Total cost, without the side-of-passing term (a shaping term of the solve, see
        ``sides``): costs stay comparable with and without the rules.
    terms : CostTerms
        The cost split into its terms (without the side term).
    seed : str
        Name of the seed the solver started from.
    iterations : int
        Solver iterations (presolve and polish together).
    solve_ms : float
        Wall time of the whole replan, ms.
    status : PlanStatus
        ``OPTIMAL`` (solver converged), ``ITERATION_LIMIT`` or ``TIME_LIMIT`` (budget
        reached, still an improvement), ``SEED`` (the solver did not improve on the seeds:
        the best seed is returned), ``UNSAFE`` (no trajectory found that stays outside every
        zone and within the limits: the best available is returned). Equal to its string
        (``"optimal"``, ...).
    min_margin_m : float
        Smallest predicted distance outside a protection zone over the plan (inf without
        obstacles); negative means a predicted intrusion.
    within_limits : bool
        Whether the planned speed, flight path, bank, load factor and thrust stay in limits.
    message : str
        Human-readable detail (solver message, fallback reason).
    aircraft : AircraftParams or None
        The aircraft planned for (for :meth:`flat_state_at`).
    wind_mps : ndarray, shape (3,)
        The steady wind the plan was made for, m/s: positions and velocities are
        ground-relative, the limits air-relative.
    stages : tuple of SolveStage
        The solver's stages (presolve, polish), in order; empty when the solver did not run.
    finer_basis : bool
        Whether the plan comes from the fallback planner with the finer basis
        (``fallback_control_points``).
    sides : dict of str to int
        The side of passing the cost's side term held per obstacle id (+1 left, -1 right of
        it, relative frame): the required ones of :meth:`Planner.plan`'s ``sides`` and, for
        the others it passes near, the best seed's own (the wrong-way jog fix).
    side_memory : dict of str to (int, float)
        The sides held by this plan and, within ``PlannerConfig.seed_side_memory_s``, by
        the plans before it: per obstacle id the last side held and the start time of the
        last plan that held it, s. The next replan's seed hysteresis keeps them.
    candidates : bool
        Whether the candidate manoeuvres were among the seeds (False: left out, the other
        seeds already giving a safe start that costs at most
        ``PlannerConfig.candidates_above_cost`` on the coarse grid).
    """

    t0_s: float
    grid: ProfileGrid
    position0_m: NDArray[np.float64]
    initial: NDArray[np.float64]
    free: NDArray[np.float64]
    samples: TrajectorySamples
    cost: float
    terms: CostTerms
    seed: str
    iterations: int
    solve_ms: float
    status: PlanStatus
    min_margin_m: float
    within_limits: bool
    message: str = ""
    aircraft: AircraftParams | None = None
    wind_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    stages: tuple[SolveStage, ...] = ()
    finer_basis: bool = False
    sides: dict[str, int] = field(default_factory=dict)
    side_memory: dict[str, tuple[int, float]] = field(default_factory=dict)
    candidates: bool = True

    def __post_init__(self) -> None:
        # read-only, so that a plan edited where it is flown cannot reach the next replan
        # (``previous``) unseen: NumPy raises on a write instead
        self._freeze()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)  # (unpickled arrays are writable again)
        self._freeze()

    def _freeze(self) -> None:
        samples = self.samples
        for array in (self.position0_m, self.initial, self.free, self.wind_mps,
                      samples.position_m, samples.velocity_mps, samples.acceleration_mps2,
                      samples.jerk_mps3):
            if isinstance(array, np.ndarray):
                array.flags.writeable = False

    @property
    def horizon_s(self) -> float:
        return self.grid.horizon_s

    @property
    def t_grid_s(self) -> NDArray[np.float64]:
        """Absolute grid times, s."""
        return self.t0_s + self.grid.t_s

    @property
    def safety_rank(self) -> SafetyRank:
        """How safe the plan is (:class:`SafetyRank`; greater is safer)."""
        return SafetyRank.of(self.min_margin_m, self.within_limits)

    @property
    def safe(self) -> bool:
        """No predicted zone entry and no limit exceeded."""
        return self.safety_rank.safe

    @property
    def control_points(self) -> NDArray[np.float64]:
        """Velocity control points (M, 3), m/s."""
        return self.grid.control_points(self.initial, self.free)

    def at(self, t_s: ArrayLike) -> TrajectorySamples:
        """Position, velocity, acceleration and jerk at absolute times inside the horizon.

        Parameters
        ----------
        t_s : array_like, shape (T,)
            Times, s, within ``[t0_s, t0_s + horizon_s]``.
        """
        t = np.atleast_1d(real_array("t_s", t_s, "finite times (s), a number or a 1-D array"))
        if t.ndim != 1 or not t.size:
            raise ValueError(f"t_s: expected a number or a non-empty 1-D array of times (s), "
                             f"got shape {t.shape}")
        rel = t - self.t0_s
        if rel.min() < -1e-9 or rel.max() > self.horizon_s + 1e-9:
            raise ValueError(f"t_s: expected times within [{self.t0_s}, "
                             f"{self.t0_s + self.horizon_s}] s")
        basis = self.grid.basis
        a, b = basis.domain
        rate = (b - a) / self.horizon_s
        s = np.clip(a + rate * rel, a, b)
        c = self.control_points
        return TrajectorySamples(
            self.position0_m + (basis.integral(s) / rate) @ c,
            basis.matrix(s, 0) @ c,
            (basis.matrix(s, 1) * rate) @ c,
            (basis.matrix(s, 2) * rate**2) @ c,
        )

    def flat_state_at(self, t_s: ArrayLike) -> FlatState:
        """States and inputs (via flatness) at absolute times inside the horizon."""
        if self.aircraft is None:
            raise ValueError("aircraft: this plan was built without an aircraft")
        x = self.at(t_s)
        return flat_state(self.aircraft, x.velocity_mps, x.acceleration_mps2, self.wind_mps)


class ReplanSetup(NamedTuple):
    """One replan's numbers: start, initial conditions, grid times, reference and cost."""

    position0_m: NDArray[np.float64]      # (3,)
    initial: NDArray[np.float64]          # (3, 3): velocity, acceleration, jerk per axis
    t_abs_s: NDArray[np.float64]          # (N + 1,) absolute grid times
    reference_position_m: NDArray[np.float64]  # (N + 1, 3)
    reference_velocity_mps: NDArray[np.float64]  # (N + 1, 3)
    cost: CostProblem                     # on grid points 1..N


class SeedSet(NamedTuple):
    """A replan's problem and seeds (:meth:`Planner.seeds`)."""

    setup: ReplanSetup
    coefficients: NDArray[np.float64]  # (B, n_free, 3)
    names: tuple[str, ...]


class Solved(NamedTuple):
    """What :meth:`Planner._solve` found: the coefficients (None if the solver failed), its
    iterations, message and status (``SEED`` when it failed), its stages, and the cost terms
    at ``z`` if the solver has them."""

    z: NDArray[np.float64] | None
    iterations: int
    message: str
    status: PlanStatus
    stages: tuple[SolveStage, ...] = ()
    terms: CostTerms | None = None


_EYE3 = np.eye(3)  # (never written)


class _CoarseOffset(NamedTuple):
    """The coarse grid's initial-condition part for one ``p0`` and ``ic`` (by identity)."""

    p0: NDArray[np.float64]
    ic: NDArray[np.float64]
    offset: NDArray[np.float64]  # (3, rows, 3): positions, velocities, accelerations
    maps: NDArray[np.float64]    # [X_free, X_ic ic]: the seeds' samples in one product


def _as_field(obstacles: ObstacleField | Sequence[SphereObstacle] | None) -> ObstacleField:
    if obstacles is None:
        return ObstacleField.from_obstacles(())
    if isinstance(obstacles, ObstacleField):
        return obstacles
    try:
        return ObstacleField.from_obstacles(obstacles)
    except TypeError:
        raise ValueError("obstacles: expected an ObstacleField or a sequence of "
                         "SphereObstacle") from None


def _side_requests(sides: Mapping[str, int | SideRequest] | None,
                   ids: Sequence[str]) -> dict[str, SideRequest] | None:
    """``sides`` checked (the boundary of :meth:`Planner.plan`), as SideRequest values."""
    if sides is None:
        return None
    if not isinstance(sides, Mapping):
        raise ValueError(f"sides: expected a mapping of obstacle id to side, "
                         f"got {type(sides).__name__}")
    known = set(ids)
    out = {}
    for ident, value in sides.items():
        if ident not in known:
            raise ValueError(f"sides: no obstacle with id {ident!r}")
        req = value if isinstance(value, SideRequest) else SideRequest(value)
        if isinstance(req.side, bool) or req.side not in (-1, 0, 1):
            raise ValueError(f"sides[{ident!r}]: expected a side of -1, 0 or +1, "
                             f"got {req.side!r}")
        try:
            lo, hi = float(req.start_s), float(req.end_s)
        except (TypeError, ValueError):
            lo = hi = math.nan
        if not lo <= hi:  # NaN fails too; infinite bounds are open windows
            raise ValueError(f"sides[{ident!r}]: expected times start_s <= end_s, "
                             f"got {req.start_s!r}, {req.end_s!r}")
        if req.side:
            out[ident] = SideRequest(int(req.side), lo, hi)
    return out


def _required_sides(field_: ObstacleField, sides: Mapping[str, SideRequest] | None,
                    t_abs: NDArray[np.float64]) -> NDArray[np.int64] | None:
    """The required side (K, N) of each known obstacle on grid rows 1..N (0: none)."""
    if not sides:
        return None
    t = t_abs[1:]
    out = np.zeros((len(field_), t.size), dtype=np.int64)
    for k, ident in enumerate(field_.ids):
        req = sides.get(ident)
        if req is not None:
            out[k, (t >= req.start_s - 1e-9) & (t <= req.end_s + 1e-9)] = req.side
    return out if np.any(out) else None


def _one_side_at_a_time(directions: NDArray[np.float64], allowance_m: NDArray[np.float64],
                        k_cpa: NDArray[np.int64], seed_offset_m: NDArray[np.float64]) -> None:
    """Held sides that pull opposite ways on the same grid points: the nearer pass first.

    ``directions`` (S, N, 3) holds each side on the points up to its closest approach (index
    ``k_cpa``, S). Two sides that point opposite ways across the course (a head-on intruder
    passed on the right, then an overtaken one passed on the left: paper-b) would both be
    charged on the points before the first pass, pinning the plan to its reference while
    the first avoidance must leave it: the solve then fights a quadratic wall hundreds of
    metres deep and stops at its iteration budget (paper-b's replan at 20 s flew a seed).
    An aircraft passes one threat at a time, so on those points only the side of the earlier
    closest approach holds: the later side starts after that pass, charged from where the
    best seed then is (``seed_offset_m``, its offset from the reference on the grid, (N, 3),
    m), into ``allowance_m`` (S,). Both arrays are changed in place.
    """
    if directions.shape[0] < 2:  # (one side pulls against no other: the common case)
        return
    order = np.argsort(k_cpa, kind="stable")
    # each side's points end by its closest approach: past the end of its last nonzero point
    # (a bound: trims only zero prefixes) two sides cannot pull against each other
    held = np.any(directions != 0.0, axis=2)
    ends = np.where(held.any(axis=1), held.shape[1] - np.argmax(held[:, ::-1], axis=1), 0)
    for i, r in enumerate(order):
        trimmed = False
        earlier = order[:i][k_cpa[order[:i]] != 0]  # (passed already: nothing to wait for)
        m = min(int(ends[r]), int(ends[earlier].max())) if earlier.size else 0
        if m:
            # the last point where each earlier side pulls against this one, -1 if none
            against = np.einsum("nj,qnj->qn", directions[r, :m],
                                directions[earlier, :m]) < -1e-9
            last = np.where(against.any(axis=1), m - 1 - np.argmax(against[:, ::-1], axis=1),
                            -1)
            # in order, as each trim zeroes a prefix: a later side counts only where the
            # points it pulls against are not zeroed yet
            zeroed = 0
            for q, last_q in zip(earlier.tolist(), last.tolist(), strict=True):
                if last_q >= zeroed:
                    zeroed = max(zeroed, int(k_cpa[q]) + 1)
                    trimmed = True
            directions[r, :zeroed] = 0.0
        if not trimmed:
            continue
        on = np.flatnonzero(np.any(directions[r] != 0.0, axis=1))
        if on.size:
            allowance_m[r] = max(allowance_m[r],
                                 -float(np.dot(seed_offset_m[on[0]], directions[r, on[0]])))


def _pass_rows(rows: NDArray[np.int64], want: NDArray[np.int64], own: NDArray[np.bool_],
               got: NDArray[np.int64], k_cpa: NDArray[np.int64], t_s: NDArray[np.float64],
               centers_m: NDArray[np.float64], ref_pos_m: NDArray[np.float64],
               ref_vel_mps: NDArray[np.float64], field_: ObstacleField, buffer_m: float,
               window_s: float, start_m: NDArray[np.float64], start_s: float,
               turn_rate_rps: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], list[int]]:
    """The pass rows of the required sides: directions (P, N, 3), allowances (P,), m, and
    the obstacle index of each row.

    The side term's first rows charge moves the wrong way *from the reference*. When the
    reference itself passes on the wrong side (the other aircraft drifts across the course
    onto the required side, or a crossing aircraft's straight-line miss is ahead of it),
    holding the reference, or speeding up along it, passes on the wrong side at no cost.
    A pass row charges the pass itself: on the grid points within ``window_s`` of the best
    seed's closest approach (index ``k_cpa``), with ``e`` the unit relative velocity of the
    reference against the other's prediction there and ``lambda(p) = cross_z(e, p - c)`` the
    lateral coordinate in that relative frame, it charges ``max(0, M - s lambda(p))^2`` for
    required side ``s`` and ``M`` the zone, buffer and uncertainty margin: the direction is
    ``s rot90(e)`` and the allowance ``s lambda(p_ref) - M`` (negative: an offset of at
    least ``M - s lambda(p_ref)`` towards the side). Both straight, ``lambda(p_ref)`` is the
    same at every point.

    Only for required sides (not the jog fix's own sides: the rules-off plans do not
    change), where the best seed already passes on the required side (the seed filter found
    a compliant one), the reference does not already pass on the side by ``M``, and the pass
    is reachable: the offset still to gain from where the plan starts is within the lateral
    reach of a turn at ``turn_rate_rps`` to 90 deg then straight, in the time to the closest
    approach, counted across the relative velocity (the estimate by which compliance is
    judged feasible, :func:`splinecas.rules.compliance.reach_across_m`). An unreachable pass
    (an intruder at 80 m/s 300 m ahead: 2.7 s to contact) is not forced: held there, the
    aircraft swerved 448 m off its route after the unavoidable loss of separation.

    Parameters
    ----------
    rows : ndarray of int, shape (R,)
        Obstacles with a held side.
    want, own, got, k_cpa : ndarray, shape (K,)
        The held side, whether it is the jog fix's own, the best seed's side and the index of
        its closest approach on the grid.
    t_s : ndarray, shape (N,)
        Grid times (points 1..N), s.
    centers_m : ndarray, shape (K, N, 3)
        Predicted obstacle centres there, m.
    ref_pos_m, ref_vel_mps : ndarray, shape (N, 3)
        The reference there, m and m/s.
    field_ : ObstacleField
        The obstacles (radii, margins).
    buffer_m : float
        ``CostConfig.obstacle_buffer_m``, m.
    window_s : float
        ``CostConfig.side_pass_window_s``, s.
    start_m : ndarray, shape (3,)
        The plan's start minus the reference there, m.
    start_s : float
        The plan's start time, s.
    turn_rate_rps : float
        The aircraft's steady turn rate at full bank, rad/s.
    """
    from .rules.compliance import reach_across_m

    n = t_s.size
    dirs: list[NDArray[np.float64]] = []
    allow: list[float] = []
    which: list[int] = []
    radii = np.asarray(field_.radii_m, dtype=float).reshape(len(field_), -1)[:, 0]
    for k in rows:
        kc = int(k_cpa[k])
        if not want[k] or own[k] or got[k] != want[k] or kc <= 0:
            continue
        lo, hi = max(kc - 1, 0), min(kc + 1, n - 1)
        v_int = (centers_m[k, hi] - centers_m[k, lo]) / max(t_s[hi] - t_s[lo], 1e-9)
        e = ref_vel_mps[kc, :2] - v_int[:2]
        size = math.hypot(e[0], e[1])
        if size <= 1e-6:
            continue
        e = e / size
        rel = ref_pos_m[kc, :2] - centers_m[k, kc, :2]
        lam = float(e[0] * rel[1] - e[1] * rel[0])
        margin = (float(field_.margins_at(t_s[kc:kc + 1])[k, 0]) if field_.max_margin_m > 0
                  else 0.0)
        need = float(radii[k]) + buffer_m + margin
        a = float(want[k]) * lam - need
        if a >= 0.0:
            continue
        to_gain = -a - float(want[k]) * float(e[0] * start_m[1] - e[1] * start_m[0])
        if reach_across_m(t_s[kc] - start_s, ref_vel_mps[kc], e, turn_rate_rps) < to_gain:
            continue
        d = np.zeros((n, 3))
        on = np.abs(t_s - t_s[kc]) <= window_s + 1e-9
        d[on, 0] = -e[1] * want[k]
        d[on, 1] = e[0] * want[k]
        dirs.append(d)
        allow.append(a)
        which.append(int(k))
    if not dirs:
        return np.zeros((0, n, 3)), np.zeros(0), which
    return np.stack(dirs), np.array(allow), which


class Planner:
    """Plans local trajectories for one aircraft; build once, call :meth:`plan` every replan.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft model and limits.
    config : PlannerConfig, optional
        Horizon, grid, basis, cost and solver settings (default: the paper's).
    """

    def __init__(self, aircraft: AircraftParams, config: PlannerConfig | None = None) -> None:
        if not isinstance(aircraft, AircraftParams):
            raise ValueError(f"aircraft: expected AircraftParams, got {type(aircraft).__name__}")
        config = PlannerConfig() if config is None else config
        if not isinstance(config, PlannerConfig):
            raise ValueError(f"config: expected PlannerConfig, got {type(config).__name__}")
        self.aircraft = aircraft
        self.config = config
        self.grid = ProfileGrid(config.make_basis(), config.horizon_s, config.step_s)
        # Compile (or load from Numba's cache) the kernels now, so that no replan's solve_ms
        # includes compilation; the time is kept in compile_s.
        self.compile_s = kernels.load("planner")
        if config.solver == "scipy-lbfgsb":
            self.compile_s += kernels.load("gradient")
        self._every = round(config.candidate_step_s / config.step_s)
        self._n_demands = len(candidate_demands(aircraft, np.zeros(3))[1])  # (27, any inputs)
        self._fit_coarse = self.grid.fit_matrix(config.fit_velocity_weight_s, self._every,
                                                config.fit_acceleration_weight_s2)
        self._fit_fine = self.grid.fit_matrix(config.fit_velocity_weight_s, 1)
        # Gradient chain rule: dJ/dz = P^T dJ/dp + V^T dJ/dv + A^T dJ/da over rows 1..N.
        self._pos_free_t = np.ascontiguousarray(self.grid.pos_free[1:].T)
        self._vel_free_t = np.ascontiguousarray(self.grid.vel_free[1:].T)
        self._acc_free_t = np.ascontiguousarray(self.grid.acc_free[1:].T)
        self._warm_operators: dict[int, NDArray[np.float64]] = {}
        self._names: dict[tuple[str, ...], list[str]] = {}
        rows = slice(self._every, None, self._every)
        g = self.grid
        self._coarse = GridMaps(*(np.ascontiguousarray(m[rows]) for m in (
            g.pos_ic, g.pos_free, g.vel_ic, g.vel_free, g.acc_ic, g.acc_free)))
        c = self._coarse
        self._coarse_ic = np.vstack([c.pos_ic, c.vel_ic, c.acc_ic])        # (3 rows, 3)
        self._coarse_free = np.vstack([c.pos_free, c.vel_free, c.acc_free])  # (3 rows, n_free)
        # the last replan's full-grid predictions and coarse initial-condition part (by
        # identity of their inputs: _cost_on, _coarse_memo)
        self._prediction_memo: tuple[Any, ...] | None = None
        self._offset_memo: _CoarseOffset | None = None
        self._fallback: Planner | None = None
        if (config.basis == "bspline" and config.fallback_control_points is not None
                and config.fallback_control_points > config.control_points):
            self._fallback = Planner(aircraft, replace(
                config, control_points=config.fallback_control_points,
                fallback_control_points=None))
        # Preconditioner: the tracking terms are the quadratic z^T H0 z + ... with a constant
        # H0; solving in y = L^T z (H0 = L L^T) makes that part perfectly conditioned.
        h0 = self._tracking_hessian(self.grid.pos_free[1:], self.grid.vel_free[1:])
        self._precondition = np.linalg.inv(np.linalg.cholesky(h0))  # L^-1
        self._h_track = np.kron(h0, np.eye(3))  # for z flattened row-major (n_free, 3)
        self._h_track_coarse = np.kron(self._tracking_hessian(c.pos_free, c.vel_free), np.eye(3))
        self._coarse_spans = support_spans(c.vel_free, c.acc_free)
        self._coarse_pos_free_t = np.ascontiguousarray(c.pos_free.T)
        self._full_spans = np.array(self.grid.solver_spans)  # writable: one kernel signature

    def _tracking_hessian(self, pos_free: NDArray[np.float64],
                          vel_free: NDArray[np.float64]) -> NDArray[np.float64]:
        """Hessian (n_free, n_free) per axis of the time-averaged tracking terms on the rows
        of these maps, regularised by 1e-9 of its trace (it is the damping metric too)."""
        cost = self.config.cost
        h0 = (2.0 / pos_free.shape[0]) * (cost.position_weight * pos_free.T @ pos_free
                                          + cost.speed_weight * vel_free.T @ vel_free)
        return h0 + 1e-9 * np.trace(h0) * np.eye(h0.shape[0])

    # ------------------------------------------------------------------ boundary
    def plan(self, state: ArrayLike, t_s: float, reference: Reference,
             obstacles: ObstacleField | Sequence[SphereObstacle] | None = None, *,
             inputs: ArrayLike | None = None, previous: Plan | None = None,
             allow_inside: bool = False, wind_mps: ArrayLike | None = None,
             sides: Mapping[str, int | SideRequest] | None = None) -> Plan:
        """Plan the local trajectory from the current state.

        Parameters
        ----------
        state : array_like, shape (6,)
            Current ``[x, y, z, gamma, chi, V]`` (m, rad, m/s).
        t_s : float
            Current time, s.
        reference : Reference
            The global trajectory to track.
        obstacles : ObstacleField or sequence of SphereObstacle, optional
            Obstacles; only those with ``appears_s <= t_s`` are used.
        inputs : array_like, shape (3,), optional
            Current ``[phi, T, n]``; default: the inputs of steady flight along the current
            velocity (wings level, no speed change).
        previous : Plan, optional
            The plan being flown, used as a warm start and for the initial jerk.
        allow_inside : bool
            Plan even if the aircraft is already inside a zone (the closed loop uses this to
            degrade gracefully); by default that is an error.
        wind_mps : array_like, shape (3,), optional
            The known steady wind in Earth axes, m/s (default calm). The candidates fly in
            it, and the cost's limit terms and the safety check use the air velocity
            ``v - wind``: the plan's positions and velocities are ground-relative, every limit
            stays an airspeed limit.
        sides : mapping of str to int or SideRequest, optional
            Required sides of passing by obstacle id (``docs/rules.md``): +1 pass on the
            obstacle's left, -1 on its right (relative frame), 0 none; a
            :class:`SideRequest` also bounds the times it holds. The seeds are restricted to
            those that pass on every required side when any does, and the cost's side term
            (``CostConfig.side_weight``) holds the plan on it up to the closest approach. Ids
            not yet known at ``t_s`` are ignored; unknown ids are an error.

        Returns
        -------
        Plan
        """
        x, t_s, every, field_, u, wind = self._checked(state, t_s, reference, obstacles,
                                                       inputs, previous, allow_inside, wind_mps)
        requests = _side_requests(sides, every.ids)
        return self._plan(x, t_s, reference, field_, u, previous, wind, sides=requests)

    def _checked(self, state, t_s, reference, obstacles, inputs, previous, allow_inside,
                 wind_mps) -> tuple[NDArray[np.float64], float, ObstacleField, ObstacleField,
                                    NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`plan`'s arguments checked (ValueError naming the argument): the state, the
        time, every obstacle and those known at ``t_s``, the inputs and the wind."""
        x = real_vector("state", state, 6, "[x, y, z, gamma, chi, V]")
        if x[5] <= 0 or abs(x[3]) >= 0.5 * math.pi:
            raise ValueError("state: expected positive speed and |flight path| < pi/2")
        if not in_local_frame(x[:3]):
            raise ValueError(f"state: expected a position with {LOCAL_FRAME}, got "
                             f"{x[:3].tolist()!r}")
        t_s = real_number("t_s", t_s)
        if not abs(t_s) <= MAX_TIME_S:  # (beyond, the grid's 0.2 s steps no longer resolve)
            raise ValueError(f"t_s: expected a time within {MAX_TIME_S:g} s of 0 (float "
                             f"resolution), got {t_s:g}")
        if not isinstance(allow_inside, (bool, np.bool_)):
            raise ValueError(f"allow_inside: expected True or False, got {allow_inside!r}")
        if not isinstance(reference, Reference):
            raise ValueError(f"reference: expected a Reference, got {type(reference).__name__}")
        every = _as_field(obstacles)  # (once: a sequence of 2,000 obstacles takes ms)
        field_ = every.known_at(float(t_s))
        if inputs is None:
            u = self.steady_inputs(x)
        else:
            u = real_vector("inputs", inputs, 3, "[phi, T, n]")
            if not (abs(u[0]) < 0.5 * math.pi and u[1] >= 0.0):
                raise ValueError(f"inputs: expected a bank angle |phi| < pi/2 rad and a thrust "
                                 f"T >= 0 N, got {u.tolist()!r}")
        if previous is not None and not isinstance(previous, Plan):
            raise ValueError(f"previous: expected a Plan, got {type(previous).__name__}")
        if previous is not None and not (
                previous.samples.jerk_mps3.shape == (previous.grid.n_steps + 1, 3)
                and all(map(all_finite, (previous.free, previous.initial,
                                          previous.position0_m, previous.samples.jerk_mps3)))):
            raise ValueError("previous: expected a plan with finite coefficients and samples "
                             "on its grid")
        if len(field_) and not allow_inside:
            margin = field_._surface_distance(x[None, :3], np.array([float(t_s)]))[:, 0]
            if margin.min() < 0:
                k = int(np.argmin(margin))
                raise ValueError(f"state: the aircraft is inside obstacle {field_.ids[k]!r} "
                                 f"({-margin[k]:.1f} m inside its {field_.radii_m[k]:.0f} m zone)")
        # (a copy: the plan keeps it read-only, and the caller's array must stay writable)
        wind = (np.zeros(3) if wind_mps is None else
                np.array(real_vector("wind_mps", wind_mps, 3, "[w_x, w_y, w_z] (m/s) or None")))
        return x, float(t_s), every, field_, u, wind

    def seeds(self, state: ArrayLike, t_s: float, reference: Reference,
              obstacles: ObstacleField | Sequence[SphereObstacle] | None = None, *,
              inputs: ArrayLike | None = None, previous: Plan | None = None,
              wind_mps: ArrayLike | None = None) -> SeedSet:
        """The replan's problem and its seeds, as :meth:`plan` builds them (for benchmarks,
        tests and diagnostics; arguments as :meth:`plan` and checked as it checks them, an
        aircraft inside a zone allowed).

        Returns
        -------
        SeedSet
            ``setup`` (:class:`ReplanSetup`), ``coefficients`` (B, n_free, 3) and ``names``:
            the candidates at each of ``seed_scales``, the reference fit, the warm start.
        """
        x, t_s, _, field_, u, wind = self._checked(state, t_s, reference, obstacles, inputs,
                                                   previous, True, wind_mps)
        setup = self.replan_problem(x, t_s, reference, field_, u, previous, wind)
        coarse = self._cost_on(slice(self._every, None, self._every), setup.t_abs_s,
                               setup.reference_position_m, setup.reference_velocity_mps,
                               field_, wind)
        z, names = self._seeds(x, u, setup.position0_m, setup.initial, setup.t_abs_s,
                               setup.reference_position_m, setup.reference_velocity_mps,
                               previous, wind, coarse)
        return SeedSet(setup, z, tuple(names))

    def steady_inputs(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inputs of unaccelerated flight along the current velocity, clipped to limits."""
        gamma, v = state[3], state[5]
        n = math.cos(gamma)
        thrust = float(self.aircraft.drag_n(v, n)) + self.aircraft.mass_kg * \
            self.aircraft.gravity_mps2 * math.sin(gamma)
        return np.clip([0.0, thrust, n], self.aircraft.limits.input_low,
                       self.aircraft.limits.input_high)

    # ------------------------------------------------------------------ inner loop
    def replan_problem(self, x: NDArray[np.float64], t0: float, reference: Reference,
                       field_: ObstacleField, u: NDArray[np.float64],
                       previous: Plan | None,
                       wind_mps: NDArray[np.float64] | None = None) -> ReplanSetup:
        """The numeric problem of one replan (unchecked input; see :meth:`plan`).

        The initial velocity and acceleration come from the state and inputs through flatness,
        the jerk from the previous plan when it covers ``t0`` (else zero); the reference and
        the obstacles ``field_`` (already filtered to the known ones) are sampled on the grid.
        Benchmarks use it to give other solvers exactly the planner's problem. ``wind_mps``
        is the known steady wind (default calm).
        """
        wind = np.zeros(3) if wind_mps is None else np.asarray(wind_mps, dtype=float)
        vel0, acc0 = _flat_derivatives(self.aircraft, x, u, wind)  # (checked by plan)
        jerk0 = np.zeros(3)
        if previous is not None and previous.t0_s <= t0 <= previous.t0_s + previous.horizon_s:
            k = self._aligned_row(previous, t0)
            jerk0 = (previous.samples.jerk_mps3[k].copy() if k is not None
                     else previous.at([t0]).jerk_mps3[0])
        t_abs = t0 + self.grid.t_s
        ref_pos, ref_vel, _ = reference.checked_sample(t_abs)  # (a user's subclass too)
        cost = self._cost_on(slice(1, None), t_abs, ref_pos, ref_vel, field_, wind)
        return ReplanSetup(x[:3].copy(), np.stack([vel0, acc0, jerk0]), t_abs, ref_pos,
                             ref_vel, cost)

    def _cost_on(self, rows: slice, t_abs, ref_pos, ref_vel,
                 field_: ObstacleField, wind: NDArray[np.float64]) -> CostProblem:
        """The replan's cost on grid ``rows`` (the full grid: rows 1..N).

        The obstacles' predictions are pointwise in time, so a coarser set of rows after the
        full grid's (the seed choice's and presolve's, same ``t_abs`` and ``field_``) takes
        its rows of the full grid's predictions instead of predicting again."""
        memo = self._prediction_memo
        step = rows.step or 1
        if (memo is not None and memo[0] is t_abs and memo[1] is field_
                and rows.stop is None and rows.start is not None and rows.start >= 1):
            sub = slice(rows.start - 1, None, step)
            centers = memo[2][:, sub]
            margins = None if memo[3] is None else memo[3][:, sub]
        else:
            centers = field_.centers_at(t_abs[rows])
            margins = field_.margins_at(t_abs[rows]) if field_.max_margin_m > 0 else None
            if rows == slice(1, None):
                self._prediction_memo = (t_abs, field_, centers, margins)
        return CostProblem(self.aircraft, self.config.cost, ref_pos[rows], ref_vel[rows],
                           centers, field_.radii_m, wind, margins)

    def _plan(self, x: NDArray[np.float64], t0: float, reference: Reference,
              field_: ObstacleField, u: NDArray[np.float64], previous: Plan | None,
              wind: NDArray[np.float64], *,
              sides: Mapping[str, SideRequest] | None = None) -> Plan:
        """One replan; with more than ``CULL_ABOVE`` static obstacles, on those that matter.

        Static obstacles farther than the cost's cutoff (:meth:`CostConfig.obstacle_cutoff_m`,
        where a penalty falls below 1e-13) from a trajectory do not change its cost, so the
        replan runs on the static obstacles near the reference, the previous plan and the
        current position (a k-d tree query, :meth:`ObstacleField.static_near`; moving
        obstacles are always kept), and those whose side the previous plan held or remembers
        (the side hold's seed hysteresis). The plan found is then checked against every static
        obstacle: if it comes within the cutoff of one left out, that one joins and the replan
        runs again (at most ``_CULL_ROUNDS`` times, then on all of them). The plan returned
        is therefore planned with the exact cost of every obstacle near it; its
        ``min_margin_m`` is measured to every obstacle.
        """
        start = time.perf_counter()
        if int(np.count_nonzero(field_.is_static)) <= CULL_ABOVE:
            return self._plan_on(x, t0, reference, field_, u, previous, wind, start,
                                 sides=sides)
        cfg = self.config
        cutoff = cfg.cost.obstacle_buffer_m + cfg.cost.obstacle_cutoff_m() + field_.max_margin_m
        every = max(1, round(2.0 / self.grid.step_s))  # probe points every 2 s
        probes = [x[None, :3], reference.sample(t0 + self.grid.t_s[::every])[0]]
        if previous is not None and previous.t0_s <= t0 <= previous.t0_s + previous.horizon_s:
            probes.append(previous.samples.position_m[::every])
        # between probes the paths move up to 1 s at the largest ground speed
        slack = cutoff + _CULL_SLACK_M + (self.aircraft.limits.speed_mps[1]
                                          + float(np.linalg.norm(wind))) * every * 0.5 * \
            self.grid.step_s
        keep = np.zeros(len(field_), dtype=bool)
        keep[~field_.is_static] = True
        keep[field_.static_near(np.vstack(probes), slack)] = True
        if cfg.seed_side_reach_m is not None:
            # the side hold's static obstacles are those the reference runs into (within the
            # buffer: kept above, the cutoff is wider) and those whose side the previous plan
            # held (the seed hysteresis), so that the culled replan holds the same sides
            if previous is not None:
                held = self._remembered(previous, t0)
                if held:
                    keep |= field_.is_static & np.array([i in held for i in field_.ids])
        for _ in range(_CULL_ROUNDS):
            plan = self._plan_on(x, t0, reference, field_.subset(keep), u, previous, wind,
                                 start, sides=sides)
            near = field_.static_near(plan.samples.position_m, cutoff)
            missing = near[~keep[near]]
            if not missing.size:
                break
            keep[missing] = True
        else:
            plan = self._plan_on(x, t0, reference, field_, u, previous, wind, start,
                                 sides=sides)
            return plan
        # the margin to every static obstacle, not only those planned with
        margin = min(plan.min_margin_m, field_.static_margin_m(plan.samples.position_m[1:]))
        return replace(plan, min_margin_m=margin,
                       solve_ms=(time.perf_counter() - start) * 1e3)

    def _plan_on(self, x: NDArray[np.float64], t0: float, reference: Reference,
                 field_: ObstacleField, u: NDArray[np.float64], previous: Plan | None,
                 wind: NDArray[np.float64], start: float, *,
                 sides: Mapping[str, SideRequest] | None = None, lazy: bool = True) -> Plan:
        """One replan on the obstacles ``field_``, timed from ``start`` (the time budget,
        ``PlannerConfig.time_budget_s``, counts from it); with ``lazy``, without the
        candidates where they cannot matter (``PlannerConfig.candidates_above_cost``)."""
        grid = self.grid
        lazy = lazy and self.config.candidates_above_cost is not None
        deadline = self._deadline(start)
        # the seeds' optional solves (the mended reference, the probes) end by half the
        # budget: run to the deadline, they left the solver none (it flew a seed)
        seeds_by = start + 0.5 * (deadline - start)
        p0, ic, t_abs, ref_pos, ref_vel, problem = self.replan_problem(x, t0, reference, field_,
                                                                       u, previous, wind)

        # The same cost every candidate_step_s: seed scoring and presolve.
        coarse = self._cost_on(slice(self._every, None, self._every), t_abs, ref_pos, ref_vel,
                               field_, wind)
        seeds, names = self._seeds(x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind,
                                   coarse, deadline=seeds_by, candidates=not lazy)
        required = _required_sides(field_, sides, t_abs)
        kept = self._sides_kept(previous, field_, t0, required)
        if (self.config.seed_miss_side_m is not None
                and self.config.seed_side_hysteresis is not None):
            kept = self._miss_sides(coarse, field_, t_abs, ref_pos, required, kept)
        quiet = None
        if lazy and (required is None or not np.any(required)):
            quiet = self._quiet_seed(coarse, p0, ic, seeds, kept[0] if kept else None)
        while True:
            if quiet is None:  # the candidates could matter: every seed, as without the option
                if lazy:
                    seeds, names = self._with_candidates(x, u, p0, ic, seeds, names, wind)
                    lazy = False
                best = self._best_seed(coarse, p0, ic, seeds, required, *kept,
                                       deadline=seeds_by)
            else:
                best = quiet
            sided, sided_coarse, held = self._hold_sides(problem, coarse, p0, ic, t_abs,
                                                         ref_pos, ref_vel, field_, seeds[best],
                                                         required)
            solved = self._solve(sided, p0, ic, seeds[best], deadline, sided_coarse)

            # The options, in order of preference: the solution, then the best seed; only
            # when neither is safe, every other seed by its cost on the full grid.
            options = [Option(seeds[best], PlanStatus.SEED, f"seed {names[best]}" if
                              solved.z is not None else
                              f"seed {names[best]} ({solved.message})")]
            if solved.z is not None:
                options.insert(0, Option(solved.z, solved.status, solved.message))
            chosen, _ = self._choose(problem, p0, ic, options)
            if not lazy or chosen.rank.safe:
                break
            # the escape options: every seed (the budget is the whole replan's). A safe plan
            # is kept, optimal or not: its cost is at most its seed's (made again, 45 of 45
            # such replans gave the same plan, in twice the time)
            quiet = None
        searched = True
        if not chosen.rank.safe:
            searched = time.perf_counter() <= deadline
            if searched:
                rest = np.delete(np.arange(len(seeds)), best)
                order = rest[np.argsort(self._seed_costs(problem, p0, ic, seeds[rest]),
                                        kind="stable")]
                chosen, searched = self._choose(problem, p0, ic, [
                    Option(seeds[i], PlanStatus.SEED, f"seed {names[i]}") for i in order],
                    chosen, deadline)
        option, samples, margin, within, rank = chosen
        terms = solved.terms if option.z is solved.z and not held else None
        if terms is None:  # (the plan's cost is reported without the side term)
            terms = problem.terms(samples.position_m[1:], samples.velocity_mps[1:],
                                  samples.acceleration_mps2[1:])
        status = option.status if rank.safe else PlanStatus.UNSAFE
        message = option.message if searched else (
            f"{option.message}; not every seed checked: time budget reached")
        plan = Plan(t0, grid, p0, ic, option.z, samples, terms.total, terms, names[best],
                    solved.iterations, (time.perf_counter() - start) * 1e3, status, margin,
                    within, message, self.aircraft, wind, solved.stages, sides=held,
                    side_memory=self._side_memory(previous, t0, held), candidates=not lazy)
        if status == PlanStatus.UNSAFE and self._fallback is not None:
            now = time.perf_counter()
            if now - start > deadline - now:  # (a second replan: only if one more fits)
                return replace(plan, message=f"{plan.message}; the finer basis not tried: "
                                             "time budget reached")
            # (the same start: the budget is the whole replan's, the fallback's included)
            finer = self._fallback._plan_on(x, t0, reference, field_, u, previous, wind,
                                            start, sides=sides)
            if finer.safety_rank.safer_than(plan.safety_rank):
                plan = replace(finer, finer_basis=True, message=(
                    f"finer basis ({self.config.fallback_control_points} control points): "
                    f"{finer.message}"))
            plan = replace(plan, solve_ms=(time.perf_counter() - start) * 1e3)
        return plan

    def _deadline(self, start: float) -> float:
        """The ``time.perf_counter()`` value at which a replan started at ``start`` has spent
        its time budget (inf without one)."""
        budget = self.config.time_budget_s
        return math.inf if budget is None else start + budget

    def _seeds(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous: Plan | None,
               wind: NDArray[np.float64], coarse: CostProblem, *,
               deadline: float = math.inf, candidates: bool = True,
               ) -> tuple[NDArray[np.float64], list[str]]:
        """The seeds (B, n_free, 3) and their names: the candidates at each scale (unless not
        ``candidates``), then the reference fit, the reference mended within the limits (when
        the fit breaks one on the replan's ``coarse`` problem, and only before ``deadline``,
        a ``time.perf_counter()`` value) and the warm start (if any)."""
        cfg, grid = self.config, self.grid
        z_ref = grid.fit(p0, ic, ref_pos, ref_vel, operator=self._fit_fine,
                         velocity_weight_s=cfg.fit_velocity_weight_s)
        extra = [z_ref]
        extra_names = ["reference"]
        limited = self._reference_within_limits(p0, ic, ref_pos, ref_vel, z_ref, wind, coarse,
                                                deadline)
        if limited is not None:
            extra.append(limited)
            extra_names.append("reference within limits")
        if previous is not None:
            warm = self._warm_start(previous, p0, ic, t_abs)
            if warm is not None:
                extra.append(warm)
                extra_names.append("previous")
        if not candidates:
            return np.stack(extra), extra_names
        return self._with_candidates(x, u, p0, ic, np.stack(extra), extra_names, wind)

    def _with_candidates(self, x, u, p0, ic, seeds: NDArray[np.float64], names: list[str],
                         wind: NDArray[np.float64] | None = None,
                         ) -> tuple[NDArray[np.float64], list[str]]:
        """The candidate manoeuvres at each of ``seed_scales``, then ``seeds`` (the reference
        fit first, :meth:`_seeds`), with their names."""
        demands, cand_names = candidate_demands(self.aircraft, u)
        z_cand = self._candidate_fits(x, p0, ic, demands, wind)
        z_ref = seeds[0]
        scales = np.asarray(self.config.seed_scales)[:, None, None, None]
        z_cand = (z_ref + scales * (z_cand - z_ref)).reshape(-1, *z_ref.shape)
        return (np.concatenate([z_cand, seeds]),
                [*self._scaled_names(tuple(cand_names)), *names])

    def _reference_within_limits(self, p0, ic, ref_pos, ref_vel, z_ref,
                                 wind: NDArray[np.float64], coarse: CostProblem,
                                 deadline: float = math.inf) -> NDArray[np.float64] | None:
        """The plan the aircraft would fly with nothing around, when the reference fit
        ``z_ref`` breaks a limit on the coarse grid (else None): the tracking cost alone
        (no obstacles) solved on the coarse grid from the fit.

        Where the reference turns (a waypoint's fillet takes about 13 s at 30 m/s, a knot
        span of the default basis 14 s), its least-squares fit cannot follow the turn within
        the limits: it swings past the thrust and speed limits around each corner, costs
        1e3-3e5 on the limit walls, and loses the seed ranking to a candidate that flies
        straight on past the corner (cost 100-400 of position error) from which the solver
        does not recover within its budget. The fit's violations are what the solver mends
        quickly (it converges from the fit in 20-60 iterations); this seed is that mended
        fit, ranked with the others on the replan's full cost (obstacles included). The
        replan's ``coarse`` problem tells whether the fit is within the limits (they do not
        depend on the obstacles): the problem without obstacles is built only when it is
        not."""
        cfg = self.config
        every = self._every
        if self._every <= 1 or cfg.max_iterations == 0 or time.perf_counter() > deadline:
            return None
        if coarse.safety(*(a[0] for a in self._coarse_samples(p0, ic, z_ref[None])))[1]:
            return None
        rows = slice(every, None, every)
        n = ref_pos[rows].shape[0]
        problem = CostProblem(self.aircraft, cfg.cost, ref_pos[rows], ref_vel[rows],
                              np.empty((0, n, 3)), np.empty(0), wind)
        traj = self._coarse_trajectory(p0, ic)
        try:
            res = levenberg_marquardt(problem, traj, self._h_track_coarse, z_ref,
                                      max_iterations=cfg.max_iterations, deadline=deadline)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return None
        return res.z if np.all(np.isfinite(res.z)) else None

    def _seed_costs(self, problem: CostProblem, p0, ic, z) -> NDArray[np.float64]:
        """Costs of seeds ``z`` (B, n_free, 3) on the full grid."""
        grid = self.grid
        return problem.batch_total(p0 + grid.pos_ic[1:] @ ic + grid.pos_free[1:] @ z,
                                   grid.vel_ic[1:] @ ic + grid.vel_free[1:] @ z,
                                   grid.acc_ic[1:] @ ic + grid.acc_free[1:] @ z)

    def _candidate_fits(self, x, p0, ic, demands, wind=None) -> NDArray[np.float64]:
        """The candidate manoeuvres (B demands) simulated and fitted: (B, n_free, 3)."""
        cfg, grid = self.config, self.grid
        every = self._every
        n_coarse = grid.n_steps // every
        w_v, w_a = cfg.fit_velocity_weight_s, cfg.fit_acceleration_weight_s2
        # The fit as one product: the kernel writes the targets in the fit's layout.
        targets = candidate_fit_targets(self.aircraft, x, demands, cfg.candidate_step_s,
                                        n_coarse, cfg.envelope, w_v, w_a, wind)
        off = self._coarse_offset(p0, ic)
        offset = np.concatenate([off[0], w_v * off[1], w_a * off[2]])
        z = (self._fit_coarse @ targets).reshape(grid.n_free, len(demands), 3)
        z -= (self._fit_coarse @ offset)[:, None, :]
        return z.transpose(1, 0, 2)

    def _scaled_names(self, names: tuple[str, ...]) -> list[str]:
        """Seed names of the candidates at each of ``seed_scales`` (cached: they repeat)."""
        out = self._names.get(names)
        if out is None:
            out = []
            for scale in self.config.seed_scales:
                out += list(names) if scale == 1.0 else [f"{n}@{scale:g}" for n in names]
            self._names[names] = out
        return list(out)

    def _side_memory(self, previous: Plan | None, t0: float, held: dict[str, int]
                     ) -> dict[str, tuple[int, float]]:
        """The sides held by a plan starting at ``t0`` and, within ``seed_side_memory_s``,
        by the plans before it (:attr:`Plan.side_memory`)."""
        span = self.config.seed_side_memory_s
        memory = {}
        if span is not None and previous is not None and previous.t0_s <= t0:
            memory = {k: v for k, v in previous.side_memory.items() if t0 - v[1] <= span}
        memory.update({k: (v, t0) for k, v in held.items()})
        return memory

    def _remembered(self, previous: Plan, t0: float) -> dict[str, int]:
        """The sides kept at ``t0``: the previous plan's held sides; when it held none, those
        of its memory still within ``seed_side_memory_s`` (id -> side)."""
        span = self.config.seed_side_memory_s
        if previous.sides or span is None:
            return dict(previous.sides)
        return {k: v[0] for k, v in previous.side_memory.items() if t0 - v[1] <= span}

    def _sides_kept(self, previous: Plan | None, field_: ObstacleField, t0: float,
                    required) -> tuple[NDArray[np.int64], float] | tuple[()]:
        """The sides the previous plan held for the wrong-way jog fix (K,) or, when it held
        none, those held within ``seed_side_memory_s`` before it (:attr:`Plan.side_memory`),
        for the obstacles with no required side now, with the seed hysteresis's band for
        them (relative): ``seed_side_hysteresis``, half of it for remembered sides (older
        evidence: a turning intruder may have made the other side the right one since);
        ``()`` when there are none (or no hysteresis)."""
        band = self.config.seed_side_hysteresis
        if (previous is None or band is None
                or not previous.t0_s <= t0 <= previous.t0_s + previous.horizon_s):
            return ()
        sides = self._remembered(previous, t0)
        if not sides:
            return ()
        keep = np.array([sides.get(ident, 0) for ident in field_.ids], dtype=np.int64)
        if required is not None:
            keep[np.any(required != 0, axis=1)] = 0
        if not np.any(keep):
            return ()
        return keep, band if previous.sides else 0.5 * band

    def _miss_sides(self, coarse: CostProblem, field_: ObstacleField, t_abs, ref_pos, required,
                    kept):
        """The kept sides with, for each moving obstacle with none (and no required side)
        that the reference runs into (within its zone and the buffer) with a closest approach
        inside the horizon, the side of the reference's own miss."""
        idx = np.flatnonzero(~field_.is_static)
        if not idx.size:
            return kept
        every = self._every
        t = t_abs[every::every]
        k, dist, lateral = (a[0] for a in pass_sides_between(
            t, ref_pos[every::every][None], coarse.obstacle_centers_m[idx]))
        ok = ((dist <= field_.radii_m[idx] + self.config.cost.obstacle_buffer_m) & (k < t.size - 1)
              & (np.abs(lateral) >= self.config.seed_miss_side_m))
        if required is not None:
            ok &= ~np.any(required[idx] != 0, axis=1)
        if kept:
            ok &= kept[0][idx] == 0
        if not ok.any():
            return kept
        keep = np.zeros(len(field_), dtype=np.int64) if not kept else kept[0].copy()
        keep[idx[ok]] = np.sign(lateral[ok]).astype(np.int64)
        return keep, kept[1] if kept else self.config.seed_side_hysteresis

    def _best_seed(self, coarse, p0, ic, seeds, required=None, keep=None,
                   band: float | None = None, *, deadline: float = math.inf) -> int:
        """Index of the seed the solve starts from: the seed of least cost on the coarse grid
        (problem ``coarse``, where the solver's presolve runs too; :meth:`_cheapest_seed`,
        with the required and kept sides), unless a seed that follows the reference much
        more closely does better after a short solve (:meth:`_probed`, only before
        ``deadline``, a ``time.perf_counter()`` value)."""
        samples = self._coarse_samples(p0, ic, seeds)
        best, ok = self._cheapest_seed(coarse, seeds, samples, required, keep, band)
        if time.perf_counter() > deadline:
            return best
        return self._probed(coarse, p0, ic, seeds, samples, best, ok, keep, deadline)

    def _probed(self, coarse, p0, ic, seeds, samples, best: int,
                ok: NDArray[np.bool_] | None, keep: NDArray[np.int64] | None = None,
                deadline: float = math.inf) -> int:
        """``best``, or the seed that tracks the reference best (among those passing on the
        required sides, ``ok``, and on the kept sides ``keep`` (K,), :meth:`_sides_kept` and
        :meth:`_miss_sides`) when ``best`` is a candidate held for the whole horizon (at
        scale 1, :attr:`PlannerConfig.seed_scales`) whose tracking cost is higher by more
        than the cost of flying ``_PROBE_OFFSET_M`` off the reference over the whole horizon,
        and the other one reaches a lower cost within ``_PROBE_ITERATIONS`` iterations of the
        coarse solve from each.

        The seed ranking takes a seed's cost at face value, and the walls (a zone and its
        buffer, the last percent of a limit) cost 1e3-1e6 where a seed crosses them: a seed
        that follows the reference through another aircraft's predicted zone loses to an
        extreme candidate that turns away for the whole horizon (more than 1 km off its
        route, costs 100-400). From the candidate the solver stays there (a held turn's
        basin: 164 -> 136 in 20 iterations, an ``iteration-limit`` plan of cost 120); from
        the reference's seed it leaves the zone within 20 iterations and converges (cost
        0.4). Measured on the dense-airspace benchmark (``benchmarks/rules_dense.py``).
        A scaled candidate (a direction, not a held manoeuvre) is left alone: probed too, it
        moved single-intruder campaign plans to earlier returns (turn3, seed 11, encounter
        177: 190 -> 153 m). The probe never leaves a kept side: two equipped aircraft without
        the rules, each probing against the other's newest plan, swapped sides at every
        replan until they met (equipped-crossing, seed 10, encounter 592: 63 m apart; 264 m
        with the probe on the kept sides)."""
        scales = self.config.seed_scales
        n_demands = self._n_demands
        if 1.0 not in scales:
            return best
        held = scales.index(1.0) * n_demands
        if not held <= best < held + n_demands:
            return best
        pos, vel, _ = samples
        cfg = self.config.cost
        dp = pos - coarse.desired_position_m[None]
        dv = vel - coarse.desired_velocity_mps[None]
        track = (cfg.position_weight * np.einsum("bnj,bnj->b", dp, dp)
                 + cfg.speed_weight * np.einsum("bnj,bnj->b", dv, dv)) / pos.shape[1]
        if ok is not None:
            track = np.where(ok, track, np.inf)
        alt = int(np.argmin(track))
        if not track[best] - track[alt] > cfg.position_weight * _PROBE_OFFSET_M ** 2:
            return best
        if keep is not None and np.any(keep != 0):
            sided = keep != 0
            t = np.arange(1, pos.shape[1] + 1) * self.config.candidate_step_s
            got = seed_sides(t, pos, coarse.obstacle_centers_m[sided])[0]
            on_kept = np.where(np.all(got == keep[sided][None, :], axis=1), track, np.inf)
            alt = int(np.argmin(on_kept))
            if not track[best] - on_kept[alt] > cfg.position_weight * _PROBE_OFFSET_M ** 2:
                return best
        traj = self._coarse_trajectory(p0, ic)
        reached = []
        for i in (best, alt):
            try:
                res = levenberg_marquardt(coarse, traj, self._h_track_coarse, seeds[i],
                                          max_iterations=_PROBE_ITERATIONS, deadline=deadline)
                reached.append(res.cost if np.all(np.isfinite(res.z)) else math.inf)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError):
                reached.append(math.inf)
        return alt if reached[1] < reached[0] else best

    def _cheapest_seed(self, coarse, seeds, samples, required=None, keep=None,
                       band: float | None = None) -> tuple[int, NDArray[np.bool_] | None]:
        """Index of the seed of least cost on the coarse grid (problem ``coarse``), where the
        solver's presolve runs too; with ``required`` sides (K, N_coarse) (:func:`_required_sides`),
        among the seeds that pass every obstacle on its side when any does.

        With ``keep`` (K,), the sides the previous plan held (:meth:`_sides_kept`), the best
        seed that passes on those sides wins if it costs at most
        ``band`` (relative; default ``PlannerConfig.seed_side_hysteresis``) more than the best
        one: the side of
        passing does not flip between replans over small cost differences (each flip starts
        a move the other way first: a wrong-way jog)."""
        if required is None or not np.any(required):
            best = coarse.argmin(*samples)
            # only kept sides: the best seed overall wins when it passes on them, which needs
            # its own sides alone (the sides of all the seeds only when it does not)
            if keep is None or self._passes_kept(coarse, samples[0][best], keep):
                return best, None
        # the sides of the obstacles with a required or kept side only (the others cost
        # nothing here: with 19 other aircraft, 19 times the work for nothing)
        sided = np.zeros(coarse.obstacle_centers_m.shape[0], dtype=bool)
        if required is not None:
            sided |= np.any(required != 0, axis=1)
        if keep is not None:
            sided |= keep != 0
            keep = keep[sided]
        t = np.arange(1, samples[0].shape[1] + 1) * self.config.candidate_step_s
        centers = coarse.obstacle_centers_m[sided]
        got, t_cpa, _ = seed_sides(t, samples[0], centers)
        ok = np.ones(len(seeds), dtype=bool)
        if required is not None and np.any(required):
            every = self._every
            req = required[sided][:, every - 1::every]  # on the coarse rows
            k_cpa = np.clip(np.rint(t_cpa / self.config.candidate_step_s).astype(int) - 1, 0,
                            req.shape[1] - 1)
            need = np.take_along_axis(req[None, :, :].repeat(len(seeds), 0),
                                      k_cpa[:, :, None], axis=2)[:, :, 0]
            ok = np.all((need == 0) | (got == need), axis=1)
            if not ok.any():
                ok[:] = True
        if ok.all():  # (no copies of the samples)
            best = coarse.argmin(*samples)
        else:
            idx = np.flatnonzero(ok)
            best = int(idx[coarse.argmin(*(a[idx] for a in samples))])
        if keep is None:
            return best, ok
        same = ok & np.all((keep[None, :] == 0) | (got == keep[None, :]), axis=1)
        if same[best] or not same.any():
            return best, ok
        idx = np.flatnonzero(same)
        kept = int(idx[coarse.argmin(*(a[idx] for a in samples))])
        costs = coarse.batch_total(*(a[[best, kept]] for a in samples))
        limit = costs[0] * (1.0 + (self.config.seed_side_hysteresis if band is None else band))
        return (kept if costs[1] <= limit else best), ok

    def _quiet_seed(self, coarse: CostProblem, p0, ic, seeds: NDArray[np.float64],
                    keep: NDArray[np.int64] | None) -> int | None:
        """Index of the best of ``seeds`` (the cheap ones: no candidates) when the candidates
        cannot matter (``PlannerConfig.candidates_above_cost``), else None: it costs at most
        the threshold on the coarse grid, keeps outside every zone and its buffer and within
        the limits there, and passes every obstacle with a kept side ``keep`` (K,) on it."""
        samples = self._coarse_samples(p0, ic, seeds)
        if not coarse.batch_total(*samples).min() <= self.config.candidates_above_cost:
            return None  # (the cheapest test first: one kernel call)
        best = coarse.argmin(*samples)  # (the seed ranking's own ties)
        one = tuple(a[best] for a in samples)
        margin, within = coarse.safety(*one)
        # outside every zone's buffer too: a zone that the coarse grid's penalties miss
        # (small and fast, between its points) is not quiet
        if not (margin >= self.config.cost.obstacle_buffer_m and within):
            return None
        if keep is not None and not self._passes_kept(coarse, one[0], keep):
            return None
        return best

    def _passes_kept(self, coarse, pos: NDArray[np.float64], keep: NDArray[np.int64]) -> bool:
        """Whether a seed's coarse positions ``pos`` (N_coarse, 3) pass every obstacle with a
        kept side ``keep`` (K,) (:meth:`_sides_kept`, :meth:`_miss_sides`) on that side."""
        sided = keep != 0
        t = np.arange(1, pos.shape[0] + 1) * self.config.candidate_step_s
        got = seed_sides(t, pos[None], coarse.obstacle_centers_m[sided])[0][0]
        return bool(np.all(got == keep[sided]))

    def _turn_rate_rps(self, ref_vel: NDArray[np.float64]) -> float:
        """The steady turn rate at full bank at the reference's median speed, rad/s."""
        ac = self.aircraft
        speed = max(float(np.median(np.hypot(ref_vel[:, 0], ref_vel[:, 1]))), 1.0)
        return ac.gravity_mps2 * math.tan(ac.limits.bank_rad[1]) / speed

    def _hold_sides(self, problem: CostProblem, coarse: CostProblem, p0, ic, t_abs, ref_pos,
                    ref_vel, field_: ObstacleField, z_best, required):
        """The full and coarse problems with the side-of-passing term (``docs/rules.md``), and
        the side held per obstacle id.

        Per obstacle: the required side where one holds at the best seed's closest approach;
        else, with ``seed_side_reach_m``, for a moving obstacle that the best seed or the
        reference passes within the zone, the buffer and that distance (a static one: that
        the reference passes within the zone and the buffer), the best seed's own side, when
        its closest approach lies inside the horizon (the jog fix), and when the seed moves
        that way from the reference to pass it or, for a moving obstacle, the reference
        itself passes it on that side. The term holds it on the grid times before the seed's
        closest approach (and within the request's window), across the reference's course;
        for an equipped aircraft predicted along its broadcast plan, only on the pass's own
        leg of the reference (:func:`splinecas.rules.shaping.on_pass_leg`).
        """
        cfg = self.config
        reach = cfg.seed_side_reach_m
        if (cfg.cost.side_weight <= 0.0 or not len(field_)
                or (reach is None and (required is None or not np.any(required)))):
            return problem, coarse, {}
        g = self.grid  # (the positions only, as grid.sample computes them)
        pos = (p0[None, :] + g.pos_ic @ ic + g.pos_free @ z_best)[1:]
        centers = problem.obstacle_centers_m
        t = t_abs[1:]
        # the best seed's side, time and distance of passing each obstacle (from the pass
        # kernel: its distance is the square root of the least squared distance summed as
        # np.einsum sums it); the reference's, when asked for
        seed_pass = seed_sides(t, pos[None], centers)
        ref_pass = None
        if reach is not None:
            # the jog fix's obstacles: moving ones that the best seed or the reference passes
            # within reach (the seed alone misses most: a seed at a quarter of a full-bank
            # turn passes a head-on intruder 300-400 m off, the solved plan 150-200 m), and
            # static ones that the reference runs into (within the zone and the buffer: the
            # culled replan of many static obstacles keeps all of those, so it holds the same
            # sides as the replan on all of them; within reach, a city block's buildings
            # under the route were held too, and the cull had to keep 7 times as many)
            radii = np.asarray(field_.radii_m, dtype=float).reshape(len(field_), -1)[:, 0]
            ref_pass = seed_sides(t, ref_pos[None, 1:], centers)
            dist = ref_pass[2][0].copy()
            moving = np.flatnonzero(~field_.is_static)
            if moving.size:
                dist[moving] = np.minimum(dist[moving], seed_pass[2][0][moving])
            close = dist <= radii + cfg.cost.obstacle_buffer_m + np.where(
                field_.is_static, 0.0, reach)
            # an equipped aircraft predicted along its broadcast plan that the reference
            # itself clears (zone, buffer and margin) needs no avoidance: no side is held for
            # it. Its plan changes at its next replans (it avoids too), and the side held
            # across a reference that turns within the horizon pushed plans 100-180 m off
            # their circuits' corners in the dense scenario (docs/traffic.md).
            heard = np.array([k for k in moving if field_.paths[k] is not None], dtype=np.intp)
            if heard.size:
                rel = ref_pos[None, 1:] - centers[heard]
                gap = np.sqrt(np.einsum("knj,knj->kn", rel, rel))
                gap -= radii[heard, None] + cfg.cost.obstacle_buffer_m
                if problem.obstacle_margins_m is not None:  # (field_'s margins on this grid)
                    gap -= problem.obstacle_margins_m[heard]
                close[heard] &= gap.min(axis=1) <= 0.0
            if not close.any() and (required is None or not np.any(required)):
                return problem, coarse, {}  # nothing to hold (the common case)
        got, t_cpa, dist = seed_pass[0][0], seed_pass[1][0], seed_pass[2][0]
        n = t.size
        k_cpa = np.minimum(np.searchsorted(t, t_cpa - 1e-9), n - 1)  # (never below 0)
        want = np.zeros(len(field_), dtype=np.int64)
        own = np.zeros(len(field_), dtype=bool)
        window = np.zeros((len(field_), n), dtype=bool)
        before = t[None, :] <= t_cpa[:, None] + 1e-9
        if required is not None:
            want = required[np.arange(len(field_)), k_cpa].astype(np.int64)
            window = (required != 0) & before
        if reach is not None:
            # a closest approach at the horizon's end is no pass yet: the seed is still
            # closing there and its side says nothing (waypoint-turn: straight on past the
            # corner "passed" the obstacle on the right; the plan then turned inside it)
            own = (want == 0) & close & (k_cpa < n - 1) & (got != 0)
            want = np.where(own, got, want)
            window[own] = before[own]
            if heard.size:
                # An equipped aircraft's side (held or required) is charged on the pass's
                # own leg only. Charged across a reference that turns before the pass, the
                # wall took in the corner's own tracking error (no plan within the limits
                # flies a timed fillet exactly, and a lag along one leg is an offset across
                # the next): plans swung 60-650 m wide of their circuits' corners after one
                # such replan, most of the dense benchmark's aircraft off their routes with
                # nobody in the way (docs/traffic.md). The jog it fixes is a lobe before a
                # pass on the same leg; before a corner, the wrong way is another direction.
                window[heard] &= on_pass_leg(ref_vel[1:], k_cpa[heard], float(t[1] - t[0]))
        rows = np.flatnonzero((want != 0) & window.any(axis=1))
        # the course across which the term acts, and the relative velocity at the pass
        vh = ref_vel[1:, :2]
        speed = np.hypot(vh[:, 0], vh[:, 1])
        vh = np.where(speed[:, None] > 1e-9, vh / np.maximum(speed, 1e-9)[:, None], 0.0)
        d = np.zeros((rows.size, n, 3))
        allowance = np.zeros(rows.size)
        unmoved = []  # the jog fix's rows whose seed does not move that way to pass
        for r, k in enumerate(rows):
            kc = k_cpa[k]
            lo, hi = max(kc - 1, 0), min(kc + 1, n - 1)
            v_int = (centers[k, hi] - centers[k, lo]) / max(t[hi] - t[lo], 1e-9)
            along = float(np.dot(ref_vel[1 + kc, :2] - v_int[:2], vh[kc]))
            sign = float(want[k]) * (1.0 if along > 1e-9 else -1.0 if along < -1e-9 else 0.0)
            on = window[k]
            d[r, on, 0] = -vh[on, 1] * sign
            d[r, on, 1] = vh[on, 0] * sign
            allowance[r] = max(0.0, -float(np.dot(p0 - ref_pos[0], d[r, 0] if on[0] else
                                                  d[r, np.argmax(on)])))
            if own[k] and not float(np.dot(pos[kc] - ref_pos[1 + kc], d[r, kc])) > 0.0:
                unmoved.append(r)
        if unmoved:
            # the seed does not move that way to pass it: nothing to hold, unless the obstacle
            # moves and the reference itself passes it on that side (its straight-line miss;
            # none when its closest approach is the horizon's end: no pass yet). A seed that
            # descends under a head-on intruder passes on the side of the reference's miss
            # without moving across the course; nothing held there, the solved plan's basis
            # lobe went 6-12 m the wrong way before its avoidance on that side.
            ks = rows[unmoved]
            if ref_pass is None:
                ref_pass = seed_sides(t, ref_pos[None, 1:], centers)
            ref_side = np.where(ref_pass[1][0][ks] < t[-1] - 1e-9, ref_pass[0][0][ks], 0)
            for r, k, side in zip(unmoved, ks, ref_side, strict=True):
                if field_.is_static[k] or side != want[k]:
                    d[r] = 0.0
        _one_side_at_a_time(d, allowance, k_cpa[rows], pos - ref_pos[1:])
        keep = np.any(d != 0.0, axis=(1, 2))
        held = {field_.ids[k]: int(want[k]) for k in rows[keep]}
        # the required sides' pass rows (the rules of the air): see _pass_rows
        if np.any(~own[rows] & (want[rows] != 0) & (got[rows] == want[rows])
                  & (k_cpa[rows] > 0)):
            d_pass, a_pass, passing = _pass_rows(
                rows, want, own, got, k_cpa, t, centers, ref_pos[1:], ref_vel[1:], field_,
                cfg.cost.obstacle_buffer_m, cfg.cost.side_pass_window_s, p0 - ref_pos[0],
                float(t_abs[0]), self._turn_rate_rps(ref_vel[1:]))
        else:  # (none could be a pass row: no required side the best seed passes on)
            d_pass, a_pass, passing = np.zeros((0, n, 3)), np.zeros(0), []
        d = np.concatenate([d[keep], d_pass])
        allowance = np.concatenate([allowance[keep], a_pass])
        if not d.shape[0]:
            return problem, coarse, {}
        every = self._every
        held.update({field_.ids[k]: int(want[k]) for k in passing})
        return (problem.with_sides(d, allowance),
                coarse.with_sides(np.ascontiguousarray(d[:, every - 1::every]), allowance),
                held)

    def _coarse_samples(self, p0, ic, z):
        """Position, velocity, acceleration (B, N // every, 3) of coefficients z (B, n, 3) on
        the coarse grid: one matrix product for the whole batch, the initial-condition part
        included (``[X_free, X_ic ic] @ [z; I]``)."""
        n_batch, n_free, _ = z.shape
        maps = self._coarse_memo(p0, ic).maps
        stacked = np.empty((n_free + 3, n_batch, 3))
        stacked[:n_free] = z.transpose(1, 0, 2)
        stacked[n_free:] = _EYE3[:, None, :]
        out = (maps @ stacked.reshape(n_free + 3, -1)).reshape(3, -1, n_batch, 3)
        out = out.transpose(0, 2, 1, 3)
        return out[0], out[1], out[2]

    def _coarse_offset(self, p0, ic):
        """The initial-condition part of the coarse samples, (3, rows, 3); never to be written.

        A replan asks for it three times (the candidates' fit, the seeds' samples, the
        presolve) with the same ``p0`` and ``ic``: the last one is kept (by identity of both
        arrays, which a replan never writes). It stays writable, so that the solver's kernel
        takes it without a copy (one signature), and only reads it."""
        return self._coarse_memo(p0, ic).offset

    def _coarse_memo(self, p0, ic) -> _CoarseOffset:
        """:meth:`_coarse_offset` and the seeds' sample maps of this ``p0`` and ``ic`` (the
        last ones asked for, kept by identity of both arrays)."""
        memo = self._offset_memo
        if memo is not None and memo.p0 is p0 and memo.ic is ic:
            return memo
        off = (self._coarse_ic @ ic).reshape(3, -1, 3)
        off[0] += p0
        memo = _CoarseOffset(p0, ic, off, np.hstack([self._coarse_free, off.reshape(-1, 3)]))
        self._offset_memo = memo
        return memo

    def _coarse_trajectory(self, p0, ic) -> AffineTrajectory:
        """The affine map from free control points to the coarse grid's samples (the
        presolve's, the probe's and the seed within the limits' solves)."""
        off, maps = self._coarse_offset(p0, ic), self._coarse
        return AffineTrajectory(off[0], off[1], off[2], maps.pos_free, maps.vel_free,
                                maps.acc_free, self._coarse_spans, self._coarse_pos_free_t)

    def _aligned_row(self, previous: Plan, t_s: float) -> int | None:
        """Row of ``previous.samples`` at time ``t_s`` if the plan was made on this grid and
        ``t_s`` is one of its grid times (the closed loop replans on grid times), else None."""
        shift = (t_s - previous.t0_s) / self.grid.step_s
        k = round(shift)
        if abs(shift - k) < 1e-6 and 0 <= k <= self.grid.n_steps and self.grid.same_as(
                previous.grid):
            return k
        return None

    def _warm_start(self, previous: Plan, p0, ic, t_abs):
        """The previous plan fitted on the new grid where it exists, flown straight beyond.

        Past the previous plan's end there is nothing to follow: there the fit only asks for
        zero acceleration (straight, steady flight). A constant-velocity continuation of the
        positions, or the reference, as targets there made the fit swing past the limits in
        the last seconds (seed costs of 1e5 and more instead of the previous optimum's ~3).
        """
        grid = self.grid
        if previous.grid.step_s != grid.step_s or t_abs[0] < previous.t0_s:
            return None
        overlap = int(np.count_nonzero(t_abs <= previous.t0_s + previous.horizon_s + 1e-9))
        if overlap < 2:
            return None
        k = self._aligned_row(previous, t_abs[0])
        if k is not None:  # aligned grids: reuse the previous plan's samples
            pos = previous.samples.position_m[k:k + overlap]
            vel = previous.samples.velocity_mps[k:k + overlap]
        else:
            s = previous.at(t_abs[:overlap])
            pos, vel = s.position_m, s.velocity_mps
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            return None
        w_v, w_a = self.config.fit_velocity_weight_s, self.config.fit_acceleration_weight_s2
        inside, tail = slice(1, overlap), slice(overlap, None)
        operator = self._warm_operators.get(overlap)
        if operator is None:
            operator = np.linalg.pinv(np.vstack([grid.pos_free[inside],
                                                 w_v * grid.vel_free[inside],
                                                 w_a * grid.acc_free[tail]]))
            self._warm_operators[overlap] = operator
        rhs = np.concatenate([pos[1:] - p0 - grid.pos_ic[inside] @ ic,
                              w_v * (vel[1:] - grid.vel_ic[inside] @ ic),
                              -w_a * (grid.acc_ic[tail] @ ic)])
        return operator @ rhs

    def _solve(self, problem: CostProblem, p0, ic, z0: NDArray[np.float64], deadline: float,
               coarse: CostProblem | None = None):
        """Solve from ``z0``: presolved on the coarse grid when ``coarse`` (the same cost on
        the coarse grid) is given and the configuration asks for it, then on the full grid.
        Never raises: a failed presolve is polished from ``z0`` and said in the message."""
        cfg, grid = self.config, self.grid
        if cfg.max_iterations == 0:
            return Solved(None, 0, "solver disabled", PlanStatus.SEED)
        if cfg.solver != "levenberg-marquardt":
            return self._solve_scipy(problem, p0, ic, z0, deadline)
        solve = levenberg_marquardt
        stages: list[SolveStage] = []
        # (without a coarser grid, e.g. step_s == candidate_step_s, nothing to presolve on)
        presolve = cfg.presolve and coarse is not None and self._every > 1
        z, model = z0, None
        if presolve:
            traj = self._coarse_trajectory(p0, ic)
            try:
                res = solve(coarse, traj, self._h_track_coarse, z0,
                            max_iterations=cfg.max_iterations, deadline=deadline)
                if np.isfinite(res.z).all() and np.isfinite(res.hessian).all():
                    # the polish's first step uses the presolve's model Hessian: the same cost
                    # sampled 5x more sparsely, at nearly the same point
                    z, model = res.z, res.hessian
                    stages.append(SolveStage("coarse", res.iterations, PlanStatus(res.status),
                                             res.message))
                else:
                    stages.append(SolveStage("coarse", res.iterations, None, res.message,
                                             "non-finite values"))
            except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                stages.append(SolveStage("coarse", 0, None, "", str(exc)))  # polish the seed
        presolved = sum(stage.iterations for stage in stages)
        pf, vf, af, pf_t = grid._solver_maps
        traj = AffineTrajectory(p0 + grid.pos_ic[1:] @ ic, grid.vel_ic[1:] @ ic,
                                grid.acc_ic[1:] @ ic, pf, vf, af, self._full_spans, pf_t)
        try:
            budget = cfg.polish_max_iterations if model is not None else cfg.max_iterations
            res = solve(problem, traj, self._h_track, z, max_iterations=budget,
                        deadline=deadline, model_hessian=model)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            stages.append(SolveStage("full", 0, None, "", str(exc)))
            return Solved(None, presolved, f"solver failed: {exc}", PlanStatus.SEED,
                          tuple(stages))
        iterations = presolved + res.iterations
        if not np.isfinite(res.z).all():
            stages.append(SolveStage("full", res.iterations, None, res.message,
                                     "non-finite values"))
            return Solved(None, iterations, "solver returned non-finite values",
                          PlanStatus.SEED, tuple(stages))
        stages.append(SolveStage("full", res.iterations, PlanStatus(res.status), res.message))
        if iterations == 0 and res.status == PlanStatus.TIME_LIMIT:  # z is the seed's
            return Solved(None, 0, "time budget reached before the solver's first step",
                          PlanStatus.SEED, tuple(stages))
        message = res.message
        if presolve:
            first = stages[0]
            note = "" if first.error is None else f"presolve failed ({first.error}); "
            message = (f"{note}{presolved} iterations on the coarse grid, {res.iterations} on "
                       f"the full grid: {message}")
        return Solved(res.z, iterations, message, PlanStatus(res.status), tuple(stages),
                      res.terms)

    def _solve_scipy(self, problem: CostProblem, p0, ic, z0: NDArray[np.float64],
                     deadline: float):
        cfg, grid = self.config, self.grid
        shape = z0.shape
        lin = self._precondition  # z = lin^T y, dJ/dy = lin dJ/dz
        pos_ic = p0 + grid.pos_ic[1:] @ ic
        vel_ic = grid.vel_ic[1:] @ ic
        acc_ic = grid.acc_ic[1:] @ ic
        pf, vf, af = grid.pos_free[1:], grid.vel_free[1:], grid.acc_free[1:]

        def fun(yflat: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
            z = lin.T @ yflat.reshape(shape)
            j, gp, gv, ga = problem.value_and_gradient(pos_ic + pf @ z, vel_ic + vf @ z,
                                                       acc_ic + af @ z)
            grad = lin @ (self._pos_free_t @ gp + self._vel_free_t @ gv + self._acc_free_t @ ga)
            if not (math.isfinite(j) and np.all(np.isfinite(grad))):
                return math.inf, np.zeros(yflat.size)
            return j, grad.ravel()

        timed_out = False

        def callback(intermediate: Any) -> None:
            nonlocal timed_out
            if time.perf_counter() > deadline:
                timed_out = True
                raise StopIteration

        try:
            y0 = np.linalg.solve(lin.T, z0)
            res = scipy.optimize.minimize(fun, y0.ravel(), jac=True, method="L-BFGS-B",
                                          callback=callback,
                                          options={"maxiter": cfg.max_iterations, "gtol": 1e-7,
                                                   "ftol": 1e-12})
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            return Solved(None, 0, f"solver failed: {exc}", PlanStatus.SEED,
                          (SolveStage("full", 0, None, "", str(exc)),))
        if not np.all(np.isfinite(res.x)):
            return Solved(None, int(res.nit), "solver returned non-finite values",
                          PlanStatus.SEED, (SolveStage("full", int(res.nit), None,
                                                       str(res.message), "non-finite values"),))
        if timed_out:
            status = PlanStatus.TIME_LIMIT
        elif res.success:
            status = PlanStatus.OPTIMAL
        elif res.nit >= cfg.max_iterations:
            status = PlanStatus.ITERATION_LIMIT
        else:  # precision loss
            status = PlanStatus.OPTIMAL if res.status == 2 else PlanStatus.ITERATION_LIMIT
        # (SciPy's own message for a stop from the callback is "`callback` raised
        # `StopIteration`.")
        message = "time budget reached" if timed_out else str(res.message)
        return Solved(lin.T @ res.x.reshape(shape), int(res.nit), message, status,
                      (SolveStage("full", int(res.nit), status, message),))

    def _safety(self, problem: CostProblem, samples: TrajectorySamples) -> tuple[float, bool]:
        return problem.safety(samples.position_m[1:], samples.velocity_mps[1:],
                              samples.acceleration_mps2[1:])

    def _choose(self, problem: CostProblem, p0, ic, options: Sequence[Option],
                incumbent: Chosen | None = None, deadline: float = math.inf,
                ) -> tuple[Chosen, bool]:
        """The first option that is safe; else the safest (:class:`SafetyRank`; on equal ranks
        the earliest, ``incumbent`` coming before ``options``), and whether every option was
        looked at: past ``deadline`` (a ``time.perf_counter()`` value) the search stops, with
        at least one option looked at."""
        best = incumbent
        for i, option in enumerate(options):
            if i and time.perf_counter() > deadline:
                return best, False
            samples = self.grid._sample(p0, ic, option.z)  # (shapes the planner's own)
            margin, within = self._safety(problem, samples)
            chosen = Chosen(option, samples, margin, within, SafetyRank.of(margin, within))
            if chosen.rank.safe:
                return chosen, True
            if best is None or chosen.rank.safer_than(best.rank):
                best = chosen
        if best is None:
            raise ValueError("options: expected at least one option")
        return best, True
