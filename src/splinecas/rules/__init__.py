"""Rules of the air (SERA.3210, 14 CFR 91.113): classification, decisions, compliance.

- :mod:`~splinecas.rules.classify`: the class of each encounter (head-on, converging from the
  right or left, overtaking, overtaken; same level or not), with hysteresis and a latch per
  intruder (:class:`ConflictClassifier`), and the decision it implies (:func:`decide`): give
  way or stand on, the side of passing, the stand-on's last resort.
- :mod:`~splinecas.rules.compliance`: from flown trajectories, the side passed and whether it
  obeyed the rule decided at detection (:func:`assess_compliance`).
- :mod:`~splinecas.rules.shaping`: a prototype of how the planner gives way on the rule's
  side (a side-of-passing cost term with its gradient, a seed filter).

See ``docs/rules.md``.
"""

from .classify import (
    ConflictClassifier,
    Encounter,
    EncounterClass,
    Role,
    RuleDecision,
    RulesConfig,
    Side,
    classify_encounter,
    decide,
)
from .compliance import (
    ComplianceResult,
    PassingSide,
    assess_compliance,
    assess_run,
    passing_side,
)
from .geometry import closest_approach, time_to_loss_s
from .manoeuvre import lateral_offset_m, wrong_way_excursion_m
from .shaping import (
    active_until,
    compliant_seed_mask,
    plan_time_to_loss_s,
    seed_sides,
    side_curvature,
    side_directions,
    side_penalty,
    start_allowance_m,
)

__all__ = [
    "ComplianceResult",
    "ConflictClassifier",
    "Encounter",
    "EncounterClass",
    "PassingSide",
    "Role",
    "RuleDecision",
    "RulesConfig",
    "Side",
    "active_until",
    "assess_compliance",
    "assess_run",
    "classify_encounter",
    "closest_approach",
    "compliant_seed_mask",
    "decide",
    "lateral_offset_m",
    "passing_side",
    "plan_time_to_loss_s",
    "seed_sides",
    "side_curvature",
    "side_directions",
    "side_penalty",
    "start_allowance_m",
    "time_to_loss_s",
    "wrong_way_excursion_m",
]
