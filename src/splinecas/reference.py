"""The global (reference) trajectory the aircraft must follow and return to.

A reference is a geometric path flown at constant speed ``speed_mps``. Its arc length from the
start is ``s = speed_mps * t``: at ``t = 0`` the reference is at its start, and for ``t < 0``
and beyond the end of the defined path it continues straight along the first and the last
direction. Frame: ``x, y`` horizontal, ``z`` altitude (positive up), metres; headings are
measured from the +x axis towards the +y axis.

Two kinds exist (the ``kind: line`` and ``kind: waypoints`` references of the scenario format):

- :class:`LineReference`: a straight line at constant heading and flight-path angle.
- :class:`WaypointReference`: a 3-D polyline whose interior corners are blended by circular
  fillets. The fillet at a corner with turn angle ``delta`` (the angle between the incoming and
  the outgoing direction) has radius ``R``, lies in the plane of the two segments, is tangent to
  both, and starts and ends at the *tangent length* ``T = R tan(delta / 2)`` from the corner.
  Velocity is therefore continuous, with acceleration ``speed^2 / R`` towards the arc centre on
  an arc and zero on a straight part.

  **Fillets that do not fit are shrunk.** The tangent length of a corner may use at most half of
  a neighbouring segment (the whole of it when that segment is the first or the last one, which
  only has a fillet at one end). When ``turn_radius_m tan(delta / 2)`` exceeds that, the corner
  gets the largest radius that fits, ``R = T_max / tan(delta / 2)``; the radii actually used are
  in :attr:`WaypointReference.turn_radii_m`. Corners whose segments are collinear (turn angle
  below ``1e-8`` rad) get no arc.

Distances to the path (:meth:`Reference.cross_track_m`) are not time-indexed: they are to the
nearest point of the geometric path, which extends infinitely straight beyond both ends. The
along-track position (:meth:`Reference.along_track_m`) is the arc length of that nearest point,
negative before the start; when several parts of the path are equally near, the one with the
smallest arc length is used.

All evaluations are vectorised over the points (NumPy, no Python loop over points); the path
pieces (lines and arcs) are precomputed once, as read-only arrays, at construction.
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import all_finite, checked_points, checked_times, real_array

__all__ = ["MAX_SEGMENT_SLOPE_RAD", "DelayedReference", "LineReference", "PacedReference",
           "Reference", "WaypointReference", "paced_ground_speed_mps", "scheduled_reference",
           "slipped_delay_s"]

MAX_SEGMENT_SLOPE_RAD = math.radians(60.0)
"""Steepest climb or descent a waypoint segment (or fillet) may have, rad (60 deg)."""

_COLLINEAR_RAD = 1e-8      # corners turning less than this get no fillet
_REVERSAL_RAD = 1e-6       # corners turning more than pi minus this are rejected
_MIN_SEGMENT_M = 1e-6      # consecutive waypoints closer than this are duplicates


# --------------------------------------------------------------------------------------------
# validation helpers (public boundary only)

def _finite_real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _positive_real(name: str, value: Any) -> float:
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not math.isfinite(value) or not value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return float(value)


def _samples_problem(out: Any, t: NDArray[np.float64]) -> str | None:
    """What is wrong with a ``sample`` result at times ``t`` (as ``expected ...``), or None."""
    n = t.size
    if not isinstance(out, tuple) or len(out) != 3:
        return f"a tuple (pos_m, vel_mps, acc_mps2), got {type(out).__name__}"
    for name, value in zip(("pos_m", "vel_mps", "acc_mps2"), out, strict=True):
        arr = np.asarray(value)
        if arr.shape != (n, 3) or arr.dtype.kind not in "iuf":
            return f"{name} of shape ({n}, 3) for {n} times, got {arr.dtype} shape {arr.shape}"
        if not all_finite(arr):
            bad = ~np.isfinite(arr).all(axis=1)
            k = int(np.argmax(bad))
            return (f"finite {name}, got {int(np.count_nonzero(bad))} non-finite rows, the "
                    f"first {arr[k].tolist()!r} at t = {t[k]:g} s")
    return None


def _readonly(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    """A read-only float copy of ``arr`` (a copy: the caller's own array stays writable)."""
    arr = np.array(arr, dtype=float, order="C")
    arr.setflags(write=False)
    return arr


def _angles_from_velocity(vel: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Heading ``atan2(vy, vx)`` and flight-path angle ``asin(vz / V)``, rad."""
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    # atan2(vz, V_h) equals asin(vz / V) and stays accurate near +-90 deg.
    flight_path = np.arctan2(vel[:, 2], np.hypot(vel[:, 0], vel[:, 1]))
    return heading, flight_path


def _like_input(t_s: ArrayLike, values: NDArray[np.float64]) -> float | NDArray[np.float64]:
    return float(values[0]) if np.ndim(t_s) == 0 else values


# --------------------------------------------------------------------------------------------
# abstract base

class Reference(abc.ABC):
    """A global trajectory: a geometric path flown at the constant speed :attr:`speed_mps`.

    Subclasses implement :meth:`sample`, :meth:`cross_track_m`, :meth:`along_track_m` and
    :attr:`length_m`; the other methods derive from them.
    """

    speed_mps: float
    """Constant speed along the path, m/s."""

    @property
    @abc.abstractmethod
    def length_m(self) -> float:
        """Length of the defined path from its start to its end, m."""

    @abc.abstractmethod
    def sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
        """Position, velocity and acceleration of the reference at times ``t_s``.

        Parameters
        ----------
        t_s : array_like, shape (N,) or scalar
            Times, s. Any real time: before 0 and beyond the end the reference continues
            straight along the first and the last direction.

        Returns
        -------
        pos_m : ndarray, shape (N, 3)
            Positions, m.
        vel_mps : ndarray, shape (N, 3)
            Velocities, m/s (magnitude ``speed_mps``).
        acc_mps2 : ndarray, shape (N, 3)
            Accelerations, m/s^2.
        """

    @abc.abstractmethod
    def cross_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to the nearest point of the path, m.

        Parameters
        ----------
        points_m : array_like, shape (N, 3) or (3,)
            Points, m.

        Returns
        -------
        ndarray, shape (N,)
            Distances, m, to the geometric path (extended straight beyond both ends).
        """

    @abc.abstractmethod
    def along_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Arc length, from the start, of the path point nearest to each point.

        Parameters
        ----------
        points_m : array_like, shape (N, 3) or (3,)
            Points, m.

        Returns
        -------
        ndarray, shape (N,)
            Arc lengths, m (negative before the start, above :attr:`length_m` after the end).
        """

    def along_track_lag_m(self, points_m: ArrayLike, t_s: ArrayLike) -> NDArray[np.float64]:
        """How far behind the reference's own position at time ``t_s`` each point is.

        Parameters
        ----------
        points_m : array_like, shape (N, 3) or (3,)
            Aircraft positions, m.
        t_s : array_like, shape (N,) or scalar
            Time of each position, s.

        Returns
        -------
        ndarray, shape (N,)
            ``speed_mps * t_s - along_track_m(points_m)``, m: positive when the point is behind.
        """
        pts, t = checked_points(points_m), real_array("t_s", t_s, "finite times (s)")
        if t.ndim > 1 or (t.ndim == 1 and t.size != len(pts)):
            raise ValueError(f"t_s: expected one time or one per point ({len(pts)}), got shape "
                             f"{t.shape}")
        return self.speed_mps * t - self.along_track_m(pts)

    def local_lag_m(self, points_m: ArrayLike, t_s: ArrayLike) -> NDArray[np.float64]:
        """How far behind the reference's position at ``t_s`` each point is, along its tangent.

        The distance from each point to the reference's own position at its time, projected
        on the reference's direction of flight there: ``(p_ref(t) - p) . v_ref(t) / |v_ref|``.
        Unlike :meth:`along_track_lag_m` it never projects onto a far part of the path (on a
        route that repeats a circuit, the nearest point can be on another lap): it is measured
        where the reference is. On a straight line the two are equal.

        Parameters
        ----------
        points_m : array_like, shape (N, 3) or (3,)
            Aircraft positions, m.
        t_s : array_like, shape (N,) or scalar
            Time of each position, s.

        Returns
        -------
        ndarray, shape (N,)
            Lags, m: positive when the point is behind, negative ahead.
        """
        pts, t = checked_points(points_m), checked_times(t_s)
        if t.size not in (1, len(pts)):
            raise ValueError(f"t_s: expected one time or one per point ({len(pts)}), got "
                             f"{t.size}")
        t = np.broadcast_to(t, (len(pts),))
        pos, vel, _ = self.sample(t)
        return np.einsum("ij,ij->i", pos - pts, vel) / self.speed_mps

    def heading_rad(self, t_s: ArrayLike) -> float | NDArray[np.float64]:
        """Heading of the reference velocity, ``atan2(vy, vx)``, rad in (-pi, pi].

        Parameters
        ----------
        t_s : array_like, shape (N,) or scalar
            Times, s.

        Returns
        -------
        float or ndarray, shape (N,)
            A float for a scalar ``t_s``.
        """
        _, vel, _ = self.sample(t_s)
        return _like_input(t_s, _angles_from_velocity(vel)[0])

    def flight_path_rad(self, t_s: ArrayLike) -> float | NDArray[np.float64]:
        """Flight-path angle of the reference velocity, ``asin(vz / V)``, rad.

        Parameters
        ----------
        t_s : array_like, shape (N,) or scalar
            Times, s.

        Returns
        -------
        float or ndarray, shape (N,)
            A float for a scalar ``t_s``.
        """
        _, vel, _ = self.sample(t_s)
        return _like_input(t_s, _angles_from_velocity(vel)[1])

    def _samples_by_construction(self) -> bool:
        """Whether :meth:`sample` gives finite float (N, 3) arrays for finite times by
        construction (the package's own references, not a subclass of them), so that
        :meth:`checked_sample` need not test them (about 10 us of each replan)."""
        return False

    @final
    def checked_sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                      NDArray[np.float64]]:
        """:meth:`sample` with its result checked, for a reference defined outside the package.

        A subclass's :meth:`sample` that returns NaN or arrays of the wrong shape would
        otherwise reach the planner's cost as NaN (an all-NaN plan) or fail deep inside it.
        Not to be overridden. The check costs a few microseconds for 500 times on top of
        :meth:`sample` itself.

        Parameters
        ----------
        t_s : array_like, shape (N,) or scalar
            Times, s (finite).

        Returns
        -------
        pos_m, vel_mps, acc_mps2 : ndarray, shape (N, 3)
            As :meth:`sample`, checked to be finite numbers of that shape, as float arrays
            (a float array :meth:`sample` gave is returned as it is).

        Raises
        ------
        ValueError
            ``t_s: ...`` for times that are not finite numbers; ``reference: ...`` naming the
            subclass when its result is not three finite (N, 3) arrays.
        """
        t = checked_times(t_s)
        if self._samples_by_construction():
            return self.sample(t)
        out = self.sample(t)
        if problem := _samples_problem(out, t):
            raise ValueError(f"reference: {type(self).__name__}.sample: expected {problem}")
        pos, vel, acc = (np.asarray(v, dtype=np.float64) for v in out)
        return pos, vel, acc


# --------------------------------------------------------------------------------------------
# straight line

@dataclass(frozen=True, init=False, repr=False)
class LineReference(Reference):
    """A straight line flown at constant speed.

    Parameters
    ----------
    start_m : array_like, shape (3,)
        Position at t = 0 s, m.
    heading_rad : float
        Heading, from the +x axis towards the +y axis, rad.
    speed_mps : float
        Speed along the line, m/s (positive).
    flight_path_rad : float, optional
        Flight-path (climb) angle, rad, with ``|flight_path_rad| < pi/2`` (default 0: level).

    Attributes
    ----------
    start_m : tuple of 3 floats
        Position at t = 0 s, m.
    line_heading_rad : float
        The ``heading_rad`` given, rad (not wrapped). It is stored under this name because
        :meth:`Reference.heading_rad` is the method giving the heading at a time.
    speed_mps : float
        Speed, m/s.
    line_flight_path_rad : float
        The ``flight_path_rad`` given, rad (see ``line_heading_rad`` for the name).

    Notes
    -----
    The position is ``start_m + speed_mps * t * (cos g cos h, cos g sin h, sin g)``. The line
    has no end: :attr:`length_m` is ``inf``.
    """

    start_m: tuple[float, float, float]
    line_heading_rad: float
    speed_mps: float
    line_flight_path_rad: float
    _direction: NDArray[np.float64] = field(compare=False)
    _start: NDArray[np.float64] = field(compare=False)

    def __init__(self, start_m: ArrayLike, heading_rad: float, speed_mps: float,
                 flight_path_rad: float = 0.0) -> None:
        start = np.asarray(start_m, dtype=float) if _is_numeric(start_m) else None
        if start is None or start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"start_m: expected 3 finite numbers, got {start_m!r}")
        heading = _finite_real("heading_rad", heading_rad)
        speed = _positive_real("speed_mps", speed_mps)
        gamma = _finite_real("flight_path_rad", flight_path_rad)
        if not abs(gamma) < math.pi / 2:
            raise ValueError(f"flight_path_rad: expected |flight_path_rad| < pi/2 (a fixed-wing "
                             f"aircraft cannot fly vertically), got {flight_path_rad!r}")
        object.__setattr__(self, "start_m", tuple(float(v) for v in start))
        object.__setattr__(self, "line_heading_rad", heading)
        object.__setattr__(self, "speed_mps", speed)
        object.__setattr__(self, "line_flight_path_rad", gamma)
        direction = np.array([math.cos(gamma) * math.cos(heading),
                              math.cos(gamma) * math.sin(heading), math.sin(gamma)])
        object.__setattr__(self, "_direction", _readonly(direction))
        object.__setattr__(self, "_start", _readonly(start))

    def __repr__(self) -> str:
        return (f"LineReference(start_m={self.start_m!r}, heading_rad={self.line_heading_rad!r}, "
                f"speed_mps={self.speed_mps!r}, flight_path_rad={self.line_flight_path_rad!r})")

    @property
    def length_m(self) -> float:
        """``inf``: a line reference has no end, m."""
        return math.inf

    @property
    def direction(self) -> NDArray[np.float64]:
        """Unit direction of flight, shape (3,) (read-only)."""
        return self._direction

    def _samples_by_construction(self) -> bool:
        """(See :meth:`Reference._samples_by_construction`.)"""
        return type(self) is LineReference

    def sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
        """Position, velocity and acceleration at times ``t_s`` (see :meth:`Reference.sample`)."""
        s = self.speed_mps * checked_times(t_s)
        pos = self._start + s[:, None] * self._direction
        vel = np.empty_like(pos)
        vel[:] = self.speed_mps * self._direction
        return pos, vel, np.zeros_like(pos)

    def along_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Signed distance along the line from the start (see :meth:`Reference.along_track_m`)."""
        rel = checked_points(points_m) - self._start
        return rel @ self._direction

    def cross_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Distance to the (infinite) line, m (see :meth:`Reference.cross_track_m`)."""
        rel = checked_points(points_m) - self._start
        perp = rel - (rel @ self._direction)[:, None] * self._direction
        return np.sqrt(np.einsum("ij,ij->i", perp, perp))


def _is_numeric(value: Any) -> bool:
    """True when ``value`` converts to a float array (strings and objects do not)."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        return False
    return arr.dtype.kind in "iuf"


# --------------------------------------------------------------------------------------------
# waypoints with circular fillets

@dataclass(frozen=True, eq=False)
class _Pieces:
    """The path as P pieces (straight lines and circular arcs), in order of arc length.

    Every piece is written as ``p(sigma) = p0 + b(sigma) u + a(sigma) n`` for the local arc
    length ``sigma`` from the piece start, with ``b = R sin(k sigma) + line * sigma`` and
    ``a = R (1 - cos(k sigma))``: a line has ``k = R = 0, line = 1`` and an arc has
    ``k = 1/R, line = 0``; ``u`` is the unit tangent at the piece start and ``n`` the unit normal
    towards the arc centre (zero for lines).
    """

    s0: NDArray[np.float64]        # (P,) arc length at the piece start, m
    p0: NDArray[np.float64]        # (P, 3) piece start, m
    u: NDArray[np.float64]         # (P, 3) unit tangent at the start
    n: NDArray[np.float64]         # (P, 3) unit normal towards the centre (0 for lines)
    k: NDArray[np.float64]         # (P,) curvature, 1/m
    r: NDArray[np.float64]         # (P,) radius, m (0 for lines)
    line: NDArray[np.float64]      # (P,) 1.0 for lines, 0.0 for arcs
    # cross-track groups
    line_idx: NDArray[np.intp]     # (PL,) piece index of each line
    line_lo: NDArray[np.float64]   # (PL,) local arc-length range (-inf for the first piece)
    line_hi: NDArray[np.float64]   # (PL,) (+inf for the last piece)
    arc_idx: NDArray[np.intp]      # (PA,) piece index of each arc
    arc_c: NDArray[np.float64]     # (PA, 3) centre, m
    arc_e: NDArray[np.float64]     # (PA, 3, 3) rows: centre->start, tangent at start, normal
    arc_r: NDArray[np.float64]     # (PA,) radius, m
    arc_theta: NDArray[np.float64]  # (PA,) swept angle (the corner's turn angle), rad
    length_m: float


def _validate_points(points_m: Any) -> NDArray[np.float64]:
    pts = np.asarray(points_m, dtype=float) if _is_numeric(points_m) else None
    if pts is None or pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        shape = "a non-numeric value" if pts is None else f"shape {pts.shape}"
        raise ValueError(f"points_m: expected an (M, 3) array of waypoints with M >= 2, "
                         f"got {shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points_m: expected finite numbers, got a NaN or infinite coordinate")
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    for i in np.flatnonzero(lengths < _MIN_SEGMENT_M):
        raise ValueError(f"points_m: expected consecutive waypoints that differ, but "
                         f"waypoints {i} and {i + 1} coincide ({pts[i].tolist()})")
    slopes = np.arctan2(np.abs(seg[:, 2]), np.hypot(seg[:, 0], seg[:, 1]))
    for i in np.flatnonzero(slopes > MAX_SEGMENT_SLOPE_RAD + 1e-12):
        raise ValueError(f"points_m: expected segments that climb or descend at most "
                         f"{math.degrees(MAX_SEGMENT_SLOPE_RAD):.0f} deg (a fixed-wing aircraft "
                         f"cannot fly (near-)vertically), but segment {i} -> {i + 1} climbs or "
                         f"descends at {math.degrees(slopes[i]):.1f} deg")
    return pts


def _build_pieces(pts: NDArray[np.float64], radius_m: float) -> tuple[_Pieces, NDArray]:
    """Lines and fillet arcs for the waypoints ``pts`` (M, 3); also the radius of each corner."""
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    dirs = seg / seg_len[:, None]
    n_seg = len(seg)
    # tangent length and arc of each interior corner (waypoint i = 1 .. M-2)
    tangent = np.zeros(n_seg + 1)          # tangent[i]: at waypoint i (0 at both ends)
    radii = np.full(max(n_seg - 1, 0), math.inf)
    arcs: dict[int, tuple[float, float, NDArray, NDArray]] = {}
    max_sin = math.sin(MAX_SEGMENT_SLOPE_RAD)
    for i in range(1, n_seg):
        u_in, u_out = dirs[i - 1], dirs[i]
        cross = np.cross(u_in, u_out)
        delta = math.atan2(float(np.linalg.norm(cross)), float(u_in @ u_out))
        if delta < _COLLINEAR_RAD:
            continue
        if delta > math.pi - _REVERSAL_RAD:
            raise ValueError(f"points_m: expected a path that does not turn back on itself "
                             f"(no turn fillet can fit), but it reverses direction at "
                             f"waypoint {i} ({pts[i].tolist()})")
        half_tan = math.tan(delta / 2)
        fit_in = seg_len[i - 1] * (1.0 if i - 1 == 0 else 0.5)
        fit_out = seg_len[i] * (1.0 if i == n_seg - 1 else 0.5)
        t_len = min(radius_m * half_tan, fit_in, fit_out)
        r = t_len / half_tan
        normal = u_out - (u_out @ u_in) * u_in
        normal /= np.linalg.norm(normal)
        # the vertical speed fraction on the arc is u_z cos(a) + n_z sin(a), a in [0, delta]
        amp = math.hypot(u_in[2], normal[2])
        a_star = math.atan2(normal[2], u_in[2]) % math.pi   # an extremum of |.|
        if amp > max_sin + 1e-12 and a_star <= delta:
            raise ValueError(f"points_m: expected turn fillets that climb or descend at most "
                             f"{math.degrees(MAX_SEGMENT_SLOPE_RAD):.0f} deg, but the fillet at "
                             f"waypoint {i} ({pts[i].tolist()}) would at "
                             f"{math.degrees(math.asin(min(amp, 1))):.1f} deg")
        tangent[i] = t_len
        radii[i - 1] = r
        arcs[i] = (r, delta, u_in, normal)

    s0, p0, u, n, k, r_col, line = [], [], [], [], [], [], []
    line_idx, line_lo, line_hi = [], [], []
    arc_idx, arc_c, arc_e, arc_r, arc_theta = [], [], [], [], []
    s = 0.0
    for j in range(n_seg):
        # straight part of segment j (kept even if empty when it is the first or last piece,
        # because the extensions beyond the ends continue along it)
        a, b = tangent[j], seg_len[j] - tangent[j + 1]
        straight = max(b - a, 0.0)
        if straight > 0.0 or j == 0 or j == n_seg - 1:
            line_idx.append(len(s0))
            line_lo.append(-math.inf if j == 0 else 0.0)
            line_hi.append(math.inf if j == n_seg - 1 else straight)
            s0.append(s)
            p0.append(pts[j] + a * dirs[j])
            u.append(dirs[j])
            n.append(np.zeros(3))
            k.append(0.0)
            r_col.append(0.0)
            line.append(1.0)
            s += straight
        if j + 1 in arcs:
            r, delta, u_in, normal = arcs[j + 1]
            start = pts[j + 1] - tangent[j + 1] * u_in
            arc_idx.append(len(s0))
            arc_c.append(start + r * normal)
            arc_e.append(np.stack([-normal, u_in, np.cross(-normal, u_in)]))
            arc_r.append(r)
            arc_theta.append(delta)
            s0.append(s)
            p0.append(start)
            u.append(u_in)
            n.append(normal)
            k.append(1.0 / r)
            r_col.append(r)
            line.append(0.0)
            s += r * delta

    def arr(values: list, shape: tuple[int, ...]) -> NDArray[np.float64]:
        return _readonly(np.array(values, dtype=float).reshape(shape))

    def idx(values: list) -> NDArray[np.intp]:
        out = np.array(values, dtype=np.intp)
        out.setflags(write=False)
        return out

    n_arc = len(arc_idx)
    pieces = _Pieces(
        s0=arr(s0, (-1,)), p0=arr(p0, (-1, 3)), u=arr(u, (-1, 3)), n=arr(n, (-1, 3)),
        k=arr(k, (-1,)), r=arr(r_col, (-1,)), line=arr(line, (-1,)),
        line_idx=idx(line_idx), line_lo=arr(line_lo, (-1,)), line_hi=arr(line_hi, (-1,)),
        arc_idx=idx(arc_idx), arc_c=arr(arc_c, (n_arc, 3)), arc_e=arr(arc_e, (n_arc, 3, 3)),
        arc_r=arr(arc_r, (n_arc,)), arc_theta=arr(arc_theta, (n_arc,)), length_m=s)
    return pieces, _readonly(radii)


@dataclass(frozen=True, eq=False)
class WaypointReference(Reference):
    """A 3-D polyline through waypoints, flown at constant speed, corners blended by arcs.

    Parameters
    ----------
    points_m : array_like, shape (M, 3)
        Waypoints, m, ``M >= 2``. Consecutive waypoints must differ, no segment may be steeper
        than 60 deg (:data:`MAX_SEGMENT_SLOPE_RAD`) and the path may not reverse direction.
    speed_mps : float
        Speed along the path, m/s (positive).
    turn_radius_m : float
        Radius of the circular fillet at each interior corner, m (positive). A corner where
        that fillet does not fit gets the largest radius that does (see the module notes and
        :attr:`turn_radii_m`); collinear corners get no fillet.

    Attributes
    ----------
    points_m : ndarray, shape (M, 3)
        The waypoints (read-only).
    turn_radii_m : ndarray, shape (M - 2,)
        Fillet radius actually used at each interior waypoint, m (``inf``: collinear, no arc).

    Notes
    -----
    At t = 0 the reference is at the first waypoint; the arc length flown is
    ``s = speed_mps * t``. The path does not pass through the interior waypoints: it cuts each
    corner at ``R (1/cos(delta/2) - 1)`` from it (``delta``: turn angle), and its length
    :attr:`length_m` is shorter than the polyline's. Beyond the last waypoint it continues
    along the last segment; before t = 0 it extends back along the first.
    """

    points_m: NDArray[np.float64]
    speed_mps: float
    turn_radius_m: float
    turn_radii_m: NDArray[np.float64] = field(init=False)
    _pieces: _Pieces = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pts = _validate_points(self.points_m)
        speed = _positive_real("speed_mps", self.speed_mps)
        radius = _positive_real("turn_radius_m", self.turn_radius_m)
        pieces, radii = _build_pieces(pts, radius)
        object.__setattr__(self, "points_m", _readonly(pts.copy()))
        object.__setattr__(self, "speed_mps", speed)
        object.__setattr__(self, "turn_radius_m", radius)
        object.__setattr__(self, "turn_radii_m", radii)
        object.__setattr__(self, "_pieces", pieces)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, WaypointReference):
            return NotImplemented
        return (self.speed_mps == other.speed_mps and self.turn_radius_m == other.turn_radius_m
                and np.array_equal(self.points_m, other.points_m))

    def __hash__(self) -> int:
        return hash((self.points_m.tobytes(), self.points_m.shape, self.speed_mps,
                     self.turn_radius_m))

    @property
    def length_m(self) -> float:
        """Length of the filleted path from the first to the last waypoint, m."""
        return self._pieces.length_m

    def _samples_by_construction(self) -> bool:
        """(See :meth:`Reference._samples_by_construction`.)"""
        return type(self) is WaypointReference

    def sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
        """Position, velocity and acceleration at times ``t_s`` (see :meth:`Reference.sample`)."""
        pc = self._pieces
        v = self.speed_mps
        s = v * checked_times(t_s)
        i = np.searchsorted(pc.s0, s, side="right") - 1
        np.clip(i, 0, len(pc.s0) - 1, out=i)
        sigma = s - pc.s0[i]
        k = pc.k[i]
        r = pc.r[i]
        angle = k * sigma
        cos_a, sin_a = np.cos(angle), np.sin(angle)
        u, n = pc.u[i], pc.n[i]
        b = r * sin_a + pc.line[i] * sigma
        a = r * (1.0 - cos_a)
        pos = pc.p0[i] + b[:, None] * u + a[:, None] * n
        vel = v * (cos_a[:, None] * u + sin_a[:, None] * n)
        vk = (v * v) * k
        acc = (vk * cos_a)[:, None] * n - (vk * sin_a)[:, None] * u
        return pos, vel, acc

    def _project(self, points_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distance to the nearest path point and that point's arc length, both (N,)."""
        pc = self._pieces
        pts = checked_points(points_m)
        n_pts = len(pts)
        dist = np.empty((len(pc.s0), n_pts))
        local = np.empty((len(pc.s0), n_pts))
        # straight pieces: clamp the projection onto each line to its range
        p0, u = pc.p0[pc.line_idx], pc.u[pc.line_idx]
        rel = pts[None, :, :] - p0[:, None, :]                           # (PL, N, 3)
        t = np.einsum("lnj,lj->ln", rel, u)
        t = np.clip(t, pc.line_lo[:, None], pc.line_hi[:, None])
        diff = rel - t[:, :, None] * u[:, None, :]
        dist[pc.line_idx] = np.sqrt(np.einsum("lnj,lnj->ln", diff, diff))
        local[pc.line_idx] = t
        if len(pc.arc_idx):
            # arcs: coordinates in the arc frame (centre->start, start tangent, plane normal)
            q = np.einsum("anj,aij->ani", pts[None, :, :] - pc.arc_c[:, None, :], pc.arc_e)
            x, y, z = q[..., 0], q[..., 1], q[..., 2]
            r = pc.arc_r[:, None]
            theta = pc.arc_theta[:, None]
            phi = np.arctan2(y, x)
            inside = (phi >= 0.0) & (phi <= theta)
            d_in = np.hypot(np.hypot(x, y) - r, z)
            z2 = z * z
            d_start = np.sqrt((x - r) ** 2 + y * y + z2)
            d_end = np.sqrt((x - r * np.cos(theta)) ** 2 + (y - r * np.sin(theta)) ** 2 + z2)
            start_nearer = d_start <= d_end
            dist[pc.arc_idx] = np.where(inside, d_in, np.where(start_nearer, d_start, d_end))
            local[pc.arc_idx] = r * np.where(inside, phi, np.where(start_nearer, 0.0, theta))
        best = np.argmin(dist, axis=0)
        cols = np.arange(n_pts)
        return dist[best, cols], pc.s0[best] + local[best, cols]

    def cross_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Distance to the nearest point of the path, m (see :meth:`Reference.cross_track_m`)."""
        return self._project(points_m)[0]

    def along_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Arc length of the nearest path point, m (see :meth:`Reference.along_track_m`)."""
        return self._project(points_m)[1]


# --------------------------------------------------------------------------------------------
# a reference flown late

@dataclass(frozen=True, eq=False, repr=False)
class DelayedReference(Reference):
    """Another reference's schedule, delayed: the same path, flown ``delay_s`` later.

    Parameters
    ----------
    base : Reference
        The reference delayed (its path and speed).
    delay_s : float
        The delay, s, at least 0: the position at time ``t`` is ``base``'s at ``t - delay_s``.

    Notes
    -----
    The closed loop hands this to the planner when the aircraft has fallen behind its
    schedule (``docs/schedule.md``): the path is unchanged (:meth:`cross_track_m` and
    :meth:`along_track_m` are ``base``'s), only the time at which each point is due moves.
    A delay of 0 samples exactly as ``base``.
    """

    base: Reference
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.base, Reference):
            raise ValueError(f"base: expected a Reference, got {type(self.base).__name__}")
        delay = _finite_real("delay_s", self.delay_s)
        if delay < 0.0:
            raise ValueError(f"delay_s: expected a delay >= 0 s, got {self.delay_s!r}")
        object.__setattr__(self, "delay_s", delay)
        object.__setattr__(self, "speed_mps", self.base.speed_mps)

    def __repr__(self) -> str:
        return f"DelayedReference(base={self.base!r}, delay_s={self.delay_s!r})"

    @property
    def length_m(self) -> float:
        """The base path's length, m."""
        return self.base.length_m

    @property
    def delay_m(self) -> float:
        """The delay as a distance along the path, ``speed_mps * delay_s``, m."""
        return self.speed_mps * self.delay_s

    def _samples_by_construction(self) -> bool:
        """(See :meth:`Reference._samples_by_construction`.)"""
        return type(self) is DelayedReference and self.base._samples_by_construction()

    def sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
        """``base.sample(t_s - delay_s)`` (see :meth:`Reference.sample`)."""
        t = checked_times(t_s)
        return self.base.sample(t if self.delay_s == 0.0 else t - self.delay_s)

    def cross_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """The base path's cross-track distance, m (see :meth:`Reference.cross_track_m`)."""
        return self.base.cross_track_m(points_m)

    def along_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """The base path's along-track position, m (see :meth:`Reference.along_track_m`)."""
        return self.base.along_track_m(points_m)


def slipped_delay_s(reference: Reference, delay_s: float, point_m: ArrayLike, t_s: float,
                    slip_m: float) -> float:
    """The schedule delay after a slip: never more than ``slip_m`` to make up, never negative.

    The aircraft at ``point_m`` at time ``t_s`` is ``lag`` behind the reference delayed by
    ``delay_s`` (:meth:`Reference.local_lag_m` of :class:`DelayedReference`). When ``lag``
    exceeds ``slip_m`` the schedule slips to where the aircraft is (the delay grows by
    ``lag / speed``: nothing is left to make up); when the aircraft is ahead of the delayed
    reference (``lag < 0``) the delay shrinks by that much, down to 0 (the original
    schedule); otherwise it is kept, and the planner makes up the lag, at most ``slip_m``.
    Two passes of the tangent projection: exact on a straight line; on an arc the second pass
    takes back an overshoot, and what a first pass leaves (under ``slip_m``) is made up.

    Parameters
    ----------
    reference : Reference
        The original (undelayed) reference.
    delay_s : float
        The delay in force, s (>= 0).
    point_m : array_like, shape (3,)
        The aircraft's position, m.
    t_s : float
        The time, s.
    slip_m : float
        The most the aircraft may be left to make up, m (> 0; ``inf``: never slips, but a
        delay still shrinks when the aircraft is ahead).

    Returns
    -------
    float
        The new delay, s, in ``[0, delay_s + lag / speed]``: never more than the aircraft has
        lost.
    """
    p = np.asarray(point_m, dtype=float).reshape(1, 3)
    speed = reference.speed_mps
    delay = float(delay_s)
    for _ in range(2):
        lag = float(DelayedReference(reference, delay).local_lag_m(p, t_s)[0])
        if lag > slip_m:
            delay += lag / speed
        elif lag < 0.0:
            delay = max(0.0, delay + lag / speed)
        else:
            break
    return delay


# --------------------------------------------------------------------------------------------
# a reference paced to the airspeed a wind leaves

def paced_ground_speed_mps(direction: ArrayLike, wind_mps: ArrayLike, speed_mps: float,
                           airspeed_mps: float) -> NDArray[np.float64]:
    """The ground speed along each direction that needs at most ``airspeed_mps`` in a wind.

    Flying at ground speed ``s`` along the unit direction ``d`` in the wind ``w`` needs the
    airspeed ``|s d - w|``. The largest ``s`` for which that is at most ``A``
    (``airspeed_mps``) is ``d.w + sqrt(A^2 - |w|^2 + (d.w)^2)``; the result is that, but never
    more than ``speed_mps`` (a schedule is paced down, never up) and never below 0. Where no
    ground speed along ``d`` keeps ``A`` (a wind across ``d`` stronger than ``A``) it is the
    ground speed that needs the least airspeed, ``d.w`` (at least 0).

    Parameters
    ----------
    direction : array_like, shape (N, 3) or (3,)
        Unit directions of flight over the ground.
    wind_mps : array_like, shape (3,)
        The wind, m/s.
    speed_mps : float
        The ground speed asked for, m/s (> 0).
    airspeed_mps : float
        The most airspeed to be asked, m/s (> 0; ``inf``: no pacing).

    Returns
    -------
    ndarray, shape (N,)
        Ground speeds, m/s, in ``[0, speed_mps]``.
    """
    d = np.asarray(direction, dtype=float).reshape(-1, 3)
    w = np.asarray(wind_mps, dtype=float).reshape(3)
    along = d @ w
    if math.isinf(airspeed_mps):
        return np.full(len(d), float(speed_mps))
    disc = airspeed_mps * airspeed_mps - float(w @ w) + along * along
    s = np.where(disc > 0.0, along + np.sqrt(np.maximum(disc, 0.0)), along)
    return np.clip(s, 0.0, float(speed_mps))


@dataclass(frozen=True, eq=False, repr=False)
class PacedReference(Reference):
    """Another reference's path, flown from ``t0_s`` no faster than an airspeed allows in a wind.

    Up to ``t0_s`` this is ``base`` delayed by ``delay_s`` (:class:`DelayedReference`). From
    ``t0_s`` on, the point moves along the same path at the ground speed
    :func:`paced_ground_speed_mps` gives for the path's direction there: the base speed where
    that needs at most ``airspeed_mps`` in ``wind_mps``, slower where it would need more. So
    the airspeed the schedule asks in that wind, ``|v - wind|``, is never more than
    ``airspeed_mps`` where the base asks more, and the base's where it asks less; the schedule
    falls behind the base's by as much as the pacing costs (:meth:`delay_at`).

    Parameters
    ----------
    base : Reference
        The reference paced (its path and speed ``speed_mps``).
    wind_mps : array_like, shape (3,)
        The wind the pace is set for, m/s.
    airspeed_mps : float
        The most airspeed the schedule may ask in that wind, m/s (> 0).
    t0_s : float
        From when the schedule is paced, s.
    delay_s : float
        The delay behind ``base`` at ``t0_s``, s (>= 0).
    span_s : float
        How long after ``t0_s`` the pace is integrated along the path, in the base's time, s
        (> 0; default 300 s). Beyond, the point keeps the pace it had there (exact on a
        straight part of the path; a :class:`LineReference` is paced in closed form).
    step_s : float
        Step of that integration, in the base's time, s (> 0, default 0.25 s: 7.5 m at
        30 m/s). On a straight part the pace is constant and the result exact; on a fillet
        the pace turns with the path and the time along it is integrated by the trapezoid
        rule.

    Notes
    -----
    The position at ``t >= t0_s`` is ``base``'s at the base time ``tau(t)``, where
    ``d tau / d t = g(tau) / V`` (``g``: the paced ground speed, ``V``: ``base.speed_mps``)
    and ``tau(t0_s) = t0_s - delay_s``. The time is integrated along the path (``t(tau)`` is
    the integral of ``V / g``, trapezoid rule) and inverted by cubic Hermite interpolation
    with the pace as the slope at each node. Velocity and
    acceleration follow by the chain rule (the acceleration along the path from the pace's
    derivative along it). The path (:meth:`cross_track_m`, :meth:`along_track_m`) is
    ``base``'s.
    """

    base: Reference
    wind_mps: NDArray[np.float64]
    airspeed_mps: float
    t0_s: float = 0.0
    delay_s: float = 0.0
    span_s: float = 300.0
    step_s: float = 0.25
    _tau: NDArray[np.float64] = field(init=False, repr=False)
    _t: NDArray[np.float64] = field(init=False, repr=False)
    _rate: NDArray[np.float64] = field(init=False, repr=False)
    _rate_end: float = field(init=False, repr=False)
    paces: bool = field(init=False, repr=False)
    """Whether the pace is slower than the base's anywhere in the span (else this samples as
    the delayed base, up to rounding)."""

    def __post_init__(self) -> None:
        if not isinstance(self.base, Reference):
            raise ValueError(f"base: expected a Reference, got {type(self.base).__name__}")
        w = np.asarray(self.wind_mps, dtype=float) if _is_numeric(self.wind_mps) else None
        if w is None or w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wind_mps: expected 3 finite numbers, got {self.wind_mps!r}")
        cap = _positive_real("airspeed_mps", self.airspeed_mps)
        t0 = _finite_real("t0_s", self.t0_s)
        delay = _finite_real("delay_s", self.delay_s)
        if delay < 0.0:
            raise ValueError(f"delay_s: expected a delay >= 0 s, got {self.delay_s!r}")
        span = _positive_real("span_s", self.span_s)
        step = _positive_real("step_s", self.step_s)
        speed = self.base.speed_mps
        if isinstance(self.base, LineReference):   # one direction: one pace, exactly
            tau = np.array([t0 - delay])
        else:
            tau = (t0 - delay) + step * np.arange(math.ceil(span / step) + 1)
        rate = self._rates(tau, w, cap)[0]
        # t(tau): the integral of 1 / rate (trapezoid; exact where the rate is constant)
        inv = 1.0 / np.maximum(rate, 1e-9)
        t = t0 + np.concatenate([[0.0], np.cumsum(0.5 * step * (inv[1:] + inv[:-1]))])
        object.__setattr__(self, "wind_mps", _readonly(w))
        for name, value in (("airspeed_mps", cap), ("t0_s", t0), ("delay_s", delay),
                            ("span_s", span), ("step_s", step), ("speed_mps", speed),
                            ("_tau", _readonly(tau)), ("_t", _readonly(t)),
                            ("_rate", _readonly(rate)),
                            ("_rate_end", float(rate[-1])),
                            ("paces", bool(np.any(rate < 1.0)))):
            object.__setattr__(self, name, value)

    def _rates(self, tau: NDArray[np.float64], wind: NDArray[np.float64], cap: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[NDArray, ...]]:
        """The pace ``g / V`` at base times ``tau``, its derivative in ``tau``, and the base's
        samples there."""
        pos, vel, acc = self.base.sample(tau)
        speed = self.base.speed_mps
        d = vel / speed
        g = paced_ground_speed_mps(d, wind, speed, cap)
        along = d @ wind
        disc = cap * cap - float(wind @ wind) + along * along
        # d g / d tau where the pace is active (0 < g < V), from d d / d tau = acc / V
        active = (g < speed) & (g > 0.0) & (disc > 0.0)
        d_along = (acc @ wind) / speed
        dg = np.where(active, d_along * (1.0 + along / np.sqrt(np.where(disc > 0.0, disc, 1.0))),
                      0.0)
        return g / speed, dg / speed, (pos, vel, acc)

    def __repr__(self) -> str:
        return (f"PacedReference(base={self.base!r}, wind_mps={self.wind_mps.tolist()!r}, "
                f"airspeed_mps={self.airspeed_mps!r}, t0_s={self.t0_s!r}, "
                f"delay_s={self.delay_s!r})")

    @property
    def length_m(self) -> float:
        """The base path's length, m."""
        return self.base.length_m

    def base_time_s(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """The base's time ``tau(t)`` of the point due at each time ``t_s``, s, shape (N,)."""
        t = checked_times(t_s)
        nodes, taus, rates = self._t, self._tau, self._rate
        if len(nodes) > 1:
            # cubic Hermite between the nodes, with the pace itself as the slope there: the
            # position's derivative is the velocity sampled to O(step^3)
            i = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, len(nodes) - 2)
            h = nodes[i + 1] - nodes[i]
            x = np.clip((t - nodes[i]) / h, 0.0, 1.0)
            x2, x3 = x * x, x * x * x
            tau = ((2 * x3 - 3 * x2 + 1) * taus[i] + (x3 - 2 * x2 + x) * h * rates[i]
                   + (-2 * x3 + 3 * x2) * taus[i + 1] + (x3 - x2) * h * rates[i + 1])
        else:
            tau = np.full(t.shape, taus[0])
        tau = np.where(t < self.t0_s, t - self.delay_s, tau)
        return np.where(t > self._t[-1], self._tau[-1] + (t - self._t[-1]) * self._rate_end,
                        tau)

    def delay_at(self, t_s: float) -> float:
        """How late the schedule runs behind the base's at ``t_s``, ``t - tau(t)``, s."""
        return float(t_s) - float(self.base_time_s(t_s)[0])

    def _samples_by_construction(self) -> bool:
        """(See :meth:`Reference._samples_by_construction`.)"""
        return type(self) is PacedReference and self.base._samples_by_construction()

    def sample(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
        """Position, velocity and acceleration at times ``t_s`` (see :meth:`Reference.sample`):
        before ``t0_s`` the delayed base's, from it on the paced ones."""
        t = checked_times(t_s)
        tau = self.base_time_s(t)
        rate, d_rate, (pos, vel, acc) = self._rates(tau, self.wind_mps, self.airspeed_mps)
        before = t < self.t0_s
        rate = np.where(before, 1.0, rate)
        d_rate = np.where(before, 0.0, d_rate)
        return (pos, rate[:, None] * vel,
                (rate * rate)[:, None] * acc + (rate * d_rate)[:, None] * vel)

    def cross_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """The base path's cross-track distance, m (see :meth:`Reference.cross_track_m`)."""
        return self.base.cross_track_m(points_m)

    def along_track_m(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """The base path's along-track position, m (see :meth:`Reference.along_track_m`)."""
        return self.base.along_track_m(points_m)


def scheduled_reference(route: Reference, reference: Reference, delay_s: float,
                        point_m: ArrayLike, t_s: float, slip_m: float,
                        wind_mps: ArrayLike | None = None, airspeed_mps: float = math.inf,
                        span_s: float = 300.0, catch_up_s: float = math.inf
                        ) -> tuple[float, Reference]:
    """The schedule delay and the reference a replan at ``t_s`` hands the planner.

    The delay in force is the one the reference being flown has reached at ``t_s`` (a
    :class:`PacedReference` falls behind as it goes; any other keeps ``delay_s``); the slip
    rule (:func:`slipped_delay_s`) then moves it to at most ``slip_m`` behind the aircraft,
    and back towards the route's own schedule by as much as the aircraft is ahead. With a
    wind and a finite ``airspeed_mps`` the reference is paced from ``t_s`` on
    (:class:`PacedReference`): in that wind it never asks more airspeed than
    ``airspeed_mps`` where the route asks more, and flies the route's speed elsewhere.

    Parameters
    ----------
    route : Reference
        The scenario's timed reference.
    reference : Reference
        The reference handed to the planner at the previous replan (``route`` at first).
    delay_s : float
        The delay recorded then, s.
    point_m : array_like, shape (3,)
        The aircraft's position, m.
    t_s : float
        The replan's time, s.
    slip_m : float
        The slip threshold, m (``inf``: the schedule never slips; see
        :func:`slipped_delay_s`).
    wind_mps : array_like, shape (3,), optional
        The wind the planner is told, m/s (None: no pacing).
    airspeed_mps : float
        The most airspeed the schedule may ask in that wind, m/s (``inf``: no pacing).
    span_s : float
        How far ahead the pace is integrated, s (the planner's horizon).
    catch_up_s : float
        With a pace, the schedule also slips (as by :func:`slipped_delay_s`) when the
        aircraft is more behind it than the airspeed left under ``airspeed_mps`` (what the
        route asks there in the wind, at most the cap) makes up in this time, s (``inf``:
        only ``slip_m``).

    Returns
    -------
    delay_s : float
        The delay at ``t_s``, s.
    reference : Reference
        ``route``, a :class:`DelayedReference` or a :class:`PacedReference` (only when the
        pace is slower than the route's somewhere within ``span_s``); ``reference`` itself
        when nothing changed.
    """
    current = reference.delay_at(t_s) if isinstance(reference, PacedReference) else delay_s
    pacing = wind_mps is not None and math.isfinite(airspeed_mps)
    if pacing and math.isfinite(catch_up_s):
        # no more lag to make up than the airspeed left under the cap makes up in catch_up_s
        w = np.asarray(wind_mps, dtype=float).reshape(3)
        need = float(np.linalg.norm(route.sample(float(t_s) - current)[1][0] - w))
        slip_m = min(slip_m, max(airspeed_mps - need, 0.0) * catch_up_s)
    delay = slipped_delay_s(route, current, point_m, t_s, slip_m)
    if pacing:
        paced = PacedReference(route, np.asarray(wind_mps, dtype=float), airspeed_mps,
                               float(t_s), delay, span_s)
        if paced.paces:
            return delay, paced
    if delay == delay_s and not isinstance(reference, PacedReference):
        return delay, reference
    return delay, route if delay == 0.0 else DelayedReference(route, delay)
