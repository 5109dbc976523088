"""FlowRunner: handler generators driven against a fake autopilot model and a fake clock."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import pytest

from vehicles import mavlink as mav
from vehicles.agent.flow import (
    Cmd,
    CmdResult,
    CommandFailed,
    Context,
    Emit,
    Flow,
    FlowRunner,
    Recv,
    Send,
    Sleep,
    Until,
)
from vehicles.agent.model import AutopilotModel, StatusText

ARM = mav.MavCmd.COMPONENT_ARM_DISARM


class Rig:
    """One runner, its outbox and emits, over a model the test edits by hand."""

    def __init__(self, handler: Callable[[Context], Flow]) -> None:
        self.model = AutopilotModel(system_id=7)
        self.ctx = Context(self.model, 7)
        self.outbox: list[Any] = []
        self.emits: list[Emit] = []
        self.runner = FlowRunner(self.ctx, handler(self.ctx), self.outbox, self.emits)

    def start(self, now: float = 0.0) -> Rig:
        self.runner.start(now)
        return self

    def ack(self, command: int, result: int, now: float) -> None:
        self.runner.on_message(mav.message("COMMAND_ACK", command=command, result=result), now)

    def commands(self) -> list[tuple[int, int]]:
        return [(m.command, m.confirmation) for m in self.outbox
                if m.get_type() == "COMMAND_LONG"]  # fmt: skip

    @property
    def outcome(self) -> Any:
        return self.runner.outcome


def cmd_then_return(cmd: Cmd) -> Callable[[Context], Flow]:
    def handler(ctx: Context) -> Flow:
        result = yield cmd
        assert isinstance(result, CmdResult)
        return {"result": result.result, "reason": result.reason(), "texts": result.texts}

    return handler


# --- Cmd: ack wait, retries, timeout -----------------------------------------------------


def test_a_command_is_sent_at_once_addressed_to_the_autopilot() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0, 2989.0)))).start(5.0)
    (msg,) = rig.outbox
    assert msg.get_type() == "COMMAND_LONG"
    assert (msg.target_system, msg.target_component) == (7, mav.MAV_COMP_ID_AUTOPILOT1)
    assert (msg.command, msg.confirmation, msg.param1, msg.param2, msg.param7) == (
        ARM, 0, 1.0, 2989.0, 0.0
    )  # fmt: skip
    assert rig.runner.first_write_at == 5.0
    assert rig.runner.next_deadline() == 6.5


def test_without_an_ack_the_command_is_resent_with_confirmation_incremented() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,), timeout_s=1.5, tries=3))).start()
    rig.runner.poll(1.49)
    assert rig.commands() == [(ARM, 0)]
    rig.runner.poll(1.5)
    assert rig.commands() == [(ARM, 0), (ARM, 1)]
    rig.runner.poll(3.0)
    assert rig.commands() == [(ARM, 0), (ARM, 1), (ARM, 2)]
    assert rig.outcome is None
    rig.runner.poll(4.49)
    assert rig.outcome is None
    rig.runner.poll(4.5)
    assert len(rig.commands()) == 3  # three tries, then the handler hears of it
    assert rig.outcome.ok
    assert rig.outcome.result["result"] == -1
    assert rig.outcome.result["reason"] == "no COMMAND_ACK"
    assert rig.runner.first_write_at == 0.0


def test_an_ack_to_a_retry_ends_the_wait() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,)))).start()
    rig.runner.poll(1.5)
    rig.ack(ARM, mav.MavResult.ACCEPTED, 1.6)
    assert rig.outcome.result["result"] == 0
    assert rig.outcome.result["reason"] == "MAV_RESULT_ACCEPTED"
    rig.runner.poll(10.0)
    assert len(rig.commands()) == 2


def test_acks_of_other_commands_and_other_messages_are_ignored() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,)))).start()
    rig.ack(mav.MavCmd.DO_SET_MODE, mav.MavResult.ACCEPTED, 0.1)
    rig.runner.on_message(mav.message("HEARTBEAT"), 0.2)
    assert rig.outcome is None
    rig.ack(ARM, mav.MavResult.DENIED, 0.3)
    rig.runner.poll(0.6)
    assert rig.outcome.result["result"] == mav.MavResult.DENIED
    assert rig.outcome.result["reason"] == "MAV_RESULT_DENIED"


def test_in_progress_keeps_waiting_without_resending() -> None:
    """MAVLink command protocol: after IN_PROGRESS the sender waits (longer) for the
    final ack and does not re-send, which would restart the operation."""
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,), timeout_s=1.5))).start()
    rig.ack(ARM, mav.MavResult.IN_PROGRESS, 0.5)
    assert rig.outcome is None
    for t in (1.0, 2.0, 3.0, 4.0):
        rig.runner.poll(t)
        rig.ack(ARM, mav.MavResult.IN_PROGRESS, t)
    assert rig.commands() == [(ARM, 0)]
    rig.ack(ARM, mav.MavResult.ACCEPTED, 4.5)
    assert rig.outcome.result["result"] == 0


def test_in_progress_without_a_final_ack_times_out_as_no_ack() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,), timeout_s=1.5))).start()
    rig.ack(ARM, mav.MavResult.IN_PROGRESS, 0.5)
    deadline = rig.runner.next_deadline()
    assert deadline is not None
    assert deadline > 0.5 + 1.5  # a longer wait once the autopilot said it is working
    rig.runner.poll(deadline)
    assert rig.outcome.result["result"] == -1
    assert rig.commands() == [(ARM, 0)]


def test_statustexts_received_meanwhile_are_attached_to_the_result() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,))))
    rig.model.texts.append(StatusText(0.5, 2, "old news"))
    rig.start(1.0)
    rig.model.texts.append(StatusText(1.0, 2, "PreArm: Need Position Estimate"))
    rig.ack(ARM, mav.MavResult.FAILED, 1.0)
    rig.runner.poll(1.3)
    assert rig.outcome.result["texts"] == ("PreArm: Need Position Estimate",)
    assert rig.outcome.result["reason"] == "MAV_RESULT_FAILED: PreArm: Need Position Estimate"


def test_a_refusal_waits_briefly_for_the_reason_that_follows_the_ack() -> None:
    """ArduPilot sends COMMAND_ACK at once and its STATUSTEXT reason from the next
    update_send: the text comes after the ack."""
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,)))).start(1.0)
    rig.ack(ARM, mav.MavResult.FAILED, 1.0)
    assert rig.outcome is None
    rig.model.texts.append(StatusText(1.05, 2, "PreArm: Need Position Estimate"))
    rig.runner.on_message(mav.message("STATUSTEXT", severity=2, text=b"x"), 1.05)
    rig.ack(ARM, mav.MavResult.ACCEPTED, 1.1)  # a late ack to a retry changes nothing
    assert rig.outcome is None
    rig.runner.poll(1.3)
    assert rig.outcome.result["reason"] == "MAV_RESULT_FAILED: PreArm: Need Position Estimate"
    assert rig.commands() == [(ARM, 0)]


def test_an_accepted_ack_resumes_at_once() -> None:
    rig = Rig(cmd_then_return(Cmd(ARM, (1.0,)))).start(1.0)
    rig.ack(ARM, mav.MavResult.ACCEPTED, 1.0)
    assert rig.outcome.result["result"] == 0


@pytest.mark.parametrize(
    ("result", "reason"),
    [(-1, "no COMMAND_ACK"), (0, "MAV_RESULT_ACCEPTED"), (1, "MAV_RESULT_TEMPORARILY_REJECTED"),
     (3, "MAV_RESULT_UNSUPPORTED"), (4, "MAV_RESULT_FAILED"), (99, "MAV_RESULT 99")],
)  # fmt: skip
def test_every_result_maps_to_a_clear_reason(result: int, reason: str) -> None:
    assert CmdResult(result).reason() == reason
    assert CmdResult(result).accepted is (result == 0)


def test_command_int_carries_lat_lon_as_deg_e7_in_its_frame() -> None:
    cmd = Cmd(mav.MavCmd.DO_REPOSITION, (-1, 1, 0, math.nan, -35.5, 149.25, 20.0), use_int=True)
    rig = Rig(cmd_then_return(cmd)).start()
    (msg,) = rig.outbox
    assert msg.get_type() == "COMMAND_INT"
    assert (msg.x, msg.y, msg.z) == (-355000000, 1492500000, 20.0)
    assert msg.frame == mav.MavFrame.GLOBAL_RELATIVE_ALT_INT


# --- Until, Sleep, Recv, Emit ------------------------------------------------------------


def wait_for_altitude(ctx: Context) -> Flow:
    yield Until(lambda m: m.alt_rel_m >= 10.0, 2.0, "altitude 10 m")
    return {"alt": ctx.model.alt_rel_m}


def test_until_resumes_when_the_model_satisfies_it() -> None:
    rig = Rig(wait_for_altitude).start()
    rig.runner.poll(0.5)
    assert rig.outcome is None
    rig.model.alt_rel_m = 10.0
    rig.runner.on_message(mav.message("HEARTBEAT"), 0.7)  # any message re-checks it
    assert rig.outcome.ok
    assert rig.outcome.result == {"alt": 10.0}


def test_until_already_true_does_not_wait() -> None:
    rig = Rig(wait_for_altitude)
    rig.model.alt_rel_m = 12.0
    rig.start()
    assert rig.outcome.ok


def test_until_timeout_fails_the_command_naming_what_it_waited_for() -> None:
    rig = Rig(wait_for_altitude).start()
    rig.runner.poll(1.99)
    assert rig.outcome is None
    rig.runner.poll(2.0)
    assert not rig.outcome.ok
    assert rig.outcome.detail == "timed out after 2 s waiting for altitude 10 m"


def test_until_abort_fails_at_once_with_its_reason() -> None:
    def handler(ctx: Context) -> Flow:
        yield Until(lambda m: m.alt_rel_m >= 10.0, 60.0, "altitude",
                    abort=lambda m: "" if m.armed else "the autopilot disarmed")  # fmt: skip
        return None

    rig = Rig(handler)
    rig.model.armed = True
    rig.start()
    rig.runner.poll(1.0)
    assert rig.outcome is None
    rig.model.armed = False
    rig.runner.poll(1.1)
    assert not rig.outcome.ok
    assert rig.outcome.detail == "the autopilot disarmed"


def test_a_handler_that_catches_the_failure_can_continue() -> None:
    def handler(ctx: Context) -> Flow:
        try:
            yield Until(lambda m: False, 1.0, "never")
        except CommandFailed as exc:
            yield Send(mav.message("HEARTBEAT"))
            result = yield Cmd(ARM, (0.0,))
            return {"recovered": str(exc), "second": result.result}
        return None

    rig = Rig(handler).start()
    rig.runner.poll(1.0)
    assert rig.outcome is None
    assert [m.get_type() for m in rig.outbox] == ["HEARTBEAT", "COMMAND_LONG"]
    rig.ack(ARM, 0, 1.2)
    assert rig.outcome.ok
    assert rig.outcome.result == {"recovered": "timed out after 1 s waiting for never",
                                  "second": 0}  # fmt: skip


def test_a_handler_raising_command_failed_ends_failed_with_its_sentence() -> None:
    def handler(ctx: Context) -> Flow:
        yield Send(mav.message("HEARTBEAT"))
        raise CommandFailed("not flying: take off first")

    rig = Rig(handler).start()
    assert not rig.outcome.ok
    assert rig.outcome.detail == "not flying: take off first"
    assert len(rig.outbox) == 1


def test_sleep_resumes_at_its_deadline() -> None:
    def handler(ctx: Context) -> Flow:
        yield Sleep(1.0)
        return {"now": ctx.now}

    rig = Rig(handler).start(3.0)
    assert rig.runner.next_deadline() == 4.0
    rig.runner.poll(3.99)
    assert rig.outcome is None
    rig.runner.poll(4.0)
    assert rig.outcome.result == {"now": 4.0}


def test_recv_resumes_with_the_message_or_times_out() -> None:
    def handler(ctx: Context) -> Flow:
        msg = yield Recv(lambda m: m.get_type() == "MISSION_ACK", 5.0, "the mission ack")
        return {"type": msg.type}

    rig = Rig(handler).start()
    rig.runner.on_message(mav.message("HEARTBEAT"), 1.0)
    assert rig.outcome is None
    rig.runner.on_message(mav.message("MISSION_ACK", type=0), 2.0)
    assert rig.outcome.result == {"type": 0}

    late = Rig(handler).start()
    late.runner.poll(5.0)
    assert late.outcome.detail == "timed out after 5 s waiting for the mission ack"


def test_emits_are_collected_in_order_and_resume_at_once() -> None:
    def handler(ctx: Context) -> Flow:
        yield Emit("log", {"n": 1})
        yield Send(mav.message("HEARTBEAT"))
        yield Emit("stop_agents", "done")
        return {"ok": True}

    rig = Rig(handler).start()
    assert [(e.kind, e.value) for e in rig.emits] == [("log", {"n": 1}), ("stop_agents", "done")]
    assert rig.outcome.result == {"ok": True}


def test_cancel_closes_the_generator_and_ends_the_runner() -> None:
    closed: list[bool] = []

    def handler(ctx: Context) -> Flow:
        try:
            yield Until(lambda m: False, 60.0, "never")
        finally:
            closed.append(True)
        return None

    rig = Rig(handler).start()
    rig.runner.cancel("superseded")
    assert closed == [True]
    assert not rig.outcome.ok
    assert rig.outcome.detail == "superseded"
    assert rig.runner.next_deadline() is None
    rig.runner.poll(100.0)
    rig.runner.cancel("again")
    assert rig.outcome.detail == "superseded"


def test_a_handler_that_crashes_fails_its_command_with_the_error() -> None:
    def handler(ctx: Context) -> Flow:
        yield Send(mav.message("HEARTBEAT"))
        return {"x": {}["missing"]}

    rig = Rig(handler).start()
    assert not rig.outcome.ok
    assert rig.outcome.detail == "internal error: KeyError: 'missing'"


def test_a_predicate_that_crashes_fails_its_command_and_closes_the_handler() -> None:
    closed: list[bool] = []

    def handler(ctx: Context) -> Flow:
        try:
            yield Until(lambda m: 1 / m.alt_rel_m > 1, 10.0, "a division")
        finally:
            closed.append(True)
        return None

    rig = Rig(handler)
    rig.model.alt_rel_m = 5.0
    rig.start()
    rig.model.alt_rel_m = 0.0
    rig.runner.on_message(mav.message("HEARTBEAT"), 1.0)
    assert not rig.outcome.ok
    assert rig.outcome.detail.startswith("internal error: ZeroDivisionError")
    assert closed == [True]
    assert rig.runner.next_deadline() is None
