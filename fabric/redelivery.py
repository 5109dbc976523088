"""The client's re-send thread: :mod:`fabric.resend`'s schedule, run on a clock.

One daemon thread per :class:`fabric.client.Client`, started by its first command and
stopped by ``close``. It sleeps until the schedule's next deadline, then calls the
client's ``resend`` for each key due and ``expire`` for each key whose TTL ended
unanswered, outside its lock (those calls put on zenoh and resolve handles). A
liveliness subscriber on ``uav/*/alive`` tells it when a vehicle comes back, so that the
commands it owes an answer go again at once rather than at their next interval.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Hashable
from typing import Any

import zenoh

from fabric import keys
from fabric.errors import InvalidKeyError
from fabric.resend import ResendPolicy, Resends

log = logging.getLogger(__name__)


class Redelivery:
    def __init__(
        self,
        session: zenoh.Session,
        resend: Callable[[Hashable, int], None],
        expire: Callable[[Hashable, int], None],
        policy: ResendPolicy | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """``resend(key, sends)`` puts the command again; ``expire(key, sends)`` reports
        that its TTL ended unanswered after ``sends`` sends."""
        self._schedule: Resends[Hashable] = Resends(policy)
        self._resend, self._expire, self._clock = resend, expire, clock
        self._wake = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._until: float | None = None  # what the thread sleeps until (None: for news)
        self._sub: Any = session.liveliness().declare_subscriber(
            keys.vehicle_alive(), self._on_alive
        )

    @property
    def schedule(self) -> Resends[Hashable]:
        return self._schedule

    def track(self, key: Hashable, vehicle: str, ttl_s: float | None) -> None:
        """``key`` was just sent to ``vehicle`` (``'*'`` for a fleet command)."""
        with self._wake:
            if self._closed:
                return
            self._schedule.sent(key, vehicle, self._clock(), ttl_s)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="resend", daemon=True)
                self._thread.start()
            elif self._until is None or self._schedule.next_due(key) < self._until:
                self._wake.notify()  # due before the thread would wake by itself

    def acked(self, key: Hashable, terminal: bool) -> None:
        with self._wake:
            self._schedule.acked(key, terminal, self._clock())

    def forget(self, key: Hashable) -> None:
        with self._wake:
            self._schedule.forget(key)

    def sends(self, key: Hashable) -> int:
        with self._wake:
            return self._schedule.sends(key)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            vehicle = keys.parse(str(sample.key_expr)).vehicle
        except InvalidKeyError:
            return
        with self._wake:
            self._schedule.peer_back(vehicle, self._clock())
            self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                if self._closed:
                    return
                deadline = self._schedule.next_deadline()
                now = self._clock()
                if deadline is None or deadline > now:
                    self._until = deadline
                    self._wake.wait(None if deadline is None else deadline - now)
                    self._until = None
                    continue
                found = self._schedule.due(now)
            for key, sends in found.resend:
                self._resend(key, sends)
            for key, sends in found.expired:
                self._expire(key, sends)

    def close(self) -> None:
        with self._wake:
            if self._closed:
                return
            self._closed = True
            self._wake.notify()
        with contextlib.suppress(zenoh.ZError):  # the session may be closed already
            self._sub.undeclare()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
