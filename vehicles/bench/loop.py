"""`uav bench loop`: the guidance loop end to end, camera frame -> setpoint on the autopilot link.

Real processes on loopback: ``uav router``, ``uav sim`` (its camera off), ``uav vehicle
--trace-executed`` and ``uav agent croprow --start now --trace FILE``. The bench is the
camera (:mod:`vehicles.bench.camera`): it renders the simulator's field from the vehicle's
telemetry pose and publishes ``--size`` raw frames on ``uav/1/camera/rgb`` at ``--hz``.
The agent takes off and flies the crop-row mission on those frames, one ``set_velocity``
per frame while it searches or follows a row. Once the mission streams setpoints and
``--warmup`` frames have gone by, ``--frames`` frames are measured; each is followed
through the agent's frame trace (received, vision done, the command issued) to the
vehicle agent's executed trace (the command received, its MAVLink written), and
:mod:`vehicles.bench.stages` reports p50 / mean / p99 per stage and in total. Every time
is ``time.time()`` on one host.

Frames the agent never took are *dropped*: it was busy and its camera kept only the
newest frame. The figures are for reading; nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec

from fabric import keys, messages
from fabric.errors import ConfigError, DecodeError
from fabric.messages import AgentStatus
from vehicles.bench import host
from vehicles.bench.camera import BenchCamera, field_of_size
from vehicles.bench.child import UAV, Child, ChildError
from vehicles.bench.rig import Rig, RigSpec
from vehicles.bench.stages import LoopResult, join
from vehicles.bench.table import render
from vehicles.bench.usage import CpuMeter

VEHICLE = "1"
AGENT = f"croprow-{VEHICLE}"
STREAMING = ("search", "follow")  # the mission's states that send a setpoint per frame
TARGET_P50_MS, TARGET_P99_MS = 5.0, 15.0
MISSION_WAIT_S = 120.0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 320x240, not {text!r}"
        ) from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError("width and height must be within 16..4096")
    return w, h


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "loop", help="camera frame -> crop-row agent -> setpoint written: latency per stage",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--hz", type=float, default=30.0, help="camera frames per second (30)")
    p.add_argument("--size", type=_size, default=(320, 240), help="frame size (320x240)")
    p.add_argument("--frames", type=int, default=1000, help="frames measured (1000)")
    p.add_argument(
        "--warmup",
        type=int,
        default=60,
        help="frames once the mission streams setpoints, before measuring (60)",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="the simulator's --speedup (1)")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)


class MissionWatch:
    """The crop-row agent's mission state, from ``uav/1/data/croprow/state``."""

    def __init__(self, rig: Rig) -> None:
        assert rig.session is not None
        self.state = ""
        self._changed = threading.Condition()
        self._sub = rig.session.declare_subscriber(keys.data(VEHICLE, "croprow", "state"), self._on)

    def _on(self, sample: Any) -> None:
        try:
            status = messages.decode(sample.payload.to_bytes(), AgentStatus)
        except DecodeError:
            return
        with self._changed:
            self.state = status.state
            self._changed.notify_all()

    def wait_streaming(self, agent: Child, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.state not in STREAMING:
                left = deadline - time.monotonic()
                if left <= 0 or agent.popen.poll() is not None:
                    tail = "\n  ".join(agent.lines[-15:])
                    state = self.state or "unknown"
                    raise ChildError(f"the crop-row mission never streamed setpoints (state "
                                     f"{state}); agent output:\n  {tail}")  # fmt: skip
                self._changed.wait(min(left, 0.5))

    def close(self) -> None:
        self._sub.undeclare()


def read_trace(path: Path) -> list[dict[str, Any]]:
    """The agent's frame trace (a torn last line, from a write in progress, is skipped)."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(msgspec.json.decode(line))
        except msgspec.DecodeError:
            continue
    return out


def wait_trace(path: Path, last_seq: int, agent: Child, timeout_s: float) -> None:
    """Until the agent has traced a frame at or past ``last_seq`` (or it stopped)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and agent.popen.poll() is None:
        records = read_trace(path)
        if records and int(records[-1]["seq"]) >= last_seq:
            return
        time.sleep(0.1)


def measure(rig: Rig, args: argparse.Namespace, trace: Path) -> tuple[LoopResult, dict[str, Any]]:
    assert rig.session is not None
    assert rig.traces is not None
    camera = BenchCamera(rig.session, VEHICLE, field_of_size(*args.size), args.hz)
    watch = MissionWatch(rig)
    agent = Child([*UAV, "agent", "croprow", "--vehicle", VEHICLE, "--start", "now",
                   "--trace", str(trace), "--no-multicast", "--connect", rig.endpoints[0]],
                  name="croprow agent")  # fmt: skip
    try:
        camera.start()
        print("waiting for the crop-row mission to stream setpoints", file=sys.stderr)
        watch.wait_streaming(agent, MISSION_WAIT_S)
        period = 1.0 / args.hz
        first = camera.published.seq + args.warmup + 1
        last = first + args.frames - 1
        camera.wait_seq(first - 1, args.warmup * period + 30)
        meter = CpuMeter([agent.pid, rig.vehicles[0].pid])
        print(f"measuring frames {first}..{last}", file=sys.stderr, flush=True)
        if not camera.wait_seq(last, args.frames * period + 30):
            raise ChildError("the bench camera fell silent")
        cpu = dict(zip(("agent", "vehicle"), meter.percent(), strict=True))
        wait_trace(trace, last, agent, 5.0)
        window = range(first, last + 1)
        records = [r for r in read_trace(trace) if int(r["seq"]) in window]
        wanted = [("executed", AGENT, str(c[0])) for r in records for c in r["commands"]]
        rig.traces.wait(wanted, 5.0)
        executed = {ident: (at, rig.traces.received.get(("executed", AGENT, ident)))
                    for (topic, source, ident), at in list(rig.traces.at.items())
                    if topic == "executed" and source == AGENT}  # fmt: skip
        result = join(window, dict(camera.published.stamps), records, executed)
        return result, {"cpu_percent": {k: round(v, 1) for k, v in cpu.items()}}
    finally:
        agent.stop()
        camera.close()
        watch.close()


def tables(result: LoopResult, args: argparse.Namespace, extra: dict[str, Any]) -> str:
    w, h = args.size
    summaries = result.summaries()
    body = [[name, s.p50, s.mean, s.p99, s.n] for name, s in summaries.items()]
    c = result.counts
    total = summaries["total"]
    met = {True: "met", False: "not met"}
    cpu = extra["cpu_percent"]
    return "\n".join([
        f"guidance loop: {c.published} frames of {w}x{h} bgr8 at {args.hz:g} Hz on "
        f"uav/{VEHICLE}/camera/rgb -> crop-row agent -> set_velocity -> MAVLink written, ms",
        render(["stage", "p50", "mean", "p99", "n"], body),
        "",
        f"frames: {c.published} published, {c.taken} taken by the agent, {c.dropped} dropped "
        f"(the agent behind: it takes the newest), {c.without_command} without a command",
        f"commands: {c.commands} sent, {c.executed} written to the autopilot link ({c.queued} "
        f"after waiting in the queue), {c.not_executed} not executed",
        f"target total p50 <= {TARGET_P50_MS:g} ms: {met[total.p50 <= TARGET_P50_MS]}; "
        f"p99 <= {TARGET_P99_MS:g} ms: {met[total.p99 <= TARGET_P99_MS]}",
        f"CPU over the window: crop-row agent {cpu['agent']:.0f}% of a core, vehicle agent "
        f"{cpu['vehicle']:.0f}%",
    ])  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if args.frames < 1 or args.warmup < 0 or args.hz <= 0 or args.speedup <= 0:
        raise ConfigError("--frames and --hz must be positive, --warmup at least 0")
    with Rig(RigSpec(mode="router", vehicles=1, speedup=args.speedup)) as rig:
        print("starting the rig: router, simulator, vehicle agent", file=sys.stderr)
        rig.start()
        with tempfile.TemporaryDirectory(prefix="uav-bench-loop-") as tmp:
            result, extra = measure(rig, args, Path(tmp, "frames.jsonl"))
    if args.json:
        print(json.dumps({"hz": args.hz, "size": list(args.size),
                          "machine": host.describe(), **result.as_json(), **extra}))  # fmt: skip
    else:
        print(f"machine: {host.summary_line()}")
        print(tables(result, args, extra))
    return 0
