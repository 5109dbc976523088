"""Publishing the simulated camera: schedule, frame messages, and a real `uav sim` on zenoh."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from sim.test_sim_integration import Client, streams, take_off
from support import UAV, Proc, endpoint, free_port, run_uav

from agents.camera.devices import open_source
from agents.vision import ndvi
from fabric.messages import CameraFrame, decode
from fabric.session import Profile, open_session
from vehicles.sim.camera import (
    CameraPublisher,
    CameraSchedule,
    VehicleCamera,
    camera_pose,
    capture_time,
)
from vehicles.sim.config import VehicleConfig
from vehicles.sim.fieldmodel import FieldSpec, parse_field
from vehicles.sim.render import Renderer, View
from vehicles.sim.vehicle import SimVehicle

R = msgspec.structs.replace


def small_field(start_north_m: float = -1.0) -> FieldSpec:
    base = FieldSpec()
    return R(
        base,
        rows=R(base.rows, count=3, length_m=8.0, start_north_m=start_north_m),
        ndvi=R(base.ndvi, zones=[]),
        margin_m=2.0,
    )


@cache
def small_renderer() -> Renderer:
    return Renderer(small_field())


def test_schedule_keeps_rendering_within_the_budget() -> None:
    s = CameraSchedule(period_s=0.1, budget=0.5)
    assert s.decide(0.1, wall_s=10.0)
    s.rendered(10.0, 10.004)  # 4 ms: the next frame may start 4 ms after it ended
    assert not s.decide(0.2, wall_s=10.006)
    assert s.decide(0.3, wall_s=10.008)
    s.rendered(10.008, 10.009)
    assert s.decide(0.4, wall_s=10.0101)
    assert (s.counters.frames, s.counters.throttled, s.counters.missed) == (2, 1, 0)
    s.decide(0.9, wall_s=11.0)  # the loop was late by four periods
    assert s.counters.missed == 4
    with pytest.raises(ValueError, match="budget"):
        CameraSchedule(0.1, 0.0)


def test_full_budget_never_throttles() -> None:
    s = CameraSchedule(period_s=0.05, budget=1.0)
    for k in range(100):
        assert s.decide(0.05 * k, wall_s=0.001 * k)
        s.rendered(0.001 * k, 0.001 * k + 0.0009)
    assert s.counters.throttled == 0


def test_camera_pose_folds_in_the_mount() -> None:
    v = SimVehicle(VehicleConfig(), 0.0)
    pose = v.pose_at(0.0)
    cam = FieldSpec().camera
    msg = camera_pose(pose, cam)
    assert (msg.tilt_deg, msg.vfov_deg, msg.gimbal_yaw_deg) == (15.0, 64.0, 0.0)
    f = 120.0 / math.tan(math.radians(32.0))
    assert msg.hfov_deg == pytest.approx(math.degrees(2 * math.atan(160.0 / f)))
    v.gimbal_pitch_deg, v.gimbal_yaw_deg = -70.0, 12.0
    follow = camera_pose(v._pose(v.sim_time), R(cam, follow_gimbal=True))
    assert follow.tilt_deg == pytest.approx(20.0)
    assert follow.gimbal_yaw_deg == pytest.approx(12.0)


def test_capture_time_is_the_pose_time() -> None:
    v = SimVehicle(VehicleConfig(ekf_delay_s=0.0), 100.0)
    assert capture_time(v, 103.2) == pytest.approx(3.2)  # idle: any time is a pose time
    v.tick(104.0)
    v.arm(104.0)
    v.tick(104.12)
    latest = v.history.latest
    assert latest is not None
    assert v.busy
    assert capture_time(v, 104.14) == latest.time_s


class FakePublisher:
    def __init__(self, key: str, out: list[tuple[str, bytes]]) -> None:
        self.key, self.out = key, out

    def put(self, payload: bytes) -> None:
        self.out.append((self.key, payload))

    def undeclare(self) -> None:
        pass


class FakeSession:
    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str) -> FakePublisher:
        return FakePublisher(key, self.puts)


def test_publisher_puts_both_cameras_of_every_vehicle() -> None:
    zs = FakeSession()
    vehicles = [SimVehicle(VehicleConfig(sysid=i + 1), 0.0) for i in range(2)]
    cams = [
        VehicleCamera(vid, v, small_renderer()) for vid, v in zip(("a", "b"), vehicles, strict=True)
    ]
    clock = iter(np.arange(0.0, 100.0, 0.001))
    pub = CameraPublisher(zs, cams, hz=10.0, wall=lambda: float(next(clock)))  # type: ignore[arg-type]
    pub.on_tick(0.5)
    pub.on_tick(0.6)
    assert [k for k, _ in zs.puts] == [
        f"uav/{v}/camera/{c}" for v in "ab" for c in ("rgb", "red", "nir")
    ] * 2
    red = decode(zs.puts[-2][1], CameraFrame)
    assert (red.camera, red.encoding, len(red.data)) == ("red", "mono8", 320 * 240)
    msg = decode(zs.puts[-1][1], CameraFrame)
    assert (red.seq, red.time_boot_s, red.pose) == (msg.seq, msg.time_boot_s, msg.pose)
    assert (msg.vehicle, msg.camera, msg.seq, msg.encoding) == ("b", "nir", 2, "bgr8")
    assert (msg.width, msg.height, len(msg.data)) == (320, 240, 320 * 240 * 3)
    assert msg.time_boot_s == pytest.approx(0.6)
    assert msg.pose is not None
    image = np.frombuffer(msg.data, np.uint8).reshape(240, 320, 3)
    truth = small_renderer().truth(View.of(msg.pose))
    assert ndvi.index_stats(image).mean == pytest.approx(truth.mean, abs=1e-12)
    band = np.frombuffer(red.data, np.uint8).reshape(240, 320)
    assert ndvi.ndvi_stats(image[:, :, 2], band).mean == pytest.approx(truth.mean, abs=1e-12)
    assert "2 frames" in pub.summary()
    only = FakeSession()
    CameraPublisher(only, cams[:1], hz=10.0, names=("nir",)).on_tick(0.5)  # type: ignore[arg-type]
    assert [k for k, _ in only.puts] == ["uav/a/camera/nir"]
    with pytest.raises(ValueError, match="cameras must be among"):
        CameraPublisher(only, cams, hz=10.0, names=("thermal",))  # type: ignore[arg-type]


def test_bad_camera_arguments_are_one_line() -> None:
    res = run_uav("sim", "--camera-hz", "5", "--count", "2", "--ids", "1")
    assert res.returncode == 2
    assert "--ids names 1 vehicles" in res.stderr
    res = run_uav("sim", "--ids", "Bad!")
    assert res.returncode == 2
    assert "not a vehicle id" in res.stderr


@pytest.fixture
def sim_with_camera(tmp_path: Path) -> Iterator[tuple[str, list[str], Path]]:
    """`uav sim` of two vehicles with cameras at 10 Hz, speedup 5, listening on a port."""
    field = tmp_path / "field.json"
    field.write_bytes(msgspec.json.encode(small_field()))
    ep = endpoint(free_port())
    proc = Proc([*UAV, "sim", "--count", "2", "--base-port", "0", "--speedup", "5",
                 "--ekf-delay", "2", "--camera-hz", "10", "--ids", "a,b", "--field", str(field),
                 "--listen", ep, "--no-multicast"])  # fmt: skip
    try:
        proc.wait_for(r"^ready$", 60)
        urls = [line.split()[4] for line in proc.lines if line.startswith("vehicle ")]
        yield ep, urls, field
    finally:
        assert proc.stop() == 0
        assert any(line.startswith("camera: ") for line in proc.lines), proc.lines[-5:]


@pytest.mark.integration
def test_uav_sim_publishes_posed_frames_in_simulated_time(
    sim_with_camera: tuple[str, list[str], Path],
) -> None:
    ep, urls, field = sim_with_camera
    renderer = Renderer(parse_field(json.loads(field.read_text())))
    mav = Client(urls[0], sysid=1)
    with open_session(Profile(mode="peer", connect=(ep,), multicast=False)) as zs:
        rgb = open_source("zenoh:a/rgb?depth=100&first_frame_s=20", session=zs)
        nir = open_source("zenoh:uav/b/camera/nir?depth=100", session=zs)
        try:
            frames = [rgb.read(10.0) for _ in range(20)]
            assert all(f is not None for f in frames)
            got: list[Any] = frames
            seqs = [f.seq for f in got]
            times = [f.time_boot_s for f in got]
            assert seqs == sorted(seqs)
            assert times == sorted(times)
            rate = (seqs[-1] - seqs[0]) / (times[-1] - times[0])  # frames per simulated second
            # never faster than --camera-hz; a loaded machine drops frames rather than queue
            # them (8 Hz seen with other suites beside it), so only a floor below
            assert 5.0 <= rate <= 10.0 * 1.15
            assert got[0].image.shape == (240, 320, 3)
            assert got[0].pose is not None
            # the NoIR frame of vehicle b is reproduced exactly from its pose and the field
            f = nir.read(10.0)
            assert f is not None
            assert f.pose is not None
            truth = renderer.truth(View.of(f.pose))
            assert ndvi.index_stats(f.image).mean == pytest.approx(truth.mean, abs=1e-9)
            # vehicle a takes off: its frames follow, and show the rows from 2 m
            streams(mav)
            take_off(mav, 2.0)
            mav.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 1800, timeout_s=20)
            high = next(fr for fr in iter(lambda: rgb.read(10.0), None) if -fr.pose.down_m > 1.7)
            assert high.pose.alt_rel_m == pytest.approx(-high.pose.down_m, abs=0.05)
            crop = renderer.truth(View.of(high.pose)).crop_fraction
            assert crop > 0.03
            green = high.image.astype(int)
            assert ((2 * green[..., 1] - green[..., 0] - green[..., 2]) > 60).mean() > crop / 2
        finally:
            rgb.close()
            nir.close()
            mav.close()
