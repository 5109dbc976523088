"""The vehicle agent's configuration: a TOML or JSON file, overridden by CLI flags."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta, Struct

OnStop = Literal["rtl", "land", "hold"]  # what a stopping agent has an airborne copter do


class ConfigFileError(Exception):
    """A configuration file that cannot be read; the message names the field."""


class Safety(Struct, forbid_unknown_fields=True, frozen=True):
    ceiling_m: Annotated[float, Meta(gt=0)] = 120.0  # above home
    radius_m: Annotated[float, Meta(gt=0)] = 1000.0  # from home
    speed_cap_m_s: Annotated[float, Meta(gt=0)] = 15.0
    min_alt_m: Annotated[float, Meta(ge=0)] = 0.0  # floor for position targets while flying


class ControllerLoss(Struct, forbid_unknown_fields=True, frozen=True):
    """When the source holding motion control disappears: hold, then RTL."""

    rtl_after_s: Annotated[float, Meta(ge=0)] = 10.0
    # ground stations: their loss is not followed by RTL, and their motion commands may
    # take over from the vehicle's own hold or RTL
    gcs_sources: list[str] = msgspec.field(default_factory=lambda: ["operator"])
    stream_timeout_s: Annotated[float, Meta(gt=0)] = 1.5  # set_velocity stream stopped


class Rates(Struct, forbid_unknown_fields=True, frozen=True):
    fast_hz: Annotated[float, Meta(gt=0, le=50)] = 10.0  # position, attitude, velocity
    slow_hz: Annotated[float, Meta(gt=0, le=50)] = 1.0  # battery, gps, status, home


class Tolerances(Struct, forbid_unknown_fields=True, frozen=True):
    position_m: Annotated[float, Meta(gt=0)] = 0.3
    altitude_m: Annotated[float, Meta(gt=0)] = 0.3
    yaw_deg: Annotated[float, Meta(gt=0)] = 3.0
    velocity_m_s: Annotated[float, Meta(gt=0)] = 0.3


class Access(Struct, forbid_unknown_fields=True, frozen=True):
    """Defence in depth for peer mode without a router: empty lists allow everything."""

    sources: list[str] = []
    commands: dict[str, list[str]] = {}  # source -> commands it may send ("*": all)


class VehicleConfig(Struct, forbid_unknown_fields=True, frozen=True):
    id: str = ""
    autopilot: str = "tcp:127.0.0.1:5760"
    system_id: Annotated[int, Meta(ge=0, le=255)] = 0  # 0: learn it from the first heartbeat
    safety: Safety = Safety()
    controller_loss: ControllerLoss = ControllerLoss()
    rates: Rates = Rates()
    tolerances: Tolerances = Tolerances()
    access: Access = Access()
    lease_s: Annotated[float, Meta(gt=0)] = 3.0
    arm_wait_s: Annotated[float, Meta(ge=0)] = 60.0  # ArduCopter's EKF takes ~40 s
    rtl_timeout_s: Annotated[float, Meta(gt=0)] = 600.0
    spray_rate_channel: Annotated[int, Meta(ge=0, le=32)] = 9  # 0: rate not supported
    spray_pwm: tuple[int, int] = (1000, 2000)
    plugins: list[str] = []
    log_path: str = ""  # flight log (JSON lines); "" = $XDG_STATE_HOME/uav-fabric/flight-<id>.log
    on_stop: OnStop = "rtl"  # the agent stopping while airborne: commanded first (stopping.py)
    stop_wait_s: Annotated[float, Meta(ge=0, le=60)] = 3.0  # for the autopilot to show its mode


def replace(config: VehicleConfig, **changes: object) -> VehicleConfig:
    return msgspec.structs.replace(config, **changes)


def load(path: str | None, **overrides: object) -> VehicleConfig:
    """Read ``path`` (``.toml`` or ``.json``) and apply non-None ``overrides``."""
    raw: dict[str, object] = {}
    if path:
        text = _read(path)
        try:
            raw = tomllib.loads(text) if path.endswith(".toml") else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise ConfigFileError(f"{path}: {exc}") from None
    raw.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return msgspec.convert(raw, VehicleConfig)
    except msgspec.ValidationError as exc:
        raise ConfigFileError(f"{path or 'flags'}: {exc}") from None


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise ConfigFileError(f"cannot read {path}: {exc}") from None
