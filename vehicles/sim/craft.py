"""The simulated copter as its handlers see it: the state and actions they may use.

``vehicles.sim.commands``, ``vehicles.sim.guided`` and ``vehicles.sim.telemetry`` read and
change a vehicle through this protocol; ``vehicles.sim.vehicle.SimVehicle`` implements it
and dispatches MAVLink to them, so the handlers never import the vehicle that calls them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from vehicles.geo import LocalFrame
from vehicles.mavlink import Codec, CopterMode, Message, Severity
from vehicles.sim.auto import MissionRunner
from vehicles.sim.battery import Battery
from vehicles.sim.config import VehicleConfig
from vehicles.sim.mission import MissionStore
from vehicles.sim.modes import FlightController
from vehicles.sim.physics import Airframe
from vehicles.sim.streams import LinkStreams


@dataclass
class Link:
    """One MAVLink link of the vehicle: its codec, its streams, whether a peer spoke on it."""

    codec: Codec
    streams: LinkStreams = field(default_factory=LinkStreams)
    connected: bool = False
    active: bool = False


class Craft(Protocol):
    """What a handler may read and do on one simulated vehicle."""

    cfg: VehicleConfig
    sysid: int
    sim_time: float
    frame: LocalFrame
    home: tuple[float, float, float]
    home_set: bool
    airframe: Airframe
    ctl: FlightController
    mission: MissionStore
    runner: MissionRunner
    battery: Battery
    armed: bool
    auto_armed: bool
    failsafe: bool
    servos: list[int]
    sprayer_on: bool
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float
    links: list[Link]

    @property
    def boot_s(self) -> float: ...
    @property
    def time_boot_ms(self) -> int: ...
    @property
    def gps_fix(self) -> bool: ...
    @property
    def position_ok(self) -> bool: ...
    @property
    def ahrs_ready(self) -> bool: ...

    def send(self, link: int, msg: Message) -> None: ...
    def text(self, severity: Severity, text: str) -> None: ...
    def arm(self, now: float) -> None: ...
    def disarm(self, reason: str) -> None: ...
    def enter_mode(self, mode: CopterMode) -> None: ...
    def start_mission(self) -> None: ...
