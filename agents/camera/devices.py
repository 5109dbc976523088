"""Frame sources: every camera an agent can read, behind one small interface.

A source is opened from a spec string (``open_source``):

=============================== ==========================================================
spec                            source
=============================== ==========================================================
``file:PATH`` (or a video path) a video file, once (``?loop=1`` to repeat); an image
                                file repeats itself
``folder:DIR`` (or a directory) the images in DIR (png, jpg, bmp, tif, webp) by name,
                                looping (``?loop=0`` to stop at the end)
``v4l2:N`` / ``v4l2:/dev/videoN`` a V4L2 device (``cv2.CAP_V4L2``); ``width``, ``height``,
                                ``fps``, ``fourcc`` options
``picamera2:N``                 a Raspberry Pi camera through Picamera2 (when importable);
                                ``width``, ``height``
``zenoh:uav/ID/camera/NAME``    frames on the fabric (``fabric.messages.CameraFrame``,
(or ``zenoh:ID/NAME``)          bgr8, mono8 or jpeg); needs ``session=``
=============================== ==========================================================

Options follow ``?`` as ``key=value&...``: ``fps=N`` paces files and folders to N frames
per second (default: as fast as they are read), ``depth=N`` how many unread frames a live
source (v4l2, picamera2, zenoh) keeps (default 1: the newest; older ones are dropped and
counted), ``first_frame_s=S`` how long opening waits for a first frame (live cameras 5 s,
zenoh 0 = do not wait).

Every source yields ``Frame``: ``image`` (H, W, 3) uint8 BGR, ``capture_s`` (unix seconds),
and from a zenoh ``CameraFrame`` its ``pose`` and ``time_boot_s`` (the autopilot clock).
``read(timeout_s)`` returns the next frame, or None when none came in time: a camera that
stops delivering is a timeout the agent sees (``stats``, ``silent_s``), never an exception;
a file at its end returns None at once and sets ``ended``. What cannot be opened — a
missing file or device, an absent Picamera2, an unreadable first image, a bad spec — is
one ``CameraError`` with a sentence, raised by ``open_source``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from agents.camera.source import (
    LIVE_FIRST_FRAME_S,
    U8,
    CameraError,
    CaptureSource,
    Frame,
    FrameSource,
    Pacer,
    SourceSpec,
    SourceStats,
    as_bgr,
    parse_spec,
)

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})
__all__ = [
    "LIVE_FIRST_FRAME_S",
    "CameraError",
    "FolderSource",
    "Frame",
    "FrameSource",
    "Picamera2Source",
    "SourceSpec",
    "SourceStats",
    "V4l2Source",
    "VideoFileSource",
    "open_source",
    "parse_spec",
]


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """OpenCV logs its own warnings on a failed open; our CameraError says it better."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)


class VideoFileSource(FrameSource):
    """A video file through ``cv2.VideoCapture``, read on demand."""

    def __init__(self, spec: SourceSpec) -> None:
        super().__init__(spec)
        path = Path(spec.target)
        if not path.is_file():
            raise CameraError(f"camera {spec.text}: no such video file {spec.target}")
        with _quiet_opencv():
            self._cap = cv2.VideoCapture(str(path))
        ok, first = self._cap.read() if self._cap.isOpened() else (False, None)
        image = as_bgr(first) if ok else None
        if image is None:
            self._cap.release()
            raise CameraError(f"camera {spec.text}: {spec.target} is not a video OpenCV can read")
        self._pending: U8 | None = image
        self.loop = spec.flag("loop", False)
        self._pacer = Pacer(spec.number("fps", 0.0))
        self._closed = threading.Event()

    def _grab(self) -> U8 | None:
        ok, raw = self._cap.read()
        if not ok and self.loop and self.stats.frames > 0:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, raw = self._cap.read()
        return as_bgr(raw) if ok else None

    def read(self, timeout_s: float | None = None) -> Frame | None:
        if self.ended or self._closed.is_set():
            return None
        if not self._pacer.wait(timeout_s, self._closed):
            return None
        image, self._pending = (
            (self._pending, None)
            if self._pending is not None
            else (
                self._grab(),
                None,
            )
        )
        if image is None:
            self.ended = True
            return None
        return self._frame(image)

    def close(self) -> None:
        self._closed.set()
        self._cap.release()


