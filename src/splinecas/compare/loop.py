"""The peer loop: truth -> what the ownship is told -> method -> autopilot -> aircraft.

Every output step ``step_s`` (the scenario's planner step, 0.2 s by default) the flown aircraft
is the same Aerosonde point-mass model that splinecas flies (:mod:`splinecas.aircraft`,
classical RK4 at ``step_s``). Every ``decision_s`` (1 s, BlueSky's default ASAS period):

1. the *world* says what the ownship is told about each intruder (:class:`WorldObserver`,
   built from the scenario with the pieces of :mod:`splinecas.world`, exactly as
   :func:`splinecas.simulation.simulate` tells its planner: without a ``surveillance``
   section, every appeared obstacle's true position and velocity (its manoeuvres included);
   with one, a :class:`splinecas.world.surveillance.Surveillance` stream per moving obstacle,
   seeded as the simulation seeds the ownship's (``default_rng([seed, 0, j])`` for obstacle
   ``j``), so the peers receive the same reports, with the same errors, as splinecas, and a
   :class:`splinecas.world.tracking.Tracker` per obstacle whose estimate is what the method is
   told; static obstacles are known exactly from ``appears_s``);
2. the method (:class:`splinecas.compare.methods.AvoidanceMethod`) returns a
   :class:`~splinecas.compare.methods.Command` or ``None``;
3. ``None`` means "fly the route": :class:`RouteGuidance` aims at the reference's position
   ``lookahead_s`` ahead in time (heading towards it, the speed that reaches it in
   ``lookahead_s``, the vertical speed that reaches its altitude in ``lookahead_s``).

The :class:`Autopilot` holds the command every step: heading, speed and vertical-speed (or
altitude) errors become desired rates (first-order, time constants below), the rates an
acceleration, and the flatness map of :mod:`splinecas.flatness` turns velocity and
acceleration into bank, thrust and load factor -- the same inversion splinecas's tracking law
uses. The inputs are then clipped to their limits and passed through the candidates' envelope
protection law (the compiled ``kernels._protect`` with :func:`splinecas.kernels.protect_params`,
the law and setting of :class:`splinecas.simulation.TrackingGains`), so no method can stall or
overspeed the aircraft. The turn rate is capped at the bank limit's level
turn rate ``g tan(phi_max) / V`` before the inversion, so a saturated turn flies the bank limit
at the right load factor.

The truth (the intruders' motion) comes from the scenario's ``obstacle_motions()``.

Wind
----
A scenario's ``wind`` moves the flown aircraft exactly as :func:`splinecas.simulation.simulate`
moves the ownship: one :class:`splinecas.world.wind.WindField` per encounter, built and seeded
as the simulation builds the ownship's (its initial altitude and airspeed, the output step,
``default_rng([wind.seed, 0])``), so the peers meet the same steady wind and the same Dryden
gust series; the wind of each step is held over it and added to the position rates of the
RK4 step (:func:`splinecas.aircraft.rk4_step`). The gusts' frame turns with the flown course
over the ground in the steady wind (the simulation turns it with the planned course, which is
the same line while the aircraft follows its plan).

The autopilot works as a real one (and as BlueSky's ``aporasas`` wind correction) does:

- what the method is told about the ownship is its navigation state: position, and the
  ground velocity that satellite navigation measures (air velocity plus the true wind), as
  ``[x, y, z, flight path over the ground, track, ground speed]``;
- a :class:`Command` is a ground track, ground speed and vertical speed (BlueSky's resolutions
  are: ``newtrack``, ``newgs``), and so is the route guidance;
- every step the autopilot turns the commanded ground velocity into an air heading and an
  airspeed with its wind estimate (the first-order low-pass of the measured horizontal wind
  that :class:`splinecas.simulation.WindEstimate` is, with the same time constant
  ``TrackingGains.wind_estimate_s``, starting from the known steady wind): the crab angle
  for the steady wind; the gusts, not in the estimate, push the aircraft off its track and the
  route guidance (or the method) brings it back; the airspeed command is kept within the
  aircraft's speed limits;
- heading, airspeed and flight path are then held relative to the air, through the flatness
  map on the air velocity (the rates of ``gamma, chi, V`` are air-relative: the wind only moves
  the position).

In calm air all of this is the identity: the runs are bit for bit those of the calm loop.

Equipped traffic (a ``traffic`` section) is refused with a clear error: those aircraft fly
splinecas's planner themselves and react to the ownship, so flying them would need
:func:`~splinecas.simulation.simulate`'s closed loop for every traffic aircraft inside the
peer loop, and the encounter would become a mixed-equipage study (a peer against splinecas),
not the comparison on the same intruders this loop is for.

The loop flies many encounters at once (the aircraft state is a batch (B, 6) for RK4 and the
autopilot); only the methods' decisions are called one encounter at a time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import kernels
from ..aircraft import AircraftParams, _rk4
from ..candidates import EnvelopeProtection
from ..flatness import flat_inputs
from .methods import AvoidanceMethod, Command, Observation

if TYPE_CHECKING:
    from ..scenario import Scenario
    from ..simulation import SimulationResult

__all__ = ["Autopilot", "PeerRun", "RouteGuidance", "SharedObserver", "WorldObserver",
           "decision_problem", "fly_batch", "navigation_state"]

_CALM = np.zeros(3)
"""The wind of a calm step, m/s."""


class WorldObserver:
    """What the ownship of one scenario is told, decision by decision (see the module notes).

    Parameters
    ----------
    scenario : Scenario
        The encounter: its obstacles, their true motions and its ``surveillance`` section.

    Notes
    -----
    The range limit of a surveillance section is checked against the ownship's position at
    the decision (the simulation uses its position at the report's measurement time, at most
    one report period earlier).
    """

    def __init__(self, scenario: Scenario) -> None:
        from ..world import Surveillance, Tracker

        self.scenario = scenario
        self.motions = scenario.obstacle_motions()
        self.settings = getattr(scenario, "surveillance", None)
        self.streams: dict[int, Any] = {}
        self.trackers: dict[int, Any] = {}
        if self.settings is not None:
            for j, (ob, motion) in enumerate(zip(scenario.obstacles, self.motions,
                                                 strict=True)):
                if motion.is_moving:
                    self.streams[j] = Surveillance(
                        self.settings,
                        np.random.default_rng([self.settings.seed, 0, j]), ob.appears_s)
                    self.trackers[j] = Tracker(self.settings)

    def __call__(self, t_s: float, own_state: NDArray[np.float64]) -> list[Observation]:
        """Observations at ``t_s`` (reports due by then are drawn and tracked first)."""
        own = np.asarray(own_state[:3], dtype=float)
        out = []
        for j, (ob, motion) in enumerate(zip(self.scenario.obstacles, self.motions,
                                             strict=True)):
            if j in self.streams:
                def target(t: float, motion: Any = motion) -> tuple[Any, Any]:
                    return motion.position_at(t), motion.velocity_at(t)

                for rep in self.streams[j].reports(t_s, target, lambda t: (own, None)):
                    self.trackers[j].update(rep)
                est = self.trackers[j].estimate(t_s)
                if est is not None:
                    out.append(Observation(ob.id, np.asarray(est.position_m, dtype=float),
                                           np.asarray(est.velocity_mps, dtype=float),
                                           ob.radius_m))
            elif ob.appears_s <= t_s + 1e-9:
                out.append(Observation(ob.id, np.asarray(motion.position_at(t_s), dtype=float),
                                       np.asarray(motion.velocity_at(t_s), dtype=float),
                                       ob.radius_m))
        return out


    @property
    def depends_on_ownship(self) -> bool:
        """Whether what is told depends on where the ownship flies (a finite surveillance
        range); otherwise every method flying this encounter is told the same thing."""
        return self.settings is not None and math.isfinite(self.settings.range_m)


class SharedObserver:
    """One :class:`WorldObserver` for several methods flying the same encounter in lock-step.

    The reports and tracks of an encounter do not depend on the method when the surveillance
    has no range limit (:attr:`WorldObserver.depends_on_ownship` False): the observations of a
    decision time are computed once and handed to every method (the same objects; methods do
    not change them). Call :meth:`view` once per method.

    Parameters
    ----------
    scenario : Scenario
        The encounter.

    Raises
    ------
    ValueError
        When the observations depend on the ownship (a finite surveillance range).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.observer = WorldObserver(scenario)
        if self.observer.depends_on_ownship:
            raise ValueError("scenario: a surveillance range limit makes what is told depend "
                             "on the ownship's flight; expected one WorldObserver per method")
        self._t: float | None = None
        self._told: list[Observation] = []

    def __call__(self, t_s: float, own_state: NDArray[np.float64]) -> list[Observation]:
        """The observations at ``t_s`` (computed at the first call for that time)."""
        if self._t is None or t_s != self._t:
            if self._t is not None and t_s < self._t:
                raise ValueError(f"t_s: expected times in increasing order, got {t_s!r} "
                                 f"after {self._t!r}")
            self._told = self.observer(t_s, own_state)
            self._t = t_s
        return self._told


