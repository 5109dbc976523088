"""The vehicles of one agent process: ids, endpoint steps, [[vehicle]] tables, by table."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import run_uav

from vehicles.agent import roster
from vehicles.agent.config import ConfigFileError


@pytest.mark.parametrize(
    ("text", "ids"),
    [
        ("1-5", ["1", "2", "3", "4", "5"]),
        ("1,3,7-9", ["1", "3", "7", "8", "9"]),
        ("alpha,bravo", ["alpha", "bravo"]),
        ("uav-1,uav-2", ["uav-1", "uav-2"]),  # a range is of two numbers only
        ("08-11", ["08", "09", "10", "11"]),  # the width kept
        ("7", ["7"]),
        ([1, 2, "x"], ["1", "2", "x"]),
    ],
)
def test_ids(text: object, ids: list[str]) -> None:
    assert roster.parse_ids(text) == ids


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("5-1", "runs backwards"),
        ("1,2,1", "given twice"),
        ("1-3,2", "given twice"),
        ("UAV", "invalid vehicle id"),
        ("1-5000", "more than 1024"),
        ({"id": 1}, "expected ids"),
    ],
)
def test_bad_ids(text: object, error: str) -> None:
    with pytest.raises(ConfigFileError, match=error):
        roster.parse_ids(text)


@pytest.mark.parametrize(
    ("ids", "offsets"),
    [
        (["1", "2", "3"], [0, 1, 2]),
        (["1", "3", "5"], [0, 2, 4]),  # SITL instances 0, 2, 4
        (["11", "12"], [0, 1]),
        (["a", "b", "c"], [0, 1, 2]),  # not numbers: their place in the list
        (["1", "b"], [0, 1]),
    ],
)
def test_offsets(ids: list[str], offsets: list[int]) -> None:
    assert roster.offsets(ids) == offsets


@pytest.mark.parametrize(
    ("pattern", "offset", "endpoint"),
    [
        ("tcp:127.0.0.1:5760+10", 0, "tcp:127.0.0.1:5760"),
        ("tcp:127.0.0.1:5760+10", 3, "tcp:127.0.0.1:5790"),
        ("udp:0.0.0.0:14550+1", 2, "udp:0.0.0.0:14552"),
        ("udpout:10.0.0.5:14550+10", 1, "udpout:10.0.0.5:14560"),
        ("tcp:127.0.0.1:5760", 4, "tcp:127.0.0.1:5760"),  # no step: as it is
        ("serial:/dev/ttyACM0:57600", 1, "serial:/dev/ttyACM0:57600"),
    ],
)
def test_expand(pattern: str, offset: int, endpoint: str) -> None:
    assert roster.expand(pattern, offset, "autopilot") == endpoint


@pytest.mark.parametrize(
    ("pattern", "error"),
    [
        ("serial:/dev/ttyUSB0:57600+1", "takes no step"),
        ("tcp:127.0.0.1:5760+x", "expected KIND:HOST:PORT"),
        ("tcp:127.0.0.1:65530+10", "past 65535"),
    ],
)
def test_bad_steps(pattern: str, error: str) -> None:
    with pytest.raises(ConfigFileError, match=error):
        roster.expand(pattern, 1, "autopilot")


def test_flags_alone_give_sitl_ports() -> None:
    configs = roster.load(None, "1-3", {"autopilot": "tcp:127.0.0.1:5760+10"})
    assert [(c.id, c.autopilot) for c in configs] == [
        ("1", "tcp:127.0.0.1:5760"), ("2", "tcp:127.0.0.1:5770"), ("3", "tcp:127.0.0.1:5780")
    ]  # fmt: skip
    assert roster.load(None, "1,2", {})[1].autopilot == "tcp:127.0.0.1:5770"  # the default


SWARM = """
autopilot = "tcp:127.0.0.1:5760+10"
log_path = "logs/flight-{id}.log"
gcs = ["udpout:127.0.0.1:14550+10"]

