"""What a running command is doing, in words: its acks and the vehicle's telemetry in, lines out.

Theory of operation. :class:`Progress` follows one command on one vehicle. Its acks
(``queued``, ``executing``, then the terminal one) and telemetry samples (``position``,
``home``, ``status``) are fed in; ``on_ack`` answers with the line that tells a status
change, and ``line()`` with where the vehicle is against the command's goal: altitude and
distance to go for the commands that fly somewhere (``takeoff``, ``land``, ``rtl``,
``goto``, ``set_position``, ``move_by``, ``mission_start``), nothing for the others. A
body-frame target (``move_by``, ``set_position`` with ``frame=body_offset``) is fixed by
the first position after ``executing``: the vehicle measures it from where it was when the
command started. It does no IO and reads no clock: `uav send` is its shell.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from fabric.messages import Ack, Home, Position, Status, Telemetry, printable
from fabric.timeouts import ground_distance_m

MOTION = frozenset(
    {"takeoff", "land", "rtl", "goto", "set_position", "move_by", "mission_start", "hold"}
)


Point = tuple[float, float, float]  # local NED, metres


def body_target(start: Position, forward_m: float, right_m: float, down_m: float) -> Point:
    """The local NED point ``forward_m``/``right_m``/``down_m`` from ``start``, along its
    heading."""
    yaw = math.radians(start.heading_deg)
    north = forward_m * math.cos(yaw) - right_m * math.sin(yaw)
    east = forward_m * math.sin(yaw) + right_m * math.cos(yaw)
    return start.north_m + north, start.east_m + east, start.down_m + down_m


@dataclass
class Progress:
    """One command (``name``, ``args``) on one vehicle."""

    vehicle: str
    name: str
    args: Mapping[str, Any] = field(default_factory=dict)
    status: str = "sent"
    position: Position | None = None
    home: Home | None = None
    mode: str = ""
    _target_ned: Point | None = None
    _started: bool = False

    def __post_init__(self) -> None:
        if self.name == "set_position" and self.args.get("frame", "local") == "local":
            n, e, d = (float(self.args.get(k, 0.0)) for k in ("north_m", "east_m", "down_m"))
            self._target_ned = (n, e, d)

    def on_ack(self, ack: Ack) -> str | None:
        """The line for a status change (None: not one)."""
        if ack.status == self.status:
            return None
        self.status = ack.status
        if ack.status == "executing":
            self._started = True
            self._fix_body_target()
        if ack.terminal:
            return None  # the caller prints the terminal ack its own way
        detail = f": {printable(ack.detail, 200)}" if ack.detail else ""
        return f"{self.vehicle}: {ack.status} {self.name} {ack.id}{detail}"

    def on_telemetry(self, topic: str, sample: Telemetry) -> None:
        if isinstance(sample, Position):
            self.position = sample
            self._fix_body_target()
        elif isinstance(sample, Home) and sample.valid:
            self.home = sample
        elif isinstance(sample, Status):
            self.mode = printable(sample.mode, 16)

    def _fix_body_target(self) -> None:
        body = self.name == "move_by" or (
            self.name == "set_position" and self.args.get("frame") == "body_offset"
        )
        if not body or not self._started or self._target_ned is not None or not self.position:
            return
        keys = ("forward_m", "right_m") if self.name == "move_by" else ("north_m", "east_m")
        forward, right = (float(self.args.get(k, 0.0)) for k in keys)
        self._target_ned = body_target(self.position, forward, right,
                                       float(self.args.get("down_m", 0.0)))  # fmt: skip

    def line(self) -> str | None:
        """``1: rtl executing (RTL): alt 12.3 m, 31.0 m to home``, or None when there is
        nothing to show (not a motion command, no position yet)."""
        pos = self.position
        if self.name not in MOTION or pos is None or self.status not in ("executing", "sent"):
            return None
        mode = f" ({self.mode})" if self.mode else ""
        return f"{self.vehicle}: {self.name} {self.status}{mode}: {self.where(pos)}"

    def where(self, pos: Position) -> str:
        """Altitude, and the distance to go where the command has a goal."""
        alt = f"alt {pos.alt_rel_m:.1f} m"
        if self.name == "takeoff":
            goal = float(self.args.get("alt_m", 10.0))
            return f"{alt} of {goal:g} m ({max(goal - pos.alt_rel_m, 0.0):.1f} m to go)"
        if self.name == "land":
            return f"{alt} to go"
        if self.name in ("rtl", "mission_start"):
            if self.home is None:
                return alt
            away = ground_distance_m(pos.lat_deg, pos.lon_deg, self.home.lat_deg,
                                     self.home.lon_deg)  # fmt: skip
            return f"{alt}, {away:.1f} m {'to' if self.name == 'rtl' else 'from'} home"
        if self.name == "goto":
            away = ground_distance_m(pos.lat_deg, pos.lon_deg, float(self.args["lat_deg"]),
                                     float(self.args["lon_deg"]))  # fmt: skip
            return f"{away:.1f} m to go, {alt} of {float(self.args['alt_m']):g} m"
        if self._target_ned is not None:
            away = math.dist((pos.north_m, pos.east_m, pos.down_m), self._target_ned)
            return f"{away:.1f} m to go, {alt}"
        return alt
