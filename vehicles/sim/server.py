"""The TCP shell: one selector loop serving every simulated vehicle's three ports.

Vehicle i listens on ``base + 10*i``, ``+2`` and ``+3`` (SITL's SERIAL0/1/2), or on
ports the OS picks when the base port is 0. Each port takes one client, as SITL's do:
a second one is accepted and closed at once. Sockets are non-blocking; a slow reader
gets an output buffer capped at ``MAX_BUFFER`` bytes, past which new data for it is
dropped (as ArduPilot drops messages with no payload space). Simulated time is
``speedup`` × wall time since start. The loop sleeps until the earliest vehicle
deadline or socket event, ticks every vehicle that is due, and never lets one client's
bytes stop another's: a bug a client triggers closes that client's connection, logged
with its traceback, and the loop goes on.
"""

from __future__ import annotations

import logging
import selectors
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from vehicles.sim.errors import SimError
from vehicles.sim.journal import CommandLog
from vehicles.sim.vehicle import LINKS, Send, SimVehicle

LOG = logging.getLogger(__name__)
PORT_OFFSETS = (0, 2, 3)
MAX_BUFFER = 1 << 20
RECV_BYTES = 65536
MAX_SLEEP_S = 0.2
BATCH_S = 0.002  # wall seconds: ticks this close together are done together


class SimClock:
    """Simulated seconds: ``speedup`` × monotonic wall seconds since construction."""

    def __init__(self, speedup: float, wall: Callable[[], float] = time.monotonic) -> None:
        if not speedup > 0:
            raise SimError(f"speedup must be > 0, not {speedup}")
        self.speedup = speedup
        self._wall = wall
        self._start = wall()

    def now(self) -> float:
        return (self._wall() - self._start) * self.speedup


@dataclass
class _Client:
    sock: socket.socket
    vehicle: int
    link: int
    out: bytearray = field(default_factory=bytearray)
    dropped: int = 0
    writing: bool = False


@dataclass
class _Listener:
    sock: socket.socket
    vehicle: int
    link: int


@dataclass
class _Periodic:
    period_s: float
    callback: Callable[[float], None]
    due: float


