"""True motion of obstacles and intruders: straight, manoeuvring, or a recorded path.

This is the truth of the world (``docs/world.md``). The planner never sees it; it gets what
surveillance reports (:mod:`splinecas.world.surveillance`) or, without surveillance, the current
position and velocity of each obstacle at each replan.

:class:`IntruderMotion`
    Starts from a position and a velocity (horizontal speed ``s``, heading ``h`` from +x towards
    +y, vertical speed ``vz``). While a :class:`Manoeuvre` is active
    (``start_s <= t < start_s + duration_s``) its ``turn_rate_rad_s`` adds to dh/dt, its
    ``accel_mps2`` to ds/dt and its ``climb_mps`` to ``vz``; active segments add. Between the
    breakpoints (segment starts and ends) the rates are constant, and the horizontal path is
    integrated in closed form: with ``s = s0 + a tau`` and ``h = h0 + w tau`` the complex
    position ``x + i y`` moves by ``int_0^T (s0 + a tau) exp(i (h0 + w tau)) dtau``, a circular
    arc of radius ``s / w`` when ``a = 0``. Before t = 0 the motion is extrapolated straight.
:class:`RecordedTrack`
    A recorded path ``t_s, x_m, y_m, z_m`` (``track_csv``): linear between rows, straight at the
    first and last segments' velocities outside them.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import LOCAL_FRAME, in_local_frame

__all__ = ["IntruderMotion", "Manoeuvre", "Motion", "RecordedTrack", "TrackFileError",
           "read_track_csv"]

TRACK_COLUMNS = ("t_s", "x_m", "y_m", "z_m")
"""Columns of a ``track_csv`` file, in order."""

_SMALL_TURN = 1e-9      # |w T| below this: a turn is integrated as a straight segment


@dataclass(frozen=True)
class Manoeuvre:
    """One manoeuvre segment of an intruder (rates add while the segment is active).

    Parameters
    ----------
    start_s : float
        Start time, s.
    duration_s : float
        Duration, s (positive).
    turn_rate_rad_s : float, optional
        Added to the heading rate, rad/s (positive: counter-clockwise, towards +y).
    accel_mps2 : float, optional
        Added to the rate of the horizontal speed, m/s^2.
    climb_mps : float, optional
        Added to the vertical speed, m/s.
    """

    start_s: float
    duration_s: float
    turn_rate_rad_s: float = 0.0
    accel_mps2: float = 0.0
    climb_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("start_s", "duration_s", "turn_rate_rad_s", "accel_mps2", "climb_mps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not math.isfinite(float(value)):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.duration_s > 0.0:
            raise ValueError(f"duration_s: expected a number greater than 0, got "
                             f"{self.duration_s!r}")

    @property
    def end_s(self) -> float:
        """End time (exclusive), s."""
        return self.start_s + self.duration_s


class Motion:
    """Interface of a true motion: position and velocity at any times."""

    def position_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Positions at times ``t_s``, m; shape ``(*shape(t_s), 3)``."""
        raise NotImplementedError

    def velocity_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Velocities at times ``t_s``, m/s; shape ``(*shape(t_s), 3)``."""
        raise NotImplementedError

    @property
    def is_moving(self) -> bool:
        """False only for an obstacle that never moves."""
        raise NotImplementedError

    def state_at(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and velocity (3,) at one time ``t_s`` (m, m/s)."""
        return self.position_at(t_s), self.velocity_at(t_s)


