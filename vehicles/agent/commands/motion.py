"""Built-in motion commands: set_position, move_by, set_velocity, set_yaw, set_speed.

Position and velocity targets (SET_POSITION_TARGET_*) are never acknowledged by
ArduCopter, so these are confirmed by the telemetry: the position reached, the velocity
reached, the heading reached. Body-frame offsets are turned into LOCAL_NED targets here,
from the heading at the time the command starts, so that the target — and the check
that it was reached — do not depend on how a firmware version treats BODY_OFFSET_NED.
"""

from __future__ import annotations

import math

from fabric import arguments as a
from vehicles import mavlink as mav
from vehicles.agent.commands.flight import ensure_mode, fly_to_local, position_result, require
from vehicles.agent.flow import Cmd, CommandFailed, Context, Flow, Send, Until
from vehicles.agent.model import AutopilotModel
from vehicles.agent.registry import command
from vehicles.geo import body_to_ned


@command("set_position", a.SetPositionArgs, kind="setpoint")
def set_position(ctx: Context, args: a.SetPositionArgs) -> Flow:
    """Fly to a LOCAL_NED position (or an offset in the body frame); done when there."""
    m = ctx.model
    north, east, down = args.north_m, args.east_m, args.down_m
    if args.frame == "body_offset":
        dn, de = body_to_ned(north, east, math.radians(m.heading_deg))
        north, east, down = m.north_m + dn, m.east_m + de, m.down_m + down
    # without a yaw, ArduCopter would turn the nose (and the camera) towards the target
    yaw = m.heading_deg if args.yaw_deg is None else args.yaw_deg
    return (yield from fly_to_local(ctx, north, east, down, yaw, args.timeout_s, args.tolerance_m))


@command("move_by", a.MoveByArgs, kind="setpoint")
def move_by(ctx: Context, args: a.MoveByArgs) -> Flow:
    """Move by a body-frame offset (forward, right, down), turning by ``yaw_deg``."""
    m = ctx.model
    dn, de = body_to_ned(args.forward_m, args.right_m, math.radians(m.heading_deg))
    yaw = (m.heading_deg + args.yaw_deg) % 360.0  # 0: keep the heading, not face the target
    target = (m.north_m + dn, m.east_m + de, m.down_m + args.down_m)
    return (yield from fly_to_local(ctx, *target, yaw, args.timeout_s, args.tolerance_m))


@command("set_velocity", a.SetVelocityArgs, kind="setpoint")
def set_velocity(ctx: Context, args: a.SetVelocityArgs) -> Flow:
    """Fly at a velocity (local NED or body frame); done when the velocity is reached.

    ArduCopter stops after 3 s without a new velocity target (GUID_TIMEOUT): stream it.
    """
    m = ctx.model
    if m.landed or not m.armed:
        raise CommandFailed("not flying: take off first")
    yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
    vn, ve = args.north_m_s, args.east_m_s
    if args.frame == "body":
        vn, ve = body_to_ned(vn, ve, math.radians(m.heading_deg))
    mask = mav.MASK_VELOCITY_ONLY
    if args.yaw_rate_deg_s or args.hold_heading:
        # with yaw ignored ArduCopter turns the nose to the direction of travel
        # (WP_YAW_BEHAVIOR): a yaw rate, even 0, keeps the camera where the agent aims it
        mask &= ~int(mav.TypeMask.YAW_RATE_IGNORE)
    yield Send(mav.message(
        "SET_POSITION_TARGET_LOCAL_NED", coordinate_frame=mav.MavFrame.LOCAL_NED,
        type_mask=mask, vx=vn, vy=ve, vz=args.down_m_s,
        yaw_rate=math.radians(args.yaw_rate_deg_s),
    ))  # fmt: skip
    tol = ctx.config.tolerances.velocity_m_s

    def reached(m: AutopilotModel) -> bool:
        return bool(math.dist((m.vn_m_s, m.ve_m_s, m.vd_m_s), (vn, ve, args.down_m_s)) <= tol)

    yield Until(reached, 5.0, f"velocity N {vn:.2f} E {ve:.2f} D {args.down_m_s:.2f} m/s")
    return {
        **position_result(ctx.model),
        "north_m_s": round(ctx.model.vn_m_s, 3),
        "east_m_s": round(ctx.model.ve_m_s, 3),
        "down_m_s": round(ctx.model.vd_m_s, 3),
    }


def _yaw_error(a_deg: float, b_deg: float) -> float:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


@command("set_yaw", a.SetYawArgs, kind="motion")
def set_yaw(ctx: Context, args: a.SetYawArgs) -> Flow:
    """Turn to a heading (or by an angle, ``relative``); done when the heading is reached."""
    m = ctx.model
    if m.landed or not m.armed:
        raise CommandFailed("not flying: take off first")
    target = (m.heading_deg + args.heading_deg if args.relative else args.heading_deg) % 360.0
    direction = 0.0
    if args.relative:
        direction = 1.0 if args.heading_deg >= 0 else -1.0
    angle = abs(args.heading_deg) if args.relative else target
    result = yield Cmd(
        mav.MavCmd.CONDITION_YAW, (angle, args.rate_deg_s, direction, 1.0 if args.relative else 0.0)
    )
    require(result, "set_yaw")
    tol = ctx.config.tolerances.yaw_deg
    limit = 10.0 + 360.0 / args.rate_deg_s
    yield Until(lambda m: _yaw_error(m.heading_deg, target) <= tol, limit,
                f"heading {target:.1f} deg")  # fmt: skip
    return position_result(ctx.model)


@command("set_speed", a.SetSpeedArgs)
def set_speed(ctx: Context, args: a.SetSpeedArgs) -> Flow:
    """Set the horizontal speed of position targets (DO_CHANGE_SPEED); done on its ack."""
    speed = args.ground_m_s if args.ground_m_s is not None else args.air_m_s
    if speed is None:
        raise CommandFailed("set_speed needs ground_m_s (or the thesis' airSpeed)")
    kind = mav.SpeedType.GROUNDSPEED if args.ground_m_s is not None else mav.SpeedType.AIRSPEED
    require((yield Cmd(mav.MavCmd.DO_CHANGE_SPEED, (kind, speed, -1.0))), "set_speed")
    return {"speed_m_s": speed}
