"""`uav camera`: the simulator's cameras for any autopilot, rendered from its telemetry.

It follows one vehicle's ``position``, ``attitude``, ``home`` and ``status`` telemetry
(``vehicles.sim.telemetry_camera`` decides which samples become frames), renders the
field the simulator would show from each (``vehicles.sim.render``) and publishes the frames
on ``uav/<id>/camera/{rgb,red,nir}`` exactly as ``uav sim --camera-hz`` does. Rendering
runs on its own thread and always takes the newest capture (an older one still waiting
is dropped and counted), so a slow frame never delays the next. It reports the latency
it adds: from the moment the vehicle agent published the sample (its zenoh timestamp,
the same clock on one host) to the moment the frame is published.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from fabric import keys, session, signals

log = logging.getLogger(__name__)
REPORT_EVERY_S = 10.0
CAMERAS = ("rgb", "red", "nir")


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "camera",
        help="the simulated cameras for any autopilot, from its telemetry",
        description=__doc__,
    )
    p.add_argument("--vehicle", required=True, help="fabric id of the vehicle")
    p.add_argument("--field", help="field JSON (default: the built-in field)")
    p.add_argument(
        "--hz",
        type=float,
        default=10.0,
        help="frames per second of autopilot time (at most one per telemetry sample)",
    )
    p.add_argument(
        "--cameras",
        type=_cameras,
        default=CAMERAS,
        metavar="NAME,...",
        help="which of uav/<id>/camera/{rgb,red,nir} to publish (default all)",
    )
    p.add_argument(
        "--report-every",
        type=float,
        default=REPORT_EVERY_S,
        metavar="S",
        help="print frames and latency every S seconds (0: only at the end)",
    )
    session.add_arguments(p)
    p.set_defaults(func=run)


def _cameras(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names or any(n not in CAMERAS for n in names):
        raise argparse.ArgumentTypeError(f"cameras are among {','.join(CAMERAS)}, not {text!r}")
    return names


@dataclass
class Latency:
    """Milliseconds per published capture, over the last ``KEEP``: sample published -> frame
    published (``added``), and capture received -> frame published (``render``: render,
    encode, put)."""

    KEEP = 5000
    added_ms: deque[float] = field(default_factory=lambda: deque(maxlen=Latency.KEEP))
    render_ms: deque[float] = field(default_factory=lambda: deque(maxlen=Latency.KEEP))
    dropped: int = 0  # captures replaced by a newer one before they were rendered

    def line(self, vehicle: str, frames: int) -> str:
        def q(xs: deque[float], p: float) -> str:
            return f"{sorted(xs)[min(int(p * len(xs)), len(xs) - 1)]:.1f}" if xs else "-"

        a, r = self.added_ms, self.render_ms
        return (
            f"camera {vehicle}: {frames} frames; latency from the telemetry sample "
            f"p50 {q(a, 0.5)} ms p95 {q(a, 0.95)} ms max {q(a, 1.0)} ms (render and "
            f"publish p50 {q(r, 0.5)} ms); {self.dropped} captures dropped"
        )


class CameraShell:
    """Zenoh in (telemetry), frames out; the decisions are the core's."""

    def __init__(self, zs: Any, args: argparse.Namespace) -> None:
        from fabric.client import Client  # noqa: PLC0415
        from vehicles.sim.fieldmodel import default_field, load_field_spec  # noqa: PLC0415
        from vehicles.sim.render import Renderer  # noqa: PLC0415
        from vehicles.sim.telemetry_camera import TelemetryCamera  # noqa: PLC0415

        spec = load_field_spec(args.field) if args.field else default_field()
        self.renderer = Renderer(spec)  # the texture: made once, before the first frame
        self.vehicle = keys.validate_id(args.vehicle)
        self.names = tuple(n for n in CAMERAS if n in args.cameras)
        self.core = TelemetryCamera(spec.camera, args.hz)
        self.lock = threading.Lock()
        self.wake = threading.Condition(self.lock)
        self.pending: tuple[Any, float] | None = None  # (capture, unix time received)
        self.latency = Latency()
        self.frames = 0
        self.stop = threading.Event()
        self.publishers = {
            n: zs.declare_publisher(keys.camera(self.vehicle, n)) for n in self.names
        }
        self.client = Client(zs, source="camera")
        for topic in ("home", "status", "position", "attitude"):
            self.client.subscribe_telemetry(self.vehicle, topic, self._on_sample)
        self.worker = threading.Thread(target=self._render_loop, name="camera", daemon=True)

    def _on_sample(self, _vehicle: str, topic: str, sample: Any) -> None:
        """On a zenoh thread: feed the core, hand a capture to the renderer, return."""
        received = time.time()
        with self.lock:
            capture = None
            if topic == "position":
                capture = self.core.handle_position(sample)
            elif topic == "attitude":
                capture = self.core.handle_attitude(sample)
            elif topic == "home":
                self.core.handle_home(sample)
            else:
                self.core.handle_status(sample)
            if capture is None:
                return
            if self.pending is not None:
                self.latency.dropped += 1
            self.pending = (capture, received)
            self.wake.notify()

    def _render_loop(self) -> None:
        from fabric import messages  # noqa: PLC0415
        from vehicles.sim.camera import frame_messages  # noqa: PLC0415
        from vehicles.sim.render import View  # noqa: PLC0415

        seq = 0
        while not self.stop.is_set():
            with self.lock:
                while self.pending is None and not self.stop.is_set():
                    self.wake.wait(0.5)
                if self.pending is None:
                    return
                (capture, received), self.pending = self.pending, None
            seq += 1
            frames = self.renderer.render(View.of(capture.pose), capture.time_boot_s, seq)
            stamp = capture.stamp_s or received
            msgs = frame_messages(
                self.vehicle, seq, capture.pose, frames, capture.time_boot_s, stamp, self.names
            )
            for name, msg in msgs:
                self.publishers[name].put(messages.encode(msg))
            done = time.time()
            with self.lock:
                self.frames += 1
                if capture.stamp_s:
                    self.latency.added_ms.append((done - capture.stamp_s) * 1000.0)
                self.latency.render_ms.append((done - received) * 1000.0)

    def report(self) -> str:
        with self.lock:
            return self.latency.line(self.vehicle, self.frames)

    def close(self) -> None:
        self.stop.set()
        with self.lock:
            self.wake.notify_all()
        if self.worker.is_alive():
            self.worker.join(5.0)
        self.client.close()
        for pub in self.publishers.values():
            pub.undeclare()


def run(args: argparse.Namespace) -> int:
    from vehicles.sim.errors import SimError  # noqa: PLC0415

    if not args.hz > 0 or args.report_every < 0:
        raise SimError("--hz must be > 0 and --report-every >= 0")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with session.open_session(session.profile_from_args(args)) as zs:
        shell = CameraShell(zs, args)
        shell.worker.start()
        keys_out = " ".join(keys.camera(shell.vehicle, n) for n in shell.names)
        print(
            f"camera {shell.vehicle} ready: {keys_out} at up to {args.hz:g} Hz of autopilot "
            f"time, rendered from uav/{shell.vehicle}/telemetry",
            flush=True,
        )
        try:
            while not signals.wait(stop, args.report_every or None):
                print(shell.report(), flush=True)
        finally:
            shell.close()
        c = shell.core.counters
        print(shell.report(), flush=True)
        print(
            f"camera {shell.vehicle} stopped: {c.captures} captures, {c.skipped} samples "
            f"beyond {args.hz:g} Hz, {c.no_home} before a home, {c.invalid} not numbers",
            flush=True,
        )
    return 0
