"""The rules of the air act on every conflict the planner would avoid, and a give-way side is
dropped only when no turn reaches it (``docs/rules.md``, "What a conflict is").

- A conflict with an equipped aircraft is also a broadcast plan that runs into the route by
  the zone, the planner's buffer and the margin, not only a loss of the zone along it: a
  crosser from the right whose plan cleared the zone was avoided as an ordinary obstacle,
  ahead of it.
- :func:`splinecas.rules.shaping.turn_reaches_side` against an independent oracle (the two
  aircraft integrated in small steps, every heading of a fine fan), and the geometry where
  the lateral estimate alone says "out of reach".
- A stand-on aircraft waits for the other's first broadcast after the detection before a
  last resort judged on its plan.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from splinecas import simulation
from splinecas.campaign.encounters import condition_config, encounter_rng, generate_encounter
from splinecas.campaign.evaluate import fly_equipped
from splinecas.rules.compliance import assess_run, side_reachable
from splinecas.rules.shaping import turn_reaches_side
from splinecas.simulation import _RulesState

G = 9.81


def _pass_by_integration(r0, u0, v, delta, rate, dt=0.02, t_end=200.0):
    """Oracle: the ownship turns at ``rate`` by ``delta`` then flies straight, the other
    straight; Euler steps of ``dt``. The closest approach's distance and side (relative
    frame), horizontal; side 0 when the pair is still closing at ``t_end`` (no pass), None
    when the closest approach is where the turn ends (the relative velocity turns there, and
    the side of a pass at that corner is a matter of definition) or the relative speed there
    is under 1 m/s (flying side by side: no side)."""
    r = np.array(r0[:2], dtype=float)
    speed = math.hypot(u0[0], u0[1])
    psi = math.atan2(u0[1], u0[0])
    turned = 0.0
    best = (math.inf, 0)
    at, slow = 0.0, False
    for n in range(int(t_end / dt)):
        step = math.copysign(min(rate * dt, abs(delta) - turned), delta) if delta else 0.0
        turned += abs(step)
        psi_mid = psi + 0.5 * step
        psi += step
        vr = speed * np.array([math.cos(psi_mid), math.sin(psi_mid)]) - np.asarray(v[:2])
        r = r + vr * dt
        d = math.hypot(*r)
        if d < best[0]:
            best, at = (d, int(np.sign(vr[0] * r[1] - vr[1] * r[0]))), (n + 1) * dt
            slow = math.hypot(*vr) < 1.0
    if float(r @ vr) < 0.0 and best[0] >= d:
        return (best[0], 0)
    if slow or (delta and abs(at - abs(delta) / rate) < 0.1):
        return (best[0], None)
    return best


@pytest.mark.parametrize("case", range(12))
def test_turn_reach_agrees_with_integrating_every_heading(case):
    rng = np.random.default_rng(100 + case)
    rate = G * math.tan(math.radians(30.0)) / 25.0
    r0 = np.append(rng.uniform(-1500.0, 1500.0, 2), 0.0)
    u0 = np.array([25.0, 0.0, 0.0])
    ang = rng.uniform(-math.pi, math.pi)
    v = np.array([*(rng.uniform(15.0, 35.0) * np.array([math.cos(ang), math.sin(ang)])), 0.0])
    if float(r0[:2] @ (u0 - v)[:2]) >= 0.0:   # a closing pair only
        r0 = -r0
    deltas = np.radians(np.arange(-90.0, 91.0, 10.0))
    passes = [_pass_by_integration(r0, u0, v, d, rate) for d in deltas]
    for side in (-1, 1):
        for delta, (dist, s) in zip(deltas, passes, strict=True):
            if s is None or abs(dist - 150.0) < 1.0:  # a corner pass, or at the boundary
                continue  # (the oracle's pass is sampled every 0.02 s)
            got = turn_reaches_side(r0, u0, v, 150.0, side, rate, heading_changes_rad=[delta])
            assert got == (s == side and dist >= 150.0), (case, side, delta, dist, s)


def test_a_turn_reaches_the_side_behind_a_crosser_the_lateral_estimate_misses():
    """The give-way aircraft of crossing encounter 88 (seed 11) 10 s after detection: the
    crosser from its right flies +x at 30 m/s, it flies its course at 26 m/s, 52 s from the
    pass with a straight-line miss 137 m ahead."""
    rel = np.array([517.0, 654.0, 55.0])
    course = np.array([22.6, -13.3, 0.0])
    other = np.array([30.0, 0.0, 0.0])
    rate = G * math.tan(math.radians(30.0)) / float(np.hypot(*course[:2]))
    assert not side_reachable(rel, course - other, course, 150.0, -1, rate)  # the regime
    assert turn_reaches_side(rel, course, other, 150.0, -1, rate)
    # the oracle: some heading of the fan passes behind it with the clearance
    best = max((_pass_by_integration(rel, course, other, d, rate)
                for d in np.radians(np.arange(-90.0, 1.0, 10.0))),
               key=lambda p: p[0] if p[1] == -1 else -1.0)
    assert best[1] == -1 and best[0] >= 150.0


def test_unreachable_pass_is_still_unreachable():
    """An intruder at 80 m/s 300 m ahead (2.7 s to contact): neither side."""
    for side in (-1, 1):
        assert not turn_reaches_side([-300.0, 0.0, 0.0], [30.0, 0.0, 0.0], [-80.0, 0.0, 0.0],
                                     150.0, side, 0.19)


def test_turn_reach_checks_its_arguments():
    with pytest.raises(ValueError, match="side"):
        turn_reaches_side([1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], 150.0, 0, 0.2)
    with pytest.raises(ValueError, match="radius_m"):
        turn_reaches_side([1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], -1.0, 1, 0.2)
    with pytest.raises(ValueError, match="turn_rate_rps"):
        turn_reaches_side([1.0, 0, 0], [1.0, 0, 0], [0, 0, 0], 150.0, 1, 0.0)
    assert not turn_reaches_side([1.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0], 150.0, 1, 0.2)


def _no_replan_failed(result):
    """A replan that raises is caught by the loop (it keeps the plan being flown): the
    closed-loop checks below would pass on a crash without this."""
    got = [q.error for q in result.replans if q.error]
    got += [q.error for tr in result.traffic for q in tr.replans if q.error]
    assert not got, got


def _assessed(result):
    """The ownship's and the traffic aircraft's compliance records, as metrics.json keeps."""
    t = np.asarray(result.t_s)
    tr = result.traffic[0]
    out = {}
    for name, ref, pos, other, ac in (
            ("ownship", result.scenario.reference, result.position_m, tr.position_m,
             result.scenario.aircraft),
            (tr.id, tr.traffic.reference, tr.position_m, result.position_m, tr.traffic.aircraft)):
        ref_pos, ref_vel, _ = ref.sample(t)
        speed = float(np.median(np.hypot(ref_vel[:, 0], ref_vel[:, 1])))
        rate = ac.gravity_mps2 * math.tan(ac.limits.bank_rad[1]) / speed
        got = assess_run(t, pos, ref_vel, other[None], np.array([150.0]), ("x",),
                         check_every_s=float(result.scenario.planner.replan_s),
                         turn_rate_rps=rate, own_reference_m=ref_pos)
        out[name] = got.get("x")
    return out


def test_a_crosser_whose_broadcast_plan_clears_is_still_given_way_behind(monkeypatch):
    """Crossing encounter 26 (seed 11): the crosser from the right (stand-on, flying its
    route) broadcasts a plan that clears the zone but not the zone, the buffer and the
    margin. The give-way ownship must pass behind it (relative side -1)."""
    seen = []
    real = simulation._time_to_loss_along_paths

    def spy(f, t, x, told):
        got = real(f, t, x, told)
        if f.index == 0:
            seen.append((t, dict(got[0])))
        return got

    monkeypatch.setattr(simulation, "_time_to_loss_along_paths", spy)
    cfg = condition_config("equipped-crossing-rules")
    result = fly_equipped(generate_encounter(encounter_rng(11, 26), 26, cfg).scenario)
    _no_replan_failed(result)
    t_det, first = result.rules.first["intruder1"]
    # the regime: along the broadcast plan there was no conflict when the rules engaged
    along = dict(seen)[t_det]
    assert all(v > 100.0 for v in along.values())
    assert str(first.encounter) == "converging-right" and int(first.side) == -1
    got = _assessed(result)["ownship"]
    assert got is not None and got.required_side == -1
    assert got.side_passed == -1 and got.complied


def test_the_stand_on_aircraft_waits_for_the_others_first_word():
    """Unit: no broadcast yet, or only one made before the detection: unheard; one made at
    or after it: heard. An aircraft without intent is never waited for."""
    st = _RulesState(100.0, 30.0)
    peer = SimpleNamespace(last=None, heard=lambda t: peer.last)
    st.peers = {"other": peer}
    st.since["other"] = 10.0
    assert st.unheard_since_detection("other", 10.0)
    peer.last = SimpleNamespace(t_s=5.0)
    assert st.unheard_since_detection("other", 11.0)
    peer.last = SimpleNamespace(t_s=10.0)
    assert not st.unheard_since_detection("other", 11.0)
    assert not st.unheard_since_detection("unequipped", 11.0)
    st.end("other")
    assert "other" not in st.since


def test_an_overtaken_aircraft_does_not_fight_the_overtakers_turn():
    """Overtaking encounter 44 (seed 11): the loss is 29 s away when both first see the
    conflict. The overtaken aircraft's last resort must not begin before the overtaker has
    said it gives way, and the overtaker passes on the rule's side (its right, -1)."""
    cfg = condition_config("equipped-overtaking-rules")
    result = fly_equipped(generate_encounter(encounter_rng(11, 44), 44, cfg).scenario)
    _no_replan_failed(result)
    t_det, first = result.rules.first["intruder1"]
    assert t_det == 0.0 and first.time_to_los_s < 30.0   # the regime: within the plan check
    assert result.traffic[0].rules.last_resort_s.get("ownship", math.inf) > 0.0
    got = _assessed(result)["ownship"]
    assert got is not None and got.side_passed == -1 and got.complied


