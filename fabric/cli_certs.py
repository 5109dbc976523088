"""`uav certs init|issue|ls|remove|acl|mavlink-key`: the fleet CA, node certificates,
router rules, and MAVLink 2 signing secrets."""

from __future__ import annotations

import argparse
import getpass
import hashlib
import os
import sys
from pathlib import Path
from typing import Any

from fabric import acl, certs, credentials, signing
from fabric.authority import DEFAULT_AGENT_COMMANDS, DEFAULT_LISTEN, Authority
from fabric.errors import FabricError
from fabric.keys import DEFAULT_FLEET

ENV_DIR = "UAV_CERTS_DIR"


def _csv(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "certs", help="make the fleet CA and node certificates, and the router's access rules"
    )
    parser.add_argument(
        "--dir",
        default=os.environ.get(ENV_DIR, "certs"),
        help=f"authority directory (env {ENV_DIR}; default ./certs)",
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint in secure.json5 (default {DEFAULT_LISTEN[0]})",
    )
    verbs = parser.add_subparsers(dest="certs_command", required=True)
    _add_init(verbs)
    _add_issue(verbs)
    verbs.add_parser("ls", help="list the nodes and their certificates' expiry")
    remove = verbs.add_parser("remove", help="forget a node: the router will deny it all")
    remove.add_argument("name")
    verbs.add_parser("acl", help="rewrite secure.json5 from nodes.json")
    key = verbs.add_parser(
        "mavlink-key",
        help="a new MAVLink 2 signing secret for `uav vehicle|sim --mavlink-key` (32 bytes, hex)",
    )
    key.add_argument("out", metavar="OUT", help="file to write (refused if it exists)")
    key.add_argument(
        "--from-passphrase",
        action="store_true",
        help="the key of a passphrase read from stdin: SHA-256 of it, as MAVProxy's "
        "`signing key PHRASE` and other ground stations make theirs",
    )
    parser.set_defaults(func=run)


def _add_init(verbs: Any) -> None:
    init = verbs.add_parser("init", help="create the CA and the router's certificate")
    init.add_argument("--router", default="router", help="the router's name (CN)")
    init.add_argument(
        "--san",
        action="append",
        default=[],
        metavar="HOST",
        help="a name or address clients dial the router by (repeatable)",
    )
    init.add_argument("--days", type=int, default=certs.DEFAULT_CA_DAYS, help="CA lifetime")
    init.add_argument(
        "--fleet",
        default=DEFAULT_FLEET,
        help="the fleet these nodes run in (their `--fleet`): the rules' keys are in its "
        f"namespace (default {DEFAULT_FLEET!r}, none)",
    )
    init.add_argument(
        "--logins",
        action="store_true",
        help="every node also logs in with user/password (a second factor beside TLS)",
    )


def _add_issue(verbs: Any) -> None:
    issue = verbs.add_parser("issue", help="a certificate for one node, and its access rules")
    issue.add_argument("name", help="the node's identity (certificate CN), e.g. vehicle-1")
    issue.add_argument("--role", required=True, choices=acl.ROLES)
    issue.add_argument(
        "--vehicle", default="", help="role vehicle: its id (default: NAME without 'vehicle-')"
    )
    issue.add_argument(
        "--agent", default="", help="role agent/operator: its source name (default NAME)"
    )
    issue.add_argument(
        "--kind",
        default="",
        help="role agent: its products go to uav/<v>/data/KIND/* (default: NAME without "
        "a trailing -<number>)",
    )
    issue.add_argument(
        "--vehicles",
        type=_csv,
        default=["*"],
        help="role agent: vehicles it may command, e.g. 1,2 (default all)",
    )
    issue.add_argument(
        "--commands",
        type=_csv,
        default=None,
        help=f"role agent: commands it may send (default {','.join(DEFAULT_AGENT_COMMANDS)})",
    )
    issue.add_argument(
        "--san",
        action="append",
        default=[],
        metavar="HOST",
        help="extra subjectAltName (a router's host names)",
    )
    issue.add_argument("--days", type=int, default=certs.DEFAULT_NODE_DAYS, help="lifetime")


