"""A whole fleet for a test: a router, the autopilots, their vehicle agents and a client.

``start_fleet`` is what the ``fleet`` pytest fixture (``vehicles.testing``) calls: an
embedded zenoh router on a free loopback port, ``n`` autopilots (``uav sim`` or real SITL),
a vehicle agent on each connected to the router, and a client session; it returns once
every vehicle is ready to arm. ``RunningFleet.close()`` stops all of it.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from fabric.client import Client
from fabric.router import Router
from fabric.session import DEFAULT_FLEET, Profile, free_port, open_session
from vehicles.sitl import command
from vehicles.sitl.fleet import Fleet, FleetVehicle, SimAutopilots, SitlAutopilots, SitlError

Backend = Literal["sim", "sitl"]
BACKENDS: tuple[Backend, ...] = ("sim", "sitl")
PORT_TRIES = 50


@dataclass
class FleetSpec:
    """What to start; ``binary`` and ``defaults`` matter to the ``sitl`` backend only."""

    count: int = 1
    backend: Backend = "sim"
    speedup: float = 5.0
    home: command.Home = field(default_factory=command.Home)
    spacing_m: float = 5.0
    vehicle_config: Path | dict[str, Any] | None = None
    binary: Path | None = None
    defaults: Path | None = None
    timeout_s: float = 120.0
    source: str = "test"


class RunningFleet:
    """A fleet ready to fly: ``client`` (source ``spec.source``) commands ``vehicles``."""

    def __init__(self, spec: FleetSpec, log_dir: Path) -> None:
        self.spec = spec
        self.log_dir = log_dir
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.fleet = Fleet(
            _autopilots(spec, log_dir),
            session_args=self.connect_args,
            log_dir=log_dir,
            vehicle_config=_config_file(spec, log_dir),
        )
        self.session: zenoh.Session | None = None
        self.router: Router | None = Router(
            Profile(mode="router", listen=(self.endpoint,), multicast=False)
        )
        self.vehicles: list[FleetVehicle] = []
        self.ready_s: dict[str, float] = {}
        self._client: Client | None = None

    @property
    def connect_args(self) -> list[str]:
        """The session flags of a ``uav`` process joining this fleet (an agent under test);
        the fleet name is explicit, so a ``UAV_FLEET`` in the environment does not split it."""
        return ["--connect", self.endpoint, "--no-multicast", "--fleet", DEFAULT_FLEET]

    @property
    def ids(self) -> list[str]:
        return [v.id for v in self.vehicles]

    @property
    def client(self) -> Client:
        assert self._client is not None, "the fleet is not started"
        return self._client

    def profile(self) -> Profile:
        """A client profile on this fleet's router (for more sessions of the test's own)."""
        return Profile(mode="client", connect=(self.endpoint,), multicast=False)

    def start(self) -> RunningFleet:
        self.vehicles = self.fleet.start()
        self.session = open_session(self.profile())
        self._client = Client(self.session, source=self.spec.source)
        self.ready_s = self.fleet.wait_ready(self.session, self.spec.timeout_s)
        return self

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self.session is not None:
            self.session.close()
            self.session = None
        self.fleet.stop()
        if self.router is not None:
            self.router.close()
            self.router = None

    def __enter__(self) -> RunningFleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_fleet(spec: FleetSpec, log_dir: Path) -> RunningFleet:
    """Start ``spec`` with its logs in ``log_dir``; stopped again if it does not get ready."""
    if spec.backend not in BACKENDS:
        raise SitlError(f"backend must be one of {', '.join(BACKENDS)}, not {spec.backend!r}")
    if not 1 <= spec.count <= 254:
        raise SitlError(f"a fleet has 1..254 vehicles, not {spec.count}")
    log_dir.mkdir(parents=True, exist_ok=True)
    running = RunningFleet(spec, log_dir)
    try:
        return running.start()
    except BaseException:
        running.close()
        raise


def _autopilots(spec: FleetSpec, log_dir: Path) -> SimAutopilots | SitlAutopilots:
    homes = command.homes(spec.home, spec.count, spec.spacing_m)
    if spec.backend == "sim":
        return SimAutopilots(
            spec.count, log_dir, speedup=spec.speedup, home=spec.home, spacing_m=spec.spacing_m
        )
    if spec.binary is None:
        raise SitlError("the sitl backend needs a SITL binary")
    binary = spec.binary.resolve()  # SITL runs in its own folder: no relative paths
    found = spec.defaults.resolve() if spec.defaults else command.default_params(binary)
    options = command.SitlOptions(
        binary,
        defaults=(found,) if found else (),
        speedup=spec.speedup,
        base_port=free_base_port(spec.count),
    )
    return SitlAutopilots(options, homes, log_dir / "sitl", wipe=True)


def _config_file(spec: FleetSpec, log_dir: Path) -> Path | None:
    if isinstance(spec.vehicle_config, dict):
        path = log_dir / "vehicle-config.json"
        path.write_text(json.dumps(spec.vehicle_config))
        return path
    return spec.vehicle_config


def free_base_port(count: int, start: int = 20000) -> int:
    """A base port whose SITL ports (base + 10·i + 0, 2, 3 for every vehicle) are free now."""
    for _ in range(PORT_TRIES):
        base = max(free_port() // 10 * 10, start)
        if base + 10 * count > 65535:
            continue
        if all(_free(p) for i in range(count) for p in command.ports(i, base)):
            return base
    raise SitlError(f"no free block of ports for {count} SITL instances")


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
