"""Signed commands and acks, modelled on MAVLink 2 message signing (pure, no IO).

Theory of operation. Each trusted source holds a 32-byte secret that it shares with the
vehicles that trust it (MAVLink 2 signing shares one secret per link the same way). A
signature is::

    b"U2" | timestamp (8 bytes, big-endian, microseconds since the Unix epoch)
          | len(signer) (1 byte) | signer (ASCII) | tag (16 bytes)

A signed command carries it in front of its payload, after the byte ``0xC1`` (which
msgpack never uses and JSON can't start with, so the vehicle tells a signed command from
a bare one by its first byte): ``0xC1 | signature | payload``. Carrying it in the payload
costs nothing; a zenoh attachment costs 10–20 µs more per put with zenoh-python, which
is as much as everything else signing does. A signature in a put's attachment is
accepted too (the payload is then the command itself), and acks carry theirs there.

The tag is a keyed BLAKE2s-128 MAC (RFC 7693) over a domain label (command or ack), the
fleet's name, the key expression the put was published on, the timestamp, the signer
and the payload: a signature can't be moved to another vehicle's key, another command
name, another fleet, or from a command to an ack. A command's signer is its source; an
ack is signed by the vehicle with the secret of the source it answers, so only that
source (and the vehicles that trust it) can make or check it.

Replay: a receiver accepts a source's command only if its timestamp lies within a window
of its own clock (default 10 s, so hosts' clocks must agree to within that) and is newer
than the last one it accepted from that source (:class:`ReplayGuard`). A receiver that
restarts forgets the last timestamps; it then refuses anything stamped before it started.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import threading
from pathlib import Path
from typing import Any, NamedTuple

from fabric.errors import FabricError

KEY_BYTES = 32
TAG_BYTES = 16
MAGIC = b"U2"  # U1 was HMAC-SHA256: refused as malformed
COMMAND = b"uav-fabric/command/1\0"
ACK = b"uav-fabric/ack/1\0"
DEFAULT_WINDOW_S = 10.0
MAX_SIGNER = 64
FRAMED = b"\xc1"  # the first byte of a signed command (never a msgpack or JSON one's)
_HEAD = len(MAGIC) + 8 + 1


class SignatureError(FabricError):
    """An attachment that is not a signature, or a key file that is not a key."""


class Signed(NamedTuple):
    """A parsed signature attachment (a tuple: made for every signed command)."""

    signer: str
    ts_us: int
    tag: bytes


def new_key() -> bytes:
    return secrets.token_bytes(KEY_BYTES)


def encode_key(key: bytes) -> str:
    return key.hex() + "\n"


def decode_key(text: str, where: str = "key") -> bytes:
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise SignatureError(f"{where}: not a hex-encoded key") from None
    if len(key) != KEY_BYTES:
        raise SignatureError(f"{where}: a key is {KEY_BYTES} bytes, this one {len(key)}")
    return key


def read_key(path: str | Path) -> bytes:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SignatureError(f"cannot read key {path}: {exc.strerror}") from None
    return decode_key(text, str(path))


def write_key(path: str | Path, key: bytes) -> None:
    """Write ``key`` to a new file readable by its owner only."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(encode_key(key))
    os.chmod(path, 0o600)


_PREFIXES: dict[tuple[bytes, str, str], bytes] = {}
MAX_PREFIXES = 1024


def _prefix(domain: bytes, fleet: str, key_expr: str) -> bytes:
    """The fields every command on one key shares, encoded once (cached)."""
    k = (domain, fleet, key_expr)
    found = _PREFIXES.get(k)
    if found is None:
        if len(_PREFIXES) >= MAX_PREFIXES:
            _PREFIXES.clear()
        found = b"".join((domain, fleet.encode(), b"\0", key_expr.encode(), b"\0"))
        _PREFIXES[k] = found
    return found


def tag(key: bytes, domain: bytes, fleet: str, key_expr: str, signer: str, ts_us: int,
        payload: bytes) -> bytes:  # fmt: skip
    """Keyed BLAKE2s (RFC 7693, a MAC by design) over the signed fields, ``TAG_BYTES`` long.

    One call into hashlib's own BLAKE2s: about 2.5 µs on a cold cache, a fifth of an
    HMAC-SHA256 through OpenSSL 3 (two state copies, four calls) on the same machine."""
    fields = b"".join((_prefix(domain, fleet, key_expr), ts_us.to_bytes(8, "big"),
                       signer.encode(), b"\0", payload))  # fmt: skip
    return hashlib.blake2s(fields, key=key, digest_size=TAG_BYTES).digest()


