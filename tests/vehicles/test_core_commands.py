"""Every built-in command, vehicle core against simulator core, under the fake clock.

Each test asserts what the autopilot (the sim) now does — the meaning the ack promises —
and the ack itself. The sim boots with its EKF ready after 3 s unless a test says so.
"""

from __future__ import annotations

import json
import math

import msgspec
import pytest
from pairing import Pair

from fabric import messages
from vehicles import mavlink as mav
from vehicles.agent.config import ControllerLoss, VehicleConfig
from vehicles.geo import offset_to_latlon
from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig as SimConfig

GUIDED, STABILIZE, LOITER = CopterMode.GUIDED, CopterMode.STABILIZE, CopterMode.LOITER


def flying(alt_m: float = 10.0, **sim: object) -> Pair:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=3.0, **sim))  # type: ignore[arg-type]
    pair.airborne(alt_m)
    return pair


def ned(pair: Pair) -> tuple[float, float, float]:
    return pair.sim.airframe.true_ned


# --- the thesis sequence -----------------------------------------------------------------


def test_the_thesis_client_sequence_as_json_flies_to_10_m_and_is_answered_in_json() -> None:
    pair = Pair()
    for key, body in [
        ("arm", b'{"command": "arm", "args": {}}'),
        ("set_speed", b'{"command": "setSpeed", "args": {"groundSpeed": 5}}'),
        ("takeoff", b'{"command": "takeOff", "args": {"z": 10}}'),
    ]:
        pair.raw(key, body)
        pair.run_until(lambda: pair.of("anonymous") and pair.of("anonymous")[-1].terminal, 60.0)
        last = pair.of("anonymous")[-1]
        assert (last.command, last.status) == (key, "done"), last
    pair.run(3.0)
    assert pair.alt == pytest.approx(10.0, abs=0.5)
    assert pair.sim.ctl.speeds.xy_m_s == 5.0
    assert pair.sim.ctl.mode == GUIDED
    # each starts as it arrives (no separate queued) and ends on the autopilot's answer
    assert [a.status for a in pair.of("anonymous")] == ["executing", "done"] * 3
    for pub in pair.published:
        assert pub.encoding == "json"
        wire = json.loads(messages.encode(pub.ack, pub.encoding))
        assert wire["source"] == "anonymous"
    done = [a for a in pair.of("anonymous") if a.status == "done"]
    assert done[1].result == {"speed_m_s": 5.0}
    assert done[2].result is not None
    assert done[2].result["alt_rel_m"] == pytest.approx(10.0, abs=0.5)


def test_the_thesis_sequence_sent_back_to_back_runs_in_order() -> None:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=10.0))
    pair.raw("arm", b'{"command": "arm", "args": {}}')
    pair.raw("set_speed", b'{"command": "setSpeed", "args": {"groundSpeed": 5}}')
    pair.raw("takeoff", b'{"command": "takeOff", "args": {"z": 10}}')
    pair.run_until(lambda: len([a for a in pair.of("anonymous") if a.terminal]) == 3, 60.0)
    runs = [(a.command, a.status) for a in pair.of("anonymous") if a.status != "queued"]
    expected = [(name, status) for name in ("arm", "set_speed", "takeoff")
                for status in ("executing", "done")]  # fmt: skip
    assert runs == expected
    assert pair.alt == pytest.approx(10.0, abs=0.5)


def test_msgpack_commands_are_answered_in_msgpack() -> None:
    pair = Pair()
    assert pair.command("get_state").status == "done"
    assert {p.encoding for p in pair.published} == {"msgpack"}


# --- arm, disarm, takeoff ----------------------------------------------------------------


def test_arm_waits_for_the_ekf_and_is_done_once_armed() -> None:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=20.0))
    ack = pair.command("arm", max_s=60.0)
    assert ack.status == "done", ack
    assert pair.sim.armed
    assert pair.t >= 20.0
    assert ack.result is not None
    assert ack.result["armed"] is True
    assert ack.result["mode"] == "GUIDED"


