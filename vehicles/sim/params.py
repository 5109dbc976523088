"""The simulated copter's parameters: the store, ArduPilot's parameter protocol, and which
parameter drives which setting of the simulation.

Theory of operation. :class:`ParamStore` holds one value per row of
``vehicles.sim.paramtable`` (ArduCopter 4.7's names, types and defaults); the rows the
simulator models take their defaults from its :class:`~vehicles.sim.config.VehicleConfig`
(so ``uav sim --battery-mah`` shows as ``BATT_CAPACITY``, and the seed-determined run is
unchanged), and :meth:`ParamStore.config` turns the values back into a config. The params
are the source of truth once the copter runs: a PARAM_SET changes the value, and the
vehicle swaps in the config built from the values (``SimVehicle.set_config``).

:class:`ParamServer` is the protocol, as ``GCS_Param.cpp`` does it: PARAM_REQUEST_LIST
starts a paced stream of every PARAM_VALUE on the link it came from (``PARAM_BATCH``
every ``PARAM_PERIOD_S``, so telemetry keeps flowing; a new request restarts it);
PARAM_REQUEST_READ answers by index or, with ``param_index`` -1, by name (then with
index -1 on the wire, 65535, as ArduPilot does); PARAM_SET stores the value as
``AP_Param::set_float`` does (integers rounded by +-0.01 and truncated, clamped to their
type; NaN and infinities ignored) and sends PARAM_VALUE (index 65535) to every active
link. Unknown names get no answer at all, for all three.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vehicles.mavlink import MavParamType, Message, message, text_of
from vehicles.sim.config import FailsafeAction, VehicleConfig
from vehicles.sim.paramtable import PARAMS

PARAM_BATCH = 10  # PARAM_VALUEs per link per period while a list is streaming
PARAM_PERIOD_S = 0.02
NO_INDEX = 65535  # param_index -1 on the wire: a reply not part of the list
_INT_RANGE = {
    MavParamType.INT8: (-128, 127),
    MavParamType.INT16: (-32768, 32767),
    MavParamType.INT32: (-(2**31), 2**31 - 1),
}
# BATT_FS_*_ACT: 0 None, 1 Land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or Land,
# 5 Terminate, 6 DO_LAND_START or RTL, 7 Brake or Land. SmartRTL, mission landings and
# brake are not simulated: each takes its fallback; Terminate is not simulated (none).
_ACTIONS: dict[int, FailsafeAction] = {0: "none", 1: "land", 2: "rtl", 3: "rtl", 4: "land",
                                       6: "rtl", 7: "land"}  # fmt: skip
_ACTION_NUMBERS = {"none": 0, "land": 1, "rtl": 2}
MIN_SPEED_M_S = 0.01  # floors that keep the physics defined whatever a GCS sets
MIN_ACCEL_M_S2 = 0.1
_FLOAT32_MAX = 3.4028234663852886e38


@dataclass(frozen=True)
class Model:
    """A parameter the simulator models: its config field and the unit conversions."""

    field: str
    to_param: Callable[[VehicleConfig], float]
    to_field: Callable[[float, dict[str, float]], object]


def _same(name: str, floor: float | None = None) -> Model:
    def to_field(v: float, _p: dict[str, float]) -> object:
        return v if floor is None else max(v, floor)

    return Model(name, lambda c: float(getattr(c, name)), to_field)


def _pct_of_capacity(name: str) -> Model:
    """BATT_LOW_MAH / BATT_CRT_MAH: remaining mAh; the config keeps a percentage."""
    return Model(
        name,
        lambda c: c.battery_mah * getattr(c, name) / 100.0,
        lambda v, p: 100.0 * max(v, 0.0) / max(p["BATT_CAPACITY"], 1.0),
    )


def _action(name: str) -> Model:
    return Model(
        name,
        lambda c: float(_ACTION_NUMBERS[getattr(c, name)]),
        lambda v, _p: _ACTIONS.get(int(v), "none"),
    )


MODELLED: dict[str, Model] = {
    "ARMING_SKIPCHK": Model("arming_skip", lambda c: float(c.arming_skip), lambda v, _p: int(v)),
    "ATC_RATE_WPY_MAX": _same("yaw_slew_deg_s", 1.0),
    "BATT_CAPACITY": _same("battery_mah", 1.0),
    "BATT_CRT_MAH": _pct_of_capacity("battery_critical_pct"),
    "BATT_CRT_VOLT": _same("battery_critical_volt"),
    "BATT_FS_CRT_ACT": _action("battery_critical_action"),
    "BATT_FS_LOW_ACT": _action("battery_low_action"),
    "BATT_LOW_MAH": _pct_of_capacity("battery_low_pct"),
    "BATT_LOW_TIMER": _same("battery_low_timer_s"),
    "BATT_LOW_VOLT": _same("battery_low_volt"),
    "DISARM_DELAY": _same("disarm_delay_s"),
    "GUID_TIMEOUT": _same("guided_timeout_s", 0.0),
    "LAND_ALT_LOW_M": _same("land_alt_low_m", 0.0),
    "LAND_SPD_MS": _same("land_speed_m_s", MIN_SPEED_M_S),
    "MAV_SYSID": Model("sysid", lambda c: float(c.sysid), lambda v, _p: None),
    "PILOT_ACC_Z": _same("accel_z_m_s2", MIN_ACCEL_M_S2),
    "RTL_ALT_M": _same("rtl_alt_m", 0.0),
    "RTL_CLIMB_MIN_M": _same("rtl_climb_min_m", 0.0),
    "RTL_LOIT_TIME": Model(
        "rtl_loiter_s", lambda c: c.rtl_loiter_s * 1000.0, lambda v, _p: max(v, 0.0) / 1000.0
    ),
    "RTL_SPEED_MS": _same("rtl_speed_m_s", 0.0),
    "SPRAY_ENABLE": Model(
        "sprayer_enabled", lambda c: float(c.sprayer_enabled), lambda v, _p: v != 0
    ),
    "WP_ACC": _same("accel_xy_m_s2", MIN_ACCEL_M_S2),
    "WP_RADIUS_M": _same("wp_radius_m", 0.05),
    "WP_SPD": _same("speed_xy_m_s", MIN_SPEED_M_S),
    "WP_SPD_DN": _same("speed_down_m_s", MIN_SPEED_M_S),
    "WP_SPD_UP": _same("speed_up_m_s", MIN_SPEED_M_S),
}
"""Parameter -> the config field it sets. MAV_SYSID is read-only in effect: like
ArduPilot, the simulator takes a new system id only at the next boot."""


def stored_value(value: float, kind: MavParamType) -> float | None:
    """What ``AP_Param::set_float`` stores for ``value``; None when it ignores it."""
    if not math.isfinite(value):
        return None
    value = float(_float32(value))
    if kind not in _INT_RANGE:
        return value
    low, high = _INT_RANGE[kind]
    nudged = value + (0.01 if value >= 0 else -0.01)
    return float(math.trunc(min(max(nudged, low), high)))


def _float32(value: float) -> float:
    """``value`` as the float32 the wire and an AP_Float hold (huge ones saturate)."""
    value = min(max(value, -_FLOAT32_MAX), _FLOAT32_MAX)
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


class ParamStore:
    """Every parameter's value, in the table's order (the PARAM_VALUE index)."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.names = [row[0] for row in PARAMS]
        self.types = {row[0]: row[1] for row in PARAMS}
        self.values = {row[0]: float(row[2]) for row in PARAMS}
        self._index = {name: i for i, name in enumerate(self.names)}
        for name, model in MODELLED.items():
            self.values[name] = stored_value(model.to_param(cfg), self.types[name]) or 0.0

    @property
    def count(self) -> int:
        return len(self.names)

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def set(self, name: str, value: float) -> float | None:
        """Store ``value`` under ``name``; what was stored, or None (unknown, NaN)."""
        kind = self.types.get(name)
        stored = None if kind is None else stored_value(value, kind)
        if stored is not None:
            self.values[name] = stored
        return stored

    def config(self, cfg: VehicleConfig) -> VehicleConfig:
        """``cfg`` with every modelled field set from the parameters."""
        changes: dict[str, Any] = {}
        for name, model in MODELLED.items():
            value = model.to_field(self.values[name], self.values)
            if value is not None:
                changes[model.field] = value
        return dataclasses.replace(cfg, **changes)

    def value_message(self, name: str, index: int) -> Message:
        return message(
            "PARAM_VALUE",
            param_id=name.encode(),
            param_value=self.values[name],
            param_type=int(self.types[name]),
            param_count=self.count,
            param_index=index,
        )


