"""The vehicle agent's own safety limits, checked before a command is queued.

On top of the autopilot's (fence, failsafes): an altitude ceiling above home, a radius
from home, a speed cap, and no position target below home. A refusal names the limit.
"""

from __future__ import annotations

import math

from fabric import arguments as a
from vehicles.agent.config import Safety
from vehicles.agent.model import AutopilotModel
from vehicles.geo import body_to_ned, latlon_to_offset


def _point(limits: Safety, north: float, east: float, alt: float, what: str) -> str:
    if alt > limits.ceiling_m:
        return f"{what}: altitude {alt:.1f} m is above the ceiling of {limits.ceiling_m:g} m"
    if alt < limits.min_alt_m - 1e-6:
        return (f"{what}: altitude {alt:.1f} m is below the floor of {limits.min_alt_m:g} m "
                "(NED: down_m is positive below home)")  # fmt: skip
    radius = math.hypot(north, east)
    if radius > limits.radius_m:
        return (f"{what}: {radius:.0f} m from home is beyond the radius of "
                f"{limits.radius_m:g} m")  # fmt: skip
    return ""


def _speed(speed: float, limits: Safety) -> str:
    if speed > limits.speed_cap_m_s:
        return f"{speed:.1f} m/s exceeds the speed cap of {limits.speed_cap_m_s:g} m/s"
    return ""


def _home_offset(m: AutopilotModel) -> tuple[float, float]:
    """North/east of the vehicle from home (LOCAL_NED's origin may differ from home; no
    global position yet, its latitude 0 is nowhere: LOCAL_NED it is)."""
    if not m.home_valid or m.position_at is None:
        return m.north_m, m.east_m
    return latlon_to_offset(m.home_lat_deg, m.home_lon_deg, m.lat_deg, m.lon_deg)


def check(args: a.Args, m: AutopilotModel, limits: Safety) -> str:
    """ "" when ``args`` is within the limits, else the sentence saying which and why."""
    if isinstance(args, a.TakeoffArgs):
        return _point(limits, 0.0, 0.0, args.alt_m, "takeoff")
    if isinstance(args, a.GotoArgs):
        if not m.home_valid:
            return "goto: home position unknown"
        n, e = latlon_to_offset(m.home_lat_deg, m.home_lon_deg, args.lat_deg, args.lon_deg)
        return _point(limits, n, e, args.alt_m, "goto")
    hn, he = _home_offset(m)
    if isinstance(args, a.SetPositionArgs):
        if args.frame == "local":
            n, e, d = args.north_m, args.east_m, args.down_m
            return _point(limits, n + hn - m.north_m, e + he - m.east_m, -d, "set_position")
        dn, de = body_to_ned(args.north_m, args.east_m, math.radians(m.heading_deg))
        alt = m.alt_rel_m - args.down_m
        return _point(limits, hn + dn, he + de, alt, "set_position")
    if isinstance(args, a.MoveByArgs):
        dn, de = body_to_ned(args.forward_m, args.right_m, math.radians(m.heading_deg))
        return _point(limits, hn + dn, he + de, m.alt_rel_m - args.down_m, "move_by")
    if isinstance(args, a.SetVelocityArgs):
        return _speed(math.hypot(args.north_m_s, args.east_m_s, args.down_m_s), limits)
    if isinstance(args, a.SetSpeedArgs):
        return _speed(args.ground_m_s or args.air_m_s or 0.0, limits)
    if isinstance(args, a.MissionArgs):
        for i, wp in enumerate(args.waypoints):
            if not m.home_valid:
                return "mission: home position unknown"
            n, e = latlon_to_offset(m.home_lat_deg, m.home_lon_deg, wp.lat_deg, wp.lon_deg)
            if reason := _point(limits, n, e, wp.alt_m, f"mission waypoint {i}"):
                return reason
    return ""