@pytest.mark.parametrize("late_texts", [False, True])
def test_arm_fails_with_the_autopilots_own_reason_when_the_wait_is_shorter(
    late_texts: bool,
) -> None:
    pair = Pair(config=VehicleConfig(id="1", system_id=1, arm_wait_s=5.0),
                sim=SimConfig(sysid=1, ekf_delay_s=20.0), late_texts=late_texts)  # fmt: skip
    ack = pair.command("arm", max_s=30.0)
    assert ack.status == "failed"
    assert "PreArm: Need Position Estimate" in ack.detail
    assert "waited 5 s" in ack.detail
    assert pair.t < 15.0
    assert not pair.sim.armed


def test_arm_wait_ready_s_overrides_the_configured_wait() -> None:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=20.0))
    ack = pair.command("arm", {"wait_ready_s": 2.0}, max_s=30.0)
    assert ack.status == "failed"
    assert "PreArm: Need Position Estimate" in ack.detail


def test_arm_from_stabilize_puts_guided_first() -> None:
    pair = Pair()
    pair.run(4.0)
    assert pair.sim.ctl.mode == STABILIZE
    modes: list[int] = [pair.sim.ctl.mode]
    ack = pair.send("arm")
    while pair.terminal(ack) is None:
        pair.step()
        if not modes or modes[-1] != pair.sim.ctl.mode:
            modes.append(pair.sim.ctl.mode)
    assert pair.terminal(ack).status == "done"  # type: ignore[union-attr]
    assert modes[:2] == [STABILIZE, GUIDED]
    assert pair.sim.armed
    assert pair.sim.ctl.mode == GUIDED


def test_arm_keeps_loiter_as_is_when_already_flying_modes_are_armable() -> None:
    pair = Pair()
    pair.run(4.0)
    pair.pilot_mode(LOITER)
    pair.run(1.0)
    assert pair.command("arm").status == "done"
    assert pair.sim.ctl.mode == GUIDED  # on the ground the thesis framework went GUIDED


def test_disarm_on_the_ground_and_refused_in_flight() -> None:
    pair = Pair()
    assert pair.command("arm").status == "done"
    ack = pair.command("disarm")
    assert ack.status == "done"
    assert not pair.sim.armed
    pair.airborne(5.0)
    ack = pair.command("disarm")
    assert ack.status == "failed"
    assert "disarm refused: MAV_RESULT_FAILED" in ack.detail
    assert pair.sim.armed


def test_an_armed_copter_that_does_not_take_off_disarms_and_takeoff_still_works() -> None:
    pair = Pair()
    assert pair.command("arm").status == "done"
    pair.run_until(lambda: not pair.sim.armed, 15.0)
    assert not pair.sim.armed  # DISARM_DELAY: the autopilot gave up waiting
    pair.run_until(lambda: not pair.status().armed, 2.0)
    assert pair.status().armed is False
    ack = pair.command("takeoff", {"alt_m": 5.0})
    assert ack.status == "done", ack
    assert pair.alt == pytest.approx(5.0, abs=0.5)


def test_takeoff_from_the_ground_arms_first() -> None:
    pair = Pair()
    ack = pair.command("takeoff", {"alt_m": 4.0})
    assert ack.status == "done", ack
    assert pair.sim.armed
    assert pair.alt >= 3.7


def test_takeoff_while_flying_fails_saying_so() -> None:
    pair = flying(5.0)
    ack = pair.command("takeoff", {"alt_m": 8.0})
    assert ack.status == "failed"
    assert "already flying" in ack.detail


