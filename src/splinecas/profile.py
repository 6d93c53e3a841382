"""The velocity-profile parameterisation of a local trajectory (paper, sections IV-B and IV-C).

Each earth axis has a velocity spline over the horizon ``t_h``::

    v(t) = sum_i c_i N_i(s(t)),   s(t) = a + (b - a) t / t_h,

where ``N_i`` is the spline basis on its domain ``[a, b]`` (the paper's degree-6 Bezier has 7
control points on ``[0, 1]``). Acceleration and jerk are derivatives with the chain-rule factor
``(b - a) / t_h`` per order, and the position is the cumulative integral (the errata's fix of
eq. 22) plus the initial position.

The initial velocity, acceleration and jerk fix the first three control points per axis
(eq. 26 and its B-spline generalisation): with ``D0`` the 3 x M matrix of basis value, first and
second time derivative at ``t = 0``, ``D0 c = [v0, a0, j0]`` is solved for ``c_0..c_2`` given the
rest. The control points are therefore an affine map of the free coefficients ``z``::

    c = E @ ic + F @ z,

and every sampled quantity is ``X = X_ic @ ic + X_free @ z`` with matrices computed once per
(basis, horizon, grid). A trajectory is then a few small matrix products.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import planner_size_problem, real_number, real_rows
from .splines import SplineBasis

__all__ = ["ProfileGrid", "TrajectorySamples", "support_spans"]


@dataclass(frozen=True)
class TrajectorySamples:
    """Sampled trajectory: arrays of shape (..., N + 1, 3) on the grid ``t_s`` (plan-relative).

    Parameters
    ----------
    position_m : ndarray
        Positions, m.
    velocity_mps : ndarray
        Velocities, m/s.
    acceleration_mps2 : ndarray
        Accelerations, m/s^2.
    jerk_mps3 : ndarray
        Jerks, m/s^3.
    """

    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    acceleration_mps2: NDArray[np.float64]
    jerk_mps3: NDArray[np.float64]


def support_spans(*maps: NDArray[np.float64]) -> NDArray[np.int64]:
    """Runs of rows that touch the same range of coefficients, for block-sparse products.

    A B-spline basis has local support: a grid point's velocity and acceleration depend on
    ``degree + 1`` consecutive coefficients only. The solver's Gauss-Newton Hessian sums one
    small block per run instead of the full matrix per point.

    Parameters
    ----------
    *maps : ndarray, shape (N, n)
        Affine maps with the same rows (e.g. velocity and acceleration).

    Returns
    -------
    ndarray of int64, shape (S, 4)
        One row ``[k0, k1, first, count]`` per run: rows ``k0 <= k < k1`` have all their
        nonzeros in columns ``first .. first + count - 1`` of every map (``count`` 0 for rows
        that are zero everywhere).
    """
    nonzero = np.zeros(np.shape(maps[0]), dtype=bool)
    for m in maps:
        nonzero |= np.asarray(m) != 0.0
    n_rows, n_cols = nonzero.shape
    any_ = nonzero.any(axis=1)
    first = np.where(any_, np.argmax(nonzero, axis=1), 0)
    count = np.where(any_, n_cols - np.argmax(nonzero[:, ::-1], axis=1) - first, 0)
    change = np.flatnonzero((np.diff(first) != 0) | (np.diff(count) != 0)) + 1
    k0 = np.concatenate([[0], change])
    k1 = np.concatenate([change, [n_rows]])
    return np.stack([k0, k1, first[k0], count[k0]], axis=1).astype(np.int64)


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ProfileGrid:
    """Basis matrices of a velocity-profile parameterisation on a fixed time grid.

    Parameters
    ----------
    basis : SplineBasis
        The velocity spline basis (B-spline, NURBS or Bezier); its first three basis functions'
        value and first two derivatives at the domain start must be independent.
    horizon_s : float
        Planning horizon ``t_h``, s.
    step_s : float
        Grid step, s; ``horizon_s / step_s`` must be a whole number N (within 1e-9).

    Attributes
    ----------
    t_s : ndarray, shape (N + 1,)
        Grid times from the start of the plan, ``0, step_s, ..., horizon_s``.
    n_free : int
        Free coefficients per axis (control points minus three).
    """

    basis: SplineBasis
    horizon_s: float
    step_s: float
    t_s: NDArray[np.float64] = field(init=False, repr=False)
    n_free: int = field(init=False)
    # affine maps: sample = *_ic @ ic + *_free @ z, shapes (N+1, 3) and (N+1, n_free)
    pos_ic: NDArray[np.float64] = field(init=False, repr=False)
    pos_free: NDArray[np.float64] = field(init=False, repr=False)
    vel_ic: NDArray[np.float64] = field(init=False, repr=False)
    vel_free: NDArray[np.float64] = field(init=False, repr=False)
    acc_ic: NDArray[np.float64] = field(init=False, repr=False)
    acc_free: NDArray[np.float64] = field(init=False, repr=False)
    jerk_ic: NDArray[np.float64] = field(init=False, repr=False)
    jerk_free: NDArray[np.float64] = field(init=False, repr=False)
    ic_map: NDArray[np.float64] = field(init=False, repr=False)    # E, (M, 3)
    free_map: NDArray[np.float64] = field(init=False, repr=False)  # F, (M, n_free)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # (unpickled arrays are writable again: the grid's matrices stay read-only, as built)
        self.__dict__.update(state)
        for value in state.values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            elif isinstance(value, tuple):
                for item in value:
                    if isinstance(item, np.ndarray):
                        item.setflags(write=False)

    def __post_init__(self) -> None:
        if not isinstance(self.basis, SplineBasis):
            raise ValueError(f"basis: expected a SplineBasis, got {type(self.basis).__name__}")
        for name in ("horizon_s", "step_s"):
            object.__setattr__(self, name, real_number(name, getattr(self, name), positive=True))
        if size := planner_size_problem(self.horizon_s, self.step_s):
            raise ValueError(f"{size[0]}: expected {size[1]}")
        n_steps = round(self.horizon_s / self.step_s)
        if n_steps < 1 or abs(n_steps * self.step_s - self.horizon_s) > 1e-9 * self.horizon_s:
            raise ValueError(f"step_s: expected horizon_s / step_s to be a whole number, got "
                             f"{self.horizon_s} / {self.step_s}")
        m = self.basis.n_basis
        if self.basis.degree < 2:
            raise ValueError(f"basis: expected degree >= 2 (the initial jerk needs a second "
                             f"derivative), got degree {self.basis.degree}")
        if m < 4:
            raise ValueError(f"basis: expected at least 4 control points (3 are fixed by the "
                             f"initial conditions), got {m}")
        a, b = self.basis.domain
        rate = (b - a) / self.horizon_s  # ds/dt
        t = np.linspace(0.0, self.horizon_s, n_steps + 1)
        s = a + rate * t
        s[-1] = b

        # Initial conditions: D0 c = [v0, a0, j0] for each axis.
        start = np.array([a])
        per_tau = [self.basis.matrix(start, d) for d in range(3)]
        # whether the basis fixes them does not depend on the horizon (the rows' factors
        # rate**d): tested on the rows in tau, each scaled to unit length (a long horizon
        # made the time rows' determinant tiny, and the basis was blamed)
        rows = np.vstack(per_tau)[:, :3]
        norms = np.linalg.norm(rows, axis=1)
        if not np.all(norms > 0) or abs(np.linalg.det(rows / norms[:, None])) < 1e-12:
            raise ValueError("basis: the first three basis functions do not determine the "
                             "initial velocity, acceleration and jerk")
        d0 = np.vstack([per_tau[0], per_tau[1] * rate, per_tau[2] * rate**2])
        fixed = d0[:, :3]
        inv = np.linalg.inv(fixed)
        ic_map = np.zeros((m, 3))
        ic_map[:3] = inv
        free_map = np.zeros((m, m - 3))
        free_map[:3] = -inv @ d0[:, 3:]
        free_map[3:] = np.eye(m - 3)

        value = self.basis.matrix(s, 0)
        first = self.basis.matrix(s, 1) * rate
        second = self.basis.matrix(s, 2) * rate**2
        integral = self.basis.integral(s) / rate
        set_ = object.__setattr__
        set_(self, "t_s", _frozen(t))
        set_(self, "n_free", m - 3)
        set_(self, "ic_map", _frozen(ic_map))
        set_(self, "free_map", _frozen(free_map))
        for name, mat in (("pos", integral), ("vel", value), ("acc", first), ("jerk", second)):
            set_(self, f"{name}_ic", _frozen(mat @ ic_map))
            set_(self, f"{name}_free", _frozen(mat @ free_map))

    def same_as(self, other: ProfileGrid) -> bool:
        """Whether ``other`` has the same basis, horizon and step (so the same matrices)."""
        return self is other or (self.basis == other.basis and self.horizon_s == other.horizon_s
                                 and self.step_s == other.step_s)

    @functools.cached_property
    def solver_spans(self) -> NDArray[np.int64]:
        """:func:`support_spans` of the velocity and acceleration maps on rows 1..N."""
        spans = support_spans(self.vel_free[1:], self.acc_free[1:])
        spans.setflags(write=False)
        return spans

    @functools.cached_property
    def _stacked_maps(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The maps of position, velocity, acceleration and jerk stacked by rows: the initial
        conditions' (4 (N + 1), 3) and the free coefficients' (4 (N + 1), n_free)."""
        return (_frozen(np.vstack([self.pos_ic, self.vel_ic, self.acc_ic, self.jerk_ic])),
                _frozen(np.vstack([self.pos_free, self.vel_free, self.acc_free,
                                   self.jerk_free])))

    @functools.cached_property
    def _solver_maps(self) -> tuple[NDArray[np.float64], ...]:
        """The maps of rows 1..N as the solver's kernel takes them: ``pos_free``,
        ``vel_free``, ``acc_free`` and ``pos_free.T``, C-contiguous and writable (one kernel
        signature; the grid's own arrays are read-only, and copying them on every solve took
        a tenth of a short one). The kernels only read them; nothing else may write them."""
        return tuple(np.array(m, order="C") for m in (
            self.pos_free[1:], self.vel_free[1:], self.acc_free[1:], self.pos_free[1:].T))

    @property
    def n_steps(self) -> int:
        """Number of grid steps N (the grid has N + 1 points)."""
        return len(self.t_s) - 1

    def control_points(self, initial: ArrayLike, free: ArrayLike) -> NDArray[np.float64]:
        """Control points ``c = E ic + F z`` of shape (..., M, 3).

        Parameters
        ----------
        initial : array_like, shape (..., 3, 3)
            Rows: initial velocity (m/s), acceleration (m/s^2), jerk (m/s^3); columns: axes.
        free : array_like, shape (..., n_free, 3)
            Free coefficients, m/s.
        """
        ic, z = self._initial(initial), self._free(free)
        self._batch(("initial", ic.shape[:-2]), ("free", z.shape[:-2]))
        return self.ic_map @ ic + self.free_map @ z

    # Checks of sample, control_points and fit: shapes and numbers (not finiteness: a
    # diverged solve's NaN coefficients are sampled, and ranked unsafe, not refused)
    def _initial(self, initial: ArrayLike) -> NDArray[np.float64]:
        ic = real_rows("initial", initial, 3, "(rows: velocity, acceleration, jerk; columns: "
                       "axes)", finite=False)
        if ic.ndim < 2 or ic.shape[-2] != 3:
            raise ValueError(f"initial: expected shape (..., 3, 3) (rows: velocity, "
                             f"acceleration, jerk; columns: axes), got shape {ic.shape}")
        return ic

    def _free(self, free: ArrayLike) -> NDArray[np.float64]:
        z = real_rows("free", free, 3, "(rows: free coefficients; columns: axes)",
                      finite=False)
        if z.ndim < 2 or z.shape[-2] != self.n_free:
            raise ValueError(f"free: expected shape (..., {self.n_free}, 3) (n_free = "
                             f"{self.n_free} coefficients per axis), got shape {z.shape}")
        return z

    @staticmethod
    def _batch(*shapes: tuple[str, tuple[int, ...]]) -> None:
        try:
            np.broadcast_shapes(*(shape for _, shape in shapes))
        except ValueError:
            told = ", ".join(f"{name} {shape}" for name, shape in shapes)
            raise ValueError(f"{shapes[-1][0]}: expected batch shapes that broadcast "
                             f"together, got {told}") from None

    def sample(self, position0_m: ArrayLike, initial: ArrayLike,
               free: ArrayLike) -> TrajectorySamples:
        """Position, velocity, acceleration and jerk on the grid, shape (..., N + 1, 3).

        Parameters
        ----------
        position0_m : array_like, shape (..., 3)
            Position at the start of the plan, m.
        initial : array_like, shape (..., 3, 3)
            Initial velocity, acceleration and jerk (rows) per axis (columns).
        free : array_like, shape (..., n_free, 3)
            Free coefficients.
        """
        p0 = real_rows("position0_m", position0_m, 3, "[x, y, z] (m)", finite=False)
        ic, z = self._initial(initial), self._free(free)
        self._batch(("position0_m", p0.shape[:-1]), ("initial", ic.shape[:-2]),
                    ("free", z.shape[:-2]))
        return self._sample(p0, ic, z)

    def _sample(self, position0_m: NDArray[np.float64], initial: NDArray[np.float64],
                free: NDArray[np.float64]) -> TrajectorySamples:
        """:meth:`sample` of arrays of the right shapes (a planner's few per replan)."""
        ic = np.asarray(initial, float)
        z = np.asarray(free, float)
        p0 = np.asarray(position0_m, float)[..., None, :]
        # two products for the four quantities (the maps stacked: each row's sums are those
        # of its own map, the same numbers) instead of eight, and the sums in the order
        # ``p0 + ic part + free part``
        ic_maps, free_maps = self._stacked_maps
        n = self.pos_ic.shape[0]
        fixed = ic_maps @ ic
        moving = free_maps @ z
        pos = p0 + fixed[..., :n, :] + moving[..., :n, :]
        rest = fixed[..., n:, :] + moving[..., n:, :]
        return TrajectorySamples(pos, rest[..., :n, :], rest[..., n:2 * n, :],
                                 rest[..., 2 * n:, :])

    def fit_matrix(self, velocity_weight_s: float, every: int = 1,
                   acceleration_weight_s2: float = 0.0) -> NDArray[np.float64]:
        """Least-squares operator for :meth:`fit` on grid rows ``every, 2 every, ...``.

        Computed on demand; cache it when reused.
        """
        rows = slice(every, None, every)
        a = np.vstack([self.pos_free[rows], velocity_weight_s * self.vel_free[rows],
                       acceleration_weight_s2 * self.acc_free[rows]])
        return np.linalg.pinv(a)

    def fit(self, position0_m: ArrayLike, initial: ArrayLike, target_position_m: ArrayLike,
            target_velocity_mps: ArrayLike, *, velocity_weight_s: float = 5.0,
            operator: NDArray[np.float64] | None = None, every: int = 1,
            target_acceleration_mps2: ArrayLike | None = None,
            acceleration_weight_s2: float = 0.0) -> NDArray[np.float64]:
        """Free coefficients whose trajectory best matches target samples.

        Minimises ``sum |p - p*|^2 + w^2 |v - v*|^2 + w_a^2 |a - a*|^2`` over grid points 1..N
        with the initial conditions held exactly (a zero ``a*`` when no target acceleration is
        given: a smoothing term). Only grid rows ``every, 2 every, ..., N`` are fitted.

        Parameters
        ----------
        position0_m : array_like, shape (..., 3)
            Start position, m.
        initial : array_like, shape (..., 3, 3)
            Initial velocity, acceleration and jerk.
        target_position_m, target_velocity_mps : array_like
            Targets on the whole grid, shape (..., N + 1, 3), or on the fitted rows only,
            shape (..., N // every, 3); the two are told apart by their length.
        velocity_weight_s : float
            Weight ``w`` of velocity errors relative to position errors, s.
        operator : ndarray, optional
            A precomputed ``fit_matrix(velocity_weight_s, every, acceleration_weight_s2)``.
        every : int
            Fit every ``every``-th grid row (must divide N).
        target_acceleration_mps2 : array_like, optional
            Target accelerations, shaped like the targets.
        acceleration_weight_s2 : float
            Weight ``w_a`` of acceleration errors, s^2.

        Returns
        -------
        ndarray, shape (..., n_free, 3)
        """
        if isinstance(every, bool) or not isinstance(every, int) or every < 1 \
                or self.n_steps % every:
            raise ValueError(f"every: expected a positive integer dividing {self.n_steps}, "
                             f"got {every!r}")
        op = (self.fit_matrix(velocity_weight_s, every, acceleration_weight_s2)
              if operator is None else operator)
        ic = np.asarray(initial, float)
        p0 = np.asarray(position0_m, float)[..., None, :]
        rows = slice(every, None, every)
        n_fit = self.n_steps // every

        def fitted_rows(name: str, value: ArrayLike) -> NDArray[np.float64]:
            arr = np.asarray(value, float)
            if arr.ndim >= 2 and arr.shape[-1] == 3 and arr.shape[-2] == self.n_steps + 1:
                return arr[..., rows, :]
            if arr.ndim >= 2 and arr.shape[-1] == 3 and arr.shape[-2] == n_fit:
                return arr
            raise ValueError(f"{name}: expected shape (..., {self.n_steps + 1}, 3) (the grid) "
                             f"or (..., {n_fit}, 3) (the fitted rows), got {arr.shape}")

        tp = fitted_rows("target_position_m", target_position_m)
        tv = fitted_rows("target_velocity_mps", target_velocity_mps)
        rp = tp - p0 - self.pos_ic[rows] @ ic
        rv = tv - self.vel_ic[rows] @ ic
        ta = (np.zeros_like(tv) if target_acceleration_mps2 is None
              else fitted_rows("target_acceleration_mps2", target_acceleration_mps2))
        ra = ta - self.acc_ic[rows] @ ic
        rhs = np.concatenate([rp, velocity_weight_s * rv, acceleration_weight_s2 * ra], axis=-2)
        if rhs.ndim == 2:
            return op @ rhs
        # A batch: one matrix product with the batch and the axes as columns.
        cols = np.moveaxis(rhs, -2, 0)
        z = op @ cols.reshape(cols.shape[0], -1)
        return np.moveaxis(z.reshape(op.shape[0], *cols.shape[1:]), 0, -2)
