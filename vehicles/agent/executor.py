"""The command executor: per-source FIFO queues, coalescing, arbitration, TTL, dedupe.

Theory of operation. Every accepted command enters its source's FIFO queue (the thesis'
design: one queue per client) and is acked ``queued``; each source runs its queue in
order, one command at a time (``Start`` effect, ``executing`` ack), and the shell calls
``finish`` when the handler ends (``done``/``failed``). Sources run side by side.

- *Setpoints* (``set_velocity``, ``move_by``, ``set_position``) coalesce per source:
  a new one supersedes the same source's queued and running setpoints (``superseded``),
  so a guidance stream never lags behind itself.
- *Motion* (setpoints, takeoff, land, rtl, goto, ...) is arbitrated by priority: the
  source of the last accepted motion command holds motion control for ``lease_s``
  (extended while its motion command runs). Meanwhile motion from a source of lower or
  equal priority is ``rejected`` with the holder named; a higher priority takes
  control and preempts the holder's running motion (``superseded``). ``rtl`` and
  ``land`` are never refused for arbitration: a safety action always takes control.
- The *commander* is the source that last took motion control; it stays so after its
  lease ends, until another source takes control (or the core releases it on the
  ground), so its vanishing is a controller loss whenever it happens.
- ``ttl_s``: a command that would start after its deadline is ``expired``, never run.
- Ids: a (source, id) seen before is ignored when it is the same command again (a
  re-send never runs twice) and ``rejected`` when it is another command under a used id
  (once the first has ended: never a terminal ack inside a live command's acks).
- Limits: a *trusted* source (the vehicle itself, and the authenticated ones the core
  names) has its own queue of ``max_queue`` and its own table of ``remember_ids`` ids.
  Every other source shares one allowance: at most ``max_sources`` of them with commands
  queued or running, ``max_queued`` commands waiting in all, ``remember_shared_ids``
  remembered ids in all (least recently seen forgotten first), and ``new_sources_per_s``
  source names not seen lately admitted per second (a token bucket of
  ``new_sources_burst``): a flood under invented names is refused at the cost of a
  decode and one ack, not run. A source's queue is freed when it empties. A refusal
  names the limit and is counted in ``refused``.
- Exactly one terminal ack per accepted command; ``pending()`` never loses one.

Sans-IO: every entry point takes ``now`` and returns effects; nothing reads a clock.
"""

from __future__ import annotations

from collections import Counter, OrderedDict, deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

Kind = Literal["plain", "motion", "setpoint"]
SAFETY_ACTIONS = frozenset({"rtl", "land"})  # never refused for arbitration
Status = Literal["queued", "executing", "done", "rejected", "failed", "expired", "superseded"]


@dataclass(slots=True)
class Request:
    """One decoded, validated command waiting for or under execution."""

    id: str
    source: str
    name: str
    args: Any
    priority: int = 0
    kind: Kind = "plain"
    encoding: str = "msgpack"
    received_at: float = 0.0
    expires_at: float | None = None
    meta: dict[str, Any] = field(default_factory=dict)  # auto_id: the vehicle numbered it

    @property
    def motion(self) -> bool:
        return self.kind != "plain"


@dataclass(slots=True)  # built per command: slotted, not frozen (4x cheaper)
class AckOut:
    request: Request
    status: Status
    detail: str = ""
    result: dict[str, Any] | None = None


@dataclass(slots=True)  # built per command: slotted, not frozen (4x cheaper)
class Start:
    request: Request


@dataclass(slots=True)  # built per command: slotted, not frozen (4x cheaper)
class Cancel:
    """Stop the running handler of ``request``; its terminal ack is already emitted."""

    request: Request


@dataclass(slots=True)  # built per command: slotted, not frozen (4x cheaper)
class ControllerLost:
    source: str
    reason: str
    leased: bool = True  # it held motion control; False: the commander, after its lease


Effect = AckOut | Start | Cancel | ControllerLost


@dataclass(frozen=True)
class ExecutorConfig:
    lease_s: float = 3.0
    max_queue: int = 64  # commands waiting, per source
    remember_ids: int = 4096  # per trusted source, for deduplication
    max_sources: int = 64  # untrusted sources with commands queued or running, in all
    max_queued: int = 256  # commands of untrusted sources waiting, in all
    remember_shared_ids: int = 16384  # (source, id) of untrusted sources, in all
    new_sources_per_s: float = 20.0  # untrusted source names not seen lately, admitted
    new_sources_burst: int = 100
    recent_sources: int = 1024  # untrusted source names remembered as seen lately
    trusted: frozenset[str] = frozenset()


