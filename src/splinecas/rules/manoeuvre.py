"""How a flown avoidance looks to a pilot: the wrong-way jog before it.

The **wrong-way jog** is a first move towards the threat: before swerving to one side, the
aircraft drifts a little the other way. On the lateral offset from the reference (signed, +
to the left of the reference's course, :func:`lateral_offset_m`), split into lobes between
its sign changes, an *avoidance* is a lobe whose largest offset reaches ``avoidance_m``
(50 m by default); the jog before it is the largest offset of the opposite sign since the
previous avoidance ended (or since the start). :func:`wrong_way_excursion_m` returns the
largest jog of a run.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import real_number

__all__ = ["lateral_offset_m", "wrong_way_excursion_m"]


def lateral_offset_m(reference, t_s: ArrayLike, position_m: ArrayLike) -> NDArray[np.float64]:
    """Signed horizontal offset of each flown position from the reference at the same time, m.

    Parameters
    ----------
    reference : Reference
        The aircraft's reference (:mod:`splinecas.reference`): its position and velocity at
        ``t_s`` are used.
    t_s : array_like, shape (N,)
        Times, s.
    position_m : array_like, shape (N, 3)
        Flown positions, m.

    Returns
    -------
    ndarray, shape (N,)
        ``cross_z(v_hat_ref, p - p_ref)``: positive to the left of the reference's course,
        m; 0 where the reference has no horizontal velocity.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(position_m, dtype=float)
    if p.shape != (t.size, 3):
        raise ValueError(f"position_m: expected shape ({t.size}, 3), got {p.shape}")
    ref_p, ref_v, _ = reference.sample(t)
    v = np.asarray(ref_v, dtype=float)[:, :2]
    speed = np.hypot(v[:, 0], v[:, 1])
    e = p[:, :2] - np.asarray(ref_p, dtype=float)[:, :2]
    cross = v[:, 0] * e[:, 1] - v[:, 1] * e[:, 0]
    return np.where(speed > 1e-9, cross / np.maximum(speed, 1e-9), 0.0)


def wrong_way_excursion_m(lateral_m: ArrayLike, avoidance_m: float = 50.0) -> float:
    """The largest wrong-way excursion before an avoidance (module notes), m.

    Parameters
    ----------
    lateral_m : array_like, shape (N,)
        Signed lateral offset over time (:func:`lateral_offset_m`), m.
    avoidance_m : float
        Offset from which a lobe counts as an avoidance, m (> 0).

    Returns
    -------
    float
        0 when the run has no avoidance or no move the other way before one.
    """
    y = np.asarray(lateral_m, dtype=float).reshape(-1)
    big = real_number("avoidance_m", avoidance_m, positive=True)
    if not np.all(np.isfinite(y)):
        raise ValueError("lateral_m: expected finite values")
    sign = np.sign(y)
    nz = np.flatnonzero(sign)
    if not nz.size:
        return 0.0
    # lobes: runs of one sign (zeros join the run before them)
    s = sign.copy()
    s[:nz[0]] = sign[nz[0]]
    for i in range(1, s.size):  # carry the last sign over exact zeros
        if s[i] == 0:
            s[i] = s[i - 1]
    cuts = np.flatnonzero(np.diff(s)) + 1
    lobes = [(float(s[a]), float(np.max(np.abs(y[a:b]))))
             for a, b in zip(np.r_[0, cuts], np.r_[cuts, s.size], strict=True)]
    jog, since = 0.0, 0
    for i, (side, peak) in enumerate(lobes):
        if peak >= big:
            before = [p for sd, p in lobes[since:i] if sd == -side]
            if before:
                jog = max(jog, max(before))
            since = i + 1
    return jog
