"""Attacks on the secure fleet (a real router process with TLS, logins and access
control; real vehicle agents on `uav sim`). Each asserts that the vehicle state did not
change, and that what is dropped was dropped by the router, not by the vehicle: a
command the vehicle saw would have been acked (queued or rejected) before the barrier's
``get_state`` is done, since zenoh keeps the order of one session's messages and the
vehicle's queue is FIFO."""

from __future__ import annotations

import contextlib
import datetime as dt
import queue
from dataclasses import replace
from pathlib import Path

import msgspec
import pytest
import zenoh
from secure_fleet import Observer, SecureFleet
from support import run_uav

from fabric import certs, keys, messages, signing
from fabric.client import Client
from fabric.credentials import Credentials
from fabric.errors import ConfigError
from fabric.messages import Command, Status
from fabric.session import open_session

pytestmark = pytest.mark.integration
BLOCK = zenoh.CongestionControl.BLOCK


def _command(source: str, cid: str, args: dict[str, object] | None = None) -> bytes:
    return messages.encode(Command(id=cid, source=source, args=args or {}, priority=200))


def _sync(zs: zenoh.Session, vid: str) -> None:
    """A round trip on this session's link: the router has handled everything it sent."""
    replies = list(zs.get(keys.state(vid), timeout=5))
    assert replies, "no state reply: the session's link is not up"


# --- who cannot connect ------------------------------------------------------------------


def _refused(secure: SecureFleet, creds: Credentials, endpoint: str | None = None) -> None:
    with pytest.raises(ConfigError, match="cannot open a zenoh client session"):
        open_session(secure.profile(creds, endpoint)).close()


def test_a_node_without_certificate_cannot_connect(secure: SecureFleet, observer: Observer) -> None:
    before = observer.state("1")
    ca = str(secure.authority.dir / certs.CA_CERT)
    login = secure.creds("operator")
    _refused(secure, Credentials())  # no TLS at all
    _refused(secure, Credentials(ca=ca))  # TLS, no client certificate
    _refused(secure, Credentials(ca=ca, user=login.user, password=login.password))
    _refused(secure, Credentials(), secure.endpoint.replace("tls/", "tcp/"))  # plain tcp
    done = run_uav("ls", "--connect", secure.endpoint, timeout_s=30)
    assert done.returncode == 2
    assert "cannot open a zenoh client session" in done.stderr
    assert observer.state("1") == before


def test_a_wrong_or_missing_password_cannot_connect(
    secure: SecureFleet, observer: Observer
) -> None:
    before = observer.state("1")
    good = secure.creds("operator")
    _refused(secure, replace(good, password="not-the-password"))
    _refused(secure, replace(good, user=None, password=None))
    other = secure.creds("viewer")  # a valid login, but not this certificate's
    with open_session(
        secure.profile(replace(good, user=other.user, password=other.password))
    ) as zs:
        # it connects (both factors are valid) but matches no subject: default deny
        cid = "mixed-1"
        zs.put(keys.cmd("1", "arm"), _command("operator", cid), congestion_control=BLOCK)
        assert not list(zs.get(keys.state("1"), timeout=1))
    observer.barrier("1")
    assert observer.acks_of({cid}) == []
    assert observer.state("1") == before


def test_a_foreign_ca_or_expired_certificate_is_refused(
    secure: SecureFleet, observer: Observer, tmp_path: Path
) -> None:
    before = observer.state("1")
    login = secure.creds("operator")
    foreign = tmp_path / "foreign"
    certs.make_ca(foreign, cn="uav-fabric CA")  # same name, other key
    certs.issue(foreign, tmp_path / "impostor", "operator")
    _refused(secure, replace(login, cert=str(tmp_path / "impostor/cert.pem"),
                             key=str(tmp_path / "impostor/key.pem")))  # fmt: skip
    now = dt.datetime.now(dt.UTC)
    past = certs.Validity(now - dt.timedelta(days=30), now - dt.timedelta(days=1))
    certs.issue(secure.authority.dir, tmp_path / "expired", "operator", validity=past)
    _refused(secure, replace(login, cert=str(tmp_path / "expired/cert.pem"),
                             key=str(tmp_path / "expired/key.pem")))  # fmt: skip
    # a client that trusts a foreign CA refuses the real router too
    _refused(secure, replace(login, ca=str(foreign / certs.CA_CERT)))
    assert observer.state("1") == before


