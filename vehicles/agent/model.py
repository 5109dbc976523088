"""What the vehicle agent knows of its autopilot, folded from MAVLink messages.

Sans-IO: ``apply(msg, now)`` with pymavlink message objects from ``vehicles.mavlink``;
no clock is read. The model also renders the fabric's telemetry structs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from fabric import messages as fm
from vehicles import mavlink as mav

MODE_NAMES: dict[int, str] = {m.value: m.name for m in mav.CopterMode}
LINK_TIMEOUT_S = 1.5  # nothing heard for this long: the link is lost (DESIGN: within 2 s)


@dataclass
class StatusText:
    at: float
    severity: int
    text: str


@dataclass
class AutopilotModel:
    """The autopilot's last known state; every field is MAVLink's meaning, SI units."""

    system_id: int
    heartbeat_at: float | None = None
    link_up: bool = False
    custom_mode: int = -1
    armed: bool = False
    system_status: int = 0
    landed_state: int = mav.LandedState.UNDEFINED
    time_boot_s: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    alt_rel_m: float = 0.0
    heading_deg: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    vd_m_s: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_rate_deg_s: float = 0.0
    pitch_rate_deg_s: float = 0.0
    yaw_rate_deg_s: float = 0.0
    ground_speed_m_s: float = 0.0
    air_speed_m_s: float = 0.0
    climb_m_s: float = 0.0
    voltage_v: float = 0.0
    current_a: float = 0.0
    remaining_pct: float = -1.0
    consumed_mah: float = 0.0
    fix_type: int = 0
    satellites: int = 0
    hdop: float = 99.99
    gps_lat_deg: float = 0.0
    gps_lon_deg: float = 0.0
    gps_alt_m: float = 0.0
    home_valid: bool = False
    home_lat_deg: float = 0.0
    home_lon_deg: float = 0.0
    home_alt_m: float = 0.0
    prearm_ok: bool | None = None  # SYS_STATUS prearm-check health (None: not reported)
    position_at: float | None = None
    mission_current: int = -1
    mission_reached: int = -1
    texts: deque[StatusText] = field(default_factory=lambda: deque(maxlen=32))
    stream_at: float | None = None  # last non-heartbeat message: streams are flowing
    heard_at: float | None = None  # last message of any kind: the link is alive

    @property
    def mode(self) -> str:
        return MODE_NAMES.get(self.custom_mode, f"MODE{self.custom_mode}")

    @property
    def landed(self) -> bool:
        if self.landed_state == mav.LandedState.UNDEFINED:
            return not self.armed
        return self.landed_state == mav.LandedState.ON_GROUND

    def texts_since(self, since: float) -> list[str]:
        return [t.text for t in self.texts if t.at >= since]

    def apply(self, msg: Any, now: float) -> None:
        """Fold one message from the autopilot (others are filtered by the caller)."""
        kind = msg.get_type()
        self.heard_at = now
        handler = _HANDLERS.get(kind)
        if handler is None:
            return
        if kind != "HEARTBEAT":
            self.stream_at = now
        handler(self, msg, now)

    def check_link(self, now: float) -> bool:
        """Update ``link_up``; True when it changed.

        Up once a heartbeat came, and while anything at all is heard: with telemetry at
        10 Hz a lost heartbeat is no link loss, and a cut is noticed within 1.5 s (at
        1 Hz heartbeats only, one missed heartbeat is a loss, as with any 2 s rule).
        """
        heard = self.heard_at
        up = self.heartbeat_at is not None and heard is not None and now - heard <= LINK_TIMEOUT_S
        changed = up != self.link_up
        self.link_up = up
        if changed and not up:  # what we knew may be stale when it comes back (a reboot)
            self.landed_state = mav.LandedState.UNDEFINED
            self.stream_at = None
            self.heard_at = None
            self.home_valid = False
        return changed

    # --- fabric telemetry -----------------------------------------------------------

    def position(self) -> fm.Position:
        return fm.Position(
            time_boot_s=self.time_boot_s, lat_deg=self.lat_deg, lon_deg=self.lon_deg,
            alt_msl_m=self.alt_msl_m, alt_rel_m=self.alt_rel_m, north_m=self.north_m,
            east_m=self.east_m, down_m=self.down_m, heading_deg=self.heading_deg,
        )  # fmt: skip

    def attitude(self) -> fm.Attitude:
        return fm.Attitude(
            time_boot_s=self.time_boot_s, roll_deg=self.roll_deg, pitch_deg=self.pitch_deg,
            yaw_deg=self.yaw_deg, roll_rate_deg_s=self.roll_rate_deg_s,
            pitch_rate_deg_s=self.pitch_rate_deg_s, yaw_rate_deg_s=self.yaw_rate_deg_s,
        )  # fmt: skip

    def velocity(self) -> fm.Velocity:
        return fm.Velocity(
            time_boot_s=self.time_boot_s, north_m_s=self.vn_m_s, east_m_s=self.ve_m_s,
            down_m_s=self.vd_m_s, ground_speed_m_s=self.ground_speed_m_s,
            air_speed_m_s=self.air_speed_m_s, climb_m_s=self.climb_m_s,
        )  # fmt: skip

    def battery(self) -> fm.Battery:
        return fm.Battery(
            time_boot_s=self.time_boot_s, voltage_v=self.voltage_v, current_a=self.current_a,
            remaining_pct=self.remaining_pct, consumed_mah=self.consumed_mah,
        )  # fmt: skip

    def gps(self) -> fm.Gps:
        return fm.Gps(
            time_boot_s=self.time_boot_s, fix_type=self.fix_type, satellites=self.satellites,
            hdop=self.hdop, lat_deg=self.gps_lat_deg, lon_deg=self.gps_lon_deg,
            alt_msl_m=self.gps_alt_m,
        )  # fmt: skip

    def home(self) -> fm.Home:
        return fm.Home(
            time_boot_s=self.time_boot_s, lat_deg=self.home_lat_deg, lon_deg=self.home_lon_deg,
            alt_msl_m=self.home_alt_m, valid=self.home_valid,
        )  # fmt: skip


def _heartbeat(m: AutopilotModel, msg: Any, now: float) -> None:
    m.heartbeat_at = now
    m.custom_mode = int(msg.custom_mode)
    m.armed = bool(msg.base_mode & mav.ModeFlag.SAFETY_ARMED)
    m.system_status = int(msg.system_status)


def _global_position(m: AutopilotModel, msg: Any, now: float) -> None:
    m.time_boot_s = msg.time_boot_ms / 1000.0
    m.lat_deg = msg.lat / 1e7
    m.lon_deg = msg.lon / 1e7
    m.alt_msl_m = msg.alt / 1000.0
    m.alt_rel_m = msg.relative_alt / 1000.0
    if msg.hdg != 65535:
        m.heading_deg = msg.hdg / 100.0
    m.vn_m_s, m.ve_m_s, m.vd_m_s = msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0
    m.position_at = now


def _local_position(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.north_m, m.east_m, m.down_m = float(msg.x), float(msg.y), float(msg.z)


def _attitude(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.time_boot_s = msg.time_boot_ms / 1000.0
    m.roll_deg, m.pitch_deg = math.degrees(msg.roll), math.degrees(msg.pitch)
    m.yaw_deg = math.degrees(msg.yaw) % 360.0
    m.roll_rate_deg_s = math.degrees(msg.rollspeed)
    m.pitch_rate_deg_s = math.degrees(msg.pitchspeed)
    m.yaw_rate_deg_s = math.degrees(msg.yawspeed)


def _vfr_hud(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.ground_speed_m_s, m.air_speed_m_s = float(msg.groundspeed), float(msg.airspeed)
    m.climb_m_s = float(msg.climb)


def _sys_status(m: AutopilotModel, msg: Any, _now: float) -> None:
    if msg.voltage_battery not in (0, 65535):
        m.voltage_v = msg.voltage_battery / 1000.0
    if msg.current_battery != -1:
        m.current_a = msg.current_battery / 100.0
    m.remaining_pct = float(msg.battery_remaining)
    if msg.onboard_control_sensors_present & mav.SysSensor.PREARM_CHECK:
        m.prearm_ok = bool(msg.onboard_control_sensors_health & mav.SysSensor.PREARM_CHECK)


def _battery(m: AutopilotModel, msg: Any, _now: float) -> None:
    if msg.current_consumed != -1:
        m.consumed_mah = float(msg.current_consumed)
    if msg.battery_remaining != -1:
        m.remaining_pct = float(msg.battery_remaining)


def _gps(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.fix_type, m.satellites = int(msg.fix_type), int(msg.satellites_visible)
    m.hdop = msg.eph / 100.0 if msg.eph != 65535 else 99.99
    m.gps_lat_deg, m.gps_lon_deg, m.gps_alt_m = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0


def _home(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.home_valid = True
    m.home_lat_deg, m.home_lon_deg = msg.latitude / 1e7, msg.longitude / 1e7
    m.home_alt_m = msg.altitude / 1000.0


def _extended(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.landed_state = int(msg.landed_state)


def _statustext(m: AutopilotModel, msg: Any, now: float) -> None:
    m.texts.append(StatusText(now, int(msg.severity), mav.text_of(msg.text)))


def _mission_current(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.mission_current = int(msg.seq)


def _mission_reached(m: AutopilotModel, msg: Any, _now: float) -> None:
    m.mission_reached = int(msg.seq)


_HANDLERS = {
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position,
    "LOCAL_POSITION_NED": _local_position,
    "ATTITUDE": _attitude,
    "VFR_HUD": _vfr_hud,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery,
    "GPS_RAW_INT": _gps,
    "HOME_POSITION": _home,
    "EXTENDED_SYS_STATE": _extended,
    "STATUSTEXT": _statustext,
    "MISSION_CURRENT": _mission_current,
    "MISSION_ITEM_REACHED": _mission_reached,
}
