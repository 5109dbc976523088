"""Session profiles: how a process opens its zenoh session (peer, client or router).

- **peer** (default without ``--connect``): finds other peers by multicast scouting on
  the LAN; ``--no-multicast`` (tests, locked-down networks) turns that off, and then
  peers meet only through explicit ``--listen`` / ``--connect`` endpoints.
- **client** (default with ``--connect tcp/HOST:PORT``): talks only to the given
  router(s); no scouting.
- **router**: ``uav router`` — listens (``tcp/0.0.0.0:7447`` by default) and routes.

A JSON5 file given with ``--zenoh-config FILE`` replaces these defaults wholesale (the
mode and endpoints flags still apply on top of it, so one file serves many processes).
The transport lease is tuned from zenoh's 10 s to ``lease_ms`` (800 ms by default) on
every profile, so that a vanished process's liveliness token disappears within 1 s;
raise it on lossy radio links with ``--lease-ms``. A lost router is dialled again every
250 ms at first, backing off to 1 s (zenoh's 1 s to 4 s), so that a healed link or a
restarted router carries telemetry again within about a second.

Credentials (``--credentials DIR`` from ``uav certs issue``, env ``UAV_CREDENTIALS``, or
the single ``--tls-*`` / ``--user`` / ``--password-file`` flags; see
:mod:`fabric.credentials`) are applied on top of either, so a secure router's file
(``deploy/router/secure.json5``) holds rules and endpoints but no paths or secrets. With
a certificate and no ``--listen``, ``uav router`` listens on ``tls/0.0.0.0:7447``.

Fail closed: a process given credentials never opens a session they do not protect. A
peer without ``--connect`` (env ``UAV_CONNECT``) would fall back to plain TCP on every
interface with multicast scouting, so a session with credentials and no connect endpoint
is refused (a peer that others dial says so with an explicit ``--listen``).

Fleets (``--fleet NAME``, env ``UAV_FLEET``; see :mod:`fabric.keys`): every key of the
session lives in the zenoh namespace ``fleet/NAME``; the fleet ``default`` has none.
:func:`fleet_of` tells the fleet of a session opened here. A router serves every fleet,
so ``uav router`` takes no ``--fleet``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import zenoh

from fabric import credentials as creds_mod
from fabric import keys, signing
from fabric.credentials import Credentials
from fabric.errors import ConfigError

Mode = Literal["peer", "client", "router"]
DEFAULT_ROUTER_LISTEN = "tcp/0.0.0.0:7447"
DEFAULT_SECURE_LISTEN = "tls/0.0.0.0:7447"
DEFAULT_LEASE_MS = 800
ENV_CONNECT = "UAV_CONNECT"  # comma-separated endpoints, the default of --connect
ENV_FLEET = "UAV_FLEET"  # the default of --fleet
DEFAULT_FLEET = keys.DEFAULT_FLEET
MAX_REMEMBERED_SESSIONS = 1024  # fleet_of's memory (a process opens a handful)
ENV_SIGN_KEY = "UAV_SIGN_KEY"  # the default of --sign-key
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}


@dataclass(frozen=True)
class Profile:
    """Everything needed to open one zenoh session."""

    mode: Mode = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast: bool = True
    config_file: str | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    extra: dict[str, object] = field(default_factory=dict)  # path -> JSON value
    credentials: Credentials = field(default_factory=Credentials)
    fleet: str = DEFAULT_FLEET

    @property
    def namespace(self) -> str:
        """The zenoh namespace of this profile's fleet ("" for the default fleet)."""
        return keys.fleet_namespace(self.fleet)

    def default_listen(self) -> tuple[str, ...]:
        """Where a router listens when told nothing: TLS when it has a certificate."""
        if self.mode != "router":
            return ()
        return (DEFAULT_SECURE_LISTEN if self.credentials.cert else DEFAULT_ROUTER_LISTEN,)


