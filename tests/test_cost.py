"""Tests of splinecas.cost: the Yukawa penalty, the cost terms and the analytic gradient.

The gradient is checked through the planner's own chain: a :class:`Planner` builds the grid
and the seeds, a :class:`CostProblem` is built exactly as ``Planner._plan`` builds it, and
``dJ/dz = P^T g_p + V^T g_v + A^T g_a`` (from ``CostProblem.value_and_gradient`` and the grid
matrices) is compared with central finite differences of ``J(z)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas import kernels
from splinecas.aircraft import aerosonde
from splinecas.cost import CostConfig, CostProblem, CostTerms
from splinecas.flatness import limited_quantities
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner, PlannerConfig
from splinecas.reference import LineReference

RNG_SEED = 20240612
DEG = math.pi / 180.0
CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
SCENARIO_B = (SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="intruder1"),
              SphereObstacle((2100.0, 10.0, 1000.0), 200.0, (15.0, 0.0, 0.0), id="intruder2"))


# ---------------------------------------------------------------------------------------------
# helpers: the planner's chain


@pytest.fixture(scope="module")
def aircraft():
    return aerosonde()


# Long-range penalties (the defaults until December 2026): every term is active at the
# margins of the gradient cases below (5-50 m beyond the buffer, 10-20 % from a limit). The
# default cost's walls are checked by test_gradient_default_basis.
LONG_RANGE = CostConfig.long_range()


@pytest.fixture(scope="module")
def planner(aircraft):
    # The paper's degree-6 Bezier: its plans fly close to the limits, which the gradient cases
    # below need; the default B-spline basis is checked by test_gradient_default_basis.
    return Planner(aircraft, PlannerConfig(basis="bezier", degree=6, control_points=7,
                                           cost=LONG_RANGE))


@pytest.fixture(scope="module")
def default_planner(aircraft):
    return Planner(aircraft)


def build_problem(planner, state, t0, reference, obstacles, inputs=None):
    """The CostProblem, start position, initial conditions and seeds, as ``Planner._plan``."""
    setup, seeds, names = planner.seeds(state, t0, reference, obstacles, inputs=inputs)
    return setup.cost, setup.position0_m, setup.initial, seeds, list(names)


def grid_rows(planner, p0, ic, z):
    s = planner.grid.sample(p0, ic, z)
    return s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:]


def cost_of(planner, problem, p0, ic, z):
    return problem.terms(*grid_rows(planner, p0, ic, z)).total


def gradient_of(planner, problem, p0, ic, z):
    """dJ/dz = P^T g_p + V^T g_v + A^T g_a over grid rows 1..N."""
    _, gp, gv, ga = problem.value_and_gradient(*grid_rows(planner, p0, ic, z))
    g = planner.grid
    return g.pos_free[1:].T @ gp + g.vel_free[1:].T @ gv + g.acc_free[1:].T @ ga


def finite_difference(planner, problem, p0, ic, z, h=1e-4):
    out = np.zeros_like(z)
    for idx in np.ndindex(z.shape):
        step = np.zeros_like(z)
        step[idx] = h
        out[idx] = (cost_of(planner, problem, p0, ic, z + step)
                    - cost_of(planner, problem, p0, ic, z - step)) / (2.0 * h)
    return out


def obstacle_beside(planner, p0, ic, z, k, margin_m, radius_m, velocity_mps=(0.0, 0.0, 0.0)):
    """A sphere whose zone (radius + buffer) passes ``margin_m`` beside grid point ``k``."""
    pos, vel, _ = grid_rows(planner, p0, ic, z)
    normal = np.cross(vel[k - 1], [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    zone = radius_m + planner.config.cost.obstacle_buffer_m
    centre_at_k = pos[k - 1] + (zone + margin_m) * normal
    t_k = planner.grid.t_s[k]
    return SphereObstacle(tuple(centre_at_k - np.asarray(velocity_mps) * t_k), radius_m,
                          velocity_mps)


def penalty_margin_m(problem, pos):
    """Smallest obstacle margin the cost's Yukawa term sees (zone = radius + buffer)."""
    return float(problem.obstacle_margin_m(pos).min()) - problem.config.obstacle_buffer_m


