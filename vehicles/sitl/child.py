"""One process of a fleet, in its own process group, its output in a log file.

A child never shares the launcher's process group, so a Ctrl-C in the terminal reaches
only the launcher, which then stops its children in order (vehicle agents before their
autopilots). ``stop`` signals the whole group, waits, and kills what is left: nothing a
fleet started outlives it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import IO

STOP_TIMEOUT_S = 10.0


class Child:
    """A running process; ``stop()`` always reaps it and closes its log."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        log_path: Path,
        *,
        cwd: Path | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        self._log: IO[bytes] = log_path.open("ab")
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"}
        try:
            self.popen = subprocess.Popen(
                self.argv,
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                cwd=cwd,
                env={**full_env, **(env or {})},
                start_new_session=True,
            )
        except OSError:
            self._log.close()
            raise
        self.pgid = self.popen.pid  # a new session: the leader's pid is the group's id

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def _signal_group(self, sig: int) -> None:
        # the group outlives its leader while a member lives; an empty group is gone
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pgid, sig)

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = STOP_TIMEOUT_S) -> int:
        """``sig`` to the group, then SIGKILL after ``timeout_s``; the exit code."""
        if self.alive():
            self._signal_group(sig)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._signal_group(signal.SIGKILL)
                self.popen.wait()
        self._signal_group(signal.SIGKILL)  # whatever the leader left behind in its group
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode

    def tail(self, lines: int = 15) -> str:
        """The last ``lines`` lines of its output."""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join([line for line in text.splitlines() if line.strip()][-lines:])
