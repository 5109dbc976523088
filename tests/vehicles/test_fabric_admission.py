"""Which ground-station MAVLink from ``uav/<id>/mavlink/to`` reaches the autopilot (the
vehicle side, sans IO): nothing in read mode; in control mode unsigned puts only in the
open setup, signed ones only from a trusted ground station, fresh, on their own key."""

from __future__ import annotations

import pytest

from fabric import keys, signing
from vehicles.agent.config import Authority, SourcePolicy, VehicleConfig, replace
from vehicles.agent.fabricport import Admission, mode_of
from vehicles.mavlink import Codec

GCS_KEY, AGENT_KEY = bytes(range(32)), bytes(range(32, 64))  # fixed: test ids stay stable
KEY = keys.mavlink_to("1")
WALL = 1_700_000_000.0
FRAMES = Codec(255, 190).pack("HEARTBEAT") + Codec(255, 190).pack("PARAM_REQUEST_LIST")
SECURE = Authority(anonymous=False, sources={
    "operator": SourcePolicy(key=GCS_KEY.hex(), gcs=True),
    "croprow": SourcePolicy(key=AGENT_KEY.hex(), commands=["move_by"]),
})  # fmt: skip


def signed(source: str, key: bytes, wall: float = WALL + 1, on: str = KEY) -> bytes:
    signer = signing.Signer(source, key)
    return signing.frame(signer.sign(on, FRAMES, wall), FRAMES)


def admission(authority: Authority = SECURE, control: bool = True) -> Admission:
    return Admission(authority, ["operator"], "default", WALL, control)


def test_read_mode_refuses_everything() -> None:
    gate = admission(Authority(), control=False)
    assert gate.admit(KEY, FRAMES, WALL)[0] == b""
    assert gate.admit(KEY, signed("operator", GCS_KEY), WALL)[1].endswith("mode = read)")


def test_the_open_setup_takes_unsigned_mavlink() -> None:
    assert admission(Authority()).admit(KEY, FRAMES, WALL) == (FRAMES, "")


def test_the_secure_setup_takes_only_a_trusted_ground_stations_signature() -> None:
    gate = admission()
    assert "unsigned MAVLink" in gate.admit(KEY, FRAMES, WALL + 1)[1]
    assert gate.admit(KEY, signed("operator", GCS_KEY), WALL + 1) == (FRAMES, "")
    frames, reason = gate.admit(KEY, signed("croprow", AGENT_KEY), WALL + 1)
    assert (frames, reason) == (b"", "'croprow' is not a ground station this vehicle trusts")
    assert (gate.taken, gate.refused) == (1, 2)


@pytest.mark.parametrize(
    ("payload", "why"),
    [
        (signed("operator", AGENT_KEY), "does not verify"),  # the wrong secret
        (signed("operator", GCS_KEY, on=keys.mavlink_to("2")), "does not verify"),
        (signed("operator", GCS_KEY, on=keys.cmd("1", "arm")), "does not verify"),
        (signed("operator", GCS_KEY, wall=WALL - 60), "behind this vehicle's clock"),
        (signed("operator", GCS_KEY)[:12], "too short"),
    ],
)
def test_forged_moved_old_or_broken_signatures_are_refused(payload: bytes, why: str) -> None:
    frames, reason = admission().admit(KEY, payload, WALL + 1)
    assert frames == b""
    assert why in reason


def test_a_replayed_put_is_refused() -> None:
    gate = admission()
    put = signed("operator", GCS_KEY)
    assert gate.admit(KEY, put, WALL + 1)[1] == ""
    assert "replayed" in gate.admit(KEY, put, WALL + 1)[1]


def test_auto_is_control_only_when_commands_must_be_signed() -> None:
    config = VehicleConfig(id="1")
    assert mode_of(config) == "read"
    assert mode_of(replace(config, authority=SECURE)) == "control"
    off = replace(config, mavlink_fabric=type(config.mavlink_fabric)(mode="off"))
    assert mode_of(off) == "off"
