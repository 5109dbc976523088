"""`uav agent croprow`: follow crop rows with the camera, flying the thesis mission.

Each frame: ``agents.vision.croprow.detect_rows`` → ``agents.vision.follower.follow``
(pinhole ground projection at the vehicle's altitude) →
:class:`agents.mission.croprow.CropRowMission`, whose commands go to the vehicle as this
agent's source. Detections go out on
``uav/<id>/data/croprow/rows``, the mission state on ``uav/<id>/data/croprow/state``.

A mission agent (``agents.lifecycle``): it takes off only after an explicit start
(``--start now``, or ``start_mission``) and once its camera is live, hands the vehicle
over with RTL when stopped in flight, and exits 0 after the mission, 3 after ending early
but safely (aborted to a landing, or stopped in flight), 1 on a failure.
"""

from __future__ import annotations

import argparse
import logging
import time
from typing import Any

from agents import lifecycle
from fabric import session

log = logging.getLogger(__name__)


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "croprow", help="follow crop rows with the camera (thesis mission)"
    )
    parser.add_argument("--vehicle", required=True)
    parser.add_argument(
        "--source",
        help="camera: zenoh:uav/<id>/camera/rgb (default), file:, folder:, v4l2:N, picamera2:N",
    )
    parser.add_argument("--name", help="agent name (default croprow-<vehicle>)")
    parser.add_argument("--speed", type=float, default=2.0, help="along-row speed, m/s")
    parser.add_argument("--alt", type=float, default=2.0, help="flight altitude, m")
    parser.add_argument("--spacing", type=float, default=0.75, help="row spacing, m")
    parser.add_argument("--rows", type=int, help="rows in the field (default: until none)")
    parser.add_argument(
        "--row-heading",
        type=float,
        help="the rows' heading, deg from north: turn to it after take-off (default: the "
        "vehicle faces along the rows already, as the thesis placed it)",
    )
    parser.add_argument("--first-shift", choices=("right", "left"), default="right")
    parser.add_argument("--fov", type=float, default=64.0, help="vertical field of view, deg")
    parser.add_argument("--tilt", type=float, default=15.0, help="camera tilt from nadir, deg")
    parser.add_argument("--method", default="default", help="crop-row method: default|thesis")
    parser.add_argument("--priority", type=int, default=10)
    parser.add_argument(
        "--camera-timeout", type=float, default=1.0, help="no frame this long: hold, s"
    )
    parser.add_argument(
        "--hold-timeout", type=float, default=8.0, help="held this long unrecovered: RTL, s"
    )
    parser.add_argument(
        "--camera-wait",
        type=float,
        default=5.0,
        help="after a start, wait this long for a good camera frame, else refuse it, s",
    )
    parser.add_argument(
        "--trace",
        metavar="FILE",
        help="write one JSON line per frame (its times, the commands it sent) to FILE, for "
        "`uav bench loop`",
    )
    lifecycle.add_arguments(parser)
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.camera.devices import open_source  # noqa: PLC0415
    from agents.croprow.loop import CropRowLoop  # noqa: PLC0415
    from agents.runtime import AgentRuntime  # noqa: PLC0415

    spec = args.source or f"zenoh:uav/{args.vehicle}/camera/rgb"
    with session.open_session(session.profile_from_args(args)) as zs:
        source = open_source(spec, session=zs)  # a broken camera: one clear error here
        # the mission itself ends (done) once the vehicle has landed after it
        rt = AgentRuntime(
            zs,
            "croprow",
            args.vehicle,
            name=args.name,
            priority=args.priority,
            stop_when_landed=False,
            args=args,
        )
        lifecycle.stop_on_signals(rt)
        loop = CropRowLoop(rt, source, args)
        print(f"{rt.name} ready: vehicle {args.vehicle}, camera {spec}", flush=True)
        try:
            loop.run()
        finally:
            loop.close()
            rt.close()
        started = loop.mission.state != "idle"
        why = loop.outcome() if started else f"before a start ({rt.stop_reason or 'no start'})"
        print(f"{rt.name} stopped: {why}", flush=True)
        log.info("counters %s", loop.mission.counters)
    return exit_code(loop)


def exit_code(loop: Any) -> int:
    """0 the mission was flown (or never started), 3 it ended early but safely (a safe-state
    RTL after a hold, or a stop in flight handed over), 1 otherwise."""
    if loop.handover is not None:
        return lifecycle.EXIT_ENDED if loop.handover[0] else lifecycle.EXIT_FAILED
    if loop.mission.state == "done":
        return lifecycle.EXIT_ENDED if loop.aborted else lifecycle.EXIT_DONE
    return lifecycle.EXIT_DONE if loop.mission.state == "idle" else lifecycle.EXIT_FAILED


def now() -> float:
    return time.monotonic()
