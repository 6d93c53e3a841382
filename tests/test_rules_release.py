"""A conflict with an equipped aircraft is released before its pass when the route clears
the other's broadcast plan in two of its broadcasts in a row and the other does not avoid
this aircraft (``docs/traffic.md``); the dense benchmark is its closed-loop check."""

from __future__ import annotations

from types import SimpleNamespace

from splinecas.rules import Role
from splinecas.simulation import _conflict_gone, _RulesState


class _Peer:
    """An equipped aircraft whose last broadcast is set by the test."""

    def __init__(self) -> None:
        self.last = None

    def tell(self, t_s: float, giving_way=(), resorting=()) -> None:
        self.last = SimpleNamespace(t_s=t_s, giving_way=frozenset(giving_way),
                                    resorting=frozenset(resorting))

    def heard(self, t: float):
        return self.last


def _state() -> tuple[_RulesState, _Peer]:
    st = _RulesState(100.0, 12.0)
    st.own_id = "me"
    peer = _Peer()
    st.peers = {"other": peer}
    return st, peer


def test_two_broadcasts_clearing_the_route_release_the_conflict():
    st, peer = _state()
    peer.tell(10.0)
    assert not _conflict_gone(st, "other", 11.0, 40.0)   # the first clearing broadcast
    assert not _conflict_gone(st, "other", 12.0, 40.0)   # the same broadcast again
    peer.tell(20.0)
    assert _conflict_gone(st, "other", 21.0, 35.0)       # a second one still clears it


def test_a_broadcast_that_meets_the_route_starts_the_count_again():
    st, peer = _state()
    peer.tell(10.0)
    assert not _conflict_gone(st, "other", 11.0, 40.0)
    peer.tell(20.0)
    assert not _conflict_gone(st, "other", 21.0, -5.0)   # runs into the route again
    peer.tell(30.0)
    assert not _conflict_gone(st, "other", 31.0, 40.0)
    peer.tell(40.0)
    assert _conflict_gone(st, "other", 41.0, 40.0)


def test_never_released_while_the_other_avoids_this_aircraft():
    for told in ({"giving_way": ["me"]}, {"resorting": ["me"]}):
        st, peer = _state()
        for t in (10.0, 20.0, 30.0):
            peer.tell(t, **told)
            assert not _conflict_gone(st, "other", t + 1.0, 80.0)
    st, peer = _state()                                   # avoiding a third aircraft
    for t, want in ((10.0, False), (20.0, True)):
        peer.tell(t, giving_way=["third"], resorting=["fourth"])
        assert _conflict_gone(st, "other", t + 1.0, 80.0) is want


def test_not_released_without_a_broadcast_or_a_path():
    st, peer = _state()
    assert not _conflict_gone(st, "other", 1.0, 40.0)     # nothing heard yet
    peer.tell(10.0)
    assert not _conflict_gone(st, "other", 11.0, None)    # not predicted along a plan
    assert not _conflict_gone(st, "nobody", 11.0, 40.0)   # not an equipped aircraft


def test_the_broadcast_role_is_the_conflict_under_ways_not_the_first():
    """Met first converging from the right (this aircraft gives way), then again with the
    roles the other way round: it must not tell the other it is giving way any more."""
    st, _ = _state()
    own, own_v = (0.0, 0.0, 1000.0), (30.0, 0.0, 0.0)
    d = st.classifier.update("other", 0.0, own, own_v, (1000.0, -1000.0, 1000.0),
                             (0.0, 30.0, 0.0), 150.0)
    assert d.role is Role.GIVE_WAY  # (the geometry is what the test assumes)
    assert st.classifier.first_decision("other")[1].role is Role.GIVE_WAY
    st.active.add("other")
    st.roles["other"] = d.role
    assert st.giving_way() == {"other"}
    st.roles["other"] = Role.STAND_ON   # the next conflict with the same aircraft
    assert st.giving_way() == frozenset()
    st.active.discard("other")          # no conflict under way: nothing told
    st.roles["other"] = Role.GIVE_WAY
    assert st.giving_way() == frozenset()
