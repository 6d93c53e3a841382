"""The plan check's shortcut: a bound from every fifth point never calls an obstacle clear of
a plan that the full check (every point) finds within the margin, and obstacles' speed
bounds hold."""

from __future__ import annotations

import numpy as np
import pytest

from splinecas.obstacles import ObstacleField, SampledPath, SphereObstacle
from splinecas.simulation import _unsure_by_bound

STEP = 0.2


def _random_field(rng, n):
    obs = []
    for k in range(n):
        c = rng.uniform(-1500, 1500, 3) * [1, 1, 0.05] + [0, 0, 1000]
        v = rng.normal(0, 20, 3) * [1, 1, 0.1]
        kind = k % 3
        if kind == 0:      # straight, with a growing margin
            obs.append(SphereObstacle(tuple(c), 150.0, tuple(v), id=f"s{k}", epoch_s=3.0,
                                      margin_m=rng.uniform(0, 30), margin_rate_mps=1.5,
                                      margin_cap_m=80.0))
        elif kind == 1:    # turning
            obs.append(SphereObstacle(tuple(c), 150.0, tuple(v), id=f"t{k}",
                                      turn_rate_rps=rng.uniform(-0.1, 0.1), turn_for_s=40.0))
        else:              # along a wiggly sampled path with a fading offset
            t = np.arange(300) * STEP
            pos = c + np.outer(t, v) + 80.0 * np.sin(t / 4.0)[:, None] * [1, -1, 0]
            path = SampledPath(-1.1, STEP, pos).with_offset(rng.normal(0, 40, 3), 0.0, 5.0)
            obs.append(SphereObstacle(tuple(pos[0]), 150.0, tuple(v), id=f"p{k}", path=path,
                                      margin_m=10.0, margin_rate_mps=0.5, margin_cap_m=50.0))
    return ObstacleField.from_obstacles(obs)


def test_speed_bounds_hold_on_a_fine_grid():
    rng = np.random.default_rng(3)
    field_ = _random_field(rng, 12)
    t = np.linspace(-20.0, 120.0, 14001)
    c = field_.centers_at(t)
    speed = np.linalg.norm(np.diff(c, axis=1), axis=2) / np.diff(t)
    assert np.all(speed.max(axis=1) <= field_.speed_bounds_mps() * (1 + 1e-9) + 1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_the_bound_never_calls_a_conflict_clear(seed):
    rng = np.random.default_rng(seed)
    field_ = _random_field(rng, 9)
    times = 2.0 + np.arange(0, 401) * STEP
    called_clear = found_near = 0
    for _ in range(60):
        start = rng.uniform(-2000, 2000, 3) * [1, 1, 0] + [0, 0, 1000]
        heading = rng.uniform(0, 2 * np.pi)
        turn = rng.uniform(-0.05, 0.05)
        h = heading + turn * (times - times[0])
        vel = 30.0 * np.stack([np.cos(h), np.sin(h), np.zeros_like(h)], axis=1)
        path = start + np.cumsum(vel * STEP, axis=0)
        exact = (field_.surface_distance_m(path, times) - field_.margins_at(times)).min(axis=1)
        for gap in (5.0, 60.0, 200.0):
            unsure = _unsure_by_bound(field_, times, path, gap)
            called_clear += int(np.count_nonzero(~unsure))
            assert np.all(exact[~unsure] > gap)
            found_near += int(np.count_nonzero(exact <= gap))
    # the regime: both answers occur
    assert called_clear > 10 and found_near > 10
