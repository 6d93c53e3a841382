"""From tracks to what the planner avoids: predicted paths, uncertainty margins, replan triggers.

A track (:class:`~splinecas.world.tracking.TrackEstimate`, or the exact state without
surveillance) becomes a predicted obstacle (:class:`~splinecas.obstacles.SphereObstacle`):

- **Path.** Straight at the estimated velocity, or, when the estimated turn rate is at least
  ``min_turn_rate_deg_s``, a coordinated turn at that rate until the heading has changed by
  ``turn_heading_change_deg`` (then straight on): a pilot turns onto a new heading, and a turn
  predicted for the whole horizon would bring the intruder back round in a circle. Without
  surveillance the turn rate is the exact velocity's rotation over the last
  ``exact_turn_window_s`` (what a tracker fed by perfect reports would find).
- **Margin.** ``margin_sigmas`` times the track's 1-sigma horizontal position error at the
  replan time, growing at ``margin_sigmas`` times its velocity error (m/s) with the
  prediction's age, capped at ``margin_cap_m`` (:class:`~splinecas.obstacles.ObstacleField`,
  module notes). The planner keeps ``radius + margin`` (plus its buffer) clear. Exact knowledge
  has no margin. In turbulence the aircraft's own recent distance from its plan (RMS over
  ``own_error_window_s``) times ``own_error_sigmas`` is added to every margin: the buffer must
  cover how far the aircraft can be blown off the plan it flies. An RMS below
  ``own_error_floor_m`` (calm air: centimetres) adds nothing; the planner's buffer covers it.
  It is capped at ``own_error_cap_m``: the margin makes the avoidance harder, a harder
  avoidance leaves the plan further in gusts, and without a cap the two fed each other (margins
  of 190-290 m, aircraft 500-700 m off track). In turbulence the margin is at least
  ``own_error_turbulence_m`` from the first replan: each replan starts at the aircraft's own
  position, so the RMS since the last replans measures only the drift of a few seconds, while
  the gusts keep moving the aircraft off every plan until the closest approach, tens of seconds
  later (400 ``wind8-moderate`` encounters, seed 12: with twice the RMS alone 6 lost
  separation and 14 came within 160 m of the intruder; with the 40 m floor 1 and 2).
  While the aircraft cannot follow its plans (a vertical gust held for 10-30 s with the thrust
  at a limit: the airspeed 3-5 m/s off the plans'), the margin also grows with the
  prediction's age at ``own_drift_gain`` times its drift beyond ``own_drift_floor_mps``
  (the drift: the mean of its ground velocity minus its plans' over ``own_drift_window_s``),
  by at most ``own_drift_cap_m``: each plan assumes the airspeed it asks for, and the
  aircraft reaches the closest approach as far from where the plans had it as that drift
  takes it. A tracking law that holds its plan keeps the mean velocity error near zero (in
  moderate gusts about 1-2 m/s over 10 s, mostly along the track), so this is the base
  margin in calm air and nearly so where the aircraft can follow (``docs/wind-drift.md``).
- **Intent.** An equipped aircraft (a ``traffic`` aircraft or the ownship, as seen by the
  others) is predicted along the plan it broadcasts (``predict_intent``), as ADS-B intent or
  ACAS coordination would tell it: the plan it made at its last replan before the current
  output step, sampled on its grid and extended straight at its end velocity past its
  horizon (:func:`predict_intent`). The plan starts where the aircraft was at its replan;
  the offset between where it is now (the track's estimate, or the truth without
  surveillance) and where its plan has it now is added, fading out exponentially with
  ``intent_offset_fade_s`` (the aircraft's tracking law pulls it back onto its plan). The
  margin is the track's (or the exact prediction's) margin at the epoch, growing at
  ``intent_margin_rate_mps`` up to ``intent_margin_cap_m``: the plan may change at the
  other's next replan. Before an aircraft has broadcast a plan (the first step) it is
  predicted as any other track.
- **Replan triggers** (``monitor_s``): between periodic replans the aircraft checks, every
  ``monitor_s``, the plan it flies against the latest prediction:
  if the plan's smallest margin outside ``radius + margin`` over the rest of the plan falls
  below ``replan_margin_m``, it replans at once (reason ``"conflict"``). A replan costs
  milliseconds; waiting up to ``replan_s`` for the next periodic one is what let a turn that
  began just after a replan go unseen.
- **Quiet skips** (``quiet_gap_m``): a periodic replan is skipped while nothing is near the
  plan: the plan flown keeps at least ``quiet_gap_m`` outside every zone and margin told over
  the rest of its horizon, it did so against what it was made from, the aircraft is within
  ``quiet_off_plan_m`` of its plan and no conflict under the rules is under way. Past the
  cost's reach a replan only gives the plan flown again (the penalties are below 1e-13); it
  costs milliseconds all the same, and many of an encounter's replans (before a far pass,
  after the closest approach, a dense airspace between conflicts) are such. The plan is
  renewed at least every ``quiet_max_age_s``, a pop-up or a conflict still replans at once,
  and the check runs at every periodic time, so an intruder turning towards the plan is seen
  as soon as before. Never in turbulence: there the replans from where the aircraft is are
  what keep it on its route (skipping them took the lateral error of a light-turbulence line
  from under 40 m to 76 m).

:data:`PRESETS` names the configurations of the ablation: ``baseline`` (the constant-velocity
filter, straight projections, no margin, no triggers: the planner as it was), each ingredient
alone, and ``full`` (the default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .._checks import real_number
from ..obstacles import SampledPath, SphereObstacle
from .tracking import TrackerSettings, TrackEstimate

__all__ = ["PRESETS", "PredictionSettings", "predict_exact", "predict_intent", "predict_track",
           "wrap_angle"]


@dataclass(frozen=True)
class PredictionSettings:
    """How tracks are turned into predicted obstacles and when the aircraft replans.

    Parameters
    ----------
    tracker : TrackerSettings
        The estimator's model bank (default: the IMM of constant velocity and +-3, +-6 deg/s
        turns).
    predict_turns : bool
        Predict an estimated turn as an arc (else every prediction is straight).
    min_turn_rate_deg_s : float
        Estimated turn rates below this are predicted straight, deg/s.
    turn_heading_change_deg : float
        A predicted turn lasts until the heading has changed by this much, deg.
    exact_turn_window_s : float
        Without surveillance, the turn rate is measured over this window, s.
    margin_sigmas : float
        Multiplier of the track's position and velocity sigmas in the margin (0: no margin).
    margin_cap_m : float
        The largest margin, m.
    own_error_sigmas : float
        Multiplier of the aircraft's own RMS distance from its plan, added to every margin in
        turbulence (0: none).
    own_error_window_s : float
        Window of that RMS, s.
    own_error_floor_m : float
        An RMS below this adds nothing, m.
    own_error_cap_m : float
        The largest margin for the aircraft's own error, m.
    own_error_turbulence_m : float
        In turbulence, the least margin for the aircraft's own error, m (0: none).
    own_drift_gain : float
        In turbulence, the margin's growth rate for the aircraft's own drift: this times the
        drift beyond ``own_drift_floor_mps`` (:meth:`own_margin_rate_mps`; 0: none).
    own_drift_window_s : float
        Window of the drift (the mean of the ground velocity minus the plan's), s.
    own_drift_floor_mps : float
        The part of the drift that adds nothing, m/s.
    own_drift_cap_m : float
        The most the drift adds to the own margin's cap, m.
    monitor_s : float or None
        Check the plan against the latest prediction this often, s (None: periodic and pop-up
        replans only).
    replan_margin_m : float
        Replan when the plan's predicted margin falls below this, m.
    predict_intent : bool
        Predict an equipped aircraft along the plan it broadcasts (module notes; else as any
        other track).
    intent_offset_fade_s : float
        Time constant over which the offset from the broadcast plan fades out, s.
    intent_margin_rate_mps, intent_margin_cap_m : float
        Growth rate (m/s) and cap (m) of the margin of an intent prediction.
    quiet_gap_m : float or None
        Skip a periodic replan while the plan flown, and the plan when it was made, keep at
        least this outside every zone and margin told (static and moving), m; None: replan
        every ``replan_s`` regardless. Far beyond the cost's reach (an obstacle's penalty is
        below 1e-13 about 60 m past the 20 m buffer), so a replan there would only give the
        plan flown again.
    quiet_max_age_s : float
        Replan at least this often even when quiet, s.
    quiet_off_plan_m : float
        Not quiet while the aircraft is farther than this from its plan, m (a replan from
        where it is would give another plan). Never quiet in turbulence (module notes).
    """

    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    predict_turns: bool = True
    min_turn_rate_deg_s: float = 0.75
    turn_heading_change_deg: float = 90.0
    exact_turn_window_s: float = 1.0
    margin_sigmas: float = 2.0
    margin_cap_m: float = 150.0
    own_error_sigmas: float = 2.0
    own_error_window_s: float = 20.0
    own_error_floor_m: float = 2.0
    own_error_cap_m: float = 40.0
    own_error_turbulence_m: float = 40.0
    own_drift_gain: float = 1.0
    own_drift_window_s: float = 10.0
    own_drift_floor_mps: float = 1.0
    own_drift_cap_m: float = 40.0
    monitor_s: float | None = 1.0
    replan_margin_m: float = 10.0
    predict_intent: bool = True
    intent_offset_fade_s: float = 5.0
    intent_margin_rate_mps: float = 0.5
    intent_margin_cap_m: float = 50.0
    quiet_gap_m: float | None = 250.0
    quiet_max_age_s: float = 10.0
    quiet_off_plan_m: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, TrackerSettings):
            raise ValueError(f"tracker: expected TrackerSettings, got "
                             f"{type(self.tracker).__name__}")
        for name in ("predict_turns", "predict_intent"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got "
                                 f"{getattr(self, name)!r}")
        real_number("intent_margin_rate_mps", self.intent_margin_rate_mps, non_negative=True)
        real_number("intent_margin_cap_m", self.intent_margin_cap_m, non_negative=True)
        real_number("intent_offset_fade_s", self.intent_offset_fade_s, positive=True)
        for name in ("min_turn_rate_deg_s", "margin_sigmas", "margin_cap_m",
                     "own_error_sigmas", "own_error_floor_m", "own_error_cap_m",
                     "own_error_turbulence_m", "replan_margin_m", "own_drift_gain",
                     "own_drift_floor_mps", "own_drift_cap_m"):
            real_number(name, getattr(self, name), non_negative=True)
        for name in ("turn_heading_change_deg", "exact_turn_window_s", "own_error_window_s",
                     "own_drift_window_s"):
            real_number(name, getattr(self, name), positive=True)
        if self.monitor_s is not None:
            real_number("monitor_s", self.monitor_s, positive=True)
        if self.quiet_gap_m is not None:
            real_number("quiet_gap_m", self.quiet_gap_m, non_negative=True)
        real_number("quiet_max_age_s", self.quiet_max_age_s, positive=True)
        real_number("quiet_off_plan_m", self.quiet_off_plan_m, non_negative=True)

    def own_margin_m(self, rms_error_m: float, turbulent: bool = False) -> float:
        """The margin for the aircraft's own RMS distance from its plan, m (module notes).

        Parameters
        ----------
        rms_error_m : float
            The aircraft's RMS distance from the plans it flew over ``own_error_window_s``, m.
        turbulent : bool
            Whether the air is turbulent (then at least ``own_error_turbulence_m``).

        Returns
        -------
        float
            The margin, m.
        """
        least = self.own_error_turbulence_m if turbulent else 0.0
        if rms_error_m < self.own_error_floor_m:
            return least
        return max(least, min(self.own_error_sigmas * rms_error_m, self.own_error_cap_m))

    def own_margin_rate_mps(self, drift_mps: float, turbulent: bool = False) -> float:
        """How fast the margin for the aircraft's own error grows with the prediction's age,
        m/s (module notes): in turbulence ``own_drift_gain`` times the aircraft's drift from
        the plans it flew beyond ``own_drift_floor_mps``; else 0.

        Parameters
        ----------
        drift_mps : float
            The norm of the aircraft's mean ground velocity minus its plans' over
            ``own_drift_window_s``, m/s.
        turbulent : bool
            Whether the air is turbulent (in calm or steady air: always 0).

        Returns
        -------
        float
            The growth rate, m/s.
        """
        if not turbulent or not drift_mps > self.own_drift_floor_mps:
            return 0.0
        return self.own_drift_gain * (drift_mps - self.own_drift_floor_mps)


PRESETS: dict[str, PredictionSettings] = {
    "baseline": PredictionSettings(TrackerSettings.constant_velocity(), predict_turns=False,
                                   margin_sigmas=0.0, own_error_sigmas=0.0,
                                   own_error_turbulence_m=0.0, own_drift_gain=0.0,
                                   monitor_s=None, predict_intent=False, quiet_gap_m=None),
}
_BASE = PRESETS["baseline"]
PRESETS.update({
    "estimator": replace(_BASE, tracker=TrackerSettings()),
    "margins": replace(_BASE, margin_sigmas=2.0, own_error_sigmas=2.0,
                       own_error_turbulence_m=40.0, own_drift_gain=1.0),
    "turns": replace(_BASE, tracker=TrackerSettings(), predict_turns=True),
    "triggers": replace(_BASE, monitor_s=1.0, quiet_gap_m=250.0),
    "full": PredictionSettings(),
})
"""Named configurations: ``baseline`` (the planner as it was), one ingredient each
(``estimator``: the IMM instead of the constant-velocity filter; ``margins``; ``turns``: the IMM
and turning predictions; ``triggers``: replans when the picture changes) and ``full``."""


def wrap_angle(angle_rad: float) -> float:
    """An angle wrapped to [-pi, pi), rad."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _turn(settings: PredictionSettings, rate_rps: float) -> tuple[float, float]:
    """(turn rate, turn duration) of the prediction for an estimated rate."""
    if not settings.predict_turns or abs(rate_rps) < math.radians(settings.min_turn_rate_deg_s):
        return 0.0, math.inf
    return rate_rps, math.radians(settings.turn_heading_change_deg) / abs(rate_rps)


