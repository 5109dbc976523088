"""The crop-row mission (thesis Fig. 38) as a sans-IO state machine.

Theory of operation. ``start`` takes off to ``takeoff_alt_m`` (2 m). SEARCH advances
slowly along its search line (see below) until a row shows over ``confirm_support`` of
the image height, near that line, in ``confirm_frames`` consecutive frames; then FOLLOW
streams velocity setpoints built from the line follower's guidance: cruise speed along
the row, a lateral velocity proportional to the lateral offset and a yaw rate
proportional to the heading error (both saturated); frames that show less than
``follow_support`` of the row steer nothing. When the row is out of sight for
``lost_row_m`` (longer than a gap in the row) it has ended: OVERSHOOT brakes (or flies
``overshoot_m`` on), SHIFT flies to one row spacing beside the row's averaged line
(within 8 cm), TURN yaws to the reverse of the row's averaged heading, and SEARCH looks
for the next row; the shift side alternates (a serpentine).

The row choice is sticky. At a row's start the camera sees only the far ends of the rows
and the row model's extension of them over bare soil is a guess, off by up to half a
spacing: following it settles on the neighbour row. So the search does not steer on what
it sees; it flies the *search line*, the next row's expected centre line (through the
shift target, along the reversed heading; after take-off, straight ahead), held in
position and heading, and it accepts only a row within half a spacing of that line.

A search that travels ``search_distance_m`` without rows counts as a failed search; after
``max_failed_searches`` the field has ended and the mission flies RTL and is DONE once
landed. ``rows`` (when known) ends the field after that many rows.

Safety: no usable frame for ``camera_timeout_s`` → HOLD (with the camera's own reason,
``on_camera``); the mission resumes when frames come back, and flies RTL when they stay
away for ``hold_timeout_s`` (a refused RTL is asked again after another hold). A step
command that is rejected or fails → HOLD then RTL; ``max_rejected`` guidance setpoints
refused in a row → the same. The vehicle agent disappearing → HOLD (nothing can be sent)
until it returns, then RTL. ``stop`` (the agent is stopping) hands the vehicle over: RTL
from any state in flight, as the agent's last command.

Inputs carry ``now`` (monotonic seconds); outputs are :class:`Send` and
:class:`StateChange` effects. No IO, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from agents.mission import lines
from agents.mission.types import (
    STEP_STATES,
    Counters,
    Effect,
    Guidance,
    MissionConfig,
    Send,
    State,
    StateChange,
)

__all__ = [
    "STEP_STATES",
    "Counters",
    "CropRowMission",
    "Effect",
    "Guidance",
    "MissionConfig",
    "Send",
    "State",
    "StateChange",
]


@dataclass
class CropRowMission:
    config: MissionConfig = field(default_factory=MissionConfig)
    state: State = "idle"
    counters: Counters = field(default_factory=Counters)
    _out: list[Effect] = field(default_factory=list)
    _pending: str = ""  # tag of the step command awaited
    _tags: int = 0
    _last_frame: float | None = None
    _seen: int = 0  # consecutive frames with a row
    _search_from: lines.Point | None = None
    _position: lines.Point = (0.0, 0.0)
    _alt_m: float | None = None
    _heading: float | None = None
    _row_heading: float | None = None  # the heading while following the last row
    _last_seen: lines.Point | None = None
    _row_point: lines.Point | None = None  # where the row was last in view
    _overrun_m: float = 0.0  # how far past that point the vehicle went before the turn
    _shift_to: lines.Point | None = None  # the shift's absolute target (north, east)
    _line: lines.Line | None = None  # the search line: north, east, heading
    _shift_sign: float = 1.0
    _hold_since: float | None = None
    _camera_fault: str | None = None
    _gate: bool = True  # the search accepts only a row near its line
    _first_turn: bool = False  # turning to the rows' heading after take-off
    _row_start: lines.Point | None = None  # where the row being followed was found
    _row_lengths: list[float] = field(default_factory=list)  # of the rows followed
    _resume: State | None = None  # where a camera hold goes back to when frames return
    _rejected_run: int = 0
    _vehicle_online: bool = True
    _landed: bool = True

    def __post_init__(self) -> None:
        self._shift_sign = 1.0 if self.config.first_shift == "right" else -1.0

    # --- inputs ------------------------------------------------------------------------

    def start(self, now: float) -> list[Effect]:
        self._last_frame = now
        self._step(
            "takeoff",
            "takeoff",
            {"alt_m": self.config.takeoff_alt_m},
            f"taking off to {self.config.takeoff_alt_m:g} m",
        )
        return self._drain()

    def on_frame(self, guidance: Guidance | None, now: float) -> list[Effect]:
        """One processed frame: the followed row's guidance, or None."""
        self.counters.frames += 1
        self._last_frame = now
        if self.state == "hold" and self._resume is not None and self._vehicle_online:
            state, self._resume = self._resume, None
            self._seen = 0
            self._set(state, "camera frames are back")
        if self.state == "search":
            self._search(guidance, now)
        elif self.state == "follow":
            self._follow(guidance, now)
        return self._drain()

    def on_position(
        self,
        north_m: float,
        east_m: float,
        alt_m: float | None = None,
        heading_deg: float | None = None,
    ) -> None:
        self._position = (north_m, east_m)
        self._alt_m = alt_m
        if heading_deg is not None:
            self._heading = heading_deg

    def on_status(self, landed: bool, armed: bool) -> list[Effect]:
        self._landed = landed and not armed
        if self.state == "rtl" and self._landed and not self._pending:
            self._set("done", "landed after the mission")
        return self._drain()

    def on_camera(self, fault: str | None) -> None:
        """Why the camera delivers no usable frame (bad frames, say), or None when it does:
        the reason a camera hold gives."""
        self._camera_fault = fault

    def on_vehicle(self, online: bool, now: float) -> list[Effect]:
        """The vehicle agent's liveliness changed."""
        self._vehicle_online = online
        if not online and self.state not in ("done", "idle"):
            self._hold(now, "the vehicle agent disappeared", send=False)
        elif online and self.state == "hold":
            self._rtl("the vehicle agent came back after an outage")
        return self._drain()

    def on_ack(self, tag: str, status: str, detail: str, now: float) -> list[Effect]:
        """A terminal ack for a command the mission sent (``tag`` from :class:`Send`)."""
        if tag.startswith("sp"):
            self._setpoint_ack(status, detail, now)
        elif tag == self._pending:
            self._pending = ""
            if status == "done":
                self._step_done(now)
            elif self.state == "rtl":  # nothing safer left to ask: ask again after a hold
                self._hold_since = now
                self._set("hold", f"RTL {status}: {detail}")
            else:
                self._hold(now, f"{self.state} {status}: {detail}")
        return self._drain()

    def stop(self, reason: str) -> list[Effect]:
        """The agent is stopping (a signal, stop_agents): in flight it sends RTL as its last
        command (none when its own RTL runs already: the vehicle flies that on)."""
        if self.state not in ("idle", "rtl", "done"):
            self._rtl(f"stopping ({reason}): handing over with RTL")
        return self._drain()

    def tick(self, now: float) -> list[Effect]:
        quiet = (
            self._last_frame is not None and now - self._last_frame > self.config.camera_timeout_s
        )
        if self.state in ("search", "follow") and quiet:
            why = f"no usable camera frame for {self.config.camera_timeout_s:g} s"
            self._hold(now, f"{why}: {self._camera_fault}" if self._camera_fault else why,
                       resumable=True)  # fmt: skip
        held = self._hold_since is not None and now - self._hold_since > self.config.hold_timeout_s
        if self.state == "hold" and held and self._vehicle_online and not self._pending:
            self._rtl(f"held for {self.config.hold_timeout_s:g} s without recovering")
        return self._drain()

    # --- the states --------------------------------------------------------------------

    def _search(self, g: Guidance | None, now: float) -> None:
        c = self.config
        expected = self._expected_offset()
        if g is not None and g.support < c.confirm_support:
            g = None  # only the far ends of the rows: a guess that may be the neighbour row
        off_line = (
            g is not None
            and self._gate
            and expected is not None
            and abs(g.lateral_offset_m - expected) > c.row_spacing_m / 2.0
        )
        if off_line:
            g = None  # nearer the neighbour of the row this search flies along
        if g is not None:
            self._seen += 1
            if self._seen >= c.confirm_frames:
                self.counters.rows_found += 1
                self._last_seen = self._row_start = self._position
                self._line = None
                self._set("follow", f"row {self.counters.rows_found} found")
                self._follow(g, now)
                return
        else:
            self._seen = 0
        start = self._search_from or self._position
        self._search_from = start
        # at speed the row is lost well past its end: search back over the overrun too
        budget = c.search_distance_m + 1.5 * self._overrun_m
        if math.dist(start, self._position) > budget:
            self.counters.failed_searches += 1
            self._search_from = None
            if self.counters.failed_searches >= c.max_failed_searches:
                self._rtl(f"no row within {budget:.1f} m: the field ended")
                return
        self._line_setpoint(c.search_speed_m_s)

    def _expected_offset(self) -> float | None:
        """Where the searched row should be: the signed distance (m, > 0 right) from the
        vehicle to the line the search flies along (None before any position)."""
        return None if self._line is None else lines.offset_to(self._line, self._position)

    def _line_setpoint(self, speed: float) -> None:
        """Fly along the search line (the next row's expected centre line, from the shift
        target and the last row's heading), pulled back onto it: a body-forward search
        would drift sideways by the heading error, a decimetre every few metres."""
        c = self.config
        if self._line is None or self._heading is None:
            self._setpoint(speed, 0.0, 0.0)
            return
        back = c.lateral_gain * lines.offset_to(self._line, self._position)
        v_n, v_e = lines.along(self._line, speed, _clamp(back, c.max_lateral_m_s))
        forward, right = lines.to_body(v_n, v_e, self._heading)
        turn = lines.wrap180(self._line[2] - self._heading)
        yaw_rate = _clamp(c.heading_gain * turn, c.max_yaw_rate_deg_s)
        self._setpoint(round(forward, 3), round(right, 3), round(yaw_rate, 2))

    def _follow(self, g: Guidance | None, now: float) -> None:
        c = self.config
        if g is not None and g.support < c.follow_support:
            g = None
        if g is None:
            seen = self._last_seen or self._position
            if math.dist(seen, self._position) >= self._lost_limit(seen):
                self.counters.rows_followed += 1
                self._row_lengths.append(math.dist(self._row_start or seen, seen))
                self._overrun_m = math.dist(seen, self._position)
                detail = f"end of row {self.counters.rows_followed}"
                if c.overshoot_m > 0:
                    self._step("overshoot", "move_by", {"forward_m": c.overshoot_m}, detail)
                else:  # stop first: a shift from full speed would land beside the next row
                    self._step("overshoot", "hold", {}, f"{detail}: braking")
                return
            self._setpoint(c.speed_m_s, 0.0, 0.0)  # coast through a gap
            return
        self._last_seen = self._position
        # where the row itself is (NED), for the shift: from frames that show it well (the
        # last stubs of a row give a line fitted to a few points, off by decimetres)
        if self._heading is not None and g.support >= c.confirm_support:
            self._track_row_heading(g)
            self._row_point = lines.ahead(self._position, self._heading, g.lateral_offset_m)
        right = _clamp(c.lateral_gain * g.lateral_offset_m, c.max_lateral_m_s)
        yaw_rate = _clamp(c.heading_gain * g.heading_error_deg, c.max_yaw_rate_deg_s)
        self._setpoint(c.speed_m_s, right, yaw_rate)

    def _lost_limit(self, seen: lines.Point) -> float:
        """How far out of sight a row has ended: ``lost_row_m``, or ``lost_early_m`` while
        the row is still well short of the rows followed before (the field's rows are
        about equally long; a faint stretch of an edge row can hide it for metres)."""
        c = self.config
        if not self._row_lengths or self._row_start is None:
            return c.lost_row_m
        expected = sorted(self._row_lengths)[len(self._row_lengths) // 2]
        early = math.dist(self._row_start, seen) < c.row_length_share * expected
        return c.lost_early_m if early else c.lost_row_m

    def _shift_target(self) -> tuple[str, dict[str, Any]]:
        """One spacing beside the row just followed, ``shift_past_s`` of cruise past where it
        was last seen (its end; so that after the turn the next row's end is ahead of the
        camera): an absolute target, so neither a drift while coasting past the row end nor
        the error of the row's averaged heading over the overrun (decimetres at 5 m/s on a
        bowed row) carries over to the next row; the line is the one of the frames that
        showed the row well (``move_by`` from here when the row was never located)."""
        c = self.config
        side = self._shift_sign * c.row_spacing_m
        if self._row_point is None or self._row_heading is None:
            return "move_by", {"right_m": side, "tolerance_m": c.shift_tolerance_m}
        row = (*self._row_point, self._row_heading)
        n, e = lines.beside(row, self._last_seen or self._position, side)
        dn, de = lines.along(row, c.shift_past_s * c.speed_m_s, 0.0)
        north, east = self._shift_to = (n + dn, e + de)
        return "set_position", {
            "north_m": round(north, 3),
            "east_m": round(east, 3),
            "down_m": -c.takeoff_alt_m,
            "tolerance_m": c.shift_tolerance_m,
        }

    def _track_row_heading(self, g: Guidance) -> None:
        """The row's direction (vehicle heading + the row's heading error), averaged along
        the row: the heading at the row end itself is off when the last frames see only
        the row's stub."""
        if self._heading is None or abs(g.heading_error_deg) > 20.0:
            return
        seen = (self._heading + g.heading_error_deg) % 360.0
        if self._row_heading is None:
            self._row_heading = seen
            return
        delta = lines.wrap180(seen - self._row_heading)
        self._row_heading = (self._row_heading + 0.05 * delta) % 360.0

    def _step_done(self, now: float) -> None:
        c = self.config
        if self.state == "takeoff" and c.row_heading_deg is not None:
            self._first_turn = True
            yaw = {"heading_deg": c.row_heading_deg % 360.0, "relative": False, "rate_deg_s": 60.0}
            self._step("turn", "set_yaw", yaw, f"turning to the rows' {c.row_heading_deg:g} deg")
        elif self.state == "takeoff":
            self._begin_search("took off: looking for rows", None, gate=False)
        elif self.state == "overshoot":
            if c.rows is not None and self.counters.rows_followed >= c.rows:
                self._rtl(f"all {c.rows} rows followed")
                return
            side = "right" if self._shift_sign > 0 else "left"
            name, args = self._shift_target()
            self._step(
                "shift",
                name,
                args,
                f"shifting {c.row_spacing_m:g} m {side} onto the next row",
            )
        elif self.state == "shift":
            # an absolute heading: a relative turn would carry the last row's heading error
            # into the next search, a drift of metres at the far end after a fast row
            if self._row_heading is not None:
                target = round((self._row_heading + 180.0) % 360.0, 1)
                yaw = {"heading_deg": target, "relative": False, "rate_deg_s": 60.0}
            else:
                yaw = {"heading_deg": 180.0, "relative": True, "rate_deg_s": 60.0}
            self._step("turn", "set_yaw", yaw, "turning 180 deg")
        elif self.state == "turn" and self._first_turn:
            self._first_turn = False
            self._begin_search("facing the rows: looking for rows", c.row_heading_deg, gate=False)
        elif self.state == "turn":
            self._shift_sign = -self._shift_sign
            heading = None if self._row_heading is None else (self._row_heading + 180.0) % 360.0
            self._begin_search("turned: looking for the next row", heading, self._shift_to)
        elif self.state == "rtl" and self._landed:
            self._set("done", "landed after the mission")

    def _begin_search(
        self,
        detail: str,
        heading: float | None,
        point: lines.Point | None = None,
        *,
        gate: bool = True,
    ) -> None:
        """Search along the line through ``point`` (default here) at ``heading`` (default
        the vehicle's own). ``gate``: accept only a row near that line (not for the first
        row, whose place beside the vehicle is not known)."""
        heading = self._heading if heading is None else heading
        self._gate = gate
        n, e = point or self._position
        self._line = None if heading is None else (n, e, heading)
        self._row_heading = None  # the next row's own average starts afresh
        self._row_point = None
        self._shift_to = None
        self._seen = 0
        self._search_from = None
        self._set("search", detail)

    # --- effects -----------------------------------------------------------------------

    def _setpoint(self, forward: float, right: float, yaw_rate: float) -> None:
        self.counters.setpoints += 1
        self._tags += 1
        down = 0.0
        if self._alt_m is not None:
            err = self._alt_m - self.config.takeoff_alt_m
            down = _clamp(self.config.altitude_gain * err, 0.5)
        args = {
            "north_m_s": forward,
            "east_m_s": right,
            "down_m_s": round(down, 3),
            "yaw_rate_deg_s": yaw_rate,
            "frame": "body",
        }
        self._out.append(Send("set_velocity", args, f"sp{self._tags}", self.config.setpoint_ttl_s))

    def _setpoint_ack(self, status: str, detail: str, now: float) -> None:
        if status in ("done", "superseded"):
            self._rejected_run = 0
            return
        self.counters.rejected += 1
        self._rejected_run += 1
        if self._rejected_run >= self.config.max_rejected and self.state in ("search", "follow"):
            self._hold(now, f"{self._rejected_run} setpoints refused in a row: {detail}")

    def _step(self, state: State, name: str, args: dict[str, Any], detail: str) -> None:
        self._tags += 1
        self._pending = f"step{self._tags}"
        self._out.append(Send(name, args, self._pending))
        self._set(state, detail)

    def _hold(self, now: float, reason: str, *, send: bool = True, resumable: bool = False) -> None:
        if self.state in ("hold", "rtl", "done"):
            return
        self._resume = self.state if resumable and self.state in ("search", "follow") else None
        self.counters.holds += 1
        self._hold_since = now
        self._pending = ""
        if send:
            self._tags += 1
            self._out.append(Send("hold", {}, f"hold{self._tags}"))
        self._set("hold", reason)

    def _rtl(self, reason: str) -> None:
        self._step("rtl", "rtl", {}, reason)

    def _set(self, state: State, detail: str) -> None:
        self.state = state
        self._out.append(StateChange(state, detail))

    def _drain(self) -> list[Effect]:
        out, self._out = self._out, []
        return out


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
