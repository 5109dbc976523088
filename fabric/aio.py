"""The asyncio client: the fleet as a MAVSDK-Python user expects it.

    async with connect("tcp/127.0.0.1:7447", source="script") as fleet:
        v = fleet.vehicle("1")
        await v.takeoff(alt_m=10)           # its result; CommandError with the ack's reason
        async for p in v.position():        # the newest samples, from a bounded queue
            if p.alt_rel_m > 9.5:
                break
        await fleet.rtl()                   # every vehicle online: {id: result}

Theory of operation. The typed methods (``takeoff``, ``goto``, ...) come from the command
registry's schemas (:mod:`fabric.aio_commands`, generated): their arguments are checked
here against the schema before anything is sent (:class:`ArgumentsError` names the
field), and a command the vehicle refuses or cannot do raises the :class:`CommandError`
of its status, carrying the ack and its reason. A command to a vehicle that is not online
raises :class:`~fabric.discovery.NotOnlineError` at once, and one whose vehicle goes
offline before its terminal ack raises it then. Without ``ack_timeout_s`` a command waits
as long as it needs (:func:`fabric.timeouts.timeout_s`: the vehicle's own limit, an RTL
from where the vehicle is, a mission by its length).

Zenoh's threads run none of the user's code: a terminal ack resolves a future through
``call_soon_threadsafe``, and telemetry lands in a :class:`~fabric.mailbox.Mailbox` per
stream (``queue`` samples, newest kept; the rest dropped and counted). Puts happen on the
loop's thread (a put does not wait unless the network is congested), which keeps the
commands of one task in the order it sent them. Plugin commands have no typed method:
``await v.command("photo", count=3)`` sends any command by name.
"""

from __future__ import annotations

import asyncio
import os
import weakref
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager, suppress
from functools import partial
from typing import Any, Generic, TypeVar, cast

import msgspec

from fabric import discovery, keys, messages, session, timeouts
from fabric.aio_commands import SCHEMAS, Commands
from fabric.client import AckTimeoutError, Client, CommandHandle
from fabric.errors import FabricError
from fabric.mailbox import Mailbox, MailboxClosedError
from fabric.messages import (
    Ack,
    Attitude,
    Battery,
    Gps,
    Home,
    Position,
    Status,
    Telemetry,
    VehicleState,
    Velocity,
)
from fabric.signing import Signer

Result = dict[str, Any] | None
T = TypeVar("T")
STATEFUL = frozenset({"land", "rtl", "goto", "set_position", "move_by", "mission_start"})

__all__ = [
    "AckTimeoutError", "ArgumentsError", "CommandError", "CommandExpiredError",
    "CommandFailedError", "CommandRejectedError", "CommandSupersededError", "Fleet",
    "FleetCommandError", "NotOnlineError", "Stream", "Vehicle", "connect",
]  # fmt: skip
NotOnlineError = discovery.NotOnlineError


class ArgumentsError(FabricError, ValueError):
    """Arguments that do not fit the command's schema (checked before sending)."""


class CommandError(FabricError):
    """A terminal ack other than ``done``: ``ack``, its ``status`` and ``reason``."""

    def __init__(self, vehicle: str, ack: Ack) -> None:
        self.vehicle, self.ack, self.status, self.reason = vehicle, ack, ack.status, ack.detail
        super().__init__(f"vehicle {vehicle}: {ack.command} {ack.status}: "
                         f"{ack.detail or 'no reason given'}")  # fmt: skip


class CommandRejectedError(CommandError):
    """Refused before it ran (arguments, safety, access, motion control held by another)."""


class CommandFailedError(CommandError):
    """It ran and did not get there (the autopilot refused, a timeout, a mode change)."""


class CommandExpiredError(CommandError):
    """Older than its ``ttl_s`` when its turn came: never run."""


class CommandSupersededError(CommandError):
    """A newer setpoint from the same source replaced it."""


_BY_STATUS: dict[str, type[CommandError]] = {
    "rejected": CommandRejectedError, "failed": CommandFailedError, "expired": CommandExpiredError,
    "superseded": CommandSupersededError,
}  # fmt: skip


