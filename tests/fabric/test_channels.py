"""The channel/schema mapping of record, replay and foxglove (sans-IO), and its schemas."""

from __future__ import annotations

import base64
import json
import math
from typing import Any

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fabric import channels, keys, messages, schemas, signing
from fabric.channels import Sample, Translator
from fabric.messages import Ack, Attitude, CameraFrame, Command, NdviReading, Position, Status

T0 = 1_797_000_000_123_456_789


def sample(key: str, value: Any, attachment: bytes | None = None, log_ns: int = T0) -> Sample:
    payload = value if isinstance(value, bytes) else messages.encode(value)
    return Sample(key, payload, attachment, log_ns)


def by_topic(out: list[channels.ChannelMessage]) -> dict[str, channels.ChannelMessage]:
    return {m.channel.topic: m for m in out}


# --- Foxglove's reading of a JSON Schema (its parseJsonSchema) ---------------------------


def foxglove_accepts(schema: dict[str, Any], path: str = "$") -> None:
    """Raise AssertionError where Foxglove's JSON Schema reader would refuse the channel."""
    assert schema.get("type") == "object", f"{path}: not an object"
    assert isinstance(schema.get("properties"), dict), f"{path}: no properties"
    assert "$ref" not in json.dumps(schema), f"{path}: $ref"
    for name, field in schema["properties"].items():
        where = f"{path}.{name}"
        if isinstance(field.get("oneOf"), list):
            assert all(isinstance(o.get("const"), int) for o in field["oneOf"]), where
            continue
        kind = field.get("type")
        if kind == "object":
            foxglove_accepts(field, where)
        elif kind == "array":
            item = field["items"]
            assert item.get("type") in ("boolean", "string", "number", "integer", "object"), where
            assert "contentEncoding" not in item, where
            if item["type"] == "object":
                foxglove_accepts(item, where + "[]")
        else:
            assert kind in ("boolean", "string", "number", "integer"), f"{where}: {kind}"
            assert field.get("contentEncoding") in (None, "base64"), where


def conforms(value: Any, schema: dict[str, Any], path: str = "$") -> None:
    """The message's fields have the types its schema gives them (null: a nullable one)."""
    if value is None:
        return
    kind = schema["type"]
    if kind == "object":
        assert isinstance(value, dict), path
        for name, sub in schema["properties"].items():
            if name in value:
                conforms(value[name], sub, f"{path}.{name}")
        for name in schema.get("required", []):
            assert name in value, f"{path}.{name} missing"
    elif kind == "array":
        assert isinstance(value, list), path
        for item in value:
            conforms(item, schema["items"], f"{path}[]")
    elif kind == "string":
        assert isinstance(value, str), path
        if schema.get("contentEncoding") == "base64":
            base64.b64decode(value, validate=True)
    elif kind == "number":
        assert isinstance(value, int | float), path
        assert not isinstance(value, bool), path
    elif kind == "integer":
        assert isinstance(value, int), path
        assert not isinstance(value, bool), path
    else:
        assert isinstance(value, bool), path


def check(out: list[channels.ChannelMessage]) -> None:
    for m in out:
        schema = json.loads(m.channel.schema)
        foxglove_accepts(schema)
        assert schema["title"] == m.channel.schema_name
        conforms(json.loads(m.data), schema)
        assert m.channel.message_encoding == "json"
        assert m.channel.schema_encoding == "jsonschema"


# --- schemas -----------------------------------------------------------------------------


SCHEMA_TYPES = [
    *messages.TELEMETRY_TYPES.values(),
    Command, Ack, CameraFrame, *channels.PRODUCT_TYPES.values(), channels.RawSample,
    channels.Presence, *sorted(schemas.FOXGLOVE_TYPES, key=lambda t: t.__name__),
]  # fmt: skip


@pytest.mark.parametrize("kind", SCHEMA_TYPES, ids=lambda k: k.__name__)
def test_every_schema_is_one_foxglove_loads(kind: type[Any]) -> None:
    schema = json.loads(schemas.schema_of(kind, channels.schema_name(kind)))
    foxglove_accepts(schema)
    assert schema["title"] == channels.schema_name(kind)


