"""MCAP files of the fabric's traffic: writing them (``uav record``) and reading back what
``uav replay`` puts on the fabric. The ``mcap`` library enters here only.

A recording is zstd-chunked MCAP with indexes and a summary; each channel carries its JSON
Schema (:mod:`fabric.channels`). Its metadata record ``uav-fabric`` says what was
recorded: the fleet, the vehicles and cameras asked for, how many samples, how many had
no zenoh timestamp (logged at their receive time instead) and how many were dropped.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from fabric import channels
from fabric.channels import Channel, ChannelMessage
from fabric.errors import DecodeError, FabricError

LIBRARY = "uav-fabric"
METADATA_NAME = "uav-fabric"


class RecordingError(FabricError):
    """A recording that cannot be written or read."""


class McapSink:
    """Writes channel messages to an MCAP file; :meth:`finish` completes it."""

    def __init__(self, path: Path) -> None:
        try:
            self._file: IO[bytes] = path.open("wb")
        except OSError as exc:
            raise RecordingError(f"cannot write {path}: {exc.strerror}") from None
        self.path = path
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._channels: dict[Channel, int] = {}
        self._sequence: dict[int, int] = {}
        self.messages = 0

    def _channel_id(self, channel: Channel) -> int:
        found = self._channels.get(channel)
        if found is not None:
            return found
        schema = (channel.schema_name, channel.schema)
        schema_id = self._schemas.get(schema)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                channel.schema_name, channel.schema_encoding, channel.schema
            )
            self._schemas[schema] = schema_id
        found = self._writer.register_channel(
            channel.topic, channel.message_encoding, schema_id, channel.metadata
        )
        self._channels[channel] = found
        return found

    def write(self, message: ChannelMessage) -> None:
        channel_id = self._channel_id(message.channel)
        seq = self._sequence[channel_id] = self._sequence.get(channel_id, 0) + 1
        # publish time: the same zenoh timestamp (MCAP: the log time when no other is known)
        self._writer.add_message(channel_id, message.log_ns, message.data, message.log_ns, seq)
        self.messages += 1

    def size_bytes(self) -> int:
        return self._file.tell()

    @property
    def channel_count(self) -> int:
        return len(self._channels)

    def finish(self, metadata: dict[str, str]) -> None:
        """Write the metadata, indexes and summary, and close the file."""
        self._writer.add_metadata(METADATA_NAME, metadata)
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()


@dataclass(frozen=True, slots=True)
class Recorded:
    """One raw sample of a recording: where and when it was put, and its bytes."""

    log_ns: int
    key: str
    payload: bytes
    attachment: bytes | None


def read_samples(path: Path) -> Iterator[Recorded]:
    """The raw samples of the recording at ``path``, in log-time order."""
    try:
        with path.open("rb") as file:
            reader = make_reader(file)
            summary = reader.get_summary()
            topics = None
            if summary is not None:
                topics = [c.topic for c in summary.channels.values()
                          if _is_raw(summary.schemas.get(c.schema_id))]  # fmt: skip
            for schema, channel, message in reader.iter_messages(topics=topics):
                if not _is_raw(schema):
                    continue
                raw = channels.decode_raw(message.data)
                key = channels.raw_key(channel.topic, dict(channel.metadata))
                yield Recorded(message.log_time, key, raw.payload, raw.attachment)
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
    except (McapError, DecodeError, ValueError) as exc:
        raise RecordingError(f"{path} is not a readable uav-fabric recording: {exc}") from None


def recorded_keys(path: Path) -> Counter[str]:
    """How many raw samples the recording at ``path`` holds, by key (from its summary; a
    pass over its samples when it has none, as a recording cut short)."""
    try:
        with path.open("rb") as file:
            summary = make_reader(file).get_summary()
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
    except (McapError, ValueError) as exc:
        raise RecordingError(f"{path} is not a readable uav-fabric recording: {exc}") from None
    if summary is None or summary.statistics is None:
        return Counter(s.key for s in read_samples(path))
    counts = summary.statistics.channel_message_counts
    return Counter({
        channels.raw_key(c.topic, dict(c.metadata)): counts.get(c.id, 0)
        for c in summary.channels.values() if _is_raw(summary.schemas.get(c.schema_id))
    })  # fmt: skip


def _is_raw(schema: object) -> bool:
    return getattr(schema, "name", None) == channels.RAW_SCHEMA
