"""`uav sim`: serve N simulated ArduCopters over TCP, SITL-style, until interrupted."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from fabric import keys, session
from fabric.errors import FabricError
from vehicles.sim.errors import SimError

LOG = logging.getLogger(__name__)
DEFAULT_BASE_PORT = 5760


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected N,E, not {text!r}")
    try:
        return float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected two numbers, not {text!r}") from exc


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT_M, not {text!r}") from exc
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude/longitude out of range in {text!r}")
    return lat, lon, alt


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sim`` subcommand to ``subparsers``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "sim",
        help="MAVLink copter simulator (ArduCopter SITL stand-in)",
        description=__doc__,
    )
    _add_arguments(p)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=int, default=1, help="number of vehicles (sysid 1..N)")
    p.add_argument(
        "--base-port",
        type=int,
        default=DEFAULT_BASE_PORT,
        help="vehicle i serves base+10*i, +2, +3; 0 lets the OS pick free ports",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--home", type=_home, help="LAT,LON,ALT_M of vehicle 1 (default SITL's CMAC)")
    p.add_argument("--spacing", type=float, default=5.0, help="metres east between vehicles' homes")
    p.add_argument("--seed", type=int, default=0, help="seed of wind gusts and GPS noise")
    p.add_argument(
        "--field",
        action="append",
        default=[],
        metavar="FILE",
        help="field JSON for the camera renderer: once for all, or once per vehicle",
    )
    p.add_argument("--ekf-delay", type=float, default=5.0, help="seconds until arming is possible")
    p.add_argument("--battery-mah", type=float, default=3300.0, help="battery capacity")
    p.add_argument(
        "--battery-failsafe",
        choices=["rtl", "land", "none"],
        default="rtl",
        help="action at low battery (critical always lands)",
    )
    p.add_argument("--wind", type=_pair, default=(0.0, 0.0), metavar="N,E", help="wind m/s")
    p.add_argument("--gust", type=float, default=0.0, help="gust std dev, m/s")
    p.add_argument("--gps-noise", type=float, default=0.0, help="GPS error std dev, m")
    p.add_argument("--port-file", type=Path, help="also write the endpoints as JSON here")
    p.add_argument(
        "--command-log",
        type=Path,
        metavar="FILE",
        help="append a JSON line for every COMMAND_LONG/COMMAND_INT/SET_MODE a vehicle is "
        "told (its parameters, MAVLink confirmation): exactly-once checks",
    )
    p.add_argument(
        "--mavlink-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing secret (hex, as `uav certs mavlink-key` writes it): every "
        "link signs and drops unsigned messages, as ArduPilot keyed by SETUP_SIGNING",
    )
    cam = p.add_argument_group("simulated camera (needs a zenoh session)")
    cam.add_argument(
        "--camera-hz",
        type=float,
        default=0.0,
        metavar="HZ",
        help="publish each vehicle's frames at HZ simulated (0: no camera; "
        "without --field the default field)",
    )
    cam.add_argument(
        "--cameras",
        type=_cameras,
        default=("rgb", "red", "nir"),
        metavar="NAME,...",
        help="which of uav/<id>/camera/{rgb,red,nir} to publish (default all: the RGB "
        "camera, the red band and the NoIR camera)",
    )
    cam.add_argument(
        "--ids",
        type=_ids,
        metavar="ID,ID,...",
        help="fabric vehicle ids of the camera keys uav/<id>/camera/* (default: the sysids)",
    )
    cam.add_argument(
        "--camera-budget",
        type=float,
        default=0.5,
        metavar="SHARE",
        help="largest share of wall time rendering may take; frames beyond it are skipped",
    )
    session.add_arguments(p)
    p.set_defaults(func=run)


def _cameras(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    known = ("rgb", "red", "nir")
    if not names or any(n not in known for n in names):
        raise argparse.ArgumentTypeError(f"cameras are among {','.join(known)}, not {text!r}")
    return names


def _ids(text: str) -> list[str]:
    ids = [part.strip() for part in text.split(",")]
    for vid in ids:
        if not keys.is_name(vid):
            raise argparse.ArgumentTypeError(f"not a vehicle id: {vid!r}")
    return ids


def _configs(args: argparse.Namespace) -> list[Any]:
    from vehicles.geo import offset_to_latlon  # noqa: PLC0415
    from vehicles.sim.config import Home, VehicleConfig  # noqa: PLC0415 (cheap CLI import)
    from vehicles.sim.field import load_field  # noqa: PLC0415
    from vehicles.sim.fieldmodel import parse_field  # noqa: PLC0415

    if not 1 <= args.count <= 254:
        raise SimError(f"--count must be 1..254, not {args.count}")
    fields = [load_field(path) for path in args.field]
    for path, spec in zip(args.field, fields, strict=True):
        parse_field(spec, f"field {path}")  # the whole schema, so a bad file fails now
    if not fields and args.camera_hz:
        fields = [{}]  # the default field
    if len(fields) not in (0, 1, args.count):
        raise SimError(f"--field given {len(fields)} times: give it once or {args.count} times")
    base = Home(*args.home) if args.home else Home()
    key = _mavlink_key(args.mavlink_key)
    configs = []
    for i in range(args.count):
        lat, lon = offset_to_latlon(base.lat_deg, base.lon_deg, 0.0, i * args.spacing)
        configs.append(
            VehicleConfig(
                sysid=i + 1,
                home=Home(lat, lon, base.alt_m),
                seed=args.seed,
                ekf_delay_s=args.ekf_delay,
                battery_mah=args.battery_mah,
                battery_low_action=args.battery_failsafe,
                wind_n_m_s=args.wind[0],
                wind_e_m_s=args.wind[1],
                gust_m_s=args.gust,
                gps_noise_m=args.gps_noise,
                epoch_s=time.time(),
                field_spec=fields[i if len(fields) > 1 else 0] if fields else None,
                mavlink_key=key,
            )
        )
    return configs


def _mavlink_key(path: Path | None) -> bytes | None:
    from fabric.signing import SignatureError, read_key  # noqa: PLC0415

    if path is None:
        return None
    try:
        return read_key(path)
    except SignatureError as exc:
        raise SimError(f"--mavlink-key: {exc}") from None


def _write_port_file(path: Path, lines: list[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"vehicles": lines}) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; 0 on a clean stop."""
    from vehicles.sim.server import SimClock, SimServer  # noqa: PLC0415
    from vehicles.sim.vehicle import SimVehicle  # noqa: PLC0415

    if args.base_port and not 0 < args.base_port <= 65535 - 10 * args.count:
        raise SimError(f"--base-port {args.base_port} leaves no room for {args.count} vehicles")
    if args.camera_hz < 0 or not 0 < args.camera_budget <= 1:
        raise SimError("--camera-hz must be >= 0 and --camera-budget in (0, 1]")
    ids = args.ids or [str(i + 1) for i in range(args.count)]
    if len(ids) != args.count:
        raise SimError(f"--ids names {len(ids)} vehicles but --count is {args.count}")
    clock = SimClock(args.speedup)
    now = clock.now()
    vehicles = [SimVehicle(cfg, now) for cfg in _configs(args)]
    with contextlib.ExitStack() as stack:
        publisher = _camera(args, ids, vehicles, stack) if args.camera_hz else None
        command_log = _command_log(args.command_log)
        if command_log is not None:
            stack.callback(command_log.close)
        server = SimServer(vehicles, clock, args.host, command_log)
        stack.callback(server.close)
        if publisher is not None:
            publisher.attach(server)
        _announce(args, server, vehicles, ids)
        _serve(server)
    if publisher is not None:
        print(publisher.summary(), flush=True)
    LOG.info("simulator stopped")
    return 0


