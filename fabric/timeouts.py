"""How long to wait for a command's terminal ack: from its arguments and the vehicle's state.

Theory of operation. A client's timeout is a watchdog for a vehicle that does not answer,
not the judge of a slow flight: the vehicle agent bounds every command itself and says
``failed`` with the reason when its own limit passes. So the default timeout of each
command is at least the vehicle agent's own limit for it (as ``vehicles/agent/commands``
computes it from the arguments and the state) plus a margin, and, for the commands that fly
somewhere (``rtl``, ``land``, a mission), at least twice the time ArduCopter takes to do it
at its parameters' speeds. The parameters are ArduCopter's defaults (``uav sim`` has the
same) unless a caller knows better and passes its own (``params``, ArduCopter 4.7 names).
Commands with nothing to wait for get ``DEFAULT_S``; a command whose arguments name a
``timeout_s`` gets it plus the margin.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from fabric.messages import VehicleState

DEFAULT_S = 30.0
MARGIN_S = 15.0  # the vehicle's limit, then its ack on the way back, on a loaded machine
ARM_WAIT_S = 60.0  # the vehicle agent's default arm_wait_s (prearm checks)
RTL_LIMIT_S = 600.0  # the vehicle agent's default rtl_timeout_s (mission_start wait)
DISARM_S = 5.0  # touchdown detection and the disarm after it
EARTH_RADIUS_M = 6_371_000.0

ARDUCOPTER: dict[str, float] = {
    "RTL_ALT_M": 15.0,
    "RTL_CLIMB_MIN_M": 0.0,
    "RTL_SPEED_MS": 0.0,  # 0: WP_SPD
    "RTL_LOIT_TIME": 5000.0,  # ms
    "RTL_ALT_FINAL_M": 0.0,
    "WP_SPD": 10.0,
    "WP_SPD_UP": 2.5,
    "WP_SPD_DN": 1.5,
    "LAND_SPD_MS": 0.5,
    "LAND_SPD_HIGH_MS": 0.0,  # 0: WP_SPD_DN
    "LAND_ALT_LOW_M": 10.0,
}


@dataclass(frozen=True)
class Where:
    """What the vehicle's state says about the flight ahead (all zero when unknown)."""

    alt_rel_m: float = 0.0
    home_m: float = 0.0  # horizontal distance to home
    landed: bool = True
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    known: bool = False


