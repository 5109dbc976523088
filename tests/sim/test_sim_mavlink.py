"""The codec: enums pinned against pymavlink, round trips, a parser that never raises."""

from __future__ import annotations

import enum

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect

from vehicles import mavlink as mav

PINNED: list[tuple[type[enum.Enum], str]] = [
    (mav.MavCmd, "MAV_CMD_"),
    (mav.MavResult, "MAV_RESULT_"),
    (mav.MavFrame, "MAV_FRAME_"),
    (mav.CopterMode, "COPTER_MODE_"),
    (mav.ModeFlag, "MAV_MODE_FLAG_"),
    (mav.MavState, "MAV_STATE_"),
    (mav.LandedState, "MAV_LANDED_STATE_"),
    (mav.Severity, "MAV_SEVERITY_"),
    (mav.MissionResult, "MAV_MISSION_"),
    (mav.MissionType, "MAV_MISSION_TYPE_"),
    (mav.MissionState, "MISSION_STATE_"),
    (mav.DataStream, "MAV_DATA_STREAM_"),
    (mav.SpeedType, "SPEED_TYPE_"),
    (mav.MavParamType, "MAV_PARAM_TYPE_"),
    (mav.EkfFlag, "EKF_"),
    (mav.GimbalFlag, "GIMBAL_MANAGER_FLAGS_"),
    (mav.TypeMask, "POSITION_TARGET_TYPEMASK_"),
    (mav.MsgId, "MAVLINK_MSG_ID_"),
]
RENAMED = {
    "GpsFix": {"FIX_2D": "GPS_FIX_TYPE_2D_FIX", "FIX_3D": "GPS_FIX_TYPE_3D_FIX"},
    "SysSensor": {"AHRS": "MAV_SYS_STATUS_AHRS", "PREARM_CHECK": "MAV_SYS_STATUS_PREARM_CHECK"},
}


@pytest.mark.parametrize(("enum_type", "prefix"), PINNED, ids=[e.__name__ for e, _ in PINNED])
def test_enum_matches_pymavlink(enum_type: type[enum.Enum], prefix: str) -> None:
    for member in enum_type:
        assert getattr(dialect, prefix + member.name) == member.value, member


def test_renamed_enums_match_pymavlink() -> None:
    for member in mav.GpsFix:
        name = RENAMED["GpsFix"].get(member.name, "GPS_FIX_TYPE_" + member.name)
        assert getattr(dialect, name) == member.value
    for member in mav.SysSensor:
        name = RENAMED["SysSensor"].get(member.name, "MAV_SYS_STATUS_SENSOR_" + member.name)
        name = name.replace("SENSOR_GYRO", "SENSOR_3D_GYRO").replace(
            "SENSOR_ACCEL", "SENSOR_3D_ACCEL"
        )
        name = name.replace("SENSOR_MAG", "SENSOR_3D_MAG")
        assert getattr(dialect, name) == member.value, member


def test_constants_match_pymavlink() -> None:
    assert mav.MAV_TYPE_QUADROTOR == dialect.MAV_TYPE_QUADROTOR
    assert mav.MAV_TYPE_GCS == dialect.MAV_TYPE_GCS
    assert mav.MAV_TYPE_ONBOARD_CONTROLLER == dialect.MAV_TYPE_ONBOARD_CONTROLLER
    assert mav.MAV_AUTOPILOT_ARDUPILOTMEGA == dialect.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mav.MAV_COMP_ID_AUTOPILOT1 == dialect.MAV_COMP_ID_AUTOPILOT1
    assert mav.MAV_COMP_ID_ONBOARD_COMPUTER == dialect.MAV_COMP_ID_ONBOARD_COMPUTER
    ignore = dialect.POSITION_TARGET_TYPEMASK_VX_IGNORE | dialect.POSITION_TARGET_TYPEMASK_VY_IGNORE
    assert mav.MASK_POSITION_ONLY & ignore == ignore