class Keyring:
    """:func:`tag` for the keys and key expressions one signer or verifier meets, made from
    a keyed BLAKE2s state that has taken the fields every message on one key shares: a tag
    copies it and feeds it the rest. The same bytes as :func:`tag`, with one compression
    less and fewer calls (a command meets them on a cold cache, where each costs µs)."""

    MAX_STATES = 1024

    def __init__(self, fleet: str) -> None:
        self.fleet = fleet
        self._states: dict[tuple[bytes, bytes, str], Any] = {}

    def tag(self, key: bytes, domain: bytes, key_expr: str, stamp: bytes, signer: bytes,
            payload: bytes) -> bytes:  # fmt: skip
        """``stamp``: the timestamp's 8 bytes; ``signer``: its name's bytes and a NUL."""
        state = self._states.get((key, domain, key_expr))
        if state is None:
            state = self._state(key, domain, key_expr)
        h = state.copy()
        h.update(stamp)
        h.update(signer)
        h.update(payload)
        digest: bytes = h.digest()
        return digest

    def _state(self, key: bytes, domain: bytes, key_expr: str) -> Any:
        if len(self._states) >= self.MAX_STATES:
            self._states.clear()
        state = hashlib.blake2s(_prefix(domain, self.fleet, key_expr), key=key,
                                digest_size=TAG_BYTES)  # fmt: skip
        self._states[(key, domain, key_expr)] = state
        return state

    def check(self, keys: dict[str, bytes], source: str, domain: bytes, key_expr: str,
              head: bytes, payload: bytes) -> tuple[int, str]:  # fmt: skip
        """(the timestamp, "") of ``head``, a signature by ``source`` whose key is in
        ``keys`` and whose tag is good over ``payload``; else (0, why not). :func:`parse`
        and :meth:`verify` in one step: a vehicle does this for every signed command."""
        n = len(head) - _HEAD - TAG_BYTES
        if n < 1 or head[:2] != MAGIC or head[_HEAD - 1] != n or n > MAX_SIGNER:
            try:
                parse(head)  # raises for each of these, naming what is wrong
            except SignatureError as exc:
                return 0, str(exc)
        name = head[_HEAD:-TAG_BYTES]
        if name != source.encode():
            signer = name.decode("ascii", "backslashreplace")
            return 0, f"signed by {signer!r} but sent as {source!r}"
        key = keys.get(source)
        if key is None:
            return 0, f"source {source!r} is not trusted by this vehicle"
        stamp = head[2:10]
        mac = self.tag(key, domain, key_expr, stamp, name + b"\0", payload)
        if not hmac.compare_digest(mac, head[-TAG_BYTES:]):
            return 0, f"the signature of {source!r} does not verify"
        return int.from_bytes(stamp, "big"), ""

    def verify(self, key: bytes, domain: bytes, key_expr: str, payload: bytes,
               signed: Signed) -> bool:  # fmt: skip
        stamp = signed.ts_us.to_bytes(8, "big")
        expected = self.tag(key, domain, key_expr, stamp, signed.signer.encode() + b"\0",
                            payload)  # fmt: skip
        return hmac.compare_digest(expected, signed.tag)


def attachment(signer: str, ts_us: int, mac: bytes) -> bytes:
    name = signer.encode()
    return b"".join((MAGIC, ts_us.to_bytes(8, "big"), len(name).to_bytes(1, "big"), name, mac))


def parse(data: bytes) -> Signed:
    """The signature in an attachment; raises :class:`SignatureError` naming what is wrong."""
    if len(data) < _HEAD + TAG_BYTES or data[:2] != MAGIC:
        raise SignatureError("the attachment is not a uav-fabric signature")
    n = data[_HEAD - 1]
    if n == 0 or n > MAX_SIGNER or len(data) != _HEAD + n + TAG_BYTES:
        raise SignatureError("the signature attachment is malformed")
    try:
        signer = data[_HEAD : _HEAD + n].decode("ascii")
    except UnicodeDecodeError:
        raise SignatureError("the signature's signer is not ASCII") from None
    return Signed(signer, int.from_bytes(data[2:10], "big"), data[_HEAD + n :])


def frame(signature: bytes, payload: bytes) -> bytes:
    """A signed command's bytes: its signature in front of its payload."""
    return b"".join((FRAMED, signature, payload))


def unframe(data: bytes) -> tuple[bytes, bytes]:
    """(signature, payload) of :func:`frame`'s bytes; :class:`SignatureError` if broken."""
    if data[1:3] != MAGIC:
        found, ours = bytes(data[1:3]).decode("ascii", "backslashreplace"), MAGIC.decode()
        raise SignatureError(f"signature format {found!r} not understood (this fabric signs "
                             f"{ours}): sender and vehicle differ in version")  # fmt: skip
    if len(data) < 1 + _HEAD + TAG_BYTES:
        raise SignatureError("a signed command too short for its signature")
    end = 1 + _HEAD + data[_HEAD] + TAG_BYTES
    return data[1:end], data[end:]


