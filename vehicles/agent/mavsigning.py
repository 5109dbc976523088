"""MAVLink 2 signing of the vehicle agent's autopilot link (``uav vehicle --mavlink-key``).

The agent signs every frame it writes with the secret, and keys the autopilot with it:
a SETUP_SIGNING (itself signed) each time the link comes up, with the agent's current
timestamp (10 µs units since 2015-01-01, per the MAVLink spec). ArduPilot then signs all
it sends and drops unsigned messages on every port but SERIAL0 (USB). The secret travels
in that message in clear, as MAVLink's key setup does: key over the local link (USB,
serial), never over a radio.

The timestamp follows the wall clock (``tick``) so that it is never a minute behind what
a rebooted autopilot, which forgot the agent's stream, takes as new. Frames from the
autopilot are checked too, not to drop any (a keyed ArduPilot signs, an unkeyed one does
not) but to say when it signs with another key: it then refuses the agent's commands.
"""

from __future__ import annotations

import logging
from typing import Any

from vehicles import mavlink as mav
from vehicles.signature import SigningState, Verdict, timestamp_of

log = logging.getLogger(__name__)
LINK_ID = 0


def _accept_all(_msgid: int) -> bool:
    return True


class AutopilotSigning:
    def __init__(self, key: bytes, wall: float) -> None:
        self.state = SigningState(key, timestamp_of(wall), LINK_ID)
        self._warned = False

    def codec(self, system_id: int) -> mav.Codec:
        """A codec of the agent's ids (component 191) that signs with the secret."""
        codec = mav.Codec(system_id, mav.MAV_COMP_ID_ONBOARD_COMPUTER)
        codec.sign_with(self.state)
        codec.verify_with(self.state, _accept_all)
        return codec

    def tick(self, wall: float) -> None:
        self.state.advance_to(timestamp_of(wall))

    def setup_if_up(self, was_up: bool, link_up: bool, target_system: int) -> Any | None:
        """The SETUP_SIGNING to write when the link just came up, else None."""
        if was_up or not link_up or target_system <= 0:
            return None
        log.info("keying the autopilot (system %d) for MAVLink 2 signing", target_system)
        return mav.message(
            "SETUP_SIGNING",
            target_system=target_system,
            target_component=mav.MAV_COMP_ID_AUTOPILOT1,
            secret_key=list(self.state.key),
            initial_timestamp=self.state.timestamp,
        )

    def check(self) -> None:
        """Warn once when the autopilot's frames are signed with another key."""
        if not self._warned and self.state.count(Verdict.BAD_SIGNATURE):
            self._warned = True
            log.error(
                "the autopilot signs with another MAVLink key: it refuses this agent's "
                "commands on every port but SERIAL0 (USB); key it again over USB"
            )


def load(key: str, wall: float) -> AutopilotSigning | None:
    """The signing of a config's ``mavlink_key`` (hex; "" for none)."""
    return AutopilotSigning(bytes.fromhex(key), wall) if key else None


class UnkeyedWatch:
    """Without a key: say once that the autopilot signs (it was keyed), as it then
    ignores this agent's unsigned commands on every port but SERIAL0."""

    def __init__(self) -> None:
        self._warned = False

    def check(self, codec: mav.Codec) -> None:
        if not self._warned and codec.stats.signed:
            self._warned = True
            log.error(
                "the autopilot signs its MAVLink (it has a signing key) and this agent has "
                "none: it ignores the agent's commands on every port but SERIAL0 (USB); "
                "start the agent with --mavlink-key"
            )
