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
before its ``appears_s``. Between replans the aircraft checks its plan against the latest
prediction of every moving target (:mod:`splinecas.world.prediction`) and replans at once when
the plan no longer keeps clear of it (a ``"conflict"`` replan), and at every check while the
plan flown was made entering a zone (no plan was found clear: its escape is not flown on
after the conflict has passed); a periodic replan is skipped
while nothing is near the plan (``PredictionSettings.quiet_gap_m``, never in turbulence). An
aircraft whose picture cannot change between replans (no reports, calm air, no rules, only
obstacles known exactly on straight lines) checks its plan against gaps computed once per
plan, with the same answers. The loop never raises once
started: a planner failure keeps the current plan and is recorded in the replan's status.

In turbulence the aircraft can be tens of metres from its plan (moderate turbulence: up to
100-150 m along the track when a sustained downdraft takes the excess thrust). A replan then
starts at the aircraft's own position with the plan's velocity and acceleration, which are
smooth (see :attr:`TrackingGains.replan_from_plan_m`): the avoidance is planned from where the
aircraft is, and the tracking law does not fight its way back to a plan the gusts have left.
Between replans the conflict check measures the plan moved to where the aircraft is. The wind
the planner is told is the aircraft's estimate of the horizontal wind (:class:`WindEstimate`);
turbulence also adds a least margin for the aircraft's own error to every prediction
(:class:`~splinecas.world.prediction.PredictionSettings`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import kernels
from ._checks import is_integer, real_number, real_vector
from .aircraft import AircraftParams, wind_array
from .candidates import EnvelopeProtection
from .flatness import flat_state
from .obstacles import ObstacleField, SampledPath, SphereObstacle
from .planner import Plan, Planner, PlannerConfig, PlanStatus, SideRequest
from .reference import DelayedReference, Reference, slipped_delay_s
from .rules.classify import ConflictClassifier, Role, RuleDecision, RulesConfig, giving_way_side
from .rules.shaping import plan_time_to_loss_s, seed_sides
from .world.motion import IntruderMotion, Motion
from .world.prediction import PredictionSettings, predict_exact, predict_intent, predict_track
from .world.surveillance import ReportLog, Surveillance
from .world.tracking import Tracker
from .world.traffic import TrafficAircraft, pair_radius_m
from .world.wind import WindField

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["DEFAULT_SCHEDULE_SLIP_M", "ReplanRecord", "Reported", "RulesLog",
           "SimulationResult", "TrackingGains", "TrafficResult", "WindEstimate", "fly_segment",
           "planner_config_for", "schedule_slip_m", "simulate"]


@dataclass(frozen=True)
class ReplanRecord:
    """One replan of the closed loop.

    Parameters
    ----------
    t_s : float
        Simulation time of the replan, s.
    solve_ms : float
        Wall time of the whole replan (candidates and optimisation), ms.
    status : PlanStatus or str
        The status of the plan flown after this replan (see :class:`splinecas.planner.Plan`);
        after a planner error, the status of the plan kept.
    cost : float
        Cost of the plan flown.
    seed : str
        Name of the candidate that seeded the solver.
    iterations : int
        Solver iterations.
    reason : str
        ``"initial"``, ``"periodic"``, ``"pop-up"`` (an obstacle or track became known) or
        ``"conflict"`` (the plan flown no longer kept clear of the latest prediction).
    error : str or None, optional
        The planner's error when it raised (the plan being flown was kept), else None.
    """

    t_s: float
    solve_ms: float
    status: PlanStatus | str
    cost: float
    seed: str
    iterations: int
    reason: str
    error: str | None = None


class _FlownTrack:
    """Accessors shared by the ownship's and the traffic's results (``state``, ``inputs``)."""

    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    wind_mps: NDArray[np.float64]

    @property
    def position_m(self) -> NDArray[np.float64]:
        """Ground positions, m, shape (N, 3)."""
        return self.state[:, :3]

    @property
    def flight_path_rad(self) -> NDArray[np.float64]:
        """Air-relative flight-path angle, rad."""
        return self.state[:, 3]

    @property
    def heading_rad(self) -> NDArray[np.float64]:
        """Air-relative heading from +x towards +y, rad."""
        return self.state[:, 4]

    @property
    def speed_mps(self) -> NDArray[np.float64]:
        """Airspeed, m/s."""
        return self.state[:, 5]

    @property
    def air_velocity_mps(self) -> NDArray[np.float64]:
        """Velocity relative to the air, m/s, shape (N, 3)."""
        return _air_velocities(self.state)

    @property
    def velocity_mps(self) -> NDArray[np.float64]:
        """Earth-axis (ground) velocity: air velocity plus the wind, m/s, shape (N, 3)."""
        return self.air_velocity_mps + self.wind_mps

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


@dataclass(frozen=True, eq=False)
class RulesLog:
    """What the rules of the air did in one aircraft's closed loop (``rules.right_of_way``).

    Parameters
    ----------
    first : dict of str to (float, RuleDecision)
        Per other aircraft with a detected conflict: the time of first detection, s, and the
        decision then (:meth:`splinecas.rules.ConflictClassifier.first_decision`).
    last_resort_s : dict of str to float
        Per other aircraft it had the right of way over: when its last resort began, s (it
        was avoided from then on).
    left_out : dict of str to int
        Per other aircraft: the replans at which it was left out of the cost (stand-on).
    """

    first: dict[str, tuple[float, RuleDecision]] = field(default_factory=dict)
    last_resort_s: dict[str, float] = field(default_factory=dict)
    left_out: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Reported:
    """What one aircraft was told of the world.

    Parameters
    ----------
    reports : dict of str to dict
        Per reported target id (moving obstacles and other aircraft): the surveillance reports
        that arrived, as arrays ``arrival_s`` (R,), ``measured_s`` (R,), ``position_m``
        (R, 3), ``velocity_mps`` (R, 3). Empty without a ``surveillance`` section.
    told : tuple of ObstacleField
        At each replan (same order as the replans), the obstacles handed to the planner: the
        static obstacles known then, and for each moving obstacle or aircraft its prediction
        from its track (or, without surveillance, from its true current state): straight or
        turning, with its uncertainty margin (:mod:`splinecas.world.prediction`);
        ``centers_at(t)`` is the predicted position at time ``t``.
    """

    reports: dict[str, dict[str, NDArray[np.float64]]] = field(default_factory=dict)
    told: tuple[ObstacleField, ...] = ()


@dataclass(frozen=True, eq=False)
class TrafficResult(_FlownTrack):
    """One traffic aircraft's run (the same arrays as :class:`SimulationResult`).

    Parameters
    ----------
    traffic : TrafficAircraft
        Its definition (aircraft, start, reference, radius).
    t_s : ndarray, shape (N,)
        Output times, s (the ownship's).
    state : ndarray, shape (N, 6)
        ``[x, y, z, gamma, chi, V]`` (ground position; air-relative angles and speed).
    inputs : ndarray, shape (N, 3)
        ``[phi, T, n]`` applied from each step.
    wind_mps : ndarray, shape (N, 3)
        The wind at the aircraft on each step, m/s.
    replans : tuple of ReplanRecord
        Its replans.
    reported : Reported
        What it was told.
    plans : tuple
        Its plans (empty unless kept).
    rules : RulesLog or None
        What the rules of the air did (None with ``rules.right_of_way`` off).
    schedule_delay_s : ndarray, shape (N,), optional
        How late its schedule ran on each step, s (``docs/schedule.md``); None: never late.
    """

    traffic: TrafficAircraft
    t_s: NDArray[np.float64]
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    wind_mps: NDArray[np.float64]
    replans: tuple[ReplanRecord, ...] = ()
    reported: Reported = field(default_factory=Reported)
    plans: tuple[Any, ...] = ()
    rules: RulesLog | None = None
    schedule_delay_s: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.schedule_delay_s is None:
            object.__setattr__(self, "schedule_delay_s", np.zeros(np.shape(self.t_s)[0]))

    @property
    def id(self) -> str:
        """The aircraft's id."""
        return self.traffic.id


@dataclass(frozen=True, eq=False)
class SimulationResult(_FlownTrack):
    """Everything a metric or a figure needs from one closed-loop run.

    Parameters
    ----------
    scenario : Scenario
        The scenario that was flown.
    t_s : ndarray, shape (N,)
        Output times, s.
    state : ndarray, shape (N, 6)
        ``[x, y, z, gamma, chi, V]`` at ``t_s`` (m, rad, m/s): ground position, air-relative
        flight-path angle, heading and airspeed.
    inputs : ndarray, shape (N, 3)
        ``[phi, T, n]`` applied on ``[t_k, t_k+1)`` (zero-order hold), rad, N, -.
    replans : tuple of ReplanRecord
        The replans, in time order.
    plans : tuple
        The plans flown (``splinecas.planner.Plan``), for drawing; may be empty.
    obstacle_ids : tuple of str, optional
        The scenario's obstacles then its traffic aircraft (K entries).
    obstacle_radii_m : ndarray, shape (K,), optional
        Their zone radii, m.
    obstacle_appears_s : ndarray, shape (K,), optional
        When each exists from, s (traffic: 0).
    obstacle_positions_m : ndarray, shape (K, N, 3), optional
        The TRUE position of each at every output time, m. Every separation is measured
        against these. Default (a result built by hand): the scenario's obstacles on their
        straight lines.
    wind_mps : ndarray, shape (N, 3), optional
        The wind at the ownship on each step ``[t_k, t_k+1)`` (steady plus gusts), m/s;
        zeros in calm air.
    reported : Reported, optional
        What the ownship was told (surveillance reports, and what each replan was given).
    traffic : tuple of TrafficResult, optional
        The traffic aircraft's runs, in scenario order.
    rules : RulesLog or None, optional
        What the rules of the air did in the ownship's loop (None with them off).
    schedule_delay_s : ndarray, shape (N,), optional
        How late the ownship's schedule ran on each step ``[t_k, t_k+1)``, s: the delay of the
        reference handed to the planner (``docs/schedule.md``); zeros when it never slipped.
    quiet_skips : int, optional
        Periodic replans of the ownship skipped because nothing was near its plan
        (:attr:`~splinecas.world.prediction.PredictionSettings.quiet_gap_m`).
    """

    scenario: Scenario
    t_s: NDArray[np.float64]
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    replans: tuple[ReplanRecord, ...] = ()
    plans: tuple[Any, ...] = ()
    obstacle_ids: tuple[str, ...] | None = None
    obstacle_radii_m: NDArray[np.float64] | None = None
    obstacle_appears_s: NDArray[np.float64] | None = None
    obstacle_positions_m: NDArray[np.float64] | None = None
    wind_mps: NDArray[np.float64] | None = None
    reported: Reported = field(default_factory=Reported)
    traffic: tuple[TrafficResult, ...] = ()
    rules: RulesLog | None = None
    schedule_delay_s: NDArray[np.float64] | None = None
    quiet_skips: int = 0

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float).reshape(-1)
        if self.schedule_delay_s is None:
            object.__setattr__(self, "schedule_delay_s", np.zeros(t.size))
        obs = tuple(self.scenario.obstacles)
        if self.obstacle_ids is None:
            object.__setattr__(self, "obstacle_ids", tuple(o.id for o in obs))
        if self.obstacle_radii_m is None:
            object.__setattr__(self, "obstacle_radii_m",
                               np.array([o.radius_m for o in obs], dtype=float))
        if self.obstacle_appears_s is None:
            object.__setattr__(self, "obstacle_appears_s",
                               np.array([o.appears_s for o in obs], dtype=float))
        if self.obstacle_positions_m is None:
            positions = (np.stack([o.center_at(t) for o in obs]) if obs
                         else np.empty((0, t.size, 3)))
            object.__setattr__(self, "obstacle_positions_m", positions)
        if self.wind_mps is None:
            object.__setattr__(self, "wind_mps", np.zeros((t.size, 3)))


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
    wind_estimate_s : float
        Time constant of the wind estimate, s: a first-order low-pass of the measured wind
        (ground velocity from satellite navigation minus air velocity), started at the known
        steady wind. The planner is told this estimate as its steady wind at every replan, so
        an unknown steady wind no longer biases each plan's start, while gusts (Dryden
        correlation times ``L / V`` of 9-18 s at 1000 m) are mostly averaged out. In calm air
        or a known steady wind the estimate is that wind exactly.
    replan_from_plan_m : float
        In turbulence, a replan starts at the aircraft's own position with the velocity and
        acceleration of the plan being flown at the replan's time, when the aircraft is within
        this distance of it, m; farther off, from the aircraft's own state. Starting from the
        instantaneous gusty state would hand the planner a gust's velocity and the tracking
        law's gust-rejecting acceleration as initial conditions, from which the plans swing
        (and often end at the iteration limit). Starting from the plan's own position (as
        before) planned the avoidance from where the aircraft was not, and left the tracking
        law flying the aircraft back by up to 150 m, against the gusts, at the input limits.
        Not used in calm air or steady wind (there the aircraft is on the plan anyway).
    speed_window_mps : float
        In turbulence, the envelope protection also keeps the airspeed within this of the
        plan's, m/s (``inf``: off): speed before height. The Aerosonde's excess thrust climbs
        it at about 2 m/s and idle glides it at 3 m/s, while Dryden vertical gusts of 2-3 m/s
        rms last 10-20 s; holding height through them traded all the airspeed (down to the
        stall protection) and then lagged hundreds of metres. Here height gives first, as a
        total-energy autopilot does.
    """

    position_per_s2: float = 0.16
    velocity_per_s: float = 0.72
    substeps: int = 1
    envelope: EnvelopeProtection = field(default_factory=lambda: EnvelopeProtection(
        inset_fraction=0.02, time_constant_s=2.0, heading_change_rad=math.inf))
    wind_estimate_s: float = 20.0
    replan_from_plan_m: float = 150.0
    speed_window_mps: float = 3.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wind_estimate_s) and self.wind_estimate_s > 0):
            raise ValueError(f"wind_estimate_s: expected a positive time constant in s, "
                             f"got {self.wind_estimate_s!r}")
        for name in ("replan_from_plan_m", "speed_window_mps"):
            value = getattr(self, name)
            if not value > 0:   # inf allowed (no limit); NaN refused
                raise ValueError(f"{name}: expected a positive number or inf, got {value!r}")


def planner_config_for(scenario: Scenario, **overrides: Any) -> PlannerConfig:
    """The :class:`PlannerConfig` a scenario's ``planner`` section asks for.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its ``planner`` section: horizon, step, basis, degree, control points).

    Other Parameters
    ----------------
    **overrides
        Further :class:`PlannerConfig` fields, overriding the scenario's.

    Returns
    -------
    PlannerConfig
    """
    ps = scenario.planner
    values: dict[str, Any] = {"horizon_s": ps.horizon_s, "step_s": ps.step_s, "basis": ps.basis,
                              "degree": ps.degree, "control_points": ps.control_points}
    values.update(overrides)
    return PlannerConfig(**values)


DEFAULT_SCHEDULE_SLIP_M = 30.0
"""The schedule slip measured and recommended where one is wanted (``docs/schedule.md``), m."""


def schedule_slip_m(scenario: Scenario) -> float:
    """How far behind its schedule an aircraft of ``scenario`` may be left to make up, m.

    The scenario's ``planner.schedule_slip_m`` when given (``inf`` for ``false``: a timed
    schedule that never slips); by default ``inf``, the timed schedule (``docs/schedule.md``
    gives the measurements behind that choice).

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    float
        The slip threshold, m (``inf``: never slips).
    """
    given = scenario.planner.schedule_slip_m
    return math.inf if given is None or given is False else float(given)


_TINY = 1e-9


def _gap_rows(told: ObstacleField, times: NDArray[np.float64], path: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """Per obstacle of ``told`` (K rows), at each point of ``path`` (N, 3) at ``times`` (N,),
    the distance outside its zone and margin, m, shape (K, N) (negative: inside)."""
    return told._surface_distance(path, times) - told.margins_at(times)


def _air_velocities(states: NDArray[np.float64]) -> NDArray[np.float64]:
    """The air velocities of states ``[x, y, z, gamma, chi, V]`` (N, 6), m/s, shape (N, 3)."""
    g, c, v = states[:, 3], states[:, 4], states[:, 5]
    return np.column_stack([v * np.cos(g) * np.cos(c), v * np.cos(g) * np.sin(c),
                            v * np.sin(g)])


def _air_velocity(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The air velocity of a state ``[x, y, z, gamma, chi, V]``, m/s, shape (3,)."""
    cg = math.cos(x[3])
    return np.array([x[5] * cg * math.cos(x[4]), x[5] * cg * math.sin(x[4]),
                     x[5] * math.sin(x[3])])


