"""What `uav send` tells while a command runs (fabric.progress), and the default timeouts
that fit each command (fabric.timeouts): tables, no IO."""

from __future__ import annotations

import io

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fabric import timeouts
from fabric.cli_send import EVERY_S, Reporter
from fabric.messages import Ack, Home, Position, Status, VehicleState
from fabric.progress import Progress, body_target

HOME = Home(lat_deg=-35.363261, lon_deg=149.16523, valid=True)
M_PER_DEG = 111_194.9  # metres per degree of latitude on the fabric's sphere


def _ack(status: str, detail: str = "") -> Ack:
    return Ack(id="c-1", command="x", status=status, detail=detail)  # type: ignore[arg-type]


def _at(alt: float, north_m: float = 0.0, **kw: float) -> Position:
    return Position(lat_deg=HOME.lat_deg + north_m / M_PER_DEG, lon_deg=HOME.lon_deg,
                    alt_rel_m=alt, north_m=north_m, down_m=-alt, **kw)  # fmt: skip


@pytest.mark.parametrize(
    ("name", "args", "position", "expected"),
    [
        ("takeoff", {"alt_m": 10}, _at(6.14), "1: takeoff executing (GUIDED): alt 6.1 m of 10 m "
         "(3.9 m to go)"),
        ("land", {}, _at(4.2), "1: land executing (GUIDED): alt 4.2 m to go"),
        ("rtl", {}, _at(12.0, north_m=31.0), "1: rtl executing (GUIDED): alt 12.0 m, 31.0 m to "
         "home"),
        ("goto", {"lat_deg": HOME.lat_deg + 20 / M_PER_DEG, "lon_deg": HOME.lon_deg,
                  "alt_m": 15}, _at(10.0, north_m=5.0),
         "1: goto executing (GUIDED): 15.0 m to go, alt 10.0 m of 15 m"),
        ("set_position", {"north_m": 10, "down_m": -10}, _at(10.0, north_m=4.0),
         "1: set_position executing (GUIDED): 6.0 m to go, alt 10.0 m"),
        ("mission_start", {}, _at(8.0, north_m=12.0), "1: mission_start executing (GUIDED): "
         "alt 8.0 m, 12.0 m from home"),
    ],
)  # fmt: skip
def test_motion_commands_tell_altitude_and_distance_to_go(
    name: str, args: dict[str, float], position: Position, expected: str
) -> None:
    p = Progress("1", name, args)
    p.on_telemetry("home", HOME)
    p.on_telemetry("status", Status(mode="GUIDED"))
    assert p.on_ack(_ack("queued")) == "1: queued " + name + " c-1"
    assert p.on_ack(_ack("executing", "2 ahead")) == f"1: executing {name} c-1: 2 ahead"
    p.on_telemetry("position", position)
    assert p.line() == expected


def test_a_status_is_told_once_and_the_terminal_one_is_left_to_the_caller() -> None:
    p = Progress("2", "rtl")
    assert p.on_ack(_ack("queued")) is not None
    assert p.on_ack(_ack("queued")) is None
    assert p.on_ack(_ack("done")) is None
    p.on_telemetry("position", _at(0.0))
    assert p.line() is None  # over


def test_commands_that_fly_nowhere_show_no_progress() -> None:
    p = Progress("1", "set_servo", {"channel": 9, "pwm": 1900})
    p.on_ack(_ack("executing"))
    p.on_telemetry("position", _at(3.0))
    assert p.line() is None


def test_a_body_offset_is_measured_from_where_the_command_started() -> None:
    p = Progress("1", "move_by", {"forward_m": 10, "right_m": 0})
    p.on_telemetry("position", _at(10.0, heading_deg=90.0))  # before it runs: not the start
    p.on_ack(_ack("executing"))
    start = Position(north_m=2.0, east_m=0.0, down_m=-10.0, alt_rel_m=10.0, heading_deg=90.0)
    assert body_target(start, 10, 0, 0) == pytest.approx((2.0, 10.0, -10.0))
    p.on_telemetry("position", Position(north_m=0.0, east_m=4.0, down_m=-10.0, alt_rel_m=10.0))
    assert p.line() == "1: move_by executing: 6.0 m to go, alt 10.0 m"


def test_a_pipe_gets_a_progress_line_now_and_then_a_terminal_one_line_redrawn() -> None:
    pipe = io.StringIO()
    reporter = Reporter(pipe)
    for i in range(10):
        reporter.show([f"1: rtl executing: alt {10 - i}.0 m"], now=i * EVERY_S / 4)
    assert len(pipe.getvalue().splitlines()) == 3  # at 0, EVERY_S and 2 EVERY_S

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    live = Reporter(tty)
    live.show(["1: a", "2: b"], 0.0)
    live.say("1: done")
    assert tty.getvalue() == "\r\x1b[K1: a | 2: b\r\x1b[K1: done\n"


