"""Real zenoh sessions and real processes on loopback: router mode and peer to peer."""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Iterator

import pytest
import zenoh
from responder import make_responder
from support import UAV, Proc, endpoint, free_port, run_uav

from fabric import discovery, keys, messages
from fabric.client import AckTimeoutError, Client
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration


def client_profile(ep: str) -> Profile:
    return Profile(mode="client", connect=(ep,), multicast=False)


@pytest.fixture
def responder(router: str) -> Iterator[Proc]:
    proc = Proc(
        [
            *UAV[:1],
            "tests/responder.py",
            "--connect",
            router,
            "--no-multicast",
            "--id",
            "1",
            "--id",
            "2",
        ]
    )
    try:
        proc.wait_for("responder ready")
        yield proc
    finally:
        proc.stop()


def _collect(session: zenoh.Session, key: str) -> queue.SimpleQueue[str]:
    got: queue.SimpleQueue[str] = queue.SimpleQueue()
    session.declare_subscriber(key, lambda s: got.put(str(s.key_expr)))
    return got


def _fleet_put_reaches_both(a: zenoh.Session, b: zenoh.Session, sender: zenoh.Session) -> None:
    got_a = _collect(a, keys.cmd_subscription("1"))
    got_b = _collect(b, keys.cmd_subscription("2"))
    directory = discovery.Directory(sender)
    tokens = [discovery.declare_vehicle(a, "1"), discovery.declare_vehicle(b, "2")]
    # the vehicles' subscriptions are declared before their tokens: once both tokens
    # are visible to the sender, its put is routed to both subscribers
    assert directory.wait_for(lambda v, _a: {"1", "2"} <= v, 10)
    sender.put(keys.cmd(keys.ALL, "rtl"), messages.encode(messages.Command(id="f")))
    assert got_a.get(timeout=10) == "uav/*/cmd/rtl"
    assert got_b.get(timeout=10) == "uav/*/cmd/rtl"
    for token in tokens:
        token.undeclare()
    directory.close()


def test_fleet_put_through_router(router: str) -> None:
    with (
        open_session(client_profile(router)) as a,
        open_session(client_profile(router)) as b,
        open_session(client_profile(router)) as agent,
    ):
        _fleet_put_reaches_both(a, b, agent)


def test_fleet_put_peer_to_peer() -> None:
    ep = endpoint(free_port())
    listener = Profile(mode="peer", listen=(ep,), multicast=False)
    dialer = Profile(mode="peer", connect=(ep,), multicast=False)
    with open_session(listener) as a, open_session(dialer) as b, open_session(dialer) as agent:
        _fleet_put_reaches_both(a, b, agent)


def test_liveliness_appears_and_disappears(router: str) -> None:
    changes: queue.SimpleQueue[tuple[str, str, bool]] = queue.SimpleQueue()
    with (
        open_session(client_profile(router)) as watcher,
        open_session(client_profile(router)) as agent,
    ):
        directory = discovery.Directory(watcher, lambda *c: changes.put(c))
        proc = Proc(
            [*UAV[:1], "tests/responder.py", "--connect", router, "--no-multicast", "--id", "7"]
        )
        try:
            assert directory.wait_for(lambda v, _a: "7" in v, 15)
            proc.kill()  # no goodbye: the token must vanish by lease expiry
            assert directory.wait_for(lambda v, _a: "7" not in v, 10)
        finally:
            proc.stop()
        token = discovery.declare_agent(agent, "ndvi")
        assert directory.wait_for(lambda _v, a: "ndvi" in a, 10)
        token.undeclare()
        assert directory.wait_for(lambda _v, a: "ndvi" not in a, 10)
        directory.close()
    seen = []
    while not changes.empty():
        seen.append(changes.get())
    assert seen == [
        ("vehicle", "7", True),
        ("vehicle", "7", False),
        ("agent", "ndvi", True),
        ("agent", "ndvi", False),
    ]


