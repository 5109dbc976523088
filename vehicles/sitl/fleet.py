"""A fleet on one machine: N autopilots, a vehicle agent for each, ready to fly.

The autopilots are real ArduPilot SITL processes (:class:`SitlAutopilots`: instance i,
system id i+1, its own working folder and home) or one ``uav sim`` serving N copters
(:class:`SimAutopilots`). :class:`Fleet` starts them, then a ``uav vehicle`` per autopilot
on its SERIAL0 port, waits until the telemetry of every vehicle says it could arm
(``vehicles.sitl.readiness``), and stops everything it started: the agents first, then the
autopilots, each process group signalled, waited for and killed if it lingers.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import zenoh

from fabric.client import Client
from fabric.errors import FabricError
from fabric.messages import Telemetry
from vehicles.sitl import command
from vehicles.sitl.child import Child
from vehicles.sitl.readiness import TOPICS, Readiness

log = logging.getLogger(__name__)
UAV = (sys.executable, "-m", "fabric.cli")
EEPROM = "eeprom.bin"  # where SITL keeps its parameters, in its working folder
SIM_START_S = 30.0


class SitlError(FabricError):
    """A fleet that cannot start or get ready (the CLI prints it as one line)."""


@dataclass(frozen=True)
class Autopilot:
    sysid: int
    endpoint: str  # the vehicle agent's link (SERIAL0)
    gcs: tuple[str, ...]  # spare MAVLink ports for a ground station (SERIAL1, SERIAL2)
    log: Path
    workdir: Path | None = None


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a running fleet: its fabric id and where its autopilot listens."""

    id: str
    sysid: int
    autopilot: str
    gcs: tuple[str, ...]
    log: Path  # the autopilot's output
    agent_log: Path  # the vehicle agent's output
    workdir: Path | None  # the SITL instance's working folder


class Autopilots(Protocol):
    children: list[Child]

    def start(self) -> list[Autopilot]: ...


class SitlAutopilots:
    """One SITL process per vehicle, each run from ``root/<sysid>``; ``--wipe`` where
    that folder holds no parameters yet (or always, with ``wipe``)."""

    def __init__(
        self,
        options: command.SitlOptions,
        homes: list[command.Home],
        root: Path,
        *,
        wipe: bool = False,
        host: str = "127.0.0.1",
    ) -> None:
        self.options, self.homes, self.root, self.wipe, self.host = options, homes, root, wipe, host
        self.children: list[Child] = []

    def start(self) -> list[Autopilot]:
        out = []
        for index, home in enumerate(self.homes):
            inst = command.Instance(index=index, sysid=index + 1, home=home)
            workdir = self.root / str(inst.sysid)
            workdir.mkdir(parents=True, exist_ok=True)
            wipe = self.wipe or not (workdir / EEPROM).exists()
            argv = command.argv(self.options, inst, wipe=wipe)
            log.info("starting SITL %d: %s", inst.sysid, " ".join(argv))
            try:
                child = Child(f"sitl-{inst.sysid}", argv, workdir / "sitl.log", cwd=workdir)
            except OSError as exc:
                raise SitlError(
                    f"cannot run {self.options.binary}: {exc.strerror or exc}"
                ) from None
            self.children.append(child)
            urls = [f"tcp:{self.host}:{p}" for p in command.ports(index, self.options.base_port)]
            out.append(Autopilot(inst.sysid, urls[0], tuple(urls[1:]), child.log_path, workdir))
        return out


class SimAutopilots:
    """One ``uav sim`` serving every vehicle on ports the OS picks."""

    def __init__(
        self,
        count: int,
        log_dir: Path,
        *,
        speedup: float = 1.0,
        home: command.Home | None = None,
        spacing_m: float = 5.0,
        extra: Sequence[str] = (),
    ) -> None:
        self.count, self.log_dir, self.speedup = count, log_dir, speedup
        self.home, self.spacing_m, self.extra = home or command.Home(), spacing_m, list(extra)
        self.children: list[Child] = []

    def start(self) -> list[Autopilot]:
        port_file = self.log_dir / "sim-ports.json"
        port_file.unlink(missing_ok=True)
        h = self.home
        argv = [*UAV, "sim", "--count", str(self.count), "--base-port", "0"]
        argv += ["--speedup", f"{self.speedup:g}", "--spacing", f"{self.spacing_m:g}"]
        argv += [f"--home={h.lat_deg},{h.lon_deg},{h.alt_m}", "--port-file", str(port_file)]
        argv += self.extra
        child = Child("sim", argv, self.log_dir / "sim.log")
        self.children.append(child)
        deadline = time.monotonic() + SIM_START_S
        while not port_file.exists():
            if not child.alive() or time.monotonic() > deadline:
                raise SitlError(f"uav sim did not start: {child.tail(1)} (log {child.log_path})")
            time.sleep(0.05)  # polling a file the simulator writes: nothing to wait on
        listed = json.loads(port_file.read_text())["vehicles"]
        return [
            Autopilot(v["sysid"], v["endpoints"][0], tuple(v["endpoints"][1:]), child.log_path)
            for v in listed
        ]