@dataclass(frozen=True)
class RouteGuidance:
    """Fly the route: aim at the reference ``lookahead_s`` ahead in time.

    Parameters
    ----------
    lookahead_s : float
        How far ahead along the reference's schedule the aim point is, s (at 30 m/s, 10 s is
        300 m: a 100 m cross-track error gives an 18 deg intercept).
    """

    lookahead_s: float = 10.0

    def command(self, scenario: Scenario, t_s: float,
                own_state: NDArray[np.float64],
                aim_m: NDArray[np.float64] | None = None) -> Command:
        """The route-following command at ``t_s`` for ``own_state`` (see the class notes).

        Parameters
        ----------
        scenario : Scenario
            The encounter (its reference and aircraft).
        t_s : float
            Time, s.
        own_state : ndarray, shape (6,)
            The ownship's (navigation) state; only its position is used.
        aim_m : ndarray, shape (3,), optional
            The reference's position at ``t_s + lookahead_s`` when already known, m.
        """
        aim = (scenario.reference.sample(np.array([t_s + self.lookahead_s]))[0][0]
               if aim_m is None else aim_m)
        d = aim - own_state[:3]
        lo, hi = scenario.aircraft.limits.speed_mps
        speed = min(max(math.hypot(d[0], d[1]) / self.lookahead_s, lo), hi)
        return Command(math.atan2(d[1], d[0]), speed, float(d[2]) / self.lookahead_s,
                       float(aim[2]))


