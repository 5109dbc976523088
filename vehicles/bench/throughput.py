"""`uav bench throughput`: commands/s into one vehicle agent, and telemetry fan-out.

*Commands*: ``--repeat`` (3) floods per command, the median reported; in each,
``--sources`` probe processes (each its own zenoh session and source, so
each has its own FIFO queue in the vehicle agent) send ``--commands`` commands each
through a router to one vehicle agent, keeping at most ``--window`` unanswered per
source (the agent queues at most 64 per source). The rate is the commands answered
``done`` over the time from the first publish to the last terminal ack; "lost" counts
commands without exactly one terminal ack. Two commands: ``get_position`` (answered by
the agent at once: the agent's own ceiling) and ``set_servo`` (a COMMAND_LONG to the
simulated autopilot and back, per command).

*Telemetry*: V simulated vehicles (one ``uav sim`` process), their vehicle agents at the
default rates (position, attitude, velocity at 10 Hz) — one process serving all V
(``--agents one``, the default: ``vehicles.agent.swarm``), one process per vehicle
(``--agents each``), or K processes sharing them (``--agents K``) — and 3 subscriber
processes each subscribed to those three topics
of every vehicle. In ``--repeat`` windows of ``--seconds``: the rate each subscriber got,
the samples lost (gaps in the per-topic counters the agents attach), the p50/p99 publish
-> delivery latency, the CPU (% of one core) of the agent processes, their resident memory
(and per vehicle), and the load average; the median window is reported, each window's p99
and CPU beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

from fabric.errors import ConfigError
from vehicles.bench import host
from vehicles.bench.child import Child
from vehicles.bench.rig import Rig, RigSpec, run_job
from vehicles.bench.table import render
from vehicles.bench.usage import CpuMeter, rss_mib

COMMANDS = {"get_position": {}, "set_servo": {"channel": 9, "pwm": 1500}}
SUBSCRIBERS = 3
FAST_TOPICS = ("position", "attitude", "velocity")


def _vehicle_counts(text: str) -> list[int]:
    try:
        counts = [int(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected e.g. 1,10,50, not {text!r}") from None
    if not all(1 <= c <= 254 for c in counts):
        raise argparse.ArgumentTypeError("vehicle counts must be within 1..254")
    return counts


AGENT_LAYOUTS = {"one": 1, "each": 0}  # --agents: processes (0: one per vehicle)


def _agents(text: str) -> str:
    if text in AGENT_LAYOUTS or (text.isdigit() and int(text) >= 1):
        return text
    raise argparse.ArgumentTypeError(f"expected one, each or a number of processes, not {text!r}")


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "throughput", help="commands/s into one vehicle agent; telemetry fan-out to 3 subscribers",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--part", choices=("commands", "telemetry", "all"), default="all")
    p.add_argument("--commands", type=int, default=5000, help="commands per source (5000)")
    p.add_argument("--sources", type=int, default=4, help="sending processes (4)")
    p.add_argument("--window", type=int, default=32, help="unanswered commands per source")
    p.add_argument("--repeat", type=int, default=3,
                   help="floods per command, telemetry windows; the median (3)")  # fmt: skip
    p.add_argument("--vehicles", type=_vehicle_counts, default=_vehicle_counts("1,10,50"),
                   help="vehicle counts of the telemetry fan-out (1,10,50)")  # fmt: skip
    p.add_argument("--seconds", type=float, default=10.0, help="telemetry window (10 s)")
    p.add_argument("--warmup-s", type=float, default=3.0, help="telemetry before the window")
    p.add_argument("--agents", type=_agents, default="one", metavar="one|each|K",
                   help="telemetry: one agent process for all, one per vehicle, or K")  # fmt: skip
    p.add_argument("--mavlink-fabric", choices=("auto", "off", "read", "control"),
                   help="telemetry: the agents' --mavlink-fabric (default: theirs)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)


def commands(args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    with Rig(RigSpec(mode="router", vehicles=1, trace=False)) as rig:
        rig.start()
        probes = rig.probes(args.sources, prefix="flood")
        for name, cargs in COMMANDS.items():
            print(f"flooding {name}", file=sys.stderr, flush=True)
            _flood(probes, name, cargs, 20, 4, f"w{name[:3]}")  # warm-up
            runs = []
            for r in range(args.repeat):
                meter = CpuMeter([rig.vehicles[0].pid])
                results = _flood(probes, name, cargs, args.commands, args.window, f"{name[:3]}{r}")
                runs.append(_command_row(name, results, meter.seconds()[0], args))
            rows.append(_median_run(runs))
    return rows


def _median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median rate, with every run's rate and the totals of all runs."""
    ordered = sorted(runs, key=lambda r: float(r["commands_per_s"]))
    row = dict(ordered[len(ordered) // 2])
    row["runs_per_s"] = [r["commands_per_s"] for r in runs]
    for key in ("sent", "done", "lost"):
        row[key] = sum(int(r[key]) for r in runs)
    return row


def _flood(probes: list[Child], name: str, cargs: dict[str, Any], count: int, window: int,
           tag: str) -> list[dict[str, Any]]:  # fmt: skip
    start_at = time.time() + 0.5
    jobs = [{"op": "flood", "vehicle": "1", "command": name, "args": cargs, "count": count,
             "window": window, "start_at": start_at, "tag": tag} for _ in probes]  # fmt: skip
    return run_job(probes, jobs, 120 + count / 100)


def _command_row(name: str, results: list[dict[str, Any]], cpu_s: float,
                 args: argparse.Namespace) -> dict[str, Any]:  # fmt: skip
    statuses: dict[str, int] = {}
    for r in results:
        for status, n in r["statuses"].items():
            statuses[status] = statuses.get(status, 0) + n
    sent = sum(r["sent"] for r in results)
    answered = sum(r["answered"] for r in results) - sum(r["doubled"] for r in results)
    elapsed = max(r["last"] for r in results) - min(r["first"] for r in results)
    done = statuses.get("done", 0)
    return {"command": name, "sources": args.sources, "window": args.window, "sent": sent,
            "done": done, "other": {k: v for k, v in statuses.items() if k != "done"},
            "lost": sent - answered, "seconds": round(elapsed, 3),
            "commands_per_s": round(done / elapsed, 1) if elapsed > 0 else 0.0,
            "agent_cpu_us_per_command": round(1e6 * cpu_s / done, 1) if done else 0.0}  # fmt: skip


def telemetry(args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    for count in args.vehicles:
        print(f"telemetry: {count} vehicle(s), agents: {args.agents}", file=sys.stderr, flush=True)
        extra = ("--mavlink-fabric", args.mavlink_fabric) if args.mavlink_fabric else ()
        processes = AGENT_LAYOUTS[args.agents] if args.agents in AGENT_LAYOUTS else int(args.agents)
        spec = RigSpec(mode="router", vehicles=count, processes=min(processes, count),
                       vehicle_args=extra)  # fmt: skip
        with Rig(spec) as rig:
            rig.start()
            subs = rig.probes(SUBSCRIBERS, prefix="sub")
            windows = [_window(rig, subs, args) for _ in range(args.repeat)]
        rows.append(_telemetry_row(count, args.agents, windows))
        rows[-1]["mavlink_fabric"] = args.mavlink_fabric or "default"
    return rows


def _window(rig: Rig, subs: list[Child], args: argparse.Namespace) -> dict[str, Any]:
    """One measured window: every subscriber's report, the agents' CPU and memory."""
    warmup = args.warmup_s
    job = json.dumps({"op": "telemetry", "topics": list(FAST_TOPICS), "warmup_s": warmup,
                      "seconds": args.seconds})  # fmt: skip
    marks = [c.send(job) for c in subs]
    time.sleep(warmup)
    load = os.getloadavg()[0]
    agents = [v.pid for v in rig.vehicles]
    others = {c.pid: _role(c.name) for c in rig.children if c.pid not in agents}
    meter = CpuMeter([*agents, *others])
    results = []
    for child, mark in zip(subs, marks, strict=True):
        m = child.wait_for(r"^result (.*)$", warmup + args.seconds + 60, after=mark)
        results.append(json.loads(m.group(1)))
    cpu = meter.percent()
    roles: dict[str, float] = {}
    for role, pct in zip(others.values(), cpu[len(agents) :], strict=True):
        roles[role] = roles.get(role, 0.0) + pct
    return {"results": results, "cpu": cpu[: len(agents)], "load": load, "others": roles,
            "rss": [rss_mib(v.pid) for v in rig.vehicles]}  # fmt: skip


def _role(name: str) -> str:
    """``sim``, ``router`` or ``subscribers`` (every probe) for a rig child's name."""
    return "subscribers" if name.startswith("probe") else name


def _telemetry_row(count: int, agents: str, windows: list[dict[str, Any]]) -> dict[str, Any]:
    """The median window's figures; losses and receptions summed over the windows."""
    p99s = [max(r["latency_ms"]["p99"] for r in w["results"]) for w in windows]
    cpus = [sum(w["cpu"]) for w in windows]
    median = sorted(range(len(windows)), key=lambda i: p99s[i])[len(windows) // 2]
    results, cpu, rss = (windows[median][k] for k in ("results", "cpu", "rss"))
    subs = range(len(results))
    return {"vehicles": count, "agents": agents, "agent_processes": len(cpu),
            "subscribers": len(results), "windows": len(windows),
            "expected_hz": count * len(FAST_TOPICS) * 10.0,
            "delivered_hz": [round(r["rate_hz"], 1) for r in results],
            "received": [sum(w["results"][i]["received"] for w in windows) for i in subs],
            "lost": [sum(w["results"][i]["lost"] for w in windows) for i in subs],
            "streams": [r["streams"] for r in results],
            "p99_ms": [r["latency_ms"]["p99"] for r in results],
            "p50_ms": [r["latency_ms"]["p50"] for r in results],
            "p99_ms_runs": [round(x, 3) for x in p99s],
            "agent_cpu_pct": round(statistics.median(cpus), 2),
            "agent_cpu_pct_runs": [round(x, 1) for x in cpus],
            "agent_cpu_pct_mean": round(sum(cpu) / len(cpu), 2),
            "agent_cpu_pct_max": round(max(cpu), 2),
            "agent_rss_mib_mean": round(sum(rss) / len(rss), 1),
            "agent_rss_mib": round(sum(rss), 1),
            "rss_mib_per_vehicle": round(sum(rss) / count, 2),
            "load_avg": [round(w["load"], 2) for w in windows],
            "others_cpu_pct": {k: round(v, 1) for k, v in windows[median]["others"].items()},
            }  # fmt: skip


def _print_tables(cmd_rows: list[dict[str, Any]], tel_rows: list[dict[str, Any]]) -> None:
    print(f"machine: {host.summary_line()}")
    if cmd_rows:
        headers = ["command", "sources x window", "sent", "done", "other", "lost",
                   "commands/s (median)", "each run", "agent CPU µs/command"]  # fmt: skip
        body = [[r["command"], f"{r['sources']} x {r['window']}", r["sent"], r["done"],
                 json.dumps(r["other"]) if r["other"] else "–", r["lost"], r["commands_per_s"],
                 " / ".join(f"{x:.0f}" for x in r["runs_per_s"]),
                 r["agent_cpu_us_per_command"]] for r in cmd_rows]  # fmt: skip
        print("commands into one vehicle agent (router mode), every one acked exactly once; "
              "sent/done/lost over all runs")  # fmt: skip
        print(render(headers, body))
    if tel_rows:
        headers = ["vehicles", "agent processes", "expected Hz/sub", "delivered Hz/sub", "lost",
                   "p50 ms", "p99 ms", "p99 each window", "agent CPU %", "each window",
                   "agent RSS MiB", "MiB/vehicle", "sim / router / subscribers CPU %",
                   "load avg"]  # fmt: skip
        body = [[r["vehicles"], r["agent_processes"], int(r["expected_hz"]),
                 "/".join(f"{x:g}" for x in r["delivered_hz"]), sum(r["lost"]),
                 max(r["p50_ms"]), max(r["p99_ms"]),
                 " / ".join(f"{x:.1f}" for x in r["p99_ms_runs"]), r["agent_cpu_pct"],
                 " / ".join(f"{x:.0f}" for x in r["agent_cpu_pct_runs"]), r["agent_rss_mib"],
                 r["rss_mib_per_vehicle"], _others(r["others_cpu_pct"]),
                 " / ".join(f"{x:.1f}" for x in r["load_avg"])]
                for r in tel_rows]  # fmt: skip
        print("\ntelemetry fan-out: position/attitude/velocity at 10 Hz to 3 subscribers; the "
              "median window (by p99), lost summed over the windows; CPU in % of one core, "
              "all agent processes together; MAVLink on the fabric: "
              f"{tel_rows[0]['mavlink_fabric']}")  # fmt: skip
        print(render(headers, body))


def _others(cpu: dict[str, float]) -> str:
    return " / ".join(f"{cpu.get(k, 0.0):.0f}" for k in ("sim", "router", "subscribers"))


def run(args: argparse.Namespace) -> int:
    if args.commands < 1 or args.sources < 1 or args.repeat < 1 or not 1 <= args.window <= 64:
        raise ConfigError("--commands, --sources and --repeat must be positive, --window 1..64")
    cmd_rows = commands(args) if args.part in ("commands", "all") else []
    tel_rows = telemetry(args) if args.part in ("telemetry", "all") else []
    if args.json:
        print(json.dumps({"machine": host.describe(), "commands": cmd_rows,
                          "telemetry": tel_rows}))  # fmt: skip
    else:
        _print_tables(cmd_rows, tel_rows)
    return 0
