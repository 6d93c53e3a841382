"""Prototype of how the planner gives way on the rule's side: a cost term and a seed filter.

Both work on the planner's arrays only (grid positions, predicted intruder centres), so that
the planner can call them without knowing the rules; ``docs/rules.md`` says how to wire them.

**Side-of-passing term.** For each intruder ``k`` with a required side ``s_k`` (+1, -1;
0 = none) and its predicted closest-approach time ``t_k``, let ``d_k`` be the horizontal unit
vector across the ownship's course that moves it towards side ``s_k`` in the relative frame
(:func:`side_directions`; ``rot90(x, y) = (-y, x)``). The term charges every grid point before
the closest approach for its displacement from the reference *towards the other side*::

    J_side = (w / N) sum_k sum_{n: t_n <= t_k} max(0, -(p_n - p_n^ref) . d_k - a_k)^2

(``a_k`` >= 0 an allowance, by default 0; :func:`start_allowance_m` sets it to the wrong-way
offset the plan starts with.)

It is zero on the compliant side, so it does not change a compliant plan, and it is a
quadratic wall on the other: a plan that drifts the wrong way first (the "wrong-way jog") or
passes on the wrong side costs more. Its gradient is ``-(2 w / N) max(0, .) d_k`` per point
and its Hessian (exact where the hinge is not at its corner) ``(2 w / N) d_k d_k^T`` on the
active points: it fits the planner's Gauss-Newton solve as is. With the rules off, the side of
the best seed's pass (:func:`seed_sides`) can be used to keep the plan from jogging the other
way before it.

**Seed filter.** :func:`compliant_seed_mask` keeps the seeds whose predicted pass is on every
required side: the planner then starts its local solve on the right side of the wall, where a
side term alone might leave a seed on the wrong side in a local minimum.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import real_number
from .compliance import pass_sides_between

__all__ = ["active_until", "compliant_seed_mask", "on_pass_leg", "plan_time_to_loss_s",
           "seed_sides", "side_curvature", "side_directions", "side_penalty",
           "start_allowance_m", "turn_reaches_side"]


def side_directions(own_velocity_mps: ArrayLike, intruder_velocities_mps: ArrayLike,
                    sides: ArrayLike) -> NDArray[np.float64]:
    """Unit horizontal directions ``d_k`` across the ownship's course towards each side.

    A displacement ``delta`` of the ownship moves its relative-frame lateral miss by
    ``rot90(e) . delta`` (``e`` the unit relative velocity). ``d_k`` is the unit vector
    *across the ownship's course* (``+-rot90(v_hat)``) that moves it towards side ``s_k``:
    ``d_k = s_k sign(e . v_hat) rot90(v_hat)``, since ``rot90(e) . rot90(v_hat) = e . v_hat``.
    Across the course rather than across ``e``: along ``e`` a converging plan could move the
    wrong way sideways while lagging behind its reference and not be charged (measured: a
    6.9 m wrong-way jog left in the crossing scenario).

    Parameters
    ----------
    own_velocity_mps : array_like, shape (3,)
        The ownship's reference (course) velocity, m/s.
    intruder_velocities_mps : array_like, shape (K, 3)
        Predicted intruder velocities, m/s.
    sides : array_like of int, shape (K,)
        Required sides in the relative frame (+1 left, -1 right, 0 none).

    Returns
    -------
    ndarray, shape (K, 3)
        Zero rows where the side is 0, or where the relative velocity is across the course
        (``e . v_hat = 0``: no sideways move changes the side).
    """
    v = np.asarray(own_velocity_mps, dtype=float)
    vi = np.asarray(intruder_velocities_mps, dtype=float).reshape(-1, 3)
    s = np.asarray(sides, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.hypot(v[0], v[1]) <= 1e-9:
        raise ValueError("own_velocity_mps: expected 3 finite numbers with a horizontal part")
    if not np.all(np.isfinite(vi)):
        raise ValueError("intruder_velocities_mps: expected finite velocities of shape (K, 3)")
    if s.shape != (vi.shape[0],) or not np.all(np.isin(s, (-1.0, 0.0, 1.0))):
        raise ValueError(f"sides: expected {vi.shape[0]} values in {{-1, 0, 1}}")
    vh = v[:2] / np.hypot(v[0], v[1])
    along = (v[None, :2] - vi[:, :2]) @ vh  # |v_rel| (e . v_hat)
    sign = np.where(np.abs(along) > 1e-9, np.sign(along), 0.0) * s
    out = np.zeros((vi.shape[0], 3))
    out[:, 0] = -vh[1] * sign
    out[:, 1] = vh[0] * sign
    return out


def active_until(t_s: ArrayLike, t_cpa_s: ArrayLike) -> NDArray[np.bool_]:
    """Mask (K, N) of the grid times ``t_s`` (N,) at or before each closest approach (K,), s."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    tc = np.asarray(t_cpa_s, dtype=float).reshape(-1)
    return t[None, :] <= tc[:, None] + 1e-9


