"""The files in deploy/ load and name things that exist: the example Pi configs, the
systemd units (checked by systemd-analyze when it is installed)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT

from fabric import node_config
from fabric.cli import build_parser
from vehicles.agent import config

DEPLOY = ROOT / "deploy"
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
INSTALLED_UAV = "/opt/uav-fabric/.venv/bin/uav"


def test_the_example_pi_config_runs_the_vehicle_agent_and_two_agents() -> None:
    config = node_config.load(str(DEPLOY / "pi" / "pi.toml"))
    programs = node_config.programs(config, DEPLOY / "pi")
    assert [p.name for p in programs] == ["vehicle", "croprow", "ndvi"]
    assert programs[0].argv[-2:] == ("--config", str(DEPLOY / "pi" / "vehicle-1.toml"))
    assert programs[1].env["UAV_CREDENTIALS"] == str(DEPLOY / "pi" / "certs" / "croprow-1")
    assert {p.env["UAV_CONNECT"] for p in programs} == {"tls/192.168.1.10:7447"}
    croprow, ndvi = programs[1:]
    assert (croprow.mission, croprow.restart) == (True, "on-failure")  # flies once
    assert (ndvi.mission, ndvi.restart) == (False, "on-failure")
    assert programs[0].stop_last  # the vehicle agent stops after the agents


def test_the_example_vehicle_config_loads_with_an_allow_list() -> None:
    cfg = config.load(str(DEPLOY / "pi" / "vehicle-1.toml"))
    assert cfg.id == "1"
    assert "arm" not in cfg.access.commands["croprow-1"]
    assert set(cfg.access.sources) == {"operator", "croprow-1", "ndvi-1"}


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_units_run_uav_subcommands_that_exist(unit: Path) -> None:
    text = unit.read_text()
    exec_start = re.search(r"^ExecStart=(.*(?:\\\n.*)*)", text, re.M)
    assert exec_start is not None
    argv = exec_start.group(1).replace("\\\n", " ").split()
    assert argv[0] == INSTALLED_UAV
    with pytest.raises(SystemExit) as exited:  # `uav <sub> --help` exits 0 if <sub> exists
        build_parser().parse_args([argv[1], "--help"])
    assert exited.value.code == 0
    assert "Restart=" in text
    assert "User=uav" in text


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_units_pass_systemd_analyze_verify(unit: Path, tmp_path: Path) -> None:
    uav = Path(sys.executable).parent / "uav"
    name = unit.name.replace("@.", "@1.")
    (tmp_path / name).write_text(unit.read_text().replace(INSTALLED_UAV, str(uav)))
    done = subprocess.run(["systemd-analyze", "verify", str(tmp_path / name)],
                          capture_output=True, text=True, check=False, timeout=60)  # fmt: skip
    problems = [ln for ln in done.stderr.splitlines() if unit.stem.rstrip("@") in ln]
    assert done.returncode == 0, done.stderr
    assert not problems, done.stderr


def test_the_agent_unit_example_env_names_the_agent() -> None:
    env = dict(
        line.split("=", 1)
        for line in (DEPLOY / "pi" / "agent-croprow-1.env").read_text().splitlines()
        if line and not line.startswith("#")
    )
    assert env["AGENT"] == "croprow"
    assert env["AGENT_ARGS"].split()[:2] == ["--vehicle", "1"]


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_units_never_ignore_a_missing_environment_file(unit: Path) -> None:
    """Fail closed: a unit whose /etc/uav/uav.env is missing does not start, rather than
    start a vehicle agent without UAV_CONNECT (systemd skips a ``-``-prefixed file)."""
    files = re.findall(r"^EnvironmentFile=(.*)$", unit.read_text(), re.M)
    assert not [f for f in files if f.startswith("-")]


@pytest.mark.parametrize("unit", ["uav-vehicle@.service", "uav-agent@.service"])
def test_per_process_units_require_the_session_environment(unit: str) -> None:
    text = (DEPLOY / "systemd" / unit).read_text()
    assert "EnvironmentFile=/etc/uav/uav.env" in text.splitlines()
    env = (DEPLOY / "pi" / "uav.env").read_text()
    assert re.search(r"^UAV_CONNECT=tls/", env, re.M)
