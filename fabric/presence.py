"""One vehicle, one agent: who answers for a vehicle id in this fleet, and the conflict
when more than one does.

Theory of operation. The liveliness token ``uav/<id>/alive`` says that *a* vehicle agent
is online, not which one: zenoh merges tokens on one key, so a second agent declaring the
same token makes no event and a liveliness query gets one reply. The state queryable does
tell them apart: a query on ``uav/<id>/state`` with target ``ALL`` and no consolidation
gets one reply per vehicle agent, each stamped by zenoh with the replier's session id
(zid), and each :class:`~fabric.messages.VehicleState` names the agent's host and pid.
Hence:

- at start, before it declares anything, a vehicle agent asks both whether its id is
  online (:func:`check_vacant`); if it is, it refuses to start
  (:class:`DuplicateVehicleError`, exit 2), naming the other agent's host and zid;
- while it runs, it asks the state again every ``CHECK_S`` seconds without blocking
  (:class:`ConflictWatch`): two agents started at once (each asked before the other was
  declared), or two network partitions that joined, are then seen by both, which
  publish the conflict on their status and log it.

The state reply rather than a token key that carries the zid: the key table and the
router's rules stay as they are (a vehicle holds exactly ``uav/k/alive``, which the
thesis' clients and older ``uav ls`` read), the zid comes from zenoh rather than from the
payload, and the one query that reveals a second agent also names it. It costs one small
query per vehicle agent every ``CHECK_S`` seconds.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from fabric import discovery, keys, messages
from fabric.errors import DecodeError, FabricError, InvalidKeyError
from fabric.messages import AgentIdentity, VehicleState

log = logging.getLogger(__name__)

CHECK_S = 2.0  # how often a running vehicle agent looks for another one with its id
QUERY_TIMEOUT_S = 1.5
CLEAR_AFTER = 2  # clean answers in a row that end a conflict (one lost reply does not)


class DuplicateVehicleError(FabricError):
    """Another vehicle agent already answers for this vehicle id in this fleet."""


@dataclass(frozen=True)
class Answer:
    """One vehicle agent's reply to a state query."""

    vehicle: str
    identity: AgentIdentity
    conflict: str = ""  # what that agent reports on its status


def describe(identity: AgentIdentity) -> str:
    """``host pi-2 pid 812 (zenoh id 4f1c...)``; what is unknown is said so."""
    host = f"host {identity.host}" if identity.host else "an unknown host"
    pid = f" pid {identity.pid}" if identity.pid else ""
    return f"{host}{pid} (zenoh id {identity.zid or 'unknown'})"


def answers(
    session: zenoh.Session,
    vehicle: str = keys.ALL,
    timeout_s: float = QUERY_TIMEOUT_S,
    *,
    remote_only: bool = False,
) -> list[Answer]:
    """Every vehicle agent answering for ``vehicle`` (``*``: all), one per agent."""
    replies = session.get(
        keys.state(vehicle),
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout_s,
        allowed_destination=zenoh.Locality.REMOTE if remote_only else None,
    )
    return [a for reply in replies if (a := _answer(reply)) is not None]


def _answer(reply: zenoh.Reply) -> Answer | None:
    if reply.ok is None:
        return None
    try:
        parsed = keys.parse(str(reply.ok.key_expr))
        state = messages.decode(reply.ok.payload.to_bytes(), VehicleState)
    except (InvalidKeyError, DecodeError) as exc:
        log.warning("ignoring a state reply: %s", exc)
        return None
    identity = state.agent
    if reply.replier_id is not None:  # zenoh's word for the zid, not the payload's
        identity = AgentIdentity(host=identity.host, pid=identity.pid,
                                 zid=str(reply.replier_id.zid), fleet=identity.fleet)  # fmt: skip
    return Answer(parsed.vehicle, identity, state.status.conflict)


def check_vacant(session: zenoh.Session, vehicle: str, fleet: str) -> None:
    """Raise :class:`DuplicateVehicleError` if a vehicle agent answers for ``vehicle``
    (call it before declaring this agent's own token and queryable)."""
    vehicles, _agents = discovery.snapshot(session, QUERY_TIMEOUT_S, vehicle=vehicle, agents=False)
    others = answers(session, vehicle)
    if vehicle not in vehicles and not others:
        return
    who = ", ".join(describe(a.identity) for a in others) or (
        "a session whose host and zenoh id did not answer a state query"
    )
    raise DuplicateVehicleError(
        f"vehicle {vehicle} is already online in fleet {fleet}: run by {who}; stop it "
        "first, or give this one another --id (or --fleet)"
    )


def conflict_text(vehicle: str, others: list[AgentIdentity]) -> str:
    """The status' ``conflict`` for ``others`` answering for ``vehicle`` too ("" if none)."""
    if not others:
        return ""
    return f"vehicle {vehicle} is also run by " + ", ".join(describe(o) for o in others)


@dataclass
class ConflictWatch:
    """Asks, when :meth:`ask` is called, whether another agent answers for ``vehicle``;
    ``on_change(text)`` runs (on a zenoh thread) when the conflict appears, changes or
    ends (``text`` empty)."""

    session: zenoh.Session
    vehicle: str
    own_zid: str
    on_change: Callable[[str], None]
    text: str = ""
    closed: bool = False  # after close(): no more on_change
    _clean: int = 0
    _busy: bool = False
    _found: list[AgentIdentity] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def ask(self) -> None:
        """Send one query (none while the previous one is still out); never blocks."""
        with self._lock:
            if self._busy or self.closed:
                return
            self._busy, self._found = True, []
        try:
            self.session.get(
                keys.state(self.vehicle),
                # on zenoh's thread (both are short): an indirect handler starts a thread
                # per query, which a process serving many vehicles cannot afford
                zenoh.handlers.Callback(self._reply, self._done, indirect=False),
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=QUERY_TIMEOUT_S,
                allowed_destination=zenoh.Locality.REMOTE,
            )
        except zenoh.ZError as exc:  # a session closing under us
            log.debug("conflict check: %s", exc)
            with self._lock:
                self._busy = False

    def close(self) -> None:
        """A query still out reports nothing any more."""
        with self._lock:
            self.closed = True

    def _reply(self, reply: zenoh.Reply) -> None:
        answer = _answer(reply)
        if answer is not None and answer.identity.zid != self.own_zid:
            with self._lock:
                self._found.append(answer.identity)

    def _done(self) -> None:
        with self._lock:
            self._busy = False
            found = sorted(self._found, key=lambda i: i.zid)
            text = conflict_text(self.vehicle, found)
            self._clean = 0 if text else self._clean + 1
            if self.closed or text == self.text or (not text and self._clean < CLEAR_AFTER):
                return
            self.text = text
        if text:
            log.warning("%s: two vehicle agents answer for one vehicle", text)
        else:
            log.warning("vehicle %s: the other vehicle agent is gone", self.vehicle)
        self.on_change(text)
