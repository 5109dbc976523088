"""Bad input with real processes (issue #6): a camera that stops, bad frames, a vehicle that
refuses the agent's commands, the vehicle agent disappearing. Each time the crop-row agent
logs, says so on its data topics, stays alive, and the vehicle holds, then flies RTL and
lands at home; the agent then exits with one clear line (status 3: the mission ended early
but safely, not done)."""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import count

import msgspec
import numpy as np
import pytest
from rig import VID, Relay, Rig, Watch
from support import Proc

from fabric import keys, messages
from fabric.messages import AgentStatus, CameraFrame

pytestmark = pytest.mark.integration
CAM = keys.camera(VID, "test")  # the agent's camera: the sim's frames, relayed by the test
HOLD_S = "3"


def croprow(rig: Rig, source: str = f"zenoh:{CAM}") -> tuple[Proc, Watch, Watch]:
    """The crop-row agent, and watches of its state and camera topics."""
    state, camera = rig.data("croprow", "state"), rig.data("croprow", "camera")
    agent = rig.start("agent", "croprow", "--vehicle", VID, "--source", source,
                      "--hold-timeout", HOLD_S, "--start", "now")  # fmt: skip
    agent.wait_for("ready", 30)
    return agent, state, camera


def flying(state: Watch) -> AgentStatus:
    """Waits until the mission is looking for or following rows (airborne, streaming)."""
    got: AgentStatus = state.wait(lambda s: s.state in ("search", "follow"), 60, "search")
    return got


def safe_end(rig: Rig, agent: Proc, state: Watch, hold: AgentStatus) -> None:
    """After ``hold``: RTL, landed at home, mission done, the agent gone with status 3."""
    assert agent.popen.poll() is None, agent.lines[-20:]  # holding, not crashed
    rtl = state.wait(lambda s: s.state == "rtl", 30, "rtl after the hold")
    assert state.items.index(rtl) > state.items.index(hold)
    pos = rig.landed(60)
    assert math.hypot(pos.north_m, pos.east_m) < 1.0, pos
    state.wait(lambda s: s.state == "done", 20, "mission done")
    assert agent.popen.wait(20) == 3
    line = agent.wait_for(r"stopped: aborted to a safe landing").string
    assert hold.detail in line, line
    assert not any("Traceback" in x for x in agent.lines), agent.lines


def relayed_flight(rig: Rig) -> tuple[Relay, Proc, Watch, Watch]:
    """The agent flying on frames the test relays, its camera reported ok."""
    rig.sim()
    rig.vehicle()
    rig.link_up()
    relay = rig.relay(CAM)
    agent, state, camera = croprow(rig)
    flying(state)
    camera.wait(lambda s: s.state == "ok", 10, "camera ok")
    return relay, agent, state, camera


@pytest.mark.slow
def test_camera_that_stops_delivering(rig: Rig) -> None:
    relay, agent, state, camera = relayed_flight(rig)
    relay.mode = "stop"
    hold = state.wait(lambda s: s.state == "hold", 20, "hold")
    assert hold.detail == "no usable camera frame for 1 s"
    silent = camera.wait(lambda s: s.state == "silent", 10, "camera silent")
    assert silent.detail.startswith("no frame for")
    safe_end(rig, agent, state, hold)
    assert rig.topics["croprow/state"].items[-1].counters["holds"] == 1


def _bad_frames() -> Callable[[bytes], bytes]:
    """Turns each relayed frame into the next kind of bad frame, round robin."""
    turn = count()
    replace = msgspec.structs.replace

    def corrupt(payload: bytes) -> bytes:
        msg = messages.decode(payload, CameraFrame)
        k = next(turn) % 5
        if k == 0:
            return b"\x93not a frame"
        if k == 1:  # raw pixels that do not fit the stated size
            return messages.encode(replace(msg, data=msg.data[:1000]))
        if k == 2:
            return messages.encode(replace(msg, encoding="jpeg", data=b"\xff\xd8garbage"))
        if k == 3:  # a well-formed frame of another size than the camera's
            small = np.zeros((120, 160, 3), np.uint8).tobytes()
            return messages.encode(replace(msg, width=160, height=120, data=small))
        raw = msgspec.msgpack.decode(payload)
        raw["encoding"] = "rgb16"  # a pixel type no camera source knows
        return msgspec.msgpack.encode(raw)

    return corrupt


def test_frames_of_the_wrong_size_or_type(rig: Rig) -> None:
    relay, agent, state, camera = relayed_flight(rig)
    relay.mode = _bad_frames()
    bad = camera.wait(lambda s: s.state == "bad", 10, "camera bad")
    assert "bad frames so far" in bad.detail
    hold = state.wait(lambda s: s.state == "hold", 20, "hold")
    assert hold.detail.startswith("no usable camera frame for 1 s: "), hold
    assert "bad frames so far" in hold.detail, hold  # the camera's own reason
    safe_end(rig, agent, state, hold)
    reasons = "\n".join(agent.lines)
    for why in ("needs 230400 bytes, got 1000", "the JPEG does not decode",
                "frame size changed from 320x240 to 160x120", "$.encoding"):  # fmt: skip
        assert why in reasons, why
    assert camera.items[-1].counters["bad_frames"] >= 5


@pytest.mark.slow
def test_vehicle_that_rejects_the_commands(rig: Rig) -> None:
    rig.sim()
    rig.vehicle("[safety]\nspeed_cap_m_s = 1.5\n")  # the rows are followed at 2 m/s
    rig.link_up()
    agent, state, _ = croprow(rig, f"zenoh:{keys.camera(VID, 'rgb')}")
    flying(state)
    hold = state.wait(lambda s: s.state == "hold", 60, "hold")
    assert "setpoints refused in a row" in hold.detail, hold
    assert "exceeds the speed cap of 1.5 m/s" in hold.detail, hold
    assert hold.counters["rejected"] >= 5
    safe_end(rig, agent, state, hold)


def test_vehicle_agent_disappearing(rig: Rig) -> None:
    rig.sim()
    vehicle = rig.vehicle()
    rig.link_up()
    agent, state, _ = croprow(rig, f"zenoh:{keys.camera(VID, 'rgb')}")
    flying(state)
    vehicle.kill()  # SIGKILL: its liveliness token goes with its session
    hold = state.wait(lambda s: s.state == "hold", 20, "hold")
    assert hold.detail == "the vehicle agent disappeared"
    seen = len(rig.status.items)
    rig.vehicle()  # back on the same autopilot link
    rig.link_up(seen)
    rtl = state.wait(lambda s: s.state == "rtl", 30, "rtl")
    assert rtl.detail == "the vehicle agent came back after an outage"
    safe_end(rig, agent, state, hold)