# --- what the router drops ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("agent", "vehicle", "command"),
    [
        ("croprow", "1", "arm"),  # an agent may not arm...
        ("croprow", "1", "disarm"),
        ("croprow", "*", "arm"),  # ...not even the whole fleet
        ("croprow", "2", "takeoff"),  # takeoff arms, so it is not granted by default
        ("ndvi", "1", "spray"),  # ndvi may spray vehicle 2 only
    ],
)
def test_an_agent_command_outside_its_grant_never_reaches_the_vehicle(
    secure: SecureFleet, observer: Observer, agent: str, vehicle: str, command: str
) -> None:
    target = "1" if vehicle == "*" else vehicle
    before = observer.state(target)
    with secure.session(agent) as zs:
        zs.put(keys.cmd(vehicle, command), _command(agent, "attack-1"), congestion_control=BLOCK)
        _sync(zs, target)
    observer.barrier(target)
    assert observer.acks_of({"attack-1"}) == []
    assert observer.state(target) == before


def test_an_agent_granted_command_goes_through(secure: SecureFleet, observer: Observer) -> None:
    """The positive control of the test above: the same path delivers a granted command."""
    with secure.session("croprow") as zs:
        client = secure.client(zs, "croprow")
        assert client.send("1", "get_position").wait(timeout_s=20).status == "done"
        zs.put(keys.cmd("1", "arm"), _command("croprow", "attack-2"), congestion_control=BLOCK)
        ack = client.send("1", "log", {"record": {"note": "after the attack"}}).wait(20)
        assert ack.status == "done", ack
    observer.barrier("1")
    assert observer.acks_of({"attack-2"}) == []


def test_a_viewer_cannot_command(secure: SecureFleet, observer: Observer) -> None:
    before = {v: observer.state(v) for v in ("1", "2")}
    with secure.session("viewer") as zs:
        for i, (vid, name) in enumerate([("1", "takeoff"), ("1", "arm"), ("*", "rtl"),
                                         ("2", "set_mode"), ("2", "get_state")]):  # fmt: skip
            zs.put(keys.cmd(vid, name), _command("operator", f"view-{i}"), congestion_control=BLOCK)
        _sync(zs, "1")
        assert Client(zs, "viewer").states("*", timeout_s=2).keys() == {"1", "2"}  # it can read
    observer.barrier("1")
    observer.barrier("2")
    assert observer.acks_of({f"view-{i}" for i in range(5)}) == []
    assert {v: observer.state(v) for v in ("1", "2")} == before
    done = run_uav("send", "1", "arm", "--timeout", "1", *secure.cli_args("viewer"))
    assert done.returncode == 1
    assert "timeout" in done.stdout + done.stderr
    assert {v: observer.state(v) for v in ("1", "2")} == before


def _flush(zs: zenoh.Session, attacker: str, watcher: zenoh.Session) -> None:
    """After this, whatever ``zs`` sent before has reached ``watcher`` if the router let it
    through: a marker the attacker may publish (a vehicle: its own telemetry) or a state
    query round trip, sent after, and seen by the watcher."""
    if attacker.startswith("vehicle-"):
        vid = attacker.removeprefix("vehicle-")
        seen: queue.SimpleQueue[bool] = queue.SimpleQueue()
        marker = Status(mode=f"MARKER-{attacker}")
        sub = watcher.declare_subscriber(
            keys.telemetry(vid, "status"), lambda s: seen.put(b"MARKER" in s.payload.to_bytes())
        )
        seen.get(timeout=10)  # a sample of the real vehicle: the subscription is in place
        zs.put(keys.telemetry(vid, "status"), messages.encode(marker), congestion_control=BLOCK)
        for _ in range(100):  # the real vehicle's samples (1 Hz) until the marker
            if seen.get(timeout=10):
                break
        else:
            raise AssertionError("the marker never arrived")
        sub.undeclare()
        return
    _sync(zs, "1")
    _sync(watcher, "1")


