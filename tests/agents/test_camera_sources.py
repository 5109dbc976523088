"""Frame sources on small files made here, a real zenoh pair on loopback, and fake devices."""

from __future__ import annotations

import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import pytest
from support import endpoint, free_port

from agents.camera import devices as camera
from agents.camera.devices import CameraError, Frame, open_source, parse_spec
from fabric import messages
from fabric.messages import CameraFrame, Pose
from fabric.session import Profile, open_session


def solid(level: int, w: int = 64, h: int = 48) -> np.ndarray:
    return np.full((h, w, 3), level, np.uint8)


@pytest.fixture
def video(tmp_path: Path) -> Path:
    """A 5-frame MJPG AVI (this OpenCV build writes and reads it) of levels 0, 40, ... 160."""
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for k in range(5):
        writer.write(solid(40 * k))
    writer.release()
    return path


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    d = tmp_path / "frames"
    d.mkdir()
    for k in range(3):
        cv2.imwrite(str(d / f"f{k}.png"), np.full((10, 12), 50 * k + 10, np.uint8))  # grey
    cv2.imwrite(str(d / "f3.png"), np.full((10, 12, 4), 200, np.uint8))  # BGRA
    (d / "f4.png").write_bytes(b"not a png")
    (d / "notes.txt").write_text("ignored")
    return d


def levels(frames: list[Frame | None]) -> list[int]:
    return [round(float(f.image.mean())) if f is not None else -1 for f in frames]


def test_video_file_plays_once_then_ends(video: Path) -> None:
    with open_source(f"file:{video}") as src:
        frames = list(src)
        assert [round(v / 40) for v in levels(list(frames))] == [0, 1, 2, 3, 4]
        assert src.ended
        assert src.read(1.0) is None
        f = frames[0]
        assert f.image.shape == (48, 64, 3)
        assert f.image.dtype == np.uint8
        assert [fr.seq for fr in frames] == [1, 2, 3, 4, 5]
        assert f.pose is None
        assert f.time_boot_s is None
        assert f.capture_s > 1e9
    with open_source(str(video)) as src:  # a bare path is a file
        assert isinstance(src, camera.VideoFileSource)


def test_video_file_loops(video: Path) -> None:
    with open_source(f"file:{video}?loop=1") as src:
        got = levels([src.read(1.0) for _ in range(12)])
        assert [round(v / 40) for v in got] == [0, 1, 2, 3, 4] * 2 + [0, 1]
        assert not src.ended


def test_paced_file_waits_for_its_slot(video: Path) -> None:
    with open_source(f"file:{video}?fps=0.5") as src:
        assert src.read(1.0) is not None
        assert src.read(0.0) is None  # the next slot is 2 s away: a timeout, not a frame
        assert not src.ended


def test_folder_loops_in_name_order_skipping_bad_images(folder: Path) -> None:
    with open_source(f"folder:{folder}") as src:
        got = levels([src.read() for _ in range(9)])
        assert got == [10, 60, 110, 200, 10, 60, 110, 200, 10]
        assert src.stats.errors == 2  # f4.png, once per pass
        assert "f4.png" in src.stats.last_error
        f = src.read()
        assert f is not None
        assert f.image.shape == (10, 12, 3)
    with open_source(f"{folder}?loop=0") as src:  # a bare directory is a folder
        assert levels(list(src)) == [10, 60, 110, 200]
        assert src.ended


def test_one_image_file_repeats(folder: Path) -> None:
    with open_source(f"file:{folder / 'f1.png'}") as src:
        assert levels([src.read() for _ in range(3)]) == [60, 60, 60]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("file:/no/such.avi", "no such video file"),
        ("folder:/no/such", "no such folder"),
        ("/no/such/thing", "not a file, folder or device"),
        ("file:", "nothing after"),
        ("v4l2:/dev/video99", "no such device /dev/video99"),
        ("v4l2:63", "cannot open the V4L2 device /dev/video63"),
        ("picamera2:front", "takes a camera number"),
        ("zenoh:1/rgb", "needs a session"),
        ("zenoh:a/b/c", "expected uav/<id>/camera/<name>"),
        ("zenoh:Bad/rgb", "vehicle id"),
    ],
)
def test_a_missing_camera_is_one_clear_error(spec: str, message: str) -> None:
    with pytest.raises(CameraError, match=message) as err:
        open_source(spec)
    assert "\n" not in str(err.value)
    assert str(err.value).startswith("camera ")


