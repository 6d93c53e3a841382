"""The side-of-passing term in the compiled cost: value, gradient, curvature, seed choice.

The oracle is a plain loop over rows and grid points of the documented formula
(``docs/rules.md``)::

    J_side = (w / N) sum_s sum_n max(0, -(p_n - p_n^ref) . d_sn - a_s)^2

with ``d_sn = 0`` where row ``s`` is inactive. The kernels count it in the position term; the
tests take the difference of two problems that differ only by the side arrays, so that the
rest of the cost (checked in ``test_cost.py``) cancels.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.cost import CostConfig, CostProblem
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner
from splinecas.reference import LineReference

CRUISE = np.array([0.0, 10.0, 1000.0, 0.0, 0.0, 30.0])
REFERENCE = LineReference((0.0, 10.0, 1000.0), 0.0, 30.0)
HEAD_ON = SphereObstacle((2500.0, 10.0, 1000.0), 150.0, (-20.0, 0.0, 0.0), id="intruder1")


def oracle(pos, ref, directions, allowance, weight):
    """Value (float), gradient (N, 3) and position Hessian (N, 3, 3) by plain loops."""
    n = pos.shape[0]
    value = 0.0
    grad = np.zeros((n, 3))
    hess = np.zeros((n, 3, 3))
    for s in range(directions.shape[0]):
        for k in range(n):
            d = directions[s, k]
            if not np.any(d):
                continue
            u = -float(np.dot(pos[k] - ref[k], d)) - allowance[s]
            if u > 0:
                value += weight / n * u * u
                grad[k] += -2.0 * weight / n * u * d
                hess[k] += 2.0 * weight / n * np.outer(d, d)
    return value, grad, hess


@pytest.fixture(scope="module")
def planner():
    return Planner(aerosonde())


@pytest.fixture(scope="module")
def case(planner):
    """A head-on problem, a trajectory that swings up to 49 m left then 49 m right of the
    reference (its y velocity control points +4, +4, -6, -6, +4, +4 m/s) and two side rows:
    right (-y) over the first 80 % of the horizon, and a tilted row with an
    allowance over the last 10 %, so that open, closed and inactive hinges are all present."""
    setup, seeds, names = planner.seeds(CRUISE, 0.0, REFERENCE, [HEAD_ON])
    z = seeds[list(names).index("reference")].copy()
    z[:, 1] += np.array([4.0, 4.0, -6.0, -6.0, 4.0, 4.0, 0.0, 0.0, 0.0])
    z = z + np.random.default_rng(5).normal(0.0, 0.2, z.shape)
    s = planner.grid.sample(setup.position0_m, setup.initial, z)
    pos, vel, acc = s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:]
    n = pos.shape[0]
    d = np.zeros((2, n, 3))
    d[0, : int(0.8 * n)] = (0.0, -1.0, 0.0)
    tilt = np.array([0.3, -1.0, 0.2])
    d[1, int(0.9 * n):] = tilt / np.linalg.norm(tilt)
    allowance = np.array([0.0, 3.0])
    base = setup.cost
    sided = replace(base, side_directions=d, side_allowance_m=allowance)
    return base, sided, pos, vel, acc, d, allowance, planner, setup, z


def test_case_has_every_regime(case):
    base, _, pos, _, _, d, allowance, *_ = case
    ref = base.desired_position_m
    u0 = -(pos - ref) @ d[0, 0]
    active = np.any(d[0] != 0, axis=1)
    assert np.sum(active & (u0 > 1.0)) > 20      # open: the wrong way, inside the window
    assert np.sum(active & (u0 < -1.0)) > 20     # closed: on the required side
    assert np.sum(~active & (u0 > 1.0)) > 20     # the wrong way but after the window
    u1 = -np.einsum("nj,nj->n", pos - ref, d[1]) - allowance[1]
    assert np.any(np.any(d[1] != 0, axis=1) & (u1 > 0.1))


def test_value_gradient_curvature_equal_the_oracle(case):
    base, sided, pos, vel, acc, d, allowance, *_ = case
    w = sided.config.side_weight
    value, grad, hess = oracle(pos, base.desired_position_m, d, allowance, w)
    assert value > 1e-3
    t0, t1 = base.terms(pos, vel, acc), sided.terms(pos, vel, acc)
    assert t1.position - t0.position == pytest.approx(value, rel=1e-10)
    assert sided.side_value(pos) == pytest.approx(value, rel=1e-12)
    for other in ("speed", "limits", "obstacles", "terminal"):
        assert getattr(t1, other) == getattr(t0, other)
    np.testing.assert_allclose(sided.batch_total(pos[None], vel[None], acc[None])[0],
                               t1.total, rtol=1e-13)
    j0, gp0, gv0, ga0 = base.value_and_gradient(pos, vel, acc)
    j1, gp1, gv1, ga1 = sided.value_and_gradient(pos, vel, acc)
    assert j1 - j0 == pytest.approx(value, rel=1e-10)
    np.testing.assert_allclose(gp1 - gp0, grad, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(gv1, gv0)
    np.testing.assert_array_equal(ga1, ga0)
    _, _, c0 = base.value_gradient_curvature(pos, vel, acc)
    jc, (gpc1, _, _), c1 = sided.value_gradient_curvature(pos, vel, acc)
    assert jc == pytest.approx(j1, rel=1e-13)
    np.testing.assert_allclose(gpc1, gp1, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(c1.position - c0.position, hess, rtol=1e-12, atol=1e-15)


def test_gradient_equals_finite_differences_through_the_planner_chain(case):
    """dJ/dz of the sided cost against central differences of J(z) (the hinge is C1)."""
    _, sided, *_, planner, setup, z = case
    g = planner.grid
    p0, ic = setup.position0_m, setup.initial

    def cost(zz):
        s = g.sample(p0, ic, zz)
        return sided.terms(s.position_m[1:], s.velocity_mps[1:], s.acceleration_mps2[1:]).total

    s = g.sample(p0, ic, z)
    _, gp, gv, ga = sided.value_and_gradient(s.position_m[1:], s.velocity_mps[1:],
                                             s.acceleration_mps2[1:])
    grad = g.pos_free[1:].T @ gp + g.vel_free[1:].T @ gv + g.acc_free[1:].T @ ga
    fd = np.empty_like(z)
    h = 1e-5
    for i in range(z.shape[0]):
        for j in range(3):
            e = np.zeros_like(z)
            e[i, j] = h
            fd[i, j] = (cost(z + e) - cost(z - e)) / (2 * h)
    rel = np.linalg.norm(grad - fd) / np.linalg.norm(fd)
    assert rel < 1e-5


def test_curvature_is_the_exact_position_hessian_off_the_corner(case):
    base, sided, pos, vel, acc, d, *_ = case
    _, _, curv = sided.value_gradient_curvature(pos, vel, acc)
    _, _, curv0 = base.value_gradient_curvature(pos, vel, acc)
    u0 = -(pos - base.desired_position_m) @ d[0, 0]
    active = np.any(d[0] != 0, axis=1)
    open_k = np.flatnonzero(active & (u0 > 2.0))
    closed_k = np.flatnonzero(active & (u0 < -2.0))
    h = 1e-4
    for k in (open_k[0], open_k[-1], closed_k[0]):
        fd = np.empty((3, 3))
        for j in range(3):
            step = np.zeros_like(pos)
            step[k, j] = h
            plus = sided.value_and_gradient(pos + step, vel, acc)[1][k]
            minus = sided.value_and_gradient(pos - step, vel, acc)[1][k]
            plus0 = base.value_and_gradient(pos + step, vel, acc)[1][k]
            minus0 = base.value_and_gradient(pos - step, vel, acc)[1][k]
            fd[:, j] = ((plus - minus) - (plus0 - minus0)) / (2 * h)
        np.testing.assert_allclose(curv.position[k] - curv0.position[k], fd, rtol=1e-6,
                                   atol=1e-9)
    k = open_k[0]
    assert (curv.position[k] - curv0.position[k])[1, 1] == pytest.approx(
        2.0 * sided.config.side_weight / pos.shape[0])


def test_argmin_counts_the_side_term(case):
    """The branch-and-bound seed choice equals the argmin of the totals with the term, and the
    term changes the choice between a left and a right seed."""
    base, _, *_, planner, setup, _ = case
    seeds = planner.seeds(CRUISE, 0.0, REFERENCE, [HEAD_ON]).coefficients
    g = planner.grid
    p0, ic = setup.position0_m, setup.initial
    pos = p0 + g.pos_ic[1:] @ ic + g.pos_free[1:] @ seeds
    vel = g.vel_ic[1:] @ ic + g.vel_free[1:] @ seeds
    acc = g.acc_ic[1:] @ ic + g.acc_free[1:] @ seeds
    n = pos.shape[1]
    chosen = {}
    for side in (+1.0, -1.0):
        d = np.zeros((1, n, 3))
        d[0, : n // 2, 1] = side
        sided = replace(base, side_directions=d)
        totals = sided.batch_total(pos, vel, acc)
        best = sided.argmin(pos, vel, acc)
        assert totals[best] <= totals.min() * (1 + 1e-9) + 1e-12
        chosen[side] = best
        assert sided.side_value(pos[best]) < 0.05 * sided.side_value(
            pos[int(np.argmax(totals))]) + 1e-9
    y = {s: pos[b, n // 3, 1] - base.desired_position_m[n // 3, 1] for s, b in chosen.items()}
    assert y[+1.0] >= 0.0 >= y[-1.0] and y[+1.0] - y[-1.0] > 10.0, y


def test_zero_weight_or_no_rows_is_no_term(case):
    base, _, pos, vel, acc, d, allowance, *_ = case
    off = CostProblem(base.aircraft, CostConfig(side_weight=0.0), base.desired_position_m,
                      base.desired_velocity_mps, base.obstacle_centers_m, base.obstacle_radii_m,
                      side_directions=d, side_allowance_m=allowance)
    assert off.terms(pos, vel, acc).total == base.terms(pos, vel, acc).total
    empty = replace(base, side_directions=np.zeros((0, pos.shape[0], 3)))
    assert empty.terms(pos, vel, acc).total == base.terms(pos, vel, acc).total


def test_side_arrays_are_checked(case):
    base, _, pos, vel, acc, d, *_ = case
    with pytest.raises(ValueError, match="side_directions"):
        replace(base, side_directions=d[:, :-1]).terms(pos, vel, acc)
    with pytest.raises(ValueError, match="side_allowance_m"):
        replace(base, side_directions=d, side_allowance_m=[1.0, math.inf]).terms(pos, vel, acc)
    with pytest.raises(ValueError, match="side_allowance_m"):
        replace(base, side_directions=d, side_allowance_m=[1.0]).terms(pos, vel, acc)
    with pytest.raises(ValueError, match="side_directions"):
        bad = d.copy()
        bad[0, 0, 0] = math.nan
        replace(base, side_directions=bad).terms(pos, vel, acc)


def test_with_sides_is_replace_sharing_the_obstacle_arrays(case):
    """``with_sides`` gives the cost of a freshly built problem with those sides, bit for bit,
    and reuses (not copies) the arrays that do not depend on the sides."""
    base, _, pos, vel, acc, d, allowance, *_ = case
    base.terms(pos, vel, acc)  # (the derived arrays computed)
    shared = base.with_sides(d, allowance)
    fresh = replace(base, side_directions=d, side_allowance_m=allowance)
    assert shared.terms(pos, vel, acc) == fresh.terms(pos, vel, acc)
    assert np.array_equal(shared.batch_total(pos[None], vel[None], acc[None]),
                          fresh.batch_total(pos[None], vel[None], acc[None]))
    assert all(a is b for a, b in zip(shared._arrays, base._arrays, strict=True))
    assert shared.side_value(pos) == fresh.side_value(pos) > 0.0
