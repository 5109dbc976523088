"""No test writes outside its temporary folders: a vehicle agent run leaves $HOME as it was."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from support import UAV, Proc

from fabric.client import Client
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration


def changed_since(root: Path, t0: float) -> list[str]:
    """Files and folders under ``root`` created or modified at or after ``t0``."""
    found = []
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = os.path.join(folder, name)
            try:
                if os.lstat(path).st_mtime >= t0:
                    found.append(path)
            except FileNotFoundError:
                continue
    return sorted(found)


def test_a_vehicle_agent_run_writes_nothing_under_home(router: str) -> None:
    home = Path(os.path.expanduser("~"))
    state = Path(os.environ["XDG_STATE_HOME"])
    assert not state.resolve().is_relative_to(home.resolve()), "the suite's state is in $HOME"
    # mtimes have a coarse granularity on some filesystems: start a little before
    t0 = time.time() - 0.01
    before = set(changed_since(home, t0))
    sim = Proc([*UAV, "sim", "--count", "1", "--base-port", "0", "--speedup", "5"])
    vehicle = None
    try:
        m = sim.wait_for(r"^vehicle 1 .*tcp:(\S+)")
        sim.wait_for("^ready")
        vehicle = Proc([*UAV, "vehicle", "--id", "7", "--autopilot", f"tcp:{m.group(1)}",
                        "--connect", router, "--no-multicast"])  # fmt: skip
        vehicle.wait_for("ready")
        profile = Profile(mode="client", connect=(router,), multicast=False)
        with open_session(profile) as zs:
            ack = Client(zs, "home-check").send("7", "log", {"record": {"note": "x"}}).wait(30)
        assert ack.status == "done", ack
    finally:
        if vehicle is not None:
            vehicle.stop()
        sim.stop()
    log = state / "uav-fabric" / "flight-7.log"
    assert log.exists(), "the flight log went elsewhere"
    assert '"note"' in log.read_text()
    assert sorted(set(changed_since(home, t0)) - before) == []
