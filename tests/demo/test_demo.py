"""`uav demo` end to end (real processes), and the NDVI agent's durability under kill -9."""

from __future__ import annotations

import json
import queue
import re
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
import sitl_standin
from support import UAV, Proc, run_uav
from traffic import Traffic, assert_holds, read_recording

from fabric import keys, messages
from fabric.messages import NdviReading
from fabric.session import Profile, open_session
from vehicles.sim.fieldmodel import default_field

pytestmark = pytest.mark.integration


def test_demo_two_vehicles_meets_the_targets(router: str, tmp_path: Path) -> None:
    """On a router of the test's, so that an independent subscriber counts what the fabric
    carried in the run; the demo's recording must hold exactly that."""
    out = tmp_path / "demo"
    with open_session(Profile(mode="client", connect=(router,), multicast=False)) as zs:
        traffic = Traffic(zs)
        result = run_uav("demo", "--vehicles", "2", "--speedup", "4", "--out", str(out),
                         "--router", router, timeout_s=600)  # fmt: skip
        traffic.close()
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    published = traffic.counts()
    assert {"uav/1/telemetry/position", "uav/2/data/ndvi/reading"} <= published.keys()
    assert {key.split("/")[2] for key in published} == {"telemetry", "cmd", "ack", "data"}
    assert_holds(read_recording(out / "flight.mcap"), published)
    summary = json.loads((out / "summary.json").read_text())
    assert [v["id"] for v in summary["vehicles"]] == ["1", "2"]
    for v in summary["vehicles"]:
        assert v["completed"], v
        assert v["mission_state"] == "done", v
        assert v["rows_followed"] == 5, v
        assert v["cross_track_rms_m"] <= 0.10, v
        assert len(v["row_coverage"]) == 5
        assert v["row_coverage_min"] >= 0.90, v
        assert v["ndvi_mae"] <= 0.0055, v
        assert v["home_error_m"] <= 1.0, v
        assert v["acks"].get("rejected", 0) == 0
        assert v["acks"].get("failed", 0) == 0
    for name in ("flight.png", "ndvi.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_demo_over_sitl_renders_the_field_with_uav_camera(tmp_path: Path) -> None:
    """--autopilot sitl: uav sitl (here the SITL stand-in, which serves uav sim without its
    cameras) and a uav camera per vehicle; a small field keeps the run short."""
    binary = sitl_standin.write_binary(tmp_path)
    base = default_field()
    small = msgspec.structs.replace(base, rows=msgspec.structs.replace(base.rows, count=2,
                                                                       length_m=10.0))  # fmt: skip
    field = tmp_path / "small.json"
    field.write_bytes(msgspec.json.encode(small))
    out = tmp_path / "demo"
    result = run_uav("demo", "--autopilot", "sitl", "--sitl-binary", str(binary), "--vehicles",
                     "1", "--speedup", "5", "--field", str(field), "--out", str(out),
                     timeout_s=300)  # fmt: skip
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    (v,) = json.loads((out / "summary.json").read_text())["vehicles"]
    assert v["completed"], v
    assert v["rows_followed"] == 2
    assert all(v["targets_met"].values()), v
    logs = out / "logs"
    assert "ready" in (logs / "sitl.log").read_text()
    assert "frames; latency from the telemetry sample" in (logs / "camera-1.log").read_text()
    assert (out / "sitl" / "1" / "eeprom.bin").is_file()  # SITL ran in its own folder


def test_demo_over_sitl_needs_a_binary() -> None:
    result = run_uav("demo", "--autopilot", "sitl", "--sitl-binary", "")
    assert result.returncode == 2
    assert "--autopilot sitl needs --sitl-binary" in result.stderr


@pytest.fixture
def flying_field(router: str) -> Iterator[tuple[str, list[Proc]]]:
    """A sim with its cameras and a vehicle agent; every process is stopped afterwards."""
    sim = Proc([*UAV, "sim", "--base-port", "0", "--speedup", "4", "--camera-hz", "10",
                "--connect", router, "--no-multicast"])  # fmt: skip
    procs = [sim]
    sim.wait_for("^ready")
    port = re.search(r"tcp:(\S+)", next(x for x in sim.lines if x.startswith("vehicle ")))
    assert port is not None
    vehicle = Proc([*UAV, "vehicle", "--id", "1", "--autopilot", f"tcp:{port.group(1)}",
                    "--connect", router, "--no-multicast"])  # fmt: skip
    procs.append(vehicle)
    try:
        vehicle.wait_for("ready")
        yield router, procs
    finally:
        for p in reversed(procs):
            p.stop()


def test_ndvi_agent_killed_loses_no_recorded_reading(flying_field: tuple[str, list[Proc]],
                                                     tmp_path: Path) -> None:  # fmt: skip
    router, procs = flying_field
    db = tmp_path / "ndvi.db"
    published: queue.SimpleQueue[NdviReading] = queue.SimpleQueue()
    with open_session(Profile(mode="client", connect=(router,), multicast=False)) as zs:
        zs.declare_subscriber(
            keys.data("1", "ndvi", "reading"),
            lambda s: published.put(messages.decode(s.payload.to_bytes(), NdviReading)),
        )
        agent = Proc([*UAV, "agent", "ndvi", "--vehicle", "1", "--db", str(db), "--no-spray",
                      "--connect", router, "--no-multicast"])  # fmt: skip
        procs.append(agent)
        agent.wait_for("ready")
        seen = [published.get(timeout=30) for _ in range(60)]  # readings are flowing
        agent.kill()  # SIGKILL mid-run: no chance to flush anything
        while not published.empty():
            seen.append(published.get())
    con = sqlite3.connect(db)
    stored = dict(con.execute("SELECT seq, mean FROM readings").fetchall())
    con.close()
    assert {r.seq for r in seen} <= stored.keys()  # published => recorded before
    for r in seen:
        assert stored[r.seq] == pytest.approx(r.mean)
