"""The side-of-passing estimate (``rules.compliance.pass_sides``) against independent oracles,
and the planner's early return when nothing needs a held side."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.aircraft import aerosonde
from splinecas.obstacles import SphereObstacle
from splinecas.planner import Planner
from splinecas.reference import LineReference
from splinecas.rules.compliance import pass_sides


def _naive(t, rel):
    """The definition, one trajectory at a time: argmin of the distance, np.gradient over the
    whole trajectory, the cross product there."""
    flat = rel.reshape(-1, t.size, 3)
    k, dist, lat = [], [], []
    for r in flat:
        d = np.linalg.norm(r, axis=1)
        i = int(np.argmin(d))
        u = np.gradient(r, t, axis=0)[i]
        k.append(i)
        dist.append(d[i])
        lat.append((u[0] * r[i, 1] - u[1] * r[i, 0]) / np.hypot(u[0], u[1]))
    shape = rel.shape[:-2]
    return (np.array(k).reshape(shape), np.array(dist).reshape(shape),
            np.array(lat).reshape(shape))


@pytest.mark.parametrize("uniform", [True, False])
def test_pass_sides_matches_the_gradient_of_the_whole_trajectory(uniform):
    rng = np.random.default_rng(3)
    n = 60
    t = np.linspace(0.0, 30.0, n) if uniform else np.sort(rng.uniform(0.0, 30.0, n))
    b, k = 7, 3
    # curved relative tracks (random quadratics), some with the closest approach at an end
    a0 = rng.normal(0, 300, (b, k, 1, 3))
    a1 = rng.normal(0, 30, (b, k, 1, 3))
    a2 = rng.normal(0, 1, (b, k, 1, 3))
    tt = t[None, None, :, None]
    rel = a0 + a1 * (tt - 15.0) + a2 * (tt - 15.0) ** 2
    got = pass_sides(t, rel)
    want = _naive(t, rel)
    ends = (got[0] == 0) | (got[0] == n - 1)
    assert ends.any() and (~ends).any()  # both the inside formula and the one-sided ends
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-9, atol=1e-9)


def test_pass_sides_closed_form_straight_pass():
    # own minus intruder: x from -1000 to +1000 at 40 m/s, 120 m to the left (+y); the pass
    # is at t = 25 s, 120 m away, on the left (+1) of the relative velocity (+x)
    t = np.arange(0.0, 50.01, 0.5)
    rel = np.stack([-1000.0 + 40.0 * t, np.full_like(t, 120.0), np.zeros_like(t)], axis=1)
    k, dist, lat = pass_sides(t, np.stack([rel, rel * [1, -1, 1]]))
    assert t[k[0]] == pytest.approx(25.0) and t[k[1]] == pytest.approx(25.0)
    np.testing.assert_allclose(dist, [120.0, 120.0])
    np.testing.assert_allclose(lat, [120.0, -120.0])


def test_hold_sides_returns_early_and_unchanged_without_a_moving_obstacle_in_reach(
        monkeypatch):
    import splinecas.planner as pm

    calls = []
    real = pm.seed_sides

    def spy(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(pm, "seed_sides", spy)
    planner = Planner(aerosonde())
    ref = LineReference((0.0, 0.0, 1000.0), 0.0, 30.0)
    x = [0, 0, 1000, 0, 0, 30]
    far = SphereObstacle((1500.0, 3000.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="far")
    plan = planner.plan(x, 0.0, ref, [far])
    assert plan.sides == {} and not calls  # 3 km off the path: nothing held, no side search
    near = SphereObstacle((2500.0, 1.0, 1000.0), 150.0, (-10.0, 0.0, 0.0), id="near")
    plan = planner.plan(x, 0.0, ref, [near])
    assert calls and plan.sides.get("near") in (-1, 1)  # on the path: its side is held
