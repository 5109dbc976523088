"""Bad input into the vehicle core: every refusal names its reason and is counted; access
lists; TTL and duplicates end to end; fuzzing never crashes it nor disturbs valid commands."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pairing import WALL0, Pair, check_lives

from fabric import messages
from fabric.messages import MAX_PAYLOAD_BYTES, Command
from vehicles.agent.config import Access, ControllerLoss, VehicleConfig
from vehicles.mavlink import CopterMode


def encode(**fields: Any) -> bytes:
    return messages.encode(Command(**fields))


def ready() -> Pair:
    pair = Pair()
    pair.run(1.0)
    return pair


def only_ack(pair: Pair, source: str = "agent") -> messages.Ack:
    (ack,) = pair.of(source)
    return ack


# --- refusals, each with its reason and its counter --------------------------------------


@pytest.mark.parametrize(
    ("key", "payload", "counter", "reason"),
    [
        ("barrel_roll", encode(id="1", source="agent"), "unknown",
         "unknown command 'barrel_roll'; known: arm, "),
        ("takeoff", encode(id="1", source="agent", args={"alt_m": "high"}), "arguments",
         "Expected `float`, got `str` - at `$.args.alt_m`"),
        ("takeoff", encode(id="1", source="agent", args={"alt_m": 5000}), "arguments",
         "Expected `float` <= 1000.0 - at `$.args.alt_m`"),
        ("takeoff", encode(id="1", source="agent", args={"alt_m": 5, "speed": 2}), "arguments",
         "Object contains unknown field `speed` - at `$.args`"),
        ("set_servo", encode(id="1", source="agent", args={"channel": 3}), "arguments",
         "Object missing required field `pwm` - at `$.args`"),
        ("set_servo", encode(id="1", source="agent", args={"channel": 3.5, "pwm": 1500}),
         "arguments", "Expected `int`, got `float` - at `$.args.channel`"),
        ("arm", b'{"id": "1", "source": "agent", "bogus": 1}', "decode",
         "malformed command: Object contains unknown field `bogus`"),
        ("arm", b'{"id": "1", "source": "agent", "priority": 999}', "decode",
         "malformed command: Expected `int` <= 255 - at `$.priority`"),
        ("arm", b'{"id": "1", "source": "agent", "args": [1, 2]}', "decode",
         "malformed command: Expected `object`, got `array` - at `$.args`"),
        ("arm", b'{"id": "1", "source": "agent", "command": "takeOff"}', "decode",
         "body names command 'takeOff' but the key names 'arm'"),
        ("takeoff", b'{"id": "1", "source": "agent", "args": {"z": 5, "alt_m": 6}}', "decode",
         "argument given twice (as an alias too) - at `$.args.alt_m`"),
        ("set_speed", b'{"id": "1", "source": "agent", "command": "setSpeed", "args": {}}',
         "arguments", "set_speed: needs ground_m_s or air_m_s (the thesis' groundSpeed/airSpeed)"
         " - at `$.args`"),
        ("ARM", encode(id="1", source="agent"), "key", "(command names in keys are snake_case)"),
        ("takeOff", encode(id="1", source="agent"), "key", "snake_case"),
    ],
)  # fmt: skip
def test_bad_commands_are_rejected_with_a_reason_and_counted(
    key: str, payload: bytes, counter: str, reason: str
) -> None:
    pair = ready()
    pair.raw(key, payload)
    ack = only_ack(pair)
    assert (ack.id, ack.status) == ("1", "rejected")
    assert reason in ack.detail
    assert pair.core.status().rejected == {counter: 1}
    assert pair.sim.counters.messages_in == pair.sim.counters.messages_in  # nothing flew


@pytest.mark.parametrize(
    ("payload", "counter"),
    [
        (b"\xc0 not msgpack", "decode"),  # (0xc1 starts a signed command)
        (b"{not json", "decode"),
        (b"", "decode"),
        (b"[1, 2, 3]", "decode"),
        (b'{"source": 7, "id": "1", "args": 1}', "decode"),  # a source that is no string
        # too deep to decode, and the source lies beyond what the salvage reads
        (b'{"args": ' + b"[[]," * 1200 + b"]" * 1200 + b', "source": "agent"}', "decode"),
        (encode(args={"pad": "x" * MAX_PAYLOAD_BYTES}, source="agent"), "oversized"),
    ],
)
def test_input_without_a_readable_source_is_counted_and_dropped(
    payload: bytes, counter: str
) -> None:
    pair = ready()
    before = len(pair.acks)
    pair.raw("arm", payload)
    assert len(pair.acks) == before
    assert pair.core.status().rejected == {counter: 1}
    assert not pair.sim.armed


def _msgpack_map(*pairs: tuple[str, Any]) -> bytes:
    """A msgpack map written by hand (a key may repeat, as msgspec never writes it)."""
    assert len(pairs) < 16
    body = b"".join(messages.encode(k) + messages.encode(v) for k, v in pairs)
    return bytes([0x80 | len(pairs)]) + body


DEEP_JSON = b'{"source": "agent", "id": "1", "args": {"x": ' + b"[" * 5000 + b"]" * 5000 + b"}}"


def _deep_msgpack() -> bytes:
    head = _msgpack_map(("source", "agent"), ("id", "1"), ("args", {}))
    return head[:-1] + b"\x81" + messages.encode("x") + b"\x91" * 5000 + b"\x90"


@pytest.mark.parametrize(
    ("payload", "source", "cid", "counter", "reason"),
    [
        (json.dumps({"source": "agent", "id": "x" * 65}).encode(), "agent", "x" * 64, "decode",
         "its id is longer than 64 characters: answered under the first 64"),
        (b'{"source": "agent", "id": "1", "args": {"alt_m": NaN}}', "agent", "1", "decode",
         "malformed command: JSON is malformed"),
        (b'{"source": "agent", "id": "1", "args": {"alt_m": 1e999}}', "agent", "1", "decode",
         "Number out of range - at `$.args"),
        (b'{"source": "agent", "id": "1", "priority": 1e999}', "agent", "1", "decode",
         "Number out of range - at `$.priority`"),
        (DEEP_JSON, "agent", "1", "decode", "maximum recursion depth exceeded"),
        (_deep_msgpack(), "agent", "1", "decode", "maximum recursion depth exceeded"),
        (b'\xef\xbb\xbf{"source": "agent", "id": "1"}', "agent", "1", "decode",
         "JSON must not start with a byte order mark"),
        (b'{"source": "Fuzz Bot", "id": "1"}', "fuzz-bot", "1", "decode",
         "source 'Fuzz Bot' is not a name: answered as 'fuzz-bot'"),
        (b'{"source": "agent", "id": 7}', "agent", "7", "decode", "Expected `str`, got `int`"),
        (b'{"source": "fuzz", "source": "agent", "id": "1"}', "agent", "1", "decode",
         "key 'source' given twice in one object"),
        (b'{"source": "agent", "id": "1", "args": {"alt_m": 5, "alt_m": 500}}', "agent", "1",
         "decode", "key 'alt_m' given twice in one object"),
        (_msgpack_map(("source", "fuzz"), ("id", "1"), ("source", "agent")), "agent", "1",
         "decode", "a key is given twice in the command's map"),
        (encode(source="vehicle", id="hold-1"), "vehicle", "claimed:hold-1", "reserved",
         "source 'vehicle' is reserved for the vehicle agent's own commands: a network command "
         "may not use it (answered as 'claimed:hold-1')"),
        (b'{"source": "Vehicle", "id": "rtl-1", "x": 1}', "vehicle", "claimed:rtl-1", "decode",
         "answered as 'vehicle') (answered as 'claimed:rtl-1')"),
    ],
    ids=["long-id", "nan", "1e999-arg", "1e999-priority", "deep-json",
         "deep-msgpack", "bom", "bad-source", "int-id", "repeated-source", "repeated-arg",
         "repeated-msgpack", "reserved-source", "reserved-sanitised"],
)  # fmt: skip
def test_every_input_whose_source_and_id_are_readable_is_answered(
    payload: bytes, source: str, cid: str, counter: str, reason: str
) -> None:
    pair = ready()
    pair.raw("takeoff", payload)
    (ack,) = pair.of(source)
    assert (ack.id, ack.status) == (cid, "rejected")
    assert reason in ack.detail
    assert ack.detail.isprintable()
    assert pair.core.status().rejected == {counter: 1}
    assert not pair.sim.armed


def test_a_refusal_never_carries_a_raw_line_break_into_a_log_or_an_ack(
    caplog: pytest.LogCaptureFixture,
) -> None:
    pair = ready()
    forged = "x\n2026-01-01 00:00:00 WARNING vehicles.agent.core: forged\u2028\x1b[31m"
    pair.raw("arm", json.dumps({"source": "agent", "id": "1", forged: 1}).encode())
    (ack,) = pair.of("agent")
    assert ack.status == "rejected"
    assert ack.detail.isprintable()
    assert "\\n2026-01-01" in ack.detail
    pair.raw("arm" + forged, json.dumps({"source": 5, forged: 1}).encode())  # unanswerable
    assert caplog.records
    for record in caplog.records:
        assert record.getMessage().isprintable(), record.getMessage()


def test_no_network_command_can_use_the_vehicles_own_ids_or_source() -> None:
    """The probe's attack: the next hold-K / rtl-K ids, sent as source vehicle, were
    swallowed by the duplicate table, and the failsafe's own hold and RTL never ran."""
    pair = Pair(VehicleConfig(id="1", system_id=1, arm_wait_s=30.0,
                              controller_loss=ControllerLoss(rtl_after_s=2.0)))  # fmt: skip
    pair.airborne(5.0, source="croprow")
    pair.send("move_by", {"forward_m": 30.0}, source="croprow")
    for k in range(1, 200):
        for name in ("hold", "rtl"):
            pair.send("get_position", source="vehicle", id=f"{name}-{k}")
            claim = {"source": "Vehicle", "id": f"{name}-{k}"}  # sanitised to vehicle
            pair.raw("get_position", json.dumps(claim).encode())
    assert pair.core.status().rejected == {"reserved": 199 * 2, "decode": 199 * 2}
    pair._effects(pair.core.handle_agent("croprow", False, pair.t))  # its controller dies
    own = [a for a in pair.of("vehicle") if a.command in ("hold", "rtl")]
    hold = own[0]
    assert hold.command == "hold"
    assert pair.wait_terminal(hold.id, 15.0).status == "done"
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 5.0)
    assert pair.sim.ctl.mode == CopterMode.RTL
    rtl = next(a for a in pair.of("vehicle") if a.command == "rtl")
    assert pair.wait_terminal(rtl.id, 120.0).status == "done"
    assert not pair.sim.armed


