"""Tests for the compiled kernels (the one implementation) against simple NumPy oracles.

Oracles: ``tests/reference_impl.py`` (the vectorised NumPy cost, candidates, solver and tracking
law: :class:`ReferenceCost`, ``simulate_candidates``, ``levenberg_marquardt``,
``fly_segment``) and SciPy's L-BFGS-B run to convergence (the minimum the solver must find).
Agreement is required to 1e-9 relative: for arrays, ``|fast - ref| <= 1e-9 * max|ref|`` per
trailing component (so an angle near zero is compared at the scale of that angle's range, not
to itself). Nothing is timed here; timings are in benchmarks/profile_replan.py.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import reference_impl as oracle
from reference_impl import ReferenceCost

from splinecas import kernels
from splinecas.aircraft import aerosonde
from splinecas.candidates import (
    EnvelopeProtection,
    candidate_demands,
    candidate_fit_targets,
    simulate_candidates,
)
from splinecas.cost import CostConfig, CostProblem
from splinecas.flatness import flat_derivatives
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.profile import support_spans
from splinecas.reference import LineReference, WaypointReference
from splinecas.solver import AffineTrajectory, levenberg_marquardt

RTOL = 1e-9

def test_numba_is_installed():
    assert kernels.AVAILABLE, "numba is a dependency: pip install -e ."


def assert_close(fast, ref, rtol=RTOL, atol=1e-12):
    """``|fast - ref| <= rtol * max|ref| + atol`` per trailing component, same shape, same
    non-finite (``atol``: the compiled cost drops obstacle penalties below 1e-30, see
    ``CostConfig.obstacle_cutoff_m``)."""
    fast = np.asarray(fast, dtype=float)
    ref = np.asarray(ref, dtype=float)
    assert fast.shape == ref.shape
    assert np.array_equal(np.isfinite(fast), np.isfinite(ref))
    ok = np.isfinite(ref)
    if ref.ndim == 0:
        assert abs(float(fast) - float(ref)) <= rtol * abs(float(ref))
        return
    scale = np.max(np.where(ok, np.abs(ref), 0.0).reshape(-1, ref.shape[-1]), axis=0)
    err = np.abs(np.where(ok, fast, 0.0) - np.where(ok, ref, 0.0))
    assert np.all(err <= rtol * scale + atol), \
        f"max error {np.max(err / np.maximum(scale, 1e-300))}"


# --------------------------------------------------------------------------------------------
# import without numba, laziness

def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)


def test_without_numba_the_planner_raises_a_clear_error():
    code = """
import sys
sys.modules["numba"] = None          # makes numba unimportable and invisible to find_spec
import numpy as np
from splinecas import kernels
from splinecas.aircraft import aerosonde
from splinecas.planner import Planner
assert kernels.AVAILABLE is False
try:
    Planner(aerosonde())
except RuntimeError as exc:
    assert "numba" in str(exc)
    print("raised")
"""
    out = _run(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "raised"


def test_importing_kernels_does_not_import_numba():
    out = _run("import sys, splinecas.kernels as k; print(k.AVAILABLE, 'numba' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[1] == "False"


# --------------------------------------------------------------------------------------------
# candidates

def _random_state(rng):
    return np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(500, 1500),
                     rng.uniform(-0.2, 0.2), rng.uniform(-math.pi, math.pi),
                     rng.uniform(20.5, 32.5)])


@pytest.mark.parametrize("seed", range(6))
def test_simulate_candidates_matches_reference(seed):
    rng = np.random.default_rng(seed)
    ac = aerosonde()
    lim = ac.limits
    x0 = _random_state(rng)
    current = rng.uniform(lim.input_low, lim.input_high)
    demands, _ = candidate_demands(ac, current)
    demands = np.vstack([demands, rng.uniform(lim.input_low, lim.input_high, size=(5, 3))])
    protection = None if seed % 2 else EnvelopeProtection(
        inset_fraction=rng.uniform(0.0, 0.2), time_constant_s=rng.uniform(0.5, 5.0),
        heading_change_rad=rng.uniform(0.2, 2.0))
    dt, n = (1.0, 100) if seed < 3 else (0.2, 37)
    ref_states, ref_inputs = oracle.simulate_candidates(ac, x0, demands, dt, n, protection)
    states, inputs = simulate_candidates(ac, x0, demands, dt, n, protection)
    assert_close(states, ref_states)
    assert_close(inputs, ref_inputs)


@pytest.mark.parametrize("seed", range(3))
def test_candidate_fit_targets_match_reference(seed):
    """The fused kernel's targets are the NumPy simulation and flatness, in the fit layout."""
    rng = np.random.default_rng(100 + seed)
    ac = aerosonde()
    x0 = _random_state(rng)
    demands, _ = candidate_demands(ac, rng.uniform(ac.limits.input_low, ac.limits.input_high))
    protection = EnvelopeProtection(inset_fraction=rng.uniform(0.0, 0.2))
    w_v, w_a = rng.uniform(1, 10), rng.uniform(10, 300)
    states, inputs = oracle.simulate_candidates(ac, x0, demands, 1.0, 50, protection)
    vel, acc = flat_derivatives(ac, states[:, 1:], inputs)
    expected = np.concatenate([states[:, 1:, :3], w_v * vel, w_a * acc], axis=1)  # (B, 150, 3)
    expected = expected.transpose(1, 0, 2).reshape(150, -1)
    got = candidate_fit_targets(ac, x0, demands, 1.0, 50, protection, w_v, w_a)
    assert got.shape == (150, 3 * len(demands))
    assert_close(got, expected)


