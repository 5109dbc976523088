"""A vehicle's MAVLink stream on the fabric, sans IO: frames batched into puts, and the
autopilot's high-rate telemetry thinned to a rate.

Theory of operation. MAVLink frames delimit themselves (start byte, length, CRC), so a
batch is nothing but whole frames one after the other: any MAVLink parser reads a put's
payload as it would a serial port's bytes, and nothing is re-encoded on the way
(sequence numbers and MAVLink 2 signatures survive). A :class:`Batcher` collects the
frames one turn of a loop produced (one read of the autopilot link holds several) and
cuts them into payloads of at most ``max_bytes``: one put per read instead of one per
frame.

A :class:`Throttle` keeps the stream lossless where ground stations need every message
(the command, parameter, mission, fence/rally, file-transfer, log and signing protocols,
heartbeats and status texts, :data:`LOSSLESS`) and passes each other message of one
sender — a telemetry stream, keyed (system, component, message id) — at most
``max_hz`` times a second. QGroundControl asks ArduPilot for 10–50 Hz of attitude and
position; over a radio or a cellular uplink shared with the fabric's commands, a
ground station's display needs less. ``now`` is passed in (monotonic seconds).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vehicles import mavlink as mav

SLACK = 0.25  # of a period: how early a stream's next message may pass
MAX_BATCH_BYTES = 8192  # a few dozen frames: well under zenoh's batch size (64 KiB)
_V1, _V2 = 0xFE, 0xFD

# what a ground station must get whole: its protocols are request/answer or counted
LOSSLESS_NAMES = (
    "HEARTBEAT", "STATUSTEXT", "SET_MODE", "AUTOPILOT_VERSION",
    "HOME_POSITION", "SET_HOME_POSITION", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK",
    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_VALUE",
    "PARAM_SET", "PARAM_EXT_REQUEST_READ", "PARAM_EXT_REQUEST_LIST", "PARAM_EXT_VALUE",
    "PARAM_EXT_SET", "PARAM_EXT_ACK", "MISSION_REQUEST_LIST", "MISSION_REQUEST_PARTIAL_LIST",
    "MISSION_WRITE_PARTIAL_LIST", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "FENCE_POINT",
    "FENCE_FETCH_POINT", "RALLY_POINT", "RALLY_FETCH_POINT", "FILE_TRANSFER_PROTOCOL",
    "LOG_REQUEST_LIST", "LOG_ENTRY", "LOG_REQUEST_DATA", "LOG_DATA", "LOG_ERASE",
    "LOG_REQUEST_END", "SETUP_SIGNING", "REQUEST_DATA_STREAM", "MESSAGE_INTERVAL",
    "TIMESYNC", "MAG_CAL_REPORT", "EXTENDED_SYS_STATE",
)  # fmt: skip
LOSSLESS = frozenset(mav.message_id(name) for name in LOSSLESS_NAMES)


@dataclass(frozen=True, slots=True)
class Header:
    """Who sent a frame, and what it is."""

    system: int
    component: int
    msgid: int


def header(frame: bytes) -> Header | None:
    """The sender and message id of one whole MAVLink 1 or 2 frame (None: not a frame)."""
    if len(frame) >= 10 and frame[0] == _V2:
        return Header(frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16)
    if len(frame) >= 6 and frame[0] == _V1:
        return Header(frame[3], frame[4], frame[5])
    return None


@dataclass
class Batcher:
    """Whole frames in, payloads of at most ``max_bytes`` out (a larger frame alone)."""

    max_bytes: int = MAX_BATCH_BYTES
    _parts: list[bytes] = field(default_factory=list)
    _size: int = 0
    frames: int = 0  # taken in, in all
    batches: int = 0  # handed out, in all

    @property
    def pending(self) -> int:
        """Bytes waiting to be taken."""
        return self._size

    def add(self, frame: bytes) -> None:
        self._parts.append(frame)
        self._size += len(frame)
        self.frames += 1

    def take(self) -> list[bytes]:
        """Everything added since the last call, as payloads, in order."""
        out: list[bytes] = []
        current: list[bytes] = []
        size = 0
        for part in self._parts:
            if current and size + len(part) > self.max_bytes:
                out.append(b"".join(current))
                current, size = [], 0
            current.append(part)
            size += len(part)
        if current:
            out.append(b"".join(current))
        self._parts.clear()
        self._size = 0
        self.batches += len(out)
        return out


@dataclass
class Throttle:
    """Telemetry streams at most ``max_hz`` per (system, component, message); the
    :data:`LOSSLESS` messages always."""

    max_hz: float
    _next: dict[tuple[int, int, int], float] = field(default_factory=dict)
    passed: int = 0
    thinned: int = 0  # stream messages held back: the next one of its stream goes instead

    def admit(self, frame: bytes, now: float) -> bool:
        head = header(frame)
        if head is None or head.msgid in LOSSLESS:
            self.passed += 1
            return True
        stream = (head.system, head.component, head.msgid)
        period = 1.0 / self.max_hz
        due = self._next.get(stream, 0.0)
        if now < due - SLACK * period:
            self.thinned += 1
            return False
        # on a grid from the last pass, with some slack: a stream sent at just the rate
        # (with the autopilot's jitter) passes whole instead of every other message; a
        # stream that paused starts a new grid
        self._next[stream] = due + period if now - due < period else now + period
        self.passed += 1
        return True
