"""A companion computer's run config (``uav run --config pi.toml``): what it runs.

::

    [session]                        # every program's default zenoh session
    connect = ["tls/192.168.1.10:7447"]
    credentials = "/etc/uav/certs/vehicle-1"
    fleet = "field-a"                # every program's fleet (env UAV_FLEET); default "default"

    [vehicle]                        # the vehicle agent: `uav vehicle ...`
    config = "/etc/uav/vehicle-1.toml"

    [[agents]]                       # any command line; "uav" means this installation's
    name = "croprow"
    command = ["uav", "agent", "croprow", "--vehicle", "1"]
    credentials = "/etc/uav/certs/croprow-1"     # its own identity (certificate CN)
    # restart = "on-failure"         # the default for a mission agent; "always" for others
    # mission = true                 # a mission agent uav run cannot recognise (a wrapper)

    [restart]
    initial_s = 1.0                  # first restart delay, doubled per quick failure
    max_s = 30.0
    reset_after_s = 60.0             # a run this long resets the delay
    stop_timeout_s = 10.0            # SIGTERM, then SIGKILL after this

The session reaches each program through the environment every ``uav`` command reads
(``UAV_CONNECT``, ``UAV_CREDENTIALS``, ``UAV_FLEET``), so any command line works,
including ones that do not exist yet. A program given credentials and no router (no
``connect`` here, no ``UAV_CONNECT`` around ``uav run``, no ``--connect`` in its command
line) is refused when the config loads: it would fail closed anyway, restarted for ever.

Mission agents fly once (``fabric.supervisor``): ``uav agent croprow`` and ``uav agent
circle`` are recognised in the command line, anything else is one when it says
``mission = true`` (a wrapper script, a mission agent of your own). Recognising them
makes the shipped commands safe with no setting to forget; the field covers command lines
that cannot be recognised. ``restart = "always"`` is refused for them: it would fly the
mission again after it ended.
"""

from __future__ import annotations

import json
import os
import sys
import tomllib
from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta, Struct

from fabric import credentials, keys, session
from fabric.errors import ConfigError
from fabric.supervisor import Backoff, Program, RestartPolicy

UAV_ARGV = (sys.executable, "-m", "fabric.cli")  # "uav" in a command: this installation
MISSION_AGENTS = ("croprow", "circle")  # `uav agent <kind>` that fly a mission


class SessionSection(Struct, forbid_unknown_fields=True, frozen=True):
    connect: list[str] = []
    credentials: str = ""
    fleet: str = ""  # "": the environment's UAV_FLEET, else the default fleet
    env: dict[str, str] = {}


class VehicleSection(Struct, forbid_unknown_fields=True, frozen=True):
    config: str = ""
    id: str = ""
    autopilot: str = ""
    args: list[str] = []
    credentials: str = ""
    restart: RestartPolicy = "always"


class AgentSection(Struct, forbid_unknown_fields=True, frozen=True):
    name: str
    command: Annotated[list[str], Meta(min_length=1)]
    credentials: str = ""
    env: dict[str, str] = {}
    restart: RestartPolicy | None = None  # on-failure for a mission agent, else always
    mission: bool = False  # a mission agent (uav agent croprow|circle are, whatever this says)


class RestartSection(Struct, forbid_unknown_fields=True, frozen=True):
    initial_s: Annotated[float, Meta(gt=0)] = 1.0
    max_s: Annotated[float, Meta(gt=0)] = 30.0
    reset_after_s: Annotated[float, Meta(gt=0)] = 60.0
    stop_timeout_s: Annotated[float, Meta(gt=0)] = 10.0


class NodeConfig(Struct, forbid_unknown_fields=True, frozen=True):
    session: SessionSection = SessionSection()
    vehicle: VehicleSection | None = None
    agents: list[AgentSection] = []
    restart: RestartSection = RestartSection()

    @property
    def backoff(self) -> Backoff:
        r = self.restart
        return Backoff(initial_s=r.initial_s, max_s=r.max_s, reset_after_s=r.reset_after_s)


