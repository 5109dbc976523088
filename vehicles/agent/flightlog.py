"""The vehicle's flight log: JSON lines under a size cap, rotated like a system log.

Every record is one JSON object on one line: msgspec escapes control characters, and
the three characters some readers take for line ends inside a JSON string (U+0085,
U+2028, U+2029, e.g. Python's ``str.splitlines``) are escaped here, so a field name or
value sent by an agent cannot start a line of its own. When a record would take the file past
``max_bytes`` it is rotated (``flight-1.log`` -> ``flight-1.log.1`` -> ... up to
``keep`` old files, the oldest dropped), so the log never holds more than about
``(keep + 1) * max_bytes`` on disk, whatever the agents send.
"""

from __future__ import annotations

import logging
from pathlib import Path

import msgspec

from fabric.messages import LogRecord

log = logging.getLogger(__name__)

# what str.splitlines breaks at beyond JSON's escaped control characters: NEL, LS, PS
_LINE_ENDS = ((b"\xc2\x85", b"\\u0085"), (b"\xe2\x80\xa8", b"\\u2028"),
              (b"\xe2\x80\xa9", b"\\u2029"))  # fmt: skip


def line_of(record: LogRecord) -> bytes:
    """``record`` as one line of JSON, newline included."""
    line = msgspec.json.encode(record)
    for raw, escaped in _LINE_ENDS:
        if raw in line:  # only ever inside a string: JSON has no other place for them
            line = line.replace(raw, escaped)
    return line + b"\n"


class FlightLog:
    def __init__(self, path: Path, max_bytes: int, keep: int) -> None:
        self.path = path
        self.max_bytes = max_bytes
        self.keep = keep
        self.rotations = 0
        self._size: int | None = None  # of the current file, once known

    def write(self, record: LogRecord) -> None:
        line = line_of(record)
        if self._size is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._size = self.path.stat().st_size if self.path.exists() else 0
        if self._size and self._size + len(line) > self.max_bytes:
            self._rotate()
        with self.path.open("ab") as f:
            f.write(line)
        self._size += len(line)

    def files(self) -> list[Path]:
        """The current file and the rotated ones that exist, newest first."""
        names = [self.path, *(self._rotated(i) for i in range(1, self.keep + 1))]
        return [p for p in names if p.exists()]

    def _rotated(self, index: int) -> Path:
        return self.path.with_name(f"{self.path.name}.{index}")

    def _rotate(self) -> None:
        if self.keep == 0:
            self.path.unlink(missing_ok=True)
        else:
            self._rotated(self.keep).unlink(missing_ok=True)
            for index in range(self.keep - 1, 0, -1):
                older = self._rotated(index)
                if older.exists():
                    older.replace(self._rotated(index + 1))
            if self.path.exists():
                self.path.replace(self._rotated(1))
        self._size = 0
        self.rotations += 1
        if self.rotations == 1 or self.rotations % 100 == 0:
            log.info("flight log %s rotated (%d times; %d bytes each, %d kept)", self.path,
                     self.rotations, self.max_bytes, self.keep)  # fmt: skip