_RUST_PLACE = re.compile(r"\s*\bat (?:\S*/)?\S+\.rs:\d+\.?")  # " at /root/.cargo/.../x.rs:615."
_MESSAGE = re.compile(r'msg: "((?:[^"\\]|\\.)*)"')
_LOCATION = re.compile(r"line: (\d+), column: (\d+)")
_PEST = re.compile(r"-->\s*(\d+):(\d+).*?=\s*(.*)", re.DOTALL)  # a JSON5 syntax error
MAVLINK_SPELLING = re.compile(r"(tcp|udp|udpin|udpout|tls|quic|ws):([^/:]+|\[[^]]+\]):(\d+)")


def zenoh_message(exc: BaseException, *, locate: bool = False) -> str:
    """A zenoh error as one line for a person: the message of its Rust error without the
    Rust source places, on one line (``locate``: with the line and column it names, for
    a config file)."""
    text = _RUST_PLACE.sub("", str(exc))
    where = ""
    if (pest := _PEST.search(text)) is not None:
        line, column, text = pest.groups()
        where = f"line {line}, column {column}: "
    elif (found := _MESSAGE.search(text)) is not None:
        place = _LOCATION.search(text[found.end() :])
        text = found.group(1).replace('\\"', '"')
        where = f"line {place.group(1)}, column {place.group(2)}: " if place else ""
    text = re.sub(r"(?:Single|Str)\(\"?([^()\"]*)\"?\)", r"\1", text)
    text = " ".join(text.split()).rstrip(".! ")
    return (where if locate else "") + text


def check_endpoint(text: str) -> str:
    """``text`` if it is a zenoh endpoint (PROTOCOL/ADDRESS); the MAVLink spelling
    ``tcp:HOST:PORT`` is refused with the zenoh one it means."""
    if (m := MAVLINK_SPELLING.fullmatch(text)) is not None:
        proto = "udp" if m.group(1).startswith("udp") else m.group(1)
        raise ConfigError(
            f"endpoint {text!r} is the MAVLink spelling: did you mean {proto}/{m.group(2)}:"
            f"{m.group(3)}? (zenoh endpoints are PROTOCOL/HOST:PORT; tcp:HOST:PORT is how "
            "--autopilot names a MAVLink link)"
        )
    return text


def _insert(conf: zenoh.Config, path: str, value: object) -> None:
    try:
        conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config {path}={value!r}: {zenoh_message(exc)}") from None


def make_config(profile: Profile) -> zenoh.Config:
    """The zenoh Config for ``profile``."""
    if profile.config_file:
        try:
            conf = zenoh.Config.from_file(profile.config_file)
        except (zenoh.ZError, OSError) as exc:
            what = zenoh_message(exc, locate=True) if isinstance(exc, zenoh.ZError) else exc
            raise ConfigError(f"cannot load zenoh config {profile.config_file}: {what}") from None
    else:
        conf = zenoh.Config()
        _insert(conf, "transport/link/tx/lease", profile.lease_ms)
        _insert(conf, "transport/link/tx/keep_alive", 4)
        _insert(conf, "timestamping/enabled", True)
        _insert(conf, "connect/retry", CONNECT_RETRY)
        _insert(conf, "scouting/multicast/enabled", profile.multicast and profile.mode != "client")
    _insert(conf, "mode", profile.mode)
    for given in (*profile.connect, *profile.listen):
        check_endpoint(given)
    if profile.connect:
        _insert(conf, "connect/endpoints", list(profile.connect))
    listen = profile.listen or (() if profile.config_file else profile.default_listen())
    if listen:
        _insert(conf, "listen/endpoints", list(listen))
    for path, value in creds_mod.zenoh_settings(profile.credentials).items():
        _insert(conf, path, value)
    for path, value in profile.extra.items():
        _insert(conf, path, value)
    _apply_fleet(conf, profile)
    _refuse_unprotected(conf, profile)
    return conf


