"""Built-in flight commands: arm, disarm, takeoff, land, rtl, set_mode, hold, goto.

Each is a handler generator (see ``vehicles.agent.flow``) and ends ``done`` only once the
autopilot confirmed it: a COMMAND_ACK *and* the state it promises (the mode in the
heartbeat, armed, the altitude reached, landed and disarmed). ArduCopter behaviour
handled here: prearm checks fail until the EKF has a position (~40 s after boot on SITL),
so ``arm`` retries until ``arm_wait_s``; a mode change right after boot can be reset to
STABILIZE, so modes are confirmed from heartbeats and re-sent; an armed copter that
does not take off disarms itself after ~10 s, so ``takeoff`` re-arms when needed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from fabric import arguments as a
from fabric.messages import printable
from vehicles import mavlink as mav
from vehicles.agent.flow import Cmd, CmdResult, CommandFailed, Context, Flow, Send, Sleep, Until
from vehicles.agent.model import AutopilotModel
from vehicles.agent.registry import command
from vehicles.geo import latlon_to_offset

BOOT_SETTLE_S = 3.0  # ArduCopter resets a mode set in its first seconds to STABILIZE


def position_result(m: AutopilotModel) -> dict[str, Any]:
    return {
        "lat_deg": m.lat_deg, "lon_deg": m.lon_deg, "alt_rel_m": round(m.alt_rel_m, 3),
        "north_m": round(m.north_m, 3), "east_m": round(m.east_m, 3),
        "down_m": round(m.down_m, 3), "heading_deg": round(m.heading_deg, 1),
        "mode": m.mode, "armed": m.armed, "landed": m.landed,
    }  # fmt: skip


def mode_number(name: str) -> int:
    try:
        return int(mav.CopterMode[name.upper()])
    except KeyError:
        known = ", ".join(m.name for m in mav.CopterMode)
        raise CommandFailed(f"unknown mode {name!r}; ArduCopter modes: {known}") from None


def require(result: CmdResult, what: str) -> None:
    if not result.accepted:
        raise CommandFailed(f"{what} refused: {result.reason()}")


def in_mode(ctx: Context, mode: int) -> bool:
    """The heartbeat shows ``mode`` and came after our last mode change was sent (until
    then the model's mode is stale: a preempted command may have just changed it)."""
    sent = ctx.extra.get("mode_sent_at")
    beat = ctx.model.heartbeat_at
    fresh = sent is None or (beat is not None and beat > sent)
    return fresh and ctx.model.custom_mode == mode


def _shows(mode: int, acked: float) -> Callable[[AutopilotModel], bool]:
    """A heartbeat later than the mode change's ack shows ``mode``."""

    def shown(m: AutopilotModel) -> bool:
        return m.custom_mode == mode and m.heartbeat_at is not None and m.heartbeat_at > acked

    return shown


def ensure_mode(ctx: Context, mode: int, tries: int = 3) -> Flow:
    """Set ``mode`` and confirm it from heartbeats (ArduCopter may reset it after boot)."""
    name = mav.CopterMode(mode).name
    if not in_mode(ctx, mode) and ctx.model.time_boot_s < BOOT_SETTLE_S:
        yield Until(lambda m: m.time_boot_s >= BOOT_SETTLE_S, 10.0, "the autopilot to boot")
    for attempt in range(tries):
        if in_mode(ctx, mode):
            return None
        ctx.extra["mode_sent_at"] = ctx.now
        result = yield Cmd(mav.MavCmd.DO_SET_MODE, (mav.ModeFlag.CUSTOM_MODE_ENABLED, mode))
        require(result, f"mode {name}")
        try:
            yield Until(_shows(mode, ctx.now), 2.5, f"heartbeat to show {name}")
        except CommandFailed:
            if attempt == tries - 1:
                raise CommandFailed(
                    f"mode {name} was accepted but the autopilot stayed in {ctx.model.mode}"
                ) from None
    return None


def ensure_armed(ctx: Context, wait_s: float, force: bool = False) -> Flow:
    """Arm, retrying while prearm checks fail, up to ``wait_s``; the autopilot's reason."""
    if ctx.model.armed:
        return None
    guided = mav.CopterMode.GUIDED
    deadline = ctx.now + wait_s
    param2 = mav.FORCE_ARM_MAGIC if force else 0.0
    while True:
        # GUIDED first on the ground, as the thesis framework did; checked on every try:
        # a mode set while the autopilot was still booting can be reset to STABILIZE
        if ctx.model.landed and not in_mode(ctx, guided):
            yield from ensure_mode(ctx, guided)
        result = yield Cmd(mav.MavCmd.COMPONENT_ARM_DISARM, (1.0, param2))
        if result.accepted:
            yield Until(lambda m: m.armed, 3.0, "the heartbeat to show armed")
            if ctx.model.landed and not in_mode(ctx, guided):
                yield from ensure_mode(ctx, guided)  # reset just before arming
            return None
        if result.result not in _RETRYABLE or ctx.now + 1.0 > deadline:
            waited = f" (waited {wait_s:g} s)" if wait_s else ""
            raise CommandFailed(f"arming refused: {result.reason()}{waited}")
        yield Sleep(1.0)


_RETRYABLE = {mav.MavResult.FAILED, mav.MavResult.TEMPORARILY_REJECTED, mav.MavResult.DENIED, -1}


@command("arm", a.ArmArgs, kind="motion")
def arm(ctx: Context, args: a.ArmArgs) -> Flow:
    """Arm the motors (GUIDED first when on the ground in another mode, as the thesis did)."""
    wait = ctx.config.arm_wait_s if args.wait_ready_s is None else args.wait_ready_s
    yield from ensure_armed(ctx, wait, args.force)
    return position_result(ctx.model)


@command("disarm", a.NoArgs, kind="motion")
def disarm(ctx: Context, _args: a.NoArgs) -> Flow:
    """Disarm the motors (refused by the autopilot while flying)."""
    if ctx.model.armed:
        require((yield Cmd(mav.MavCmd.COMPONENT_ARM_DISARM, (0.0, 0.0))), "disarm")
        yield Until(lambda m: not m.armed, 3.0, "the heartbeat to show disarmed")
    return position_result(ctx.model)


@command("takeoff", a.TakeoffArgs, kind="motion")
def takeoff(ctx: Context, args: a.TakeoffArgs) -> Flow:
    """Take off in GUIDED to ``alt_m`` above home; done when the altitude is reached."""
    if not ctx.model.landed:
        raise CommandFailed("already flying: use goto or set_position to change altitude")
    yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
    yield from ensure_armed(ctx, ctx.config.arm_wait_s)
    result = yield Cmd(mav.MavCmd.NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, args.alt_m))
    if not result.accepted and not ctx.model.armed:  # disarmed itself meanwhile: once more
        yield from ensure_armed(ctx, ctx.config.arm_wait_s)
        result = yield Cmd(mav.MavCmd.NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, args.alt_m))
    require(result, "takeoff")
    tol = ctx.config.tolerances.altitude_m
    yield Until(
        lambda m: m.alt_rel_m >= args.alt_m - tol, 30.0 + 3.0 * args.alt_m,
        f"altitude {args.alt_m:g} m", abort=_abort_unless_flying,
    )  # fmt: skip
    return position_result(ctx.model)


