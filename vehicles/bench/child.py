"""A child process of a benchmark: lines out are collected, lines in are its jobs.

Every process a benchmark starts (router, simulator, vehicle agents, probes) is a
:class:`Child`; ``stop()`` always reaps it (SIGINT, then SIGKILL), and a benchmark
stops all of its children in a ``finally`` even when it fails.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

from fabric.errors import FabricError

UAV = (sys.executable, "-m", "fabric.cli")


class ChildError(FabricError):
    """A child did not start, answer or report as expected (a setup failure)."""


def _interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


class TermAsInterrupt:
    """While entered (on the main thread), SIGTERM raises ``KeyboardInterrupt`` as ^C
    does, so that a benchmark killed by ``kill`` or a supervisor unwinds through its
    ``finally`` and stops its children instead of leaving them running."""

    def __init__(self) -> None:
        self._before: object = None

    def __enter__(self) -> TermAsInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._before = signal.signal(signal.SIGTERM, _interrupt)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._before is not None:
            signal.signal(signal.SIGTERM, self._before)  # type: ignore[arg-type]
            self._before = None


class Child:
    def __init__(
        self,
        argv: Sequence[str],
        *,
        stdin: bool = False,
        name: str = "",
        env: dict[str, str] | None = None,
    ) -> None:
        self.argv = list(argv)
        self.name = name or " ".join(self.argv[3:5])
        self.lines: list[str] = []
        self._new: queue.SimpleQueue[str] = queue.SimpleQueue()
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.popen = subprocess.Popen(
            self.argv,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._new.put(line)

    def wait_for(self, pattern: str, timeout_s: float = 30.0, *, after: int = 0) -> re.Match[str]:
        """The first output line from index ``after`` on matching ``pattern``."""
        rx = re.compile(pattern)
        seen = after
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines[seen:]:
                if m := rx.search(line):
                    return m
            seen = max(seen, len(self.lines))
            left = deadline - time.monotonic()
            if left <= 0 or (self.popen.poll() is not None and self._new.empty()):
                tail = "\n  ".join(self.lines[-15:])
                raise ChildError(f"{self.name}: no line matching {pattern!r}; output:\n  {tail}")
            with contextlib.suppress(queue.Empty):
                self._new.get(timeout=min(left, 0.2))

    def send(self, line: str) -> int:
        """Write one job line; returns the output index to wait for its answer after."""
        assert self.popen.stdin is not None
        mark = len(self.lines)
        self.popen.stdin.write(line + "\n")
        self.popen.stdin.flush()
        return mark

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self._reader.join(timeout=5)
        for pipe in (self.popen.stdin, self.popen.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
        return self.popen.returncode
