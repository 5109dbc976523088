"""When a mission agent may take off: an explicit start, a vehicle ready, a live camera.

Theory of operation. The gate waits for the vehicle (its first status saying the
autopilot link is up), then for a start. A start is ``--start now`` on the command line (honoured at
once, on the first run only: the shell passes ``start_now=False`` to a restarted agent),
or a ``start_mission`` command the vehicle agent accepted, which shows on its status as a
new ``mission_start`` id naming this agent (by name or kind) or any. The id seen in the
first status is remembered, not acted on: a start already there when the agent came
online is stale, so an agent restarted after a crash never flies on an old one. Each
change of the id after that is a new start.

A start is taken only for a vehicle on the ground, disarmed, with its autopilot link up
(a mission begins with its take-off); a mission that needs its camera also waits up to
``camera_wait_s`` for the camera to be live (a good frame within its window). A start
that cannot be taken is refused with the reason, published, and never retried by
itself: the agent waits for the next ``start_mission`` (a refused ``--start now`` too, so
that a restart by any supervisor cannot turn it into a late take-off). GO is final.

Inputs carry ``now``; outputs are :class:`GateChange` effects (the agent's published
state). No IO, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from fabric.messages import Status

Phase = Literal["vehicle", "start", "camera", "go"]
WAITING = "waiting for start"


@dataclass(frozen=True)
class GateChange:
    state: str  # the agent's state: "waiting for the vehicle", WAITING, "waiting for camera", "go"
    detail: str


@dataclass
class StartGate:
    name: str  # the agent's name (croprow-1): a start may name it
    kind: str  # its kind (croprow): or that
    start_now: bool = False
    needs_camera: bool = False
    camera_wait_s: float = 5.0
    phase: Phase = "vehicle"
    _seen: str | None = None  # the status's mission_start as last seen (None: no status yet)
    _baseline: str = ""  # ... in the first status: stale
    _status: Status | None = None
    _start: str = ""  # the start being taken: "--start now" or "start_mission <id>"
    _camera_since: float = 0.0
    _camera_why: str = "no frame yet"  # why the camera is not live ("" while it is)
    _out: list[GateChange] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._out.append(GateChange("waiting for the vehicle", "no status from it yet"))

    @property
    def go(self) -> bool:
        return self.phase == "go"

    def on_status(self, status: Status, now: float) -> list[GateChange]:
        """A status sample of the vehicle (the latest: a missed one loses no start)."""
        first, self._status = self._seen is None, status
        if first:
            self._baseline = status.mission_start
        changed = not first and status.mission_start not in ("", self._seen)
        self._seen = status.mission_start
        ours = status.mission_start_agent in ("", self.name, self.kind)
        if self.phase == "vehicle" and status.link == "ok":
            self._vehicle_ready(now, ours)
        elif first:
            self._out.append(GateChange("waiting for the vehicle", "its autopilot link is down"))
        elif changed and ours and self.phase == "start":
            self._take(f"start_mission {status.mission_start}", now)
        return self.tick(now)

    def _vehicle_ready(self, now: float, ours: bool) -> None:
        """The vehicle's link is up: judge ``--start now``, or say what the agent waits for
        (a start that came after the agent, while the link was down, counts)."""
        start = self._seen or ""
        if self.start_now:
            self._take("--start now", now)
        elif start not in ("", self._baseline) and ours:
            self._take(f"start_mission {start}", now)
        elif start:
            self._wait(f"start {start} came before this agent: stale, ignored")
        else:
            self._wait("send start_mission to this vehicle to fly the mission")

    def on_camera(self, why_not: str) -> None:
        """Why the camera is not live ("" while it is: a good frame within its window)."""
        self._camera_why = why_not

    def tick(self, now: float) -> list[GateChange]:
        self._check_camera(now)
        return self._drain()

    def _check_camera(self, now: float) -> None:
        if self.phase != "camera":
            return
        if not self._camera_why:
            self._go(f"{self._start}: the camera is live")
        elif now - self._camera_since >= self.camera_wait_s:
            wait = f"{self.camera_wait_s:g} s ({self._camera_why})"
            self._wait(f"{self._start} refused: no good camera frame in {wait}; not taking off")

    def _take(self, start: str, now: float) -> None:
        self._start = start
        if why := self._not_ready():
            self._wait(f"{start} refused: {why}; not taking off")
        elif self.needs_camera:
            self._camera_since = now
            self.phase = "camera"
            self._out.append(GateChange("waiting for camera", f"{start}: {self._camera_why}"))
            self._check_camera(now)
        else:
            self._go(start)

    def _not_ready(self) -> str:
        st = self._status
        if st is None or st.link != "ok":
            return "the vehicle's autopilot link is down"
        if st.armed or not st.landed:
            state = "armed" if st.landed else "in the air"
            return f"the vehicle is {state} ({st.mode}): a mission starts on the ground"
        return ""

    def _wait(self, detail: str) -> None:
        self.phase = "start"
        self._out.append(GateChange(WAITING, detail))

    def _go(self, detail: str) -> None:
        self.phase = "go"
        self._out.append(GateChange("go", detail))

    def _drain(self) -> list[GateChange]:
        out, self._out = self._out, []
        return out
