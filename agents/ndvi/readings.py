"""The NDVI agent's durable store: geotagged readings in SQLite (WAL, synchronous=FULL).

A reading counts as recorded only once ``add`` has committed it; with WAL and a full sync
a ``kill -9`` (or a power cut) after ``add`` returns loses nothing. One writer (the
agent); readers (``uav ndvi report``, tests) may open the same file at any time.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import msgspec

from fabric.messages import NdviReading

_FIELDS = list(NdviReading.__struct_fields__)
_SQL_TYPES = {"int": "INTEGER", "str": "TEXT"}


def _quoted(name: str) -> str:
    return f'"{name}"'


def _column(name: str) -> str:
    kind = str(NdviReading.__annotations__[name])
    return f"{_quoted(name)} {_SQL_TYPES.get(kind, 'REAL')}"


_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS readings (rowid INTEGER PRIMARY KEY, "
    + ", ".join(_column(f) for f in _FIELDS)
    + ")"
)


class ReadingStore:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute(_SCHEMA)
        cols = ", ".join(_quoted(f) for f in _FIELDS)
        marks = ", ".join("?" for _ in _FIELDS)
        self._insert = f"INSERT INTO readings ({cols}) VALUES ({marks})"

    def add(self, reading: NdviReading) -> None:
        """Commit one reading; when this returns, the reading survives a crash."""
        values = [getattr(reading, f) for f in _FIELDS]
        self.db.execute(self._insert, values)  # autocommit: one durable transaction

    def all(self) -> list[NdviReading]:
        cols = ", ".join(_quoted(f) for f in _FIELDS)
        rows = self.db.execute(f"SELECT {cols} FROM readings ORDER BY rowid").fetchall()
        return [msgspec.convert(dict(zip(_FIELDS, row, strict=True)), NdviReading) for row in rows]

    def last_seq(self, vehicle: str) -> int:
        """The highest ``seq`` stored for ``vehicle`` (0: none): a restarted agent goes on
        from it, so that (vehicle, seq) names one reading across restarts."""
        row = self.db.execute("SELECT MAX(seq) FROM readings WHERE vehicle = ?", (vehicle,))
        return int(row.fetchone()[0] or 0)

    def count(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM readings").fetchone()[0])

    def close(self) -> None:
        self.db.close()