def test_loadable_inlines_and_types_what_foxglove_needs() -> None:
    out = schemas.loadable(msgspec.json.schema(Status))
    props = out["properties"]
    assert props["link"]["type"] == "string"  # Literal -> enum -> its values' type
    assert props["prearm_ok"]["type"] == "boolean"  # nullable -> its type
    assert props["rejected"] == {"type": "object", "properties": {}}  # a map: no typed keys
    rows = schemas.loadable(msgspec.json.schema(messages.CropRowDetection))
    assert rows["properties"]["rows"]["items"]["properties"]["confidence"]["type"] == "number"
    assert "points" not in rows["properties"]["rows"]["items"]["properties"]  # tuples: left out
    with pytest.raises(ValueError, match="object"):
        schemas.loadable(msgspec.json.schema(list[int]))


def test_foxglove_names_and_ours() -> None:
    assert channels.schema_name(schemas.LocationFix) == "foxglove.LocationFix"
    assert channels.schema_name(schemas.PoseInFrame) == "foxglove.PoseInFrame"
    assert channels.schema_name(Position) == "uav_fabric.Position"
    assert channels.schema_name(channels.RawSample) == "uav_fabric.Sample"


# --- what each sample becomes ------------------------------------------------------------


def test_a_position_is_raw_decoded_and_a_location_fix() -> None:
    pos = Position(lat_deg=-35.36, lon_deg=149.16, alt_msl_m=590.5, alt_rel_m=6.0,
                   north_m=3.0, east_m=4.0, down_m=-6.0, heading_deg=90.0)  # fmt: skip
    s = sample("uav/1/telemetry/position", pos, attachment=b"\x01\x02")
    out = Translator().translate(s)
    check(out)
    topics = by_topic(out)
    assert set(topics) == {"/zenoh/uav/1/telemetry/position", "/uav/1/telemetry/position",
                           "/uav/1/location"}  # fmt: skip
    raw = channels.decode_raw(topics["/zenoh/uav/1/telemetry/position"].data)
    assert (raw.payload, raw.attachment) == (s.payload, b"\x01\x02")
    assert json.loads(topics["/uav/1/telemetry/position"].data)["north_m"] == 3.0
    fix = json.loads(topics["/uav/1/location"].data)
    assert (fix["latitude"], fix["longitude"], fix["altitude"]) == (-35.36, 149.16, 590.5)
    assert fix["heading"] == pytest.approx(math.pi / 2)
    assert fix["timestamp"] == {"sec": T0 // 10**9, "nsec": T0 % 10**9}
    assert all(m.log_ns == T0 for m in out)
    assert all(m.channel.metadata == {"key": "uav/1/telemetry/position"} for m in out)


def test_vehicles_get_their_own_map_colour() -> None:
    assert channels.vehicle_color("1") != channels.vehicle_color("2")
    assert channels.vehicle_color("scout-a") == channels.vehicle_color("scout-a")


def rotate(q: schemas.Quaternion, v: tuple[float, float, float]) -> tuple[float, ...]:
    """``v`` rotated by unit quaternion ``q`` (q v q*)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)  # fmt: skip


@pytest.mark.parametrize(
    ("attitude", "nose", "left_wing"),
    [
        ((0, 0, 0), (0, 1, 0), (-1, 0, 0)),  # yaw 0: nose north (ENU +y)
        ((0, 0, 90), (1, 0, 0), (0, 1, 0)),  # yaw 90: nose east
        ((0, 30, 0), (0, math.cos(math.pi / 6), 0.5), (-1, 0, 0)),  # pitch up: nose up
        ((30, 0, 0), (0, 1, 0), (-math.cos(math.pi / 6), 0, 0.5)),  # roll right: left wing up
    ],
)
def test_attitude_becomes_an_enu_orientation(
    attitude: tuple[float, float, float], nose: tuple[float, ...], left_wing: tuple[float, ...]
) -> None:
    q = channels.enu_orientation(*attitude)
    assert rotate(q, (1, 0, 0)) == pytest.approx(nose, abs=1e-9)
    assert rotate(q, (0, 1, 0)) == pytest.approx(left_wing, abs=1e-9)


def test_a_pose_stands_at_the_last_position() -> None:
    tr = Translator()
    tr.translate(sample("uav/2/telemetry/position", Position(north_m=3, east_m=4, down_m=-5)))
    out = by_topic(tr.translate(sample("uav/2/telemetry/attitude", Attitude(yaw_deg=90))))
    check(list(out.values()))
    pose = json.loads(out["/uav/2/pose"].data)
    assert pose["frame_id"] == "uav/2/home"
    assert pose["pose"]["position"] == {"x": 4.0, "y": 3.0, "z": 5.0}


def test_frames_become_raw_or_compressed_images_beside_their_pose() -> None:
    pixels = bytes(range(256)) * 9  # 48 x 16 bgr8
    frame = CameraFrame(vehicle="1", camera="nir", seq=7, width=48, height=16, encoding="bgr8",
                        data=pixels, capture_s=1_797_000_000.5,
                        pose=messages.Pose(yaw_deg=5))  # fmt: skip
    out = by_topic(Translator().translate(sample("uav/1/camera/nir", frame)))
    check(list(out.values()))
    image = json.loads(out["/uav/1/camera/nir/image"].data)
    shape = (image["width"], image["height"], image["step"], image["encoding"])
    assert shape == (48, 16, 144, "bgr8")
    assert base64.b64decode(image["data"]) == pixels
    assert image["timestamp"] == {"sec": 1_797_000_000, "nsec": 500_000_000}
    info = json.loads(out["/uav/1/camera/nir"].data)
    assert (info["seq"], info["pose"]["yaw_deg"], info["data"]) == (7, 5.0, "")
    jpeg = msgspec.structs.replace(frame, encoding="jpeg", data=b"\xff\xd8jpeg")
    out = by_topic(Translator().translate(sample("uav/1/camera/rgb", jpeg)))
    check(list(out.values()))
    assert json.loads(out["/uav/1/camera/rgb/compressed"].data)["format"] == "jpeg"


def test_commands_acks_and_products_are_decoded() -> None:
    tr = Translator()
    cmd = Command(id="c1", source="croprow", args={"alt_m": 2})
    signed = signing.frame(signing.attachment("croprow", 1, b"\0" * 16), messages.encode(cmd))
    thesis = b'{"command": "takeOff", "args": {"z": 10}}'
    for key, payload in [("uav/1/cmd/takeoff", messages.encode(cmd)),
                         ("uav/1/cmd/takeoff", signed), ("uav/*/cmd/rtl", thesis)]:  # fmt: skip
        out = by_topic(tr.translate(sample(key, payload)))
        check(list(out.values()))
        assert channels.decode_raw(out["/zenoh/" + key].data).payload == payload
        assert out["/" + key].channel.schema_name == "uav_fabric.Command"
    ack = Ack(id="c1", command="takeoff", status="done", vehicle="1", source="croprow")
    out = by_topic(tr.translate(sample("uav/1/ack/croprow", ack)))
    assert json.loads(out["/uav/1/ack/croprow"].data)["status"] == "done"
    reading = NdviReading(vehicle="1", seq=3, mean=0.4)
    out = by_topic(tr.translate(sample("uav/1/data/ndvi/reading", reading)))
    check(list(out.values()))
    assert out["/uav/1/data/ndvi/reading"].channel.schema_name == "uav_fabric.NdviReading"
    free = by_topic(tr.translate(sample("uav/1/data/mine/thing", messages.encode([1, 2]))))
    assert json.loads(free["/uav/1/data/mine/thing"].data) == {"value": [1, 2]}
    assert free["/uav/1/data/mine/thing"].channel.schema_name == "uav_fabric.Product"
    assert not tr.undecodable


def test_a_payload_that_does_not_decode_is_kept_raw_and_counted() -> None:
    tr = Translator()
    out = tr.translate(sample("uav/1/telemetry/position", b"\xc1 not msgpack"))
    assert [m.channel.topic for m in out] == ["/zenoh/uav/1/telemetry/position"]
    out = tr.translate(sample("uav/1/cmd/ARM", b"{}"))  # not a key of the fabric: raw only
    assert [m.channel.topic for m in out] == ["/zenoh/uav/1/cmd/ARM"]
    assert tr.undecodable == {"uav/1/telemetry/position": 1, "uav/1/cmd/ARM": 1}


KEYS = ["uav/1/telemetry/position", "uav/1/telemetry/attitude", "uav/1/telemetry/status",
        "uav/1/cmd/goto", "uav/*/cmd/rtl", "uav/1/ack/croprow", "uav/1/camera/nir",
        "uav/1/data/ndvi/reading", "uav/1/data/croprow/rows", "uav/1/data/x/y"]  # fmt: skip


@given(st.sampled_from(KEYS), st.binary(max_size=300), st.none() | st.binary(max_size=40))
def test_any_bytes_on_any_key_replay_exactly(key: str, payload: bytes, att: bytes | None) -> None:
    out = Translator().translate(Sample(key, payload, att, T0))
    raw = channels.decode_raw(out[0].data)
    assert (out[0].channel.topic, raw.payload, raw.attachment) == ("/zenoh/" + key, payload, att)
    assert channels.raw_key(out[0].channel.topic, out[0].channel.metadata) == key


def test_presence_has_its_channel() -> None:
    m = Translator().presence("agent", "ndvi-1", True, T0)
    check([m])
    assert (m.channel.topic, json.loads(m.data)["online"]) == ("/fabric/presence", True)


# --- what is subscribed to, kept and replayed --------------------------------------------


def test_subscriptions_take_cameras_only_when_asked() -> None:
    base = ["uav/*/telemetry/*", "uav/*/cmd/*", "uav/*/ack/*", "uav/*/data/*/*"]
    assert channels.subscriptions((), None) == base
    assert channels.subscriptions((), ()) == [*base, "uav/*/camera/*"]
    assert channels.subscriptions(("1", "2"), ("nir",)) == [*base, "uav/1/camera/nir",
                                                             "uav/2/camera/nir"]  # fmt: skip


def test_a_vehicle_filter_keeps_fleet_commands() -> None:
    assert channels.wanted("uav/3/telemetry/gps", ())
    assert channels.wanted("uav/1/telemetry/gps", ("1",))
    assert not channels.wanted("uav/2/telemetry/gps", ("1",))
    assert channels.wanted("uav/*/cmd/rtl", ("1",))
    assert not channels.wanted("uav/1/cmd/ARM", ("1",))
    assert keys.parse_sample("uav/*/cmd/rtl") == keys.Key("cmd", "*", "rtl")


@pytest.mark.parametrize(
    ("key", "default", "with_acks", "with_commands", "without_products"),
    [
        ("uav/1/telemetry/position", True, True, True, True),
        ("uav/1/camera/nir", True, True, True, True),
        ("uav/1/data/ndvi/reading", True, True, True, False),
        ("uav/1/ack/croprow", False, True, False, False),
        ("uav/1/cmd/takeoff", False, False, True, False),
        ("uav/*/cmd/rtl", False, False, True, False),
        ("uav/1/cmd/ARM", False, False, False, False),  # not a fabric key: never
    ],
)
def test_replay_never_sends_commands_unless_asked(
    key: str, default: bool, with_acks: bool, with_commands: bool, without_products: bool
) -> None:
    assert channels.replayed(key, ()) is default
    assert channels.replayed(key, (), acks=True) is (default or with_acks)
    assert channels.replayed(key, (), commands=True) is (default or with_commands)
    assert channels.replayed(key, (), products=False) is without_products


def test_replay_follows_the_vehicle_filter() -> None:
    assert not channels.replayed("uav/2/telemetry/position", ("1",))
    assert channels.replayed("uav/1/telemetry/position", ("1",))
