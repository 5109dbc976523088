"""Command handlers as generators, and the sans-IO runner that drives one of them.

A handler is a generator: it yields *steps* and finally returns a result dict (the
ack's ``result``) or raises :class:`CommandFailed` (a ``failed`` ack with its sentence).

- ``Send(msg)`` — write one MAVLink message to the autopilot; resumes at once.
- ``Cmd(command, params, ...)`` — COMMAND_LONG (or COMMAND_INT) with ack wait, retries
  with ``confirmation`` incremented, and a timeout; resumes with a :class:`CmdResult`.
  An IN_PROGRESS ack stops the retries and waits ``progress_timeout_s`` for the final one.
- ``Until(predicate, timeout_s, what)`` — wait for ``predicate(model)``; on timeout the
  runner throws :class:`CommandFailed` into the generator, naming ``what``.
- ``Sleep(s)`` — wait.
- ``Recv(predicate, timeout_s, what)`` — wait for a MAVLink message; resumes with it.
- ``Emit(kind, value)`` — hand a non-MAVLink effect to the shell; resumes at once.

The runner never reads a clock: ``start``, ``on_message`` and ``poll`` take ``now``.
Outgoing messages are collected in ``outbox`` for the shell to write.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

from vehicles import mavlink as mav
from vehicles.agent.model import AutopilotModel

log = logging.getLogger(__name__)


class CommandFailed(Exception):  # noqa: N818 - a command outcome, not a bug
    """Raised by a handler (or thrown into it) to end its command as ``failed``."""


@dataclass(frozen=True)
class Send:
    msg: Any


@dataclass(frozen=True)
class Cmd:
    command: int
    params: tuple[float, ...] = ()
    use_int: bool = False  # COMMAND_INT (x, y as degE7) instead of COMMAND_LONG
    frame: int = mav.MavFrame.GLOBAL_RELATIVE_ALT_INT
    timeout_s: float = 1.5  # per try
    tries: int = 3
    progress_timeout_s: float = 10.0  # after each IN_PROGRESS ack (no re-send then)
    text_grace_s: float = 0.3  # after a refusal: ArduPilot queues its STATUSTEXT reason
    # and sends it after the COMMAND_ACK (GCS::update_send), so wait for it this long


@dataclass(frozen=True)
class CmdResult:
    result: int  # MAV_RESULT; -1 = no ack at all
    texts: tuple[str, ...] = ()  # STATUSTEXTs received meanwhile (e.g. "PreArm: ...")

    @property
    def accepted(self) -> bool:
        return self.result == mav.MavResult.ACCEPTED

    def reason(self) -> str:
        name = "no COMMAND_ACK" if self.result < 0 else _result_name(self.result)
        text = "; ".join(t for t in self.texts if t)
        return f"{name}: {text}" if text else name


def _result_name(result: int) -> str:
    try:
        return f"MAV_RESULT_{mav.MavResult(result).name}"
    except ValueError:
        return f"MAV_RESULT {result}"


@dataclass(frozen=True)
class Until:
    predicate: Callable[[AutopilotModel], bool]
    timeout_s: float
    what: str
    abort: Callable[[AutopilotModel], str] | None = None  # non-empty reason: fail now


@dataclass(frozen=True)
class Emit:
    """Hand something to the shell (a flight-log record, a stop notice); resumes at once."""

    kind: str
    value: Any


@dataclass(frozen=True)
class Sleep:
    seconds: float


@dataclass(frozen=True)
class Recv:
    predicate: Callable[[Any], bool]
    timeout_s: float
    what: str


Step = Send | Cmd | Until | Sleep | Recv | Emit
Flow = Generator[Step, Any, dict[str, Any] | None]


@dataclass
class Context:
    """What a handler may read: the model, the clock of the last event, the config."""

    model: AutopilotModel
    target_system: int
    now: float = 0.0
    config: Any = None
    extra: dict[str, Any] = field(default_factory=dict)  # shared by the vehicle's flows
    source: str = ""  # who sent the command being run
    command_id: str = ""  # that command's id


@dataclass
class Outcome:
    ok: bool
    detail: str
    result: dict[str, Any] | None = None


class FlowRunner:
    """Drives one handler generator; ``outcome`` is set once it has ended."""

    def __init__(
        self, ctx: Context, flow: Flow, outbox: list[Any], emits: list[Emit] | None = None
    ) -> None:
        self.ctx = ctx
        self.flow = flow
        self.outbox = outbox
        self.emits = emits if emits is not None else []
        self.outcome: Outcome | None = None
        self.first_write_at: float | None = None  # when its first message went out
        self._step: Step | None = None
        self._deadline: float | None = None
        self._cmd_try = 0
        self._cmd_started = 0.0
        self._in_progress = False
        self._refused: int | None = None  # a refusal waiting out text_grace_s

    def start(self, now: float) -> None:
        self.ctx.now = now
        self._guarded(lambda: self._advance(None, now))

    def next_deadline(self) -> float | None:
        return None if self.outcome else self._deadline

    def cancel(self, detail: str) -> None:
        if self.outcome is None:
            self.flow.close()
            self.outcome = Outcome(False, detail)

    def on_message(self, msg: Any, now: float) -> None:
        step = self._step
        if self.outcome is not None or step is None or isinstance(step, Sleep):
            return
        if isinstance(step, Cmd) and msg.get_type() != "COMMAND_ACK":
            return  # the common case, every telemetry message while a command waits
        self._guarded(lambda: self._on_message(msg, now))

    def _on_message(self, msg: Any, now: float) -> None:
        self.ctx.now = now
        step = self._step
        if isinstance(step, Cmd) and msg.get_type() == "COMMAND_ACK":
            if msg.command != step.command or self._refused is not None:
                return
            if msg.result == mav.MavResult.IN_PROGRESS:
                # MAVLink command protocol: the autopilot is working on it; wait longer
                # for the final ack and do not re-send (that would restart the operation)
                self._in_progress = True
                self._deadline = now + step.progress_timeout_s
                return
            if msg.result != mav.MavResult.ACCEPTED and step.text_grace_s > 0:
                self._refused = int(msg.result)
                self._deadline = now + step.text_grace_s
                return
            texts = tuple(self.ctx.model.texts_since(self._cmd_started))
            self._advance(CmdResult(int(msg.result), texts), now)
        elif isinstance(step, Recv) and step.predicate(msg):
            self._advance(msg, now)
        elif isinstance(step, Until):
            self._poll(now)

    def poll(self, now: float) -> None:
        """Re-check a waiting step against the model and the clock."""
        if self.outcome is not None or self._step is None:
            return
        self._guarded(lambda: self._poll(now))

    def _poll(self, now: float) -> None:
        if self.outcome is not None or self._step is None:
            return
        self.ctx.now = now
        step = self._step
        if isinstance(step, Until) and step.predicate(self.ctx.model):
            self._advance(None, now)
        elif isinstance(step, Until) and step.abort and (reason := step.abort(self.ctx.model)):
            self._throw(CommandFailed(reason))
        elif self._deadline is not None and now >= self._deadline:
            self._expire(step, now)

    def _guarded(self, action: Callable[[], None]) -> None:
        """Run ``action``; a handler's own bug (a plugin's, say) fails its command with
        the error instead of taking the vehicle agent down in flight."""
        try:
            action()
        except Exception as exc:  # any error of a handler ends only its command
            log.exception("command handler failed")
            with contextlib.suppress(RuntimeError):
                self.flow.close()
            self._finish(Outcome(False, f"internal error: {type(exc).__name__}: {exc}"))

    def _expire(self, step: Step, now: float) -> None:
        if isinstance(step, Cmd):
            if self._refused is None and self._cmd_try < step.tries and not self._in_progress:
                self._send_cmd(step, now)
                return
            texts = tuple(self.ctx.model.texts_since(self._cmd_started))
            result = -1 if self._refused is None else self._refused
            self._advance(CmdResult(result, texts), now)
        elif isinstance(step, Sleep):
            self._advance(None, now)
        elif isinstance(step, Until | Recv):
            msg = f"timed out after {step.timeout_s:g} s waiting for {step.what}"
            self._throw(CommandFailed(msg))

    def _send_cmd(self, step: Cmd, now: float) -> None:
        if self._cmd_try == 0:
            self._cmd_started = now
        self._write(_command_message(self.ctx.target_system, step, self._cmd_try), now)
        self._cmd_try += 1
        self._deadline = now + step.timeout_s

    def _write(self, msg: Any, now: float) -> None:
        if self.first_write_at is None:
            self.first_write_at = now
        self.outbox.append(msg)

    def _advance(self, value: Any, now: float) -> None:
        self._drive(lambda: self.flow.send(value), now)

    def _throw(self, exc: CommandFailed) -> None:
        self._drive(lambda: self.flow.throw(exc), self.ctx.now)

    def _drive(self, first: Callable[[], Step], now: float) -> None:
        try:
            step = first()
            while isinstance(step, Send | Emit):
                if isinstance(step, Send):
                    self._write(step.msg, now)
                else:
                    self.emits.append(step)
                step = self.flow.send(None)
        except StopIteration as stop:
            self._finish(Outcome(True, "", stop.value))
            return
        except CommandFailed as exc:
            self._finish(Outcome(False, str(exc)))
            return
        self._begin(step, now)

    def _begin(self, step: Step, now: float) -> None:
        self._step = step
        self._deadline = None
        if isinstance(step, Cmd):
            self._cmd_try = 0
            self._in_progress = False
            self._refused = None
            self._send_cmd(step, now)
        elif isinstance(step, Sleep):
            self._deadline = now + step.seconds
        elif isinstance(step, Until | Recv):
            self._deadline = now + step.timeout_s
            if isinstance(step, Until) and step.predicate(self.ctx.model):
                self._advance(None, now)

    def _finish(self, outcome: Outcome) -> None:
        self._step = None
        self._deadline = None
        self.outcome = outcome


def _command_message(target: int, step: Cmd, attempt: int) -> Any:
    p = (*step.params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[:7]
    if step.use_int:
        return mav.message(
            "COMMAND_INT", target_system=target, target_component=mav.MAV_COMP_ID_AUTOPILOT1,
            frame=step.frame, command=step.command, param1=p[0], param2=p[1], param3=p[2],
            param4=p[3], x=int(p[4] * 1e7), y=int(p[5] * 1e7), z=p[6],
        )  # fmt: skip
    return mav.command_long(target, mav.MAV_COMP_ID_AUTOPILOT1, step.command, p, min(attempt, 255))
