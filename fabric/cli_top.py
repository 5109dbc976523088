"""`uav top`: the fleet live in a terminal, redrawn at 2 Hz, sortable; `q` quits.

One row per vehicle (mode, armed, altitude, ground speed, battery, GPS, link, the source
holding motion control, commands per second, the last ack) and one per agent (online,
its state). Keys: ``<`` ``>`` (or the arrows) choose the sort column, ``1``-``9`` and
``0`` pick one, ``r`` reverses, ``q`` quits. ``--once`` prints the table once, after
``--wait`` seconds of listening, for a script or a pipe. The table is
:mod:`fabric.fleet_table`; this module is its shell: zenoh's callbacks feed the table
under a lock and return, the main thread draws with curses.
"""

from __future__ import annotations

import argparse
import contextlib
import curses
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fabric import discovery, keys, messages, session
from fabric.client import Client
from fabric.errors import DecodeError, FabricError
from fabric.fleet_table import VEHICLE_COLUMNS, FleetTable, render
from fabric.messages import Ack, AgentStatus, Telemetry

REFRESH_S = 0.5  # 2 Hz
KEY_POLL_MS = 100


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "top", help="the fleet live in the terminal: vehicles and agents, sortable; q quits"
    )
    names = ", ".join(c.name for c in VEHICLE_COLUMNS)
    parser.add_argument("--sort", default="id", help=f"first sort column: {names}")
    parser.add_argument("--reverse", action="store_true", help="sort descending")
    parser.add_argument("--once", action="store_true", help="print the table once and exit")
    parser.add_argument("--wait", type=float, default=2.0, help="with --once: listen so long, s")
    session.add_arguments(parser)
    parser.set_defaults(func=run)


def sort_column(name: str) -> int:
    """The index in :data:`VEHICLE_COLUMNS` of the column called ``name``."""
    for i, col in enumerate(VEHICLE_COLUMNS):
        if col.name == name.lower():
            return i
    names = ", ".join(c.name for c in VEHICLE_COLUMNS)
    raise FabricError(f"unknown sort column {name!r}: one of {names}")


class Feed:
    """The fabric into a :class:`FleetTable`, under ``lock`` (zenoh's threads)."""

    def __init__(self, zs: zenoh.Session, table: FleetTable) -> None:
        self.table = table
        self.lock = threading.Lock()
        self.client = Client(zs, "top")
        self.client.subscribe_telemetry(keys.ALL, keys.ALL, self._telemetry)
        self._subs = [
            zs.declare_subscriber(keys.ack(keys.ALL, keys.ALL), self._ack),
            zs.declare_subscriber(keys.cmd(keys.ALL, keys.ALL), self._command),
            zs.declare_subscriber(keys.data(keys.ALL, keys.ALL, "state"), self._agent_state),
        ]
        self.directory = discovery.Directory(zs, self._presence)

    def _locked(self, update: Callable[[], None]) -> None:
        with self.lock:
            update()

    def _presence(self, kind: str, name: str, online: bool) -> None:
        self._locked(lambda: self.table.on_presence(kind, name, online, time.monotonic()))

    def _telemetry(self, vehicle: str, topic: str, sample: Telemetry) -> None:
        self._locked(lambda: self.table.on_telemetry(vehicle, topic, sample, time.monotonic()))

    def _ack(self, sample: zenoh.Sample) -> None:
        try:
            vehicle = keys.parse(str(sample.key_expr)).vehicle
            ack = messages.decode(sample.payload.to_bytes(), Ack)
        except FabricError:
            return  # not an ack: nothing to show
        self._locked(lambda: self.table.on_ack(vehicle, ack, time.monotonic()))

    def _command(self, sample: zenoh.Sample) -> None:
        try:
            vehicle, _name = keys.command_target(str(sample.key_expr))
        except FabricError:
            return
        self._locked(lambda: self.table.on_command(vehicle, time.monotonic()))

    def _agent_state(self, sample: zenoh.Sample) -> None:
        try:
            status = messages.decode(sample.payload.to_bytes(), AgentStatus)
            keys.validate_id(status.agent, "agent name")
        except (DecodeError, FabricError):
            return
        self._locked(lambda: self.table.on_agent_state(status, time.monotonic()))

    def lines(self, width: int, column: int, reverse: bool, title: str) -> list[str]:
        with self.lock:
            return render(self.table, time.monotonic(), width=width, column=column,
                          reverse=reverse, title=title)  # fmt: skip

    def close(self) -> None:
        self.directory.close()
        for sub in self._subs:
            sub.undeclare()
        self.client.close()


def run(args: argparse.Namespace) -> int:
    column = sort_column(args.sort)
    if not args.once and not (sys.stdout.isatty() and sys.stdin.isatty()):
        raise FabricError("uav top draws on a terminal: run it in one, or use --once")
    profile = session.profile_from_args(args)
    with session.open_session(profile) as zs:
        feed = Feed(zs, FleetTable())
        try:
            title = f"uav top - fleet {profile.fleet} - "
            if args.once:
                threading.Event().wait(max(args.wait, 0.0))  # listen, then print
                print("\n".join(feed.lines(200, column, args.reverse, title)), flush=True)
                return 0
            curses.use_env(False)  # the terminal's own size, not a stale LINES/COLUMNS
            curses.wrapper(_screen, feed, column, args.reverse, title)
        finally:
            feed.close()
    return 0


def _key_action(key: int, column: int, reverse: bool) -> tuple[int, bool] | None:
    """The sort after ``key`` (None: quit)."""
    count = len(VEHICLE_COLUMNS)
    if key in (ord("q"), ord("Q"), 27):
        return None
    if key in (ord(">"), ord("."), curses.KEY_RIGHT):
        column = (column + 1) % count
    elif key in (ord("<"), ord(","), curses.KEY_LEFT):
        column = (column - 1) % count
    elif key in (ord("r"), ord("R")):
        reverse = not reverse
    elif ord("0") <= key <= ord("9"):
        digit = key - ord("0")
        column = (digit - 1) % 10 if digit else 9
        column = min(column, count - 1)
    return column, reverse


def _size(stdscr: Any) -> tuple[int, int]:
    """The terminal's size now: a resize whose signal curses missed is taken up here."""
    height, width = stdscr.getmaxyx()
    try:
        real = os.get_terminal_size(sys.stdout.fileno())
    except OSError:
        return height, width
    if (real.lines, real.columns) != (height, width):
        curses.resizeterm(real.lines, real.columns)
        height, width = real.lines, real.columns
    return height, width


def _screen(stdscr: Any, feed: Feed, column: int, reverse: bool, title: str) -> None:
    curses.curs_set(0)
    stdscr.timeout(KEY_POLL_MS)
    keys_help = "  [< > sort, r reverse, q quit]"
    drawn_at = 0.0
    while True:
        key = stdscr.getch()
        if key != -1:
            action = _key_action(key, column, reverse)
            if action is None:
                return
            column, reverse = action
            drawn_at = 0.0
        if time.monotonic() - drawn_at < REFRESH_S and key != curses.KEY_RESIZE:
            continue
        drawn_at = time.monotonic()
        height, width = _size(stdscr)
        lines = feed.lines(max(width - 1, 10), column, reverse, title)
        lines[0] = (lines[0] + keys_help)[: max(width - 1, 10)]
        stdscr.erase()
        for y, line in enumerate(lines[: max(height - 1, 1)]):
            with contextlib.suppress(curses.error):  # a terminal too small to hold it
                stdscr.addstr(y, 0, line[: max(width - 1, 0)])
        stdscr.refresh()
