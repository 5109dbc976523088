"""`uav camera`: the telemetry camera's core (pairing, rate, home) and its frames beside the
simulator's own, then the crop-row agent following a row through it (real processes)."""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest
from support import UAV, Proc

from agents.demo import metrics as dm
from fabric import keys, messages
from fabric.messages import AgentStatus, Attitude, CameraFrame, Home, Position, Status
from fabric.session import Profile, open_session
from vehicles.geo import offset_to_latlon
from vehicles.sim.camera import camera_pose
from vehicles.sim.config import VehicleConfig
from vehicles.sim.fieldmodel import FieldGeometry, FieldSpec, default_field
from vehicles.sim.telemetry_camera import TelemetryCamera
from vehicles.sim.vehicle import SimVehicle

HOME = Home(lat_deg=-35.363261, lon_deg=149.165230, alt_msl_m=584.0, valid=True)
CAMERA = FieldSpec().camera


def sample(t: float, north: float = 0.0, east: float = 0.0, alt: float = 2.0,
           yaw: float = 0.0, stamp: float = 100.0) -> tuple[Position, Attitude]:  # fmt: skip
    lat, lon = offset_to_latlon(HOME.lat_deg, HOME.lon_deg, north, east)
    pos = Position(time_boot_s=t, stamp_s=stamp, lat_deg=lat, lon_deg=lon,
                   alt_msl_m=HOME.alt_msl_m + alt, alt_rel_m=alt, north_m=north, east_m=east,
                   down_m=-alt)  # fmt: skip
    return pos, Attitude(time_boot_s=t, stamp_s=stamp, roll_deg=2.0, pitch_deg=-3.0, yaw_deg=yaw)


def test_a_frame_is_one_sample_with_its_time_and_pose() -> None:
    cam = TelemetryCamera(CAMERA, hz=10.0)
    pos, att = sample(12.5, north=3.0, east=-1.0, alt=2.5, yaw=90.0, stamp=1234.5)
    cam.handle_home(HOME)
    assert cam.handle_position(pos) is None  # its attitude has not come yet
    capture = cam.handle_attitude(att)
    assert capture is not None
    assert (capture.time_boot_s, capture.stamp_s) == (12.5, 1234.5)
    p = capture.pose
    assert (p.north_m, p.east_m, p.down_m) == pytest.approx((3.0, -1.0, -2.5), abs=1e-6)
    assert (p.roll_deg, p.pitch_deg, p.yaw_deg) == pytest.approx((2.0, -3.0, 90.0))
    assert (p.tilt_deg, p.vfov_deg) == (CAMERA.tilt_deg, CAMERA.fov_deg)
    assert cam.handle_attitude(att) is None  # the same sample again: no second frame


def test_the_pose_is_the_simulators_for_the_same_state() -> None:
    """What uav sim renders for its vehicle, uav camera renders from that vehicle's
    telemetry (to the centimetre: GLOBAL_POSITION_INT's 1e-7 degrees)."""
    vehicle = SimVehicle(VehicleConfig(ekf_delay_s=0.0), 0.0)
    vehicle.tick(1.0)
    vehicle.arm(1.0)
    vehicle.tick(6.0)
    truth = vehicle.pose_at(vehicle.sim_time - vehicle.boot_time)
    expected = camera_pose(truth, CAMERA)
    home = vehicle.cfg.home
    cam = TelemetryCamera(CAMERA, hz=10.0)
    cam.handle_home(Home(lat_deg=home.lat_deg, lon_deg=home.lon_deg, alt_msl_m=home.alt_m,
                         valid=True))  # fmt: skip
    pos = Position(time_boot_s=truth.time_s, lat_deg=round(truth.lat_deg, 7),
                   lon_deg=round(truth.lon_deg, 7), alt_msl_m=truth.alt_msl_m,
                   alt_rel_m=truth.alt_rel_m)  # fmt: skip
    att = Attitude(time_boot_s=truth.time_s, roll_deg=math.degrees(truth.roll_rad),
                   pitch_deg=math.degrees(truth.pitch_rad),
                   yaw_deg=math.degrees(truth.yaw_rad))  # fmt: skip
    cam.handle_position(pos)
    capture = cam.handle_attitude(att)
    assert capture is not None
    got = msgspec.structs.asdict(capture.pose)
    for name, value in msgspec.structs.asdict(expected).items():
        tol = 0.02 if name in ("north_m", "east_m") else 1e-3 if name.endswith("_m") else 1e-6
        assert got[name] == pytest.approx(value, abs=tol), name


def test_frames_come_at_the_rate_in_autopilot_time() -> None:
    cam = TelemetryCamera(CAMERA, hz=10.0)
    cam.handle_home(HOME)
    times = []
    for k in range(200):  # samples at 40 Hz of autopilot time, with jitter
        t = 0.025 * k + (0.004 if k % 3 == 0 else 0.0)
        pos, att = sample(t)
        cam.handle_position(pos)
        if (c := cam.handle_attitude(att)) is not None:
            times.append(c.time_boot_s)
    assert len(times) == pytest.approx(50, abs=1)
    assert min(np.diff(times)) >= 0.075 - 1e-9  # a quarter period early at most
    assert cam.counters.skipped == 200 - len(times)


