"""Who may command: the core's checks of signed and unsigned commands, by table, and the
ground station's power over the vehicle's own failsafe (core against the sim core)."""

from __future__ import annotations

from typing import Any

import msgspec
import pytest
from pairing import OPERATOR_KEY, WALL0, Pair

from fabric import keys, messages, signing
from fabric.messages import Command
from vehicles.agent.config import (
    Authority,
    ControllerLoss,
    SourcePolicy,
    VehicleConfig,
)
from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig as SimConfig

VISION_KEY = bytes(range(100, 132))


def config(anonymous: bool = True, **kw: Any) -> VehicleConfig:
    sources = {
        "operator": SourcePolicy(key=OPERATOR_KEY.hex(), gcs=True),
        "croprow-1": SourcePolicy(
            key=VISION_KEY.hex(), commands=["takeoff", "move_by", "get_position", "rtl", "land"],
            priority_max=20,
        ),
    }  # fmt: skip
    authority = Authority(anonymous=anonymous, sources=sources)
    return VehicleConfig(id="1", system_id=1, arm_wait_s=30.0, authority=authority, **kw)


def command_payload(source: str, cid: str, priority: int = 0, **args: Any) -> bytes:
    return messages.encode(Command(id=cid, source=source, args=args, priority=priority))


def put(pair: Pair, name: str, payload: bytes, attachment: bytes | None) -> None:
    key_expr = keys.cmd("1", name)
    pair._effects(pair.core.handle_command(name, payload, pair.t, WALL0 + pair.t, key_expr,
                                           attachment))  # fmt: skip


def refusal(pair: Pair, cid: str) -> tuple[str, str]:
    ack = pair.terminal(cid) or pair.terminal(f"claimed:{cid}")  # under the vehicle's source
    assert ack is not None, pair.statuses(cid)
    return ack.status, ack.detail


def sign(source: str, key: bytes, payload: bytes, name: str = "get_position",
         wall_offset_s: float = 0.0, pair: Pair | None = None) -> bytes:  # fmt: skip
    now = WALL0 + (pair.t if pair else 0.0) + wall_offset_s
    known = pair.signers.get(source) if pair else None  # its stamps keep increasing
    signer = known if known is not None and known.key == key else signing.Signer(source, key)
    return signer.sign(keys.cmd("1", name), payload, now)


@pytest.mark.parametrize(
    ("source", "key", "signer", "anonymous", "reason", "counter"),
    [
        ("operator", None, None, True, "source 'operator' is reserved", "unsigned"),
        ("vehicle", None, None, True, "source 'vehicle' is reserved", "reserved"),
        ("croprow-1", None, None, True, "source 'croprow-1' is reserved", "unsigned"),
        ("stranger", None, None, False, "accepts only commands signed", "unsigned"),
        ("stranger", OPERATOR_KEY, "stranger", True, "'stranger' is not trusted", "signature"),
        ("operator", OPERATOR_KEY, "croprow-1", True, "signed by 'croprow-1' but sent as",
         "signature"),
        ("operator", VISION_KEY, "operator", True, "does not verify", "signature"),
    ],
)  # fmt: skip
def test_who_is_refused(
    source: str, key: bytes | None, signer: str | None, anonymous: bool, reason: str,
    counter: str,
) -> None:  # fmt: skip
    pair = Pair(config(anonymous=anonymous))
    payload = command_payload(source, "c1")
    attachment = sign(signer or source, key, payload) if key is not None else None
    put(pair, "get_position", payload, attachment)
    status, detail = refusal(pair, "c1")
    assert status == "rejected"
    assert reason in detail
    assert pair.core.status().rejected == {counter: 1}
    assert pair.published[-1].key is None  # a refusal of an unproven source is not signed


def test_a_signed_command_runs_and_its_acks_are_signed_with_the_source_key() -> None:
    pair = Pair(config())
    assert pair.command("log", {"record": {}}, source="operator").status == "done"
    assert {p.key for p in pair.published} == {OPERATOR_KEY}
    assert pair.command("log", {"record": {}}, source="anyone").status == "done"  # open setup
    assert pair.published[-1].key is None


