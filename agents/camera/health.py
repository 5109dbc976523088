"""A camera's health as an agent sees it: good frames through, bad ones counted, changes told.

``CameraHealth`` wraps a frame source. ``read`` returns only frames the vision code can
take: a ``(H, W, 3)`` uint8 image of the size the camera started with. Everything else the
camera delivers is *bad* and dropped with its reason: payloads the source itself could not
decode (``SourceStats.errors``: not a ``CameraFrame``, pixels that do not fit, a JPEG that
does not decode) and frames whose size changed mid-flight (the follower's metres per
pixel and the NDVI band pairing assume one sensor mode).

Theory of operation. The condition is judged over the last ``window_s`` (monotonic):
``bad`` while a bad frame came within the window, else ``ok`` while a good one did, else
``silent`` (also before the first frame, once the window has passed since the start).
``poll(now)`` returns a :class:`CameraReport` when the condition changed, so the agent
logs it and publishes it on its data topic once per change, not per frame; the mission's
own camera timeout still decides the safe state (a bad frame never reaches it, so a
camera sending only garbage looks like a silent one to the mission).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from agents.camera.source import Frame, FrameSource
from agents.vision.frame import FrameError, check_frame

log = logging.getLogger(__name__)
Condition = Literal["starting", "ok", "silent", "bad"]
DEFAULT_WINDOW_S = 1.0


@dataclass(frozen=True, slots=True)
class CameraReport:
    """A change of the camera's condition: ``state`` and a sentence saying why."""

    state: Condition
    detail: str
    counters: dict[str, int]


class CameraHealth:
    def __init__(
        self,
        source: FrameSource,
        *,
        window_s: float = DEFAULT_WINDOW_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.source = source
        self.window_s = window_s
        self.clock = clock
        self.size: tuple[int, int] | None = None  # (width, height) of the first good frame
        self.condition: Condition = "starting"
        self.frames = 0
        self.bad = 0
        self.silences = 0
        self.last_reason = ""
        self._started = clock()
        self._last_good: float | None = None
        self._last_bad: float | None = None
        self._errors_seen = source.stats.errors

    def read(self, timeout_s: float | None) -> Frame | None:
        """The next good frame within ``timeout_s``, or None (bad ones are counted)."""
        frame = self.source.read(timeout_s)
        now = self.clock()
        errors = self.source.stats.errors
        if errors > self._errors_seen:
            self._bad(now, self.source.stats.last_error, errors - self._errors_seen)
            self._errors_seen = errors
        if frame is None:
            return None
        reason = self._check(frame)
        if reason:
            self._bad(now, reason)
            return None
        self.frames += 1
        self._last_good = now
        return frame

    def _check(self, frame: Frame) -> str:
        try:
            image = check_frame(frame.image)
        except FrameError as exc:
            return str(exc)
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.size is None:
            self.size = size
        elif size != self.size:
            w, h = self.size
            return f"frame size changed from {w}x{h} to {size[0]}x{size[1]}"
        return ""

    def _bad(self, now: float, reason: str, count: int = 1) -> None:
        self.bad += count
        self._last_bad = now
        if reason != self.last_reason:
            log.warning("camera %s: bad frame: %s", self.source.name, reason)
        self.last_reason = reason

    def counters(self) -> dict[str, int]:
        return {"frames": self.frames, "bad_frames": self.bad, "silences": self.silences}

    def judge(self, now: float) -> Condition:
        """The condition at ``now`` (see the module docstring)."""
        w = self.window_s
        if self._last_bad is not None and now - self._last_bad <= w:
            return "bad"
        if self._last_good is not None and now - self._last_good <= w:
            return "ok"
        if self._last_good is None and self._last_bad is None and now - self._started <= w:
            return "starting"
        return "silent"

    def poll(self, now: float | None = None) -> CameraReport | None:
        """The report of a change of condition since the last call, else None."""
        now = self.clock() if now is None else now
        state = self.judge(now)
        if state == self.condition:
            return None
        self.condition = state
        if state == "silent":
            self.silences += 1
            last = self._last_good if self._last_good is not None else self._started
            detail = f"no frame for {now - last:.1f} s"
        elif state == "bad":
            detail = f"{self.bad} bad frames so far, last: {self.last_reason}"
        else:
            w, h = self.size or (0, 0)
            detail = f"frames arriving ({w}x{h})"
        report = CameraReport(state, detail, self.counters())
        level = logging.INFO if state == "ok" else logging.WARNING
        log.log(level, "camera %s: %s: %s", self.source.name, state, detail)
        return report

    def close(self) -> None:
        self.source.close()
