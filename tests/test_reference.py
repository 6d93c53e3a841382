"""Tests of splinecas.reference against closed-form geometry and brute-force oracles."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from splinecas.reference import LineReference, Reference, WaypointReference

V = 30.0
RNG_SEED = 20240607


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------------------------------------
# straight line

LINE_CASES = [  # start, heading, flight path
    ((0.0, 10.0, 1000.0), 0.0, 0.0),
    ((150.0, -40.0, 800.0), 2.3, 0.12),
    ((-5.0, 3.0, 1200.0), -1.9, -0.25),
]


@pytest.mark.parametrize(("start", "heading", "gamma"), LINE_CASES)
def test_line_sample_is_closed_form(start, heading, gamma):
    ref = LineReference(start, heading, V, gamma)
    t = np.linspace(-100.0, 300.0, 41)
    pos, vel, acc = ref.sample(t)
    d = np.array([math.cos(gamma) * math.cos(heading), math.cos(gamma) * math.sin(heading),
                  math.sin(gamma)])
    np.testing.assert_allclose(pos, np.asarray(start) + V * t[:, None] * d, atol=1e-9)
    np.testing.assert_allclose(vel, np.broadcast_to(V * d, vel.shape), atol=1e-12)
    np.testing.assert_array_equal(acc, 0.0)
    assert pos.shape == vel.shape == acc.shape == (41, 3)
    assert ref.length_m == math.inf
    # scalar time -> one row
    assert ref.sample(2.0)[0].shape == (1, 3)


@pytest.mark.parametrize(("start", "heading", "gamma"), LINE_CASES)
def test_line_cross_and_along_track(start, heading, gamma):
    ref = LineReference(start, heading, V, gamma)
    d = ref.direction
    rng = np.random.default_rng(RNG_SEED)
    s = rng.uniform(-2000.0, 5000.0, 50)
    offsets = rng.normal(size=(50, 3))
    offsets -= (offsets @ d)[:, None] * d               # perpendicular to the line
    offsets *= rng.uniform(0.0, 400.0, 50)[:, None] / np.linalg.norm(offsets, axis=1)[:, None]
    points = np.asarray(start) + s[:, None] * d + offsets
    np.testing.assert_allclose(ref.cross_track_m(points), np.linalg.norm(offsets, axis=1),
                               atol=1e-8)
    np.testing.assert_allclose(ref.along_track_m(points), s, atol=1e-8)


def test_line_along_track_lag():
    ref = LineReference((0.0, 0.0, 1000.0), 0.7, V, 0.05)
    t = np.array([0.0, 10.0, 55.5, 200.0])
    gap = np.array([35.0, 0.0, -12.0, 250.0])           # negative gap: ahead of the reference
    pos, _, _ = ref.sample(t)
    behind = pos - gap[:, None] * ref.direction + np.array([0.0, 0.0, 20.0])  # plus an offset
    np.testing.assert_allclose(ref.along_track_lag_m(behind, t),
                               gap - 20.0 * ref.direction[2], atol=1e-9)
    flat = LineReference((0.0, 0.0, 1000.0), 0.7, V)
    pos, _, _ = flat.sample(t)
    np.testing.assert_allclose(flat.along_track_lag_m(pos - gap[:, None] * flat.direction, t),
                               gap, atol=1e-9)
    # scalar time broadcasts over the points
    np.testing.assert_allclose(flat.along_track_lag_m(flat.sample([5.0, 5.0])[0], 15.0),
                               [10 * V, 10 * V], atol=1e-9)


@pytest.mark.parametrize(("heading", "gamma"), [(0.0, 0.0), (2.9, 0.2), (3.5, -0.3),
                                                (-2.0, 0.5), (7.0, 0.0)])
def test_line_heading_and_flight_path_recovered(heading, gamma):
    ref = LineReference((1.0, 2.0, 3.0), heading, V, gamma)
    wrapped = math.atan2(math.sin(heading), math.cos(heading))
    assert ref.heading_rad(12.0) == pytest.approx(wrapped, abs=1e-12)
    assert ref.flight_path_rad(12.0) == pytest.approx(gamma, abs=1e-12)
    np.testing.assert_allclose(ref.heading_rad([-5.0, 0.0, 80.0]), wrapped, atol=1e-12)
    assert isinstance(ref.heading_rad(0.0), float)
    assert ref.line_heading_rad == heading and ref.line_flight_path_rad == gamma


# ---------------------------------------------------------------------------------------------
# waypoints: independent closed-form description of the fillets


def fillet_oracle(points, radius):
    """Per interior corner: (tangent length, radius, centre, start, end, u_in, u_out, delta).

    Written independently of the implementation: the centre is on the corner bisector at
    R / cos(delta / 2) from the corner (no fitting: only for corners that fit).
    """
    p = np.asarray(points, dtype=float)
    out = []
    for i in range(1, len(p) - 1):
        u_in, u_out = unit(p[i] - p[i - 1]), unit(p[i + 1] - p[i])
        delta = math.acos(np.clip(u_in @ u_out, -1.0, 1.0))
        tan_len = radius * math.tan(delta / 2)
        bis = unit(u_out - u_in)
        centre = p[i] + radius / math.cos(delta / 2) * bis
        out.append((tan_len, radius, centre, p[i] - tan_len * u_in, p[i] + tan_len * u_out,
                    u_in, u_out, delta))
    return out


def path_length_oracle(points, radius):
    p = np.asarray(points, dtype=float)
    total = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    for tan_len, r, *_, delta in fillet_oracle(p, radius):
        total += r * delta - 2 * tan_len
    return total


CORNER90 = [[0.0, 0.0, 1000.0], [1000.0, 0.0, 1000.0], [1000.0, 1000.0, 1000.0]]
CLIMB = [[0.0, 0.0, 1000.0], [1500.0, 0.0, 1000.0], [1500.0, 1200.0, 1300.0]]
FIVE = [[0.0, 0.0, 1000.0], [2000.0, 0.0, 1000.0], [2000.0, 1500.0, 1100.0],
        [4000.0, 2500.0, 1100.0], [5000.0, 0.0, 1000.0]]
R = 300.0


@pytest.fixture(scope="module")
def five():
    return WaypointReference(FIVE, V, R)


def joint_times(ref):
    return ref._pieces.s0[1:] / ref.speed_mps


def test_waypoints_start_end_and_length(five):
    assert five.turn_radii_m.tolist() == [R, R, R]
    assert five.length_m == pytest.approx(path_length_oracle(FIVE, R), abs=1e-9)
    t_end = five.length_m / V
    pos, vel, _ = five.sample([0.0, t_end, -20.0, t_end + 20.0])
    np.testing.assert_allclose(pos[0], FIVE[0], atol=1e-9)
    np.testing.assert_allclose(pos[1], FIVE[-1], atol=1e-9)
    first, last = unit(np.subtract(FIVE[1], FIVE[0])), unit(np.subtract(FIVE[-1], FIVE[-2]))
    np.testing.assert_allclose(pos[2], FIVE[0] - 20 * V * first, atol=1e-9)
    np.testing.assert_allclose(pos[3], FIVE[-1] + 20 * V * last, atol=1e-9)
    np.testing.assert_allclose(vel[[0, 2]], V * np.array([first, first]), atol=1e-9)
    np.testing.assert_allclose(vel[[1, 3]], V * np.array([last, last]), atol=1e-9)


def test_waypoints_continuity_and_speed(five):
    t_end = five.length_m / V
    dt = 1e-3
    t = np.arange(-30.0, t_end + 30.0, dt)
    pos, vel, acc = five.sample(t)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), V, rtol=1e-12)
    # steps bounded by what a continuous motion can do in dt
    assert np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1)) <= V * dt * (1 + 1e-9)
    assert np.max(np.linalg.norm(np.diff(vel, axis=0), axis=1)) <= V * V / R * dt * (1 + 1e-6)
    # acceleration: centripetal V^2/R on arcs, zero on straights, orthogonal to velocity
    amag = np.linalg.norm(acc, axis=1)
    on_arc = amag > 0
    np.testing.assert_allclose(amag[on_arc], V * V / R, rtol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", acc, vel), 0.0, atol=1e-9)
    # exact left and right limits at every piece joint
    tj = joint_times(five)
    eps = 1e-9
    pl, vl, _ = five.sample(tj - eps)
    pr, vr, _ = five.sample(tj + eps)
    np.testing.assert_allclose(pl, pr, atol=1e-6)
    np.testing.assert_allclose(vl, vr, atol=1e-6)
    # 3 arcs, 4 straight parts
    assert len(tj) == 6
    # fraction of time on arcs matches the oracle's arc lengths
    arc_len = sum(r * d for _, r, *_, d in fillet_oracle(FIVE, R))
    assert on_arc.sum() * dt * V == pytest.approx(arc_len, abs=3 * V * dt)


def test_waypoints_derivatives_match_finite_differences(five):
    h = 1e-3
    t_end = five.length_m / V
    t = np.linspace(-10.0, t_end + 10.0, 4001)
    tj = joint_times(five)
    t = t[np.min(np.abs(t[:, None] - tj[None, :]), axis=1) > 4 * h]
    _, vel, acc = five.sample(t)
    p_plus, v_plus, _ = five.sample(t + h)
    p_minus, v_minus, _ = five.sample(t - h)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), vel, atol=1e-6)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), acc, atol=1e-6)


def test_corner_90_degrees_closed_form():
    r = 200.0
    ref = WaypointReference(CORNER90, V, r)
    corner = np.array(CORNER90[1])
    centre = corner + np.array([-r, r, 0.0])
    t_a, t_b = (1000.0 - r) / V, (1000.0 - r + r * math.pi / 2) / V
    # tangent to both segments at the tangent points
    pos, vel, acc = ref.sample([t_a, t_b])
    np.testing.assert_allclose(pos, corner + np.array([[-r, 0.0, 0.0], [0.0, r, 0.0]]), atol=1e-9)
    np.testing.assert_allclose(vel, [[V, 0, 0], [0, V, 0]], atol=1e-9)
    # on the arc: distance to the centre is R, acceleration V^2/R towards the centre
    t = np.linspace(t_a, t_b, 101)[1:-1]
    pos, vel, acc = ref.sample(t)
    np.testing.assert_allclose(np.linalg.norm(pos - centre, axis=1), r, atol=1e-9)
    np.testing.assert_allclose(acc, V * V / r * (centre - pos) / r, atol=1e-9)
    np.testing.assert_allclose(pos[:, 2], 1000.0, atol=1e-12)
    # heading sweeps from 0 to 90 deg at the rate V/R
    np.testing.assert_allclose(ref.heading_rad(t), (t - t_a) * V / r, atol=1e-9)
    # the midpoint of the arc lies on the corner bisector at R (sqrt(2) - 1) from the corner:
    # |corner - centre| = R / cos(45 deg) = sqrt(2) R and the midpoint is R from the centre.
    mid = ref.sample(0.5 * (t_a + t_b))[0][0]
    assert np.linalg.norm(mid - corner) == pytest.approx(r * (math.sqrt(2) - 1), abs=1e-9)
    np.testing.assert_allclose(unit(mid - corner), unit([-1.0, 1.0, 0.0]), atol=1e-9)
    assert ref.cross_track_m(corner)[0] == pytest.approx(r * (math.sqrt(2) - 1), abs=1e-9)
    assert ref.length_m == pytest.approx(2 * (1000 - r) + r * math.pi / 2, abs=1e-9)


def test_corner_with_3d_climb():
    ref = WaypointReference(CLIMB, V, R)
    ((tan_len, r, centre, a, b, u_in, u_out, delta),) = fillet_oracle(CLIMB, R)
    assert ref.turn_radii_m[0] == R
    t_a = (1500.0 - tan_len) / V
    t_b = t_a + r * delta / V
    pos, vel, _ = ref.sample([t_a, t_b])
    np.testing.assert_allclose(pos, [a, b], atol=1e-9)
    np.testing.assert_allclose(vel, [V * u_in, V * u_out], atol=1e-9)
    t = np.linspace(t_a, t_b, 201)[1:-1]
    pos, vel, acc = ref.sample(t)
    plane_normal = unit(np.cross(u_in, u_out))
    np.testing.assert_allclose((pos - CLIMB[1]) @ plane_normal, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pos - centre, axis=1), r, atol=1e-9)
    np.testing.assert_allclose(acc, V * V / r * (centre - pos) / r, atol=1e-9)
    # climbs from level to the last segment's flight-path angle, monotonically
    gamma = ref.flight_path_rad(np.concatenate([[t_a], t, [t_b]]))
    assert gamma[0] == pytest.approx(0.0, abs=1e-12)
    assert gamma[-1] == pytest.approx(math.asin(u_out[2]), abs=1e-12)
    assert np.all(np.diff(gamma) > 0)
    np.testing.assert_allclose(ref.cross_track_m(pos), 0.0, atol=1e-9)
    np.testing.assert_allclose(ref.along_track_m(pos), V * t, atol=1e-6)


def test_collinear_middle_waypoint_is_a_straight_line():
    pts = [[0.0, 0.0, 1000.0], [500.0, 300.0, 1020.0], [1500.0, 900.0, 1060.0]]
    ref = WaypointReference(pts, V, R)
    d = unit(np.subtract(pts[2], pts[0]))
    line = LineReference(pts[0], math.atan2(d[1], d[0]), V, math.asin(d[2]))
    assert ref.turn_radii_m.tolist() == [math.inf]
    assert ref.length_m == pytest.approx(np.linalg.norm(np.subtract(pts[2], pts[0])), abs=1e-9)
    t = np.linspace(-20.0, 80.0, 301)
    for got, want in zip(ref.sample(t), line.sample(t), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-8)
    rng = np.random.default_rng(RNG_SEED)
    points = rng.uniform([-500, -500, 800], [2000, 1500, 1300], size=(100, 3))
    np.testing.assert_allclose(ref.cross_track_m(points), line.cross_track_m(points), atol=1e-8)
    np.testing.assert_allclose(ref.along_track_m(points), line.along_track_m(points), atol=1e-8)


def test_fillet_shrinks_between_close_corners():
    # a 200 m middle segment between two 90 deg corners: each fillet may use 100 m of it, so
    # a requested 300 m radius shrinks to 100 m and the two arcs form one half circle
    pts = [[0.0, 0.0, 500.0], [1000.0, 0.0, 500.0], [1000.0, 200.0, 500.0], [0.0, 200.0, 500.0]]
    ref = WaypointReference(pts, V, 300.0)
    np.testing.assert_allclose(ref.turn_radii_m, [100.0, 100.0], atol=1e-9)
    assert ref.length_m == pytest.approx(900 + 100 * math.pi + 900, abs=1e-9)
    t = np.linspace(900 / V, (900 + 100 * math.pi) / V, 200)
    pos, vel, acc = ref.sample(t)
    centre = np.array([900.0, 100.0, 500.0])
    np.testing.assert_allclose(np.linalg.norm(pos - centre, axis=1), 100.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), V * V / 100.0, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), V, rtol=1e-12)
    # the middle of the middle segment is on the path (the arcs meet there)
    assert ref.cross_track_m([1000.0, 100.0, 500.0])[0] == pytest.approx(0.0, abs=1e-9)
    # a radius that fits is kept
    assert WaypointReference(pts, V, 99.0).turn_radii_m.tolist() == [99.0, 99.0]


def test_fillet_shrinks_on_short_end_segment():
    # the first segment is 100 m long and may be used whole: R = 100 m, no first straight part
    pts = [[0.0, 0.0, 500.0], [100.0, 0.0, 500.0], [100.0, 1000.0, 500.0]]
    ref = WaypointReference(pts, V, 300.0)
    np.testing.assert_allclose(ref.turn_radii_m, [100.0], atol=1e-9)
    pos, vel, acc = ref.sample([0.0, 25 * math.pi / V, -10.0])  # start, arc middle
    np.testing.assert_allclose(pos[0], pts[0], atol=1e-9)
    np.testing.assert_allclose(vel[0], [V, 0, 0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(acc[0]), V * V / 100, rtol=1e-9)
    np.testing.assert_allclose(pos[1], [100 * math.sin(math.pi / 4),
                                        100 - 100 * math.cos(math.pi / 4), 500.0], atol=1e-9)
    # before t = 0 it extends straight back along the first segment
    np.testing.assert_allclose(pos[2], [-10 * V, 0.0, 500.0], atol=1e-9)
    np.testing.assert_allclose(acc[2], 0.0, atol=1e-12)
    assert ref.along_track_m([-70.0, 3.0, 500.0])[0] == pytest.approx(-70.0, abs=1e-9)
    assert ref.cross_track_m([-70.0, 3.0, 500.0])[0] == pytest.approx(3.0, abs=1e-9)


def test_points_on_path_have_zero_cross_track_and_along_track_speed_t(five):
    t = np.linspace(-100.0, five.length_m / V + 100.0, 3001)
    pos, _, _ = five.sample(t)
    np.testing.assert_allclose(five.cross_track_m(pos), 0.0, atol=1e-8)
    np.testing.assert_allclose(five.along_track_m(pos), V * t, atol=1e-6)
    # lag of a path point at a later time: how long ago the reference passed it
    np.testing.assert_allclose(five.along_track_lag_m(pos, t + 7.0), 7.0 * V, atol=1e-6)


def test_known_offset_from_straight_parts(five):
    # mid first segment, offset sideways (y) and vertically (z); the nearest path point is the
    # foot of the perpendicular, at arc length 1000 m
    base = np.array([1000.0, 0.0, 1000.0])
    offsets = np.array([[0.0, 40.0, 0.0], [0.0, -25.0, 0.0], [0.0, 0.0, 60.0],
                        [0.0, 30.0, -40.0]])
    np.testing.assert_allclose(five.cross_track_m(base + offsets),
                               np.linalg.norm(offsets, axis=1), atol=1e-9)
    np.testing.assert_allclose(five.along_track_m(base + offsets), 1000.0, atol=1e-9)
    # the straight extension beyond the last waypoint
    last = unit(np.subtract(FIVE[-1], FIVE[-2]))
    side = unit(np.cross(last, [0.0, 0.0, 1.0]))
    p = np.asarray(FIVE[-1]) + 500.0 * last + 75.0 * side
    assert five.cross_track_m(p)[0] == pytest.approx(75.0, abs=1e-9)
    assert five.along_track_m(p)[0] == pytest.approx(five.length_m + 500.0, abs=1e-9)


def dense_polyline_distance(points, polyline):
    """Distance from each point to a polyline (brute force, chunked)."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    out = np.empty(len(points))
    for start in range(0, len(points), 20):
        p = points[start:start + 20]
        ap = p[:, None, :] - a[None, :, :]
        w = np.clip(np.einsum("nkj,kj->nk", ap, ab) / ab2, 0.0, 1.0)
        diff = ap - w[:, :, None] * ab[None, :, :]
        out[start:start + 20] = np.sqrt(np.einsum("nkj,nkj->nk", diff, diff).min(axis=1))
    return out