def test_planner_candidate_fits_equal_the_least_squares_fit_of_the_oracle():
    """The fused kernel + one product equals simulating (oracle) and fitting with
    ProfileGrid.fit."""
    x = np.array([0.0, 40.0, 1000.0, 0.02, 0.3, 27.0])
    planner = Planner(aerosonde())
    cfg, grid = planner.config, planner.grid
    u = planner.steady_inputs(x)
    vel0, acc0 = flat_derivatives(planner.aircraft, x, u)
    ic = np.stack([vel0, acc0, np.array([0.01, -0.02, 0.0])])
    demands, _ = candidate_demands(planner.aircraft, u)
    every = planner._every
    states, applied = oracle.simulate_candidates(planner.aircraft, x, demands,
                                                 cfg.candidate_step_s, grid.n_steps // every,
                                                 cfg.envelope)
    vel, acc = flat_derivatives(planner.aircraft, states[:, 1:], applied)
    expected = grid.fit(x[:3], ic, states[:, 1:, :3], vel, operator=planner._fit_coarse,
                        velocity_weight_s=cfg.fit_velocity_weight_s, every=every,
                        target_acceleration_mps2=acc,
                        acceleration_weight_s2=cfg.fit_acceleration_weight_s2)
    assert_close(planner._candidate_fits(x, x[:3], ic, demands), expected)


def test_simulate_candidates_single_and_other_aircraft():
    ac = aerosonde().with_overrides(mass_kg=20.0, limits={"thrust_n": (1.0, 40.0)})
    x0 = np.array([0.0, 0.0, 1000.0, 0.05, 1.0, 25.0])
    demand = np.array([[0.3, 35.0, 2.0]])
    ref = oracle.simulate_candidates(ac, x0, demand, 0.5, 60)
    fast = simulate_candidates(ac, x0, demand, 0.5, 60)
    for a, b in zip(fast, ref, strict=True):
        assert_close(a, b)


# --------------------------------------------------------------------------------------------
# cost

def _problem(rng, n_obstacles, planner, waypoints=False):
    t = planner.grid.t_s[1:] + rng.uniform(0, 50)
    if waypoints:
        ref = WaypointReference([(0, 0, 1000), (1500, 300, 1050), (2500, -400, 1000),
                                 (4000, 0, 1000)], 28.0, 300.0)
    else:
        ref = LineReference((0.0, 0.0, 1000.0), rng.uniform(-math.pi, math.pi), 30.0,
                            rng.uniform(-0.05, 0.05))
    pos, vel, _ = ref.sample(t)
    obstacles = []
    for _ in range(n_obstacles):
        k = rng.integers(50, len(t))
        # every other one a predicted intruder: turning, with a growing uncertainty margin
        predicted = {} if len(obstacles) % 2 == 0 else {
            "turn_rate_rps": float(rng.uniform(-0.1, 0.1)),
            "turn_for_s": float(rng.uniform(5, 60)), "margin_m": float(rng.uniform(0, 30)),
            "margin_rate_mps": float(rng.uniform(0, 3)), "margin_cap_m": 80.0}
        obstacles.append(SphereObstacle(tuple(pos[k] + rng.normal(0, 150, 3)),
                                        float(rng.uniform(50, 250)),
                                        tuple(rng.normal(0, 10, 3)), **predicted))
    field_ = ObstacleField.from_obstacles(obstacles)
    config = CostConfig(position_weight=rng.uniform(5e-5, 2e-4), obstacle_buffer_m=20.0,
                        heading_weight=rng.uniform(0.5, 2.0))
    return CostProblem(planner.aircraft, config, pos, vel, field_.centers_at(t),
                       field_.radii_m, None, field_.margins_at(t))