def limit_margins_pct(aircraft, vel, acc):
    """Smallest margin of each limited quantity to its interval, percent of the interval."""
    values = limited_quantities(aircraft, vel, acc, jacobian=False).values
    lim = aircraft.limits.as_array()
    return (np.minimum(values - lim[:, 0], lim[:, 1] - values)
            / (lim[:, 1] - lim[:, 0]) * 100.0).min(axis=0)


# ---------------------------------------------------------------------------------------------
# Yukawa penalty

def _yukawa_all(d, a, alpha, d_min):
    """The package's Yukawa penalty (the compiled scalar ``kernels._yukawa``) over an array:
    value, slope and curvature."""
    kernel = kernels.need("_yukawa")
    curvature = kernels._yukawa_curvature(a, alpha, d_min)
    d = np.asarray(d, dtype=float)
    out = np.array([kernel(float(x), a, alpha, d_min, curvature) for x in d.ravel()])
    return tuple(out[:, i].reshape(d.shape) for i in range(3))


def yukawa(d, a, alpha, d_min):
    """Value and slope of the package's Yukawa penalty."""
    return _yukawa_all(d, a, alpha, d_min)[:2]


def yukawa_curvature(d, a, alpha, d_min):
    """Curvature of the package's Yukawa penalty."""
    return _yukawa_all(d, a, alpha, d_min)[2]


YUKAWA_PARAMS = [(2.0e3, 0.05, 1.0), (50.0, 0.5, 1.0), (3.0, 0.2, 4.0)]


def closed_form(d, a, alpha):
    """Value, slope and curvature of A exp(-alpha d) / d."""
    e = a * np.exp(-alpha * d)
    ad = alpha * d
    return e / d, -e * (1.0 + ad) / d**2, e * (2.0 + 2.0 * ad + ad**2) / d**3


@pytest.mark.parametrize(("a", "alpha", "d_min"), YUKAWA_PARAMS)
def test_yukawa_above_d_min_is_closed_form(a, alpha, d_min):
    d = np.concatenate([[d_min], np.geomspace(d_min * 1.0001, 500.0, 200)])
    value, slope = yukawa(d, a, alpha, d_min)
    y, dy, _ = closed_form(d, a, alpha)
    np.testing.assert_allclose(value, y, rtol=1e-13)
    np.testing.assert_allclose(slope, dy, rtol=1e-13)
    assert np.all(slope < 0)  # decreasing: a smaller margin always costs more


@pytest.mark.parametrize(("a", "alpha", "d_min"), YUKAWA_PARAMS)
def test_yukawa_is_c2_at_d_min(a, alpha, d_min):
    y0, dy0, ddy0 = closed_form(np.array([d_min]), a, alpha)
    eps = 1e-7 * d_min
    below_v, below_s = yukawa(np.array([d_min - eps]), a, alpha, d_min)
    above_v, above_s = yukawa(np.array([d_min + eps]), a, alpha, d_min)
    # Value and slope: both one-sided limits equal the closed form at d_min.
    for v in (below_v, above_v):
        assert v[0] == pytest.approx(y0[0], rel=1e-6)
    for s in (below_s, above_s):
        assert s[0] == pytest.approx(dy0[0], rel=1e-6)
    # Curvature from each side (one-sided differences of the slope) equals the closed form.
    h = 1e-4 * d_min
    s_lo = yukawa(np.array([d_min - 2 * h, d_min - h]), a, alpha, d_min)[1]
    s_hi = yukawa(np.array([d_min + h, d_min + 2 * h]), a, alpha, d_min)[1]
    curv_below = (s_lo[1] - s_lo[0]) / h
    curv_above = (s_hi[1] - s_hi[0]) / h
    assert curv_below == pytest.approx(ddy0[0], rel=1e-3)
    assert curv_above == pytest.approx(ddy0[0], rel=1e-3)
    # Below d_min the continuation is exactly the second-order Taylor polynomial at d_min.
    d = np.linspace(-50.0, d_min, 40, endpoint=False)
    value, slope = yukawa(d, a, alpha, d_min)
    hh = d - d_min
    np.testing.assert_allclose(value, y0 + dy0 * hh + 0.5 * ddy0 * hh**2, rtol=1e-12)
    np.testing.assert_allclose(slope, dy0 + ddy0 * hh, rtol=1e-12)
    # ...which keeps pushing outwards ever harder with depth (no flat clamp).
    assert np.all(slope < 0) and np.all(np.diff(slope) > 0) and np.all(np.diff(value) < 0)


