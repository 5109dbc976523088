"""A live camera's frame intake, as the crop-row agent's loop reads it: always the newest frame.

A live source (the zenoh camera topic, a V4L2 grabber) hands frames over from another
thread; the agent's loop reads them through ``CameraHealth``. When the loop falls behind
(its vision took longer than a frame period), the frames that arrived meanwhile must not
queue up: the next read is the newest frame, the older ones are dropped and counted.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from agents.camera.health import CameraHealth
from agents.camera.source import LiveSource, parse_spec


class FedSource(LiveSource):
    """A live source fed by the test, as ``ZenohSource`` is fed by its zenoh callback."""

    def __init__(self, spec: str = "zenoh:uav/1/camera/rgb") -> None:
        super().__init__(parse_spec(spec), 0.0)

    def feed(self, level: int) -> None:
        self.buffer.put(np.full((24, 32, 3), level, np.uint8))

    def _decode(self, item: Any) -> tuple[Any, dict[str, Any]]:
        return item, {}


def level(frame: Any) -> int:
    return int(frame.image[0, 0, 0])


def test_after_a_busy_spell_the_next_read_is_the_newest_frame() -> None:
    source = FedSource()
    camera = CameraHealth(source)
    source.feed(1)
    first = camera.read(0.1)
    assert first is not None
    assert level(first) == 1
    for k in range(2, 8):  # six frames arrive while the loop runs its vision on frame 1
        source.feed(k)
    newest = camera.read(0.1)
    assert newest is not None
    assert level(newest) == 7
    assert source.stats.dropped == 5  # frames 2..6, never read
    assert camera.read(0.05) is None  # nothing stale is left to replay
    assert camera.frames == 2
    assert camera.bad == 0


def test_frames_from_another_thread_never_queue_behind_the_loop() -> None:
    source = FedSource()
    camera = CameraHealth(source)
    fed = threading.Event()

    def producer() -> None:
        for k in range(1, 101):
            source.feed(k)
        fed.set()

    thread = threading.Thread(target=producer)
    thread.start()
    fed.wait(5.0)
    thread.join(5.0)
    frame = camera.read(0.1)
    assert frame is not None
    assert level(frame) == 100
    assert source.stats.dropped == 99
    assert camera.read(0.05) is None


def test_the_default_intake_keeps_one_frame_and_a_deeper_one_is_asked_for() -> None:
    shallow = FedSource()
    for k in (1, 2, 3):
        shallow.feed(k)
    frame = shallow.read(0.1)
    assert frame is not None
    assert level(frame) == 3
    assert shallow.read(0.05) is None
    deep = FedSource("zenoh:uav/1/camera/rgb?depth=3")  # asked for: a short queue, oldest first
    for k in (1, 2, 3, 4):
        deep.feed(k)
    got = [level(f) for f in (deep.read(0.1), deep.read(0.1), deep.read(0.1)) if f is not None]
    assert got == [2, 3, 4]
    assert deep.stats.dropped == 1
