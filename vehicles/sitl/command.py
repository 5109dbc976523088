"""ArduPilot SITL's command line, as a `sim_vehicle.py`-built ``arducopter`` takes it.

The flags are those of ``libraries/AP_HAL_SITL/SITL_cmdline.cpp``: ``--model``, ``--home
LAT,LON,ALT,HDG``, ``-I N`` (adds 10·N to every port), ``--sysid`` (MAV_SYSID),
``--defaults FILE[,FILE...]``, ``--speedup``, ``--wipe`` and ``--serial0 tcp:0`` (SERIAL0 on TCP
port base+0 without waiting for a client, as ``sim_vehicle.py`` runs it). ``--base-port``
replaces 5760 + 10·N when a fleet must not use SITL's usual ports. SERIAL1 and SERIAL2
keep SITL's defaults, TCP ports base+2 and base+3: spare MAVLink ports for a ground
station beside the vehicle agent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from vehicles.geo import offset_to_latlon

BASE_PORT = 5760  # SITL's SERIAL0 port of instance 0
PORT_OFFSETS = (0, 2, 3)  # SERIAL0 (the vehicle agent's), SERIAL1 and SERIAL2 (spare)
CMAC = (-35.363261, 149.165230, 584.0)  # SITL's default home
DEFAULTS_FROM_BINARY = ("..", "..", "..", "Tools", "autotest", "default_params", "copter.parm")


@dataclass(frozen=True)
class Home:
    """Where a SITL copter boots: WGS-84 degrees, metres AMSL, heading in degrees."""

    lat_deg: float = CMAC[0]
    lon_deg: float = CMAC[1]
    alt_m: float = CMAC[2]
    heading_deg: float = 0.0

    def arg(self) -> str:
        """SITL's ``--home`` value: ``LAT,LON,ALT,HDG``."""
        return f"{self.lat_deg:.7f},{self.lon_deg:.7f},{self.alt_m:g},{self.heading_deg:g}"


def parse_home(text: str) -> Home:
    """``LAT,LON,ALT`` or ``LAT,LON,ALT,HDG`` (heading 0: facing north); ValueError."""
    parts = text.split(",")
    if len(parts) not in (3, 4):
        raise ValueError(f"expected LAT,LON,ALT[,HDG], not {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"expected numbers in LAT,LON,ALT[,HDG], not {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"not finite: {text!r}")
    lat, lon, alt = values[:3]
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"latitude/longitude out of range in {text!r}")
    return Home(lat, lon, alt, values[3] % 360.0 if len(values) == 4 else 0.0)


def homes(first: Home, count: int, spacing_m: float) -> list[Home]:
    """``count`` homes, ``spacing_m`` metres apart to the east of ``first``."""
    out = []
    for i in range(count):
        lat, lon = offset_to_latlon(first.lat_deg, first.lon_deg, 0.0, i * spacing_m)
        out.append(Home(lat, lon, first.alt_m, first.heading_deg))
    return out


def ports(index: int, base_port: int = BASE_PORT) -> tuple[int, int, int]:
    """SERIAL0, SERIAL1, SERIAL2 TCP ports of fleet member ``index``."""
    base = base_port + 10 * index
    return (base + PORT_OFFSETS[0], base + PORT_OFFSETS[1], base + PORT_OFFSETS[2])


@dataclass(frozen=True)
class SitlOptions:
    """What every instance of a fleet shares."""

    binary: Path
    model: str = "quad"
    defaults: tuple[Path, ...] = ()  # SITL reads them in order (later files win)
    speedup: float = 1.0
    base_port: int = BASE_PORT


@dataclass(frozen=True)
class Instance:
    """One SITL process of a fleet: its instance number, system id and home."""

    index: int  # -I
    sysid: int
    home: Home


def argv(options: SitlOptions, instance: Instance, *, wipe: bool) -> list[str]:
    """The command line of ``instance``: run it from the instance's own working folder."""
    out = [str(options.binary), "--model", options.model, "--home", instance.home.arg()]
    if options.base_port != BASE_PORT:  # SITL: "must be before -I"
        out += ["--base-port", str(ports(instance.index, options.base_port)[0])]
    out += ["-I", str(instance.index), "--sysid", str(instance.sysid)]
    out += ["--speedup", f"{options.speedup:g}", "--serial0", "tcp:0"]
    if options.defaults:
        out += ["--defaults", ",".join(str(path) for path in options.defaults)]
    if wipe:
        out.append("--wipe")
    return out


def default_params(binary: Path) -> Path | None:
    """``Tools/autotest/default_params/copter.parm`` of the ArduPilot tree ``binary`` was
    built in (``build/sitl/bin/arducopter``), when it is there: what ``sim_vehicle.py``
    passes as ``--defaults``."""
    candidate = binary.resolve().parent.joinpath(*DEFAULTS_FROM_BINARY)
    return candidate.resolve() if candidate.is_file() else None
