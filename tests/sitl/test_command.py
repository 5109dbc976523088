"""SITL's command line, homes and ports, and the readiness verdict (pure, no processes)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest
import sitl_standin

from fabric.messages import Gps, Home, Status
from vehicles.geo import latlon_to_offset
from vehicles.sitl import cli as sitl_cli
from vehicles.sitl import command
from vehicles.sitl.fleet import EEPROM, SitlAutopilots
from vehicles.sitl.readiness import Readiness

OPTIONS = command.SitlOptions(
    Path("/opt/ardupilot/build/sitl/bin/arducopter"),
    speedup=10.0,
    defaults=(Path("/opt/copter.parm"), Path("/opt/mine.parm")),
)


def test_the_command_line_is_sim_vehicles() -> None:
    inst = command.Instance(index=2, sysid=3, home=command.Home(-35.1, 149.2, 584.0, 90.0))
    assert command.argv(OPTIONS, inst, wipe=True) == [
        "/opt/ardupilot/build/sitl/bin/arducopter", "--model", "quad",
        "--home", "-35.1000000,149.2000000,584,90", "-I", "2", "--sysid", "3",
        "--speedup", "10", "--serial0", "tcp:0", "--defaults", "/opt/copter.parm,/opt/mine.parm",
        "--wipe",
    ]  # fmt: skip
    assert command.ports(2) == (5780, 5782, 5783)


def test_another_base_port_goes_before_the_instance() -> None:
    options = command.SitlOptions(Path("arducopter"), base_port=20000)
    out = command.argv(options, command.Instance(1, 2, command.Home()), wipe=False)
    assert out.index("--base-port") < out.index("-I")
    assert out[out.index("--base-port") + 1] == "20010"
    assert "--wipe" not in out
    assert "--defaults" not in out
    assert command.ports(1, 20000) == (20010, 20012, 20013)


def test_the_stand_in_reads_that_command_line_as_sitl_does() -> None:
    inst = command.Instance(index=4, sysid=5, home=command.Home(-35.3, 149.1, 600.0))
    words = command.argv(OPTIONS, inst, wipe=True)[1:]
    p = sitl_standin.parser()
    args = p.parse_args(sitl_standin.attached(p, words))
    assert (args.model, args.instance, args.sysid, args.speedup) == ("quad", 4, 5, 10.0)
    assert (args.serial0, args.wipe) == ("tcp:0", True)
    assert args.defaults == "/opt/copter.parm,/opt/mine.parm"
    assert args.home == "-35.3000000,149.1000000,600,0"  # a southern home is no option
    assert sitl_standin.serial0_port(args) == 5800
    short = p.parse_args(sitl_standin.attached(p, ["-I3", "-M", "quad", "-O", "-1,2,3,4"]))
    assert (short.instance, short.model, short.home) == (3, "quad", "-1,2,3,4")
    assert sitl_standin.serial0_port(short) == 5790


@pytest.mark.parametrize(
    ("text", "expected"),
    [("-35.3,149.1,584", command.Home(-35.3, 149.1, 584.0, 0.0)),
     ("10,20,30,450", command.Home(10.0, 20.0, 30.0, 90.0))],
)  # fmt: skip
def test_homes_parse(text: str, expected: command.Home) -> None:
    assert command.parse_home(text) == expected


@pytest.mark.parametrize("text", ["1,2", "a,b,c", "95,0,0", "1,2,3,4,5", "nan,1,2"])
def test_bad_homes_are_refused(text: str) -> None:
    with pytest.raises(ValueError, match=r"LAT,LON|range|finite"):
        command.parse_home(text)


def test_homes_are_spaced_east() -> None:
    first = command.Home(-35.0, 149.0, 10.0, 0.0)
    out = command.homes(first, 3, 8.0)
    for i, home in enumerate(out):
        north, east = latlon_to_offset(first.lat_deg, first.lon_deg, home.lat_deg, home.lon_deg)
        assert north == pytest.approx(0.0, abs=1e-6)
        assert east == pytest.approx(8.0 * i, abs=1e-6)
        assert home.alt_m == 10.0


def test_copter_parm_is_found_beside_the_binary(tmp_path: Path) -> None:
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    binary.touch()
    assert command.default_params(binary) is None
    parm = tmp_path / "ardupilot" / "Tools" / "autotest" / "default_params" / "copter.parm"
    parm.parent.mkdir(parents=True)
    parm.write_text("FRAME_CLASS 1\n")
    assert command.default_params(binary) == parm.resolve()


def test_wipe_only_where_an_instance_starts_for_the_first_time(tmp_path: Path) -> None:
    echo = tmp_path / "echo-args"
    echo.write_text('#!/bin/sh\necho "$@"\n')
    echo.chmod(0o755)
    options = command.SitlOptions(echo)
    homes = command.homes(command.Home(), 2, 5.0)
    (tmp_path / "run" / "2").mkdir(parents=True)
    (tmp_path / "run" / "2" / EEPROM).write_text("{}")  # instance 2 has run here before
    autopilots = SitlAutopilots(options, homes, tmp_path / "run")
    started = autopilots.start()
    for child in autopilots.children:
        child.popen.wait(10)
        child.stop()
    said = [Path(ap.log).read_text() for ap in started]
    assert "--wipe" in said[0]
    assert "--sysid 1" in said[0]
    assert "--wipe" not in said[1]
    assert "--sysid 2" in said[1]
    assert [ap.workdir for ap in started] == [tmp_path / "run" / "1", tmp_path / "run" / "2"]
    assert started[1].gcs == ("tcp:127.0.0.1:5772", "tcp:127.0.0.1:5773")


def test_the_agents_get_the_session_flags_but_not_the_listen_endpoint() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    sitl_cli.add_parser(sub)
    args = parser.parse_args(["sitl", "--binary", "x", "--fleet", "farm-2", "--connect",
                              "tcp/10.0.0.1:7447", "--listen", "tcp/0.0.0.0:7448",
                              "--no-multicast"])  # fmt: skip
    assert sitl_cli.session_argv(args) == [
        "--fleet", "farm-2", "--connect", "tcp/10.0.0.1:7447", "--no-multicast"]  # fmt: skip


def _feed(r: Readiness, **samples: object) -> str | None:
    out = None
    for topic, sample in samples.items():
        out = r.handle("1", topic, sample, 1.0) or out  # type: ignore[arg-type]
    return out


def test_readiness_needs_link_fix_home_and_prearm() -> None:
    r = Readiness(["1", "2"])
    assert r.pending() == {"1": "no status from its vehicle agent yet",
                           "2": "no status from its vehicle agent yet"}  # fmt: skip
    _feed(r, status=Status(link="lost"))
    assert "no autopilot link" in r.pending()["1"]
    _feed(r, status=Status(link="ok", last_text="PreArm: Need Position Estimate"),
          gps=Gps(fix_type=1))  # fmt: skip
    assert r.pending()["1"] == (
        'no 3D GPS fix yet (fix type 1) (autopilot: "PreArm: Need Position Estimate")'
    )
    _feed(r, gps=Gps(fix_type=3), home=Home(valid=False))
    assert r.pending()["1"].startswith("no home yet")
    _feed(r, status=Status(link="ok", prearm_ok=False), home=Home(valid=True))
    assert r.pending()["1"].startswith("prearm checks failing")
    assert _feed(r, status=Status(link="ok", prearm_ok=True)) == "1"
    assert list(r.pending()) == ["2"]
    assert not r.ready()
    assert r.handle("9", "status", Status(link="ok"), 1.0) is None  # not of this fleet


def test_an_autopilot_without_the_prearm_bit_is_ready_on_fix_and_home() -> None:
    r = Readiness(["1"])
    assert _feed(r, status=Status(link="ok"), gps=Gps(fix_type=6), home=Home(valid=True)) == "1"
    assert r.ready()
    assert math.isclose(r.ready_at["1"], 1.0)
