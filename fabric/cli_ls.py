"""`uav ls`: the fleet, the vehicles and agents online (liveliness), once or as they change.

Once, it also asks every vehicle agent's state (:func:`fabric.presence.answers`): a vehicle
id answered by two agents, or whose agent reports a conflict, is listed under
``conflict``. ``--watch`` prints the fleet, then each change, conflicts included (from the
vehicles' ``status``).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from typing import Any

import zenoh

from fabric import discovery, keys, messages, presence, session
from fabric.errors import FabricError
from fabric.messages import Status


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("ls", help="list vehicles and agents online")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    parser.add_argument("--watch", action="store_true", help="keep running, print changes")
    parser.add_argument("--timeout", type=float, default=1.0, help="query time, s")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def conflicts(found: list[presence.Answer]) -> dict[str, str]:
    """vehicle id -> why it is in conflict: two agents answer for it, or its agent says so."""
    by_vehicle: dict[str, list[presence.Answer]] = {}
    for answer in found:
        by_vehicle.setdefault(answer.vehicle, []).append(answer)
    out: dict[str, str] = {}
    for vehicle, answers in sorted(by_vehicle.items()):
        if len(answers) > 1:
            who = ", ".join(presence.describe(a.identity) for a in answers)
            out[vehicle] = f"{len(answers)} vehicle agents answer: {who}"
        elif answers[0].conflict:
            out[vehicle] = answers[0].conflict
    return out


def _print(fleet: str, online: tuple[list[str], list[str]], clash: dict[str, str],
           as_json: bool) -> None:  # fmt: skip
    vehicles, agents = online
    if as_json:
        listing = {"fleet": fleet, "vehicles": vehicles, "agents": agents, "conflicts": clash}
        print(json.dumps(listing), flush=True)
        return
    print(f"fleet:    {fleet}")
    print(f"vehicles: {' '.join(vehicles) or '-'}")
    print(f"agents:   {' '.join(agents) or '-'}")
    for vehicle, why in clash.items():
        print(f"conflict: vehicle {vehicle}: {why}")
    sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    profile = session.profile_from_args(args)
    with session.open_session(profile) as zs:
        if not args.watch:
            online = discovery.snapshot(zs, args.timeout)
            clash = conflicts(presence.answers(zs, timeout_s=args.timeout))
            _print(profile.fleet, online, clash, args.json)
            return 0
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        _watch(zs, profile.fleet, args.json, stop)
    return 0


def _watch(zs: zenoh.Session, fleet: str, as_json: bool, stop: threading.Event) -> None:
    """Print the fleet, then every change: online/offline, a conflict starting or ending
    (from the vehicles' status)."""
    print(json.dumps({"fleet": fleet}) if as_json else f"fleet {fleet}", flush=True)

    def changed(kind: str, name: str, online: bool) -> None:
        if as_json:
            print(json.dumps({"kind": kind, "name": name, "online": online}), flush=True)
        else:
            print(f"{'+' if online else '-'} {kind} {name}", flush=True)

    in_conflict: set[str] = set()

    def on_status(sample: zenoh.Sample) -> None:
        try:
            vehicle = keys.parse(str(sample.key_expr)).vehicle
            text = messages.decode(sample.payload.to_bytes(), Status).conflict
        except FabricError:
            return
        if bool(text) == (vehicle in in_conflict):
            return
        (in_conflict.add if text else in_conflict.discard)(vehicle)
        if as_json:
            print(json.dumps({"kind": "conflict", "name": vehicle, "conflict": text}), flush=True)
        else:
            print(f"! vehicle {vehicle} " + (f"conflict: {text}" if text else "conflict ended"),
                  flush=True)  # fmt: skip

    directory = discovery.Directory(zs, changed)
    statuses = zs.declare_subscriber(keys.telemetry(keys.ALL, "status"), on_status)
    stop.wait()
    statuses.undeclare()
    directory.close()
