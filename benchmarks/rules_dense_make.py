"""Write the dense-airspace scenario (``benchmarks/dense-airspace.yaml``).

Usage::

    .venv/bin/python benchmarks/rules_dense_make.py [--seed 2026] [--n 20]
        [--out benchmarks/dense-airspace.yaml]

``--n`` equipped Aerosondes (the ownship and ``n - 1`` traffic aircraft) at 1000 m and
30 m/s, 150 m zones, the rules of the air on, exact knowledge, schedules that slip
(``planner.schedule_slip_m: 30``, docs/schedule.md), 20 minutes. Each flies its own
square circuit (side 1.5-3 km, random orientation and direction, its centre anywhere that
keeps the square inside the 6 km x 6 km box), starting mid-leg, and the circuits cross each
other at every angle.

Fairness, what a route designer would not allow and the generator rejects (a circuit is
drawn again):

- **coincident legs**: a leg within 20 deg of parallel (either direction) to a leg of another
  circuit and within 300 m of it (two zone radii) over more than 500 m of its length. Two
  such routes are one route flown both ways or in trail: a give-way aircraft would have to
  leave its route for the whole shared length, and an overtaking pair would never be clear.
  (The first version had squares of 1.8-4 km sides all centred on the box's centre,
  concentric: 180 such leg pairs, between 45 of the 190 pairs of aircraft.)
- **starts**: every pair at least 600 m apart at t = 0, and no loss of separation within the
  first 60 s if both flew their references (no conflict already decided at the start).

Crossings at 20 deg or more stay, however often they happen: that is the dense part.
"""

from __future__ import annotations

import argparse
import math
from itertools import combinations

import numpy as np
import yaml

BOX_M = 6000.0
ALTITUDE_M = 1000.0
SPEED_MPS = 30.0
RADIUS_M = 150.0
DURATION_S = 1200.0


