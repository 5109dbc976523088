"""Shared fixtures: a real router process on a free loopback port; a private state folder.

Every process a test starts inherits ``XDG_STATE_HOME`` pointing into a temporary folder,
so a vehicle agent's default flight log never lands in the user's ``~/.local/state``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator

import pytest
from support import UAV, Proc, endpoint, free_port

_STATE_DIRS: list[str] = []


def pytest_configure(config: pytest.Config) -> None:
    state = tempfile.mkdtemp(prefix="uav-fabric-test-state-")
    _STATE_DIRS.append(state)
    os.environ["XDG_STATE_HOME"] = state


def pytest_unconfigure(config: pytest.Config) -> None:
    for state in _STATE_DIRS:
        shutil.rmtree(state, ignore_errors=True)


@pytest.fixture
def router() -> Iterator[str]:
    """A `uav router` process; yields its endpoint ``tcp/127.0.0.1:PORT``."""
    ep = endpoint(free_port())
    proc = Proc([*UAV, "router", "--listen", ep, "--no-multicast"])
    try:
        proc.wait_for(r"listening on")
        yield ep
    finally:
        proc.stop()
