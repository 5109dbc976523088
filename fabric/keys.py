"""Every key expression of the fabric, built and parsed here and nowhere else.

| key                              | writer                 |
|----------------------------------|------------------------|
| ``uav/<id>/cmd/<name>``          | agents, operators      |
| ``uav/<id>/ack/<source>``        | vehicle agent          |
| ``uav/<id>/telemetry/<topic>``   | vehicle agent          |
| ``uav/<id>/state``               | vehicle agent (query)  |
| ``uav/<id>/camera/<name>``       | camera / simulator     |
| ``uav/<id>/data/<agent>/<topic>``| agents                 |
| ``uav/<id>/alive``               | vehicle (liveliness)   |
| ``uav/<id>/mavlink/from``        | vehicle agent          |
| ``uav/<id>/mavlink/to``          | ground stations        |
| ``agents/<agent>/alive``         | agents (liveliness)    |

Vehicle ids and agent names match ``[a-z0-9][a-z0-9-]{0,31}``. Command names, sources
and topics also allow ``_`` because command names are snake_case (``set_position``);
the DESIGN table says "likewise", and a key segment without ``_`` could not carry them.
Everything is lowercase on purpose: a router's access-control rule on
``uav/*/cmd/arm`` must not be bypassable by publishing ``uav/1/cmd/ARM``.

Fleets. A process in fleet ``<fleet>`` (``--fleet``) opens its session in the zenoh
namespace ``fleet/<fleet>``: zenoh prefixes every key it sends with it and strips it from
every key it receives, so the keys above stay the same inside every fleet and two fleets
never match each other's keys. The fleet ``default`` has no namespace: its keys are the
bare ones of the table, which any zenoh client in any language reaches. Fleet names
match ``[a-z0-9][a-z0-9-]{0,31}``, like vehicle ids.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from fabric.errors import InvalidKeyError

ROOT = "uav"
AGENTS_ROOT = "agents"
FLEET_ROOT = "fleet"
DEFAULT_FLEET = "default"  # no namespace: the bare keys
ALL = "*"

TELEMETRY_TOPICS = ("position", "attitude", "velocity", "battery", "gps", "status", "home")
# the vehicle's MAVLink stream: from the autopilot (to the ground), to the autopilot
MAVLINK_DIRECTIONS = ("from", "to")

_ID = re.compile(r"[a-z0-9][a-z0-9-]{0,31}")
_NAME = re.compile(r"[a-z0-9][a-z0-9_-]{0,31}")

KeyKind = Literal[
    "cmd", "ack", "telemetry", "state", "camera", "data", "alive", "agent_alive", "mavlink"
]


def validate_id(value: str, what: str = "vehicle id") -> str:
    """Return ``value`` if it is a valid vehicle id or agent name, else raise."""
    if not isinstance(value, str) or not _ID.fullmatch(value):
        raise InvalidKeyError(
            f"invalid {what} {value!r}: expected 1-32 of [a-z0-9-], starting with [a-z0-9]"
        )
    return value


def validate_name(value: str, what: str = "name") -> str:
    """Return ``value`` if it is a valid command name, source or topic, else raise."""
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise InvalidKeyError(
            f"invalid {what} {value!r}: expected 1-32 of [a-z0-9_-], starting with [a-z0-9]"
        )
    return value


def validate_fleet(value: str) -> str:
    """Return ``value`` if it is a valid fleet name, else raise."""
    return validate_id(value, "fleet name")


def fleet_namespace(fleet: str) -> str:
    """The zenoh namespace of ``fleet``: ``fleet/<fleet>``, or "" for the default fleet."""
    validate_fleet(fleet)
    return "" if fleet == DEFAULT_FLEET else f"{FLEET_ROOT}/{fleet}"


def is_name(value: str) -> bool:
    return isinstance(value, str) and _NAME.fullmatch(value) is not None


def _vehicle(vehicle: str) -> str:
    return vehicle if vehicle == ALL else validate_id(vehicle)


def _seg(value: str, what: str) -> str:
    return value if value == ALL else validate_name(value, what)


def cmd(vehicle: str, name: str) -> str:
    """``uav/<id>/cmd/<name>``; ``vehicle='*'`` addresses the fleet."""
    return f"{ROOT}/{_vehicle(vehicle)}/cmd/{_seg(name, 'command name')}"


def cmd_subscription(vehicle: str) -> str:
    """What a vehicle agent subscribes to: its own commands (fleet puts match too)."""
    return f"{ROOT}/{validate_id(vehicle)}/cmd/*"


def ack(vehicle: str, source: str) -> str:
    return f"{ROOT}/{_vehicle(vehicle)}/ack/{_seg(source, 'source')}"


def telemetry(vehicle: str, topic: str = ALL) -> str:
    if topic != ALL and topic not in TELEMETRY_TOPICS:
        raise InvalidKeyError(
            f"unknown telemetry topic {topic!r}: expected one of {', '.join(TELEMETRY_TOPICS)}"
        )
    return f"{ROOT}/{_vehicle(vehicle)}/telemetry/{topic}"


def state(vehicle: str) -> str:
    return f"{ROOT}/{_vehicle(vehicle)}/state"


def camera(vehicle: str, name: str) -> str:
    return f"{ROOT}/{_vehicle(vehicle)}/camera/{_seg(name, 'camera name')}"


def data(vehicle: str, agent: str, topic: str) -> str:
    agent_seg = agent if agent == ALL else validate_id(agent, "agent name")
    return f"{ROOT}/{_vehicle(vehicle)}/data/{agent_seg}/{_seg(topic, 'topic')}"


def mavlink_from(vehicle: str) -> str:
    """``uav/<id>/mavlink/from``: the autopilot's MAVLink frames, batched, to the ground."""
    return f"{ROOT}/{_vehicle(vehicle)}/mavlink/from"