@pytest.mark.parametrize(("a", "alpha", "d_min"), YUKAWA_PARAMS)
def test_yukawa_slope_equals_finite_differences_everywhere(a, alpha, d_min):
    d = np.concatenate([np.linspace(-30.0, 3.0 * d_min, 157), np.geomspace(3.0 * d_min, 400, 80)])
    h = 1e-6 * np.maximum(1.0, np.abs(d))
    _, slope = yukawa(d, a, alpha, d_min)
    fd = (yukawa(d + h, a, alpha, d_min)[0] - yukawa(d - h, a, alpha, d_min)[0]) / (2 * h)
    np.testing.assert_allclose(slope, fd, rtol=1e-6, atol=1e-9 * np.abs(slope).max())


@pytest.mark.parametrize(("a", "alpha", "d_min"), YUKAWA_PARAMS)
def test_yukawa_curvature_is_the_slope_derivative(a, alpha, d_min):
    d = np.concatenate([np.linspace(-30.0, 3.0 * d_min, 157), np.geomspace(3.0 * d_min, 400, 80)])
    curv = yukawa_curvature(d, a, alpha, d_min)
    h = 1e-6 * np.maximum(1.0, np.abs(d))
    fd = (yukawa(d + h, a, alpha, d_min)[1] - yukawa(d - h, a, alpha, d_min)[1]) / (2 * h)
    np.testing.assert_allclose(curv, fd, rtol=1e-5, atol=1e-9 * curv.max())
    above = d >= d_min
    np.testing.assert_allclose(curv[above], closed_form(d[above], a, alpha)[2], rtol=1e-13)
    np.testing.assert_allclose(curv[~above], closed_form(d_min, a, alpha)[2], rtol=1e-13)
    assert np.all(curv > 0)


def test_yukawa_broadcasts_and_keeps_shape():
    d = np.array([[0.5, 2.0], [-1.0, 100.0]])
    value, slope = yukawa(d, 10.0, 0.1, 1.0)
    assert value.shape == d.shape and slope.shape == d.shape
    assert np.all(np.isfinite(value)) and np.all(np.isfinite(slope))


# ---------------------------------------------------------------------------------------------
# the cost terms against closed forms


def _hand_cost(aircraft, config, pos, vel, acc, dpos, dvel, centres, radii):
    """Independent evaluation of the documented formula, with Python loops."""
    n = pos.shape[0]
    lim = aircraft.limits.as_array()
    values = limited_quantities(aircraft, vel, acc, jacobian=False).values
    j_pos = config.position_weight / n * float(((pos - dpos) ** 2).sum())
    j_speed = config.speed_weight / n * float(((vel - dvel) ** 2).sum())
    j_lim = 0.0
    for k in range(n):
        for q in range(5):
            lo, hi = lim[q]
            for margin in (100 * (values[k, q] - lo) / (hi - lo),
                           100 * (hi - values[k, q]) / (hi - lo)):
                j_lim += yukawa(np.array([margin]), config.limit_scale,
                                config.limit_decay_per_pct, config.limit_margin_min_pct)[0][0]
    j_lim *= config.limit_weight / n
    j_obs = 0.0
    for o in range(len(radii)):
        for k in range(n):
            d = math.dist(pos[k], centres[o, k]) - radii[o] - config.obstacle_buffer_m
            j_obs += yukawa(np.array([d]), config.obstacle_scale, config.obstacle_decay_per_m,
                            config.obstacle_margin_min_m)[0][0]
    j_obs *= config.obstacle_weight / n
    heading_d = math.atan2(dvel[-1, 1], dvel[-1, 0])
    heading = math.atan2(vel[-1, 1], vel[-1, 0])
    dh = (heading_d - heading + math.pi) % (2 * math.pi) - math.pi
    gamma_d = math.asin(dvel[-1, 2] / np.linalg.norm(dvel[-1]))
    gamma = math.asin(vel[-1, 2] / np.linalg.norm(vel[-1]))
    j_term = config.heading_weight * dh**2 + config.flight_path_weight * (gamma_d - gamma) ** 2
    return CostTerms(j_pos, j_speed, j_lim, j_obs, j_term)