def test_what_a_trusted_source_may_send_and_its_priority_cap() -> None:
    pair = Pair(config())
    payload = command_payload("croprow-1", "c1")
    put(pair, "arm", payload, sign("croprow-1", VISION_KEY, payload, "arm", pair=pair))
    assert refusal(pair, "c1") == ("rejected", "source 'croprow-1' may not send 'arm'")
    payload = command_payload("croprow-1", "c2", priority=21)
    put(pair, "get_position", payload, sign("croprow-1", VISION_KEY, payload, pair=pair))
    assert refusal(pair, "c2") == (
        "rejected", "priority 21 is above the cap of source 'croprow-1' (20)"
    )  # fmt: skip
    assert pair.core.status().rejected == {"authority": 2}
    assert pair.published[-1].key == VISION_KEY  # its own refusals it can check


def test_a_replayed_command_is_refused_and_counted_and_runs_once() -> None:
    pair = Pair(config())
    payload = command_payload("operator", "c1", record={"n": 1})
    attachment = sign("operator", OPERATOR_KEY, payload, "log")
    put(pair, "log", payload, attachment)
    assert refusal(pair, "c1")[0] == "done"
    logged = len(pair.emits)
    pair.run(1.0)
    put(pair, "log", payload, attachment)  # the same bytes again: no second ack on its id
    pair.run(0.5)
    assert pair.statuses("c1").count("done") == 1
    assert len(pair.emits) == logged
    assert pair.core.status().rejected == {"replay": 1}


def test_a_replay_under_a_new_id_cannot_be_made() -> None:
    """The id is in the signed payload: a replay with another id no longer verifies."""
    pair = Pair(config())
    payload = command_payload("operator", "c1")
    attachment = sign("operator", OPERATOR_KEY, payload)
    put(pair, "get_position", payload.replace(b"c1", b"c9"), attachment)
    assert "does not verify" in refusal(pair, "c9")[1]


def test_a_stale_or_future_timestamp_is_refused() -> None:
    pair = Pair(config())
    for cid, offset in (("late", -11.0), ("early", 11.0)):
        payload = command_payload("operator", cid)
        put(pair, "get_position", payload, sign("operator", OPERATOR_KEY, payload,
                                                wall_offset_s=offset, pair=pair))  # fmt: skip
        assert "window 10 s" in refusal(pair, cid)[1]


def test_a_fleet_command_signed_once_is_accepted_on_the_fleet_key() -> None:
    pair = Pair(config())
    payload = command_payload("operator", "f1", record={})
    fleet_key = keys.cmd(keys.ALL, "log")
    attachment = signing.Signer("operator", OPERATOR_KEY).sign(fleet_key, payload, WALL0)
    pair._effects(pair.core.handle_command("log", payload, pair.t, WALL0, fleet_key,
                                           attachment))  # fmt: skip
    assert refusal(pair, "f1")[0] == "done"
    # the same signature presented for this vehicle's own key does not verify
    put(pair, "log", payload.replace(b"f1", b"f2"), attachment)
    assert refusal(pair, "f2")[0] == "rejected"


def failsafe_pair() -> Pair:
    cfg = msgspec.structs.replace(config(), controller_loss=ControllerLoss(rtl_after_s=1.0))
    pair = Pair(cfg, SimConfig(sysid=1, ekf_delay_s=3.0))
    pair.airborne(8.0, source="operator")
    payload = command_payload("croprow-1", "m1", priority=10, forward_m=40.0)
    put(pair, "move_by", payload, sign("croprow-1", VISION_KEY, payload, "move_by", pair=pair))
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("croprow-1", False, pair.t))
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.sim.ctl.mode == CopterMode.RTL
    return pair


def test_nobody_unauthenticated_cancels_the_failsafe_rtl() -> None:
    pair = failsafe_pair()
    for source in ("intruder", "operator"):  # unsigned, at the top priority
        ack = pair.command("move_by", {"forward_m": 5.0}, source=source, priority=255,
                           max_s=5.0, signed=False)  # fmt: skip
        assert ack.status == "rejected", ack
    pair.run(2.0)
    assert pair.sim.ctl.mode == CopterMode.RTL


def test_an_authenticated_ground_station_takes_over_from_the_failsafe() -> None:
    pair = failsafe_pair()
    ack = pair.command("move_by", {"right_m": 2.0}, source="operator", max_s=30.0)
    assert ack.status == "done", ack
    assert pair.sim.ctl.mode == CopterMode.GUIDED


def test_a_broken_signed_frame_is_counted_and_dropped() -> None:
    pair = Pair(config())
    pair.raw("log", signing.FRAMED + b"U1 garbage")
    assert pair.core.status().rejected == {"signature": 1}
    assert pair.acks == []
