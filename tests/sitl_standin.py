"""A stand-in for ArduPilot's SITL ``arducopter``: its command line, `uav sim` behind it.

It parses the command line of ``libraries/AP_HAL_SITL/SITL_cmdline.cpp`` (every option
the real binary has; an unknown one prints the usage and exits 1, a removed ``--uartX`` or a
missing ``--model`` likewise) and serves one simulated copter (``vehicles.sim``) with the
given ``--sysid``, ``--home`` and ``--speedup`` on the ports SITL would use: SERIAL0, 1
and 2 on TCP ``5760 + 10·I``, ``+2``, ``+3`` (or ``--base-port``). As SITL does, it keeps
its parameters in ``eeprom.bin`` in its working folder (``--wipe`` erases it, ``--defaults``
seeds it; the simulator's parameters take them) and ends when its parent process ends.
Not modelled: the home's heading (the copter boots facing north), SITL's own ``SIM_*``
parameters, and every option that only matters to other simulators.

``UAV_SITL_STANDIN_EKF_DELAY`` sets the simulated seconds until GUIDED arming is possible
(default 5; the real SITL takes about 40).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import NoReturn

from vehicles.sim.config import Home, VehicleConfig
from vehicles.sim.errors import SimError
from vehicles.sim.server import SimClock, SimServer
from vehicles.sim.vehicle import SimVehicle

BASE_PORT = 5760
CMAC = (-35.363261, 149.165230, 584.0)
MODELS = ("quad", "copter", "+", "x", "hexa", "octa", "tri", "y6", "dodeca-hexa", "deca")
EEPROM = Path("eeprom.bin")
PARENT_CHECK_S = 0.5  # wall seconds between looks at the parent


class SitlParser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: {message}")
        self.print_help(sys.stdout)
        sys.exit(1)


def parser() -> argparse.ArgumentParser:
    p = SitlParser(prog="arducopter", allow_abbrev=False, add_help=False)
    flag = {"action": "store_true"}
    p.add_argument("-h", "--help", **flag)
    p.add_argument("-w", "--wipe", **flag)
    p.add_argument("-u", "--unhide-groups", **flag)
    p.add_argument("-s", "--speedup", type=float, default=1.0)
    p.add_argument("-r", "--rate", type=float)
    p.add_argument("-C", "--console", **flag)
    p.add_argument("-I", "--instance", type=int, default=0)
    p.add_argument("-P", "--param", action="append", default=[])
    p.add_argument("-S", "--synthetic-clock", **flag)
    p.add_argument("-O", "--home")
    p.add_argument("-M", "--model")
    p.add_argument("-c", "--config")
    p.add_argument("-F", "--fg")
    p.add_argument("-v", "--vehicle", default="ArduCopter")
    for name in ("gimbal", "enable-fgview", "rtscts"):
        p.add_argument(f"--{name}", **flag)
    for name in (
        "autotest-dir",
        "defaults",
        "sim-address",
        "start-time",
        "slave",
        "set-storage-posix-enabled",
        "set-storage-flash-enabled",
    ):
        p.add_argument(f"--{name}")
    for name in ("base-port", "rc-in-port", "sim-port-in", "sim-port-out", "irlock-port"):
        p.add_argument(f"--{name}", type=int)
    p.add_argument("--sysid", type=int)
    for n in range(10):
        p.add_argument(f"--serial{n}")
    p.add_argument("--uartA", dest="serial0")  # kept by SITL for Mission Planner
    for letter in "BCDEFGHIJ":
        p.add_argument(f"--uart{letter}", dest=f"removed_uart{letter}")
    return p


def fail(message: str) -> NoReturn:
    print(message)
    sys.exit(1)


def parse_home(text: str | None) -> Home:
    if text is None:
        return Home(*CMAC)
    parts = text.split(",")
    if len(parts) != 4:
        fail(
            f"Failed to parse home string ({text}).  Should be LAT,LON,ALT,HDG "
            "e.g. 37.4003371,-122.0800351,0,353"
        )
    try:
        lat, lon, alt, _heading = (float(p) for p in parts)
    except ValueError:
        fail(f"Failed to parse home string ({text})")
    return Home(*CMAC) if lat == 0 and lon == 0 else Home(lat, lon, alt)


def parameters(args: argparse.Namespace) -> dict[str, float]:
    """What eeprom.bin holds: the defaults file, then the command line's parameters."""
    params: dict[str, float] = {}
    if args.wipe:
        EEPROM.unlink(missing_ok=True)
    if EEPROM.exists():
        params.update(json.loads(EEPROM.read_text()))
    elif args.defaults:
        for path in args.defaults.split(","):  # SITL: in order, later files win
            params.update(read_defaults(path))
    if args.sysid is not None:
        params["MAV_SYSID"] = float(args.sysid)
        print(f"Setting MAV_SYSID={args.sysid}")
    params["SIM_SPEEDUP"] = args.speedup
    EEPROM.write_text(json.dumps(params))
    return params


