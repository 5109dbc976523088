"""The crop-row agent's loop: frames → rows → guidance → the mission → commands.

One thread: it reads frames with a short timeout (so the mission's timers run when the
camera is silent), hands acks, telemetry and liveliness to the mission and performs its
effects. Vision is pure (``agents.vision.croprow``, ``agents.vision.follower``); the mission
is sans-IO.
Frames pass ``agents.camera.health.CameraHealth`` first: a bad frame (undecodable, or of
another size) never reaches the mission, and each change of the camera's condition is
logged and published on ``uav/<id>/data/croprow/camera``. The mission's state changes go
to ``uav/<id>/data/croprow/state``. A frame's commands go out before its detection
(``uav/<id>/data/croprow/rows``, every other frame), so viewers never delay a setpoint;
with ``--trace FILE`` each frame's times and commands are written there
(:mod:`agents.croprow.trace`, for ``uav bench loop``).
Before the mission it waits for a start (``agents.mission.start``: ``--start now`` or
``start_mission``) with the camera live; when asked to stop in flight it hands over
(``agents.lifecycle``).
"""

from __future__ import annotations

import argparse
import functools
import logging
import queue
import time
from typing import Any

from agents import lifecycle
from agents.camera.health import CameraHealth
from agents.croprow.trace import FrameTrace
from agents.mission.croprow import CropRowMission, Guidance, MissionConfig, Send, StateChange
from agents.mission.start import StartGate
from agents.runtime import AgentRuntime
from agents.vision import croprow, follower
from fabric.client import CommandHandle
from fabric.messages import Ack, CropRowDetection, RowLine

log = logging.getLogger(__name__)
FRAME_TIMEOUT_S = 0.05
WAIT_VEHICLE_S = 30.0  # for the vehicle's first position before the mission starts


class CropRowLoop:
    def __init__(self, rt: AgentRuntime, source: Any, args: argparse.Namespace) -> None:
        self.rt = rt
        self.camera = CameraHealth(source, window_s=min(args.camera_timeout, 1.0))
        self.method: croprow.Method = args.method
        self.fov_deg, self.tilt_deg = args.fov, args.tilt
        self.alt_m = args.alt
        self.mission = CropRowMission(
            MissionConfig(
                takeoff_alt_m=args.alt,
                speed_m_s=args.speed,
                row_spacing_m=args.spacing,
                rows=args.rows,
                first_shift=args.first_shift,
                row_heading_deg=args.row_heading,
                camera_timeout_s=args.camera_timeout,
                hold_timeout_s=args.hold_timeout,
            )
        )
        self.acks: queue.SimpleQueue[tuple[str, Ack]] = queue.SimpleQueue()
        self.seq = 0
        self.aborted = ""  # why the mission flew RTL from a hold (a safe state, not the end)
        self.gate = StartGate(rt.name, rt.kind, lifecycle.start_now(args, rt.name),
                              needs_camera=True, camera_wait_s=args.camera_wait)  # fmt: skip
        self.handover: tuple[bool, str] | None = None  # how a stop in flight handed over
        self._last: tuple[str, str] = ("idle", "")
        self._rows: tuple[int, Any, Any, float] | None = None  # the detection to publish
        trace = getattr(args, "trace", None)
        self.trace = FrameTrace(trace) if trace else None  # for `uav bench loop`

    def clock(self) -> float:
        """The mission's clock: the wall clock. Its row logic is in metres, so only the
        camera and hold timeouts use it, and those must not trip on a CPU hiccup of a
        loaded machine, which the simulation's ``--speedup`` would magnify."""
        return time.monotonic()

    def run(self) -> None:
        self.rt.mission_started = False
        deadline = time.monotonic() + WAIT_VEHICLE_S
        while self.rt.snapshot()[0] is None and time.monotonic() < deadline:
            if self.rt.stop.wait(0.1):
                return
        if not lifecycle.wait_for_start(self.rt, self.gate, self._watch_camera):
            return
        self._perform(self.mission.start(self.clock()))
        while not self.rt.stop.is_set() and self.mission.state != "done":
            frame = self.camera.read(FRAME_TIMEOUT_S)
            now = self.clock()
            self._camera_report(now)
            self._inputs(now)
            if frame is not None and self.trace is None:
                self._perform(self.mission.on_frame(self._guidance(frame), now))
                self._publish_rows()
            elif frame is not None:
                self._traced(frame, now)
            self._perform(self.mission.tick(now))
        if self.rt.stop.is_set() and self.mission.state not in ("idle", "done"):
            effects = self.mission.stop(self.rt.stop_reason)
            self._perform([e for e in effects if isinstance(e, StateChange)])
            self.handover = lifecycle.hand_over(self.rt, send=bool(effects))

    def _camera_report(self, now: float) -> None:
        report = self.camera.poll(now)
        if report is not None:
            self.rt.publish_state(report.state, report.detail, report.counters, topic="camera")
            self.mission.on_camera(report.detail if report.state == "bad" else None)

    def _watch_camera(self, now: float) -> None:
        """While waiting for the start: frames are read (and dropped) to know whether the
        camera is live, and the gate is told why not."""
        self.camera.read(FRAME_TIMEOUT_S)
        self._camera_report(now)
        condition = self.camera.judge(now)
        if condition == "ok":
            self.gate.on_camera("")
        elif condition == "bad":
            self.gate.on_camera(f"bad frames: {self.camera.last_reason}")
        elif self.camera.frames:
            self.gate.on_camera("the camera went silent")
        else:
            self.gate.on_camera("no frame from the camera yet")

    def _inputs(self, now: float) -> None:
        while True:
            try:
                tag, ack = self.acks.get_nowait()
            except queue.Empty:
                break
            self._perform(self.mission.on_ack(tag, ack.status, ack.detail, now))
        for online in self.rt.vehicle_events():
            self._perform(self.mission.on_vehicle(online, now))
        position, status = self.rt.snapshot()
        if position is not None:
            self.mission.on_position(
                position.north_m, position.east_m, position.alt_rel_m, position.heading_deg
            )
            self.alt_m = max(position.alt_rel_m, 0.3)
        if status is not None:
            self._perform(self.mission.on_status(status.landed, status.armed))

    def _guidance(self, frame: Any) -> Guidance | None:
        alt = self.alt_m
        if getattr(frame, "time_boot_s", None) is not None:
            pos = self.rt.position_at(frame.time_boot_s)
            alt = max(pos.alt_rel_m, 0.3) if pos is not None else alt
        camera = (self.fov_deg, self.tilt_deg, alt)
        det, g, guidance = see(frame.image, camera, self.method)
        self.seq += 1
        if self.seq % 2 == 0:  # half the frames is plenty for viewers
            # built and published after the frame's commands: it must not delay the setpoint
            self._rows = (self.seq, det, g, getattr(frame, "time_boot_s", 0.0) or 0.0)
        return guidance

    def _publish_rows(self) -> None:
        """The detection of the last frame, for viewers (every other frame)."""
        if self._rows is not None:
            seq, det, g, time_boot_s = self._rows
            self._rows = None
            self.rt.publish("rows", detection_message(self.rt.vehicle, seq, det, g, time_boot_s))

    def _traced(self, frame: Any, now: float) -> None:
        """One frame as the loop takes it, its times and commands written to the trace."""
        guidance = self._guidance(frame)
        seen = time.time()
        handles = self._perform(self.mission.on_frame(guidance, now))
        if self.trace is not None:
            self.trace.frame(frame, seen, handles, self.camera.source.stats.dropped)
        self._publish_rows()

    def _perform(self, effects: list[Any]) -> list[CommandHandle]:
        """Perform the mission's effects; the handles of the commands sent."""
        sent = []
        for eff in effects:
            if isinstance(eff, Send):
                handle = self.rt.client.send(self.rt.vehicle, eff.name, eff.args, ttl_s=eff.ttl_s)
                handle.add_done_callback(functools.partial(self._acked, eff.tag))
                sent.append(handle)
            elif isinstance(eff, StateChange):
                if eff.state == "rtl" and self._last[0] == "hold" and not self.aborted:
                    self.aborted = f"{self._last[1]}; then {eff.detail}"
                self._last = (eff.state, eff.detail)
                if eff.state == "search":
                    self.rt.mission_started = True  # airborne: landing from now on ends it
                log.info("%s: %s (%s)", self.rt.name, eff.state, eff.detail)
                self.rt.publish_state(eff.state, eff.detail, vars(self.mission.counters))
        return sent

    def _acked(self, tag: str, ack: Ack) -> None:
        self.acks.put((tag, ack))  # on a zenoh thread: hand over

    def outcome(self) -> str:
        """One sentence: how the mission ended (or where it stopped)."""
        state, detail = self._last
        if self.handover is not None:
            return f"stopped in flight ({self.rt.stop_reason}): {self.handover[1]}"
        if self.aborted:
            return f"aborted to a safe landing ({self.aborted}), now {state}"
        return f"{state}: {detail}" if detail else state

    def close(self) -> None:
        c = self.camera
        detail = f"{c.frames} good and {c.bad} bad frames, {c.silences} silences"
        self.rt.publish_state("closed", detail, c.counters(), topic="camera")
        c.close()
        if self.trace is not None:
            self.trace.close()


