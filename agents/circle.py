"""The circle agent (the thesis' test client): take off, fly a circle, come back, land.

``circle_points`` is the pure part: the waypoints of a circle of ``radius_m`` whose
centre lies ``radius_m`` ahead (north) of the start, so the circle starts and ends where
the vehicle took off. The shell sends them as ``set_position`` commands, one after the
other, each ``done`` when the autopilot has reached it, then ``land``.

A mission agent (``agents.lifecycle``): it takes off only after an explicit start
(``--start now``, or ``start_mission``), hands the vehicle over with RTL when stopped in
flight, and exits 0 after landing, 3 after ending early but safely, 1 on a failure.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from agents import lifecycle
from fabric import session
from fabric.messages import Ack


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
    lifecycle.add_arguments(parser)
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.mission.start import StartGate  # noqa: PLC0415
    from agents.runtime import AgentRuntime  # noqa: PLC0415

    points = circle_points(0.0, 0.0, args.radius, args.points)
    with session.open_session(session.profile_from_args(args)) as zs:
        rt = AgentRuntime(
            zs, "circle", args.vehicle, name=args.name, stop_when_landed=False, args=args
        )
        lifecycle.stop_on_signals(rt)
        print(f"{rt.name} ready: vehicle {args.vehicle}", flush=True)
        try:
            gate = StartGate(rt.name, rt.kind, lifecycle.start_now(args, rt.name))
            if not lifecycle.wait_for_start(rt, gate):
                print(f"{rt.name} stopped before a start: {rt.stop_reason}", flush=True)
                return lifecycle.EXIT_DONE
            return _fly(rt, args, points)
        finally:
            rt.close()


def _step(rt: Any, name: str, cmd_args: dict[str, Any], timeout_s: float = 120.0) -> bool:
    """Send one command and wait for its terminal ack; False when it did not end done or
    the agent was asked to stop meanwhile."""
    handle = rt.client.send(rt.vehicle, name, cmd_args)
    deadline = time.monotonic() + timeout_s
    while not handle.done() and time.monotonic() < deadline:
        if rt.stop.wait(0.05):
            return False
    ack: Ack | None = handle.ack
    status, detail = (ack.status, ack.detail) if ack else ("timeout", f"no ack in {timeout_s:g} s")
    print(f"{name} {status} {detail}", flush=True)
    rt.publish_state(name, f"{status}: {detail}" if detail else status)
    return status == "done"


def _fly(rt: Any, args: argparse.Namespace, points: list[tuple[float, float]]) -> int:
    rt.mission_started = True
    if not (
        _step(rt, "takeoff", {"alt_m": args.alt})
        and _step(rt, "set_speed", {"ground_m_s": args.speed})
    ):
        if rt.stop.is_set():
            return _interrupted(rt, "take-off")
        _step(rt, "land", {})  # refused on the ground (arming): nothing flew
        return lifecycle.EXIT_FAILED
    position, _ = rt.snapshot()
    n0, e0 = (position.north_m, position.east_m) if position else (0.0, 0.0)
    for n, e in points:
        target = {"north_m": n0 + n, "east_m": e0 + e, "down_m": -args.alt}
        if rt.stop.is_set() or not _step(rt, "set_position", target):
            return _interrupted(rt, "a waypoint")
    if _step(rt, "land", {}):
        print(f"{rt.name} done: landed after the circle", flush=True)
        return lifecycle.EXIT_DONE
    return _interrupted(rt, "the landing")


def _interrupted(rt: Any, where: str) -> int:
    """Stopped (a signal, stop_agents) or a step failed: hand over, or fly RTL ourselves."""
    if rt.stop.is_set():
        ok, how = lifecycle.hand_over(rt)
        print(f"{rt.name} stopped during {where} ({rt.stop_reason}): {how}", flush=True)
        return lifecycle.EXIT_ENDED if ok else lifecycle.EXIT_FAILED
    print(f"circle interrupted: {where} failed", file=sys.stderr)
    if _step(rt, "rtl", {}, 600.0):
        return lifecycle.EXIT_ENDED
    return lifecycle.EXIT_FAILED
