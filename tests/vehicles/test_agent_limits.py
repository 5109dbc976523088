"""The vehicle agent's safety limits with real processes (`uav router`, `uav sim`, `uav
vehicle`, agents): the fence against a velocity stream, controller loss after the lease
(with the probe's attack on the failsafe's own ids), and floods of invented sources and
of large log records that leave the controller and the telemetry on time, and the
vehicle agent's memory and disk bounded."""

from __future__ import annotations

import itertools
import math
import queue
import re
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from support import UAV, Proc

from fabric import keys, messages
from fabric.client import Client, CommandHandle
from fabric.discovery import declare_agent
from fabric.messages import Ack, Command, Position, Status, Telemetry
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
BLOCK = zenoh.CongestionControl.BLOCK
SPEEDUP = "5"


def profile(router: str) -> Profile:
    return Profile(mode="client", connect=(router,), multicast=False)


def wait_status(
    client: Client, vid: str, pred: Callable[[Status], bool], timeout_s: float
) -> Status:
    """The first `status` sample of ``vid`` that satisfies ``pred``."""
    got: queue.SimpleQueue[Status] = queue.SimpleQueue()

    def on(_v: str, _t: str, s: Telemetry) -> None:
        if isinstance(s, Status) and pred(s):
            got.put(s)

    sub = client.subscribe_telemetry(vid, "status", on)
    try:
        return got.get(timeout=timeout_s)
    finally:
        sub.undeclare()