def _abort_unless_flying(m: AutopilotModel) -> str:
    if not m.armed:
        return "the autopilot disarmed"
    if m.custom_mode not in (mav.CopterMode.GUIDED, mav.CopterMode.AUTO):
        return f"mode changed to {m.mode}"
    return ""


def _abort_unless_in(*modes: int) -> Callable[[AutopilotModel], str]:
    """Abort a landing once the pilot (or a failsafe) switched to another mode: it is no
    longer ours to wait for, and waiting would hold motion control for minutes."""

    def abort(m: AutopilotModel) -> str:
        if m.armed and m.custom_mode not in modes:
            return f"mode changed to {m.mode}"
        return ""

    return abort


def _landed_disarmed(m: AutopilotModel) -> bool:
    return m.landed and not m.armed


@command("land", a.NoArgs, kind="motion")
def land(ctx: Context, _args: a.NoArgs) -> Flow:
    """Land where it is; done when on the ground and disarmed."""
    if _landed_disarmed(ctx.model):
        return position_result(ctx.model)
    yield from ensure_mode(ctx, mav.CopterMode.LAND)
    yield Until(_landed_disarmed, 60.0 + 3.0 * max(ctx.model.alt_rel_m, 0.0), "landed",
                abort=_abort_unless_in(mav.CopterMode.LAND))  # fmt: skip
    return position_result(ctx.model)


@command("rtl", a.NoArgs, kind="motion")
def rtl(ctx: Context, _args: a.NoArgs) -> Flow:
    """Return to launch and land; done when landed and disarmed at home."""
    if _landed_disarmed(ctx.model):
        return position_result(ctx.model)
    yield from ensure_mode(ctx, mav.CopterMode.RTL)
    yield Until(_landed_disarmed, ctx.config.rtl_timeout_s, "landed at home",
                abort=_abort_unless_in(mav.CopterMode.RTL, mav.CopterMode.LAND))  # fmt: skip
    result = position_result(ctx.model)
    if ctx.model.home_valid:
        n, e = latlon_to_offset(ctx.model.home_lat_deg, ctx.model.home_lon_deg,
                                ctx.model.lat_deg, ctx.model.lon_deg)  # fmt: skip
        result["home_error_m"] = round(math.hypot(n, e), 3)
    return result


