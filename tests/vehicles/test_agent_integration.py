"""Multi-SITL integration: `uav sim`, a router and vehicle agents as real processes."""

from __future__ import annotations

import json
import queue
import random
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from support import UAV, Proc, free_port, start_sim

from fabric import keys, messages
from fabric.client import Client
from fabric.discovery import declare_agent
from fabric.messages import Ack, Command, Status, Telemetry
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
BLOCK = zenoh.CongestionControl.BLOCK


def start_vehicle(vid: str, autopilot: str, router: str, config: Path | None = None) -> Proc:
    argv = [*UAV, "vehicle", "--id", vid, "--autopilot", autopilot, "--connect", router,
            "--no-multicast"]  # fmt: skip
    if config is not None:
        argv += ["--config", str(config)]
    proc = Proc(argv)
    proc.wait_for("ready")
    with open_session(profile(router)) as zs:  # "ready" is before the autopilot link is up
        wait_status(Client(zs, "fixture"), vid, lambda s: s.link == "ok", 30)
    return proc


class Fleet:
    def __init__(self, router: str, count: int, config: Path | None = None) -> None:
        self.router = router
        self.procs: list[Proc] = []
        sim, self.autopilots = start_sim(count)
        self.procs.append(sim)
        self.ids = [str(i + 1) for i in range(count)]
        for vid, ap in zip(self.ids, self.autopilots, strict=True):
            self.procs.append(start_vehicle(vid, ap, router, config))

    def stop(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()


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


@pytest.fixture
def fleet3(router: str) -> Iterator[Fleet]:
    fleet = Fleet(router, 3)
    try:
        yield fleet
    finally:
        fleet.stop()


def fly_and_land(client: Client, vid: str, results: dict[str, list[str]]) -> None:
    steps = [("arm", {}), ("takeoff", {"alt_m": 5}), ("move_by", {"forward_m": 3}),
             ("get_position", {}), ("land", {})]  # fmt: skip
    for name, args in steps:
        ack = client.send(vid, name, args).wait(90)
        results[vid].append(f"{name}:{ack.status}:{ack.detail}")
        if name == "get_position":
            results[vid].append(f"north:{(ack.result or {}).get('north_m', 0):.1f}")


def test_two_agents_fly_three_vehicles_then_fleet_rtl(router: str, fleet3: Fleet) -> None:
    with open_session(profile(router)) as za, open_session(profile(router)) as zb:
        agent_a, agent_b = Client(za, "agent-a"), Client(zb, "agent-b")
        assert agent_a.vehicles(timeout_s=2) == ["1", "2", "3"]
        results: dict[str, list[str]] = {v: [] for v in fleet3.ids}
        threads = [threading.Thread(target=fly_and_land, args=(c, v, results))
                   for c, v in ((agent_a, "1"), (agent_b, "2"), (agent_a, "3"))]  # fmt: skip
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
        for vid in fleet3.ids:
            assert results[vid] == [
                "arm:done:",
                "takeoff:done:",
                "move_by:done:",
                "get_position:done:",
                results[vid][4],
                "land:done:",
            ], vid
            assert float(results[vid][4].split(":")[1]) == pytest.approx(3.0, abs=0.5)
        # all three in the air again, then one wildcard RTL brings them home
        handles = [agent_b.send(v, "takeoff", {"alt_m": 4}) for v in fleet3.ids]
        assert [h.wait(90).status for h in handles] == ["done"] * 3
        acks = agent_b.send_fleet("rtl").wait(120)
        assert sorted(acks) == fleet3.ids
        for vid, ack in acks.items():
            assert ack is not None, vid
            assert ack.status == "done", (vid, ack)
            assert ack.result is not None
            assert ack.result["landed"] is True
            assert ack.result["home_error_m"] < 1.0


def test_thesis_json_from_a_raw_zenoh_session(router: str, fleet3: Fleet) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([router]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    acks: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    with zenoh.open(conf) as raw:
        raw.declare_subscriber("uav/2/ack/anonymous", lambda s: acks.put(s.payload.to_bytes()))
        # a query round trip through the router: it has seen our subscription by then
        list(raw.get("uav/2/state", timeout=10))
        for name, body in (("arm", {"command": "arm", "args": {}}),
                           ("set_speed", {"command": "setSpeed", "args": {"groundSpeed": 5}}),
                           ("takeoff", {"command": "takeOff", "args": {"z": 10}})):  # fmt: skip
            raw.put(f"uav/2/cmd/{name}", json.dumps(body))
        terminal = []
        while len(terminal) < 3:
            ack = json.loads(acks.get(timeout=90))  # JSON in, JSON out
            if ack["status"] not in ("queued", "executing"):
                terminal.append(ack)
    assert [(a["command"], a["status"]) for a in terminal] == [
        ("arm", "done"), ("set_speed", "done"), ("takeoff", "done")]  # fmt: skip
    assert terminal[2]["result"]["alt_rel_m"] == pytest.approx(10.0, abs=0.5)


def test_simulator_killed_mid_flight_is_reported_and_recovered(router: str) -> None:
    base = free_port()
    sim, autopilots = start_sim(1, base)
    vehicle = start_vehicle("1", autopilots[0], router)
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "ground")
            assert client.send("1", "takeoff", {"alt_m": 5}).wait(60).status == "done"
            sim.kill()
            wait_status(client, "1", lambda s: s.link == "lost", 10)
            refused = client.send("1", "land").wait(10)
            assert refused.status == "rejected"
            assert "link lost" in refused.detail
            sim, _ = start_sim(1, base)
            wait_status(client, "1", lambda s: s.link == "ok", 20)
            ack = client.send("1", "takeoff", {"alt_m": 3}).wait(60)
            assert ack.status == "done", ack.detail
    finally:
        vehicle.stop()
        sim.stop()


def test_controller_loss_holds_then_rtl(router: str, tmp_path: Path) -> None:
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text("[controller_loss]\nrtl_after_s = 2.0\n")
    fleet = Fleet(router, 1, cfg)
    ctl = Proc([*UAV[:1], "tests/vehicles/controller.py", "--connect", router, "--vehicle", "1",
                "--name", "croprow"])  # fmt: skip
    try:
        ctl.wait_for("controlling", 90)
        with open_session(profile(router)) as zs:
            viewer = Client(zs, "viewer")
            assert wait_status(viewer, "1", lambda s: s.controller == "croprow", 10)
            ctl.kill()
            held = wait_status(viewer, "1", lambda s: s.controller == "vehicle", 10)
            assert held.mode == "GUIDED"
            wait_status(viewer, "1", lambda s: s.mode == "RTL", 15)
            wait_status(viewer, "1", lambda s: s.landed and not s.armed, 90)
    finally:
        ctl.stop()
        fleet.stop()


def test_priority_arbitration(router: str) -> None:
    fleet = Fleet(router, 1)
    try:
        with open_session(profile(router)) as zh, open_session(profile(router)) as zl:
            high, low = Client(zh, "ground", priority=100), Client(zl, "croprow", priority=1)
            token = declare_agent(zl, "croprow")
            assert high.send("1", "takeoff", {"alt_m": 4}).wait(60).status == "done"
            moving = high.send("1", "move_by", {"forward_m": 20})
            refused = low.send("1", "move_by", {"right_m": 1}).wait(10)
            assert refused.status == "rejected"
            assert "held by ground" in refused.detail
            assert low.send("1", "get_position").wait(10).status == "done"  # not motion
            assert moving.wait(60).status == "done"
            token.undeclare()
    finally:
        fleet.stop()


def test_state_query_and_bad_input_counted(router: str) -> None:
    fleet = Fleet(router, 1)
    try:
        with open_session(profile(router)) as zs:
            client = Client(zs, "tester")
            zs.put(keys.cmd("1", "arm"), b"\xc0 not msgpack")  # no source: counted only
            bad = client.send("1", "takeoff", {"alt_m": "high"}).wait(10)
            assert bad.status == "rejected"
            assert "$.args.alt_m" in bad.detail
            unknown = client.send("1", "barrel_roll").wait(10)
            assert unknown.status == "rejected"
            assert "unknown command" in unknown.detail
            state = client.state("1")
            assert state.status.rejected.get("arguments") == 1
            assert state.status.rejected.get("unknown") == 1
            assert state.status.rejected.get("decode") == 1
            assert "takeoff" in state.commands
    finally:
        fleet.stop()


def test_fuzz_through_zenoh_valid_commands_run_in_order_once(router: str, tmp_path: Path) -> None:
    """Garbage interleaved with valid commands, published as fast as zenoh takes them."""
    rng = random.Random(7)
    flight_log = tmp_path / "flight.log"
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(f'log_path = "{flight_log}"\n')
    fleet = Fleet(router, 1, cfg)
    try:
        with open_session(profile(router)) as zs:
            acks: queue.SimpleQueue[Ack] = queue.SimpleQueue()
            zs.declare_subscriber(
                keys.ack("1", "fuzzer"),
                lambda s: acks.put(messages.decode(s.payload.to_bytes(), Ack)),
            )
            list(zs.get(keys.state("1"), timeout=10))  # our subscription is routed by now
            garbage = [
                bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))),
                b'{"source": "fuzzer", "id": "g-json", "args": {',  # truncated JSON
                messages.encode({"source": "fuzzer", "id": "g-type", "args": {"alt_m": "x"}}),
                messages.encode({"source": "fuzzer", "id": "g-range", "args": {"alt_m": 1e9}}),
                messages.encode({"source": "fuzzer", "id": "g-field", "bogus": 1}),
                messages.encode({"source": "fuzzer", "id": "g-big", "args": {"p": "x" * 70_000}}),
            ]
            expected_rejects = {"g-type", "g-range", "g-field"}
            valid = []
            for i in range(40):
                cmd = Command(id=f"v{i}", source="fuzzer", args={"record": {"n": i}})
                zs.put(keys.cmd("1", "log"), messages.encode(cmd), congestion_control=BLOCK)
                valid.append(f"v{i}")
                name = rng.choice(["takeoff", "log", "nope", "ARM"])  # ARM: no such key
                zs.put(f"uav/1/cmd/{name}", rng.choice(garbage), congestion_control=BLOCK)
                unknown = Command(id=f"u{i}", source="fuzzer")
                zs.put(
                    keys.cmd("1", "teleport"), messages.encode(unknown), congestion_control=BLOCK
                )
            seen: dict[str, list[str]] = {}
            done_order: list[str] = []
            deadline = 60.0
            unknown_ids = {f"u{i}" for i in range(40)}
            while len(done_order) < len(valid) or not unknown_ids <= seen.keys():
                ack = acks.get(timeout=deadline)
                seen.setdefault(ack.id, []).append(ack.status)
                if ack.id.startswith("v") and ack.status == "done":
                    done_order.append(ack.id)
            assert done_order == valid  # in order, each once
            for i in range(40):
                assert seen[f"v{i}"] == ["done"]  # each ends in the turn it arrives
            client = Client(zs, "checker")
            state = client.state("1")  # alive and answering
            assert state.status.rejected.get("unknown", 0) >= 1
        rejected = {i for i, st in seen.items() if set(st) == {"rejected"}}
        assert {f"u{i}" for i in range(40)} <= rejected
        assert rejected & expected_rejects  # some garbage carried a readable source
        logged = [json.loads(line)["record"]["n"] for line in flight_log.read_text().splitlines()]
        assert logged == list(range(40))
    finally:
        fleet.stop()
