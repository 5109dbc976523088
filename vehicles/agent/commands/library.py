"""The built-in command library; importing this module registers every built-in command.

| command | kind | done when |
|---|---|---|
| arm, disarm | motion | the heartbeat shows it (arm waits for prearm checks) |
| takeoff | motion | the altitude is reached |
| land, rtl | motion | landed and disarmed (rtl: at home) |
| set_mode | motion | the heartbeat shows the mode |
| hold | motion | stopped |
| goto, set_position, move_by | setpoint | the position is reached |
| set_velocity | setpoint | the velocity is reached |
| set_yaw | motion | the heading is reached |
| set_speed, gimbal, set_servo, spray | plain | COMMAND_ACK accepted |
| mission | motion | every item accepted (MISSION_ACK) |
| mission_start | motion | AUTO engaged (or the mission completed, ``wait=true``) |
| get_position, get_state | plain | at once, the answer in ``result`` |
| get_param, set_param | plain | the autopilot's PARAM_VALUE (set: echoing the value) |
| log, stop_agents | plain | at once |
| start_mission | plain | at once (the start shows on the status) |
"""

from __future__ import annotations

from vehicles.agent.commands import flight, missions, motion, params, payload, queries, start
from vehicles.agent.registry import REGISTRY

MODULES = (flight, missions, motion, payload, queries, start, params)
__all__ = ["MODULES", "REGISTRY"]