def _state(alt: float, north_m: float = 0.0, landed: bool = False) -> VehicleState:
    return VehicleState(vehicle="1", position=_at(alt, north_m), home=HOME,
                        status=Status(landed=landed))  # fmt: skip


def test_an_rtl_from_10_m_at_home_takes_what_arducopter_takes() -> None:
    # climb 5 m at 2.5 m/s, loiter 5 s, 5 m at 1.5 m/s, 10 m at 0.5 m/s, disarm
    assert timeouts.rtl_s(10.0, 0.0) == pytest.approx(2 + 5 + 5 / 1.5 + 20 + 5)
    limit = timeouts.timeout_s("rtl", {}, _state(10.0))
    assert limit == pytest.approx(2 * timeouts.rtl_s(10.0, 0.0) + timeouts.MARGIN_S)
    assert limit > 30.0  # the old fixed default, which an RTL from 5 m outlived


def test_parameters_change_the_estimate() -> None:
    fast = {"WP_SPD_UP": 5.0, "LAND_SPD_MS": 1.0, "RTL_LOIT_TIME": 0.0}
    assert timeouts.rtl_s(10.0, 0.0, fast) < timeouts.rtl_s(10.0, 0.0)
    far = timeouts.timeout_s("rtl", {}, _state(10.0, north_m=1000.0))
    assert far > timeouts.timeout_s("rtl", {}, _state(10.0)) + 2 * 1000 / 10 - 1


@pytest.mark.parametrize(
    ("name", "args", "at_least"),
    [
        ("takeoff", {"alt_m": 20}, 60 + 30 + 60),  # the vehicle's arm wait and climb limit
        ("land", {}, 60 + 3 * 10),
        ("goto", {"lat_deg": -35.36, "lon_deg": 149.17, "alt_m": 10}, 30),
        ("move_by", {"forward_m": 100}, 20 + 200),
        ("set_position", {"north_m": 50, "down_m": -10}, 20 + 100),
        ("mission", {"waypoints": [{"lat_deg": 0, "lon_deg": 0, "alt_m": 5}] * 10}, 10 + 5 * 13),
        ("mission_start", {"wait": True}, timeouts.RTL_LIMIT_S),
        ("set_mode", {"mode": "LOITER"}, timeouts.DEFAULT_S),
        ("goto", {"lat_deg": 0, "lon_deg": 0, "alt_m": 5, "timeout_s": 400}, 400),
    ],
)
def test_every_timeout_outlasts_the_vehicles_own_limit(
    name: str, args: dict[str, object], at_least: float
) -> None:
    assert timeouts.timeout_s(name, args, _state(10.0)) >= at_least + timeouts.MARGIN_S


def test_a_mission_by_its_length() -> None:
    start = timeouts.where(_state(0.0, landed=True))
    legs = [{"lat_deg": HOME.lat_deg + n / M_PER_DEG, "lon_deg": HOME.lon_deg, "alt_m": 10}
            for n in (100, 200, 300)]  # fmt: skip
    flown = timeouts.mission_s(legs, start)
    assert flown >= 300 / 10 + 10 / 2.5 + timeouts.rtl_s(10.0, 300.0)
    short = timeouts.timeout_s("mission_start", {"wait": True}, _state(0, landed=True), None,
                               legs[:1])  # fmt: skip
    long = timeouts.timeout_s("mission_start", {"wait": True}, _state(0, landed=True), None, legs)
    assert short < long < timeouts.RTL_LIMIT_S


@given(alt=st.floats(0, 500), away=st.floats(0, 20_000))
def test_an_rtl_estimate_grows_with_distance_and_above_rtl_alt_with_height(
    alt: float, away: float
) -> None:
    assert timeouts.rtl_s(alt, away) <= timeouts.rtl_s(alt, away + 1)
    assert timeouts.rtl_s(alt, away) >= away / 10.0
    high = alt + timeouts.ARDUCOPTER["RTL_ALT_M"]
    assert timeouts.rtl_s(high, away) < timeouts.rtl_s(high + 1, away)


def test_network_text_in_a_progress_line_cannot_drive_the_terminal() -> None:
    p = Progress("1", "land")
    said = p.on_ack(_ack("queued", "behind\x1b[2J 2 others\n"))
    p.on_telemetry("status", Status(mode="LAND\x1b]0;x\x07"))
    p.on_ack(_ack("executing"))
    p.on_telemetry("position", _at(3.0))
    assert said is not None
    assert "\x1b" not in said + (p.line() or "")
    assert "\n" not in said
