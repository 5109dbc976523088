"""Every wire type of the fabric as a msgspec Struct, and their codecs.

Commands are strict (unknown fields refused, bounds checked); telemetry and products are
lenient (unknown fields ignored, every field defaulted) so that they can evolve without
breaking older readers. The default encoding is msgpack; every payload also decodes
from JSON, and a command's ack answers in the encoding the command came in. Decoders are
built once at import. Every decode failure raises :class:`fabric.errors.DecodeError`
whose message names the offending field (``$.args.alt_m``).
"""

from __future__ import annotations

import contextlib
import json
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta, Struct

from fabric.errors import DecodeError
from fabric.salvage import Salvaged
from fabric.salvage import identity as salvaged_identity

Encoding = Literal["msgpack", "json"]
AckStatus = Literal["queued", "executing", "done", "rejected", "failed", "expired", "superseded"]
TERMINAL: frozenset[str] = frozenset({"done", "rejected", "failed", "expired", "superseded"})

MAX_PAYLOAD_BYTES = 64 * 1024
"""Commands larger than this are refused before decoding (a flood cannot cost memory)."""

NameStr = Annotated[str, Meta(pattern=r"^[a-z0-9][a-z0-9_-]{0,31}$")]
IdStr = Annotated[str, Meta(max_length=64)]
Priority = Annotated[int, Meta(ge=0, le=255)]
TtlS = Annotated[float, Meta(gt=0, le=86_400)]


# --- commands ----------------------------------------------------------------------------


class Command(Struct, forbid_unknown_fields=True, omit_defaults=True):
    """The command envelope published on ``uav/<id>/cmd/<name>``.

    ``id`` is unique per source (empty: the vehicle assigns one and cannot deduplicate);
    ``args`` is validated later against the command's own schema; ``priority`` arbitrates
    motion between sources (higher wins); ``ttl_s`` bounds how old the command may be
    when it would execute (measured from ``issued_at``, unix seconds, or from arrival).
    ``command`` is the thesis form's name field (``{"command": "takeOff", "args": ...}``).
    """

    id: IdStr = ""
    source: NameStr = "anonymous"
    args: dict[str, Any] = {}
    priority: Priority = 0
    ttl_s: TtlS | None = None
    issued_at: float | None = None
    command: Annotated[str, Meta(max_length=64)] | None = None


class Ack(Struct, omit_defaults=True, kw_only=True):
    """Every status change of a command, on ``uav/<id>/ack/<source>``."""

    id: str
    command: str
    status: AckStatus
    vehicle: str = ""
    source: str = ""
    detail: str = ""
    result: dict[str, Any] | None = None
    at: float = 0.0  # unix seconds when the vehicle agent emitted it

    @property
    def terminal(self) -> bool:
        return self.status in TERMINAL


# Thesis (Drone-Control) command names and argument names -> ours. setPosition's x, y, z
# are taken as MAVLink LOCAL_NED (north, east, down) as its framework forwarded them.
COMMAND_ALIASES: dict[str, str] = {
    "takeOff": "takeoff",
    "setPosition": "set_position",
    "getPosition": "get_position",
    "setSpeed": "set_speed",
    "RTL": "rtl",
    "land": "land",
    "arm": "arm",
    "disarm": "disarm",
    "setVelocity": "set_velocity",
    "setMode": "set_mode",
    "setYaw": "set_yaw",
    "moveBy": "move_by",
    "getState": "get_state",
    "stopAgents": "stop_agents",
    "setServo": "set_servo",
}
ARG_ALIASES: dict[str, dict[str, str]] = {
    "takeoff": {"z": "alt_m", "alt": "alt_m", "altitude": "alt_m"},
    "set_position": {"x": "north_m", "y": "east_m", "z": "down_m"},
    "set_speed": {"groundSpeed": "ground_m_s", "airSpeed": "air_m_s"},
    "goto": {"lat": "lat_deg", "lon": "lon_deg", "alt": "alt_m"},
}


def canonical_command(name: str) -> str:
    """The snake_case name for ``name`` or a thesis alias of it (unknown names unchanged)."""
    return COMMAND_ALIASES.get(name, name)