@pytest.mark.parametrize("attacker", ["vehicle-2", "croprow", "operator", "viewer"])
def test_nobody_but_vehicle_1_publishes_its_telemetry_acks_or_state(
    secure: SecureFleet, observer: Observer, attacker: str
) -> None:
    before = observer.state("1")
    spoofed: queue.SimpleQueue[str] = queue.SimpleQueue()
    fake = Status(mode="SPOOFED", armed=True, link="ok", landed=False)

    live: queue.SimpleQueue[bool] = queue.SimpleQueue()

    def on_sample(sample: zenoh.Sample) -> None:
        live.put(True)
        if b"SPOOF" in sample.payload.to_bytes().upper():
            spoofed.put(str(sample.key_expr))

    with secure.session("operator") as watcher, secure.session(attacker) as zs:
        sub = watcher.declare_subscriber(f"{keys.ROOT}/1/**", on_sample)
        live.get(timeout=10)  # vehicle 1's telemetry arrives: the subscription is in place
        queryable = zs.declare_queryable(keys.state("1"), lambda q: q.reply(
            keys.state("1"), msgspec.json.encode({"vehicle": "1", "spoof": True})))  # fmt: skip
        zs.put(keys.telemetry("1", "status"), messages.encode(fake), congestion_control=BLOCK)
        zs.put(keys.ack("1", "operator"), b'{"id":"spoof","status":"done"}')
        zs.put(keys.data("1", "vehicle", "control"), b'{"state":"spoof"}')
        _flush(zs, attacker, watcher)
        states = [r.ok.payload.to_bytes() for r in watcher.get(keys.state("1"), timeout=2)
                  if r.ok is not None]  # fmt: skip
        queryable.undeclare()
        sub.undeclare()
    assert len(states) == 1  # vehicle 1's own answer only
    assert b"spoof" not in states[0]
    assert spoofed.empty(), spoofed.get()
    assert observer.state("1") == before


def test_a_vehicle_cannot_listen_to_another_vehicles_commands(
    secure: SecureFleet, observer: Observer
) -> None:
    heard: queue.SimpleQueue[tuple[str, str]] = queue.SimpleQueue()

    def on_command(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if payload[:1] == signing.FRAMED:  # the operator signs: the command follows
            payload = signing.unframe(payload)[1]
        cmd = messages.decode(payload, Command)
        heard.put((str(sample.key_expr), cmd.id))

    def hear(cid: str, timeout_s: float) -> set[str]:
        """The keys heard up to and including command ``cid`` (to vehicle 2: allowed)."""
        out: set[str] = set()
        while True:
            key, got = heard.get(timeout=timeout_s)
            out.add(key)
            if got == cid:
                return out

    def probe(attempts: int) -> set[str]:
        """Command vehicle 2 until the eavesdropper hears it (its subscriptions are in)."""
        for _ in range(attempts):
            with contextlib.suppress(queue.Empty):
                return hear(observer.client.send("2", "get_state").command.id, 1.0)
        raise AssertionError("vehicle 2's own commands never reached its subscription")

    with secure.session("vehicle-2") as zs:
        subs = [
            zs.declare_subscriber(k, on_command)
            for k in (
                keys.cmd_subscription("1"),
                "uav/*/cmd/**",
                "uav/**",
                keys.cmd_subscription("2"),
            )
        ]  # the last one is its own: allowed
        assert probe(20) == {keys.cmd("2", "get_state")}
        assert observer.client.send("1", "get_state").wait(20).status == "done"
        fleet = observer.client.send_fleet("get_state", vehicles=["1", "2"]).wait(20)
        assert {v: a.status for v, a in fleet.items() if a} == {"1": "done", "2": "done"}
        heard_keys = probe(1)  # after this, anything the router forwarded has arrived
        for sub in subs:
            sub.undeclare()
    assert heard_keys == {keys.cmd("*", "get_state"), keys.cmd("2", "get_state")}


def test_nobody_fakes_a_vehicle_or_agent_being_online(
    secure: SecureFleet, observer: Observer
) -> None:
    with secure.session("croprow") as zs:
        tokens = [zs.liveliness().declare_token(k) for k in
                  (keys.vehicle_alive("9"), keys.agent_alive("operator"))]  # fmt: skip
        _sync(zs, "1")
        done = run_uav("ls", "--json", *secure.cli_args("viewer"))
        for token in tokens:
            token.undeclare()
    assert done.returncode == 0, done.stderr
    online = msgspec.json.decode(done.stdout)
    assert online["vehicles"] == ["1", "2"]
    assert "operator" not in online["agents"]