class WindEstimate:
    """The wind an aircraft estimates from its own measurements.

    The measured wind is the ground velocity (satellite navigation) minus the air velocity
    (air data and heading); the estimate of its horizontal part is a first-order low-pass,
    which keeps a steady wind, unknown or not, and averages the gusts out. The vertical part
    stays at its initial value (the known steady wind's): Dryden vertical gusts at 1000 m are
    correlated over ``L_w / V`` = 9 s, so a 20 s low-pass still reads a passing downdraft as a
    steady sink of 2-4 m/s, and a planner told it needs the thrust of a 4-8 deg climb in the
    air to hold its height: beyond the Aerosonde's, so every seed of a replan breaks the
    thrust limit (seen in a ``wind8-moderate`` encounter: told a wind of (-2.2, 5.3, -4.0)
    m/s, all 56 seeds of a replan broke it, and a chain of replans at the iteration limit took
    the aircraft 1.4 km off its track).

    Parameters
    ----------
    initial_mps : array_like, shape (3,)
        The estimate before any measurement (the known steady wind, or zeros), m/s; its
        vertical part is kept.

    Attributes
    ----------
    mps : ndarray, shape (3,)
        The current estimate, m/s.
    """

    def __init__(self, initial_mps: Any) -> None:
        self.mps = np.array(initial_mps, dtype=float).reshape(3)

    def update(self, measured_mps: NDArray[np.float64], step_s: float,
               time_constant_s: float) -> NDArray[np.float64]:
        """Take one measurement per output step.

        Parameters
        ----------
        measured_mps : ndarray, shape (n, 3)
            The measured wind on each step, m/s.
        step_s : float
            The step, s.
        time_constant_s : float
            The filter's time constant, s.

        Returns
        -------
        ndarray, shape (3,)
            The estimate after the last measurement, m/s.
        """
        a = -math.expm1(-step_s / time_constant_s)
        w = self.mps
        for m in np.asarray(measured_mps, dtype=float).reshape(-1, 3):
            w = self.step(w, m, a)
        self.mps = w
        return w

    @staticmethod
    def step(estimate_mps: NDArray[np.float64], measured_mps: NDArray[np.float64],
             gain: float) -> NDArray[np.float64]:
        """One step of the filter, for one aircraft or a batch.

        Parameters
        ----------
        estimate_mps, measured_mps : ndarray, shape (..., 3)
            The estimates and the measured winds, m/s.
        gain : float
            ``1 - exp(-step / time constant)``.

        Returns
        -------
        ndarray, shape (..., 3)
            The new estimates: the horizontal part low-passed, the vertical part kept.
        """
        new = np.array(estimate_mps, dtype=float)
        # a measurement equal to the estimate (calm, or the known steady wind) adds exactly
        # zero: those runs are bit for bit what they were
        new[..., :2] += gain * (measured_mps[..., :2] - new[..., :2])
        return new


class _Target:
    """Something an aircraft must keep clear of, as the world knows it (the truth)."""

    def __init__(self, ident: str, radius_m: float, appears_s: float, moving: bool,
                 state_at: Callable[[float], tuple[NDArray[np.float64], NDArray[np.float64]]],
                 flyer: int | None = None, obstacle: SphereObstacle | None = None) -> None:
        self.id = ident
        self.radius_m = radius_m
        self.appears_s = appears_s
        self.moving = moving
        self.state_at = state_at
        self.flyer = flyer              # index of the aircraft it is, None for obstacles
        self.obstacle = obstacle        # the scenario's obstacle when its motion is straight


