"""A network test's process journal (JSON lines) and the life of such a process.

The vision host's commander and the ground station each write what they saw as one JSON
object a line, stamped with ``time.time()`` (the hosts of a test share one clock), and
live the same way: a session from the standard flags, a journal file, lines on stdin,
until SIGINT/SIGTERM or ``quit``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import zenoh

from fabric import session
from fabric.errors import FabricError


class Journal:
    def __init__(self, out: TextIO) -> None:
        self._out = out
        self._lock = threading.Lock()

    def write(self, **record: Any) -> None:
        line = json.dumps({**record, "at": round(time.time(), 4)}) + "\n"
        with self._lock:
            self._out.write(line)
            self._out.flush()


Body = Callable[[zenoh.Session, Journal, threading.Event], Callable[[], None]]


def serve(name: str, args: argparse.Namespace, body: Body) -> int:
    """Open the session, call ``body(session, journal, stop)`` (it starts the work and
    returns its cleanup), then wait for ``stop``; 2 with one line when it cannot start."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        zs = session.open_session(session.profile_from_args(args))
    except FabricError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    with zs, open(args.journal, "a", encoding="utf-8") as out:
        cleanup = body(zs, Journal(out), stop)
        while not stop.wait(0.2):
            pass
        cleanup()
    return 0
