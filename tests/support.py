"""Test support: free ports, and real processes that are always cleaned up."""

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
from pathlib import Path

from fabric.session import free_port  # noqa: F401  (one definition, shared with the benches)

ROOT = Path(__file__).resolve().parent.parent
UAV = [sys.executable, "-m", "fabric.cli"]
DATA = ROOT.parent / "shared" / "data"


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Proc:
    """A child process whose output lines are collected; ``stop()`` always reaps it."""

    def __init__(self, argv: Sequence[str], *, env: dict[str, str] | None = None) -> None:
        self.argv = list(argv)
        self.lines: list[str] = []
        self._new: queue.SimpleQueue[str] = queue.SimpleQueue()
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.popen = subprocess.Popen(
            self.argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=full_env,
            cwd=ROOT,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._new.put(line)

    def wait_for(self, pattern: str, timeout_s: float = 20.0) -> re.Match[str]:
        """The first output line (old or new) matching ``pattern``; fails on timeout."""
        rx = re.compile(pattern)
        seen = 0
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines[seen:]:
                if m := rx.search(line):
                    return m
            seen = len(self.lines)
            left = deadline - time.monotonic()
            if left <= 0 or (self.popen.poll() is not None and self._new.empty()):
                raise AssertionError(
                    f"{self.argv[3:6]}: no line matching {pattern!r}; output:\n"
                    + "\n".join(self.lines[-40:])
                )
            with contextlib.suppress(queue.Empty):
                self._new.get(timeout=min(left, 0.5))

    def wait_for_count(self, pattern: str, count: int, timeout_s: float = 20.0) -> None:
        """Until ``count`` output lines match ``pattern``; fails on timeout."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while sum(1 for line in self.lines if rx.search(line)) < count:
            left = deadline - time.monotonic()
            if left <= 0 or (self.popen.poll() is not None and self._new.empty()):
                raise AssertionError(
                    f"{self.argv[3:6]}: fewer than {count} lines matching {pattern!r}; "
                    "output:\n" + "\n".join(self.lines[-40:])
                )
            with contextlib.suppress(queue.Empty):
                self._new.get(timeout=min(left, 0.5))

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, sig)

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT, then SIGKILL if it does not exit; returns the exit code."""
        if self.popen.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.popen.wait()
        self._reader.join(timeout=5)
        if self.popen.stdout is not None:
            self.popen.stdout.close()
        return self.popen.returncode

    def kill(self) -> None:
        """SIGKILL: no goodbye to anyone (then reaped like ``stop``)."""
        self.signal(signal.SIGKILL)
        self.stop()


def run_uav(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run one ``uav`` command to completion."""
    return subprocess.run(
        [*UAV, *args], capture_output=True, text=True, timeout=timeout_s, cwd=ROOT, check=False
    )


SPEEDUP = "5"  # simulated seconds per wall second for start_sim


def start_sim(count: int, base_port: int = 0) -> tuple[Proc, list[str]]:
    """``uav sim --count`` copters at ``SPEEDUP``; the process and each one's autopilot."""
    sim = Proc([*UAV, "sim", "--count", str(count), "--base-port", str(base_port),
                "--speedup", SPEEDUP])  # fmt: skip
    sim.wait_for("^ready")
    ports = [re.search(r"tcp:(\S+)", ln).group(1)  # type: ignore[union-attr]
             for ln in sim.lines if ln.startswith("vehicle ")]  # fmt: skip
    return sim, [f"tcp:{p}" for p in ports]