class _RulesState:
    """One aircraft's rules of the air: a classifier over the other aircraft, the conflicts
    under way, and the stand-on aircraft's last resorts (``docs/rules.md``)."""

    def __init__(self, lookahead_s: float, resort_within_s: float,
                 config: RulesConfig | None = None) -> None:
        self.classifier = ConflictClassifier(config, lookahead_s)
        self.lookahead_s = lookahead_s
        self.resort_within_s = resort_within_s  # the plan check: last_resort_s + replan_s
        self.active: set[str] = set()            # conflicts under way (until not closing)
        self.resorting: dict[str, int] = {}      # last resorts under way: the side held
        self.last_resort_s: dict[str, float] = {}
        self.left_out: dict[str, int] = {}
        self.standing_on: set[str] = set()       # left out of the plan being flown
        self.course: dict[str, NDArray[np.float64]] = {}  # the other's velocity at detection
        self.own_id = ""                          # this aircraft's id to the others
        self.peers: dict[str, _Flyer] = {}        # the other equipped aircraft, by id
        # conflicts with an equipped aircraft whose broadcast plan no longer meets the route:
        # the broadcast (its time, s) first seen clearing it, and the conflicts released
        self.clear_since: dict[str, float] = {}
        self.released: set[str] = set()
        # the role in each conflict under way, as last decided (what is broadcast)
        self.roles: dict[str, Role] = {}
        # when each conflict under way was detected, s: a stand-on aircraft waits for the
        # other's first broadcast after it before a last resort judged on its plan
        self.since: dict[str, float] = {}

    def course_of(self, ident: str, t: float) -> NDArray[np.float64] | None:
        """The other's course in a conflict under way, m/s: an equipped aircraft's reference
        velocity now (its flight plan, as broadcast at its last replan before this step, as
        the ownship's course is its own reference: on a circuit it changes at each corner),
        else its velocity at detection (None if none)."""
        peer = self.peers.get(ident)
        if peer is not None:
            heard = peer.heard(t)
            ref = peer.route if heard is None else heard.reference
            return np.asarray(ref.sample(np.array([t]))[1][0], dtype=float)
        return self.course.get(ident)

    def giving_way_to_me(self, ident: str, t: float) -> Plan | None:
        """The plan of equipped aircraft ``ident`` when its own rules have it giving way to
        this aircraft in a conflict under way (its broadcast intent, as broadcast at its last
        replan before this step), else None."""
        peer = self.peers.get(ident)
        heard = None if peer is None else peer.heard(t)
        if heard is None or heard.plan is None or self.own_id not in heard.giving_way:
            return None
        return heard.plan

    def avoiding_me(self, ident: str, t: float) -> bool:
        """Whether equipped aircraft ``ident``'s last broadcast has it giving way to this
        aircraft or in a last resort against it."""
        peer = self.peers.get(ident)
        heard = None if peer is None else peer.heard(t)
        return heard is not None and (self.own_id in heard.giving_way
                                      or self.own_id in heard.resorting)

    def giving_way(self) -> frozenset[str]:
        """The ids this aircraft gives way to in the conflicts under way (what it tells): the
        role of the conflict under way, not of the first conflict with that aircraft (on
        circuits the same pair meets again, with the roles the other way round)."""
        return frozenset(ident for ident in self.active
                         if self.roles.get(ident) is Role.GIVE_WAY)

    def unheard_since_detection(self, ident: str, t: float) -> bool:
        """Whether equipped aircraft ``ident`` has not broadcast since the conflict with it
        was detected (nothing heard, or its last broadcast predates the detection): it has
        not yet told whether it gives way. False for an aircraft without intent."""
        peer = self.peers.get(ident)
        if peer is None:
            return False
        heard = peer.heard(t)
        return heard is None or heard.t_s < self.since.get(ident, -math.inf)

    def end(self, ident: str, released: bool = False) -> None:
        """End the conflict with ``ident``: the pair stopped closing, or (``released``) the
        other's plan stopped meeting the route before the pass (:func:`_conflict_gone`)."""
        self.active.discard(ident)
        self.since.pop(ident, None)
        self.resorting.pop(ident, None)
        self.course.pop(ident, None)
        if released:
            self.released.add(ident)
        else:
            self.clear_since.pop(ident, None)
            self.released.discard(ident)

    def log(self) -> RulesLog:
        first = {}
        for ident in self.classifier.intruder_ids:
            got = self.classifier.first_decision(ident)
            if got is not None:
                first[ident] = got
        return RulesLog(first, dict(self.last_resort_s), dict(self.left_out))


class _Sense(NamedTuple):
    """The side two equipped aircraft without the rules agreed to pass each other on
    (``docs/traffic.md``): ``side`` +1 / -1 in the relative frame (the sign of
    ``cross_z(v_rel, r)`` at the closest approach, the same number seen from either
    aircraft), the time it was first declared, s, and until when it holds, s."""

    side: int
    declared_s: float
    until_s: float


_SENSE_REACH_M = 250.0
"""A plan declares a sense for an equipped aircraft it passes within this of its zone and
margin, m (the quiet gap: beyond it a replan gives the same plan)."""
_SENSE_AFTER_S = 10.0
"""A sense holds until this long after the closest approach its plan predicted, s."""


@dataclass(frozen=True, eq=False)
class _Broadcast:
    """What an equipped aircraft tells the others at a replan (its intent): the plan it will
    fly, the reference it flies (its flight plan, maybe delayed), whom it gives way to and,
    without the rules, the sides it agreed with the others."""

    t_s: float
    plan: Plan
    reference: Reference
    giving_way: frozenset[str]
    senses: dict[str, _Sense] = field(default_factory=dict)  # by the other's id (rules off)
    resorting: frozenset[str] = frozenset()  # the last resorts under way, by the other's id

    @cached_property
    def path(self) -> SampledPath:
        """The plan's positions on its grid, shared by every prediction made from it."""
        return SampledPath(self.plan.t0_s, self.plan.grid.step_s,
                           self.plan.samples.position_m)


class _Flyer:
    """One equipped aircraft in the closed loop (the ownship or a traffic aircraft)."""

    def __init__(self, index: int, aircraft: AircraftParams, x0: NDArray[np.float64],
                 reference: Reference, planner: Planner, radius_m: float | None, n_out: int,
                 wind: WindField) -> None:
        self.index = index
        self.aircraft = aircraft
        self.route = reference         # the timed reference, as the scenario gives it
        self.reference = reference     # what the planner is told: the route, maybe delayed
        self.delay_s = 0.0             # how late the schedule runs, s (docs/schedule.md)
        self.delays = np.zeros(n_out + 1)
        self.planner = planner
        self.radius_m = radius_m
        self.x = np.array(x0, dtype=float)
        self.u = planner.steady_inputs(self.x)
        self.plan: Plan | None = None
        self.records: list[ReplanRecord] = []
        self.plans: list[Plan] = []
        self.told: list[ObstacleField] = []
        self.states = np.empty((n_out + 1, 6))
        self.inputs = np.empty((n_out + 1, 3))
        self.winds = np.zeros((n_out + 1, 3))
        self.wind = wind
        self.last_replan = 0
        self.next_periodic = 0          # the step of the next periodic replan
        self.plan_quiet = False         # nothing was near the plan flown when it was made
        self.quiet_skips = 0
        self.known: set[str] = set()
        self.streams: dict[str, Surveillance] = {}
        self.trackers: dict[str, Tracker] = {}
        self.logs: dict[str, ReportLog] = {}
        self.fly = _fly_segment  # (the loop's own arguments: fly_segment checks a caller's)
        self.wind_estimate = WindEstimate(wind.steady_mps)
        self.last_check = 0
        self.plan_errors = np.zeros(n_out + 1)  # distance from the plan flown on each step, m
        # ground velocity minus the plan's on each step, m/s (in turbulence only: own_drift_mps)
        self.velocity_errors = np.zeros((n_out + 1, 3))
        self.rules: _RulesState | None = None  # with rules.right_of_way
        self.broadcasts: tuple[_Broadcast | None, _Broadcast | None] = (None, None)
        self.senses: dict[str, _Sense] = {}  # by the other's id: agreed sides (rules off)

    def broadcast(self, t: float, plan: Plan) -> None:
        """Tell the others the plan made at ``t`` (the latest two broadcasts are kept)."""
        giving_way = frozenset() if self.rules is None else self.rules.giving_way()
        resorting = frozenset() if self.rules is None else frozenset(self.rules.resorting)
        self.broadcasts = (self.broadcasts[1], _Broadcast(t, plan, self.reference, giving_way,
                                                          dict(self.senses), resorting))

    def heard(self, t: float) -> _Broadcast | None:
        """What the others know of this aircraft at ``t``: its last broadcast before this
        output step (a replan at ``t`` itself is heard from the next step on), None before
        its first. Every aircraft replanning at ``t`` is told the same, whatever the order
        in which the loop replans them."""
        before, last = self.broadcasts
        if last is not None and last.t_s < t - _TINY:
            return last
        return before if before is not None and before.t_s < t - _TINY else None

    def slip(self, t: float, slip_m: float) -> None:
        """Delay the schedule so that at most ``slip_m`` is left to make up at ``t``."""
        delay = slipped_delay_s(self.route, self.delay_s, self.x[:3], t, slip_m)
        if delay != self.delay_s:
            self.delay_s = delay
            self.reference = (self.route if delay == 0.0
                              else DelayedReference(self.route, delay))

    def own_error_m(self, k: int, window_steps: int) -> float:
        """RMS distance from the plan flown over the last ``window_steps`` steps before k, m."""
        if k <= 0:
            return 0.0
        err = self.plan_errors[max(0, k - window_steps):k]
        return float(math.sqrt(np.mean(err * err)))

    def log_velocity_errors(self, k: int, states: NDArray[np.float64],
                            winds: NDArray[np.float64],
                            plan_velocity_mps: NDArray[np.float64]) -> None:
        """Keep the ground velocity minus the plan's on the steps from ``k`` (m/s).

        Parameters
        ----------
        k : int
            The first output step of the segment flown.
        states : ndarray, shape (n, 6)
            The aircraft's states on its steps.
        winds : ndarray, shape (n, 3)
            The true wind held over each step, m/s.
        plan_velocity_mps : ndarray, shape (n, 3)
            The plan's ground velocity on each step, m/s.
        """
        self.velocity_errors[k:k + states.shape[0]] = (_air_velocities(states) + winds
                                                       - plan_velocity_mps)

    def own_drift_mps(self, k: int, window_steps: int) -> float:
        """How fast the aircraft has been leaving the plans it flew: the norm of the mean
        ground velocity minus the plan's over the last ``window_steps`` steps before ``k``, m/s.

        The mean velocity error is the drift from the plans accumulated over the window
        divided by its length; it counts across replans (a replan starts at the aircraft's
        position, so the distance from the plan restarts there while the drift goes on). While
        the tracking law holds the plan it stays small (it pulls any offset back: 1-2 m/s
        over 10 s in moderate gusts, mostly along the track); it stays large while the
        aircraft cannot follow: thrust at a limit in a sustained vertical gust, the airspeed
        off the plan's (``docs/wind-drift.md``).
        """
        if k <= 0:
            return 0.0
        err = self.velocity_errors[max(0, k - window_steps):k]
        return float(np.linalg.norm(err.mean(axis=0)))

    def ground_air_velocity(self, k: int) -> NDArray[np.float64]:
        return _air_velocity(self.x) + self.wind.at(k, [self.x[4]])[0]


_PLANNERS: dict[tuple[AircraftParams, PlannerConfig], Planner] = {}
_MAX_PLANNERS = 8


def shared_planner(aircraft: AircraftParams, config: PlannerConfig) -> Planner:
    """The process's :class:`Planner` for this aircraft and configuration.

    A Planner holds only what its aircraft and configuration determine (its caches are
    memoised operators), so every aircraft of one type, and every run of a campaign in one
    process, shares one: building one (and its finer fallback) costs 0.2-0.7 s, as much as
    flying a whole encounter. At most ``_MAX_PLANNERS`` are kept (the oldest is dropped).
    """
    key = (aircraft, config)
    planner = _PLANNERS.get(key)
    if planner is None:
        planner = Planner(aircraft, config)
        if len(_PLANNERS) >= _MAX_PLANNERS:
            _PLANNERS.pop(next(iter(_PLANNERS)))
        _PLANNERS[key] = planner
    return planner