Reply = tuple[int | None, Message]  # (link, message); None: every active link


class ParamServer:
    """ArduPilot's parameter protocol over one vehicle's links (see the module doc)."""

    def __init__(self, store: ParamStore) -> None:
        self.store = store
        self._cursor: dict[int, int] = {}  # link -> next index of its list stream
        self._due: dict[int, float] = {}

    def handle(self, link: int, msg: Message, now: float) -> tuple[list[Reply], bool]:
        """Answers to one PARAM_* message, and whether a value changed."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            self._cursor[link] = 0
            self._due[link] = now + PARAM_PERIOD_S  # "avoid initial flooding"
            return [], False
        name = text_of(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            return self._read(link, name, int(msg.param_index)), False
        if kind == "PARAM_SET" and self.store.set(name, float(msg.param_value)) is not None:
            return [(None, self.store.value_message(name, NO_INDEX))], True
        return [], False

    def _read(self, link: int, name: str, index: int) -> list[Reply]:
        if index != -1:
            if not 0 <= index < self.store.count:
                return []
            return [(link, self.store.value_message(self.store.names[index], index))]
        if self.store.index_of(name) is None:
            return []
        return [(link, self.store.value_message(name, NO_INDEX))]

    def due(self, now: float) -> list[Reply]:
        """The next batch of every list stream that is due."""
        out: list[Reply] = []
        for link, at in list(self._due.items()):
            if at > now:
                continue
            start = self._cursor[link]
            stop = min(start + PARAM_BATCH, self.store.count)
            names = self.store.names
            out += [(link, self.store.value_message(names[i], i)) for i in range(start, stop)]
            if stop >= self.store.count:
                del self._due[link], self._cursor[link]
            else:
                self._cursor[link] = stop
                self._due[link] = now + PARAM_PERIOD_S
        return out

    def drop(self, link: int) -> None:
        """The link's client left: its list stream ends."""
        self._due.pop(link, None)
        self._cursor.pop(link, None)

    def next_deadline(self) -> float:
        return min(self._due.values(), default=math.inf)


PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
