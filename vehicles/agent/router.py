"""A sans-IO MAVLink router: decoded messages and the link they came on in, frames out.

Theory of operation, as mavlink-router routes: each link (the autopilot, each ground
station, the agent itself) is a small integer id. Every message teaches the router that
its sender — (system id, component id) — lives behind the link it came on. A message
goes to every other link, except:

- one targeted at a system (``target_system`` not 0) goes only to the links where that
  system was seen, and, when it names a component too, only where that component was
  seen (or the link itself speaks for the whole system, component 0 seen there);
- never back to the link it came on, and never twice to one link;
- the agent's own link (:data:`AGENT`, component 191 of the autopilot's system) takes
  part only as a destination: what the autopilot sends to the agent stays with the
  agent (the shell reads the autopilot's messages itself), and the agent's own messages
  go to the autopilot without passing through here.

Frames are forwarded as they arrived (``get_msgbuf``: sequence numbers and signatures
survive): nothing is re-encoded. A message to a system nobody has been seen as is
dropped, as mavlink-router does; broadcast ones reach every link but their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vehicles.mavlink import MAV_COMP_ID_ONBOARD_COMPUTER, CopterMode, MavCmd, raw_bytes

AUTOPILOT = 0
AGENT = -1  # the vehicle agent: a destination only, never forwarded to


@dataclass
class Router:
    seen: dict[int, set[tuple[int, int]]] = field(default_factory=dict)
    forwarded: int = 0
    dropped: int = 0

    def agent_is(self, system_id: int) -> None:
        """The agent speaks as (``system_id``, 191)."""
        self.seen[AGENT] = {(system_id, MAV_COMP_ID_ONBOARD_COMPUTER)}

    def add(self, link: int) -> None:
        self.seen.setdefault(link, set())

    def remove(self, link: int) -> None:
        self.seen.pop(link, None)

    def route(self, link: int, msgs: list[Any]) -> list[tuple[int, bytes]]:
        """Where each message of ``msgs`` (received on ``link``) goes, in order."""
        out: list[tuple[int, bytes]] = []
        for msg in msgs:
            self.seen.setdefault(link, set()).add((msg.get_srcSystem(), msg.get_srcComponent()))
            frame = b""
            for dest in self.destinations(link, msg):
                if dest == AGENT:
                    continue
                frame = frame or raw_bytes(msg)
                out.append((dest, frame))
            if frame:
                self.forwarded += 1
            else:
                self.dropped += 1
        return out

    def destinations(self, link: int, msg: Any) -> list[int]:
        system = int(getattr(msg, "target_system", 0) or 0)
        component = int(getattr(msg, "target_component", 0) or 0)
        dests = []
        for dest, known in self.seen.items():
            if dest == link:
                continue
            if system == 0 or _reaches(known, system, component):
                dests.append(dest)
        return dests


def _reaches(known: set[tuple[int, int]], system: int, component: int) -> bool:
    for sys_id, comp_id in known:
        if sys_id == system and (component == 0 or comp_id in (component, 0)):
            return True
    return False


# --- what a ground station's message means for the agents' control --------------------

_NAV_COMMANDS = {int(c) for c in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM,
                                  MavCmd.NAV_LOITER_TIME, MavCmd.NAV_RETURN_TO_LAUNCH,
                                  MavCmd.NAV_LAND, MavCmd.NAV_TAKEOFF, MavCmd.DO_REPOSITION,
                                  MavCmd.MISSION_START)}  # fmt: skip
_MOTION_MESSAGES = {"SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                    "SET_ATTITUDE_TARGET", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE"}  # fmt: skip


def takeover(msg: Any, system_id: int) -> str:
    """Why ``msg``, sent by a ground station, takes motion control from the agents ("" when
    it does not): a mode change or a motion command for the autopilot ``system_id``."""
    if int(getattr(msg, "target_system", 0) or 0) not in (0, system_id) or not system_id:
        return ""
    kind = msg.get_type()
    if kind == "SET_MODE":
        return f"a ground station changed the mode to {_mode(int(msg.custom_mode))}"
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        command = int(msg.command)
        if command == MavCmd.DO_SET_MODE:
            return f"a ground station changed the mode to {_mode(int(msg.param2))}"
        if command in _NAV_COMMANDS:
            return f"a ground station took control ({_command_name(command)})"
        return ""
    if kind in _MOTION_MESSAGES:
        return f"a ground station took control ({kind})"
    return ""


def _mode(number: int) -> str:
    try:
        return CopterMode(number).name
    except ValueError:
        return f"MODE{number}"


def _command_name(number: int) -> str:
    try:
        return f"MAV_CMD_{MavCmd(number).name}"
    except ValueError:
        return str(number)
