"""Many vehicles in one agent process: one zenoh session, one loop, a core per vehicle.

Theory of operation. Each vehicle is a :class:`~vehicles.agent.member.Member`, a
:class:`~vehicles.agent.shell.VehicleAgent` with everything a lone agent has: its core,
queues, acks, liveliness token, failsafes, flight log, MAVLink link and codec, its lock
and outbox. What the members share is what can be shared safely: the zenoh session, one
liveliness view of the agents (its events go to every member), a pool of threads that
open links (a TCP connect may block for seconds), and one loop thread. That loop waits
on one selector holding every member's link, wake-up socket and ground-station ports,
and on a heap of the members' deadlines (their cores' timers, link retries; a timer waits
up to ``TIMER_SLACK_S`` for others due just after it); it then serves each member that has
something ready, or is due, exactly as a lone agent's loop serves its own after its
``select`` (:meth:`VehicleAgent.serve`). Commands still run on zenoh's thread under the
member's own lock and wake the loop through the member's socket. The members' checks for
another agent with their id (:mod:`fabric.presence`) run on one more thread, each every
``CHECK_S`` as a lone agent's, spread over that time.

Failures stay with their vehicle. A link that drops reconnects with the lone agent's
backoff while the others fly on. An exception raised for one vehicle (its core, its
shell, on the loop or on a zenoh thread) is logged with the vehicle's id and
traceback, and that vehicle's agent is taken down as a lone agent that crashed would be
(its token withdrawn, its link closed, no stop action: the autopilot flies on as it
was) and started afresh ``RESTART_S`` later, as systemd restarts a lone agent
(``Restart=always``); the delay doubles while it keeps failing. Log lines written while
the loop or a callback works for one vehicle start with ``vehicle <id>:``
(:class:`~vehicles.agent.member.VehicleTag`).
"""

from __future__ import annotations

import contextlib
import gc
import heapq
import itertools
import logging
import math
import resource
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from typing import Any

import zenoh

from fabric import discovery, presence
from fabric.discovery import Directory
from fabric.session import fleet_of
from vehicles.agent.config import VehicleConfig
from vehicles.agent.link import LinkError, Transport, open_transport
from vehicles.agent.member import Member, working_for

log = logging.getLogger(__name__)
READ, WRITE = selectors.EVENT_READ, selectors.EVENT_WRITE
MAX_WAIT_S = 0.5  # a member is looked at this often at least (a lone agent's longest wait)
# a timer waits this much for others due just after it, to be served on one wake-up (as the
# simulator batches its vehicles' ticks): on a busy VM code that follows an idle pause runs
# several times slower, so fewer, fuller turns cost less
TIMER_SLACK_S = 0.002
RESTART_S = (2.0, 4.0, 8.0, 16.0, 30.0)  # after a vehicle's failure, doubling while it fails
HEALTHY_S = 60.0  # a vehicle that ran this long since its restart starts the delays over
CONNECTORS = 8  # threads opening links at once
FDS_PER_VEHICLE = 8  # wake-up pairs, link, ground-station ports, with room to spare