@pytest.mark.parametrize("pts", [FIVE, CLIMB, CORNER90])
def test_cross_track_against_brute_force_oracle(pts):
    ref = WaypointReference(pts, V, R)
    # 1 m spacing: chords deviate from the arcs by at most 1 / (8 R) < 1e-3 m; the path is
    # extended 6 km beyond both ends, farther than any test point
    s = np.arange(-6000.0, ref.length_m + 6000.0, 1.0)
    polyline = ref.sample(s / V)[0]
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = np.min(pts, axis=0) - 600.0, np.max(pts, axis=0) + 600.0
    points = rng.uniform(lo, hi, size=(300, 3))
    cross = ref.cross_track_m(points)
    oracle = dense_polyline_distance(points, polyline)
    np.testing.assert_allclose(cross, oracle, atol=1e-3)
    # the along-track position names a path point at exactly that distance
    foot = ref.sample(ref.along_track_m(points) / V)[0]
    np.testing.assert_allclose(np.linalg.norm(points - foot, axis=1), cross, atol=1e-8)


def test_cross_track_of_points_near_arc_centres_and_axes(five):
    # the arc centre is equidistant from the whole arc; points on the arc axis too
    for _, r, centre, _, _, u_in, u_out, _ in fillet_oracle(FIVE, R):
        normal = unit(np.cross(u_in, u_out))
        pts = np.array([centre, centre + 50.0 * normal, centre - 120.0 * normal])
        oracle = np.hypot(r, [0.0, 50.0, 120.0])
        got = five.cross_track_m(pts)
        assert np.all(got <= oracle + 1e-9)
        np.testing.assert_allclose(got, np.minimum(got, oracle), atol=1e-9)
    # a point equidistant from two parts gets the smaller arc length (documented tie rule)
    ref = WaypointReference([[0, 0, 0], [1000, 0, 0], [1000, 200, 0], [0, 200, 0]], V, 100.0)
    assert ref.along_track_m([500.0, 100.0, 0.0])[0] == pytest.approx(500.0, abs=1e-9)