def test_unreadable_media_are_clear_errors(tmp_path: Path, folder: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError, match="no images"):
        open_source(f"folder:{tmp_path / 'empty'}")
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"\0" * 100)
    with pytest.raises(CameraError, match="not a video OpenCV can read"):
        open_source(f"file:{bad}")
    with pytest.raises(CameraError, match="cannot read the image"):
        open_source(f"file:{folder / 'f4.png'}")
    with pytest.raises(CameraError, match="not key=value"):
        open_source(f"folder:{folder}?loop")
    with pytest.raises(CameraError, match="not a number"):
        open_source(f"folder:{folder}?fps=fast")


def test_spec_parsing() -> None:
    spec = parse_spec("v4l2:/dev/video2?width=640&height=480")
    assert (spec.kind, spec.target, spec.options) == (
        "v4l2",
        "/dev/video2",
        {"width": "640", "height": "480"},
    )
    assert parse_spec("0").kind == "v4l2"
    assert parse_spec("zenoh:uav/1/camera/nir").target == "uav/1/camera/nir"


def test_picamera2_absent_is_a_clear_error() -> None:
    try:
        import picamera2  # type: ignore[import-not-found]  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("Picamera2 is installed here")
    with pytest.raises(CameraError, match="Picamera2 is not installed"):
        open_source("picamera2:0")


def fake_picamera2(capture: Any, start_error: Exception | None = None) -> types.ModuleType:
    class Picamera2:
        def __init__(self, index: int) -> None:
            self.index = index

        def create_video_configuration(self, main: dict[str, Any]) -> dict[str, Any]:
            return {"main": main}

        def configure(self, config: dict[str, Any]) -> None:
            self.size = config["main"]["size"]

        def start(self) -> None:
            if start_error is not None:
                raise start_error

        def capture_array(self, name: str) -> np.ndarray:
            return np.asarray(capture(self.size))

        def stop(self) -> None: ...

        def close(self) -> None: ...

    module = types.ModuleType("picamera2")
    module.Picamera2 = Picamera2  # type: ignore[attr-defined]
    return module


def test_picamera2_frames_and_failures(monkeypatch: pytest.MonkeyPatch) -> None:
    def frames(size: tuple[int, int]) -> np.ndarray:
        time.sleep(0.002)  # a camera's frame interval, so the grab thread yields
        return np.full((size[1], size[0], 3), 77, np.uint8)

    monkeypatch.setitem(sys.modules, "picamera2", fake_picamera2(frames))
    with open_source("picamera2:0?width=32&height=24") as src:
        f = src.read(5.0)
        assert f is not None
        assert f.image.shape == (24, 32, 3)
        assert int(f.image[0, 0, 0]) == 77

    def broken(size: tuple[int, int]) -> np.ndarray:
        raise RuntimeError("camera unplugged")

    monkeypatch.setitem(sys.modules, "picamera2", fake_picamera2(broken))
    with pytest.raises(CameraError, match=r"opened, but no frame within 0.2 s"):
        open_source("picamera2:0?first_frame_s=0.2")
    bad_start = fake_picamera2(frames, RuntimeError("Camera __init__ sequence did not complete"))
    monkeypatch.setitem(sys.modules, "picamera2", bad_start)
    with pytest.raises(CameraError, match="Picamera2 cannot start camera"):
        open_source("picamera2:1")


class FakeCapture:
    """A V4L2 device that delivers ``good`` frames and then fails every grab."""

    opened: ClassVar[list[FakeCapture]] = []

    def __init__(self, device: Any, backend: int, good: int = 3) -> None:
        self.device, self.backend, self.good = device, backend, good
        self.props: dict[int, float] = {}
        FakeCapture.opened.append(self)

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def read(self) -> tuple[bool, np.ndarray | None]:
        time.sleep(0.001)  # a device blocks for its next frame
        if self.good <= 0:
            return False, None
        self.good -= 1
        return True, solid(90)

    def release(self) -> None: ...


def test_a_v4l2_camera_that_stops_is_a_timeout(monkeypatch: pytest.MonkeyPatch) -> None:
    FakeCapture.opened.clear()
    monkeypatch.setattr(camera.cv2, "VideoCapture", FakeCapture)
    with open_source("v4l2:0?width=320&height=240&fps=30&depth=10") as src:
        assert src.buffer.wait_received(3, 5.0)
        got = [src.read(1.0) for _ in range(3)]
        assert levels(got) == [90, 90, 90]
        assert src.read(0.2) is None  # stopped: the agent sees a timeout
        assert src.stats.errors > 0
        assert src.stats.last_error == "the camera delivered no frame"
        silent = src.silent_s()
        assert silent is not None
        assert silent >= 0.0
    dev = FakeCapture.opened[0]
    assert dev.device == 0
    assert dev.backend == cv2.CAP_V4L2
    assert dev.props[cv2.CAP_PROP_FRAME_WIDTH] == 320


