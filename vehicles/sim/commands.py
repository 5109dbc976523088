"""MAVLink commands (COMMAND_LONG/COMMAND_INT, SET_MODE) with ArduCopter's MAV_RESULTs.

Every COMMAND_LONG or COMMAND_INT addressed to the vehicle gets exactly one
COMMAND_ACK on the link it came from, addressed back to its sender; messages a command
asks for (REQUEST_MESSAGE ...) follow the ACK. Results follow ArduCopter 4.x: arming
refused → FAILED plus a "PreArm: ..." STATUSTEXT; NAV_TAKEOFF not armed / not landed /
wrong mode → FAILED, a COMMAND_INT in the wrong frame → DENIED; DO_CHANGE_SPEED with
speed <= 0 → DENIED; DO_REPOSITION only as COMMAND_INT; unknown commands → UNSUPPORTED.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vehicles.mavlink import (
    FORCE_ARM_MAGIC,
    FORCE_DISARM_MAGIC,
    CopterMode,
    MavCmd,
    MavFrame,
    MavResult,
    Message,
    ModeFlag,
    Severity,
    SpeedType,
    message,
)
from vehicles.sim import guided, telemetry
from vehicles.sim.arming import arming_failure
from vehicles.sim.mission import MissionItem
from vehicles.sim.modes import GPS_MODES, SIMULATED_MODES
from vehicles.sim.tasks import TRAVEL_YAW, GoTo, Speeds, Takeoff, Yaw

if TYPE_CHECKING:
    from vehicles.sim.craft import Craft

LOG = logging.getLogger(__name__)
MOTOR_CHANNELS = range(1, 5)
GIMBAL_PITCH_RANGE_DEG = (-90.0, 20.0)
Result = tuple[MavResult, list[Message]]
_OK: Result = (MavResult.ACCEPTED, [])
RELATIVE_FRAMES = (
    MavFrame.GLOBAL_RELATIVE_ALT,
    MavFrame.GLOBAL_RELATIVE_ALT_INT,
)


@dataclass(frozen=True)
class Args:
    """A COMMAND_LONG or COMMAND_INT, normalised (lat/lon in degrees for INT)."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: float
    y: float
    z: float
    frame: int | None  # None for COMMAND_LONG
    link: int = 0

    @classmethod
    def from_message(cls, msg: Message, link: int) -> Args:
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        if msg.get_type() == "COMMAND_INT":
            x, y = msg.x / 1e7, msg.y / 1e7
            return cls(msg.command, *p, x, y, msg.z, msg.frame, link)
        return cls(msg.command, *p, msg.param5, msg.param6, msg.param7, None, link)


def handle_command(v: Craft, link: int, msg: Message, now: float) -> None:
    """Execute one command and answer it with one COMMAND_ACK (then any follow-ups)."""
    args = Args.from_message(msg, link)
    handler = HANDLERS.get(args.command)
    result, follow = (MavResult.UNSUPPORTED, []) if handler is None else handler(v, args, now)
    LOG.debug("vehicle %d: command %d -> %s", v.sysid, args.command, result.name)
    v.send(link, ack(args.command, result, msg))
    for extra in follow:
        v.send(link, extra)


def ack(command: int, result: MavResult, msg: Message) -> Message:
    return message(
        "COMMAND_ACK",
        command=command,
        result=result,
        target_system=msg.get_srcSystem(),
        target_component=msg.get_srcComponent(),
    )


def handle_set_mode(v: Craft, link: int, msg: Message, now: float) -> None:
    """SET_MODE: ArduPilot answers it with a COMMAND_ACK whose command is 11."""
    result = _set_mode_common(v, msg.base_mode, msg.custom_mode)
    v.send(link, ack(11, result, msg))


def _set_mode_common(v: Craft, base_mode: float, custom_mode: float) -> MavResult:
    if not math.isfinite(base_mode) or not int(base_mode) & ModeFlag.CUSTOM_MODE_ENABLED:
        return MavResult.UNSUPPORTED
    return MavResult.ACCEPTED if set_mode(v, custom_mode) else MavResult.FAILED


def set_mode(v: Craft, number: float) -> bool:
    """ArduCopter's ``set_mode``: checks (only when armed), then switch."""
    try:
        mode = CopterMode(int(number))
    except (ValueError, OverflowError):
        v.text(Severity.WARNING, f"No such mode {number}")
        return False
    if mode == v.ctl.mode:
        return True
    reason = _mode_refusal(v, mode)
    if reason is not None:
        v.text(Severity.WARNING, f"Mode change to {mode.name} failed: {reason}")
        return False
    v.enter_mode(mode)
    return True