def test_takeoff_fails_when_the_pilot_changes_mode_during_the_climb() -> None:
    pair = Pair()
    assert pair.command("arm").status == "done"
    cid = pair.send("takeoff", {"alt_m": 30.0})
    pair.run_until(lambda: pair.alt > 3.0, 20.0)
    pair.pilot_mode(LOITER)
    ack = pair.wait_terminal(cid, 5.0)
    assert ack.status == "failed"
    assert ack.detail == "mode changed to LOITER"


# --- land, rtl, set_mode, hold -----------------------------------------------------------


def test_land_is_done_when_on_the_ground_and_disarmed() -> None:
    pair = flying(5.0)
    ack = pair.command("land", max_s=60.0)
    assert ack.status == "done", ack
    assert not pair.sim.armed
    assert pair.alt == pytest.approx(0.0, abs=0.2)
    assert ack.result is not None
    assert ack.result["landed"] is True


def test_rtl_returns_home_lands_and_disarms() -> None:
    pair = flying(5.0)
    assert pair.command("move_by", {"forward_m": 12.0, "right_m": 5.0}).status == "done"
    ack = pair.command("rtl", max_s=120.0)
    assert ack.status == "done", ack
    n, e, _ = ned(pair)
    assert math.hypot(n, e) < 1.0
    assert not pair.sim.armed
    assert ack.result is not None
    assert ack.result["home_error_m"] < 1.0


def test_rtl_and_land_on_the_ground_are_done_at_once() -> None:
    pair = Pair()
    pair.run(1.0)
    for name in ("rtl", "land"):
        ack = pair.command(name, max_s=1.0)
        assert ack.status == "done"


def test_rtl_fails_when_the_pilot_takes_over() -> None:
    pair = flying(5.0)
    cid = pair.send("rtl")
    pair.run(2.0)
    pair.pilot_mode(LOITER)
    ack = pair.wait_terminal(cid, 5.0)
    assert ack.status == "failed"
    assert "LOITER" in ack.detail


def test_set_mode_is_done_when_the_heartbeat_shows_it() -> None:
    pair = flying(5.0)
    ack = pair.command("set_mode", {"mode": "loiter"})
    assert ack.status == "done"
    assert ack.result == {"mode": "LOITER"}
    assert pair.sim.ctl.mode == LOITER


def test_set_mode_names_the_known_modes_when_unknown() -> None:
    pair = Pair()
    ack = pair.command("set_mode", {"mode": "barrel_roll"})
    assert ack.status == "rejected"
    assert "unknown mode 'barrel_roll'" in ack.detail
    assert "GUIDED" in ack.detail
    assert pair.core.status().rejected == {"arguments": 1}


def test_an_unknown_mode_is_refused_before_it_takes_motion_control() -> None:
    pair = Pair()
    pair.airborne(5.0, source="croprow", priority=1)
    moving = pair.send("move_by", {"forward_m": 20.0}, source="croprow", priority=1)
    pair.run(1.0)
    ack = pair.command("set_mode", {"mode": "warp"}, source="intruder", priority=200)
    assert ack.status == "rejected"
    assert pair.status().controller == "croprow"
    assert pair.wait_terminal(moving, 30.0).status == "done"  # never preempted
    assert pair.command("set_mode", {"mode": "loiter"}, priority=5).status == "done"


def test_hold_stops_the_copter() -> None:
    pair = flying(5.0)
    pair.send("set_velocity", {"north_m_s": 4.0})
    pair.run(1.0)
    assert pair.sim.airframe.vel_ned[0] > 3.0
    ack = pair.command("hold")
    assert ack.status == "done"
    assert math.hypot(*pair.sim.airframe.vel_ned) < 0.3
    here = ned(pair)
    pair.run(3.0)
    assert math.dist(here, ned(pair)) < 0.3


# --- position, velocity, yaw -------------------------------------------------------------


def test_set_position_local_flies_to_the_ned_point() -> None:
    pair = flying(5.0)
    ack = pair.command("set_position", {"north_m": 10.0, "east_m": -5.0, "down_m": -8.0})
    assert ack.status == "done", ack
    assert math.dist(ned(pair), (10.0, -5.0, -8.0)) < 0.5
    assert ack.result is not None
    assert ack.result["north_m"] == pytest.approx(10.0, abs=0.5)