def test_client_api_against_in_process_vehicle(router: str) -> None:
    with open_session(client_profile(router)) as vs, open_session(client_profile(router)) as cs:
        ep = make_responder(vs, "3")
        client = Client(cs, "croprow", priority=5)
        directory = discovery.Directory(cs)
        assert directory.wait_for(lambda v, _a: "3" in v, 10)  # the token has propagated
        directory.close()
        assert client.vehicles(timeout_s=2) == ["3"]
        handle = client.send("3", "takeOff", {"z": 2})
        ack = handle.wait(10)
        assert ack.status == "done"
        assert ack.result == {"name": "takeoff", "args": {"alt_m": 2}}
        assert [a.status for a in handle.acks] == ["executing", "done"]
        assert client.state("3").vehicle == "3"
        with pytest.raises(AckTimeoutError):
            client.send("99", "arm").wait(0.5)
        got = threading.Event()
        client.subscribe_telemetry("3", "position", lambda *_s: got.set())
        for _ in range(100):  # a telemetry stream: the subscription propagates meanwhile
            ep.publish_telemetry("position", messages.Position(alt_rel_m=1.0))
            if got.wait(0.1):
                break
        assert got.is_set()
        client.close()
        ep.close()


def test_uav_ls_and_send(router: str, responder: Proc) -> None:
    conn = ["--connect", router, "--no-multicast"]
    ls = run_uav("ls", "--json", *conn)
    assert json.loads(ls.stdout) == {
        "fleet": "default",
        "vehicles": ["1", "2"],
        "agents": [],
        "conflicts": {},
        "states": {},
    }

    done = run_uav("send", "1", "takeoff", "alt_m=10", "--json", *conn)
    assert done.returncode == 0, done.stderr
    line = json.loads(done.stdout)
    assert (line["status"], line["result"]["args"]) == ("done", {"alt_m": 10})

    rejected = run_uav("send", "2", "arm", "reject=true", *conn)
    assert rejected.returncode == 1
    assert "rejected" in rejected.stderr

    fleet = run_uav("send", "*", "rtl", "--json", *conn)
    assert fleet.returncode == 0, fleet.stderr
    assert sorted(json.loads(x)["vehicle"] for x in fleet.stdout.splitlines()) == ["1", "2"]

    offline = run_uav("send", "9", "arm", "--timeout", "0.5", *conn)
    assert offline.returncode == 3
    assert offline.stderr == "uav: error: vehicle 9 is not online (online: 1, 2)\n"

    tele = run_uav("telemetry", "1", "--topic", "position", "--count", "2", "--json", *conn)
    assert tele.returncode == 0, tele.stderr
    samples = [json.loads(x) for x in tele.stdout.splitlines()]
    assert [s["topic"] for s in samples] == ["position", "position"]
    assert samples[1]["time_boot_s"] > samples[0]["time_boot_s"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["send", "Bad", "arm"], "invalid vehicle id"),
        (["send", "1", "Not A Command"], "invalid command name"),
        (["send", "1", "takeoff", "alt_m"], "not key=value"),
        (["telemetry", "1", "--topic", "speed"], "unknown telemetry topic"),
        (["ls", "--mode", "client"], "needs --connect"),
    ],
)
def test_cli_errors_are_one_line(argv: list[str], message: str) -> None:
    result = run_uav(*argv, "--no-multicast")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1
    assert message in result.stderr


def test_router_logs_sessions(router: str) -> None:
    # the fixture's process is not reachable here; run a second router to read its log
    ep = endpoint(free_port())
    proc = Proc([*UAV, "router", "--listen", ep, "--no-multicast"])
    try:
        proc.wait_for("listening on")
        run_uav("ls", "--connect", ep, "--no-multicast")
        proc.wait_for(r"session opened: client")
        proc.wait_for(r"session closed: client")
    finally:
        assert proc.stop() == 0