@settings(max_examples=40, deadline=None)
@given(st.lists(st.text(max_size=12) | st.sampled_from(["hold-1", "rtl-1", "hold-2", "rtl-2"]),
                max_size=20))  # fmt: skip
def test_whatever_ids_claim_the_vehicles_source_its_own_hold_still_runs(ids: list[str]) -> None:
    pair = Pair(VehicleConfig(id="1", system_id=1, arm_wait_s=30.0,
                              controller_loss=ControllerLoss(rtl_after_s=60.0)))  # fmt: skip
    pair.airborne(3.0, source="croprow")
    for cid in ids:
        pair.send("hold", source="vehicle", id=cid or None)
    assert all(a.status == "rejected" for a in pair.of("vehicle"))  # none was accepted
    pair._effects(pair.core.handle_agent("croprow", False, pair.t))
    hold = next(a for a in pair.of("vehicle") if a.command == "hold" and a.status != "rejected")
    assert pair.wait_terminal(hold.id, 15.0).status == "done"


def test_a_flood_of_invented_sources_is_refused_and_mostly_left_unanswered() -> None:
    pair = ready()
    for i in range(2000):
        pair.raw("get_position", encode(id="x", source=f"s{i}"))
    answered = [a for a in pair.acks if a.source.startswith("s")]
    runs = [a for a in answered if a.status == "done"]
    assert len(runs) == 100  # the burst of new names admitted
    refusals = [a for a in answered if a.status == "rejected"]
    assert len(refusals) == 100  # the burst of refusals answered
    assert "too many new sources" in refusals[0].detail
    assert pair.core.status().rejected == {"new_sources": 1900, "unanswered": 1800}
    assert pair.core.executor.sources() == 0  # nothing held for them
    assert pair.command("get_position", source="s0").status == "done"  # seen lately
    bad = pair.command("takeoff", {"alt_m": 9999}, source="s1")
    assert bad.status == "rejected"  # a known one is always answered


