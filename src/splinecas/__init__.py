"""splinecas: real-time collision avoidance for fixed-wing UAVs with B-spline velocity profiles."""

__version__ = "0.1.0"
