"""Signed commands with real processes: a router, `uav sim` and a vehicle agent whose
``[authority]`` trusts a ground station (``operator``) and a vision agent (``croprow-1``),
and still takes unsigned commands from anyone else (the open setup's thesis clients)."""

from __future__ import annotations

import queue
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from support import UAV, Proc

from fabric import keys, messages, signing
from fabric.client import AckTimeoutError, Client
from fabric.discovery import declare_agent
from fabric.messages import Ack, Command, Status, Telemetry
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
BLOCK = zenoh.CongestionControl.BLOCK
OPERATOR_KEY, VISION_KEY = signing.new_key(), signing.new_key()

CONFIG = """
id = "1"
arm_wait_s = 30.0
log_path = "{log}"
[controller_loss]
rtl_after_s = 1.0
grace_s = 0.0  # the failsafe itself is under test: a loss counts at once
[authority]
anonymous = true
[authority.sources.operator]
key_file = "operator.key"
gcs = true
[authority.sources.croprow-1]
key_file = "croprow-1.key"
priority_max = 20
"""


class Rig:
    def __init__(self, router: str, log: Path) -> None:
        self.router = router
        self.log = log
        self.profile = Profile(mode="client", connect=(router,), multicast=False)

    def client(self, zs: zenoh.Session, source: str, key: bytes | None = None,
               **kw: object) -> Client:  # fmt: skip
        signer = signing.Signer(source, key) if key is not None else None
        return Client(zs, source, signer=signer, **kw)  # type: ignore[arg-type]

    def state(self, zs: zenoh.Session) -> Status:
        return Client(zs, "observer").state("1", timeout_s=10).status


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    base = tmp_path_factory.mktemp("signed")
    signing.write_key(base / "operator.key", OPERATOR_KEY)
    signing.write_key(base / "croprow-1.key", VISION_KEY)
    log = base / "flight.log"
    (base / "vehicle-1.toml").write_text(CONFIG.replace("{log}", str(log)))
    from support import endpoint, free_port

    router = endpoint(free_port())
    procs = [Proc([*UAV, "router", "--listen", router, "--no-multicast"])]
    try:
        procs[0].wait_for("listening on")
        procs.append(Proc([*UAV, "sim", "--count", "1", "--base-port", "0", "--speedup", "5"]))
        procs[1].wait_for("^ready")
        autopilot = re.search(r"tcp:\S+", "\n".join(procs[1].lines)).group(0)  # type: ignore[union-attr]
        config = str(base / "vehicle-1.toml")
        procs.append(Proc([*UAV, "vehicle", "--config", config, "--autopilot", autopilot,
                           "--connect", router, "--no-multicast"]))  # fmt: skip
        procs[2].wait_for("vehicle 1 ready")
        r = Rig(router, log)
        with open_session(r.profile) as zs:
            wait_status(Client(zs, "observer"), lambda s: s.link == "ok", 30)
        yield r
    finally:
        for proc in reversed(procs):
            proc.stop()


def wait_status(client: Client, pred: Callable[[Status], bool], timeout_s: float) -> Status:
    got: queue.SimpleQueue[Status] = queue.SimpleQueue()

    def on(_v: str, _t: str, s: Telemetry) -> None:
        if isinstance(s, Status) and pred(s):
            got.put(s)

    sub = client.subscribe_telemetry("1", "status", on)
    try:
        return got.get(timeout=timeout_s)
    finally:
        sub.undeclare()


def raw_acks(zs: zenoh.Session, source: str) -> tuple[queue.SimpleQueue[Ack], object]:
    acks: queue.SimpleQueue[Ack] = queue.SimpleQueue()
    sub = zs.declare_subscriber(
        keys.ack("1", source), lambda s: acks.put(messages.decode(s.payload.to_bytes(), Ack))
    )
    return acks, sub


