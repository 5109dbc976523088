"""The simulated camera of any autopilot: which telemetry sample each frame shows.

Theory of operation
-------------------
``uav camera`` renders the simulator's field (``vehicles.sim.render``) for a vehicle it
does not simulate: a real SITL copter or a real one on the bench. It sees only the vehicle
agent's telemetry, so every frame shows one *sample* of it: the ``position`` and the
``attitude`` the agent published for the same autopilot time (``time_boot_s``; the agent
publishes both from one state, so their times are equal). The frame's pose and
``time_boot_s`` are that sample's, never an extrapolation, so that what an agent computes
from a frame pairs with the vehicle's position at that time exactly as with ``uav sim``.

The field is placed as ``uav sim`` places it: in local NED metres about the vehicle's
home (the simulator's EKF origin is its home). The home is ``uav/<id>/telemetry/home``,
followed while the vehicle is landed and held while it flies (ArduCopter resets home
when it arms, and a home moved in flight must not move the field under the vehicle).
North and east come from the sample's latitude and longitude about that home, down
from its altitude above it, with the flat-earth formulas of the simulator.

At most ``hz`` frames per second of autopilot time are made (the simulator's
``--camera-hz``: under SITL's ``--speedup``, simulated seconds), and never more than one
per sample: the vehicle agent's ``rates.fast_hz`` (wall clock) bounds the rate.
Sans-IO: samples in, :class:`Capture` (what to render) out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fabric.messages import Attitude, Home, Position, Status
from fabric.messages import Pose as FramePose
from vehicles.geo import latlon_to_offset
from vehicles.sim.camera import camera_pose
from vehicles.sim.fieldmodel import CameraSpec
from vehicles.sim.pose import Pose as SimPose

PAIR_TOLERANCE_S = 0.02  # a position and an attitude this close in autopilot time pair
REBOOT_S = 1.0  # autopilot time going back by more than this: it rebooted


@dataclass(frozen=True)
class Capture:
    """One frame to render: its pose (camera mount folded in) and the sample's times."""

    pose: FramePose
    time_boot_s: float  # autopilot time of the telemetry sample
    stamp_s: float  # unix time the vehicle agent published it (0.0: unknown)


@dataclass
class Counters:
    captures: int = 0
    no_home: int = 0  # pairs before any home: nothing to place the field by
    skipped: int = 0  # pairs beyond the frame rate
    home_changes: int = 0
    invalid: int = 0  # samples with a value that is not a finite number


class TelemetryCamera:
    """Pairs position and attitude samples into captures; see the module docstring."""

    def __init__(self, camera: CameraSpec, hz: float) -> None:
        if not hz > 0:
            raise ValueError(f"frame rate must be > 0 Hz, not {hz}")
        self.camera = camera
        self.period_s = 1.0 / hz
        self.anchor: Home | None = None  # the home the field is placed about
        self.landed = True
        self.counters = Counters()
        self._position: Position | None = None
        self._attitude: Attitude | None = None
        self._last_t: float | None = None  # time of the last pair taken
        self._due: float | None = None

    def handle_home(self, home: Home) -> None:
        if not home.valid or not _finite(home.lat_deg, home.lon_deg, home.alt_msl_m):
            return
        held = self.anchor
        if held is None or (self.landed and (held.lat_deg, held.lon_deg, held.alt_msl_m)
                            != (home.lat_deg, home.lon_deg, home.alt_msl_m)):  # fmt: skip
            self.counters.home_changes += held is not None
            self.anchor = home

    def handle_status(self, status: Status) -> None:
        self.landed = status.landed

    def handle_position(self, position: Position) -> Capture | None:
        p = position
        if not _finite(p.time_boot_s, p.lat_deg, p.lon_deg, p.alt_msl_m, p.alt_rel_m):
            self.counters.invalid += 1
            return None
        self._position = position
        return self._pair()

    def handle_attitude(self, attitude: Attitude) -> Capture | None:
        a = attitude
        if not _finite(a.time_boot_s, a.roll_deg, a.pitch_deg, a.yaw_deg):
            self.counters.invalid += 1
            return None
        self._attitude = attitude
        return self._pair()

    def _pair(self) -> Capture | None:
        pos, att = self._position, self._attitude
        if pos is None or att is None or abs(pos.time_boot_s - att.time_boot_s) > PAIR_TOLERANCE_S:
            return None
        t = pos.time_boot_s
        if self._last_t is not None and t < self._last_t - REBOOT_S:
            self._last_t = self._due = None  # the autopilot rebooted: its clock starts again
        if self._last_t is not None and t <= self._last_t:
            return None  # this sample was taken already (the agent repeats unchanged ones)
        self._last_t = t
        if self.anchor is None:
            self.counters.no_home += 1
            return None
        if self._due is not None and t < self._due - self.period_s / 4:
            self.counters.skipped += 1
            return None
        following = (self._due if self._due is not None else t) + self.period_s
        self._due = following if following > t else t + self.period_s
        self.counters.captures += 1
        return Capture(self.pose(pos, att, self.anchor), t, pos.stamp_s)

    def pose(self, pos: Position, att: Attitude, home: Home) -> FramePose:
        """The frame pose of a sample: NED about ``home``, the camera's mount folded in
        (``vehicles.sim.camera.camera_pose``, as ``uav sim`` does)."""
        north, east = latlon_to_offset(home.lat_deg, home.lon_deg, pos.lat_deg, pos.lon_deg)
        # telemetry carries no gimbal attitude: a gimbal-following camera keeps its tilt
        gimbal_pitch = (
            math.radians(self.camera.tilt_deg - 90.0) if self.camera.follow_gimbal else 0.0
        )
        sim = SimPose(
            time_s=pos.time_boot_s,
            north_m=north,
            east_m=east,
            down_m=home.alt_msl_m - pos.alt_msl_m,
            lat_deg=pos.lat_deg,
            lon_deg=pos.lon_deg,
            alt_msl_m=pos.alt_msl_m,
            alt_rel_m=pos.alt_rel_m,
            roll_rad=math.radians(att.roll_deg),
            pitch_rad=math.radians(att.pitch_deg),
            yaw_rad=math.radians(att.yaw_deg),
            vel_ned_m_s=(0.0, 0.0, 0.0),
            gimbal_pitch_rad=gimbal_pitch,
            gimbal_yaw_rad=0.0,
            armed=not self.landed,
            sprayer_on=False,
        )
        return camera_pose(sim, self.camera)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