class FleetCommandError(FabricError):
    """A fleet command that was not done everywhere: ``results`` of the vehicles where it
    was, ``errors`` (a :class:`CommandError`, a timeout, offline) of the others."""

    def __init__(self, name: str, results: dict[str, Result], errors: dict[str, Exception]):
        self.results, self.errors = results, errors
        said = "; ".join(f"{v}: {e}" for v, e in sorted(errors.items()))
        super().__init__(f"{name} not done on {len(errors)} of "
                         f"{len(errors) + len(results)} vehicles: {said}")  # fmt: skip


def validate(name: str, args: dict[str, Any]) -> dict[str, Any]:
    """``args`` without its unset (None) values, checked against ``name``'s schema when
    the command is a built-in one, as plain data."""
    plain = msgspec.to_builtins({k: v for k, v in args.items() if v is not None})
    schema = SCHEMAS.get(messages.canonical_command(name))
    if schema is not None:
        try:
            msgspec.convert(plain, schema, str_keys=True)
        except msgspec.ValidationError as exc:
            text = str(exc).replace("`$", "`$.args")
            where = "" if "- at" in text else " - at `$.args`"
            raise ArgumentsError(f"{name}: {text}{where}") from None
    return dict(plain)


def _deliver(box: Mailbox[Any], pick: Callable[[str, Telemetry], Any], vehicle: str,
             _topic: str, sample: Telemetry) -> None:  # fmt: skip
    box.put(pick(vehicle, sample))


class Stream(Generic[T]):
    """Telemetry samples as an async iterator, from a mailbox of ``queue`` (newest kept).

    ``async with`` it, or call :meth:`close`, to end the subscription early; a stream
    left behind (a ``break``) is closed when it is collected or the fleet closes."""

    def __init__(self, fleet: Fleet, vehicle: str, topic: str, size: int,
                 pick: Callable[[str, Telemetry], T]) -> None:  # fmt: skip
        self._box: Mailbox[T] = Mailbox(fleet.loop, size)
        sub = fleet.client.subscribe_telemetry(vehicle, topic, partial(_deliver, self._box, pick))
        self._closer = weakref.finalize(self, _close_stream, self._box, fleet.client, sub)
        fleet.streams.add(self)

    @property
    def dropped(self) -> int:
        """Samples replaced by newer ones before they were read."""
        return self._box.dropped

    def __aiter__(self) -> Stream[T]:
        return self

    async def __anext__(self) -> T:
        try:
            return await self._box.get()
        except MailboxClosedError:
            raise StopAsyncIteration from None

    def close(self) -> None:
        self._closer()

    async def aclose(self) -> None:
        self.close()

    async def __aenter__(self) -> Stream[T]:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


def _close_stream(box: Mailbox[Any], client: Client, sub: Any) -> None:
    box.close()
    client.unsubscribe(sub)


def _sample(_vehicle: str, sample: Telemetry) -> Telemetry:
    return sample


def _tagged(vehicle: str, sample: Telemetry) -> tuple[str, Telemetry]:
    return vehicle, sample


class Vehicle(Commands[Result]):
    """One vehicle: its commands (each returns the ack's result) and telemetry streams."""

    def __init__(self, fleet: Fleet, vehicle: str) -> None:
        self.fleet = fleet
        self.id = keys.validate_id(vehicle)

    async def _run(self, name: str, args: dict[str, Any], ack_timeout_s: float | None) -> Result:
        return await self.fleet.send_one(self.id, name, args, ack_timeout_s)

    async def command(self, name: str, ack_timeout_s: float | None = None, **args: Any) -> Result:
        """Any command by name, a plugin's too: ``await v.command("photo", count=3)``."""
        return await self._run(name, args, ack_timeout_s)

    async def state(self, timeout_s: float = 2.0) -> VehicleState:
        return await asyncio.to_thread(self.fleet.client.state, self.id, timeout_s)

    def telemetry(self, topic: str, *, queue: int = 1) -> Stream[Telemetry]:
        return Stream(self.fleet, self.id, keys.validate_name(topic, "topic"), queue, _sample)

    def position(self, *, queue: int = 1) -> Stream[Position]:
        return self._typed("position", queue, Position)

    def attitude(self, *, queue: int = 1) -> Stream[Attitude]:
        return self._typed("attitude", queue, Attitude)

    def velocity(self, *, queue: int = 1) -> Stream[Velocity]:
        return self._typed("velocity", queue, Velocity)

    def battery(self, *, queue: int = 1) -> Stream[Battery]:
        return self._typed("battery", queue, Battery)

    def gps(self, *, queue: int = 1) -> Stream[Gps]:
        return self._typed("gps", queue, Gps)

    def status(self, *, queue: int = 1) -> Stream[Status]:
        return self._typed("status", queue, Status)

    def home(self, *, queue: int = 1) -> Stream[Home]:
        return self._typed("home", queue, Home)

    def _typed(self, topic: str, queue: int, _kind: type[T]) -> Stream[T]:
        # the topic's samples decode as its type (messages.TELEMETRY_TYPES)
        return cast("Stream[T]", Stream(self.fleet, self.id, topic, queue, _sample))


