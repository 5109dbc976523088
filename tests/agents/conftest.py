"""Agent tests: make this folder's helpers (``fieldgen``, ``rig``) importable under the
project's ``--import-mode=importlib``; the ``rig`` fixture of the integration tests."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


@pytest.fixture
def rig(router: str, tmp_path: Path) -> Iterator[object]:
    """A :class:`rig.Rig` on the test's router; every process it started is stopped after."""
    from rig import Rig

    r = Rig(router, tmp_path)
    try:
        yield r
    finally:
        r.close()
