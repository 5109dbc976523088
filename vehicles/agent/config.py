"""The vehicle agent's configuration: a TOML or JSON file, overridden by CLI flags."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta, Struct

from fabric import signing

OnStop = Literal["rtl", "land", "hold"]  # what a stopping agent has an airborne copter do
# the MAVLink stream on the fabric: auto = control when only signed commands are taken
MavlinkFabricMode = Literal["auto", "off", "read", "control"]


class ConfigFileError(Exception):
    """A configuration file that cannot be read; the message names the field."""


class Safety(Struct, forbid_unknown_fields=True, frozen=True):
    ceiling_m: Annotated[float, Meta(gt=0)] = 120.0  # above home
    radius_m: Annotated[float, Meta(gt=0)] = 1000.0  # from home
    speed_cap_m_s: Annotated[float, Meta(gt=0)] = 15.0
    min_alt_m: Annotated[float, Meta(ge=0)] = 0.0  # floor for position targets while flying
    # set the autopilot's own fence (FENCE_*) to these limits with PARAM_SET at link-up
    autopilot_fence: bool = False


class ControllerLoss(Struct, forbid_unknown_fields=True, frozen=True):
    """When the source holding motion control disappears: hold, then RTL."""

    rtl_after_s: Annotated[float, Meta(ge=0)] = 10.0
    # a source's liveliness gone this long counts as its loss (ArduPilot's FS_GCS_TIMEOUT,
    # 5 s): a router restart or a short partition drops every token for about a second
    grace_s: Annotated[float, Meta(ge=0, le=60)] = 5.0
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


class Limits(Struct, forbid_unknown_fields=True, frozen=True):
    """What the vehicle agent holds for sources: each authenticated source has its own
    queue and id table; every other source shares one allowance (a flood of invented
    source names meets these, and each refusal names the limit)."""

    queue_per_source: Annotated[int, Meta(ge=1, le=65_536)] = 64  # commands waiting
    remember_ids: Annotated[int, Meta(ge=1, le=1_000_000)] = 4096  # per authenticated source
    max_sources: Annotated[int, Meta(ge=1, le=65_536)] = 64  # unauthenticated, busy at once
    max_queued: Annotated[int, Meta(ge=1, le=1_000_000)] = 256  # theirs, waiting, in all
    remember_shared_ids: Annotated[int, Meta(ge=1, le=1_000_000)] = 16_384  # theirs, in all
    new_sources_per_s: Annotated[float, Meta(gt=0)] = 20.0  # names not seen lately, admitted
    new_sources_burst: Annotated[int, Meta(ge=1, le=1_000_000)] = 100
    # refusals answered per second (bursts of twice that) to sources not seen lately; the
    # rest are counted as `unanswered`: a flood of invented names gets no storm of acks
    unfamiliar_answers_per_s: Annotated[float, Meta(gt=0)] = 50.0


class Access(Struct, forbid_unknown_fields=True, frozen=True):
    """Defence in depth for peer mode without a router: empty lists allow everything."""

    sources: list[str] = []
    commands: dict[str, list[str]] = {}  # source -> commands it may send ("*": all)


class SourcePolicy(Struct, forbid_unknown_fields=True, frozen=True):
    """A trusted source: the secret it signs with, what it may send, its priority cap."""

    key: str = ""  # hex-encoded 32-byte secret, or:
    key_file: str = ""  # a file holding it (relative to the config file's folder)
    commands: list[str] = msgspec.field(default_factory=lambda: ["*"])  # "*": every one
    priority_max: Annotated[int, Meta(ge=0, le=255)] = 255
    gcs: bool = False  # a ground station: may take over from the vehicle's own hold/RTL


class Authority(Struct, forbid_unknown_fields=True, frozen=True):
    """Who may command this vehicle. The default is the open setup: unsigned commands
    from any source (the thesis' bare JSON clients), with no ground-station powers."""

    anonymous: bool = True  # unsigned commands accepted
    anonymous_commands: list[str] = msgspec.field(default_factory=lambda: ["*"])
    anonymous_priority_max: Annotated[int, Meta(ge=0, le=255)] = 255
    window_s: Annotated[float, Meta(gt=0, le=300)] = 10.0  # signature timestamps
    sources: dict[str, SourcePolicy] = {}


class MavlinkFabric(Struct, forbid_unknown_fields=True, frozen=True):
    """The autopilot's MAVLink stream on the fabric, for ground stations behind ``uav gcs``:
    ``read`` publishes it on uav/<id>/mavlink/from; ``control`` also writes what arrives
    on uav/<id>/mavlink/to to the autopilot; ``auto`` is ``control`` when the vehicle takes
    only signed commands (the secure setup: /to then needs a trusted ground station's
    signature, and the router lets only operators publish there), else ``read``."""

    mode: MavlinkFabricMode = "auto"
    stream_hz: Annotated[float, Meta(gt=0, le=400)] = 10.0  # each telemetry message, at most
    batch_bytes: Annotated[int, Meta(ge=0, le=65_536)] = 8192  # a put's frames; 0: one each


class VehicleConfig(Struct, forbid_unknown_fields=True, frozen=True):
    id: str = ""
    fleet: str = ""  # its fleet (zenoh namespace fleet/<fleet>); "": --fleet, else "default"
    autopilot: str = "tcp:127.0.0.1:5760"
    system_id: Annotated[int, Meta(ge=0, le=255)] = 0  # 0: learn it from the first heartbeat
    safety: Safety = Safety()
    controller_loss: ControllerLoss = ControllerLoss()
    rates: Rates = Rates()
    tolerances: Tolerances = Tolerances()
    access: Access = Access()
    authority: Authority = Authority()
    limits: Limits = Limits()
    lease_s: Annotated[float, Meta(gt=0)] = 3.0
    arm_wait_s: Annotated[float, Meta(ge=0)] = 60.0  # ArduCopter's EKF takes ~40 s
    rtl_timeout_s: Annotated[float, Meta(gt=0)] = 600.0
    spray_rate_channel: Annotated[int, Meta(ge=0, le=32)] = 9  # 0: rate not supported
    spray_pwm: tuple[int, int] = (1000, 2000)
    plugins: list[str] = []
    gcs: list[str] = []  # ground-station endpoints of the agent's MAVLink router (--gcs)
    mavlink_fabric: MavlinkFabric = MavlinkFabric()  # the MAVLink stream on the fabric
    log_path: str = ""  # flight log (JSON lines); "" = $XDG_STATE_HOME/uav-fabric/flight-<id>.log
    on_stop: OnStop = "rtl"  # the agent stopping while airborne: commanded first (stopping.py)
    stop_wait_s: Annotated[float, Meta(ge=0, le=60)] = 3.0  # for the autopilot to show its mode
    log_max_bytes: Annotated[int, Meta(ge=4096)] = 64 * 1024 * 1024  # then it rotates
    log_keep: Annotated[int, Meta(ge=0, le=100)] = 3  # rotated files kept (.1 newest)
    # MAVLink 2 signing of the autopilot link: the 32-byte secret, hex, or a file holding
    # it (relative to the config file's folder); "" = unsigned
    mavlink_key: str = ""
    mavlink_key_file: str = ""


def replace(config: VehicleConfig, **changes: object) -> VehicleConfig:
    return msgspec.structs.replace(config, **changes)


def load(path: str | None, **overrides: object) -> VehicleConfig:
    """Read ``path`` (``.toml`` or ``.json``) and apply non-None ``overrides``; the
    authority's key files are read, so that the config holds every key it names."""
    raw = _parse(path) if path else {}
    raw.update({k: v for k, v in overrides.items() if v is not None})
    return build(raw, Path(path).parent if path else Path.cwd(), path or "flags")


def build(raw: dict[str, object], base: Path, where: str) -> VehicleConfig:
    """A config from parsed settings; key files are relative to ``base``, errors name
    ``where``."""
    try:
        config = msgspec.convert(raw, VehicleConfig)
    except msgspec.ValidationError as exc:
        raise ConfigFileError(f"{where}: {exc}") from None
    config = replace(config, mavlink_key=_mavlink_key(config, base, where))
    return replace(config, authority=resolve_keys(config.authority, base, where))


def _mavlink_key(config: VehicleConfig, base: Path, where: str) -> str:
    """The MAVLink signing secret as hex (read from ``mavlink_key_file``), checked."""
    text, what = config.mavlink_key, f"{where}: mavlink_key"
    if config.mavlink_key_file and not text:
        text, what = _read(str(base / config.mavlink_key_file)), config.mavlink_key_file
    if not text:
        return ""
    try:
        return signing.decode_key(text, what).hex()
    except signing.SignatureError as exc:
        raise ConfigFileError(str(exc)) from None


def load_authority(path: str) -> Authority:
    """An ``authority.toml`` as ``uav certs`` writes it for a vehicle (its keys inline)."""
    try:
        authority = msgspec.convert(_parse(path), Authority)
    except msgspec.ValidationError as exc:
        raise ConfigFileError(f"{path}: {exc}") from None
    return resolve_keys(authority, Path(path).parent, path)


def resolve_keys(authority: Authority, base: Path, where: str) -> Authority:
    """Every source's ``key_file`` read into its ``key``; each key checked."""
    sources = {}
    for name, given in authority.sources.items():
        policy = given
        if policy.key_file and not policy.key:
            key = _read(str(base / policy.key_file)).strip()
            policy = msgspec.structs.replace(policy, key=key)
        try:
            signing.decode_key(policy.key, f"{where}: authority.sources.{name}.key")
        except signing.SignatureError as exc:
            raise ConfigFileError(str(exc)) from None
        sources[name] = policy
    return msgspec.structs.replace(authority, sources=sources)


def settings(path: str) -> dict[str, object]:
    """The settings of a TOML or JSON file, parsed but not checked."""
    return _parse(path)


def _parse(path: str) -> dict[str, object]:
    text = _read(path)
    try:
        raw = tomllib.loads(text) if path.endswith(".toml") else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigFileError(f"{path}: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigFileError(f"{path}: expected a table of settings")
    return raw


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise ConfigFileError(f"cannot read {path}: {exc}") from None
