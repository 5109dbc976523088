"""`uav vehicle`: run the vehicle agent beside one flight controller, or for many
vehicles in one process (``--ids``, or a config listing them: :mod:`vehicles.agent.roster`)."""

from __future__ import annotations

import argparse
import dataclasses
import signal
from pathlib import Path
from typing import Any

from fabric import keys, session
from fabric.errors import ConfigError


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "vehicle", help="run the vehicle agent: zenoh commands in, MAVLink out, telemetry back"
    )
    parser.add_argument("--id", help="vehicle id, e.g. 1 (or `id` in the config file)")
    parser.add_argument(
        "--ids", metavar="IDS",
        help="many vehicles in this process: 1-50, 1,3,7-9 or alpha,bravo (or `ids` or "
        "[[vehicle]] tables in the config file); give --autopilot a +STEP",
    )  # fmt: skip
    parser.add_argument(
        "--autopilot",
        help="serial:/dev/ttyACM0:57600 | tcp:HOST:PORT | udp:HOST:PORT (tcp:127.0.0.1:5760); "
        "with --ids, PORT+STEP: vehicle k on PORT + (k - first id) * STEP "
        "(tcp:127.0.0.1:5760+10, SITL's instances)",
    )
    parser.add_argument("--config", help="TOML or JSON config file; flags override it")
    parser.add_argument("--system-id", type=int, help="MAVLink system id (default: learn it)")
    parser.add_argument(
        "--gcs", action="append", default=[], metavar="ENDPOINT",
        help="route MAVLink to a ground station: udpout:HOST:14550 | udp:0.0.0.0:14550 | "
        "tcp:0.0.0.0:5790 (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--mavlink-fabric", choices=("auto", "off", "read", "control"),
        help="the autopilot's MAVLink on the fabric for `uav gcs`: read (publish it), control "
        "(also take ground stations' MAVLink), off; auto (default): control when the vehicle "
        "takes only signed commands, else read",
    )  # fmt: skip
    parser.add_argument("--plugin", action="append", default=[], help="module adding commands")
    parser.add_argument(
        "--mavlink-key",
        metavar="FILE",
        help="MAVLink 2 signing secret (hex; `uav certs mavlink-key` makes one): the agent "
        "keys the autopilot with SETUP_SIGNING and signs all it sends",
    )
    parser.add_argument("--trace-executed", action="store_true", help=argparse.SUPPRESS)
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def _fleet(args: argparse.Namespace, configured: str) -> str:
    """``--fleet`` (or env UAV_FLEET), else the config file's ``fleet``, else ``default``;
    the flag and the file naming two fleets is refused (which one was meant?)."""
    given = session.fleet_from_args(args)
    if configured:
        keys.validate_fleet(configured)
    if given and configured and given != configured:
        raise ConfigError(
            f"fleet {given!r} (--fleet or {session.ENV_FLEET}) differs from fleet "
            f"{configured!r} in {args.config}: set one of them"
        )
    return given or configured or session.DEFAULT_FLEET


def run(args: argparse.Namespace) -> int:
    from vehicles.agent import config as vconfig  # noqa: PLC0415 - keep `uav --help` light
    from vehicles.agent.link import LinkError  # noqa: PLC0415
    from vehicles.agent.registry import PluginError, load_plugins  # noqa: PLC0415
    from vehicles.agent.shell import VehicleAgent  # noqa: PLC0415

    if args.id and args.ids:
        raise ConfigError("give --id (one vehicle) or --ids (several), not both")
    if args.ids or _lists_vehicles(args.config):
        return _run_many(args)
    try:
        key_file = str(Path(args.mavlink_key).resolve()) if args.mavlink_key else None
        cfg = vconfig.load(args.config, id=args.id, autopilot=args.autopilot,
                           system_id=args.system_id, mavlink_key_file=key_file,
                           mavlink_key="" if key_file else None)  # fmt: skip
    except vconfig.ConfigFileError as exc:
        raise ConfigError(str(exc)) from None
    if args.gcs:
        cfg = vconfig.replace(cfg, gcs=[*cfg.gcs, *args.gcs])
    cfg = _with_flags(cfg, args)
    if not cfg.id:
        raise ConfigError("the vehicle needs an id: --id ID or `id` in --config")
    profile = dataclasses.replace(session.profile_from_args(args), fleet=_fleet(args, cfg.fleet))
    session.make_config(profile)  # fail closed (credentials, no router) before anything else
    cfg = _with_authority(cfg, args)
    try:
        load_plugins(cfg.plugins)  # a plugin that cannot load fails before the session opens
    except PluginError as exc:
        raise ConfigError(str(exc)) from None
    with session.open_session(profile) as zs:
        try:
            agent = VehicleAgent(zs, cfg, trace=args.trace_executed)
        except LinkError as exc:
            raise ConfigError(str(exc)) from None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: agent.stop.set())
        print(f"vehicle {cfg.id} online in fleet {profile.fleet}: waiting for its autopilot "
              f"at {cfg.autopilot}", flush=True)  # fmt: skip
        agent.on_ready = lambda: print(
            f"vehicle {cfg.id} ready in fleet {profile.fleet}: autopilot {cfg.autopilot}",
            flush=True,
        )
        agent.run()
    return 0


