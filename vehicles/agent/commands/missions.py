"""Built-in mission commands: upload a waypoint mission (MAVLink mission protocol), fly it.

Upload: MISSION_COUNT -> the autopilot asks for each item (MISSION_REQUEST_INT, or the
deprecated MISSION_REQUEST) -> MISSION_ITEM_INT -> MISSION_ACK. Item 0 is the home
position on ArduPilot (it overwrites it), so the waypoints start at item 1, after an
optional NAV_TAKEOFF, and an optional NAV_RETURN_TO_LAUNCH closes the mission.
"""

from __future__ import annotations

from typing import Any

from fabric import arguments as a
from vehicles import mavlink as mav
from vehicles.agent.commands.flight import ensure_armed, ensure_mode, position_result, require
from vehicles.agent.flow import Cmd, CommandFailed, Context, Flow, Recv, Send, Until
from vehicles.agent.registry import command

_REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")


def mission_items(ctx: Context, args: a.MissionArgs) -> list[Any]:
    m = ctx.model
    rel = mav.MavFrame.GLOBAL_RELATIVE_ALT_INT
    items = [(mav.MavCmd.NAV_WAYPOINT, mav.MavFrame.GLOBAL_INT, m.home_lat_deg,
              m.home_lon_deg, 0.0, 0.0)]  # fmt: skip
    if args.takeoff_alt_m is not None:
        items.append((mav.MavCmd.NAV_TAKEOFF, rel, 0.0, 0.0, args.takeoff_alt_m, 0.0))
    for wp in args.waypoints:
        items.append((mav.MavCmd.NAV_WAYPOINT, rel, wp.lat_deg, wp.lon_deg, wp.alt_m, wp.hold_s))
    if args.rtl:
        items.append((mav.MavCmd.NAV_RETURN_TO_LAUNCH, rel, 0.0, 0.0, 0.0, 0.0))
    return [
        mav.message(
            "MISSION_ITEM_INT",
            target_system=ctx.target_system,
            target_component=mav.MAV_COMP_ID_AUTOPILOT1,
            seq=seq,
            frame=frame,
            command=cmd,
            current=0,
            autocontinue=1,
            param1=hold,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=alt,
            mission_type=mav.MissionType.MISSION,
        )
        for seq, (cmd, frame, lat, lon, alt, hold) in enumerate(items)
    ]


@command("mission", a.MissionArgs, kind="motion")
def mission(ctx: Context, args: a.MissionArgs) -> Flow:
    """Upload a waypoint mission; done when the autopilot accepted every item."""
    if not ctx.model.home_valid:
        raise CommandFailed("home position unknown: the autopilot has no position yet")
    items = mission_items(ctx, args)
    count = mav.message("MISSION_COUNT", target_system=ctx.target_system,
                        target_component=mav.MAV_COMP_ID_AUTOPILOT1, count=len(items),
                        mission_type=mav.MissionType.MISSION)  # fmt: skip
    yield Send(count)
    sent: set[int] = set()
    while True:
        msg = yield Recv(
            lambda m: m.get_type() in _REQUESTS, 5.0, "the autopilot's mission request"
        )
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mav.MissionResult.ACCEPTED:
                raise CommandFailed(f"mission refused: MAV_MISSION_RESULT {msg.type}")
            if len(sent) < len(items):
                raise CommandFailed(f"mission ack after {len(sent)} of {len(items)} items")
            break
        if not 0 <= msg.seq < len(items):
            raise CommandFailed(f"autopilot asked for mission item {msg.seq} of {len(items)}")
        sent.add(int(msg.seq))
        yield Send(items[msg.seq])
    ctx.extra["mission"] = {"count": len(items), "takeoff_alt_m": args.takeoff_alt_m}
    return {"items": len(items), "waypoints": len(args.waypoints)}


@command("mission_start", a.MissionStartArgs, kind="motion")
def mission_start(ctx: Context, args: a.MissionStartArgs) -> Flow:
    """Fly the uploaded mission in AUTO (arming and taking off first when on the ground)."""
    info = ctx.extra.get("mission")
    if info is None:
        raise CommandFailed("no mission uploaded by this agent: send mission first")
    if ctx.model.landed:
        yield from ensure_mode(ctx, mav.CopterMode.GUIDED)
        yield from ensure_armed(ctx, ctx.config.arm_wait_s)
        alt = info["takeoff_alt_m"] or 5.0
        require((yield Cmd(mav.MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, alt))), "takeoff")
        yield Until(lambda m: m.alt_rel_m >= alt * 0.9, 30.0 + 3.0 * alt, f"altitude {alt:g} m")
    last = info["count"] - 1
    if args.first_item:
        # ArduCopter denies MISSION_START with a first/last item (params must be 0):
        # choose the first item with MISSION_SET_CURRENT, then start
        yield Send(mav.message("MISSION_SET_CURRENT", target_system=ctx.target_system,
                               target_component=mav.MAV_COMP_ID_AUTOPILOT1,
                               seq=args.first_item))  # fmt: skip
        yield Until(lambda m: m.mission_current == args.first_item, 3.0,
                    f"mission item {args.first_item} to be current")  # fmt: skip
    require((yield Cmd(mav.MavCmd.MISSION_START, (0, 0))), "mission_start")
    yield Until(lambda m: m.custom_mode == mav.CopterMode.AUTO, 3.0, "mode AUTO")
    if args.wait:

        def complete(m: Any) -> bool:
            return m.mission_reached >= last or (m.landed and not m.armed)

        yield Until(complete, args.timeout_s or ctx.config.rtl_timeout_s, "mission complete")
    return position_result(ctx.model)
