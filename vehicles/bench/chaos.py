"""`uav bench chaos`: random faults for N minutes on a fleet flying circle missions.

The farm of :mod:`vehicles.bench.farm` (hosts in Linux network namespaces: root only):
ground and field routers meshed, two Pis each with an autopilot, a vehicle agent, a circle
agent and an NDVI agent, Pi 2 on a radio relay, and a vision host commanding both
vehicles. Faults are drawn from :data:`vehicles.bench.faults.FAULTS` (``--faults``; seeded
by ``--seed``), with a quiet spell of 2 to 8 s after each; after every fault the
invariants of :mod:`vehicles.bench.invariants` are checked over its window, and at the end
over the whole run (every command from the start). The tables: each fault with its
commands, re-sends, outcomes and telemetry's recovery; then faults injected, commands
sent, exactly-once violations, readings lost, worst recovery. Exit 1 when an invariant was
broken (the farm's journals are then kept, and named).
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fabric.errors import ConfigError

SETTLE_S = 45.0  # a command's TTL, its re-sends, a loaded machine
LONG_FAULT_S = 75.0  # the 60 s link down needs this much of the run left


@dataclass
class Row:
    fault: str
    detail: str
    commands: int
    resent: int
    statuses: dict[str, int]
    recovery_s: float | None  # the worst vehicle's (None: not back)
    violations: list[str]


@dataclass
class Report:
    seconds: float
    rows: list[Row] = field(default_factory=list)
    total: Any = None  # the invariants over the whole run (an Outcome)
    missions: Counter[int] = field(default_factory=Counter)  # mission agents' exit codes
    keeper_errors: list[str] = field(default_factory=list)

    def violations(self) -> list[str]:
        seen = [v for row in self.rows for v in row.violations]
        seen += self.total.violations() if self.total is not None else []
        return sorted(set(seen)) + self.keeper_errors

    def worst_recovery_s(self) -> float:
        return max((r.recovery_s for r in self.rows if r.recovery_s is not None), default=0.0)


def run_chaos(farm: Any, seconds: float, rng: random.Random, names: list[str],
              log: Callable[[str], None] = print) -> Report:  # fmt: skip
    """Faults on ``farm`` for ``seconds``, each checked, then the whole run."""
    from vehicles.bench.faults import FAULTS  # noqa: PLC0415
    from vehicles.bench.invariants import (  # noqa: PLC0415
        check,
        liveliness_back,
        settle,
        telemetry_back,
    )

    report = Report(seconds)
    start, deadline = time.time(), time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        name = rng.choice(names)
        if name == "link-60s" and left < LONG_FAULT_S:
            name = rng.choice([n for n in names if n != "link-60s"] or ["link-2s"])
        since = time.time()
        fault = FAULTS[name](farm, rng)
        settle(farm, since, fault.ended, SETTLE_S)
        telemetry_back(farm, fault.healed, 30.0)
        liveliness_back(farm, 30.0)
        out = check(farm, since, fault.ended, fault.healed)
        back = [s for s in out.recovery_s.values() if s is not None]
        worst = None if len(back) < len(out.recovery_s) else max(back, default=0.0)
        row = Row(name, fault.detail, out.commands, out.resent, dict(out.statuses), worst,
                  out.violations())  # fmt: skip
        report.rows.append(row)
        log(f"{len(report.rows):3d} {name:13s} {fault.detail}: {out.commands} commands, "
            f"telemetry back in {row.recovery_s} s, {len(row.violations)} violations")  # fmt: skip
        time.sleep(min(rng.uniform(2.0, 8.0), max(0.0, deadline - time.monotonic())))
    settle(farm, start, time.time(), SETTLE_S)
    report.total = check(farm, start, time.time())
    return report


def add_parser(sub: Any) -> None:
    from vehicles.bench.faults import FAULTS  # noqa: PLC0415

    p: argparse.ArgumentParser = sub.add_parser(
        "chaos", help="random network faults on a farm in network namespaces, invariants checked",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--minutes", type=float, default=10.0, help="how long (10)")
    p.add_argument("--seed", type=int, default=0, help="of the faults' draw and lengths")
    p.add_argument("--faults", type=lambda t: t.split(","), default=list(FAULTS),
                   help=f"which, comma-separated (default all: {','.join(FAULTS)})")  # fmt: skip
    p.add_argument("--out", type=Path, help="keep the farm's journals and logs here")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vehicles.bench import netns  # noqa: PLC0415
    from vehicles.bench.farm import Farm, FarmSpec  # noqa: PLC0415
    from vehicles.bench.faults import FAULTS  # noqa: PLC0415
    from vehicles.bench.missions import KeeperThread  # noqa: PLC0415

    if args.minutes <= 0:
        raise ConfigError("--minutes must be positive")
    if unknown := [n for n in args.faults if n not in FAULTS]:
        raise ConfigError(f"unknown fault {unknown[0]!r}; known: {', '.join(FAULTS)}")
    if reason := netns.available():
        raise ConfigError(f"uav bench chaos needs network namespaces: {reason}")
    netns.sweep()
    workdir = args.out or Path(tempfile.mkdtemp(prefix="uav-chaos-"))
    farm = Farm(FarmSpec(seed=args.seed), workdir).start()
    keeper = KeeperThread(farm)
    keeper.start()
    progress = (lambda _: None) if args.json else (lambda s: print(s, file=sys.stderr, flush=True))
    try:
        report = run_chaos(farm, args.minutes * 60.0, random.Random(args.seed), args.faults,
                           progress)  # fmt: skip
    finally:
        keeper.close()
        farm.stop()
    report.missions, report.keeper_errors = keeper.keeper.ended, keeper.errors
    _print(report, args)
    broken = report.violations()
    if broken:
        print(f"uav bench chaos: {len(broken)} invariant violations; journals in {workdir}",
              file=sys.stderr)  # fmt: skip
    elif args.out is None:
        shutil.rmtree(workdir, ignore_errors=True)
    return 1 if broken else 0


def summary(report: Report) -> dict[str, Any]:
    from vehicles.bench.invariants import RECOVERY_LIMIT_S  # noqa: PLC0415

    total = report.total
    kinds = Counter(r.fault for r in report.rows)
    return {
        "minutes": round(report.seconds / 60.0, 2), "faults": len(report.rows),
        "by_fault": dict(sorted(kinds.items())), "commands": total.commands,
        "statuses": dict(total.statuses), "resent": total.resent,
        "unanswered_expired": total.unanswered,
        "exactly_once_violations": len(total.unresolved) + len(total.double_terminal)
        + len(total.executed_twice) + len(total.done_unexecuted),
        "readings": total.readings, "readings_lost": len(total.readings_lost),
        "worst_recovery_s": round(report.worst_recovery_s(), 3),
        "recoveries_over_2s": sum(1 for r in report.rows
                                  if (r.recovery_s or 0.0) > RECOVERY_LIMIT_S),
        "not_recovered": sum(1 for r in report.rows if r.recovery_s is None),
        "processes_died": len(total.died), "missions": dict(report.missions),
    }  # fmt: skip


def _print(report: Report, args: argparse.Namespace) -> None:
    from vehicles.bench import host  # noqa: PLC0415
    from vehicles.bench.table import render  # noqa: PLC0415

    s = summary(report)
    if args.json:
        rows = [r.__dict__ for r in report.rows]
        print(json.dumps({"machine": host.describe(), "summary": s, "faults": rows,
                          "violations": report.violations()}))  # fmt: skip
        return
    print(f"machine: {host.summary_line()}")
    print(f"uav bench chaos --minutes {args.minutes:g} --seed {args.seed}")
    print(render(["#", "fault", "detail", "commands", "re-sent", "outcomes", "telemetry back s",
                  "violations"],
                 [[i + 1, r.fault, r.detail, r.commands, r.resent, json.dumps(r.statuses),
                   "not back" if r.recovery_s is None else r.recovery_s, len(r.violations)]
                  for i, r in enumerate(report.rows)]))  # fmt: skip
    print()
    flown, early = report.missions.get(0, 0), report.missions.get(3, 0)
    failed = sum(report.missions.values()) - flown - early
    print(render(["faults injected", "commands sent", "exactly-once violations",
                  "readings lost", "worst recovery s", "recoveries > 2 s", "processes died",
                  "missions"],
                 [[s["faults"], s["commands"], s["exactly_once_violations"],
                   f"{s['readings_lost']} of {s['readings']}", s["worst_recovery_s"],
                   s["recoveries_over_2s"], s["processes_died"],
                   f"{flown} flown, {early} ended early, {failed} failed"]]))  # fmt: skip
    for line in report.violations():
        print(f"violation: {line}")
