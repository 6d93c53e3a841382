"""Two equipped aircraft without the rules agree the side they pass each other on (sense
coordination, docs/traffic.md): the first declared sense wins and both hold it, so their
plans do not swap sides at every replan. The oracle is the other aircraft's flown track:
the side each plan passes it on (the sign of ``cross_z(v_rel, r)`` at the closest approach,
the same number seen from either aircraft)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas import simulation
from splinecas.rules.shaping import seed_sides
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate


def _crossing(angle_deg: float, offset_m: float) -> dict:
    """The ownship along x at 25 m/s; the other on a course ``angle_deg`` from it, both at
    the crossing point (2,500 m along x) at t = 100 s, the other ``offset_m`` late."""
    a = math.radians(angle_deg)
    heading = angle_deg
    d = np.array([math.cos(a), math.sin(a), 0.0])
    start = np.array([2500.0, 0.0, 1000.0]) - (2500.0 + offset_m) * d
    return {"format": 1, "name": "sense", "description": "equipped crossing, rules off",
            "duration_s": 200, "aircraft": "aerosonde",
            "ownship": {"position_m": [0, 0, 1000], "speed_mps": 25, "heading_deg": 0},
            "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                          "speed_mps": 25},
            "traffic": [{"id": "uav2", "aircraft": "aerosonde",
                         "start": {"position_m": start.tolist(), "speed_mps": 25,
                                   "heading_deg": heading},
                         "reference": {"kind": "line", "start_m": start.tolist(),
                                       "heading_deg": heading, "speed_mps": 25},
                         "radius_m": 150}],
            "planner": {"replan_s": 1}}


def _plan_sides(run, plans) -> tuple[float, list[int]]:
    """Least separation, m, and the side each plan made in the 60 s before the closest
    approach passes the other aircraft's flown track on (+1 / -1, relative frame)."""
    p, q = run.position_m, run.traffic[0].position_m
    dist = np.linalg.norm(p - q, axis=1)
    t_cpa = run.t_s[int(np.argmin(dist))]
    sides = []
    for plan in plans:
        if not t_cpa - 60.0 <= plan.t0_s <= t_cpa - 2.0:
            continue
        t = plan.t0_s + plan.grid.t_s
        keep = t <= run.t_s[-1]
        other = np.stack([np.interp(t[keep], run.t_s, q[:, j]) for j in range(3)], axis=1)
        sides.append(int(seed_sides(t[keep], plan.samples.position_m[keep][None],
                                    other[None])[0][0, 0]))
    return float(dist.min()), sides


@pytest.mark.parametrize(("angle_deg", "offset_m"), [(90.0, 0.0), (120.0, 30.0),
                                                       (60.0, -30.0)])
def test_equipped_pair_without_rules_agrees_one_side(angle_deg, offset_m):
    run = simulate(parse_scenario(_crossing(angle_deg, offset_m)), keep_plans=True)
    gap, sides = _plan_sides(run, run.plans)
    assert gap > 150.0, gap
    # every plan of the last minute before the pass passes the other on one side
    assert len(sides) > 20 and len(set(sides)) == 1 and sides[0] != 0, sides


def test_the_first_declared_sense_wins():
    """An aircraft that declared a sense later (or at the same time with a higher index)
    takes the other's; one that declared first keeps its own."""
    class Peer:
        def __init__(self, index, senses):
            self.index = index
            self._b = type("B", (), {"senses": senses})()

        def heard(self, t):
            return self._b

    told = type("T", (), {"ids": ("uav2",)})()
    f = type("F", (), {})()
    f.index = 0
    f.senses = {"uav2": simulation._Sense(+1, 10.0, 200.0)}
    later = Peer(1, {"ownship": simulation._Sense(-1, 12.0, 200.0)})
    assert simulation._agreed_sides(f, 20.0, "ownship", [("uav2", later), ], told)[
        "uav2"].side == +1
    earlier = Peer(1, {"ownship": simulation._Sense(-1, 8.0, 200.0)})
    assert simulation._agreed_sides(f, 20.0, "ownship", [("uav2", earlier)], told)[
        "uav2"].side == -1
    f.senses = {"uav2": simulation._Sense(+1, 8.0, 200.0)}
    tie = Peer(1, {"ownship": simulation._Sense(-1, 8.0, 200.0)})  # the lower index wins
    assert simulation._agreed_sides(f, 20.0, "ownship", [("uav2", tie)], told)[
        "uav2"].side == +1
    f.senses = {"uav2": simulation._Sense(+1, 8.0, 15.0)}         # expired: none held
    assert simulation._agreed_sides(f, 20.0, "ownship", [], told) is None