def test_set_position_thesis_form_takes_x_y_z_as_ned() -> None:
    pair = flying(5.0)
    pair.run(3.5)  # "agent"'s motion lease runs out: anonymous may take control
    pair.raw("set_position", b'{"command": "setPosition", "args": {"x": 4, "y": 3, "z": -6}}')
    pair.run_until(lambda: any(a.terminal for a in pair.of("anonymous")), 30.0)
    assert pair.of("anonymous")[-1].status == "done"
    assert math.dist(ned(pair), (4.0, 3.0, -6.0)) < 0.5


def test_set_position_body_offset_is_relative_to_the_nose() -> None:
    pair = flying(5.0)
    assert pair.command("set_yaw", {"heading_deg": 90.0}).status == "done"
    n0, e0, d0 = ned(pair)
    ack = pair.command("set_position", {"north_m": 6.0, "east_m": 2.0, "down_m": -1.0,
                                        "frame": "body_offset"})  # fmt: skip
    assert ack.status == "done", ack
    n, e, d = ned(pair)  # facing east: forward is east, right is south
    assert (n - n0, e - e0, d - d0) == pytest.approx((-2.0, 6.0, -1.0), abs=0.5)


def test_move_by_moves_in_the_body_frame_and_turns() -> None:
    pair = flying(5.0)
    assert pair.command("set_yaw", {"heading_deg": 180.0}).status == "done"
    n0, e0, d0 = ned(pair)
    ack = pair.command("move_by", {"forward_m": 5.0, "right_m": 1.0, "down_m": 1.0,
                                   "yaw_deg": 90.0})  # fmt: skip
    assert ack.status == "done", ack
    n, e, d = ned(pair)  # facing south: forward is south, right is west
    assert (n - n0, e - e0, d - d0) == pytest.approx((-5.0, -1.0, 1.0), abs=0.5)
    pair.run(3.0)
    assert pair.core.model.heading_deg == pytest.approx(270.0, abs=5.0)


def test_motion_on_the_ground_fails_take_off_first() -> None:
    pair = Pair()
    pair.run(1.0)
    for name, args in [
        ("move_by", {"forward_m": 1.0}),
        ("set_position", {"down_m": -3.0}),
        ("set_velocity", {"north_m_s": 1.0}),
        ("set_yaw", {"heading_deg": 9}),
    ]:
        ack = pair.command(name, args, max_s=2.0)  # fmt: skip
        assert ack.status == "failed", name
        assert "take off first" in ack.detail


def test_set_velocity_is_done_at_speed_and_the_autopilot_stops_after_3_s() -> None:
    lenient = ControllerLoss(stream_timeout_s=30.0)  # the agent's own stream check off
    pair = Pair(VehicleConfig(id="1", system_id=1, controller_loss=lenient))
    pair.airborne(5.0)
    sent = pair.t
    ack = pair.command("set_velocity", {"north_m_s": 3.0, "east_m_s": 1.0})
    assert ack.status == "done", ack
    assert ack.result is not None
    assert ack.result["north_m_s"] == pytest.approx(3.0, abs=0.3)
    assert ack.result["east_m_s"] == pytest.approx(1.0, abs=0.3)
    pair.run_until(lambda: math.hypot(*pair.sim.airframe.vel_ned) < 0.1, 10.0)
    assert 3.0 <= pair.t - sent <= 6.0  # GUID_TIMEOUT 3 s, then braking
    assert pair.sim.ctl.mode == GUIDED


