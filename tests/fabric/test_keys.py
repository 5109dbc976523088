"""Keys: build and parse every key of the DESIGN table; ids validated."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fabric import keys
from fabric.errors import InvalidKeyError

IDS = st.from_regex(r"[a-z0-9][a-z0-9-]{0,31}", fullmatch=True)
NAMES = st.from_regex(r"[a-z0-9][a-z0-9_-]{0,31}", fullmatch=True)


@pytest.mark.parametrize(
    ("built", "expected"),
    [
        (keys.cmd("1", "takeoff"), "uav/1/cmd/takeoff"),
        (keys.cmd("*", "rtl"), "uav/*/cmd/rtl"),
        (keys.cmd_subscription("uav-7"), "uav/uav-7/cmd/*"),
        (keys.ack("1", "croprow"), "uav/1/ack/croprow"),
        (keys.telemetry("1", "position"), "uav/1/telemetry/position"),
        (keys.telemetry("*"), "uav/*/telemetry/*"),
        (keys.state("1"), "uav/1/state"),
        (keys.camera("1", "rgb"), "uav/1/camera/rgb"),
        (keys.data("1", "ndvi", "reading"), "uav/1/data/ndvi/reading"),
        (keys.vehicle_alive("1"), "uav/1/alive"),
        (keys.agent_alive("ndvi"), "agents/ndvi/alive"),
        (keys.mavlink_from("1"), "uav/1/mavlink/from"),
        (keys.mavlink_to("*"), "uav/*/mavlink/to"),
    ],
)
def test_build(built: str, expected: str) -> None:
    assert built == expected


@pytest.mark.parametrize(
    ("key", "parsed"),
    [
        ("uav/1/cmd/set_position", keys.Key("cmd", "1", "set_position")),
        ("uav/a-b/ack/operator", keys.Key("ack", "a-b", "operator")),
        ("uav/1/telemetry/gps", keys.Key("telemetry", "1", "gps")),
        ("uav/1/state", keys.Key("state", "1")),
        ("uav/1/alive", keys.Key("alive", "1")),
        ("uav/1/camera/nir", keys.Key("camera", "1", "nir")),
        ("uav/1/data/croprow/rows", keys.Key("data", "1", "rows", "croprow")),
        ("agents/ndvi/alive", keys.Key("agent_alive", agent="ndvi")),
        ("uav/1/mavlink/from", keys.Key("mavlink", "1", "from")),
        ("uav/2/mavlink/to", keys.Key("mavlink", "2", "to")),
    ],
)
def test_parse(key: str, parsed: keys.Key) -> None:
    assert keys.parse(key) == parsed


@pytest.mark.parametrize(
    "key",
    [
        "uav/1/cmd/ARM",  # upper case would slip past an ACL on uav/*/cmd/arm
        "uav/1/cmd",
        "uav/1/cmd/a/b",
        "uav/UAV1/state",
        "uav/-1/state",
        "uav/1/telemetry/nonsense",
        "uav/1/data/ndvi",
        "uav/1/mavlink/sideways",
        "uav/1/mavlink",
        "other/1/state",
        "agents/x/y",
        "",
        "uav/" + "a" * 33 + "/state",
    ],
)
def test_parse_refuses(key: str) -> None:
    with pytest.raises(InvalidKeyError):
        keys.parse(key)


@pytest.mark.parametrize("bad", ["", "A", "a_b", "-a", "a" * 33, "a/b", "a*", "ü"])
def test_invalid_ids(bad: str) -> None:
    with pytest.raises(InvalidKeyError, match="invalid vehicle id"):
        keys.validate_id(bad)


def test_unknown_topic_names_the_choices() -> None:
    with pytest.raises(InvalidKeyError, match="position"):
        keys.telemetry("1", "speed")


@given(IDS, NAMES)
def test_cmd_round_trip(vehicle: str, name: str) -> None:
    assert keys.parse(keys.cmd(vehicle, name)) == keys.Key("cmd", vehicle, name)


@given(IDS, IDS, NAMES)
def test_data_round_trip(vehicle: str, agent: str, topic: str) -> None:
    assert keys.parse(keys.data(vehicle, agent, topic)) == keys.Key("data", vehicle, topic, agent)


@given(st.text(max_size=80))
def test_parse_raises_only_its_own_error(text: str) -> None:
    with contextlib.suppress(InvalidKeyError):
        keys.parse(text)
