"""Measured options, not the planner's behaviour: plan-moving patches run through the CLI.

Usage::

    python benchmarks/planner_patches.py PATCH -- SPLINECAS-ARGS...

``PATCH`` is one of:

- ``off``: the planner as it is, through the same wrapper (the comparison run);
- ``every-seed``: every replan seeded by the candidates too, as the paper does (what
  ``PlannerConfig(candidates_above_cost=None)`` gives; the comparison run of the two patches
  below, which are other tests of when they can be left out);
- ``lazy-seeds``: a replan whose previous plan was ``optimal`` and safe is seeded by the
  reference fit, the reference mended within the limits and the warm start only (no
  candidate manoeuvres, no candidate fits); when that replan does not end ``optimal`` and
  safe, it is planned again with every seed, as today;
- ``quiet-lazy``: ``lazy-seeds`` only where nothing is near: the reduced seeds only when
  every zone told (with its margin and buffer) stays at least 250 m (the closed loop's
  ``quiet_gap_m``) from both the reference and the warm start over the whole horizon, and
  the previous plan was ``optimal`` and safe; planned again with every seed when that
  replan does not end ``optimal`` and safe;
- ``presolve-kept``: the polish on the full grid is skipped when the presolve on the coarse
  grid ended ``optimal`` and its plan holds on the full grid: outside every zone, within the
  limits, and its closest approach on the full grid no more than 1 m nearer than on the
  coarse grid (the coarse samples did not miss a closer pass). Otherwise it is polished, as
  today.

The command line runs in this process (``run ...`` or ``campaign ... --workers 0``), where the
patch applies. Prints on stderr how often the patch changed what the planner did.

Measured results and what they say are in ``docs/benchmarks.md`` ("Warm replans without the
candidates", "What the remaining speed goals would need"). Timings only: nothing here passes
or fails.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from splinecas import planner as planner_module
from splinecas.planner import Planner, PlanStatus
from splinecas.solver import SolveResult

COUNTS: dict[str, int] = {}

#: How much nearer than on the coarse grid the full grid may find the closest approach for
#: ``presolve-kept`` to keep the presolve's plan, m.
PASS_TOLERANCE_M = 1.0


#: How far every zone must stay from the reference and the warm start for ``quiet-lazy``, m.
QUIET_GAP_M = 250.0


def lazy_seeds(quiet_only: bool = False) -> None:
    """Patch :class:`~splinecas.planner.Planner` for the reduced warm seeds (see above); with
    ``quiet_only``, only where nothing is near (``quiet-lazy``)."""
    COUNTS.update({"reduced": 0, "planned again": 0, "every seed": 0})
    seeds_of, plan_on = Planner._seeds, Planner._plan_on

    def seeds(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind, coarse, **kw):
        every = (x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind, coarse)
        if getattr(self, "_every_seed", True) or previous is None:
            return seeds_of(self, *every, **kw)
        warm = self._warm_start(previous, p0, ic, t_abs)
        if warm is None:
            return seeds_of(self, *every, **kw)
        cfg = self.config
        z_ref = self.grid.fit(p0, ic, ref_pos, ref_vel, operator=self._fit_fine,
                              velocity_weight_s=cfg.fit_velocity_weight_s)
        out, names = [z_ref], ["reference"]
        limited = self._reference_within_limits(p0, ic, ref_pos, ref_vel, z_ref, wind, coarse)
        if limited is not None:
            out.append(limited)
            names.append("reference within limits")
        return np.stack([*out, warm]), [*names, "previous"]

    def quiet(self, x, t0, reference, field_, u, previous, wind) -> bool:
        p0, ic, t_abs, ref_pos, _, problem = self.replan_problem(x, t0, reference, field_, u,
                                                                 previous, wind)
        if not problem.n_obstacles:
            return True
        warm = self._warm_start(previous, p0, ic, t_abs)
        if warm is None:
            return False
        _, _, _, centers, zone = problem._arrays
        paths = [ref_pos[1:], self.grid.sample(p0, ic, warm).position_m[1:]]
        return all(float((np.linalg.norm(path[None] - centers, axis=2) - zone).min())
                   >= QUIET_GAP_M for path in paths)

    def lazy_plan_on(self, x, t0, reference, field_, u, previous, wind, start, *,
                     sides=None, lazy=True):
        # (the planner's own test of when the candidates can be left out is off here: this
        # patch is the other test, measured against every replan seeded by them)
        if (previous is not None and previous.status == PlanStatus.OPTIMAL and previous.safe
                and (not quiet_only or quiet(self, x, t0, reference, field_, u, previous,
                                             wind))):
            self._every_seed = False
            try:
                plan = plan_on(self, x, t0, reference, field_, u, previous, wind, start,
                               sides=sides, lazy=False)
            finally:
                self._every_seed = True
            if plan.status == PlanStatus.OPTIMAL and plan.safe:
                COUNTS["reduced"] += 1
                return plan
            COUNTS["planned again"] += 1
        else:
            COUNTS["every seed"] += 1
        return plan_on(self, x, t0, reference, field_, u, previous, wind, start, sides=sides,
                       lazy=False)

    Planner._seeds = seeds
    Planner._plan_on = lazy_plan_on


def presolve_kept() -> None:
    """Patch the planner's solver calls for ``presolve-kept`` (see above)."""
    COUNTS.update({"kept": 0, "polished": 0})
    solve = planner_module.levenberg_marquardt
    presolve: dict[str, object] = {}

    def levenberg_marquardt(problem, traj, h_track, z0, *, max_iterations,
                            deadline=math.inf, rel_tol=1e-7, model_hessian=None):
        # The planner's polish is the only call given the presolve's model Hessian; the
        # presolve is the solver call just before it.
        if model_hessian is not None and presolve.get("status") == "optimal":
            coarse, coarse_traj = presolve["problem"], presolve["traj"]
            pos, vel, acc = (traj.pos0 + traj.p @ z0, traj.vel0 + traj.v @ z0,
                             traj.acc0 + traj.a @ z0)
            margin, within = problem.safety(pos, vel, acc)
            coarse_margin, _ = coarse.safety(coarse_traj.pos0 + coarse_traj.p @ z0,
                                             coarse_traj.vel0 + coarse_traj.v @ z0,
                                             coarse_traj.acc0 + coarse_traj.a @ z0)
            if within and margin >= 0.0 and (math.isinf(coarse_margin)
                                              or margin >= coarse_margin - PASS_TOLERANCE_M):
                COUNTS["kept"] += 1
                terms = problem.terms(pos, vel, acc)
                return SolveResult(np.array(z0), terms.total, 0, "optimal", "presolve kept",
                                   np.asarray(model_hessian), terms)
            COUNTS["polished"] += 1
        res = solve(problem, traj, h_track, z0, max_iterations=max_iterations,
                    deadline=deadline, rel_tol=rel_tol, model_hessian=model_hessian)
        if model_hessian is None:
            presolve.update(problem=problem, traj=traj, status=res.status)
        return res

    planner_module.levenberg_marquardt = levenberg_marquardt


def every_seed() -> None:
    """Patch :class:`~splinecas.planner.Planner` to seed every replan with the candidates."""
    plan_on = Planner._plan_on

    def planned(self, *args, lazy=True, **kwargs):
        return plan_on(self, *args, lazy=False, **kwargs)

    Planner._plan_on = planned


PATCHES = {"off": lambda: None, "every-seed": every_seed, "lazy-seeds": lazy_seeds,
           "quiet-lazy": lambda: lazy_seeds(quiet_only=True), "presolve-kept": presolve_kept}


def main() -> int:
    if len(sys.argv) < 3 or sys.argv[1] not in PATCHES or "--" not in sys.argv:
        print("\n\n".join(__doc__.split("\n\n")[1:5]), file=sys.stderr)
        return 2
    PATCHES[sys.argv[1]]()
    from splinecas.cli import main as cli_main

    rc = cli_main(sys.argv[sys.argv.index("--") + 1:])
    print(f"{sys.argv[1]}: {COUNTS}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
