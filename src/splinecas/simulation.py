"""The receding-horizon closed loop (the paper's Fig. 2) and its result.

Every output step ``step_s`` the flown aircraft (the point-mass model, integrated with RK4 at
``step_s / substeps``) receives inputs from a tracking law that follows the current plan:

    a_cmd = a_plan + k_p (p_plan - p) + k_d (v_plan - v)
    [phi, T, n] = flatness(v, a_cmd), clipped to the input limits

Because the flatness map turns the point-mass model into a double integrator in position, the
feed-forward ``a_plan`` flies the plan exactly when the aircraft is on it, and the feedback makes
the error decay as a damped second-order system when it is not (model mismatch, a disturbance,
or the small mismatch between a spline and the integrated dynamics).

The planner runs every ``replan_s`` and also at once when an obstacle becomes known (a pop-up):
the plan being flown was made without it and may pass through it, and waiting up to
``replan_s`` (300 m at 30 m/s) could leave too little room to avoid it. An obstacle is unknown
before its ``appears_s``. The loop never raises once started: a planner failure keeps the
current plan and is recorded in the replan's status.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import kernels
from .aircraft import AircraftParams, wind_array
from .candidates import EnvelopeProtection
from .obstacles import ObstacleField
from .planner import Plan, Planner, PlannerConfig

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["ReplanRecord", "SimulationResult", "TrackingGains", "fly_segment",
           "planner_config_for", "simulate"]


@dataclass(frozen=True)
class ReplanRecord:
    """One replan of the closed loop.

    Parameters
    ----------
    t_s : float
        Simulation time of the replan, s.
    solve_ms : float
        Wall time of the whole replan (candidates and optimisation), ms.
    status : str
        The planner's status (see :class:`splinecas.planner.Plan`).
    cost : float
        Cost of the plan flown.
    seed : str
        Name of the candidate that seeded the solver.
    iterations : int
        Solver iterations.
    reason : str
        ``"initial"``, ``"periodic"`` or ``"pop-up"``.
    """

    t_s: float
    solve_ms: float
    status: str
    cost: float
    seed: str
    iterations: int
    reason: str


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Everything a metric or a figure needs from one closed-loop run.

    Parameters
    ----------
    scenario : Scenario
        The scenario that was flown.
    t_s : ndarray, shape (N,)
        Output times, s.
    state : ndarray, shape (N, 6)
        ``[x, y, z, gamma, chi, V]`` at ``t_s`` (m, rad, m/s).
    inputs : ndarray, shape (N, 3)
        ``[phi, T, n]`` applied on ``[t_k, t_k+1)`` (zero-order hold), rad, N, -.
    replans : tuple of ReplanRecord
        The replans, in time order.
    plans : tuple
        The plans flown (``splinecas.planner.Plan``), for drawing; may be empty.
    """

    scenario: Scenario
    t_s: NDArray[np.float64]
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    replans: tuple[ReplanRecord, ...] = ()
    plans: tuple[Any, ...] = ()

    @property
    def position_m(self) -> NDArray[np.float64]:
        """Positions, m, shape (N, 3)."""
        return self.state[:, :3]

    @property
    def flight_path_rad(self) -> NDArray[np.float64]:
        """Flight-path angle, rad."""
        return self.state[:, 3]

    @property
    def heading_rad(self) -> NDArray[np.float64]:
        """Heading from +x towards +y, rad."""
        return self.state[:, 4]

    @property
    def speed_mps(self) -> NDArray[np.float64]:
        """Airspeed, m/s."""
        return self.state[:, 5]

    @property
    def velocity_mps(self) -> NDArray[np.float64]:
        """Earth-axis velocity, m/s, shape (N, 3)."""
        g, c, v = self.state[:, 3], self.state[:, 4], self.state[:, 5]
        return np.column_stack([v * np.cos(g) * np.cos(c), v * np.cos(g) * np.sin(c),
                                v * np.sin(g)])

    @property
    def bank_rad(self) -> NDArray[np.float64]:
        """Bank angle applied, rad."""
        return self.inputs[:, 0]

    @property
    def thrust_n(self) -> NDArray[np.float64]:
        """Thrust applied, N."""
        return self.inputs[:, 1]

    @property
    def load_factor(self) -> NDArray[np.float64]:
        """Load factor applied."""
        return self.inputs[:, 2]


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the plan-tracking law.

    Parameters
    ----------
    position_per_s2 : float
        ``k_p``, 1/s^2 (natural frequency squared).
    velocity_per_s : float
        ``k_d``, 1/s (twice the damping ratio times the natural frequency).
    substeps : int
        RK4 steps per output step (default 1: RK4 at 0.2 s is accurate to about 1e-6 m per step
        here, the model's time constants being seconds; halving the step changed no closest
        approach of the built-in scenarios by more than 1 cm).
    envelope : EnvelopeProtection
        Envelope protection applied to the tracking law's inputs (the candidates' law of
        :mod:`splinecas.candidates`, at 2 % inside the speed and flight-path limits and without
        a heading window): however bad the plan, the flown aircraft does not leave its speed
        and flight-path envelope, so it can neither stall nor overspeed.
    """

    position_per_s2: float = 0.16
    velocity_per_s: float = 0.72
    substeps: int = 1
    envelope: EnvelopeProtection = field(default_factory=lambda: EnvelopeProtection(
        inset_fraction=0.02, time_constant_s=2.0, heading_change_rad=math.inf))


def planner_config_for(scenario: Scenario, **overrides: Any) -> PlannerConfig:
    """The :class:`PlannerConfig` a scenario's ``planner`` section asks for."""
    ps = scenario.planner
    values: dict[str, Any] = {"horizon_s": ps.horizon_s, "step_s": ps.step_s, "basis": ps.basis,
                              "degree": ps.degree, "control_points": ps.control_points}
    values.update(overrides)
    return PlannerConfig(**values)


