"""The one module through which pymavlink enters the project: a sans-IO MAVLink 2 codec.

Theory of operation: a :class:`Codec` belongs to one link (one serial port, one TCP
connection). It owns that link's outgoing sequence number and source ids, and a framing
buffer for incoming bytes. ``parse(data)`` accepts any bytes — garbage, partial frames,
bad CRCs, MAVLink 1 or 2 — and returns the messages it could decode; it never raises on
input. Framing is done here (not by pymavlink's own parser) so that a false start byte
inside garbage costs one byte, not the valid frames behind it: on a bad frame we skip
one byte and look again, as a resynchronising receiver should. pymavlink's generated
``decode`` checks lengths and CRC-extra; messages of the ardupilotmega dialect come back
as pymavlink message objects (``msg.get_type()``, ``msg.target_system`` ...).

Build any message by name with :func:`message` (fields left out are zero, as MAVLink 2
extension fields are) and turn it into bytes with :meth:`Codec.encode`. The enums below
are the MAVLink and ArduCopter numbers the project uses; a test pins each against
pymavlink so a dialect update cannot silently change them.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as _dialect

from vehicles.signature import SigningState, Verdict

Message: TypeAlias = Any
"""A decoded pymavlink message: ``get_type()``, ``get_srcSystem()``, fields as attributes."""

_STX_V1 = 0xFE
_STX_V2 = 0xFD
_HEADER_V1 = 6
_HEADER_V2 = 10
_CRC_LEN = 2
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01
_DECODE_ERRORS = (_dialect.MAVError, ValueError, IndexError, TypeError, OverflowError)
_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: STX, len, flags, flags, seq, ids, msgid
_START = re.compile(b"[\xfd\xfe]")  # either start marker (a search stops at the first)
_STARTS = (_STX_V1, _STX_V2)
_CRC = struct.Struct("<H")


class MsgId(IntEnum):
    """Message ids of the messages the project sends or reads."""

    HEARTBEAT = 0
    SYS_STATUS = 1
    SYSTEM_TIME = 2
    SET_MODE = 11
    PARAM_REQUEST_READ = 20
    PARAM_REQUEST_LIST = 21
    PARAM_VALUE = 22
    PARAM_SET = 23
    RADIO_STATUS = 109
    RADIO = 166
    GPS_RAW_INT = 24
    ATTITUDE = 30
    LOCAL_POSITION_NED = 32
    GLOBAL_POSITION_INT = 33
    SERVO_OUTPUT_RAW = 36
    MISSION_ITEM = 39
    MISSION_REQUEST = 40
    MISSION_SET_CURRENT = 41
    MISSION_CURRENT = 42
    MISSION_REQUEST_LIST = 43
    MISSION_COUNT = 44
    MISSION_CLEAR_ALL = 45
    MISSION_ITEM_REACHED = 46
    MISSION_ACK = 47
    MISSION_REQUEST_INT = 51
    REQUEST_DATA_STREAM = 66
    MISSION_ITEM_INT = 73
    VFR_HUD = 74
    COMMAND_INT = 75
    COMMAND_LONG = 76
    COMMAND_ACK = 77
    SET_POSITION_TARGET_LOCAL_NED = 84
    POSITION_TARGET_LOCAL_NED = 85
    SET_POSITION_TARGET_GLOBAL_INT = 86
    POSITION_TARGET_GLOBAL_INT = 87
    BATTERY_STATUS = 147
    EKF_STATUS_REPORT = 193
    HOME_POSITION = 242
    MESSAGE_INTERVAL = 244
    EXTENDED_SYS_STATE = 245
    STATUSTEXT = 253
    SETUP_SIGNING = 256
    GIMBAL_DEVICE_ATTITUDE_STATUS = 285


class MavCmd(IntEnum):
    """MAV_CMD numbers (COMMAND_LONG / COMMAND_INT / mission items)."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    CONDITION_DELAY = 112
    CONDITION_YAW = 115
    DO_SET_MODE = 176
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_SET_RELAY = 181
    DO_SET_SERVO = 183
    DO_REPOSITION = 192
    DO_PAUSE_CONTINUE = 193
    DO_SET_ROI_LOCATION = 195
    DO_MOUNT_CONTROL = 205
    DO_SPRAYER = 216
    PREFLIGHT_REBOOT_SHUTDOWN = 246
    MISSION_START = 300
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    GET_MESSAGE_INTERVAL = 510
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520
    DO_GIMBAL_MANAGER_PITCHYAW = 1000