def allow_files(vehicles: int) -> None:
    """Raise the soft limit of open files to what ``vehicles`` need (up to the hard one)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = 256 + FDS_PER_VEHICLE * vehicles
    if soft != resource.RLIM_INFINITY and soft < need:
        top = need if hard == resource.RLIM_INFINITY else min(need, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (top, hard))
        if top < need:
            log.warning("open files limited to %d; %d vehicles may need %d (ulimit -n)",
                        top, vehicles, need)  # fmt: skip


def check_vacant(session: zenoh.Session, ids: list[str], fleet: str) -> None:
    """Raise :class:`~fabric.presence.DuplicateVehicleError` if any of ``ids`` is online
    (two queries for them all, rather than two per vehicle)."""
    online, _agents = discovery.snapshot(session, presence.QUERY_TIMEOUT_S, agents=False)
    others = presence.answers(session)
    taken = sorted(set(ids) & ({*online} | {a.vehicle for a in others}), key=ids.index)
    if not taken:
        return
    who = ", ".join(sorted({presence.describe(a.identity) for a in others
                            if a.vehicle in taken})) or "sessions that did not answer"  # fmt: skip
    raise presence.DuplicateVehicleError(
        f"vehicle {', '.join(taken)} already online in fleet {fleet}: run by {who}; stop "
        "it first, or leave it out of --ids (or use another --fleet)"
    )


class Swarm:
    """The vehicles of ``configs`` served by one loop on one session (see the module)."""

    def __init__(
        self, session: zenoh.Session, configs: list[VehicleConfig], *, trace: bool = False
    ) -> None:
        ids = [c.id for c in configs]
        check_vacant(session, ids, fleet_of(session))
        allow_files(len(configs))
        self.session = session
        self.trace = trace
        self.configs = {c.id: c for c in configs}
        self.stop = threading.Event()
        self.members: dict[str, Member] = {}
        self.failures: dict[str, int] = dict.fromkeys(ids, 0)
        self.selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        for sock in (self._wake_r, self._wake_w):
            sock.setblocking(False)
        self.selector.register(self._wake_r, READ, None)
        self._pool = ThreadPoolExecutor(CONNECTORS, thread_name_prefix="uav-link")
        self._opened: deque[tuple[Member, Future[Transport]]] = deque()
        self._timers: list[tuple[float, int, Member]] = []
        self._order = itertools.count()
        self._backlog: set[Member] = set()
        self._restarts: list[tuple[float, str]] = []
        # called on the loop thread when a vehicle's autopilot is first heard: (its id,
        # whether every vehicle's now has been)
        self.on_ready: Callable[[str, bool], None] | None = None
        self._heard: set[str] = set()
        self._asking = threading.Thread(target=self._presence, name="uav-presence", daemon=True)
        self.directory = Directory(session, self._on_liveliness)
        try:
            for cfg in configs:
                self._add(cfg)
        except BaseException:
            self.close()
            raise

    def _add(self, cfg: VehicleConfig) -> None:
        with working_for(cfg.id):
            member = Member(self.session, cfg, self.trace, self.directory)
        if cfg.id not in self._heard:
            member.on_ready = partial(self._ready, cfg.id)
        self.members[cfg.id] = member
        self._watch(member)
        self._schedule(member, member.started_at - 1.0)  # at once: its link, its timers

    def _ready(self, vid: str) -> None:
        self._heard.add(vid)
        if self.on_ready is not None:
            self.on_ready(vid, len(self._heard) == len(self.configs))

    # --- zenoh's and the connectors' threads ---------------------------------------------

    def _on_liveliness(self, kind: str, name: str, online: bool) -> None:
        if kind != "agent":
            return  # only agents' comings and goings concern a vehicle's core
        for member in list(self.members.values()):
            member.guarded(member._on_liveliness, kind, name, online)

    def _presence(self) -> None:
        """Each vehicle's check for another agent with its id, every ``CHECK_S`` as a lone
        agent's, spread over that time and off the loop: a zenoh query can block for a
        while on a busy machine, and the loop must not wait on it."""
        while not self.stop.is_set():
            members = list(self.members.values())
            pause = presence.CHECK_S / max(len(members), 1)
            for member in members:
                if self.stop.wait(pause):
                    return
                if not member.failed:
                    member.conflicts.ask()

    def _on_opened(self, member: Member, future: Future[Transport]) -> None:
        self._opened.append((member, future))
        with contextlib.suppress(BlockingIOError):  # already awake
            self._wake_w.send(b"\0")

    # --- the loop ------------------------------------------------------------------------

    def run(self) -> None:
        log.info("%d vehicles, one loop: %s", len(self.members), ", ".join(self.members))
        gc.freeze()  # as a lone agent: what exists now lives as long as we do
        self._asking.start()
        while not self.stop.is_set():
            self._turn()
        self._stop_safely()
        self.close()

    def _turn(self) -> None:
        """Wait for the next event of any member, then serve every member concerned."""
        events = self.selector.select(self._timeout(time.monotonic()))
        ready: dict[Member, tuple[list[Any], list[Any]]] = {}
        for key, mask in events:
            member = key.data
            if member is None:
                with contextlib.suppress(BlockingIOError):
                    self._wake_r.recv(65536)
                continue
            readable, writable = ready.setdefault(member, ([], []))
            if mask & READ:
                readable.append(key.fileobj)
            if mask & WRITE:
                writable.append(key.fileobj)
        for member in self._take_opened():
            ready.setdefault(member, ([], []))
        now = time.monotonic()
        timers = self._timers
        while timers and timers[0][0] <= now:
            due, _, member = heapq.heappop(timers)
            if member.due == due:
                member.due = math.inf
                ready.setdefault(member, ([], []))
        for member in self._backlog:
            ready.setdefault(member, ([], []))
        for member, (readable, writable) in ready.items():
            self._serve(member, readable, writable)
        if self._restarts and not self.stop.is_set():
            self._restart_due(time.monotonic())

    def _timeout(self, now: float) -> float:
        if self._backlog or self._opened:
            return 0.0
        due = self._timers[0][0] + TIMER_SLACK_S if self._timers else now + MAX_WAIT_S
        if self._restarts:
            due = min(due, *(at for at, _ in self._restarts))
        return min(max(due - now, 0.0), MAX_WAIT_S)

    def _serve(self, member: Member, readable: list[Any], writable: list[Any]) -> None:
        if self.members.get(member.config.id) is not member:
            return  # retired earlier in this turn
        now = time.monotonic()
        if member.link is None and not member.connecting and now >= member._retry_at:
            self._connect(member)
        member.guarded(self._serve_member, member, readable, writable, now)
        if member.failed:
            self._retire(member, now)

    def _serve_member(
        self, member: Member, readable: list[Any], writable: list[Any], now: float
    ) -> None:
        member.serve(readable, writable)
        gcs = member.gcs
        if gcs is not None and (waiting := gcs.writable()):
            # what the link's read left for the ground stations, sent now rather than on
            # the next turn (a lone agent's next select returns at once for it)
            gcs.serve([], waiting, member._to_autopilot)
        self._watch(member)
        self._schedule(member, now)

    def _watch(self, member: Member) -> None:
        """The selector watches what the member's loop would ``select`` on, as it is now."""
        link, gcs = member.link, member.gcs
        pending = link is not None and link.pending > 0
        ports = (tuple(gcs.ports), len(gcs.servers), bool(gcs.writable())) if gcs else None
        if (link, pending, ports) == member.watching:
            return  # as it was (most turns): nothing to tell the selector
        member.watching = (link, pending, ports)
        want: dict[Any, int] = {member._wake_r: READ}
        if link is not None:
            want[link] = READ | (WRITE if pending else 0)
        if gcs is not None:
            for port in gcs.fds():
                want[port] = READ
            for port in gcs.writable():
                want[port] = want.get(port, 0) | WRITE
        have = member.registered
        for gone in have.keys() - want.keys():
            with contextlib.suppress(KeyError, ValueError):
                self.selector.unregister(gone)
        for obj, events in want.items():
            if obj not in have:
                self.selector.register(obj, events, member)
            elif have[obj] != events:
                self.selector.modify(obj, events, member)
        member.registered = want

    def _schedule(self, member: Member, now: float) -> None:
        with member.lock:
            due = member.core.next_deadline()
        if member.link is None and not member.connecting:
            due = min(due, member._retry_at)
        due = min(due, now + MAX_WAIT_S)
        if member.outbox or member.telemetry:
            self._backlog.add(member)
        else:
            self._backlog.discard(member)
        if due != member.due:
            member.due = due
            heapq.heappush(self._timers, (due, next(self._order), member))

    # --- links -----------------------------------------------------------------------

    def _connect(self, member: Member) -> None:
        member.connecting = True
        future = self._pool.submit(open_transport, member.endpoint_spec)
        future.add_done_callback(partial(self._on_opened, member))

    def _take_opened(self) -> list[Member]:
        """The links the connectors opened (or failed to): each to its member."""
        served = []
        while self._opened:
            member, future = self._opened.popleft()
            member.connecting = False
            exc = future.exception()
            if self.members.get(member.config.id) is not member:
                if exc is None:
                    future.result().close()  # its vehicle was retired meanwhile
                continue
            if isinstance(exc, LinkError):
                member.guarded(member._link_failed, exc)
            elif exc is not None:
                with working_for(member.config.id):
                    log.error("opening the link failed", exc_info=exc)
                member.fail(f"{type(exc).__name__}: {exc}")
            else:
                member.guarded(member._link_opened, future.result())
            served.append(member)
        return served

    # --- failures --------------------------------------------------------------------

    def _retire(self, member: Member, now: float) -> None:
        """Take a failed vehicle's agent down and have it started afresh later."""
        vid = member.config.id
        for obj in member.registered:
            with contextlib.suppress(KeyError, ValueError):
                self.selector.unregister(obj)
        member.registered, member.watching = {}, ()
        member.due = math.inf
        self._backlog.discard(member)
        del self.members[vid]
        with working_for(vid):
            try:
                member.close()
            except Exception:  # its failure may have left it half closed: carry on
                log.exception("closing after its failure")
        if now - member.started_at > HEALTHY_S:
            self.failures[vid] = 0
        self.failures[vid] += 1
        delay = RESTART_S[min(self.failures[vid], len(RESTART_S)) - 1]
        self._restarts.append((now + delay, vid))
        log.error("vehicle %s: its agent failed (%s); restarting it in %g s, the others fly on",
                  vid, member.failed, delay)  # fmt: skip

    def _restart_due(self, now: float) -> None:
        due = [vid for at, vid in self._restarts if at <= now]
        self._restarts = [(at, vid) for at, vid in self._restarts if at > now]
        for vid in due:
            try:
                self._add(self.configs[vid])
            except Exception:  # e.g. a port still held: try again later
                log.exception("vehicle %s: restart failed", vid)
                self._restarts.append((now + RESTART_S[-1], vid))
                continue
            log.warning("vehicle %s: agent restarted (failure %d)", vid, self.failures[vid])

    # --- stopping --------------------------------------------------------------------

    def _stop_safely(self) -> None:
        """As a lone agent stops, every vehicle at once: no more commands, every command
        ended, an airborne copter given its ``on_stop`` action, waited for up to its
        ``stop_wait_s``."""
        now = time.monotonic()
        acting: list[Member] = []
        for member in list(self.members.values()):
            member.guarded(self._stop_one, member, now, acting)
        deadline = now + max((m.config.stop_wait_s for m in acting), default=0.0)
        waiting = acting
        while waiting and time.monotonic() < deadline:
            self._turn()
            waiting = [m for m in waiting if not m.failed and not _settled(m)]
        for member in acting:
            if not member.failed:
                member.guarded(member.report_stop)

    def _stop_one(self, member: Member, now: float, acting: list[Member]) -> None:
        with member.lock:
            member._dispatch(member.core.handle_stop(now))
            action = member.core.stop_action
        member._publish()
        if action is not None:
            acting.append(member)

    def close(self) -> None:
        for member in list(self.members.values()):
            with working_for(member.config.id):
                try:
                    member.close()
                except Exception:  # the others still close
                    log.exception("closing")
        self.members.clear()
        if self._asking.is_alive():
            self._asking.join(timeout=presence.CHECK_S)
        self.directory.close()
        self._pool.shutdown(wait=False, cancel_futures=True)
        while self._opened:
            _member, future = self._opened.popleft()
            if future.exception() is None:
                future.result().close()
        self.selector.close()
        self._wake_r.close()
        self._wake_w.close()


def _settled(member: Member) -> bool:
    with member.lock:
        return member.core.stop_settled()