def simulate(scenario: Scenario, *, planner_config: PlannerConfig | None = None,
             gains: TrackingGains | None = None,
             progress: Callable[[float], None] | None = None,
             keep_plans: bool = True) -> SimulationResult:
    """Fly a scenario in closed loop with receding-horizon replanning.

    Parameters
    ----------
    scenario : Scenario
        What to fly (``splinecas.load_scenario``).
    planner_config : PlannerConfig, optional
        Planner settings; default from the scenario's ``planner`` section.
    gains : TrackingGains, optional
        Tracking-law gains.
    progress : callable, optional
        Called with the completed fraction (0..1) after each replan.
    keep_plans : bool
        Keep every plan flown in the result (for drawing).

    Returns
    -------
    SimulationResult
    """
    from .scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    gains = gains or TrackingGains()
    config = planner_config or planner_config_for(scenario)
    aircraft = scenario.aircraft
    planner = Planner(aircraft, config)
    field_ = ObstacleField.from_obstacles(scenario.obstacles)
    step = config.step_s
    n_out = round(scenario.duration_s / step)
    replan_every = max(1, round(scenario.planner.replan_s / step))

    t_out = np.arange(n_out + 1) * step
    states = np.empty((n_out + 1, 6))
    inputs = np.empty((n_out + 1, 3))
    x = scenario.ownship.state()
    u = planner.steady_inputs(x)
    plan: Plan | None = None
    records: list[ReplanRecord] = []
    plans: list[Plan] = []
    appears = field_.appears_s
    # The first output step at which each obstacle is known (appears_s <= t).
    popups = sorted({max(0, math.ceil((a - 1e-9) / step)) for a in appears})
    fly = kernels.fly_segment_fast if planner.uses_kernels else fly_segment
    known = 0
    last_replan = 0
    k = 0
    while k <= n_out:
        t = float(t_out[k])
        now_known = int(np.count_nonzero(appears <= t + 1e-9))
        reason = None
        if plan is None:
            reason = "initial"
        elif now_known > known:
            reason = "pop-up"
        elif k - last_replan >= replan_every:
            reason = "periodic"
        known = now_known
        if reason is not None:
            plan = _replan(planner, x, t, scenario, field_, u, plan, reason, records)
            if keep_plans:
                plans.append(plan)
            last_replan = k
            if progress is not None:
                progress(t / max(scenario.duration_s, 1e-9))
        # Fly the plan until the next replan, pop-up or the end.
        k_end = min([last_replan + replan_every, n_out + 1] + [p for p in popups if p > k])
        i0 = round((t - plan.t0_s) / step)
        seg_states, seg_inputs, x, u = fly(aircraft, x, u, plan, i0, k_end - k,
                                           k_end <= n_out, gains, step)
        states[k:k_end] = seg_states
        inputs[k:k_end] = seg_inputs
        k = k_end
    if progress is not None:
        progress(1.0)
    return SimulationResult(scenario, t_out, states, inputs, tuple(records), tuple(plans))