def _trajectories(rng, problem, batch):
    """Trajectories near the reference with noise, some past the limits and into zones."""
    n = problem.desired_position_m.shape[0]
    t = np.linspace(0, 1, n)[None, :, None]
    amp = rng.uniform(0, 400, size=(batch, 1, 3)) * rng.choice([0.0, 1.0], size=(batch, 1, 1))
    freq = rng.uniform(0.5, 3.0, size=(batch, 1, 3))
    pos = problem.desired_position_m[None] + amp * np.sin(2 * np.pi * freq * t)
    vel = problem.desired_velocity_mps[None] + rng.normal(0, 3.0, size=(batch, n, 3))
    acc = rng.normal(0, 1.5, size=(batch, n, 3))
    acc[::3] *= 4.0   # thrust, load factor and bank beyond their limits
    if problem.n_obstacles:
        centre = problem.obstacle_centers_m[0]
        pos[-1] = centre + rng.normal(0, 30, size=(n, 3))  # deep inside a zone
    return pos, vel, acc


@pytest.fixture(scope="module")
def planner():
    return Planner(aerosonde())


@pytest.mark.parametrize(("seed", "n_obstacles", "waypoints"),
                         [(0, 0, False), (1, 1, False), (2, 3, False), (3, 2, True),
                          (4, 0, True)])
def test_cost_value_and_gradient_match_reference(planner, seed, n_obstacles, waypoints):
    rng = np.random.default_rng(seed)
    problem = _problem(rng, n_obstacles, planner, waypoints)
    fast, problem = problem, ReferenceCost(problem)
    pos, vel, acc = _trajectories(rng, problem, 6)
    for b in range(pos.shape[0]):
        ref = problem.value_and_gradient(pos[b], vel[b], acc[b])
        got = fast.value_and_gradient(pos[b], vel[b], acc[b])
        assert_close(got[0], ref[0])
        for g_fast, g_ref in zip(got[1:], ref[1:], strict=True):
            assert_close(g_fast, g_ref)
        # the compiled cost drops penalties below 1e-30 (CostConfig.obstacle_cutoff_m)
        np.testing.assert_allclose(np.array(fast.terms(pos[b], vel[b], acc[b])),
                                   np.array(problem.terms(pos[b], vel[b], acc[b])),
                                   rtol=RTOL, atol=1e-12)
    assert fast(pos[0], vel[0], acc[0])[0] == fast.value_and_gradient(pos[0], vel[0], acc[0])[0]


@pytest.mark.parametrize(("seed", "n_obstacles"), [(10, 0), (11, 2), (12, 4)])
def test_cost_batch_total_matches_reference(planner, seed, n_obstacles):
    rng = np.random.default_rng(seed)
    problem = _problem(rng, n_obstacles, planner)
    fast, problem = problem, ReferenceCost(problem)
    pos, vel, acc = _trajectories(rng, problem, 9)
    assert_close(fast.batch_total(pos, vel, acc), problem.batch_total(pos, vel, acc))
    # strided views (as the planner passes samples[:, 1:]) are used in place
    full = [np.concatenate([a[:, :1], a], axis=1) for a in (pos, vel, acc)]
    views = [a[:, 1:] for a in full]
    assert not views[0].flags.c_contiguous
    assert_close(fast.batch_total(*views), problem.batch_total(*views))
    # non-finite trajectories cost inf in both
    vel[2, 7] = np.nan
    assert_close(fast.batch_total(pos, vel, acc), problem.batch_total(pos, vel, acc))
    assert np.isinf(fast.batch_total(pos, vel, acc)[2])


@pytest.mark.parametrize(("seed", "n_obstacles"), [(30, 0), (31, 2), (32, 4)])
def test_argmin_is_the_least_cost_trajectory(planner, seed, n_obstacles):
    """Branch and bound against the plain minimum of every total; ties by lowest index."""
    rng = np.random.default_rng(seed)
    problem = _problem(rng, n_obstacles, planner)
    fast, problem = problem, ReferenceCost(problem)
    pos, vel, acc = _trajectories(rng, problem, 12)
    costs = problem.batch_total(pos, vel, acc)
    assert problem.argmin(pos, vel, acc) == int(np.argmin(costs))
    assert fast.argmin(pos, vel, acc) == int(np.argmin(costs))
    # the best one repeated later, and a copy shifted by rounding noise: the first wins
    best = int(np.argmin(costs))
    noisy = [np.concatenate([a, a[best:best + 1] * (1 + 1e-15), a[best:best + 1]])
             for a in (pos, vel, acc)]
    assert problem.argmin(*noisy) == best
    assert fast.argmin(*noisy) == best
    # strided views, as the planner passes them
    views = [np.ascontiguousarray(np.swapaxes(a, 0, 1)).swapaxes(0, 1) for a in (pos, vel, acc)]
    assert not views[0].flags.c_contiguous
    assert fast.argmin(*views) == best
    # non-finite trajectories never win; none finite: index 0
    vel[best, 3] = np.nan
    costs = problem.batch_total(pos, vel, acc)
    assert fast.argmin(pos, vel, acc) == problem.argmin(pos, vel, acc) == int(np.argmin(costs))
    vel[:, 3] = np.nan
    assert fast.argmin(pos, vel, acc) == problem.argmin(pos, vel, acc) == 0


