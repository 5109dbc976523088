"""The SITL stand-in as a binary, and a parameter defaults file."""

from __future__ import annotations

from pathlib import Path

import pytest
import sitl_standin


@pytest.fixture
def standin(tmp_path: Path) -> Path:
    """An executable ``arducopter`` that is the stand-in (``tests/sitl_standin.py``)."""
    folder = tmp_path / "bin"
    folder.mkdir()
    return sitl_standin.write_binary(folder)


@pytest.fixture
def copter_parm(tmp_path: Path) -> Path:
    path = tmp_path / "copter.parm"
    path.write_text("# as Tools/autotest/default_params/copter.parm\nFRAME_CLASS 1\nRTL_ALT_M 12\n")
    return path