def test_set_velocity_in_the_body_frame() -> None:
    pair = flying(5.0)
    assert pair.command("set_yaw", {"heading_deg": 90.0}).status == "done"
    ack = pair.command("set_velocity", {"north_m_s": 2.0, "frame": "body"})
    assert ack.status == "done", ack
    vn, ve, _ = pair.sim.airframe.vel_ned
    assert (vn, ve) == pytest.approx((0.0, 2.0), abs=0.3)


def test_set_yaw_absolute_and_relative() -> None:
    pair = flying(5.0)
    ack = pair.command("set_yaw", {"heading_deg": 90.0, "rate_deg_s": 45.0})
    assert ack.status == "done", ack
    assert math.degrees(pair.sim.airframe.yaw_rad) % 360 == pytest.approx(90.0, abs=3.5)
    ack = pair.command("set_yaw", {"heading_deg": -30.0, "relative": True})
    assert ack.status == "done", ack
    assert math.degrees(pair.sim.airframe.yaw_rad) % 360 == pytest.approx(60.0, abs=3.5)
    ack = pair.command("set_yaw", {"heading_deg": 350.0})
    assert ack.status == "done", ack
    assert pair.core.model.heading_deg == pytest.approx(350.0, abs=3.5)


def test_set_speed_changes_the_autopilots_horizontal_speed() -> None:
    pair = flying(5.0)
    ack = pair.command("set_speed", {"ground_m_s": 3.0})
    assert ack.status == "done"
    assert pair.sim.ctl.speeds.xy_m_s == 3.0


def test_set_speed_thesis_air_speed_is_taken_as_ground_speed_on_a_copter() -> None:
    pair = flying(5.0)
    pair.run(3.5)  # "agent"'s lease over (set_speed is not motion: it does not matter)
    pair.raw("set_speed", b'{"command": "setSpeed", "args": {"airSpeed": 4}}')
    (ack,) = [a for a in pair.of("anonymous") if a.terminal]
    assert (ack.status, ack.result) == ("done", {"speed_m_s": 4.0})
    assert pair.sim.ctl.speeds.xy_m_s == 4.0


def test_goto_flies_to_lat_lon_alt() -> None:
    pair = flying(5.0)
    home = pair.sim.cfg.home
    lat, lon = offset_to_latlon(home.lat_deg, home.lon_deg, 15.0, -10.0)
    ack = pair.command("goto", {"lat_deg": lat, "lon_deg": lon, "alt_m": 12.0})
    assert ack.status == "done", ack
    n, e, _ = ned(pair)
    assert (n, e, pair.alt) == pytest.approx((15.0, -10.0, 12.0), abs=0.5)


# --- payload -----------------------------------------------------------------------------


def test_gimbal_points_the_camera() -> None:
    pair = Pair()
    ack = pair.command("gimbal", {"pitch_deg": -45.0, "yaw_deg": 20.0})
    assert ack.status == "done"
    assert (pair.sim.gimbal_pitch_deg, pair.sim.gimbal_yaw_deg) == (-45.0, 20.0)


def test_set_servo_sets_the_output_and_motor_channels_are_refused() -> None:
    pair = Pair()
    ack = pair.command("set_servo", {"channel": 7, "pwm": 1700})
    assert ack.status == "done"
    assert pair.sim.servos[6] == 1700
    ack = pair.command("set_servo", {"channel": 2, "pwm": 1700})
    assert ack.status == "failed"
    assert ack.detail == "set_servo refused: MAV_RESULT_FAILED"


def test_spray_turns_the_sprayer_on_with_a_rate_and_off() -> None:
    pair = Pair()
    ack = pair.command("spray", {"on": True, "rate": 0.25})
    assert ack.status == "done"
    assert pair.sim.sprayer_on
    assert pair.sim.servos[8] == 1250  # channel 9 between 1000 and 2000 us
    assert ack.result == {"on": True, "rate": 0.25, "channel": 9, "pwm": 1250}
    ack = pair.command("spray", {"on": False, "rate": 0.25})
    assert ack.status == "done"
    assert not pair.sim.sprayer_on
    assert pair.sim.servos[8] == 1000