def test_detection_on_the_buffer_latches_while_the_last_resort_keeps_the_zone():
    """A crosser from the left whose straight-line miss (160 m) is outside the zone (150 m)
    but inside the zone and the planner's 20 m buffer: detected as a conflict (first decision
    recorded, class latched), stand on, and no last resort (no loss of separation at all)."""
    from splinecas.rules import ConflictClassifier, Role
    from splinecas.rules.geometry import time_to_loss_s

    own, course = np.array([0.0, 0.0, 1000.0]), np.array([30.0, 0.0, 0.0])
    other, v = np.array([1500.0, 1726.0, 1000.0]), np.array([0.0, -30.0, 0.0])
    zone = time_to_loss_s(own - other, course - v, 150.0)
    buffered = time_to_loss_s(own - other, course - v, 170.0)
    assert math.isinf(zone) and buffered < 100.0            # the regime
    plain = ConflictClassifier()
    plain.update("x", 0.0, own, course, other, v, 150.0, time_to_los_s=zone)
    assert plain.first_decision("x") is None
    clf = ConflictClassifier()
    d = clf.update("x", 0.0, own, course, other, v, 150.0, time_to_los_s=zone,
                   detection_time_s=buffered)
    assert d.role is Role.STAND_ON and not d.last_resort and math.isinf(d.time_to_los_s)
    t_det, first = clf.first_decision("x")
    assert t_det == 0.0 and first.role is Role.STAND_ON
    for bad in (-1.0, float("nan"), True, "1"):
        with pytest.raises(ValueError, match="detection_time_s"):
            clf.update("x", 1.0, own, course, other, v, 150.0, detection_time_s=bad)


