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

from . import kernels
from .cost import CostProblem, CostTerms
from .profile import support_spans

__all__ = ["AffineTrajectory", "SolveResult", "levenberg_marquardt"]


@dataclass(frozen=True, eq=False)
class AffineTrajectory:
    """Sampled trajectory as an affine map of the free coefficients, rows 1..N of the grid.

    ``position = pos0 + P @ z`` (and likewise velocity with ``V``, acceleration with ``A``).

    Parameters
    ----------
    pos0, vel0, acc0 : ndarray, shape (N, 3)
        Offsets (the initial conditions' part), m, m/s, m/s^2.
    p, v, a : ndarray, shape (N, n_free)
        Maps of the free coefficients.
    spans : ndarray of int, optional
        :func:`splinecas.profile.support_spans` of ``v`` and ``a``, if precomputed.
    p_t : ndarray, shape (n_free, N), optional
        ``p.T`` as a C-contiguous array, if precomputed (the planner keeps one per grid).
    """

    pos0: NDArray[np.float64]
    vel0: NDArray[np.float64]
    acc0: NDArray[np.float64]
    p: NDArray[np.float64]
    v: NDArray[np.float64]
    a: NDArray[np.float64]
    spans: NDArray[np.int64] | None = None  # profile.support_spans(v, a), if precomputed
    p_t: NDArray[np.float64] | None = None  # p.T, C-contiguous, if precomputed

    def sample(self, z: NDArray[np.float64]):
        return self.pos0 + self.p @ z, self.vel0 + self.v @ z, self.acc0 + self.a @ z


@dataclass(frozen=True)
class SolveResult:
    """Outcome of :func:`levenberg_marquardt`.

    Parameters
    ----------
    z : ndarray, shape (n_free, 3)
        The coefficients found.
    cost : float
        Their cost.
    iterations : int
        Iterations taken.
    status : str
        ``"optimal"``, ``"iteration-limit"`` or ``"time-limit"``.
    message : str
        Why the solve stopped.
    hessian : ndarray or None
        The last model Hessian.
    terms : CostTerms or None
        The cost terms at ``z``.
    """

    z: NDArray[np.float64]
    cost: float
    iterations: int
    status: str  # "optimal", "iteration-limit", "time-limit"
    message: str
    hessian: NDArray[np.float64] | None = None  # the last model Hessian
    terms: CostTerms | None = None  # the cost terms at z, when the solver has them


_LM_MESSAGES = {1: "no descent direction left (stationary point)",
                2: "relative decrease below tolerance",
                3: "no decrease possible (local minimum)",
                4: "predicted decrease below tolerance"}


def levenberg_marquardt(problem: CostProblem, traj: AffineTrajectory,
                        h_track: NDArray[np.float64], z0: NDArray[np.float64], *,
                        max_iterations: int, deadline: float = math.inf,
                        rel_tol: float = 1e-7,
                        model_hessian: NDArray[np.float64] | None = None) -> SolveResult:
    """Minimise the cost over the free coefficients from ``z0``.

    The whole solve runs in one compiled call (``kernels._lm_kernel``) when ``deadline`` is
    infinite; otherwise in calls of as many iterations as fit in half the time left (at the
    slowest iteration seen), the deadline checked before each.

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

    Returns
    -------
    SolveResult
    """
    kernel = kernels.need("_lm_kernel")
    z = np.array(z0, dtype=np.float64, order="C")  # (a copy: the kernel writes it)
    nz = z.size
    g = np.empty(nz)
    st = np.zeros(1, kernels.LM_STATE)
    terms = np.zeros(kernels.N_TERMS)
    if model_hessian is not None:
        h = np.array(model_hessian, dtype=np.float64, order="C")  # (the kernel writes it)
        st["initialised"] = 2
    else:
        h = np.empty((nz, nz))
    pf, vf, af = _f64(traj.p), _f64(traj.v), _f64(traj.a)
    spans = traj.spans if traj.spans is not None else support_spans(vf, af)
    if not (spans.dtype == np.int64 and spans.flags.c_contiguous and spans.flags.writeable):
        spans = np.require(spans, np.int64, ("C", "W"))  # writable: one kernel signature
    p_t = _f64(traj.p_t if traj.p_t is not None else pf.T)
    args = (_f64(traj.pos0), _f64(traj.vel0), _f64(traj.acc0), p_t, pf,
            vf, af, spans, _f64(h_track), problem.params, *problem._arrays)
    max_it = int(max_iterations)
    rel_tol = float(rel_tol)
    timed_out = False
    if math.isinf(deadline):
        kernel(z, g, h, st, terms, *args, max_it, max_it, rel_tol)
    else:
        kernel(z, g, h, st, terms, *args, 0, max_it, rel_tol)  # initial point
        # Each call runs as many iterations as fit in half the time left, at the slowest
        # iteration seen (one call costs about 20 us of argument handling: one iteration per
        # call made a solve of 60 iterations 1.3 ms slower).
        per_iteration = 0.0
        while (done := int(st[0]["iterations"])) < max_it and st[0]["status"] == 0:
            now = time.perf_counter()
            if now > deadline:
                timed_out = True
                break
            steps = 1 if per_iteration <= 0.0 else int(0.5 * (deadline - now) / per_iteration)
            steps = max(1, min(steps, max_it - done))
            kernel(z, g, h, st, terms, *args, steps, max_it, rel_tol)
            ran = int(st[0]["iterations"]) - done
            if ran:
                per_iteration = max(per_iteration, (time.perf_counter() - now) / ran)
    state = dict(zip(kernels.LM_STATE.names, st.item(0), strict=True))  # (one conversion)
    code = state["status"]
    if code:
        status, message = "optimal", _LM_MESSAGES[code]
    elif timed_out:
        status, message = "time-limit", "time budget reached"
    else:
        status, message = "iteration-limit", "iteration budget reached"
    return SolveResult(z, state["cost"], state["iterations"], status, message, h,
                       CostTerms(*terms.tolist()))


_f64 = kernels.carray
