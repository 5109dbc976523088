"""What the vehicle core publishes and asks the autopilot for, paired with the sim core."""

from __future__ import annotations

import pytest
from pairing import Pair

from fabric import messages
from vehicles import mavlink as mav
from vehicles.agent.config import Rates, VehicleConfig


def count(pair: Pair, topic: str, since: int = 0) -> int:
    return sum(1 for t in pair.telemetry[since:] if t.topic == topic)


def test_streams_are_requested_when_the_link_comes_up() -> None:
    pair = Pair(VehicleConfig(id="1", system_id=1, rates=Rates(fast_hz=5.0, slow_hz=2.0)))
    pair.run(0.5)
    asked = {
        int(m.param1): m.param2
        for m in pair.to_autopilot
        if m.get_type() == "COMMAND_LONG" and m.command == mav.MavCmd.SET_MESSAGE_INTERVAL
    }
    ids = mav.MsgId
    assert asked[ids.GLOBAL_POSITION_INT] == 200_000  # microseconds: 5 Hz
    assert asked[ids.ATTITUDE] == 200_000
    assert asked[ids.SYS_STATUS] == 500_000
    assert ids.EXTENDED_SYS_STATE in asked
    assert ids.HOME_POSITION in asked


def test_telemetry_rates_and_status_on_change() -> None:
    pair = Pair()
    pair.run(4.0)
    mark = len(pair.telemetry)
    pair.run(5.0)
    assert count(pair, "position", mark) == pytest.approx(50, abs=2)
    assert count(pair, "attitude", mark) == pytest.approx(50, abs=2)
    assert count(pair, "velocity", mark) == pytest.approx(50, abs=2)
    for topic in ("battery", "gps", "home"):
        assert count(pair, topic, mark) == pytest.approx(5, abs=1), topic
    mark = len(pair.telemetry)
    cid = pair.send("arm")
    pair.wait_terminal(cid, 10.0)
    armed_at = pair.t
    pair.run_until(lambda: pair.status().armed, 2.0)
    assert pair.t - armed_at <= 1.1  # the next heartbeat, not the next 1 Hz slot
    status = pair.status()
    assert (status.mode, status.link, status.armed) == ("GUIDED", "ok", True)


def test_samples_carry_units_and_the_autopilot_time() -> None:
    pair = Pair()
    pair.airborne(4.0)
    pair.run(1.0)
    latest = {t.topic: t.sample for t in pair.telemetry}
    position = latest["position"]
    assert isinstance(position, messages.Position)
    assert position.alt_rel_m == pytest.approx(4.0, abs=0.4)
    assert position.time_boot_s == pytest.approx(pair.t, abs=0.3)
    home = latest["home"]
    assert isinstance(home, messages.Home)
    assert home.valid
    assert home.lat_deg == pytest.approx(pair.sim.cfg.home.lat_deg, abs=1e-5)
    gps = latest["gps"]
    assert isinstance(gps, messages.Gps)
    assert gps.fix_type >= 3
    battery = latest["battery"]
    assert isinstance(battery, messages.Battery)
    assert 0 < battery.remaining_pct <= 100
    assert battery.voltage_v > 10.0


def test_the_agent_heartbeats_as_an_onboard_controller_at_1_hz() -> None:
    pair = Pair()
    pair.run(5.0)
    beats = [m for m in pair.to_autopilot if m.get_type() == "HEARTBEAT"]
    assert len(beats) == pytest.approx(5, abs=1)
    assert {(m.type, m.autopilot) for m in beats} == {
        (mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID)
    }


def test_the_state_query_answers_without_a_command() -> None:
    pair = Pair()
    pair.airborne(3.0)
    state = pair.core.state(pair.t)
    assert state.vehicle == "1"
    assert state.status.armed
    assert state.position.alt_rel_m == pytest.approx(3.0, abs=0.4)
    assert state.queued == {}
    assert "spray" in state.commands


def test_status_reports_the_autopilots_prearm_checks() -> None:
    """SYS_STATUS's prearm-check health bit: failing until the EKF has a position (the sim's
    ekf delay, 3 s here), then passing; unknown before the first SYS_STATUS."""
    pair = Pair()
    assert pair.core.status().prearm_ok is None

    def prearm() -> bool | None:
        return pair.status().prearm_ok if count(pair, "status") else None

    assert pair.run_until(lambda: prearm() is False, 2.5)
    assert pair.run_until(lambda: prearm() is True, 5.0)
    assert pair.t >= 3.0
