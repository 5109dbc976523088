"""The simulator's cameras on the fabric: each vehicle's RGB, NoIR and red frames, in sim time.

Every ``1 / hz`` simulated seconds (``SimServer.every``, on the server's loop) each vehicle's
true pose at that instant is turned into a ``fabric.messages.Pose`` (the camera's mount
folded in), the frames are rendered from that message's values (so that whoever holds the
message and the field can reproduce the view and its truth exactly, ``Renderer.truth``) and
published as raw ``bgr8`` ``CameraFrame``s on ``uav/<id>/camera/rgb`` and
``uav/<id>/camera/nir``, and the red band co-registered with the NoIR frame as ``mono8`` on
``uav/<id>/camera/red``, all with the same ``seq``, pose and ``time_boot_s`` (the
autopilot clock of the telemetry): an NDVI agent pairs NIR and red by that capture time.
The red band goes out before the NoIR frame, so it is usually there when its pair comes.

Rendering must never slow the simulation down: ``CameraSchedule`` lets frames take at most
``budget`` of the wall time (a frame that would exceed it is skipped and counted), and
periods the loop could not serve at all (it was late by more than a period) are counted as
missed. Puts use zenoh's default drop-on-congestion, so a slow subscriber cannot stall it.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from fabric import keys, messages
from fabric.messages import CameraFrame, Pose
from vehicles.sim.fieldmodel import CameraSpec
from vehicles.sim.pose import Pose as SimPose
from vehicles.sim.render import Rendered, Renderer, View
from vehicles.sim.server import SimServer
from vehicles.sim.vehicle import SimVehicle

LOG = logging.getLogger(__name__)
CAMERAS = ("rgb", "red", "nir")  # published in this order
DEFAULT_BUDGET = 0.5


@dataclass
class ScheduleCounters:
    frames: int = 0  # ticks rendered (one frame per camera per vehicle each)
    missed: int = 0  # periods that passed while the loop was busy elsewhere
    throttled: int = 0  # ticks skipped to keep rendering within the wall-time budget


class CameraSchedule:
    """Which camera ticks to render: sans-IO, simulated and wall times passed in.

    A tick at simulated ``sim_s`` is rendered unless the last frame's wall cost, spread at
    ``budget`` (a share of wall time, 0..1], has not yet elapsed: after a frame costing c
    seconds the next one may start ``c (1 - budget) / budget`` wall seconds after it ended.
    """

    def __init__(self, period_s: float, budget: float = DEFAULT_BUDGET) -> None:
        if not period_s > 0 or not 0 < budget <= 1:
            raise ValueError(f"need period_s > 0 and 0 < budget <= 1, got {period_s}, {budget}")
        self.period_s = period_s
        self.budget = budget
        self.counters = ScheduleCounters()
        self._last_sim: float | None = None
        self._free_at = -math.inf

    def decide(self, sim_s: float, wall_s: float) -> bool:
        """Whether to render the tick at ``sim_s``; counts what is skipped."""
        if self._last_sim is not None:
            gap = round((sim_s - self._last_sim) / self.period_s)
            self.counters.missed += max(gap - 1, 0)
        self._last_sim = sim_s
        if wall_s < self._free_at:
            self.counters.throttled += 1
            return False
        return True

    def rendered(self, started_wall_s: float, ended_wall_s: float) -> None:
        cost = max(ended_wall_s - started_wall_s, 0.0)
        self.counters.frames += 1
        self._free_at = ended_wall_s + cost * (1.0 - self.budget) / self.budget


def camera_pose(pose: SimPose, camera: CameraSpec) -> Pose:
    """The wire pose of a frame: the vehicle's true pose plus the camera's mount."""
    tilt = camera.tilt_deg
    gimbal_yaw = 0.0
    if camera.follow_gimbal:
        tilt = min(max(90.0 + math.degrees(pose.gimbal_pitch_rad), 0.0), 80.0)
        gimbal_yaw = math.degrees(pose.gimbal_yaw_rad)
    f = (camera.height_px / 2.0) / math.tan(math.radians(camera.fov_deg) / 2.0)
    return Pose(
        lat_deg=pose.lat_deg,
        lon_deg=pose.lon_deg,
        alt_rel_m=pose.alt_rel_m,
        north_m=pose.north_m,
        east_m=pose.east_m,
        down_m=pose.down_m,
        roll_deg=math.degrees(pose.roll_rad),
        pitch_deg=math.degrees(pose.pitch_rad),
        yaw_deg=math.degrees(pose.yaw_rad),
        tilt_deg=tilt,
        hfov_deg=math.degrees(2.0 * math.atan(camera.width_px / 2.0 / f)),
        vfov_deg=camera.fov_deg,
        gimbal_yaw_deg=gimbal_yaw,
    )


def capture_time(vehicle: SimVehicle, sim_now: float) -> float:
    """Seconds since boot of the pose a frame at ``sim_now`` shows: the last physics step
    when the vehicle is moving (its pose is known only at steps), else ``sim_now``."""
    t = sim_now - vehicle.boot_time
    latest = vehicle.history.latest
    if vehicle.busy and latest is not None and latest.time_s < t:
        return latest.time_s
    return t


def frame_messages(
    vehicle_id: str,
    seq: int,
    pose: Pose,
    frames: Rendered,
    time_boot_s: float,
    capture_s: float,
    names: tuple[str, ...] = CAMERAS,
) -> list[tuple[str, CameraFrame]]:
    """The ``CameraFrame`` of each camera in ``names`` (in publishing order) of one capture."""
    images = {"rgb": frames.rgb, "red": frames.red, "nir": frames.nir}
    out = []
    for name in (n for n in CAMERAS if n in names):
        image = images[name]
        msg = CameraFrame(
            vehicle=vehicle_id,
            camera=name,
            seq=seq,
            capture_s=capture_s,
            width=image.shape[1],
            height=image.shape[0],
            encoding="bgr8" if image.ndim == 3 else "mono8",
            data=image.tobytes(),
            pose=pose,
            time_boot_s=time_boot_s,
        )
        out.append((name, msg))
    return out


@dataclass
class VehicleCamera:
    """One vehicle's cameras: its id on the fabric, the simulated vehicle, its renderer."""

    vehicle_id: str
    vehicle: SimVehicle
    renderer: Renderer
    seq: int = 0
    publishers: dict[str, zenoh.Publisher] = field(default_factory=dict)