ROUND_TRIPS = {
    "HEARTBEAT": {
        "type": 2,
        "autopilot": 3,
        "base_mode": 217,
        "custom_mode": 4,
        "system_status": 4,
    },
    "COMMAND_LONG": {"target_system": 1, "target_component": 1, "command": 400, "param1": 1.0},
    "COMMAND_INT": {"target_system": 1, "frame": 6, "command": 192, "x": -353632610, "z": 20.0},
    "COMMAND_ACK": {"command": 22, "result": 4, "target_system": 255},
    "STATUSTEXT": {"severity": 2, "text": b"PreArm: Need Position Estimate"},
    "SET_POSITION_TARGET_LOCAL_NED": {"coordinate_frame": 9, "type_mask": 3527, "vx": 1.5},
    "SET_POSITION_TARGET_GLOBAL_INT": {"lat_int": 1, "lon_int": -2, "alt": 10.0, "type_mask": 3576},
    "GLOBAL_POSITION_INT": {"time_boot_ms": 1234, "lat": -353632610, "relative_alt": 10000},
    "MISSION_ITEM_INT": {"seq": 3, "command": 16, "frame": 6, "x": 1, "y": 2, "z": 30.0},
    "BATTERY_STATUS": {"voltages": [12600] + [65535] * 9, "battery_remaining": 87},
    "HOME_POSITION": {"latitude": 5, "q": [1.0, 0.0, 0.0, 0.0]},
    "EXTENDED_SYS_STATE": {"landed_state": 2},
}


@pytest.mark.parametrize("name", sorted(ROUND_TRIPS))
def test_round_trip(name: str) -> None:
    tx, rx = mav.Codec(255, 190), mav.Codec(1, 1)
    [msg] = rx.parse(tx.pack(name, **ROUND_TRIPS[name]))
    assert msg.get_type() == name
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (255, 190)
    for field, value in ROUND_TRIPS[name].items():
        got = getattr(msg, field)
        if isinstance(value, bytes):
            assert mav.text_of(got) == value.decode()
        elif isinstance(value, float):
            assert got == pytest.approx(value)
        else:
            assert got == value, field


def test_sequence_numbers_count_per_codec() -> None:
    tx, rx = mav.Codec(1, 1), mav.Codec(255, 190)
    frames = [tx.pack("HEARTBEAT") for _ in range(300)]
    seqs = [rx.parse(f)[0].get_seq() for f in frames]
    assert seqs[:3] == [0, 1, 2]
    assert seqs[256] == 0


def test_message_rejects_unknown_names_and_fields() -> None:
    with pytest.raises(KeyError):
        mav.message("NO_SUCH_MESSAGE")
    with pytest.raises(TypeError):
        mav.message("HEARTBEAT", no_such_field=1)
    assert mav.message_id("command_long") == 76
    assert mav.message_name(76) == "COMMAND_LONG"
    assert mav.message_name(999_999) is None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_parser_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    codec = mav.Codec(1, 1)
    out = codec.parse(data)
    assert all(hasattr(m, "get_type") for m in out)


@settings(max_examples=200, deadline=None)
@given(
    st.binary(max_size=600),
    st.integers(min_value=1, max_value=64),
)
def test_valid_frame_survives_garbage_and_any_chunking(garbage: bytes, chunk: int) -> None:
    frame = mav.Codec(255, 190).pack("COMMAND_LONG", target_system=1, command=400, param1=1)
    # A false start byte in the garbage must cost at most the garbage, never the frame:
    # bytes after the garbage can complete a bogus frame only by matching its CRC.
    data = garbage + bytes(300) + frame
    codec = mav.Codec(1, 1)
    got = []
    for i in range(0, len(data), chunk):
        got += codec.parse(data[i : i + chunk])
    assert [m.get_type() for m in got][-1:] == ["COMMAND_LONG"]


def test_mavlink1_frames_are_decoded() -> None:
    from pymavlink.dialects.v10 import ardupilotmega as v1

    link = v1.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = v1.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(link)
    [msg] = mav.Codec(1, 1).parse(frame)
    assert msg.get_type() == "HEARTBEAT"
    assert msg.type == 6


def test_corrupted_frame_is_counted_and_dropped() -> None:
    frame = bytearray(mav.Codec(255, 190).pack("HEARTBEAT"))
    frame[-1] ^= 0xFF
    codec = mav.Codec(1, 1)
    assert codec.parse(bytes(frame)) == []
    assert codec.stats.bad_frames >= 1
