"""Many vehicles in one vehicle-agent process: each flies as if alone, failures stay its own.

Real zenoh sessions, real `uav sim` processes on loopback; waits on events with timeouts.
"""

from __future__ import annotations

import contextlib
import logging
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from support import UAV, Proc, endpoint, free_port, start_sim

from fabric.client import Client
from fabric.messages import Status, Telemetry
from fabric.session import Profile, open_session
from vehicles.agent import member
from vehicles.agent.config import VehicleConfig
from vehicles.agent.swarm import Swarm

pytestmark = pytest.mark.integration


def free_base(span: int) -> int:
    """A port P with P .. P+span-1 all free on loopback (as free_port, for a range)."""
    for _ in range(100):
        base = random.randrange(20000, 60000 - span)
        taken: list[socket.socket] = []
        try:
            for port in range(base, base + span):
                sock = socket.socket()
                taken.append(sock)
                sock.bind(("127.0.0.1", port))
        except OSError:
            continue
        finally:
            for sock in taken:
                sock.close()
        return base
    raise AssertionError("no free port range")


class Links:
    """The latest ``status.link`` of every vehicle, and a wait for a condition on them."""

    def __init__(self, client: Client) -> None:
        self.link: dict[str, str] = {}
        self._changed = threading.Condition()
        client.subscribe_telemetry("*", "status", self._on)  # the client undeclares it

    def _on(self, vid: str, _topic: str, status: Telemetry) -> None:
        if isinstance(status, Status):
            with self._changed:
                self.link[vid] = status.link
                self._changed.notify_all()

    def wait(self, pred: Callable[[dict[str, str]], bool], timeout_s: float = 30.0) -> None:
        with self._changed:
            assert self._changed.wait_for(lambda: pred(self.link), timeout_s), self.link


def fly(client: Client, vid: str, results: dict[str, list[str]]) -> None:
    for name, args in (("arm", {}), ("takeoff", {"alt_m": 3}), ("land", {})):
        ack = client.send(vid, name, args).wait(90)
        results[vid].append(f"{name}:{ack.status}")


def test_five_vehicles_in_one_process_fly_on_when_one_link_dies(router: str) -> None:
    base = free_base(44)  # vehicles 1..5 on base, base+10, ... (and the sims' +2, +3)
    procs: list[Proc] = []
    try:
        sims = [start_sim(2, base)[0], start_sim(1, base + 20)[0], start_sim(2, base + 30)[0]]
        procs += sims
        agent = Proc([*UAV, "vehicle", "--ids", "1-5", "--autopilot", f"tcp:127.0.0.1:{base}+10",
                      "--connect", router, "--no-multicast"])  # fmt: skip
        procs.append(agent)
        agent.wait_for(r"^vehicles 1\.\.5 \(5\) ready")
        ids = ["1", "2", "3", "4", "5"]
        with open_session(Profile(mode="client", connect=(router,), multicast=False)) as zs:
            client = Client(zs, "swarm-test")
            links = Links(client)
            links.wait(lambda ln: all(ln.get(v) == "ok" for v in ids))
            sims[1].kill()  # vehicle 3's autopilot is gone
            links.wait(lambda ln: ln.get("3") == "lost")
            refused = client.send("3", "arm").wait(30)
            assert refused.status == "rejected"
            assert "link" in refused.detail
            flying = ["1", "2", "4", "5"]
            results: dict[str, list[str]] = {v: [] for v in flying}
            threads = [threading.Thread(target=fly, args=(client, v, results)) for v in flying]
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=120)
            assert results == {v: ["arm:done", "takeoff:done", "land:done"] for v in flying}
            assert links.link["3"] == "lost"
            client.close()
        assert agent.popen.poll() is None  # the process lives on, vehicle 3 retrying
        agent.wait_for(r"vehicle 3: autopilot link \S+ dropped")
    finally:
        for proc in reversed(procs):
            proc.stop()


@contextlib.contextmanager
def running(configs: list[VehicleConfig]) -> Iterator[tuple[Swarm, Client]]:
    """A swarm in this process (its loop on a thread) and a client in a second session."""
    port = free_port()
    listen = Profile(mode="peer", listen=(endpoint(port),), multicast=False)
    dial = Profile(mode="peer", connect=(endpoint(port),), multicast=False)
    with open_session(listen) as zs, open_session(dial) as zc:
        many = Swarm(zs, configs)
        loop = threading.Thread(target=many.run, name="swarm")
        loop.start()
        client = Client(zc, "tester")
        try:
            yield many, client
        finally:
            many.stop.set()
            loop.join(30)
            client.close()
        assert not loop.is_alive()


def boom(*_args: object) -> list[object]:
    raise RuntimeError("injected fault")


def replaced(many: Swarm, vid: str, old: object, timeout_s: float = 20.0) -> None:
    """Until ``vid`` runs a new agent whose link is up and whose position is known."""
    deadline = time.monotonic() + timeout_s
    while True:
        new = many.members.get(vid)
        if new not in (None, old) and new.core.model.link_up and new.core.model.position_at:
            return
        assert time.monotonic() < deadline, f"vehicle {vid} was not restarted"
        time.sleep(0.05)


def test_a_vehicle_whose_core_raises_is_restarted_and_the_others_fly_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sim, autopilots = start_sim(3, 0)
    configs = [VehicleConfig(id=str(i + 1), autopilot=ap) for i, ap in enumerate(autopilots)]
    caplog.set_level(logging.WARNING)
    try:
        with running(configs) as (many, client):
            links = Links(client)
            links.wait(lambda ln: all(ln.get(v) == "ok" for v in ("1", "2", "3")))
            two = many.members["2"]
            two.core.tick = boom  # type: ignore[method-assign]  # on the loop thread
            replaced(many, "2", two)
            assert client.send("1", "get_position").wait(30).status == "done"
            three = many.members["3"]
            three.core.handle_command = boom  # type: ignore[method-assign]  # zenoh's thread
            client.send("3", "get_position")  # its core raises: no ack, as from a crash
            replaced(many, "3", three)
            for vid in ("1", "2", "3"):  # 2 and 3 back with fresh cores
                ack = client.send(vid, "get_position").wait(30)
                assert ack.status == "done", (vid, ack.detail)
            arm = client.send("1", "arm").wait(60)
            assert arm.status == "done"
            assert many.failures == {"1": 0, "2": 1, "3": 1}
    finally:
        sim.stop()
    failed = [r.getMessage() for r in caplog.records if "its agent failed" in r.getMessage()]
    assert [m.split(":")[0] for m in failed] == ["vehicle 2", "vehicle 3"]
    assert all("injected fault" in m for m in failed)


def test_log_lines_name_their_vehicle() -> None:
    record = logging.LogRecord("x", logging.WARNING, __file__, 1, "autopilot link lost", (), None)
    tag = member.VehicleTag()
    with member.working_for("7"):
        tag.filter(record)
        tag.filter(record)  # a second handler: still one prefix
    assert record.getMessage() == "vehicle 7: autopilot link lost"
    untagged = logging.LogRecord("x", logging.INFO, __file__, 1, "started", (), None)
    tag.filter(untagged)
    assert untagged.getMessage() == "started"
