"""`uav send ID|'*' COMMAND [key=value ...]`: publish one command, tell its progress, print its
terminal ack.

Before it sends, it asks who is online (liveliness): a vehicle that is not fails at once,
naming those that are. While it waits it tells each status change (``queued``,
``executing``) and, for the commands that fly somewhere, the altitude and the distance to
go from the vehicle's telemetry (:mod:`fabric.progress`): on a terminal one line redrawn in
place, in a pipe a line every ``EVERY_S``. Its default timeout fits the command
(:mod:`fabric.timeouts`: the vehicle's own limit for it, ArduCopter's speeds for an RTL);
a vehicle that goes offline meanwhile ends the wait for it at once.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from typing import Any, TextIO

import msgspec

from fabric import discovery, keys, messages, session, timeouts
from fabric.client import Client, CommandHandle
from fabric.errors import FabricError
from fabric.messages import Ack, Telemetry
from fabric.progress import MOTION, Progress

EVERY_S = 5.0  # a progress line this often when stderr is not a terminal
TICK_S = 0.25  # how often the wait looks at the acks and redraws
EXIT_OFFLINE = 3


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "send", help="send one command to a vehicle (or '*': every vehicle online)"
    )
    parser.add_argument("vehicle", help="vehicle id, or '*' for the fleet")
    parser.add_argument("command", help="command name, e.g. takeoff (thesis names accepted)")
    parser.add_argument("args", nargs="*", metavar="key=value", help="arguments")
    parser.add_argument(
        "--wait",
        action="store_true",
        help="wait for the terminal ack (the default; kept for scripts)",
    )
    parser.add_argument("--no-wait", action="store_true", help="publish and exit")
    parser.add_argument(
        "--timeout", type=float, default=None,
        help="ack timeout, s (default: what the command needs, e.g. an RTL from where it is)",
    )  # fmt: skip
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress, only the ack")
    parser.add_argument("--json", action="store_true", help="print acks as JSON lines")
    parser.add_argument(
        "--source",
        help="source name (default: operator when signing with a key, else cli; the name "
        "operator is kept for a signed ground station)",
    )
    parser.add_argument("--priority", type=int, default=100, help="motion priority (0-255)")
    parser.add_argument("--ttl", type=float, default=None, help="expire if not run within, s")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def parse_value(text: str) -> Any:
    """Numbers and booleans when they look like them; JSON lists/objects; else the string."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none"):
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    if text[:1] in "[{":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            pass
    return text