def test_spray_fails_when_the_autopilot_has_no_sprayer() -> None:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=3.0, sprayer_enabled=False))
    ack = pair.command("spray", {"on": True})
    assert ack.status == "failed"
    assert "spray refused" in ack.detail


# --- missions ----------------------------------------------------------------------------


def square(pair: Pair, side_m: float = 10.0, alt_m: float = 6.0) -> list[dict[str, float]]:
    home = pair.sim.cfg.home
    points = [(side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    return [
        dict(zip(("lat_deg", "lon_deg"), offset_to_latlon(home.lat_deg, home.lon_deg, n, e),
                 strict=True)) | {"alt_m": alt_m}
        for n, e in points
    ]  # fmt: skip


def test_mission_upload_then_start_flies_it_in_auto() -> None:
    pair = Pair()
    pair.run(4.0)  # home known
    ack = pair.command("mission", {"waypoints": square(pair), "takeoff_alt_m": 6.0})
    assert ack.status == "done", ack
    assert ack.result == {"items": 6, "waypoints": 3}
    assert pair.sim.mission.count == 6
    ack = pair.command("mission_start", max_s=60.0)
    assert ack.status == "done", ack
    assert pair.sim.ctl.mode == CopterMode.AUTO
    seen: list[tuple[int, tuple[float, float]]] = []
    while pair.core.model.mission_reached < 4 and pair.t < 120.0:
        pair.step()
        reached = pair.core.model.mission_reached
        if reached >= 2 and (not seen or seen[-1][0] != reached):
            seen.append((reached, ned(pair)[:2]))
    # items: 0 home, 1 takeoff, 2..4 the square's corners, 5 RTL
    assert [s for s, _ in seen] == [2, 3, 4]
    for (_, (n, e)), corner in zip(seen, [(10.0, 0.0), (10.0, 10.0), (0.0, 10.0)], strict=True):
        assert math.dist((n, e), corner) <= pair.sim.cfg.wp_radius_m + 0.5


def test_mission_start_from_a_later_item_skips_the_first_ones() -> None:
    pair = Pair()
    pair.run(4.0)
    ack = pair.command("mission", {"waypoints": square(pair), "takeoff_alt_m": 6.0})
    assert ack.status == "done", ack
    ack = pair.command("mission_start", {"first_item": 3}, max_s=60.0)
    assert ack.status == "done", ack
    pair.run_until(lambda: pair.core.model.mission_reached >= 0, 60.0)
    assert pair.core.model.mission_reached == 3
    n, e, _ = ned(pair)
    assert math.dist((n, e), (10.0, 10.0)) <= pair.sim.cfg.wp_radius_m + 0.5


def test_mission_start_wait_is_done_when_the_mission_completes() -> None:
    pair = Pair()
    pair.run(4.0)
    wps = square(pair, side_m=6.0, alt_m=5.0)[:1]
    assert pair.command("mission", {"waypoints": wps, "takeoff_alt_m": 5.0}).status == "done"
    ack = pair.command("mission_start", {"wait": True}, max_s=200.0)
    assert ack.status == "done", ack
    assert not pair.sim.armed  # the closing RTL landed and disarmed
    n, e, _ = ned(pair)
    assert math.hypot(n, e) < 1.0


def test_mission_start_without_a_mission_fails() -> None:
    pair = Pair()
    ack = pair.command("mission_start")
    assert ack.status == "failed"
    assert "no mission uploaded" in ack.detail


def test_mission_before_home_is_known_is_refused() -> None:
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=20.0))
    pair.run(1.0)
    ack = pair.command("mission", {"waypoints": [{"lat_deg": 1, "lon_deg": 2, "alt_m": 5}]})
    assert ack.status == "rejected"
    assert "home position unknown" in ack.detail


# --- queries and notices -----------------------------------------------------------------


