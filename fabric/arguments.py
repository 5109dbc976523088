"""Argument schemas of the built-in commands: strict msgspec Structs with bounds.

These are wire types (an agent builds them, the vehicle agent validates against them),
so they live in ``fabric`` and know nothing of MAVLink. Bounds here are what any copter
could accept; the vehicle agent's own safety limits (ceiling, radius, speed cap) are
tighter and configured per vehicle. Units are in the names; NED frames throughout
(north, east, down: ``down_m = -10`` is 10 m above home).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from msgspec import Meta, Struct

Alt = Annotated[float, Meta(ge=0.5, le=1000.0)]
Deg = Annotated[float, Meta(ge=-360.0, le=360.0)]
Lat = Annotated[float, Meta(ge=-90.0, le=90.0)]
Lon = Annotated[float, Meta(ge=-180.0, le=180.0)]
Metres = Annotated[float, Meta(ge=-10_000.0, le=10_000.0)]
Speed = Annotated[float, Meta(ge=-50.0, le=50.0)]
PositiveSpeed = Annotated[float, Meta(gt=0.0, le=50.0)]
Timeout = Annotated[float, Meta(gt=0.0, le=3600.0)]
Tolerance = Annotated[float, Meta(ge=0.03, le=50.0)]


class Args(Struct, forbid_unknown_fields=True, frozen=True):
    """Base of every command's arguments."""


class NoArgs(Args, frozen=True):
    pass


class ArmArgs(Args, frozen=True):
    wait_ready_s: Timeout | None = None  # how long to wait for prearm checks (config default)
    force: bool = False


class TakeoffArgs(Args, frozen=True):
    alt_m: Alt = 10.0


class SetModeArgs(Args, frozen=True):
    mode: Annotated[str, Meta(min_length=1, max_length=24)]


class GotoArgs(Args, frozen=True):
    lat_deg: Lat
    lon_deg: Lon
    alt_m: Alt  # relative to home
    timeout_s: Timeout | None = None


class SetPositionArgs(Args, frozen=True):
    north_m: Metres = 0.0
    east_m: Metres = 0.0
    down_m: Metres = 0.0
    frame: Literal["local", "body_offset"] = "local"
    yaw_deg: Deg | None = None
    timeout_s: Timeout | None = None
    tolerance_m: Tolerance | None = None  # "reached" within this (default: the vehicle's)


class MoveByArgs(Args, frozen=True):
    """A body-frame offset (the crop-row follower's gain vector): forward, right, down."""

    forward_m: Metres = 0.0
    right_m: Metres = 0.0
    down_m: Metres = 0.0
    yaw_deg: Deg = 0.0  # relative heading change
    timeout_s: Timeout | None = None
    tolerance_m: Tolerance | None = None  # "reached" within this (default: the vehicle's)


class SetVelocityArgs(Args, frozen=True):
    north_m_s: Speed = 0.0
    east_m_s: Speed = 0.0
    down_m_s: Speed = 0.0
    yaw_rate_deg_s: Annotated[float, Meta(ge=-180.0, le=180.0)] = 0.0
    frame: Literal["local", "body"] = "local"
    hold_heading: bool = True  # False: the autopilot may turn the nose to the travel direction


class SetYawArgs(Args, frozen=True):
    heading_deg: Deg
    relative: bool = False
    rate_deg_s: Annotated[float, Meta(gt=0.0, le=360.0)] = 30.0


class SetSpeedArgs(Args, frozen=True):
    ground_m_s: PositiveSpeed | None = None
    air_m_s: PositiveSpeed | None = None  # thesis' airSpeed; a copter treats it as ground

    def __post_init__(self) -> None:
        if self.ground_m_s is None and self.air_m_s is None:
            raise ValueError("needs ground_m_s or air_m_s (the thesis' groundSpeed/airSpeed)")


class GimbalArgs(Args, frozen=True):
    pitch_deg: Annotated[float, Meta(ge=-135.0, le=45.0)] = 0.0
    yaw_deg: Annotated[float, Meta(ge=-180.0, le=180.0)] = 0.0


class SetServoArgs(Args, frozen=True):
    channel: Annotated[int, Meta(ge=1, le=32)]
    pwm: Annotated[int, Meta(ge=500, le=2500)]


class SprayArgs(Args, frozen=True):
    on: bool = True
    rate: Annotated[float, Meta(ge=0.0, le=1.0)] | None = None  # share of full flow


class Waypoint(Struct, forbid_unknown_fields=True, frozen=True):
    lat_deg: Lat
    lon_deg: Lon
    alt_m: Alt
    hold_s: Annotated[float, Meta(ge=0.0, le=3600.0)] = 0.0


class MissionArgs(Args, frozen=True):
    waypoints: Annotated[list[Waypoint], Meta(min_length=1, max_length=700)]
    takeoff_alt_m: Alt | None = None  # prepend a takeoff item
    rtl: bool = True  # append a return-to-launch item


class MissionStartArgs(Args, frozen=True):
    first_item: Annotated[int, Meta(ge=0, le=700)] = 0
    wait: bool = False  # done when the mission completes (else when AUTO is engaged)
    timeout_s: Timeout | None = None


class LogArgs(Args, frozen=True):
    record: Annotated[dict[str, Any], Meta(max_length=64)]


class StopAgentsArgs(Args, frozen=True):
    reason: Annotated[str, Meta(max_length=200)] = ""


class StartMissionArgs(Args, frozen=True):
    # the mission agent to start, by name (croprow-1) or kind (croprow); "": any of them
    agent: Annotated[str, Meta(pattern="^([a-z0-9][a-z0-9-]{0,31})?$")] = ""


ParamName = Annotated[str, Meta(pattern=r"^[A-Z][A-Z0-9_]{0,15}$")]
"""An ArduPilot parameter name: upper case, digits and underscores, at most 16 characters."""


class GetParamArgs(Args, frozen=True):
    name: ParamName


class SetParamArgs(Args, frozen=True):
    name: ParamName
    value: Annotated[float, Meta(ge=-3.4e38, le=3.4e38)]  # a float32 (no NaN, no infinity)
