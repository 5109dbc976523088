"""get_param / set_param and MAVLink signing through the fabric: `uav router`, `uav sim`
and `uav vehicle` as real processes, a fabric client commanding."""

from __future__ import annotations

import queue
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil
from support import UAV, Proc

from fabric import signing
from fabric.client import Client
from fabric.messages import Status, Telemetry
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
KEY = bytes(range(32))


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    try:
        yield started
    finally:
        for proc in reversed(started):
            proc.stop()


def sim(procs: list[Proc], *extra: str) -> list[str]:
    """A simulator at speedup 5; its vehicle's three endpoints."""
    proc = Proc([*UAV, "sim", "--base-port", "0", "--speedup", "5", *extra])
    procs.append(proc)
    proc.wait_for("^ready")
    line = next(ln for ln in proc.lines if ln.startswith("vehicle "))
    return re.findall(r"tcp:\S+", line)


def profile(router: str) -> Profile:
    return Profile(mode="client", connect=(router,), multicast=False)


def start_vehicle(vid: str, autopilot: str, router: str, config: Path | None = None) -> Proc:
    """`uav vehicle`, once its status says the autopilot link is up."""
    argv = [*UAV, "vehicle", "--id", vid, "--autopilot", autopilot, "--connect", router,
            "--no-multicast", *(["--config", str(config)] if config else [])]  # fmt: skip
    proc = Proc(argv)
    proc.wait_for("ready")
    up: queue.SimpleQueue[bool] = queue.SimpleQueue()

    def on(_v: str, _t: str, s: Telemetry) -> None:
        if isinstance(s, Status) and s.link == "ok":
            up.put(True)

    with open_session(profile(router)) as zs:
        sub = Client(zs, "fixture").subscribe_telemetry(vid, "status", on)
        try:
            assert up.get(timeout=30)
        finally:
            sub.undeclare()
    return proc


def key_config(tmp_path: Path) -> Path:
    key = tmp_path / "mavlink.key"
    signing.write_key(key, KEY)
    config = tmp_path / "vehicle.toml"
    config.write_text('mavlink_key_file = "mavlink.key"\n')
    return config


def test_get_and_set_param_through_the_fabric(router: str, procs: list[Proc]) -> None:
    urls = sim(procs)
    procs.append(start_vehicle("1", urls[0], router))
    with open_session(profile(router)) as zs:
        client = Client(zs, "operator-params")
        ack = client.send("1", "get_param", {"name": "RTL_ALT_M"}).wait(20)
        assert (ack.status, ack.result) == ("done", {"name": "RTL_ALT_M", "value": 15.0,
                                                     "type": "REAL32"})  # fmt: skip
        ack = client.send("1", "set_param", {"name": "RTL_ALT_M", "value": 18}).wait(20)
        assert (ack.status, (ack.result or {}).get("value")) == ("done", 18.0)
        assert client.send("1", "get_param", {"name": "RTL_ALT_M"}).wait(20).result == {
            "name": "RTL_ALT_M", "value": 18.0, "type": "REAL32"}  # fmt: skip
        ack = client.send("1", "set_param", {"name": "NO_SUCH_PARAM", "value": 1}).wait(20)
        assert ack.status == "failed"
        assert "no PARAM_VALUE for NO_SUCH_PARAM" in ack.detail
        ack = client.send("1", "get_param", {"name": "rtl_alt_m"}).wait(20)
        assert ack.status == "rejected"
        assert "$.args.name" in ack.detail


def fly(client: Client) -> list[str]:
    steps = [("arm", {}), ("takeoff", {"alt_m": 3}), ("land", {})]
    return [f"{n}:{client.send('1', n, a).wait(90).status}" for n, a in steps]


def test_the_agent_with_the_key_flies_a_keyed_sim(
    router: str, procs: list[Proc], tmp_path: Path
) -> None:
    config = key_config(tmp_path)
    urls = sim(procs, "--mavlink-key", str(tmp_path / "mavlink.key"))
    procs.append(start_vehicle("1", urls[1], router, config))  # SERIAL1: signatures needed
    with open_session(profile(router)) as zs:
        assert fly(Client(zs, "operator-signed")) == ["arm:done", "takeoff:done", "land:done"]


def test_without_the_key_a_keyed_sim_takes_nothing(
    router: str, procs: list[Proc], tmp_path: Path
) -> None:
    key_config(tmp_path)
    urls = sim(procs, "--mavlink-key", str(tmp_path / "mavlink.key"))
    agent = start_vehicle("1", urls[1], router)
    procs.append(agent)
    with open_session(profile(router)) as zs:
        ack = Client(zs, "operator-unsigned").send("1", "get_param", {"name": "RTL_ALT_M"})
        assert ack.wait(30).status == "failed"  # nothing it sends is taken
    agent.wait_for("the autopilot signs its MAVLink .* start the agent with --mavlink-key")


def test_the_agent_keys_an_unkeyed_sim_with_setup_signing(
    router: str, procs: list[Proc], tmp_path: Path
) -> None:
    urls = sim(procs)
    procs.append(start_vehicle("1", urls[1], router, key_config(tmp_path)))
    gcs = mavutil.mavlink_connection(urls[2], source_system=255, source_component=190)
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "operator-keying")
            assert fly(client) == ["arm:done", "takeoff:done", "land:done"]
            assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
            gcs.mav.command_long_send(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)  # unsigned GUIDED
            # a signed round trip after it: by its answer the sim has read the GUIDED too
            assert client.send("1", "get_param", {"name": "RTL_ALT_M"}).wait(20).status == "done"
        while (msg := gcs.recv_match(blocking=True, timeout=0.1)) is not None:
            assert msg.get_type() != "COMMAND_ACK", "an unsigned command was answered"
    finally:
        gcs.close()
