"""A telemetry feed: a subscriber that counts, times and sequence-checks telemetry.

Vehicle agents run with ``--trace-executed`` attach a per-topic sample counter to every
telemetry put (8 bytes, little-endian), so a gap in the counters is a lost sample. The
latency of a sample is its arrival time minus its ``stamp_s`` (the unix time of the
zenoh timestamp it was put with). At thousands of samples a second the feed itself must
be cheap (it shares the machine with what it measures): a key is parsed when first seen,
and a sample is decoded for its ``stamp_s`` alone.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

from fabric import keys
from fabric.client import Client
from fabric.errors import InvalidKeyError
from vehicles.bench.stats import as_dict, summarize


class _Stamped(msgspec.Struct):
    """What the feed reads of a telemetry sample (the other fields are skipped)."""

    stamp_s: float = 0.0


_stamp = msgspec.msgpack.Decoder(_Stamped)


@dataclass
class _Stream:
    vehicle: str
    topic: str
    first: int
    last: int
    seen: set[int] = field(default_factory=set)


class TelemetryFeed:
    def __init__(self, client: Client, topics: tuple[str, ...]) -> None:
        self._lock = threading.Lock()
        self._streams: dict[str, _Stream] = {}  # by key
        self._latency_ms: list[float] = []
        self._undecodable = 0
        self._started = time.time()
        session = client.session
        self._subs = [
            session.declare_subscriber(keys.telemetry(keys.ALL, t), self._on_sample) for t in topics
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.time()
        where = str(sample.key_expr)
        try:
            stamp_s = _stamp.decode(sample.payload.to_bytes()).stamp_s
        except msgspec.DecodeError:
            self._undecodable += 1
            return
        attachment = sample.attachment
        seq = int.from_bytes(attachment.to_bytes(), "little") if attachment is not None else 0
        with self._lock:
            stream = self._streams.get(where)
            if stream is None:
                try:
                    key = keys.parse(where)
                except InvalidKeyError:
                    self._undecodable += 1
                    return
                stream = self._streams[where] = _Stream(key.vehicle, key.name, seq, seq)
            if seq < stream.first:
                stream.first = seq
            elif seq > stream.last:
                stream.last = seq
            stream.seen.add(seq)
            self._latency_ms.append((now - stamp_s) * 1000.0)

    def reset(self) -> None:
        with self._lock:
            self._streams.clear()
            self._latency_ms.clear()
            self._started = time.time()

    def report(self) -> dict[str, Any]:
        with self._lock:
            elapsed = time.time() - self._started
            received = sum(len(s.seen) for s in self._streams.values())
            expected = sum(s.last - s.first + 1 for s in self._streams.values())
            return {
                "seconds": elapsed,
                "streams": len(self._streams),
                "vehicles": len({s.vehicle for s in self._streams.values()}),
                "received": received,
                "lost": expected - received,
                "rate_hz": received / elapsed if elapsed > 0 else 0.0,
                "latency_ms": as_dict(summarize(self._latency_ms)),
                "undecodable": self._undecodable,
            }

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
