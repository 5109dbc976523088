"""Messages: round trips per type, the thesis JSON form, aliases, decode errors, fuzzing."""

from __future__ import annotations

import contextlib
import json
from typing import Any

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fabric import messages as m
from fabric.errors import DecodeError

SAMPLES: list[Any] = [
    m.Command(
        id="a-1", source="croprow", args={"alt_m": 10.0}, priority=5, ttl_s=2.0, issued_at=1.5
    ),
    m.Ack(
        id="a-1",
        command="takeoff",
        status="done",
        vehicle="1",
        source="croprow",
        detail="reached 10.0 m",
        result={"alt_rel_m": 10.0},
        at=3.0,
    ),
    m.Position(
        lat_deg=-30.1,
        lon_deg=-51.2,
        alt_msl_m=12.0,
        alt_rel_m=10.0,
        north_m=1.0,
        east_m=2.0,
        down_m=-10.0,
        heading_deg=90.0,
        time_boot_s=1.0,
        stamp_s=2.0,
    ),
    m.Attitude(roll_deg=1.0, pitch_deg=-2.0, yaw_deg=3.0, yaw_rate_deg_s=0.5),
    m.Velocity(north_m_s=1.0, east_m_s=-1.0, down_m_s=0.2, ground_speed_m_s=1.4),
    m.Battery(voltage_v=12.4, current_a=10.0, remaining_pct=80.0, consumed_mah=100.0),
    m.Gps(fix_type=3, satellites=12, hdop=0.8, lat_deg=1.0, lon_deg=2.0, alt_msl_m=3.0),
    m.Status(mode="GUIDED", armed=True, link="ok", landed=False, rejected={"decode": 2}),
    m.Home(lat_deg=1.0, lon_deg=2.0, alt_msl_m=3.0, valid=True),
    m.VehicleState(vehicle="1", queued={"croprow": 2}, commands=["arm"], updated_s=5.0),
    m.CameraFrame(
        vehicle="1",
        camera="rgb",
        seq=3,
        capture_s=1.0,
        width=2,
        height=1,
        encoding="bgr8",
        data=bytes(6),
        pose=m.Pose(alt_rel_m=2.0, tilt_deg=30.0),
    ),
    m.NdviReading(
        vehicle="1",
        seq=1,
        index="gndvi",
        mean=0.42,
        valid_px=100,
        excluded_px=3,
        vegetation_fraction=0.5,
        lat_deg=1.0,
        spray_rate=0.3,
    ),
    m.CropRowDetection(
        vehicle="1",
        rows=[m.RowLine(points=[(1.0, 2.0), (3.0, 4.0)], confidence=0.9)],
        selected=0,
        lateral_offset_m=0.05,
    ),
    m.AgentStatus(agent="croprow", vehicle="1", state="follow", counters={"frames": 3}),
    m.LogRecord(source="ndvi", at=1.0, record={"note": "x"}),
]


@pytest.mark.parametrize("value", SAMPLES, ids=lambda v: type(v).__name__)
@pytest.mark.parametrize("encoding", ["msgpack", "json"])
def test_round_trip(value: Any, encoding: m.Encoding) -> None:
    data = m.encode(value, encoding)
    assert m.sniff(data) == encoding
    assert m.decode(data, type(value)) == value


def test_thesis_json_form() -> None:
    payload = json.dumps({"command": "takeOff", "args": {"z": 10}}).encode()
    decoded = m.decode_command(payload, "takeoff")
    assert decoded.name == "takeoff"
    assert decoded.encoding == "json"
    assert decoded.command.args == {"alt_m": 10}
    assert decoded.command.source == "anonymous"


@pytest.mark.parametrize(
    ("key_name", "body", "name", "args"),
    [
        (
            "set_position",
            {"command": "setPosition", "args": {"x": 1, "y": 2, "z": -3}},
            "set_position",
            {"north_m": 1, "east_m": 2, "down_m": -3},
        ),
        ("get_position", {"command": "getPosition", "args": {}}, "get_position", {}),
        (
            "set_speed",
            {"command": "setSpeed", "args": {"groundSpeed": 5, "airSpeed": 6}},
            "set_speed",
            {"ground_m_s": 5, "air_m_s": 6},
        ),
        ("rtl", {"command": "RTL"}, "rtl", {}),
        ("arm", {"command": "arm", "args": {}}, "arm", {}),
        ("land", {"command": "land"}, "land", {}),
        ("takeoff", {"args": {"alt_m": 4}}, "takeoff", {"alt_m": 4}),
    ],
)
def test_aliases(key_name: str, body: dict[str, Any], name: str, args: dict[str, Any]) -> None:
    decoded = m.decode_command(json.dumps(body).encode(), key_name)
    assert (decoded.name, decoded.command.args) == (name, args)