def known_mode(args: a.SetModeArgs) -> str:
    """Refused on admission, before it takes motion control from anyone."""
    if args.mode.upper() in mav.CopterMode.__members__:
        return ""
    known = ", ".join(m.name for m in mav.CopterMode)
    return f"unknown mode {printable(args.mode)!r}; ArduCopter modes: {known} - at `$.args.mode`"


@command("set_mode", a.SetModeArgs, kind="motion", check=known_mode)
def set_mode(ctx: Context, args: a.SetModeArgs) -> Flow:
    """Change the flight mode; done when the heartbeat shows it."""
    yield from ensure_mode(ctx, mode_number(args.mode))
    return {"mode": ctx.model.mode}


def local_target(north: float, east: float, down: float, yaw_deg: float | None = None) -> Any:
    mask = mav.MASK_POSITION_ONLY
    if yaw_deg is not None:
        mask &= ~int(mav.TypeMask.YAW_IGNORE)
    return mav.message(
        "SET_POSITION_TARGET_LOCAL_NED", coordinate_frame=mav.MavFrame.LOCAL_NED,
        type_mask=mask, x=north, y=east, z=down,
        yaw=math.radians(yaw_deg) if yaw_deg is not None else 0.0,
    )  # fmt: skip


def fly_to_local(
    ctx: Context, north: float, east: float, down: float, yaw_deg: float | None,
    timeout_s: float | None,
    tolerance_m: float | None = None,
) -> Flow:  # fmt: skip
    """Send a LOCAL_NED position target and wait until it is reached (never acked)."""
    if ctx.model.landed or not ctx.model.armed:
        raise CommandFailed("not flying: take off first")
    yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
    m = ctx.model
    dist = math.dist((m.north_m, m.east_m, m.down_m), (north, east, down))
    yield Send(local_target(north, east, down, yaw_deg))
    tol = tolerance_m or ctx.config.tolerances.position_m

    def reached(m: AutopilotModel) -> bool:
        return bool(math.dist((m.north_m, m.east_m, m.down_m), (north, east, down)) <= tol)

    limit = timeout_s or 20.0 + 2.0 * dist
    yield Until(reached, limit, f"position N {north:.2f} E {east:.2f} D {down:.2f}",
                abort=_abort_unless_flying)  # fmt: skip
    return position_result(ctx.model)


@command("hold", a.NoArgs, kind="motion")
def hold(ctx: Context, _args: a.NoArgs) -> Flow:
    """Stop and hold the current position (GUIDED); done when stopped."""
    m = ctx.model
    if m.landed:
        return position_result(m)
    yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
    tol = ctx.config.tolerances.velocity_m_s

    def stopped(m: AutopilotModel) -> bool:
        return bool(math.hypot(m.vn_m_s, m.ve_m_s, m.vd_m_s) <= tol)

    if not stopped(m):
        # a position target where it is now would be behind it: it would overshoot and
        # fly back. Brake with a zero velocity target first, then hold where it stopped.
        yield Send(mav.message(
            "SET_POSITION_TARGET_LOCAL_NED", coordinate_frame=mav.MavFrame.LOCAL_NED,
            type_mask=mav.MASK_VELOCITY_ONLY, vx=0.0, vy=0.0, vz=0.0,
        ))  # fmt: skip
        yield Until(stopped, 15.0, "stopped")
    yield Send(local_target(m.north_m, m.east_m, m.down_m))
    yield Until(stopped, 15.0, "stopped")
    return position_result(ctx.model)


@command("goto", a.GotoArgs, kind="setpoint")
def goto(ctx: Context, args: a.GotoArgs) -> Flow:
    """Fly to a latitude, longitude and altitude above home; done when there."""
    m = ctx.model
    if m.landed or not m.armed:
        raise CommandFailed("not flying: take off first")
    yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
    yield Send(mav.message(
        "SET_POSITION_TARGET_GLOBAL_INT", coordinate_frame=mav.MavFrame.GLOBAL_RELATIVE_ALT_INT,
        type_mask=mav.MASK_POSITION_ONLY, lat_int=round(args.lat_deg * 1e7),
        lon_int=round(args.lon_deg * 1e7), alt=args.alt_m,
    ))  # fmt: skip
    tol = ctx.config.tolerances

    def off(m: AutopilotModel) -> float:
        n, e = latlon_to_offset(args.lat_deg, args.lon_deg, m.lat_deg, m.lon_deg)
        return math.hypot(n, e)

    def reached(m: AutopilotModel) -> bool:
        return bool(off(m) <= tol.position_m and abs(m.alt_rel_m - args.alt_m) <= tol.altitude_m)

    limit = args.timeout_s or 30.0 + 2.0 * (off(m) + abs(m.alt_rel_m - args.alt_m))
    yield Until(reached, limit, f"{args.lat_deg:.7f}, {args.lon_deg:.7f} at {args.alt_m:g} m",
                abort=_abort_unless_flying)  # fmt: skip
    return position_result(ctx.model)
