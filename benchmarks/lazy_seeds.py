"""A measured option, not the planner's behaviour: warm replans without the 27 candidates.

Usage::

    python benchmarks/lazy_seeds.py on|off -- SPLINECAS-ARGS...

Runs the ``splinecas`` command line (``run ...`` or ``campaign ... --workers 0``: in this
process, where the patch applies) with, for ``on``, the planner patched so that a replan
whose previous plan was ``optimal`` and safe is seeded by the reference fit, the reference
mended within the limits and the warm start only (no candidate manoeuvres, no candidate
fits); when that replan does not end ``optimal`` and safe, it is planned again with every
seed, as today. ``off`` runs the planner as it is, through the same wrapper. Prints on
stderr how many replans took the reduced seeds, how many were planned again and how many
were planned with every seed from the start.

Measured results and what they say are in ``docs/benchmarks.md`` ("Warm replans without the
candidates"). Timings only: nothing here passes or fails.
"""

from __future__ import annotations

import sys

import numpy as np

from splinecas.planner import Planner, PlanStatus

COUNTS = {"reduced": 0, "planned again": 0, "every seed": 0}


def patch() -> None:
    """Patch :class:`~splinecas.planner.Planner` for the reduced warm seeds (see above)."""
    seeds_of, plan_on = Planner._seeds, Planner._plan_on

    def seeds(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind=None):
        if getattr(self, "_every_seed", True) or previous is None:
            return seeds_of(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind)
        warm = self._warm_start(previous, p0, ic, t_abs)
        if warm is None:
            return seeds_of(self, x, u, p0, ic, t_abs, ref_pos, ref_vel, previous, wind)
        cfg = self.config
        z_ref = self.grid.fit(p0, ic, ref_pos, ref_vel, operator=self._fit_fine,
                              velocity_weight_s=cfg.fit_velocity_weight_s)
        out, names = [z_ref], ["reference"]
        limited = self._reference_within_limits(p0, ic, ref_pos, ref_vel, z_ref, wind)
        if limited is not None:
            out.append(limited)
            names.append("reference within limits")
        return np.stack([*out, warm]), [*names, "previous"]

    def lazy_plan_on(self, x, t0, reference, field_, u, previous, wind, start, *,
                     sides=None):
        if previous is not None and previous.status == PlanStatus.OPTIMAL and previous.safe:
            self._every_seed = False
            try:
                plan = plan_on(self, x, t0, reference, field_, u, previous, wind, start,
                               sides=sides)
            finally:
                self._every_seed = True
            if plan.status == PlanStatus.OPTIMAL and plan.safe:
                COUNTS["reduced"] += 1
                return plan
            COUNTS["planned again"] += 1
        else:
            COUNTS["every seed"] += 1
        return plan_on(self, x, t0, reference, field_, u, previous, wind, start, sides=sides)

    Planner._seeds = seeds
    Planner._plan_on = lazy_plan_on


def main() -> int:
    if len(sys.argv) < 3 or sys.argv[1] not in ("on", "off") or "--" not in sys.argv:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    if sys.argv[1] == "on":
        patch()
    from splinecas.cli import main as cli_main

    rc = cli_main(sys.argv[sys.argv.index("--") + 1:])
    print(f"lazy seeds {sys.argv[1]}: {COUNTS}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
