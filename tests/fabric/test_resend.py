"""The client's re-send schedule (``fabric.resend``) on a fake clock."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fabric.resend import ResendPolicy, Resends

POLICY = ResendPolicy(first_s=1.0, max_s=4.0, confirmed_s=5.0, horizon_s=100.0, per_s=10.0,
                      burst=20)  # fmt: skip


def run(schedule: Resends[str], until: float, step: float = 0.05) -> list[tuple[float, str]]:
    """Every re-send up to ``until`` as (time, key); expiries as (time, '!key')."""
    out: list[tuple[float, str]] = []
    for i in range(round(until / step) + 1):
        t = round(i * step, 6)
        found = schedule.due(t)
        out += [(round(t, 2), str(k)) for k, _ in found.resend]
        out += [(round(t, 2), f"!{k}") for k, _ in found.expired]
    return out


def test_an_unanswered_command_goes_again_at_doubling_intervals_up_to_the_cap() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0)
    times = [t for t, _ in run(s, 20.0)]
    assert times == [1.0, 3.0, 7.0, 11.0, 15.0, 19.0]  # +1, +2, +4, +4 ...
    assert s.sends("a") == 7


def test_a_terminal_ack_ends_the_resends() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0)
    assert [k for k, _ in s.due(1.0).resend] == ["a"]
    s.acked("a", True, 1.5)
    assert len(s) == 0
    assert s.next_deadline() is None
    assert run(s, 10.0) == []


def test_a_non_terminal_ack_slows_them_to_the_confirmed_interval() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0)
    s.acked("a", False, 0.2)  # queued: the vehicle has it
    assert [t for t, _ in run(s, 16.0)] == [5.2, 10.2, 15.2]


def test_without_any_ack_a_command_expires_when_its_ttl_ends() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0, ttl_s=2.5)
    assert run(s, 5.0) == [(1.0, "a"), (2.5, "!a")]
    assert len(s) == 0


def test_a_ttl_shorter_than_the_first_interval_expires_first() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0, ttl_s=0.3)
    assert s.next_deadline() == 0.3
    assert run(s, 2.0) == [(0.3, "!a")]


def test_after_an_ack_the_ttl_no_longer_ends_it() -> None:
    """The vehicle queued it in time: it will answer, however long it runs."""
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0, ttl_s=2.0)
    s.acked("a", False, 0.1)
    assert [k for _, k in run(s, 12.0)] == ["a", "a"]  # at 5.1 and 10.1, no expiry


def test_the_vehicle_coming_back_makes_its_commands_due_at_once() -> None:
    s: Resends[str] = Resends(POLICY)
    s.sent("a", "1", 0.0)
    s.sent("b", "2", 0.0)
    s.sent("f", "*", 0.0)  # a fleet command: every vehicle's return concerns it
    s.due(1.0)
    s.due(3.0)  # both now wait 4 s
    s.peer_back("1", 3.5)
    assert sorted(k for k, _ in s.due(3.5).resend) == ["a", "f"]  # then from 1 s again
    assert [k for k, _ in s.due(5.0).resend] == []
    assert sorted(k for k, _ in s.due(5.5).resend) == ["a", "f"]
    assert [k for k, _ in s.due(7.0).resend] == ["b"]


def test_a_command_without_news_for_the_horizon_is_abandoned() -> None:
    s: Resends[str] = Resends(ResendPolicy(first_s=1.0, max_s=1.0, horizon_s=5.0))
    s.sent("a", "1", 0.0)
    assert len(run(s, 6.0)) == 4  # at 1, 2, 3, 4; given up at 5
    assert s.abandoned == 1
    assert len(s) == 0


def test_the_budget_bounds_resends_oldest_first() -> None:
    s: Resends[str] = Resends(ResendPolicy(first_s=1.0, max_s=1.0, per_s=2.0, burst=3))
    for i in range(10):
        s.sent(f"k{i}", "1", 0.0)
    assert [k for k, _ in s.due(1.0).resend] == ["k0", "k1", "k2"]
    assert s.next_deadline() == 1.5  # the next token
    assert [k for k, _ in s.due(1.5).resend] == ["k3"]
    assert [k for k, _ in s.due(2.0).resend] == ["k0"]  # due again first, then k4


def test_a_rejected_policy_is_one_clear_error() -> None:
    with pytest.raises(ValueError, match="first_s <= max_s"):
        ResendPolicy(first_s=3.0, max_s=1.0)


EVENTS = st.lists(
    st.tuples(
        st.sampled_from(["send", "ack", "done", "back", "tick"]),
        st.integers(0, 5),
        st.floats(0.0, 3.0),
    ),
    max_size=60,
)


@settings(max_examples=200, deadline=None)
@given(EVENTS, st.one_of(st.none(), st.floats(0.1, 10.0)))
def test_every_tracked_command_ends_once_and_none_is_resent_after_its_end(
    events: list[tuple[str, int, float]], ttl_s: float | None
) -> None:
    """A command is re-sent only while tracked; it leaves exactly once (terminal ack,
    expiry or the horizon), and the schedule always names its next deadline."""
    s: Resends[str] = Resends(ResendPolicy(horizon_s=20.0))
    now, live, ended = 0.0, set[str](), set[str]()
    for kind, n, dt in events:
        now += dt
        key = f"k{n}"
        if kind == "send" and key not in live | ended:
            s.sent(key, str(n % 2), now, ttl_s)
            live.add(key)
        elif kind in ("ack", "done"):
            s.acked(key, kind == "done", now)
            if kind == "done" and key in live:
                live.discard(key)
                ended.add(key)
        elif kind == "back":
            s.peer_back(str(n % 2), now)
        found = s.due(now)
        assert {k for k, _ in found.resend} <= live
        for k, _ in found.expired:
            assert k in live
            live.discard(str(k))
            ended.add(str(k))
        if len(s) < len(live):  # abandoned at the horizon
            live = {k for k in live if s.sends(k)}
        assert (s.next_deadline() is None) == (len(s) == 0)