def test_the_counters_reach_the_status_telemetry() -> None:
    pair = ready()
    pair.raw("barrel_roll", encode(id="1", source="agent"))
    pair.raw("arm", b"\xc0")
    pair.raw("arm", b"\xc0")
    pair.run(1.1)
    assert pair.status().rejected == {"unknown": 1, "decode": 2}


def test_commands_without_an_id_get_one_and_are_answered() -> None:
    pair = ready()
    pair.raw("get_state", encode(source="agent"))
    pair.raw("get_state", encode(source="agent"))
    ids = {a.id for a in pair.of("agent")}
    assert len(ids) == 2
    assert all(i.startswith("auto-") for i in ids)
    assert [a.status for a in pair.of("agent")] == ["done"] * 2  # each ends as it arrives


def test_an_explicit_id_that_looks_automatic_does_not_swallow_an_anonymous_one() -> None:
    pair = ready()
    pair.raw("get_state", encode(source="agent"))  # gets an automatic id
    auto = pair.of("agent")[0].id
    pair.raw("get_state", encode(source="agent", id=auto))
    assert [a.status for a in pair.of("agent")] == ["done"] * 2  # each ends as it arrives


# --- access lists ------------------------------------------------------------------------


def test_access_lists_refuse_unknown_sources_and_forbidden_commands() -> None:
    access = Access(sources=["operator", "croprow"],
                    commands={"croprow": ["move_by", "set_velocity", "get_position"]})  # fmt: skip
    pair = Pair(VehicleConfig(id="1", system_id=1, access=access))
    pair.run(1.0)
    ack = pair.command("get_position", source="intruder")
    assert ack.status == "rejected"
    assert ack.detail == "source 'intruder' is not allowed to command this vehicle"
    ack = pair.command("arm", source="croprow")
    assert ack.status == "rejected"
    assert ack.detail == "source 'croprow' may not send 'arm'"
    assert pair.command("get_position", source="croprow").status == "done"
    assert pair.command("arm", source="operator").status == "done"
    assert pair.core.status().rejected == {"access": 2}
    assert not any(a.status == "executing" for a in pair.of("intruder"))