def read_defaults(path: str) -> dict[str, float]:
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        fail(f"Failed to load defaults from {path}")
    out = {}
    for line in lines:
        words = line.split("#", 1)[0].replace(",", " ").split()
        if len(words) >= 2:
            try:
                out[words[0]] = float(words[1])
            except ValueError:
                fail(f"bad default {line!r} in {path}")
    return out


def check(args: argparse.Namespace) -> None:
    removed = [k for k, v in vars(args).items() if k.startswith("removed_uart") and v]
    if removed:
        letter = removed[0][-1]
        fail(f"ERROR: Removed option --uart{letter} supplied. Use --serialN instead.")
    if not args.model:
        fail("You must specify a vehicle model.")
    if not any(args.model.lower().startswith(m) for m in MODELS):
        fail(f"Vehicle model ({args.model}) not found")
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        print("You must specify a SYSID greater than 0 and less than 256", file=sys.stderr)
        sys.exit(1)
    if not args.speedup > 0:
        fail(f"bad speedup {args.speedup}")


def apply_parameters(vehicle: SimVehicle, params: dict[str, float]) -> None:
    """The stored parameters in effect, as SITL loads eeprom.bin; unknown ones are
    ignored, as SITL ignores them in a defaults file."""
    store = vehicle.params.store
    for name, value in params.items():
        if store.index_of(name) is None:
            if not name.startswith("SIM_"):  # SITL's simulator, not the vehicle's
                print(f"Ignored unknown param {name}")
        else:
            store.set(name, value)
    vehicle.set_config(store.config(vehicle.cfg))


def serial0_port(args: argparse.Namespace) -> int:
    """SITL's: ``--base-port`` as given, else 5760 shifted by 10 per instance."""
    return int(args.base_port) if args.base_port is not None else BASE_PORT + 10 * args.instance


def serve(args: argparse.Namespace, params: dict[str, float]) -> None:
    base = serial0_port(args)
    sysid = int(params.get("MAV_SYSID", 1))
    delay = float(os.environ.get("UAV_SITL_STANDIN_EKF_DELAY", "5"))
    cfg = VehicleConfig(
        sysid=sysid, home=parse_home(args.home), ekf_delay_s=delay, epoch_s=time.time()
    )
    clock = SimClock(args.speedup)
    vehicle = SimVehicle(cfg, clock.now())
    apply_parameters(vehicle, params)
    server = SimServer([vehicle], clock, "127.0.0.1")
    parent = os.getppid()

    def watch_parent(_now: float) -> None:
        if os.getppid() != parent:
            print("parent process ended: exiting")
            server.stop()

    server.every(PARENT_CHECK_S * args.speedup, watch_parent)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    try:
        (all_ports,) = server.bind(base)
    except SimError as exc:
        fail(str(exc))
    print(f"Starting sketch '{args.vehicle}'")
    for n, port in enumerate(all_ports):
        print(f"SERIAL{n} on TCP port {port}", flush=True)
    try:
        server.serve()
    finally:
        server.close()


def write_binary(folder: Path) -> Path:
    """An executable ``folder/arducopter`` that runs this stand-in (for ``--binary``)."""
    path = folder / "arducopter"
    path.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{Path(__file__).resolve()}" "$@"\n')
    path.chmod(0o755)
    return path


def attached(p: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``argv`` with every option's value attached to it, as getopt reads them: the word
    after an option that takes a value is its value even when it starts with ``-`` (a
    home in the southern hemisphere), which argparse would take for an option."""
    takes_value = {
        s
        for a in p._actions
        if a.nargs is None and not isinstance(a, argparse._StoreTrueAction)
        for s in a.option_strings
    }
    out: list[str] = []
    words = iter(argv)
    for word in words:
        value = next(words, None) if word in takes_value else None
        if value is None:
            out.append(word)
        else:
            out.append(f"{word}={value}" if word.startswith("--") else f"{word}{value}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(attached(p, sys.argv[1:] if argv is None else argv))
    if args.help:
        parser().print_help(sys.stdout)
        return 0
    check(args)
    print(f"Setting SIM_SPEEDUP={args.speedup:f}")
    params = parameters(args)
    serve(args, params)
    return 0


if __name__ == "__main__":
    sys.exit(main())
