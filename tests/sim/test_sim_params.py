"""The simulator's parameters under a fake clock: the protocol, the table, and each
modelled parameter changing the flight."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect
from sim.sim_harness import Harness

from vehicles import mavlink as mav
from vehicles.mavlink import CopterMode, MavCmd, MavParamType
from vehicles.sim.config import VehicleConfig
from vehicles.sim.params import MODELLED, NO_INDEX, PARAM_BATCH, ParamStore, stored_value
from vehicles.sim.paramtable import PARAMS

NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


def values(msgs: list[mav.Message]) -> list[mav.Message]:
    return [m for m in msgs if m.get_type() == "PARAM_VALUE"]


def set_param(h: Harness, name: str, value: float) -> list[mav.Message]:
    return values(h.send("PARAM_SET", target_system=1, target_component=1,
                         param_id=name.encode(), param_value=value, param_type=9))  # fmt: skip


def read(h: Harness, name: str = "", index: int = -1) -> list[mav.Message]:
    return values(h.send("PARAM_REQUEST_READ", target_system=h.v.sysid, target_component=1,
                         param_id=name.encode(), param_index=index))  # fmt: skip


def test_param_types_match_pymavlink() -> None:
    for member in MavParamType:
        assert getattr(dialect, "MAV_PARAM_TYPE_" + member.name) == member.value


def test_table_is_arducopter_shaped() -> None:
    names = [row[0] for row in PARAMS]
    assert names == sorted(set(names))
    assert all(NAME.match(n) for n in names)
    assert {row[1] for row in PARAMS} <= {MavParamType.INT8, MavParamType.INT16,
                                          MavParamType.INT32, MavParamType.REAL32}  # fmt: skip
    for must in ("MAV_SYSID", "FRAME_CLASS", "FRAME_TYPE", "ARMING_SKIPCHK", "RTL_ALT_M",
                 "WP_SPD", "LAND_SPD_MS", "GUID_TIMEOUT", "FENCE_ENABLE", "FENCE_RADIUS",
                 "BATT_CAPACITY", "BATT_FS_LOW_ACT", "FS_THR_ENABLE", "FS_GCS_ENABLE",
                 "SERIAL0_PROTOCOL", *(f"FLTMODE{i}" for i in range(1, 7))):  # fmt: skip
        assert must in names
    assert set(MODELLED) <= set(names)


def test_request_list_streams_every_index_once_paced_beside_telemetry() -> None:
    h = Harness()
    assert h.result(MavCmd.SET_MESSAGE_INTERVAL, mav.MsgId.GLOBAL_POSITION_INT, 20_000) == 0
    assert not values(h.send("PARAM_REQUEST_LIST", target_system=1, target_component=1))
    got: list[mav.Message] = []
    batches = 0
    while len(values(got)) < len(PARAMS):
        step = h.run(0.02, 0.02)
        assert len(values(step)) <= PARAM_BATCH
        batches += bool(values(step))
        got += step
        assert batches < 100
    params = values(got)
    assert sorted(m.param_index for m in params) == list(range(len(PARAMS)))
    assert {m.param_count for m in params} == {len(PARAMS)}
    positions = [m for m in got if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(positions) >= batches - 1  # telemetry kept flowing between batches


def test_defaults_types_and_values_from_the_config() -> None:
    h = Harness(sysid=7, battery_mah=5000.0)
    by_name = {mav.text_of(m.param_id): m for m in read(h, "MAV_SYSID") + read(h, "RTL_ALT_M")}
    assert by_name["MAV_SYSID"].param_value == 7.0
    assert by_name["MAV_SYSID"].param_type == MavParamType.INT16
    assert by_name["RTL_ALT_M"].param_value == 15.0
    assert by_name["RTL_ALT_M"].param_type == MavParamType.REAL32
    capacity = read(h, "BATT_CAPACITY")[0]
    assert (capacity.param_value, capacity.param_type) == (5000.0, MavParamType.INT32)
    assert read(h, "BATT_LOW_MAH")[0].param_value == 1000.0  # 20 % of it
    assert read(h, "FRAME_CLASS")[0].param_value == 1.0  # quad, as SITL


def test_config_round_trips_and_is_deterministic() -> None:
    cfg = VehicleConfig(sysid=3, seed=5, rtl_alt_m=22.0, battery_low_action="land")
    a, b = ParamStore(cfg), ParamStore(cfg)
    assert a.values == b.values
    assert a.config(cfg) == cfg
    assert a.values["BATT_FS_LOW_ACT"] == 1.0


def test_read_by_name_and_index_unknown_gets_nothing() -> None:
    h = Harness()
    by_name = read(h, "WP_SPD")
    assert [(mav.text_of(m.param_id), m.param_value, m.param_index) for m in by_name] == [
        ("WP_SPD", 10.0, NO_INDEX)
    ]
    index = [row[0] for row in PARAMS].index("GUID_TIMEOUT")
    by_index = read(h, "", index)
    assert [(mav.text_of(m.param_id), m.param_index) for m in by_index] == [("GUID_TIMEOUT", index)]
    assert read(h, "NO_SUCH_PARAM") == []
    assert read(h, "", len(PARAMS)) == []


def test_set_echoes_to_every_active_link_unknown_and_nan_get_nothing() -> None:
    h = Harness()
    h.v.connect(1, h.t)
    other = mav.Codec(255, 191)
    h.v.handle_bytes(1, other.pack("HEARTBEAT", type=6, autopilot=8), h.t)  # link 1 active
    sends = h.v.handle_bytes(0, h.gcs.pack("PARAM_SET", target_system=1, target_component=1,
                                           param_id=b"RTL_ALT_M", param_value=25.0,
                                           param_type=9), h.t)  # fmt: skip
    links = sorted(s.link for s in sends)
    assert links == [0, 1]
    echo = values(h.gcs.parse(next(s.data for s in sends if s.link == 0)))
    assert [(mav.text_of(m.param_id), m.param_value, m.param_index) for m in echo] == [
        ("RTL_ALT_M", 25.0, NO_INDEX)
    ]
    assert h.v.cfg.rtl_alt_m == 25.0
    assert set_param(h, "NO_SUCH_PARAM", 1.0) == []
    assert set_param(h, "RTL_ALT_M", math.nan) == []
    assert h.v.cfg.rtl_alt_m == 25.0


@pytest.mark.parametrize(
    ("name", "value", "stored"),
    [("DISARM_DELAY", 300.0, 127.0), ("FS_THR_VALUE", 975.4, 975.0),
     ("SERIAL5_PROTOCOL", -1.5, -1.0), ("FLTMODE1", 5.999, 6.0), ("WP_SPD", 7.25, 7.25)],
)  # fmt: skip
def test_set_stores_as_ap_param_set_float(name: str, value: float, stored: float) -> None:
    h = Harness()
    assert [m.param_value for m in set_param(h, name, value)] == [stored]


@given(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(list(MavParamType)[:9]))
def test_stored_value_is_in_range_or_ignored(value: float, kind: MavParamType) -> None:
    stored = stored_value(value, kind)
    if not math.isfinite(value):
        assert stored is None
        return
    assert stored is not None
    assert math.isfinite(stored)
    if kind == MavParamType.INT8:
        assert -128 <= stored <= 127
        assert stored.is_integer()


def test_rtl_alt_sets_the_rtl_climb() -> None:
    h = Harness()
    h.guided_airborne(5.0)
    assert [m.param_value for m in set_param(h, "RTL_ALT_M", 12.0)] == [12.0]
    assert h.result(MavCmd.DO_SET_MODE, 1, CopterMode.RTL) == 0
    top = 0.0

    def landed() -> bool:
        nonlocal top
        top = max(top, h.alt)
        return not h.v.armed

    h.run_until(landed, 120.0)
    assert 11.8 <= top <= 12.3


def test_rtl_speed_and_climb_min() -> None:
    h = Harness()
    h.guided_airborne(20.0)
    set_param(h, "RTL_CLIMB_MIN_M", 3.0)
    set_param(h, "RTL_SPEED_MS", 2.0)
    h.send("SET_POSITION_TARGET_LOCAL_NED", target_system=1, target_component=1,
           coordinate_frame=mav.MavFrame.LOCAL_NED, type_mask=mav.MASK_POSITION_ONLY,
           x=40.0, y=0.0, z=-20.0)  # fmt: skip
    h.run_until(lambda: h.v.airframe.est_ned[0] > 39.5, 60.0)
    assert h.result(MavCmd.DO_SET_MODE, 1, CopterMode.RTL) == 0
    h.run_until(lambda: h.alt > 22.9, 20.0)  # above RTL_ALT_M: still climbs 3 m
    fastest = 0.0
    for _ in range(100):
        h.run(0.1)
        fastest = max(fastest, math.hypot(*h.v.airframe.vel_ned[:2]))
    assert 1.8 <= fastest <= 2.1


def test_climb_rate_follows_wp_spd_up() -> None:
    h = Harness()
    h.ready()
    set_param(h, "WP_SPD_UP", 1.0)
    assert h.result(MavCmd.DO_SET_MODE, 1, CopterMode.GUIDED) == 0
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0
    assert h.result(MavCmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == 0
    h.run(3.0)
    assert 0.9 <= -h.v.airframe.vel_ned[2] <= 1.05


def test_land_speed_and_guided_timeout() -> None:
    h = Harness()
    h.guided_airborne(4.0)
    set_param(h, "LAND_SPD_MS", 1.0)
    assert h.result(MavCmd.NAV_LAND) == 0
    h.run(3.0)
    assert 0.95 <= h.v.airframe.vel_ned[2] <= 1.05  # below LAND_ALT_LOW_M: LAND_SPD_MS
    assert math.isclose(read(h, "GUID_TIMEOUT")[0].param_value, 3.0)
    set_param(h, "GUID_TIMEOUT", 1.5)
    assert h.v.cfg.guided_timeout_s == 1.5


def test_disarm_delay_zero_never_disarms() -> None:
    h = Harness()
    h.ready()
    set_param(h, "DISARM_DELAY", 0.0)
    assert h.result(MavCmd.DO_SET_MODE, 1, CopterMode.GUIDED) == 0
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0
    h.run(30.0)
    assert h.v.armed


def test_battery_failsafe_action_and_threshold_from_params() -> None:
    h = Harness(battery_mah=400.0)
    h.guided_airborne(5.0)
    set_param(h, "BATT_FS_LOW_ACT", 1.0)  # Land instead of the config's RTL
    h.run_until(lambda: h.v.ctl.mode != CopterMode.GUIDED, 300.0)
    assert h.v.ctl.mode == CopterMode.LAND


def test_battery_low_voltage_after_its_timer() -> None:
    h = Harness()
    h.guided_airborne(5.0)
    set_param(h, "BATT_LOW_MAH", 0.0)
    set_param(h, "BATT_LOW_VOLT", 13.0)  # above a full 3S pack: low at once, after 10 s
    h.run(9.0)
    assert h.v.battery.level == "ok"
    h.run(2.0)
    assert h.v.battery.level == "low"
    assert h.v.ctl.mode == CopterMode.RTL


def test_arming_skipchk_skips_the_battery_check() -> None:
    h = Harness(battery_mah=10.0)
    h.ready()
    assert h.result(MavCmd.DO_SET_MODE, 1, CopterMode.GUIDED) == 0
    h.v.battery.consumed_mah = 9.5
    h.v.failsafe = True
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == mav.MavResult.FAILED
    set_param(h, "ARMING_SKIPCHK", 256.0)  # bit 8: Battery Level
    assert h.result(MavCmd.COMPONENT_ARM_DISARM, 1) == 0


def test_wp_spd_change_applies_in_flight_unless_change_speed_set_one() -> None:
    h = Harness()
    h.guided_airborne(5.0)
    set_param(h, "WP_SPD", 4.0)
    assert h.v.ctl.speeds.xy_m_s == 4.0
    assert h.result(MavCmd.DO_CHANGE_SPEED, 1, 3.0) == 0
    set_param(h, "WP_SPD", 6.0)
    assert h.v.ctl.speeds.xy_m_s == 3.0
