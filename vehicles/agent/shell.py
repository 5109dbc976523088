"""The vehicle agent's shell: zenoh and the autopilot link around the core.

Threads. A command runs up to its first MAVLink write on the thread zenoh delivers it on,
zenoh's network thread (``VehicleEndpoint(direct=True)``): decode, checks, executor, the
handler's first step and the write, with no thread switch in between. Every call into the
core, from any thread, holds ``lock``, writes the MAVLink the core asked for before
letting go (the autopilot gets messages in the core's order; a write never blocks, see
:mod:`vehicles.agent.link`) and appends everything else to ``outbox``. Only the loop thread
empties the outbox — acks, telemetry, log records, in the order the core made them —
because a put may block and zenoh's threads must not. The loop also reads the autopilot
link, runs the core's timers, flushes what the link did not take at once, and reconnects
the link with exponential backoff (:mod:`vehicles.agent.reconnect`: 0.5 s doubling to 5 s,
and a log line for what it sees, not for every attempt), telling the core when it dropped.

Under a flood (thousands of commands from invented sources) the outbox grows faster than
it empties; the loop then publishes at most ``PUBLISH_BATCH`` of it per turn, between
its reads of the link and its timers (so neither the link-loss detection nor the
heartbeat waits for the backlog), and telemetry made meanwhile skips the backlog, with
the acks of the controlling source and of trusted ones: the position and the controller's
answers stay on time while the other acks catch up. The flight log is a
:class:`~vehicles.agent.flightlog.FlightLog` (rotated under ``log_max_bytes``).

``trace`` (``uav vehicle --trace-executed``, for ``uav bench``) adds instrumentation: an
``executed`` record (id, source, unix time the handler's first MAVLink message was on the
link) on ``uav/<id>/data/vehicle/executed``, an echo of bench pings (their receive time,
taken on the same network thread as a command's) on ``.../vehicle/pong``, and a
per-topic counter attached to every telemetry sample.

One vehicle, one agent (:mod:`fabric.presence`): before it declares anything, the agent
refuses to start if its id is already online in its fleet; while it runs, the loop asks
every ``CHECK_S`` seconds whether another agent answers for its id, and the core puts the
answer on ``status.conflict``.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from fabric import keys, messages, presence
from fabric.discovery import Directory
from fabric.endpoint import VehicleEndpoint, delivery
from fabric.messages import AgentIdentity, AgentStatus, LogRecord, VehicleState
from fabric.session import fleet_of
from vehicles import mavlink as mav
from vehicles.agent import fabricport, mavsigning, registry
from vehicles.agent.commands import library, queries
from vehicles.agent.config import VehicleConfig
from vehicles.agent.core import AckPublish, Effect, Executed, MavOut, TelemetryOut, VehicleCore
from vehicles.agent.flightlog import FlightLog
from vehicles.agent.flow import Emit
from vehicles.agent.gcs import GcsPorts
from vehicles.agent.link import (
    LinkClosedError,
    LinkError,
    Transport,
    open_transport,
    parse_endpoint,
)
from vehicles.agent.reconnect import Reconnect

log = logging.getLogger(__name__)
PUBLISH_BATCH = 256  # outbox entries published per turn of the loop at most
BACKLOG = 64  # outbox entries beyond which telemetry skips the queue
CONTROL_TOPIC = "control"  # uav/<id>/data/vehicle/control: stop_agents notices


def default_log_path(vehicle: str) -> Path:
    """``$XDG_STATE_HOME/uav-fabric/flight-<id>.log`` (``~/.local/state/...``)."""
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return base / "uav-fabric" / f"flight-{vehicle}.log"


class VehicleAgent:
    def __init__(
        self,
        session: zenoh.Session,
        config: VehicleConfig,
        *,
        trace: bool = False,
        directory: Directory | None = None,
        vacant: bool = False,
    ):
        """``directory``: a liveliness view shared with other agents of this process, which
        calls ``_on_liveliness`` for this one (else the agent makes its own); ``vacant``:
        the caller already found the id vacant (:func:`fabric.presence.check_vacant`)."""
        fleet = fleet_of(session)
        if not vacant:
            presence.check_vacant(session, config.id, fleet)  # before our token and queryable
        registry.load_plugins(config.plugins)
        assert library.MODULES  # the built-in commands are registered
        self.session = session
        self.config = config
        self.endpoint_spec = parse_endpoint(config.autopilot)
        self.trace = trace
        self.core = VehicleCore(config, time.monotonic(), wall=time.time(), fleet=fleet)
        self.lock = threading.Lock()  # the core, the link and the codec's sequence number
        # what the core's calls left to publish, in their order (deque: thread-safe ends)
        self.outbox: deque[Callable[[], None]] = deque()
        self.telemetry: deque[Callable[[], None]] = deque()  # past a backlog of the outbox
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._wake_pending = False  # a wake-up byte was sent and not yet read
        self.stop = threading.Event()
        self.link: Transport | None = None
        self._link_error = ""  # a write failed (on any thread): the loop drops the link
        self.mavsign = mavsigning.load(config.mavlink_key, time.time())
        self._unkeyed = mavsigning.UnkeyedWatch()
        self.codec = self._new_codec(config.system_id or 1)
        self._retry_at = 0.0
        self.reconnect = Reconnect(str(self.endpoint_spec))
        # called once, on the loop thread, when the autopilot is first heard (the CLI's
        # "ready" line: commands can run from then on)
        self.on_ready: Callable[[], None] | None = None
        self.gcs = GcsPorts(config.gcs) if config.gcs else None  # the MAVLink router
        self.gcs = fabricport.attach(session, config, fleet, self.gcs)  # and uav gcs
        self.log_path = Path(config.log_path) if config.log_path else default_log_path(config.id)
        self.flight_log = FlightLog(self.log_path, config.log_max_bytes, config.log_keep)
        self.identity = AgentIdentity(host=socket.gethostname(), pid=os.getpid(),
                                      zid=str(session.zid()), fleet=fleet)  # fmt: skip
        self.conflicts = presence.ConflictWatch(session, config.id, self.identity.zid,
                                                self._on_conflict)  # fmt: skip
        self._next_check = time.monotonic() + presence.CHECK_S
        self.endpoint = VehicleEndpoint(
            session, config.id, self._on_command, self._state, sequence=trace, direct=True
        )
        self._own_directory = directory is None
        self.directory = directory or Directory(session, self._on_liveliness)
        self._echo = session.declare_subscriber(
            keys.data(config.id, "bench", "ping"), delivery(self._on_ping, direct=True)
        ) if trace else None  # fmt: skip

    # --- zenoh threads: the core under the lock, and return -----------------------------

    def _wake(self) -> None:
        if self._wake_pending:
            return  # the loop will see the outbox before it sleeps again (one syscall saved)
        self._wake_pending = True
        with contextlib.suppress(BlockingIOError):  # already awake
            self._wake_w.send(b"\0")

    def _on_command(
        self, name: str, payload: bytes, _received: float, key_expr: str, signature: bytes | None
    ) -> None:
        wall = time.time()
        with self.lock:
            effects = self.core.handle_command(
                name, payload, time.monotonic(), wall, key_expr, signature
            )
            self._dispatch(effects, wall)
        if effects:  # nothing to publish (a refusal left unanswered): let the loop sleep
            self._wake()

    def _on_ping(self, sample: zenoh.Sample) -> None:
        """Bench floor (with ``trace``): the bare put -> subscriber callback time, echoed
        by the loop thread."""
        at = time.time()
        try:
            record = dict(msgspec.msgpack.decode(sample.payload.to_bytes()), at=at)
        except (msgspec.DecodeError, TypeError, ValueError):
            return
        key = keys.data(self.config.id, "vehicle", "pong")
        self.outbox.append(partial(self.session.put, key, messages.encode(record)))
        self._wake()

    def _on_liveliness(self, kind: str, name: str, online: bool) -> None:
        if kind == "agent":
            with self.lock:
                self._dispatch(self.core.handle_agent(name, online, time.monotonic()))
            self._wake()

    def _on_conflict(self, text: str) -> None:
        with self.lock:
            self._dispatch(self.core.handle_conflict(text, time.monotonic()))
        self._wake()

    def _state(self) -> VehicleState:
        with self.lock:
            state = self.core.state(time.monotonic())
        state.agent = self.identity
        return state

    # --- effects (under the lock) -------------------------------------------------------

    def _dispatch(self, effects: list[Effect], received: float | None = None) -> None:
        """The core's MAVLink written now, the rest queued for the loop thread in order.

        ``received``: when the command these effects answer arrived (for the trace)."""
        for eff in effects:
            if isinstance(eff, MavOut):
                self._write(eff.msg)
        written = time.time()
        out = self.outbox
        lane = self.telemetry if len(out) > BACKLOG else out  # on time, whatever waits
        for eff in effects:
            if isinstance(eff, AckPublish):
                first = lane is not out and self.core.answers_first(eff.ack.source)
                (lane if first else out).append(partial(self._publish_ack, eff))
            elif isinstance(eff, TelemetryOut):
                lane.append(partial(self.endpoint.publish_telemetry, eff.topic, eff.sample))
            elif isinstance(eff, Emit):
                if eff.kind == "log":  # the log command refuses past a backlog (memory)
                    shared = self.core.shared
                    shared[queries.LOG_BACKLOG] = shared.get(queries.LOG_BACKLOG, 0) + 1
                out.append(partial(self._emit, eff))
            elif isinstance(eff, Executed) and self.trace:
                out.append(partial(self._trace, eff, written, received))

    def _write(self, msg: Any) -> None:
        if self.link is None or self._link_error:
            return
        try:
            self.link.write(self.codec.encode(msg))
        except LinkClosedError as exc:
            self._link_error = str(exc)

    # --- the loop -----------------------------------------------------------------------

    def run(self) -> None:
        log.info("vehicle %s: autopilot %s", self.config.id, self.endpoint_spec)
        # what exists now (modules, the dialect, the registry) lives as long as we do:
        # out of the collector's sight, a full collection no longer walks it (p99 latency)
        gc.freeze()
        while not self.stop.is_set():
            self._ensure_link()
            self._turn()
        self._stop_safely()
        self.close()

    def _stop_safely(self) -> None:
        """Before exiting: no more commands, and an airborne copter given the configured
        ``on_stop`` action, waiting up to ``stop_wait_s`` for the autopilot to show it."""
        with self.lock:
            self._dispatch(self.core.handle_stop(time.monotonic()))
            action = self.core.stop_action
        self._publish()
        if action is None:
            return
        deadline = time.monotonic() + self.config.stop_wait_s
        while time.monotonic() < deadline:
            with self.lock:
                if self.core.stop_settled():
                    break
            self._turn()
        self.report_stop()

    def report_stop(self) -> None:
        """Log whether the autopilot showed the stop action within ``stop_wait_s``."""
        action = self.core.stop_action
        assert action is not None
        with self.lock:
            settled, mode = self.core.stop_settled(), self.core.model.mode
        if settled:
            log.warning("stopping: %s commanded, the autopilot shows %s", action.command, mode)
        else:
            log.error("stopping: the autopilot did not show %s within %g s (still %s)",
                      action.command, self.config.stop_wait_s, mode)  # fmt: skip

    def _turn(self) -> None:
        """Wait for the next event (a command's leftovers, autopilot bytes, a timer)."""
        with self.lock:
            deadline = self.core.next_deadline()
        now = time.monotonic()
        timeout = max(0.0, min(deadline, self._retry_at or now + 1) - now)
        if self.outbox or self.telemetry:
            timeout = 0.0  # a backlog: go on publishing after a look at the link
        link = self.link
        fds: list[Any] = [self._wake_r] + ([link] if link else [])
        pending = [link] if link is not None and link.pending else []
        if self.gcs is not None:
            fds += self.gcs.fds()
            pending += self.gcs.writable()
        readable, writable, _ = select.select(fds, pending, [], min(timeout, 0.5))
        self.serve(readable, writable)

    def serve(self, readable: list[Any], writable: list[Any]) -> None:
        """A turn's work once the wait is over: what is ready in ``readable`` and
        ``writable`` (this agent's wake-up socket, link and ground-station ports), the
        core's timers, and what they left to publish."""
        link = self.link
        if self._wake_r in readable:
            self._drain_wake()
        if self.gcs is not None:
            self._serve_gcs(self.gcs, readable, writable)
        self._publish()  # acks of the commands run on zenoh's thread: someone waits on them
        if writable:
            self._flush_link()
        if link is not None and link in readable:
            self._read_link(link)
            self._publish()  # a COMMAND_ACK's done ack before the timers' telemetry
        with self.lock:
            self._dispatch(self.core.tick(time.monotonic()))
        if self._link_error:
            self._drop_link(self._link_error)
        self._publish()
        if (now := time.monotonic()) >= self._next_check:
            self._next_check = now + presence.CHECK_S
            self.conflicts.ask()

    def _drain_wake(self) -> None:
        # one read, no second one to learn it is empty (the outbox is emptied next anyway,
        # and wake-ups left over only make the next select return at once)
        with contextlib.suppress(BlockingIOError):
            self._wake_r.recv(65536)
        # after the read: a wake-up skipped since is covered by the publish that follows
        self._wake_pending = False

    def _publish(self) -> None:
        lane = self.telemetry
        while lane:
            lane.popleft()()
        out = self.outbox
        for _ in range(PUBLISH_BATCH):
            if not out:
                return
            out.popleft()()

    def _ensure_link(self) -> None:
        if self.link is not None or time.monotonic() < self._retry_at:
            return
        try:
            link = open_transport(self.endpoint_spec)
        except LinkError as exc:
            self._link_failed(exc)
            return
        self._link_opened(link)

    def _link_failed(self, exc: LinkError) -> None:
        self._say(self.reconnect.refused(str(exc), time.monotonic()))
        self._retry_at = self.reconnect.retry_at

    def _link_opened(self, link: Transport) -> None:
        with self.lock:
            self.link = link
            self._link_error = ""
        self.reconnect.opened(time.monotonic())
        self._retry_at = 0.0
        log.info("connected to the autopilot at %s", self.endpoint_spec)

    @staticmethod
    def _say(line: str | None) -> None:
        if line:
            log.warning("%s", line)

    def _drop_link(self, reason: str) -> None:
        self._say(self.reconnect.closed(reason, time.monotonic()))
        with self.lock:
            if self.link is not None:
                self.link.close()
            self.link = None
            self._link_error = ""
            self._retry_at = self.reconnect.retry_at
            self._dispatch(self.core.handle_link_down(time.monotonic()))

    def _flush_link(self) -> None:
        with self.lock:
            if self.link is None or self._link_error:
                return
            try:
                self.link.flush()
            except LinkClosedError as exc:
                self._link_error = str(exc)

    def _read_link(self, link: Transport) -> None:
        try:
            data = link.read()
        except LinkClosedError as exc:
            self._link_error = self._link_error or str(exc)
            return
        if data:
            self._say(self.reconnect.heard(time.monotonic()))
        msgs = self.codec.parse(data)
        with self.lock:
            was_up = self.core.model.link_up
            self._dispatch(self.core.handle_mavlink(msgs, time.monotonic()))
            sysid = self.core.model.system_id
            if sysid and sysid != self.codec.src_system:
                self.codec = self._new_codec(sysid)
            if self.mavsign is not None:
                self._key_autopilot(self.mavsign, was_up, sysid)
            else:
                self._unkeyed.check(self.codec)
            ready = self.on_ready if self.core.model.link_up else None
            if ready is not None:
                self.on_ready = None
        if ready is not None:
            ready()
        if self.gcs is not None:
            self.gcs.router.agent_is(sysid or self.codec.src_system)
            self.gcs.from_autopilot(msgs)

    def _new_codec(self, system_id: int) -> mav.Codec:
        if self.mavsign is not None:
            return self.mavsign.codec(system_id)
        return mav.Codec(system_id, mav.MAV_COMP_ID_ONBOARD_COMPUTER)

    def _key_autopilot(
        self, mavsign: mavsigning.AutopilotSigning, was_up: bool, sysid: int
    ) -> None:
        """Signing: SETUP_SIGNING when the link came up; the timestamp kept current."""
        mavsign.tick(time.time())
        setup = mavsign.setup_if_up(was_up, self.core.model.link_up, sysid)
        if setup is not None:
            self._write(setup)
        mavsign.check()

    # --- ground stations (the loop thread) ----------------------------------------------

    def _serve_gcs(self, gcs: GcsPorts, readable: list[Any], writable: list[Any]) -> None:
        heard = gcs.serve(readable, writable, self._to_autopilot)
        if heard:
            with self.lock:
                self._dispatch(self.core.handle_gcs(heard, time.monotonic()))

    def _to_autopilot(self, frame: bytes) -> None:
        """A ground station's frame, as it came (its own sequence and signature)."""
        with self.lock:
            if self.link is None or self._link_error:
                return
            try:
                self.link.write(frame)
            except LinkClosedError as exc:
                self._link_error = str(exc)

    # --- what the loop thread publishes -------------------------------------------------

    def _publish_ack(self, eff: AckPublish) -> None:
        if not eff.ack.at:  # a terminal ack sent again to a re-send keeps its time
            eff.ack.at = time.time()
        self.endpoint.publish_ack(eff.ack, eff.encoding, eff.key, self.core.fleet)

    def _trace(self, eff: Executed, written: float, received: float | None) -> None:
        """Bench: when the handler's first MAVLink message was on the link (unix time), and
        when its command arrived (when that call ran it: not for one queued behind others)."""
        record = {"id": eff.request.id, "source": eff.request.source, "at": written}
        if received is not None:
            record["received"] = received
        self.session.put(keys.data(self.config.id, "vehicle", "executed"), messages.encode(record))

    def _emit(self, eff: Emit) -> None:
        if eff.kind == "log" and isinstance(eff.value, LogRecord):
            eff.value.at = time.time()
            try:
                self.flight_log.write(eff.value)
            except OSError as exc:  # a full disk must not stop the vehicle agent
                log.warning("flight log %s not written: %s", self.log_path, exc)
            with self.lock:
                self.core.shared[queries.LOG_BACKLOG] -= 1
        elif eff.kind == "stop_agents":
            notice = AgentStatus(agent="vehicle", vehicle=self.config.id, state="stop_agents",
                                 detail=str(eff.value), at=time.time())  # fmt: skip
            key = keys.data(self.config.id, "vehicle", CONTROL_TOPIC)
            self.session.put(key, messages.encode(notice))

    def close(self) -> None:
        self.conflicts.close()
        if self._echo is not None:
            self._echo.undeclare()
        if self._own_directory:
            self.directory.close()
        self.endpoint.close()
        with self.lock:
            if self.link is not None:
                self.link.close()
                self.link = None
        if self.gcs is not None:
            self.gcs.close()
        self._wake_r.close()
        self._wake_w.close()
