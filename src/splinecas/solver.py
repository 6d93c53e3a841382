"""The gradient solve of one replan: Levenberg-Marquardt on a Gauss-Newton model of the cost.

The free coefficients ``z`` (``n_free x 3``, flattened row-major) enter the sampled trajectory
affinely (:mod:`splinecas.profile`), so the cost's structure is known exactly:

- the tracking terms are a constant quadratic with Hessian ``H_track``;
- every penalty is ``Y(d(x))`` with ``Y'' > 0``; for the limits, dropping the second
  derivatives of the margins ``d`` gives the Gauss-Newton curvature ``Y''(d) grad d grad d^T``;
  for the obstacles the Hessian in position is exact (``cost.CurvatureTerms``).

So ``H = H_track + H_penalties`` is a good model of the cost, available at the price of one
pass over the grid. Each iteration solves ``(H + mu H_track) s = -g``, whose
damping is scaled by the tracking Hessian (the natural metric of the coefficients). It
accepts the step if the cost decreases and adapts ``mu`` from the ratio of actual to
predicted decrease (Nielsen's rule). With 12 unknowns the linear algebra is negligible, and
the solve typically takes 3-20 iterations. That replaced SciPy's L-BFGS-B, which cost about
6 ms of bookkeeping per iteration here (SciPy 1.17) on top of 30-100 iterations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .cost import CostProblem, CostTerms

__all__ = ["AffineTrajectory", "SolveResult", "levenberg_marquardt"]


@dataclass(frozen=True, eq=False)
class AffineTrajectory:
    """Sampled trajectory as an affine map of the free coefficients, rows 1..N of the grid.

    ``position = pos0 + P @ z`` (and likewise velocity with ``V``, acceleration with ``A``),
    ``P, V, A`` of shape (N, n_free), offsets of shape (N, 3).
    """

    pos0: NDArray[np.float64]
    vel0: NDArray[np.float64]
    acc0: NDArray[np.float64]
    p: NDArray[np.float64]
    v: NDArray[np.float64]
    a: NDArray[np.float64]
    spans: NDArray[np.int64] | None = None  # profile.support_spans(v, a), if precomputed

    def sample(self, z: NDArray[np.float64]):
        return self.pos0 + self.p @ z, self.vel0 + self.v @ z, self.acc0 + self.a @ z


@dataclass(frozen=True)
class SolveResult:
    """Outcome of :func:`levenberg_marquardt`."""

    z: NDArray[np.float64]
    cost: float
    iterations: int
    status: str  # "optimal", "iteration-limit", "time-limit"
    message: str
    hessian: NDArray[np.float64] | None = None  # the last model Hessian
    terms: CostTerms | None = None  # the cost terms at z, when the solver has them


def _gradient(problem: CostProblem, traj: AffineTrajectory, z: NDArray[np.float64]):
    pos, vel, acc = traj.sample(z)
    f, gp, gv, ga = problem.value_and_gradient(pos, vel, acc)
    return f, (traj.p.T @ gp + traj.v.T @ gv + traj.a.T @ ga).ravel()


def _gradient_and_hessian(problem: CostProblem, traj: AffineTrajectory,
                          h_track: NDArray[np.float64], z: NDArray[np.float64]):
    pos, vel, acc = traj.sample(z)
    f, (gp, gv, ga), c = problem.value_gradient_curvature(pos, vel, acc)
    grad = traj.p.T @ gp + traj.v.T @ gv + traj.a.T @ ga  # (n_free, 3)
    m = z.shape[0]
    # Obstacles: sum_n P_ni P_nj C_n[a, b]
    h = np.einsum("ni,nj,nab->iajb", traj.p, traj.p, c.position, optimize=True)
    # Limits: J[n, q, (i, a)] = dq/dv_a V_ni + dq/da_a A_ni, weighted by Y''.
    jac = (c.d_velocity[:, :, None, :] * traj.v[:, None, :, None]
           + c.d_acceleration[:, :, None, :] * traj.a[:, None, :, None])
    jac = jac.reshape(-1, 3 * m) * np.sqrt(c.limit_weights).reshape(-1, 1)
    h = h.reshape(3 * m, 3 * m) + jac.T @ jac
    last = traj.v[-1]
    h += np.einsum("i,j,ab->iajb", last, last, c.terminal_velocity).reshape(3 * m, 3 * m)
    return f, grad.ravel(), h + h_track


def levenberg_marquardt(problem: CostProblem, traj: AffineTrajectory,
                        h_track: NDArray[np.float64], z0: NDArray[np.float64], *,
                        max_iterations: int, deadline: float = math.inf,
                        rel_tol: float = 1e-7,
                        model_hessian: NDArray[np.float64] | None = None) -> SolveResult:
    """Minimise the cost over the free coefficients from ``z0``.

    Parameters
    ----------
    problem : CostProblem
        The cost of this replan.
    traj : AffineTrajectory
        The trajectory's affine dependence on ``z``.
    h_track : ndarray, shape (3 n_free, 3 n_free)
        Hessian of the tracking terms (constant), also the damping metric.
    z0 : ndarray, shape (n_free, 3)
        Starting coefficients.
    max_iterations : int
        Iteration budget (accepted and rejected steps both count).
    deadline : float
        ``time.perf_counter()`` value after which the solve stops.
    rel_tol : float
        Converged when a step's decrease is below ``rel_tol * (1 + |J|)``.
    model_hessian : ndarray, shape (3 n_free, 3 n_free), optional
        Model Hessian for the first step instead of the one at ``z0`` (the planner's polish
        starts with the presolve's: the same cost sampled more coarsely, near the same point).
        If its step fails, the model at ``z0`` replaces it, without raising the damping.
    """
    shape = z0.shape
    z = z0.ravel().copy()
    borrowed = model_hessian is not None  # until its step fails or one is accepted
    if borrowed:
        f, g = _gradient(problem, traj, z.reshape(shape))
        h = np.array(model_hessian, dtype=float)
    else:
        f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
    mu, nu = 1.0, 2.0  # start half-damped: seeds are often far from the optimum
    status, message = "iteration-limit", "iteration budget reached"
    it = 0
    while it < max_iterations:
        if time.perf_counter() > deadline:
            status, message = "time-limit", "time budget reached"
            break
        it += 1
        try:
            # Cholesky both solves and proves the damped model positive definite.
            chol = np.linalg.cholesky(h + mu * h_track)
            step = -np.linalg.solve(chol.T, np.linalg.solve(chol, g))
        except np.linalg.LinAlgError:
            if borrowed:  # the given model does not fit here: make the model at z
                f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
                borrowed = False
                continue
            mu, nu = mu * nu, nu * 2.0
            continue
        predicted = -(g @ step + 0.5 * step @ (h @ step))
        if not (math.isfinite(predicted) and predicted > 0):
            status, message = "optimal", "no descent direction left (stationary point)"
            break
        if mu <= 1.0 and predicted <= rel_tol * (1.0 + abs(f)):
            # At most half-damped, the model promises no decrease worth a trial point.
            status, message = "optimal", "predicted decrease below tolerance"
            break
        z_new = z + step
        pos, vel, acc = traj.sample(z_new.reshape(shape))
        f_new = float(problem.batch_total(pos[None], vel[None], acc[None])[0])
        actual = f - f_new
        if math.isfinite(f_new) and actual > 0:
            z = z_new
            if actual <= rel_tol * (1.0 + abs(f)) or predicted <= rel_tol * (1.0 + abs(f)):
                f = f_new
                status, message = "optimal", "relative decrease below tolerance"
                break
            f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
            borrowed = False
            rho = actual / predicted
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        elif borrowed:  # the given model's step failed: make the model at z instead
            f, g, h = _gradient_and_hessian(problem, traj, h_track, z.reshape(shape))
            borrowed = False
        else:
            mu, nu = mu * nu, nu * 2.0
            if mu > 1e12:
                status, message = "optimal", "no decrease possible (local minimum)"
                break
    return SolveResult(z.reshape(shape), float(f), it, status, message, h)
