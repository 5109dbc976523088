"""Fixtures of the security tests: one secure fleet per module (see ``secure_fleet``)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:  # this folder's helper, under --import-mode=importlib
    sys.path.insert(0, _HERE)

from secure_fleet import Observer, SecureFleet, run_all, start  # noqa: E402


@pytest.fixture(scope="module")
def secure(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[SecureFleet]:
    """The module's fleet; a module's ``FLEET = {"logins": False, "cli": True}`` says how
    (default: TLS and logins, certificates issued through the API)."""
    base = tmp_path_factory.mktemp("secure")
    fleet = start(base, **getattr(request.module, "FLEET", {}))
    try:
        run_all(fleet, base)
        yield fleet
    finally:
        for proc in reversed(list(fleet.procs.values())):
            proc.stop()


@pytest.fixture
def observer(secure: SecureFleet) -> Iterator[Observer]:
    with secure.session("operator") as zs:
        obs = Observer(zs, secure.signer("operator"))
        try:
            yield obs
        finally:
            obs.close()
