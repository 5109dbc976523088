"""The flight battery: charge drawn by the motors, voltage, and the failsafe levels."""

from __future__ import annotations

from typing import Literal

from vehicles.sim.config import VehicleConfig

Level = Literal["ok", "low", "critical"]
_CELL_FULL_V = 4.2
_CELL_EMPTY_V = 3.3
_SAG_OHM_PER_CELL = 0.004


class Battery:
    """Coulomb counting at a current that grows with thrust and manoeuvring."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.consumed_mah = 0.0
        self.energy_wh = 0.0
        self.current_a = 0.0
        self.level: Level = "ok"
        self._below_s = {"low": 0.0, "critical": 0.0}  # time under BATT_LOW/CRT_VOLT

    @property
    def remaining_pct(self) -> float:
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.cfg.battery_mah))

    @property
    def voltage_v(self) -> float:
        soc = self.remaining_pct / 100.0
        cells = self.cfg.battery_cells
        rest = cells * (_CELL_EMPTY_V + (_CELL_FULL_V - _CELL_EMPTY_V) * soc)
        return rest - self.current_a * _SAG_OHM_PER_CELL * cells

    def step(self, dt: float, armed: bool, flying: bool, throttle: float) -> Level | None:
        """Draw current for ``dt`` seconds; the new level when it just got worse."""
        if not armed:
            self.current_a = 0.0
        elif not flying:
            self.current_a = self.cfg.idle_current_a * 5.0
        else:
            self.current_a = self.cfg.hover_current_a * (0.6 + 0.8 * throttle)
        self.consumed_mah += self.current_a * dt / 3.6
        self.energy_wh += self.current_a * self.voltage_v * dt / 3600.0
        level: Level = "ok"
        if self._reached("critical", dt):
            level = "critical"
        elif self._reached("low", dt):
            level = "low"
        worse = _RANK[level] > _RANK[self.level]
        self.level = level if worse else self.level
        return level if worse else None

    def _reached(self, level: Literal["low", "critical"], dt: float) -> bool:
        """AP_BattMonitor: the remaining capacity at or under BATT_*_MAH, or the voltage
        under BATT_*_VOLT for BATT_LOW_TIMER seconds; a threshold of 0 is off."""
        c = self.cfg
        pct, volt = (
            (c.battery_low_pct, c.battery_low_volt)
            if level == "low"
            else (c.battery_critical_pct, c.battery_critical_volt)
        )
        below = volt > 0 and self.voltage_v < volt
        self._below_s[level] = self._below_s[level] + dt if below else 0.0
        by_volt = below and self._below_s[level] >= c.battery_low_timer_s
        return (pct > 0 and self.remaining_pct <= pct) or by_volt


_RANK = {"ok": 0, "low": 1, "critical": 2}
