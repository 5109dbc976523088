"""Built-in parameter commands: get_param and set_param, confirmed by PARAM_VALUE.

ArduPilot answers PARAM_REQUEST_READ and PARAM_SET with a PARAM_VALUE, and a name it
does not know with nothing at all, so both commands retry like a COMMAND_ACK wait
(``PARAM_TRIES`` requests, ``PARAM_TIMEOUT_S`` each) and then fail saying so.
``set_param`` reads the parameter first (it must exist; its type goes in PARAM_SET) and
is done when the echoed value is the requested one as a float32; an autopilot that
stores something else (an integer parameter rounds, clamps to its type) fails the
command with the value it kept. Values are those on the wire: numbers in the
parameter's own unit (``RTL_ALT_M`` in metres on ArduCopter 4.7, ``RTL_ALT`` in cm before).
"""

from __future__ import annotations

import math
import struct
from typing import Any

from fabric import arguments as a
from vehicles import mavlink as mav
from vehicles.agent.flow import CommandFailed, Context, Flow, Recv, Send
from vehicles.agent.registry import command

PARAM_TIMEOUT_S = 1.0
PARAM_TRIES = 3
NO_INDEX = 65535  # a PARAM_VALUE that answers a set or a read by name (index -1)
_INTEGER = {mav.MavParamType.INT8, mav.MavParamType.INT16, mav.MavParamType.INT32,
            mav.MavParamType.UINT8, mav.MavParamType.UINT16, mav.MavParamType.UINT32}  # fmt: skip


def float32(value: float) -> float:
    """``value`` as a PARAM_VALUE carries it."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def same_value(echoed: float, requested: float) -> bool:
    """The autopilot holds what was asked, to float32 precision."""
    wanted = float32(requested)
    return echoed == wanted or math.isclose(echoed, wanted, rel_tol=1e-6, abs_tol=1e-9)


def type_name(param_type: int) -> str:
    try:
        return mav.MavParamType(param_type).name
    except ValueError:
        return f"MAV_PARAM_TYPE {param_type}"


def param_result(msg: Any) -> dict[str, Any]:
    value = float(msg.param_value)
    integer = msg.param_type in _INTEGER and value.is_integer()
    return {"name": mav.text_of(msg.param_id), "value": int(value) if integer else value,
            "type": type_name(msg.param_type)}  # fmt: skip


def _named(name: str) -> Any:
    def match(msg: Any) -> bool:
        return (
            msg.get_type() == "PARAM_VALUE"
            and msg.get_srcComponent() == mav.MAV_COMP_ID_AUTOPILOT1
            and mav.text_of(msg.param_id) == name
        )

    return match


def read_param(ctx: Context, name: str) -> Flow:
    """PARAM_REQUEST_READ by name until a PARAM_VALUE of ``name`` comes back."""
    for _ in range(PARAM_TRIES):
        yield Send(mav.message(
            "PARAM_REQUEST_READ", target_system=ctx.target_system,
            target_component=mav.MAV_COMP_ID_AUTOPILOT1, param_id=name.encode(), param_index=-1,
        ))  # fmt: skip
        try:
            msg = yield Recv(_named(name), PARAM_TIMEOUT_S, f"PARAM_VALUE of {name}")
        except CommandFailed:
            continue
        return param_result(msg) | {"msg": msg}
    raise CommandFailed(
        f"no PARAM_VALUE for {name} after {PARAM_TRIES} requests: the autopilot has no "
        "parameter of that name (ArduPilot does not answer unknown names)"
    )


@command("get_param", a.GetParamArgs)
def get_param(ctx: Context, args: a.GetParamArgs) -> Flow:
    """Read an autopilot parameter (PARAM_REQUEST_READ); name, value and type in result."""
    found = yield from read_param(ctx, args.name)
    assert found is not None
    found.pop("msg")
    return found


@command("set_param", a.SetParamArgs)
def set_param(ctx: Context, args: a.SetParamArgs) -> Flow:
    """Set an autopilot parameter (PARAM_SET), done when its PARAM_VALUE echoes the value."""
    found = yield from read_param(ctx, args.name)
    assert found is not None
    param_type = int(found["msg"].param_type)
    for _ in range(PARAM_TRIES):
        yield Send(mav.message(
            "PARAM_SET", target_system=ctx.target_system,
            target_component=mav.MAV_COMP_ID_AUTOPILOT1, param_id=args.name.encode(),
            param_value=args.value, param_type=param_type,
        ))  # fmt: skip
        try:
            msg = yield Recv(_echo(args.name, args.value), PARAM_TIMEOUT_S,
                             f"PARAM_VALUE of {args.name}")  # fmt: skip
        except CommandFailed:
            continue
        if same_value(float(msg.param_value), args.value):
            return param_result(msg)
        raise CommandFailed(
            f"the autopilot stored {args.name} = {msg.param_value:g}, not {args.value:g} "
            f"(the parameter is {type_name(param_type)})"
        )
    raise CommandFailed(
        f"no PARAM_VALUE confirming {args.name} = {args.value:g} after {PARAM_TRIES} tries"
    )


def _echo(name: str, value: float) -> Any:
    """The answer to our PARAM_SET: the value asked for, or a set reply (index -1) with
    another one; a list stream's PARAM_VALUE with an older value is not an answer."""
    named = _named(name)

    def match(msg: Any) -> bool:
        return named(msg) and (
            msg.param_index == NO_INDEX or same_value(float(msg.param_value), value)
        )

    return match
