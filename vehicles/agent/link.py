"""Transports to the autopilot: serial, TCP and UDP byte pipes for the MAVLink codec.

Endpoints, as the vehicle agent's ``--autopilot`` takes them (mavutil's spelling):

- ``serial:/dev/ttyACM0:57600`` — a flight controller on USB or a telemetry UART
  (raw mode through termios; no pyserial needed);
- ``tcp:HOST:PORT`` — ArduPilot SITL (5760 + 10·i) or ``uav sim``; one client per port;
- ``udp:HOST:PORT`` — listen there (SITL/MAVProxy ``--out udp:HOST:PORT`` sends to us),
  replying to whoever sent last; ``udpout:HOST:PORT`` sends there first.

A :class:`Transport` is non-blocking: ``fileno()`` for ``select``, ``read()`` returns
what is there (``b""`` when nothing) and raises :class:`LinkClosedError` when the other end
went away. ``write()`` never blocks: one system call hands the bytes to the kernel (all of
them, as a rule: a MAVLink frame is tens of bytes), and what the link does not take at
once (a full serial or socket buffer) is kept, in order, for ``flush()`` when ``select``
finds the link writable again (``pending`` says how much); more than
``MAX_PENDING_BYTES`` waiting, or any error, is :class:`LinkClosedError`.
"""

from __future__ import annotations

import os
import socket
import termios
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

BAUDS = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400,
                                                460800, 500000, 921600, 1500000)
         if hasattr(termios, f"B{b}")}  # fmt: skip
MAX_PENDING_BYTES = 64 * 1024  # 11 s of a 57600-baud radio: a link that far behind is dead


class LinkError(Exception):
    """A link that cannot be opened or an endpoint that does not parse."""


class LinkClosedError(LinkError):
    """The link went away (EOF, reset, unplugged)."""


@dataclass(frozen=True)
class Endpoint:
    kind: str  # serial | tcp | udp | udpout
    host: str  # device path for serial
    port: int  # baud rate for serial

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    proto, slash, address = text.partition("/")
    if slash and proto in ("tcp", "udp", "serial") and ":" in address:
        raise LinkError(
            f"bad autopilot endpoint {text!r}: did you mean {proto}:{address}? (MAVLink "
            "links are spelled KIND:HOST:PORT; PROTOCOL/HOST:PORT is for zenoh's --connect)"
        )
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("serial", "tcp", "udp", "udpin", "udpout") or not host or not port.isdigit():
        raise LinkError(
            f"bad autopilot endpoint {text!r}: expected serial:/dev/ttyACM0:57600, "
            "tcp:HOST:PORT, udp:HOST:PORT or udpout:HOST:PORT"
        )
    if kind == "serial" and int(port) not in BAUDS:
        raise LinkError(f"unsupported baud rate {port}; one of {sorted(BAUDS)}")
    return Endpoint("udp" if kind == "udpin" else kind, host, int(port))


class Transport(Protocol):
    def fileno(self) -> int: ...
    def read(self) -> bytes: ...
    def write(self, data: bytes) -> None: ...
    def flush(self) -> None: ...
    @property
    def pending(self) -> int: ...
    def close(self) -> None: ...


class _Outgoing:
    """The write side of a non-blocking stream: one ``send`` call per write when the
    link takes it all; otherwise the rest waits here, in order, for ``flush``."""

    def __init__(self, send: Callable[[bytes | bytearray], int]) -> None:
        self._send = send
        self._rest = bytearray()

    def write(self, data: bytes) -> None:
        if self._rest:
            self._keep(data)
            self.flush()
            return
        sent = self._attempt(data)
        if sent < len(data):
            self._keep(data[sent:])

    def flush(self) -> None:
        while self._rest:
            sent = self._attempt(self._rest)
            if not sent:
                return
            del self._rest[:sent]

    def _attempt(self, data: bytes | bytearray) -> int:
        try:
            return self._send(data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise LinkClosedError(str(exc)) from None

    def _keep(self, data: bytes) -> None:
        if len(self._rest) + len(data) > MAX_PENDING_BYTES:
            raise LinkClosedError(f"more than {MAX_PENDING_BYTES} bytes the link did not take")
        self._rest += data

    @property
    def pending(self) -> int:
        return len(self._rest)


class _Stream:
    """What the stream transports share: their writes go through an :class:`_Outgoing`."""

    _out: _Outgoing

    def write(self, data: bytes) -> None:
        self._out.write(data)

    def flush(self) -> None:
        self._out.flush()

    @property
    def pending(self) -> int:
        return self._out.pending


class TcpTransport(_Stream):
    def __init__(self, ep: Endpoint, timeout_s: float = 3.0) -> None:
        try:
            self.sock = socket.create_connection((ep.host, ep.port), timeout=timeout_s)
        except OSError as exc:
            raise LinkError(f"cannot connect to {ep}: {exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self._out = _Outgoing(self.sock.send)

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
            raise LinkClosedError("connection closed by the autopilot")
        return data

    def close(self) -> None:
        self.sock.close()


class UdpTransport:
    def __init__(self, ep: Endpoint) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer: tuple[str, int] | None = None
        try:
            if ep.kind == "udpout":
                self.peer = (ep.host, ep.port)
            else:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((ep.host, ep.port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot open {ep}: {exc}") from None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> bytes:
        try:
            data, addr = self.sock.recvfrom(65536)
        except BlockingIOError:
            return b""
        except OSError as exc:  # e.g. ICMP port unreachable for udpout
            raise LinkClosedError(str(exc)) from None
        self.peer = addr
        return data

    def write(self, data: bytes) -> None:
        if self.peer is None:
            return  # nobody has spoken to us yet
        try:
            self.sock.sendto(data, self.peer)
        except BlockingIOError:
            pass  # a datagram the socket has no room for is lost, as on the radio
        except OSError as exc:
            raise LinkClosedError(str(exc)) from None

    def flush(self) -> None:
        """Datagrams are sent whole or not at all: nothing ever waits."""

    @property
    def pending(self) -> int:
        return 0

    def close(self) -> None:
        self.sock.close()


class SerialTransport(_Stream):
    def __init__(self, ep: Endpoint) -> None:
        try:
            self.fd = os.open(ep.host, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            hint = " (is the user in the dialout group?)" if exc.errno == 13 else ""
            raise LinkError(f"cannot open {ep.host}: {exc.strerror}{hint}") from None
        try:
            attrs = termios.tcgetattr(self.fd)
            attrs[0] = 0  # iflag: raw
            attrs[1] = 0  # oflag
            attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL  # cflag
            attrs[3] = 0  # lflag: no echo, no canonical mode
            attrs[4] = attrs[5] = BAUDS[ep.port]
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(self.fd)
            raise LinkError(f"{ep.host} is not a serial port: {exc}") from None
        self._out = _Outgoing(lambda data: os.write(self.fd, data))

    def fileno(self) -> int:
        return self.fd

    def read(self) -> bytes:
        try:
            return os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise LinkClosedError(str(exc)) from None

    def close(self) -> None:
        os.close(self.fd)


def open_transport(ep: Endpoint) -> Transport:
    if ep.kind == "tcp":
        return TcpTransport(ep)
    if ep.kind == "serial":
        return SerialTransport(ep)
    return UdpTransport(ep)
