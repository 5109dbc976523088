"""`uav send ID|'*' COMMAND [key=value ...]`: publish one command, print its terminal ack."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import msgspec

from fabric import keys, messages, session
from fabric.client import AckTimeoutError, Client
from fabric.errors import FabricError
from fabric.messages import Ack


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
    parser.add_argument("--timeout", type=float, default=30.0, help="ack timeout, s")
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


def _line(vehicle: str, ack: Ack | None, as_json: bool, timeout: float) -> str:
    if as_json:
        body = msgspec.to_builtins(ack) if ack is not None else {"status": "timeout"}
        return json.dumps({"vehicle": vehicle, **body})
    if ack is None:
        return f"{vehicle}: timeout: no terminal ack within {timeout:g} s"
    result = f" {json.dumps(ack.result)}" if ack.result else ""
    return f"{vehicle}: {ack.status} {ack.command} {ack.id}: {ack.detail or '-'}{result}"


def run(args: argparse.Namespace) -> int:
    if args.vehicle != keys.ALL:
        keys.validate_id(args.vehicle)
    name = messages.canonical_command(args.command)
    keys.validate_name(name, "command name")
    cmd_args = parse_args_list(args.args)
    with session.open_session(session.profile_from_args(args)) as zs:
        source = args.source or ("operator" if session.sign_key_path(args) else "cli")
        client = Client(zs, source, priority=args.priority,
                        signer=session.signer_from_args(args, source))  # fmt: skip
        if args.vehicle == keys.ALL:
            fleet = client.send_fleet(name, cmd_args, ttl_s=args.ttl)
            if not fleet.handles:
                print("uav: error: no vehicle online", file=sys.stderr)
                return 3
            if args.no_wait:
                return 0
            acks = fleet.wait(args.timeout)
        else:
            handle = client.send(args.vehicle, name, cmd_args, ttl_s=args.ttl)
            if args.no_wait:
                return 0
            try:
                acks = {args.vehicle: handle.wait(args.timeout)}
            except AckTimeoutError:
                acks = {args.vehicle: None}
        client.close()
    for vehicle, ack in acks.items():
        stream = sys.stdout if ack is not None and ack.status == "done" else sys.stderr
        print(
            _line(vehicle, ack, args.json, args.timeout),
            file=stream if not args.json else sys.stdout,
        )
    ok = all(a is not None and a.status == "done" for a in acks.values())
    return 0 if ok else 1
