"""MAVLink 2 signing on the simulated copter's links, as ``GCS_Signing.cpp`` keys them.

One secret serves every link (ArduPilot shares one across its channels). It is set by
``uav sim --mavlink-key`` at boot, or by a SETUP_SIGNING message on any link; an all-zero
key with a zero timestamp turns signing off. Once keyed, every link signs what it sends
and drops what is not signed with the key: unsigned frames, bad signatures, replayed
timestamps, and new streams more than a minute behind the copter's own timestamp.
Exceptions, as ArduPilot's ``accept_unsigned_callback``: RADIO_STATUS and RADIO (a
radio's own messages) pass unsigned everywhere, and link 0 — SERIAL0, USB on a flight
controller, SITL's first TCP port — takes everything, being assumed secure. So a key
change over another link must itself be signed with the key in force.

The timestamp starts a minute past the key's (as ``load_signing_key`` does) and moves to
the GPS time at the first fix (``update_signing_timestamp``).
"""

from __future__ import annotations

import logging

from vehicles.mavlink import MsgId
from vehicles.signature import KEY_TIMESTAMP_MARGIN, SigningState, is_disable, timestamp_of
from vehicles.sim.craft import Link

LOG = logging.getLogger(__name__)
ACCEPT_UNSIGNED = frozenset({int(MsgId.RADIO_STATUS), int(MsgId.RADIO)})
SECURE_LINK = 0


def _accept_listed(msgid: int) -> bool:
    return msgid in ACCEPT_UNSIGNED


def _accept_all(_msgid: int) -> bool:
    return True


class Keyring:
    """The signing state of one vehicle's links (None: not keyed)."""

    def __init__(self, links: list[Link]) -> None:
        self.links = links
        self.state: SigningState | None = None

    def install(self, key: bytes, timestamp: int, link_id: int = 0) -> None:
        """Key every link with ``key`` (a disabling SETUP_SIGNING unkeys them)."""
        if is_disable(key, timestamp):
            self.state = None
            LOG.info("MAVLink signing off")
        else:
            self.state = SigningState(key, timestamp + KEY_TIMESTAMP_MARGIN, link_id)
            LOG.info("MAVLink signing on: every link signs and verifies")
        for index, link in enumerate(self.links):
            accept = _accept_all if index == SECURE_LINK else _accept_listed
            link.codec.sign_with(self.state)
            link.codec.verify_with(self.state, accept)

    def setup_signing(self, link: int, secret_key: list[int], initial_timestamp: int) -> None:
        """SETUP_SIGNING arrived (it got here: it was signed, or the link takes it)."""
        key = bytes(secret_key)
        if len(key) != 32:
            return
        self.install(key, int(initial_timestamp), link)

    def gps_time(self, unix_s: float) -> None:
        """The first GPS fix: sign from the GPS time on (never going back)."""
        if self.state is not None:
            self.state.advance_to(timestamp_of(unix_s))
