"""The frame-source interface: ``Frame``, ``FrameSource``, specs, and the live hand-over.

The sources themselves are in ``agents.camera.devices`` (files, folders, V4L2, Picamera2: OpenCV
capture) and ``agents.camera.topic`` (the fabric); agents import ``agents.camera.devices``.
"""

from __future__ import annotations

import abc
import logging
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from fabric.errors import FabricError
from fabric.messages import Pose

LOG = logging.getLogger(__name__)
U8 = npt.NDArray[np.uint8]
LIVE_FIRST_FRAME_S = 5.0
_REOPEN_AFTER = 10  # consecutive failed grabs before a live device is reopened
_REOPEN_WAIT_S = 1.0


class CameraError(FabricError):
    """A camera that cannot be opened, or a spec that names none; the message is a sentence."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame: ``image`` (H, W, 3) uint8 BGR; ``capture_s`` unix seconds of capture (of
    reading, for files); ``seq`` the source's count from 1 (the publisher's, for zenoh);
    ``time_boot_s`` and ``pose`` when the frame carried them (zenoh); ``received_s`` the
    local monotonic time it arrived."""

    image: U8
    capture_s: float
    seq: int
    source: str
    time_boot_s: float | None = None
    pose: Pose | None = None
    received_s: float = 0.0


@dataclass
class SourceStats:
    """Counters of a source: ``frames`` delivered by ``read``, ``dropped`` (newer frames
    displaced unread ones), ``errors`` (failed grabs, undecodable payloads, wrong sizes)."""

    frames: int = 0
    dropped: int = 0
    errors: int = 0
    last_error: str = ""
    last_frame_s: float | None = None  # monotonic time of the last frame delivered


@dataclass(frozen=True)
class SourceSpec:
    """A parsed spec: ``kind`` (file, folder, v4l2, picamera2, zenoh), ``target``, options."""

    kind: str
    target: str
    options: dict[str, str] = field(default_factory=dict)
    text: str = ""

    def number(self, key: str, default: float) -> float:
        raw = self.options.get(key)
        if raw is None:
            return default
        try:
            return float(raw)
        except ValueError:
            raise CameraError(f"camera {self.text}: option {key}={raw!r} is not a number") from None

    def flag(self, key: str, default: bool) -> bool:
        raw = self.options.get(key)
        return default if raw is None else raw.lower() in ("1", "true", "yes", "on")


KINDS = ("file", "folder", "v4l2", "picamera2", "zenoh")


def parse_spec(text: str) -> SourceSpec:
    """``kind:target?k=v&...``; a bare path, device number or /dev/video path is inferred."""
    body, _, query = text.partition("?")
    options: dict[str, str] = {}
    for item in filter(None, query.split("&")):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CameraError(f"camera {text}: option {item!r} is not key=value")
        options[key] = value
    kind, sep, target = body.partition(":")
    if sep and kind in KINDS:
        if not target:
            raise CameraError(f"camera {text}: nothing after '{kind}:'")
        return SourceSpec(kind, target, options, text)
    if body.isdigit() or body.startswith("/dev/video"):
        return SourceSpec("v4l2", body, options, text)
    path = Path(body)
    if path.is_dir():
        return SourceSpec("folder", body, options, text)
    if path.is_file():
        return SourceSpec("file", body, options, text)
    raise CameraError(
        f"camera {text!r}: not a file, folder or device; use one of "
        + ", ".join(f"{k}:..." for k in KINDS)
    )


def as_bgr(image: Any) -> U8 | None:
    """A decoded image as (H, W, 3) uint8 BGR (grey and BGRA converted, 16-bit scaled), or
    None when it is no image."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        return None
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8:
        return None
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2BGR), np.uint8)
    if image.ndim == 3 and image.shape[2] == 3:
        return np.ascontiguousarray(image)
    return None


class FrameSource(abc.ABC):
    """The interface of every source; ``read`` is the only call an agent's loop needs."""

    def __init__(self, spec: SourceSpec) -> None:
        self.spec = spec
        self.name = spec.text
        self.stats = SourceStats()
        self.ended = False
        self._seq = 0

    @abc.abstractmethod
    def read(self, timeout_s: float | None = None) -> Frame | None:
        """The next frame, or None if none arrived within ``timeout_s`` (None: wait as long
        as it takes; a file at its end returns None at once)."""

    def close(self) -> None:  # noqa: B027 - a source with nothing to release keeps this
        """Release the camera; later reads return None."""

    def silent_s(self, now: float | None = None) -> float | None:
        """Seconds since the last frame was delivered (None before the first)."""
        last = self.stats.last_frame_s
        return None if last is None else (time.monotonic() if now is None else now) - last

    def _frame(self, image: U8, **extra: Any) -> Frame:
        self._seq += 1
        now = time.monotonic()
        self.stats.frames += 1
        self.stats.last_frame_s = now
        fields: dict[str, Any] = {"capture_s": time.time(), "seq": self._seq, **extra}
        return Frame(image=image, source=self.name, received_s=now, **fields)

    def _error(self, why: str) -> None:
        self.stats.errors += 1
        if self.stats.last_error != why:
            LOG.warning("camera %s: %s", self.name, why)
        self.stats.last_error = why

    def __iter__(self) -> Iterator[Frame]:
        """Frames until the source ends or is closed (waits through silences)."""
        while not self.ended:
            frame = self.read(1.0)
            if frame is not None:
                yield frame

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Pacer:
    """Releases frames at ``fps`` (0: at once) without drifting."""

    def __init__(self, fps: float) -> None:
        self.period_s = 1.0 / fps if fps > 0 else 0.0
        self._next: float | None = None

    def wait(self, timeout_s: float | None, stop: threading.Event) -> bool:
        """Wait for the next slot; False if it is later than ``timeout_s``."""
        if self.period_s == 0.0:
            return True
        now = time.monotonic()
        due = now if self._next is None else self._next
        if timeout_s is not None and due - now > timeout_s:
            stop.wait(timeout_s)
            return False
        if due > now:
            stop.wait(due - now)
        self._next = max(due, time.monotonic() - self.period_s) + self.period_s
        return True


