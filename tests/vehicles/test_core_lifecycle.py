"""The vehicle core's part of a mission's lifecycle, paired with the sim core: the
start_mission command and its trace on the status, the handover of an agent's last RTL
when it goes, and the safe action when the vehicle agent itself stops (``on_stop``)."""

from __future__ import annotations

import math

import pytest
from pairing import Pair

from vehicles.agent.config import ControllerLoss, VehicleConfig
from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig as SimConfig

Mode = CopterMode


def config(**kw: object) -> VehicleConfig:
    kw.setdefault("controller_loss", ControllerLoss(rtl_after_s=4.0))
    return VehicleConfig(id="1", system_id=1, arm_wait_s=30.0, **kw)  # type: ignore[arg-type]


def flying(alt_m: float = 5.0, cfg: VehicleConfig | None = None, **kw: object) -> Pair:
    pair = Pair(cfg or config(), SimConfig(sysid=1, ekf_delay_s=3.0))
    pair.airborne(alt_m, **kw)
    return pair


def ground() -> Pair:
    pair = Pair(config(), SimConfig(sysid=1, ekf_delay_s=3.0))
    pair.run_until(lambda: pair.core.model.link_up and pair.core.model.position_at is not None, 5)
    return pair


# --- start_mission -----------------------------------------------------------------------


def test_start_mission_is_done_at_once_and_shows_on_the_status() -> None:
    pair = ground()
    assert (pair.status().mission_start, pair.status().mission_start_agent) == ("", "")
    ack = pair.command("start_mission", {"agent": "croprow-1"}, source="operator", id="s-1")
    assert ack.status == "done"
    assert ack.result == {"mission_start": "s-1", "agent": "croprow-1"}
    pair.run(0.05)  # published at once, not at the next 1 Hz slot
    assert (pair.status().mission_start, pair.status().mission_start_agent) == ("s-1", "croprow-1")
    assert pair.core.state(pair.t).status.mission_start == "s-1"
    assert pair.command("start_mission", source="operator", id="s-2").status == "done"
    pair.run(0.05)
    assert (pair.status().mission_start, pair.status().mission_start_agent) == ("s-2", "")


def test_start_mission_takes_no_motion_control_and_moves_nothing() -> None:
    pair = flying(source="croprow-1", priority=10)
    pair.send("set_velocity", {"north_m_s": 1.0}, source="croprow-1", priority=10)
    pair.run(0.5)
    assert pair.command("start_mission", source="operator").status == "done"
    assert pair.status().controller == "croprow-1"  # not taken by the operator's start


@pytest.mark.parametrize("agent", ["Croprow", "croprow_1", "-x", "a" * 33])
def test_start_mission_names_an_agent_or_nothing(agent: str) -> None:
    ack = ground().command("start_mission", {"agent": agent}, source="operator")
    assert ack.status == "rejected"
    assert "$.args.agent" in ack.detail


# --- the handover of an agent's last command ---------------------------------------------


def test_an_agent_gone_during_its_own_rtl_hands_it_over_with_no_hold() -> None:
    pair = flying(source="circle-1", priority=10)
    rtl = pair.send("rtl", source="circle-1", priority=10)
    pair.run_until(lambda: pair.sim.ctl.mode == Mode.RTL, 5)
    pair._effects(pair.core.handle_agent("circle-1", False, pair.t))
    assert pair.terminal(rtl).status == "failed"  # type: ignore[union-attr]
    ours = [a.command for a in pair.issued("vehicle")]
    assert ours == ["rtl"]  # no hold first
    pair.run(0.05)
    assert pair.status().controller == "vehicle"
    pair.run_until(lambda: not pair.sim.armed, 120)
    assert not pair.sim.armed
    assert [a.command for a in pair.issued("vehicle")] == ["rtl"]
    assert math.hypot(*pair.sim.airframe.true_ned[:2]) < 1.0