def predict_track(estimate: TrackEstimate, radius_m: float, ident: str, appears_s: float,
                  settings: PredictionSettings, extra_margin_m: float = 0.0) -> SphereObstacle:
    """The predicted obstacle of a track (module notes).

    Parameters
    ----------
    estimate : TrackEstimate
        The track's estimate at the replan time (its ``t_s`` is the prediction's epoch).
    radius_m : float
        The protection radius, m.
    ident : str
        The obstacle's id.
    appears_s : float
        When it became known, s.
    settings : PredictionSettings
        The prediction.
    extra_margin_m : float, optional
        Added to the margin at the epoch (the aircraft's own tracking error), m.

    Returns
    -------
    SphereObstacle
    """
    rate, lasts = _turn(settings, estimate.turn_rate_rps)
    k = settings.margin_sigmas
    cov = estimate.covariance
    sigma_p = _horizontal_sigma(cov[:2, :2])
    sigma_v = _horizontal_sigma(cov[3:5, 3:5])
    return SphereObstacle(tuple(estimate.position_m), radius_m, tuple(estimate.velocity_mps),
                          min(appears_s, estimate.t_s), ident, estimate.t_s, rate, lasts,
                          k * sigma_p + extra_margin_m, k * sigma_v,
                          max(settings.margin_cap_m, extra_margin_m))


