"""`uav bench gcs`: the fabric's command latency with and without a ground station
streaming the fleet's MAVLink through `uav gcs`.

The rig of `uav bench latency` (router, `uav sim`, vehicle agents with
``--mavlink-fabric control``, one probe agent sending ``set_servo`` at ``--rate-hz``),
and in ``--rounds`` rounds, in turn:

- *without*: no `uav gcs` running;
- *with*: `uav gcs` and a ground station on its port doing what QGroundControl does at
  its most demanding: a heartbeat a second, every stream of every vehicle asked for at
  50 Hz (the autopilot link the agent shares then carries all of it), and the whole
  parameter list loaded again every ``PARAMS_EVERY_S``.

Per phase, pooled over the rounds: executed and acked (as in `uav bench latency`), and
while streaming the MAVLink messages per second the ground station received and the
puts and kilobytes per second on ``uav/*/mavlink/from``.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from fabric import keys
from fabric.errors import ConfigError
from fabric.session import free_port
from vehicles import mavlink as mav
from vehicles.bench import host
from vehicles.bench.child import UAV, Child
from vehicles.bench.latency import Experiment
from vehicles.bench.rig import Rig, RigSpec
from vehicles.bench.stats import Summary, as_dict, summarize
from vehicles.bench.table import render

PARAMS_EVERY_S = 3.0
STREAM_HZ = 50


def add_parser(sub: Any) -> None:
    p = sub.add_parser("gcs", help="command latency with and without a ground station "
                       "streaming through uav gcs")  # fmt: skip
    p.add_argument("--messages", type=int, default=99, help="commands per phase (99)")
    p.add_argument("--vehicles", type=int, default=1, help="vehicles streaming (1)")
    p.add_argument("--rate-hz", type=float, default=30.0, help="commands/s (30)")
    p.add_argument("--rounds", type=int, default=3, help="rounds of without/with (3)")
    p.add_argument("--stream-hz", type=float, default=10.0,
                   help="the vehicle agents' mavlink_fabric.stream_hz (10)")  # fmt: skip
    p.add_argument("--batch-bytes", type=int, default=8192,
                   help="the vehicle agents' mavlink_fabric.batch_bytes (8192; 0: a put per "
                   "frame)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run, signed=False, baseline=None)  # for latency's Experiment


class StreamingGcs:
    """A demanding ground station on a UDP port (its own thread until ``close``)."""

    def __init__(self, port: int, systems: list[int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.systems = systems
        self.codec = mav.Codec(255, 190)
        self.reader = mav.Codec(0, 0)
        self.received = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _send(self, name: str, **fields: Any) -> None:
        self.sock.send(self.codec.pack(name, **fields))

    def _ask(self, now: float, last: dict[str, float]) -> None:
        if now - last.get("beat", 0.0) >= 1.0:
            last["beat"] = now
            self._send("HEARTBEAT", type=6, autopilot=mav.MAV_AUTOPILOT_INVALID)
            for system in self.systems:
                for stream in mav.DataStream:
                    self._send("REQUEST_DATA_STREAM", target_system=system, target_component=1,
                               req_stream_id=int(stream), req_message_rate=STREAM_HZ,
                               start_stop=1)  # fmt: skip
        if now - last.get("params", 0.0) >= PARAMS_EVERY_S:
            last["params"] = now
            for system in self.systems:
                self._send("PARAM_REQUEST_LIST", target_system=system, target_component=1)

    def _run(self) -> None:
        last: dict[str, float] = {}
        while not self._stop.is_set():
            self._ask(time.monotonic(), last)
            readable, _, _ = select.select([self.sock], [], [], 0.05)
            if readable:
                try:
                    self.received += len(self.reader.parse(self.sock.recv(65536)))
                except OSError:
                    continue  # uav gcs not there yet (ICMP refused)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sock.close()


class FromCounter:
    """Puts and bytes on uav/*/mavlink/from."""

    def __init__(self, session: zenoh.Session) -> None:
        self.puts = 0
        self.bytes = 0
        self.sub = session.declare_subscriber(keys.mavlink_from(keys.ALL), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.puts += 1
        self.bytes += len(sample.payload)


def _phase(experiment: Experiment, tag: str, count: int) -> tuple[dict[str, float], list[float]]:
    results = experiment.phase("command", 1, tag, count)
    executed = experiment._traced("executed", results, 1)
    acked = [(r["acked"][k] - r["sent"][k]) * 1000.0 for r in results
             for k in r["acked"] if r["status"].get(k) == "done"]  # fmt: skip
    return executed, acked


def measure(rig: Rig, args: argparse.Namespace) -> dict[str, Any]:
    assert rig.session is not None
    experiment = Experiment(rig, rig.probes(1), args)
    experiment.warm_up()
    pooled: dict[str, dict[str, Any]] = {
        p: {"executed": {}, "acked": []} for p in ("without", "with")
    }
    stream = {"gcs_msgs": 0, "puts": 0, "bytes": 0, "seconds": 0.0}
    per_round = max(1, args.messages // args.rounds)
    for r in range(args.rounds):
        executed, acked = _phase(experiment, f"n{r}", per_round)
        pooled["without"]["executed"] |= executed
        pooled["without"]["acked"] += acked
        port = free_port()
        bridge = Child([*UAV, "gcs", "--listen", f"udp:127.0.0.1:{port}", "--no-multicast",
                        "--connect", rig.endpoints[0]], name="uav gcs")  # fmt: skip
        bridge.wait_for("gcs ready", 30)
        gcs = StreamingGcs(port, [i + 1 for i in range(len(rig.vehicle_ids))])
        counter = FromCounter(rig.session)
        try:
            time.sleep(2.0)  # the streams asked for and flowing
            before = (gcs.received, counter.puts, counter.bytes, time.monotonic())
            executed, acked = _phase(experiment, f"g{r}", per_round)
            now = (gcs.received, counter.puts, counter.bytes, time.monotonic())
        finally:
            counter.sub.undeclare()
            gcs.close()
            bridge.stop()
        pooled["with"]["executed"] |= executed
        pooled["with"]["acked"] += acked
        for name, i in (("gcs_msgs", 0), ("puts", 1), ("bytes", 2)):
            stream[name] += now[i] - before[i]
        stream["seconds"] += now[3] - before[3]
    return {"phases": {name: {"executed": summarize(p["executed"].values()),
                              "acked": summarize(p["acked"]),
                              "commands": per_round * args.rounds,
                              "lost": per_round * args.rounds - len(p["acked"])}
                       for name, p in pooled.items()},
            "stream": stream}  # fmt: skip


def _triple(s: Summary) -> list[object]:
    return [s.p50, s.mean, s.p99]


def table(result: dict[str, Any], args: argparse.Namespace) -> str:
    stream = result["stream"]
    seconds = max(stream["seconds"], 1e-9)
    rates = [round(stream["gcs_msgs"] / seconds), round(stream["puts"] / seconds),
             round(stream["bytes"] / seconds / 1000, 1)]  # fmt: skip
    headers = ["ground station", "commands", "executed p50", "mean", "p99", "acked p50",
               "mean", "p99", "lost", "GCS msg/s", "/from puts/s", "/from kB/s"]  # fmt: skip
    body = []
    for name, phase in result["phases"].items():
        extra = rates if name == "with" else ["-", "-", "-"]
        body.append([name, phase["commands"], *_triple(phase["executed"]),
                     *_triple(phase["acked"]), phase["lost"], *extra])  # fmt: skip
    return (f"fabric command latency (set_servo, {args.rate_hz:g}/s, router mode, "
            f"{args.vehicles} vehicle(s)) with and without a ground station streaming "
            f"every stream at {STREAM_HZ} Hz through uav gcs (stream_hz "
            f"{args.stream_hz:g}, batch_bytes {args.batch_bytes}), ms\n"
            + render(headers, body))  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if args.messages < 1 or args.vehicles < 1 or args.rate_hz <= 0 or args.rounds < 1:
        raise ConfigError("--messages, --vehicles, --rate-hz and --rounds must be positive")
    with tempfile.TemporaryDirectory(prefix="uav-bench-gcs-") as folder:
        config = Path(folder) / "vehicle.toml"
        config.write_text(f'[mavlink_fabric]\nmode = "control"\nstream_hz = {args.stream_hz}\n'
                          f"batch_bytes = {args.batch_bytes}\n")  # fmt: skip
        result = _measured(RigSpec(vehicles=args.vehicles, vehicle_args=("--config", str(config))),
                           args)  # fmt: skip
    _report(result, args)
    return 0


def _measured(spec: RigSpec, args: argparse.Namespace) -> dict[str, Any]:
    with Rig(spec) as rig:
        print(f"starting the rig: {args.vehicles} vehicle(s)", file=sys.stderr)
        rig.start()
        return measure(rig, args)


def _report(result: dict[str, Any], args: argparse.Namespace) -> None:
    if args.json:
        phases = {name: {"commands": p["commands"], "lost": p["lost"],
                         "executed_ms": as_dict(p["executed"]), "acked_ms": as_dict(p["acked"])}
                  for name, p in result["phases"].items()}  # fmt: skip
        print(json.dumps({"machine": host.describe(), "rate_hz": args.rate_hz,
                          "vehicles": args.vehicles, "stream_hz": args.stream_hz,
                          "batch_bytes": args.batch_bytes, "phases": phases,
                          "stream": result["stream"]}))  # fmt: skip
    else:
        print(f"machine: {host.summary_line()}")
        print(table(result, args))
