"""Built-in payload commands: gimbal, set_servo, spray; done on the autopilot's ack."""

from __future__ import annotations

import math

from fabric import arguments as a
from vehicles import mavlink as mav
from vehicles.agent.commands.flight import require
from vehicles.agent.flow import Cmd, Context, Flow
from vehicles.agent.registry import command

MOUNT_MODE_MAVLINK_TARGETING = 2


@command("gimbal", a.GimbalArgs)
def gimbal(ctx: Context, args: a.GimbalArgs) -> Flow:
    """Point the gimbal (gimbal manager v2; DO_MOUNT_CONTROL on older firmware)."""
    flags = float(mav.GimbalFlag.YAW_IN_VEHICLE_FRAME)
    result = yield Cmd(
        mav.MavCmd.DO_GIMBAL_MANAGER_PITCHYAW,
        (args.pitch_deg, args.yaw_deg, math.nan, math.nan, flags, 0, 0),
    )
    if result.result == mav.MavResult.UNSUPPORTED:
        result = yield Cmd(mav.MavCmd.DO_MOUNT_CONTROL,
                           (args.pitch_deg, 0.0, args.yaw_deg, 0, 0, 0,
                            MOUNT_MODE_MAVLINK_TARGETING))  # fmt: skip
    require(result, "gimbal")
    return {"pitch_deg": args.pitch_deg, "yaw_deg": args.yaw_deg}


@command("set_servo", a.SetServoArgs)
def set_servo(ctx: Context, args: a.SetServoArgs) -> Flow:
    """Set a servo output to a PWM value (DO_SET_SERVO)."""
    require((yield Cmd(mav.MavCmd.DO_SET_SERVO, (args.channel, args.pwm))), "set_servo")
    return {"channel": args.channel, "pwm": args.pwm}


@command("spray", a.SprayArgs)
def spray(ctx: Context, args: a.SprayArgs) -> Flow:
    """Sprayer on/off (DO_SPRAYER); ``rate`` drives the pump servo channel configured."""
    require((yield Cmd(mav.MavCmd.DO_SPRAYER, (1.0 if args.on else 0.0,))), "spray")
    result: dict[str, object] = {"on": args.on}
    channel = ctx.config.spray_rate_channel
    if args.rate is not None and channel:
        lo, hi = ctx.config.spray_pwm
        pwm = round(lo + (hi - lo) * (args.rate if args.on else 0.0))
        require((yield Cmd(mav.MavCmd.DO_SET_SERVO, (channel, pwm))), "spray rate")
        result.update(rate=args.rate, channel=channel, pwm=pwm)
    return result