def test_an_agent_gone_with_its_rtl_queued_behind_a_turn_gets_hold_then_rtl() -> None:
    pair = flying(cfg=config(controller_loss=ControllerLoss(rtl_after_s=1.0)), source="croprow-1")
    turn = pair.send("set_yaw", {"heading_deg": 180.0, "rate_deg_s": 20.0}, source="croprow-1")
    pair.run(0.5)
    rtl = pair.send("rtl", source="croprow-1")  # its source's FIFO: after the turn
    assert pair.statuses(rtl) == ["queued"]
    pair._effects(pair.core.handle_agent("croprow-1", False, pair.t))
    assert pair.terminal(turn).status == "failed"  # type: ignore[union-attr]
    assert pair.terminal(rtl).status == "failed"  # type: ignore[union-attr]
    pair.run_until(lambda: pair.sim.ctl.mode == Mode.RTL, 5)
    assert [a.command for a in pair.issued("vehicle")] == ["hold", "rtl"]
    pair.run_until(lambda: not pair.sim.armed, 120)
    assert not pair.sim.armed


# --- the vehicle agent stopping ------------------------------------------------------------


def stop(pair: Pair) -> None:
    pair._effects(pair.core.handle_stop(pair.t))


@pytest.mark.parametrize(
    ("on_stop", "mode"), [("rtl", Mode.RTL), ("land", Mode.LAND), ("hold", Mode.GUIDED)]
)
def test_stopping_in_flight_commands_on_stop_and_waits_for_the_mode(
    on_stop: str, mode: Mode
) -> None:
    pair = flying(cfg=config(on_stop=on_stop), source="croprow-1")
    moving = pair.send("move_by", {"forward_m": 30.0}, source="croprow-1")
    pair.run(1.0)
    stop(pair)
    assert pair.terminal(moving).status == "failed"  # type: ignore[union-attr]
    assert pair.terminal(moving).detail == "the vehicle agent is shutting down"  # type: ignore[union-attr]
    assert pair.core.stop_action is not None
    assert not pair.core.stop_settled()
    assert pair.run_until(pair.core.stop_settled, 3.0)
    assert pair.sim.ctl.mode == mode
    pair.run(3.0)
    assert pair.sim.ctl.mode == mode  # and it stays so: nothing else runs
    if on_stop == "hold":
        assert math.hypot(*pair.sim.airframe.vel_ned) < 0.3


def test_a_stopping_agent_takes_no_more_commands() -> None:
    pair = flying()
    stop(pair)
    ack = pair.command("set_velocity", {"north_m_s": 2.0}, source="croprow-1")
    assert (ack.status, ack.detail) == ("rejected", "the vehicle agent is shutting down")
    pair.run(1.0)
    assert pair.status().rejected["stopping"] == 1


def test_stopping_on_the_ground_disarmed_does_nothing() -> None:
    pair = ground()
    sent = len(pair.to_autopilot)
    stop(pair)
    assert pair.core.stop_action is None
    assert pair.core.stop_settled()
    assert not [m for m in pair.to_autopilot[sent:] if m.get_type() == "COMMAND_LONG"]


def test_stopping_armed_on_the_ground_lands_which_disarms() -> None:
    pair = ground()
    assert pair.command("arm").status == "done"
    stop(pair)
    assert pair.core.stop_action is not None
    assert pair.core.stop_action.command == "land"
    assert pair.run_until(lambda: not pair.sim.armed, 10)


@pytest.mark.parametrize("mode", [Mode.LOITER, Mode.RTL, Mode.LAND])
def test_stopping_leaves_a_copter_its_autopilot_or_pilot_flies_alone(mode: Mode) -> None:
    pair = flying()
    pair.pilot_mode(mode)
    pair.run_until(lambda: pair.core.model.custom_mode == mode, 3)
    stop(pair)
    assert pair.core.stop_action is None
    pair.run(2.0)
    assert pair.sim.ctl.mode == mode


def test_stopping_with_the_link_down_settles_at_once() -> None:
    pair = flying()
    pair.link_up = False
    pair.run(3.0)
    stop(pair)
    assert pair.core.stop_action is None
    assert pair.core.stop_settled()
