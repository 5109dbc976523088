"""The client API agents and operators use: command vehicles, follow their telemetry.

    with open_session(profile) as session:
        uav = Client(session, source="croprow")
        ack = uav.send("1", "takeoff", {"alt_m": 2}).wait(30)
        uav.subscribe_telemetry("1", "position", lambda vid, topic, sample: ...)
        state = uav.state("1")

One subscription on ``uav/*/ack/<source>`` serves every command the client sends, so a
handle never misses its ack (the subscription is declared before the first put, on the
same transport). Callbacks run on zenoh's threads and must return quickly.

With a ``signer`` (``fabric.signing``), every command carries the source's signature (in
front of its payload) and
only acks signed with the source's secret count: any other ack on the source's key is
ignored and counted in ``forged_acks``.
"""

from __future__ import annotations

import itertools
import logging
import secrets
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import msgspec
import zenoh

from fabric import discovery, keys, messages, signing
from fabric.errors import DecodeError, FabricError, InvalidKeyError
from fabric.messages import Ack, Command, Encoding, Telemetry, VehicleState
from fabric.redelivery import Redelivery
from fabric.resend import ResendPolicy

log = logging.getLogger(__name__)

BLOCK = zenoh.CongestionControl.BLOCK  # commands are never dropped under load
TelemetryCallback = Callable[[str, str, Telemetry], None]  # (vehicle, topic, sample)


class AckTimeoutError(FabricError):
    """No terminal ack arrived in time."""


_HANDLES = threading.Lock()  # guards every handle's acks and callbacks (rarely contended)
MAX_CACHED_KEYS = 256
DEFAULT_RESEND = ResendPolicy()


class GuardedCallback:
    """A user's callback run on zenoh's threads: an exception it raises stays here. The
    first is logged with its context (where, which callback) and traceback; later ones
    are only counted in ``errors``, so a broken callback does not log on every sample."""

    def __init__(self, callback: Callable[..., object], where: str) -> None:
        self.callback = callback
        self.where = where
        self.errors = 0
        self.name = getattr(callback, "__qualname__", None) or type(callback).__qualname__

    def __call__(self, *args: Any, at: str = "") -> None:
        """Run the callback on ``args`` (``at``: the key of the sample it is given)."""
        try:
            self.callback(*args)
        except Exception:  # user code: it must not unwind into zenoh's thread
            self.errors += 1
            if self.errors == 1:
                log.exception("callback %s on %s raised; logged once, later errors are "
                              "counted only", self.name, at or self.where)  # fmt: skip


class CommandHandle:
    """One sent command; resolves to its terminal ack."""

    def __init__(self, vehicle: str, name: str, command: Command) -> None:
        self.vehicle = vehicle
        self.name = name
        self.command = command
        self.sent_at = time.monotonic()
        self.acks: list[Ack] = []  # every status change, in arrival order
        self._terminal: Ack | None = None
        # held until the terminal ack is in: a bare lock is the cheapest event there is
        # (a threading.Event is a Condition around a lock), and `send` makes one per command
        self._gate = threading.Lock()
        self._gate.acquire()
        self._callbacks: list[Callable[[Ack], None]] = []
        self.payload = b""  # as first sent (unsigned): a re-send puts these bytes again
        self.sends = 1  # times put (re-sends included)
        self.unanswered = False  # its TTL ended with no ack at all: the client's expired

    @property
    def id(self) -> str:
        return self.command.id

    @property
    def ack(self) -> Ack | None:
        """The terminal ack, once it arrived."""
        return self._terminal

    def done(self) -> bool:
        return self._terminal is not None

    def wait(self, timeout_s: float | None = None) -> Ack:
        """The terminal ack; raises :class:`AckTimeoutError` when none came in time."""
        if self._terminal is None:
            timeout = -1.0 if timeout_s is None else max(0.0, timeout_s)
            if not self._gate.acquire(timeout=timeout):
                raise AckTimeoutError(
                    f"no terminal ack for {self.name} {self.id} from vehicle {self.vehicle} "
                    f"within {timeout_s} s"
                )
            self._gate.release()  # let any other waiter through too
        ack = self._terminal
        assert ack is not None
        return ack

    def add_done_callback(self, callback: Callable[[Ack], None]) -> None:
        guarded = GuardedCallback(callback, f"the ack of {self.name} {self.id} from "
                                            f"vehicle {self.vehicle}")  # fmt: skip
        with _HANDLES:
            if self._terminal is None:
                self._callbacks.append(guarded)
                return
        guarded(self.wait(0))

    def _deliver(self, ack: Ack) -> None:
        with _HANDLES:
            if self._terminal is not None:
                return  # a second terminal ack would be a vehicle bug; keep the first
            self.acks.append(ack)
            if not ack.terminal:
                return
            self._terminal = ack
            callbacks, self._callbacks = self._callbacks, []
        self._gate.release()
        for callback in callbacks:
            callback(ack)


