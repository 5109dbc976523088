"""A mission agent's life in its process: the start it waits for, the stop, the handover.

A mission agent (croprow, circle) flies once, and only after an explicit start
(:mod:`agents.mission.start` decides; this module feeds it the vehicle's status and
publishes what it says as the agent's state, so ``uav ls`` shows "waiting for start").
``--start now`` counts on the first run only: ``uav run`` puts ``UAV_RESTART`` in a
restarted program's environment, and a restarted agent waits for ``start_mission``.
SIGTERM and SIGINT ask the agent to stop; a flying agent then hands the vehicle over:
``rtl`` as its last command, awaited until it runs (at most ``HANDOVER_S``), which the
vehicle agent flies on as its own once this agent is gone. When it does not get to run
in time, the vehicle agent's controller-loss rule (hold, then RTL) takes over.

Exit codes (``fabric.supervisor``): 0 the mission was flown (or never started), 3 it ended
early but safely (aborted to a landing, or stopped and handed over), 1 a failure. A
supervisor restarts a mission agent only after a failure.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import time
from collections.abc import Callable

from agents.mission.start import GateChange, StartGate
from agents.runtime import AgentRuntime
from fabric.messages import Ack, Status
from fabric.supervisor import ENV_RESTART, EXIT_MISSION_ENDED

log = logging.getLogger(__name__)
HANDOVER_S = 5.0  # for the handover's rtl to run (it may queue behind the running step)
POLL_S = 0.05
EXIT_DONE, EXIT_FAILED, EXIT_ENDED = 0, 1, EXIT_MISSION_ENDED


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--start",
        choices=("command", "now"),
        default="command",
        help="command: take off on a start_mission command sent to the vehicle after this "
        "agent came online (default); now: at once (on the first run only)",
    )


def start_now(args: argparse.Namespace, name: str) -> bool:
    """Whether ``--start now`` holds: asked for, and this is not a restart."""
    if args.start != "now":
        return False
    restart = os.environ.get(ENV_RESTART, "")
    if restart not in ("", "0"):
        print(f"{name}: restart {restart}: --start now applies to the first run only; "
              "waiting for start_mission", flush=True)  # fmt: skip
        return False
    return True


def stop_on_signals(rt: AgentRuntime) -> None:
    """SIGTERM and SIGINT ask the agent to stop (its loop then hands over and exits)."""

    def stop(signum: int, _frame: object) -> None:
        rt.request_stop(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)


def announce(rt: AgentRuntime, change: GateChange) -> None:
    rt.publish_state(change.state, change.detail)
    print(f"{rt.name}: {change.state}: {change.detail}", flush=True)


def wait_for_start(
    rt: AgentRuntime, gate: StartGate, step: Callable[[float], None] | None = None
) -> bool:
    """Until the gate says go (True) or the agent is asked to stop (False). ``step(now)``
    runs each turn (the crop-row agent reads a frame there and tells the gate its camera's
    condition); without one the loop sleeps ``POLL_S``."""
    seen: Status | None = None
    for change in gate.tick(time.monotonic()):
        announce(rt, change)
    while not rt.stop.is_set():
        if step is not None:
            step(time.monotonic())
        elif rt.stop.wait(POLL_S):
            break
        now = time.monotonic()
        _, status = rt.snapshot()
        fresh = status is not None and status is not seen
        changes = gate.on_status(status, now) if fresh and status else gate.tick(now)
        seen = status
        for change in changes:
            announce(rt, change)
        if gate.go:
            return True
    return False


def hand_over(rt: AgentRuntime, send: bool = True) -> tuple[bool, str]:
    """As a flying agent stops: ``rtl`` as its last command (``send``), awaited until it
    runs or the vehicle shows RTL or LAND; (handed over, a sentence saying how)."""
    _, status = rt.snapshot()
    if status is not None and status.landed and not status.armed:
        return True, "on the ground, disarmed: nothing to hand over"
    if not send:
        return True, "its RTL flies on as the vehicle's own"
    handle = rt.client.send(rt.vehicle, "rtl", {})
    deadline = time.monotonic() + HANDOVER_S
    while time.monotonic() < deadline:
        _, status = rt.snapshot()
        if any(a.status == "executing" for a in handle.acks) or (
            status is not None and status.mode in ("RTL", "LAND")
        ):
            return True, "handed over: RTL under way, the vehicle flies it on"
        ack: Ack | None = handle.ack
        if ack is not None:
            other = status.controller if status is not None else ""
            if ack.status != "done" and other not in ("", rt.name):
                return True, f"{other} is in control: nothing to hand over ({ack.detail})"
            return ack.status == "done", f"rtl {ack.status}: {ack.detail or 'landed'}"
        time.sleep(POLL_S)
    return False, (f"rtl did not start within {HANDOVER_S:g} s: the vehicle's controller-loss "
                   "rule takes over (hold, then RTL)")  # fmt: skip
