"""A mission lifecycle that is safe by default, with real processes (`uav sim --speedup`,
`uav vehicle`, the mission agents): no take-off without a fresh start, none without a
camera, and a copter that lands at home when its mission agent is stopped (SIGTERM: the
agent hands over with RTL) or killed (SIGKILL: the vehicle agent's controller-loss rule,
hold then RTL after ``rtl_after_s``) at take-off or in the middle of a row. The turns of
the crop-row mission are covered in its core's tests (tests/agents/test_mission.py) and
the vehicle core's (tests/vehicles/test_core_lifecycle.py): a full run to the first turn
would take longer than every other case here together."""

from __future__ import annotations

import json
import math
import signal

import pytest
from rig import VID, Rig, Watch
from support import Proc, run_uav

from fabric import keys
from fabric.messages import AgentStatus, Status

pytestmark = pytest.mark.integration
FAST = ("--speedup", "8")  # the circle agent needs no camera: the sim may run faster
VEHICLE = "[controller_loss]\nrtl_after_s = 1.0\n"


def _conn(rig: Rig) -> list[str]:
    return ["--connect", rig.router, "--no-multicast"]


def _send_start(rig: Rig, *args: str) -> str:
    """`uav send 1 start_mission ...` as the operator; the accepted command's id."""
    done = run_uav("send", VID, "start_mission", *args, "--json", *_conn(rig))
    assert done.returncode == 0, done.stderr
    ack = json.loads(done.stdout)
    assert ack["status"] == "done", ack
    start_id: str = ack["id"]
    rig.status.wait(lambda s: s.mission_start == start_id, 10, "the start on the status")
    return start_id


def _landed_home(rig: Rig, timeout_s: float = 90) -> None:
    pos = rig.landed(timeout_s)
    assert math.hypot(pos.north_m, pos.east_m) < 1.5, pos


def _airborne(rig: Rig) -> Status:
    got: Status = rig.status.wait(lambda s: s.armed and not s.landed, 60, "airborne")
    return got


def _never_armed_from(rig: Rig, start: int) -> None:
    assert not any(s.armed for s in rig.status.items[start:]), rig.status.items[-3:]


def _circle(rig: Rig, *extra: str) -> tuple[Proc, Watch]:
    state = rig.data("circle", "state")
    agent = rig.start("agent", "circle", "--vehicle", VID, "--radius", "8", "--alt", "3", *extra)
    agent.wait_for("ready", 30)
    return agent, state


def test_a_start_from_before_the_agent_is_stale_and_sigterm_at_take_off_hands_over(
    rig: Rig,
) -> None:
    rig.sim(*FAST)
    rig.vehicle(VEHICLE)
    rig.link_up()
    stale = _send_start(rig)  # nobody waits yet: a start for later must not fly
    seen = len(rig.status.items)
    agent, state = _circle(rig)
    waiting = state.wait(lambda s: s.state == "waiting for start", 20, "waiting")
    assert f"start {stale} came before this agent: stale, ignored" in waiting.detail
    listing = json.loads(run_uav("ls", "--json", *_conn(rig)).stdout)
    assert listing["states"]["circle-1"]["state"] == "waiting for start", listing
    other = _send_start(rig, "agent=croprow-1")  # another agent's start
    after = len(state.items)
    state.wait(lambda s: s.state == "waiting for start", 10, "still waiting", after + 2)
    _never_armed_from(rig, seen)
    assert other not in "".join(agent.lines)
    _send_start(rig, "agent=circle-1")
    go = state.wait(lambda s: s.state == "go", 10, "go")
    assert go.detail.startswith("start_mission ")
    _airborne(rig)  # taking off: the take-off to 3 m is still under way or just done
    agent.signal(signal.SIGTERM)
    assert agent.popen.wait(30) == 3
    assert agent.wait_for(r"stopped during .*\(SIGTERM\): handed over").string
    rig.status.wait(lambda s: s.mode in ("RTL", "LAND"), 20, "RTL")
    _landed_home(rig)


def test_sigkill_at_take_off_leaves_it_to_the_controller_loss_rule(rig: Rig) -> None:
    rig.sim(*FAST)
    rig.vehicle(VEHICLE)
    rig.link_up()
    agent, _ = _circle(rig, "--start", "now")
    _airborne(rig)
    agent.kill()
    rig.status.wait(lambda s: s.mode == "RTL", 30, "RTL after the controller loss")
    _landed_home(rig)


@pytest.mark.parametrize(
    "sig", [signal.SIGTERM, pytest.param(signal.SIGKILL, marks=pytest.mark.slow)],
    ids=["sigterm", "sigkill"],
)  # fmt: skip
def test_a_crop_row_agent_stopped_mid_row_leaves_the_copter_landed_at_home(
    rig: Rig, sig: signal.Signals
) -> None:
    rig.sim()
    rig.vehicle(VEHICLE)
    rig.link_up()
    state = rig.data("croprow", "state")
    agent = rig.start("agent", "croprow", "--vehicle", VID, "--start", "now")
    agent.wait_for("ready", 30)
    state.wait(lambda s: s.state == "follow", 90, "following a row")
    agent.signal(sig)
    if sig == signal.SIGTERM:
        assert agent.popen.wait(30) == 3
        assert agent.wait_for(r"stopped: stopped in flight \(SIGTERM\): handed over").string
        state.wait(lambda s: s.state == "rtl" and "handing over" in s.detail, 10, "rtl")
    rig.status.wait(lambda s: s.mode == "RTL", 30, "RTL")
    _landed_home(rig)
    agent.stop()


def test_a_crop_row_agent_with_no_camera_never_arms(rig: Rig) -> None:
    rig.sim()
    rig.vehicle()
    rig.link_up()
    seen = len(rig.status.items)
    state = rig.data("croprow", "state")
    none = f"zenoh:{keys.camera(VID, 'none')}"  # nothing is ever published there
    agent = rig.start("agent", "croprow", "--vehicle", VID, "--source", none,
                      "--start", "now", "--camera-wait", "1")  # fmt: skip
    refused: AgentStatus = state.wait(lambda s: "refused" in s.detail, 30, "refused")
    assert refused.state == "waiting for start"
    assert refused.detail == ("--start now refused: no good camera frame in 1 s (no frame "
                              "from the camera yet); not taking off")  # fmt: skip
    start = _send_start(rig)  # an operator's start is refused the same way
    again = state.wait(lambda s: s.detail.startswith(f"start_mission {start} refused"), 20, "")
    assert "no good camera frame" in again.detail
    agent.wait_for("not taking off")
    _never_armed_from(rig, seen)
    assert agent.stop() == 0


def test_stopping_the_vehicle_agent_in_flight_commands_rtl_first(rig: Rig) -> None:
    rig.sim(*FAST)
    vehicle = rig.vehicle()
    rig.link_up()
    ack = rig.client.send(VID, "takeoff", {"alt_m": 4.0}).wait(60)
    assert ack.status == "done", ack
    seen = len(rig.status.items)
    vehicle.signal(signal.SIGTERM)
    rig.status.wait(lambda s: s.mode == "RTL", 10, "RTL before it exits", seen)
    assert vehicle.popen.wait(20) == 0
    assert vehicle.wait_for(r"stopping: rtl commanded, the autopilot shows RTL").string
    rig.vehicle()  # another vehicle agent, to watch: the autopilot flies the RTL by itself
    _landed_home(rig)
