"""What the vehicle core hands its shell (effects), and the names it reserves.

The core (:mod:`vehicles.agent.core`) returns a list of effects from each call: MAVLink to
write, acks and telemetry to publish, log records (:class:`~vehicles.agent.flow.Emit`), and
the bench's trace of a command's first MAVLink write. The shell writes the MAVLink at once
and publishes the rest in order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fabric import messages
from fabric.messages import Ack
from vehicles.agent.executor import Request
from vehicles.agent.flow import Emit

INTERNAL_SOURCE = "vehicle"
INTERNAL_PRIORITY = 1_000  # above any network priority (0..255)
# refusals of who sent a command: counted even for a re-sent id (which gets no second ack)
AUTH_REFUSALS = frozenset({"signature", "unsigned", "replay"})
CLAIMED = "claimed:"  # prefixes the id of a refusal answered under the vehicle's own source
GCS_COMMANDER = ":gcs"  # the commander while a routed ground station flies (no source's name)


# Effects are plain slotted records: built several times per command, and a frozen
# dataclass costs four times as much to build (object.__setattr__ per field).


@dataclass(slots=True)
class MavOut:
    msg: Any


@dataclass(slots=True)
class AckPublish:
    ack: Ack
    encoding: messages.Encoding
    key: bytes | None = None  # sign with this (the secret of the source it answers)


@dataclass(slots=True)
class TelemetryOut:
    topic: str
    sample: messages.Telemetry


@dataclass(slots=True)
class Executed:
    """A command's handler wrote its first MAVLink message (for latency tracing)."""

    request: Request
    at: float


Effect = MavOut | AckPublish | TelemetryOut | Emit | Executed
