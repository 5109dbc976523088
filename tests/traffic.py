"""Test support for recordings: an independent count of what the fabric carried, and the
checks that a recording holds exactly that (read with the ``mcap`` library's reader)."""

from __future__ import annotations

import base64
import json
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import zenoh
from mcap.reader import make_reader

from fabric.schemas import LocationFix

# what uav record takes in, spelt out here rather than taken from fabric.channels
RECORDED = ("uav/*/telemetry/*", "uav/*/cmd/*", "uav/*/ack/*", "uav/*/data/*/*")
CAMERAS = "uav/*/camera/*"


class Traffic:
    """Every sample on the recorded keys, as an independent subscriber sees them."""

    def __init__(self, session: zenoh.Session, cameras: bool = False) -> None:
        self._lock = threading.Condition()
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self._subs = [session.declare_subscriber(k, self._on)
                      for k in (*RECORDED, *((CAMERAS,) if cameras else ()))]  # fmt: skip

    def _on(self, sample: zenoh.Sample) -> None:
        att = sample.attachment
        item = (str(sample.key_expr), sample.payload.to_bytes(),
                att.to_bytes() if att is not None else None)  # fmt: skip
        with self._lock:
            self.samples.append(item)
            self._lock.notify_all()

    def wait_for(self, key: str, count: int, timeout_s: float = 30.0) -> None:
        """Until ``count`` samples on ``key`` came in; fails after ``timeout_s``."""
        with self._lock:
            ok = self._lock.wait_for(
                lambda: sum(1 for k, _, _ in self.samples if k == key) >= count, timeout_s
            )
        assert ok, f"fewer than {count} samples on {key} within {timeout_s} s"

    def counts(self) -> Counter[str]:
        with self._lock:
            return Counter(key for key, _, _ in self.samples)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


@dataclass
class Recording:
    """What a recording holds: messages per channel topic, schemas, and the messages."""

    topics: Counter[str] = field(default_factory=Counter)
    schema_of: dict[str, tuple[str, str, bytes]] = field(default_factory=dict)  # name, enc, data
    messages: dict[str, list[bytes]] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    raw: list[tuple[str, bytes, bytes | None]] = field(default_factory=list)  # log-time order


def read_recording(path: Path) -> Recording:
    rec = Recording()
    with path.open("rb") as file:
        reader = make_reader(file)
        summary = reader.get_summary()
        assert summary is not None, "the recording has no summary: it was not finished"
        for channel in summary.channels.values():
            assert channel.schema_id != 0, f"{channel.topic} has no schema"
            schema = summary.schemas[channel.schema_id]
            rec.schema_of[channel.topic] = (schema.name, schema.encoding, schema.data)
        for schema, channel, message in reader.iter_messages():
            rec.topics[channel.topic] += 1
            rec.messages.setdefault(channel.topic, []).append(message.data)
            if schema is not None and schema.name == "uav_fabric.Sample":
                raw = json.loads(message.data)
                attachment = raw.get("attachment")
                rec.raw.append((channel.metadata["key"], _b64(raw["payload"]),
                                _b64(attachment) if attachment is not None else None))  # fmt: skip
        for meta in reader.iter_metadata():
            rec.metadata.update(meta.metadata)
    return rec


def _b64(text: str) -> bytes:
    return base64.b64decode(text, validate=True)


def assert_holds(rec: Recording, published: Counter[str], lossy: str = "/camera/") -> None:
    """The recording holds every sample the fabric carried, per key, each with its decoded
    channel; every channel has a JSON Schema; positions read as foxglove.LocationFix.

    Camera frames (keys with ``lossy``) are put with zenoh's congestion control DROP (a late
    frame is worth nothing): on a loaded machine a router may drop one for one subscriber
    and not another, so the recorder's frames and an independent subscriber's may differ
    by a few."""
    for topic, (name, encoding, data) in rec.schema_of.items():
        assert encoding == "jsonschema", topic
        assert json.loads(data)["type"] == "object", (topic, name)
    raw = Counter({t.removeprefix("/zenoh/"): n for t, n in rec.topics.items()
                   if t.startswith("/zenoh/")})  # fmt: skip
    assert raw.keys() == published.keys()
    for key, n in published.items():
        assert rec.topics["/" + key] == raw[key], key  # every one decoded, too
        if lossy in key:
            assert abs(raw[key] - n) <= max(2, n // 20), (key, raw[key], n)
        else:
            assert raw[key] == n, (key, raw[key], n)
    assert rec.metadata["undecodable"] == "0"
    assert rec.metadata["dropped"] == "0"
    assert rec.metadata["without_zenoh_timestamp"] == "0"
    for key, n in published.items():
        if key.endswith("/telemetry/position"):
            location = key.removesuffix("/telemetry/position") + "/location"
            assert rec.schema_of["/" + location][0] == "foxglove.LocationFix"
            fixes = [msgspec.json.decode(m, type=LocationFix)
                     for m in rec.messages["/" + location]]  # fmt: skip
            assert len(fixes) == n
            assert all(-90 <= f.latitude <= 90 and f.latitude != 0 for f in fixes)


def by_key(samples: list[tuple[str, bytes, bytes | None]]) -> dict[str, list[Any]]:
    """(payload, attachment) of each sample, per key, in order."""
    out: dict[str, list[Any]] = {}
    for key, payload, attachment in samples:
        out.setdefault(key, []).append((payload, attachment))
    return out


def raw_of(rec: Recording, exclude: tuple[str, ...] = ()) -> dict[str, list[Any]]:
    """The recording's raw samples, per key, in order (less the keys of the ``exclude`` kinds)."""
    out: dict[str, list[Any]] = {}
    for key, payload, attachment in rec.raw:
        if key.split("/")[2] not in exclude:
            out.setdefault(key, []).append((payload, attachment))
    return out