def _with_flags(cfg: Any, args: argparse.Namespace) -> Any:
    """``--plugin`` and ``--mavlink-fabric`` over the config."""
    import msgspec  # noqa: PLC0415

    from vehicles.agent import config as vconfig  # noqa: PLC0415

    if args.plugin:
        cfg = vconfig.replace(cfg, plugins=[*cfg.plugins, *args.plugin])
    if args.mavlink_fabric:
        fabric = msgspec.structs.replace(cfg.mavlink_fabric, mode=args.mavlink_fabric)
        cfg = vconfig.replace(cfg, mavlink_fabric=fabric)
    return cfg


def _lists_vehicles(path: str | None) -> bool:
    from vehicles.agent import config as vconfig  # noqa: PLC0415
    from vehicles.agent import roster  # noqa: PLC0415

    if not path:
        return False
    try:
        return roster.lists_vehicles(vconfig.settings(path))
    except vconfig.ConfigFileError as exc:
        raise ConfigError(str(exc)) from None


def _run_many(args: argparse.Namespace) -> int:
    """Every vehicle of ``--ids`` or the config file in this process (one session)."""
    from vehicles.agent import config as vconfig  # noqa: PLC0415
    from vehicles.agent import member, roster, swarm  # noqa: PLC0415
    from vehicles.agent.link import LinkError  # noqa: PLC0415
    from vehicles.agent.registry import PluginError, load_plugins  # noqa: PLC0415

    key_file = str(Path(args.mavlink_key).resolve()) if args.mavlink_key else None
    overrides = {"autopilot": args.autopilot, "system_id": args.system_id,
                 "mavlink_key_file": key_file, "mavlink_key": "" if key_file else None}  # fmt: skip
    try:
        configs = roster.load(args.config, args.ids, overrides, args.gcs)
    except vconfig.ConfigFileError as exc:
        raise ConfigError(str(exc)) from None
    configs = [_with_flags(cfg, args) for cfg in configs]
    if len(configs) > 1 and session.credentials_dir(args) is not None:
        raise ConfigError(
            "credentials name one vehicle (the router lets a vehicle's certificate publish "
            "only that vehicle's keys): run one `uav vehicle` per vehicle in the secure setup"
        )
    profile = dataclasses.replace(session.profile_from_args(args),
                                  fleet=_fleet(args, configs[0].fleet))  # fmt: skip
    session.make_config(profile)  # fail closed before anything else, as for one vehicle
    configs = [_with_authority(cfg, args) for cfg in configs]
    try:
        load_plugins(configs[0].plugins)  # the process's (a table may not set them)
    except PluginError as exc:
        raise ConfigError(str(exc)) from None
    with session.open_session(profile) as zs:
        try:
            many = swarm.Swarm(zs, configs, trace=args.trace_executed)
        except LinkError as exc:
            raise ConfigError(str(exc)) from None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: many.stop.set())
        member.tag_logs()
        _announce(many, [cfg.id for cfg in configs], profile.fleet)
        many.run()
    return 0


def _announce(many: Any, ids: list[str], fleet: str) -> None:
    """The lines a lone agent prints, for many: online now, each ready when heard."""
    span = ids[0] if len(ids) == 1 else f"{ids[0]}..{ids[-1]}" if len(ids) > 3 else ",".join(ids)
    span = f"vehicles {span} ({len(ids)})"
    first, last = many.configs[ids[0]].autopilot, many.configs[ids[-1]].autopilot
    autopilots = first if len(ids) == 1 else f"{first} ... {last}"
    print(f"{span} online in fleet {fleet}: waiting for their autopilots at {autopilots}",
          flush=True)  # fmt: skip

    def ready(vid: str, every: bool) -> None:
        print(f"vehicle {vid} ready in fleet {fleet}", flush=True)
        if every:
            print(f"{span} ready: every autopilot heard", flush=True)

    many.on_ready = ready


def _with_authority(cfg: Any, args: argparse.Namespace) -> Any:
    """The config's ``[authority]``, else its credentials' ``authority.toml``. Fail closed:
    a vehicle given credentials (the secure setup) never takes unsigned commands unless
    its own config says so, and refuses to start with nobody it trusts."""
    from fabric.credentials import AUTHORITY_FILE  # noqa: PLC0415
    from vehicles.agent import config as vconfig  # noqa: PLC0415

    folder = session.credentials_dir(args)
    if folder is None or cfg.authority.sources:
        return cfg
    path = folder / AUTHORITY_FILE
    if not path.is_file():
        raise ConfigError(
            f"{folder} has no {AUTHORITY_FILE} and the config no [authority]: a vehicle "
            "with credentials needs to know who may command it (reissue it with `uav certs "
            "issue`, which writes it)"
        )
    try:
        return vconfig.replace(cfg, authority=vconfig.load_authority(str(path)))
    except vconfig.ConfigFileError as exc:
        raise ConfigError(str(exc)) from None
