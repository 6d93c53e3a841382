"""splinecas: real-time collision avoidance for fixed-wing UAVs with B-spline velocity profiles.

The public API::

    from splinecas import load_scenario, simulate, Planner
    result = simulate(load_scenario("paper-b"))

Importing the package imports none of its modules: each name below is imported on first use
(so that ``import splinecas.aircraft`` or the command line loads only what it needs).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {  # name: the module that defines it
    "AircraftLimits": "aircraft",
    "AircraftParams": "aircraft",
    "aerosonde": "aircraft",
    "get_preset": "aircraft",
    "CostConfig": "cost",
    "ObstacleField": "obstacles",
    "SphereObstacle": "obstacles",
    "Plan": "planner",
    "SafetyRank": "planner",
    "SolveStage": "planner",
    "Planner": "planner",
    "PlannerConfig": "planner",
    "PlanStatus": "planner",
    "LineReference": "reference",
    "Reference": "reference",
    "WaypointReference": "reference",
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "ScenarioWarning": "scenario",
    "builtin_scenario_names": "scenario",
    "load_scenario": "scenario",
    "scenario_warnings": "scenario",
    "ReplanRecord": "simulation",
    "SimulationResult": "simulation",
    "TrackingGains": "simulation",
    "simulate": "simulation",
}

__all__ = sorted(_EXPORTS)

def __getattr__(name: str) -> Any:
    """Import an exported name (or a submodule) on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is not None:
        value = getattr(importlib.import_module(f".{module}", __name__), name)
        globals()[name] = value  # later look-ups do not come here
        return value
    if importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
