"""One vehicle of a many-vehicle agent process, and log lines that name their vehicle.

A :class:`Member` is a :class:`~vehicles.agent.shell.VehicleAgent` whose entry points on
zenoh's threads (commands, a conflict's news, state queries) are fenced off: an exception
there is logged with the vehicle's id and marks this vehicle failed (:attr:`failed`), and
:class:`~vehicles.agent.swarm.Swarm`, which serves every member on one loop, then takes
it down and starts it afresh. It does not check for another agent with its id itself:
the swarm asks for all of its members, off the loop. ``VEHICLE`` holds the id of the
vehicle the current thread works for, which :class:`VehicleTag` puts in front of a log
message.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from fabric.discovery import Directory
from fabric.messages import VehicleState
from vehicles.agent.config import VehicleConfig
from vehicles.agent.shell import VehicleAgent

log = logging.getLogger(__name__)
VEHICLE: contextvars.ContextVar[str] = contextvars.ContextVar("vehicle", default="")


class VehicleTag(logging.Filter):
    """Starts a log message with ``vehicle <id>:`` when it was logged for one vehicle."""

    def filter(self, record: logging.LogRecord) -> bool:
        vid = VEHICLE.get()
        if vid and isinstance(record.msg, str) and not hasattr(record, "vehicle"):
            record.vehicle = vid
            record.msg = f"vehicle {vid}: {record.msg}"
        return True


def tag_logs() -> None:
    """Tag the messages of the root logger's handlers (see :class:`VehicleTag`)."""
    for handler in logging.getLogger().handlers:
        if not any(isinstance(f, VehicleTag) for f in handler.filters):
            handler.addFilter(VehicleTag())


@contextlib.contextmanager
def working_for(vid: str) -> Iterator[None]:
    token = VEHICLE.set(vid)
    try:
        yield
    finally:
        VEHICLE.reset(token)


class Member(VehicleAgent):
    """One vehicle of a :class:`Swarm`: what zenoh's threads call is fenced off, so an
    exception ends this vehicle's agent only."""

    def __init__(
        self, session: zenoh.Session, config: VehicleConfig, trace: bool, directory: Directory
    ) -> None:
        self.failed = ""  # why this vehicle's agent failed ("" while it runs)
        self.registered: dict[Any, int] = {}  # what the swarm's selector watches for it
        self.watching: tuple[Any, ...] = ()  # the link and ports that was registered for
        self.due = math.inf  # its entry in the swarm's timers (inf: none)
        self.connecting = False  # a connector thread is opening its link
        self.started_at = time.monotonic()
        super().__init__(session, config, trace=trace, directory=directory, vacant=True)
        self._next_check = math.inf  # the swarm asks for it (Swarm._presence)

    def guarded(self, call: Callable[..., None], *args: Any) -> None:
        """``call(*args)`` for this vehicle: an exception fails it, and only it."""
        if self.failed:
            return
        token = VEHICLE.set(self.config.id)  # not working_for: this runs ~50 times a second
        try:
            call(*args)
        except Exception as exc:  # the isolation boundary: one vehicle, not all
            log.exception("failed")
            self.fail(f"{type(exc).__name__}: {exc}")
        finally:
            VEHICLE.reset(token)

    def fail(self, reason: str) -> None:
        if not self.failed:
            self.failed = reason
            self._wake()

    def _on_command(
        self, name: str, payload: bytes, received: float, key_expr: str, signature: bytes | None
    ) -> None:
        self.guarded(super()._on_command, name, payload, received, key_expr, signature)

    def _on_conflict(self, text: str) -> None:
        self.guarded(super()._on_conflict, text)

    def _state(self) -> VehicleState:
        with working_for(self.config.id):
            try:
                return super()._state()
            except Exception as exc:
                log.exception("failed answering a state query")
                self.fail(f"{type(exc).__name__}: {exc}")
                raise
