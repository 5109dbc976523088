"""Ground-station ports: the sockets around :class:`vehicles.agent.router.Router`.

``--gcs`` endpoints (repeatable), as mavlink-router spells them:

- ``udpout:HOST:PORT`` — send to a ground station there (QGroundControl listens on 14550);
- ``udp:HOST:PORT`` — listen there and reply to whoever sent last;
- ``tcp:HOST:PORT`` — listen there; every client that connects is a link of its own.

Each socket (each TCP client) is one link of the router; the autopilot is link 0. Reads
and writes never block: a TCP client that falls ``MAX_PENDING_BYTES`` behind is dropped,
a UDP datagram the socket has no room for is lost (as on a radio), and a ground station
that is not there (ICMP refused on ``udpout``) is retried with every frame. Only the
loop thread calls into a :class:`GcsPorts`.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import socket
from collections.abc import Callable
from typing import Any, Protocol

from vehicles import mavlink as mav
from vehicles.agent.link import (
    Endpoint,
    LinkClosedError,
    LinkError,
    UdpTransport,
    _Outgoing,
    parse_endpoint,
)
from vehicles.agent.router import AUTOPILOT, Router

log = logging.getLogger(__name__)


class Port(Protocol):
    def fileno(self) -> int: ...
    def read(self) -> bytes: ...
    def write(self, data: bytes) -> None: ...
    def flush(self) -> None: ...
    @property
    def pending(self) -> int: ...
    def close(self) -> None: ...


def parse_gcs(text: str) -> Endpoint:
    """A ``--gcs`` endpoint (``udpout:``, ``udp:`` or ``tcp:`` HOST:PORT)."""
    try:
        ep = parse_endpoint(text)
    except LinkError:
        ep = None
    if ep is None or ep.kind == "serial":
        raise LinkError(
            f"bad ground-station endpoint {text!r}: expected udpout:HOST:PORT (send to a "
            "GCS), udp:HOST:PORT (listen) or tcp:HOST:PORT (listen)"
        )
    return ep


class _UdpGcs(UdpTransport):
    """A UDP ground station: an absent one (ICMP refused) is no reason to drop it."""

    def read(self) -> bytes:
        try:
            return super().read()
        except LinkClosedError:
            return b""

    def write(self, data: bytes) -> None:
        with contextlib.suppress(LinkClosedError):
            super().write(data)


class _TcpClient:
    """One accepted ground station on a ``tcp:`` listening port."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._out = _Outgoing(sock.send)

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> bytes:
        try:
            data = self.sock.recv(65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise LinkClosedError(str(exc)) from None
        if not data:
            raise LinkClosedError("the ground station closed the connection")
        return data

    def write(self, data: bytes) -> None:
        self._out.write(data)

    def flush(self) -> None:
        self._out.flush()

    @property
    def pending(self) -> int:
        return self._out.pending

    def close(self) -> None:
        self.sock.close()


class GcsPorts:
    """Every ground-station link of one vehicle agent and the router between them."""

    def __init__(self, specs: list[str]) -> None:
        self.router = Router()
        self.router.add(AUTOPILOT)
        self._ids = itertools.count(1)
        self.ports: dict[int, Port] = {}
        self.codecs: dict[int, mav.Codec] = {}
        self.servers: list[socket.socket] = []
        endpoints = [parse_gcs(s) for s in specs]
        try:
            for ep in endpoints:
                self._open(ep)
        except OSError as exc:
            self.close()
            raise LinkError(f"cannot open ground-station port {ep}: {exc}") from None

    def _open(self, ep: Endpoint) -> None:
        if ep.kind == "tcp":
            server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.bind((ep.host, ep.port))
            server.listen(8)
            server.setblocking(False)
            self.servers.append(server)
        else:
            try:
                self.add(_UdpGcs(ep))
            except LinkError as exc:
                raise OSError(str(exc)) from None
        log.info("ground stations: %s", ep)

    def add(self, port: Port) -> int:
        link = next(self._ids)
        self.ports[link] = port
        self.codecs[link] = mav.Codec(0, 0)
        self.router.add(link)
        return link

    def _drop(self, link: int, reason: str) -> None:
        port = self.ports.pop(link, None)
        if port is not None:
            log.info("ground station on link %d left: %s", link, reason)
            port.close()
        self.codecs.pop(link, None)
        self.router.remove(link)

    # --- the loop's select() ----------------------------------------------------------

    def fds(self) -> list[Any]:
        return [*self.servers, *self.ports.values()]

    def writable(self) -> list[Any]:
        return [p for p in self.ports.values() if p.pending]

    def serve(
        self, readable: list[Any], writable: list[Any], to_autopilot: Callable[[bytes], None]
    ) -> list[Any]:
        """Accept, flush and read what ``select`` found ready; what the ground stations
        sent the autopilot goes to ``to_autopilot`` (raw frames); returns the messages
        they sent (for the core to see who takes control)."""
        for server in self.servers:
            if server in readable:
                self._accept(server)
        for link, port in list(self.ports.items()):
            if port in writable:
                self._guard(link, port.flush)
        heard: list[Any] = []
        for link, port in list(self.ports.items()):
            if port not in readable:
                continue
            try:
                data = port.read()
            except LinkClosedError as exc:
                self._drop(link, str(exc))
                continue
            heard += self.feed(link, data, to_autopilot)
        return heard

    def feed(self, link: int, data: bytes, to_autopilot: Callable[[bytes], None]) -> list[Any]:
        """Bytes a ground station sent on ``link``: routed; the messages returned."""
        msgs = self.codecs[link].parse(data) if data else []
        for dest, frame in self.router.route(link, msgs):
            if dest == AUTOPILOT:
                to_autopilot(frame)
            else:
                self._send(dest, frame)
        return msgs

    def from_autopilot(self, msgs: list[Any]) -> None:
        """The autopilot's messages (parsed by the agent's own codec), to the stations."""
        for dest, frame in self.router.route(AUTOPILOT, msgs):
            self._send(dest, frame)

    def _send(self, link: int, frame: bytes) -> None:
        port = self.ports.get(link)
        if port is not None:
            self._guard(link, lambda: port.write(frame))

    def _guard(self, link: int, action: Callable[[], None]) -> None:
        try:
            action()
        except LinkClosedError as exc:
            self._drop(link, str(exc))

    def _accept(self, server: socket.socket) -> None:
        try:
            sock, addr = server.accept()
        except (BlockingIOError, ConnectionAbortedError):
            return
        link = self.add(_TcpClient(sock))
        log.info("ground station %s:%d connected (link %d)", *addr[:2], link)

    def close(self) -> None:
        for link in list(self.ports):
            self._drop(link, "closing")
        for server in self.servers:
            server.close()
        self.servers.clear()
