"""The simulator's parameter table against ArduCopter 4.7's own names.

Sources (ArduPilot/ardupilot; the Copter-4.7 branch's source is not among the stored
copies this was checked with, so the 4.7 names come from the merged pull requests that
made them, and the names 4.7 kept from the files that define them):

- renamed for 4.7 (SI units), each with its old name and the factor from the old
  default to the new one: PR #31970 "Copter: SI param conversion for RTL and LAND
  parameters" (ArduCopter/Parameters.cpp), PR #32028 "AC_Loiter: parameter conversion
  to SI units" (libraries/AC_WPNav/AC_Loiter.cpp), PR #32147 "AC_WPNav: convert params
  to SI units and rename WPNAV->WP" (libraries/AC_WPNav/AC_WPNav.cpp; WP_JERK,
  WP_RFND_USE and WP_TER_MARGIN in the same group), PR #32184 "Copter/TradHeli: PILOT
  parameters renamed and converted to meters" (ArduCopter/Parameters.cpp), the 4.7.0
  beta's rename table (ARMING_CHECK -> ARMING_SKIPCHK in libraries/AP_Arming/AP_Arming.cpp,
  ANGLE_MAX -> ATC_ANGLE_MAX and ATC_SLEW_YAW -> ATC_RATE_WPY_MAX in
  libraries/AC_AttitudeControl/AC_AttitudeControl.cpp, CIRCLE_RADIUS -> CIRCLE_RADIUS_M in
  libraries/AC_WPNav/AC_Circle.cpp), and PR #30627's MAV group of
  libraries/GCS_MAVLink/GCS.cpp (SYSID_THISMAV -> MAV_SYSID, SYSID_MYGCS -> MAV_GCS_SYSID);
- kept: ArduCopter/Parameters.cpp (FLTMODE*, FS_*, GUID_*, RTL_CONE_SLOPE, RTL_LOIT_TIME,
  RTL_ALT_TYPE, RTL_OPTIONS, WP_YAW_BEHAVIOR, WP_NAVALT_MIN, LAND_REPOSITION, DISARM_DELAY,
  ...), libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp (BATT_*), libraries/AC_Fence/
  AC_Fence.cpp (FENCE_*), libraries/AP_SerialManager/AP_SerialManager.cpp (SERIALn_*),
  libraries/AP_Motors/AP_MotorsMulticopter.cpp (MOT_*), libraries/AP_Arming/AP_Arming.cpp
  (ARMING_*), libraries/RC_Channel/RCMapper.cpp (RCMAP_*), libraries/AP_GPS/AP_GPS.cpp
  (GPS1_TYPE, renamed from GPS_TYPE in 4.6).
"""

from __future__ import annotations

import pytest

from vehicles.mavlink import MavParamType
from vehicles.sim.paramtable import PARAMS

F, I8, I16, I32 = MavParamType.REAL32, MavParamType.INT8, MavParamType.INT16, MavParamType.INT32