# ---- zenoh ------------------------------------------------------------------------------


@pytest.fixture
def zenoh_pair() -> Iterator[tuple[Any, Any]]:
    """Two peer sessions on loopback, multicast off: (publisher side, subscriber side)."""
    ep = endpoint(free_port())
    with (
        open_session(Profile(mode="peer", listen=(ep,), multicast=False)) as pub,
        open_session(Profile(mode="peer", connect=(ep,), multicast=False)) as sub,
    ):
        yield pub, sub


def frame_msg(image: np.ndarray, seq: int, encoding: str = "bgr8", **kw: Any) -> bytes:
    data = cv2.imencode(".jpg", image)[1].tobytes() if encoding == "jpeg" else image.tobytes()
    h, w = image.shape[:2]
    msg = CameraFrame(vehicle="1", camera="rgb", seq=seq, width=w, height=h,
                      encoding=encoding, data=data, **kw)  # type: ignore[arg-type]  # fmt: skip
    return messages.encode(msg)


def deliver(pub: Any, src: Any, payloads: list[bytes], key: str = "uav/1/camera/rgb") -> None:
    """Put a probe until the subscriber has one (routes take a moment), then ``payloads``."""
    probe = frame_msg(solid(1, 4, 4), 10_000)
    deadline = time.monotonic() + 10.0
    while not src.buffer.wait_received(1, 0.05):
        assert time.monotonic() < deadline, "the subscriber never got a frame"
        pub.put(key, probe)
    assert src.read(1.0) is not None
    before = src.buffer.received
    for payload in payloads:
        pub.put(key, payload)
    assert src.buffer.wait_received(before + len(payloads), 5.0)


def test_zenoh_source_decodes_frames_with_pose(zenoh_pair: tuple[Any, Any]) -> None:
    pub, sub = zenoh_pair
    pose = Pose(north_m=1.5, east_m=-2.0, down_m=-2.0, yaw_deg=90.0, tilt_deg=15.0)
    img = np.random.default_rng(0).integers(0, 255, (24, 32, 3), dtype=np.uint8)
    grey = np.full((24, 32), 128, np.uint8)
    ramp = np.linspace(0, 255, 32, dtype=np.uint8)
    smooth = np.dstack([np.tile(ramp, (24, 1))] * 3)
    payloads = [
        frame_msg(img, 1, pose=pose, time_boot_s=12.5, capture_s=1_700_000_000.0),
        frame_msg(grey, 2, "mono8"),
        frame_msg(smooth, 3, "jpeg"),
        b"\x93garbage",  # not a CameraFrame
        frame_msg(img[:, :10], 4)[:-30],  # truncated pixels
        messages.encode(CameraFrame(seq=5, width=32, height=24, data=b"x" * 10)),  # wrong size
        messages.encode(CameraFrame(seq=6, encoding="jpeg", data=b"\xff\xd8 not really")),
        frame_msg(img, 7),
    ]
    with open_source("zenoh:1/rgb?depth=20", session=sub) as src:
        deliver(pub, src, payloads)
        a, b, c, d = (src.read(1.0) for _ in range(4))
        assert src.read(0.1) is None
    assert a is not None
    assert np.array_equal(a.image, img)
    assert (a.seq, a.time_boot_s, a.capture_s, a.pose) == (1, 12.5, 1_700_000_000.0, pose)
    assert b is not None
    assert b.image.shape == (24, 32, 3)
    assert int(b.image[0, 0, 2]) == 128
    assert c is not None
    assert np.abs(c.image.astype(int) - smooth).mean() < 6  # lossy
    assert d is not None
    assert d.seq == 7
    assert src.stats.errors == 4
    assert src.stats.frames == 5  # the probe and four good ones


def test_zenoh_source_keeps_the_newest_and_counts_drops(zenoh_pair: tuple[Any, Any]) -> None:
    pub, sub = zenoh_pair
    with open_source("zenoh:uav/1/camera/rgb", session=sub) as src:
        deliver(pub, src, [frame_msg(solid(k * 10, 8, 8), k) for k in range(1, 6)])
        f = src.read(1.0)
        assert f is not None
        assert f.seq == 5
        assert src.stats.dropped == 4
        assert src.read(0.1) is None


def test_zenoh_source_without_a_publisher(zenoh_pair: tuple[Any, Any]) -> None:
    _, sub = zenoh_pair
    with pytest.raises(CameraError, match=r"no frame within 0.3 s"):
        open_source("zenoh:2/nir?first_frame_s=0.3", session=sub)
    with open_source("zenoh:2/nir", session=sub) as src:  # default: open now, wait in read
        assert src.read(0.1) is None
        assert src.silent_s() is None
    assert src.read(0.1) is None  # closed
