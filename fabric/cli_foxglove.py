"""`uav foxglove [--port 8765]`: the fabric live in Foxglove, over the Foxglove WebSocket
protocol, with the channels and schemas of a recording (see ``uav record``)."""

from __future__ import annotations

import argparse
import time
from typing import Any

from fabric import session, signals
from fabric.cli_record import PROGRESS_EVERY_S, add_selection, describe

DEFAULT_PORT = 8765


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "foxglove", help="the fabric live in Foxglove (Foxglove WebSocket server)"
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"WebSocket port (default {DEFAULT_PORT}; 0: any free one)",
    )
    parser.add_argument(
        "--host", default="127.0.0.1",
        help="address to serve on (default 127.0.0.1, this machine only; 0.0.0.0: every "
        "interface, so anyone who can reach it sees the fleet)",
    )  # fmt: skip
    add_selection(parser)
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fabric.channels import Translator  # noqa: PLC0415
    from fabric.live import FoxgloveSink  # noqa: PLC0415
    from fabric.tap import Tap, pump  # noqa: PLC0415

    stop = signals.stop_on_signals()
    with session.open_session(session.profile_from_args(args)) as zs:
        sink = FoxgloveSink(args.host, args.port)
        try:
            tap = Tap(zs, args.vehicles, args.cameras)
            print(
                f"foxglove: serving ws://{args.host}:{sink.port} ({describe(args)}): in "
                "Foxglove, Open connection > Foxglove WebSocket; Ctrl-C to stop",
                flush=True,
            )
            last = [time.monotonic()]

            def tick() -> None:
                if time.monotonic() - last[0] >= PROGRESS_EVERY_S:
                    last[0] = time.monotonic()
                    print(f"foxglove: {sink.messages} messages on {sink.channel_count} channels",
                          flush=True)  # fmt: skip

            samples = pump(tap, Translator(), sink.write, stop, tick)
        finally:
            sink.close()
    print(f"foxglove: stopped after {samples} samples", flush=True)
    return 0
