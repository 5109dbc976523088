"""`uav telemetry ID [--topic T] [--count N] [--json]`: print telemetry as it arrives.

A vehicle that is not online (liveliness) is one line and exit 3 at once, naming those
that are; ``--timeout`` without a sample is one line too.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
from typing import Any

import msgspec

from fabric import discovery, keys, session, signals
from fabric.client import Client
from fabric.messages import Telemetry


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("telemetry", help="print telemetry samples")
    parser.add_argument("vehicle", help="vehicle id, or '*'")
    parser.add_argument(
        "--topic", default=keys.ALL, help=f"one of {', '.join(keys.TELEMETRY_TOPICS)}"
    )
    parser.add_argument("--count", type=int, default=0, help="stop after N samples (0: never)")
    parser.add_argument(
        "--timeout",
        type=float,
        default=0.0,
        help="give up after S seconds without a sample (0: never)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def format_sample(vehicle: str, topic: str, sample: Telemetry, as_json: bool) -> str:
    fields = msgspec.to_builtins(sample)
    if as_json:
        return json.dumps({"vehicle": vehicle, "topic": topic, **fields})
    body = " ".join(
        f"{k}={v:.7g}" if isinstance(v, float) else f"{k}={v}"
        for k, v in fields.items()
        if k != "stamp_s"
    )
    return f"{vehicle} {topic} {body}"


def run(args: argparse.Namespace) -> int:
    if args.vehicle != keys.ALL:
        keys.validate_id(args.vehicle)
    keys.telemetry(keys.ALL, args.topic)  # validates the topic
    samples: queue.SimpleQueue[tuple[str, str, Telemetry] | None] = queue.SimpleQueue()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: samples.put(None))  # ends the loop below
    profile = session.profile_from_args(args)
    with session.open_session(profile) as zs:
        if args.vehicle != keys.ALL:
            try:
                settle = discovery.PEER_SETTLE_S if profile.mode == "peer" else 0.0
                discovery.require_online(zs, args.vehicle, settle_s=settle)
            except discovery.NotOnlineError as exc:
                print(f"uav: error: {exc}", file=sys.stderr)
                return 3
        client = Client(zs, "telemetry-viewer")
        client.subscribe_telemetry(args.vehicle, args.topic, lambda *s: samples.put(s))
        printed = 0
        while args.count == 0 or printed < args.count:
            try:
                item = signals.get(samples, args.timeout or None)
            except queue.Empty:
                client.close()
                what = f"vehicle {args.vehicle}" if args.vehicle != keys.ALL else "any vehicle"
                topic = "" if args.topic == keys.ALL else f" {args.topic}"
                print(f"uav: error: no{topic} telemetry from {what} within {args.timeout:g} s",
                      file=sys.stderr)  # fmt: skip
                return 1
            if item is None:
                break
            print(format_sample(*item, args.json), flush=True)
            printed += 1
        client.close()
    return 0
