"""`uav sitl` against the SITL stand-in: real processes, a router, real MAVLink."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sitl.processes import processes_of
from support import UAV, Proc, run_uav

from fabric.client import Client
from fabric.session import Profile, open_session
from vehicles import mavlink as mav
from vehicles.sitl.harness import free_base_port

pytestmark = pytest.mark.integration


def heartbeat_sysid(port: int, timeout_s: float = 10.0) -> int:
    """The system id of the first HEARTBEAT on a SITL serial port."""
    codec = mav.Codec(255, 190)
    deadline = time.monotonic() + timeout_s
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        while time.monotonic() < deadline:
            for msg in codec.parse(sock.recv(4096)):
                if msg.get_type() == "HEARTBEAT":
                    return int(msg.get_srcSystem())
    raise AssertionError(f"no heartbeat on port {port}")


def read_param(port: int, name: str, timeout_s: float = 10.0) -> float:
    """A parameter's value read over a SITL serial port, as a ground station reads it."""
    codec = mav.Codec(255, 190)
    deadline = time.monotonic() + timeout_s
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as sock:
        sock.sendall(codec.pack("PARAM_REQUEST_READ", target_system=0, target_component=0,
                                param_id=name.encode(), param_index=-1))  # fmt: skip
        while time.monotonic() < deadline:
            for msg in codec.parse(sock.recv(4096)):
                if msg.get_type() == "PARAM_VALUE" and mav.text_of(msg.param_id) == name:
                    return float(msg.param_value)
    raise AssertionError(f"no PARAM_VALUE {name} on port {port}")