def test_heading_and_flight_path_on_segments(five):
    seg = np.diff(np.asarray(FIVE), axis=0)
    # a time in the middle of each segment's straight part (fillets are shorter than that here)
    s_mid = []
    s = 0.0
    fil = fillet_oracle(FIVE, R)
    tans = [0.0] + [f[0] for f in fil] + [0.0]
    arcs = [0.0] + [f[1] * f[7] for f in fil]
    for j, d in enumerate(seg):
        s += arcs[j]
        straight = np.linalg.norm(d) - tans[j] - tans[j + 1]
        s_mid.append(s + straight / 2)
        s += straight
    t = np.array(s_mid) / V
    np.testing.assert_allclose(five.heading_rad(t), np.arctan2(seg[:, 1], seg[:, 0]), atol=1e-12)
    np.testing.assert_allclose(five.flight_path_rad(t),
                               np.arcsin(seg[:, 2] / np.linalg.norm(seg, axis=1)), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# immutability, equality, pickling


def test_frozen_and_read_only(five):
    src = np.array(FIVE)
    ref = WaypointReference(src, V, R)
    src[0, 0] = 1e6                                  # the reference keeps its own copy
    assert ref.points_m[0, 0] == 0.0
    assert not ref.points_m.flags.writeable and not ref.turn_radii_m.flags.writeable
    with pytest.raises(ValueError):
        ref.points_m[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        ref.speed_mps = 10.0                         # type: ignore[misc]
    line = LineReference((0, 0, 0), 0.0, V)
    with pytest.raises(dataclasses.FrozenInstanceError):
        line.speed_mps = 10.0                        # type: ignore[misc]
    assert not line.direction.flags.writeable
    assert isinstance(line, Reference) and isinstance(ref, Reference)


def test_equality_hash_and_pickle(five):
    same = WaypointReference([list(p) for p in FIVE], V, R)
    assert same == five and hash(same) == hash(five)
    assert WaypointReference(FIVE, V, R + 1) != five
    line = LineReference((0, 10, 1000), 0.5, V, 0.1)
    assert line == LineReference([0.0, 10.0, 1000.0], 0.5, 30, 0.1)
    assert hash(line) == hash(LineReference([0.0, 10.0, 1000.0], 0.5, 30, 0.1))
    assert line != LineReference((0, 10, 1000), 0.5, V)
    for ref in (five, line):
        back = pickle.loads(pickle.dumps(ref))
        assert back == ref
        t = np.linspace(0, 100, 11)
        np.testing.assert_array_equal(back.sample(t)[0], ref.sample(t)[0])
    assert repr(line) == ("LineReference(start_m=(0.0, 10.0, 1000.0), heading_rad=0.5, "
                          "speed_mps=30.0, flight_path_rad=0.1)")


# ---------------------------------------------------------------------------------------------
# validation

GOOD_LINE = {"start_m": (0.0, 0.0, 1000.0), "heading_rad": 0.0, "speed_mps": V,
             "flight_path_rad": 0.0}


@pytest.mark.parametrize(("key", "value"), [
    ("start_m", (0.0, 0.0)),
    ("start_m", (0.0, 0.0, float("nan"))),
    ("start_m", (0.0, float("inf"), 1.0)),
    ("start_m", "origin"),
    ("start_m", [[0.0, 0.0, 0.0]]),
    ("heading_rad", float("nan")),
    ("heading_rad", "north"),
    ("speed_mps", 0.0),
    ("speed_mps", -5.0),
    ("speed_mps", float("inf")),
    ("speed_mps", True),
    ("speed_mps", None),
    ("flight_path_rad", math.pi / 2),
    ("flight_path_rad", -2.0),
    ("flight_path_rad", float("nan")),
])
def test_line_rejects_bad_input(key, value):
    with pytest.raises(ValueError, match=f"^{key}"):
        LineReference(**{**GOOD_LINE, key: value})


GOOD_WP = {"points_m": FIVE, "speed_mps": V, "turn_radius_m": R}


@pytest.mark.parametrize(("key", "value", "words"), [
    ("points_m", [[0.0, 0.0, 0.0]], "M >= 2"),
    ("points_m", [0.0, 0.0, 0.0], "M >= 2"),
    ("points_m", [[0.0, 0.0], [1.0, 1.0]], r"\(M, 3\)"),
    ("points_m", [[0.0, 0.0, 0.0], [1.0, float("nan"), 0.0]], "finite"),
    ("points_m", [[0.0, 0.0, 0.0], [1.0, float("inf"), 0.0]], "finite"),
    ("points_m", "a-b-c", "non-numeric"),
    ("points_m", [[0, 0, 0], [100, 0, 0], [100, 0, 0], [100, 100, 0]], "1 and 2 coincide"),
    ("points_m", [[0, 0, 0], [0, 0, 100]], "segment 0 -> 1"),
    ("points_m", [[0, 0, 0], [100, 0, 0], [110, 0, 200]],
     "segment 1 -> 2 climbs or descends at 87.1 deg"),
    ("points_m", [[0, 0, 0], [100, 0, 0], [0, 0, 0]], "reverses direction at waypoint 1"),
    # climbing 50 deg east then 50 deg west: the fillet would pass through the vertical
    ("points_m", [[0, 0, 0], [1000, 0, 1191.75], [0, 0, 2383.5]], "fillet at waypoint 1"),
    ("speed_mps", 0.0, "positive"),
    ("speed_mps", -1.0, "positive"),
    ("speed_mps", float("nan"), "positive"),
    ("turn_radius_m", 0.0, "positive"),
    ("turn_radius_m", -100.0, "positive"),
    ("turn_radius_m", float("inf"), "positive"),
    ("turn_radius_m", "300", "positive"),
])
def test_waypoints_reject_bad_input(key, value, words):
    with pytest.raises(ValueError, match=f"^{key}: .*{words}"):
        WaypointReference(**{**GOOD_WP, key: value})


def test_steep_but_allowed_segments():
    # exactly 60 deg is allowed, a fillet between allowed slopes that stays within 60 deg too
    ref = WaypointReference([[0, 0, 0], [100, 0, 100 * math.sqrt(3)], [300, 0, 200]], V, 50.0)
    gamma = ref.flight_path_rad(np.linspace(0, ref.length_m / V, 500))
    assert np.max(np.abs(gamma)) <= math.radians(60) + 1e-9


# ---------------------------------------------------------------------------------------------
# a reference paced to the airspeed a wind leaves (docs/schedule.md)

def _airspeed_oracle(direction, wind, speed, cap):
    """The paced ground speed by bisection on |s d - w| <= cap over s in [0, speed] (the
    airspeed is convex in s): an oracle independent of the closed form."""
    d, w = np.asarray(direction, float), np.asarray(wind, float)
    air = lambda s: float(np.linalg.norm(s * d - w))  # noqa: E731
    if air(speed) <= cap:
        return speed
    s_min = min(max(float(d @ w), 0.0), speed)      # the least airspeed along d
    if air(s_min) > cap:
        return s_min
    lo, hi = s_min, speed                            # air(lo) <= cap < air(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if air(mid) <= cap else (lo, mid)
    return lo


def test_paced_ground_speed_matches_a_bisection_oracle():
    from splinecas.reference import paced_ground_speed_mps

    rng = np.random.default_rng(RNG_SEED)
    for _ in range(300):
        d = unit(rng.normal(size=3) * [1, 1, 0.3])
        w = rng.normal(size=3) * [8, 8, 1] * rng.uniform(0, 2)
        speed, cap = rng.uniform(15, 40), rng.uniform(20, 35)
        got = paced_ground_speed_mps(d, w, speed, cap)[0]
        assert got == pytest.approx(_airspeed_oracle(d, w, speed, cap), abs=1e-7)
    # no pacing: the speed itself, whatever the wind
    assert paced_ground_speed_mps([1, 0, 0], [-50, 0, 0], 30, math.inf)[0] == 30


@pytest.mark.parametrize("wind", [(-7.0, -4.0, 0.0), (5.0, 5.0, 0.0), (0.0, -8.0, 0.5),
                                  (-12.0, 0.0, 0.0)])
@pytest.mark.parametrize(("heading", "gamma"), [(0.3, 0.0), (-2.2, 0.05)])
def test_paced_line_is_closed_form(wind, heading, gamma):
    """On a line in a steady wind the paced reference is the delayed line until ``t0`` and
    then the line flown at the one paced ground speed: position, velocity, acceleration and
    the delay reached, in closed form; in that wind it asks exactly the cap where the line
    asks more, and the line's own airspeed where it asks less."""
    from splinecas.reference import PacedReference

    base = LineReference((10.0, -20.0, 1000.0), heading, V, gamma)
    w, cap, t0, delay = np.array(wind), 31.5, 12.0, 3.5
    ref = PacedReference(base, w, cap, t0_s=t0, delay_s=delay)
    d = base.direction
    s = _airspeed_oracle(d, w, V, cap)
    t = np.linspace(-30.0, 400.0, 87)
    pos, vel, acc = ref.sample(t)
    arc = np.where(t < t0, V * (t - delay), V * (t0 - delay) + s * (t - t0))
    np.testing.assert_allclose(pos, np.asarray(base.start_m) + arc[:, None] * d, atol=1e-8)
    np.testing.assert_allclose(vel, np.where(t[:, None] < t0, V, s) * d, atol=1e-9)
    np.testing.assert_array_equal(acc, 0.0)
    air = np.linalg.norm(vel - w, axis=1)
    after = t >= t0
    np.testing.assert_allclose(air[after], min(cap, float(np.linalg.norm(V * d - w))),
                               atol=1e-8)
    assert ref.paces == (float(np.linalg.norm(V * d - w)) > cap)
    assert ref.delay_at(t0) == pytest.approx(delay, abs=1e-12)
    assert ref.delay_at(t0 + 100.0) == pytest.approx(delay + 100.0 * (1 - s / V), abs=1e-9)
    # the path is the base's
    pts = pos + np.array([3.0, -4.0, 5.0])
    np.testing.assert_array_equal(ref.cross_track_m(pts), base.cross_track_m(pts))
    np.testing.assert_array_equal(ref.along_track_m(pts), base.along_track_m(pts))


def _route():
    pts = np.array([[0, 0, 1000], [3000, 0, 1000], [3000, 3000, 1100], [0, 3000, 1100],
                    [-500, 0, 1000]], dtype=float)
    return WaypointReference(pts, V, 250.0)


@pytest.mark.parametrize("wind", [(3.0, 8.0, 0.0), (-6.0, 2.0, 0.0), (0.0, 0.0, 0.0)])
def test_paced_waypoints_never_ask_more_than_the_cap_and_stay_on_the_path(wind):
    """Through the corners of a waypoint route, in any wind: the airspeed along the paced
    reference, ``|v - w|``, is the route's where that is at most the cap and the cap where
    the route asks more (a closed-form oracle per point); the position stays on the path;
    velocity and acceleration are the derivatives of the position (finite differences, away
    from the fillets' ends, where the path's curvature jumps)."""
    from splinecas.reference import PacedReference

    base, w, cap = _route(), np.array(wind), 31.0
    ref = PacedReference(base, w, cap, t0_s=5.0, delay_s=1.0, span_s=600.0)
    t = np.arange(5.0, 500.0, 0.01)
    pos, vel, acc = ref.sample(t)
    tau = ref.base_time_s(t)
    _, base_vel, _ = base.sample(tau)
    d = base_vel / V
    need = np.linalg.norm(V * d - w, axis=1)
    air = np.linalg.norm(vel - w, axis=1)
    np.testing.assert_allclose(air, np.minimum(need, cap), atol=1e-8)
    assert np.all(np.einsum("ij,ij->i", vel, d) >= 0.0)
    np.testing.assert_allclose(base.cross_track_m(pos), 0.0, atol=1e-6)
    # never faster than the base; the delay only grows
    assert np.all(np.linalg.norm(vel, axis=1) <= V + 1e-9)
    assert np.all(np.diff(t - tau) >= -1e-9)
    fd_vel = np.gradient(pos, t, axis=0)
    fd_acc = np.gradient(vel, t, axis=0)
    smooth = np.ones(t.size, bool)
    smooth[[0, -1]] = False
    jumps = np.linalg.norm(np.diff(acc, axis=0), axis=1) > 0.05    # the fillets' ends
    for i in np.flatnonzero(jumps):
        smooth[max(i - 3, 0):i + 4] = False
    # the pace itself has kinks (where the route's need crosses the cap) that the
    # interpolation of the time rounds over one integration step: a few cm/s there
    err_v = np.linalg.norm(fd_vel - vel, axis=1)[smooth]
    err_a = np.linalg.norm(fd_acc - acc, axis=1)[smooth]
    assert err_v.max() < 0.06 and np.percentile(err_v, 99) < 1e-3, err_v.max()
    assert np.percentile(err_a, 99) < 1e-3, np.percentile(err_a, 99)
    if not np.any(w):
        assert not ref.paces          # calm air at the route's speed: nothing to pace


def test_paced_reference_checks_its_arguments():
    from splinecas.reference import PacedReference

    base = LineReference((0.0, 0.0, 1000.0), 0.0, V)
    with pytest.raises(ValueError, match="base"):
        PacedReference("line", np.zeros(3), 30.0)
    for kwargs, name in [({"wind_mps": [1.0, 2.0]}, "wind_mps"),
                         ({"wind_mps": [np.nan, 0, 0]}, "wind_mps"),
                         ({"airspeed_mps": 0.0}, "airspeed_mps"),
                         ({"delay_s": -1.0}, "delay_s"), ({"t0_s": math.inf}, "t0_s"),
                         ({"span_s": 0.0}, "span_s"), ({"step_s": -0.1}, "step_s")]:
        args = {"wind_mps": np.zeros(3), "airspeed_mps": 30.0, **kwargs}
        with pytest.raises(ValueError, match=name):
            PacedReference(base, **args)


def test_a_line_reference_leaves_the_callers_start_writable():
    start = np.array([0.0, 0.0, 1000.0])
    line = LineReference(start, 0.0, 30.0)
    start[0] = 5.0  # (no error: the reference keeps its own copy)
    assert line.sample([0.0])[0][0, 0] == 0.0
