"""`uav bench latency`: the thesis' latency experiment (its Fig. 39) on the fabric.

N agents (1..12), each a probe process with its own zenoh session, send 33 messages
each, paced like vision clients (one per frame at ``--rate-hz``, each agent at its own
random phase), all concurrently, to ``--vehicles`` vehicle agents beside ``uav sim``
vehicles. The command is ``set_servo``: one COMMAND_LONG written at once, ``done`` on
its COMMAND_ACK (setpoints would coalesce). Per agent count, in the same run:

- *floor*: a bare zenoh put from the probe's session to a subscriber callback in the
  vehicle agent's session (same sessions, same route), the time stamped in the callback;
- *executed*: publish -> the handler's MAVLink message written to the autopilot link
  (the vehicle agent's ``--trace-executed`` record);
- *delivered*: publish -> the command in the vehicle agent's callback (the same record),
  to set beside the floor: what the fabric adds before its own work begins;
- *acked*: publish -> the terminal ``done`` ack received back by the agent;
- with ``--signed``: a further phase per round in which each probe sends unsigned and
  signed commands in turn (the signed ones by their source, whose signature, timestamp
  and authority the vehicle agent checks, its acks signed back): *executed* of both,
  side by side in the same moments of the machine, and what signing adds at p50 (the
  difference of the two p50s, and the median of the differences between each signed
  command and the unsigned one just before it);
- with ``--baseline thesis-tcp``: the same messages through the thesis' architecture
  rebuilt (:mod:`vehicles.bench.thesis`) to the same simulated vehicles.

Each agent's messages are split into ``--rounds`` (3) rounds of floor, fabric and
baseline in turn, so that all three see the same (noisy) machine. Every time is
``time.time()`` on one host. The figures are p50 / mean / p99 in ms.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import time
from typing import Any

from fabric.errors import ConfigError
from vehicles.bench import host
from vehicles.bench.child import Child
from vehicles.bench.rig import Rig, RigSpec, Traces, run_job, signed_source
from vehicles.bench.stats import Row, Summary, summarize
from vehicles.bench.table import render

THESIS_MEAN_MS = 237.82  # the thesis' mean, 1-12 clients, Raspberry Pi 3 (Fig. 39)
MAX_AGENTS = 12


def parse_agents(text: str) -> list[int]:
    """``1..12``, ``1,4,12`` or ``12``."""
    try:
        if ".." in text:
            lo, hi = (int(p) for p in text.split(".."))
            counts = list(range(lo, hi + 1))
        else:
            counts = [int(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 1..12, 1,4,12 or 12, not {text!r}") from None
    if not counts or not all(1 <= c <= MAX_AGENTS for c in counts):
        raise argparse.ArgumentTypeError(f"agent counts must be within 1..{MAX_AGENTS}")
    return counts


def add_parser(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "latency", help="publish -> executed / acked latency, 1..12 agents (thesis Fig. 39)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--agents", type=parse_agents, default=parse_agents("1..12"),
                   help="agent counts: 1..12 (default), 1,4,12 or 12")  # fmt: skip
    p.add_argument("--messages", type=int, default=33, help="messages per agent (33)")
    p.add_argument("--vehicles", type=int, default=1, help="vehicles the agents share (1)")
    p.add_argument("--mode", choices=("router", "peer"), default="router")
    p.add_argument("--rate-hz", type=float, default=30.0, help="messages/s per agent (30)")
    p.add_argument("--baseline", choices=("thesis-tcp",), help="also run the thesis' design")
    p.add_argument("--signed", action="store_true",
                   help="also send signed commands, and report what signing adds")  # fmt: skip
    p.add_argument("--rounds", type=int, default=3,
                   help="split the messages into rounds of floor, fabric (and baseline) in "
                   "turn, so that all of them see the same machine (3)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1, help="seed of the agents' phases")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.add_argument("--plot", metavar="FILE.png", help="draw the figure (thesis Fig. 39)")
    p.set_defaults(func=run)


class Experiment:
    def __init__(self, rig: Rig, probes: list[Child], args: argparse.Namespace) -> None:
        self.rig = rig
        self.probes = probes
        self.args = args
        self.rng = random.Random(args.seed)

    @property
    def traces(self) -> Traces:
        assert self.rig.traces is not None
        return self.rig.traces

    def phase(self, op: str, n: int, tag: str, messages: int) -> list[dict[str, Any]]:
        period = 1.0 / self.args.rate_hz
        start_at = time.time() + 0.5
        jobs = []
        for i in range(n):
            vehicle = i % len(self.rig.vehicle_ids)
            job = {"op": op, "vehicle": self.rig.vehicle_ids[vehicle], "messages": messages,
                   "rate_hz": self.args.rate_hz, "start_at": start_at,
                   "phase": self.rng.uniform(0, period), "tag": tag}  # fmt: skip
            if op == "signed":
                job["op"] = "command"
                job["key"] = self.rig.keys[signed_source(f"agent{i + 1}")].hex()
            if op == "thesis":
                job["addr"] = list(self.rig.thesis_addrs[vehicle])
            jobs.append(job)
        return run_job(self.probes[:n], jobs, messages * period + 30)

    def _traced(
        self, topic: str, results: list[dict[str, Any]], n: int, field: str = "at",
        signed: bool = False,
    ) -> dict[str, float]:  # fmt: skip
        """Trace time (``at`` or ``received``) minus publish time (ms) per message (with
        ``signed``: the signed ones of a mixed phase)."""
        names = [signed_source(f"agent{i + 1}") if signed else f"agent{i + 1}" for i in range(n)]
        sent_of = "signed_sent" if signed else "sent"
        wanted = [(topic, names[i], ident) for i in range(n) for ident in results[i][sent_of]]
        self.traces.wait(wanted, 3.0)
        times = self.traces.at if field == "at" else self.traces.received
        out = {}
        for i, result in enumerate(results):
            for ident, sent in result[sent_of].items():
                at = times.get((topic, names[i], ident))
                if at is not None:
                    out[f"{i}/{ident}"] = (at - sent) * 1000.0
        return out

    def row(self, n: int) -> Row:
        """``n`` agents: ``rounds`` times floor, commands (and thesis) in turn, pooled."""
        m = self.args.messages
        rounds = max(1, min(self.args.rounds, m))
        floor: dict[str, float] = {}
        executed: dict[str, float] = {}
        delivered: dict[str, float] = {}
        acked: list[float] = []
        thesis: dict[str, list[float]] = {"executed": [], "acked": []}
        mixed: dict[str, float] = {}  # the unsigned half of the mixed phase
        mixed_delivered: dict[str, float] = {}
        signed: dict[str, float] = {}
        signed_delivered: dict[str, float] = {}
        for r in range(rounds):
            count = m // rounds + (1 if r < m % rounds else 0)
            floor |= self._traced("pong", self.phase("floor", n, f"f{n}r{r}", count), n)
            res = self.phase("command", n, f"c{n}r{r}", count)
            executed |= self._traced("executed", res, n)
            delivered |= self._traced("executed", res, n, "received")
            acked += [(x["acked"][k] - x["sent"][k]) * 1000.0 for x in res
                      for k in x["acked"] if x["status"].get(k) == "done"]  # fmt: skip
            if self.args.signed:  # twice the messages: half of them signed
                res = self.phase("signed", n, f"s{n}r{r}", 2 * count)
                mixed |= self._traced("executed", res, n)
                mixed_delivered |= self._traced("executed", res, n, "received")
                signed |= self._traced("executed", res, n, signed=True)
                signed_delivered |= self._traced("executed", res, n, "received", signed=True)
            if self.args.baseline:
                res = self.phase("thesis", n, f"t{n}r{r}", count)
                for name in thesis:
                    thesis[name] += [(x[name][k] - x["sent"][k]) * 1000.0
                                     for x in res for k in x[name]]  # fmt: skip
        lost = n * m - min(len(executed), len(acked))
        row = Row(n, m, summarize(floor.values()), summarize(executed.values()),
                  summarize(acked), summarize(delivered.values()), lost,
                  n * m - len(floor))  # fmt: skip
        if self.args.baseline:
            row.thesis = {name: summarize(values) for name, values in thesis.items()}
        if self.args.signed:
            row.unsigned_mixed = summarize(mixed.values())
            row.unsigned_mixed_delivered = summarize(mixed_delivered.values())
            row.signed = summarize(signed.values())
            row.signed_delivered = summarize(signed_delivered.values())
            row.signing_paired_us = paired_us(mixed, signed)
            row.lost += 2 * n * m - len(signed) - len(mixed)
        return row

    def warm_up(self) -> None:
        n = len(self.probes)
        self.phase("floor", n, "wf", 5)
        self.phase("command", n, "wc", 5)
        if self.args.signed:
            self.phase("signed", n, "ws", 5)
        if self.args.baseline:
            self.phase("thesis", n, "wt", 5)


def paired_us(unsigned: dict[str, float], signed: dict[str, float]) -> float:
    """The median of (signed command ``i`` - unsigned command ``i - 1`` of the same agent
    and phase), in microseconds: each pair a frame period apart on the same machine."""
    diffs = []
    for name, ms in signed.items():
        agent, ident = name.split("/", 1)
        tag, _, index = ident.rpartition("-")
        before = unsigned.get(f"{agent}/{tag}-{int(index) - 1}")
        if before is not None:
            diffs.append((ms - before) * 1000.0)
    return statistics.median(diffs) if diffs else float("nan")


def _triple(s: Summary) -> list[object]:
    return [s.p50, s.mean, s.p99]


def tables(rows: list[Row], args: argparse.Namespace) -> str:
    headers = ["agents", "msgs", "floor p50", "mean", "p99", "executed p50", "mean", "p99",
               "ratio p50", "delivered p50", "acked p50", "mean", "p99", "lost"]  # fmt: skip
    body = [[r.agents, r.agents * r.messages, *_triple(r.floor), *_triple(r.executed),
             r.ratio, r.delivered.p50, *_triple(r.acked), r.lost] for r in rows]  # fmt: skip
    out = [f"fabric, {args.mode} mode, {args.vehicles} vehicle(s), {args.rate_hz:g} msg/s "
           "per agent; publish -> (floor: subscriber callback | executed: MAVLink written | "
           "delivered: command callback | acked: done ack back), ms",
           render(headers, body)]  # fmt: skip
    if args.baseline:
        headers = ["agents", "fabric executed p50", "mean", "p99", "thesis-tcp executed p50",
                   "mean", "p99", "thesis-tcp acked p50", "mean", "p99"]  # fmt: skip
        body = [[r.agents, *_triple(r.executed), *_triple(r.thesis["executed"]),
                 *_triple(r.thesis["acked"])] for r in rows]  # fmt: skip
        out += ["", f"baseline thesis-tcp, same run; thesis (Raspberry Pi 3) mean "
                f"{THESIS_MEAN_MS} ms", render(headers, body)]  # fmt: skip
    if args.signed:
        headers = ["agents", "unsigned executed p50", "mean", "p99", "signed executed p50",
                   "mean", "p99", "added p50 us", "paired median us", "delivered p50: unsigned",
                   "signed"]  # fmt: skip
        body = [[r.agents, *_triple(r.unsigned_mixed or r.executed), *_triple(r.signed),
                 round(r.signing_added_us, 1), round(r.signing_paired_us, 1),
                 (r.unsigned_mixed_delivered or r.delivered).p50,
                 r.signed_delivered.p50 if r.signed_delivered else None]
                for r in rows if r.signed]  # fmt: skip
        title = ("signed and unsigned commands in turn from the same probes (keyed BLAKE2s "
                 "checked by the vehicle agent, acks signed back)")  # fmt: skip
        out += ["", title, render(headers, body)]
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    if args.messages < 1 or args.vehicles < 1 or args.rate_hz <= 0:
        raise ConfigError("--messages, --vehicles and --rate-hz must be positive")
    spec = RigSpec(mode=args.mode, vehicles=args.vehicles, thesis=bool(args.baseline),
                   signed=max(args.agents) if args.signed else 0)  # fmt: skip
    rows: list[Row] = []
    with Rig(spec) as rig:
        print(f"starting {args.mode} rig: {args.vehicles} vehicle(s)", file=sys.stderr)
        rig.start()
        probes = rig.probes(max(args.agents))
        experiment = Experiment(rig, probes, args)
        experiment.warm_up()
        for n in args.agents:
            print(f"{n} agent(s) x {args.messages} messages", file=sys.stderr, flush=True)
            rows.append(experiment.row(n))
    if args.plot:
        from vehicles.bench.plot import latency_figure  # noqa: PLC0415 - OpenCV is heavy

        latency_figure(rows, args.plot, THESIS_MEAN_MS)
    if args.json:
        print(json.dumps({"mode": args.mode, "vehicles": args.vehicles, "rate_hz": args.rate_hz,
                          "machine": host.describe(),
                          "rows": [r.as_json() for r in rows]}))  # fmt: skip
    else:
        print(f"machine: {host.summary_line()}")
        print(tables(rows, args))
    return 0
