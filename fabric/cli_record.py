"""`uav record --out FLIGHT.mcap` and `uav replay FLIGHT.mcap`: the fabric's traffic to an
MCAP file (for Foxglove, and for replay), and a recording back onto the fabric."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fabric import keys, session, signals
from fabric.errors import FabricError

PROGRESS_EVERY_S = 10.0
FLUSH_EVERY_S = 5.0  # a recorder killed loses at most this much


def vehicle_list(text: str) -> tuple[str, ...]:
    return tuple(keys.validate_id(v.strip()) for v in text.split(",") if v.strip())


def camera_list(text: str) -> tuple[str, ...]:
    return tuple(keys.validate_name(c.strip(), "camera name") for c in text.split(",") if c.strip())


def add_selection(parser: argparse.ArgumentParser) -> None:
    """--vehicles and --cameras, as record and foxglove take them."""
    parser.add_argument(
        "--vehicles", type=vehicle_list, default=(), metavar="ID,...",
        help="only these vehicles (default: all, and any that comes online)",
    )  # fmt: skip
    parser.add_argument(
        "--cameras", type=camera_list, nargs="?", const=(), default=None, metavar="NAME,...",
        help="camera frames too: of these cameras (uav/<id>/camera/<name>), or all without "
        "a list (frames are large: 320x240 BGR is 230 kB)",
    )  # fmt: skip


def describe(args: argparse.Namespace) -> str:
    who = f"vehicles {', '.join(args.vehicles)}" if args.vehicles else "every vehicle"
    if args.cameras is None:
        return f"telemetry, commands, acks and products of {who}"
    cams = ", ".join(args.cameras) if args.cameras else "all"
    return f"telemetry, commands, acks, products and cameras ({cams}) of {who}"


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "record", help="record the fabric's traffic to MCAP (Foxglove, uav replay)"
    )
    parser.add_argument("--out", required=True, metavar="FLIGHT.mcap", help="the file to write")
    add_selection(parser)
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="stop after S seconds (default: at Ctrl-C)")  # fmt: skip
    parser.add_argument("--force", action="store_true", help="overwrite FLIGHT.mcap")
    session.add_arguments(parser)
    parser.set_defaults(func=run_record)


def run_record(args: argparse.Namespace) -> int:
    from fabric.channels import Translator  # noqa: PLC0415
    from fabric.recording import McapSink  # noqa: PLC0415
    from fabric.tap import Tap, pump  # noqa: PLC0415

    out = Path(args.out)
    if out.exists() and not args.force:
        raise FabricError(f"{out} exists: choose another --out, or --force to overwrite it")
    profile = session.profile_from_args(args)
    stop = signals.stop_on_signals()
    started, wall = time.monotonic(), datetime.now(UTC)
    with session.open_session(profile) as zs:
        sink = McapSink(out)
        tap = Tap(zs, args.vehicles, args.cameras)
        translator = Translator()
        print(f"recording to {out}: {describe(args)}; Ctrl-C to stop", flush=True)
        if args.duration > 0:
            timer = threading.Timer(args.duration, stop.set)
            timer.daemon = True
            timer.start()
        last = [started, started]

        def tick() -> None:
            if time.monotonic() - last[1] >= FLUSH_EVERY_S:
                last[1] = time.monotonic()
                sink.flush()
            if time.monotonic() - last[0] >= PROGRESS_EVERY_S:
                last[0] = time.monotonic()
                print(f"recorded {sink.messages} messages on {sink.channel_count} channels, "
                      f"{sink.size_bytes() / 1e6:.1f} MB", flush=True)  # fmt: skip

        samples = pump(tap, translator, sink.write, stop, tick)
        sink.finish({
            "fleet": profile.fleet, "vehicles": ",".join(args.vehicles) or "all",
            "cameras": "none" if args.cameras is None else ",".join(args.cameras) or "all",
            "started": wall.isoformat(), "ended": datetime.now(UTC).isoformat(),
            "samples": str(samples), "without_zenoh_timestamp": str(tap.unstamped),
            "dropped": str(tap.dropped), "undecodable": str(sum(translator.undecodable.values())),
        })  # fmt: skip
    print(f"recorded {samples} samples ({sink.messages} messages on {sink.channel_count} "
          f"channels) in {time.monotonic() - started:.1f} s to {out}" + notes(tap, translator),
          flush=True)  # fmt: skip
    return 0


def notes(tap: Any, translator: Any) -> str:
    out = ""
    if tap.unstamped:
        out += f"; {tap.unstamped} had no zenoh timestamp: logged at their receive time"
    if tap.dropped:
        out += f"; {tap.dropped} dropped: the recorder fell behind"
    if translator.undecodable:
        out += f"; {sum(translator.undecodable.values())} did not decode: kept raw only"
    return out


def add_replay_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "replay",
        help="put a recording back on the fabric (telemetry, cameras, products)",
        description="Put a recording's samples back on the fabric, byte for byte, at the "
        "recorded pace. It refuses to start while a vehicle it would replay is online in its "
        "fleet (agents would mix the recorded flight with the live one): replay into "
        "another --fleet.",
    )
    parser.add_argument("recording", metavar="FLIGHT.mcap")
    parser.add_argument("--speed", type=float, default=1.0, help="x recorded pace (default 1)")
    parser.add_argument("--vehicles", type=vehicle_list, default=(), metavar="ID,...",
                        help="only these vehicles' samples (default: all)")  # fmt: skip
    parser.add_argument("--acks", action="store_true", help="replay the vehicles' acks too")
    parser.add_argument(
        "--commands", action="store_true",
        help="replay the recorded commands too (never by default: a replay must not move an "
        "aircraft)",
    )  # fmt: skip
    parser.add_argument("--no-products", action="store_true",
                        help="leave out the agents' products (uav/<id>/data/...)")  # fmt: skip
    session.add_arguments(parser)
    parser.set_defaults(func=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    from fabric.recording import recorded_keys  # noqa: PLC0415
    from fabric.replay import Replayer, ReplayOptions, ReplayReport  # noqa: PLC0415

    path = Path(args.recording)
    options = ReplayOptions(args.speed, args.vehicles, commands=args.commands, acks=args.acks,
                            products=not args.no_products)  # fmt: skip
    recorded = recorded_keys(path)
    stop = signals.stop_on_signals()
    with session.open_session(session.profile_from_args(args)) as zs:
        replayer = Replayer(zs, path, options, stop)
        replayer.check()
        also = " (commands too)" if args.commands else ""
        print(f"replaying {path}: {sum(recorded.values())} samples on {len(recorded)} keys, "
              f"at {args.speed:g}x{also}", flush=True)  # fmt: skip
        last = [time.monotonic()]

        def progress(report: ReplayReport, _log_ns: int) -> None:
            if time.monotonic() - last[0] >= PROGRESS_EVERY_S:
                last[0] = time.monotonic()
                print(f"replayed {report.put} samples, {report.recorded_s:.1f} s of the "
                      "recording", flush=True)  # fmt: skip

        report = replayer.run(progress)
    left = ", ".join(f"{n} {why}" for why, n in sorted(report.left_out.items()))
    print(f"replayed {report.put} samples ({report.recorded_s:.1f} s recorded)"
          + (f"; left out {left}" if left else ""), flush=True)  # fmt: skip
    if report.stopped:
        print(f"uav: error: {report.stopped}", file=sys.stderr)
        return 1
    return 130 if stop.is_set() else 0  # interrupted: as the other commands at Ctrl-C
