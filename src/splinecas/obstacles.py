"""Spherical obstacles and intruders: their predicted motion, uncertainty margins and distances.

An obstacle is a sphere (its protection zone) whose centre moves in a straight line at constant
velocity, ``center(t) = center_m + velocity_mps * (t - epoch_s)`` (the paper's straight
projection; a static obstacle has zero velocity). It becomes known to the aircraft at
``appears_s`` (a pop-up).

A *predicted* intruder (what a tracker hands the planner, :mod:`splinecas.world.prediction`)
may also carry

- a coordinated turn: its horizontal velocity turns at ``turn_rate_rps`` (counter-clockwise
  positive, about +z) from ``epoch_s`` for ``turn_for_s`` seconds, then it flies straight on;
- a sampled path (:class:`SampledPath`): the centre follows it instead of the straight line
  or the turn (an equipped aircraft predicted along the plan it broadcasts, its intent:
  :func:`splinecas.world.prediction.predict_intent`); ``center_m`` and ``velocity_mps`` are
  then the path's state at ``epoch_s``, for information;
- an uncertainty margin that grows with the prediction's age ``tau = t - epoch_s``:
  ``margin(t) = min(margin_cap_m, sqrt(margin_m**2 + (margin_rate_mps * tau)**2))``. The
  planner keeps ``radius + margin(t)`` (plus its buffer) clear; the zone itself stays
  ``radius_m`` for every safety figure.
:class:`ObstacleField` holds many obstacles as arrays so that distances over (obstacle, time)
are computed in one vectorised expression, and indexes its static obstacles with a k-d tree
(:class:`scipy.spatial.cKDTree`) so that a planner can keep only those near a trajectory
(:meth:`ObstacleField.static_near`).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
import scipy.spatial
from numpy.typing import ArrayLike, NDArray

from ._checks import (
    checked_points,
    checked_times,
    id_problem,
    real_array,
    real_number,
    real_vector,
)

__all__ = ["ObstacleField", "SampledPath", "SphereObstacle"]

_PREDICTION = ("epoch_s", "turn_rate_rps", "turn_for_s", "margin_m", "margin_rate_mps",
               "margin_cap_m")
"""The prediction fields of :class:`SphereObstacle`, the columns of ObstacleField.prediction."""
_NEAREST = 16
"""Centres per point of :meth:`ObstacleField.static_near`'s first (nearest-neighbour) query."""


def _vector3(name: str, value: ArrayLike) -> tuple[float, float, float]:
    x, y, z = real_vector(name, value, 3, "[x, y, z]").tolist()
    return x, y, z


