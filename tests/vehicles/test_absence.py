"""Liveliness losses and returns (``vehicles.agent.absence``), on a fake clock."""

from __future__ import annotations

from vehicles.agent.absence import GONE, SILENT, Absences


def test_a_loss_counts_after_the_grace_unless_the_token_is_back() -> None:
    a = Absences(grace_s=5.0)
    assert not a.lost("x", 0.0)
    assert not a.lost("y", 1.0)
    a.back("y", 2.0, in_charge=False)
    assert a.next_deadline() == 5.0
    assert a.due(4.9) == []
    assert a.due(5.0) == [("x", GONE)]
    assert a.next_deadline() is None


def test_without_a_grace_a_loss_counts_at_once() -> None:
    assert Absences(grace_s=0.0).lost("x", 0.0)


def test_the_one_in_charge_back_must_send_a_command_within_the_grace() -> None:
    a = Absences(grace_s=5.0)
    a.lost("ctl", 0.0)
    a.back("ctl", 1.0, in_charge=True)
    assert a.due(5.9) == []
    assert a.due(6.0) == [("ctl", SILENT)]
    a.lost("ctl", 10.0)
    a.back("ctl", 11.0, in_charge=True)
    a.heard("ctl")  # a re-send of what it had in flight: the same process
    assert a.due(20.0) == []


def test_a_second_loss_on_probation_starts_the_grace_again() -> None:
    a = Absences(grace_s=5.0)
    a.lost("ctl", 0.0)
    a.back("ctl", 1.0, in_charge=True)
    a.lost("ctl", 2.0)
    assert a.due(6.0) == []
    assert a.due(7.0) == [("ctl", GONE)]
