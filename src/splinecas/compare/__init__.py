"""Side-by-side comparison of avoidance methods on the same encounters (``splinecas compare``).

- :mod:`.methods`: what a method sees (:class:`Observation`) and says (:class:`Command`), the
  :class:`AvoidanceMethod` interface, no avoidance and the geometric floor.
- :mod:`.loop`: the peer loop (truth -> observations -> method -> autopilot -> aircraft).
- :mod:`.bluesky_peers`: BlueSky's own conflict detection and resolution (MVP, Eby, SSD).
- :mod:`.run`: fly an encounter set with several methods, rows and the summary table.
- :mod:`.plotting`: the figures.
- :mod:`.cli`: the ``compare`` subcommand.
"""

from .loop import Autopilot, PeerRun, RouteGuidance, WorldObserver, fly_batch
from .methods import (
    AvoidanceMethod,
    Command,
    GeometricAvoidance,
    NoAvoidance,
    Observation,
    closest_approach_linear,
)

__all__ = [
    "Autopilot",
    "AvoidanceMethod",
    "Command",
    "GeometricAvoidance",
    "NoAvoidance",
    "Observation",
    "PeerRun",
    "RouteGuidance",
    "WorldObserver",
    "closest_approach_linear",
    "fly_batch",
]