def canonical_args(command: str, args: dict[str, Any]) -> dict[str, Any]:
    """``args`` with thesis argument names renamed; a clash with the real name is an error."""
    aliases = ARG_ALIASES.get(command)
    if not aliases:
        return args
    out: dict[str, Any] = {}
    for key, value in args.items():
        real = aliases.get(key, key)
        if real in out:
            raise DecodeError(f"argument given twice (as an alias too) - at `$.args.{real}`")
        out[real] = value
    return out


class DecodedCommand(Struct, frozen=True):
    """A command as the vehicle agent sees it: canonical name, envelope, encoding."""

    name: str
    command: Command
    encoding: Encoding


# --- telemetry ---------------------------------------------------------------------------


class Telemetry(Struct, kw_only=True):
    """Base of telemetry samples: autopilot time and the fabric's (zenoh) time."""

    time_boot_s: float = 0.0  # autopilot clock (MAVLink time_boot_ms / 1000)
    stamp_s: float = 0.0  # unix seconds of the zenoh timestamp the sample was put with


class Position(Telemetry, kw_only=True):
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    alt_rel_m: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    heading_deg: float = 0.0


class Attitude(Telemetry, kw_only=True):
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_rate_deg_s: float = 0.0
    pitch_rate_deg_s: float = 0.0
    yaw_rate_deg_s: float = 0.0


class Velocity(Telemetry, kw_only=True):
    north_m_s: float = 0.0
    east_m_s: float = 0.0
    down_m_s: float = 0.0
    ground_speed_m_s: float = 0.0
    air_speed_m_s: float = 0.0
    climb_m_s: float = 0.0


class Battery(Telemetry, kw_only=True):
    voltage_v: float = 0.0
    current_a: float = 0.0
    remaining_pct: float = -1.0  # -1: the autopilot does not estimate it
    consumed_mah: float = 0.0


class Gps(Telemetry, kw_only=True):
    fix_type: int = 0  # GPS_FIX_TYPE: 3 = 3D fix
    satellites: int = 0
    hdop: float = 99.99
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0


class Status(Telemetry, kw_only=True):
    mode: str = "UNKNOWN"
    armed: bool = False
    link: Literal["ok", "lost"] = "lost"
    landed: bool = True
    system_status: str = ""
    last_text: str = ""  # last STATUSTEXT from the autopilot
    controller: str = ""  # the source holding motion control, if any
    rejected: dict[str, int] = {}  # counters of refused input, by reason
    conflict: str = ""  # another vehicle agent answers for this id in this fleet: who
    mission_start: str = ""  # id of the last start_mission accepted ("" none since boot)
    mission_start_agent: str = ""  # the mission agent it names ("": any of this vehicle's)
    # SYS_STATUS's prearm-check health bit: the autopilot's own checks pass (None: the
    # autopilot does not report it)
    prearm_ok: bool | None = None


class Home(Telemetry, kw_only=True):
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    valid: bool = False


TELEMETRY_TYPES: dict[str, type[Telemetry]] = {
    "position": Position,
    "attitude": Attitude,
    "velocity": Velocity,
    "battery": Battery,
    "gps": Gps,
    "status": Status,
    "home": Home,
}


class AgentIdentity(Struct, kw_only=True):
    """Which vehicle agent answers for a vehicle: where it runs (one per vehicle id)."""

    host: str = ""
    pid: int = 0
    zid: str = ""  # its zenoh session id
    fleet: str = ""


class VehicleState(Struct, kw_only=True):
    """The full current state, the answer to a query on ``uav/<id>/state``."""

    vehicle: str
    position: Position = msgspec.field(default_factory=Position)
    attitude: Attitude = msgspec.field(default_factory=Attitude)
    velocity: Velocity = msgspec.field(default_factory=Velocity)
    battery: Battery = msgspec.field(default_factory=Battery)
    gps: Gps = msgspec.field(default_factory=Gps)
    status: Status = msgspec.field(default_factory=Status)
    home: Home = msgspec.field(default_factory=Home)
    queued: dict[str, int] = {}  # commands waiting, per source
    commands: list[str] = []  # the command names this vehicle agent knows
    updated_s: float = 0.0
    agent: AgentIdentity = msgspec.field(default_factory=AgentIdentity)