def mavlink_to(vehicle: str) -> str:
    """``uav/<id>/mavlink/to``: ground stations' MAVLink frames to the autopilot (a command
    path: the router lets only operators publish here)."""
    return f"{ROOT}/{_vehicle(vehicle)}/mavlink/to"


def vehicle_alive(vehicle: str = ALL) -> str:
    return f"{ROOT}/{_vehicle(vehicle)}/alive"


def agent_alive(agent: str = ALL) -> str:
    agent_seg = agent if agent == ALL else validate_id(agent, "agent name")
    return f"{AGENTS_ROOT}/{agent_seg}/alive"


def command_target(key: str) -> tuple[str, str]:
    """(vehicle, command name) of a command key: ``uav/<id>/cmd/<name>``, or a fleet put's
    ``uav/*/cmd/<name>`` (vehicle ``'*'``); :class:`InvalidKeyError` for any other key."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[2] != "cmd":
        raise InvalidKeyError(f"not a command key: {key!r}")
    return _vehicle(parts[1]), validate_name(parts[3], "command name")


@dataclass(frozen=True, slots=True)
class Key:
    """A parsed concrete key: ``kind`` plus whichever of the segments it has."""

    kind: KeyKind
    vehicle: str = ""
    name: str = ""  # command name, ack source, telemetry topic, camera name, data topic,
    # or a MAVLink direction (from, to)
    agent: str = ""


def parse(key: str) -> Key:
    """Parse a concrete key of the table; raise :class:`InvalidKeyError` otherwise."""
    parts = str(key).split("/")
    if len(parts) == 3 and parts[0] == AGENTS_ROOT and parts[2] == "alive":
        return Key("agent_alive", agent=validate_id(parts[1], "agent name"))
    if len(parts) < 3 or parts[0] != ROOT:
        raise InvalidKeyError(f"not a fabric key: {key!r}")
    vehicle = validate_id(parts[1])
    kind, rest = parts[2], parts[3:]
    if kind in ("state", "alive") and not rest:
        return Key(kind, vehicle)  # type: ignore[arg-type]
    if kind in ("cmd", "ack", "camera") and len(rest) == 1:
        return Key(kind, vehicle, validate_name(rest[0], f"{kind} segment"))  # type: ignore[arg-type]
    if kind == "telemetry" and len(rest) == 1 and rest[0] in TELEMETRY_TOPICS:
        return Key("telemetry", vehicle, rest[0])
    if kind == "mavlink" and len(rest) == 1 and rest[0] in MAVLINK_DIRECTIONS:
        return Key("mavlink", vehicle, rest[0])
    if kind == "data" and len(rest) == 2:
        agent = validate_id(rest[0], "agent name")
        return Key("data", vehicle, validate_name(rest[1], "topic"), agent)
    raise InvalidKeyError(f"not a fabric key: {key!r}")


def parse_sample(key: str) -> Key:
    """Parse the key a sample was put on: a concrete key of the table, or a fleet command
    ``uav/*/cmd/<name>`` (its ``vehicle`` is ``*``); raise :class:`InvalidKeyError`."""
    parts = str(key).split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[1] == ALL and parts[2] == "cmd":
        return Key("cmd", ALL, validate_name(parts[3], "cmd segment"))
    return parse(key)