def _apply_fleet(conf: zenoh.Config, profile: Profile) -> None:
    if json.loads(conf.get_json("namespace")) is not None:
        raise ConfigError(
            f"{profile.config_file or 'the zenoh config'} sets a namespace: "
            "choose the fleet with --fleet (env UAV_FLEET) instead"
        )
    if namespace := profile.namespace:
        _insert(conf, "namespace", namespace)


def _refuse_unprotected(conf: zenoh.Config, profile: Profile) -> None:
    """Credentials and no endpoint: zenoh would open an unauthenticated peer session on
    plain TCP with multicast (a missing UAV_CONNECT). Refuse it."""
    if profile.credentials.empty or profile.mode == "router" or profile.listen:
        return
    connect = json.loads(conf.get_json("connect/endpoints"))
    if isinstance(connect, dict):  # zenoh's per-mode form {"peer": [...], ...}
        connect = connect.get(profile.mode, [])
    if not connect:
        raise ConfigError(
            f"credentials given ({profile.credentials.describe()}) but no router to connect "
            f"to: set --connect or {ENV_CONNECT} (e.g. tls/ROUTER:7447); refusing to fall "
            "back to an unauthenticated peer session (plain TCP, multicast)"
        )


def open_session(profile: Profile) -> zenoh.Session:
    """Open a session for ``profile``; a failure is one :class:`ConfigError` line."""
    conf = make_config(profile)
    try:
        opened = zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ", ".join(profile.connect or profile.listen) or "the network"
        hint = ""
        if profile.mode == "client":
            hint = (
                f" (with {profile.credentials.describe()}; a secure router refuses a node "
                "without a certificate from its CA or with a wrong password)"
            )
        raise ConfigError(
            f"cannot open a zenoh {profile.mode} session on {where}: {zenoh_message(exc)}{hint}"
        ) from None
    _remember(opened, profile.fleet)
    return opened


_FLEETS: dict[str, str] = {}  # session zid -> fleet (a zenoh Session takes no attributes)


def _remember(opened: zenoh.Session, fleet: str) -> None:
    while len(_FLEETS) >= MAX_REMEMBERED_SESSIONS:
        _FLEETS.pop(next(iter(_FLEETS)))
    _FLEETS[str(opened.zid())] = fleet


def fleet_of(opened: zenoh.Session) -> str:
    """The fleet of a session opened by :func:`open_session` (``default`` for any other:
    a session opened without a namespace)."""
    return _FLEETS.get(str(opened.zid()), DEFAULT_FLEET)


def add_arguments(
    parser: argparse.ArgumentParser, *, router: bool = False, listen: bool = True
) -> None:
    """The session flags every ``uav`` command takes (``listen``: ``--listen`` too; a
    command whose own ``--listen`` means something else leaves it out)."""
    group = parser.add_argument_group("zenoh session")
    if not router:
        group.add_argument(
            "--mode", choices=("peer", "client"), help="default: client with --connect, else peer"
        )
    group.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"router or peer to connect to, e.g. tcp/192.168.1.10:7447 (env {ENV_CONNECT})",
    )
    default_listen = f" (default {DEFAULT_ROUTER_LISTEN})" if router else ""
    if listen:
        group.add_argument(
            "--listen",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help=f"endpoint to listen on{default_listen}",
        )
    if not router:  # a router serves every fleet
        group.add_argument(
            "--fleet",
            metavar="NAME",
            help=f"this process's fleet: its keys live in zenoh namespace fleet/NAME (env "
            f"{ENV_FLEET}; default {DEFAULT_FLEET!r}, no namespace, shared by everyone)",
        )
    group.add_argument("--zenoh-config", metavar="FILE", help="JSON5 zenoh config file")
    group.add_argument(
        "--no-multicast", action="store_true", help="disable multicast scouting (tests)"
    )
    group.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help=argparse.SUPPRESS)
    _add_credential_arguments(parser)