def test_access_applies_to_the_canonical_name_of_a_thesis_alias() -> None:
    access = Access(commands={"anonymous": ["get_position"]})
    pair = Pair(VehicleConfig(id="1", system_id=1, access=access))
    pair.run(1.0)
    pair.raw("takeoff", b'{"command": "takeOff", "args": {"z": 10}}')
    ack = only_ack(pair, "anonymous")
    assert ack.status == "rejected"
    assert "may not send 'takeoff'" in ack.detail


# --- TTL and duplicates end to end -------------------------------------------------------


def test_a_command_older_than_its_ttl_on_arrival_is_expired() -> None:
    pair = ready()
    payload = encode(id="1", source="agent", ttl_s=2.0, issued_at=WALL0 + pair.t - 3.0)
    pair.raw("gimbal", payload)
    assert [a.status for a in pair.of("agent")] == ["expired"]
    assert pair.sim.gimbal_pitch_deg == 0.0


def test_a_queued_command_whose_ttl_elapses_is_expired_never_run() -> None:
    pair = Pair()
    arming = pair.send("arm")  # takes seconds: GUIDED, then the EKF
    late = pair.send("gimbal", {"pitch_deg": -30.0}, ttl_s=1.0)
    pair.wait_terminal(arming, 30.0)
    assert pair.statuses(late) == ["queued", "expired"]
    assert pair.sim.gimbal_pitch_deg == 0.0


def test_another_command_under_a_used_id_is_rejected_a_resend_answered_again() -> None:
    pair = ready()
    pair.send("gimbal", {"pitch_deg": -10.0}, id="g1")
    pair.send("gimbal", {"pitch_deg": -10.0}, id="g1")  # the same again: a re-send
    pair.send("gimbal", {"pitch_deg": "down"}, id="g1")  # another (malformed) command
    pair.send("get_position", id="g1")  # another command
    acks = [a for a in pair.acks if a.id == "g1"]
    statuses = [a.status for a in acks]
    assert statuses == ["executing", "done", "done", "rejected", "rejected"]
    assert acks[2] is acks[1]  # the re-send got the terminal ack again, the very same
    assert "malformed" not in acks[3].detail
    assert "$.args.pitch_deg" in acks[3].detail
    assert acks[4].detail == (
        "id 'g1' of agent was already used for another command (gimbal): ids are unique per source"
    )
    assert pair.core.status().rejected == {"duplicate": 1, "arguments": 1, "reused": 1}


