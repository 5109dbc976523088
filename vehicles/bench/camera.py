"""The guidance-loop bench's camera: the simulator's field seen from the vehicle, at a rate.

It follows the vehicle agent's ``position``, ``attitude``, ``home`` and ``status``
telemetry (``vehicles.sim.telemetry_camera`` turns a sample into a frame pose, as ``uav
camera`` does), and on its own thread renders the RGB frame of the newest pose
(``vehicles.sim.render``) every ``1 / hz`` wall seconds and publishes it as a raw ``bgr8``
``CameraFrame`` on ``uav/<id>/camera/rgb``. ``capture_s`` is the unix time taken just before
the frame is encoded and put: where the loop's latency starts.

Along the rows the pose is wrapped back into the field (``FieldGeometry``: a camera past
``WRAP_MARGIN_M`` before the rows' end sees them again from ``WRAP_MARGIN_M`` after their
start), so a vehicle that follows a row sees rows for as long as the bench runs, and the
crop-row mission keeps streaming one setpoint per frame instead of turning at the row end.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import msgspec
import zenoh

from fabric import keys, messages
from fabric.client import Client
from fabric.messages import Attitude, CameraFrame, Home, Pose, Position, Status, Telemetry
from vehicles.sim.fieldmodel import FieldSpec, default_field
from vehicles.sim.render import Renderer, View
from vehicles.sim.telemetry_camera import Capture, TelemetryCamera

WRAP_MARGIN_M = 4.0
POSE_HZ = 50.0  # take every telemetry sample as a pose (the agent sends 10 Hz)


def field_of_size(width: int, height: int, base: FieldSpec | None = None) -> FieldSpec:
    """The field (default: the simulator's own) with its camera at ``width`` x ``height``."""
    spec = base or default_field()
    camera = msgspec.structs.replace(spec.camera, width_px=width, height_px=height)
    return msgspec.structs.replace(spec, camera=camera)


def wrapped(pose: Pose, spec: FieldSpec) -> Pose:
    """``pose`` moved back along the rows by whole periods while it is past their end."""
    rows = spec.rows
    h = math.radians(rows.heading_deg)
    along = (pose.north_m - rows.start_north_m) * math.cos(h)
    along += (pose.east_m - rows.start_east_m) * math.sin(h)
    end = rows.length_m - WRAP_MARGIN_M
    period = rows.length_m - 2.0 * WRAP_MARGIN_M
    if along <= end or period <= 0:
        return pose
    back = period * math.ceil((along - end) / period)
    return msgspec.structs.replace(
        pose, north_m=pose.north_m - back * math.cos(h), east_m=pose.east_m - back * math.sin(h)
    )


@dataclass
class Published:
    """What the camera sent: ``stamps[seq]`` the ``capture_s`` of each frame."""

    stamps: dict[int, float]
    seq: int = 0


class BenchCamera:
    def __init__(self, session: zenoh.Session, vehicle: str, spec: FieldSpec, hz: float) -> None:
        self.session = session
        self.vehicle = vehicle
        self.spec = spec
        self.period_s = 1.0 / hz
        self.renderer = Renderer(spec)
        self.poses = TelemetryCamera(spec.camera, POSE_HZ)
        self.published = Published(stamps={})
        self._latest: Capture | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._changed = threading.Condition(self._lock)
        self._publisher = session.declare_publisher(keys.camera(vehicle, "rgb"))
        self._client = Client(session, "bench-camera")
        for topic in ("home", "status", "position", "attitude"):
            self._client.subscribe_telemetry(vehicle, topic, self._on_telemetry)
        self._thread = threading.Thread(target=self._run, name="bench camera", daemon=True)

    def _on_telemetry(self, _vehicle: str, _topic: str, sample: Telemetry) -> None:
        with self._lock:
            capture = None
            if isinstance(sample, Home):
                self.poses.handle_home(sample)
            elif isinstance(sample, Status):
                self.poses.handle_status(sample)
            elif isinstance(sample, Position):
                capture = self.poses.handle_position(sample)
            elif isinstance(sample, Attitude):
                capture = self.poses.handle_attitude(sample)
            if capture is not None:
                self._latest = capture

    def start(self) -> None:
        self._thread.start()

    def wait_seq(self, seq: int, timeout_s: float) -> bool:
        """Whether frame ``seq`` has been published (now or within ``timeout_s``)."""
        with self._changed:
            return self._changed.wait_for(lambda: self.published.seq >= seq, timeout_s)

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if due > now and self._stop.wait(due - now):
                return
            due = max(due + self.period_s, time.monotonic() - self.period_s)
            with self._lock:
                capture = self._latest
            if capture is not None:
                self._publish(capture)

    def _publish(self, capture: Capture) -> None:
        pose = wrapped(capture.pose, self.spec)
        seq = self.published.seq + 1
        image = self.renderer.render(View.of(pose), capture.time_boot_s, seq).rgb
        stamp = time.time()
        msg = CameraFrame(vehicle=self.vehicle, camera="rgb", seq=seq, capture_s=stamp,
                          width=image.shape[1], height=image.shape[0], encoding="bgr8",
                          data=image.tobytes(), pose=pose,
                          time_boot_s=capture.time_boot_s)  # fmt: skip
        self._publisher.put(messages.encode(msg))
        with self._changed:
            self.published.stamps[seq] = stamp
            self.published.seq = seq
            self._changed.notify_all()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._client.close()
        self._publisher.undeclare()