def test_terms_match_the_documented_formula(aircraft, planner):
    obstacles = [SphereObstacle((1200.0, 80.0, 1000.0), 150.0, (-10.0, 1.0, 0.0)),
                 SphereObstacle((600.0, -300.0, 1100.0), 100.0)]
    problem, p0, ic, seeds, names = build_problem(planner, CRUISE, 0.0, REFERENCE, obstacles)
    pos, vel, acc = grid_rows(planner, p0, ic, seeds[names.index("bank=min,thrust=cur,n=max")])
    got = problem.terms(pos, vel, acc)
    want = _hand_cost(aircraft, planner.config.cost, pos, vel, acc, problem.desired_position_m,
                      problem.desired_velocity_mps, problem.obstacle_centers_m,
                      problem.obstacle_radii_m)
    for name in CostTerms._fields:
        assert getattr(got, name) == pytest.approx(getattr(want, name), rel=1e-10, abs=1e-14)
    assert got.total == pytest.approx(sum(want), rel=1e-12)
    assert got.obstacles > 0 and got.limits > 0  # both penalties actually took part


def test_batch_total_equals_terms_total_for_each_trajectory(planner):
    problem, p0, ic, seeds, _ = build_problem(planner, CRUISE, 0.0, REFERENCE, SCENARIO_B)
    s = planner.grid.sample(p0, ic, seeds)
    batch = problem.batch_total(s.position_m[:, 1:], s.velocity_mps[:, 1:],
                                s.acceleration_mps2[:, 1:])
    assert batch.shape == (len(seeds),)
    single = [problem.terms(s.position_m[b, 1:], s.velocity_mps[b, 1:],
                            s.acceleration_mps2[b, 1:]).total for b in range(len(seeds))]
    np.testing.assert_allclose(batch, single, rtol=1e-12)
    assert np.ptp(batch) > 0  # the seeds really differ


def _straight_problem(aircraft, desired_heading_rad, n=5, config=None):
    t = np.arange(1, n + 1, dtype=float)
    d = np.array([math.cos(desired_heading_rad), math.sin(desired_heading_rad), 0.0])
    dpos = 30.0 * t[:, None] * d
    dvel = np.tile(30.0 * d, (n, 1))
    return CostProblem(aircraft, config or CostConfig(), dpos, dvel, np.zeros((0, n, 3)),
                       np.zeros(0)), dpos, dvel


@pytest.mark.parametrize(("desired_deg", "actual_deg", "error_deg"),
                         [(359.0, 0.0, -1.0), (0.0, 359.0, 1.0), (179.0, -179.0, -2.0),
                          (-179.0, 179.0, 2.0), (180.0, -170.0, -10.0), (90.0, 60.0, 30.0)])
def test_terminal_heading_error_is_wrapped(aircraft, desired_deg, actual_deg, error_deg):
    config = CostConfig(position_weight=0.0, speed_weight=0.0, limit_weight=0.0,
                        flight_path_weight=0.0, heading_weight=2.0)
    problem, dpos, _ = _straight_problem(aircraft, math.radians(desired_deg), config=config)
    a = math.radians(actual_deg)
    vel = np.tile([30.0 * math.cos(a), 30.0 * math.sin(a), 0.0], (5, 1))
    terms = problem.terms(dpos, vel, np.zeros_like(vel))
    assert terms.terminal == pytest.approx(2.0 * math.radians(error_deg) ** 2, rel=1e-9)
    batch = problem.batch_total(dpos[None], vel[None], np.zeros_like(vel)[None])
    assert batch[0] == pytest.approx(terms.total, rel=1e-12)
    # The gradient of the heading term has the sign of the wrapped error: rotating the final
    # velocity towards the desired heading by the short way lowers the cost.
    _, _, gv, _ = problem.value_and_gradient(dpos, vel, np.zeros_like(vel))
    towards = np.array([-math.sin(a), math.cos(a), 0.0]) * math.copysign(1.0, error_deg)
    assert float(gv[-1] @ towards) < 0