def run(args: argparse.Namespace) -> int:
    authority = Authority(args.dir)
    listen = tuple(args.listen or DEFAULT_LISTEN)
    verb = args.certs_command
    if verb == "mavlink-key":
        return _mavlink_key(Path(args.out), _passphrase() if args.from_passphrase else None)
    if verb == "init":
        node = authority.init(router=args.router, sans=args.san, days=args.days, listen=listen,
                              logins=args.logins, fleet=args.fleet)  # fmt: skip
        print(f"CA: {authority.dir / certs.CA_CERT} (keep {certs.CA_KEY} on this machine only)")
        if args.fleet != DEFAULT_FLEET:
            print(f"fleet {args.fleet}: run every node with --fleet {args.fleet} (or UAV_FLEET)")
        _report(authority, node)
    elif verb == "issue":
        _report(
            authority,
            authority.issue(
                args.name,
                args.role,
                vehicle=args.vehicle,
                agent=args.agent,
                kind=args.kind,
                vehicles=args.vehicles,
                commands=args.commands,
                sans=args.san,
                validity=certs.Validity.days(args.days),
                listen=listen,
            ),
        )
        print(f"restart the router to load the new rules in {authority.config_path}")
    elif verb == "ls":
        _list(authority)
    elif verb == "remove":
        authority.remove(args.name, listen=listen)
        print(f"removed {args.name}; restart the router to apply {authority.config_path}")
    elif verb == "acl":
        print(f"wrote {authority.render(listen=listen)}")
    else:  # pragma: no cover - argparse restricts the choices
        raise FabricError(f"unknown certs command {verb}")
    return 0


def _passphrase() -> str:
    if sys.stdin.isatty():
        return getpass.getpass("MAVLink signing passphrase: ")
    return sys.stdin.readline().rstrip("\r\n")


def _mavlink_key(out: Path, passphrase: str | None = None) -> int:
    """Write a fresh secret (or a passphrase's) to ``out``, owner-only; an existing file is
    kept: rekeying a fleet is a decision, not a side effect."""
    if out.exists():
        raise FabricError(f"{out} exists: remove it first to make a new MAVLink key")
    if (passphrase is not None and not passphrase.isascii()) or passphrase == "":
        raise FabricError("the passphrase must be non-empty ASCII (as ground stations take it)")
    key = signing.new_key() if passphrase is None else hashlib.sha256(passphrase.encode()).digest()
    try:
        signing.write_key(out, key)
    except OSError as exc:
        raise FabricError(f"cannot write {out}: {exc.strerror}") from None
    print(f"MAVLink signing key: {out} (give it to `uav vehicle --mavlink-key` and the GCS)")
    return 0


def _report(authority: Authority, node: acl.Node) -> None:
    where = authority.node_dir(node.name)
    login = " + login" if node.password else ""
    print(f"{node.role} {node.name}: certificate{login} in {where}")
    if node.role == "router":
        print(f"  uav router --zenoh-config {authority.config_path} --credentials {where}")
    else:
        print(
            f"  copy {where} to the node, then: uav ... --credentials {where.name}/"
            f" --connect tls/ROUTER:7447"
        )
    if node.role == "agent":
        print(
            f"  may send: {', '.join(node.commands) or 'no commands'} "
            f"to vehicles {', '.join(node.vehicles)}"
        )


def _list(authority: Authority) -> None:
    nodes = authority.nodes()
    if not nodes:
        print(f"no nodes in {authority.dir}")
        return
    for node in nodes:
        cert = authority.node_dir(node.name) / credentials.CERT_FILE
        until = certs.expiry(cert).date().isoformat() if cert.exists() else "missing"
        what = {
            "vehicle": f"vehicle {node.vehicle}",
            "agent": f"{node.source} -> {','.join(node.vehicles)}: {','.join(node.commands)}",
        }.get(node.role, node.source if node.role == "operator" else "")
        login = " +login" if node.password else ""
        print(f"{node.name:<16} {node.role:<9} until {until}{login}  {what}")
