"""A mission agent's process side (agents/lifecycle.py) against fakes: `--start now` holds
on the first run only, and the handover's outcome as the stopping agent sees it."""

from __future__ import annotations

import argparse
from typing import Any

import pytest

from agents import lifecycle
from fabric.messages import Ack, Status


class FakeHandle:
    def __init__(self, acks: list[Ack]) -> None:
        self.acks = [a for a in acks if not a.terminal]
        self.ack = next((a for a in acks if a.terminal), None)


class FakeRuntime:
    name, vehicle = "croprow-1", "1"

    def __init__(self, status: Status | None, acks: list[Ack]) -> None:
        self.status = status
        self.sent: list[str] = []
        self.client = self
        self._acks = acks

    def snapshot(self) -> tuple[None, Status | None]:
        return None, self.status

    def send(self, _vehicle: str, name: str, _args: dict[str, Any]) -> FakeHandle:
        self.sent.append(name)
        return FakeHandle(self._acks)


FLYING = Status(link="ok", landed=False, armed=True, mode="GUIDED", controller="croprow-1")


def ack(status: str, detail: str = "") -> Ack:
    return Ack(id="x", command="rtl", status=status, detail=detail)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("status", "acks", "ok", "says"),
    [
        (FLYING, [ack("queued"), ack("executing")], True, "handed over: RTL under way"),
        (Status(link="ok", landed=False, armed=True, mode="RTL"), [ack("queued")], True,
         "handed over"),
        (Status(link="ok", landed=True, armed=False), [], True, "nothing to hand over"),
        (FLYING, [ack("rejected", "autopilot link lost")], False, "rtl rejected: autopilot"),
        (Status(link="ok", landed=False, armed=True, mode="GUIDED", controller="operator"),
         [ack("rejected", "held by operator")], True, "operator is in control"),
        (FLYING, [ack("queued")], False, "controller-loss rule takes over"),
    ],
)  # fmt: skip
def test_the_handover_outcome(
    status: Status, acks: list[Ack], ok: bool, says: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(lifecycle, "HANDOVER_S", 0.1)
    rt = FakeRuntime(status, acks)
    got_ok, how = lifecycle.hand_over(rt)  # type: ignore[arg-type]
    assert (got_ok, says in how) == (ok, True), how
    assert rt.sent == ([] if status.landed and not status.armed else ["rtl"])


def test_no_rtl_is_sent_when_the_missions_own_rtl_flies_on() -> None:
    rt = FakeRuntime(FLYING, [])
    assert lifecycle.hand_over(rt, send=False) == (True, "its RTL flies on as the vehicle's own")  # type: ignore[arg-type]
    assert rt.sent == []


@pytest.mark.parametrize(
    ("start", "restart", "now"),
    [("now", None, True), ("now", "0", True), ("now", "1", False), ("now", "x", False),
     ("command", None, False)],
)  # fmt: skip
def test_start_now_holds_on_the_first_run_only(
    start: str, restart: str | None, now: bool, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    if restart is None:
        monkeypatch.delenv("UAV_RESTART", raising=False)
    else:
        monkeypatch.setenv("UAV_RESTART", restart)
    assert lifecycle.start_now(argparse.Namespace(start=start), "croprow-1") is now
    if start == "now" and not now:
        assert "--start now applies to the first run only" in capsys.readouterr().out