def ground_distance_m(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """Horizontal distance between two points, equirectangular (exact enough over a field)."""
    north = math.radians(lat1 - lat0) * EARTH_RADIUS_M
    east = math.radians(lon1 - lon0) * EARTH_RADIUS_M * math.cos(math.radians((lat0 + lat1) / 2))
    return math.hypot(north, east)


def where(state: VehicleState | None) -> Where:
    if state is None:
        return Where()
    pos, home = state.position, state.home
    to_home = ground_distance_m(pos.lat_deg, pos.lon_deg, home.lat_deg, home.lon_deg)
    return Where(
        alt_rel_m=max(pos.alt_rel_m, 0.0), home_m=to_home if home.valid else 0.0,
        landed=state.status.landed, lat_deg=pos.lat_deg, lon_deg=pos.lon_deg,
        north_m=pos.north_m, east_m=pos.east_m, down_m=pos.down_m, known=True,
    )  # fmt: skip


def _p(params: Mapping[str, float] | None, name: str) -> float:
    value = (params or {}).get(name)
    return float(value) if value is not None else ARDUCOPTER[name]


def descent_s(alt_m: float, params: Mapping[str, float] | None = None) -> float:
    """ArduCopter's land: fast down to LAND_ALT_LOW_M, LAND_SPD_MS below, then disarm."""
    fast = _p(params, "LAND_SPD_HIGH_MS") or _p(params, "WP_SPD_DN")
    low = min(alt_m, _p(params, "LAND_ALT_LOW_M"))
    return (alt_m - low) / fast + low / _p(params, "LAND_SPD_MS") + DISARM_S


def rtl_s(alt_m: float, home_m: float, params: Mapping[str, float] | None = None) -> float:
    """ArduCopter's RTL from ``alt_m`` above home, ``home_m`` away: climb to RTL_ALT_M (at
    least RTL_CLIMB_MIN_M), fly home, loiter RTL_LOIT_TIME, descend and land."""
    cruise = max(_p(params, "RTL_ALT_M"), alt_m + _p(params, "RTL_CLIMB_MIN_M"))
    climb = (cruise - alt_m) / _p(params, "WP_SPD_UP")
    speed = _p(params, "RTL_SPEED_MS") or _p(params, "WP_SPD")
    loiter = _p(params, "RTL_LOIT_TIME") / 1000.0
    final = _p(params, "RTL_ALT_FINAL_M")
    if final > 0:  # it stays up there: the command is done when RTL ends, not landed
        return climb + home_m / speed + loiter + (cruise - final) / _p(params, "WP_SPD_DN")
    return climb + home_m / speed + loiter + descent_s(cruise, params)


def mission_s(
    waypoints: Sequence[Mapping[str, Any]], start: Where, params: Mapping[str, float] | None = None
) -> float:
    """A waypoint mission flown from ``start``: legs at WP_SPD, climbs and descents at
    their speeds, each waypoint's hold, then RTL from the last one."""
    total, lat, lon, alt = 0.0, start.lat_deg, start.lon_deg, start.alt_rel_m
    for wp in waypoints:
        leg = ground_distance_m(lat, lon, float(wp["lat_deg"]), float(wp["lon_deg"]))
        if not start.known and total == 0.0:
            leg = 0.0  # the first leg of a mission flown from an unknown place: not counted
        rise = float(wp["alt_m"]) - alt
        vertical = rise / _p(params, "WP_SPD_UP") if rise > 0 else -rise / _p(params, "WP_SPD_DN")
        total += leg / _p(params, "WP_SPD") + vertical + float(wp.get("hold_s", 0.0))
        lat, lon, alt = float(wp["lat_deg"]), float(wp["lon_deg"]), float(wp["alt_m"])
    home = ground_distance_m(lat, lon, start.lat_deg, start.lon_deg) if start.known else 0.0
    return total + rtl_s(alt, home, params)


def timeout_s(
    name: str,
    args: Mapping[str, Any],
    state: VehicleState | None = None,
    params: Mapping[str, float] | None = None,
    mission: Sequence[Mapping[str, Any]] | None = None,
) -> float:
    """The default timeout for command ``name`` with ``args`` (see the module's theory);
    ``mission``: the waypoints uploaded before a ``mission_start``, when known."""
    at = where(state)
    given = args.get("timeout_s")
    if isinstance(given, int | float) and given > 0:
        return float(given) + MARGIN_S
    limit = _vehicle_limit_s(name, args, at, params, mission)
    return (limit if limit is not None else DEFAULT_S) + MARGIN_S


def _vehicle_limit_s(
    name: str, args: Mapping[str, Any], at: Where, params: Mapping[str, float] | None,
    mission: Sequence[Mapping[str, Any]] | None,
) -> float | None:  # fmt: skip
    takeoff = ARM_WAIT_S + 30.0 + 3.0 * float(args.get("alt_m", 10.0))
    if name == "takeoff":
        return takeoff
    if name == "arm":
        return float(args.get("wait_ready_s") or ARM_WAIT_S) + 5.0
    if name == "land":
        return max(60.0 + 3.0 * at.alt_rel_m, 2.0 * descent_s(at.alt_rel_m, params))
    if name == "rtl":
        return 2.0 * rtl_s(at.alt_rel_m, at.home_m, params) if at.known else RTL_LIMIT_S
    if name in ("goto", "set_position", "move_by"):
        return _fly_to_s(name, args, at)
    if name == "hold":
        return 30.0
    if name == "mission":
        items = len(args.get("waypoints") or ()) + 3  # home, takeoff, RTL
        return 10.0 + 5.0 * items  # the vehicle waits 5 s for each request of an item
    if name == "mission_start":
        before = ARM_WAIT_S + 45.0 if at.landed else 5.0
        if not args.get("wait"):
            return before
        if mission:
            return before + 2.0 * mission_s(mission, at, params)
        return RTL_LIMIT_S
    return None


def _fly_to_s(name: str, args: Mapping[str, Any], at: Where) -> float:
    """The vehicle's own limit for a position target: a base plus 2 s per metre."""
    if name == "goto":
        if not at.known:
            return 300.0
        dist = ground_distance_m(at.lat_deg, at.lon_deg, float(args.get("lat_deg", 0.0)),
                                 float(args.get("lon_deg", 0.0)))  # fmt: skip
        return 30.0 + 2.0 * (dist + abs(at.alt_rel_m - float(args.get("alt_m", 0.0))))
    offset = [float(args.get(k, 0.0)) for k in ("north_m", "east_m", "down_m")]
    if name == "move_by":
        offset = [float(args.get(k, 0.0)) for k in ("forward_m", "right_m", "down_m")]
    elif args.get("frame", "local") == "local":
        if not at.known:
            return 300.0
        offset = [offset[0] - at.north_m, offset[1] - at.east_m, offset[2] - at.down_m]
    return 20.0 + 2.0 * math.hypot(*offset)
