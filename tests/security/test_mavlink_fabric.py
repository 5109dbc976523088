"""MAVLink over the secure fleet: `uav gcs` with the operator's credentials flies what it
sees, and nobody else writes to an autopilot through uav/<id>/mavlink/to: the router
drops a vision agent's or a viewer's put (even one carrying the ground station's
signature), and the vehicle drops the operator's unsigned one. Proof of absence: the
operator's own signed put, made afterwards, is answered."""

from __future__ import annotations

import queue
import time
from collections.abc import Iterator

import pytest
import zenoh
from secure_fleet import SecureFleet
from support import UAV, Proc, free_port

from fabric import keys, signing
from tests.vehicles.gcs_client import Gcs
from vehicles.mavlink import Codec, MavCmd

pytestmark = pytest.mark.integration
FLEET = {"logins": False}


def _request(system: int) -> bytes:
    """A harmless COMMAND_LONG from ``system`` to autopilot 1: the sim acks it to that
    system, and the agent's router sends the ack back only where ``system`` was heard."""
    return Codec(system, 190).pack("COMMAND_LONG", target_system=1, target_component=1,
                                   command=MavCmd.REQUEST_MESSAGE, param1=148)  # fmt: skip


class _Acks:
    """COMMAND_ACKs on uav/1/mavlink/from, by the system they answer."""

    def __init__(self, zs: zenoh.Session) -> None:
        self.codec = Codec(0, 0)
        self.got: queue.SimpleQueue[int] = queue.SimpleQueue()
        self.sub = zs.declare_subscriber(keys.mavlink_from("1"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        for msg in self.codec.parse(sample.payload.to_bytes()):
            if msg.get_type() == "COMMAND_ACK" and msg.command == MavCmd.REQUEST_MESSAGE:
                self.got.put(msg.target_system)

    def until(self, system: int, timeout_s: float = 20.0) -> set[int]:
        seen: set[int] = set()
        while system not in seen:
            seen.add(self.got.get(timeout=timeout_s))
        return seen


def _sync(zs: zenoh.Session) -> None:
    """A round trip: the router has handled everything this session sent before."""
    assert list(zs.get(keys.state("1"), timeout=5)), "no state reply"


def test_only_a_signed_ground_station_writes_to_the_autopilot(secure: SecureFleet) -> None:
    with secure.session("operator") as operator:
        acks = _Acks(operator)
        try:
            signer = secure.signer("operator")
            key = keys.mavlink_to("1")

            def sealed(frames: bytes) -> bytes:
                return signing.frame(signer.sign(key, frames, time.time()), frames)

            # even with the ground station's signature (which the vehicle would take), the
            # router lets no other role publish there
            for name, system in (("croprow", 77), ("viewer", 78)):
                with secure.session(name) as zs:
                    zs.put(key, sealed(_request(system)))
                    _sync(zs)
            operator.put(key, _request(79))  # the operator unsigned: the vehicle refuses it
            frames = _request(80)
            for _ in range(20):  # until the agent's router has heard system 80 (re-sent)
                operator.put(key, sealed(frames))
                try:
                    seen = acks.until(80, timeout_s=1.0)
                    break
                except queue.Empty:
                    continue
            else:
                raise AssertionError("the operator's signed MAVLink was never answered")
            assert seen.isdisjoint({77, 78, 79})
        finally:
            acks.sub.undeclare()


@pytest.fixture
def uav_gcs(secure: SecureFleet) -> Iterator[int]:
    port = free_port()
    proc = Proc([*UAV, "gcs", "--listen", f"udp:127.0.0.1:{port}", "--no-multicast",
                 *secure.cli_args("operator")])  # fmt: skip
    try:
        proc.wait_for("gcs ready.*signed as operator")
        yield port
    finally:
        proc.stop()


def test_uav_gcs_with_the_operators_credentials_commands_the_fleet(
    secure: SecureFleet, uav_gcs: int
) -> None:
    gcs = Gcs(f"udpout:127.0.0.1:{uav_gcs}")
    try:
        gcs.until(lambda _m: gcs.systems >= {1, 2}, 30, "both autopilots")
        for sysid in (1, 2):
            gcs.command(sysid, MavCmd.REQUEST_MESSAGE, 148)
            gcs.until(lambda m, s=sysid: m is not None and m.get_type() == "COMMAND_ACK"
                      and m.get_srcSystem() == s, 20, f"the COMMAND_ACK of {sysid}")  # fmt: skip
        assert gcs.duplicates == 0
    finally:
        gcs.close()
