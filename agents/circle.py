"""The circle agent (the thesis' test client): take off, fly a circle, come back, land.

``circle_points`` is the pure part: the waypoints of a circle of ``radius_m`` whose
centre lies ``radius_m`` ahead (north) of the start, so the circle starts and ends where
the vehicle took off. The shell sends them as ``set_position`` commands, one after the
other, each ``done`` when the autopilot has reached it, then ``land``.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from fabric import session


def circle_points(
    north_m: float, east_m: float, radius_m: float, count: int
) -> list[tuple[float, float]]:
    """``count`` points (north, east) on the circle, counter-clockwise from the start."""
    if radius_m <= 0 or count < 3:
        raise ValueError("a circle needs radius_m > 0 and at least 3 points")
    centre_n = north_m + radius_m
    return [
        (
            centre_n - radius_m * math.cos(2 * math.pi * k / count),
            east_m + radius_m * math.sin(2 * math.pi * k / count),
        )
        for k in range(1, count + 1)
    ]


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("circle", help="fly a circle and return")
    parser.add_argument("--vehicle", required=True)
    parser.add_argument("--radius", type=float, default=5.0, help="m")
    parser.add_argument("--alt", type=float, default=5.0, help="m above home")
    parser.add_argument("--points", type=int, default=12)
    parser.add_argument("--speed", type=float, default=3.0, help="m/s")
    parser.add_argument("--name", help="agent name (default circle-<vehicle>)")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.runtime import AgentRuntime  # noqa: PLC0415

    points = circle_points(0.0, 0.0, args.radius, args.points)
    with session.open_session(session.profile_from_args(args)) as zs:
        rt = AgentRuntime(
            zs, "circle", args.vehicle, name=args.name, stop_when_landed=False, args=args
        )
        try:
            return _fly(rt, args, points)
        finally:
            rt.close()


def _step(rt: Any, name: str, cmd_args: dict[str, Any], timeout_s: float = 120.0) -> bool:
    ack = rt.client.send(rt.vehicle, name, cmd_args).wait(timeout_s)
    print(f"{name} {ack.status} {ack.detail}", flush=True)
    rt.publish_state(name, f"{ack.status}: {ack.detail}")
    return bool(ack.status == "done")


def _fly(rt: Any, args: argparse.Namespace, points: list[tuple[float, float]]) -> int:
    if not (
        _step(rt, "takeoff", {"alt_m": args.alt})
        and _step(rt, "set_speed", {"ground_m_s": args.speed})
    ):
        _step(rt, "land", {})
        return 1
    position, _ = rt.snapshot()
    n0, e0 = (position.north_m, position.east_m) if position else (0.0, 0.0)
    for n, e in points:
        target = {"north_m": n0 + n, "east_m": e0 + e, "down_m": -args.alt}
        if rt.stop.is_set() or not _step(rt, "set_position", target):
            print(f"circle interrupted: {rt.stop_reason or 'a waypoint failed'}", file=sys.stderr)
            _step(rt, "rtl", {}, 600.0)
            return 1
    return 0 if _step(rt, "land", {}) else 1
