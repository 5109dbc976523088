"""deploy/README.md's secure setup, as a user runs it: certificates made with `uav certs`
(TLS only, no logins), the router, `uav sim`, vehicle agent 1 by hand and vehicle agent 2
plus a watcher under `uav run`, which restarts the vehicle agent when it is killed."""

from __future__ import annotations

import json
import os
import re
import signal

import pytest
import zenoh
from secure_fleet import Observer, SecureFleet
from support import run_uav

from fabric import keys, messages
from fabric.discovery import Directory
from fabric.messages import Command

pytestmark = pytest.mark.integration
FLEET = {"logins": False, "cli": True}


def test_the_cli_made_a_tls_only_fleet(secure: SecureFleet) -> None:
    listing = run_uav("certs", "--dir", str(secure.authority.dir), "ls")
    assert listing.returncode == 0, listing.stderr
    names = [line.split()[0] for line in listing.stdout.splitlines()]
    assert names == ["croprow", "ndvi", "operator", "router", "vehicle-1", "vehicle-2", "viewer"]
    assert "+login" not in listing.stdout
    assert not (secure.authority.node_dir("router") / "passwords").exists()
    assert "usernames" not in secure.authority.config_path.read_text()


def test_operator_and_viewer_commands_take_credentials(secure: SecureFleet) -> None:
    done = run_uav("send", "1", "get_position", "--json", *secure.cli_args("operator"))
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] == "done"
    seen = run_uav("ls", "--json", *secure.cli_args("viewer"))
    assert seen.returncode == 0, seen.stderr
    assert json.loads(seen.stdout)["vehicles"] == ["1", "2"]
    refused = run_uav("ls", "--connect", secure.endpoint)
    assert refused.returncode == 2
    assert "no credentials" in refused.stderr


def test_an_agent_arm_is_dropped_without_logins_too(
    secure: SecureFleet, observer: Observer
) -> None:
    before = observer.state("1")
    with secure.session("croprow") as zs:
        cmd = Command(id="tls-only-arm", source="croprow", args={})
        zs.put(keys.cmd("1", "arm"), messages.encode(cmd),
               congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        assert list(zs.get(keys.state("1"), timeout=5))
    observer.barrier("1")
    assert observer.acks_of({"tls-only-arm"}) == []
    assert observer.state("1") == before


def test_only_the_operator_may_start_a_mission(secure: SecureFleet, observer: Observer) -> None:
    with secure.session("croprow") as zs:  # a mission agent may not start itself
        cmd = Command(id="self-start", source="croprow", args={})
        zs.put(keys.cmd("1", "start_mission"), messages.encode(cmd),
               congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        assert list(zs.get(keys.state("1"), timeout=5))
    observer.barrier("1")
    assert observer.acks_of({"self-start"}) == []
    done = run_uav("send", "1", "start_mission", "--json", *secure.cli_args("operator"))
    assert done.returncode == 0, done.stderr
    start = json.loads(done.stdout)
    assert start["status"] == "done"
    status = observer.client.state("1").status
    assert status.mission_start == start["id"]


def test_uav_run_restarts_a_killed_vehicle_agent(secure: SecureFleet, observer: Observer) -> None:
    run = secure.procs["run"]
    run.wait_for(r"\[watch\] \+ vehicle 2")  # the watcher runs with the viewer's certificate
    pid = int(run.wait_for(r"started vehicle pid (\d+)").group(1))
    with secure.session("operator") as zs:
        changes: list[tuple[str, str, bool]] = []
        directory = Directory(zs, lambda *change: changes.append(change))
        assert directory.wait_for(lambda v, _a: "2" in v, 10)
        os.kill(pid, signal.SIGKILL)
        assert directory.wait_for(lambda v, _a: "2" not in v, 10)
        restarted = run.wait_for(r"started vehicle pid (\d+) \(restart 1\)", timeout_s=20)
        assert int(restarted.group(1)) != pid
        assert directory.wait_for(lambda v, _a: "2" in v, 20)
        directory.close()
    assert ("vehicle", "2", False) in changes
    assert re.search(r"vehicle exited with code -9; restart in", "\n".join(run.lines))
    assert observer.client.send("2", "get_state").wait(timeout_s=20).status == "done"
    run.wait_for(r"\[watch\] - vehicle 2")
