"""Fleets and one agent per vehicle, with real processes on loopback.

Two fleets with the same vehicle id, on one router or as peers without one, never see
each other's commands, telemetry or liveliness; a second vehicle agent with an id that is
online is refused; two that meet anyway (two networks joined) both report the conflict;
a vehicle agent given credentials and no router refuses to start.
"""

from __future__ import annotations

import json
import os
import queue
import re
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
import zenoh
from support import ROOT, UAV, Proc, endpoint, free_port, run_uav

from fabric import keys, messages, presence
from fabric.client import AckTimeoutError, Client
from fabric.discovery import Directory, snapshot
from fabric.messages import Ack, Position, Status, Telemetry
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
FLEETS = ("alpha", "bravo")
HOME_LAT = {"alpha": -35.0, "bravo": 10.0}


def start_sim(lat: float) -> tuple[Proc, str]:
    sim = Proc([*UAV, "sim", "--count", "1", "--base-port", "0", "--speedup", "5",
                f"--home={lat},20.0,100"])  # fmt: skip
    sim.wait_for("^ready")
    port = re.search(r"^vehicle 1 sysid 1 tcp:(\S+)", "\n".join(sim.lines), re.M)
    assert port is not None, sim.lines
    return sim, f"tcp:{port.group(1)}"


def vehicle_argv(vid: str, autopilot: str, session_args: list[str]) -> list[str]:
    return [*UAV, "vehicle", "--id", vid, "--autopilot", autopilot, "--no-multicast",
            *session_args]  # fmt: skip


def statuses(zs: zenoh.Session, vid: str) -> queue.SimpleQueue[Status]:
    got: queue.SimpleQueue[Status] = queue.SimpleQueue()

    def on(_v: str, _t: str, s: Telemetry) -> None:
        if isinstance(s, Status):
            got.put(s)

    Client(zs, "watch").subscribe_telemetry(vid, "status", on)
    return got


def wait_status(got: queue.SimpleQueue[Status], pred: object, timeout_s: float = 30) -> Status:
    while True:
        sample = got.get(timeout=timeout_s)
        if pred(sample):  # type: ignore[operator]
            return sample


class Topology:
    """Where the processes meet: a router, or a peer hub (a plain zenoh peer)."""

    def __init__(self, kind: str, stack: ExitStack) -> None:
        self.kind = kind
        self.endpoint = endpoint(free_port())
        if kind == "router":
            router = Proc([*UAV, "router", "--listen", self.endpoint, "--no-multicast"])
            stack.callback(router.stop)
            router.wait_for("listening on")
        else:
            hub = Profile(mode="peer", listen=(self.endpoint,), multicast=False)
            stack.enter_context(open_session(hub))

    def args(self) -> list[str]:
        if self.kind == "router":
            return ["--connect", self.endpoint]
        return ["--mode", "peer", "--connect", self.endpoint]

    def profile(self, fleet: str) -> Profile:
        mode = "client" if self.kind == "router" else "peer"
        return Profile(mode=mode, connect=(self.endpoint,), multicast=False, fleet=fleet)


def _log_markers(path: Path) -> set[str]:
    """The markers of the ``log`` records in a flight log (written before the done ack)."""
    if not path.exists():
        return set()
    lines = [json.loads(line) for line in path.read_text().splitlines() if line]
    return {rec["record"]["marker"] for rec in lines if "marker" in rec["record"]}


@pytest.mark.parametrize("kind", ["router", "peer"])
def test_two_fleets_with_the_same_vehicle_id_never_meet(kind: str, tmp_path: Path) -> None:
    with ExitStack() as stack:
        net = Topology(kind, stack)
        logs = {f: tmp_path / f"flight-{f}.log" for f in FLEETS}
        sessions = {f: stack.enter_context(open_session(net.profile(f))) for f in FLEETS}
        status = {f: statuses(sessions[f], "1") for f in FLEETS}
        vehicles: dict[str, Proc] = {}
        for fleet in FLEETS:
            sim, autopilot = start_sim(HOME_LAT[fleet])
            stack.callback(sim.stop)
            config = tmp_path / f"vehicle-{fleet}.toml"
            # alpha names its fleet in the config file, bravo with --fleet
            config.write_text(f'log_path = "{logs[fleet]}"\n'
                              + ('fleet = "alpha"\n' if fleet == "alpha" else ""))  # fmt: skip
            flag = [] if fleet == "alpha" else ["--fleet", fleet]
            argv = vehicle_argv("1", autopilot, [*net.args(), *flag, "--config", str(config)])
            vehicles[fleet] = Proc(argv)
            stack.callback(vehicles[fleet].stop)
            # bravo's vehicle 1 starts: alpha's was not online in bravo (liveliness, state)
            vehicles[fleet].wait_for(f"vehicle 1 ready in fleet {fleet}")
            wait_status(status[fleet], lambda s: s.link == "ok")
        _check_identity(sessions)
        _check_telemetry(sessions)
        _check_commands(sessions, logs)
        # liveliness, the other way: alpha's vehicle 1 goes, while bravo's stays
        directories = {f: Directory(sessions[f]) for f in FLEETS}
        assert directories["alpha"].wait_for(lambda v, _a: "1" in v, 10)
        vehicles["alpha"].stop()
        assert directories["alpha"].wait_for(lambda v, _a: "1" not in v, 10)
        assert snapshot(sessions["bravo"])[0] == ["1"]
        assert [a.vehicle for a in presence.answers(sessions["bravo"], "1")] == ["1"]
        for directory in directories.values():
            directory.close()


