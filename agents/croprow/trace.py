"""The crop-row agent's frame trace (``--trace FILE``): when each frame went through the loop.

One JSON line per frame the agent took, for ``uav bench loop``, which joins it with the
frames it published and the vehicle agent's executed trace (``uav vehicle
--trace-executed``): frame -> command id -> the MAVLink written. Fields, times in unix
seconds of this host:

- ``seq``, ``capture_s``: the frame's own (the publisher's count and stamp);
- ``received``: when the frame was in the agent's hands (decoded from the camera topic);
- ``seen``: when its vision was done (rows, the follower's guidance);
- ``commands``: ``[id, issued_at]`` of each command the frame's decision sent (``issued_at``
  is the command's own stamp, taken just before it was published);
- ``dropped``: the frames the camera source displaced unread so far (it keeps the newest).

The trace is off unless asked for, and then costs one line per frame, written after the
frame's commands went out. A write that fails stops the trace (logged once), never the agent.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import IO, Any

import msgspec

from fabric.errors import ConfigError

log = logging.getLogger(__name__)


class FrameTrace:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            # line-buffered: a bench reads it while the agent runs, a crash loses nothing
            self._file: IO[str] | None = self.path.open("w", encoding="utf-8", buffering=1)
        except OSError as exc:
            raise ConfigError(f"--trace {path}: {exc.strerror or exc}") from None
        self._encoder = msgspec.json.Encoder()
        self.lines = 0

    def frame(self, frame: Any, seen: float, handles: list[Any], dropped: int) -> None:
        """One frame: ``frame`` an ``agents.camera.source.Frame``, ``seen`` (unix) when its
        vision was done, ``handles`` the commands its decision sent."""
        if self._file is None:
            return
        # the frame carries the monotonic time it arrived: that instant in unix time
        received = time.time() - (time.monotonic() - frame.received_s)
        record = {
            "seq": frame.seq,
            "capture_s": frame.capture_s,
            "received": received,
            "seen": seen,
            "commands": [[h.id, h.command.issued_at] for h in handles],
            "dropped": dropped,
        }
        try:
            self._file.write(self._encoder.encode(record).decode() + "\n")
        except OSError as exc:
            log.warning("frame trace %s stopped: %s", self.path, exc)
            self.close()
            return
        self.lines += 1

    def close(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            try:
                file.close()
            except OSError as exc:
                log.warning("frame trace %s: %s", self.path, exc)