# --- camera frames and agent products ----------------------------------------------------


class Pose(Struct, kw_only=True):
    """Where the camera was at capture time (vehicle pose + camera mount)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_rel_m: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    tilt_deg: float = 0.0  # camera tilt from nadir (thesis beta)
    hfov_deg: float = 0.0  # horizontal field of view (thesis alpha); 0 = unknown
    vfov_deg: float = 0.0  # field of view along the image height; 0 = unknown
    gimbal_yaw_deg: float = 0.0  # the camera's yaw relative to the nose (yaw_deg)


class CameraFrame(Struct, kw_only=True):
    """One frame on ``uav/<id>/camera/<name>``: raw pixels or JPEG, with pose and time."""

    vehicle: str = ""
    camera: str = ""
    seq: int = 0
    capture_s: float = 0.0  # unix seconds (wall clock of the capturing host)
    width: int = 0
    height: int = 0
    encoding: Literal["bgr8", "mono8", "jpeg"] = "bgr8"
    data: bytes = b""
    pose: Pose | None = None
    # the autopilot's clock at capture (seconds since boot, as time_boot_ms / 1000 of its
    # telemetry): the clock frames and telemetry share, also under the simulator's --speedup
    time_boot_s: float | None = None


class NdviReading(Struct, kw_only=True):
    """One geotagged per-frame vegetation-index mean, ``uav/<id>/data/ndvi/reading``."""

    vehicle: str = ""
    seq: int = 0
    capture_s: float = 0.0
    time_boot_s: float = 0.0  # autopilot clock at capture (the geotag's time)
    index: str = "gndvi"
    mean: float | None = None  # None when the frame had no valid pixel
    valid_px: int = 0
    excluded_px: int = 0  # zero denominators
    vegetation_fraction: float = 0.0
    vegetation_mean: float | None = None  # mean index of the vegetation pixels only
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_rel_m: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    spray_rate: float | None = None


class RowLine(Struct, kw_only=True):
    """A detected crop row in image pixels: a polyline top to bottom, with confidence."""

    points: list[tuple[float, float]] = []
    confidence: float = 0.0


class CropRowDetection(Struct, kw_only=True):
    """One frame's rows, ``uav/<id>/data/croprow/rows``."""

    vehicle: str = ""
    seq: int = 0
    capture_s: float = 0.0
    width: int = 0
    height: int = 0
    rows: list[RowLine] = []
    selected: int | None = None  # index into rows of the row nearest the image centre
    lateral_offset_m: float | None = None
    heading_error_deg: float | None = None


class AgentStatus(Struct, kw_only=True):
    """An agent's state and last event, ``uav/<id>/data/<agent>/state``."""

    agent: str = ""
    vehicle: str = ""
    state: str = ""
    detail: str = ""
    at: float = 0.0
    counters: dict[str, int] = {}


class LogRecord(Struct, kw_only=True):
    """A record appended to the vehicle's flight log by the ``log`` command."""

    source: str = ""
    at: float = 0.0
    record: dict[str, Any] = {}


# --- codecs ------------------------------------------------------------------------------

T = TypeVar("T")

_msgpack_encoder = msgspec.msgpack.Encoder()
_json_encoder = msgspec.json.Encoder()
_command_msgpack = msgspec.msgpack.Decoder(Command)
_command_json = msgspec.json.Decoder(Command)
_any_msgpack = msgspec.msgpack.Decoder()
_any_json = msgspec.json.Decoder()
_decoders: dict[type[Any], tuple[Any, Any]] = {}
_JSON_SPACE = frozenset((b" ", b"\t", b"\n", b"\r", b"\x0b", b"\x0c"))  # bytes.lstrip()'s
_BOM = b"\xef\xbb\xbf"  # a msgpack command never starts with 0xef (a negative fixint)


def sniff(payload: bytes) -> Encoding:
    """JSON if the payload starts (after whitespace) with ``{``, else msgpack.

    A msgpack command is a map (first byte 0x80-0x8f, 0xde or 0xdf), never 0x7b.
    """
    first = payload[:1]
    if first == b"{":
        return "json"
    if payload[:3] == _BOM:
        return "json"  # refused by the decoder, and answered in JSON
    if first not in _JSON_SPACE:
        return "msgpack"  # without copying the payload, as lstrip() would
    return "json" if payload.lstrip()[:1] == b"{" else "msgpack"


