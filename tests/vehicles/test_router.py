"""The agent's MAVLink router (sans-IO): who gets each message, by table; and what a
ground station's message does to the agents' control (the core, against the sim)."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from tests.pairing import Pair
from vehicles import mavlink as mav
from vehicles.agent.router import AGENT, AUTOPILOT, Router, takeover
from vehicles.mavlink import Codec, CopterMode, MavCmd

QGC, MP = 1, 2  # two ground-station links
AP = (1, 1)  # the autopilot: system 1, component 1
GCS_IDS = {QGC: (255, 190), MP: (254, 190)}


def frame(src: tuple[int, int], name: str, **fields: Any) -> Any:
    (msg,) = Codec(0, 0).parse(Codec(*src).pack(name, **fields))
    return msg


def router() -> Router:
    """Autopilot, agent and both ground stations all heard from once."""
    r = Router()
    r.agent_is(1)
    r.route(AUTOPILOT, [frame(AP, "HEARTBEAT", autopilot=3)])
    for link, ids in GCS_IDS.items():
        r.route(link, [frame(ids, "HEARTBEAT", autopilot=8)])
    return r


def _target(name: str, ts: int, tc: int) -> dict[str, Any]:
    if name == "COMMAND_ACK":
        return {"target_system": ts, "target_component": tc, "command": 400}
    return {"target_system": ts, "target_component": tc}


CASES = [
    # (from link, sender ids, message, target system, target component, expected links)
    (AUTOPILOT, AP, "HEARTBEAT", None, None, {QGC, MP}),  # broadcast: every GCS
    (AUTOPILOT, AP, "COMMAND_ACK", 1, 191, set()),  # the agent's reply stays with it
    (AUTOPILOT, AP, "COMMAND_ACK", 255, 190, {QGC}),  # QGC's reply to QGC only
    (AUTOPILOT, AP, "COMMAND_ACK", 254, 0, {MP}),  # a whole system: where it lives
    (AUTOPILOT, AP, "COMMAND_ACK", 0, 0, {QGC, MP}),  # untargeted: everyone
    (AUTOPILOT, AP, "COMMAND_ACK", 77, 0, set()),  # nobody seen as 77: dropped
    (QGC, (255, 190), "HEARTBEAT", None, None, {AUTOPILOT, MP}),  # not back to QGC
    (QGC, (255, 190), "COMMAND_LONG", 1, 1, {AUTOPILOT}),
    (QGC, (255, 190), "COMMAND_LONG", 1, 0, {AUTOPILOT}),  # the agent is no autopilot
    (QGC, (255, 190), "PARAM_REQUEST_LIST", 1, 1, {AUTOPILOT}),
    (QGC, (255, 190), "COMMAND_LONG", 0, 0, {AUTOPILOT, MP}),
    (QGC, (255, 190), "COMMAND_LONG", 254, 190, {MP}),  # GCS to GCS
    (MP, (254, 190), "COMMAND_LONG", 1, 5, set()),  # a component nobody has seen
]


@pytest.mark.parametrize(("link", "src", "name", "ts", "tc", "expected"), CASES)
def test_routes_by_system_and_component(
    link: int, src: tuple[int, int], name: str, ts: int | None, tc: int | None,
    expected: set[int],
) -> None:  # fmt: skip
    r = router()
    fields = {} if ts is None else _target(name, ts, tc or 0)
    msg = frame(src, name, **fields)
    out = r.route(link, [msg])
    dests = [d for d, _ in out]
    assert set(dests) == expected
    assert len(dests) == len(set(dests))  # nothing twice
    assert link not in dests
    assert AGENT not in dests
    assert all(data == mav.raw_bytes(msg) for _, data in out)  # the frame as it came


def test_a_whole_system_target_reaches_the_agent_link_not_the_stations() -> None:
    r = router()
    msg = frame(AP, "COMMAND_ACK", target_system=1, target_component=0, command=400)
    assert r.route(AUTOPILOT, [msg]) == []  # system 1 is the autopilot's own (and the agent)


def test_frames_keep_their_sequence_numbers_and_signatures() -> None:
    station = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = bytes(32)
    station.signing.sign_outgoing = True
    station.seq = 7
    signed = bytes(mav.message("HEARTBEAT").pack(station))
    assert signed[2] & 1  # signed
    (msg,) = Codec(0, 0).parse(signed)
    out = router().route(QGC, [msg])
    assert {d for d, _ in out} == {AUTOPILOT, MP}
    assert all(data == signed for _, data in out)
    assert signed[4] == 7  # sequence number 7, as the station sent it


def test_a_station_that_left_gets_nothing() -> None:
    r = router()
    r.remove(MP)
    assert [d for d, _ in r.route(AUTOPILOT, [frame(AP, "HEARTBEAT")])] == [QGC]


TAKEOVERS = [
    ("SET_MODE", {"target_system": 1, "custom_mode": 5},
     "a ground station changed the mode to LOITER"),
    ("COMMAND_LONG", {"target_system": 1, "command": MavCmd.DO_SET_MODE, "param1": 1,
                      "param2": CopterMode.RTL}, "a ground station changed the mode to RTL"),
    ("COMMAND_LONG", {"target_system": 1, "command": MavCmd.NAV_LAND},
     "a ground station took control (MAV_CMD_NAV_LAND)"),
    ("COMMAND_INT", {"target_system": 0, "command": MavCmd.DO_REPOSITION},
     "a ground station took control (MAV_CMD_DO_REPOSITION)"),
    ("SET_POSITION_TARGET_LOCAL_NED", {"target_system": 1},
     "a ground station took control (SET_POSITION_TARGET_LOCAL_NED)"),
    ("COMMAND_LONG", {"target_system": 2, "command": MavCmd.NAV_LAND}, ""),  # another vehicle
    ("COMMAND_LONG", {"target_system": 1, "command": 512}, ""),  # REQUEST_MESSAGE
    ("PARAM_SET", {"target_system": 1}, ""),
    ("HEARTBEAT", {}, ""),
]  # fmt: skip


@pytest.mark.parametrize(("name", "fields", "reason"), TAKEOVERS)
def test_what_takes_control(name: str, fields: dict[str, Any], reason: str) -> None:
    assert takeover(frame((255, 190), name, **fields), 1) == reason


def test_a_ground_station_mode_change_fails_the_running_command_with_the_reason() -> None:
    pair = Pair()
    pair.airborne(10.0)
    cid = pair.send("set_position", {"north_m": 200.0, "down_m": -10.0})
    pair.run(1.0)
    pair.routed("SET_MODE", target_system=1, base_mode=1, custom_mode=CopterMode.LOITER)
    ack = pair.wait_terminal(cid, 5.0)
    assert ack.status == "failed"
    assert ack.detail == "a ground station changed the mode to LOITER"
    pair.run(1.0)
    assert pair.sim.ctl.mode == CopterMode.LOITER  # the agent does not fight the pilot


def test_a_ground_station_setpoint_in_guided_takes_control_without_a_mode_change() -> None:
    pair = Pair()
    pair.airborne(10.0)
    cid = pair.send("set_position", {"north_m": 200.0, "down_m": -10.0})
    pair.run(1.0)
    pair.routed("SET_POSITION_TARGET_LOCAL_NED", target_system=1, target_component=1,
                coordinate_frame=1, type_mask=mav.MASK_POSITION_ONLY, z=-10.0)  # fmt: skip
    ack = pair.wait_terminal(cid, 5.0)
    assert (ack.status, ack.detail) == (
        "failed", "a ground station took control (SET_POSITION_TARGET_LOCAL_NED)"
    )  # fmt: skip
    assert pair.core.executor.controller is None