@dataclass
class TokenBucket:
    """``rate`` events per second, in bursts of ``burst`` (``take`` refills by ``now``)."""

    rate: float
    burst: float
    tokens: float = -1.0  # -1: full
    at: float | None = None

    def take(self, now: float) -> bool:
        if self.tokens < 0:
            self.tokens = self.burst
        if self.at is not None:
            self.tokens = min(self.burst, self.tokens + max(0.0, now - self.at) * self.rate)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


@dataclass
class Controller:
    source: str
    priority: int
    until: float
    last_name: str


class Executor:
    def __init__(self, config: ExecutorConfig | None = None) -> None:
        self.config = config or ExecutorConfig()
        self.queues: dict[str, deque[Request]] = {}
        self.running: dict[str, Request] = {}
        self.controller: Controller | None = None
        self.commander = ""  # the source that last took motion control (see the module)
        self.duplicates = 0
        self.refused: Counter[str] = Counter()  # refusals by the limit they hit
        self.trusted: set[str] = set(self.config.trusted)
        # (fingerprint, command name) by id: per trusted source, and one shared table
        self._seen: dict[str, OrderedDict[str, tuple[Any, str]]] = {}
        self._seen_shared: OrderedDict[tuple[str, str], tuple[Any, str]] = OrderedDict()
        self._recent: OrderedDict[str, None] = OrderedDict()  # untrusted, seen lately
        cfg = self.config
        self._new_sources = TokenBucket(cfg.new_sources_per_s, cfg.new_sources_burst)

    def trust(self, sources: Iterable[str]) -> None:
        """``sources`` get a queue and an id table of their own (authenticated ones)."""
        self.trusted.update(sources)

    # --- inputs ------------------------------------------------------------------------

    def submit(self, req: Request, now: float) -> list[Effect]:
        """A new command; effects include its ``queued`` (or terminal) ack."""
        if (seen := self._remember(req)) is not None:
            return seen
        if req.expires_at is not None and req.expires_at <= now:
            return [AckOut(req, "expired", "its ttl had elapsed when it arrived")]
        if refusal := self._allowance(req, now):
            return [AckOut(req, "rejected", refusal)]
        out: list[Effect] = []
        if req.motion:
            refusal = self._arbitrate(req, now)
            if refusal:
                return [AckOut(req, "rejected", refusal)]
            out += self._take_control(req, now)
        out.append(AckOut(req, "queued"))
        if req.kind == "setpoint":
            out += self._coalesce(req)
        self.queues.setdefault(req.source, deque()).append(req)
        out += self._pump(req.source, now)
        return out

    def finish(
        self, source: str, req_id: str, ok: bool, detail: str, result: dict[str, Any] | None,
        now: float,
    ) -> list[Effect]:  # fmt: skip
        """The running handler of ``source`` ended."""
        req = self.running.get(source)
        if req is None or req.id != req_id:
            return []  # already superseded or cancelled: its ack went out then
        del self.running[source]
        out: list[Effect] = [AckOut(req, "done" if ok else "failed", detail, result)]
        if req.motion and self.controller and self.controller.source == source:
            self.controller.until = max(self.controller.until, now + self.config.lease_s)
        return out + self._pump(source, now)

    def tick(self, now: float) -> list[Effect]:
        """Expire queued commands past their TTL; start what can start; lease upkeep."""
        out: list[Effect] = []
        # only sources with commands waiting have a queue (bounded by the allowance)
        for source, queue in list(self.queues.items()):
            for req in [r for r in queue if r.expires_at is not None and r.expires_at <= now]:
                queue.remove(req)
                out.append(AckOut(req, "expired", "its ttl elapsed while it was queued"))
            out += self._pump(source, now)
        holder = self.controller
        if holder is not None:
            running = self.running.get(holder.source)
            if running is not None and running.motion:
                holder.until = max(holder.until, now + self.config.lease_s)
            elif now >= holder.until:
                self.controller = None
        return out

    def source_gone(self, source: str, now: float, reason: str = "") -> list[Effect]:
        """``source`` vanished (its liveliness token is gone, or its stream stopped).

        When it held motion control, or is the commander (its lease over, nobody else in
        control since), its running and queued motion end ``failed`` (no one is left to
        steer them) and :class:`ControllerLost` tells the core to hold.
        """
        holder = self.holder(now)
        leased = holder is not None and holder.source == source
        if not leased and (holder is not None or self.commander != source):
            return []
        if leased:
            reason = reason or f"{source} holding motion control went offline"
        else:
            reason = reason or (f"{source}, in control since its last motion command, "
                                "went offline")  # fmt: skip
        return [*self.revoke(source, now, reason), ControllerLost(source, reason, leased)]

    def revoke(self, source: str, now: float, reason: str) -> list[Effect]:
        """``source`` loses motion control: its running and queued motion end ``failed``
        with ``reason`` (e.g. a fence breach); its plain commands go on."""
        if self.controller is not None and self.controller.source == source:
            self.controller = None
        if self.commander == source:
            self.commander = ""
        out: list[Effect] = []
        queue = self.queues.get(source, deque())
        for req in [r for r in queue if r.motion]:
            queue.remove(req)
            out.append(AckOut(req, "failed", reason))
        running = self.running.get(source)
        if running is not None and running.motion:
            del self.running[source]
            out += [Cancel(running), AckOut(running, "failed", reason)]
        return out + self._pump(source, now)

    def cancel_all(self, status: Status, detail: str, *, motion_only: bool = False) -> list[Effect]:
        """End every queued and running command (e.g. the autopilot link was lost)."""
        out: list[Effect] = []
        for source in list(self.queues):
            queue = self.queues[source]
            for req in [r for r in queue if r.motion or not motion_only]:
                queue.remove(req)
                out.append(AckOut(req, status, detail))
            self._prune(source)
        for source, req in list(self.running.items()):
            if req.motion or not motion_only:
                del self.running[source]
                out += [Cancel(req), AckOut(req, status, detail)]
        return out

    # --- queries -----------------------------------------------------------------------

    def pending(self) -> list[Request]:
        """Every command that still owes a terminal ack."""
        return [*self.running.values(), *(r for q in self.queues.values() for r in q)]

    def queued_counts(self) -> dict[str, int]:
        return {s: len(q) for s, q in self.queues.items() if q}

    def next_deadline(self) -> float | None:
        times = [r.expires_at for r in self.pending() if r.expires_at is not None]
        if self.controller is not None:
            times.append(self.controller.until)
        return min(times) if times else None

    def known(self, source: str, req_id: str) -> bool:
        """Whether (source, id) was submitted before (and is still remembered)."""
        return self.remembered(source, req_id) is not None

    def remembered(self, source: str, req_id: str) -> tuple[Any, str] | None:
        """(fingerprint, command name) of the command submitted as (source, id)."""
        if not req_id:
            return None
        if source in self.trusted:
            table = self._seen.get(source)
            return None if table is None else table.get(req_id)
        return self._seen_shared.get((source, req_id))

    def live(self, source: str, req_id: str) -> bool:
        """Whether the command (source, id) is queued or running (its life not over)."""
        running = self.running.get(source)
        if running is not None and running.id == req_id:
            return True
        return any(r.id == req_id for r in self.queues.get(source, ()))

    def familiar(self, source: str) -> bool:
        """Trusted, in control, busy or seen lately: not one of a flood of new names."""
        return (source in self.trusted or source == self.commander or source in self.queues
                or source in self.running or source in self._recent)  # fmt: skip

    def sources(self) -> int:
        """Sources with state held for them (commands queued or running)."""
        return len(self.queues.keys() | self.running.keys())

    def holder(self, now: float) -> Controller | None:
        """The source in motion control: within its lease, or running its motion."""
        holder = self.controller
        if holder is None:
            return None
        running = self.running.get(holder.source)
        if now < holder.until or (running is not None and running.motion):
            return holder
        return None

    # --- internals ---------------------------------------------------------------------

    def _remember(self, req: Request) -> list[Effect] | None:
        """None for a new (source, id), now remembered; ``[]`` for a re-send of the same
        command (ignored); a rejection for another command under a used id."""
        if not req.id or req.meta.get("auto_id") or req.meta.get("internal"):
            return None  # the vehicle numbered it: nothing to deduplicate against
        mark = (req.meta.get("fingerprint"), req.name)
        table: OrderedDict[Any, tuple[Any, str]]
        key: Any = req.id
        bound = self.config.remember_ids
        if req.source in self.trusted:
            table = self._seen.setdefault(req.source, OrderedDict())
        else:
            table, key = self._seen_shared, (req.source, req.id)
            bound = self.config.remember_shared_ids
        old = table.get(key)
        if old is None:
            table[key] = mark
            if len(table) > bound:
                table.popitem(last=False)
            return None
        table.move_to_end(key)
        if old[0] is None or mark[0] is None or old[0] == mark[0]:
            self.duplicates += 1
            return []
        self.refused["reused"] += 1
        if self.live(req.source, req.id):
            return []  # an answer now would be a terminal ack inside that command's life
        reason = (f"id {req.id!r} of {req.source} was already used for another command "
                  f"({old[1]}): ids are unique per source")  # fmt: skip
        return [AckOut(req, "rejected", reason)]

    def _allowance(self, req: Request, now: float) -> str:
        """Why ``req`` cannot be queued under its source's limits ("" when it can)."""
        cfg, source = self.config, req.source
        queue = self.queues.get(source)
        if queue is not None and len(queue) >= cfg.max_queue:
            self.refused["queue"] += 1
            return f"queue of {source} full ({len(queue)})"
        if source in self.trusted:
            return ""
        busy = queue is not None or source in self.running
        if not busy and source != self.commander and not self._seen_lately(source, now):
            self.refused["new_sources"] += 1
            return (f"too many new sources: unauthenticated source names not seen lately are "
                    f"admitted at {cfg.new_sources_per_s:g} per second (in bursts of "
                    f"{cfg.new_sources_burst})")  # fmt: skip
        if not busy and self._untrusted(self.queues.keys() | self.running.keys()) >= (
            cfg.max_sources
        ):
            self.refused["sources"] += 1
            return (f"too many sources: {cfg.max_sources} unauthenticated sources have "
                    "commands queued or running (the limit they share)")  # fmt: skip
        if busy and sum(len(q) for s, q in self.queues.items() if s not in self.trusted) >= (
            cfg.max_queued
        ):
            self.refused["queued"] += 1
            return (f"the queue unauthenticated sources share is full ({cfg.max_queued} "
                    "commands waiting)")  # fmt: skip
        return ""

    def _seen_lately(self, source: str, now: float) -> bool:
        """Whether ``source`` was seen lately, or may be now (a token of the bucket)."""
        recent = self._recent
        if source in recent:
            recent.move_to_end(source)
            return True
        if not self._new_sources.take(now):
            return False
        recent[source] = None
        if len(recent) > self.config.recent_sources:
            recent.popitem(last=False)
        return True

    def _untrusted(self, sources: Iterable[str]) -> int:
        return sum(1 for s in sources if s not in self.trusted)

    def _prune(self, source: str) -> None:
        """Free the queue of a source that has nothing waiting."""
        queue = self.queues.get(source)
        if queue is not None and not queue:
            del self.queues[source]

    def _arbitrate(self, req: Request, now: float) -> str:
        holder = self.holder(now)
        if holder is None or holder.source == req.source or req.priority > holder.priority:
            return ""
        if req.name in SAFETY_ACTIONS:
            return ""  # as ArduPilot takes RTL or LAND from any ground station, any time
        return (
            f"motion control is held by {holder.source} (priority {holder.priority}, "
            f"{holder.last_name}) for {holder.until - now:.1f} s more; this command's "
            f"priority {req.priority} does not exceed it"
        )

    def _take_control(self, req: Request, now: float) -> list[Effect]:
        out: list[Effect] = []
        holder = self.holder(now)
        self.controller = Controller(req.source, req.priority, now + self.config.lease_s, req.name)
        self.commander = req.source
        if holder is not None and holder.source != req.source:
            loser = self.running.get(holder.source)
            if loser is not None and loser.motion:
                del self.running[holder.source]
                detail = f"preempted by {req.source}'s {req.name} (priority {req.priority})"
                out += [Cancel(loser), AckOut(loser, "superseded", detail)]
                out += self._pump(holder.source, now)
        return out

    def _coalesce(self, req: Request) -> list[Effect]:
        out: list[Effect] = []
        detail = f"superseded by newer {req.name} {req.id}"
        queue = self.queues.get(req.source, deque())
        for old in [r for r in queue if r.kind == "setpoint"]:
            queue.remove(old)
            out.append(AckOut(old, "superseded", detail))
        running = self.running.get(req.source)
        if running is not None and running.kind == "setpoint":
            del self.running[req.source]
            out += [Cancel(running), AckOut(running, "superseded", detail)]
        return out

    def _pump(self, source: str, now: float) -> list[Effect]:
        out: list[Effect] = []
        queue = self.queues.get(source)
        while queue and source not in self.running:
            req = queue.popleft()
            if req.expires_at is not None and req.expires_at <= now:
                out.append(AckOut(req, "expired", "its ttl elapsed while it was queued"))
                continue
            if req.motion:
                if refusal := self._arbitrate(req, now):
                    out.append(AckOut(req, "rejected", refusal))
                    continue
                # a motion that starts claims control (its lease may have lapsed while
                # it waited behind its source's other commands)
                out += self._take_control(req, now)
            self.running[source] = req
            out += [AckOut(req, "executing"), Start(req)]
        self._prune(source)
        return out