def test_obstacle_margin_matches_closed_form_geometry(aircraft):
    rng = np.random.default_rng(RNG_SEED)
    n, k = 30, 3
    centres = rng.uniform(-500, 500, size=(k, n, 3))
    radii = np.array([50.0, 120.0, 300.0])
    problem = CostProblem(aircraft, CostConfig(), np.zeros((n, 3)), np.tile([30.0, 0, 0], (n, 1)),
                          centres, radii)
    pos = rng.uniform(-600, 600, size=(n, 3))
    expected = np.array([[math.dist(pos[i], centres[o, i]) - radii[o] for i in range(n)]
                         for o in range(k)])
    got = problem.obstacle_margin_m(pos)
    assert got.shape == (k, n)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    batch = rng.uniform(-600, 600, size=(4, n, 3))
    got_b = problem.obstacle_margin_m(batch)
    assert got_b.shape == (4, k, n)
    for b in range(4):
        np.testing.assert_allclose(got_b[b], problem.obstacle_margin_m(batch[b]), rtol=1e-12)
    # A point exactly on a sphere's surface and one at its centre.
    on = centres[1, 7] + radii[1] * np.array([0.6, 0.0, 0.8])
    pos2 = pos.copy()
    pos2[7] = on
    pos2[8] = centres[2, 8]
    m = problem.obstacle_margin_m(pos2)
    assert m[1, 7] == pytest.approx(0.0, abs=1e-9)
    assert m[2, 8] == pytest.approx(-radii[2], abs=1e-9)


def test_cost_config_validation():
    with pytest.raises(ValueError, match=r"^position_weight:"):
        CostConfig(position_weight=-1.0)
    with pytest.raises(ValueError, match=r"^obstacle_margin_min_m:"):
        CostConfig(obstacle_margin_min_m=0.0)
    with pytest.raises(ValueError, match=r"^heading_weight:"):
        CostConfig(heading_weight=math.nan)


# ---------------------------------------------------------------------------------------------
# analytic gradient of the whole cost vs finite differences, through the planner's chain


@pytest.fixture(scope="module")
def scenario_b_plan(planner):
    return planner.plan(CRUISE, 0.0, REFERENCE, SCENARIO_B)


def _case(name, planner, scenario_b_plan):
    """(problem, p0, ic, z, description) for one gradient check; z is a random point."""
    rng = np.random.default_rng(RNG_SEED + sum(map(ord, name)))

    def noise(z, scale=0.3):
        return z + rng.normal(0.0, scale, z.shape)

    if name in ("cruise-free", "static-far"):
        obs = [] if name == "cruise-free" else [SphereObstacle((1500.0, 1500.0, 1000.0), 200.0)]
        problem, p0, ic, seeds, names = build_problem(planner, CRUISE, 0.0, REFERENCE, obs)
        return problem, p0, ic, noise(seeds[names.index("reference")])
    if name.startswith(("static-near", "moving-near", "inside")):
        margin = {"static-near-5": 5.0, "static-near-20": 20.0, "moving-near-10": 10.0,
                  "moving-near-50": 50.0, "inside-static": -30.0, "inside-moving": -60.0}[name]
        velocity = (0.0, 0.0, 0.0) if "static" in name else (-18.0, 6.0, 0.5)
        k = 250 if "static" in name else 320
        _, p0, ic, seeds, names = build_problem(planner, CRUISE, 0.0, REFERENCE, [])
        z = noise(seeds[names.index("reference")])
        ob = obstacle_beside(planner, p0, ic, z, k, margin, 180.0, velocity)
        problem, p0, ic, _, _ = build_problem(planner, CRUISE, 0.0, REFERENCE, [ob])
        return problem, p0, ic, z
    if name == "high-bank-scenario-b":
        # The optimised scenario-B plan flies close to the bank, speed and thrust limits.
        problem, p0, ic, _, _ = build_problem(planner, CRUISE, 0.0, REFERENCE, SCENARIO_B)
        return problem, p0, ic, noise(scenario_b_plan.free, 0.02)
    if name == "banked-start-past-limits":
        # Start in a 27 deg banked turn: the seeds overshoot the limits (quadratic continuation).
        phi = 27.0 * DEG
        n = 1.0 / math.cos(phi)
        inputs = [phi, float(planner.aircraft.drag_n(30.0, n)), n]
        state = np.array([0.0, 10.0, 1000.0, 0.0, 0.3, 30.0])
        _, p0, ic, seeds, names = build_problem(planner, state, 0.0, REFERENCE, [], inputs)
        z = noise(seeds[names.index("bank=max,thrust=cur,n=cur")])
        ob = obstacle_beside(planner, p0, ic, z, 40, 15.0, 200.0, (0.0, -10.0, 0.0))
        problem, p0, ic, _, _ = build_problem(planner, state, 0.0, REFERENCE, [ob], inputs)
        return problem, p0, ic, z
    if name == "heading-wrap":
        # Reference heading pi; the trajectory ends just across the branch cut (heading ~ -pi).
        ref = LineReference((0.0, 0.0, 1000.0), math.pi, 30.0)
        state = np.array([0.0, 0.0, 1000.0, 0.0, math.pi - 0.01, 30.0])
        ob = SphereObstacle((-1500.0, 330.0, 1000.0), 200.0, (5.0, -2.0, 0.0))
        problem, p0, ic, seeds, names = build_problem(planner, state, 0.0, ref, [ob])
        z = noise(seeds[names.index("reference")], 0.05)
        z[-1, 1] -= 1.0  # last velocity control point = final velocity: vy < 0
        return problem, p0, ic, z
    raise AssertionError(name)


