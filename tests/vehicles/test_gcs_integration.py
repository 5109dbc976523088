"""Ground stations and the vehicle agent, as real processes: `uav sim`, `uav vehicle
--gcs`, a router, and a pymavlink ground station."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from support import UAV, Proc, free_port

from fabric.client import Client
from fabric.session import open_session
from tests.vehicles.gcs_client import Gcs, fly_beside_fabric_commands
from tests.vehicles.test_agent_integration import profile, start_sim, wait_status
from vehicles.mavlink import CopterMode

pytestmark = pytest.mark.integration


def start_agent(router: str, autopilot: str, *gcs: str) -> Proc:
    argv = [*UAV, "vehicle", "--id", "1", "--autopilot", autopilot, "--connect", router,
            "--no-multicast"]  # fmt: skip
    for ep in gcs:
        argv += ["--gcs", ep]
    proc = Proc(argv)
    proc.wait_for("ready")
    return proc


@pytest.fixture
def sim() -> Iterator[tuple[Proc, int]]:
    base = free_port()
    proc, _ = start_sim(1, base)
    try:
        yield proc, base
    finally:
        proc.stop()


@pytest.mark.parametrize("kind", ["udpout", "tcp"])
def test_a_ground_station_through_the_agent_flies_beside_fabric_commands(
    router: str, sim: tuple[Proc, int], kind: str
) -> None:
    _, base = sim
    port = free_port()
    ep = f"udpout:127.0.0.1:{port}" if kind == "udpout" else f"tcp:127.0.0.1:{port}"
    gcs_url = f"udpin:127.0.0.1:{port}" if kind == "udpout" else f"tcp:127.0.0.1:{port}"
    agent = start_agent(router, f"tcp:127.0.0.1:{base}", ep)
    gcs = Gcs(gcs_url)
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "agent")
            wait_status(client, "1", lambda s: s.link == "ok", 30)
            gcs.until(lambda _m: 1 in gcs.systems, 20, "the autopilot's heartbeat")
            fly_beside_fabric_commands(gcs, client, "GCS flying")
        assert gcs.duplicates == 0
    finally:
        gcs.close()
        agent.stop()


def test_a_killed_agent_leaves_the_ground_station_on_telem2_in_control(
    router: str, sim: tuple[Proc, int]
) -> None:
    _, base = sim
    agent = start_agent(router, f"tcp:127.0.0.1:{base}")
    gcs = Gcs(f"tcp:127.0.0.1:{base + 2}")  # the autopilot's own second link (TELEM2)
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "agent")
            wait_status(client, "1", lambda s: s.link == "ok", 30)
            assert client.send("1", "takeoff", {"alt_m": 5}).wait(60).status == "done"
        agent.kill()
        gcs.until(lambda _m: 1 in gcs.systems, 20, "the autopilot's heartbeat")
        gcs.mode(1, CopterMode.LOITER)
        gcs.land(1)
    finally:
        gcs.close()
        agent.stop()
