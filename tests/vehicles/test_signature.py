"""MAVLink 2 signing: the bytes pymavlink makes, the checks in the C library's order."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect

from vehicles import mavlink as mav
from vehicles.signature import (
    NEW_STREAM_SLACK,
    SigningState,
    Verdict,
    is_disable,
    timestamp_of,
)

KEY = bytes(range(32))
OTHER = bytes(32 - i for i in range(32))


def signed_codec(key: bytes = KEY, timestamp: int = 10**12, sysid: int = 255) -> mav.Codec:
    codec = mav.Codec(sysid, 190)
    codec.sign_with(SigningState(key, timestamp, link_id=2))
    return codec


def test_signed_frames_are_pymavlinks_bytes() -> None:
    ours = signed_codec(timestamp=5000)
    theirs = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    theirs.signing.secret_key = KEY
    theirs.signing.sign_outgoing = True
    theirs.signing.link_id = 2
    theirs.signing.timestamp = 5000
    for msg in (mav.message("HEARTBEAT", type=6, autopilot=8),  # the fast path
                mav.message("PARAM_SET", target_system=1, param_id=b"RTL_ALT_M",
                            param_value=12.0, param_type=9),  # pymavlink's own packing
                mav.command_long(1, 1, 400, (1.0,) * 7)):  # fmt: skip
        assert ours.encode(msg) == msg.pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256


def test_verdicts_in_order() -> None:
    rx = SigningState(KEY, timestamp=10**12)
    tx = signed_codec()
    frame = tx.pack("HEARTBEAT", type=6, autopilot=8)
    assert rx.check(frame, 255, 190) == Verdict.OK
    assert rx.check(frame, 255, 190) == Verdict.REPLAY
    forged = signed_codec(OTHER).pack("HEARTBEAT", type=6, autopilot=8)
    assert rx.check(forged, 255, 190) == Verdict.BAD_SIGNATURE
    tampered = bytearray(tx.pack("HEARTBEAT", type=6, autopilot=8))
    tampered[12] ^= 1
    assert rx.check(bytes(tampered), 255, 190) == Verdict.BAD_SIGNATURE
    old = signed_codec(timestamp=10**12 - NEW_STREAM_SLACK - 10, sysid=200)
    assert rx.check(old.pack("HEARTBEAT", type=6, autopilot=8), 200, 190) == Verdict.OLD_TIMESTAMP
    late = signed_codec(timestamp=10**12 - NEW_STREAM_SLACK + 10, sysid=201)
    assert rx.check(late.pack("HEARTBEAT", type=6, autopilot=8), 201, 190) == Verdict.OK


def test_a_forged_frame_cannot_move_a_stream_forward() -> None:
    rx = SigningState(KEY, timestamp=10**12)
    genuine = signed_codec(timestamp=10**12 + 1)
    assert rx.check(genuine.pack("HEARTBEAT", type=6, autopilot=8), 255, 190) == Verdict.OK
    future = signed_codec(OTHER, timestamp=10**14)
    assert rx.check(future.pack("HEARTBEAT", type=6, autopilot=8), 255, 190) != Verdict.OK
    assert rx.check(genuine.pack("HEARTBEAT", type=6, autopilot=8), 255, 190) == Verdict.OK


def test_codec_drops_what_does_not_verify_and_keeps_the_accepted_list() -> None:
    rx = mav.Codec(1, 1)
    state = SigningState(KEY, timestamp=10**12)
    rx.verify_with(state, lambda msgid: msgid == mav.MsgId.RADIO_STATUS)
    unsigned = mav.Codec(255, 190)
    data = (unsigned.pack("HEARTBEAT", type=6, autopilot=8)
            + unsigned.pack("RADIO_STATUS", rssi=100)
            + signed_codec().pack("COMMAND_LONG", target_system=1, command=400)
            + signed_codec(OTHER).pack("COMMAND_LONG", target_system=1, command=400))  # fmt: skip
    got = [m.get_type() for m in rx.parse(data)]
    assert got == ["RADIO_STATUS", "COMMAND_LONG"]
    assert rx.stats.signature_rejected == 2
    assert state.count(Verdict.UNSIGNED) == 2
    assert state.count(Verdict.BAD_SIGNATURE) == 1


@given(st.binary(max_size=400))
def test_verifying_parser_never_raises(data: bytes) -> None:
    rx = mav.Codec(1, 1)
    rx.verify_with(SigningState(KEY))
    rx.parse(data)


def test_timestamps_and_disable() -> None:
    assert timestamp_of(1_420_070_400.0) == 0
    assert timestamp_of(1_420_070_401.5) == 150_000
    assert is_disable(bytes(32), 0)
    assert not is_disable(bytes(32), 1)
    assert not is_disable(KEY, 0)
