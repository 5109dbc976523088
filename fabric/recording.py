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
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.summary import Summary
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
        try:
            # publish time: the same zenoh timestamp (MCAP: the log time when none other)
            self._writer.add_message(channel_id, message.log_ns, message.data, message.log_ns,
                                     seq)  # fmt: skip
        except OSError as exc:  # a full disk: one line, not a traceback
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None
        self.messages += 1

    def flush(self) -> None:
        """Write out what is buffered (a chunk): a recording cut short after this keeps it."""
        try:
            self._writer.flush()  # type: ignore[no-untyped-call]
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None

    def size_bytes(self) -> int:
        return self._file.tell()

    @property
    def channel_count(self) -> int:
        return len(self._channels)

    def finish(self, metadata: dict[str, str]) -> None:
        """Write the metadata, indexes and summary, and close the file."""
        try:
            self._writer.add_metadata(METADATA_NAME, metadata)
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._file.close()
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror}") from None


@dataclass(frozen=True, slots=True)
class Recorded:
    """One raw sample of a recording: where and when it was put, and its bytes."""

    log_ns: int
    key: str
    payload: bytes
    attachment: bytes | None


def read_samples(path: Path) -> Iterator[Recorded]:
    """The raw samples of the recording at ``path``, in log-time order. A recording cut
    short (its recorder killed) has no summary: it is read from the start, in the order it
    was written, up to where it was cut."""
    try:
        with path.open("rb") as file:
            summary = _summary(file)
            if summary is None:
                # in the order recorded: sorting would need the whole file, and it is cut
                written = NonSeekingReader(file).iter_messages(log_time_order=False)
                found = _messages(written, cut_ok=True)
            else:
                topics = [c.topic for c in summary.channels.values()
                          if _is_raw(summary.schemas.get(c.schema_id))]  # fmt: skip
                found = _messages(make_reader(file).iter_messages(topics=topics), cut_ok=False)
            for schema, channel, message in found:
                if _is_raw(schema):
                    raw = channels.decode_raw(message.data)
                    key = channels.raw_key(channel.topic, dict(channel.metadata))
                    yield Recorded(message.log_time, key, raw.payload, raw.attachment)
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
    except (McapError, DecodeError, ValueError) as exc:
        raise RecordingError(f"{path} is not a readable uav-fabric recording: {exc}") from None


def _summary(file: IO[bytes]) -> Summary | None:
    """The summary of a finished recording; None for one cut short (or an empty one)."""
    try:
        return make_reader(file).get_summary()
    except McapError:
        file.seek(0)
        make_reader(file).get_header()  # not even a start: not an MCAP file
        return None
    finally:
        file.seek(0)


def _messages(found: Iterator[Any], *, cut_ok: bool) -> Iterator[Any]:
    try:
        yield from found
    except McapError:  # where a recording cut short ends
        if not cut_ok:
            raise


def recorded_keys(path: Path) -> Counter[str]:
    """How many raw samples the recording at ``path`` holds, by key (from its summary; a
    pass over its samples when it has none, as a recording cut short)."""
    try:
        with path.open("rb") as file:
            summary = _summary(file)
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
