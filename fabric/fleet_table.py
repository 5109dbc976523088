"""The fleet as a table: samples in, rows and text out (the model behind `uav top`).

Theory of operation. :class:`FleetTable` is fed what the fabric carries (presence,
telemetry, commands, acks and agents' states), each with ``now``, and keeps per vehicle
and per agent only the latest of each: its memory is bounded by the number of vehicles
and agents, whatever the traffic. Commands per second are counted in one-second buckets
over ``window_s``. :meth:`FleetTable.vehicle_rows` and :meth:`FleetTable.agent_rows` say
what a table shows at ``now`` (ages, staleness); :func:`render` lays them out as text lines
for a terminal of a given width, sorted by one of :data:`VEHICLE_COLUMNS`. It does no IO
and reads no clock: `uav top` (``fabric/cli_top.py``) is its shell.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fabric.keys import ALL
from fabric.messages import (
    Ack,
    AgentStatus,
    Battery,
    Gps,
    Position,
    Status,
    Telemetry,
    Velocity,
    printable,
)

STALE_S = 3.0  # no telemetry for this long: the vehicle's row says so
GPS_FIX = {0: "none", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK"}


@dataclass
class _Vehicle:
    online: bool = False
    mode: str = ""
    armed: bool | None = None
    link: str = ""
    controller: str = ""
    alt_m: float | None = None
    speed_m_s: float | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    fix: int | None = None
    satellites: int = 0
    heard_at: float | None = None
    last_ack: Ack | None = None
    last_ack_at: float = 0.0
    buckets: deque[list[int]] = field(default_factory=lambda: deque(maxlen=16))


@dataclass
class _Agent:
    online: bool = False
    status: AgentStatus | None = None
    at: float = 0.0


@dataclass(frozen=True)
class VehicleRow:
    vehicle: str
    online: bool
    mode: str
    armed: bool | None
    alt_m: float | None
    speed_m_s: float | None
    battery_pct: float | None
    battery_v: float | None
    gps: str
    link: str  # ok | lost | stale | offline | "" (nothing heard yet)
    controller: str
    commands_per_s: float
    last_ack: str  # "done rtl 3s ago"


@dataclass(frozen=True)
class AgentRow:
    agent: str
    online: bool
    vehicle: str
    state: str
    detail: str
    age_s: float | None


class FleetTable:
    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self.vehicles: dict[str, _Vehicle] = {}
        self.agents: dict[str, _Agent] = {}

    def _vehicle(self, vehicle: str) -> _Vehicle:
        return self.vehicles.setdefault(vehicle, _Vehicle())

    def on_presence(self, kind: str, name: str, online: bool, _now: float) -> None:
        if kind == "vehicle":
            self._vehicle(name).online = online
        elif kind == "agent":
            self.agents.setdefault(name, _Agent()).online = online

    def on_telemetry(self, vehicle: str, _topic: str, sample: Telemetry, now: float) -> None:
        v = self._vehicle(vehicle)
        v.heard_at = now
        if isinstance(sample, Status):
            v.mode, v.armed, v.link, v.controller = (sample.mode, sample.armed, sample.link,
                                                     sample.controller)  # fmt: skip
        elif isinstance(sample, Position):
            v.alt_m = sample.alt_rel_m
        elif isinstance(sample, Velocity):
            v.speed_m_s = sample.ground_speed_m_s
        elif isinstance(sample, Battery):
            v.battery_pct = sample.remaining_pct if sample.remaining_pct >= 0 else None
            v.battery_v = sample.voltage_v
        elif isinstance(sample, Gps):
            v.fix, v.satellites = sample.fix_type, sample.satellites

    def on_command(self, vehicle: str, now: float) -> None:
        """A command seen on ``uav/<vehicle>/cmd/*`` (``'*'``: a fleet put, one each)."""
        second = int(now)
        for v in self.vehicles.values() if vehicle == ALL else [self._vehicle(vehicle)]:
            if v.buckets and v.buckets[-1][0] == second:
                v.buckets[-1][1] += 1
            else:
                v.buckets.append([second, 1])

    def on_ack(self, vehicle: str, ack: Ack, now: float) -> None:
        v = self._vehicle(vehicle)
        v.last_ack, v.last_ack_at = ack, now

    def on_agent_state(self, status: AgentStatus, now: float) -> None:
        agent = self.agents.setdefault(status.agent, _Agent())
        agent.status, agent.at = status, now

    def commands_per_s(self, vehicle: str, now: float) -> float:
        v = self.vehicles.get(vehicle)
        if v is None:
            return 0.0
        since = int(now) - self.window_s
        return sum(n for second, n in v.buckets if second > since) / self.window_s

    def vehicle_rows(self, now: float) -> list[VehicleRow]:
        """One row per vehicle seen, by id."""
        return [self._row(vid, v, now) for vid, v in sorted(self.vehicles.items())]

    def _row(self, vid: str, v: _Vehicle, now: float) -> VehicleRow:
        stale = v.heard_at is None or now - v.heard_at > STALE_S
        link = "offline" if not v.online else ("stale" if stale and v.heard_at else v.link)
        ack = ""
        if v.last_ack is not None:
            ago = max(now - v.last_ack_at, 0.0)
            ack = f"{v.last_ack.status} {printable(v.last_ack.command, 24)} {ago:.0f}s ago"
        gps = "" if v.fix is None else f"{GPS_FIX.get(v.fix, str(v.fix))} {v.satellites}"
        return VehicleRow(
            vehicle=vid, online=v.online, mode=printable(v.mode, 16), armed=v.armed,
            alt_m=v.alt_m, speed_m_s=v.speed_m_s, battery_pct=v.battery_pct,
            battery_v=v.battery_v, gps=gps, link=link, controller=printable(v.controller, 32),
            commands_per_s=self.commands_per_s(vid, now), last_ack=ack,
        )  # fmt: skip

    def agent_rows(self, now: float) -> list[AgentRow]:
        rows = []
        for name, a in sorted(self.agents.items()):
            st = a.status
            rows.append(AgentRow(
                agent=name, online=a.online, vehicle=st.vehicle if st else "",
                state=printable(st.state, 32) if st else "",
                detail=printable(st.detail, 80) if st else "",
                age_s=max(now - a.at, 0.0) if st else None,
            ))  # fmt: skip
        return rows


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _battery(row: VehicleRow) -> str:
    if row.battery_pct is not None:
        return f"{row.battery_pct:.0f}%"
    return _num(row.battery_v, ".1f") + "V" if row.battery_v else "-"


def _armed(row: VehicleRow) -> str:
    return "-" if row.armed is None else ("ARMED" if row.armed else "disarmed")


def _sort_number(value: float | None) -> tuple[int, float]:
    return (1, 0.0) if value is None else (0, value)


@dataclass(frozen=True)
class Column:
    name: str  # for --sort
    title: str
    width: int
    text: Callable[[VehicleRow], str]
    key: Callable[[VehicleRow], Any]
    right: bool = False  # numbers align right


def _vid_key(row: VehicleRow) -> tuple[int, int, str]:
    return (0, int(row.vehicle), "") if row.vehicle.isdigit() else (1, 0, row.vehicle)


VEHICLE_COLUMNS: tuple[Column, ...] = (
    Column("id", "ID", 6, lambda r: r.vehicle, _vid_key),
    Column("mode", "MODE", 10, lambda r: r.mode or "-", lambda r: r.mode),
    Column("armed", "ARMED", 8, _armed, lambda r: (r.armed is None, not r.armed)),
    Column("alt", "ALT m", 7, lambda r: _num(r.alt_m, ".1f"),
           lambda r: _sort_number(r.alt_m), right=True),
    Column("speed", "GS m/s", 7, lambda r: _num(r.speed_m_s, ".1f"),
           lambda r: _sort_number(r.speed_m_s), right=True),
    Column("battery", "BATT", 6, _battery, lambda r: _sort_number(r.battery_pct), right=True),
    Column("gps", "GPS", 9, lambda r: r.gps or "-", lambda r: r.gps),
    Column("link", "LINK", 7, lambda r: r.link or "-", lambda r: r.link),
    Column("controller", "CONTROLLER", 12, lambda r: r.controller or "-",
           lambda r: r.controller),
    Column("rate", "CMD/s", 6, lambda r: f"{r.commands_per_s:.1f}",
           lambda r: r.commands_per_s, right=True),
    Column("ack", "LAST ACK", 24, lambda r: r.last_ack or "-", lambda r: r.last_ack),
)  # fmt: skip


def sorted_rows(rows: list[VehicleRow], column: int, reverse: bool) -> list[VehicleRow]:
    """``rows`` by ``VEHICLE_COLUMNS[column]`` (ties by id)."""
    col = VEHICLE_COLUMNS[column % len(VEHICLE_COLUMNS)]
    by_id = sorted(rows, key=_vid_key)
    return sorted(by_id, key=col.key, reverse=reverse)


def _cells(texts: list[str], widths: list[int], right: list[bool]) -> str:
    return " ".join(
        (t[:w].rjust(w) if r else t[:w].ljust(w))
        for t, w, r in zip(texts, widths, right, strict=True)
    ).rstrip()


def render(table: FleetTable, now: float, *, width: int = 120, column: int = 0,
           reverse: bool = False, title: str = "") -> list[str]:  # fmt: skip
    """The table as text lines at most ``width`` wide: a title, the vehicles sorted by
    ``column`` (its title marked ``*``), then the agents."""
    column %= len(VEHICLE_COLUMNS)
    vehicles, agents = table.vehicle_rows(now), table.agent_rows(now)
    cols = VEHICLE_COLUMNS
    titles = [c.title + ("*" if i == column else "") for i, c in enumerate(cols)]
    widths = [max(c.width, len(t)) for c, t in zip(cols, titles, strict=True)]
    right = [c.right for c in cols]
    online = sum(r.online for r in vehicles)
    order = "descending" if reverse else "ascending"
    head = (f"{title}{online}/{len(vehicles)} vehicles online, {len(agents)} agents, "
            f"sorted by {cols[column].name} ({order})")  # fmt: skip
    lines = [head, "", _cells(titles, widths, right)]
    for row in sorted_rows(vehicles, column, reverse):
        lines.append(_cells([c.text(row) for c in cols], widths, right))
    if agents:
        aw, ar = [16, 8, 7, 20, 40], [False] * 5
        lines += ["", _cells(["AGENT", "ONLINE", "VEHICLE", "STATE", "DETAIL"], aw, ar)]
        for a in agents:
            cells = [a.agent, "yes" if a.online else "no", a.vehicle or "-", a.state or "-",
                     a.detail]  # fmt: skip
            lines.append(_cells(cells, aw, ar))
    return [line[:width] for line in lines]
