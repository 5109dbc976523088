"""Which processes of a test are still running (read from /proc)."""

from __future__ import annotations

import os
from pathlib import Path


def processes_of(marker: str) -> list[int]:
    """Pids of the processes whose command line holds ``marker`` or that run in a folder
    under it (a SITL instance's working folder)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            cwd = os.readlink(entry / "cwd")
        except OSError:
            continue
        if marker in cmdline or cwd.startswith(marker):
            found.append(int(entry.name))
    return found