class FrameBuffer:
    """The hand-over of a live source: producers ``put`` items, ``get`` waits for one;
    keeps the newest ``depth`` (older ones are dropped and counted)."""

    def __init__(self, depth: int, stats: SourceStats) -> None:
        self._items: deque[Any] = deque()
        self._depth = max(1, depth)
        self._stats = stats
        self._cond = threading.Condition()
        self.closed = False
        self.received = 0

    def put(self, item: Any) -> None:
        with self._cond:
            if len(self._items) >= self._depth:
                self._items.popleft()
                self._stats.dropped += 1
            self._items.append(item)
            self.received += 1
            self._cond.notify_all()

    def get(self, timeout_s: float | None) -> Any | None:
        with self._cond:
            self._cond.wait_for(lambda: self._items or self.closed, timeout_s)
            return self._items.popleft() if self._items else None

    def wait_first(self, timeout_s: float) -> bool:
        """Whether anything arrived (now or within ``timeout_s``)."""
        return self.wait_received(1, timeout_s)

    def wait_received(self, count: int, timeout_s: float) -> bool:
        """Whether ``count`` items have arrived in all (now or within ``timeout_s``)."""
        with self._cond:
            self._cond.wait_for(lambda: self.received >= count or self.closed, timeout_s)
            return self.received >= count

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class LiveSource(FrameSource):
    """A source fed from another thread through a ``FrameBuffer``; ``_decode`` turns an
    item into (image, Frame fields) or None (counted and skipped)."""

    def __init__(self, spec: SourceSpec, first_frame_s: float) -> None:
        super().__init__(spec)
        self.buffer = FrameBuffer(int(spec.number("depth", 1)), self.stats)
        self.first_frame_s = spec.number("first_frame_s", first_frame_s)

    def _decode(self, item: Any) -> tuple[U8, dict[str, Any]] | None:
        image: U8 = item
        return image, {}

    def _check_first(self) -> None:
        if self.first_frame_s > 0 and not self.buffer.wait_first(self.first_frame_s):
            self.close()
            raise CameraError(
                f"camera {self.spec.text}: opened, but no frame within {self.first_frame_s:g} s"
            )

    def read(self, timeout_s: float | None = None) -> Frame | None:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.buffer.closed:
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            item = self.buffer.get(left)
            if item is None:
                return None
            decoded = self._decode(item)
            if decoded is not None:
                return self._frame(decoded[0], **decoded[1])
        return None

    def close(self) -> None:
        self.buffer.close()


class CaptureSource(LiveSource):
    """A device grabbed on its own thread (``_grab``), reopened after repeated failures."""

    def __init__(self, spec: SourceSpec) -> None:
        super().__init__(spec, LIVE_FIRST_FRAME_S)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @abc.abstractmethod
    def _grab(self) -> U8 | None:
        """One frame from the device, or None when it gave none."""

    def _reopen(self) -> None:
        """Try to recover a device that stopped delivering."""

    def _run(self) -> None:
        failures = 0
        while not self._stop.is_set():
            image = self._grab()
            if image is not None:
                failures = 0
                self.buffer.put(image)
                continue
            failures += 1
            self._error("the camera delivered no frame")
            if failures >= _REOPEN_AFTER and not self._stop.wait(_REOPEN_WAIT_S):
                failures = 0
                self._reopen()

    def _start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"camera {self.name}", daemon=True)
        self._thread.start()
        self._check_first()

    def close(self) -> None:
        self._stop.set()
        super().close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
