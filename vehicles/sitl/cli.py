"""`uav sitl`: N real ArduPilot SITL copters with their vehicle agents, until Ctrl-C."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Any

from fabric import session

DEFAULT_READY_TIMEOUT_S = 300.0
# session flags passed on to every vehicle agent as given (--listen stays ours)
SESSION_FLAGS = (
    "mode", "fleet", "zenoh_config", "lease_ms", "credentials", "tls_ca", "tls_cert", "tls_key",
    "user", "password_file", "sign_key",
)  # fmt: skip


def _home(text: str) -> Any:
    from vehicles.sitl.command import parse_home  # noqa: PLC0415

    try:
        return parse_home(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "sitl", help="N real ArduPilot SITL copters and their vehicle agents", description=__doc__
    )
    p.add_argument("--count", type=int, default=1, help="vehicles: SITL -I 0..N-1, sysid 1..N")
    p.add_argument("--binary", required=True, type=Path, help="the SITL arducopter to run")
    p.add_argument(
        "--defaults",
        type=Path,
        action="append",
        metavar="FILE",
        help="parameter defaults, repeatable: later files win (default: copter.parm of "
        "the binary's ArduPilot tree, as sim_vehicle.py passes)",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="SITL --speedup")
    p.add_argument(
        "--home", type=_home, help="LAT,LON,ALT[,HDG] of vehicle 1 (default CMAC, facing north)"
    )
    p.add_argument("--spacing", type=float, default=5.0, help="metres east between the homes")
    p.add_argument("--model", default="quad", help="SITL --model")
    p.add_argument(
        "--base-port",
        type=int,
        default=5760,
        help="vehicle i's SERIAL0 is BASE+10*i, SERIAL1/2 +2/+3 (SITL's 5760)",
    )
    p.add_argument(
        "--workdir",
        type=Path,
        help="keep each instance's folder in DIR/<sysid> "
        "(default: a temporary folder, removed at the end)",
    )
    p.add_argument(
        "--wipe",
        action="store_true",
        help="wipe stored parameters (default: only where an instance starts for the first time)",
    )
    p.add_argument(
        "--vehicle-config",
        type=Path,
        metavar="FILE",
        help="`uav vehicle --config` of every vehicle agent",
    )
    p.add_argument(
        "--ready-timeout",
        type=float,
        default=DEFAULT_READY_TIMEOUT_S,
        help="wall seconds to wait for every vehicle to be ready to arm",
    )
    p.add_argument("--port-file", type=Path, help="also write the vehicles' endpoints as JSON")
    session.add_arguments(p)
    p.set_defaults(func=run)


def session_argv(args: argparse.Namespace) -> list[str]:
    """The session flags of ``args`` as a vehicle agent's command line (without --listen)."""
    out: list[str] = []
    for name in SESSION_FLAGS:
        value = getattr(args, name, None)
        if value is not None and not (name == "lease_ms" and value == session.DEFAULT_LEASE_MS):
            out += [f"--{name.replace('_', '-')}", str(value)]
    for endpoint in args.connect or []:
        out += ["--connect", endpoint]
    if args.no_multicast:
        out.append("--no-multicast")
    return out


def _check(args: argparse.Namespace) -> None:
    from vehicles.sitl.fleet import SitlError  # noqa: PLC0415

    if not 1 <= args.count <= 254:
        raise SitlError(f"--count must be 1..254, not {args.count}")
    if not (args.binary.is_file() and os.access(args.binary, os.X_OK)):
        raise SitlError(f"--binary {args.binary}: not an executable file")
    for path in args.defaults or []:
        if not path.is_file():
            raise SitlError(f"--defaults {path}: no such file")
    if not args.speedup > 0 or not args.ready_timeout > 0:
        raise SitlError("--speedup and --ready-timeout must be > 0")
    if not 1024 <= args.base_port <= 65535 - 10 * args.count:
        raise SitlError(f"--base-port {args.base_port} leaves no room for {args.count} vehicles")
    if args.vehicle_config is not None and not args.vehicle_config.is_file():
        raise SitlError(f"--vehicle-config {args.vehicle_config}: no such file")


def run(args: argparse.Namespace) -> int:
    """Start, wait until ready, print the endpoints, then serve until SIGINT/SIGTERM."""
    from vehicles.sitl import command  # noqa: PLC0415
    from vehicles.sitl.fleet import Fleet, SitlAutopilots  # noqa: PLC0415

    _check(args)
    options = _options(args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    with contextlib.ExitStack() as stack:
        root = _workdir(args, stack)
        homes = command.homes(args.home or command.Home(), args.count, args.spacing)
        autopilots = SitlAutopilots(options, homes, root, wipe=args.wipe)
        fleet = stack.enter_context(
            Fleet(
                autopilots,
                session_args=session_argv(args),
                log_dir=root,
                vehicle_config=args.vehicle_config and args.vehicle_config.resolve(),
            )
        )
        zs = stack.enter_context(session.open_session(session.profile_from_args(args)))
        vehicles = fleet.start()
        _announce(args, vehicles, homes)
        fleet.wait_ready(zs, args.ready_timeout, lambda line: print(line, flush=True), stop=stop)
        failure = None
        if not stop.is_set():
            print("ready", flush=True)
            failure = _serve(fleet, stop)
        print("stopping", flush=True)
    if failure is not None:
        from vehicles.sitl.fleet import SitlError  # noqa: PLC0415

        raise SitlError(failure)
    print("stopped", flush=True)
    return 0


def _options(args: argparse.Namespace) -> Any:
    from vehicles.sitl import command  # noqa: PLC0415

    found = command.default_params(args.binary)
    defaults = [p.resolve() for p in args.defaults or ([found] if found else [])]
    if not defaults:
        print("no --defaults and no copter.parm beside the binary: SITL's built-in parameters")
    return command.SitlOptions(
        args.binary.resolve(), args.model, tuple(defaults), args.speedup, args.base_port
    )


def _workdir(args: argparse.Namespace, stack: contextlib.ExitStack) -> Path:
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        return Path(args.workdir.resolve())
    root = Path(tempfile.mkdtemp(prefix="uav-sitl-"))
    stack.callback(shutil.rmtree, root, ignore_errors=True)
    return root


def _announce(args: argparse.Namespace, vehicles: list[Any], homes: list[Any]) -> None:
    lines = []
    for index, (v, home) in enumerate(zip(vehicles, homes, strict=True)):
        print(
            f"vehicle {v.id} sysid {v.sysid} instance {index} home {home.arg()}: "
            f"agent on {v.autopilot}, ground station on {v.gcs[0]} (SERIAL1) and "
            f"{v.gcs[1]} (SERIAL2); SITL in {v.workdir}",
            flush=True,
        )
        lines.append(
            {
                "id": v.id,
                "sysid": v.sysid,
                "instance": index,
                "autopilot": v.autopilot,
                "gcs": list(v.gcs),
                "workdir": str(v.workdir),
                "sitl_log": str(v.log),
                "agent_log": str(v.agent_log),
            }
        )
    if args.port_file:
        tmp = args.port_file.with_name(args.port_file.name + ".tmp")
        tmp.write_text(json.dumps({"vehicles": lines}) + "\n")
        os.replace(tmp, args.port_file)


def _serve(fleet: Any, stop: threading.Event) -> str | None:
    """Until a stop signal (None) or until a process of the fleet ends (why)."""
    while not stop.wait(1.0):
        if (failure := fleet.failure()) is not None:
            return str(failure)
    return None
