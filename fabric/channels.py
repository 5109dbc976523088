"""The fabric's traffic as Foxglove channels: which channels, schemas and messages each
sample makes (sans-IO), shared by ``uav record``, ``uav replay`` and ``uav foxglove``.

Theory of operation. Each sample received on a fabric key becomes JSON messages (Foxglove
reads JSON with JSON Schema on every data source), each on a channel (topic + schema):

- the **raw** channel ``/zenoh/<key>`` (schema ``uav_fabric.Sample``) keeps the sample's
  bytes exactly, payload and attachment (base64 in JSON). ``uav replay`` puts them back on
  ``<key>``: byte for byte, whatever the payload holds (msgpack, the thesis JSON, a signed
  frame, fields this version does not know);
- the **decoded** channel ``/<key>`` shows the payload as JSON with the JSON Schema of its
  msgspec type (``uav_fabric.Position``, ``uav_fabric.Command``, ...);
- Foxglove's well-known schemas where they fit: ``foxglove.LocationFix`` for positions
  (``/uav/<id>/location``, for the Map panel), ``foxglove.PoseInFrame`` for attitude
  (``/uav/<id>/pose``: the orientation in ENU, at the last position's local ENU offset
  from home, in frame ``uav/<id>/home``), ``foxglove.RawImage`` (``bgr8``, ``mono8``) or
  ``foxglove.CompressedImage`` (``jpeg``) for camera frames (``/uav/<id>/camera/<name>/
  image`` or ``.../compressed``; the decoded channel keeps the frame's pose and times).

Schemas are generated from the msgspec types and made loadable by Foxglove
(:mod:`fabric.schemas`). A payload that does not decode as its key's type still gets its raw
message; its decoded ones are left out and counted in ``Translator.undecodable``.
"""

from __future__ import annotations

import math
import zlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
from msgspec import Struct

from fabric import keys, messages, signing
from fabric.errors import DecodeError, InvalidKeyError
from fabric.messages import (
    Ack,
    AgentStatus,
    Attitude,
    CameraFrame,
    Command,
    CropRowDetection,
    NdviReading,
    Position,
)
from fabric.schemas import (
    FOXGLOVE_TYPES,
    Color,
    CompressedImage,
    LocationFix,
    PoseInFrame,
    PoseValue,
    Quaternion,
    RawImage,
    Time,
    Vector3,
    schema_of,
)

RAW_PREFIX = "/zenoh/"
RAW_SCHEMA = "uav_fabric.Sample"
PRESENCE_TOPIC = "/fabric/presence"
KEY_METADATA = "key"  # every channel's metadata names the fabric key it comes from


@dataclass(frozen=True, slots=True)
class Sample:
    """One sample as it arrived: its key, bytes, and log time (ns since the Unix epoch,
    from its zenoh timestamp; ``stamped`` False: the receive time, it had none)."""

    key: str
    payload: bytes
    attachment: bytes | None
    log_ns: int
    stamped: bool = True


@dataclass(frozen=True, slots=True)
class Channel:
    topic: str
    schema_name: str
    schema: bytes  # JSON Schema, UTF-8
    key: str = ""  # the fabric key (or pattern) it comes from
    message_encoding: str = "json"
    schema_encoding: str = "jsonschema"

    @property
    def metadata(self) -> dict[str, str]:
        return {KEY_METADATA: self.key} if self.key else {}


@dataclass(frozen=True, slots=True)
class ChannelMessage:
    channel: Channel
    data: bytes
    log_ns: int


# --- what is recorded --------------------------------------------------------------------


class RawSample(Struct, omit_defaults=True):
    """A sample's bytes exactly, as the raw channel holds them."""

    payload: bytes
    attachment: bytes | None = None


class Presence(Struct):
    """A vehicle or agent came online or went offline (liveliness)."""

    kind: str
    name: str
    online: bool


# a Map panel colour per vehicle
PALETTE = (
    (0.29, 0.56, 0.89), (0.95, 0.45, 0.13), (0.18, 0.69, 0.35), (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.74, 0.74, 0.13),
)  # fmt: skip
PRODUCT_TYPES: dict[str, type[Struct]] = {
    "reading": NdviReading,
    "rows": CropRowDetection,
    "state": AgentStatus,  # every agent's own state (agents.runtime)
    "camera": AgentStatus,  # an agent's camera condition
    "camera-red": AgentStatus,
    "control": AgentStatus,  # the vehicle's stop_agents notices
}


def schema_name(kind: type[Any]) -> str:
    """``foxglove.<Type>`` for Foxglove's well-known schemas, ``uav_fabric.<Type>`` else."""
    if kind is RawSample:
        return RAW_SCHEMA
    return ("foxglove." if kind in FOXGLOVE_TYPES else "uav_fabric.") + kind.__name__


