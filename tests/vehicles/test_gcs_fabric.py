"""Ground stations through the fabric, as real processes: `uav router`, `uav sim`,
`uav vehicle` (its MAVLink on uav/<id>/mavlink/*) and `uav gcs`, with a pymavlink ground
station on `uav gcs`'s one port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from support import UAV, Proc, free_port, run_uav

from fabric.client import Client
from fabric.session import open_session
from tests.vehicles.gcs_client import Gcs, fly_beside_fabric_commands
from tests.vehicles.test_agent_integration import profile, start_sim, wait_status
from vehicles.sim.paramtable import PARAMS

pytestmark = pytest.mark.integration


def start_agents(router: str, autopilots: list[str], *extra: str) -> list[Proc]:
    agents = [Proc([*UAV, "vehicle", "--id", str(i + 1), "--autopilot", ap, "--connect", router,
                    "--no-multicast", *extra]) for i, ap in enumerate(autopilots)]  # fmt: skip
    for agent in agents:
        agent.wait_for("ready")
    return agents


def start_gcs(router: str, *extra: str) -> tuple[Proc, int]:
    port = free_port()
    proc = Proc([*UAV, "gcs", "--listen", f"udp:127.0.0.1:{port}", "--connect", router,
                 "--no-multicast", *extra])  # fmt: skip
    proc.wait_for("gcs ready")
    return proc, port


@pytest.fixture
def fleet_of(router: str) -> Iterator[list[Proc]]:
    procs: list[Proc] = []
    try:
        yield procs
    finally:
        for proc in reversed(procs):
            proc.stop()


def test_a_ground_station_through_uav_gcs_flies_beside_fabric_commands(
    router: str, fleet_of: list[Proc]
) -> None:
    sim, autopilots = start_sim(1)
    fleet_of.append(sim)
    fleet_of += start_agents(router, autopilots, "--mavlink-fabric", "control")
    bridge, port = start_gcs(router, "--vehicles", "1")
    fleet_of.append(bridge)
    gcs = Gcs(f"udpout:127.0.0.1:{port}")
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "agent")
            wait_status(client, "1", lambda s: s.link == "ok", 30)
            gcs.until(lambda _m: 1 in gcs.systems, 20, "the autopilot's heartbeat")
            params = gcs.load_params(1)
            assert set(params) == {name for name, _, _ in PARAMS}
            fly_beside_fabric_commands(gcs, client, "GCS over the fabric")
        assert gcs.duplicates == 0
    finally:
        gcs.close()


def test_three_vehicles_through_one_uav_gcs_port_each_with_its_own_system_id(
    router: str, fleet_of: list[Proc]
) -> None:
    sim, autopilots = start_sim(3)
    fleet_of.append(sim)
    fleet_of += start_agents(router, autopilots)  # read-only: the open setup's default
    bridge, port = start_gcs(router)  # the vehicles found by their presence
    fleet_of.append(bridge)
    gcs = Gcs(f"udpout:127.0.0.1:{port}")
    try:
        gcs.until(lambda _m: gcs.systems == {1, 2, 3}, 30, "three autopilots")
        for vid in ("1", "2", "3"):
            bridge.wait_for(f"vehicle {vid} is MAVLink system {vid}")
        seen = {sysid: 0 for sysid in (1, 2, 3)}
        while min(seen.values()) < 3:  # a few seconds of all three streams
            msg = gcs.until(lambda m: m is not None and m.get_type() == "HEARTBEAT", 10, "beats")
            seen[msg.get_srcSystem()] = seen.get(msg.get_srcSystem(), 0) + 1
        assert gcs.duplicates == 0
        assert set(seen) == {1, 2, 3}
    finally:
        gcs.close()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--listen", "bogus"], "bad ground-station endpoint 'bogus'"),
        (["--vehicles", "A"], "invalid vehicle id 'A'"),
    ],
)
def test_uav_gcs_refuses_bad_flags_in_one_line(args: list[str], says: str) -> None:
    done = run_uav("gcs", *args, "--no-multicast", timeout_s=30)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"uav: error: {says}")
