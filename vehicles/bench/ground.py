"""The ground station of a network test: what the operator sees, as a journal.

``python -m vehicles.bench.ground --journal FILE [session flags]`` follows every vehicle's
position and status telemetry, the NDVI readings published (each one is stored before it
is published) and liveliness, and writes JSON lines: ``gap`` (a vehicle's position
samples stopped for more than ``GAP_S`` and came back: from, to), ``seen`` (a vehicle's
position is flowing, at most every ``SEEN_S``), ``status`` (mode, armed, landed, link,
controller changed), ``reading`` (vehicle, seq) and ``alive`` (a token came or went).
Times are ``time.time()``: the hosts of a test share one clock. Lines on stdin, ``send
VEHICLE NAME JSON`` (as source ``--name``, with a TTL of 10 s), answer ``ack VEHICLE NAME
STATUS DETAIL``: the operator's own commands (an RTL, a mission start).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fabric import keys, messages, session
from fabric.client import Client
from fabric.discovery import Directory
from fabric.errors import DecodeError, FabricError
from fabric.messages import NdviReading, Status, Telemetry
from vehicles.bench.journal import Journal, serve

GAP_S = 0.5  # position comes at 10 Hz: a silence this long is a gap
SEEN_S = 0.5
ORDER_TTL_S = 10.0


class Ground:
    def __init__(self, zs: zenoh.Session, name: str, journal: Journal) -> None:
        self.journal = journal
        self.client = Client(zs, name)
        self._last: dict[str, float] = {}
        self._seen: dict[str, float] = {}
        self._status: dict[str, tuple[Any, ...]] = {}
        self._lock = threading.Lock()
        self.client.subscribe_telemetry(keys.ALL, "position", self._on_position)
        self.client.subscribe_telemetry(keys.ALL, "status", self._on_status)
        self._readings = zs.declare_subscriber(keys.data(keys.ALL, "ndvi", "reading"),
                                               self._on_reading)  # fmt: skip
        self.directory = Directory(zs, self._on_alive)

    def _on_position(self, vehicle: str, _topic: str, _sample: Telemetry) -> None:
        now = time.time()
        with self._lock:
            last = self._last.get(vehicle)
            self._last[vehicle] = now
            gap = last is not None and now - last > GAP_S
            seen = now - self._seen.get(vehicle, 0.0) >= SEEN_S
            if seen:
                self._seen[vehicle] = now
        if gap:
            self.journal.write(e="gap", v=vehicle, start=last, end=now)
        if seen:
            self.journal.write(e="seen", v=vehicle)

    def _on_status(self, vehicle: str, _topic: str, sample: Telemetry) -> None:
        if not isinstance(sample, Status):
            return
        key = (sample.mode, sample.armed, sample.landed, sample.link, sample.controller)
        with self._lock:
            changed = self._status.get(vehicle) != key
            self._status[vehicle] = key
        if changed:
            self.journal.write(e="status", v=vehicle, mode=sample.mode, armed=sample.armed,
                               landed=sample.landed, link=sample.link,
                               controller=sample.controller)  # fmt: skip

    def _on_reading(self, sample: zenoh.Sample) -> None:
        try:
            reading = messages.decode(sample.payload.to_bytes(), NdviReading)
        except DecodeError:
            return
        self.journal.write(e="reading", v=reading.vehicle, seq=reading.seq)

    def _on_alive(self, kind: str, name: str, online: bool) -> None:
        self.journal.write(e="alive", kind=kind, name=name, online=online)

    def order(self, vehicle: str, name: str, args: dict[str, Any]) -> None:
        """Send it; its terminal ack is printed when it comes (an RTL's, once landed)."""
        handle = self.client.send(vehicle, name, args, ttl_s=ORDER_TTL_S)
        handle.add_done_callback(
            lambda ack: print(f"ack {vehicle} {name} {ack.status} {ack.detail}", flush=True)
        )


def _stdin(ground: Ground, stop: threading.Event) -> None:
    for line in sys.stdin:
        words = line.split(maxsplit=3)
        if words[:1] == ["quit"]:
            break
        if len(words) < 3 or words[0] != "send":
            print(f"ground: unknown line {line.strip()!r}", flush=True)
            continue
        try:
            ground.order(words[1], words[2], json.loads(words[3]) if len(words) > 3 else {})
        except (FabricError, ValueError) as exc:
            print(f"ack {words[1]} {words[2]} error {exc}", flush=True)
    stop.set()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles.bench.ground")
    parser.add_argument("--journal", required=True)
    parser.add_argument("--name", default="ground")
    session.add_arguments(parser)
    args = parser.parse_args(argv)

    def body(zs: zenoh.Session, journal: Journal, stop: threading.Event) -> Callable[[], None]:
        ground = Ground(zs, args.name, journal)
        print("ground ready", flush=True)
        threading.Thread(target=_stdin, args=(ground, stop), daemon=True).start()

        def cleanup() -> None:
            ground.directory.close()
            ground.client.close()

        return cleanup

    return serve("ground", args, body)


if __name__ == "__main__":
    sys.exit(main())