def test_an_overtaker_already_passing_well_left_is_not_made_to_cross_over(monkeypatch):
    """Overtaking encounter 143 (seed 11): the overtaken aircraft's broadcast plan runs into
    the overtaker's route by the zone, the buffer and the margin, but the straight-line
    projection of its motion misses the zone: no risk a pilot would see, no conflict, and the
    overtaker passes on the left as it would without the rules (about 190 m), instead of
    crossing over to the right behind it and passing it on the wrong side anyway."""
    near = []
    real = simulation._time_to_loss_along_paths

    def spy(f, t, x, told):
        got = real(f, t, x, told)
        if f.index == 0:
            near.append(min(got[2].values(), default=math.inf))
        return got

    monkeypatch.setattr(simulation, "_time_to_loss_along_paths", spy)
    cfg = condition_config("equipped-overtaking-rules")
    result = fly_equipped(generate_encounter(encounter_rng(11, 143), 143, cfg).scenario)
    _no_replan_failed(result)
    assert min(near) <= 100.0                          # the regime: the plan meets the route
    assert "intruder1" not in result.rules.first       # but no conflict under the rules
    sep = np.linalg.norm(result.position_m - result.traffic[0].position_m, axis=1)
    assert sep.min() > 170.0                           # the zone and the buffer clear