def _mode_refusal(v: Craft, mode: CopterMode) -> str | None:
    if mode not in SIMULATED_MODES:
        return "not simulated"
    if not v.armed:
        return None  # disarmed: any mode; the arming checks decide later
    if mode in GPS_MODES and not v.position_ok:
        return "requires position"
    if mode == CopterMode.AUTO:
        if v.mission.count <= 1:
            return "init failed"
        first = v.mission.items[1].command
        if v.ctl.land_complete and first != MavCmd.NAV_TAKEOFF:
            v.text(Severity.CRITICAL, "Auto: Missing Takeoff Cmd")
            return "init failed"
    return None


def _arm_disarm(v: Craft, a: Args, now: float) -> Result:
    if a.p1 == 1.0:
        if v.armed:
            return _OK
        force = a.p2 == FORCE_ARM_MAGIC
        failure = arming_failure(
            v.ctl.mode, v.ahrs_ready, v.position_ok, v.failsafe, force, v.cfg.arming_skip
        )
        if failure is not None:
            v.text(Severity.CRITICAL, failure)
            return MavResult.FAILED, []
        v.arm(now)
        return _OK
    if a.p1 == 0.0:
        if not v.armed:
            return _OK
        if not v.ctl.land_complete and a.p2 != FORCE_DISARM_MAGIC:
            return MavResult.FAILED, []
        v.disarm("commanded")
        return _OK
    return MavResult.UNSUPPORTED, []


def _takeoff(v: Craft, a: Args, now: float) -> Result:
    if a.frame is not None and a.frame not in RELATIVE_FRAMES:
        return MavResult.DENIED, []
    n, e, d = v.airframe.est_ned
    alt_now = v.frame.alt_m - d - v.home[2]
    ok_mode = v.ctl.mode in (CopterMode.GUIDED, CopterMode.LOITER)
    if not (v.armed and v.ctl.land_complete and ok_mode and math.isfinite(a.z) and a.z > alt_now):
        return MavResult.FAILED, []
    target_down = v.frame.alt_m - (v.home[2] + a.z)
    v.ctl.set_task(Takeoff(point=(n, e, target_down), radius_m=0.05))
    v.auto_armed = True
    return _OK


def _mode_command(mode: CopterMode) -> Callable[[Craft, Args, float], Result]:
    def handler(v: Craft, a: Args, now: float) -> Result:
        return (MavResult.ACCEPTED if set_mode(v, mode) else MavResult.FAILED), []

    return handler


def _do_set_mode(v: Craft, a: Args, now: float) -> Result:
    return _set_mode_common(v, a.p1, a.p2), []


def _mission_start(v: Craft, a: Args, now: float) -> Result:
    if a.p1 != 0.0 or a.p2 != 0.0:
        return MavResult.DENIED, []
    if not set_mode(v, CopterMode.AUTO):
        return MavResult.FAILED, []
    v.auto_armed = v.armed
    if not v.runner.running:
        v.start_mission()
    return _OK


def change_speed(v: Craft, kind: float, speed: float) -> MavResult:
    if not (math.isfinite(speed) and speed > 0.0):
        return MavResult.DENIED
    try:
        speed_type = SpeedType(int(kind))
    except (ValueError, OverflowError):
        return MavResult.DENIED
    if v.ctl.mode not in (CopterMode.GUIDED, CopterMode.AUTO):
        return MavResult.FAILED
    s = v.ctl.speeds
    if speed_type == SpeedType.CLIMB_SPEED:
        v.ctl.speeds = Speeds(s.xy_m_s, speed, s.down_m_s)
    elif speed_type == SpeedType.DESCENT_SPEED:
        v.ctl.speeds = Speeds(s.xy_m_s, s.up_m_s, speed)
    else:
        v.ctl.speeds = Speeds(speed, s.up_m_s, s.down_m_s)
    return MavResult.ACCEPTED


def _change_speed(v: Craft, a: Args, now: float) -> Result:
    return change_speed(v, a.p1, a.p2), []


def condition_yaw(v: Craft, angle: float, rate: float, direction: float, rel: float) -> MavResult:
    if not (0.0 <= angle <= 360.0 and rel in (0.0, 1.0) and math.isfinite(rate)):
        return MavResult.FAILED
    slew = math.radians(rate) if rate > 0.0 else None
    if rel == 1.0:
        sign = -1.0 if direction < 0 else 1.0
        target = v.airframe.yaw_rad + sign * math.radians(angle)
    else:
        target = math.radians(angle)
    v.ctl.set_yaw(Yaw("fixed", target, slew))
    return MavResult.ACCEPTED


