"""Which telemetry the agent asks the autopilot for, and when it asks again.

ArduCopter sends only HEARTBEAT until streams are requested, and forgets the requests
when it reboots; so the agent requests every message interval when the link comes up,
and again whenever heartbeats flow but no stream data has arrived for ``RETRY_S``.
HOME_POSITION is requested until the autopilot has one.
"""

from __future__ import annotations

from typing import Any

from vehicles import mavlink as mav
from vehicles.agent.config import Rates
from vehicles.agent.model import AutopilotModel

RETRY_S = 3.0
HOME_RETRY_S = 2.0


def _fast(rates: Rates) -> list[tuple[int, float]]:
    ids = mav.MsgId
    fast = (ids.GLOBAL_POSITION_INT, ids.LOCAL_POSITION_NED, ids.ATTITUDE, ids.VFR_HUD)
    slow = (ids.SYS_STATUS, ids.GPS_RAW_INT, ids.BATTERY_STATUS, ids.EXTENDED_SYS_STATE,
            ids.HOME_POSITION, ids.MISSION_CURRENT)  # fmt: skip
    return [(int(i), rates.fast_hz) for i in fast] + [(int(i), rates.slow_hz) for i in slow]


def interval_command(target: int, msg_id: int, hz: float, confirmation: int = 0) -> Any:
    return mav.message(
        "COMMAND_LONG", target_system=target, target_component=mav.MAV_COMP_ID_AUTOPILOT1,
        command=mav.MavCmd.SET_MESSAGE_INTERVAL, confirmation=confirmation,
        param1=msg_id, param2=1e6 / hz,
    )  # fmt: skip


class StreamRequests:
    def __init__(self, rates: Rates) -> None:
        self.wanted = _fast(rates)
        self._requested_at: float | None = None
        self._home_at: float | None = None
        self.requests = 0

    def reset(self) -> None:
        """The link (re)connected: ask for everything at the next ``due``."""
        self._requested_at = None

    def due(self, m: AutopilotModel, now: float) -> list[Any]:
        out: list[Any] = []
        stale = m.stream_at is None or now - m.stream_at > RETRY_S
        if self._requested_at is None or (stale and now - self._requested_at > RETRY_S):
            self._requested_at = now
            self.requests += 1
            out += [interval_command(m.system_id, i, hz) for i, hz in self.wanted]
        if not m.home_valid and (self._home_at is None or now - self._home_at > HOME_RETRY_S):
            self._home_at = now
            out.append(mav.message(
                "COMMAND_LONG", target_system=m.system_id,
                target_component=mav.MAV_COMP_ID_AUTOPILOT1,
                command=mav.MavCmd.REQUEST_MESSAGE, param1=mav.MsgId.HOME_POSITION,
            ))  # fmt: skip
        return out
