"""Built-in command that starts a mission agent: start_mission.

A mission agent (``uav agent croprow``, ``uav agent circle``) arms and takes off only after
an explicit start. ``start_mission`` is that start: the vehicle agent checks who sent it
like every command (in the secure setup only the operator may), and, once accepted,
shows it on the vehicle's status telemetry (``mission_start``: this command's id,
``mission_start_agent``: the agent it names, "" for any). A mission agent takes off on a
start it saw appear there after it came online; one already there when it started is
stale, so an agent restarted after a crash never flies on an old start. The command
takes no motion control: it moves nothing itself.
"""

from __future__ import annotations

import logging

from fabric import arguments as a
from vehicles.agent.flow import Context, Flow
from vehicles.agent.registry import command

log = logging.getLogger(__name__)
SHARED_KEY = "mission_start"  # ctx.extra[...] = (command id, agent): read by the status


@command("start_mission", a.StartMissionArgs)
def start_mission(ctx: Context, args: a.StartMissionArgs) -> Flow:
    """Start a waiting mission agent (``agent``: its name or kind; "" any), via the status."""
    ctx.extra[SHARED_KEY] = (ctx.command_id, args.agent)
    who = args.agent or "any mission agent"
    log.info("mission start %s from %s for %s", ctx.command_id, ctx.source, who)
    return {"mission_start": ctx.command_id, "agent": args.agent}
    yield  # a generator, like every handler
