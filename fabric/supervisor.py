"""Process supervision decisions: which programs to start, and when to restart one.

Theory of operation. The supervisor (``uav run``) keeps a set of programs running — the
vehicle agent and the agents registered on that companion computer, the thesis'
auto-boot of registered clients. This core makes every decision and does no IO: the
shell reports ``started`` / ``exited`` with the time, calls :meth:`Supervisor.due` when
:meth:`Supervisor.next_deadline` passes, and performs the :class:`Start` effects it gets
back. A program that exits is restarted (per its ``restart`` policy) after a delay that
doubles with each quick failure, from ``initial_s`` up to ``max_s``; a run that lasted
``reset_after_s`` resets the delay. It never gives up: on a vehicle, a vision agent that
keeps failing should keep being retried, slowly, not be forgotten. After
:meth:`Supervisor.shutdown` nothing is started again, and the programs stop in two waves:
the agents first, then the vehicle agent (``stop_last``), once every agent has exited, so
that a mission agent's last command still reaches a vehicle agent that can run it.

Mission agents (``mission``) fly once: one whose mission ended (exit 0, or
:data:`EXIT_MISSION_ENDED` when it ended early but safely: aborted to a landing, or
stopped and handed over) is never restarted, and the policy ``always`` is refused for
them. A restarted program learns it is one (``Start.restart`` > 0, ``UAV_RESTART`` in its
environment), so a mission agent told ``--start now`` does not take off again on its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

RestartPolicy = Literal["always", "on-failure", "never"]
EXIT_MISSION_ENDED = 3  # a mission agent whose mission ended early but safely
ENV_RESTART = "UAV_RESTART"  # how many times the program was restarted (absent: first run)


@dataclass(frozen=True)
class Program:
    """One supervised command line."""

    name: str
    argv: tuple[str, ...]
    restart: RestartPolicy = "always"
    env: dict[str, str] = field(default_factory=dict)
    mission: bool = False  # a mission agent: flies once (see the module docstring)
    stop_last: bool = False  # the vehicle agent: stopped after every other program


@dataclass(frozen=True)
class Backoff:
    initial_s: float = 1.0
    max_s: float = 30.0
    reset_after_s: float = 60.0


@dataclass(frozen=True)
class Start:
    """Effect: start ``program`` now (``restart`` counts the previous runs)."""

    program: Program
    restart: int


@dataclass
class ProgramState:
    program: Program
    running: bool = False
    started_at: float = 0.0
    runs: int = 0
    delay_s: float = 0.0
    due_at: float | None = None  # a restart is scheduled for then
    last_exit: int | None = None


class Supervisor:
    """Decisions for a fixed set of programs (names are unique)."""

    def __init__(self, programs: Sequence[Program], backoff: Backoff | None = None) -> None:
        names = [p.name for p in programs]
        if len(set(names)) != len(names):
            raise ValueError(f"program names must be unique: {names}")
        for p in programs:
            if p.mission and p.restart == "always":
                raise ValueError(f"{p.name}: a mission agent must not be restarted always")
        self.backoff = backoff or Backoff()
        self.states = {p.name: ProgramState(p, delay_s=self.backoff.initial_s) for p in programs}
        self.stopping = False
        self._signalled: set[str] = set()  # told to stop (after shutdown)

    def start_all(self, now: float) -> list[Start]:
        """Every program, in the order given (the vehicle agent first)."""
        for state in self.states.values():
            state.due_at = now
        return self.due(now)

    def started(self, name: str, now: float) -> None:
        state = self.states[name]
        state.running, state.started_at, state.due_at = True, now, None
        state.runs += 1

    def exited(self, name: str, code: int, now: float) -> float | None:
        """Record an exit; returns when the program will be restarted (None: never)."""
        state = self.states[name]
        state.running, state.last_exit = False, code
        if self.stopping or not self._wants_restart(state.program, code):
            return None
        if now - state.started_at >= self.backoff.reset_after_s:
            state.delay_s = self.backoff.initial_s
        state.due_at = now + state.delay_s
        state.delay_s = min(state.delay_s * 2, self.backoff.max_s)
        return state.due_at

    @staticmethod
    def _wants_restart(program: Program, code: int) -> bool:
        if program.mission and code in (0, EXIT_MISSION_ENDED):
            return False  # its mission ended: flying it again would be a new mission
        policy = program.restart
        return policy == "always" or (policy == "on-failure" and code != 0)

    def due(self, now: float) -> list[Start]:
        """The programs whose (re)start time has come."""
        if self.stopping:
            return []
        out: list[Start] = []
        for state in self.states.values():
            if not state.running and state.due_at is not None and state.due_at <= now:
                state.due_at = None
                out.append(Start(state.program, state.runs))
        return out

    def next_deadline(self) -> float | None:
        if self.stopping:
            return None
        pending = [s.due_at for s in self.states.values() if s.due_at is not None]
        return min(pending, default=None)

    def shutdown(self) -> list[str]:
        """Stop restarting; the running programs to stop now, last started first (the
        agents; the vehicle agent comes from :meth:`to_stop` once they have exited)."""
        self.stopping = True
        for state in self.states.values():
            state.due_at = None
        return self.to_stop()

    def to_stop(self) -> list[str]:
        """After :meth:`shutdown`: the running programs to tell to stop now (each once)."""
        if not self.stopping:
            return []
        running = [(n, s.program.stop_last) for n, s in reversed(self.states.items()) if s.running]
        agents_left = any(not last for _, last in running)  # the vehicle agent waits for them
        wave = [n for n, last in running
                if (not last or not agents_left) and n not in self._signalled]  # fmt: skip
        self._signalled.update(wave)
        return wave

    def finished(self) -> bool:
        """Nothing runs and nothing will be started again."""
        idle = not any(s.running for s in self.states.values())
        return idle and (self.stopping or self.next_deadline() is None)
