"""The crop-row mission's inputs, outputs and settings (``agents.mission.croprow`` runs them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

State = Literal[
    "idle", "takeoff", "search", "follow", "overshoot", "shift", "turn", "hold", "rtl", "done"
]
STEP_STATES = ("takeoff", "overshoot", "shift", "turn", "rtl")


@dataclass(frozen=True)
class MissionConfig:
    takeoff_alt_m: float = 2.0
    speed_m_s: float = 2.0
    search_speed_m_s: float = 0.6
    row_spacing_m: float = 0.75
    rows: int | None = None  # stop after this many rows (None: until a search fails)
    first_shift: Literal["right", "left"] = "right"
    row_heading_deg: float | None = None  # the rows' heading, when known: turn to it first
    lateral_gain: float = 1.5  # (m/s) per m of offset
    heading_gain: float = 1.5  # (deg/s) per deg of heading error
    max_lateral_m_s: float = 0.8
    max_yaw_rate_deg_s: float = 45.0
    lost_row_m: float = 3.0  # row out of sight for this far: its end (longer than a gap
    # or a stretch where the edge row is too faint to detect, ~2 m in the default field)
    lost_early_m: float = 8.0  # ... while the row is well short of those before it
    row_length_share: float = 0.7  # "well short": under this share of their median length
    overshoot_m: float = 0.0  # the row is lost only once the camera's near edge passed its end
    confirm_frames: int = 2
    confirm_support: float = 0.6  # a row is found once it reaches this far down the image
    follow_support: float = 0.3  # less of the row in view steers nothing (its end is near)
    search_distance_m: float = 5.0
    shift_tolerance_m: float = 0.08  # the next row must be under the camera's centre
    shift_past_s: float = 0.5  # shift to beside the row this far (s of cruise) past its
    # last sighting: the last frames that show a row arrive later the faster it is flown
    altitude_gain: float = 1.0  # (m/s) per m of altitude error, holding takeoff_alt_m
    max_failed_searches: int = 1
    camera_timeout_s: float = 1.0
    hold_timeout_s: float = 8.0
    max_rejected: int = 5
    setpoint_ttl_s: float = 0.5


@dataclass(frozen=True)
class Guidance:
    """What the vision step saw: the followed row in the body frame (None: no row)."""

    lateral_offset_m: float  # > 0: the row is to the right
    heading_error_deg: float  # > 0: the row turns right
    confidence: float = 1.0
    support: float = 1.0  # share of the image height over which the row really shows


@dataclass(frozen=True)
class Send:
    name: str
    args: dict[str, Any]
    tag: str  # the mission's own label for the ack that comes back
    ttl_s: float | None = None


@dataclass(frozen=True)
class StateChange:
    state: State
    detail: str


Effect = Send | StateChange


@dataclass
class Counters:
    frames: int = 0
    rows_found: int = 0
    rows_followed: int = 0
    failed_searches: int = 0
    setpoints: int = 0
    rejected: int = 0
    holds: int = 0
