"""Arming checks: why ArduCopter would refuse to arm right now (or None)."""

from __future__ import annotations

from vehicles.mavlink import CopterMode
from vehicles.sim.modes import GPS_MODES

ARMABLE_MODES = frozenset({CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER})


SKIP_BATTERY = 1 << 8  # ARMING_SKIPCHK bit 8: Battery Level
SKIP_ALL = -1  # ARMING_SKIPCHK -1: every check that may be skipped


def arming_failure(
    mode: CopterMode,
    ahrs_ready: bool,
    position_ok: bool,
    battery_failsafe: bool,
    force: bool = False,
    skip: int = 0,
) -> str | None:
    """The STATUSTEXT ArduCopter sends when arming fails, or None when it may arm.

    ``force`` (param2 = 2989) and ``skip`` (ARMING_SKIPCHK) skip optional checks, not
    the mandatory ones: a GPS mode still needs a position estimate, and no mode arms
    that forbids it.
    """
    if mode not in ARMABLE_MODES:
        return f"Arm: {mode.name} mode not armable"
    if mode in GPS_MODES and not position_ok:
        return "PreArm: Need Position Estimate"
    if force or skip == SKIP_ALL:
        return None
    if not ahrs_ready:
        return "PreArm: AHRS: waiting for home"
    if battery_failsafe and not skip & SKIP_BATTERY:
        return "PreArm: Battery 1 low voltage failsafe"
    return None
