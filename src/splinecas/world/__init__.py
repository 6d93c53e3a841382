"""The world as it is: true motion, surveillance, tracks, wind and traffic (``docs/world.md``).

- :mod:`~splinecas.world.motion`: :class:`IntruderMotion` (manoeuvre segments) and
  :class:`RecordedTrack` (``track_csv``), the truth;
- :mod:`~splinecas.world.surveillance`: :class:`Surveillance`, what an aircraft is told;
- :mod:`~splinecas.world.tracking`: :class:`Tracker`, the constant-velocity Kalman baseline;
- :mod:`~splinecas.world.wind`: :class:`WindField`, steady wind plus Dryden turbulence;
- :mod:`~splinecas.world.traffic`: :class:`TrafficAircraft`, other equipped aircraft.

Nothing here reads scenario files or draws; every random draw comes from a
``numpy.random.Generator`` passed in.
"""

from .motion import IntruderMotion, Manoeuvre, Motion, RecordedTrack, read_track_csv
from .surveillance import Report, ReportLog, Surveillance, SurveillanceSettings
from .tracking import Tracker, TrackEstimate
from .traffic import TrafficAircraft, pair_radius_m
from .wind import DrydenTurbulence, WindField, WindSettings, dryden_parameters, dryden_psd

__all__ = [
    "DrydenTurbulence",
    "IntruderMotion",
    "Manoeuvre",
    "Motion",
    "RecordedTrack",
    "Report",
    "ReportLog",
    "Surveillance",
    "SurveillanceSettings",
    "TrackEstimate",
    "Tracker",
    "TrafficAircraft",
    "WindField",
    "WindSettings",
    "dryden_parameters",
    "dryden_psd",
    "pair_radius_m",
    "read_track_csv",
]