def square(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Corners (4, 2) of a random square circuit inside the box, in flying order, and the
    fraction of the first leg at which the aircraft starts."""
    side = rng.uniform(1500.0, 3000.0)
    half_diag = side / math.sqrt(2.0)
    c = rng.uniform(half_diag, BOX_M - half_diag, size=2)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    direction = rng.choice([-1.0, 1.0])
    angles = phase + direction * np.arange(4) * math.pi / 2.0
    corners = c + half_diag * np.column_stack([np.cos(angles), np.sin(angles)])
    return corners, float(rng.uniform(0.2, 0.8))


def legs(corners: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(corners[i], corners[(i + 1) % 4]) for i in range(4)]


def shared_length_m(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray],
                    within_m: float, max_angle_deg: float) -> float:
    """Length of leg ``a`` lying within ``within_m`` of leg ``b`` when the two are within
    ``max_angle_deg`` of parallel (either direction), m; 0 otherwise."""
    da, db = a[1] - a[0], b[1] - b[0]
    cos = abs(float(da @ db)) / (np.linalg.norm(da) * np.linalg.norm(db))
    if cos < math.cos(math.radians(max_angle_deg)):
        return 0.0
    q = a[0] + np.linspace(0.0, 1.0, 201)[:, None] * da
    u = np.clip(((q - b[0]) @ db) / float(db @ db), 0.0, 1.0)
    near = np.linalg.norm(q - (b[0] + u[:, None] * db), axis=1) < within_m
    return float(np.mean(near) * np.linalg.norm(da))


def route(corners: np.ndarray, start_frac: float) -> tuple[np.ndarray, list[list[float]]]:
    """The start point and the waypoints (enough laps for the duration)."""
    start = corners[0] + start_frac * (corners[1] - corners[0])
    perimeter = 4.0 * float(np.linalg.norm(corners[1] - corners[0]))
    laps = math.ceil(SPEED_MPS * DURATION_S / perimeter) + 1
    pts = [start] + [corners[(i + 1) % 4] for i in range(4 * laps)]
    return start, [[round(float(p[0]), 1), round(float(p[1]), 1), ALTITUDE_M] for p in pts]


def reference_positions(points: list[list[float]], t_s: np.ndarray) -> np.ndarray:
    """Positions along a waypoint polyline at constant speed (corners not filleted), m."""
    p = np.array(points)[:, :2]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.minimum(SPEED_MPS * t_s, seg.sum())
    cum = np.r_[0.0, np.cumsum(seg)]
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    w = (s - cum[i]) / seg[i]
    return p[i] + w[:, None] * (p[i + 1] - p[i])


def make(seed: int, n: int) -> dict:
    rng = np.random.default_rng(seed)
    accepted: list[tuple[np.ndarray, np.ndarray, list[list[float]]]] = []
    t_start = np.arange(0.0, 60.01, 0.5)
    tries = 0
    while len(accepted) < n:
        tries += 1
        if tries > 20000:
            raise RuntimeError("could not place the circuits; lower --n")
        corners, frac = square(rng)
        start, points = route(corners, frac)
        if any(shared_length_m(a, b, 300.0, 20.0) > 500.0 or
               shared_length_m(b, a, 300.0, 20.0) > 500.0
               for other, _, _ in accepted for a in legs(corners) for b in legs(other)):
            continue
        if any(np.linalg.norm(start - s) < 600.0 for _, s, _ in accepted):
            continue
        mine = reference_positions(points, t_start)
        if any(np.min(np.linalg.norm(mine - reference_positions(p, t_start), axis=1))
               < RADIUS_M for _, _, p in accepted):
            continue
        accepted.append((corners, start, points))
        print(f"circuit {len(accepted)} after {tries} draws", flush=True)

    def entry(corners, start, points):
        d = corners[1] - corners[0]
        heading = round(math.degrees(math.atan2(d[1], d[0])), 3)
        pos = [round(float(start[0]), 1), round(float(start[1]), 1), ALTITUDE_M]
        return pos, heading, {"kind": "waypoints", "points_m": points, "speed_mps": SPEED_MPS}

    pos, heading, ref = entry(*accepted[0])
    data = {
        "format": 1, "name": "dense-airspace",
        "description": (f"{n} equipped Aerosondes at 1000 m on square circuits of 1.5-3 km "
                        "sides, every orientation, both directions, crossing each other in "
                        "a 6 km x 6 km box for 20 minutes (no two legs coincide); the rules "
                        "of the air on, exact knowledge, 150 m zones"),
        "duration_s": DURATION_S, "aircraft": "aerosonde",
        "ownship": {"position_m": pos, "speed_mps": SPEED_MPS, "heading_deg": heading},
        "reference": ref,
        # every aircraft's schedule slips once it is 30 m behind (docs/schedule.md): on a
        # circuit a timed reference that runs ahead after a few conflicts is chased across
        # the corners, into the other circuits
        "planner": {"schedule_slip_m": 30.0},
        "rules": {"right_of_way": True},
        "traffic": [],
    }
    for i, circuit in enumerate(accepted[1:], start=2):
        pos, heading, ref = entry(*circuit)
        data["traffic"].append({
            "id": f"uav{i}", "aircraft": "aerosonde",
            "start": {"position_m": pos, "speed_mps": SPEED_MPS, "heading_deg": heading},
            "reference": ref, "radius_m": RADIUS_M})
    return data


def crossings(data: dict) -> int:
    """Pairs of circuits whose legs cross (a count for the header)."""
    circuits = [np.array(data["reference"]["points_m"])[1:5, :2]]
    circuits += [np.array(tr["reference"]["points_m"])[1:5, :2] for tr in data["traffic"]]

    def cross(a, b):
        def orient(p, q, r):
            return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
        return (orient(a[0], a[1], b[0]) != orient(a[0], a[1], b[1])
                and orient(b[0], b[1], a[0]) != orient(b[0], b[1], a[1]))

    return sum(1 for c1, c2 in combinations(circuits, 2)
               if any(cross(a, b) for a in legs(c1) for b in legs(c2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--out", default=None,
                    help="the file to write (default: benchmarks/dense-airspace.yaml, the "
                         "shipped layout, for --seed 2026 --n 20; else "
                         "dense-airspace-seedS-nN.yaml here, so that another layout never "
                         "replaces the shipped one)")
    args = ap.parse_args()
    if args.out is None:
        args.out = ("benchmarks/dense-airspace.yaml" if (args.seed, args.n) == (2026, 20)
                    else f"dense-airspace-seed{args.seed}-n{args.n}.yaml")
    data = make(args.seed, args.n)
    pairs = args.n * (args.n - 1) // 2
    header = (
        f"# Dense airspace: {args.n} equipped aircraft (the ownship and {args.n - 1} traffic "
        "aircraft), each on\n"
        "# its own square circuit in a 6 km x 6 km box, crossing the others' circuits at "
        "every angle;\n"
        "# all at 1000 m, 30 m/s, 150 m zones, the rules of the air on. Written by\n"
        f"# benchmarks/rules_dense_make.py --seed {args.seed} --n {args.n}: sides 1.5-3 km, "
        "random orientation,\n"
        "# direction and centre; no two legs coincide (within 20 deg of parallel and 300 m "
        "over 500 m),\n"
        f"# starts 600 m apart; {crossings(data)} of {pairs} pairs of circuits cross.\n")
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(header)
        yaml.safe_dump(data, fh, sort_keys=False, default_flow_style=None, width=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
