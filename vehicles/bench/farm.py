"""A farm on a real network: the fabric's deployment, one network namespace per host.

Hosts (:mod:`vehicles.bench.netns`, addresses ``10.17.0.1..5`` inside the farm's own
namespaces):

- ``ground``, the ground laptop: ``uav router`` and the ground station
  (:mod:`vehicles.bench.ground`, the operator's view, journalled);
- ``field``, a router on a field mast, meshed with the ground router (it connects to it,
  as zenoh's router-to-router links do);
- ``pi1`` and ``pi2``, a Raspberry Pi per vehicle: ``uav sim`` for its autopilot (with a
  command log), the vehicle agent, a circle agent flying missions and an NDVI agent on
  the simulated NoIR camera. Pi 1 dials the field router, then the ground router; Pi 2
  reaches the ground router over a radio: a userspace relay (:mod:`vehicles.bench.relay`)
  in its namespace, clean until a fault makes it slow and lossy;
- ``vision``, a host whose agent (:mod:`vehicles.bench.commander`) commands both
  vehicles; it dials the ground router, then the field router.

Every process runs in its host with ``ip netns exec`` and is a
:class:`~vehicles.bench.child.Child`; :meth:`Farm.stop` stops them all and deletes the
namespaces (each kept in ``procs`` by role, e.g. ``vehicle-1``; ``retired`` holds those a
fault or the mission keeper replaced). The simulator stands in for the flight controller,
a board of its own: a Pi's reboot restarts the fabric's processes on it, not the autopilot,
and not its radio (the relay).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from vehicles.bench.child import UAV, Child, TermAsInterrupt
from vehicles.bench.netns import Network

HOSTS = ("ground", "field", "pi1", "pi2", "vision")
VEHICLES = {"1": "pi1", "2": "pi2"}
PORT = 7447
RADIO_PORT = 7448  # the relay's, on Pi 2's own loopback
PI_ROLES = ("vehicle", "circle", "ndvi")  # what a Pi's reboot restarts, in this order
READY = {"router": "listening on", "sim": "^ready", "vehicle": "ready in fleet",
         "circle": "ready: vehicle", "ndvi": "ready: vehicle", "relay": "relay ready",
         "commander": "commander ready", "ground": "ground ready"}  # fmt: skip
START_TIMEOUT_S = 90.0  # a loaded 2-core machine starts a dozen Python processes slowly
# a battery for hours of missions (the default 3300 mAh ran flat in 10 minutes at speedup
# 2, and a low battery refuses to arm: the fleet would stop flying, not the faults)
BATTERY_MAH = 100_000


@dataclass(frozen=True)
class FarmSpec:
    speedup: float = 2.0  # simulated seconds per wall second (the vehicle agents' timers are wall)
    rate_hz: float = 2.0  # the vision host's commands per vehicle per second
    ttl_s: float = 10.0  # of each of them
    grace_s: float = 5.0  # controller_loss.grace_s of the vehicle agents (the default)
    rtl_after_s: float = 10.0  # controller_loss.rtl_after_s (the default)
    camera_hz: float = 1.0  # NoIR frames per simulated second, for the NDVI agents
    radius_m: float = 20.0  # of the circle missions (about 25 s each at speedup 2)
    points: int = 16
    missions: bool = True  # circle agents fly (else the vehicles stay on the ground)
    seed: int = 0


class Farm:
    def __init__(self, spec: FarmSpec, workdir: Path) -> None:
        self.spec = spec
        self.dir = workdir
        self._term = TermAsInterrupt()
        self.net = Network(HOSTS)
        self.procs: dict[str, Child] = {}
        self.retired: list[Child] = []  # stopped or killed on purpose (kept for their output)
        self.waiting: set[str] = set()  # vehicles whose mission agent waits for a start
        self._lock = threading.Lock()

    # --- addresses ---------------------------------------------------------------------

    def router(self, host: str) -> str:
        return f"tcp/{self.net.address(host)}:{PORT}"

    def connect(self, host: str) -> list[str]:
        """Where ``host``'s processes dial, in order of preference."""
        if host == "pi2":
            return [f"tcp/127.0.0.1:{RADIO_PORT}"]
        if host == "pi1":
            return [self.router("field"), self.router("ground")]
        if host == "vision":
            return [self.router("ground"), self.router("field")]
        return [self.router("ground")]

    def session(self, host: str) -> list[str]:
        return [arg for ep in self.connect(host) for arg in ("--connect", ep)] + ["--no-multicast"]

    def path(self, name: str) -> Path:
        return self.dir / name

    # --- processes ---------------------------------------------------------------------

    def spawn(self, role: str, host: str, argv: list[str], *, stdin: bool = False,
              env: dict[str, str] | None = None, wait: bool = True) -> Child:  # fmt: skip
        """Start ``argv`` in ``host`` as ``role`` (``circle-1``), replacing any before."""
        child = Child(self.net.argv(host, argv), stdin=stdin, name=role, env=env)
        with self._lock:
            old = self.procs.get(role)
            if old is not None:
                self.retired.append(old)
            self.procs[role] = child
        if wait:
            child.wait_for(READY[role.split("-", maxsplit=1)[0]], START_TIMEOUT_S)
        return child

    def start(self) -> Farm:
        self.dir.mkdir(parents=True, exist_ok=True)
        self.net.create()
        try:
            self._start_all()
        except BaseException:
            self.stop()
            raise
        return self

    def _start_all(self) -> None:
        """In three waves of processes started together (each wave waits for the one
        before: the vehicle agents dial their autopilots, the missions need both)."""
        self.set_radio({})
        self.path("field.json").write_text(json.dumps({"camera": {"width_px": 64,
                                                                  "height_px": 48}}))  # fmt: skip
        self._wave([self.start_router("ground", wait=False),
                    self.start_router("field", wait=False),
                    self.start_relay(wait=False),
                    *(self.start_sim(v, wait=False) for v in VEHICLES)])  # fmt: skip
        self._wave([*(self.start_vehicle(v, wait=False) for v in VEHICLES),
                    *(self.start_ndvi(v, wait=False) for v in VEHICLES),
                    self.start_ground(wait=False),
                    self.start_commander(wait=False)])  # fmt: skip
        if self.spec.missions:
            self._wave([self.start_circle(v, wait=False) for v in VEHICLES])

    def _wave(self, children: list[Child]) -> None:
        """Wait for each of ``children`` (started together) to say it is ready."""
        for child in children:
            child.wait_for(READY[child.name.split("-")[0]], START_TIMEOUT_S)

    def start_relay(self, *, wait: bool = True) -> Child:
        return self.spawn("relay-2", "pi2", [*UAV[:1], "-m", "vehicles.bench.relay", "--listen",
                          f"127.0.0.1:{RADIO_PORT}", "--target",
                          f"{self.net.address('ground')}:{PORT}", "--control",
                          str(self.path("radio-2.json")), "--seed", str(self.spec.seed)],
                          wait=wait)  # fmt: skip

    def start_ground(self, *, wait: bool = True) -> Child:
        return self.spawn("ground", "ground", [*UAV[:1], "-m", "vehicles.bench.ground",
                          "--journal", str(self.path("ground.jsonl")), *self.session("ground")],
                          stdin=True, wait=wait)  # fmt: skip

    def start_commander(self, *, wait: bool = True) -> Child:
        return self.spawn("commander", "vision", [*UAV[:1], "-m", "vehicles.bench.commander",
                          "--vehicles", ",".join(VEHICLES), "--rate-hz", f"{self.spec.rate_hz:g}",
                          "--ttl", f"{self.spec.ttl_s:g}", "--journal",
                          str(self.path("commander.jsonl")), *self.session("vision")],
                          stdin=True, wait=wait)  # fmt: skip

    def start_router(self, host: str, *, wait: bool = True) -> Child:
        argv = [*UAV, "router", "--listen", self.router(host), "--no-multicast"]
        if host == "field":
            argv += ["--connect", self.router("ground")]
        return self.spawn(f"router-{host}", host, argv, wait=wait)

    def start_sim(self, vid: str, *, wait: bool = True) -> Child:
        host = VEHICLES[vid]
        home = f"-35.363262,{149.165237 + 0.0004 * (int(vid) - 1):.6f},584"  # 36 m apart
        return self.spawn(f"sim-{vid}", host, [*UAV, "sim", "--count", "1", "--speedup",
                          f"{self.spec.speedup:g}", f"--home={home}", "--ekf-delay", "2",
                          "--battery-mah", str(BATTERY_MAH),
                          "--seed", str(self.spec.seed), "--command-log",
                          str(self.path(f"commands-{vid}.jsonl")), "--camera-hz",
                          f"{self.spec.camera_hz:g}", "--cameras", "nir", "--ids", vid,
                          "--field", str(self.path("field.json")),
                          *self.session(host)], wait=wait)  # fmt: skip

    def start_vehicle(self, vid: str, *, wait: bool = True) -> Child:
        config = self.path(f"vehicle-{vid}.toml")
        config.write_text(f'id = "{vid}"\nautopilot = "tcp:127.0.0.1:5760"\n'
                          f'log_path = "{self.path(f"flight-{vid}.log")}"\n'
                          f"[controller_loss]\ngrace_s = {self.spec.grace_s}\n"
                          f"rtl_after_s = {self.spec.rtl_after_s}\n")  # fmt: skip
        return self.spawn(f"vehicle-{vid}", VEHICLES[vid],
                          [*UAV, "vehicle", "--config", str(config),
                           *self.session(VEHICLES[vid])], wait=wait)  # fmt: skip

    def start_ndvi(self, vid: str, *, wait: bool = True) -> Child:
        return self.spawn(f"ndvi-{vid}", VEHICLES[vid], [*UAV, "agent", "ndvi", "--vehicle", vid,
                          "--db", str(self.path(f"ndvi-{vid}.db")),
                          *self.session(VEHICLES[vid])], wait=wait)  # fmt: skip

    def start_circle(self, vid: str, *, restarted: bool = False, wait: bool = True) -> Child:
        """A circle mission (``--start now``; ``restarted``: as a supervisor restarts one,
        waiting for a start_mission)."""
        argv = [*UAV, "agent", "circle", "--vehicle", vid, "--radius", f"{self.spec.radius_m:g}",
                "--points", str(self.spec.points), "--start", "now",
                *self.session(VEHICLES[vid])]  # fmt: skip
        env = {"UAV_RESTART": "1"} if restarted else None
        return self.spawn(f"circle-{vid}", VEHICLES[vid], argv, env=env, wait=wait)

    def set_radio(self, impairment: dict[str, float]) -> None:
        """Pi 2's radio link: delay_ms, jitter_ms, loss, cut_per_s (``{}``: clean)."""
        path = self.path("radio-2.json")
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(impairment))
        os.replace(tmp, path)

    def signal(self, role: str, sig: int) -> None:
        os.kill(self.procs[role].pid, sig)

    def kill(self, role: str) -> None:
        """SIGKILL, as a power cut: no goodbye (the child is retired, its output kept)."""
        with self._lock:
            child = self.procs.pop(role)
            self.retired.append(child)
        os.kill(child.pid, signal.SIGKILL)
        child.stop(timeout_s=5)

    def order(self, vehicle: str, name: str, args: str = "{}", *, wait: bool = True) -> str:
        """The operator (the ground station) sends a command; its ack line (``wait``)."""
        ground = self.procs["ground"]
        with self._lock:  # the mission keeper's thread and a test's may both order
            mark = ground.send(f"send {vehicle} {name} {args}")
        if not wait:
            return ""
        return ground.wait_for(rf"^ack {vehicle} {name} ", 60, after=mark).string

    def commander(self, line: str) -> None:
        commander = self.procs["commander"]
        with self._lock:
            mark = commander.send(line)
        commander.wait_for(rf"^ok {line.split(maxsplit=1)[0]}", 10, after=mark)

    def died(self) -> list[str]:
        """Processes that exited without being told to (a mission agent's end aside)."""
        out = []
        for role, child in self.procs.items():
            code = child.popen.poll()
            if code is not None and not role.startswith("circle-"):
                out.append(f"{role} exited with {code}")
        for child in [*self.procs.values(), *self.retired]:
            if any("Traceback" in line for line in child.lines):
                out.append(f"{child.name}: traceback: {child.lines[-1][:200]}")
        return out

    def stop(self) -> None:
        """Stop every process (SIGINT, then SIGKILL) and delete the namespaces."""
        with self._lock:
            children = list(self.procs.values())
        for child in reversed(children):
            child.stop(timeout_s=5)
        for child in self.retired:
            child.stop(timeout_s=5)  # exited already: its pipes closed
        self.net.destroy()
        self._save_output([*self.retired, *children])

    def _save_output(self, children: list[Child]) -> None:
        """Each process's output in ``<role>.log`` (a role's earlier runs before its last)."""
        by_role: dict[str, list[str]] = {}
        for child in children:
            by_role.setdefault(child.name, []).extend([f"--- {child.argv[4:7]}", *child.lines])
        for role, lines in by_role.items():
            self.path(f"{role}.log").write_text("\n".join(lines) + "\n", encoding="utf-8")

    def __enter__(self) -> Farm:
        self._term.__enter__()
        try:
            return self.start()
        except BaseException:
            self._term.__exit__()
            raise

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            self._term.__exit__()


def wait_until(predicate: Callable[[], bool], timeout_s: float, period_s: float = 0.2) -> bool:
    """Poll ``predicate()`` until it holds or ``timeout_s`` passed."""
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(period_s)