GENERIC_PRODUCT = "uav_fabric.Product"
_GENERIC_SCHEMA = b'{"title":"uav_fabric.Product","type":"object","properties":{}}'


# --- what goes where ---------------------------------------------------------------------


def subscriptions(vehicles: Sequence[str], cameras: Sequence[str] | None) -> list[str]:
    """The key expressions to subscribe to: every telemetry topic, command, ack and agent
    product of the fleet (``vehicles`` filters them by :func:`wanted`), and with
    ``cameras`` (empty: every camera) the frames of those cameras of those vehicles."""
    out = [keys.telemetry(keys.ALL), keys.cmd(keys.ALL, keys.ALL), keys.ack(keys.ALL, keys.ALL),
           keys.data(keys.ALL, keys.ALL, keys.ALL)]  # fmt: skip
    if cameras is not None:
        for vehicle in vehicles or [keys.ALL]:
            out += [keys.camera(vehicle, name) for name in cameras or [keys.ALL]]
    return out


def wanted(key: str, vehicles: Sequence[str]) -> bool:
    """Whether a sample on ``key`` is of one of ``vehicles`` (empty: all). A fleet command
    (``uav/*/cmd/...``) is of every vehicle; a key the fabric does not define is kept only
    when every vehicle is."""
    if not vehicles:
        return True
    try:
        vehicle = keys.parse_sample(key).vehicle
    except InvalidKeyError:
        return False
    return vehicle == keys.ALL or vehicle in vehicles


def replayed(
    key: str,
    vehicles: Sequence[str],
    *,
    commands: bool = False,
    acks: bool = False,
    products: bool = True,
) -> bool:
    """Whether ``uav replay`` puts a recorded sample on ``key`` back on the fabric:
    telemetry and camera frames, agent products unless ``products`` is False, acks and
    commands only when asked (a replay must not make an aircraft move); never a key the
    fabric does not define."""
    try:
        kind = keys.parse_sample(key).kind
    except InvalidKeyError:
        return False
    allowed = {"telemetry": True, "camera": True, "data": products, "ack": acks, "cmd": commands}
    return allowed.get(kind, False) and wanted(key, vehicles)


def raw_key(channel_topic: str, metadata: dict[str, str]) -> str:
    """The fabric key a raw channel's messages are replayed on."""
    return metadata.get(KEY_METADATA) or channel_topic.removeprefix(RAW_PREFIX)


def decode_raw(data: bytes) -> RawSample:
    """A raw channel's message; :class:`DecodeError` when it is not one."""
    return messages.decode(data, RawSample, "json")