def load(path: str) -> NodeConfig:
    """Read a ``.toml`` (or ``.json``) run config; errors name the file and field."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror}") from None
    try:
        raw = json.loads(text) if path.endswith(".json") else tomllib.loads(text)
        config = msgspec.convert(raw, NodeConfig)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, msgspec.ValidationError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if not config.vehicle and not config.agents:
        raise ConfigError(f"{path}: nothing to run (no [vehicle] and no [[agents]])")
    if config.session.fleet:
        keys.validate_fleet(config.session.fleet)
    for agent in config.agents:
        if is_mission(agent) and agent.restart == "always":
            raise ConfigError(
                f'{path}: [[agents]] {agent.name}: restart = "always" is refused for a mission '
                'agent (it would fly the mission again after it ended); use "on-failure" '
                '(its default) or "never"'
            )
    return config


def is_mission(agent: AgentSection) -> bool:
    """``mission = true``, or a ``uav agent croprow|circle`` command line."""
    argv = agent.command
    for i in range(1, len(argv) - 1):
        program = Path(argv[i - 1]).name
        uav = program == "uav" or argv[i - 1] == "fabric.cli"
        if uav and argv[i] == "agent" and argv[i + 1] in MISSION_AGENTS:
            return True
    return agent.mission


def _resolve(path: str, base: Path) -> str:
    return str((base / path).resolve()) if path and not Path(path).is_absolute() else path


def _env(config: NodeConfig, creds: str, extra: dict[str, str], base: Path) -> dict[str, str]:
    env = dict(config.session.env)
    if config.session.connect:
        env[session.ENV_CONNECT] = ",".join(config.session.connect)
    if config.session.fleet:
        env[session.ENV_FLEET] = config.session.fleet
    if creds := _resolve(creds or config.session.credentials, base):
        env[credentials.ENV_CREDENTIALS] = creds
    env.update(extra)
    return env


def command_line(argv: list[str]) -> tuple[str, ...]:
    """``uav ...`` runs with this interpreter (the venv's), anything else as given."""
    return (*UAV_ARGV, *argv[1:]) if argv[0] == "uav" else tuple(argv)


def programs(config: NodeConfig, base: Path) -> list[Program]:
    """The programs to supervise, the vehicle agent first; relative paths are taken from
    ``base`` (the config file's directory)."""
    out: list[Program] = []
    if (v := config.vehicle) is not None:
        argv = ["uav", "vehicle"]
        for flag, value in (("--config", _resolve(v.config, base)), ("--id", v.id),
                            ("--autopilot", v.autopilot)):  # fmt: skip
            argv += [flag, value] if value else []
        out.append(Program("vehicle", command_line([*argv, *v.args]), v.restart,
                           _env(config, v.credentials, {}, base), stop_last=True))  # fmt: skip
    for agent in config.agents:
        env = _env(config, agent.credentials, agent.env, base)
        mission = is_mission(agent)
        restart = agent.restart or ("on-failure" if mission else "always")
        out.append(Program(agent.name, command_line(agent.command), restart, env, mission))
    for prog in out:
        _refuse_unprotected(prog)
    return out


def _refuse_unprotected(prog: Program) -> None:
    """Fail closed: credentials and nowhere to connect (see :mod:`fabric.session`)."""
    env = {**os.environ, **prog.env}
    if not env.get(credentials.ENV_CREDENTIALS) or env.get(session.ENV_CONNECT):
        return
    if any(a.split("=", 1)[0] in ("--connect", "--listen") for a in prog.argv):
        return  # its own endpoints (a --listen: a TLS peer that others dial)
    raise ConfigError(
        f"{prog.name} is given credentials but no router: set `connect` in [session] (or "
        f"{session.ENV_CONNECT}); it would refuse to open an unauthenticated peer session"
    )