def test_msgpack_command() -> None:
    payload = m.encode(m.Command(id="x", source="ndvi", args={"on": True}))
    decoded = m.decode_command(payload, "spray")
    assert decoded.encoding == "msgpack"
    assert decoded.command.source == "ndvi"


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (b'{"priority": "high"}', "$.priority"),
        (b'{"priority": 999}', "$.priority"),
        (b'{"ttl_s": -1}', "$.ttl_s"),
        (b'{"source": "Bad Name"}', "$.source"),
        (b'{"args": []}', "$.args"),
        (b'{"bogus": 1}', "bogus"),
        (b'{"command": "land"}', "$.command"),  # body and key disagree
        (b'{"args": {"z": 1, "alt_m": 2}}', "$.args.alt_m"),
    ],
)
def test_decode_error_names_the_field(payload: bytes, field: str) -> None:
    with pytest.raises(DecodeError, match=field.replace("$", r"\$").replace(".", r"\.")):
        m.decode_command(payload, "takeoff")


def test_oversized_payload_refused() -> None:
    payload = m.encode(m.Command(args={"pad": "x" * m.MAX_PAYLOAD_BYTES}))
    with pytest.raises(DecodeError, match="exceeds"):
        m.decode_command(payload, "log")
    assert m.salvage_identity(payload) is None


def test_salvage_identity_of_malformed_command() -> None:
    assert m.salvage_identity(b'{"id": "k", "source": "ndvi", "priority": "x"}') == (
        "ndvi",
        "k",
        "json",
    )
    assert m.salvage_identity(m.encode({"id": "k", "args": 3})) == ("anonymous", "k", "msgpack")
    assert m.salvage_identity(b"\xff\x00") is None
    assert m.salvage_identity(b'{"source": "NOT OK"}') == ("not-ok", "", "json")
    assert m.salvage_identity(b'{"source": 3, "id": "k", "x": NaN}') is None


JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)
FIELDS = st.sampled_from(["id", "source", "args", "priority", "ttl_s", "issued_at", "command", "x"])


@given(st.binary(max_size=256))
def test_fuzz_bytes_raise_only_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):
        m.decode_command(data, "takeoff")
    m.salvage_identity(data)


@settings(suppress_health_check=[HealthCheck.too_slow])  # drawing is slow on a loaded machine
@given(st.dictionaries(FIELDS, JSONISH, max_size=6), st.sampled_from(["json", "msgpack"]))
def test_fuzz_wrong_types_raise_only_decode_error(body: dict[str, Any], enc: str) -> None:
    try:
        payload = m.encode(body, enc)  # type: ignore[arg-type]
    except (OverflowError, msgspec.EncodeError):
        return  # not representable in this encoding (e.g. huge ints in msgpack)
    try:
        decoded = m.decode_command(payload, "takeoff")
    except DecodeError:
        return
    assert decoded.name == "takeoff"


@given(st.binary(max_size=128), st.sampled_from([type(v) for v in SAMPLES]))
def test_fuzz_every_decoder(data: bytes, kind: type[Any]) -> None:
    with contextlib.suppress(DecodeError):
        m.decode(data, kind)


def test_huge_values() -> None:
    with pytest.raises(DecodeError, match=r"\$\.priority"):
        m.decode_command(b'{"priority": 1' + b"0" * 400 + b"}", "arm")
    deep = b"[" * 10_000 + b"]" * 10_000
    with pytest.raises(DecodeError):
        m.decode_command(b'{"args": {"a": ' + deep + b"}}", "arm")


def test_telemetry_is_lenient() -> None:
    data = json.dumps({"lat_deg": 1.0, "new_field": 3}).encode()
    assert m.decode(data, m.Position).lat_deg == 1.0
