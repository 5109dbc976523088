"""`uav send` and `uav telemetry` against a live fleet: an offline vehicle fails at once
naming those online, progress as the acks arrive, and a fleet RTL from 10 m that the
default timeout waits for."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from live import LiveFleet, live_fleet

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def live() -> Iterator[LiveFleet]:
    with live_fleet(2, speedup="10") as running:
        yield running


def test_a_command_to_an_offline_vehicle_names_those_online(live: LiveFleet) -> None:
    done = live.uav("send", "9", "arm", timeout_s=30)
    assert done.returncode == 3, done.stderr
    assert done.stderr == "uav: error: vehicle 9 is not online (online: 1, 2)\n"
    assert done.stdout == ""


def test_telemetry_of_an_offline_vehicle_says_so(live: LiveFleet) -> None:
    done = live.uav("telemetry", "9", "--count", "1", "--timeout", "3", timeout_s=30)
    assert done.returncode == 3
    assert done.stderr == "uav: error: vehicle 9 is not online (online: 1, 2)\n"


def test_a_fleet_rtl_from_10_m_waits_for_every_landing(live: LiveFleet) -> None:
    up = live.uav("send", "*", "takeoff", "alt_m=10")
    assert up.returncode == 0, up.stderr
    said = up.stderr.splitlines()
    for vid in live.ids:  # each status change, then where it is against the goal
        mine = [line for line in said if line.startswith(f"{vid}: ")]
        changes = [line.split()[1] for line in mine if line.split()[2:3] == ["takeoff"]]
        assert changes[-1:] == ["executing"], said  # "queued" only if it waited
        assert any(f"{vid}: takeoff executing" in line and " m of 10 m (" in line
                   for line in mine), said  # fmt: skip
    rtl = live.uav("send", "*", "rtl", "--wait", "--json")
    assert rtl.returncode == 0, rtl.stderr
    acks = [json.loads(line) for line in rtl.stdout.splitlines()]
    assert [(a["vehicle"], a["status"]) for a in acks] == [("1", "done"), ("2", "done")]
    assert all(a["result"]["landed"] and not a["result"]["armed"] for a in acks)