@dataclass(frozen=True, eq=False)
class IntruderMotion(Motion):
    """Straight flight from ``center_m`` at ``velocity_mps``, changed by manoeuvre segments.

    Parameters
    ----------
    center_m : array_like, shape (3,)
        Position at t = 0 s, m.
    velocity_mps : array_like, shape (3,)
        Velocity at t = 0 s, m/s (its heading is taken as 0 when it has no horizontal part).
    manoeuvres : sequence of Manoeuvre, optional
        The segments, any order, may overlap.

    Raises
    ------
    ValueError
        If the segments' accelerations bring the horizontal speed below 0 m/s.
    """

    center_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    manoeuvres: tuple[Manoeuvre, ...] = ()
    _pieces: tuple[NDArray[np.float64], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.center_m, dtype=float).reshape(3)
        v = np.asarray(self.velocity_mps, dtype=float).reshape(3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(v))):
            raise ValueError("center_m, velocity_mps: expected finite numbers")
        object.__setattr__(self, "center_m", tuple(float(x) for x in c))
        object.__setattr__(self, "velocity_mps", tuple(float(x) for x in v))
        object.__setattr__(self, "manoeuvres", tuple(self.manoeuvres))
        object.__setattr__(self, "_pieces", self._build())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, IntruderMotion):
            return NotImplemented
        return (self.center_m, self.velocity_mps, self.manoeuvres) == \
            (other.center_m, other.velocity_mps, other.manoeuvres)

    __hash__ = None  # type: ignore[assignment]

    @property
    def is_moving(self) -> bool:
        return any(x != 0.0 for x in self.velocity_mps) or bool(self.manoeuvres)

    def _build(self) -> tuple[NDArray[np.float64], ...]:
        """Piece table: start time, x, y, z, s, h, w, a, vz, one row per constant-rate piece."""
        vx, vy, vz0 = self.velocity_mps
        s = math.hypot(vx, vy)
        h = math.atan2(vy, vx) if s > 0.0 else 0.0
        breaks = sorted({0.0} | {m.start_s for m in self.manoeuvres if m.end_s > 0.0}
                        | {m.end_s for m in self.manoeuvres if m.end_s > 0.0})
        breaks = [b for b in breaks if b >= 0.0]
        rows = []
        pos = np.array(self.center_m, dtype=float)
        for i, t0 in enumerate(breaks):
            active = [m for m in self.manoeuvres if m.start_s <= t0 < m.end_s]
            w = sum(m.turn_rate_rad_s for m in active)
            a = sum(m.accel_mps2 for m in active)
            vz = vz0 + sum(m.climb_mps for m in active)
            rows.append((t0, *pos, s, h, w, a, vz))
            if i + 1 < len(breaks):
                span = breaks[i + 1] - t0
                if s + a * span < -1e-9 * max(1.0, s):
                    raise ValueError(f"manoeuvres: expected the horizontal speed to stay >= 0, "
                                     f"but it reaches {s + a * span:.6g} m/s at "
                                     f"t = {breaks[i + 1]:.6g} s")
                dxy = _arc(s, h, w, a, np.array([span]))[0]
                pos = pos + np.array([dxy.real, dxy.imag, vz * span])
                s, h = max(s + a * span, 0.0), h + w * span
        table = np.array(rows, dtype=float)
        return (table,)

    def _state(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = np.asarray(t_s, dtype=float)
        if not self.manoeuvres:          # straight: exactly center + velocity t
            v = np.asarray(self.velocity_mps)
            pos = np.asarray(self.center_m) + v * t[..., None]
            return pos, np.broadcast_to(v, pos.shape).copy()
        flat = t.reshape(-1)
        table = self._pieces[0]
        idx = np.clip(np.searchsorted(table[:, 0], flat, side="right") - 1, 0, None)
        row = table[idx]
        tau = flat - row[:, 0]
        before = tau < 0.0               # t < 0: straight at the initial velocity
        w = np.where(before, 0.0, row[:, 6])
        a = np.where(before, 0.0, row[:, 7])
        s0, h0, vz = row[:, 4], row[:, 5], row[:, 8]
        dxy = _arc(s0, h0, w, a, tau)
        pos = np.column_stack([row[:, 1] + dxy.real, row[:, 2] + dxy.imag, row[:, 3] + vz * tau])
        s = s0 + a * tau
        h = h0 + w * tau
        vel = np.column_stack([s * np.cos(h), s * np.sin(h), vz])
        return pos.reshape(*t.shape, 3), vel.reshape(*t.shape, 3)

    def position_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """True positions at times ``t_s``, m; shape ``(*shape(t_s), 3)``."""
        return self._state(t_s)[0]

    def state_at(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and velocity (3,) at one time ``t_s`` (m, m/s), from one evaluation
        of the pieces (the closed loop asks for both at once)."""
        return self._state(float(t_s))

    def velocity_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """True velocities at times ``t_s``, m/s; shape ``(*shape(t_s), 3)``."""
        return self._state(t_s)[1]


def _arc(s0: ArrayLike, h0: ArrayLike, w: ArrayLike, a: ArrayLike,
         tau: ArrayLike) -> NDArray[np.complex128]:
    """``int_0^tau (s0 + a u) exp(i (h0 + w u)) du`` (complex horizontal displacement), m."""
    s0, h0, w, a, tau = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                              for x in (s0, h0, w, a, tau)))
    out = np.empty(s0.shape, dtype=complex)
    turning = np.abs(w * tau) > _SMALL_TURN
    straight = ~turning
    e0 = np.exp(1j * h0)
    out[straight] = e0[straight] * (s0[straight] * tau[straight]
                                    + 0.5 * a[straight] * tau[straight] ** 2)
    if turning.any():
        ww, tt, ss, aa = w[turning], tau[turning], s0[turning], a[turning]
        e = np.exp(1j * ww * tt)
        iw = 1j * ww
        out[turning] = e0[turning] * ((ss + aa * tt) * e / iw - ss / iw
                                      - aa * (e - 1.0) / iw**2)
    return out


class TrackFileError(ValueError):
    """A ``track_csv`` file that cannot be used.

    Parameters
    ----------
    expected : str
        What was expected (and what was found).
    """

    def __init__(self, expected: str) -> None:
        self.expected = expected
        super().__init__(expected)


def read_track_csv(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
    """Read a recorded path: columns ``t_s, x_m, y_m, z_m``, times strictly increasing.

    The columns are found by name in the header line, in any order; other columns (a
    callsign, a velocity, a spreadsheet's index) are ignored. The file is UTF-8, with or
    without the byte-order mark spreadsheets write; cells may be quoted and padded with
    spaces; blank lines are skipped. Errors name the file's own line numbers.

    Parameters
    ----------
    path : str or path-like
        The CSV file (a header line naming the four columns, then at least 2 rows).

    Returns
    -------
    t_s : ndarray, shape (M,)
        Times, s.
    position_m : ndarray, shape (M, 3)
        Positions, m.

    Raises
    ------
    TrackFileError
        If the file is missing or unreadable, lacks one of the four columns (or names one
        twice), has fewer than 2 rows, a row with another number of cells than the header,
        non-finite values in the four columns, or times that do not strictly increase.
    """
    src = Path(path)
    try:
        text = src.read_text(encoding="utf-8-sig")  # (-sig: a leading BOM is not a name)
    except FileNotFoundError:
        raise TrackFileError(f"an existing CSV file, but {src} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackFileError(f"a readable UTF-8 CSV file, got {src} ({exc})") from None
    try:
        lines = [(number, [cell.strip() for cell in cells]) for number, cells
                 in enumerate(csv.reader(text.splitlines()), start=1)
                 if any(cell.strip() for cell in cells)]
    except csv.Error as exc:
        raise TrackFileError(f"a CSV file, got {src} ({exc})") from None
    if not lines:
        raise TrackFileError(f"a header t_s,x_m,y_m,z_m in {src}, but the file is empty")
    header = lines[0][1]
    missing = [name for name in TRACK_COLUMNS if name not in header]
    twice = [f"{name} twice" for name in TRACK_COLUMNS if header.count(name) > 1]
    if missing or twice:
        found = "; ".join(twice + ([f"no {', '.join(missing)}"] if missing else []))
        raise TrackFileError(f"a header naming the columns t_s,x_m,y_m,z_m once each in "
                             f"{src}, got {','.join(header)!r} ({found})")
    columns = [header.index(name) for name in TRACK_COLUMNS]
    rows = []
    for number, cells in lines[1:]:
        row = ",".join(cells)
        if len(cells) != len(header):
            raise TrackFileError(f"{len(header)} cells on line {number} of {src}, as in its "
                                 f"header, got {row!r}")
        try:
            values = [float(cells[c]) for c in columns]
        except ValueError:
            raise TrackFileError(f"numbers for t_s,x_m,y_m,z_m on line {number} of {src}, "
                                 f"got {row!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise TrackFileError(f"finite numbers on line {number} of {src}, got {row!r}")
        if not in_local_frame(values[1:]):
            raise TrackFileError(f"{LOCAL_FRAME} on line {number} of {src}, got {row!r}")
        rows.append(values)
    if len(rows) < 2:
        raise TrackFileError(f"at least 2 rows in {src}, got {len(rows)}")
    table = np.array(rows, dtype=float)
    steps = np.diff(table[:, 0])
    if np.any(steps <= 0.0):
        bad = lines[1 + int(np.argmax(steps <= 0.0)) + 1][0]
        raise TrackFileError(f"strictly increasing t_s in {src}, but line {bad} does not "
                             f"come after the line before it")
    return table[:, 0], table[:, 1:]


@dataclass(frozen=True, eq=False)
class RecordedTrack(Motion):
    """A recorded true path: linear between samples, straight outside them.

    Parameters
    ----------
    t_s : array_like, shape (M,)
        Strictly increasing times, s (M >= 2).
    position_m : array_like, shape (M, 3)
        Positions, m.
    path : str, optional
        The file it came from, as written in the scenario (for writing the scenario back).
    """

    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    path: str = ""

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=float).reshape(-1)
        p = np.array(self.position_m, dtype=float)
        if t.size < 2 or p.shape != (t.size, 3):
            raise ValueError(f"t_s, position_m: expected M >= 2 times and (M, 3) positions, "
                             f"got {t.shape} and {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))) or np.any(np.diff(t) <= 0):
            raise ValueError("t_s, position_m: expected finite values and strictly "
                             "increasing times")
        t.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "position_m", p)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RecordedTrack):
            return NotImplemented
        return (self.path == other.path and np.array_equal(self.t_s, other.t_s)
                and np.array_equal(self.position_m, other.position_m))

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], written_as: str | None = None,
                 ) -> RecordedTrack:
        """Read :func:`read_track_csv` ``path``; ``written_as`` is kept as :attr:`path`."""
        t, p = read_track_csv(path)
        return cls(t, p, os.fspath(path) if written_as is None else written_as)

    @property
    def is_moving(self) -> bool:
        return bool(np.any(self.position_m != self.position_m[0]))

    def _segment(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        t = np.asarray(t_s, dtype=float)
        i = np.clip(np.searchsorted(self.t_s, t.reshape(-1), side="right") - 1, 0,
                    self.t_s.size - 2)
        return t, i

    def velocity_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Velocity of the segment containing each time (the end segments outside), m/s."""
        t, i = self._segment(t_s)
        dt = self.t_s[i + 1] - self.t_s[i]
        v = (self.position_m[i + 1] - self.position_m[i]) / dt[:, None]
        return v.reshape(*t.shape, 3)

    def position_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Positions at ``t_s``, m: linear between rows, straight beyond the ends."""
        t, i = self._segment(t_s)
        dt = self.t_s[i + 1] - self.t_s[i]
        v = (self.position_m[i + 1] - self.position_m[i]) / dt[:, None]
        p = self.position_m[i] + v * (t.reshape(-1) - self.t_s[i])[:, None]
        return p.reshape(*t.shape, 3)


def positions_at(motions: Sequence[Motion], t_s: ArrayLike) -> NDArray[np.float64]:
    """Stack the positions of several motions at times ``t_s`` (N,): shape (K, N, 3), m."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if not motions:
        return np.empty((0, t.size, 3))
    return np.stack([m.position_at(t) for m in motions])
