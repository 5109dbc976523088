"""What the vehicle core does across a partition, paired with the sim core: the liveliness
grace, a re-send answered with the terminal ack again, and a restarted agent that never
runs a command its run before may have run."""

from __future__ import annotations

import pytest
from pairing import WALL0, Pair

from fabric import messages
from fabric.messages import Command
from vehicles.agent.config import ControllerLoss, VehicleConfig
from vehicles.agent.core import AckPublish, VehicleCore
from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig as SimConfig


def flying(grace_s: float, rtl_after_s: float = 4.0) -> Pair:
    cfg = VehicleConfig(id="1", system_id=1, arm_wait_s=30.0,
                        controller_loss=ControllerLoss(rtl_after_s=rtl_after_s))  # fmt: skip
    pair = Pair(cfg, SimConfig(sysid=1, ekf_delay_s=3.0), grace_s=grace_s)
    pair.airborne(5.0, source="vision", priority=10)
    return pair


def vehicle_commands(pair: Pair) -> list[str]:
    """The vehicle's own commands so far (hold, rtl), each once, in order."""
    return list(dict.fromkeys(a.command for a in pair.of("vehicle")))


def test_a_liveliness_loss_shorter_than_the_grace_changes_nothing() -> None:
    pair = flying(grace_s=5.0)
    moving = pair.send("move_by", {"forward_m": 30.0}, source="vision", priority=10,
                       id="m1")  # fmt: skip
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))  # a router restart
    pair.run(3.0)
    pair._effects(pair.core.handle_agent("vision", True, pair.t))  # back within the grace
    pair.run(0.5)
    pair.send("move_by", {"forward_m": 30.0}, source="vision", priority=10, id="m1")
    pair.run(10.0)  # (its client re-sent what it had in flight on seeing the vehicle again)
    assert vehicle_commands(pair) == []  # no hold, no RTL
    assert pair.wait_terminal(moving, 60.0).status == "done"
    assert pair.sim.ctl.mode == CopterMode.GUIDED


def test_a_controller_back_within_the_grace_but_silent_is_lost_a_grace_later() -> None:
    """A token back may be another process under the name (a mission agent restarted by
    its supervisor waits for a start): in charge, it must show itself by a command."""
    pair = flying(grace_s=5.0, rtl_after_s=4.0)
    pair.send("move_by", {"forward_m": 60.0}, source="vision", priority=10)
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))  # killed
    pair.run(2.0)
    back = pair.t
    pair._effects(pair.core.handle_agent("vision", True, pair.t))  # restarted, waiting
    assert pair.run_until(lambda: "hold" in vehicle_commands(pair), 10.0)
    assert pair.t - back == pytest.approx(5.0, abs=0.1)
    failed = [a for a in pair.of("vision") if a.status == "failed"]
    assert "came back but sent nothing for 5 s" in failed[0].detail


def test_a_source_not_in_charge_coming_back_is_not_on_probation() -> None:
    pair = flying(grace_s=5.0)
    assert pair.command("get_position", source="ndvi").status == "done"
    pair._effects(pair.core.handle_agent("ndvi", False, pair.t))
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("ndvi", True, pair.t))
    pair.run(12.0)
    assert vehicle_commands(pair) == []
    assert pair.core.absences.next_deadline() is None


def test_a_liveliness_loss_counts_after_the_grace_then_hold_and_rtl() -> None:
    pair = flying(grace_s=5.0, rtl_after_s=4.0)
    moving = pair.send("move_by", {"forward_m": 40.0}, source="vision", priority=10)
    pair.run(1.0)
    gone = pair.t
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    assert pair.run_until(lambda: "hold" in vehicle_commands(pair), 10.0)
    assert pair.t - gone == pytest.approx(5.0, abs=0.1)
    ack = pair.terminal(moving)
    assert ack is not None
    assert ack.status == "failed"
    assert "vision holding motion control went offline (5 s ago)" in ack.detail
    held = pair.t
    assert pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.t - held == pytest.approx(4.0, abs=0.1)  # rtl_after_s after the hold


