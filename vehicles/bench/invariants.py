"""The invariants of a network test, read from a farm's journals after a fault.

- *Exactly one terminal ack*: every command the vision host issued (the commander's
  ``sent``) has its ``end``, a vehicle's terminal ack or the client's report that it
  expired unanswered; and no id got two different terminal acks on the wire (``raw``: the
  same ack sent again to a re-send is one).
- *Never executed twice*: the simulator's command log holds each command's (channel, pwm)
  at most once as a first transmission, and exactly once when the command was ``done``.
- *No reading lost*: every NDVI reading the ground station saw published (an agent
  publishes a reading only once it is committed) is in its Pi's database.
- *Telemetry back*: per vehicle, from the heal to the first position the ground station
  got after it (the end of the gap around the heal; 0 when it never stopped); and every
  vehicle's and standing agent's liveliness token seen online again.
- *No process died*: none exited without being told to, none printed a traceback.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vehicles import mavlink as mav
from vehicles.bench.farm import VEHICLES, Farm, wait_until
from vehicles.sim import journal

RECOVERY_LIMIT_S = 2.0  # telemetry flows again within this of the link's return


class Tail:
    """A journal read incrementally: each call parses only the lines added since."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.records: list[dict[str, Any]] = []
        self._offset = 0

    def read(self) -> list[dict[str, Any]]:
        try:
            with self.path.open("rb") as f:
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return self.records
        end = data.rfind(b"\n") + 1  # a line being written waits for the next call
        for line in data[:end].splitlines():
            try:
                self.records.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        self._offset += end
        return self.records


@dataclass
class Outcome:
    commands: int = 0
    statuses: Counter[str] = field(default_factory=Counter)  # terminal statuses
    unanswered: int = 0  # expired in the client, unanswered
    resent: int = 0  # commands sent more than once
    unresolved: list[str] = field(default_factory=list)
    double_terminal: list[str] = field(default_factory=list)
    executed_twice: list[str] = field(default_factory=list)
    done_unexecuted: list[str] = field(default_factory=list)
    readings: int = 0
    readings_lost: list[str] = field(default_factory=list)
    recovery_s: dict[str, float | None] = field(default_factory=dict)
    offline: list[str] = field(default_factory=list)  # tokens not back
    died: list[str] = field(default_factory=list)

    def violations(self) -> list[str]:
        """Each broken invariant, one sentence each (telemetry: not back at all)."""
        out = [f"no terminal ack: {c}" for c in self.unresolved]
        out += [f"two different terminal acks: {c}" for c in self.double_terminal]
        out += [f"executed twice: {c}" for c in self.executed_twice]
        out += [f"acked done, never executed: {c}" for c in self.done_unexecuted]
        out += [f"reading stored and published, missing: {r}" for r in self.readings_lost]
        out += [f"telemetry of {v} not back" for v, s in self.recovery_s.items() if s is None]
        out += [f"liveliness of {name} not back" for name in self.offline]
        return out + [f"process died: {d}" for d in self.died]

    @property
    def worst_recovery_s(self) -> float:
        return max((s for s in self.recovery_s.values() if s is not None), default=0.0)


class Journals:
    """A farm's journals, each read on from where the last call stopped."""

    def __init__(self, farm: Farm) -> None:
        self.farm = farm
        self._commander = Tail(farm.path("commander.jsonl"))
        self._ground = Tail(farm.path("ground.jsonl"))

    def commands(self, since: float, until: float) -> dict[tuple[str, str], dict[str, Any]]:
        """(vehicle, id) -> its sent record plus ``end`` and ``raw`` lists, for those sent
        in [since, until]."""
        out: dict[tuple[str, str], dict[str, Any]] = {}
        for rec in self._commander.read():
            key = (str(rec["v"]), str(rec["id"]))
            if rec["e"] == "sent" and since <= rec["at"] <= until:
                out[key] = {**rec, "end": [], "raw": set()}
            elif key in out and rec["e"] == "end":
                out[key]["end"].append(rec)
            elif key in out and rec["e"] == "raw":
                out[key]["raw"].add((rec["status"], rec["ack_at"]))
        return out

    def ground(self, kind: str) -> list[dict[str, Any]]:
        return [r for r in self._ground.read() if r["e"] == kind]

    def status(self, vehicle: str) -> dict[str, Any] | None:
        """The vehicle's latest status the ground station saw."""
        return next((r for r in reversed(self.ground("status")) if r["v"] == vehicle), None)

    def executions(self, vehicle: str) -> Counter[tuple[int, int]]:
        """(channel, pwm) -> how many times its DO_SET_SERVO was executed."""
        records = journal.read(self.farm.path(f"commands-{vehicle}.jsonl"))
        return Counter(
            (int(p[0]), int(p[1]))
            for (_, cmd, p) in journal.executions(records).elements()
            if cmd == mav.MavCmd.DO_SET_SERVO
        )

    def stored(self, vehicle: str) -> set[int]:
        path = self.farm.path(f"ndvi-{vehicle}.db")
        if not path.exists():
            return set()
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            rows = db.execute("SELECT seq FROM readings WHERE vehicle = ?", (vehicle,))
            return {int(r[0]) for r in rows}


