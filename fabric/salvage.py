"""The source and id of a command that failed to decode, read from its top level only.

A command can be refused for what lies deep inside it (nesting deeper than the decoder
recurses, ``NaN``, a number out of range, a byte order mark, a broken tail) while its
``source`` and ``id`` are plain strings at the top: the vehicle then still answers it on
the right ack key. These readers walk the top-level map without recursing and without
building the values they skip, within a budget of tokens, so no payload costs more than
a few hundred microseconds: past the budget they give up on what comes after.

:func:`identity` judges what was read: a source that is a string but not a valid name is
answered under its sanitised form (lowercase, other characters as ``-``), an id longer
than 64 characters under its first 64, an integer id as its digits, so the sender can
still tell its command while every key stays inside the names access rules are written
for; a source that is no string is unreadable.

``read(payload, encoding)`` returns ``{"source": value, "id": value}`` with the keys
found (the last occurrence wins, as a decoder would read it), or None when the payload is
not a map, or when the read stopped early without having found a source (one may follow:
answering ``anonymous`` could be answering the wrong sender). Values are returned as
decoded: the caller judges them.
"""

from __future__ import annotations

import json
import re
from typing import Any, NamedTuple

import msgspec

from fabric.keys import is_name

WANTED = ("source", "id")
BUDGET = 512  # tokens skipped at most, in all (< 1 ms): the read ends there
BOM = "\ufeff"

_msgpack_any = msgspec.msgpack.Decoder()
_json_scalar = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
_json_space = re.compile(r"[ \t\n\r]*")
_json_struct = re.compile(r'"(?:[^"\\]|\\.)*"?|[\[{]+|[\]}]+|,')  # runs of brackets: one token


class _Stop(Exception):  # noqa: N818 - control flow inside this module only
    """The rest of the payload cannot be read (malformed, or past the budget)."""


class Salvaged(NamedTuple):
    """Who to answer about a command that failed to decode, and what was changed."""

    source: str
    id: str
    encoding: Any  # fabric.messages.Encoding
    note: str = ""  # non-empty: the source or id were sanitised, and how


def identity(payload: bytes, encoding: str) -> Salvaged | None:
    """The source and id to answer ``payload`` under, or None when there is no source."""
    raw = read(payload, encoding)
    if raw is None:
        return None
    notes: list[str] = []
    source = _source(raw.get("source", "anonymous"), notes)
    if source is None:
        return None
    ident = raw.get("id", "")
    if isinstance(ident, int) and not isinstance(ident, bool):
        ident = str(ident)
    if not isinstance(ident, str):
        notes.append("its id is not a string: answered under one the vehicle gave it")
        ident = ""
    elif len(ident) > 64:
        notes.append("its id is longer than 64 characters: answered under the first 64")
        ident = ident[:64]
    return Salvaged(source, ident, encoding, "; ".join(notes))


def _source(value: Any, notes: list[str]) -> str | None:
    if not isinstance(value, str):
        return None
    if is_name(value):
        return value
    name = re.sub(r"[^a-z0-9_-]+", "-", value.lower()).lstrip("-_")[:32]
    if not name:
        return None
    notes.append(f"source {value[:40]!r} is not a name: answered as {name!r}")
    return name


def read(payload: bytes, encoding: str) -> dict[str, Any] | None:
    try:
        if encoding == "json":
            read = _JsonTop(payload.decode("utf-8", errors="replace")).read()
        else:
            read = _MsgpackTop(payload).read()
    except _Stop:
        return None
    if read is None:
        return None
    found, complete = read
    return found if complete or "source" in found else None


# --- JSON --------------------------------------------------------------------------------


class _JsonTop:
    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = 0

    def read(self) -> tuple[dict[str, Any], bool] | None:
        text = self.text
        pos = self._space(1 if text.startswith(BOM) else 0)
        if text[pos : pos + 1] != "{":
            return None
        found: dict[str, Any] = {}
        pos += 1
        try:
            while True:
                pos = self._space(pos)
                if text[pos : pos + 1] != '"':
                    return found, text[pos : pos + 1] == "}"  # the end, or garbage
                key, pos = json.decoder.scanstring(text, pos + 1)  # type: ignore[attr-defined]
                pos = self._space(pos)
                if text[pos : pos + 1] != ":":
                    return found, False
                pos = self._space(pos + 1)
                if key in WANTED:
                    found[key], pos = self._value(pos)
                else:
                    pos = self._skip(pos)
                pos = self._space(pos)
                if text[pos : pos + 1] != ",":
                    return found, text[pos : pos + 1] == "}"
                pos += 1
        except (ValueError, _Stop):
            return found, False  # what was read before stays

    def _space(self, pos: int) -> int:
        match = _json_space.match(self.text, pos)
        return match.end() if match else pos

    def _value(self, pos: int) -> tuple[Any, int]:
        if self.text[pos : pos + 1] == '"':
            value: Any
            value, end = json.decoder.scanstring(self.text, pos + 1)  # type: ignore[attr-defined]
            return value, end
        match = _json_scalar.match(self.text, pos)
        if match and not any(c in match.group() for c in ".eE"):
            return int(match.group()), match.end()
        return None, self._skip(pos)  # something that is neither a string nor an integer

    def _skip(self, pos: int) -> int:
        """The position of the ``,`` or ``}`` that ends the value starting at ``pos``."""
        depth = 0
        for match in _json_struct.finditer(self.text, pos):
            self.tokens += 1
            if self.tokens > BUDGET:
                raise _Stop
            token = match.group()
            first = token[0]
            if first in "[{":
                depth += len(token)
            elif first in "]}":
                if len(token) > depth:
                    return match.start() + depth  # the closer of the enclosing object
                depth -= len(token)
            elif first == "," and depth == 0:
                return match.start()
        raise _Stop