def _condition_yaw(v: Craft, a: Args, now: float) -> Result:
    return condition_yaw(v, a.p1, a.p2, a.p3, a.p4), []


def set_servo(v: Craft, channel: float, pwm: float) -> MavResult:
    if not (math.isfinite(channel) and math.isfinite(pwm)) or not 1 <= channel <= 16:
        return MavResult.FAILED
    if int(channel) in MOTOR_CHANNELS or not 0 <= pwm <= 65535:
        return MavResult.FAILED  # a motor output, not a free servo
    v.servos[int(channel) - 1] = int(pwm)
    return MavResult.ACCEPTED


def _set_servo(v: Craft, a: Args, now: float) -> Result:
    return set_servo(v, a.p1, a.p2), []


def sprayer(v: Craft, on: float) -> MavResult:
    if not v.cfg.sprayer_enabled:
        return MavResult.FAILED
    v.sprayer_on = on == 1.0
    return MavResult.ACCEPTED


def _sprayer(v: Craft, a: Args, now: float) -> Result:
    return sprayer(v, a.p1), []


def point_gimbal(v: Craft, pitch: float, yaw: float) -> MavResult:
    """Aim the camera; NaN leaves an axis as it is (MAVLink gimbal manager v2)."""
    low, high = GIMBAL_PITCH_RANGE_DEG
    if math.isfinite(pitch):
        v.gimbal_pitch_deg = min(max(pitch, low), high)
    if math.isfinite(yaw):
        v.gimbal_yaw_deg = (yaw + 180.0) % 360.0 - 180.0
    return MavResult.ACCEPTED


def _gimbal_pitchyaw(v: Craft, a: Args, now: float) -> Result:
    return point_gimbal(v, a.p1, a.p2), []


def _mount_control(v: Craft, a: Args, now: float) -> Result:
    return point_gimbal(v, a.p1, a.p3), []


def _message_id(value: float) -> int:
    """A MAVLink message id from a float param, or -1 when it cannot be one."""
    return int(value) if math.isfinite(value) and 0 <= value < (1 << 24) else -1


def _set_message_interval(v: Craft, a: Args, now: float) -> Result:
    msgid, interval_us = _message_id(a.p1), a.p2
    if msgid not in telemetry.BUILDERS and msgid not in telemetry.SILENT:
        v.text(Severity.INFO, f"No ap_message for mavlink id ({msgid})")
        return MavResult.FAILED, []
    if not math.isfinite(interval_us):
        return MavResult.FAILED, []
    interval = None if interval_us in (0, -1) or interval_us < -1 else interval_us / 1e6
    if interval_us == 0 and msgid == 0:
        interval = 1.0
    v.links[a.link].streams.set_interval(msgid, interval, now)
    return _OK


def _get_message_interval(v: Craft, a: Args, now: float) -> Result:
    msgid = _message_id(a.p1)
    known = msgid in telemetry.BUILDERS or msgid in telemetry.SILENT
    if not known:
        return MavResult.FAILED, []
    interval = v.links[a.link].streams.interval_of(msgid)
    us = -1 if interval is None else round(interval * 1e6)
    return _OK[0], [message("MESSAGE_INTERVAL", message_id=msgid, interval_us=us)]


def _request_message(v: Craft, a: Args, now: float) -> Result:
    msgid = _message_id(a.p1)
    if msgid not in telemetry.BUILDERS:
        return MavResult.FAILED, []
    msg = telemetry.build(v, msgid)
    return _OK[0], [] if msg is None else [msg]


def _home(v: Craft, a: Args, now: float) -> Result:
    msg = telemetry.home_position(v)
    return (MavResult.FAILED, []) if msg is None else (MavResult.ACCEPTED, [msg])


def _capabilities(v: Craft, a: Args, now: float) -> Result:
    return _OK[0], [telemetry.autopilot_version(v)]


def _reposition(v: Craft, a: Args, now: float) -> Result:
    if a.frame is None:
        return MavResult.UNSUPPORTED, []  # ArduPilot takes DO_REPOSITION as COMMAND_INT only
    return reposition(v, a, now), []


