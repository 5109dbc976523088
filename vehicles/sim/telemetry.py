"""Outgoing MAVLink messages built from the simulated vehicle's state, as ArduCopter fills them."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from vehicles.mavlink import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_TYPE_QUADROTOR,
    CopterMode,
    GimbalFlag,
    GpsFix,
    LandedState,
    MavFrame,
    MavState,
    Message,
    MissionState,
    ModeFlag,
    MsgId,
    SysSensor,
    message,
)
from vehicles.sim.modes import GPS_MODES
from vehicles.sim.tasks import Velocity

if TYPE_CHECKING:
    from vehicles.sim.craft import Craft

SENSORS = (
    SysSensor.GYRO
    | SysSensor.ACCEL
    | SysSensor.MAG
    | SysSensor.ABSOLUTE_PRESSURE
    | SysSensor.GPS
    | SysSensor.ANGULAR_RATE_CONTROL
    | SysSensor.ATTITUDE_STABILIZATION
    | SysSensor.YAW_POSITION
    | SysSensor.Z_ALTITUDE_CONTROL
    | SysSensor.XY_POSITION_CONTROL
    | SysSensor.MOTOR_OUTPUTS
    | SysSensor.AHRS
    | SysSensor.BATTERY
    | SysSensor.PREARM_CHECK
)
EKF_GOOD = 0x033F
EKF_NO_POSITION = 0x00A7
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 255
CAPABILITIES = 0xFBCF  # MISSION_FLOAT/INT, COMMAND_INT, SET_POSITION_TARGET_*, ... (no FTP)
UINT16_MAX = 0xFFFF


def heartbeat(v: Craft) -> Message:
    base = ModeFlag.CUSTOM_MODE_ENABLED | ModeFlag.STABILIZE_ENABLED
    base |= ModeFlag.MANUAL_INPUT_ENABLED
    if v.ctl.mode in GPS_MODES:
        base |= ModeFlag.GUIDED_ENABLED
    if v.armed:
        base |= ModeFlag.SAFETY_ARMED
    if v.failsafe:
        state = MavState.CRITICAL
    else:
        state = MavState.STANDBY if v.ctl.land_complete else MavState.ACTIVE
    return message(
        "HEARTBEAT",
        type=MAV_TYPE_QUADROTOR,
        autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=int(base),
        custom_mode=int(v.ctl.mode),
        system_status=int(state),
        mavlink_version=3,
    )


def sys_status(v: Craft) -> Message:
    health = SENSORS
    if not v.gps_fix:
        health &= ~SysSensor.GPS
    if not v.position_ok:
        health &= ~(SysSensor.AHRS | SysSensor.PREARM_CHECK)
    if v.battery.level != "ok":
        health &= ~SysSensor.BATTERY
    return message(
        "SYS_STATUS",
        onboard_control_sensors_present=int(SENSORS),
        onboard_control_sensors_enabled=int(SENSORS),
        onboard_control_sensors_health=int(health),
        load=100,
        voltage_battery=round(v.battery.voltage_v * 1000),
        current_battery=round(v.battery.current_a * 100),
        battery_remaining=round(v.battery.remaining_pct),
    )


def _global(v: Craft) -> tuple[int, int, float]:
    """Estimated lat/lon (1e7) and AMSL altitude; zeros before the EKF has a position."""
    if not v.position_ok:
        return 0, 0, 0.0
    lat, lon, alt = v.frame.to_global(*v.airframe.est_ned)
    return round(lat * 1e7), round(lon * 1e7), alt


def _heading_cdeg(v: Craft) -> int:
    return round(math.degrees(v.airframe.yaw_rad) % 360.0 * 100) % 36000


def gps_raw_int(v: Craft) -> Message:
    if not v.gps_fix:
        return message("GPS_RAW_INT", time_usec=v.time_boot_ms * 1000, fix_type=GpsFix.NO_FIX)
    lat, lon, alt = v.frame.to_global(*v.airframe.est_ned)
    vn, ve, _ = v.airframe.vel_ned
    speed = math.hypot(vn, ve)
    cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) % 36000 if speed > 0.2 else 0
    return message(
        "GPS_RAW_INT",
        time_usec=v.time_boot_ms * 1000,
        fix_type=GpsFix.FIX_3D,
        lat=round(lat * 1e7),
        lon=round(lon * 1e7),
        alt=round(alt * 1000),
        eph=121,
        epv=200,
        vel=round(speed * 100),
        cog=cog,
        satellites_visible=10,
        alt_ellipsoid=round(alt * 1000),
        h_acc=300,
        v_acc=500,
        vel_acc=100,
    )


def global_position_int(v: Craft) -> Message:
    lat, lon, alt = _global(v)
    vn, ve, vd = v.airframe.vel_ned
    rel = v.frame.alt_m - v.airframe.est_ned[2] - v.home[2]
    return message(
        "GLOBAL_POSITION_INT",
        time_boot_ms=v.time_boot_ms,
        lat=lat,
        lon=lon,
        alt=round(alt * 1000),
        relative_alt=round(rel * 1000),
        vx=round(vn * 100),
        vy=round(ve * 100),
        vz=round(vd * 100),
        hdg=_heading_cdeg(v),
    )


def local_position_ned(v: Craft) -> Message | None:
    if not v.position_ok:
        return None
    n, e, d = v.airframe.est_ned
    vn, ve, vd = v.airframe.vel_ned
    return message(
        "LOCAL_POSITION_NED",
        time_boot_ms=v.time_boot_ms,
        x=n,
        y=e,
        z=d,
        vx=vn,
        vy=ve,
        vz=vd,
    )


def attitude(v: Craft) -> Message:
    af = v.airframe
    return message(
        "ATTITUDE",
        time_boot_ms=v.time_boot_ms,
        roll=af.roll_rad,
        pitch=af.pitch_rad,
        yaw=af.yaw_rad,
        yawspeed=af.yaw_rate_rad_s,
    )


def vfr_hud(v: Craft) -> Message:
    vn, ve, vd = v.airframe.vel_ned
    wn, we = v.airframe.wind_ne
    _, _, alt = _global(v)
    return message(
        "VFR_HUD",
        airspeed=math.hypot(vn - wn, ve - we),
        groundspeed=math.hypot(vn, ve),
        heading=_heading_cdeg(v) // 100,
        throttle=round(v.airframe.throttle * 100) if v.armed else 0,
        alt=alt,
        climb=-vd,
    )


def battery_status(v: Craft) -> Message:
    b = v.battery
    charge = {"ok": 1, "low": 2, "critical": 3}[b.level]
    return message(
        "BATTERY_STATUS",
        temperature=32767,
        voltages=[round(b.voltage_v * 1000)] + [UINT16_MAX] * 9,
        current_battery=round(b.current_a * 100),
        current_consumed=round(b.consumed_mah),
        energy_consumed=round(b.energy_wh * 36),
        battery_remaining=round(b.remaining_pct),
        charge_state=charge,
    )


def home_position(v: Craft) -> Message | None:
    if not v.home_set:
        return None
    lat, lon, alt = v.home
    n, e, d = v.frame.to_ned(lat, lon, alt)
    return message(
        "HOME_POSITION",
        latitude=round(lat * 1e7),
        longitude=round(lon * 1e7),
        altitude=round(alt * 1000),
        x=n,
        y=e,
        z=d,
        q=[1.0, 0.0, 0.0, 0.0],
        time_usec=v.time_boot_ms * 1000,
    )


def landed_state(v: Craft) -> LandedState:
    if v.ctl.land_complete and not v.ctl.taking_off:
        return LandedState.ON_GROUND
    if v.ctl.landing:
        return LandedState.LANDING
    if v.ctl.taking_off:
        return LandedState.TAKEOFF
    return LandedState.IN_AIR


def extended_sys_state(v: Craft) -> Message:
    return message("EXTENDED_SYS_STATE", vtol_state=0, landed_state=landed_state(v))


def mission_current(v: Craft) -> Message:
    count = v.mission.count
    if count <= 1:
        state = MissionState.NO_MISSION
    elif v.runner.running:
        state = MissionState.ACTIVE
    else:
        state = MissionState.NOT_STARTED
    return message(
        "MISSION_CURRENT",
        seq=v.mission.current_seq,
        total=count - 1,
        mission_state=state,
        mission_mode=int(v.ctl.mode == CopterMode.AUTO),
    )


def servo_output_raw(v: Craft) -> Message:
    fields = {f"servo{i + 1}_raw": pwm for i, pwm in enumerate(v.servos)}
    return message("SERVO_OUTPUT_RAW", time_usec=(v.time_boot_ms * 1000) & 0xFFFFFFFF, **fields)


def system_time(v: Craft) -> Message:
    unix_us = round((v.cfg.epoch_s + v.boot_s) * 1e6) if v.gps_fix else 0
    return message("SYSTEM_TIME", time_unix_usec=unix_us, time_boot_ms=v.time_boot_ms)


def ekf_status_report(v: Craft) -> Message:
    flags = EKF_GOOD if v.position_ok else EKF_NO_POSITION
    return message(
        "EKF_STATUS_REPORT",
        flags=flags,
        velocity_variance=0.02,
        pos_horiz_variance=0.02,
        pos_vert_variance=0.02,
        compass_variance=0.02,
    )


def position_target_global_int(v: Craft) -> Message | None:
    task = v.ctl.task
    point = task.target() if task is not None and v.ctl.mode in GPS_MODES else None
    if point is None:
        return None
    lat, lon, alt = v.frame.to_global(*point)
    return message(
        "POSITION_TARGET_GLOBAL_INT",
        time_boot_ms=v.time_boot_ms,
        coordinate_frame=MavFrame.GLOBAL,
        type_mask=0xFFF8,
        lat_int=round(lat * 1e7),
        lon_int=round(lon * 1e7),
        alt=alt,
    )


def position_target_local_ned(v: Craft) -> Message | None:
    task = v.ctl.task
    if task is None or v.ctl.mode != CopterMode.GUIDED:
        return None
    point, vel, mask = task.target(), (0.0, 0.0, 0.0), 0x0DF8
    if isinstance(task, Velocity):
        point, vel, mask = (0.0, 0.0, 0.0), task.vel, 0x0DC7
    elif point is None:
        return None
    return message(
        "POSITION_TARGET_LOCAL_NED",
        time_boot_ms=v.time_boot_ms,
        coordinate_frame=MavFrame.LOCAL_NED,
        type_mask=mask,
        x=point[0],
        y=point[1],
        z=point[2],
        vx=vel[0],
        vy=vel[1],
        vz=vel[2],
    )


def gimbal_attitude(v: Craft) -> Message:
    pitch, yaw = math.radians(v.gimbal_pitch_deg), math.radians(v.gimbal_yaw_deg)
    cp, sp, cy, sy = math.cos(pitch / 2), math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2)
    nan = float("nan")
    return message(
        "GIMBAL_DEVICE_ATTITUDE_STATUS",
        time_boot_ms=v.time_boot_ms,
        flags=int(GimbalFlag.YAW_IN_VEHICLE_FRAME),
        q=[cp * cy, -sp * sy, sp * cy, cp * sy],
        angular_velocity_x=nan,
        angular_velocity_y=nan,
        angular_velocity_z=nan,
        delta_yaw=nan,
        delta_yaw_velocity=nan,
        gimbal_device_id=1,
    )


def autopilot_version(v: Craft) -> Message:
    return message(
        "AUTOPILOT_VERSION",
        capabilities=CAPABILITIES,
        flight_sw_version=FLIGHT_SW_VERSION,
        flight_custom_version=list(b"uavsim\x00\x00"),
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        uid=v.sysid,
    )


BUILDERS: dict[int, Callable[[Craft], Message | None]] = {
    MsgId.HEARTBEAT: heartbeat,
    MsgId.SYS_STATUS: sys_status,
    MsgId.SYSTEM_TIME: system_time,
    MsgId.GPS_RAW_INT: gps_raw_int,
    MsgId.ATTITUDE: attitude,
    MsgId.LOCAL_POSITION_NED: local_position_ned,
    MsgId.GLOBAL_POSITION_INT: global_position_int,
    MsgId.SERVO_OUTPUT_RAW: servo_output_raw,
    MsgId.MISSION_CURRENT: mission_current,
    MsgId.VFR_HUD: vfr_hud,
    MsgId.POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    MsgId.POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    MsgId.BATTERY_STATUS: battery_status,
    MsgId.EKF_STATUS_REPORT: ekf_status_report,
    MsgId.HOME_POSITION: home_position,
    MsgId.EXTENDED_SYS_STATE: extended_sys_state,
    MsgId.GIMBAL_DEVICE_ATTITUDE_STATUS: gimbal_attitude,
    148: autopilot_version,
}
# Messages ArduCopter schedules that this simulator accepts an interval for but never
# sends (so an agent tuned for SITL gets ACCEPTED, not FAILED, as it would there).
SILENT = frozenset(
    {27, 29, 31, 35, 46, 49, 62, 65, 83, 100, 116, 124, 125, 127, 128, 129, 132, 133,
     136, 137, 143, 152, 162, 163, 164, 168, 173, 178, 191, 192, 194, 226, 241, 246,
     11030, 11039}
)  # fmt: skip


def build(v: Craft, msgid: int) -> Message | None:
    """The message ``msgid`` now, or None when ArduCopter would not send it now."""
    builder = BUILDERS.get(msgid)
    return None if builder is None else builder(v)
