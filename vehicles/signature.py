"""MAVLink 2 message signing: the secret, the timestamp and the per-stream replay table.

Theory of operation (the MAVLink 2 signing spec, checked as the C library that ArduPilot
builds with does it, ``mavlink_signature_check``). A signed frame carries 13 bytes after
its CRC: a link id, a 48-bit timestamp in 10 µs units since 2015-01-01 and the first 6
bytes of SHA-256(secret + the frame up to its CRC + link id + timestamp). A receiver
checks the signature first, then the timestamp against its table of *streams*
(source system, source component, link id): a stream's timestamps must increase, and a
stream never seen before is taken only if its timestamp is at most one minute behind the
receiver's own. Every accepted timestamp moves the receiver's own one forward, and the
sender adds one to its timestamp per frame signed. The signature is checked before the
timestamp (unlike pymavlink's ``check_signature``): a forged frame must not be able to
push a stream's timestamp into the future and lock the real sender out.

No IO, no clock: the shell tells the state the time with :meth:`SigningState.advance_to`
(ArduPilot does it from GPS time). pymavlink is not needed here; the codec that frames
the bytes is in ``vehicles.mavlink``.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, field
from enum import Enum

KEY_BYTES = 32
SIGNATURE_LEN = 13  # link id, 6-byte timestamp, 6-byte signature
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000  # the timestamp's unit: 10 µs
NEW_STREAM_SLACK = 60 * TICKS_PER_S  # a new stream may lag the receiver by a minute
KEY_TIMESTAMP_MARGIN = 60 * TICKS_PER_S  # ArduPilot starts a minute past a loaded key's
MAX_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS
_TS = struct.Struct("<Q")
_MAX_TS = (1 << 48) - 1


class Verdict(Enum):
    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    OLD_TIMESTAMP = "old timestamp"  # a new stream more than a minute behind
    REPLAY = "replayed timestamp"  # not newer than the stream's last one
    TOO_MANY_STREAMS = "too many streams"


def timestamp_of(unix_s: float) -> int:
    """A signing timestamp (10 µs units since 2015-01-01) for the UNIX time ``unix_s``."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def _digest(key: bytes, frame: bytes) -> bytes:
    return hashlib.sha256(key + frame).digest()[:6]


@dataclass
class SigningState:
    """One secret and what it has seen: shared by every link of a system, as ArduPilot
    shares one across its channels."""

    key: bytes
    timestamp: int = 0
    link_id: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    counts: dict[Verdict, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes, not {len(self.key)}")

    def advance_to(self, timestamp: int) -> None:
        """Never sign or accept as new below ``timestamp`` (e.g. the time from GPS)."""
        self.timestamp = max(self.timestamp, min(timestamp, _MAX_TS))

    def sign(self, frame: bytes) -> bytes:
        """``frame`` (header with the signed flag set, payload, CRC) with its signature."""
        tail = bytes((self.link_id & 0xFF,)) + _TS.pack(self.timestamp)[:6]
        self.timestamp = min(self.timestamp + 1, _MAX_TS)
        return frame + tail + _digest(self.key, frame + tail)

    def check(self, frame: bytes, src_system: int, src_component: int) -> Verdict:
        """Whether a signed ``frame`` (as received, signature included) is genuine and new;
        an accepted one is recorded. Unsigned frames are the caller's to judge."""
        verdict = self._check(frame, src_system, src_component)
        self.note(verdict)
        return verdict

    def note(self, verdict: Verdict) -> None:
        self.counts[verdict] = self.counts.get(verdict, 0) + 1

    def _check(self, frame: bytes, src_system: int, src_component: int) -> Verdict:
        if len(frame) <= SIGNATURE_LEN:
            return Verdict.BAD_SIGNATURE
        if _digest(self.key, frame[:-6]) != frame[-6:]:
            return Verdict.BAD_SIGNATURE
        link_id = frame[-SIGNATURE_LEN]
        stamp = _TS.unpack(frame[-12:-6] + b"\0\0")[0]
        stream = (src_system, src_component, link_id)
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= MAX_STREAMS:
                return Verdict.TOO_MANY_STREAMS
            if stamp + NEW_STREAM_SLACK < self.timestamp:
                return Verdict.OLD_TIMESTAMP
        elif stamp <= last:
            return Verdict.REPLAY
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return Verdict.OK

    def count(self, verdict: Verdict) -> int:
        return self.counts.get(verdict, 0)


def is_disable(key: bytes, initial_timestamp: int) -> bool:
    """SETUP_SIGNING with an all-zero key and a zero timestamp turns signing off."""
    return initial_timestamp == 0 and not any(key)


__all__ = [
    "EPOCH_2015_UNIX_S",
    "KEY_BYTES",
    "KEY_TIMESTAMP_MARGIN",
    "SIGNATURE_LEN",
    "SigningState",
    "Verdict",
    "is_disable",
    "timestamp_of",
]
