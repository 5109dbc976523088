"""The simulator core in memory under a fake clock: tables, flights and properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sim.sim_harness import Harness

from vehicles import mavlink as mav
from vehicles.mavlink import CopterMode, MavCmd, MavResult
from vehicles.sim.errors import SimError
from vehicles.sim.field import validate_field

GUIDED, LOITER, RTL, LAND, AUTO = (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                                   CopterMode.LAND, CopterMode.AUTO)  # fmt: skip


def set_mode(h: Harness, mode: int) -> int:
    return h.result(MavCmd.DO_SET_MODE, 1, mode)


def texts(h: Harness) -> list[str]:
    return [mav.text_of(m.text) for m in h.of_type("STATUSTEXT")]


def test_only_heartbeat_until_streams_are_requested() -> None:
    h = Harness()
    got = h.run(10.0)
    kinds = {m.get_type() for m in got}
    assert kinds <= {"HEARTBEAT", "STATUSTEXT", "HOME_POSITION"}
    beats = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert 9 <= len(beats) <= 11
    assert beats[0].type == mav.MAV_TYPE_QUADROTOR
    assert beats[0].autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert beats[0].base_mode & mav.ModeFlag.CUSTOM_MODE_ENABLED


def test_set_message_interval_rate_in_simulated_time() -> None:
    h = Harness()
    assert h.result(MavCmd.SET_MESSAGE_INTERVAL, mav.MsgId.GLOBAL_POSITION_INT, 100_000) == 0
    got = [m for m in h.run(10.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert 95 <= len(got) <= 101
    assert h.result(MavCmd.SET_MESSAGE_INTERVAL, mav.MsgId.GLOBAL_POSITION_INT, -1) == 0
    assert not [m for m in h.run(2.0) if m.get_type() == "GLOBAL_POSITION_INT"]


def test_unknown_message_interval_fails_with_statustext() -> None:
    h = Harness()
    assert h.result(MavCmd.SET_MESSAGE_INTERVAL, 12345, 100_000) == MavResult.FAILED
    assert "No ap_message for mavlink id (12345)" in texts(h)


def test_request_data_stream_groups() -> None:
    h = Harness()
    h.send("REQUEST_DATA_STREAM", target_system=1, target_component=1,
           req_stream_id=mav.DataStream.POSITION, req_message_rate=4, start_stop=1)  # fmt: skip
    h.send("REQUEST_DATA_STREAM", target_system=1, target_component=1,
           req_stream_id=mav.DataStream.EXTRA1, req_message_rate=2, start_stop=1)  # fmt: skip
    got = h.run(8.0)
    count = {k: sum(m.get_type() == k for m in got) for k in ("GLOBAL_POSITION_INT", "ATTITUDE")}
    assert 30 <= count["GLOBAL_POSITION_INT"] <= 33
    assert 15 <= count["ATTITUDE"] <= 17
    assert any(m.get_type() == "LOCAL_POSITION_NED" for m in got)  # once the EKF has a position
    h.send("REQUEST_DATA_STREAM", target_system=1, target_component=1,
           req_stream_id=mav.DataStream.ALL, req_message_rate=0, start_stop=0)  # fmt: skip
    assert {m.get_type() for m in h.run(3.0)} <= {"HEARTBEAT"}


def test_request_message_is_acked_then_sent() -> None:
    h = Harness()
    h.ready()
    got = h.command(MavCmd.REQUEST_MESSAGE, mav.MsgId.HOME_POSITION)
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "HOME_POSITION"]
    assert got[1].latitude == round(h.v.cfg.home.lat_deg * 1e7)
    assert h.result(MavCmd.REQUEST_MESSAGE, 9999) == MavResult.FAILED


def test_arming_refused_until_position_estimate() -> None:
    h = Harness(ekf_delay_s=5.0)
    h.run(2.5)
    assert set_mode(h, GUIDED) == 0
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == MavResult.FAILED
    assert "PreArm: Need Position Estimate" in texts(h)
    severity = [m.severity for m in h.of_type("STATUSTEXT") if "PreArm" in mav.text_of(m.text)]
    assert severity == [mav.Severity.CRITICAL]
    h.run(3.0)
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0
    assert h.v.armed


@pytest.mark.parametrize(
    ("mode", "expected"),
    [
        (RTL, "Arm: RTL mode not armable"),
        (LAND, "Arm: LAND mode not armable"),
        (AUTO, "Arm: AUTO mode not armable"),
    ],
)
def test_modes_that_do_not_arm(mode: CopterMode, expected: str) -> None:
    h = Harness()
    h.ready()
    assert set_mode(h, mode) == 0
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == MavResult.FAILED
    assert expected in texts(h)


def test_mode_change_in_first_two_seconds_is_reset() -> None:
    h = Harness()
    h.run(1.0)
    assert set_mode(h, GUIDED) == 0
    h.run(2.0)
    beats = h.of_type("HEARTBEAT")
    assert beats[-1].custom_mode == CopterMode.STABILIZE
    assert set_mode(h, GUIDED) == 0
    h.run(2.0)
    assert h.of_type("HEARTBEAT")[-1].custom_mode == GUIDED


def test_armed_on_the_ground_disarms_after_ten_seconds() -> None:
    h = Harness()
    h.ready()
    set_mode(h, GUIDED)
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0
    took = h.run_until(lambda: not h.v.armed, 20.0)
    assert 9.9 <= took <= 10.5


@pytest.mark.parametrize(
    ("setup", "cmd", "params", "expected"),
    [
        ("disarmed", MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10), MavResult.FAILED),
        ("armed", MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10), MavResult.ACCEPTED),
        ("armed", MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, -1), MavResult.FAILED),
        ("armed", MavCmd.DO_CHANGE_SPEED, (1, 5), MavResult.ACCEPTED),
        ("armed", MavCmd.DO_CHANGE_SPEED, (1, 0), MavResult.DENIED),
        ("armed", MavCmd.DO_CHANGE_SPEED, (7, 3), MavResult.DENIED),
        ("stabilize", MavCmd.DO_CHANGE_SPEED, (1, 5), MavResult.FAILED),
        ("armed", MavCmd.CONDITION_YAW, (90, 0, 1, 0), MavResult.ACCEPTED),
        ("armed", MavCmd.CONDITION_YAW, (400, 0, 1, 0), MavResult.FAILED),
        ("armed", MavCmd.DO_SET_SERVO, (9, 1700), MavResult.ACCEPTED),
        ("armed", MavCmd.DO_SET_SERVO, (1, 1700), MavResult.FAILED),
        ("armed", MavCmd.DO_SPRAYER, (1,), MavResult.ACCEPTED),
        ("armed", MavCmd.DO_GIMBAL_MANAGER_PITCHYAW, (-45, 10), MavResult.ACCEPTED),
        ("armed", MavCmd.DO_MOUNT_CONTROL, (-30, 0, 0, 0, 0, 0, 2), MavResult.ACCEPTED),
        ("armed", MavCmd.DO_REPOSITION, (), MavResult.UNSUPPORTED),
        ("armed", MavCmd.MISSION_START, (1, 0), MavResult.DENIED),
        ("armed", 31999, (), MavResult.UNSUPPORTED),
        ("armed", MavCmd.COMPONENT_ARM_DISARM, (3,), MavResult.UNSUPPORTED),
        ("flying", MavCmd.COMPONENT_ARM_DISARM, (0,), MavResult.FAILED),
        ("flying", MavCmd.NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 20), MavResult.FAILED),
        ("disarmed", MavCmd.DO_SET_MODE, (1, 99), MavResult.FAILED),
        ("disarmed", MavCmd.DO_SET_MODE, (0, 4), MavResult.UNSUPPORTED),
    ],
)
def test_command_results(setup: str, cmd: int, params: tuple[float, ...], expected: int) -> None:
    h = Harness()
    h.ready()
    if setup != "stabilize":
        set_mode(h, GUIDED)
    if setup in ("armed", "flying"):
        assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0
    if setup == "flying":
        h.result(MavCmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5)
        h.run(2.0)
    assert h.result(cmd, *params) == expected


def test_command_int_takeoff_frame_and_reposition() -> None:
    h = Harness()
    h.ready()
    set_mode(h, GUIDED)
    h.result(MavCmd.COMPONENT_ARM_DISARM, 1)

    def command_int(cmd: int, frame: int, **fields: float) -> int:
        [ack] = [
            m
            for m in h.send(
                "COMMAND_INT",
                target_system=1,
                target_component=1,
                command=cmd,
                frame=frame,
                **fields,
            )
            if m.get_type() == "COMMAND_ACK"
        ]
        return int(ack.result)

    assert command_int(MavCmd.NAV_TAKEOFF, mav.MavFrame.LOCAL_NED, z=10) == MavResult.DENIED
    assert command_int(MavCmd.NAV_TAKEOFF, mav.MavFrame.GLOBAL_RELATIVE_ALT, z=10) == 0
    h.run_until(lambda: h.alt > 9.95, 20)
    lat, lon = h.v.frame.to_global(20.0, 0.0, 0.0)[:2]
    x, y = round(lat * 1e7), round(lon * 1e7)
    frame = mav.MavFrame.GLOBAL_RELATIVE_ALT_INT
    assert command_int(MavCmd.DO_REPOSITION, frame, x=x, y=y, z=15) == 0
    h.run_until(lambda: math.dist(h.v.airframe.est_ned, (20.0, 0.0, -15.0)) < 0.1, 30)


def test_guided_takeoff_reaches_ten_metres_at_the_climb_limit() -> None:
    h = Harness()
    h.guided_airborne(10.0)
    assert 9.5 <= h.alt <= 10.5
    assert -h.v.airframe.vel_ned[2] <= h.v.cfg.speed_up_m_s + 1e-6
    h.run(5.0)
    assert h.alt == pytest.approx(10.0, abs=0.05)


def test_landed_state_through_a_flight() -> None:
    h = Harness()
    h.ready()
    h.result(MavCmd.SET_MESSAGE_INTERVAL, mav.MsgId.EXTENDED_SYS_STATE, 200_000)
    h.run(0.5)
    set_mode(h, GUIDED)
    h.result(MavCmd.COMPONENT_ARM_DISARM, 1)
    h.result(MavCmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5)
    h.run(10.0)
    set_mode(h, LAND)
    h.run_until(lambda: not h.v.armed, 60)
    h.run(1.0)
    states = [m.landed_state for m in h.of_type("EXTENDED_SYS_STATE")]
    seen = [s for i, s in enumerate(states) if i == 0 or states[i - 1] != s]
    assert seen == [1, 3, 2, 4, 1]


def local_target(h: Harness, frame: int, mask: int, **fields: float) -> None:
    assert h.send("SET_POSITION_TARGET_LOCAL_NED", target_system=1, target_component=1,
                  coordinate_frame=frame, type_mask=mask, **fields) == []  # fmt: skip


def test_position_target_local_ned_is_reached_and_never_acked() -> None:
    h = Harness()
    h.guided_airborne()
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_POSITION_ONLY, x=50, y=-20, z=-12)
    took = h.run_until(lambda: math.dist(h.v.airframe.est_ned, (50, -20, -12)) < 0.2, 60)
    speed = max(math.hypot(*h.v.airframe.vel_ned[:2]), 0)
    assert took > 50 / h.v.cfg.speed_xy_m_s
    assert speed < 1
    assert math.degrees(h.v.airframe.yaw_rad) == pytest.approx(
        math.degrees(math.atan2(-20, 50)), abs=3
    )


def test_body_offset_target_uses_the_heading() -> None:
    h = Harness()
    h.guided_airborne()
    assert h.result(MavCmd.CONDITION_YAW, 90, 0, 1, 0) == 0
    h.run_until(lambda: abs(h.v.airframe.yaw_rad - math.pi / 2) < 0.01, 10)
    mask = mav.MASK_POSITION_ONLY & ~mav.TypeMask.YAW_RATE_IGNORE
    local_target(h, mav.MavFrame.BODY_OFFSET_NED, mask, x=10, y=0, z=0, yaw_rate=0)
    h.run_until(lambda: math.dist(h.v.airframe.est_ned[:2], (0, 10)) < 0.1, 30)
    assert abs(h.v.airframe.yaw_rad - math.pi / 2) < 0.01


def test_velocity_target_and_guid_timeout_stop() -> None:
    h = Harness()
    h.guided_airborne()
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_VELOCITY_ONLY, vx=2.0, vy=0, vz=0)
    h.run(2.5)
    assert h.v.airframe.vel_ned[0] == pytest.approx(2.0, abs=0.05)
    north_at_timeout = None
    h.run(0.6)
    north_at_timeout = h.v.airframe.est_ned[0]
    h.run(8.0)
    assert math.hypot(*h.v.airframe.vel_ned) < 0.05
    stopped_at = h.v.airframe.est_ned[0]
    assert stopped_at - north_at_timeout < 2.0
    h.run(10.0)
    assert h.v.airframe.est_ned[0] == pytest.approx(stopped_at, abs=0.05)


def test_velocity_stream_keeps_flying_past_the_timeout() -> None:
    h = Harness()
    h.guided_airborne()
    for _ in range(10):
        local_target(h, mav.MavFrame.BODY_NED, mav.MASK_VELOCITY_ONLY, vx=1.0, vy=0, vz=0)
        h.run(1.0)
    assert h.v.airframe.vel_ned[0] == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("frame", [mav.MavFrame.GLOBAL_RELATIVE_ALT_INT, mav.MavFrame.GLOBAL_INT])
def test_global_int_target_in_relative_and_amsl_frames(frame: int) -> None:
    h = Harness()
    h.guided_airborne()
    lat, lon, _ = h.v.frame.to_global(-30.0, 40.0, 0.0)
    alt = 20.0 if frame == mav.MavFrame.GLOBAL_RELATIVE_ALT_INT else h.v.cfg.home.alt_m + 20.0
    h.send("SET_POSITION_TARGET_GLOBAL_INT", target_system=1, target_component=1,
           coordinate_frame=frame, type_mask=mav.MASK_POSITION_ONLY,
           lat_int=round(lat * 1e7), lon_int=round(lon * 1e7), alt=alt)  # fmt: skip
    h.run_until(lambda: math.dist(h.v.airframe.est_ned, (-30, 40, -20)) < 0.2, 60)


def test_invalid_target_stops_and_holds() -> None:
    h = Harness()
    h.guided_airborne()
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_VELOCITY_ONLY, vx=3.0)
    h.run(3.0)
    local_target(h, mav.MavFrame.GLOBAL, mav.MASK_VELOCITY_ONLY, vx=3.0)  # not a local frame
    h.run(6.0)
    assert math.hypot(*h.v.airframe.vel_ned) < 0.05


def test_rtl_climbs_returns_lands_and_disarms_at_home() -> None:
    h = Harness()
    h.guided_airborne(5.0)
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_POSITION_ONLY, x=40, y=30, z=-5)
    h.run_until(lambda: math.dist(h.v.airframe.est_ned, (40, 30, -5)) < 0.5, 60)
    assert h.result(MavCmd.NAV_RETURN_TO_LAUNCH) == 0
    peak = 0.0

    def done() -> bool:
        nonlocal peak
        peak = max(peak, h.alt)
        return not h.v.armed

    h.run_until(done, 120)
    assert peak == pytest.approx(h.v.cfg.rtl_alt_m, abs=0.3)
    assert math.hypot(*h.v.airframe.est_ned[:2]) < 0.5
    assert h.v.ctl.land_complete
    assert h.v.airframe.on_ground
    assert h.v.ctl.mode == RTL


def test_battery_low_triggers_rtl() -> None:
    h = Harness(battery_mah=120.0)
    h.guided_airborne(5.0)
    h.run_until(lambda: h.v.ctl.mode == RTL, 120)
    assert any(t.startswith("Battery 1 is low") for t in texts(h))
    assert h.of_type("HEARTBEAT")[-1].system_status == mav.MavState.CRITICAL or h.run(1.5)
    assert h.of_type("HEARTBEAT")[-1].system_status == mav.MavState.CRITICAL


def only(kind: str, replies: list[mav.Message]) -> mav.Message:
    [msg] = [m for m in replies if m.get_type() == kind]
    return msg


def upload(h: Harness, items: list[dict[str, float]]) -> list[mav.Message]:
    """Run the upload protocol; the last replies (MISSION_ACK, maybe MISSION_CURRENT)."""
    replies = h.send("MISSION_COUNT", target_system=1, target_component=1, count=len(items) + 1)
    for _ in range(len(items) + 1):
        request = only("MISSION_REQUEST_INT", replies)
        seq = request.seq
        item = items[seq - 1] if seq else {"command": 16, "frame": 0}
        replies = h.send("MISSION_ITEM_INT", target_system=1, target_component=1, seq=seq, **item)
    return replies


def test_mission_upload_download_and_auto_flight() -> None:
    h = Harness()
    h.ready()
    pts = [h.v.frame.to_global(n, e, 0.0) for n, e in ((30, 0), (30, 30))]
    rel = mav.MavFrame.GLOBAL_RELATIVE_ALT_INT
    items = [
        {"command": MavCmd.NAV_TAKEOFF, "frame": rel, "z": 10},
        *(
            {
                "command": MavCmd.NAV_WAYPOINT,
                "frame": rel,
                "x": round(lat * 1e7),
                "y": round(lon * 1e7),
                "z": 12,
            }
            for lat, lon, _ in pts
        ),
        {"command": MavCmd.DO_SET_SERVO, "frame": 2, "param1": 9, "param2": 1900},
        {"command": MavCmd.NAV_RETURN_TO_LAUNCH, "frame": rel},
    ]
    ack = only("MISSION_ACK", upload(h, items))
    assert ack.type == mav.MissionResult.ACCEPTED
    [count] = h.send("MISSION_REQUEST_LIST", target_system=1, target_component=1)
    assert count.count == 6
    [item2] = h.send("MISSION_REQUEST_INT", target_system=1, target_component=1, seq=2)
    assert (item2.command, item2.x, item2.z) == (16, items[1]["x"], 12)
    set_mode(h, GUIDED)
    h.result(MavCmd.COMPONENT_ARM_DISARM, 1)
    assert h.result(MavCmd.MISSION_START) == 0
    h.run_until(lambda: not h.v.armed, 240)
    reached = [m.seq for m in h.of_type("MISSION_ITEM_REACHED")]
    assert reached == [1, 2, 3, 5]
    assert h.v.servos[8] == 1900
    assert math.hypot(*h.v.airframe.est_ned[:2]) < 1.0
    assert "Mission: 2 WP" in texts(h)


def test_mission_protocol_errors() -> None:
    h = Harness()
    ack = only("MISSION_ACK", upload(h, [{"command": 31000, "frame": 3}]))
    assert ack.type == mav.MissionResult.UNSUPPORTED
    ack = only("MISSION_ACK", upload(h, [{"command": 16, "frame": mav.MavFrame.LOCAL_NED}]))
    assert ack.type == mav.MissionResult.UNSUPPORTED_FRAME
    [ack] = h.send("MISSION_COUNT", target_system=1, target_component=1, count=3, mission_type=1)
    assert ack.type == mav.MissionResult.UNSUPPORTED
    h.send("MISSION_COUNT", target_system=1, target_component=1, count=3)
    h.run(1.05)
    assert h.of_type("MISSION_REQUEST_INT")[-1].seq == 0
    h.run(8.0)
    assert h.of_type("MISSION_ACK")[-1].type == mav.MissionResult.OPERATION_CANCELLED
    ack = only("MISSION_ACK", h.send("MISSION_CLEAR_ALL", target_system=1, target_component=1))
    assert ack.type == mav.MissionResult.ACCEPTED


def test_auto_without_takeoff_first_is_refused_when_armed() -> None:
    h = Harness()
    h.ready()
    upload(h, [{"command": MavCmd.NAV_WAYPOINT, "frame": 3, "x": 1, "y": 1, "z": 5}])
    set_mode(h, GUIDED)
    h.result(MavCmd.COMPONENT_ARM_DISARM, 1)
    assert set_mode(h, AUTO) == MavResult.FAILED
    assert "Auto: Missing Takeoff Cmd" in texts(h)


def test_wrong_target_system_is_ignored_and_broadcast_is_accepted() -> None:
    h = Harness()
    assert h.command(MavCmd.COMPONENT_ARM_DISARM, 1, target=7) == []
    assert h.v.counters.foreign_target == 1
    [ack] = h.command(MavCmd.REQUEST_AUTOPILOT_CAPABILITIES, 1, target=0)[:1]
    assert ack.get_type() == "COMMAND_ACK"


def test_pose_seam_interpolates_in_time() -> None:
    h = Harness()
    h.guided_airborne(10.0)
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_VELOCITY_ONLY, vx=2.0)
    h.run(2.0)
    now = h.v.boot_s
    p1, p0 = h.v.pose_at(now - 0.5), h.v.pose_at(now - 1.0)
    mid = h.v.pose_at(now - 0.75)
    assert p1.north_m > p0.north_m
    assert mid.north_m == pytest.approx((p0.north_m + p1.north_m) / 2, abs=0.05)
    assert mid.alt_rel_m == pytest.approx(10.0, abs=0.1)
    assert h.v.pose_at(now + 100).time_s == now + 100


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([*list(MavCmd), 0, 1, 999, 31999, 65535]),
            st.lists(
                st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=7, max_size=7
            ),
            st.booleans(),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_every_command_gets_exactly_one_ack(commands: list[tuple[int, list[float], bool]]) -> None:
    h = Harness(ekf_delay_s=0.5, boot_settle_s=0.2, gps_fix_delay_s=0.1)
    h.run(1.0)
    for cmd, params, as_int in commands:
        if as_int:
            fields = {f"param{i + 1}": p for i, p in enumerate(params[:4])}
            got = h.send("COMMAND_INT", target_system=1, target_component=1, command=cmd,
                         frame=6, x=12, y=34, z=params[6], **fields)  # fmt: skip
        else:
            got = h.command(cmd, *params)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1
        assert acks[0].command == cmd
        h.run(0.3)
    assert all(math.isfinite(x) for x in h.v.airframe.est_ned)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=10))
def test_garbage_never_breaks_the_vehicle(chunks: list[bytes]) -> None:
    h = Harness()
    for chunk in chunks:
        h.v.handle_bytes(0, chunk, h.t)
    assert h.result(MavCmd.REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0


def test_field_validation() -> None:
    assert validate_field({"rows": {"count": 5}})["rows"]["count"] == 5
    with pytest.raises(SimError, match="JSON object"):
        validate_field([1, 2])
    with pytest.raises(SimError, match="rows"):
        validate_field({"rows": 3})
    with pytest.raises(SimError, match="finite"):
        validate_field({"soil": {"x": float("nan")}})


def test_runs_are_reproducible_with_noise() -> None:
    def flight() -> tuple[float, ...]:
        h = Harness(seed=7, gust_m_s=0.5, gps_noise_m=1.0)
        h.guided_airborne(5.0)
        h.run(5.0)
        return (*h.v.airframe.true_ned, *h.v.airframe.est_ned)

    first = flight()
    assert flight() == first


def test_change_speed_limits_guided_moves() -> None:
    h = Harness()
    h.guided_airborne()
    assert h.result(MavCmd.DO_CHANGE_SPEED, 1, 3.0) == 0
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_POSITION_ONLY, x=60, y=0, z=-10)
    fastest = 0.0

    def arrived() -> bool:
        nonlocal fastest
        fastest = max(fastest, math.hypot(*h.v.airframe.vel_ned[:2]))
        return math.dist(h.v.airframe.est_ned, (60, 0, -10)) < 0.2

    h.run_until(arrived, 60)
    assert fastest == pytest.approx(3.0, abs=0.05)


def test_brake_and_loiter_stop_and_hold() -> None:
    h = Harness()
    h.guided_airborne()
    local_target(h, mav.MavFrame.LOCAL_NED, mav.MASK_VELOCITY_ONLY, vx=5.0)
    h.run(2.0)
    assert set_mode(h, CopterMode.BRAKE) == 0
    h.run(5.0)
    held = h.v.airframe.est_ned
    assert math.hypot(*h.v.airframe.vel_ned) < 0.05
    assert set_mode(h, LOITER) == 0
    h.run(5.0)
    assert math.dist(h.v.airframe.est_ned, held) < 0.05


def test_land_mode_descends_and_disarms() -> None:
    h = Harness()
    h.guided_airborne(12.0)
    assert h.result(MavCmd.NAV_LAND) == 0
    took = h.run_until(lambda: not h.v.armed, 60)
    # 2 m at WPNAV_SPEED_DN, 10 m at LAND_SPEED, plus the land detector
    assert took > 2 / 1.5 + 10 / 0.5
    assert h.v.ctl.mode == LAND


def test_broadcasts_are_forwarded_between_active_links() -> None:
    h = Harness()
    other = mav.Codec(255, 191)
    h.v.connect(1, h.t)
    h.send("HEARTBEAT", type=mav.MAV_TYPE_GCS, autopilot=mav.MAV_AUTOPILOT_INVALID)
    sends = h.v.handle_bytes(1, other.pack("HEARTBEAT", type=mav.MAV_TYPE_GCS), h.t)
    forwarded = [m for s in sends if s.link == 0 for m in h.gcs.parse(s.data)]
    assert [(m.get_type(), m.get_srcComponent()) for m in forwarded] == [("HEARTBEAT", 191)]


def test_server_periodic_seam_and_ports() -> None:
    from vehicles.sim.config import VehicleConfig
    from vehicles.sim.server import SimClock, SimServer
    from vehicles.sim.vehicle import SimVehicle

    clock = SimClock(100.0)
    vehicles = [SimVehicle(VehicleConfig(sysid=i + 1), clock.now()) for i in range(2)]
    server = SimServer(vehicles, clock)
    ports = server.bind(0)
    seen: list[float] = []
    poses: list[float] = []

    def frame(now: float) -> None:
        seen.append(now)
        poses.append(vehicles[0].pose_at(now - vehicles[0].boot_time).time_s)
        if len(seen) == 3:
            server.stop()

    start = clock.now()
    server.every(1.0, frame)
    try:
        server.serve()
    finally:
        server.close()
    assert len(ports) == 2
    assert all(len(p) == 3 for p in ports)
    # the k-th call comes at its simulated second or after it, never sooner (a loaded
    # machine only makes it later); the pose it reads is never from the future
    assert all(t >= start + k + 1.0 - 1e-6 for k, t in enumerate(seen)), (start, seen)
    assert poses == sorted(poses)
    assert all(p <= t - vehicles[0].boot_time + 1e-6 for p, t in zip(poses, seen, strict=True))