def verify(key: bytes, domain: bytes, fleet: str, key_expr: str, payload: bytes,
           signed: Signed) -> bool:  # fmt: skip
    expected = tag(key, domain, fleet, key_expr, signed.signer, signed.ts_us, payload)
    return hmac.compare_digest(expected, signed.tag)


class Signer:
    """Signs one source's commands and checks the acks that answer them (thread-safe)."""

    def __init__(self, source: str, key: bytes, fleet: str = "default") -> None:
        self.source = source
        self.key = key
        self.fleet = fleet
        name = source.encode()
        self._name, self._signer = len(name).to_bytes(1, "big") + name, name + b"\0"
        self._ring = Keyring(fleet)
        self._last_us = 0
        self._lock = threading.Lock()

    def _stamp(self, wall: float) -> int:
        with self._lock:  # strictly increasing, even when the wall clock is not
            ts = int(wall * 1e6)
            self._last_us = ts if ts > self._last_us else self._last_us + 1
            return self._last_us

    def sign(self, key_expr: str, payload: bytes, wall: float) -> bytes:
        """The signature of a command put on ``key_expr``."""
        stamp = self._stamp(wall).to_bytes(8, "big")
        mac = self._ring.tag(self.key, COMMAND, key_expr, stamp, self._signer, payload)
        return b"".join((MAGIC, stamp, self._name, mac))

    def framed(self, key_expr: str, payload: bytes, wall: float) -> bytes:
        """``frame(sign(key_expr, payload, wall), payload)`` in one step."""
        stamp = self._stamp(wall).to_bytes(8, "big")
        mac = self._ring.tag(self.key, COMMAND, key_expr, stamp, self._signer, payload)
        return b"".join((FRAMED, MAGIC, stamp, self._name, mac, payload))

    def ack_is_genuine(self, key_expr: str, payload: bytes, data: bytes | None) -> bool:
        """An ack on ``key_expr`` is signed with this source's key."""
        if data is None:
            return False
        try:
            signed = parse(data)
        except SignatureError:
            return False
        return self._ring.verify(self.key, ACK, key_expr, payload, signed)


def sign_ack(key: bytes, fleet: str, vehicle: str, key_expr: str, payload: bytes,
             wall: float, ring: Keyring | None = None) -> bytes:  # fmt: skip
    """The vehicle's signature on an ack, made with the secret of the source it answers
    (with ``ring``, a :class:`Keyring` of ``fleet``, from its states)."""
    ts = int(wall * 1e6)
    if ring is None:
        return attachment(vehicle, ts, tag(key, ACK, fleet, key_expr, vehicle, ts, payload))
    stamp = ts.to_bytes(8, "big")
    name = vehicle.encode()
    mac = ring.tag(key, ACK, key_expr, stamp, name + b"\0", payload)
    return b"".join((MAGIC, stamp, len(name).to_bytes(1, "big"), name, mac))


class ReplayGuard:
    """Per source: the newest accepted timestamp; a window around the receiver's clock.

    ``floor_us`` is when the receiver started: it has forgotten what it accepted before,
    so it refuses anything older.
    """

    def __init__(self, window_s: float = DEFAULT_WINDOW_S, floor_us: int = 0) -> None:
        self.window_us = int(window_s * 1e6)
        self.floor_us = floor_us
        self.last: dict[str, int] = {}

    def check(self, source: str, ts_us: int, wall: float) -> str:
        """Why ``ts_us`` from ``source`` is refused at ``wall``; "" if it is acceptable."""
        now_us = int(wall * 1e6)
        off = ts_us - now_us
        if abs(off) > self.window_us:
            way = "ahead of" if off > 0 else "behind"
            return (f"signature timestamp {abs(off) / 1e6:.1f} s {way} this vehicle's clock "
                    f"(window {self.window_us / 1e6:g} s): check the hosts' clocks")  # fmt: skip
        last = self.last.get(source, self.floor_us)
        if ts_us <= last:
            if source not in self.last:
                return (f"signature timestamp from before this vehicle agent started "
                        f"({(last - ts_us) / 1e6:.3f} s earlier): send it again")  # fmt: skip
            return (f"replayed or out of order: not newer than the last command from "
                    f"{source} (by {(last - ts_us) / 1e6:.6f} s)")  # fmt: skip
        return ""

    def accept(self, source: str, ts_us: int) -> None:
        self.last[source] = ts_us