def _history_state_at(flyer: _Flyer, step_s: float, current_k: list[int]):
    """The true (position, ground velocity) of an aircraft at a past time, from its log."""
    def state_at(t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k_now = current_k[0]
        if t >= k_now * step_s - _TINY:
            return flyer.x[:3].copy(), flyer.ground_air_velocity(k_now)
        if t <= 0.0:
            v0 = _air_velocity(flyer.states[0]) + flyer.winds[0]
            return flyer.states[0, :3] + v0 * t, v0
        f = t / step_s
        i = min(math.floor(f), k_now - 1)
        w = f - i
        p0 = flyer.states[i, :3]
        p1 = flyer.states[i + 1, :3] if i + 1 < k_now else flyer.x[:3]
        v = _air_velocity(flyer.states[i]) + flyer.winds[i]
        return p0 + w * (p1 - p0), v
    return state_at


def _motion_state_at(motion: Motion, remember: int = 4):
    """``motion.state_at``, remembering its last ``remember`` answers (copies are returned).

    The loop asks for the same times more than once: each exact prediction also asks for the
    velocity ``exact_turn_window_s`` earlier, which the check a second before asked for. A
    manoeuvring motion's state costs about 80 us (its pieces evaluated as arrays of one)."""
    if not getattr(motion, "manoeuvres", ()):
        return motion.state_at  # (straight or recorded: cheap, or its own interpolation)
    answers: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    def state_at(t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = float(t)
        got = answers.get(t)
        if got is None:
            if len(answers) >= remember:
                del answers[next(iter(answers))]
            got = answers[t] = motion.state_at(t)
        return got[0].copy(), got[1].copy()
    return state_at


def simulate(scenario: Scenario, *, planner_config: PlannerConfig | None = None,
             gains: TrackingGains | None = None,
             progress: Callable[[float], None] | None = None,
             keep_plans: bool = True,
             prediction: PredictionSettings | None = None) -> SimulationResult:
    """Fly a scenario in closed loop with receding-horizon replanning.

    The world (``docs/world.md``): obstacles move as the scenario says (straight,
    ``manoeuvres`` or ``track_csv``); each equipped aircraft (the ownship and every
    ``traffic`` aircraft) is told of the moving obstacles and of the other aircraft through
    the ``surveillance`` section (a constant-velocity Kalman track per target), or exactly
    (true current position and velocity at each replan) without one; static obstacles are
    known exactly from ``appears_s``. Tracks become predicted obstacles (straight or turning,
    with uncertainty margins) as ``prediction`` says, and the aircraft replans when its plan
    no longer keeps clear of the latest prediction. The ``wind`` moves every aircraft; the
    planner is told the steady part. All aircraft are flown in lock-step on the output grid.

    Parameters
    ----------
    scenario : Scenario
        What to fly (``splinecas.load_scenario``).
    planner_config : PlannerConfig, optional
        Planner settings; default from the scenario's ``planner`` section (used by every
        equipped aircraft).
    gains : TrackingGains, optional
        Tracking-law gains.
    progress : callable, optional
        Called with the completed fraction (0..1) after each of the ownship's replans.
    keep_plans : bool
        Keep every plan flown in the result (for drawing).
    prediction : PredictionSettings, optional
        Tracker, predictions, margins and replan triggers (default
        :class:`~splinecas.world.prediction.PredictionSettings`; ``PRESETS["baseline"]`` is the
        constant-velocity filter with straight predictions, no margins and no triggers).

    Returns
    -------
    SimulationResult
    """
    from .scenario import Scenario

    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    if planner_config is not None and not isinstance(planner_config, PlannerConfig):
        raise ValueError(f"planner_config: expected a PlannerConfig or None (e.g. "
                         f"planner_config_for(scenario, ...)), got "
                         f"{type(planner_config).__name__}")
    if gains is not None and not isinstance(gains, TrackingGains):
        raise ValueError(f"gains: expected a TrackingGains or None, got {type(gains).__name__}")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress: expected a callable taking the completed fraction, or "
                         f"None, got {type(progress).__name__}")
    if not isinstance(keep_plans, (bool, np.bool_)):
        raise ValueError(f"keep_plans: expected True or False, got {keep_plans!r}")
    gains = gains or TrackingGains()
    if prediction is None:
        prediction = PredictionSettings()
    elif not isinstance(prediction, PredictionSettings):
        raise ValueError(f"prediction: expected PredictionSettings, got "
                         f"{type(prediction).__name__}")
    config = planner_config or planner_config_for(scenario)
    step = config.step_s
    n_out = round(scenario.duration_s / step)
    replan_every = max(1, round(scenario.planner.replan_s / step))
    check_every = (n_out + 1 if prediction.monitor_s is None
                   else max(1, round(prediction.monitor_s / step)))
    error_window = max(1, round(prediction.own_error_window_s / step))
    drift_window = max(1, round(prediction.own_drift_window_s / step))
    t_out = np.arange(n_out + 1) * step
    sur = scenario.surveillance
    wind_settings = scenario.wind
    steady = np.array(wind_settings.velocity_mps) if wind_settings else np.zeros(3)
    known_wind = steady if np.any(steady) else None
    windy = wind_settings is not None and (np.any(steady) or wind_settings.turbulence != "none")
    turbulent = wind_settings is not None and wind_settings.turbulence != "none"
    # no quiet skips in turbulence: there the replans from where the aircraft is keep it on
    # its route (world/prediction.py, module notes)
    quiet_every = (0 if prediction.quiet_gap_m is None or turbulent
                   else max(replan_every, round(prediction.quiet_max_age_s / step)))
    slip_m = schedule_slip_m(scenario)

    # --- the aircraft
    def wind_for(i: int, x0: NDArray[np.float64]) -> WindField:
        seed = wind_settings.seed if wind_settings else 0
        return WindField(wind_settings, float(x0[2]), float(x0[5]), step, n_out + 1,
                         np.random.default_rng([seed, i]))

    def planner_for(aircraft: AircraftParams) -> Planner:
        return shared_planner(aircraft, config)

    x_own = scenario.ownship.state()
    flyers = [_Flyer(0, scenario.aircraft, x_own, scenario.reference,
                     planner_for(scenario.aircraft), None, n_out, wind_for(0, x_own))]
    for i, tr in enumerate(scenario.traffic, start=1):
        x0 = tr.state()
        flyers.append(_Flyer(i, tr.aircraft, x0, tr.reference, planner_for(tr.aircraft),
                             tr.radius_m, n_out, wind_for(i, x0)))
    if scenario.right_of_way:
        names = ["ownship", *(tr.id for tr in scenario.traffic)]
        for f in flyers:
            f.rules = _RulesState(config.horizon_s, RulesConfig().last_resort_s
                                  + scenario.planner.replan_s)
        for f, name in zip(flyers, names, strict=True):  # intent: the others' plans
            f.rules.own_id = name
            f.rules.peers = {n: g for n, g in zip(names, flyers, strict=True) if g is not f}

    # --- the truth of the obstacles, and what is a target
    current_k = [0]
    motions = scenario.obstacle_motions()
    obstacle_targets = []
    for ob, motion in zip(scenario.obstacles, motions, strict=True):
        straight = isinstance(motion, IntruderMotion) and not motion.manoeuvres
        obstacle_targets.append(_Target(ob.id, ob.radius_m, ob.appears_s, motion.is_moving,
                                        _motion_state_at(motion), None,
                                        ob if straight else None))
    aircraft_targets = [_Target(tr.id, tr.radius_m, 0.0, True,
                                _history_state_at(flyers[i], step, current_k), i)
                        for i, tr in enumerate(scenario.traffic, start=1)]
    ownship_target = _Target("ownship", 0.0, 0.0, True,
                             _history_state_at(flyers[0], step, current_k), 0)
    all_aircraft = [ownship_target, *aircraft_targets]
    # Without the rules, equipped aircraft agree the sides they pass each other on
    flyer_ids = [tg.id for tg in all_aircraft]
    coordinate = (not scenario.right_of_way and prediction.predict_intent and len(flyers) > 1)
    peers_of = [[(flyer_ids[g.index], g) for g in flyers if g is not f] for f in flyers]

    def targets_of(f: _Flyer) -> list[tuple[_Target, float]]:
        out = [(tg, tg.radius_m) for tg in obstacle_targets]
        for tg in all_aircraft:
            if tg.flyer != f.index:
                other = flyers[tg.flyer]
                out.append((tg, pair_radius_m(f.radius_m, other.radius_m)))
        return out

    flyer_targets = [targets_of(f) for f in flyers]
    if sur is not None:
        for f, tgs in zip(flyers, flyer_targets, strict=True):
            for j, (tg, _) in enumerate(tgs):
                if tg.moving:
                    f.streams[tg.id] = Surveillance(
                        sur, np.random.default_rng([sur.seed, f.index, j]), tg.appears_s)
                    f.trackers[tg.id] = Tracker(sur, prediction.tracker)
                    f.logs[tg.id] = ReportLog()

    # Steps at which something becomes known without surveillance (appears_s), and at which
    # reports arrive with it.
    appear_steps = sorted({max(0, math.ceil((tg.appears_s - _TINY) / step))
                           for tg in obstacle_targets if sur is None or not tg.moving})
    has_reports = sur is not None and any(f.streams for f in flyers)

    def next_report_step(k: int) -> int:
        if not has_reports:
            return n_out + 1
        t_next = (math.floor((k * step + _TINY) / sur.update_s) + 1) * sur.update_s
        return max(k + 1, math.ceil((t_next - _TINY) / step))

    def known_ids(f: _Flyer, t: float) -> set[str]:
        """The ids an aircraft knows of at ``t`` (a new one triggers a pop-up replan)."""
        return {tg.id for tg, _ in flyer_targets[f.index]
                if (f.trackers[tg.id].alive(t) if tg.moving and sur is not None
                    else tg.appears_s <= t + _TINY)}

    def _intent(f: _Flyer, tg: _Target, heard: _Broadcast | None, t: float,
                position: NDArray[np.float64], margin: float, radius: float) -> SphereObstacle:
        """An equipped aircraft along its broadcast plan; before its first broadcast, along
        its flight plan (its reference from ``t`` over ``f``'s horizon)."""
        if heard is not None:
            path = heard.path
        else:
            grid = f.planner.grid
            path = SampledPath(t, grid.step_s, flyers[tg.flyer].route.sample(t + grid.t_s)[0])
        return predict_intent(path, t, position, margin, radius, tg.id, tg.appears_s,
                              prediction)

    # An equipped aircraft known exactly is predicted the same by every aircraft told of it
    # at one step (its broadcast, where it is now, the same margin and zone): built once.
    intent_cache: dict[tuple[int, int, float, float], SphereObstacle] = {}
    intent_cache_t = [math.nan]

    def told_field(f: _Flyer, t: float, k: int) -> ObstacleField:
        """What the aircraft's planner is told at ``t`` (module notes)."""
        told: list[SphereObstacle] = []
        own = prediction.own_margin_m(f.own_error_m(k, error_window), turbulent)
        if intent_cache_t[0] != t:
            intent_cache.clear()
            intent_cache_t[0] = t
        for tg, radius in flyer_targets[f.index]:
            intent = prediction.predict_intent and tg.flyer is not None
            heard = flyers[tg.flyer].heard(t) if intent else None
            if tg.moving and sur is not None:
                est = f.trackers[tg.id].estimate(t)
                if est is None:
                    continue
                told.append(predict_track(est, radius, tg.id, tg.appears_s, prediction, own))
                if intent:  # along its plan, from the track's estimate
                    told[-1] = _intent(f, tg, heard, t, np.asarray(told[-1].center_m),
                                       told[-1].margin_m, radius)
            elif intent:    # an equipped aircraft known exactly: along its plan
                key = (tg.flyer, id(heard), own, radius)
                got = intent_cache.get(key)
                if got is None:
                    got = intent_cache[key] = _intent(f, tg, heard, t, flyers[tg.flyer].x[:3],
                                                      own, radius)
                told.append(got)
            elif tg.appears_s > t + _TINY:
                continue
            elif tg.obstacle is not None:  # known exactly, straight: the scenario's own
                told.append(tg.obstacle if own <= 0.0 else
                            replace(tg.obstacle, margin_m=own, margin_cap_m=own))
            else:
                p, v = tg.state_at(t)
                window = prediction.exact_turn_window_s
                earlier = tg.state_at(t - window)[1] if t - window >= tg.appears_s else None
                told.append(predict_exact(np.asarray(p), np.asarray(v), earlier, t, radius,
                                          tg.id, tg.appears_s, prediction, own))
        rate = (prediction.own_margin_rate_mps(f.own_drift_mps(k, drift_window), turbulent)
                if turbulent else 0.0)  # calm and steady air: the margins as they were
        if rate > 0.0:
            told = [_with_own_drift(o, t, rate, prediction.own_drift_cap_m) for o in told]
        return ObstacleField.from_obstacles(told)

    def rest_of_plan(f: _Flyer, t: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The grid times, s, and positions, m, of the rest of the plan flown, as the plan
        checks judge it (in turbulence moved to where the aircraft is, not where its plan
        is: module notes); None past the plan's end."""
        plan = f.plan
        i0 = round((t - plan.t0_s) / step)
        if i0 > plan.grid.n_steps:
            return None
        path = plan.samples.position_m[i0:]
        if turbulent:
            path = path + (f.x[:3] - path[0])
        return plan.t0_s + plan.grid.t_s[i0:], path

    def in_conflict(f: _Flyer, t: float, told: ObstacleField) -> bool:
        """Whether the plan flown no longer keeps ``replan_margin_m`` outside the latest
        prediction ``told`` of a moving target (static ones are known exactly)."""
        moving = ~told.is_static
        if f.rules is not None and f.rules.standing_on:
            # a stand-on aircraft's plan leaves the other out on purpose; its last resort is
            # judged at each replan, within last_resort_s + replan_s
            moving &= ~np.isin(np.array(told.ids), sorted(f.rules.standing_on))
        if not moving.any():
            return False
        told = told.subset(moving)
        rest = rest_of_plan(f, t)
        if rest is None:  # (past the plan's end: nothing left to check)
            return False
        unsure = _unsure_by_bound(told, *rest, prediction.replan_margin_m)
        if not unsure.any():
            return False
        gaps = _gap_rows(told.subset(unsure), *rest)
        return float(gaps.min()) < prediction.replan_margin_m

    # Aircraft whose picture cannot change between replans: no reports, calm air, no rules,
    # every moving target a scenario obstacle known exactly on its straight line. Their plan
    # check reads the plan's gaps to what it was made from (computed once a plan) instead of
    # rebuilding the same prediction every monitor_s: the same answers, bit for bit.
    settled = [not f.streams and not turbulent and f.rules is None
               and all(tg.obstacle is not None or not tg.moving
                       for tg, _ in flyer_targets[f.index])
               for f in flyers]
    gap_cache: dict[int, tuple[Plan, ObstacleField, int, NDArray[np.float64]]] = {}
    # The per-obstacle gaps of the rest of the plan flown to what it was last checked against
    # (its replan's told field, by the quiet check after it): the settled check and the later
    # quiet checks read their rows instead of predicting the same field again.
    row_cache: dict[int, tuple[Plan, ObstacleField, int, NDArray[np.float64]]] = {}

    def plan_gap_rows(f: _Flyer, t: float, told: ObstacleField, rest: Any
                      ) -> NDArray[np.float64]:
        """Per obstacle of ``told`` (K rows), at each grid point of ``rest`` (the rest of the
        plan flown, :func:`rest_of_plan`'s, not None), the distance outside its zone and
        margin, m (:func:`_gap_rows`).

        Kept per aircraft for its plan and field: a later call on the same plan with a field
        that predicts the same (:meth:`ObstacleField.predicts_as`) takes the kept rows from its own
        grid point on. The gaps are pointwise in time, so they are the same numbers bit for
        bit. In turbulence the plan checked moves with the aircraft: never kept."""
        times, path = rest
        i0 = round((t - f.plan.t0_s) / step)
        kept = row_cache.get(f.index)
        if (kept is not None and kept[0] is f.plan and i0 >= kept[2]
                and kept[1].predicts_as(told)):
            return kept[3][:, i0 - kept[2]:]
        rows = _gap_rows(told, times, path)
        if not turbulent:
            row_cache[f.index] = (f.plan, told, i0, rows)
        return rows

    def settled_conflict(f: _Flyer, t: float, k: int) -> bool | None:
        """:func:`in_conflict` on what the plan flown was made from, when that is what the
        aircraft would be told now (else None: build the prediction)."""
        if not settled[f.index] or (
                prediction.own_margin_m(f.own_error_m(k, error_window)) > 0.0
                or prediction.own_margin_m(f.own_error_m(f.last_replan, error_window)) > 0.0):
            return None
        i0 = round((t - f.plan.t0_s) / step)
        told = f.told[-1]
        cached = gap_cache.get(f.index)
        # keyed on the field too: a replan that keeps the plan flown (a pop-up target, say)
        # leaves the same plan checked against a new field
        if cached is None or cached[0] is not f.plan or cached[1] is not told:
            moving = ~told.is_static
            rest = rest_of_plan(f, t) if moving.any() else None
            if rest is None:
                gaps = np.empty(0)
            else:  # (the moving rows of the field's: what the moving subset gives, bit for bit)
                gaps = plan_gap_rows(f, t, told, rest)[moving].min(axis=0)
            suffix = np.minimum.accumulate(gaps[::-1])[::-1]
            cached = gap_cache[f.index] = (f.plan, told, i0, suffix)
        j = i0 - cached[2]
        return bool(j < cached[3].size and cached[3][j] < prediction.replan_margin_m)

    def quiet(f: _Flyer, t: float, told: ObstacleField) -> bool:
        """Whether nothing told is near the plan flown: every obstacle and target, static or
        moving, at least ``quiet_gap_m`` outside its zone and margin over the rest of the plan,
        and no conflict under the rules under way (module notes)."""
        if f.rules is not None and (f.rules.active or f.rules.resorting):
            return False
        rest = rest_of_plan(f, t) if len(told) else None
        gap = math.inf if rest is None else float(plan_gap_rows(f, t, told, rest).min())
        return gap >= prediction.quiet_gap_m

    k = 0
    while k <= n_out:
        t = float(t_out[k])
        current_k[0] = k
        for f in flyers:
            for ident, stream in f.streams.items():
                tg = next(tg for tg, _ in flyer_targets[f.index] if tg.id == ident)
                for rep in stream.reports(t, tg.state_at, ownship_target.state_at
                                          if f.index == 0 else all_aircraft[f.index].state_at):
                    f.trackers[ident].update(rep)
                    f.logs[ident].add(rep)
        for f in flyers:
            known = known_ids(f, t)
            reason, told = None, None
            if f.plan is None:
                reason = "initial"
            elif known - f.known:
                reason = "pop-up"
            elif k >= f.next_periodic:
                reason = "periodic"
                if (f.plan_quiet and k - f.last_replan < quiet_every
                        and f.plan_errors[k - 1] <= prediction.quiet_off_plan_m):
                    f.last_check = k
                    told = told_field(f, t, k)
                    if quiet(f, t, told):
                        reason = None  # a replan would give the plan flown (module notes)
                        f.next_periodic = k + replan_every
                        f.quiet_skips += 1
            elif k - max(f.last_check, f.last_replan) >= check_every:
                f.last_check = k
                # a plan flown that was made entering a zone is replanned at every check,
                # whatever the prediction now says: flown until the next periodic replan, a
                # manoeuvre held for the whole horizon took the aircraft 700 m off its route
                # after an unavoidable conflict had passed (not one unsafe by its limits
                # alone: in a strong wind those replans chattered, and one more encounter of
                # 2,000 lost separation)
                conflict = f.plan.min_margin_m < 0.0 or settled_conflict(f, t, k)
                if conflict is False:
                    # the gaps' suffix minimum only grows along the plan: no later check of
                    # this plan can fire, so fly on to the next periodic replan
                    f.last_check = max(k, f.next_periodic - check_every)
                elif conflict is None:
                    told = told_field(f, t, k)
                    conflict = in_conflict(f, t, told)
                if conflict:
                    reason = "conflict"    # replanned on the prediction just checked
            f.known = known
            if reason is None:
                continue
            if told is None:
                told = told_field(f, t, k)
            if math.isfinite(slip_m):
                f.slip(t, slip_m)
            x_start, u_start, wind_told = f.x, f.u, known_wind
            if windy:
                wind_told = f.wind_estimate.mps.copy()
            if turbulent and f.plan is not None:
                x_start, u_start = _start_on_plan(f, t, step, wind_told,
                                                  gains.replan_from_plan_m)
            sides = (_agreed_sides(f, t, flyer_ids[f.index], peers_of[f.index], told)
                     if coordinate else None)
            f.plan = _replan(f, t, told, reason, wind_told, x_start, u_start, sides)
            if coordinate:
                _declare_senses(f, t, told, f.plan, peers_of[f.index])
            f.broadcast(t, f.plan)
            f.told.append(told)
            if keep_plans:
                f.plans.append(f.plan)
            f.last_replan = k
            f.last_check = k  # (a skip to the next periodic time was for the plan and field before)
            f.next_periodic = k + replan_every
            f.plan_quiet = quiet_every > 0 and quiet(f, t, told)
            if f.index == 0 and progress is not None:
                progress(t / max(scenario.duration_s, 1e-9))
        # Fly every aircraft until the next replan, appearance, report or the end.
        k_end = min([f.next_periodic for f in flyers]
                    + [max(f.last_check, f.last_replan) + check_every for f in flyers]
                    + [n_out + 1, next_report_step(k)] + [p for p in appear_steps if p > k])
        for f in flyers:
            plan = f.plan
            i0 = round((t - plan.t0_s) / step)
            n = k_end - k
            if windy:
                idx = np.minimum(np.arange(i0, i0 + n), plan.grid.n_steps)
                vel = plan.samples.velocity_mps[idx]
                course = np.arctan2(vel[:, 1], vel[:, 0])
                w = f.wind.at(k, course)
                f.winds[k:k_end] = w
                seg_states, seg_inputs, f.x, f.u = f.fly(
                    f.aircraft, f.x, f.u, plan, i0, n, k_end <= n_out, gains, step,
                    wind_mps=w, known_wind_mps=plan.wind_mps,
                    speed_window_mps=gains.speed_window_mps if turbulent else math.inf)
            else:
                seg_states, seg_inputs, f.x, f.u = f.fly(f.aircraft, f.x, f.u, plan, i0, n,
                                                         k_end <= n_out, gains, step)
            f.states[k:k_end] = seg_states
            f.inputs[k:k_end] = seg_inputs
            f.delays[k:k_end] = f.delay_s
            rows = np.minimum(np.arange(i0, i0 + n), plan.grid.n_steps)
            f.plan_errors[k:k_end] = np.linalg.norm(seg_states[:, :3]
                                                    - plan.samples.position_m[rows], axis=1)
            if turbulent:
                f.log_velocity_errors(k, seg_states, f.winds[k:k_end],
                                      plan.samples.velocity_mps[rows])
            if windy:
                f.wind_estimate.update(f.winds[k:k_end], step, gains.wind_estimate_s)
        k = k_end
    if progress is not None:
        progress(1.0)

    def reported(f: _Flyer) -> Reported:
        return Reported({ident: log.arrays() for ident, log in f.logs.items()}, tuple(f.told))

    traffic = tuple(TrafficResult(tr, t_out, f.states, f.inputs, f.winds, tuple(f.records),
                                  reported(f), tuple(f.plans),
                                  rules=None if f.rules is None else f.rules.log(),
                                  schedule_delay_s=f.delays)
                    for tr, f in zip(scenario.traffic, flyers[1:], strict=True))
    truth = [motion.position_at(t_out) for motion in motions]
    truth += [f.states[:, :3].copy() for f in flyers[1:]]
    positions = np.stack(truth) if truth else np.empty((0, t_out.size, 3))
    own = flyers[0]
    ids = tuple(ob.id for ob in scenario.obstacles) + tuple(tr.id for tr in scenario.traffic)
    radii = np.array([ob.radius_m for ob in scenario.obstacles]
                     + [tr.radius_m for tr in scenario.traffic], dtype=float)
    appears = np.array([ob.appears_s for ob in scenario.obstacles]
                       + [0.0] * len(scenario.traffic), dtype=float)
    return SimulationResult(scenario, t_out, own.states, own.inputs, tuple(own.records),
                            tuple(own.plans), ids, radii, appears, positions, own.winds,
                            reported(own), traffic,
                            rules=None if own.rules is None else own.rules.log(),
                            schedule_delay_s=own.delays, quiet_skips=own.quiet_skips)


def _with_own_drift(obstacle: SphereObstacle, t: float, rate_mps: float, cap_m: float
                    ) -> SphereObstacle:
    """``obstacle`` told at ``t`` with its margin also growing at ``rate_mps`` from ``t``.

    The aircraft will drift from the plan made at ``t`` as it drifted from the last ones, so
    the margin for its own error grows with the time since ``t`` (added in quadrature to the
    track's own growth, as independent errors add), up to ``cap_m`` (m) above the margin at
    the epoch. A straight prediction made earlier (a scenario's intruder known exactly, whose
    epoch is the run's start) is first moved to ``t`` along its line, the same motion: else the
    growth would count from its epoch and the margin would be at its cap at once. A track's
    epoch is its estimate's time, at most a report interval before ``t``.

    Parameters
    ----------
    obstacle : SphereObstacle
        The prediction told.
    t : float
        The time it is told at, s.
    rate_mps : float
        The own margin's growth rate, m/s (positive).
    cap_m : float
        The most the growth adds, m.

    Returns
    -------
    SphereObstacle
    """
    o = obstacle
    if o.epoch_s < t and o.path is None and o.turn_rate_rps == 0.0 and o.margin_rate_mps == 0.0:
        centre = np.asarray(o.center_m) + np.asarray(o.velocity_mps) * (t - o.epoch_s)
        o = replace(o, center_m=tuple(centre), epoch_s=t)
    return replace(o, margin_rate_mps=math.hypot(o.margin_rate_mps, rate_mps),
                   margin_cap_m=max(o.margin_cap_m, o.margin_m + cap_m))


def fly_segment(aircraft: AircraftParams, x: NDArray[np.float64], u: NDArray[np.float64],
                plan: Plan, i0: int, n: int, integrate_last: bool, gains: TrackingGains,
                step_s: float, *, wind_mps: NDArray[np.float64] | None = None,
                known_wind_mps: NDArray[np.float64] | None = None,
                speed_window_mps: float = math.inf):
    """Fly ``n`` output steps of ``plan`` from grid index ``i0`` with the tracking law.

    In wind the tracking law compares the plan (ground-relative) with the aircraft's ground
    velocity (its air velocity plus the true wind, as satellite navigation measures it) and
    inverts flatness on the aircraft's true air velocity (``v_ground - wind``: the inputs are
    those that give the commanded acceleration to the aircraft as it really flies, gust or
    not); the aircraft is integrated in the true wind, held over each output step.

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
        The wind the plan was made with (the planner's steady wind), m/s: the plan's airspeed,
        on which ``speed_window_mps`` is centred, is its ground velocity minus it. Default
        calm.
    speed_window_mps : float, optional
        Narrows the envelope protection's airspeed window to the plan's airspeed plus or minus
        this, m/s (default ``inf``: the aircraft's limits only; the closed loop uses
        :attr:`TrackingGains.speed_window_mps` in turbulence).

    Returns
    -------
    states : ndarray, shape (n, 6)
        The state at each step.
    inputs : ndarray, shape (n, 3)
        The inputs applied from each step.
    x, u : ndarray
        State after the segment and the last inputs.
    """
    # (checked here, at the public boundary: the compiled loop indexes these arrays
    # unchecked, and a state of 5 numbers wrote past its end and corrupted the heap)
    x = real_vector("x", x, 6, "[x, y, z, gamma, chi, V]")
    u = real_vector("u", u, 3, "[phi, T, n]")
    if not isinstance(plan, Plan):
        raise ValueError(f"plan: expected a Plan, got {type(plan).__name__}")
    for name, value in (("i0", i0), ("n", n)):
        if not is_integer(value) or value < 0:
            raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
    step_s = real_number("step_s", step_s, positive=True)
    if known_wind_mps is not None:
        known_wind_mps = real_vector("known_wind_mps", known_wind_mps, 3, "[w_x, w_y, w_z]")
    return _fly_segment(aircraft, x, u, plan, i0, n, integrate_last, gains, step_s,
                        wind_mps=wind_mps, known_wind_mps=known_wind_mps,
                        speed_window_mps=speed_window_mps)


def _fly_segment(aircraft: AircraftParams, x: NDArray[np.float64], u: NDArray[np.float64],
                 plan: Plan, i0: int, n: int, integrate_last: bool, gains: TrackingGains,
                 step_s: float, *, wind_mps: NDArray[np.float64] | None = None,
                 known_wind_mps: NDArray[np.float64] | None = None,
                 speed_window_mps: float = math.inf):
    """:func:`fly_segment` on arguments already checked: the closed loop's own call, whose
    states, inputs and plans are its own."""
    x = np.array(x, dtype=float)  # (copies: the kernel writes them)
    u = np.array(u, dtype=float)
    known = None if known_wind_mps is None else np.asarray(known_wind_mps, dtype=float)
    winds = wind_array("wind_mps", wind_mps, int(n))
    winds = np.zeros((0, 3)) if winds is None else _f64(winds)
    kernels.load("tracking")
    smp = plan.samples
    states = np.empty((int(n), 6))
    inputs = np.empty((int(n), 3))
    kernels.need("_segment_kernel")(
        x, u, _f64(smp.position_m), _f64(smp.velocity_mps), _f64(smp.acceleration_mps2),
        int(i0), int(n), bool(integrate_last), float(step_s), int(gains.substeps),
        float(gains.position_per_s2), float(gains.velocity_per_s),
        _f64(aircraft.limits.input_low), _f64(aircraft.limits.input_high),
        kernels.cost_params(aircraft, None, wind_mps=known),
        kernels.protect_params(aircraft, gains.envelope, 0.0), winds, states, inputs,
        float(speed_window_mps))
    return states, inputs, x, u


_f64 = kernels.carray


def _start_on_plan(f: _Flyer, t: float, step_s: float, wind: NDArray[np.float64] | None,
                   within_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The state and inputs a replan at ``t`` starts from in turbulence.

    The plan's velocity and acceleration at ``t`` (through flatness in the wind told to the new
    plan), at the aircraft's own position, when the aircraft is within ``within_m`` of the
    plan; else the aircraft's state and inputs.
    """
    plan = f.plan
    i = round((t - plan.t0_s) / step_s)
    smp = plan.samples
    if not 0 <= i <= plan.grid.n_steps or plan.aircraft is None:
        return f.x, f.u
    p = smp.position_m[i]
    if not float(np.linalg.norm(p - f.x[:3])) <= within_m:
        return f.x, f.u
    fs = flat_state(plan.aircraft, smp.velocity_mps[i], smp.acceleration_mps2[i],
                    np.zeros(3) if wind is None else wind)
    x, u = fs.state(f.x[:3]), fs.inputs()
    lim = plan.aircraft.limits
    if (not np.all(np.isfinite(x)) or not lim.speed_mps[0] <= x[5] <= lim.speed_mps[1]
            or abs(x[3]) >= 0.5 * math.pi):
        return f.x, f.u
    return x, np.clip(u, lim.input_low, lim.input_high)


def _agreed_sides(f: _Flyer, t: float, own_id: str, peers: list[tuple[str, _Flyer]],
                  told: ObstacleField) -> dict[str, SideRequest] | None:
    """The sides this aircraft (rules off) must pass the equipped aircraft ``peers`` (id,
    aircraft) on at ``t``: the senses agreed with them, updated from what they broadcast.

    Each plan of an equipped aircraft is made against the others' newest plans; without an
    agreement two aircraft can swap sides at every replan until they meet (equipped-crossing,
    seed 10, encounter 592: the predicted pass alternated 72 / 231 m for 55 s, then 63 m
    apart). As in ACAS's sense coordination the first declaration wins: a sense the other
    declared earlier (at the same time: the aircraft of lower index) replaces this one's.
    Both aircraft then hold it until it expires.
    """
    f.senses = {p: s for p, s in f.senses.items() if s.until_s > t}
    for ident, peer in peers:
        heard = peer.heard(t)
        theirs = None if heard is None else heard.senses.get(own_id)
        if theirs is None or theirs.until_s <= t:
            continue
        mine = f.senses.get(ident)
        if mine is None or (theirs.side != mine.side
                            and (theirs.declared_s, peer.index) < (mine.declared_s, f.index)):
            f.senses[ident] = theirs
    sides = {p: SideRequest(s.side, end_s=s.until_s) for p, s in f.senses.items()
             if p in told.ids}
    return sides or None


def _declare_senses(f: _Flyer, t: float, told: ObstacleField, plan: Plan,
                    peers: list[tuple[str, _Flyer]]) -> None:
    """Declare a sense for every equipped aircraft of ``peers`` without one that the new
    ``plan`` passes within ``_SENSE_REACH_M`` of its zone and margin, ahead."""
    idx = [k for k, ident in enumerate(told.ids)
           if ident not in f.senses and any(ident == p for p, _ in peers)]
    if not idx or not plan.safe:
        return
    times = plan.t0_s + plan.grid.t_s
    centers = told.centers_at(times)[idx]
    sides, t_cpa, dist = seed_sides(times, plan.samples.position_m[None], centers)
    reach = told.radii_m[idx] + told.margins_at(times)[idx].max(axis=1) + _SENSE_REACH_M
    for j, k in enumerate(idx):
        if sides[0, j] != 0 and t_cpa[0, j] > t and dist[0, j] < reach[j]:
            f.senses[told.ids[k]] = _Sense(int(sides[0, j]), t, float(t_cpa[0, j])
                                           + _SENSE_AFTER_S)


def _replan(f: _Flyer, t: float, told: ObstacleField, reason: str,
            known_wind: NDArray[np.float64] | None, x: NDArray[np.float64],
            u: NDArray[np.float64], sides: dict[str, SideRequest] | None = None) -> Plan:
    """One replan from state ``x`` and inputs ``u`` (rules off: on the agreed ``sides``, or
    without them when no plan on them is safe); on an unexpected planner error keep flying
    the current plan."""
    start = time.perf_counter()
    extra = {} if known_wind is None else {"wind_mps": known_wind}
    plan = f.plan
    try:
        if f.rules is None:
            new = f.planner.plan(x, t, f.reference, told, inputs=u, previous=plan,
                                 allow_inside=True, sides=sides, **extra)
            if sides and not new.safe:  # the agreed side is lost: fly what is safe
                free = f.planner.plan(x, t, f.reference, told, inputs=u, previous=plan,
                                      allow_inside=True, **extra)
                if free.safe:
                    new = free
                    for ident in sides:
                        f.senses.pop(ident, None)
        else:
            new = _plan_by_rules(f, t, told, x, u, extra)
    except Exception as exc:  # the loop must not stop: degrade to the plan being flown
        if plan is None:
            raise
        f.records.append(ReplanRecord(t, (time.perf_counter() - start) * 1e3, plan.status,
                                      plan.cost, plan.seed, 0, reason,
                                      f"{type(exc).__name__}: {exc}"))
        return plan
    kept = _keep_flying(f, t, told, x, u, new, extra)
    if kept is not None:
        f.records.append(ReplanRecord(t, (time.perf_counter() - start) * 1e3, plan.status,
                                      kept, "kept: the plan being flown", new.iterations,
                                      reason))
        return plan
    f.records.append(ReplanRecord(t, (time.perf_counter() - start) * 1e3, new.status, new.cost,
                                  new.seed, new.iterations, reason))
    return new


def _keep_flying(f: _Flyer, t: float, told: ObstacleField, x: NDArray[np.float64],
                 u: NDArray[np.float64], new: Plan, extra: dict[str, Any]) -> float | None:
    """The cost of the plan being flown on the new replan's problem when it beats a new plan
    that stopped at its budget (``iteration-limit``, ``time-limit``) or is a seed fallback
    (``seed``: the solver did not improve on its seed) and is still safe there, else None.

    A budget-limited solve only improves on its seed; when every seed is poor (the aircraft
    off its plan after an unavoidable conflict: the refitted warm start then needs thrust
    past the limit) it can end far worse than the plan being flown, which then steers a
    large new deviation (measured: 157 m off track with the intruder 1.9 km behind). A seed
    fallback is the same case without even that improvement: in windy-waypoints the refit
    of the plan being flown exceeded the thrust limit by 1.3 N during a climb, a
    constant-bank seed of cost 107 was flown over that plan, which cost about 1 on the same
    problem, and the aircraft left its route by up to 320 m. The plan being flown is sampled
    on the new grid (straight at its last velocity past its end) and costed on the same
    problem, without the side term. In turbulence it is first moved to where the aircraft
    is, as the conflict check moves it: judged on itself, a kept plan stayed "clear" for up
    to 18 s while the gusts carried the aircraft towards the intruder (a constant +21 m gap
    on the plan while the true distance fell from 688 to 177 m).
    """
    old = f.plan
    if (old is None or new.status not in (PlanStatus.ITERATION_LIMIT, PlanStatus.TIME_LIMIT,
                                          PlanStatus.SEED)
            or not old.safe or not t <= old.t0_s + old.horizon_s):
        return None
    try:
        setup = f.planner.replan_problem(x, t, f.reference, told.known_at(t), u, old,
                                         extra.get("wind_mps"))
        times = setup.t_abs_s[1:]
        pos, vel, acc = _extended(old, times)
        if f.wind.turbulent:
            # judged where the aircraft is, as the conflict check judges it
            pos = pos + (x[:3] - _extended(old, np.array([t]))[0][0])
        cost = setup.cost
        j = float(cost.terms(pos, vel, acc).total)
        margin, within = cost.safety(pos, vel, acc)
        if f.rules is not None and new.sides and not _passes_on(told, new.sides, times, pos):
            return None  # under the rules: not a plan that passes on the wrong side
        if f.senses and not _passes_on(told, {p: v.side for p, v in f.senses.items()},
                                       times, pos):
            return None  # nor, without them, on the wrong side of an agreed sense
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        return None
    if math.isfinite(j) and j < new.cost and margin >= 0.0 and within:
        return j
    return None


def _passes_on(told: ObstacleField, sides: dict[str, int], t_s: NDArray[np.float64],
               position_m: NDArray[np.float64]) -> bool:
    """Whether positions ``position_m`` (N, 3) at times ``t_s`` (N,) pass every obstacle of
    ``sides`` (id -> +1 left, -1 right, relative frame) that ``told`` knows on that side.

    Used under the rules of the air before keeping the plan being flown over a new one that
    stopped at its budget: the plan being flown may predate the conflict, or the other's
    drift may have put it on the wrong side, while costing less than a compliant pass.
    Static obstacles are left out: no rule asks for a side of them, and the side a plan holds
    for one (the wrong-way jog fix) is its best seed's, which the plan being flown may not
    share (windy-waypoints under the rules then flew budget-limited replans costing up to
    240 over a plan costing about 1, 322 m off its route).
    """
    static = told.is_static
    idx = [k for k, ident in enumerate(told.ids) if sides.get(ident) and not static[k]]
    if not idx:
        return True
    centers = told.centers_at(t_s)[idx]
    got = seed_sides(t_s, position_m[None], centers)[0][0]
    want = np.array([sides[told.ids[k]] for k in idx])
    return bool(np.all(got == want))


def _extended(plan: Plan, t_s: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A plan's positions, velocities and accelerations at times ``t_s`` (N,), held at its
    start before it and straight at its end velocity past its end, m, m/s, m/s^2 (N, 3)."""
    end = plan.t0_s + plan.horizon_s
    t = np.maximum(np.asarray(t_s, dtype=float), plan.t0_s)
    inside = t <= end + 1e-9
    s = plan.at(t[inside])
    last = plan.at([end])
    pos = np.empty((t.size, 3))
    vel = np.empty((t.size, 3))
    acc = np.zeros((t.size, 3))
    pos[inside], vel[inside], acc[inside] = (s.position_m, s.velocity_mps,
                                             s.acceleration_mps2)
    pos[~inside] = last.position_m + (t[~inside] - end)[:, None] * last.velocity_mps
    vel[~inside] = last.velocity_mps
    return pos, vel, acc


def _side_reachable(f: _Flyer, x: NDArray[np.float64], course: NDArray[np.float64],
                    c: NDArray[np.float64], v: NDArray[np.float64], radius_m: float,
                    side: int) -> bool:
    """Whether a give-way aircraft can still pass on ``side`` with its zone's clearance: the
    straight-line miss in the relative frame must become ``side * miss >= radius_m`` within
    the time to the closest approach, by a turn at full bank to 90 deg then straight,
    counted across the relative velocity (the estimate compliance is judged feasible by,
    :func:`splinecas.rules.compliance.assess_compliance`). An intruder at 80 m/s 300 m ahead
    (2.7 s to contact) cannot be passed on either side; held to the rule's side there, the
    aircraft swerved 82 m off its route after the loss of separation (29 m without the
    rules).

    The side is also within reach when a full-bank turn onto some heading within 90 deg of
    the course, then straight, passes on it with the clearance
    (:func:`splinecas.rules.shaping.turn_reaches_side`). The lateral estimate alone counts
    only the sideways part of a turn: for a crosser from the right whose relative velocity
    is nearly perpendicular to the course, what a turn gives up along the course moves the
    miss most, and a give-way aircraft 52 s from the pass judged the side behind out of
    reach (270 m of the 287 m needed), dropped it, and passed ahead 183 m off (campaign
    crossing family, seed 11, encounter 88)."""
    from .rules.compliance import side_reachable
    from .rules.shaping import turn_reaches_side

    v_rel = np.asarray(course - v, dtype=float)
    speed = math.hypot(course[0], course[1])
    if math.hypot(v_rel[0], v_rel[1]) <= 1e-9 or speed <= 1e-9 or not side:
        return True
    ac = f.aircraft
    rate = ac.gravity_mps2 * math.tan(ac.limits.bank_rad[1]) / speed
    relative = np.asarray(x[:3] - c, dtype=float)
    return bool(side_reachable(relative, v_rel, course, radius_m, side, rate)
                or turn_reaches_side(relative, course, v, radius_m, side, rate))


def _resort_side(st: _RulesState, ident: str, d: RuleDecision, x: NDArray[np.float64],
                 course: NDArray[np.float64], c: NDArray[np.float64], v: NDArray[np.float64],
                 radius: float, widen: int) -> int:
    """The side of a stand-on aircraft's last resort: the give-way aircraft's side when it is
    seen giving way (:func:`~splinecas.rules.classify.giving_way_side`: do not fight its
    turn), else ``widen`` (the side of the predicted miss)."""
    at_detection = st.course.get(ident)
    if at_detection is None:
        return widen
    side = int(giving_way_side(d.encounter, x[:3], course, c, v, at_detection, radius))
    return side if side else widen


def _unsure_by_bound(told: ObstacleField, times: NDArray[np.float64],
                     path: NDArray[np.float64], gap_m: float,
                     every: int = 5) -> NDArray[np.bool_]:
    """The obstacles of ``told`` (K,) that may come within ``gap_m`` outside their zone and
    margin of a point of ``path`` (N, 3) at ``times`` (N,), a uniform grid, judged from every
    ``every``-th point only: every other one surely stays farther (the full check decides
    for those flagged; all are, on a grid too short to skip anything).

    Between a checked point and a point ``d`` steps away, a gap changes by at most
    ``(v_path + v_centre + margin rate) d step``: ``v_path`` the path's largest step over
    the step time, ``v_centre`` the centre's :meth:`ObstacleField.speed_bounds_mps` (the
    centre at grid times is on a chord of its motion), the margin's growth at most its
    rate. Every point is within ``every // 2`` steps of a checked one (the last point is
    checked too), so each obstacle's least checked gap less that change bounds all of
    its gaps. The in-conflict answer is the same, with a fifth of the evaluations for the
    obstacles far from the plan (nearly all of them in a busy sky)."""
    n = len(times)
    if n < 2 * every or not len(told):
        return np.ones(len(told), dtype=bool)
    rows = np.arange(0, n, every)
    if rows[-1] != n - 1:
        rows = np.append(rows, n - 1)
    step_s = float(times[1] - times[0])
    gaps = (told._surface_distance(path[rows], times[rows])
            - told.margins_at(times[rows])).min(axis=1)
    d = np.diff(path, axis=0)
    v_path = math.sqrt(float(np.einsum("ij,ij->i", d, d).max())) / step_s
    rate = told.speed_bounds_mps() + np.abs(told.prediction[:, 4]) + v_path
    return gaps - rate * (every // 2) * step_s <= gap_m + 1e-6


def _time_to_loss_along_paths(f: _Flyer, t: float, x: NDArray[np.float64],
                              told: ObstacleField
                              ) -> tuple[dict[int, float], dict[int, float], dict[int, float]]:
    """Time to loss of separation (s) with each obstacle of ``told`` predicted along a path
    (an equipped aircraft's broadcast plan), by index: the other along its path, this
    aircraft on its course, its reference from where it is (the reference shifted by the
    aircraft's offset from it now; on a straight leg the straight-line projection of the
    course), over the planner's horizon on its grid. A straight projection of both
    predicted a conflict with nearly every aircraft on a circuit whose plan turns away at
    its next corner (``docs/traffic.md``).

    Also, by index, how far the route itself (the reference, not shifted) clears the path
    over the horizon beyond the zone, the planner's obstacle buffer and the prediction's
    margin, m (negative: it runs into them); and the time until the route first comes within
    the zone, the buffer and the margin of the path, s (inf: never over the horizon), by
    which a conflict is also detected (``docs/rules.md``, "What a conflict is"): the same
    judgment that releases one (:func:`_conflict_gone`), so that a released conflict does
    not come straight back."""
    which = [k for k, p in enumerate(told.paths) if p is not None]
    if not which:
        return {}, {}, {}
    tt = t + f.planner.grid.t_s
    ref = f.reference.sample(tt)[0]
    own = ref + (x[:3] - ref[0])
    sub = told.subset(np.array(which))
    centers = sub.centers_at(tt)
    radii = np.asarray(told.radii_m, dtype=float)[which]
    ttl = plan_time_to_loss_s(tt, own, centers, radii)
    margins = sub.margins_at(tt)
    buffer_m = f.planner.config.cost.obstacle_buffer_m
    rel = ref[None] - centers
    gap = np.sqrt(np.einsum("knj,knj->kn", rel, rel)) - margins
    clear = gap.min(axis=1) - radii - buffer_m
    inside = gap < (radii + buffer_m)[:, None]
    near = np.where(inside.any(axis=1), tt[np.argmax(inside, axis=1)] - tt[0], np.inf)
    return ({k: float(v) for k, v in zip(which, ttl, strict=True)},
            {k: float(v) for k, v in zip(which, clear, strict=True)},
            {k: float(v) for k, v in zip(which, near, strict=True)})


def _conflict_gone(st: _RulesState, ident: str, t: float, route_clear_m: float | None
                   ) -> bool:
    """Whether a conflict under way with an equipped aircraft predicted along its broadcast
    plan is over before its pass: the route clears the other's plan (``route_clear_m``,
    beyond its zone, the buffer and the margin, m) in two of its broadcasts in a row, and the
    other is neither giving way to this aircraft nor in a last resort against it (its plan
    then clears the route because it avoids; both leaving the conflict at once would bring
    it back). A conflict predicted along a plan that the other then changed (it avoided a
    third aircraft, or turned at a corner) never comes; its side held for the rest of the
    approach kept aircraft hundreds of metres off their routes (``docs/traffic.md``)."""
    peer = st.peers.get(ident)
    heard = None if peer is None else peer.heard(t)
    if (heard is None or route_clear_m is None or route_clear_m <= 0.0
            or st.avoiding_me(ident, t)):
        st.clear_since.pop(ident, None)
        return False
    first = st.clear_since.setdefault(ident, heard.t_s)
    return heard.t_s > first


def _plan_by_rules(f: _Flyer, t: float, told: ObstacleField, x: NDArray[np.float64],
                   u: NDArray[np.float64], extra: dict[str, Any]) -> Plan:
    """One replan under the rules of the air (``docs/rules.md``).

    Every moving obstacle and aircraft told is classified (the ownship's course: its
    reference velocity). In a conflict (detected as ``docs/rules.md`` says under "What a
    conflict is", held until the pair stops closing): give way -> the rule's side; stand
    on -> left out of the cost, unless the plan made without it would enter its zone within
    ``last_resort_s + replan_s`` (or the straight-line projection trips the classifier's own
    last resort): then it is avoided from now on, widening the miss on the side the plan
    already passes it, and the time is recorded.
    """
    from .rules.geometry import time_to_loss_s

    st = f.rules
    st.standing_on.clear()
    buffer_m = f.planner.config.cost.obstacle_buffer_m
    course = f.reference.sample(np.array([t]))[1][0]
    sides: dict[str, int] = {}
    held_out: list[int] = []
    held_course: dict[int, NDArray[np.float64]] = {}
    seen: dict[int, tuple[RuleDecision, Any, Any, float]] = {}
    intents: dict[int, Plan] = {}  # stand-on conflicts with a give-way aircraft's plan
    if len(told):
        now = told.centers_at(np.array([t, t + 1.0]))
        static = told.is_static
        along, route_clear, near = _time_to_loss_along_paths(f, t, x, told)
        for k, ident in enumerate(told.ids):
            if static[k]:
                continue
            c, v = now[k, 0], now[k, 1] - now[k, 0]
            radius = float(np.asarray(told.radii_m[k]).reshape(-1)[0])
            intent = st.giving_way_to_me(ident, t)
            # In a conflict under way the pair is judged closing on the courses (the other's
            # velocity at detection, as the ownship's own course is its reference): a
            # give-way aircraft's turn away makes the range rate positive for a while
            # mid-manoeuvre, and the stand-on aircraft then dropped the conflict and avoided
            # it as an obstacle (campaign overtaking encounter 70, seed 10: 164 m off its
            # course). The time to loss of separation stays on the current velocity.
            v_course = st.course_of(ident, t) if ident in st.active else None
            v_course = v if v_course is None else v_course
            # A conflict is also detected where a pilot sees the risk and the planner would
            # avoid the other anyway: for an equipped aircraft, the straight projection of
            # its motion meets the zone and its broadcast plan runs into the route (the
            # zone, the planner's buffer and the prediction's margin); for any other, its
            # straight projection meets this aircraft's course within the zone and the
            # buffer. That avoidance must be on the rule's side. Detected on a loss of the
            # zone along the plan alone, a crosser from the right whose plan cleared the
            # zone by a few metres was no conflict for the rules, yet the planner kept it
            # clear by the zone, the buffer and the margin as an ordinary obstacle and
            # passed ahead of it, 180-205 m off (campaign crossing family, seeds 10-12).
            # Either test alone was worse (docs/rules.md, "What a conflict is"): the
            # straight projection alone left 14 of the dense benchmark's 20 aircraft off
            # their routes (its aircraft turn at their circuits' corners); the plan alone
            # made overtakers already passing 190 m to the left cross over to the right.
            # The last resort keeps the loss of separation itself (``ttl``).
            if k in along:
                straight = time_to_loss_s(x[:3] - c, course - v, radius)
                ttl, detect = along[k], min(along[k], max(near[k], straight))
            else:
                ttl = time_to_loss_s(x[:3] - c, course - v, radius)
                # (the larger sphere is entered first: never later than ttl)
                detect = time_to_loss_s(x[:3] - c, course - v, radius + buffer_m)
            d = st.classifier.update(ident, t, x[:3], course, c, v_course, radius,
                                     time_to_los_s=ttl,
                                     other_giving_way=True if intent is not None else None,
                                     detection_time_s=detect)
            closing = float(np.dot(x[:3] - c, course - v_course)) < 0.0
            if not closing:
                st.end(ident)
                continue
            if ident in st.active and _conflict_gone(st, ident, t, route_clear.get(k)):
                st.end(ident, released=True)
            if (detect <= st.lookahead_s and ident not in st.active
                    and (ident not in st.released or route_clear.get(k, 0.0) <= 0.0)):
                st.active.add(ident)
                st.since[ident] = t
                st.course[ident] = np.array(v, dtype=float)
                st.released.discard(ident)
                st.clear_since.pop(ident, None)
            if ident not in st.active:
                continue
            st.roles[ident] = d.role
            if d.role is Role.NONE:
                continue
            if d.role is Role.GIVE_WAY:
                if not _side_reachable(f, x, course, c, v, radius, int(d.side)):
                    continue  # unavoidable on the rule's side: avoid it as best it can
                sides[ident] = int(d.side)
                held = st.course_of(ident, t) if told.paths[k] is None else None
                if held is not None:  # (an aircraft predicted along its plan keeps it)
                    held_course[k] = held
            elif ident in st.resorting or d.last_resort:
                if ident not in st.resorting:
                    st.resorting[ident] = _resort_side(st, ident, d, x, course, c, v, radius,
                                                       int(d.side))
                    st.last_resort_s.setdefault(ident, t)
                if st.resorting[ident]:
                    sides[ident] = st.resorting[ident]
            else:
                held_out.append(k)
                seen[k] = (d, c, v, radius)
                if intent is not None:
                    intents[k] = intent

    if held_course:
        # Under the rules the other aircraft of a give-way conflict is predicted on its course
        # (its velocity when the conflict was detected, or an equipped aircraft's reference
        # velocity: a stand-on aircraft keeps it; a give-way one returns to it), not on its
        # current velocity: projecting the other's avoidance as a
        # straight line made both of a coordinated pair believe the other would keep moving
        # away, and return early. Straight on that course from now, same margin.
        told = told.straight_from(t, held_course)

    def plan_with(keep: NDArray[np.bool_] | None) -> Plan:
        field_ = told if keep is None else told.subset(keep)
        return f.planner.plan(x, t, f.reference, field_, inputs=u, previous=f.plan,
                              allow_inside=True, sides=sides, **extra)

    if not held_out:
        return plan_with(None)
    keep = np.ones(len(told), dtype=bool)
    keep[held_out] = False
    new = plan_with(keep)
    # the last resort judged on the plan about to be flown
    tt = new.t_grid_s
    centers = told.centers_at(tt)[held_out]
    for i, k in enumerate(held_out):  # a give-way aircraft: judged on its own plan (intent)
        if k in intents:
            centers[i] = _extended(intents[k], tt)[0]
    radii = np.array([np.asarray(told.radii_m[k]).reshape(-1)[0] for k in held_out])
    ttl = plan_time_to_loss_s(tt, new.samples.position_m, centers, radii)
    # An equipped aircraft that has not broadcast since the conflict was detected has had no
    # chance to say it gives way: the last resort judged on the plan waits for its first
    # word (at most one replan of the other; the straight-line last resort above does not
    # wait). Acting at once, at the replan where both aircraft first saw the conflict, a
    # stand-on aircraft 29 s from the loss widened the miss on its side while the overtaker
    # turned the rule's way, and the two manoeuvres cancelled: the overtaker found its side
    # out of reach and passed on the other, 195 m off (campaign overtaking family, seed 11,
    # encounter 44).
    tripped = [i for i, v in enumerate(ttl) if v <= st.resort_within_s
               and not st.unheard_since_detection(told.ids[held_out[i]], t)]
    if tripped:
        got = seed_sides(tt, new.samples.position_m[None], centers)[0][0]
        for i in tripped:
            ident = told.ids[held_out[i]]
            d, c, v, radius = seen[held_out[i]]
            got[i] = _resort_side(st, ident, d, x, course, c, v, radius, int(got[i]))
            st.resorting[ident] = int(got[i])
            st.last_resort_s.setdefault(ident, t)
            if got[i]:
                sides[ident] = int(got[i])
            keep[held_out[i]] = True
        new = plan_with(keep)
    for i, k in enumerate(held_out):
        if i not in tripped:
            ident = told.ids[k]
            st.left_out[ident] = st.left_out.get(ident, 0) + 1
            st.standing_on.add(ident)
    return new
