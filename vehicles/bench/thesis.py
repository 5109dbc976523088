"""The thesis' architecture rebuilt as a baseline: one TCP JSON server per vehicle.

Basso's Drone-Control framework ran, per vehicle, a TCP server that took JSON lines
``{"command": "setServo", "args": {...}}`` from vision clients: a receiving thread and a
FIFO queue per client, and an executing thread that decodes each message and sends the
MAVLink command to the flight controller. :class:`ThesisServer` is that design, faithful
in its threads and queues and without polling: every wait blocks on a queue or a socket.
It talks to the same simulated vehicle as the fabric (another of the ``uav sim`` ports)
and answers each message twice on the client's socket: ``{"id", "executed_at"}`` right
after the MAVLink message was written, ``{"id", "status", "at"}`` on its COMMAND_ACK.

``python -m vehicles.bench.thesis --autopilot tcp:HOST:PORT --system-id N`` serves one
vehicle and prints ``thesis-tcp listening HOST:PORT``.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import queue
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from fabric import messages, signals
from vehicles import mavlink as mav
from vehicles.agent.link import parse_endpoint


@dataclass
class _Conn:
    """One client: its socket, its FIFO queue of raw lines, and its reply lock."""

    sock: socket.socket
    fifo: queue.SimpleQueue[bytes] = field(default_factory=queue.SimpleQueue)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def reply(self, record: dict[str, Any]) -> None:
        data = json.dumps(record).encode() + b"\n"
        with self.lock, contextlib.suppress(OSError):
            self.sock.sendall(data)


class ThesisServer:
    """Per vehicle: accept thread, a receiving thread per client, one executing thread."""

    def __init__(self, autopilot: str, system_id: int, host: str = "127.0.0.1") -> None:
        ep = parse_endpoint(autopilot)
        self.target = system_id
        self.link = socket.create_connection((ep.host, ep.port))
        self.link.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.encoder = mav.Codec(system_id, mav.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.listener = socket.create_server((host, 0))
        self.clients: list[_Conn] = []
        self.ready = threading.Semaphore(0)  # one release per queued message, any client
        self.awaiting: deque[tuple[_Conn, str]] = deque()  # commands sent, ack not yet in
        self._rr = itertools.count()

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.listener.getsockname()[:2]
        return str(host), int(port)

    def start(self) -> None:
        for target in (self._accept, self._execute, self._read_link):
            threading.Thread(target=target, daemon=True).start()

    def _accept(self) -> None:
        while True:
            sock, _ = self.listener.accept()
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn = _Conn(sock)
            self.clients = [*self.clients, conn]
            threading.Thread(target=self._receive, args=(conn,), daemon=True).start()

    def _receive(self, conn: _Conn) -> None:
        """The client's receiving thread: lines into its FIFO queue."""
        with conn.sock, conn.sock.makefile("rb") as lines:
            for line in lines:
                conn.fifo.put(line)
                self.ready.release()
        self.clients = [c for c in self.clients if c is not conn]

    def _next(self) -> tuple[_Conn, bytes]:
        """Round-robin over the clients' FIFO queues for the next message."""
        while True:
            self.ready.acquire()
            clients = self.clients
            for _ in range(len(clients)):
                conn = clients[next(self._rr) % len(clients)]
                with contextlib.suppress(queue.Empty):
                    return conn, conn.fifo.get_nowait()
            # the message was a departed client's: wait for the next one

    def _execute(self) -> None:
        """The executing thread: decode, send the MAVLink command, report."""
        while True:
            conn, line = self._next()
            try:
                msg = json.loads(line)
                name = messages.canonical_command(str(msg["command"]))
                ident, args = str(msg.get("id", "")), dict(msg.get("args", {}))
                frame = self._encode(name, args)
            except (ValueError, KeyError, TypeError) as exc:
                conn.reply({"id": "", "status": "rejected", "detail": str(exc)})
                continue
            self.awaiting.append((conn, ident))
            self.link.sendall(frame)
            conn.reply({"id": ident, "executed_at": time.time()})

    def _encode(self, name: str, args: dict[str, Any]) -> bytes:
        if name != "set_servo":
            raise ValueError(f"the baseline knows setServo only, not {name!r}")
        return self.encoder.pack(
            "COMMAND_LONG", target_system=self.target, target_component=1,
            command=mav.MavCmd.DO_SET_SERVO, param1=float(args["channel"]),
            param2=float(args["pwm"]),
        )  # fmt: skip

    def _read_link(self) -> None:
        parser = mav.Codec(self.target, mav.MAV_COMP_ID_ONBOARD_COMPUTER)
        while data := self.link.recv(65536):
            for msg in parser.parse(data):
                if msg.get_type() == "COMMAND_ACK" and msg.command == mav.MavCmd.DO_SET_SERVO:
                    with contextlib.suppress(IndexError):
                        conn, ident = self.awaiting.popleft()
                        ok = msg.result == mav.MavResult.ACCEPTED
                        conn.reply({"id": ident, "status": "done" if ok else "failed",
                                    "at": time.time()})  # fmt: skip


class ThesisClient:
    """A vision client of the baseline: JSON lines out, a thread reading the answers."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.create_connection((host, port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.executed: dict[str, float] = {}
        self.acked: dict[str, float] = {}
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def send(self, command: str, args: dict[str, Any], ident: str) -> None:
        line = json.dumps({"command": command, "args": args, "id": ident})
        self.sock.sendall(line.encode() + b"\n")

    def _read(self) -> None:
        with contextlib.suppress(OSError), self.sock.makefile("rb") as lines:
            for line in lines:
                at = time.time()
                record = json.loads(line)
                with self._changed:
                    if "executed_at" in record:
                        self.executed[record["id"]] = float(record["executed_at"])
                    elif record.get("status") == "done":
                        self.acked[record["id"]] = at
                    self._changed.notify_all()

    def wait(self, ids: set[str], timeout_s: float) -> None:
        """Until every id in ``ids`` is acked, or ``timeout_s``."""
        with self._changed:
            self._changed.wait_for(lambda: ids <= self.acked.keys(), timeout_s)

    def __enter__(self) -> ThesisClient:
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        self.sock.close()
        self._reader.join(timeout=2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles.bench.thesis")
    parser.add_argument("--autopilot", required=True, help="tcp:HOST:PORT of the vehicle")
    parser.add_argument("--system-id", type=int, default=1)
    args = parser.parse_args(argv)
    server = ThesisServer(args.autopilot, args.system_id)
    server.start()
    host, port = server.address
    print(f"thesis-tcp listening {host}:{port}", flush=True)
    signals.wait(signals.stop_on_signals())
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