@pytest.mark.parametrize(("seed", "n_obstacles"), [(40, 0), (41, 1), (42, 3)])
def test_safety_matches_reference(planner, seed, n_obstacles):
    rng = np.random.default_rng(seed)
    problem = _problem(rng, n_obstacles, planner)
    fast, problem = problem, ReferenceCost(problem)
    pos, vel, acc = _trajectories(rng, problem, 8)
    vel[1] = problem.desired_velocity_mps  # straight along the reference: within the limits
    acc[1] = 0.0
    outcomes = set()
    for b in range(len(pos)):
        ref = problem.safety(pos[b], vel[b], acc[b])
        got = fast.safety(pos[b], vel[b], acc[b])
        assert got[1] == ref[1]
        if math.isfinite(ref[0]):
            assert_close(got[0], ref[0])
        else:
            assert got[0] == ref[0] == math.inf
        outcomes.add(ref[1])
    assert outcomes == {True, False}
    vel[0, 5] = np.nan
    assert fast.safety(pos[0], vel[0], acc[0])[1] is problem.safety(pos[0], vel[0], acc[0])[1]


def test_cost_on_planner_seeds_paper_b(planner):
    """The planner's own seeds for the paper-b initial state (real trajectories)."""
    x = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
    ref = LineReference((0, 10, 1000), 0.0, 30.0)
    field_ = ObstacleField.from_obstacles([
        SphereObstacle((2000, 10, 1000), 200, (-18, 0, 0)),
        SphereObstacle((2100, 10, 1000), 200, (15, 0, 0))])
    u = planner.steady_inputs(x)
    t_abs = planner.grid.t_s
    rp, rv, _ = ref.sample(t_abs)
    problem = CostProblem(planner.aircraft, planner.config.cost, rp[1:], rv[1:],
                          field_.centers_at(t_abs[1:]), field_.radii_m)
    setup, seeds, _ = planner.seeds(x, 0.0, ref, field_, inputs=u)
    ic = setup.initial
    s = planner.grid.sample(x[:3], ic, seeds)
    p, v, a = s.position_m[:, 1:], s.velocity_mps[:, 1:], s.acceleration_mps2[:, 1:]
    fast, problem = problem, ReferenceCost(problem)
    assert_close(fast.batch_total(p, v, a), problem.batch_total(p, v, a))
    for b in (0, 13, len(seeds) - 1):
        ref_vg = problem.value_and_gradient(p[b], v[b], a[b])
        got = fast.value_and_gradient(p[b], v[b], a[b])
        for x_fast, x_ref in zip(got, ref_vg, strict=True):
            assert_close(x_fast, x_ref)


@pytest.mark.parametrize(("seed", "n_obstacles"), [(20, 0), (21, 1), (22, 3)])
def test_cost_value_gradient_curvature_matches_reference(planner, seed, n_obstacles):
    rng = np.random.default_rng(seed)
    problem = _problem(rng, n_obstacles, planner)
    fast, problem = problem, ReferenceCost(problem)
    pos, vel, acc = _trajectories(rng, problem, 4)
    for b in range(pos.shape[0]):
        f_ref, g_ref, c_ref = problem.value_gradient_curvature(pos[b], vel[b], acc[b])
        f_got, g_got, c_got = fast.value_gradient_curvature(pos[b], vel[b], acc[b])
        assert_close(f_got, f_ref)
        for a, r in zip(g_got, g_ref, strict=True):
            assert_close(a, r)
        assert type(c_got) is type(c_ref)
        for a, r in zip(c_got, c_ref, strict=True):
            assert_close(a, r)


# --------------------------------------------------------------------------------------------
# Levenberg-Marquardt twin