# --- msgpack -----------------------------------------------------------------------------

# first byte -> (bytes of the length field, fixed extra bytes) for the sized types
_SIZED = {0xC4: (1, 0), 0xC5: (2, 0), 0xC6: (4, 0), 0xC7: (1, 1), 0xC8: (2, 1), 0xC9: (4, 1),
          0xD9: (1, 0), 0xDA: (2, 0), 0xDB: (4, 0)}  # fmt: skip
_FIXED = {0xC0: 0, 0xC2: 0, 0xC3: 0, 0xCA: 4, 0xCB: 8, 0xCC: 1, 0xCD: 2, 0xCE: 4,
          0xCF: 8, 0xD0: 1, 0xD1: 2, 0xD2: 4, 0xD3: 8, 0xD4: 2, 0xD5: 3, 0xD6: 5, 0xD7: 9,
          0xD8: 17}  # fmt: skip
# arrays and maps: (bytes of the count, elements per count)
_CONTAINERS = {0xDC: (2, 1), 0xDD: (4, 1), 0xDE: (2, 2), 0xDF: (4, 2)}


class _MsgpackTop:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.tokens = 0

    def read(self) -> tuple[dict[str, Any], bool] | None:
        entries, pos = self._map_header(0)
        if entries is None:
            return None
        found: dict[str, Any] = {}
        try:
            for _ in range(entries):
                key_end = self._skip(pos)
                key = self._scalar(pos, key_end)
                value_end = self._skip(key_end)
                if key in WANTED:
                    found[key] = self._scalar(key_end, value_end)
                pos = value_end
        except _Stop:
            return found, False  # what was read before stays
        return found, True

    def _map_header(self, pos: int) -> tuple[int | None, int]:
        first = self.data[pos] if pos < len(self.data) else -1
        if 0x80 <= first <= 0x8F:
            return first & 0x0F, pos + 1
        if first in (0xDE, 0xDF):
            width = 2 if first == 0xDE else 4
            return self._uint(pos + 1, width), pos + 1 + width
        return None, pos

    def _uint(self, pos: int, width: int) -> int:
        if pos + width > len(self.data):
            raise _Stop
        return int.from_bytes(self.data[pos : pos + width], "big")

    def _scalar(self, start: int, end: int) -> Any:
        first = self.data[start]
        if 0x80 <= first <= 0x9F or first in _CONTAINERS:
            return None  # a container: not a key nor an id
        try:
            return _msgpack_any.decode(self.data[start:end])
        except (msgspec.MsgspecError, ValueError, TypeError):
            return None

    def _skip(self, pos: int) -> int:
        """The end of the object starting at ``pos`` (containers walked, not recursed)."""
        pending = 1
        while pending:
            self.tokens += 1
            if self.tokens > BUDGET:
                raise _Stop
            pending -= 1
            pos, inner = self._one(pos)
            pending += inner
        return pos

    def _one(self, pos: int) -> tuple[int, int]:
        """(end of the header or scalar at ``pos``, elements it contains)."""
        if pos >= len(self.data):
            raise _Stop
        first = self.data[pos]
        if first <= 0x7F or first >= 0xE0:
            return pos + 1, 0
        if first <= 0x8F:
            return pos + 1, 2 * (first & 0x0F)
        if first <= 0x9F:
            return pos + 1, first & 0x0F
        if first <= 0xBF:
            return pos + 1 + (first & 0x1F), 0
        if first in _FIXED:
            return pos + 1 + _FIXED[first], 0
        if first in _SIZED:
            width, extra = _SIZED[first]
            return pos + 1 + width + extra + self._uint(pos + 1, width), 0
        if first in _CONTAINERS:
            width, per = _CONTAINERS[first]
            return pos + 1 + width, per * self._uint(pos + 1, width)
        raise _Stop  # 0xc1: never used