class FolderSource(FrameSource):
    """The images of a folder in name order (or one image file), looping by default."""

    def __init__(self, spec: SourceSpec) -> None:
        super().__init__(spec)
        where = Path(spec.target)
        if spec.kind == "file":
            self.paths = [where] if where.is_file() else []
        elif where.is_dir():
            self.paths = sorted(p for p in where.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        else:
            raise CameraError(f"camera {spec.text}: no such folder {spec.target}")
        if not self.paths:
            kinds = ", ".join(sorted(IMAGE_SUFFIXES))
            raise CameraError(f"camera {spec.text}: no images ({kinds}) in {spec.target}")
        if self._load(self.paths[0]) is None:
            raise CameraError(f"camera {spec.text}: cannot read the image {self.paths[0]}")
        self.loop = spec.flag("loop", True)
        self._pacer = Pacer(spec.number("fps", 0.0))
        self._closed = threading.Event()
        self._next = 0

    @staticmethod
    def _load(path: Path) -> U8 | None:
        data = np.fromfile(path, dtype=np.uint8) if path.is_file() else np.zeros(0, np.uint8)
        return as_bgr(cv2.imdecode(data, cv2.IMREAD_UNCHANGED)) if data.size else None

    def read(self, timeout_s: float | None = None) -> Frame | None:
        if self.ended or self._closed.is_set():
            return None
        if not self._pacer.wait(timeout_s, self._closed):
            return None
        for _ in range(len(self.paths)):
            if self._next >= len(self.paths):
                if not self.loop:
                    break
                self._next = 0
            path = self.paths[self._next]
            self._next += 1
            image = self._load(path)
            if image is not None:
                return self._frame(image)
            self._error(f"cannot read the image {path}; skipped")
        self.ended = True
        return None

    def close(self) -> None:
        self._closed.set()


class V4l2Source(CaptureSource):
    """A V4L2 device: ``v4l2:0`` or ``v4l2:/dev/video0``."""

    def __init__(self, spec: SourceSpec) -> None:
        super().__init__(spec)
        target = spec.target
        self.device: int | str = int(target) if target.isdigit() else target
        if isinstance(self.device, str) and not Path(self.device).exists():
            raise CameraError(f"camera {spec.text}: no such device {self.device}")
        self._cap = self._open()
        self._start()

    def _open(self) -> Any:
        with _quiet_opencv():
            cap = cv2.VideoCapture(self.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            where = f"/dev/video{self.device}" if isinstance(self.device, int) else self.device
            raise CameraError(
                f"camera {self.spec.text}: cannot open the V4L2 device {where} "
                "(is it connected, and may this user open it?)"
            )
        if "fourcc" in self.spec.options:
            code = (self.spec.options["fourcc"] + "    ")[:4]
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*code))
        props = {"width": cv2.CAP_PROP_FRAME_WIDTH, "height": cv2.CAP_PROP_FRAME_HEIGHT}
        for key, prop in {**props, "fps": cv2.CAP_PROP_FPS}.items():
            if key in self.spec.options:
                cap.set(prop, self.spec.number(key, 0.0))
        return cap

    def _grab(self) -> U8 | None:
        ok, raw = self._cap.read()
        return as_bgr(raw) if ok else None

    def _reopen(self) -> None:
        self._cap.release()
        try:
            self._cap = self._open()
        except CameraError as exc:
            self._error(str(exc))

    def close(self) -> None:
        super().close()
        self._cap.release()


class Picamera2Source(CaptureSource):
    """A Raspberry Pi camera through Picamera2: ``picamera2:0`` (frames in BGR order)."""

    def __init__(self, spec: SourceSpec) -> None:
        super().__init__(spec)
        try:
            from picamera2 import Picamera2  # type: ignore[import-not-found]  # noqa: PLC0415
        except ImportError:
            raise CameraError(
                f"camera {spec.text}: Picamera2 is not installed (on Raspberry Pi OS: "
                "sudo apt install python3-picamera2)"
            ) from None
        size = (int(spec.number("width", 640)), int(spec.number("height", 480)))
        try:
            self._cam = Picamera2(int(spec.number("index", float(spec.target))))
            # "RGB888" is stored B, G, R: OpenCV's order
            config = self._cam.create_video_configuration(main={"size": size, "format": "RGB888"})
            self._cam.configure(config)
            self._cam.start()
        except (RuntimeError, IndexError, ValueError, OSError) as exc:
            raise CameraError(f"camera {spec.text}: Picamera2 cannot start camera: {exc}") from None
        self._start()

    def _grab(self) -> U8 | None:
        try:
            return as_bgr(self._cam.capture_array("main"))
        except (RuntimeError, OSError) as exc:
            self._error(f"capture failed: {exc}")
            return None

    def close(self) -> None:
        super().close()
        with contextlib.suppress(RuntimeError, OSError):
            self._cam.stop()
            self._cam.close()


def open_source(spec: str, *, session: Any = None) -> FrameSource:
    """Open the camera ``spec`` names (see the module docstring); CameraError otherwise.

    ``session`` (a zenoh session from ``fabric.session.open_session``) is needed by zenoh
    sources only."""
    parsed = parse_spec(spec)
    if parsed.kind == "file":
        if Path(parsed.target).suffix.lower() in IMAGE_SUFFIXES:
            return FolderSource(parsed)  # one still image, repeated
        return VideoFileSource(parsed)
    if parsed.kind == "folder":
        return FolderSource(parsed)
    if parsed.kind == "v4l2":
        return V4l2Source(parsed)
    if parsed.kind == "picamera2":
        if not parsed.target.isdigit():
            raise CameraError(f"camera {spec}: picamera2 takes a camera number, e.g. picamera2:0")
        return Picamera2Source(parsed)
    from agents.camera.topic import ZenohSource  # noqa: PLC0415

    return ZenohSource(parsed, session)
