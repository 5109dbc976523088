"""CameraHealth: good frames pass, bad ones are counted, each change of condition told once."""

from __future__ import annotations

import numpy as np

from agents.camera.health import CameraHealth
from agents.camera.source import Frame, FrameSource, parse_spec


class Script(FrameSource):
    """A source playing a list: an array is a frame, a string an error, None silence."""

    def __init__(self, items: list[object]) -> None:
        super().__init__(parse_spec("zenoh:1/test"))
        self.items = items

    def read(self, timeout_s: float | None = None) -> Frame | None:
        item = self.items.pop(0) if self.items else None
        if isinstance(item, str):
            self._error(item)
            return None
        if item is None:
            return None
        return self._frame(item)  # type: ignore[arg-type]


def frame(w: int = 32, h: int = 24) -> np.ndarray:
    return np.zeros((h, w, 3), np.uint8)


def test_conditions_change_once_each() -> None:
    t = [0.0]
    src = Script([frame(), frame(), "bad payload", frame(16, 12), None, None, frame()])
    health = CameraHealth(src, window_s=1.0, clock=lambda: t[0])
    assert health.poll() is None  # starting
    states = []
    for now in (0.1, 0.2, 0.3, 0.4, 1.5, 2.6, 2.7):
        t[0] = now
        got = health.read(0.0)
        report = health.poll()
        states.append((got is not None, report.state if report else None))
    assert states == [
        (True, "ok"),
        (True, None),
        (False, "bad"),
        (False, None),  # 16x12: another size than the camera's first frame
        (False, "silent"),  # nothing for a whole window (bad frames are not frames)
        (False, None),
        (True, "ok"),
    ]
    assert health.counters() == {"frames": 3, "bad_frames": 2, "silences": 1}
    assert health.last_reason == "frame size changed from 32x24 to 16x12"


def test_a_camera_that_never_delivers_is_silent() -> None:
    t = [0.0]
    health = CameraHealth(Script([]), window_s=0.5, clock=lambda: t[0])
    t[0] = 0.4
    assert health.read(0.0) is None
    assert health.poll() is None
    t[0] = 0.6
    report = health.poll()
    assert report is not None
    assert (report.state, report.detail) == ("silent", "no frame for 0.6 s")