class FleetHandle:
    """A command to many vehicles: one handle per vehicle."""

    def __init__(self, handles: dict[str, CommandHandle]) -> None:
        self.handles = handles

    def wait(self, timeout_s: float) -> dict[str, Ack | None]:
        """Terminal ack per vehicle (None for those that did not answer in time)."""
        deadline = time.monotonic() + timeout_s
        out: dict[str, Ack | None] = {}
        for vehicle, handle in sorted(self.handles.items()):
            try:
                out[vehicle] = handle.wait(max(0.0, deadline - time.monotonic()))
            except AckTimeoutError:
                out[vehicle] = None
        return out


class Client:
    """Send commands as ``source`` and read vehicles' telemetry and state."""

    def __init__(
        self,
        session: zenoh.Session,
        source: str = "anonymous",
        *,
        priority: int = 0,
        encoding: Encoding = "msgpack",
        signer: signing.Signer | None = None,
        resend: ResendPolicy | None = DEFAULT_RESEND,
    ) -> None:
        """``resend``: when an unanswered command is sent again (``fabric.resend``);
        None: never."""
        self.session = session
        self.source = keys.validate_name(source, "source")
        if signer is not None and signer.source != self.source:
            raise FabricError(f"a signer for {signer.source!r} cannot sign as {self.source!r}")
        self.signer = signer
        self.forged_acks = 0
        self.priority = priority
        self.encoding = encoding
        self._prefix = secrets.token_hex(4)
        self._counter = itertools.count(1)
        self._pending: dict[tuple[str, str], CommandHandle] = {}
        self._lock = threading.Lock()
        # one declared publisher per command key: cheaper per put than a key string, and
        # the key is validated once, not on every send
        self._publishers: dict[tuple[str, str], zenoh.Publisher] = {}
        self._signed_keys: dict[tuple[str, str], str] = {}
        self._ack_vehicles: dict[str, str] = {}  # ack key -> vehicle
        self._subs: list[Any] = [
            session.declare_subscriber(keys.ack(keys.ALL, self.source), self._on_ack)
        ]
        self._redelivery = (
            None if resend is None else Redelivery(session, self._resend, self._expire, resend)
        )

    # --- commands ------------------------------------------------------------------------

    def new_id(self) -> str:
        return f"{self._prefix}-{next(self._counter)}"

    def _command(self, args: dict[str, Any] | msgspec.Struct | None, **kw: Any) -> Command:
        if isinstance(args, msgspec.Struct):
            args = msgspec.structs.asdict(args)
        return Command(
            id=kw.get("id") or self.new_id(),
            source=self.source,
            args=dict(args or {}),
            priority=self.priority if kw.get("priority") is None else kw["priority"],
            ttl_s=kw.get("ttl_s"),
            issued_at=time.time(),
        )

    def send(
        self,
        vehicle: str,
        name: str,
        args: dict[str, Any] | msgspec.Struct | None = None,
        *,
        priority: int | None = None,
        ttl_s: float | None = None,
        id: str | None = None,
    ) -> CommandHandle:
        """Publish ``name`` to one vehicle; the handle resolves to its terminal ack."""
        publisher = self._publisher(vehicle, name)
        command = self._command(args, priority=priority, ttl_s=ttl_s, id=id)
        handle = CommandHandle(vehicle, name, command)
        with self._lock:
            self._pending[(vehicle, command.id)] = handle
        handle.payload = payload = messages.encode(command, self.encoding)
        if self._redelivery is not None:  # before the put: its ack may beat us back
            self._redelivery.track((vehicle, command.id), vehicle, ttl_s)
        self._put(publisher, (vehicle, name), payload)
        return handle

    def _put(self, publisher: zenoh.Publisher, which: tuple[str, str], payload: bytes) -> None:
        if self.signer is None:
            publisher.put(payload)
        else:  # signed afresh each time: a re-send is no replay of an old signature
            key = self._signed_keys[which]
            publisher.put(self.signer.framed(key, payload, time.time()))

    def _resend(self, key: Any, sends: int) -> None:
        """Put an unanswered command again (on the redelivery thread); a fleet command
        goes again to each vehicle that owes an answer, on its own key."""
        with self._lock:
            handle = self._pending.get(key)
        if handle is None:  # answered meanwhile
            if self._redelivery is not None:
                self._redelivery.forget(key)
            return
        handle.sends = sends
        try:
            which = (handle.vehicle, handle.name)
            self._put(self._publisher(*which), which, handle.payload)
        except zenoh.ZError as exc:  # the session closed under us: nothing can go out
            log.info("re-sends stopped at %s %s: %s", handle.name, handle.id, exc)
            if self._redelivery is not None:
                self._redelivery.close()

    def _expire(self, key: Any, sends: int) -> None:
        """The TTL of ``key`` ended with no ack at all: the client reports it expired."""
        with self._lock:
            handle = self._pending.pop(key, None)
        if handle is None:
            return
        handle.unanswered = True
        ttl = handle.command.ttl_s or 0.0
        detail = (f"no answer from vehicle {handle.vehicle} within its ttl of {ttl:g} s "
                  f"(sent {sends} times): it will not run now, though it may have run "
                  "with its acks lost")  # fmt: skip
        handle._deliver(Ack(id=handle.id, command=handle.name, status="expired",
                            vehicle=handle.vehicle, source=self.source, detail=detail))  # fmt: skip

    def _publisher(self, vehicle: str, name: str) -> zenoh.Publisher:
        publisher = self._publishers.get((vehicle, name))
        if publisher is None:
            key = keys.cmd(keys.validate_id(vehicle), messages.canonical_command(name))
            if len(self._publishers) >= MAX_CACHED_KEYS:
                oldest = next(iter(self._publishers))
                self._publishers.pop(oldest).undeclare()
                self._signed_keys.pop(oldest, None)
            publisher = self.session.declare_publisher(key, congestion_control=BLOCK)
            self._publishers[(vehicle, name)] = publisher
            self._signed_keys[(vehicle, name)] = key  # what a signature names, kept as str
        return publisher

    def send_fleet(
        self,
        name: str,
        args: dict[str, Any] | msgspec.Struct | None = None,
        *,
        vehicles: Iterable[str] | None = None,
        priority: int | None = None,
        ttl_s: float | None = None,
    ) -> FleetHandle:
        """One put on ``uav/*/cmd/<name>``; a handle per vehicle expected to answer.

        ``vehicles`` defaults to those online now (liveliness).
        """
        expected = sorted(vehicles) if vehicles is not None else self.vehicles()
        command = self._command(args, priority=priority, ttl_s=ttl_s)
        handles = {v: CommandHandle(v, name, command) for v in expected}
        with self._lock:
            for vehicle, handle in handles.items():
                self._pending[(vehicle, command.id)] = handle
        key = keys.cmd(keys.ALL, messages.canonical_command(name))
        payload = messages.encode(command, self.encoding)
        for vehicle, handle in handles.items():
            handle.payload = payload
            if self._redelivery is not None:
                self._redelivery.track((vehicle, command.id), vehicle, ttl_s)
        if self.signer is not None:
            payload = self.signer.framed(key, payload, time.time())
        self.session.put(key, payload, congestion_control=BLOCK)
        return FleetHandle(handles)

    def _on_ack(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        if self.signer is not None and not self._genuine(key, payload, sample.attachment):
            return
        try:
            vehicle = self._ack_vehicles.get(key) or self._ack_vehicle(key)
            ack = messages.decode(payload, Ack)
        except (DecodeError, InvalidKeyError) as exc:
            log.warning("dropping ack on %s: %s", sample.key_expr, exc)
            return
        with self._lock:
            # a terminal ack ends the command: forget it (a second one finds nothing)
            if ack.terminal:
                handle = self._pending.pop((vehicle, ack.id), None)
            else:
                handle = self._pending.get((vehicle, ack.id))
        if handle is not None:
            if self._redelivery is not None:
                self._redelivery.acked((vehicle, ack.id), ack.terminal)
            handle._deliver(ack)

    def _genuine(self, key: str, payload: bytes, attachment: zenoh.ZBytes | None) -> bool:
        assert self.signer is not None
        data = attachment.to_bytes() if attachment is not None else None
        if self.signer.ack_is_genuine(key, payload, data):
            return True
        self.forged_acks += 1
        if self.forged_acks <= 10 or self.forged_acks % 1000 == 0:
            # what it claims, for the one who reads the log: a vehicle that can't check a
            # command (an untrusted source, a bad signature) can't sign its refusal either
            try:
                said = messages.decode(payload, Ack)
                claim = f"{said.id} {said.status}: {said.detail}"
            except DecodeError:
                claim = "undecodable"
            log.warning("ignoring an ack on %s not signed for %s (%d so far), it says %s",
                        key, self.source, self.forged_acks, claim)  # fmt: skip
        return False

    def _ack_vehicle(self, key: str) -> str:
        """The vehicle of an ack key, parsed once per key (a vehicle answers on one)."""
        vehicle = keys.parse(key).vehicle
        if len(self._ack_vehicles) >= MAX_CACHED_KEYS:
            self._ack_vehicles.clear()
        self._ack_vehicles[key] = vehicle
        return vehicle

    # --- telemetry, state, discovery ------------------------------------------------------

    def subscribe_telemetry(
        self, vehicle: str, topic: str, callback: TelemetryCallback
    ) -> zenoh.Subscriber[None]:
        """Telemetry of one vehicle or ``'*'``, one topic or ``'*'``; decoded samples."""
        key = keys.telemetry(vehicle, topic)
        user = GuardedCallback(callback, key)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                parsed = keys.parse(str(sample.key_expr))
                kind = messages.TELEMETRY_TYPES[parsed.name]
                value = messages.decode(sample.payload.to_bytes(), kind)
            except (DecodeError, InvalidKeyError, KeyError) as exc:
                log.warning("dropping telemetry on %s: %s", sample.key_expr, exc)
                return
            user(parsed.vehicle, parsed.name, value, at=str(sample.key_expr))

        sub = self.session.declare_subscriber(key, on_sample)
        self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: zenoh.Subscriber[None]) -> None:
        """Undeclare a subscription :meth:`subscribe_telemetry` made (once; later: nothing)."""
        if sub in self._subs:
            self._subs.remove(sub)
            sub.undeclare()

    def states(self, vehicle: str = keys.ALL, timeout_s: float = 2.0) -> dict[str, VehicleState]:
        """Query ``uav/<id>/state`` (``'*'`` for the fleet): state per vehicle that answered."""
        out: dict[str, VehicleState] = {}
        for reply in self.session.get(keys.state(vehicle), timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                state = messages.decode(reply.ok.payload.to_bytes(), VehicleState)
            except DecodeError as exc:
                log.warning("dropping state reply from %s: %s", reply.ok.key_expr, exc)
                continue
            out[state.vehicle] = state
        return out

    def state(self, vehicle: str, timeout_s: float = 2.0) -> VehicleState:
        """The full state of one vehicle; raises :class:`FabricError` if it does not answer."""
        found = self.states(keys.validate_id(vehicle), timeout_s)
        if vehicle not in found:
            raise FabricError(f"vehicle {vehicle} did not answer a state query in {timeout_s} s")
        return found[vehicle]

    def vehicles(self, timeout_s: float = 1.0) -> list[str]:
        """Vehicles online now (liveliness)."""
        return discovery.snapshot(self.session, timeout_s)[0]

    def close(self) -> None:
        if self._redelivery is not None:
            self._redelivery.close()
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