def predict_exact(position_m: NDArray[np.float64], velocity_mps: NDArray[np.float64],
                  earlier_velocity_mps: NDArray[np.float64] | None, t_s: float, radius_m: float,
                  ident: str, appears_s: float, settings: PredictionSettings,
                  extra_margin_m: float = 0.0) -> SphereObstacle:
    """The predicted obstacle of an exactly known moving target (no surveillance).

    Parameters
    ----------
    position_m, velocity_mps : ndarray, shape (3,)
        The true position (m) and velocity (m/s) at ``t_s``.
    earlier_velocity_mps : ndarray, shape (3,) or None
        The true velocity ``settings.exact_turn_window_s`` earlier (None: not known, straight).
    t_s : float
        The time, s (the prediction's epoch).
    radius_m, ident, appears_s, settings, extra_margin_m
        As :func:`predict_track`.

    Returns
    -------
    SphereObstacle
    """
    rate = 0.0
    if earlier_velocity_mps is not None:
        a = math.atan2(earlier_velocity_mps[1], earlier_velocity_mps[0])
        b = math.atan2(velocity_mps[1], velocity_mps[0])
        if math.hypot(velocity_mps[0], velocity_mps[1]) > 1e-6:
            rate = wrap_angle(b - a) / settings.exact_turn_window_s
    rate, lasts = _turn(settings, rate)
    return SphereObstacle(tuple(position_m), radius_m, tuple(velocity_mps), min(appears_s, t_s),
                          ident, t_s, rate, lasts, extra_margin_m, 0.0,
                          max(extra_margin_m, 0.0))