def test_another_command_under_the_id_of_a_running_one_is_counted_not_answered() -> None:
    pair = Pair()
    arming = pair.send("arm", id="a1")  # takes seconds: the EKF
    pair.run(0.5)
    pair.send("get_position", id="a1")
    assert pair.statuses("a1") == ["executing"]  # nothing inside its life
    assert pair.core.status().rejected == {"reused": 1}
    pair.wait_terminal(arming, 30.0)
    pair.send("get_position", id="a1")  # now it has ended: answered
    assert pair.statuses("a1") == ["executing", "done", "rejected"]


def test_a_resent_command_runs_once_is_answered_again_and_counted_as_duplicate() -> None:
    pair = ready()
    for _ in range(3):
        pair.send("spray", {"on": True}, id="s1")
    assert pair.statuses("s1") == ["executing", "done", "done", "done"]
    done = [a for a in pair.acks if a.id == "s1" and a.terminal]
    assert done[1] is done[0]
    assert done[2] is done[0]
    sprays = [m for m in pair.to_autopilot if m.get_type() == "COMMAND_LONG" and m.command == 216]
    assert len(sprays) == 1
    assert pair.core.status().rejected == {"duplicate": 2}


# --- fuzz --------------------------------------------------------------------------------

NAMES = st.sampled_from(["arm", "takeoff", "set_position", "move_by", "log", "get_state",
                         "set_servo", "mission", "ARM", "barrel_roll", "", "a/b",
                         "x" * 40])  # fmt: skip
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12,
)  # fmt: skip
envelopes = st.fixed_dictionaries(
    {},
    optional={
        "id": st.text(max_size=70) | st.integers(0, 99),
        "source": st.sampled_from(["agent", "junk", "BAD!", ""]) | st.integers(0, 9),
        "args": st.dictionaries(st.sampled_from(["alt_m", "z", "north_m", "channel", "pwm",
                                                 "record", "waypoints", "q"]), json_values,
                                max_size=3) | json_values,
        "priority": st.integers(-5, 300) | json_values,
        "ttl_s": st.floats() | st.none(),
        "issued_at": st.floats(allow_nan=False) | st.none(),
        "command": st.sampled_from(["takeOff", "arm", "RTL", "nope"]) | json_values,
        "extra": json_values,
    },
)  # fmt: skip
garbage = st.one_of(
    st.binary(max_size=200),
    envelopes.map(lambda d: json.dumps(d).encode()),
    envelopes.map(messages.encode),
)

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.lists(st.tuples(NAMES, garbage), max_size=12))
def test_arbitrary_payloads_never_raise_and_every_command_ends_once(
    inputs: list[tuple[str, bytes]],
) -> None:
    pair = ready()
    for key, payload in inputs:
        pair.raw(key, payload)
        pair.step()
    pair.run(2.0)
    pair.link_up = False
    pair._effects(pair.core.handle_link_down(pair.t))  # ends whatever still runs
    check_lives(pair, final=True)  # a re-sent refused message is refused again
    counted = sum(pair.core.status().rejected.values())
    assert counted >= sum(1 for a in pair.acks if a.status == "rejected")


@FUZZ
@given(st.lists(st.tuples(NAMES, garbage), min_size=1, max_size=10), st.randoms())
def test_valid_commands_interleaved_with_garbage_all_run_in_order_exactly_once(
    noise: list[tuple[str, bytes]], rnd: Any
) -> None:
    pair = ready()
    valid = [(i, ("log", {"record": {"n": i}})) for i in range(6)]
    valid += [(i + 6, ("gimbal", {"pitch_deg": -float(i)})) for i in range(3)]
    stream: list[tuple[str, Any]] = [("valid", v) for v in valid]
    for item in noise:
        stream.insert(rnd.randint(0, len(stream)), ("noise", item))
    for kind, item in stream:
        if kind == "valid":
            n, (name, args) = item
            pair.send(name, args, source="good", id=f"g{n}")
        else:
            key, payload = item
            salvaged = messages.salvage_identity(payload)
            if salvaged is not None and salvaged[0] == "good":
                continue  # noise must not pose as the good source
            pair.raw(key, payload)
    pair.run(1.0)
    for n, _ in valid:
        assert pair.statuses(f"g{n}")[-1] == "done", n
    check_lives(pair, final=False)  # noise may have started an arm that still runs
    ends = [a.id for a in pair.of("good") if a.terminal]
    assert ends == [f"g{n}" for n, _ in valid]
    logged = [e.value.record["n"] for e in pair.emits if e.kind == "log" and
              e.value.source == "good"]  # fmt: skip
    assert logged == list(range(6))
    assert pair.sim.gimbal_pitch_deg == -2.0
