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
  control and preempts the holder's running motion (``superseded``).
- ``ttl_s``: a command that would start after its deadline is ``expired``, never run.
- Ids: a (source, id) seen before is ignored, so a re-sent command never runs twice.
- Exactly one terminal ack per accepted command; ``pending()`` never loses one.

Sans-IO: every entry point takes ``now`` and returns effects; nothing reads a clock.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any, Literal

Kind = Literal["plain", "motion", "setpoint"]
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


Effect = AckOut | Start | Cancel | ControllerLost


@dataclass(frozen=True)
class ExecutorConfig:
    lease_s: float = 3.0
    max_queue: int = 64  # per source
    remember_ids: int = 4096  # per source, for deduplication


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
        self.duplicates = 0
        self._seen: dict[str, OrderedDict[str, None]] = {}

    # --- inputs ------------------------------------------------------------------------

    def submit(self, req: Request, now: float) -> list[Effect]:
        """A new command; effects include its ``queued`` (or terminal) ack."""
        if self._is_duplicate(req):
            self.duplicates += 1
            return []
        if req.expires_at is not None and req.expires_at <= now:
            return [AckOut(req, "expired", "its ttl had elapsed when it arrived")]
        queue = self.queues.get(req.source)
        if queue is None:
            queue = self.queues[req.source] = deque()
        if len(queue) >= self.config.max_queue:
            return [AckOut(req, "rejected", f"queue of {req.source} full ({len(queue)})")]
        out: list[Effect] = []
        if req.motion:
            refusal = self._arbitrate(req, now)
            if refusal:
                return [AckOut(req, "rejected", refusal)]
            out += self._take_control(req, now)
        out.append(AckOut(req, "queued"))
        if req.kind == "setpoint":
            out += self._coalesce(req)
        queue.append(req)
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
        for source, queue in self.queues.items():
            if not queue:
                continue  # nothing to expire or start (the running command ends by finish)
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

        When it held motion control, its running and queued motion end ``failed`` (no
        one is left to steer them) and :class:`ControllerLost` tells the core to hold.
        """
        holder = self.holder(now)
        if holder is None or holder.source != source:
            return []
        self.controller = None
        reason = reason or f"{source} holding motion control went offline"
        out: list[Effect] = []
        queue = self.queues.get(source, deque())
        for req in [r for r in queue if r.motion]:
            queue.remove(req)
            out.append(AckOut(req, "failed", reason))
        running = self.running.get(source)
        if running is not None and running.motion:
            del self.running[source]
            out += [Cancel(running), AckOut(running, "failed", reason)]
        out += self._pump(source, now)
        return [*out, ControllerLost(source, reason)]

    def cancel_all(self, status: Status, detail: str, *, motion_only: bool = False) -> list[Effect]:
        """End every queued and running command (e.g. the autopilot link was lost)."""
        out: list[Effect] = []
        for source in list(self.queues):
            queue = self.queues[source]
            for req in [r for r in queue if r.motion or not motion_only]:
                queue.remove(req)
                out.append(AckOut(req, status, detail))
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
        return bool(req_id) and req_id in self._seen.get(source, ())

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

    def _is_duplicate(self, req: Request) -> bool:
        if not req.id or req.meta.get("auto_id"):
            return False  # the vehicle numbered it: nothing to deduplicate against
        seen = self._seen.get(req.source)
        if seen is None:
            seen = self._seen[req.source] = OrderedDict()
        if req.id in seen:
            return True
        seen[req.id] = None
        if len(seen) > self.config.remember_ids:
            seen.popitem(last=False)
        return False

    def _arbitrate(self, req: Request, now: float) -> str:
        holder = self.holder(now)
        if holder is None or holder.source == req.source or req.priority > holder.priority:
            return ""
        return (
            f"motion control is held by {holder.source} (priority {holder.priority}, "
            f"{holder.last_name}) for {holder.until - now:.1f} s more; this command's "
            f"priority {req.priority} does not exceed it"
        )

    def _take_control(self, req: Request, now: float) -> list[Effect]:
        out: list[Effect] = []
        holder = self.holder(now)
        self.controller = Controller(req.source, req.priority, now + self.config.lease_s, req.name)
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
        queue = self.queues.setdefault(req.source, deque())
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
        return out