def predict_intent(plan: SampledPath, t_s: float, position_m: NDArray[np.float64],
                   margin_m: float, radius_m: float, ident: str, appears_s: float,
                   settings: PredictionSettings) -> SphereObstacle:
    """The predicted obstacle of an equipped aircraft along its broadcast plan (module notes).

    Parameters
    ----------
    plan : SampledPath
        The plan's positions on its grid (no offset).
    t_s : float
        The time, s (the prediction's epoch).
    position_m : ndarray, shape (3,)
        Where the aircraft is at ``t_s`` (the track's estimate, or the truth), m.
    margin_m : float
        The margin at the epoch (the track's, plus the ownship's own error), m.
    radius_m, ident, appears_s, settings
        As :func:`predict_track`.

    Returns
    -------
    SphereObstacle
        With the plan's :class:`~splinecas.obstacles.SampledPath` plus the offset of
        ``position_m`` from the plan at ``t_s``, fading out with
        ``settings.intent_offset_fade_s``.
    """
    here, ahead = plan.at([t_s, t_s + plan.step_s])
    pos = np.asarray(position_m, dtype=float)
    path = plan.with_offset(pos - here, t_s, settings.intent_offset_fade_s)
    return SphereObstacle(tuple(pos), radius_m, tuple((ahead - here) / plan.step_s),
                          min(appears_s, t_s), ident, t_s, 0.0, math.inf, margin_m,
                          settings.intent_margin_rate_mps,
                          max(settings.intent_margin_cap_m, margin_m), path)


def _horizontal_sigma(block: NDArray[np.float64]) -> float:
    """Square root of the largest eigenvalue of a symmetric 2 x 2 covariance block."""
    a, b, d = float(block[0, 0]), 0.5 * float(block[0, 1] + block[1, 0]), float(block[1, 1])
    top = 0.5 * (a + d) + math.sqrt(max(0.25 * (a - d) ** 2 + b * b, 0.0))
    return math.sqrt(max(top, 0.0))
