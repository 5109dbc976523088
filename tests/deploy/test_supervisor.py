"""The supervisor core under a fake clock: who starts, who restarts, when, and never
after shutdown."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fabric.supervisor import EXIT_MISSION_ENDED, Backoff, Program, Supervisor

BACKOFF = Backoff(initial_s=1.0, max_s=8.0, reset_after_s=60.0)


def _sup(*policies: str) -> Supervisor:
    progs = [Program(f"p{i}", ("true",), p) for i, p in enumerate(policies)]  # type: ignore[arg-type]
    return Supervisor(progs, BACKOFF)


def _start(sup: Supervisor, now: float) -> list[str]:
    """Start everything (the shell's first step); the names in start order."""
    names = []
    for start in sup.start_all(now):
        sup.started(start.program.name, now)
        names.append(start.program.name)
    return names


def test_everything_starts_in_order_at_once() -> None:
    sup = _sup("always", "always", "never")
    assert _start(sup, 0.0) == ["p0", "p1", "p2"]
    assert sup.next_deadline() is None
    assert not sup.finished()


def test_quick_failures_double_the_delay_up_to_the_cap() -> None:
    sup = _sup("always")
    _start(sup, 0.0)
    now, delays = 0.0, []
    for _ in range(6):
        now += 0.5  # dies half a second after each start
        due = sup.exited("p0", 1, now)
        assert due is not None
        delays.append(due - now)
        assert sup.due(due - 0.01) == []
        now = due
        assert [s.restart for s in sup.due(now)] == [len(delays)]
        sup.started("p0", now)
    assert delays == [1.0, 2.0, 4.0, 8.0, 8.0, 8.0]


def test_a_long_run_resets_the_delay() -> None:
    sup = _sup("always")
    _start(sup, 0.0)
    assert sup.exited("p0", 1, 1.0) == 2.0
    sup.due(2.0)
    sup.started("p0", 2.0)
    assert sup.exited("p0", 1, 3.0) == 5.0  # quick again: doubled
    sup.due(5.0)
    sup.started("p0", 5.0)
    assert sup.exited("p0", 1, 100.0) == 101.0  # ran 95 s: back to initial_s


@pytest.mark.parametrize(
    ("policy", "code", "restarts"),
    [
        ("always", 0, True),
        ("always", 1, True),
        ("on-failure", 0, False),
        ("on-failure", -9, True),
        ("never", 1, False),
    ],
)
def test_restart_policies(policy: str, code: int, restarts: bool) -> None:
    sup = _sup(policy)
    _start(sup, 0.0)
    assert (sup.exited("p0", code, 1.0) is not None) is restarts
    assert sup.finished() is not restarts


def test_shutdown_stops_the_last_started_first_and_restarts_nothing() -> None:
    sup = _sup("always", "always", "always")
    _start(sup, 0.0)
    sup.exited("p1", 1, 1.0)  # p1 waits for its restart
    assert sup.shutdown() == ["p2", "p0"]
    assert sup.due(100.0) == []
    assert sup.next_deadline() is None
    assert sup.exited("p0", 0, 2.0) is None
    assert not sup.finished()  # p2 still runs
    sup.exited("p2", -15, 2.0)
    assert sup.finished()


def test_names_are_unique() -> None:
    with pytest.raises(ValueError, match="unique"):
        Supervisor([Program("a", ("x",)), Program("a", ("y",))])


@given(st.lists(st.tuples(st.integers(0, 2), st.integers(-9, 3), st.floats(0, 200)), max_size=40))
def test_a_program_is_never_started_twice_or_while_running(
    events: list[tuple[int, int, float]],
) -> None:
    sup = _sup("always", "on-failure", "never")
    running = set(_start(sup, 0.0))
    now = 0.0
    for index, code, dt in events:
        now += dt
        name = f"p{index}"
        if name in running:
            running.discard(name)
            due = sup.exited(name, code, now)
            assert due is None or due >= now
        for start in sup.due(now):
            assert start.program.name not in running
            sup.started(start.program.name, now)
            running.add(start.program.name)
    assert {n for n, s in sup.states.items() if s.running} == running


# --- mission agents, and the order of a shutdown ---------------------------------------


def _mission(policy: str = "on-failure") -> Supervisor:
    prog = Program("croprow", ("uav",), policy, mission=True)  # type: ignore[arg-type]
    return Supervisor([prog], BACKOFF)


@pytest.mark.parametrize(
    ("policy", "code", "restarts"),
    [
        ("on-failure", 0, False),  # the mission was flown
        ("on-failure", EXIT_MISSION_ENDED, False),  # it ended early, safely
        ("on-failure", 1, True),  # a failure: back, to wait for a start
        ("on-failure", -9, True),  # killed in flight: likewise
        ("never", -9, False),
    ],
)
def test_a_mission_agent_whose_mission_ended_is_never_restarted(
    policy: str, code: int, restarts: bool
) -> None:
    sup = _mission(policy)
    _start(sup, 0.0)
    assert (sup.exited("croprow", code, 1.0) is not None) is restarts


def test_a_mission_agent_must_not_be_restarted_always() -> None:
    with pytest.raises(ValueError, match="croprow: a mission agent must not be restarted always"):
        _mission("always")


def test_a_restart_is_numbered_for_the_program_to_know() -> None:
    sup = _mission()
    assert [s.restart for s in sup.start_all(0.0)] == [0]
    sup.started("croprow", 0.0)
    when = sup.exited("croprow", -9, 1.0)
    assert when is not None
    assert [s.restart for s in sup.due(when)] == [1]


def test_the_vehicle_agent_is_stopped_after_every_agent_has_exited() -> None:
    progs = [Program("vehicle", ("v",), stop_last=True), Program("croprow", ("c",), "never",
             mission=True), Program("ndvi", ("n",))]  # fmt: skip
    sup = Supervisor(progs, BACKOFF)
    _start(sup, 0.0)
    assert sup.shutdown() == ["ndvi", "croprow"]
    assert sup.to_stop() == []  # told once
    sup.exited("ndvi", 0, 1.0)
    assert sup.to_stop() == []  # croprow still hands over
    sup.exited("croprow", 3, 2.0)
    assert sup.to_stop() == ["vehicle"]
    assert sup.to_stop() == []
    sup.exited("vehicle", 0, 3.0)
    assert sup.finished()


def test_with_no_agent_running_the_vehicle_agent_is_stopped_at_once() -> None:
    sup = Supervisor([Program("vehicle", ("v",), stop_last=True), Program("x", ("x",), "never")])
    _start(sup, 0.0)
    sup.exited("x", 0, 1.0)
    assert sup.shutdown() == ["vehicle"]
