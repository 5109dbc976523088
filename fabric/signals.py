"""Ctrl-C and SIGTERM for the command-line programs: an event to stop on, and waits that
see the signal.

CPython runs a signal's Python handler on the main thread, at its next bytecode. The
kernel may hand a process's signal to any of its threads, and zenoh's own threads are
many: the C-level handler then runs on one of them and only marks the signal, while a
main thread blocked in ``Event.wait()`` or ``SimpleQueue.get()`` without a timeout sleeps
on, and the process ignores its first Ctrl-C (a router stopped by its supervisor stayed up
for good). These waits wake every ``POLL_S`` so that a pending handler runs.
"""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Iterator
from typing import TypeVar

POLL_S = 0.2
T = TypeVar("T")


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set (wait on it with ``wait``)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _slices(timeout: float | None) -> Iterator[float]:
    """Waits of at most ``POLL_S`` that add up to ``timeout`` (forever when None), the
    last one 0 (a final look)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        left = POLL_S if deadline is None else min(POLL_S, deadline - time.monotonic())
        yield max(left, 0.0)
        if left <= 0.0:
            return


def wait(stop: threading.Event, timeout: float | None = None) -> bool:
    """``stop.wait(timeout)`` that lets signal handlers run meanwhile: True once set."""
    return any(stop.wait(left) for left in _slices(timeout))


def get(items: queue.SimpleQueue[T], timeout: float | None = None) -> T:
    """``items.get(timeout=timeout)`` that lets signal handlers run meanwhile (raises
    ``queue.Empty`` when the timeout passes)."""
    for left in _slices(timeout):
        try:
            return items.get(timeout=left)
        except queue.Empty:
            pass
    raise queue.Empty