class Fleet(Commands[dict[str, Result]]):
    """The fleet of a session: its vehicles, and commands to every vehicle online (a typed
    method returns ``{vehicle: result}``, or raises :class:`FleetCommandError`)."""

    def __init__(self, zs: Any, client: Client, loop: asyncio.AbstractEventLoop) -> None:
        self.session, self.client, self.loop = zs, client, loop
        self.streams: weakref.WeakSet[Stream[Any]] = weakref.WeakSet()
        self._vehicles: dict[str, Vehicle] = {}
        self._pending: dict[str, set[asyncio.Future[Ack]]] = {}
        self._missions: dict[str, list[dict[str, Any]]] = {}  # uploaded waypoints, by vehicle
        self.directory = discovery.Directory(zs, self._on_presence)
        self.settle_s = 0.0  # a peer session's second look for a vehicle (connect sets it)

    def vehicle(self, vehicle: str) -> Vehicle:
        if vehicle not in self._vehicles:
            self._vehicles[vehicle] = Vehicle(self, vehicle)
        return self._vehicles[vehicle]

    async def vehicles(self, timeout_s: float = 1.0) -> list[str]:
        """The vehicles online now (liveliness)."""
        return await asyncio.to_thread(self.client.vehicles, timeout_s)

    async def states(self, timeout_s: float = 2.0) -> dict[str, VehicleState]:
        return await asyncio.to_thread(self.client.states, keys.ALL, timeout_s)

    def telemetry(self, topic: str, *, queue: int = 16) -> Stream[tuple[str, Telemetry]]:
        """``(vehicle, sample)`` of every vehicle on ``topic`` (``'*'``: every topic)."""
        return Stream(self, keys.ALL, topic, queue, _tagged)

    async def command(
        self, name: str, ack_timeout_s: float | None = None, **args: Any
    ) -> dict[str, Result]:
        """Any command by name to every vehicle online."""
        return await self._run(name, args, ack_timeout_s)

    async def _run(
        self, name: str, args: dict[str, Any], ack_timeout_s: float | None
    ) -> dict[str, Result]:
        plain = validate(name, args)
        online = await asyncio.to_thread(discovery.require_online, self.session, keys.ALL,
                                         settle_s=self.settle_s)  # fmt: skip
        handles = self.client.send_fleet(name, plain, vehicles=online).handles
        outcomes = await asyncio.gather(
            *(self._settle(v, h, plain, ack_timeout_s) for v, h in handles.items()),
            return_exceptions=True,
        )
        results: dict[str, Result] = {}
        errors: dict[str, Exception] = {}
        for vehicle, outcome in zip(handles, outcomes, strict=True):
            if isinstance(outcome, Exception):
                errors[vehicle] = outcome
            elif isinstance(outcome, BaseException):
                raise outcome  # a cancellation
            else:
                results[vehicle] = outcome
        if errors:
            raise FleetCommandError(name, results, errors)
        return dict(sorted(results.items()))

    async def send_one(
        self, vehicle: str, name: str, args: dict[str, Any], ack_timeout_s: float | None
    ) -> Result:
        """One command to ``vehicle``: its result, or the error of its terminal ack."""
        plain = validate(name, args)
        if vehicle not in self.directory.vehicles():
            await asyncio.to_thread(discovery.require_online, self.session, vehicle,
                                    settle_s=self.settle_s)  # fmt: skip
        handle = self.client.send(vehicle, name, plain)
        return await self._settle(vehicle, handle, plain, ack_timeout_s)

    async def _settle(self, vehicle: str, handle: CommandHandle, args: dict[str, Any],
                      ack_timeout_s: float | None) -> Result:  # fmt: skip
        name, started = messages.canonical_command(handle.name), self.loop.time()
        ack_future: asyncio.Future[Ack] = self.loop.create_future()
        handle.add_done_callback(partial(self._resolve_soon, ack_future))
        self._pending.setdefault(vehicle, set()).add(ack_future)
        try:
            limit = ack_timeout_s or await self._default_timeout(vehicle, name, args)
            left = max(limit - (self.loop.time() - started), 0.0)
            ack = await asyncio.wait_for(ack_future, left)
        except TimeoutError:
            raise AckTimeoutError(f"no terminal ack for {name} {handle.id} from vehicle "
                                  f"{vehicle} within {limit:g} s") from None  # fmt: skip
        finally:
            self._pending[vehicle].discard(ack_future)
        if ack.status != "done":
            raise _BY_STATUS.get(ack.status, CommandError)(vehicle, ack)
        if name == "mission":
            self._missions[vehicle] = list(args.get("waypoints", []))
        return ack.result

    async def _default_timeout(self, vehicle: str, name: str, args: dict[str, Any]) -> float:
        state = None
        if name in STATEFUL:  # while the command runs: the ack cannot be missed meanwhile
            states = await asyncio.to_thread(self.client.states, vehicle, 2.0)
            state = states.get(vehicle)
        return timeouts.timeout_s(name, args, state, mission=self._missions.get(vehicle))

    def _resolve_soon(self, ack_future: asyncio.Future[Ack], ack: Ack) -> None:
        """On a zenoh thread: hand the ack to the loop."""
        with suppress(RuntimeError):  # the loop is closed: nobody waits any more
            self.loop.call_soon_threadsafe(_resolve, ack_future, ack)

    def _on_presence(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle" and not online:
            with suppress(RuntimeError):
                self.loop.call_soon_threadsafe(self._went_offline, name)

    def _went_offline(self, vehicle: str) -> None:
        for ack_future in list(self._pending.get(vehicle, ())):
            if not ack_future.done():
                ack_future.set_exception(discovery.NotOnlineError(
                    f"vehicle {vehicle} went offline before the terminal ack"))  # fmt: skip

    def close(self) -> None:
        for stream in list(self.streams):
            stream.close()
        self.directory.close()
        self.client.close()


def _resolve(ack_future: asyncio.Future[Ack], ack: Ack) -> None:
    if not ack_future.done():
        ack_future.set_result(ack)


@asynccontextmanager
async def connect(
    *endpoints: str,
    source: str = "anonymous",
    priority: int = 0,
    fleet: str | None = None,
    signer: Signer | None = None,
    profile: session.Profile | None = None,
) -> AsyncIterator[Fleet]:
    """A session to the fabric: a router's ``endpoints`` (else env ``UAV_CONNECT``, else a
    peer session with multicast scouting), commands sent as ``source``; or a ``profile``."""
    if profile is None:
        given = endpoints or tuple(e for e in os.environ.get(session.ENV_CONNECT, "").split(",")
                                   if e)  # fmt: skip
        name = fleet or os.environ.get(session.ENV_FLEET) or session.DEFAULT_FLEET
        profile = session.Profile(mode="client" if given else "peer", connect=given, fleet=name)
    zs = await asyncio.to_thread(session.open_session, profile)
    opened: Fleet | None = None
    try:
        client = Client(zs, source, priority=priority, signer=signer)
        opened = Fleet(zs, client, asyncio.get_running_loop())
        opened.settle_s = discovery.PEER_SETTLE_S if profile.mode == "peer" else 0.0
        yield opened
    finally:
        if opened is not None:
            opened.close()
        await asyncio.to_thread(zs.close)