def encode(value: Any, encoding: Encoding = "msgpack") -> bytes:
    if encoding == "json":
        return _json_encoder.encode(value)
    return _msgpack_encoder.encode(value)


def _pair(kind: type[T]) -> tuple[Any, Any]:
    pair = _decoders.get(kind)
    if pair is None:
        pair = (msgspec.msgpack.Decoder(kind), msgspec.json.Decoder(kind))
        _decoders[kind] = pair
    return pair


def decode(payload: bytes, kind: type[T], encoding: Encoding | None = None) -> T:
    """Decode ``payload`` (msgpack or JSON, sniffed unless given) as ``kind``."""
    enc = encoding or sniff(payload)
    mp, js = _pair(kind)
    try:
        result: T = (js if enc == "json" else mp).decode(payload)
    except (msgspec.MsgspecError, RecursionError, ValueError, TypeError) as exc:
        raise DecodeError(f"{kind.__name__}: {exc}") from None
    return result


def decode_command(payload: bytes, key_name: str) -> DecodedCommand:
    """Decode a command published on ``uav/<id>/cmd/<key_name>``.

    The body's thesis ``command`` field, when present, must name the same command as the
    key (after aliasing); the key is what access control saw, so it is authoritative.
    """
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES} - at `$`")
    enc = sniff(payload)
    if payload[:3] == _BOM:
        raise DecodeError("JSON must not start with a byte order mark (RFC 8259) - at `$`")
    try:
        cmd = (_command_json if enc == "json" else _command_msgpack).decode(payload)
    except (msgspec.MsgspecError, RecursionError, ValueError, TypeError) as exc:
        raise DecodeError(printable(str(exc))) from None
    _refuse_repeated_keys(payload, enc)
    name = canonical_command(key_name)
    if cmd.command is not None and canonical_command(cmd.command) != name:
        raise DecodeError(
            f"body names command {cmd.command!r} but the key names {key_name!r} - at `$.command`"
        )
    args = canonical_args(name, cmd.args)
    if args is not cmd.args:
        cmd = msgspec.structs.replace(cmd, args=args)
    return DecodedCommand(name=name, command=cmd, encoding=enc)


def printable(text: str, limit: int = 400) -> str:
    """``text`` with anything that could start a new line or drive a terminal escaped
    (control characters, line and paragraph separators), cut to ``limit`` characters:
    what goes into a log line or an ack's detail from the network."""
    if len(text) > limit:
        text = text[:limit] + "..."
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _repeated_key(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    for key, value in pairs:
        if key in seen:
            raise DecodeError(f"key {printable(key, 64)!r} given twice in one object - at `$`")
        seen[key] = value
    return seen


def _refuse_repeated_keys(payload: bytes, encoding: Encoding) -> None:
    """A repeated key is refused, not resolved: msgspec would keep the last one, other
    readers (a log, a proxy) the first. JSON commands are rare: every object is checked;
    msgpack, the hot path, at the top level (source, id, priority live there)."""
    if encoding == "json":
        # msgspec read it: what json cannot read (a depth) is not a repeated key
        with contextlib.suppress(ValueError, RecursionError):
            json.loads(payload, object_pairs_hook=_repeated_key)
        return
    first = payload[0]
    declared = first & 0x0F if 0x80 <= first <= 0x8F else int.from_bytes(
        payload[1 : 3 if first == 0xDE else 5], "big")  # fmt: skip
    read = _any_msgpack.decode(payload)
    if isinstance(read, dict) and len(read) != declared:
        raise DecodeError("a key is given twice in the command's map - at `$`")


def salvage(payload: bytes) -> Salvaged | None:
    """Who to answer about a command that failed to decode (see :mod:`fabric.salvage`):
    None when its source cannot be read."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None
    return salvaged_identity(payload, sniff(payload))


def salvage_identity(payload: bytes) -> tuple[str, str, Encoding] | None:
    """:func:`salvage` without its note."""
    found = salvage(payload)
    return None if found is None else (found.source, found.id, found.encoding)