def _replan_inputs(case):
    ac = aerosonde()
    planner = Planner(ac)
    if case == "no-obstacle-offset":
        x = np.array([0.0, 120.0, 1000.0, 0.0, 0.3, 28.0])
        ref = LineReference((0, 0, 1000), 0.0, 30.0)
        obstacles = []
    elif case == "paper-b":
        x = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
        ref = LineReference((0, 10, 1000), 0.0, 30.0)
        obstacles = [SphereObstacle((2000, 10, 1000), 200, (-18, 0, 0)),
                     SphereObstacle((2100, 10, 1000), 200, (15, 0, 0))]
    else:
        x = np.array([0.0, 0.0, 1000.0, 0.0, 0.0, 30.0])
        ref = LineReference((0, 0, 1000), 0.0, 30.0)
        obstacles = [SphereObstacle((1500, -1500, 1000), 150, (0, 25, 0))]
    field_ = ObstacleField.from_obstacles(obstacles)
    u = planner.steady_inputs(x)
    t_abs = planner.grid.t_s
    rp, rv, _ = ref.sample(t_abs)
    problem = CostProblem(ac, planner.config.cost, rp[1:], rv[1:],
                          field_.centers_at(t_abs[1:]), field_.radii_m)
    setup, seeds, _ = planner.seeds(x, 0.0, ref, field_, inputs=u)
    p0, ic = x[:3], setup.initial
    s = planner.grid.sample(p0, ic, seeds)
    costs = problem.batch_total(s.position_m[:, 1:], s.velocity_mps[:, 1:],
                                s.acceleration_mps2[:, 1:])
    g = planner.grid
    traj = AffineTrajectory(p0 + g.pos_ic[1:] @ ic, g.vel_ic[1:] @ ic, g.acc_ic[1:] @ ic,
                            g.pos_free[1:], g.vel_free[1:], g.acc_free[1:])
    return planner, problem, traj, seeds[int(np.argmin(costs))], (p0, ic)


@pytest.mark.parametrize("case", ["no-obstacle-offset", "paper-b", "crossing"])
def test_model_hessian_matches_reference(case):
    """The compiled block-sparse Hessian equals the oracle's dense one."""
    planner, problem, traj, z0, _ = _replan_inputs(case)
    f_ref, g_ref, h_ref = oracle._gradient_and_hessian(ReferenceCost(problem), traj,
                                                       planner._h_track, z0)
    nz = z0.size
    g, h = np.empty(nz), np.empty((nz, nz))
    pf, vf, af = (np.ascontiguousarray(m) for m in (traj.p, traj.v, traj.a))
    spans = support_spans(vf, af)
    work = kernels.need("_lm_workspace")(pf.shape[0], z0.shape[0], problem.n_obstacles, spans)
    _, _, f, _, written = kernels.need("_lm_gradient_hessian")(
        z0.copy(), *(np.ascontiguousarray(m) for m in (traj.pos0, traj.vel0, traj.acc0)),
        np.ascontiguousarray(pf.T), pf, vf, af, spans, planner._h_track,
        problem.params, *problem._arrays, True, g, h,
        *(np.empty(traj.pos0.shape) for _ in range(3)), False, work, math.inf, 0.0)
    assert written
    assert_close(f, f_ref)
    assert np.abs(g - g_ref).max() <= 1e-9 * np.abs(g_ref).max()
    assert np.abs(h - h_ref).max() <= 1e-12 * np.abs(h_ref).max()
    assert np.abs(h - h.T).max() <= 1e-14 * np.abs(h).max()


@pytest.mark.parametrize("case", ["no-obstacle-offset", "paper-b"])
def test_trial_point_writes_its_derivatives_only_when_the_solve_goes_on(case):
    """A trial step (finite current cost ``f``) writes the gradient and Hessian only if it
    lowers the cost by more than the tolerance; its total is then the oracle's cost."""
    planner, problem, traj, z0, _ = _replan_inputs(case)
    f_ref, g_ref, h_ref = oracle._gradient_and_hessian(ReferenceCost(problem), traj,
                                                       planner._h_track, z0)
    pf, vf, af = (np.ascontiguousarray(m) for m in (traj.p, traj.v, traj.a))
    spans = support_spans(vf, af)
    kernel = kernels.need("_lm_gradient_hessian")
    work = kernels.need("_lm_workspace")(pf.shape[0], z0.shape[0], problem.n_obstacles, spans)
    nz = z0.size
    for current, tol, expect in ((0.5 * f_ref, 0.0, False), (2.0 * f_ref, 1.5 * f_ref, False),
                                 (2.0 * f_ref, 0.5 * f_ref, True)):
        g, h = np.full(nz, 7.0), np.full((nz, nz), 7.0)
        _, _, total, trial, written = kernel(
            z0.copy(), *(np.ascontiguousarray(m) for m in (traj.pos0, traj.vel0, traj.acc0)),
            np.ascontiguousarray(pf.T), pf, vf, af, spans, planner._h_track,
            problem.params, *problem._arrays, True, g, h,
            *(np.empty(traj.pos0.shape) for _ in range(3)), False, work, current, tol)
        assert written == expect
        assert_close(total, f_ref)
        assert_close(trial, f_ref)
        if expect:
            assert np.abs(g - g_ref).max() <= 1e-9 * np.abs(g_ref).max()
            assert np.abs(h - h_ref).max() <= 1e-12 * np.abs(h_ref).max()
        else:
            assert np.all(g == 7.0) and np.all(h == 7.0)


