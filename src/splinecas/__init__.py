"""splinecas: real-time collision avoidance for fixed-wing UAVs with B-spline velocity profiles.

The public API::

    from splinecas import load_scenario, simulate, Planner
    result = simulate(load_scenario("paper-b"))
"""

from .aircraft import AircraftLimits, AircraftParams, aerosonde, get_preset
from .cost import CostConfig
from .obstacles import ObstacleField, SphereObstacle
from .planner import Plan, Planner, PlannerConfig, PlanStatus
from .reference import LineReference, Reference, WaypointReference
from .scenario import Scenario, ScenarioError, builtin_scenario_names, load_scenario
from .simulation import SimulationResult, TrackingGains, simulate

__version__ = "0.1.0"

__all__ = [
    "AircraftLimits",
    "AircraftParams",
    "CostConfig",
    "LineReference",
    "ObstacleField",
    "Plan",
    "PlanStatus",
    "Planner",
    "PlannerConfig",
    "Reference",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "SphereObstacle",
    "TrackingGains",
    "WaypointReference",
    "aerosonde",
    "builtin_scenario_names",
    "get_preset",
    "load_scenario",
    "simulate",
]