[safety]
ceiling_m = 60
radius_m = 300

[[vehicle]]
id = 1

[[vehicle]]
id = 2
system_id = 7
[vehicle.safety]
ceiling_m = 30

[[vehicle]]
id = "scout"
autopilot = "serial:/dev/ttyUSB0:57600"
"""


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "swarm.toml"
    path.write_text(text)
    return str(path)


def test_tables_layer_over_the_shared_settings(tmp_path: Path) -> None:
    c1, c2, scout = roster.load(write(tmp_path, SWARM), None, {})
    assert (c1.id, c2.id, scout.id) == ("1", "2", "scout")
    # the step counts by place in the list here, since "scout" is not a number
    assert (c1.autopilot, c2.autopilot) == ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770")
    assert scout.autopilot == "serial:/dev/ttyUSB0:57600"
    assert (c1.safety.ceiling_m, c2.safety.ceiling_m, scout.safety.ceiling_m) == (60, 30, 60)
    assert c2.safety.radius_m == 300  # the table changed only what it names
    assert (c1.system_id, c2.system_id) == (0, 7)
    assert c1.log_path == "logs/flight-1.log"
    assert scout.gcs == ["udpout:127.0.0.1:14570"]


def test_ids_pick_some_vehicles_and_flags_win(tmp_path: Path) -> None:
    path = write(tmp_path, SWARM)
    (c2,) = roster.load(path, "2", {"autopilot": "tcp:10.0.0.2:5760"})
    assert (c2.id, c2.autopilot, c2.safety.ceiling_m) == ("2", "tcp:10.0.0.2:5760", 30)
    c3, c4 = roster.load(path, "3-4", {})  # not in the file: the shared settings
    assert (c3.autopilot, c4.autopilot, c3.safety.ceiling_m) == (
        "tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770", 60)  # fmt: skip


def test_ids_in_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, 'ids = "1-4"\nautopilot = "udp:0.0.0.0:14550+10"\n')
    assert [c.autopilot for c in roster.load(path, None, {})][-1] == "udp:0.0.0.0:14580"
    assert roster.lists_vehicles({"ids": "1-4"})
    assert not roster.lists_vehicles({"id": "1"})


@pytest.mark.parametrize(
    ("text", "ids", "error"),
    [
        ('autopilot = "tcp:127.0.0.1:5760"', "1-2", "both on autopilot"),
        ('log_path = "/tmp/one.log"', "1-2", "share the flight log"),
        ('id = "1"\n[[vehicle]]\nid = 2', None, "has no `id`"),
        ('[[vehicle]]\nid = 1\nfleet = "b"', None, "fleet is the process's"),
        ("[[vehicle]]\nid = 1\n[[vehicle]]\nid = 1", None, "two \\[\\[vehicle\\]\\] tables"),
        ("[[vehicle]]\nceiling_m = 3", None, "without an `id`"),
        ("[[vehicle]]\nid = 1\nspeed = 3", None, "unknown field `speed`"),
        ("ids = []", None, "no vehicle to run"),
    ],
)
def test_refused(tmp_path: Path, text: str, ids: str | None, error: str) -> None:
    with pytest.raises(ConfigFileError, match=error):
        roster.load(write(tmp_path, text), ids, {})


@pytest.mark.parametrize(
    ("args", "error"),
    [
        (["--id", "1", "--ids", "1-2"], "not both"),
        (["--ids", "1-3", "--autopilot", "tcp:127.0.0.1:5760"], "both on autopilot"),
        (["--ids", "3-1"], "runs backwards"),
        (["--ids", "1-2", "--credentials", "certs/vehicle-1"], "credentials name one vehicle"),
    ],
)
def test_cli_errors_are_one_line(args: list[str], error: str) -> None:
    proc = run_uav("vehicle", *args, "--no-multicast", timeout_s=30)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert error in line
