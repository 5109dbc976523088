"""The simulated copter's parameters: ArduCopter defaults where ArduCopter has one."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

FailsafeAction = Literal["rtl", "land", "none"]


@dataclass(frozen=True)
class Home:
    """Where the copter boots: WGS-84 degrees and metres AMSL (SITL's default, CMAC)."""

    lat_deg: float = -35.363261
    lon_deg: float = 149.165230
    alt_m: float = 584.0


@dataclass(frozen=True)
class VehicleConfig:
    """Everything that makes one simulated copter; times are simulated seconds.

    Names in comments are the ArduCopter 4.7 parameters each field stands for; they
    are the parameters' defaults, and the parameters drive them once the copter runs
    (``vehicles.sim.params``).
    """

    sysid: int = 1
    home: Home = field(default_factory=Home)
    seed: int = 0
    # boot timing
    boot_settle_s: float = 2.0  # a mode set before this is reset to STABILIZE
    gps_fix_delay_s: float = 1.5  # GPS 3D fix after boot
    ekf_delay_s: float = 5.0  # EKF has a position (SITL 4.7 takes ~40 s)
    # navigation (WPNAV_*, in m/s and m/s/s)
    speed_xy_m_s: float = 10.0  # WP_SPD
    speed_up_m_s: float = 2.5  # WP_SPD_UP
    speed_down_m_s: float = 1.5  # WP_SPD_DN
    accel_xy_m_s2: float = 2.5  # WP_ACC
    accel_z_m_s2: float = 2.5  # PILOT_ACC_Z
    yaw_slew_deg_s: float = 60.0  # ATC_RATE_WPY_MAX
    yaw_rate_max_deg_s: float = 90.0
    wp_radius_m: float = 2.0  # WP_RADIUS_M
    response_s: float = 0.25  # time constant of the velocity response
    # landing and RTL
    rtl_alt_m: float = 15.0  # RTL_ALT_M
    rtl_climb_min_m: float = 0.0  # RTL_CLIMB_MIN_M
    rtl_speed_m_s: float = 0.0  # RTL_SPEED_MS (0: WP_SPD)
    rtl_loiter_s: float = 5.0  # RTL_LOIT_TIME
    land_speed_m_s: float = 0.5  # LAND_SPD_MS
    land_alt_low_m: float = 10.0  # LAND_ALT_LOW_M
    land_detect_s: float = 1.0  # LAND_DETECTOR_TRIGGER_SEC
    disarm_delay_s: float = 10.0  # DISARM_DELAY (0: never)
    guided_timeout_s: float = 3.0  # GUID_TIMEOUT
    # battery (BATT_*)
    battery_mah: float = 3300.0  # BATT_CAPACITY
    battery_cells: int = 3
    hover_current_a: float = 15.0
    idle_current_a: float = 0.4
    battery_low_pct: float = 20.0  # BATT_LOW_MAH as a share of the capacity (0: off)
    battery_critical_pct: float = 10.0  # BATT_CRT_MAH likewise
    battery_low_volt: float = 0.0  # BATT_LOW_VOLT (0: off)
    battery_critical_volt: float = 0.0  # BATT_CRT_VOLT (0: off)
    battery_low_timer_s: float = 10.0  # BATT_LOW_TIMER: below a voltage this long
    battery_low_action: FailsafeAction = "rtl"  # BATT_FS_LOW_ACT
    battery_critical_action: FailsafeAction = "land"  # BATT_FS_CRT_ACT
    arming_skip: int = 0  # ARMING_SKIPCHK
    # environment
    wind_n_m_s: float = 0.0
    wind_e_m_s: float = 0.0
    gust_m_s: float = 0.0  # standard deviation of the gusts the controller cannot reject
    gps_noise_m: float = 0.0  # standard deviation of the horizontal GPS error
    sprayer_enabled: bool = True  # SPRAY_ENABLE
    mavlink_key: bytes | None = None  # MAVLink 2 signing secret at boot (32 bytes)
    physics_dt_s: float = 0.05
    epoch_s: float = 1_700_000_000.0  # UNIX time at boot, for SYSTEM_TIME
    field_spec: dict[str, Any] | None = None
    """The camera renderer's field description (JSON object), kept for the renderer."""

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 254:
            raise ValueError(f"sysid must be 1..254, not {self.sysid}")
        if self.physics_dt_s <= 0 or self.ekf_delay_s < 0:
            raise ValueError("physics_dt_s must be > 0 and ekf_delay_s >= 0")
        if self.battery_mah <= 0:
            raise ValueError("battery_mah must be > 0")