class CameraPublisher:
    """Publishes every vehicle's frames from the server loop; ``attach`` it to a server."""

    def __init__(
        self,
        session: zenoh.Session,
        cameras: list[VehicleCamera],
        hz: float,
        budget: float = DEFAULT_BUDGET,
        wall: Callable[[], float] = time.monotonic,
        names: tuple[str, ...] = CAMERAS,
    ) -> None:
        if not hz > 0:
            raise ValueError(f"camera rate must be > 0 Hz, got {hz}")
        unknown = set(names) - set(CAMERAS)
        if unknown or not names:
            raise ValueError(f"cameras must be among {', '.join(CAMERAS)}, got {names}")
        self.session = session
        self.cameras = cameras
        self.names = tuple(n for n in CAMERAS if n in names)
        self.schedule = CameraSchedule(1.0 / hz, budget)
        self._wall = wall
        for cam in cameras:
            keys.validate_id(cam.vehicle_id)
            for name in self.names:
                cam.publishers[name] = session.declare_publisher(keys.camera(cam.vehicle_id, name))

    def attach(self, server: SimServer) -> None:
        server.every(self.schedule.period_s, self.on_tick)

    def on_tick(self, sim_now: float) -> None:
        """The server's periodic callback: render and publish one frame per camera."""
        start = self._wall()
        if not self.schedule.decide(sim_now, start):
            return
        for cam in self.cameras:
            self._publish(cam, sim_now)
        self.schedule.rendered(start, self._wall())

    def _publish(self, cam: VehicleCamera, sim_now: float) -> None:
        t_boot = capture_time(cam.vehicle, sim_now)
        pose = camera_pose(cam.vehicle.pose_at(t_boot), cam.renderer.camera)
        cam.seq += 1
        frames = cam.renderer.render(View.of(pose), time_s=t_boot, seq=cam.seq)
        unix = time.time()
        for name, msg in frame_messages(cam.vehicle_id, cam.seq, pose, frames, t_boot, unix,
                                        self.names):  # fmt: skip
            cam.publishers[name].put(messages.encode(msg))

    def summary(self) -> str:
        c = self.schedule.counters
        return (
            f"camera: {c.frames} frames per camera published, {c.throttled} skipped to keep "
            f"within the {self.schedule.budget:.0%} wall-time budget, {c.missed} periods missed"
        )

    def close(self) -> None:
        for cam in self.cameras:
            for pub in cam.publishers.values():
                pub.undeclare()
            cam.publishers.clear()