def _pause_continue(v: Craft, a: Args, now: float) -> Result:
    if a.p1 == 0.0 and v.ctl.mode in (CopterMode.GUIDED, CopterMode.AUTO):
        guided.hold(v)
        return _OK
    if a.p1 == 1.0 and v.ctl.mode == CopterMode.AUTO and not v.ctl.land_complete:
        v.start_mission()
        return _OK
    return MavResult.FAILED if a.p1 in (0.0, 1.0) else MavResult.DENIED, []


def battery_failsafe(v: Craft, level: str) -> None:
    """BATT_FS_LOW_ACT / BATT_FS_CRT_ACT: RTL or LAND when flying, disarm on the ground."""
    b = v.battery
    v.text(
        Severity.CRITICAL,
        f"Battery 1 is {level} {b.voltage_v:.2f}V used {b.consumed_mah:.0f} mAh",
    )
    action = v.cfg.battery_low_action if level == "low" else v.cfg.battery_critical_action
    if action == "none":
        return
    v.failsafe = True
    if v.armed and v.ctl.land_complete:
        v.disarm("battery failsafe")
        return
    mode = CopterMode.RTL if action == "rtl" else CopterMode.LAND
    if v.armed and v.ctl.mode not in (mode, CopterMode.LAND):
        v.enter_mode(mode)


def run_mission_do(v: Craft, item: MissionItem) -> None:
    """A DO_/CONDITION_ item reached by AUTO: run it as the command would run."""
    a = Args(item.command, item.param1, item.param2, item.param3, item.param4, 0, 0, item.z, 2)
    handler = HANDLERS.get(item.command)
    if handler is not None and item.command in MISSION_DO:
        handler(v, a, v.sim_time)


HANDLERS: dict[int, Callable[[Craft, Args, float], Result]] = {
    MavCmd.COMPONENT_ARM_DISARM: _arm_disarm,
    MavCmd.NAV_TAKEOFF: _takeoff,
    MavCmd.NAV_LAND: _mode_command(CopterMode.LAND),
    MavCmd.NAV_RETURN_TO_LAUNCH: _mode_command(CopterMode.RTL),
    MavCmd.NAV_LOITER_UNLIM: _mode_command(CopterMode.LOITER),
    MavCmd.DO_SET_MODE: _do_set_mode,
    MavCmd.MISSION_START: _mission_start,
    MavCmd.DO_CHANGE_SPEED: _change_speed,
    MavCmd.CONDITION_YAW: _condition_yaw,
    MavCmd.DO_SET_SERVO: _set_servo,
    MavCmd.DO_SPRAYER: _sprayer,
    MavCmd.DO_GIMBAL_MANAGER_PITCHYAW: _gimbal_pitchyaw,
    MavCmd.DO_MOUNT_CONTROL: _mount_control,
    MavCmd.SET_MESSAGE_INTERVAL: _set_message_interval,
    MavCmd.GET_MESSAGE_INTERVAL: _get_message_interval,
    MavCmd.REQUEST_MESSAGE: _request_message,
    MavCmd.GET_HOME_POSITION: _home,
    MavCmd.REQUEST_AUTOPILOT_CAPABILITIES: _capabilities,
    MavCmd.DO_REPOSITION: _reposition,
    MavCmd.DO_PAUSE_CONTINUE: _pause_continue,
}
MISSION_DO = frozenset(
    {
        MavCmd.DO_CHANGE_SPEED,
        MavCmd.CONDITION_YAW,
        MavCmd.DO_SET_SERVO,
        MavCmd.DO_SPRAYER,
        MavCmd.DO_GIMBAL_MANAGER_PITCHYAW,
        MavCmd.DO_MOUNT_CONTROL,
    }
)


def reposition(v: Craft, a: Args, now: float) -> MavResult:
    """DO_REPOSITION (COMMAND_INT): go to a location in GUIDED (bit 1 of param2 switches)."""
    change_mode = int(a.p2) & 1 if math.isfinite(a.p2) else 0
    if v.ctl.mode != CopterMode.GUIDED and not change_mode:
        return MavResult.DENIED
    frame = a.frame if a.frame is not None else MavFrame.GLOBAL_RELATIVE_ALT
    point = guided.global_point(v, a.x, a.y, a.z, frame)
    if point is None:
        return MavResult.DENIED
    if v.ctl.mode != CopterMode.GUIDED and not set_mode(v, CopterMode.GUIDED):
        return MavResult.FAILED
    if v.ctl.land_complete:
        return MavResult.FAILED
    v.ctl.set_task(GoTo(point=point, radius_m=0.0, yaw=TRAVEL_YAW))
    return MavResult.ACCEPTED
