"""The crop-row mission closed around the simulator in memory, under a fake clock.

The vehicle core and the sim core are paired (``tests/pairing.py``); every ``frame_s``
the sim's true pose is rendered by the field's renderer, the frame goes through the same
detection and follower as the agent, and the mission's commands go to the core as the
agent's source. Nothing here touches a socket: a whole field flies in seconds.
"""

from __future__ import annotations

import math
from typing import Any

from pairing import Pair

from agents.croprow.loop import see
from agents.mission.croprow import CropRowMission, Guidance, MissionConfig, Send, StateChange
from vehicles.agent.config import VehicleConfig
from vehicles.sim.fieldmodel import FieldSpec, default_field
from vehicles.sim.render import Renderer, View


class ClosedLoop:
    def __init__(self, field: FieldSpec | None = None, config: MissionConfig | None = None,
                 frame_s: float = 0.1) -> None:  # fmt: skip
        self.spec = field or default_field()
        self.renderer = Renderer(self.spec)
        self.pair = Pair(VehicleConfig(id="1", system_id=1, arm_wait_s=30.0), dt=0.02)
        rows = self.spec.rows
        default = MissionConfig(rows=rows.count, row_spacing_m=rows.spacing_m)
        self.mission = CropRowMission(config or default)  # fmt: skip
        self.frame_s = frame_s
        self.tags: dict[str, str] = {}  # command id -> mission tag
        self.seen_acks = 0
        self.path: list[tuple[float, float, str]] = []
        self.states: list[str] = []
        cam = self.spec.camera
        self.camera = (cam.fov_deg, cam.tilt_deg)  # the frame's size is the render's

    def _perform(self, effects: list[Any]) -> None:
        for eff in effects:
            if isinstance(eff, Send):
                cid = self.pair.send(eff.name, eff.args, source="croprow", priority=10,
                                     ttl_s=eff.ttl_s)  # fmt: skip
                self.tags[cid] = eff.tag
            elif isinstance(eff, StateChange):
                self.states.append(eff.state)

    def _frame(self) -> Guidance | None:
        pose = self.pair.sim.pose_at(self.pair.sim.boot_s)
        view = View(north_m=pose.north_m, east_m=pose.east_m, down_m=pose.down_m,
                    yaw_deg=math.degrees(pose.yaw_rad), tilt_deg=self.camera[1])  # fmt: skip
        image = self.renderer.render(view).rgb
        fov, tilt = self.camera
        return see(image, (fov, tilt, max(pose.alt_rel_m, 0.3)))[2]

    def run(self, max_s: float = 400.0) -> None:
        p = self.pair
        self._perform(self.mission.start(p.t))
        next_frame = p.t
        while p.t < max_s and self.mission.state != "done":
            p.step()
            m = p.core.model
            self.mission.on_position(m.north_m, m.east_m, m.alt_rel_m, m.heading_deg)
            self.path.append((m.north_m, m.east_m, self.mission.state))
            while self.seen_acks < len(p.acks):  # a reply may add acks: take those too
                ack = p.acks[self.seen_acks]
                self.seen_acks += 1
                if ack.terminal and ack.id in self.tags:
                    self._perform(self.mission.on_ack(self.tags[ack.id], ack.status,
                                                      ack.detail, p.t))  # fmt: skip
            self._perform(self.mission.on_status(m.landed, m.armed))
            if p.t >= next_frame:
                next_frame += self.frame_s
                self._perform(self.mission.on_frame(self._frame(), p.t))
            self._perform(self.mission.tick(p.t))
