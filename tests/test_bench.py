"""The benchmark: problem rebuilding, scoring, the CasADi and python-control peers, the table.

Oracles: the closed loop's own replan records (rebuilt problems must reproduce them), closed
form geometry (clearance of a straight pass), :func:`splinecas.flatness.flat_state` (the
symbolic flatness map), the weighted least-squares optimum of the tracking cost (the NLPs'
answer when no constraint is active) and direct distance / limit checks on the returned
trajectories. No timing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import re

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.bench import problems as bp
from splinecas.bench.run import add_parser, random_obstacles, run
from splinecas.flatness import flat_state
from splinecas.profile import TrajectorySamples
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate

COARSE = {"step_s": 1.0, "candidate_step_s": 2.0}  # 100 grid points: quick NLPs


BASES = {"bspline": {"basis": "bspline", "degree": 5, "control_points": 12},
         "bezier": {"basis": "bezier", "degree": 6, "control_points": 7}}


def scenario(offset_y_m: float = 20.0, obstacles: list | None = None, basis: str = "bspline"):
    return parse_scenario({
        "format": 1, "name": "bench-test", "duration_s": 100, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, offset_y_m, 1000], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "obstacles": obstacles or [],
        "planner": BASES[basis],
    })


def coarse_data(s):
    planner = bp.planner_for(s, **COARSE)
    problem = bp.initial_problem(s)
    return problem, planner, bp.problem_data(problem, planner)


def least_squares_optimum(data: bp.ProblemData) -> np.ndarray:
    """Minimiser of the tracking terms alone (weighted linear least squares), (n_free, 3)."""
    g, cfg = data.grid, data.config.cost
    n = g.n_steps
    a = np.vstack([math.sqrt(cfg.position_weight / n) * g.pos_free[1:],
                   math.sqrt(cfg.speed_weight / n) * g.vel_free[1:]])
    rp = data.desired_position_m - data.position0_m - g.pos_ic[1:] @ data.initial
    rv = data.desired_velocity_mps - g.vel_ic[1:] @ data.initial
    b = np.vstack([math.sqrt(cfg.position_weight / n) * rp,
                   math.sqrt(cfg.speed_weight / n) * rv])
    return np.linalg.lstsq(a, b, rcond=None)[0]


# ------------------------------------------------------------------------------------------
# problems and scoring

def test_closed_loop_problems_reproduce_the_recorded_replans():
    # paper-a in small: 50 m above the path, a static sphere on it pops up at t = 25 s.
    s = parse_scenario({
        "format": 1, "name": "popup-small", "duration_s": 50, "aircraft": "aerosonde",
        "ownship": {"position_m": [0, 0, 1050], "speed_mps": 30, "heading_deg": 0},
        "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                      "speed_mps": 30},
        "obstacles": [{"id": "popup", "center_m": [1800, 0, 1000], "radius_m": 100,
                       "appears_s": 25}],
        "planner": {"horizon_s": 50, "step_s": 0.5, "replan_s": 10},
    })
    result = simulate(s, keep_plans=True)
    probs = bp.closed_loop_problems(s)
    assert [p.t_s for p in probs] == [r.t_s for r in result.replans[1:]]
    assert [p.reason for p in probs] == ["periodic", "periodic", "pop-up", "periodic",
                                         "periodic"]
    planner = bp.planner_for(s)
    for p in probs:
        plan = p.plan(planner)
        assert plan.cost == pytest.approx(result.replans[p.index].cost, rel=1e-9)
        data = bp.problem_data(p, planner)
        np.testing.assert_allclose(data.initial, plan.initial, atol=1e-12)
        assert bp.evaluate(data, plan.samples).tracking_cost == pytest.approx(
            plan.terms.position + plan.terms.speed, rel=1e-12)
    popup = probs[2]
    assert popup.t_s == pytest.approx(25.0)
    assert len(popup.obstacles) == 1 and len(probs[0].obstacles) == 0
    # The initial problem is the loop's first replan.
    first = bp.initial_problem(s).plan(planner)
    assert first.cost == pytest.approx(result.replans[0].cost, rel=1e-9)


def test_evaluate_clearance_of_a_straight_pass_is_closed_form():
    s = scenario(0.0, [{"center_m": [1500, 300, 1000], "radius_m": 120}])
    _, _, data = coarse_data(s)
    t = data.grid.t_s
    pos = np.column_stack([30.0 * t, np.zeros_like(t), np.full_like(t, 1000.0)])
    vel = np.tile([30.0, 0.0, 0.0], (t.size, 1))
    samples = TrajectorySamples(pos, vel, np.zeros_like(vel), np.zeros_like(vel))
    ev = bp.evaluate(data, samples)
    assert ev.clearance_m == pytest.approx(300.0 - 120.0, abs=1e-9)  # passes abeam x = 1500
    assert ev.tracking_cost == pytest.approx(0.0, abs=1e-18)         # flies the reference
    assert ev.limit_excess == 0.0 and ev.safe


def test_random_obstacles_are_nested_and_leave_the_start_free():
    big = random_obstacles(64, 3)
    assert random_obstacles(16, 3) == big[:16]
    centres = np.array([o.center_m for o in big])
    radii = np.array([o.radius_m for o in big])
    assert np.all(np.linalg.norm(centres - [0, 0, 1000], axis=1) > radii)


# ------------------------------------------------------------------------------------------
# CasADi / IPOPT

def test_casadi_flatness_equals_splinecas_flatness():
    from splinecas.bench.peers import casadi_flatness

    aircraft = aerosonde()
    f = casadi_flatness(aircraft)
    rng = np.random.default_rng(7)
    vel = rng.normal(size=(200, 3)) * [8.0, 8.0, 3.0] + [20.0, 5.0, 0.0]
    acc = rng.normal(size=(200, 3)) * 2.0
    fs = flat_state(aircraft, vel, acc)
    expected = np.column_stack([fs.speed_mps, fs.flight_path_rad, fs.heading_rad, fs.bank_rad,
                                fs.load_factor, fs.thrust_n])
    got = np.array([np.asarray(f(v, a)).ravel() for v, a in zip(vel, acc, strict=True)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("basis", sorted(BASES))
def test_casadi_unconstrained_optimum_is_the_least_squares_one(basis):
    from splinecas.bench.peers import CasadiPeer

    _, _, data = coarse_data(scenario(20.0, basis=basis))
    z_ls = least_squares_optimum(data)
    assert bp.evaluate(data, data.sample(z_ls)).limit_excess == 0.0  # no limit is active
    peer = CasadiPeer(data.problem.scenario.aircraft, data)
    res = peer.solve(data, data.reference_fit())
    assert res.success, res.status
    np.testing.assert_allclose(res.free, z_ls, rtol=1e-5, atol=1e-5 * np.abs(z_ls).max())


def test_casadi_solution_satisfies_the_hard_constraints():
    from splinecas.bench.peers import CasadiPeer, splinecas_seed

    s = scenario(0.0, [{"center_m": [1500, 40, 1000], "radius_m": 150}])
    problem, planner, data = coarse_data(s)
    plan = problem.plan(planner)
    start, _ = splinecas_seed(planner, data, plan)
    peer = CasadiPeer(s.aircraft, data)
    res = peer.solve(data, start)
    assert res.success, res.status
    smp = data.sample(res.free)
    pos, vel, acc = smp.position_m[1:], smp.velocity_mps[1:], smp.acceleration_mps2[1:]
    centre = np.array([1500.0, 40.0, 1000.0])
    assert np.linalg.norm(pos - centre, axis=1).min() >= 150.0 - 1e-3       # outside the zone
    fs = flat_state(s.aircraft, vel, acc)
    lim = s.aircraft.limits
    for values, (lo, hi) in ((fs.speed_mps, lim.speed_mps),
                             (fs.flight_path_rad, lim.flight_path_rad),
                             (fs.bank_rad, lim.bank_rad), (fs.load_factor, lim.load_factor),
                             (fs.thrust_n, lim.thrust_n)):
        tol = 1e-6 * (hi - lo)
        assert values.min() >= lo - tol and values.max() <= hi + tol
    # The zone is active (the reference passes through it) and the answer hugs it; with the
    # penalties gone its tracking cost is no worse than splinecas's plan.
    assert res.evaluation.clearance_m == pytest.approx(0.0, abs=0.05)
    assert res.evaluation.tracking_cost <= bp.evaluate(data, plan.samples).tracking_cost
    # The first solve's parameters reused: a second solve gives the same answer.
    np.testing.assert_allclose(peer.solve(data, start).free, res.free, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------------------
# python-control

@pytest.mark.parametrize("basis", sorted(BASES))
def test_python_control_formulation_matches_the_parameterisation(basis):
    from splinecas.bench.peers import PythonControlPeer

    _, _, data = coarse_data(scenario(20.0, basis=basis))
    z_ls = least_squares_optimum(data)
    peer = PythonControlPeer(data.problem.scenario.aircraft, data)
    # Started at the optimum, SLSQP must stay there: the flat system's initial flag, the cost
    # scaling and the map back to splinecas's coefficients are all exact.
    res = peer.solve(data, z_ls)
    assert res.success, res.status
    np.testing.assert_allclose(res.free, z_ls, rtol=1e-6, atol=1e-6 * np.abs(z_ls).max())
    assert res.evaluation.tracking_cost == pytest.approx(
        bp.evaluate(data, data.sample(z_ls)).tracking_cost, rel=1e-9)


# ------------------------------------------------------------------------------------------
# the command

def test_run_quick_without_peers_prints_the_table(capsys, tmp_path):
    parser = argparse.ArgumentParser(prog="splinecas")
    add_parser(parser.add_subparsers())
    out_json = tmp_path / "bench.json"
    args = parser.parse_args(["bench", "--quick", "--no-peers", "--scenario", "paper-a",
                              "--scenario", "crossing", "--json", str(out_json)])
    assert run(args) == 0
    text = capsys.readouterr().out
    row = re.search(r"^splinecas\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s", text, re.M)
    assert row is not None, text
    assert row.group(1) == "2"                  # problems
    p50, p99 = float(row.group(2)), float(row.group(3))
    assert 0 < p50 <= p99
    assert "machine:" in text and "obstacles" in text and "grid points" in text
    for count, kind in ((1, "random"), (4, "random"), (16, "random"), (64, "random"),
                        (2000, "block")):
        assert re.search(rf"^{count}\s+{kind}\s+1\s+[\d.]+", text, re.M), text
    report = json.loads(out_json.read_text())
    assert [r["method"] for r in report["summary"]] == ["splinecas"]
    assert report["summary"][0]["p50_ms"] == pytest.approx(p50, abs=0.051)
    assert [r["grid_points"] for r in report["scaling"]["grid"]] == [100, 500, 2000]
