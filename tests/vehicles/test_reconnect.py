"""The autopilot link's reconnect policy: backoff, and a log line for what it sees, not one
per attempt; and the vehicle agent on a one-client port that another client holds."""

from __future__ import annotations

import re
import socket

import pytest
from support import UAV, Proc

from vehicles.agent.reconnect import AT_ONCE_S, MAX_BACKOFF_S, REMIND_S, Reconnect

EP = "tcp:127.0.0.1:5760"


def _busy_port(policy: Reconnect, now: float) -> str | None:
    """One attempt on a port whose one client is someone else: opened, closed at once."""
    policy.opened(now)
    return policy.closed("connection closed by the autopilot", now + 0.01)


def test_a_port_that_closes_at_once_is_said_once_and_backs_off() -> None:
    policy = Reconnect(EP)
    now, lines, delays = 0.0, [], []
    for _ in range(12):
        lines.append(_busy_port(policy, now))
        delays.append(round(policy.retry_at - (now + 0.01), 6))
        now = policy.retry_at
    said = [line for line in lines if line]
    assert len(said) == 1
    assert (
        "closed the connection at once: is another client on this port? SITL ports take one "
        "client" in said[0]
    )
    assert delays == sorted(delays)
    assert delays[0] == pytest.approx(0.5)
    assert delays[-1] == MAX_BACKOFF_S


def test_a_lasting_failure_is_recalled_with_its_count() -> None:
    policy = Reconnect(EP)
    assert policy.refused("[Errno 111] Connection refused", 0.0)
    now, reminders = 0.0, []
    while now < 2.5 * REMIND_S:
        now = policy.retry_at
        if line := policy.refused("[Errno 111] Connection refused", now):
            reminders.append(line)
    assert len(reminders) == 2
    assert re.match(r"still: cannot open the autopilot link .* \(\d+ more attempts; retrying "
                    r"every 5 s\)", reminders[0])  # fmt: skip


def test_a_healthy_link_that_drops_starts_over_and_its_return_is_said() -> None:
    policy = Reconnect(EP)
    assert _busy_port(policy, 0.0)
    policy.opened(policy.retry_at)
    assert policy.heard(policy.retry_at + 0.1) == f"autopilot link {EP} is up again"
    assert policy.failures == 0
    policy.heard(10.0)  # nothing to say while it works
    line = policy.closed("[Errno 104] Connection reset by peer", 100.0)
    assert line is not None
    assert "dropped: [Errno 104] Connection reset by peer" in line
    assert policy.retry_at == pytest.approx(100.5)


def test_a_first_connection_that_works_says_nothing() -> None:
    policy = Reconnect(EP)
    policy.opened(0.0)
    assert policy.heard(0.2) is None


def test_a_link_closed_late_without_a_byte_is_not_called_busy() -> None:
    policy = Reconnect(EP)
    policy.opened(0.0)
    line = policy.closed("connection closed by the autopilot", AT_ONCE_S + 1.0)
    assert line is not None
    assert "closed before anything was heard" in line


@pytest.mark.integration
def test_the_agent_waits_for_a_busy_port_and_says_ready_once_it_is_its_own(router: str) -> None:
    sim = Proc([*UAV, "sim", "--count", "1", "--base-port", "0", "--speedup", "5"])
    vehicle = None
    try:
        sim.wait_for("^ready")
        host, port = sim.wait_for(r"^vehicle 1 sysid 1 tcp:(\S+):(\d+)").groups()
        other = socket.create_connection((host, int(port)))  # the port's one client
        vehicle = Proc([*UAV, "vehicle", "--id", "1", "--autopilot", f"tcp:{host}:{port}",
                        "--connect", router, "--no-multicast"])  # fmt: skip
        vehicle.wait_for("vehicle 1 online in fleet default: waiting for its autopilot")
        vehicle.wait_for("closed the connection at once: is another client on this port")
        sim.wait_for_count("busy: refusing", 3)  # refused again and again: said once
        said = [ln for ln in vehicle.lines if "closed the connection at once" in ln]
        assert len(said) == 1, vehicle.lines
        assert not any(" ready " in ln for ln in vehicle.lines), vehicle.lines
        other.close()
        vehicle.wait_for(r"^vehicle 1 ready in fleet default: autopilot tcp:", 30)
        vehicle.wait_for("is up again")
    finally:
        if vehicle is not None:
            vehicle.stop()
        sim.stop()