def parse_args_list(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise FabricError(f"argument {item!r} is not key=value")
        out[key] = parse_value(value)
    return out


Outcome = Ack | str | None  # the terminal ack; why the wait ended without one; timed out


def _line(vehicle: str, ack: Outcome, as_json: bool, timeout: float) -> str:
    if as_json:
        if isinstance(ack, str):
            body: dict[str, Any] = {"status": "offline", "detail": ack}
        else:
            body = msgspec.to_builtins(ack) if ack is not None else {"status": "timeout"}
        return json.dumps({"vehicle": vehicle, **body})
    if isinstance(ack, str):
        return f"{vehicle}: {ack}"
    if ack is None:
        return f"{vehicle}: timeout: no terminal ack within {timeout:g} s"
    result = f" {json.dumps(ack.result)}" if ack.result else ""
    said = messages.printable(ack.detail, 400) if ack.detail else "-"
    command, cid = messages.printable(ack.command, 64), messages.printable(ack.id, 64)
    return f"{vehicle}: {ack.status} {command} {cid}: {said}{result}"


def run(args: argparse.Namespace) -> int:
    if args.vehicle != keys.ALL:
        keys.validate_id(args.vehicle)
    name = messages.canonical_command(args.command)
    keys.validate_name(name, "command name")
    cmd_args = parse_args_list(args.args)
    profile = session.profile_from_args(args)
    settle = discovery.PEER_SETTLE_S if profile.mode == "peer" else 0.0
    with session.open_session(profile) as zs:
        try:
            online = discovery.require_online(zs, args.vehicle, settle_s=settle)
        except discovery.NotOnlineError as exc:
            print(f"uav: error: {exc}", file=sys.stderr)
            return EXIT_OFFLINE
        source = args.source or ("operator" if session.sign_key_path(args) else "cli")
        client = Client(zs, source, priority=args.priority,
                        signer=session.signer_from_args(args, source))  # fmt: skip
        try:
            acks, waited = _send(zs, client, name, cmd_args, args, online)
        finally:
            client.close()
    for vehicle, ack in acks.items():
        done = isinstance(ack, Ack) and ack.status == "done"
        print(
            _line(vehicle, ack, args.json, waited.get(vehicle, 0.0)),
            file=sys.stdout if done or args.json else sys.stderr,
        )
    return 0 if all(isinstance(a, Ack) and a.status == "done" for a in acks.values()) else 1


def _send(
    zs: Any, client: Client, name: str, cmd_args: dict[str, Any], args: argparse.Namespace,
    online: list[str],
) -> tuple[dict[str, Outcome], dict[str, float]]:  # fmt: skip
    """Send, then wait: (outcome per vehicle, the timeout each was given)."""
    targets = online if args.vehicle == keys.ALL else [args.vehicle]
    shows = not (args.quiet or args.json or args.no_wait)
    wait = Wait(name, cmd_args, targets, Reporter(sys.stderr) if shows else None)
    directory = discovery.Directory(zs, wait.on_presence)  # before the put: no loss unseen
    if shows and name in MOTION:
        client.subscribe_telemetry(args.vehicle, keys.ALL, wait.on_telemetry)
    if args.vehicle == keys.ALL:
        handles = client.send_fleet(name, cmd_args, vehicles=targets, ttl_s=args.ttl).handles
    else:
        handles = {args.vehicle: client.send(args.vehicle, name, cmd_args, ttl_s=args.ttl)}
    try:
        if args.no_wait:
            return {}, {}
        states = client.states(args.vehicle, timeout_s=2.0)  # for the timeouts and progress
        limits = {v: args.timeout or timeouts.timeout_s(name, cmd_args, states.get(v))
                  for v in handles}  # fmt: skip
        wait.seed(states)
        return wait.until_done(handles, limits), limits
    finally:
        directory.close()


class Reporter:
    """Progress on ``stream``: a line redrawn in place on a terminal, else lines now and
    then."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.live = stream.isatty()
        self._drawn = False
        self._last: dict[str, tuple[float, str]] = {}

    def say(self, line: str) -> None:
        self._clear()
        print(line, file=self.stream, flush=True)

    def show(self, lines: list[str], now: float) -> None:
        if self.live:
            text = " | ".join(lines)
            if text:  # within the width: a wrapped line could not be redrawn in place
                self.stream.write("\r\x1b[K" + text[: self._width() - 1])
                self.stream.flush()
                self._drawn = True
            return
        for line in lines:
            vehicle = line.partition(":")[0]
            at, said = self._last.get(vehicle, (-EVERY_S, ""))
            if now - at >= EVERY_S and line != said:
                self._last[vehicle] = (now, line)
                print(line, file=self.stream, flush=True)

    def close(self) -> None:
        self._clear()

    def _width(self) -> int:
        try:
            return os.get_terminal_size(self.stream.fileno()).columns
        except (OSError, ValueError):  # not a terminal after all (a test's stream)
            return 200

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r\x1b[K")
            self._drawn = False


@dataclass
class Wait:
    """The wait for the terminal acks of one command on ``vehicles``; zenoh's threads
    feed ``events``, the waiting thread alone touches the progress."""

    name: str
    args: dict[str, Any]
    vehicles: list[str]
    reporter: Reporter | None
    events: queue.SimpleQueue[tuple[str, str, Any]] = field(default_factory=queue.SimpleQueue)
    progress: dict[str, Progress] = field(default_factory=dict)
    seen: dict[str, int] = field(default_factory=dict)  # acks of each handle told so far

    def __post_init__(self) -> None:
        self.progress = {v: Progress(v, self.name, self.args) for v in self.vehicles}

    def on_presence(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle" and not online:
            self.events.put(("offline", name, None))

    def on_telemetry(self, vehicle: str, topic: str, sample: Telemetry) -> None:
        if topic in ("position", "home", "status"):
            self.events.put(("telemetry", vehicle, (topic, sample)))

    def seed(self, states: dict[str, messages.VehicleState]) -> None:
        for vehicle, state in states.items():
            if (p := self.progress.get(vehicle)) is not None:
                p.on_telemetry("position", state.position)
                p.on_telemetry("home", state.home)

    def _on_done(self, vehicle: str, ack: Ack) -> None:
        self.events.put(("ack", vehicle, ack))

    def until_done(
        self, handles: dict[str, CommandHandle], limits: dict[str, float]
    ) -> dict[str, Outcome]:
        start = time.monotonic()
        out: dict[str, Outcome] = {}
        for vehicle, handle in handles.items():
            handle.add_done_callback(partial(self._on_done, vehicle))
        while len(out) < len(handles):
            now = time.monotonic()
            for vehicle in handles.keys() - out.keys():
                if now - start >= limits[vehicle]:
                    out[vehicle] = None
            self._drain(handles, out, now)
        if self.reporter is not None:
            self.reporter.close()
        return {v: out[v] for v in sorted(out)}

    def _drain(
        self, handles: dict[str, CommandHandle], out: dict[str, Outcome], now: float
    ) -> None:
        try:
            kind, vehicle, value = self.events.get(timeout=TICK_S)
        except queue.Empty:
            kind, vehicle, value = "tick", "", None
        if kind == "ack" and vehicle not in out:
            out[vehicle] = value
        elif kind == "offline" and vehicle in handles and vehicle not in out:
            out[vehicle] = f"went offline before the terminal ack of {self.name}"
        elif kind == "telemetry" and vehicle in self.progress:
            self.progress[vehicle].on_telemetry(*value)
        self._report(handles, out, now)

    def _report(
        self, handles: dict[str, CommandHandle], out: dict[str, Outcome], now: float
    ) -> None:
        if self.reporter is None:
            return
        lines = []
        for vehicle, handle in sorted(handles.items()):
            progress = self.progress[vehicle]
            seen = self.seen.get(vehicle, 0)
            for ack in handle.acks[seen:]:
                if (said := progress.on_ack(ack)) is not None:
                    self.reporter.say(said)
            self.seen[vehicle] = max(seen, len(handle.acks))
            if vehicle not in out and (line := progress.line()) is not None:
                lines.append(line)
        self.reporter.show(lines, now)
