"""The MAVLink stream on the fabric, sans IO, on bytes: frame headers, batching (whole
frames, cut at the size limit, read back by any parser) and the telemetry throttle
(streams thinned to their rate, the lossless protocols whole)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicles.mavlink import Codec
from vehicles.mavstream import LOSSLESS, Batcher, Header, Throttle, header, mav


def pack(name: str, src: tuple[int, int] = (1, 1), **fields: Any) -> bytes:
    return Codec(*src).pack(name, **fields)


def test_header_of_mavlink_2_and_1_frames() -> None:
    assert header(pack("ATTITUDE", (7, 1))) == Header(7, 1, 30)
    assert header(pack("PARAM_VALUE", (3, 190))) == Header(3, 190, 22)
    v1 = bytes([0xFE, 9, 0, 42, 1, 0]) + bytes(11)  # a MAVLink 1 HEARTBEAT, ids 42/1
    assert header(v1) == Header(42, 1, 0)
    assert header(b"") is None
    assert header(b"\x00" * 20) is None


def test_a_batch_is_the_frames_in_order_and_any_parser_reads_it() -> None:
    codec = Codec(1, 1)
    frames = [codec.pack("ATTITUDE", roll=i / 10) for i in range(5)]
    batcher = Batcher()
    for f in frames:
        batcher.add(f)
    assert batcher.pending == sum(map(len, frames))
    (payload,) = batcher.take()
    assert payload == b"".join(frames)
    assert [round(m.roll, 1) for m in Codec(0, 0).parse(payload)] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert batcher.take() == []
    assert batcher.pending == 0
    assert (batcher.frames, batcher.batches) == (5, 1)


@given(st.lists(st.integers(min_value=1, max_value=300), max_size=60),
       st.integers(min_value=1, max_value=1000))  # fmt: skip
def test_batches_cut_between_frames_at_the_limit(sizes: list[int], limit: int) -> None:
    parts = [bytes([i % 251]) * n for i, n in enumerate(sizes)]
    batcher = Batcher(max_bytes=limit)
    for part in parts:
        batcher.add(part)
    payloads = batcher.take()
    assert b"".join(payloads) == b"".join(parts)
    for payload in payloads:  # over the limit only a frame alone
        assert len(payload) <= limit or payload in parts


def test_a_stream_is_thinned_to_its_rate_and_others_pass_apart() -> None:
    throttle = Throttle(max_hz=10.0)
    attitude = pack("ATTITUDE")
    other_vehicle = pack("ATTITUDE", (2, 1))
    passed = [t for t in range(100) if throttle.admit(attitude, t / 50)]  # 50 Hz for 2 s
    assert len(passed) == 21  # 10 Hz: 20 periods, both ends counted
    assert throttle.admit(other_vehicle, 1.999)  # its own stream
    assert throttle.thinned == 79


def test_a_stream_at_just_the_rate_passes_whole_despite_jitter() -> None:
    throttle = Throttle(max_hz=10.0)
    times = [i * 0.1 + (0.004 if i % 2 else -0.004) for i in range(1, 50)]
    assert all(throttle.admit(pack("GLOBAL_POSITION_INT"), t) for t in times)


def test_a_paused_stream_starts_again_at_once() -> None:
    throttle = Throttle(max_hz=2.0)
    vfr = pack("VFR_HUD")
    assert throttle.admit(vfr, 0.0)
    assert not throttle.admit(vfr, 0.1)
    assert throttle.admit(vfr, 30.0)
    assert not throttle.admit(vfr, 30.1)


@pytest.mark.parametrize(
    ("name", "fields"),
    [
        ("HEARTBEAT", {}),
        ("PARAM_VALUE", {"param_id": "RTL_ALT_M"}),
        ("COMMAND_ACK", {"command": 400}),
        ("COMMAND_LONG", {"command": 400}),
        ("MISSION_ITEM_INT", {"seq": 1}),
        ("MISSION_REQUEST_INT", {"seq": 1}),
        ("STATUSTEXT", {"text": "PreArm: ..."}),
        ("FILE_TRANSFER_PROTOCOL", {}),
    ],
)
def test_the_lossless_protocols_are_never_thinned(name: str, fields: dict[str, Any]) -> None:
    throttle = Throttle(max_hz=1.0)
    frame = pack(name, **fields)
    assert all(throttle.admit(frame, i / 1000) for i in range(200))
    assert throttle.thinned == 0


def test_the_lossless_set_names_real_messages() -> None:
    assert mav.message_id("PARAM_REQUEST_LIST") in LOSSLESS
    assert mav.message_id("ATTITUDE") not in LOSSLESS
    assert mav.message_id("GLOBAL_POSITION_INT") not in LOSSLESS
