"""`uav sim`'s parameters and MAVLink signing, driven by plain pymavlink clients (and by
MAVProxy where one is installed: ``UAV_MAVPROXY=/path/to/mavproxy.py``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from sim import test_sim_integration as base
from sim.test_sim_integration import GUIDED, RTL, Client, streams, take_off

from fabric import signing
from vehicles.sim.paramtable import PARAMS

pytestmark = pytest.mark.integration
KEY = bytes(range(32))
start_sim = base.start_sim  # the fixtures
clients = base.clients


def load_all(c: Client) -> dict[str, Any]:
    """PARAM_REQUEST_LIST, then every PARAM_VALUE until each index came once."""
    c.conn.mav.param_request_list_send(c.sysid, 1)
    got: dict[int, Any] = {}
    count = None
    deadline = time.monotonic() + 30
    while (count is None or len(got) < count) and time.monotonic() < deadline:
        msg = c.recv()
        if msg is None or msg.get_type() != "PARAM_VALUE":
            continue
        assert msg.param_index not in got, f"index {msg.param_index} twice"
        count = msg.param_count
        got[msg.param_index] = msg
    assert count is not None
    assert sorted(got) == list(range(count))
    return {m.param_id: m for m in got.values()}


def param_set(c: Client, name: str, value: float) -> None:
    c.conn.mav.param_set_send(c.sysid, 1, name.encode(), value, 9)


def test_pymavlink_loads_every_parameter_reads_one_sets_rtl_alt(
    start_sim: Any, clients: Any
) -> None:
    [urls] = start_sim(speedup=10.0, uav=True)
    c = clients(urls[0])
    streams(c)
    params = load_all(c)
    assert len(params) == len(PARAMS)
    assert params["RTL_ALT_M"].param_value == 15.0
    assert params["MAV_SYSID"].param_type == 4
    c.conn.mav.param_request_read_send(1, 1, b"WP_SPD", -1)
    assert c.wait("PARAM_VALUE", lambda m: m.param_id == "WP_SPD").param_value == 10.0
    param_set(c, "NO_SUCH_PARAM", 3.0)
    param_set(c, "RTL_ALT_M", 12.0)
    echo = c.wait("PARAM_VALUE", lambda m: m.param_id in ("NO_SUCH_PARAM", "RTL_ALT_M"))
    assert (echo.param_id, echo.param_value, echo.param_index) == ("RTL_ALT_M", 12.0, 65535)
    take_off(c, 5.0)
    c.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4800)
    assert c.command(176, 1, RTL) == 0
    top = c.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 11_700, timeout_s=60)
    assert top.relative_alt < 12_400
    c.wait("HEARTBEAT", lambda m: not m.base_mode & 128, timeout_s=120)  # landed, disarmed


def sign(c: Client, key: bytes, initial_timestamp: int | None = None) -> Client:
    c.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: True,
                         initial_timestamp=initial_timestamp)  # fmt: skip
    return c


def arm_refused(bad: Client, good: Client) -> bool:
    """``bad`` sends an arm; ``good`` (signed) then makes a round trip: by its answer the
    simulator has read the arm too, so any ack for it is already on ``bad``'s socket."""
    bad.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    good.conn.mav.param_request_read_send(1, 1, b"RTL_ALT_M", -1)
    good.wait("PARAM_VALUE", lambda m: m.param_id == "RTL_ALT_M")
    beat = good.wait("HEARTBEAT")
    while (msg := bad.recv(0.1)) is not None:
        if msg.get_type() == "COMMAND_ACK" and msg.command == 400:
            return False
    return not beat.base_mode & 128


def connected(connect: Any, url: str) -> Client:
    """A client on ``url`` once the port is free again (a port takes one client)."""
    for _ in range(20):
        c = connect(url)
        if c.recv(1.0) is not None:
            return c
        c.close()
    raise AssertionError(f"{url} stayed busy")


def test_keyed_sim_ignores_unsigned_forged_and_old_messages(
    start_sim: Any, clients: Any, tmp_path: Path
) -> None:
    key_file = tmp_path / "mavlink.key"
    signing.write_key(key_file, KEY)
    [urls] = start_sim("--mavlink-key", str(key_file), speedup=5.0, uav=True)
    good = sign(clients(urls[1]), KEY)  # SERIAL1: signatures required (not on SERIAL0)
    streams(good)
    good.until_boot(3500)
    for key, stamp in ((None, None), (bytes(range(1, 33)), None), (KEY, 1)):
        bad = connected(clients, urls[2])  # unsigned, forged, a timestamp of 2015
        if key is not None:
            sign(bad, key, stamp)
        assert arm_refused(bad, good)
        bad.close()
    good.wait("HEARTBEAT", lambda m: not m.base_mode & 128)
    assert good.command(176, 1, GUIDED) == 0
    assert good.command(400, 1) == 0
    good.wait("HEARTBEAT", lambda m: m.base_mode & 128)
    assert good.conn.mav.signing.goodsig_count > 0  # the sim signs what it sends


def mavproxy() -> str | None:
    return os.environ.get("UAV_MAVPROXY") or shutil.which("mavproxy.py")


@pytest.mark.skipif(mavproxy() is None, reason="MAVProxy not installed (UAV_MAVPROXY=...)")
def test_mavproxy_loads_the_parameters_and_sets_one(start_sim: Any, tmp_path: Path) -> None:
    [urls] = start_sim(speedup=5.0, uav=True)
    script = "param show RTL_ALT_M\nparam set RTL_ALT_M 22\n"
    feeder = f"sleep 15; printf '{script}'; sleep 3; printf 'param show RTL_ALT_M\\n'; sleep 2"
    with subprocess.Popen(["sh", "-c", feeder], stdout=subprocess.PIPE) as feed:
        done = subprocess.run(
            [str(mavproxy()), "--master", urls[1], "--state-basedir", str(tmp_path)],
            stdin=feed.stdout, capture_output=True, text=True, timeout=60, cwd=tmp_path,
            check=False,
        )  # fmt: skip
    out = done.stdout
    assert f"Received {len(PARAMS)} parameters" in out, out[-2000:]
    assert "RTL_ALT_M        15.0" in out, out[-2000:]
    assert "RTL_ALT_M        22.0" in out, out[-2000:]