class Fleet:
    """`uav sim` and one `uav vehicle` with ``config``, its autopilot link up."""

    def __init__(self, router: str, config: Path) -> None:
        self.procs = [Proc([*UAV, "sim", "--count", "1", "--base-port", "0",
                            "--speedup", SPEEDUP])]  # fmt: skip
        self.procs[0].wait_for("^ready")
        port = re.search(r"tcp:(\S+)", next(ln for ln in self.procs[0].lines
                                            if ln.startswith("vehicle ")))  # fmt: skip
        assert port is not None
        self.vehicle = Proc([*UAV, "vehicle", "--id", "1", "--autopilot",
                             f"tcp:{port.group(1)}", "--connect", router, "--no-multicast",
                             "--config", str(config)])  # fmt: skip
        self.procs.append(self.vehicle)
        self.vehicle.wait_for("ready")
        with open_session(profile(router)) as zs:
            wait_status(Client(zs, "fixture"), "1", lambda s: s.link == "ok", 30)

    def stop(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


class Track:
    """Every position and status sample of vehicle 1, as they come."""

    def __init__(self, client: Client) -> None:
        self.positions: list[Position] = []
        self.statuses: list[Status] = []
        self._subs = [client.subscribe_telemetry("1", "position", self._on),
                      client.subscribe_telemetry("1", "status", self._on)]  # fmt: skip

    def _on(self, _vid: str, _topic: str, sample: Telemetry) -> None:
        if isinstance(sample, Position):
            self.positions.append(sample)
        elif isinstance(sample, Status):
            self.statuses.append(sample)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


@pytest.fixture
def fenced(router: str, tmp_path: Path) -> Iterator[Fleet]:
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text("[safety]\nceiling_m = 20.0\nradius_m = 50.0\n")
    fleet = Fleet(router, cfg)
    try:
        yield fleet
    finally:
        fleet.stop()


def test_a_velocity_stream_is_stopped_at_the_fence_and_the_copter_returns(
    router: str, fenced: Fleet
) -> None:
    """North 7 m/s climbing 3 m/s for 12 s under a 20 m ceiling and a 50 m radius: before,
    100 m up and 267 m out; now a breach, brake and hold, then RTL and home."""
    with open_session(profile(router)) as zs:
        agent = Client(zs, "croprow")
        track = Track(agent)
        assert agent.send("1", "takeoff", {"alt_m": 5}).wait(60).status == "done"
        handles = []
        breach = threading.Event()
        for _ in range(12 * 2):  # 12 s of the simulator's time (speedup 5), at 10 Hz
            handles.append(agent.send("1", "set_velocity", {"north_m_s": 7, "down_m_s": -3}))
            breach.wait(0.1)  # paced, and never past the simulator's velocity timeout
        outcomes = [h.wait(30) for h in handles]
        assert any(a.status == "failed" and a.detail.startswith("fence breach: altitude")
                   for a in outcomes), [(a.status, a.detail) for a in outcomes]  # fmt: skip
        assert any("held by vehicle" in a.detail for a in outcomes if a.status == "rejected")
        wait_status(agent, "1", lambda s: s.mode == "RTL", 30)
        landed = wait_status(agent, "1", lambda s: s.landed and not s.armed, 90)
        assert landed.mode in ("RTL", "LAND")
        top = max(p.alt_rel_m for p in track.positions)
        out = max(math.hypot(p.north_m, p.east_m) for p in track.positions)
        assert top < 30.0, top  # the simulator runs 5x: its braking distance is 5x too
        assert out < 60.0, out
        last = track.positions[-1]
        assert math.hypot(last.north_m, last.east_m) < 2.0  # home
        track.close()


def test_a_controller_killed_after_its_lease_is_followed_by_hold_then_rtl(
    router: str, tmp_path: Path
) -> None:
    """Killed 5 s after its last set_position finished, its lease long over: still a
    controller loss. Before it dies, the probe's attack on the failsafe: the next ids of
    the vehicle's own hold and RTL, sent as source `vehicle`."""
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text("[controller_loss]\nrtl_after_s = 2.0\n")
    fleet = Fleet(router, cfg)
    ctl = Proc([*UAV[:1], "tests/vehicles/controller.py", "--connect", router, "--vehicle", "1",
                "--name", "croprow", "--idle"])  # fmt: skip
    try:
        ctl.wait_for("set_position done", 120)
        with open_session(profile(router)) as zs:
            viewer = Client(zs, "viewer")
            # the lease (3 s) lapsed: nobody holds motion control, croprow still commands
            wait_status(viewer, "1", lambda s: s.controller == "" and s.mode == "GUIDED", 15)
            for k in range(1, 201):
                for name in ("hold", "rtl"):
                    claim = Command(id=f"{name}-{k}", source="vehicle")
                    zs.put(keys.cmd("1", "get_position"), messages.encode(claim),
                           congestion_control=BLOCK)  # fmt: skip
            counted = wait_status(viewer, "1", lambda s: s.rejected.get("reserved", 0) >= 400, 15)
            assert counted.rejected["reserved"] == 400
            ctl.kill()
            held = wait_status(viewer, "1", lambda s: s.controller == "vehicle", 15)
            assert held.mode == "GUIDED"
            wait_status(viewer, "1", lambda s: s.mode == "RTL", 20)
            wait_status(viewer, "1", lambda s: s.landed and not s.armed, 90)
    finally:
        ctl.stop()
        fleet.stop()


def _flood_sources(zs: zenoh.Session, count: int) -> None:
    key = keys.cmd("1", "get_position")
    for i in range(count):
        zs.put(key, messages.encode(Command(id="x", source=f"s{i}")), congestion_control=BLOCK)


def _flood_logs(logger: Client, count: int) -> list[CommandHandle]:
    pad = "x" * 60_000
    return [logger.send("1", "log", {"record": {"n": i, "pad": pad}}) for i in range(count)]


class Operator(threading.Thread):
    """The controlling source, commanding all along: every ack is kept."""

    def __init__(self, client: Client) -> None:
        super().__init__(daemon=True)
        self.client = client
        self.acks: list[Ack] = []
        self.stop = threading.Event()

    def run(self) -> None:
        step = 0
        while not self.stop.is_set():
            name, args = ("get_position", {}) if step % 2 else ("set_yaw", {"heading_deg": 0})
            self.acks.append(self.client.send("1", name, args).wait(30))
            step += 1
            self.stop.wait(0.05)


def test_floods_leave_the_controller_and_telemetry_on_time_and_memory_and_disk_bounded(
    router: str, tmp_path: Path
) -> None:
    """10,000 get_position under 10,000 invented names, then 2,000 log records of 60 kB
    from one (known) source, while the controlling source commands all along."""
    flight_log = tmp_path / "flight.log"
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(f'log_path = "{flight_log}"\nlog_max_bytes = 1048576\nlog_keep = 2\n')
    fleet = Fleet(router, cfg)
    vehicle = fleet.vehicle.popen.pid
    commanding: Operator | None = None
    try:
        with open_session(profile(router)) as zs, open_session(profile(router)) as zf:
            operator = Client(zs, "croprow")  # the controlling source
            token = declare_agent(zs, "croprow")
            assert operator.send("1", "takeoff", {"alt_m": 4}).wait(60).status == "done"
            logger = Client(zf, "logger")  # known to the vehicle before the floods
            assert logger.send("1", "log", {"record": {"start": 1}}).wait(10).status == "done"
            track = Track(operator)
            before = rss_mib(vehicle)
            commanding = Operator(operator)
            commanding.start()
            _flood_sources(zf, 10_000)
            flooded = wait_status(
                operator, "1", lambda s: s.rejected.get("new_sources", 0) >= 9_000, 60
            )
            after_sources = rss_mib(vehicle)
            records = _flood_logs(logger, 2_000)
            outcomes = [h.wait(60).status for h in records]
            after_logs = rss_mib(vehicle)
            commanding.stop.set()
            commanding.join(60)
            token.undeclare()
            track.close()
    finally:
        if commanding is not None:
            commanding.stop.set()
            commanding.join(60)
        fleet.stop()
    stamps = [p.stamp_s for p in track.positions]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert len(stamps) >= 10  # at 10 Hz, through both floods (about 2 s or more)
    assert max(gaps) < 1.0, max(gaps)  # stamped by the vehicle agent: it kept publishing
    assert all(s.link == "ok" for s in track.statuses)  # no false autopilot link loss
    assert len(commanding.acks) >= 3  # it commanded through both floods
    assert {a.status for a in commanding.acks} == {"done"}, commanding.acks
    assert flooded.rejected.get("unanswered", 0) > 7_000  # no storm of acks back
    assert set(outcomes) <= {"done", "failed"}  # failed: "the flight log is behind"
    assert after_sources - before < 30.0, (before, after_sources)
    assert after_logs - before < 80.0, (before, after_logs)
    files = [flight_log, *(flight_log.with_name(f"flight.log.{i}") for i in (1, 2))]
    disk = sum(f.stat().st_size for f in files if f.exists())
    assert disk <= 3 * 1048576 + 128 * 1024, disk
    assert not flight_log.with_name("flight.log.3").exists()
