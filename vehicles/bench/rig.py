"""A benchmark rig: router, simulator, vehicle agents and probes as real processes.

Router mode: a ``uav router`` on a free loopback port; every vehicle agent, probe and
the rig's own session are its clients. Peer mode: no router; each vehicle agent is a
peer listening on its own port, and the probes and the rig connect to all of them
(multicast scouting off, as in tests). Vehicle agents run with ``--trace-executed``:
they publish the executed trace and echo bench pings (``vehicles.agent.shell``). With
``processes`` set, that many ``uav vehicle`` processes share the vehicles, each serving its
consecutive share of them (``vehicles.agent.swarm``) from a config file listing each
vehicle's autopilot port.
"""

from __future__ import annotations

import re
import sys
import tempfile
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import msgspec
import zenoh

from fabric import keys, signing
from fabric.client import Client
from fabric.messages import Status, Telemetry
from fabric.session import Profile, free_port, open_session
from vehicles.bench.child import UAV, Child, ChildError, TermAsInterrupt

Mode = Literal["router", "peer"]


def tcp(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@dataclass(frozen=True)
class RigSpec:
    mode: Mode = "router"
    vehicles: int = 1
    speedup: float = 1.0
    thesis: bool = False  # start a thesis-tcp baseline server per vehicle
    trace: bool = True  # vehicle agents with --trace-executed (off: nothing but the agent)
    signed: int = 0  # trust this many signing probes (agent1-signed...), beside unsigned ones
    vehicle_args: tuple[str, ...] = ()  # more flags for every `uav vehicle`
    processes: int = 0  # `uav vehicle` processes sharing the vehicles (0: one per vehicle)


class Traces:
    """The vehicle agents' executed and pong records: ``at`` per (topic, source, id), and
    ``received`` (when the command reached the vehicle agent) where the record has it."""

    def __init__(self, session: zenoh.Session) -> None:
        self.at: dict[tuple[str, str, str], float] = {}
        self.received: dict[tuple[str, str, str], float] = {}
        self._changed = threading.Condition()
        self._subs = [
            session.declare_subscriber(keys.data(keys.ALL, "vehicle", topic), self._on)
            for topic in ("executed", "pong")
        ]

    def _on(self, sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr).rsplit("/", 1)[-1]
        try:
            record = msgspec.msgpack.decode(sample.payload.to_bytes())
            entry = (topic, str(record["source"]), str(record["id"]))
            at = float(record["at"])
            received = record.get("received")
            received = None if received is None else float(received)
        except (msgspec.DecodeError, KeyError, TypeError, ValueError, AttributeError):
            return
        with self._changed:
            self.at[entry] = at
            if received is not None:
                self.received[entry] = received
            self._changed.notify_all()

    def wait(self, wanted: Iterable[tuple[str, str, str]], timeout_s: float) -> None:
        want = set(wanted)
        with self._changed:
            self._changed.wait_for(lambda: want <= self.at.keys(), timeout_s)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def signed_source(name: str) -> str:
    """The source a probe signs as (its unsigned one is ``name``)."""
    return f"{name}-signed"


class Rig:
    def __init__(self, spec: RigSpec) -> None:
        self.spec = spec
        self.children: list[Child] = []
        self._term = TermAsInterrupt()
        self.vehicle_ids = [str(i + 1) for i in range(spec.vehicles)]
        self.vehicles: list[Child] = []
        self.thesis_addrs: list[tuple[str, int]] = []
        self.endpoints: list[str] = []  # what probes connect to
        self.session: zenoh.Session | None = None
        self.traces: Traces | None = None
        self.keys: dict[str, bytes] = {}  # signing source -> its secret
        self._dir: tempfile.TemporaryDirectory[str] | None = None

    def _spawn(self, argv: list[str], name: str, *, stdin: bool = False) -> Child:
        child = Child(argv, stdin=stdin, name=name)
        self.children.append(child)
        return child

    def start(self) -> None:
        n = self.spec.vehicles
        sim = self._spawn([*UAV, "sim", "--count", str(n), "--base-port", "0",
                           "--speedup", f"{self.spec.speedup:g}"], "sim")  # fmt: skip
        sim.wait_for("^ready", 60)
        ports = [re.findall(r"tcp:(\S+)", ln) for ln in sim.lines if ln.startswith("vehicle ")]
        session_args = self._session_args()
        if self.spec.processes:
            pairs = list(zip(self.vehicle_ids, (p[0] for p in ports), strict=True))
            size = -(-len(pairs) // self.spec.processes)  # ceiling: consecutive shares
            for k, at in enumerate(range(0, len(pairs), size)):
                share = dict(pairs[at : at + size])
                self.vehicles.append(self._start_vehicles(share, session_args, k))
        for vid, autopilots in zip(self.vehicle_ids, ports, strict=True):
            if not self.spec.processes:
                self.vehicles.append(self._start_vehicle(vid, autopilots[0], session_args))
        for vehicle in self.vehicles:
            vehicle.wait_for("ready", 120)
        if self.spec.thesis:
            self._start_thesis(ports)
        self.session = open_session(self.profile())
        self.traces = Traces(self.session)
        self.wait_links()

    def _session_args(self) -> list[str]:
        if self.spec.mode == "peer":
            return []
        port = free_port()
        router = self._spawn([*UAV, "router", "--listen", tcp(port), "--no-multicast"], "router")
        router.wait_for("listening on", 30)
        self.endpoints = [tcp(port)]
        return ["--connect", tcp(port)]

    def _start_vehicle(self, vid: str, autopilot: str, session_args: list[str]) -> Child:
        argv = [*UAV, "vehicle", "--id", vid, "--autopilot", f"tcp:{autopilot}"]
        if self.spec.signed:
            argv += ["--config", self._authority_config()]
        return self._spawn(self._vehicle_argv(argv, session_args), f"vehicle {vid}")

    def _start_vehicles(
        self, autopilots: dict[str, str], session_args: list[str], index: int
    ) -> Child:
        """One process for these vehicles: a config file with a [[vehicle]] table each."""
        lines = self._authority_lines()
        for vid, autopilot in autopilots.items():
            lines += ["[[vehicle]]", f'id = "{vid}"', f'autopilot = "tcp:{autopilot}"']
        path = Path(self._folder(), f"vehicles-{index + 1}.toml")
        path.write_text("\n".join(lines) + "\n")
        argv = [*UAV, "vehicle", "--config", str(path)]
        return self._spawn(self._vehicle_argv(argv, session_args), f"vehicles {index + 1}")

    def _vehicle_argv(self, argv: list[str], session_args: list[str]) -> list[str]:
        argv += ["--no-multicast", *session_args]
        if self.spec.trace:
            argv.append("--trace-executed")
        argv += self.spec.vehicle_args
        if self.spec.mode == "peer":
            port = free_port()
            argv += ["--mode", "peer", "--listen", tcp(port)]
            self.endpoints.append(tcp(port))
        return argv

    def _folder(self) -> str:
        if self._dir is None:
            self._dir = tempfile.TemporaryDirectory(prefix="uav-bench-")
        return self._dir.name

    def _authority_config(self) -> str:
        """A vehicle config trusting ``signed`` signing sources (unsigned ones still go)."""
        path = Path(self._folder(), "vehicle.toml")
        if not path.exists():
            path.write_text("\n".join(self._authority_lines()) + "\n")
        return str(path)

    def _authority_lines(self) -> list[str]:
        """``[authority]`` trusting ``signed`` signing sources (none: no lines)."""
        if not self.spec.signed:
            return []
        lines = ["[authority]", "anonymous = true"]
        for i in range(self.spec.signed):
            name = signed_source(f"agent{i + 1}")
            self.keys.setdefault(name, signing.new_key())
            lines += [f"[authority.sources.{name}]", f'key = "{self.keys[name].hex()}"']
        return lines

    def _start_thesis(self, ports: list[list[str]]) -> None:
        servers = []
        for i, autopilots in enumerate(ports):
            argv = [sys.executable, "-m", "vehicles.bench.thesis",
                    "--autopilot", f"tcp:{autopilots[1]}", "--system-id", str(i + 1)]  # fmt: skip
            servers.append(self._spawn(argv, f"thesis {i + 1}"))
        for server in servers:
            m = server.wait_for(r"listening (\S+):(\d+)", 30)
            self.thesis_addrs.append((m.group(1), int(m.group(2))))

    def profile(self) -> Profile:
        if self.spec.mode == "peer":
            return Profile(mode="peer", connect=tuple(self.endpoints), multicast=False)
        return Profile(mode="client", connect=tuple(self.endpoints), multicast=False)

    def profile_json(self) -> str:
        profile = self.profile()
        fields = {"mode": profile.mode, "connect": profile.connect, "multicast": False}
        return msgspec.json.encode(fields).decode()

    def wait_links(self, timeout_s: float = 60.0) -> None:
        """Until every vehicle agent reports its autopilot link up."""
        assert self.session is not None
        up: set[str] = set()
        changed = threading.Event()

        def on_status(vid: str, _topic: str, status: Telemetry) -> None:
            if isinstance(status, Status) and status.link == "ok":
                up.add(vid)
                changed.set()

        client = Client(self.session, "bench")
        client.subscribe_telemetry(keys.ALL, "status", on_status)
        deadline = time.monotonic() + timeout_s
        try:
            while not up >= set(self.vehicle_ids):
                if time.monotonic() > deadline:
                    missing = sorted(set(self.vehicle_ids) - up)
                    raise ChildError(f"vehicles {missing} never reported their link up")
                changed.wait(0.5)
                changed.clear()
        finally:
            client.close()

    def probes(self, count: int, prefix: str = "agent") -> list[Child]:
        """``count`` probe processes, each its own zenoh session, all ready."""
        started = []
        for i in range(count):
            argv = [sys.executable, "-m", "vehicles.bench.probe", f"{prefix}{i + 1}",
                    self.profile_json()]  # fmt: skip
            started.append(self._spawn(argv, f"probe {i + 1}", stdin=True))
        for child in started:
            child.wait_for("^ready", 60)
        return started

    def close(self) -> None:
        if self.traces is not None:
            self.traces.close()
        if self.session is not None:
            self.session.close()
        for child in reversed(self.children):
            child.stop()
        if self._dir is not None:
            self._dir.cleanup()

    def __enter__(self) -> Rig:
        self._term.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.close()
        finally:
            self._term.__exit__()


def run_job(children: list[Child], jobs: list[dict[str, Any]], timeout_s: float) -> list[Any]:
    """Send one job to each child (in parallel) and return their results in order."""
    marks = [c.send(msgspec.json.encode(j).decode()) for c, j in zip(children, jobs, strict=True)]
    out = []
    for child, mark in zip(children, marks, strict=True):
        m = child.wait_for(r"^result (.*)$", timeout_s, after=mark)
        out.append(msgspec.json.decode(m.group(1)))
    return out