def wait_gone(pids: list[int], timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    left = pids
    while left and time.monotonic() < deadline:
        left = [p for p in left if Path(f"/proc/{p}").exists()]
        time.sleep(0.1)  # polling /proc: nothing to wait on
    return left


def test_two_sitl_copters_get_ready_and_stop_on_ctrl_c(
    router: str, standin: Path, copter_parm: Path, tmp_path: Path
) -> None:
    base = free_base_port(2)
    work = tmp_path / "work"
    port_file = tmp_path / "ports.json"
    proc = Proc([*UAV, "sitl", "--count", "2", "--binary", str(standin), "--defaults",
                 str(copter_parm), "--speedup", "5", "--base-port", str(base), "--workdir",
                 str(work), "--port-file", str(port_file), "--connect", router,
                 "--no-multicast"])  # fmt: skip
    try:
        proc.wait_for("^ready$", 60)
        for vid, port in (("1", base), ("2", base + 10)):
            line = proc.wait_for(rf"^vehicle {vid} sysid {vid} instance {int(vid) - 1} ").string
            assert f"agent on tcp:127.0.0.1:{port}," in line
            assert f"ground station on tcp:127.0.0.1:{port + 2} (SERIAL1)" in line
            assert f"tcp:127.0.0.1:{port + 3} (SERIAL2)" in line
            assert f"SITL in {work / vid}" in line
            proc.wait_for(rf"^vehicle {vid} ready to arm \(")
            assert heartbeat_sysid(port + 2) == int(vid)  # the spare port a GCS would use
            sitl_log = (work / vid / "sitl.log").read_text()
            assert f"Setting MAV_SYSID={vid}" in sitl_log
            assert f"SERIAL0 on TCP port {port}" in sitl_log
            stored = json.loads((work / vid / "eeprom.bin").read_text())
            assert stored["RTL_ALT_M"] == 12.0  # --defaults reached the autopilot ...
            assert read_param(port + 3, "RTL_ALT_M") == 12.0  # ... and are in effect
        listed = json.loads(port_file.read_text())["vehicles"]
        assert [v["gcs"][0] for v in listed] == [
            f"tcp:127.0.0.1:{p + 2}" for p in (base, base + 10)
        ]
        with open_session(Profile(mode="client", connect=(router,), multicast=False)) as zs:
            states = Client(zs, "check").states("*", timeout_s=5.0)
        assert {v: (s.status.link, s.home.valid) for v, s in states.items()} == {
            "1": ("ok", True), "2": ("ok", True)}  # fmt: skip
        children = processes_of(str(work)) + processes_of(f"--autopilot tcp:127.0.0.1:{base}")
        children += processes_of(f"--autopilot tcp:127.0.0.1:{base + 10}")
        children = sorted(set(children) - {proc.popen.pid})
        assert len(children) == 4  # two SITL instances, two vehicle agents
        proc.signal(signal.SIGINT)  # Ctrl-C: the terminal signals uav sitl's group only
        assert proc.popen.wait(30) == 0
        assert proc.lines[-1] == "stopped"
        assert wait_gone(children) == []
    finally:
        proc.stop()


def test_a_sitl_that_cannot_start_is_one_error_and_leaves_nothing(
    router: str, standin: Path, tmp_path: Path
) -> None:
    base = free_base_port(1)
    work = tmp_path / "work"
    result = run_uav("sitl", "--binary", str(standin), "--model", "zeppelin", "--base-port",
                     str(base), "--workdir", str(work), "--connect", router, "--no-multicast",
                     timeout_s=60)  # fmt: skip
    assert result.returncode == 2
    assert "uav: error: sitl-1 exited with code 1" in result.stderr
    assert "Vehicle model (zeppelin) not found" in result.stderr
    assert "Traceback" not in result.stderr
    assert processes_of(str(work)) == []
    assert processes_of(f"--autopilot tcp:127.0.0.1:{base}") == []


@pytest.mark.parametrize(
    ("args", "says"),
    [(["--binary", "/nonexistent/arducopter"], "not an executable file"),
     (["--binary", sys.executable, "--count", "0"], "--count must be 1..254"),
     (["--binary", sys.executable, "--home", "1,2"], "expected LAT,LON,ALT[,HDG]")],
)  # fmt: skip
def test_bad_arguments_are_one_line(args: list[str], says: str) -> None:
    result = run_uav("sitl", *args, "--no-multicast")
    assert result.returncode == 2
    assert says in result.stderr
    assert "Traceback" not in result.stderr


def test_the_stand_in_rejects_what_arducopter_rejects(standin: Path) -> None:
    bad = subprocess.run([str(standin), "--model", "quad", "--no-such-flag"],
                         capture_output=True, text=True, timeout=30, check=False)  # fmt: skip
    assert bad.returncode == 1
    assert "--no-such-flag" in bad.stdout
    removed = subprocess.run([str(standin), "--model", "quad", "--uartC", "tcp:1"],
                             capture_output=True, text=True, timeout=30, check=False)  # fmt: skip
    assert removed.returncode == 1
    assert "Use --serialN instead" in removed.stdout
    sysid = subprocess.run([str(standin), "--model", "quad", "--sysid", "0"],
                           capture_output=True, text=True, timeout=30, check=False)  # fmt: skip
    assert sysid.returncode == 1
    assert "SYSID greater than 0" in sysid.stderr


def test_the_stand_in_ends_with_its_parent(standin: Path, tmp_path: Path) -> None:
    base = free_base_port(1)
    out = tmp_path / "standin.out"
    script = (f'cd {tmp_path} && "{standin}" --model quad --base-port {base} --serial0 tcp:0 '
              f'> {out} 2>&1 & echo "child $!"; '
              f'until grep -q "SERIAL0 on TCP port {base}" {out}; do sleep 0.1; done')  # fmt: skip
    parent = Proc(["sh", "-c", script])  # ends as soon as its SITL listens
    try:
        pid = int(parent.wait_for(r"^child (\d+)").group(1))
        assert parent.popen.wait(30) == 0
        assert wait_gone([pid]) == []  # the SITL it started ends with it
    finally:
        parent.stop()
    assert "parent process ended" in out.read_text()
