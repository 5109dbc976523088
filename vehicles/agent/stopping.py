"""What the vehicle agent leaves the copter doing when it stops (SIGTERM, ``systemctl stop``).

Theory of operation. Once the agent is gone, nothing steers a copter in the modes a
companion computer flies (GUIDED holds its last target for ever; BRAKE holds still), so a
copter airborne in one of them gets the configured ``on_stop`` action first: ``rtl``
(default), ``land`` or ``hold`` (GUIDED, stopped where it is: for a pilot or ground station
to take over). A copter that is armed on the ground (taking off, or about to) gets LAND,
which lands it or disarms it. Every other mode is flown by the autopilot itself (RTL,
LAND, AUTO) or by a pilot on the sticks (LOITER, ALT_HOLD, ...): the agent's exit changes
nothing there, and taking a copter from its pilot would be the surprise. On the ground
and disarmed there is nothing to do. The agent then waits up to ``stop_wait_s`` for a
heartbeat showing the mode, so the log says whether the autopilot took it.
"""

from __future__ import annotations

from dataclasses import dataclass

from vehicles import mavlink as mav
from vehicles.agent.config import OnStop
from vehicles.agent.model import AutopilotModel

COMPANION_MODES = (mav.CopterMode.GUIDED, mav.CopterMode.GUIDED_NOGPS, mav.CopterMode.BRAKE)
ACTION_MODE = {
    "rtl": mav.CopterMode.RTL,
    "land": mav.CopterMode.LAND,
    "hold": mav.CopterMode.GUIDED,
}


@dataclass(frozen=True)
class StopAction:
    command: str  # the built-in command that does it (run as the vehicle's own)
    mode: int  # the HEARTBEAT custom_mode that confirms it
    why: str


def safe_action(model: AutopilotModel, on_stop: OnStop) -> StopAction | str:
    """The action to command before the agent exits, or a sentence why there is none."""
    if not model.link_up:
        return "the autopilot link is down: nothing can be commanded"
    if model.landed and not model.armed:
        return "on the ground, disarmed"
    if model.landed:
        return StopAction("land", mav.CopterMode.LAND, "armed on the ground")
    if model.custom_mode not in COMPANION_MODES:
        return f"airborne in {model.mode}: the autopilot or its pilot flies it, left as it is"
    return StopAction(on_stop, ACTION_MODE[on_stop], f"airborne in {model.mode}")


def confirmed(model: AutopilotModel, action: StopAction, sent_at: float) -> bool:
    """A heartbeat newer than ``sent_at`` shows the action's mode."""
    beat = model.heartbeat_at
    return model.custom_mode == action.mode and beat is not None and beat > sent_at