def _wrong_way(position_m, reference_m, directions, active, allowance_m):
    e = np.asarray(position_m, dtype=float) - np.asarray(reference_m, dtype=float)
    u = -np.einsum("nj,kj->kn", e, directions)
    if allowance_m is not None:
        a = np.asarray(allowance_m, dtype=float).reshape(-1)
        if a.shape != (directions.shape[0],) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"allowance_m: expected {directions.shape[0]} non-negative "
                             f"finite numbers")
        u = u - a[:, None]
    return np.where(active, np.maximum(u, 0.0), 0.0)


def start_allowance_m(position0_m: ArrayLike, reference0_m: ArrayLike,
                      directions: ArrayLike) -> NDArray[np.float64]:
    """The wrong-way offset the plan already starts with, per intruder (K,), m.

    Passed as ``allowance_m``, it makes the term charge only *further* moves the wrong way: an
    aircraft that a previous avoidance left on the other side is not asked for an impossible
    jump at the start of its plan (its first point is fixed by the state).
    """
    e = np.asarray(position0_m, dtype=float) - np.asarray(reference0_m, dtype=float)
    return np.maximum(-(np.asarray(directions, dtype=float).reshape(-1, 3) @ e), 0.0)


def side_penalty(position_m: ArrayLike, reference_m: ArrayLike, directions: ArrayLike,
                 active: ArrayLike, weight: float,
                 allowance_m: ArrayLike | None = None) -> tuple[float, NDArray[np.float64]]:
    """The side-of-passing term and its gradient w.r.t. the positions (module notes).

    Parameters
    ----------
    position_m : array_like, shape (N, 3)
        The plan's positions on grid points 1..N, m.
    reference_m : array_like, shape (N, 3)
        The reference positions there, m.
    directions : array_like, shape (K, 3)
        :func:`side_directions`.
    active : array_like of bool, shape (K, N)
        :func:`active_until`.
    weight : float
        ``w``, per m^2 (like the cost's ``position_weight``).
    allowance_m : array_like, shape (K,), optional
        Wrong-way displacement charged from this value on instead of from 0, m
        (:func:`start_allowance_m`).

    Returns
    -------
    value : float
    gradient : ndarray, shape (N, 3)
        d value / d position, per m.
    """
    w = real_number("weight", weight, non_negative=True)
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    p = np.asarray(position_m, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"position_m: expected shape (N, 3), got {p.shape}")
    act = np.asarray(active, dtype=bool)
    if act.shape != (d.shape[0], p.shape[0]):
        raise ValueError(f"active: expected shape ({d.shape[0]}, {p.shape[0]}), got {act.shape}")
    h = _wrong_way(p, reference_m, d, act, allowance_m)
    scale = w / p.shape[0]
    value = scale * float(np.einsum("kn,kn->", h, h))
    grad = -2.0 * scale * np.einsum("kn,kj->nj", h, d)
    return value, grad


