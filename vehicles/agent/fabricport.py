"""The fabric as one ground-station link of the agent's MAVLink router: the autopilot's
frames out on ``uav/<id>/mavlink/from``, ground stations' frames in from ``.../to``.

To :class:`vehicles.agent.gcs.GcsPorts` a :class:`FabricPort` is a port like a socket:
the router sends it what the autopilot says (each frame once, the agent's component 191
kept apart, exactly as for a ``--gcs`` link) and reads from it what ground stations
behind ``uav gcs`` say, routed to the autopilot by system and component id; a ground
station's mode change or motion command over the fabric takes control from the agents as
one on a ``--gcs`` link does. What the router sends is thinned
(:class:`vehicles.mavstream.Throttle`: telemetry streams at most ``stream_hz`` each,
the command, parameter and mission protocols whole) and batched: one put per turn of the
agent's loop, at zenoh's ``DATA_LOW`` priority so that the fabric's own commands and acks
go first; a batch holding a lossless message is put with congestion control ``BLOCK``.

``/to`` is a command path (:class:`Admission`): in ``read`` mode it is refused whole; in
``control`` mode a put is taken when it is signed (``fabric.signing``, in front of the
payload, on its key) by a trusted source that is a ground station (``gcs = true`` in the
authority, or named in ``gcs_sources``), with a newer timestamp than the last one, or
when it is unsigned and the vehicle takes unsigned commands (the open setup). Zenoh's
callbacks only queue the payload and wake the loop (a socket pair gives the port the
``fileno`` its ``select`` needs); everything else runs on the loop thread.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import time
from collections import deque
from typing import Literal

import zenoh

from fabric import keys, signing
from fabric.endpoint import delivery
from vehicles.agent.config import Authority, VehicleConfig
from vehicles.agent.gcs import GcsPorts
from vehicles.mavstream import LOSSLESS, Batcher, Throttle, header

log = logging.getLogger(__name__)
MAX_INBOX = 1024  # /to payloads waiting for the loop; a flood beyond is dropped, counted
Mode = Literal["off", "read", "control"]


def mode_of(config: VehicleConfig) -> Mode:
    """The configured mode, ``auto`` resolved (control only when commands must be signed)."""
    mode = config.mavlink_fabric.mode
    if mode == "auto":
        return "read" if config.authority.anonymous else "control"
    return mode


class Admission:
    """Which ``/to`` payloads reach the autopilot (no IO, ``wall`` passed in)."""

    def __init__(
        self, authority: Authority, gcs_sources: list[str], fleet: str, wall: float, control: bool
    ) -> None:
        self.authority = authority
        self.fleet = fleet
        self.control = control
        self.keys = {
            name: signing.decode_key(policy.key)
            for name, policy in authority.sources.items()
            if policy.gcs or name in gcs_sources
        }
        self.guard = signing.ReplayGuard(authority.window_s, floor_us=int(wall * 1e6))
        self.ring = signing.Keyring(fleet)
        self.taken = 0
        self.refused = 0

    def admit(self, key_expr: str, payload: bytes, wall: float) -> tuple[bytes, str]:
        """(the MAVLink frames to route, "") or (b"", why the put is refused)."""
        reason = self._check(key_expr, payload, wall)
        if reason:
            self.refused += 1
            return b"", reason
        self.taken += 1
        if payload[:1] == signing.FRAMED:
            return signing.unframe(payload)[1], ""
        return payload, ""

    def _check(self, key_expr: str, payload: bytes, wall: float) -> str:
        if not self.control:
            return "this vehicle shares its MAVLink read-only (mavlink_fabric.mode = read)"
        if payload[:3] != signing.FRAMED + signing.MAGIC:
            if self.authority.anonymous:
                return ""
            return ("unsigned MAVLink: this vehicle takes MAVLink from the fabric only signed "
                    "by a trusted ground station")  # fmt: skip
        try:
            attachment, frames = signing.unframe(payload)
            signed = signing.parse(attachment)
        except signing.SignatureError as exc:
            return str(exc)
        key = self.keys.get(signed.signer)
        if key is None:
            return f"{signed.signer!r} is not a ground station this vehicle trusts"
        if not self.ring.verify(key, signing.COMMAND, key_expr, frames, signed):
            return f"the signature of {signed.signer!r} does not verify"
        if reason := self.guard.check(signed.signer, signed.ts_us, wall):
            return reason
        self.guard.accept(signed.signer, signed.ts_us)
        return ""


class FabricPort:
    """One vehicle's ``uav/<id>/mavlink/*`` as a port of its :class:`GcsPorts`."""

    def __init__(self, session: zenoh.Session, config: VehicleConfig, fleet: str) -> None:
        vehicle = keys.validate_id(config.id)
        self.mode = mode_of(config)
        self.to_key = keys.mavlink_to(vehicle)
        self.admission = Admission(config.authority, config.controller_loss.gcs_sources,
                                   fleet, time.time(), self.mode == "control")  # fmt: skip
        self.throttle = Throttle(config.mavlink_fabric.stream_hz)
        self.batcher = Batcher(config.mavlink_fabric.batch_bytes)
        self.dropped = 0  # /to payloads beyond MAX_INBOX
        self._lossless = False  # the batch waiting holds a lossless message
        self._logged = 0
        self._inbox: deque[bytes] = deque()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        low = zenoh.Priority.DATA_LOW
        from_key = keys.mavlink_from(vehicle)
        self._pub = session.declare_publisher(
            from_key, priority=low, congestion_control=zenoh.CongestionControl.DROP
        )
        self._pub_lossless = session.declare_publisher(
            from_key, priority=low, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._sub = session.declare_subscriber(self.to_key, delivery(self._on_to, direct=False))
        log.info("MAVLink on the fabric: %s (%s)", from_key,
                 "read and control" if self.mode == "control" else "read only")  # fmt: skip

    # --- zenoh's thread ---------------------------------------------------------------

    def _on_to(self, sample: zenoh.Sample) -> None:
        if len(self._inbox) >= MAX_INBOX:
            self.dropped += 1
            return
        self._inbox.append(sample.payload.to_bytes())
        with contextlib.suppress(BlockingIOError):  # already awake
            self._wake_w.send(b"\0")

    # --- the Port of GcsPorts (the loop thread) ---------------------------------------

    def fileno(self) -> int:
        return self._wake_r.fileno()

    def read(self) -> bytes:
        with contextlib.suppress(BlockingIOError):
            self._wake_r.recv(65536)
        frames: list[bytes] = []
        wall = time.time()
        while self._inbox:
            taken, reason = self.admission.admit(self.to_key, self._inbox.popleft(), wall)
            if reason:
                self._refused(reason)
            frames.append(taken)
        return b"".join(frames)

    def _refused(self, reason: str) -> None:
        refused = self.admission.refused
        if refused >= 2 * self._logged:  # the first, then every doubling
            self._logged = refused
            log.warning("MAVLink on %s refused (%d so far): %s", self.to_key, refused, reason)

    def write(self, data: bytes) -> None:
        if not self.throttle.admit(data, time.monotonic()):
            return
        self.batcher.add(data)
        head = header(data)
        if head is not None and head.msgid in LOSSLESS:
            self._lossless = True

    def flush(self) -> None:
        pub = self._pub_lossless if self._lossless else self._pub
        self._lossless = False
        for payload in self.batcher.take():
            pub.put(payload)

    @property
    def pending(self) -> int:
        return self.batcher.pending

    def close(self) -> None:
        self._sub.undeclare()
        self._pub.undeclare()
        self._pub_lossless.undeclare()
        self._wake_r.close()
        self._wake_w.close()


def attach(session: zenoh.Session, config: VehicleConfig, fleet: str,
           ports: GcsPorts | None) -> GcsPorts | None:  # fmt: skip
    """``ports`` (made when there are none) with the fabric's port added, unless the mode
    is ``off``."""
    if mode_of(config) == "off":
        return ports
    ports = ports if ports is not None else GcsPorts([])
    ports.add(FabricPort(session, config, fleet))
    return ports
