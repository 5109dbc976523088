"""A probe: one benchmark agent process with its own zenoh session, driven by job lines.

``python -m vehicles.bench.probe NAME PROFILE_JSON`` opens a session for the profile
(``fabric.session.Profile`` fields as JSON), prints ``ready`` and then runs one job per
JSON line on stdin, answering each with one ``result {...}`` line (``quit`` ends it):

- ``floor``: bare puts on ``uav/<v>/data/bench/ping``, paced; the vehicle agent (with
  ``--trace-executed``) echoes its subscriber's receive time on ``.../vehicle/pong``;
- ``command``: ``set_servo`` through :class:`fabric.client.Client`, paced; publish and
  terminal-ack times (the executed times come from the vehicle agent's trace);
- ``thesis``: the same messages to the thesis-tcp baseline (:mod:`vehicles.bench.thesis`);
- ``flood``: as many commands as a window of ``window`` outstanding ones allows;
- ``telemetry``: count and time telemetry samples for ``seconds``.

Pacing: message ``i`` is published at ``start_at + phase + i / rate_hz`` (unix seconds),
like a vision client sending one command per frame. Times are ``time.time()``: every
process of a run is on one host, so they share the clock.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from typing import Any

import msgspec

from fabric import keys, messages, signing
from fabric.client import AckTimeoutError, Client, CommandHandle
from fabric.messages import Ack
from fabric.session import Profile, open_session
from vehicles.bench import thesis
from vehicles.bench.feed import TelemetryFeed

SERVO_CHANNEL = 9
ACK_WAIT_S = 5.0


def pace(start_at: float) -> None:
    delay = start_at - time.time()
    if delay > 0:
        time.sleep(delay)


def schedule(job: dict[str, Any]) -> list[float]:
    """When each message of ``job`` is due (unix seconds)."""
    base = float(job["start_at"]) + float(job.get("phase", 0.0))
    return [base + i / float(job["rate_hz"]) for i in range(int(job["messages"]))]


def settle(handles: list[CommandHandle], timeout_s: float = ACK_WAIT_S) -> None:
    """Wait until every handle has its terminal ack, or ``timeout_s`` in all."""
    deadline = time.monotonic() + timeout_s
    for handle in handles:
        with contextlib.suppress(AckTimeoutError):
            handle.wait(max(0.0, deadline - time.monotonic()))


def servo_args(i: int) -> dict[str, int]:
    return {"channel": SERVO_CHANNEL, "pwm": 1000 + i % 1000}


class Probe:
    def __init__(self, name: str, session: Any) -> None:
        self.name = name
        self.session = session
        self.client = Client(session, source=name)
        self._signed: Client | None = None

    def floor(self, job: dict[str, Any]) -> dict[str, Any]:
        key = keys.data(job["vehicle"], "bench", "ping")
        sent: dict[str, float] = {}
        for i, due in enumerate(schedule(job)):
            ident = f"{job['tag']}-{i}"
            pace(due)
            sent[ident] = time.time()
            self.session.put(key, messages.encode({"id": ident, "source": self.name}))
        return {"sent": sent}

    def _signing_client(self, key_hex: str) -> Client:
        """A second client that signs, under its own source name (the vehicle trusts it)."""
        if self._signed is None:
            name = f"{self.name}-signed"
            signer = signing.Signer(name, bytes.fromhex(key_hex))
            self._signed = Client(self.session, source=name, signer=signer)
        return self._signed

    def command(self, job: dict[str, Any]) -> dict[str, Any]:
        """``set_servo`` paced by ``schedule``; with ``key``, every other one signed (the
        odd ones, under the signing source): both kinds side by side in the same moments
        of the machine, their publish times in ``sent`` and ``signed_sent``."""
        signing_client = self._signing_client(job["key"]) if job.get("key") else None
        sent: dict[str, float] = {}
        signed_sent: dict[str, float] = {}
        acked: dict[str, float] = {}
        status: dict[str, str] = {}
        handles: list[CommandHandle] = []

        def on_done(ack: Ack) -> None:
            acked[ack.id] = time.time()
            status[ack.id] = ack.status

        for i, due in enumerate(schedule(job)):
            ident = f"{job['tag']}-{i}"
            signed = signing_client is not None and i % 2 == 1
            client = signing_client if signed and signing_client else self.client
            pace(due)
            (signed_sent if signed else sent)[ident] = time.time()
            handle = client.send(job["vehicle"], "set_servo", servo_args(i), id=ident)
            handle.add_done_callback(on_done)
            handles.append(handle)
        settle(handles)
        return {"sent": sent, "signed_sent": signed_sent, "acked": acked, "status": status}

    def thesis(self, job: dict[str, Any]) -> dict[str, Any]:
        host, port = job["addr"]
        with thesis.ThesisClient(host, int(port)) as conn:
            sent: dict[str, float] = {}
            for i, due in enumerate(schedule(job)):
                ident = f"{job['tag']}-{i}"
                pace(due)
                sent[ident] = time.time()
                conn.send("setServo", servo_args(i), ident)
            conn.wait(set(sent), ACK_WAIT_S)
            return {"sent": sent, "executed": dict(conn.executed), "acked": dict(conn.acked)}

    def flood(self, job: dict[str, Any]) -> dict[str, Any]:
        """``count`` commands, at most ``window`` unanswered at a time."""
        window = threading.BoundedSemaphore(int(job["window"]))
        counts: dict[str, int] = {}
        terminal: dict[str, int] = {}
        lock = threading.Lock()
        last = [0.0]

        def on_done(ack: Ack) -> None:
            with lock:
                counts[ack.status] = counts.get(ack.status, 0) + 1
                terminal[ack.id] = terminal.get(ack.id, 0) + 1
                last[0] = time.time()
            window.release()

        name, args = job["command"], job.get("args", {})
        pace(float(job["start_at"]))
        first = time.time()
        handles = []
        for i in range(int(job["count"])):
            window.acquire()
            handle = self.client.send(job["vehicle"], name, args, id=f"{job['tag']}-{i}")
            handle.add_done_callback(on_done)
            handles.append(handle)
        settle(handles)
        with lock:
            return {"first": first, "last": last[0], "statuses": dict(counts),
                    "sent": len(handles), "answered": len(terminal),
                    "doubled": sum(1 for n in terminal.values() if n > 1)}  # fmt: skip

    def telemetry(self, job: dict[str, Any]) -> dict[str, Any]:
        feed = TelemetryFeed(self.client, tuple(job["topics"]))
        try:
            time.sleep(float(job["warmup_s"]))
            feed.reset()
            time.sleep(float(job["seconds"]))
            return feed.report()
        finally:
            feed.close()


def serve(name: str, profile: Profile) -> None:
    with open_session(profile) as session:
        probe = Probe(name, session)
        print("ready", flush=True)
        for line in sys.stdin:
            job = json.loads(line)
            if job["op"] == "quit":
                break
            result = getattr(probe, job["op"])(job)
            print("result " + msgspec.json.encode(result).decode(), flush=True)
        probe.client.close()
        if probe._signed is not None:
            probe._signed.close()


def main(argv: list[str]) -> int:
    name, fields = argv[1], json.loads(argv[2])
    profile = Profile(mode=fields["mode"], connect=tuple(fields["connect"]),
                      multicast=bool(fields["multicast"]))  # fmt: skip
    with contextlib.suppress(KeyboardInterrupt):
        serve(name, profile)
    sys.stdout.flush()
    os._exit(0)  # zenoh's threads can hold a plain exit; the session is closed by now


if __name__ == "__main__":
    main(sys.argv)