def settle(farm: Farm, since: float, until: float, timeout_s: float) -> bool:
    """Wait until every command sent in [since, until] has its terminal ack (or expiry)."""
    journals = Journals(farm)
    return wait_until(
        lambda: all(c["end"] for c in journals.commands(since, until).values()), timeout_s, 0.5
    )


def telemetry_back(farm: Farm, heal_at: float, timeout_s: float) -> bool:
    """Wait until the ground station sees every vehicle's position after ``heal_at``."""
    journals = Journals(farm)

    def back() -> bool:
        seen = {r["v"] for r in journals.ground("seen") if r["at"] >= heal_at}
        return seen >= set(VEHICLES)

    return wait_until(back, timeout_s, 0.25)


def standing(journals: Journals) -> list[str]:
    """The vehicles and standing agents (NDVI, the vision host's) whose liveliness the
    ground station last saw go (a mission agent comes and goes with its missions)."""
    last: dict[str, bool] = {}
    for r in journals.ground("alive"):
        last[r["name"]] = r["online"]
    wanted = [*VEHICLES, *(f"ndvi-{v}" for v in VEHICLES), "vision"]
    return [name for name in wanted if not last.get(name, False)]


def liveliness_back(farm: Farm, timeout_s: float) -> bool:
    journals = Journals(farm)
    return wait_until(lambda: not standing(journals), timeout_s, 0.25)


def recovery(journals: Journals, heal_at: float) -> dict[str, float | None]:
    """Per vehicle: seconds from ``heal_at`` to its first position after it (None: none)."""
    gaps = journals.ground("gap")
    seen = journals.ground("seen")
    out: dict[str, float | None] = {}
    for vid in VEHICLES:
        around = [g["end"] - heal_at for g in gaps if g["v"] == vid and g["start"] <= heal_at
                  <= g["end"]]  # fmt: skip
        if around:
            out[vid] = round(max(around), 3)
        elif any(s["v"] == vid and s["at"] >= heal_at for s in seen):
            out[vid] = 0.0
        else:
            out[vid] = None
    return out


def check(farm: Farm, since: float, until: float | None = None,
          heal_at: float | None = None) -> Outcome:  # fmt: skip
    """The invariants over the commands sent in [since, until] (now by default), readings
    and processes so far, and the telemetry's recovery after ``heal_at``."""
    journals = Journals(farm)
    out = Outcome()
    commands = journals.commands(since, until if until is not None else time.time())
    executed = {vid: journals.executions(vid) for vid in VEHICLES}
    for (vid, cid), rec in sorted(commands.items()):
        out.commands += 1
        name = f"vehicle {vid} {cid} (channel {rec['ch']}, pwm {rec['pwm']})"
        runs = executed[vid][(rec["ch"], rec["pwm"])]
        if not rec["end"]:
            out.unresolved.append(name)
        else:
            end = rec["end"][0]
            out.statuses[end["status"]] += 1
            out.unanswered += bool(end["local"])
            out.resent += end["sends"] > 1
            if end["status"] == "done" and runs == 0:
                out.done_unexecuted.append(name)
        if len({status for status, _ in rec["raw"]}) > 1 or len(rec["end"]) > 1:
            out.double_terminal.append(f"{name}: {sorted(rec['raw'])}")
        if runs > 1:
            out.executed_twice.append(f"{name}: {runs} times")
    for vid in VEHICLES:
        published = {r["seq"] for r in journals.ground("reading") if r["v"] == vid}
        out.readings += len(published)
        stored = journals.stored(vid)
        out.readings_lost += [f"vehicle {vid} seq {s}" for s in sorted(published - stored)]
    if heal_at is not None:
        out.recovery_s = recovery(journals, heal_at)
        out.offline = standing(journals)
    out.died = farm.died()
    return out
