"""`uav run --config pi.toml`: start the vehicle agent and the agents, restart any that die.

The shell around :class:`fabric.supervisor.Supervisor`: one loop over a queue of events
(a child exited, a signal arrived) with the core's next deadline as the timeout. Each
child runs in its own process group with its output prefixed ``[name]``; a restarted one
has ``UAV_RESTART`` (its restart count) in its environment. SIGTERM or SIGINT stops them
all (SIGTERM, then SIGKILL after ``stop_timeout_s``): the agents first, last started
first, then the vehicle agent once they have exited (it commands its ``on_stop`` action
as it goes), and then ``uav run`` exits 0.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from fabric import node_config, signals
from fabric.supervisor import ENV_RESTART, Program, Start, Supervisor

Event = tuple[str, str, int]  # ("exit", name, code) | ("signal", "", signum)


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "run", help="run this node's vehicle agent and agents; restart any that die"
    )
    parser.add_argument("--config", required=True, help="run config (TOML), e.g. pi.toml")
    parser.add_argument("--dry-run", action="store_true", help="print the command lines, exit")
    parser.set_defaults(func=run)


def _say(text: str) -> None:
    print(f"uav run: {text}", flush=True)


def _pump(name: str, stream: IO[bytes]) -> None:
    for raw in stream:
        line = raw.decode(errors="replace").rstrip("\n")
        sys.stdout.write(f"[{name}] {line}\n")
        sys.stdout.flush()
    stream.close()


class Runner:
    """Performs the supervisor's effects with real processes."""

    def __init__(self, supervisor: Supervisor, stop_timeout_s: float) -> None:
        self.sup = supervisor
        self.stop_timeout_s = stop_timeout_s
        self.events: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.kill_at: float | None = None
        self.signalled: set[str] = set()  # sent SIGTERM while stopping

    def _spawn(self, start: Start) -> None:
        prog: Program = start.program
        now = time.monotonic()
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **prog.env}
        env.pop(ENV_RESTART, None)
        if start.restart:
            env[ENV_RESTART] = str(start.restart)
        try:
            proc = subprocess.Popen(
                prog.argv,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        except OSError as exc:
            _say(f"cannot start {prog.name}: {exc.strerror}: {prog.argv[0]}")
            self.sup.started(prog.name, now)
            self._exited(prog.name, 127)
            return
        self.sup.started(prog.name, now)
        self.procs[prog.name] = proc
        again = f" (restart {start.restart})" if start.restart else ""
        _say(f"started {prog.name} pid {proc.pid}{again}: {' '.join(prog.argv)}")
        assert proc.stdout is not None
        threading.Thread(target=_pump, args=(prog.name, proc.stdout), daemon=True).start()
        threading.Thread(target=self._wait, args=(prog.name, proc), daemon=True).start()

    def _wait(self, name: str, proc: subprocess.Popen[bytes]) -> None:
        self.events.put(("exit", name, proc.wait()))

    def _exited(self, name: str, code: int) -> None:
        self.procs.pop(name, None)
        when = self.sup.exited(name, code, time.monotonic())
        later = f"; restart in {when - time.monotonic():.1f} s" if when is not None else ""
        _say(f"{name} exited with code {code}{later}")

    def _signal(self, name: str, sig: int) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)

    def _stop(self, signum: int) -> None:
        if self.sup.stopping:
            return
        _say(f"{signal.Signals(signum).name}: stopping {len(self.procs)} program(s)")
        self._terminate(self.sup.shutdown())

    def _terminate(self, names: list[str]) -> None:
        """SIGTERM to ``names`` (the supervisor's next wave), SIGKILL if they linger."""
        if not names:
            return
        for name in names:
            self.signalled.add(name)
            self._signal(name, signal.SIGTERM)
        self.kill_at = time.monotonic() + self.stop_timeout_s

    def _timeout(self) -> float | None:
        deadlines = [d for d in (self.sup.next_deadline(), self.kill_at) if d is not None]
        return max(0.0, min(deadlines) - time.monotonic()) if deadlines else None

    def loop(self) -> int:
        for start in self.sup.start_all(time.monotonic()):
            self._spawn(start)
        while not self.sup.finished():
            try:
                kind, name, value = signals.get(self.events, self._timeout())
            except queue.Empty:
                kind, name, value = "tick", "", 0
            if kind == "exit":
                self._exited(name, value)
                self._terminate(self.sup.to_stop())  # the vehicle agent, once agents are gone
            elif kind == "signal":
                self._stop(value)
            if self.kill_at is not None and time.monotonic() >= self.kill_at:
                for left in [n for n in self.procs if n in self.signalled]:
                    _say(f"{left} did not stop in {self.stop_timeout_s:g} s: SIGKILL")
                    self._signal(left, signal.SIGKILL)
                self.kill_at = None
            for start in self.sup.due(time.monotonic()):
                self._spawn(start)
        codes = [s.last_exit for s in self.sup.states.values()]
        return 0 if self.sup.stopping or all(c == 0 for c in codes) else 1


def run(args: argparse.Namespace) -> int:
    config = node_config.load(args.config)
    programs = node_config.programs(config, Path(args.config).resolve().parent)
    if args.dry_run:
        for prog in programs:
            env = " ".join(f"{k}={v}" for k, v in sorted(prog.env.items()))
            policy = f"{prog.restart}, mission" if prog.mission else prog.restart
            print(f"{prog.name} [{policy}]: {env + ' ' if env else ''}{' '.join(prog.argv)}")
        return 0
    runner = Runner(Supervisor(programs, config.backoff), config.restart.stop_timeout_s)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: runner.events.put(("signal", "", signum)))
    return runner.loop()