def test_get_position_answers_with_the_position() -> None:
    pair = flying(5.0)
    ack = pair.command("get_position")
    assert ack.status == "done"
    assert ack.result is not None
    n, e, d = ned(pair)
    assert (ack.result["north_m"], ack.result["east_m"], ack.result["down_m"]) == pytest.approx(
        (n, e, d), abs=0.3
    )
    assert ack.result["alt_rel_m"] == pytest.approx(5.0, abs=0.4)
    assert ack.result["armed"] is True
    home = pair.sim.cfg.home
    assert ack.result["lat_deg"] == pytest.approx(home.lat_deg, abs=1e-4)


def test_get_position_thesis_name() -> None:
    pair = Pair()
    pair.run(1.0)
    pair.raw("get_position", b'{"command": "getPosition", "args": {}}')
    (ack,) = [a for a in pair.of("anonymous") if a.terminal]
    assert ack.status == "done"


def test_get_state_answers_with_the_full_state() -> None:
    pair = flying(5.0)
    ack = pair.command("get_state")
    assert ack.status == "done"
    assert ack.result is not None
    state = msgspec.convert(ack.result, messages.VehicleState)
    assert state.vehicle == "1"
    assert state.status.armed is True
    assert state.status.mode == "GUIDED"
    assert state.status.link == "ok"
    assert state.position.alt_rel_m == pytest.approx(5.0, abs=0.4)
    assert state.home.valid
    assert "takeoff" in state.commands


def test_log_and_stop_agents_emit_to_the_shell() -> None:
    pair = Pair()
    pair.run(1.0)
    ack = pair.command("log", {"record": {"ndvi": 0.61, "note": "row 3"}}, source="ndvi")
    assert ack.status == "done"
    assert ack.result == {"logged": True}
    ack = pair.command("stop_agents", {"reason": "field done"})
    assert ack.status == "done"
    kinds = [(e.kind, e.value) for e in pair.emits]
    assert kinds[1] == ("stop_agents", "field done")
    record = kinds[0][1]
    assert isinstance(record, messages.LogRecord)
    assert record.source == "ndvi"
    assert record.record["ndvi"] == 0.61
    assert "alt_rel_m" in record.record["position"]


def test_done_means_confirmed_for_every_command_kind_and_executed_is_traced() -> None:
    pair = Pair()
    assert pair.command("gimbal", {"pitch_deg": -10.0}).status == "done"
    assert pair.executed
    assert pair.executed[0].request.name == "gimbal"
    sent = [m for m in pair.to_autopilot if m.get_type() == "COMMAND_LONG"
            and m.command == mav.MavCmd.DO_GIMBAL_MANAGER_PITCHYAW]  # fmt: skip
    assert len(sent) == 1


def test_the_system_id_is_learned_from_the_first_autopilot_heartbeat() -> None:
    pair = Pair(VehicleConfig(id="7", system_id=0), SimConfig(sysid=7, ekf_delay_s=3.0))
    assert pair.core.model.system_id == 7
    ack = pair.command("takeoff", {"alt_m": 3.0})
    assert ack.status == "done", ack
    assert all(m.target_system == 7 for m in pair.to_autopilot if hasattr(m, "target_system"))


@pytest.mark.parametrize("settle_s", [2.0, 5.0])
def test_arm_at_boot_ends_armed_in_guided_even_if_the_early_mode_is_reset(
    settle_s: float,
) -> None:
    """ArduCopter resets a mode set in its first seconds to STABILIZE; the agent waits
    3 s, and must notice when the autopilot's own settling takes longer than that."""
    pair = Pair(sim=SimConfig(sysid=1, ekf_delay_s=settle_s + 1.0, boot_settle_s=settle_s))
    ack = pair.command("arm", max_s=30.0)
    assert ack.status == "done", ack
    assert pair.sim.armed
    assert pair.sim.ctl.mode == GUIDED
