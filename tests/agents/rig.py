"""A flying rig for agent integration tests: `uav sim`, `uav vehicle` and agents as real
processes on a test router, a test-owned zenoh session watching their topics, and a camera
relay the test can stop or corrupt. Every process is stopped by ``close``."""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from support import UAV, Proc

from fabric import keys, messages
from fabric.client import Client
from fabric.errors import DecodeError
from fabric.messages import AgentStatus, Position, Status, Telemetry
from fabric.session import Profile, open_session

VID = "1"
SPEEDUP = "4"


class Watch:
    """Every sample of one kind seen so far, and a wait for the first one matching."""

    def __init__(self) -> None:
        self.items: list[Any] = []
        self._cond = threading.Condition()

    def add(self, item: Any) -> None:
        with self._cond:
            self.items.append(item)
            self._cond.notify_all()

    def wait(self, pred: Callable[[Any], bool], timeout_s: float, what: str, start: int = 0) -> Any:
        """The first item from index ``start`` on (old or new) matching ``pred``; fails
        after ``timeout_s``."""
        seen = start
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for item in self.items[seen:]:
                    if pred(item):
                        return item
                seen = len(self.items)
                left = deadline - time.monotonic()
                if left <= 0:
                    tail = "\n".join(repr(i) for i in self.items[-8:])
                    raise AssertionError(f"timed out waiting for {what}; last seen:\n{tail}")
                self._cond.wait(left)


class Relay:
    """Passes the sim's frames from ``uav/1/camera/rgb`` on to the agent's camera key, or
    does what the test says instead: ``mode`` "pass", "stop", or a function of the payload
    returning the bytes to put (bad frames)."""

    def __init__(self, zs: zenoh.Session, src: str, dst: str) -> None:
        self.mode: str | Callable[[bytes], bytes] = "pass"
        self.passed = 0
        self._pub = zs.declare_publisher(dst)
        self._sub = zs.declare_subscriber(src, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        mode = self.mode
        if mode == "stop":
            return
        payload = sample.payload.to_bytes()
        self._pub.put(payload if mode == "pass" else mode(payload))  # type: ignore[operator]
        self.passed += 1


class Rig:
    def __init__(self, router: str, tmp: Path) -> None:
        self.router = router
        self.tmp = tmp
        self.procs: list[Proc] = []
        self.zs = open_session(Profile(mode="client", connect=(router,), multicast=False))
        self.client = Client(self.zs, "rig")
        self.status, self.position = Watch(), Watch()
        self.topics: dict[str, Watch] = {}
        self.client.subscribe_telemetry(VID, "status", self._telemetry)
        self.client.subscribe_telemetry(VID, "position", self._telemetry)
        self.autopilot = ""

    def _telemetry(self, _v: str, _t: str, sample: Telemetry) -> None:
        if isinstance(sample, Status):
            self.status.add(sample)
        elif isinstance(sample, Position):
            self.position.add(sample)

    def data(self, agent: str, topic: str, kind: type = AgentStatus) -> Watch:
        """A watch of ``uav/1/data/<agent>/<topic>`` (declared before the agent starts)."""
        watch = Watch()

        def on(sample: zenoh.Sample) -> None:
            try:
                watch.add(messages.decode(sample.payload.to_bytes(), kind))
            except DecodeError:
                watch.add(None)

        self.zs.declare_subscriber(keys.data(VID, agent, topic), on)
        self.topics[f"{agent}/{topic}"] = watch
        return watch

    def start(self, *argv: str) -> Proc:
        proc = Proc([*UAV, *argv, "--connect", self.router, "--no-multicast"])
        self.procs.append(proc)
        return proc

    def sim(self, *extra: str) -> Proc:
        sim = self.start("sim", "--base-port", "0", "--speedup", SPEEDUP, "--ekf-delay", "1",
                         "--camera-hz", "10", *extra)  # fmt: skip
        sim.wait_for("^ready", 60)
        line = next(x for x in sim.lines if x.startswith("vehicle "))
        m = re.search(r"tcp:(\S+)", line)
        assert m is not None
        self.autopilot = f"tcp:{m.group(1)}"
        return sim

    def vehicle(self, config: str = "") -> Proc:
        argv = ["vehicle", "--id", VID, "--autopilot", self.autopilot]
        if config:
            path = self.tmp / "vehicle.toml"
            path.write_text(config)
            argv += ["--config", str(path)]
        proc = self.start(*argv)
        proc.wait_for("ready", 30)
        return proc

    def link_up(self, start: int = 0) -> Status:
        """The first status from ``status.items[start]`` on saying the autopilot link is up."""
        got: Status = self.status.wait(lambda s: s.link == "ok", 30, "link ok", start)
        return got

    def relay(self, dst: str) -> Relay:
        return Relay(self.zs, keys.camera(VID, "rgb"), dst)

    def landed(self, timeout_s: float) -> Position:
        """Waits for a status from now on saying the vehicle is on the ground, disarmed;
        returns the position it reported then."""
        start = len(self.status.items)
        self.status.wait(lambda s: s.landed and not s.armed, timeout_s, "landed", start)
        return self.position.items[-1]  # type: ignore[no-any-return]

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()
        self.client.close()
        self.zs.close()