class Fleet:
    """Autopilots and their vehicle agents; a context manager that stops them all."""

    def __init__(
        self,
        autopilots: Autopilots,
        *,
        session_args: Sequence[str],
        log_dir: Path,
        vehicle_config: Path | None = None,
        agent_args: Sequence[str] = (),
    ) -> None:
        self.autopilots = autopilots
        self.session_args = list(session_args)
        self.agent_args = list(agent_args)
        self.log_dir = log_dir
        self.vehicle_config = vehicle_config
        self.agents: list[Child] = []
        self.vehicles: list[FleetVehicle] = []
        self.started_at = time.monotonic()

    @property
    def children(self) -> list[Child]:
        return [*self.autopilots.children, *self.agents]

    def start(self) -> list[FleetVehicle]:
        """Start the autopilots, then a vehicle agent on each (vehicle id = system id)."""
        self.started_at = time.monotonic()
        for ap in self.autopilots.start():
            vid = str(ap.sysid)
            agent_log = (ap.workdir or self.log_dir) / f"vehicle-{vid}.log"
            argv = [
                *UAV,
                "vehicle",
                "--id",
                vid,
                "--autopilot",
                ap.endpoint,
                "--system-id",
                str(ap.sysid),
                *self.agent_args,
                *self.session_args,
            ]
            if self.vehicle_config is not None:
                argv += ["--config", str(self.vehicle_config)]
            self.agents.append(Child(f"vehicle-{vid}", argv, agent_log))
            self.vehicles.append(
                FleetVehicle(vid, ap.sysid, ap.endpoint, ap.gcs, ap.log, agent_log, ap.workdir)
            )
        return self.vehicles

    def failure(self) -> str | None:
        """A sentence naming a process that ended on its own, with its last words."""
        for child in self.children:
            if not child.alive():
                said = child.tail(1) or "(no output)"
                code = child.returncode
                return f"{child.name} exited with code {code}: {said} (log {child.log_path})"
        return None

    def wait_ready(
        self,
        session: zenoh.Session,
        timeout_s: float,
        progress: Callable[[str], None] | None = None,
        progress_every_s: float = 5.0,
        stop: threading.Event | None = None,
    ) -> dict[str, float]:
        """Block until every vehicle could arm: seconds from start to ready, per vehicle
        (``{}`` when ``stop`` was set first). SitlError on timeout or a process's end."""
        readiness = Readiness([v.id for v in self.vehicles])
        lock = threading.Lock()
        became: queue.SimpleQueue[str] = queue.SimpleQueue()

        def on_sample(vehicle: str, topic: str, sample: Telemetry) -> None:
            with lock:
                if (done := readiness.handle(vehicle, topic, sample, time.monotonic())) is not None:
                    became.put(done)

        with Client(session, source="fleet-readiness") as client:
            for topic in TOPICS:
                client.subscribe_telemetry("*", topic, on_sample)
            return self._wait(
                readiness,
                lock,
                became,
                timeout_s,
                progress,
                progress_every_s,
                stop or threading.Event(),
            )

    def _wait(
        self,
        readiness: Readiness,
        lock: threading.Lock,
        became: queue.SimpleQueue[str],
        timeout_s: float,
        progress: Callable[[str], None] | None,
        every_s: float,
        stop: threading.Event,
    ) -> dict[str, float]:
        deadline = time.monotonic() + timeout_s
        next_progress = time.monotonic() + every_s
        report = progress or (lambda _text: None)
        while not stop.is_set():
            try:
                vid = became.get(timeout=0.5)
                after_s = readiness.ready_at[vid] - self.started_at
                report(f"vehicle {vid} ready to arm ({after_s:.1f} s)")
            except queue.Empty:
                pass
            with lock:
                if readiness.ready():
                    return {v: t - self.started_at for v, t in readiness.ready_at.items()}
                pending = readiness.pending()
            if (why := self.failure()) is not None:
                raise SitlError(why)
            now = time.monotonic()
            if now > deadline:
                raise SitlError(f"not ready to arm after {timeout_s:g} s: " + _listing(pending))
            if now >= next_progress:
                next_progress = now + every_s
                report("waiting: " + _listing(pending))
        return {}

    def stop(self) -> dict[str, int]:
        """Stop every process (agents first); their exit codes by name."""
        codes = {}
        for child in reversed(self.agents):
            codes[child.name] = child.stop()
        for child in reversed(self.autopilots.children):
            codes[child.name] = child.stop(signal.SIGTERM)
        return codes

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def _listing(pending: dict[str, str]) -> str:
    return "; ".join(f"vehicle {vid}: {why}" for vid, why in sorted(pending.items()))