@pytest.mark.parametrize("case", ["no-obstacle-offset", "paper-b", "crossing"])
def test_levenberg_marquardt_is_the_oracles_solve(case):
    planner, problem, traj, z0, _ = _replan_inputs(case)
    for max_iterations in (60, 3):
        ref = oracle.levenberg_marquardt(ReferenceCost(problem), traj, planner._h_track, z0,
                                         max_iterations=max_iterations)
        got = levenberg_marquardt(problem, traj, planner._h_track, z0,
                                  max_iterations=max_iterations)
        assert (got.iterations, got.status, got.message) == (ref.iterations, ref.status,
                                                            ref.message)
        assert got.cost == pytest.approx(ref.cost, rel=RTOL)
        assert_close(got.z, ref.z, rtol=1e-7)
        # the deadline path (one iteration per compiled call) takes the same steps
        timed = levenberg_marquardt(problem, traj, planner._h_track, z0,
                                    max_iterations=max_iterations, deadline=1e300)
        assert timed.iterations == got.iterations
        assert np.array_equal(timed.z, got.z)
    expired = levenberg_marquardt(problem, traj, planner._h_track, z0, max_iterations=60,
                                  deadline=-1.0)
    assert (expired.status, expired.iterations) == ("time-limit", 0)
    assert np.array_equal(expired.z, z0)


@pytest.mark.parametrize("case", ["paper-b", "crossing"])
def test_levenberg_marquardt_reaches_the_lbfgsb_minimum(case):
    """Independent oracle: SciPy's L-BFGS-B run to convergence from the same seed."""
    planner, problem, traj, z0, (p0, ic) = _replan_inputs(case)
    long_lbfgsb = Planner(planner.aircraft, PlannerConfig(solver="scipy-lbfgsb",
                                                          max_iterations=5000))
    z_ref = long_lbfgsb._solve(problem, p0, ic, z0, math.inf).z
    got = levenberg_marquardt(problem, traj, planner._h_track, z0, max_iterations=300)
    assert got.status == "optimal"
    j_ref = float(problem.batch_total(*(a[None] for a in traj.sample(z_ref)))[0])
    # to the solver's tolerance, rel_tol (1 + J) with rel_tol = 1e-7
    assert got.cost <= j_ref + 1e-6 * (1 + j_ref)
    assert got.cost == pytest.approx(j_ref, rel=1e-5, abs=1e-6)


def test_fly_segment_equals_the_oracles_tracking_law():
    """The compiled closed-loop segment equals the NumPy tracking law (reference_impl)."""
    from splinecas.scenario import load_scenario
    from splinecas.simulation import TrackingGains, fly_segment, simulate

    scenario = load_scenario("paper-b")
    run = simulate(scenario)
    plan = run.plans[3]
    k = round(plan.t0_s / 0.2)
    x0, u0 = run.state[k] + [5.0, -3.0, 2.0, 0.01, -0.02, 0.5], run.inputs[k - 1]
    for gains, integrate_last, i0 in ((TrackingGains(), True, 0),
                                      (TrackingGains(0.3, 1.0, 3), False, 480)):
        ref = oracle.fly_segment(scenario.aircraft, x0, u0, plan, i0, 60, integrate_last,
                                 gains, 0.2)
        got = fly_segment(scenario.aircraft, x0, u0, plan, i0, 60, integrate_last, gains, 0.2)
        for a, b in zip(got, ref, strict=True):
            assert_close(a, b)


def test_the_compile_notice_shows_only_when_compiling(tmp_path):
    """A cold Numba cache: one line on stderr naming the part; warm: silent (cache=True)."""
    import os

    code = "from splinecas import kernels; print(kernels.load('tracking') >= 0)"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    assert first.stderr.strip() == ("splinecas: compiling the tracking's kernels, once, "
                                    f"~{kernels.COMPILE_ESTIMATE_S['tracking']} s")
    second = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    assert second.stderr.strip() == ""
    assert any(tmp_path.rglob("*.nbi"))  # the index files of Numba's cache