class SimServer:
    """Serves ``vehicles`` over TCP until :meth:`stop` is called."""

    def __init__(
        self,
        vehicles: list[SimVehicle],
        clock: SimClock,
        host: str = "127.0.0.1",
        command_log: CommandLog | None = None,
    ) -> None:
        """``command_log``: every command the vehicles are told is appended to it."""
        self.vehicles = vehicles
        self.command_log = command_log
        for vehicle in vehicles if command_log is not None else ():
            vehicle.journal = []
        self.clock = clock
        self.host = host
        self._selector = selectors.DefaultSelector()
        self._listeners: list[_Listener] = []
        self._clients: dict[tuple[int, int], _Client] = {}
        self._deadlines = [v.next_deadline() for v in vehicles]
        self._periodic: list[_Periodic] = []
        self._running = False

    # ---- setup ---------------------------------------------------------------------

    def bind(self, base_port: int) -> list[tuple[int, ...]]:
        """Open every listening socket; the ports of each vehicle, in link order."""
        try:
            for index in range(len(self.vehicles)):
                for link, offset in enumerate(PORT_OFFSETS):
                    port = base_port + 10 * index + offset if base_port else 0
                    self._listen(index, link, port)
        except OSError as exc:
            self.close()
            raise SimError(f"cannot listen on {self.host}: {exc.strerror or exc}") from exc
        return self.ports()

    def _listen(self, vehicle: int, link: int, port: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, port))
        sock.listen(4)
        sock.setblocking(False)
        listener = _Listener(sock, vehicle, link)
        self._listeners.append(listener)
        self._selector.register(sock, selectors.EVENT_READ, listener)

    def ports(self) -> list[tuple[int, ...]]:
        by_vehicle: dict[int, list[int]] = {}
        for lst in self._listeners:
            by_vehicle.setdefault(lst.vehicle, []).append(lst.sock.getsockname()[1])
        return [tuple(by_vehicle[i]) for i in sorted(by_vehicle)]

    def every(self, period_s: float, callback: Callable[[float], None]) -> None:
        """Call ``callback(sim_now)`` every ``period_s`` simulated seconds in the loop.

        The seam for in-process consumers of the simulation, e.g. a camera renderer
        reading ``vehicle.pose_at``; callbacks run on the loop and must be quick.
        """
        self._periodic.append(_Periodic(period_s, callback, self.clock.now() + period_s))

    # ---- loop ----------------------------------------------------------------------

    def stop(self) -> None:
        self._running = False

    def serve(self) -> None:
        """Run until :meth:`stop` (e.g. from a signal handler)."""
        self._running = True
        while self._running:
            self._select()
            self._tick_due()

    def _select(self) -> None:
        now = self.clock.now()
        nxt = min([*self._deadlines, *(p.due for p in self._periodic)], default=float("inf"))
        timeout = min(max((nxt - now) / self.clock.speedup, 0.0), MAX_SLEEP_S)
        for key, events in self._selector.select(timeout):
            owner = key.data
            if isinstance(owner, _Listener):
                self._accept(owner)
            elif isinstance(owner, _Client):
                if events & selectors.EVENT_READ:
                    self._read(owner)
                if events & selectors.EVENT_WRITE and self._clients.get(_key(owner)) is owner:
                    self._flush(owner)

    def _tick_due(self) -> None:
        horizon = self.clock.now() + BATCH_S * self.clock.speedup
        for index, deadline in enumerate(self._deadlines):
            if deadline <= horizon:
                self._guarded(index, None, lambda v: v.tick(horizon))
        for periodic in self._periodic:
            if periodic.due <= horizon:
                periodic.due = max(periodic.due + periodic.period_s, horizon)
                periodic.callback(horizon)

    def _guarded(
        self, index: int, client: _Client | None, call: Callable[[SimVehicle], list[Send]]
    ) -> None:
        """Run one vehicle call and route its output; a bug drops only ``client``."""
        vehicle = self.vehicles[index]
        try:
            sends = call(vehicle)
        except Exception:  # the isolation boundary: one client must not stop all
            LOG.exception("vehicle %d: internal error; dropping the client", vehicle.sysid)
            if client is not None:
                self._drop(client, "internal error")
            sends = []
        self._deadlines[index] = vehicle.next_deadline()
        if vehicle.journal and self.command_log is not None:
            self.command_log.record(vehicle.sysid, vehicle.journal)
            vehicle.journal.clear()
        touched: dict[int, _Client] = {}
        for send in sends:
            target = self._clients.get((index, send.link))
            if target is not None:
                self._queue(target, send.data)
                touched[send.link] = target
        for target in touched.values():
            if target.out and not target.writing:
                self._flush(target)

    # ---- sockets -------------------------------------------------------------------

    def _accept(self, listener: _Listener) -> None:
        try:
            sock, peer = listener.sock.accept()
        except OSError as exc:
            LOG.warning("accept failed: %s", exc)
            return
        key = (listener.vehicle, listener.link)
        if key in self._clients:
            LOG.warning(
                "vehicle %d link %d busy: refusing %s", listener.vehicle + 1, listener.link, peer
            )
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, listener.vehicle, listener.link)
        self._clients[key] = client
        self._selector.register(sock, selectors.EVENT_READ, client)
        LOG.info("vehicle %d link %d: client %s", listener.vehicle + 1, listener.link, peer)
        now = self.clock.now()
        self._guarded(client.vehicle, client, lambda v: v.connect(client.link, now))

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(client, str(exc))
            return
        if not data:
            self._drop(client, "closed by peer")
            return
        now = self.clock.now()
        self._guarded(client.vehicle, client, lambda v: v.handle_bytes(client.link, data, now))

    def _queue(self, client: _Client, data: bytes) -> None:
        if len(client.out) + len(data) > MAX_BUFFER:
            client.dropped += 1
            if client.dropped == 1:
                LOG.warning(
                    "vehicle %d link %d: client not reading; dropping output",
                    client.vehicle + 1,
                    client.link,
                )
            return
        client.out += data

    def _flush(self, client: _Client) -> None:
        try:
            sent = client.sock.send(client.out)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._drop(client, str(exc))
            return
        del client.out[:sent]
        if bool(client.out) != client.writing:
            client.writing = bool(client.out)
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.writing else 0)
            self._selector.modify(client.sock, events, client)

    def _drop(self, client: _Client, why: str) -> None:
        if self._clients.get(_key(client)) is not client:
            return
        LOG.info("vehicle %d link %d: client gone (%s)", client.vehicle + 1, client.link, why)
        del self._clients[_key(client)]
        self._selector.unregister(client.sock)
        client.sock.close()
        self.vehicles[client.vehicle].disconnect(client.link, self.clock.now())
        self._deadlines[client.vehicle] = self.vehicles[client.vehicle].next_deadline()

    def close(self) -> None:
        for client in list(self._clients.values()):
            self._drop(client, "server closing")
        for listener in self._listeners:
            self._selector.unregister(listener.sock)
            listener.sock.close()
        self._listeners.clear()
        self._selector.close()


def _key(client: _Client) -> tuple[int, int]:
    return (client.vehicle, client.link)


__all__ = ["LINKS", "PORT_OFFSETS", "SimClock", "SimServer"]
