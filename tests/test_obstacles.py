"""Tests of splinecas.obstacles against closed-form geometry and Python-loop oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.obstacles import ObstacleField, SphereObstacle

RNG_SEED = 20240611


def loop_center_distance(obstacles, points, times):
    """Oracle: distance from each point to each obstacle centre, one Python loop per pair."""
    out = np.empty((len(obstacles), len(points)))
    for k, ob in enumerate(obstacles):
        for n, (p, t) in enumerate(zip(points, times, strict=True)):
            c = [ob.center_m[j] + ob.velocity_mps[j] * t for j in range(3)]
            out[k, n] = math.dist(p, c)
    return out


# ---------------------------------------------------------------------------------------------
# SphereObstacle validation


@pytest.mark.parametrize("radius", [0.0, -1.0, -200.0, math.nan, math.inf, "200", None])
def test_sphere_rejects_bad_radius(radius):
    with pytest.raises(ValueError, match=r"^radius_m:"):
        SphereObstacle((0.0, 0.0, 1000.0), radius)


@pytest.mark.parametrize("center", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (1.0, 2.0),
                                    (1.0, 2.0, 3.0, 4.0), ((1.0, 2.0, 3.0),)])
def test_sphere_rejects_bad_center(center):
    with pytest.raises(ValueError, match=r"^center_m:"):
        SphereObstacle(center, 100.0)


@pytest.mark.parametrize("velocity", [(math.nan, 0.0, 0.0), (0.0, 0.0), (0.0, -math.inf, 1.0)])
def test_sphere_rejects_bad_velocity(velocity):
    with pytest.raises(ValueError, match=r"^velocity_mps:"):
        SphereObstacle((0.0, 0.0, 0.0), 100.0, velocity)


@pytest.mark.parametrize("appears", [math.nan, math.inf, "soon"])
def test_sphere_rejects_bad_appearance_time(appears):
    with pytest.raises(ValueError, match=r"^appears_s:"):
        SphereObstacle((0.0, 0.0, 0.0), 100.0, appears_s=appears)


@pytest.mark.parametrize("ident", ["", "uav/2", "..\\x", "a\nb", "a\tb", 7])
def test_sphere_rejects_ids_that_cannot_name_a_file(ident):
    with pytest.raises(ValueError, match=r"^id: expected"):
        SphereObstacle((0, 0, 0), 10, id=ident)


def test_sphere_accepts_ids_with_spaces_dots_and_letters_of_any_script():
    for ident in ("UAV 2", "n123.ab-c_d", "élan", "...", "a,b", 'say "hi"'):
        assert SphereObstacle((0, 0, 0), 10, id=ident).id == ident


def test_sphere_normalises_fields_and_predicts_straight_line():
    ob = SphereObstacle(np.array([2000, 10, 1000]), 200, velocity_mps=[-18, 0, 0.5], id="i1")
    assert ob.center_m == (2000.0, 10.0, 1000.0)
    assert isinstance(ob.radius_m, float) and ob.radius_m == 200.0
    assert ob.velocity_mps == (-18.0, 0.0, 0.5)
    assert ob.is_moving
    assert not SphereObstacle((0, 0, 0), 1.0).is_moving
    t = np.array([0.0, 10.0, 55.5])
    expected = np.array([[2000.0 - 18.0 * s, 10.0, 1000.0 + 0.5 * s] for s in t])
    np.testing.assert_allclose(ob.center_at(t), expected, rtol=0, atol=1e-12)
    assert ob.center_at(3.0).shape == (3,)
    assert ob.center_at(np.zeros((2, 4))).shape == (2, 4, 3)


def test_field_rejects_non_sphere_items():
    with pytest.raises(ValueError, match=r"^obstacles\[1\]:"):
        ObstacleField.from_obstacles([SphereObstacle((0, 0, 0), 1.0), ((0, 0, 0), 1.0)])


# ---------------------------------------------------------------------------------------------
# ObstacleField geometry


@pytest.fixture(scope="module")
def mixed_field():
    obstacles = (
        SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0), id="head-on"),
        SphereObstacle((2100.0, 10.0, 1000.0), 200.0, (15.0, 0.0, 0.0), id="overtaken"),
        SphereObstacle((1500.0, -300.0, 950.0), 150.0, id="static"),
        SphereObstacle((0.0, 3000.0, 1200.0), 50.0, (3.0, -25.0, -1.0), appears_s=30.0,
                       id="pop-up"),
    )
    return obstacles, ObstacleField.from_obstacles(obstacles)


def test_field_arrays_and_roundtrip(mixed_field):
    obstacles, field = mixed_field
    assert len(field) == 4
    assert field.centers_m.shape == (4, 3) and field.velocities_mps.shape == (4, 3)
    assert field.radii_m.shape == (4,) and field.appears_s.shape == (4,)
    assert field.ids == ("head-on", "overtaken", "static", "pop-up")
    for arr in (field.centers_m, field.velocities_mps, field.radii_m, field.appears_s):
        assert not arr.flags.writeable
    assert field.obstacles() == obstacles


def test_centers_at_is_straight_line_prediction(mixed_field):
    obstacles, field = mixed_field
    t = np.linspace(0.0, 100.0, 11)
    centers = field.centers_at(t)
    assert centers.shape == (4, 11, 3)
    for k, ob in enumerate(obstacles):
        for n, s in enumerate(t):
            expected = [ob.center_m[j] + s * ob.velocity_mps[j] for j in range(3)]
            np.testing.assert_allclose(centers[k, n], expected, rtol=0, atol=1e-9)


def test_static_distances_are_closed_form():
    ob = SphereObstacle((100.0, -20.0, 1000.0), 50.0)
    field = ObstacleField.from_obstacles([ob])
    # Points at known offsets from the centre: 3-4-5 and 1-2-2 triangles, the centre itself.
    points = np.array([[100.0 + 30.0, -20.0 + 40.0, 1000.0],   # 50 from centre: on surface
                       [100.0 + 60.0, -20.0, 1000.0 + 80.0],   # 100 from centre
                       [100.0 + 10.0, -20.0 + 20.0, 1000.0 - 20.0],  # 30: 20 m inside
                       [100.0, -20.0, 1000.0]])               # at the centre
    t = np.array([0.0, 5.0, 99.0, -3.0])  # static: time does not matter
    np.testing.assert_allclose(field.center_distance_m(points, t), [[50.0, 100.0, 30.0, 0.0]],
                               atol=1e-9)
    np.testing.assert_allclose(field.surface_distance_m(points, t), [[0.0, 50.0, -20.0, -50.0]],
                               atol=1e-9)


def test_moving_distances_are_closed_form():
    # Head-on: aircraft at x = 30 t, intruder at x = 2000 - 18 t, both on the same line, so the
    # centre distance is |2000 - 48 t| and the surface distance that minus the radius.
    ob = SphereObstacle((2000.0, 10.0, 1000.0), 200.0, (-18.0, 0.0, 0.0))
    field = ObstacleField.from_obstacles([ob])
    t = np.linspace(0.0, 100.0, 501)
    points = np.stack([30.0 * t, np.full_like(t, 10.0), np.full_like(t, 1000.0)], axis=1)
    np.testing.assert_allclose(field.center_distance_m(points, t)[0], np.abs(2000.0 - 48.0 * t),
                               atol=1e-9)
    surface = field.surface_distance_m(points, t)[0]
    np.testing.assert_allclose(surface, np.abs(2000.0 - 48.0 * t) - 200.0, atol=1e-9)
    # Contact when 2000 - 48 t = 200, i.e. t = 37.5 s.
    contact = field.surface_distance_m([[30.0 * 37.5, 10.0, 1000.0]], [37.5])
    assert contact.shape == (1, 1) and contact[0, 0] == pytest.approx(0.0, abs=1e-9)
    # A crossing intruder: closest approach of relative motion with a known minimum.
    # Relative position (30 t - 1500, 1500 - 30 t, -10): closest, 10 m, at t = 50 s.
    cross = ObstacleField.from_obstacles([SphereObstacle((1500.0, -1490.0, 1010.0), 100.0,
                                                         (0.0, 30.0, 0.0))])
    d = cross.center_distance_m(points, t)[0]
    np.testing.assert_allclose(d, np.sqrt(2.0 * (30.0 * t - 1500.0) ** 2 + 100.0), atol=1e-9)
    assert t[np.argmin(d)] == pytest.approx(50.0)
    assert d.min() == pytest.approx(10.0, abs=1e-9)


def test_distance_shapes(mixed_field):
    _, field = mixed_field
    rng = np.random.default_rng(RNG_SEED)
    points = rng.uniform(-500, 3000, size=(37, 3))
    t = rng.uniform(0, 100, size=37)
    assert field.center_distance_m(points, t).shape == (4, 37)
    assert field.surface_distance_m(points, t).shape == (4, 37)
    empty = ObstacleField.from_obstacles(())
    assert len(empty) == 0
    assert empty.center_distance_m(points, t).shape == (0, 37)
    assert empty.surface_distance_m(points, t).shape == (0, 37)
    assert empty.centers_at(t).shape == (0, 37, 3)


def test_known_at_filters_by_appearance_time(mixed_field):
    _, field = mixed_field
    assert field.known_at(0.0).ids == ("head-on", "overtaken", "static")
    assert field.known_at(29.999).ids == ("head-on", "overtaken", "static")
    assert field.known_at(30.0).ids == field.ids  # appears_s <= t: known at that instant
    assert field.known_at(1e6).ids == field.ids
    before = field.known_at(-1.0)
    assert len(before) == 0 and before.centers_m.shape == (0, 3)
    sub = field.known_at(10.0)
    np.testing.assert_array_equal(sub.centers_m, field.centers_m[:3])
    np.testing.assert_array_equal(sub.velocities_mps, field.velocities_mps[:3])
    np.testing.assert_array_equal(sub.radii_m, field.radii_m[:3])
    assert not sub.centers_m.flags.writeable
    # The subset's distances are the matching rows of the full field's.
    pts = np.array([[0.0, 0.0, 1000.0], [1000.0, 50.0, 1000.0]])
    tt = np.array([0.0, 33.0])
    np.testing.assert_allclose(sub.surface_distance_m(pts, tt),
                               field.surface_distance_m(pts, tt)[:3])


def test_many_obstacles_vectorised_equals_loop():
    rng = np.random.default_rng(RNG_SEED + 1)
    obstacles = [SphereObstacle(tuple(rng.uniform(-3000, 3000, 3)), float(rng.uniform(10, 400)),
                                tuple(rng.uniform(-40, 40, 3)), id=f"o{k}")
                 for k in range(64)]
    field = ObstacleField.from_obstacles(obstacles)
    t = np.sort(rng.uniform(0.0, 100.0, 500))
    points = rng.uniform(-3000, 3000, size=(500, 3))
    oracle = loop_center_distance(obstacles, points, t)
    got = field.center_distance_m(points, t)
    assert got.shape == (64, 500)
    np.testing.assert_allclose(got, oracle, rtol=1e-12, atol=1e-9)
    radii = np.array([ob.radius_m for ob in obstacles])
    np.testing.assert_allclose(field.surface_distance_m(points, t), oracle - radii[:, None],
                               rtol=1e-12, atol=1e-9)


def test_surface_direction_is_distance_gradient():
    rng = np.random.default_rng(RNG_SEED + 2)
    obstacles = [SphereObstacle(tuple(rng.uniform(-500, 500, 3)), 80.0,
                                tuple(rng.uniform(-20, 20, 3))) for _ in range(3)]
    field = ObstacleField.from_obstacles(obstacles)
    t = np.linspace(0.0, 20.0, 7)
    points = rng.uniform(-600, 600, size=(7, 3))
    dist, direction = field.surface_distance_and_direction(points, t)
    np.testing.assert_allclose(dist, field.surface_distance_m(points, t), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(direction, axis=-1), 1.0, atol=1e-12)
    h = 1e-5
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        fd = (field.surface_distance_m(points + step, t)
              - field.surface_distance_m(points - step, t)) / (2 * h)
        np.testing.assert_allclose(direction[..., j], fd, atol=1e-7)
    # At the centre itself the direction is +z (finite).
    centre_field = ObstacleField.from_obstacles([SphereObstacle((1.0, 2.0, 3.0), 5.0)])
    d, u = centre_field.surface_distance_and_direction(np.array([[1.0, 2.0, 3.0]]),
                                                      np.array([0.0]))
    assert d[0, 0] == pytest.approx(-5.0)
    np.testing.assert_array_equal(u[0, 0], [0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------------
# the k-d tree queries used to cull static obstacles


def _brute_gaps(field, points):
    rel = points[:, None, :] - field.centers_m[None]
    return np.sqrt((rel**2).sum(-1)) - field.radii_m[None]  # (M, K)


def test_static_near_and_static_margin_equal_brute_force():
    rng = np.random.default_rng(4)
    obstacles = [SphereObstacle(tuple(rng.uniform(-2000, 2000, 3)), float(rng.uniform(5, 80)),
                                tuple(rng.normal(0, 5, 3)) if k % 7 == 0 else (0.0, 0.0, 0.0))
                 for k in range(300)]
    field = ObstacleField.from_obstacles(obstacles)
    static = field.is_static
    assert 0 < static.sum() < len(field)
    points = rng.uniform(-2000, 2000, (40, 3))
    gaps = _brute_gaps(field, points)
    # 1500 m: points with more centres within reach than the nearest-neighbour query returns
    # (the ball-query branch)
    assert (np.sum(gaps[:, static] <= 1500.0, axis=1) > 16).any()
    for distance in (0.0, 50.0, 300.0, 1500.0):
        expected = np.flatnonzero(static & np.any(gaps <= distance, axis=0))
        np.testing.assert_array_equal(field.static_near(points, distance), expected)
    assert field.static_margin_m(points) == pytest.approx(gaps[:, static].min(), abs=1e-9)
    # a point inside a static zone: negative margin
    k = int(np.flatnonzero(static)[0])
    inside = field.centers_m[k][None] + 0.5 * field.radii_m[k] * np.array([[1.0, 0, 0]])
    assert field.static_margin_m(inside) == pytest.approx(-0.5 * field.radii_m[k], abs=1e-9)
    empty = ObstacleField.from_obstacles([])
    assert empty.static_near(points, 10.0).size == 0
    assert empty.static_margin_m(points) == math.inf
    np.testing.assert_array_equal(field.subset(np.array([3, 1])).ids,
                                  (field.ids[1], field.ids[3]))


# ---------------------------------------------------------------------------------------------
# Obstacles along a sampled path (an equipped aircraft's broadcast plan)


def _circle_path(start_s=5.0, step_s=0.2, n=101):
    """Samples of a 400 m circle flown at 30 m/s (an oracle in closed form)."""
    t = start_s + step_s * np.arange(n)
    w = 30.0 / 400.0
    pos = np.stack([400.0 * np.sin(w * t), 400.0 * (1 - np.cos(w * t)), 1000.0 + 0.5 * t], 1)
    return t, pos


def test_path_obstacle_centre_is_the_path_at_its_samples_and_straight_beyond_its_ends():
    from splinecas.obstacles import SampledPath

    t, pos = _circle_path()
    path = SampledPath(5.0, 0.2, pos)
    ob = SphereObstacle(tuple(pos[0]), 150.0, (30.0, 0.0, 0.5), id="peer", epoch_s=5.0,
                        path=path)
    field = ObstacleField.from_obstacles([SphereObstacle((0, 0, 0), 10.0), ob])
    got = field.centers_at(t)
    np.testing.assert_array_equal(got[1], pos)                       # the samples exactly
    np.testing.assert_array_equal(got[0], np.zeros((t.size, 3)))      # others untouched
    mid = field.centers_at(t[:-1] + 0.1)[1]                           # halfway: the chord
    np.testing.assert_allclose(mid, 0.5 * (pos[:-1] + pos[1:]), atol=1e-9)
    end_v = (pos[-1] - pos[-2]) / 0.2
    after = field.centers_at([t[-1] + 10.0])[1, 0]
    np.testing.assert_allclose(after, pos[-1] + 10.0 * end_v, atol=1e-9)
    first_v = (pos[1] - pos[0]) / 0.2
    np.testing.assert_allclose(field.centers_at([t[0] - 3.0])[1, 0], pos[0] - 3.0 * first_v,
                               atol=1e-9)
    # a path makes an obstacle moving, whatever its velocity says; it survives subsets
    still = replace_path = SphereObstacle((0, 0, 0), 10.0, id="s", path=path)
    assert still.is_moving and replace_path is still
    both = ObstacleField.from_obstacles([ob, still, SphereObstacle((0, 0, 0), 10.0)])
    assert list(both.is_static) == [False, False, True]
    sub = both.subset(np.array([1]))
    np.testing.assert_array_equal(sub.centers_at(t)[0], pos)
    assert both.obstacles() == (ob, still, SphereObstacle((0, 0, 0), 10.0))
    assert both.known_at(0.0).paths == (path, path, None)


def test_path_obstacle_distances_and_margins_follow_the_path():
    from splinecas.obstacles import SampledPath

    t, pos = _circle_path()
    ob = SphereObstacle(tuple(pos[0]), 150.0, (30.0, 0.0, 0.0), epoch_s=5.0, margin_m=10.0,
                        margin_rate_mps=1.0, margin_cap_m=30.0, path=SampledPath(5.0, 0.2, pos))
    field = ObstacleField.from_obstacles([ob])
    pts = pos + np.array([0.0, 0.0, 200.0])           # 200 m above the path at every time
    np.testing.assert_allclose(field.surface_distance_m(pts, t), 50.0, atol=1e-9)
    np.testing.assert_allclose(field.margins_at(t),
                               np.minimum(np.hypot(10.0, t - 5.0), 30.0)[None], atol=1e-12)


def test_straight_from_replaces_a_path_by_a_straight_line_from_its_centre_now():
    from splinecas.obstacles import SampledPath

    t, pos = _circle_path()
    ob = SphereObstacle(tuple(pos[0]), 150.0, (30.0, 0.0, 0.0), epoch_s=5.0, margin_m=4.0,
                        path=SampledPath(5.0, 0.2, pos))
    other = SphereObstacle((1.0, 2.0, 3.0), 20.0, (1.0, 0.0, 0.0), turn_rate_rps=0.1)
    field = ObstacleField.from_obstacles([ob, other])
    out = field.straight_from(float(t[10]), {0: (0.0, -5.0, 0.0)})
    assert out.paths == (None, None)
    got = out.centers_at([t[10], t[10] + 4.0])[0]
    np.testing.assert_allclose(got, [pos[10], pos[10] + [0.0, -20.0, 0.0]], atol=1e-9)
    np.testing.assert_array_equal(out.centers_at(t)[1], field.centers_at(t)[1])
    assert out.prediction[0, 3] == 4.0 and out.prediction[0, 0] == t[10]


@pytest.mark.parametrize("bad", [np.zeros((1, 3)), np.zeros((4, 2)), np.full((3, 3), np.nan)])
def test_sampled_path_rejects_bad_positions(bad):
    from splinecas.obstacles import SampledPath

    with pytest.raises(ValueError, match=r"^positions_m:"):
        SampledPath(0.0, 0.2, bad)
    with pytest.raises(ValueError, match=r"^step_s:"):
        SampledPath(0.0, 0.0, np.zeros((3, 3)))


def test_stacked_paths_equal_each_path_with_its_fading_offset():
    from splinecas.obstacles import SampledPath

    _, pos = _circle_path()
    a = SampledPath(5.0, 0.2, pos)
    b = SampledPath(2.0, 0.5, pos[:40] * 0.5).with_offset((30.0, -40.0, 5.0), 9.0, 5.0)
    field = ObstacleField.from_obstacles([
        SphereObstacle((0, 0, 0), 10.0, (1.0, 0, 0)), SphereObstacle(tuple(pos[0]), 1.0, path=a),
        SphereObstacle(tuple(pos[0]), 1.0, path=b)])
    q = np.linspace(-5.0, 40.0, 97)
    got = field.centers_at(q)
    np.testing.assert_array_equal(got[1], a.at(q))
    np.testing.assert_allclose(got[2], b.at(q), rtol=0, atol=1e-12)
    fade = np.exp(-np.maximum(q - 9.0, 0.0) / 5.0)[:, None]   # oracle of the offset
    np.testing.assert_allclose(b.at(q) - SampledPath(2.0, 0.5, pos[:40] * 0.5).at(q),
                               fade * np.array([30.0, -40.0, 5.0]), rtol=0, atol=1e-9)
