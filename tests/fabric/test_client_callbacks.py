"""A user's callback that raises, on zenoh's threads: logged once with its context, counted,
and the subscription (and every other) goes on."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator

import pytest
import zenoh

from fabric import keys, messages
from fabric.client import Client, GuardedCallback
from fabric.messages import Ack, Position, Telemetry
from fabric.session import Profile, open_session

SAMPLES = 20


@pytest.fixture
def zs() -> Iterator[zenoh.Session]:
    with open_session(Profile(mode="peer", multicast=False)) as session:
        yield session


class Broken:
    """A callback with a bug; it counts its calls (each raises)."""

    def __init__(self) -> None:
        self.calls = 0
        self.all_in = threading.Event()

    def __call__(self, _vehicle: str, _topic: str, _sample: Telemetry) -> None:
        self.calls += 1
        if self.calls == SAMPLES:
            self.all_in.set()
        raise ValueError("a bug in the user's code")


def test_a_raising_telemetry_callback_is_logged_once(
    zs: zenoh.Session, caplog: pytest.LogCaptureFixture
) -> None:
    client = Client(zs, "watcher")
    seen: list[float] = []
    done = threading.Event()

    def good(_vehicle: str, _topic: str, sample: Telemetry) -> None:
        assert isinstance(sample, Position)
        seen.append(sample.alt_rel_m)
        if len(seen) == SAMPLES:
            done.set()

    broken = Broken()
    client.subscribe_telemetry("1", "position", broken)
    client.subscribe_telemetry("*", "position", good)
    with caplog.at_level(logging.ERROR, logger="fabric.client"):
        for i in range(SAMPLES):
            zs.put(keys.telemetry("1", "position"), messages.encode(Position(alt_rel_m=i)))
        assert done.wait(10)
        assert broken.all_in.wait(10)
    records = [r for r in caplog.records if r.name == "fabric.client"]
    assert len(records) == 1
    text = records[0].getMessage()
    assert "callback Broken on uav/1/telemetry/position raised; logged once" in text
    assert records[0].exc_info is not None
    assert seen == [float(i) for i in range(SAMPLES)]
    client.close()


def test_a_raising_done_callback_counts_and_the_others_still_run(
    caplog: pytest.LogCaptureFixture,
) -> None:
    def failing(_ack: Ack) -> None:
        raise RuntimeError("boom")

    guarded = GuardedCallback(failing, "the ack of rtl 1 from vehicle 1")
    with caplog.at_level(logging.ERROR, logger="fabric.client"):
        for _ in range(3):
            guarded(Ack(id="1", command="rtl", status="done"))
    assert guarded.errors == 3
    assert len(caplog.records) == 1
    assert "test_a_raising_done_callback_counts_and_the_others_still_run.<locals>.failing" in (
        caplog.records[0].getMessage()
    )