def side_curvature(position_m: ArrayLike, reference_m: ArrayLike, directions: ArrayLike,
                   active: ArrayLike, weight: float,
                   allowance_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """Hessian of :func:`side_penalty` w.r.t. each position, (N, 3, 3), per m^2·m^-2.

    ``(2 w / N) sum_k [wrong-way > 0] d_k d_k^T``: exact away from the hinge's corner,
    positive semi-definite (the Gauss-Newton term the planner's solver adds).
    """
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    p = np.asarray(position_m, dtype=float)
    on = (_wrong_way(p, reference_m, d, np.asarray(active, dtype=bool), allowance_m) > 0
          ).astype(float)
    return (2.0 * weight / p.shape[0]) * np.einsum("kn,ka,kb->nab", on, d, d)


def seed_sides(t_s: ArrayLike, seed_positions_m: ArrayLike,
               intruder_centers_m: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64],
                                                       NDArray[np.float64]]:
    """Side each seed passes each intruder on, its closest-approach time and distance.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Grid times, s.
    seed_positions_m : array_like, shape (B, N, 3)
        The seeds' positions on the grid, m.
    intruder_centers_m : array_like, shape (K, N, 3)
        Predicted intruder centres on the grid, m.

    Returns
    -------
    sides : ndarray of int, shape (B, K)
        +1 left, -1 right, 0 (a pass through the centre line).
    t_cpa_s : ndarray, shape (B, K)
        Time of each closest approach, s.
    distance_m : ndarray, shape (B, K)
        Distance there, m.
    """
    t = np.asarray(t_s, dtype=float)
    seeds = np.asarray(seed_positions_m, dtype=float)
    centers = np.asarray(intruder_centers_m, dtype=float)
    if seeds.ndim != 3 or seeds.shape[1:] != (t.size, 3):
        raise ValueError(f"seed_positions_m: expected shape (B, {t.size}, 3), got {seeds.shape}")
    if centers.ndim != 3 or centers.shape[1:] != (t.size, 3):
        raise ValueError(f"intruder_centers_m: expected shape (K, {t.size}, 3), "
                         f"got {centers.shape}")
    k, dist, lateral = pass_sides_between(t, seeds, centers)
    return np.sign(np.where(np.abs(lateral) > 1e-3, lateral, 0.0)).astype(np.int64), t[k], dist


def compliant_seed_mask(t_s: ArrayLike, seed_positions_m: ArrayLike,
                        intruder_centers_m: ArrayLike, sides: ArrayLike,
                        clear_m: float | None = None) -> NDArray[np.bool_]:
    """Which seeds pass every intruder on its required side.

    Parameters
    ----------
    t_s, seed_positions_m, intruder_centers_m
        As in :func:`seed_sides`.
    sides : array_like of int, shape (K,)
        Required sides (0: any side).
    clear_m : float, optional
        A seed that passes an intruder at least this far away complies with any side for it
        (no risk of collision, no rule), m. Default: the side is always required.

    Returns
    -------
    ndarray of bool, shape (B,)
        The planner should keep all seeds when none complies (never leave it without any).
    """
    s = np.asarray(sides).reshape(-1)
    got, _, dist = seed_sides(t_s, seed_positions_m, intruder_centers_m)
    if s.shape != (got.shape[1],) or not np.all(np.isin(s, (-1, 0, 1))):
        raise ValueError(f"sides: expected {got.shape[1]} values in {{-1, 0, 1}}")
    ok = (s[None, :] == 0) | (got == s[None, :])
    if clear_m is not None:
        ok |= dist >= real_number("clear_m", clear_m, non_negative=True)
    return np.all(ok, axis=1)


