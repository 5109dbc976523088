"""Mission agents under `uav run` (real processes, `uav sim --speedup`): a mission that
ended is not flown again, a stopped `uav run` leaves the copter landed at home or on its
way there in RTL, and a mission agent killed in flight is restarted without taking off
again on its own (its ``--start now`` holds for the first run only)."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path

import pytest
from rig import Rig
from support import UAV, Proc

pytestmark = pytest.mark.integration
FAST = ("--speedup", "8")


def _uav_run(rig: Rig, tmp: Path, *circle: str) -> Proc:
    """`uav run` with the vehicle agent on the rig's sim and a circle agent ``--start now``."""
    (tmp / "vehicle.toml").write_text(
        f'id = "1"\nautopilot = "{rig.autopilot}"\n[controller_loss]\nrtl_after_s = 1.0\n'
    )
    argv = ["uav", "agent", "circle", "--vehicle", "1", "--alt", "3", "--start", "now",
            "--no-multicast", *circle]  # fmt: skip
    (tmp / "pi.toml").write_text(
        f"""
[session]
connect = ["{rig.router}"]
[vehicle]
config = "vehicle.toml"
args = ["--no-multicast"]
[[agents]]
name = "circle"
command = {argv!r}
[restart]
initial_s = 0.1
stop_timeout_s = 10
""".replace("'", '"')
    )
    run = Proc([*UAV, "run", "--config", str(tmp / "pi.toml")])
    rig.procs.append(run)
    run.wait_for(r"\[vehicle\] vehicle 1 ready", 30)
    return run


def _landed_home(rig: Rig, timeout_s: float = 90) -> None:
    pos = rig.landed(timeout_s)
    assert math.hypot(pos.north_m, pos.east_m) < 1.5, pos


def _stays_on_the_ground(rig: Rig, samples: int = 4) -> None:
    """The next ``samples`` status samples (1 Hz) all say landed and disarmed."""
    start = len(rig.status.items)
    rig.status.wait(lambda _s: len(rig.status.items) >= start + samples, 30, "status samples")
    assert all(s.landed and not s.armed for s in rig.status.items[start:])


def test_a_completed_mission_is_not_flown_again(rig: Rig, tmp_path: Path) -> None:
    rig.sim(*FAST)
    run = _uav_run(rig, tmp_path, "--radius", "2", "--points", "4")
    rig.status.wait(lambda s: s.armed, 60, "the mission flying")
    exited = run.wait_for(r"circle exited with code (-?\d+)", 120)
    assert exited.group(1) == "0", run.lines[-20:]
    assert "restart in" not in exited.string
    rig.landed(30)
    _stays_on_the_ground(rig)
    assert not any("started circle" in line and "(restart" in line for line in run.lines)
    run.signal(signal.SIGTERM)
    assert run.popen.wait(30) == 0


def test_stopping_uav_run_in_flight_leaves_the_copter_landed_at_home_or_returning(
    rig: Rig, tmp_path: Path
) -> None:
    rig.sim(*FAST)
    run = _uav_run(rig, tmp_path, "--radius", "15")
    rig.position.wait(lambda p: p.alt_rel_m > 2.0, 60, "airborne")
    run.signal(signal.SIGTERM)
    assert run.popen.wait(40) == 0
    run.wait_for(r"\[circle\] circle-1 stopped during .*: handed over")
    run.wait_for(r"vehicle exited with code 0")
    order = [i for i, ln in enumerate(run.lines) if "exited with code" in ln]
    assert "circle" in run.lines[order[0]], run.lines  # the mission agent first
    seen = len(rig.status.items)
    rig.vehicle()  # a fresh vehicle agent to look: the autopilot flies on by itself
    now = rig.status.wait(lambda s: s.link == "ok", 30, "link", seen)
    assert now.mode in ("RTL", "LAND") or (now.landed and not now.armed), now
    _landed_home(rig)


def test_a_mission_agent_killed_in_flight_is_restarted_but_does_not_take_off_again(
    rig: Rig, tmp_path: Path
) -> None:
    rig.sim(*FAST)
    run = _uav_run(rig, tmp_path, "--radius", "15")
    pid = int(run.wait_for(r"started circle pid (\d+)").group(1))
    rig.status.wait(lambda s: s.armed and not s.landed, 60, "airborne")
    os.kill(pid, signal.SIGKILL)
    run.wait_for(r"circle exited with code -9; restart in")
    run.wait_for(r"\[circle\] circle-1: restart 1: --start now applies to the first run only")
    run.wait_for(r"\[circle\] circle-1: waiting for start")
    rig.status.wait(lambda s: s.mode == "RTL", 30, "RTL after the controller loss")
    _landed_home(rig)
    _stays_on_the_ground(rig)
