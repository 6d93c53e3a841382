"""What an avoidance method sees and says, and the simple methods: none and the geometric floor.

A method of the peer loop (:mod:`splinecas.compare.loop`) is called every ``decision_s`` with
the ownship's navigation state (position and ground velocity as ``[x, y, z, flight path over
the ground, track, ground speed]``; in calm air the aircraft state itself) and what it has been
told about the intruders, and returns a :class:`Command` (a track, ground speed and vertical
speed to hold) or ``None`` (no resolution: fly the route). The loop's autopilot turns the
command into bank, thrust and load factor, correcting for the wind it estimates.

Frame: ``x, y, z`` in m with ``z`` up; heading ``chi`` from +x towards +y, so +y is on the
*left* of an aircraft heading +x and a right turn makes ``chi`` decrease (negative bank).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AvoidanceMethod",
    "Command",
    "GeometricAvoidance",
    "NoAvoidance",
    "Observation",
    "closest_approach_linear",
]


@dataclass(frozen=True)
class Observation:
    """What the ownship is told about one intruder or obstacle at a decision time.

    Parameters
    ----------
    id : str
        Identifier of the intruder.
    position_m : ndarray, shape (3,)
        Position of its centre, m.
    velocity_mps : ndarray, shape (3,)
        Its ground velocity, m/s.
    radius_m : float
        Radius of the protection zone the ownship must stay outside, m.
    """

    id: str
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    radius_m: float


@dataclass(frozen=True)
class Command:
    """A resolution: what the autopilot should hold.

    Parameters
    ----------
    heading_rad : float
        Track (course over the ground) to hold, rad, from +x towards +y.
    speed_mps : float
        Ground speed to hold, m/s.
    vertical_speed_mps : float
        Vertical speed to hold, m/s (positive up).
    altitude_m : float or None
        Altitude at which to level off (None: hold the vertical speed).
    """

    heading_rad: float
    speed_mps: float
    vertical_speed_mps: float = 0.0
    altitude_m: float | None = None


class AvoidanceMethod(Protocol):
    """The interface of a peer: one instance per encounter (it may keep state).

    ``decide(t_s, own_state, intruders, wind_mps=None)`` receives the time (s), the ownship's
    navigation state ``[x, y, z, gamma, chi, V]`` (m, rad, m/s; ground-relative angles and
    speed), a sequence of :class:`Observation` and, in wind, the ownship's wind estimate (3,),
    m/s (None in calm air); it returns a :class:`Command`, or ``None`` to fly the route.
    """

    name: str

    def decide(self, t_s: float, own_state: NDArray[np.float64],
               intruders: Sequence[Observation],
               wind_mps: NDArray[np.float64] | None = None) -> Command | None:
        """The command to hold until the next decision (None: follow the route)."""
        ...


def own_velocity(state: NDArray[np.float64]) -> NDArray[np.float64]:
    """Earth-axis velocity (3,) of a state ``[x, y, z, gamma, chi, V]``, m/s (the ground
    velocity of a navigation state; the air velocity of an aircraft state)."""
    g, c, v = float(state[3]), float(state[4]), float(state[5])
    return np.array([v * math.cos(g) * math.cos(c), v * math.cos(g) * math.sin(c),
                     v * math.sin(g)])


def closest_approach_linear(rel_position_m: NDArray[np.float64],
                            rel_velocity_mps: NDArray[np.float64]) -> tuple[float, float]:
    """Time and distance of the closest approach of two straight constant-velocity tracks.

    Parameters
    ----------
    rel_position_m : ndarray, shape (3,)
        Intruder minus ownship position now, m.
    rel_velocity_mps : ndarray, shape (3,)
        Intruder minus ownship velocity, m/s.

    Returns
    -------
    tcpa_s : float
        Time to the closest approach, s (negative: it is past; 0 without relative motion).
    dcpa_m : float
        Distance then, m.
    """
    w2 = float(rel_velocity_mps @ rel_velocity_mps)
    tcpa = 0.0 if w2 == 0.0 else -float(rel_position_m @ rel_velocity_mps) / w2
    return tcpa, float(np.linalg.norm(rel_position_m + rel_velocity_mps * tcpa))


class NoAvoidance:
    """No avoidance: always fly the route."""

    name = "none"

    def decide(self, t_s: float, own_state: NDArray[np.float64],
               intruders: Sequence[Observation],
               wind_mps: NDArray[np.float64] | None = None) -> Command | None:
        """Always None (fly the route)."""
        return None


@dataclass
class GeometricAvoidance:
    """The floor: turn right at the bank limit while a conflict is predicted, then go back.

    Every decision, each intruder's closest approach is predicted with both tracks straight
    (:func:`closest_approach_linear`). A *conflict* is a closest approach within
    ``lookahead_s`` that passes closer than ``margin * radius_m`` (or the ownship already
    inside ``margin * radius_m``). While there is one, the method commands a heading 90 deg
    right of the current one, which makes the autopilot hold the bank limit (a right turn at
    a fixed bank, 30 deg for the Aerosonde); when there is none any more it holds the heading
    reached until every intruder it turned for is past its closest approach, then returns to
    the route. Speed and altitude are held.

    Parameters
    ----------
    lookahead_s : float
        Time to closest approach below which a conflict is resolved, s.
    margin : float
        Factor on the zone radius that defines a conflict.
    name : str
        Row name.
    """

    lookahead_s: float = 30.0
    margin: float = 1.2
    name: str = "geometric"
    _mode: str = field(default="route", init=False, repr=False)
    _hold: Command | None = field(default=None, init=False, repr=False)
    _threats: set[str] = field(default_factory=set, init=False, repr=False)

    def decide(self, t_s: float, own_state: NDArray[np.float64],
               intruders: Sequence[Observation],
               wind_mps: NDArray[np.float64] | None = None) -> Command | None:
        """Turn right while in conflict, hold until past closest approach, then the route
        (the geometry is over the ground: ``wind_mps`` is not needed)."""
        v_own = own_velocity(own_state)
        chi, speed = float(own_state[4]), float(own_state[5])
        in_conflict = False
        diverging = {}
        for ob in intruders:
            rel = np.asarray(ob.position_m, dtype=float) - own_state[:3]
            w = np.asarray(ob.velocity_mps, dtype=float) - v_own
            tcpa, dcpa = closest_approach_linear(rel, w)
            zone = self.margin * ob.radius_m
            diverging[ob.id] = tcpa <= 0.0 and float(np.linalg.norm(rel)) > zone
            if float(np.linalg.norm(rel)) < zone or (0.0 < tcpa < self.lookahead_s
                                                     and dcpa < zone):
                in_conflict = True
                self._threats.add(ob.id)
        if in_conflict:
            self._mode = "turn"
            self._hold = None
            return Command(chi - 0.5 * math.pi, speed, 0.0, float(own_state[2]))
        if self._mode == "turn":
            self._mode = "hold"
            self._hold = Command(chi, speed, 0.0, float(own_state[2]))
        if self._mode == "hold":
            if all(diverging.get(i, True) for i in self._threats):
                self._mode, self._hold = "route", None
                self._threats.clear()
                return None
            return self._hold
        return None
