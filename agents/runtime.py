"""What every agent has: a name, a liveliness token, a client, a view of its vehicle.

An :class:`AgentRuntime` declares ``agents/<name>/alive``, sends commands as source
``<name>`` through a :class:`fabric.client.Client`, follows its vehicle's position and
status telemetry and liveliness, publishes its products and state on
``uav/<id>/data/<kind>/<topic>``, and stops on the vehicle's ``stop_agents`` notice or,
when ``stop_when_landed`` is set, when the vehicle has landed after a mission (thesis).
Its state is repeated every ``STATE_REPEAT_S`` while it does not change, so a late
viewer (``uav ls``) learns what every agent is doing within that time.
Callbacks run on zenoh threads; they only record and set events.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

from fabric import keys, messages
from fabric import session as fabric_session
from fabric.client import Client
from fabric.discovery import Directory, declare_agent
from fabric.errors import DecodeError
from fabric.messages import AgentStatus, Position, Status, Telemetry

log = logging.getLogger(__name__)
CONTROL_KEY_AGENT = "vehicle"  # uav/<id>/data/vehicle/control carries stop_agents
CONTROL_TOPIC = "control"
STATE_REPEAT_S = 0.5


@dataclass
class VehicleView:
    """The latest telemetry of the agent's vehicle, with a short position history."""

    position: Position | None = None
    status: Status | None = None
    online: bool = False
    history: list[Position] = field(default_factory=list)  # by time_boot_s, last ~10 s

    def position_at(self, time_boot_s: float) -> Position | None:
        """The position interpolated at autopilot time ``time_boot_s`` (nearest at ends)."""
        hist = self.history
        if not hist:
            return None
        if time_boot_s <= hist[0].time_boot_s:
            return hist[0]
        for before, after in itertools.pairwise(hist):
            if before.time_boot_s <= time_boot_s <= after.time_boot_s:
                span = after.time_boot_s - before.time_boot_s
                w = (time_boot_s - before.time_boot_s) / span if span > 0 else 0.0
                return _lerp(before, after, w)
        return hist[-1]


def _lerp(a: Position, b: Position, w: float) -> Position:
    mix = {
        f: getattr(a, f) + (getattr(b, f) - getattr(a, f)) * w
        for f in (
            "lat_deg",
            "lon_deg",
            "alt_msl_m",
            "alt_rel_m",
            "north_m",
            "east_m",
            "down_m",
            "time_boot_s",
        )
    }
    return msgspec.structs.replace(
        a, heading_deg=b.heading_deg if w > 0.5 else a.heading_deg, **mix
    )


class AgentRuntime:
    def __init__(
        self,
        session: zenoh.Session,
        kind: str,
        vehicle: str,
        *,
        name: str | None = None,
        priority: int = 10,
        stop_when_landed: bool = True,
        args: argparse.Namespace | None = None,
    ) -> None:
        """``args``: the command line, for the signing key it names (``--sign-key``, or
        ``sign.key`` in ``--credentials``): with one, every command is signed."""
        self.session = session
        self.kind = keys.validate_id(kind, "agent kind")
        self.vehicle = keys.validate_id(vehicle)
        self.name = keys.validate_id(name or f"{kind}-{vehicle}", "agent name")
        self.stop = threading.Event()
        self.stop_reason = ""
        self.view = VehicleView()
        self.mission_started = False
        self.stop_when_landed = stop_when_landed
        signer = fabric_session.signer_from_args(args, self.name) if args is not None else None
        self.client = Client(session, self.name, priority=priority, signer=signer)
        self._lock = threading.Lock()
        self._state_lock = threading.Lock()  # one state put at a time: the last one wins
        self._state: tuple[AgentStatus, float] | None = None  # the last, and when (monotonic)
        self._closed = threading.Event()
        self._token = declare_agent(session, self.name)
        self._vehicle_events: list[bool] = []
        self._subs: list[Any] = [
            session.declare_subscriber(
                keys.data(vehicle, CONTROL_KEY_AGENT, CONTROL_TOPIC), self._on_control
            ),
        ]
        self.client.subscribe_telemetry(vehicle, "position", self._on_telemetry)
        self.client.subscribe_telemetry(vehicle, "status", self._on_telemetry)
        self._directory = Directory(session, self._on_liveliness)
        self._repeater = threading.Thread(target=self._repeat_state, daemon=True)
        self._repeater.start()

    # --- zenoh threads -----------------------------------------------------------------

    def _on_control(self, sample: zenoh.Sample) -> None:
        try:
            notice = messages.decode(sample.payload.to_bytes(), AgentStatus)
        except DecodeError as exc:
            log.warning("dropping control notice: %s", exc)
            return
        if notice.state == "stop_agents":
            self.request_stop(f"stop_agents from the vehicle: {notice.detail or 'no reason'}")

    def _on_telemetry(self, _vehicle: str, topic: str, sample: Telemetry) -> None:
        with self._lock:
            if topic == "position" and isinstance(sample, Position):
                self.view.position = sample
                hist = self.view.history
                hist.append(sample)
                while hist and sample.time_boot_s - hist[0].time_boot_s > 10.0:
                    hist.pop(0)
            elif isinstance(sample, Status):
                self.view.status = sample
                landed = sample.landed and not sample.armed
                if self.stop_when_landed and self.mission_started and landed:
                    self.request_stop("the vehicle landed after the mission")

    def _on_liveliness(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle" and name == self.vehicle:
            with self._lock:
                self.view.online = online
                self._vehicle_events.append(online)

    # --- for the agent's loop ----------------------------------------------------------

    def request_stop(self, reason: str) -> None:
        if not self.stop.is_set():
            self.stop_reason = reason
            log.info("%s stopping: %s", self.name, reason)
            self.stop.set()

    def vehicle_events(self) -> list[bool]:
        """Liveliness changes of the vehicle since the last call (True: online)."""
        with self._lock:
            events, self._vehicle_events = self._vehicle_events, []
        return events

    def snapshot(self) -> tuple[Position | None, Status | None]:
        with self._lock:
            return self.view.position, self.view.status

    def position_at(self, time_boot_s: float) -> Position | None:
        with self._lock:
            return self.view.position_at(time_boot_s)

    def publish(self, topic: str, value: Any) -> None:
        self.session.put(keys.data(self.vehicle, self.kind, topic), messages.encode(value))

    def publish_state(
        self,
        state: str,
        detail: str,
        counters: dict[str, int] | None = None,
        *,
        topic: str = "state",
    ) -> None:
        """An ``AgentStatus`` on ``uav/<id>/data/<kind>/<topic>`` (``state``: the agent's
        own, repeated while it lasts; ``camera``: its camera's condition)."""
        status = AgentStatus(
            agent=self.name,
            vehicle=self.vehicle,
            state=state,
            detail=detail,
            at=time.time(),
            counters=counters or {},
        )
        if topic != "state":
            self.publish(topic, status)
            return
        with self._state_lock:
            self.publish(topic, status)
            self._state = (status, time.monotonic())

    def _repeat_state(self) -> None:
        while not self._closed.wait(STATE_REPEAT_S / 2):
            with self._state_lock:
                if self._state is None or time.monotonic() - self._state[1] < STATE_REPEAT_S:
                    continue
                status = msgspec.structs.replace(self._state[0], at=time.time())
                self.publish("state", status)
                self._state = (status, time.monotonic())

    def close(self) -> None:
        self._closed.set()
        self._repeater.join(timeout=2.0)
        self._directory.close()
        for sub in self._subs:
            sub.undeclare()
        self.client.close()
        self._token.undeclare()
