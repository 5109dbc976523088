"""`uav demo`: the thesis case study end to end on one machine.

An embedded router; one ``uav sim`` serving N copters, each over its own field with its
cameras on the fabric, and N vehicle agents (or, with ``--autopilot sitl``, ``uav sitl``'s
real ArduPilot SITL copters and their agents, and a ``uav camera`` per vehicle); a crop-row
agent and an NDVI agent per vehicle — all real processes on loopback. It shows progress
while they fly, then writes
``DIR/summary.json``, ``DIR/flight.png`` and ``DIR/ndvi.png`` and exits 0 only when every
vehicle completed its field and landed at home. ``uav record`` writes the fabric's traffic
to ``DIR/flight.mcap`` all along (for Foxglove, and ``uav replay``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from fabric.cli_record import camera_list
from fabric.errors import FabricError

DEFAULT_TIMEOUT_S = 900.0


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "demo", help="the thesis case study, end to end"
    )
    parser.add_argument("--vehicles", type=int, default=2)
    parser.add_argument("--speedup", type=float, default=4.0)
    parser.add_argument("--speed", type=float, default=2.0, help="along-row speed, m/s")
    parser.add_argument("--out", default="demo-out")
    parser.add_argument(
        "--field", help="field JSON (default: the built-in field, a seed per vehicle)"
    )
    parser.add_argument("--camera-hz", type=float, default=10.0, help="simulated camera rate")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="wall seconds")
    parser.add_argument(
        "--autopilot",
        choices=("sim", "sitl"),
        default="sim",
        help="sim: uav sim with its cameras; sitl: real ArduPilot SITL (uav sitl) with "
        "uav camera rendering each field from the vehicle's telemetry",
    )
    parser.add_argument(
        "--router",
        metavar="ENDPOINT",
        help="fly on this router's fabric (e.g. tcp/127.0.0.1:7447, to watch the flight live "
        "with uav foxglove) instead of a router of the demo's own on a free port",
    )
    parser.add_argument(
        "--record-cameras",
        type=camera_list,
        nargs="?",
        const=("nir",),
        default=None,
        metavar="NAME,...",
        help="record these cameras' frames in flight.mcap too (default without a list: nir, "
        "what the NDVI agents read; frames make the file about 100 times larger)",
    )
    parser.add_argument(
        "--sitl-binary",
        default=os.environ.get("UAV_SITL_BINARY"),
        help="the SITL arducopter of --autopilot sitl (env UAV_SITL_BINARY)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.demo.run import DemoRun  # noqa: PLC0415
    from fabric.session import free_port  # noqa: PLC0415

    if args.autopilot == "sitl" and not args.sitl_binary:
        raise FabricError("--autopilot sitl needs --sitl-binary PATH (or UAV_SITL_BINARY)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demo = DemoRun(args, out, args.router or f"tcp/127.0.0.1:{free_port()}")
    try:
        ok = demo.run()
    finally:
        demo.stop()
    summary = demo.write_outputs()
    ok = ok and all(
        v["completed"] and (v["home_error_m"] if v["home_error_m"] is not None else 99.0) <= 1.0
        for v in summary["vehicles"]
    )
    print(json.dumps(summary, indent=2))
    print(f"demo {'passed' if ok else 'FAILED'}: outputs in {out}/", file=sys.stderr)
    return 0 if ok else 1


def elapsed(start: float) -> str:
    return f"{time.monotonic() - start:6.1f} s"
