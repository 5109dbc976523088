"""Command signatures: tags, attachments, the timestamp window and replay, by table and
property (clock skew between hosts, a source restarting with an older clock)."""

from __future__ import annotations

import contextlib
import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fabric import signing

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
WALL = 1_800_000_000.0
KEY_EXPR = "uav/1/cmd/takeoff"
PAYLOAD = b'{"id":"c1","source":"operator","args":{"alt_m":5}}'


def signed(signer: str = "operator", wall: float = WALL, key: bytes = KEY) -> bytes:
    return signing.Signer(signer, key).sign(KEY_EXPR, PAYLOAD, wall)


def check(data: bytes, *, key: bytes = KEY, fleet: str = "default", key_expr: str = KEY_EXPR,
          payload: bytes = PAYLOAD, domain: bytes = signing.COMMAND) -> bool:  # fmt: skip
    return signing.verify(key, domain, fleet, key_expr, payload, signing.parse(data))


def test_a_signature_verifies_and_names_its_signer_and_time() -> None:
    data = signed()
    parsed = signing.parse(data)
    assert (parsed.signer, parsed.ts_us) == ("operator", int(WALL * 1e6))
    assert check(data)


@pytest.mark.parametrize(
    "change",
    [
        {"key": OTHER},
        {"fleet": "farm-2"},
        {"key_expr": "uav/2/cmd/takeoff"},  # another vehicle
        {"key_expr": "uav/1/cmd/arm"},  # another command
        {"payload": PAYLOAD.replace(b"5", b"9")},
        {"domain": signing.ACK},  # a command's signature is not an ack's
    ],
)
def test_a_signature_is_bound_to_everything_it_covers(change: dict[str, object]) -> None:
    assert not check(signed(), **change)  # type: ignore[arg-type]


@given(st.integers(min_value=0), st.integers(min_value=0, max_value=255))
def test_any_flipped_byte_breaks_the_signature(position: int, flip: int) -> None:
    data = bytearray(signed())
    i = position % len(data)
    data[i] ^= flip or 1
    try:
        ok = check(bytes(data))
    except signing.SignatureError:
        return  # no longer even a signature
    assert not ok


@given(st.binary(max_size=200))
def test_the_parser_raises_only_its_own_error(data: bytes) -> None:
    with contextlib.suppress(signing.SignatureError):
        signing.parse(data)


def test_an_ack_is_checked_with_the_source_key() -> None:
    key_expr, payload = "uav/1/ack/operator", b"ack"
    ack = signing.sign_ack(KEY, "default", "1", key_expr, payload, WALL)
    me = signing.Signer("operator", KEY)
    assert me.ack_is_genuine(key_expr, payload, ack)
    assert not me.ack_is_genuine(key_expr, payload, None)  # unsigned
    assert not me.ack_is_genuine(key_expr, b"forged", ack)
    assert not me.ack_is_genuine("uav/2/ack/operator", payload, ack)
    assert not signing.Signer("operator", OTHER).ack_is_genuine(key_expr, payload, ack)
    # a command signature replayed as an ack does not pass
    assert not me.ack_is_genuine(key_expr, payload, me.sign(key_expr, payload, WALL))


@pytest.mark.parametrize(
    ("last_s", "ts_s", "now_s", "refusal"),
    [
        (None, 100.0, 100.0, ""),
        (None, 100.0, 109.9, ""),  # 9.9 s late: inside the window
        (None, 100.0, 90.1, ""),  # the sender's clock 9.9 s ahead
        (None, 100.0, 110.5, "behind"),
        (None, 100.0, 89.0, "ahead of"),
        (100.0, 100.0, 100.5, "replayed"),  # the same timestamp again
        (100.0, 99.0, 100.5, "replayed"),  # an older one
        (100.0, 100.000001, 100.5, ""),
        (None, 49.0, 55.0, "before this vehicle agent started"),  # floor at 50
    ],
)
def test_window_and_replay(last_s: float | None, ts_s: float, now_s: float, refusal: str) -> None:
    guard = signing.ReplayGuard(10.0, floor_us=int(50.0 * 1e6))
    if last_s is not None:
        guard.accept("op", int(last_s * 1e6))
    reason = guard.check("op", round(ts_s * 1e6), now_s)
    assert (refusal in reason) if refusal else reason == ""


@given(
    skew_s=st.floats(min_value=-9.5, max_value=9.5),
    gaps_s=st.lists(st.floats(min_value=0.0, max_value=2.0), min_size=1, max_size=20),
)
def test_a_skewed_sender_within_the_window_is_always_accepted(
    skew_s: float, gaps_s: list[float]
) -> None:
    """Two hosts whose clocks differ by less than the window: every command a sender
    signs in order is accepted, whatever the pauses between them (even none at all)."""
    signer = signing.Signer("op", KEY)
    guard = signing.ReplayGuard(10.0)
    now = WALL
    for gap in gaps_s:
        now += gap * 0.1
        ts = signing.parse(signer.sign(KEY_EXPR, PAYLOAD, now + skew_s)).ts_us
        assert guard.check("op", ts, now) == ""
        guard.accept("op", ts)