def see(
    image: Any, camera: tuple[float, float, float], method: croprow.Method = "default"
) -> tuple[croprow.RowDetection, follower.Guidance | None, Guidance | None]:
    """One frame's vision, as the mission takes it (pure; the closed-loop tests use it too):
    the rows, the follower's guidance towards the centre row, and that guidance for the
    mission. ``camera``: (vertical field of view, tilt from nadir in degrees, height in m)."""
    fov_deg, tilt_deg, alt_m = camera
    det = croprow.detect_rows(image, method, min_confidence=follower.DETECT_MIN_CONFIDENCE)
    cam = follower.Camera(image.shape[1], image.shape[0], fov_deg, tilt_deg, alt_m)
    g = follower.follow(det, cam) if det.found else None
    if g is None:
        return det, None, None
    if det.confidence < follower.STEER_MIN_CONFIDENCE:
        # A guess (bare soil, a wall, a blurred frame): the mission gets no row and holds its
        # line, as it does over a gap, instead of steering on it.
        return det, g, None
    return det, g, Guidance(g.lateral_offset_m, g.heading_error_deg, det.confidence, g.support)


def detection_message(
    vehicle: str, seq: int, det: Any, guidance: Any, time_boot_s: float
) -> CropRowDetection:
    rows = [
        RowLine(
            points=[(float(x), float(y)) for x, y in r.points[::4]], confidence=float(r.confidence)
        )
        for r in det.rows
    ]
    return CropRowDetection(
        vehicle=vehicle,
        seq=seq,
        capture_s=time_boot_s,
        width=det.width,
        height=det.height,
        rows=rows,
        selected=det.centre,
        lateral_offset_m=guidance.lateral_offset_m if guidance else None,
        heading_error_deg=guidance.heading_error_deg if guidance else None,
    )