class MavResult(IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8


class MavParamType(IntEnum):
    """MAV_PARAM_TYPE of PARAM_VALUE (ArduPilot uses the four types of its AP_Param)."""

    UINT8 = 1
    INT8 = 2
    UINT16 = 3
    INT16 = 4
    UINT32 = 5
    INT32 = 6
    UINT64 = 7
    INT64 = 8
    REAL32 = 9
    REAL64 = 10


class MavFrame(IntEnum):
    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8
    BODY_OFFSET_NED = 9
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class TypeMask(IntFlag):
    """POSITION_TARGET_TYPEMASK bits: a set bit means "ignore this field"."""

    X_IGNORE = 1
    Y_IGNORE = 2
    Z_IGNORE = 4
    VX_IGNORE = 8
    VY_IGNORE = 16
    VZ_IGNORE = 32
    AX_IGNORE = 64
    AY_IGNORE = 128
    AZ_IGNORE = 256
    FORCE_SET = 512
    YAW_IGNORE = 1024
    YAW_RATE_IGNORE = 2048


POSITION_IGNORE = TypeMask.X_IGNORE | TypeMask.Y_IGNORE | TypeMask.Z_IGNORE
VELOCITY_IGNORE = TypeMask.VX_IGNORE | TypeMask.VY_IGNORE | TypeMask.VZ_IGNORE
ACCEL_IGNORE = TypeMask.AX_IGNORE | TypeMask.AY_IGNORE | TypeMask.AZ_IGNORE
YAW_IGNORE = TypeMask.YAW_IGNORE | TypeMask.YAW_RATE_IGNORE
MASK_POSITION_ONLY = int(VELOCITY_IGNORE | ACCEL_IGNORE | YAW_IGNORE)
MASK_VELOCITY_ONLY = int(POSITION_IGNORE | ACCEL_IGNORE | YAW_IGNORE)


class CopterMode(IntEnum):
    """ArduCopter flight modes: HEARTBEAT.custom_mode and DO_SET_MODE param 2."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


class ModeFlag(IntFlag):
    """MAV_MODE_FLAG bits of HEARTBEAT.base_mode."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavState(IntEnum):
    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7


class LandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(IntEnum):
    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class MissionResult(IntEnum):
    """MAV_MISSION_RESULT, the type of MISSION_ACK."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


class MissionType(IntEnum):
    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255


class MissionState(IntEnum):
    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class DataStream(IntEnum):
    """MAV_DATA_STREAM ids of REQUEST_DATA_STREAM."""

    ALL = 0
    RAW_SENSORS = 1
    EXTENDED_STATUS = 2
    RC_CHANNELS = 3
    RAW_CONTROLLER = 4
    POSITION = 6
    EXTRA1 = 10
    EXTRA2 = 11
    EXTRA3 = 12


class GpsFix(IntEnum):
    NO_GPS = 0
    NO_FIX = 1
    FIX_2D = 2
    FIX_3D = 3
    DGPS = 4
    RTK_FLOAT = 5
    RTK_FIXED = 6


class SpeedType(IntEnum):
    AIRSPEED = 0
    GROUNDSPEED = 1
    CLIMB_SPEED = 2
    DESCENT_SPEED = 3


class SysSensor(IntFlag):
    """MAV_SYS_STATUS_SENSOR bits of SYS_STATUS."""

    GYRO = 0x1
    ACCEL = 0x2
    MAG = 0x4
    ABSOLUTE_PRESSURE = 0x8
    GPS = 0x20
    ANGULAR_RATE_CONTROL = 0x400
    ATTITUDE_STABILIZATION = 0x800
    YAW_POSITION = 0x1000
    Z_ALTITUDE_CONTROL = 0x2000
    XY_POSITION_CONTROL = 0x4000
    MOTOR_OUTPUTS = 0x8000
    AHRS = 0x200000
    BATTERY = 0x2000000
    PREARM_CHECK = 0x10000000


class EkfFlag(IntFlag):
    ATTITUDE = 1
    VELOCITY_HORIZ = 2
    VELOCITY_VERT = 4
    POS_HORIZ_REL = 8
    POS_HORIZ_ABS = 16
    POS_VERT_ABS = 32
    POS_VERT_AGL = 64
    CONST_POS_MODE = 128
    PRED_POS_HORIZ_REL = 256
    PRED_POS_HORIZ_ABS = 512


class GimbalFlag(IntFlag):
    RETRACT = 1
    NEUTRAL = 2
    ROLL_LOCK = 4
    PITCH_LOCK = 8
    YAW_LOCK = 16
    YAW_IN_VEHICLE_FRAME = 32
    YAW_IN_EARTH_FRAME = 64


MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_ALL = 0
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
GCS_SYSTEM_ID = 255
# ArduPilot's magic param2 values of COMPONENT_ARM_DISARM (not in the MAVLink XML).
FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0


@dataclass
class CodecStats:
    """Counters of what one link's parser has seen."""

    messages: int = 0
    bad_frames: int = 0
    garbage_bytes: int = 0
    unknown_messages: int = 0
    signature_rejected: int = 0  # unsigned, badly signed or replayed, once verifying
    signed: int = 0  # frames that came signed (whether checked or not)


@dataclass(frozen=True)
class _Layout:
    """What building one message class takes, worked out once per class."""

    cls: Any
    zeros: tuple[Any, ...]  # every field's zero, in the constructor's order
    index: dict[str, int]  # field name -> constructor position
    chars: frozenset[str]  # char[] fields (a str is encoded to bytes)
    arrays: tuple[int, ...]  # positions of array fields (each message gets its own list)


_layouts: dict[str, _Layout] = {}


def _layout(name: str) -> _Layout:
    layout = _layouts.get(name)
    if layout is None:
        cls = getattr(_dialect, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            raise KeyError(f"no MAVLink message named {name!r} in the ardupilotmega dialect")
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        pairs = list(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        zeros = tuple(_zero(ftype, lengths[field]) for field, ftype in pairs)
        layout = _Layout(
            cls,
            zeros,
            {field: i for i, (field, _) in enumerate(pairs)},
            frozenset(field for field, ftype in pairs if ftype == "char"),
            tuple(i for i, zero in enumerate(zeros) if isinstance(zero, list)),
        )
        _layouts[name] = layout
    return layout


def _message_class(name: str) -> Any:
    return _layout(name).cls


@dataclass(frozen=True)
class _Packer:
    """How to frame one message class without pymavlink's per-message objects."""

    payload: Any  # struct.Struct of the payload, wire order
    fields: tuple[str, ...]  # attribute names in wire order
    msgid: int
    crc_extra: bytes


_packers: dict[type, _Packer | None] = {}
_MISSING: Any = object()


def _packer(cls: Any) -> _Packer | None:
    """The fast framing of ``cls``; None for classes with array or char fields, which
    pymavlink packs its own way (element by element, raw text attributes)."""
    if cls not in _packers:
        plain = not any(cls.array_lengths) and "char" not in cls.fieldtypes
        _packers[cls] = _Packer(cls.unpacker, tuple(cls.ordered_fieldnames), int(cls.id),
                                bytes((cls.crc_extra,))) if plain else None  # fmt: skip
    return _packers[cls]


_MCRF4XX = getattr(_dialect, "mcrf4xx", None)  # pymavlink's fastcrc, when installed


def _crc(data: bytes) -> int:
    """CRC-16/MCRF4XX as MAVLink uses it: pymavlink's own choice of implementation."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(data, 0xFFFF))
    return int(_dialect.x25crc(data).crc)


def _zero(field_type: str, length: int) -> Any:
    if field_type == "char":
        return b""
    scalar: Any = 0.0 if field_type in ("float", "double") else 0
    return [scalar] * length if length else scalar


def message(name: str, /, **fields: Any) -> Message:
    """Build the message ``name`` (e.g. ``"COMMAND_LONG"``); fields left out are zero.

    Raises KeyError for an unknown name and TypeError for an unknown field: both are
    programming errors, not network input.
    """
    layout = _layouts.get(name) or _layout(name.upper())
    args = list(layout.zeros)
    index = layout.index
    for field, value in fields.items():
        i = index.get(field)
        if i is None:
            unknown = sorted(set(fields) - set(index))
            raise TypeError(f"{name} has no field(s) {unknown}")
        if value is None:
            continue  # zero, as if left out
        args[i] = value.encode() if field in layout.chars and isinstance(value, str) else value
    for i in layout.arrays:
        if args[i] is layout.zeros[i]:
            args[i] = list(args[i])  # a fresh array per message: callers may fill it in
    return layout.cls(*args)


def command_long(
    target_system: int, target_component: int, command: int, params: tuple[float, ...],
    confirmation: int = 0,
) -> Message:  # fmt: skip
    """COMMAND_LONG with its seven ``params``: what every command writes, built without
    :func:`message`'s per-field lookups."""
    return _dialect.MAVLink_command_long_message(
        target_system, target_component, command, confirmation, *params
    )


def message_id(name: str) -> int:
    """The numeric id of the message ``name``."""
    return int(_message_class(name.upper()).id)


def message_name(msgid: int) -> str | None:
    """The name of message ``msgid`` in the dialect, or None when it has none."""
    cls = _dialect.mavlink_map.get(msgid)
    return None if cls is None else str(cls.msgname)


def text_of(value: Any) -> str:
    """A char[] field as str (pymavlink gives str or bytes depending on version)."""
    if isinstance(value, bytes | bytearray):
        return value.split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(value)


def raw_bytes(msg: Message) -> bytes:
    """The exact frame a decoded message arrived in (for forwarding)."""
    return bytes(msg.get_msgbuf())


def _accept_none(_msgid: int) -> bool:
    return False


def _flag_signed(frame: bytes, crc_extra: bytes) -> bytes:
    """An unsigned MAVLink 2 frame with the signed flag set and its CRC redone."""
    body = bytearray(frame[:-_CRC_LEN])
    body[2] |= _IFLAG_SIGNED
    return bytes(body) + _CRC.pack(_crc(bytes(body[1:]) + crc_extra))


def _message_id_of(frame: bytearray) -> int:
    if frame[0] == _STX_V2:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def _frame_length(buf: bytearray, at: int) -> int | None:
    """Length of the frame starting at ``buf[at]`` once it is all buffered, else None."""
    if buf[at] == _STX_V2:
        if len(buf) < at + 3:
            return None
        extra = _SIGNATURE_LEN if buf[at + 2] & _IFLAG_SIGNED else 0
        length = _HEADER_V2 + buf[at + 1] + _CRC_LEN + extra
    else:
        if len(buf) < at + 2:
            return None
        length = _HEADER_V1 + buf[at + 1] + _CRC_LEN
    return length if len(buf) >= at + length else None


class Codec:
    """MAVLink 2 framing and (de)serialisation for one link; no IO, no clock."""

    def __init__(self, src_system: int, src_component: int) -> None:
        self._mav = _dialect.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._buf = bytearray()
        self.stats = CodecStats()
        self.signing: SigningState | None = None  # signs what it encodes
        self._verifier: SigningState | None = None
        self._accept_unsigned: Callable[[int], bool] = _accept_none

    def sign_with(self, signing: SigningState | None) -> None:
        """Sign every frame encoded from now on with ``signing`` (None: stop)."""
        self.signing = signing

    def verify_with(
        self, signing: SigningState | None, accept_unsigned: Callable[[int], bool] | None = None
    ) -> None:
        """Drop frames ``signing`` does not verify (unsigned, forged, replayed or old),
        except those of message ids ``accept_unsigned`` lets through. None: accept all."""
        self._verifier = signing
        self._accept_unsigned = accept_unsigned or _accept_none

    @property
    def src_system(self) -> int:
        return int(self._mav.srcSystem)

    @property
    def src_component(self) -> int:
        return int(self._mav.srcComponent)

    def encode(self, msg: Message) -> bytes:
        """Serialise ``msg`` as a MAVLink 2 frame with this link's ids and next sequence.

        The same bytes as pymavlink's ``msg.pack`` (a test pins that), framed here for
        messages without arrays: pymavlink builds a header object, a bytearray and two
        struct calls per message, a few microseconds on every command.
        """
        mav = self._mav
        packer = _packers.get(type(msg), _MISSING)
        if packer is _MISSING:
            packer = _packer(type(msg))
        signing = self.signing
        if packer is None:
            frame: bytes = msg.pack(mav)
            if signing is not None:
                frame = signing.sign(_flag_signed(frame, bytes((msg.crc_extra,))))
        else:
            payload = packer.payload.pack(*[getattr(msg, f) for f in packer.fields])
            payload = payload.rstrip(b"\0") or payload[:1]  # MAVLink 2 trims trailing zeros
            msgid = packer.msgid
            flags = _IFLAG_SIGNED if signing is not None else 0
            head = _HEADER.pack(_STX_V2, len(payload), flags, 0, mav.seq, mav.srcSystem,
                                mav.srcComponent, msgid & 0xFFFF, msgid >> 16)  # fmt: skip
            body = head + payload
            frame = body + _CRC.pack(_crc(body[1:] + packer.crc_extra))
            if signing is not None:
                frame = signing.sign(frame)
        mav.seq = (mav.seq + 1) % 256
        return frame

    def pack(self, name: str, /, **fields: Any) -> bytes:
        """Shorthand for ``encode(message(name, **fields))``."""
        return self.encode(message(name, **fields))

    def parse(self, data: bytes) -> list[Message]:
        """Feed received bytes; return every complete message decoded. Never raises.

        The buffer is walked with an offset and cut once at the end: deleting each frame
        from its front would move the rest of it every time, so that a large read (an
        agent that fell behind) cost the square of its length."""
        buf = self._buf
        buf.extend(data)
        out: list[Message] = []
        at = 0
        while True:
            at = self._next_start(at)
            frame_len = _frame_length(buf, at) if at < len(buf) else None
            if frame_len is None:
                del buf[:at]
                at = 0
                if self._resync():
                    continue
                return out
            frame = buf[at : at + frame_len]
            msg = self._decode(frame)
            if msg is None:
                self.stats.bad_frames += 1
                at += 1
                continue
            at += frame_len
            if frame[0] == _STX_V2 and frame[2] & _IFLAG_SIGNED:
                self.stats.signed += 1
            if self._verifier is not None and not self._verified(frame, msg):
                self.stats.signature_rejected += 1
                continue
            self.stats.messages += 1
            out.append(msg)

    def _verified(self, frame: bytearray, msg: Message) -> bool:
        """ArduPilot's rule: a good signature, else a message the link takes unsigned."""
        assert self._verifier is not None
        signed = frame[0] == _STX_V2 and frame[2] & _IFLAG_SIGNED
        if signed:
            verdict = self._verifier.check(bytes(frame), frame[5], frame[6])
        else:
            verdict = Verdict.UNSIGNED
            self._verifier.note(verdict)
        return verdict == Verdict.OK or self._accept_unsigned(int(msg.get_msgId()))

    def _resync(self) -> bool:
        """Waiting on a frame that may be a false start: is a whole valid one behind it?

        A lone start byte in garbage would otherwise hold back the frames after it
        until up to 280 more bytes arrive. Bounded: the buffer is shorter than one
        frame here.
        """
        buf = self._buf
        for i in range(1, len(buf)):
            if buf[i] not in (_STX_V1, _STX_V2):
                continue
            length = _frame_length(buf, i)
            if length is not None and self._decode(buf[i : i + length]) is not None:
                self.stats.bad_frames += 1
                self.stats.garbage_bytes += i
                del buf[:i]
                return True
        return False

    def _next_start(self, at: int) -> int:
        """The first start marker at or after ``at`` (the end of the buffer if none); the
        bytes skipped are counted as garbage."""
        buf = self._buf
        if at < len(buf) and buf[at] in _STARTS:
            return at  # as a rule: frames follow each other
        found = _START.search(buf, at)
        start = found.start() if found is not None else len(buf)
        self.stats.garbage_bytes += start - at
        return start

    def _decode(self, frame: bytearray) -> Message | None:
        if frame[0] == _STX_V2 and frame[2] & ~_IFLAG_SIGNED:
            return None
        if _message_id_of(frame) not in _dialect.mavlink_map:
            # pymavlink returns such frames without checking their CRC (it has no
            # CRC extra for them): treat them as noise, or garbage could pass as one.
            self.stats.unknown_messages += 1
            return None
        try:
            return self._mav.decode(frame)  # a slice of the buffer: the message's own copy
        except _DECODE_ERRORS:
            return None