def test_limited_quantities_equal_the_numpy_oracle():
    """flatness.limited_quantities (the kernels' flatness values and Jacobians) against the
    vectorised NumPy formulas of the oracle, in calm air and in wind, over a batch shape."""
    from splinecas.flatness import limited_quantities

    rng = np.random.default_rng(9)
    vel = rng.normal([28.0, 3.0, 0.5], [3.0, 4.0, 1.0], (4, 25, 3))
    acc = rng.normal(0.0, 1.5, (4, 25, 3))
    for wind in (None, np.array([5.0, -3.0, 0.2])):
        got = limited_quantities(aerosonde(), vel, acc, wind_mps=wind)
        ref = oracle.limited_quantities(aerosonde(), vel, acc, wind_mps=wind)
        for a, b in zip(got, ref, strict=True):
            assert a.shape == b.shape
            assert_close(a, b)
        bare = limited_quantities(aerosonde(), vel, acc, jacobian=False, wind_mps=wind)
        assert_close(bare.values, ref.values)
        assert bare.d_velocity.shape == (0,)


def test_flat_derivatives_of_one_state_is_the_batch_row():
    """The one-state path of flat_derivatives (each replan's) gives the batch's numbers, and
    both the compiled scalar kernel's, bit for bit."""
    ac = aerosonde()
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.normal(0, 100, (5, 3)), rng.uniform(-0.2, 0.2, 5),
                              rng.uniform(-3, 3, 5), rng.uniform(18, 32, 5)])
    inputs = np.column_stack([rng.uniform(-0.6, 0.6, 5), rng.uniform(5, 30, 5),
                              rng.uniform(0.5, 2.5, 5)])
    wind = np.array([3.0, -2.0, 0.5])
    vel, acc = flat_derivatives(ac, states, inputs, wind)
    point = kernels.need("_flat_point")  # compiled (flat_derivatives runs its body in Python)
    c = kernels.cost_params(ac)
    for r in range(5):
        v1, a1 = flat_derivatives(ac, states[r], inputs[r], wind)
        assert v1.shape == a1.shape == (3,)
        assert np.array_equal(v1, vel[r]) and np.array_equal(a1, acc[r])
        compiled = np.array(point(c.g, c.inv_m, c.hrsc, c.kw, *states[r, 3:], *inputs[r]))
        assert np.array_equal(np.concatenate(flat_derivatives(ac, states[r], inputs[r])),
                              compiled)


def test_cost_params_follow_every_aircraft_and_config():
    """The identity look-up of the cost's base scalars never hands one configuration's
    numbers to another (equal objects, new objects, objects of the same id after others)."""
    from dataclasses import replace

    ac = aerosonde()
    for k in range(70):  # past the look-up's 64 entries
        cfg = CostConfig(position_weight=1.0 + k, obstacle_weight=2.0 + 0.5 * k)
        p = kernels.cost_params(ac, cfg, 0.3, -0.1, np.array([1.0, 2.0, 3.0]))
        assert p == kernels._base_cost_params(ac, cfg)._replace(
            head_d=0.3, gamma_d=-0.1, wind_x=1.0, wind_y=2.0, wind_z=3.0)
        assert type(p) is kernels.CostParams
    heavier = replace(ac, mass_kg=2 * ac.mass_kg)
    assert kernels.cost_params(heavier).inv_m == pytest.approx(0.5 * kernels.cost_params(ac).inv_m)
    prot = EnvelopeProtection(time_constant_s=3.0)
    for head in (0.0, 1.0):
        pp = kernels.protect_params(ac, prot, head)
        assert pp == kernels._base_protect_params(ac, prot)._replace(head0=head)
    assert kernels.protect_params(ac, EnvelopeProtection(), 0.0).tau == 2.0


def test_protect_sc_is_the_protection_law_with_the_bank_cosine_and_sine():
    """The candidates' protection step returns the law's (phi, T, n) and the applied bank's
    cosine and sine, the very numbers math.cos and math.sin give."""
    ac = aerosonde()
    pp = kernels.protect_params(ac, EnvelopeProtection(), 0.2)
    sc = kernels.need("_protect_sc")
    trig = kernels.need("_protect_trig")
    rng = np.random.default_rng(5)
    for _ in range(200):
        gamma, chi, v = rng.uniform(-0.3, 0.3), rng.uniform(-1.5, 1.5), rng.uniform(14, 36)
        phi, thrust, n = rng.uniform(-1.2, 1.2), rng.uniform(0, 40), rng.uniform(-1, 4)
        args = (pp, pp.vlo, pp.vhi, gamma, chi, v, phi, math.tan(phi), thrust, n,
                math.sin(gamma), math.cos(gamma))
        got = sc(*args)
        assert got[:3] == trig(*args)
        assert got[3] == math.cos(got[0]) and got[4] == math.sin(got[0])