GRADIENT_CASES = ["cruise-free", "static-far", "static-near-5", "static-near-20",
                  "moving-near-10", "moving-near-50", "inside-static", "inside-moving",
                  "high-bank-scenario-b", "banked-start-past-limits", "heading-wrap"]


@pytest.mark.parametrize("name", GRADIENT_CASES)
def test_gradient_equals_central_finite_differences(name, planner, scenario_b_plan):
    problem, p0, ic, z = _case(name, planner, scenario_b_plan)
    pos, vel, acc = grid_rows(planner, p0, ic, z)
    terms = problem.terms(pos, vel, acc)
    grad = gradient_of(planner, problem, p0, ic, z)
    fd = finite_difference(planner, problem, p0, ic, z)
    assert np.all(np.isfinite(grad)) and np.linalg.norm(fd) > 0
    rel = np.linalg.norm(grad - fd) / np.linalg.norm(fd)
    assert rel < 1e-5, f"{name}: relative gradient error {rel:.2e}"
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-5 * np.abs(fd).max())
    # value_and_gradient's value is the total of terms().
    assert problem.value_and_gradient(pos, vel, acc)[0] == pytest.approx(terms.total, rel=1e-12)

    # The case exercises what its name says.
    margins = limit_margins_pct(planner.aircraft, vel, acc)
    if name.startswith(("static-near", "moving-near")):
        d = penalty_margin_m(problem, pos)
        assert 0.5 * float(name.rsplit("-", 1)[1]) <= d <= 50.0 + 1e-6
    if name.startswith("inside"):
        assert penalty_margin_m(problem, pos) < -20.0  # deep below d_min: quadratic branch
    if name == "static-far":
        assert penalty_margin_m(problem, pos) > 500.0
    if name in ("cruise-free", "static-far", "static-near-5", "moving-near-10"):
        assert margins.min() > 20.0  # limits far away (cruise: 23 % below the top speed)
    if name == "high-bank-scenario-b":
        assert penalty_margin_m(problem, pos) < 60.0
        assert margins[2] < 10.0 and margins.min() > 0.0  # bank within 10 % of its limit
    if name == "banked-start-past-limits":
        assert margins.min() < 0.0 and 0.0 < penalty_margin_m(problem, pos) < 50.0
    if name == "heading-wrap":
        final_heading = math.atan2(vel[-1, 1], vel[-1, 0])
        assert final_heading < -3.0 and problem.desired_velocity_mps[-1, 0] < 0
        assert terms.terminal < 0.01  # wrapped: about (0.03 rad)^2, not (2 pi)^2
        assert 0.0 < penalty_margin_m(problem, pos) < 50.0

    # The obstacles contribute to the gradient checked (in the banked case the limit penalties
    # dominate it by orders of magnitude).
    if name not in ("cruise-free", "static-far", "banked-start-past-limits"):
        no_obstacles = CostProblem(problem.aircraft, problem.config, problem.desired_position_m,
                                   problem.desired_velocity_mps,
                                   problem.obstacle_centers_m[:0], problem.obstacle_radii_m[:0])
        g0 = gradient_of(planner, no_obstacles, p0, ic, z)
        assert np.linalg.norm(grad - g0) > 1e-3 * np.linalg.norm(grad)


