"""The fabric as a camera: frames on ``uav/<id>/camera/<name>`` (``CameraFrame``) as a source.

The zenoh callback only hands the payload over (``FrameBuffer``, newest ``depth`` kept);
``read`` decodes on the agent's thread: ``bgr8`` and ``mono8`` raw pixels (the size must
match ``width`` x ``height``) and ``jpeg``. A payload that is not a CameraFrame, or whose
pixels do not fit, is logged, counted in ``stats.errors`` and skipped.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import zenoh

from agents.camera.source import U8, CameraError, LiveSource, SourceSpec, as_bgr
from fabric import keys, messages
from fabric.errors import DecodeError, FabricError
from fabric.messages import CameraFrame


def topic_key(target: str) -> str:
    """``uav/ID/camera/NAME`` as given, or ``ID/NAME`` expanded; CameraError otherwise."""
    parts = target.split("/")
    try:
        if len(parts) == 2:
            return keys.camera(parts[0], parts[1])
        if len(parts) == 4 and parts[0] == keys.ROOT and parts[2] == "camera":
            return keys.camera(parts[1], parts[3]) if "*" not in target else target
    except FabricError as exc:
        raise CameraError(f"camera zenoh:{target}: {exc}") from None
    raise CameraError(f"camera zenoh:{target}: expected uav/<id>/camera/<name> or <id>/<name>")


def frame_image(msg: CameraFrame) -> U8:
    """The (H, W, 3) uint8 BGR pixels of a CameraFrame; ValueError saying why not."""
    if msg.encoding == "jpeg":
        image = as_bgr(cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR))
        if image is None:
            raise ValueError("the JPEG does not decode")
        return image
    channels = 3 if msg.encoding == "bgr8" else 1
    want = msg.width * msg.height * channels
    if msg.width <= 0 or msg.height <= 0 or len(msg.data) != want:
        raise ValueError(
            f"{msg.encoding} {msg.width}x{msg.height} needs {want} bytes, got {len(msg.data)}"
        )
    raw = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, channels)
    image = as_bgr(raw)
    if image is None:  # unreachable for these shapes; keeps the type exact
        raise ValueError("not an image")
    return image


class ZenohSource(LiveSource):
    """A camera topic: ``zenoh:uav/1/camera/rgb`` or ``zenoh:1/rgb``."""

    def __init__(self, spec: SourceSpec, session: zenoh.Session | None) -> None:
        super().__init__(spec, 0.0)
        self.key = topic_key(spec.target)
        if session is None:
            raise CameraError(f"camera {spec.text}: a zenoh source needs a session")
        self._sub: zenoh.Subscriber[None] | None = session.declare_subscriber(
            self.key, self._on_sample
        )
        self._check_first()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.buffer.put(sample.payload.to_bytes())

    def _decode(self, item: Any) -> tuple[U8, dict[str, Any]] | None:
        try:
            msg = messages.decode(item, CameraFrame)
            image = frame_image(msg)
        except (DecodeError, ValueError) as exc:
            self._error(f"bad frame on {self.key}: {exc}")
            return None
        extra = {"pose": msg.pose, "time_boot_s": msg.time_boot_s}
        if msg.capture_s:
            extra["capture_s"] = msg.capture_s
        if msg.seq:
            extra["seq"] = msg.seq
        return image, extra

    def close(self) -> None:
        super().close()
        sub, self._sub = getattr(self, "_sub", None), None
        if sub is not None:
            sub.undeclare()