def stamp(log_ns: int) -> Time:
    return Time(sec=log_ns // 1_000_000_000, nsec=log_ns % 1_000_000_000)


def enu_orientation(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Quaternion:
    """The body (forward-left-up) orientation in ENU of an aircraft attitude given the
    aerospace way (forward-right-down body in NED; yaw clockwise from north): roll stays,
    pitch changes sign, yaw becomes 90° - yaw (REP 103, as MAVROS converts it)."""
    r, p, y = math.radians(roll_deg), -math.radians(pitch_deg), math.radians(90.0 - yaw_deg)
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                      z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)  # fmt: skip


def vehicle_color(vehicle: str) -> Color:
    numbered = vehicle.isdigit() and int(vehicle) > 0
    index = int(vehicle) - 1 if numbered else zlib.crc32(vehicle.encode())
    r, g, b = PALETTE[index % len(PALETTE)]
    return Color(r=r, g=g, b=b, a=1.0)


class Translator:
    """Samples in, channel messages out. Keeps each vehicle's last position (for the pose
    of its attitude) and one :class:`Channel` per topic."""

    def __init__(self) -> None:
        self._positions: dict[str, Position] = {}
        self._channels: dict[tuple[str, str], Channel] = {}
        self.undecodable: Counter[str] = Counter()  # by key

    def channel(self, topic: str, name: str, kind: type[Any] | None, key: str) -> Channel:
        found = self._channels.get((topic, name))
        if found is None:
            schema = schema_of(kind, name) if kind is not None else _GENERIC_SCHEMA
            found = self._channels[(topic, name)] = Channel(topic, name, schema, key)
        return found

    def _message(self, topic: str, value: Any, key: str, log_ns: int) -> ChannelMessage:
        kind = type(value)
        channel = self.channel(topic, schema_name(kind), kind, key)
        return ChannelMessage(channel, msgspec.json.encode(value), log_ns)

    def translate(self, sample: Sample) -> list[ChannelMessage]:
        """The raw message of ``sample``, then its decoded ones."""
        raw = RawSample(payload=sample.payload, attachment=sample.attachment)
        out = [self._message(RAW_PREFIX + sample.key, raw, sample.key, sample.log_ns)]
        try:
            out += self._decoded(keys.parse_sample(sample.key), sample)
        except (DecodeError, InvalidKeyError, signing.SignatureError, msgspec.MsgspecError,
                RecursionError, TypeError, ValueError):  # fmt: skip
            self.undecodable[sample.key] += 1
        return out

    def presence(self, kind: str, name: str, online: bool, log_ns: int) -> ChannelMessage:
        return self._message(PRESENCE_TOPIC, Presence(kind, name, online), "", log_ns)

    def _decoded(self, key: keys.Key, sample: Sample) -> list[ChannelMessage]:
        topic, payload, t = "/" + sample.key, sample.payload, sample.log_ns
        if key.kind == "telemetry":
            value: Any = messages.decode(payload, messages.TELEMETRY_TYPES[key.name])
            return [self._message(topic, value, sample.key, t), *self._geometry(key, value, t)]
        if key.kind == "cmd":
            if payload[:1] == signing.FRAMED:
                payload = signing.unframe(payload)[1]
            return [self._message(topic, messages.decode(payload, Command), sample.key, t)]
        if key.kind == "ack":
            return [self._message(topic, messages.decode(payload, Ack), sample.key, t)]
        if key.kind == "camera":
            return self._frame(key, sample)
        kind = PRODUCT_TYPES.get(key.name)
        if kind is not None:
            return [self._message(topic, messages.decode(payload, kind), sample.key, t)]
        return [self._product(topic, sample)]

    def _product(self, topic: str, sample: Sample) -> ChannelMessage:
        """A product of a type this module does not know, as the JSON of its payload."""
        if messages.sniff(sample.payload) == "json":
            value = msgspec.json.decode(sample.payload)
        else:
            value = msgspec.msgpack.decode(sample.payload)
        data = msgspec.json.encode(value if isinstance(value, dict) else {"value": value})
        channel = self.channel(topic, GENERIC_PRODUCT, None, sample.key)
        return ChannelMessage(channel, data, sample.log_ns)

    def _geometry(self, key: keys.Key, value: Any, log_ns: int) -> list[ChannelMessage]:
        vehicle, base = key.vehicle, f"/{keys.ROOT}/{key.vehicle}"
        if isinstance(value, Position):
            self._positions[vehicle] = value
            fix = LocationFix(
                timestamp=stamp(log_ns), frame_id=f"{keys.ROOT}/{vehicle}", latitude=value.lat_deg,
                longitude=value.lon_deg, altitude=value.alt_msl_m, position_covariance=[0.0] * 9,
                position_covariance_type=0, heading=math.radians(value.heading_deg),
                color=vehicle_color(vehicle),
            )  # fmt: skip
            return [self._message(f"{base}/location", fix, keys.telemetry(vehicle, key.name),
                                  log_ns)]  # fmt: skip
        if isinstance(value, Attitude):
            pos = self._positions.get(vehicle, Position())
            pose = PoseInFrame(
                timestamp=stamp(log_ns), frame_id=f"{keys.ROOT}/{vehicle}/home",
                pose=PoseValue(position=Vector3(x=pos.east_m, y=pos.north_m, z=-pos.down_m),
                               orientation=enu_orientation(value.roll_deg, value.pitch_deg,
                                                           value.yaw_deg)),
            )  # fmt: skip
            return [self._message(f"{base}/pose", pose, keys.telemetry(vehicle, key.name), log_ns)]
        return []

    def _frame(self, key: keys.Key, sample: Sample) -> list[ChannelMessage]:
        frame = messages.decode(sample.payload, CameraFrame)
        topic, t = "/" + sample.key, sample.log_ns
        when = stamp(round(frame.capture_s * 1e9)) if frame.capture_s > 0 else stamp(t)
        frame_id = f"{keys.ROOT}/{key.vehicle}/camera/{key.name}"
        image: Any
        if frame.encoding == "jpeg":
            image = CompressedImage(timestamp=when, frame_id=frame_id, data=frame.data,
                                    format="jpeg")  # fmt: skip
            suffix = "compressed"
        else:
            step = frame.width * (3 if frame.encoding == "bgr8" else 1)
            image = RawImage(timestamp=when, frame_id=frame_id, width=frame.width,
                             height=frame.height, encoding=frame.encoding, step=step,
                             data=frame.data)  # fmt: skip
            suffix = "image"
        info = msgspec.structs.replace(frame, data=b"")
        return [self._message(topic, info, sample.key, t),
                self._message(f"{topic}/{suffix}", image, sample.key, t)]  # fmt: skip