@given(st.lists(st.floats(min_value=-5.0, max_value=5.0), min_size=2, max_size=30))
def test_a_signer_stamps_increase_even_when_its_clock_steps_back(steps: list[float]) -> None:
    signer = signing.Signer("op", KEY)
    stamps = [signing.parse(signer.sign(KEY_EXPR, PAYLOAD, WALL + s)).ts_us for s in steps]
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_a_source_restarting_with_an_older_clock_is_refused_until_it_catches_up() -> None:
    guard = signing.ReplayGuard(10.0)
    first = signing.Signer("op", KEY)
    ts = signing.parse(first.sign(KEY_EXPR, PAYLOAD, WALL)).ts_us
    guard.accept("op", ts)
    restarted = signing.Signer("op", KEY)  # a new process: it knows no last stamp
    behind = signing.parse(restarted.sign(KEY_EXPR, PAYLOAD, WALL - 2.0)).ts_us
    assert "replayed or out of order" in guard.check("op", behind, WALL + 0.1)
    later = signing.parse(restarted.sign(KEY_EXPR, PAYLOAD, WALL + 0.5)).ts_us
    assert guard.check("op", later, WALL + 0.6) == ""


def test_key_files(tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "sign.key"
    key = signing.new_key()
    signing.write_key(path, key)
    assert path.stat().st_mode & 0o777 == 0o600
    assert signing.read_key(path) == key
    path.write_text("abcd\n")
    with pytest.raises(signing.SignatureError, match="32 bytes"):
        signing.read_key(path)
    path.write_text("not hex\n")
    with pytest.raises(signing.SignatureError, match="hex"):
        signing.read_key(path)


@given(st.binary(min_size=32, max_size=32), st.binary(max_size=300))
def test_the_tag_is_standard_keyed_blake2s(key: bytes, payload: bytes) -> None:
    import hashlib

    fields = b"".join((signing.COMMAND, b"default\0", KEY_EXPR.encode(), b"\0",
                       (7).to_bytes(8, "big"), b"op\0"))  # fmt: skip
    expected = hashlib.blake2s(fields + payload, key=key, digest_size=signing.TAG_BYTES).digest()
    assert signing.tag(key, signing.COMMAND, "default", KEY_EXPR, "op", 7, payload) == expected


KEY_EXPRS = st.sampled_from(["uav/1/cmd/takeoff", "uav/*/cmd/rtl"])
DOMAINS = st.sampled_from([signing.COMMAND, signing.ACK])


@given(st.binary(min_size=32, max_size=32), KEY_EXPRS, DOMAINS, st.integers(0, 2**63),
       st.binary(max_size=300))  # fmt: skip
def test_a_keyring_tags_as_the_plain_tag_does(key: bytes, key_expr: str, domain: bytes, ts: int,
                                              payload: bytes) -> None:  # fmt: skip
    ring = signing.Keyring("north")
    expected = signing.tag(key, domain, "north", key_expr, "op", ts, payload)
    for _ in range(2):  # its state made, then copied from
        assert ring.tag(key, domain, key_expr, ts.to_bytes(8, "big"), b"op\0", payload) == expected
    assert ring.verify(key, domain, key_expr, payload, signing.Signed("op", ts, expected))
    assert not ring.verify(
        key, domain, key_expr, payload + b"x", signing.Signed("op", ts, expected)
    )


def test_a_keyring_forgets_its_states_past_its_bound() -> None:
    ring = signing.Keyring("default")
    for i in range(signing.Keyring.MAX_STATES + 5):
        ring.tag(KEY, signing.COMMAND, f"uav/{i}/cmd/takeoff", bytes(8), b"op\0", PAYLOAD)
    assert len(ring._states) <= signing.Keyring.MAX_STATES
    assert check(signed())  # a signer's own ring agrees with the plain check


@given(st.sampled_from(["operator", "croprow-1", "stranger"]), st.integers(0, 40),
       st.integers(0, 255), st.booleans())  # fmt: skip
def test_a_keyring_check_refuses_what_parse_and_verify_refuse(
    source: str, position: int, flip: int, trusted: bool
) -> None:
    data = bytearray(signed("operator"))
    if position < len(data):
        data[position] ^= flip
    head = bytes(data)
    keys = {"operator": KEY} if trusted else {}
    ts, reason = signing.Keyring("default").check(keys, source, signing.COMMAND, KEY_EXPR, head,
                                                  PAYLOAD)  # fmt: skip
    try:
        parsed = signing.parse(head)
    except signing.SignatureError:
        assert ts == 0
        assert reason  # its own words (a name not ASCII: not the one it was sent as)
        return
    good = parsed.signer == source and trusted and check(head)
    assert (ts, reason == "") == ((parsed.ts_us, True) if good else (0, False))
    if parsed.signer != source:
        assert "but sent as" in reason


def test_a_framed_command_is_its_signature_in_front_of_its_payload() -> None:
    one, two = signing.Signer("op", KEY), signing.Signer("op", KEY)
    assert one.framed(KEY_EXPR, PAYLOAD, WALL) == signing.frame(two.sign(KEY_EXPR, PAYLOAD, WALL),
                                                                 PAYLOAD)  # fmt: skip


def test_a_signed_ack_from_a_keyring_verifies_as_a_plain_one() -> None:
    args = (KEY, "default", "1", "uav/1/ack/operator", PAYLOAD, WALL)
    assert signing.sign_ack(*args, signing.Keyring("default")) == signing.sign_ack(*args)


@given(st.binary(max_size=300))
def test_a_framed_command_splits_back_into_signature_and_payload(payload: bytes) -> None:
    signature = signed()
    data = signing.frame(signature, payload)
    assert data[:1] == signing.FRAMED
    assert signing.unframe(data) == (signature, payload)


@given(st.binary(max_size=80))
def test_a_broken_frame_raises_only_its_own_error(tail: bytes) -> None:
    with contextlib.suppress(signing.SignatureError):
        sig, _payload = signing.unframe(signing.FRAMED + tail)
        signing.parse(sig)


def test_a_command_framed_in_another_signature_format_is_named_as_such() -> None:
    data = b"\xc1U1" + bytes(60)
    with pytest.raises(signing.SignatureError, match="format 'U1' not understood"):
        signing.unframe(data)
