"""The ``fleet`` pytest fixture: multi-vehicle tests of your own code in a few lines.

Installed with uav-fabric (entry point ``pytest11``), so any test can ask for it::

    def test_two_copters_take_off(fleet):
        f = fleet(2)                                   # uav sim; backend="sitl": real SITL
        for vid in f.ids:
            assert f.client.send(vid, "arm").wait(60).status == "done"
            assert f.client.send(vid, "takeoff", {"alt_m": 5}).wait(60).status == "done"

``fleet(n, backend=None, **options)`` starts a router on a free loopback port, ``n``
autopilots, a vehicle agent for each, and returns a ``vehicles.sitl.harness.RunningFleet``
once every vehicle is ready to arm; everything is stopped when the test ends. The backend
defaults to ``--fleet-backend`` (env ``UAV_FLEET_BACKEND``, else ``sim``); ``sitl`` runs the
binary of ``--sitl-binary`` (env ``UAV_SITL_BINARY``) and skips the test when none is
configured. Importing this module costs nothing beyond pytest: the fleet's machinery is
imported when the fixture is first used.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import pytest

if TYPE_CHECKING:
    from vehicles.sitl.harness import Backend, RunningFleet

ENV_BACKEND = "UAV_FLEET_BACKEND"
ENV_BINARY = "UAV_SITL_BINARY"
ENV_DEFAULTS = "UAV_SITL_DEFAULTS"
ENV_SPEEDUP = "UAV_FLEET_SPEEDUP"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("uav-fabric", "uav-fabric test fleets (the fleet fixture)")
    group.addoption(
        "--fleet-backend",
        choices=("sim", "sitl"),
        help=f"default backend of fleet(): sim or sitl (env {ENV_BACKEND})",
    )
    group.addoption(
        "--sitl-binary",
        metavar="PATH",
        help=f"ArduPilot SITL arducopter for backend sitl (env {ENV_BINARY})",
    )
    group.addoption(
        "--sitl-defaults",
        metavar="FILE",
        help=f"SITL --defaults (env {ENV_DEFAULTS}; default: copter.parm of the "
        "binary's ArduPilot tree)",
    )
    group.addoption(
        "--fleet-speedup",
        type=float,
        metavar="K",
        help=f"simulation speedup of fleet() (env {ENV_SPEEDUP}; default 5)",
    )


def _setting(config: pytest.Config, option: str, env: str) -> str | None:
    value = config.getoption(option)
    return str(value) if value is not None else os.environ.get(env) or None


class FleetFactory:
    """``fleet(n, backend=None, **options)``: see the module docstring; keeps what it
    started so the fixture can stop it."""

    def __init__(self, config: pytest.Config, log_root: Path) -> None:
        self.config = config
        self.log_root = log_root
        self.started: list[RunningFleet] = []

    def __call__(self, n: int = 1, backend: str | None = None, **options: Any) -> RunningFleet:
        """Options: ``speedup``, ``home`` ("LAT,LON,ALT[,HDG]"), ``spacing_m``,
        ``vehicle_config`` (a path or a dict of ``uav vehicle --config``), ``timeout_s``
        (to get ready), ``source`` (the client's source name), ``binary``, ``defaults``."""
        from vehicles.sitl import command  # noqa: PLC0415
        from vehicles.sitl.harness import FleetSpec, start_fleet  # noqa: PLC0415

        chosen = backend or _setting(self.config, "fleet_backend", ENV_BACKEND) or "sim"
        binary = options.pop("binary", None) or _setting(self.config, "sitl_binary", ENV_BINARY)
        if chosen == "sitl" and not binary:
            pytest.skip(f"no SITL binary: give --sitl-binary PATH or set {ENV_BINARY}")
        defaults = options.pop("defaults", None) or _setting(
            self.config, "sitl_defaults", ENV_DEFAULTS
        )
        speedup = _setting(self.config, "fleet_speedup", ENV_SPEEDUP)
        options.setdefault("speedup", float(speedup) if speedup else 5.0)
        if isinstance(options.get("home"), str):
            options["home"] = command.parse_home(options["home"])
        if chosen not in ("sim", "sitl"):
            raise pytest.UsageError(f"fleet backend must be sim or sitl, not {chosen!r}")
        spec = FleetSpec(
            count=n,
            backend=cast("Backend", chosen),
            binary=Path(binary) if binary else None,
            defaults=Path(defaults) if defaults else None,
            **options,
        )
        running = start_fleet(spec, self.log_root / f"fleet-{len(self.started) + 1}")
        self.started.append(running)
        return running

    def close(self) -> None:
        while self.started:
            self.started.pop().close()


@pytest.fixture
def fleet(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., RunningFleet]]:
    """A factory of fleets ready to fly, all stopped after the test (logs in tmp_path)."""
    factory = FleetFactory(request.config, tmp_path)
    try:
        yield factory
    finally:
        factory.close()
