"""The vision host's agent of a network test: it commands every vehicle and keeps a journal.

``python -m vehicles.bench.commander --vehicles 1,2 --journal FILE [session flags]`` sends
``set_servo`` to each vehicle at ``--rate-hz`` through :class:`fabric.client.Client` (so
with its re-sends), each with a TTL and a (channel, pwm) no other command of the run has,
so that the simulator's command log (``vehicles.sim.journal``) tells how many times each
was executed. Its journal (JSON lines) has, per command, ``sent`` (vehicle, id, channel,
pwm), ``end`` (the handle's terminal ack: status, detail, ``local`` when the client
reported it expired unanswered, times sent) and ``raw``: every terminal ack that arrived
on the source's ack key, so a vehicle answering one command with two different terminal
acks would show (the same ack sent again to a re-send is one). Lines on stdin:
``burst VEHICLE N HZ`` sends N more to one vehicle, paced; ``pause``/``resume`` the
steady rate; ``quit``. It declares ``agents/<name>/alive`` as every agent does.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import sys
import threading
import time
from collections.abc import Callable

import zenoh

from fabric import discovery, keys, messages, session
from fabric.client import Client, CommandHandle
from fabric.errors import DecodeError
from fabric.messages import Ack
from vehicles.bench.journal import Journal, serve

SERVO_CHANNELS = range(10, 17)  # not the sprayer's (9): a command's (channel, pwm) is unique
PWM = range(500, 2501)


def servo_target(n: int) -> tuple[int, int]:
    """The (channel, pwm) of a vehicle's ``n``-th command (unique up to 7 x 2001)."""
    return SERVO_CHANNELS[(n // len(PWM)) % len(SERVO_CHANNELS)], PWM[n % len(PWM)]


class Commander:
    def __init__(
        self, zs: zenoh.Session, args: argparse.Namespace, journal: Journal, stop: threading.Event
    ) -> None:
        self.client = Client(zs, args.name)
        self.journal = journal
        self.ttl_s = args.ttl
        self.vehicles = args.vehicles
        self._counts = {v: itertools.count() for v in self.vehicles}
        self._lock = threading.Lock()
        self.running = threading.Event()
        self.running.set()
        self.stop = stop
        self._raw = zs.declare_subscriber(keys.ack(keys.ALL, args.name), self._on_raw)

    def send(self, vehicle: str) -> CommandHandle:
        with self._lock:
            channel, pwm = servo_target(next(self._counts[vehicle]))
        handle = self.client.send(vehicle, "set_servo", {"channel": channel, "pwm": pwm},
                                  ttl_s=self.ttl_s)  # fmt: skip
        self.journal.write(e="sent", v=vehicle, id=handle.id, ch=channel, pwm=pwm)
        handle.add_done_callback(functools.partial(self._ended, handle))
        return handle

    def _ended(self, handle: CommandHandle, ack: Ack) -> None:
        self.journal.write(e="end", v=handle.vehicle, id=handle.id, status=ack.status,
                           detail=ack.detail, local=handle.unanswered,
                           sends=handle.sends)  # fmt: skip

    def _on_raw(self, sample: zenoh.Sample) -> None:
        try:
            ack = messages.decode(sample.payload.to_bytes(), Ack)
        except DecodeError:
            return
        if ack.terminal:
            self.journal.write(e="raw", v=ack.vehicle, id=ack.id, status=ack.status,
                               ack_at=ack.at)  # fmt: skip

    def steady(self, rate_hz: float) -> None:
        """Commands to every vehicle at ``rate_hz`` each, while running, until stopped."""
        period = 1.0 / rate_hz
        due = time.monotonic()
        while not self.stop.is_set():
            if self.running.is_set():
                for vehicle in self.vehicles:
                    self.send(vehicle)
            due += period
            self.stop.wait(max(0.0, due - time.monotonic()))

    def burst(self, vehicle: str, count: int, rate_hz: float) -> None:
        for _ in range(count):
            if self.stop.is_set():
                return
            self.send(vehicle)
            self.stop.wait(1.0 / rate_hz)
        print(f"burst done {vehicle} {count}", flush=True)


def _stdin(commander: Commander) -> None:
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            break
        if words[0] == "pause":
            commander.running.clear()
        elif words[0] == "resume":
            commander.running.set()
        elif words[0] == "burst" and len(words) == 4:
            args = (words[1], int(words[2]), float(words[3]))
            threading.Thread(target=commander.burst, args=args, daemon=True).start()
        else:
            print(f"commander: unknown line {line.strip()!r}", file=sys.stderr, flush=True)
        print(f"ok {words[0]}", flush=True)
    commander.stop.set()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles.bench.commander")
    parser.add_argument("--vehicles", type=lambda t: t.split(","), required=True)
    parser.add_argument("--journal", required=True)
    parser.add_argument("--rate-hz", type=float, default=2.0, help="per vehicle (0: bursts only)")
    parser.add_argument("--ttl", type=float, default=10.0)
    parser.add_argument("--name", default="vision")
    session.add_arguments(parser)
    args = parser.parse_args(argv)

    def body(zs: zenoh.Session, journal: Journal, stop: threading.Event) -> Callable[[], None]:
        token = discovery.declare_agent(zs, args.name)
        commander = Commander(zs, args, journal, stop)
        if args.rate_hz > 0:
            threading.Thread(target=commander.steady, args=(args.rate_hz,), daemon=True).start()
        print(f"commander ready: {args.name} commands {','.join(args.vehicles)}", flush=True)
        threading.Thread(target=_stdin, args=(commander,), daemon=True).start()

        def cleanup() -> None:
            commander.client.close()
            token.undeclare()

        return cleanup

    return serve("commander", args, body)


if __name__ == "__main__":
    sys.exit(main())