def _add_credential_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("credentials (a secure fabric; see `uav certs`)")
    group.add_argument(
        "--credentials",
        metavar="DIR",
        help=f"this node's directory from `uav certs issue` (env {creds_mod.ENV_CREDENTIALS})",
    )
    group.add_argument("--tls-ca", metavar="FILE", help="CA certificate to trust (PEM)")
    group.add_argument("--tls-cert", metavar="FILE", help="this node's certificate (PEM)")
    group.add_argument("--tls-key", metavar="FILE", help="this node's private key (PEM)")
    group.add_argument("--user", help="user name for zenoh user/password authentication")
    group.add_argument(
        "--password-file",
        metavar="FILE",
        help=f"file holding the password (or env {creds_mod.ENV_PASSWORD})",
    )
    group.add_argument(
        "--sign-key",
        metavar="FILE",
        help=f"sign commands with this secret (env {ENV_SIGN_KEY}; default: DIR/sign.key "
        "of --credentials)",
    )


def credentials_from_args(args: argparse.Namespace) -> Credentials:
    """The credentials the flags and the environment name (none: an open fabric)."""
    return creds_mod.combine(
        getattr(args, "credentials", None) or os.environ.get(creds_mod.ENV_CREDENTIALS),
        ca=getattr(args, "tls_ca", None),
        cert=getattr(args, "tls_cert", None),
        key=getattr(args, "tls_key", None),
        user=getattr(args, "user", None),
        password_file=getattr(args, "password_file", None),
        password=os.environ.get(creds_mod.ENV_PASSWORD),
    )


def fleet_from_args(args: argparse.Namespace) -> str | None:
    """The fleet ``--fleet`` or env ``UAV_FLEET`` names, validated (None: neither)."""
    fleet = getattr(args, "fleet", None) or os.environ.get(ENV_FLEET) or None
    return keys.validate_fleet(fleet) if fleet is not None else None


def credentials_dir(args: argparse.Namespace) -> Path | None:
    found = getattr(args, "credentials", None) or os.environ.get(creds_mod.ENV_CREDENTIALS)
    return Path(found) if found else None


def sign_key_path(args: argparse.Namespace) -> Path | None:
    """The signing secret the flags, the environment or the credentials name (or None)."""
    given = getattr(args, "sign_key", None) or os.environ.get(ENV_SIGN_KEY)
    if given:
        return Path(given)
    folder = credentials_dir(args)
    if folder is not None and (folder / creds_mod.SIGN_KEY_FILE).is_file():
        return folder / creds_mod.SIGN_KEY_FILE
    return None


def signer_from_args(
    args: argparse.Namespace, source: str, fleet: str | None = None
) -> signing.Signer | None:
    """A signer for ``source`` when a signing key is configured, else None (unsigned);
    it signs for ``fleet``, by default the one ``--fleet`` or ``UAV_FLEET`` names."""
    path = sign_key_path(args)
    if path is None:
        return None
    try:
        return signing.Signer(source, signing.read_key(path),
                              fleet or fleet_from_args(args) or DEFAULT_FLEET)  # fmt: skip
    except signing.SignatureError as exc:
        raise ConfigError(str(exc)) from None


def profile_from_args(args: argparse.Namespace, *, router: bool = False) -> Profile:
    connect = tuple(args.connect or [e for e in os.environ.get(ENV_CONNECT, "").split(",") if e])
    mode: Mode = "router" if router else (args.mode or ("client" if connect else "peer"))
    if mode == "client" and not connect:
        raise ConfigError("--mode client needs --connect tcp/HOST:PORT")
    if args.lease_ms < 100:
        raise ConfigError("--lease-ms must be at least 100")
    return Profile(
        mode=mode,
        connect=connect,
        listen=tuple(getattr(args, "listen", None) or ()),
        multicast=not args.no_multicast,
        config_file=args.zenoh_config,
        lease_ms=args.lease_ms,
        credentials=credentials_from_args(args),
        fleet=DEFAULT_FLEET if router else fleet_from_args(args) or DEFAULT_FLEET,
    )


def free_port() -> int:
    """A TCP port the OS says is free now on 127.0.0.1 (for a local router, tests, benches)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
