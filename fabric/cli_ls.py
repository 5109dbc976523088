"""`uav ls`: the vehicles and agents online (liveliness), once or as they change.

With each agent online, what it says it is doing: the latest state it published on
``uav/<id>/data/<kind>/state`` (a mission agent's "waiting for start", say). Agents repeat
their state while it lasts (``agents.runtime``), so the listing waits for them, up to
``--timeout``.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fabric import discovery, keys, messages, session
from fabric.errors import DecodeError, InvalidKeyError
from fabric.messages import AgentStatus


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
        except DecodeError:
            return
        try:
            keys.validate_id(status.agent, "agent name")
        except InvalidKeyError:
            return  # not an agent name: nothing to list it under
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


def _print(vehicles: list[str], agents: list[str], states: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps({"vehicles": vehicles, "agents": agents, "states": states}), flush=True)
        return
    print(f"vehicles: {' '.join(vehicles) or '-'}")
    lines = [f"agents:   {' '.join(agents) or '-'}"]
    for name, st in states.items():
        detail = f": {st['detail']}" if st["detail"] else ""
        lines.append(f"  {name} (vehicle {st['vehicle']}): {st['state']}{detail}")
    print("\n".join(lines), flush=True)


def run(args: argparse.Namespace) -> int:
    profile = session.profile_from_args(args)
    with session.open_session(profile) as zs:
        if not args.watch:
            deadline = time.monotonic() + args.timeout
            states = AgentStates(zs)
            vehicles, agents = discovery.snapshot(zs, args.timeout)
            states.wait_for(agents, deadline)
            _print(vehicles, agents, states.of(agents), args.json)
            states.close()
            return 0
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())

        def changed(kind: str, name: str, online: bool) -> None:
            if args.json:
                print(json.dumps({"kind": kind, "name": name, "online": online}), flush=True)
            else:
                print(f"{'+' if online else '-'} {kind} {name}", flush=True)

        def state(st: AgentStatus) -> None:
            state, detail = _printable(st.state, 64), _printable(st.detail)
            if args.json:
                print(json.dumps({"kind": "agent", "name": st.agent, "state": state,
                                  "detail": detail}), flush=True)  # fmt: skip
            else:
                print(f"~ agent {st.agent}: {state}{': ' + detail if detail else ''}", flush=True)

        directory = discovery.Directory(zs, changed)
        states = AgentStates(zs, state)
        stop.wait()
        states.close()
        directory.close()
    return 0
