"""GUIDED targets: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and DO_REPOSITION.

Follows ArduCopter's ``handle_message_set_position_target_*``: ignored outside GUIDED
(and while landed: a takeoff comes first); any set bit of a field group in the type
mask ignores the group; position+velocity, velocity only, or position only select the
guided sub-mode; an invalid combination, an unknown frame or a non-finite value stops
the copter (it holds its stopping point). Body frames rotate by the current heading and
add the current position for positions (BODY_NED too, as ArduCopter does). Yaw: given
yaw → fixed heading (relative to the nose in body frames); else given yaw rate → rate;
else the default, facing the direction of travel (WP_YAW_BEHAVIOR = 2). These
messages are never acknowledged.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from vehicles.geo import body_to_ned
from vehicles.mavlink import (
    ACCEL_IGNORE,
    POSITION_IGNORE,
    VELOCITY_IGNORE,
    CopterMode,
    MavFrame,
    Message,
    TypeMask,
)
from vehicles.sim.physics import Vec3
from vehicles.sim.tasks import TRAVEL_YAW, GoTo, Hold, PosVel, Task, Velocity, Yaw

if TYPE_CHECKING:
    from vehicles.sim.craft import Craft

LOG = logging.getLogger(__name__)
LOCAL_FRAMES = frozenset(
    {MavFrame.LOCAL_NED, MavFrame.LOCAL_OFFSET_NED, MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED}
)
BODY_FRAMES = frozenset({MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED})
AMSL_FRAMES = frozenset({MavFrame.GLOBAL, MavFrame.GLOBAL_INT})
RELATIVE_FRAMES = frozenset(
    {
        MavFrame.GLOBAL_RELATIVE_ALT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT,
        MavFrame.GLOBAL_TERRAIN_ALT,  # flat terrain: above terrain = above home
        MavFrame.GLOBAL_TERRAIN_ALT_INT,
    }
)
MAX_VELOCITY_M_S = 1000.0


def hold(v: Craft) -> None:
    """ArduCopter's ``mode_guided.init(true)``: stop and hold the stopping point."""
    if not v.ctl.land_complete:
        v.ctl.set_task(Hold(point=v.ctl.stopping_point(v.airframe)))


def _finite(*values: float) -> bool:
    return all(math.isfinite(x) for x in values)


def handle_target(v: Craft, msg: Message, now: float) -> None:
    """Apply a SET_POSITION_TARGET_* message (no reply, as in ArduCopter)."""
    if v.ctl.mode != CopterMode.GUIDED or v.ctl.land_complete or not v.armed:
        return
    mask = int(msg.type_mask)
    if mask & TypeMask.FORCE_SET and not mask & ACCEL_IGNORE:
        hold(v)
        return
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        point = _local_point(v, msg, mask)
        body = msg.coordinate_frame in BODY_FRAMES
        valid = msg.coordinate_frame in LOCAL_FRAMES
    else:
        point = _global_point(v, msg, mask)
        body = False
        valid = point is not None or bool(mask & POSITION_IGNORE)
    vel = _velocity(v, msg, mask, body)
    task = _task(v, point, vel, now) if valid else None
    if task is None:
        LOG.debug("vehicle %d: invalid guided target -> hold", v.sysid)
        hold(v)
        return
    task.yaw = _yaw(v, msg, mask, body)
    v.ctl.set_task(task)


def _local_point(v: Craft, msg: Message, mask: int) -> Vec3 | None:
    if mask & POSITION_IGNORE or not _finite(msg.x, msg.y, msg.z):
        return None
    n, e, d = msg.x, msg.y, msg.z
    if msg.coordinate_frame in BODY_FRAMES:
        n, e = body_to_ned(n, e, v.airframe.yaw_rad)
    if msg.coordinate_frame != MavFrame.LOCAL_NED:
        here = v.airframe.est_ned
        n, e, d = n + here[0], e + here[1], d + here[2]
    return n, e, d


def global_point(v: Craft, lat: float, lon: float, alt: float, frame: int) -> Vec3 | None:
    """NED point of a global location, or None for a bad location or frame."""
    if not _finite(lat, lon, alt) or abs(lat) > 90.0 or abs(lon) > 180.0:
        return None
    if frame in AMSL_FRAMES:
        alt_amsl = alt
    elif frame in RELATIVE_FRAMES:
        alt_amsl = v.home[2] + alt
    else:
        return None
    return v.frame.to_ned(lat, lon, alt_amsl)


def _global_point(v: Craft, msg: Message, mask: int) -> Vec3 | None:
    if mask & POSITION_IGNORE:
        return None
    return global_point(v, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, msg.coordinate_frame)


def _velocity(v: Craft, msg: Message, mask: int, body: bool) -> Vec3 | None:
    if mask & VELOCITY_IGNORE:
        return None
    vel = (msg.vx, msg.vy, msg.vz)
    if not _finite(*vel) or max(abs(c) for c in vel) > MAX_VELOCITY_M_S:
        return (math.nan, 0.0, 0.0)
    if body:
        n, e = body_to_ned(vel[0], vel[1], v.airframe.yaw_rad)
        return n, e, vel[2]
    return vel


def _task(v: Craft, point: Vec3 | None, vel: Vec3 | None, now: float) -> Task | None:
    timeout = v.cfg.guided_timeout_s
    if vel is not None and not _finite(*vel):
        return None
    if point is not None and vel is not None:
        return PosVel(point=point, vel=vel, set_at=now, timeout_s=timeout)
    if vel is not None:
        return Velocity(vel=vel, set_at=now, timeout_s=timeout)
    if point is not None:
        return GoTo(point=point, radius_m=0.0)
    return None  # acceleration-only targets are not simulated


def _yaw(v: Craft, msg: Message, mask: int, body: bool) -> Yaw:
    if not mask & TypeMask.YAW_IGNORE and _finite(msg.yaw):
        heading = msg.yaw + (v.airframe.yaw_rad if body else 0.0)
        return Yaw("fixed", heading)
    if not mask & TypeMask.YAW_RATE_IGNORE and _finite(msg.yaw_rate):
        return Yaw("rate", msg.yaw_rate)
    return TRAVEL_YAW