def _command_log(path: Path | None) -> Any:
    from vehicles.sim.journal import CommandLog  # noqa: PLC0415

    if path is None:
        return None
    try:
        return CommandLog(path)
    except OSError as exc:
        raise SimError(f"--command-log {path}: {exc.strerror or exc}") from None


def _announce(args: argparse.Namespace, server: Any, vehicles: list[Any], ids: list[str]) -> None:
    all_ports = server.bind(args.base_port)
    lines = []
    for vehicle, ports, vid in zip(vehicles, all_ports, ids, strict=True):
        urls = [f"tcp:{args.host}:{port}" for port in ports]
        print(f"vehicle {vehicle.sysid} sysid {vehicle.sysid} {' '.join(urls)}")
        if args.camera_hz:
            cams = " ".join(keys.camera(vid, name) for name in args.cameras)
            print(f"camera {vehicle.sysid} {cams} at {args.camera_hz:g} Hz simulated")
        lines.append({"sysid": vehicle.sysid, "endpoints": urls})
    if args.port_file:
        _write_port_file(args.port_file, lines)
    print("ready", flush=True)


def _serve(server: Any) -> None:
    def _stop(signum: int, frame: FrameType | None) -> None:
        server.stop()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.serve()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _camera(
    args: argparse.Namespace, ids: list[str], vehicles: list[Any], stack: contextlib.ExitStack
) -> Any:
    """The camera publisher of every vehicle (textures built here, once per field)."""
    from vehicles.sim.camera import CameraPublisher, VehicleCamera  # noqa: PLC0415
    from vehicles.sim.fieldmodel import parse_field  # noqa: PLC0415
    from vehicles.sim.render import Renderer  # noqa: PLC0415

    renderers: dict[int, Renderer] = {}
    cameras = []
    for vehicle, vid in zip(vehicles, ids, strict=True):
        spec = vehicle.cfg.field_spec
        if id(spec) not in renderers:
            renderers[id(spec)] = Renderer(parse_field(spec, f"field of vehicle {vid}"))
        cameras.append(VehicleCamera(vid, vehicle, renderers[id(spec)]))
    try:
        zs = stack.enter_context(session.open_session(session.profile_from_args(args)))
    except FabricError as exc:
        raise SimError(str(exc)) from None
    publisher = CameraPublisher(zs, cameras, args.camera_hz, args.camera_budget, names=args.cameras)
    stack.callback(publisher.close)
    return publisher


def main(argv: list[str] | None = None) -> int:
    """``python -m vehicles.sim``: the same command without the ``uav`` wrapper."""
    parser = argparse.ArgumentParser(prog="python -m vehicles.sim", description=__doc__)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    _add_arguments(parser)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * args.verbose
    logging.basicConfig(level=max(level, logging.DEBUG), stream=sys.stderr)
    try:
        return int(args.func(args))
    except SimError as exc:
        print(f"uav sim: error: {exc}", file=sys.stderr)
        return 2
