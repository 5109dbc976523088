"""The bench commands in a short mode: they run end to end and their output parses.

Real processes (router, `uav sim`, vehicle agents, probes). No time is asserted: the
figures are for reading; only their shape and the message counts are checked.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest
from support import UAV, Proc, run_uav

pytestmark = pytest.mark.integration


def run_bench(*args: str) -> str:
    proc = run_uav("bench", *args, timeout_s=90)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def markdown_rows(text: str, first_header: str) -> list[list[str]]:
    """The body rows of the first Markdown table whose first header is ``first_header``."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"| {first_header} "))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def is_triple(value: Any) -> bool:
    return set(value) == {"p50", "mean", "p99"} and all(
        isinstance(v, float) and v > 0 for v in value.values()
    )


def test_latency_router_table() -> None:
    out = run_bench("latency", "--agents", "1,2", "--messages", "3")
    rows = markdown_rows(out, "agents")
    assert [r[0] for r in rows] == ["1", "2"]
    assert [r[1] for r in rows] == ["3", "6"]  # messages in all
    assert all(r[-1] == "0" for r in rows)  # none lost
    float(rows[0][8])  # the executed/floor ratio is a number


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_bench_killed_with_sigterm_stops_every_process_it_started() -> None:
    bench = Proc([*UAV, "bench", "latency", "--agents", "1", "--messages", "900"])
    try:
        bench.wait_for(r"1 agent\(s\) x 900", 60)  # router, sim, vehicle agent, probe up
        children = _children(bench.popen.pid)
        assert len(children) >= 4, children
        os.kill(bench.popen.pid, signal.SIGTERM)  # the bench alone, as `kill` does
        bench.popen.wait(30)
        assert [pid for pid in children if _running(pid)] == []
    finally:
        bench.stop()


def test_latency_signed_json_sets_signed_beside_unsigned_commands() -> None:
    out = run_bench("latency", "--agents", "1", "--messages", "4", "--rounds", "2", "--signed",
                    "--json")  # fmt: skip
    (row,) = json.loads(out)["rows"]
    assert row["lost"] == 0  # every command, signed or not, executed and acked
    assert is_triple(row["signed_executed_ms"])
    assert is_triple(row["unsigned_mixed_executed_ms"])
    assert isinstance(row["signing_added_us_p50"], float)
    assert isinstance(row["signing_paired_us_median"], float)


@pytest.mark.slow
def test_latency_peer_json_with_thesis_baseline_and_plot(tmp_path: Path) -> None:
    plot = tmp_path / "latency.png"
    out = run_bench("latency", "--agents", "2", "--messages", "3", "--mode", "peer",
                    "--baseline", "thesis-tcp", "--json", "--plot", str(plot))  # fmt: skip
    data = json.loads(out)
    assert data["mode"] == "peer"
    (row,) = data["rows"]
    assert (row["agents"], row["messages"], row["lost"]) == (2, 3, 0)
    for key in ("executed_ms", "acked_ms", "floor_ms", "delivered_ms", "thesis_executed_ms",
                "thesis_acked_ms"):  # fmt: skip
        assert is_triple(row[key]), key
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_throughput_json() -> None:
    out = run_bench("throughput", "--commands", "40", "--sources", "2", "--repeat", "2",
                    "--vehicles", "2", "--seconds", "1", "--warmup-s", "1", "--json")  # fmt: skip
    data = json.loads(out)
    assert [r["command"] for r in data["commands"]] == ["get_position", "set_servo"]
    for row in data["commands"]:
        assert (row["sent"], row["done"], row["lost"]) == (160, 160, 0)  # 2 runs x 2 x 40
        assert len(row["runs_per_s"]) == 2
        assert row["commands_per_s"] in row["runs_per_s"]
    (tel,) = data["telemetry"]
    assert tel["vehicles"] == 2
    assert tel["subscribers"] == 3
    assert all(n > 0 for n in tel["received"])
    assert all(s == 6 for s in tel["streams"])  # 2 vehicles x 3 topics, every subscriber


def test_throughput_telemetry_of_vehicles_in_one_process_table() -> None:
    out = run_bench("throughput", "--part", "telemetry", "--vehicles", "3", "--repeat", "2",
                    "--seconds", "1", "--warmup-s", "1")  # fmt: skip
    (row,) = markdown_rows(out, "vehicles")
    assert row[:3] == ["3", "1", "90"]  # 3 vehicles, one agent process, 3 x 3 topics x 10 Hz
    assert len(row[3].split("/")) == 3  # what each subscriber got
    assert len(row[7].split(" / ")) == 2  # the p99 of each window
    assert float(row[8]) > 0  # the agent process' CPU
    assert float(row[11]) > 0  # its memory per vehicle
    assert len(row[12].split(" / ")) == 3  # sim, router, subscribers


@pytest.mark.slow
def test_throughput_telemetry_of_a_process_per_vehicle_json() -> None:
    out = run_bench("throughput", "--part", "telemetry", "--vehicles", "2", "--agents", "each",
                    "--repeat", "1", "--seconds", "1", "--warmup-s", "1", "--json")  # fmt: skip
    (tel,) = json.loads(out)["telemetry"]
    assert (tel["vehicles"], tel["agents"], tel["agent_processes"]) == (2, "each", 2)
    assert all(s == 6 for s in tel["streams"])
    assert tel["rss_mib_per_vehicle"] > 0
    assert set(tel["others_cpu_pct"]) == {"sim", "router", "subscribers"}


@pytest.mark.slow
def test_soak_json() -> None:
    out = run_bench("soak", "--minutes", "0.05", "--sample-s", "1", "--warmup-s", "0.5",
                    "--json")  # fmt: skip
    data = json.loads(out)
    summary = data["summary"]
    assert summary["unanswered"] == 0
    assert summary["rss_start_mib"] > 0
    assert summary["rss_end_mib"] > 0
    assert len(data["samples"]) >= 3


def test_gcs_json() -> None:
    out = run_bench("gcs", "--messages", "6", "--rounds", "1", "--json")
    data = json.loads(out)
    assert set(data["phases"]) == {"without", "with"}
    for phase in data["phases"].values():
        assert (phase["commands"], phase["lost"]) == (6, 0)
        assert is_triple(phase["executed_ms"])
        assert is_triple(phase["acked_ms"])
    stream = data["stream"]
    assert stream["gcs_msgs"] > 0  # the ground station got the vehicle's MAVLink
    assert stream["puts"] > 0


def test_loop_json() -> None:
    out = run_bench("loop", "--frames", "30", "--warmup", "5", "--speedup", "10", "--json")
    data = json.loads(out)
    frames = data["frames"]
    assert frames["published"] == 30
    assert frames["taken"] + frames["dropped"] == 30
    assert frames["taken"] > 0
    assert frames["executed"] + frames["not_executed"] == frames["commands"]
    assert frames["executed"] > 0
    names = ("frame_delivery", "vision", "decision", "command_delivery", "vehicle_agent", "total")
    assert set(data["stages"]) == {f"{n}_ms" for n in names}
    total = data["stages"]["total_ms"]
    assert total["n"] == frames["executed"]
    assert is_triple({k: total[k] for k in ("p50", "mean", "p99")})
    assert set(data["cpu_percent"]) == {"agent", "vehicle"}
