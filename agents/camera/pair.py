"""Two cameras of one capture: a second band's frame matched to the first's by capture time.

NDVI needs the NIR and the red value of the same ground point at the same instant: the
red frame paired with a NIR frame must be the one of the same capture, not whichever came
last (at 2 m/s a frame period is 20 cm of field). ``BandPairs`` keeps the last frames of the
second camera (the red band) and matches them to the first's by ``time_boot_s``, the
autopilot clock both carry from the simulator or a synchronised camera head.

- A live source (zenoh, V4L2, Picamera2) is drained into a short history on ``collect``.
  ``match(frame)`` returns the frame whose ``time_boot_s`` is within ``tolerance_s`` of the
  first camera's; when it has not come yet it waits up to ``wait_s``; when a later frame
  came first, or the wait ends, the capture has no pair (None: the NIR frame is skipped).
- Frames without ``time_boot_s`` cannot be matched by time: a live source gives its newest
  frame; a file or folder its next frame (files pair in order, frame by frame).
"""

from __future__ import annotations

import time
from collections import deque

from agents.camera.health import CameraHealth
from agents.camera.source import Frame, LiveSource

DEFAULT_TOLERANCE_S = 0.001
DEFAULT_WAIT_S = 0.5
HISTORY = 16


class BandPairs:
    def __init__(
        self,
        band: CameraHealth,
        tolerance_s: float = DEFAULT_TOLERANCE_S,
        wait_s: float = DEFAULT_WAIT_S,
    ) -> None:
        self.band = band
        self.tolerance_s = tolerance_s
        self.wait_s = wait_s
        self.live = isinstance(band.source, LiveSource)
        self.history: deque[Frame] = deque(maxlen=HISTORY)

    def collect(self) -> None:
        """Take every frame the live band has delivered so far into the history."""
        while self.live and (frame := self.band.read(0.0)) is not None:
            self.history.append(frame)

    def match(self, frame: Frame) -> Frame | None:
        """The band's frame of ``frame``'s capture, or None (see the module docstring)."""
        if not self.live:
            return self.band.read(self.wait_s)
        self.collect()
        t = frame.time_boot_s
        if t is None or (self.history and self.history[-1].time_boot_s is None):
            return self.history[-1] if self.history else self.band.read(self.wait_s)
        deadline = time.monotonic() + self.wait_s
        while True:
            for red in reversed(self.history):
                if red.time_boot_s is not None and abs(red.time_boot_s - t) <= self.tolerance_s:
                    return red
            newest = self.history[-1].time_boot_s if self.history else None
            if newest is not None and newest > t + self.tolerance_s:
                return None  # its pair was dropped: a later capture came first
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            got = self.band.read(left)
            if got is not None:
                self.history.append(got)
