"""The asyncio client flies a `uav sim` copter through a `uav vehicle` agent: arm, takeoff,
goto, land; a refused command raises with the ack's reason; telemetry as async iterators."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import pytest
from live import LiveFleet, live_fleet

from fabric.aio import (
    ArgumentsError,
    CommandRejectedError,
    NotOnlineError,
    connect,
)
from fabric.messages import Position

pytestmark = pytest.mark.integration
M_PER_DEG = 111_194.9


@pytest.fixture(scope="module")
def live() -> Iterator[LiveFleet]:
    with live_fleet(1, speedup="10") as running:
        yield running


async def _fly(router: str) -> None:
    async with connect(router, source="script") as fleet:
        assert await fleet.vehicles() == ["1"]
        v = fleet.vehicle("1")
        armed = await v.arm()
        assert armed is not None
        assert armed["armed"]
        up = await v.takeoff(alt_m=10)
        assert up is not None
        assert up["alt_rel_m"] > 9
        async with v.position() as positions:
            here = await anext(positions)
        assert isinstance(here, Position)
        north = here.lat_deg + 15 / M_PER_DEG
        with pytest.raises(CommandRejectedError) as refused:
            await v.goto(lat_deg=north, lon_deg=here.lon_deg, alt_m=200)  # above the ceiling
        assert refused.value.status == "rejected"
        assert "above the ceiling of 120 m" in refused.value.reason
        assert refused.value.ack.command == "goto"
        with pytest.raises(ArgumentsError, match=r"\$\.args\.alt_m"):
            await v.goto(lat_deg=north, lon_deg=here.lon_deg, alt_m=5000)  # not even sent
        there = await v.goto(lat_deg=north, lon_deg=here.lon_deg, alt_m=10)
        assert there is not None
        assert there["north_m"] == pytest.approx(15, abs=1.5)
        everywhere = await fleet.get_position()  # a fleet-wide command
        assert set(everywhere) == {"1"}
        landed = await v.land()
        assert landed is not None
        assert landed["landed"]
        assert not landed["armed"]
        with pytest.raises(NotOnlineError, match=r"^vehicle 9 is not online \(online: 1\)$"):
            await fleet.vehicle("9").arm()


def test_the_asyncio_client_flies_a_sim_copter(live: LiveFleet) -> None:
    asyncio.run(_fly(live.router))


async def _watch(router: str) -> None:
    async with connect(router, source="watcher") as fleet:
        newest = fleet.vehicle("1").position()  # queue=1: the newest sample only
        first = await anext(newest)
        async with fleet.vehicle("1").position(queue=64) as every:
            seen = [await anext(every) for _ in range(5)]  # meanwhile newest is not read
        latest = await anext(newest)
        assert latest.time_boot_s >= seen[-1].time_boot_s > first.time_boot_s
        assert newest.dropped >= 3
        newest.close()
        async for vehicle, status in fleet.telemetry("status"):
            assert vehicle == "1"
            assert status.mode
            break


def test_a_stream_keeps_the_newest_sample_and_counts_the_others(live: LiveFleet) -> None:
    asyncio.run(_watch(live.router))
