"""`uav ls`: the fleet, the vehicles and agents online (liveliness), once or as they change.

Once, it also asks every vehicle agent's state (:func:`fabric.presence.answers`): a vehicle
id answered by two agents, or whose agent reports a conflict, is listed under
``conflict``. ``--watch`` prints the fleet, then each change, conflicts included (from the
vehicles' ``status``).

With each agent online, what it says it is doing: the latest state it published on
``uav/<id>/data/<kind>/state`` (a mission agent's "waiting for start", say). Agents repeat
their state while it lasts (``agents.runtime``), so the listing waits for them, up to
``--timeout``; ``--watch`` prints each change of an agent's state.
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

from fabric import discovery, keys, messages, presence, session, signals
from fabric.errors import DecodeError, FabricError, InvalidKeyError
from fabric.messages import AgentStatus, Status


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("ls", help="list vehicles and agents online")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    parser.add_argument("--watch", action="store_true", help="keep running, print changes")
    parser.add_argument("--timeout", type=float, default=1.0, help="query time, s")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def _printable(text: str, limit: int = 200) -> str:
    """Network text made safe for a terminal: no control characters, bounded."""
    return "".join(c if c.isprintable() else "?" for c in text[:limit])


class AgentStates:
    """The latest state of each agent, by name (``on_change``: a new state, on a zenoh
    thread)."""

    def __init__(
        self, zs: zenoh.Session, on_change: Callable[[AgentStatus], None] | None = None
    ) -> None:
        self.latest: dict[str, AgentStatus] = {}
        self._cond = threading.Condition()
        self._on_change = on_change
        self._sub = zs.declare_subscriber(keys.data(keys.ALL, keys.ALL, "state"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            status = messages.decode(sample.payload.to_bytes(), AgentStatus)
            keys.validate_id(status.agent, "agent name")
        except (DecodeError, InvalidKeyError):
            return  # not an agent's state: nothing to list it under
        with self._cond:
            old = self.latest.get(status.agent)
            self.latest[status.agent] = status
            self._cond.notify_all()
        if self._on_change is not None and (old is None or old.state != status.state):
            self._on_change(status)

    def wait_for(self, names: list[str], deadline: float) -> None:
        with self._cond:
            self._cond.wait_for(
                lambda: all(n in self.latest for n in names), max(0.0, deadline - time.monotonic())
            )

    def of(self, names: list[str]) -> dict[str, dict[str, str]]:
        with self._cond:
            found = {n: self.latest[n] for n in names if n in self.latest}
        return {n: {"vehicle": s.vehicle, "state": _printable(s.state, 64),
                    "detail": _printable(s.detail)} for n, s in found.items()}  # fmt: skip

    def close(self) -> None:
        self._sub.undeclare()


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
           states: dict[str, dict[str, str]], as_json: bool) -> None:  # fmt: skip
    vehicles, agents = online
    if as_json:
        listing = {"fleet": fleet, "vehicles": vehicles, "agents": agents, "conflicts": clash,
                   "states": states}  # fmt: skip
        print(json.dumps(listing), flush=True)
        return
    print(f"fleet:    {fleet}")
    print(f"vehicles: {' '.join(vehicles) or '-'}")
    print(f"agents:   {' '.join(agents) or '-'}")
    for name, st in states.items():
        detail = f": {st['detail']}" if st["detail"] else ""
        print(f"  {name} (vehicle {st['vehicle']}): {st['state']}{detail}")
    for vehicle, why in clash.items():
        print(f"conflict: vehicle {vehicle}: {why}")
    sys.stdout.flush()


def run(args: argparse.Namespace) -> int:
    profile = session.profile_from_args(args)
    with session.open_session(profile) as zs:
        if not args.watch:
            deadline = time.monotonic() + args.timeout
            states = AgentStates(zs)
            online = discovery.snapshot(zs, args.timeout)
            clash = conflicts(presence.answers(zs, timeout_s=args.timeout))
            states.wait_for(online[1], deadline)
            _print(profile.fleet, online, clash, states.of(online[1]), args.json)
            states.close()
            return 0
        _watch(zs, profile.fleet, args.json, signals.stop_on_signals())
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

    def on_state(st: AgentStatus) -> None:
        state, detail = _printable(st.state, 64), _printable(st.detail)
        if as_json:
            print(json.dumps({"kind": "agent", "name": st.agent, "state": state,
                              "detail": detail}), flush=True)  # fmt: skip
        else:
            print(f"~ agent {st.agent}: {state}{': ' + detail if detail else ''}", flush=True)

    directory = discovery.Directory(zs, changed)
    statuses = zs.declare_subscriber(keys.telemetry(keys.ALL, "status"), on_status)
    states = AgentStates(zs, on_state)
    signals.wait(stop)
    states.close()
    statuses.undeclare()
    directory.close()