def test_gradient_chain_matches_planner_objective(planner, scenario_b_plan):
    """The helper builds the same problem as the planner: same cost for the same plan."""
    problem, p0, ic, _, _ = build_problem(planner, CRUISE, 0.0, REFERENCE, SCENARIO_B)
    np.testing.assert_allclose(p0, scenario_b_plan.position0_m)
    np.testing.assert_allclose(ic, scenario_b_plan.initial, atol=1e-12)
    cost = cost_of(planner, problem, p0, ic, scenario_b_plan.free)
    assert cost == pytest.approx(scenario_b_plan.cost, rel=1e-12)
    # And the planner's own preconditioned objective has the same gradient (chain rule).
    _, gp, gv, ga = problem.value_and_gradient(*grid_rows(planner, p0, ic, scenario_b_plan.free))
    mine = gradient_of(planner, problem, p0, ic, scenario_b_plan.free)
    theirs = planner._pos_free_t @ gp + planner._vel_free_t @ gv + planner._acc_free_t @ ga
    np.testing.assert_allclose(theirs, mine, rtol=1e-12, atol=1e-15)


def test_obstacle_curvature_is_the_exact_position_hessian(planner, scenario_b_plan):
    """value_gradient_curvature: same value and gradients; the obstacle block is the exact
    Hessian of the cost w.r.t. each grid position (finite differences of the gradient)."""
    problem, p0, ic, z = _case("moving-near-10", planner, scenario_b_plan)
    pos, vel, acc = grid_rows(planner, p0, ic, z)
    value, grads, curv = problem.value_gradient_curvature(pos, vel, acc)
    ref = problem.value_and_gradient(pos, vel, acc)
    assert value == pytest.approx(ref[0], rel=1e-14)
    for mine, theirs in zip(grads, ref[1:], strict=True):
        np.testing.assert_allclose(mine, theirs, rtol=1e-14, atol=1e-300)
    n = pos.shape[0]
    assert curv.position.shape == (n, 3, 3)
    tracking = 2.0 * problem.config.position_weight / n * np.eye(3)
    margin = problem.obstacle_margin_m(pos)[0] - problem.config.obstacle_buffer_m
    closest = int(np.argmin(margin))
    h = 1e-3
    for k in (closest - 40, closest - 5, closest, closest + 12, 10, n - 1):
        fd = np.empty((3, 3))
        for j in range(3):
            step = np.zeros_like(pos)
            step[k, j] = h
            gp_plus = problem.value_and_gradient(pos + step, vel, acc)[1][k]
            gp_minus = problem.value_and_gradient(pos - step, vel, acc)[1][k]
            fd[:, j] = (gp_plus - gp_minus) / (2 * h)
        np.testing.assert_allclose(curv.position[k], fd - tracking, rtol=0,
                                   atol=1e-5 * np.abs(fd).max() + 1e-15)
        np.testing.assert_allclose(curv.position[k], curv.position[k].T, atol=1e-15)
    assert np.abs(curv.position[closest]).max() > 1e3 * np.abs(tracking).max()


@pytest.mark.parametrize("name", ["cruise-free", "static-near-5", "moving-near-10",
                                  "inside-moving", "heading-wrap"])
def test_gradient_default_basis(name, default_planner):
    """The same finite-difference check with the default quintic B-spline (27 free values)."""
    problem, p0, ic, z = _case(name, default_planner, None)
    grad = gradient_of(default_planner, problem, p0, ic, z)
    fd = finite_difference(default_planner, problem, p0, ic, z)
    rel = np.linalg.norm(grad - fd) / np.linalg.norm(fd)
    assert rel < 1e-5, f"{name}: relative gradient error {rel:.2e}"


