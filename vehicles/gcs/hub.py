"""`uav gcs`'s core, sans IO: a fleet's MAVLink streams for ground stations, and which
vehicle each ground-station message goes to.

Theory of operation. Each vehicle's ``uav/<id>/mavlink/from`` payloads (whole frames,
batched) are parsed with that vehicle's own codec (a codec per stream: a frame is never
split across vehicles), and every system id heard there is learned as that vehicle's. The
ground stations' side is :class:`vehicles.agent.gcs.GcsPorts`, the router of the vehicle
agent, with the whole fleet where the autopilot would be: the vehicles' messages go to
every ground station once (targeted ones only where their target was heard). A ground
station's message goes:

- targeted at a system (``target_system`` not 0): to the vehicles where that system was
  heard; to none when nobody was (dropped and counted, as mavlink-router drops it);
- broadcast (no target field, or target 0: heartbeats, a broadcast command): to every
  vehicle served.

Messages are never re-encoded (``raw_bytes``: sequence numbers and signatures survive)
and never go from one vehicle to another. Two vehicles whose autopilots speak as one
system id are a mistake a ground station cannot show (QGroundControl merges them):
:meth:`Hub.from_vehicle` reports it once per pair, and such a system's targeted
messages go to both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vehicles import mavlink as mav

_NOT_A_VEHICLE = mav.MAV_AUTOPILOT_INVALID  # a ground station's or a component's heartbeat


@dataclass
class _Stream:
    codec: mav.Codec
    systems: set[int] = field(default_factory=set)  # every source system heard
    autopilots: set[int] = field(default_factory=set)  # systems with an autopilot's heartbeat


@dataclass
class Hub:
    """The vehicles a ``uav gcs`` serves, their systems, and the routing to them."""

    streams: dict[str, _Stream] = field(default_factory=dict)
    dropped: int = 0  # ground-station messages for a system no vehicle has shown
    _warned: set[tuple[str, str, int]] = field(default_factory=set)

    def add(self, vehicle: str) -> None:
        self.streams.setdefault(vehicle, _Stream(mav.Codec(0, 0)))

    def remove(self, vehicle: str) -> None:
        self.streams.pop(vehicle, None)

    def systems(self, vehicle: str) -> set[int]:
        """The autopilot system ids heard from ``vehicle``."""
        stream = self.streams.get(vehicle)
        return set(stream.autopilots) if stream is not None else set()

    def from_vehicle(self, vehicle: str, payload: bytes) -> tuple[list[Any], list[str]]:
        """A ``/from`` payload of ``vehicle``: (its messages, in order; new notices: a
        system heard for the first time, two vehicles sharing a system id)."""
        stream = self.streams.get(vehicle)
        if stream is None:
            return [], []
        msgs = stream.codec.parse(payload)
        notices: list[str] = []
        for msg in msgs:
            system = msg.get_srcSystem()
            stream.systems.add(system)
            if msg.get_type() != "HEARTBEAT" or msg.autopilot == _NOT_A_VEHICLE:
                continue
            if system not in stream.autopilots:
                stream.autopilots.add(system)
                notices.append(f"vehicle {vehicle} is MAVLink system {system}")
            notices += self._clashes(vehicle, system)
        return msgs, notices

    def _clashes(self, vehicle: str, system: int) -> list[str]:
        out = []
        for other, stream in self.streams.items():
            pair = (min(vehicle, other), max(vehicle, other), system)
            if other == vehicle or system not in stream.autopilots or pair in self._warned:
                continue
            self._warned.add(pair)
            out.append(f"vehicles {pair[0]} and {pair[1]} both speak as MAVLink system "
                       f"{system}: a ground station shows them as one (give each its own "
                       "MAV_SYSID, SYSID_THISMAV before ArduPilot 4.7)")  # fmt: skip
        return out

    def to_vehicles(self, msgs: list[Any]) -> list[tuple[str, bytes]]:
        """Ground stations' messages: (vehicle, frame) for each place each one goes."""
        out: list[tuple[str, bytes]] = []
        for msg in msgs:
            target = int(getattr(msg, "target_system", 0) or 0)
            dests = [v for v, s in self.streams.items() if target == 0 or target in s.systems]
            if not dests:
                self.dropped += 1
                continue
            frame = mav.raw_bytes(msg)
            out += [(vehicle, frame) for vehicle in dests]
        return out
