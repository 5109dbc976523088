"""`uav gcs`: QGroundControl, Mission Planner or MAVProxy on any host sees every vehicle
of the fleet through the fabric, each with its own system id, on one port."""

from __future__ import annotations

import argparse
import signal
from typing import Any

from fabric import keys, session
from fabric.errors import ConfigError

DEFAULT_LISTEN = "udp:0.0.0.0:14550"


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "gcs", help="serve the fleet's MAVLink (over the fabric) to ground stations on one port"
    )
    parser.add_argument(
        "--listen", dest="gcs_listen", action="append", default=[], metavar="ENDPOINT",
        help=f"ground-station port: udp:HOST:PORT (listen; default {DEFAULT_LISTEN}), "
        "tcp:HOST:PORT (listen) or udpout:HOST:PORT (send to a ground station listening "
        "there, e.g. QGroundControl on this host: udpout:127.0.0.1:14550); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--vehicles", metavar="ID,ID,...",
        help="the vehicles to serve (default: every vehicle online, as they come and go)",
    )  # fmt: skip
    parser.add_argument(
        "--source",
        help="who signs the ground stations' MAVLink (default operator; with a signing key "
        "from --sign-key or --credentials)",
    )
    session.add_arguments(parser, listen=False)
    parser.set_defaults(func=run)


def parse_vehicles(text: str | None) -> list[str] | None:
    if not text:
        return None
    return [keys.validate_id(v.strip()) for v in text.split(",") if v.strip()] or None


def run(args: argparse.Namespace) -> int:
    from vehicles.agent.link import LinkError  # noqa: PLC0415 - keep `uav --help` light
    from vehicles.gcs.bridge import GcsBridge  # noqa: PLC0415

    vehicles = parse_vehicles(args.vehicles)
    listen = args.gcs_listen or [DEFAULT_LISTEN]
    profile = session.profile_from_args(args)
    source = args.source or "operator"
    signer = session.signer_from_args(args, source, profile.fleet)
    with session.open_session(profile) as zs:
        try:
            bridge = GcsBridge(zs, listen, vehicles, signer, notify=_say)
        except LinkError as exc:
            hint = " (is a ground station already listening there? try udpout:)"
            raise ConfigError(f"{exc}{hint if 'in use' in str(exc) else ''}") from None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: bridge.stop.set())
        which = ",".join(vehicles) if vehicles else "every vehicle online"
        signed = f", signed as {source}" if signer is not None else ", unsigned"
        _say(f"gcs ready in fleet {profile.fleet}: {' '.join(listen)} <-> {which}{signed}")
        try:
            bridge.run()
        finally:
            bridge.close()
    return 0


def _say(text: str) -> None:
    print(text, flush=True)
