"""The executor core by table (one rule per test) and by property (random interleavings)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles.agent.executor import (
    AckOut,
    Cancel,
    ControllerLost,
    Effect,
    Executor,
    ExecutorConfig,
    Kind,
    Request,
    Start,
)

TERMINAL = {"done", "rejected", "failed", "expired", "superseded"}


def req(
    id: str,
    source: str = "a",
    kind: Kind = "plain",
    priority: int = 0,
    expires_at: float | None = None,
    name: str = "",
) -> Request:
    default = {"plain": "log", "motion": "takeoff", "setpoint": "set_velocity"}[kind]
    return Request(id, source, name or default, {}, priority, kind, expires_at=expires_at)


def acks(effects: list[Effect]) -> list[tuple[str, str]]:
    return [(e.request.id, e.status) for e in effects if isinstance(e, AckOut)]


def starts(effects: list[Effect]) -> list[str]:
    return [e.request.id for e in effects if isinstance(e, Start)]


def cancels(effects: list[Effect]) -> list[str]:
    return [e.request.id for e in effects if isinstance(e, Cancel)]


def detail(effects: list[Effect], rid: str, status: str) -> str:
    found = [e.detail for e in effects if isinstance(e, AckOut) and (e.request.id, e.status) ==
             (rid, status)]  # fmt: skip
    assert found, f"no {status} ack for {rid} in {acks(effects)}"
    return found[0]


def submit_all(ex: Executor, *reqs: Request, now: float = 0.0) -> list[Effect]:
    out: list[Effect] = []
    for r in reqs:
        out += ex.submit(r, now)
    return out


# --- FIFO and independence ---------------------------------------------------------------


def test_one_source_runs_its_commands_one_at_a_time_in_submit_order() -> None:
    ex = Executor()
    out = submit_all(ex, req("1"), req("2"), req("3"))
    assert acks(out) == [("1", "queued"), ("1", "executing"), ("2", "queued"), ("3", "queued")]
    assert starts(out) == ["1"]
    out = ex.finish("a", "1", True, "", {"x": 1}, 1.0)
    assert acks(out) == [("1", "done"), ("2", "executing")]
    assert starts(out) == ["2"]
    assert next(e for e in out if isinstance(e, AckOut)).result == {"x": 1}
    out = ex.finish("a", "2", False, "it broke", None, 2.0)
    assert acks(out) == [("2", "failed"), ("3", "executing")]
    assert detail(out, "2", "failed") == "it broke"
    assert acks(ex.finish("a", "3", True, "", None, 3.0)) == [("3", "done")]
    assert ex.pending() == []


def test_sources_run_side_by_side_and_do_not_wait_for_each_other() -> None:
    ex = Executor()
    out = submit_all(ex, req("1", "a"), req("1", "b"), req("2", "a"), req("2", "b"))
    assert starts(out) == ["1", "1"]
    assert {r.source for r in ex.running.values()} == {"a", "b"}
    out = ex.finish("b", "1", True, "", None, 1.0)
    assert [(e.request.source, e.request.id) for e in out if isinstance(e, Start)] == [("b", "2")]
    assert ex.running["a"].id == "1"
    assert ex.queued_counts() == {"a": 1}


def test_finish_of_a_command_that_is_not_running_does_nothing() -> None:
    ex = Executor()
    submit_all(ex, req("1"), req("2"))
    assert ex.finish("a", "2", True, "", None, 1.0) == []  # queued, not running
    assert ex.finish("a", "9", True, "", None, 1.0) == []
    assert ex.finish("z", "1", True, "", None, 1.0) == []
    assert ex.running["a"].id == "1"


# --- setpoint coalescing -----------------------------------------------------------------


def test_a_new_setpoint_supersedes_the_running_one_of_its_source() -> None:
    ex = Executor()
    submit_all(ex, req("s1", kind="setpoint"))
    out = ex.submit(req("s2", kind="setpoint"), 0.1)
    assert acks(out) == [("s2", "queued"), ("s1", "superseded"), ("s2", "executing")]
    assert cancels(out) == ["s1"]
    assert starts(out) == ["s2"]
    assert "s2" in detail(out, "s1", "superseded")
    assert ex.finish("a", "s1", True, "", None, 0.2) == []  # its ack already went out


def test_a_new_setpoint_supersedes_the_queued_ones_but_nothing_else() -> None:
    ex = Executor()
    submit_all(ex, req("p", kind="plain"), req("s1", kind="setpoint"), req("t", kind="motion"))
    out = ex.submit(req("s2", kind="setpoint"), 0.0)
    assert acks(out) == [("s2", "queued"), ("s1", "superseded")]
    out = ex.submit(req("s3", kind="setpoint"), 0.0)
    assert acks(out) == [("s3", "queued"), ("s2", "superseded")]
    assert cancels(out) == []  # the running command is plain: not a setpoint
    assert [r.id for r in ex.queues["a"]] == ["t", "s3"]
    out = ex.finish("a", "p", True, "", None, 1.0)
    assert starts(out) == ["t"]


def test_setpoints_of_other_sources_are_not_superseded() -> None:
    ex = Executor(ExecutorConfig(lease_s=3.0))
    submit_all(ex, req("p", "a"), req("s1", "a", "setpoint"))
    ex.tick(4.0)  # a's lease lapsed while its plain command runs
    out = ex.submit(req("s1", "b", "setpoint"), 4.0)
    assert acks(out) == [("s1", "queued"), ("s1", "executing")]
    assert [r.id for r in ex.queues["a"]] == ["s1"]  # a's setpoint is not b's to coalesce


# --- priority arbitration ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("priority", "accepted"),
    [(0, False), (4, False), (5, False), (6, True), (255, True)],
)
def test_motion_of_another_source_needs_a_strictly_higher_priority(
    priority: int, accepted: bool
) -> None:
    ex = Executor()
    ex.submit(req("m1", "vision", "motion", priority=5, name="move_by"), 0.0)
    out = ex.submit(req("m2", "operator", "motion", priority=priority), 1.0)
    if accepted:
        assert acks(out)[:2] == [("m1", "superseded"), ("m2", "queued")]
        assert cancels(out) == ["m1"]
        assert starts(out) == ["m2"]
        assert "preempted by operator" in detail(out, "m1", "superseded")
        holder = ex.holder(1.0)
        assert holder is not None
        assert (holder.source, holder.priority) == ("operator", priority)
    else:
        assert acks(out) == [("m2", "rejected")]
        reason = detail(out, "m2", "rejected")
        assert "held by vision" in reason
        assert "priority 5" in reason
        assert "move_by" in reason
        assert ex.running["vision"].id == "m1"


def test_plain_commands_are_never_arbitrated() -> None:
    ex = Executor()
    ex.submit(req("m1", "vision", "motion", priority=9), 0.0)
    out = ex.submit(req("q", "other", "plain", priority=0), 0.0)
    assert acks(out) == [("q", "queued"), ("q", "executing")]


def test_the_holder_itself_is_never_refused_and_its_motion_runs_in_order() -> None:
    ex = Executor()
    out = submit_all(ex, req("m1", kind="motion", priority=5), req("m2", kind="motion"))
    assert acks(out) == [("m1", "queued"), ("m1", "executing"), ("m2", "queued")]
    holder = ex.holder(0.0)
    assert holder is not None
    assert holder.priority == 0  # its newest command's priority


def test_preemption_rejects_the_losers_queued_motion_and_keeps_its_plain_commands() -> None:
    ex = Executor()
    submit_all(ex, req("m1", "a", "motion"), req("m2", "a", "motion"), req("p", "a", "plain"))
    out = ex.submit(req("x", "b", "motion", priority=1), 0.5)
    assert ("m1", "superseded") in acks(out)
    assert ("m2", "rejected") in acks(out)
    assert "held by b" in detail(out, "m2", "rejected")
    assert ex.running["a"].id == "p"
    assert ex.running["b"].id == "x"


def test_the_lease_runs_from_the_end_of_the_holders_motion() -> None:
    ex = Executor(ExecutorConfig(lease_s=3.0))
    ex.submit(req("m1", "a", "motion"), 0.0)
    for t in (1.0, 2.0, 5.0, 9.0):  # still running: the lease is extended by ticks
        ex.tick(t)
        assert acks(ex.submit(req(f"b{t}", "b", "motion"), t)) == [(f"b{t}", "rejected")]
    ex.finish("a", "m1", True, "", None, 10.0)
    assert acks(ex.submit(req("b1", "b", "motion"), 12.9)) == [("b1", "rejected")]
    assert ex.tick(12.95) == []
    assert ex.holder(12.95) is not None
    ex.tick(13.0)
    assert ex.holder(13.0) is None
    assert ex.controller is None
    out = ex.submit(req("b2", "b", "motion"), 13.0)
    assert acks(out) == [("b2", "queued"), ("b2", "executing")]
    holder = ex.holder(13.0)
    assert holder is not None
    assert holder.source == "b"


def test_a_queued_motion_that_starts_later_takes_control() -> None:
    """A motion that starts from the queue claims the lease; another source cannot then
    start motion beside it (two flows would fight over the autopilot)."""
    ex = Executor(ExecutorConfig(lease_s=3.0))
    submit_all(ex, req("p", "a", "plain"), req("m", "a", "motion"))
    ex.tick(4.0)  # a's lease (taken at submit) lapsed while p runs
    assert ex.holder(4.0) is None
    out = ex.submit(req("x", "b", "motion"), 4.0)
    assert starts(out) == ["x"]
    ex.finish("b", "x", True, "", None, 5.0)
    ex.tick(8.0)
    out = ex.finish("a", "p", True, "", None, 9.0)
    assert starts(out) == ["m"]
    holder = ex.holder(9.0)
    assert holder is not None
    assert holder.source == "a"
    assert acks(ex.submit(req("y", "b", "motion"), 9.5)) == [("y", "rejected")]


# --- TTL ---------------------------------------------------------------------------------


def test_a_command_whose_ttl_elapsed_before_arrival_is_expired_and_never_queued() -> None:
    ex = Executor()
    out = ex.submit(req("1", expires_at=5.0), 5.0)
    assert acks(out) == [("1", "expired")]
    assert "arrived" in detail(out, "1", "expired")
    assert starts(out) == []
    assert ex.pending() == []


def test_a_queued_command_whose_ttl_elapses_is_expired_by_tick() -> None:
    ex = Executor()
    submit_all(ex, req("1"), req("2", expires_at=2.0), req("3", expires_at=9.0))
    assert ex.next_deadline() == 2.0
    assert acks(ex.tick(1.9)) == []
    out = ex.tick(2.0)
    assert acks(out) == [("2", "expired")]
    assert "queued" in detail(out, "2", "expired")
    assert starts(ex.finish("a", "1", True, "", None, 3.0)) == ["3"]


def test_a_queued_command_past_its_ttl_is_expired_when_its_turn_comes_without_a_tick() -> None:
    ex = Executor()
    submit_all(ex, req("1"), req("2", expires_at=2.0), req("3"))
    out = ex.finish("a", "1", True, "", None, 2.5)
    assert acks(out) == [("1", "done"), ("2", "expired"), ("3", "executing")]


def test_a_running_command_is_not_expired() -> None:
    ex = Executor()
    ex.submit(req("1", expires_at=1.0), 0.0)
    assert acks(ex.tick(5.0)) == []
    assert acks(ex.finish("a", "1", True, "", None, 6.0)) == [("1", "done")]


# --- duplicates, queue limit -------------------------------------------------------------


def test_a_resent_command_is_ignored_while_queued_running_or_after_it_ended() -> None:
    ex = Executor()
    submit_all(ex, req("1"), req("2"))
    assert ex.submit(req("1"), 0.1) == []
    assert ex.submit(req("2"), 0.1) == []
    ex.finish("a", "1", True, "", None, 1.0)
    assert ex.submit(req("1"), 1.1) == []
    assert ex.duplicates == 3
    assert acks(ex.submit(req("1", "b"), 1.2)) == [("1", "queued"), ("1", "executing")]


def test_remembered_ids_are_bounded_per_trusted_source() -> None:
    ex = Executor(ExecutorConfig(remember_ids=2, trusted=frozenset({"a"})))
    for i in range(3):
        ex.submit(req(str(i)), 0.0)
        ex.finish("a", str(i), True, "", None, 0.0)
    assert acks(ex.submit(req("0"), 1.0)) == [("0", "queued"), ("0", "executing")]
    assert ex.submit(req("2"), 1.0) == []


def test_a_full_queue_rejects_and_names_the_source() -> None:
    ex = Executor(ExecutorConfig(max_queue=2))
    submit_all(ex, req("1"), req("2"), req("3"))  # 1 runs, 2 and 3 wait
    out = ex.submit(req("4"), 0.0)
    assert acks(out) == [("4", "rejected")]
    assert detail(out, "4", "rejected") == "queue of a full (2)"
    assert acks(ex.submit(req("1", "b"), 0.0)) == [("1", "queued"), ("1", "executing")]


def test_unauthenticated_sources_share_one_allowance_of_sources() -> None:
    ex = Executor(ExecutorConfig(max_sources=2))
    submit_all(ex, req("1", "a", "motion"), req("1", "b"), req("2", "b"))  # a and b busy
    out = ex.submit(req("1", "c"), 0.0)
    assert acks(out) == [("1", "rejected")]
    assert detail(out, "1", "rejected") == (
        "too many sources: 2 unauthenticated sources have commands queued or running (the "
        "limit they share)"
    )
    assert ex.refused == {"sources": 1}
    ex.trust(["t"])
    assert acks(ex.submit(req("1", "t"), 0.0)) == [("1", "queued"), ("1", "executing")]
    ex.finish("b", "1", True, "", None, 1.0)
    ex.finish("b", "2", True, "", None, 1.0)  # b is idle again: its place is free
    assert acks(ex.submit(req("2", "c"), 1.0)) == [("2", "queued"), ("2", "executing")]


def test_unauthenticated_sources_share_one_allowance_of_queued_commands() -> None:
    ex = Executor(ExecutorConfig(max_queued=3, max_queue=2, trusted=frozenset({"t"})))
    submit_all(ex, req("1", "a"), req("2", "a"), req("3", "a"), req("1", "b"), req("2", "b"))
    out = ex.submit(req("3", "b"), 0.0)  # a waits with 2, b with 1: 3 in all
    assert detail(out, "3", "rejected") == (
        "the queue unauthenticated sources share is full (3 commands waiting)")  # fmt: skip
    out = ex.submit(req("4", "a"), 0.0)
    assert detail(out, "4", "rejected") == "queue of a full (2)"
    assert acks(ex.submit(req("1", "c"), 0.0)) == [("1", "queued"), ("1", "executing")]
    submit_all(ex, req("1", "t"), req("2", "t"), req("3", "t"))  # its own queue
    assert acks(ex.submit(req("4", "t"), 0.0)) == [("4", "rejected")]
    assert ex.refused == {"queued": 1, "queue": 2}


def test_remembered_ids_of_unauthenticated_sources_are_bounded_in_all() -> None:
    ex = Executor(ExecutorConfig(remember_shared_ids=3))
    for source in ("a", "b", "c", "d"):
        ex.submit(req("1", source), 0.0)
        ex.finish(source, "1", True, "", None, 0.0)
    assert ex.submit(req("1", "d"), 1.0) == []  # remembered
    assert acks(ex.submit(req("1", "a"), 1.0)) == [("1", "queued"), ("1", "executing")]


def test_a_flood_of_sources_leaves_no_state_behind() -> None:
    ex = Executor()
    for i in range(20_000):
        ex.submit(req("x", f"s{i}"), 0.0)
        ex.finish(f"s{i}", "x", True, "", None, 0.0)
    assert ex.queues == {}
    assert ex.running == {}
    assert len(ex._seen_shared) == ExecutorConfig().remember_shared_ids
    assert ex._seen == {}


def test_new_unauthenticated_source_names_are_admitted_at_a_bounded_rate() -> None:
    ex = Executor(ExecutorConfig(new_sources_per_s=10.0, new_sources_burst=3))
    outs = [ex.submit(req("1", f"s{i}"), 0.0) for i in range(5)]
    assert [acks(o)[-1][1] for o in outs] == ["executing"] * 3 + ["rejected"] * 2
    assert detail(outs[3], "1", "rejected") == (
        "too many new sources: unauthenticated source names not seen lately are admitted at "
        "10 per second (in bursts of 3)"
    )
    assert ex.refused == {"new_sources": 2}
    assert acks(ex.submit(req("2", "s0"), 0.05)) == [("2", "queued")]  # seen lately: busy
    assert acks(ex.submit(req("1", "s9"), 0.05))[-1][1] == "rejected"  # no token yet
    assert acks(ex.submit(req("1", "s8"), 0.15))[-1][1] == "executing"  # refilled
    ex.trust(["t"])
    assert acks(ex.submit(req("1", "t"), 0.15))[-1][1] == "executing"  # trusted: exempt
    assert ex.familiar("s8")
    assert ex.familiar("t")
    assert not ex.familiar("s9")


def test_a_source_seen_lately_is_not_new_when_it_comes_back() -> None:
    ex = Executor(ExecutorConfig(new_sources_per_s=0.001, new_sources_burst=1))
    ex.submit(req("1", "a"), 0.0)
    ex.finish("a", "1", True, "", None, 0.0)
    assert acks(ex.submit(req("1", "b"), 1.0))[-1][1] == "rejected"
    assert acks(ex.submit(req("2", "a"), 2.0))[-1][1] == "executing"  # a was seen lately


def test_rtl_and_land_are_never_refused_for_arbitration() -> None:
    ex = Executor()
    ex.submit(req("m", "op", "motion", priority=200), 0.0)
    out = ex.submit(req("r", "vision", "motion", priority=0, name="rtl"), 0.1)
    assert acks(out) == [("m", "superseded"), ("r", "queued"), ("r", "executing")]
    assert ex.holder(0.2).source == "vision"  # type: ignore[union-attr]
    out = ex.submit(req("l", "ndvi", "motion", priority=0, name="land"), 0.3)
    assert acks(out) == [("r", "superseded"), ("l", "queued"), ("l", "executing")]
    assert acks(ex.submit(req("h", "x", "motion", name="hold"), 0.4)) == [("h", "rejected")]


# --- cancel_all, source_gone -------------------------------------------------------------


def test_cancel_all_ends_every_running_and_queued_command_once() -> None:
    ex = Executor()
    submit_all(ex, req("1", "a"), req("2", "a"), req("1", "b", "motion"))
    out = ex.cancel_all("failed", "autopilot link lost")
    assert sorted(acks(out)) == [("1", "failed"), ("1", "failed"), ("2", "failed")]
    assert sorted(cancels(out)) == ["1", "1"]
    assert all(e.detail == "autopilot link lost" for e in out if isinstance(e, AckOut))
    assert ex.pending() == []
    assert ex.cancel_all("failed", "again") == []


def test_cancel_all_motion_only_keeps_plain_commands() -> None:
    ex = Executor()
    submit_all(ex, req("m", "a", "motion"), req("p", "a"), req("s", "a", "setpoint"),
               req("q", "b"))  # fmt: skip
    out = ex.cancel_all("failed", "stop", motion_only=True)
    assert sorted(acks(out)) == [("m", "failed"), ("s", "failed")]
    assert {r.id for r in ex.pending()} == {"p", "q"}
    assert starts(ex.tick(1.0)) == ["p"]  # the plain command left behind starts


def test_source_gone_reports_the_holder_only() -> None:
    ex = Executor(ExecutorConfig(lease_s=3.0))
    submit_all(ex, req("m", "vision", "motion"), req("p", "other", "plain"))
    assert ex.source_gone("other", 1.0) == []
    assert ex.source_gone("nobody", 1.0) == []
    out = ex.source_gone("vision", 1.0)
    assert out[-1] == ControllerLost("vision", "vision holding motion control went offline")
    assert [e for e in out if isinstance(e, ControllerLost)] == out[-1:]
    assert ex.holder(1.0) is None
    assert ex.source_gone("vision", 1.1) == []  # once


def test_source_gone_after_the_lease_lapsed_is_a_loss_of_the_commander() -> None:
    ex = Executor(ExecutorConfig(lease_s=3.0))
    ex.submit(req("m", "vision", "motion"), 0.0)
    ex.finish("vision", "m", True, "", None, 1.0)
    assert ex.holder(5.0) is None
    assert ex.commander == "vision"
    (lost,) = ex.source_gone("vision", 5.0)
    assert lost == ControllerLost(
        "vision", "vision, in control since its last motion command, went offline", leased=False
    )
    assert ex.source_gone("vision", 5.1) == []  # once


def test_the_commander_changes_when_another_source_takes_control() -> None:
    ex = Executor(ExecutorConfig(lease_s=3.0))
    ex.submit(req("m", "vision", "motion"), 0.0)
    ex.finish("vision", "m", True, "", None, 1.0)
    ex.submit(req("n", "operator", "motion"), 5.0)  # after vision's lease: any priority
    ex.finish("operator", "n", True, "", None, 6.0)
    assert ex.commander == "operator"
    assert ex.source_gone("vision", 10.0) == []
    assert [type(e) for e in ex.source_gone("operator", 10.0)] == [ControllerLost]


def test_source_gone_ends_the_lost_holders_motion() -> None:
    """The controller vanished: its running and queued motion must not go on flying."""
    ex = Executor()
    submit_all(ex, req("m1", "vision", "motion"), req("m2", "vision", "setpoint"),
               req("p", "vision", "plain"))  # fmt: skip
    out = ex.source_gone("vision", 1.0)
    assert isinstance(out[-1], ControllerLost)
    assert cancels(out) == ["m1"]
    assert sorted(acks(out)) == [("m1", "failed"), ("m2", "failed"), ("p", "executing")]
    assert "offline" in detail(out, "m1", "failed")
    assert starts(out) == ["p"]


# --- properties --------------------------------------------------------------------------

SOURCES = ("a", "b")


@dataclass(frozen=True)
class Submit:
    dt: float
    source: str
    id: str
    kind: Kind
    priority: int
    ttl: float | None


@dataclass(frozen=True)
class Finish:
    dt: float
    source: str
    ok: bool
    stale: bool  # finish an id that is not the running one


@dataclass(frozen=True)
class Tick:
    dt: float


@dataclass(frozen=True)
class CancelAll:
    dt: float
    motion_only: bool


@dataclass(frozen=True)
class Gone:
    dt: float
    source: str


dts = st.sampled_from([0.0, 0.0, 0.1, 0.5, 1.0, 2.9, 3.0, 4.0])
ops = st.one_of(
    st.builds(
        Submit,
        dts,
        st.sampled_from(SOURCES),
        st.sampled_from("12345"),
        st.sampled_from(["plain", "motion", "setpoint"]),
        st.integers(0, 3),
        st.none() | st.sampled_from([0.0, 0.5, 1.0, 3.0, 10.0]),
    ),
    st.builds(Finish, dts, st.sampled_from(SOURCES), st.booleans(), st.booleans()),
    st.builds(Tick, dts),
    st.builds(CancelAll, dts, st.booleans()),
    st.builds(Gone, dts, st.sampled_from(SOURCES)),
)


class Checker:
    """Replays an executor run and checks every effect against the contract."""

    def __init__(self) -> None:
        self.ex = Executor(ExecutorConfig(lease_s=3.0, max_queue=4))
        self.now = 0.0
        self.history: dict[tuple[str, str], list[str]] = defaultdict(list)
        self.submitted: dict[str, list[str]] = defaultdict(list)  # accepted, in order
        self.started: dict[str, list[str]] = defaultdict(list)
        self.running: dict[str, str] = {}
        self.requests: dict[tuple[str, str], Request] = {}

    def apply(self, op: Any) -> None:
        self.now += op.dt
        ex, now = self.ex, self.now
        if isinstance(op, Submit):
            key = (op.source, op.id)
            r = req(op.id, op.source, op.kind, op.priority,
                    None if op.ttl is None else now + op.ttl)  # fmt: skip
            out = ex.submit(r, now)
            if key in self.requests:
                assert out == [], "a duplicate (source, id) must be ignored"
                return
            self.requests[key] = r
            assert out, "a new command gets at least one ack"
            if any(isinstance(e, AckOut) and e.request is r and e.status == "queued"
                   for e in out):  # fmt: skip
                self.submitted[op.source].append(op.id)
        elif isinstance(op, Finish):
            running = ex.running.get(op.source)
            rid = "zz" if op.stale or running is None else running.id
            out = ex.finish(op.source, rid, op.ok, "", None, now)
            if op.stale or running is None:
                assert out == []
        elif isinstance(op, Tick):
            out = ex.tick(now)
        elif isinstance(op, CancelAll):
            out = ex.cancel_all("failed", "cancelled", motion_only=op.motion_only)
        else:
            out = ex.source_gone(op.source, now)
        self.check(out)

    def check(self, out: list[Effect]) -> None:
        for eff in out:
            if isinstance(eff, AckOut):
                key = (eff.request.source, eff.request.id)
                seen = self.history[key]
                assert not (set(seen) & TERMINAL), f"{key}: {eff.status} after {seen}"
                if eff.status == "executing":
                    assert seen == ["queued"], f"{key}: executing after {seen}"
                if eff.status in TERMINAL and self.running.get(key[0]) == key[1]:
                    del self.running[key[0]]
                seen.append(eff.status)
            elif isinstance(eff, Start):
                r = eff.request
                assert self.history[(r.source, r.id)] == ["queued", "executing"]
                assert r.expires_at is None or r.expires_at > self.now, "started expired"
                assert r.source not in self.running, f"two running for {r.source}"
                self.running[r.source] = r.id
                self.started[r.source].append(r.id)
                motion = [s for s, i in self.running.items()
                          if self.requests[(s, i)].motion]  # fmt: skip
                assert len(motion) <= 1, f"motion running for {motion} at once"
            elif isinstance(eff, Cancel):
                r = eff.request
                assert self.running.get(r.source) == r.id, "cancel of a command not running"
        assert {(r.source, r.id) for r in self.ex.pending()} == {
            k for k, h in self.history.items() if h and h[-1] not in TERMINAL
        }, "pending() must be exactly the commands that still owe a terminal ack"

    def finish_all(self) -> None:
        self.check(self.ex.cancel_all("failed", "end of test"))
        for key, seen in self.history.items():
            assert len([s for s in seen if s in TERMINAL]) == 1, f"{key}: {seen}"
        for key in self.requests:
            assert self.history[key], f"{key} was never answered"
        for source, started in self.started.items():
            order = self.submitted[source]
            assert started == [i for i in order if i in started], (source, started, order)


@settings(max_examples=400, deadline=None)
@given(st.lists(ops, max_size=60))
def test_every_interleaving_keeps_the_contract(steps: list[Any]) -> None:
    checker = Checker()
    for op in steps:
        checker.apply(op)
    checker.finish_all()