def test_an_unsigned_command_claiming_the_ground_station_is_rejected(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        ack = rig.client(zs, "operator").send("1", "arm").wait(20)
        assert ack.status == "rejected"
        assert "source 'operator' is reserved" in ack.detail
        # the thesis' unsigned clients still fly the open setup under their own names
        assert rig.client(zs, "thesis").send("1", "get_state").wait(20).status == "done"


def test_a_forged_signature_is_rejected_and_its_unsigned_refusal_ignored(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        acks, sub = raw_acks(zs, "croprow-1")
        forger = rig.client(zs, "croprow-1", signing.new_key())  # not croprow-1's secret
        with pytest.raises(AckTimeoutError):
            forger.send("1", "log", {"record": {"note": "forged"}}).wait(3)
        ack = acks.get(timeout=10)
        assert ack.status == "rejected"
        assert ack.detail == "the signature of 'croprow-1' does not verify"
        # the vehicle could not sign a refusal for it (the client, unanswered, sent it again
        # meanwhile: each refusal ignored the same way)
        assert forger.forged_acks >= 1
        assert rig.state(zs).rejected.get("signature", 0) >= 1
        sub.undeclare()  # type: ignore[attr-defined]
    assert not rig.log.exists() or "forged" not in rig.log.read_text()


def test_a_replayed_signed_command_is_rejected_and_runs_once(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        acks, sub = raw_acks(zs, "operator")
        before = rig.state(zs).rejected.get("replay", 0)
        cmd = Command(id="replay-1", source="operator", args={"record": {"note": "once"}})
        payload = messages.encode(cmd)
        key = keys.cmd("1", "log")
        attachment = signing.Signer("operator", OPERATOR_KEY).sign(key, payload, time.time())
        zs.put(key, payload, attachment=attachment, congestion_control=BLOCK)
        while (first := acks.get(timeout=10)).status != "done":
            assert not first.terminal, first
        zs.put(key, payload, attachment=attachment, congestion_control=BLOCK)  # the replay
        barrier = rig.client(zs, "operator", OPERATOR_KEY).send("1", "get_state").wait(20)
        assert barrier.status == "done"
        assert rig.state(zs).rejected.get("replay", 0) == before + 1
        sub.undeclare()  # type: ignore[attr-defined]
    assert rig.log.read_text().count('"once"') == 1


def test_a_priority_above_the_source_cap_is_rejected(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        vision = rig.client(zs, "croprow-1", VISION_KEY, priority=50)
        ack = vision.send("1", "get_state").wait(20)
        assert ack.status == "rejected"
        assert ack.detail == "priority 50 is above the cap of source 'croprow-1' (20)"
        assert vision.forged_acks == 0  # its refusal came signed: it could check it
        assert vision.send("1", "get_state", priority=20).wait(20).status == "done"


def test_a_forged_ack_is_ignored_by_the_client(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        operator = rig.client(zs, "operator", OPERATOR_KEY)
        handle = operator.send("9", "rtl", id="op-forged-1")  # vehicle 9 does not exist
        forged = Ack(id="op-forged-1", command="rtl", status="done", vehicle="9",
                     source="operator", detail="trust me")  # fmt: skip
        zs.put(keys.ack("9", "operator"), messages.encode(forged), congestion_control=BLOCK)
        with pytest.raises(AckTimeoutError):
            handle.wait(3)
        assert operator.forged_acks == 1
        assert operator.send("1", "get_state").wait(20).status == "done"  # genuine ones pass


def test_an_unauthenticated_source_cannot_cancel_the_failsafe_rtl(rig: Rig) -> None:
    with open_session(rig.profile) as zs:
        token = declare_agent(zs, "croprow-1")
        vision = rig.client(zs, "croprow-1", VISION_KEY, priority=10)
        observer = Client(zs, "observer")
        assert vision.send("1", "takeoff", {"alt_m": 6}).wait(60).status == "done"
        moving = vision.send("1", "move_by", {"forward_m": 30})
        wait_status(observer, lambda s: s.controller == "croprow-1", 10)
        token.undeclare()  # the controller is gone: hold, then RTL after 1 s
        assert moving.wait(20).status == "failed"
        wait_status(observer, lambda s: s.mode == "RTL", 30)
        for source in ("intruder", "operator"):  # unsigned, at the top priority
            ack = rig.client(zs, source, priority=255).send("1", "move_by", {"right_m": 5})
            assert ack.wait(20).status == "rejected"
        assert rig.state(zs).mode == "RTL"
        pilot = rig.client(zs, "operator", OPERATOR_KEY, priority=100)
        takeover = pilot.send("1", "move_by", {"right_m": 2}).wait(60)
        assert takeover.status == "done", takeover  # the authenticated ground station can
        assert pilot.send("1", "land").wait(90).status == "done"


def test_signing_works_in_peer_mode_without_a_router(tmp_path: Path, rig: Rig) -> None:
    """The same vehicle config, the agent as a zenoh peer: no router anywhere."""
    from support import endpoint, free_port

    signing.write_key(tmp_path / "operator.key", OPERATOR_KEY)
    signing.write_key(tmp_path / "croprow-1.key", VISION_KEY)
    config = tmp_path / "vehicle-1.toml"
    config.write_text(CONFIG.replace("{log}", str(tmp_path / "flight.log")).replace(
        'id = "1"', 'id = "7"'))  # fmt: skip
    sim = Proc([*UAV, "sim", "--count", "1", "--base-port", "0", "--speedup", "5"])
    procs = [sim]
    try:
        sim.wait_for("^ready")
        autopilot = re.search(r"tcp:\S+", "\n".join(sim.lines)).group(0)  # type: ignore[union-attr]
        ep = endpoint(free_port())
        procs.append(Proc([*UAV, "vehicle", "--config", str(config), "--autopilot", autopilot,
                           "--listen", ep, "--no-multicast"]))  # fmt: skip
        procs[1].wait_for("vehicle 7 ready")
        with open_session(Profile(mode="peer", connect=(ep,), multicast=False)) as zs:
            operator = rig.client(zs, "operator", OPERATOR_KEY)
            assert operator.send("7", "get_state").wait(20).status == "done"
            claimed = rig.client(zs, "operator").send("7", "get_state").wait(20)
            assert claimed.status == "rejected"
            assert "reserved" in claimed.detail
    finally:
        for proc in reversed(procs):
            proc.stop()