def test_coarse_offset_is_recomputed_for_other_initial_conditions():
    """The replan's kept coarse offset serves only the same two arrays (by identity)."""
    planner = Planner(aerosonde(), PlannerConfig())
    p0 = np.array([1.0, 2.0, 1000.0])
    ic = np.array([[30.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.1]])
    first = planner._coarse_offset(p0, ic)
    assert planner._coarse_offset(p0, ic) is first
    for p, c in ((p0, ic.copy()), (p0 + 5.0, ic), (p0, 2.0 * ic)):
        got = planner._coarse_offset(p, c)
        want = (planner._coarse_ic @ c).reshape(3, -1, 3)
        want[0] += p
        assert np.array_equal(got, want)


def test_obstacle_predictions_are_pointwise_so_the_coarse_cost_reuses_the_full_grids():
    """A replan's coarse cost takes its rows of the full grid's predicted centres and margins
    (Planner._cost_on): predictions at a subset of the times are those rows, bit for bit, for
    straight, turning and path-following obstacles with growing margins."""
    from splinecas.obstacles import SampledPath

    rng = np.random.default_rng(11)
    k = 6
    prediction = np.column_stack([rng.uniform(-5, 5, k), [0.0, 0.05, -0.03, 0.1, 0.0, 0.02],
                                  rng.uniform(5, 200, k), rng.uniform(0, 30, k),
                                  rng.uniform(0, 3, k), rng.uniform(40, 400, k)])
    samples = np.cumsum(rng.normal(0, 20, (120, 3)), axis=0)
    paths = (None,) * 4 + (SampledPath(positions_m=samples, start_s=-3.0, step_s=1.0),
                           SampledPath(positions_m=samples[::-1], start_s=2.0, step_s=0.5,
                                       offset_m=(40.0, -15.0, 3.0), offset_epoch_s=20.0,
                                       fade_s=30.0))
    field_ = ObstacleField(rng.normal(0, 1000, (k, 3)), rng.normal(0, 30, (k, 3)),
                           np.full(k, 150.0), np.zeros(k), tuple(f"o{i}" for i in range(k)),
                           prediction, paths)
    t_abs = 13.4 + np.linspace(0.0, 100.0, 501)
    full_c, full_m = field_.centers_at(t_abs[1:]), field_.margins_at(t_abs[1:])
    for every in (5, 2, 7):
        rows = slice(every, None, every)
        assert np.array_equal(field_.centers_at(t_abs[rows]), full_c[:, every - 1::every])
        assert np.array_equal(field_.margins_at(t_abs[rows]), full_m[:, every - 1::every])


@pytest.mark.parametrize("seed", range(4))
def test_pass_sides_kernel_is_the_numpy_version_bit_for_bit(seed):
    # the side each seed passes on decides which seed the planner starts from: the compiled
    # pass must give the old NumPy version's sides, times and distances to the last bit,
    # on uneven and even times, near-ties of the distance (rounded tracks) and both ends
    from splinecas.rules.compliance import pass_sides, pass_sides_between

    rng = np.random.default_rng(seed)
    ends = inside = 0
    for trial in range(40):
        n = int(rng.integers(2, 120))
        t = np.sort(rng.uniform(0.0, 100.0, n)) if trial % 3 else np.arange(n) * 1.0
        own = rng.normal(0, 500, (int(rng.integers(1, 30)), n, 3)) + np.cumsum(
            rng.normal(0, 30, (1, n, 3)), axis=1)
        other = rng.normal(0, 500, (int(rng.integers(1, 4)), n, 3))
        if trial % 5 == 0:
            own, other = np.round(own, -2), np.round(other, -2)
        rel = own[:, None] - other[None]
        want = oracle.pass_sides(t, rel)
        for got in (pass_sides_between(t, own, other), pass_sides(t, rel)):
            for a, b in zip(got, want, strict=True):
                assert a.shape == b.shape
                np.testing.assert_array_equal(a, b)
        direction = rng.normal(size=3)
        for a, b in zip(pass_sides(t, rel, direction), oracle.pass_sides(t, rel, direction),
                        strict=True):
            np.testing.assert_array_equal(a, b)
        at_end = (want[0] == 0) | (want[0] == n - 1)
        ends += int(at_end.sum())
        inside += int((~at_end).sum())
    assert ends and inside  # both the one-sided and the centred formula were compared


def test_the_kernels_term_and_limit_counts_are_the_cost_and_aircraft_layouts():
    # one count each, read by every array of terms or limits: a sixth term or limit changes
    # it in one place, and this test says where the other layouts disagree
    from splinecas.cost import CostTerms

    assert kernels.N_TERMS == len(CostTerms._fields)
    assert aerosonde().limits.as_array().shape == (kernels.N_LIMITS, 2)
    p = CostProblem(aerosonde(), CostConfig(), np.zeros((4, 3)), np.zeros((4, 3)),
                    np.empty((0, 4, 3)), np.empty(0))
    assert p.limit_table.shape[1] == kernels.N_LIMITS