def test_no_frame_before_a_home_and_the_home_holds_in_flight() -> None:
    cam = TelemetryCamera(CAMERA, hz=10.0)
    pos, att = sample(1.0)
    cam.handle_position(pos)
    assert cam.handle_attitude(att) is None
    assert cam.counters.no_home == 1
    cam.handle_home(Home(valid=False))
    assert cam.anchor is None
    cam.handle_home(HOME)
    cam.handle_status(Status(landed=False))
    lat, lon = offset_to_latlon(HOME.lat_deg, HOME.lon_deg, 10.0, 0.0)
    cam.handle_home(Home(lat_deg=lat, lon_deg=lon, alt_msl_m=584.0, valid=True))  # moved aloft
    assert cam.anchor == HOME
    cam.handle_status(Status(landed=True))
    cam.handle_home(Home(lat_deg=lat, lon_deg=lon, alt_msl_m=584.0, valid=True))  # on the ground
    assert cam.anchor is not None
    assert cam.anchor.lat_deg == lat
    assert cam.counters.home_changes == 1


def test_samples_that_are_not_numbers_make_no_frame() -> None:
    cam = TelemetryCamera(CAMERA, hz=10.0)
    cam.handle_home(Home(lat_deg=math.nan, valid=True))
    assert cam.anchor is None
    cam.handle_home(HOME)
    pos, att = sample(1.0)
    assert cam.handle_position(msgspec.structs.replace(pos, lat_deg=math.inf)) is None
    assert cam.handle_attitude(msgspec.structs.replace(att, yaw_deg=math.nan)) is None
    assert cam.counters.invalid == 2
    cam.handle_position(pos)
    assert cam.handle_attitude(att) is not None


def test_a_rebooted_autopilot_starts_the_clock_again() -> None:
    cam = TelemetryCamera(CAMERA, hz=10.0)
    cam.handle_home(HOME)
    for t in (50.0, 50.1, 3.0, 3.1):
        pos, att = sample(t)
        cam.handle_position(pos)
        assert cam.handle_attitude(att) is not None, t


# --- `uav camera` beside `uav sim`: the crop-row agent follows a row ----------------------


@pytest.fixture
def telemetry_fleet(router: str, tmp_path: Path) -> Iterator[list[Proc]]:
    """uav sim without cameras, a vehicle agent publishing at 40 Hz, and uav camera."""
    conn = ["--connect", router, "--no-multicast"]
    config = tmp_path / "vehicle.toml"
    config.write_text("[rates]\nfast_hz = 40.0\n")  # 10 Hz of autopilot time at speedup 4
    sim = Proc([*UAV, "sim", "--base-port", "0", "--speedup", "4"])
    procs = [sim]
    try:
        port = sim.wait_for(r"^vehicle 1 sysid 1 (tcp:\S+)").group(1)
        sim.wait_for("^ready")
        procs.append(Proc([*UAV, "vehicle", "--id", "1", "--autopilot", port, "--config",
                           str(config), *conn]))  # fmt: skip
        procs[-1].wait_for("ready")
        procs.append(Proc([*UAV, "camera", "--vehicle", "1", "--hz", "10", *conn]))
        procs[-1].wait_for("^camera 1 ready")
        yield procs
    finally:
        for proc in reversed(procs):
            proc.stop()


@pytest.mark.integration
def test_the_croprow_agent_follows_a_row_over_uav_camera(
    router: str, telemetry_fleet: list[Proc]
) -> None:
    path: list[dm.Sample] = []
    frames: queue.SimpleQueue[CameraFrame] = queue.SimpleQueue()
    state = {"state": "", "rows": 0}
    lock = threading.Lock()

    def on_position(s: object) -> None:
        pos = messages.decode(s.payload.to_bytes(), Position)  # type: ignore[attr-defined]
        with lock:
            path.append(dm.Sample(pos.time_boot_s, pos.north_m, pos.east_m, pos.alt_rel_m,
                                  pos.heading_deg, state["state"]))  # fmt: skip

    def on_state(s: object) -> None:
        st = messages.decode(s.payload.to_bytes(), AgentStatus)  # type: ignore[attr-defined]
        with lock:
            state["state"] = st.state
            state["rows"] = int(st.counters.get("rows_followed", 0))

    with open_session(Profile(mode="client", connect=(router,), multicast=False)) as zs:
        zs.declare_subscriber(keys.telemetry("1", "position"), on_position)
        zs.declare_subscriber(keys.data("1", "croprow", "state"), on_state)
        zs.declare_subscriber(keys.camera("1", "nir"), lambda s: frames.put(
            messages.decode(s.payload.to_bytes(), CameraFrame)))  # fmt: skip
        first = frames.get(timeout=20)  # the camera publishes on the ground already
        assert (first.camera, first.encoding, first.width, first.height) == (
            "nir", "bgr8", 320, 240)  # fmt: skip
        assert first.time_boot_s is not None
        assert first.pose is not None
        agent = Proc([*UAV, "agent", "croprow", "--vehicle", "1", "--rows", "5", "--row-heading",
                      "0", "--start", "now", "--connect", router, "--no-multicast"])  # fmt: skip
        telemetry_fleet.append(agent)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and state["rows"] < 1:
            time.sleep(0.2)  # the agents fly; this loop only watches
        with lock:
            followed, flown = state["rows"], list(path)
    assert followed >= 1, agent.lines[-20:]
    geom = FieldGeometry(default_field())
    rms = dm.cross_track_rms(flown, geom)
    assert rms is not None
    assert rms <= 0.10
    assert dm.row_coverage(flown, geom)[0] >= 0.90  # the first row, end to end