# 4.7 name: (the name before 4.7, its default there, new default = old * factor)
RENAMED_IN_4_7: dict[str, tuple[str, float, float]] = {
    "RTL_ALT_M": ("RTL_ALT", 1500, 0.01),  # cm -> m
    "RTL_SPEED_MS": ("RTL_SPEED", 0, 0.01),
    "RTL_ALT_FINAL_M": ("RTL_ALT_FINAL", 0, 0.01),
    "RTL_CLIMB_MIN_M": ("RTL_CLIMB_MIN", 0, 0.01),
    "LAND_SPD_MS": ("LAND_SPEED", 50, 0.01),
    "LAND_SPD_HIGH_MS": ("LAND_SPEED_HIGH", 0, 0.01),
    "LAND_ALT_LOW_M": ("LAND_ALT_LOW", 1000, 0.01),
    "LOIT_SPEED_MS": ("LOIT_SPEED", 1250, 0.01),
    "WP_SPD": ("WPNAV_SPEED", 1000, 0.01),
    "WP_SPD_UP": ("WPNAV_SPEED_UP", 250, 0.01),
    "WP_SPD_DN": ("WPNAV_SPEED_DN", 150, 0.01),
    "WP_ACC": ("WPNAV_ACCEL", 250, 0.01),
    "WP_ACC_CNR": ("WPNAV_ACCEL_C", 0, 0.01),
    "WP_ACC_Z": ("WPNAV_ACCEL_Z", 100, 0.01),
    "WP_RADIUS_M": ("WPNAV_RADIUS", 200, 0.01),
    "WP_JERK": ("WPNAV_JERK", 1, 1),
    "WP_RFND_USE": ("WPNAV_RFND_USE", 1, 1),
    "WP_TER_MARGIN": ("WPNAV_TER_MARGIN", 10, 1),
    "PILOT_ACC_Z": ("PILOT_ACCEL_Z", 250, 0.01),
    "PILOT_SPD_UP": ("PILOT_SPEED_UP", 250, 0.01),
    "PILOT_SPD_DN": ("PILOT_SPEED_DN", 0, 0.01),
    "PILOT_TKO_ALT_M": ("PILOT_TKOFF_ALT", 0, 0.01),
    "CIRCLE_RADIUS_M": ("CIRCLE_RADIUS", 1000, 0.01),
    "ATC_ANGLE_MAX": ("ANGLE_MAX", 3000, 0.01),  # centidegrees -> degrees
    "ATC_RATE_WPY_MAX": ("ATC_SLEW_YAW", 6000, 0.01),  # cdeg/s -> deg/s
    "ARMING_SKIPCHK": ("ARMING_CHECK", 1, 0),  # 1 = all checks on; 0 = none skipped
    "MAV_SYSID": ("SYSID_THISMAV", 1, 1),
    "MAV_GCS_SYSID": ("SYSID_MYGCS", 255, 1),
}
KEPT = [
    "AHRS_EKF_TYPE",
    "ARMING_ACCTHRESH",
    "ARMING_MIS_ITEMS",
    "ARMING_NEED_LOC",
    "ARMING_OPTIONS",
    "ARMING_RUDDER",
    "AUTO_OPTIONS",
    "BATT_AMP_OFFSET",
    "BATT_AMP_PERVLT",
    "BATT_ARM_MAH",
    "BATT_ARM_VOLT",
    "BATT_CAPACITY",
    "BATT_CRT_MAH",
    "BATT_CRT_VOLT",
    "BATT_CURR_PIN",
    "BATT_FS_CRT_ACT",
    "BATT_FS_LOW_ACT",
    "BATT_FS_VOLTSRC",
    "BATT_LOW_MAH",
    "BATT_LOW_TIMER",
    "BATT_LOW_VOLT",
    "BATT_MONITOR",
    "BATT_OPTIONS",
    "BATT_SERIAL_NUM",
    "BATT_VOLT_MULT",
    "BATT_VOLT_PIN",
    "COMPASS_ENABLE",
    "COMPASS_USE",
    "DISARM_DELAY",
    "EK3_ENABLE",
    "FENCE_ACTION",
    "FENCE_ALT_MAX",
    "FENCE_ALT_MIN",
    "FENCE_AUTOENABLE",
    "FENCE_ENABLE",
    "FENCE_MARGIN",
    "FENCE_OPTIONS",
    "FENCE_RADIUS",
    "FENCE_TOTAL",
    "FENCE_TYPE",
    "FLTMODE1",
    "FLTMODE2",
    "FLTMODE3",
    "FLTMODE4",
    "FLTMODE5",
    "FLTMODE6",
    "FLTMODE_CH",
    "FORMAT_VERSION",
    "FRAME_CLASS",
    "FRAME_TYPE",
    "FS_CRASH_CHECK",
    "FS_EKF_ACTION",
    "FS_EKF_THRESH",
    "FS_GCS_ENABLE",
    "FS_GCS_TIMEOUT",
    "FS_OPTIONS",
    "FS_THR_ENABLE",
    "FS_THR_VALUE",
    "FS_VIBE_ENABLE",
    "GPS1_TYPE",
    "GUID_OPTIONS",
    "GUID_TIMEOUT",
    "INITIAL_MODE",
    "LAND_REPOSITION",
    "LOG_BITMASK",
    "MOT_HOVER_LEARN",
    "MOT_PWM_MAX",
    "MOT_PWM_MIN",
    "MOT_PWM_TYPE",
    "MOT_SPIN_ARM",
    "MOT_SPIN_MAX",
    "MOT_SPIN_MIN",
    "MOT_THST_HOVER",
    "PILOT_THR_BHV",
    "RCMAP_PITCH",
    "RCMAP_ROLL",
    "RCMAP_THROTTLE",
    "RCMAP_YAW",
    "RTL_ALT_TYPE",
    "RTL_CONE_SLOPE",
    "RTL_LOIT_TIME",
    "RTL_OPTIONS",
    "SCHED_LOOP_RATE",
    "SERIAL0_BAUD",
    "SERIAL0_PROTOCOL",
    "SERIAL1_BAUD",
    "SERIAL1_PROTOCOL",
    "SERIAL2_BAUD",
    "SERIAL2_PROTOCOL",
    "SERIAL3_BAUD",
    "SERIAL3_PROTOCOL",
    "SERIAL4_BAUD",
    "SERIAL4_PROTOCOL",
    "SERIAL5_BAUD",
    "SERIAL5_PROTOCOL",
    "SERIAL6_BAUD",
    "SERIAL6_PROTOCOL",
    "SERIAL7_BAUD",
    "SERIAL7_PROTOCOL",
    "SIMPLE",
    "SPRAY_ENABLE",
    "SUPER_SIMPLE",
    "TERRAIN_ENABLE",
    "WP_NAVALT_MIN",
    "WP_YAW_BEHAVIOR",
]
# names a 4.7 copter no longer has: a table holding one would hang a ground station's
# SI-unit screens on a value it does not recognise
GONE_IN_4_7 = {old for old, _, _ in RENAMED_IN_4_7.values()}
TABLE = {name: (kind, default) for name, kind, default in PARAMS}


def test_the_table_holds_exactly_the_cited_names() -> None:
    assert set(TABLE) == set(RENAMED_IN_4_7) | set(KEPT)
    assert not set(TABLE) & GONE_IN_4_7
    assert len(PARAMS) == len(TABLE)  # no name twice


@pytest.mark.parametrize("name", sorted(RENAMED_IN_4_7))
def test_a_renamed_parameters_default_is_the_old_one_converted(name: str) -> None:
    _old, default, factor = RENAMED_IN_4_7[name]
    assert TABLE[name][1] == pytest.approx(default * factor)


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("RTL_ALT_M", F), ("WP_SPD", F), ("LAND_SPD_MS", F), ("ATC_ANGLE_MAX", F),
        ("ARMING_SKIPCHK", I32), ("MAV_SYSID", I16), ("MAV_GCS_SYSID", I16),
        ("RTL_LOIT_TIME", I32), ("FS_THR_VALUE", I16), ("FENCE_TYPE", I8),
        ("FENCE_OPTIONS", I16), ("BATT_CAPACITY", I32), ("SERIAL0_BAUD", I32),
        ("FORMAT_VERSION", I16), ("LOG_BITMASK", I32), ("FS_OPTIONS", I32),
    ],
)  # fmt: skip
def test_types_are_those_of_the_ap_params_that_hold_them(name: str, kind: MavParamType) -> None:
    assert TABLE[name][0] == kind