def test_a_resend_of_an_ended_command_gets_its_ack_again_even_with_the_link_lost() -> None:
    pair = flying(grace_s=0.0)
    payload = messages.encode(Command(id="s1", source="vision", args={"channel": 10,
                                                                     "pwm": 1500}))  # fmt: skip
    pair.raw("set_servo", payload)
    done = pair.wait_terminal("s1", 10.0)
    assert done.status == "done"
    pair.link_up = False
    pair._effects(pair.core.handle_link_down(pair.t))
    pair.raw("set_servo", payload)  # its sender never saw the ack: it asks again
    again = [a for a in pair.acks if a.id == "s1" and a.terminal]
    assert again == [done, done]
    assert again[1] is done
    servo = [m for m in pair.to_autopilot if m.get_type() == "COMMAND_LONG" and m.command == 183]
    assert len(servo) == 1  # run once
    assert pair.core.resent_answers == 1


def test_a_resend_of_a_refused_command_gets_the_refusal_again_never_a_run() -> None:
    """Its sender may have re-sent it before the refusal reached it: judged anew once the
    link is back, it would run after its sender was told it would not."""
    pair = flying(grace_s=0.0)
    payload = messages.encode(Command(id="s2", source="vision", args={"channel": 10,
                                                                     "pwm": 1600}))  # fmt: skip
    pair.link_up = False
    pair._effects(pair.core.handle_link_down(pair.t))
    pair.raw("set_servo", payload)
    (refused,) = [a for a in pair.acks if a.id == "s2"]
    assert refused.status == "rejected"
    assert "autopilot link lost" in refused.detail
    pair.link_up = True
    assert pair.run_until(lambda: pair.core.model.link_up, 5.0)
    pair.raw("set_servo", payload)
    again = [a for a in pair.acks if a.id == "s2"]
    assert len(again) == 2
    assert again[1] is refused  # the same ack, not a new judgement
    servo = [m for m in pair.to_autopilot if m.get_type() == "COMMAND_LONG" and m.command == 183]
    assert servo == []


def test_a_resend_of_a_running_command_is_not_answered_until_it_ends() -> None:
    pair = flying(grace_s=0.0)
    payload = messages.encode(Command(id="m1", source="vision", priority=10,
                                      args={"forward_m": 20.0}))  # fmt: skip
    pair.raw("move_by", payload)
    pair.run(0.5)
    pair.raw("move_by", payload)
    assert pair.statuses("m1") == ["executing"]
    assert pair.wait_terminal("m1", 60.0).status == "done"
    assert pair.statuses("m1") == ["executing", "done"]


def published(effects: list[object]) -> list[messages.Ack]:
    return [e.ack for e in effects if isinstance(e, AckPublish)]


def test_a_restarted_agent_refuses_a_command_issued_before_it_started() -> None:
    """Its run before may have executed it with the ack lost: a re-send of it is refused,
    never run a second time; one issued after the start runs; one too old is expired."""
    core = VehicleCore(VehicleConfig(id="1"), 0.0, wall=WALL0)

    def log(cid: str, issued_at: float, ttl_s: float | None = None) -> list[messages.Ack]:
        cmd = Command(id=cid, source="ndvi", args={"record": {"n": 1}}, issued_at=issued_at,
                      ttl_s=ttl_s)  # fmt: skip
        return published(core.handle_command("log", messages.encode(cmd), 1.0, WALL0 + 1.0))

    (before,) = log("a", WALL0 - 2.0)
    assert before.status == "rejected"
    assert before.detail.startswith("issued 2.0 s before this vehicle agent started")
    assert core.status().rejected == {"before_start": 1}
    assert log("b", WALL0 + 0.5)[0].status == "done"
    assert [a.status for a in log("c", WALL0 - 5.0, ttl_s=2.0)] == ["expired"]


def test_a_clock_set_back_after_the_start_turns_the_check_off() -> None:
    core = VehicleCore(VehicleConfig(id="1"), 0.0, wall=WALL0)
    cmd = Command(id="a", source="ndvi", args={"record": {}}, issued_at=WALL0 - 60.0)
    acks = published(core.handle_command("log", messages.encode(cmd), 1.0, WALL0 - 50.0))
    assert acks[0].status == "done"
