"""Plane geometry of the crop-row mission, in local NED metres and degrees (pure).

A *line* is ``(north_m, east_m, heading_deg)``: a point and the direction of travel along
it. "Right" is to the right of that direction (heading 0 = north, right = east).
"""

from __future__ import annotations

import math

Point = tuple[float, float]
Line = tuple[float, float, float]


def wrap180(deg: float) -> float:
    """An angle in [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


def offset_to(line: Line, position: Point) -> float:
    """Signed distance (m) from ``position`` to ``line``: > 0 when the line lies to the
    right of someone at ``position`` travelling along it."""
    n0, e0, heading = line
    h = math.radians(heading)
    return (n0 - position[0]) * -math.sin(h) + (e0 - position[1]) * math.cos(h)


def beside(line: Line, position: Point, right_m: float) -> Point:
    """The point ``right_m`` to the right of ``line``, abeam of ``position``."""
    n0, e0, heading = line
    h = math.radians(heading)
    along = (math.cos(h), math.sin(h))
    s = (position[0] - n0) * along[0] + (position[1] - e0) * along[1]
    return n0 + s * along[0] - right_m * math.sin(h), e0 + s * along[1] + right_m * math.cos(h)


def ahead(position: Point, heading_deg: float, right_m: float) -> Point:
    """The point ``right_m`` to the right of someone at ``position`` facing ``heading_deg``."""
    h = math.radians(heading_deg)
    return position[0] - right_m * math.sin(h), position[1] + right_m * math.cos(h)


def to_body(north: float, east: float, heading_deg: float) -> tuple[float, float]:
    """A NED horizontal vector in the body frame of a vehicle facing ``heading_deg``:
    (forward, right)."""
    psi = math.radians(heading_deg)
    return (
        north * math.cos(psi) + east * math.sin(psi),
        -north * math.sin(psi) + east * math.cos(psi),
    )


def along(line: Line, speed: float, right: float) -> tuple[float, float]:
    """The NED velocity ``speed`` along ``line`` plus ``right`` across it."""
    h = math.radians(line[2])
    return (
        speed * math.cos(h) - right * math.sin(h),
        speed * math.sin(h) + right * math.cos(h),
    )
