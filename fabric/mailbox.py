"""A bounded mailbox that zenoh's threads fill and one asyncio task empties, newest kept.

Theory of operation. ``put`` runs on a zenoh thread: it appends to a deque of at most
``size`` items (a full one drops its oldest, counted in ``dropped``) and, only when no
wake-up is already on its way, schedules one on the event loop with
``call_soon_threadsafe``. So a flood of samples costs the loop at most one callback per
turn, memory stays bounded, and a slow reader sees the newest samples, never a backlog.
``get`` runs on the loop: it returns the oldest item kept, or waits for the next wake-up.
Nothing of the reader's runs on zenoh's threads.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from contextlib import suppress
from typing import Generic, TypeVar

T = TypeVar("T")


class MailboxClosedError(Exception):
    """The mailbox was closed: no more items will come."""


class Mailbox(Generic[T]):
    def __init__(self, loop: asyncio.AbstractEventLoop, size: int = 1) -> None:
        if size < 1:
            raise ValueError("a mailbox holds at least one item")
        self._loop = loop
        self._items: deque[T] = deque(maxlen=size)
        self._lock = threading.Lock()
        self._wake_due = False
        self._ready = asyncio.Event()
        self.closed = False
        self.dropped = 0  # items pushed out by newer ones before they were read

    def put(self, item: T) -> None:
        """From any thread: keep ``item``, dropping the oldest when full."""
        with self._lock:
            if self.closed:
                return
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(item)
            if self._wake_due:
                return
            self._wake_due = True
        self._schedule()

    def close(self) -> None:
        """From any thread: ``get`` raises :class:`MailboxClosedError` once it is empty."""
        with self._lock:
            self.closed = True
        self._schedule()

    def _schedule(self) -> None:
        with suppress(RuntimeError):  # the loop is closed: nobody is waiting any more
            self._loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        with self._lock:
            self._wake_due = False
        self._ready.set()

    async def get(self) -> T:
        """On the loop: the oldest item kept, waiting for one if there is none."""
        while True:
            with self._lock:
                if self._items:
                    return self._items.popleft()
                if self.closed:
                    raise MailboxClosedError
                self._ready.clear()
            await self._ready.wait()