def _check_identity(sessions: dict[str, zenoh.Session]) -> None:
    zids = set()
    for fleet, zs in sessions.items():
        found = presence.answers(zs, "1")
        assert len(found) == 1, found  # its own vehicle agent only
        assert found[0].identity.fleet == fleet
        assert found[0].conflict == ""
        zids.add(found[0].identity.zid)
    assert len(zids) == 2


def _check_telemetry(sessions: dict[str, zenoh.Session]) -> None:
    for fleet, zs in sessions.items():
        got: queue.SimpleQueue[Position] = queue.SimpleQueue()
        sub = Client(zs, "watch").subscribe_telemetry(
            "1",
            "position",
            lambda _v, _t, s, q=got: q.put(s),  # type: ignore[misc]
        )
        lats = [got.get(timeout=10).lat_deg for _ in range(10)]
        sub.undeclare()
        assert all(abs(lat - HOME_LAT[fleet]) < 0.01 for lat in lats), (fleet, lats)


def _check_commands(sessions: dict[str, zenoh.Session], logs: dict[str, Path]) -> None:
    heard: dict[str, list[str]] = {f: [] for f in FLEETS}
    subs = [zs.declare_subscriber(keys.ack("*", "*"), lambda s, f=f: heard[f].append(
        messages.decode(s.payload.to_bytes(), Ack).id)) for f, zs in sessions.items()]  # fmt: skip
    sent: dict[str, list[str]] = {f: [] for f in FLEETS}
    for fleet, zs in sessions.items():
        client = Client(zs, f"operator-{fleet}")
        one = client.send("1", "log", {"record": {"marker": f"to-1-{fleet}"}})
        every = client.send_fleet("log", {"record": {"marker": f"to-all-{fleet}"}}, vehicles=["1"])
        assert one.wait(10).status == "done"
        assert every.wait(10)["1"].status == "done"  # type: ignore[union-attr]
        sent[fleet] += [one.id, every.handles["1"].id]
    for fleet in FLEETS:
        assert _log_markers(logs[fleet]) == {f"to-1-{fleet}", f"to-all-{fleet}"}, fleet
        # this subscriber's callbacks run apart from the client's: its copy of the last
        # ack may come a moment after the client's handle resolved
        deadline = time.monotonic() + 10.0
        while not set(sent[fleet]) <= set(heard[fleet]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert set(heard[fleet]) == set(sent[fleet])  # no ack from the other fleet
    for sub in subs:
        sub.undeclare()


def test_the_default_fleet_sees_no_named_fleet(router: str) -> None:
    """The default fleet has no namespace (a bare zenoh client's keys) and meets nobody
    of fleet alpha: a plain put on uav/1/cmd/... reaches no vehicle of alpha."""
    with ExitStack() as stack:
        sim, autopilot = start_sim(HOME_LAT["alpha"])
        stack.callback(sim.stop)
        vehicle = Proc(vehicle_argv("1", autopilot, ["--connect", router, "--fleet", "alpha"]))
        stack.callback(vehicle.stop)
        vehicle.wait_for("ready in fleet alpha")
        plain = stack.enter_context(open_session(Profile(mode="client", connect=(router,))))
        alpha = stack.enter_context(open_session(Profile(mode="client", connect=(router,),
                                                         fleet="alpha")))  # fmt: skip
        assert presence.answers(alpha, "1")
        assert snapshot(plain) == ([], [])
        assert presence.answers(plain) == []
        with pytest.raises(AckTimeoutError):
            Client(plain, "operator").send("1", "get_position").wait(1.0)
        listing = run_uav("ls", "--json", "--connect", router, "--no-multicast")
        assert json.loads(listing.stdout)["fleet"] == "default"
        assert json.loads(listing.stdout)["vehicles"] == []
        text = run_uav("ls", "--connect", router, "--no-multicast", "--fleet", "alpha").stdout
        assert text.splitlines()[:2] == ["fleet:    alpha", "vehicles: 1"]


def _no_autopilot() -> str:
    """An autopilot endpoint nobody serves: the agent retries the link, the fabric side
    (what these tests look at) runs all the same."""
    return f"tcp:127.0.0.1:{free_port()}"


def test_a_second_vehicle_agent_with_a_live_id_is_refused(router: str) -> None:
    first = Proc(vehicle_argv("1", _no_autopilot(), ["--connect", router]))
    try:
        first.wait_for("vehicle 1 online in fleet default")
        with open_session(Profile(mode="client", connect=(router,))) as zs:
            (running,) = presence.answers(zs, "1")
        second = run_uav(*vehicle_argv("1", _no_autopilot(), ["--connect", router])[3:])
        assert second.returncode == 2
        assert second.stderr.count("\n") == 1, second.stderr
        assert second.stderr.startswith("uav: error: vehicle 1 is already online in fleet default")
        assert f"host {socket.gethostname()} pid {first.popen.pid}" in second.stderr
        assert f"zenoh id {running.identity.zid}" in second.stderr
        assert "ready" not in second.stdout
        # the first one never noticed anything
        with open_session(Profile(mode="client", connect=(router,))) as zs:
            assert [a.conflict for a in presence.answers(zs, "1")] == [""]
    finally:
        first.stop()


@contextmanager
def _router(*extra: str) -> Iterator[str]:
    ep = endpoint(free_port())
    proc = Proc([*UAV, "router", "--listen", ep, "--no-multicast", *extra])
    try:
        proc.wait_for("listening on")
        yield ep
    finally:
        proc.stop()


@pytest.mark.slow
def test_two_agents_that_meet_anyway_both_report_the_conflict() -> None:
    """Two networks, each with its vehicle 1 (the start-up check saw nobody), joined by a
    third router: a race the start-up check cannot see. Both publish the conflict on their
    status and log it, `uav ls` shows it, and it ends when one of them goes."""
    with ExitStack() as stack:
        nets = [stack.enter_context(_router()) for _ in range(2)]
        agents = []
        for net in nets:
            agents.append(Proc(vehicle_argv("1", _no_autopilot(),
                                            ["--connect", net, "--fleet", "field"])))  # fmt: skip
            stack.callback(agents[-1].stop)
            agents[-1].wait_for("online in fleet field")
        profiles = [Profile(mode="client", connect=(net,), fleet="field") for net in nets]
        zs = [stack.enter_context(open_session(p)) for p in profiles]
        status = [statuses(s, "1") for s in zs]
        for got in status:  # apart, each is the only one
            assert wait_status(got, lambda s: s.link == "lost").conflict == ""
        watch = Proc([*UAV, "ls", "--watch", "--connect", nets[0], "--no-multicast",
                      "--fleet", "field"])  # fmt: skip
        stack.callback(watch.stop)
        watch.wait_for(r"^\+ vehicle 1$")
        stack.enter_context(_router("--connect", nets[0], "--connect", nets[1]))
        pids = [a.popen.pid for a in agents]
        for i, got in enumerate(status):
            other = pids[1 - i]
            seen = wait_status(got, lambda s, o=other: f"pid {o} " in s.conflict)
            assert seen.conflict.startswith("vehicle 1 is also run by host ")
            agents[i].wait_for(r"WARNING .*vehicle 1 is also run by .* two vehicle agents")
        listing = run_uav("ls", "--connect", nets[0], "--no-multicast", "--fleet", "field")
        assert "conflict: vehicle 1: " in listing.stdout, listing.stdout
        as_json = run_uav("ls", "--json", "--connect", nets[1], "--no-multicast",
                          "--fleet", "field")  # fmt: skip
        assert set(json.loads(as_json.stdout)["conflicts"]) == {"1"}
        watch.wait_for(r"^! vehicle 1 conflict: vehicle 1 is also run by host ")
        agents[1].stop()
        assert wait_status(status[0], lambda s: s.conflict == "").link == "lost"
        agents[0].wait_for(r"vehicle 1: the other vehicle agent is gone")
        watch.wait_for(r"^! vehicle 1 conflict ended$")


def _environment(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("UAV_")}
    return {**env, "PYTHONUNBUFFERED": "1", **extra}


@pytest.mark.parametrize("by", ["flag", "env"])
def test_a_vehicle_agent_with_credentials_and_no_router_refuses_to_start(
    by: str, tmp_path: Path
) -> None:
    creds = tmp_path / "vehicle-1"
    creds.mkdir()
    (creds / "login").write_text("vehicle-1:s3cret\n")
    argv = vehicle_argv("1", _no_autopilot(), ["--credentials", str(creds)] if by == "flag" else [])
    env = _environment(**({"UAV_CREDENTIALS": str(creds)} if by == "env" else {}))
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=ROOT, env=env,
                          check=False)  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1, done.stderr
    assert "credentials given (user vehicle-1) but no router to connect to" in done.stderr
    assert "refusing to fall back to an unauthenticated peer session" in done.stderr
    assert "ready" not in done.stdout
