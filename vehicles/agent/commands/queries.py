"""Built-in commands that ask or tell rather than fly: get_position, get_state, log,
stop_agents."""

from __future__ import annotations

import msgspec

from fabric import arguments as a
from fabric.messages import LogRecord
from vehicles.agent.commands.flight import position_result
from vehicles.agent.flow import CommandFailed, Context, Emit, Flow
from vehicles.agent.registry import command


@command("get_position", a.NoArgs)
def get_position(ctx: Context, _args: a.NoArgs) -> Flow:
    """The current position (thesis getPosition) in the ack's result."""
    if ctx.model.position_at is None:
        raise CommandFailed("no position from the autopilot yet")
    return position_result(ctx.model)
    yield  # a generator, like every handler


@command("get_state", a.NoArgs, needs_link=False)
def get_state(ctx: Context, _args: a.NoArgs) -> Flow:
    """The full vehicle state in the ack's result (also queryable on uav/<id>/state)."""
    state = ctx.extra["state"]()
    return dict(msgspec.to_builtins(state))
    yield


LOG_BACKLOG = "log_backlog"  # ctx.extra: records handed to the shell, not yet written
MAX_LOG_BACKLOG = 64  # records waiting to be written at most (each up to ~64 KiB)


@command("log", a.LogArgs, needs_link=False)
def log_record(ctx: Context, args: a.LogArgs) -> Flow:
    """Append a record to the vehicle's flight log (JSON lines, with the position)."""
    waiting = ctx.extra.get(LOG_BACKLOG, 0)
    if waiting >= MAX_LOG_BACKLOG:  # a flood of large records must not fill the memory
        raise CommandFailed(f"the flight log is behind: {waiting} records wait to be written")
    record = LogRecord(
        source=ctx.source, record={**args.record, "position": position_result(ctx.model)}
    )
    yield Emit("log", record)  # the shell stamps it with the wall clock and writes it
    return {"logged": True}


@command("stop_agents", a.StopAgentsArgs, needs_link=False)
def stop_agents(ctx: Context, args: a.StopAgentsArgs) -> Flow:
    """Tell every agent of this vehicle to stop (thesis: end of the mission)."""
    yield Emit("stop_agents", args.reason)
    return {"stopped": True}