def _points_and_times(points_m: ArrayLike, t_s: ArrayLike
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Checked points (N, 3), m, and one time per point (N,), s."""
    pts, t = checked_points(points_m), checked_times(t_s)
    if t.size != len(pts):
        raise ValueError(f"t_s: expected one time per point ({len(pts)}), got {t.size}")
    return pts, t


_PREDICTION_NON_NEGATIVE = ("turn_for_s", "margin_m", "margin_rate_mps", "margin_cap_m")
"""The prediction fields that are non-negative, inf allowed (the others are finite)."""


@dataclass(frozen=True, eq=False)
class SampledPath:
    """A centre's path sampled every ``step_s`` from ``start_s``: ``positions_m[i]`` is the
    centre at ``start_s + i step_s``.

    Between samples the centre moves linearly; before the first sample and after the last it
    flies straight on at the velocity of the first or last interval (a plan's positions on
    its grid, extended straight past its horizon as the plan's own end velocity).

    An offset may be added that fades out from ``offset_epoch_s`` on:
    ``offset_m * exp(-max(t - offset_epoch_s, 0) / fade_s)`` (where the aircraft is now
    against where its plan has it; its tracking law pulls it back onto the plan).

    Parameters
    ----------
    start_s : float
        Time of the first sample, s.
    step_s : float
        Time between samples, s (positive).
    positions_m : array_like, shape (M, 3), M >= 2
        The centre at the sample times, m (copied unless already a read-only float array:
        a plan's samples are shared by every prediction made from it).
    offset_m : tuple of 3 floats, optional
        The offset at ``offset_epoch_s``, m (default none).
    offset_epoch_s : float, optional
        When the offset starts to fade, s.
    fade_s : float, optional
        Its time constant, s (positive).
    """

    start_s: float
    step_s: float
    positions_m: NDArray[np.float64]
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_epoch_s: float = 0.0
    fade_s: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_s", real_number("start_s", self.start_s))
        object.__setattr__(self, "step_s", real_number("step_s", self.step_s, positive=True))
        pos = self.positions_m
        if not (isinstance(pos, np.ndarray) and pos.dtype == np.float64
                and not pos.flags.writeable):
            pos = np.array(pos, dtype=float)
            pos.setflags(write=False)
        if pos.ndim != 2 or pos.shape[0] < 2 or pos.shape[1] != 3 or not np.all(
                np.isfinite(pos)):
            raise ValueError(f"positions_m: expected finite positions of shape (M >= 2, 3), "
                             f"got shape {pos.shape}")
        object.__setattr__(self, "positions_m", pos)
        object.__setattr__(self, "offset_m", _vector3("offset_m", self.offset_m))
        object.__setattr__(self, "offset_epoch_s",
                           real_number("offset_epoch_s", self.offset_epoch_s))
        if not self.fade_s > 0:   # inf allowed: an offset that never fades
            raise ValueError(f"fade_s: expected a positive number, got {self.fade_s!r}")

    def with_offset(self, offset_m: ArrayLike, epoch_s: float, fade_s: float) -> SampledPath:
        """The same samples with a fading offset (class notes); the samples are shared."""
        return replace(self, offset_m=offset_m, offset_epoch_s=epoch_s, fade_s=fade_s)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SampledPath):
            return NotImplemented
        return (self.start_s == other.start_s and self.step_s == other.step_s
                and self.offset_m == other.offset_m
                and self.offset_epoch_s == other.offset_epoch_s
                and self.fade_s == other.fade_s
                and (self.positions_m is other.positions_m
                     or np.array_equal(self.positions_m, other.positions_m)))

    def __hash__(self) -> int:
        return hash((self.start_s, self.step_s, self.offset_m, self.positions_m.shape))

    @cached_property
    def speed_bound_mps(self) -> float:
        """The largest speed of the centre along the path, m/s: of its fastest interval
        (also flown beyond the ends) plus the offset's fastest fade (at its epoch)."""
        d = np.diff(self.positions_m, axis=0)
        fade = 0.0 if not math.isfinite(self.fade_s) else \
            math.sqrt(sum(x * x for x in self.offset_m)) / self.fade_s
        return math.sqrt(float(np.einsum("ij,ij->i", d, d).max())) / self.step_s + fade

    @property
    def end_s(self) -> float:
        """Time of the last sample, s."""
        return self.start_s + (self.positions_m.shape[0] - 1) * self.step_s

    def at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """The centre at times ``t_s`` (N,), m; shape (N, 3) (class notes)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        return _centers_on_paths(_stack_paths([self]), t)[0]


class _StackedPaths(NamedTuple):
    """Paths stacked for one vectorised evaluation (:func:`_centers_on_paths`)."""

    start_s: NDArray[np.float64]       # (P,)
    step_s: NDArray[np.float64]        # (P,)
    first: NDArray[np.intp]            # (P,) each path's first row in ``positions_m``
    last: NDArray[np.intp]             # (P,) the first row of its last interval
    positions_m: NDArray[np.float64]   # (sum M, 3)
    offset_m: NDArray[np.float64]      # (P, 3)
    fade: NDArray[np.float64]          # (P, 2) offset epoch, s, and time constant, s


def _stack_paths(paths: list[SampledPath]) -> _StackedPaths:
    rows = np.cumsum([0] + [p.positions_m.shape[0] for p in paths])
    return _StackedPaths(np.array([p.start_s for p in paths]),
                         np.array([p.step_s for p in paths]), rows[:-1].astype(np.intp),
                         (rows[1:] - 2).astype(np.intp),
                         np.concatenate([p.positions_m for p in paths]),
                         np.array([p.offset_m for p in paths]),
                         np.array([[p.offset_epoch_s, p.fade_s] for p in paths]))


def _centers_on_paths(stacked: _StackedPaths, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """:meth:`SampledPath.at` of every stacked path at times ``t`` (N,): (P, N, 3)."""
    start, step, first, last, pos, offset, fade = stacked
    f = (t[None, :] - start[:, None]) / step[:, None]                  # (P, N)
    i = np.minimum(np.maximum(np.floor(f + 1e-9), 0.0),
                   (last - first)[:, None]).astype(np.intp)
    w = f - i                     # outside [0, 1] beyond the ends: straight on
    w[np.abs(w) < 1e-9] = 0.0     # a sample time (up to rounding) is the sample itself
    g = i + first[:, None]
    lo = pos[g]
    out = lo + w[..., None] * (pos[g + 1] - lo)
    moved = np.flatnonzero(np.any(offset != 0.0, axis=1))
    if moved.size:
        age = np.maximum(t[None, :] - fade[moved, 0][:, None], 0.0)
        out[moved] += (np.exp(-age / fade[moved, 1][:, None])[..., None]
                       * offset[moved][:, None, :])
    return out


@dataclass(frozen=True)
class SphereObstacle:
    """A spherical protection zone, static or moving at constant velocity.

    Parameters
    ----------
    center_m : tuple of 3 floats
        Centre at t = 0 s, m.
    radius_m : float
        Radius of the zone the aircraft must stay outside, m (positive).
    velocity_mps : tuple of 3 floats, optional
        Constant velocity of the centre, m/s (default static).
    appears_s : float, optional
        Time at which the obstacle becomes known, s (default 0: known from the start).
    id : str, optional
        Identifier used in outputs.
    epoch_s : float, optional
        Time at which ``center_m`` and ``velocity_mps`` hold, s (default 0).
    turn_rate_rps : float, optional
        Predicted horizontal turn rate from ``epoch_s``, rad/s (counter-clockwise positive;
        default 0: straight).
    turn_for_s : float, optional
        How long the predicted turn lasts after ``epoch_s``, s (default inf).
    margin_m, margin_rate_mps, margin_cap_m : float, optional
        The uncertainty margin at ``epoch_s`` (m), its growth rate (m/s) and its cap (m)
        (module notes; default 0, 0, inf: none).
    path : SampledPath, optional
        The centre's predicted path (module notes); it replaces the straight line and the
        turn. An obstacle with a path is a moving one.
    """

    center_m: tuple[float, float, float]
    radius_m: float
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    appears_s: float = 0.0
    id: str = "obstacle"
    epoch_s: float = 0.0
    turn_rate_rps: float = 0.0
    turn_for_s: float = math.inf
    margin_m: float = 0.0
    margin_rate_mps: float = 0.0
    margin_cap_m: float = math.inf
    path: SampledPath | None = None

    def __post_init__(self) -> None:
        if problem := id_problem(self.id):
            raise ValueError(f"id: expected {problem}")
        if self.path is not None and not isinstance(self.path, SampledPath):
            raise ValueError(f"path: expected a SampledPath or None, got "
                             f"{type(self.path).__name__}")
        object.__setattr__(self, "center_m", _vector3("center_m", self.center_m))
        object.__setattr__(self, "velocity_mps", _vector3("velocity_mps", self.velocity_mps))
        object.__setattr__(self, "radius_m", real_number("radius_m", self.radius_m, positive=True))
        object.__setattr__(self, "appears_s", real_number("appears_s", self.appears_s))
        object.__setattr__(self, "epoch_s", real_number("epoch_s", self.epoch_s))
        object.__setattr__(self, "turn_rate_rps",
                           real_number("turn_rate_rps", self.turn_rate_rps))
        for name in _PREDICTION_NON_NEGATIVE:  # (NumPy scalars too, as the other fields)
            object.__setattr__(self, name, real_number(name, getattr(self, name),
                                                       non_negative=True, allow_inf=True))

    @property
    def is_moving(self) -> bool:
        """True for an intruder (non-zero velocity, or a path)."""
        return self.path is not None or any(v != 0.0 for v in self.velocity_mps)

    def center_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Predicted centre at times ``t_s``, m; shape ``(*shape(t_s), 3)``.

        Parameters
        ----------
        t_s : array_like
            Times, s (finite numbers, any shape).
        """
        t = real_array("t_s", t_s, "finite times (s), a number or an array")
        return ObstacleField.from_obstacles([self]).centers_at(t.reshape(-1))[0].reshape(
            *t.shape, 3)


@dataclass(frozen=True, eq=False)
class ObstacleField:
    """A set of spherical obstacles stored as arrays (K obstacles).

    Build it with :meth:`from_obstacles`; the arrays are read-only. Built from arrays, every
    one is checked as :class:`SphereObstacle` checks its fields (shapes of K rows, finite
    numbers, positive radii, valid ids) and stored as a read-only float copy (none is made
    of an array that already is one).

    Parameters
    ----------
    centers_m : ndarray, shape (K, 3)
        Centres at t = 0 s, m.
    velocities_mps : ndarray, shape (K, 3)
        Velocities, m/s.
    radii_m : ndarray, shape (K,)
        Protection radii, m.
    appears_s : ndarray, shape (K,)
        Times at which the obstacles become known, s.
    ids : tuple of str
        Identifiers.
    prediction : ndarray, shape (K, 6), optional
        Per obstacle ``epoch_s, turn_rate_rps, turn_for_s, margin_m, margin_rate_mps,
        margin_cap_m`` (:class:`SphereObstacle`; default: straight from t = 0, no margin).
    paths : tuple of SampledPath or None, optional
        Per obstacle its predicted path, or None (default: none has one).
    """

    centers_m: NDArray[np.float64]
    velocities_mps: NDArray[np.float64]
    radii_m: NDArray[np.float64]
    appears_s: NDArray[np.float64]
    ids: tuple[str, ...]
    prediction: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    paths: tuple[SampledPath | None, ...] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if not isinstance(self.ids, (tuple, list)):
            raise ValueError(f"ids: expected a tuple of K ids (str), got "
                             f"{type(self.ids).__name__}")
        k = len(self.ids)
        for i, id_ in enumerate(self.ids):
            if problem := id_problem(id_):
                raise ValueError(f"ids[{i}]: expected {problem}")
        set_ = object.__setattr__
        set_(self, "ids", tuple(self.ids))
        for name, width, what in (("centers_m", 3, "[x, y, z] (m)"),
                                  ("velocities_mps", 3, "[v_x, v_y, v_z] (m/s)"),
                                  ("prediction", len(_PREDICTION), f"[{', '.join(_PREDICTION)}]")):
            value = getattr(self, name)
            if value is not None:
                set_(self, name, _rows_of(name, value, k, width, what))
        for name in ("radii_m", "appears_s"):
            set_(self, name, _rows_of(name, getattr(self, name), k, None, "(one per id)"))
        if np.any(self.radii_m <= 0.0):
            raise ValueError(f"radii_m: expected positive radii, got "
                             f"{float(self.radii_m.min())!r}")
        if self.prediction is not None:
            pred = self.prediction
            for j, name in enumerate(_PREDICTION):
                col = pred[:, j]
                bad = np.isnan(col) | (col < 0 if name in _PREDICTION_NON_NEGATIVE
                                       else ~np.isfinite(col))
                if bad.any():
                    i = int(np.flatnonzero(bad)[0])
                    rule = ("a non-negative number (inf allowed)"
                            if name in _PREDICTION_NON_NEGATIVE else "a finite number")
                    raise ValueError(f"prediction[{i}, {j}]: expected {name} {rule}, got "
                                     f"{float(col[i])!r}")
        if self.paths is not None:
            if not isinstance(self.paths, (tuple, list)) or len(self.paths) != k:
                shown = (f"{len(self.paths)} entries" if isinstance(self.paths, (tuple, list))
                         else type(self.paths).__name__)
                raise ValueError(f"paths: expected {k} entries (one per id), got {shown}")
            for i, path in enumerate(self.paths):
                if path is not None and not isinstance(path, SampledPath):
                    raise ValueError(f"paths[{i}]: expected a SampledPath or None, got "
                                     f"{type(path).__name__}")
            set_(self, "paths", tuple(self.paths))
        self._defaults()

    @classmethod
    def _trusted(cls, centers_m: NDArray[np.float64], velocities_mps: NDArray[np.float64],
                 radii_m: NDArray[np.float64], appears_s: NDArray[np.float64],
                 ids: tuple[str, ...], prediction: NDArray[np.float64] | None = None,
                 paths: tuple[SampledPath | None, ...] | None = None) -> ObstacleField:
        """A field of arrays already checked (read-only float arrays of K rows, from checked
        obstacles or another field), built without the constructor's checks: the planner and
        the closed loop make a field or a subset of one at every replan."""
        self = object.__new__(cls)
        for name, value in (("centers_m", centers_m), ("velocities_mps", velocities_mps),
                            ("radii_m", radii_m), ("appears_s", appears_s), ("ids", ids),
                            ("prediction", prediction), ("paths", paths)):
            object.__setattr__(self, name, value)
        self._defaults()
        return self

    def _defaults(self) -> None:
        """Fill in the default prediction and paths."""
        if self.paths is None:
            object.__setattr__(self, "paths", (None,) * len(self.ids))
        if self.prediction is None:
            pred = np.zeros((len(self.ids), len(_PREDICTION)))
            pred[:, _PREDICTION.index("turn_for_s")] = np.inf
            pred[:, _PREDICTION.index("margin_cap_m")] = np.inf
            pred.setflags(write=False)
            object.__setattr__(self, "prediction", pred)

    @classmethod
    def from_obstacles(cls, obstacles: Iterable[SphereObstacle]) -> ObstacleField:
        """Stack validated :class:`SphereObstacle` objects into a field."""
        if isinstance(obstacles, SphereObstacle) or not isinstance(obstacles, Iterable):
            raise ValueError(f"obstacles: expected an iterable of SphereObstacle (a list), got "
                             f"{type(obstacles).__name__}")
        obs: Sequence[SphereObstacle] = tuple(obstacles)
        for i, ob in enumerate(obs):
            if not isinstance(ob, SphereObstacle):
                raise ValueError(f"obstacles[{i}]: expected a SphereObstacle, "
                                 f"got {type(ob).__name__}")
        def stack(values: list, width: int) -> NDArray[np.float64]:
            arr = np.array(values, dtype=float).reshape(len(obs), *((width,) if width else ()))
            arr.setflags(write=False)
            return arr
        prediction = operator.attrgetter(*_PREDICTION)  # one C call per obstacle
        return cls._trusted(stack([o.center_m for o in obs], 3),
                            stack([o.velocity_mps for o in obs], 3),
                            stack([o.radius_m for o in obs], 0),
                            stack([o.appears_s for o in obs], 0), tuple(o.id for o in obs),
                            stack([prediction(o) for o in obs], len(_PREDICTION)),
                            tuple(o.path for o in obs))

    def __len__(self) -> int:
        return len(self.ids)

    def obstacles(self) -> tuple[SphereObstacle, ...]:
        """The obstacles as :class:`SphereObstacle` objects."""
        return tuple(SphereObstacle(tuple(c), float(r), tuple(v), float(a), i,
                                    *(float(x) for x in pred), path)
                     for c, r, v, a, i, pred, path in zip(
                         self.centers_m, self.radii_m, self.velocities_mps, self.appears_s,
                         self.ids, self.prediction, self.paths, strict=True))

    def predicts_as(self, other: ObstacleField) -> bool:
        """Whether ``other`` predicts every obstacle exactly as this field does: the same
        centres, velocities, radii and prediction parameters bit for bit, in the same order,
        and the same path objects. Then :meth:`centers_at`, :meth:`margins_at` and the
        distances give the same numbers (ids and appearance times play no part in them).

        Parameters
        ----------
        other : ObstacleField
            The field to compare with.
        """
        if self is other:
            return True
        if len(self) != len(other) or any(a is not b for a, b in zip(self.paths, other.paths,
                                                                      strict=True)):
            return False
        return all(a.shape == b.shape and a.tobytes() == b.tobytes() for a, b in (
            (self.centers_m, other.centers_m), (self.velocities_mps, other.velocities_mps),
            (self.radii_m, other.radii_m), (self.prediction, other.prediction)))

    def known_at(self, t_s: float) -> ObstacleField:
        """The obstacles that have appeared by time ``t_s`` (``appears_s <= t_s``)."""
        keep = self.appears_s <= t_s
        if keep.all():
            return self
        return self._subset(keep)

    def _subset(self, keep: NDArray[np.bool_]) -> ObstacleField:
        def pick(a: NDArray[np.float64]) -> NDArray[np.float64]:
            out = a[keep]
            out.setflags(write=False)
            return out
        return ObstacleField._trusted(pick(self.centers_m), pick(self.velocities_mps),
                                      pick(self.radii_m), pick(self.appears_s),
                                      tuple(self.ids[i] for i in np.flatnonzero(keep)),
                                      pick(self.prediction),
                                      tuple(self.paths[i] for i in np.flatnonzero(keep)))

    @cached_property
    def is_static(self) -> NDArray[np.bool_]:
        """Which obstacles do not move (zero velocity and no path), (K,)."""
        pathed = np.array([p is not None for p in self.paths], dtype=bool)
        return ~(np.any(self.velocities_mps != 0.0, axis=1) | pathed)

    @cached_property
    def _static_tree(self) -> tuple[scipy.spatial.cKDTree, NDArray[np.intp]]:
        index = np.flatnonzero(self.is_static)
        return scipy.spatial.cKDTree(self.centers_m[index]), index

    def static_near(self, points_m: ArrayLike, distance_m: float | ArrayLike
                    ) -> NDArray[np.intp]:
        """Indices (sorted) of the static obstacles whose surface comes within ``distance_m``
        of any of the points (a k-d tree query, built once per field).

        Parameters
        ----------
        points_m : array_like, shape (M, 3)
            Positions, m.
        distance_m : float or array_like, shape (M,)
            Distance from the zone's surface, m (one per point, or one for all).

        Returns
        -------
        ndarray of int
            Indices into this field.
        """
        tree, index = self._static_tree
        pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if not index.size or not pts.shape[0]:
            return np.zeros(0, dtype=np.intp)
        r_max = self.radii_m[index].max()
        reach = np.broadcast_to(np.asarray(distance_m, dtype=float) + r_max, (pts.shape[0],))
        # the nearest few centres of every point in one query (a loop in C, no Python lists),
        # the ball query only for the points with that many within reach (there may be more);
        # the slack absorbs the rounding of the queries' distances (the exact test decides)
        slack = 1e-9 * (1.0 + float(np.abs(reach).max()))
        k = min(_NEAREST, index.size)
        dist, which = tree.query(pts, k=k, distance_upper_bound=float(reach.max()) + 2 * slack)
        dist, which = dist.reshape(-1, k), which.reshape(-1, k)
        within = dist <= (reach + slack)[:, None]
        point, column = np.nonzero(within)  # the (point, centre) pairs to test
        centre = which[point, column]
        crowded = np.flatnonzero(within[:, -1])
        if crowded.size:
            hits = tree.query_ball_point(pts[crowded], reach[crowded], return_sorted=False)
            count = [len(h) for h in hits]
            point = np.concatenate([point, np.repeat(crowded, count)])
            centre = np.concatenate([centre, *(np.asarray(h, dtype=np.intp) for h in hits)])
        if not point.size:
            return np.zeros(0, dtype=np.intp)
        # exact test of those pairs (the queries used the largest radius); no other pair can
        # pass it: its centre is farther than the point's reach
        cand = index[centre]
        rel = pts[point] - self.centers_m[cand]
        gap = np.sqrt(np.einsum("mj,mj->m", rel, rel)) - self.radii_m[cand]
        return np.unique(cand[gap <= reach[point] - r_max])

    def static_margin_m(self, points_m: ArrayLike) -> float:
        """Smallest distance from the points to the surface of a static obstacle, m (negative
        inside; inf without static obstacles): nearest centres from the k-d tree, then the
        exact margin of every obstacle that can be that close."""
        tree, index = self._static_tree
        pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
        if not index.size or not pts.shape[0]:
            return float("inf")
        d, _ = tree.query(pts, k=1)
        radii = self.radii_m[index]
        # no obstacle's margin is below min(d) - max(r); those within that of a point decide
        near = self.static_near(pts, float(d.min() - radii.min()) + 1e-6)  # (rounding)
        rel = pts[:, None, :] - self.centers_m[near][None]
        return float((np.sqrt(np.einsum("mkj,mkj->mk", rel, rel)) - self.radii_m[near]).min())

    def subset(self, keep: NDArray[np.bool_] | NDArray[np.intp]) -> ObstacleField:
        """The obstacles selected by a boolean mask (K,) or an index array."""
        mask = np.zeros(len(self), dtype=bool)
        mask[keep] = True
        return self if mask.all() else self._subset(mask)

    def centers_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Predicted centres at times ``t_s`` (N,), m; shape (K, N, 3) (module notes).

        A turn is an exact circular arc: after ``s = clip(t - epoch, 0, turn_for)`` of turning
        at rate ``w`` the horizontal displacement is ``R(s) v_h`` with
        ``R = [[sin(ws), cos(ws) - 1], [1 - cos(ws), sin(ws)]] / w``, and the velocity
        ``v_h`` rotated by ``ws``; the vertical speed is kept. An obstacle with a path is
        where its :class:`SampledPath` puts it.
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        epoch, centers, velocities, turning = self._straight_parts
        tau = t[None, :] - epoch                                            # (K, N)
        out = centers + velocities * tau[..., None]
        if turning.size:
            w = self.prediction[turning, 1][:, None]
            s = np.clip(tau[turning], 0.0, self.prediction[turning, 2][:, None])
            ws = w * s
            sin, one_minus_cos = np.sin(ws), 2.0 * np.sin(0.5 * ws) ** 2  # exact for small ws
            vx = self.velocities_mps[turning, 0][:, None]
            vy = self.velocities_mps[turning, 1][:, None]
            arc_x = (sin * vx - one_minus_cos * vy) / w
            arc_y = (one_minus_cos * vx + sin * vy) / w
            rest = np.maximum(tau[turning] - s, 0.0)  # straight on after the turn (>= 0)
            before = np.minimum(tau[turning], 0.0)    # straight back before the epoch (<= 0)
            cos = np.cos(ws)
            out[turning, :, 0] = (self.centers_m[turning, 0][:, None] + arc_x
                                  + (cos * vx - sin * vy) * rest + vx * before)
            out[turning, :, 1] = (self.centers_m[turning, 1][:, None] + arc_y
                                  + (sin * vx + cos * vy) * rest + vy * before)
        if self._paths is not None:
            out[self._paths[0]] = _centers_on_paths(self._paths[1], t)
        return out

    @cached_property
    def _straight_parts(self) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64], NDArray[np.intp]]:
        """:meth:`centers_at`'s views of the arrays, shaped to broadcast against the times
        (epochs (K, 1), centres and velocities (K, 1, 3)), and the turning obstacles: built
        once per field (the closed loop predicts every field many times: a few microseconds
        of a call of about ten)."""
        return (self.prediction[:, 0][:, None], self.centers_m[:, None, :],
                self.velocities_mps[:, None, :], np.flatnonzero(self.prediction[:, 1] != 0.0))

    @cached_property
    def _paths(self) -> tuple[NDArray[np.intp], _StackedPaths] | None:
        """The obstacles with a path and their paths stacked (None without paths)."""
        which = [k for k, p in enumerate(self.paths) if p is not None]
        if not which:
            return None
        return np.array(which, dtype=np.intp), _stack_paths([self.paths[k] for k in which])

    def straight_from(self, t_s: float, velocities_mps: dict[int, ArrayLike]) -> ObstacleField:
        """The same field with obstacles ``k`` (the keys) predicted straight from their
        predicted centre at ``t_s`` at the given velocity (m/s) from then on: no turn and no
        path; their margins are kept (epoch moved to ``t_s``: the margin restarts there)."""
        if not velocities_mps:
            return self
        now = self.centers_at(np.array([t_s]))[:, 0]
        centers = np.array(self.centers_m, dtype=float)
        velocities = np.array(self.velocities_mps, dtype=float)
        prediction = np.array(self.prediction, dtype=float)
        paths = list(self.paths)
        for k, v in velocities_mps.items():
            centers[k], velocities[k] = now[k], np.asarray(v, dtype=float)
            prediction[k, 0], prediction[k, 1] = t_s, 0.0
            paths[k] = None
        for arr in (centers, velocities, prediction):
            arr.setflags(write=False)
        return ObstacleField._trusted(centers, velocities, self.radii_m, self.appears_s,
                                      self.ids, prediction, tuple(paths))

    def margins_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Uncertainty margins at times ``t_s`` (N,), m; shape (K, N) (module notes)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        pred = self.prediction
        tau = np.maximum(t[None, :] - pred[:, 0][:, None], 0.0)
        grown = np.hypot(pred[:, 3][:, None], pred[:, 4][:, None] * tau)
        return np.minimum(grown, pred[:, 5][:, None])

    def speed_bounds_mps(self) -> NDArray[np.float64]:
        """The largest speed of each centre at any time, m/s; shape (K,): its speed (a turn
        keeps it), or its path's :attr:`SampledPath.speed_bound_mps`."""
        v = np.sqrt(np.einsum("kj,kj->k", self.velocities_mps, self.velocities_mps))
        for k, path in enumerate(self.paths):
            if path is not None:
                v[k] = path.speed_bound_mps
        return v

    @property
    def max_margin_m(self) -> float:
        """The largest uncertainty margin any obstacle can reach, m (0 without obstacles)."""
        if not len(self):
            return 0.0
        pred = self.prediction
        reach = np.where(pred[:, 4] > 0.0, pred[:, 5], np.minimum(pred[:, 3], pred[:, 5]))
        return float(reach.max())

    def center_distance_m(self, points_m: ArrayLike, t_s: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to each obstacle's centre at the point's time.

        Parameters
        ----------
        points_m : array_like, shape (N, 3)
            Positions, m.
        t_s : array_like, shape (N,)
            The time of each position, s.

        Returns
        -------
        ndarray, shape (K, N)
        """
        return self._center_distance(*_points_and_times(points_m, t_s))

    def _center_distance(self, points_m: NDArray[np.float64], t_s: NDArray[np.float64]
                         ) -> NDArray[np.float64]:
        """:meth:`center_distance_m` of checked points (N, 3) and times (N,)."""
        rel = np.asarray(points_m, dtype=float)[None, :, :] - self.centers_at(t_s)
        return np.sqrt(np.einsum("knj,knj->kn", rel, rel))

    def surface_distance_m(self, points_m: ArrayLike, t_s: ArrayLike) -> NDArray[np.float64]:
        """Distance to the nearest point of each sphere (negative inside), m; shape (K, N).

        Parameters
        ----------
        points_m : array_like, shape (N, 3)
            Positions, m.
        t_s : array_like, shape (N,)
            The time of each position, s.
        """
        return self._surface_distance(*_points_and_times(points_m, t_s))

    def _surface_distance(self, points_m: NDArray[np.float64], t_s: NDArray[np.float64]
                          ) -> NDArray[np.float64]:
        """:meth:`surface_distance_m` of checked points (N, 3) and times (N,)."""
        return self._center_distance(points_m, t_s) - self.radii_m[:, None]

    def surface_distance_and_direction(
        self, points_m: NDArray[np.float64], t_s: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Surface distances (K, N) and their gradients with respect to the points (K, N, 3).

        The gradient is the unit vector from the centre to the point; at the centre itself
        (a measure-zero case) it is taken as +z so that it stays finite.
        """
        rel = points_m[None, :, :] - self.centers_at(t_s)
        dist = np.sqrt(np.einsum("knj,knj->kn", rel, rel))
        safe = np.where(dist > 1e-9, dist, 1.0)
        direction = rel / safe[..., None]
        at_centre = dist <= 1e-9
        if at_centre.any():
            direction[at_centre] = (0.0, 0.0, 1.0)
        return dist - self.radii_m[:, None], direction


def _rows_of(name: str, value: ArrayLike, k: int, width: int | None,
             what: str) -> NDArray[np.float64]:
    """A field's array of ``k`` rows (``width`` columns, or one number per row for None) of
    finite numbers (inf where ``prediction`` allows it, checked after), as a read-only float
    array: the array itself when it already is one."""
    arr = np.asarray(value)
    want = (k,) if width is None else (k, width)
    if arr.dtype.kind not in "iuf" or arr.shape != want or (
            name != "prediction" and not np.all(np.isfinite(arr))):
        shown = (arr.tolist() if arr.dtype.kind in "biufc" and arr.size <= 12
                 else f"shape {arr.shape}" if arr.dtype.kind in "biufc" else repr(value))
        raise ValueError(f"{name}: expected {'' if name == 'prediction' else 'finite '}numbers "
                         f"{what} of shape {want} (K = {k} ids), got {shown}")
    if arr.dtype != np.float64 or arr.flags.writeable or not arr.flags.c_contiguous:
        arr = np.array(arr, dtype=float)
        arr.setflags(write=False)
    return arr
