"""The `uav` command: finds its subcommands through the `uav.commands` entry points.

Each entry point names ``module`` (meaning ``module:add_parser``) or ``module:function``;
the function takes ``subparsers``,
adds one subparser and sets ``func`` (``args -> int``) as its default. An entry-point
name ``group.sub`` adds ``sub`` under the subcommand group ``group`` (``uav bench
vision``), so every package contributes its own commands without editing this file.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, entry_points, version
from typing import Any

from fabric.errors import FabricError

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def _groups(sub: Any, names: Sequence[str]) -> dict[str, Any]:
    groups: dict[str, Any] = {}
    for name in sorted({n.split(".", 1)[0] for n in names if "." in n}):
        parser = sub.add_parser(name, help=f"{name} commands")
        groups[name] = parser.add_subparsers(dest=f"{name}_command", required=True)
    return groups


def version_line() -> str:
    """``uav-fabric 0.1.0 (eclipse-zenoh 1.10.2, pymavlink 2.4.50, Python 3.11.7)``."""

    def of(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"

    deps = f"eclipse-zenoh {of('eclipse-zenoh')}, pymavlink {of('pymavlink')}"
    return f"uav-fabric {of('uav-fabric')} ({deps}, Python {sys.version.split()[0]})"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole ``uav`` parser; with ``only``, a subcommand (or group) name, just that one
    (when it exists): a command imports its own module, not every package's."""
    parser = argparse.ArgumentParser(
        prog="uav", description="uav-fabric: many UAVs and many vision agents over Eclipse Zenoh"
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    parser.add_argument("--version", action="version", version=version_line())
    sub = parser.add_subparsers(dest="command", required=True)
    found = {ep.name: ep.value for ep in entry_points(group="uav.commands")}
    mine = {n: v for n, v in found.items() if only is not None and n.split(".", 1)[0] == only}
    found = mine or found
    groups = _groups(sub, list(found))
    for name in sorted(found):
        module_name, _, attr = found[name].partition(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            logging.getLogger(__name__).debug("subcommand %s: %s not installed", name, module_name)
            continue
        getattr(module, attr or "add_parser")(groups[name.split(".", 1)[0]] if "." in name else sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(next((w for w in words if not w.startswith("-")), None))
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * args.verbose
    logging.basicConfig(level=max(level, logging.DEBUG), format=LOG_FORMAT, stream=sys.stderr)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except FabricError as exc:
        print(f"uav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