def test_long_range_preset_keeps_a_wider_margin(aircraft):
    """CostConfig.long_range: the first default's shapes; the plan turns away earlier and
    keeps tens of metres beyond the buffer, where the default keeps about the buffer."""
    lr = CostConfig.long_range(heading_weight=2.0)
    assert (lr.obstacle_scale, lr.obstacle_decay_per_m, lr.limit_decay_per_pct) == (
        2000.0, 0.05, 0.5)
    assert lr.heading_weight == 2.0 and lr.obstacle_buffer_m == CostConfig().obstacle_buffer_m
    margins = {}
    for name, cost in (("default", CostConfig()), ("long-range", lr)):
        plan = Planner(aircraft, PlannerConfig(cost=cost)).plan(CRUISE, 0.0, REFERENCE,
                                                               SCENARIO_B)
        assert plan.safe
        margins[name] = plan.min_margin_m - cost.obstacle_buffer_m
    assert 0.0 < margins["default"] < 5.0
    assert margins["long-range"] > 20.0


def test_cost_problem_derived_arrays_are_computed_once_per_problem():
    """The kernels' scalars and arrays of a problem are computed on first use and kept (the
    same objects later); a problem built with other obstacles gets its own."""
    from dataclasses import replace

    n = 20
    des = np.zeros((n, 3))
    des[:, 0] = np.arange(1, n + 1) * 30.0
    vel = np.tile([30.0, 0.0, 0.0], (n, 1))
    centers = np.tile([300.0, 50.0, 0.0], (1, n, 1))
    prob = CostProblem(aerosonde(), CostConfig(), des, vel, centers, np.array([100.0]))
    assert prob.params is prob.params and prob._arrays is prob._arrays
    assert prob._radii is prob._radii and np.all(prob._radii == 100.0)
    assert type(prob).params.__doc__ and type(prob)._arrays.__doc__
    other = replace(prob, obstacle_radii_m=np.array([150.0]))
    assert np.all(other._radii == 150.0) and np.all(prob._radii == 100.0)
    assert np.all(other._arrays[4] == 150.0 + CostConfig().obstacle_buffer_m)


def test_an_integer_weight_is_stored_as_a_float():
    # (an int field reached the kernels as another argument type: Numba compiled them again
    # inside the first replan, 8 s counted in its solve_ms)
    config = CostConfig(position_weight=1, obstacle_buffer_m=20)
    assert type(config.position_weight) is float and type(config.obstacle_buffer_m) is float
    assert config == CostConfig(position_weight=1.0, obstacle_buffer_m=20.0)


def test_safety_margin_is_swept_between_grid_points(aircraft):
    """A zone closing fast enough to jump across the track between two grid points is still
    seen: the margin is the closed-form closest approach of the straight relative motion."""
    n, step_s = 40, 0.2
    t = step_s * np.arange(1, n + 1)
    vel = np.tile([30.0, 0.0, 0.0], (n, 1))
    pos = np.column_stack([30.0 * t, np.zeros(n), np.full(n, 1000.0)])
    miss_m, radius_m = 6.0, 20.0
    # head-on at 250 m/s, abreast of the aircraft at t = 4.1 s: between the points at 4.0 and 4.2
    centres = np.column_stack([30.0 * 4.1 - 250.0 * (t - 4.1), np.full(n, miss_m),
                               np.full(n, 1000.0)])[None]
    problem = CostProblem(aircraft, CostConfig(), pos, vel, centres, np.array([radius_m]))
    points_only = float(problem.obstacle_margin_m(pos).min())
    assert points_only > 0.0  # the grid points alone see no zone entered
    margin, within = problem.safety(pos, vel, np.zeros_like(vel))
    assert within
    assert margin == pytest.approx(miss_m - radius_m, abs=1e-9)
    # and where the closest approach is a grid point, the margin is that point's distance
    centres_at_point = centres.copy()
    centres_at_point[0, :, 0] += 0.1 * 280.0  # abreast at t = 4.2 s
    problem = CostProblem(aircraft, CostConfig(), pos, vel, centres_at_point,
                          np.array([radius_m]))
    assert problem.safety(pos, vel, np.zeros_like(vel))[0] == float(
        problem.obstacle_margin_m(pos).min())
