"""`uav run` as a real process: it starts every program, restarts one that is killed,
honours restart policies, SIGKILLs a program that ignores SIGTERM, and leaves nothing
running when it stops."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
from support import UAV, Proc, run_uav

pytestmark = pytest.mark.integration
PY = sys.executable


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _config(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "pi.toml"
    path.write_text("[restart]\ninitial_s = 0.1\nmax_s = 0.4\nstop_timeout_s = 2\n" + body)
    return path


def test_uav_run_restarts_what_dies_and_stops_everything(tmp_path: Path) -> None:
    marker = tmp_path / "runs"
    config = _config(
        tmp_path,
        f"""
[session]
env = {{ MARKER = "{marker}" }}
[[agents]]
name = "watch"
command = ["uav", "ls", "--watch", "--no-multicast"]
[[agents]]
name = "once"
command = ["{PY}", "-c", "import os; open(os.environ['MARKER'], 'a').write('x')"]
restart = "on-failure"
[[agents]]
name = "flaky"
command = ["{PY}", "-c", "import sys; print('flaky up', flush=True); sys.exit(3)"]
restart = "on-failure"
""",
    )
    run = Proc([*UAV, "run", "--config", str(config)])
    try:
        pid = int(run.wait_for(r"started watch pid (\d+)").group(1))
        run.wait_for(r"once exited with code 0$")
        run.wait_for(r"started flaky pid \d+ \(restart 3\)")  # kept restarting, backing off
        assert "[flaky] flaky up" in run.lines
        os.kill(pid, signal.SIGKILL)
        run.wait_for(r"watch exited with code -9; restart in")
        new_pid = int(run.wait_for(r"started watch pid (\d+) \(restart 1\)").group(1))
        assert new_pid != pid
        assert _alive(new_pid)
        run.signal(signal.SIGTERM)
        assert run.popen.wait(timeout=20) == 0
        run.wait_for(r"SIGTERM: stopping")
        run.wait_for(r"watch exited with code")
        assert not _alive(new_pid)
        assert marker.read_text() == "x"  # exit 0 under on-failure: run once
    finally:
        run.stop()


def test_a_program_that_ignores_sigterm_is_killed(tmp_path: Path) -> None:
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); " \
               "print('ready', flush=True); time.sleep(600)"  # fmt: skip
    config = _config(
        tmp_path,
        f"""
[[agents]]
name = "stubborn"
command = ["{PY}", "-c", "{stubborn}"]
""",
    )
    run = Proc([*UAV, "run", "--config", str(config)])
    try:
        pid = int(run.wait_for(r"started stubborn pid (\d+)").group(1))
        run.wait_for(r"\[stubborn\] ready")
        run.signal(signal.SIGINT)
        assert run.popen.wait(timeout=20) == 0
        run.wait_for(r"stubborn did not stop in 2 s: SIGKILL")
        assert not _alive(pid)
    finally:
        run.stop()


def test_dry_run_prints_the_vehicle_agent_and_agents_with_their_session(tmp_path: Path) -> None:
    (tmp_path / "certs").mkdir()
    config = _config(
        tmp_path,
        """
[session]
connect = ["tls/192.168.1.10:7447"]
credentials = "certs/vehicle-1"
[vehicle]
config = "vehicle-1.toml"
[[agents]]
name = "croprow"
command = ["uav", "agent", "croprow", "--vehicle", "1"]
credentials = "/etc/uav/certs/croprow-1"
""",
    )
    done = run_uav("run", "--config", str(config), "--dry-run")
    assert done.returncode == 0, done.stderr
    vehicle, croprow = done.stdout.splitlines()
    assert vehicle.startswith("vehicle [always]: UAV_CONNECT=tls/192.168.1.10:7447 "
                              f"UAV_CREDENTIALS={tmp_path}/certs/vehicle-1 ")  # fmt: skip
    assert vehicle.endswith(f"-m fabric.cli vehicle --config {tmp_path}/vehicle-1.toml")
    assert "UAV_CREDENTIALS=/etc/uav/certs/croprow-1" in croprow
    assert croprow.endswith("-m fabric.cli agent croprow --vehicle 1")


@pytest.mark.parametrize(
    ("body", "error"),
    [
        ("", "nothing to run"),
        ("[[agents]]\nname = 'x'\ncommand = []\n", "length >= 1"),
        ("[vehicle]\nconfg = 'typo.toml'\n", "unknown field `confg`"),
        ("[[agents]]\nname = 'x'\ncommand = ['y']\nrestart = 'sometimes'\n", "restart"),
        (
            "[[agents]]\nname = 'croprow'\ncommand = ['uav', 'agent', 'croprow', '--vehicle', '1']"
            "\nrestart = 'always'\n",
            'croprow: restart = "always" is refused for a mission agent',
        ),
    ],
)
def test_a_bad_run_config_is_one_line_naming_the_field(
    tmp_path: Path, body: str, error: str
) -> None:
    done = run_uav("run", "--config", str(_config(tmp_path, body)))
    assert done.returncode == 2
    assert done.stderr.startswith("uav: error: ")
    assert error in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
