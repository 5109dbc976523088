"""Acks for the states that lasted: the coalescing rule by table, then in the core
against the sim core (every command still gets exactly one terminal ack)."""

from __future__ import annotations

import pytest
from pairing import Pair

from vehicles.agent.acks import coalesce

TERMINAL = {"done", "rejected", "failed", "expired", "superseded"}


def ident(eff: tuple[str, str, str] | str) -> tuple[str, str] | None:
    """Table effects: (source, id, status) acks, and plain strings for anything else."""
    return (eff[0], eff[1]) if isinstance(eff, tuple) else None


@pytest.mark.parametrize(
    ("turn", "published"),
    [
        # arrives and starts in one turn: no separate queued
        ([("a", "1", "queued"), "start", ("a", "1", "executing")],
         ["start", ("a", "1", "executing")]),
        # arrives, starts and completes in one turn: the terminal ack alone
        ([("a", "1", "queued"), ("a", "1", "executing"), "mav", ("a", "1", "done")],
         ["mav", ("a", "1", "done")]),
        # refused on arrival: its one ack
        ([("a", "1", "rejected")], [("a", "1", "rejected")]),
        # waits in its queue behind another: still queued
        ([("a", "2", "queued")], [("a", "2", "queued")]),
        # one command's done starts the next: both kept, each its own last state
        ([("a", "1", "done"), ("a", "2", "executing"), "mav"],
         [("a", "1", "done"), ("a", "2", "executing"), "mav"]),
        # two sources, same id: two commands
        ([("a", "1", "queued"), ("b", "1", "queued"), ("a", "1", "executing")],
         [("b", "1", "queued"), ("a", "1", "executing")]),
        # superseded while queued, in the turn its successor arrives
        ([("a", "1", "queued"), ("a", "1", "superseded"), ("a", "2", "queued"),
          ("a", "2", "executing")], [("a", "1", "superseded"), ("a", "2", "executing")]),
        ([], []),
    ],
)  # fmt: skip
def test_only_the_last_ack_of_a_command_in_a_turn_is_published(
    turn: list[tuple[str, str, str] | str], published: list[tuple[str, str, str] | str]
) -> None:
    assert coalesce(turn, ident) == published


def test_a_terminal_ack_is_never_dropped() -> None:
    turn: list[tuple[str, str, str] | str] = [
        (src, cid, status)
        for src in ("a", "b")
        for cid in ("1", "2", "3")
        for status in ("queued", "executing", "done")
    ]
    kept = coalesce(turn, ident)
    assert [e for e in kept if isinstance(e, tuple) and e[2] in TERMINAL] == [
        e for e in turn if isinstance(e, tuple) and e[2] in TERMINAL
    ]
    assert len(kept) == 6


def test_in_the_core_a_query_gets_its_terminal_ack_alone() -> None:
    pair = Pair()
    pair.run(1.0)
    pair.send("get_position", id="q1")
    pair.run(0.2)
    assert pair.statuses("q1") == ["done"]


def test_in_the_core_a_command_that_runs_a_while_shows_executing() -> None:
    pair = Pair()
    pair.airborne(5.0)
    pair.send("move_by", {"forward_m": 20.0}, id="g1")
    pair.run(0.5)
    assert pair.statuses("g1") == ["executing"]
    pair.wait_terminal("g1", 60)
    assert pair.statuses("g1") == ["executing", "done"]


def test_in_the_core_a_command_waiting_behind_another_shows_queued() -> None:
    pair = Pair()
    pair.airborne(5.0)
    pair.send("move_by", {"forward_m": 20.0}, id="g1")
    pair.send("set_servo", {"channel": 9, "pwm": 1500}, id="g2")  # behind it, one at a time
    pair.run(0.5)
    assert pair.statuses("g2") == ["queued"]
    pair.wait_terminal("g2", 120)
    assert pair.statuses("g2") == ["queued", "executing", "done"]
    assert pair.statuses("g1") == ["executing", "done"]
