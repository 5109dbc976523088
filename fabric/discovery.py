"""Who is online: liveliness tokens for vehicles and agents, and a live directory of them.

A vehicle agent declares ``uav/<id>/alive``, every agent ``agents/<name>/alive`` (keep the
returned token referenced: a token that is garbage-collected is undeclared). A token
disappears when its session closes, or one lease (800 ms by default, see
``fabric.session``) after its process dies.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from fabric import keys
from fabric.errors import FabricError, InvalidKeyError

EMPTY_RETRIES = 5  # an empty liveliness answer that came at once is asked again
EMPTY_RETRY_S = 0.05
_clock, _sleep = time.monotonic, time.sleep  # (tests replace them)

log = logging.getLogger(__name__)

Change = Callable[[str, str, bool], None]  # (kind 'vehicle'|'agent', name, online)


def declare_vehicle(session: zenoh.Session, vehicle: str) -> zenoh.LivelinessToken:
    return session.liveliness().declare_token(keys.vehicle_alive(vehicle))


def declare_agent(session: zenoh.Session, agent: str) -> zenoh.LivelinessToken:
    return session.liveliness().declare_token(keys.agent_alive(agent))


def _identify(key: str) -> tuple[str, str] | None:
    try:
        parsed = keys.parse(key)
    except InvalidKeyError:
        log.warning("ignoring liveliness token on %r", key)
        return None
    if parsed.kind == "alive":
        return "vehicle", parsed.vehicle
    if parsed.kind == "agent_alive":
        return "agent", parsed.agent
    return None


def snapshot(
    session: zenoh.Session, timeout_s: float = 1.0, *, vehicle: str = keys.ALL, agents: bool = True
) -> tuple[list[str], list[str]]:
    """(vehicles, agents) online now, sorted, by a liveliness query (only ``vehicle``, and
    no agents unless ``agents``, when told).

    A client session that has just connected can answer a liveliness query at once and
    empty, before the router has told it of the tokens it knows (eclipse-zenoh 1.10: about
    one query in 15 on a loaded 2-core machine, right after the session opened). An empty
    answer that came back at once is therefore asked again, up to ``EMPTY_RETRIES`` times
    ``EMPTY_RETRY_S`` apart: a fabric with nothing online answers after ~0.5 s."""
    found: dict[str, set[str]] = {"vehicle": set(), "agent": set()}
    deadline = _clock() + timeout_s
    selectors = (keys.vehicle_alive(vehicle), *([keys.agent_alive()] if agents else []))
    for selector in selectors:
        for attempt in range(EMPTY_RETRIES + 1):
            asked = _clock()
            names = _query(session, selector, max(deadline - asked, 0.05))
            instant = _clock() - asked < EMPTY_RETRY_S
            if names or not instant or attempt == EMPTY_RETRIES or _clock() > deadline:
                break
            _sleep(EMPTY_RETRY_S)  # the router's declarations are on their way
        for kind, name in names:
            found[kind].add(name)
    return sorted(found["vehicle"]), sorted(found["agent"])


PEER_SETTLE_S = 0.5  # require_online's second look, for a peer session just opened


class NotOnlineError(FabricError):
    """The vehicle named is not online (no liveliness token)."""


def not_online(vehicle: str, online: list[str]) -> NotOnlineError:
    """``vehicle 9 is not online (online: 1, 2)``."""
    listed = ", ".join(online) or "none"
    return NotOnlineError(f"vehicle {vehicle} is not online (online: {listed})")


def require_online(
    session: zenoh.Session, vehicle: str, timeout_s: float = 1.0, settle_s: float = 0.0
) -> list[str]:
    """The vehicles online now, if ``vehicle`` is among them (``'*'``: any); else
    :class:`NotOnlineError` naming those online. With ``settle_s``, a vehicle missing from
    the first answer is looked for once more that much later: a peer session that has
    just opened may still be finding the others (a router's client asks the router, which
    knows every token)."""
    online = snapshot(session, timeout_s, agents=False)[0]
    missing = not online if vehicle == keys.ALL else vehicle not in online
    if missing and settle_s > 0:
        _sleep(settle_s)
        online = snapshot(session, timeout_s, agents=False)[0]
    if vehicle == keys.ALL and not online:
        raise NotOnlineError("no vehicle online")
    if vehicle != keys.ALL and vehicle not in online:
        raise not_online(vehicle, online)
    return online


def _query(session: zenoh.Session, selector: str, timeout_s: float) -> list[tuple[str, str]]:
    out = []
    for reply in session.liveliness().get(selector, timeout=timeout_s):
        if reply.ok is not None and (who := _identify(str(reply.ok.key_expr))):
            out.append(who)
    return out


class Directory:
    """A live view of the vehicles and agents online, updated by liveliness events.

    ``on_change`` runs on a zenoh thread: it must return quickly.
    """

    def __init__(self, session: zenoh.Session, on_change: Change | None = None) -> None:
        self._lock = threading.Lock()
        self._online: dict[str, set[str]] = {"vehicle": set(), "agent": set()}
        self._on_change = on_change
        self._changed = threading.Condition(self._lock)
        live = session.liveliness()
        self._subs = [
            live.declare_subscriber(keys.vehicle_alive(), self._on_sample, history=True),
            live.declare_subscriber(keys.agent_alive(), self._on_sample, history=True),
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        who = _identify(str(sample.key_expr))
        if who is None:
            return
        online = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            names = self._online[who[0]]
            if online == (who[1] in names):
                return
            (names.add if online else names.discard)(who[1])
            self._changed.notify_all()
        if self._on_change is not None:
            self._on_change(who[0], who[1], online)

    def vehicles(self) -> list[str]:
        with self._lock:
            return sorted(self._online["vehicle"])

    def agents(self) -> list[str]:
        with self._lock:
            return sorted(self._online["agent"])

    def wait_for(self, predicate: Callable[[set[str], set[str]], bool], timeout_s: float) -> bool:
        """Block until ``predicate(vehicles, agents)`` holds; False on timeout."""
        with self._lock:
            return self._changed.wait_for(
                lambda: predicate(self._online["vehicle"], self._online["agent"]), timeout_s
            )

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
