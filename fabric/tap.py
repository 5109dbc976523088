"""A tap on the fabric: every sample ``uav record`` and ``uav foxglove`` take in, handed
from zenoh's threads to one consumer thread.

The subscriptions are :func:`fabric.channels.subscriptions`'; each callback only stamps
the sample (its zenoh timestamp, else the receive time) and queues it. The queue holds at
most ``budget_bytes`` of payloads: a consumer that falls behind (a slow disk under camera
frames) loses the newest samples, counted in ``dropped``, rather than the process its
memory. Liveliness changes (who came online, who went) arrive in the same queue.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from fabric import channels, discovery
from fabric.channels import ChannelMessage, Sample, Translator

DEFAULT_BUDGET_BYTES = 256 * 1024 * 1024
PresenceEvent = tuple[str, str, bool, int]  # (kind, name, online, receive time ns)


class Tap:
    def __init__(
        self,
        session: zenoh.Session,
        vehicles: Sequence[str] = (),
        cameras: Sequence[str] | None = None,
        budget_bytes: int = DEFAULT_BUDGET_BYTES,
    ) -> None:
        self.vehicles = tuple(vehicles)
        self.budget_bytes = budget_bytes
        self.dropped = 0
        self.unstamped = 0  # samples without a zenoh timestamp (logged at receive time)
        self._queue: collections.deque[Sample | PresenceEvent] = collections.deque()
        self._queued_bytes = 0
        self._ready = threading.Condition()
        self._subs: list[Any] = [
            session.declare_subscriber(key, self._on_sample)
            for key in channels.subscriptions(self.vehicles, cameras)
        ]
        self._directory: discovery.Directory | None = discovery.Directory(
            session, self._on_presence
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not channels.wanted(key, self.vehicles):
            return
        ts = sample.timestamp
        log_ns = ts.get_time_as_ntp64().as_nanos() if ts is not None else time.time_ns()
        attachment = sample.attachment
        item = Sample(key, sample.payload.to_bytes(),
                      attachment.to_bytes() if attachment is not None else None, log_ns,
                      stamped=ts is not None)  # fmt: skip
        self._put(item, len(item.payload))

    def _on_presence(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle" and self.vehicles and name not in self.vehicles:
            return
        self._put((kind, name, online, time.time_ns()), 0)

    def _put(self, item: Sample | PresenceEvent, size: int) -> None:
        with self._ready:
            if self._queued_bytes + size > self.budget_bytes:
                self.dropped += 1
                return
            if isinstance(item, Sample) and not item.stamped:
                self.unstamped += 1
            self._queue.append(item)
            self._queued_bytes += size
            self._ready.notify()

    def get(self, timeout_s: float) -> Sample | PresenceEvent | None:
        """The next sample or liveliness change, or None after ``timeout_s``."""
        with self._ready:
            if not self._queue and not self._ready.wait(timeout_s):
                return None
            if not self._queue:
                return None
            item = self._queue.popleft()
            if isinstance(item, Sample):
                self._queued_bytes -= len(item.payload)
            return item

    def close(self) -> None:
        """Stop taking samples in (those queued can still be read with ``get``)."""
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        if self._directory is not None:
            self._directory.close()
            self._directory = None


def pump(
    tap: Tap,
    translator: Translator,
    write: Callable[[ChannelMessage], None],
    stop: threading.Event,
    tick: Callable[[], None] | None = None,
) -> int:
    """Translate and ``write`` what the tap takes in until ``stop`` is set, then what it
    had queued; ``tick`` runs about once a second. Returns the number of samples."""
    samples = 0
    last_tick = time.monotonic()
    while True:
        if stop.is_set():
            tap.close()  # what is queued is still written
        item = tap.get(0.0 if stop.is_set() else 0.2)
        if item is None and stop.is_set():
            return samples
        if isinstance(item, Sample):
            samples += 1
            for message in translator.translate(item):
                write(message)
        elif item is not None:
            write(translator.presence(*item))
        if tick is not None and time.monotonic() - last_tick >= 1.0:
            last_tick = time.monotonic()
            tick()