def plan_time_to_loss_s(t_s: ArrayLike, plan_positions_m: ArrayLike,
                        intruder_centers_m: ArrayLike, radii_m: ArrayLike) -> NDArray[np.float64]:
    """Time from the plan's start until the plan first enters each intruder's zone, s.

    The last resort of a stand-on aircraft judged on the plan it is about to fly (planned
    without that intruder) rather than on a straight projection of its current velocity,
    which its own avoidance of other traffic keeps changing (``docs/rules.md``).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Plan times, s (the first is the plan's start).
    plan_positions_m : array_like, shape (N, 3)
        Planned positions, m.
    intruder_centers_m : array_like, shape (K, N, 3)
        Predicted intruder centres at those times, m.
    radii_m : array_like, shape (K,)
        Zone radii, m.

    Returns
    -------
    ndarray, shape (K,)
        ``inf`` where the plan stays outside the zone over its horizon.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(plan_positions_m, dtype=float)
    c = np.asarray(intruder_centers_m, dtype=float)
    r = np.asarray(radii_m, dtype=float).reshape(-1)
    if p.shape != (t.size, 3):
        raise ValueError(f"plan_positions_m: expected shape ({t.size}, 3), got {p.shape}")
    if c.ndim != 3 or c.shape[1:] != (t.size, 3) or r.shape != (c.shape[0],):
        raise ValueError(f"intruder_centers_m, radii_m: expected shapes (K, {t.size}, 3) "
                         f"and (K,)")
    rel = p[None] - c
    inside = np.einsum("knj,knj->kn", rel, rel) < (r * r)[:, None]
    first = np.argmax(inside, axis=1)
    return np.where(inside.any(axis=1), t[first] - t[0], np.inf)


_TURN_HEADINGS_RAD = np.radians(np.arange(-90.0, 91.0, 10.0))


def turn_reaches_side(relative_m: ArrayLike, own_velocity_mps: ArrayLike,
                      intruder_velocity_mps: ArrayLike, radius_m: float, side: int,
                      turn_rate_rps: float, *, heading_changes_rad: ArrayLike | None = None,
                      step_s: float = 0.5, horizon_s: float = 200.0) -> bool:
    """Whether a turn at ``turn_rate_rps`` onto a new heading, then straight flight, passes
    the intruder on ``side`` at least ``radius_m`` away (horizontal plane, constant speed,
    the intruder straight on).

    For each heading change ``delta`` (default -90 to +90 deg by 10 deg) the ownship turns at
    the rate for ``|delta| / w``, sampled every ``step_s``, and then flies straight; the
    relative motion after the turn is a straight line, whose closest approach is exact. The
    pass is the closest approach over the turn's samples and that line: its side is
    ``sign(cross_z(v_rel, r))`` there (the relative frame of :mod:`splinecas.rules.compliance`,
    the same number for both aircraft) and its distance ``|r|``. A pair still closing at
    ``horizon_s`` has not passed: that heading reaches no side (a course nearly parallel to
    the other's puts a "pass" kilometres and many minutes away, on whichever side).

    Unlike a lateral estimate (``lateral_reach_m`` counted across the relative velocity), it
    sees what a turn does along the ownship's course too: a give-way aircraft whose course is
    nearly perpendicular to the relative velocity (a crosser from the right at 30 m/s against
    26 m/s) moves the miss mostly by the along-track distance a turn gives up, which the
    lateral estimate misses (it found 270 m of reach where a 90 deg turn gives about 340 m
    behind the crosser).

    Parameters
    ----------
    relative_m : array_like, shape (3,)
        Own position minus the intruder's, m (only x, y are used).
    own_velocity_mps, intruder_velocity_mps : array_like, shape (3,)
        Velocities, m/s (only x, y are used; the own speed is kept through the turn).
    radius_m : float
        Clearance the pass needs, m (positive).
    side : int
        +1 left, -1 right (relative frame).
    turn_rate_rps : float
        Turn rate, rad/s (positive).
    heading_changes_rad : array_like, optional
        The heading changes tried, rad (positive: to the left).
    step_s : float
        Sampling of the turn, s (positive).
    horizon_s : float
        The pass must come within this time, s (positive; default 200, twice the planner's
        horizon).

    Returns
    -------
    bool
        True if some heading change passes on ``side`` with the clearance. False when the
        own horizontal speed is zero.
    """
    r0 = np.asarray(relative_m, dtype=float).reshape(-1)[:2]
    u0 = np.asarray(own_velocity_mps, dtype=float).reshape(-1)[:2]
    v = np.asarray(intruder_velocity_mps, dtype=float).reshape(-1)[:2]
    radius = real_number("radius_m", radius_m, positive=True)
    w = real_number("turn_rate_rps", turn_rate_rps, positive=True)
    step = real_number("step_s", step_s, positive=True)
    horizon = real_number("horizon_s", horizon_s, positive=True)
    if side not in (-1, 1):
        raise ValueError(f"side: expected -1 or +1, got {side!r}")
    speed = float(np.hypot(u0[0], u0[1]))
    if speed <= 1e-9:
        return False
    deltas = (_TURN_HEADINGS_RAD if heading_changes_rad is None
              else np.asarray(heading_changes_rad, dtype=float).reshape(-1))
    psi0 = float(np.arctan2(u0[1], u0[0]))
    for delta in deltas:
        tau = min(abs(float(delta)) / w, horizon)
        omega = float(np.sign(delta)) * w
        t = np.linspace(0.0, tau, max(2, int(np.ceil(tau / step)) + 1))
        psi = psi0 + omega * t
        if omega:
            p = (speed / omega) * np.stack([np.sin(psi) - np.sin(psi0),
                                            np.cos(psi0) - np.cos(psi)], axis=1)
        else:
            p = np.zeros((t.size, 2))
        r = r0[None] + p - t[:, None] * v[None]
        vr = speed * np.stack([np.cos(psi), np.sin(psi)], axis=1) - v[None]
        # the straight part: from the turn's end on the relative line r_end + vr_end s
        r_end, vr_end = r[-1], vr[-1]
        hv2 = float(vr_end @ vr_end)
        s_cpa = max(0.0, -float(r_end @ vr_end) / hv2) if hv2 > 1e-18 else 0.0
        if tau + s_cpa >= horizon:
            continue  # still closing at the horizon: no pass yet
        r_line = r_end + s_cpa * vr_end
        d_turn = np.hypot(r[:, 0], r[:, 1])
        j = int(np.argmin(d_turn))
        d_line = float(np.hypot(r_line[0], r_line[1]))
        if d_line <= d_turn[j]:
            lateral = vr_end[0] * r_line[1] - vr_end[1] * r_line[0]
            dist = d_line
        else:
            lateral = vr[j, 0] * r[j, 1] - vr[j, 1] * r[j, 0]
            dist = float(d_turn[j])
        if dist >= radius and side * lateral > 0.0:
            return True
    return False


PASS_LEG_DEG = 10.0
"""A held side is charged where the reference's course is within this of its course at the
closest approach, deg (:func:`on_pass_leg`)."""
PASS_LEG_SETTLE_S = 15.0
"""... and only from this long after the course last left that leg, s (about a knot span of
the default basis: a plan leaving a corner has not settled on the new leg). Measured on the
dense benchmark's three layouts (``docs/traffic.md``): 58 of 60 aircraft back on their routes
at 15 s, 55 at 10 s; at 5 s plans that start in a fillet swung 30-60 m wider. 15 s also leaves
a give-way plan that starts just past a corner free of its side for those seconds (136 m off
its schedule against 37 m before, in ``tests/test_route_back.py``'s closed loop with the other
aircraft 150 m off the leg)."""


def on_pass_leg(reference_velocity_mps: ArrayLike, k_cpa: ArrayLike, step_s: float,
                within_deg: float = PASS_LEG_DEG, settle_s: float = PASS_LEG_SETTLE_S
                ) -> NDArray[np.bool_]:
    """Which grid points are on the leg of each pass, where a held side is charged.

    A side of passing is a property of the pass: the term's wall across the reference's
    course, charged through a corner before the pass, takes in the corner's own tracking
    error (no plan within the limits flies a timed fillet exactly, and a lag along one leg
    is an offset across the next), and plans swung 60-650 m wide of their circuits' corners
    (``docs/traffic.md``, "A side held across a corner").

    Parameters
    ----------
    reference_velocity_mps : array_like, shape (N, 3)
        The reference's velocity on the grid, m/s.
    k_cpa : array_like of int, shape (K,)
        Each pass's closest-approach row.
    step_s : float
        The grid's step, s.
    within_deg : float, optional
        How far the course may be from its course at the closest approach, deg.
    settle_s : float, optional
        How long the course must have been within that, s.

    Returns
    -------
    ndarray of bool, shape (K, N)
        Every point on a straight reference.
    """
    vel = np.asarray(reference_velocity_mps, dtype=float)
    vh = vel[:, :2]
    speed = np.maximum(np.hypot(vh[:, 0], vh[:, 1]), 1e-9)
    unit = vh / speed[:, None]
    on = unit[np.asarray(k_cpa, dtype=np.intp)] @ unit.T >= math.cos(math.radians(within_deg))
    idx = np.arange(on.shape[1])
    last_off = np.maximum.accumulate(np.where(on, -1, idx[None, :]), axis=1)
    on &= (last_off < 0) | ((idx[None, :] - last_off) * step_s >= settle_s)
    return on