@dataclass(frozen=True)
class Autopilot:
    """Heading / speed / vertical-speed hold through the flatness map (see the module notes).

    Parameters
    ----------
    heading_time_constant_s : float
        Desired turn rate = heading error / this, s (capped at the bank limit's turn rate).
    speed_time_constant_s : float
        Desired speed rate = speed error / this, s.
    flight_path_time_constant_s : float
        Desired flight-path rate = flight-path error / this, s.
    altitude_time_constant_s : float
        With a level-off altitude, the vertical speed is the altitude error / this, s, at most
        the commanded vertical speed (or ``level_rate_mps`` when that is smaller).
    level_rate_mps : float
        Smallest vertical-speed magnitude allowed to reach a level-off altitude, m/s.
    envelope : EnvelopeProtection
        The protection applied to the inputs (splinecas's tracking-law setting).
    """

    heading_time_constant_s: float = 2.0
    speed_time_constant_s: float = 3.0
    flight_path_time_constant_s: float = 1.5
    altitude_time_constant_s: float = 5.0
    level_rate_mps: float = 2.0
    envelope: EnvelopeProtection = field(default_factory=lambda: EnvelopeProtection(
        inset_fraction=0.02, time_constant_s=2.0, heading_change_rad=math.inf))

    def inputs(self, aircraft: AircraftParams, state: NDArray[np.float64],
               command: NDArray[np.float64], previous: NDArray[np.float64],
               wind_mps: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Inputs ``[phi, T, n]`` (B, 3) that hold ``command`` (B, 4) from ``state`` (B, 6).

        Parameters
        ----------
        aircraft : AircraftParams
            The aircraft.
        state : ndarray, shape (B, 6)
            The aircraft states ``[x, y, z, gamma, chi, V]`` (air-relative angles and speed).
        command : ndarray, shape (B, 4)
            Rows ``[track_rad, ground_speed_mps, vertical_speed_mps, altitude_m]``
            (``altitude_m`` NaN for none): the ground velocity to hold (module notes).
        previous : ndarray, shape (B, 3)
            The previous inputs; they replace non-finite values.
        wind_mps : ndarray, shape (B, 3), optional
            The autopilot's wind estimate, m/s. None, or a row of NaN: calm air, where the
            ground velocity is the air velocity (the command is held as it is).

        Returns
        -------
        ndarray, shape (B, 3)
        """
        g = aircraft.gravity_mps2
        lim = aircraft.limits
        gamma, chi, v = state[:, 3], state[:, 4], state[:, 5]
        heading_c, speed_c = command[:, 0], command[:, 1]
        windy = None
        if wind_mps is not None:        # the wind triangle: ground velocity -> air velocity
            w = np.asarray(wind_mps, dtype=float)
            windy = np.all(np.isfinite(w), axis=1)
            w = np.where(windy[:, None], w, 0.0)
            air_x = speed_c * np.cos(heading_c) - w[:, 0]
            air_y = speed_c * np.sin(heading_c) - w[:, 1]
            heading_c = np.where(windy, np.arctan2(air_y, air_x), heading_c)
            speed_c = np.where(windy, np.clip(np.hypot(air_x, air_y), *lim.speed_mps),
                               speed_c)
        err = np.angle(np.exp(1j * (heading_c - chi)))
        bank_max = min(-lim.bank_rad[0], lim.bank_rad[1])
        rate_max = g * math.tan(bank_max) / v
        chi_dot = np.clip(err / self.heading_time_constant_s, -rate_max, rate_max)
        v_dot = (speed_c - v) / self.speed_time_constant_s
        alt = command[:, 3]
        level = np.isfinite(alt)
        vs_lim = np.maximum(np.abs(command[:, 2]), self.level_rate_mps)
        vs_level = np.clip((np.where(level, alt, 0.0) - state[:, 2])
                           / self.altitude_time_constant_s, -vs_lim, vs_lim)
        vs = np.where(level, vs_level, command[:, 2])
        if windy is not None:           # climb rate through the air (0 in calm rows)
            vs = vs - w[:, 2]
        s_lo, s_hi = math.sin(lim.flight_path_rad[0]), math.sin(lim.flight_path_rad[1])
        gamma_c = np.arcsin(np.clip(vs / v, s_lo, s_hi))
        gamma_dot = (gamma_c - gamma) / self.flight_path_time_constant_s
        cg, sg, cc, sc = np.cos(gamma), np.sin(gamma), np.cos(chi), np.sin(chi)
        vel = v[:, None] * np.stack([cg * cc, cg * sc, sg], axis=-1)
        tangent = np.stack([cg * cc, cg * sc, sg], axis=-1)
        normal_h = np.stack([-sc, cc, np.zeros_like(sc)], axis=-1)
        normal_u = np.stack([-sg * cc, -sg * sc, cg], axis=-1)
        acc = (v_dot[:, None] * tangent + (v * gamma_dot)[:, None] * normal_u
               + (v * cg * chi_dot)[:, None] * normal_h)
        u = flat_inputs(aircraft, vel, acc)
        lo, hi = lim.input_low, lim.input_high
        u = np.clip(np.where(np.isfinite(u), u, previous), lo, hi)
        protect = kernels.need("_protect")
        params = kernels.protect_params(aircraft, self.envelope, 0.0)
        out = np.empty_like(u)
        for i in range(u.shape[0]):
            out[i] = protect(params, float(gamma[i]), float(chi[i]), float(v[i]),
                             float(u[i, 0]), float(u[i, 1]), float(u[i, 2]))
        return np.clip(out, lo, hi)


@dataclass(frozen=True, eq=False)
class PeerRun:
    """One encounter flown by the peer loop.

    Parameters
    ----------
    scenario : Scenario
        The encounter.
    method : str
        The method's name.
    t_s : ndarray, shape (N,)
        Output times, s.
    state : ndarray, shape (N, 6)
        ``[x, y, z, gamma, chi, V]`` (m, rad, m/s).
    inputs : ndarray, shape (N, 3)
        ``[phi, T, n]`` applied from each step (rad, N, -).
    decision_ms : ndarray, shape (D,)
        Wall time of each decision (the method's ``decide``), ms.
    resolving : ndarray of bool, shape (D,)
        Whether the method returned a resolution (not the route) at each decision.
    wind_mps : ndarray, shape (N, 3), optional
        The true wind at the aircraft on each step ``[t_k, t_k+1)``, m/s (default: calm).
    """

    scenario: Scenario
    method: str
    t_s: NDArray[np.float64]
    state: NDArray[np.float64]
    inputs: NDArray[np.float64]
    decision_ms: NDArray[np.float64]
    resolving: NDArray[np.bool_]
    wind_mps: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.wind_mps is None:
            object.__setattr__(self, "wind_mps", np.zeros((np.size(self.t_s), 3)))

    def as_result(self) -> SimulationResult:
        """The run as a :class:`splinecas.simulation.SimulationResult` (no replans)."""
        from ..simulation import SimulationResult

        return SimulationResult(self.scenario, self.t_s, self.state, self.inputs,
                                wind_mps=self.wind_mps)


def _command_row(cmd: Command) -> tuple[float, float, float, float]:
    return (cmd.heading_rad, cmd.speed_mps, cmd.vertical_speed_mps,
            math.nan if cmd.altitude_m is None else cmd.altitude_m)


class _BatchWind:
    """The wind of a batch of encounters, step by step (module notes, *Wind*).

    Parameters
    ----------
    scenarios : sequence of Scenario
        The encounters (their ``wind`` sections; None: calm).
    n_steps : ndarray of int, shape (B,)
        Output steps of each encounter.
    step_s : float
        Output step, s.
    estimate_time_constant_s : float
        Time constant of the autopilot's wind estimate, s.
    """

    def __init__(self, scenarios: Sequence[Scenario], n_steps: NDArray[np.int_], step_s: float,
                 estimate_time_constant_s: float) -> None:
        from ..world.wind import WindField

        b = len(scenarios)
        n_max = int(np.max(n_steps))
        self.steady = np.zeros((b, 3))
        self.gusts = np.zeros((b, n_max + 1, 3))   # body frame (along, lateral, vertical)
        self.windy = np.zeros(b, dtype=bool)
        for i, sc in enumerate(scenarios):
            settings = getattr(sc, "wind", None)
            if settings is None:
                continue
            x0 = sc.ownship.state()
            # as simulate() builds the ownship's wind (aircraft index 0)
            field_ = WindField(settings, float(x0[2]), float(x0[5]), step_s,
                               int(n_steps[i]) + 1,
                               np.random.default_rng([settings.seed, 0]))
            self.steady[i] = field_.steady_mps
            self.gusts[i, :field_.gusts_body_mps.shape[0]] = field_.gusts_body_mps
            self.windy[i] = not field_.calm
        self.any = bool(self.windy.any())
        self.estimate = self.steady.copy()        # the known steady wind to start with
        self._gain = -math.expm1(-step_s / estimate_time_constant_s)

    def at(self, k: int, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """The true wind of step ``k`` at each aircraft, m/s, shape (B, 3): the steady wind
        plus the gusts turned to the course over the ground in the steady wind."""
        cg = np.cos(state[:, 3])
        course = np.arctan2(state[:, 5] * cg * np.sin(state[:, 4]) + self.steady[:, 1],
                            state[:, 5] * cg * np.cos(state[:, 4]) + self.steady[:, 0])
        g = self.gusts[:, k]
        c, s = np.cos(course), np.sin(course)
        return self.steady + np.column_stack([g[:, 0] * c - g[:, 1] * s,
                                              g[:, 0] * s + g[:, 1] * c, g[:, 2]])

    def measure(self, wind: NDArray[np.float64]) -> NDArray[np.float64]:
        """Update the wind estimates with one step's measured wind (B, 3); the estimates."""
        from ..simulation import WindEstimate  # (the one filter; simulation imports much)

        self.estimate = WindEstimate.step(self.estimate, wind, self._gain)
        return self.estimate


def navigation_state(state: NDArray[np.float64], wind_mps: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
    """What satellite navigation tells of an aircraft: position and ground velocity.

    Parameters
    ----------
    state : ndarray, shape (..., 6)
        Aircraft states ``[x, y, z, gamma, chi, V]`` (air-relative angles and speed).
    wind_mps : ndarray, shape (..., 3)
        The wind at the aircraft, m/s.

    Returns
    -------
    ndarray, shape (..., 6)
        ``[x, y, z, flight path over the ground (rad), track (rad), ground speed (m/s)]``.
    """
    x = np.asarray(state, dtype=float)
    cg = np.cos(x[..., 3])
    v = np.stack([x[..., 5] * cg * np.cos(x[..., 4]), x[..., 5] * cg * np.sin(x[..., 4]),
                  x[..., 5] * np.sin(x[..., 3])], axis=-1) + wind_mps
    speed = np.linalg.norm(v, axis=-1)
    out = x.copy()
    out[..., 3] = np.arcsin(np.clip(v[..., 2] / np.maximum(speed, 1e-12), -1.0, 1.0))
    out[..., 4] = np.arctan2(v[..., 1], v[..., 0])
    out[..., 5] = speed
    return out


def _decide(method: AvoidanceMethod, t: float, own: NDArray[np.float64],
            told: Sequence[Observation], wind: NDArray[np.float64] | None) -> Command | None:
    if wind is None:
        return method.decide(t, own, told)
    return method.decide(t, own, told, wind_mps=wind)


def traffic_problem(scenario: Any) -> str | None:
    """Why a scenario cannot be flown side by side (``expected ...``), or None: the peer loop
    and the comparison's measures fly the ownship against obstacles that do not react, and a
    scenario's traffic aircraft fly splinecas's planner themselves (``splinecas campaign
    --scenarios`` flies and measures them)."""
    if getattr(scenario, "traffic", ()):
        return ("expected no traffic section: the comparison flies the ownship against "
                "intruders that do not react, and traffic aircraft fly splinecas's planner "
                "themselves (splinecas campaign --scenarios flies and measures them)")
    return None


def decision_problem(decision_s: float, step_s: float) -> str | None:
    """Why the peers cannot decide every ``decision_s`` on a ``step_s`` grid (both s), as
    ``expected ...``, or None: the period must be a positive whole number of steps."""
    every = round(decision_s / step_s)
    if every < 1 or abs(every * step_s - decision_s) > 1e-9:
        return f"expected a positive multiple of the step {step_s:g} s, got {decision_s!r}"
    return None


def fly_batch(scenarios: Sequence[Scenario], methods: Sequence[AvoidanceMethod], *,
              decision_s: float = 1.0,
              observers: Sequence[Callable[[float, NDArray[np.float64]],
                                           Sequence[Observation]]] | None = None,
              autopilot: Autopilot | None = None,
              guidance: RouteGuidance | None = None) -> list[PeerRun]:
    """Fly encounters with one method instance each, all at once.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The encounters; they must share the aircraft and the output step (``planner.step_s``).
        A ``wind`` section is flown (module notes); a ``traffic`` section is refused.
    methods : sequence of AvoidanceMethod
        One method instance per scenario (methods may keep state between decisions). In a
        windy encounter ``decide`` is also given ``wind_mps=``, the autopilot's wind
        estimate (3,), m/s.
    decision_s : float, optional
        Period of the methods' decisions, s (a whole number of output steps).
    observers : sequence of callable, optional
        One per scenario, ``observer(t_s, own_state) -> [Observation, ...]``: what the ownship
        is told (default: a :class:`WorldObserver` of each scenario).
    autopilot : Autopilot, optional
        The command-holding autopilot.
    guidance : RouteGuidance, optional
        Route following when a method returns None.

    Returns
    -------
    list of PeerRun
        In the order of ``scenarios``.

    Raises
    ------
    ValueError
        On mismatched arguments, or a scenario with a ``traffic`` section (module notes).
    """
    from ..simulation import TrackingGains

    if len(scenarios) != len(methods):
        raise ValueError(f"methods: expected one per scenario ({len(scenarios)}), "
                         f"got {len(methods)}")
    if not scenarios:
        return []
    aircraft = scenarios[0].aircraft
    step = scenarios[0].planner.step_s
    for i, sc in enumerate(scenarios):
        if sc.aircraft != aircraft or sc.planner.step_s != step:
            raise ValueError(f"scenarios[{i}]: expected the same aircraft and planner.step_s "
                             f"as scenarios[0]")
        if problem := traffic_problem(sc):
            raise ValueError(f"scenarios[{i}]: {problem}")
    if observers is None:
        observers = [WorldObserver(sc) for sc in scenarios]
    elif len(observers) != len(scenarios):
        raise ValueError(f"observers: expected one per scenario ({len(scenarios)}), "
                         f"got {len(observers)}")
    if problem := decision_problem(decision_s, step):
        raise ValueError(f"decision_s: {problem}")
    every = round(decision_s / step)
    autopilot = autopilot or Autopilot()
    guidance = guidance or RouteGuidance()
    n_steps = np.array([round(sc.duration_s / step) for sc in scenarios])
    n_max = int(n_steps.max())
    b = len(scenarios)
    wind = _BatchWind(scenarios, n_steps, step, TrackingGains().wind_estimate_s)
    x = np.stack([sc.ownship.state() for sc in scenarios]).astype(float)
    states = np.empty((n_max + 1, b, 6))
    inputs = np.empty((n_max + 1, b, 3))
    winds = np.zeros((n_max + 1, b, 3))
    commands = np.empty((b, 4))
    u = np.zeros((b, 3))
    decisions: list[list[float]] = [[] for _ in range(b)]
    resolving: list[list[bool]] = [[] for _ in range(b)]
    w_k = np.zeros((b, 3))
    # the route's aim points at every decision, sampled once per encounter
    aims = [sc.reference.sample(np.arange(0, int(n) + 1, every) * step + guidance.lookahead_s)[0]
            for sc, n in zip(scenarios, n_steps, strict=True)]
    for k in range(n_max + 1):
        t = k * step
        nav = x
        if wind.any:
            w_k = wind.at(k, x)
            winds[k] = w_k
            estimate = wind.measure(w_k)
            nav = np.where(wind.windy[:, None], navigation_state(x, w_k), x)
        if k % every == 0:
            for i in range(b):
                if k > n_steps[i]:
                    continue
                sc = scenarios[i]
                told = observers[i](t, nav[i])
                told_wind = estimate[i].copy() if wind.windy[i] else None
                start = time.perf_counter()
                cmd = _decide(methods[i], t, nav[i], told, told_wind)
                decisions[i].append((time.perf_counter() - start) * 1e3)
                resolving[i].append(cmd is not None)
                commands[i] = _command_row(cmd if cmd is not None
                                           else guidance.command(sc, t, nav[i],
                                                                 aims[i][k // every]))
        u = autopilot.inputs(aircraft, x, commands, u,
                             np.where(wind.windy[:, None], estimate, np.nan)
                             if wind.any else None)
        states[k] = x
        inputs[k] = u
        if k < n_max:
            # (the loop's own states and inputs: the step without rk4_step's checks)
            x = _rk4(aircraft, x, u[None], (w_k if wind.any else _CALM)[None], step, 1,
                     x.shape[:-1])[1]
    out = []
    for i, sc in enumerate(scenarios):
        n = int(n_steps[i]) + 1
        out.append(PeerRun(sc, methods[i].name, np.arange(n) * step, states[:n, i].copy(),
                           inputs[:n, i].copy(), np.asarray(decisions[i]),
                           np.asarray(resolving[i], dtype=bool), winds[:n, i].copy()))
    return out
