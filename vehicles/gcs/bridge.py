"""`uav gcs`'s shell: ground-station sockets on one side, the fleet's MAVLink streams on
zenoh on the other, :class:`vehicles.gcs.hub.Hub` between them.

Threads. Zenoh's callbacks (a vehicle's ``/from`` payload, a vehicle coming online or
leaving) only queue what they got and wake the loop through a socket pair; the loop
thread does the rest: it declares and undeclares the per-vehicle subscriptions, feeds the
hub, serves the ground-station sockets (:class:`vehicles.agent.gcs.GcsPorts`: ``udp:``
and ``tcp:`` listening, ``udpout:`` sending) and puts what the ground stations sent on
each vehicle's ``/to``: every frame of one turn for one vehicle in one put (with
congestion control ``BLOCK``: commands are not dropped), signed by the operator when a
signing key is configured.

Without ``vehicles``, the fleet's presence (:class:`fabric.discovery.Directory`) says
which vehicles to serve: each one online, from the moment its token appears until it
goes.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable

import zenoh

from fabric import keys, signing
from fabric.discovery import Directory
from fabric.endpoint import delivery
from vehicles.agent.gcs import GcsPorts
from vehicles.gcs.hub import Hub
from vehicles.mavstream import Batcher

log = logging.getLogger(__name__)
MAX_INBOX = 4096  # /from payloads waiting for the loop; beyond, the newest are dropped


class GcsBridge:
    def __init__(
        self,
        session: zenoh.Session,
        listen: list[str],
        vehicles: list[str] | None = None,
        signer: signing.Signer | None = None,
        notify: Callable[[str], None] = log.info,
    ) -> None:
        self.session = session
        self.signer = signer
        self.notify = notify
        self.hub = Hub()
        self.ports = GcsPorts(listen)
        self.stop = threading.Event()
        self.dropped = 0  # /from payloads beyond MAX_INBOX
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._changes: deque[tuple[str, bool]] = deque()
        self._subs: dict[str, zenoh.Subscriber[None]] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.directory: Directory | None = None
        if vehicles:
            self._changes.extend((v, True) for v in vehicles)
        else:
            self.directory = Directory(session, self._on_presence)
            self._changes.extend((v, True) for v in self.directory.vehicles())

    # --- zenoh's threads --------------------------------------------------------------

    def _wake(self) -> None:
        with contextlib.suppress(BlockingIOError):  # already awake
            self._wake_w.send(b"\0")

    def _on_presence(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle":
            self._changes.append((name, online))
            self._wake()

    def _on_from(self, vehicle: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if len(self._inbox) >= MAX_INBOX:
                self.dropped += 1
                return
            self._inbox.append((vehicle, sample.payload.to_bytes()))
            self._wake()

        return on_sample

    # --- the loop -----------------------------------------------------------------------

    def run(self) -> None:
        while not self.stop.is_set():
            self.turn(0.5)

    def turn(self, timeout_s: float) -> None:
        fds = [self._wake_r, *self.ports.fds()]
        readable, writable, _ = select.select(fds, self.ports.writable(), [], timeout_s)
        if self._wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                self._wake_r.recv(65536)
        self._apply_changes()
        while self._inbox:
            vehicle, payload = self._inbox.popleft()
            msgs, notices = self.hub.from_vehicle(vehicle, payload)
            for notice in notices:
                self.notify(notice)
            self.ports.from_autopilot(msgs)
        heard = self.ports.serve(readable, writable, _nowhere)
        if heard:
            self._send(self.hub.to_vehicles(heard))

    def _apply_changes(self) -> None:
        while self._changes:
            vehicle, online = self._changes.popleft()
            if online and vehicle not in self._subs:
                self.hub.add(vehicle)
                self._subs[vehicle] = self.session.declare_subscriber(
                    keys.mavlink_from(vehicle), delivery(self._on_from(vehicle), direct=False)
                )
                self._pubs[vehicle] = self.session.declare_publisher(
                    keys.mavlink_to(vehicle), congestion_control=zenoh.CongestionControl.BLOCK
                )
                self.notify(f"serving vehicle {vehicle}")
            elif not online and vehicle in self._subs:
                self.hub.remove(vehicle)
                self._subs.pop(vehicle).undeclare()
                self._pubs.pop(vehicle).undeclare()
                self.notify(f"vehicle {vehicle} left")

    def _send(self, frames: list[tuple[str, bytes]]) -> None:
        batches: dict[str, Batcher] = {}
        for vehicle, frame in frames:
            batches.setdefault(vehicle, Batcher()).add(frame)
        wall = time.time()
        for vehicle, batcher in batches.items():
            pub = self._pubs.get(vehicle)
            if pub is None:
                continue
            for payload in batcher.take():
                pub.put(self._sealed(vehicle, payload, wall))

    def _sealed(self, vehicle: str, payload: bytes, wall: float) -> bytes:
        if self.signer is None:
            return payload
        return signing.frame(self.signer.sign(keys.mavlink_to(vehicle), payload, wall), payload)

    def close(self) -> None:
        if self.directory is not None:
            self.directory.close()
        for sub in self._subs.values():
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self._subs.clear()
        self._pubs.clear()
        self.ports.close()
        self._wake_r.close()
        self._wake_w.close()


def _nowhere(_frame: bytes) -> None:
    """GcsPorts' autopilot side: here the hub routes ground stations' messages itself."""
