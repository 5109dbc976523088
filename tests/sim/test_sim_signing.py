"""The simulator keyed for MAVLink 2 signing, as GCS_Signing.cpp keys ArduPilot."""

from __future__ import annotations

from typing import Any

from vehicles import mavlink as mav
from vehicles.mavlink import MavCmd
from vehicles.signature import SigningState, Verdict, timestamp_of
from vehicles.sim.config import VehicleConfig
from vehicles.sim.vehicle import SimVehicle

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
EPOCH = 1_700_000_000.0


class Sim:
    """One keyed-or-not simulator; clients on link 0 (SERIAL0) and link 1 (SERIAL1)."""

    def __init__(self, key: bytes | None = KEY) -> None:
        self.t = 0.0
        self.v = SimVehicle(VehicleConfig(mavlink_key=key, epoch_s=EPOCH, ekf_delay_s=3.0), 0.0)
        self.rx = {0: mav.Codec(255, 190), 1: mav.Codec(255, 190)}
        self.v.connect(0, 0.0)
        self.v.connect(1, 0.0)
        self.run(4.0)

    def run(self, seconds: float) -> list[Any]:
        got = []
        end = self.t + seconds
        while self.t < end:
            self.t += 0.1
            got += self._parse(self.v.tick(self.t))
        return got

    def _parse(self, sends: list[Any], link: int = 1) -> list[Any]:
        return [m for s in sends if s.link == link for m in self.rx[link].parse(s.data)]

    def feed(self, link: int, data: bytes) -> list[Any]:
        return self._parse(self.v.handle_bytes(link, data, self.t), link)

    def arm(self, link: int, codec: mav.Codec) -> list[Any]:
        frame = codec.encode(
            mav.command_long(1, 1, MavCmd.COMPONENT_ARM_DISARM, (1.0,) + (0.0,) * 6)
        )
        return [m for m in self.feed(link, frame) if m.get_type() == "COMMAND_ACK"]


def signer(key: bytes = KEY, unix_s: float = EPOCH + 10, sysid: int = 255) -> mav.Codec:
    codec = mav.Codec(sysid, 190)
    codec.sign_with(SigningState(key, timestamp_of(unix_s)))
    return codec


def test_keyed_sim_ignores_unsigned_forged_and_old_then_takes_the_key() -> None:
    sim = Sim()
    assert sim.arm(1, mav.Codec(255, 190)) == []  # unsigned: nothing, not even an ack
    assert sim.arm(1, signer(OTHER)) == []  # forged
    assert sim.arm(1, signer(unix_s=EPOCH - 600, sysid=200)) == []  # a new stream 10 min old
    assert not sim.v.armed
    acks = sim.arm(1, signer())
    assert [a.result for a in acks] == [0]
    assert sim.v.armed


def test_a_replayed_frame_is_ignored() -> None:
    sim = Sim()
    codec = signer()
    frame = codec.encode(mav.message("PARAM_REQUEST_READ", target_system=1, target_component=1,
                                     param_id=b"RTL_ALT_M", param_index=-1))  # fmt: skip
    assert [m.get_type() for m in sim.feed(1, frame)] == ["PARAM_VALUE"]
    assert sim.feed(1, frame) == []
    assert sim.v.keyring.state is not None
    assert sim.v.keyring.state.count(Verdict.REPLAY) == 1


def test_what_ardupilot_lets_through_unsigned() -> None:
    sim = Sim()
    before = sim.v.counters.messages_in
    sim.feed(1, mav.Codec(255, 190).pack("RADIO_STATUS", rssi=120, remrssi=110))
    assert sim.v.counters.messages_in == before + 1
    # SERIAL0 (link 0) is taken as secure: unsigned commands pass there, as on ArduPilot
    assert [a.result for a in sim.arm(0, mav.Codec(255, 190))] == [0]


def test_keyed_sim_signs_what_it_sends() -> None:
    sim = Sim()
    check = SigningState(KEY)
    frames = [s.data for s in sim.v.tick(sim.t + 1.0) if s.link == 1]
    assert frames
    for data in frames:
        assert data[0] == 0xFD
        assert data[2] & 1
        assert check.check(data, 1, 1) == Verdict.OK


def test_setup_signing_keys_an_unkeyed_sim_and_an_unsigned_one_cannot_rekey_it() -> None:
    sim = Sim(key=None)
    assert [a.result for a in sim.arm(1, mav.Codec(255, 190))] == [0]  # unkeyed: open
    setup = mav.Codec(255, 190).pack("SETUP_SIGNING", target_system=1, target_component=1,
                                     secret_key=list(KEY),
                                     initial_timestamp=timestamp_of(EPOCH))  # fmt: skip
    sim.feed(1, setup)
    assert sim.arm(1, mav.Codec(255, 190)) == []
    rekey = mav.Codec(255, 190).pack("SETUP_SIGNING", target_system=1, target_component=1,
                                     secret_key=list(OTHER), initial_timestamp=1)  # fmt: skip
    sim.feed(1, rekey)  # unsigned, on a link that needs signatures: ignored
    assert sim.v.keyring.state is not None
    assert sim.v.keyring.state.key == KEY
    off = signer().pack("SETUP_SIGNING", target_system=1, target_component=1,
                        secret_key=[0] * 32, initial_timestamp=0)  # fmt: skip
    sim.feed(1, off)  # signed with the key in force: all zeros turn signing off
    assert sim.v.keyring.state is None
    assert [a.result for a in sim.arm(1, mav.Codec(255, 190))] == [0]