def fly_segment(aircraft: AircraftParams, x: NDArray[np.float64], u: NDArray[np.float64],
                plan: Plan, i0: int, n: int, integrate_last: bool, gains: TrackingGains,
                step_s: float, *, wind_mps: NDArray[np.float64] | None = None,
                known_wind_mps: NDArray[np.float64] | None = None):
    """Fly ``n`` output steps of ``plan`` from grid index ``i0`` with the tracking law.

    In wind the tracking law compares the plan (ground-relative) with the aircraft's ground
    velocity (its air velocity plus the true wind, as satellite navigation measures it) and
    inverts flatness on ``v_ground - known_wind_mps``; the aircraft is integrated in the true
    wind, held over each output step.

    Parameters
    ----------
    aircraft : AircraftParams
        The flown aircraft.
    x : ndarray, shape (6,)
        State at the first step.
    u : ndarray, shape (3,)
        Inputs applied before it (kept component-wise where the law gives a non-finite value).
    plan : Plan
        The plan tracked; past its end, its last sample.
    i0 : int
        Plan grid index of the first step.
    n : int
        Number of output steps.
    integrate_last : bool
        Integrate after the last step too (False at the end of the run).
    gains : TrackingGains
        Tracking-law gains and RK4 sub-steps.
    step_s : float
        Output step, s.
    wind_mps : ndarray, shape (3,) or (n, 3), optional
        The true wind at the aircraft, m/s: steady, or one value per output step held over it
        (steady plus turbulence). Default calm.
    known_wind_mps : ndarray, shape (3,), optional
        The wind the tracking law assumes in its flatness inversion (the known steady wind),
        m/s. Default calm.

    Returns
    -------
    states : ndarray, shape (n, 6)
        The state at each step.
    inputs : ndarray, shape (n, 3)
        The inputs applied from each step.
    x, u : ndarray
        State after the segment and the last inputs.
    """
    known = None if known_wind_mps is None else np.asarray(known_wind_mps, dtype=float)
    if known is not None and (known.shape != (3,) or not np.all(np.isfinite(known))):
        raise ValueError(f"known_wind_mps: expected None or 3 finite numbers, "
                         f"got {known_wind_mps!r}")
    winds = wind_array("wind_mps", wind_mps, int(n))
    winds = np.zeros((0, 3)) if winds is None else _f64(winds)
    kernels.load("tracking")
    smp = plan.samples
    x = np.array(x, dtype=float)
    u = np.array(u, dtype=float)
    states = np.empty((int(n), 6))
    inputs = np.empty((int(n), 3))
    kernels.need("_segment_kernel")(
        x, u, _f64(smp.position_m), _f64(smp.velocity_mps), _f64(smp.acceleration_mps2),
        int(i0), int(n), bool(integrate_last), float(step_s), int(gains.substeps),
        float(gains.position_per_s2), float(gains.velocity_per_s),
        _f64(aircraft.limits.input_low), _f64(aircraft.limits.input_high),
        kernels.cost_params(aircraft, None, wind_mps=known),
        kernels.protect_params(aircraft, gains.envelope, 0.0), winds, states, inputs)
    return states, inputs, x, u


_f64 = kernels.carray

def _replan(planner: Planner, x, t: float, scenario: Scenario, field_: ObstacleField, u,
            plan: Plan | None, reason: str, records: list[ReplanRecord]) -> Plan:
    """One replan; on an unexpected planner error keep flying the current plan."""
    start = time.perf_counter()
    try:
        new = planner.plan(x, t, scenario.reference, field_, inputs=u, previous=plan,
                           allow_inside=True)
    except Exception as exc:  # the loop must not stop: degrade to the plan being flown
        if plan is None:
            raise
        records.append(ReplanRecord(t, (time.perf_counter() - start) * 1e3,
                                    f"error: {exc}", plan.cost, plan.seed, 0, reason))
        return plan
    records.append(ReplanRecord(t, (time.perf_counter() - start) * 1e3, new.status, new.cost,
                                new.seed, new.iterations, reason))
    return new
