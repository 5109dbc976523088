"""The codec's own MAVLink 2 framing and message building, pinned against pymavlink."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect

from vehicles import mavlink as mav

NAMES = sorted(cls.msgname for cls in dialect.mavlink_map.values())
_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
           "uint16_t": (0, 65535), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
           "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1)}  # fmt: skip


def _value(ftype: str, length: int) -> st.SearchStrategy[object]:
    if ftype == "char":
        return st.binary(max_size=length or 1).map(lambda b: b.replace(b"\0", b"x"))
    if ftype in ("float", "double"):
        scalar: st.SearchStrategy[object] = st.floats(-1e6, 1e6, width=32).filter(bool)
    else:
        lo, hi = _RANGES[ftype]
        scalar = st.integers(lo, hi)
    if length:
        return st.lists(scalar, min_size=length, max_size=length)
    return st.one_of(st.just(0), scalar)  # zeros too: MAVLink 2 trims trailing ones


@st.composite
def messages(draw: st.DrawFn) -> tuple[str, dict[str, object]]:
    name = draw(st.sampled_from(NAMES))
    cls = mav._message_class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = {f: draw(_value(t, lengths[f])) for f, t in zip(cls.fieldnames, cls.fieldtypes,
                                                              strict=True)}  # fmt: skip
    return name, fields


@settings(max_examples=400, deadline=None)
@given(messages(), st.integers(0, 255))
def test_encode_is_pymavlinks_frame(case: tuple[str, dict[str, object]], seq: int) -> None:
    name, fields = case
    codec = mav.Codec(7, 191)
    codec._mav.seq = seq
    reference = dialect.MAVLink(None, srcSystem=7, srcComponent=191)
    reference.seq = seq
    assert codec.encode(mav.message(name, **fields)) == mav.message(name, **fields).pack(reference)


def test_encode_round_trips_and_counts_sequence() -> None:
    tx, rx = mav.Codec(1, 191), mav.Codec(255, 190)
    frames = [tx.pack("COMMAND_LONG", target_system=1, command=183, param1=9.0, param2=i)
              for i in range(300)]  # fmt: skip
    decoded = [m for f in frames for m in rx.parse(f)]
    assert [m.param2 for m in decoded] == [float(i) for i in range(300)]
    assert [m.get_seq() for m in decoded[254:258]] == [254, 255, 0, 1]


def test_all_zero_payload_keeps_one_byte() -> None:
    frame = mav.Codec(1, 1).pack("HEARTBEAT")
    assert frame[1] == 1  # payload length: MAVLink 2 never trims the first byte
    assert (
        struct.unpack("<H", frame[-2:])[0]
        == dialect.x25crc(frame[1:-2] + bytes((dialect.MAVLink_heartbeat_message.crc_extra,))).crc
    )


def test_message_leaves_out_none_and_copies_arrays() -> None:
    a = mav.message("BATTERY_STATUS", battery_remaining=None)
    b = mav.message("BATTERY_STATUS")
    assert a.battery_remaining == 0
    a.voltages[0] = 12600
    assert b.voltages[0] == 0  # each message its own array
    assert mav.text_of(mav.message("statustext", text="hi").text) == "hi"
    with pytest.raises(TypeError, match="no_such"):
        mav.message("HEARTBEAT", type=2, no_such=1)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(messages(), min_size=1, max_size=20),
    st.lists(st.binary(max_size=6), min_size=20, max_size=20),
    st.integers(1, 80),
)
def test_a_stream_parses_alike_whole_or_in_pieces(
    cases: list[tuple[str, dict[str, object]]], junk: list[bytes], piece: int
) -> None:
    sender = mav.Codec(1, 1)
    frames = [sender.encode(mav.message(name, **fields)) for name, fields in cases]
    clean = [j.replace(b"\xfd", b"").replace(b"\xfe", b"") for j in junk]  # no false starts
    stream = b"".join(j + f for j, f in zip(clean, frames, strict=False))
    whole = mav.Codec(2, 1)
    assert [mav.raw_bytes(m) for m in whole.parse(stream)] == frames
    assert whole.stats.garbage_bytes == sum(len(j) for j in clean[: len(frames)])
    split = mav.Codec(2, 1)
    got = [m for i in range(0, len(stream), piece) for m in split.parse(stream[i : i + piece])]
    assert [mav.raw_bytes(m) for m in got] == frames


def test_a_large_read_is_decoded_whole() -> None:
    sender = mav.Codec(1, 1)
    frame = sender.pack("HEARTBEAT", type=2, autopilot=3)
    codec = mav.Codec(2, 1)
    assert len(codec.parse(frame * 3000)) == 3000  # an agent that fell behind reads 64 KiB
    assert codec.parse(frame[:5]) == []
    assert len(codec.parse(frame[5:] + frame)) == 2
